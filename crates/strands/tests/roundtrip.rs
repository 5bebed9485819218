//! Property tests: every writable format gives back the same f32 bits through
//! encode → detect → decode, on random hairstyles with empty and single-point strands where
//! the format can hold them; the formats that cannot hold them say so.

#![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

mod common;

use std::path::Path;

use common::assert_bit_identical;
use glam::Vec3;
use hairtool_strands::formats::{
    encode_strands, read_strands_from_bytes, FormatError, PlyEncoding, PlyLayout, ReadOptions, StrandFormat,
    WriteOptions,
};
use hairtool_strands::{write_strands, Hairstyle};
use proptest::prelude::*;

/// Any finite f32: normal, subnormal or zero, either sign.
fn coordinate() -> impl Strategy<Value = f32> {
    use proptest::num::f32::{NEGATIVE, NORMAL, POSITIVE, SUBNORMAL, ZERO};
    POSITIVE | NEGATIVE | NORMAL | SUBNORMAL | ZERO
}

fn point() -> impl Strategy<Value = Vec3> {
    [coordinate(), coordinate(), coordinate()].prop_map(Vec3::from_array)
}

/// Hairstyles of up to 12 strands of `min_points..=max_points` points each.
fn hairstyle(min_points: usize, max_points: usize) -> impl Strategy<Value = Hairstyle> {
    proptest::collection::vec(proptest::collection::vec(point(), min_points..=max_points), 0..12)
        .prop_map(Hairstyle::from_strands)
}

/// Hairstyles whose strands all have the same number (≥ 1) of points, for `.npz`.
fn uniform_hairstyle() -> impl Strategy<Value = Hairstyle> {
    (1usize..8, 0usize..10).prop_flat_map(|(p, n)| {
        proptest::collection::vec(proptest::collection::vec(point(), p), n).prop_map(Hairstyle::from_strands)
    })
}

/// The file name a format is written to, so detection runs as it does for users.
fn file_name(format: StrandFormat) -> &'static str {
    match format {
        StrandFormat::UscData => "h.data",
        StrandFormat::CyHair | StrandFormat::CyHairLowercase | StrandFormat::HeaderlessHair => "h.hair",
        StrandFormat::Ct2HairBin => "h.bin",
        StrandFormat::Ply => "h.ply",
        StrandFormat::Obj => "h.obj",
        StrandFormat::Npz => "h.npz",
        StrandFormat::Usda => "h.usda",
        StrandFormat::Alembic => "h.abc",
    }
}

fn round_trip(hair: &Hairstyle, format: StrandFormat, opts: &WriteOptions) -> Result<(), TestCaseError> {
    let bytes = encode_strands(hair, format, opts).map_err(|e| TestCaseError::fail(format!("{format:?}: {e}")))?;
    let (back, report) = read_strands_from_bytes(&bytes, Path::new(file_name(format)), &ReadOptions::default())
        .map_err(|e| TestCaseError::fail(format!("{format:?}: {e}")))?;
    prop_assert_eq!(report.format, format);
    assert_bit_identical(hair, &back, &format!("{format:?}"));
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn usc_ct2hair_headerless_hold_empty_and_single_point_strands(hair in hairstyle(0, 6)) {
        for format in [StrandFormat::UscData, StrandFormat::Ct2HairBin, StrandFormat::HeaderlessHair] {
            round_trip(&hair, format, &WriteOptions::default())?;
        }
    }

    #[test]
    fn cyhair_and_obj_hold_single_point_strands(hair in hairstyle(1, 6)) {
        for format in [StrandFormat::CyHair, StrandFormat::CyHairLowercase, StrandFormat::Obj] {
            round_trip(&hair, format, &WriteOptions::default())?;
        }
    }

    #[test]
    fn npz_holds_equal_length_strands(hair in uniform_hairstyle()) {
        round_trip(&hair, StrandFormat::Npz, &WriteOptions::default())?;
    }

    #[test]
    fn ply_hairutil_holds_single_point_strands(hair in hairstyle(1, 6)) {
        for ply_encoding in [PlyEncoding::BinaryLittleEndian, PlyEncoding::Ascii] {
            let opts = WriteOptions { ply_layout: PlyLayout::Hairutil, ply_encoding, ..Default::default() };
            round_trip(&hair, StrandFormat::Ply, &opts)?;
        }
    }

    #[test]
    fn ply_lineset_holds_strands_of_two_points_or_more(hair in hairstyle(2, 6)) {
        for ply_encoding in [PlyEncoding::BinaryLittleEndian, PlyEncoding::Ascii] {
            let opts = WriteOptions { ply_layout: PlyLayout::LineSet, ply_encoding, ..Default::default() };
            round_trip(&hair, StrandFormat::Ply, &opts)?;
        }
    }

    #[test]
    fn usda_writes_every_hairstyle(hair in hairstyle(0, 4)) {
        let text = String::from_utf8(encode_strands(&hair, StrandFormat::Usda, &WriteOptions::default()).unwrap()).unwrap();
        let drawn: Vec<String> = hair.strand_lengths().filter(|&n| n >= 2).map(|n| n.to_string()).collect();
        let expected = format!("int[] curveVertexCounts = [{}]", drawn.join(", "));
        prop_assert!(text.contains(&expected), "{}", text);
    }
}

/// Writes `hair` to a temporary `name` and returns the error message.
fn write_error(hair: &Hairstyle, name: &str, opts: &WriteOptions) -> String {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(name);
    let err = write_strands(&path, hair, opts).expect_err(name);
    assert!(matches!(err, FormatError::Unsupported { .. }), "{err:?}");
    assert!(!path.exists(), "a refused write must not leave a file");
    let message = err.to_string();
    assert!(message.ends_with(&format!("in {}", path.display())), "{message}");
    message
}

#[test]
fn formats_that_cannot_hold_a_strand_say_so() {
    let empty = Hairstyle::from_strands([vec![Vec3::ZERO, Vec3::X], vec![]]);
    let single = Hairstyle::from_strands([vec![Vec3::ZERO, Vec3::X], vec![Vec3::Y]]);
    let uneven = Hairstyle::from_strands([vec![Vec3::ZERO, Vec3::X], vec![Vec3::Y; 3]]);
    let m = write_error(&empty, "x.hair", &WriteOptions::default());
    assert!(m.contains("strand 1 with 0 points"), "{m}");
    let m = write_error(&empty, "x.obj", &WriteOptions::default());
    assert!(m.contains("strand 1"), "{m}");
    let m = write_error(&uneven, "x.npz", &WriteOptions::default());
    assert!(m.contains("same number of points"), "{m}");
    let m = write_error(&empty, "x.npz", &WriteOptions::default());
    assert!(m.contains("same number of points"), "{m}");
    write_error(&empty, "x.ply", &WriteOptions::default());
    let lineset = WriteOptions { ply_layout: PlyLayout::LineSet, ..Default::default() };
    write_error(&single, "x.ply", &lineset);
    let headerless = WriteOptions { format: Some(StrandFormat::HeaderlessHair), ..Default::default() };
    write_error(&Hairstyle::from_strands([vec![Vec3::ZERO; 65_536]]), "x.hair", &headerless);
}

#[test]
fn written_files_read_back_through_the_filesystem() {
    let dir = tempfile::tempdir().unwrap();
    let hair = Hairstyle::from_strands([vec![Vec3::ZERO, Vec3::X], vec![Vec3::Y, Vec3::Z]]);
    for name in ["a.data", "a.hair", "a.bin", "a.ply", "a.obj", "a.npz"] {
        let path = dir.path().join(name);
        write_strands(&path, &hair, &WriteOptions::default()).unwrap();
        let (back, _) = hairtool_strands::read_strands(&path, &ReadOptions::default()).unwrap();
        assert_bit_identical(&hair, &back, name);
    }
}

/// A strand file given as a pipe (e.g. `<(cat h.npz)`) reads as the file does: the reader
/// looks for the `.npz` file path only on regular files, whose bytes it can read twice.
#[cfg(unix)]
#[test]
fn a_pipe_reads_as_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let hair =
        Hairstyle::from_strands((0..5).map(|i| vec![Vec3::new(i as f32, 0.0, 1.0), Vec3::new(i as f32, 1.0, 2.0)]));
    for name in ["h.npz", "h.data"] {
        let file = dir.path().join(name);
        write_strands(&file, &hair, &WriteOptions::default()).unwrap();
        let fifo = dir.path().join(format!("pipe-{name}"));
        assert!(std::process::Command::new("mkfifo").arg(&fifo).status().unwrap().success());
        let bytes = std::fs::read(&file).unwrap();
        let writer = {
            let fifo = fifo.clone();
            std::thread::spawn(move || std::fs::write(fifo, bytes).unwrap())
        };
        let (from_file, _) = hairtool_strands::read_strands(&file, &ReadOptions::default()).unwrap();
        let (from_pipe, _) = hairtool_strands::read_strands(&fifo, &ReadOptions::default()).unwrap();
        writer.join().unwrap();
        assert_eq!(from_pipe, from_file, "{name}");
        assert_eq!(from_file, hair, "{name}");
    }
}
