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
    // One hairstyle is broken: reported, exit status 2, the other one written.
    assert_eq!(ra.status.code(), Some(2), "{}", String::from_utf8_lossy(&ra.stderr));
    let text = String::from_utf8_lossy(&ra.stdout);
    assert!(text.contains("1 written") && text.contains("broken"), "{text}");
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
