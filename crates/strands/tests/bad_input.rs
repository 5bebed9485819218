//! Bad input: truncated files, counts that lie, unknown signatures and non-finite points give
//! errors that name the file, the byte offset and what was expected — never a panic, never an
//! allocation that the file's size does not justify.

#![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

mod common;

use std::path::{Path, PathBuf};

use common::{allocation_bound, largest_allocation};
use glam::Vec3;
use hairtool_strands::formats::{
    encode_strands, read_strands_from_bytes, FormatError, NonFinitePolicy, ReadOptions, StrandFormat, WriteOptions,
};
use hairtool_strands::{read_strands, Hairstyle};

/// Writes `bytes` to a temporary `name`, reads it through [`read_strands`] and returns the
/// error and the path; fails if it reads, or allocates more than the bound.
fn read_error(name: &str, bytes: &[u8]) -> (FormatError, PathBuf, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(name);
    std::fs::write(&path, bytes).unwrap();
    let (result, largest) = largest_allocation(|| read_strands(&path, &ReadOptions::default()));
    assert!(
        largest <= allocation_bound(bytes.len()),
        "{name}: allocated {largest} bytes for a {}-byte file",
        bytes.len()
    );
    let err = result.err().unwrap_or_else(|| panic!("{name} should not read"));
    (err, path, dir)
}

/// The error names the path (last), a byte offset and what was expected.
fn assert_names_file_offset_expected(err: &FormatError, path: &Path, offset: u64) {
    let message = err.to_string();
    assert!(message.ends_with(&format!("in {}", path.display())), "path missing: {message}");
    assert!(message.contains(&format!("at byte {offset}:")), "offset {offset} missing: {message}");
    assert!(message.contains("expected"), "expectation missing: {message}");
}

fn sample() -> Hairstyle {
    Hairstyle::from_strands([
        vec![Vec3::new(0.0, 1.7, 0.1), Vec3::new(0.0, 1.6, 0.12), Vec3::new(0.01, 1.5, 0.13)],
        vec![Vec3::new(0.05, 1.75, 0.0), Vec3::new(0.06, 1.7, -0.02), Vec3::new(0.07, 1.65, -0.03)],
    ])
}

#[test]
fn the_allocation_probe_sees_a_large_allocation() {
    let (v, largest) = largest_allocation(|| vec![0u8; 10 << 20]);
    assert_eq!(v.len(), 10 << 20);
    assert!(largest >= 10 << 20 && largest > allocation_bound(100));
}

#[test]
fn usc_count_of_2_pow_31_in_a_10_byte_file() {
    let (err, path, _dir) = read_error("lying.data", b"\xff\xff\xff\x7f\x05\x00\x00\x00ab");
    assert_names_file_offset_expected(&err, &path, 0);
    let message = err.to_string();
    assert!(message.contains("strand count") && message.contains("2147483647 items"), "{message}");
}

#[test]
fn garbage_as_hair_names_the_missing_signature() {
    let (err, path, _dir) = read_error("garbage.hair", b"GARBAGEGARBAGE");
    assert_names_file_offset_expected(&err, &path, 0);
    assert!(err.to_string().contains("no \"HAIR\"/\"hair\" signature"), "{err}");
}

#[test]
fn unknown_extension_and_signature() {
    let (err, path, _dir) = read_error("garbage.xyz", b"GARBAGEGARBAGE");
    assert!(matches!(err, FormatError::Unknown { .. }), "{err:?}");
    assert!(err.to_string().ends_with(&format!("in {}", path.display())), "{err}");
}

#[test]
fn truncated_files_of_every_binary_format_fail_at_the_end() {
    for (format, name) in [
        (StrandFormat::UscData, "t.data"),
        (StrandFormat::CyHair, "t.hair"),
        (StrandFormat::HeaderlessHair, "t.hair"),
        (StrandFormat::Ct2HairBin, "t.bin"),
    ] {
        let bytes = encode_strands(&sample(), format, &WriteOptions::default()).unwrap();
        for cut in [1, 5, 12, bytes.len() / 2, bytes.len() - 1] {
            let (err, path, _dir) = read_error(name, &bytes[..cut]);
            let message = err.to_string();
            assert!(message.contains(&format!("ends at byte {cut}")), "{format:?} cut at {cut}: {message}");
            assert!(message.ends_with(&format!("in {}", path.display())), "{message}");
        }
    }
}

#[test]
fn truncated_text_and_zip_files_fail() {
    for (format, name) in [(StrandFormat::Obj, "t.obj"), (StrandFormat::Npz, "t.npz"), (StrandFormat::Ply, "t.ply")] {
        let bytes = encode_strands(&sample(), format, &WriteOptions::default()).unwrap();
        // An OBJ may legally end after any line: cut inside the first vertex line instead.
        let cuts: Vec<usize> = match format {
            StrandFormat::Obj => vec![bytes.windows(2).position(|w| w == b"v ").unwrap() + 5],
            _ => vec![3, bytes.len() / 2, bytes.len() - 1],
        };
        for cut in cuts {
            let (err, path, _dir) = read_error(name, &bytes[..cut]);
            assert!(err.to_string().ends_with(&format!("in {}", path.display())), "{err}");
        }
    }
}

#[test]
fn counts_that_lie() {
    let le = |v: u32| v.to_le_bytes();
    // cyHair: a point count far beyond the file.
    let mut hair = encode_strands(&sample(), StrandFormat::CyHair, &WriteOptions::default()).unwrap();
    hair[8..12].copy_from_slice(&le(u32::MAX));
    let (err, path, _dir) = read_error("lie.hair", &hair);
    assert_names_file_offset_expected(&err, &path, 128);
    // cyHair: a strand count whose segments array does not fit.
    hair[4..8].copy_from_slice(&le(u32::MAX));
    let (err, path, _dir) = read_error("lie.hair", &hair);
    assert_names_file_offset_expected(&err, &path, 128);
    // cyHair without SEGMENTS: hair_count × (d_segments + 1) is checked against point_count.
    let mut flat = encode_strands(&sample(), StrandFormat::CyHair, &WriteOptions::default()).unwrap();
    flat[12..16].copy_from_slice(&le(2));
    flat[16..20].copy_from_slice(&le(u32::MAX));
    let (err, path, _dir) = read_error("lie.hair", &flat);
    assert_names_file_offset_expected(&err, &path, 8);
    // Headerless: per-strand counts that do not sum to the point count.
    let mut headerless = encode_strands(&sample(), StrandFormat::HeaderlessHair, &WriteOptions::default()).unwrap();
    headerless[8..10].copy_from_slice(&u16::MAX.to_le_bytes());
    let (err, path, _dir) = read_error("lie.hair", &headerless);
    assert_names_file_offset_expected(&err, &path, 8);
    // CT2Hair: a point count of 2³¹ − 1 for the second strand.
    let mut bin = encode_strands(&sample(), StrandFormat::Ct2HairBin, &WriteOptions::default()).unwrap();
    let second = 4 + 4 + 3 * 28;
    bin[second..second + 4].copy_from_slice(&le(i32::MAX as u32));
    let (err, path, _dir) = read_error("lie.bin", &bin);
    assert_names_file_offset_expected(&err, &path, second as u64);
    assert!(err.to_string().contains("point count of strand 1"), "{err}");
    // USC: a negative point count.
    let mut data = encode_strands(&sample(), StrandFormat::UscData, &WriteOptions::default()).unwrap();
    data[4..8].copy_from_slice(&(-3i32).to_le_bytes());
    let (err, path, _dir) = read_error("lie.data", &data);
    assert_names_file_offset_expected(&err, &path, 4);
}

#[test]
fn npz_shape_that_claims_more_than_the_entry() {
    let npz = rebuild_npz_with_shape("(99999999, 99999, 3)");
    let (err, path, _dir) = read_error("lie.npz", &npz);
    let message = err.to_string();
    assert!(message.contains("fit in the entry's uncompressed size"), "{message}");
    assert!(message.ends_with(&format!("in {}", path.display())), "{message}");
    assert!(message.contains("at byte "), "{message}");
}

/// A stored zip with a `positions.npy` whose header claims `shape` over 48 bytes of data.
fn rebuild_npz_with_shape(shape: &str) -> Vec<u8> {
    use std::io::Write;
    let dict = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape}, }}");
    let mut npy = b"\x93NUMPY\x01\x00".to_vec();
    npy.extend_from_slice(&((dict.len() + 1) as u16).to_le_bytes());
    npy.extend_from_slice(dict.as_bytes());
    npy.push(b'\n');
    npy.extend_from_slice(&[0u8; 48]);
    let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let options = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Stored);
    zip.start_file("positions.npy", options).unwrap();
    zip.write_all(&npy).unwrap();
    zip.finish().unwrap().into_inner()
}

#[test]
fn npz_without_positions_and_with_wrong_shapes() {
    let dir_err = |bytes: Vec<u8>| read_error("bad.npz", &bytes).0.to_string();
    assert!(dir_err(rebuild_npz_with_shape("(2, 2)")).contains("shape [N strands, P points, 3]"));
    assert!(dir_err(rebuild_npz_with_shape("(2, 0, 3)")).contains("at least one point per strand"));
    let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    zip.start_file("root_uv.npy", zip::write::SimpleFileOptions::default()).unwrap();
    let message = dir_err(zip.finish().unwrap().into_inner());
    assert!(message.contains("\"positions.npy\"") && message.contains("root_uv.npy"), "{message}");
}

#[test]
fn obj_errors_name_the_line() {
    let (err, path, _dir) = read_error("bad.obj", b"v 0 0 0\nv 1 1 1\nl 1 2 7\n");
    assert_names_file_offset_expected(&err, &path, 16);
    assert!(err.to_string().contains("line 3"), "{err}");
}

fn with_nan_in_strand_1(format: StrandFormat) -> Vec<u8> {
    let mut hair = sample();
    hair.strand_mut(1)[1].y = f32::NAN;
    encode_strands(&hair, format, &WriteOptions::default()).unwrap()
}

#[test]
fn non_finite_points_error_with_the_strand_or_are_dropped() {
    for (format, name) in
        [(StrandFormat::UscData, "n.data"), (StrandFormat::Ct2HairBin, "n.bin"), (StrandFormat::CyHair, "n.hair")]
    {
        let bytes = with_nan_in_strand_1(format);
        let path = Path::new(name);
        let err = read_strands_from_bytes(&bytes, path, &ReadOptions::default()).unwrap_err();
        assert!(matches!(err, FormatError::NonFinite { strand: 1, point: 1, .. }), "{err:?}");
        let message = err.to_string();
        assert!(message.contains("strand 1") && message.ends_with(&format!("in {name}")), "{message}");
        let drop = ReadOptions { non_finite: NonFinitePolicy::Drop };
        let (hair, report) = read_strands_from_bytes(&bytes, path, &drop).unwrap();
        assert_eq!((hair.num_strands(), report.dropped_non_finite), (1, 1));
        assert_eq!(hair.strand(0), sample().strand(0));
    }
    // Infinity in OBJ text too.
    let obj = b"v 0 0 0\nv inf 0 0\nl 1 2\n";
    let err = read_strands_from_bytes(obj, Path::new("i.obj"), &ReadOptions::default()).unwrap_err();
    assert!(matches!(err, FormatError::NonFinite { strand: 0, point: 1, .. }), "{err:?}");
}
