//! Binary morphology on a bit-packed 3D voxel grid: dilation, erosion, closing and hole
//! filling with the 6-neighbourhood (`scipy.ndimage.generate_binary_structure(3, 1)`), and the
//! conversion to a field for [`crate::marching_cubes::marching_cubes`].
//!
//! Semantics follow `scipy.ndimage`:
//!
//! * [`VoxelGrid::dilate`] / [`VoxelGrid::erode`] with `iterations = n` are `binary_dilation` /
//!   `binary_erosion` with the default `border_value = 0`: voxels beyond the grid count as
//!   empty, so erosion clears everything within `n` voxels of the border;
//! * [`VoxelGrid::close`] is the closing of the set on an unbounded grid (dilate `n` times,
//!   erode `n` times, computed on a copy padded by `n` empty voxels, so the border never cuts
//!   it). It equals `binary_closing(structure, iterations=n)` whenever no set voxel lies within
//!   `n` voxels of the border (scipy's own erosion border effect starts there);
//! * [`VoxelGrid::fill_holes`] is `binary_fill_holes`: empty voxels not 6-connected to the
//!   border (through empty voxels) become set.
//!
//! Storage: one bit per voxel, x fastest, each `(y, z)` row padded to whole `u64` words (the
//! padding bits are always zero). A dilation or erosion step is a handful of word operations
//! per 64 voxels; hole filling propagates the outside along whole rows with carry arithmetic.

use glam::Vec3;
use rayon::prelude::*;

use crate::grid::{GridSpec, ScalarGrid};

/// A 3D boolean grid. Voxel `(i, j, k)` is the cube of side `voxel_m` centred at
/// `origin + (i, j, k) · voxel_m` (the same mapping as [`GridSpec`] nodes).
#[derive(Debug, Clone, PartialEq)]
pub struct VoxelGrid {
    origin: Vec3,
    voxel_m: f32,
    dims: [usize; 3],
    /// Words per `(y, z)` row.
    words: usize,
    bits: Vec<u64>,
}

/// Mask of the valid bits of the last word of a row of `nx` voxels.
fn last_mask(nx: usize) -> u64 {
    match nx % 64 {
        0 => u64::MAX,
        r => (1u64 << r) - 1,
    }
}

/// The 64 bits of `row` starting at bit `start` (bits outside the row read as zero).
#[inline]
fn read_bits(row: &[u64], start: isize) -> u64 {
    if start <= -64 {
        return 0;
    }
    if start < 0 {
        return row.first().map_or(0, |w| w << (-start));
    }
    let (w, b) = ((start / 64) as usize, (start % 64) as u32);
    let lo = row.get(w).map_or(0, |v| v >> b);
    let hi = if b == 0 { 0 } else { row.get(w + 1).map_or(0, |v| v << (64 - b)) };
    lo | hi
}

/// Replaces `seeds` by the union of the runs of `mask` (consecutive set bits along the row)
/// that contain a seed. Runs continue across words; `seeds` outside `mask` are dropped.
fn fill_runs(seeds: &mut [u64], mask: &[u64]) {
    // Towards higher bits: adding the seed bits to the mask carries through the rest of each
    // seeded run; the bits that flip inside the mask are the run from the seed upwards.
    let mut up_carry = 0u64;
    let mut down_carry = 0u64;
    let n = seeds.len();
    let mut down = vec![0u64; n];
    for w in (0..n).rev() {
        // The same on bit-reversed words, from the top word down.
        let (m, x) = (mask[w].reverse_bits(), (seeds[w] & mask[w]).reverse_bits());
        let (t, c1) = m.overflowing_add(x);
        let (sum, c2) = t.overflowing_add(down_carry);
        down[w] = (((sum ^ m) & m) | x).reverse_bits();
        down_carry = (c1 || c2) as u64;
    }
    for w in 0..n {
        let (m, x) = (mask[w], seeds[w] & mask[w]);
        let (t, c1) = m.overflowing_add(x);
        let (sum, c2) = t.overflowing_add(up_carry);
        seeds[w] = ((sum ^ m) & m) | x | down[w];
        up_carry = (c1 || c2) as u64;
    }
}

impl VoxelGrid {
    /// An empty grid of `dims` voxels of side `voxel_m`, voxel (0,0,0) centred at `origin`.
    pub fn new(origin: Vec3, voxel_m: f32, dims: [usize; 3]) -> Self {
        let words = dims[0].div_ceil(64);
        Self { origin, voxel_m, dims, words, bits: vec![0; words * dims[1] * dims[2]] }
    }

    /// An empty grid with one voxel per node of `spec`.
    pub fn from_spec(spec: GridSpec) -> Self {
        Self::new(spec.origin, spec.cell_m, spec.dims)
    }

    /// The voxel centres as a grid of nodes.
    pub fn spec(&self) -> GridSpec {
        GridSpec { origin: self.origin, cell_m: self.voxel_m, dims: self.dims }
    }

    /// Centre of voxel (0, 0, 0).
    pub fn origin(&self) -> Vec3 {
        self.origin
    }

    /// Side of a voxel.
    pub fn voxel_m(&self) -> f32 {
        self.voxel_m
    }

    /// Voxels along x, y, z.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// Number of voxels.
    pub fn len(&self) -> usize {
        self.dims[0] * self.dims[1] * self.dims[2]
    }

    /// True when the grid has no voxels at all (not: no set voxels, see [`Self::count`]).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Number of set voxels.
    pub fn count(&self) -> usize {
        self.bits.iter().map(|w| w.count_ones() as usize).sum()
    }

    #[inline]
    fn row_index(&self, j: usize, k: usize) -> usize {
        (j + self.dims[1] * k) * self.words
    }

    /// Whether voxel `(i, j, k)` is set. Panics when out of range, like slice indexing.
    #[inline]
    pub fn get(&self, i: usize, j: usize, k: usize) -> bool {
        assert!(
            i < self.dims[0] && j < self.dims[1] && k < self.dims[2],
            "voxel ({i},{j},{k}) outside {:?}",
            self.dims
        );
        self.bits[self.row_index(j, k) + i / 64] >> (i % 64) & 1 == 1
    }

    /// Sets or clears voxel `(i, j, k)`. Panics when out of range, like slice indexing.
    #[inline]
    pub fn set(&mut self, i: usize, j: usize, k: usize, value: bool) {
        assert!(
            i < self.dims[0] && j < self.dims[1] && k < self.dims[2],
            "voxel ({i},{j},{k}) outside {:?}",
            self.dims
        );
        let at = self.row_index(j, k) + i / 64;
        let w = &mut self.bits[at];
        let bit = 1u64 << (i % 64);
        if value {
            *w |= bit;
        } else {
            *w &= !bit;
        }
    }

    /// The voxel whose cube contains `p` (`floor` of the position relative to the grid's
    /// lower corner), if inside the grid.
    #[inline]
    pub fn voxel_of(&self, p: Vec3) -> Option<[usize; 3]> {
        let g = (p - self.origin) / self.voxel_m + Vec3::splat(0.5);
        let f = g.floor();
        let ok = |v: f32, n: usize| v >= 0.0 && v < n as f32;
        (ok(f.x, self.dims[0]) && ok(f.y, self.dims[1]) && ok(f.z, self.dims[2])).then_some([
            f.x as usize,
            f.y as usize,
            f.z as usize,
        ])
    }

    /// Sets the voxel containing `p`; returns false (and changes nothing) when `p` is outside.
    pub fn insert_point(&mut self, p: Vec3) -> bool {
        match self.voxel_of(p) {
            Some([i, j, k]) => {
                self.set(i, j, k, true);
                true
            }
            None => false,
        }
    }

    /// Sets every voxel set in `other` (in place). Panics when the dimensions differ.
    pub fn union_with(&mut self, other: &Self) {
        assert_eq!(self.dims, other.dims, "union of voxel grids of different dimensions");
        for (a, b) in self.bits.iter_mut().zip(&other.bits) {
            *a |= b;
        }
    }

    /// Inclusive index bounds `(min, max)` of the set voxels, `None` when none is set.
    pub fn occupied_bounds(&self) -> Option<([usize; 3], [usize; 3])> {
        let [_, ny, nz] = self.dims;
        let mut lo = [usize::MAX; 3];
        let mut hi = [0usize; 3];
        for k in 0..nz {
            for j in 0..ny {
                let r = self.row_index(j, k);
                let row = &self.bits[r..r + self.words];
                let Some(first) = row.iter().position(|&w| w != 0) else { continue };
                let last = row.iter().rposition(|&w| w != 0).unwrap_or(first);
                let i0 = first * 64 + row[first].trailing_zeros() as usize;
                let i1 = last * 64 + 63 - row[last].leading_zeros() as usize;
                lo = [lo[0].min(i0), lo[1].min(j), lo[2].min(k)];
                hi = [hi[0].max(i1), hi[1].max(j), hi[2].max(k)];
            }
        }
        (lo[0] != usize::MAX).then_some((lo, hi))
    }

    /// A copy with `n` empty voxels added on every side (the origin moves by `−n` voxels).
    pub fn padded(&self, n: usize) -> Self {
        let dims = self.dims.map(|d| d + 2 * n);
        let mut out = Self::new(self.origin - Vec3::splat(n as f32 * self.voxel_m), self.voxel_m, dims);
        out.copy_from(self, [-(n as isize); 3]);
        out
    }

    /// The sub-grid of voxels `lo ..= hi` (inclusive), clamped to the grid; the origin moves to
    /// voxel `lo`.
    pub fn cropped(&self, lo: [usize; 3], hi: [usize; 3]) -> Self {
        let lo = [0, 1, 2].map(|a| lo[a].min(self.dims[a].saturating_sub(1)));
        let dims =
            [0, 1, 2]
                .map(|a| if self.dims[a] == 0 { 0 } else { hi[a].min(self.dims[a] - 1).saturating_sub(lo[a]) + 1 });
        let origin = self.origin + Vec3::new(lo[0] as f32, lo[1] as f32, lo[2] as f32) * self.voxel_m;
        let mut out = Self::new(origin, self.voxel_m, dims);
        out.copy_from(self, lo.map(|v| v as isize));
        out
    }

    /// Fills `self` from `src`: voxel `(i, j, k)` takes source voxel `(i, j, k) + offset`
    /// (empty where that is outside `src`).
    fn copy_from(&mut self, src: &Self, offset: [isize; 3]) {
        let [_, ny, nz] = self.dims;
        let mask = last_mask(self.dims[0]);
        let shifted = |v: usize, a: usize| {
            let s = v as isize + offset[a];
            (s >= 0 && (s as usize) < src.dims[a]).then_some(s as usize)
        };
        for k in 0..nz {
            let Some(sk) = shifted(k, 2) else { continue };
            for j in 0..ny {
                let Some(sj) = shifted(j, 1) else { continue };
                let sr = src.row_index(sj, sk);
                let srow = &src.bits[sr..sr + src.words];
                let dr = self.row_index(j, k);
                for w in 0..self.words {
                    let mut v = read_bits(srow, 64 * w as isize + offset[0]);
                    if w + 1 == self.words {
                        v &= mask;
                    }
                    self.bits[dr + w] = v;
                }
            }
        }
    }

    /// One 6-neighbourhood step: dilation (`grow = true`, OR of the neighbours) or erosion
    /// (AND of the neighbours, voxels beyond the border count as empty).
    fn step(&self, grow: bool) -> Self {
        let [nx, ny, nz] = self.dims;
        let words = self.words;
        let slab = ny * words;
        let mask = last_mask(nx);
        let mut out = Self::new(self.origin, self.voxel_m, self.dims);
        if slab == 0 {
            return out;
        }
        let src = &self.bits;
        let zero = vec![0u64; words];
        out.bits.par_chunks_mut(slab).enumerate().for_each(|(k, dst)| {
            for j in 0..ny {
                let row_at = |jj: usize, kk: usize| {
                    let r = (jj + ny * kk) * words;
                    &src[r..r + words]
                };
                let c = row_at(j, k);
                let ym = if j > 0 { row_at(j - 1, k) } else { &zero };
                let yp = if j + 1 < ny { row_at(j + 1, k) } else { &zero };
                let zm = if k > 0 { row_at(j, k - 1) } else { &zero };
                let zp = if k + 1 < nz { row_at(j, k + 1) } else { &zero };
                let d = &mut dst[j * words..(j + 1) * words];
                for w in 0..words {
                    let prev = if w > 0 { c[w - 1] } else { 0 };
                    let next = if w + 1 < words { c[w + 1] } else { 0 };
                    let xm = (c[w] << 1) | (prev >> 63); // bit i holds voxel i − 1
                    let xp = (c[w] >> 1) | (next << 63); // bit i holds voxel i + 1
                    let mut v = if grow {
                        c[w] | xm | xp | ym[w] | yp[w] | zm[w] | zp[w]
                    } else {
                        c[w] & xm & xp & ym[w] & yp[w] & zm[w] & zp[w]
                    };
                    if w + 1 == words {
                        v &= mask;
                    }
                    d[w] = v;
                }
            }
        });
        out
    }

    /// `iterations` dilations with the 6-neighbourhood (`scipy.ndimage.binary_dilation`).
    pub fn dilate(&self, iterations: usize) -> Self {
        (0..iterations).fold(self.clone(), |g, _| g.step(true))
    }

    /// `iterations` erosions with the 6-neighbourhood; voxels beyond the border count as
    /// empty (`scipy.ndimage.binary_erosion`, `border_value = 0`).
    pub fn erode(&self, iterations: usize) -> Self {
        (0..iterations).fold(self.clone(), |g, _| g.step(false))
    }

    /// Morphological closing: `iterations` dilations then `iterations` erosions, as on an
    /// unbounded grid (see the module docs), so it bridges gaps up to `2 · iterations` voxels
    /// wide and never adds voxels outside the bounding box of the set.
    pub fn close(&self, iterations: usize) -> Self {
        if iterations == 0 || self.is_empty() {
            return self.clone();
        }
        let n = iterations;
        let closed = self.padded(n).dilate(n).erode(n);
        closed.cropped([n; 3], self.dims.map(|d| d + n - 1))
    }

    /// Fills the holes: every empty voxel that no 6-connected path of empty voxels joins to the
    /// border becomes set (`scipy.ndimage.binary_fill_holes`).
    pub fn fill_holes(&self) -> Self {
        let [nx, ny, nz] = self.dims;
        let words = self.words;
        let mut out = self.clone();
        if nx == 0 || ny == 0 || nz == 0 {
            return out;
        }
        let mask = last_mask(nx);
        // Empty voxels, and the outside grown from the border through them.
        let mut empty: Vec<u64> = self.bits.iter().map(|w| !w).collect();
        for r in 0..ny * nz {
            empty[r * words + words - 1] &= mask;
        }
        let mut outside = vec![0u64; empty.len()];
        let mut seeds = vec![0u64; words];
        for k in 0..nz {
            for j in 0..ny {
                let r = (j + ny * k) * words;
                let m = &empty[r..r + words];
                if j == 0 || k == 0 || j + 1 == ny || k + 1 == nz {
                    outside[r..r + words].copy_from_slice(m);
                    continue;
                }
                seeds.iter_mut().for_each(|s| *s = 0);
                seeds[0] = m[0] & 1;
                seeds[(nx - 1) / 64] |= m[(nx - 1) / 64] & (1u64 << ((nx - 1) % 64));
                fill_runs(&mut seeds, m);
                outside[r..r + words].copy_from_slice(&seeds);
            }
        }
        // Sweeps forwards and backwards through the rows, each row taking the outside of its
        // already-updated y and z neighbours and spreading it along x, until nothing changes.
        loop {
            let mut changed = false;
            for forward in [true, false] {
                for kk in 0..nz {
                    let k = if forward { kk } else { nz - 1 - kk };
                    for jj in 0..ny {
                        let j = if forward { jj } else { ny - 1 - jj };
                        let r = (j + ny * k) * words;
                        let nb = [
                            (j > 0).then(|| r - words),
                            (j + 1 < ny).then(|| r + words),
                            (k > 0).then(|| r - ny * words),
                            (k + 1 < nz).then(|| r + ny * words),
                        ];
                        let mut grew = false;
                        for w in 0..words {
                            let from = nb.iter().flatten().fold(0u64, |a, &n| a | outside[n + w]);
                            let s = outside[r + w] | (from & empty[r + w]);
                            grew |= s != outside[r + w];
                            seeds[w] = s;
                        }
                        if grew {
                            fill_runs(&mut seeds, &empty[r..r + words]);
                            outside[r..r + words].copy_from_slice(&seeds);
                            changed = true;
                        }
                    }
                }
            }
            if !changed {
                break;
            }
        }
        for (r, (o, &out_w)) in out.bits.iter_mut().zip(&outside).enumerate() {
            *o = !out_w;
            if r % words == words - 1 {
                *o &= mask;
            }
        }
        out
    }

    /// The grid as a node field for [`crate::marching_cubes::marching_cubes`] at iso `0.0`:
    /// `−0.5` at set voxels (inside), `+0.5` elsewhere — that is `0.5 − occupancy`. The
    /// surface then passes half-way between set and empty voxel centres; keep the border
    /// voxels empty (pad first) for a closed surface.
    pub fn to_field(&self) -> ScalarGrid {
        let spec = self.spec();
        let [nx, ny, _] = self.dims;
        let mut values = vec![0.5f32; spec.len()];
        if nx > 0 && ny > 0 {
            values.par_chunks_mut(nx * ny).enumerate().for_each(|(k, slab)| {
                for j in 0..ny {
                    let r = self.row_index(j, k);
                    let row = &self.bits[r..r + self.words];
                    for (i, v) in slab[j * nx..(j + 1) * nx].iter_mut().enumerate() {
                        if row[i / 64] >> (i % 64) & 1 == 1 {
                            *v = -0.5;
                        }
                    }
                }
            });
        }
        ScalarGrid { spec, values }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The brute-force reference: a plain `Vec<bool>`, x fastest.
    #[derive(Clone, PartialEq, Debug)]
    struct Naive {
        d: [usize; 3],
        v: Vec<bool>,
    }

    impl Naive {
        fn of(g: &VoxelGrid) -> Self {
            let d = g.dims();
            let mut v = Vec::new();
            for k in 0..d[2] {
                for j in 0..d[1] {
                    for i in 0..d[0] {
                        v.push(g.get(i, j, k));
                    }
                }
            }
            Self { d, v }
        }
        fn at(&self, i: isize, j: isize, k: isize) -> bool {
            let inside = |x: isize, n: usize| x >= 0 && (x as usize) < n;
            inside(i, self.d[0])
                && inside(j, self.d[1])
                && inside(k, self.d[2])
                && self.v[i as usize + self.d[0] * (j as usize + self.d[1] * k as usize)]
        }
        fn map(&self, f: impl Fn(isize, isize, isize) -> bool) -> Self {
            let mut v = Vec::new();
            for k in 0..self.d[2] as isize {
                for j in 0..self.d[1] as isize {
                    for i in 0..self.d[0] as isize {
                        v.push(f(i, j, k));
                    }
                }
            }
            Self { d: self.d, v }
        }
        const N6: [[isize; 3]; 6] = [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]];
        fn dilate(&self) -> Self {
            self.map(|i, j, k| self.at(i, j, k) || Self::N6.iter().any(|o| self.at(i + o[0], j + o[1], k + o[2])))
        }
        fn erode(&self) -> Self {
            self.map(|i, j, k| self.at(i, j, k) && Self::N6.iter().all(|o| self.at(i + o[0], j + o[1], k + o[2])))
        }
        /// scipy's binary_closing on the grid as it is (border effects included).
        fn scipy_close(&self, n: usize) -> Self {
            let mut g = self.clone();
            for _ in 0..n {
                g = g.dilate();
            }
            for _ in 0..n {
                g = g.erode();
            }
            g
        }
        /// Closing on an unbounded grid: pad by `n`, scipy-close, crop.
        fn close(&self, n: usize) -> Self {
            let n_i = n as isize;
            let padded = Self { d: self.d.map(|x| x + 2 * n), v: vec![] };
            let padded = padded.map(|i, j, k| self.at(i - n_i, j - n_i, k - n_i));
            let c = padded.scipy_close(n);
            self.map(|i, j, k| c.at(i + n_i, j + n_i, k + n_i))
        }
        /// Flood fill of the outside from the border (BFS), then the complement.
        fn fill_holes(&self) -> Self {
            let idx = |i: usize, j: usize, k: usize| i + self.d[0] * (j + self.d[1] * k);
            let mut outside = vec![false; self.v.len()];
            let mut stack = Vec::new();
            for k in 0..self.d[2] {
                for j in 0..self.d[1] {
                    for i in 0..self.d[0] {
                        let border = i == 0
                            || j == 0
                            || k == 0
                            || i + 1 == self.d[0]
                            || j + 1 == self.d[1]
                            || k + 1 == self.d[2];
                        if border && !self.v[idx(i, j, k)] {
                            outside[idx(i, j, k)] = true;
                            stack.push([i as isize, j as isize, k as isize]);
                        }
                    }
                }
            }
            while let Some([i, j, k]) = stack.pop() {
                for o in Self::N6 {
                    let (a, b, c) = (i + o[0], j + o[1], k + o[2]);
                    let inside = |x: isize, n: usize| x >= 0 && (x as usize) < n;
                    if inside(a, self.d[0]) && inside(b, self.d[1]) && inside(c, self.d[2]) {
                        let id = idx(a as usize, b as usize, c as usize);
                        if !self.v[id] && !outside[id] {
                            outside[id] = true;
                            stack.push([a, b, c]);
                        }
                    }
                }
            }
            Self { d: self.d, v: self.v.iter().zip(&outside).map(|(&s, &o)| s || !o).collect() }
        }
    }

    fn random_grid(rng: &mut impl Rng, dims: [usize; 3], fill: f64) -> VoxelGrid {
        let mut g = VoxelGrid::new(Vec3::new(0.1, -0.2, 0.3), 0.5, dims);
        for k in 0..dims[2] {
            for j in 0..dims[1] {
                for i in 0..dims[0] {
                    if rng.random_bool(fill) {
                        g.set(i, j, k, true);
                    }
                }
            }
        }
        g
    }

    #[test]
    fn operations_match_the_brute_force_reference_on_random_grids() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        // Row lengths below, at and across word boundaries.
        let shapes = [[5, 6, 7], [64, 3, 4], [70, 5, 6], [129, 4, 3], [1, 9, 8], [31, 1, 5]];
        for (t, &dims) in shapes.iter().cycle().take(24).enumerate() {
            let fill = [0.05, 0.3, 0.6, 0.85][t % 4];
            let g = random_grid(&mut rng, dims, fill);
            let n = Naive::of(&g);
            assert_eq!(g.count(), n.v.iter().filter(|&&b| b).count());
            assert_eq!(Naive::of(&g.dilate(1)), n.dilate(), "dilate {dims:?} fill {fill}");
            assert_eq!(Naive::of(&g.erode(1)), n.erode(), "erode {dims:?} fill {fill}");
            assert_eq!(Naive::of(&g.dilate(2)), n.dilate().dilate(), "dilate 2 {dims:?}");
            for it in 1..=3 {
                assert_eq!(Naive::of(&g.close(it)), n.close(it), "close {it} {dims:?} fill {fill}");
            }
            assert_eq!(Naive::of(&g.fill_holes()), n.fill_holes(), "fill {dims:?} fill {fill}");
            // Padding and cropping round-trip.
            let back = g.padded(3).cropped([3, 3, 3], [dims[0] + 2, dims[1] + 2, dims[2] + 2]);
            assert_eq!((back.dims(), &back.bits), (g.dims(), &g.bits));
            assert!((back.origin() - g.origin()).length() < 1e-6);
        }
    }

    #[test]
    fn closing_equals_scipy_when_the_set_keeps_away_from_the_border() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for &(dims, n) in &[([20, 12, 14], 1usize), ([72, 14, 12], 2), ([40, 16, 16], 3)] {
            let inner = random_grid(&mut rng, dims, 0.35);
            let g = inner.padded(n);
            assert_eq!(Naive::of(&g.close(n)), Naive::of(&g).scipy_close(n), "{dims:?} n {n}");
        }
    }

    #[test]
    fn hollow_sphere_is_filled_to_a_ball() {
        let d = 80; // rows of two words
        let c = (d as f32 - 1.0) / 2.0;
        let mut shell = VoxelGrid::new(Vec3::ZERO, 1.0, [d, d, d]);
        let mut ball = shell.clone();
        for k in 0..d {
            for j in 0..d {
                for i in 0..d {
                    let r = Vec3::new(i as f32 - c, j as f32 - c, k as f32 - c).length();
                    shell.set(i, j, k, (30.0..33.0).contains(&r));
                    ball.set(i, j, k, r < 33.0);
                }
            }
        }
        let filled = shell.fill_holes();
        assert_eq!(filled, ball);
        assert!(filled.count() > 3 * shell.count());
        // A pierced shell has no hole to fill.
        let mut pierced = shell.clone();
        for i in 0..d / 2 {
            pierced.set(i, d / 2, d / 2, false);
        }
        assert_eq!(pierced.fill_holes(), pierced);
    }

    #[test]
    fn closing_bridges_a_one_voxel_gap_and_keeps_a_wide_one() {
        let dims = [30, 20, 20];
        let slabs = |gap: usize| {
            let mut g = VoxelGrid::new(Vec3::ZERO, 1.0, dims);
            for k in 5..15 {
                for j in 5..15 {
                    for i in (5..12).chain(12 + gap..19 + gap) {
                        g.set(i, j, k, true);
                    }
                }
            }
            g
        };
        let one = slabs(1);
        assert!(!one.get(12, 10, 10));
        let closed = one.close(1);
        // The 6-neighbourhood diamond bridges the gap except along its rim, where the
        // diagonal neighbours outside the slabs are missing.
        for k in 5..15 {
            for j in 5..15 {
                let rim = j == 5 || k == 5 || j == 14 || k == 14;
                assert_eq!(closed.get(12, j, k), !rim, "gap voxel (12,{j},{k})");
            }
        }
        // The slabs themselves stay as they were (a box is closed already).
        assert_eq!(closed.count(), one.count() + 64);
        // A 3-voxel gap is wider than 2 × 1 and stays open.
        let three = slabs(3);
        assert_eq!(three.close(1), three);
        // But closing twice bridges it.
        assert!(three.close(2).get(13, 10, 10));
    }

    #[test]
    fn voxel_of_and_field_follow_the_grid_spec() {
        let mut g = VoxelGrid::new(Vec3::new(1.0, 2.0, 3.0), 0.1, [4, 5, 6]);
        assert_eq!(g.voxel_of(Vec3::new(1.04, 2.0, 3.0)), Some([0, 0, 0]));
        assert_eq!(g.voxel_of(Vec3::new(1.06, 2.0, 3.0)), Some([1, 0, 0]));
        assert_eq!(g.voxel_of(Vec3::new(0.94, 2.0, 3.0)), None);
        assert!(g.insert_point(Vec3::new(1.2, 2.3, 3.4)));
        assert!(g.get(2, 3, 4));
        let mut h = VoxelGrid::new(g.origin(), g.voxel_m(), g.dims());
        h.set(3, 4, 5, true);
        h.union_with(&g);
        assert!(h.get(2, 3, 4) && h.get(3, 4, 5) && h.count() == 2);
        assert_eq!(g.occupied_bounds(), Some(([2, 3, 4], [2, 3, 4])));
        let f = g.to_field();
        assert_eq!(f.get(2, 3, 4), -0.5);
        assert_eq!(f.get(1, 3, 4), 0.5);
        assert_eq!(f.spec, g.spec());
    }
}
