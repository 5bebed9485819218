//! Latent optimisation with the decoder frozen (SPEC §4 step 3): Adam on the latent code
//! ([`LatentOptimizer`]) against signed distances, lifted orientations and labels, with early
//! stopping on a running mean of the loss.
//!
//! The targets come in as plain slices ([`FitTargets`]), so the geometry that produces them
//! (surfaces, lifting) stays out of this crate.

use std::time::Instant;

use burn::tensor::{Device, Tensor, TensorData};
use glam::Vec3;
use rand::seq::index::sample;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::{AdamSettings, LossWeights};
use crate::latent::LatentOptimizer;
use crate::loss::{LossValues, MaskedTargets};
use crate::model::Doae;

/// Settings of one optimisation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OptimiseLog {
    pub steps: usize,
    pub early_stopped: bool,
    pub seconds: f64,
    pub first: LossValues,
    pub last: LossValues,
    /// Every step's losses.
    pub losses: Vec<LossValues>,
}

impl OptimiseLog {
    /// Mean total loss of the last (up to) 10 steps; infinite without steps. Two optimisations
    /// of the same objective compare by it (one step's loss is one random draw's).
    pub fn tail_loss(&self) -> f64 {
        let tail = &self.losses[self.losses.len().saturating_sub(10)..];
        if tail.is_empty() {
            return f64::INFINITY;
        }
        tail.iter().map(|l| l.total as f64).sum::<f64>() / tail.len() as f64
    }
}

/// The early-stopping rule: a running mean (EMA, factor 0.9) of the loss must improve on its
/// best by the relative margin within `patience` steps, or the optimisation stops.
#[derive(Debug, Clone)]
pub struct EarlyStop {
    patience: usize,
    relative: f64,
    best: f64,
    best_at: usize,
    ema: Option<f64>,
}

impl EarlyStop {
    /// `patience` 0 never stops.
    pub fn new(patience: usize, relative: f64) -> Self {
        Self { patience, relative, best: f64::INFINITY, best_at: 0, ema: None }
    }

    /// Takes step `step`'s loss; true when the optimisation should stop after it.
    pub fn observe(&mut self, step: usize, loss: f64) -> bool {
        let e = match self.ema {
            None => loss,
            Some(e) => 0.9 * e + 0.1 * loss,
        };
        self.ema = Some(e);
        if e < self.best * (1.0 - self.relative) {
            self.best = e;
            self.best_at = step;
            false
        } else {
            self.patience > 0 && step - self.best_at >= self.patience
        }
    }
}

/// What the optimisation fits, in the model's frame: the signed distance at `sdf_points`,
/// orientations (root → tip, unit) with weights at `orientation_points`, and hair / not-hair
/// labels at `label_points`. Each step draws from each set (with replacement when a set is
/// smaller than a step's share); empty orientation or label sets drop their term.
#[derive(Debug, Clone, Copy)]
pub struct FitTargets<'a> {
    pub sdf_points: &'a [Vec3],
    pub sdf: &'a [f32],
    pub orientation_points: &'a [Vec3],
    pub orientations: &'a [Vec3],
    pub orientation_weights: &'a [f32],
    pub label_points: &'a [Vec3],
    pub label_is_hair: &'a [bool],
}

/// How many queries of each kind one step draws.
#[derive(Debug, Clone, Copy)]
struct BatchSizes {
    sdf: usize,
    orientation: usize,
    label: usize,
}

/// One step's queries `[1, Q, 3]` and masked targets.
fn draw_batch(
    t: &FitTargets<'_>,
    sizes: BatchSizes,
    rng: &mut ChaCha8Rng,
    device: &Device,
) -> (Tensor<3>, MaskedTargets) {
    let pick = |n: usize, k: usize, rng: &mut ChaCha8Rng| -> Vec<usize> {
        if n == 0 || k == 0 {
            Vec::new()
        } else if k <= n {
            sample(rng, n, k).into_vec()
        } else {
            (0..k).map(|_| rng.random_range(0..n)).collect()
        }
    };
    let s = pick(t.sdf_points.len(), sizes.sdf, rng);
    let o = pick(t.orientation_points.len(), sizes.orientation, rng);
    let l = pick(t.label_points.len(), sizes.label, rng);
    let q = s.len() + o.len() + l.len();
    let mut points = Vec::with_capacity(q * 3);
    let mut sdf = Vec::with_capacity(q);
    let mut ori = Vec::with_capacity(q * 3);
    let mut class = Vec::with_capacity(q);
    let (mut ws, mut wo, mut wc) = (Vec::with_capacity(q), Vec::with_capacity(q), Vec::with_capacity(q));
    for &i in &s {
        points.extend(t.sdf_points[i].to_array());
        sdf.push(t.sdf[i]);
        ori.extend([0.0; 3]);
        class.push(0);
        ws.push(1.0);
        wo.push(0.0);
        wc.push(0.0);
    }
    for &i in &o {
        points.extend(t.orientation_points[i].to_array());
        sdf.push(0.0);
        ori.extend(t.orientations[i].to_array());
        class.push(1);
        ws.push(0.0);
        wo.push(t.orientation_weights[i]);
        wc.push(0.0);
    }
    for &i in &l {
        points.extend(t.label_points[i].to_array());
        sdf.push(0.0);
        ori.extend([0.0; 3]);
        class.push(u8::from(t.label_is_hair[i]));
        ws.push(0.0);
        wo.push(0.0);
        wc.push(1.0);
    }
    let queries = Tensor::from_data(TensorData::new(points, [1, q.max(1), 3]), device);
    (queries, MaskedTargets::from_slices(&sdf, &ori, &class, &ws, &wo, &wc, device))
}

/// Optimises `z0` (`[1, 2T, latent]`) against `targets` with `model` (frozen, on the autodiff
/// `device`). Returns the final latent (plain) and the log; `on_step` sees every step's losses.
pub fn optimise_latent(
    model: &Doae,
    z0: Tensor<3>,
    targets: &FitTargets<'_>,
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
        orientation: if targets.orientation_points.is_empty() { 0 } else { cfg.orientation_points },
        label: if targets.label_points.is_empty() { 0 } else { cfg.label_points },
    };
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut losses = Vec::with_capacity(cfg.iterations);
    let mut stop = EarlyStop::new(cfg.early_stop_patience, cfg.early_stop_relative);
    let mut early = false;
    for step in 0..cfg.iterations {
        let (queries, batch) = draw_batch(targets, sizes, &mut rng, device);
        let v = opt.step_masked(model, queries, &batch, &weights);
        on_step(step, &v);
        losses.push(v);
        if stop.observe(step, v.total as f64) {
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

#[cfg(test)]
mod tests {
    use super::*;

    fn run(stop: &mut EarlyStop, losses: &[f64]) -> Option<usize> {
        losses.iter().enumerate().find(|&(s, &l)| stop.observe(s, l)).map(|(s, _)| s)
    }

    /// A steadily falling loss never stops; a flat one stops exactly `patience` steps after
    /// its last improvement; patience 0 never stops.
    #[test]
    fn early_stop_waits_patience_steps_after_the_last_improvement() {
        let falling: Vec<f64> = (0..500).map(|s| 1.0 / (1.0 + s as f64)).collect();
        assert_eq!(run(&mut EarlyStop::new(40, 1e-3), &falling), None);
        // Falls for 20 steps, then flat at its level: the EMA keeps approaching the plateau by
        // less than the margin after some step k, and the stop comes at k + 40.
        let mut plateau: Vec<f64> = (0..20).map(|s| 2.0 - 0.05 * s as f64).collect();
        plateau.extend(std::iter::repeat_n(1.0, 400));
        let mut stop = EarlyStop::new(40, 1e-3);
        let at = run(&mut stop, &plateau).expect("stops");
        // Replay to find the last improving step by the rule's own definition.
        let (mut ema, mut best, mut best_at) = (None::<f64>, f64::INFINITY, 0);
        for (s, &l) in plateau.iter().enumerate().take(at + 1) {
            let e = ema.map_or(l, |e| 0.9 * e + 0.1 * l);
            ema = Some(e);
            if e < best * (1.0 - 1e-3) {
                best = e;
                best_at = s;
            }
        }
        assert_eq!(at, best_at + 40);
        assert!(at > 20 && at < 200, "{at}");
        assert_eq!(run(&mut EarlyStop::new(0, 1e-3), &plateau), None);
        // A rising loss stops `patience` steps after the first.
        let rising: Vec<f64> = (0..100).map(|s| 1.0 + s as f64).collect();
        assert_eq!(run(&mut EarlyStop::new(10, 1e-3), &rising), Some(10));
    }

    #[test]
    fn tail_loss_is_the_mean_of_the_last_ten_steps() {
        let v = |t: f32| LossValues { total: t, ..Default::default() };
        let mut log =
            OptimiseLog { steps: 0, early_stopped: false, seconds: 0.0, first: v(0.0), last: v(0.0), losses: vec![] };
        assert_eq!(log.tail_loss(), f64::INFINITY);
        log.losses = (0..15).map(|i| v(i as f32)).collect();
        assert!((log.tail_loss() - 9.5).abs() < 1e-9);
        log.losses.truncate(3);
        assert!((log.tail_loss() - 1.0).abs() < 1e-9);
    }
}
