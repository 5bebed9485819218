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

/// A small procedural hairstyle (no fixture needed) at `dir/NAME.data`.
fn procedural(dir: &Path, name: &str, strands: &str) -> std::path::PathBuf {
    let path = dir.join(format!("{name}.data"));
    ok(&["generate", "--style", "short", "--strands", strands, "--seed", "1", "-o", s(&path)]);
    path
}

/// A strand file cut short: its header promises more than it holds.
fn truncated(dir: &Path, from: &Path, name: &str) -> std::path::PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, &std::fs::read(from).unwrap()[..300]).unwrap();
    path
}

#[test]
fn exit_status_0_success_1_error_2_usage() {
    let dir = tempfile::tempdir().unwrap();
    let hair = procedural(dir.path(), "h", "20");
    assert_eq!(hairtool(&["info", s(&hair)]).status.code(), Some(0));
    assert_eq!(hairtool(&["info", s(&dir.path().join("missing.data"))]).status.code(), Some(1));
    assert_eq!(hairtool(&["info"]).status.code(), Some(2), "a missing argument is a usage error");
    assert_eq!(hairtool(&["info", "--no-such-flag", s(&hair)]).status.code(), Some(2));
    assert_eq!(hairtool(&["completions", "tcsh"]).status.code(), Some(2));
}

#[test]
fn synth_with_some_failed_hairstyles_exits_3_and_reports_them_in_json() {
    let dir = tempfile::tempdir().unwrap();
    let inputs = dir.path().join("in");
    std::fs::create_dir(&inputs).unwrap();
    let good = procedural(&inputs, "good", "200");
    truncated(&inputs, &good, "bad.data");
    let out = dir.path().join("synth");
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/synth-small.toml");
    let run = hairtool(&["synth", s(&inputs), "--out", s(&out), "--config", config, "--json"]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert_eq!(run.status.code(), Some(3), "{stderr}");
    // stdout holds the summary alone; what failed is also said on stderr.
    let v: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
    assert_eq!((v["written_count"].as_u64(), v["failed_count"].as_u64()), (Some(1), Some(1)), "{v}");
    assert_eq!(v["failed"][0]["name"], "bad");
    assert_eq!(v["written"][0], "good");
    assert!(v["manifest"].as_str().unwrap().ends_with("manifest.json"), "{v}");
    assert!(stderr.contains("warning: failed bad") && stderr.contains("1 of 2 hairstyles failed"), "{stderr}");

    // A bad tuple is a partial failure of `manifest --check` too.
    ok(&["manifest", "--check", s(&out)]);
    let tuple = out.join("tuples/good.h5");
    let bytes = std::fs::read(&tuple).unwrap();
    std::fs::write(&tuple, &bytes[..bytes.len() / 2]).unwrap();
    let check = hairtool(&["manifest", "--check", s(&out)]);
    assert_eq!(check.status.code(), Some(3), "{}", String::from_utf8_lossy(&check.stderr));
    assert!(String::from_utf8_lossy(&check.stdout).contains("1 bad"));
}

#[test]
fn a_closed_pipe_ends_the_command_quietly() {
    let dir = tempfile::tempdir().unwrap();
    let hair = procedural(dir.path(), "h", "20");
    let mut child = Command::new(env!("CARGO_BIN_EXE_hairtool"))
        .args(["info", "--json", s(&hair)])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take()); // the reader is gone before the first write
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked") && !err.contains("Broken pipe"), "{err}");
}

#[test]
fn global_verbosity_flags_go_before_or_after_the_command() {
    let dir = tempfile::tempdir().unwrap();
    let hair = procedural(dir.path(), "h", "20");
    for args in [["-q", "info"], ["-v", "info"], ["info", "--quiet"], ["info", "-vv"]] {
        let out = hairtool(&[args[0], args[1], s(&hair)]);
        assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
        assert!(String::from_utf8_lossy(&out.stdout).contains("strands"));
    }
    assert_eq!(hairtool(&["-q", "-v", "info", s(&hair)]).status.code(), Some(2), "-q and -v conflict");
    // RUST_LOG adds to the defaults: naming another crate keeps hairtool's error line.
    let missing = dir.path().join("missing.data");
    let with_log = |filter: &str| {
        let out = Command::new(env!("CARGO_BIN_EXE_hairtool"))
            .args(["info", s(&missing)])
            .env("RUST_LOG", filter)
            .output()
            .unwrap();
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    assert!(with_log("burn=debug").starts_with("error: "), "{}", with_log("burn=debug"));
    assert_eq!(with_log("off,hairtool=off"), "");
    // -q keeps the results and drops the info lines.
    let collection = dir.path().join("c");
    let out = hairtool(&["-q", "collection", "--count", "1", "--strands", "10", "--out", s(&collection)]);
    assert!(out.status.success() && out.stderr.is_empty(), "{}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn completions_for_each_shell() {
    for shell in ["bash", "zsh", "fish"] {
        let text = ok(&["completions", shell]);
        assert!(text.contains("hairtool") && text.contains("synth"), "{shell}");
    }
}

/// Runs a command that must fail and returns its error text (stderr).
fn failure(args: &[&str]) -> String {
    let out = hairtool(args);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(1), "hairtool {args:?}: {err}");
    assert!(!err.contains("panicked"), "{err}");
    err
}

#[test]
fn errors_name_each_path_and_each_cause_once() {
    let dir = tempfile::tempdir().unwrap();
    let hair = procedural(dir.path(), "h", "20");
    let short = truncated(dir.path(), &hair, "short.data");
    let missing = dir.path().join("missing.hair");
    let missing_mesh = dir.path().join("missing.obj");
    let camera = dir.path().join("camera.json");
    std::fs::write(&camera, r#"{"width": 3}"#).unwrap();
    let png = dir.path().join("out.png");
    let (synth_out, tuple, made) = (dir.path().join("synth"), dir.path().join("none.h5"), dir.path().join("made.data"));
    let ply = dir.path().join("x.ply");
    let cases: Vec<(Vec<&str>, Vec<&Path>)> = vec![
        (vec!["info", s(&missing)], vec![&missing]),
        (vec!["info", s(&short)], vec![&short]),
        (vec!["convert", s(&short), s(&ply)], vec![&short]),
        (vec!["mesh", s(&missing_mesh)], vec![&missing_mesh]),
        (vec!["render", s(&hair), "-o", s(&png), "--camera", s(&camera)], vec![&camera]),
        (vec!["render", s(&missing), "-o", s(&png)], vec![&missing]),
        (vec!["synth", s(&missing), "--out", s(&synth_out)], vec![&missing]),
        (vec!["inspect", s(&tuple)], vec![&tuple]),
        (vec!["generate", "--style", "short", "--bust", s(&missing_mesh), "-o", s(&made)], vec![&missing_mesh]),
    ];
    for (args, paths) in cases {
        let err = failure(&args);
        for p in paths {
            assert_eq!(err.matches(s(p)).count(), 1, "{} named more than once: {err}", p.display());
        }
        // No part of the chain said twice (the OS's "No such file" included).
        let parts: Vec<&str> = err.trim().split(": ").filter(|p| p.len() > 12).collect();
        for (i, a) in parts.iter().enumerate() {
            assert!(!parts[i + 1..].iter().any(|b| b.contains(a) || a.contains(b)), "{a:?} repeats: {err}");
        }
    }
}

#[test]
fn a_non_finite_coordinate_gets_the_flag_that_drops_it() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("nan.data");
    // USC .data: strand count, then per strand a point count and xyz floats.
    let mut bytes = 1i32.to_le_bytes().to_vec();
    bytes.extend(2i32.to_le_bytes());
    for v in [0.0f32, 0.0, 0.0, f32::NAN, 0.0, 0.0] {
        bytes.extend(v.to_le_bytes());
    }
    std::fs::write(&path, bytes).unwrap();
    let err = failure(&["info", s(&path)]);
    assert!(err.contains("non-finite") && err.contains("--drop-non-finite"), "{err}");
    ok(&["info", s(&path), "--drop-non-finite"]);
}

/// resample, subsample and filter: counts exact, reports as JSON, bad bounds refused.
#[test]
fn dataset_verbs_resample_subsample_and_filter() {
    let Some(f) = fixture("hairutil/Bangs_100.data") else { return };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r.data");
    let report = |text: String| -> hairtool_strands::edit::EditReport { serde_json::from_str(&text).unwrap() };
    let r = report(ok(&["resample", s(&f), s(&out), "--points", "32", "--json"]));
    assert_eq!((r.strands_in, r.strands_out, r.points_out), (100, 100, 3200));
    let v: serde_json::Value = serde_json::from_str(&ok(&["info", "--json", s(&out)])).unwrap();
    assert_eq!(v["points"], 3200);
    let r = report(ok(&["subsample", s(&f), s(&out), "--strands", "40", "--seed", "3", "--json"]));
    assert_eq!((r.strands_out, r.strands_dropped), (40, 60));
    let r = report(ok(&["filter", s(&f), s(&out), "--min-points", "12", "--json"]));
    assert_eq!(r.strands_out + r.strands_dropped, 100);
    let bad = hairtool(&["filter", s(&f), s(&out), "--min-points", "5", "--max-points", "2"]);
    assert_eq!(bad.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("bounds are crossed"));
}

/// clean: hair moved 3 cm into the procedural bust comes out with its points pushed out.
#[test]
fn clean_pushes_penetrating_points_out_of_the_bust() {
    let dir = tempfile::tempdir().unwrap();
    let (hair, sunk, out) = (dir.path().join("h.data"), dir.path().join("sunk.data"), dir.path().join("c.data"));
    ok(&["generate", "--style", "straight", "--strands", "200", "--seed", "1", "-o", s(&hair)]);
    ok(&["convert", s(&hair), s(&sunk), "--matrix", "1 0 0 0  0 1 0 -0.03  0 0 1 0  0 0 0 1"]);
    let text = ok(&["clean", s(&sunk), s(&out), "--off-scalp", "reroot", "--json"]);
    let r: hairtool_geometry::clean::CleanReport = serde_json::from_str(&text).unwrap();
    assert!(r.points_moved > 1000 && r.max_depth_mm > 10.0, "{r:?}");
    assert_eq!(r.strands_in, 200);
    let again: hairtool_geometry::clean::CleanReport =
        serde_json::from_str(&ok(&["clean", s(&out), s(&dir.path().join("d.data")), "--json"])).unwrap();
    assert!(again.max_depth_mm < 0.5, "cleaned hair is clean: {again:?}");
}
