//! The sampling layout of a tuple (schema 3): every cloud in a seeded random order, so that
//! any contiguous window of rows is a uniform random sample of it, and the supervision queries
//! grouped by orientation bin, so that even sampling reads one window per bin.
//!
//! - `/uniform`: hair and bust rows mixed, in random order; at most `max_rows` of them (a
//!   seeded random subset that keeps the hair and bust rows in their proportion);
//! - `/salient`: random order;
//! - `/query/*`: sorted by bin (hair bins `0..B` ascending, then the bust bin `B`), random order
//!   within a bin; `/query/bin_offsets [B + 2] u64` holds the first row of every bin and the
//!   row count last, so bin `b` is rows `offsets[b]..offsets[b + 1]`. What a draw reads of a
//!   query — position, orientation, signed distance — is one row of `/query/rows`
//!   (`[x, y, z, ox, oy, oz, sdf]`); `/query/points`, `/query/orientation` and `/query/sdf`
//!   are virtual datasets over its columns. Layout 2 stored the three apart: a draw of 65 bins
//!   was 195 query reads instead of 65, and on a cold disk the reads, not the bytes, bound
//!   the loader.
//!
//! Training reads windows of these rows instead of whole tuples ([`crate::window`]). The
//! random orders come from a splitmix64 stream (stable across platforms and crate versions),
//! seeded per hairstyle and per array, so the same seed gives the same bytes.

use crate::tuple::{Queries, Tuple};

/// The layout version written by this crate (root attribute `schema_version`).
pub const SCHEMA_VERSION: u32 = 3;

/// Streams of the random orders (mixed into the hairstyle's seed).
const UNIFORM_STREAM: u64 = 1;
const SALIENT_STREAM: u64 = 2;
const QUERY_STREAM: u64 = 3;

/// A splitmix64 generator: small, fast and fixed for ever (the file bytes depend on it).
#[derive(Debug, Clone)]
pub struct SplitMix(u64);

impl SplitMix {
    /// The generator of `stream` of `seed`.
    pub fn new(seed: u64, stream: u64) -> Self {
        let mut g = Self(seed ^ stream.wrapping_mul(0xd1b5_4a32_d192_ed03));
        g.next_u64();
        g
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// A value in `0..n` (`n > 0`; multiply-shift, bias below 2⁻³²  for the sizes used here).
    pub fn below(&mut self, n: u64) -> u64 {
        ((self.next_u64() as u128 * n as u128) >> 64) as u64
    }
}

/// Shuffles `v` in place (Fisher–Yates).
fn shuffle<T>(v: &mut [T], rng: &mut SplitMix) {
    for i in (1..v.len()).rev() {
        let j = rng.below(i as u64 + 1) as usize;
        v.swap(i, j);
    }
}

/// `k` distinct indices of `range` in random order (a partial Fisher–Yates).
fn pick(range: std::ops::Range<u32>, k: usize, rng: &mut SplitMix) -> Vec<u32> {
    let mut v: Vec<u32> = range.collect();
    let k = k.min(v.len());
    for i in 0..k {
        let j = i + rng.below((v.len() - i) as u64) as usize;
        v.swap(i, j);
    }
    v.truncate(k);
    v
}

/// How many rows of a cloud of `hair` hair and `bust` bust rows the layout keeps under
/// `max_rows` (0: all): `(hair, bust)`, in the cloud's proportion.
pub fn kept_rows(hair: usize, bust: usize, max_rows: usize) -> (usize, usize) {
    let n = hair + bust;
    if max_rows == 0 || max_rows >= n {
        return (hair, bust);
    }
    let k_hair = ((max_rows as f64) * hair as f64 / n as f64).round() as usize;
    let k_hair = k_hair.min(hair).min(max_rows);
    (k_hair, (max_rows - k_hair).min(bust))
}

/// The uniform cloud of the layout: of `rows` (its first `hair` rows are hair, the rest
/// bust), a seeded random subset of at most `max_rows` (0: all) keeping the proportion of hair
/// and bust rows ([`kept_rows`]), in random order.
pub fn arrange_uniform(rows: &[[f32; 7]], hair: usize, max_rows: usize, seed: u64) -> Vec<[f32; 7]> {
    let hair = hair.min(rows.len());
    let (k_hair, k_bust) = kept_rows(hair, rows.len() - hair, max_rows);
    let mut rng = SplitMix::new(seed, UNIFORM_STREAM);
    let mut ids = pick(0..hair as u32, k_hair, &mut rng);
    ids.extend(pick(hair as u32..rows.len() as u32, k_bust, &mut rng));
    shuffle(&mut ids, &mut rng);
    ids.iter().map(|&i| rows[i as usize]).collect()
}

/// The salient cloud of the layout: `rows` in a seeded random order.
pub fn arrange_salient(rows: &mut [[f32; 7]], seed: u64) {
    shuffle(rows, &mut SplitMix::new(seed, SALIENT_STREAM));
}

/// Why queries cannot be arranged.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LayoutError {
    #[error("query {row} has bin {bin}, past the bust bin {bust_bin}")]
    BinOutOfRange { row: usize, bin: u16, bust_bin: usize },
    #[error("query {row} has class {class} but bin {bin} (hair queries take bins below {bust_bin}, bust queries the bin {bust_bin})")]
    ClassDisagrees { row: usize, class: u8, bin: u16, bust_bin: usize },
    #[error("the query arrays disagree in length: points {points}, sdf/orientation/class/bin {others:?}")]
    Lengths { points: usize, others: [usize; 4] },
}

impl Queries {
    /// Sorts the queries by bin (hair bins `0..bust_bin`, then the bust bin `bust_bin`, the
    /// number of orientation bins), in a seeded random order within a bin, and sets
    /// [`Queries::bin_offsets`]. Every hair query (class 1) must have a bin below `bust_bin`
    /// and every bust query the bin `bust_bin`: the bin then tells the class.
    pub fn arrange(&mut self, bust_bin: usize, seed: u64) -> Result<(), LayoutError> {
        let n = self.len();
        let others = [self.sdf.len(), self.orientation.len(), self.class.len(), self.bin.len()];
        if others.iter().any(|&l| l != n) {
            return Err(LayoutError::Lengths { points: n, others });
        }
        let mut counts = vec![0u64; bust_bin + 1];
        for (row, (&bin, &class)) in self.bin.iter().zip(&self.class).enumerate() {
            let b = bin as usize;
            if b > bust_bin {
                return Err(LayoutError::BinOutOfRange { row, bin, bust_bin });
            }
            if (class == 1) != (b < bust_bin) {
                return Err(LayoutError::ClassDisagrees { row, class, bin, bust_bin });
            }
            counts[b] += 1;
        }
        let mut offsets = Vec::with_capacity(bust_bin + 2);
        let mut at = 0u64;
        for c in &counts {
            offsets.push(at);
            at += c;
        }
        offsets.push(at);
        // Random order, then a counting sort by bin (stable: random within a bin).
        let mut order: Vec<u32> = (0..n as u32).collect();
        shuffle(&mut order, &mut SplitMix::new(seed, QUERY_STREAM));
        let mut next: Vec<u64> = offsets[..=bust_bin].to_vec();
        let mut sorted = vec![0u32; n];
        for &i in &order {
            let b = self.bin[i as usize] as usize;
            sorted[next[b] as usize] = i;
            next[b] += 1;
        }
        let take = |i: &u32| *i as usize;
        self.points = sorted.iter().map(|i| self.points[take(i)]).collect();
        self.sdf = sorted.iter().map(|i| self.sdf[take(i)]).collect();
        self.orientation = sorted.iter().map(|i| self.orientation[take(i)]).collect();
        self.class = sorted.iter().map(|i| self.class[take(i)]).collect();
        self.bin = sorted.iter().map(|i| self.bin[take(i)]).collect();
        self.bin_offsets = offsets;
        Ok(())
    }

    /// Whether the queries are in the layout's order: arrays of one length, `bin_offsets`
    /// present, starting at 0, ending at the row count, and every row in its bin's range.
    pub fn is_arranged(&self) -> bool {
        let o = &self.bin_offsets;
        let n = self.len();
        if [self.sdf.len(), self.orientation.len(), self.class.len(), self.bin.len()].iter().any(|&l| l != n) {
            return false;
        }
        if o.len() < 2 || o[0] != 0 || o[o.len() - 1] != self.len() as u64 || o.windows(2).any(|w| w[0] > w[1]) {
            return false;
        }
        (0..o.len() - 1).all(|b| self.bin[o[b] as usize..o[b + 1] as usize].iter().all(|&x| x as usize == b))
    }

    /// The bust bin (= the number of hair orientation bins) of arranged queries.
    pub fn bust_bin(&self) -> usize {
        self.bin_offsets.len().saturating_sub(2)
    }
}

impl Tuple {
    /// Puts a tuple (uniform rows hair first, then bust; `hair_uniform` of them hair) into the
    /// layout: see the module docs. `bust_bin` is the number of orientation bins.
    pub fn arrange(
        &mut self,
        hair_uniform: usize,
        max_uniform_rows: usize,
        bust_bin: usize,
        seed: u64,
    ) -> Result<(), LayoutError> {
        self.uniform = arrange_uniform(&self.uniform, hair_uniform, max_uniform_rows, seed);
        arrange_salient(&mut self.salient, seed);
        self.queries.arrange(bust_bin, seed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn queries(n: usize, bust_bin: usize, rng: &mut SplitMix) -> Queries {
        let mut q = Queries::default();
        for i in 0..n {
            let bin = rng.below(bust_bin as u64 + 1) as u16;
            q.points.push([i as f32, 0.0, 0.0]);
            q.sdf.push(i as f32 * 0.5);
            q.orientation.push([0.0, bin as f32, 0.0]);
            q.class.push(u8::from((bin as usize) < bust_bin));
            q.bin.push(bin);
        }
        q
    }

    #[test]
    fn arranged_queries_are_a_permutation_grouped_by_bin() {
        let mut rng = SplitMix::new(7, 0);
        let q = queries(5000, 12, &mut rng);
        let mut a = q.clone();
        a.arrange(12, 3).unwrap();
        assert!(a.is_arranged() && !q.is_arranged());
        assert_eq!(a.bust_bin(), 12);
        // The same rows, each row's fields kept together (points[0] is the original index).
        let mut seen = vec![false; q.len()];
        for k in 0..a.len() {
            let i = a.points[k][0] as usize;
            assert!(!seen[i]);
            seen[i] = true;
            assert_eq!((a.sdf[k], a.bin[k], a.class[k]), (q.sdf[i], q.bin[i], q.class[i]));
            assert_eq!(a.orientation[k][1], a.bin[k] as f32);
        }
        // Within a bin the order is shuffled, not the input's.
        let b0 = &a.points[a.bin_offsets[0] as usize..a.bin_offsets[1] as usize];
        assert!(b0.windows(2).any(|w| w[0][0] > w[1][0]));
        // Same seed, same order; another seed, another.
        let mut again = q.clone();
        again.arrange(12, 3).unwrap();
        assert_eq!(again, a);
        let mut other = q.clone();
        other.arrange(12, 4).unwrap();
        assert_ne!(other.points, a.points);
    }

    #[test]
    fn a_class_that_disagrees_with_its_bin_is_refused() {
        let mut rng = SplitMix::new(1, 0);
        let mut q = queries(100, 4, &mut rng);
        let k = q.bin.iter().position(|&b| b < 4).unwrap();
        q.class[k] = 0;
        assert!(matches!(q.clone().arrange(4, 0), Err(LayoutError::ClassDisagrees { .. })));
        q.class[k] = 1;
        q.bin[k] = 9;
        assert!(matches!(q.arrange(4, 0), Err(LayoutError::BinOutOfRange { .. })));
    }

    #[test]
    fn a_capped_uniform_cloud_keeps_the_hair_share_and_is_a_subset() {
        let rows: Vec<[f32; 7]> =
            (0..10_000).map(|i| [i as f32, 0.0, 0.0, 0.0, 0.0, 0.0, f32::from(i < 7000)]).collect();
        let all = arrange_uniform(&rows, 7000, 0, 5);
        assert_eq!(all.len(), 10_000);
        let mut ids: Vec<usize> = all.iter().map(|r| r[0] as usize).collect();
        ids.sort_unstable();
        assert_eq!(ids, (0..10_000).collect::<Vec<_>>());
        let capped = arrange_uniform(&rows, 7000, 1000, 5);
        assert_eq!(capped.len(), 1000);
        assert_eq!(capped.iter().filter(|r| r[6] == 1.0).count(), 700);
        let mut ids: Vec<usize> = capped.iter().map(|r| r[0] as usize).collect();
        ids.sort_unstable();
        ids.dedup();
        assert_eq!(ids.len(), 1000, "distinct rows");
        assert_eq!(kept_rows(3, 1, 0), (3, 1));
        assert_eq!(kept_rows(3, 1, 10), (3, 1));
        assert_eq!(kept_rows(0, 10, 4), (0, 4));
    }
}
