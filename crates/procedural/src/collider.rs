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
