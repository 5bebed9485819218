//! `hairtool compare`: the paper's Table 2 metrics for any strands against 2D labels.

use std::path::PathBuf;

use anyhow::Context;
use hairtool_strands::frames::{FramePreset, FrameSpec};
use hairtool_strands::{read_strands, ReadOptions};

use hairtool_geometry::bust_file::load_bust;
use hairtool_infer::agreement::{image_agreement, strand_agreement, Comparison};
use hairtool_reconstruct::Labels;

/// Image agreement of strands with a strand map and mask under a camera (Table 2): render
/// the strands' 2D orientation map and silhouette (occluded by the bust when given), then the
/// IoU with the mask and the mean angular error against the map where both are hair. Works
/// for any tool's strands (any supported format).
#[derive(Debug, Clone, clap::Args)]
pub struct CompareCommand {
    /// Strands (any supported format).
    #[arg(long)]
    pub strands: PathBuf,
    /// Strand map PNG (HairStep encoding).
    #[arg(long)]
    pub strand_map: PathBuf,
    /// Hair mask PNG (default: the strand map's R channel).
    #[arg(long)]
    pub mask: Option<PathBuf>,
    /// Camera JSON or HairStep param.npy.
    #[arg(long)]
    pub camera: PathBuf,
    /// Frame of the strands: usc, difflocks, ct2hair, mm, cm.
    #[arg(long, default_value = "usc")]
    pub frame: FramePreset,
    /// Occluding mesh in the camera's frame (e.g. the bust).
    #[arg(long)]
    pub bust: Option<PathBuf>,
    /// Line width of the rendered strands in pixels.
    #[arg(long, default_value_t = 2.0)]
    pub line_px: f32,
    /// Also write the rendered strand map here.
    #[arg(long)]
    pub rendered_map: Option<PathBuf>,
    /// Ground-truth strands (same frame as --strands): also the 3D orientation error.
    #[arg(long)]
    pub truth: Option<PathBuf>,
    /// Matching radius of the 3D comparison, millimetres.
    #[arg(long, default_value_t = 5.0)]
    pub radius_mm: f32,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

impl CompareCommand {
    pub fn run(&self) -> anyhow::Result<()> {
        let (mut hair, _) = read_strands(&self.strands, &ReadOptions::default())?;
        FrameSpec::preset(self.frame).apply(&mut hair)?;
        let labels = Labels::load(&self.strand_map, self.mask.as_deref(), &self.camera)?;
        let bust = self.bust.as_deref().map(|p| load_bust(Some(p))).transpose()?;
        let (a, rendered) =
            image_agreement(&hair, bust.as_ref(), &labels.camera, &labels.map, &labels.mask, self.line_px)?;
        if let Some(p) = &self.rendered_map {
            rendered.save_strand_map(p, hairtool_render::orientation::StrandMapAxes::default())?;
        }
        let strands3d = match &self.truth {
            Some(p) => {
                let (mut truth, _) = read_strands(p, &ReadOptions::default()).context("reading the truth")?;
                FrameSpec::preset(self.frame).apply(&mut truth)?;
                Some(strand_agreement(&hair, &truth, self.radius_mm))
            }
            None => None,
        };
        if self.json {
            println!("{}", serde_json::to_string_pretty(&Comparison { image: a, strands_3d: strands3d })?);
        } else {
            let deg = |v: Option<f64>| v.map(|e| format!("{e:.2}°")).unwrap_or_else(|| "–".into());
            println!("IoU                      {:.4}", a.iou);
            println!(
                "orientation error        {} (median {})",
                deg(a.orientation_error_deg),
                deg(a.orientation_median_deg)
            );
            println!("line orientation error   {}", deg(a.line_orientation_error_deg));
            println!("pixels compared          {}", a.pixels_compared);
            println!("hair pixels (rendered / input) {} / {}", a.rendered_hair_pixels, a.input_hair_pixels);
            if let Some(s) = &strands3d {
                println!(
                    "3D orientation error     {} (median {}), {:.1} % matched, {:.1} % of the truth covered within {} mm",
                    deg(s.mean_deg),
                    deg(s.median_deg),
                    100.0 * s.matched_fraction,
                    100.0 * s.covered_fraction,
                    s.radius_mm
                );
                println!(
                    "points within {} mm          {:.1} % of the truth's, {:.1} % of these strands'",
                    s.radius_mm,
                    100.0 * s.truth_points_near,
                    100.0 * s.reconstructed_points_near
                );
                let q = |l: Option<hairtool_infer::agreement::LengthQuantiles>| {
                    l.map(|l| format!("median {:.0} mm, p90 {:.0} mm ({} strands)", l.median, l.p90, l.strands))
                        .unwrap_or_else(|| "–".into())
                };
                println!("strand lengths           {} (truth: {})", q(s.reconstructed_length_mm), q(s.truth_length_mm));
            }
        }
        Ok(())
    }
}
