//! DiffLocks `.npz`: a zip archive (numpy `savez`, stored or deflated) holding
//! `positions.npy` of shape `[N, P, 3]` — N strands of P points — and optionally `root_uv`,
//! `root_normal` and other arrays, which are ignored here.
//!
//! Reading accepts little- or big-endian `f2`, `f4` and `f8` arrays in C or Fortran order;
//! `f8` is rounded to f32. Allocation is bounded by the file: the `.npy` shape must fit in the
//! entry's declared uncompressed size. A stored entry (what `np.savez` and DiffLocks write) is
//! decoded from the file's bytes in place, its CRC-32 checked beside the decoding; a deflated
//! one is read as it decompresses, never reserved from a count. Read from a file
//! ([`crate::read_strands`]), a stored little-endian `f4` array in C order (DiffLocks' own) goes
//! from the file straight into the points, in parallel 16 MB parts ([`read_file`]): no copy of
//! the file and no decoding pass. A shape with P = 0 and N > 0
//! (strands without points) is refused.
//!
//! Writing stores `positions.npy` as `<f4`, C order, uncompressed (what `np.savez` writes, so
//! `np.load(f)["positions"]` reads it). Every strand must have the same number of points, at
//! least one; resample first (`hairtool` can) when they differ.

use std::io::{Cursor, Read, Seek, SeekFrom, Write};

use glam::Vec3;
use rayon::prelude::*;
use zip::read::ZipFile;
use zip::write::SimpleFileOptions;
use zip::{CompressionMethod, ZipArchive, ZipWriter};

use crate::bytes::ParseError;
use crate::Hairstyle;

/// Name of the positions entry inside the archive.
pub const POSITIONS_ENTRY: &str = "positions.npy";
/// The `.npy` magic string.
const NPY_MAGIC: &[u8; 6] = b"\x93NUMPY";
/// Largest `.npy` header accepted when reading (numpy writes a few hundred bytes).
const MAX_HEADER_BYTES: usize = 1 << 20;

/// Parses a DiffLocks `.npz` (the `positions` array).
pub fn read(bytes: &[u8]) -> Result<Hairstyle, ParseError> {
    let mut archive = ZipArchive::new(Cursor::new(bytes)).map_err(|e| zip_error("zip archive", &e))?;
    let Positions { mut entry, at, header, layout } = open_positions(&mut archive)?;
    let (crc, stored_size) = (entry.crc32(), entry.compressed_size());
    let need = layout.data_bytes();
    if let Some(start) = entry.data_start().filter(|_| at.stored) {
        // The bytes in place: no copy of the array (307 MB for a DiffLocks-size file), the
        // CRC-32 checked beside the decoding.
        let entry = stored_bytes(bytes, start, stored_size, &at)?;
        let data = array_bytes(&entry[header.data_offset.min(entry.len())..], need, header.data_offset, &at)?;
        let (hair, found) = rayon::join(|| layout.strands(data, header.dtype), || crc32fast::hash(entry));
        if found != crc {
            return Err(at.error(
                0,
                "positions.npy entry",
                format!(
                    "the CRC-32 the archive records, {crc:08x}; the stored bytes give {found:08x} (a damaged file)"
                ),
            ));
        }
        return Ok(hair);
    }
    // Deflate expands at most about 1 032 times.
    let at_most = entry.compressed_size().saturating_mul(1032);
    let data = read_data(&mut entry, need, header.data_offset, &at, at_most)?;
    Ok(layout.strands(&data, header.dtype))
}

/// The positions entry of an archive, opened, with its `.npy` header and array layout.
struct Positions<'a, R: Read> {
    /// Positioned after the header.
    entry: ZipFile<'a, R>,
    at: EntryOffsets,
    header: NpyHeader,
    layout: Layout,
}

/// Opens the positions entry and reads its header; the array must fit in the entry's declared
/// uncompressed size.
fn open_positions<R: Read + Seek>(archive: &mut ZipArchive<R>) -> Result<Positions<'_, R>, ParseError> {
    let name = positions_entry_name(archive)?;
    let mut entry = archive.by_name(&name).map_err(|e| zip_error("positions entry", &e))?;
    let at = EntryOffsets {
        data_start: entry.data_start().unwrap_or(0),
        stored: entry.compression() == CompressionMethod::Stored,
    };
    let header = read_npy_header(&mut entry, &at)?;
    let layout = Layout::from_header(&header, &at)?;
    let (need, declared) = (layout.data_bytes(), entry.size());
    if need > declared.saturating_sub(header.data_offset as u64) {
        return Err(at.error(
            header.data_offset,
            "positions.npy shape",
            format!(
                "a shape whose {need} data bytes fit in the entry's uncompressed size of {declared} bytes, found {:?}",
                header.shape
            ),
        ));
    }
    Ok(Positions { entry, at, header, layout })
}

/// Bytes per part of the CRC-32 of [`read_file`], computed in parallel and combined.
const CRC_PART_BYTES: usize = 16 << 20;

/// Fills `data` from `file` at byte `at`, and returns the CRC-32 state of its bytes (`None`
/// inside for no bytes; `None` outside when the file cannot be read in full). On Unix the
/// [`CRC_PART_BYTES`] parts are read at their offsets in parallel, each hashed as soon as it
/// is in (the copy out of the page cache and the page faults of the fresh buffer on every
/// core, the part still in the cache for its CRC); elsewhere one read, then the parts hashed.
fn read_parts(file: &mut std::fs::File, at: u64, data: &mut [u8]) -> Option<Option<crc32fast::Hasher>> {
    let hash = |part: &[u8]| {
        let mut h = crc32fast::Hasher::new();
        h.update(part);
        h
    };
    let combine = |mut a: crc32fast::Hasher, b: crc32fast::Hasher| {
        a.combine(&b);
        a
    };
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileExt;
        let file = &*file;
        let parts: Option<Vec<crc32fast::Hasher>> = data
            .par_chunks_mut(CRC_PART_BYTES)
            .enumerate()
            .map(|(k, part)| {
                file.read_exact_at(part, at + (k * CRC_PART_BYTES) as u64).ok()?;
                Some(hash(part))
            })
            .collect();
        Some(parts?.into_iter().reduce(combine))
    }
    #[cfg(not(unix))]
    {
        file.seek(SeekFrom::Start(at)).ok()?;
        file.read_exact(data).ok()?;
        Some(data.par_chunks(CRC_PART_BYTES).map(hash).reduce_with(combine))
    }
}

/// [`read`] of an open file, for what DiffLocks writes (a stored `positions.npy` of `<f4` in C
/// order, on a little-endian machine), without the file's bytes in memory: the array is read
/// from the file straight into the hairstyle's points and its CRC-32 checked over the entry as
/// read. For a DiffLocks-size file this saves a 307 MB copy of the file and a decoding pass
/// over it. `None` for any other archive and for any file this cannot read in full (short,
/// damaged, its CRC-32 wrong): the caller then parses the whole bytes with [`read`], whose
/// message names what is wrong.
pub fn read_file(file: &mut std::fs::File) -> Option<Hairstyle> {
    if cfg!(target_endian = "big") {
        return None;
    }
    let file_len = file.metadata().ok()?.len();
    let mut archive = ZipArchive::new(&mut *file).ok()?;
    let Positions { entry, at, header, layout } = open_positions(&mut archive).ok()?;
    let (start, stored, crc) = (entry.data_start()?, entry.compressed_size(), entry.crc32());
    drop(entry);
    drop(archive);
    let fits = at.stored && header.dtype == Dtype::F32 && !header.big_endian && !header.fortran_order;
    // The array must fill the entry to its end, and the entry lie within the file.
    let ends = (header.data_offset as u64).checked_add(layout.data_bytes()) == Some(stored)
        && start.checked_add(stored).is_some_and(|end| end <= file_len);
    if !fits || !ends {
        return None;
    }
    let mut head = vec![0u8; header.data_offset];
    file.seek(SeekFrom::Start(start)).ok()?;
    file.read_exact(&mut head).ok()?;
    // Zeroed by the allocator (fresh pages), then overwritten by the read: no decoding pass.
    let mut points: Vec<Vec3> = bytemuck::zeroed_vec(layout.strands * layout.points);
    let data: &mut [u8] = bytemuck::cast_slice_mut(&mut points);
    let mut found = crc32fast::Hasher::new();
    found.update(&head);
    if let Some(rest) = read_parts(file, start + header.data_offset as u64, data)? {
        found.combine(&rest);
    }
    if found.finalize() != crc {
        return None;
    }
    Hairstyle::from_equal_strands(points, layout.points)
}

/// The stored bytes of an entry, as the file holds them.
fn stored_bytes<'a>(bytes: &'a [u8], start: u64, size: u64, at: &EntryOffsets) -> Result<&'a [u8], ParseError> {
    let range =
        usize::try_from(start).ok().zip(usize::try_from(size).ok()).and_then(|(s, n)| Some(s..s.checked_add(n)?));
    range.and_then(|r| bytes.get(r)).ok_or_else(|| {
        at.error(0, "positions.npy entry", format!("{size} stored bytes, the file ends at byte {}", bytes.len()))
    })
}

/// Exactly the array's `need` bytes of a stored entry's data (`data`: the entry after the
/// header), which must end there.
fn array_bytes<'a>(data: &'a [u8], need: u64, data_offset: usize, at: &EntryOffsets) -> Result<&'a [u8], ParseError> {
    match (data.len() as u64).cmp(&need) {
        std::cmp::Ordering::Less => Err(at.error(
            data_offset,
            "positions.npy data",
            format!("{need} bytes, the entry ends after {}", data.len()),
        )),
        std::cmp::Ordering::Greater => Err(at.error(
            data_offset + need as usize,
            "positions.npy data",
            "the end of the entry after the array's data",
        )),
        std::cmp::Ordering::Equal => Ok(data),
    }
}

/// The name of the positions array inside the archive (`positions.npy`, or `positions`).
fn positions_entry_name<R: Read + Seek>(archive: &ZipArchive<R>) -> Result<String, ParseError> {
    let mut names = Vec::new();
    for name in archive.file_names() {
        let name = name.map_err(|e| zip_error("zip entry name", &e))?;
        if name == POSITIONS_ENTRY || name == "positions" {
            return Ok(name.into_owned());
        }
        if names.len() < 10 {
            names.push(name.into_owned());
        }
    }
    Err(ParseError::new(
        0,
        "zip archive",
        format!("an entry {POSITIONS_ENTRY:?} (a DiffLocks [N, P, 3] array), found entries {names:?}"),
    ))
}

/// Turns a zip error into a parse error at the start of the file.
fn zip_error(what: &str, e: &zip::result::ZipError) -> ParseError {
    ParseError::new(0, what, format!("a readable zip archive (numpy .npz), but: {e}"))
}

/// Where the entry's data lies in the file, to turn entry offsets into file offsets.
struct EntryOffsets {
    data_start: u64,
    /// Stored entries map entry offsets 1:1 onto file offsets; deflated ones do not.
    stored: bool,
}

impl EntryOffsets {
    fn error(&self, entry_offset: usize, what: &str, expected: impl Into<String>) -> ParseError {
        let file_offset = if self.stored { self.data_start + entry_offset as u64 } else { self.data_start };
        ParseError::new(
            file_offset,
            format!(
                "{what} (byte {entry_offset} of the {POSITIONS_ENTRY} entry, whose data starts at byte {})",
                self.data_start
            ),
            expected,
        )
    }
}

/// Element type of the array.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Dtype {
    F16,
    F32,
    F64,
}

impl Dtype {
    fn bytes(self) -> usize {
        match self {
            Self::F16 => 2,
            Self::F32 => 4,
            Self::F64 => 8,
        }
    }
}

/// What the `.npy` header says.
#[derive(Debug, Clone, PartialEq)]
struct NpyHeader {
    dtype: Dtype,
    big_endian: bool,
    fortran_order: bool,
    shape: Vec<u64>,
    /// Offset of the first data byte in the entry.
    data_offset: usize,
}

/// Reads the magic, version and header dictionary of a `.npy` stream.
fn read_npy_header(r: &mut impl Read, at: &EntryOffsets) -> Result<NpyHeader, ParseError> {
    let mut preamble = [0u8; 8];
    r.read_exact(&mut preamble).map_err(|_| at.error(0, "npy magic", "the 8-byte .npy preamble"))?;
    if &preamble[..6] != NPY_MAGIC {
        return Err(at.error(0, "npy magic", format!("\"\\x93NUMPY\", found {:02x?}", &preamble[..6])));
    }
    let header_len = match preamble[6] {
        1 => {
            let mut b = [0u8; 2];
            r.read_exact(&mut b).map_err(|_| at.error(8, "npy header length", "2 bytes"))?;
            usize::from(u16::from_le_bytes(b))
        }
        2 | 3 => {
            let mut b = [0u8; 4];
            r.read_exact(&mut b).map_err(|_| at.error(8, "npy header length", "4 bytes"))?;
            u32::from_le_bytes(b) as usize
        }
        v => return Err(at.error(6, "npy version", format!("1, 2 or 3, found {v}"))),
    };
    let start = if preamble[6] == 1 { 10 } else { 12 };
    if header_len > MAX_HEADER_BYTES {
        return Err(at.error(8, "npy header length", format!("at most {MAX_HEADER_BYTES} bytes, found {header_len}")));
    }
    let mut text = Vec::new();
    r.take(header_len as u64).read_to_end(&mut text).map_err(|e| at.error(start, "npy header", e.to_string()))?;
    if text.len() < header_len {
        return Err(at.error(start, "npy header", format!("{header_len} bytes, the entry ends after {}", text.len())));
    }
    let text = String::from_utf8_lossy(&text);
    parse_header_dict(&text, start + header_len).map_err(|expected| at.error(start, "npy header", expected))
}

/// Parses the header dictionary, e.g. `{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3, 3), }`.
fn parse_header_dict(text: &str, data_offset: usize) -> Result<NpyHeader, String> {
    let dict = pylit::parse_dict(text)?;
    let get = |key: &str| dict.iter().find(|(k, _)| k == key).map(|(_, v)| v);
    let descr = match get("descr") {
        Some(pylit::Value::Str(s)) => s.as_str(),
        _ => return Err(format!("a 'descr' string in the header, found {text:?}")),
    };
    let (dtype, big_endian) = parse_descr(descr)?;
    let fortran_order = match get("fortran_order") {
        Some(pylit::Value::Bool(b)) => *b,
        None => false,
        _ => return Err("'fortran_order' True or False".into()),
    };
    let shape = match get("shape") {
        Some(pylit::Value::Tuple(t)) => t.clone(),
        _ => return Err(format!("a 'shape' tuple in the header, found {text:?}")),
    };
    Ok(NpyHeader { dtype, big_endian, fortran_order, shape, data_offset })
}

/// `'<f4'` → (F32, little-endian). Only float arrays hold positions.
fn parse_descr(descr: &str) -> Result<(Dtype, bool), String> {
    let (big_endian, kind) = match descr.as_bytes().first() {
        Some(b'<' | b'=') => (false, &descr[1..]),
        Some(b'>') => (true, &descr[1..]),
        _ => (false, descr),
    };
    let dtype = match kind {
        "f2" => Dtype::F16,
        "f4" => Dtype::F32,
        "f8" => Dtype::F64,
        _ => return Err(format!("a float dtype ('<f2', '<f4' or '<f8') for positions, found {descr:?}")),
    };
    Ok((dtype, big_endian))
}

/// The `[N, P, 3]` array layout.
#[derive(Debug, Clone, Copy)]
struct Layout {
    strands: usize,
    points: usize,
    fortran_order: bool,
    big_endian: bool,
    item_bytes: usize,
}

impl Layout {
    fn from_header(h: &NpyHeader, at: &EntryOffsets) -> Result<Self, ParseError> {
        let bad = |why: String| at.error(h.data_offset, "positions.npy shape", why);
        let [n, p, 3] = h.shape[..] else {
            return Err(bad(format!("shape [N strands, P points, 3], found {:?}", h.shape)));
        };
        if n > 0 && p == 0 {
            return Err(bad(format!("at least one point per strand, found shape {:?}", h.shape)));
        }
        let fits =
            |x: u64| usize::try_from(x).map_err(|_| bad(format!("a shape that fits in memory, found {:?}", h.shape)));
        let layout = Self {
            strands: fits(n)?,
            points: fits(p)?,
            fortran_order: h.fortran_order,
            big_endian: h.big_endian,
            item_bytes: h.dtype.bytes(),
        };
        if (n as u128) * (p as u128) * 3 * (layout.item_bytes as u128) > u64::MAX as u128 {
            return Err(bad(format!("a shape that fits in memory, found {:?}", h.shape)));
        }
        Ok(layout)
    }

    /// Bytes of the whole array.
    fn data_bytes(&self) -> u64 {
        self.strands as u64 * self.points as u64 * 3 * self.item_bytes as u64
    }

    /// Element index of coordinate `c` of point `j` of strand `i`.
    fn index(&self, i: usize, j: usize, c: usize) -> usize {
        if self.fortran_order {
            i + self.strands * (j + self.points * c)
        } else {
            (i * self.points + j) * 3 + c
        }
    }

    /// Decodes the data into strands.
    fn strands(&self, data: &[u8], dtype: Dtype) -> Hairstyle {
        if dtype == Dtype::F32 && !self.big_endian && !self.fortran_order && self.points > 0 {
            // What DiffLocks writes: rows of three little-endian f32, strand after strand, read
            // as such (a DiffLocks-size file: 25.6 M points; the element-by-element path below
            // was 0.15 of `hairtool info`'s time on it).
            let point = |c: &[u8]| {
                let f = |k: usize| f32::from_le_bytes([c[4 * k], c[4 * k + 1], c[4 * k + 2], c[4 * k + 3]]);
                Vec3::new(f(0), f(1), f(2))
            };
            let points: Vec<Vec3> = data[..12 * self.points * self.strands].par_chunks_exact(12).map(point).collect();
            if let Some(hair) = Hairstyle::from_equal_strands(points, self.points) {
                return hair;
            }
        }
        let value = |e: usize| decode(&data[e * self.item_bytes..(e + 1) * self.item_bytes], dtype, self.big_endian);
        let mut hair = Hairstyle::with_capacity(self.strands, self.strands * self.points);
        for i in 0..self.strands {
            hair.push_strand_iter((0..self.points).map(|j| {
                Vec3::new(value(self.index(i, j, 0)), value(self.index(i, j, 1)), value(self.index(i, j, 2)))
            }));
        }
        hair
    }
}

/// Reads exactly `need` data bytes, growing the buffer only as data arrives, and checks that
/// the entry ends there (which also makes zip verify its CRC).
fn read_data(
    r: &mut impl Read,
    need: u64,
    data_offset: usize,
    at: &EntryOffsets,
    at_most: u64,
) -> Result<Vec<u8>, ParseError> {
    // Reserved up front only as far as the archive can hold (`at_most`), so a lying shape
    // cannot make it allocate what the file does not have.
    let mut data = Vec::with_capacity(need.min(at_most) as usize);
    let err =
        |e: std::io::Error| at.error(data_offset, "positions.npy data", format!("{need} readable bytes, but: {e}"));
    r.take(need).read_to_end(&mut data).map_err(err)?;
    if (data.len() as u64) < need {
        return Err(at.error(
            data_offset,
            "positions.npy data",
            format!("{need} bytes, the entry ends after {}", data.len()),
        ));
    }
    let mut extra = [0u8; 1];
    match r.read(&mut extra).map_err(err)? {
        0 => Ok(data),
        _ => {
            Err(at.error(data_offset + data.len(), "positions.npy data", "the end of the entry after the array's data"))
        }
    }
}

/// Decodes one element as f32.
fn decode(b: &[u8], dtype: Dtype, big_endian: bool) -> f32 {
    let mut a = [0u8; 8];
    let a = &mut a[..b.len()];
    a.copy_from_slice(b);
    if big_endian {
        a.reverse();
    }
    match dtype {
        Dtype::F16 => f16_to_f32(u16::from_le_bytes([a[0], a[1]])),
        Dtype::F32 => f32::from_le_bytes([a[0], a[1], a[2], a[3]]),
        Dtype::F64 => f64::from_le_bytes([a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7]]) as f32,
    }
}

/// IEEE 754 half → single precision (exact).
fn f16_to_f32(h: u16) -> f32 {
    let sign = u32::from(h >> 15) << 31;
    let exp = u32::from((h >> 10) & 0x1f);
    let frac = u32::from(h & 0x3ff);
    let bits = match (exp, frac) {
        (0, 0) => sign,
        // Subnormal half: value = frac × 2⁻²⁴, exact in f32.
        (0, f) => {
            let v = f as f32 * (-24f32).exp2();
            return if sign != 0 { -v } else { v };
        }
        (0x1f, 0) => sign | 0x7f80_0000,
        (0x1f, f) => sign | 0x7fc0_0000 | (f << 13),
        (e, f) => sign | ((e + 127 - 15) << 23) | (f << 13),
    };
    f32::from_bits(bits)
}

/// Encodes a hairstyle as a DiffLocks `.npz`. Fails unless every strand has the same number of
/// points (at least one).
pub fn write(hair: &Hairstyle) -> Result<Vec<u8>, String> {
    let p = uniform_point_count(hair)?;
    let npy = npy_bytes(hair, p);
    let mut zip = ZipWriter::new(Cursor::new(Vec::with_capacity(npy.len() + 256)));
    let options = SimpleFileOptions::default()
        .compression_method(CompressionMethod::Stored)
        .large_file(npy.len() as u64 >= u64::from(u32::MAX));
    let zip_err = |e: zip::result::ZipError| format!("build the zip archive: {e}");
    zip.start_file(POSITIONS_ENTRY, options).map_err(zip_err)?;
    zip.write_all(&npy).map_err(|e| format!("build the zip archive: {e}"))?;
    Ok(zip.finish().map_err(zip_err)?.into_inner())
}

/// The common point count of all strands.
fn uniform_point_count(hair: &Hairstyle) -> Result<usize, String> {
    let mut lengths = hair.strand_lengths().enumerate();
    let Some((_, p)) = lengths.next() else { return Ok(0) };
    if p == 0 {
        return Err("store strand 0: it has no points, and a DiffLocks .npz [N, P, 3] array needs P ≥ 1".into());
    }
    match lengths.find(|&(_, n)| n != p) {
        Some((i, n)) => Err(format!(
            "store strands of different point counts (strand 0 has {p}, strand {i} has {n}): a DiffLocks .npz holds one [N, P, 3] array, so every strand needs the same number of points (resample them first)"
        )),
        None => Ok(p),
    }
}

/// A version 1.0 `.npy` of shape `[N, P, 3]`, `<f4`, C order.
fn npy_bytes(hair: &Hairstyle, p: usize) -> Vec<u8> {
    let dict = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({}, {p}, 3), }}", hair.num_strands());
    // numpy pads the header with spaces and a newline so the data starts 64-byte aligned.
    let unpadded = NPY_MAGIC.len() + 4 + dict.len() + 1;
    let header_len = dict.len() + 1 + (64 - unpadded % 64) % 64;
    let mut out = Vec::with_capacity(10 + header_len + 12 * hair.num_points());
    out.extend_from_slice(NPY_MAGIC);
    out.extend_from_slice(&[1, 0]);
    // Below 64 KiB: the dictionary is short.
    out.extend_from_slice(&(header_len as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out.resize(10 + header_len - 1, b' ');
    out.push(b'\n');
    super::usc::push_points(&mut out, hair.points());
    out
}

/// A parser for the tiny subset of Python literals in `.npy` headers: a dict of string keys to
/// strings, booleans and tuples of integers.
mod pylit {
    /// A dictionary value.
    #[derive(Debug, Clone, PartialEq)]
    pub enum Value {
        Str(String),
        Bool(bool),
        Tuple(Vec<u64>),
    }

    /// Parses `{ 'key': value, … }`; errors say what was expected.
    pub fn parse_dict(text: &str) -> Result<Vec<(String, Value)>, String> {
        let mut p = Cursor { s: text.as_bytes(), i: 0 };
        p.expect(b'{')?;
        let mut out = Vec::new();
        loop {
            if p.eat(b'}') {
                return Ok(out);
            }
            let key = p.string()?;
            p.expect(b':')?;
            out.push((key, p.value()?));
            if !p.eat(b',') {
                p.expect(b'}')?;
                return Ok(out);
            }
        }
    }

    struct Cursor<'a> {
        s: &'a [u8],
        i: usize,
    }

    impl Cursor<'_> {
        fn skip_ws(&mut self) {
            while self.s.get(self.i).is_some_and(|b| b.is_ascii_whitespace()) {
                self.i += 1;
            }
        }

        fn eat(&mut self, c: u8) -> bool {
            self.skip_ws();
            let hit = self.s.get(self.i) == Some(&c);
            self.i += usize::from(hit);
            hit
        }

        fn expect(&mut self, c: u8) -> Result<(), String> {
            if self.eat(c) {
                Ok(())
            } else {
                Err(format!("'{}' at character {} of the header dictionary", c as char, self.i))
            }
        }

        fn string(&mut self) -> Result<String, String> {
            self.skip_ws();
            let quote = match self.s.get(self.i) {
                Some(&q @ (b'\'' | b'"')) => q,
                _ => return Err(format!("a quoted string at character {} of the header dictionary", self.i)),
            };
            let start = self.i + 1;
            let len =
                self.s[start..].iter().position(|&b| b == quote).ok_or("a closing quote in the header dictionary")?;
            self.i = start + len + 1;
            Ok(String::from_utf8_lossy(&self.s[start..start + len]).into_owned())
        }

        fn value(&mut self) -> Result<Value, String> {
            self.skip_ws();
            match self.s.get(self.i) {
                Some(b'\'' | b'"') => Ok(Value::Str(self.string()?)),
                Some(b'(') => self.tuple(),
                _ if self.word("True") => Ok(Value::Bool(true)),
                _ if self.word("False") => Ok(Value::Bool(false)),
                _ => Err(format!("a string, True/False or a tuple at character {} of the header dictionary", self.i)),
            }
        }

        fn word(&mut self, w: &str) -> bool {
            let hit = self.s[self.i..].starts_with(w.as_bytes());
            if hit {
                self.i += w.len();
            }
            hit
        }

        fn tuple(&mut self) -> Result<Value, String> {
            self.expect(b'(')?;
            let mut items = Vec::new();
            loop {
                if self.eat(b')') {
                    return Ok(Value::Tuple(items));
                }
                items.push(self.integer()?);
                if !self.eat(b',') {
                    self.expect(b')')?;
                    return Ok(Value::Tuple(items));
                }
            }
        }

        fn integer(&mut self) -> Result<u64, String> {
            self.skip_ws();
            let start = self.i;
            while self.s.get(self.i).is_some_and(u8::is_ascii_digit) {
                self.i += 1;
            }
            let digits = std::str::from_utf8(&self.s[start..self.i]).unwrap_or_default();
            let n = digits.parse().map_err(|_| format!("a non-negative integer at character {start} of the shape"))?;
            // Python 2 wrote long integers with an `L` suffix.
            self.i += usize::from(self.s.get(self.i) == Some(&b'L'));
            Ok(n)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(n: usize, p: usize) -> Hairstyle {
        Hairstyle::from_strands((0..n).map(|i| (0..p).map(|j| Vec3::new(i as f32, j as f32, 0.5)).collect::<Vec<_>>()))
    }

    #[test]
    fn round_trip_and_header_alignment() {
        let hair = grid(3, 4);
        let bytes = write(&hair).unwrap();
        assert_eq!(read(&bytes).unwrap(), hair);
        let npy = npy_bytes(&hair, 4);
        let header_len = u16::from_le_bytes([npy[8], npy[9]]) as usize;
        assert_eq!((10 + header_len) % 64, 0);
        assert_eq!(npy[10 + header_len - 1], b'\n');
        assert_eq!(read(&write(&Hairstyle::new()).unwrap()).unwrap(), Hairstyle::new());
    }

    #[test]
    fn uneven_strands_are_refused() {
        let hair = Hairstyle::from_strands([vec![Vec3::ZERO; 2], vec![Vec3::ZERO; 3]]);
        let e = write(&hair).unwrap_err();
        assert!(e.contains("same number of points"), "{e}");
        assert!(write(&Hairstyle::from_strands([Vec::<Vec3>::new()])).is_err());
    }

    #[test]
    fn header_dict_variants() {
        let h = parse_header_dict("{\"descr\": \">f8\", \"shape\": (2L, 3, 3), 'fortran_order': True}", 64).unwrap();
        assert_eq!((h.dtype, h.big_endian, h.fortran_order), (Dtype::F64, true, true));
        assert_eq!(h.shape, vec![2, 3, 3]);
        assert!(parse_header_dict("{'descr': '<i4', 'shape': (1, 1, 3)}", 64).is_err());
        assert!(parse_header_dict("{'descr': '<f4', 'shape': (1, 1, 3)", 64).is_err());
    }

    #[test]
    fn fortran_order_f64_and_f16_decode() {
        let l = Layout { strands: 2, points: 3, fortran_order: true, big_endian: false, item_bytes: 8 };
        // Element (i, j, c) holds 100 i + 10 j + c.
        let mut data = vec![0u8; 2 * 3 * 3 * 8];
        for i in 0..2 {
            for j in 0..3 {
                for c in 0..3 {
                    let e = l.index(i, j, c);
                    data[e * 8..e * 8 + 8].copy_from_slice(&((100 * i + 10 * j + c) as f64).to_le_bytes());
                }
            }
        }
        let hair = l.strands(&data, Dtype::F64);
        assert_eq!(hair.strand(1)[2], Vec3::new(120.0, 121.0, 122.0));
        assert_eq!(f16_to_f32(0x3c00), 1.0);
        assert_eq!(f16_to_f32(0xc000), -2.0);
        assert_eq!(f16_to_f32(0x0001), 2f32.powi(-24));
        assert_eq!(f16_to_f32(0x8001), -(2f32.powi(-24)));
        assert_eq!(f16_to_f32(0x7bff), 65504.0);
        assert!(f16_to_f32(0x7c00).is_infinite() && f16_to_f32(0x7e00).is_nan());
    }

    /// The row-by-row path (little-endian f32 in C order, what DiffLocks writes) decodes what
    /// the element-by-element path decodes from the same array stored in Fortran order.
    #[test]
    fn c_order_f32_rows_decode_as_the_elementwise_path() {
        let (n, p) = (5, 7);
        let c = Layout { strands: n, points: p, fortran_order: false, big_endian: false, item_bytes: 4 };
        let f = Layout { fortran_order: true, ..c };
        let value = |i: usize, j: usize, k: usize| (i as f32 - 2.5) * 0.37 + j as f32 * 1e-3 - k as f32 * 11.0;
        let (mut dc, mut df) = (vec![0u8; n * p * 12], vec![0u8; n * p * 12]);
        for i in 0..n {
            for j in 0..p {
                for k in 0..3 {
                    let v = value(i, j, k).to_le_bytes();
                    dc[c.index(i, j, k) * 4..][..4].copy_from_slice(&v);
                    df[f.index(i, j, k) * 4..][..4].copy_from_slice(&v);
                }
            }
        }
        let (a, b) = (c.strands(&dc, Dtype::F32), f.strands(&df, Dtype::F32));
        assert_eq!((a.num_strands(), a.strand(4)[6]), (n, Vec3::new(value(4, 6, 0), value(4, 6, 1), value(4, 6, 2))));
        assert!((0..n).all(|i| a.strand(i) == b.strand(i)));
    }

    #[test]
    fn a_shape_larger_than_the_entry_is_refused() {
        let mut bytes = write(&grid(2, 2)).unwrap();
        let at = bytes.windows(6).position(|w| w == b"(2, 2,").unwrap();
        bytes[at..at + 6].copy_from_slice(b"(9, 9,");
        let e = read(&bytes).unwrap_err();
        assert!(e.expected.contains("fit in the entry"), "{e}");
    }

    /// Stored entries are decoded from the file's bytes in place; the zip crate's own reader
    /// (the streaming path, which also checks the CRC) is the oracle.
    #[test]
    fn stored_bytes_in_place_equal_the_zip_readers_stream() {
        let hair = grid(7, 5);
        let bytes = write(&hair).unwrap();
        let mut archive = ZipArchive::new(Cursor::new(&bytes[..])).unwrap();
        let mut entry = archive.by_name(POSITIONS_ENTRY).unwrap();
        let at = EntryOffsets { data_start: entry.data_start().unwrap(), stored: true };
        let header = read_npy_header(&mut entry, &at).unwrap();
        let layout = Layout::from_header(&header, &at).unwrap();
        let streamed = read_data(&mut entry, layout.data_bytes(), header.data_offset, &at, u64::MAX).unwrap();
        assert_eq!(layout.strands(&streamed, header.dtype), hair);
        assert_eq!(read(&bytes).unwrap(), hair);
    }

    /// `bytes` as a file, opened for reading (the file is removed when the handle drops).
    fn file_of(bytes: &[u8]) -> std::fs::File {
        let mut f = tempfile::tempfile().unwrap();
        f.write_all(bytes).unwrap();
        f.seek(SeekFrom::Start(0)).unwrap();
        f
    }

    /// The file path reads exactly what the bytes path reads, its CRC-32 combined over several
    /// parts (an array above [`CRC_PART_BYTES`]).
    #[test]
    fn the_file_path_reads_what_the_bytes_path_reads() {
        let big = grid(1500, 1000);
        assert!(big.num_points() * 12 > CRC_PART_BYTES);
        for hair in [grid(3, 4), grid(7, 5), Hairstyle::new(), big] {
            let bytes = write(&hair).unwrap();
            assert_eq!(read_file(&mut file_of(&bytes)), Some(hair.clone()));
            assert_eq!(read(&bytes).unwrap(), hair);
        }
    }

    /// What the file path does not handle, or cannot check, it declines (the bytes path then
    /// decodes it, or says what is wrong).
    #[test]
    fn the_file_path_declines_what_it_does_not_read() {
        let hair = grid(3, 4);
        let bytes = write(&hair).unwrap();
        // A damaged array (its CRC-32) and a truncated file.
        let mut damaged = bytes.clone();
        let at = damaged.windows(4).rposition(|w| w == 0.5f32.to_le_bytes()).unwrap();
        damaged[at] ^= 1;
        assert_eq!(read_file(&mut file_of(&damaged)), None);
        assert!(read(&damaged).unwrap_err().expected.contains("CRC-32"));
        assert_eq!(read_file(&mut file_of(&bytes[..bytes.len() - 30])), None);
        // Fortran order (the same header length) and a deflated entry: decoded by the bytes path.
        let archive = |npy: &[u8], method: CompressionMethod| {
            let mut zip = ZipWriter::new(Cursor::new(Vec::new()));
            zip.start_file(POSITIONS_ENTRY, SimpleFileOptions::default().compression_method(method)).unwrap();
            zip.write_all(npy).unwrap();
            zip.finish().unwrap().into_inner()
        };
        let mut npy = npy_bytes(&hair, 4);
        let at = npy.windows(5).position(|w| w == b"False").unwrap();
        npy[at..at + 5].copy_from_slice(b"True ");
        let fortran = archive(&npy, CompressionMethod::Stored);
        assert_eq!(read_file(&mut file_of(&fortran)), None);
        assert_eq!(read(&fortran).unwrap().num_points(), hair.num_points());
        let deflated = archive(&npy_bytes(&hair, 4), CompressionMethod::Deflated);
        assert_eq!(read_file(&mut file_of(&deflated)), None);
        assert_eq!(read(&deflated).unwrap(), hair);
    }

    /// Every mutation of a stored `.npz` (bytes flipped, set, cut) either is declined by the
    /// file path or read by it as the bytes path reads it; nothing panics.
    #[test]
    fn mutated_files_are_declined_or_read_as_their_bytes() {
        use rand::{Rng, SeedableRng};
        let bytes = write(&grid(6, 9)).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(16);
        let mut read_some = 0;
        for _ in 0..400 {
            let mut m = bytes.clone();
            for _ in 0..rng.random_range(1..4) {
                let i = rng.random_range(0..m.len());
                match rng.random_range(0..3) {
                    0 => m[i] ^= 1 << rng.random_range(0..8),
                    1 => m[i] = rng.random(),
                    _ => m.truncate(i),
                }
            }
            if let Some(hair) = read_file(&mut file_of(&m)) {
                assert_eq!(read(&m).ok(), Some(hair));
                read_some += 1;
            }
        }
        // Mutations of the unchecked bytes (the central directory's spare fields) still read.
        assert!(read_some > 0);
    }

    #[test]
    fn a_damaged_stored_array_fails_its_crc() {
        let mut bytes = write(&grid(3, 4)).unwrap();
        // The last point's z (0.5 as little-endian f32) sits just before the central directory.
        let z = 0.5f32.to_le_bytes();
        let at = bytes.windows(4).rposition(|w| w == z).unwrap();
        bytes[at] ^= 1;
        let e = read(&bytes).unwrap_err();
        assert!(e.expected.contains("CRC-32"), "{e}");
    }
}
