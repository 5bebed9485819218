//! Building blocks of the spatial search structures (the triangle BVH of [`crate::closest`],
//! the synth label tree, the Morton orders of batched queries): Morton (Z-curve) codes and
//! squared box distances computed lane by lane.

use glam::Vec3;
use rayon::prelude::*;

/// Points per parallel task of [`finite_bounds`].
const BOUNDS_CHUNK: usize = 1 << 16;

/// The bounding box `(lo, hi)` of `points`; `None` when there are none or a coordinate is not
/// finite. One pass over the coordinates, four points (twelve lanes) at a time in a loop the
/// compiler vectorises: on the 34.6 M points of a DiffLocks-size hairstyle, one core, 0.03 s,
/// where an `all(is_finite)` pass and a fold of `Vec3::min`/`max` took 0.15 s.
pub fn finite_bounds(points: &[Vec3]) -> Option<(Vec3, Vec3)> {
    /// Per lane: least, greatest and the sum of `v · 0` (NaN once a value is not finite).
    type Lanes = ([f32; 12], [f32; 12], [f32; 12]);
    let part = |chunk: &[Vec3]| -> Lanes {
        let (mut lo, mut hi, mut bad) = ([f32::INFINITY; 12], [f32::NEG_INFINITY; 12], [0f32; 12]);
        let flat: &[f32] = bytemuck::cast_slice(chunk);
        let mut quads = flat.chunks_exact(12);
        for q in &mut quads {
            for l in 0..12 {
                let v = q[l];
                lo[l] = if v < lo[l] { v } else { lo[l] };
                hi[l] = if v > hi[l] { v } else { hi[l] };
                bad[l] += v * 0.0;
            }
        }
        // The last points (fewer than four) start on a point, in lanes 0..3.
        for (l, &v) in quads.remainder().iter().enumerate() {
            let l = l % 3;
            lo[l] = if v < lo[l] { v } else { lo[l] };
            hi[l] = if v > hi[l] { v } else { hi[l] };
            bad[l] += v * 0.0;
        }
        (lo, hi, bad)
    };
    let merge = |a: Lanes, b: Lanes| -> Lanes {
        (
            std::array::from_fn(|l| a.0[l].min(b.0[l])),
            std::array::from_fn(|l| a.1[l].max(b.1[l])),
            std::array::from_fn(|l| a.2[l] + b.2[l]),
        )
    };
    let (lo, hi, bad) = points
        .par_chunks(BOUNDS_CHUNK)
        .map(part)
        .reduce(|| ([f32::INFINITY; 12], [f32::NEG_INFINITY; 12], [0f32; 12]), merge);
    if points.is_empty() || bad.iter().any(|b| *b != 0.0) {
        return None;
    }
    // Lane `l` holds axis `l % 3`.
    let axis = |v: &[f32; 12], a: usize, f: fn(f32, f32) -> f32| (a..12).step_by(3).map(|l| v[l]).fold(v[a], f);
    Some((
        Vec3::from_array(std::array::from_fn(|a| axis(&lo, a, f32::min))),
        Vec3::from_array(std::array::from_fn(|a| axis(&hi, a, f32::max))),
    ))
}

/// Spreads the low 21 bits of `v` to every third bit.
#[inline]
pub fn spread21(v: u64) -> u64 {
    let mut x = v & 0x1f_ffff;
    x = (x | x << 32) & 0x001f_0000_0000_ffff;
    x = (x | x << 16) & 0x001f_0000_ff00_00ff;
    x = (x | x << 8) & 0x100f_00f0_0f00_f00f;
    x = (x | x << 4) & 0x10c3_0c30_c30c_30c3;
    x = (x | x << 2) & 0x1249_2492_4924_9249;
    x
}

/// The Morton code of grid coordinates `g` (the low 21 bits of each; x in the lowest bit).
/// Coordinates below 2¹⁰ give codes below 2³⁰.
#[inline]
pub fn morton3(g: [u64; 3]) -> u64 {
    spread21(g[0]) | spread21(g[1]) << 1 | spread21(g[2]) << 2
}

/// Squared distances from `q` to `N` boxes stored lane by lane (`lo[axis][lane]`), as
/// `(dx² + dy²) + dz²` in f32, 0 inside a box. An empty lane (`lo = +∞`, `hi = −∞`) is at
/// +∞. `q` must be finite (a NaN coordinate counts as inside on that axis). Plain comparisons
/// rather than `f32::max` let the loop compile to packed min/max; the rounding is monotone, so
/// a box is never farther than a point inside it.
#[inline(always)]
#[allow(clippy::needless_range_loop)] // lane loops, kept index-shaped for vectorisation
pub fn box_distance2<const N: usize>(lo: &[[f32; N]; 3], hi: &[[f32; N]; 3], q: [f32; 3]) -> [f32; N] {
    let mut out = [0f32; N];
    for l in 0..N {
        let axis = |a: usize| {
            let (below, above) = (lo[a][l] - q[a], q[a] - hi[a][l]);
            let m = if below > above { below } else { above };
            if m > 0.0 {
                m
            } else {
                0.0
            }
        };
        let (x, y, z) = (axis(0), axis(1), axis(2));
        out[l] = (x * x + y * y) + z * z;
    }
    out
}

/// Asks the CPU to bring `x`'s cache line in (a hint; never faults, changes no result): for
/// searches and passes that read points or rows scattered over a large array, a few ahead.
#[inline(always)]
pub fn prefetch<T>(x: &T) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: `_mm_prefetch` only hints the cache; any address is allowed and nothing is read.
    unsafe {
        std::arch::x86_64::_mm_prefetch(std::ptr::from_ref(x).cast::<i8>(), std::arch::x86_64::_MM_HINT_T0);
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = x;
}

/// Buckets of [`sort_keyed`]: the top 10 key bits.
pub const SORT_BUCKETS: usize = 1 << 10;

/// Sorts `items` ascending, given `bucket(x)` that never decreases as `x` grows (the top bits
/// of a key, a mesh edge's lower vertex; values from `buckets − 1` up share the last bucket):
/// [`sorted_by_buckets`] of the items.
pub fn sort_by_buckets<T: Ord + Copy + Send + Sync + Default>(
    items: &mut Vec<T>,
    buckets: usize,
    bucket: impl Fn(&T) -> usize + Sync,
) {
    let v = &*items;
    *items = sorted_by_buckets(v.len(), |i| v[i], buckets, bucket);
}

/// Items per task of the counting and placing passes of [`sorted_by_buckets`].
const PLACE_CHUNK: usize = 1 << 17;
/// At most this many (chunk, bucket) output slices (16 bytes each) in [`sorted_by_buckets`].
const MAX_SLICES: usize = 1 << 18;

/// The items `item(0..len)` sorted ascending, with `bucket` as in [`sort_by_buckets`]: a
/// counting pass into the buckets, a pass that places each item in its bucket, then every
/// bucket sorted on its own, each pass in parallel. The order of a full sort; 2–3× faster than
/// `par_sort_unstable` on Morton codes, whose top bits spread over the occupied buckets. The
/// items are made twice, never stored unsorted (a caller that computes them needs no buffer of
/// unsorted items: 276 MB for the label index of a DiffLocks-size hairstyle).
///
/// Both passes split the items into the same chunks; the placing pass writes each chunk's
/// items of bucket `d` into the chunk's own slice of that bucket (bucket-major, chunk-minor),
/// so every bucket holds its items in index order before its sort, whatever the schedule.
pub fn sorted_by_buckets<T: Ord + Copy + Send + Sync + Default>(
    len: usize,
    item: impl Fn(usize) -> T + Sync,
    buckets: usize,
    bucket: impl Fn(&T) -> usize + Sync,
) -> Vec<T> {
    bucketed_then(len, each(item), buckets, bucket, |b: &mut [T]| b.sort_unstable())
}

/// A batch filler (see [`sorted_keys_by_buckets`]) from a function of the index.
pub fn each<T>(item: impl Fn(usize) -> T + Sync) -> impl Fn(usize, &mut [T]) + Sync {
    move |start, out| {
        for (j, o) in out.iter_mut().enumerate() {
            *o = item(start + j);
        }
    }
}

/// [`sorted_by_buckets`] of `u64` keys below 2^(`high_bits` + 10), made by `fill(start, out)`
/// (keys `start..start + out.len()` into `out`, at most [`FILL_BATCH`] at a time), whose bits
/// below `low_bits` ascend with the index (an index in the low bits): [`SORT_BUCKETS`] buckets
/// by bits `high_bits..high_bits + 10`, each then sorted by a stable radix sort on bits
/// `low_bits..high_bits`, 10 at a time, in place of a comparison sort (the bucket's items are
/// in index order after the placing pass). The same order as `sort_unstable`. On the label
/// index of a DiffLocks-size hairstyle (34.6 M keys, 20 code bits under the bucket, two passes
/// in a bucket's few hundred KB), one thread: the buckets' sorts take 0.21–0.33 s, against
/// 0.54–0.77 s by `sort_unstable` and 0.62–0.66 s by `radsort` on the same 20 bits (8 bits a
/// pass; the tests' oracle).
pub fn sorted_keys_by_buckets(
    len: usize,
    fill: impl Fn(usize, &mut [u64]) + Sync,
    low_bits: u32,
    high_bits: u32,
) -> Vec<u64> {
    assert!(low_bits <= high_bits && high_bits + 10 <= 64, "radix bits {low_bits}..{high_bits}");
    bucketed_then(
        len,
        fill,
        SORT_BUCKETS,
        |k| {
            debug_assert!(k >> high_bits < SORT_BUCKETS as u64, "key {k:#x} above 2^{}", high_bits + 10);
            (k >> high_bits) as usize
        },
        |b: &mut [u64]| radix_sort_bits(b, low_bits, high_bits),
    )
}

/// Below this many items a bucket is sorted by comparisons (the radix passes' counters cost
/// more).
const RADIX_MIN: usize = 256;

/// Sorts `keys` stably by bits `low..high` (10 bits a pass, least significant first); keys
/// equal on those bits keep their order, so keys already ascending on bits below `low` and
/// equal above `high` come out fully ascending.
fn radix_sort_bits(keys: &mut [u64], low: u32, high: u32) {
    if keys.len() < RADIX_MIN {
        keys.sort_unstable();
        return;
    }
    let mut scratch = vec![0u64; keys.len()];
    let (mut from, mut to): (&mut [u64], &mut [u64]) = (keys, &mut scratch);
    let mut in_keys = true;
    let mut shift = low;
    while shift < high {
        let bits = (high - shift).min(10);
        let mask = (1u64 << bits) - 1;
        let mut starts = [0usize; 1 << 10];
        for &k in from.iter() {
            starts[((k >> shift) & mask) as usize] += 1;
        }
        let mut sum = 0;
        for c in starts.iter_mut() {
            (*c, sum) = (sum, sum + *c);
        }
        for &k in from.iter() {
            let d = ((k >> shift) & mask) as usize;
            to[starts[d]] = k;
            starts[d] += 1;
        }
        std::mem::swap(&mut from, &mut to);
        in_keys = !in_keys;
        shift += bits;
    }
    // After an odd number of passes the sorted keys are in the scratch buffer.
    if !in_keys {
        to.copy_from_slice(from);
    }
}

/// Items per call of a batch filler: 16 KB of `u64` keys, in the core's first-level cache.
pub const FILL_BATCH: usize = 2048;

/// The counting and placing passes of [`sorted_by_buckets`], then `sort_bucket` on every
/// bucket, in parallel. `fill(start, out)` writes items `start..start + out.len()` into `out`
/// (at most [`FILL_BATCH`] at a time), so that a caller can make them in a tight loop.
fn bucketed_then<T: Ord + Copy + Send + Sync + Default>(
    len: usize,
    fill: impl Fn(usize, &mut [T]) + Sync,
    buckets: usize,
    bucket: impl Fn(&T) -> usize + Sync,
    sort_bucket: impl Fn(&mut [T]) + Sync,
) -> Vec<T> {
    if len < 1 << 12 || buckets < 2 {
        let mut v = vec![T::default(); len];
        for (b, out) in v.chunks_mut(FILL_BATCH).enumerate() {
            fill(b * FILL_BATCH, out);
        }
        v.sort_unstable();
        return v;
    }
    let bucket = |x: &T| bucket(x).min(buckets - 1);
    let chunks = len.div_ceil(PLACE_CHUNK).min((MAX_SLICES / buckets).max(1));
    let per = len.div_ceil(chunks);
    let range = |c: usize| c * per..((c + 1) * per).min(len);
    let counts: Vec<Vec<usize>> = (0..chunks)
        .into_par_iter()
        .map(|c| {
            let mut h = vec![0usize; buckets];
            in_batches(range(c), &fill, |items| {
                for x in items {
                    h[bucket(x)] += 1;
                }
            });
            h
        })
        .collect();
    let mut sorted = vec![T::default(); len];
    let mut slots: Vec<Vec<&mut [T]>> = (0..chunks).map(|_| Vec::with_capacity(buckets)).collect();
    let mut sizes = Vec::with_capacity(buckets);
    let mut rest = sorted.as_mut_slice();
    for d in 0..buckets {
        sizes.push(counts.iter().map(|h| h[d]).sum::<usize>());
        for (c, h) in counts.iter().enumerate() {
            let (head, tail) = std::mem::take(&mut rest).split_at_mut(h[d]);
            slots[c].push(head);
            rest = tail;
        }
    }
    drop(counts);
    slots.into_par_iter().enumerate().for_each(|(c, mut slots)| {
        let mut next = vec![0usize; buckets];
        in_batches(range(c), &fill, |items| {
            for &x in items {
                let d = bucket(&x);
                slots[d][next[d]] = x;
                next[d] += 1;
            }
        });
    });
    let mut groups = Vec::with_capacity(buckets);
    let mut rest = sorted.as_mut_slice();
    for n in sizes {
        let (head, tail) = rest.split_at_mut(n);
        groups.push(head);
        rest = tail;
    }
    groups.into_par_iter().for_each(&sort_bucket);
    sorted
}

/// Items `range` made by `fill` a batch at a time, each batch handed to `each`.
fn in_batches<T: Copy + Default>(
    range: std::ops::Range<usize>,
    fill: &impl Fn(usize, &mut [T]),
    mut each: impl FnMut(&[T]),
) {
    let mut buf = vec![T::default(); FILL_BATCH.min(range.len())];
    for start in range.clone().step_by(FILL_BATCH) {
        let out = &mut buf[..FILL_BATCH.min(range.end - start)];
        fill(start, out);
        each(out);
    }
}

/// [`sort_by_buckets`] of `(key, index)` pairs whose keys are below 2^`key_bits` (larger keys
/// go to the last bucket).
pub fn sort_keyed(pairs: &mut Vec<(u64, u32)>, key_bits: u32) {
    let shift = key_bits.clamp(10, 64) - 10;
    sort_by_buckets(pairs, SORT_BUCKETS, |&(k, _)| (k >> shift) as usize);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A xorshift64 stream from `seed` (keys for the sort tests).
    fn xorshift(mut x: u64) -> impl FnMut() -> u64 {
        move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        }
    }

    #[test]
    fn sort_keyed_equals_a_full_sort() {
        let mut next = xorshift(0x2545_f491_4f6c_dd1du64);
        // 400 000 items: four chunks of the counting and placing passes.
        for (n, bits) in [(10usize, 63u32), (5000, 63), (100_000, 63), (100_000, 30), (70_000, 12), (400_000, 40)] {
            // Keys clustered in a few top buckets (like hair in its box), with repeats.
            let pairs: Vec<(u64, u32)> =
                (0..n).map(|i| ((next() % (1u64 << bits)) >> (i % 3 * 4) | (i as u64 % 7), i as u32)).collect();
            let mut want = pairs.clone();
            want.sort_unstable();
            let mut got = pairs;
            sort_keyed(&mut got, bits);
            assert_eq!(got, want, "{n} keys of {bits} bits");
        }
        // Many buckets keyed by the high half (the half-edges of a mesh by lower vertex), some
        // keys beyond the last bucket.
        let pairs: Vec<(u64, u32)> = (0..50_000u32).map(|i| (((next() % 3500) << 32) | (next() % 9), i)).collect();
        let mut want = pairs.clone();
        want.sort_unstable();
        let got = sorted_by_buckets(pairs.len(), |i| pairs[i], 3000, |&(k, _)| (k >> 32) as usize);
        assert_eq!(got, want);
    }

    #[test]
    fn radix_buckets_equal_a_full_sort() {
        let mut next = xorshift(0x9e37_79b9_7f4a_7c15u64);
        // Codes of `code_bits` above a 32-bit index (the label index's keys), clustered and
        // repeated; the bucket takes the top 10 code bits. Radix bits of 0 to 25: no pass, one
        // short pass, two and three passes (the last short, an odd count).
        for (n, code_bits) in [(100usize, 30u32), (5000, 10), (5000, 11), (100_000, 30), (300_000, 30), (70_000, 32)] {
            let keys: Vec<u64> =
                (0..n).map(|i| (((next() % (1u64 << code_bits)) >> (i % 4 * 3)) << 32) | i as u64).collect();
            let mut want = keys.clone();
            want.sort_unstable();
            let mut by_radsort = keys.clone();
            radsort::sort(&mut by_radsort);
            assert_eq!(by_radsort, want);
            let got = sorted_keys_by_buckets(n, each(|i| keys[i]), 32, 32 + code_bits - 10);
            assert_eq!(got, want, "{n} keys of {code_bits} code bits");
        }
        // Eight buckets, three passes of 10, 10 and 2 bits.
        let keys: Vec<u64> = (0..20_000u64).map(|i| ((next() % (1 << 25)) << 32) | i).collect();
        let mut want = keys.clone();
        want.sort_unstable();
        let got = sorted_keys_by_buckets(keys.len(), each(|i| keys[i]), 32, 54);
        assert_eq!(got, want);
    }

    #[test]
    fn morton_codes_interleave_the_bits() {
        assert_eq!(morton3([1, 0, 0]), 1);
        assert_eq!(morton3([0, 1, 0]), 2);
        assert_eq!(morton3([0, 0, 1]), 4);
        assert_eq!(morton3([3, 0, 0]), 0b1001);
        // Every bit of every coordinate lands in its own place.
        let all = (1u64 << 21) - 1;
        assert_eq!(morton3([all, all, all]), (1u64 << 63) - 1);
        assert_eq!(morton3([1023, 1023, 1023]), (1 << 30) - 1);
        // Bits above 21 are ignored.
        assert_eq!(morton3([1 << 21, 0, 0]), 0);
    }

    #[test]
    fn box_distances_are_the_distances_to_the_boxes() {
        let lo = [[0.0, 1.0, f32::INFINITY], [0.0, 0.0, f32::INFINITY], [0.0, 0.0, f32::INFINITY]];
        let hi = [[1.0, 2.0, f32::NEG_INFINITY], [1.0, 1.0, f32::NEG_INFINITY], [1.0, 1.0, f32::NEG_INFINITY]];
        let d = box_distance2(&lo, &hi, [0.5, 0.5, 3.0]);
        assert_eq!(d[0], 4.0);
        assert_eq!(d[1], 0.25 + 4.0);
        assert_eq!(d[2], f32::INFINITY);
        assert_eq!(box_distance2(&lo, &hi, [0.5, 0.5, 0.5])[0], 0.0);
    }

    #[test]
    fn finite_bounds_are_the_fold_of_every_point_or_none() {
        let mut next = xorshift(7);
        let mut unit = move || (next() >> 40) as f32 / (1u64 << 24) as f32 - 0.5;
        for n in [1usize, 2, 3, 4, 5, 11, 12, 13, BOUNDS_CHUNK - 1, BOUNDS_CHUNK + 5, 3 * BOUNDS_CHUNK + 2] {
            let points: Vec<Vec3> = (0..n).map(|_| Vec3::new(unit(), unit() * 10.0, unit() - 3.0)).collect();
            let fold = points.iter().fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), p| (lo.min(*p), hi.max(*p)));
            assert_eq!(finite_bounds(&points), Some(fold), "{n} points");
            // A bad coordinate anywhere (the first, a middle one, the last) gives none.
            for at in [0, n / 2, n - 1] {
                for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
                    let mut p = points.clone();
                    p[at][at % 3] = bad;
                    assert_eq!(finite_bounds(&p), None, "{n} points, {bad} at {at}");
                }
            }
        }
        assert_eq!(finite_bounds(&[]), None);
    }
}
