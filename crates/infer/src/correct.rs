//! Surface-guided orientation correction (paper Algorithm 1, SPEC §4 step 5).
//!
//! Hair grows along the surface it lies on, so near the input mesh `M_input` the decoded
//! orientation should lie in the mesh's tangent plane. For every hair sample `(x, o)` of the
//! field whose closest point `x̂` on the mesh is at distance `d ≤ ε_d`:
//!
//! ```text
//! o_proj = (o − (o·n̂) n̂) / |o − (o·n̂) n̂|          (o projected onto the tangent plane)
//! w      = 1 / (1 + α d),   α = (1/w_min − 1) / ε_d  (so w = 1 at d = 0, w = w_min at d = ε_d)
//! o*     = normalise(w · o_proj + (1 − w) · o)
//! ```
//!
//! The blend goes the paper's way: `w` weighs the **projected** orientation, so a sample on
//! the surface becomes fully tangent and one at `ε_d` keeps 90 % of its own direction
//! (`w_min = 0.1`). Beyond `ε_d` the sample is left exactly as it is (the paper's step from
//! `w_min` to 0 at `ε_d` is kept). Since `o_proj · o = |o − (o·n̂)n̂| ≥ 0` the blend never
//! cancels. A sample whose orientation is along the normal (`|o − (o·n̂)n̂| < 1e-4`) has no
//! tangent direction to move to and is left unchanged (counted as `degenerate`).
//!
//! **Normals.** The normal used is the unit gradient of the distance to the mesh, which is
//! exactly `(x − x̂) / |x − x̂|` for the closest point `x̂` that parry returns — on a face that is
//! the face normal, on an edge or a vertex it is the direction a smooth surface would have
//! there (no per-feature normal lookup needed). The sign does not matter: only the component
//! along the normal is removed. For samples closer than half a voxel to the mesh, where that
//! direction is undefined (on the surface) or is the normal of one, possibly sliver, facet
//! (marching-cubes and LRM meshes have many), the gradient of the signed distance by central
//! differences (step half a voxel) is used instead: it averages the facets nearby.
//!
//! Samples are first rejected with the bounded query [`MeshSdf::signed_distance_within`]
//! (cheap far from the surface); only the ones within `ε_d` pay for the closest point.

use glam::Vec3;
use hairtool_geometry::sdf::MeshSdf;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::field::Field;

/// Parameters of [`correct_field`] (the paper's values by default).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CorrectionConfig {
    /// Distance threshold ε_d: samples farther from the mesh are not touched.
    pub epsilon_mm: f32,
    /// Blend weight of the projected orientation at `d = ε_d` (1 at `d = 0`).
    pub w_min: f32,
}

impl Default for CorrectionConfig {
    fn default() -> Self {
        Self { epsilon_mm: 16.0, w_min: 0.1 }
    }
}

impl CorrectionConfig {
    /// The scaling factor α (per metre) of `w = 1 / (1 + α d)`, chosen so `w(ε_d) = w_min`.
    pub fn alpha_per_m(&self) -> f32 {
        let eps_m = self.epsilon_mm / 1000.0;
        if eps_m <= 0.0 || self.w_min <= 0.0 {
            return 0.0;
        }
        (1.0 / self.w_min.min(1.0) - 1.0) / eps_m
    }

    /// Blend weight of the projected orientation at distance `d_m` from the surface
    /// (`1` at the surface, `w_min` at `ε_d`); `0` beyond `ε_d` (the sample is not corrected).
    pub fn blend_weight(&self, d_m: f32) -> f32 {
        if d_m > self.epsilon_mm / 1000.0 {
            0.0
        } else {
            1.0 / (1.0 + self.alpha_per_m() * d_m.max(0.0))
        }
    }
}

/// What [`correct_field`] did.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CorrectionReport {
    /// Hair samples of the field.
    pub hair_samples: usize,
    /// Hair samples within ε_d of the mesh (corrected, including the degenerate ones).
    pub within_epsilon: usize,
    /// Of those, samples whose orientation was along the normal (left unchanged).
    pub degenerate: usize,
    /// Mean angle between the orientation before and after, over the samples within ε_d
    /// (degenerate ones count as 0°).
    pub mean_angle_change_deg: f32,
    /// Largest angle change.
    pub max_angle_change_deg: f32,
    /// Mean distance to the mesh of the corrected samples.
    pub mean_distance_mm: f32,
}

/// Surface normal (unit, either sign) at `x` whose closest mesh point is `closest`, `h_m`
/// apart from the surface or more: the distance gradient `(x − x̂)/|x − x̂|`. Closer than
/// `h_m`, that direction is the normal of the single facet under `x`, which on meshes with
/// sliver triangles (marching cubes, LRM output) is off by degrees; there the gradient of
/// the signed distance by central differences of step `h_m` is used, which averages the
/// facets within `h_m`.
fn surface_normal(surface: &MeshSdf, x: Vec3, closest: Vec3, h_m: f32, reach_m: f32) -> Vec3 {
    let v = x - closest;
    let len = v.length();
    if len >= h_m {
        return v / len;
    }
    let s = |p: Vec3| surface.signed_distance_within(p, reach_m).unwrap_or_else(|| surface.signed_distance(p));
    let g = Vec3::new(
        s(x + Vec3::X * h_m) - s(x - Vec3::X * h_m),
        s(x + Vec3::Y * h_m) - s(x - Vec3::Y * h_m),
        s(x + Vec3::Z * h_m) - s(x - Vec3::Z * h_m),
    );
    let n = g.normalize_or_zero();
    if n == Vec3::ZERO && len > 0.0 {
        v / len
    } else {
        n
    }
}

/// Corrected orientation of `o` (unit) at distance `d_m` with surface normal `n` (unit), or
/// `None` when `o` is along `n` (no tangent direction).
pub fn correct_orientation(o: Vec3, n: Vec3, d_m: f32, cfg: &CorrectionConfig) -> Option<Vec3> {
    let tangential = o - o.dot(n) * n;
    let len = tangential.length();
    if len < 1e-4 || !len.is_finite() {
        return None;
    }
    let o_proj = tangential / len;
    let w = cfg.blend_weight(d_m);
    let blended = w * o_proj + (1.0 - w) * o;
    Some(blended.normalize_or(o))
}

/// Applies Algorithm 1 to the hair samples of `field` in place (in parallel), with the
/// distances and normals of `surface` (the input mesh `M_input`). Non-hair samples and hair
/// samples farther than ε_d are not modified.
pub fn correct_field(field: &mut Field, surface: &MeshSdf, cfg: &CorrectionConfig) -> CorrectionReport {
    let eps_m = cfg.epsilon_mm / 1000.0;
    // Closer than half a voxel, normals come from central differences of that step.
    let h_m = 0.5 * field.grid.cell_m;
    let mut report = CorrectionReport { hair_samples: field.hair_count(), ..Default::default() };
    if eps_m <= 0.0 || field.is_empty() {
        return report;
    }
    let positions: Vec<Vec3> = (0..field.len()).map(|i| field.position(i)).collect();
    // Per sample: None (not within ε_d or not hair), Some((d, angle change or None if degenerate)).
    let outcome: Vec<Option<(f32, Option<f32>)>> = field
        .orientation
        .par_iter_mut()
        .zip(field.hair.par_iter())
        .zip(positions.par_iter())
        .map(|((o, &hair), &x)| {
            if !hair {
                return None;
            }
            surface.signed_distance_within(x, eps_m)?;
            let (closest, _) = surface.closest_point(x);
            let d = (x - closest).length();
            if d > eps_m {
                return None;
            }
            let n = surface_normal(surface, x, closest, h_m, 2.0 * h_m);
            match correct_orientation(*o, n, d, cfg) {
                Some(new) => {
                    let angle = o.dot(new).clamp(-1.0, 1.0).acos().to_degrees();
                    *o = new;
                    Some((d, Some(angle)))
                }
                None => Some((d, None)),
            }
        })
        .collect();
    let (mut angle_sum, mut dist_sum) = (0.0f64, 0.0f64);
    for (d, angle) in outcome.into_iter().flatten() {
        report.within_epsilon += 1;
        dist_sum += d as f64;
        match angle {
            Some(a) => {
                angle_sum += a as f64;
                report.max_angle_change_deg = report.max_angle_change_deg.max(a);
            }
            None => report.degenerate += 1,
        }
    }
    if report.within_epsilon > 0 {
        report.mean_angle_change_deg = (angle_sum / report.within_epsilon as f64) as f32;
        report.mean_distance_mm = (dist_sum / report.within_epsilon as f64 * 1000.0) as f32;
    }
    report
}
