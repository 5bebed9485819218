//! What the latent optimisation fits (SPEC §4 step 3): the signed distance of the surface at
//! random points, the lifted orientations `O_proj`, the labels `C_proj`.

use glam::Vec3;
use hairtool_doae::burn::tensor::{Device, Tensor, TensorData};
use hairtool_doae::loss::MaskedTargets;
use hairtool_geometry::sampling::sample_surface;
use hairtool_geometry::sdf::MeshSdf;
use hairtool_geometry::Mesh;
use rand::seq::index::sample;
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

/// How many queries of each kind one iteration draws.
#[derive(Debug, Clone, Copy)]
pub struct BatchSizes {
    pub sdf: usize,
    pub orientation: usize,
    pub label: usize,
}

/// One iteration's queries `[1, Q, 3]` and masked targets.
pub fn draw_batch(
    pool: &SdfPool,
    obs: &Observations,
    sizes: BatchSizes,
    rng: &mut ChaCha8Rng,
    device: &Device,
) -> (Tensor<3>, MaskedTargets) {
    let pick = |n: usize, k: usize, rng: &mut ChaCha8Rng| -> Vec<usize> {
        if n == 0 || k == 0 {
            Vec::new()
        } else if k <= n {
            sample(rng, n, k).into_vec()
        } else {
            (0..k).map(|_| rng.random_range(0..n)).collect()
        }
    };
    let s = pick(pool.points.len(), sizes.sdf, rng);
    let o = pick(obs.orientation_points.len(), sizes.orientation, rng);
    let l = pick(obs.label_points.len(), sizes.label, rng);
    let q = s.len() + o.len() + l.len();
    let mut points = Vec::with_capacity(q * 3);
    let mut sdf = Vec::with_capacity(q);
    let mut ori = Vec::with_capacity(q * 3);
    let mut class = Vec::with_capacity(q);
    let (mut ws, mut wo, mut wc) = (Vec::with_capacity(q), Vec::with_capacity(q), Vec::with_capacity(q));
    for &i in &s {
        points.extend(pool.points[i].to_array());
        sdf.push(pool.sdf[i]);
        ori.extend([0.0; 3]);
        class.push(0);
        ws.push(1.0);
        wo.push(0.0);
        wc.push(0.0);
    }
    for &i in &o {
        points.extend(obs.orientation_points[i].to_array());
        sdf.push(0.0);
        ori.extend(obs.orientations[i].to_array());
        class.push(1);
        ws.push(0.0);
        wo.push(obs.orientation_weights[i]);
        wc.push(0.0);
    }
    for &i in &l {
        points.extend(obs.label_points[i].to_array());
        sdf.push(0.0);
        ori.extend([0.0; 3]);
        class.push(u8::from(obs.label_is_hair[i]));
        ws.push(0.0);
        wo.push(0.0);
        wc.push(1.0);
    }
    let queries = Tensor::from_data(TensorData::new(points, [1, q.max(1), 3]), device);
    (queries, MaskedTargets::from_slices(&sdf, &ori, &class, &ws, &wo, &wc, device))
}
