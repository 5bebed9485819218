//! The training and latent-optimisation losses (paper eq. L_train and L_opt).
//!
//! `λ_D·MSE(D̂, D) + λ_O·MSE(Ô, O) + λ_C·CE(Ĉ, C) (+ λ_KL·KL)`, each term a mean: the MSEs
//! over every query (and, for O, every component: bust queries have the target 0), the
//! cross-entropy over every query, the KL `0.5·mean(μ² + σ² − 1 − log σ²)` over every latent
//! entry (as the peer). The weights come from [`LossWeights`].

use burn::tensor::activation::log_softmax;
use burn::tensor::{Device, Tensor, TensorData};

use crate::config::LossWeights;
use crate::model::Decoded;

/// Supervision at the queries, on the device.
#[derive(Debug, Clone)]
pub struct Targets {
    /// `[batch, Q, 1]`
    pub sdf: Tensor<3>,
    /// `[batch, Q, 3]`
    pub orientation: Tensor<3>,
    /// One-hot class (bust, hair), `[batch, Q, 2]`.
    pub class_one_hot: Tensor<3>,
}

impl Targets {
    /// From CPU arrays of `batch·q` queries (row-major).
    pub fn from_slices(
        batch: usize,
        q: usize,
        sdf: &[f32],
        orientation: &[f32],
        class: &[u8],
        device: &Device,
    ) -> Self {
        let one_hot: Vec<f32> = class.iter().flat_map(|&c| if c == 0 { [1.0, 0.0] } else { [0.0, 1.0] }).collect();
        Self {
            sdf: Tensor::from_data(TensorData::new(sdf.to_vec(), [batch, q, 1]), device),
            orientation: Tensor::from_data(TensorData::new(orientation.to_vec(), [batch, q, 3]), device),
            class_one_hot: Tensor::from_data(TensorData::new(one_hot, [batch, q, 2]), device),
        }
    }
}

/// The loss terms as tensors of one element (still on the autodiff tape).
#[derive(Debug, Clone)]
pub struct LossTensors {
    /// The weighted sum, what `backward` starts from.
    pub total: Tensor<1>,
    pub sdf: Tensor<1>,
    pub orientation: Tensor<1>,
    pub class: Tensor<1>,
    /// `None` for the latent optimisation.
    pub kl: Option<Tensor<1>>,
}

/// The loss terms read back to the CPU (unweighted terms, weighted total).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LossValues {
    pub total: f32,
    pub sdf: f32,
    pub orientation: f32,
    pub class: f32,
    pub kl: f32,
}

impl LossTensors {
    /// Reads the terms (one synchronisation).
    pub fn values(&self) -> LossValues {
        let mut parts = vec![self.total.clone(), self.sdf.clone(), self.orientation.clone(), self.class.clone()];
        if let Some(kl) = &self.kl {
            parts.push(kl.clone());
        }
        let v = crate::model::tensor_vec(Tensor::cat(parts, 0).detach());
        LossValues { total: v[0], sdf: v[1], orientation: v[2], class: v[3], kl: v.get(4).copied().unwrap_or(0.0) }
    }
}

/// `0.5·mean(μ² + exp(logvar) − 1 − logvar)`.
///
/// # Shapes
/// - `mean`, `logvar`: `[batch, 2T, latent]` → `[1]`
pub fn kl_divergence(mean: Tensor<3>, logvar: Tensor<3>) -> Tensor<1> {
    (mean.square() + logvar.clone().exp() - logvar).sub_scalar(1.0).mean().mul_scalar(0.5)
}

/// The weighted reconstruction loss, plus `λ_KL·kl` when given.
pub fn loss(decoded: &Decoded, targets: &Targets, weights: &LossWeights, kl: Option<Tensor<1>>) -> LossTensors {
    let sdf = (decoded.sdf.clone() - targets.sdf.clone()).square().mean();
    let orientation = (decoded.orientation.clone() - targets.orientation.clone()).square().mean();
    let log_p = log_softmax(decoded.class_logits.clone(), 2); // [batch, Q, 2]
    let class = (log_p * targets.class_one_hot.clone()).sum_dim(2).mean().neg();
    let mut total = sdf.clone().mul_scalar(weights.sdf)
        + orientation.clone().mul_scalar(weights.orientation)
        + class.clone().mul_scalar(weights.class);
    if let Some(kl) = &kl {
        total = total + kl.clone().mul_scalar(weights.kl);
    }
    LossTensors { total, sdf, orientation, class, kl }
}

/// Targets of the inference-time latent optimisation (SPEC §4 step 3), where each query
/// supervises only some terms: random points the signed distance of the input mesh, lifted
/// points the orientation, labelled points the class. Each term is a weighted mean over the
/// queries whose weight for it is non-zero (a weight of 0 leaves a query out of the term;
/// user strokes may weigh more than 1).
#[derive(Debug, Clone)]
pub struct MaskedTargets {
    pub targets: Targets,
    /// `[1, Q, 1]` per-query weights of the three terms.
    pub sdf_weight: Tensor<3>,
    pub orientation_weight: Tensor<3>,
    pub class_weight: Tensor<3>,
}

impl MaskedTargets {
    /// From CPU arrays of `q` queries (batch 1); weights per query and term.
    #[allow(clippy::too_many_arguments)]
    pub fn from_slices(
        sdf: &[f32],
        orientation: &[f32],
        class: &[u8],
        sdf_weight: &[f32],
        orientation_weight: &[f32],
        class_weight: &[f32],
        device: &Device,
    ) -> Self {
        let q = sdf.len();
        let w = |v: &[f32]| Tensor::from_data(TensorData::new(v.to_vec(), [1, q, 1]), device);
        Self {
            targets: Targets::from_slices(1, q, sdf, orientation, class, device),
            sdf_weight: w(sdf_weight),
            orientation_weight: w(orientation_weight),
            class_weight: w(class_weight),
        }
    }
}

/// `Σ w·e / max(Σ w, ε)` over queries, `e`: `[1, Q, 1]`.
fn weighted_mean(e: Tensor<3>, w: Tensor<3>) -> Tensor<1> {
    let denom = w.clone().sum().clamp_min(1e-6);
    (e * w).sum() / denom
}

/// The weighted loss of the latent optimisation: `λ_D·MSE(D) + λ_O·MSE(O) + λ_C·CE(C)`, each
/// term over its own queries (see [`MaskedTargets`]); no KL.
pub fn masked_loss(decoded: &Decoded, targets: &MaskedTargets, weights: &LossWeights) -> LossTensors {
    let t = &targets.targets;
    let sdf = weighted_mean((decoded.sdf.clone() - t.sdf.clone()).square(), targets.sdf_weight.clone());
    let ori_err = (decoded.orientation.clone() - t.orientation.clone()).square().mean_dim(2);
    let orientation = weighted_mean(ori_err, targets.orientation_weight.clone());
    let log_p = log_softmax(decoded.class_logits.clone(), 2);
    let ce = (log_p * t.class_one_hot.clone()).sum_dim(2).neg();
    let class = weighted_mean(ce, targets.class_weight.clone());
    let total = sdf.clone().mul_scalar(weights.sdf)
        + orientation.clone().mul_scalar(weights.orientation)
        + class.clone().mul_scalar(weights.class);
    LossTensors { total, sdf, orientation, class, kl: None }
}
