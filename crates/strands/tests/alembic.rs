//! Alembic groom export: round trips through hairtool's own Ogawa reader (counts, bit-exact
//! centimetre positions, the groom attributes, keys and hashes as Alembic computes them), the
//! file through `write_strands`, and Blender-written files read by the same reader.

#![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

use std::path::{Path, PathBuf};

use glam::Vec3;
use hairtool_strands::formats::alembic::{
    murmur3_x64_128, read_archive, recompute_hashes, write, Archive, PropertyKind, CM_PER_M, GROOM_VERSION,
    STRAND_WIDTH_CM,
};
use hairtool_strands::formats::{detect, read_strands, FormatError, ReadOptions, StrandFormat, WriteOptions};
use hairtool_strands::{write_strands, Hairstyle};

/// Every sample's stored key is the MurmurHash3 of its bytes, every object's stored digests
/// are the SpookyHash ones Alembic's writer computes.
fn assert_keys_and_hashes(a: &Archive, context: &str) {
    fn keys(props: &[hairtool_strands::formats::alembic::Property], context: &str) {
        for p in props {
            match &p.kind {
                PropertyKind::Compound(c) => keys(c, context),
                PropertyKind::Scalar { samples, .. } | PropertyKind::Array { samples, .. } => {
                    for s in samples.iter().filter(|s| !s.bytes.is_empty()) {
                        assert_eq!(s.key, murmur3_x64_128(&s.bytes), "{context}: key of {}", p.name);
                    }
                }
            }
        }
    }
    fn visit(o: &hairtool_strands::formats::alembic::Object, context: &str) {
        keys(&o.properties, context);
        o.children.iter().for_each(|c| visit(c, context));
    }
    visit(&a.top, context);
    for (path, stored, computed) in recompute_hashes(a) {
        assert_eq!(stored, computed, "{context}: hashes of {path}");
    }
}

/// Writes, reads back and checks counts, bit-exact `x · 100` positions and the attributes.
fn round_trip(hair: &Hairstyle, context: &str) -> Archive {
    let bytes = write(hair).unwrap();
    assert_eq!(detect(&bytes, Path::new("x.bin")).unwrap(), StrandFormat::Alembic);
    let a = read_archive(&bytes).unwrap();
    let curves = a.curves().unwrap();
    assert_eq!(curves.len(), 1, "{context}");
    let c = &curves[0];
    let kept: Vec<&[Vec3]> = hair.strands().filter(|s| s.len() >= 2).collect();
    assert_eq!(c.num_vertices, kept.iter().map(|s| s.len() as i32).collect::<Vec<_>>(), "{context}");
    let expected: Vec<[u32; 3]> =
        kept.iter().flat_map(|s| s.iter()).map(|p| (*p * CM_PER_M).to_array().map(f32::to_bits)).collect();
    let got: Vec<[u32; 3]> = c.positions.iter().map(|p| p.to_array().map(f32::to_bits)).collect();
    assert!(expected == got, "{context}: positions are not bit-identical to x * 100");
    assert_eq!(c.widths, vec![STRAND_WIDTH_CM; c.positions.len()], "{context}: a width per point");
    assert_eq!(c.basis_and_type, [1, 0, 0, 0], "{context}: linear, non-periodic");

    let user = a.object("/hair").unwrap().property(".xform").unwrap().child(".userProperties").unwrap();
    let scalar_i16 = |name: &str| {
        let s = user.child(name).unwrap().first_sample().unwrap();
        i16::from_le_bytes([s.bytes[0], s.bytes[1]])
    };
    assert_eq!((scalar_i16("groom_version_major"), scalar_i16("groom_version_minor")), GROOM_VERSION);
    let tool = &user.child("groom_tool").unwrap().first_sample().unwrap().bytes;
    assert!(tool.starts_with(b"hairtool ") && tool.ends_with(&[0]), "{context}");
    let arb = a.object("/hair/hairShape").unwrap().property(".geom").unwrap().child(".arbGeomParams").unwrap();
    for name in ["groom_group_id", "groom_id"] {
        let p = arb.child(name).unwrap();
        assert!(p.metadata.contains("geoScope=uni"), "{context}: {name} is per curve");
        assert_eq!(p.first_sample().unwrap().points as usize, kept.len(), "{context}: {name}");
    }
    assert_keys_and_hashes(&a, context);
    a
}

fn strand(n: usize, seed: f32) -> Vec<Vec3> {
    (0..n)
        .map(|k| Vec3::new(seed + 0.001 * k as f32, 1.6 - 0.0031 * k as f32, (k as f32 * 0.37 + seed).sin() * 0.01))
        .collect()
}

#[test]
fn varying_points_per_strand() {
    let hair = Hairstyle::from_strands((0..40).map(|i| strand(2 + i % 17, i as f32 * 0.01)));
    round_trip(&hair, "varying");
}

#[test]
fn one_strand_and_skipped_short_ones() {
    round_trip(&Hairstyle::from_strands([strand(2, 0.1)]), "one strand");
    let hair = Hairstyle::from_strands([strand(1, 0.0), strand(5, 0.2), vec![], strand(3, 0.3)]);
    let a = round_trip(&hair, "with short strands");
    let arb = a.object("/hair/hairShape").unwrap().property(".geom").unwrap().child(".arbGeomParams").unwrap();
    let ids = &arb.child("groom_id").unwrap().first_sample().unwrap().bytes;
    assert_eq!(ids, &[1i32, 3].iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>(), "strand indices kept");
}

#[test]
fn hundred_thousand_points() {
    let hair = Hairstyle::from_strands((0..1000).map(|i| strand(100, i as f32 * 1e-4)));
    assert_eq!(hair.num_points(), 100_000);
    let bytes = write(&hair).unwrap();
    // 12 bytes of position and 4 of width a point, the per-curve arrays, some structure.
    assert!(bytes.len() < 16 * 100_000 + 12 * 1000 + 4096, "{} bytes", bytes.len());
    round_trip(&hair, "100k points");
}

#[test]
fn write_strands_picks_alembic_by_extension_and_refuses_to_read_it() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("groom.abc");
    let hair = Hairstyle::from_strands([strand(4, 0.0), strand(6, 0.5)]);
    assert_eq!(write_strands(&path, &hair, &WriteOptions::default()).unwrap(), StrandFormat::Alembic);
    assert_eq!(read_archive(&std::fs::read(&path).unwrap()).unwrap().curves().unwrap()[0].num_vertices, vec![4, 6]);
    let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(names.len(), 1, "no temporary file left: {names:?}");
    match read_strands(&path, &ReadOptions::default()) {
        Err(FormatError::Unsupported { format: StrandFormat::Alembic, .. }) => {}
        other => panic!("expected Unsupported, got {other:?}"),
    }
    let bad = Hairstyle::from_strands([vec![Vec3::ZERO, Vec3::INFINITY]]);
    let err = write_strands(&dir.path().join("bad.abc"), &bad, &WriteOptions::default()).unwrap_err();
    assert!(matches!(err, FormatError::Unsupported { .. }) && err.to_string().contains("strand 0"), "{err}");
    assert!(!dir.path().join("bad.abc").exists());
}

#[test]
fn empty_hairstyle_is_an_empty_curves_object() {
    let a = round_trip(&Hairstyle::new(), "empty");
    assert!(a.curves().unwrap()[0].positions.is_empty());
}

/// A file Blender's Alembic exporter wrote (`tests/blender_abc.py --export-reference`): curves
/// of 3 and 4 points. The committed copy is 2.3 kB; `HAIRTOOL_BLENDER_ABC` names a fresh one.
fn blender_files() -> Vec<PathBuf> {
    let mut files = vec![Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/blender_curves.abc")];
    if let Some(p) = std::env::var_os("HAIRTOOL_BLENDER_ABC") {
        files.push(PathBuf::from(p));
    }
    files
}

#[test]
fn reads_blender_written_files() {
    for path in blender_files() {
        let context = path.display().to_string();
        let a = read_archive(&std::fs::read(&path).unwrap()).unwrap();
        assert!(a.metadata.contains("_ai_Application=Blender"), "{context}: {}", a.metadata);
        let curves = a.curves().unwrap();
        assert_eq!(curves.len(), 1, "{context}");
        let c = &curves[0];
        assert_eq!(c.num_vertices, vec![3, 4], "{context}");
        // Blender writes y up: its (x, y, z) is stored as (x, z, -y).
        assert_eq!(c.positions[2], Vec3::new(0.0, 0.01, -0.2), "{context}");
        assert_eq!(c.positions[6], Vec3::new(0.12, 0.02, -0.3), "{context}");
        assert_keys_and_hashes(&a, &context);
    }
}
