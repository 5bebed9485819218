//! Boolean operations (union, intersection, difference) of closed meshes, through manifold3d
//! (the `manifold-rs` bindings).
//!
//! manifold3d only accepts closed, manifold meshes, and it does not say so when it refuses
//! one: `manifold_rs::Manifold::from_mesh` of an open or non-manifold mesh silently gives an
//! **empty** manifold (the C++ constructor marks `Error::NotManifold` and drops everything, and
//! the bindings do not expose the status), and a boolean with such a refused operand quietly
//! comes out empty as well (the error status propagates), hair and all. So [`mesh_boolean`]
//! checks both inputs with [`TopologyReport`] and says what is wrong, checks that manifold3d
//! accepted them (non-empty), and checks that the result is non-empty, closed and manifold.
//!
//! manifold3d 3.0 (as vendored by manifold-rs 0.7) by default collapses edges inside groups
//! of coplanar triangles when it builds a solid and after a boolean (`SimplifyTopology`, the
//! `cleanupTriangles` execution parameter): a marching-cubes hair mesh of 641 240 triangles
//! came back from the union with the bust with 270 898 long, thin ones. manifold3d 3.5 (the
//! Python peer's) keeps the input triangles. We switch that cleanup off (through a small C++
//! shim, `cpp/manifold_params.cpp`, since the bindings do not expose the parameter), so the
//! union keeps the input triangulation away from the intersection curves, like the peer: the
//! same solid, and the peer's face count (649 970 vs 655 888 on wavy_10k).
//!
//! The meshes must also be **outward**: an inside-out mesh is a valid manifold for manifold3d
//! (a solid of negative volume) and gives a meaningless result, so it is refused too.

use std::fmt;

use glam::Vec3;

use crate::topology::{is_closed_manifold_outward, TopologyReport};
use crate::Mesh;

/// Which boolean operation [`mesh_boolean`] computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BooleanOp {
    /// `a ∪ b`.
    Union,
    /// `a ∩ b`.
    Intersection,
    /// `a − b`.
    Difference,
}

impl fmt::Display for BooleanOp {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            BooleanOp::Union => "union",
            BooleanOp::Intersection => "intersection",
            BooleanOp::Difference => "difference",
        })
    }
}

/// Which input of [`mesh_boolean`] an error is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Operand {
    /// The first mesh (`a`).
    First,
    /// The second mesh (`b`).
    Second,
}

impl fmt::Display for Operand {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Operand::First => "first mesh (a)",
            Operand::Second => "second mesh (b)",
        })
    }
}

/// Why a boolean operation was refused or failed. Each message says how to fix it.
#[derive(Debug, thiserror::Error)]
pub enum BooleanError {
    /// An input has no faces.
    #[error("the {operand} has no faces: a boolean needs two solids")]
    EmptyInput { operand: Operand },
    /// An input has a vertex with a NaN or infinite coordinate.
    #[error("the {operand} has a non-finite vertex position (vertex {vertex}): fix or drop it before the boolean")]
    NonFinite { operand: Operand, vertex: usize },
    /// An input has boundary edges (holes).
    #[error(
        "the {operand} is not closed: weld coincident vertices first (`weld::weld`), then close its holes; {summary}"
    )]
    NotClosed { operand: Operand, summary: String },
    /// An input has edges with more than two faces or vertices with several fans.
    #[error(
        "the {operand} is not manifold: split it into separate solids or remesh it (e.g. through an occupancy grid and marching cubes); {summary}"
    )]
    NotManifold { operand: Operand, summary: String },
    /// An input has flipped faces or is inside out.
    #[error(
        "the {operand} is not oriented outward (faces counter-clockwise seen from outside, positive volume): if it is only inside out, flip it with `topology::orient_outward`; {summary}"
    )]
    NotOutward { operand: Operand, summary: String },
    /// manifold3d turned an input that passed the topology checks into an empty solid.
    #[error(
        "manifold3d rejected the {operand} (it gave an empty solid), although it is closed and manifold by index: \
         it probably has coincident or degenerate triangles; weld it with an absolute tolerance or remesh it"
    )]
    Rejected { operand: Operand },
    /// The result has no triangles.
    #[error(
        "the {op} is empty: for an intersection the meshes do not overlap, for a difference the second covers the first"
    )]
    EmptyResult { op: BooleanOp },
    /// The result is not a closed, manifold, outward mesh (should not happen with valid inputs).
    #[error(
        "the {op} from manifold3d is not a closed, manifold, outward mesh; please report this with both inputs; {summary}"
    )]
    BadResult { op: BooleanOp, summary: String },
}

/// Checks that `mesh` is a closed, manifold, outward, finite mesh (what [`mesh_boolean`]
/// checks of each input), e.g. once for a bust that many booleans use.
pub fn check_solid(mesh: &Mesh) -> Result<(), BooleanError> {
    check_input(mesh, Operand::Second)
}

/// Checks that `mesh` is a closed, manifold, outward, finite mesh.
fn check_input(mesh: &Mesh, operand: Operand) -> Result<(), BooleanError> {
    if mesh.faces.is_empty() {
        return Err(BooleanError::EmptyInput { operand });
    }
    if let Some(vertex) = mesh.vertices.iter().position(|v| !v.is_finite()) {
        return Err(BooleanError::NonFinite { operand, vertex });
    }
    if is_closed_manifold_outward(mesh) {
        return Ok(());
    }
    // Something is wrong: the full report says what.
    let report = TopologyReport::of(mesh);
    if !report.is_closed() || report.invalid_faces > 0 {
        return Err(BooleanError::NotClosed { operand, summary: report.summary() });
    }
    if !report.is_manifold() {
        return Err(BooleanError::NotManifold { operand, summary: report.summary() });
    }
    if !report.is_oriented_outward() {
        return Err(BooleanError::NotOutward { operand, summary: report.summary() });
    }
    Ok(())
}

/// `face` rotated (orientation kept) so that its smallest vertex index comes first.
fn smallest_first([a, b, c]: [u32; 3]) -> [u32; 3] {
    if b < a && b < c {
        [b, c, a]
    } else if c < a && c < b {
        [c, a, b]
    } else {
        [a, b, c]
    }
}

extern "C" {
    fn hairtool_manifold_set_cleanup_triangles(on: bool);
    #[cfg(test)]
    fn hairtool_manifold_cleanup_triangles() -> bool;
}

/// Switches manifold3d's triangle cleanup off, once per process (a global of the C++ library,
/// set before the first solid is built; see the module docs).
fn keep_input_triangles() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    // SAFETY: the shim writes one bool of manifold3d's static parameters, before any thread
    // builds a solid (`Once` blocks the others until it is done).
    ONCE.call_once(|| unsafe { hairtool_manifold_set_cleanup_triangles(false) });
}

/// Whether manifold3d's triangle cleanup is on (off once a boolean has run here).
#[cfg(test)]
fn cleanup_triangles() -> bool {
    // SAFETY: reads one bool of manifold3d's static parameters.
    unsafe { hairtool_manifold_cleanup_triangles() }
}

/// Our mesh as a manifold3d solid; `None` when manifold3d refuses it (empty result).
///
/// Every face is passed with its smallest vertex index first. manifold3d 3.0 groups coplanar
/// triangles into faces (`Impl::CreateFaces`) using a per-triangle area that it only writes
/// when the triangle's first half-edge runs from a lower to a higher vertex index, and reads
/// uninitialised memory for the others: the grouping, hence the simplified result (its face
/// count, up to ±2 % on the hair), then depended on leftover heap contents and changed from
/// call to call. With the smallest index first, every area is written and the result is
/// deterministic.
fn to_manifold(mesh: &Mesh) -> Option<manifold_rs::Manifold> {
    let vertices: Vec<f32> = mesh.vertices.iter().flat_map(|v| v.to_array()).collect();
    let indices: Vec<u32> = mesh.faces.iter().flat_map(|&f| smallest_first(f)).collect();
    let m = manifold_rs::Manifold::from_mesh(manifold_rs::Mesh::new(&vertices, &indices));
    (!m.is_empty()).then_some(m)
}

/// A manifold3d solid as our mesh (positions only).
fn from_manifold(m: &manifold_rs::Manifold) -> Mesh {
    let out = m.to_mesh();
    let stride = (out.num_props() as usize).max(3);
    let props = out.vertices();
    let vertices = props.chunks_exact(stride).map(|p| Vec3::new(p[0], p[1], p[2])).collect();
    let faces = out.indices().chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect();
    Mesh::new(vertices, faces)
}

/// `a op b` of two closed, manifold, outward meshes, through manifold3d.
///
/// Both inputs are checked ([`TopologyReport`]); the result is checked to be non-empty,
/// closed, manifold and outward. The result's vertices are manifold3d's (new vertices along the
/// intersection curves, input vertices kept elsewhere, in another order).
pub fn mesh_boolean(a: &Mesh, b: &Mesh, op: BooleanOp) -> Result<Mesh, BooleanError> {
    // The topology checks run beside manifold3d's own (single-threaded) conversion of the
    // inputs, which copes with any input (it refuses bad ones with an empty solid); a failed
    // check wins over whatever manifold3d made of the mesh.
    let mut checks = Ok(());
    let result = rayon::scope(|s| {
        s.spawn(|_| checks = check_input(a, Operand::First).and_then(|()| check_input(b, Operand::Second)));
        mesh_boolean_prechecked(a, b, op)
    });
    checks?;
    result
}

/// [`mesh_boolean`] of meshes the caller has already checked closed, manifold, outward and
/// finite (a marching-cubes surface checked by its maker, a bust checked at load): the same
/// result without the input checks (0.15 s on a 650 k-triangle hair mesh). manifold3d's
/// refusal of an input and the result are still checked.
pub fn mesh_boolean_prechecked(a: &Mesh, b: &Mesh, op: BooleanOp) -> Result<Mesh, BooleanError> {
    for (m, operand) in [(a, Operand::First), (b, Operand::Second)] {
        if m.faces.is_empty() {
            return Err(BooleanError::EmptyInput { operand });
        }
    }
    check_result(run_manifold(a, b, op)?, op)
}

/// The result of a boolean, if it is a closed, manifold, outward mesh.
fn check_result(mesh: Mesh, op: BooleanOp) -> Result<Mesh, BooleanError> {
    if is_closed_manifold_outward(&mesh) {
        return Ok(mesh);
    }
    let report = TopologyReport::of(&mesh);
    if !report.is_closed() || !report.is_manifold() || !report.is_oriented_outward() || report.invalid_faces > 0 {
        return Err(BooleanError::BadResult { op, summary: report.summary() });
    }
    Ok(mesh)
}

/// The manifold3d part of [`mesh_boolean`]: convert, operate, convert back, refusing empty
/// solids. (manifold-rs objects are not `Send`; they live and die on this thread.)
fn run_manifold(a: &Mesh, b: &Mesh, op: BooleanOp) -> Result<Mesh, BooleanError> {
    keep_input_triangles();
    let ma = to_manifold(a).ok_or(BooleanError::Rejected { operand: Operand::First })?;
    let mb = to_manifold(b).ok_or(BooleanError::Rejected { operand: Operand::Second })?;
    let result = match op {
        BooleanOp::Union => ma.union(&mb),
        BooleanOp::Intersection => ma.intersection(&mb),
        BooleanOp::Difference => ma.difference(&mb),
    };
    if result.is_empty() {
        return Err(BooleanError::EmptyResult { op });
    }
    let mesh = from_manifold(&result);
    if mesh.faces.is_empty() {
        return Err(BooleanError::EmptyResult { op });
    }
    Ok(mesh)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh_io::test_support::{cube, cube_at};
    use crate::topology::flip_faces;

    fn merged(a: &Mesh, b: &Mesh) -> Mesh {
        let n = a.vertices.len() as u32;
        let mut m = a.clone();
        m.vertices.extend(&b.vertices);
        m.faces.extend(b.faces.iter().map(|f| f.map(|v| v + n)));
        m
    }

    #[test]
    fn overlapping_cubes_give_exact_volumes() {
        let a = cube();
        let b = cube_at(Vec3::splat(0.5));
        for (op, want) in
            [(BooleanOp::Union, 2.0 - 0.125), (BooleanOp::Intersection, 0.125), (BooleanOp::Difference, 1.0 - 0.125)]
        {
            let m = mesh_boolean(&a, &b, op).unwrap();
            let r = TopologyReport::of(&m);
            assert!(r.is_closed() && r.is_manifold() && r.is_oriented_outward(), "{op}: {}", r.summary());
            assert!((m.signed_volume() - want).abs() < 1e-5, "{op}: volume {} vs {want}", m.signed_volume());
        }
    }

    #[test]
    fn manifold_rs_from_mesh_silently_returns_empty_for_bad_input() {
        // Pins the behaviour the guards in `mesh_boolean` exist for.
        let mut open = cube();
        open.faces.pop();
        assert!(to_manifold(&open).is_none(), "manifold3d accepted an open cube");
        let closed = to_manifold(&cube()).unwrap();
        // And a union with that refused solid quietly comes out empty: an unchecked union
        // with a bad bust would lose the hair too.
        let empty = manifold_rs::Manifold::from_mesh(manifold_rs::Mesh::new(
            &open.vertices.iter().flat_map(|v| v.to_array()).collect::<Vec<_>>(),
            &open.faces.iter().flatten().copied().collect::<Vec<_>>(),
        ));
        assert!(empty.is_empty());
        let u = closed.union(&empty);
        assert!(u.is_empty() && from_manifold(&u).faces.is_empty());
    }

    #[test]
    fn bad_inputs_are_refused_with_the_reason() {
        let good = cube();
        let mut open = cube();
        open.faces.pop();
        let e = mesh_boolean(&open, &good, BooleanOp::Union).unwrap_err();
        assert!(matches!(e, BooleanError::NotClosed { operand: Operand::First, .. }), "{e}");
        assert!(e.to_string().contains("weld"), "{e}");

        let mut inside_out = cube();
        flip_faces(&mut inside_out);
        let e = mesh_boolean(&good, &inside_out, BooleanOp::Union).unwrap_err();
        assert!(matches!(e, BooleanError::NotOutward { operand: Operand::Second, .. }), "{e}");
        assert!(e.to_string().contains("orient_outward"), "{e}");

        // Two cubes sharing an edge: closed, but the shared edge has four faces.
        let mut touching = merged(&cube(), &cube_at(Vec3::new(1.0, 1.0, 0.0)));
        crate::weld::weld(&mut touching, crate::weld::WeldTolerance::default());
        let e = mesh_boolean(&touching, &good, BooleanOp::Union).unwrap_err();
        assert!(matches!(e, BooleanError::NotManifold { .. }), "{e}");

        let mut nan = cube();
        nan.vertices[3].x = f32::NAN;
        let e = mesh_boolean(&good, &nan, BooleanOp::Union).unwrap_err();
        assert!(matches!(e, BooleanError::NonFinite { vertex: 3, .. }), "{e}");

        let e = mesh_boolean(&Mesh::default(), &good, BooleanOp::Union).unwrap_err();
        assert!(matches!(e, BooleanError::EmptyInput { .. }), "{e}");
    }

    /// A voxel ball through marching cubes: large flat areas, which manifold3d's cleanup merges.
    fn voxel_ball(r_voxels: f32, voxel_m: f32, centre: Vec3) -> Mesh {
        let n = (2.0 * r_voxels) as usize + 5;
        let c = (n as f32 - 1.0) / 2.0;
        let origin = centre - Vec3::splat(c * voxel_m);
        let mut g = crate::morphology::VoxelGrid::new(origin, voxel_m, [n, n, n]);
        for k in 0..n {
            for j in 0..n {
                for i in 0..n {
                    let d = Vec3::new(i as f32 - c, j as f32 - c, k as f32 - c).length();
                    g.set(i, j, k, d < r_voxels);
                }
            }
        }
        crate::marching_cubes::marching_cubes(&g.to_field(), 0.0)
    }

    #[test]
    fn union_is_deterministic_despite_manifold3d_reading_uninitialised_face_areas() {
        let a = voxel_ball(30.0, 0.003, Vec3::ZERO);
        let b = voxel_ball(20.0, 0.003, Vec3::new(0.08, 0.01, 0.0));
        let first = mesh_boolean(&a, &b, BooleanOp::Union).unwrap();
        // Most input faces come back: the flat areas are not merged (cleanup off), only the
        // parts of each ball inside the other are gone.
        assert!(
            first.faces.len() > (a.faces.len() + b.faces.len()) * 3 / 4,
            "{} of {} + {}",
            first.faces.len(),
            a.faces.len(),
            b.faces.len()
        );
        for round in 0..4 {
            // Leave non-zero garbage where manifold3d's next buffers will come from.
            let garbage: Vec<f64> = (0..(a.faces.len() * 4)).map(|i| (i as f64 * 0.618).fract() * 1e3).collect();
            std::hint::black_box(&garbage);
            drop(garbage);
            let again = mesh_boolean(&a, &b, BooleanOp::Union).unwrap();
            assert_eq!(again.faces.len(), first.faces.len(), "round {round}");
            assert!(again == first, "round {round}: same face count, different mesh");
        }
    }

    #[test]
    fn disjoint_intersection_is_an_empty_result_error() {
        let e = mesh_boolean(&cube(), &cube_at(Vec3::splat(3.0)), BooleanOp::Intersection).unwrap_err();
        assert!(matches!(e, BooleanError::EmptyResult { op: BooleanOp::Intersection }), "{e}");
        // Disjoint union keeps both solids.
        let u = mesh_boolean(&cube(), &cube_at(Vec3::splat(3.0)), BooleanOp::Union).unwrap();
        assert!((u.signed_volume() - 2.0).abs() < 1e-5);
    }

    #[test]
    fn union_of_marching_cubes_spheres_matches_the_analytic_volume() {
        use crate::grid::{GridSpec, ScalarGrid};
        use crate::marching_cubes::marching_cubes;
        let r = 0.1f32;
        let (ca, cb) = (Vec3::ZERO, Vec3::new(0.1, 0.0, 0.0));
        let sphere = |c: Vec3| {
            let spec = GridSpec::covering(c - Vec3::splat(r), c + Vec3::splat(r), 0.004, 2);
            marching_cubes(&ScalarGrid::from_fn(spec, |p| (p - c).length() - r), 0.0)
        };
        let (a, b) = (sphere(ca), sphere(cb));
        let u = mesh_boolean(&a, &b, BooleanOp::Union).unwrap();
        let i = mesh_boolean(&a, &b, BooleanOp::Intersection).unwrap();
        // Inclusion–exclusion holds exactly for the meshes themselves.
        let (va, vb) = (a.signed_volume(), b.signed_volume());
        assert!((u.signed_volume() + i.signed_volume() - va - vb).abs() < 1e-6 * va);
        // Lens of two spheres of radius r at distance d: π(4r + d)(2r − d)² / 12.
        let (rf, d) = (r as f64, 0.1f64);
        let lens = std::f64::consts::PI * (4.0 * rf + d) * (2.0 * rf - d).powi(2) / 12.0;
        assert!((i.signed_volume() / lens - 1.0).abs() < 0.02, "{} vs {lens}", i.signed_volume());
    }

    #[test]
    fn a_union_keeps_the_input_triangles_away_from_the_intersection() {
        // A marching-cubes sphere (many coplanar neighbours on a coarse grid) and a cube that
        // overlaps a small part of it: manifold3d's default cleanup would merge the flat
        // patches; with it off, every sphere triangle outside the cube comes back unchanged.
        use crate::grid::{GridSpec, ScalarGrid};
        use crate::marching_cubes::marching_cubes;
        let r = 0.1f32;
        let spec = GridSpec::covering(Vec3::splat(-r), Vec3::splat(r), 0.01, 2);
        let sphere = marching_cubes(&ScalarGrid::from_fn(spec, |p| p.length() - r), 0.0);
        let far = cube_at(Vec3::splat(5.0));
        let u = mesh_boolean_prechecked(&sphere, &far, BooleanOp::Union).unwrap();
        assert!(!cleanup_triangles());
        assert_eq!(u.faces.len(), sphere.faces.len() + far.faces.len());
        // Overlapping: the sphere's triangles that do not reach into the cube are all there.
        let mut box_ = cube();
        for v in &mut box_.vertices {
            *v = *v * 0.05 + Vec3::new(0.08, -0.025, -0.025);
        }
        let u = mesh_boolean(&sphere, &box_, BooleanOp::Union).unwrap();
        let key = |m: &Mesh, f: [u32; 3]| {
            let mut k = f.map(|i| m.vertices[i as usize].to_array().map(f32::to_bits));
            k.sort();
            k
        };
        let have: std::collections::HashSet<_> = u.faces.iter().map(|&f| key(&u, f)).collect();
        let outside = |f: &[u32; 3]| f.iter().all(|&i| sphere.vertices[i as usize].x < 0.07);
        let kept = sphere.faces.iter().filter(|f| outside(f)).filter(|&&f| have.contains(&key(&sphere, f))).count();
        assert_eq!(kept, sphere.faces.iter().filter(|f| outside(f)).count());
        assert!(mesh_boolean_prechecked(&Mesh::default(), &far, BooleanOp::Union).is_err());
        assert!(check_solid(&sphere).is_ok());
        let mut open = cube();
        open.faces.pop();
        assert!(matches!(check_solid(&open), Err(BooleanError::NotClosed { .. })));
    }
}
