//! Farthest point sampling (FPS) of the encoder tokens, on the CPU.
//!
//! The classic greedy O(N·K) algorithm: keep for every point its squared distance to the
//! nearest selected point, and repeatedly select the point where it is largest (the lowest
//! index among equals, so the result is deterministic and matches the brute-force oracle in
//! the tests). Large clouds split the per-step update over rayon chunks; the reduction keeps
//! the lowest index, so the result does not depend on the number of threads.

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

/// Lowers `nearest` by the distance to `c` and returns (index, value) of the largest entry,
/// the lowest index among equals.
fn update_chunk(nearest: &mut [f32], xs: &[f32], ys: &[f32], zs: &[f32], c: [f32; 3], offset: usize) -> (usize, f32) {
    for i in 0..nearest.len() {
        let dx = xs[i] - c[0];
        let dy = ys[i] - c[1];
        let dz = zs[i] - c[2];
        let d = dx * dx + dy * dy + dz * dz;
        if d < nearest[i] {
            nearest[i] = d;
        }
    }
    let mut best = (usize::MAX, f32::NEG_INFINITY);
    for (i, &d) in nearest.iter().enumerate() {
        if d > best.1 {
            best = (offset + i, d);
        }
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
