#![allow(clippy::unwrap_used)]
//! `hairtool export --safetensors` on the real binary: the summary, the `--json` listing, and
//! the exit status and message of each way it can fail (the tensors themselves are checked
//! in crates/doae/tests/export.rs and, with Python's safetensors, by tests/safetensors_check.py).

use std::path::Path;
use std::process::{Command, Output};

use hairtool_doae::burn::tensor::Device;
use hairtool_doae::checkpoint::{save_checkpoint, CheckpointData, TrainState};
use hairtool_doae::{DoaeConfig, TrainConfig, Trainer};

fn hairtool(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hairtool")).args(args).output().expect("run hairtool")
}

/// A run folder with one checkpoint of a small seeded model.
fn run_folder(run: &Path) {
    let config = TrainConfig::new(DoaeConfig::new(16, 2, 1, 1, 4, 8), 1, 3, 1);
    let trainer = Trainer::new(&config, vec![Device::flex().autodiff()]).unwrap();
    let state = TrainState {
        iteration: 3,
        seed: 1,
        sampler_epoch: 0,
        sampler_cursor: 0,
        metrics_lines: 0,
        finished: false,
        hairtool_version: "test".into(),
    };
    let data = CheckpointData {
        model: trainer.model(),
        optimizer: trainer.optimizer(),
        state: &state,
        config: &config,
        mean_latent: None,
    };
    save_checkpoint(run, data).unwrap();
}

#[test]
fn export_writes_the_file_and_lists_it() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    run_folder(&run);
    let out = dir.path().join("weights/model.safetensors");
    let (run_s, out_s) = (run.to_str().unwrap(), out.to_str().unwrap());
    let o = hairtool(&["export", "--safetensors", run_s, out_s]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("model.safetensors") && text.contains("doae_peer/1") && text.contains("iteration 3"),
        "{text}"
    );
    let o = hairtool(&["export", "--safetensors", run_s, out_s, "--json"]);
    assert!(o.status.success());
    let listing: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(listing["iteration"], 3);
    let names: Vec<&str> = listing["tensors"].as_array().unwrap().iter().map(|t| t["name"].as_str().unwrap()).collect();
    assert_eq!(names[..3], ["emb.freqs", "proj_u.weight", "proj_u.bias"]);
    assert!(names.contains(&"heads.2.out.1.weight") && names.contains(&"enc.0.attn.in_proj_weight"));
    assert_eq!(listing["bytes"].as_u64().unwrap(), std::fs::metadata(&out).unwrap().len());
    let config: DoaeConfig = serde_json::from_str(listing["metadata"]["model_config"].as_str().unwrap()).unwrap();
    assert_eq!(config, DoaeConfig::new(16, 2, 1, 1, 4, 8));
}

#[test]
fn export_failures_name_the_file_and_exit_1_or_2() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("m.safetensors");
    let out_s = out.to_str().unwrap();
    let stderr = |o: &Output| String::from_utf8_lossy(&o.stderr).into_owned();

    let missing = dir.path().join("missing-run");
    let o = hairtool(&["export", "--safetensors", missing.to_str().unwrap(), out_s]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("no such checkpoint") && stderr(&o).contains("missing-run"), "{}", stderr(&o));

    let file = dir.path().join("notes.txt");
    std::fs::write(&file, "x").unwrap();
    let o = hairtool(&["export", "--safetensors", file.to_str().unwrap(), out_s]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("not a checkpoint") && stderr(&o).contains("notes.txt"), "{}", stderr(&o));

    let run = dir.path().join("run");
    run_folder(&run);
    let unwritable = file.join("m.safetensors");
    let o = hairtool(&["export", "--safetensors", run.to_str().unwrap(), unwritable.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("notes.txt/m.safetensors"), "{}", stderr(&o));
    assert!(!out.exists());

    // No format flag: a usage error.
    let o = hairtool(&["export", run.to_str().unwrap(), out_s]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--safetensors"), "{}", stderr(&o));
}
