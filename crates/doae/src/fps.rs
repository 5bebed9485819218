//! Farthest point sampling (FPS) of the encoder tokens, on the CPU.
//!
//! The classic greedy O(N·K) algorithm: keep for every point its squared distance to the
//! nearest selected point, and repeatedly select the point where it is largest (the lowest
//! index among equals, so the result is deterministic and matches the brute-force oracle in
//! the tests). Large clouds split the per-step update over rayon chunks; the reduction keeps
//! the lowest index, so the result does not depend on the number of threads.

use multiversion::multiversion;
use rayon::prelude::*;

/// Above this many points one FPS step runs in parallel chunks.
const PARALLEL_FROM: usize = 1 << 16;
const CHUNK: usize = 1 << 14;

/// Indices of `k` points picked by FPS, the first being `start`.
///
/// When the cloud has fewer than `k` points, every point is taken once and the list is
/// filled up by cycling through the FPS order again, so the model always sees `k` tokens.
/// An empty cloud gives an empty list.
pub fn farthest_point_sampling(points: &[[f32; 3]], k: usize, start: usize) -> Vec<usize> {
    let n = points.len();
    if n == 0 || k == 0 {
        return Vec::new();
    }
    let take = k.min(n);
    // Structure of arrays: the distance update vectorises.
    let xs: Vec<f32> = points.iter().map(|p| p[0]).collect();
    let ys: Vec<f32> = points.iter().map(|p| p[1]).collect();
    let zs: Vec<f32> = points.iter().map(|p| p[2]).collect();
    let mut nearest = vec![f32::INFINITY; n];
    let mut selected = Vec::with_capacity(k);
    let mut current = start % n;
    for _ in 0..take {
        selected.push(current);
        let c = [xs[current], ys[current], zs[current]];
        let (best, _) = if n >= PARALLEL_FROM {
            nearest
                .par_chunks_mut(CHUNK)
                .enumerate()
                .map(|(ci, chunk)| {
                    let off = ci * CHUNK;
                    update_chunk(
                        chunk,
                        &xs[off..off + chunk.len()],
                        &ys[off..off + chunk.len()],
                        &zs[off..off + chunk.len()],
                        c,
                        off,
                    )
                })
                .reduce(|| (usize::MAX, f32::NEG_INFINITY), pick)
        } else {
            update_chunk(&mut nearest, &xs, &ys, &zs, c, 0)
        };
        current = best;
    }
    let mut i = 0;
    while selected.len() < k {
        selected.push(selected[i]);
        i += 1;
    }
    selected
}

/// FPS on the positions of `[x, o, c]` rows.
pub fn farthest_point_sampling_rows(rows: &[[f32; 7]], k: usize, start: usize) -> Vec<usize> {
    let points: Vec<[f32; 3]> = rows.iter().map(|r| [r[0], r[1], r[2]]).collect();
    farthest_point_sampling(&points, k, start)
}

/// Lanes of the fused update: 16 f32 fill an AVX-512 register, two AVX2 ones.
const LANES: usize = 16;

/// Lowers `nearest` by the distance to `c` and returns (index, value) of the largest entry,
/// the lowest index among equals. One pass: each lane keeps its largest value and the first
/// index reaching it (a strict `>`), and the lanes are merged by value, then index. A scalar
/// argmax after the update took two thirds of a training draw's CPU (the loader's profile);
/// this form vectorises.
#[multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
fn update_chunk(nearest: &mut [f32], xs: &[f32], ys: &[f32], zs: &[f32], c: [f32; 3], offset: usize) -> (usize, f32) {
    let n = nearest.len();
    let (xs, ys, zs) = (&xs[..n], &ys[..n], &zs[..n]);
    let mut best_v = [f32::NEG_INFINITY; LANES];
    let mut best_i = [0u32; LANES];
    let full = n / LANES * LANES;
    for base in (0..full).step_by(LANES) {
        let near = &mut nearest[base..base + LANES];
        let (x, y, z) = (&xs[base..base + LANES], &ys[base..base + LANES], &zs[base..base + LANES]);
        for l in 0..LANES {
            let (dx, dy, dz) = (x[l] - c[0], y[l] - c[1], z[l] - c[2]);
            let d = dx * dx + dy * dy + dz * dz;
            let v = if d < near[l] { d } else { near[l] };
            near[l] = v;
            let gt = v > best_v[l];
            best_v[l] = if gt { v } else { best_v[l] };
            best_i[l] = if gt { (base + l) as u32 } else { best_i[l] };
        }
    }
    let mut best = (usize::MAX, f32::NEG_INFINITY);
    for l in 0..LANES {
        if best_v[l] > f32::NEG_INFINITY {
            best = pick(best, (offset + best_i[l] as usize, best_v[l]));
        }
    }
    for i in full..n {
        let (dx, dy, dz) = (xs[i] - c[0], ys[i] - c[1], zs[i] - c[2]);
        let d = dx * dx + dy * dy + dz * dz;
        if d < nearest[i] {
            nearest[i] = d;
        }
        best = pick(best, (offset + i, nearest[i]));
    }
    best
}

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
