//! What the latent optimisation fits (SPEC §4 step 3): the signed distance of the surface at
//! random points, the lifted orientations `O_proj`, the labels `C_proj` (all in the bust
//! frame). The optimisation itself is `hairtool_doae::optimise`.

use glam::Vec3;
use hairtool_geometry::sampling::sample_surface;
use hairtool_geometry::sdf::MeshSdf;
use hairtool_geometry::Mesh;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// Points with their signed distance to the surface, drawn once; each iteration takes a subset.
/// Half lie near the surface (Gaussian offsets of 5 mm and 20 mm), half uniformly in the
/// surface's box padded by 5 cm.
pub struct SdfPool {
    pub points: Vec<Vec3>,
    pub sdf: Vec<f32>,
}

impl SdfPool {
    pub fn new(surface: &Mesh, sdf: &MeshSdf, n: usize, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let near = n / 2;
        let mut points = sample_surface(surface, near, &mut rng);
        for (i, p) in points.iter_mut().enumerate() {
            let sigma = if i % 2 == 0 { 0.005 } else { 0.02 };
            *p += sigma * Vec3::new(gaussian(&mut rng), gaussian(&mut rng), gaussian(&mut rng));
        }
        if let Some((lo, hi)) = surface.bounds() {
            let (lo, hi) = (lo - Vec3::splat(0.05), hi + Vec3::splat(0.05));
            for _ in near..n {
                points.push(lo + (hi - lo) * Vec3::new(rng.random(), rng.random(), rng.random()));
            }
        }
        let sdf_values = points.par_iter().map(|&p| sdf.signed_distance(p)).collect();
        Self { points, sdf: sdf_values }
    }
}

/// A standard normal sample (Box–Muller).
fn gaussian(rng: &mut ChaCha8Rng) -> f32 {
    let u1: f32 = rng.random::<f32>().max(1e-12);
    let u2: f32 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}

/// The lifted labels, in the bust frame.
#[derive(Debug, Clone, Default)]
pub struct Observations {
    /// Points with a target orientation (root → tip) and its weight (1, or more for strokes).
    pub orientation_points: Vec<Vec3>,
    pub orientations: Vec<Vec3>,
    pub orientation_weights: Vec<f32>,
    /// Points with a hair / not-hair label.
    pub label_points: Vec<Vec3>,
    pub label_is_hair: Vec<bool>,
}

impl Observations {
    /// Applies a similarity (points) and its rotation (directions).
    pub fn transformed(mut self, point: impl Fn(Vec3) -> Vec3, direction: impl Fn(Vec3) -> Vec3) -> Self {
        for p in self.orientation_points.iter_mut().chain(self.label_points.iter_mut()) {
            *p = point(*p);
        }
        for o in &mut self.orientations {
            *o = direction(*o).normalize_or_zero();
        }
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hairtool_geometry::grid::{GridSpec, ScalarGrid};
    use hairtool_geometry::marching_cubes::marching_cubes;

    /// The pool's distances are the mesh's signed distances (brute force on a sphere: |p − c| −
    /// r within the meshing error); half the points lie near the surface.
    #[test]
    fn sdf_pool_matches_the_sphere() {
        let c = Vec3::new(0.0, 1.7, 0.0);
        let field =
            ScalarGrid::from_fn(GridSpec::covering(c - Vec3::splat(0.12), c + Vec3::splat(0.12), 0.004, 2), |p| {
                (p - c).length() - 0.1
            });
        let sphere = marching_cubes(&field, 0.0);
        let sdf = MeshSdf::new(&sphere).expect("sdf");
        let pool = SdfPool::new(&sphere, &sdf, 2000, 3);
        assert_eq!((pool.points.len(), pool.sdf.len()), (2000, 2000));
        for (p, d) in pool.points.iter().zip(&pool.sdf) {
            assert!((d - ((*p - c).length() - 0.1)).abs() < 2e-3, "{p} {d}");
        }
        let near = pool.sdf.iter().filter(|d| d.abs() < 0.06).count();
        assert!(near >= 1000, "{near}");
        // Same seed, same pool.
        assert_eq!(SdfPool::new(&sphere, &sdf, 2000, 3).sdf, pool.sdf);
    }

    #[test]
    fn observations_move_with_the_similarity() {
        let obs = Observations {
            orientation_points: vec![Vec3::X],
            orientations: vec![Vec3::Y],
            orientation_weights: vec![1.0],
            label_points: vec![Vec3::Z],
            label_is_hair: vec![true],
        };
        let moved = obs.transformed(|p| 2.0 * p + Vec3::X, |d| -d * 3.0);
        assert_eq!(moved.orientation_points, vec![Vec3::new(3.0, 0.0, 0.0)]);
        assert_eq!(moved.label_points, vec![Vec3::new(1.0, 0.0, 2.0)]);
        assert_eq!(moved.orientations, vec![-Vec3::Y]);
    }
}
