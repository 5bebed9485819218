//! Where training tuples come from: memory (tests, small runs, inference's own encodings) or
//! the HDF5 files of a dataset through its manifest (`DIR/manifest.json`, entries' `file`
//! relative to `DIR`). Either way a draw reads windows of rows ([`hairtool_dataset::RowSource`]);
//! a dataset source keeps only the tuples' headers in memory (about a kilobyte each), so 52 000
//! hairstyles cost tens of megabytes, not terabytes.

use std::path::Path;

use hairtool_dataset::{index_dataset, BadTuple, RowSource, Split, Tuple, TupleIndex, TupleRows};

use crate::error::{DoaeError, Result};

/// A list of hairstyles to draw from.
pub trait TupleSource: Send + Sync {
    /// Number of hairstyles.
    fn len(&self) -> usize;
    /// Whether there are none.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The name of hairstyle `i`.
    fn name(&self, i: usize) -> String;
    /// The style tags of hairstyle `i` (`curl`: straight / wavy / curly, ...).
    fn tags(&self, i: usize) -> serde_json::Value;
    /// Opens hairstyle `i` (`i < len()`) for window reads.
    fn open(&self, i: usize) -> Result<Box<dyn RowSource + '_>>;
}

fn out_of_range(i: usize) -> DoaeError {
    DoaeError::Data { what: format!("hairstyle index {i} out of range") }
}

/// Tuples held in memory, in the sampling layout.
#[derive(Debug, Clone)]
pub struct MemorySource {
    tuples: Vec<Tuple>,
}

impl MemorySource {
    /// Groups every tuple's queries by bin ([`hairtool_dataset::Queries::arrange`]) unless
    /// they are already; the clouds are taken as they are (windows of a cloud that is not in
    /// random order are not uniform samples: arrange them with [`Tuple::arrange`] first). `direction_bins` is read
    /// from a tuple's `params` (64 when absent).
    pub fn new(tuples: Vec<Tuple>) -> Result<Self> {
        let tuples = tuples
            .into_iter()
            .enumerate()
            .map(|(k, mut t)| {
                if !t.queries.is_arranged() {
                    let bins = t.info.params.get("direction_bins").and_then(|b| b.as_u64()).unwrap_or(64) as usize;
                    t.queries
                        .arrange(bins, k as u64)
                        .map_err(|e| DoaeError::Data { what: format!("hairstyle {:?}: {e}", t.info.name) })?;
                }
                check_tuple(&t)?;
                Ok(t)
            })
            .collect::<Result<_>>()?;
        Ok(Self { tuples })
    }
}

/// What a tuple needs to be drawn from.
fn check_tuple(t: &Tuple) -> Result<()> {
    let bad = |what: &str| Err(DoaeError::Data { what: format!("hairstyle {:?}: {what}", t.info.name) });
    if t.uniform.is_empty() {
        return bad("the uniform cloud is empty");
    }
    if t.salient.is_empty() {
        return bad("the salient cloud is empty (a bald hairstyle cannot be trained on)");
    }
    if t.queries.is_empty() {
        return bad("the tuple has no supervision queries");
    }
    Ok(())
}

impl TupleSource for MemorySource {
    fn len(&self) -> usize {
        self.tuples.len()
    }
    fn name(&self, i: usize) -> String {
        self.tuples.get(i).map(|t| t.info.name.clone()).unwrap_or_default()
    }
    fn tags(&self, i: usize) -> serde_json::Value {
        self.tuples.get(i).map(|t| t.info.tags.clone()).unwrap_or_default()
    }
    fn open(&self, i: usize) -> Result<Box<dyn RowSource + '_>> {
        let t = self.tuples.get(i).ok_or_else(|| out_of_range(i))?;
        Ok(Box::new(TupleRows::new(t)?))
    }
}

/// One split of a dataset on disk: the checked headers of its tuples; every draw opens the
/// file and reads its windows.
pub struct Hdf5Source {
    tuples: Vec<TupleIndex>,
}

impl Hdf5Source {
    /// The `split` entries of `dir/manifest.json`, each tuple's header read and checked
    /// (layout, shapes, dtypes, length): the good ones make the source, the bad ones are
    /// returned with their reasons (the caller decides whether to go on without them).
    /// `progress` is told each tuple checked.
    pub fn open(dir: &Path, split: Split, progress: &(dyn Fn(usize, usize) + Sync)) -> Result<(Self, Vec<BadTuple>)> {
        let (tuples, bad) = index_dataset(dir, Some(split), progress)?;
        Ok((Self { tuples }, bad))
    }

    /// [`Self::open`] that refuses a split with any bad tuple, naming every one.
    pub fn open_all_good(dir: &Path, split: Split) -> Result<Self> {
        let (source, bad) = Self::open(dir, split, &|_, _| {})?;
        if bad.is_empty() {
            Ok(source)
        } else {
            Err(DoaeError::BadTuples { list: bad_list(&bad), count: bad.len() })
        }
    }

    /// The tuple file of hairstyle `i`.
    pub fn path(&self, i: usize) -> Option<&Path> {
        self.tuples.get(i).map(|t| t.path.as_path())
    }
}

/// One line per bad tuple: `  NAME: REASON`.
pub fn bad_list(bad: &[BadTuple]) -> String {
    bad.iter().map(|b| format!("\n  {}: {}", b.name, b.reason)).collect()
}

impl TupleSource for Hdf5Source {
    fn len(&self) -> usize {
        self.tuples.len()
    }
    fn name(&self, i: usize) -> String {
        self.tuples.get(i).map(|t| t.name.clone()).unwrap_or_default()
    }
    fn tags(&self, i: usize) -> serde_json::Value {
        self.tuples.get(i).map(|t| t.tags.clone()).unwrap_or_default()
    }
    fn open(&self, i: usize) -> Result<Box<dyn RowSource + '_>> {
        let t = self.tuples.get(i).ok_or_else(|| out_of_range(i))?;
        Ok(Box::new(t.reader()?))
    }
}
