//! Orientation and class labels of supervision queries (SPEC section 2, step 7): the nearest
//! labelled point decides — hair points of `P_dense` (their unit tangent, class 1) or bust
//! samples (orientation 0, class 0) — and the orientation bin is the nearest Fibonacci anchor
//! (bust: the extra bin `anchors.len()`).
//!
//! # Why not kiddo here
//!
//! Queries may be anywhere in the global box, far from every labelled point, so the search is
//! an unbounded nearest neighbour. kiddo's `ImmutableKdTree` (the spec's suggestion, kept as
//! the test oracle and the benchmark baseline) bounds subtrees by their split planes only, so
//! a leaf near the hair surface owns a region reaching out into the empty box, and a query
//! 10–20 cm away overlaps thousands of them: measured on `wavy_10k` (4 M dense points), 1–3 µs
//! per query near the hair but 100–190 µs per query 5–40 cm away. Yet only ~50 points lie
//! within 2 mm of the nearest distance of such queries.
//!
//! So the [`Labeller`] uses its own static tree with **tight** bounding boxes ([`PointTree`]):
//! points sorted along a Morton curve, leaves of [`WIDTH`] consecutive points, a
//! [`WIDTH`]-ary hierarchy of the boxes of consecutive leaves (SIMD-friendly blocks);
//! depth-first search, nearer child first, pruning boxes farther than the best point so far.
//! Far queries then touch only the few leaves near their nearest point. Queries are sorted
//! along a Morton curve too and each one starts from the distance to the previous query's
//! answer, a close upper bound. On `wavy_10k` + 100 k bust points, 2 cores (shared, load
//! ≈ 1.2): build 0.23 s (kiddo 0.34 s), 500 k box-uniform queries 0.41 s (kiddo 10.2 s),
//! 500 k queries mixed like the pipeline's 0.45 s (kiddo 2.4 s), with identical distances.
//! Slower on the same data, and so not used: one traversal for a batch of nearby queries
//! (Morton jumps make the batch boxes large: 20×), 4- or 16-wide nodes, AVX2 code generation.
//!
//! Most of the pipeline's queries lie among the points (jittered hair points, near-surface
//! points), where the tree's descent is most of the cost. The tree therefore also records
//! where each coarse Morton cell's run of points starts ([`crate::point_grid`]), and a query
//! first searches the cells around its own; only when that cannot certify the answer (73 %
//! of the pipeline's 500 k queries are certified) does it descend the tree, from the best
//! point found. On the pipeline's queries of `wavy_10k`, one thread: 0.70 → 0.49–0.50 s, the
//! index 0.01 s longer to build.
//!
//! The tree stores no point: a leaf is [`WIDTH`] indices into the points where the caller
//! keeps them ([`PointSource`]: the dense positions and the bust samples, for the labeller).
//! A copy of the points and indices in leaf order made the leaves 16 bytes a point, 553 MB
//! for a DiffLocks-size hairstyle (34.5 M dense points), allocated beside everything else at
//! the end of the hair mesh stage: the run's peak. Indices are 4 bytes a point; the price is
//! a scattered load per point looked at, so the near-cell search skips every leaf whose box
//! (level 0 of the hierarchy) is farther than the best point so far. On that hairstyle the
//! peak falls from 1.85 to 1.42 GB and the labels of the 300 k queries away from the surface
//! take 0.36–0.47 s instead of 0.28–0.38 s (0.53–0.70 s without the leaf-box test).
//!
//! **Exact and deterministic**: the answer is the labelled point with the smallest
//! `(d², index)`, `d²` in f32 as `(dx² + dy²) + dz²`, labelled points indexed dense first,
//! then bust (hair wins exact ties). Box distances use the same rounding and are never above
//! the distance of a point inside the box (rounding is monotone), so pruning never drops the
//! answer, and the answer does not depend on the starting bound, the query order or the
//! thread count.

use std::borrow::Cow;

use glam::Vec3;
use hairtool_geometry::spatial::{box_distance2, each, finite_bounds, prefetch, sorted_keys_by_buckets, FILL_BATCH};
use multiversion::multiversion;
use rayon::prelude::*;

use crate::densify::DensePoints;
use crate::fibonacci::AnchorLookup;
use crate::point_grid::MortonCells;

/// Class of a labelled bust sample.
pub const CLASS_BUST: u8 = 0;
/// Class of a labelled hair point.
pub const CLASS_HAIR: u8 = 1;

/// Queries per parallel task of [`Labeller::label`] (each task walks them in Morton order).
const QUERY_CHUNK: usize = 2048;

/// Squared distance in f32, the one formula of the labeller (`(dx² + dy²) + dz²`).
#[inline(always)]
pub fn distance2(a: [f32; 3], b: [f32; 3]) -> f32 {
    let (x, y, z) = (a[0] - b[0], a[1] - b[1], a[2] - b[2]);
    (x * x + y * y) + z * z
}

/// A labelled point found for a query: its squared distance, index and position
/// (`id == u32::MAX` for none yet).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Found {
    pub d2: f32,
    pub id: u32,
    pub point: [f32; 3],
}

impl Found {
    /// Nothing found (infinitely far).
    pub const NONE: Self = Self { d2: f32::INFINITY, id: u32::MAX, point: [f32::NAN; 3] };

    /// The labelled point `id` at `point`, as a starting bound for the query `q`.
    #[inline]
    pub fn at(q: [f32; 3], id: u32, point: [f32; 3]) -> Self {
        Self { d2: distance2(point, q), id, point }
    }

    /// The same point as a starting bound for another query `q` ([`Found::NONE`] stays none).
    #[inline]
    pub fn for_query(self, q: [f32; 3]) -> Self {
        if self.id == u32::MAX {
            self
        } else {
            Self::at(q, self.id, self.point)
        }
    }

    /// Takes labelled point `id` at `point`, `d2` from the query, if it beats the best so far:
    /// the smallest `(d², index)`, the one rule of every search here.
    #[inline]
    pub fn offer(&mut self, d2: f32, id: u32, point: [f32; 3]) {
        if d2 < self.d2 || (d2 == self.d2 && id < self.id) {
            *self = Self { d2, id, point };
        }
    }
}

/// An axis-aligned box.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Aabb {
    lo: [f32; 3],
    hi: [f32; 3],
}

impl Aabb {
    const EMPTY: Self = Self { lo: [f32::INFINITY; 3], hi: [f32::NEG_INFINITY; 3] };

    #[inline]
    fn union(self, o: Self) -> Self {
        Self {
            lo: [self.lo[0].min(o.lo[0]), self.lo[1].min(o.lo[1]), self.lo[2].min(o.lo[2])],
            hi: [self.hi[0].max(o.hi[0]), self.hi[1].max(o.hi[1]), self.hi[2].max(o.hi[2])],
        }
    }
}

/// Bits per axis of the Morton codes that order points and queries (1024 cells per axis of
/// their bounding box: finer than a leaf); a code and a 32-bit index share one `u64`.
const MORTON_BITS: u32 = 10;

/// The scale of the Morton coordinates over the box `[lo, hi]`: `(p − lo) · scale` spans
/// `[0, 2^MORTON_BITS − 1]`.
fn morton_scale(lo: [f32; 3], hi: [f32; 3]) -> [f32; 3] {
    let max = ((1u32 << MORTON_BITS) - 1) as f32;
    std::array::from_fn(|a| max / (hi[a] - lo[a]).max(1e-20))
}

/// Spreads the low 10 bits of `v` to every third bit of a `u32` (the 32-bit form of
/// [`hairtool_geometry::spatial::morton3`]'s spreading: 8 lanes to a vector register, not 4).
#[inline(always)]
fn spread10(v: u32) -> u32 {
    let mut x = v & 0x3ff;
    x = (x | x << 16) & 0x0300_00ff;
    x = (x | x << 8) & 0x0300_f00f;
    x = (x | x << 4) & 0x030c_30c3;
    x = (x | x << 2) & 0x0924_9249;
    x
}

/// The 30-bit Morton codes of `points` (coordinates `(p − lo) · scale` clamped to
/// `[0, 2^MORTON_BITS − 1]`, NaN to 0) into `codes` (32-bit lanes: twice as many to a vector
/// register as the keys' 64); compiled also for AVX2, chosen at run time.
#[multiversion(targets("x86_64+avx2"))]
fn morton_codes(points: &[[f32; 3]], lo: [f32; 3], scale: [f32; 3], codes: &mut [u32]) {
    let max = ((1u32 << MORTON_BITS) - 1) as f32;
    for (c, p) in codes.iter_mut().zip(points) {
        let g: [u32; 3] = std::array::from_fn(|a| {
            let v = (p[a] - lo[a]) * scale[a];
            let v = if v > 0.0 { v } else { 0.0 };
            let v = if v < max { v } else { max };
            // SAFETY: `v` is in `[0, max]` (a NaN became 0 above), so it converts exactly.
            unsafe { v.to_int_unchecked::<i32>() as u32 }
        });
        *c = spread10(g[0]) | spread10(g[1]) << 1 | spread10(g[2]) << 2;
    }
}

/// The items `0..len` — point `points` and id `id` — sorted along the Morton curve of their
/// points, Morton coordinates `(p − lo) · scale` ([`morton_scale`]; equal codes in id order),
/// as keys `code << 32 | id` (a counting pass on the top 10 bits, then a radix sort of every
/// bucket on the code bits below them, in parallel). `points(start, out)` copies points
/// `start..start + out.len()` into `out`: the keys are made a batch at a time, in a loop the
/// compiler vectorises (made one by one through a closure, they took a third of the label
/// index's time).
fn morton_order(
    len: usize,
    points: impl Fn(usize, &mut [[f32; 3]]) + Sync,
    id: impl Fn(usize) -> u32 + Sync,
    lo: [f32; 3],
    scale: [f32; 3],
) -> Vec<u64> {
    let fill = |start: usize, out: &mut [u64]| {
        let mut batch = [[0f32; 3]; FILL_BATCH];
        let batch = &mut batch[..out.len()];
        points(start, batch);
        let mut codes = [0u32; FILL_BATCH];
        let codes = &mut codes[..out.len()];
        morton_codes(batch, lo, scale, codes);
        for (j, (o, &c)) in out.iter_mut().zip(codes.iter()).enumerate() {
            *o = (u64::from(c) << 32) | u64::from(id(start + j));
        }
    };
    // Keys are unique (the index is in the low bits), so the order is fully determined. Made
    // twice by the sort, never stored unsorted.
    sorted_keys_by_buckets(len, fill, 32, 32 + 3 * MORTON_BITS - 10)
}

/// Bounding box of the points `point(0..len)`.
fn bounds_of(len: usize, point: impl Fn(usize) -> [f32; 3] + Sync) -> Aabb {
    // Chunks of plain loops: a fold over `(0..len).into_par_iter()` took 0.59 s of one core for
    // the 34.6 M points of a DiffLocks-size hairstyle, the loops 0.08–0.14 s.
    const CHUNK: usize = 1 << 16;
    (0..len.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            (c * CHUNK..((c + 1) * CHUNK).min(len)).fold(Aabb::EMPTY, |b, k| {
                let p = point(k);
                b.union(Aabb { lo: p, hi: p })
            })
        })
        .reduce(|| Aabb::EMPTY, Aabb::union)
}

/// Fan-out of [`PointTree`] nodes and points per leaf.
pub const WIDTH: usize = 8;

/// Search stack entries: at most `WIDTH − 1` pending siblings per level, for up to 40 levels
/// (8⁴⁰ leaves); never exceeded.
const STACK: usize = WIDTH * 40;

/// The boxes of [`WIDTH`] sibling nodes, coordinates lane by lane (one SIMD-friendly block).
#[derive(Debug, Clone, Copy)]
#[repr(C, align(64))]
struct BoxGroup {
    lo: [[f32; WIDTH]; 3],
    hi: [[f32; WIDTH]; 3],
}

impl BoxGroup {
    /// Up to [`WIDTH`] boxes; missing lanes are empty boxes (at infinite distance).
    fn new(boxes: &[Aabb]) -> Self {
        let mut g = Self { lo: [[f32::INFINITY; WIDTH]; 3], hi: [[f32::NEG_INFINITY; WIDTH]; 3] };
        for (l, b) in boxes.iter().enumerate() {
            for a in 0..3 {
                g.lo[a][l] = b.lo[a];
                g.hi[a][l] = b.hi[a];
            }
        }
        g
    }

    /// The box around every lane.
    fn bounds(&self) -> Aabb {
        (0..WIDTH).fold(Aabb::EMPTY, |b, l| {
            b.union(Aabb {
                lo: [self.lo[0][l], self.lo[1][l], self.lo[2][l]],
                hi: [self.hi[0][l], self.hi[1][l], self.hi[2][l]],
            })
        })
    }

    /// Squared distance from `q` to every box (the labeller's `(dx² + dy²) + dz²`, lane by
    /// lane; queries are finite, boxes finite or the ±∞ of empty lanes).
    #[inline(always)]
    fn distance2(&self, q: [f32; 3]) -> [f32; WIDTH] {
        box_distance2(&self.lo, &self.hi, q)
    }
}

/// Where a [`PointTree`] reads its points: point `i` for `i < len()`, finite. The tree keeps
/// only their order, so the points are never copied.
pub trait PointSource: Sync {
    /// Number of points.
    fn len(&self) -> usize;
    /// True without points.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Point `i < len()`.
    fn point(&self, i: usize) -> [f32; 3];
    /// Points `start..start + out.len()` (all below `len()`) into `out`.
    #[inline]
    fn points(&self, start: usize, out: &mut [[f32; 3]]) {
        for (j, o) in out.iter_mut().enumerate() {
            *o = self.point(start + j);
        }
    }
    /// Asks the CPU to bring point `i` into its cache (a hint: no effect on any result).
    #[inline(always)]
    fn prefetch(&self, _i: usize) {}
    /// The bounding box `[lo, hi]` of the points (`[+∞, −∞]` without points); a source that
    /// knows it already says so.
    fn bounds(&self) -> [[f32; 3]; 2] {
        let b = bounds_of(self.len(), |i| self.point(i));
        [b.lo, b.hi]
    }
}

/// Groups of leaves ahead whose points the build of the leaf boxes prefetches.
const PREFETCH_GROUPS: usize = 2;

impl PointSource for &[[f32; 3]] {
    #[inline]
    fn len(&self) -> usize {
        <[[f32; 3]]>::len(self)
    }
    #[inline(always)]
    fn point(&self, i: usize) -> [f32; 3] {
        self[i]
    }
}

/// Exact nearest-point search with tight boxes (see the module docs): the points' indices
/// sorted along a Morton curve in leaves of [`WIDTH`], and a [`WIDTH`]-ary hierarchy of tight
/// boxes over consecutive leaves. The points stay where the source has them: a leaf is
/// [`WIDTH`] indices (4 bytes a point instead of a 16-byte copy of point and index).
#[derive(Debug, Clone)]
pub struct PointTree<S> {
    source: S,
    /// Slot `s` holds the index of the `s`-th point along the Morton curve; leaf `j` is slots
    /// `WIDTH·j..WIDTH·(j + 1)`. The last leaf is filled up with copies of its last index
    /// (a repeated point changes no answer: ties go to the smaller index, never to itself).
    order: Slots,
    /// `levels[k][g]` holds the boxes of level-`k` nodes `WIDTH·g..`; level-0 nodes are the
    /// leaves, the children of level-`k` node `j` are the level-`(k − 1)` nodes in
    /// `levels[k − 1][j]`; the last level is a single group.
    levels: Vec<Vec<BoxGroup>>,
    /// Where each coarse Morton cell's points start: the fast path for near queries.
    cells: Option<MortonCells>,
    len: usize,
}

/// Point indices in Morton order (the slots of a [`PointTree`], the queries of
/// [`Labeller::label`]), kept in the buffer of the keys they were sorted as.
#[derive(Debug, Clone, Default)]
struct Slots {
    words: Vec<u64>,
    len: usize,
}

impl Slots {
    /// The ids (low words) of sorted `keys`, in their order, then copies of the last one up to
    /// `len` (at least `keys.len()`). They are moved to the front of the keys' own buffer,
    /// which then shrinks in place: a separate array beside the keys was 139 MB of fresh pages
    /// at the run's peak (the label tree of a DiffLocks-size hairstyle).
    fn from_keys(mut keys: Vec<u64>, len: usize) -> Self {
        let n = keys.len();
        debug_assert!(len >= n, "{len} slots for {n} keys");
        let words: &mut [u32] = bytemuck::cast_slice_mut(&mut keys);
        let low = usize::from(cfg!(target_endian = "big"));
        for k in 0..n {
            // Word `k` lies at or before key `k`, already read: nothing unread is overwritten.
            words[k] = words[2 * k + low];
        }
        let last = n.checked_sub(1).map_or(0, |l| words[l]);
        keys.resize(len.div_ceil(2), 0);
        keys.shrink_to_fit();
        bytemuck::cast_slice_mut::<u64, u32>(&mut keys)[n..len].fill(last);
        Self { words: keys, len }
    }
}

impl std::ops::Deref for Slots {
    type Target = [u32];

    #[inline]
    fn deref(&self) -> &[u32] {
        &bytemuck::cast_slice(&self.words)[..self.len]
    }
}

impl<'a> PointTree<&'a [[f32; 3]]> {
    /// Builds the tree over `points`, which it borrows; they must be finite and fewer than
    /// `u32::MAX`. Point `i` is reported as index `i`.
    pub fn new(points: &'a [[f32; 3]]) -> Self {
        Self::over(points)
    }
}

impl<S: PointSource> PointTree<S> {
    /// [`Self::new`] over the points of `source`, read where they are.
    pub fn over(source: S) -> Self {
        let n = source.len();
        if n == 0 {
            return Self { source, order: Slots::default(), levels: Vec::new(), cells: None, len: 0 };
        }
        let point = |i: usize| source.point(i);
        let [lo, hi] = source.bounds();
        let bounds = Aabb { lo, hi };
        let scale = morton_scale(bounds.lo, bounds.hi);
        let keys = morton_order(n, |start, out| source.points(start, out), |i| i as u32, bounds.lo, scale);
        let cells = MortonCells::new(keys.iter().map(|k| k >> 32), MORTON_BITS, bounds.lo, scale);
        let leaves = n.div_ceil(WIDTH);
        let order = Slots::from_keys(keys, leaves * WIDTH);
        let leaf_box = |j: usize| {
            order[WIDTH * j..WIDTH * (j + 1)].iter().fold(Aabb::EMPTY, |b, &i| {
                let p = point(i as usize);
                b.union(Aabb { lo: p, hi: p })
            })
        };
        // Level 0 straight from the leaves, then each level from the bounds of the one below.
        let mut level: Vec<BoxGroup> = (0..leaves.div_ceil(WIDTH))
            .into_par_iter()
            .map(|g| {
                // The points of a later group brought in ahead: they lie scattered over the
                // source (a Morton order of points stored strand after strand).
                let ahead = WIDTH * WIDTH * (g + PREFETCH_GROUPS);
                if let Some(ids) = order.get(ahead..ahead + WIDTH * WIDTH) {
                    for &i in ids {
                        source.prefetch(i as usize);
                    }
                }
                let k = (leaves - WIDTH * g).min(WIDTH);
                let boxes: [Aabb; WIDTH] =
                    std::array::from_fn(|l| if l < k { leaf_box(WIDTH * g + l) } else { Aabb::EMPTY });
                BoxGroup::new(&boxes[..k])
            })
            .collect();
        let mut levels = Vec::new();
        while level.len() > 1 {
            let boxes: Vec<Aabb> = level.par_iter().map(BoxGroup::bounds).collect();
            levels.push(level);
            level = boxes.par_chunks(WIDTH).map(BoxGroup::new).collect();
        }
        levels.push(level);
        Self { source, order, levels, cells, len: n }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True without points.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The point with the smallest `(d², index)` from `q`: `(index, d²)`; `None` for an empty
    /// tree.
    pub fn nearest(&self, q: [f32; 3]) -> Option<(u32, f32)> {
        let best = self.search_from(q, Found::NONE);
        (best.id != u32::MAX).then_some((best.id, best.d2))
    }

    /// Improves `best` with the points in the Morton cells around `q`; true when `best` is then
    /// certainly what [`Self::search_from`] would give (see [`crate::point_grid`]).
    pub fn search_near(&self, q: [f32; 3], best: &mut Found) -> bool {
        self.cells.as_ref().is_some_and(|cells| {
            // The box distances of the last group of leaves seen: a cell's slots are a few
            // consecutive leaves, most often of one group.
            let mut group = (usize::MAX, [0f32; WIDTH]);
            cells.search(q, best, |slots, best| {
                let mut s = slots.start;
                while s < slots.end {
                    let leaf = s / WIDTH;
                    let end = (WIDTH * (leaf + 1)).min(slots.end);
                    if group.0 != leaf / WIDTH {
                        group = (leaf / WIDTH, self.levels[0][leaf / WIDTH].distance2(q));
                    }
                    // A leaf whose box is farther than `best` holds nothing that beats it.
                    if group.1[leaf % WIDTH] <= best.d2 {
                        // The next leaf's points requested now, so that their loads (scattered
                        // over the source) overlap this leaf's distances.
                        for &i in &self.order[end..(end + WIDTH).min(slots.end)] {
                            self.source.prefetch(i as usize);
                        }
                        for &i in &self.order[s..end] {
                            let p = self.source.point(i as usize);
                            best.offer(distance2(p, q), i, p);
                        }
                    }
                    s = end;
                }
            })
        })
    }

    /// The point with the smallest `(d², index)` from `q`, or `best` when none beats it:
    /// `best` is any labelled point (or [`Found::NONE`]), whose distance bounds the search from
    /// the outset (the answer of a nearby query makes a tight bound); the answer is the same
    /// whichever labelled point `best` is.
    pub fn search_from(&self, q: [f32; 3], mut best: Found) -> Found {
        let Some(top) = self.levels.len().checked_sub(1) else { return best };
        // (box d², level, node), nearest on top; a fixed array (no allocation per query).
        let mut stack = [(0f32, 0u32, 0u32); STACK];
        let mut len = 0usize;
        let push_children = |stack: &mut [(f32, u32, u32); STACK],
                             len: &mut usize,
                             group: &BoxGroup,
                             level: u32,
                             first: u32,
                             bound: f32| {
            let d = group.distance2(q);
            let mark = *len;
            for (l, &dl) in d.iter().enumerate() {
                if dl <= bound && dl < f32::INFINITY && *len < STACK {
                    // Insertion by descending d² among the new entries: the nearest ends on top.
                    let mut k = *len;
                    while k > mark && stack[k - 1].0 < dl {
                        stack[k] = stack[k - 1];
                        k -= 1;
                    }
                    stack[k] = (dl, level, first + l as u32);
                    *len += 1;
                }
            }
        };
        push_children(&mut stack, &mut len, &self.levels[top][0], top as u32, 0, best.d2);
        while len > 0 {
            len -= 1;
            let (bd, level, j) = stack[len];
            if bd > best.d2 {
                continue;
            }
            if level == 0 {
                let slots = WIDTH * j as usize;
                let Some(ids) = self.order.get(slots..slots + WIDTH) else { continue };
                let p: [[f32; 3]; WIDTH] = std::array::from_fn(|l| self.source.point(ids[l] as usize));
                let d: [f32; WIDTH] = std::array::from_fn(|l| distance2(p[l], q));
                // Most leaves improve nothing: one packed minimum decides.
                let nearest = d.iter().fold(f32::INFINITY, |m, &x| if x < m { x } else { m });
                if nearest > best.d2 {
                    continue;
                }
                for l in 0..WIDTH {
                    best.offer(d[l], ids[l], p[l]);
                }
                continue;
            }
            push_children(
                &mut stack,
                &mut len,
                &self.levels[level as usize - 1][j as usize],
                level - 1,
                j * WIDTH as u32,
                best.d2,
            );
        }
        best
    }
}

/// The tangents of the labelled hair points: the dense points' own (all finite), or a copy
/// for the finite ones.
#[derive(Debug, Clone)]
enum HairTangents<'a> {
    Dense(&'a DensePoints),
    Copied(Vec<Vec3>),
}

/// The labelled points: the hair points, then the bust samples.
#[derive(Debug, Clone)]
struct HairAndBust<'a> {
    hair: Cow<'a, [Vec3]>,
    /// The hair points' bounding box (`None` without points).
    hair_bounds: Option<(Vec3, Vec3)>,
    bust: Vec<Vec3>,
}

impl PointSource for HairAndBust<'_> {
    #[inline]
    fn len(&self) -> usize {
        self.hair.len() + self.bust.len()
    }
    #[inline(always)]
    fn point(&self, i: usize) -> [f32; 3] {
        match self.hair.get(i) {
            Some(p) => p.to_array(),
            None => self.bust[i - self.hair.len()].to_array(),
        }
    }
    #[inline(always)]
    fn prefetch(&self, i: usize) {
        if let Some(p) = self.hair.get(i) {
            prefetch(p);
        }
    }
    fn bounds(&self) -> [[f32; 3]; 2] {
        // The bust samples are finite (the labeller keeps only those).
        let aabb =
            |b: Option<(Vec3, Vec3)>| b.map_or(Aabb::EMPTY, |(lo, hi)| Aabb { lo: lo.to_array(), hi: hi.to_array() });
        let b = aabb(self.hair_bounds).union(aabb(finite_bounds(&self.bust)));
        [b.lo, b.hi]
    }
    fn points(&self, start: usize, out: &mut [[f32; 3]]) {
        let n = self.hair.len();
        let (hair, bust) = out.split_at_mut(n.saturating_sub(start).min(out.len()));
        for (o, p) in hair.iter_mut().zip(&self.hair[start.min(n)..]) {
            *o = p.to_array();
        }
        let from = (start + hair.len()).saturating_sub(n);
        for (o, p) in bust.iter_mut().zip(&self.bust[from.min(self.bust.len())..]) {
            *o = p.to_array();
        }
    }
}

/// Nearest-labelled-point lookup over the dense hair points and the bust samples. It reads the
/// dense positions and tangents where they are (the usual case: every dense point finite)
/// instead of copying 34 M of them for a DiffLocks-size hairstyle.
#[derive(Debug, Clone)]
pub struct Labeller<'a> {
    tree: PointTree<HairAndBust<'a>>,
    /// Tangent of labelled hair point `i < hair` (finite dense points, in order).
    tangents: HairTangents<'a>,
    /// Labelled points `0..hair` are hair (class 1), the rest bust samples (orientation 0,
    /// class 0).
    hair: usize,
}

impl<'a> Labeller<'a> {
    /// Builds the search tree from `dense` (tangent, class 1) and `bust` (orientation 0,
    /// class 0); non-finite points are left out, and points past index `u32::MAX − 1`. With no
    /// point at all every query gets orientation 0 and class 0.
    pub fn new(dense: &'a DensePoints, bust: &[Vec3]) -> Self {
        let cap = (u32::MAX - 1) as usize;
        let finite = |p: &Vec3| p.is_finite();
        // Positions without a tangent (a malformed `DensePoints`) are left out too.
        let n = dense.len().min(cap);
        let positions = &dense.positions[..n];
        // One pass finds the bounds and whether every point is finite (the usual case).
        let bounds = finite_bounds(positions);
        let (positions, tangents, hair_bounds): (Cow<'a, [Vec3]>, HairTangents<'a>, _) =
            if bounds.is_some() || positions.is_empty() {
                (Cow::Borrowed(positions), HairTangents::Dense(dense), bounds)
            } else {
                let kept: Vec<usize> = (0..n).filter(|&i| finite(&positions[i])).collect();
                let p: Vec<Vec3> = kept.iter().map(|&i| positions[i]).collect();
                let bounds = finite_bounds(&p);
                (Cow::Owned(p), HairTangents::Copied(kept.iter().map(|&i| dense.tangent(i)).collect()), bounds)
            };
        let hair = positions.len();
        let bust: Vec<Vec3> = bust.iter().copied().filter(finite).take(cap - hair).collect();
        let tree = PointTree::over(HairAndBust { hair: positions, hair_bounds, bust });
        Self { tree, tangents, hair }
    }

    /// Number of labelled points.
    pub fn len(&self) -> usize {
        self.tree.len()
    }

    /// True when there is no labelled point.
    pub fn is_empty(&self) -> bool {
        self.tree.is_empty()
    }

    /// Index of the labelled point nearest to `q` (finite dense points first, then finite bust
    /// samples; smallest index on exact ties); `None` without labelled points or for a
    /// non-finite `q`.
    pub fn nearest(&self, q: Vec3) -> Option<usize> {
        if !q.is_finite() {
            return None;
        }
        self.tree.nearest(q.to_array()).map(|(i, _)| i as usize)
    }

    /// Orientation and class of every query from its nearest labelled point, in parallel.
    /// Non-finite queries (and all, without labelled points) get orientation 0 and class 0.
    /// At most `u32::MAX` queries per call.
    pub fn label(&self, points: &[Vec3]) -> (Vec<[f32; 3]>, Vec<u8>) {
        let mut orientation = vec![[0.0f32; 3]; points.len()];
        let mut class = vec![CLASS_BUST; points.len()];
        if self.tree.is_empty() {
            return (orientation, class);
        }
        let index: Vec<u32> = (0..points.len() as u32).filter(|&i| points[i as usize].is_finite()).collect();
        let at = |k: usize| points[index[k] as usize].to_array();
        let bounds = bounds_of(index.len(), at);
        let scale = morton_scale(bounds.lo, bounds.hi);
        let order = Slots::from_keys(morton_order(index.len(), each(at), |k| index[k], bounds.lo, scale), index.len());
        let nearest: Vec<(u32, u32)> = order
            .par_chunks(QUERY_CHUNK)
            .flat_map_iter(|chunk| {
                let mut previous = Found::NONE;
                chunk.iter().map(move |&i| {
                    let q = points[i as usize].to_array();
                    // The previous answer bounds the search; the grid answers most queries,
                    // the tree the rest, from the best the grid found.
                    let mut best = previous.for_query(q);
                    if !self.tree.search_near(q, &mut best) {
                        best = self.tree.search_from(q, best);
                    }
                    previous = best;
                    (i, best.id)
                })
            })
            .collect();
        for (i, j) in nearest {
            if (j as usize) < self.hair {
                orientation[i as usize] = match &self.tangents {
                    HairTangents::Dense(d) => d.tangent(j as usize),
                    HairTangents::Copied(t) => t[j as usize],
                }
                .to_array();
                class[i as usize] = CLASS_HAIR;
            }
        }
        (orientation, class)
    }
}

/// Orientation bins: hair (class [`CLASS_HAIR`]) → index of the nearest anchor (largest dot
/// product, [`crate::fibonacci::nearest_anchor`]); anything else → `anchors.len()`.
pub fn bins(orientation: &[[f32; 3]], class: &[u8], anchors: &[Vec3]) -> Vec<u16> {
    let lookup = AnchorLookup::new(anchors);
    let bust_bin = anchors.len() as u16;
    orientation
        .par_iter()
        .zip(class.par_iter())
        .map(|(o, &c)| if c == CLASS_HAIR { lookup.nearest(Vec3::from_array(*o)) } else { bust_bin })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fibonacci::{fibonacci_sphere, nearest_anchor};
    use kiddo::{ImmutableKdTree, SquaredEuclidean};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn morton_codes_are_morton3_of_the_clamped_coordinates() {
        use hairtool_geometry::spatial::morton3;
        // Every 10-bit value on each axis, the others fixed; then a random spread.
        for v in 0..1024u32 {
            for a in 0..3 {
                let mut g = [517u32, 3, 1000];
                g[a] = v;
                let code = spread10(g[0]) | spread10(g[1]) << 1 | spread10(g[2]) << 2;
                assert_eq!(u64::from(code), morton3(g.map(u64::from)), "{g:?}");
            }
        }
        let lo = [-0.3f32, 0.1, 2.0];
        let scale = morton_scale(lo, [0.4, 0.9, 2.5]);
        let mut next = 0x9e37_79b9u32;
        let mut coordinate = || {
            next ^= next << 13;
            next ^= next >> 17;
            next ^= next << 5;
            next as f32 / u32::MAX as f32 * 3.0 - 1.0
        };
        let mut points: Vec<[f32; 3]> = (0..5000).map(|_| [coordinate(), coordinate(), coordinate() + 2.0]).collect();
        points.push([f32::NAN, 0.0, f32::INFINITY]);
        let mut codes = vec![0u32; points.len()];
        morton_codes(&points, lo, scale, &mut codes);
        let max = ((1u32 << MORTON_BITS) - 1) as f32;
        for (p, &c) in points.iter().zip(&codes) {
            // The plain form: `clamp` and a saturating conversion (NaN to 0).
            let g: [u64; 3] = std::array::from_fn(|a| ((p[a] - lo[a]) * scale[a]).clamp(0.0, max) as u64);
            assert_eq!(u64::from(c), morton3(g), "{p:?}");
        }
    }

    fn random_points(n: usize, lo: f32, hi: f32, rng: &mut ChaCha8Rng) -> Vec<Vec3> {
        (0..n)
            .map(|_| Vec3::new(rng.random_range(lo..hi), rng.random_range(lo..hi), rng.random_range(lo..hi)))
            .collect()
    }

    /// Linear scan: smallest `(d², index)`.
    fn linear_nearest(q: [f32; 3], pts: &[[f32; 3]]) -> (u32, f32) {
        let mut best = (u32::MAX, f32::INFINITY);
        for (i, p) in pts.iter().enumerate() {
            let d = distance2(*p, q);
            if d < best.1 {
                best = (i as u32, d);
            }
        }
        best
    }

    #[test]
    fn point_tree_and_kiddo_equal_a_linear_scan() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        // A thin shell (like hair over a head) plus a few duplicates: far queries and ties.
        let mut pts: Vec<[f32; 3]> = (0..6000)
            .map(|_| {
                let v =
                    Vec3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
                (v.normalize_or(Vec3::X) * rng.random_range(0.1f32..0.102)).to_array()
            })
            .collect();
        pts.extend_from_within(100..130);
        let tree = PointTree::new(&pts);
        let kd = ImmutableKdTree::<f32, 3>::new_from_slice(&pts).unwrap();
        for k in 0..20_000 {
            let q = if k % 2 == 0 { random_points(1, -0.5, 0.5, &mut rng)[0].to_array() } else { pts[k % pts.len()] };
            let want = linear_nearest(q, &pts);
            assert_eq!(tree.nearest(q), Some(want), "query {q:?}");
            for start in [Some(0), Some(k % pts.len()), None] {
                let from = start.map_or(Found::NONE, |s| Found::at(q, s as u32, pts[s]));
                let found = tree.search_from(q, from);
                assert_eq!((found.id, found.d2), want, "query {q:?} from {start:?}");
                assert_eq!(found.point, pts[want.0 as usize]);
            }
            let nn = kd.query(&q).nearest_one::<SquaredEuclidean<f32>>().execute();
            assert_eq!(distance2(pts[nn.item as usize], q), want.1);
        }
        assert_eq!(PointTree::new(&[]).nearest([0.0; 3]), None);
        assert_eq!(PointTree::new(&[[1.0, 2.0, 3.0]]).nearest([0.0; 3]), Some((0, 14.0)));
        // Every fill of the last leaf (the slots padded in the keys' buffer), and a tree
        // smaller than its slots.
        for n in 1..=3 * WIDTH + 1 {
            let pts = random_points(n, -1.0, 1.0, &mut rng).iter().map(|p| p.to_array()).collect::<Vec<_>>();
            let tree = PointTree::new(&pts);
            for q in random_points(50, -1.5, 1.5, &mut rng) {
                assert_eq!(tree.nearest(q.to_array()), Some(linear_nearest(q.to_array(), &pts)), "{n} points");
            }
        }
    }

    #[test]
    fn slots_are_the_keys_low_words_then_the_last_repeated() {
        let keys: Vec<u64> = (0..7u64).map(|k| (1000 + k) << 32 | (k * 3 + 1)).collect();
        let ids: Vec<u32> = keys.iter().map(|&k| k as u32).collect();
        assert_eq!(&*Slots::from_keys(keys.clone(), 7), &ids[..]);
        let padded = Slots::from_keys(keys.clone(), 16);
        assert_eq!(&padded[..7], &ids[..]);
        assert!(padded[7..].iter().all(|&i| i == ids[6]) && padded.len() == 16);
        assert!(Slots::from_keys(Vec::new(), 0).is_empty());
    }

    #[test]
    fn near_cell_search_certifies_only_the_true_answer() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        // Strand-like runs of points in a shell, duplicates (ties) and a far outlier.
        let mut pts: Vec<[f32; 3]> = (0..20_000)
            .map(|i| {
                let t = (i % 100) as f32 * 0.001;
                let (u, v) = ((i / 100) as f32 * 0.37, (i / 100) as f32 * 0.11);
                [0.1 * u.cos() + t, 0.1 * u.sin(), 0.05 * v.sin() + t * 0.5]
            })
            .collect();
        pts.extend_from_within(500..600);
        pts.push([0.9, -0.7, 0.4]);
        let tree = PointTree::new(&pts);
        let queries: Vec<[f32; 3]> = (0..3000)
            .map(|k| {
                let p = pts[rng.random_range(0..pts.len())];
                let s = [0.0005, 0.003, 0.02, 0.3][k % 4];
                std::array::from_fn(|a| p[a] + rng.random_range(-s..s))
            })
            .chain((0..200).map(|k| pts[k * 7]))
            .collect();
        let mut certified = 0;
        for (k, q) in queries.iter().enumerate() {
            let want = linear_nearest(*q, &pts);
            // From nothing, from a far point and from the answer itself.
            for start in [None, Some(k % pts.len()), Some(want.0 as usize)] {
                let mut best = start.map_or(Found::NONE, |s| Found::at(*q, s as u32, pts[s]));
                if tree.search_near(*q, &mut best) {
                    assert_eq!((best.id, best.d2), want, "query {q:?} from {start:?}");
                    assert_eq!(best.point, pts[want.0 as usize]);
                    certified += 1;
                } else if best.id != u32::MAX {
                    // Whatever it found is a real point at its distance.
                    assert_eq!(best.d2, distance2(pts[best.id as usize], *q));
                }
                assert_eq!(tree.search_from(*q, best).id, want.0);
            }
        }
        // The near queries are answered by the cells alone.
        assert!(certified > queries.len(), "{certified} of {} certified", 3 * queries.len());
        // A single point, and a flat set: queries on both sides and beyond the border.
        let one = PointTree::new(&[[1.0, 2.0, 3.0]]);
        let mut best = Found::NONE;
        assert!(one.search_near([1.0, 2.0, 3.0], &mut best));
        assert_eq!((best.id, best.d2), (0, 0.0));
        let flat: Vec<[f32; 3]> = (0..900).map(|i| [(i % 30) as f32 * 0.01, (i / 30) as f32 * 0.01, 0.5]).collect();
        let tree = PointTree::new(&flat);
        for i in 0..400 {
            let q = [(i % 20) as f32 * 0.017 - 0.02, (i / 20) as f32 * 0.016 - 0.01, 0.5 + (i % 3) as f32 * 1e-3];
            let mut best = Found::NONE;
            if tree.search_near(q, &mut best) {
                assert_eq!((best.id, best.d2), linear_nearest(q, &flat));
            }
        }
    }

    #[test]
    fn labels_equal_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let positions = random_points(4000, 0.0, 0.5, &mut rng);
        let tangents = random_points(4000, -1.0, 1.0, &mut rng).into_iter().map(|t| t.normalize()).collect();
        let dense = DensePoints::with_tangents(positions, tangents);
        let bust = random_points(1000, 0.3, 0.9, &mut rng);
        let lab = Labeller::new(&dense, &bust);
        assert_eq!(lab.len(), 5000);
        // Queries near and far (the box is much larger than the labelled points).
        let mut queries = random_points(20_000, -2.0, 3.0, &mut rng);
        queries.push(Vec3::NAN);
        let (o, c) = lab.label(&queries);
        let all: Vec<[f32; 3]> = dense.positions.iter().chain(&bust).map(|p| p.to_array()).collect();
        for (i, q) in queries.iter().enumerate().take(20_000) {
            let (j, _) = linear_nearest(q.to_array(), &all);
            let j = j as usize;
            let want = if j < 4000 { (dense.tangent(j).to_array(), 1u8) } else { ([0.0; 3], 0u8) };
            assert_eq!((o[i], c[i]), want, "query {i} at {q}");
            assert_eq!(lab.nearest(*q), Some(j));
        }
        assert_eq!((o[20_000], c[20_000]), ([0.0; 3], 0));
        // Same answer on one thread.
        let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        assert_eq!(one.install(|| lab.label(&queries)), (o, c));
        let none = DensePoints::default();
        let empty = Labeller::new(&none, &[Vec3::NAN]);
        assert!(empty.is_empty());
        assert_eq!(empty.label(&queries[..3]), (vec![[0.0; 3]; 3], vec![0; 3]));
        // Non-finite dense points are left out (a copy of the rest): the same labels as the
        // labeller of the finite points alone, and one NaN bust sample changes nothing.
        let mut holed = dense.clone();
        for k in [0, 17, 3999] {
            holed.positions[k] = Vec3::NAN;
        }
        let kept: Vec<usize> = (0..4000).filter(|k| ![0, 17, 3999].contains(k)).collect();
        let finite = DensePoints::with_tangents(
            kept.iter().map(|&k| dense.positions[k]).collect(),
            kept.iter().map(|&k| dense.tangent(k)).collect(),
        );
        let mut bust_nan = bust.clone();
        bust_nan.push(Vec3::NAN);
        let (a, b) = (Labeller::new(&holed, &bust_nan), Labeller::new(&finite, &bust));
        assert_eq!(a.len(), 3997 + 1000);
        assert_eq!(a.label(&queries), b.label(&queries));
    }

    #[test]
    fn bins_are_the_nearest_anchor_or_the_bust_bin() {
        let anchors = fibonacci_sphere(64);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let o: Vec<[f32; 3]> =
            random_points(10_000, -1.0, 1.0, &mut rng).iter().map(|v| v.normalize_or_zero().to_array()).collect();
        let class: Vec<u8> = (0..o.len()).map(|i| (i % 3 != 0) as u8).collect();
        let b = bins(&o, &class, &anchors);
        for i in 0..o.len() {
            let want = if class[i] == 1 { nearest_anchor(Vec3::from_array(o[i]), &anchors) } else { 64 };
            assert_eq!(b[i], want);
        }
    }
}
