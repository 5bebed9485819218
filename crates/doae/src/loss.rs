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
