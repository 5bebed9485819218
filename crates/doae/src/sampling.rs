//! What one iteration draws from one hairstyle: encoder points, FPS tokens and supervision
//! queries with **even sampling** over the orientation bins — read by the window from a tuple
//! in the sampling layout ([`hairtool_dataset::layout`]), never the whole tuple.
//!
//! Per hairstyle and iteration:
//!
//! - **Encoder points**: `uniform_points` rows of `P_uniform` and `salient_points` rows of
//!   `P_salient`: one contiguous window of each at a random start (wrapping round the end).
//!   The clouds are stored in random order, so a window is a uniform random sample without
//!   replacement; a cloud smaller than the draw is taken whole plus random repeats. FPS then
//!   picks `tokens` of each drawn subset (FPS over the full 2 M-point cloud would cost O(N·K)
//!   per iteration; 3DShape2VecSet and Dora do the same), starting from a random drawn point
//!   (`random_fps_start`).
//! - **Queries**, `queries_per_iter` of them, in three windows (four or five when one wraps):
//!   - *even part* (`even_fraction` of them, when `even_sampling` is on): spread evenly over
//!     the non-empty hair orientation bins (the bust's extra bin `direction_bins` is not a
//!     hair bin), the same count from every bin (the remainder goes to bins chosen at random):
//!     a window of rounds of the tuple's even table, a round being one row of every non-empty
//!     hair bin, each bin's rows in random order (cycling when the bin is smaller than the
//!     window). Rare directions (curls, the non-vertical parts of a strand) are then seen as
//!     often as the dominant downward one;
//!   - *importance part* (the rest; all queries when `even_sampling` is off — the paper's
//!     ablation): a uniform pool of `importance_pool` × as many queries — a window of the hair
//!     queries (which the layout interleaves so that it holds every bin in proportion to its
//!     size) and one of the bust's, in proportion to their counts — from which the part is
//!     drawn with replacement with weight `exp(−|sdf|/sdf_tau_m) + importance_floor`
//!     (sampling–importance–resampling, with systematic resampling: each pool query is drawn
//!     within one of its expected count), so queries near the surface dominate and the far
//!     field keeps a share. The weights come from the window itself, so `sdf_tau_m` and
//!     `importance_floor` stay training settings.
//!
//! Every draw is a deterministic function of its RNG, which the trainer seeds from
//! `(seed, iteration, batch slot)`: a resumed run draws exactly what the uninterrupted one did.

use hairtool_dataset::{QueryRows, RowSource};
use rand::seq::index;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::config::SamplingConfig;
use crate::error::{DoaeError, Result};
use crate::fps::farthest_point_sampling_rows;

/// Whether style tags say curly (`tags.curl == "curly"`); "wavy" and "straight" are not.
pub fn curl_is_curly(tags: &serde_json::Value) -> bool {
    tags.get("curl").and_then(|c| c.as_str()).is_some_and(|c| c.eq_ignore_ascii_case("curly"))
}

/// What one hairstyle contributes to one iteration.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Draw {
    pub uniform: Vec<[f32; 7]>,
    /// Indices into `uniform`.
    pub uniform_tokens: Vec<usize>,
    pub salient: Vec<[f32; 7]>,
    pub salient_tokens: Vec<usize>,
    /// The supervision queries: position, signed distance, orientation.
    pub queries: QueryRows,
    /// Their class (1 hair, 0 bust), from their bin.
    pub class: Vec<u8>,
}

/// Reads the window of `k` rows of `n` (`k ≤ n`, `n > 0`) at a random start, wrapping round
/// the end: `read(start, len)` once, and again from row 0 for the rest.
fn read_wrapped<F>(
    n: usize,
    k: usize,
    rng: &mut ChaCha8Rng,
    mut read: F,
) -> std::result::Result<(), hairtool_dataset::DatasetError>
where
    F: FnMut(usize, usize) -> std::result::Result<(), hairtool_dataset::DatasetError>,
{
    let start = rng.random_range(0..n);
    let first = k.min(n - start);
    read(start, first)?;
    if k > first {
        read(0, k - first)?;
    }
    Ok(())
}

/// `k` rows of a cloud of `n` rows read by `read(start, len, out)`: a wrapped window when
/// `k ≤ n`, else every row once plus random repeats.
fn read_cloud<F>(n: usize, k: usize, rng: &mut ChaCha8Rng, what: &str, mut read: F) -> Result<Vec<[f32; 7]>>
where
    F: FnMut(usize, usize, &mut Vec<[f32; 7]>) -> std::result::Result<(), hairtool_dataset::DatasetError>,
{
    if n == 0 {
        return Err(DoaeError::Data { what: format!("the {what} cloud is empty") });
    }
    let mut rows = Vec::with_capacity(k);
    if k <= n {
        read_wrapped(n, k, rng, |start, len| read(start, len, &mut rows))?;
    } else {
        read(0, n, &mut rows)?;
        for _ in n..k {
            let r = rows[rng.random_range(0..n)];
            rows.push(r);
        }
    }
    Ok(rows)
}

/// `total` split over `sizes` in proportion (largest remainders, ties to the lower index);
/// never more than a size.
fn apportion(total: usize, sizes: &[usize]) -> Vec<usize> {
    let sum: usize = sizes.iter().sum();
    if sum == 0 {
        return vec![0; sizes.len()];
    }
    let total = total.min(sum);
    let exact: Vec<f64> = sizes.iter().map(|&s| total as f64 * s as f64 / sum as f64).collect();
    let mut out: Vec<usize> = exact.iter().map(|e| e.floor() as usize).collect();
    let mut left = total - out.iter().sum::<usize>();
    let mut order: Vec<usize> = (0..sizes.len()).collect();
    order.sort_by(|&a, &b| (exact[b] - exact[b].floor()).total_cmp(&(exact[a] - exact[a].floor())).then(a.cmp(&b)));
    for &i in &order {
        if left == 0 {
            break;
        }
        if out[i] < sizes[i] {
            out[i] += 1;
            left -= 1;
        }
    }
    out
}

/// The draw of one hairstyle for one iteration (see the module docs).
pub fn draw(src: &mut dyn RowSource, sampling: &SamplingConfig, tokens: usize, rng: &mut ChaCha8Rng) -> Result<Draw> {
    let fps = |rows: &[[f32; 7]], rng: &mut ChaCha8Rng| {
        let start = if sampling.random_fps_start { rng.random_range(0..rows.len()) } else { 0 };
        farthest_point_sampling_rows(rows, tokens, start)
    };
    let n = src.uniform_rows();
    let uniform = read_cloud(n, sampling.uniform_points, rng, "uniform", |s, l, o| src.read_uniform(s, l, o))?;
    let uniform_tokens = fps(&uniform, rng);
    let n = src.salient_rows();
    let salient = read_cloud(n, sampling.salient_points, rng, "salient", |s, l, o| src.read_salient(s, l, o))?;
    let salient_tokens = fps(&salient, rng);
    let (queries, class) = draw_queries(src, sampling, rng)?;
    Ok(Draw { uniform, uniform_tokens, salient, salient_tokens, queries, class })
}

/// The supervision queries of one iteration and their classes (see the module docs).
pub fn draw_queries(
    src: &mut dyn RowSource,
    sampling: &SamplingConfig,
    rng: &mut ChaCha8Rng,
) -> Result<(QueryRows, Vec<u8>)> {
    let offsets = src.bin_offsets().to_vec();
    if offsets.len() < 2 || offsets[offsets.len() - 1] == 0 {
        return Err(DoaeError::Data { what: "the tuple has no supervision queries".into() });
    }
    let bust = offsets.len() - 2;
    let (hair_rows, bust_rows) = (offsets[bust] as usize, (offsets[bust + 1] - offsets[bust]) as usize);
    let total = sampling.queries_per_iter;
    let mut out = QueryRows::default();
    let mut class = Vec::with_capacity(total);
    // Even part: whole rounds of the even table, one row of every non-empty hair bin each; the
    // remainder of the share from one more round, at bins chosen at random.
    let filled = hairtool_dataset::layout::filled_hair_bins(&offsets).len();
    let table_rounds = src.even_rows().checked_div(filled).unwrap_or(0);
    if sampling.even_sampling && table_rounds > 0 {
        let n_even = ((total as f64) * sampling.even_fraction as f64).round() as usize;
        let (per_bin, extra) = (n_even / filled, n_even % filled);
        let rounds = per_bin + usize::from(extra > 0);
        let mut window = QueryRows::default();
        let start = rng.random_range(0..table_rounds);
        let mut left = rounds;
        let mut at = start;
        while left > 0 {
            let r = left.min(table_rounds - at);
            src.read_even(at * filled, r * filled, &mut window)?;
            left -= r;
            at = 0;
        }
        push_rows(&mut out, &window, 0..per_bin * filled);
        for j in index::sample(rng, filled, extra) {
            let k = per_bin * filled + j;
            push_rows(&mut out, &window, k..k + 1);
        }
        class.extend(std::iter::repeat_n(1u8, n_even));
    }
    // Importance part: a pool of hair and bust queries in proportion to their counts (a window
    // of the hair rows holds every hair bin in proportion), drawn from by weight.
    let n_importance = total - out.len();
    if n_importance == 0 {
        return Ok((out, class));
    }
    let pool_size = ((n_importance as f64 * sampling.importance_pool as f64).ceil() as usize).max(1);
    let share = apportion(pool_size, &[hair_rows, bust_rows]);
    let mut pool = QueryRows::default();
    let mut pool_class = Vec::with_capacity(share[0] + share[1]);
    for (c, base, rows, k) in [(1u8, 0, hair_rows, share[0]), (0u8, hair_rows, bust_rows, share[1])] {
        if k > 0 {
            read_wrapped(rows, k, rng, |start, l| src.read_queries(base + start, l, &mut pool))?;
            pool_class.extend(std::iter::repeat_n(c, k));
        }
    }
    let mut acc = 0.0f64;
    let cdf: Vec<f64> = pool
        .sdf
        .iter()
        .map(|&d| {
            if d.is_finite() {
                acc += ((-(d.abs() / sampling.sdf_tau_m)).exp() + sampling.importance_floor) as f64;
            }
            acc
        })
        .collect();
    if acc.is_nan() || acc <= 0.0 {
        return Err(DoaeError::Data {
            what: "no drawn query has a positive importance weight (non-finite sdf?)".into(),
        });
    }
    // Systematic resampling: one random offset, then `n_importance` evenly spaced points of the
    // weight's CDF, found in one sweep (each pool query is drawn ⌊m·w/Σw⌋ or ⌈m·w/Σw⌉ times;
    // a binary search per draw was 8 % of the loader's time, bound by its dependent loads).
    let u0 = rng.random::<f64>();
    let mut k = 0;
    for i in 0..n_importance {
        let u = (u0 + i as f64) / n_importance as f64 * acc;
        while k + 1 < cdf.len() && cdf[k] <= u {
            k += 1;
        }
        push_rows(&mut out, &pool, k..k + 1);
        class.push(pool_class[k]);
    }
    Ok((out, class))
}

fn push_rows(out: &mut QueryRows, from: &QueryRows, range: std::ops::Range<usize>) {
    out.points.extend_from_slice(&from.points[range.clone()]);
    out.sdf.extend_from_slice(&from.sdf[range.clone()]);
    out.orientation.extend_from_slice(&from.orientation[range]);
}

/// Up to `max` hair queries (all when `max` is 0) with their orientations, for evaluation: a
/// window of the hair rows, which holds every hair bin in proportion to its size (a uniform
/// random sample of the hair queries, stratified by bin); one read, two when it wraps.
pub fn hair_queries(src: &mut dyn RowSource, max: usize, rng: &mut ChaCha8Rng) -> Result<QueryRows> {
    let offsets = src.bin_offsets().to_vec();
    let bust = offsets.len().saturating_sub(2);
    let hair_total = offsets.get(bust).copied().unwrap_or(0) as usize;
    let mut out = QueryRows::default();
    if max == 0 || max >= hair_total {
        src.read_queries(0, hair_total, &mut out)?;
        return Ok(out);
    }
    read_wrapped(hair_total, max, rng, |start, l| src.read_queries(start, l, &mut out))?;
    Ok(out)
}

/// Up to `max` hair rows of the uniform cloud (all when `max` is 0): windows from a random
/// start until enough hair rows came (the cloud is in random order).
pub fn uniform_hair_rows(src: &mut dyn RowSource, max: usize, rng: &mut ChaCha8Rng) -> Result<Vec<[f32; 7]>> {
    const STEP: usize = 1 << 16;
    let n = src.uniform_rows();
    if n == 0 {
        return Ok(Vec::new());
    }
    let want = if max == 0 { usize::MAX } else { max };
    let mut start = rng.random_range(0..n);
    let (mut seen, mut out, mut rows) = (0, Vec::new(), Vec::new());
    while seen < n && out.len() < want {
        let len = STEP.min(n - seen).min(n - start);
        rows.clear();
        src.read_uniform(start, len, &mut rows)?;
        out.extend(rows.iter().filter(|r| r[6] > 0.5).take(want - out.len()));
        seen += len;
        start = (start + len) % n;
    }
    Ok(out)
}

/// The stateless RNG of one (seed, iteration, stream): resuming needs only the iteration.
pub fn stream_rng(seed: u64, iteration: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(splitmix64(seed ^ splitmix64(iteration.wrapping_add(0x9e37_79b9))));
    rng.set_stream(stream);
    rng
}

/// RNG streams of an iteration: the batch slots use `0..batch`, these are past them.
pub mod streams {
    /// The KL reparameterisation noise.
    pub const NOISE: u64 = 1 << 40;
    /// The hairstyle order of an epoch (the "iteration" is then the epoch).
    pub const ORDER: u64 = (1 << 40) + 1;
    /// Validation draws.
    pub const VALIDATION: u64 = (1 << 40) + 2;
    /// The mean-latent and evaluation draws.
    pub const INFERENCE: u64 = (1 << 40) + 3;
}

/// The splitmix64 finaliser.
pub fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Standard normal samples, deterministic in the RNG: `rand_distr`'s ziggurat, which draws
/// the KL noise of a batch (batch × latent tokens × channels values, half a million at the tiny
/// configuration) about four times as fast as Box–Muller's logarithm, square root and sine.
pub fn standard_normal(n: usize, rng: &mut ChaCha8Rng) -> Vec<f32> {
    (0..n).map(|_| rng.sample::<f32, _>(rand_distr::StandardNormal)).collect()
}

/// The order in which epoch `epoch` visits `n` hairstyles (a seeded permutation).
pub fn epoch_order(seed: u64, epoch: u64, n: usize) -> Vec<usize> {
    let mut rng = stream_rng(seed, epoch, streams::ORDER);
    let mut order: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        let j = rng.random_range(0..=i);
        order.swap(i, j);
    }
    order
}

#[cfg(test)]
mod tests {
    use super::*;
    use hairtool_dataset::{Queries, Tuple, TupleInfo, TupleRows};

    /// 2 000 hair queries, 90 % in bin 0 (the dominant direction), the rest spread over bins
    /// 1..=9, plus 500 bust queries in bin 64; arranged.
    fn skewed_tuple() -> Tuple {
        let mut q = Queries::default();
        for i in 0..2000u32 {
            let bin = if i % 10 == 0 { 1 + (i / 10 % 9) as u16 } else { 0 };
            q.points.push([i as f32 * 1e-4, 0.0, 0.0]);
            q.sdf.push(if i % 2 == 0 { 0.0 } else { 0.05 });
            q.orientation.push([bin as f32, -1.0, 0.0]);
            q.class.push(1);
            q.bin.push(bin);
        }
        for i in 0..500 {
            q.points.push([0.0, i as f32 * 1e-4, 0.0]);
            q.sdf.push(-0.2);
            q.orientation.push([64.0, 0.0, 0.0]);
            q.class.push(0);
            q.bin.push(64);
        }
        let mut t = Tuple {
            info: TupleInfo { name: "skewed".into(), ..Default::default() },
            uniform: (0..300).map(|i| [i as f32, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0]).collect(),
            salient: (0..100).map(|i| [0.0, i as f32, 0.0, 0.0, -1.0, 0.0, 1.0]).collect(),
            queries: q,
            ..Default::default()
        };
        t.arrange(300, 0, 64, 1).unwrap();
        t
    }

    /// The bin of each drawn query (stored in its orientation's x).
    fn bin_histogram(q: &QueryRows) -> std::collections::BTreeMap<u16, usize> {
        let mut h = std::collections::BTreeMap::new();
        for o in &q.orientation {
            *h.entry(o[0] as u16).or_insert(0) += 1;
        }
        h
    }

    #[test]
    fn even_sampling_spreads_the_even_share_over_hair_bins() {
        let cfg = SamplingConfig { queries_per_iter: 1000, even_fraction: 1.0, ..Default::default() };
        let t = skewed_tuple();
        let (q, class) = draw_queries(&mut TupleRows::new(&t).unwrap(), &cfg, &mut stream_rng(1, 0, 0)).unwrap();
        assert_eq!((q.len(), class.len()), (1000, 1000));
        let h = bin_histogram(&q);
        assert_eq!(h.len(), 10, "{h:?}");
        assert!(h.values().all(|&c| c == 100), "{h:?}");
        assert!(class.iter().all(|&c| c == 1));
    }

    /// The even part draws every query of a bin about equally often over many draws (the
    /// even table cycles the bin; chi-square over the 22 queries of bin 5), and of the
    /// dominant bin's 1 800 the table's 1 024 rounds.
    #[test]
    fn the_even_part_covers_each_bin_uniformly() {
        let cfg = SamplingConfig { queries_per_iter: 1000, even_fraction: 1.0, ..Default::default() };
        let t = skewed_tuple();
        let mut src = TupleRows::new(&t).unwrap();
        let mut counts = std::collections::BTreeMap::<u32, f64>::new();
        let mut dominant = std::collections::BTreeSet::new();
        for k in 0..300 {
            let (q, _) = draw_queries(&mut src, &cfg, &mut stream_rng(9, k, 0)).unwrap();
            for (p, o) in q.points.iter().zip(&q.orientation) {
                let id = (p[0] * 1e4).round() as u32;
                match o[0] as u16 {
                    5 => *counts.entry(id).or_insert(0.0) += 1.0,
                    0 => {
                        dominant.insert(id);
                    }
                    _ => {}
                }
            }
        }
        let in_bin5 = t.queries.bin.iter().filter(|&&b| b == 5).count();
        assert_eq!(counts.len(), in_bin5);
        let n: f64 = counts.values().sum();
        let e = n / in_bin5 as f64;
        let chi2: f64 = counts.values().map(|&o| (o - e).powi(2) / e).sum();
        // 21 degrees of freedom: the 99.9 % quantile is 46.8.
        assert!(chi2 < 46.8, "chi2 {chi2}: {counts:?}");
        assert_eq!(dominant.len(), 1024, "the even table's rounds of the dominant bin");
    }

    #[test]
    fn without_even_sampling_the_dominant_bin_dominates_and_sdf_weights_apply() {
        let cfg = SamplingConfig { queries_per_iter: 1000, even_sampling: false, ..Default::default() };
        let t = skewed_tuple();
        let mut src = TupleRows::new(&t).unwrap();
        let (q, class) = draw_queries(&mut src, &cfg, &mut stream_rng(2, 0, 0)).unwrap();
        let h = bin_histogram(&q);
        assert!(h[&0] > 600, "{h:?}");
        // sdf 0 has weight 1.05, sdf 0.05 (5 τ) ≈ 0.057, the bust's −0.2 ≈ 0.05: near-surface
        // queries dominate.
        let near = q.sdf.iter().filter(|&&d| d == 0.0).count();
        assert!(near as f64 > 0.8 * q.len() as f64, "{near}");
        // The class follows the bin.
        for (o, c) in q.orientation.iter().zip(&class) {
            assert_eq!(*c == 0, o[0] == 64.0);
        }
        // Mixed: half even, half importance.
        let mixed = SamplingConfig { queries_per_iter: 1000, ..Default::default() };
        let (q, _) = draw_queries(&mut src, &mixed, &mut stream_rng(3, 0, 0)).unwrap();
        assert!(bin_histogram(&q)[&5] >= 50);
    }

    /// Windows of the layout are uniform samples: over many draws every row of the cloud is
    /// drawn about equally often (chi-square over ten equal parts of the cloud, which the
    /// layout's shuffle spreads over the whole file), and so is every part of a bin.
    #[test]
    fn windows_are_uniform_samples_chi_square() {
        // Uniform rows carry their x in [0, 1): ten slabs of the box, 3 000 rows each.
        let mut rows: Vec<[f32; 7]> =
            (0..30_000).map(|i| [(i as f32 + 0.5) / 30_000.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]).collect();
        rows.extend((0..10_000).map(|i| [(i as f32 + 0.5) / 10_000.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
        let mut t = skewed_tuple();
        t.uniform = hairtool_dataset::layout::arrange_uniform(&rows, 30_000, 0, 11);
        let cfg =
            SamplingConfig { uniform_points: 500, salient_points: 10, queries_per_iter: 10, ..Default::default() };
        let mut src = TupleRows::new(&t).unwrap();
        let mut slabs = [0f64; 10];
        let mut bust = 0usize;
        let draws = 400;
        for k in 0..draws {
            let d = draw(&mut src, &cfg, 4, &mut stream_rng(7, k, 0)).unwrap();
            for r in &d.uniform {
                if r[6] == 1.0 {
                    slabs[(r[0] * 10.0) as usize] += 1.0;
                } else {
                    bust += 1;
                }
            }
        }
        let n: f64 = slabs.iter().sum();
        let chi2: f64 = slabs.iter().map(|&o| (o - n / 10.0).powi(2) / (n / 10.0)).sum();
        // Rows within a window are correlated only through the shuffle; 9 degrees of freedom:
        // the 99.9 % quantile is 27.9.
        assert!(chi2 < 27.9, "chi2 {chi2}, slabs {slabs:?}");
        // The bust's share is kept (1/4 of the cloud).
        let share = bust as f64 / (draws * 500) as f64;
        assert!((share - 0.25).abs() < 0.01, "{share}");
        // The contiguous (unshuffled) cloud would fail the same test.
        let mut plain = t.clone();
        plain.uniform = rows[..30_000].to_vec();
        let mut src = TupleRows::new(&plain).unwrap();
        let mut slabs = [0f64; 10];
        for k in 0..20 {
            let d = draw(&mut src, &cfg, 4, &mut stream_rng(7, k, 0)).unwrap();
            for r in &d.uniform {
                slabs[(r[0] * 10.0) as usize] += 1.0;
            }
        }
        let n: f64 = slabs.iter().sum();
        let chi2: f64 = slabs.iter().map(|&o| (o - n / 10.0).powi(2) / (n / 10.0)).sum();
        assert!(chi2 > 100.0, "{chi2}");
    }

    #[test]
    fn draws_are_deterministic_and_sized() {
        let cfg =
            SamplingConfig { uniform_points: 64, salient_points: 200, queries_per_iter: 77, ..Default::default() };
        let t = skewed_tuple();
        let mut src = TupleRows::new(&t).unwrap();
        let a = draw(&mut src, &cfg, 16, &mut stream_rng(5, 3, 1)).unwrap();
        let b = draw(&mut src, &cfg, 16, &mut stream_rng(5, 3, 1)).unwrap();
        assert_eq!(a, b);
        assert_ne!(a, draw(&mut src, &cfg, 16, &mut stream_rng(5, 4, 1)).unwrap());
        assert_eq!((a.uniform.len(), a.salient.len(), a.queries.len(), a.class.len()), (64, 200, 77, 77));
        assert_eq!((a.uniform_tokens.len(), a.salient_tokens.len()), (16, 16));
        let mut distinct = a.uniform.iter().map(|r| r[0] as i64).collect::<Vec<_>>();
        distinct.sort_unstable();
        distinct.dedup();
        assert_eq!(distinct.len(), 64, "without replacement when the cloud is large enough");
        // The salient cloud (100 rows) is smaller than the draw: all of it, then repeats.
        let mut s = a.salient.iter().map(|r| r[1] as i64).collect::<Vec<_>>();
        s.sort_unstable();
        s.dedup();
        assert_eq!(s.len(), 100);
    }

    #[test]
    fn evaluation_samples_take_hair_only() {
        let t = skewed_tuple();
        let mut src = TupleRows::new(&t).unwrap();
        let all = hair_queries(&mut src, 0, &mut stream_rng(0, 0, 0)).unwrap();
        assert_eq!(all.len(), 2000);
        let some = hair_queries(&mut src, 500, &mut stream_rng(0, 0, 0)).unwrap();
        assert_eq!(some.len(), 500);
        assert!(some.orientation.iter().all(|o| o[0] < 64.0));
        // In proportion to the bins: 90 % of the hair queries are in bin 0; a window of the
        // layout is within 1 + bins · share of its share (the layout's tests).
        let in_bin0 = bin_histogram(&some)[&0] as f64;
        assert!((in_bin0 - 450.0).abs() <= 1.0 + 10.0 * 0.9, "{in_bin0}");
        let rows = uniform_hair_rows(&mut src, 50, &mut stream_rng(0, 0, 0)).unwrap();
        assert_eq!(rows.len(), 50);
        assert_eq!(uniform_hair_rows(&mut src, 0, &mut stream_rng(0, 0, 0)).unwrap().len(), 300);
    }

    #[test]
    fn apportion_is_proportional_and_bounded() {
        assert_eq!(apportion(10, &[5, 5]), vec![5, 5]);
        assert_eq!(apportion(3, &[1, 1, 1, 1]), vec![1, 1, 1, 0]);
        assert_eq!(apportion(100, &[2, 3]), vec![2, 3], "never more than a size");
        assert_eq!(apportion(7, &[0, 70, 0]), vec![0, 7, 0]);
        assert_eq!(apportion(7, &[0, 0]), vec![0, 0]);
    }

    #[test]
    fn epoch_orders_are_permutations_and_normals_look_normal() {
        let o = epoch_order(1, 2, 50);
        let mut s = o.clone();
        s.sort_unstable();
        assert_eq!(s, (0..50).collect::<Vec<_>>());
        let z = standard_normal(20_000, &mut stream_rng(0, 0, 0));
        let mean = z.iter().sum::<f32>() / z.len() as f32;
        let var = z.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / z.len() as f32;
        assert!(mean.abs() < 0.03 && (var - 1.0).abs() < 0.05, "{mean} {var}");
        // The tails too: P(|z| > 2) = 0.0455, within 4 standard errors.
        let tail = z.iter().filter(|v| v.abs() > 2.0).count() as f64 / z.len() as f64;
        assert!((tail - 0.0455).abs() < 4.0 * (0.0455f64 * 0.9545 / 20_000.0).sqrt(), "{tail}");
    }

    #[test]
    fn bad_tuples_are_errors_not_panics() {
        let mut t = skewed_tuple();
        t.salient.clear();
        let r = draw(&mut TupleRows::new(&t).unwrap(), &SamplingConfig::default(), 8, &mut stream_rng(0, 0, 0));
        assert!(matches!(r, Err(DoaeError::Data { .. })));
        let mut t = skewed_tuple();
        t.queries.sdf.iter_mut().for_each(|d| *d = f32::NAN);
        let cfg = SamplingConfig { even_sampling: false, ..Default::default() };
        let r = draw_queries(&mut TupleRows::new(&t).unwrap(), &cfg, &mut stream_rng(0, 0, 0));
        assert!(matches!(r, Err(DoaeError::Data { .. })));
    }
}
