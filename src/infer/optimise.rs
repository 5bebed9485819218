//! Latent optimisation with the decoder frozen (SPEC §4 step 3), with early stopping.

use std::time::Instant;

use hairtool_doae::burn::tensor::{Device, Tensor};
use hairtool_doae::loss::LossValues;
use hairtool_doae::{AdamSettings, Doae, LatentOptimizer, LossWeights};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::targets::{draw_batch, BatchSizes, Observations, SdfPool};

/// Settings of one optimisation.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OptimiseConfig {
    /// At most this many steps (paper: 300).
    pub iterations: usize,
    /// Random SDF points per step (paper: 100 000 on a GPU).
    pub sdf_points: usize,
    /// Lifted orientation points per step.
    pub orientation_points: usize,
    /// Labelled points per step.
    pub label_points: usize,
    /// Points in the SDF pool the steps draw from.
    pub sdf_pool: usize,
    /// Adam's step size on the latent.
    pub learning_rate: f64,
    /// Stop when the running loss has not improved by `early_stop_relative` over this many steps.
    pub early_stop_patience: usize,
    pub early_stop_relative: f64,
    /// Loss weights (paper: 10, 0.02, 0.01).
    pub sdf_weight: f32,
    pub orientation_weight: f32,
    pub class_weight: f32,
    pub seed: u64,
}

impl Default for OptimiseConfig {
    fn default() -> Self {
        Self {
            iterations: 300,
            sdf_points: 2048,
            orientation_points: 1024,
            label_points: 512,
            sdf_pool: 100_000,
            learning_rate: 1e-2,
            early_stop_patience: 40,
            early_stop_relative: 1e-3,
            sdf_weight: 10.0,
            orientation_weight: 0.02,
            class_weight: 0.01,
            seed: 0,
        }
    }
}

/// The result of one optimisation.
#[derive(Debug, Clone, Serialize)]
pub struct OptimiseLog {
    pub steps: usize,
    pub early_stopped: bool,
    pub seconds: f64,
    pub first: LossValues,
    pub last: LossValues,
    /// Every step's losses.
    pub losses: Vec<LossValues>,
}

/// Optimises `z0` (`[1, 2T, latent]`, plain device tensor) against the pool and observations
/// with `model` (on an autodiff device, frozen). Returns the final latent (plain) and the log.
pub fn optimise_latent(
    model: &Doae,
    z0: Tensor<3>,
    pool: &SdfPool,
    obs: &Observations,
    cfg: &OptimiseConfig,
    device: &Device,
    on_step: &dyn Fn(usize, &LossValues),
) -> (Tensor<3>, OptimiseLog) {
    let started = Instant::now();
    let mut opt = LatentOptimizer::new(
        z0.to_device(device),
        &AdamSettings { learning_rate: cfg.learning_rate, ..Default::default() },
    );
    let weights =
        LossWeights { sdf: cfg.sdf_weight, orientation: cfg.orientation_weight, class: cfg.class_weight, kl: 0.0 };
    let sizes = BatchSizes {
        sdf: cfg.sdf_points.max(1),
        orientation: if obs.orientation_points.is_empty() { 0 } else { cfg.orientation_points },
        label: if obs.label_points.is_empty() { 0 } else { cfg.label_points },
    };
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut losses = Vec::with_capacity(cfg.iterations);
    let (mut best, mut best_at, mut ema) = (f64::INFINITY, 0usize, None::<f64>);
    let mut early = false;
    for step in 0..cfg.iterations {
        let (queries, targets) = draw_batch(pool, obs, sizes, &mut rng, device);
        let v = opt.step_masked(model, queries, &targets, &weights);
        on_step(step, &v);
        losses.push(v);
        let e = match ema {
            None => v.total as f64,
            Some(e) => 0.9 * e + 0.1 * v.total as f64,
        };
        ema = Some(e);
        if e < best * (1.0 - cfg.early_stop_relative) {
            best = e;
            best_at = step;
        } else if cfg.early_stop_patience > 0 && step - best_at >= cfg.early_stop_patience {
            early = true;
            break;
        }
    }
    let log = OptimiseLog {
        steps: losses.len(),
        early_stopped: early,
        seconds: started.elapsed().as_secs_f64(),
        first: losses.first().copied().unwrap_or_default(),
        last: losses.last().copied().unwrap_or_default(),
        losses,
    };
    (opt.latent(), log)
}
