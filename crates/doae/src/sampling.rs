//! What one iteration draws from one hairstyle: encoder points, FPS tokens and supervision
//! queries with **even sampling** over the orientation bins.
//!
//! Per hairstyle and iteration:
//!
//! - **Encoder points**: `uniform_points` rows of `P_uniform` and `salient_points` rows of
//!   `P_salient`, uniformly at random without replacement (with replacement when the cloud is
//!   smaller). FPS then picks `tokens` of each drawn subset (FPS over the full 2 M-point cloud
//!   would cost O(N·K) per iteration; 3DShape2VecSet and Dora do the same), starting from a
//!   random drawn point (`random_fps_start`).
//! - **Queries**, `queries_per_iter` of the tuple's stored queries, with replacement:
//!   - *even part* (`even_fraction` of them, when `even_sampling` is on): spread evenly over
//!     the non-empty hair orientation bins (queries of class 1; the bust's extra bin
//!     `direction_bins` is not a hair bin), the same count from every bin (the remainder goes
//!     to bins chosen at random), uniformly within a bin. Rare directions (curls, the
//!     non-vertical parts of a strand) are then seen as often as the dominant downward one;
//!   - *importance part* (the rest; all queries when `even_sampling` is off — the paper's
//!     ablation): drawn with weight `exp(−|sdf|/sdf_tau_m) + importance_floor`, so queries
//!     near the surface dominate and the far field keeps a share.
//!
//! Every draw is a deterministic function of its RNG, which the trainer seeds from
//! `(seed, iteration, batch slot)`: a resumed run draws exactly what the uninterrupted one did.

use hairtool_dataset::{Queries, Tuple};
use rand::seq::index;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::config::SamplingConfig;
use crate::error::{DoaeError, Result};
use crate::fps::farthest_point_sampling_rows;

/// One hairstyle ready to be drawn from: its clouds and queries, the query indices of every
/// non-empty hair bin and the cumulative importance weights.
#[derive(Debug, Clone)]
pub struct PreparedTuple {
    pub name: String,
    /// Style tags (`curl`: straight / wavy / curly, ...).
    pub tags: serde_json::Value,
    pub uniform: Vec<[f32; 7]>,
    pub salient: Vec<[f32; 7]>,
    pub queries: Queries,
    hair_bins: Vec<Vec<u32>>,
    importance_cdf: Vec<f64>,
}

impl PreparedTuple {
    /// Indexes a tuple for drawing with `sampling`'s importance weights.
    pub fn new(tuple: Tuple, sampling: &SamplingConfig) -> Result<Self> {
        let name = tuple.info.name.clone();
        let q = &tuple.queries;
        let bad = |what: &str| Err(DoaeError::Data { what: format!("hairstyle {name:?}: {what}") });
        if tuple.uniform.is_empty() {
            return bad("the uniform cloud is empty");
        }
        if tuple.salient.is_empty() {
            return bad("the salient cloud is empty (a bald hairstyle cannot be trained on)");
        }
        if q.is_empty() {
            return bad("the tuple has no supervision queries");
        }
        if q.sdf.len() != q.len()
            || q.orientation.len() != q.len()
            || q.class.len() != q.len()
            || q.bin.len() != q.len()
        {
            return bad("the query arrays have different lengths");
        }
        let mut bins: std::collections::BTreeMap<u16, Vec<u32>> = Default::default();
        for (i, (&c, &b)) in q.class.iter().zip(&q.bin).enumerate() {
            if c == 1 {
                bins.entry(b).or_default().push(i as u32);
            }
        }
        let mut acc = 0.0f64;
        let importance_cdf = q
            .sdf
            .iter()
            .map(|&d| {
                let w = if d.is_finite() {
                    (-(d.abs() / sampling.sdf_tau_m)).exp() + sampling.importance_floor
                } else {
                    0.0
                };
                acc += w as f64;
                acc
            })
            .collect();
        if acc.is_nan() || acc <= 0.0 {
            return bad("no query has a positive importance weight (non-finite sdf?)");
        }
        Ok(Self {
            name,
            tags: tuple.info.tags,
            uniform: tuple.uniform,
            salient: tuple.salient,
            queries: tuple.queries,
            hair_bins: bins.into_values().collect(),
            importance_cdf,
        })
    }

    /// Number of non-empty hair orientation bins.
    pub fn hair_bin_count(&self) -> usize {
        self.hair_bins.len()
    }

    /// `curl` tag is "curly" (wavy and straight count as straight, as in the paper's split).
    pub fn is_curly(&self) -> bool {
        curl_is_curly(&self.tags)
    }
}

/// Whether style tags say curly (`tags.curl == "curly"`); "wavy" and "straight" are not.
pub fn curl_is_curly(tags: &serde_json::Value) -> bool {
    tags.get("curl").and_then(|c| c.as_str()).is_some_and(|c| c.eq_ignore_ascii_case("curly"))
}

/// What one hairstyle contributes to one iteration.
#[derive(Debug, Clone, PartialEq)]
pub struct Draw {
    pub uniform: Vec<[f32; 7]>,
    /// Indices into `uniform`.
    pub uniform_tokens: Vec<usize>,
    pub salient: Vec<[f32; 7]>,
    pub salient_tokens: Vec<usize>,
    /// Indices into the tuple's queries.
    pub queries: Vec<u32>,
}

/// `k` indices of `0..n`: distinct when `k ≤ n`, else every index once plus random repeats.
fn draw_indices(n: usize, k: usize, rng: &mut ChaCha8Rng) -> Vec<usize> {
    if k <= n {
        index::sample(rng, n, k).into_vec()
    } else {
        let mut v: Vec<usize> = (0..n).collect();
        v.extend((n..k).map(|_| rng.random_range(0..n)));
        v
    }
}

/// The draw of one hairstyle for one iteration.
pub fn draw(tuple: &PreparedTuple, sampling: &SamplingConfig, tokens: usize, rng: &mut ChaCha8Rng) -> Draw {
    let pick = |cloud: &[[f32; 7]], k: usize, rng: &mut ChaCha8Rng| -> (Vec<[f32; 7]>, Vec<usize>) {
        let rows: Vec<[f32; 7]> = draw_indices(cloud.len(), k, rng).into_iter().map(|i| cloud[i]).collect();
        let start = if sampling.random_fps_start { rng.random_range(0..rows.len()) } else { 0 };
        let toks = farthest_point_sampling_rows(&rows, tokens, start);
        (rows, toks)
    };
    let (uniform, uniform_tokens) = pick(&tuple.uniform, sampling.uniform_points, rng);
    let (salient, salient_tokens) = pick(&tuple.salient, sampling.salient_points, rng);
    let queries = draw_queries(tuple, sampling, rng);
    Draw { uniform, uniform_tokens, salient, salient_tokens, queries }
}

/// The supervision queries of one iteration (see the module docs).
pub fn draw_queries(tuple: &PreparedTuple, sampling: &SamplingConfig, rng: &mut ChaCha8Rng) -> Vec<u32> {
    let total = sampling.queries_per_iter;
    let mut out = Vec::with_capacity(total);
    let bins = &tuple.hair_bins;
    if sampling.even_sampling && !bins.is_empty() {
        let n_even = ((total as f64) * sampling.even_fraction as f64).round() as usize;
        let per_bin = n_even / bins.len();
        let extra = n_even % bins.len();
        let mut counts = vec![per_bin; bins.len()];
        for b in index::sample(rng, bins.len(), extra) {
            counts[b] += 1;
        }
        for (bin, &count) in bins.iter().zip(&counts) {
            out.extend((0..count).map(|_| bin[rng.random_range(0..bin.len())]));
        }
    }
    let cdf = &tuple.importance_cdf;
    let sum = cdf.last().copied().unwrap_or(0.0);
    while out.len() < total {
        let u = rng.random::<f64>() * sum;
        let i = cdf.partition_point(|&c| c <= u).min(cdf.len() - 1);
        out.push(i as u32);
    }
    out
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

/// Standard normal samples (Box–Muller), deterministic in the RNG.
pub fn standard_normal(n: usize, rng: &mut ChaCha8Rng) -> Vec<f32> {
    let mut out = Vec::with_capacity(n + 1);
    while out.len() < n {
        let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1]
        let u2: f64 = rng.random::<f64>();
        let r = (-2.0 * u1.ln()).sqrt();
        let t = std::f64::consts::TAU * u2;
        out.push((r * t.cos()) as f32);
        out.push((r * t.sin()) as f32);
    }
    out.truncate(n);
    out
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
    use hairtool_dataset::{Queries, Tuple, TupleInfo};

    /// 2 000 hair queries, 90 % in bin 0 (the dominant direction), the rest spread over bins
    /// 1..=9, plus 500 bust queries in bin 64.
    fn skewed_tuple() -> Tuple {
        let mut q = Queries::default();
        for i in 0..2000u32 {
            let bin = if i % 10 == 0 { 1 + (i / 10 % 9) as u16 } else { 0 };
            q.points.push([i as f32 * 1e-4, 0.0, 0.0]);
            q.sdf.push(if i % 2 == 0 { 0.0 } else { 0.05 });
            q.orientation.push([0.0, -1.0, 0.0]);
            q.class.push(1);
            q.bin.push(bin);
        }
        for i in 0..500 {
            q.points.push([0.0, i as f32 * 1e-4, 0.0]);
            q.sdf.push(-0.2);
            q.orientation.push([0.0; 3]);
            q.class.push(0);
            q.bin.push(64);
        }
        Tuple {
            info: TupleInfo { name: "skewed".into(), ..Default::default() },
            uniform: (0..300).map(|i| [i as f32, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0]).collect(),
            salient: (0..100).map(|i| [0.0, i as f32, 0.0, 0.0, -1.0, 0.0, 1.0]).collect(),
            queries: q,
            ..Default::default()
        }
    }

    fn bin_histogram(t: &PreparedTuple, idx: &[u32]) -> std::collections::BTreeMap<u16, usize> {
        let mut h = std::collections::BTreeMap::new();
        for &i in idx {
            *h.entry(t.queries.bin[i as usize]).or_insert(0) += 1;
        }
        h
    }

    #[test]
    fn even_sampling_spreads_the_even_share_over_hair_bins() {
        let cfg = SamplingConfig { queries_per_iter: 1000, even_fraction: 1.0, ..Default::default() };
        let t = PreparedTuple::new(skewed_tuple(), &cfg).unwrap();
        assert_eq!(t.hair_bin_count(), 10);
        let idx = draw_queries(&t, &cfg, &mut stream_rng(1, 0, 0));
        assert_eq!(idx.len(), 1000);
        let h = bin_histogram(&t, &idx);
        assert_eq!(h.len(), 10, "{h:?}");
        assert!(h.values().all(|&c| c == 100), "{h:?}");
    }

    #[test]
    fn without_even_sampling_the_dominant_bin_dominates_and_sdf_weights_apply() {
        let cfg = SamplingConfig { queries_per_iter: 4000, even_sampling: false, ..Default::default() };
        let t = PreparedTuple::new(skewed_tuple(), &cfg).unwrap();
        let idx = draw_queries(&t, &cfg, &mut stream_rng(2, 0, 0));
        let h = bin_histogram(&t, &idx);
        assert!(h[&0] > 2500, "{h:?}");
        // sdf 0 has weight 1.05, sdf 0.05 (5 τ) ≈ 0.057: near-surface queries dominate.
        let near = idx.iter().filter(|&&i| t.queries.sdf[i as usize] == 0.0).count();
        assert!(near as f64 > 0.8 * idx.len() as f64, "{near}");
        // Mixed: half even, half importance.
        let mixed = SamplingConfig { queries_per_iter: 1000, ..Default::default() };
        let h = bin_histogram(&t, &draw_queries(&t, &mixed, &mut stream_rng(3, 0, 0)));
        assert!(h[&5] >= 50, "{h:?}");
    }

    #[test]
    fn draws_are_deterministic_and_sized() {
        let cfg =
            SamplingConfig { uniform_points: 64, salient_points: 200, queries_per_iter: 77, ..Default::default() };
        let t = PreparedTuple::new(skewed_tuple(), &cfg).unwrap();
        let a = draw(&t, &cfg, 16, &mut stream_rng(5, 3, 1));
        let b = draw(&t, &cfg, 16, &mut stream_rng(5, 3, 1));
        assert_eq!(a, b);
        assert_ne!(a, draw(&t, &cfg, 16, &mut stream_rng(5, 4, 1)));
        assert_eq!((a.uniform.len(), a.salient.len(), a.queries.len()), (64, 200, 77));
        assert_eq!((a.uniform_tokens.len(), a.salient_tokens.len()), (16, 16));
        let mut distinct = a.uniform.iter().map(|r| r[0] as i64).collect::<Vec<_>>();
        distinct.sort_unstable();
        distinct.dedup();
        assert_eq!(distinct.len(), 64, "without replacement when the cloud is large enough");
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
    }

    #[test]
    fn bad_tuples_are_errors_not_panics() {
        let mut t = skewed_tuple();
        t.salient.clear();
        assert!(matches!(PreparedTuple::new(t, &SamplingConfig::default()), Err(DoaeError::Data { .. })));
    }
}
