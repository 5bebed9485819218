//! The built-in procedural bust: head, neck and shoulders in the USC-HairSalon frame, with a
//! scalp region and seeded root sampling.
//!
//! The shape is an analytic signed-distance function (smooth union of ellipsoids and an
//! elliptic neck, cut flat below the shoulders) meshed with [`marching_cubes`], so the mesh is
//! closed, manifold and outward-oriented by construction. Its proportions follow the USC bust
//! (`head_model.obj`): crown at y ≈ 1.887 m, head ±0.097 m wide (±0.115 m with the ears), back
//! of the head at z ≈ −0.12 m, nose tip at z ≈ 0.14 m. Unlike the USC bust it carries
//! shoulders (down to y = 1.42 m), so long hair has something to fall on.

use glam::Vec3;
use rand::{Rng, SeedableRng};

use crate::grid::{GridSpec, ScalarGrid};
use crate::marching_cubes::marching_cubes;
use crate::Mesh;

/// Centre of the cranium ellipsoid; the scalp region is measured around it.
pub const HEAD_CENTRE: Vec3 = Vec3::new(0.0, 1.775, -0.005);
const CRANIUM_RADII: Vec3 = Vec3::new(0.097, 0.112, 0.114);
const BOTTOM_Y: f32 = 1.42;

/// Approximate signed distance to the ellipsoid of centre `c` and radii `r`.
pub fn ellipsoid(p: Vec3, c: Vec3, r: Vec3) -> f32 {
    // Inigo Quilez's ellipsoid bound: exact on the surface, a good distance nearby.
    let q = p - c;
    let k0 = (q / r).length();
    let k1 = (q / (r * r)).length();
    if k1 == 0.0 {
        -r.min_element()
    } else {
        k0 * (k0 - 1.0) / k1
    }
}

/// An elliptic cylinder along y between `y0` and `y1`.
fn neck(p: Vec3, c: Vec3, rx: f32, rz: f32, y0: f32, y1: f32) -> f32 {
    let q = p - c;
    let k = Vec3::new(q.x / rx, 0.0, q.z / rz).length();
    let radial = (k - 1.0) * rx.min(rz);
    let vertical = (y0 - p.y).max(p.y - y1);
    radial.max(vertical)
}

/// Polynomial smooth minimum with blend radius `k`.
fn smin(a: f32, b: f32, k: f32) -> f32 {
    let h = (k - (a - b).abs()).max(0.0) / k;
    a.min(b) - h * h * k * 0.25
}

/// Signed distance (approximate away from the surface, metres) to the procedural bust.
pub fn bust_sdf(p: Vec3) -> f32 {
    let cranium = ellipsoid(p, HEAD_CENTRE, CRANIUM_RADII);
    let face = ellipsoid(p, Vec3::new(0.0, 1.69, 0.035), Vec3::new(0.072, 0.085, 0.085));
    let nose = ellipsoid(p, Vec3::new(0.0, 1.715, 0.118), Vec3::new(0.014, 0.028, 0.022));
    let ear_l = ellipsoid(p, Vec3::new(0.097, 1.735, -0.005), Vec3::new(0.018, 0.032, 0.022));
    let ear_r = ellipsoid(p, Vec3::new(-0.097, 1.735, -0.005), Vec3::new(0.018, 0.032, 0.022));
    let neck = neck(p, Vec3::new(0.0, 0.0, -0.015), 0.056, 0.06, 1.45, 1.70);
    let torso = ellipsoid(p, Vec3::new(0.0, 1.47, -0.01), Vec3::new(0.20, 0.09, 0.11));
    let head = smin(smin(cranium, face, 0.04), nose, 0.015);
    let head = smin(smin(head, ear_l, 0.01), ear_r, 0.01);
    let body = smin(smin(head, neck, 0.03), torso, 0.05);
    body.max(BOTTOM_Y - p.y)
}

/// Bounds `(min, max)` of the procedural bust, with a little slack.
pub fn bust_bounds() -> (Vec3, Vec3) {
    (Vec3::new(-0.21, BOTTOM_Y - 0.005, -0.13), Vec3::new(0.21, 1.895, 0.15))
}

/// Meshes the procedural bust at `cell_mm` (4 mm gives about 60 k triangles).
pub fn procedural_bust(cell_mm: f32) -> Mesh {
    let (lo, hi) = bust_bounds();
    let spec = GridSpec::covering(lo, hi, cell_mm / 1000.0, 2);
    marching_cubes(&ScalarGrid::from_fn(spec, bust_sdf), 0.0)
}

/// Whether a point on (or near) a bust in the USC frame lies in the scalp region: above a
/// hairline that runs from y = 1.81 m at the forehead through 1.77 m above the ears to 1.69 m
/// at the nape, and on the cranium rather than the neck or face.
pub fn is_scalp(p: Vec3) -> bool {
    let q = p - HEAD_CENTRE;
    let azimuth = q.x.atan2(q.z); // 0 at the face (+z), ±π at the back
    let c = azimuth.cos();
    let hairline = if c >= 0.0 { 1.77 + 0.04 * c } else { 1.77 + 0.08 * c };
    let on_cranium = (q / CRANIUM_RADII).length() > 0.85;
    p.y > hairline && on_cranium
}

/// Hair roots: positions on the scalp and the outward surface normal there.
#[derive(Debug, Clone, Default)]
pub struct Roots {
    pub positions: Vec<Vec3>,
    pub normals: Vec<Vec3>,
}

/// Samples `n` roots uniformly by area over the faces of `mesh` whose centroid satisfies
/// `in_region`, seeded. Returns no roots when the region is empty.
pub fn sample_roots(mesh: &Mesh, n: usize, seed: u64, in_region: impl Fn(Vec3) -> bool) -> Roots {
    let mut faces = Vec::new();
    let mut cumulative = Vec::new();
    let mut total = 0.0f64;
    for f in 0..mesh.faces.len() {
        let [a, b, c] = mesh.triangle(f);
        if in_region((a + b + c) / 3.0) {
            total += 0.5 * mesh.face_normal_scaled(f).length() as f64;
            faces.push(f);
            cumulative.push(total);
        }
    }
    let mut roots = Roots::default();
    if faces.is_empty() || total <= 0.0 {
        return roots;
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    for _ in 0..n {
        let u = rng.random::<f64>() * total;
        let slot = cumulative.partition_point(|&c| c < u).min(faces.len() - 1);
        let f = faces[slot];
        let [a, b, c] = mesh.triangle(f);
        let (mut s, mut t) = (rng.random::<f32>(), rng.random::<f32>());
        if s + t > 1.0 {
            (s, t) = (1.0 - s, 1.0 - t);
        }
        roots.positions.push(a + (b - a) * s + (c - a) * t);
        roots.normals.push(mesh.face_normal_scaled(f).normalize_or_zero());
    }
    roots
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    #[test]
    fn procedural_bust_is_closed_outward_and_usc_sized() {
        let m = procedural_bust(4.0);
        let mut count: HashMap<(u32, u32), i32> = HashMap::new();
        for f in &m.faces {
            for e in 0..3 {
                *count.entry((f[e], f[(e + 1) % 3])).or_default() += 1;
            }
        }
        assert!(count.iter().all(|(&(a, b), &n)| n == 1 && count.get(&(b, a)) == Some(&1)));
        assert!(m.signed_volume() > 0.0);
        let (lo, hi) = m.bounds().unwrap();
        assert!((hi.y - 1.887).abs() < 0.005, "crown at {}", hi.y);
        assert!((lo.z + 0.12).abs() < 0.01 && (hi.z - 0.14).abs() < 0.01, "depth {lo} {hi}");
        let v = m.vertices.len() as i64;
        let f = m.faces.len() as i64;
        assert_eq!(v - f * 3 / 2 + f, 2, "genus 0");
        let report = crate::topology::TopologyReport::of(&m);
        assert_eq!(report.degenerate_faces, 0, "no zero-area faces");
        assert!(report.is_closed() && report.is_manifold() && report.is_oriented_outward());
    }

    #[test]
    fn roots_lie_on_the_scalp() {
        let m = procedural_bust(4.0);
        let r = sample_roots(&m, 2000, 3, is_scalp);
        assert_eq!(r.positions.len(), 2000);
        for (p, n) in r.positions.iter().zip(&r.normals) {
            assert!(bust_sdf(*p).abs() < 0.002);
            assert!(p.y > 1.68);
            assert!((n.length() - 1.0).abs() < 1e-3);
            assert!(n.dot(*p - HEAD_CENTRE) > 0.0, "normal points out of the head");
        }
        let again = sample_roots(&m, 2000, 3, is_scalp);
        assert_eq!(r.positions, again.positions, "seeded");
    }
}
