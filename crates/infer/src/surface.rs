//! The surface that supervises the latent optimisation: the fitted input mesh, closed, united
//! with the template bust (the model was trained on `M_hair ∪ M_bust`).
//!
//! A closed input (after welding) is used as is. An open one (HairStep's hair meshes are cut
//! off at the bottom) is re-meshed through an occupancy grid: voxels whose centre parry3d's
//! pseudo-normal test puts inside, plus voxels the surface crosses, closed morphologically,
//! then marching cubes — a closed, manifold surface at `close_voxel_mm` resolution.

use hairtool_geometry::boolean::{mesh_boolean, BooleanError, BooleanOp};
use hairtool_geometry::grid::GridSpec;
use hairtool_geometry::morphology::VoxelGrid;
use hairtool_geometry::sampling::sample_surface;
use hairtool_geometry::sdf::{MeshSdf, SdfError};
use hairtool_geometry::topology::TopologyReport;
use hairtool_geometry::Mesh;
use hairtool_synth::hair_mesh::{solid_surface, solidify, HairMeshError};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::omega::nodes_below;

/// Why the surface could not be prepared. A cause is the error's `source`, not repeated in the
/// message.
#[derive(Debug, thiserror::Error)]
pub enum SurfaceError {
    #[error("the input mesh has no vertices")]
    Empty,
    #[error(
        "the input mesh spans {extent_m:?} m: {voxels} voxels of {voxel_mm} mm are too many to close it (wrong units?)"
    )]
    TooLarge { extent_m: [f32; 3], voxels: usize, voxel_mm: f32 },
    #[error("indexing {what}")]
    Index { what: &'static str, source: SdfError },
    #[error("meshing the voxelised solid of the open input mesh")]
    Close(#[from] HairMeshError),
    #[error("uniting the input mesh with the bust")]
    Union(#[from] BooleanError),
}

fn index(mesh: &Mesh, what: &'static str) -> Result<MeshSdf, SurfaceError> {
    MeshSdf::new(mesh).map_err(|source| SurfaceError::Index { what, source })
}

/// What [`prepare_surface`] did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SurfaceReport {
    pub input_faces: usize,
    /// The input was closed, manifold and outward after welding.
    pub input_closed: bool,
    /// Voxel size of the re-meshing of an open input, if it was needed.
    pub remeshed_voxel_mm: Option<f32>,
    pub surface_faces: usize,
    pub surface_volume_m3: f64,
}

/// The prepared meshes.
pub struct Surface {
    /// The closed input mesh in the bust frame (`M_input`: Ω, correction).
    pub input: Mesh,
    pub input_sdf: MeshSdf,
    /// `M_input ∪ M_bust` (the SDF term).
    pub surface: Mesh,
    pub surface_sdf: MeshSdf,
    pub report: SurfaceReport,
}

/// Closes `input` if needed and unites it with `bust`.
pub fn prepare_surface(input: Mesh, bust: &Mesh, close_voxel_mm: f32) -> Result<Surface, SurfaceError> {
    let input_faces = input.faces.len();
    let topo = TopologyReport::of(&input);
    let input_closed = topo.is_closed() && topo.is_manifold() && topo.is_oriented_outward();
    let (input, remeshed_voxel_mm) = if input_closed {
        (input, None)
    } else {
        (close_by_voxels(&input, close_voxel_mm / 1000.0)?, Some(close_voxel_mm))
    };
    let surface = mesh_boolean(&input, bust, BooleanOp::Union)?;
    let input_sdf = index(&input, "the input mesh")?;
    let surface_sdf = index(&surface, "the surface")?;
    let report = SurfaceReport {
        input_faces,
        input_closed,
        remeshed_voxel_mm,
        surface_faces: surface.faces.len(),
        surface_volume_m3: surface.signed_volume(),
    };
    Ok(Surface { input, input_sdf, surface, surface_sdf, report })
}

/// A closed surface of an open mesh's solid (see the module docs).
pub fn close_by_voxels(mesh: &Mesh, voxel_m: f32) -> Result<Mesh, SurfaceError> {
    let Some((lo, hi)) = mesh.bounds() else { return Err(SurfaceError::Empty) };
    let sdf = index(mesh, "the open input mesh")?;
    let spec = GridSpec::covering(lo, hi, voxel_m, 3);
    if spec.len() > 40_000_000 {
        return Err(SurfaceError::TooLarge {
            extent_m: (hi - lo).to_array(),
            voxels: spec.len(),
            voxel_mm: voxel_m * 1000.0,
        });
    }
    // Coarse to fine: exact tests only near the surface.
    let inside = nodes_below(&spec, &sdf, 0.0);
    let mut grid = VoxelGrid::new(spec.origin, voxel_m, spec.dims);
    for (idx, &v) in inside.iter().enumerate() {
        if v {
            let [i, j, k] = spec.unindex(idx);
            grid.set(i, j, k, true);
        }
    }
    // Voxels the surface crosses (points every half voxel).
    let n = ((mesh.area() / (0.5 * voxel_m as f64).powi(2)) as usize).clamp(1000, 5_000_000);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    for p in sample_surface(mesh, n, &mut rng) {
        if let Some([i, j, k]) = spec.nearest_node(p) {
            grid.set(i, j, k, true);
        }
    }
    Ok(solid_surface(&solidify(&grid, 1))?)
}
