//! Exact nearest-point search in the cells of a Morton grid, for the queries that lie among
//! the points.
//!
//! The labeller's queries are mostly close to the dense hair points: the jittered hair points
//! lie within a few millimetres of one, the near-surface ones within a centimetre or two. For
//! those, the tree descent of [`crate::labels::PointTree`] (eight levels over 4 M points, ~30
//! box groups per query) costs more than the search itself. The tree's points are sorted along
//! a Morton curve of 1024 steps per axis, so the points of each coarser Morton cell (2^k per
//! axis) are already one run of slots: [`MortonCells`] only records where each cell's run
//! starts (4 bytes per cell, ~2 M cells, built in one pass over the sorted codes), and answers
//! a query from the cells around its own: ring 0 (its cell), ring 1 (the 26 around), ring 2,
//! skipping cells farther than the best point so far. After ring `r` every point not yet
//! looked at lies outside the `(2r + 1)³` block, at least the distance from the query to the
//! block's faces (faces on the grid's border do not count: nothing lies beyond them); once the
//! best distance is below that, the answer is certain. Otherwise (and for queries outside the
//! grid) the search says so and the caller descends the tree, starting from the best found.
//!
//! **Exact**: the answer is the point with the smallest `(d², index)`, `d²` in f32 by
//! [`crate::labels::distance2`], the rule of the tree. Cell distances and the block's certain
//! radius are computed with margins far above f32 rounding (a point's cell comes from its f32
//! Morton coordinate and may sit a few ulps outside its geometric cell), so a skipped cell or
//! an unvisited point can never hold the answer or a tie.

use std::ops::Range;

use hairtool_geometry::spatial::spread21;

use crate::labels::Found;

/// Rings of cells searched before giving up (ring 2: the 5³ block).
const MAX_RING: i64 = 2;

/// About this many cells per point (~2 points per cell; real hair fills a fifth to a tenth
/// of its bounding box, so ~10 per occupied cell).
const CELLS_PER_POINT: f64 = 0.5;

/// Most Morton bits per axis of the cells (2²¹ cells, an 8 MB start table).
const MAX_CELL_BITS: u32 = 7;

/// Widening of every cell (in cell widths) against rounding of the Morton coordinates.
const CELL_SLACK: f32 = 1e-3;

/// Relative margin on squared distances (f32 rounding of `(dx² + dy²) + dz²` is ~1e-7).
const D2_SLACK: f32 = 1e-5;

/// Where each Morton cell's points start in a Morton-sorted point array (see the module docs).
#[derive(Debug, Clone)]
pub struct MortonCells {
    /// Cells per axis: `1 << bits`.
    bits: u32,
    /// Fine Morton steps per cell: `1 << shift`, with `bits + shift` the fine bits per axis.
    shift: u32,
    /// The fine Morton coordinate of `p` on axis `a` is `(p[a] − lo[a]) · scale[a]`.
    lo: [f32; 3],
    scale: [f32; 3],
    /// Cell width per axis, metres.
    width: [f32; 3],
    /// Points of cell with Morton code `m` are slots `start[m]..start[m + 1]`.
    start: Vec<u32>,
}

impl MortonCells {
    /// The cells over `codes`, the fine Morton codes (`fine_bits` per axis, ascending) of the
    /// sorted points, whose fine coordinates are `(p − lo) · scale` clamped to
    /// `[0, 2^fine_bits − 1]`. `None` without points.
    pub fn new(
        codes: impl ExactSizeIterator<Item = u64>,
        fine_bits: u32,
        lo: [f32; 3],
        scale: [f32; 3],
    ) -> Option<Self> {
        let n = codes.len();
        if n == 0 || n >= u32::MAX as usize || !lo.iter().chain(&scale).all(|v| v.is_finite()) {
            return None;
        }
        let wanted = (n as f64 * CELLS_PER_POINT).max(1.0).log2() / 3.0;
        let bits = (wanted.round() as u32).clamp(1, MAX_CELL_BITS.min(fine_bits));
        let shift = fine_bits - bits;
        let cells = 1usize << (3 * bits);
        let mut start = vec![0u32; cells + 1];
        let mut next = 0usize;
        for (s, code) in codes.enumerate() {
            let m = (code >> (3 * shift)) as usize;
            while next <= m.min(cells - 1) {
                start[next] = s as u32;
                next += 1;
            }
        }
        for v in &mut start[next..] {
            *v = n as u32;
        }
        let width = std::array::from_fn(|a| (1u32 << shift) as f32 / scale[a]);
        Some(Self { bits, shift, lo, scale, width, start })
    }

    /// The last cell coordinate on every axis.
    #[inline]
    fn last(&self) -> i64 {
        (1i64 << self.bits) - 1
    }

    /// The cell coordinates of `q`, `None` outside the grid.
    #[inline]
    fn cell_of(&self, q: [f32; 3]) -> Option<[i64; 3]> {
        let top = (1u32 << (self.bits + self.shift)) as f32;
        let mut c = [0i64; 3];
        for a in 0..3 {
            let g = (q[a] - self.lo[a]) * self.scale[a];
            if !(0.0..top).contains(&g) {
                return None;
            }
            c[a] = ((g as u32) >> self.shift) as i64;
        }
        Some(c)
    }

    /// The near face of cell row `c` on axis `a`, widened by the slack.
    #[inline]
    fn face(&self, a: usize, c: i64, upper: bool) -> f32 {
        let k = if upper { (c + 1) as f32 + CELL_SLACK } else { c as f32 - CELL_SLACK };
        self.lo[a] + k * self.width[a]
    }

    /// The gap from `v` to cell row `c` along axis `a` (0 inside).
    #[inline]
    fn gap(&self, v: f32, a: usize, c: i64) -> f32 {
        (self.face(a, c, false) - v).max(v - self.face(a, c, true)).max(0.0)
    }

    /// Improves `best` (the smallest `(d², index)` so far, from anywhere) with the points near
    /// `q`; `scan(slots, best)` offers the sorted points in `slots` that may beat `best` (it
    /// may skip any that cannot, e.g. by their bounding box). True when `best` is
    /// then certainly the nearest point, false when the caller must look further (the query
    /// lies outside the grid, or no point is near enough).
    pub fn search(&self, q: [f32; 3], best: &mut Found, mut scan: impl FnMut(Range<usize>, &mut Found)) -> bool {
        let Some(c) = self.cell_of(q) else { return false };
        let last = self.last();
        for r in 0..=MAX_RING {
            self.scan_ring(q, c, r, best, &mut scan);
            // Points not looked at lie outside the block c ± r: at least this far.
            let mut radius = f32::INFINITY;
            for a in 0..3 {
                if c[a] - r > 0 {
                    radius = radius.min(q[a] - self.face(a, c[a] - r, false));
                }
                if c[a] + r < last {
                    radius = radius.min(self.face(a, c[a] + r, true) - q[a]);
                }
            }
            if radius == f32::INFINITY || (radius > 0.0 && best.d2 < radius * radius * (1.0 - D2_SLACK)) {
                return true;
            }
        }
        false
    }

    /// Offers every point of the cells at Chebyshev distance `r` from cell `c` that may beat
    /// `best` (cells farther than `best` are skipped).
    fn scan_ring(
        &self,
        q: [f32; 3],
        c: [i64; 3],
        r: i64,
        best: &mut Found,
        scan: &mut impl FnMut(Range<usize>, &mut Found),
    ) {
        let last = self.last();
        let clip = |a: usize| ((c[a] - r).max(0), (c[a] + r).min(last));
        let ((x0, x1), (y0, y1), (z0, z1)) = (clip(0), clip(1), clip(2));
        let far = |g2: f32, best: &Found| g2 * (1.0 - D2_SLACK) > best.d2;
        for x in x0..=x1 {
            let gx = self.gap(q[0], 0, x);
            let gx2 = gx * gx;
            if far(gx2, best) {
                continue;
            }
            let mx = spread21(x as u64);
            for y in y0..=y1 {
                let gy = self.gap(q[1], 1, y);
                let gxy = gx2 + gy * gy;
                if far(gxy, best) {
                    continue;
                }
                // The Morton code of (x, y, z), its x and y bits spread once per row.
                let mxy = mx | spread21(y as u64) << 1;
                let on_shell = (x - c[0]).abs() == r || (y - c[1]).abs() == r;
                let mut visit = |z: i64| {
                    let gz = self.gap(q[2], 2, z);
                    if far(gxy + gz * gz, best) {
                        return;
                    }
                    let m = (mxy | spread21(z as u64) << 2) as usize;
                    scan(self.start[m] as usize..self.start[m + 1] as usize, best);
                };
                if on_shell {
                    for z in z0..=z1 {
                        visit(z);
                    }
                } else {
                    // Inside the shell in x and y (so r > 0): only the two z ends are at
                    // distance r.
                    if c[2] - r >= 0 {
                        visit(c[2] - r);
                    }
                    if c[2] + r <= last {
                        visit(c[2] + r);
                    }
                }
            }
        }
    }
}
