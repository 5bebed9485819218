//! Latent optimisation with the decoder frozen (paper eq. L_opt): only the latent code `z`
//! is updated, by Adam; the model's parameters get no gradient and never change.

use burn::module::Module;
use burn::optim::{Adam, AdamState, Optimizer};
use burn::tensor::Tensor;

use crate::config::{AdamSettings, LossWeights};
use crate::loss::{loss, masked_loss, LossValues, MaskedTargets, Targets};
use crate::model::Doae;

/// Adam over one latent code.
pub struct LatentOptimizer {
    z: Tensor<3>,
    adam: Adam,
    state: Option<AdamState<3>>,
    learning_rate: f64,
    steps: usize,
}

impl Doae {
    /// The model with every parameter excluded from gradients (for the latent optimisation).
    /// Gradients still flow *through* it to the latent.
    pub fn frozen(self) -> Self {
        self.freeze()
    }
}

impl LatentOptimizer {
    /// Starts from `z0` (`[1, 2T, latent]`, e.g. the training set's mean latent) on an
    /// autodiff device (`Device::flex().autodiff()`, ...).
    pub fn new(z0: Tensor<3>, settings: &AdamSettings) -> Self {
        Self {
            z: z0.detach().autodiff().require_grad(),
            adam: settings.adam_config().build(),
            state: None,
            learning_rate: settings.learning_rate,
            steps: 0,
        }
    }

    /// One step: decode the queries with the frozen `model`, take the weighted loss against
    /// `targets` (no KL), back-propagate to `z` only and update it.
    ///
    /// # Shapes
    /// - `queries`: `[1, Q, 3]`; `targets`: see [`Targets`] with batch 1
    pub fn step(&mut self, model: &Doae, queries: Tensor<3>, targets: &Targets, weights: &LossWeights) -> LossValues {
        let decoded = model.decode(self.z.clone(), queries);
        let l = loss(&decoded, targets, weights, None);
        let values = l.values();
        self.update(l.total);
        values
    }

    /// One step of the inference objective ([`masked_loss`]): each term over its own queries.
    ///
    /// # Shapes
    /// - `queries`: `[1, Q, 3]`; `targets`: `Q` queries
    pub fn step_masked(
        &mut self,
        model: &Doae,
        queries: Tensor<3>,
        targets: &MaskedTargets,
        weights: &LossWeights,
    ) -> LossValues {
        let decoded = model.decode(self.z.clone(), queries);
        let l = masked_loss(&decoded, targets, weights);
        let values = l.values();
        self.update(l.total);
        values
    }

    /// Back-propagates `total` to `z` only and takes one Adam step.
    fn update(&mut self, total: Tensor<1>) {
        let grads = total.backward();
        if let Some(grad) = self.z.grad(&grads) {
            let (z, state) = self.adam.step(self.learning_rate, self.z.clone().inner(), grad, self.state.take());
            self.z = z.autodiff().require_grad();
            self.state = state;
        }
        self.steps += 1;
    }

    /// The current latent, without autodiff.
    pub fn latent(&self) -> Tensor<3> {
        self.z.clone().inner()
    }

    /// Steps taken.
    pub fn steps(&self) -> usize {
        self.steps
    }
}
