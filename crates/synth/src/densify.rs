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
    // The strands' points copied into place in parallel (a serial concatenation of the 4 M
    // points of a full hairstyle, faulting in 96 MB on one thread, was half of this step).
    let mut out = DensePoints { positions: Vec::with_capacity(total), tangents: Vec::with_capacity(total) };
    out.positions.par_extend(rayon::iter::repeat_n(Vec3::ZERO, total));
    out.tangents.par_extend(rayon::iter::repeat_n(Vec3::ZERO, total));
    let mut jobs = Vec::with_capacity(per.len());
    let (mut pos, mut tan) = (out.positions.as_mut_slice(), out.tangents.as_mut_slice());
    for (p, t) in &per {
        let (p_here, p_rest) = pos.split_at_mut(p.len());
        let (t_here, t_rest) = tan.split_at_mut(t.len());
        jobs.push((p_here, p, t_here, t));
        (pos, tan) = (p_rest, t_rest);
    }
    jobs.into_par_iter().for_each(|(p_out, p, t_out, t)| {
        p_out.copy_from_slice(p);
        t_out.copy_from_slice(t);
    });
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
