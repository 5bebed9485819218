//! The sampling layout of a tuple (schema 4): every cloud stored so that a draw is a few
//! contiguous windows, each a uniform random sample of what it stands for.
//!
//! - `/uniform`: hair and bust rows mixed, in random order; at most `max_rows` of them (a
//!   seeded random subset that keeps the hair and bust rows in their proportion);
//! - `/salient`: random order;
//! - `/query/*`: the hair queries first, then the bust's. Each bin's rows are in a seeded
//!   random order, and the hair bins are interleaved by each row's place in its bin,
//!   `(rank + ½) / size` (ties by bin): any window of the hair rows holds every bin in
//!   proportion to its size (within a row or two), a uniform sample of the hair queries
//!   stratified by bin.
//!   `/query/bin_counts [B + 1] u64` holds every bin's count (the bust's last); in memory,
//!   [`Queries::bin_offsets`] holds their running sums, so the hair rows are
//!   `0..offsets[B]`. What a draw reads of a query — position, orientation, signed distance —
//!   is one row of `/query/rows` (`[x, y, z, ox, oy, oz, sdf]`); `/query/points`,
//!   `/query/orientation` and `/query/sdf` are virtual datasets over its columns.
//! - `/query/even [R · H, 7]`: the even table, `R` rounds of `H` rows, row `j` of round `r`
//!   being row `r mod size` (in the bin's random order) of the `j`-th non-empty hair bin.
//!   Even sampling's equal share of every bin is then one window of rounds, instead of one
//!   read per bin: layout 3 grouped the queries by bin and read 65 windows per draw, and on a
//!   cold disk (or a network file system) the number of reads, not their bytes, bound the
//!   loader. The cost is a copy of `R` rows per bin (1.8 MB at the default 1 024 rounds and
//!   64 bins); a bin larger than `R` lends only `R` of its rows to the even part (its share of
//!   the importance part draws from all of them).
//!
//! Training reads windows of these rows instead of whole tuples ([`crate::window`]). The
//! random orders come from a splitmix64 stream (stable across platforms and crate versions),
//! seeded per hairstyle and per array, so the same seed gives the same bytes.

use rayon::slice::ParallelSliceMut;

use crate::tuple::{Queries, Tuple};

/// The layout version written by this crate (root attribute `schema_version`).
pub const SCHEMA_VERSION: u32 = 4;

/// Rounds of the even table by default (`even_rounds` of the synth config): 1 024 rows of
/// every hair bin, 1.8 MB with 64 bins.
pub const DEFAULT_EVEN_ROUNDS: usize = 1024;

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
    uniform_picks(rows.len(), hair, max_rows, seed).iter().map(|&i| rows[i as usize]).collect()
}

/// The rows [`arrange_uniform`] stores of a cloud of `rows` rows (the first `hair` of them
/// hair), in their stored order: synth makes only these rows of the 3 M hair cells of a
/// DiffLocks-size hairstyle.
pub fn uniform_picks(rows: usize, hair: usize, max_rows: usize, seed: u64) -> Vec<u32> {
    let hair = hair.min(rows);
    let (k_hair, k_bust) = kept_rows(hair, rows - hair, max_rows);
    let mut rng = SplitMix::new(seed, UNIFORM_STREAM);
    let mut ids = pick(0..hair as u32, k_hair, &mut rng);
    ids.extend(pick(hair as u32..rows as u32, k_bust, &mut rng));
    shuffle(&mut ids, &mut rng);
    ids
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
    /// Puts the queries into the layout (see the module docs) with the default
    /// [`DEFAULT_EVEN_ROUNDS`] rounds of the even table.
    pub fn arrange(&mut self, bust_bin: usize, seed: u64) -> Result<(), LayoutError> {
        self.arrange_with(bust_bin, seed, DEFAULT_EVEN_ROUNDS)
    }

    /// Puts the queries into the layout: the hair queries (bins `0..bust_bin`, `bust_bin` being
    /// the number of orientation bins) interleaved by bin in proportion to the bins' sizes, then
    /// the bust's (bin `bust_bin`), each bin in a seeded random order; [`Queries::bin_offsets`]
    /// set to the running bin counts, and [`Queries::even`] to `even_rounds` rounds of one row
    /// of every non-empty hair bin (at most as many rounds as the largest hair bin has rows).
    /// Every hair query (class 1) must have a bin below `bust_bin` and every bust query the bin
    /// `bust_bin`: the bin then tells the class.
    pub fn arrange_with(&mut self, bust_bin: usize, seed: u64, even_rounds: usize) -> Result<(), LayoutError> {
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
        // At most `n` in all: no overflow.
        let offsets = running_counts(&counts).unwrap_or_default();
        // Random order, then a counting sort by bin (stable: random within a bin). `by_bin`
        // holds bin b's rows at `offsets[b]..offsets[b + 1]`, their rank in the bin after that.
        let mut order: Vec<u32> = (0..n as u32).collect();
        shuffle(&mut order, &mut SplitMix::new(seed, QUERY_STREAM));
        let mut next: Vec<u64> = offsets[..=bust_bin].to_vec();
        let mut by_bin = vec![0u32; n];
        for &i in &order {
            let b = self.bin[i as usize] as usize;
            by_bin[next[b] as usize] = i;
            next[b] += 1;
        }
        // The hair rows by their place (rank + 1/2) / size in their bin, ties by bin: any
        // window of them holds every bin in proportion to its size (within a row or two).
        let hair = offsets[bust_bin] as usize;
        let mut keyed: Vec<(u32, u16, u32)> = Vec::with_capacity(hair); // (rank, bin, row)
        for b in 0..bust_bin {
            for (rank, &row) in by_bin[offsets[b] as usize..offsets[b + 1] as usize].iter().enumerate() {
                keyed.push((rank as u32, b as u16, row));
            }
        }
        // In parallel (at the end of a tuple, when nothing else runs): (rank, bin) is unique,
        // so the order is total and any sort gives it.
        keyed.par_sort_unstable_by(|a, b| {
            // (2 rank + 1) / size, compared exactly by cross-multiplying.
            let (sa, sb) = (counts[a.1 as usize] as u128, counts[b.1 as usize] as u128);
            ((2 * a.0 as u128 + 1) * sb).cmp(&((2 * b.0 as u128 + 1) * sa)).then(a.1.cmp(&b.1))
        });
        let mut sorted: Vec<u32> = keyed.iter().map(|k| k.2).collect();
        sorted.extend_from_slice(&by_bin[hair..]);
        // The even table: round r holds row (r mod size) of every non-empty hair bin.
        let largest = counts[..bust_bin].iter().copied().max().unwrap_or(0) as usize;
        let rounds = even_rounds.min(largest);
        let filled: Vec<usize> = (0..bust_bin).filter(|&b| counts[b] > 0).collect();
        let mut even = Vec::with_capacity(rounds * filled.len());
        for r in 0..rounds {
            for &b in &filled {
                let i = by_bin[offsets[b] as usize + r % counts[b] as usize] as usize;
                let (p, o) = (self.points[i], self.orientation[i]);
                even.push([p[0], p[1], p[2], o[0], o[1], o[2], self.sdf[i]]);
            }
        }
        let take = |i: &u32| *i as usize;
        self.points = sorted.iter().map(|i| self.points[take(i)]).collect();
        self.sdf = sorted.iter().map(|i| self.sdf[take(i)]).collect();
        self.orientation = sorted.iter().map(|i| self.orientation[take(i)]).collect();
        self.class = sorted.iter().map(|i| self.class[take(i)]).collect();
        self.bin = sorted.iter().map(|i| self.bin[take(i)]).collect();
        self.bin_offsets = offsets;
        self.even = even;
        Ok(())
    }

    /// Whether the queries are in the layout: arrays of one length, `bin_offsets` running
    /// counts from 0 to the row count, the hair rows first and the bust's after them, every bin
    /// holding its count, and an even table of whole rounds of the non-empty hair bins.
    pub fn is_arranged(&self) -> bool {
        let o = &self.bin_offsets;
        let n = self.len();
        if [self.sdf.len(), self.orientation.len(), self.class.len(), self.bin.len()].iter().any(|&l| l != n) {
            return false;
        }
        if o.len() < 2 || o[0] != 0 || o[o.len() - 1] != n as u64 || o.windows(2).any(|w| w[0] > w[1]) {
            return false;
        }
        let bust = o.len() - 2;
        let hair = o[bust] as usize;
        let mut counts = vec![0u64; bust + 1];
        for (k, &b) in self.bin.iter().enumerate() {
            if b as usize > bust || (k < hair) != ((b as usize) < bust) {
                return false;
            }
            counts[b as usize] += 1;
        }
        if (0..=bust).any(|b| counts[b] != o[b + 1] - o[b]) {
            return false;
        }
        let filled = self.filled_hair_bins();
        if filled.is_empty() {
            self.even.is_empty()
        } else {
            !self.even.is_empty() && self.even.len().is_multiple_of(filled.len())
        }
    }

    /// The bust bin (= the number of hair orientation bins) of arranged queries.
    pub fn bust_bin(&self) -> usize {
        self.bin_offsets.len().saturating_sub(2)
    }

    /// The hair bins with queries, ascending: the rows of an even round, in order.
    pub fn filled_hair_bins(&self) -> Vec<u16> {
        filled_hair_bins(&self.bin_offsets)
    }
}

/// The running sums of the bin counts `counts` (`/query/bin_counts`): `[0, c0, c0 + c1, …]`,
/// what [`Queries::bin_offsets`] holds; `None` when they overflow (a lying file).
pub fn running_counts(counts: &[u64]) -> Option<Vec<u64>> {
    let mut offsets = Vec::with_capacity(counts.len() + 1);
    offsets.push(0u64);
    for &c in counts {
        offsets.push(offsets[offsets.len() - 1].checked_add(c)?);
    }
    Some(offsets)
}

/// The bin counts of the running sums `offsets` (the inverse of [`running_counts`]).
pub fn bin_counts(offsets: &[u64]) -> Vec<u64> {
    offsets.windows(2).map(|w| w[1] - w[0]).collect()
}

/// The hair bins with queries of the running counts `offsets` (the last bin is the bust's),
/// ascending: the bins of the rows of a round of the even table.
pub fn filled_hair_bins(offsets: &[u64]) -> Vec<u16> {
    let bust = offsets.len().saturating_sub(2);
    (0..bust).filter(|&b| offsets[b + 1] > offsets[b]).map(|b| b as u16).collect()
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
    fn arranged_queries_are_a_permutation_hair_first() {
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
        // Hair rows first, the bust's after; counts per bin.
        let hair = a.bin_offsets[12] as usize;
        assert!(a.bin[..hair].iter().all(|&b| b < 12) && a.bin[hair..].iter().all(|&b| b == 12));
        for b in 0..=12u16 {
            let n = a.bin.iter().filter(|&&x| x == b).count() as u64;
            assert_eq!(n, a.bin_offsets[b as usize + 1] - a.bin_offsets[b as usize]);
        }
        // Within a bin the order is shuffled, not the input's.
        let b0: Vec<f32> = (0..a.len()).filter(|&k| a.bin[k] == 0).map(|k| a.points[k][0]).collect();
        assert!(b0.windows(2).any(|w| w[0] > w[1]));
        // Same seed, same order; another seed, another.
        let mut again = q.clone();
        again.arrange(12, 3).unwrap();
        assert_eq!(again, a);
        let mut other = q.clone();
        other.arrange(12, 4).unwrap();
        assert_ne!(other.points, a.points);
        // A bin out of place is not the layout.
        let mut moved = a.clone();
        moved.bin.swap(0, hair);
        assert!(!moved.is_arranged());
    }

    /// Any window of the hair rows, wrapped round their end, holds every hair bin in
    /// proportion to its size (within two rows here): bins of very different sizes, every start.
    #[test]
    fn a_window_of_hair_rows_holds_every_bin_in_proportion() {
        let mut q = Queries::default();
        let sizes = [3000usize, 40, 1, 700, 0, 259];
        for (b, &n) in sizes.iter().enumerate() {
            for i in 0..n {
                q.points.push([i as f32, 0.0, 0.0]);
                q.sdf.push(0.0);
                q.orientation.push([0.0, 0.0, 1.0]);
                q.class.push(1);
                q.bin.push(b as u16);
            }
        }
        for i in 0..100 {
            q.points.push([i as f32, 1.0, 0.0]);
            q.sdf.push(-1.0);
            q.orientation.push([0.0; 3]);
            q.class.push(0);
            q.bin.push(sizes.len() as u16);
        }
        q.arrange(sizes.len(), 5).unwrap();
        let hair: usize = sizes.iter().sum();
        let mut worst = 0.0f64;
        for len in [1usize, 17, 400, 1999] {
            for start in (0..hair).step_by(37) {
                let mut count = [0usize; 6];
                for k in 0..len {
                    count[q.bin[(start + k) % hair] as usize] += 1;
                }
                for (b, &n) in sizes.iter().enumerate() {
                    // Each bin is within one row of its share of the window's key interval,
                    // whose length is then within `bins / hair` of `len / hair`.
                    let want = len as f64 * n as f64 / hair as f64;
                    let bound = 1.0 + sizes.len() as f64 * n as f64 / hair as f64;
                    assert!((count[b] as f64 - want).abs() < bound, "bin {b}: {} of {want}", count[b]);
                    worst = worst.max((count[b] as f64 - want).abs());
                }
            }
        }
        assert!(worst < 2.0, "{worst}");
        // Grouped by bin (layout 3's order), a window is one bin.
        let mut grouped = q.bin[..hair].to_vec();
        grouped.sort_unstable();
        assert!(grouped[..400].iter().all(|&b| b == 0));
    }

    /// The even table: round `r` holds row `r mod size` of every non-empty hair bin, in bin
    /// order; rounds capped at the largest bin; every row is one of its bin's queries.
    #[test]
    fn the_even_table_cycles_every_hair_bin() {
        let mut rng = SplitMix::new(3, 0);
        let mut q = queries(3000, 6, &mut rng);
        // Empty one hair bin.
        for (b, o) in q.bin.iter_mut().zip(q.orientation.iter_mut()) {
            if *b == 2 {
                *b = 3;
                o[1] = 3.0;
            }
        }
        let mut a = q.clone();
        a.arrange_with(6, 1, 100).unwrap();
        let filled = a.filled_hair_bins();
        assert_eq!(filled, vec![0, 1, 3, 4, 5]);
        assert_eq!(a.even.len(), 100 * filled.len());
        for (k, row) in a.even.iter().enumerate() {
            let b = filled[k % filled.len()];
            // orientation[1] carries the bin, points[0] the original index.
            assert_eq!(row[4], b as f32);
            let i = row[0] as usize;
            assert_eq!((q.bin[i], q.sdf[i]), (b, row[6]));
        }
        // A bin's rows in the table are distinct until the bin is exhausted, then repeat.
        let col: Vec<f32> = (0..100).map(|r| a.even[r * filled.len()][0]).collect();
        let n0 = (a.bin_offsets[1] - a.bin_offsets[0]) as usize;
        let mut first: Vec<f32> = col[..n0.min(100)].to_vec();
        first.sort_by(f32::total_cmp);
        first.dedup();
        assert_eq!(first.len(), n0.min(100));
        // At most as many rounds as the largest hair bin has rows.
        let mut small = queries(50, 6, &mut rng);
        small.arrange_with(6, 1, 1000).unwrap();
        let largest = (0..6).map(|b| small.bin_offsets[b + 1] - small.bin_offsets[b]).max().unwrap() as usize;
        assert_eq!(small.even.len(), largest * small.filled_hair_bins().len());
        // No hair at all: no table.
        let mut bald = Queries::default();
        bald.points.push([0.0; 3]);
        bald.sdf.push(1.0);
        bald.orientation.push([0.0; 3]);
        bald.class.push(0);
        bald.bin.push(6);
        bald.arrange(6, 0).unwrap();
        assert!(bald.even.is_empty() && bald.is_arranged());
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
