//! k-means (Lloyd iterations) with k-means++ seeding, accelerated by Elkan's bounds.
//!
//! Used by [`crate::salient`] on flattened strands (n ≈ 10 000, dim = 96, k = 256).
//!
//! - **Seeding**: k-means++ (Arthur & Vassilvitskii 2007, one candidate per round) drawn
//!   from a `ChaCha8Rng` seeded with `seed`. Seeding computes the distance of every point to
//!   every seed anyway; those distances are kept as the exact first assignment and as the
//!   first bounds (no extra pass).
//! - **Iterations**: Elkan (2003) bounds: per point an upper bound to its centre and a lower
//!   bound to every centre, plus half the centre–centre distances, skip nearly every distance
//!   once the centres settle. (Hamerly's single lower bound, tried first, still rescanned
//!   20–90 % of the strands per iteration at k = 256, dim = 96: the centres are too close to
//!   one another.) When a bounded pass changes nothing, a certifying pass confirms
//!   convergence (exact distance to the own centre, every other centre excluded with a
//!   safety margin far above the rounding of the bounds, or compared exactly), so f32
//!   rounding inside the bounds can never stop it early: the returned labels are always the
//!   nearest centres of the returned centres under [`squared_distance`], the first index
//!   winning ties.
//! - **Empty clusters** are re-seeded from the farthest point: after an assignment, each
//!   empty cluster (ascending index) takes the point farthest from its own centre (ties: the
//!   lower index) among clusters with at least two members, and its centre becomes that
//!   point. This strictly lowers the objective. A cluster stays empty only when every point
//!   sits exactly on its centre (fewer distinct points than `k`).
//! - **Incremental updates**: only clusters whose membership changed get a new mean (summed
//!   afresh, so the value is the one a full update gives), and only moved centres refresh
//!   their bounds and centre–centre gaps.
//! - **Determinism**: per-point work runs in parallel (rayon) but every result is a pure
//!   function of the point; centre sums and per-cluster objectives are f64 in point order,
//!   the objective their sum in cluster order. Results are the same for any thread count.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// The result of [`kmeans`].
#[derive(Debug, Clone, PartialEq)]
pub struct KMeans {
    /// `k × dim` centres, row-major.
    pub centres: Vec<f32>,
    /// The centre of every point (its nearest centre).
    pub labels: Vec<u32>,
    /// Objective Σ‖x − c_label‖² (f64) after every centre update, non-increasing. When the
    /// loop stops at `max_iter`, the returned labels are re-assigned once more to the returned
    /// centres, so their objective is at most the last entry.
    pub objective: Vec<f64>,
    /// Centre updates run (`objective.len()`); fewer than `max_iter` means converged.
    pub iterations: usize,
}

impl KMeans {
    /// Number of centres (`k`, or `n` when `k > n`).
    pub fn k(&self, dim: usize) -> usize {
        self.centres.len() / dim.max(1)
    }
}

/// Squared Euclidean distance in f32 with 8 independent lane accumulators and a fixed
/// reduction order (vectorised by the compiler; identical results for any SIMD width).
#[inline]
pub fn squared_distance(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..8 {
            let d = x[l] - y[l];
            acc[l] += d * d;
        }
    }
    let mut tail = 0f32;
    for (x, y) in ra.iter().zip(rb) {
        let d = x - y;
        tail += d * d;
    }
    (((acc[0] + acc[4]) + (acc[2] + acc[6])) + ((acc[1] + acc[5]) + (acc[3] + acc[7]))) + tail
}

/// Per-point state: the label and an upper bound of the distance (not squared) to its centre.
#[derive(Debug, Clone, Copy)]
struct PointState {
    label: u32,
    upper: f32,
}

/// The bounds of the Elkan iterations: per point, its state and a row of `k` lower bounds of
/// the distances to every centre.
struct Bounds {
    k: usize,
    states: Vec<PointState>,
    lower: Vec<f32>,
}

#[inline]
fn row(data: &[f32], dim: usize, i: usize) -> &[f32] {
    &data[i * dim..(i + 1) * dim]
}

/// k-means++ seeding: the indices of the (at most `k`) points chosen as initial centres, and
/// the exact bounds of the assignment of every point to its nearest seed.
fn seed_plus_plus(data: &[f32], dim: usize, k: usize, seed: u64) -> (Vec<usize>, Bounds) {
    let n = data.len() / dim;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let first = rng.random_range(0..n as u64) as usize;
    let mut chosen = vec![first];
    let mut is_chosen = vec![false; n];
    is_chosen[first] = true;
    let mut lower = vec![0f32; n * k];
    // (label, best d²) per point.
    let c0 = row(data, dim, first);
    let mut near: Vec<(u32, f32)> = data
        .par_chunks_exact(dim)
        .zip(lower.par_chunks_mut(k))
        .map(|(x, lo)| {
            let d = squared_distance(x, c0);
            lo[0] = d.sqrt();
            (0u32, d)
        })
        .collect();
    while chosen.len() < k {
        let total: f64 = near.iter().map(|t| t.1 as f64).sum();
        let pick = if total > 0.0 {
            let r = rng.random::<f64>() * total;
            let mut acc = 0.0f64;
            let mut pick = None;
            let mut last_positive = None;
            for (i, t) in near.iter().enumerate() {
                if t.1 > 0.0 {
                    acc += t.1 as f64;
                    last_positive = Some(i);
                    if acc > r {
                        pick = Some(i);
                        break;
                    }
                }
            }
            // Rounding can leave r ≥ the running sum at the end: take the last candidate.
            pick.or(last_positive)
        } else {
            None
        };
        // Every remaining point coincides with a seed: take the first one not chosen.
        let Some(pick) = pick.or_else(|| is_chosen.iter().position(|c| !c)) else { break };
        is_chosen[pick] = true;
        let label = chosen.len();
        chosen.push(pick);
        let c = row(data, dim, pick);
        near.par_iter_mut().zip(data.par_chunks_exact(dim)).zip(lower.par_chunks_mut(k)).for_each(|((t, x), lo)| {
            let d = squared_distance(x, c);
            lo[label] = d.sqrt();
            if d < t.1 {
                *t = (label as u32, d);
            }
        });
    }
    let used = chosen.len();
    if used < k {
        // Fewer distinct seeds than asked for: compact the rows.
        lower = lower.chunks_exact(k).flat_map(|r| r[..used].iter().copied()).collect();
    }
    let states = near.into_iter().map(|(label, d)| PointState { label, upper: d.sqrt() }).collect();
    (chosen, Bounds { k: used, states, lower })
}

/// The k-means++ seed indices for `data` (see [`kmeans`]); distinct points whenever the data
/// has at least `k` distinct points.
pub fn kmeans_plus_plus(data: &[f32], dim: usize, k: usize, seed: u64) -> Vec<usize> {
    let n = data.len().checked_div(dim).unwrap_or(0);
    if n == 0 || k == 0 {
        return Vec::new();
    }
    seed_plus_plus(&data[..n * dim], dim, k.min(n), seed).0
}

/// Relative safety margin of [`certify`]: far above the f32 rounding that Elkan's bounds
/// accumulate (≈ 2·10⁻⁷ per iteration, exact distances reset them).
const CERTIFY_MARGIN: f32 = 1e-4;

/// Confirms (or corrects) that every label is the nearest centre, first index on ties: the
/// distance to the own centre is computed exactly, every other centre is either excluded by
/// its lower bound or half centre gap with a margin of [`CERTIFY_MARGIN`], or compared
/// exactly (squared distances, then index). Much cheaper than a full pass once the bounds are
/// tight. Returns how many labels changed.
fn certify(data: &[f32], dim: usize, centres: &[f32], gaps: &CentreGaps, b: &mut Bounds) -> usize {
    let k = b.k;
    b.states
        .par_iter_mut()
        .zip(b.lower.par_chunks_mut(k))
        .zip(data.par_chunks_exact(dim))
        .map(|((st, lo), x)| {
            let a = st.label as usize;
            let da = squared_distance(x, row(centres, dim, a));
            let u = da.sqrt();
            lo[a] = u;
            let (mut best, mut best_d) = (a, da);
            let ha = &gaps.half[a * k..(a + 1) * k];
            for j in 0..k {
                if j == a || lo[j].max(ha[j]) * (1.0 - CERTIFY_MARGIN) > u {
                    continue;
                }
                let d = squared_distance(x, row(centres, dim, j));
                lo[j] = d.sqrt();
                if d < best_d || (d == best_d && j < best) {
                    (best, best_d) = (j, d);
                }
            }
            *st = PointState { label: best as u32, upper: best_d.sqrt() };
            (best != a) as usize
        })
        .sum()
}

/// Full exact assignment (first index on ties) with exact bounds; returns how many labels
/// changed. The oracle of [`certify`].
#[cfg(test)]
fn assign_full(data: &[f32], dim: usize, centres: &[f32], b: &mut Bounds) -> usize {
    let k = b.k;
    b.states
        .par_iter_mut()
        .zip(b.lower.par_chunks_mut(k))
        .zip(data.par_chunks_exact(dim))
        .map(|((s, lo), x)| {
            let (mut best, mut best_d) = (0u32, f32::INFINITY);
            for (j, c) in centres.chunks_exact(dim).enumerate() {
                let d = squared_distance(x, c);
                lo[j] = d.sqrt();
                if d < best_d {
                    best_d = d;
                    best = j as u32;
                }
            }
            let changed = best != s.label;
            *s = PointState { label: best, upper: best_d.sqrt() };
            changed as usize
        })
        .sum()
}

/// Elkan's assignment with the bounds and the centre gaps. Returns how many labels changed.
fn assign_bounded(data: &[f32], dim: usize, centres: &[f32], gaps: &CentreGaps, b: &mut Bounds) -> usize {
    let (k, half_cc, s) = (b.k, &gaps.half, &gaps.min);
    b.states
        .par_iter_mut()
        .zip(b.lower.par_chunks_mut(k))
        .zip(data.par_chunks_exact(dim))
        .map(|((st, lo), x)| {
            let old = st.label;
            let (mut a, mut u) = (st.label as usize, st.upper);
            if u <= s[a] {
                return 0;
            }
            // Vectorised pre-check: does any centre other than `a` escape its bounds?
            let ha = &half_cc[a * k..(a + 1) * k];
            let open = lo.iter().zip(ha).filter(|(l, h)| u > l.max(**h)).count();
            if open == 0 || (open == 1 && u > lo[a].max(ha[a])) {
                return 0;
            }
            let mut tight = false;
            for j in 0..k {
                if j == a {
                    continue;
                }
                let z = lo[j].max(half_cc[a * k + j]);
                if u <= z {
                    continue;
                }
                if !tight {
                    u = squared_distance(x, row(centres, dim, a)).sqrt();
                    lo[a] = u;
                    tight = true;
                    if u <= z {
                        continue;
                    }
                }
                let d = squared_distance(x, row(centres, dim, j)).sqrt();
                lo[j] = d;
                if d < u {
                    (a, u) = (j, d);
                }
            }
            *st = PointState { label: a as u32, upper: u };
            (a as u32 != old) as usize
        })
        .sum()
}

/// Half the distances between all centres (`k × k`, Elkan's `½ d(c_a, c_j)`) and, per
/// centre, the smallest one to another centre; rows and columns of moved centres only are
/// recomputed.
struct CentreGaps {
    k: usize,
    half: Vec<f32>,
    min: Vec<f32>,
}

impl CentreGaps {
    fn new(centres: &[f32], dim: usize) -> Self {
        let k = centres.len() / dim;
        let mut g = Self { k, half: vec![0.0; k * k], min: vec![0.0; k] };
        g.update(centres, dim, &(0..k).collect::<Vec<_>>());
        g
    }

    fn update(&mut self, centres: &[f32], dim: usize, moved: &[usize]) {
        let k = self.k;
        if moved.is_empty() {
            return;
        }
        let rows: Vec<Vec<f32>> = moved
            .par_iter()
            .map(|&a| {
                let ca = row(centres, dim, a);
                (0..k).map(|j| 0.5 * squared_distance(ca, row(centres, dim, j)).sqrt()).collect()
            })
            .collect();
        for (&a, r) in moved.iter().zip(&rows) {
            self.half[a * k..(a + 1) * k].copy_from_slice(r);
            for (j, &h) in r.iter().enumerate() {
                self.half[j * k + a] = h;
            }
        }
        self.min = self
            .half
            .chunks_exact(k)
            .enumerate()
            .map(|(a, r)| r.iter().enumerate().filter(|&(j, _)| j != a).map(|(_, h)| *h).fold(f32::INFINITY, f32::min))
            .collect();
    }
}

/// Re-seeds empty clusters from the farthest points (see the module docs); returns how many.
/// The centre itself moves in the following [`update_centres`] (the mean of its one member),
/// so that its drift, and with it every lower bound, accounts for the jump.
fn reseed_empty(data: &[f32], dim: usize, centres: &[f32], b: &mut Bounds) -> usize {
    let k = b.k;
    let mut members = vec![0usize; k];
    for s in &b.states {
        members[s.label as usize] += 1;
    }
    let empty: Vec<usize> = (0..k).filter(|&j| members[j] == 0).collect();
    if empty.is_empty() {
        return 0;
    }
    let dist: Vec<f32> = data
        .par_chunks_exact(dim)
        .zip(b.states.par_iter())
        .map(|(x, s)| squared_distance(x, row(centres, dim, s.label as usize)))
        .collect();
    let mut order: Vec<usize> = (0..dist.len()).filter(|&i| dist[i] > 0.0).collect();
    order.sort_by(|&a, &c| dist[c].total_cmp(&dist[a]).then(a.cmp(&c)));
    let mut next = order.into_iter();
    let mut done = 0;
    for j in empty {
        let Some(i) = next.by_ref().find(|&i| members[b.states[i].label as usize] >= 2) else { break };
        members[b.states[i].label as usize] -= 1;
        members[j] = 1;
        b.states[i] = PointState { label: j as u32, upper: 0.0 };
        b.lower[i * k..(i + 1) * k].fill(0.0);
        done += 1;
    }
    done
}

/// Moves every `dirty` non-empty centre to the mean of its members (f64 sums in point order:
/// the same value as a full recomputation) and refreshes the per-cluster objective `sse`.
/// Returns how far each centre moved (0 for clean ones).
fn update_centres(
    data: &[f32],
    dim: usize,
    centres: &mut [f32],
    states: &[PointState],
    dirty: &[bool],
    sse: &mut [f64],
) -> Vec<f32> {
    let k = centres.len() / dim;
    let mut sums = vec![0f64; k * dim];
    let mut count = vec![0usize; k];
    for (x, s) in data.chunks_exact(dim).zip(states) {
        let j = s.label as usize;
        if dirty[j] {
            count[j] += 1;
            for (acc, v) in sums[j * dim..(j + 1) * dim].iter_mut().zip(x) {
                *acc += *v as f64;
            }
        }
    }
    let mut drift = vec![0f32; k];
    for j in (0..k).filter(|&j| dirty[j] && count[j] > 0) {
        let old = row(centres, dim, j).to_vec();
        let inv = 1.0 / count[j] as f64;
        for (c, s) in centres[j * dim..(j + 1) * dim].iter_mut().zip(&sums[j * dim..(j + 1) * dim]) {
            *c = (s * inv) as f32;
        }
        drift[j] = squared_distance(&old, row(centres, dim, j)).sqrt();
    }
    // Per-cluster objective of the dirty clusters, in point order.
    let fresh: Vec<f64> = (0..k)
        .into_par_iter()
        .map(|j| {
            if !dirty[j] {
                return sse[j];
            }
            let c = row(centres, dim, j);
            data.chunks_exact(dim)
                .zip(states)
                .filter(|(_, s)| s.label as usize == j)
                .map(|(x, _)| x.iter().zip(c).map(|(a, b)| (*a as f64 - *b as f64).powi(2)).sum::<f64>())
                .sum()
        })
        .collect();
    sse.copy_from_slice(&fresh);
    drift
}

/// Marks the old and the new cluster of every point whose label changed.
fn mark_changed(before: &[u32], states: &[PointState], dirty: &mut [bool]) {
    for (b, s) in before.iter().zip(states) {
        if *b != s.label {
            dirty[*b as usize] = true;
            dirty[s.label as usize] = true;
        }
    }
}

/// Lloyd k-means of `n = data.len() / dim` points of dimension `dim` (row-major) into `k`
/// clusters (`k` is clamped to `n`), at most `max_iter` centre updates, stopping as soon as an
/// assignment step changes no label. k-means++ seeding from `seed`; see the module docs for
/// the acceleration, the empty-cluster rule and determinism. Data must be finite; trailing
/// values that do not fill a row are ignored. `n == 0`, `k == 0` or `dim == 0` give an empty
/// result. Memory: `n · k` f32 bounds (10 MB at n = 10 000, k = 256).
pub fn kmeans(data: &[f32], dim: usize, k: usize, max_iter: usize, seed: u64) -> KMeans {
    let n = data.len().checked_div(dim).unwrap_or(0);
    let k = k.min(n);
    if k == 0 {
        return KMeans { centres: Vec::new(), labels: vec![0; n], objective: Vec::new(), iterations: 0 };
    }
    let data = &data[..n * dim];
    let (seeds, mut bounds) = seed_plus_plus(data, dim, k, seed);
    let k = bounds.k;
    let mut centres = Vec::with_capacity(k * dim);
    for &i in &seeds {
        centres.extend_from_slice(row(data, dim, i));
    }
    let mut objectives = Vec::new();
    let mut gaps = CentreGaps::new(&centres, dim);
    let mut sse = vec![0f64; k];
    let mut dirty = vec![true; k];
    // The seeding assignment is exact.
    let mut certified = true;
    for _ in 0..max_iter {
        let before: Vec<u32> = bounds.states.iter().map(|s| s.label).collect();
        reseed_empty(data, dim, &centres, &mut bounds);
        mark_changed(&before, &bounds.states, &mut dirty);
        let drift = update_centres(data, dim, &mut centres, &bounds.states, &dirty, &mut sse);
        dirty.fill(false);
        objectives.push(sse.iter().sum());
        let moved: Vec<usize> = (0..k).filter(|&j| drift[j] > 0.0).collect();
        bounds.states.par_iter_mut().zip(bounds.lower.par_chunks_mut(k)).for_each(|(s, lo)| {
            s.upper += drift[s.label as usize];
            for &j in &moved {
                lo[j] = (lo[j] - drift[j]).max(0.0);
            }
        });
        gaps.update(&centres, dim, &moved);
        let before: Vec<u32> = bounds.states.iter().map(|s| s.label).collect();
        let mut changed = assign_bounded(data, dim, &centres, &gaps, &mut bounds);
        if changed == 0 {
            changed = certify(data, dim, &centres, &gaps, &mut bounds);
        }
        mark_changed(&before, &bounds.states, &mut dirty);
        certified = changed == 0;
        if certified {
            break;
        }
    }
    if !certified {
        // Stopped at max_iter after a bounded pass that moved labels: make them exact.
        certify(data, dim, &centres, &gaps, &mut bounds);
    }
    let iterations = objectives.len();
    KMeans { centres, labels: bounds.states.iter().map(|s| s.label).collect(), objective: objectives, iterations }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A standard normal (Box–Muller) without an extra crate.
    fn gaussian(rng: &mut impl Rng) -> f32 {
        let u1: f64 = rng.random::<f64>().max(1e-300);
        let u2: f64 = rng.random();
        ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
    }

    fn random_data(n: usize, dim: usize, seed: u64) -> Vec<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n * dim).map(|_| rng.random_range(-1.0f32..1.0)).collect()
    }

    /// `clusters` well-separated Gaussian blobs; returns the data and the true blob of each point.
    fn planted(clusters: usize, per: usize, dim: usize, seed: u64) -> (Vec<f32>, Vec<usize>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let centres: Vec<f32> = (0..clusters * dim).map(|_| rng.random_range(-10.0f32..10.0)).collect();
        let (mut data, mut truth) = (Vec::new(), Vec::new());
        for p in 0..clusters * per {
            // Interleave the blobs so that order carries no information.
            let c = p % clusters;
            truth.push(c);
            data.extend((0..dim).map(|d| centres[c * dim + d] + 0.05 * gaussian(&mut rng)));
        }
        (data, truth)
    }

    /// Brute-force oracle in f64: the label of every point is (within f32 rounding) nearest.
    fn assert_labels_are_nearest(data: &[f32], dim: usize, km: &KMeans) {
        let d64 = |x: &[f32], c: &[f32]| x.iter().zip(c).map(|(a, b)| (*a as f64 - *b as f64).powi(2)).sum::<f64>();
        for (i, x) in data.chunks_exact(dim).enumerate() {
            let l = km.labels[i] as usize;
            let mine = d64(x, &km.centres[l * dim..(l + 1) * dim]);
            let best = km.centres.chunks_exact(dim).map(|c| d64(x, c)).fold(f64::INFINITY, f64::min);
            assert!(mine <= best * (1.0 + 1e-5) + 1e-12, "point {i}: {mine} vs nearest {best}");
            // And exactly the argmin of the f32 kernel, first index on ties.
            let want = km
                .centres
                .chunks_exact(dim)
                .map(|c| squared_distance(x, c))
                .enumerate()
                .fold((0, f32::INFINITY), |b, (j, d)| if d < b.1 { (j as u32, d) } else { b });
            assert_eq!(km.labels[i], want.0, "point {i}");
        }
    }

    #[test]
    fn labels_are_nearest_and_objective_never_increases() {
        for (n, dim, k, seed) in [(2000, 96, 64, 1), (500, 3, 17, 2), (300, 10, 300, 3), (1000, 7, 5, 4)] {
            let data = random_data(n, dim, seed);
            let km = kmeans(&data, dim, k, 100, seed);
            assert_eq!(km.k(dim), k.min(n));
            assert_eq!(km.iterations, km.objective.len());
            assert_labels_are_nearest(&data, dim, &km);
            for w in km.objective.windows(2) {
                assert!(w[1] <= w[0] * (1.0 + 1e-6), "objective rose: {:?}", km.objective);
            }
        }
    }

    #[test]
    fn certify_agrees_with_a_full_pass() {
        let data = random_data(3000, 24, 21);
        let (_, mut b) = seed_plus_plus(&data, 24, 40, 1);
        let mut centres: Vec<f32> = (0..40).flat_map(|j| data[j * 24..(j + 1) * 24].to_vec()).collect();
        let mut full = Bounds { k: b.k, states: b.states.clone(), lower: b.lower.clone() };
        // Move the centres a little, shrink the bounds accordingly, then compare.
        let drift = update_centres(&data, 24, &mut centres, &b.states, &[true; 40], &mut [0.0; 40]);
        for (s, lo) in b.states.iter_mut().zip(b.lower.chunks_mut(40)) {
            s.upper += drift[s.label as usize];
            for (l, d) in lo.iter_mut().zip(&drift) {
                *l = (*l - d).max(0.0);
            }
        }
        let gaps = CentreGaps::new(&centres, 24);
        let changed = certify(&data, 24, &centres, &gaps, &mut b);
        let changed_full = assign_full(&data, 24, &centres, &mut full);
        assert_eq!(changed, changed_full);
        assert!(changed > 0);
        let labels = |b: &Bounds| b.states.iter().map(|s| s.label).collect::<Vec<_>>();
        assert_eq!(labels(&b), labels(&full));
    }

    #[test]
    fn stopping_at_max_iter_still_gives_nearest_labels() {
        let data = random_data(3000, 16, 9);
        let km = kmeans(&data, 16, 50, 2, 9);
        assert_eq!(km.iterations, 2);
        assert_labels_are_nearest(&data, 16, &km);
        let none = kmeans(&data, 16, 50, 0, 9);
        assert_eq!(none.iterations, 0);
        assert_labels_are_nearest(&data, 16, &none);
    }

    #[test]
    fn deterministic_for_a_seed_and_any_thread_count() {
        let data = random_data(1500, 32, 5);
        let a = kmeans(&data, 32, 40, 50, 11);
        let b = kmeans(&data, 32, 40, 50, 11);
        assert_eq!(a, b);
        let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        let c = one.install(|| kmeans(&data, 32, 40, 50, 11));
        assert_eq!(a, c);
        let d = kmeans(&data, 32, 40, 50, 12);
        assert_ne!(a.centres, d.centres);
    }

    #[test]
    fn plus_plus_picks_distinct_points() {
        let data = random_data(400, 5, 3);
        for seed in 0..5 {
            let mut s = kmeans_plus_plus(&data, 5, 400, seed);
            assert_eq!(s.len(), 400);
            s.sort_unstable();
            s.dedup();
            assert_eq!(s.len(), 400, "seed {seed}");
        }
        // With duplicates: distinct indices still, as long as there are indices left.
        let dup: Vec<f32> = [1.0f32, 2.0].repeat(10);
        let mut s = kmeans_plus_plus(&dup, 1, 6, 0);
        s.sort_unstable();
        s.dedup();
        assert_eq!(s.len(), 6);
    }

    #[test]
    fn planted_clusters_are_recovered() {
        let (data, truth) = planted(12, 80, 24, 42);
        let km = kmeans(&data, 24, 12, 100, 0);
        // Same partition up to renaming: a bijection between labels and blobs.
        let mut map = [None; 12];
        for (l, t) in km.labels.iter().zip(&truth) {
            let m = map[*l as usize].get_or_insert(*t);
            assert_eq!(*m, *t, "label {l} mixes blobs");
        }
        assert!(map.iter().all(|m| m.is_some()));
        assert!(km.iterations < 100);
    }

    #[test]
    fn k_above_n_and_empty_clusters() {
        let data = random_data(10, 4, 1);
        let km = kmeans(&data, 4, 50, 20, 0);
        assert_eq!(km.k(4), 10);
        let mut l = km.labels.clone();
        l.sort_unstable();
        assert_eq!(l, (0..10).collect::<Vec<u32>>());
        assert_eq!(*km.objective.last().unwrap(), 0.0);
        // Few distinct values: some clusters can only stay empty; labels are still nearest.
        let dup: Vec<f32> = [0.0f32, 5.0, 9.0].repeat(20);
        let km = kmeans(&dup, 1, 8, 20, 3);
        assert_labels_are_nearest(&dup, 1, &km);
        assert_eq!(*km.objective.last().unwrap(), 0.0);
        assert!(kmeans(&[], 3, 4, 10, 0).centres.is_empty());
    }

    #[test]
    fn empty_clusters_are_reseeded_from_the_farthest_point() {
        // Two centres on one spot, one far point: the empty cluster takes the far point.
        let data = vec![0.0f32, 0.1, 0.2, 10.0];
        let mut centres = vec![0.1f32, 0.1];
        let states: Vec<PointState> = (0..4).map(|_| PointState { label: 0, upper: 1.0 }).collect();
        let mut b = Bounds { k: 2, states, lower: vec![1.0; 8] };
        assert_eq!(reseed_empty(&data, 1, &centres, &mut b), 1);
        assert_eq!(b.states[3].label, 1);
        assert_eq!(&b.lower[6..8], &[0.0, 0.0]);
        let drift = update_centres(&data, 1, &mut centres, &b.states, &[true, true], &mut [0.0, 0.0]);
        assert_eq!(centres[1], 10.0);
        assert!((drift[1] - 9.9).abs() < 1e-5, "{drift:?}");
    }
}
