//! Reads of a tuple by the window: what training and evaluation read instead of whole tuples.
//!
//! [`TupleIndex::open`] reads a tuple's header once — the layout version, the shapes and
//! dtypes of every array, where each array's bytes start, the query bin counts — and checks
//! them against the file's length (a truncated file is found here, not at the iteration that
//! draws it). [`TupleIndex::reader`] then reads contiguous row windows: for uncompressed
//! tuples (the default) with one positioned read (`pread`) per array and window (a query
//! window is one read of `/query/rows`), exactly the window's bytes, outside HDF5 (whose library lock would otherwise serialise a pool of reader
//! threads); for compressed (chunked) tuples through HDF5 hyperslabs, which read and inflate
//! whole chunks. Every byte read by windows is counted ([`bytes_read`]).
//!
//! [`RowSource`] is the access path the samplers draw from; an arranged in-memory [`Tuple`]
//! is one too ([`TupleRows`]), so training on memory and on disk draws the same way.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use hdf5::types::VarLenUnicode;
use hdf5_metno as hdf5;

use crate::h5::DatasetError;
use crate::layout::SCHEMA_VERSION;
use crate::manifest::{Manifest, Split};
use crate::tuple::Tuple;

static BYTES_READ: AtomicU64 = AtomicU64::new(0);

/// Bytes read by window reads in this process so far (all threads).
pub fn bytes_read() -> u64 {
    BYTES_READ.load(Ordering::Relaxed)
}

/// Query rows of a window: what a draw needs of each query (the class follows from the bin).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct QueryRows {
    pub points: Vec<[f32; 3]>,
    pub sdf: Vec<f32>,
    pub orientation: Vec<[f32; 3]>,
}

impl QueryRows {
    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    pub fn clear(&mut self) {
        self.points.clear();
        self.sdf.clear();
        self.orientation.clear();
    }

    /// Appends rows `[x, y, z, ox, oy, oz, sdf]` given flat.
    pub fn extend_rows(&mut self, flat: &[f32]) {
        for r in flat.chunks_exact(7) {
            self.points.push([r[0], r[1], r[2]]);
            self.orientation.push([r[3], r[4], r[5]]);
            self.sdf.push(r[6]);
        }
    }
}

/// Rows of one tuple in the sampling layout ([`crate::layout`]), read by the window.
pub trait RowSource {
    /// Rows of `/uniform`.
    fn uniform_rows(&self) -> usize;
    /// Rows of `/salient`.
    fn salient_rows(&self) -> usize;
    /// Running bin counts (`/query/bin_counts` summed): bin `b` has `o[b + 1] - o[b]` queries;
    /// the last bin is the bust's, the hair queries are rows `0..o[B]` and the bust's the rest.
    fn bin_offsets(&self) -> &[u64];
    /// Rows of the even table `/query/even` (whole rounds of one row per non-empty hair bin).
    fn even_rows(&self) -> usize;
    /// Appends uniform rows `start..start + len` to `out`.
    fn read_uniform(&mut self, start: usize, len: usize, out: &mut Vec<[f32; 7]>) -> Result<(), DatasetError>;
    /// Appends salient rows `start..start + len` to `out`.
    fn read_salient(&mut self, start: usize, len: usize, out: &mut Vec<[f32; 7]>) -> Result<(), DatasetError>;
    /// Appends query rows `start..start + len` to `out`.
    fn read_queries(&mut self, start: usize, len: usize, out: &mut QueryRows) -> Result<(), DatasetError>;
    /// Appends rows `start..start + len` of the even table to `out`.
    fn read_even(&mut self, start: usize, len: usize, out: &mut QueryRows) -> Result<(), DatasetError>;
}

/// Where one array's rows are.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Column {
    /// The dataset's path in the file.
    name: &'static str,
    rows: u64,
    row_bytes: u64,
    /// Byte offset of contiguous storage; `None`: chunked (read through HDF5).
    offset: Option<u64>,
}

/// The header of one tuple file: enough to read any window without HDF5 metadata reads.
#[derive(Debug, Clone, PartialEq)]
pub struct TupleIndex {
    pub path: PathBuf,
    /// The `name` attribute.
    pub name: String,
    /// The `tags` attribute (style tags).
    pub tags: serde_json::Value,
    uniform: Column,
    salient: Column,
    /// `/query/rows`: `[x, y, z, ox, oy, oz, sdf]`, one read per window.
    queries: Column,
    /// `/query/even`: the even table, rows as `/query/rows`.
    even: Column,
    bin_offsets: Vec<u64>,
}

fn invalid(what: impl Into<String>, path: &Path) -> DatasetError {
    DatasetError::Invalid { what: what.into(), path: path.to_path_buf() }
}

fn h5err(action: &str, path: &Path) -> impl FnOnce(hdf5::Error) -> DatasetError {
    let (action, path) = (action.to_string(), path.to_path_buf());
    move |e| DatasetError::Hdf5 { action, message: e.to_string(), path }
}

fn str_attr(file: &hdf5::File, name: &str, path: &Path) -> Result<Option<String>, DatasetError> {
    if !file.attr_names().map_err(h5err("listing the attributes", path))?.iter().any(|n| n == name) {
        return Ok(None);
    }
    let v: VarLenUnicode =
        file.attr(name).and_then(|a| a.read_scalar()).map_err(h5err(&format!("reading attribute {name}"), path))?;
    Ok(Some(v.as_str().to_string()))
}

/// The layout version of an open tuple file (1: files without `schema_version`).
pub(crate) fn schema_version(file: &hdf5::File, path: &Path) -> Result<u32, DatasetError> {
    match str_attr(file, "schema_version", path)? {
        None => Ok(1),
        Some(s) => {
            s.trim().parse().map_err(|_| invalid(format!("attribute schema_version {s:?} is not a number"), path))
        }
    }
}

/// Opens `/name`, checks its dtype and shape (`[rows, width]`, or `[rows]` for width 0) and
/// returns its column.
fn column<T: hdf5::H5Type>(
    file: &hdf5::File,
    name: &'static str,
    width: usize,
    path: &Path,
) -> Result<Column, DatasetError> {
    let ds = file.dataset(name).map_err(|_| invalid(format!("/{name} is missing"), path))?;
    let dtype = ds.dtype().map_err(h5err(&format!("reading the type of /{name}"), path))?;
    if !dtype.is::<T>() {
        return Err(invalid(format!("/{name} is not {}", std::any::type_name::<T>()), path));
    }
    let shape = ds.shape();
    let ok = if width == 0 { shape.len() == 1 } else { shape.len() == 2 && shape[1] == width };
    if !ok {
        let want = if width == 0 { "[N]".to_string() } else { format!("[N, {width}]") };
        return Err(invalid(format!("/{name} has shape {shape:?}, expected {want}"), path));
    }
    let rows = shape[0] as u64;
    let row_bytes = (std::mem::size_of::<T>() * width.max(1)) as u64;
    let offset = ds.offset();
    if offset.is_none() && !ds.is_chunked() && rows > 0 {
        return Err(invalid(format!("/{name} has no storage in the file"), path));
    }
    Ok(Column { name, rows, row_bytes, offset })
}

impl TupleIndex {
    /// Reads and checks the header of the tuple file `path` (see the module docs). Tuples of
    /// an older layout are refused with how to make new ones.
    pub fn open(path: &Path) -> Result<Self, DatasetError> {
        let len = std::fs::metadata(path)
            .map_err(|source| DatasetError::Io {
                action: "opening the tuple",
                cause: source,
                path: path.to_path_buf(),
            })?
            .len();
        let file = crate::h5::open_read(path)?;
        let version = schema_version(&file, path)?;
        if version != SCHEMA_VERSION {
            return Err(DatasetError::OldLayout { found: version, path: path.to_path_buf() });
        }
        let name = str_attr(&file, "name", path)?.unwrap_or_default();
        let tags = match str_attr(&file, "tags", path)? {
            Some(s) => {
                serde_json::from_str(&s).map_err(|e| invalid(format!("attribute tags is not JSON: {e}"), path))?
            }
            None => serde_json::Value::Null,
        };
        let uniform = column::<f32>(&file, "uniform", 7, path)?;
        let salient = column::<f32>(&file, "salient", 7, path)?;
        let queries = column::<f32>(&file, "query/rows", 7, path)?;
        for view in ["query/points", "query/sdf", "query/orientation"] {
            if !file.link_exists(view) {
                return Err(invalid(format!("/{view} is missing"), path));
            }
        }
        let class = column::<u8>(&file, "query/class", 0, path)?;
        let bin = column::<u16>(&file, "query/bin", 0, path)?;
        let counts = column::<u64>(&file, "query/bin_counts", 0, path)?;
        let bin_counts: Vec<u64> = file
            .dataset("query/bin_counts")
            .and_then(|d| d.read_raw())
            .map_err(h5err("reading /query/bin_counts", path))?;
        let even = column::<f32>(&file, "query/even", 7, path)?;
        let q = queries.rows;
        for c in [&class, &bin] {
            if c.rows != q {
                return Err(invalid(format!("/{} has {} rows, /query/rows {q}", c.name, c.rows), path));
            }
        }
        if uniform.rows == 0 || salient.rows == 0 || q == 0 {
            return Err(invalid(
                format!(
                    "nothing to train on: {} uniform, {} salient rows, {q} queries (a bald or empty hairstyle?)",
                    uniform.rows, salient.rows
                ),
                path,
            ));
        }
        let bin_offsets = crate::layout::running_counts(&bin_counts).unwrap_or_default();
        if bin_counts.len() < 2 || bin_offsets.last() != Some(&q) {
            return Err(invalid(
                format!(
                    "/query/bin_counts ({} bins) does not count the {q} queries in at least one hair bin and the bust's",
                    bin_counts.len()
                ),
                path,
            ));
        }
        let filled = crate::layout::filled_hair_bins(&bin_offsets).len() as u64;
        if (filled == 0) != (even.rows == 0) || (filled > 0 && !even.rows.is_multiple_of(filled)) {
            return Err(invalid(
                format!("/query/even has {} rows, not whole rounds of the {filled} non-empty hair bins", even.rows),
                path,
            ));
        }
        for c in [&uniform, &salient, &queries, &class, &bin, &counts, &even] {
            if let Some(at) = c.offset {
                let end = at + c.rows * c.row_bytes;
                if end > len {
                    return Err(invalid(
                        format!("truncated: /{} ends at byte {end}, the file has {len} bytes", c.name),
                        path,
                    ));
                }
            }
        }
        Ok(Self { path: path.to_path_buf(), name, tags, uniform, salient, queries, even, bin_offsets })
    }

    /// Rows of `/uniform`.
    pub fn uniform_rows(&self) -> usize {
        self.uniform.rows as usize
    }

    /// Rows of `/salient`.
    pub fn salient_rows(&self) -> usize {
        self.salient.rows as usize
    }

    /// Running bin counts ([`RowSource::bin_offsets`]).
    pub fn bin_offsets(&self) -> &[u64] {
        &self.bin_offsets
    }

    /// Rows of the even table.
    pub fn even_rows(&self) -> usize {
        self.even.rows as usize
    }

    /// Whether every array is stored contiguously (uncompressed): windows are then `pread`s.
    pub fn is_contiguous(&self) -> bool {
        [&self.uniform, &self.salient, &self.queries, &self.even].iter().all(|c| c.offset.is_some() || c.rows == 0)
    }

    /// Opens the file for window reads.
    pub fn reader(&self) -> Result<WindowReader<'_>, DatasetError> {
        let file = std::fs::File::open(&self.path).map_err(|source| DatasetError::Io {
            action: "opening the tuple",
            cause: source,
            path: self.path.clone(),
        })?;
        // Windows are random: no read-ahead past them.
        #[cfg(target_os = "linux")]
        {
            use std::os::fd::AsRawFd;
            // SAFETY: a valid open descriptor; advice only.
            unsafe { libc::posix_fadvise(file.as_raw_fd(), 0, 0, libc::POSIX_FADV_RANDOM) };
        }
        let h5 = if self.is_contiguous() { None } else { Some(crate::h5::open_read(&self.path)?) };
        Ok(WindowReader { index: self, file, h5 })
    }
}

/// An open tuple file reading windows ([`TupleIndex::reader`]).
pub struct WindowReader<'a> {
    index: &'a TupleIndex,
    file: std::fs::File,
    h5: Option<hdf5::File>,
}

impl WindowReader<'_> {
    /// Appends rows `start..start + len` of `column` (rows of `T`, `row_bytes` each) to `out`.
    fn read<T: bytemuck::Pod + hdf5::H5Type>(
        &mut self,
        column: &Column,
        start: usize,
        len: usize,
        out: &mut Vec<T>,
    ) -> Result<(), DatasetError> {
        let path = &self.index.path;
        if (start + len) as u64 > column.rows {
            return Err(invalid(
                format!("window {start}..{} is past the {} rows of /{}", start + len, column.rows, column.name),
                path,
            ));
        }
        if len == 0 {
            return Ok(());
        }
        let per_row = column.row_bytes as usize / std::mem::size_of::<T>();
        match column.offset {
            Some(offset) => {
                let at = out.len();
                out.resize(at + len * per_row, T::zeroed());
                let bytes: &mut [u8] = bytemuck::cast_slice_mut(&mut out[at..]);
                read_exact_at(&self.file, bytes, offset + start as u64 * column.row_bytes).map_err(|source| {
                    DatasetError::Io { action: "reading a window", cause: source, path: path.clone() }
                })?;
                BYTES_READ.fetch_add(bytes.len() as u64, Ordering::Relaxed);
            }
            None => {
                let file = self.h5.as_ref().ok_or_else(|| invalid("the file is not open through HDF5", path))?;
                let ds = file.dataset(column.name).map_err(h5err(&format!("opening /{}", column.name), path))?;
                let values: Vec<T> = if per_row == 1 && ds.ndim() == 1 {
                    ds.read_slice_1d::<T, _>(start..start + len).map(|a| a.into_raw_vec_and_offset().0)
                } else {
                    ds.read_slice_2d::<T, _>(ndarray::s![start..start + len, ..])
                        .map(|a| a.as_standard_layout().iter().copied().collect())
                }
                .map_err(h5err(&format!("reading a window of /{}", column.name), path))?;
                BYTES_READ.fetch_add((values.len() * std::mem::size_of::<T>()) as u64, Ordering::Relaxed);
                out.extend(values);
            }
        }
        Ok(())
    }
}

impl WindowReader<'_> {
    /// Appends rows `start..start + len` of the `[N, W]` f32 `column` to `out`.
    fn read_rows<const W: usize>(
        &mut self,
        column: &Column,
        start: usize,
        len: usize,
        out: &mut Vec<[f32; W]>,
    ) -> Result<(), DatasetError> {
        let mut flat: Vec<f32> = Vec::with_capacity(len * W);
        self.read(column, start, len, &mut flat)?;
        out.extend(flat.chunks_exact(W).map(|r| std::array::from_fn(|k| r[k])));
        Ok(())
    }
}

#[cfg(unix)]
fn read_exact_at(file: &std::fs::File, buf: &mut [u8], at: u64) -> std::io::Result<()> {
    std::os::unix::fs::FileExt::read_exact_at(file, buf, at)
}

#[cfg(not(unix))]
fn read_exact_at(file: &std::fs::File, buf: &mut [u8], at: u64) -> std::io::Result<()> {
    use std::io::{Read, Seek, SeekFrom};
    let mut f = file;
    f.seek(SeekFrom::Start(at))?;
    f.read_exact(buf)
}

impl RowSource for WindowReader<'_> {
    fn uniform_rows(&self) -> usize {
        self.index.uniform_rows()
    }
    fn salient_rows(&self) -> usize {
        self.index.salient_rows()
    }
    fn bin_offsets(&self) -> &[u64] {
        &self.index.bin_offsets
    }
    fn even_rows(&self) -> usize {
        self.index.even_rows()
    }
    fn read_uniform(&mut self, start: usize, len: usize, out: &mut Vec<[f32; 7]>) -> Result<(), DatasetError> {
        let c = self.index.uniform;
        self.read_rows(&c, start, len, out)
    }
    fn read_salient(&mut self, start: usize, len: usize, out: &mut Vec<[f32; 7]>) -> Result<(), DatasetError> {
        let c = self.index.salient;
        self.read_rows(&c, start, len, out)
    }
    fn read_queries(&mut self, start: usize, len: usize, out: &mut QueryRows) -> Result<(), DatasetError> {
        let c = self.index.queries;
        self.read_query_rows(&c, start, len, out)
    }
    fn read_even(&mut self, start: usize, len: usize, out: &mut QueryRows) -> Result<(), DatasetError> {
        let c = self.index.even;
        self.read_query_rows(&c, start, len, out)
    }
}

impl WindowReader<'_> {
    /// Appends rows `start..start + len` of a `[N, 7]` query-row column to `out`.
    fn read_query_rows(
        &mut self,
        column: &Column,
        start: usize,
        len: usize,
        out: &mut QueryRows,
    ) -> Result<(), DatasetError> {
        let mut flat: Vec<f32> = Vec::with_capacity(len * 7);
        self.read(column, start, len, &mut flat)?;
        out.extend_rows(&flat);
        Ok(())
    }
}

/// An arranged in-memory tuple as a [`RowSource`].
#[derive(Debug, Clone, Copy)]
pub struct TupleRows<'a> {
    tuple: &'a Tuple,
}

impl<'a> TupleRows<'a> {
    /// The rows of `tuple`, which must be in the layout ([`Tuple::arrange`]).
    pub fn new(tuple: &'a Tuple) -> Result<Self, DatasetError> {
        if !tuple.queries.is_arranged() {
            return Err(DatasetError::Invalid {
                what: format!("the queries of {:?} are not in the sampling layout (Tuple::arrange)", tuple.info.name),
                path: PathBuf::new(),
            });
        }
        Ok(Self { tuple })
    }
}

fn window<'a, T: Clone>(rows: &'a [T], start: usize, len: usize, what: &str) -> Result<&'a [T], DatasetError> {
    rows.get(start..start + len).ok_or_else(|| DatasetError::Invalid {
        what: format!("window {start}..{} is past the {} rows of {what}", start + len, rows.len()),
        path: PathBuf::new(),
    })
}

impl RowSource for TupleRows<'_> {
    fn uniform_rows(&self) -> usize {
        self.tuple.uniform.len()
    }
    fn salient_rows(&self) -> usize {
        self.tuple.salient.len()
    }
    fn bin_offsets(&self) -> &[u64] {
        &self.tuple.queries.bin_offsets
    }
    fn even_rows(&self) -> usize {
        self.tuple.queries.even.len()
    }
    fn read_uniform(&mut self, start: usize, len: usize, out: &mut Vec<[f32; 7]>) -> Result<(), DatasetError> {
        out.extend_from_slice(window(&self.tuple.uniform, start, len, "the uniform cloud")?);
        Ok(())
    }
    fn read_salient(&mut self, start: usize, len: usize, out: &mut Vec<[f32; 7]>) -> Result<(), DatasetError> {
        out.extend_from_slice(window(&self.tuple.salient, start, len, "the salient cloud")?);
        Ok(())
    }
    fn read_queries(&mut self, start: usize, len: usize, out: &mut QueryRows) -> Result<(), DatasetError> {
        let q = &self.tuple.queries;
        out.points.extend_from_slice(window(&q.points, start, len, "the queries")?);
        out.sdf.extend_from_slice(window(&q.sdf, start, len, "the queries")?);
        out.orientation.extend_from_slice(window(&q.orientation, start, len, "the queries")?);
        Ok(())
    }
    fn read_even(&mut self, start: usize, len: usize, out: &mut QueryRows) -> Result<(), DatasetError> {
        out.extend_rows(bytemuck::cast_slice(window(&self.tuple.queries.even, start, len, "the even table")?));
        Ok(())
    }
}

/// A tuple of a dataset that cannot be trained on, and why.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BadTuple {
    pub name: String,
    pub path: PathBuf,
    pub reason: String,
}

/// The headers of a split of the dataset in `dir` (`dir/manifest.json`; every split when
/// `split` is `None`), in manifest order: the good ones with their manifest tags (which win
/// over the file's: they are what splits and evaluation use), and every bad one with its
/// reason. `progress` is told each tuple checked.
pub fn index_dataset(
    dir: &Path,
    split: Option<Split>,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<(Vec<TupleIndex>, Vec<BadTuple>), DatasetError> {
    let manifest = Manifest::load(&dir.join("manifest.json"))?;
    let entries: Vec<_> = manifest.entries.iter().filter(|e| split.is_none_or(|s| e.split == s)).collect();
    let (mut good, mut bad) = (Vec::new(), Vec::new());
    for (k, e) in entries.iter().enumerate() {
        let path = dir.join(&e.file);
        match TupleIndex::open(&path) {
            Ok(mut index) => {
                if index.name.is_empty() {
                    index.name = e.name.clone();
                }
                if !e.tags.is_null() {
                    index.tags = e.tags.clone();
                }
                good.push(index);
            }
            Err(err) => bad.push(BadTuple { name: e.name.clone(), path, reason: err.to_string() }),
        }
        progress(k + 1, entries.len());
    }
    Ok((good, bad))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::h5::{read_tuple, write_tuple, Parts};
    use crate::tuple::{Queries, TupleInfo};

    /// A tuple of `n` rows per array (large enough for the raw-write path), arranged.
    fn tuple(n: usize) -> Tuple {
        let mut q = Queries::default();
        for i in 0..n {
            let bin = (i * 7 % 9) as u16; // bins 0..8, 8 the bust's
            q.points.push([i as f32, 1.0, 2.0]);
            q.sdf.push(i as f32 * 1e-3);
            q.orientation.push([0.0, -1.0, i as f32]);
            q.class.push(u8::from(bin < 8));
            q.bin.push(bin);
        }
        let mut t = Tuple {
            info: TupleInfo { name: "w".into(), tags: serde_json::json!({"curl": "wavy"}), ..Default::default() },
            uniform: (0..n).map(|i| [i as f32, 0.0, 0.0, 0.0, 0.0, 1.0, f32::from(i % 3 == 0)]).collect(),
            salient: (0..n / 2).map(|i| [0.0, i as f32, 0.0, 1.0, 0.0, 0.0, 1.0]).collect(),
            queries: q,
            mesh_vertices: vec![[0.0; 3]; 3],
            mesh_faces: vec![[0, 1, 2]],
        };
        t.queries.arrange(8, 9).unwrap();
        t
    }

    /// Windows read from the file equal the same rows of the whole tuple, and exactly their
    /// bytes are read: never outside the window (uncompressed); compressed files read the
    /// same rows through HDF5.
    #[test]
    fn windows_read_their_rows_and_only_their_bytes() {
        let dir = tempfile::tempdir().unwrap();
        let t = tuple(60_000);
        for level in [0u8, 3] {
            let p = dir.path().join(format!("t{level}.h5"));
            write_tuple(&p, &t, level).unwrap();
            let whole = read_tuple(&p, Parts::ALL).unwrap();
            assert_eq!(whole, t);
            let index = TupleIndex::open(&p).unwrap();
            assert_eq!(index.is_contiguous(), level == 0);
            assert_eq!((index.uniform_rows(), index.salient_rows()), (60_000, 30_000));
            assert_eq!(index.bin_offsets(), &t.queries.bin_offsets[..]);
            assert_eq!(index.tags, serde_json::json!({"curl": "wavy"}));
            let mut r = index.reader().unwrap();
            let mut mem = TupleRows::new(&t).unwrap();
            for (start, len) in [(0, 1), (123, 4096), (59_000, 1000), (17, 0)] {
                let before = bytes_read();
                let (mut a, mut b) = (Vec::new(), Vec::new());
                r.read_uniform(start, len, &mut a).unwrap();
                let read = bytes_read() - before;
                mem.read_uniform(start, len, &mut b).unwrap();
                assert_eq!(a, b);
                assert_eq!(a, t.uniform[start..start + len]);
                if level == 0 {
                    // Other tests may read at the same time: at least ours, and exact when alone.
                    assert!(read >= (len * 28) as u64, "{read}");
                }
                let (mut qa, mut qb) = (QueryRows::default(), QueryRows::default());
                r.read_queries(start, len, &mut qa).unwrap();
                mem.read_queries(start, len, &mut qb).unwrap();
                assert_eq!(qa, qb);
                assert_eq!(qa.sdf, t.queries.sdf[start..start + len]);
            }
            // The even table: whole rounds, read as they are in memory.
            assert_eq!(index.even_rows(), t.queries.even.len());
            assert_eq!(index.even_rows() % 8, 0);
            let (mut ea, mut eb) = (QueryRows::default(), QueryRows::default());
            r.read_even(16, 40, &mut ea).unwrap();
            mem.read_even(16, 40, &mut eb).unwrap();
            assert_eq!(ea, eb);
            assert_eq!(ea.sdf, t.queries.even[16..56].iter().map(|r| r[6]).collect::<Vec<_>>());
            let mut s = Vec::new();
            r.read_salient(29_999, 1, &mut s).unwrap();
            assert_eq!(s, t.salient[29_999..]);
            let e = r.read_uniform(59_999, 2, &mut s).unwrap_err().to_string();
            assert!(e.contains("past the 60000 rows") && e.contains(&format!("t{level}.h5")), "{e}");
        }
    }

    #[test]
    fn the_byte_count_of_a_window_is_exact() {
        let dir = tempfile::tempdir().unwrap();
        let t = tuple(60_000);
        let p = dir.path().join("t.h5");
        write_tuple(&p, &t, 0).unwrap();
        let index = TupleIndex::open(&p).unwrap();
        let mut r = index.reader().unwrap();
        // Retried in case another test reads at the same moment.
        let exact = (0..20).any(|_| {
            let before = bytes_read();
            let mut q = QueryRows::default();
            r.read_queries(100, 1000, &mut q).unwrap();
            bytes_read() - before == 1000 * (12 + 4 + 12)
        });
        assert!(exact);
    }

    #[test]
    fn truncated_old_and_broken_tuples_are_refused_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let t = tuple(60_000);
        let p = dir.path().join("t.h5");
        write_tuple(&p, &t, 0).unwrap();
        // Truncated: HDF5 or the length check refuses it, naming the file.
        let cut = dir.path().join("cut.h5");
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
        let e = TupleIndex::open(&cut).unwrap_err().to_string();
        assert!(e.contains("cut.h5"), "{e}");
        // An old layout: no schema_version.
        let old = dir.path().join("old.h5");
        std::fs::copy(&p, &old).unwrap();
        hdf5::File::open_rw(&old).unwrap().delete_attr("schema_version").unwrap();
        let e = TupleIndex::open(&old).unwrap_err();
        assert!(matches!(e, DatasetError::OldLayout { found: 1, .. }), "{e}");
        let e = e.to_string();
        assert!(e.contains("hairtool synth") && e.contains("old.h5"), "{e}");
        // Layout 2 (the query arrays stored apart, no /query/rows) and 3 (queries grouped by
        // bin, no even table): refused by their version.
        for found in [2u32, 3] {
            let older = dir.path().join(format!("layout{found}.h5"));
            std::fs::copy(&p, &older).unwrap();
            {
                let f = hdf5::File::open_rw(&older).unwrap();
                f.delete_attr("schema_version").unwrap();
                let v: VarLenUnicode = found.to_string().parse().unwrap();
                f.new_attr::<VarLenUnicode>().create("schema_version").unwrap().write_scalar(&v).unwrap();
            }
            let e = TupleIndex::open(&older).unwrap_err();
            assert!(matches!(e, DatasetError::OldLayout { found: f, .. } if f == found), "{e}");
            let e = e.to_string();
            assert!(
                e.contains(&format!("layout {found}, training reads layout 4")) && e.contains("hairtool synth"),
                "{e}"
            );
        }
        // An even table that is not whole rounds of the hair bins.
        let odd = dir.path().join("odd.h5");
        let mut bad = t.clone();
        bad.queries.even.pop();
        write_tuple(&odd, &bad, 0).unwrap_err();
        std::fs::copy(&p, &odd).unwrap();
        {
            let f = hdf5::File::open_rw(&odd).unwrap();
            f.unlink("query/even").unwrap();
            f.new_dataset_builder().with_data(&ndarray::Array2::<f32>::zeros((7, 7))).create("query/even").unwrap();
        }
        let e = TupleIndex::open(&odd).unwrap_err().to_string();
        assert!(e.contains("/query/even has 7 rows") && e.contains("8 non-empty hair bins"), "{e}");
        // Not HDF5, missing.
        let junk = dir.path().join("junk.h5");
        std::fs::write(&junk, b"not hdf5 at all").unwrap();
        assert!(TupleIndex::open(&junk).unwrap_err().to_string().contains("junk.h5"));
        assert!(TupleIndex::open(&dir.path().join("none.h5")).unwrap_err().to_string().contains("none.h5"));
        // Unarranged in memory.
        let mut u = t.clone();
        u.queries.bin_offsets.clear();
        assert!(TupleRows::new(&u).is_err());
    }

    #[test]
    fn a_dataset_index_lists_every_bad_tuple_with_its_reason() {
        let dir = tempfile::tempdir().unwrap();
        let t = tuple(2000);
        let mut entries = Vec::new();
        for name in ["a", "b", "c"] {
            let file = PathBuf::from("tuples").join(format!("{name}.h5"));
            write_tuple(&dir.path().join(&file), &t, 0).unwrap();
            entries.push(crate::manifest::ManifestEntry {
                name: name.into(),
                file,
                source: String::new(),
                split: Split::Train,
                tags: serde_json::json!({"curl": "curly"}),
                counts: serde_json::Value::Null,
            });
        }
        std::fs::write(dir.path().join("tuples/b.h5"), b"broken").unwrap();
        std::fs::remove_file(dir.path().join("tuples/c.h5")).unwrap();
        let m = Manifest { entries, ..Manifest::default() };
        m.save(&dir.path().join("manifest.json")).unwrap();
        let (good, bad) = index_dataset(dir.path(), Some(Split::Train), &|_, _| {}).unwrap();
        assert_eq!(good.len(), 1);
        assert_eq!(good[0].tags, serde_json::json!({"curl": "curly"}), "the manifest's tags win");
        assert_eq!(bad.iter().map(|b| b.name.as_str()).collect::<Vec<_>>(), ["b", "c"]);
        assert!(bad.iter().all(|b| b.reason.contains(&format!("{}.h5", b.name))), "{bad:?}");
        let (_, none) = index_dataset(dir.path(), Some(Split::Test), &|_, _| {}).unwrap();
        assert!(none.is_empty());
    }
}
