//! `hairtool export`: a checkpoint's weights for other frameworks.

use std::path::PathBuf;

use hairtool_doae::export::{export_safetensors, ExportOptions, NAMES};

/// Write the model weights of a checkpoint as a safetensors file for PyTorch: f32 tensors named
/// as the `state_dict` of shared/peers/doae_peer.py (proj_u.weight, blocks' attn.in_proj_weight,
/// heads.0..2, ...), the model configuration as JSON in the file's metadata (`model_config`).
/// Load with `model.load_state_dict(safetensors.torch.load_file(OUT))`; the mapping and what
/// does not map are in docs/pytorch.md.
#[derive(Debug, Clone, clap::Args)]
#[command(group(clap::ArgGroup::new("format").required(true).args(["safetensors"])))]
pub struct ExportCommand {
    /// Write safetensors (the one format for now).
    #[arg(long)]
    pub safetensors: bool,
    /// A run folder (its latest checkpoint) or one checkpoint folder (ckpt-*).
    pub checkpoint: PathBuf,
    /// The file to write (replaced atomically).
    pub out: PathBuf,
    /// Also write the training set's mean latent code as `mean_latent` [1, 2T, latent] (a
    /// finished run's last checkpoint has it; not a peer tensor: pop it before
    /// load_state_dict).
    #[arg(long)]
    pub mean_latent: bool,
    /// Print the listing as JSON (every tensor's name, shape, dtype, source parameters and
    /// value sums; the metadata) instead of a summary.
    #[arg(long)]
    pub json: bool,
}

impl ExportCommand {
    pub fn run(&self) -> anyhow::Result<()> {
        let report = export_safetensors(&self.checkpoint, &self.out, ExportOptions { mean_latent: self.mean_latent })?;
        if self.json {
            println!("{}", serde_json::to_string_pretty(&report)?);
        } else {
            println!(
                "wrote {}: {} tensors, {} parameters ({:.1} MB), names {NAMES}, from {} (iteration {})",
                report.out.display(),
                report.tensors.len(),
                report.parameters,
                report.bytes as f64 / 1e6,
                report.checkpoint.display(),
                report.iteration
            );
        }
        Ok(())
    }
}
