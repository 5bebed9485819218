//! Strand extraction against analytic fields (a hair shell on a sphere "head", orientation
//! along the meridians) and against a voxelised procedural hairstyle.

use std::time::Instant;

use glam::Vec3;
use hairtool_geometry::bust::{bust_sdf, procedural_bust, sample_roots, Roots};
use hairtool_geometry::grid::GridSpec;
use hairtool_infer::extract::{extract_strands, ExtractConfig, ExtractResult};
use hairtool_infer::Field;
use hairtool_procedural::{generate, AnalyticCollider, GenerateParams, Style};
use hairtool_strands::Hairstyle;
use rand::{Rng, SeedableRng};

const R: f32 = 0.1;
const SHELL_M: f32 = 0.02;
const CELL_M: f32 = 0.002;
/// Hair covers polar angles up to this (the hair boundary at the bottom).
const MAX_POLAR_DEG: f32 = 120.0;

fn head_sdf(p: Vec3) -> f32 {
    p.length() - R
}

/// Root → tip direction of the analytic field: down the meridian, tilted outwards by `tilt`
/// (strands leave the scalp at a small angle, as real hair does).
fn analytic(p: Vec3, tilt: f32) -> Vec3 {
    let r = p.length();
    let e_r = p / r;
    let down = Vec3::NEG_Y - Vec3::NEG_Y.dot(e_r) * e_r; // e_θ, towards the south pole
    (down.normalize_or_zero() + tilt * e_r).normalize_or_zero()
}

fn polar_deg(p: Vec3) -> f32 {
    (p.y / p.length()).clamp(-1.0, 1.0).acos().to_degrees()
}

/// Hair in the shell `R − 1 voxel ≤ r ≤ R + SHELL_M` above `MAX_POLAR_DEG`, orientation
/// [`analytic`], decoded signs flipped with probability `flip`; a thin layer of non-hair
/// (bust) samples inside. About 290 k hair voxels.
fn shell_field(tilt: f32, flip: f32, seed: u64) -> Field {
    sphere_field(CELL_M, R - 4.0 * CELL_M..=R + SHELL_M, |r| r >= R - CELL_M, tilt, flip, seed)
}

/// Samples at the nodes of a `cell` grid over the head whose radius lies in `stored`, hair
/// where `hair(radius)` holds above `MAX_POLAR_DEG`, orientation [`analytic`] with `tilt`,
/// decoded signs flipped with probability `flip`.
fn sphere_field(
    cell: f32,
    stored: std::ops::RangeInclusive<f32>,
    hair: impl Fn(f32) -> bool,
    tilt: f32,
    flip: f32,
    seed: u64,
) -> Field {
    let grid = GridSpec::covering(Vec3::splat(-R - SHELL_M), Vec3::splat(R + SHELL_M), cell, 2);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut samples = Vec::new();
    for idx in 0..grid.len() {
        let [i, j, k] = grid.unindex(idx);
        let p = grid.node_position(i, j, k);
        let r = p.length();
        if !stored.contains(&r) {
            continue;
        }
        let is_hair = hair(r) && polar_deg(p) <= MAX_POLAR_DEG;
        let mut o = analytic(p, tilt);
        if rng.random::<f32>() < flip {
            o = -o;
        }
        samples.push((idx as u32, o, is_hair));
    }
    Field::new(grid, samples)
}

/// `n` roots on the sphere (Fibonacci spiral) with polar angle in [10°, 60°].
fn scalp_roots(n: usize) -> Vec<Vec3> {
    let (c0, c1) = (10f32.to_radians().cos(), 60f32.to_radians().cos());
    let golden = std::f32::consts::PI * (3.0 - 5f32.sqrt());
    (0..n)
        .map(|i| {
            let y = c0 + (c1 - c0) * (i as f32 + 0.5) / n as f32;
            let s = (1.0 - y * y).sqrt();
            let phi = golden * i as f32;
            Vec3::new(s * phi.cos(), y, s * phi.sin()) * R
        })
        .collect()
}

struct Checks {
    in_hair: f32,
    /// Points with a hair node among the 8 grid nodes around them.
    near_hair: f32,
    min_sdf: f32,
    mean_angle_deg: f32,
    forward: f32,
    ends_at_boundary: f32,
    roots_covered: f32,
}

/// The oracles of an analytic-shell extraction.
fn check(result: &ExtractResult, field: &Field, roots: &[Vec3], cfg: &ExtractConfig, tilt: f32) -> Checks {
    let hair = &result.hairstyle;
    assert_eq!(hair.num_strands(), result.guide_count + result.extra_count);
    let step = cfg.step_mm / 1000.0;
    let (mut points, mut in_hair, mut near_hair, mut min_sdf) = (0usize, 0usize, 0usize, f32::MAX);
    let (mut angle_sum, mut forward, mut segs) = (0.0f64, 0usize, 0usize);
    let mut ends_ok = 0usize;
    for s in hair.strands() {
        assert!(s.len() >= cfg.min_strand_points && s.len() <= cfg.max_points, "strand of {} points", s.len());
        for &p in s {
            points += 1;
            in_hair += field.is_hair_at(p) as usize;
            near_hair += field.hair_corners(p).next().is_some() as usize;
            min_sdf = min_sdf.min(head_sdf(p));
        }
        for w in s.windows(2) {
            let mid = 0.5 * (w[0] + w[1]);
            if polar_deg(mid) < 5.0 {
                continue; // the meridians' singular pole
            }
            let t = (w[1] - w[0]).normalize();
            let a = analytic(mid, tilt);
            angle_sum += t.dot(a).abs().min(1.0).acos().to_degrees() as f64;
            forward += (t.dot(a) > 0.0) as usize;
            segs += 1;
        }
        // The last point's next step (one or two, the guides follow the smoothed field) would
        // leave the hair volume, enter the head or turn; or the strand is full.
        let n = s.len();
        let (last, t) = (s[n - 1], (s[n - 1] - s[n - 2]).normalize());
        let ok = n == cfg.max_points
            || match field.orientation_near(last, t) {
                None => true,
                Some(o) => {
                    o.dot(t) < cfg.min_dot
                        || (1..=2).any(|k| {
                            let next = last + k as f32 * step * o;
                            !field.is_hair_at(next) || head_sdf(next) < 0.0
                        })
                }
            };
        ends_ok += ok as usize;
    }
    let strand_roots: Vec<Vec3> = hair.strands().map(|s| s[0]).collect();
    let reach = cfg.coverage_radius_mm.max(cfg.scalp_snap_mm) / 1000.0;
    let covered = roots.iter().filter(|&&r| strand_roots.iter().any(|&q| (q - r).length() <= reach)).count();
    let n = hair.num_strands().max(1) as f32;
    Checks {
        in_hair: in_hair as f32 / points.max(1) as f32,
        near_hair: near_hair as f32 / points.max(1) as f32,
        min_sdf,
        mean_angle_deg: (angle_sum / segs.max(1) as f64) as f32,
        forward: forward as f32 / segs.max(1) as f32,
        ends_at_boundary: ends_ok as f32 / n,
        roots_covered: covered as f32 / roots.len().max(1) as f32,
    }
}

fn run(field: &Field, roots: &[Vec3], cfg: &ExtractConfig) -> ExtractResult {
    let t = Instant::now();
    let result = extract_strands(field, roots, &head_sdf, cfg);
    eprintln!(
        "{} hair voxels, {} roots: {} guides + {} extra strands, {} points in {:.2?}\n{:#?}",
        field.hair_count(),
        roots.len(),
        result.guide_count,
        result.extra_count,
        result.hairstyle.num_points(),
        t.elapsed(),
        result.report
    );
    result
}

fn assert_checks(c: &Checks, label: &str) {
    eprintln!(
        "{label}: in hair {:.4} (within a cell {:.4}), min sdf {:.2} mm, mean angle {:.2}°, forward {:.4}, ends at boundary {:.4}, roots covered {:.4}",
        c.in_hair,
        c.near_hair,
        c.min_sdf * 1000.0,
        c.mean_angle_deg,
        c.forward,
        c.ends_at_boundary,
        c.roots_covered
    );
    // A strand off the hair is moved back onto it over a few steps (`recentre_max_deg`), so
    // a few points lie beside the hair voxels, never farther than a cell.
    assert!(c.in_hair >= 0.98, "{label}: {} of the points in hair voxels", c.in_hair);
    assert!(c.near_hair >= 0.999, "{label}: {} of the points within a cell of hair", c.near_hair);
    assert!(c.min_sdf >= -CELL_M, "{label}: a point {} mm inside the head", -c.min_sdf * 1000.0);
    assert!(c.mean_angle_deg < 10.0, "{label}: mean angle {}°", c.mean_angle_deg);
    assert!(c.forward >= 0.95, "{label}: {} of the segments root → tip", c.forward);
    assert!(c.ends_at_boundary >= 0.98, "{label}: {} of the strands end at the boundary", c.ends_at_boundary);
    assert!(c.roots_covered >= 0.9, "{label}: {} of the roots covered", c.roots_covered);
}

#[test]
fn meridian_shell_extracts_tangent_strands_that_cover_the_scalp() {
    let field = shell_field(0.0, 0.0, 1);
    let roots = scalp_roots(2000);
    let cfg = ExtractConfig::default();
    let result = run(&field, &roots, &cfg);
    let c = check(&result, &field, &roots, &cfg, 0.0);
    assert_checks(&c, "meridians");
    assert!(result.extra_count > 0);
}

#[test]
fn tilted_shell_grows_rooted_guides() {
    // Strands leave the scalp at a small angle, so the hair of the outer layers has roots
    // higher up: chains grown towards the scalp reach it and become guides.
    let field = shell_field(0.12, 0.0, 2);
    let roots = scalp_roots(3000);
    let cfg = ExtractConfig::default();
    let t = Instant::now();
    let result = run(&field, &roots, &cfg);
    let secs = t.elapsed().as_secs_f32();
    let c = check(&result, &field, &roots, &cfg, 0.12);
    assert_checks(&c, "tilted");
    assert!(result.guide_count > 50, "{} guides", result.guide_count);
    assert!(result.report.segments > 100 && result.report.links > 0);
    // Guides start at the scalp.
    for s in result.hairstyle.strands().take(result.guide_count) {
        let nearest = roots.iter().map(|&r| (r - s[0]).length()).fold(f32::MAX, f32::min);
        assert!(nearest <= cfg.scalp_snap_mm / 1000.0 + 1e-6);
    }
    // ~290 k hair voxels on 2 cores: a few seconds (generous bound for a loaded machine).
    assert!(secs < 30.0, "extraction took {secs} s");
}

#[test]
fn noisy_decoded_signs_still_give_root_to_tip_strands() {
    // 20 % of the decoded signs flipped: advection follows the line field, the initial
    // heading and the segment orientation vote on the signs.
    let field = shell_field(0.12, 0.2, 3);
    let roots = scalp_roots(1500);
    let cfg = ExtractConfig::default();
    let result = run(&field, &roots, &cfg);
    let c = check(&result, &field, &roots, &cfg, 0.12);
    assert_checks(&c, "noisy signs");
    // The mean-shift's sign vote flips back about the samples that were flipped.
    let flipped = (0..field.len())
        .filter(|&i| field.hair[i] && field.orientation[i].dot(analytic(field.position(i), 0.12)) < 0.0)
        .count();
    let flips = result.report.mean_shift_sign_flips;
    eprintln!("{flipped} decoded signs flipped, {flips} flipped back");
    assert!(flips as f32 > 0.95 * flipped as f32 && (flips as f32) < 1.05 * flipped as f32);
}

#[test]
fn advection_only_when_guides_are_off() {
    let field = shell_field(0.12, 0.0, 4);
    let roots = scalp_roots(800);
    let cfg = ExtractConfig { guide_strands: false, ..Default::default() };
    let result = run(&field, &roots, &cfg);
    assert_eq!(result.guide_count, 0);
    assert_eq!(result.report.segments, 0);
    let c = check(&result, &field, &roots, &cfg, 0.12);
    assert_checks(&c, "advection only");
    // Every extra strand starts exactly at its root, and the advection stops exactly as
    // documented: the last point's next step leaves the hair, enters the head or turns.
    for s in result.hairstyle.strands() {
        assert!(roots.contains(&s[0]));
    }
    assert_eq!(c.ends_at_boundary, 1.0);
}

#[test]
fn max_points_caps_every_strand() {
    let field = shell_field(0.0, 0.0, 5);
    let roots = scalp_roots(300);
    let cfg = ExtractConfig { max_points: 20, ..Default::default() };
    let result = extract_strands(&field, &roots, &head_sdf, &cfg);
    assert!(result.hairstyle.num_strands() > 200);
    assert!(result.hairstyle.strands().all(|s| s.len() <= 20));
    assert!(result.report.extra_stops.max_points > 0);
}

#[test]
fn empty_inputs_give_empty_results() {
    let grid = GridSpec { origin: Vec3::ZERO, cell_m: 0.01, dims: [4, 4, 4] };
    let cfg = ExtractConfig::default();
    let empty = Field::new(grid, Vec::new());
    let r = extract_strands(&empty, &[Vec3::splat(0.01)], &head_sdf, &cfg);
    assert!(r.hairstyle.is_empty() && r.guide_count == 0 && r.extra_count == 0);
    // Samples but no hair.
    let bald = Field::new(grid, (0..64).map(|n| (n, Vec3::X, false)).collect());
    let r = extract_strands(&bald, &[Vec3::splat(0.01)], &head_sdf, &cfg);
    assert!(r.hairstyle.is_empty());
    // Hair but no roots: no guide can be rooted, no strand is advected.
    let field = shell_field(0.12, 0.0, 6);
    let r = extract_strands(&field, &[], &head_sdf, &cfg);
    assert!(r.hairstyle.is_empty());
    assert_eq!(r.report.roots_used, 0);
    // Roots far from any hair get no strand.
    let r = extract_strands(&field, &[Vec3::new(0.0, -R, 0.0)], &head_sdf, &cfg);
    assert!(r.hairstyle.is_empty());
    assert_eq!(r.report.roots_without_hair, 1);
    // A zero step is not a hang.
    let r = extract_strands(&field, &scalp_roots(10), &head_sdf, &ExtractConfig { step_mm: 0.0, ..cfg });
    assert!(r.hairstyle.is_empty());
}

#[test]
fn roots_cap_takes_an_even_stride() {
    let field = shell_field(0.0, 0.0, 7);
    let roots = scalp_roots(1000);
    let cfg = ExtractConfig { roots: 100, guide_strands: false, ..Default::default() };
    let r = extract_strands(&field, &roots, &head_sdf, &cfg);
    assert_eq!(r.report.roots_used, 100);
    assert!(r.extra_count <= 100 && r.extra_count >= 90);
}

#[test]
fn deterministic() {
    let field = shell_field(0.12, 0.1, 8);
    let roots = scalp_roots(500);
    let cfg = ExtractConfig::default();
    let a = extract_strands(&field, &roots, &head_sdf, &cfg);
    let b = extract_strands(&field, &roots, &head_sdf, &cfg);
    assert_eq!(a.hairstyle, b.hairstyle);
}

/// Splats the unit tangents of `hair` onto the nodes of a `cell_m` grid (each segment sampled
/// every half voxel, onto its nearest node and the 6 face neighbours): the field a perfect
/// decoder would give.
fn voxelise(hair: &Hairstyle, cell_m: f32) -> Field {
    let (lo, hi) = hair.bounds().expect("strands");
    let (blo, bhi) = hairtool_geometry::bust::bust_bounds();
    let grid = GridSpec::covering(lo.min(blo), hi.max(bhi), cell_m, 2);
    let mut acc: std::collections::HashMap<u32, Vec3> = std::collections::HashMap::new();
    let offsets = [[0i64, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]];
    for s in hair.strands() {
        for w in s.windows(2) {
            let d = w[1] - w[0];
            let len = d.length();
            if len <= 0.0 {
                continue;
            }
            let t = d / len;
            let n = (len / (0.5 * cell_m)).ceil() as usize;
            for k in 0..n {
                let p = w[0] + d * (k as f32 / n as f32);
                let Some([i, j, kk]) = grid.nearest_node(p) else { continue };
                for o in offsets {
                    let g = glam::IVec3::new(i as i32 + o[0] as i32, j as i32 + o[1] as i32, kk as i32 + o[2] as i32);
                    if let Some([a, b, c]) = grid.checked_node(g) {
                        *acc.entry(grid.index(a, b, c) as u32).or_default() += t;
                    }
                }
            }
        }
    }
    Field::new(grid, acc.into_iter().map(|(n, o)| (n, o, true)).collect())
}

#[test]
fn voxelised_procedural_hairstyle_reproduces_its_directions() {
    let bust = procedural_bust(4.0);
    let roots: Roots = sample_roots(&bust, 3000, 1, hairtool_geometry::bust::is_scalp);
    let truth = generate(&GenerateParams::new(Style::Straight, 1), &roots, &AnalyticCollider(bust_sdf));
    let cell_m = 0.003;
    let field = voxelise(&truth, cell_m);
    let cfg = ExtractConfig { step_mm: 3.0, ..Default::default() };
    let t = Instant::now();
    let calls = std::sync::atomic::AtomicUsize::new(0);
    let counted = |p: Vec3| {
        calls.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        bust_sdf(p)
    };
    let result = extract_strands(&field, &roots.positions, &counted, &cfg);
    let calls = calls.into_inner();
    eprintln!(
        "procedural: {} hair voxels, {} guides + {} extra, {:.2?}\n{:#?}",
        field.hair_count(),
        result.guide_count,
        result.extra_count,
        t.elapsed(),
        result.report
    );
    // Tangent of the nearest ground-truth point (brute force over a coarse hash of the truth).
    let mut cells: std::collections::HashMap<glam::IVec3, Vec<(Vec3, Vec3)>> = std::collections::HashMap::new();
    for s in truth.strands() {
        for w in s.windows(2) {
            let mid = 0.5 * (w[0] + w[1]);
            cells.entry((mid / 0.01).floor().as_ivec3()).or_default().push((mid, (w[1] - w[0]).normalize_or_zero()));
        }
    }
    let nearest_tangent = |p: Vec3| {
        let k = (p / 0.01).floor().as_ivec3();
        let mut best = (f32::MAX, Vec3::ZERO);
        for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    for &(q, t) in cells.get(&(k + glam::IVec3::new(dx, dy, dz))).into_iter().flatten() {
                        let d = (q - p).length_squared();
                        if d < best.0 {
                            best = (d, t);
                        }
                    }
                }
            }
        }
        best.1
    };
    let (mut angle_sum, mut forward, mut segs, mut inside) = (0.0f64, 0usize, 0usize, 0usize);
    for s in result.hairstyle.strands() {
        for w in s.windows(2) {
            let t = (w[1] - w[0]).normalize();
            let g = nearest_tangent(0.5 * (w[0] + w[1]));
            angle_sum += t.dot(g).abs().min(1.0).acos().to_degrees() as f64;
            forward += (t.dot(g) > 0.0) as usize;
            segs += 1;
        }
        inside += s.iter().filter(|&&p| bust_sdf(p) < -cell_m).count();
    }
    let mean = angle_sum / segs as f64;
    let fwd = forward as f64 / segs as f64;
    let truth_len: f32 =
        truth.strands().map(|s| s.windows(2).map(|w| (w[1] - w[0]).length()).sum::<f32>()).sum::<f32>()
            / truth.num_strands() as f32;
    let out_len: f32 =
        result.hairstyle.strands().map(|s| s.windows(2).map(|w| (w[1] - w[0]).length()).sum::<f32>()).sum::<f32>()
            / result.hairstyle.num_strands().max(1) as f32;
    eprintln!(
        "mean angle {mean:.2}°, forward {fwd:.4}, mean length {out_len:.3} m (truth {truth_len:.3} m), inside {inside}"
    );
    assert!(result.hairstyle.num_strands() as f32 >= 0.8 * roots.positions.len() as f32);
    assert!(mean < 12.0, "mean angle {mean}°");
    assert!(fwd > 0.95, "{fwd} root → tip");
    assert_eq!(inside, 0);
    assert!(out_len > 0.5 * truth_len, "strands of {out_len} m for {truth_len} m");
    // The bust is asked only near it (it may be a slow exact mesh query): asking at every
    // traced step made 2.8 M calls here, 8× the output points; the clearance rule 0.5 M.
    eprintln!("bust SDF calls: {calls} for {} output points", result.hairstyle.num_points());
    assert!(calls < 2 * result.hairstyle.num_points(), "{calls} bust SDF calls");
}

#[test]
fn linked_segments_bridge_a_band_of_noise_that_stops_advection() {
    // A band of random orientations about two voxels wide across the hair at polar angles
    // 70°–72.5°: advection from the roots stops there (MonoHair's turn rule), segments traced
    // from both sides end facing each other across it and are linked into guides.
    let mut field = shell_field(0.12, 0.0, 9);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(10);
    for i in 0..field.len() {
        let a = polar_deg(field.position(i));
        if field.hair[i] && (70.0..72.5).contains(&a) {
            let v = Vec3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
            field.orientation[i] = v.normalize_or(Vec3::X);
        }
    }
    let roots = scalp_roots(1500);
    let crossing = |r: &ExtractResult| {
        r.hairstyle
            .strands()
            .filter(|s| s.iter().any(|&p| polar_deg(p) < 65.0) && s.iter().any(|&p| polar_deg(p) > 78.0))
            .count()
    };
    // Under the turn rule alone (no bending through the band: `turn_steps` 0).
    let base = ExtractConfig { turn_steps: 0, ..Default::default() };
    let advected = run(&field, &roots, &ExtractConfig { guide_strands: false, ..base.clone() });
    let hybrid = run(&field, &roots, &base);
    let (a, h) = (crossing(&advected), crossing(&hybrid));
    eprintln!("strands across the band: advection only {a}, hybrid {h} (links {})", hybrid.report.links);
    assert!(h > 2 * a.max(10), "advection {a}, hybrid {h}");
}

/// A vertical bundle of hair (a 12 mm square column, 120 mm tall) cut by a 4 mm layer of
/// non-hair halfway down: with `max_gap_mm` 8 the advected strands cross the gap and reach the
/// bottom; with 0 they stop at it; a gap wider than the allowance stops them, without a tail
/// left in the gap (the look-ahead gap off: the column goes on below every gap).
#[test]
fn traces_cross_gaps_up_to_max_gap() {
    let cell = 0.004;
    let spec = GridSpec::covering(Vec3::new(-0.02, 1.6, -0.02), Vec3::new(0.02, 1.76, 0.02), cell, 1);
    let field_with_gap = |gap_m: f32| {
        let mut samples = Vec::new();
        for idx in 0..spec.len() {
            let [i, j, k] = spec.unindex(idx);
            let p = spec.node_position(i, j, k);
            let in_column = p.x.abs() <= 0.006 && p.z.abs() <= 0.006 && (1.62..=1.74).contains(&p.y);
            let in_gap = (p.y - 1.68).abs() < 0.5 * gap_m;
            samples.push((idx as u32, Vec3::NEG_Y, in_column && !in_gap));
        }
        Field::new(spec, samples)
    };
    let roots = vec![Vec3::new(0.0, 1.74, 0.0), Vec3::new(0.004, 1.74, 0.0)];
    let no_bust = |_: Vec3| 1.0f32;
    let cfg = |gap_mm: f32| ExtractConfig {
        guide_strands: false,
        max_gap_mm: gap_mm,
        lookahead_gap_mm: 0.0,
        ..ExtractConfig::default()
    };
    let lowest =
        |r: &ExtractResult| r.hairstyle.strands().map(|s| s.last().map_or(f32::MAX, |p| p.y)).fold(f32::MAX, f32::min);
    let highest_end =
        |r: &ExtractResult| r.hairstyle.strands().map(|s| s.last().map_or(f32::MIN, |p| p.y)).fold(f32::MIN, f32::max);
    let crossed = extract_strands(&field_with_gap(0.004), &roots, &no_bust, &cfg(8.0));
    assert_eq!(crossed.hairstyle.num_strands(), 2);
    assert!(highest_end(&crossed) < 1.63, "every strand reaches the bottom: {}", highest_end(&crossed));
    let stopped = extract_strands(&field_with_gap(0.004), &roots, &no_bust, &cfg(0.0));
    assert!(lowest(&stopped) > 1.675, "stopped at the gap: {}", lowest(&stopped));
    let wide = extract_strands(&field_with_gap(0.02), &roots, &no_bust, &cfg(8.0));
    // The gap spans 1.67..1.69: strands end above it, nothing traced into it is kept.
    assert!(lowest(&wide) > 1.69 - 1e-3, "{}", lowest(&wide));
}

/// A thin layer of hair lying on the head (one node of a 4 mm grid thick) down to
/// `MAX_POLAR_DEG`, its orientation along the meridians but tilted 3° outwards (as the
/// nearest-strand tangents of real hair lie off the layer's own curve): a step along the field
/// climbs off the layer's nodes, so without `recentre_mm` the strands stop a few centimetres
/// down; moved back sideways onto the layer they run on to its lower edge (the length from the
/// root's polar angle down to `MAX_POLAR_DEG` along the sphere), staying in the hair and
/// outside the head.
#[test]
fn strands_stay_on_a_thin_layer_over_the_head() {
    let cell = 0.004;
    let field = sphere_field(cell, R - 2.0 * cell..=R + 3.0 * cell, |r| (R..R + cell).contains(&r), 0.05, 0.0, 0);
    let roots = scalp_roots(1000);
    // Median of each strand's length over the layer's length from its root, and the checks.
    let ratios = |cfg: &ExtractConfig| {
        let result = extract_strands(&field, &roots, &head_sdf, cfg);
        let mut ratio: Vec<f32> = result
            .hairstyle
            .strands()
            .map(|s| {
                let length: f32 = s.windows(2).map(|w| (w[1] - w[0]).length()).sum();
                length / ((MAX_POLAR_DEG - polar_deg(s[0])).to_radians() * R)
            })
            .collect();
        ratio.sort_by(f32::total_cmp);
        (ratio.get(ratio.len() / 2).copied().unwrap_or(0.0), check(&result, &field, &roots, cfg, 0.05))
    };
    let (off, _) = ratios(&ExtractConfig { recentre_mm: 0.0, ..ExtractConfig::default() });
    let (on, c) = ratios(&ExtractConfig::default());
    let (near_hair, min_sdf) = (c.near_hair, c.min_sdf);
    eprintln!("median length / the layer's length from the root: recentring off {off:.3}, on {on:.3}");
    assert!(off < 0.7, "without recentring the strands stop early: {off}");
    assert!(on >= 0.9, "recentred strands run to the layer's edge: {on}");
    // One cell thick, the layer has holes on its lattice: points are kept in them (and beside it while a
    // strand comes back), never farther than a cell from its hair.
    assert!(near_hair >= 0.999, "{near_hair} of the points within a cell of hair");
    assert!(min_sdf >= -cell, "a point {} mm inside the head", -min_sdf * 1000.0);
}
