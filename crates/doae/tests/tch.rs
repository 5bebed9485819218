//! The LibTorch backend (`--features tch`) against flex, on the CPU: from the same weights, Adam
//! state and batches, LibTorch's training steps give flex's losses, on one device and with
//! its CPU device listed twice (the data-parallel path of `--devices`). The binary needs
//! libtorch at run time: `scripts/build-gpu.sh --test` runs these with LD_LIBRARY_PATH set.
#![cfg(feature = "tch")]
#![allow(clippy::unwrap_used)] // test helpers: a failed step should fail the test

use hairtool_doae::backend::{training_devices, BackendKind};
use hairtool_doae::batch::HostBatch;
use hairtool_doae::burn;
use hairtool_doae::checkpoint::{self, CheckpointData, TrainState};
use hairtool_doae::config::{AdamSettings, DoaeConfig, TrainConfig};
use hairtool_doae::sampling::{standard_normal, stream_rng};
use hairtool_doae::train::Trainer;
use hairtool_doae::DoaeError;
use rand::Rng;

use burn::backend::autodiff::checkpoint::strategy::{BalancedCheckpointing, NoCheckpointing};
#[allow(deprecated)] // burn 0.22 marks burn-tch deprecated; it is the GPU build the lent machines run
use burn::backend::LibTorch;
use burn::backend::{Autodiff, DispatchKindConversion, DispatchTensor};
use burn::tensor::Device;

/// Relative tolerance of a LibTorch loss against flex's (f32 on both; the two sum in other
/// orders, and Adam carries the differences from step to step).
const RTOL: f32 = 1e-4;

/// A small model and batch: the steps take well under a second each on one core.
fn config() -> TrainConfig {
    let mut c = TrainConfig::new(DoaeConfig::new(32, 2, 1, 1, 8, 16), 4, 4, 7);
    c.optimizer = AdamSettings { learning_rate: 3e-3, ..Default::default() };
    c
}

/// A batch of standard-normal rows (tokens: the first rows of each cloud) and its KL noise,
/// a function of `seed` alone.
fn batch(config: &TrainConfig, seed: u64) -> (HostBatch, Vec<f32>) {
    let m = config.model().unwrap();
    let (b, t, nu, ns, nq) = (config.batch_size, m.tokens, 256, 128, 512);
    let mut rng = stream_rng(seed, 0, 0);
    let uniform = standard_normal(b * nu * 7, &mut rng);
    let salient = standard_normal(b * ns * 7, &mut rng);
    let first = |cloud: &[f32], n: usize| -> Vec<f32> {
        (0..b).flat_map(|i| cloud[i * n * 7..(i * n + t) * 7].to_vec()).collect()
    };
    let host = HostBatch {
        batch: b,
        tokens: t,
        n_uniform: nu,
        n_salient: ns,
        n_queries: nq,
        uniform_tokens: first(&uniform, nu),
        salient_tokens: first(&salient, ns),
        uniform,
        salient,
        query_points: standard_normal(b * nq * 3, &mut rng).iter().map(|v| 0.1 * v).collect(),
        sdf: standard_normal(b * nq, &mut rng).iter().map(|v| 0.01 * v).collect(),
        orientation: standard_normal(b * nq * 3, &mut rng),
        class: (0..b * nq).map(|_| rng.random_range(0..2u8)).collect(),
    };
    let noise = standard_normal(b * 2 * t * m.latent_channels, &mut rng);
    (host, noise)
}

/// A flex trainer after one step, and its checkpoint folder (weights and Adam state).
fn flex_after_one_step(config: &TrainConfig, dir: &std::path::Path) -> (Trainer, std::path::PathBuf) {
    let mut flex = Trainer::new(config, vec![Device::flex().autodiff()]).unwrap();
    let (b, n) = batch(config, 0);
    flex.step(&b, &n);
    let state = TrainState {
        iteration: 1,
        seed: config.seed,
        sampler_epoch: 0,
        sampler_cursor: 0,
        metrics_lines: 0,
        finished: false,
        hairtool_version: "test".into(),
    };
    let saved = checkpoint::save_checkpoint(
        dir,
        CheckpointData { model: flex.model(), optimizer: flex.optimizer(), state: &state, config, mean_latent: None },
    )
    .unwrap();
    (flex, saved)
}

/// A trainer on `devices` holding the checkpoint in `dir`.
fn restored(config: &TrainConfig, devices: Vec<Device>, dir: &std::path::Path) -> Trainer {
    let mut t = Trainer::new(config, devices).unwrap();
    t.restore(dir).unwrap();
    t
}

fn rel(a: f32, b: f32) -> f32 {
    (a - b).abs() / b.abs().max(1e-12)
}

#[test]
fn libtorch_cpu_steps_match_flex_from_the_same_weights_and_batches() {
    let config = config();
    let dir = tempfile::tempdir().unwrap();
    let (mut flex, saved) = flex_after_one_step(&config, dir.path());
    let mut tch = restored(&config, training_devices(BackendKind::TchCpu, &[0]).unwrap(), &saved);
    for i in 1..5 {
        let (b, n) = batch(&config, i);
        let (f, t) = (flex.step(&b, &n), tch.step(&b, &n));
        eprintln!("step {}: flex {:.7} tch-cpu {:.7} (rel {:.2e})", i + 1, f.total, t.total, rel(t.total, f.total));
        assert!(t.total.is_finite() && rel(t.total, f.total) <= RTOL, "step {}: {} vs {}", i + 1, t.total, f.total);
        for (a, b) in [(t.sdf, f.sdf), (t.orientation, f.orientation), (t.class, f.class), (t.kl, f.kl)] {
            assert!(rel(a, b) <= 10.0 * RTOL, "step {} terms: {t:?} vs {f:?}", i + 1);
        }
    }
}

#[test]
fn libtorch_cpu_twice_matches_one_device() {
    // `--backend tch-cpu --devices 0,1`: the same CPU device twice, the batch split in two,
    // each half's gradients on its own fork of the model, summed on the first.
    let config = config();
    let dir = tempfile::tempdir().unwrap();
    let (_, saved) = flex_after_one_step(&config, dir.path());
    let mut one = restored(&config, training_devices(BackendKind::TchCpu, &[0]).unwrap(), &saved);
    let mut two = restored(&config, training_devices(BackendKind::TchCpu, &[0, 1]).unwrap(), &saved);
    for i in 1..4 {
        let (b, n) = batch(&config, i);
        let (a, c) = (one.step(&b, &n), two.step(&b, &n));
        eprintln!("step {}: one device {:.7} two {:.7} (rel {:.2e})", i + 1, a.total, c.total, rel(c.total, a.total));
        assert!(rel(c.total, a.total) <= RTOL, "step {}: {} vs {}", i + 1, c.total, a.total);
    }
}

#[test]
fn an_unusable_cuda_device_is_an_error_naming_it() {
    // On a machine without CUDA (libtorch_cuda.so the CPU stand-in of build-gpu.sh, or no
    // GPU) `--backend tch` fails before the first step, naming the device; with
    // HAIRTOOL_TCH_EXPECT_CUDA=1 (a GPU machine) it must succeed.
    let result = training_devices(BackendKind::Tch, &[0]);
    if std::env::var("HAIRTOOL_TCH_EXPECT_CUDA").is_ok_and(|v| v == "1") {
        assert!(result.is_ok(), "{:?}", result.err());
    } else {
        match result {
            Err(DoaeError::Config { what }) => assert!(what.contains("cuda:0"), "{what}"),
            other => panic!("expected an error naming cuda:0, got {:?}", other.map(|d| d.len())),
        }
    }
}

/// What the memory-bounded attention's own autodiff node (`attention::memory_bounded`, one
/// node per attention instead of the op-by-op chunks) needs to run on LibTorch too: checked
/// at compile time.
#[test]
#[allow(deprecated)]
fn the_attention_node_bounds_hold_for_libtorch() {
    fn needs<T>()
    where
        T: DispatchKindConversion<LibTorch>
            + DispatchKindConversion<Autodiff<LibTorch, NoCheckpointing>>
            + DispatchKindConversion<Autodiff<LibTorch, BalancedCheckpointing>>,
    {
    }
    needs::<DispatchTensor>();
}

/// On LibTorch with autodiff the memory-bounded attention is its own node (the chunks' scores
/// are not kept for the backward), and it gives burn's unchunked attention in value and in the
/// gradients of queries and keys/values, for a chunk size that does not divide the queries.
#[test]
#[allow(deprecated)]
fn memory_bounded_attention_on_libtorch_equals_the_reference() {
    use burn::tensor::{Tensor, TensorData};
    use hairtool_doae::attention::memory_bounded;
    use hairtool_doae::model::{attend_reference, tensor_vec};
    let device = Device::libtorch().autodiff();
    let (batch, nq, nk, width, heads) = (2, 37, 19, 24, 4);
    let mut rng = stream_rng(3, 0, 0);
    let mut random = |n: usize| (0..n).map(|_| rng.random_range(-2.0f32..2.0)).collect::<Vec<_>>();
    let (qv, kvv, wv) = (random(batch * nq * width), random(batch * nk * 2 * width), random(batch * nq * width));
    let run = |chunked: bool| {
        let q = Tensor::<3>::from_data(TensorData::new(qv.clone(), [batch, nq, width]), &device).require_grad();
        let kv = Tensor::<3>::from_data(TensorData::new(kvv.clone(), [batch, nk, 2 * width]), &device).require_grad();
        let w = Tensor::<3>::from_data(TensorData::new(wv.clone(), [batch, nq, width]), &device);
        let (q_in, kv_in) = (q.clone().mul_scalar(0.9), kv.clone().tanh().mul_scalar(2.0));
        let out = if chunked { memory_bounded(&q_in, &kv_in, heads, 7) } else { attend_reference(q_in, kv_in, heads) };
        let grads = (out.clone() * w).sum().backward();
        [tensor_vec(out.inner()), tensor_vec(q.grad(&grads).unwrap()), tensor_vec(kv.grad(&grads).unwrap())]
    };
    let (chunked, reference) = (run(true), run(false));
    for (what, (a, b)) in
        ["output", "queries gradient", "keys/values gradient"].iter().zip(chunked.iter().zip(&reference))
    {
        let worst = a.iter().zip(b).map(|(x, y)| (x - y).abs() / y.abs().max(1.0)).fold(0.0f32, f32::max);
        assert!(worst <= 1e-5, "{what}: largest difference {worst:e}");
    }
}
