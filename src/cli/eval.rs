//! `hairtool eval`: the paper's Table 1 on held-out hairstyles.

use std::path::PathBuf;

use hairtool_dataset::Split;
use hairtool_doae::run::{parse_split, run_eval, EvalRun};
use hairtool_doae::{EvalOptions, EvalPoints, Predictor};
use tracing::info;

use super::BackendArgs;

/// Field accuracy of a trained DOAE (paper Table 1): orientation MSE, mean and median angular
/// error (degrees) at the held-out hair points of every hairstyle of a split, as mean ± std
/// over hairstyles, for curly (tags.curl == "curly"), straight (straight and wavy) and in
/// total. Writes eval-<split>.json and eval-<split>.md next to the checkpoint (or to --out).
#[derive(Debug, Clone, clap::Args)]
pub struct EvalCommand {
    /// A run folder (its latest checkpoint) or one checkpoint folder.
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// Dataset folder with manifest.json.
    #[arg(long)]
    pub data: PathBuf,
    /// Split to evaluate: test, val or train.
    #[arg(long, value_parser = parse_split, default_value = "test")]
    pub split: Split,
    /// Points scored: hair-queries (supervision queries of class 1, default) or uniform-hair
    /// (hair rows of the uniform cloud).
    #[arg(long, value_enum, default_value = "hair-queries")]
    pub points: PointsArg,
    /// At most this many points per hairstyle (0: all).
    #[arg(long, default_value_t = 100_000)]
    pub max_points: usize,
    /// Queries decoded at once.
    #[arg(long, default_value_t = 16_384)]
    pub chunk: usize,
    /// Seed of the encoder draw and of the point subset.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[command(flatten)]
    pub backend: BackendArgs,
    /// What predicts the field: the model, or a baseline — mean-latent (the decoder of the
    /// training set's mean latent code) or nearest-training (the ground-truth field of the
    /// training hairstyle whose hair occupancy overlaps most). Baselines write
    /// eval-<split>-<predictor>.json|md.
    #[arg(long, value_enum, default_value = "model")]
    pub predictor: PredictorArg,
    /// Output folder (default: the checkpoint folder).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the report as one JSON object on stdout (the eval-<split>.json written) instead of
    /// its Markdown table.
    #[arg(long)]
    pub json: bool,
}

/// What `hairtool eval` scores.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum PredictorArg {
    Model,
    MeanLatent,
    NearestTraining,
}

/// Which points `hairtool eval` scores.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum PointsArg {
    HairQueries,
    UniformHair,
}

impl EvalCommand {
    pub fn run(&self) -> anyhow::Result<()> {
        let run = EvalRun {
            checkpoint: self.checkpoint.clone(),
            data: self.data.clone(),
            split: self.split,
            backend: self.backend.backend,
            device: self.backend.index()?,
            options: EvalOptions {
                points: match self.points {
                    PointsArg::HairQueries => EvalPoints::HairQueries,
                    PointsArg::UniformHair => EvalPoints::UniformHair,
                },
                max_points: self.max_points,
                chunk: self.chunk,
                seed: self.seed,
                predictor: match self.predictor {
                    PredictorArg::Model => Predictor::Model,
                    PredictorArg::MeanLatent => Predictor::MeanLatent,
                    PredictorArg::NearestTraining => Predictor::NearestTraining,
                },
            },
            out: self.out.clone(),
        };
        let (report, json, md) = run_eval(&run)?;
        if self.json {
            println!("{}", serde_json::to_string_pretty(&report)?);
            info!("written: {} and {}", json.display(), md.display());
        } else {
            print!("{}", report.to_markdown());
            println!("\nwritten: {} and {}", json.display(), md.display());
        }
        Ok(())
    }
}
