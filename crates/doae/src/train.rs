//! Training: the step (single device or data-parallel over several), the loop with
//! validation, metrics, checkpoints and resumption, and the mean latent code.
//!
//! Determinism: the initial weights come from `device.seed(seed)`; every iteration's
//! hairstyle order, draws and KL noise are stateless functions of `(seed, iteration)`; the
//! checkpoint stores weights and Adam's moments in f32. A run stopped after any iteration and
//! resumed with `resume` therefore repeats exactly the losses of an uninterrupted run (bit for
//! bit on the flex CPU backend; tested).
//!
//! Several devices: the batch is split into contiguous shares, one per device (`--devices
//! 0,1,2,3`); each device runs forward and backward on a fork of the model with its share's
//! loss scaled by `share / batch`, the gradients are moved to the first device and summed
//! there (= the gradient of the whole batch's mean loss), Adam steps on the first device, and
//! the next iteration forks the updated model again.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Condvar, Mutex};
use std::time::Instant;

use burn::module::Module;
use burn::optim::{GradientsParams, ModuleOptimizer, MultiGradientsParams};
use burn::tensor::{Device, Tensor, TensorData};
use rayon::prelude::*;

use crate::batch::HostBatch;
use crate::checkpoint::{self, CheckpointData, TrainState};
use crate::config::{LossWeights, TrainConfig};
use crate::data::TupleSource;
use crate::error::{io_err, DoaeError, Result};
use crate::loss::{kl_divergence, loss, LossValues};
use crate::metrics::{plot_loss_curve, read_metrics, MetricsLine, MetricsLog};
use crate::model::{tensor_vec, Doae};
use crate::sampling::{draw, epoch_order, standard_normal, stream_rng, streams, Draw};

/// The hairstyles of iteration `iteration`: consecutive positions of a seeded permutation per
/// epoch, so every hairstyle is seen once per epoch.
pub fn batch_indices(seed: u64, iteration: usize, batch: usize, n: usize) -> Vec<usize> {
    let mut orders: Vec<(u64, Vec<usize>)> = Vec::new();
    (0..batch)
        .map(|b| {
            let p = (iteration * batch + b) as u64;
            let epoch = p / n as u64;
            if !orders.iter().any(|(e, _)| *e == epoch) {
                orders.push((epoch, epoch_order(seed, epoch, n)));
            }
            let order = orders.iter().find(|(e, _)| *e == epoch).map(|(_, o)| o);
            order.map_or(0, |o| o[(p % n as u64) as usize])
        })
        .collect()
}

/// Tuples that failed to read during a run: each is warned about once, then skipped (its
/// draws go to the next hairstyle of the list that reads).
#[derive(Debug, Default)]
pub struct Skips {
    /// Hairstyle index → (name, reason), in the order found.
    bad: Mutex<Vec<(usize, String, String)>>,
    /// Draws that went elsewhere because of them.
    draws: AtomicUsize,
    /// How many of `bad` were reported already ([`Skips::take_new`]).
    reported: AtomicUsize,
}

impl Skips {
    fn is_bad(&self, i: usize) -> bool {
        self.bad.lock().is_ok_and(|b| b.iter().any(|(j, _, _)| *j == i))
    }

    fn add(&self, i: usize, name: String, reason: String) {
        if let Ok(mut b) = self.bad.lock() {
            if !b.iter().any(|(j, _, _)| *j == i) {
                b.push((i, name, reason));
            }
        }
    }

    /// Draws skipped so far.
    pub fn draws(&self) -> usize {
        self.draws.load(Ordering::Relaxed)
    }

    /// Every tuple skipped so far: (name, reason).
    pub fn tuples(&self) -> Vec<(String, String)> {
        self.bad.lock().map(|b| b.iter().map(|(_, n, r)| (n.clone(), r.clone())).collect()).unwrap_or_default()
    }

    /// The tuples skipped since the last call: (name, reason), to warn about.
    pub fn take_new(&self) -> Vec<(String, String)> {
        let all = self.tuples();
        let from = self.reported.swap(all.len(), Ordering::Relaxed);
        all.into_iter().skip(from).collect()
    }
}

/// The draw of hairstyle `i` with `rng`, or — when its tuple cannot be read — of the next
/// hairstyle of the list that can (each failure recorded in `skips`), with a fresh `rng()`.
pub fn draw_or_skip(
    source: &dyn TupleSource,
    i: usize,
    sampling: &crate::config::SamplingConfig,
    tokens: usize,
    rng: &dyn Fn() -> rand_chacha::ChaCha8Rng,
    skips: &Skips,
) -> Result<Draw> {
    let n = source.len();
    for k in 0..n {
        let j = (i + k) % n;
        if skips.is_bad(j) {
            continue;
        }
        match source.open(j).and_then(|mut rows| draw(rows.as_mut(), sampling, tokens, &mut rng())) {
            Ok(d) => {
                if k > 0 {
                    skips.draws.fetch_add(1, Ordering::Relaxed);
                }
                return Ok(d);
            }
            Err(e) => skips.add(j, source.name(j), e.to_string()),
        }
    }
    Err(DoaeError::Data { what: format!("none of the {n} hairstyles could be read:{}", skip_list(skips)) })
}

fn skip_list(skips: &Skips) -> String {
    skips.tuples().iter().map(|(n, r)| format!("\n  {n}: {r}")).collect()
}

/// The CPU batch and the KL noise of one iteration.
pub fn iteration_batch(
    source: &dyn TupleSource,
    config: &TrainConfig,
    iteration: usize,
) -> Result<(HostBatch, Vec<f32>)> {
    iteration_batch_skipping(source, config, iteration, &Skips::default())
}

/// [`iteration_batch`], skipping tuples that cannot be read ([`draw_or_skip`]). The draws run
/// one after the other: the batches of a run are made by a pool of reader threads
/// ([`Prefetch`]), ahead of the step.
pub fn iteration_batch_skipping(
    source: &dyn TupleSource,
    config: &TrainConfig,
    iteration: usize,
    skips: &Skips,
) -> Result<(HostBatch, Vec<f32>)> {
    if source.is_empty() {
        return Err(DoaeError::Data { what: "the training split has no hairstyles".into() });
    }
    let model = config.model()?;
    let indices = batch_indices(config.seed, iteration, config.batch_size, source.len());
    let draws: Vec<Draw> = indices
        .iter()
        .enumerate()
        .map(|(b, &i)| {
            let rng = || stream_rng(config.seed, iteration as u64, b as u64);
            draw_or_skip(source, i, &config.sampling, model.tokens, &rng, skips)
        })
        .collect::<Result<_>>()?;
    let batch = HostBatch::from_draws(&draws);
    let noise = standard_normal(
        config.batch_size * model.latent_tokens() * model.latent_channels,
        &mut stream_rng(config.seed, iteration as u64, streams::NOISE),
    );
    Ok((batch, noise))
}

type Ready = Result<(HostBatch, Vec<f32>)>;

struct PrefetchState {
    /// The next iteration a reader may claim.
    next: usize,
    /// The iteration the step waits for (readers stay within `depth` of it).
    wanted: usize,
    done: std::collections::BTreeMap<usize, Ready>,
    stop: bool,
}

/// The batches of iterations `start..end` made ahead of the step by reader threads, at most
/// `depth` beyond the one the step waits for. A batch depends only on `(seed, iteration)`, so
/// the order in which readers finish does not change what the step sees.
pub struct Prefetch {
    end: usize,
    depth: usize,
    state: Mutex<PrefetchState>,
    changed: Condvar,
}

impl Prefetch {
    pub fn new(start: usize, end: usize, depth: usize) -> Self {
        Self {
            end,
            depth: depth.max(1),
            state: Mutex::new(PrefetchState { next: start, wanted: start, done: Default::default(), stop: false }),
            changed: Condvar::new(),
        }
    }

    /// A reader: claims iterations and makes their batches until [`Self::stop`] or the end.
    pub fn read(&self, source: &dyn TupleSource, config: &TrainConfig, skips: &Skips) {
        loop {
            let iteration = {
                let Ok(mut st) = self.state.lock() else { return };
                while !st.stop && st.next < self.end && st.next >= st.wanted + self.depth {
                    st = match self.changed.wait(st) {
                        Ok(g) => g,
                        Err(_) => return,
                    };
                }
                if st.stop || st.next >= self.end {
                    return;
                }
                st.next += 1;
                st.next - 1
            };
            let batch = iteration_batch_skipping(source, config, iteration, skips);
            let Ok(mut st) = self.state.lock() else { return };
            st.done.insert(iteration, batch);
            self.changed.notify_all();
        }
    }

    /// The batch of `iteration` (waiting for it) and the seconds waited.
    pub fn take(&self, iteration: usize) -> Result<(HostBatch, Vec<f32>, f64)> {
        let t0 = Instant::now();
        let poisoned = || DoaeError::Data { what: "a batch reader thread panicked".into() };
        let mut st = self.state.lock().map_err(|_| poisoned())?;
        st.wanted = iteration;
        self.changed.notify_all();
        loop {
            if let Some(ready) = st.done.remove(&iteration) {
                st.wanted = iteration + 1;
                self.changed.notify_all();
                let (batch, noise) = ready?;
                return Ok((batch, noise, t0.elapsed().as_secs_f64()));
            }
            if st.next <= iteration && st.stop {
                return Err(DoaeError::Data { what: "the batch readers stopped".into() });
            }
            st = self.changed.wait(st).map_err(|_| poisoned())?;
        }
    }

    /// Tells the readers to finish.
    pub fn stop(&self) {
        if let Ok(mut st) = self.state.lock() {
            st.stop = true;
        }
        self.changed.notify_all();
    }
}

/// Stops a [`Prefetch`] when dropped (however the loop ends), so its scoped readers return.
struct StopOnDrop<'a>(&'a Prefetch);

impl Drop for StopOnDrop<'_> {
    fn drop(&mut self) {
        self.0.stop();
    }
}

/// Forward and backward of one share: the loss values (unscaled) and the gradients of
/// `scale · loss`.
fn forward_backward(
    model: &Doae,
    batch: &HostBatch,
    noise: &[f32],
    weights: &LossWeights,
    scale: f32,
    device: &Device,
) -> (LossValues, GradientsParams) {
    let db = batch.to_device(device);
    let (mean, logvar) = model.encode(db.uniform, db.salient); // [b, 2T, latent] ×2
    let [b, t, l] = mean.dims();
    let noise = Tensor::<3>::from_data(TensorData::new(noise.to_vec(), [b, t, l]), device);
    let z = Doae::reparameterise(mean.clone(), logvar.clone(), noise);
    let kl = kl_divergence(mean, logvar);
    let decoded = model.decode(z, db.queries);
    let terms = loss(&decoded, &db.targets, weights, Some(kl));
    let values = terms.values();
    let total = if scale == 1.0 { terms.total } else { terms.total.mul_scalar(scale) };
    let grads = GradientsParams::from_grads(total.backward(), model);
    (values, grads)
}

/// The model, its optimiser and the devices: one training step at a time.
pub struct Trainer {
    config: TrainConfig,
    model: Option<Doae>,
    optimizer: ModuleOptimizer,
    devices: Vec<Device>,
}

impl Trainer {
    /// A freshly initialised model (weights seeded by `config.seed`) on the first of
    /// `devices` (autodiff devices, see [`crate::backend::training_devices`]).
    pub fn new(config: &TrainConfig, devices: Vec<Device>) -> Result<Self> {
        config.validate()?;
        let device = devices.first().ok_or_else(|| DoaeError::Config { what: "no training device".into() })?;
        let model = config.model()?.init_seeded(device, config.seed);
        Ok(Self {
            config: config.clone(),
            model: Some(model),
            optimizer: config.optimizer.adam_config().init(),
            devices,
        })
    }

    /// Replaces model and optimiser with a checkpoint's.
    pub fn restore(&mut self, dir: &Path) -> Result<TrainState> {
        let device = self.main_device().clone();
        let loaded = checkpoint::load_checkpoint(dir, &device)?;
        let model = loaded.model;
        self.model = Some(model);
        self.optimizer = checkpoint::load_optimizer(dir, self.config.optimizer.adam_config().init())?;
        Ok(loaded.state)
    }

    fn main_device(&self) -> &Device {
        &self.devices[0]
    }

    /// The model being trained.
    pub fn model(&self) -> &Doae {
        // Only `step` takes the model out, and it always puts one back.
        self.model.as_ref().expect("the trainer always holds a model between steps")
    }

    /// The optimiser (for checkpoints).
    pub fn optimizer(&self) -> &ModuleOptimizer {
        &self.optimizer
    }

    /// One optimisation step on `batch` with the KL `noise` (`batch·2T·latent` normals), at
    /// the configured (initial) learning rate.
    pub fn step(&mut self, batch: &HostBatch, noise: &[f32]) -> LossValues {
        self.step_at(batch, noise, 0.0)
    }

    /// [`Self::step`] at `progress` (0 → 1) through the run: the learning rate of the
    /// configured schedule ([`crate::config::AdamSettings::learning_rate_at`]).
    pub fn step_at(&mut self, batch: &HostBatch, noise: &[f32], progress: f64) -> LossValues {
        let model = self.model.take().expect("the trainer always holds a model between steps");
        let lr = self.config.optimizer.learning_rate_at(progress);
        let weights = self.config.loss;
        let n_dev = self.devices.len().min(batch.batch).max(1);
        let (model, values) = if n_dev == 1 {
            let (values, grads) = forward_backward(&model, batch, noise, &weights, 1.0, &self.devices[0]);
            (self.optimizer.step(lr, model, grads), values)
        } else {
            let per_noise = noise.len() / batch.batch;
            let shares: Vec<(usize, usize)> = (0..n_dev)
                .map(|d| (d * batch.batch / n_dev, (d + 1) * batch.batch / n_dev - d * batch.batch / n_dev))
                .collect();
            let results: Vec<(LossValues, GradientsParams, f32)> = std::thread::scope(|scope| {
                let handles: Vec<_> = shares
                    .iter()
                    .zip(&self.devices)
                    .map(|(&(start, len), device)| {
                        let replica = model.clone().fork(device);
                        let part = batch.slice(start, len);
                        let part_noise = &noise[start * per_noise..(start + len) * per_noise];
                        let scale = len as f32 / batch.batch as f32;
                        scope.spawn(move || {
                            let (v, g) = forward_backward(&replica, &part, part_noise, &weights, scale, device);
                            (v, g, scale)
                        })
                    })
                    .collect();
                handles.into_iter().map(|h| h.join().expect("a device worker panicked")).collect()
            });
            let main = self.devices[0].clone();
            let mut values = LossValues::default();
            let mut multi = MultiGradientsParams::default();
            for (v, g, s) in results {
                values.total += v.total * s;
                values.sdf += v.sdf * s;
                values.orientation += v.orientation * s;
                values.class += v.class * s;
                values.kl += v.kl * s;
                multi.grads.push((g.to_device(&main, &model), main.clone()));
            }
            (self.optimizer.step_multi(lr, model, multi), values)
        };
        self.model = Some(model);
        values
    }
}

/// How [`train`] runs.
#[derive(Debug, Clone)]
pub struct TrainOptions {
    /// The run folder (created).
    pub out: PathBuf,
    /// Continue from the run's last checkpoint (with its optimiser and sampler state).
    pub resume: bool,
    /// Autodiff devices; the first holds the model (see [`crate::backend`]).
    pub devices: Vec<Device>,
    /// Show an indicatif progress bar.
    pub progress: bool,
    /// Stop after this many iterations of this call, without the final checkpoint (what a
    /// kill does; for tests of resumption).
    pub stop_after: Option<usize>,
    /// Wall-clock budget of this call (at least one iteration runs): after the first iteration that ends past it the run
    /// finishes there (final checkpoint with the mean latent), as if `iterations` were reached.
    pub time_budget: Option<std::time::Duration>,
}

/// What a finished (or stopped) [`train`] call reports.
#[derive(Debug, Clone)]
pub struct TrainReport {
    pub run: PathBuf,
    /// Completed iterations.
    pub iterations: usize,
    pub last_train: Option<LossValues>,
    pub last_val: Option<LossValues>,
    /// The newest checkpoint folder.
    pub checkpoint: Option<PathBuf>,
    /// Whether the run reached `config.iterations` (the checkpoint then has the mean latent).
    pub finished: bool,
    /// Tuples that could not be read during this call and were skipped: (name, reason).
    pub skipped: Vec<(String, String)>,
    /// Draws that went to another hairstyle because of them.
    pub skipped_draws: usize,
    /// Seconds the steps of this call waited for their batches, in all.
    pub data_wait_s: f64,
    /// Tuples left out before the first step (bad headers, `--skip-bad`), set by
    /// [`crate::run::run_train`].
    pub left_out: Vec<hairtool_dataset::BadTuple>,
}

/// The losses of the validation hairstyles (the first `val_hairstyles`, or all), each with
/// the same fixed draw at every validation, the latent mean as code (no noise). A tuple that
/// cannot be read is replaced by the next that can ([`draw_or_skip`]).
pub fn validate(
    model: &Doae,
    source: &dyn TupleSource,
    config: &TrainConfig,
    device: &Device,
    skips: &Skips,
) -> Result<LossValues> {
    let n = if config.val_hairstyles == 0 { source.len() } else { config.val_hairstyles.min(source.len()) };
    let tokens = config.model()?.tokens;
    let mut sum = LossValues::default();
    let mut count = 0usize;
    let indices: Vec<usize> = (0..n).collect();
    for chunk in indices.chunks(config.batch_size.max(1)) {
        let draws: Vec<Draw> = chunk
            .par_iter()
            .map(|&i| {
                let rng = || stream_rng(config.seed, i as u64, streams::VALIDATION);
                draw_or_skip(source, i, &config.sampling, tokens, &rng, skips)
            })
            .collect::<Result<_>>()?;
        let db = HostBatch::from_draws(&draws).to_device(device);
        let (mean, logvar) = model.encode(db.uniform, db.salient);
        let kl = kl_divergence(mean.clone(), logvar);
        let decoded = model.decode(mean, db.queries);
        let v = loss(&decoded, &db.targets, &config.loss, Some(kl)).values();
        let w = chunk.len() as f32;
        sum.total += v.total * w;
        sum.sdf += v.sdf * w;
        sum.orientation += v.orientation * w;
        sum.class += v.class * w;
        sum.kl += v.kl * w;
        count += chunk.len();
    }
    let c = count.max(1) as f32;
    Ok(LossValues {
        total: sum.total / c,
        sdf: sum.sdf / c,
        orientation: sum.orientation / c,
        class: sum.class / c,
        kl: sum.kl / c,
    })
}

/// The mean over the training hairstyles of the encoder's mean, `[1, 2T, latent]`: where the
/// latent optimisation of inference starts. Each hairstyle is encoded from one fixed draw of
/// the configured sizes, FPS from the first drawn point; a tuple that cannot be read is left
/// out (recorded in `skips`).
pub fn mean_latent(
    model: &Doae,
    source: &dyn TupleSource,
    config: &TrainConfig,
    device: &Device,
    skips: &Skips,
) -> Result<Tensor<3>> {
    let m = config.model()?;
    let mut sampling = config.sampling.clone();
    sampling.random_fps_start = false;
    sampling.queries_per_iter = 1;
    let mut sum = vec![0f64; m.latent_tokens() * m.latent_channels];
    let mut encoded = 0usize;
    let indices: Vec<usize> = (0..source.len()).collect();
    for chunk in indices.chunks(config.mean_latent_batch.max(1)) {
        let draws: Vec<Draw> = chunk
            .par_iter()
            .filter_map(|&i| {
                let mut rng = stream_rng(config.seed, i as u64, streams::INFERENCE);
                match source.open(i).and_then(|mut rows| draw(rows.as_mut(), &sampling, m.tokens, &mut rng)) {
                    Ok(d) => Some(d),
                    Err(e) => {
                        skips.add(i, source.name(i), e.to_string());
                        None
                    }
                }
            })
            .collect();
        if draws.is_empty() {
            continue;
        }
        encoded += draws.len();
        let db = HostBatch::from_draws(&draws).to_device(device);
        let (mean, _) = model.encode(db.uniform, db.salient);
        let values = tensor_vec(mean);
        for row in values.chunks_exact(sum.len()) {
            for (s, v) in sum.iter_mut().zip(row) {
                *s += *v as f64;
            }
        }
    }
    if encoded == 0 {
        return Err(DoaeError::Data {
            what: format!("no training hairstyle could be read for the mean latent:{}", skip_list(skips)),
        });
    }
    let mean: Vec<f32> = sum.iter().map(|s| (s / encoded as f64) as f32).collect();
    Ok(checkpoint::latent_tensor(mean, m.latent_tokens(), m.latent_channels, device))
}

/// Fields that may change when a run is resumed: they do not shape the trajectory.
pub const RESUMABLE_FIELDS: [&str; 9] = [
    "iterations",
    "val_every",
    "val_hairstyles",
    "checkpoint_every",
    "checkpoint_minutes",
    "log_every",
    "cache_tuples",
    "loader_threads",
    "prefetch_batches",
];

/// The fields (dotted paths) in which `given` differs from `saved`, leaving out those that
/// may change on resume ([`RESUMABLE_FIELDS`]); empty when the run may go on with `given`.
pub fn fields_changed(saved: &TrainConfig, given: &TrainConfig) -> Vec<String> {
    fn walk(a: &serde_json::Value, b: &serde_json::Value, path: &str, out: &mut Vec<String>) {
        match (a, b) {
            (serde_json::Value::Object(x), serde_json::Value::Object(y)) => {
                let keys: std::collections::BTreeSet<&String> = x.keys().chain(y.keys()).collect();
                for k in keys {
                    let p = if path.is_empty() { k.clone() } else { format!("{path}.{k}") };
                    match (x.get(k), y.get(k)) {
                        (Some(u), Some(v)) => walk(u, v, &p, out),
                        _ => out.push(p),
                    }
                }
            }
            _ if a != b => out.push(path.to_string()),
            _ => {}
        }
    }
    let (Ok(a), Ok(b)) = (serde_json::to_value(saved), serde_json::to_value(given)) else {
        return vec!["(unreadable configuration)".into()];
    };
    let mut out = Vec::new();
    walk(&a, &b, "", &mut out);
    out.retain(|f| !RESUMABLE_FIELDS.contains(&f.as_str()));
    out
}

/// Refuses to resume `run` with `given` when it changes a field that shapes the trajectory.
fn check_resumable(saved: &TrainConfig, given: &TrainConfig, path: &Path) -> Result<()> {
    let changed = fields_changed(saved, given);
    if changed.is_empty() {
        return Ok(());
    }
    Err(DoaeError::Checkpoint {
        what: format!(
            "was written with another configuration (changed: {}); resume with the run's own config.json, or \
             change only {}",
            changed.join(", "),
            RESUMABLE_FIELDS.join(", ")
        ),
        path: path.to_path_buf(),
    })
}

fn progress_bar(enabled: bool, total: usize, start: usize) -> indicatif::ProgressBar {
    if !enabled {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(total as u64);
    if let Ok(style) =
        indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} ({per_sec}, eta {eta}) {msg}")
    {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_position(start as u64);
    bar
}

fn loss_message(v: &LossValues, val: Option<&LossValues>) -> String {
    let mut s = format!(
        "loss {:.3e} (sdf {:.2e} ori {:.2e} cls {:.2e} kl {:.2e})",
        v.total, v.sdf, v.orientation, v.class, v.kl
    );
    if let Some(val) = val {
        s.push_str(&format!(" val {:.3e}", val.total));
    }
    s
}

/// Trains `config` on `train` (validating on `val` every `val_every` iterations), writing the
/// run folder described in [`crate::checkpoint`].
pub fn train(
    config: &TrainConfig,
    train: &dyn TupleSource,
    val: Option<&dyn TupleSource>,
    options: &TrainOptions,
) -> Result<TrainReport> {
    config.validate()?;
    let run = &options.out;
    std::fs::create_dir_all(run).map_err(io_err("creating the run folder", run))?;
    checkpoint::remove_temporaries(run)?;
    let mut trainer = Trainer::new(config, options.devices.clone())?;
    let device = trainer.main_device().clone();
    let existing = checkpoint::latest_checkpoint(run)?;
    let mut start = 0usize;
    let mut metrics_keep = 0usize;
    let mut checkpoint_dir = None;
    match (&existing, options.resume) {
        (Some(dir), true) => {
            let (saved, _) = checkpoint::read_state(dir)?;
            check_resumable(&saved, config, dir)?;
            let state = trainer.restore(dir)?;
            start = state.iteration;
            metrics_keep = state.metrics_lines;
            checkpoint_dir = Some(dir.clone());
        }
        (Some(dir), false) => {
            return Err(DoaeError::Checkpoint {
                what: "exists already; pass --resume to continue that run or choose another --out".into(),
                path: dir.clone(),
            });
        }
        (None, true) => {
            // Killed before its first checkpoint: it starts again, but with the run's settings.
            let saved_path = run.join(checkpoint::CONFIG_FILE);
            if saved_path.is_file() {
                check_resumable(&TrainConfig::load(&saved_path)?, config, &saved_path)?;
            }
        }
        (None, false) => {}
    }
    config.save_json(&run.join(checkpoint::CONFIG_FILE))?;
    let metrics_path = run.join("metrics.jsonl");
    let mut log = MetricsLog::open(&metrics_path, metrics_keep)?;
    let bar = progress_bar(options.progress, config.iterations, start);
    let mut report = TrainReport {
        run: run.clone(),
        iterations: start,
        last_train: None,
        last_val: None,
        checkpoint: checkpoint_dir,
        finished: false,
        skipped: Vec::new(),
        skipped_draws: 0,
        data_wait_s: 0.0,
        left_out: Vec::new(),
    };
    let save = |trainer: &Trainer, iteration: usize, lines: usize, mean: Option<&Tensor<3>>| -> Result<PathBuf> {
        let p = (iteration * config.batch_size) as u64;
        let n = train.len().max(1) as u64;
        let state = TrainState {
            iteration,
            seed: config.seed,
            sampler_epoch: p / n,
            sampler_cursor: (p % n) as usize,
            metrics_lines: lines,
            finished: mean.is_some(),
            hairtool_version: env!("CARGO_PKG_VERSION").to_string(),
        };
        checkpoint::save_checkpoint(
            run,
            CheckpointData {
                model: trainer.model(),
                optimizer: trainer.optimizer(),
                state: &state,
                config,
                mean_latent: mean,
            },
        )
    };
    let started = Instant::now();
    let mut last = config.iterations;
    let (train_skips, val_skips) = (Skips::default(), Skips::default());
    let warn = |skips: &Skips, split: &str| {
        for (name, reason) in skips.take_new() {
            let line = format!("warning: skipping {split} hairstyle {name}: {reason}");
            if bar.is_hidden() {
                eprintln!("{line}");
            } else {
                bar.println(line);
            }
        }
    };
    let prefetch = Prefetch::new(start, config.iterations, config.prefetch_batches);
    let stopped = std::thread::scope(|scope| -> Result<bool> {
        for _ in 0..config.loader_threads {
            scope.spawn(|| prefetch.read(train, config, &train_skips));
        }
        let _stop = StopOnDrop(&prefetch);
        let mut last_checkpoint = Instant::now();
        for (session, iteration) in (start..config.iterations).enumerate() {
            if session > 0 && options.time_budget.is_some_and(|b| started.elapsed() >= b) {
                last = iteration;
                break;
            }
            if options.stop_after.is_some_and(|k| session >= k) {
                return Ok(true);
            }
            let t0 = Instant::now();
            let (batch, noise, data_wait_s) = prefetch.take(iteration)?;
            report.data_wait_s += data_wait_s;
            warn(&train_skips, "train");
            // How far through the run: by iterations, or by the time budget when it ends first
            // (a resumed run restarts its time budget, and with it the time part of the schedule).
            let by_time =
                options.time_budget.map_or(0.0, |b| started.elapsed().as_secs_f64() / b.as_secs_f64().max(1e-9));
            let progress = (iteration as f64 / config.iterations.max(1) as f64).max(by_time);
            let values = trainer.step_at(&batch, &noise, progress);
            let done = iteration + 1;
            report.iterations = done;
            report.last_train = Some(values);
            let out_of_time = options.time_budget.is_some_and(|b| started.elapsed() >= b);
            if done % config.log_every == 0 || done == config.iterations || out_of_time {
                log.write(&MetricsLine {
                    split: "train".into(),
                    iteration: done,
                    loss: values,
                    seconds: t0.elapsed().as_secs_f64(),
                    data_wait_s: Some(data_wait_s),
                    skipped_draws: Some(train_skips.draws()),
                })?;
            }
            if let Some(val) = val.filter(|v| config.val_every > 0 && done % config.val_every == 0 && !v.is_empty()) {
                let tv = Instant::now();
                let v = validate(&trainer.model().valid(), val, config, &device.clone().inner(), &val_skips)?;
                warn(&val_skips, "val");
                log.write(&MetricsLine {
                    split: "val".into(),
                    iteration: done,
                    loss: v,
                    seconds: tv.elapsed().as_secs_f64(),
                    data_wait_s: None,
                    skipped_draws: Some(val_skips.draws()),
                })?;
                report.last_val = Some(v);
                plot_loss_curve(&read_metrics(&metrics_path)?, &run.join("loss.png"))?;
            }
            bar.set_position(done as u64);
            bar.set_message(loss_message(&values, report.last_val.as_ref()));
            let due = done % config.checkpoint_every == 0
                || last_checkpoint.elapsed().as_secs_f64() >= 60.0 * config.checkpoint_minutes;
            if due && done != config.iterations && !out_of_time {
                report.checkpoint = Some(save(&trainer, done, log.lines(), None)?);
                last_checkpoint = Instant::now();
                plot_loss_curve(&read_metrics(&metrics_path)?, &run.join("loss.png"))?;
            }
        }
        Ok(false)
    })?;
    let skipped = |report: &mut TrainReport| {
        report.skipped = train_skips.tuples();
        report.skipped.extend(val_skips.tuples());
        report.skipped_draws = train_skips.draws() + val_skips.draws();
    };
    if stopped {
        bar.abandon();
        skipped(&mut report);
        return Ok(report);
    }
    bar.finish();
    // The final checkpoint carries the mean latent code of the training set.
    let plain = trainer.model().valid();
    let inference_device = device.inner();
    let mean = mean_latent(&plain, train, config, &inference_device, &train_skips)?;
    warn(&train_skips, "train");
    report.checkpoint = Some(save(&trainer, last, log.lines(), Some(&mean))?);
    report.iterations = last;
    report.finished = true;
    skipped(&mut report);
    plot_loss_curve(&read_metrics(&metrics_path)?, &run.join("loss.png"))?;
    Ok(report)
}
