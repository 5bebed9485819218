//! Regular 3D grids: index ↔ world mapping and node-valued scalar fields.

use glam::{IVec3, Vec3};

/// An axis-aligned regular grid of `dims` nodes spaced `cell_m` apart, node (0,0,0) at `origin`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridSpec {
    pub origin: Vec3,
    pub cell_m: f32,
    pub dims: [usize; 3],
}

impl GridSpec {
    /// A grid covering `[lo, hi]` with spacing `cell_m`, padded by `pad_cells` nodes each side.
    pub fn covering(lo: Vec3, hi: Vec3, cell_m: f32, pad_cells: usize) -> Self {
        let pad = pad_cells as f32 * cell_m;
        let origin = lo - Vec3::splat(pad);
        let ext = (hi + Vec3::splat(pad)) - origin;
        let n = |e: f32| ((e / cell_m).ceil() as usize).max(1) + 1;
        Self { origin, cell_m, dims: [n(ext.x), n(ext.y), n(ext.z)] }
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.dims[0] * self.dims[1] * self.dims[2]
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Flat index of node `(i, j, k)` (x fastest).
    #[inline]
    pub fn index(&self, i: usize, j: usize, k: usize) -> usize {
        i + self.dims[0] * (j + self.dims[1] * k)
    }

    /// Node `(i, j, k)` of a flat index.
    #[inline]
    pub fn unindex(&self, idx: usize) -> [usize; 3] {
        let i = idx % self.dims[0];
        let r = idx / self.dims[0];
        [i, r % self.dims[1], r / self.dims[1]]
    }

    /// World position of node `(i, j, k)`.
    #[inline]
    pub fn node_position(&self, i: usize, j: usize, k: usize) -> Vec3 {
        self.origin + Vec3::new(i as f32, j as f32, k as f32) * self.cell_m
    }

    /// Continuous grid coordinates of a world point (node units).
    #[inline]
    pub fn grid_from_world(&self, p: Vec3) -> Vec3 {
        (p - self.origin) / self.cell_m
    }

    /// The node nearest to `p`, if inside the grid.
    pub fn nearest_node(&self, p: Vec3) -> Option<[usize; 3]> {
        let g = self.grid_from_world(p).round();
        let gi = IVec3::new(g.x as i32, g.y as i32, g.z as i32);
        self.checked_node(gi)
    }

    /// `Some` when `g` is a valid node.
    pub fn checked_node(&self, g: IVec3) -> Option<[usize; 3]> {
        let ok = |v: i32, d: usize| v >= 0 && (v as usize) < d;
        (ok(g.x, self.dims[0]) && ok(g.y, self.dims[1]) && ok(g.z, self.dims[2])).then_some([
            g.x as usize,
            g.y as usize,
            g.z as usize,
        ])
    }

    /// World bounds `(min, max)` of the nodes.
    pub fn bounds(&self) -> (Vec3, Vec3) {
        let d = Vec3::new((self.dims[0] - 1) as f32, (self.dims[1] - 1) as f32, (self.dims[2] - 1) as f32);
        (self.origin, self.origin + d * self.cell_m)
    }
}

/// A scalar value per grid node.
#[derive(Debug, Clone)]
pub struct ScalarGrid {
    pub spec: GridSpec,
    pub values: Vec<f32>,
}

impl ScalarGrid {
    /// Samples `f` at every node (in parallel).
    pub fn from_fn(spec: GridSpec, f: impl Fn(Vec3) -> f32 + Sync) -> Self {
        use rayon::prelude::*;
        let values = (0..spec.len())
            .into_par_iter()
            .map(|idx| {
                let [i, j, k] = spec.unindex(idx);
                f(spec.node_position(i, j, k))
            })
            .collect();
        Self { spec, values }
    }

    #[inline]
    pub fn get(&self, i: usize, j: usize, k: usize) -> f32 {
        self.values[self.spec.index(i, j, k)]
    }

    /// Trilinear interpolation at a world point; points outside are clamped to the border.
    pub fn sample(&self, p: Vec3) -> f32 {
        let d = self.spec.dims;
        let g = self.spec.grid_from_world(p);
        let clampf = |v: f32, n: usize| v.clamp(0.0, (n - 1) as f32);
        let (x, y, z) = (clampf(g.x, d[0]), clampf(g.y, d[1]), clampf(g.z, d[2]));
        let (i0, j0, k0) = (
            (x.floor() as usize).min(d[0].saturating_sub(2)),
            (y.floor() as usize).min(d[1].saturating_sub(2)),
            (z.floor() as usize).min(d[2].saturating_sub(2)),
        );
        let (i1, j1, k1) = ((i0 + 1).min(d[0] - 1), (j0 + 1).min(d[1] - 1), (k0 + 1).min(d[2] - 1));
        let (tx, ty, tz) = (x - i0 as f32, y - j0 as f32, z - k0 as f32);
        let lerp = |a: f32, b: f32, t: f32| a + (b - a) * t;
        let c00 = lerp(self.get(i0, j0, k0), self.get(i1, j0, k0), tx);
        let c10 = lerp(self.get(i0, j1, k0), self.get(i1, j1, k0), tx);
        let c01 = lerp(self.get(i0, j0, k1), self.get(i1, j0, k1), tx);
        let c11 = lerp(self.get(i0, j1, k1), self.get(i1, j1, k1), tx);
        lerp(lerp(c00, c10, ty), lerp(c01, c11, ty), tz)
    }

    /// Central-difference gradient of the interpolated field at `p`.
    pub fn gradient(&self, p: Vec3) -> Vec3 {
        let h = self.spec.cell_m * 0.5;
        Vec3::new(
            self.sample(p + Vec3::X * h) - self.sample(p - Vec3::X * h),
            self.sample(p + Vec3::Y * h) - self.sample(p - Vec3::Y * h),
            self.sample(p + Vec3::Z * h) - self.sample(p - Vec3::Z * h),
        ) / (2.0 * h)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn index_round_trip_and_positions() {
        let g = GridSpec { origin: Vec3::new(-1.0, 0.0, 2.0), cell_m: 0.5, dims: [3, 4, 5] };
        for idx in 0..g.len() {
            let [i, j, k] = g.unindex(idx);
            assert_eq!(g.index(i, j, k), idx);
            let p = g.node_position(i, j, k);
            assert_eq!(g.nearest_node(p), Some([i, j, k]));
        }
        assert_eq!(g.nearest_node(Vec3::new(-5.0, 0.0, 2.0)), None);
    }

    #[test]
    fn trilinear_reproduces_linear_fields() {
        let g = GridSpec::covering(Vec3::ZERO, Vec3::ONE, 0.1, 1);
        let f = |p: Vec3| 2.0 * p.x - p.y + 0.5 * p.z + 1.0;
        let s = ScalarGrid::from_fn(g, f);
        for p in [Vec3::new(0.33, 0.71, 0.05), Vec3::new(0.5, 0.5, 0.5), Vec3::new(0.91, 0.02, 0.66)] {
            assert!((s.sample(p) - f(p)).abs() < 1e-4);
            assert!((s.gradient(p) - Vec3::new(2.0, -1.0, 0.5)).length() < 1e-3);
        }
    }
}
