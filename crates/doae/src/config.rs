//! Model and training configurations (JSON or TOML files in `configs/`).
//!
//! The training configuration nests the model configuration, either inline (`[model]` table /
//! `"model": {…}`) or as a path relative to the training file (`model = "model/doae-tiny.json"`).
//! A run saves the resolved configuration (model inline) next to every checkpoint, so a
//! checkpoint always travels with the exact configuration that made it.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{io_err, DoaeError, Result};

/// The DOAE architecture (SPEC section 3). Field names are the ones of the JSON files in
/// `configs/model/`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DoaeConfig {
    /// Transformer width (channels of every token).
    pub width: usize,
    /// Attention heads; `width` must be a multiple.
    pub heads: usize,
    /// Self-attention blocks of the encoder.
    pub encoder_layers: usize,
    /// Self-attention blocks of *each* decoder head (D, O and C have their own stack).
    pub decoder_layers: usize,
    /// Channels of the latent code per token.
    pub latent_channels: usize,
    /// FPS tokens per branch (uniform and salient); the latent has `2·tokens` rows.
    pub tokens: usize,
    /// Log-spaced Fourier frequencies `base·2^0 … base·2^(n−1)` of the position embedding
    /// (8 ⇒ 51 dims).
    #[serde(default = "default_frequencies")]
    pub fourier_frequencies: usize,
    /// `base` of the embedding frequencies (default 1, the peer's; 3DShape2VecSet and Dora
    /// use π on positions normalised to [−1, 1]).
    #[serde(default = "default_one")]
    pub frequency_base: f32,
    /// Positions are embedded as `u = (x − position_centre_m) / position_half_extent_m`
    /// (default: the raw metres, the peer's). The bench and paper configurations map the
    /// synth box of the USC frame, x∈[−0.3, 0.3], y∈[1.0, 2.0], z∈[−0.3, 0.35], into [−1, 1]
    /// (centre (0, 1.5, 0.025), half extent 0.5 m): on raw metres the highest of 8
    /// frequencies has a 49 mm wavelength, too coarse for curls; normalised with base π it
    /// has 7.8 mm.
    #[serde(default)]
    pub position_centre_m: [f32; 3],
    #[serde(default = "default_one")]
    pub position_half_extent_m: f32,
    /// Hidden width of the MLPs as a multiple of `width`.
    #[serde(default = "default_mlp_ratio")]
    pub mlp_ratio: usize,
    /// Clamp of the log-variance of the KL bottleneck.
    #[serde(default = "default_logvar_min")]
    pub logvar_min: f32,
    #[serde(default = "default_logvar_max")]
    pub logvar_max: f32,
    /// Epsilon of every LayerNorm (PyTorch's default).
    #[serde(default = "default_ln_eps")]
    pub layer_norm_eps: f64,
}

fn default_frequencies() -> usize {
    8
}
fn default_one() -> f32 {
    1.0
}
fn default_mlp_ratio() -> usize {
    4
}
fn default_logvar_min() -> f32 {
    -30.0
}
fn default_logvar_max() -> f32 {
    20.0
}
fn default_ln_eps() -> f64 {
    1e-5
}

impl DoaeConfig {
    /// The peer's defaults (`doae_peer.py`): width 128, 4 heads, 2 + 2 layers, latent 32,
    /// 256 tokens per branch. Also `configs/model/doae-tiny.json`.
    pub fn tiny() -> Self {
        Self::new(128, 4, 2, 2, 32, 256)
    }

    /// The paper-scale configuration (Dora): width 768, 12 heads, 8 + 8 layers, latent 64,
    /// 1 024 tokens per branch. Also `configs/model/doae-paper.json`.
    pub fn paper() -> Self {
        Self::new(768, 12, 8, 8, 64, 1024).with_usc_box_embedding()
    }

    /// Embeds positions normalised from the synth box of the USC frame (x∈[−0.3, 0.3],
    /// y∈[1.0, 2.0], z∈[−0.3, 0.35]) into [−1, 1] with frequencies π·2^k, as Dora embeds its
    /// unit-cube shapes (the paper and bench configurations).
    pub fn with_usc_box_embedding(mut self) -> Self {
        self.frequency_base = std::f32::consts::PI;
        self.position_centre_m = [0.0, 1.5, 0.025];
        self.position_half_extent_m = 0.5;
        self
    }

    /// A configuration with the given sizes and default embedding, MLP ratio and clamps.
    pub fn new(
        width: usize,
        heads: usize,
        encoder_layers: usize,
        decoder_layers: usize,
        latent_channels: usize,
        tokens: usize,
    ) -> Self {
        Self {
            width,
            heads,
            encoder_layers,
            decoder_layers,
            latent_channels,
            tokens,
            fourier_frequencies: default_frequencies(),
            frequency_base: 1.0,
            position_centre_m: [0.0; 3],
            position_half_extent_m: 1.0,
            mlp_ratio: default_mlp_ratio(),
            logvar_min: default_logvar_min(),
            logvar_max: default_logvar_max(),
            layer_norm_eps: default_ln_eps(),
        }
    }

    /// Dimensions of the Fourier embedding of a 3-vector: the input plus sin and cos of every
    /// frequency per axis (8 frequencies ⇒ 51).
    pub fn embed_dims(&self) -> usize {
        3 + 2 * 3 * self.fourier_frequencies
    }

    /// Rows of the latent code: `2·tokens` (uniform tokens first, then salient).
    pub fn latent_tokens(&self) -> usize {
        2 * self.tokens
    }

    /// Checks the sizes.
    pub fn validate(&self) -> Result<()> {
        let bad = |what: String| Err(DoaeError::Config { what });
        if self.width == 0 || self.heads == 0 || !self.width.is_multiple_of(self.heads) {
            return bad(format!("`width` ({}) must be a positive multiple of `heads` ({})", self.width, self.heads));
        }
        if self.latent_channels == 0 || self.tokens == 0 || self.mlp_ratio == 0 {
            return bad("`latent_channels`, `tokens` and `mlp_ratio` must be positive".into());
        }
        if !(self.frequency_base.is_finite() && self.frequency_base > 0.0) {
            return bad(format!("`frequency_base` ({}) must be positive", self.frequency_base));
        }
        if !(self.position_half_extent_m.is_finite() && self.position_half_extent_m > 0.0)
            || self.position_centre_m.iter().any(|c| !c.is_finite())
        {
            return bad(format!(
                "`position_half_extent_m` ({}) must be positive and `position_centre_m` ({:?}) finite",
                self.position_half_extent_m, self.position_centre_m
            ));
        }
        if self.logvar_min >= self.logvar_max {
            return bad(format!("`logvar_min` ({}) must be below `logvar_max` ({})", self.logvar_min, self.logvar_max));
        }
        Ok(())
    }

    /// Reads a model configuration (`.json` or `.toml`).
    pub fn load(path: &Path) -> Result<Self> {
        let config: Self = parse_file(path)?;
        config.validate()?;
        Ok(config)
    }
}

/// Weights of the loss terms (paper appendix: λ_D = 10, λ_O = 0.02, λ_C = 0.01, λ_KL = 0.001).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LossWeights {
    pub sdf: f32,
    pub orientation: f32,
    pub class: f32,
    /// Only used in training; the latent optimisation has no KL term.
    pub kl: f32,
}

impl Default for LossWeights {
    fn default() -> Self {
        Self { sdf: 10.0, orientation: 0.02, class: 0.01, kl: 0.001 }
    }
}

/// How each iteration draws its points from one hairstyle (see [`crate::sampling`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SamplingConfig {
    /// Points drawn from `P_uniform` for the encoder's cross-attention (the FPS tokens are
    /// picked among them).
    pub uniform_points: usize,
    /// Points drawn from `P_salient`.
    pub salient_points: usize,
    /// Supervision queries per hairstyle per iteration (paper: 100 000).
    pub queries_per_iter: usize,
    /// Even sampling over the orientation bins (the paper's strategy); `false` is the
    /// ablation "without even sampling": every query then follows the |sdf| importance.
    pub even_sampling: bool,
    /// Share of the queries spread evenly over the non-empty hair orientation bins.
    pub even_fraction: f32,
    /// Spatial importance: a query is drawn with weight `exp(−|sdf|/τ) + floor`.
    pub sdf_tau_m: f32,
    /// The floor of that weight, so far-field queries keep some share.
    pub importance_floor: f32,
    /// The importance part is drawn from a uniform pool of this many times as many queries
    /// (read as windows of every bin; see [`crate::sampling`]).
    pub importance_pool: f32,
    /// Random start point of FPS in training (`false`: always the first drawn point).
    pub random_fps_start: bool,
}

impl Default for SamplingConfig {
    fn default() -> Self {
        Self {
            uniform_points: 4096,
            salient_points: 2048,
            queries_per_iter: 8192,
            even_sampling: true,
            even_fraction: 0.5,
            sdf_tau_m: 0.01,
            importance_floor: 0.05,
            importance_pool: 2.0,
            random_fps_start: true,
        }
    }
}

impl SamplingConfig {
    /// Checks the counts and fractions.
    pub fn validate(&self) -> Result<()> {
        let bad = |what: String| Err(DoaeError::Config { what });
        if self.uniform_points == 0 || self.salient_points == 0 || self.queries_per_iter == 0 {
            return bad("`sampling.uniform_points`, `salient_points` and `queries_per_iter` must be positive".into());
        }
        if !(0.0..=1.0).contains(&self.even_fraction) {
            return bad(format!("`sampling.even_fraction` ({}) must be in [0, 1]", self.even_fraction));
        }
        if self.sdf_tau_m.is_nan()
            || self.sdf_tau_m <= 0.0
            || self.importance_floor.is_nan()
            || self.importance_floor < 0.0
        {
            return bad("`sampling.sdf_tau_m` must be positive and `importance_floor` non-negative".into());
        }
        if !(self.importance_pool.is_finite() && self.importance_pool >= 1.0) {
            return bad(format!("`sampling.importance_pool` ({}) must be at least 1", self.importance_pool));
        }
        Ok(())
    }
}

/// Adam's hyper-parameters (PyTorch's defaults; burn's default epsilon is 1e-5).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdamSettings {
    pub learning_rate: f64,
    pub beta_1: f32,
    pub beta_2: f32,
    pub epsilon: f32,
    /// Training only: the learning rate falls along a half cosine from `learning_rate` to
    /// `learning_rate · final_lr_fraction` over the run (its `iterations`, or its `--minutes`
    /// budget when that ends it first). 1 (the default): constant, the paper's.
    pub final_lr_fraction: f64,
}

impl Default for AdamSettings {
    fn default() -> Self {
        Self { learning_rate: 1e-4, beta_1: 0.9, beta_2: 0.999, epsilon: 1e-8, final_lr_fraction: 1.0 }
    }
}

impl AdamSettings {
    /// The learning rate at `progress` (0 at the start of the run, 1 at its end; clamped).
    pub fn learning_rate_at(&self, progress: f64) -> f64 {
        let t = progress.clamp(0.0, 1.0);
        let f = self.final_lr_fraction;
        self.learning_rate * (f + (1.0 - f) * 0.5 * (1.0 + (std::f64::consts::PI * t).cos()))
    }

    /// burn's Adam with these settings.
    pub fn adam_config(&self) -> burn::optim::AdamConfig {
        burn::optim::AdamConfig::new().with_beta_1(self.beta_1).with_beta_2(self.beta_2).with_epsilon(self.epsilon)
    }
}

/// The model configuration of a training file: inline, or a path relative to that file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum ModelSource {
    Inline(DoaeConfig),
    File(PathBuf),
}

/// A training run (`configs/train-*.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// The model (inline or a path, resolved by [`TrainConfig::load`]).
    pub model: ModelSource,
    /// Hairstyles per iteration (split over `--devices`).
    pub batch_size: usize,
    /// Total iterations.
    pub iterations: usize,
    /// Seeds the initial weights, the hairstyle order, every draw and the KL noise.
    pub seed: u64,
    /// Validate on the val split every this many iterations (0: never).
    #[serde(default)]
    pub val_every: usize,
    /// Hairstyles of the val split used per validation (0: all).
    #[serde(default)]
    pub val_hairstyles: usize,
    /// Write a checkpoint every this many iterations (the last iteration always writes one).
    pub checkpoint_every: usize,
    /// Also write one when this many minutes have passed since the last (or since the start),
    /// so a killed run loses at most this much work however slow its iterations are.
    #[serde(default = "five")]
    pub checkpoint_minutes: f64,
    /// Write a train metrics line every this many iterations.
    #[serde(default = "one")]
    pub log_every: usize,
    #[serde(default)]
    pub optimizer: AdamSettings,
    #[serde(default)]
    pub loss: LossWeights,
    #[serde(default)]
    pub sampling: SamplingConfig,
    /// Unused: training reads tuples by the window and keeps none in memory (accepted so
    /// that older configurations still load).
    #[serde(default)]
    pub cache_tuples: usize,
    /// Reader threads that draw the batches ahead of the step.
    #[serde(default = "two")]
    pub loader_threads: usize,
    /// Ready batches the readers keep queued ahead of the step.
    #[serde(default = "four")]
    pub prefetch_batches: usize,
    /// Hairstyles encoded at once for the mean latent code.
    #[serde(default = "four")]
    pub mean_latent_batch: usize,
}

fn one() -> usize {
    1
}
fn two() -> usize {
    2
}
fn four() -> usize {
    4
}
fn five() -> f64 {
    5.0
}

impl TrainConfig {
    /// Reads a training configuration (`.toml` or `.json`) and resolves a model path relative
    /// to it.
    pub fn load(path: &Path) -> Result<Self> {
        let mut config: Self = parse_file(path)?;
        if let ModelSource::File(model_path) = &config.model {
            let resolved = match path.parent() {
                Some(dir) if model_path.is_relative() => dir.join(model_path),
                _ => model_path.clone(),
            };
            config.model = ModelSource::Inline(DoaeConfig::load(&resolved)?);
        }
        config.validate()?;
        Ok(config)
    }

    /// A configuration for `model` with the defaults of the paper's loss and optimiser.
    pub fn new(model: DoaeConfig, batch_size: usize, iterations: usize, seed: u64) -> Self {
        Self {
            model: ModelSource::Inline(model),
            batch_size,
            iterations,
            seed,
            val_every: 0,
            val_hairstyles: 0,
            checkpoint_every: iterations.max(1),
            checkpoint_minutes: 5.0,
            log_every: 1,
            optimizer: AdamSettings::default(),
            loss: LossWeights::default(),
            sampling: SamplingConfig::default(),
            cache_tuples: 0,
            loader_threads: 2,
            prefetch_batches: 4,
            mean_latent_batch: 4,
        }
    }

    /// The model configuration (after [`TrainConfig::load`] it is always inline).
    pub fn model(&self) -> Result<&DoaeConfig> {
        match &self.model {
            ModelSource::Inline(model) => Ok(model),
            ModelSource::File(path) => Err(DoaeError::Config {
                what: format!(
                    "the model configuration {path:?} is not resolved; load the training file with TrainConfig::load"
                ),
            }),
        }
    }

    /// Checks every part.
    pub fn validate(&self) -> Result<()> {
        self.model()?.validate()?;
        self.sampling.validate()?;
        if self.batch_size == 0
            || self.iterations == 0
            || self.checkpoint_every == 0
            || self.log_every == 0
            || self.loader_threads == 0
            || self.prefetch_batches == 0
        {
            return Err(DoaeError::Config {
                what: "`batch_size`, `iterations`, `checkpoint_every`, `log_every`, `loader_threads` and \
                       `prefetch_batches` must be positive"
                    .into(),
            });
        }
        if self.checkpoint_minutes.is_nan() || self.checkpoint_minutes <= 0.0 {
            return Err(DoaeError::Config {
                what: format!("`checkpoint_minutes` must be positive, not {}", self.checkpoint_minutes),
            });
        }
        if self.optimizer.learning_rate.is_nan() || self.optimizer.learning_rate <= 0.0 {
            return Err(DoaeError::Config { what: "`optimizer.learning_rate` must be positive".into() });
        }
        if !(self.optimizer.final_lr_fraction > 0.0 && self.optimizer.final_lr_fraction <= 1.0) {
            return Err(DoaeError::Config {
                what: format!(
                    "`optimizer.final_lr_fraction` must be in (0, 1], not {}",
                    self.optimizer.final_lr_fraction
                ),
            });
        }
        Ok(())
    }

    /// Writes the configuration as pretty JSON (model inline).
    pub fn save_json(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(|e| DoaeError::Config { what: e.to_string() })?;
        std::fs::write(path, text).map_err(io_err("writing the configuration", path))
    }
}

/// Parses JSON or TOML by the file's extension (JSON unless it ends in `.toml`).
fn parse_file<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(io_err("reading the configuration", path))?;
    if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("toml")) {
        toml::from_str(&text).map_err(|e| DoaeError::ConfigParse {
            format: "TOML",
            message: e.to_string(),
            path: path.to_path_buf(),
        })
    } else {
        serde_json::from_str(&text).map_err(|e| DoaeError::ConfigParse {
            format: "JSON",
            message: e.to_string(),
            path: path.to_path_buf(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_learning_rate_falls_along_a_half_cosine_to_its_final_fraction() {
        let constant = AdamSettings::default();
        for t in [0.0, 0.3, 1.0, 2.0] {
            assert_eq!(constant.learning_rate_at(t), 1e-4);
        }
        let a = AdamSettings { learning_rate: 1e-3, final_lr_fraction: 0.1, ..AdamSettings::default() };
        assert!((a.learning_rate_at(0.0) - 1e-3).abs() < 1e-12);
        assert!((a.learning_rate_at(0.5) - 0.55e-3).abs() < 1e-12);
        assert!((a.learning_rate_at(1.0) - 1e-4).abs() < 1e-12);
        assert!((a.learning_rate_at(7.0) - 1e-4).abs() < 1e-12, "clamped past the end");
        let mut prev = f64::INFINITY;
        for i in 0..=100 {
            let lr = a.learning_rate_at(i as f64 / 100.0);
            assert!(lr <= prev);
            prev = lr;
        }
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
        let mut c = TrainConfig::load(&root.join("train-tiny.toml")).unwrap();
        c.optimizer.final_lr_fraction = 0.0;
        assert!(c.validate().is_err());
    }

    #[test]
    fn shipped_configs_parse_and_nest() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
        assert_eq!(DoaeConfig::load(&root.join("model/doae-tiny.json")).unwrap(), DoaeConfig::tiny());
        assert_eq!(DoaeConfig::load(&root.join("model/doae-paper.json")).unwrap(), DoaeConfig::paper());
        let bench = DoaeConfig::load(&root.join("model/doae-bench.json")).unwrap();
        assert_eq!(bench, DoaeConfig::new(64, 4, 2, 1, 16, 128).with_usc_box_embedding());
        let train = TrainConfig::load(&root.join("train-tiny.toml")).unwrap();
        assert_eq!(train.model().unwrap(), &DoaeConfig::tiny());
        let paper = TrainConfig::load(&root.join("train-paper.toml")).unwrap();
        assert_eq!(paper.model().unwrap(), &DoaeConfig::paper());
        assert_eq!(paper.sampling.queries_per_iter, 100_000);
        assert_eq!(paper.batch_size, 32);
    }

    #[test]
    fn bad_sizes_are_config_errors() {
        let mut c = DoaeConfig::tiny();
        c.heads = 3;
        assert!(matches!(c.validate(), Err(DoaeError::Config { .. })));
        let mut c = DoaeConfig::tiny();
        c.position_half_extent_m = 0.0;
        assert!(matches!(c.validate(), Err(DoaeError::Config { .. })));
        let mut c = DoaeConfig::tiny();
        c.frequency_base = f32::NAN;
        assert!(matches!(c.validate(), Err(DoaeError::Config { .. })));
    }
}
