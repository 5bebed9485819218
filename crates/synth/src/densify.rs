//! Densify: every strand resampled by arc length, with unit root → tip tangents.

use glam::Vec3;
use hairtool_strands::tags::{survey, Resampling, StrandMeasure, StyleTags};
use hairtool_strands::Hairstyle;
use rayon::prelude::*;

/// The dense hair cloud `P_dense`: positions, strand after strand, and their unit tangents.
#[derive(Debug, Clone, Default)]
pub struct DensePoints {
    pub positions: Vec<Vec3>,
    tangents: Tangents,
}

/// Where the tangents of [`DensePoints`] come from.
#[derive(Debug, Clone)]
enum Tangents {
    /// One per position, given.
    Given(Vec<Vec3>),
    /// Central differences within each strand ([`tangents`]), computed when asked for: bit `i`
    /// of `last` marks the last point of a strand. (Stored, they were 0.4 GB more for a
    /// DiffLocks-size hairstyle, read for only a few million uniform rows and query labels.)
    OfStrands { last: Vec<u64> },
}

impl Default for Tangents {
    fn default() -> Self {
        Self::Given(Vec::new())
    }
}

impl DensePoints {
    /// Points with given tangents; positions past the last tangent are dropped.
    pub fn with_tangents(mut positions: Vec<Vec3>, tangents: Vec<Vec3>) -> Self {
        positions.truncate(tangents.len());
        Self { positions, tangents: Tangents::Given(tangents) }
    }

    pub fn len(&self) -> usize {
        self.positions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// The unit tangent of point `i < len()` (zero where the strand does not move).
    #[inline]
    pub fn tangent(&self, i: usize) -> Vec3 {
        match &self.tangents {
            Tangents::Given(t) => t.get(i).copied().unwrap_or(Vec3::ZERO),
            Tangents::OfStrands { last } => {
                let is_last = |j: usize| (last[j / 64] >> (j % 64)) & 1 == 1;
                let p = &self.positions;
                // The cases of `tangents_into`, for the point's place in its strand.
                let d = match (i == 0 || is_last(i - 1), is_last(i)) {
                    (true, true) => Vec3::ZERO,
                    (true, false) => p[i + 1] - p[i],
                    (false, true) => p[i] - p[i - 1],
                    (false, false) => (p[i + 1] - p[i - 1]) * 0.5,
                };
                d.normalize_or_zero()
            }
        }
    }
}

/// Central-difference unit tangents of a polyline (one-sided at the ends), like numpy's
/// `gradient`; zero where the strand does not move.
pub fn tangents(points: &[Vec3]) -> Vec<Vec3> {
    let mut out = vec![Vec3::ZERO; points.len()];
    tangents_into(points, &mut out);
    out
}

/// [`tangents`] into `out` (of the same length).
pub fn tangents_into(points: &[Vec3], out: &mut [Vec3]) {
    let n = points.len();
    for (i, t) in out.iter_mut().enumerate().take(n) {
        let d = match (i, n) {
            (_, 0 | 1) => Vec3::ZERO,
            (0, _) => points[1] - points[0],
            (i, n) if i == n - 1 => points[n - 1] - points[n - 2],
            (i, _) => (points[i + 1] - points[i - 1]) * 0.5,
        };
        *t = d.normalize_or_zero();
    }
}

/// Resamples every strand at `step_m` of arc length (the tip included); tangents are the
/// central differences of each strand ([`DensePoints::tangent`]). Strands with fewer than 2
/// points or no length contribute nothing.
///
/// Two passes over the strands, in parallel: the first counts every strand's points, the
/// second writes them straight into place (no per-strand buffers: those were a second copy of
/// the whole cloud, 0.4 GB for a DiffLocks-size hairstyle).
pub fn densify(hair: &Hairstyle, step_m: f32) -> DensePoints {
    densify_with_tags(hair, step_m).0
}

/// [`densify`] and the hairstyle's [`StyleTags`] (`hairtool_strands::tags::style_tags`, the
/// same figures): the counting pass measures every strand for them as it walks it
/// ([`survey`]).
pub fn densify_with_tags(hair: &Hairstyle, step_m: f32) -> (DensePoints, Option<StyleTags>) {
    let strands: Vec<&[Vec3]> = hair.strands().collect();
    // One walk per strand and pass, without the arc-length pass of each (`Resampling`).
    let surveyed: Vec<Option<(Resampling, StrandMeasure)>> =
        strands.par_iter().map(|s| (s.len() >= 2).then(|| survey(s, step_m))).collect();
    let measures: Vec<StrandMeasure> = surveyed.iter().flatten().map(|s| s.1).collect();
    let plans: Vec<Option<Resampling>> =
        surveyed.into_iter().map(|s| s.map(|s| s.0).filter(|plan| plan.count() >= 2)).collect();
    let total = plans.iter().flatten().map(Resampling::count).sum();
    // Filled in parallel (a serial fill faults in the whole cloud on one thread).
    let mut positions = Vec::with_capacity(total);
    positions.par_extend(rayon::iter::repeat_n(Vec3::ZERO, total));
    let mut last = vec![0u64; total.div_ceil(64)];
    let mut jobs = Vec::with_capacity(strands.len());
    let (mut pos, mut end) = (positions.as_mut_slice(), 0usize);
    for (s, plan) in strands.iter().zip(&plans).filter_map(|(s, p)| p.map(|p| (s, p))) {
        let (here, rest) = pos.split_at_mut(plan.count());
        jobs.push((*s, plan, here));
        pos = rest;
        end += plan.count();
        last[(end - 1) / 64] |= 1 << ((end - 1) % 64);
    }
    jobs.into_par_iter().for_each(|(s, plan, out)| {
        let mut k = 0;
        plan.emit(s, |p| {
            out[k] = p;
            k += 1;
        });
    });
    (DensePoints { positions, tangents: Tangents::OfStrands { last } }, StyleTags::from_measures(&measures))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_strand_is_resampled_at_the_step_with_unit_tangents() {
        let hair = Hairstyle::from_strands([vec![Vec3::ZERO, Vec3::new(0.0, -0.1, 0.0)]]);
        let d = densify(&hair, 0.001);
        assert!((d.len() as i64 - 101).abs() <= 1, "{}", d.len());
        assert!((0..d.len()).all(|i| (d.tangent(i) - Vec3::NEG_Y).length() < 1e-5));
        for w in d.positions.windows(2) {
            assert!(((w[1] - w[0]).length() - 0.001).abs() < 1e-5);
        }
    }

    #[test]
    fn in_place_densify_is_the_per_strand_resampling() {
        use hairtool_strands::tags::resample_by_arc_length;
        // Uneven spacing, a repeated point, a single-point and a zero-length strand.
        let mut strands: Vec<Vec<Vec3>> = (0..50)
            .map(|s| {
                (0..(3 + s % 17))
                    .map(|i| {
                        let t = (i * i) as f32 * 0.0007 + s as f32 * 1e-4;
                        Vec3::new((40.0 * t).sin() * 0.01, 1.7 - t, s as f32 * 0.002)
                    })
                    .collect()
            })
            .collect();
        let repeated = strands[3][2];
        strands[3].insert(2, repeated);
        strands.push(vec![Vec3::ONE]);
        strands.push(vec![Vec3::ONE, Vec3::ONE]);
        let hair = Hairstyle::from_strands(strands.iter().cloned());
        let (d, tags) = densify_with_tags(&hair, 0.001);
        assert_eq!(tags, hairtool_strands::tags::style_tags(&hair));
        assert!(tags.is_some_and(|t| t.strands_measured > 0));
        let (mut positions, mut tangents_all) = (Vec::new(), Vec::new());
        for s in strands.iter().filter(|s| s.len() >= 2) {
            let p = resample_by_arc_length(s, 0.001);
            if p.len() >= 2 {
                tangents_all.extend(tangents(&p));
                positions.extend(p);
            }
        }
        assert_eq!(d.positions, positions);
        assert_eq!((0..d.len()).map(|i| d.tangent(i)).collect::<Vec<_>>(), tangents_all);
    }
}
