//! Crash-safe checkpoints of a run.
//!
//! A run folder holds:
//!
//! ```text
//! RUN/config.json          the exact training configuration (model inline)
//! RUN/metrics.jsonl        one JSON object per line (train and val losses)
//! RUN/loss.png             the loss curves
//! RUN/latest               the name of the newest complete checkpoint ("ckpt-00001000")
//! RUN/ckpt-00001000/       model.bpk       weights, f32 (burnpack, full precision)
//!                          optimizer.bpk   Adam's moments and step counts, f32
//!                          state.json      iteration, seed, sampler position, metrics lines
//!                          config.json     the configuration again, so the folder travels alone
//!                          mean_latent.bpk the training set's mean latent [2T, latent] (final only)
//! ```
//!
//! Writing never leaves a corrupt checkpoint: everything goes to `RUN/.tmp-ckpt-…`, every
//! file and the folder are fsynced, the folder is renamed to `ckpt-…` (atomic), `latest` is
//! replaced atomically (temp file, fsync, rename), and only then are older checkpoints
//! removed. A kill at any point leaves `latest` naming a complete checkpoint (or none yet);
//! leftover `.tmp-*` folders are removed by the next run.

use std::fs::File;
use std::path::{Path, PathBuf};

use burn::module::{Module, Param};
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use crate::config::TrainConfig;
use crate::error::{io_err, DoaeError, Result};
use crate::model::Doae;

/// File names inside a checkpoint folder.
pub const MODEL_FILE: &str = "model.bpk";
pub const OPTIMIZER_FILE: &str = "optimizer.bpk";
pub const STATE_FILE: &str = "state.json";
pub const CONFIG_FILE: &str = "config.json";
pub const MEAN_LATENT_FILE: &str = "mean_latent.bpk";
/// The run folder's pointer to the newest complete checkpoint.
pub const LATEST_FILE: &str = "latest";

/// Where training stands: everything besides weights and optimiser moments that resuming needs.
/// The draws and the KL noise are stateless functions of `(seed, iteration)` (see
/// [`crate::sampling::stream_rng`]), so the iteration *is* the RNG/sampler state; the epoch
/// and cursor are recorded for people reading the file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainState {
    /// Completed iterations.
    pub iteration: usize,
    pub seed: u64,
    /// Epoch and position in it of the next hairstyle to draw.
    pub sampler_epoch: u64,
    pub sampler_cursor: usize,
    /// Lines of `metrics.jsonl` that belong to this checkpoint (a resumed run truncates the
    /// file to them).
    pub metrics_lines: usize,
    /// Whether the run finished (the checkpoint then has the mean latent).
    pub finished: bool,
    pub hairtool_version: String,
}

/// A model wrapper for saving one tensor (the mean latent) as burnpack.
#[derive(Module, Debug)]
struct LatentRecord {
    z: Param<Tensor<3>>,
}

/// fsyncs a file or folder.
fn sync_path(path: &Path) -> Result<()> {
    File::open(path).and_then(|f| f.sync_all()).map_err(io_err("syncing", path))
}

fn record_err<'a>(action: &'static str, path: &'a Path) -> impl FnOnce(burn::store::RecordError) -> DoaeError + 'a {
    move |e| DoaeError::Record { action, message: e.to_string(), path: path.to_path_buf() }
}

/// The contents of one checkpoint to write.
pub struct CheckpointData<'a> {
    pub model: &'a Doae,
    pub optimizer: &'a burn::optim::ModuleOptimizer,
    pub state: &'a TrainState,
    pub config: &'a TrainConfig,
    pub mean_latent: Option<&'a Tensor<3>>,
}

/// The folder name of the checkpoint after `iteration` iterations.
pub fn checkpoint_name(iteration: usize) -> String {
    format!("ckpt-{iteration:08}")
}

/// Writes a checkpoint atomically (see the module docs) and returns its folder.
pub fn save_checkpoint(run: &Path, data: CheckpointData<'_>) -> Result<PathBuf> {
    let name = checkpoint_name(data.state.iteration);
    let tmp = run.join(format!(".tmp-{name}"));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(io_err("removing a stale temporary checkpoint", &tmp))?;
    }
    std::fs::create_dir_all(&tmp).map_err(io_err("creating the checkpoint folder", &tmp))?;
    let model_path = tmp.join(MODEL_FILE);
    data.model.clone().save_file(&model_path).map_err(record_err("saving the model", &model_path))?;
    let optim_path = tmp.join(OPTIMIZER_FILE);
    data.optimizer.save(&optim_path).map_err(record_err("saving the optimiser", &optim_path))?;
    if let Some(z) = data.mean_latent {
        let path = tmp.join(MEAN_LATENT_FILE);
        LatentRecord { z: Param::from_tensor(z.clone().inner()) }
            .save_file(&path)
            .map_err(record_err("saving the mean latent", &path))?;
    }
    data.config.save_json(&tmp.join(CONFIG_FILE))?;
    let state_path = tmp.join(STATE_FILE);
    let text = serde_json::to_string_pretty(data.state).map_err(|e| DoaeError::Checkpoint {
        what: format!("state not serialisable: {e}"),
        path: state_path.clone(),
    })?;
    std::fs::write(&state_path, text).map_err(io_err("writing the training state", &state_path))?;
    for entry in std::fs::read_dir(&tmp).map_err(io_err("listing the checkpoint folder", &tmp))? {
        let entry = entry.map_err(io_err("listing the checkpoint folder", &tmp))?;
        sync_path(&entry.path())?;
    }
    sync_path(&tmp)?;
    let dest = run.join(&name);
    if dest.exists() {
        std::fs::remove_dir_all(&dest).map_err(io_err("replacing a checkpoint", &dest))?;
    }
    std::fs::rename(&tmp, &dest).map_err(io_err("renaming the checkpoint folder", &dest))?;
    sync_path(run)?;
    let latest_tmp = run.join(format!(".tmp-{LATEST_FILE}"));
    std::fs::write(&latest_tmp, &name)
        .and_then(|()| File::open(&latest_tmp)?.sync_all())
        .and_then(|()| std::fs::rename(&latest_tmp, run.join(LATEST_FILE)))
        .map_err(io_err("updating the latest-checkpoint pointer", run.join(LATEST_FILE)))?;
    sync_path(run)?;
    // Only now is the previous checkpoint redundant.
    for old in list_checkpoints(run)? {
        if old.file_name().is_some_and(|n| n != name.as_str()) {
            std::fs::remove_dir_all(&old).map_err(io_err("removing an old checkpoint", &old))?;
        }
    }
    Ok(dest)
}

/// Complete checkpoint folders of a run (`ckpt-*`), oldest first.
fn list_checkpoints(run: &Path) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    if !run.exists() {
        return Ok(out);
    }
    for entry in std::fs::read_dir(run).map_err(io_err("listing the run folder", run))? {
        let entry = entry.map_err(io_err("listing the run folder", run))?;
        let name = entry.file_name();
        if name.to_string_lossy().starts_with("ckpt-") && entry.path().join(STATE_FILE).exists() {
            out.push(entry.path());
        }
    }
    out.sort();
    Ok(out)
}

/// Removes `.tmp-*` leftovers of a killed run.
pub fn remove_temporaries(run: &Path) -> Result<()> {
    if !run.exists() {
        return Ok(());
    }
    for entry in std::fs::read_dir(run).map_err(io_err("listing the run folder", run))? {
        let entry = entry.map_err(io_err("listing the run folder", run))?;
        if entry.file_name().to_string_lossy().starts_with(".tmp-") {
            let p = entry.path();
            if p.is_dir() {
                std::fs::remove_dir_all(&p).map_err(io_err("removing a temporary checkpoint", &p))?;
            } else {
                std::fs::remove_file(&p).map_err(io_err("removing a temporary file", &p))?;
            }
        }
    }
    Ok(())
}

/// The newest complete checkpoint folder of a run, if any. `path` may also be a checkpoint
/// folder itself.
pub fn latest_checkpoint(path: &Path) -> Result<Option<PathBuf>> {
    if path.join(STATE_FILE).exists() {
        return Ok(Some(path.to_path_buf()));
    }
    let latest = path.join(LATEST_FILE);
    if latest.exists() {
        let name =
            std::fs::read_to_string(&latest).map_err(io_err("reading the latest-checkpoint pointer", &latest))?;
        let dir = path.join(name.trim());
        if dir.join(STATE_FILE).exists() {
            return Ok(Some(dir));
        }
    }
    Ok(list_checkpoints(path)?.pop())
}

/// A checkpoint read back.
pub struct LoadedCheckpoint {
    pub dir: PathBuf,
    pub config: TrainConfig,
    pub state: TrainState,
    pub model: Doae,
    pub mean_latent: Option<Tensor<3>>,
}

/// Reads the configuration and the state of a checkpoint folder.
pub fn read_state(dir: &Path) -> Result<(TrainConfig, TrainState)> {
    let state_path = dir.join(STATE_FILE);
    let text = std::fs::read_to_string(&state_path).map_err(io_err("reading the training state", &state_path))?;
    let state: TrainState = serde_json::from_str(&text).map_err(|e| DoaeError::Checkpoint {
        what: format!("state.json is invalid ({e})"),
        path: state_path.clone(),
    })?;
    let config = TrainConfig::load(&dir.join(CONFIG_FILE))?;
    Ok((config, state))
}

/// Loads a checkpoint folder's model (and mean latent) onto `device`.
pub fn load_checkpoint(dir: &Path, device: &Device) -> Result<LoadedCheckpoint> {
    let (config, state) = read_state(dir)?;
    let model_path = dir.join(MODEL_FILE);
    let model = config
        .model()?
        .init(device)
        .try_load_file(&model_path)
        .map_err(record_err("loading the model", &model_path))?;
    let latent_path = dir.join(MEAN_LATENT_FILE);
    let mean_latent = if latent_path.exists() {
        let m = config.model()?;
        let empty =
            LatentRecord { z: Param::from_tensor(Tensor::zeros([1, m.latent_tokens(), m.latent_channels], device)) };
        let loaded = empty.try_load_file(&latent_path).map_err(record_err("loading the mean latent", &latent_path))?;
        Some(loaded.z.val())
    } else {
        None
    };
    Ok(LoadedCheckpoint { dir: dir.to_path_buf(), config, state, model, mean_latent })
}

/// Loads the optimiser state of a checkpoint folder into `optimizer`.
pub fn load_optimizer(dir: &Path, optimizer: burn::optim::ModuleOptimizer) -> Result<burn::optim::ModuleOptimizer> {
    let path = dir.join(OPTIMIZER_FILE);
    optimizer.load(&path).map_err(record_err("loading the optimiser", &path))
}

/// A mean latent code from CPU values, `[1, rows, channels]`.
pub fn latent_tensor(values: Vec<f32>, rows: usize, channels: usize, device: &Device) -> Tensor<3> {
    Tensor::from_data(TensorData::new(values, [1, rows, channels]), device)
}
