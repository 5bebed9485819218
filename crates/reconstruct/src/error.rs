//! What can go wrong in a reconstruction. File errors name the file; the CLI adds flag hints.

use std::path::PathBuf;

use hairtool_dataset::DatasetError;
use hairtool_doae::DoaeError;
use hairtool_geometry::bust_file::BustError;
use hairtool_geometry::mesh_io::MeshError;
use hairtool_geometry::sdf::SdfError;
use hairtool_infer::fit::FitError;
use hairtool_infer::hairstep::HairStepError;
use hairtool_infer::lift::LiftError;
use hairtool_infer::surface::SurfaceError;
use hairtool_render::RenderError;
use hairtool_synth::pipeline::SynthError;

/// Why a reconstruction (or reading its inputs, or writing its outputs) failed. Each variant
/// says its cause in its message and does not expose it again as the error's source (so a
/// printed chain names each cause once); the transparent ones forward their inner error.
#[derive(Debug, thiserror::Error)]
pub enum ReconstructError {
    /// A file could not be read.
    #[error("reading {what}: {cause}, in {path}")]
    Read { what: &'static str, cause: std::io::Error, path: PathBuf },
    /// A file was read but its content is unusable.
    #[error("{what}, in {path}")]
    BadFile { what: String, path: PathBuf },
    /// The in-memory inputs or the settings do not fit together.
    #[error("{0}")]
    Invalid(String),
    #[error("a case needs max_scale ≥ 1, rotate_deg ≥ 0 and translate_m ≥ 0")]
    CaseOptions,
    #[error("reading {what}: {cause}")]
    Mesh { what: &'static str, cause: MeshError },
    #[error(transparent)]
    Bust(#[from] BustError),
    #[error("{what}: {cause}")]
    Render { what: &'static str, cause: RenderError },
    #[error("reading the HairStep camera: {0}")]
    HairStep(HairStepError),
    #[error("fitting the mesh to the bust: {0}")]
    Fit(FitError),
    #[error("{what}: {cause}")]
    Lift { what: &'static str, cause: LiftError },
    #[error(transparent)]
    Surface(#[from] SurfaceError),
    #[error("indexing the bust: {0}")]
    BustIndex(SdfError),
    #[error(transparent)]
    Model(#[from] DoaeError),
    #[error("synthesising the encoder input of the refinement: {0}")]
    Synth(SynthError),
    #[error("preparing the encoder input of the refinement: {0}")]
    EncoderInput(DatasetError),
    /// An output file could not be written (nothing half-written is left under its name).
    #[error("writing {path}: {what}")]
    Write { what: String, path: PathBuf },
}

impl ReconstructError {
    pub(crate) fn write(path: &std::path::Path, what: impl std::fmt::Display) -> Self {
        Self::Write { what: what.to_string(), path: path.to_path_buf() }
    }
}

impl From<HairStepError> for ReconstructError {
    fn from(e: HairStepError) -> Self {
        Self::HairStep(e)
    }
}

impl From<FitError> for ReconstructError {
    fn from(e: FitError) -> Self {
        Self::Fit(e)
    }
}

impl From<SynthError> for ReconstructError {
    fn from(e: SynthError) -> Self {
        Self::Synth(e)
    }
}

pub type Result<T, E = ReconstructError> = std::result::Result<T, E>;
