//! `hairtool train`: train the DOAE on a synthesised dataset.

use std::path::PathBuf;

use anyhow::Context;
use hairtool_doae::backend::DeviceList;
use hairtool_doae::run::{run_train, TrainRun};
use hairtool_doae::BackendKind;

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
    /// flex (CPU, default), wgpu or cuda (the GPU ones need a build with --features wgpu|cuda).
    #[arg(long, default_value = "flex")]
    pub backend: BackendKind,
    /// GPUs to train on, data-parallel: `0,1,2,3` (or `0-3`). The batch is split over them.
    #[arg(long, default_value = "0")]
    pub devices: DeviceList,
    /// Wall-clock budget in minutes: the run ends after the first iteration past it, with the
    /// final checkpoint (mean latent included), as if `iterations` were reached.
    #[arg(long)]
    pub minutes: Option<f64>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Train without the tuples that fail the check before the first step (a dataset with
    /// bad tuples is refused otherwise). Tuples that fail to read later are always skipped
    /// with a warning and counted.
    #[arg(long)]
    pub skip_bad: bool,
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
            progress: !self.quiet,
            skip_bad: self.skip_bad,
        };
        let report = run_train(&run).map_err(|e| match e {
            hairtool_doae::DoaeError::BadTuples { .. } => anyhow::anyhow!(
                "{e}\ncheck them with `hairtool manifest --check {}`; pass --skip-bad to train without them",
                self.data.display()
            ),
            e => anyhow::Error::new(e),
        });
        let report = report.with_context(|| format!("training into {}", self.out.display()))?;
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
        if !report.left_out.is_empty() {
            println!("left out before the first step: {} bad tuples (--skip-bad)", report.left_out.len());
        }
        if !report.skipped.is_empty() {
            println!(
                "skipped during the run: {} tuples that failed to read ({} draws went to other hairstyles):",
                report.skipped.len(),
                report.skipped_draws
            );
            for (name, reason) in &report.skipped {
                println!("  {name}: {reason}");
            }
        }
        println!("data wait: {:.2} s in all", report.data_wait_s);
        Ok(())
    }
}
