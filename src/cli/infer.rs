//! `hairtool infer`: strands from an LRM mesh, a strand map, a mask and a camera.

use std::path::PathBuf;

use anyhow::Context;
use hairtool_geometry::bust_file::load_bust;
use hairtool_infer::fit::FitError;
use hairtool_reconstruct::{
    write_outputs, FitMode, InferConfig, InputFiles, OutputOptions, Reconstructor, TrainedModel,
};
use tracing::{info, warn};

use super::BackendArgs;

/// Reconstruct strands from an LRM mesh plus 2D labels (SPEC §4): fit the mesh into the bust
/// frame, lift the strand map onto it, optimise the latent code from the checkpoint's mean
/// latent, decode the field inside the mesh, correct it along the surface, extract strands from
/// the scalp, refine once. Writes strands (.data .hair .ply .usda), field.h5, previews and
/// report.json into --out (and strands.abc with --abc).
#[derive(Debug, Clone, clap::Args)]
pub struct InferCommand {
    /// The LRM mesh (OBJ, PLY, STL): hair + head (+ shoulders), any units and pose.
    #[arg(long)]
    pub mesh: PathBuf,
    /// The strand map PNG (HairStep encoding: R = hair + 0.5·body, G,B = 2D direction).
    #[arg(long)]
    pub strand_map: PathBuf,
    /// Hair mask PNG (default: the strand map's R channel).
    #[arg(long)]
    pub mask: Option<PathBuf>,
    /// Camera JSON (see docs/conventions.md) or HairStep's param.npy.
    #[arg(long)]
    pub camera: PathBuf,
    /// A training run folder (its final checkpoint, with the mean latent). Not needed with
    /// --oracle-strands, which runs no model.
    #[arg(long, required_unless_present = "oracle_strands")]
    pub checkpoint: Option<PathBuf>,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// User strokes JSON: {"strokes": [{"camera": {...} | "cam.json", "points": [[x, y], ...]}]}.
    #[arg(long)]
    pub strokes: Option<PathBuf>,
    /// 3D landmarks JSON {"mesh": [[x,y,z],...], "template": [[x,y,z],...]} for the coarse fit.
    #[arg(long)]
    pub landmarks: Option<PathBuf>,
    /// Template bust (default: the procedural bust).
    #[arg(long)]
    pub bust: Option<PathBuf>,
    /// Scalp roots (OBJ/PLY vertices, e.g. HairStep's roots10k.obj; default: sampled on the bust's scalp).
    #[arg(long)]
    pub roots: Option<PathBuf>,
    /// Settings (TOML; see configs/infer.toml). Flags below override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// auto (ICP, keep the frame if that fails and the mesh is around the bust), icp, none.
    #[arg(long)]
    pub fit: Option<FitMode>,
    /// Latent optimisation steps per pass.
    #[arg(long)]
    pub iterations: Option<usize>,
    /// Field grid spacing in millimetres.
    #[arg(long)]
    pub grid_mm: Option<f32>,
    /// Ablation: no refinement loop.
    #[arg(long)]
    pub no_refine: bool,
    /// Ablation: no surface-guided correction.
    #[arg(long)]
    pub no_correct: bool,
    /// Ablation: no 2D labels (the SDF term only).
    #[arg(long)]
    pub no_labels: bool,
    /// Oracle ablation: ground-truth strands (a case's truth.data, bust frame) whose field
    /// replaces the decoded one at the same nodes (nearest strand tangent; hair within the synth
    /// keep distance, at least half a grid cell's diagonal); correction, extraction and outputs
    /// as usual, no optimisation and no refinement. Bounds what extraction reaches from a
    /// correct field.
    #[arg(long)]
    pub oracle_strands: Option<PathBuf>,
    /// Also write strands.abc, an Alembic groom for Unreal and Blender (centimetres, y up).
    #[arg(long)]
    pub abc: bool,
    /// Print the report as one JSON object on stdout (the report.json written) instead of a
    /// summary line.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub backend: BackendArgs,
}

impl InferCommand {
    pub fn run(&self) -> anyhow::Result<()> {
        let mut config = match &self.config {
            Some(p) => InferConfig::load(p)?,
            None => InferConfig::default(),
        };
        if let Some(f) = self.fit {
            config.fit_mode = f;
        }
        if let Some(i) = self.iterations {
            config.optimise.iterations = i;
        }
        if let Some(g) = self.grid_mm {
            config.field_cell_mm = g;
        }
        config.refine &= !self.no_refine;
        config.correct &= !self.no_correct;
        config.use_labels &= !self.no_labels;
        config.refine &= self.oracle_strands.is_none();
        config.write_alembic |= self.abc;
        // The output folder first: an unwritable --out fails now, not after the work.
        std::fs::create_dir_all(&self.out).with_context(|| format!("creating {}", self.out.display()))?;
        let device = self.backend.device()?;
        let files = InputFiles {
            mesh: self.mesh.clone(),
            strand_map: self.strand_map.clone(),
            mask: self.mask.clone(),
            camera: self.camera.clone(),
            strokes: self.strokes.clone(),
            landmarks: self.landmarks.clone(),
            roots: self.roots.clone(),
            oracle_strands: self.oracle_strands.clone(),
        };
        let inputs = files.load()?;
        let bust = load_bust(self.bust.as_deref())?;
        let model = match &self.checkpoint {
            Some(c) => TrainedModel::load(c, &device).context("loading the model of --checkpoint")?,
            // The oracle decodes nothing: a tiny untrained model stands in.
            None => TrainedModel::untrained(hairtool_doae::DoaeConfig::tiny(), &device, 0),
        };
        let preview_px = config.preview_px;
        let reconstructor = Reconstructor::new(model, &device, bust, config)?
            .with_progress(!super::log::quiet())
            .with_bust_path(self.bust.clone());
        let result = reconstructor.run(&inputs).map_err(|e| {
            let e = anyhow::Error::new(e);
            // The library says what to try; the flags that do it are the command line's.
            let hint = e.chain().find_map(|c| match c.downcast_ref::<FitError>() {
                Some(FitError::PoorFit { .. }) => Some(
                    "pass --landmarks FILE for the coarse alignment, or --fit none if the mesh is already in the \
                     bust frame",
                ),
                _ => None,
            });
            let e = e.context(format!("reconstructing {}", self.mesh.display()));
            match hint {
                Some(h) => anyhow::anyhow!("{}\nhint: {h}", super::error_chain(&e)),
                None => e,
            }
        })?;
        let report = write_outputs(
            &self.out,
            &result,
            &OutputOptions { labels: &inputs.labels, bust: reconstructor.bust(), preview_px },
        )?;
        for w in &report.warnings {
            warn!("{w}");
        }
        if self.json {
            println!("{}", serde_json::to_string_pretty(&report)?);
            info!("written: {}", self.out.join("report.json").display());
            return Ok(());
        }
        let a = &report.image_agreement;
        println!(
            "{} strands; IoU {:.3}, orientation error {} (Table 2, input view); {:.1} s",
            report.strands,
            a.iou,
            a.orientation_error_deg.map(|e| format!("{e:.1}°")).unwrap_or_else(|| "–".into()),
            report.total_seconds
        );
        println!("written: {}", self.out.join("report.json").display());
        Ok(())
    }
}
