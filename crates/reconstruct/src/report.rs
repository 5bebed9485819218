//! The typed report of a reconstruction (`report.json`): it serialises to the file and
//! deserialises from it, so readers (the demo report, scripts) name its fields in code.

use std::path::PathBuf;

use hairtool_doae::OptimiseLog;
use hairtool_geometry::clean::CleanReport;
use hairtool_infer::agreement::ImageAgreement;
use hairtool_infer::correct::CorrectionReport;
use hairtool_infer::extract::ExtractReport;
use hairtool_infer::fit::{FitReport, Similarity};
use hairtool_infer::surface::SurfaceReport;
use serde::{Deserialize, Serialize};

use crate::config::InferConfig;
use crate::inputs::InputFiles;

/// One stage's time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageTime {
    pub stage: String,
    pub seconds: f64,
}

/// What decoding the field did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DecodeReport {
    pub grid_dims: [usize; 3],
    pub cell_mm: f32,
    pub omega_nodes: usize,
    pub hair_nodes: usize,
    /// Finding Ω (shared by both passes; counted in the first).
    pub omega_seconds: f64,
    pub decode_seconds: f64,
}

/// How many targets lifting produced.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct LiftCounts {
    pub hair_points: usize,
    pub label_points: usize,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stroke_points: Option<usize>,
}

/// One pass of optimise → field → correct → extract.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PassReport {
    pub optimise: OptimiseLog,
    pub field: DecodeReport,
    pub correction: Option<CorrectionReport>,
    pub extraction: ExtractReport,
    /// Strands this pass extracted.
    pub strands: usize,
    pub guide_strands: usize,
}

/// Where the inputs came from (`None`: made in memory; for the bust, also the procedural one).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct InputRecord {
    pub mesh: Option<PathBuf>,
    pub strand_map: Option<PathBuf>,
    pub mask: Option<PathBuf>,
    pub camera: Option<PathBuf>,
    /// The checkpoint folder the model came from.
    pub checkpoint: Option<PathBuf>,
    pub strokes: Option<PathBuf>,
    pub landmarks: Option<PathBuf>,
    pub bust: Option<PathBuf>,
    pub roots: Option<PathBuf>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub oracle_strands: Option<PathBuf>,
}

impl InputRecord {
    pub fn new(files: Option<&InputFiles>, checkpoint: Option<PathBuf>, bust: Option<PathBuf>) -> Self {
        let f = files.cloned().unwrap_or_default();
        let known = files.is_some();
        Self {
            mesh: known.then_some(f.mesh),
            strand_map: known.then_some(f.strand_map),
            mask: f.mask,
            camera: known.then_some(f.camera),
            checkpoint,
            strokes: f.strokes,
            landmarks: f.landmarks,
            bust,
            roots: f.roots,
            oracle_strands: f.oracle_strands,
        }
    }
}

/// `report.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InferReport {
    pub hairtool_version: String,
    pub inputs: InputRecord,
    pub config: InferConfig,
    pub fit: Option<FitReport>,
    /// Input frame → bust frame.
    pub transform: Similarity,
    pub warnings: Vec<String>,
    /// The field was the ground truth's (the oracle ablation), not decoded.
    #[serde(default)]
    pub oracle_field: bool,
    pub lift: LiftCounts,
    pub surface: SurfaceReport,
    pub first: PassReport,
    pub refined: Option<PassReport>,
    /// Whether the refined pass's strands are the output (it must end at a lower loss than the
    /// first pass); `None` without refinement.
    pub refinement_kept: Option<bool>,
    /// Strands in the output: the refined pass's when it was kept, else the first pass's
    /// (after the cleaning, when it ran).
    pub strands: usize,
    /// What cleaning the output against the bust changed (`clean = true`).
    #[serde(default)]
    pub cleaning: Option<CleanReport>,
    /// Table 2 of the output strands under the input view.
    pub image_agreement: ImageAgreement,
    /// Table 2 of the first pass's strands (when a refinement ran).
    pub image_agreement_before_refinement: Option<ImageAgreement>,
    pub stages: Vec<StageTime>,
    pub total_seconds: f64,
    /// Files written into the output folder (empty until written).
    pub outputs: Vec<String>,
}

impl InferReport {
    /// The pass whose strands are the output.
    pub fn output_pass(&self) -> &PassReport {
        match (&self.refined, self.refinement_kept) {
            (Some(r), Some(true)) => r,
            _ => &self.first,
        }
    }
}
