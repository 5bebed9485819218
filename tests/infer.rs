//! `hairtool infer` end to end on a synthetic case (CPU, a briefly trained tiny model): the
//! procedural dataset is synthesised, a model trained for a few steps, one held-out hairstyle
//! made into a case (its surface moved by a random similarity, its strand map, mask and
//! camera rendered), and `infer` must recover the similarity and write every output.
//! Reconstruction quality needs a trained model: see docs/infer.md for the benchmark figures.

#![allow(clippy::unwrap_used)] // test helpers: a failed step should fail the test

use std::path::{Path, PathBuf};
use std::process::Command;

use hairtool_doae::EvalReport;
use hairtool_infer::agreement::Comparison;
use hairtool_reconstruct::case::CaseTruth;
use hairtool_reconstruct::InferReport;
use hairtool_strands::{read_strands, ReadOptions};

fn hairtool(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_hairtool")).args(args).output().expect("run hairtool")
}

fn ok(out: std::process::Output) -> String {
    assert!(
        out.status.success(),
        "stdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A tiny dataset and a model trained on it for a few steps (shared by the tests of this file).
fn trained(dir: &Path) -> (PathBuf, PathBuf) {
    let coll = dir.join("collection");
    ok(hairtool(&["collection", "--count", "4", "--strands", "500", "--points-per-strand", "32", "--out", s(&coll)]));
    let synth_cfg = dir.join("synth.toml");
    std::fs::write(
        &synth_cfg,
        "queries = 20000\nbust_points = 4000\nsalient_points = 2048\nclusters = 16\nuniform_cell_mm = 4.0\nkeep_dist_mm = 4.0\nval_fraction = 0.0\ntest_fraction = 0.0\n",
    )
    .unwrap();
    let data = dir.join("synth");
    ok(hairtool(&["synth", s(&coll), "--out", s(&data), "--config", s(&synth_cfg), "--jobs", "2"]));
    let train_cfg = dir.join("train.toml");
    std::fs::write(
        &train_cfg,
        r#"batch_size = 2
iterations = 12
seed = 0
checkpoint_every = 12
[model]
width = 32
heads = 2
encoder_layers = 1
decoder_layers = 1
latent_channels = 8
tokens = 32
fourier_frequencies = 8
mlp_ratio = 2
logvar_min = -30.0
logvar_max = 20.0
layer_norm_eps = 1e-5
[optimizer]
learning_rate = 3e-3
[sampling]
uniform_points = 256
salient_points = 128
queries_per_iter = 512
"#,
    )
    .unwrap();
    let run = dir.join("run");
    let summary =
        ok(hairtool(&["train", "--data", s(&data), "--config", s(&train_cfg), "--out", s(&run), "--quiet", "--json"]));
    let summary: serde_json::Value = serde_json::from_str(&summary).unwrap();
    assert_eq!((summary["iterations"].as_u64(), summary["finished"].as_bool()), (Some(12), Some(true)), "{summary}");
    assert!(summary["last_train"]["total"].as_f64().is_some_and(f64::is_finite), "{summary}");
    (data, run)
}

#[test]
fn infer_recovers_the_similarity_and_writes_every_output() {
    let dir = tempfile::tempdir().unwrap();
    let (data, run) = trained(dir.path());
    let name = "curly_0002";
    let case = dir.path().join("case");
    ok(hairtool(&[
        "case",
        "--strands",
        s(&dir.path().join(format!("collection/{name}.data"))),
        "--tuple",
        s(&data.join(format!("tuples/{name}.h5"))),
        "--out",
        s(&case),
        "--rotate-deg",
        "25",
        "--seed",
        "3",
        "--size",
        "256",
    ]));
    let out = dir.path().join("out");
    let infer_text = ok(hairtool(&[
        "infer",
        "--mesh",
        s(&case.join("lrm.obj")),
        "--strand-map",
        s(&case.join("strand_map.png")),
        "--mask",
        s(&case.join("mask.png")),
        "--camera",
        s(&case.join("camera.json")),
        "--checkpoint",
        s(&run),
        "--out",
        s(&out),
        "--iterations",
        "8",
        "--grid-mm",
        "8",
        "--fit",
        "icp",
        "--quiet",
    ]));
    assert!(infer_text.contains("IoU"), "{infer_text}");
    for f in [
        "strands.data",
        "strands.hair",
        "strands.ply",
        "strands.usda",
        "field.h5",
        "preview_input_view.png",
        "preview_views.png",
        "maps.png",
        "report.json",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    let text = std::fs::read_to_string(out.join("report.json")).unwrap();
    let report: InferReport = serde_json::from_str(&text).unwrap();
    let truth: CaseTruth = serde_json::from_str(&std::fs::read_to_string(case.join("truth.json")).unwrap()).unwrap();
    let (found, want) = (report.transform, truth.bust_from_lrm);
    assert!((found.scale / want.scale - 1.0).abs() < 0.02, "scale {} vs {}", found.scale, want.scale);
    let angle = found.rotation_angle_deg_to(&want);
    assert!(angle < 2.0, "rotation off by {angle}°");
    // Every stage is timed; the refinement ran; Table 2 is reported.
    let stages: Vec<&str> = report.stages.iter().map(|s| s.stage.as_str()).collect();
    for st in
        ["fit", "lift", "surface", "optimise", "field", "correct", "extract", "refine-optimise", "agreement", "outputs"]
    {
        assert!(stages.contains(&st), "stage {st} missing from {stages:?}");
    }
    assert!(report.image_agreement.iou.is_finite());
    assert!(report.lift.hair_points > 100);
    // The strand count reported (and printed) is the written strands', whichever pass won.
    let (written, _) = read_strands(&out.join("strands.data"), &ReadOptions::default()).unwrap();
    assert_eq!(report.strands, written.num_strands());
    assert_eq!(report.output_pass().strands, written.num_strands());
    assert!(report.refinement_kept.is_some());
    assert!(stdout_first_line(&infer_text).starts_with(&format!("{} strands;", report.strands)), "{infer_text}");
    let field = hairtool_dataset::read_field(&out.join("field.h5")).unwrap();
    assert!(!field.points.is_empty());

    // The same case again without labels, correction and refinement (the ablations run); --json
    // prints the report it writes.
    let ablation = dir.path().join("ablation");
    let printed = ok(hairtool(&[
        "infer",
        "--mesh",
        s(&case.join("lrm.obj")),
        "--strand-map",
        s(&case.join("strand_map.png")),
        "--camera",
        s(&case.join("camera.json")),
        "--checkpoint",
        s(&run),
        "--out",
        s(&ablation),
        "--iterations",
        "4",
        "--grid-mm",
        "10",
        "--no-labels",
        "--no-correct",
        "--no-refine",
        "--quiet",
        "--json",
    ]));
    let report: InferReport =
        serde_json::from_str(&std::fs::read_to_string(ablation.join("report.json")).unwrap()).unwrap();
    assert_eq!(serde_json::from_str::<InferReport>(&printed).unwrap(), report);
    assert!(report.refined.is_none() && report.refinement_kept.is_none());
    assert!(report.first.correction.is_none());
    assert!(!report.config.use_labels && report.lift.hair_points > 0);

    // Eval --json prints the report it writes.
    let printed = ok(hairtool(&[
        "eval",
        "--checkpoint",
        s(&run),
        "--data",
        s(&data),
        "--split",
        "train",
        "--max-points",
        "2000",
        "--out",
        s(&dir.path().join("eval")),
        "--json",
    ]));
    let written = std::fs::read_to_string(dir.path().join("eval/eval-train.json")).unwrap();
    let printed: EvalReport = serde_json::from_str(&printed).unwrap();
    assert_eq!(printed.to_markdown(), serde_json::from_str::<EvalReport>(&written).unwrap().to_markdown());

    // Compare: the ground truth against its own labels agrees well.
    let cmp = ok(hairtool(&[
        "compare",
        "--strands",
        s(&case.join("truth.data")),
        "--strand-map",
        s(&case.join("strand_map.png")),
        "--camera",
        s(&case.join("camera_bust.json")),
        "--json",
    ]));
    let v: Comparison = serde_json::from_str(&cmp).unwrap();
    assert!(v.image.iou > 0.5, "{cmp}");
    assert!(v.strands_3d.is_none());

    // Latent interpolation between two hairstyles writes every step and a picture.
    let interp = dir.path().join("interp");
    ok(hairtool(&[
        "interpolate",
        s(&dir.path().join("collection/straight_0000.data")),
        s(&dir.path().join("collection/curly_0002.data")),
        "--steps",
        "2",
        "--checkpoint",
        s(&run),
        "--out",
        s(&interp),
    ]));
    for f in ["step_00.data", "step_01.data", "interpolation.png"] {
        assert!(interp.join(f).exists(), "{f} missing");
    }

    // Bad input: a missing mesh is named, nothing is written.
    let bad = hairtool(&[
        "infer",
        "--mesh",
        s(&dir.path().join("nope.obj")),
        "--strand-map",
        s(&case.join("strand_map.png")),
        "--camera",
        s(&case.join("camera.json")),
        "--checkpoint",
        s(&run),
        "--out",
        s(&dir.path().join("bad")),
    ]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("nope.obj"));

    // Backends: several devices, or a backend this build lacks, are refused up front.
    let (mesh, map, camera) = (case.join("lrm.obj"), case.join("strand_map.png"), case.join("camera.json"));
    let infer_on = |extra: &[&str]| {
        let mut args = vec![
            "infer",
            "--mesh",
            s(&mesh),
            "--strand-map",
            s(&map),
            "--camera",
            s(&camera),
            "--checkpoint",
            s(&run),
            "--out",
            s(&ablation),
        ];
        args.extend_from_slice(extra);
        String::from_utf8_lossy(&hairtool(&args).stderr).into_owned()
    };
    let err = infer_on(&["--devices", "0,1"]);
    assert!(err.contains("one device") && err.contains("--devices"), "{err}");
    if !cfg!(feature = "cuda") {
        let err = infer_on(&["--backend", "cuda"]);
        assert!(err.contains("--features cuda"), "{err}");
    }
}

fn stdout_first_line(text: &str) -> &str {
    text.lines().next().unwrap_or_default()
}
