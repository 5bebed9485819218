//! Style tags from geometry alone: curliness from the turning-angle sum, and a length class.
//!
//! Units: metres (apply the frame preset first). Definitions:
//!
//! - **turning-angle sum** of a polyline: Σ over consecutive segments of the angle between
//!   them (radians), zero-length segments skipped ([`turning_angle_sum`]).
//! - **strand curliness**: the turning-angle sum of the strand resampled by arc length every
//!   [`CURL_STEP_M`] (5 mm), divided by the strand's arc length, in rad/m. Resampling makes it
//!   independent of how densely the file samples the strand and damps sub-millimetre
//!   reconstruction noise; a circle of radius r gives ≈ 1/r (a curl of 1 cm radius ≈ 100
//!   rad/m). Curls tighter than ~5 mm radius are under-sampled and under-measured, yet still
//!   far above the curly threshold.
//! - **hairstyle curliness**: the median strand curliness over strands at least
//!   [`MIN_STRAND_M`] long (shorter ones have too few resampled angles to say anything).
//! - **curl class** by hairstyle curliness: `straight` below [`WAVY_FROM_RAD_PER_M`] (15),
//!   `wavy` below [`CURLY_FROM_RAD_PER_M`] (40), `curly` above. A sine wave of amplitude A and
//!   wavelength λ turns ≈ 4·atan(2πA/λ) per λ: 1 cm / 10 cm waves give ~20 rad/m, a helix of
//!   1 cm radius and 2 cm pitch ~90 rad/m; straight hair falling over the head bends only
//!   ~1–2 rad over its length (well under 10 rad/m).
//! - **length class** by the median arc length of the strands: `short` below
//!   [`MEDIUM_FROM_M`] (0.15 m), `medium` below [`LONG_FROM_M`] (0.30 m, about shoulder
//!   length from the crown), `long` above.

use glam::{DVec3, Vec3};
use rayon::prelude::*;
use serde::Serialize;

use crate::stats::{arc_length, median_sorted};
use crate::Hairstyle;

/// Resampling step for curliness, metres.
pub const CURL_STEP_M: f32 = 0.005;
/// Strands shorter than this (metres) do not vote on curliness.
pub const MIN_STRAND_M: f64 = 0.02;
/// Hairstyle curliness (rad/m) from which hair is `wavy`.
pub const WAVY_FROM_RAD_PER_M: f64 = 15.0;
/// Hairstyle curliness (rad/m) from which hair is `curly`.
pub const CURLY_FROM_RAD_PER_M: f64 = 40.0;
/// Median strand length (metres) from which hair is `medium`.
pub const MEDIUM_FROM_M: f64 = 0.15;
/// Median strand length (metres) from which hair is `long`.
pub const LONG_FROM_M: f64 = 0.30;

/// Curl class of a hairstyle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum CurlClass {
    Straight,
    Wavy,
    Curly,
}

impl CurlClass {
    /// The class of a hairstyle curliness in rad/m.
    pub fn from_curliness(rad_per_m: f64) -> Self {
        if rad_per_m >= CURLY_FROM_RAD_PER_M {
            Self::Curly
        } else if rad_per_m >= WAVY_FROM_RAD_PER_M {
            Self::Wavy
        } else {
            Self::Straight
        }
    }
}

/// Length class of a hairstyle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum LengthClass {
    Short,
    Medium,
    Long,
}

impl LengthClass {
    /// The class of a median strand length in metres.
    pub fn from_median_length(m: f64) -> Self {
        if m >= LONG_FROM_M {
            Self::Long
        } else if m >= MEDIUM_FROM_M {
            Self::Medium
        } else {
            Self::Short
        }
    }
}

/// Style tags of a hairstyle, as stored in synthesis outputs and manifests.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StyleTags {
    /// Median strand curliness, rad/m.
    pub curliness_rad_per_m: f64,
    pub curl: CurlClass,
    /// Median arc length of the strands with at least two points, metres.
    pub median_length_m: f64,
    pub length: LengthClass,
    /// Strands that voted on curliness (at least [`MIN_STRAND_M`] long).
    pub strands_measured: usize,
}

/// Sum of the angles (radians) between consecutive non-degenerate segments of a polyline,
/// each angle computed as `atan2(|a × b|, a · b)` in f64 ([`angle_of`]; exact for nearly
/// parallel segments, where `acos` of an f32 dot product would add a noise floor of ~1e-3 rad
/// per vertex).
pub fn turning_angle_sum(strand: &[Vec3]) -> f64 {
    let mut sum = TurningSum::default();
    strand.iter().for_each(|&p| sum.push(p));
    sum.total
}

/// [`turning_angle_sum`] of the points pushed so far, one at a time (no buffer of them).
#[derive(Debug, Default)]
struct TurningSum {
    total: f64,
    last: Option<Vec3>,
    previous: Option<DVec3>,
}

impl TurningSum {
    #[inline]
    fn push(&mut self, p: Vec3) {
        if let Some(a) = self.last.replace(p) {
            let d = (p - a).as_dvec3();
            if d == DVec3::ZERO || !d.is_finite() {
                return;
            }
            if let Some(q) = self.previous {
                self.total += angle_of(q.cross(d).length(), q.dot(d));
            }
            self.previous = Some(d);
        }
    }
}

/// `sine.atan2(cosine)` for `sine ≥ 0` (an angle in `[0, π]`), within 2 ulp of it (tested
/// against `f64::atan2`): Cephes' arctangent (S. L. Moshier; the reduction to `[0, 0.66]` and
/// its rational approximation). In place of glibc's `atan2` it takes 0.07–0.09 s off the style
/// tags' walk over a DiffLocks-size hairstyle (7 M angles, one core).
#[inline]
#[allow(clippy::excessive_precision)] // The constants as Cephes publishes them.
fn angle_of(sine: f64, cosine: f64) -> f64 {
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};
    /// `π/2` is `FRAC_PI_2 + MORE_BITS`.
    const MORE_BITS: f64 = 6.123233995736765886130e-17;
    const TAN_3PI_8: f64 = 2.41421356237309504880;
    /// The arctangent of `x ∈ [0, 0.66]`.
    #[inline(always)]
    fn series(x: f64) -> f64 {
        const P: [f64; 5] = [
            -8.750608600031904122785e-01,
            -1.615753718733365076637e+01,
            -7.500855792314704667340e+01,
            -1.228866684490136173410e+02,
            -6.485021904942025371773e+01,
        ];
        const Q: [f64; 5] = [
            2.485846490142306297962e+01,
            1.650270098316988542046e+02,
            4.328810604912902668951e+02,
            4.853903996359136964868e+02,
            1.945506571482613964425e+02,
        ];
        let z = x * x;
        let num = (((P[0] * z + P[1]) * z + P[2]) * z + P[3]) * z + P[4];
        let den = ((((z + Q[0]) * z + Q[1]) * z + Q[2]) * z + Q[3]) * z + Q[4];
        x * (z * num / den) + x
    }
    /// The arctangent of `x ≥ 0`.
    #[inline(always)]
    fn atan(x: f64) -> f64 {
        if x <= 0.66 {
            series(x)
        } else if x > TAN_3PI_8 {
            FRAC_PI_2 - series(1.0 / x) + MORE_BITS
        } else {
            FRAC_PI_4 + series((x - 1.0) / (x + 1.0)) + 0.5 * MORE_BITS
        }
    }
    if !(sine >= 0.0 && sine.is_finite() && cosine.is_finite()) || (sine == 0.0 && cosine == 0.0) {
        // NaN, infinities and signed zeros as `atan2` has them (never from finite segments).
        return sine.atan2(cosine);
    }
    if cosine > 0.0 {
        atan(sine / cosine)
    } else if cosine < 0.0 {
        PI - atan(sine / -cosine)
    } else {
        FRAC_PI_2
    }
}

/// Most points [`resample_by_arc_length`] returns; longer outputs get a longer step.
pub const MAX_RESAMPLED_POINTS: usize = 1 << 20;

/// Points every `step` of arc length from the root, plus the tip. The step grows when the
/// strand would need more than [`MAX_RESAMPLED_POINTS`] (a file in the wrong unit); a strand
/// with a non-finite point, or a step that is not positive, comes back unchanged.
pub fn resample_by_arc_length(strand: &[Vec3], step: f32) -> Vec<Vec3> {
    let mut out = Vec::new();
    resample_by_arc_length_each(strand, step, |p| out.push(p));
    out
}

/// [`resample_by_arc_length`] without allocating: hands the points to `emit` in order and
/// returns how many there were (the same points, bit for bit).
pub fn resample_by_arc_length_each(strand: &[Vec3], step: f32, emit: impl FnMut(Vec3)) -> usize {
    resample_of_length_each(strand, step, arc_length(strand), emit)
}

/// [`resample_by_arc_length_each`] of a strand whose [`arc_length`] is `length`.
fn resample_of_length_each(strand: &[Vec3], step: f32, length: f64, mut emit: impl FnMut(Vec3)) -> usize {
    let total = length as f32;
    if step.is_nan() || step <= 0.0 || !total.is_finite() {
        strand.iter().for_each(|&p| emit(p));
        return strand.len();
    }
    walk(strand, arc_length_step(step, total), usize::MAX, emit).unwrap_or(0)
}

/// The step of the arc-length path for a strand `total` long: `step`, grown so that the strand
/// takes at most [`MAX_RESAMPLED_POINTS`] of them.
#[inline]
fn arc_length_step(step: f32, total: f32) -> f32 {
    step.max(total / MAX_RESAMPLED_POINTS as f32)
}

/// Most points of a walk that stands for the arc-length path ([`Resampling`]).
const WALK_ONLY_POINTS: usize = MAX_RESAMPLED_POINTS / 4;

/// The walk of [`resample_by_arc_length_each`] with its step chosen: the root, a point every
/// `step`, the tip. `None` (and some points emitted) at a segment whose length is not finite,
/// or past `limit` points (the step of the arc-length path keeps every walk short, and a step
/// below the f32 spacing of a long segment would never get past it).
#[inline]
fn walk(strand: &[Vec3], step: f32, limit: usize, mut emit: impl FnMut(Vec3)) -> Option<usize> {
    let Some(&root) = strand.first() else { return Some(0) };
    let mut walker = Walker::start(root, step, &mut emit);
    for w in strand.windows(2) {
        let (a, b) = (w[0], w[1]);
        let len = a.distance(b);
        if !len.is_finite() || !walker.segment(a, b, len, limit, &mut emit) {
            return None;
        }
    }
    Some(walker.finish(strand, &mut emit))
}

/// The state of one [`walk`] between segments, so that several walks (at different steps) can
/// share one pass over a strand and its segment lengths ([`survey`]).
struct Walker {
    step: f32,
    /// Distance still to walk before the next sample.
    to_next: f32,
    last: Vec3,
    count: usize,
}

impl Walker {
    /// A walk at `step` from `root`, which it emits.
    #[inline(always)]
    fn start(root: Vec3, step: f32, emit: &mut impl FnMut(Vec3)) -> Self {
        emit(root);
        Self { step, to_next: step, last: root, count: 1 }
    }

    /// Walks segment `a → b` of finite length `len`; false once past `limit` points.
    #[inline(always)]
    fn segment(&mut self, a: Vec3, b: Vec3, len: f32, limit: usize, emit: &mut impl FnMut(Vec3)) -> bool {
        let mut at = 0.0;
        while len - at >= self.to_next {
            at += self.to_next;
            self.last = a.lerp(b, at / len);
            emit(self.last);
            self.count += 1;
            if self.count > limit {
                return false;
            }
            self.to_next = self.step;
        }
        self.to_next -= len - at;
        true
    }

    /// Emits the tip unless the last sample is on it; the number of points.
    #[inline(always)]
    fn finish(&mut self, strand: &[Vec3], emit: &mut impl FnMut(Vec3)) -> usize {
        if let Some(&tip) = strand.last() {
            if tip.distance(self.last) > self.step * 1e-3 {
                emit(tip);
                self.count += 1;
            }
        }
        self.count
    }
}

/// How [`resample_by_arc_length_each`] samples one strand at one step, found without its
/// arc-length pass where that gives the same points. A point of the walk stands for at most
/// twice the step of arc length, even where the f32 spacing of a long segment rounds its
/// advance; so a strand of finite segments walked in at most [`WALK_ONLY_POINTS`] points (a
/// quarter of `MAX_RESAMPLED_POINTS`) is shorter than `MAX_RESAMPLED_POINTS` steps, the
/// arc-length path would not grow the
/// step, and the walk alone is the resampling. Densify counts every strand's points, then
/// writes them, with one walk each.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Resampling {
    count: usize,
    step: f32,
    /// The walk alone gives the points (else the arc-length path does).
    walk_only: bool,
}

impl Resampling {
    /// How `strand` is resampled at `step`.
    pub fn of(strand: &[Vec3], step: f32) -> Self {
        if step > 0.0 {
            if let Some(count) = walk(strand, step, WALK_ONLY_POINTS, |_| {}) {
                return Self { count, step, walk_only: true };
            }
        }
        Self { count: resample_by_arc_length_each(strand, step, |_| {}), step, walk_only: false }
    }

    /// The number of points.
    pub fn count(&self) -> usize {
        self.count
    }

    /// Hands the points of [`resample_by_arc_length_each`] to `emit`, for the strand this was
    /// made [`of`](Self::of); returns their number.
    pub fn emit(&self, strand: &[Vec3], emit: impl FnMut(Vec3)) -> usize {
        if self.walk_only {
            walk(strand, self.step, usize::MAX, emit).unwrap_or(0)
        } else {
            resample_by_arc_length_each(strand, self.step, emit)
        }
    }
}

/// Curliness of one strand in rad/m (see the module docs); `None` for strands shorter than
/// [`MIN_STRAND_M`] or with a non-finite point.
pub fn strand_curliness(strand: &[Vec3]) -> Option<f64> {
    curliness_of_length(strand, arc_length(strand))
}

/// [`strand_curliness`] of a strand whose [`arc_length`] is `length`; the resampled points
/// go straight into the turning-angle sum.
fn curliness_of_length(strand: &[Vec3], length: f64) -> Option<f64> {
    if !votes(length) {
        return None;
    }
    let mut sum = TurningSum::default();
    resample_of_length_each(strand, CURL_STEP_M, length, |p| sum.push(p));
    Some(sum.total / length)
}

/// Whether a strand of arc length `length` votes on curliness (at least [`MIN_STRAND_M`]).
#[inline]
fn votes(length: f64) -> bool {
    length.is_finite() && length >= MIN_STRAND_M
}

/// What one strand gives the style tags: its arc length and its curliness.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StrandMeasure {
    pub length_m: f64,
    /// [`strand_curliness`], rad/m.
    pub curliness_rad_per_m: Option<f64>,
}

impl StrandMeasure {
    /// The measure of one strand (of at least two points, for [`StyleTags::from_measures`]).
    pub fn of(strand: &[Vec3]) -> Self {
        let length = arc_length(strand);
        Self { length_m: length, curliness_rad_per_m: curliness_of_length(strand, length) }
    }
}

/// [`Resampling::of`] and [`StrandMeasure::of`] of a strand in one pass over its segments,
/// each segment's length computed once for the arc length, the resampling's walk at `step`
/// and the curliness walk at [`CURL_STEP_M`], the same sums in the same order (so the same
/// results, bit for bit). Densify uses it, so that the style tags cost no pass of their own
/// over the strands (three reads of a DiffLocks-size hairstyle's 307 MB and three square roots
/// per segment became one). The rare strands that need another path (a non-finite segment, a
/// walk past its point limit, a length whose curliness step grows) take the two functions.
pub fn survey(strand: &[Vec3], step: f32) -> (Resampling, StrandMeasure) {
    let apart = || (Resampling::of(strand, step), StrandMeasure::of(strand));
    let Some(&root) = strand.first() else { return apart() };
    let mut sum = TurningSum::default();
    let mut turn = |p: Vec3| sum.push(p);
    let mut skip = |_: Vec3| {};
    let mut dense = (step > 0.0).then(|| Walker::start(root, step, &mut skip));
    let mut curl = Walker::start(root, CURL_STEP_M, &mut turn);
    // `arc_length`'s sum: a float sum starts from −0.
    let mut length = -0.0f64;
    for w in strand.windows(2) {
        let (a, b) = (w[0], w[1]);
        let len = a.distance(b);
        if !len.is_finite() {
            return apart();
        }
        length += f64::from(len);
        if let Some(walker) = &mut dense {
            if !walker.segment(a, b, len, WALK_ONLY_POINTS, &mut skip) {
                dense = None;
            }
        }
        if !curl.segment(a, b, len, MAX_RESAMPLED_POINTS, &mut turn) {
            return apart();
        }
    }
    let resampling = match &mut dense {
        Some(walker) => Resampling { count: walker.finish(strand, &mut skip), step, walk_only: true },
        None => Resampling::of(strand, step),
    };
    // The curliness walk's step as the arc-length path chooses it.
    if arc_length_step(CURL_STEP_M, length as f32) != CURL_STEP_M {
        return (resampling, StrandMeasure::of(strand));
    }
    curl.finish(strand, &mut turn);
    let curliness_rad_per_m = votes(length).then(|| sum.total / length);
    (resampling, StrandMeasure { length_m: length, curliness_rad_per_m })
}

impl StyleTags {
    /// The tags of a hairstyle from the [`StrandMeasure`]s of its strands of at least two
    /// points, in any order; `None` for none.
    pub fn from_measures(measures: &[StrandMeasure]) -> Option<Self> {
        // Both lists are sorted, so the order of the measures does not matter.
        let mut lengths: Vec<f64> = measures.iter().map(|m| m.length_m).collect();
        lengths.sort_unstable_by(f64::total_cmp);
        let median_length_m = median_sorted(&lengths)?;
        let mut curl: Vec<f64> = measures.iter().filter_map(|m| m.curliness_rad_per_m).collect();
        curl.sort_unstable_by(f64::total_cmp);
        let curliness_rad_per_m = median_sorted(&curl).unwrap_or(0.0);
        Some(Self {
            curliness_rad_per_m,
            curl: CurlClass::from_curliness(curliness_rad_per_m),
            median_length_m,
            length: LengthClass::from_median_length(median_length_m),
            strands_measured: curl.len(),
        })
    }
}

/// Style tags of a hairstyle in metres; `None` when no strand has two points.
pub fn style_tags(hair: &Hairstyle) -> Option<StyleTags> {
    // In parallel over the strands (a DiffLocks-size hairstyle: 100 000 strands, 0.8 s on one
    // core); each figure is the same wherever it is computed.
    let per: Vec<StrandMeasure> = (0..hair.num_strands())
        .into_par_iter()
        .map(|i| hair.strand(i))
        .filter(|s| s.len() >= 2)
        .map(StrandMeasure::of)
        .collect();
    StyleTags::from_measures(&per)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f32::consts::TAU;

    /// A helix of `radius`, `pitch` and `turns` along −y, sampled every `step`.
    fn helix(radius: f32, pitch: f32, turns: f32, samples: usize) -> Vec<Vec3> {
        (0..samples)
            .map(|k| {
                let t = turns * TAU * k as f32 / (samples - 1) as f32;
                Vec3::new(radius * t.cos(), -pitch * t / TAU, radius * t.sin())
            })
            .collect()
    }

    fn line(length: f32, samples: usize) -> Vec<Vec3> {
        (0..samples).map(|k| Vec3::new(0.0, -length * k as f32 / (samples - 1) as f32, 0.0)).collect()
    }

    #[test]
    fn turning_angles_of_simple_shapes() {
        assert_eq!(turning_angle_sum(&line(1.0, 10)), 0.0);
        let square = [Vec3::ZERO, Vec3::X, Vec3::X + Vec3::Y, Vec3::Y, Vec3::Y];
        assert!((turning_angle_sum(&square) - std::f64::consts::PI).abs() < 1e-6);
        assert_eq!(turning_angle_sum(&[Vec3::ZERO]), 0.0);
    }

    #[test]
    fn resampling_keeps_the_ends_and_spacing() {
        let r = resample_by_arc_length(&line(0.1, 7), 0.01);
        assert_eq!(r.len(), 11);
        assert!(r.windows(2).all(|w| (w[0].distance(w[1]) - 0.01).abs() < 1e-5));
        assert!((r[10].y + 0.1).abs() < 1e-6);
        // Degenerate inputs never loop or blow up.
        assert_eq!(resample_by_arc_length(&[Vec3::ZERO, Vec3::INFINITY], 0.01).len(), 2);
        assert_eq!(resample_by_arc_length(&line(1.0, 3), 0.0).len(), 3);
        assert!(resample_by_arc_length(&line(1e30, 3), 0.01).len() <= MAX_RESAMPLED_POINTS + 2);
    }

    #[test]
    fn the_resampling_plan_gives_the_points_of_the_arc_length_path() {
        let mut strands = vec![
            helix(0.01, 0.02, 5.0, 300),
            line(0.3, 100),
            line(0.0, 4),
            vec![Vec3::ZERO],
            vec![],
            vec![Vec3::ZERO, Vec3::INFINITY, Vec3::ONE],
            vec![Vec3::ZERO, Vec3::NAN],
            vec![Vec3::ZERO, Vec3::splat(3e38), Vec3::splat(-3e38)],
            // Long enough that the step grows; either side of the walk's limit at 1 mm; a
            // segment whose f32 spacing is above the step (the bare walk never gets past it).
            line(1e4, 3),
            line(0.001 * (MAX_RESAMPLED_POINTS / 4 - 8) as f32, 300),
            line(0.001 * (MAX_RESAMPLED_POINTS / 4 + 8) as f32, 300),
            vec![Vec3::ZERO, Vec3::new(0.0, -1e6, 0.0)],
        ];
        strands.push(strands[0].iter().map(|p| *p * 1e-3).collect());
        for s in &strands {
            for step in [0.001f32, 0.005, 0.0, -1.0, f32::NAN] {
                let mut want = Vec::new();
                let n = resample_by_arc_length_each(s, step, |p| want.push(p));
                let plan = Resampling::of(s, step);
                let mut got = Vec::new();
                assert_eq!(plan.emit(s, |p| got.push(p)), n);
                assert_eq!(plan.count(), n);
                // Bit for bit (NaN points compared by their bits).
                let bits = |v: &[Vec3]| v.iter().map(|p| p.to_array().map(f32::to_bits)).collect::<Vec<_>>();
                assert_eq!(bits(&got), bits(&want), "{} points at step {step}", s.len());
            }
        }
        let walked = |len: usize| Resampling::of(&line(0.001 * len as f32, 300), 0.001).walk_only;
        assert!(walked(MAX_RESAMPLED_POINTS / 4 - 8) && !walked(MAX_RESAMPLED_POINTS / 4 + 8));
        // The curliness without a buffer is the turning-angle sum of the resampled points.
        let h = helix(0.01, 0.02, 5.0, 300);
        let want = turning_angle_sum(&resample_by_arc_length(&h, CURL_STEP_M)) / arc_length(&h);
        assert_eq!(strand_curliness(&h), Some(want));
    }

    #[test]
    fn a_helix_is_curlier_than_a_line_and_independent_of_sampling() {
        let coarse = strand_curliness(&helix(0.01, 0.02, 5.0, 200)).unwrap();
        let fine = strand_curliness(&helix(0.01, 0.02, 5.0, 2000)).unwrap();
        let straight = strand_curliness(&line(0.3, 100)).unwrap();
        // κ = r / (r² + (p/2π)²) ≈ 90.8 rad/m; the 5 mm polygon gives a little less.
        assert!(coarse > 75.0 && coarse < 95.0, "{coarse}");
        assert!((coarse - fine).abs() < 0.05 * fine, "{coarse} vs {fine}");
        assert_eq!(straight, 0.0);
        assert!(strand_curliness(&line(0.01, 5)).is_none());
    }

    #[test]
    fn classes_and_thresholds() {
        let curly = Hairstyle::from_strands((0..5).map(|_| helix(0.01, 0.02, 5.0, 300)));
        let t = style_tags(&curly).unwrap();
        assert_eq!((t.curl, t.strands_measured), (CurlClass::Curly, 5));
        let straight = Hairstyle::from_strands((0..5).map(|_| line(0.4, 50)));
        let t = style_tags(&straight).unwrap();
        assert_eq!((t.curl, t.length), (CurlClass::Straight, LengthClass::Long));
        // Waves of 1 cm amplitude, 10 cm wavelength: ~20 rad/m.
        let wave: Vec<Vec3> = (0..400)
            .map(|k| {
                let y = 0.4 * k as f32 / 399.0;
                Vec3::new(0.01 * (TAU * y / 0.1).sin(), -y, 0.0)
            })
            .collect();
        let t = style_tags(&Hairstyle::from_strands([wave])).unwrap();
        assert_eq!(t.curl, CurlClass::Wavy, "{t:?}");
        assert_eq!(CurlClass::from_curliness(14.9), CurlClass::Straight);
        assert_eq!(CurlClass::from_curliness(15.0), CurlClass::Wavy);
        assert_eq!(CurlClass::from_curliness(40.0), CurlClass::Curly);
        assert_eq!(LengthClass::from_median_length(0.149), LengthClass::Short);
        assert_eq!(LengthClass::from_median_length(0.15), LengthClass::Medium);
        assert_eq!(LengthClass::from_median_length(0.3), LengthClass::Long);
        assert!(style_tags(&Hairstyle::from_strands([vec![Vec3::ZERO]])).is_none());
        assert_eq!(serde_json::to_value(t).unwrap()["curl"], "wavy");
    }

    #[test]
    fn one_pass_survey_is_the_two_measures_bit_for_bit() {
        let bits = |m: StrandMeasure| (m.length_m.to_bits(), m.curliness_rad_per_m.map(f64::to_bits));
        let plan_bits = |p: Resampling| (p.count, p.step.to_bits(), p.walk_only);
        let uneven: Vec<Vec3> = (0..60)
            .map(|i| Vec3::new(((i * i) as f32 * 0.01).sin() * 0.02, -0.0013 * (i * i) as f32 * 0.1, 0.0))
            .collect();
        let mut repeated = helix(0.008, 0.015, 4.0, 200);
        repeated.insert(50, repeated[50]);
        let mut broken = line(0.3, 40);
        broken[20].x = f32::NAN;
        let strands = [
            helix(0.01, 0.02, 5.0, 300),
            line(0.4, 50),
            uneven,
            repeated,
            broken,
            // Kilometres long (a file in the wrong unit): the walks' limits and the curliness
            // step's growth take the other path.
            line(10_000.0, 3),
            line(300.0, 3),
            vec![Vec3::ONE],
            vec![Vec3::ONE, Vec3::ONE],
            vec![],
        ];
        for (k, s) in strands.iter().enumerate() {
            for step in [0.001, 0.0005, 0.0, -1.0, f32::NAN] {
                let (plan, measure) = survey(s, step);
                assert_eq!(plan_bits(plan), plan_bits(Resampling::of(s, step)), "strand {k}, step {step}");
                assert_eq!(bits(measure), bits(StrandMeasure::of(s)), "strand {k}, step {step}");
            }
        }
    }

    #[test]
    fn angles_are_atan2_within_two_ulp() {
        let ulps = |a: f64, b: f64| (a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs();
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        let mut worst = 0;
        for k in 0..2_000_000u64 {
            // Magnitudes over many decades, every sign of the cosine, and the reduction's seams.
            let e = |r: u64| 2f64.powi((r % 80) as i32 - 40);
            let (s, c) = match k % 4 {
                0 => {
                    (e(next()) * (next() as f64 / u64::MAX as f64), e(next()) * (next() as f64 / u64::MAX as f64 - 0.5))
                }
                1 => (next() as f64 / u64::MAX as f64, 1.0),
                2 => ((next() as f64 / u64::MAX as f64) * 1e-9, -1.0),
                _ => (
                    1.0,
                    [0.66, 2.414_213_562_373_095, 1.0][(k / 4 % 3) as usize]
                        * (1.0 + ((next() % 64) as f64 - 32.0) * f64::EPSILON),
                ),
            };
            let (ours, std) = (angle_of(s, c), s.atan2(c));
            assert!(ulps(ours, std) <= 2, "angle_of({s:e}, {c:e}) = {ours:e}, atan2 {std:e}");
            worst = worst.max(ulps(ours, std));
        }
        assert!(worst >= 1, "the test should reach inputs where the two round differently");
        for (s, c) in [
            (0.0, 1.0),
            (0.0, -1.0),
            (1.0, 0.0),
            (0.0, 0.0),
            (f64::NAN, 1.0),
            (f64::INFINITY, 1.0),
            (1.0, f64::NEG_INFINITY),
        ] {
            let (ours, std) = (angle_of(s, c), s.atan2(c));
            assert!(
                ours.to_bits() == std.to_bits() || ours.is_nan() && std.is_nan(),
                "({s}, {c}): {ours} against {std}"
            );
        }
    }
}
