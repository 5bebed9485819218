//! `hairtool case`: a synthetic inference case from a hairstyle with ground truth.

use std::path::PathBuf;

use anyhow::bail;
use glam::Vec3;
use hairtool_dataset::{read_tuple, Parts};
use hairtool_geometry::bust_file::load_bust;
use hairtool_geometry::Mesh;
use hairtool_reconstruct::case::{synthetic_case, CaseOptions};
use hairtool_reconstruct::ReconstructError;
use hairtool_render::View;
use hairtool_strands::{read_strands, ReadOptions};

/// Make a synthetic inference case with ground truth, as the paper's evaluation does: the
/// tuple's surface (M_hair ∪ M_bust) moved by a random similarity plays the LRM mesh; the
/// strands rendered over the bust give the strand map, mask and camera (in the moved frame).
/// Writes lrm.obj, strand_map.png, mask.png, camera.json (LRM frame), camera_bust.json (the
/// same view in the bust frame), truth.data (the strands, bust frame)
/// and truth.json (the similarity bust → LRM frame; infer should recover its inverse).
#[derive(Debug, Clone, clap::Args)]
pub struct CaseCommand {
    /// The hairstyle's strands (bust frame).
    #[arg(long)]
    pub strands: PathBuf,
    /// Its synth tuple (.h5), for the surface mesh.
    #[arg(long)]
    pub tuple: PathBuf,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Largest rotation of the random similarity, degrees (about a random axis).
    #[arg(long, default_value_t = 20.0)]
    pub rotate_deg: f32,
    /// Scale range of the random similarity: [1/S, S].
    #[arg(long, default_value_t = 1.25)]
    pub max_scale: f32,
    /// Largest translation per axis, metres.
    #[arg(long, default_value_t = 0.1)]
    pub translate_m: f32,
    /// View of the portrait: front, left, …, or AZIMUTH:ELEVATION.
    #[arg(long, default_value = "front")]
    pub view: View,
    /// Image side in pixels.
    #[arg(long, default_value_t = 512)]
    pub size: u32,
    /// Bust drawn as the occluder (default: the procedural bust).
    #[arg(long)]
    pub bust: Option<PathBuf>,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

impl CaseCommand {
    pub fn run(&self) -> anyhow::Result<()> {
        let (hair, _) = read_strands(&self.strands, &ReadOptions::default())?;
        let tuple = read_tuple(&self.tuple, Parts { clouds: false, queries: false, mesh: true })?;
        if tuple.mesh_faces.is_empty() {
            bail!("the tuple has no surface mesh, in {}", self.tuple.display());
        }
        let surface = Mesh::new(tuple.mesh_vertices.iter().map(|&v| Vec3::from(v)).collect(), tuple.mesh_faces);
        let bust = load_bust(self.bust.as_deref())?;
        let options = CaseOptions {
            rotate_deg: self.rotate_deg,
            max_scale: self.max_scale,
            translate_m: self.translate_m,
            view: self.view,
            size_px: self.size,
            line_px: 2.0,
            seed: self.seed,
        };
        let mut case = synthetic_case(&hair, &surface, &bust, &options).map_err(|e| match e {
            ReconstructError::CaseOptions => {
                anyhow::anyhow!("--max-scale must be ≥ 1, --rotate-deg and --translate-m ≥ 0")
            }
            e => anyhow::Error::new(e),
        })?;
        case.truth_record.strands = self.strands.display().to_string();
        case.truth_record.tuple = self.tuple.display().to_string();
        case.write(&self.out)?;
        let t = &case.truth_record.lrm_from_bust;
        println!(
            "case in {}: rotation {:.1}°, scale {:.3}, {} hair pixels",
            self.out.display(),
            2.0 * t.rotation.w.abs().min(1.0).acos().to_degrees(),
            t.scale,
            case.inputs.labels.mask.count()
        );
        Ok(())
    }
}
