//! Signed distance to a closed triangle mesh (negative inside), through parry3d's BVH with
//! angle-weighted pseudo-normals for the sign.

use glam::Vec3;
use parry3d::query::PointQuery;
use parry3d::shape::{TriMesh, TriMeshFlags};

use crate::grid::{GridSpec, ScalarGrid};
use crate::Mesh;

/// Why a mesh cannot be queried for signed distance.
#[derive(Debug, thiserror::Error)]
pub enum SdfError {
    #[error("the mesh has no faces")]
    Empty,
    #[error("the mesh cannot be indexed for distance queries: {0}")]
    Build(String),
}

/// A closed mesh prepared for signed-distance and closest-point queries.
pub struct MeshSdf {
    mesh: TriMesh,
}

impl MeshSdf {
    /// Indexes `mesh` (a BVH plus pseudo-normals). The mesh should be closed, manifold and
    /// outward-oriented, otherwise signs are unreliable near its defects.
    pub fn new(mesh: &Mesh) -> Result<Self, SdfError> {
        if mesh.faces.is_empty() {
            return Err(SdfError::Empty);
        }
        let mesh = TriMesh::with_flags(mesh.vertices.clone(), mesh.faces.clone(), TriMeshFlags::ORIENTED)
            .map_err(|e| SdfError::Build(format!("{e:?}")))?;
        Ok(Self { mesh })
    }

    /// Signed distance at `p`, negative inside.
    pub fn signed_distance(&self, p: Vec3) -> f32 {
        let proj = self.mesh.project_local_point(p, false);
        let d = (proj.point - p).length();
        if proj.is_inside {
            -d
        } else {
            d
        }
    }

    /// Signed distance at `p` when the surface is within `max_dist_m`, else `None`. Much faster
    /// than [`Self::signed_distance`] far from the surface.
    pub fn signed_distance_within(&self, p: Vec3, max_dist_m: f32) -> Option<f32> {
        let proj = self.mesh.project_local_point_with_max_dist(p, false, max_dist_m)?;
        let d = (proj.point - p).length();
        Some(if proj.is_inside { -d } else { d })
    }

    /// Closest surface point to `p` and whether `p` is inside.
    pub fn closest_point(&self, p: Vec3) -> (Vec3, bool) {
        let proj = self.mesh.project_local_point(p, false);
        (proj.point, proj.is_inside)
    }

    /// Whether `p` is inside the mesh.
    pub fn contains(&self, p: Vec3) -> bool {
        self.mesh.project_local_point(p, false).is_inside
    }

    /// Samples the signed distance on a grid (in parallel), e.g. for fast repeated lookups.
    pub fn to_grid(&self, spec: GridSpec) -> ScalarGrid {
        ScalarGrid::from_fn(spec, |p| self.signed_distance(p))
    }

    /// Like [`Self::to_grid`], exact only within `band_m` of the surface: a grid 4× coarser is
    /// sampled exactly first, and fine nodes whose coarse estimate is farther than `band_m`
    /// keep that estimate. Far cheaper for fine grids, where most nodes are far away.
    pub fn to_grid_narrow_band(&self, spec: GridSpec, band_m: f32) -> ScalarGrid {
        let (lo, hi) = spec.bounds();
        let coarse = self.to_grid(GridSpec::covering(lo, hi, spec.cell_m * 4.0, 1));
        let reach = band_m + 2.0 * spec.cell_m * 4.0;
        ScalarGrid::from_fn(spec, |p| {
            let c = coarse.sample(p);
            if c.abs() > reach {
                c
            } else {
                self.signed_distance_within(p, reach * 1.5).unwrap_or(c)
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::marching_cubes::marching_cubes;
    use rand::{Rng, SeedableRng};

    #[test]
    fn sphere_sdf_matches_analytic_distance_and_sign() {
        let r = 0.1f32;
        let spec = GridSpec::covering(Vec3::splat(-r), Vec3::splat(r), 0.003, 2);
        let m = marching_cubes(&ScalarGrid::from_fn(spec, |p| p.length() - r), 0.0);
        let sdf = MeshSdf::new(&m).unwrap();
        let narrow = sdf.to_grid_narrow_band(GridSpec::covering(Vec3::splat(-0.2), Vec3::splat(0.2), 0.0025, 1), 0.03);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        for _ in 0..2000 {
            let p = Vec3::new(rng.random_range(-0.2..0.2), rng.random_range(-0.2..0.2), rng.random_range(-0.2..0.2));
            let exact = p.length() - r;
            let d = sdf.signed_distance(p);
            // The mesh lies within a fraction of a cell of the sphere.
            assert!((d - exact).abs() < 0.001, "at {p}: {d} vs {exact}");
            if exact.abs() > 0.002 {
                assert_eq!(d < 0.0, exact < 0.0, "sign at {p}");
                assert_eq!(sdf.contains(p), exact < 0.0);
            }
            let band = narrow.sample(p);
            if exact.abs() < 0.02 {
                assert!((band - d).abs() < 0.0015, "narrow band at {p}: {band} vs {d}");
            }
            if let Some(dw) = sdf.signed_distance_within(p, 0.02) {
                assert!((dw - d).abs() < 1e-6);
            } else {
                assert!(d.abs() > 0.02 - 1e-6);
            }
        }
    }
}
