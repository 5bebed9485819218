//! hairutil's dataset verbs on a [`Hairstyle`]: resampling every strand to a number of points
//! or a spacing, a seeded subset of strands, and filters by length, point count and box. Each
//! returns the new hairstyle and an [`EditReport`] of what changed.

use glam::Vec3;
use rand::SeedableRng;
use serde::{Deserialize, Serialize};

use crate::hairstyle::Hairstyle;
use crate::stats::arc_length;
use crate::tags::resample_by_arc_length;

/// Why an edit cannot be made.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum EditError {
    #[error("a strand needs at least 2 points to be resampled to, not {0}")]
    TooFewPoints(usize),
    #[error("the spacing must be a positive length, not {0} mm")]
    BadSpacing(f32),
    #[error("the {what} bounds are crossed: minimum {min} > maximum {max}")]
    CrossedBounds { what: &'static str, min: f64, max: f64 },
}

/// What an edit did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct EditReport {
    pub strands_in: usize,
    pub points_in: usize,
    pub strands_out: usize,
    pub points_out: usize,
    /// Strands left out: degenerate ones (resampling: fewer than 2 points, no length or a
    /// non-finite point), or those the subset or the filter does not keep.
    pub strands_dropped: usize,
}

impl EditReport {
    fn of(before: &Hairstyle, after: &Hairstyle) -> Self {
        Self {
            strands_in: before.num_strands(),
            points_in: before.num_points(),
            strands_out: after.num_strands(),
            points_out: after.num_points(),
            strands_dropped: before.num_strands() - after.num_strands(),
        }
    }
}

/// How [`resample`] resamples.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Resample {
    /// Exactly this many points per strand, evenly spaced by arc length, root and tip kept.
    Points(usize),
    /// A point every this many millimetres of arc length from the root, and the tip.
    SpacingMm(f32),
}

fn resamplable(s: &[Vec3]) -> bool {
    s.len() >= 2 && s.iter().all(|p| p.is_finite()) && arc_length(s) > 0.0
}

/// `n` points evenly spaced by arc length along `s` (`n ≥ 2`; `s` resamplable).
fn even_points(s: &[Vec3], n: usize) -> Vec<Vec3> {
    let cumulative: Vec<f64> = std::iter::once(0.0)
        .chain(s.windows(2).scan(0.0f64, |acc, w| {
            *acc += (w[1] - w[0]).length() as f64;
            Some(*acc)
        }))
        .collect();
    let total = cumulative[cumulative.len() - 1];
    let mut out = Vec::with_capacity(n);
    let mut seg = 0usize;
    for k in 0..n {
        if k == n - 1 {
            out.push(s[s.len() - 1]);
            break;
        }
        let target = total * k as f64 / (n - 1) as f64;
        while seg + 2 < cumulative.len() && cumulative[seg + 1] < target {
            seg += 1;
        }
        let (a, b) = (cumulative[seg], cumulative[seg + 1]);
        let t = if b > a { ((target - a) / (b - a)) as f32 } else { 0.0 };
        out.push(s[seg].lerp(s[seg + 1], t.clamp(0.0, 1.0)));
    }
    out
}

/// Every strand resampled (see [`Resample`]); degenerate strands are dropped and counted.
pub fn resample(hair: &Hairstyle, how: Resample) -> Result<(Hairstyle, EditReport), EditError> {
    match how {
        Resample::Points(n) if n < 2 => return Err(EditError::TooFewPoints(n)),
        Resample::SpacingMm(s) if !(s.is_finite() && s > 0.0) => return Err(EditError::BadSpacing(s)),
        _ => {}
    }
    let mut out = Hairstyle::new();
    for s in hair.strands().filter(|s| resamplable(s)) {
        match how {
            Resample::Points(n) => out.push_strand(&even_points(s, n)),
            Resample::SpacingMm(mm) => out.push_strand(&resample_by_arc_length(s, mm / 1000.0)),
        }
    }
    let report = EditReport::of(hair, &out);
    Ok((out, report))
}

/// `n` strands chosen uniformly without replacement (seeded), in their original order; all of
/// them when there are no more than `n`.
pub fn subsample(hair: &Hairstyle, n: usize, seed: u64) -> (Hairstyle, EditReport) {
    let total = hair.num_strands();
    let mut keep = vec![n >= total; total];
    if n < total {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        for i in rand::seq::index::sample(&mut rng, total, n) {
            keep[i] = true;
        }
    }
    let mut out = hair.clone();
    out.retain_strands(|i, _| keep[i]);
    let report = EditReport::of(hair, &out);
    (out, report)
}

/// Which strands [`filter`] keeps: all bounds inclusive, `None` for no bound.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Filter {
    pub min_length_mm: Option<f64>,
    pub max_length_mm: Option<f64>,
    pub min_points: Option<usize>,
    pub max_points: Option<usize>,
    /// Strands with every point inside this box (metres).
    pub inside: Option<(Vec3, Vec3)>,
}

/// The strands that pass every bound of `f`.
pub fn filter(hair: &Hairstyle, f: &Filter) -> Result<(Hairstyle, EditReport), EditError> {
    if let (Some(a), Some(b)) = (f.min_length_mm, f.max_length_mm) {
        if a > b {
            return Err(EditError::CrossedBounds { what: "length", min: a, max: b });
        }
    }
    if let (Some(a), Some(b)) = (f.min_points, f.max_points) {
        if a > b {
            return Err(EditError::CrossedBounds { what: "point count", min: a as f64, max: b as f64 });
        }
    }
    let passes = |s: &[Vec3]| {
        let mm = 1000.0 * arc_length(s);
        f.min_length_mm.is_none_or(|m| mm >= m)
            && f.max_length_mm.is_none_or(|m| mm <= m)
            && f.min_points.is_none_or(|m| s.len() >= m)
            && f.max_points.is_none_or(|m| s.len() <= m)
            && f.inside.is_none_or(|(lo, hi)| s.iter().all(|p| p.cmpge(lo).all() && p.cmple(hi).all()))
    };
    let mut out = hair.clone();
    out.retain_strands(|_, s| passes(s));
    let report = EditReport::of(hair, &out);
    Ok((out, report))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    /// Quarter circles of radius 0.1 m sampled at uneven angles, plus a degenerate strand.
    fn arcs(n: usize, seed: u64) -> Hairstyle {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut strands: Vec<Vec<Vec3>> = (0..n)
            .map(|i| {
                let mut t: Vec<f32> = (0..rng.random_range(20..200)).map(|_| rng.random::<f32>()).collect();
                t.extend([0.0, 1.0]);
                t.sort_by(f32::total_cmp);
                t.dedup();
                t.iter()
                    .map(|&u| {
                        let a = u * std::f32::consts::FRAC_PI_2;
                        Vec3::new(0.1 * a.cos() + i as f32 * 0.01, 1.8 - 0.1 * a.sin(), 0.0)
                    })
                    .collect()
            })
            .collect();
        strands.push(vec![Vec3::ONE]);
        Hairstyle::from_strands(strands)
    }

    #[test]
    fn resampling_to_points_keeps_ends_and_lengths() {
        let hair = arcs(30, 1);
        let (out, report) = resample(&hair, Resample::Points(100)).unwrap();
        assert_eq!((report.strands_out, report.strands_dropped), (30, 1));
        assert_eq!(out.num_points(), 30 * 100);
        for (a, b) in hair.strands().zip(out.strands()) {
            assert_eq!((a[0], a[a.len() - 1]), (b[0], b[99]));
            let (la, lb) = (arc_length(a), arc_length(b));
            // A chord set of an arc is shorter than the arc: within 0.1 % of the original.
            assert!((lb / la - 1.0).abs() < 1e-3, "{la} {lb}");
            // Even spacing: every segment within 1 % of the mean.
            let seg: Vec<f32> = b.windows(2).map(|w| (w[1] - w[0]).length()).collect();
            let mean = seg.iter().sum::<f32>() / seg.len() as f32;
            assert!(seg.iter().all(|s| (s / mean - 1.0).abs() < 0.01), "{seg:?}");
        }
        assert_eq!(resample(&hair, Resample::Points(1)).unwrap_err(), EditError::TooFewPoints(1));
    }

    #[test]
    fn resampling_by_spacing_steps_by_the_spacing() {
        let hair = arcs(10, 2);
        let (out, _) = resample(&hair, Resample::SpacingMm(2.0)).unwrap();
        for (a, b) in hair.strands().zip(out.strands()) {
            let l = arc_length(a);
            assert_eq!(b.len(), (l / 0.002).ceil() as usize + 1, "{l}");
            for w in b[..b.len() - 1].windows(2) {
                assert!(((w[1] - w[0]).length() - 0.002).abs() < 2e-5);
            }
            assert!((arc_length(b) / l - 1.0).abs() < 1e-3);
        }
        assert!(resample(&hair, Resample::SpacingMm(0.0)).is_err());
    }

    #[test]
    fn subsets_are_exact_seeded_and_in_order() {
        let hair = arcs(50, 3);
        let (a, report) = subsample(&hair, 20, 7);
        assert_eq!((a.num_strands(), report.strands_dropped), (20, 31));
        assert_eq!(subsample(&hair, 20, 7).0, a);
        assert_ne!(subsample(&hair, 20, 8).0, a);
        // Each kept strand is an original one, in the original order.
        let originals: Vec<&[Vec3]> = hair.strands().collect();
        let mut at = 0;
        for s in a.strands() {
            at += originals[at..].iter().position(|o| *o == s).expect("an original strand, later than the last") + 1;
        }
        assert_eq!(subsample(&hair, 500, 7).0, hair);
    }

    #[test]
    fn filters_equal_a_brute_force_selection() {
        let hair = arcs(40, 4);
        let f = Filter {
            min_length_mm: Some(100.0),
            max_points: Some(150),
            inside: Some((Vec3::new(-1.0, 0.0, -1.0), Vec3::new(0.4, 2.0, 1.0))),
            ..Filter::default()
        };
        let (out, report) = filter(&hair, &f).unwrap();
        let want: Vec<&[Vec3]> = hair
            .strands()
            .filter(|s| 1000.0 * arc_length(s) >= 100.0 && s.len() <= 150 && s.iter().all(|p| p.x <= 0.4))
            .collect();
        assert_eq!(out.strands().collect::<Vec<_>>(), want);
        assert_eq!(report.strands_out + report.strands_dropped, 41);
        assert!(filter(&hair, &Filter { min_points: Some(5), max_points: Some(2), ..Filter::default() }).is_err());
    }
}
