//! Signed distance to a closed triangle mesh (negative inside): distances through the BVH of
//! [`crate::closest`], the sign from angle-weighted pseudo-normals (Bærentsen & Aanæs) of the
//! face, edge or vertex the closest point lies on.
//!
//! The pseudo-normals come from a parallel sort of the half-edges, beside the BVH build. The
//! sign rule is parry3d's (`TriMeshFlags::ORIENTED`: a point is inside when it lies behind the
//! pseudo-normal of the feature it projects to), and a test checks that both agree; parry
//! itself computed them on one thread through two edge hash maps, 2–3× the time of its BVH.

use glam::Vec3;
use rayon::prelude::*;

use crate::closest::{Feature, TriangleBvh};
use crate::grid::{GridSpec, ScalarGrid};
use crate::spatial::sorted_by_buckets;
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
    bvh: TriangleBvh,
    faces: Vec<[u32; 3]>,
    normals: PseudoNormals,
}

/// Angle-weighted vertex normals and per-face-edge sums of the unit normals of the faces
/// sharing the edge (edges AB, BC, CA of each face, [`Feature::Edge`]'s order), and the unit
/// face normals. Not normalised: only signs of dot products are taken.
struct PseudoNormals {
    faces: Vec<Vec3>,
    vertices: Vec<Vec3>,
    edges: Vec<[Vec3; 3]>,
}

impl PseudoNormals {
    fn new(vertices: &[Vec3], faces: &[[u32; 3]]) -> Self {
        let corner = |f: &[u32; 3], k: usize| vertices.get(f[k] as usize).copied().unwrap_or(Vec3::NAN);
        // Unit face normals (zero for degenerate faces).
        let unit: Vec<Vec3> = faces
            .par_iter()
            .map(|f| {
                let (a, b, c) = (corner(f, 0), corner(f, 1), corner(f, 2));
                (b - a).cross(c - a).try_normalize().unwrap_or(Vec3::ZERO)
            })
            .collect();
        // The corner angles in parallel; the sums in face order, as before.
        let angles: Vec<[f32; 3]> = faces
            .par_iter()
            .zip(unit.par_iter())
            .map(|(f, n)| {
                if *n == Vec3::ZERO {
                    return [0.0; 3];
                }
                let (a, b, c) = (corner(f, 0), corner(f, 1), corner(f, 2));
                [(b - a).angle_between(c - a), (a - b).angle_between(c - b), (b - c).angle_between(a - c)]
            })
            .collect();
        let mut vertex = vec![Vec3::ZERO; vertices.len()];
        for ((f, n), angle) in faces.iter().zip(&unit).zip(&angles) {
            if *n == Vec3::ZERO {
                continue;
            }
            for k in 0..3 {
                if let Some(v) = vertex.get_mut(f[k] as usize) {
                    *v += *n * angle[k];
                }
            }
        }
        drop(angles);
        // Half-edges keyed by their undirected edge, sorted (bucketed by the lower vertex) so
        // that the faces of an edge meet, in half-edge order.
        let half_edge = |h: usize| {
            let (f, k) = (&faces[h / 3], h % 3);
            let (a, b) = (f[k], f[(k + 1) % 3]);
            ((u64::from(a.min(b)) << 32) | u64::from(a.max(b)), h as u32)
        };
        let half = sorted_by_buckets(faces.len() * 3, half_edge, vertices.len(), |&(k, _)| (k >> 32) as usize);
        let mut edges = vec![[Vec3::ZERO; 3]; faces.len()];
        for group in half.chunk_by(|x, y| x.0 == y.0) {
            let sum: Vec3 = group.iter().map(|&(_, h)| unit[h as usize / 3]).sum();
            for &(_, h) in group {
                edges[h as usize / 3][h as usize % 3] = sum;
            }
        }
        Self { faces: unit, vertices: vertex, edges }
    }
}

impl MeshSdf {
    /// Indexes `mesh` (a BVH, and pseudo-normals beside it). The mesh should be closed,
    /// manifold and outward-oriented, otherwise signs are unreliable near its defects.
    pub fn new(mesh: &Mesh) -> Result<Self, SdfError> {
        if mesh.faces.is_empty() {
            return Err(SdfError::Empty);
        }
        if let Some(f) = mesh.faces.iter().position(|f| f.iter().any(|&v| v as usize >= mesh.vertices.len())) {
            return Err(SdfError::Build(format!(
                "face {f} names a vertex beyond the {} vertices",
                mesh.vertices.len()
            )));
        }
        let (bvh, normals) = rayon::join(
            || TriangleBvh::new(&mesh.vertices, &mesh.faces),
            || PseudoNormals::new(&mesh.vertices, &mesh.faces),
        );
        if bvh.is_empty() {
            return Err(SdfError::Build("every face has a non-finite corner".into()));
        }
        Ok(Self { bvh, faces: mesh.faces.clone(), normals })
    }

    /// The closest point within `max_dist_m` and whether `p` is inside (behind the
    /// pseudo-normal of the feature it projects to).
    fn project(&self, p: Vec3, max_dist_m: f32) -> Option<(Vec3, bool)> {
        let c = self.bvh.closest_within(p, max_dist_m)?;
        let face = c.face as usize;
        let normal = match c.feature {
            Feature::Face => *self.normals.faces.get(face)?,
            Feature::Edge(k) => self.normals.edges.get(face)?[k as usize],
            Feature::Vertex(k) => *self.normals.vertices.get(*self.faces.get(face)?.get(k as usize)? as usize)?,
        };
        Some((c.point, (p - c.point).dot(normal) <= 0.0))
    }

    /// Signed distance at `p`, negative inside.
    pub fn signed_distance(&self, p: Vec3) -> f32 {
        self.signed_distance_within(p, f32::MAX).unwrap_or(f32::NAN)
    }

    /// Signed distance at `p` when the surface is within `max_dist_m`, else `None`. Much faster
    /// than [`Self::signed_distance`] far from the surface.
    pub fn signed_distance_within(&self, p: Vec3, max_dist_m: f32) -> Option<f32> {
        let (q, inside) = self.project(p, max_dist_m)?;
        Some(signed((q - p).length(), inside))
    }

    /// Signed distance at `p` and the closest surface point, when the surface is within
    /// `max_dist_m` (else `None`). The point bounds the next query near `p`: the distance from
    /// there to it is at most this distance plus the gap, and usually much less.
    pub fn signed_distance_and_point_within(&self, p: Vec3, max_dist_m: f32) -> Option<(f32, Vec3)> {
        let (q, inside) = self.project(p, max_dist_m)?;
        Some((signed((q - p).length(), inside), q))
    }

    /// Closest surface point to `p` and whether `p` is inside (`(p, false)` for a non-finite
    /// `p`).
    pub fn closest_point(&self, p: Vec3) -> (Vec3, bool) {
        self.project(p, f32::MAX).unwrap_or((p, false))
    }

    /// Whether `p` is inside the mesh.
    pub fn contains(&self, p: Vec3) -> bool {
        self.closest_point(p).1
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

fn signed(d: f32, inside: bool) -> f32 {
    if inside {
        -d
    } else {
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::marching_cubes::marching_cubes;
    use rand::{Rng, SeedableRng};

    /// Distances and signs equal parry's (`TriMeshFlags::ORIENTED`, its own BVH, projection
    /// and pseudo-normals) on a coarse non-convex mesh, where many points project to edges and
    /// vertices: distances up to rounding, signs wherever the point is not on the surface.
    #[test]
    fn signs_and_distances_equal_parrys_oriented_mesh() {
        use parry3d::query::{PointQuery, PointQueryWithLocation};
        use parry3d::shape::{TriMesh, TriMeshFlags, TrianglePointLocation};
        let field = |p: Vec3| {
            let a = (p - Vec3::new(-0.04, 0.0, 0.0)).length() - 0.06;
            let b = (p - Vec3::new(0.05, 0.01, 0.0)).length() - 0.05;
            let torus = Vec3::new(Vec3::new(p.x, 0.0, p.z).length() - 0.07, p.y + 0.05, 0.0).length() - 0.02;
            a.min(b).min(torus)
        };
        let spec = GridSpec::covering(Vec3::splat(-0.13), Vec3::splat(0.13), 0.012, 2);
        let m = marching_cubes(&ScalarGrid::from_fn(spec, field), 0.0);
        let ours = MeshSdf::new(&m).unwrap();
        let parry = TriMesh::with_flags(m.vertices.clone(), m.faces.clone(), TriMeshFlags::ORIENTED).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let (mut edges_or_vertices, mut inside) = (0, 0);
        for i in 0..20_000 {
            let p = if i % 2 == 0 {
                Vec3::new(rng.random_range(-0.15..0.15), rng.random_range(-0.15..0.15), rng.random_range(-0.15..0.15))
            } else {
                // Near the surface: a vertex plus a small offset.
                let v = m.vertices[rng.random_range(0..m.vertices.len())];
                v + Vec3::new(
                    rng.random_range(-0.01..0.01),
                    rng.random_range(-0.01..0.01),
                    rng.random_range(-0.01..0.01),
                )
            };
            let (proj, (_, loc)) = parry.project_local_point_and_get_location(p, false);
            if !matches!(loc, TrianglePointLocation::OnFace(..)) {
                edges_or_vertices += 1;
            }
            let d = (proj.point - p).length();
            let expected = if proj.is_inside { -d } else { d };
            let got = ours.signed_distance(p);
            assert!((got.abs() - d).abs() < 1e-7, "at {p}: {got} vs parry {expected} ({loc:?})");
            if d > 1e-6 {
                assert_eq!(got < 0.0, proj.is_inside, "sign at {p}: {got} vs parry {expected} ({loc:?})");
                assert_eq!(ours.contains(p), proj.is_inside);
            }
            inside += usize::from(proj.is_inside);
        }
        assert!(edges_or_vertices > 2000, "only {edges_or_vertices} points met an edge or a vertex");
        assert!(inside > 1000, "only {inside} points inside");
        assert!(PointQuery::project_local_point(&parry, Vec3::NAN, false).point.is_nan());
        assert!(ours.signed_distance(Vec3::NAN).is_nan());
    }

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
