#![allow(clippy::unwrap_used)]
//! The DOAE model, training loop, checkpoints and evaluation on synthetic in-memory tuples:
//! strands are analytic lines and helices with their tangents, the bust is a sphere.

use std::f32::consts::TAU;
use std::path::Path;

use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::{Device, Tensor, TensorData};
use hairtool_dataset::{Manifest, ManifestEntry, Queries, Split, Tuple, TupleInfo};
use hairtool_doae::batch::HostBatch;
use hairtool_doae::burn;
use hairtool_doae::checkpoint::{self, CheckpointData, TrainState};
use hairtool_doae::config::{AdamSettings, DoaeConfig, SamplingConfig, TrainConfig};
use hairtool_doae::latent::LatentOptimizer;
use hairtool_doae::loss::{kl_divergence, loss, Targets};
use hairtool_doae::metrics::read_metrics;
use hairtool_doae::model::{tensor_vec, Cloud, Doae};
use hairtool_doae::run::{run_eval, run_train, EvalRun, TrainRun};
use hairtool_doae::train::{iteration_batch, train, TrainOptions, Trainer};
use hairtool_doae::{evaluate, BackendKind, BaselineInputs, EvalOptions, MemorySource, Predictor, TupleSource};

const BUST_CENTRE: [f32; 3] = [0.0, 1.70, 0.0];
const BUST_RADIUS: f32 = 0.08;
const BINS: usize = 16;

/// Nearest of `n` Fibonacci-sphere directions.
fn fibonacci_bin(d: [f32; 3], n: usize) -> u16 {
    let golden = std::f32::consts::PI * (3.0 - 5f32.sqrt());
    (0..n)
        .map(|i| {
            let y = 1.0 - 2.0 * (i as f32 + 0.5) / n as f32;
            let r = (1.0 - y * y).sqrt();
            let a = golden * i as f32;
            let dot = d[0] * r * a.cos() + d[1] * y + d[2] * r * a.sin();
            (i, dot)
        })
        .fold((0, f32::NEG_INFINITY), |b, c| if c.1 > b.1 { c } else { b })
        .0 as u16
}

fn normalise(v: [f32; 3]) -> [f32; 3] {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().max(1e-12);
    [v[0] / n, v[1] / n, v[2] / n]
}

/// A hairstyle of `strands` strands hanging from the top of a sphere bust: straight lines
/// (`curly = false`) or helices around the line. Points carry unit root→tip tangents.
fn synthetic_tuple(name: &str, strands: usize, curly: bool, phase: f32) -> Tuple {
    let mut hair: Vec<([f32; 3], [f32; 3])> = Vec::new();
    for s in 0..strands {
        let a = TAU * s as f32 / strands as f32 + phase;
        let root = [BUST_CENTRE[0] + 0.07 * a.cos(), BUST_CENTRE[1] + 0.05, BUST_CENTRE[2] + 0.07 * a.sin()];
        let out = [a.cos(), 0.0, a.sin()];
        let n = 40;
        let point = |t: f32| -> [f32; 3] {
            let drop = 0.15 * t;
            let mut p = [root[0] + 0.03 * t * out[0], root[1] - drop, root[2] + 0.03 * t * out[2]];
            if curly {
                let w = TAU * 4.0 * t;
                p[0] += 0.01 * w.cos();
                p[2] += 0.01 * w.sin();
            }
            p
        };
        for k in 0..n {
            let t = k as f32 / (n - 1) as f32;
            let (p0, p1) = (point((t - 0.01).max(0.0)), point((t + 0.01).min(1.0)));
            hair.push((point(t), normalise([p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]])));
        }
    }
    let uniform_hair: Vec<[f32; 7]> = hair.iter().map(|(p, o)| [p[0], p[1], p[2], o[0], o[1], o[2], 1.0]).collect();
    // Bust samples inside the sphere on a small lattice.
    let mut bust = Vec::new();
    let step = BUST_RADIUS / 3.0;
    for i in -3i32..=3 {
        for j in -3i32..=3 {
            for k in -3i32..=3 {
                let p = [
                    BUST_CENTRE[0] + i as f32 * step,
                    BUST_CENTRE[1] + j as f32 * step,
                    BUST_CENTRE[2] + k as f32 * step,
                ];
                if ((i * i + j * j + k * k) as f32).sqrt() * step < BUST_RADIUS {
                    bust.push([p[0], p[1], p[2], 0.0, 0.0, 0.0, 0.0]);
                }
            }
        }
    }
    let mut uniform = uniform_hair.clone();
    uniform.extend(bust.iter().copied());
    let salient: Vec<[f32; 7]> = uniform_hair.iter().step_by(3).copied().collect();
    let mut q = Queries::default();
    for (i, (p, o)) in hair.iter().enumerate() {
        for j in 0..3 {
            let jit = 0.002 * (((i * 7 + j * 13) % 11) as f32 - 5.0) / 5.0;
            q.points.push([p[0] + jit, p[1] - jit, p[2] + 0.5 * jit]);
            q.sdf.push(jit.abs() - 0.004);
            q.orientation.push(*o);
            q.class.push(1);
            q.bin.push(fibonacci_bin(*o, BINS));
        }
    }
    for b in &bust {
        let d = ((b[0] - BUST_CENTRE[0]).powi(2) + (b[1] - BUST_CENTRE[1]).powi(2) + (b[2] - BUST_CENTRE[2]).powi(2))
            .sqrt();
        q.points.push([b[0], b[1], b[2]]);
        q.sdf.push(d - BUST_RADIUS);
        q.orientation.push([0.0; 3]);
        q.class.push(0);
        q.bin.push(BINS as u16);
    }
    let mut t = Tuple {
        info: TupleInfo {
            name: name.into(),
            params: serde_json::json!({ "direction_bins": BINS }),
            tags: serde_json::json!({ "curl": if curly { "curly" } else { "straight" } }),
            ..Default::default()
        },
        uniform,
        salient,
        queries: q,
        ..Default::default()
    };
    // The sampling layout, as synth writes it.
    t.arrange(uniform_hair.len(), 0, BINS, hairtool_dataset::manifest::fnv1a(name.as_bytes())).unwrap();
    t
}

/// A very small model and draw sizes: the whole suite runs in well under two minutes.
fn test_config(iterations: usize) -> TrainConfig {
    let mut c = TrainConfig::new(DoaeConfig::new(32, 2, 1, 1, 8, 16), 2, iterations, 7);
    c.sampling = SamplingConfig { uniform_points: 96, salient_points: 48, queries_per_iter: 192, ..Default::default() };
    c.optimizer = AdamSettings { learning_rate: 3e-3, ..Default::default() };
    c.checkpoint_every = iterations.max(1);
    c
}

fn dataset(n: usize) -> Vec<Tuple> {
    (0..n).map(|i| synthetic_tuple(&format!("hair_{i}"), 6, i % 2 == 1, i as f32 * 0.3)).collect()
}

fn autodiff() -> Device {
    Device::flex().autodiff()
}

fn rows_tensor(rows: &[[f32; 7]], device: &Device) -> Tensor<3> {
    Tensor::from_data(TensorData::new(rows.iter().flatten().copied().collect::<Vec<f32>>(), [1, rows.len(), 7]), device)
}

#[test]
fn output_shapes_and_chunked_decoding() {
    let device = Device::flex();
    let config = DoaeConfig::new(32, 2, 1, 1, 8, 16);
    let model = config.init(&device);
    let t = synthetic_tuple("a", 4, false, 0.0);
    let (u, s) = (&t.uniform[..100], &t.salient[..40]);
    let uniform = Cloud::from_rows(&[u, u], 16, &device);
    let salient = Cloud::from_rows(&[s, s], 16, &device);
    let (mean, logvar) = model.encode(uniform, salient);
    assert_eq!(mean.dims(), [2, 32, 8]);
    assert_eq!(logvar.dims(), [2, 32, 8]);
    let lv = tensor_vec(logvar);
    assert!(lv.iter().all(|v| (-30.0..=20.0).contains(v)));
    let q: Vec<[f32; 3]> = t.queries.points[..50].to_vec();
    let qt =
        Tensor::<3>::from_data(TensorData::new(q.iter().flatten().copied().collect::<Vec<f32>>(), [1, 50, 3]), &device);
    let z = mean.narrow(0, 0, 1);
    let d = model.decode(z.clone(), qt);
    assert_eq!(d.sdf.dims(), [1, 50, 1]);
    assert_eq!(d.orientation.dims(), [1, 50, 3]);
    assert_eq!(d.class_logits.dims(), [1, 50, 2]);
    let chunked = model.decode_chunked(z, &q, 7);
    assert_eq!((chunked.sdf.len(), chunked.orientation.len(), chunked.class_logits.len()), (50, 50, 50));
    for (a, b) in chunked.sdf.iter().zip(tensor_vec(d.sdf)) {
        assert!((a - b).abs() < 1e-5, "{a} vs {b}");
    }
    let ori: Vec<f32> = chunked.orientation.iter().flatten().copied().collect();
    for (a, b) in ori.iter().zip(tensor_vec(d.orientation)) {
        assert!((a - b).abs() < 1e-5, "{a} vs {b}");
    }
}

/// The position normalisation is exactly an affine change of the input positions: a model
/// embedding `(x − c) / h` gives the outputs of the same weights on raw `(x − c) / h`.
#[test]
fn position_normalisation_is_the_affine_map_of_the_inputs() {
    let device = Device::flex();
    let raw = DoaeConfig::new(32, 2, 1, 1, 8, 16);
    let mut normalised = raw.clone();
    normalised.position_centre_m = [0.05, 1.6, -0.02];
    normalised.position_half_extent_m = 0.4;
    let (a, b) = (raw.init_seeded(&device, 7), normalised.init_seeded(&device, 7));
    let map = |rows: &[[f32; 7]]| -> Vec<[f32; 7]> {
        rows.iter()
            .map(|r| {
                let mut m = *r;
                for k in 0..3 {
                    m[k] = (r[k] - normalised.position_centre_m[k]) / normalised.position_half_extent_m;
                }
                m
            })
            .collect()
    };
    let t = synthetic_tuple("a", 4, true, 0.0);
    let (u, s) = (&t.uniform[..100], &t.salient[..40]);
    let (um, sm) = (map(u), map(s));
    let (mean_b, _) = b.encode(Cloud::from_rows(&[u], 16, &device), Cloud::from_rows(&[s], 16, &device));
    let (mean_a, _) = a.encode(Cloud::from_rows(&[&um], 16, &device), Cloud::from_rows(&[&sm], 16, &device));
    let (mean_a, mean_b) = (tensor_vec(mean_a), tensor_vec(mean_b));
    for (x, y) in mean_a.iter().zip(&mean_b) {
        assert!((x - y).abs() < 1e-4, "{x} vs {y}");
    }
    let q: Vec<[f32; 3]> = t.queries.points[..50].to_vec();
    let qm: Vec<[f32; 3]> = map(&q.iter().map(|p| [p[0], p[1], p[2], 0.0, 0.0, 0.0, 0.0]).collect::<Vec<_>>())
        .iter()
        .map(|r| [r[0], r[1], r[2]])
        .collect();
    let z = Tensor::<3>::from_data(TensorData::new(mean_b.clone(), [1, 32, 8]), &device);
    let (da, db) = (a.decode_chunked(z.clone(), &qm, 64), b.decode_chunked(z, &q, 64));
    for (x, y) in da.sdf.iter().zip(&db.sdf) {
        assert!((x - y).abs() < 1e-4, "{x} vs {y}");
    }
    // A different base changes the embedding (the switch is not ignored).
    let mut based = raw.clone();
    based.frequency_base = std::f32::consts::PI;
    let dc = based.init_seeded(&device, 7).decode_chunked(
        Tensor::<3>::from_data(TensorData::new(mean_b, [1, 32, 8]), &device),
        &qm,
        64,
    );
    assert!(da.sdf.iter().zip(&dc.sdf).any(|(x, y)| (x - y).abs() > 1e-3));
}

#[test]
fn encoder_is_invariant_to_permuting_its_input_points() {
    let device = Device::flex();
    let model = DoaeConfig::new(32, 2, 1, 1, 8, 16).init(&device);
    let t = synthetic_tuple("a", 5, true, 0.1);
    let uniform: Vec<[f32; 7]> = t.uniform[..120].to_vec();
    let salient: Vec<[f32; 7]> = t.salient[..60].to_vec();
    let tu = hairtool_doae::fps::farthest_point_sampling_rows(&uniform, 16, 0);
    let ts = hairtool_doae::fps::farthest_point_sampling_rows(&salient, 16, 0);
    let cloud = |rows: &[[f32; 7]], toks: &[usize]| Cloud {
        points: rows_tensor(rows, &device),
        tokens: rows_tensor(&toks.iter().map(|&i| rows[i]).collect::<Vec<_>>(), &device),
    };
    let (m0, l0) = model.encode(cloud(&uniform, &tu), cloud(&salient, &ts));
    // Reverse and rotate the clouds; the tokens are the same rows.
    let perm_u: Vec<[f32; 7]> = uniform.iter().rev().copied().collect();
    let mut perm_s = salient.clone();
    perm_s.rotate_left(17);
    let tok_u: Vec<[f32; 7]> = tu.iter().map(|&i| uniform[i]).collect();
    let tok_s: Vec<[f32; 7]> = ts.iter().map(|&i| salient[i]).collect();
    let (m1, l1) = model.encode(
        Cloud { points: rows_tensor(&perm_u, &device), tokens: rows_tensor(&tok_u, &device) },
        Cloud { points: rows_tensor(&perm_s, &device), tokens: rows_tensor(&tok_s, &device) },
    );
    for (a, b) in tensor_vec(m0).iter().zip(tensor_vec(m1)).chain(tensor_vec(l0).iter().zip(tensor_vec(l1))) {
        assert!((a - b).abs() < 1e-5, "{a} vs {b}");
    }
}

/// Visits every float parameter and records whether its gradient exists and is non-zero.
struct GradCheck<'a> {
    grads: &'a burn::tensor::Gradients,
    missing: Vec<String>,
    seen: usize,
    path: Vec<String>,
}

impl ModuleVisitor for GradCheck<'_> {
    fn enter_module(&mut self, name: &str, _: &str) {
        self.path.push(name.to_string());
    }
    fn exit_module(&mut self, _: &str, _: &str) {
        self.path.pop();
    }
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.seen += 1;
        let nonzero = param.val().grad(self.grads).is_some_and(|g| tensor_vec(g).iter().any(|v| *v != 0.0));
        if !nonzero {
            self.missing.push(self.path.join("."));
        }
    }
}

#[test]
fn gradients_reach_every_parameter() {
    let config = test_config(1);
    let source = MemorySource::new(dataset(2)).unwrap();
    let (batch, noise) = iteration_batch(&source, &config, 0).unwrap();
    let device = autodiff();
    let model = config.model().unwrap().init_seeded(&device, 3);
    let db = batch.to_device(&device);
    let (mean, logvar) = model.encode(db.uniform, db.salient);
    let dims = mean.dims();
    let z =
        Doae::reparameterise(mean.clone(), logvar.clone(), Tensor::from_data(TensorData::new(noise, dims), &device));
    let l = loss(&model.decode(z, db.queries), &db.targets, &config.loss, Some(kl_divergence(mean, logvar)));
    let grads = l.total.backward();
    let mut check = GradCheck { grads: &grads, missing: Vec::new(), seen: 0, path: Vec::new() };
    model.visit(&mut check);
    assert!(check.seen > 50, "{} parameters visited", check.seen);
    assert!(check.missing.is_empty(), "parameters without gradient: {:?}", check.missing);
}

#[test]
fn loss_halves_in_a_short_run() {
    let mut config = test_config(80);
    config.log_every = 1;
    let source = MemorySource::new(dataset(2)).unwrap();
    let mut trainer = Trainer::new(&config, vec![autodiff()]).unwrap();
    let losses: Vec<f32> = (0..config.iterations)
        .map(|i| {
            let (b, n) = iteration_batch(&source, &config, i).unwrap();
            trainer.step(&b, &n).total
        })
        .collect();
    let first = losses[..5].iter().sum::<f32>() / 5.0;
    let last = losses[losses.len() - 5..].iter().sum::<f32>() / 5.0;
    assert!(last < 0.5 * first, "loss {first} -> {last}");
}

fn outputs(model: &Doae, batch: &HostBatch, device: &Device) -> Vec<u32> {
    let db = batch.to_device(device);
    let (mean, logvar) = model.encode(db.uniform, db.salient);
    let d = model.decode(mean.clone(), db.queries);
    [mean, logvar, d.sdf, d.orientation, d.class_logits].into_iter().flat_map(tensor_vec).map(f32::to_bits).collect()
}

#[test]
fn checkpoint_round_trip_is_bit_identical() {
    let config = test_config(2);
    let source = MemorySource::new(dataset(2)).unwrap();
    let mut trainer = Trainer::new(&config, vec![autodiff()]).unwrap();
    for i in 0..2 {
        let (b, n) = iteration_batch(&source, &config, i).unwrap();
        trainer.step(&b, &n);
    }
    let dir = tempfile::tempdir().unwrap();
    let state = TrainState {
        iteration: 2,
        seed: 7,
        sampler_epoch: 2,
        sampler_cursor: 0,
        metrics_lines: 0,
        finished: false,
        hairtool_version: "test".into(),
    };
    let z = Tensor::<3>::ones([1, 32, 8], &Device::flex());
    let saved = checkpoint::save_checkpoint(
        dir.path(),
        CheckpointData {
            model: trainer.model(),
            optimizer: trainer.optimizer(),
            state: &state,
            config: &config,
            mean_latent: Some(&z),
        },
    )
    .unwrap();
    assert_eq!(checkpoint::latest_checkpoint(dir.path()).unwrap(), Some(saved.clone()));
    let plain = Device::flex();
    let loaded = checkpoint::load_checkpoint(&saved, &plain).unwrap();
    assert_eq!(loaded.state, state);
    assert_eq!(loaded.config, config);
    assert_eq!(tensor_vec(loaded.mean_latent.unwrap()), vec![1.0; 32 * 8]);
    let (b, _) = iteration_batch(&source, &config, 5).unwrap();
    assert_eq!(outputs(&trainer.model().valid(), &b, &plain), outputs(&loaded.model, &b, &plain));
    // Nothing but the one checkpoint and its pointer is left behind.
    let names: Vec<String> =
        std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    assert!(names.iter().all(|n| !n.starts_with(".tmp")), "{names:?}");
}

fn train_losses(run: &Path) -> Vec<(usize, [u32; 5])> {
    read_metrics(&run.join("metrics.jsonl"))
        .unwrap()
        .into_iter()
        .map(|l| {
            (l.iteration, [l.loss.total, l.loss.sdf, l.loss.orientation, l.loss.class, l.loss.kl].map(f32::to_bits))
        })
        .collect()
}

/// CPU training options into `out`, stopping after `stop_after` iterations when given.
fn options(out: &Path, resume: bool, stop_after: Option<usize>) -> TrainOptions {
    TrainOptions {
        out: out.to_path_buf(),
        resume,
        devices: vec![autodiff()],
        progress: false,
        stop_after,
        time_budget: None,
    }
}

#[test]
fn killed_and_resumed_run_repeats_the_uninterrupted_loss_curve() {
    let mut config = test_config(8);
    config.checkpoint_every = 3;
    config.val_every = 4;
    let source = MemorySource::new(dataset(3)).unwrap();
    let val = MemorySource::new(vec![synthetic_tuple("val", 5, true, 0.7)]).unwrap();
    let whole = tempfile::tempdir().unwrap();
    let report = train(&config, &source, Some(&val), &options(whole.path(), false, None)).unwrap();
    assert!(report.finished && report.iterations == 8);

    let split = tempfile::tempdir().unwrap();
    // "Killed" after 5 iterations: the last checkpoint is at 3; iterations 4 and 5 (and the
    // validation at 4) are lost and redone.
    let stopped = train(&config, &source, Some(&val), &options(split.path(), false, Some(5))).unwrap();
    assert!(!stopped.finished);
    assert_eq!(checkpoint::latest_checkpoint(split.path()).unwrap().unwrap().file_name().unwrap(), "ckpt-00000003");
    // Without --resume an existing run is refused.
    assert!(train(&config, &source, Some(&val), &options(split.path(), false, None)).is_err());
    let resumed = train(&config, &source, Some(&val), &options(split.path(), true, None)).unwrap();
    assert!(resumed.finished);
    assert_eq!(train_losses(whole.path()), train_losses(split.path()));
    assert_eq!(train_losses(whole.path()).len(), 8 + 2);

    let a = checkpoint::load_checkpoint(&report.checkpoint.unwrap(), &Device::flex()).unwrap();
    let b = checkpoint::load_checkpoint(&resumed.checkpoint.unwrap(), &Device::flex()).unwrap();
    let (batch, _) = iteration_batch(&source, &config, 11).unwrap();
    assert_eq!(outputs(&a.model, &batch, &Device::flex()), outputs(&b.model, &batch, &Device::flex()));
    let (za, zb) = (tensor_vec(a.mean_latent.unwrap()), tensor_vec(b.mean_latent.unwrap()));
    assert_eq!(za.len(), 32 * 8);
    assert_eq!(za, zb);
    assert!(whole.path().join("loss.png").exists());
    // A resumed finished run with a different model is refused, naming what changed.
    let mut other = config.clone();
    other.seed = 8;
    let e = train(&other, &source, Some(&val), &options(split.path(), true, None)).err().unwrap().to_string();
    assert!(e.contains("changed: seed") && e.contains("iterations"), "{e}");
}

/// A checkpoint is written when `checkpoint_minutes` have passed, whatever `checkpoint_every`
/// says; a run killed before its first checkpoint resumes only with its own settings.
#[test]
fn checkpoints_come_by_time_too_and_a_run_resumes_with_its_own_settings() {
    let mut config = test_config(6);
    config.checkpoint_every = 1000;
    config.checkpoint_minutes = 1e-9; // every iteration
    let source = MemorySource::new(dataset(2)).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let stopped = train(&config, &source, None, &options(dir.path(), false, Some(4))).unwrap();
    assert!(!stopped.finished);
    assert_eq!(checkpoint::latest_checkpoint(dir.path()).unwrap().unwrap().file_name().unwrap(), "ckpt-00000004");

    // Killed before any checkpoint (a long interval): resuming with other settings is refused.
    let early = tempfile::tempdir().unwrap();
    let mut slow = config.clone();
    slow.checkpoint_minutes = 60.0;
    train(&slow, &source, None, &options(early.path(), false, Some(2))).unwrap();
    assert!(checkpoint::latest_checkpoint(early.path()).unwrap().is_none());
    let mut other = slow.clone();
    other.batch_size += 1;
    let e = train(&other, &source, None, &options(early.path(), true, None)).err().unwrap().to_string();
    assert!(e.contains("changed: batch_size") && e.contains("config.json"), "{e}");
    // The iteration count may change.
    let mut longer = slow.clone();
    longer.iterations = 7;
    assert!(train(&longer, &source, None, &options(early.path(), true, None)).unwrap().finished);
}

#[test]
fn latent_optimisation_moves_only_the_latent() {
    let config = test_config(1);
    let device = autodiff();
    let model = config.model().unwrap().init_seeded(&device, 1).frozen();
    let before = outputs_params(&model);
    let t = synthetic_tuple("a", 6, true, 0.0);
    let n = 200;
    let q: Vec<f32> = t.queries.points[..n].iter().flatten().copied().collect();
    let queries = Tensor::<3>::from_data(TensorData::new(q, [1, n, 3]), &device);
    let ori: Vec<f32> = t.queries.orientation[..n].iter().flatten().copied().collect();
    let targets = Targets::from_slices(1, n, &t.queries.sdf[..n], &ori, &t.queries.class[..n], &device);
    let z0 = Tensor::<3>::zeros([1, 32, 8], &device);
    let mut opt = LatentOptimizer::new(z0, &AdamSettings { learning_rate: 5e-2, ..Default::default() });
    let first = opt.step(&model, queries.clone(), &targets, &config.loss).total;
    let mut last = first;
    for _ in 0..30 {
        last = opt.step(&model, queries.clone(), &targets, &config.loss).total;
    }
    assert!(last < first, "latent loss {first} -> {last}");
    assert!(tensor_vec(opt.latent()).iter().any(|v| *v != 0.0));
    assert_eq!(outputs_params(&model), before, "the decoder must not change");
}

/// The inference objective: with every weight 1 it is the training loss without KL; with the
/// terms on disjoint queries it still optimises and leaves the decoder alone.
#[test]
fn masked_latent_objective() {
    use hairtool_doae::loss::{loss, masked_loss, MaskedTargets};
    let config = test_config(1);
    let device = autodiff();
    let model = config.model().unwrap().init_seeded(&device, 2).frozen();
    let before = outputs_params(&model);
    let t = synthetic_tuple("b", 6, false, 0.0);
    let n = 240;
    let q: Vec<f32> = t.queries.points[..n].iter().flatten().copied().collect();
    let queries = Tensor::<3>::from_data(TensorData::new(q, [1, n, 3]), &device);
    let ori: Vec<f32> = t.queries.orientation[..n].iter().flatten().copied().collect();
    let (sdf, class) = (&t.queries.sdf[..n], &t.queries.class[..n]);
    let ones = vec![1.0; n];
    let all = MaskedTargets::from_slices(sdf, &ori, class, &ones, &ones, &ones, &device);
    let z0 = Tensor::<3>::zeros([1, 32, 8], &device);
    let decoded = model.decode(z0.clone(), queries.clone());
    let plain = loss(&decoded, &all.targets, &config.loss, None).values();
    let masked = masked_loss(&decoded, &all, &config.loss).values();
    assert!((plain.total - masked.total).abs() <= 1e-5 * plain.total.abs().max(1.0), "{plain:?} vs {masked:?}");
    // Disjoint thirds: sdf on the first, orientation on the second, class on the last.
    let third = |k: usize| (0..n).map(|i| if i * 3 / n == k { 1.0 } else { 0.0 }).collect::<Vec<f32>>();
    let split = MaskedTargets::from_slices(sdf, &ori, class, &third(0), &third(1), &third(2), &device);
    let mut opt = LatentOptimizer::new(z0, &AdamSettings { learning_rate: 5e-2, ..Default::default() });
    let first = opt.step_masked(&model, queries.clone(), &split, &config.loss).total;
    let mut last = first;
    for _ in 0..30 {
        last = opt.step_masked(&model, queries.clone(), &split, &config.loss).total;
    }
    assert!(last < first, "masked latent loss {first} -> {last}");
    assert_eq!(outputs_params(&model), before, "the decoder must not change");
}

/// Every parameter value, as bits.
fn outputs_params(model: &Doae) -> Vec<u32> {
    struct Collect(Vec<u32>);
    impl ModuleVisitor for Collect {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            self.0.extend(tensor_vec(param.val().inner()).into_iter().map(f32::to_bits));
        }
    }
    let mut c = Collect(Vec::new());
    model.visit(&mut c);
    c.0
}

#[test]
fn evaluation_splits_curly_and_straight() {
    let config = test_config(1);
    let source = MemorySource::new(dataset(4)).unwrap();
    let model = config.model().unwrap().init(&Device::flex());
    let report = evaluate(
        &model,
        &source,
        &config,
        &EvalOptions { max_points: 100, ..Default::default() },
        &Device::flex(),
        "test",
        "untrained",
        &BaselineInputs::default(),
    )
    .unwrap();
    assert_eq!((report.curly.hairstyles, report.straight.hairstyles, report.total.hairstyles), (2, 2, 4));
    assert!(report.total.mean_angle_deg.mean.is_finite() && report.total.mse.mean.is_finite());
    assert!(report.hairstyles.iter().all(|h| h.points == 100));
    assert!(report.to_markdown().contains("| curly | 2 |"));
}

/// A CPU training of `data` with the configuration file `config` into `out`.
fn flex_run(data: &Path, config: std::path::PathBuf, out: &Path) -> TrainRun {
    TrainRun {
        data: data.to_path_buf(),
        config: Some(config),
        out: out.to_path_buf(),
        resume: false,
        backend: BackendKind::Flex,
        devices: vec![],
        progress: false,
        minutes: None,
        skip_bad: false,
    }
}

/// Writes `synthetic_tuple("h{i}", ...)` for every split given, with its manifest, into `data`.
fn write_dataset(data: &Path, splits: &[Split]) {
    let mut manifest = Manifest {
        hairtool_version: "test".into(),
        params: serde_json::json!({ "direction_bins": BINS }),
        entries: Vec::new(),
    };
    for (i, &split) in splits.iter().enumerate() {
        let t = synthetic_tuple(&format!("h{i}"), 5, i % 2 == 0, i as f32);
        let file = std::path::PathBuf::from(format!("tuples/h{i}.h5"));
        hairtool_dataset::write_tuple(&data.join(&file), &t, 0).unwrap();
        manifest.entries.push(ManifestEntry {
            name: t.info.name.clone(),
            file,
            source: String::new(),
            split,
            tags: t.info.tags.clone(),
            counts: serde_json::Value::Null,
        });
    }
    manifest.save(&data.join("manifest.json")).unwrap();
}

#[test]
fn hdf5_dataset_trains_and_evaluates_through_the_manifest() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    write_dataset(&data, &[Split::Train, Split::Train, Split::Val, Split::Test, Split::Test]);
    let mut config = test_config(3);
    config.val_every = 2;
    let config_path = dir.path().join("train.json");
    config.save_json(&config_path).unwrap();
    let out = dir.path().join("run");
    let run = flex_run(&data, config_path, &out);
    let report = run_train(&run).unwrap();
    assert!(report.finished && report.last_val.is_some());
    // A time budget ends the run early with a final checkpoint (mean latent included).
    let budget_out = dir.path().join("budget");
    let budget = run_train(&TrainRun { out: budget_out.clone(), minutes: Some(0.0), ..run.clone() }).unwrap();
    assert!(budget.finished);
    assert_eq!(budget.iterations, 1);
    let last = hairtool_doae::checkpoint::latest_checkpoint(&budget_out).unwrap().unwrap();
    assert!(last.join(hairtool_doae::checkpoint::MEAN_LATENT_FILE).exists());
    let lines = read_metrics(&out.join("metrics.jsonl")).unwrap();
    assert_eq!(lines.iter().filter(|l| l.split == "val").count(), 1);
    let source = hairtool_doae::Hdf5Source::open_all_good(&data, Split::Train).unwrap();
    assert_eq!(source.len(), 2);
    assert_eq!(source.name(1), "h1");
    // Every logged train step records its data wait and the skipped draws (none here).
    let train_lines: Vec<_> = lines.iter().filter(|l| l.split == "train").collect();
    assert!(train_lines.iter().all(|l| l.data_wait_s.is_some_and(|w| w >= 0.0) && l.skipped_draws == Some(0)));
    let eval = EvalRun {
        checkpoint: out.clone(),
        data,
        split: Split::Test,
        backend: BackendKind::Flex,
        device: 0,
        options: EvalOptions::default(),
        out: None,
    };
    let (report, json, md) = run_eval(&eval).unwrap();
    assert_eq!(report.total.hairstyles, 2);
    assert!(json.exists() && md.exists());
}

#[test]
fn data_parallel_step_matches_the_single_device_step() {
    // Two "devices" on the CPU exercise the split / fork / gradient-sum path of --devices.
    let config = test_config(3);
    let source = MemorySource::new(dataset(2)).unwrap();
    let mut single = Trainer::new(&config, vec![autodiff()]).unwrap();
    let mut multi = Trainer::new(&config, vec![autodiff(), autodiff()]).unwrap();
    for i in 0..3 {
        let (b, n) = iteration_batch(&source, &config, i).unwrap();
        let (a, c) = (single.step(&b, &n), multi.step(&b, &n));
        assert!(
            (a.total - c.total).abs() <= 1e-4 * a.total.abs().max(1.0),
            "iteration {i}: {} vs {}",
            a.total,
            c.total
        );
    }
}

#[test]
fn training_attention_path_matches_the_inference_path() {
    // 20 000 queries: the autodiff decoder chunks its query path and uses the surrogate
    // softmax; the plain one uses burn's fused (flash) attention. Same function.
    let device = autodiff();
    let model = DoaeConfig::new(32, 2, 1, 1, 8, 16).init_seeded(&device, 5);
    let n = 20_000;
    let q: Vec<f32> = (0..n * 3).map(|i| ((i * 7919 % 1000) as f32 / 1000.0 - 0.5) * 0.3).collect();
    let z: Vec<f32> = (0..32 * 8).map(|i| ((i * 31 % 17) as f32 - 8.0) * 0.1).collect();
    let run = |model: &Doae, device: &Device| {
        let zt = Tensor::<3>::from_data(TensorData::new(z.clone(), [1, 32, 8]), device);
        let qt = Tensor::<3>::from_data(TensorData::new(q.clone(), [1, n, 3]), device);
        let d = model.decode(zt, qt);
        [d.sdf, d.orientation, d.class_logits].into_iter().flat_map(|t| tensor_vec(t.inner())).collect::<Vec<f32>>()
    };
    let train_path = run(&model, &device);
    let infer_path = run(&model.valid(), &Device::flex());
    assert_eq!(train_path.len(), n * 6);
    for (a, b) in train_path.iter().zip(&infer_path) {
        assert!((a - b).abs() < 1e-4, "{a} vs {b}");
    }
}

/// The baselines: the nearest training hairstyle of a hairstyle that is itself in the training
/// set is itself, so its field is close to the truth (not exact: uniform rows are cell centres,
/// queries are elsewhere); the mean-latent decoder needs the latent and runs on it.
#[test]
fn baselines_nearest_training_and_mean_latent() {
    let config = test_config(1);
    let source = MemorySource::new(dataset(4)).unwrap();
    let model = config.model().unwrap().init(&Device::flex());
    let options = EvalOptions { max_points: 200, predictor: Predictor::NearestTraining, ..Default::default() };
    let nearest = evaluate(
        &model,
        &source,
        &config,
        &options,
        &Device::flex(),
        "test",
        "-",
        &BaselineInputs { mean_latent: None, train: Some(&source) },
    )
    .unwrap();
    assert!(nearest.total.mean_angle_deg.mean < 25.0, "{:?}", nearest.total);
    let missing =
        evaluate(&model, &source, &config, &options, &Device::flex(), "test", "-", &BaselineInputs::default());
    assert!(missing.is_err());
    let m = config.model().unwrap();
    let z = hairtool_doae::checkpoint::latent_tensor(
        vec![0.0; 2 * m.tokens * m.latent_channels],
        2 * m.tokens,
        m.latent_channels,
        &Device::flex(),
    );
    let options = EvalOptions { max_points: 100, predictor: Predictor::MeanLatent, ..Default::default() };
    let mean = evaluate(
        &model,
        &source,
        &config,
        &options,
        &Device::flex(),
        "test",
        "-",
        &BaselineInputs { mean_latent: Some(z), train: None },
    )
    .unwrap();
    assert_eq!(mean.total.hairstyles, 4);
    assert!(mean.total.mean_angle_deg.mean.is_finite());
    assert!(mean.total.mean_angle_deg.mean > nearest.total.mean_angle_deg.mean);
}

/// A dataset with a truncated tuple is refused before the first step, every bad file named;
/// with `skip_bad` it trains without it.
#[test]
fn bad_tuples_are_listed_before_the_first_step_and_skip_bad_leaves_them_out() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    write_dataset(&data, &[Split::Train; 4]);
    // h1 truncated, h3 gone.
    let h1 = data.join("tuples/h1.h5");
    let bytes = std::fs::read(&h1).unwrap();
    std::fs::write(&h1, &bytes[..bytes.len() / 3]).unwrap();
    std::fs::remove_file(data.join("tuples/h3.h5")).unwrap();
    let config_path = dir.path().join("train.json");
    test_config(2).save_json(&config_path).unwrap();
    let run = flex_run(&data, config_path, &dir.path().join("run"));
    let e = run_train(&run).unwrap_err();
    assert!(matches!(e, hairtool_doae::DoaeError::BadTuples { count: 2, .. }), "{e}");
    let e = e.to_string();
    assert!(e.contains("h1.h5") && e.contains("h3.h5") && !e.contains("h0.h5"), "{e}");
    assert!(!dir.path().join("run").join("metrics.jsonl").exists(), "nothing trained");
    let report = run_train(&TrainRun { skip_bad: true, ..run }).unwrap();
    assert!(report.finished);
    assert_eq!(report.left_out.iter().map(|b| b.name.as_str()).collect::<Vec<_>>(), ["h1", "h3"]);
    assert!(report.skipped.is_empty());
}

/// A source whose hairstyle `bad` fails to read (a file that breaks during the run).
struct Failing {
    inner: MemorySource,
    bad: usize,
}

impl TupleSource for Failing {
    fn len(&self) -> usize {
        self.inner.len()
    }
    fn name(&self, i: usize) -> String {
        self.inner.name(i)
    }
    fn tags(&self, i: usize) -> serde_json::Value {
        self.inner.tags(i)
    }
    fn open(&self, i: usize) -> hairtool_doae::Result<Box<dyn hairtool_dataset::RowSource + '_>> {
        if i == self.bad {
            return Err(hairtool_doae::DoaeError::Data { what: "read failed, in h1.h5".into() });
        }
        self.inner.open(i)
    }
}

/// A tuple that fails to read mid-run is skipped (its draws go to the next hairstyle),
/// counted in the metrics and the report; the run finishes.
#[test]
fn a_tuple_that_fails_mid_run_is_skipped_and_counted() {
    let mut config = test_config(4);
    config.loader_threads = 3;
    config.prefetch_batches = 2;
    let source = Failing { inner: MemorySource::new(dataset(3)).unwrap(), bad: 1 };
    let out = tempfile::tempdir().unwrap();
    let options = TrainOptions {
        out: out.path().to_path_buf(),
        resume: false,
        devices: vec![autodiff()],
        progress: false,
        stop_after: None,
        time_budget: None,
    };
    let report = train(&config, &source, None, &options).unwrap();
    assert!(report.finished);
    assert_eq!(report.skipped.len(), 1);
    assert_eq!(report.skipped[0].0, source.name(1));
    assert!(report.skipped[0].1.contains("h1.h5"));
    // 4 iterations of 2 over 3 hairstyles: hairstyle 1 is drawn 2 or 3 times.
    assert!(report.skipped_draws >= 2, "{}", report.skipped_draws);
    let lines = read_metrics(&out.path().join("metrics.jsonl")).unwrap();
    assert_eq!(lines.last().and_then(|l| l.skipped_draws), Some(report.skipped_draws));
    // The batches are those of a source without hairstyle 1's failure but drawn elsewhere:
    // deterministic, whatever the reader threads' order.
    let again = tempfile::tempdir().unwrap();
    let mut one_reader = config.clone();
    one_reader.loader_threads = 1;
    train(&one_reader, &source, None, &TrainOptions { out: again.path().to_path_buf(), ..options.clone() }).unwrap();
    assert_eq!(train_losses(out.path()), train_losses(again.path()));
}
