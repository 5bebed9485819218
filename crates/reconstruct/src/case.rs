//! Synthetic reconstruction cases with ground truth, as the paper's evaluation makes them: a
//! hairstyle's surface (`M_hair ∪ M_bust`) moved by a random similarity plays the LRM mesh;
//! the strands rendered over the bust give the strand map, the mask and the camera (in the
//! moved frame). A reconstruction should recover the inverse similarity and the strands.

use std::path::Path;

use glam::{Affine3A, Quat, Vec3};
use hairtool_geometry::mesh_io::write_obj;
use hairtool_geometry::Mesh;
use hairtool_infer::fit::Similarity;
use hairtool_render::orientation::{render_orientation_map, StrandMapAxes};
use hairtool_render::scene::scene_bounds;
use hairtool_render::{Camera, Lens, View};
use hairtool_strands::hairstyle::Hairstyle;
use hairtool_strands::{write_strands, WriteOptions};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{ReconstructError, Result};
use crate::inputs::{Inputs, Labels};

/// How a case is made.
#[derive(Debug, Clone, PartialEq)]
pub struct CaseOptions {
    /// Largest rotation of the random similarity, degrees (about a random axis).
    pub rotate_deg: f32,
    /// Scale range of the random similarity: [1/S, S].
    pub max_scale: f32,
    /// Largest translation per axis, metres.
    pub translate_m: f32,
    pub view: View,
    /// Image side, pixels.
    pub size_px: u32,
    /// Strand line width of the rendered map, pixels.
    pub line_px: f32,
    pub seed: u64,
}

impl Default for CaseOptions {
    fn default() -> Self {
        Self {
            rotate_deg: 20.0,
            max_scale: 1.25,
            translate_m: 0.1,
            view: View::Front,
            size_px: 512,
            line_px: 2.0,
            seed: 0,
        }
    }
}

/// `truth.json`: the similarity of the case and where it came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaseTruth {
    /// Bust frame → LRM frame.
    pub lrm_from_bust: Similarity,
    /// What a reconstruction should find: LRM frame → bust frame.
    pub bust_from_lrm: Similarity,
    /// The strand file and the tuple the case was made from (empty when made in memory).
    pub strands: String,
    pub tuple: String,
    pub view: String,
}

/// A case: the inputs a reconstruction takes, and the truth.
#[derive(Debug, Clone)]
pub struct SyntheticCase {
    /// The moved surface, the rendered labels and the camera of the moved frame.
    pub inputs: Inputs,
    /// The same view in the bust frame (compare reconstructed strands with it).
    pub camera_bust: Camera,
    /// The ground-truth strands (bust frame).
    pub truth: Hairstyle,
    pub truth_record: CaseTruth,
}

/// Makes a case from `hair` and its `surface` (`M_hair ∪ M_bust`, bust frame) over `bust`.
pub fn synthetic_case(hair: &Hairstyle, surface: &Mesh, bust: &Mesh, opts: &CaseOptions) -> Result<SyntheticCase> {
    if !(opts.max_scale >= 1.0 && opts.rotate_deg >= 0.0 && opts.translate_m >= 0.0) {
        return Err(ReconstructError::CaseOptions);
    }
    if surface.faces.is_empty() {
        return Err(ReconstructError::Invalid("the case's surface mesh has no faces".into()));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let axis = loop {
        let a = Vec3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
        if a.length() > 0.1 && a.length() <= 1.0 {
            break a.normalize();
        }
    };
    let angle = rng.random_range(-opts.rotate_deg..=opts.rotate_deg).to_radians();
    let scale = opts.max_scale.powf(rng.random_range(-1.0f32..=1.0));
    let t = Vec3::new(rng.random_range(-1.0..=1.0), rng.random_range(-1.0..=1.0), rng.random_range(-1.0..=1.0))
        * opts.translate_m;
    let lrm_from_bust = Similarity { scale, rotation: Quat::from_axis_angle(axis, angle), translation: t };
    let render = |cause| ReconstructError::Render { what: "rendering the case's labels", cause };
    let bounds = scene_bounds(Some(hair), Some(bust))
        .ok_or_else(|| ReconstructError::Invalid("nothing to frame: no finite strand or bust point".into()))?;
    let camera =
        Camera::orbit(opts.view, bounds, opts.size_px, opts.size_px, Lens::Orthographic, 0.05).map_err(render)?;
    let map = render_orientation_map(hair, Some(bust), &camera, opts.line_px).map_err(render)?;
    // The camera of the moved frame: world' → camera = (world → camera) ∘ (world' → world).
    let bust_from_lrm = lrm_from_bust.inverse();
    let moved =
        Camera { camera_from_world: camera.camera_from_world * Affine3A::from_mat4(bust_from_lrm.to_mat4()), ..camera };
    let labels = Labels { mask: map.hair.clone(), map, camera: moved };
    Ok(SyntheticCase {
        inputs: Inputs::new(lrm_from_bust.apply_mesh(surface), labels),
        camera_bust: camera,
        truth: hair.clone(),
        truth_record: CaseTruth {
            lrm_from_bust,
            bust_from_lrm,
            strands: String::new(),
            tuple: String::new(),
            view: format!("{:?}", opts.view),
        },
    })
}

impl SyntheticCase {
    /// Writes `lrm.obj`, `strand_map.png`, `mask.png`, `camera.json` (LRM frame),
    /// `camera_bust.json`, `truth.data` and `truth.json` into `dir` (created if missing).
    pub fn write(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).map_err(|e| ReconstructError::write(dir, format!("creating the folder: {e}")))?;
        let labels = &self.inputs.labels;
        let at = |name: &str| dir.join(name);
        let p = at("strand_map.png");
        labels.map.save_strand_map(&p, StrandMapAxes::default()).map_err(|e| ReconstructError::write(&p, e))?;
        let p = at("mask.png");
        labels.mask.save_png(&p).map_err(|e| ReconstructError::write(&p, e))?;
        let p = at("camera.json");
        labels.camera.save(&p).map_err(|e| ReconstructError::write(&p, e))?;
        let p = at("camera_bust.json");
        self.camera_bust.save(&p).map_err(|e| ReconstructError::write(&p, e))?;
        let p = at("lrm.obj");
        write_obj(&p, &self.inputs.mesh).map_err(|e| ReconstructError::write(&p, e))?;
        let p = at("truth.data");
        write_strands(&p, &self.truth, &WriteOptions::default()).map_err(|e| ReconstructError::write(&p, e))?;
        let p = at("truth.json");
        let text = serde_json::to_string_pretty(&self.truth_record).map_err(|e| ReconstructError::write(&p, e))?;
        hairtool_strands::atomic::write_atomic(&p, text.as_bytes()).map_err(|e| ReconstructError::write(&p, e))?;
        Ok(())
    }
}

/// The surface a reconstruction sees for `hair`: `M_hair ∪ M_bust` as synthesis makes it
/// (occupancy grid, closing, marching cubes, union with the bust) with `synth`'s settings.
pub fn hair_surface(hair: &Hairstyle, bust: &Mesh, synth: &hairtool_synth::SynthConfig) -> Result<Mesh> {
    let shared = hairtool_synth::pipeline::Shared::new(bust.clone(), synth)?;
    let tuple = hairtool_synth::pipeline::synthesize(hair.clone(), "case", "case", &shared, synth, &|_| {})?;
    Ok(Mesh::new(tuple.mesh_vertices.iter().map(|&v| Vec3::from(v)).collect(), tuple.mesh_faces))
}
