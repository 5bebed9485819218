//! The hair part of the uniform cloud (SPEC section 2, step 6): grid cells of the global box
//! whose centre is closer than ε_d (`keep_m`) to a dense hair point, each with the tangent of
//! its nearest dense point.
//!
//! # The rule (the peer's)
//!
//! A grid of `cell_m` over `[box_min, box_max]`; the candidate cells are the cells holding a
//! dense point (indices clipped into the grid), dilated `reach = ceil(keep/cell)` times with
//! the full 3×3×3 structure; a candidate is kept when its nearest dense point is closer than
//! `keep_m`, and takes that point's tangent.
//!
//! # How it is computed: scatter, not query
//!
//! Every cell centre closer than `keep_m` to some dense point `p` is a candidate: with `p` in
//! cell `j` and the centre at `(i + ½)·cell`, `|centre − p| < keep` gives
//! `i − j < keep/cell + ½`, so `|i − j| ≤ reach` on every axis (clipping only moves `j`
//! towards the grid, i.e. towards `i`). So the kept cells are exactly the cells with a centre
//! closer than `keep_m` to some dense point, and their nearest dense point overall is their
//! nearest one within `keep_m`. [`uniform_hair_points`] therefore never builds candidates or
//! runs nearest-neighbour queries: every dense point visits the few cells (2–3 per axis at the
//! defaults) whose centre can be within `keep_m` of it and offers `(d², index)` to them, a
//! `min` on the packed `d² bits << 32 | index` (a total order: nearest first, lower index on
//! ties, so the result does not depend on the thread count or schedule).
//!
//! Work and memory go slab by slab: the dense points are bucketed (in parallel chunks, each
//! keeping index order) by the 8-cell-thick x slabs they reach; each slab, one rayon task,
//! takes its minima in a dense array over its own y/z bounding box only (≈ 5 MB at the
//! defaults; never an array over the whole 49 M-cell box) and keeps the reached cells, so no
//! atomics are needed. A point reaching two cells per axis, all in the slab (nearly every
//! point when ε_d is one cell, the defaults), takes its eight cells in straight-line code, in
//! AVX2 registers where the CPU has them.
//! Output rows come out in C order of the cell index (x slowest, z fastest, as `np.argwhere`
//! in the peer) without a sort; [`HairCells`] keeps the slabs, so a tuple makes rows only for
//! the cells it stores.
//!
//! [`uniform_hair_points_by_candidates`] is the literal peer algorithm (sparse candidate set,
//! dilation, nearest-neighbour queries; tests and the benchmark give it a kiddo
//! `ImmutableKdTree`): the test oracle and the benchmark baseline. On `wavy_10k` (4 M dense
//! points, 3.2 M kept cells, 2 shared cores) the scatter takes 0.21–0.24 s against 5.2 s for the
//! kd-tree version (6 M candidate queries), with the same 3 196 319 rows, and matches the peer
//! within 0.01 % (its densify differs slightly) (`examples/bench_sampling.rs`). Peak memory of
//! the scatter is the output (90 MB) plus ~80 MB of temporaries.

use glam::{DVec3, Vec3, Vec3A};
use hairtool_geometry::spatial::prefetch;
use rayon::prelude::*;

use crate::densify::DensePoints;

/// Cells along x of the slabs the scatter works on, one slab per task.
const SLAB: usize = 8;
/// How many members ahead of the one it reads a slab fetches a point.
const GATHER_PREFETCH: usize = 16;
/// Dense points per parallel bucketing task of the scatter.
const BUCKET_CHUNK: usize = 1 << 16;
/// Marks a cell no dense point reached: above every packed `d² bits << 32 | index` (a
/// distance's bits are below 2³¹), also as an `i64` (the AVX2 offers compare signed).
const EMPTY: u64 = i64::MAX as u64;
/// Tolerance (in cells) of the dims' `ceil`, so that a box a whole number of cells wide in
/// decimal does not get an extra layer from binary rounding of its f32 bounds.
const DIMS_TOLERANCE_CELLS: f64 = 1e-4;
/// Widening (in cells) of the per-point cell ranges, computed in f32, against rounding: at
/// least this, and 2⁻¹⁹ of the longest axis (16 ulp of the largest grid coordinate); the
/// exact distance test decides.
const RANGE_SLACK_CELLS: f32 = 1e-3;

/// The regular grid of the uniform cloud over the global box.
#[derive(Debug, Clone, PartialEq)]
pub struct UniformGrid {
    /// Corner of cell (0, 0, 0), `box_min`.
    pub origin: DVec3,
    pub cell_m: f64,
    /// Cells per axis: `ceil((box_max − box_min) / cell_m)` (a 10⁻⁴-cell tolerance, `DIMS_TOLERANCE_CELLS`).
    pub dims: [usize; 3],
    /// Cell centre coordinates per axis, f32 (every distance uses these).
    centres: [Vec<f32>; 3],
    origin_f32: Vec3,
    inv_cell_f32: f32,
    /// See [`RANGE_SLACK_CELLS`].
    slack_cells: f32,
}

impl UniformGrid {
    /// The grid of `cell_m` over the box; `None` for a non-positive or non-finite cell or an
    /// empty or non-finite box, more than 2⁴⁰ cells, or 2³¹ cells or more along an axis (the
    /// scatter keeps cell ranges in `i32`).
    pub fn new(box_min: Vec3, box_max: Vec3, cell_m: f32) -> Option<Self> {
        let (lo, hi, cell) = (box_min.as_dvec3(), box_max.as_dvec3(), cell_m as f64);
        if cell <= 0.0 || !cell.is_finite() || !lo.is_finite() || !hi.is_finite() {
            return None;
        }
        let ext = (hi - lo) / cell;
        if ext.min_element() <= 0.0 {
            return None;
        }
        let n = |e: f64| ((e - DIMS_TOLERANCE_CELLS).ceil().max(1.0)) as usize;
        let dims = [n(ext.x), n(ext.y), n(ext.z)];
        if (dims[0] as f64) * (dims[1] as f64) * (dims[2] as f64) > (1u64 << 40) as f64
            || dims.iter().any(|&d| d > i32::MAX as usize)
        {
            return None;
        }
        let axis = |a: usize| (0..dims[a]).map(|i| (lo[a] + (i as f64 + 0.5) * cell) as f32).collect::<Vec<f32>>();
        Some(Self {
            origin: lo,
            cell_m: cell,
            dims,
            centres: [axis(0), axis(1), axis(2)],
            origin_f32: box_min,
            inv_cell_f32: (1.0 / cell) as f32,
            slack_cells: RANGE_SLACK_CELLS.max(dims.iter().copied().max().unwrap_or(0) as f32 / (1 << 19) as f32),
        })
    }

    /// Centre of cell `c`.
    #[inline]
    pub fn centre(&self, c: [usize; 3]) -> Vec3 {
        Vec3::new(self.centres[0][c[0]], self.centres[1][c[1]], self.centres[2][c[2]])
    }

    /// Flat C-order index of cell `c` (x slowest, z fastest; the peer's `argwhere` order).
    #[inline]
    pub fn key(&self, c: [usize; 3]) -> u64 {
        (c[0] as u64 * self.dims[1] as u64 + c[1] as u64) * self.dims[2] as u64 + c[2] as u64
    }

    /// The cell of `p`, indices clipped into the grid (the peer's `np.clip`).
    pub fn clipped_cell(&self, p: Vec3) -> [usize; 3] {
        let g = (p.as_dvec3() - self.origin) / self.cell_m;
        let c = |a: usize| (g[a].floor().max(0.0) as usize).min(self.dims[a] - 1);
        [c(0), c(1), c(2)]
    }

    /// The inclusive range of cells along axis `a` whose centre may lie within `keep_cells`
    /// (in cells) of coordinate `v`, clipped to the grid; `None` when empty. Conservative
    /// (see [`RANGE_SLACK_CELLS`]).
    #[inline(always)]
    fn reach_axis(&self, v: f32, a: usize, keep_cells: f32) -> Option<[usize; 2]> {
        let g = (v - self.origin_f32[a]) * self.inv_cell_f32;
        // −floor(−x) is ceil(x); integer floors avoid libm calls on baseline x86-64.
        let lo = (-floor_i64(-(g - keep_cells - 0.5 - self.slack_cells))).max(0);
        let hi = floor_i64(g + keep_cells - 0.5 + self.slack_cells).min(self.dims[a] as i64 - 1);
        (lo <= hi).then_some([lo as usize, hi as usize])
    }
}

/// `floor(x)` as an integer, saturating far outside `i64` (NaN gives 0); no libm call.
#[inline(always)]
fn floor_i64(x: f32) -> i64 {
    let t = x as i64;
    t - ((x < t as f32) as i64)
}

/// Points of a slab a batch at a time, coordinates axis by axis, and their cell ranges
/// ([`UniformGrid::reach_axis`] on each axis, `lo > hi` when empty): the ranges in one loop
/// over the batch that the compiler vectorises, where one point at a time took about 40 % of
/// the slab pass (the saturating float-to-integer floors).
struct Batch {
    ids: Vec<u32>,
    xyz: [Vec<f32>; 3],
    lo: [Vec<i32>; 3],
    hi: [Vec<i32>; 3],
}

/// Points per [`Batch`].
const BATCH: usize = 256;

/// The reach of [`UniformGrid::reach_axis`] as plain values for [`reach_batch`].
#[derive(Clone, Copy)]
struct ReachAxis {
    origin: f32,
    inv_cell: f32,
    keep_cells: f32,
    slack_cells: f32,
    last: i32,
}

impl ReachAxis {
    /// The reach along axis `a` of `grid`; `None` for a grid of 2²³ cells or more along it.
    fn of(grid: &UniformGrid, a: usize, keep_cells: f32) -> Option<Self> {
        (grid.dims[a] < 1 << 23).then(|| ReachAxis {
            origin: grid.origin_f32[a],
            inv_cell: grid.inv_cell_f32,
            keep_cells,
            slack_cells: grid.slack_cells,
            last: grid.dims[a] as i32 - 1,
        })
    }
}

/// Largest magnitude at which [`reach_batch`] floors: beyond it every range is clipped or
/// empty all the same, and below it an `i32` holds the floor exactly.
const FLOOR_LIMIT: f32 = (1 << 24) as f32;

/// `floor(x)` for `|x| ≤ FLOOR_LIMIT`; larger magnitudes (and NaN, to 0) are clamped first.
#[inline(always)]
fn floor_i32(x: f32) -> i32 {
    let x = if x > -FLOOR_LIMIT { x } else { -FLOOR_LIMIT };
    let x = if x < FLOOR_LIMIT { x } else { FLOOR_LIMIT };
    // SAFETY: `x` is within ±2²⁴ (a NaN fails both tests and becomes −2²⁴), so it converts.
    let t = unsafe { x.to_int_unchecked::<i32>() };
    t - i32::from(x < t as f32)
}

/// [`UniformGrid::reach_axis`] of every finite coordinate `v` along one axis into `lo`, `hi`
/// (`lo > hi`: none), the same floors and clips; valid for grids under 2²³ cells per axis.
/// Compiled also for AVX2, chosen at run time.
#[multiversion::multiversion(targets("x86_64+avx2"))]
fn reach_batch(r: ReachAxis, v: &[f32], lo: &mut [i32], hi: &mut [i32]) {
    for ((&v, lo), hi) in v.iter().zip(lo.iter_mut()).zip(hi.iter_mut()) {
        let g = (v - r.origin) * r.inv_cell;
        let l = -floor_i32(-(g - r.keep_cells - 0.5 - r.slack_cells));
        *lo = if l > 0 { l } else { 0 };
        let h = floor_i32(g + r.keep_cells - 0.5 + r.slack_cells);
        *hi = if h < r.last { h } else { r.last };
    }
}

/// [`UniformGrid::reach_axis`] of every coordinate `v` along axis `a` into `lo`, `hi` (`lo >
/// hi`: none): [`reach_batch`], or the general floors for a grid of 2²³ cells or more along
/// the axis (far beyond any hair box). The grid's axes are below 2³¹ cells, so the ranges fit.
fn reach_all(grid: &UniformGrid, a: usize, keep_cells: f32, v: &[f32], lo: &mut [i32], hi: &mut [i32]) {
    match ReachAxis::of(grid, a, keep_cells) {
        Some(r) => reach_batch(r, v, lo, hi),
        None => {
            for ((&v, lo), hi) in v.iter().zip(lo).zip(hi) {
                (*lo, *hi) = grid.reach_axis(v, a, keep_cells).map_or((1, 0), |[l, h]| (l as i32, h as i32));
            }
        }
    }
}

impl Batch {
    fn new() -> Self {
        fn v<T>() -> Vec<T> {
            Vec::with_capacity(BATCH)
        }
        Self { ids: v(), xyz: [v(), v(), v()], lo: [v(), v(), v()], hi: [v(), v(), v()] }
    }

    /// Adds point `i` at `p`; true when the batch is full.
    #[inline]
    fn push(&mut self, i: u32, p: Vec3) -> bool {
        self.ids.push(i);
        for a in 0..3 {
            self.xyz[a].push(p[a]);
        }
        self.ids.len() == BATCH
    }

    /// The cell ranges of every point of the batch.
    fn reach(&mut self, grid: &UniformGrid, keep_cells: f32) {
        let n = self.ids.len();
        for a in 0..3 {
            self.lo[a].resize(n, 0);
            self.hi[a].resize(n, 0);
            reach_all(grid, a, keep_cells, &self.xyz[a], &mut self.lo[a], &mut self.hi[a]);
        }
    }

    /// Point `j`'s id and ranges, `None` when it reaches no cell.
    #[inline(always)]
    fn get(&self, j: usize) -> (u32, Vec3, Option<[[usize; 2]; 3]>) {
        let p = Vec3::new(self.xyz[0][j], self.xyz[1][j], self.xyz[2][j]);
        let r: [[i32; 2]; 3] = std::array::from_fn(|a| [self.lo[a][j], self.hi[a][j]]);
        let reach = r.iter().all(|r| r[0] <= r[1]).then(|| r.map(|r| r.map(|v| v as usize)));
        (self.ids[j], p, reach)
    }

    fn clear(&mut self) {
        self.ids.clear();
        for a in 0..3 {
            self.xyz[a].clear();
        }
    }
}

/// Squared distance from a cell centre to a point, the one formula of the keep rule.
#[inline]
pub fn centre_distance2(centre: Vec3, p: Vec3) -> f32 {
    let d = centre - p;
    (d.x * d.x + d.y * d.y) + d.z * d.z
}

/// Point `i`'s offer to a cell at `d2` from it: the cell keeps the least packed
/// `d² bits << 32 | i` of the points closer than `keep2` (the scatter's one rule).
#[inline(always)]
fn offer(slot: &mut u64, d2: f32, keep2: f32, i: u32) {
    // Branch-free: about half the cells fail the test, at random.
    let packed = if d2 < keep2 { ((d2.to_bits() as u64) << 32) | i as u64 } else { EMPTY };
    *slot = (*slot).min(packed);
}

/// The eight offers of a point that reaches two cells per axis: `e[a]` are its squared
/// offsets from the two cell centres along axis `a`, `rows` the slots of its (x, y) rows
/// `(0, 0), (0, 1), (1, 0), (1, 1)`, two z cells each; each cell gets the [`offer`] of
/// `d² = (ex + ey) + ez` ([`centre_distance2`]'s sums).
#[inline(always)]
fn offer8(cells: &mut [u64], rows: [usize; 4], e: [[f32; 2]; 3], keep2: f32, i: u32) {
    for (k, &row) in rows.iter().enumerate() {
        let exy = e[0][k / 2] + e[1][k % 2];
        for (slot, &ez) in cells[row..row + 2].iter_mut().zip(&e[2]) {
            offer(slot, exy + ez, keep2, i);
        }
    }
}

/// [`offer8`] in AVX2 registers, the same sums in the same order (so the same bits): the
/// eight distances in one register, then each row's two slots in one compare and blend.
/// Packed values and [`EMPTY`] are all below 2⁶³, so the signed compare is the unsigned one.
///
/// # Safety
///
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn offer8_avx2(cells: &mut [u64], rows: [usize; 4], e: [[f32; 2]; 3], keep2: f32, i: u32) {
    use std::arch::x86_64::*;
    let ([x0, x1], [y0, y1], [z0, z1]) = (e[0], e[1], e[2]);
    // Lane 4·dx + 2·dy + dz holds cell (dx, dy, dz).
    let exy =
        _mm256_add_ps(_mm256_setr_ps(x0, x0, x0, x0, x1, x1, x1, x1), _mm256_setr_ps(y0, y0, y1, y1, y0, y0, y1, y1));
    let d2 = _mm256_add_ps(exy, _mm256_setr_ps(z0, z1, z0, z1, z0, z1, z0, z1));
    let inside = _mm256_castps_si256(_mm256_cmp_ps::<_CMP_LT_OQ>(d2, _mm256_set1_ps(keep2)));
    let (id, bits) = (_mm256_set1_epi32(i as i32), _mm256_castps_si256(d2));
    let empty = _mm256_set1_epi64x(EMPTY as i64);
    // 64-bit lanes `d² bits << 32 | i`: cells 0, 1, 4, 5 (`lo`) and 2, 3, 6, 7 (`hi`).
    let lo = _mm256_blendv_epi8(empty, _mm256_unpacklo_epi32(id, bits), _mm256_unpacklo_epi32(inside, inside));
    let hi = _mm256_blendv_epi8(empty, _mm256_unpackhi_epi32(id, bits), _mm256_unpackhi_epi32(inside, inside));
    let halves = [
        _mm256_castsi256_si128(lo),
        _mm256_castsi256_si128(hi),
        _mm256_extracti128_si256::<1>(lo),
        _mm256_extracti128_si256::<1>(hi),
    ];
    for (&row, &offer) in rows.iter().zip(&halves) {
        let slot = cells[row..row + 2].as_mut_ptr().cast::<__m128i>();
        // SAFETY: `slot` is two in-bounds `u64`s (the slice above); unaligned loads and stores.
        unsafe {
            let old = _mm_loadu_si128(slot);
            _mm_storeu_si128(slot, _mm_blendv_epi8(old, offer, _mm_cmpgt_epi64(old, offer)));
        }
    }
}

/// The kept cells of one x slab of [`SLAB`] cells, in C order.
struct Slab {
    /// First cell of the slab's box (x, y, z) and its extent in y and z.
    first: [usize; 3],
    ny: usize,
    nz: usize,
    /// `(local cell index, d² bits << 32 | dense index)` of every kept cell, ascending local
    /// index `(x · ny + y) · nz + z` (C order).
    kept: Vec<(u32, u64)>,
}

impl Slab {
    #[inline]
    fn cell(&self, local: u32) -> [usize; 3] {
        let l = local as usize;
        let (x, r) = (l / (self.ny * self.nz), l % (self.ny * self.nz));
        [self.first[0] + x, self.first[1] + r / self.nz, self.first[2] + r % self.nz]
    }
}

/// One bucketing chunk of the scatter: per slab, the indices of its points that reach it and
/// their bounding box `(lo, hi)`.
type ChunkBuckets = (Vec<Vec<u32>>, Vec<(Vec3A, Vec3A)>);

/// Runs the scatter of the module docs: dense points bucketed by the x slabs they reach, then
/// every slab, in parallel, takes the minima of its points in a dense array over its own
/// bounding box (no atomics, a few MB at a time) and keeps the reached cells.
fn scatter(dense: &[Vec3], grid: &UniformGrid, keep_m: f32) -> Vec<Slab> {
    if keep_m <= 0.0 || !keep_m.is_finite() {
        return Vec::new();
    }
    let dense = &dense[..dense.len().min(u32::MAX as usize - 1)];
    let keep_cells = (keep_m as f64 / grid.cell_m) as f32;
    let keep2 = keep_m * keep_m;
    let slabs = grid.dims[0].div_ceil(SLAB);

    // Bucket the points by slab (a point reaches one or two slabs), chunk by chunk in
    // parallel; a slab's points are its lists of every chunk in turn, ascending index.
    // Each chunk also keeps the bounding box of its points per slab (the slab's y/z box comes
    // from them, without a pass over the slab's points).
    let parts: Vec<ChunkBuckets> = dense
        .par_chunks(BUCKET_CHUNK)
        .enumerate()
        .map(|(c, chunk)| {
            let mut per = vec![Vec::new(); slabs];
            let mut boxes = vec![(Vec3A::INFINITY, Vec3A::NEG_INFINITY); slabs];
            // The x ranges a batch at a time ([`reach_all`], vectorised), the boxes in four-lane
            // registers: one point at a time, the floors were most of this pass.
            let (mut xs, mut lo, mut hi) = ([0f32; BATCH], [0i32; BATCH], [0i32; BATCH]);
            for (b, batch) in chunk.chunks(BATCH).enumerate() {
                let n = batch.len();
                for (x, p) in xs.iter_mut().zip(batch) {
                    *x = p.x;
                }
                reach_all(grid, 0, keep_cells, &xs[..n], &mut lo[..n], &mut hi[..n]);
                for (j, p) in batch.iter().enumerate() {
                    if !p.is_finite() || lo[j] > hi[j] {
                        continue;
                    }
                    let (i, q) = ((c * BUCKET_CHUNK + b * BATCH + j) as u32, Vec3A::from(*p));
                    for s in lo[j] as usize / SLAB..=hi[j] as usize / SLAB {
                        per[s].push(i);
                        boxes[s] = (boxes[s].0.min(q), boxes[s].1.max(q));
                    }
                }
            }
            (per, boxes)
        })
        .collect();

    // One task per slab (`with_max_len(1)`): the slabs through the middle of the hair hold most
    // of its points, and a thread left with a run of them would finish alone (measured: the
    // last 0.5 s of a DiffLocks-size cloud on one core while the other branch was done).
    (0..slabs)
        .into_par_iter()
        .with_max_len(1)
        .filter(|&s| parts.iter().any(|(per, _)| !per[s].is_empty()))
        .map(|s| {
            let x0 = s * SLAB;
            let nx = SLAB.min(grid.dims[0] - x0);
            // The slab's y/z box: the reach of its points' bounding box.
            let (lo, hi) = parts
                .iter()
                .fold((Vec3A::INFINITY, Vec3A::NEG_INFINITY), |(lo, hi), (_, b)| (lo.min(b[s].0), hi.max(b[s].1)));
            let range = |a: usize| {
                let l = grid.reach_axis(lo[a], a, keep_cells).map_or(0, |r| r[0]);
                let h = grid.reach_axis(hi[a], a, keep_cells).map_or(grid.dims[a] - 1, |r| r[1]);
                [l, h.max(l)]
            };
            let (ry, rz) = (range(1), range(2));
            let (ny, nz) = (ry[1] - ry[0] + 1, rz[1] - rz[0] + 1);
            let mut cells = vec![EMPTY; nx * ny * nz];
            let mut ez: Vec<f32> = Vec::with_capacity(8);
            let plane = ny * nz;
            let mut batch = Batch::new();
            #[cfg(target_arch = "x86_64")]
            let avx2 = is_x86_feature_detected!("avx2");
            let mut take = |batch: &mut Batch| {
                batch.reach(grid, keep_cells);
                for j in 0..batch.ids.len() {
                    let (i, p, r) = batch.get(j);
                    let Some(r) = r else { continue };
                    // Per-axis squared offsets: `(ex + ey) + ez` is exactly [`centre_distance2`].
                    let sq = |a: usize, c: usize| {
                        let d = grid.centres[a][c] - p[a];
                        d * d
                    };
                    // The usual case at the defaults (ε_d one cell): two cells per axis, all in
                    // this slab; the same sums, without the loops' bounds and the skipped rows.
                    if r.iter().all(|a| a[1] == a[0] + 1) && r[0][0] >= x0 && r[0][1] < x0 + nx {
                        let pair = |a: usize| [sq(a, r[a][0]), sq(a, r[a][1])];
                        let e = [pair(0), pair(1), pair(2)];
                        let base = ((r[0][0] - x0) * ny + (r[1][0] - ry[0])) * nz + r[2][0] - rz[0];
                        let rows = [base, base + nz, base + plane, base + plane + nz];
                        #[cfg(target_arch = "x86_64")]
                        if avx2 {
                            // SAFETY: AVX2 is there (checked above).
                            unsafe { offer8_avx2(&mut cells, rows, e, keep2, i) };
                            continue;
                        }
                        offer8(&mut cells, rows, e, keep2, i);
                        continue;
                    }
                    // The z offsets once per point; each (x, y) row of cells is one slice.
                    let (z0, z1) = (r[2][0], r[2][1]);
                    ez.clear();
                    ez.extend((z0..=z1).map(|ck| sq(2, ck)));
                    for ci in r[0][0].max(x0)..=r[0][1].min(x0 + nx - 1) {
                        let ex = sq(0, ci);
                        for cj in r[1][0]..=r[1][1] {
                            let exy = ex + sq(1, cj);
                            if exy >= keep2 {
                                continue;
                            }
                            let base = ((ci - x0) * ny + (cj - ry[0])) * nz + z0 - rz[0];
                            for (slot, &e) in cells[base..base + ez.len()].iter_mut().zip(&ez) {
                                offer(slot, exy + e, keep2, i);
                            }
                        }
                    }
                }
                batch.clear();
            };
            // A slab's members lie scattered over the dense cloud: each point is fetched
            // `GATHER_PREFETCH` members ahead (5–7 % of the scatter's time).
            for list in parts.iter().map(|(per, _)| &per[s]) {
                for (k, &i) in list.iter().enumerate() {
                    if let Some(&ahead) = list.get(k + GATHER_PREFETCH) {
                        prefetch(&dense[ahead as usize]);
                    }
                    if batch.push(i, dense[i as usize]) {
                        take(&mut batch);
                    }
                }
            }
            take(&mut batch);
            let kept = cells.iter().enumerate().filter(|(_, &v)| v != EMPTY).map(|(l, &v)| (l as u32, v)).collect();
            Slab { first: [x0, ry[0], rz[0]], ny, nz, kept }
        })
        .collect()
}

/// Fills one output element per kept cell, in C order, slabs in parallel.
/// `extra` more rows of room are reserved at once (growing the ~90 MB cloud later would copy it).
fn emit_all<T: Send + Copy + Default>(
    slabs: &[Slab],
    extra: usize,
    make: impl Fn([usize; 3], u32, f32) -> T + Sync,
) -> Vec<T> {
    let total: usize = slabs.iter().map(|s| s.kept.len()).sum();
    let mut out = Vec::with_capacity(total + extra);
    out.resize(total, T::default());
    let mut parts = Vec::with_capacity(slabs.len());
    let mut rest = out.as_mut_slice();
    for s in slabs {
        let (head, tail) = rest.split_at_mut(s.kept.len());
        parts.push(head);
        rest = tail;
    }
    parts.into_par_iter().zip(slabs.par_iter()).with_max_len(1).for_each(|(part, slab)| {
        for (o, &(l, v)) in part.iter_mut().zip(&slab.kept) {
            *o = make(slab.cell(l), v as u32, f32::from_bits((v >> 32) as u32));
        }
    });
    out
}

/// Every kept cell and its nearest dense point: `(cell, dense index, d²)` in C order of the
/// cell index. Dense points that are not finite, and those past index `u32::MAX − 1`, are
/// ignored. This is the scatter of the module docs.
pub fn nearest_within(dense: &[Vec3], grid: &UniformGrid, keep_m: f32) -> Vec<([usize; 3], u32, f32)> {
    let slabs = scatter(dense, grid, keep_m);
    emit_all(&slabs, 0, |c, i, d2| (c, i, d2))
}

/// The hair cells of the uniform cloud, as the scatter left them (slab by slab): rows are
/// made from them on demand, all of them ([`HairCells::rows`]) or only those a tuple stores
/// ([`HairCells::row`]; 0.5 M of the 3.1 M of a DiffLocks-size hairstyle at the defaults).
pub struct HairCells<'a> {
    dense: &'a DensePoints,
    grid: Option<UniformGrid>,
    slabs: Vec<Slab>,
    /// Row of the first kept cell of each slab, then the number of rows.
    starts: Vec<usize>,
}

impl<'a> HairCells<'a> {
    /// The kept cells of [`uniform_hair_points`]; an unusable grid or `keep_m` gives none.
    pub fn new(dense: &'a DensePoints, box_min: Vec3, box_max: Vec3, cell_m: f32, keep_m: f32) -> Self {
        let grid = UniformGrid::new(box_min, box_max, cell_m);
        let slabs = grid.as_ref().map_or_else(Vec::new, |g| scatter(&dense.positions, g, keep_m));
        let mut starts = Vec::with_capacity(slabs.len() + 1);
        starts.push(0);
        for s in &slabs {
            starts.push(starts[starts.len() - 1] + s.kept.len());
        }
        Self { dense, grid, slabs, starts }
    }

    /// Number of kept cells (hair rows).
    pub fn len(&self) -> usize {
        self.starts[self.starts.len() - 1]
    }

    /// True without a kept cell.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Row `i` of [`uniform_hair_points`] (C order of the cells). Panics when `i ≥ len()`,
    /// like slice indexing.
    pub fn row(&self, i: usize) -> [f32; 7] {
        assert!(i < self.len(), "hair row {i} of {}", self.len());
        let s = self.starts.partition_point(|&start| start <= i) - 1;
        let (l, v) = self.slabs[s].kept[i - self.starts[s]];
        let grid = self.grid.as_ref().expect("cells come from a grid");
        row(grid, self.slabs[s].cell(l), self.dense.tangent(v as u32 as usize))
    }

    /// Every row, in order, with room for `extra` more.
    pub fn rows(&self, extra: usize) -> Vec<[f32; 7]> {
        match &self.grid {
            Some(grid) => emit_all(&self.slabs, extra, |c, i, _| row(grid, c, self.dense.tangent(i as usize))),
            None => Vec::with_capacity(extra),
        }
    }

    /// Rows `picks` of [`uniform_cloud`] with these cells and `bust`: the hair rows, then the
    /// bust rows, made only for the picked ones (in parallel).
    pub fn picked_rows(&self, bust: &[Vec3], picks: &[u32]) -> Vec<[f32; 7]> {
        let hair = self.len();
        picks
            .par_iter()
            .map(|&i| match (i as usize).checked_sub(hair) {
                None => self.row(i as usize),
                Some(b) => bust_row(bust[b]),
            })
            .collect()
    }
}

/// Row `[x, y, z, 0, 0, 0, 0]` of a bust sample.
#[inline]
fn bust_row(p: Vec3) -> [f32; 7] {
    [p.x, p.y, p.z, 0.0, 0.0, 0.0, 0.0]
}

/// Row `[x, y, z, tx, ty, tz, 1.0]` of a kept cell.
#[inline]
fn row(grid: &UniformGrid, c: [usize; 3], t: Vec3) -> [f32; 7] {
    let p = grid.centre(c);
    [p.x, p.y, p.z, t.x, t.y, t.z, 1.0]
}

/// The hair rows of the uniform cloud: every cell centre of the `cell_m` grid over
/// `[box_min, box_max]` whose nearest dense point is closer than `keep_m`, with that point's
/// tangent, rows `[x, y, z, tx, ty, tz, 1.0]` in C order of the cell index. Exactly the peer's
/// rule (see the module docs for why the scatter gives the same cells); an unusable grid or
/// `keep_m` gives no rows.
pub fn uniform_hair_points(
    dense: &DensePoints,
    box_min: Vec3,
    box_max: Vec3,
    cell_m: f32,
    keep_m: f32,
) -> Vec<[f32; 7]> {
    uniform_cloud(dense, box_min, box_max, cell_m, keep_m, &[]).0
}

/// The whole uniform cloud of a tuple: [`uniform_hair_points`], then the `bust` samples as rows
/// `[x, y, z, 0, 0, 0, 0]`, in one allocation; also the number of hair rows.
pub fn uniform_cloud(
    dense: &DensePoints,
    box_min: Vec3,
    box_max: Vec3,
    cell_m: f32,
    keep_m: f32,
    bust: &[Vec3],
) -> (Vec<[f32; 7]>, usize) {
    let mut rows = HairCells::new(dense, box_min, box_max, cell_m, keep_m).rows(bust.len());
    let hair = rows.len();
    rows.extend(bust.iter().map(|&p| bust_row(p)));
    (rows, hair)
}

/// The candidate cells of the peer: cells holding a dense point (clipped into the grid),
/// dilated `reach = ceil(keep/cell)` times with the 3×3×3 structure; C-order keys, sorted.
pub fn candidate_cells(dense: &[Vec3], grid: &UniformGrid, keep_m: f32) -> Vec<[usize; 3]> {
    let reach = (keep_m as f64 / grid.cell_m).ceil().max(0.0) as usize;
    let mut cells: Vec<[usize; 3]> =
        dense.par_iter().filter(|p| p.is_finite()).map(|p| grid.clipped_cell(*p)).collect();
    let order = |a: &[usize; 3], b: &[usize; 3]| grid.key(*a).cmp(&grid.key(*b));
    cells.par_sort_unstable_by(order);
    cells.dedup();
    for _ in 0..reach {
        let mut next: Vec<[usize; 3]> = cells
            .par_iter()
            .flat_map_iter(|c| {
                let lo = |a: usize| c[a].saturating_sub(1);
                let hi = |a: usize| (c[a] + 1).min(grid.dims[a] - 1);
                let (x, y, z) = ((lo(0), hi(0)), (lo(1), hi(1)), (lo(2), hi(2)));
                (x.0..=x.1).flat_map(move |i| (y.0..=y.1).flat_map(move |j| (z.0..=z.1).map(move |k| [i, j, k])))
            })
            .collect();
        next.par_sort_unstable_by(order);
        next.dedup();
        cells = next;
    }
    cells
}

/// The literal peer algorithm: [`candidate_cells`], then the nearest dense point of every
/// candidate centre by `nearest` (the index of the nearest finite point of
/// `dense.positions`; tests and the benchmark pass a kiddo `ImmutableKdTree`, a
/// dev-dependency), kept when [`centre_distance2`] `< keep²`. Same rows as
/// [`uniform_hair_points`] (up to the tangent on exact distance ties); the oracle and the
/// baseline of the benchmark.
pub fn uniform_hair_points_by_candidates(
    dense: &DensePoints,
    box_min: Vec3,
    box_max: Vec3,
    cell_m: f32,
    keep_m: f32,
    nearest: &(dyn Fn(Vec3) -> Option<usize> + Sync),
) -> Vec<[f32; 7]> {
    let Some(grid) = UniformGrid::new(box_min, box_max, cell_m) else { return Vec::new() };
    if keep_m <= 0.0 || !keep_m.is_finite() || dense.is_empty() {
        return Vec::new();
    }
    let keep2 = keep_m * keep_m;
    candidate_cells(&dense.positions, &grid, keep_m)
        .par_iter()
        .filter_map(|&c| {
            let q = grid.centre(c);
            let i = nearest(q)?;
            (centre_distance2(q, dense.positions[i]) < keep2).then(|| row(&grid, c, dense.tangent(i)))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use kiddo::{ImmutableKdTree, SquaredEuclidean};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_dense(n: usize, lo: Vec3, hi: Vec3, seed: u64) -> DensePoints {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let positions: Vec<Vec3> = (0..n)
            .map(|_| {
                Vec3::new(rng.random_range(lo.x..hi.x), rng.random_range(lo.y..hi.y), rng.random_range(lo.z..hi.z))
            })
            .collect();
        let tangents = positions.iter().map(|p| (*p - lo).normalize_or_zero()).collect();
        DensePoints::with_tangents(positions, tangents)
    }

    #[test]
    #[cfg(target_arch = "x86_64")]
    fn avx2_offers_are_the_portable_offers_bit_for_bit() {
        if !is_x86_feature_detected!("avx2") {
            return;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let (nz, plane) = (5, 15);
        let (mut a, mut b) = (vec![EMPTY; 40], vec![EMPTY; 40]);
        for round in 0..20_000u32 {
            let base = rng.random_range(0..=40 - plane - nz - 2);
            let rows = [base, base + nz, base + plane, base + plane + nz];
            // Offsets around `keep2 = 1` (about half the cells in), some repeated: equal
            // distances of another index test the ties.
            let e: [[f32; 2]; 3] = std::array::from_fn(|_| {
                std::array::from_fn(|_| if rng.random_bool(0.1) { 0.25 } else { rng.random_range(0.0..0.6f32) })
            });
            let i = rng.random_range(0..1000) | round << 10;
            offer8(&mut a, rows, e, 1.0, i);
            // SAFETY: AVX2 is there (checked above).
            unsafe { offer8_avx2(&mut b, rows, e, 1.0, i) };
            assert_eq!(a, b, "round {round}");
        }
        assert!(a.iter().any(|&v| v != EMPTY) && a.iter().filter(|&&v| v == EMPTY).count() < 40);
    }

    /// Linear scan: nearest dense point (lowest index on ties) and its d².
    fn linear_nearest(q: Vec3, pts: &[Vec3]) -> (usize, f32) {
        let mut best = (usize::MAX, f32::INFINITY);
        for (i, p) in pts.iter().enumerate() {
            let d = centre_distance2(q, *p);
            if d < best.1 {
                best = (i, d);
            }
        }
        best
    }

    fn all_cells(grid: &UniformGrid) -> impl Iterator<Item = [usize; 3]> + '_ {
        (0..grid.dims[0])
            .flat_map(move |i| (0..grid.dims[1]).flat_map(move |j| (0..grid.dims[2]).map(move |k| [i, j, k])))
    }

    #[test]
    fn batched_reach_is_reach_axis() {
        let grid = UniformGrid::new(Vec3::new(-0.25, 0.5, -1.0), Vec3::new(0.35, 1.4, 0.2), 0.002).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for keep_m in [0.002f32, 0.0005, 0.0071] {
            let keep_cells = (keep_m as f64 / grid.cell_m) as f32;
            let mut batch = Batch::new();
            // Inside, near the faces, far outside, and on cell boundaries.
            for k in 0..4000u32 {
                let p = Vec3::from_array(std::array::from_fn(|a| {
                    let (lo, hi) = (grid.origin[a] as f32, grid.centres[a][grid.dims[a] - 1] + 0.001);
                    match k % 4 {
                        0 => rng.random_range(lo..hi),
                        1 => rng.random_range(lo - 0.01..lo + 0.01),
                        2 => rng.random_range(-1e9f32..1e9),
                        _ => lo + rng.random_range(0..grid.dims[a] as u32) as f32 * 0.002,
                    }
                }));
                if batch.push(k, p) || k == 3999 {
                    batch.reach(&grid, keep_cells);
                    for j in 0..batch.ids.len() {
                        let (_, p, got) = batch.get(j);
                        let want: Option<[[usize; 2]; 3]> = (|| {
                            Some([
                                grid.reach_axis(p.x, 0, keep_cells)?,
                                grid.reach_axis(p.y, 1, keep_cells)?,
                                grid.reach_axis(p.z, 2, keep_cells)?,
                            ])
                        })();
                        assert_eq!(got, want, "{p:?}, keep {keep_m}");
                    }
                    batch.clear();
                }
            }
        }
    }

    #[test]
    fn scatter_equals_a_linear_scan_on_every_cell() {
        // Points spill past the box on every side: clipping and out-of-box reach.
        let (lo, hi) = (Vec3::new(-0.02, 0.0, 0.01), Vec3::new(0.03, 0.04, 0.05));
        let dense = random_dense(3000, lo - 0.004, hi + 0.004, 1);
        for (cell, keep) in [(0.002f32, 0.002f32), (0.002, 0.0013), (0.0015, 0.0035), (0.003, 0.001)] {
            let grid = UniformGrid::new(lo, hi, cell).unwrap();
            let got = nearest_within(&dense.positions, &grid, keep);
            let mut expect = Vec::new();
            for c in all_cells(&grid) {
                let (i, d) = linear_nearest(grid.centre(c), &dense.positions);
                if d < keep * keep {
                    expect.push((c, i as u32, d));
                }
            }
            assert_eq!(got, expect, "cell {cell}, keep {keep}");
            // C order.
            assert!(got.windows(2).all(|w| grid.key(w[0].0) < grid.key(w[1].0)));
        }
    }

    #[test]
    fn kiddo_nearest_equals_a_linear_scan() {
        let dense = random_dense(5000, Vec3::ZERO, Vec3::ONE, 2);
        let pts: Vec<[f32; 3]> = dense.positions.iter().map(|p| p.to_array()).collect();
        let tree = ImmutableKdTree::<f32, 3>::new_from_slice(&pts).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..5000 {
            let q = Vec3::new(rng.random_range(-0.5..1.5), rng.random_range(-0.5..1.5), rng.random_range(-0.5..1.5));
            let nn = tree.query(&q.to_array()).nearest_one::<SquaredEuclidean<f32>>().execute();
            let (_, d) = linear_nearest(q, &dense.positions);
            assert!((centre_distance2(q, dense.positions[nn.item as usize]) - d).abs() <= 1e-6 * d.max(1e-12), "{q}");
        }
    }

    #[test]
    fn the_cloud_is_the_hair_rows_then_the_bust_rows() {
        let (lo, hi) = (Vec3::new(-0.05, 1.0, -0.05), Vec3::new(0.05, 1.1, 0.06));
        let dense = random_dense(5_000, lo + 0.01, hi - 0.01, 5);
        let bust = [Vec3::new(0.0, 1.05, 0.0), Vec3::new(0.01, 1.02, -0.01)];
        let hair = uniform_hair_points(&dense, lo, hi, 0.002, 0.002);
        let (rows, n) = uniform_cloud(&dense, lo, hi, 0.002, 0.002, &bust);
        assert_eq!(n, hair.len());
        assert_eq!(rows[..n], hair[..]);
        assert_eq!(rows[n..], [[0.0, 1.05, 0.0, 0.0, 0.0, 0.0, 0.0], [0.01, 1.02, -0.01, 0.0, 0.0, 0.0, 0.0]]);
        // An unusable grid keeps the bust rows.
        assert_eq!(uniform_cloud(&dense, lo, hi, 0.0, 0.002, &bust).0.len(), 2);
        // Rows made one at a time are the rows in order (several slabs: 50 cells along x).
        let cells = HairCells::new(&dense, lo, hi, 0.002, 0.002);
        assert!(cells.slabs.len() > 3, "{} slabs", cells.slabs.len());
        assert_eq!(cells.len(), n);
        assert_eq!((0..n).map(|i| cells.row(i)).collect::<Vec<_>>(), hair);
        assert!(HairCells::new(&dense, lo, hi, 0.0, 0.002).is_empty());
        assert!(std::panic::catch_unwind(|| cells.row(n)).is_err(), "a row past the end");
        let picks = [n as u32 + 1, 0, (n - 1) as u32, n as u32, 7];
        assert_eq!(cells.picked_rows(&bust, &picks), picks.map(|i| rows[i as usize]));
    }

    #[test]
    fn a_grid_too_long_for_the_batched_floors_gives_the_same_rows() {
        // 2²³ cells or more along x take the point-by-point floors in both passes: 10⁷ cells
        // of 0.1 µm, the points in a thin bar around x = 0, where f32 resolves them.
        let (lo, hi) = (Vec3::new(-0.5, 0.0, 0.0), Vec3::new(0.5, 4e-7, 4e-7));
        let (cell, keep) = (1e-7, 1.5e-7);
        assert!(UniformGrid::new(lo, hi, cell).is_some_and(|g| ReachAxis::of(&g, 0, keep / cell).is_none()));
        let dense = random_dense(300, Vec3::new(-2e-5, 0.0, 0.0), Vec3::new(2e-5, 4e-7, 4e-7), 11);
        let rows = uniform_hair_points(&dense, lo, hi, cell, keep);
        assert!(rows.len() > 100, "{} rows", rows.len());
        assert_eq!(rows, kdtree_rows(&dense, lo, hi, cell, keep));
        // 2³¹ cells or more along an axis (under 2⁴⁰ in all): no grid, so no rows.
        assert!(UniformGrid::new(lo, Vec3::new(0.5, 1e-10, 1e-10), 1e-10).is_none());
        assert!(uniform_hair_points(&dense, lo, Vec3::new(0.5, 1e-10, 1e-10), 1e-10, 1e-10).is_empty());
    }

    /// The peer's algorithm with kiddo's kd-tree as the nearest-neighbour oracle.
    fn kdtree_rows(dense: &DensePoints, lo: Vec3, hi: Vec3, cell_m: f32, keep_m: f32) -> Vec<[f32; 7]> {
        let finite: Vec<usize> = (0..dense.len()).filter(|&i| dense.positions[i].is_finite()).collect();
        if finite.is_empty() {
            return Vec::new();
        }
        let pts: Vec<[f32; 3]> = finite.iter().map(|&i| dense.positions[i].to_array()).collect();
        let tree = ImmutableKdTree::<f32, 3>::new_from_slice(&pts).expect("tree");
        let nearest = |q: Vec3| {
            Some(finite[tree.query(&q.to_array()).nearest_one::<SquaredEuclidean<f32>>().execute().item as usize])
        };
        uniform_hair_points_by_candidates(dense, lo, hi, cell_m, keep_m, &nearest)
    }

    #[test]
    fn scatter_and_kdtree_give_the_same_rows_and_candidates_cover_them() {
        let (lo, hi) = (Vec3::new(-0.05, 1.0, -0.05), Vec3::new(0.05, 1.1, 0.06));
        let dense = random_dense(20_000, lo + 0.01, hi - 0.01, 4);
        let fast = uniform_hair_points(&dense, lo, hi, 0.002, 0.002);
        let slow = kdtree_rows(&dense, lo, hi, 0.002, 0.002);
        assert!(!fast.is_empty());
        assert_eq!(fast, slow);
        let grid = UniformGrid::new(lo, hi, 0.002).unwrap();
        let cand = candidate_cells(&dense.positions, &grid, 0.002);
        assert!(cand.len() > fast.len());
        // Kept rows satisfy the rule exactly (a linear scan over all dense points).
        for r in fast.iter().step_by(7) {
            let (i, d) = linear_nearest(Vec3::new(r[0], r[1], r[2]), &dense.positions);
            assert!(d < 0.002 * 0.002);
            assert_eq!(&r[3..6], &dense.tangent(i).to_array());
        }
    }

    #[test]
    fn a_straight_line_keeps_the_cells_within_keep_of_it() {
        // Box [0, 20 mm]³ of 1 mm cells, a line along x through the cell corners at
        // y = z = 10 mm, running past both ends of the box, sampled every 0.01 mm. Centre
        // offsets from the line are (±0.5, ±0.5) → 0.71 mm, (±1.5, ±0.5) → 1.58 mm,
        // (±1.5, ±1.5) → 2.12 mm, (±2.5, ±0.5) → 2.55 mm: per x cell, 4 cells within 1.5 mm,
        // 12 within 2 mm and 16 within 2.2 mm.
        let positions: Vec<Vec3> = (0..2600).map(|s| Vec3::new(-0.003 + s as f32 * 1e-5, 0.01, 0.01)).collect();
        let dense = DensePoints::with_tangents(positions.clone(), vec![Vec3::X; positions.len()]);
        let (lo, hi) = (Vec3::ZERO, Vec3::splat(0.02));
        for (keep, per_x) in [(0.0015f32, 4usize), (0.002, 12), (0.0022, 16)] {
            let rows = uniform_hair_points(&dense, lo, hi, 0.001, keep);
            assert_eq!(rows.len(), 20 * per_x, "keep {keep}");
            assert!(rows.iter().all(|r| r[3..7] == [1.0, 0.0, 0.0, 1.0]));
            assert_eq!(kdtree_rows(&dense, lo, hi, 0.001, keep).len(), 20 * per_x);
        }
    }

    #[test]
    fn grid_dims_and_degenerate_inputs() {
        let g = UniformGrid::new(Vec3::new(-0.30, 1.00, -0.30), Vec3::new(0.30, 2.00, 0.35), 0.002).unwrap();
        assert_eq!(g.dims, [300, 500, 325]);
        assert!((g.centre([0, 0, 0]) - Vec3::new(-0.299, 1.001, -0.299)).length() < 1e-6);
        assert!(UniformGrid::new(Vec3::ZERO, Vec3::ONE, 0.0).is_none());
        assert!(UniformGrid::new(Vec3::ONE, Vec3::ZERO, 0.1).is_none());
        let dense = DensePoints::with_tangents(vec![Vec3::NAN, Vec3::splat(0.5)], vec![Vec3::X, Vec3::Y]);
        let rows = uniform_hair_points(&dense, Vec3::ZERO, Vec3::ONE, 0.1, 0.1);
        // The centre (0.55, 0.55, 0.55) etc.: the 8 cells around (0.5, 0.5, 0.5) at 0.087.
        assert_eq!(rows.len(), 8);
        assert!(uniform_hair_points(&dense, Vec3::ZERO, Vec3::ONE, 0.1, 0.0).is_empty());
        assert!(uniform_hair_points(&DensePoints::default(), Vec3::ZERO, Vec3::ONE, 0.1, 0.1).is_empty());
        let nan = DensePoints::with_tangents(vec![Vec3::NAN; 3], vec![Vec3::X; 3]);
        assert!(kdtree_rows(&nan, Vec3::ZERO, Vec3::ONE, 0.1, 0.1).is_empty());
        // A position without a tangent is left out rather than read past the tangents.
        let short = DensePoints::with_tangents(vec![Vec3::splat(0.5); 2], vec![Vec3::Y]);
        assert_eq!(uniform_hair_points(&short, Vec3::ZERO, Vec3::ONE, 0.1, 0.1).len(), 8);
    }
}
