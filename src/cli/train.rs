//! `hairtool train`: train the DOAE on a synthesised dataset.

use std::path::PathBuf;

use hairtool_dataset::BadTuple;
use hairtool_doae::backend::DeviceList;
use hairtool_doae::loss::LossValues;
use hairtool_doae::run::{run_train, TrainRun};
use hairtool_doae::train::TrainReport;
use hairtool_doae::BackendKind;
use tracing::{info, warn};

/// Train the DOAE on the train split of a dataset (`DIR/manifest.json`), validating on its
/// val split. Writes RUN/config.json, RUN/metrics.jsonl, RUN/loss.png and crash-safe
/// full-precision checkpoints RUN/ckpt-*; the final one holds the training set's mean latent.
#[derive(Debug, Clone, clap::Args)]
pub struct TrainCommand {
    /// Dataset folder with manifest.json (the output of `hairtool synth`).
    #[arg(long)]
    pub data: PathBuf,
    /// Training configuration (TOML or JSON), e.g. configs/train-tiny.toml. Optional with
    /// --resume (the run's config.json is used).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Run folder, e.g. checkpoints/RUN.
    #[arg(long)]
    pub out: PathBuf,
    /// Continue the run in --out from its last checkpoint (weights, optimiser, sampler).
    #[arg(long)]
    pub resume: bool,
    /// flex (CPU, default), wgpu, cuda, tch (LibTorch on CUDA) or tch-cpu (LibTorch on the
    /// CPU); all but flex need a build with --features wgpu|cuda|tch.
    #[arg(long, default_value = "flex")]
    pub backend: BackendKind,
    /// GPUs to train on, data-parallel: `0,1,2,3` (or `0-3`). The batch is split over them.
    #[arg(long, default_value = "0")]
    pub devices: DeviceList,
    /// Wall-clock budget in minutes: the run ends after the first iteration past it, with the
    /// final checkpoint (mean latent included), as if `iterations` were reached.
    #[arg(long)]
    pub minutes: Option<f64>,
    /// Train without the tuples that fail the check before the first step (a dataset with
    /// bad tuples is refused otherwise). Tuples that fail to read later are always skipped
    /// with a warning and counted.
    #[arg(long)]
    pub skip_bad: bool,
    /// Print the run's summary as one JSON object on stdout (see [`TrainSummary`]) instead of
    /// text.
    #[arg(long)]
    pub json: bool,
}

/// What `hairtool train --json` prints: the figures of this call's [`TrainReport`].
#[derive(Debug, Clone, serde::Serialize)]
pub struct TrainSummary {
    /// The run folder.
    pub run: PathBuf,
    /// Completed iterations (of the run, resumed ones included).
    pub iterations: usize,
    /// Whether the run reached its configured iteration count (its last checkpoint then holds
    /// the mean latent).
    pub finished: bool,
    /// The losses of the last training step and of the last validation.
    pub last_train: Option<LossValues>,
    pub last_val: Option<LossValues>,
    /// The newest checkpoint folder.
    pub checkpoint: Option<PathBuf>,
    /// Tuples left out before the first step (`--skip-bad`).
    pub left_out: Vec<BadTuple>,
    /// Tuples that failed to read during the run and were skipped.
    pub skipped: Vec<SkippedTuple>,
    /// Draws that went to other hairstyles because of them.
    pub skipped_draws: usize,
    /// Seconds the steps waited for their batches, in all.
    pub data_wait_s: f64,
}

/// A tuple skipped during training, and why.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SkippedTuple {
    pub name: String,
    pub reason: String,
}

impl From<&TrainReport> for TrainSummary {
    fn from(r: &TrainReport) -> Self {
        TrainSummary {
            run: r.run.clone(),
            iterations: r.iterations,
            finished: r.finished,
            last_train: r.last_train,
            last_val: r.last_val,
            checkpoint: r.checkpoint.clone(),
            left_out: r.left_out.clone(),
            skipped: r
                .skipped
                .iter()
                .map(|(name, reason)| SkippedTuple { name: name.clone(), reason: reason.clone() })
                .collect(),
            skipped_draws: r.skipped_draws,
            data_wait_s: r.data_wait_s,
        }
    }
}

impl TrainCommand {
    pub fn run(&self) -> anyhow::Result<()> {
        let run = TrainRun {
            data: self.data.clone(),
            config: self.config.clone(),
            out: self.out.clone(),
            resume: self.resume,
            minutes: self.minutes,
            backend: self.backend,
            devices: self.devices.0.clone(),
            progress: !super::log::quiet(),
            skip_bad: self.skip_bad,
        };
        let report = run_train(&run).map_err(|e| match e {
            hairtool_doae::DoaeError::BadTuples { .. } => anyhow::anyhow!(
                "{e}\ncheck them with `hairtool manifest --check {}`; rerun `hairtool synth` with the same inputs \
                 and --out to make them again (it remakes tuples of older layouts), or pass --skip-bad to train \
                 without them",
                self.data.display()
            ),
            e => anyhow::Error::new(e),
        });
        let report = report?;
        if !report.left_out.is_empty() {
            warn!("left out before the first step: {} bad tuples (--skip-bad)", report.left_out.len());
        }
        if !report.skipped.is_empty() {
            warn!(
                "skipped during the run: {} tuples that failed to read ({} draws went to other hairstyles):",
                report.skipped.len(),
                report.skipped_draws
            );
            for (name, reason) in &report.skipped {
                warn!("  {name}: {reason}");
            }
        }
        if self.json {
            println!("{}", serde_json::to_string_pretty(&TrainSummary::from(&report))?);
            return Ok(());
        }
        if let Some(l) = report.last_train {
            println!(
                "iteration {}: loss {:.4e} (sdf {:.3e}, orientation {:.3e}, class {:.3e}, kl {:.3e})",
                report.iterations, l.total, l.sdf, l.orientation, l.class, l.kl
            );
        }
        if let Some(v) = report.last_val {
            println!("validation: loss {:.4e}", v.total);
        }
        if let Some(c) = &report.checkpoint {
            println!("checkpoint: {}", c.display());
        }
        info!("data wait: {:.2} s in all", report.data_wait_s);
        Ok(())
    }
}
