//! Fibonacci-sphere orientation anchors and the nearest-anchor lookup (the orientation bins
//! of SPEC section 2, step 7).
//!
//! [`fibonacci_sphere`] places `n` near-uniform unit directions exactly like the Python
//! reference (`i + 0.5`, `φ = acos(1 − 2i/n)`, `θ = π(1 + √5)·i`, computed in f64).
//! [`nearest_anchor`] is the definition (argmax of the dot product, first index on ties);
//! [`AnchorLookup`] gives the same answer faster through a cube-map table of candidate
//! anchors per texel, conservative by construction (see [`AnchorLookup::new`]).

use glam::{DVec3, Vec3};

/// `n` unit directions on a Fibonacci spiral, as in the peer (`synth_peer.py: fibonacci`).
pub fn fibonacci_sphere(n: usize) -> Vec<Vec3> {
    let golden = std::f64::consts::PI * (1.0 + 5f64.sqrt());
    (0..n)
        .map(|k| {
            let i = k as f64 + 0.5;
            let phi = (1.0 - 2.0 * i / n as f64).acos();
            let theta = golden * i;
            let d = DVec3::new(theta.cos() * phi.sin(), theta.sin() * phi.sin(), phi.cos());
            d.as_vec3()
        })
        .collect()
}

/// Index of the anchor with the largest dot product with `o` (the first one on ties; 0 when
/// `anchors` is empty or `o` is zero/NaN). Brute force over all anchors: the definition.
pub fn nearest_anchor(o: Vec3, anchors: &[Vec3]) -> u16 {
    let mut best = 0usize;
    let mut best_dot = f32::NEG_INFINITY;
    for (i, a) in anchors.iter().enumerate() {
        let d = o.dot(*a);
        if d > best_dot {
            best_dot = d;
            best = i;
        }
    }
    best as u16
}

/// Texels per cube face edge of [`AnchorLookup`] tables.
const FACE_TEXELS: usize = 16;

/// Angular slack (radians) added to the candidate bound, far above f32 rounding of the
/// angles involved (~1e-6 rad).
const CANDIDATE_SLACK_RAD: f64 = 1e-3;

/// Nearest-anchor lookup through a cube map: every texel of the 6 faces lists the anchors that
/// can be nearest to some direction inside it; a query tests only those. Returns exactly what
/// [`nearest_anchor`] returns (same f32 dot products, same first-index tie rule).
#[derive(Debug, Clone)]
pub struct AnchorLookup {
    anchors: Vec<Vec3>,
    /// Texel `t` lists `candidates[offsets[t]..offsets[t + 1]]`, ascending anchor indices.
    offsets: Vec<u32>,
    candidates: Vec<u16>,
}

/// Cube face and texel coordinates of a direction: face = dominant axis and sign, `(u, v)` the
/// other two coordinates divided by the dominant one, in `[-1, 1]`.
#[inline]
fn face_uv(d: Vec3) -> (usize, f32, f32) {
    let a = d.abs();
    if a.x >= a.y && a.x >= a.z {
        (if d.x >= 0.0 { 0 } else { 1 }, d.y / a.x, d.z / a.x)
    } else if a.y >= a.z {
        (if d.y >= 0.0 { 2 } else { 3 }, d.x / a.y, d.z / a.y)
    } else {
        (if d.z >= 0.0 { 4 } else { 5 }, d.x / a.z, d.y / a.z)
    }
}

/// The direction of face `face` at face coordinates `(u, v)` (inverse of [`face_uv`]).
fn face_direction(face: usize, u: f64, v: f64) -> DVec3 {
    let s = if face.is_multiple_of(2) { 1.0 } else { -1.0 };
    match face / 2 {
        0 => DVec3::new(s, u, v),
        1 => DVec3::new(u, s, v),
        _ => DVec3::new(u, v, s),
    }
    .normalize()
}

#[inline]
fn texel_of(u: f32) -> usize {
    (((u + 1.0) * 0.5 * FACE_TEXELS as f32) as usize).min(FACE_TEXELS - 1)
}

impl AnchorLookup {
    /// Builds the table. For texel centre direction `c` with angular radius `ρ` (the largest
    /// angle from `c` to the texel's corners and edge midpoints; the texel is a small convex
    /// spherical quad) and `b` the anchor nearest to `c`, any direction `d` of the texel has
    /// `angle(d, a) ≥ angle(c, a) − ρ` and `angle(d, b) ≤ angle(c, b) + ρ`, so only anchors
    /// with `angle(c, a) ≤ angle(c, b) + 2ρ` can be nearest to `d`; those (plus a slack of
    /// `CANDIDATE_SLACK_RAD`, 10⁻³ rad) are the texel's candidates.
    pub fn new(anchors: &[Vec3]) -> Self {
        let n_texels = 6 * FACE_TEXELS * FACE_TEXELS;
        let mut offsets = Vec::with_capacity(n_texels + 1);
        let mut candidates = Vec::new();
        offsets.push(0u32);
        let dir64: Vec<DVec3> = anchors.iter().map(|a| a.as_dvec3().normalize_or_zero()).collect();
        let step = 2.0 / FACE_TEXELS as f64;
        for face in 0..6 {
            for tv in 0..FACE_TEXELS {
                for tu in 0..FACE_TEXELS {
                    let (u0, v0) = (-1.0 + tu as f64 * step, -1.0 + tv as f64 * step);
                    let c = face_direction(face, u0 + 0.5 * step, v0 + 0.5 * step);
                    let mut rho = 0.0f64;
                    for (du, dv) in
                        [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0), (0.5, 0.0), (0.0, 0.5), (1.0, 0.5), (0.5, 1.0)]
                    {
                        let p = face_direction(face, u0 + du * step, v0 + dv * step);
                        rho = rho.max(c.dot(p).clamp(-1.0, 1.0).acos());
                    }
                    let angle = |a: &DVec3| c.dot(*a).clamp(-1.0, 1.0).acos();
                    let nearest = dir64.iter().map(angle).fold(f64::INFINITY, f64::min);
                    let bound = nearest + 2.0 * rho + CANDIDATE_SLACK_RAD;
                    candidates
                        .extend(dir64.iter().enumerate().filter(|(_, a)| angle(a) <= bound).map(|(i, _)| i as u16));
                    offsets.push(candidates.len() as u32);
                }
            }
        }
        Self { anchors: anchors.to_vec(), offsets, candidates }
    }

    /// The anchors the table was built from.
    pub fn anchors(&self) -> &[Vec3] {
        &self.anchors
    }

    /// Mean number of candidates per texel (the work per lookup).
    pub fn mean_candidates(&self) -> f64 {
        self.candidates.len() as f64 / (self.offsets.len() - 1).max(1) as f64
    }

    /// Same as [`nearest_anchor`]`(o, self.anchors())`.
    #[inline]
    pub fn nearest(&self, o: Vec3) -> u16 {
        if !o.is_finite() || o == Vec3::ZERO {
            return nearest_anchor(o, &self.anchors);
        }
        let (face, u, v) = face_uv(o);
        let t = (face * FACE_TEXELS + texel_of(v)) * FACE_TEXELS + texel_of(u);
        let (a, b) = (self.offsets[t] as usize, self.offsets[t + 1] as usize);
        let mut best = 0u16;
        let mut best_dot = f32::NEG_INFINITY;
        for &i in &self.candidates[a..b] {
            let d = o.dot(self.anchors[i as usize]);
            if d > best_dot {
                best_dot = d;
                best = i;
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Uniform random unit vectors (normalised Gaussians).
    fn random_directions(n: usize, seed: u64) -> Vec<Vec3> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut out = Vec::with_capacity(n);
        while out.len() < n {
            let v = Vec3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
            let l = v.length();
            if l > 1e-3 && l <= 1.0 {
                out.push(v / l);
            }
        }
        out
    }

    #[test]
    fn anchors_are_unit_and_match_the_peer_formula() {
        let a = fibonacci_sphere(64);
        assert_eq!(a.len(), 64);
        assert!(a.iter().all(|v| (v.length() - 1.0).abs() < 1e-6));
        // First anchor of the peer: i = 0.5, φ = acos(1 − 1/64), θ = π(1+√5)/2.
        let phi = (1.0f64 - 1.0 / 64.0).acos();
        let theta = std::f64::consts::PI * (1.0 + 5f64.sqrt()) * 0.5;
        let want = Vec3::new((theta.cos() * phi.sin()) as f32, (theta.sin() * phi.sin()) as f32, phi.cos() as f32);
        assert!((a[0] - want).length() < 1e-7);
        assert!((a[63].z - (1.0 - 127.0 / 64.0)).abs() < 1e-6);
    }

    /// Bound on the ratio of the largest to the smallest Voronoi cell area of 64 Fibonacci
    /// anchors, estimated with 1 M uniform directions (measured 1.16; counting noise ≈ 1 %).
    const MAX_CELL_AREA_RATIO: f64 = 1.3;

    #[test]
    fn voronoi_cells_are_near_uniform() {
        let anchors = fibonacci_sphere(64);
        let mut count = vec![0usize; anchors.len()];
        for d in random_directions(1_000_000, 7) {
            count[nearest_anchor(d, &anchors) as usize] += 1;
        }
        let (lo, hi) = (*count.iter().min().unwrap(), *count.iter().max().unwrap());
        let ratio = hi as f64 / lo as f64;
        eprintln!("fibonacci 64: cell area max/min = {ratio:.3}");
        assert!(ratio < MAX_CELL_AREA_RATIO, "{ratio}");
    }

    #[test]
    fn lookup_equals_brute_force() {
        for n in [1, 2, 7, 64, 300] {
            let anchors = fibonacci_sphere(n);
            let lookup = AnchorLookup::new(&anchors);
            for d in random_directions(100_000, n as u64) {
                assert_eq!(lookup.nearest(d), nearest_anchor(d, &anchors), "n = {n}, d = {d:?}");
            }
            // Cube edges and corners, axis directions, zero and non-unit inputs.
            for d in [Vec3::X, Vec3::NEG_Y, Vec3::ONE, Vec3::new(1.0, 1.0, 0.0), Vec3::ZERO, Vec3::new(0.0, 3.0, -2.0)]
            {
                assert_eq!(lookup.nearest(d), nearest_anchor(d, &anchors));
            }
            if n == 64 {
                eprintln!("lookup candidates per texel: {:.2}", lookup.mean_candidates());
            }
        }
    }
}
