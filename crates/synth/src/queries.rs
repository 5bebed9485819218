//! Supervision queries (SPEC section 2, step 7): where the trainer asks for signed distance,
//! and that signed distance to `M_surface`.
//!
//! [`query_points`] draws, like `synth_peer.py` and in its order: `query_near_fraction` of the
//! queries on the surface (area-weighted) plus a Gaussian offset — the first half with
//! `σ = near_sigma_mm[0]`, the rest with `near_sigma_mm[1]` —, then `query_box_fraction`
//! uniform in the dataset box, then the rest at random dense hair points plus a Gaussian
//! jitter of `hair_jitter_mm`. The counts are `floor(fraction · queries)` like the peer's
//! `int(0.4 * nq)`.
//!
//! [`signed_distances`] is the hot spot of synthesis (half a million points against a surface
//! of ~650 k triangles). The points are visited in Morton (Z-curve) order, in fixed chunks run
//! in parallel; within a chunk, the distance from the next point to the previous point's
//! closest surface point bounds its distance (at most the previous distance plus the gap, and
//! usually far less), so each BVH query but the first of a chunk is a bounded one, which prunes
//! most of the tree at once. The values are the exact distances either way.

use glam::Vec3;
use hairtool_geometry::sampling::SurfaceSampler;
use hairtool_geometry::sdf::MeshSdf;
use hairtool_geometry::spatial::{morton3, sort_keyed};
use hairtool_geometry::Mesh;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::config::SynthConfig;

/// Points per generator stream in [`query_points`]: chunk `c` of part `s` uses the ChaCha8
/// stream `(s << 40) | c` of the seed, so the points do not depend on the thread count.
const QUERY_CHUNK: usize = 8192;

/// Points per parallel chunk of [`signed_distances`] (each starts with an unbounded query).
const SDF_CHUNK: usize = 512;

/// How many queries of each kind [`query_points`] draws, in output order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct QueryCounts {
    /// Near the surface with `σ = near_sigma_mm[0]`.
    pub near_fine: usize,
    /// Near the surface with `σ = near_sigma_mm[1]`.
    pub near_coarse: usize,
    /// Uniform in the box.
    pub in_box: usize,
    /// Jittered dense hair points.
    pub hair: usize,
}

impl QueryCounts {
    /// The split of `cfg.queries`.
    pub fn of(cfg: &SynthConfig) -> Self {
        let n = cfg.queries;
        // The fractions as the decimals written in the config (0.7f32 is 0.69999998…): the
        // shortest f32 text parsed as f64, so 0.7 · 10 gives 7 like the peer's Python.
        let part = |f: f32| {
            let f = f.to_string().parse::<f64>().unwrap_or(f as f64).clamp(0.0, 1.0);
            ((f * n as f64).floor() as usize).min(n)
        };
        let near = part(cfg.query_near_fraction);
        let in_box = part(cfg.query_box_fraction).min(n - near);
        Self { near_fine: near / 2, near_coarse: near - near / 2, in_box, hair: n - near - in_box }
    }

    /// All queries.
    pub fn total(&self) -> usize {
        self.near_fine + self.near_coarse + self.in_box + self.hair
    }
}

/// A standard normal 3-vector (Box–Muller).
#[inline]
fn gauss3(r: &mut impl Rng) -> Vec3 {
    let mut pair = || {
        let u1 = 1.0 - r.random::<f32>(); // (0, 1]
        let u2 = r.random::<f32>();
        let rad = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f32::consts::TAU * u2).sin_cos();
        (rad * c, rad * s)
    };
    let (a, b) = pair();
    let (c, _) = pair();
    Vec3::new(a, b, c)
}

/// Fills `out` in parallel chunks, point `i` of chunk `c` from `draw(stream rng)`.
fn fill_part(out: &mut [Vec3], seed: u64, part: u64, draw: impl Fn(&mut ChaCha8Rng) -> Vec3 + Sync) {
    out.par_chunks_mut(QUERY_CHUNK).enumerate().for_each(|(c, chunk)| {
        let mut r = ChaCha8Rng::seed_from_u64(seed);
        r.set_stream((part << 40) | c as u64);
        for p in chunk {
            *p = draw(&mut r);
        }
    });
}

/// The `cfg.queries` query points (see the module docs), deterministic given `seed` and
/// independent of the thread count. Parts that cannot be drawn are left out: the near-surface
/// ones when `surface` has no area, the hair ones when `dense` is empty (the pipeline never
/// gets there in either case), so the length is `cfg.queries` otherwise.
///
/// Exactly `near_surface_points` followed by `away_points`: the pipeline draws the two halves
/// separately, the second before the surface exists.
pub fn query_points(surface: &Mesh, dense: &[Vec3], cfg: &SynthConfig, seed: u64) -> Vec<Vec3> {
    let mut out = near_surface_points(surface, cfg, seed);
    out.extend(away_points(dense, cfg, seed));
    out
}

/// The near-surface queries (the first `near_fine + near_coarse` of [`query_points`]); none
/// when `surface` has no area.
pub fn near_surface_points(surface: &Mesh, cfg: &SynthConfig, seed: u64) -> Vec<Vec3> {
    let counts = QueryCounts::of(cfg);
    let Ok(sampler) = SurfaceSampler::new(surface) else { return Vec::new() };
    let mut out = vec![Vec3::ZERO; counts.near_fine + counts.near_coarse];
    let (fine, coarse) = out.split_at_mut(counts.near_fine);
    for (part, (buf, sigma_mm)) in
        [(fine, cfg.near_sigma_mm[0]), (coarse, cfg.near_sigma_mm[1])].into_iter().enumerate()
    {
        let sigma = sigma_mm / 1000.0;
        fill_part(buf, seed, part as u64, |r| sampler.sample(r) + gauss3(r) * sigma);
    }
    out
}

/// The queries that do not need the surface (the rest of [`query_points`]): uniform in the
/// box, then jittered dense points (none when `dense` is empty).
pub fn away_points(dense: &[Vec3], cfg: &SynthConfig, seed: u64) -> Vec<Vec3> {
    let counts = QueryCounts::of(cfg);
    let hair = if dense.is_empty() { 0 } else { counts.hair };
    let mut out = vec![Vec3::ZERO; counts.in_box + hair];
    let (box_out, hair_out) = out.split_at_mut(counts.in_box);
    let (lo, hi) = (Vec3::from(cfg.box_min_m), Vec3::from(cfg.box_max_m));
    fill_part(box_out, seed, 2, |r| lo + (hi - lo) * Vec3::new(r.random(), r.random(), r.random()));
    let sigma = cfg.hair_jitter_mm / 1000.0;
    fill_part(hair_out, seed, 3, |r| dense[r.random_range(0..dense.len())] + gauss3(r) * sigma);
    out
}

/// Signed distance (negative inside) of every point to the surface of `sdf`, in parallel;
/// `NaN` for a non-finite point. Exactly [`MeshSdf::signed_distance`] of each point, computed
/// in Morton order with chained distance bounds (see the module docs).
pub fn signed_distances(sdf: &MeshSdf, points: &[Vec3]) -> Vec<f32> {
    let finite = |p: &Vec3| p.is_finite();
    let (lo, hi) = points
        .par_iter()
        .filter(|p| finite(p))
        .fold(|| (Vec3::INFINITY, Vec3::NEG_INFINITY), |(a, b), p| (a.min(*p), b.max(*p)))
        .reduce(|| (Vec3::INFINITY, Vec3::NEG_INFINITY), |a, b| (a.0.min(b.0), a.1.max(b.1)));
    let scale = if lo.is_finite() && hi.is_finite() {
        Vec3::splat(((1u64 << 21) - 1) as f32) / (hi - lo).max(Vec3::splat(1e-12))
    } else {
        Vec3::ZERO
    };
    let mut order: Vec<(u64, u32)> = points
        .par_iter()
        .enumerate()
        .map(|(i, p)| {
            let key = if finite(p) {
                let g = ((*p - lo) * scale).max(Vec3::ZERO);
                morton3([g.x as u64, g.y as u64, g.z as u64])
            } else {
                u64::MAX
            };
            (key, i as u32)
        })
        .collect();
    // Non-finite points (key u64::MAX) sort last.
    sort_keyed(&mut order, 63);
    let mut sorted = vec![f32::NAN; points.len()];
    sorted.par_chunks_mut(SDF_CHUNK).zip(order.par_chunks(SDF_CHUNK)).for_each(|(out, idx)| {
        // The previous point's closest surface point.
        let mut prev: Option<Vec3> = None;
        for (d, &(_, i)) in out.iter_mut().zip(idx) {
            let p = points[i as usize];
            if !p.is_finite() {
                continue;
            }
            // The distance to a known surface point bounds the search (with a margin for
            // rounding); a miss falls back to an unbounded query.
            let bound = prev.map_or(f32::INFINITY, |c| (p - c).length() * (1.0 + 1e-5) + 1e-7);
            let found = sdf
                .signed_distance_and_point_within(p, bound)
                .or_else(|| sdf.signed_distance_and_point_within(p, f32::INFINITY));
            if let Some((value, closest)) = found {
                *d = value;
                prev = Some(closest);
            }
        }
    });
    let mut out = vec![f32::NAN; points.len()];
    for (&(_, i), d) in order.iter().zip(sorted) {
        out[i as usize] = d;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use hairtool_geometry::grid::{GridSpec, ScalarGrid};
    use hairtool_geometry::marching_cubes::marching_cubes;

    fn cfg(queries: usize) -> SynthConfig {
        SynthConfig { queries, ..SynthConfig::default() }
    }

    fn sphere(c: Vec3, r: f32, cell: f32) -> Mesh {
        let spec = GridSpec::covering(c - Vec3::splat(r), c + Vec3::splat(r), cell, 2);
        marching_cubes(&ScalarGrid::from_fn(spec, |p| (p - c).length() - r), 0.0)
    }

    /// Generalised winding number of a closed mesh at `p` (sum of signed solid angles / 4π,
    /// van Oosterom–Strackee), brute force over all triangles.
    fn winding_number(m: &Mesh, p: Vec3) -> f64 {
        let p = p.as_dvec3();
        let mut sum = 0.0;
        for f in 0..m.faces.len() {
            let [a, b, c] = m.triangle(f).map(|v| v.as_dvec3() - p);
            let (la, lb, lc) = (a.length(), b.length(), c.length());
            let num = a.dot(b.cross(c));
            let den = la * lb * lc + a.dot(b) * lc + b.dot(c) * la + c.dot(a) * lb;
            sum += 2.0 * num.atan2(den);
        }
        sum / (4.0 * std::f64::consts::PI)
    }

    /// Closest point of triangle `abc` to `p` (Ericson, Real-Time Collision Detection 5.1.5).
    fn closest_on_triangle(p: glam::DVec3, a: glam::DVec3, b: glam::DVec3, c: glam::DVec3) -> glam::DVec3 {
        let (ab, ac, ap) = (b - a, c - a, p - a);
        let (d1, d2) = (ab.dot(ap), ac.dot(ap));
        if d1 <= 0.0 && d2 <= 0.0 {
            return a;
        }
        let bp = p - b;
        let (d3, d4) = (ab.dot(bp), ac.dot(bp));
        if d3 >= 0.0 && d4 <= d3 {
            return b;
        }
        let vc = d1 * d4 - d3 * d2;
        if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
            return a + ab * (d1 / (d1 - d3));
        }
        let cp = p - c;
        let (d5, d6) = (ab.dot(cp), ac.dot(cp));
        if d6 >= 0.0 && d5 <= d6 {
            return c;
        }
        let vb = d5 * d2 - d1 * d6;
        if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
            return a + ac * (d2 / (d2 - d6));
        }
        let va = d3 * d6 - d5 * d4;
        if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
            return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
        }
        let denom = 1.0 / (va + vb + vc);
        a + ab * (vb * denom) + ac * (vc * denom)
    }

    fn brute_distance(m: &Mesh, p: Vec3) -> f64 {
        let q = p.as_dvec3();
        (0..m.faces.len())
            .map(|f| {
                let [a, b, c] = m.triangle(f).map(|v| v.as_dvec3());
                (closest_on_triangle(q, a, b, c) - q).length()
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// Random points near the surface of `m` and in its enlarged bounding box.
    fn probes(m: &Mesh, n: usize, seed: u64) -> Vec<Vec3> {
        let mut r = ChaCha8Rng::seed_from_u64(seed);
        let s = SurfaceSampler::new(m).unwrap();
        let (lo, hi) = m.bounds().unwrap();
        let (lo, hi) = (lo - (hi - lo) * 0.2, hi + (hi - lo) * 0.2);
        (0..n)
            .map(|i| match i % 3 {
                0 => s.sample(&mut r) + gauss3(&mut r) * 0.002,
                1 => s.sample(&mut r) + gauss3(&mut r) * 0.02,
                _ => lo + (hi - lo) * Vec3::new(r.random(), r.random(), r.random()),
            })
            .collect()
    }

    fn check_against_oracles(m: &Mesh, n: usize) {
        let sdf = MeshSdf::new(m).unwrap();
        let pts = probes(m, n, 42);
        let d = signed_distances(&sdf, &pts);
        let mut checked = 0;
        for (p, &d) in pts.iter().zip(&d) {
            let exact = brute_distance(m, *p);
            assert!((d.abs() as f64 - exact).abs() < 2e-6, "at {p}: |{d}| vs brute force {exact}");
            if exact > 1e-5 {
                let w = winding_number(m, *p);
                assert!((w - w.round()).abs() < 1e-3 && (0.0..=1.0).contains(&w.round()), "winding {w} at {p}");
                assert_eq!(d < 0.0, w > 0.5, "sign at {p}: sdf {d}, winding {w}");
                checked += 1;
            }
        }
        assert!(checked > n * 9 / 10, "{checked} of {n}");
    }

    #[test]
    fn signs_agree_with_the_winding_number_on_two_overlapping_spheres() {
        let (a, b) = (sphere(Vec3::ZERO, 0.1, 0.006), sphere(Vec3::new(0.12, 0.03, 0.0), 0.08, 0.006));
        let u = hairtool_geometry::boolean::mesh_boolean(&a, &b, hairtool_geometry::boolean::BooleanOp::Union).unwrap();
        check_against_oracles(&u, 1500);
    }

    #[test]
    fn signs_agree_with_the_winding_number_on_the_procedural_bust() {
        check_against_oracles(&hairtool_geometry::bust::procedural_bust(8.0), 600);
    }

    #[test]
    fn bounded_distances_equal_the_plain_queries() {
        let m = sphere(Vec3::new(0.0, 1.7, 0.0), 0.1, 0.004);
        let sdf = MeshSdf::new(&m).unwrap();
        let mut pts = probes(&m, 20_000, 7);
        pts[5] = Vec3::new(f32::NAN, 0.0, 0.0);
        pts.push(pts[10]); // a repeated point: bound equal to the distance
        let d = signed_distances(&sdf, &pts);
        assert_eq!(d.len(), pts.len());
        assert!(d[5].is_nan());
        for (i, (p, d)) in pts.iter().zip(&d).enumerate() {
            if i != 5 {
                assert_eq!(*d, sdf.signed_distance(*p), "point {i} {p}");
            }
        }
        assert!(signed_distances(&sdf, &[]).is_empty());
    }

    #[test]
    fn counts_follow_the_fractions_like_the_peer() {
        let c = QueryCounts::of(&cfg(500_000));
        assert_eq!(c, QueryCounts { near_fine: 100_000, near_coarse: 100_000, in_box: 100_000, hair: 200_000 });
        let c =
            QueryCounts::of(&SynthConfig { queries: 10, query_near_fraction: 0.7, query_box_fraction: 0.1, ..cfg(10) });
        assert_eq!((c.near_fine, c.near_coarse, c.in_box, c.hair), (3, 4, 1, 2));
        let c = QueryCounts::of(&cfg(1001));
        assert_eq!(c.total(), 1001);
    }

    #[test]
    fn query_points_have_the_counts_and_spreads_asked_for() {
        let centre = Vec3::new(0.0, 1.6, 0.0);
        let r = 0.1;
        let surface = sphere(centre, r, 0.003);
        let dense: Vec<Vec3> = (0..50).map(|i| Vec3::new(0.0, 1.5 + i as f32 * 0.01, 0.2)).collect();
        let c = cfg(100_003);
        let q = query_points(&surface, &dense, &c, 5);
        assert_eq!(q.len(), 100_003);
        let k = QueryCounts::of(&c);
        let std = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
        // Near the sphere the radial offset of a 3D Gaussian is ~N(0, σ).
        let radial = |s: &[Vec3]| s.iter().map(|p| ((*p - centre).length() - r) as f64).collect::<Vec<_>>();
        let fine = &q[..k.near_fine];
        let coarse = &q[k.near_fine..k.near_fine + k.near_coarse];
        assert!((std(&radial(fine)) / 0.005 - 1.0).abs() < 0.05, "{}", std(&radial(fine)));
        assert!((std(&radial(coarse)) / 0.020 - 1.0).abs() < 0.08, "{}", std(&radial(coarse)));
        let boxed = &q[k.near_fine + k.near_coarse..k.near_fine + k.near_coarse + k.in_box];
        let (lo, hi) = (Vec3::from(c.box_min_m), Vec3::from(c.box_max_m));
        assert!(boxed.iter().all(|p| p.cmpge(lo).all() && p.cmple(hi).all()));
        let mean = boxed.iter().fold(Vec3::ZERO, |a, p| a + *p) / boxed.len() as f32;
        assert!((mean - (lo + hi) * 0.5).length() < 0.01, "{mean}");
        // Hair jitter: per-axis offsets from the nearest dense point (1 cm apart) ~N(0, 2 mm).
        let hair = &q[q.len() - k.hair..];
        let off: Vec<f64> = hair
            .iter()
            .map(|p| {
                let n = dense.iter().min_by(|a, b| a.distance(*p).total_cmp(&b.distance(*p))).unwrap();
                (p.x - n.x) as f64
            })
            .collect();
        assert!((std(&off) / 0.002 - 1.0).abs() < 0.05, "{}", std(&off));
    }

    #[test]
    fn query_points_are_deterministic_and_independent_of_threads() {
        let surface = sphere(Vec3::new(0.0, 1.6, 0.0), 0.1, 0.005);
        let dense: Vec<Vec3> = (0..100).map(|i| Vec3::new(0.01 * i as f32, 1.7, 0.0)).collect();
        let c = cfg(30_000);
        let run = |threads: usize, seed: u64| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| query_points(&surface, &dense, &c, seed))
        };
        let one = run(1, 3);
        assert_eq!(one, run(4, 3));
        assert_eq!(one, query_points(&surface, &dense, &c, 3));
        assert_ne!(one, run(2, 4));
        // Degenerate inputs leave their part out instead of failing.
        assert_eq!(query_points(&surface, &[], &c, 3).len(), 30_000 - QueryCounts::of(&c).hair);
        assert_eq!(query_points(&Mesh::default(), &dense, &c, 3).len(), 30_000 - 12_000);
    }
}
