//! `hairtool train --backend tch-cpu` (LibTorch, `--features tch`) against flex on the real
//! binary: configs/train-tiny.toml on a small synthetic dataset, flex makes iteration 1 (the
//! shared weights: the backends draw their initial weights from different generators), then
//! copies of that run folder are resumed to iteration 4 on flex and on LibTorch. The draws and
//! KL noise are functions of (seed, iteration), so iterations 2-4 see the same batches; their
//! losses agree within [`RTOL`]. Needs libtorch at run time (`scripts/build-gpu.sh --test`).
#![cfg(feature = "tch")]
#![allow(clippy::unwrap_used)] // test helpers: a failed step should fail the test

use std::path::Path;
use std::process::Command;

/// Relative tolerance of LibTorch's total loss against flex's, per iteration.
const RTOL: f64 = 1e-3;

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn ok(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_hairtool")).arg("-q").args(args).output().expect("run hairtool");
    assert!(out.status.success(), "hairtool {args:?} failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// configs/train-tiny.toml with `iterations`, the model path made absolute and no periodic
/// checkpoints (the final one is written anyway).
fn tiny_config(dir: &Path, iterations: usize) -> std::path::PathBuf {
    let root = env!("CARGO_MANIFEST_DIR");
    let text = std::fs::read_to_string(format!("{root}/configs/train-tiny.toml")).unwrap();
    let lines: Vec<String> = text
        .lines()
        .map(|l| match l.split_whitespace().next() {
            Some("model") => format!("model = \"{root}/configs/model/doae-tiny.json\""),
            Some("iterations") => format!("iterations = {iterations}"),
            Some("checkpoint_every") => "checkpoint_every = 1000".into(),
            _ => l.to_string(),
        })
        .collect();
    let path = dir.join(format!("tiny-{iterations}.toml"));
    std::fs::write(&path, lines.join("\n")).unwrap();
    path
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), &target).unwrap();
        }
    }
}

/// (iteration, total loss) of the train lines of a run's metrics.jsonl.
fn losses(run: &Path) -> Vec<(u64, f64)> {
    std::fs::read_to_string(run.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|v| v["split"] == "train")
        .map(|v| (v["iteration"].as_u64().unwrap(), v["total"].as_f64().unwrap()))
        .collect()
}

#[test]
fn tiny_training_on_libtorch_matches_flex_from_the_same_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let (strands, data) = (dir.path().join("strands"), dir.path().join("data"));
    ok(&["collection", "--count", "2", "--strands", "400", "--out", s(&strands)]);
    let inputs: Vec<String> =
        std::fs::read_dir(&strands).unwrap().map(|e| e.unwrap().path().to_string_lossy().into_owned()).collect();
    let synth_config = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/synth-small.toml");
    let mut synth = vec!["synth", "--config", synth_config, "--out", s(&data)];
    synth.extend(inputs.iter().map(String::as_str));
    ok(&synth);

    let (flex, tch) = (dir.path().join("flex"), dir.path().join("tch"));
    let (one, four) = (tiny_config(dir.path(), 1), tiny_config(dir.path(), 4));
    ok(&["train", "--data", s(&data), "--config", s(&one), "--out", s(&flex)]);
    copy_dir(&flex, &tch);
    ok(&["train", "--data", s(&data), "--config", s(&four), "--out", s(&flex), "--resume"]);
    ok(&["train", "--data", s(&data), "--config", s(&four), "--out", s(&tch), "--resume", "--backend", "tch-cpu"]);

    let (f, t) = (losses(&flex), losses(&tch));
    assert_eq!(f.iter().map(|l| l.0).collect::<Vec<_>>(), [1, 2, 3, 4]);
    assert_eq!(t.iter().map(|l| l.0).collect::<Vec<_>>(), [1, 2, 3, 4]);
    assert_eq!(f[0], t[0], "iteration 1 is the shared flex one");
    for ((i, a), (_, b)) in f.iter().zip(&t).skip(1) {
        let rel = (b - a).abs() / a.abs().max(1e-12);
        eprintln!("iteration {i}: flex {a:.7} tch-cpu {b:.7} (rel {rel:.2e})");
        assert!(b.is_finite() && rel <= RTOL, "iteration {i}: flex {a} vs tch-cpu {b}");
    }
}
