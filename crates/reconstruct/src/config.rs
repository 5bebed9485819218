//! Every setting of a reconstruction (`--config FILE.toml`; defaults in `configs/infer.toml`).

use std::path::Path;

use hairtool_doae::OptimiseConfig;
use hairtool_geometry::clean::CleanConfig;
use hairtool_infer::correct::CorrectionConfig;
use hairtool_infer::extract::ExtractConfig;
use hairtool_infer::fit::FitConfig;
use hairtool_infer::lift::LiftConfig;
use hairtool_synth::SynthConfig;
use serde::{Deserialize, Serialize};

use crate::error::{ReconstructError, Result};

/// How the input mesh is brought into the bust frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum FitMode {
    /// Region-aware ICP (plus landmarks when given); if the fit is poor and the mesh already
    /// lies in the bust frame's box, keep it as is (with a warning in the report).
    #[default]
    Auto,
    /// Region-aware ICP; a poor fit is an error.
    Icp,
    /// The mesh is already in the bust frame.
    None,
}

impl std::str::FromStr for FitMode {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "auto" => Ok(Self::Auto),
            "icp" => Ok(Self::Icp),
            "none" => Ok(Self::None),
            other => Err(format!("unknown fit mode `{other}` (auto, icp or none)")),
        }
    }
}

/// Every setting of a reconstruction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InferConfig {
    pub fit_mode: FitMode,
    pub fit: FitConfig,
    pub lift: LiftConfig,
    /// Use the 2D labels (orientation and class terms); false: the SDF term only (ablation).
    pub use_labels: bool,
    /// Weight of a stroke's orientation samples relative to the map's.
    pub stroke_weight: f32,
    /// Voxel size of the re-meshing that closes an open input mesh.
    pub close_voxel_mm: f32,
    pub optimise: OptimiseConfig,
    /// Grid spacing of the decoded field (the paper decodes 512³ on a GPU).
    pub field_cell_mm: f32,
    /// Nodes deeper than this inside the bust are not decoded.
    pub bust_margin_mm: f32,
    /// Ω also takes the nodes this close to a scalp root, so every root starts in the field
    /// (an input mesh that does not reach the scalp would otherwise grow no strand).
    pub scalp_band_mm: f32,
    /// Queries decoded at once.
    pub decode_chunk: usize,
    /// Surface-guided correction (false: ablation).
    pub correct: bool,
    pub correction: CorrectionConfig,
    pub extract: ExtractConfig,
    /// Scalp roots sampled on the bust when no roots are given (as many as HairStep's
    /// `roots10k.obj`: on the oracle fields of 10 000-strand hairstyles, 10 000 roots gave an
    /// IoU 0.03–0.07 above 4 000's).
    pub roots: usize,
    /// The refinement loop (false: ablation).
    pub refine: bool,
    /// Synthesis of the encoder input in the refinement (steps 2–6).
    pub synth: SynthConfig,
    /// Clean the output strands against the bust (as `hairtool clean`) before the outputs.
    pub clean: bool,
    pub cleaning: CleanConfig,
    /// Side of the preview images (pixels).
    pub preview_px: u32,
    /// Also write `strands.abc`, an Alembic groom for Unreal and Blender (`hairtool infer --abc`).
    pub write_alembic: bool,
    /// Strand line width of the rendered orientation map used for the metrics.
    pub metric_line_px: f32,
}

impl Default for InferConfig {
    fn default() -> Self {
        let synth = SynthConfig {
            queries: 1000,
            bust_points: 20_000,
            salient_points: 8192,
            clusters: 64,
            uniform_cell_mm: 3.0,
            keep_dist_mm: 3.0,
            ..SynthConfig::default()
        };
        Self {
            fit_mode: FitMode::Auto,
            fit: FitConfig::default(),
            lift: LiftConfig::default(),
            use_labels: true,
            stroke_weight: 4.0,
            close_voxel_mm: 4.0,
            optimise: OptimiseConfig::default(),
            field_cell_mm: 4.0,
            bust_margin_mm: 4.0,
            scalp_band_mm: 12.0,
            decode_chunk: 8192,
            correct: true,
            correction: CorrectionConfig::default(),
            extract: ExtractConfig::default(),
            roots: 10_000,
            refine: true,
            synth,
            clean: false,
            cleaning: CleanConfig::default(),
            preview_px: 512,
            write_alembic: false,
            metric_line_px: 2.0,
        }
    }
}

impl InferConfig {
    /// Reads a TOML (or JSON) configuration; missing fields keep their defaults.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|cause| ReconstructError::Read {
            what: "the inference settings",
            cause,
            path: path.to_path_buf(),
        })?;
        let bad = |what: String| ReconstructError::BadFile { what, path: path.to_path_buf() };
        if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("json")) {
            serde_json::from_str(&text).map_err(|e| bad(format!("bad inference settings: {e}")))
        } else {
            toml::from_str(&text).map_err(|e| bad(format!("bad inference settings: {e}")))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// configs/infer.toml holds the defaults (regenerate it with HAIRTOOL_WRITE_CONFIG=1).
    #[test]
    fn shipped_config_is_the_defaults() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/infer.toml");
        let defaults = InferConfig::default();
        if std::env::var_os("HAIRTOOL_WRITE_CONFIG").is_some() {
            let body = toml::to_string(&defaults).expect("serialise");
            let head = "# hairtool infer: every setting with its default (SPEC §4). Pass a copy with --config;\n# missing fields keep these values. Lengths carry their unit in the name.\n\n";
            std::fs::write(&path, format!("{head}{body}")).expect("write");
        }
        let shipped = InferConfig::load(&path).expect("configs/infer.toml parses");
        assert_eq!(shipped, defaults, "configs/infer.toml differs from InferConfig::default()");
        assert!(matches!(InferConfig::load(Path::new("/nonexistent/infer.toml")), Err(ReconstructError::Read { .. })));
        assert_eq!("icp".parse::<FitMode>(), Ok(FitMode::Icp));
        assert!("x".parse::<FitMode>().is_err());
    }
}
