//! `hairtool interpolate`: two hairstyles encoded, their latent codes blended, strands
//! extracted per step.

use std::path::PathBuf;

use anyhow::{bail, Context};
use glam::Vec3;
use hairtool_doae::burn::tensor::Device;
use hairtool_geometry::bust::{is_scalp, sample_roots};
use hairtool_geometry::grid::GridSpec;
use hairtool_geometry::morphology::VoxelGrid;
use hairtool_geometry::sdf::MeshSdf;
use hairtool_infer::extract::extract_strands;
use hairtool_render::png::save_rgb_png;
use hairtool_render::scene::{render_view, scene_bounds, RenderStyle};
use hairtool_render::{Camera, Lens, View};
use hairtool_strands::frames::{FramePreset, FrameSpec};
use hairtool_strands::{read_strands, write_strands, ReadOptions, WriteOptions};
use hairtool_synth::pipeline::{clean, Shared};
use indicatif::{ProgressBar, ProgressStyle};

use crate::infer::decode::{decode_field, nodes_below};
use crate::infer::outputs::side_by_side;
use crate::infer::refine::encode_strands;
use crate::infer::{load_model, InferConfig};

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
        let bust = crate::cli::bust::load_bust(self.bust.as_deref())?;
        let bust_sdf = MeshSdf::new(&bust).context("indexing the bust")?;
        let device = Device::flex();
        let (loaded, _) = load_model(&self.checkpoint, &device)?;
        let model = loaded.model.clone();
        let shared = Shared::new(bust.clone(), &cfg.synth).context("preparing the bust for synthesis")?;
        let frame = FrameSpec::preset(self.frame);
        let mut codes = Vec::new();
        let mut hair_points = Vec::new();
        let (mut lo, mut hi) = (Vec3::INFINITY, Vec3::NEG_INFINITY);
        for path in [&self.a, &self.b] {
            let (mut hair, _) =
                read_strands(path, &ReadOptions::default()).with_context(|| format!("reading {}", path.display()))?;
            frame.apply(&mut hair).with_context(|| format!("moving {} into the bust frame", path.display()))?;
            clean(&mut hair);
            if hair.is_empty() {
                bail!("no usable strands, in {}", path.display());
            }
            for p in hair.points() {
                lo = lo.min(*p);
                hi = hi.max(*p);
            }
            hair_points.extend_from_slice(hair.points());
            let name = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
            codes.push(encode_strands(&model, &loaded.config, &hair, &shared, &cfg.synth, &name, &device)?);
        }
        let spec = GridSpec::covering(lo, hi, cfg.field_cell_mm / 1000.0, 6);
        // Ω: the two hair volumes (voxels holding strand points), dilated by 2 cm, outside the bust.
        let mut near = VoxelGrid::from_spec(spec);
        for p in &hair_points {
            if let Some([i, j, k]) = spec.nearest_node(*p) {
                near.set(i, j, k, true);
            }
        }
        let near = near.dilate((0.02 / spec.cell_m).ceil() as usize);
        let deep = nodes_below(&spec, &bust_sdf, cfg.bust_margin_mm / 1000.0);
        let nodes: Vec<u32> = (0..spec.len() as u32)
            .filter(|&n| {
                let [i, j, k] = spec.unindex(n as usize);
                near.get(i, j, k) && !deep[n as usize]
            })
            .collect();
        let roots = sample_roots(&bust, cfg.roots, 0, is_scalp).positions;
        let bar = ProgressBar::new(self.steps as u64);
        if let Ok(s) = ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {msg}") {
            bar.set_style(s.progress_chars("=> "));
        }
        bar.set_prefix("interpolate");
        let mut hairs = Vec::new();
        for k in 0..self.steps {
            let t = k as f32 / (self.steps - 1) as f32;
            let z = codes[0].clone().mul_scalar(1.0 - t) + codes[1].clone().mul_scalar(t);
            let (field, _) = decode_field(&model, z, spec, nodes.clone(), cfg.decode_chunk);
            let bust_fn = |p: Vec3| bust_sdf.signed_distance(p);
            let result = extract_strands(&field, &roots, &bust_fn, &cfg.extract);
            let path = self.out.join(format!("step_{k:02}.data"));
            write_strands(&path, &result.hairstyle, &WriteOptions::default())
                .with_context(|| format!("writing {}", path.display()))?;
            bar.set_message(format!("t = {t:.2}: {} strands", result.hairstyle.num_strands()));
            bar.inc(1);
            hairs.push(result.hairstyle);
        }
        bar.finish();
        let bounds = hairs
            .iter()
            .filter_map(|h| scene_bounds(Some(h), Some(&bust)))
            .reduce(|a, b| (a.0.min(b.0), a.1.max(b.1)))
            .unwrap_or((lo, hi));
        let camera = Camera::orbit(View::Front, bounds, 320, 320, Lens::Orthographic, 0.05)?;
        let tiles = hairs
            .iter()
            .map(|h| render_view(Some(h), Some(&bust), &camera, &RenderStyle::default()))
            .collect::<Result<Vec<_>, _>>()?;
        let path = self.out.join("interpolation.png");
        save_rgb_png(&path, &side_by_side(&tiles))?;
        println!("written: {} steps and {}", self.steps, path.display());
        Ok(())
    }
}
