//! Densify: every strand resampled by arc length, with unit root → tip tangents.

use glam::Vec3;
use hairtool_strands::tags::resample_by_arc_length;
use hairtool_strands::Hairstyle;
use rayon::prelude::*;

/// The dense hair cloud `P_dense`: positions and unit tangents, strand after strand.
#[derive(Debug, Clone, Default)]
pub struct DensePoints {
    pub positions: Vec<Vec3>,
    pub tangents: Vec<Vec3>,
}

impl DensePoints {
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }
}

/// Central-difference unit tangents of a polyline (one-sided at the ends), like numpy's
/// `gradient`; zero where the strand does not move.
pub fn tangents(points: &[Vec3]) -> Vec<Vec3> {
    let n = points.len();
    (0..n)
        .map(|i| {
            let d = match (i, n) {
                (_, 0 | 1) => Vec3::ZERO,
                (0, _) => points[1] - points[0],
                (i, n) if i == n - 1 => points[n - 1] - points[n - 2],
                (i, _) => (points[i + 1] - points[i - 1]) * 0.5,
            };
            d.normalize_or_zero()
        })
        .collect()
}

/// Resamples every strand at `step_m` of arc length (the tip included) and computes tangents.
/// Strands with fewer than 2 points or no length contribute nothing.
pub fn densify(hair: &Hairstyle, step_m: f32) -> DensePoints {
    let per: Vec<(Vec<Vec3>, Vec<Vec3>)> = hair
        .strands()
        .collect::<Vec<_>>()
        .par_iter()
        .filter(|s| s.len() >= 2)
        .map(|s| {
            let pts = resample_by_arc_length(s, step_m);
            let t = tangents(&pts);
            (pts, t)
        })
        .filter(|(p, _)| p.len() >= 2)
        .collect();
    let total = per.iter().map(|(p, _)| p.len()).sum();
    let mut out = DensePoints { positions: Vec::with_capacity(total), tangents: Vec::with_capacity(total) };
    for (p, t) in per {
        out.positions.extend(p);
        out.tangents.extend(t);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_strand_is_resampled_at_the_step_with_unit_tangents() {
        let hair = Hairstyle::from_strands([vec![Vec3::ZERO, Vec3::new(0.0, -0.1, 0.0)]]);
        let d = densify(&hair, 0.001);
        assert!((d.len() as i64 - 101).abs() <= 1, "{}", d.len());
        assert!(d.tangents.iter().all(|t| (*t - Vec3::NEG_Y).length() < 1e-5));
        for w in d.positions.windows(2) {
            assert!(((w[1] - w[0]).length() - 0.001).abs() < 1e-5);
        }
    }
}
