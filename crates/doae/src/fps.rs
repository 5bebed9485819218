//! Farthest point sampling (FPS) of the encoder tokens, on the CPU.
//!
//! The greedy algorithm: keep for every point its squared distance to the nearest selected
//! point, and repeatedly select the point where it is largest (the lowest index among
//! equals, so the result is deterministic and matches the brute-force oracle in the tests).
//!
//! The points are kept in blocks of [`BLOCK`] neighbours along a Morton curve, each with its
//! tight bounding box and its largest nearest-distance. A new centre lowers the distances of
//! a block only if the block's box is nearer to it than that largest distance, so after the
//! first few picks most blocks are skipped whole, and the next pick is the largest of the
//! blocks' maxima. The answer is the plain algorithm's, bit for bit: a box is never farther
//! than a point inside it in f32 either (the same `(dx² + dy²) + dz²`, monotone rounding),
//! so a skipped block holds no point that the centre would have lowered. The plain O(N·K)
//! pass over all points took 55 % of the training loader's CPU (4 096 and 2 048 points,
//! 256 tokens each, per draw) on a CPU without AVX-512, where its 16-lane update runs at
//! half width. Large clouds update their blocks in parallel.

use multiversion::multiversion;
use rayon::prelude::*;

/// Above this many points the blocks of one FPS step are updated in parallel.
const PARALLEL_FROM: usize = 1 << 16;
/// Points per block.
const BLOCK: usize = 64;
/// Blocks per parallel task.
const TASK_BLOCKS: usize = 64;

/// Up to [`BLOCK`] points near each other (struct of arrays), their nearest-distances and
/// original indices, with their box and their largest nearest-distance.
#[derive(Clone)]
struct Block {
    x: [f32; BLOCK],
    y: [f32; BLOCK],
    z: [f32; BLOCK],
    near: [f32; BLOCK],
    id: [u32; BLOCK],
    len: usize,
    lo: [f32; 3],
    hi: [f32; 3],
    /// The largest `near` and the lowest id holding it.
    best: (usize, f32),
}

impl Block {
    /// Squared distance from `c` to the box, never above that of a point inside it.
    #[inline]
    fn box_distance2(&self, c: [f32; 3]) -> f32 {
        let gap = |a: usize| {
            let (below, above) = (self.lo[a] - c[a], c[a] - self.hi[a]);
            let m = if below > above { below } else { above };
            if m > 0.0 {
                m
            } else {
                0.0
            }
        };
        let (x, y, z) = (gap(0), gap(1), gap(2));
        x * x + y * y + z * z
    }

    /// Lowers the nearest-distances by the distance to `c` (unless the box shows that none
    /// would change) and returns the block's best.
    #[inline]
    fn update(&mut self, c: [f32; 3]) -> (usize, f32) {
        if self.box_distance2(c) >= self.best.1 {
            return self.best;
        }
        let n = self.len;
        let top = lower(&mut self.near[..n], &self.x[..n], &self.y[..n], &self.z[..n], c);
        // `near` is never NaN (a NaN distance lowers nothing), so some point holds `top`.
        let mut best = (usize::MAX, top);
        for l in 0..n {
            if self.near[l] == top && (self.id[l] as usize) < best.0 {
                best.0 = self.id[l] as usize;
            }
        }
        self.best = best;
        best
    }
}

/// Lowers `near` by the squared distance to `c` and returns its largest value.
#[multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
fn lower(near: &mut [f32], xs: &[f32], ys: &[f32], zs: &[f32], c: [f32; 3]) -> f32 {
    let n = near.len();
    let (xs, ys, zs) = (&xs[..n], &ys[..n], &zs[..n]);
    let mut top = f32::NEG_INFINITY;
    for l in 0..n {
        let (dx, dy, dz) = (xs[l] - c[0], ys[l] - c[1], zs[l] - c[2]);
        let d = dx * dx + dy * dy + dz * dz;
        let v = if d < near[l] { d } else { near[l] };
        near[l] = v;
        top = if v > top { v } else { top };
    }
    top
}

/// The 30-bit Morton code of a point quantised to 10 bits per axis over `lo..hi`.
fn morton(p: [f32; 3], lo: [f32; 3], scale: [f32; 3]) -> u64 {
    let spread = |v: u64| {
        let mut x = v & 0x3ff;
        x = (x | x << 16) & 0x0300_00ff;
        x = (x | x << 8) & 0x0300_f00f;
        x = (x | x << 4) & 0x030c_30c3;
        (x | x << 2) & 0x0924_9249
    };
    let q = |a: usize| ((p[a] - lo[a]) * scale[a]).clamp(0.0, 1023.0) as u64;
    spread(q(0)) | spread(q(1)) << 1 | spread(q(2)) << 2
}

/// The points `point(0..n)` in blocks of neighbours along a Morton curve.
fn blocks(n: usize, point: impl Fn(usize) -> [f32; 3]) -> Vec<Block> {
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for p in (0..n).map(&point).filter(|p| p.iter().all(|v| v.is_finite())) {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let scale: [f32; 3] = std::array::from_fn(|a| if hi[a] > lo[a] { 1023.0 / (hi[a] - lo[a]) } else { 0.0 });
    let mut order: Vec<u64> = (0..n).map(|i| morton(point(i), lo, scale) << 32 | i as u64).collect();
    order.sort_unstable();
    order
        .chunks(BLOCK)
        .map(|c| {
            let mut b = Block {
                x: [0.0; BLOCK],
                y: [0.0; BLOCK],
                z: [0.0; BLOCK],
                near: [f32::INFINITY; BLOCK],
                id: [u32::MAX; BLOCK],
                len: c.len(),
                lo: [f32::INFINITY; 3],
                hi: [f32::NEG_INFINITY; 3],
                best: (usize::MAX, f32::INFINITY),
            };
            for (l, &key) in c.iter().enumerate() {
                let i = key as u32;
                let p = point(i as usize);
                (b.x[l], b.y[l], b.z[l], b.id[l]) = (p[0], p[1], p[2], i);
                b.lo = std::array::from_fn(|a| b.lo[a].min(p[a]));
                b.hi = std::array::from_fn(|a| b.hi[a].max(p[a]));
            }
            b.best.0 = b.id[..b.len].iter().copied().min().unwrap_or(u32::MAX) as usize;
            b
        })
        .collect()
}

/// Indices of `k` points picked by FPS, the first being `start`.
///
/// When the cloud has fewer than `k` points, every point is taken once and the list is
/// filled up by cycling through the FPS order again, so the model always sees `k` tokens.
/// An empty cloud gives an empty list. At most `u32::MAX` points.
pub fn farthest_point_sampling(points: &[[f32; 3]], k: usize, start: usize) -> Vec<usize> {
    fps_over(points.len(), |i| points[i], k, start)
}

/// FPS on the positions of `[x, o, c]` rows.
pub fn farthest_point_sampling_rows(rows: &[[f32; 7]], k: usize, start: usize) -> Vec<usize> {
    fps_over(rows.len(), |i| [rows[i][0], rows[i][1], rows[i][2]], k, start)
}

/// [`farthest_point_sampling`] of the points `point(0..n)`, read where they are.
fn fps_over(n: usize, point: impl Fn(usize) -> [f32; 3], k: usize, start: usize) -> Vec<usize> {
    if n == 0 || k == 0 {
        return Vec::new();
    }
    let take = k.min(n);
    let mut blocks = blocks(n, &point);
    let mut selected = Vec::with_capacity(k);
    let mut current = start % n;
    for _ in 0..take {
        selected.push(current);
        let c = point(current);
        let best = if n >= PARALLEL_FROM {
            blocks
                .par_chunks_mut(TASK_BLOCKS)
                .map(|task| task.iter_mut().map(|b| b.update(c)).fold((usize::MAX, f32::NEG_INFINITY), pick))
                .reduce(|| (usize::MAX, f32::NEG_INFINITY), pick)
        } else {
            blocks.iter_mut().map(|b| b.update(c)).fold((usize::MAX, f32::NEG_INFINITY), pick)
        };
        current = best.0;
    }
    let mut i = 0;
    while selected.len() < k {
        selected.push(selected[i]);
        i += 1;
    }
    selected
}

/// The larger value, the lower index among equals.
fn pick(a: (usize, f32), b: (usize, f32)) -> (usize, f32) {
    if b.1 > a.1 || (b.1 == a.1 && b.0 < a.0) {
        b
    } else {
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The definition, O(N·K²): the next point maximises the distance to its nearest selected
    /// point (lowest index among equals).
    fn brute_force(points: &[[f32; 3]], k: usize, start: usize) -> Vec<usize> {
        let d2 = |a: [f32; 3], b: [f32; 3]| {
            let (x, y, z) = (a[0] - b[0], a[1] - b[1], a[2] - b[2]);
            x * x + y * y + z * z
        };
        let mut sel = vec![start];
        while sel.len() < k.min(points.len()) {
            let mut best = (0, f32::NEG_INFINITY);
            for (i, &p) in points.iter().enumerate() {
                let m = sel.iter().map(|&s| d2(p, points[s])).fold(f32::INFINITY, f32::min);
                if m > best.1 {
                    best = (i, m);
                }
            }
            sel.push(best.0);
        }
        sel
    }

    /// The plain O(N·K) algorithm, every point updated at every step (what the blocks must
    /// reproduce bit for bit).
    fn plain(points: &[[f32; 3]], k: usize, start: usize) -> Vec<usize> {
        let mut near = vec![f32::INFINITY; points.len()];
        let mut sel = vec![start];
        while sel.len() < k.min(points.len()) {
            let c = points[sel[sel.len() - 1]];
            let mut best = (usize::MAX, f32::NEG_INFINITY);
            for (i, p) in points.iter().enumerate() {
                let (dx, dy, dz) = (p[0] - c[0], p[1] - c[1], p[2] - c[2]);
                let d = dx * dx + dy * dy + dz * dz;
                if d < near[i] {
                    near[i] = d;
                }
                best = pick(best, (i, near[i]));
            }
            sel.push(best.0);
        }
        sel
    }

    /// Clouds like a draw's (4 096 uniform rows in a hair volume, 2 048 salient points on a few
    /// strands), clustered ones, duplicated points and a lattice full of ties: the blocks
    /// pick what the plain algorithm picks, token for token.
    #[test]
    fn blocks_match_the_plain_algorithm_on_draw_sized_clouds() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let strands: Vec<[f32; 3]> = (0..2048)
            .map(|i| {
                let (s, t) = ((i / 128) as f32, (i % 128) as f32 / 128.0);
                [0.1 * (s * 0.7).sin() + 0.01 * t, 1.7 - 0.3 * t, 0.1 * (s * 0.7).cos()]
            })
            .collect();
        let clustered: Vec<[f32; 3]> = (0..3000)
            .map(|i| {
                let c = (i % 5) as f32;
                [c + rng.random::<f32>() * 1e-3, c * 0.5, rng.random::<f32>() * 1e-3]
            })
            .collect();
        let mut dup = cloud(1500, 5);
        dup.extend(cloud(1500, 5));
        let lattice: Vec<[f32; 3]> =
            (0..4096).map(|i| [(i % 16) as f32, ((i / 16) % 16) as f32, (i / 256) as f32]).collect();
        for (name, pts, k) in [
            ("uniform", cloud(4096, 8), 256),
            ("salient", strands, 256),
            ("clustered", clustered, 300),
            ("duplicated", dup, 400),
            ("lattice", lattice, 500),
        ] {
            for start in [0, pts.len() / 3, pts.len() - 1] {
                assert_eq!(farthest_point_sampling(&pts, k, start), plain(&pts, k, start), "{name}, start {start}");
            }
        }
    }

    fn cloud(n: usize, seed: u64) -> Vec<[f32; 3]> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n).map(|_| [rng.random::<f32>(), rng.random::<f32>() * 0.5, rng.random::<f32>() * 2.0]).collect()
    }

    #[test]
    fn matches_brute_force_oracle_on_seeded_clouds() {
        for (seed, n, k) in [(1u64, 500usize, 40usize), (2, 1000, 64), (3, 37, 37), (4, 300, 1)] {
            let pts = cloud(n, seed);
            let start = (seed as usize * 7) % n;
            assert_eq!(farthest_point_sampling(&pts, k, start), brute_force(&pts, k, start), "seed {seed}");
        }
    }

    /// Many equal distances (points on a coarse lattice, repeated): the lowest index wins
    /// across the fused update's lanes and its scalar tail alike.
    #[test]
    fn ties_go_to_the_lowest_index_across_lanes() {
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        for n in [17usize, 333, 1000] {
            let pts: Vec<[f32; 3]> =
                (0..n).map(|_| [rng.random_range(0..3) as f32, rng.random_range(0..3) as f32, 0.0]).collect();
            assert_eq!(farthest_point_sampling(&pts, 9, n / 2), brute_force(&pts, 9, n / 2), "n {n}");
        }
    }

    #[test]
    fn parallel_path_matches_brute_force() {
        let pts = cloud(PARALLEL_FROM + 1234, 9);
        let fast = farthest_point_sampling(&pts, 12, 5);
        assert_eq!(fast, brute_force(&pts, 12, 5));
    }

    #[test]
    fn small_clouds_are_cycled_and_empty_gives_nothing() {
        let pts = cloud(5, 3);
        let s = farthest_point_sampling(&pts, 12, 0);
        assert_eq!(s.len(), 12);
        let mut first: Vec<usize> = s[..5].to_vec();
        first.sort_unstable();
        assert_eq!(first, vec![0, 1, 2, 3, 4]);
        assert_eq!(&s[5..10], &s[..5]);
        assert!(farthest_point_sampling(&[], 4, 0).is_empty());
    }

    #[test]
    fn picks_the_corners_of_a_grid_first() {
        // A 5×5×5 grid: after a corner, FPS must take the opposite corner.
        let pts: Vec<[f32; 3]> = (0..125).map(|i| [(i % 5) as f32, ((i / 5) % 5) as f32, (i / 25) as f32]).collect();
        let s = farthest_point_sampling(&pts, 2, 0);
        assert_eq!(s, vec![0, 124]);
    }
}
