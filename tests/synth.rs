//! `hairtool synth` on the real binary: deterministic tuples, resume, failures reported.

#![allow(clippy::unwrap_used)] // test helpers: a failed step should fail the test

use std::path::Path;
use std::process::Command;

fn hairtool(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_hairtool")).args(args).output().expect("run hairtool")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn same_seed_same_tuples_and_reruns_resume() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in");
    std::fs::create_dir_all(&input).unwrap();
    let out =
        hairtool(&["generate", "--style", "curly", "--strands", "400", "--seed", "4", "-o", s(&input.join("c.data"))]);
    assert!(out.status.success());
    std::fs::write(input.join("broken.data"), [7u8, 0, 0, 0, 1]).unwrap();
    let cfg = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/synth-small.toml");
    let run = |o: &Path| hairtool(&["synth", s(&input), "--out", s(o), "--config", s(&cfg)]);
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    let ra = run(&a);
    // One hairstyle is broken: reported on stderr, exit status 3 (partial failure), the other
    // one written.
    assert_eq!(ra.status.code(), Some(3), "{}", String::from_utf8_lossy(&ra.stderr));
    let text = String::from_utf8_lossy(&ra.stdout);
    assert!(text.contains("1 written"), "{text}");
    assert!(String::from_utf8_lossy(&ra.stderr).contains("failed broken"));
    run(&b);
    let ta = hairtool_dataset::read_tuple(&a.join("tuples/c.h5"), hairtool_dataset::Parts::ALL).unwrap();
    let tb = hairtool_dataset::read_tuple(&b.join("tuples/c.h5"), hairtool_dataset::Parts::ALL).unwrap();
    assert_eq!(ta.uniform, tb.uniform);
    assert_eq!(ta.salient, tb.salient);
    assert_eq!(ta.queries, tb.queries);
    assert_eq!(ta.mesh_faces, tb.mesh_faces);
    assert_eq!(ta.mesh_vertices, tb.mesh_vertices);
    assert_eq!(ta.info.params, tb.info.params);
    // Byte-identical files (no timestamps, timings kept outside).
    assert_eq!(std::fs::read(a.join("tuples/c.h5")).unwrap(), std::fs::read(b.join("tuples/c.h5")).unwrap());
    // A rerun skips the finished tuple.
    let again = run(&a);
    assert!(String::from_utf8_lossy(&again.stdout).contains("1 already there"));
    let m = hairtool_dataset::Manifest::load(&a.join("manifest.json")).unwrap();
    assert_eq!(m.entries.len(), 1);
    assert_eq!(m.entries[0].name, "c");
    // Nothing half-written is left.
    let leftovers: Vec<_> = std::fs::read_dir(a.join("tuples"))
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp"))
        .collect();
    assert!(leftovers.is_empty());
}

/// A synth rerun removes the temporary files of killed runs (not a live writer's), remakes
/// tuples of the old layout; `manifest --check` lists bad tuples; `train` refuses a dataset
/// with bad tuples naming them, and the old layout's message says how to make new tuples.
#[test]
fn stale_temporaries_old_layouts_and_bad_tuples() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in");
    std::fs::create_dir_all(&input).unwrap();
    // Both in the train split (by the hash of the name).
    for (name, seed) in [("h0", "1"), ("h1", "2")] {
        let o = hairtool(&[
            "generate",
            "--style",
            "straight",
            "--strands",
            "300",
            "--seed",
            seed,
            "-o",
            s(&input.join(format!("{name}.data"))),
        ]);
        assert!(o.status.success());
    }
    let cfg = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/synth-small.toml");
    let out = dir.path().join("out");
    let run = || hairtool(&["synth", s(&input), "--out", s(&out), "--config", s(&cfg)]);
    assert!(run().status.success());
    // A killed run's temporary (its pid is gone) and a live writer's (this test's pid).
    let mut child = Command::new("true").spawn().unwrap();
    let dead = child.id();
    child.wait().unwrap();
    let stale = out.join(format!("tuples/.h2.h5.tmp{dead}"));
    let live = out.join(format!("tuples/.h3.h5.tmp{}", std::process::id()));
    std::fs::write(&stale, b"half").unwrap();
    std::fs::write(&live, b"busy").unwrap();
    // A training tuple made "old": its layout attribute removed.
    let m = hairtool_dataset::Manifest::load(&out.join("manifest.json")).unwrap();
    let victim = m.entries.iter().find(|e| e.split == hairtool_dataset::Split::Train).unwrap().name.clone();
    let b = out.join(format!("tuples/{victim}.h5"));
    let before = std::fs::read(&b).unwrap();
    drop(hdf5_metno::File::open_rw(&b).unwrap().delete_attr("schema_version"));
    let check = hairtool(&["manifest", "--check", s(&out)]);
    assert_eq!(check.status.code(), Some(3));
    let text = String::from_utf8_lossy(&check.stdout);
    assert!(
        text.contains("1 good, 1 bad") && text.contains(&format!("bad {victim}:")) && text.contains("layout 1"),
        "{text}"
    );
    // train names the bad tuple and how to go on.
    let train_cfg = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/train-tiny.toml");
    let t = hairtool(&[
        "train",
        "--data",
        s(&out),
        "--config",
        s(&train_cfg),
        "--out",
        s(&dir.path().join("run")),
        "--quiet",
    ]);
    assert!(!t.status.success());
    let err = String::from_utf8_lossy(&t.stderr);
    assert!(
        err.contains(&format!("{victim}.h5")) && err.contains("hairtool synth") && err.contains("--skip-bad"),
        "{err}"
    );
    // The rerun: stale file gone, live one kept, the old tuple made again (the same bytes), the
    // other one skipped.
    let again = run();
    assert!(again.status.success());
    let text = String::from_utf8_lossy(&again.stdout);
    assert!(text.contains("1 written") && text.contains("1 already there"), "{text}");
    let err = String::from_utf8_lossy(&again.stderr);
    assert!(err.contains("removed 1 temporary"), "{err}");
    assert!(!stale.exists() && live.exists());
    assert_eq!(std::fs::read(&b).unwrap(), before);
    let check = hairtool(&["manifest", "--check", s(&out)]);
    assert!(check.status.success(), "{}", String::from_utf8_lossy(&check.stdout));
}
