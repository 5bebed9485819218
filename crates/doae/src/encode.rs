//! Encoding one hairstyle to its latent code (the mean: no noise), as evaluation, inference's
//! refinement and latent interpolation do it.

use burn::tensor::{Device, Tensor};
use hairtool_dataset::RowSource;

use crate::config::SamplingConfig;
use crate::error::Result;
use crate::model::{Cloud, Doae};
use crate::sampling::{draw, stream_rng, streams};

/// The latent mean `[1, 2T, latent]` of the hairstyle `rows` (a tuple in the sampling layout:
/// `hairtool_dataset::TupleRows` of an arranged tuple, or a tuple file's reader): one seeded
/// draw of `sampling`'s cloud sizes, FPS from the first drawn point (deterministic), encoded
/// by `model`.
pub fn encode_tuple(
    model: &Doae,
    rows: &mut dyn RowSource,
    sampling: &SamplingConfig,
    seed: u64,
    index: u64,
    device: &Device,
) -> Result<Tensor<3>> {
    let mut sampling = sampling.clone();
    sampling.random_fps_start = false;
    sampling.queries_per_iter = 1;
    let mut rng = stream_rng(seed, index, streams::INFERENCE);
    let d = draw(rows, &sampling, model.config().tokens, &mut rng)?;
    let uniform = Cloud::from_rows_and_tokens(&[&d.uniform], std::slice::from_ref(&d.uniform_tokens), device);
    let salient = Cloud::from_rows_and_tokens(&[&d.salient], std::slice::from_ref(&d.salient_tokens), device);
    Ok(model.encode(uniform, salient).0)
}
