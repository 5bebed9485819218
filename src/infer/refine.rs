//! Encoding strands (refinement, SPEC §4 step 7, and `hairtool interpolate`): synth steps 2–6
//! (densify, hair mesh, union with the bust, salient strands, uniform cloud) on the strands,
//! no ground truth needed, then the encoder's latent mean.

use anyhow::{Context, Result};
use hairtool_dataset::TupleRows;
use hairtool_doae::burn::tensor::{Device, Tensor};
use hairtool_doae::{encode_tuple, Doae, TrainConfig};
use hairtool_strands::hairstyle::Hairstyle;
use hairtool_synth::pipeline::{synthesize, Shared};
use hairtool_synth::SynthConfig;

/// The latent mean `[1, 2T, latent]` of `hair` (bust frame).
pub fn encode_strands(
    model: &Doae,
    train: &TrainConfig,
    hair: &Hairstyle,
    shared: &Shared,
    synth: &SynthConfig,
    name: &str,
    device: &Device,
) -> Result<Tensor<3>> {
    let tuple = synthesize(hair.clone(), name, name, shared, synth, &|_| {})
        .with_context(|| format!("synthesising the encoder input of {name}"))?;
    let mut rows = TupleRows::new(&tuple).context("preparing the encoder input")?;
    encode_tuple(model, &mut rows, &train.sampling, train.seed, 0, device).context("encoding the strands")
}
