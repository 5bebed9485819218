//! k-means (Lloyd iterations) with k-means++ seeding, accelerated by Yinyang bounds.
//!
//! Used by [`crate::salient`] on flattened strands (n ≈ 10 000–100 000, dim = 96, k = 256).
//!
//! - **Seeding**: k-means++ (Arthur & Vassilvitskii 2007, one candidate per round) drawn
//!   from a `ChaCha8Rng` seeded with `seed`. Each round updates every point's nearest seed;
//!   a point whose nearest seed is closer than half the distance between that seed and the
//!   new one (with a safety margin) cannot move and is not measured (the triangle
//!   inequality), so the distances and picks are those of measuring every point. The nearest
//!   seeds are the exact first assignment.
//! - **Iterations**: Yinyang bounds (Ding et al. 2015): the centres are split once into
//!   `⌈k/10⌉` groups (a few Lloyd steps on the initial centres); per point an upper bound to
//!   its centre and a lower bound to each group (its centres other than the point's own).
//!   After a centre update the upper bound grows by the own centre's drift and each group
//!   bound shrinks by the group's largest drift; a point is measured only against the groups
//!   whose bound does not exceed its distance. (Elkan's bounds, one per centre, were exact
//!   enough but cost `n · k` floats, 100 MB for a DiffLocks-size hairstyle, read and written on
//!   every iteration.)
//! - **Exact**: every skip needs its bound to clear the distance by a relative margin
//!   ([`MARGIN`]) far above the f32 rounding the bounds accumulate, and every candidate is
//!   compared by its squared distance ([`squared_distance`]), the first index winning ties. So
//!   every assignment is the exact one: the iterations are those of plain Lloyd with full
//!   assignments (tested against that oracle), labels always the nearest centres of the
//!   returned centres.
//! - **Empty clusters** are re-seeded from the farthest point: after an assignment, each
//!   empty cluster (ascending index) takes the point farthest from its own centre (ties: the
//!   lower index) among clusters with at least two members, and its centre becomes that
//!   point. This strictly lowers the objective. A cluster stays empty only when every point
//!   sits exactly on its centre (fewer distinct points than `k`).
//! - **Incremental updates**: centre sums are exact integers (fixed point, [`CentreSums`]), kept
//!   between updates: the points that moved are subtracted from their old cluster and added to
//!   the new one, and only clusters whose membership changed get a new mean, the value a full
//!   recomputation gives.
//! - **Determinism**: per-point and per-cluster work runs in parallel (rayon) but every result
//!   is a pure function of its point or cluster; centre sums are exact, per-cluster objectives
//!   f64 in point order, the objective their sum in cluster order. Results are the same for
//!   any thread count.

use hairtool_geometry::spatial::prefetch;
use multiversion::multiversion;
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
    /// Objective Σ‖x − c_label‖² (f64) after every centre update, non-increasing (empty with
    /// [`Objective::Skip`]). When the
    /// loop stops at `max_iter`, the returned labels are re-assigned once more to the returned
    /// centres, so their objective is at most the last entry.
    pub objective: Vec<f64>,
    /// Centre updates run (`objective.len()` when tracked); fewer than `max_iter` means
    /// converged.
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
#[inline(always)]
pub fn squared_distance(a: &[f32], b: &[f32]) -> f32 {
    squared_distances(a, [b])[0]
}

/// [`squared_distance`] from `a` to each of `N` rows at once (rows as long as `a`): the same
/// lanes and reduction order per row, so every value is the one computed alone. The rows'
/// chains of dependent additions interleave, which is what makes four at once faster: one
/// distance is bound by the latency of its accumulators, not by the width of the vector unit.
/// On a CPU with AVX the lanes are one 8-wide register per row ([`squared_distances_avx`]):
/// the compiler, left to itself, vectorised across the rows instead (element inserts and
/// 4-wide sums), which made the k-means' assignments 0.3 s slower on a DiffLocks-size
/// hairstyle.
#[inline(always)]
fn squared_distances<const N: usize>(a: &[f32], rows: [&[f32]; N]) -> [f32; N] {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx") {
        // SAFETY: the CPU has AVX, checked just above.
        return unsafe { squared_distances_avx(a, rows) };
    }
    squared_distances_portable(a, rows)
}

/// [`squared_distances`] in plain Rust: lane `l` of the 8 accumulators sums the products of
/// the elements `l, l + 8, …`; the tail beyond a multiple of 8 in order; then a fixed tree.
#[inline(always)]
fn squared_distances_portable<const N: usize>(a: &[f32], rows: [&[f32]; N]) -> [f32; N] {
    let rows = rows.map(|r| &r[..a.len()]);
    let full = a.len() / 8 * 8;
    let mut acc = [[0f32; 8]; N];
    for k in (0..full).step_by(8) {
        let x = &a[k..k + 8];
        for (acc, row) in acc.iter_mut().zip(&rows) {
            for (l, (x, y)) in x.iter().zip(&row[k..k + 8]).enumerate() {
                let d = x - y;
                acc[l] += d * d;
            }
        }
    }
    std::array::from_fn(|r| reduce(&acc[r], &a[full..], &rows[r][full..]))
}

/// [`squared_distances_portable`] on AVX registers: the same lanes, a multiply then an add
/// (no fused multiply-add), so the same values bit for bit.
///
/// # Safety
///
/// The CPU must have AVX.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
#[inline]
#[allow(clippy::needless_range_loop)] // index loops: no closures here (see the body)
unsafe fn squared_distances_avx<const N: usize>(a: &[f32], rows: [&[f32]; N]) -> [f32; N] {
    use std::arch::x86_64::{
        _mm256_add_ps, _mm256_loadu_ps, _mm256_mul_ps, _mm256_setzero_ps, _mm256_storeu_ps, _mm256_sub_ps,
    };
    let full = a.len() / 8 * 8;
    let mut acc = [_mm256_setzero_ps(); N];
    // Plain loops, no closures: a closure would not share this function's target features,
    // and its intrinsics would become calls.
    for r in 0..N {
        assert!(rows[r].len() >= a.len(), "a row shorter than the point");
    }
    for k in (0..full).step_by(8) {
        // SAFETY: `k + 8 <= full <= a.len()`, and every row is at least `a.len()` long.
        let x = unsafe { _mm256_loadu_ps(a.as_ptr().add(k)) };
        for r in 0..N {
            // SAFETY: as for `x`.
            let d = _mm256_sub_ps(x, unsafe { _mm256_loadu_ps(rows[r].as_ptr().add(k)) });
            acc[r] = _mm256_add_ps(acc[r], _mm256_mul_ps(d, d));
        }
    }
    let mut out = [0f32; N];
    for r in 0..N {
        let mut lanes = [0f32; 8];
        // SAFETY: `lanes` holds 8 floats.
        unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), acc[r]) };
        out[r] = reduce(&lanes, &a[full..], &rows[r][full..a.len()]);
    }
    out
}

/// The 8 lane sums of a distance and its tail (`a`, `b`: the elements past the last full
/// lane), in the fixed order of [`squared_distance`].
#[inline(always)]
fn reduce(c: &[f32; 8], a: &[f32], b: &[f32]) -> f32 {
    let mut tail = 0f32;
    for (x, y) in a.iter().zip(b) {
        let d = x - y;
        tail += d * d;
    }
    (((c[0] + c[4]) + (c[2] + c[6])) + ((c[1] + c[5]) + (c[3] + c[7]))) + tail
}

/// Lowers each group bound `lo` by its group's drift `by` (to zero at least) and returns the
/// smallest, in the same pass: 8 independent minima and the tail's (a chain of `f32::min`
/// over 26 groups was a dependency chain the compiler does not reorder). The minimum is the
/// same in any order.
#[inline(always)]
fn shrink(lo: &mut [f32], by: &[f32]) -> f32 {
    let mut m = [f32::INFINITY; 8];
    let mut lc = lo.chunks_exact_mut(8);
    let mut bc = by.chunks_exact(8);
    for (l, b) in (&mut lc).zip(&mut bc) {
        for i in 0..8 {
            let v = (l[i] - b[i]).max(0.0);
            l[i] = v;
            m[i] = if v < m[i] { v } else { m[i] };
        }
    }
    let mut r = f32::INFINITY;
    for (l, b) in lc.into_remainder().iter_mut().zip(bc.remainder()) {
        *l = (*l - b).max(0.0);
        r = if *l < r { *l } else { r };
    }
    m.iter().fold(r, |a, &b| if b < a { b } else { a })
}

/// The centre sums, kept from one update to the next: per cluster the sum of its members' rows
/// in fixed point (`i64`, `value · scale` truncated, `scale` a power of two chosen from the
/// data so that no sum can overflow) and their count. Integer sums are exact, so a cluster's sum
/// after adding the points that joined it and subtracting those that left is its sum over its
/// members in any order: an update reads only the rows of the points that moved, not every
/// member of every moved cluster (0.53 s of the 2.3 s single-thread k-means of a DiffLocks-size
/// hairstyle, late iterations moving a few hundred points but dirtying most clusters).
struct CentreSums {
    scale: f64,
    sums: Vec<i64>,
    counts: Vec<u32>,
    /// The label each point is summed under (`u32::MAX`: not yet summed).
    summed: Vec<u32>,
}

impl CentreSums {
    fn new(data: &[f32], dim: usize, k: usize) -> Self {
        let n = data.len() / dim.max(1);
        Self { scale: fixed_scale(data, n), sums: vec![0; k * dim], counts: vec![0; k], summed: vec![u32::MAX; n] }
    }

    /// Moves every point whose label differs from the one it is summed under; returns the
    /// clusters whose membership changed (every non-empty one at the first call).
    fn follow(&mut self, data: &[f32], dim: usize, states: &[PointState]) -> Vec<bool> {
        let mut changed = vec![false; self.counts.len()];
        for (i, s) in states.iter().enumerate() {
            let old = self.summed[i];
            if old == s.label {
                continue;
            }
            let x = row(data, dim, i);
            if old != u32::MAX {
                changed[old as usize] = true;
                self.counts[old as usize] -= 1;
                self.add(old as usize, x, -1);
            }
            changed[s.label as usize] = true;
            self.counts[s.label as usize] += 1;
            self.add(s.label as usize, x, 1);
            self.summed[i] = s.label;
        }
        changed
    }

    /// Adds `sign` (±1) times row `x`, in fixed point, to cluster `j`'s sum.
    #[inline]
    fn add(&mut self, j: usize, x: &[f32], sign: i64) {
        let dim = x.len();
        for (acc, v) in self.sums[j * dim..][..dim].iter_mut().zip(x) {
            *acc += sign * fixed(*v, self.scale);
        }
    }
}

/// The power of two that [`fixed`] multiplies by for `n` rows of (finite) `data`: one for which
/// `n` values below twice the largest magnitude still sum below 2⁶², so no sum overflows
/// (DiffLocks-size strands in metres: 2⁴⁴, so every coordinate of 2⁻²¹ m, 0.5 µm, or more is
/// exact).
fn fixed_scale(data: &[f32], n: usize) -> f64 {
    let max = data.iter().fold(0f32, |m, v| if v.abs() > m { v.abs() } else { m });
    // max < 2^e (e from the exponent bits: no libm), n ≤ 2^bits.
    let e = if max > 0.0 { ((max.to_bits() >> 23) & 0xff) as i32 - 126 } else { 0 };
    let bits = (usize::BITS - n.leading_zeros()) as i32;
    2f64.powi(62 - bits - e)
}

/// `v` in the fixed point of `scale`, truncated.
#[inline(always)]
fn fixed(v: f32, scale: f64) -> i64 {
    (v as f64 * scale) as i64
}

/// The mean of `count` values summing to `sum` in the fixed point of `scale`, as an f32.
#[inline]
fn fixed_mean(sum: i64, count: u32, scale: f64) -> f32 {
    ((sum as f64 / scale) * (1.0 / count as f64)) as f32
}

/// Per-point state: the label and an upper bound of the distance (not squared) to its centre.
#[derive(Debug, Clone, Copy)]
struct PointState {
    label: u32,
    upper: f32,
}

/// Relative safety margin of every skip: far above the f32 rounding of the distances
/// (≈ 6·10⁻⁶ for 96 squared terms) and of the bound updates (≈ 10⁻⁷ per iteration).
const MARGIN: f32 = 1e-4;

/// Centres per group of the Yinyang bounds (the paper's k/10).
const CENTRES_PER_GROUP: usize = 10;

/// Lloyd steps that form the groups from the initial centres.
const GROUP_STEPS: usize = 5;

#[inline]
fn row(data: &[f32], dim: usize, i: usize) -> &[f32] {
    &data[i * dim..(i + 1) * dim]
}

/// The index of the nearest row of `rows` to `x` (first index on ties).
fn nearest_row(x: &[f32], rows: &[f32], dim: usize) -> usize {
    let mut best = (0, f32::INFINITY);
    for (j, c) in rows.chunks_exact(dim).enumerate() {
        let d = squared_distance(x, c);
        if d < best.1 {
            best = (j, d);
        }
    }
    best.0
}

/// Points per task of the seeding's bounds test (below 2¹⁶: indices within a chunk are `u16`).
const SEED_CHUNK: usize = 4096;

/// Measured points ahead whose rows the seeding and the assignments request from memory.
const ROW_PREFETCH: usize = 4;

/// Asks the CPU to bring every cache line of `row` in (a hint: no effect on any result).
#[inline(always)]
fn prefetch_row(row: &[f32]) {
    for x in row.iter().step_by(16) {
        prefetch(x);
    }
}

/// k-means++ seeding: the indices of the (at most `k`) points chosen as initial centres, and
/// the exact assignment of every point to its nearest seed (first seed on ties).
fn seed_plus_plus(data: &[f32], dim: usize, k: usize, seed: u64) -> (Vec<usize>, Vec<PointState>) {
    let n = data.len() / dim;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let first = rng.random_range(0..n as u64) as usize;
    let mut chosen = vec![first];
    let mut is_chosen = vec![false; n];
    is_chosen[first] = true;
    // (label, best d², its square root) per point.
    let c0 = row(data, dim, first);
    let mut near: Vec<(u32, f32, f32)> = data
        .par_chunks_exact(dim)
        .map(|x| {
            let d = squared_distance(x, c0);
            (0u32, d, d.sqrt())
        })
        .collect();
    // Per seed, half its distance to the newest one, less the margin.
    let mut limit = Vec::with_capacity(k);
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
        limit.clear();
        limit.extend(
            chosen[..label].iter().map(|&s| 0.5 * squared_distance(row(data, dim, s), c).sqrt() * (1.0 - MARGIN)),
        );
        // Plain loops over chunks (a rayon item per point cost 17 ns of the bounds test alone):
        // first the points the bounds cannot exclude, then their distances with the rows a few
        // points ahead requested from memory (they lie scattered over the rows, each 6 cache
        // lines, and were most of the seeding's time).
        near.par_chunks_mut(SEED_CHUNK).enumerate().for_each(|(chunk, near)| {
            let mut measure = [0u16; SEED_CHUNK];
            let mut m = 0;
            for (j, t) in near.iter().enumerate() {
                // d(x, c) ≥ d(s, c) − d(x, s) > d(x, s) when d(x, s) is clearly below half d(s, c).
                measure[m] = j as u16;
                m += usize::from(t.2 >= limit[t.0 as usize]);
            }
            let first = chunk * SEED_CHUNK;
            for (n, &j) in measure[..m].iter().enumerate() {
                if let Some(&ahead) = measure[..m].get(n + ROW_PREFETCH) {
                    prefetch_row(row(data, dim, first + ahead as usize));
                }
                let t = &mut near[j as usize];
                let d = squared_distance(row(data, dim, first + j as usize), c);
                if d < t.1 {
                    *t = (label as u32, d, d.sqrt());
                }
            }
        });
    }
    let states = near.into_iter().map(|(label, _, u)| PointState { label, upper: u }).collect();
    (chosen, states)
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

/// The centre groups of the Yinyang bounds: `⌈k / 10⌉` groups from [`GROUP_STEPS`] Lloyd steps
/// on the centres (the first centres, spread out by k-means++, as the initial group means);
/// empty groups dropped.
#[derive(Debug, Clone)]
struct Groups {
    /// The group of every centre.
    of: Vec<u32>,
    /// The centres of every group, ascending.
    members: Vec<Vec<u32>>,
}

impl Groups {
    fn new(centres: &[f32], dim: usize) -> Self {
        let k = centres.len() / dim;
        let t = k.div_ceil(CENTRES_PER_GROUP).max(1);
        let mut means = centres[..t * dim].to_vec();
        let mut of = vec![0u32; k];
        for step in 0..=GROUP_STEPS {
            for (j, o) in of.iter_mut().enumerate() {
                *o = nearest_row(row(centres, dim, j), &means, dim) as u32;
            }
            if step == GROUP_STEPS {
                break;
            }
            let mut sums = vec![0f64; t * dim];
            let mut count = vec![0usize; t];
            for (j, &g) in of.iter().enumerate() {
                count[g as usize] += 1;
                for (s, v) in sums[g as usize * dim..(g as usize + 1) * dim].iter_mut().zip(row(centres, dim, j)) {
                    *s += *v as f64;
                }
            }
            for g in (0..t).filter(|&g| count[g] > 0) {
                for (m, s) in means[g * dim..(g + 1) * dim].iter_mut().zip(&sums[g * dim..(g + 1) * dim]) {
                    *m = (s / count[g] as f64) as f32;
                }
            }
        }
        let mut members = vec![Vec::new(); t];
        for (j, &g) in of.iter().enumerate() {
            members[g as usize].push(j as u32);
        }
        // Renumber without the empty groups.
        let mut renumber = vec![0u32; t];
        members.retain(|m| !m.is_empty());
        for (g, m) in members.iter().enumerate() {
            renumber[of[m[0] as usize] as usize] = g as u32;
        }
        for o in &mut of {
            *o = renumber[*o as usize];
        }
        Self { of, members }
    }

    fn len(&self) -> usize {
        self.members.len()
    }
}

/// The bounds of the Yinyang iterations: per point, its state and a row of one lower bound
/// per group (of the distances to the group's centres other than the point's own).
struct Bounds {
    t: usize,
    states: Vec<PointState>,
    lower: Vec<f32>,
}

/// The bounds of the seeding assignment `states` (each point's nearest seed and its distance
/// `u`): by the triangle inequality a centre `j` is at least `d(c_a, c_j) − u` from a point of
/// centre `a`, so the group bound is the nearest other centre of the group less `u`, with
/// the margin on both terms (zero when negative).
fn first_bounds(centres: &[f32], dim: usize, groups: &Groups, states: Vec<PointState>) -> Bounds {
    let k = centres.len() / dim;
    let t = groups.len();
    // Per centre and group, the distance to the group's nearest other centre.
    let near: Vec<f32> = (0..k)
        .into_par_iter()
        .flat_map_iter(|a| {
            let ca = row(centres, dim, a);
            groups.members.iter().map(move |m| {
                m.iter()
                    .filter(|&&j| j as usize != a)
                    .map(|&j| squared_distance(ca, row(centres, dim, j as usize)))
                    .fold(f32::INFINITY, f32::min)
                    .sqrt()
            })
        })
        .collect();
    let mut lower = vec![0f32; states.len() * t];
    lower.par_chunks_mut(t).zip(states.par_iter()).for_each(|(lo, s)| {
        let gaps = &near[s.label as usize * t..(s.label as usize + 1) * t];
        for (l, &g) in lo.iter_mut().zip(gaps) {
            *l = (g * (1.0 - MARGIN) - s.upper * (1.0 + MARGIN)).max(0.0);
        }
    });
    Bounds { t, states, lower }
}

/// How far the last update moved every centre, and the largest of each group's.
struct Drift {
    centre: Vec<f32>,
    group: Vec<f32>,
}

/// The exact assignment (nearest centre, first index on ties) of every point, measuring only
/// what the bounds cannot exclude (see the module docs). The bounds are first moved by the
/// last update's `drift` in the same pass, then refreshed. Returns how many labels changed.
fn assign(data: &[f32], dim: usize, centres: &[f32], groups: &Groups, b: &mut Bounds, drift: &Drift) -> usize {
    let t = b.t;
    b.states
        .par_chunks_mut(ASSIGN_CHUNK)
        .zip(b.lower.par_chunks_mut(t * ASSIGN_CHUNK))
        .zip(data.par_chunks(dim * ASSIGN_CHUNK))
        .map(|((states, lower), x)| assign_chunk(x, dim, centres, groups, states, lower, drift))
        .sum()
}

/// Points per task of [`assign`] (below 2¹⁶: indices within a chunk are `u16`).
const ASSIGN_CHUNK: usize = 256;

/// [`assign`] of the points `x` (rows of `dim`), their states and bounds (one per group of
/// `drift`). Compiled also for AVX2, chosen at run time (the distances are the same either
/// way, see [`squared_distances`]).
#[multiversion(targets("x86_64+avx2+fma"))]
fn assign_chunk(
    x: &[f32],
    dim: usize,
    centres: &[f32],
    groups: &Groups,
    states: &mut [PointState],
    lower: &mut [f32],
    drift: &Drift,
) -> usize {
    let t = drift.group.len();
    // Per group: (smallest d², its centre, second smallest d²); centre u32::MAX when skipped.
    let mut scan = vec![(0f32, 0u32, 0f32); t];
    let mut changed = 0;
    // First every point's bounds moved, and the points they cannot settle, each with its
    // global bound; then those, their rows requested a few points ahead (see the seeding).
    let mut measure = [(0u16, 0f32); ASSIGN_CHUNK];
    let mut m = 0;
    for (j, (st, lo)) in states.iter_mut().zip(lower.chunks_mut(t)).enumerate() {
        st.upper += drift.centre[st.label as usize];
        let global = shrink(lo, &drift.group) * (1.0 - MARGIN);
        measure[m] = (j as u16, global);
        m += usize::from(st.upper >= global);
    }
    for (n, &(j, global)) in measure[..m].iter().enumerate() {
        if let Some(&(ahead, _)) = measure[..m].get(n + ROW_PREFETCH) {
            prefetch_row(row(x, dim, ahead as usize));
        }
        let j = j as usize;
        let (st, lo, x) = (&mut states[j], &mut lower[j * t..(j + 1) * t], row(x, dim, j));
        let a = st.label as usize;
        let da = squared_distance(x, row(centres, dim, a));
        let mut u = da.sqrt();
        st.upper = u;
        if u < global {
            continue;
        }
        let (mut best, mut best_d) = (a, da);
        for (g, members) in groups.members.iter().enumerate() {
            if u < lo[g] * (1.0 - MARGIN) {
                scan[g].1 = u32::MAX;
                continue;
            }
            let (mut d1, mut j1, mut d2) = (f32::INFINITY, u32::MAX, f32::INFINITY);
            // Four at a time, then one at a time; in this function's body, not in closures
            // (which would not share its target features, so the distances were calls).
            for quad in members.chunks(4) {
                let mut d4 = [f32::INFINITY; 4];
                if let &[a, b, c, e] = quad {
                    d4 = squared_distances(x, [a, b, c, e].map(|j| row(centres, dim, j as usize)));
                } else {
                    for (d, &j) in d4.iter_mut().zip(quad) {
                        *d = squared_distance(x, row(centres, dim, j as usize));
                    }
                }
                for (&j, &d) in quad.iter().zip(&d4) {
                    if d < d1 {
                        (d2, d1, j1) = (d1, d, j);
                    } else if d < d2 {
                        d2 = d;
                    }
                    if d < best_d || (d == best_d && (j as usize) < best) {
                        (best, best_d) = (j as usize, d);
                        u = best_d.sqrt();
                    }
                }
            }
            scan[g] = (d1, j1, d2);
        }
        for (g, (l, &(d1, j1, d2))) in lo.iter_mut().zip(scan.iter()).enumerate() {
            if j1 == u32::MAX {
                // Skipped: its bound holds; the old centre joins it if the point left.
                if g == groups.of[a] as usize && best != a {
                    *l = l.min(da.sqrt());
                }
            } else {
                // Measured: its nearest centre other than the new own one (`j1` is the own one
                // exactly when the own one is in the group: both are the first index at the
                // smallest d²).
                *l = if j1 as usize == best { d2 } else { d1 }.sqrt();
            }
        }
        *st = PointState { label: best as u32, upper: best_d.sqrt() };
        changed += (best != a) as usize;
    }
    changed
}

/// Re-seeds empty clusters from the farthest points (see the module docs); returns how many.
/// The centre itself moves in the following [`update_centres`] (the mean of its one member),
/// so that its drift, and with it every lower bound, accounts for the jump.
fn reseed_empty(data: &[f32], dim: usize, centres: &[f32], b: &mut Bounds) -> usize {
    let k = centres.len() / dim;
    let t = b.t;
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
        b.lower[i * t..(i + 1) * t].fill(0.0);
        done += 1;
    }
    done
}

/// The points of every cluster, ascending (a counting sort of the labels).
fn cluster_members(states: &[PointState], k: usize) -> (Vec<usize>, Vec<u32>) {
    let mut start = vec![0usize; k + 1];
    for s in states {
        start[s.label as usize + 1] += 1;
    }
    for j in 0..k {
        start[j + 1] += start[j];
    }
    let mut next = start.clone();
    let mut points = vec![0u32; states.len()];
    for (i, s) in states.iter().enumerate() {
        let j = s.label as usize;
        points[next[j]] = i as u32;
        next[j] += 1;
    }
    (start, points)
}

/// Brings `sums` up to the labels of `states`, moves every centre whose membership changed
/// since the last update (all at the first) to the mean of its members and, when `objective`
/// is tracked, refreshes the per-cluster objective `sse` of those clusters. Returns how far
/// each centre moved (0 for the others).
fn update_centres(
    data: &[f32],
    dim: usize,
    centres: &mut [f32],
    states: &[PointState],
    sse: &mut [f64],
    sums: &mut CentreSums,
    objective: Objective,
) -> Vec<f32> {
    let k = centres.len() / dim;
    let dirty = sums.follow(data, dim, states);
    let members = (objective == Objective::Track).then(|| cluster_members(states, k));
    let sums = &*sums;
    let moved: Vec<(f32, f64)> = centres
        .par_chunks_exact_mut(dim)
        .zip(sse.par_iter())
        .enumerate()
        .map(|(j, (c, &old_sse))| {
            let count = sums.counts[j];
            if !dirty[j] {
                return (0.0, old_sse);
            }
            if count == 0 {
                return (0.0, 0.0);
            }
            let old = c.to_vec();
            for (c, &s) in c.iter_mut().zip(&sums.sums[j * dim..(j + 1) * dim]) {
                *c = fixed_mean(s, count, sums.scale);
            }
            let drift = squared_distance(&old, c).sqrt();
            let Some((start, points)) = &members else { return (drift, 0.0) };
            let c = &*c;
            let sse = points[start[j]..start[j + 1]]
                .iter()
                .map(|&i| {
                    row(data, dim, i as usize).iter().zip(c).map(|(a, b)| (*a as f64 - *b as f64).powi(2)).sum::<f64>()
                })
                .sum();
            (drift, sse)
        })
        .collect();
    for (s, m) in sse.iter_mut().zip(&moved) {
        *s = m.1;
    }
    moved.into_iter().map(|m| m.0).collect()
}

/// Lloyd k-means of `n = data.len() / dim` points of dimension `dim` (row-major) into `k`
/// clusters (`k` is clamped to `n`), at most `max_iter` centre updates, stopping as soon as an
/// assignment step changes no label. k-means++ seeding from `seed`; see the module docs for
/// the acceleration, the empty-cluster rule and determinism. Data must be finite; trailing
/// values that do not fill a row are ignored. `n == 0`, `k == 0` or `dim == 0` give an empty
/// result. Memory: `n · ⌈k/10⌉` f32 bounds (10 MB at n = 100 000, k = 256).
pub fn kmeans(data: &[f32], dim: usize, k: usize, max_iter: usize, seed: u64) -> KMeans {
    kmeans_with(data, dim, k, max_iter, seed, Objective::Track)
}

/// Whether [`kmeans_with`] computes the objective after every centre update.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Objective {
    /// [`KMeans::objective`] filled, as [`kmeans`] does.
    Track,
    /// [`KMeans::objective`] left empty: a second pass over every moved cluster's members per
    /// iteration saved (0.4–0.7 s of the 3.6 s single-thread k-means of a DiffLocks-size
    /// hairstyle). Centres, labels and iterations are the same.
    Skip,
}

/// [`kmeans`], with the objective tracked or not.
pub fn kmeans_with(data: &[f32], dim: usize, k: usize, max_iter: usize, seed: u64, objective: Objective) -> KMeans {
    let n = data.len().checked_div(dim).unwrap_or(0);
    let k = k.min(n);
    if k == 0 {
        return KMeans { centres: Vec::new(), labels: vec![0; n], objective: Vec::new(), iterations: 0 };
    }
    let data = &data[..n * dim];
    let (seeds, states) = seed_plus_plus(data, dim, k, seed);
    let k = seeds.len();
    let mut centres = Vec::with_capacity(k * dim);
    for &i in &seeds {
        centres.extend_from_slice(row(data, dim, i));
    }
    let groups = Groups::new(&centres, dim);
    let mut bounds = first_bounds(&centres, dim, &groups, states);
    let t = bounds.t;
    let (mut objectives, mut iterations) = (Vec::new(), 0);
    let mut sse = vec![0f64; k];
    let mut sums = CentreSums::new(data, dim, k);
    for _ in 0..max_iter {
        reseed_empty(data, dim, &centres, &mut bounds);
        let centre = update_centres(data, dim, &mut centres, &bounds.states, &mut sse, &mut sums, objective);
        iterations += 1;
        if objective == Objective::Track {
            objectives.push(sse.iter().sum());
        }
        let mut group = vec![0f32; t];
        for (j, &d) in centre.iter().enumerate() {
            let g = groups.of[j] as usize;
            group[g] = group[g].max(d);
        }
        let changed = assign(data, dim, &centres, &groups, &mut bounds, &Drift { centre, group });
        if changed == 0 {
            break;
        }
    }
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
    fn distances_at_once_equal_one_at_a_time() {
        for dim in [1usize, 7, 8, 13, 96] {
            let data = random_data(5, dim, dim as u64);
            let rows: [&[f32]; 4] = std::array::from_fn(|r| row(&data, dim, r + 1));
            let want = rows.map(|b| squared_distance(row(&data, dim, 0), b));
            // And each is the squared distance (a plain f64 sum as the oracle).
            for (b, w) in rows.iter().zip(want) {
                let exact: f64 = row(&data, dim, 0).iter().zip(*b).map(|(x, y)| ((x - y) as f64).powi(2)).sum();
                assert!((w as f64 - exact).abs() <= 1e-5 * exact.max(1e-12), "dim {dim}: {w} vs {exact}");
            }
            assert_eq!(
                squared_distances(row(&data, dim, 0), rows).map(f32::to_bits),
                want.map(f32::to_bits),
                "dim {dim}"
            );
        }
    }

    #[test]
    fn avx_distances_are_the_portable_ones_bit_for_bit() {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx") {
            for dim in [0usize, 1, 7, 8, 9, 13, 16, 31, 96, 100] {
                let data = random_data(5, dim, 10 + dim as u64);
                // Values of every scale, so that the order of the sums shows.
                let data: Vec<f32> = data.iter().enumerate().map(|(i, v)| v * 10f32.powi(i as i32 % 7 - 3)).collect();
                let rows: [&[f32]; 4] = std::array::from_fn(|r| row(&data, dim, r + 1));
                let a = row(&data, dim, 0);
                // SAFETY: the CPU has AVX, checked above.
                let avx = unsafe { squared_distances_avx(a, rows) };
                assert_eq!(avx.map(f32::to_bits), squared_distances_portable(a, rows).map(f32::to_bits), "dim {dim}");
                // SAFETY: as above.
                let one = unsafe { squared_distances_avx(a, [rows[2]]) };
                assert_eq!(one[0].to_bits(), squared_distances_portable(a, [rows[2]])[0].to_bits(), "dim {dim}");
            }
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

    /// k-means++ measuring every point in every round.
    fn plus_plus_oracle(data: &[f32], dim: usize, k: usize, seed: u64) -> (Vec<usize>, Vec<u32>) {
        let n = data.len() / dim;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut chosen = vec![rng.random_range(0..n as u64) as usize];
        let mut near: Vec<(u32, f32)> =
            (0..n).map(|i| (0, squared_distance(row(data, dim, i), row(data, dim, chosen[0])))).collect();
        while chosen.len() < k {
            let total: f64 = near.iter().map(|t| t.1 as f64).sum();
            let mut pick = None;
            if total > 0.0 {
                let r = rng.random::<f64>() * total;
                let (mut acc, mut last) = (0.0f64, None);
                for (i, t) in near.iter().enumerate().filter(|(_, t)| t.1 > 0.0) {
                    acc += t.1 as f64;
                    last = Some(i);
                    if acc > r {
                        pick = Some(i);
                        break;
                    }
                }
                pick = pick.or(last);
            }
            let Some(p) = pick.or_else(|| (0..n).find(|i| !chosen.contains(i))) else { break };
            let label = chosen.len() as u32;
            chosen.push(p);
            for (i, t) in near.iter_mut().enumerate() {
                let d = squared_distance(row(data, dim, i), row(data, dim, p));
                if d < t.1 {
                    *t = (label, d);
                }
            }
        }
        (chosen, near.iter().map(|t| t.0).collect())
    }

    /// Plain Lloyd: full assignments, every mean and objective recomputed, the same seeding and
    /// empty-cluster rule.
    fn lloyd_oracle(data: &[f32], dim: usize, k: usize, max_iter: usize, seed: u64) -> KMeans {
        let n = data.len() / dim;
        let (seeds, mut labels) = plus_plus_oracle(data, dim, k.min(n), seed);
        let k = seeds.len();
        let mut centres: Vec<f32> = seeds.iter().flat_map(|&i| row(data, dim, i).to_vec()).collect();
        let mut objective = Vec::new();
        let d64 = |x: &[f32], c: &[f32]| x.iter().zip(c).map(|(a, b)| (*a as f64 - *b as f64).powi(2)).sum::<f64>();
        let scale = fixed_scale(data, n);
        for _ in 0..max_iter {
            // Empty clusters take the farthest points of clusters with two members or more.
            let mut count = vec![0usize; k];
            labels.iter().for_each(|&l| count[l as usize] += 1);
            let dist: Vec<f32> =
                (0..n).map(|i| squared_distance(row(data, dim, i), row(&centres, dim, labels[i] as usize))).collect();
            let mut far: Vec<usize> = (0..n).filter(|&i| dist[i] > 0.0).collect();
            far.sort_by(|&a, &b| dist[b].total_cmp(&dist[a]).then(a.cmp(&b)));
            let mut far = far.into_iter();
            for j in 0..k {
                if count[j] == 0 {
                    if let Some(i) = far.by_ref().find(|&i| count[labels[i] as usize] >= 2) {
                        count[labels[i] as usize] -= 1;
                        count[j] = 1;
                        labels[i] = j as u32;
                    }
                }
            }
            let mut sse = 0f64;
            for j in 0..k {
                let members: Vec<usize> = (0..n).filter(|&i| labels[i] as usize == j).collect();
                if !members.is_empty() {
                    for d in 0..dim {
                        let s: i64 = members.iter().map(|&i| fixed(data[i * dim + d], scale)).sum();
                        centres[j * dim + d] = fixed_mean(s, members.len() as u32, scale);
                    }
                }
                let c = row(&centres, dim, j);
                sse += members.iter().map(|&i| d64(row(data, dim, i), c)).sum::<f64>();
            }
            objective.push(sse);
            let new: Vec<u32> = (0..n).map(|i| nearest_row(row(data, dim, i), &centres, dim) as u32).collect();
            let changed = new != labels;
            labels = new;
            if !changed {
                break;
            }
        }
        KMeans { centres, labels, iterations: objective.len(), objective }
    }

    #[test]
    fn centre_sums_follow_moves_exactly() {
        let (n, dim, k) = (3000, 7, 9);
        let data: Vec<f32> = random_data(n, dim, 9).iter().enumerate().map(|(i, v)| v * (1 + i % 5) as f32).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(10);
        let mut states: Vec<PointState> =
            (0..n).map(|_| PointState { label: rng.random_range(0..k as u32), upper: 0.0 }).collect();
        let mut sums = CentreSums::new(&data, dim, k);
        for round in 0..6 {
            sums.follow(&data, dim, &states);
            for j in 0..k {
                let members: Vec<usize> = (0..n).filter(|&i| states[i].label as usize == j).collect();
                assert_eq!(sums.counts[j] as usize, members.len(), "round {round}");
                for d in 0..dim {
                    let fresh: i64 = members.iter().map(|&i| fixed(data[i * dim + d], sums.scale)).sum();
                    assert_eq!(sums.sums[j * dim + d], fresh, "round {round}, cluster {j}");
                }
            }
            // Move a tenth of the points, some twice in a round's worth of moves.
            for _ in 0..n / 10 {
                states[rng.random_range(0..n)].label = rng.random_range(0..k as u32);
            }
        }
    }

    #[test]
    fn every_step_is_that_of_plain_lloyd() {
        // Clustered and uniform data, k small and large against n, duplicates (empty clusters).
        let (blobs, _) = planted(20, 40, 24, 8);
        let dup: Vec<f32> = random_data(50, 6, 4).repeat(8);
        // Millimetres and micrometres: the fixed point of the centre sums follows the data.
        let scaled = |f: f32| random_data(800, 12, 5).iter().map(|v| v * f).collect::<Vec<f32>>();
        let cases: Vec<(Vec<f32>, usize, usize, usize)> = vec![
            (random_data(2000, 96, 1), 96, 64, 30),
            (scaled(1000.0), 12, 40, 50),
            (scaled(1e-6), 12, 40, 50),
            (random_data(1500, 8, 2), 8, 120, 50),
            (blobs, 24, 26, 50),
            (random_data(400, 3, 3), 3, 200, 50),
            (dup, 6, 70, 50),
        ];
        for (c, (data, dim, k, iters)) in cases.iter().enumerate() {
            for seed in 0..2 {
                let km = kmeans(data, *dim, *k, *iters, seed);
                let oracle = lloyd_oracle(data, *dim, *k, *iters, seed);
                assert!(km.iterations >= 1, "case {c}");
                assert_eq!(km, oracle, "case {c}, seed {seed}");
                assert_eq!(kmeans_plus_plus(data, *dim, *k, seed), plus_plus_oracle(data, *dim, *k, seed).0);
            }
        }
    }

    #[test]
    fn skipping_the_objective_changes_nothing_else() {
        for (data, dim, k, iters) in [(random_data(2000, 96, 1), 96, 64, 30), (random_data(400, 3, 3), 3, 200, 50)] {
            let tracked = kmeans(&data, dim, k, iters, 5);
            let skipped = kmeans_with(&data, dim, k, iters, 5, Objective::Skip);
            assert!(skipped.objective.is_empty());
            assert_eq!(tracked.iterations, tracked.objective.len());
            assert_eq!(KMeans { objective: tracked.objective.clone(), ..skipped }, tracked);
        }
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
        let mut b = Bounds { t: 2, states, lower: vec![1.0; 8] };
        assert_eq!(reseed_empty(&data, 1, &centres, &mut b), 1);
        assert_eq!(b.states[3].label, 1);
        assert_eq!(&b.lower[6..8], &[0.0, 0.0]);
        let mut sums = CentreSums::new(&data, 1, 2);
        let drift = update_centres(&data, 1, &mut centres, &b.states, &mut [0.0, 0.0], &mut sums, Objective::Track);
        assert_eq!(centres[1], 10.0);
        assert!((drift[1] - 9.9).abs() < 1e-5, "{drift:?}");
    }
}
