//! `hairtool interpolate`: two hairstyles encoded, their latent codes blended, strands
//! extracted per step.

use std::path::PathBuf;

use anyhow::{bail, Context};
use hairtool_geometry::bust_file::load_bust;
use hairtool_reconstruct::interpolate::{filmstrip, interpolate};
use hairtool_reconstruct::{InferConfig, TrainedModel};
use hairtool_render::png::save_rgb_png;
use hairtool_strands::frames::{FramePreset, FrameSpec};
use hairtool_strands::{read_strands, write_strands, ReadOptions, WriteOptions};
use hairtool_synth::pipeline::clean;
use indicatif::ProgressStyle;

use super::BackendArgs;

/// Encode hairstyles A and B (synth steps 2–6, then the encoder), blend their latent codes
/// linearly in K steps, decode each blend's field around the two hairstyles and extract its
/// strands. Ω is the two hair volumes dilated by 2 cm, outside the bust. Writes step_00.data …
/// step_K.data and interpolation.png (front views, A → B).
#[derive(Debug, Clone, clap::Args)]
pub struct InterpolateCommand {
    /// First hairstyle (any strand format).
    pub a: PathBuf,
    /// Second hairstyle.
    pub b: PathBuf,
    /// Blends between A and B, A and B included (at least 2).
    #[arg(long, default_value_t = 5)]
    pub steps: usize,
    /// A training run folder (its final checkpoint).
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Frame of both inputs: usc, difflocks, ct2hair, mm, cm.
    #[arg(long, default_value = "usc")]
    pub frame: FramePreset,
    /// Template bust (default: the procedural bust).
    #[arg(long)]
    pub bust: Option<PathBuf>,
    /// Settings (TOML, as for `infer`: field_cell_mm, extract, synth …).
    #[arg(long)]
    pub config: Option<PathBuf>,
    #[command(flatten)]
    pub backend: BackendArgs,
}

impl InterpolateCommand {
    pub fn run(&self) -> anyhow::Result<()> {
        if self.steps < 2 {
            bail!("--steps must be at least 2 (A and B)");
        }
        let cfg = match &self.config {
            Some(p) => InferConfig::load(p)?,
            None => InferConfig::default(),
        };
        std::fs::create_dir_all(&self.out).with_context(|| format!("creating {}", self.out.display()))?;
        let bust = load_bust(self.bust.as_deref())?;
        let device = self.backend.device()?;
        let trained = TrainedModel::load(&self.checkpoint, &device).context("loading the model of --checkpoint")?;
        let frame = FrameSpec::preset(self.frame);
        let mut hairs = Vec::new();
        for path in [&self.a, &self.b] {
            let (mut hair, _) = read_strands(path, &ReadOptions::default())?;
            frame.apply(&mut hair).with_context(|| format!("moving {} into the bust frame", path.display()))?;
            clean(&mut hair);
            if hair.is_empty() {
                bail!("no usable strands, in {}", path.display());
            }
            let name = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
            hairs.push((hair, name));
        }
        let bar = super::log::progress_bar(self.steps as u64);
        if let Ok(s) = ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {msg}") {
            bar.set_style(s.progress_chars("=> "));
        }
        bar.set_prefix("interpolate");
        let pair = [(&hairs[0].0, hairs[0].1.as_str()), (&hairs[1].0, hairs[1].1.as_str())];
        let blends = interpolate(&trained, &device, &bust, pair, self.steps, &cfg, &mut |t, h| {
            bar.set_message(format!("t = {t:.2}: {} strands", h.num_strands()));
            bar.inc(1);
        })?;
        bar.finish();
        for (k, hair) in blends.iter().enumerate() {
            let path = self.out.join(format!("step_{k:02}.data"));
            write_strands(&path, hair, &WriteOptions::default())?;
        }
        let path = self.out.join("interpolation.png");
        save_rgb_png(&path, &filmstrip(&blends, &bust, 320)?)?;
        println!("written: {} steps and {}", self.steps, path.display());
        Ok(())
    }
}
