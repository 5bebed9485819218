//! One training step and one latent-optimisation step of the configuration of
//! `shared/peers/doae_peer.py`'s defaults, timed like the peer (one warm-up, then the mean of
//! `--steps`), on random data. Prints one JSON line.
//!
//! ```text
//! cargo run --release -p hairtool-doae --example bench_step -- [--width 128 --heads 4
//!     --enc-layers 2 --dec-layers 2 --latent 32 --tokens 256 --uniform 4096 --salient 2048
//!     --queries 8192 --batch 4 --steps 10 --threads 2 --profile --latent-only]
//! ```
//!
//! `--threads` sizes rayon's pool (flex's matmuls and elementwise kernels run on it), like
//! the peer's `torch.set_num_threads`. `--profile` also times the forward alone and the
//! decoder's parts, to see where the step goes; `--latent-only` skips the timed training
//! steps (to profile the latent step).

use std::time::Instant;

use hairtool_doae::batch::HostBatch;
use hairtool_doae::burn::module::Module;
use hairtool_doae::burn::tensor::{Device, Tensor, TensorData};
use hairtool_doae::config::{AdamSettings, DoaeConfig, TrainConfig};
use hairtool_doae::latent::LatentOptimizer;
use hairtool_doae::loss::Targets;
use hairtool_doae::sampling::{standard_normal, stream_rng};
use hairtool_doae::train::Trainer;
use rand::Rng;

fn arg(args: &[String], name: &str, default: usize) -> usize {
    args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).and_then(|v| v.parse().ok()).unwrap_or(default)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let (width, heads, enc, dec, latent, tokens) = (
        arg(&args, "--width", 128),
        arg(&args, "--heads", 4),
        arg(&args, "--enc-layers", 2),
        arg(&args, "--dec-layers", 2),
        arg(&args, "--latent", 32),
        arg(&args, "--tokens", 256),
    );
    let (nu, ns, nq, batch, steps, threads) = (
        arg(&args, "--uniform", 4096),
        arg(&args, "--salient", 2048),
        arg(&args, "--queries", 8192),
        arg(&args, "--batch", 4),
        arg(&args, "--steps", 10),
        arg(&args, "--threads", 2),
    );
    let profile = args.iter().any(|a| a == "--profile");
    rayon::ThreadPoolBuilder::new().num_threads(threads).build_global().ok();
    if !args.iter().any(|a| a == "--no-tune-allocator") {
        hairtool_dataset::alloc::keep_freed_memory(hairtool_dataset::alloc::Arenas::PerThread);
    }

    let model_config = DoaeConfig::new(width, heads, enc, dec, latent, tokens);
    let mut config = TrainConfig::new(model_config.clone(), batch, 1, 0);
    config.optimizer = AdamSettings::default();
    let device = Device::flex().autodiff();
    let mut trainer = Trainer::new(&config, vec![device.clone()]).expect("valid configuration");
    let params = trainer.model().num_params();

    // Random data like the peer's: standard normal rows, tokens = the first rows of each cloud.
    let mut rng = stream_rng(0, 0, 0);
    let normals = |n: usize, rng: &mut _| standard_normal(n, rng);
    let uniform = normals(batch * nu * 7, &mut rng);
    let salient = normals(batch * ns * 7, &mut rng);
    let first = |cloud: &[f32], n: usize| -> Vec<f32> {
        (0..batch).flat_map(|b| cloud[b * n * 7..(b * n + tokens) * 7].to_vec()).collect()
    };
    let host = HostBatch {
        batch,
        tokens,
        n_uniform: nu,
        n_salient: ns,
        n_queries: nq,
        uniform_tokens: first(&uniform, nu),
        salient_tokens: first(&salient, ns),
        uniform,
        salient,
        query_points: normals(batch * nq * 3, &mut rng),
        sdf: normals(batch * nq, &mut rng),
        orientation: normals(batch * nq * 3, &mut rng),
        class: (0..batch * nq).map(|_| rng.random_range(0..2u8)).collect(),
    };
    let noise = normals(batch * 2 * tokens * latent, &mut rng);

    let train_steps = if args.iter().any(|a| a == "--latent-only") { 0 } else { steps };
    trainer.step(&host, &noise);
    let t = Instant::now();
    for _ in 0..train_steps {
        trainer.step(&host, &noise);
    }
    let train_s = t.elapsed().as_secs_f64() / train_steps.max(1) as f64;

    // Latent step: batch 1, the first hairstyle's queries, z from zeros, lr 1e-2 as the peer.
    let frozen = trainer.model().clone().frozen();
    let q1 = Tensor::<3>::from_data(TensorData::new(host.query_points[..nq * 3].to_vec(), [1, nq, 3]), &device);
    let targets = Targets::from_slices(1, nq, &host.sdf[..nq], &host.orientation[..nq * 3], &host.class[..nq], &device);
    let z0 = Tensor::<3>::zeros([1, 2 * tokens, latent], &device);
    let mut opt = LatentOptimizer::new(z0, &AdamSettings { learning_rate: 1e-2, ..Default::default() });
    opt.step(&frozen, q1.clone(), &targets, &config.loss);
    let t = Instant::now();
    for _ in 0..steps {
        opt.step(&frozen, q1.clone(), &targets, &config.loss);
    }
    let latent_s = t.elapsed().as_secs_f64() / steps as f64;

    let mut extra = String::new();
    if profile {
        let plain = trainer.model().valid();
        let pdev = Device::flex();
        let db = host.to_device(&pdev);
        let time = |f: &dyn Fn()| {
            f();
            let t = Instant::now();
            for _ in 0..3 {
                f();
            }
            t.elapsed().as_secs_f64() / 3.0
        };
        let encode_s = time(&|| {
            let (m, _) = plain.encode(db.uniform.clone(), db.salient.clone());
            let _ = m.into_data();
        });
        let (mean, _) = plain.encode(db.uniform.clone(), db.salient.clone());
        let decode_s = time(&|| {
            let d = plain.decode(mean.clone(), db.queries.clone());
            let _ = d.sdf.into_data();
            let _ = d.orientation.into_data();
            let _ = d.class_logits.into_data();
        });
        let memory = plain.decoder_memory(mean.clone());
        let memory_s = time(&|| {
            let m = plain.decoder_memory(mean.clone());
            let _ = format!("{m:?}").len();
        });
        let _ = memory;
        extra = format!(
            r#","inference_encode_s":{encode_s:.4},"inference_decode_s":{decode_s:.4},"decoder_memory_s":{memory_s:.4}"#
        );
    }
    println!(
        r#"{{"burn":"0.22.1","backend":"flex","threads":{threads},"params":{params},"train_step_s":{train_s:.4},"latent_step_s":{latent_s:.4}{extra},"config":{{"width":{width},"heads":{heads},"enc_layers":{enc},"dec_layers":{dec},"latent":{latent},"tokens":{tokens},"uniform":{nu},"salient":{ns},"queries":{nq},"batch":{batch},"steps":{steps}}}}}"#
    );
}
