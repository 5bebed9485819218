//! Topology checks of a triangle mesh: closedness, manifoldness, orientation, components,
//! genus, signed volume.
//!
//! The checks work on vertex indices, so a mesh stored with one vertex per face corner must be
//! [`crate::weld`]ed first. Definitions used by [`TopologyReport`]:
//!
//! * an **edge** is an unordered pair of vertices used by at least one face; a **boundary**
//!   edge is used by one face, a **non-manifold** edge by more than two;
//! * a **non-manifold vertex** has incident faces that form more than one fan (faces joined
//!   through the manifold, two-face edges at that vertex), e.g. two cones touching at their
//!   tips, or the ends of an edge shared by two cubes;
//! * an **inconsistently oriented** edge is used by two faces that traverse it in the same
//!   direction (one of them is flipped);
//! * a **degenerate** face repeats a vertex index or has exactly zero area. Faces that repeat
//!   an index are left out of the edge, component and volume computations; zero-area faces
//!   with three distinct indices take part;
//! * **components** are the sets of faces connected through shared vertices. For every
//!   component the Euler characteristic `χ = V − E + F` is reported, and the genus
//!   `(2 − χ) / 2` when the component is closed and manifold (assuming it is orientable, which
//!   consistent orientation confirms);
//! * the **signed volume** is `Σ a·(b×c) / 6` over faces: positive for a closed mesh whose
//!   faces are counter-clockwise seen from outside.

use glam::{DVec3, Vec3};
use serde::Serialize;

use crate::Mesh;

/// How many examples of each defect a report keeps.
pub const MAX_EXAMPLES: usize = 5;

/// An edge named in a report, with its endpoint positions so a message can say where it is.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EdgeExample {
    /// The two vertex indices.
    pub vertices: [u32; 2],
    /// Their positions.
    pub positions: [[f32; 3]; 2],
    /// How many faces use the edge.
    pub faces: usize,
}

/// A vertex named in a report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VertexExample {
    /// The vertex index.
    pub vertex: u32,
    /// Its position.
    pub position: [f32; 3],
}

/// One connected component (faces connected through shared vertices).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ComponentReport {
    /// Vertices used by the component's faces.
    pub vertices: usize,
    /// Non-degenerate faces.
    pub faces: usize,
    /// Distinct edges.
    pub edges: usize,
    /// Edges used by one face.
    pub boundary_edges: usize,
    /// Edges used by more than two faces.
    pub non_manifold_edges: usize,
    /// True when the component has no boundary edge.
    pub closed: bool,
    /// `V − E + F`.
    pub euler_characteristic: i64,
    /// `(2 − χ) / 2`, for closed components without non-manifold edges or vertices.
    pub genus: Option<i64>,
    /// Signed volume of the component (meaningful when closed).
    pub signed_volume: f64,
}

/// Everything [`TopologyReport::of`] finds about a mesh (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TopologyReport {
    /// Vertex count (used or not).
    pub vertices: usize,
    /// Face count.
    pub faces: usize,
    /// Distinct edges.
    pub edges: usize,
    /// Edges used by one face.
    pub boundary_edges: usize,
    /// A few boundary edges.
    pub boundary_examples: Vec<EdgeExample>,
    /// Edges used by more than two faces.
    pub non_manifold_edges: usize,
    /// A few non-manifold edges.
    pub non_manifold_edge_examples: Vec<EdgeExample>,
    /// Vertices whose faces form more than one fan.
    pub non_manifold_vertices: usize,
    /// A few non-manifold vertices.
    pub non_manifold_vertex_examples: Vec<VertexExample>,
    /// Edges whose two faces traverse them in the same direction.
    pub inconsistent_edges: usize,
    /// A few inconsistently oriented edges.
    pub inconsistent_edge_examples: Vec<EdgeExample>,
    /// Faces that repeat a vertex or have zero area.
    pub degenerate_faces: usize,
    /// Indices of a few degenerate faces.
    pub degenerate_face_examples: Vec<usize>,
    /// Faces that index a vertex that does not exist (left out of everything else).
    pub invalid_faces: usize,
    /// Vertices used by no face.
    pub unused_vertices: usize,
    /// Connected components, largest (by faces) first.
    pub components: Vec<ComponentReport>,
    /// `V − E + F` over the used vertices.
    pub euler_characteristic: i64,
    /// Signed volume (positive when closed and oriented outward).
    pub signed_volume: f64,
    /// Total area.
    pub area: f64,
}

/// A directed use of an edge by a face: (key = min << 32 | max, face, forward = from min).
type HalfEdge = (u64, u32, bool);

/// Disjoint sets with path halving.
struct UnionFind(Vec<u32>);

impl UnionFind {
    fn new(n: usize) -> Self {
        Self((0..n as u32).collect())
    }

    fn find(&mut self, mut x: u32) -> u32 {
        while self.0[x as usize] != x {
            let up = self.0[self.0[x as usize] as usize];
            self.0[x as usize] = up;
            x = up;
        }
        x
    }

    fn union(&mut self, a: u32, b: u32) {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra != rb {
            self.0[ra.max(rb) as usize] = ra.min(rb);
        }
    }
}

fn edge_ends(key: u64) -> [u32; 2] {
    [(key >> 32) as u32, key as u32]
}

fn corner_of(face: &[u32; 3], v: u32) -> u32 {
    face.iter().position(|&x| x == v).unwrap_or(0) as u32
}

/// Per-analysis state shared by the helper passes.
struct Analysis<'a> {
    mesh: &'a Mesh,
    /// Faces taking part (indices valid and distinct).
    good: Vec<bool>,
}

impl Analysis<'_> {
    fn edge_example(&self, key: u64, faces: usize) -> EdgeExample {
        let v = edge_ends(key);
        EdgeExample { vertices: v, positions: v.map(|i| self.mesh.vertices[i as usize].to_array()), faces }
    }

    fn half_edges(&self) -> Vec<HalfEdge> {
        let mut out = Vec::with_capacity(3 * self.mesh.faces.len());
        for (f, face) in self.mesh.faces.iter().enumerate().filter(|(f, _)| self.good[*f]) {
            for k in 0..3 {
                let (a, b) = (face[k], face[(k + 1) % 3]);
                out.push(((a.min(b) as u64) << 32 | a.max(b) as u64, f as u32, a < b));
            }
        }
        out.sort_unstable();
        out
    }
}

fn dvec(v: Vec3) -> DVec3 {
    v.as_dvec3()
}

impl TopologyReport {
    /// Analyses `mesh`. Runs in O(F log F); never panics, whatever the faces index.
    pub fn of(mesh: &Mesh) -> Self {
        let n = mesh.vertices.len();
        let valid: Vec<bool> = mesh.faces.iter().map(|f| f.iter().all(|&v| (v as usize) < n)).collect();
        let repeats = |f: &[u32; 3]| f[0] == f[1] || f[1] == f[2] || f[0] == f[2];
        let good: Vec<bool> = mesh.faces.iter().zip(&valid).map(|(f, &ok)| ok && !repeats(f)).collect();
        let a = Analysis { mesh, good };
        let mut report = Self::empty(mesh, &valid);
        report.faces_and_area(&a, &valid);
        let half = a.half_edges();
        let mut corners = UnionFind::new(3 * mesh.faces.len());
        report.edges_pass(&a, &half, &mut corners);
        report.vertex_fans(&a, &mut corners);
        report.components_pass(&a, &half);
        report
    }

    fn empty(mesh: &Mesh, valid: &[bool]) -> Self {
        Self {
            vertices: mesh.vertices.len(),
            faces: mesh.faces.len(),
            edges: 0,
            boundary_edges: 0,
            boundary_examples: Vec::new(),
            non_manifold_edges: 0,
            non_manifold_edge_examples: Vec::new(),
            non_manifold_vertices: 0,
            non_manifold_vertex_examples: Vec::new(),
            inconsistent_edges: 0,
            inconsistent_edge_examples: Vec::new(),
            degenerate_faces: 0,
            degenerate_face_examples: Vec::new(),
            invalid_faces: valid.iter().filter(|&&v| !v).count(),
            unused_vertices: 0,
            components: Vec::new(),
            euler_characteristic: 0,
            signed_volume: 0.0,
            area: 0.0,
        }
    }

    /// Degenerate faces, area and volume.
    fn faces_and_area(&mut self, a: &Analysis<'_>, valid: &[bool]) {
        for (f, face) in a.mesh.faces.iter().enumerate().filter(|(f, _)| valid[*f]) {
            let [p, q, r] = face.map(|v| dvec(a.mesh.vertices[v as usize]));
            let cross = (q - p).cross(r - p);
            self.area += 0.5 * cross.length();
            if !a.good[f] || cross == DVec3::ZERO {
                self.degenerate_faces += 1;
                if self.degenerate_face_examples.len() < MAX_EXAMPLES {
                    self.degenerate_face_examples.push(f);
                }
            }
            if a.good[f] {
                self.signed_volume += p.dot(q.cross(r)) / 6.0;
            }
        }
    }

    /// Edge classes; joins the corners around each two-face edge for the fan test.
    fn edges_pass(&mut self, a: &Analysis<'_>, half: &[HalfEdge], corners: &mut UnionFind) {
        for group in half.chunk_by(|x, y| x.0 == y.0) {
            let key = group[0].0;
            self.edges += 1;
            let push = |list: &mut Vec<EdgeExample>| {
                if list.len() < MAX_EXAMPLES {
                    list.push(a.edge_example(key, group.len()));
                }
            };
            match group.len() {
                1 => {
                    self.boundary_edges += 1;
                    push(&mut self.boundary_examples);
                }
                2 if group[0].2 == group[1].2 => {
                    self.inconsistent_edges += 1;
                    push(&mut self.inconsistent_edge_examples);
                }
                2 => {}
                _ => {
                    self.non_manifold_edges += 1;
                    push(&mut self.non_manifold_edge_examples);
                }
            }
            if group.len() != 2 {
                continue;
            }
            for v in edge_ends(key) {
                let corner = |&(_, f, _): &HalfEdge| 3 * f + corner_of(&a.mesh.faces[f as usize], v);
                let first = corner(&group[0]);
                for h in &group[1..] {
                    corners.union(first, corner(h));
                }
            }
        }
    }

    /// Vertices whose corners fall into more than one fan; unused vertices.
    fn vertex_fans(&mut self, a: &Analysis<'_>, corners: &mut UnionFind) {
        let n = a.mesh.vertices.len();
        let mut fan = vec![u32::MAX; n];
        let mut bad = vec![false; n];
        for (f, face) in a.mesh.faces.iter().enumerate().filter(|(f, _)| a.good[*f]) {
            for (k, &v) in face.iter().enumerate() {
                let root = corners.find(3 * f as u32 + k as u32);
                let slot = &mut fan[v as usize];
                if *slot == u32::MAX {
                    *slot = root;
                } else if *slot != root {
                    bad[v as usize] = true;
                }
            }
        }
        self.unused_vertices = fan.iter().filter(|&&r| r == u32::MAX).count();
        for v in (0..n).filter(|&v| bad[v]) {
            self.non_manifold_vertices += 1;
            if self.non_manifold_vertex_examples.len() < MAX_EXAMPLES {
                let position = a.mesh.vertices[v].to_array();
                self.non_manifold_vertex_examples.push(VertexExample { vertex: v as u32, position });
            }
        }
    }

    /// Connected components with their Euler characteristic, genus and volume.
    fn components_pass(&mut self, a: &Analysis<'_>, half: &[HalfEdge]) {
        let mesh = a.mesh;
        let mut uf = UnionFind::new(mesh.vertices.len());
        let good_faces = || mesh.faces.iter().enumerate().filter(|(f, _)| a.good[*f]).map(|(_, face)| face);
        for face in good_faces() {
            uf.union(face[0], face[1]);
            uf.union(face[1], face[2]);
        }
        let mut id = vec![u32::MAX; mesh.vertices.len()];
        let mut comps: Vec<ComponentReport> = Vec::new();
        let mut component_of = |v: u32, uf: &mut UnionFind, comps: &mut Vec<ComponentReport>| {
            let root = uf.find(v) as usize;
            if id[root] == u32::MAX {
                id[root] = comps.len() as u32;
                comps.push(ComponentReport::default());
            }
            id[root] as usize
        };
        let mut seen = vec![false; mesh.vertices.len()];
        for face in good_faces() {
            let c = component_of(face[0], &mut uf, &mut comps);
            let [p, q, r] = face.map(|v| dvec(mesh.vertices[v as usize]));
            comps[c].faces += 1;
            comps[c].signed_volume += p.dot(q.cross(r)) / 6.0;
            for &v in face {
                comps[c].vertices += usize::from(!std::mem::replace(&mut seen[v as usize], true));
            }
        }
        for group in half.chunk_by(|x, y| x.0 == y.0) {
            let c = component_of(edge_ends(group[0].0)[0], &mut uf, &mut comps);
            comps[c].edges += 1;
            comps[c].boundary_edges += usize::from(group.len() == 1);
            comps[c].non_manifold_edges += usize::from(group.len() > 2);
        }
        self.finish_components(comps);
    }

    fn finish_components(&mut self, mut comps: Vec<ComponentReport>) {
        let manifold_vertices = self.non_manifold_vertices == 0;
        for c in &mut comps {
            c.closed = c.boundary_edges == 0;
            c.euler_characteristic = c.vertices as i64 - c.edges as i64 + c.faces as i64;
            let manifold = c.non_manifold_edges == 0 && manifold_vertices;
            let chi = c.euler_characteristic;
            c.genus = (c.closed && manifold && chi % 2 == 0).then_some((2 - chi) / 2);
        }
        comps.sort_by_key(|c| std::cmp::Reverse(c.faces));
        self.euler_characteristic = comps.iter().map(|c| c.euler_characteristic).sum();
        self.components = comps;
    }

    /// True when the mesh has faces and no boundary edge.
    pub fn is_closed(&self) -> bool {
        self.faces > 0 && self.boundary_edges == 0
    }

    /// True when no edge has more than two faces and no vertex more than one fan.
    pub fn is_manifold(&self) -> bool {
        self.non_manifold_edges == 0 && self.non_manifold_vertices == 0
    }

    /// True when the mesh is closed, consistently oriented and its signed volume is positive
    /// (faces counter-clockwise seen from outside).
    pub fn is_oriented_outward(&self) -> bool {
        self.is_closed() && self.inconsistent_edges == 0 && self.signed_volume > 0.0
    }

    /// The genus when the mesh is one closed manifold component.
    pub fn genus(&self) -> Option<i64> {
        match self.components.as_slice() {
            [only] => only.genus,
            _ => None,
        }
    }

    /// A one-line description for logs and error messages, naming an example of each defect.
    pub fn summary(&self) -> String {
        let mut parts = vec![format!(
            "{} vertices, {} faces, {} edges, {} component(s)",
            self.vertices,
            self.faces,
            self.edges,
            self.components.len()
        )];
        let fmt_edge = |e: &EdgeExample| format!("{:?}-{:?}", e.positions[0], e.positions[1]);
        let defects = [
            (self.boundary_edges, "boundary edges", self.boundary_examples.first().map(fmt_edge)),
            (self.non_manifold_edges, "non-manifold edges", self.non_manifold_edge_examples.first().map(fmt_edge)),
            (
                self.non_manifold_vertices,
                "non-manifold vertices",
                self.non_manifold_vertex_examples.first().map(|v| format!("{:?}", v.position)),
            ),
            (
                self.inconsistent_edges,
                "inconsistently oriented edges",
                self.inconsistent_edge_examples.first().map(fmt_edge),
            ),
            (
                self.degenerate_faces,
                "degenerate faces",
                self.degenerate_face_examples.first().map(|f| format!("face {f}")),
            ),
            (self.invalid_faces, "faces with invalid indices", None),
        ];
        for (count, name, example) in defects {
            if count > 0 {
                parts.push(match example {
                    Some(e) => format!("{count} {name} (e.g. {e})"),
                    None => format!("{count} {name}"),
                });
            }
        }
        if let Some(g) = self.genus() {
            parts.push(format!("genus {g}"));
        }
        parts.push(format!(
            "signed volume {:.6e} ({})",
            self.signed_volume,
            if self.is_oriented_outward() { "outward" } else { "not outward" }
        ));
        parts.join(", ")
    }
}

impl Default for ComponentReport {
    fn default() -> Self {
        Self {
            vertices: 0,
            faces: 0,
            edges: 0,
            boundary_edges: 0,
            non_manifold_edges: 0,
            closed: false,
            euler_characteristic: 0,
            genus: None,
            signed_volume: 0.0,
        }
    }
}

/// Reverses the orientation of every face (swaps two corners).
pub fn flip_faces(mesh: &mut Mesh) {
    for f in &mut mesh.faces {
        f.swap(1, 2);
    }
}

/// Flips all faces when the mesh's signed volume is negative; returns whether it flipped.
/// Meant for closed, consistently oriented meshes that came inside out (the whole mesh is
/// flipped, not component by component).
pub fn orient_outward(mesh: &mut Mesh) -> bool {
    let flip = TopologyReport::of(mesh).signed_volume < 0.0;
    if flip {
        flip_faces(mesh);
    }
    flip
}

/// Whether `mesh` is a closed, manifold, outward mesh with valid indices: exactly
/// `r.is_closed() && r.is_manifold() && r.is_oriented_outward() && r.invalid_faces == 0` for
/// `r = TopologyReport::of(mesh)` (up to the rounding of a signed volume of almost zero),
/// computed in parallel and without the report's components, examples and union-find.
///
/// The cheap test for meshes expected to pass (a marching-cubes surface, a boolean's result:
/// 0.14 s for the full report of a 650 k-face hair mesh on one thread, ~0.03 s here); build
/// the report only when this says no, to say what is wrong. Meshes with a face that repeats a
/// vertex index take the report's path.
///
/// How: the directed half-edges `a → b` of every face, bucketed by `a` (a counting sort), with
/// the face's third vertex `c`. Closed manifold edges with a consistent orientation mean that no
/// bucket holds a target twice and that every `a → b` has its `b → a`. Then every vertex has one
/// fan when its outgoing edges form a single cycle: in face `(v, w, c)` the edge `v → w` is
/// followed by `v → c` (the next face around `v` shares the edge `v – c`).
pub fn is_closed_manifold_outward(mesh: &Mesh) -> bool {
    use rayon::prelude::*;
    let n = mesh.vertices.len();
    if mesh.faces.is_empty() || mesh.faces.par_iter().any(|f| f.iter().any(|&v| v as usize >= n)) {
        return false;
    }
    if mesh.faces.par_iter().any(|f| f[0] == f[1] || f[1] == f[2] || f[0] == f[2]) {
        let r = TopologyReport::of(mesh);
        return r.is_closed() && r.is_manifold() && r.is_oriented_outward() && r.invalid_faces == 0;
    }
    // Outgoing half-edges per vertex: (target, third vertex), bucket v at start[v]..start[v+1].
    let mut start = vec![0u32; n + 1];
    for f in &mesh.faces {
        for &v in f {
            start[v as usize + 1] += 1;
        }
    }
    for v in 0..n {
        start[v + 1] += start[v];
    }
    let mut fill = start.clone();
    let mut out = vec![(0u32, 0u32); 3 * mesh.faces.len()];
    for f in &mesh.faces {
        for k in 0..3 {
            let slot = &mut fill[f[k] as usize];
            out[*slot as usize] = (f[(k + 1) % 3], f[(k + 2) % 3]);
            *slot += 1;
        }
    }
    drop(fill);
    let bucket_of = |v: usize| start[v] as usize..start[v + 1] as usize;
    // Sorted by target, no target twice.
    let mut rest = out.as_mut_slice();
    let mut buckets = Vec::with_capacity(n);
    for v in 0..n {
        let (here, tail) = rest.split_at_mut(bucket_of(v).len());
        buckets.push(here);
        rest = tail;
    }
    let distinct = buckets.into_par_iter().all(|b| {
        b.sort_unstable_by_key(|h| h.0);
        b.windows(2).all(|w| w[0].0 != w[1].0)
    });
    if !distinct {
        return false;
    }
    let out = out.as_slice();
    let find = |v: usize, target: u32| out[bucket_of(v)].binary_search_by_key(&target, |h| h.0).ok();
    let vertex_ok = |v: usize| {
        let b = &out[bucket_of(v)];
        if b.is_empty() {
            return true;
        }
        // Every edge has its twin.
        if !b.iter().all(|&(w, _)| find(w as usize, v as u32).is_some()) {
            return false;
        }
        // One cycle around v.
        let (first, mut at) = (b[0].0, 0usize);
        for steps in 1..=b.len() {
            let next = b[at].1;
            if next == first {
                return steps == b.len();
            }
            match b.binary_search_by_key(&next, |h| h.0) {
                Ok(i) => at = i,
                Err(_) => return false,
            }
        }
        false
    };
    if !(0..n).into_par_iter().with_min_len(4096).all(vertex_ok) {
        return false;
    }
    let volume: f64 = mesh
        .faces
        .par_iter()
        .map(|f| {
            let [p, q, r] = f.map(|v| dvec(mesh.vertices[v as usize]));
            p.dot(q.cross(r)) / 6.0
        })
        .sum();
    volume > 0.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh_io::read_mesh;
    use crate::mesh_io::test_support::{cube, cube_at, fixture};
    use crate::weld::{weld, WeldTolerance};

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn unit_cube_is_closed_genus_0_volume_1_area_6() {
        let r = TopologyReport::of(&cube());
        assert_eq!((r.vertices, r.faces, r.edges), (8, 12, 18));
        assert!(r.is_closed() && r.is_manifold() && r.is_oriented_outward(), "{}", r.summary());
        assert_eq!(r.genus(), Some(0));
        assert_eq!(r.euler_characteristic, 2);
        assert!(close(r.signed_volume, 1.0, 1e-12) && close(r.area, 6.0, 1e-12));
        assert_eq!((r.inconsistent_edges, r.degenerate_faces, r.unused_vertices), (0, 0, 0));
        let json = serde_json::to_value(&r).unwrap();
        assert_eq!(json["components"][0]["genus"], 0);
    }

    #[test]
    fn cube_without_its_top_has_4_boundary_edges() {
        let mut m = cube();
        m.faces.drain(2..4); // the z = 1 quad
        let r = TopologyReport::of(&m);
        assert_eq!(r.boundary_edges, 4);
        assert!(!r.is_closed() && r.is_manifold() && !r.is_oriented_outward());
        assert_eq!(r.genus(), None);
        assert_eq!(r.components[0].euler_characteristic, 1, "a disc");
        for e in &r.boundary_examples {
            assert!(e.positions.iter().all(|p| p[2] == 1.0), "the open edges are at the top: {e:?}");
        }
        assert!(r.summary().contains("4 boundary edges (e.g. ["), "{}", r.summary());
    }

    /// A torus grid: `n` × `m` quads, radii `big` and `small`, outward.
    fn torus(n: u32, m: u32, big: f32, small: f32) -> Mesh {
        use std::f32::consts::TAU;
        let mut vertices = Vec::new();
        for i in 0..n {
            for j in 0..m {
                let (u, v) = (TAU * i as f32 / n as f32, TAU * j as f32 / m as f32);
                let r = big + small * v.cos();
                vertices.push(Vec3::new(r * u.cos(), r * u.sin(), small * v.sin()));
            }
        }
        let id = |i: u32, j: u32| (i % n) * m + (j % m);
        let mut faces = Vec::new();
        for i in 0..n {
            for j in 0..m {
                let (a, b, c, d) = (id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
                faces.push([a, b, c]);
                faces.push([a, c, d]);
            }
        }
        Mesh::new(vertices, faces)
    }

    #[test]
    fn torus_has_genus_1_and_its_volume() {
        let m = torus(64, 32, 1.0, 0.25);
        let r = TopologyReport::of(&m);
        assert!(r.is_closed() && r.is_manifold(), "{}", r.summary());
        assert_eq!(r.genus(), Some(1));
        assert_eq!(r.euler_characteristic, 0);
        let exact = 2.0 * std::f64::consts::PI.powi(2) * 1.0 * 0.25f64.powi(2);
        assert!(r.is_oriented_outward(), "{}", r.summary());
        assert!(close(r.signed_volume, exact, 0.01 * exact), "{} vs {exact}", r.signed_volume);
    }

    #[test]
    fn two_cubes_sharing_an_edge_are_non_manifold() {
        let (a, b) = (cube(), cube_at(Vec3::new(1.0, 1.0, 0.0)));
        let mut m = Mesh::new(
            [a.vertices, b.vertices].concat(),
            [a.faces, b.faces.iter().map(|f| f.map(|v| v + 8)).collect()].concat(),
        );
        weld(&mut m, WeldTolerance::default());
        assert_eq!(m.vertices.len(), 14);
        let r = TopologyReport::of(&m);
        assert_eq!(r.non_manifold_edges, 1, "{}", r.summary());
        let e = &r.non_manifold_edge_examples[0];
        assert_eq!(e.faces, 4);
        assert!(e.positions.iter().all(|p| p[0] == 1.0 && p[1] == 1.0), "{e:?}");
        assert_eq!(r.non_manifold_vertices, 2, "the edge's ends have two fans each");
        assert!(!r.is_manifold() && r.is_closed());
        assert_eq!(r.components.len(), 1);
        assert_eq!(r.genus(), None);
    }

    #[test]
    fn cones_touching_at_a_vertex_make_a_non_manifold_vertex() {
        // Two tetrahedra sharing vertex 0 only.
        let v = vec![Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::Z, -Vec3::X, -Vec3::Y, -Vec3::Z];
        let tet = |o: u32, a: u32, b: u32, c: u32| [[o, b, a], [o, c, b], [o, a, c], [a, b, c]];
        let faces = [tet(0, 1, 2, 3), tet(0, 4, 6, 5)].concat();
        let r = TopologyReport::of(&Mesh::new(v, faces));
        assert_eq!((r.non_manifold_edges, r.non_manifold_vertices), (0, 1), "{}", r.summary());
        assert_eq!(r.non_manifold_vertex_examples[0].vertex, 0);
        assert!(r.is_closed() && r.is_oriented_outward());
    }

    #[test]
    fn inverted_cube_is_not_outward_until_oriented() {
        let mut m = cube();
        flip_faces(&mut m);
        let r = TopologyReport::of(&m);
        assert!(r.is_closed() && r.is_manifold() && !r.is_oriented_outward());
        assert!(close(r.signed_volume, -1.0, 1e-12));
        assert_eq!(r.inconsistent_edges, 0);
        assert!(orient_outward(&mut m));
        assert_eq!(m, cube());
        assert!(!orient_outward(&mut m));
    }

    #[test]
    fn one_flipped_face_gives_three_inconsistent_edges() {
        let mut m = cube();
        m.faces[0].swap(1, 2);
        let r = TopologyReport::of(&m);
        assert_eq!(r.inconsistent_edges, 3);
        assert!(!r.is_oriented_outward());
    }

    #[test]
    fn degenerate_invalid_and_unused_are_counted_without_panicking() {
        let mut m = cube();
        m.vertices.push(Vec3::splat(9.0));
        m.vertices.push(Vec3::new(0.5, 0.0, 0.0));
        m.faces.push([0, 0, 1]);
        m.faces.push([0, 1, 9]); // collinear: zero area
        m.faces.push([0, 1, 99]);
        let r = TopologyReport::of(&m);
        assert_eq!((r.degenerate_faces, r.invalid_faces, r.unused_vertices), (2, 1, 1));
        assert_eq!(r.degenerate_face_examples, [12, 13]);
        let empty = TopologyReport::of(&Mesh::default());
        assert!(!empty.is_closed() && empty.components.is_empty());
    }

    /// The fast check agrees with the full report on good and broken meshes of every kind.
    #[test]
    fn fast_check_agrees_with_the_report() {
        let verdict = |m: &Mesh| {
            let r = TopologyReport::of(m);
            r.is_closed() && r.is_manifold() && r.is_oriented_outward() && r.invalid_faces == 0
        };
        let mut cases: Vec<(&str, Mesh)> = vec![("cube", cube()), ("torus", torus(64, 32, 1.0, 0.25))];
        let mut open = cube();
        open.faces.drain(2..4);
        cases.push(("open", open));
        let (a, b) = (cube(), cube_at(Vec3::new(1.0, 1.0, 0.0)));
        let mut edge = Mesh::new(
            [a.vertices, b.vertices].concat(),
            [a.faces, b.faces.iter().map(|f| f.map(|v| v + 8)).collect()].concat(),
        );
        weld(&mut edge, WeldTolerance::default());
        cases.push(("two cubes sharing an edge", edge));
        let v = vec![Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::Z, -Vec3::X, -Vec3::Y, -Vec3::Z];
        let tet = |o: u32, a: u32, b: u32, c: u32| [[o, b, a], [o, c, b], [o, a, c], [a, b, c]];
        cases.push(("cones touching at a vertex", Mesh::new(v, [tet(0, 1, 2, 3), tet(0, 4, 6, 5)].concat())));
        let mut inverted = cube();
        flip_faces(&mut inverted);
        cases.push(("inverted", inverted));
        let mut flipped = cube();
        flipped.faces[0].swap(1, 2);
        cases.push(("one flipped face", flipped));
        let mut doubled = cube();
        doubled.faces.push(doubled.faces[0]);
        cases.push(("a face twice", doubled));
        let mut repeats = cube();
        repeats.faces.push([0, 0, 1]);
        cases.push(("a face repeating an index", repeats));
        let mut zero_area = cube();
        zero_area.vertices.push(Vec3::new(0.5, 0.0, 0.0));
        zero_area.faces.push([0, 1, 8]);
        cases.push(("a zero-area face", zero_area));
        let mut invalid = cube();
        invalid.faces.push([0, 1, 99]);
        cases.push(("an invalid index", invalid));
        let mut unused = cube();
        unused.vertices.push(Vec3::splat(9.0));
        cases.push(("an unused vertex", unused));
        cases.push(("two disjoint cubes", {
            let (a, b) = (cube(), cube_at(Vec3::splat(3.0)));
            Mesh::new(
                [a.vertices, b.vertices].concat(),
                [a.faces, b.faces.iter().map(|f| f.map(|v| v + 8)).collect()].concat(),
            )
        }));
        cases.push(("empty", Mesh::default()));
        cases.push(("only degenerate faces", Mesh::new(vec![Vec3::ZERO, Vec3::X], vec![[0, 0, 1]])));
        for (name, m) in &cases {
            assert_eq!(is_closed_manifold_outward(m), verdict(m), "{name}");
        }
        let good = cases.iter().filter(|(_, m)| verdict(m)).count();
        assert!(good >= 4 && good < cases.len() - 8, "{good} of {} pass", cases.len());
        if let Some(path) = fixture("usc/head_model.obj") {
            assert!(is_closed_manifold_outward(&read_mesh(&path).unwrap()));
        }
    }

    fn print(name: &str, r: &TopologyReport) {
        eprintln!("{name}: {}", r.summary());
        for c in r.components.iter().take(8) {
            eprintln!("  component {c:?}");
        }
    }

    #[test]
    fn usc_bust_is_closed_manifold_genus_0_outward() {
        let Some(path) = fixture("usc/head_model.obj") else { return };
        let mut m = read_mesh(&path).unwrap();
        let raw = TopologyReport::of(&m);
        print("head_model.obj as read", &raw);
        // The file has 6 918 `v` lines; its 41 496 records per corner are `vn` normals, which
        // carry no geometry: the mesh is already welded as read.
        assert_eq!((raw.vertices, raw.faces), (6918, 13832));
        let w = weld(&mut m, WeldTolerance::default());
        eprintln!("weld: {w:?}");
        assert_eq!(w.merged_vertices, 0);
        let r = TopologyReport::of(&m);
        print("head_model.obj welded", &r);
        assert_eq!((m.vertices.len(), m.faces.len()), (6918, 13832));
        assert!(r.is_closed() && r.is_manifold() && r.is_oriented_outward(), "{}", r.summary());
        assert_eq!(r.genus(), Some(0));
    }

    #[test]
    fn bangs_head_ply_is_closed_once_welded() {
        let Some(path) = fixture("hairutil/Bangs_head.ply") else { return };
        let mut m = read_mesh(&path).unwrap();
        let raw = TopologyReport::of(&m);
        print("Bangs_head.ply as read", &raw);
        // Vertices are split along the (s, t) texture seams: open as read.
        assert_eq!((raw.vertices, raw.faces, raw.boundary_edges), (3943, 7694, 190));
        let w = weld(&mut m, WeldTolerance::default());
        let r = TopologyReport::of(&m);
        print("Bangs_head.ply welded", &r);
        assert_eq!((w.merged_vertices, w.faces_after), (94, 7694));
        assert_eq!(r.vertices, 3849);
        assert!(r.is_closed() && r.is_manifold() && r.is_oriented_outward(), "{}", r.summary());
        assert_eq!(r.genus(), Some(0));
    }

    #[test]
    fn hairstep_hair_mesh_is_open_with_small_closed_pieces() {
        let Some(path) = fixture("hairstep_example/mesh.obj") else { return };
        let mut m = read_mesh(&path).unwrap();
        let raw = TopologyReport::of(&m);
        print("hairstep mesh.obj as read", &raw);
        assert_eq!((raw.vertices, raw.faces, raw.degenerate_faces), (55_189, 109_988, 124));
        let w = weld(&mut m, WeldTolerance::default());
        let r = TopologyReport::of(&m);
        print("hairstep mesh.obj welded", &r);
        assert_eq!((w.merged_vertices, w.degenerate_faces_removed), (62, 124));
        assert_eq!((r.vertices, r.faces, r.components.len()), (55_127, 109_864, 38));
        // The main piece is cut open (378 boundary edges); the mesh is not closed.
        assert_eq!(r.boundary_edges, 378);
        assert!(!r.is_closed() && r.is_manifold(), "{}", r.summary());
    }
}
