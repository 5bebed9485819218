//! Salient strands (SPEC section 2, step 5): k-means of the strands under
//! γ(S_i, S_j) = Σ_k ‖x_ik − x_jk‖² / N^s, and the salient cloud `P_salient`.
//!
//! Every strand with at least 2 finite points and non-zero length is resampled to
//! `kmeans_points` (N^s) points at `linspace(0, L, N^s)` of its arc length (as the peer's
//! `np.interp`) and flattened to a `3·N^s` vector; γ is then the squared Euclidean distance of
//! the vectors divided by the constant N^s, so k-means on the vectors ([`crate::kmeans`])
//! minimises γ. Per non-empty cluster, the member nearest to the centre is salient.

use glam::Vec3;
use hairtool_strands::Hairstyle;
use rayon::prelude::*;

use crate::densify::tangents;
use crate::kmeans::{kmeans_with, squared_distance, KMeans, Objective};

/// `n` points at `linspace(0, L, n)` of the arc length of `strand` (linear interpolation
/// between its points, f64 arithmetic, like `np.interp`); empty when the strand has fewer than
/// 2 points, a non-finite point or zero length.
pub fn resample_count(strand: &[Vec3], n: usize) -> Vec<Vec3> {
    let mut out = Vec::with_capacity(n);
    resample_count_each(strand, n, &mut Vec::new(), |p| out.push(p));
    out
}

/// [`resample_count`] handing the points to `emit`, with `t` as room for the cumulative
/// lengths (k-means resamples 100 000 strands of a DiffLocks-size hairstyle: one buffer per
/// task, no allocation per strand); returns the number of points.
fn resample_count_each(strand: &[Vec3], n: usize, t: &mut Vec<f64>, mut emit: impl FnMut(Vec3)) -> usize {
    if strand.len() < 2 || n == 0 || !strand.iter().all(|p| p.is_finite()) {
        return 0;
    }
    let pt = |k: usize| strand[k].as_dvec3();
    t.clear();
    t.push(0.0f64);
    for k in 1..strand.len() {
        let last = t[t.len() - 1];
        t.push(last + pt(k - 1).distance(pt(k)));
    }
    let total = t[t.len() - 1];
    if total <= 0.0 || !total.is_finite() {
        return 0;
    }
    let mut j = 0usize;
    for s in 0..n {
        // np.linspace: start + s * step, the last sample exactly at the end.
        let u = if s + 1 == n && n > 1 { total } else { total * s as f64 / (n - 1).max(1) as f64 };
        while j + 2 < t.len() && t[j + 1] < u {
            j += 1;
        }
        let (t0, t1) = (t[j], t[j + 1]);
        let p = if t1 > t0 {
            let f = ((u - t0) / (t1 - t0)).clamp(0.0, 1.0);
            pt(j).lerp(pt(j + 1), f)
        } else {
            pt(j + 1)
        };
        emit(p.as_vec3());
    }
    n
}

/// What [`cluster_strands`] found: the k-means run and the salient strands.
#[derive(Debug, Clone)]
pub struct StrandClusters {
    /// Hair strand index of every clustered row (the strands that could be resampled).
    pub strands: Vec<usize>,
    /// k-means of the flattened rows (`labels[r]` is the cluster of `strands[r]`).
    pub kmeans: KMeans,
    /// Flattened resampled rows, `strands.len() × 3·kmeans_points`.
    pub rows: Vec<f32>,
    /// Salient strand per non-empty cluster, ascending cluster index (hair strand indices).
    pub ids: Vec<usize>,
}

/// Resamples, flattens and clusters the strands; see the module docs. `clusters` is clamped to
/// the number of usable strands; `max_iter` and `seed` go to [`kmeans`].
pub fn cluster_strands(
    hair: &Hairstyle,
    kmeans_points: usize,
    clusters: usize,
    max_iter: usize,
    seed: u64,
) -> StrandClusters {
    cluster_strands_with(hair, kmeans_points, clusters, max_iter, seed, Objective::Track)
}

/// [`cluster_strands`], with the k-means objective tracked or not.
fn cluster_strands_with(
    hair: &Hairstyle,
    kmeans_points: usize,
    clusters: usize,
    max_iter: usize,
    seed: u64,
    objective: Objective,
) -> StrandClusters {
    let dim = 3 * kmeans_points;
    // Resampled straight into the rows (in parallel, one row per strand), then the rows of the
    // strands that could not be resampled squeezed out, in place.
    let mut rows = vec![0f32; hair.num_strands() * dim];
    let usable: Vec<bool> = rows
        .par_chunks_mut(dim.max(1))
        .enumerate()
        .map_init(Vec::new, |t, (i, row)| {
            let mut out = row.chunks_exact_mut(3);
            let n = resample_count_each(hair.strand(i), kmeans_points, t, |p| {
                if let Some(o) = out.next() {
                    o.copy_from_slice(&p.to_array());
                }
            });
            // A strand that cannot be resampled writes nothing; its row is squeezed out below.
            n == kmeans_points && kmeans_points > 0
        })
        .collect();
    let strands: Vec<usize> = (0..usable.len()).filter(|&i| usable[i]).collect();
    for (r, &i) in strands.iter().enumerate() {
        if r != i {
            rows.copy_within(i * dim..(i + 1) * dim, r * dim);
        }
    }
    rows.truncate(strands.len() * dim);
    let km = kmeans_with(&rows, dim, clusters, max_iter, seed, objective);
    let k = km.k(dim);
    let mut best: Vec<Option<(f32, usize)>> = vec![None; k];
    if dim > 0 {
        for (r, (x, &l)) in rows.chunks_exact(dim).zip(&km.labels).enumerate() {
            let l = l as usize;
            let d = squared_distance(x, &km.centres[l * dim..(l + 1) * dim]);
            // Strictly nearer replaces: the first row wins ties.
            if best[l].is_none_or(|(bd, _)| d < bd) {
                best[l] = Some((d, r));
            }
        }
    }
    let ids = best.iter().flatten().map(|&(_, r)| strands[r]).collect();
    StrandClusters { strands, kmeans: km, rows, ids }
}

/// The salient strands: per non-empty k-means cluster, the hair index of the member strand
/// nearest to its centre, ascending cluster index. See [`cluster_strands`].
pub fn salient_strands(
    hair: &Hairstyle,
    kmeans_points: usize,
    clusters: usize,
    max_iter: usize,
    seed: u64,
) -> Vec<usize> {
    cluster_strands_with(hair, kmeans_points, clusters, max_iter, seed, Objective::Skip).ids
}

/// The salient cloud `P_salient`: each strand of `ids` resampled by arc length to
/// `salient_points / ids.len()` points, rows `[x, y, z, tx, ty, tz, 1.0]` with central-
/// difference unit tangents ([`tangents`]); `(salient_points / ids.len()) · ids.len()` rows.
/// Ids out of range or of strands that cannot be resampled (see [`resample_count`])
/// contribute nothing.
pub fn salient_points(hair: &Hairstyle, ids: &[usize], salient_points: usize) -> Vec<[f32; 7]> {
    if ids.is_empty() {
        return Vec::new();
    }
    let per = salient_points / ids.len();
    let mut out = Vec::with_capacity(per * ids.len());
    for &i in ids {
        if i >= hair.num_strands() {
            continue;
        }
        let pts = resample_count(hair.strand(i), per);
        let tan = tangents(&pts);
        out.extend(pts.iter().zip(&tan).map(|(p, t)| [p.x, p.y, p.z, t.x, t.y, t.z, 1.0]));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Wavy strands hanging from random roots, with uneven vertex spacing.
    fn random_hair(strands: usize, seed: u64) -> Hairstyle {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        Hairstyle::from_strands((0..strands).map(|_| {
            let root = Vec3::new(rng.random_range(-0.1..0.1), rng.random_range(1.6..1.7), rng.random_range(-0.1..0.1));
            let len = rng.random_range(0.05f32..0.4);
            let phase = rng.random_range(0.0f32..6.0);
            let m = rng.random_range(5..60);
            let mut t: Vec<f32> = (0..m).map(|_| rng.random_range(0.0f32..1.0)).collect();
            t.push(0.0);
            t.push(1.0);
            t.sort_by(f32::total_cmp);
            t.iter().map(|&s| root + Vec3::new(0.01 * (20.0 * s + phase).sin(), -len * s, 0.0)).collect::<Vec<_>>()
        }))
    }

    #[test]
    fn resampling_is_uniform_in_arc_length() {
        let strand = [Vec3::ZERO, Vec3::new(0.1, 0.0, 0.0), Vec3::new(0.1, 0.0, 0.0), Vec3::new(1.0, 0.0, 0.0)];
        let r = resample_count(&strand, 11);
        assert_eq!(r.len(), 11);
        for (s, p) in r.iter().enumerate() {
            assert!((p.x - s as f32 / 10.0).abs() < 1e-6, "{s}: {p}");
        }
        assert_eq!(resample_count(&strand, 1), vec![Vec3::ZERO]);
        assert!(resample_count(&[Vec3::ONE, Vec3::ONE], 4).is_empty());
        assert!(resample_count(&[Vec3::ONE], 4).is_empty());
        assert!(resample_count(&[Vec3::ONE, Vec3::NAN], 4).is_empty());
    }

    #[test]
    fn the_salient_strand_is_the_member_nearest_its_centre() {
        let mut hair = random_hair(600, 3);
        // Unusable strands are skipped, not clustered.
        hair.push_strand(&[Vec3::ONE]);
        hair.push_strand(&[Vec3::ONE, Vec3::ONE]);
        let c = cluster_strands(&hair, 16, 40, 50, 7);
        let dim = 48;
        assert_eq!(c.strands.len(), 600);
        assert!(c.strands.iter().all(|&i| i < 600));
        let k = c.kmeans.k(dim);
        assert_eq!(k, 40);
        let mut expect = Vec::new();
        for j in 0..k {
            let centre = &c.kmeans.centres[j * dim..(j + 1) * dim];
            // Brute force in f64 over the members of cluster j.
            let nearest = (0..c.strands.len()).filter(|&r| c.kmeans.labels[r] as usize == j).min_by(|&a, &b| {
                let d = |r: usize| {
                    c.rows[r * dim..(r + 1) * dim]
                        .iter()
                        .zip(centre)
                        .map(|(x, y)| (*x as f64 - *y as f64).powi(2))
                        .sum::<f64>()
                };
                d(a).total_cmp(&d(b))
            });
            if let Some(r) = nearest {
                expect.push(c.strands[r]);
            }
        }
        assert_eq!(c.ids, expect);
        assert_eq!(salient_strands(&hair, 16, 40, 50, 7), expect);
        // Rows are the resampled strands.
        let r0 = resample_count(hair.strand(c.strands[5]), 16);
        assert_eq!(&c.rows[5 * dim..5 * dim + 3], &r0[0].to_array());
    }

    #[test]
    fn salient_cloud_counts_and_unit_tangents() {
        let hair = random_hair(300, 5);
        let ids = salient_strands(&hair, 32, 37, 50, 1);
        assert_eq!(ids.len(), 37);
        let cloud = salient_points(&hair, &ids, 5000);
        assert_eq!(cloud.len(), (5000 / 37) * 37);
        for row in &cloud {
            let t = Vec3::new(row[3], row[4], row[5]);
            assert!((t.length() - 1.0).abs() < 1e-5, "{row:?}");
            assert_eq!(row[6], 1.0);
        }
        // The first row of every strand is its root, the last its tip.
        let per = 5000 / 37;
        for (s, &i) in ids.iter().enumerate() {
            let strand = hair.strand(i);
            let first = Vec3::new(cloud[s * per][0], cloud[s * per][1], cloud[s * per][2]);
            let last = Vec3::new(cloud[(s + 1) * per - 1][0], cloud[(s + 1) * per - 1][1], cloud[(s + 1) * per - 1][2]);
            assert!(first.distance(strand[0]) < 1e-6 && last.distance(strand[strand.len() - 1]) < 1e-6);
        }
        assert!(salient_points(&hair, &[], 100).is_empty());
        assert!(salient_points(&hair, &[usize::MAX], 100).is_empty());
    }
}
