//! Where training tuples come from: memory (tests, small runs) or the HDF5 files of a dataset
//! through its manifest (`DIR/manifest.json`, entries' `file` relative to `DIR`).

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use hairtool_dataset::{read_tuple, Manifest, Parts, Split, Tuple};

use crate::config::SamplingConfig;
use crate::error::{DoaeError, Result};
use crate::sampling::PreparedTuple;

/// A list of hairstyles to draw from.
pub trait TupleSource: Send + Sync {
    /// Number of hairstyles.
    fn len(&self) -> usize;
    /// Whether there are none.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The prepared tuple of hairstyle `i` (`i < len()`).
    fn get(&self, i: usize) -> Result<Arc<PreparedTuple>>;
    /// The name of hairstyle `i`.
    fn name(&self, i: usize) -> String;
}

/// Tuples held in memory.
#[derive(Debug, Clone)]
pub struct MemorySource {
    tuples: Vec<Arc<PreparedTuple>>,
}

impl MemorySource {
    /// Prepares every tuple for drawing.
    pub fn new(tuples: Vec<Tuple>, sampling: &SamplingConfig) -> Result<Self> {
        let tuples =
            tuples.into_iter().map(|t| PreparedTuple::new(t, sampling).map(Arc::new)).collect::<Result<_>>()?;
        Ok(Self { tuples })
    }
}

impl TupleSource for MemorySource {
    fn len(&self) -> usize {
        self.tuples.len()
    }
    fn get(&self, i: usize) -> Result<Arc<PreparedTuple>> {
        self.tuples.get(i).cloned().ok_or_else(|| DoaeError::Data { what: format!("hairstyle index {i} out of range") })
    }
    fn name(&self, i: usize) -> String {
        self.tuples.get(i).map(|t| t.name.clone()).unwrap_or_default()
    }
}

/// One split of a dataset on disk, read lazily and kept in a small FIFO cache.
pub struct Hdf5Source {
    entries: Vec<(String, PathBuf, serde_json::Value)>,
    sampling: SamplingConfig,
    capacity: usize,
    cache: Mutex<VecDeque<(usize, Arc<PreparedTuple>)>>,
}

impl Hdf5Source {
    /// The `split` entries of `dir/manifest.json`; `cache_tuples` = 0 keeps all in memory.
    pub fn open(dir: &Path, split: Split, sampling: &SamplingConfig, cache_tuples: usize) -> Result<Self> {
        let manifest = Manifest::load(&dir.join("manifest.json"))?;
        let entries: Vec<_> =
            manifest.split(split).map(|e| (e.name.clone(), dir.join(&e.file), e.tags.clone())).collect();
        Ok(Self {
            capacity: if cache_tuples == 0 { entries.len() } else { cache_tuples },
            entries,
            sampling: sampling.clone(),
            cache: Mutex::new(VecDeque::new()),
        })
    }

    /// The manifest's style tags of hairstyle `i`.
    pub fn tags(&self, i: usize) -> Option<&serde_json::Value> {
        self.entries.get(i).map(|e| &e.2)
    }

    /// The tuple file of hairstyle `i`.
    pub fn path(&self, i: usize) -> Option<&Path> {
        self.entries.get(i).map(|e| e.1.as_path())
    }
}

impl TupleSource for Hdf5Source {
    fn len(&self) -> usize {
        self.entries.len()
    }

    fn get(&self, i: usize) -> Result<Arc<PreparedTuple>> {
        if let Ok(cache) = self.cache.lock() {
            if let Some((_, t)) = cache.iter().find(|(j, _)| *j == i) {
                return Ok(t.clone());
            }
        }
        let (name, path, tags) =
            self.entries.get(i).ok_or_else(|| DoaeError::Data { what: format!("hairstyle index {i} out of range") })?;
        let mut tuple = read_tuple(path, Parts::TRAINING)?;
        if tuple.info.name.is_empty() {
            tuple.info.name = name.clone();
        }
        // The manifest's tags win: they are what the split and the evaluation use.
        if !tags.is_null() {
            tuple.info.tags = tags.clone();
        }
        let prepared = Arc::new(PreparedTuple::new(tuple, &self.sampling).map_err(|e| match e {
            DoaeError::Data { what } => DoaeError::Data { what: format!("{what}, in {}", path.display()) },
            e => e,
        })?);
        if let Ok(mut cache) = self.cache.lock() {
            if cache.len() >= self.capacity.max(1) {
                cache.pop_front();
            }
            cache.push_back((i, prepared.clone()));
        }
        Ok(prepared)
    }

    fn name(&self, i: usize) -> String {
        self.entries.get(i).map(|e| e.0.clone()).unwrap_or_default()
    }
}
