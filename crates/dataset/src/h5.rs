//! Writing and reading a [`Tuple`] as one HDF5 file (schema in the crate docs).

use std::path::{Path, PathBuf};

use hdf5::types::VarLenUnicode;
use hdf5_metno as hdf5;

use crate::tuple::{Queries, Tuple, TupleInfo};

/// What went wrong with a tuple file. The path comes last; a cause is printed in the message and
/// is not also the error's `source`, so a chain of messages says it once.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error("HDF5 {action} failed: {message}, in {path}")]
    Hdf5 { action: String, message: String, path: PathBuf },
    #[error("{what}, in {path}")]
    Invalid { what: String, path: PathBuf },
    #[error("{action} failed: {cause}, in {path}")]
    Io { action: &'static str, cause: std::io::Error, path: PathBuf },
    #[error(
        "the tuple is in layout {found}, training reads layout {}: rerun `hairtool synth` with the same inputs \
         and output folder (it makes tuples of older layouts again), in {path}",
        crate::layout::SCHEMA_VERSION
    )]
    OldLayout { found: u32, path: PathBuf },
}

/// Which arrays [`read_tuple`] loads (the mesh is large and the trainer does not need it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Parts {
    pub clouds: bool,
    pub queries: bool,
    pub mesh: bool,
}

impl Parts {
    pub const ALL: Parts = Parts { clouds: true, queries: true, mesh: true };
    /// Clouds and queries: what training reads.
    pub const TRAINING: Parts = Parts { clouds: true, queries: true, mesh: false };
    pub const INFO: Parts = Parts { clouds: false, queries: false, mesh: false };
}

fn h5err(action: impl Into<String>, path: &Path) -> impl FnOnce(hdf5::Error) -> DatasetError + '_ {
    let action = action.into();
    move |e| DatasetError::Hdf5 { action, message: e.to_string(), path: path.to_path_buf() }
}

fn flat<const N: usize, T: Copy>(rows: &[[T; N]]) -> &[T] {
    // SAFETY-free: arrays of arrays are contiguous; use the stable slice flattening.
    rows.as_flattened()
}

/// Bytes of a dataset left for [`write_raw`]: its contiguous storage starts at `offset` in the
/// file.
struct Raw<'a> {
    offset: u64,
    bytes: &'a [u8],
}

/// Datasets at least this large (uncompressed) are written by [`write_raw`].
const RAW_MIN_BYTES: usize = 1 << 20;

/// Rows per chunk of compressed datasets: a training window reads and inflates whole chunks,
/// so they are small (8 192 rows: 224 KiB of `/uniform` or `/query/rows`).
pub const CHUNK_ROWS: usize = 8192;

/// Creates `/name` with the data `values` of shape `shape`. Large uncompressed datasets get
/// their file space at once (no fill) and are left in `raw` for [`write_raw`]; the rest is
/// written through HDF5.
fn write_dataset<'a, T: hdf5::H5Type + bytemuck::Pod>(
    group: &hdf5::Group,
    name: &str,
    values: &'a [T],
    shape: &[usize],
    compression: u8,
    raw: &mut Vec<Raw<'a>>,
    path: &Path,
) -> Result<(), DatasetError> {
    let bytes: &[u8] = bytemuck::cast_slice(values);
    let rows = shape.first().copied().unwrap_or(0);
    if compression == 0 && bytes.len() >= RAW_MIN_BYTES {
        let ds = group
            .new_dataset_builder()
            .obj_track_times(false)
            .alloc_time(Some(hdf5::plist::dataset_create::AllocTime::Early))
            .fill_time(hdf5::plist::dataset_create::FillTime::Never)
            .empty::<T>()
            .shape(shape)
            .create(name)
            .map_err(h5err(format!("creating /{name}"), path))?;
        if let Some(offset) = ds.offset() {
            raw.push(Raw { offset, bytes });
            return Ok(());
        }
        // No contiguous storage after all: through HDF5.
        return ds.write_raw(values).map_err(h5err(format!("writing /{name}"), path));
    }
    let mut b = group.new_dataset_builder().obj_track_times(false);
    if compression > 0 && rows > CHUNK_ROWS {
        let mut chunk = shape.to_vec();
        chunk[0] = CHUNK_ROWS;
        b = b.chunk(chunk).deflate(compression);
    }
    let view = ndarray::ArrayView::from_shape(shape, values)
        .map_err(|e| DatasetError::Invalid { what: format!("cannot shape {name}: {e}"), path: path.to_path_buf() })?;
    b.with_data(&view).create(name).map_err(h5err(format!("writing /{name}"), path))?;
    Ok(())
}

fn write_2d<'a, T: hdf5::H5Type + bytemuck::Pod, const N: usize>(
    group: &hdf5::Group,
    name: &str,
    rows: &'a [[T; N]],
    compression: u8,
    raw: &mut Vec<Raw<'a>>,
    path: &Path,
) -> Result<(), DatasetError> {
    write_dataset(group, name, flat(rows), &[rows.len(), N], compression, raw, path)
}

fn write_1d<'a, T: hdf5::H5Type + bytemuck::Pod>(
    group: &hdf5::Group,
    name: &str,
    values: &'a [T],
    compression: u8,
    raw: &mut Vec<Raw<'a>>,
    path: &Path,
) -> Result<(), DatasetError> {
    write_dataset(group, name, values, &[values.len()], compression, raw, path)
}

/// File offsets (and sizes) of direct writes are multiples of this; HDF5 aligns the large
/// datasets to it.
const DIRECT_ALIGN: usize = 4096;

/// [`write_raw`] without positioned or direct I/O: one piece after the other.
#[cfg(not(unix))]
fn write_raw(path: &Path, raw: &[Raw<'_>], _parallel: bool) -> Result<(), DatasetError> {
    use std::io::{Seek, SeekFrom, Write};
    let io = |action: &'static str| move |cause| DatasetError::Io { action, cause, path: path.to_path_buf() };
    let mut file = std::fs::OpenOptions::new().write(true).open(path).map_err(io("reopening the file"))?;
    for r in raw {
        file.seek(SeekFrom::Start(r.offset)).map_err(io("writing the arrays"))?;
        file.write_all(r.bytes).map_err(io("writing the arrays"))?;
    }
    Ok(())
}

/// A block of a direct-I/O buffer (the memory must be aligned too).
#[derive(Clone, Copy)]
#[repr(C, align(4096))]
struct Block([u8; DIRECT_ALIGN]);

/// Writes the large datasets' bytes into their storage once HDF5 has closed the file, in
/// parallel pieces, with direct I/O (`O_DIRECT`, through an aligned bounce buffer) where the
/// file system allows it. A full tuple is 120 MB: through the page cache on one thread that
/// took 0.03–0.3 s (0.3 s whenever the kernel had to find fresh pages), direct 0.05 s; it also
/// keeps a long run's output from filling the page cache. Unaligned tails, and everything when
/// the file system refuses direct I/O, go through the page cache. The datasets are
/// native-typed, so their file bytes are their memory bytes.
/// `parallel`: the pieces go out on rayon's threads (else one after the other, for a caller
/// that is a thread of its own beside busy rayon threads).
#[cfg(unix)]
fn write_raw(path: &Path, raw: &[Raw<'_>], parallel: bool) -> Result<(), DatasetError> {
    use rayon::prelude::*;
    use std::os::unix::fs::FileExt;
    #[cfg(target_os = "linux")]
    use std::os::unix::fs::OpenOptionsExt;
    if raw.is_empty() {
        return Ok(());
    }
    let io = |action: &'static str| move |cause| DatasetError::Io { action, cause, path: path.to_path_buf() };
    let file = std::fs::OpenOptions::new().write(true).open(path).map_err(io("reopening the file"))?;
    #[cfg(target_os = "linux")]
    let direct = std::fs::OpenOptions::new().write(true).custom_flags(libc::O_DIRECT).open(path).ok();
    #[cfg(not(target_os = "linux"))]
    let direct: Option<std::fs::File> = None;
    const PIECE: usize = 1024 * DIRECT_ALIGN; // 4 MiB
    let pieces: Vec<(u64, &[u8])> = raw
        .iter()
        .flat_map(|r| r.bytes.chunks(PIECE).enumerate().map(move |(k, c)| (r.offset + (k * PIECE) as u64, c)))
        .collect();
    let write = |bounce: &mut Vec<Block>, &(at, bytes): &(u64, &[u8])| {
        let aligned = if at % DIRECT_ALIGN as u64 == 0 { bytes.len() / DIRECT_ALIGN * DIRECT_ALIGN } else { 0 };
        let mut done = 0;
        if let (Some(d), true) = (&direct, aligned > 0) {
            // SAFETY: `Block` is `repr(C)` around a byte array, so the blocks are
            // `bounce.len() · DIRECT_ALIGN` initialised, contiguous bytes.
            let buf: &mut [u8] = unsafe {
                std::slice::from_raw_parts_mut(bounce.as_mut_ptr().cast::<u8>(), bounce.len() * DIRECT_ALIGN)
            };
            buf[..aligned].copy_from_slice(&bytes[..aligned]);
            // A refusal (e.g. stricter alignment) falls back to the page cache.
            if d.write_all_at(&buf[..aligned], at).is_ok() {
                done = aligned;
            }
        }
        file.write_all_at(&bytes[done..], at + done as u64)
    };
    let bounce = || vec![Block([0; DIRECT_ALIGN]); PIECE / DIRECT_ALIGN];
    if parallel {
        pieces.par_iter().try_for_each_init(bounce, write)
    } else {
        let mut buf = bounce();
        pieces.iter().try_for_each(|piece| write(&mut buf, piece))
    }
    .map_err(io("writing the arrays"))
}

fn write_str_attr(loc: &hdf5::Location, name: &str, value: &str, path: &Path) -> Result<(), DatasetError> {
    let v: VarLenUnicode = value.parse().map_err(|e| DatasetError::Invalid {
        what: format!("attribute {name} is not valid text: {e:?}"),
        path: path.to_path_buf(),
    })?;
    loc.new_attr::<VarLenUnicode>()
        .shape(())
        .create(name)
        .and_then(|a| a.write_scalar(&v))
        .map_err(h5err(format!("writing attribute {name}"), path))
}

fn read_str_attr(loc: &hdf5::Location, name: &str, path: &Path) -> Result<String, DatasetError> {
    let a = loc.attr(name).map_err(h5err(format!("reading attribute {name}"), path))?;
    let v: VarLenUnicode = a.read_scalar().map_err(h5err(format!("reading attribute {name}"), path))?;
    Ok(v.as_str().to_string())
}

/// Creates the folder `path` goes into.
fn create_parent(path: &Path) -> Result<(), DatasetError> {
    match path.parent().filter(|d| !d.as_os_str().is_empty()) {
        Some(dir) => std::fs::create_dir_all(dir).map_err(|cause| DatasetError::Io {
            action: "creating the output folder",
            cause,
            path: dir.to_path_buf(),
        }),
        None => Ok(()),
    }
}

/// The temporary name a tuple is written under before the rename.
pub fn temp_path(path: &Path) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp{}", std::process::id()))
}

/// The process id in a temporary name of [`temp_path`] (`.NAME.tmpPID`).
fn temp_pid(name: &str) -> Option<u32> {
    let rest = name.strip_prefix('.')?;
    let at = rest.rfind(".tmp")?;
    rest[at + 4..].parse().ok().filter(|_| at > 0)
}

/// Whether process `pid` is alive. A pid reused by another process keeps a stale file until
/// that process ends: never a live writer's file removed.
#[cfg(target_os = "linux")]
fn writer_alive(pid: u32) -> bool {
    Path::new(&format!("/proc/{pid}")).exists()
}

#[cfg(not(target_os = "linux"))]
fn writer_alive(_pid: u32) -> bool {
    true
}

/// Removes the temporary files ([`temp_path`]) in `dir` whose writer is gone — a run killed
/// with SIGKILL cannot remove its own — and returns them; files of live writers (this process
/// or another, e.g. another shard writing into the same folder) are left alone.
pub fn remove_stale_temporaries(dir: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    let io = |cause| DatasetError::Io {
        action: "listing the folder for stale temporary files",
        cause,
        path: dir.to_path_buf(),
    };
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(io(e)),
    };
    let mut removed = Vec::new();
    for entry in entries {
        let entry = entry.map_err(io)?;
        let name = entry.file_name().to_string_lossy().into_owned();
        let Some(pid) = temp_pid(&name) else { continue };
        if pid == std::process::id() || writer_alive(pid) {
            continue;
        }
        let path = entry.path();
        match std::fs::remove_file(&path) {
            Ok(()) => removed.push(path),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(cause) => return Err(DatasetError::Io { action: "removing a stale temporary file", cause, path }),
        }
    }
    removed.sort();
    Ok(removed)
}

/// Writes `tuple` to `path` atomically (its `info.seconds` is not stored: timings would make
/// the bytes differ between identical runs): to a temporary file in the same folder, flushed and
/// closed, then renamed. A killed run leaves at most a `.NAME.tmpPID` file, never a `.h5` that
/// looks finished. `compression` is the gzip level of the large arrays (0 = none).
pub fn write_tuple(path: &Path, tuple: &Tuple, compression: u8) -> Result<(), DatasetError> {
    TupleWriter::create(path)?.finish(tuple, compression)
}

/// Creates a tuple file with the options every tuple is written with.
fn create_file(path: &Path) -> Result<hdf5::File, DatasetError> {
    // No object timestamps: the same tuple gives the same bytes. No file lock: see
    // [`open_read`]; a temporary file's name carries its writer's pid, so no one else opens it.
    hdf5::File::with_options()
        .with_fcpl(|p| p.obj_track_times(false))
        .with_fapl(|p| p.alignment(RAW_MIN_BYTES as u64, DIRECT_ALIGN as u64).file_locking(false))
        .create(path)
        .map_err(h5err("creating the file", path))
}

/// Opens a tuple (or any HDF5 file hairtool reads) read-only, without HDF5's file lock.
///
/// A finished tuple is never written again (writers write a temporary file and rename it), so
/// the lock protects nothing, and it fails where users keep datasets: `flock` is refused on
/// many NFS and Lustre mounts, and a lock stays held by any child process that inherited the
/// descriptor (HDF5 opens files without `O_CLOEXEC`), so a reader beside a `spawn` would see
/// "unable to lock file, errno = 11".
pub fn open_read(path: &Path) -> Result<hdf5::File, DatasetError> {
    hdf5::File::with_options().with_fapl(|p| p.file_locking(false)).open(path).map_err(h5err("opening the file", path))
}

/// The rows of `/query/rows`: `[x, y, z, ox, oy, oz, sdf]` per query, so that a training
/// window of one bin is one read instead of three (on a cold disk a draw is bound by the
/// number of reads, not their bytes: [`crate::window`]).
pub fn pack_queries(q: &Queries, path: &Path) -> Result<Vec<[f32; 7]>, DatasetError> {
    let n = q.len();
    let lens = [q.sdf.len(), q.orientation.len(), q.class.len(), q.bin.len()];
    if lens.iter().any(|&l| l != n) {
        return Err(DatasetError::Invalid {
            what: format!("query arrays disagree in length: points {n}, sdf/orientation/class/bin {lens:?}"),
            path: path.to_path_buf(),
        });
    }
    Ok((0..n)
        .map(|i| {
            let (p, o) = (q.points[i], q.orientation[i]);
            [p[0], p[1], p[2], o[0], o[1], o[2], q.sdf[i]]
        })
        .collect())
}

/// `/query/NAME` as an HDF5 virtual dataset over the columns `cols` of `/query/rows` (the
/// same file, `"."`): readers that ask for the points, orientations or signed distances by
/// name (h5py, the schema's users) get them without a second copy on disk. `matrix`: shape
/// `[n, cols.len()]`, else `[n]`.
fn write_column_view(
    group: &hdf5::Group,
    name: &str,
    n: usize,
    cols: std::ops::Range<usize>,
    matrix: bool,
    path: &Path,
) -> Result<(), DatasetError> {
    let shape: Vec<usize> = if matrix { vec![n, cols.len()] } else { vec![n] };
    let mut b = group.new_dataset_builder().obj_track_times(false).empty::<f32>().shape(shape.clone());
    if n > 0 {
        b = b.virtual_map(".", "/query/rows", [n, 7], (.., cols), shape, ..);
    }
    b.create(name).map_err(h5err(format!("creating /query/{name}"), path))?;
    Ok(())
}

/// Everything of a tuple file after `/uniform`, then the file closed; the large arrays are
/// left in `raw`.
fn write_rest<'a>(
    file: hdf5::File,
    t: &'a Tuple,
    packed: &'a [[f32; 7]],
    compression: u8,
    raw: &mut Vec<Raw<'a>>,
    path: &Path,
) -> Result<(), DatasetError> {
    let root: &hdf5::Group = &file;
    write_2d(root, "salient", &t.salient, compression, raw, path)?;
    let q =
        root.create_group_builder().obj_track_times(false).create("query").map_err(h5err("creating /query", path))?;
    let n = t.queries.len();
    if packed.len() != n {
        return Err(DatasetError::Invalid {
            what: format!("{} packed query rows for {n} queries", packed.len()),
            path: path.to_path_buf(),
        });
    }
    write_2d(&q, "rows", packed, compression, raw, path)?;
    write_column_view(&q, "points", n, 0..3, true, path)?;
    write_column_view(&q, "orientation", n, 3..6, true, path)?;
    write_column_view(&q, "sdf", n, 6..7, false, path)?;
    write_1d(&q, "class", &t.queries.class, compression, raw, path)?;
    write_1d(&q, "bin", &t.queries.bin, compression, raw, path)?;
    if !t.queries.is_arranged() {
        return Err(DatasetError::Invalid {
            what:
                "the queries are not in the sampling layout (bins interleaved, bin counts, even table: Tuple::arrange)"
                    .into(),
            path: path.to_path_buf(),
        });
    }
    let counts = crate::layout::bin_counts(&t.queries.bin_offsets);
    // A few hundred bytes: written through HDF5 at once, never a deferred raw piece.
    let mut small = Vec::new();
    write_1d(&q, "bin_counts", &counts, 0, &mut small, path)?;
    if !small.is_empty() {
        return Err(DatasetError::Invalid { what: format!("{} bin counts", counts.len()), path: path.to_path_buf() });
    }
    write_2d(&q, "even", &t.queries.even, compression, raw, path)?;
    let m = root.create_group_builder().obj_track_times(false).create("mesh").map_err(h5err("creating /mesh", path))?;
    write_2d(&m, "vertices", &t.mesh_vertices, compression, raw, path)?;
    write_2d(&m, "faces", &t.mesh_faces, compression, raw, path)?;
    let i = &t.info;
    write_str_attr(&file, "schema_version", &crate::layout::SCHEMA_VERSION.to_string(), path)?;
    write_str_attr(&file, "hairtool_version", &i.hairtool_version, path)?;
    write_str_attr(&file, "name", &i.name, path)?;
    write_str_attr(&file, "source", &i.source, path)?;
    write_str_attr(&file, "frame", &i.frame, path)?;
    write_str_attr(&file, "params", &i.params.to_string(), path)?;
    if let Some(obj) = i.params.as_object() {
        for (k, v) in obj {
            write_str_attr(&file, &format!("param_{k}"), &v.to_string(), path)?;
        }
    }
    write_str_attr(&file, "tags", &i.tags.to_string(), path)?;
    write_str_attr(&file, "counts", &i.counts.to_string(), path)?;
    file.flush().map_err(h5err("flushing", path))?;
    file.close().map_err(h5err("closing", path))
}

/// A tuple file whose `/uniform` (four fifths of its bytes) goes to disk first, on a thread of
/// its own, while the caller computes the rest: `hairtool synth` starts it as soon as the
/// uniform cloud exists, so the write overlaps the signed distances instead of following them.
/// [`TupleWriter::finish`] writes everything else and renames the file into place; the bytes are
/// those of [`write_tuple`] (uncompressed). Dropped unfinished, it removes its temporary file.
pub struct TupleWriter {
    path: PathBuf,
    tmp: PathBuf,
    file: Option<hdf5::File>,
    /// Rows of `/uniform` written already ([`Self::start`]); `None`: [`Self::finish`] writes it.
    rows: Option<usize>,
    /// The thread writing the uniform bytes (it holds the rows until done).
    pending: Option<std::thread::JoinHandle<Result<(), DatasetError>>>,
    done: bool,
}

impl TupleWriter {
    /// Creates the temporary file of `path`, to be filled by [`Self::finish`] ([`write_tuple`]
    /// is this, at once).
    pub fn create(path: &Path) -> Result<Self, DatasetError> {
        create_parent(path)?;
        let mut w =
            Self { path: path.to_path_buf(), tmp: temp_path(path), file: None, rows: None, pending: None, done: false };
        w.file = Some(create_file(&w.tmp)?);
        Ok(w)
    }

    /// Creates the temporary file of `path` with its `/uniform` dataset and starts writing
    /// `uniform` into it (uncompressed) on a thread of its own.
    pub fn start(path: &Path, uniform: std::sync::Arc<Vec<[f32; 7]>>) -> Result<Self, DatasetError> {
        let mut w = Self::create(path)?;
        let mut raw = Vec::new();
        write_2d(w.open_file()?, "uniform", &uniform, 0, &mut raw, &w.tmp)?;
        let offset = raw.first().map(|r| r.offset);
        drop(raw);
        w.rows = Some(uniform.len());
        if let Some(offset) = offset {
            let tmp = w.tmp.clone();
            w.pending = Some(std::thread::spawn(move || {
                let bytes: &[u8] = bytemuck::cast_slice(uniform.as_flattened());
                write_raw(&tmp, &[Raw { offset, bytes }], false)
            }));
        }
        Ok(w)
    }

    fn open_file(&self) -> Result<&hdf5::File, DatasetError> {
        self.file.as_ref().ok_or_else(|| self.closed())
    }

    fn closed(&self) -> DatasetError {
        DatasetError::Invalid { what: "the tuple file is closed already".into(), path: self.tmp.clone() }
    }

    /// Waits until the uniform bytes are written (the thread lets go of the rows then).
    pub fn wait(&mut self) -> Result<(), DatasetError> {
        match self.pending.take().map(|h| h.join()) {
            None => Ok(()),
            Some(Ok(result)) => result,
            Some(Err(_)) => Err(DatasetError::Invalid {
                what: "the thread writing /uniform panicked".into(),
                path: self.tmp.clone(),
            }),
        }
    }

    /// Writes `t` — but for `/uniform` when [`Self::start`] wrote it (then `t.uniform` must be
    /// those rows) — and renames the file into place.
    pub fn finish(mut self, t: &Tuple, compression: u8) -> Result<(), DatasetError> {
        self.wait()?;
        let packed = pack_queries(&t.queries, &self.tmp)?;
        let mut raw = Vec::new();
        match self.rows {
            Some(rows) if rows != t.uniform.len() => {
                return Err(DatasetError::Invalid {
                    what: format!("the tuple has {} uniform rows, {rows} were written", t.uniform.len()),
                    path: self.path.clone(),
                })
            }
            Some(_) => {}
            None => write_2d(self.open_file()?, "uniform", &t.uniform, compression, &mut raw, &self.tmp)?,
        }
        let file = self.file.take().ok_or_else(|| self.closed())?;
        write_rest(file, t, &packed, compression, &mut raw, &self.tmp)?;
        write_raw(&self.tmp, &raw, true)?;
        std::fs::rename(&self.tmp, &self.path).map_err(|cause| DatasetError::Io {
            action: "renaming the finished tuple",
            cause,
            path: self.path.clone(),
        })?;
        self.done = true;
        Ok(())
    }
}

impl Drop for TupleWriter {
    fn drop(&mut self) {
        if !self.done {
            let _ = self.wait();
            drop(self.file.take());
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// A decoded orientation field, as `hairtool infer` writes it (`field.h5`).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FieldFile {
    /// `/points [N,3] f32`: node positions (metres, bust frame).
    pub points: Vec<[f32; 3]>,
    /// `/orientation [N,3] f32`: unit root→tip orientation, zero where not hair.
    pub orientation: Vec<[f32; 3]>,
    /// `/hair [N] u8`: 1 where the decoded class is hair.
    pub hair: Vec<u8>,
    /// Attributes (`grid_origin`, `cell_mm`, `dims`, stage settings …) as a JSON object.
    pub attributes: serde_json::Value,
}

/// Writes a field file atomically (temporary file + rename), gzip level `compression`.
pub fn write_field(path: &Path, field: &FieldFile, compression: u8) -> Result<(), DatasetError> {
    let n = field.points.len();
    if field.orientation.len() != n || field.hair.len() != n {
        return Err(DatasetError::Invalid {
            what: format!(
                "field arrays disagree in length: points {n}, orientation {}, hair {}",
                field.orientation.len(),
                field.hair.len()
            ),
            path: path.to_path_buf(),
        });
    }
    let tmp = temp_path(path);
    let result = (|| {
        let file = create_file(&tmp)?;
        let root: &hdf5::Group = &file;
        let mut raw = Vec::new();
        write_2d(root, "points", &field.points, compression, &mut raw, &tmp)?;
        write_2d(root, "orientation", &field.orientation, compression, &mut raw, &tmp)?;
        write_1d(root, "hair", &field.hair, compression, &mut raw, &tmp)?;
        if let Some(obj) = field.attributes.as_object() {
            for (k, v) in obj {
                write_str_attr(&file, k, &v.to_string(), &tmp)?;
            }
        }
        file.flush().map_err(h5err("flushing", &tmp))?;
        file.close().map_err(h5err("closing", &tmp))?;
        write_raw(&tmp, &raw, true)?;
        std::fs::rename(&tmp, path).map_err(|cause| DatasetError::Io {
            action: "renaming the finished field",
            cause,
            path: path.to_path_buf(),
        })
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Reads a field file written by [`write_field`] (attributes not read back).
pub fn read_field(path: &Path) -> Result<FieldFile, DatasetError> {
    let file = open_read(path)?;
    let points = read_2d::<f32, 3>(&file, "points", path)?;
    let orientation = read_2d::<f32, 3>(&file, "orientation", path)?;
    let hair = read_1d::<u8>(&file, "hair", path)?;
    if orientation.len() != points.len() || hair.len() != points.len() {
        return Err(DatasetError::Invalid { what: "field arrays disagree in length".into(), path: path.to_path_buf() });
    }
    Ok(FieldFile { points, orientation, hair, attributes: serde_json::Value::Null })
}

fn read_2d<T: hdf5::H5Type + Copy + Default, const N: usize>(
    file: &hdf5::File,
    name: &str,
    path: &Path,
) -> Result<Vec<[T; N]>, DatasetError> {
    let ds = file.dataset(name).map_err(h5err(format!("opening /{name}"), path))?;
    let shape = ds.shape();
    if shape.len() != 2 || shape[1] != N {
        return Err(DatasetError::Invalid {
            what: format!("/{name} has shape {shape:?}, expected [N, {N}]"),
            path: path.to_path_buf(),
        });
    }
    let raw: Vec<T> = ds.read_raw().map_err(h5err(format!("reading /{name}"), path))?;
    Ok(raw.chunks_exact(N).map(|c| std::array::from_fn(|k| c[k])).collect())
}

fn read_1d<T: hdf5::H5Type>(file: &hdf5::File, name: &str, path: &Path) -> Result<Vec<T>, DatasetError> {
    let ds = file.dataset(name).map_err(h5err(format!("opening /{name}"), path))?;
    if ds.shape().len() != 1 {
        return Err(DatasetError::Invalid {
            what: format!("/{name} has shape {:?}, expected [N]", ds.shape()),
            path: path.to_path_buf(),
        });
    }
    ds.read_raw().map_err(h5err(format!("reading /{name}"), path))
}

fn json_attr(file: &hdf5::File, name: &str, path: &Path) -> Result<serde_json::Value, DatasetError> {
    let s = read_str_attr(file, name, path)?;
    serde_json::from_str(&s).map_err(|e| DatasetError::Invalid {
        what: format!("attribute {name} is not JSON: {e}"),
        path: path.to_path_buf(),
    })
}

/// The layout version of the tuple file `path` (1 for files written before layout 2).
pub fn tuple_schema_version(path: &Path) -> Result<u32, DatasetError> {
    let file = open_read(path)?;
    crate::window::schema_version(&file, path)
}

/// Reads the parts of a tuple file that `parts` asks for (the info always). Reads tuples of
/// every layout (for inspection); training reads by the window ([`crate::window`]).
pub fn read_tuple(path: &Path, parts: Parts) -> Result<Tuple, DatasetError> {
    if !path.is_file() {
        return Err(DatasetError::Io {
            action: "opening the tuple",
            cause: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
            path: path.to_path_buf(),
        });
    }
    let file = open_read(path)?;
    let info = TupleInfo {
        name: read_str_attr(&file, "name", path)?,
        source: read_str_attr(&file, "source", path)?,
        frame: read_str_attr(&file, "frame", path)?,
        hairtool_version: read_str_attr(&file, "hairtool_version", path)?,
        params: json_attr(&file, "params", path)?,
        tags: json_attr(&file, "tags", path)?,
        counts: json_attr(&file, "counts", path)?,
        seconds: serde_json::Value::Null,
    };
    let mut t = Tuple { info, ..Tuple::default() };
    if parts.clouds {
        t.uniform = read_2d(&file, "uniform", path)?;
        t.salient = read_2d(&file, "salient", path)?;
    }
    if parts.queries {
        let (points, orientation, sdf) = if file.link_exists("query/rows") {
            let rows: Vec<[f32; 7]> = read_2d(&file, "query/rows", path)?;
            let points = rows.iter().map(|r| [r[0], r[1], r[2]]).collect();
            let orientation = rows.iter().map(|r| [r[3], r[4], r[5]]).collect();
            (points, orientation, rows.iter().map(|r| r[6]).collect())
        } else {
            let (p, o, s): (Vec<_>, Vec<_>, Vec<_>) = (
                read_2d(&file, "query/points", path)?,
                read_2d(&file, "query/orientation", path)?,
                read_1d(&file, "query/sdf", path)?,
            );
            if o.len() != p.len() || s.len() != p.len() {
                return Err(DatasetError::Invalid {
                    what: "query arrays disagree in length".into(),
                    path: path.to_path_buf(),
                });
            }
            (p, o, s)
        };
        t.queries = Queries {
            points,
            sdf,
            orientation,
            class: read_1d(&file, "query/class", path)?,
            bin: read_1d(&file, "query/bin", path)?,
            bin_offsets: if file.link_exists("query/bin_counts") {
                let counts: Vec<u64> = read_1d(&file, "query/bin_counts", path)?;
                crate::layout::running_counts(&counts).ok_or_else(|| DatasetError::Invalid {
                    what: "/query/bin_counts overflow when summed".into(),
                    path: path.to_path_buf(),
                })?
            } else if file.link_exists("query/bin_offsets") {
                read_1d(&file, "query/bin_offsets", path)?
            } else {
                Vec::new()
            },
            even: if file.link_exists("query/even") { read_2d(&file, "query/even", path)? } else { Vec::new() },
        };
        let n = t.queries.points.len();
        let ok = [t.queries.sdf.len(), t.queries.orientation.len(), t.queries.class.len(), t.queries.bin.len()]
            .iter()
            .all(|&l| l == n);
        if !ok {
            return Err(DatasetError::Invalid {
                what: "query arrays disagree in length".into(),
                path: path.to_path_buf(),
            });
        }
    }
    if parts.mesh {
        t.mesh_vertices = read_2d(&file, "mesh/vertices", path)?;
        t.mesh_faces = read_2d(&file, "mesh/faces", path)?;
    }
    Ok(t)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Tuple {
        let mut t = Tuple {
            info: TupleInfo {
                name: "a".into(),
                source: "/x/a.data".into(),
                frame: "usc".into(),
                hairtool_version: "0.1.0".into(),
                params: serde_json::json!({"queries": 3, "keep_dist_mm": 2.0}),
                tags: serde_json::json!({"curl": "straight"}),
                counts: serde_json::json!({"uniform": 2}),
                seconds: serde_json::Value::Null,
            },
            uniform: vec![[0.0, 1.0, 2.0, 1.0, 0.0, 0.0, 1.0], [3.0, 4.0, 5.0, 0.0, 0.0, 0.0, 0.0]],
            salient: vec![[0.5; 7]],
            queries: Queries {
                points: vec![[0.0; 3], [1.0; 3], [2.0; 3]],
                sdf: vec![-0.1, 0.0, 0.2],
                orientation: vec![[0.0, 1.0, 0.0]; 3],
                class: vec![1, 0, 1],
                bin: vec![5, 64, 7],
                bin_offsets: Vec::new(),
                even: Vec::new(),
            },
            mesh_vertices: vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            mesh_faces: vec![[0, 1, 2]],
        };
        t.queries.arrange(64, 0).unwrap();
        t
    }

    #[test]
    fn round_trip_with_and_without_compression() {
        let dir = tempfile::tempdir().unwrap();
        for level in [0, 4] {
            let p = dir.path().join(format!("t{level}.h5"));
            write_tuple(&p, &sample(), level).unwrap();
            assert_eq!(read_tuple(&p, Parts::ALL).unwrap(), sample());
            let light = read_tuple(&p, Parts::INFO).unwrap();
            assert!(light.uniform.is_empty() && light.info.name == "a");
        }
        // Only finished files remain: no temporary left behind.
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names.len(), 2, "{names:?}");
    }

    /// Arrays above `RAW_MIN_BYTES` are written straight into their file space: they read
    /// back equal (here and, in the synth checks, with h5py), compressed or not, and the same
    /// tuple gives the same bytes.
    #[test]
    fn large_arrays_round_trip_and_files_are_reproducible() {
        let dir = tempfile::tempdir().unwrap();
        let mut t = sample();
        let n = 60_000; // 1.7 MB of /uniform, 0.7 MB of points
        t.uniform = (0..n).map(|i| [i as f32, 0.5, -(i as f32), 1.0, 0.0, 0.0, (i % 2) as f32]).collect();
        t.queries.points = (0..n).map(|i| [i as f32 * 1e-3, 1.0, 2.0]).collect();
        t.queries.sdf = (0..n).map(|i| (i as f32).sin()).collect();
        t.queries.orientation = vec![[0.0, 0.0, 1.0]; n];
        t.queries.class = (0..n).map(|i| u8::from(i % 65 != 64)).collect();
        t.queries.bin = (0..n).map(|i| (i % 65) as u16).collect();
        t.queries.arrange(64, 1).unwrap();
        t.mesh_faces = (0..n as u32).map(|i| [i, i + 1, i + 2]).collect();
        for level in [0, 3] {
            let (a, b) = (dir.path().join(format!("a{level}.h5")), dir.path().join(format!("b{level}.h5")));
            write_tuple(&a, &t, level).unwrap();
            write_tuple(&b, &t, level).unwrap();
            assert_eq!(read_tuple(&a, Parts::ALL).unwrap(), t);
            assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
        }
    }

    /// `/query/points`, `/query/orientation` and `/query/sdf` are views of `/query/rows`: read
    /// by name through HDF5 (as h5py does), they give the queries back, also after the file
    /// is moved (the views name their source as the same file, `"."`), compressed or not.
    #[test]
    fn query_views_read_back_by_name_after_a_move() {
        let dir = tempfile::tempdir().unwrap();
        let mut t = sample();
        let n = 50_000;
        t.queries.points = (0..n).map(|i| [i as f32 * 1e-3, -(i as f32), 2.0]).collect();
        t.queries.sdf = (0..n).map(|i| (i as f32).cos()).collect();
        t.queries.orientation = (0..n).map(|i| [0.0, (i as f32).sin(), 1.0]).collect();
        t.queries.class = vec![1; n];
        t.queries.bin = (0..n).map(|i| (i % 4) as u16).collect();
        t.queries.arrange(4, 1).unwrap();
        for level in [0, 2] {
            let a = dir.path().join(format!("a{level}.h5"));
            write_tuple(&a, &t, level).unwrap();
            let moved = dir.path().join(format!("sub{level}/moved.h5"));
            std::fs::create_dir_all(moved.parent().unwrap()).unwrap();
            std::fs::rename(&a, &moved).unwrap();
            let f = hdf5::File::open(&moved).unwrap();
            let p: Vec<[f32; 3]> = read_2d(&f, "query/points", &moved).unwrap();
            let o: Vec<[f32; 3]> = read_2d(&f, "query/orientation", &moved).unwrap();
            let sdf: Vec<f32> = read_1d(&f, "query/sdf", &moved).unwrap();
            assert_eq!((p, o, sdf), (t.queries.points.clone(), t.queries.orientation.clone(), t.queries.sdf.clone()));
            assert_eq!(f.dataset("query/rows").unwrap().shape(), vec![n, 7]);
        }
    }

    #[test]
    fn a_tuple_writer_writes_the_bytes_of_write_tuple() {
        let dir = tempfile::tempdir().unwrap();
        let mut t = sample();
        let n = 60_000; // /uniform goes through the writer's thread (1.7 MB)
        t.uniform = (0..n).map(|i| [i as f32, 0.5, -(i as f32), 1.0, 0.0, 0.0, (i % 2) as f32]).collect();
        let (a, b) = (dir.path().join("a.h5"), dir.path().join("sub/b.h5"));
        write_tuple(&a, &t, 0).unwrap();
        let w = TupleWriter::start(&b, std::sync::Arc::new(t.uniform.clone())).unwrap();
        assert!(!b.exists() && temp_path(&b).exists());
        w.finish(&t, 0).unwrap();
        assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
        assert!(!temp_path(&b).exists());
        // Small clouds (through HDF5 at once) too.
        let small = sample();
        let c = dir.path().join("c.h5");
        TupleWriter::start(&c, std::sync::Arc::new(small.uniform.clone())).unwrap().finish(&small, 0).unwrap();
        assert_eq!(read_tuple(&c, Parts::ALL).unwrap(), small);
        // Left unfinished, or finished with another cloud: no tuple, no temporary file.
        let d = dir.path().join("d.h5");
        drop(TupleWriter::start(&d, std::sync::Arc::new(t.uniform.clone())).unwrap());
        assert!(!d.exists() && !temp_path(&d).exists());
        let w = TupleWriter::start(&d, std::sync::Arc::new(t.uniform[..10].to_vec())).unwrap();
        let e = w.finish(&t, 0).unwrap_err().to_string();
        assert!(e.contains("uniform rows") && e.contains("d.h5"), "{e}");
        assert!(!d.exists() && !temp_path(&d).exists());
    }

    #[test]
    fn stale_temporaries_are_removed_and_live_writers_files_kept() {
        let dir = tempfile::tempdir().unwrap();
        // A finished child: its pid is free (or reused by another program).
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let dead = child.id();
        child.wait().unwrap();
        let stale = dir.path().join(format!(".a.h5.tmp{dead}"));
        let live = temp_path(&dir.path().join("b.h5"));
        let other = dir.path().join("c.h5");
        let odd = dir.path().join(".d.h5.tmpxyz");
        for p in [&stale, &live, &other, &odd] {
            std::fs::write(p, b"x").unwrap();
        }
        let removed = remove_stale_temporaries(dir.path()).unwrap();
        assert_eq!(removed, vec![stale.clone()]);
        assert!(!stale.exists() && live.exists() && other.exists() && odd.exists());
        assert_eq!(temp_pid(".x.h5.tmp42"), Some(42));
        assert_eq!(temp_pid("x.h5.tmp42"), None);
        assert!(remove_stale_temporaries(&dir.path().join("none")).unwrap().is_empty());
    }

    /// A tuple reads while another descriptor holds an exclusive `flock` on it (what a child
    /// process that inherited a writer's descriptor, or an NFS mount, looks like to HDF5).
    #[test]
    fn tuples_read_while_the_file_is_locked_elsewhere() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("locked.h5");
        write_tuple(&p, &sample(), 0).unwrap();
        let holder = std::fs::File::open(&p).unwrap();
        holder.lock().unwrap();
        if std::env::var_os("HDF5_USE_FILE_LOCKING").is_none() {
            // HDF5's own open refuses it: what this test guards against.
            assert!(hdf5::File::open(&p).is_err());
        }
        assert_eq!(read_tuple(&p, Parts::ALL).unwrap(), sample());
        let index = crate::window::TupleIndex::open(&p);
        assert!(index.is_ok(), "{:?}", index.err());
    }

    #[test]
    fn unarranged_queries_are_not_written() {
        let dir = tempfile::tempdir().unwrap();
        let mut t = sample();
        t.queries.bin_offsets.clear();
        let e = write_tuple(&dir.path().join("u.h5"), &t, 0).unwrap_err().to_string();
        assert!(e.contains("layout") && e.contains("u.h5"), "{e}");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    }

    #[test]
    fn a_broken_file_is_an_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bad.h5");
        std::fs::write(&p, b"not hdf5").unwrap();
        let e = read_tuple(&p, Parts::ALL).unwrap_err().to_string();
        assert!(e.contains("bad.h5"), "{e}");
        let e = read_tuple(&dir.path().join("none.h5"), Parts::ALL).unwrap_err().to_string();
        assert!(e.contains("none.h5"), "{e}");
    }
}
