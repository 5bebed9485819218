//! The model half of reconstruction: a trained DOAE with its training set's mean latent,
//! decoding the field at Ω, and encoding strands again (the refinement, and interpolation).

use std::path::{Path, PathBuf};
use std::time::Instant;

use glam::Vec3;
use hairtool_dataset::TupleRows;
use hairtool_doae::burn::tensor::{Device, Tensor};
use hairtool_doae::checkpoint::{latest_checkpoint, load_checkpoint};
use hairtool_doae::{encode_tuple, Doae, DoaeError, TrainConfig};
use hairtool_geometry::grid::GridSpec;
use hairtool_infer::Field;
use hairtool_strands::hairstyle::Hairstyle;
use hairtool_synth::pipeline::{synthesize, Shared};
use hairtool_synth::SynthConfig;

use crate::error::{ReconstructError, Result};

/// A trained model ready for reconstruction.
#[derive(Debug, Clone)]
pub struct TrainedModel {
    /// The network, on the device it was loaded on.
    pub model: Doae,
    /// Its training configuration (the sampling the encoder saw).
    pub train: TrainConfig,
    /// The training set's mean latent `[1, 2T, latent]`: where the optimisation starts.
    pub mean_latent: Tensor<3>,
    /// The checkpoint folder, when loaded from one.
    pub checkpoint: Option<PathBuf>,
}

impl TrainedModel {
    /// An untrained model of `config` on `device` with a zero mean latent (examples, tests).
    pub fn untrained(config: hairtool_doae::DoaeConfig, device: &Device, seed: u64) -> Self {
        let mean_latent = Tensor::zeros([1, config.latent_tokens(), config.latent_channels], device);
        Self {
            model: config.init_seeded(device, seed),
            train: TrainConfig::new(config, 1, 1, seed),
            mean_latent,
            checkpoint: None,
        }
    }

    /// The latest complete checkpoint of a run folder (or a checkpoint folder itself), on
    /// `device`. It must hold the mean latent (a run's final checkpoint does).
    pub fn load(checkpoint: &Path, device: &Device) -> Result<Self> {
        let dir = latest_checkpoint(checkpoint)?.ok_or_else(|| {
            ReconstructError::Model(DoaeError::Checkpoint {
                what: "has no complete checkpoint".into(),
                path: checkpoint.to_path_buf(),
            })
        })?;
        let loaded = load_checkpoint(&dir, device)?;
        let Some(mean_latent) = loaded.mean_latent else {
            return Err(ReconstructError::BadFile {
                what: "the checkpoint has no mean latent (it is saved with a run's final checkpoint)".into(),
                path: dir,
            });
        };
        Ok(Self { model: loaded.model, train: loaded.config, mean_latent, checkpoint: Some(loaded.dir) })
    }
}

/// Decodes the field on `spec` at `nodes` with latent `z` (`model` and `z` on one plain
/// device); returns it and the seconds taken.
pub fn decode_field(model: &Doae, z: Tensor<3>, spec: GridSpec, nodes: Vec<u32>, chunk: usize) -> (Field, f64) {
    let t = Instant::now();
    let points: Vec<[f32; 3]> = nodes
        .iter()
        .map(|&n| {
            let [i, j, k] = spec.unindex(n as usize);
            spec.node_position(i, j, k).to_array()
        })
        .collect();
    let decoded = model.decode_chunked(z, &points, chunk.max(1));
    let samples = nodes
        .iter()
        .enumerate()
        .map(|(s, &n)| (n, Vec3::from_array(decoded.orientation[s]), decoded.is_hair(s)))
        .collect();
    (Field::new(spec, samples), t.elapsed().as_secs_f64())
}

/// The latent mean `[1, 2T, latent]` of `hair` (bust frame): synth steps 2–6 (densify, hair
/// mesh, union with the bust, salient strands, uniform cloud; no ground truth needed), then
/// the encoder with the training run's sampling.
pub fn encode_strands(
    model: &Doae,
    train: &TrainConfig,
    hair: &Hairstyle,
    shared: &Shared,
    synth: &SynthConfig,
    name: &str,
    device: &Device,
) -> Result<Tensor<3>> {
    let tuple = synthesize(hair.clone(), name, name, shared, synth, &|_| {})?;
    let mut rows = TupleRows::new(&tuple).map_err(ReconstructError::EncoderInput)?;
    Ok(encode_tuple(model, &mut rows, &train.sampling, train.seed, 0, device)?)
}
