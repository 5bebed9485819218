//! What keeps strands outside the bust: a signed-distance function with its gradient.

use glam::Vec3;
use hairtool_geometry::grid::ScalarGrid;

/// A signed distance (negative inside) to the body that strands must not enter.
pub trait Collider: Sync {
    fn distance(&self, p: Vec3) -> f32;

    /// Outward direction at `p` (unit, or zero where undefined).
    fn normal(&self, p: Vec3) -> Vec3 {
        let h = 1e-3;
        let g = Vec3::new(
            self.distance(p + Vec3::X * h) - self.distance(p - Vec3::X * h),
            self.distance(p + Vec3::Y * h) - self.distance(p - Vec3::Y * h),
            self.distance(p + Vec3::Z * h) - self.distance(p - Vec3::Z * h),
        );
        g.normalize_or_zero()
    }
}

/// A collider given by a closure, e.g. the procedural bust's analytic SDF.
pub struct AnalyticCollider<F: Fn(Vec3) -> f32 + Sync>(pub F);

impl<F: Fn(Vec3) -> f32 + Sync> Collider for AnalyticCollider<F> {
    fn distance(&self, p: Vec3) -> f32 {
        (self.0)(p)
    }
}

/// A collider sampled on a grid (the SDF of a bust mesh), trilinearly interpolated.
pub struct GridCollider(pub ScalarGrid);

impl Collider for GridCollider {
    fn distance(&self, p: Vec3) -> f32 {
        self.0.sample(p)
    }

    fn normal(&self, p: Vec3) -> Vec3 {
        self.0.gradient(p).normalize_or_zero()
    }
}

/// Why a bust mesh cannot be made a collider.
#[derive(Debug, thiserror::Error)]
pub enum ColliderError {
    #[error("the bust has no vertices")]
    Empty,
    #[error("indexing the bust for distance queries: {0}")]
    Index(#[from] hairtool_geometry::sdf::SdfError),
}

/// The collider of a bust: the analytic SDF of the procedural bust (`procedural`), or a
/// narrow-band SDF grid (2 mm cells, ±2 cm band, 4 cm margin) of a mesh.
pub fn collider_for(bust: &hairtool_geometry::Mesh, procedural: bool) -> Result<Box<dyn Collider>, ColliderError> {
    if procedural {
        return Ok(Box::new(AnalyticCollider(hairtool_geometry::bust::bust_sdf)));
    }
    let sdf = hairtool_geometry::sdf::MeshSdf::new(bust)?;
    let (lo, hi) = bust.bounds().ok_or(ColliderError::Empty)?;
    let spec = hairtool_geometry::grid::GridSpec::covering(lo - Vec3::splat(0.04), hi + Vec3::splat(0.04), 0.002, 1);
    Ok(Box::new(GridCollider(sdf.to_grid_narrow_band(spec, 0.02))))
}

/// `n` roots from given positions (e.g. HairStep's `roots10k.obj`): a seeded subset, or all of
/// them plus jittered copies (3 mm, moved back onto the surface) when there are fewer; normals
/// from the collider. `Err` names the first unusable position.
pub fn roots_from_points(
    points: &[Vec3],
    n: usize,
    seed: u64,
    collider: &dyn Collider,
) -> Result<hairtool_geometry::bust::Roots, String> {
    use rand::seq::SliceRandom;
    use rand::{Rng, SeedableRng};
    if points.is_empty() {
        return Err("no root positions".into());
    }
    if let Some(i) = points.iter().position(|p| !p.is_finite()) {
        return Err(format!("root {i} is not finite"));
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x5EED);
    let mut order: Vec<usize> = (0..points.len()).collect();
    order.shuffle(&mut rng);
    let mut roots = hairtool_geometry::bust::Roots::default();
    for k in 0..n {
        let mut p = points[order[k % order.len()]];
        if k >= order.len() {
            p += Vec3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0))
                * 0.003;
            p -= collider.normal(p) * collider.distance(p);
        }
        roots.positions.push(p);
        roots.normals.push(collider.normal(p));
    }
    Ok(roots)
}
