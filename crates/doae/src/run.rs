//! What `hairtool train` and `hairtool eval` do, as library calls (the CLI files only parse
//! arguments).

use std::path::{Path, PathBuf};

use hairtool_dataset::Split;

use crate::backend::{self, BackendKind};
use crate::checkpoint;
use crate::config::TrainConfig;
use crate::data::{bad_list, Hdf5Source, TupleSource};
use crate::error::{io_err, DoaeError, Result};
use crate::eval::{evaluate, BaselineInputs, EvalOptions, EvalReport, Predictor};
use crate::train::{train, TrainOptions, TrainReport};
use hairtool_dataset::BadTuple;

/// A `hairtool train` invocation.
#[derive(Debug, Clone)]
pub struct TrainRun {
    /// Wall-clock budget in minutes (the run ends after the iteration that passes it).
    pub minutes: Option<f64>,
    /// Dataset folder with `manifest.json`.
    pub data: PathBuf,
    /// Training configuration; `None` with `resume` takes the run's own `config.json`.
    pub config: Option<PathBuf>,
    pub out: PathBuf,
    pub resume: bool,
    pub backend: BackendKind,
    /// Device indices (`--devices 0,1,2,3`); empty: device 0.
    pub devices: Vec<usize>,
    pub progress: bool,
    /// Train without the tuples that fail the check before the first step (else such a
    /// dataset is refused, every bad tuple listed).
    pub skip_bad: bool,
}

/// The tuples of a split, each header checked first (with a progress bar): the bad ones refused
/// unless `skip_bad`, then warned about and left out.
fn open_split(dir: &Path, split: Split, skip_bad: bool, progress: bool) -> Result<(Hdf5Source, Vec<BadTuple>)> {
    let bar = if progress { indicatif::ProgressBar::new(0) } else { indicatif::ProgressBar::hidden() };
    if let Ok(style) = indicatif::ProgressStyle::with_template("checking {msg} tuples [{bar:30}] {pos}/{len}") {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_message(split.name());
    let (source, bad) = Hdf5Source::open(dir, split, &|done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    if !bad.is_empty() && !skip_bad {
        return Err(DoaeError::BadTuples { list: bad_list(&bad), count: bad.len() });
    }
    Ok((source, bad))
}

/// Runs a training from the dataset's train split (validating on its val split).
pub fn run_train(run: &TrainRun) -> Result<TrainReport> {
    let config_path = match (&run.config, run.resume) {
        (Some(p), _) => p.clone(),
        (None, true) => run.out.join(checkpoint::CONFIG_FILE),
        (None, false) => {
            return Err(DoaeError::Config {
                what: "a training configuration is needed (--config FILE) unless resuming".into(),
            })
        }
    };
    let config = TrainConfig::load(&config_path)?;
    let devices = backend::training_devices(run.backend, &run.devices)?;
    let (train_source, mut bad) = open_split(&run.data, Split::Train, run.skip_bad, run.progress)?;
    let (val_source, bad_val) = open_split(&run.data, Split::Val, run.skip_bad, run.progress)?;
    bad.extend(bad_val);
    for b in &bad {
        eprintln!("warning: leaving out {}: {}", b.name, b.reason);
    }
    if train_source.is_empty() {
        return Err(DoaeError::Data {
            what: format!("the manifest lists no train hairstyles, in {}", run.data.join("manifest.json").display()),
        });
    }
    let val: Option<&dyn TupleSource> = if val_source.is_empty() { None } else { Some(&val_source) };
    let options = TrainOptions {
        out: run.out.clone(),
        resume: run.resume,
        devices,
        progress: run.progress,
        stop_after: None,
        time_budget: run.minutes.map(|m| std::time::Duration::from_secs_f64(m * 60.0)),
    };
    let mut report = train(&config, &train_source, val, &options)?;
    report.left_out = bad;
    Ok(report)
}

/// A `hairtool eval` invocation.
#[derive(Debug, Clone)]
pub struct EvalRun {
    /// A run folder (its latest checkpoint) or a checkpoint folder.
    pub checkpoint: PathBuf,
    pub data: PathBuf,
    pub split: Split,
    pub backend: BackendKind,
    pub device: usize,
    pub options: EvalOptions,
    /// Where the JSON and markdown go (default: the checkpoint folder, `eval-<split>.json|md`).
    pub out: Option<PathBuf>,
}

/// Evaluates a checkpoint on a split and writes `eval-<split>.json` and `.md`; returns the
/// report and the two paths.
pub fn run_eval(run: &EvalRun) -> Result<(EvalReport, PathBuf, PathBuf)> {
    let dir = checkpoint::latest_checkpoint(&run.checkpoint)?.ok_or_else(|| DoaeError::Checkpoint {
        what: "has no complete checkpoint".into(),
        path: run.checkpoint.clone(),
    })?;
    let device = backend::devices(run.backend, &[run.device])?.remove(0);
    let loaded = checkpoint::load_checkpoint(&dir, &device)?;
    let source = Hdf5Source::open_all_good(&run.data, run.split)?;
    if source.is_empty() {
        return Err(DoaeError::Data {
            what: format!(
                "the manifest lists no {} hairstyles, in {}",
                run.split.name(),
                run.data.join("manifest.json").display()
            ),
        });
    }
    let train = match run.options.predictor {
        Predictor::NearestTraining => Some(Hdf5Source::open_all_good(&run.data, Split::Train)?),
        _ => None,
    };
    let baselines = BaselineInputs {
        mean_latent: loaded.mean_latent.clone(),
        train: train.as_ref().map(|t| t as &dyn crate::data::TupleSource),
    };
    let report = evaluate(
        &loaded.model,
        &source,
        &loaded.config,
        &run.options,
        &device,
        run.split.name(),
        &dir.display().to_string(),
        &baselines,
    )?;
    let out = run.out.clone().unwrap_or_else(|| dir.clone());
    std::fs::create_dir_all(&out).map_err(io_err("creating the output folder", &out))?;
    let stem = match run.options.predictor {
        Predictor::Model => format!("eval-{}", run.split.name()),
        p => format!("eval-{}-{}", run.split.name(), p.name()),
    };
    let json = out.join(format!("{stem}.json"));
    let md = out.join(format!("{stem}.md"));
    let text = serde_json::to_string_pretty(&report).map_err(|e| DoaeError::Data { what: e.to_string() })?;
    std::fs::write(&json, text).map_err(io_err("writing the evaluation", &json))?;
    std::fs::write(&md, report.to_markdown()).map_err(io_err("writing the evaluation", &md))?;
    Ok((report, json, md))
}

/// The dataset split of a name (`train`, `val`, `test`).
pub fn parse_split(s: &str) -> std::result::Result<Split, String> {
    match s.to_ascii_lowercase().as_str() {
        "train" => Ok(Split::Train),
        "val" | "validation" => Ok(Split::Val),
        "test" => Ok(Split::Test),
        other => Err(format!("unknown split `{other}` (train, val or test)")),
    }
}

/// Whether `path` holds a run or checkpoint (for CLI messages).
pub fn has_checkpoint(path: &Path) -> bool {
    checkpoint::latest_checkpoint(path).ok().flatten().is_some()
}
