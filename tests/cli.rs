//! The real binary on real files, in a temporary folder.

#![allow(clippy::unwrap_used)] // test helpers: a failed step should fail the test

use std::path::Path;
use std::process::{Command, Output};

use hairtool_strands::fixtures::fixture;

fn hairtool(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hairtool")).args(args).output().expect("run hairtool")
}

fn ok(args: &[&str]) -> String {
    let out = hairtool(args);
    assert!(out.status.success(), "hairtool {args:?} failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn info_json_reports_counts_and_format() {
    let Some(f) = fixture("neuralhdhair/result.hair") else { return };
    let v: serde_json::Value = serde_json::from_str(&ok(&["info", "--json", s(&f)])).unwrap();
    assert_eq!(v["strands"], 1659);
    assert_eq!(v["points"], 86344);
    assert_eq!(v["format"], "cy-hair-lowercase");
    assert_eq!(v["unit_guess"], "m");
}

#[test]
fn convert_round_trips_through_every_writable_format() {
    let Some(f) = fixture("hairutil/Bangs_100.data") else { return };
    let dir = tempfile::tempdir().unwrap();
    let reference = std::fs::read(&f).unwrap();
    for ext in ["hair", "bin", "ply", "obj", "data"] {
        let mid = dir.path().join(format!("b.{ext}"));
        ok(&["convert", s(&f), s(&mid)]);
        let back = dir.path().join(format!("back_{ext}.data"));
        ok(&["convert", s(&mid), s(&back)]);
        assert_eq!(std::fs::read(&back).unwrap(), reference, "via .{ext}");
    }
    let usd = dir.path().join("b.usda");
    ok(&["convert", s(&f), s(&usd)]);
    let text = std::fs::read_to_string(&usd).unwrap();
    assert!(text.starts_with("#usda 1.0") && text.contains("BasisCurves"));
}

#[test]
fn convert_scale_moves_millimetres_to_metres() {
    let Some(f) = fixture("hairutil/Bangs_100.data") else { return };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("m.data");
    ok(&["convert", s(&f), s(&out), "--frame", "ct2hair"]);
    let v: serde_json::Value = serde_json::from_str(&ok(&["info", "--json", s(&out)])).unwrap();
    assert_eq!(v["unit_guess"], "m");
}

#[test]
fn bad_files_fail_with_the_file_name_and_offset() {
    let dir = tempfile::tempdir().unwrap();
    let huge = dir.path().join("huge.data");
    std::fs::write(&huge, b"\xff\xff\xff\x7f\x05\x00\x00\x00ab").unwrap();
    let out = hairtool(&["info", s(&huge)]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("huge.data") && err.contains("byte"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let missing = dir.path().join("missing.hair");
    let err = String::from_utf8_lossy(&hairtool(&["info", s(&missing)]).stderr).into_owned();
    assert!(err.contains("missing.hair"), "{err}");
}

#[test]
fn convert_leaves_no_output_when_it_fails() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.data");
    std::fs::write(&bad, [1u8, 0, 0, 0, 9, 0]).unwrap();
    let out = dir.path().join("out.ply");
    assert!(!hairtool(&["convert", s(&bad), s(&out)]).status.success());
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "only the input remains");
}

#[test]
fn generate_then_render_on_the_procedural_bust() {
    let dir = tempfile::tempdir().unwrap();
    let hair = dir.path().join("wavy.data");
    ok(&["generate", "--style", "wavy", "--strands", "300", "--seed", "2", "-o", s(&hair)]);
    let v: serde_json::Value = serde_json::from_str(&ok(&["info", "--json", s(&hair)])).unwrap();
    assert_eq!(v["strands"], 300);
    assert_eq!(v["tags"]["curl"], "wavy");
    let png = dir.path().join("wavy.png");
    ok(&["render", s(&hair), "-o", s(&png), "--size", "128", "--views", "front,back"]);
    let img = image::open(&png).unwrap();
    assert_eq!((img.width(), img.height()), (256, 128));
    // Same seed, same bytes.
    let again = dir.path().join("again.data");
    ok(&["generate", "--style", "wavy", "--strands", "300", "--seed", "2", "-o", s(&again)]);
    assert_eq!(std::fs::read(&hair).unwrap(), std::fs::read(&again).unwrap());
}

#[test]
fn generate_on_the_usc_bust_with_its_roots() {
    let (Some(bust), Some(roots)) = (fixture("usc/head_model.obj"), fixture("usc/roots10k.obj")) else { return };
    let dir = tempfile::tempdir().unwrap();
    let hair = dir.path().join("p.hair");
    ok(&[
        "generate",
        "--style",
        "ponytail",
        "--strands",
        "500",
        "--bust",
        s(&bust),
        "--roots",
        s(&roots),
        "-o",
        s(&hair),
    ]);
    let v: serde_json::Value = serde_json::from_str(&ok(&["info", "--json", s(&hair)])).unwrap();
    assert_eq!(v["strands"], 500);
}

#[test]
fn mesh_reports_the_usc_bust_closed_genus_zero() {
    let Some(bust) = fixture("usc/head_model.obj") else { return };
    let v: serde_json::Value = serde_json::from_str(&ok(&["mesh", "--json", s(&bust)])).unwrap();
    assert_eq!(v["closed"], true);
    assert_eq!(v["manifold"], true);
    assert_eq!(v["outward"], true);
    assert_eq!(v["genus"], 0);
    assert_eq!(v["topology"]["faces"], 13832);
}

#[test]
fn an_open_bust_is_refused_with_what_is_open() {
    let Some(mesh) = fixture("hairstep_example/mesh.obj") else { return };
    let dir = tempfile::tempdir().unwrap();
    let out = hairtool(&[
        "generate",
        "--style",
        "short",
        "--strands",
        "10",
        "--bust",
        s(&mesh),
        "-o",
        s(&dir.path().join("x.data")),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("not a closed") && err.contains("boundary") && err.contains("mesh.obj"), "{err}");
}
