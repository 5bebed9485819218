//! `hairtool collection`: a procedural collection of mixed hairstyles, the built-in dataset.

use std::path::PathBuf;

use anyhow::Context;
use hairtool_geometry::bust::{is_scalp, sample_roots};
use hairtool_procedural::{generate, GenerateParams, Style};
use hairtool_strands::formats::{write_strands, WriteOptions};
use indicatif::ProgressStyle;
use rand::{Rng, SeedableRng};

use hairtool_geometry::bust_file::load_bust;
use hairtool_procedural::collider_for;

/// Grow a collection of procedural hairstyles of mixed styles (cycling through every style,
/// each with its own seed, strand count jitter and length scale) into a folder of .data files,
/// named STYLE_INDEX.data. The built-in dataset of `demo`.
#[derive(Debug, Clone, clap::Args)]
pub struct CollectionCommand {
    /// Number of hairstyles.
    #[arg(long, default_value_t = 80)]
    pub count: usize,
    /// Strands per hairstyle (±20 % per hairstyle).
    #[arg(long, default_value_t = 3000)]
    pub strands: usize,
    /// Points per strand.
    #[arg(long, default_value_t = 64)]
    pub points_per_strand: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Bust mesh (default: the procedural bust).
    #[arg(long)]
    pub bust: Option<PathBuf>,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
}

impl CollectionCommand {
    pub fn run(&self) -> anyhow::Result<()> {
        std::fs::create_dir_all(&self.out).with_context(|| format!("creating {}", self.out.display()))?;
        let bust = load_bust(self.bust.as_deref())?;
        let collider = collider_for(&bust, self.bust.is_none())?;
        let bar = super::log::progress_bar(self.count as u64).with_style(
            ProgressStyle::with_template("{spinner} collection [{bar:30}] {pos}/{len} {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(self.seed);
        for i in 0..self.count {
            let style = Style::ALL[i % Style::ALL.len()];
            let seed = self.seed.wrapping_mul(1_000_003).wrapping_add(i as u64);
            let strands = ((self.strands as f32) * rng.random_range(0.8..1.2)) as usize;
            let params = GenerateParams {
                style,
                points_per_strand: self.points_per_strand,
                seed,
                length_scale: rng.random_range(0.75..1.15),
            };
            let roots = sample_roots(&bust, strands.max(1), seed, is_scalp);
            let hair = generate(&params, &roots, collider.as_ref());
            let path = self.out.join(format!("{}_{i:04}.data", style.name()));
            bar.set_message(path.display().to_string());
            write_strands(&path, &hair, &WriteOptions::default())?;
            bar.inc(1);
        }
        bar.finish_and_clear();
        println!("{}: {} hairstyles", self.out.display(), self.count);
        Ok(())
    }
}
