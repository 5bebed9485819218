//! Latent interpolation between two hairstyles: both encoded (synth steps 2–6, then the
//! encoder), their codes blended linearly, each blend's field decoded around the two
//! hairstyles and its strands extracted. Ω is the two hair volumes (voxels holding strand
//! points) dilated by 2 cm, outside the bust.

use glam::Vec3;
use hairtool_doae::burn::tensor::Device;
use hairtool_geometry::bust::{is_scalp, sample_roots};
use hairtool_geometry::grid::GridSpec;
use hairtool_geometry::morphology::VoxelGrid;
use hairtool_geometry::sdf::MeshSdf;
use hairtool_geometry::Mesh;
use hairtool_infer::extract::extract_strands;
use hairtool_infer::omega::nodes_below;
use hairtool_render::png::side_by_side;
use hairtool_render::scene::{render_view, scene_bounds, RenderStyle};
use hairtool_render::{Camera, Lens, View};
use hairtool_strands::hairstyle::Hairstyle;
use hairtool_synth::pipeline::Shared;
use image::RgbImage;

use crate::config::InferConfig;
use crate::error::{ReconstructError, Result};
use crate::model::{decode_field, encode_strands, TrainedModel};

/// Dilation of the hair volumes that makes Ω.
const OMEGA_DILATION_M: f32 = 0.02;

/// `steps` hairstyles from `a` (t = 0) to `b` (t = 1), both in the bust frame, each with its
/// name (it seeds the encoder input's synthesis, as in `hairtool synth`); `on_step` sees each
/// blend's t and strands as it is done.
pub fn interpolate(
    trained: &TrainedModel,
    device: &Device,
    bust: &Mesh,
    [(a, name_a), (b, name_b)]: [(&Hairstyle, &str); 2],
    steps: usize,
    cfg: &InferConfig,
    on_step: &mut dyn FnMut(f32, &Hairstyle),
) -> Result<Vec<Hairstyle>> {
    if steps < 2 {
        return Err(ReconstructError::Invalid("an interpolation needs at least 2 steps (A and B)".into()));
    }
    if a.is_empty() || b.is_empty() {
        return Err(ReconstructError::Invalid("both hairstyles need strands".into()));
    }
    let bust_sdf = MeshSdf::new(bust).map_err(ReconstructError::BustIndex)?;
    let shared = Shared::new(bust.clone(), &cfg.synth)?;
    let model = &trained.model;
    let mut codes = Vec::new();
    let (mut lo, mut hi) = (Vec3::INFINITY, Vec3::NEG_INFINITY);
    for (hair, name) in [(a, name_a), (b, name_b)] {
        for p in hair.points() {
            lo = lo.min(*p);
            hi = hi.max(*p);
        }
        codes.push(encode_strands(model, &trained.train, hair, &shared, &cfg.synth, name, device)?);
    }
    let spec = GridSpec::covering(lo, hi, cfg.field_cell_mm / 1000.0, 6);
    let mut near = VoxelGrid::from_spec(spec);
    for p in a.points().iter().chain(b.points()) {
        if let Some([i, j, k]) = spec.nearest_node(*p) {
            near.set(i, j, k, true);
        }
    }
    let near = near.dilate((OMEGA_DILATION_M / spec.cell_m).ceil() as usize);
    let deep = nodes_below(&spec, &bust_sdf, cfg.bust_margin_mm / 1000.0);
    let nodes: Vec<u32> = (0..spec.len() as u32)
        .filter(|&n| {
            let [i, j, k] = spec.unindex(n as usize);
            near.get(i, j, k) && !deep[n as usize]
        })
        .collect();
    let roots = sample_roots(bust, cfg.roots, 0, is_scalp).positions;
    let bust_fn = |p: Vec3| bust_sdf.signed_distance(p);
    let mut hairs = Vec::with_capacity(steps);
    for k in 0..steps {
        let t = k as f32 / (steps - 1) as f32;
        let z = codes[0].clone().mul_scalar(1.0 - t) + codes[1].clone().mul_scalar(t);
        let (field, _) = decode_field(model, z, spec, nodes.clone(), cfg.decode_chunk);
        let result = extract_strands(&field, &roots, &bust_fn, &cfg.extract);
        on_step(t, &result.hairstyle);
        hairs.push(result.hairstyle);
    }
    Ok(hairs)
}

/// Front views of `hairs` over `bust`, side by side (one shared camera).
pub fn filmstrip(hairs: &[Hairstyle], bust: &Mesh, tile_px: u32) -> Result<RgbImage> {
    let render = |cause| ReconstructError::Render { what: "rendering the interpolation", cause };
    let bounds = hairs
        .iter()
        .filter_map(|h| scene_bounds(Some(h), Some(bust)))
        .reduce(|a, b| (a.0.min(b.0), a.1.max(b.1)))
        .or_else(|| scene_bounds(None, Some(bust)))
        .ok_or_else(|| ReconstructError::Invalid("nothing to render".into()))?;
    let camera = Camera::orbit(View::Front, bounds, tile_px, tile_px, Lens::Orthographic, 0.05).map_err(render)?;
    let tiles = hairs
        .iter()
        .map(|h| render_view(Some(h), Some(bust), &camera, &RenderStyle::default()))
        .collect::<std::result::Result<Vec<_>, _>>()
        .map_err(render)?;
    Ok(side_by_side(&tiles))
}
