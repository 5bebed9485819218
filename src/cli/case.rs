//! `hairtool case`: a synthetic inference case from a hairstyle with ground truth.

use std::path::PathBuf;

use anyhow::{bail, Context};
use glam::{Affine3A, Quat, Vec3};
use hairtool_dataset::{read_tuple, Parts};
use hairtool_geometry::mesh_io::write_obj;
use hairtool_geometry::Mesh;
use hairtool_infer::fit::Similarity;
use hairtool_render::orientation::{render_orientation_map, StrandMapAxes};
use hairtool_render::scene::scene_bounds;
use hairtool_render::{Camera, Lens, View};
use hairtool_strands::{read_strands, write_strands, ReadOptions, WriteOptions};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::infer::outputs::transform_mesh;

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

#[derive(Serialize)]
struct Truth {
    /// Bust frame → LRM frame.
    lrm_from_bust: Similarity,
    /// What `infer` should find: LRM frame → bust frame.
    bust_from_lrm: Similarity,
    strands: String,
    tuple: String,
    view: String,
}

impl CaseCommand {
    pub fn run(&self) -> anyhow::Result<()> {
        if !(self.max_scale >= 1.0 && self.rotate_deg >= 0.0) {
            bail!("--max-scale must be ≥ 1 and --rotate-deg ≥ 0");
        }
        std::fs::create_dir_all(&self.out).with_context(|| format!("creating {}", self.out.display()))?;
        let (hair, _) = read_strands(&self.strands, &ReadOptions::default())
            .with_context(|| format!("reading {}", self.strands.display()))?;
        let tuple = read_tuple(&self.tuple, Parts { clouds: false, queries: false, mesh: true })
            .with_context(|| format!("reading {}", self.tuple.display()))?;
        if tuple.mesh_faces.is_empty() {
            bail!("the tuple has no surface mesh, in {}", self.tuple.display());
        }
        let surface = Mesh::new(tuple.mesh_vertices.iter().map(|&v| Vec3::from(v)).collect(), tuple.mesh_faces.clone());
        let bust = crate::cli::bust::load_bust(self.bust.as_deref())?;
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let axis = loop {
            let a = Vec3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
            if a.length() > 0.1 && a.length() <= 1.0 {
                break a.normalize();
            }
        };
        let angle = rng.random_range(-self.rotate_deg..=self.rotate_deg).to_radians();
        let scale = self.max_scale.powf(rng.random_range(-1.0f32..=1.0));
        let t = Vec3::new(rng.random_range(-1.0..=1.0), rng.random_range(-1.0..=1.0), rng.random_range(-1.0..=1.0))
            * self.translate_m;
        let lrm_from_bust = Similarity { scale, rotation: Quat::from_axis_angle(axis, angle), translation: t };
        let bounds = scene_bounds(Some(&hair), Some(&bust)).context("nothing to frame")?;
        let camera = Camera::orbit(self.view, bounds, self.size, self.size, Lens::Orthographic, 0.05)?;
        let map = render_orientation_map(&hair, Some(&bust), &camera, 2.0)?;
        map.save_strand_map(&self.out.join("strand_map.png"), StrandMapAxes::default())?;
        map.hair.save_png(&self.out.join("mask.png"))?;
        // The camera of the moved frame: world' → camera = (world → camera) ∘ (world' → world).
        let bust_from_lrm = lrm_from_bust.inverse();
        let moved = Camera {
            camera_from_world: camera.camera_from_world * Affine3A::from_mat4(bust_from_lrm.to_mat4()),
            ..camera
        };
        moved.save(&self.out.join("camera.json"))?;
        camera.save(&self.out.join("camera_bust.json"))?;
        write_obj(&self.out.join("lrm.obj"), &transform_mesh(&surface, &lrm_from_bust))?;
        write_strands(&self.out.join("truth.data"), &hair, &WriteOptions::default())?;
        let truth = Truth {
            lrm_from_bust,
            bust_from_lrm,
            strands: self.strands.display().to_string(),
            tuple: self.tuple.display().to_string(),
            view: format!("{:?}", self.view),
        };
        std::fs::write(self.out.join("truth.json"), serde_json::to_string_pretty(&truth)?)?;
        println!(
            "case in {}: rotation {:.1}°, scale {:.3}, {} hair pixels",
            self.out.display(),
            angle.to_degrees().abs(),
            scale,
            map.hair.count()
        );
        Ok(())
    }
}
