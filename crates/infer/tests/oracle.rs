//! Strand extraction from oracle fields of strands whose right answer is known (a straight
//! sheet, a ponytail through a tie, a bundle of helices): the field of the truth at the grid's
//! nodes ([`oracle_field`]), strands extracted from the truth's roots, then the figures of the
//! reconstruction benchmark asserted against the truth.

use glam::Vec3;
use hairtool_geometry::grid::GridSpec;
use hairtool_infer::agreement::strand_agreement;
use hairtool_infer::extract::{extract_strands, ExtractConfig};
use hairtool_infer::oracle::oracle_field;
use hairtool_strands::Hairstyle;

const STEP_M: f32 = 0.001;

/// Strands extracted from the oracle field of `truth` on a `cell_m` grid over its box.
fn reconstruct(truth: &Hairstyle, cell_m: f32, keep_m: f32) -> Hairstyle {
    reconstruct_with(truth, cell_m, keep_m, ExtractConfig::default())
}

/// [`reconstruct`] with another extraction configuration (`roots` is set to the truth's).
fn reconstruct_with(truth: &Hairstyle, cell_m: f32, keep_m: f32, cfg: ExtractConfig) -> Hairstyle {
    reconstruct_with_hole(truth, cell_m, keep_m, cfg, |_| false)
}

/// [`reconstruct_with`] on a field without the nodes where `hole` holds (no field there).
fn reconstruct_with_hole(
    truth: &Hairstyle,
    cell_m: f32,
    keep_m: f32,
    cfg: ExtractConfig,
    hole: impl Fn(Vec3) -> bool,
) -> Hairstyle {
    let (mut lo, mut hi) = (Vec3::INFINITY, Vec3::NEG_INFINITY);
    for p in truth.points() {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    let spec = GridSpec::covering(lo - Vec3::splat(0.01), hi + Vec3::splat(0.01), cell_m, 1);
    let nodes: Vec<u32> = (0..spec.len() as u32)
        .filter(|&n| {
            let [i, j, k] = spec.unindex(n as usize);
            !hole(spec.node_position(i, j, k))
        })
        .collect();
    let field = oracle_field(spec, &nodes, truth, STEP_M, keep_m);
    let roots: Vec<Vec3> = truth.strands().filter_map(|s| s.first().copied()).collect();
    let no_bust = |_: Vec3| 1.0f32;
    let cfg = ExtractConfig { roots: roots.len(), ..cfg };
    extract_strands(&field, &roots, &no_bust, &cfg).hairstyle
}

/// The benchmark's figures: at least 90 % of the truth within 5 mm, mean orientation error at
/// most 10°, median length within 15 %.
fn assert_bound(name: &str, rec: &Hairstyle, truth: &Hairstyle) {
    let a = strand_agreement(rec, truth, 5.0);
    let (lr, lt) = (a.reconstructed_length_mm.expect("strands"), a.truth_length_mm.expect("truth"));
    assert!(a.truth_points_near >= 0.9, "{name}: {:.1} % of the truth within 5 mm", 100.0 * a.truth_points_near);
    assert!(a.mean_deg.is_some_and(|d| d <= 10.0), "{name}: orientation error {:?}°", a.mean_deg);
    assert!((lr.median / lt.median - 1.0).abs() <= 0.15, "{name}: median length {} mm vs {} mm", lr.median, lt.median);
}

fn polyline(from: Vec3, to: Vec3, step: f32) -> Vec<Vec3> {
    let n = ((to - from).length() / step).ceil().max(1.0) as usize;
    (0..=n).map(|k| from.lerp(to, k as f32 / n as f32)).collect()
}

#[test]
fn straight_sheet() {
    // 60 strands side by side (1 mm apart) in two layers, 200 mm straight down.
    let mut strands = Vec::new();
    for layer in 0..2 {
        for i in 0..60 {
            let root = Vec3::new(-0.03 + i as f32 * 0.001, 1.8, layer as f32 * 0.002);
            strands.push(polyline(root, root - Vec3::Y * 0.2, 0.002));
        }
    }
    let truth = Hairstyle::from_strands(strands);
    let rec = reconstruct(&truth, 0.004, 0.0035);
    assert_bound("sheet", &rec, &truth);
}

#[test]
fn ponytail_through_a_tie() {
    // Roots on an arc of the "scalp" gather at a tie, then hang 150 mm below it.
    let tie = Vec3::new(0.0, 1.75, -0.12);
    let mut strands = Vec::new();
    for i in 0..80 {
        let a = (i as f32 / 79.0 - 0.5) * 2.0; // −1 … 1
        let root = Vec3::new(0.07 * a, 1.84 - 0.02 * a * a, -0.05);
        let at_tie = tie + Vec3::new(0.004 * a, 0.0, 0.001 * (i % 3) as f32);
        let mut s = polyline(root, at_tie, 0.002);
        let hang = polyline(at_tie, at_tie - Vec3::Y * 0.15 + Vec3::new(0.01 * a, 0.0, 0.0), 0.002);
        s.extend_from_slice(&hang[1..]);
        strands.push(s);
    }
    let truth = Hairstyle::from_strands(strands);
    let rec = reconstruct(&truth, 0.004, 0.0035);
    assert_bound("ponytail", &rec, &truth);
    // Strands run from the scalp through the tie to the ends.
    let through = rec
        .strands()
        .filter(|s| s.iter().any(|p| (*p - tie).length() < 0.01) && s.last().is_some_and(|p| p.y < tie.y - 0.13))
        .count();
    assert!(through as f32 >= 0.8 * rec.num_strands() as f32, "{through} of {} through the tie", rec.num_strands());
}

/// A high ponytail: nape hair runs up the back of the head to the tie, turns over it and hangs
/// down just behind the hair going up (6 mm apart, a grid cell and a half). Following the
/// field's sign keeps a strand on its own flow through the turn and down the tail, and
/// bending over a few steps takes it round the 3 mm turn; a line field (every node flipped to
/// agree) lets it run back along the opposite flow beside it.
#[test]
fn ponytail_over_the_tie_and_down_beside_the_nape() {
    let mut strands = Vec::new();
    let turn_r = 0.003;
    for i in 0..60 {
        let a = (i as f32 / 59.0 - 0.5) * 2.0; // −1 … 1
        let x = 0.004 * a;
        let root = Vec3::new(0.04 * a, 1.62, -0.09);
        let top = Vec3::new(x, 1.76, -0.10);
        let mut s = polyline(root, top, 0.002);
        // Over the tie: a half turn of radius 3 mm towards −z.
        for k in 1..=12 {
            let t = std::f32::consts::PI * k as f32 / 12.0;
            s.push(top + Vec3::new(0.0, turn_r * t.sin(), -turn_r * (1.0 - t.cos())));
        }
        let down = top + Vec3::new(0.0, 0.0, -2.0 * turn_r);
        let hang = polyline(down, down - Vec3::Y * 0.16, 0.002);
        s.extend_from_slice(&hang[1..]);
        strands.push(s);
    }
    let truth = Hairstyle::from_strands(strands);
    let signed = reconstruct(&truth, 0.004, 0.0035);
    let unsigned =
        reconstruct_with(&truth, 0.004, 0.0035, ExtractConfig { signed_advection: false, ..ExtractConfig::default() });
    let stopping = reconstruct_with(&truth, 0.004, 0.0035, ExtractConfig { turn_steps: 0, ..ExtractConfig::default() });
    let (a, b) = (strand_agreement(&signed, &truth, 5.0), strand_agreement(&unsigned, &truth, 5.0));
    let down_the_tail = |h: &Hairstyle| {
        h.strands().filter(|s| s.last().is_some_and(|p| p.y < 1.64 && p.z < -0.103)).count() as f32
            / h.num_strands().max(1) as f32
    };
    assert!(down_the_tail(&signed) >= 0.8, "{} of the strands end down the tail", down_the_tail(&signed));
    assert!(a.mean_deg.is_some_and(|d| d <= 10.0), "signed: orientation error {:?}°", a.mean_deg);
    assert!(a.truth_points_near >= 0.9, "signed: {:.1} % of the truth within 5 mm", 100.0 * a.truth_points_near);
    // What each switch buys, on the same field: without the sign, strands that went round the
    // turn run back up along the nape hair (about half here); without the bends, they stop at
    // the turn (none reach the tail).
    assert!(
        down_the_tail(&unsigned) < down_the_tail(&signed) - 0.2,
        "line field: {} down the tail ({:?}°), signed: {}",
        down_the_tail(&unsigned),
        b.mean_deg,
        down_the_tail(&signed)
    );
    assert!(down_the_tail(&stopping) < 0.2, "stopping at the turn: {} down the tail", down_the_tail(&stopping));
}

/// Radius and vertical pitch of a strand that winds about a vertical axis: the circle fitted
/// (least squares, Kåsa) to its points seen from above, and the rise per turn about its centre.
fn helix_of(points: &[Vec3]) -> Option<(f32, f32)> {
    let n = points.len() as f64;
    if n < 10.0 {
        return None;
    }
    // Solve x² + z² + D x + E z + F = 0 in the least-squares sense (3×3 normal equations).
    let mut m = [[0f64; 4]; 3];
    for p in points {
        let (x, z) = (p.x as f64, p.z as f64);
        let row = [x, z, 1.0];
        let rhs = -(x * x + z * z);
        for i in 0..3 {
            for j in 0..3 {
                m[i][j] += row[i] * row[j];
            }
            m[i][3] += row[i] * rhs;
        }
    }
    for c in 0..3 {
        let pivot = (c..3).max_by(|&a, &b| m[a][c].abs().total_cmp(&m[b][c].abs()))?;
        m.swap(c, pivot);
        if m[c][c].abs() < 1e-18 {
            return None;
        }
        let pivot_row = m[c];
        for (r, row) in m.iter_mut().enumerate() {
            if r != c {
                let f = row[c] / pivot_row[c];
                for (x, p) in row.iter_mut().zip(pivot_row).skip(c) {
                    *x -= f * p;
                }
            }
        }
    }
    let (d, e, f) = (m[0][3] / m[0][0], m[1][3] / m[1][1], m[2][3] / m[2][2]);
    let (cx, cz) = (-d / 2.0, -e / 2.0);
    let radius = (cx * cx + cz * cz - f).sqrt() as f32;
    let mut turn = 0.0f64;
    let angle = |p: &Vec3| (p.z as f64 - cz).atan2(p.x as f64 - cx);
    for w in points.windows(2) {
        let mut d = angle(&w[1]) - angle(&w[0]);
        while d > std::f64::consts::PI {
            d -= std::f64::consts::TAU;
        }
        while d < -std::f64::consts::PI {
            d += std::f64::consts::TAU;
        }
        turn += d;
    }
    let rise = (points[points.len() - 1].y - points[0].y).abs() as f64;
    (turn.abs() > 1.0).then(|| (radius, (rise * std::f64::consts::TAU / turn.abs()) as f32))
}

#[test]
fn helix_bundle_radius_and_pitch() {
    // A clump of 25 helices in phase (radius 11 mm, 28 mm rise per turn), axes 1.5 mm apart.
    let (radius, pitch) = (0.011f32, 0.028f32);
    let mut strands = Vec::new();
    for i in 0..5 {
        for j in 0..5 {
            let axis = Vec3::new(i as f32 * 0.0015, 0.0, j as f32 * 0.0015);
            let s: Vec<Vec3> = (0..=400)
                .map(|k| {
                    let t = k as f32 / 400.0 * 6.0 * std::f32::consts::TAU; // six turns
                    axis + Vec3::new(radius * t.cos(), 1.8 - pitch * t / std::f32::consts::TAU, radius * t.sin())
                })
                .collect();
            strands.push(s);
        }
    }
    let truth = Hairstyle::from_strands(strands);
    let rec = reconstruct(&truth, 0.002, 0.0025);
    assert_bound("helices", &rec, &truth);
    let fits: Vec<(f32, f32)> = rec.strands().filter_map(helix_of).collect();
    assert!(fits.len() * 2 >= rec.num_strands(), "{} of {} strands wind", fits.len(), rec.num_strands());
    let median = |mut v: Vec<f32>| {
        v.sort_by(f32::total_cmp);
        v[v.len() / 2]
    };
    let r = median(fits.iter().map(|f| f.0).collect());
    let p = median(fits.iter().map(|f| f.1).collect());
    assert!((r / radius - 1.0).abs() <= 0.1, "curl radius {} mm vs {} mm", r * 1000.0, radius * 1000.0);
    assert!((p / pitch - 1.0).abs() <= 0.1, "pitch {} mm vs {} mm", p * 1000.0, pitch * 1000.0);
}

/// What the field cannot say (issue 18, strands of straight, wavy and short hair 18–31 % too
/// long): where one strand ends when another goes on along the same path. Strands of equal
/// length (150 mm) in two rows, rooted 100 mm apart in height, the lower row starting among the
/// upper row's strands and hanging 100 mm below their tips. The oracle field there is hair all
/// along, with the same orientation, so the strands from the upper roots run on to the lower
/// row's tips (about 250 mm, +67 %) while those from the lower roots end at their own (150 mm):
/// the extraction stops at the end of the hair volume, and no rule on an occupancy and
/// orientation field alone tells the two rows apart.
#[test]
fn strands_on_the_same_path_run_to_the_end_of_the_hair_volume() {
    let mut strands = Vec::new();
    for i in 0..60 {
        let x = -0.03 + i as f32 * 0.001;
        for (root_y, z) in [(1.80, 0.0), (1.70, 0.001)] {
            let root = Vec3::new(x, root_y, z);
            strands.push(polyline(root, root - Vec3::Y * 0.15, 0.002));
        }
    }
    let truth = Hairstyle::from_strands(strands);
    let rec = reconstruct(&truth, 0.004, 0.0035);
    let a = strand_agreement(&rec, &truth, 5.0);
    assert!(a.truth_points_near >= 0.9, "{:.1} % of the truth within 5 mm", 100.0 * a.truth_points_near);
    let lengths_mm = |upper: bool| -> Vec<f64> {
        let mut l: Vec<f64> = rec
            .strands()
            .filter(|s| s.len() >= 2 && (s[0].y > 1.75) == upper)
            .map(|s| 1000.0 * hairtool_strands::stats::arc_length(s))
            .collect();
        l.sort_by(f64::total_cmp);
        l
    };
    let (upper, lower) = (lengths_mm(true), lengths_mm(false));
    assert!(upper.len() >= 50 && lower.len() >= 50, "{} upper, {} lower strands", upper.len(), lower.len());
    let median = |l: &[f64]| l[l.len() / 2];
    assert!((median(&lower) - 150.0).abs() <= 10.0, "lower roots: median {} mm (truth 150)", median(&lower));
    assert!((median(&upper) - 250.0).abs() <= 10.0, "upper roots: median {} mm (truth 150)", median(&upper));
}

/// Issue 18, ponytail strands stopping at the tie: around a tie the hair on a 4 mm grid has
/// holes longer than `max_gap_mm`. A sheet of strands 200 mm straight down whose field has a
/// hole of three node layers (12 mm outside the hair) 100 mm below the roots: with
/// `lookahead_gap_mm` 16 the strands cross it, the hair beyond agreeing with their heading;
/// without, they stop above it; with the rule but the hair beyond the hole running across
/// (a second sheet, horizontal), they stop above it too, where a blanket 16 mm `max_gap_mm`
/// runs them on into it.
#[test]
fn lookahead_gap_crosses_a_hole_where_agreeing_hair_lies_ahead() {
    let sheet = |x: f32, z: f32| polyline(Vec3::new(x, 1.8, z), Vec3::new(x, 1.6, z), 0.002);
    let across = |y: f32, z: f32| polyline(Vec3::new(-0.04, y, z), Vec3::new(0.04, y, z), 0.002);
    // The node layers at y 1.694, 1.698 and 1.702 (both grids' nodes lie at 1.59 m + k · 4 mm).
    let hole = |p: Vec3| (1.693..1.705).contains(&p.y);
    let on = ExtractConfig { lookahead_gap_mm: 16.0, ..ExtractConfig::default() };
    let off = ExtractConfig { lookahead_gap_mm: 0.0, ..ExtractConfig::default() };
    // Median length (mm) of the strands rooted at the top and the share of them ending below
    // the hole.
    let downward = |rec: &Hairstyle| {
        let mut l: Vec<f64> = rec
            .strands()
            .filter(|s| s.len() >= 2 && s[0].y > 1.79)
            .map(|s| 1000.0 * hairtool_strands::stats::arc_length(s))
            .collect();
        l.sort_by(f64::total_cmp);
        assert!(l.len() >= 50, "{} strands from the top", l.len());
        let below = rec.strands().filter(|s| s[0].y > 1.79 && s.last().is_some_and(|p| p.y < 1.69)).count();
        (l[l.len() / 2], below as f64 / l.len() as f64)
    };
    let mut strands = Vec::new();
    for i in 0..60 {
        for layer in 0..2 {
            strands.push(sheet(-0.03 + i as f32 * 0.001, layer as f32 * 0.002));
        }
    }
    let truth = Hairstyle::from_strands(strands.clone());
    let (crossed, crossed_below) = downward(&reconstruct_with_hole(&truth, 0.004, 0.0035, on.clone(), hole));
    let (stopped, stopped_below) = downward(&reconstruct_with_hole(&truth, 0.004, 0.0035, off, hole));
    assert!((crossed - 200.0).abs() <= 10.0 && crossed_below >= 0.9, "rule: {crossed} mm, {crossed_below} below");
    assert!(stopped <= 100.0 && stopped_below == 0.0, "no rule: {stopped} mm, {stopped_below} below");
    // Below the hole the hair runs across (the sheet's lower half replaced by a horizontal one).
    let mut crossing: Vec<Vec<Vec3>> =
        strands.iter().map(|s| s.iter().copied().filter(|p| p.y > 1.7).collect()).collect();
    crossing.extend((0..20).map(|k| across(1.69 - k as f32 * 0.002, 0.001)));
    let truth = Hairstyle::from_strands(crossing);
    let (across_len, across_below) = downward(&reconstruct_with_hole(&truth, 0.004, 0.0035, on, hole));
    assert!(across_len <= 100.0 && across_below == 0.0, "across: {across_len} mm, {across_below} below");
    // A blanket `max_gap_mm` as long runs them on into the hair across (about 150 mm).
    let blanket = ExtractConfig { max_gap_mm: 16.0, ..ExtractConfig::default() };
    let (_, blanket_below) = downward(&reconstruct_with_hole(&truth, 0.004, 0.0035, blanket, hole));
    assert!(blanket_below >= 0.9, "blanket gap: {blanket_below} below");
}

/// A tail fanning out below a tie from few roots: 10 root positions (15 strands each) gather
/// at a tie, then every strand runs down its own ray of a fan 60 mm wide and 20 mm deep. The
/// chains through the fan all grow back to those few roots; one guide per root leaves most of
/// the fan empty, keeping the chains whose tips lie apart (`duplicate_tip_mm`) fills it.
#[test]
fn a_fanned_tail_from_few_roots_is_filled_by_the_chains_sharing_them() {
    let tie = Vec3::new(0.0, 1.78, 0.0);
    let mut strands = Vec::new();
    for r in 0..10 {
        let root = Vec3::new(-0.03 + r as f32 * 0.0067, 1.84, 0.0);
        for k in 0..15 {
            let u = (r * 15 + k) as f32 / 149.0; // 0 … 1 over all strands
            let at_tie = tie + Vec3::new(0.004 * (u - 0.5), 0.0, 0.0);
            let tip = at_tie + Vec3::new(0.06 * (u - 0.5), -0.16, 0.02 * ((k % 5) as f32 / 4.0 - 0.5));
            let mut s = polyline(root, at_tie, 0.002);
            s.extend_from_slice(&polyline(at_tie, tip, 0.002)[1..]);
            strands.push(s);
        }
    }
    let truth = Hairstyle::from_strands(strands);
    let one =
        reconstruct_with(&truth, 0.004, 0.0035, ExtractConfig { duplicate_tip_mm: 0.0, ..ExtractConfig::default() });
    let shared = reconstruct(&truth, 0.004, 0.0035);
    let (a, b) = (strand_agreement(&one, &truth, 5.0), strand_agreement(&shared, &truth, 5.0));
    // Measured: 86.9 % with one guide per root, 98.4 % with the shared roots.
    assert!(b.truth_points_near >= 0.9, "{:.1} % of the truth within 5 mm", 100.0 * b.truth_points_near);
    assert!(a.truth_points_near + 0.1 < b.truth_points_near, "{} vs {}", a.truth_points_near, b.truth_points_near);
}
