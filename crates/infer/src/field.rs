//! The sparse orientation field `Õ = Ô ⊙ argmax(Ĉ) ⊙ Ω` on a regular grid.
//!
//! Only the voxels inside Ω (the input mesh) are stored; each carries the decoded unit
//! orientation (root → tip) and whether the decoded class is hair. Orientation is a
//! direction field that the decoder predicts with a sign (root → tip), so sampling keeps
//! signs as decoded; callers that treat it as a line field align with their own heading.

use glam::Vec3;
use hairtool_geometry::grid::GridSpec;

/// A sparse field over the nodes of `grid` (node centres are the sample positions).
#[derive(Debug, Clone)]
pub struct Field {
    pub grid: GridSpec,
    /// Flat node indices (see [`GridSpec::index`]) of the stored samples, ascending.
    pub nodes: Vec<u32>,
    /// Per stored sample: the orientation (unit where `hair`, zero elsewhere).
    pub orientation: Vec<Vec3>,
    /// Per stored sample: decoded class is hair.
    pub hair: Vec<bool>,
    /// Dense lookup node → sample index + 1 (0: not stored).
    lookup: Vec<u32>,
}

impl Field {
    /// A field from samples at `nodes` (any order; sorted here). Orientations of non-hair
    /// samples are zeroed; hair orientations are normalised (zero-length ones become non-hair).
    pub fn new(grid: GridSpec, samples: Vec<(u32, Vec3, bool)>) -> Self {
        let mut samples = samples;
        samples.sort_unstable_by_key(|s| s.0);
        samples.dedup_by_key(|s| s.0);
        let mut lookup = vec![0u32; grid.len()];
        let mut nodes = Vec::with_capacity(samples.len());
        let mut orientation = Vec::with_capacity(samples.len());
        let mut hair = Vec::with_capacity(samples.len());
        for (i, (node, o, h)) in samples.into_iter().enumerate() {
            let len = o.length();
            let is_hair = h && len > 1e-6 && len.is_finite();
            lookup[node as usize] = i as u32 + 1;
            nodes.push(node);
            orientation.push(if is_hair { o / len } else { Vec3::ZERO });
            hair.push(is_hair);
        }
        Self { grid, nodes, orientation, hair, lookup }
    }

    /// Number of stored samples (voxels of Ω).
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    /// Number of hair samples.
    pub fn hair_count(&self) -> usize {
        self.hair.iter().filter(|&&h| h).count()
    }

    /// World position of stored sample `i`.
    pub fn position(&self, i: usize) -> Vec3 {
        let [x, y, z] = self.grid.unindex(self.nodes[i] as usize);
        self.grid.node_position(x, y, z)
    }

    /// Stored sample index at grid node `(i, j, k)`.
    pub fn sample_at(&self, i: usize, j: usize, k: usize) -> Option<usize> {
        if i >= self.grid.dims[0] || j >= self.grid.dims[1] || k >= self.grid.dims[2] {
            return None;
        }
        let s = self.lookup[self.grid.index(i, j, k)];
        (s > 0).then(|| s as usize - 1)
    }

    /// Stored sample nearest to `p` (the node `p` rounds to), if any.
    pub fn nearest_sample(&self, p: Vec3) -> Option<usize> {
        let [i, j, k] = self.grid.nearest_node(p)?;
        self.sample_at(i, j, k)
    }

    /// `true` when `p` rounds to a stored hair sample.
    pub fn is_hair_at(&self, p: Vec3) -> bool {
        self.nearest_sample(p).is_some_and(|s| self.hair[s])
    }

    /// `true` when `p` rounds to a stored sample (inside Ω).
    pub fn is_inside(&self, p: Vec3) -> bool {
        self.nearest_sample(p).is_some()
    }

    /// The stored hair samples at the grid nodes within `reach` nodes (on every axis) of the
    /// node `p` rounds to; none for a non-finite `p`.
    pub fn hair_within(&self, p: Vec3, reach: i64) -> impl Iterator<Item = usize> + '_ {
        let g = self.grid.grid_from_world(p).round();
        let (finite, gx, gy, gz) = (g.is_finite(), g.x as i64, g.y as i64, g.z as i64);
        let axis = move |c: i64, a: usize| {
            let hi = if finite { (c + reach).min(self.grid.dims[a] as i64 - 1) } else { -1 };
            (c - reach).max(0)..=hi
        };
        axis(gz, 2).flat_map(move |k| {
            axis(gy, 1).flat_map(move |j| {
                axis(gx, 0)
                    .filter_map(move |i| self.sample_at(i as usize, j as usize, k as usize).filter(|&s| self.hair[s]))
            })
        })
    }

    /// The stored hair samples among the 8 grid nodes around `p`, each with its trilinear
    /// weight (none for a non-finite `p`).
    pub fn hair_corners(&self, p: Vec3) -> impl Iterator<Item = (usize, f32)> + '_ {
        let g = self.grid.grid_from_world(p);
        let base = g.floor();
        let f = g - base;
        let finite = base.is_finite();
        (0..8u32).filter(move |_| finite).filter_map(move |corner| {
            let (dx, dy, dz) = (corner & 1, (corner >> 1) & 1, (corner >> 2) & 1);
            let (ix, iy, iz) = (base.x as i64 + dx as i64, base.y as i64 + dy as i64, base.z as i64 + dz as i64);
            if ix < 0 || iy < 0 || iz < 0 {
                return None;
            }
            let s = self.sample_at(ix as usize, iy as usize, iz as usize)?;
            if !self.hair[s] {
                return None;
            }
            let w = (if dx == 1 { f.x } else { 1.0 - f.x })
                * (if dy == 1 { f.y } else { 1.0 - f.y })
                * (if dz == 1 { f.z } else { 1.0 - f.z });
            Some((s, w))
        })
    }

    /// Trilinear blend of the hair orientations of the 8 nodes around `p`, each flipped to
    /// agree with `heading` (line-field sampling), normalised. `None` when no surrounding
    /// node is hair or the blend cancels.
    pub fn orientation_near(&self, p: Vec3, heading: Vec3) -> Option<Vec3> {
        let acc: Vec3 = self
            .hair_corners(p)
            .map(|(s, w)| {
                let o = self.orientation[s];
                w * if heading != Vec3::ZERO && o.dot(heading) < 0.0 { -o } else { o }
            })
            .sum();
        let len = acc.length();
        (len > 1e-6).then(|| acc / len)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid() -> GridSpec {
        GridSpec { origin: Vec3::ZERO, cell_m: 0.01, dims: [4, 4, 4] }
    }

    #[test]
    fn lookup_and_blend() {
        let g = grid();
        let samples = (0..g.len() as u32).map(|n| (n, Vec3::X * 2.0, true)).collect();
        let f = Field::new(g, samples);
        assert_eq!(f.len(), 64);
        assert_eq!(f.hair_count(), 64);
        let o = f.orientation_near(Vec3::splat(0.015), -Vec3::X).expect("hair");
        assert!((o - -Vec3::X).length() < 1e-5, "{o}");
        assert!(f.is_inside(Vec3::splat(0.02)));
        assert!(!f.is_inside(Vec3::splat(0.2)));
    }

    #[test]
    fn non_hair_zeroed() {
        let g = grid();
        let f = Field::new(g, vec![(5, Vec3::Y, false), (3, Vec3::ZERO, true), (3, Vec3::X, true)]);
        assert_eq!(f.len(), 2);
        assert_eq!(f.hair_count(), 0);
        assert_eq!(f.orientation[1], Vec3::ZERO);
    }

    /// `hair_within` against every stored sample filtered by node distance, at the grid's
    /// corners and middle and outside it.
    #[test]
    fn hair_within_is_the_hair_of_the_box_of_nodes() {
        let g = grid();
        // Every third node stored, every other stored one hair.
        let samples = (0..g.len() as u32).step_by(3).map(|n| (n, Vec3::Z, n % 2 == 0)).collect();
        let f = Field::new(g, samples);
        for p in [Vec3::ZERO, Vec3::splat(0.016), Vec3::new(0.03, 0.0, 0.029), Vec3::splat(0.5), Vec3::splat(-0.04)] {
            for reach in 0..3i64 {
                let c = f.grid.grid_from_world(p).round();
                let mut want: Vec<usize> = (0..f.len())
                    .filter(|&s| {
                        let [i, j, k] = f.grid.unindex(f.nodes[s] as usize);
                        f.hair[s]
                            && (i as f32 - c.x).abs() <= reach as f32
                            && (j as f32 - c.y).abs() <= reach as f32
                            && (k as f32 - c.z).abs() <= reach as f32
                    })
                    .collect();
                let mut got: Vec<usize> = f.hair_within(p, reach).collect();
                want.sort_unstable();
                got.sort_unstable();
                assert_eq!(got, want, "p {p}, reach {reach}");
            }
        }
        assert_eq!(f.hair_within(Vec3::NAN, 2).count(), 0);
    }
}
