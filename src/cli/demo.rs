//! `hairtool demo`: the built-in default pipeline, no download needed.

use std::path::PathBuf;

use anyhow::Context;
use hairtool_geometry::bust::{bust_sdf, is_scalp, sample_roots};
use hairtool_geometry::mesh_io::write_mesh;
use hairtool_procedural::{generate, AnalyticCollider, GenerateParams, Style};
use hairtool_render::png::save_rgb_png;
use hairtool_render::{render_gallery, Gallery, RenderStyle};
use hairtool_strands::formats::{write_strands, WriteOptions};
use hairtool_strands::tags::style_tags;
use indicatif::{ProgressBar, ProgressStyle};

use super::bust::load_bust;

/// Run the built-in default on the procedural bust: grow every procedural style, write each
/// hairstyle (.data and .usda) and a front/side/back picture of it, and the bust mesh.
#[derive(Debug, Clone, clap::Args)]
pub struct DemoCommand {
    /// Output folder.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Strands per hairstyle.
    #[arg(long, default_value_t = 4000)]
    pub strands: usize,
    /// Random seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

impl DemoCommand {
    pub fn run(&self) -> anyhow::Result<()> {
        std::fs::create_dir_all(&self.out).with_context(|| format!("creating {}", self.out.display()))?;
        let bust = load_bust(None)?;
        write_mesh(&self.out.join("bust.obj"), &bust)?;
        let roots = sample_roots(&bust, self.strands, self.seed, is_scalp);
        let collider = AnalyticCollider(bust_sdf);
        let bar = ProgressBar::new(Style::ALL.len() as u64).with_style(
            ProgressStyle::with_template("{spinner} demo [{bar:30}] {pos}/{len} {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        let mut lines = Vec::new();
        for style in Style::ALL {
            bar.set_message(style.name());
            let hair = generate(&GenerateParams::new(style, self.seed), &roots, &collider);
            let stem = self.out.join(style.name());
            write_strands(&stem.with_extension("data"), &hair, &WriteOptions::default())?;
            write_strands(&stem.with_extension("usda"), &hair, &WriteOptions::default())?;
            let img = render_gallery(Some(&hair), Some(&bust), &Gallery::default(), &RenderStyle::default())?;
            save_rgb_png(&stem.with_extension("png"), &img)?;
            let tags = style_tags(&hair).map_or_else(
                || "untagged".to_string(),
                |t| format!("{:?} ({:.0} rad/m), {:?} (median {:.2} m)", t.curl, t.curliness_rad_per_m, t.length, t.median_length_m),
            );
            lines.push(format!(
                "{:<15} {} strands, {} points, {tags} → {}",
                style.name(),
                hair.num_strands(),
                hair.num_points(),
                stem.with_extension("png").display()
            ));
            bar.inc(1);
        }
        bar.finish_and_clear();
        for l in &lines {
            println!("{l}");
        }
        println!("bust: {}", self.out.join("bust.obj").display());
        Ok(())
    }
}
