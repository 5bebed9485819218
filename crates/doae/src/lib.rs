//! The Dual Orientation AutoEncoder (DOAE) of HairLRM on burn 0.22: model, losses, sampling,
//! training, latent optimisation and evaluation — the one model crate that `hairtool train`,
//! `hairtool eval` and `hairtool infer` share.
//!
//! - [`model`]: the network (Fourier embedding, dual cross-attention, KL bottleneck, three
//!   decoder heads, chunked decoding); [`config::DoaeConfig`] builds it.
//! - [`fps`]: farthest point sampling of the encoder tokens (CPU, O(N·K)).
//! - [`sampling`]: the per-iteration draws, with even sampling over orientation bins.
//! - [`loss`], [`latent`], [`optimise`]: the training loss; the latent optimisation with a
//!   frozen decoder, its targets and early stopping.
//! - [`train`], [`checkpoint`], [`metrics`]: the training loop, crash-safe checkpoints and
//!   resumption, metrics and the loss curve.
//! - [`eval`]: Table 1 (orientation MSE, mean/median angular error, curly vs straight).
//! - [`export`]: a checkpoint's weights as safetensors under the PyTorch peer's names.
//! - [`backend`]: flex (CPU, default), wgpu and cuda (opt-in features) devices.
//!
//! Backends: the default build has burn's `flex` CPU backend only. `--features wgpu` /
//! `--features cuda` add GPU backends (`cargo check --release --features wgpu`); they are
//! never in the default build or CI (burn-wgpu alone compiles for about an hour on 2 cores).

pub mod attention;
pub mod backend;
pub mod batch;
pub mod checkpoint;
pub mod config;
pub mod data;
pub mod encode;
pub mod error;
pub mod eval;
pub mod export;
pub mod fps;
pub mod fused;
pub mod kernels;
pub mod latent;
pub mod loss;
pub mod metrics;
pub mod model;
pub mod optimise;
pub mod run;
pub mod sampling;
pub mod train;

pub use backend::BackendKind;
pub use config::{AdamSettings, DoaeConfig, LossWeights, SamplingConfig, TrainConfig};
pub use data::{Hdf5Source, MemorySource, TupleSource};
pub use encode::encode_tuple;
pub use error::{DoaeError, Result};
pub use eval::{evaluate, BaselineInputs, EvalOptions, EvalPoints, EvalReport, Predictor};
pub use latent::LatentOptimizer;
pub use model::{Cloud, Decoded, DecodedPoints, Doae};
pub use optimise::{optimise_latent, EarlyStop, FitTargets, OptimiseConfig, OptimiseLog};
pub use train::{train, TrainOptions, TrainReport, Trainer};

/// burn, re-exported so the CLI and tests use the same version.
pub use burn;
