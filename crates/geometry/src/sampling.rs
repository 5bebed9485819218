//! Random points of a mesh: area-weighted on its surface, uniform inside its volume.
//!
//! Both are deterministic given the random generator passed in. [`sample_inside`] runs in
//! parallel in fixed chunks of candidates, each with its own generator seeded from one draw
//! of the caller's, so its result does not depend on the number of threads.

use glam::Vec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::sdf::MeshSdf;
use crate::spatial::morton3;
use crate::Mesh;

/// Why a mesh's surface cannot be sampled.
#[derive(Debug, thiserror::Error)]
pub enum SamplingError {
    /// No face has a positive area (or the mesh has no faces).
    #[error("the mesh has no face with a positive area, so there is no surface to sample")]
    NoArea,
    /// A vertex position is NaN or infinite.
    #[error("the mesh has a non-finite vertex position (vertex {vertex}): fix or drop it before sampling")]
    NonFinite { vertex: usize },
}

/// Area-weighted random points on a mesh's surface; build once, draw many times.
#[derive(Debug, Clone)]
pub struct SurfaceSampler<'a> {
    mesh: &'a Mesh,
    /// Cumulative face areas (twice the area, f64), one per face.
    cumulative: Vec<f64>,
}

impl<'a> SurfaceSampler<'a> {
    /// Prepares the face-area table of `mesh`.
    pub fn new(mesh: &'a Mesh) -> Result<Self, SamplingError> {
        if let Some(vertex) = mesh.vertices.iter().position(|v| !v.is_finite()) {
            return Err(SamplingError::NonFinite { vertex });
        }
        let n = mesh.vertices.len();
        let mut total = 0f64;
        let cumulative: Vec<f64> = mesh
            .faces
            .iter()
            .enumerate()
            .map(|(f, face)| {
                if face.iter().all(|&v| (v as usize) < n) {
                    total += mesh.face_normal_scaled(f).length() as f64;
                }
                total
            })
            .collect();
        if total.is_nan() || total <= 0.0 {
            return Err(SamplingError::NoArea);
        }
        Ok(Self { mesh, cumulative })
    }

    /// Total surface area.
    pub fn area(&self) -> f64 {
        self.cumulative.last().copied().unwrap_or(0.0) * 0.5
    }

    /// One point: a face picked with probability proportional to its area, then a uniform
    /// point of that triangle.
    #[inline]
    pub fn sample(&self, rng: &mut impl Rng) -> Vec3 {
        let total = self.cumulative[self.cumulative.len() - 1];
        let u = rng.random::<f64>() * total;
        let f = self.cumulative.partition_point(|&c| c <= u).min(self.cumulative.len() - 1);
        let [a, b, c] = self.mesh.triangle(f);
        let (r1, r2) = (rng.random::<f32>(), rng.random::<f32>());
        let s = r1.sqrt();
        a * (1.0 - s) + b * (s * (1.0 - r2)) + c * (s * r2)
    }

    /// `n` points.
    pub fn sample_n(&self, n: usize, rng: &mut impl Rng) -> Vec<Vec3> {
        (0..n).map(|_| self.sample(rng)).collect()
    }
}

/// `n` area-weighted uniform random points on the surface of `mesh`: exactly `n`, or none
/// when the mesh has no area or a non-finite vertex (use [`SurfaceSampler::new`] to be told
/// why).
pub fn sample_surface(mesh: &Mesh, n: usize, rng: &mut impl Rng) -> Vec<Vec3> {
    SurfaceSampler::new(mesh).map(|s| s.sample_n(n, rng)).unwrap_or_default()
}

/// Candidates per chunk of [`sample_inside`]; each chunk has its own generator stream.
const INSIDE_CHUNK: usize = 8192;

/// Cells per axis of [`CellSides`].
const SIDE_CELLS: usize = 32;

/// Which side of the surface whole cells of a box lie on: a coarse grid over the box whose
/// cells are certainly inside (`-1`) or outside (`1`) when the signed distance of their centre
/// exceeds their half-diagonal (with a margin); `0` near the surface.
struct CellSides {
    lo: Vec3,
    inv_cell: Vec3,
    side: Vec<i8>,
}

impl CellSides {
    fn new(sdf: &MeshSdf, lo: Vec3, extent: Vec3) -> Self {
        let n = SIDE_CELLS;
        let cell = extent / n as f32;
        // The margin covers the rounding of a point's cell index (a point may sit a
        // thousandth of a cell outside its cell) and of the distance.
        let reach = (cell * 0.5).length() * (1.0 + 4e-3) + 1e-6;
        let side = (0..n * n * n)
            .into_par_iter()
            .map(|k| {
                let c =
                    lo + cell * Vec3::new((k / (n * n)) as f32 + 0.5, ((k / n) % n) as f32 + 0.5, (k % n) as f32 + 0.5);
                match sdf.signed_distance(c) {
                    d if d < -reach => -1,
                    d if d > reach => 1,
                    _ => 0,
                }
            })
            .collect();
        Self { lo, inv_cell: Vec3::splat(n as f32) / extent.max(Vec3::splat(1e-30)), side }
    }

    /// The side of the cell of `p` (0: unknown).
    #[inline]
    fn of(&self, p: Vec3) -> i8 {
        // Truncation is the floor here: only non-negative values get through.
        let g = (p - self.lo) * self.inv_cell;
        let n = SIDE_CELLS as f32;
        if !(g.cmpge(Vec3::ZERO).all() && g.cmplt(Vec3::splat(n)).all()) {
            return 0;
        }
        self.side[(g.x as usize * SIDE_CELLS + g.y as usize) * SIDE_CELLS + g.z as usize]
    }
}

/// Whether each point is inside the closed mesh of `sdf`: the sign of
/// [`MeshSdf::signed_distance`], as [`MeshSdf::contains`] gives it, computed fast (the two
/// agree exactly on a clean mesh; next to sliver triangles, where the pseudo-normal sign
/// itself can be wrong, a point inside a ball certified by a farther query gets the right
/// answer where `contains` might not). Points in a cell of `sides` whose side is certain
/// need no query. The others are visited in Morton order within `lo .. lo + extent`; a point
/// closer to the last queried point `q` than `|d(q)|` lies on the same side as `q` (the ball
/// of radius `|d(q)|` around `q` holds no surface) and needs no query; the rest get a query
/// bounded by `|d(q)| + |p − q|`. Deep inside a round solid, where a nearest-triangle search
/// has to look at most of the mesh, that turns most queries into none.
fn inside_flags(sdf: &MeshSdf, sides: Option<&CellSides>, points: &[Vec3], lo: Vec3, extent: Vec3) -> Vec<bool> {
    let scale = Vec3::splat(1023.0) / extent.max(Vec3::splat(1e-30));
    let mut inside = vec![false; points.len()];
    // Points in a decided cell are settled at once; only the others are ordered and queried.
    let mut order: Vec<(u32, u32)> = Vec::with_capacity(points.len());
    for (i, p) in points.iter().enumerate() {
        match sides.map_or(0, |s| s.of(*p)) {
            0 => {
                let g = ((*p - lo) * scale).clamp(Vec3::ZERO, Vec3::splat(1023.0));
                order.push((morton3([g.x as u64, g.y as u64, g.z as u64]) as u32, i as u32));
            }
            side => inside[i] = side < 0,
        }
    }
    order.sort_unstable();
    let mut last: Option<(Vec3, f32)> = None;
    for &(_, i) in &order {
        let p = points[i as usize];
        let d = match last {
            Some((q, dq)) => {
                let gap = (p - q).length();
                if gap < dq.abs() * (1.0 - 1e-4) - 1e-7 {
                    inside[i as usize] = dq < 0.0;
                    continue;
                }
                let bound = (dq.abs() + gap) * (1.0 + 1e-5) + 1e-7;
                sdf.signed_distance_within(p, bound).unwrap_or_else(|| sdf.signed_distance(p))
            }
            None => sdf.signed_distance(p),
        };
        inside[i as usize] = d < 0.0;
        last = Some((p, d));
    }
    inside
}

/// `n` uniform random points inside the closed mesh `mesh`, by rejection in its bounding box
/// with the inside test of `sdf` ([`MeshSdf::contains`], with distance shortcuts); `sdf` must
/// be built from `mesh`.
///
/// One `u64` is drawn from `rng`; chunk `c` of 8192 candidates uses the ChaCha8
/// stream `c` of that seed, chunks run in parallel and are kept in chunk order (candidates in
/// drawing order), so the points do not depend on the thread count.
///
/// Returns exactly `n` points, unless the mesh encloses (almost) no volume: after
/// `max(10⁶, 1000 n)` candidates, or at once for a flat or non-finite bounding box, it returns
/// the points found so far, fewer than `n` (check the length when the mesh is not known to
/// be a closed, outward solid).
pub fn sample_inside(mesh: &Mesh, sdf: &MeshSdf, n: usize, rng: &mut impl Rng) -> Vec<Vec3> {
    let seed: u64 = rng.random();
    let limit = (1000 * n).max(1_000_000);
    let Some((lo, hi)) = mesh.bounds() else { return Vec::new() };
    let extent = hi - lo;
    if n == 0 || !extent.is_finite() || extent.min_element() <= 0.0 || mesh.faces.is_empty() {
        return Vec::new();
    }
    // Whole cells far from the surface decide their candidates at once.
    let sides = CellSides::new(sdf, lo, extent);
    let chunk = |c: u64| -> Vec<Vec3> {
        let mut r = ChaCha8Rng::seed_from_u64(seed);
        r.set_stream(c);
        let candidates: Vec<Vec3> =
            (0..INSIDE_CHUNK).map(|_| lo + extent * Vec3::new(r.random(), r.random(), r.random())).collect();
        let inside = inside_flags(sdf, Some(&sides), &candidates, lo, extent);
        candidates.into_iter().zip(inside).filter_map(|(p, ok)| ok.then_some(p)).collect()
    };
    let mut out: Vec<Vec3> = Vec::with_capacity(n);
    let mut next = 0u64;
    let mut tried = 0usize;
    while out.len() < n && tried < limit {
        // How many chunks to run now: from the acceptance so far (only speed depends on it).
        let rate = if tried == 0 { 0.25 } else { (out.len() as f64 / tried as f64).max(1e-3) };
        let need = ((n - out.len()) as f64 / rate / INSIDE_CHUNK as f64).ceil() as u64;
        let batch = need.clamp(1, 256);
        let found: Vec<Vec<Vec3>> = (next..next + batch).into_par_iter().map(chunk).collect();
        next += batch;
        tried += batch as usize * INSIDE_CHUNK;
        for f in found {
            out.extend(f);
        }
    }
    out.truncate(n);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::{GridSpec, ScalarGrid};
    use crate::marching_cubes::marching_cubes;
    use crate::mesh_io::test_support::cube;

    fn sphere(r: f32) -> Mesh {
        let spec = GridSpec::covering(Vec3::splat(-r), Vec3::splat(r), r / 25.0, 2);
        marching_cubes(&ScalarGrid::from_fn(spec, |p| p.length() - r), 0.0)
    }

    fn rng(seed: u64) -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(seed)
    }

    #[test]
    fn surface_points_lie_on_a_sphere_mesh_and_cover_it_evenly() {
        let m = sphere(0.1);
        let sdf = MeshSdf::new(&m).unwrap();
        let pts = sample_surface(&m, 20_000, &mut rng(1));
        assert_eq!(pts.len(), 20_000);
        for p in &pts {
            assert!(sdf.signed_distance(*p).abs() < 1e-6, "{p} is off the surface");
        }
        // Every octant holds an eighth of the area.
        let mut octants = [0usize; 8];
        for p in &pts {
            octants[(p.x > 0.0) as usize | ((p.y > 0.0) as usize) << 1 | ((p.z > 0.0) as usize) << 2] += 1;
        }
        for o in octants {
            assert!((o as f64 / 2500.0 - 1.0).abs() < 0.08, "{octants:?}");
        }
    }

    #[test]
    fn faces_are_picked_by_area_and_points_are_uniform_in_a_triangle() {
        // A unit right triangle at z = 0 and one of area 4 at z = 1.
        let m = Mesh::new(
            vec![Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::Z, Vec3::new(2.0, 0.0, 1.0), Vec3::new(0.0, 4.0, 1.0)],
            vec![[0, 1, 2], [3, 4, 5]],
        );
        let s = SurfaceSampler::new(&m).unwrap();
        assert!((s.area() - 4.5).abs() < 1e-9);
        let pts = s.sample_n(40_000, &mut rng(2));
        let big = pts.iter().filter(|p| p.z > 0.5).count() as f64 / pts.len() as f64;
        assert!((big - 4.0 / 4.5).abs() < 0.01, "{big}");
        // In the unit triangle: the corner triangle x + y < 1/2 holds a quarter of the area.
        let small: Vec<_> = pts.iter().filter(|p| p.z < 0.5).collect();
        assert!(small.iter().all(|p| p.x >= 0.0 && p.y >= 0.0 && p.x + p.y <= 1.0 + 1e-6));
        let corner = small.iter().filter(|p| p.x + p.y < 0.5).count() as f64 / small.len() as f64;
        assert!((corner - 0.25).abs() < 0.025, "{corner}");
        let mean = small.iter().fold(Vec3::ZERO, |a, p| a + **p) / small.len() as f32;
        assert!((mean - Vec3::new(1.0 / 3.0, 1.0 / 3.0, 0.0)).length() < 0.02, "{mean}");
    }

    #[test]
    fn surface_of_a_mesh_without_area_is_an_error() {
        assert!(matches!(SurfaceSampler::new(&Mesh::default()), Err(SamplingError::NoArea)));
        let flat = Mesh::new(vec![Vec3::ZERO, Vec3::X, Vec3::X * 2.0], vec![[0, 1, 2]]);
        assert!(matches!(SurfaceSampler::new(&flat), Err(SamplingError::NoArea)));
        assert!(sample_surface(&flat, 3, &mut rng(0)).is_empty());
        let mut nan = flat.clone();
        nan.vertices[1].y = f32::INFINITY;
        assert!(matches!(SurfaceSampler::new(&nan), Err(SamplingError::NonFinite { vertex: 1 })));
    }

    /// A ball of voxels through marching cubes: vertices at edge midpoints, no slivers.
    fn voxel_ball(r_voxels: f32, voxel_m: f32) -> Mesh {
        let n = (2.0 * r_voxels) as usize + 5;
        let c = (n as f32 - 1.0) / 2.0;
        let mut g = crate::morphology::VoxelGrid::new(Vec3::splat(-c * voxel_m), voxel_m, [n, n, n]);
        for k in 0..n {
            for j in 0..n {
                for i in 0..n {
                    g.set(i, j, k, Vec3::new(i as f32 - c, j as f32 - c, k as f32 - c).length() < r_voxels);
                }
            }
        }
        marching_cubes(&g.to_field(), 0.0)
    }

    #[test]
    fn inside_flags_equal_contains_and_the_analytic_answer() {
        let random = |m: &Mesh, n: usize| {
            let (lo, hi) = m.bounds().unwrap();
            let (lo, hi) = (lo - (hi - lo) * 0.2, hi + (hi - lo) * 0.2);
            let mut r = rng(8);
            let pts: Vec<Vec3> =
                (0..n).map(|_| lo + (hi - lo) * Vec3::new(r.random(), r.random(), r.random())).collect();
            (pts, lo, hi - lo)
        };
        // On a clean mesh the shortcuts (the previous point's distance, the cells far from the
        // surface) give exactly `contains`.
        for m in [voxel_ball(20.0, 0.005), cube()] {
            let sdf = MeshSdf::new(&m).unwrap();
            let (pts, lo, ext) = random(&m, 20_000);
            let sides = CellSides::new(&sdf, lo, ext);
            let decided = pts.iter().filter(|p| sides.of(**p) != 0).count();
            assert!(decided > pts.len() / 2, "{decided} of {} decided by their cell", pts.len());
            for cells in [None, Some(&sides)] {
                let flags = inside_flags(&sdf, cells, &pts, lo, ext);
                assert!(pts.iter().zip(&flags).all(|(p, f)| sdf.contains(*p) == *f));
                assert!(flags.iter().any(|f| *f) && flags.iter().any(|f| !*f));
            }
        }
        // A marching-cubes sphere of an SDF has sliver triangles where the surface passes
        // through grid nodes, and `contains` can be wrong next to them; the flags must still be
        // right wherever the answer is clear.
        let m = sphere(0.1);
        let sdf = MeshSdf::new(&m).unwrap();
        let (pts, lo, ext) = random(&m, 20_000);
        let flags = inside_flags(&sdf, Some(&CellSides::new(&sdf, lo, ext)), &pts, lo, ext);
        for (p, f) in pts.iter().zip(&flags) {
            if (p.length() - 0.1).abs() > 0.001 {
                assert_eq!(*f, p.length() < 0.1, "at {p}");
            }
        }
    }

    #[test]
    fn inside_points_of_a_cube_are_inside_exact_in_number_and_uniform() {
        let m = cube();
        let sdf = MeshSdf::new(&m).unwrap();
        let pts = sample_inside(&m, &sdf, 30_001, &mut rng(3));
        assert_eq!(pts.len(), 30_001);
        assert!(pts.iter().all(|p| p.min_element() >= 0.0 && p.max_element() <= 1.0));
        let mean = pts.iter().fold(Vec3::ZERO, |a, p| a + *p) / pts.len() as f32;
        assert!((mean - Vec3::splat(0.5)).length() < 0.01, "{mean}");
    }

    #[test]
    fn inside_points_of_a_sphere_match_its_volume_fraction() {
        // Every point is inside the analytic sphere (up to the mesh's faceting), and about
        // π/6 of the candidates were accepted, which the points' spread confirms.
        let m = sphere(0.1);
        let sdf = MeshSdf::new(&m).unwrap();
        let pts = sample_inside(&m, &sdf, 20_000, &mut rng(4));
        assert!(pts.iter().all(|p| p.length() < 0.1 + 1e-4));
        // For a uniform ball, E|p|² = 3r²/5.
        let m2 = pts.iter().map(|p| p.length_squared() as f64).sum::<f64>() / pts.len() as f64;
        assert!((m2 / (0.6 * 0.01) - 1.0).abs() < 0.02, "{m2}");
    }

    #[test]
    fn inside_sampling_does_not_depend_on_the_thread_count() {
        let m = sphere(0.05);
        let sdf = MeshSdf::new(&m).unwrap();
        let run = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| sample_inside(&m, &sdf, 50_000, &mut rng(9)))
        };
        let one = run(1);
        assert_eq!(one, run(3));
        assert_eq!(one, sample_inside(&m, &sdf, 50_000, &mut rng(9)));
        assert_ne!(one, sample_inside(&m, &sdf, 50_000, &mut rng(10)));
        // A prefix of a longer run: the chunk order, not the batch size, fixes the points.
        assert_eq!(one[..1000], sample_inside(&m, &sdf, 1000, &mut rng(9))[..]);
    }

    #[test]
    fn a_mesh_without_volume_gives_no_inside_points_and_terminates() {
        let flat = Mesh::new(vec![Vec3::ZERO, Vec3::X, Vec3::Y], vec![[0, 1, 2]]);
        let sdf = MeshSdf::new(&flat).unwrap();
        assert!(sample_inside(&flat, &sdf, 10, &mut rng(0)).is_empty());
        // Two tiny tetrahedra at opposite corners of a unit box: about 1e-12 of the box is
        // inside, so the candidate cap ends the search with nothing.
        let tet = |o: Vec3, e: f32| {
            Mesh::new(
                vec![o, o + Vec3::X * e, o + Vec3::Y * e, o + Vec3::Z * e],
                vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
            )
        };
        let (a, b) = (tet(Vec3::ZERO, 1e-4), tet(Vec3::ONE, 1e-4));
        let mut two = a.clone();
        two.vertices.extend(&b.vertices);
        two.faces.extend(b.faces.iter().map(|f| f.map(|v| v + 4)));
        assert!(two.signed_volume() > 0.0);
        let sdf = MeshSdf::new(&two).unwrap();
        assert!(sample_inside(&two, &sdf, 10, &mut rng(0)).len() < 10);
    }
}
