//! Marching cubes that always gives a closed, manifold, outward-oriented surface.
//!
//! The case table is not the classic hand-written one: it is derived at start-up from a rule
//! that depends only on the signs of one cube face, so the two cubes sharing a face always cut
//! it the same way and the surface has no cracks:
//!
//! * on each face, an edge with a sign change carries one surface vertex; a face with two such
//!   edges gets one segment between them;
//! * an ambiguous face (inside corners on one diagonal) gets two segments, each cutting off one
//!   inside corner (inside is 6-connected, outside 18-connected — the usual choice for
//!   occupancy grids);
//! * every segment is directed so that the inside corner lies on its right, seen from outside
//!   the cube; chained head to tail, the segments of one cube form closed loops, which are
//!   fan-triangulated. That direction makes every triangle face the outside.
//!
//! Each grid edge owns at most one vertex, shared by the (up to four) cubes around it, so every
//! mesh edge has exactly two faces. A field value exactly at the iso-level counts as outside.

use std::sync::OnceLock;

use glam::Vec3;

use crate::grid::{GridSpec, ScalarGrid};
use crate::Mesh;

/// Corner `c` of the unit cube: bit 0 = x, bit 1 = y, bit 2 = z.
const fn corner(c: usize) -> [usize; 3] {
    [c & 1, (c >> 1) & 1, (c >> 2) & 1]
}

/// The 12 cube edges as corner pairs, grouped by axis (x edges, then y, then z).
const EDGES: [[usize; 2]; 12] = [
    [0, 1],
    [2, 3],
    [4, 5],
    [6, 7], // along x
    [0, 2],
    [1, 3],
    [4, 6],
    [5, 7], // along y
    [0, 4],
    [1, 5],
    [2, 6],
    [3, 7], // along z
];

/// The 6 faces, corners in cyclic order, with the outward normal of the cube face.
const FACES: [([usize; 4], [i32; 3]); 6] = [
    ([0, 2, 6, 4], [-1, 0, 0]),
    ([1, 3, 7, 5], [1, 0, 0]),
    ([0, 1, 5, 4], [0, -1, 0]),
    ([2, 3, 7, 6], [0, 1, 0]),
    ([0, 1, 3, 2], [0, 0, -1]),
    ([4, 5, 7, 6], [0, 0, 1]),
];

fn edge_between(a: usize, b: usize) -> usize {
    EDGES
        .iter()
        .position(|e| (e[0] == a && e[1] == b) || (e[0] == b && e[1] == a))
        .expect("corners of a face edge are adjacent")
}

fn corner_pos(c: usize) -> Vec3 {
    let [x, y, z] = corner(c);
    Vec3::new(x as f32, y as f32, z as f32)
}

fn edge_mid(e: usize) -> Vec3 {
    (corner_pos(EDGES[e][0]) + corner_pos(EDGES[e][1])) * 0.5
}

/// The index that stands for a loop's centroid in [`Polygon::tris`].
const CENTROID: u8 = 12;

/// One surface loop of a case: its cube edges in order and its triangles (cube-edge indices,
/// [`CENTROID`] for an extra vertex at the loop's centroid).
#[derive(Debug, Clone, Default)]
struct Polygon {
    edges: Vec<u8>,
    tris: Vec<[u8; 3]>,
}

/// The polygons of each of the 256 inside-masks.
fn case_table() -> &'static [Vec<Polygon>; 256] {
    static TABLE: OnceLock<[Vec<Polygon>; 256]> = OnceLock::new();
    TABLE.get_or_init(|| std::array::from_fn(build_case))
}

/// Whether two cube edges lie on a common cube face.
fn share_face(a: usize, b: usize) -> bool {
    FACES.iter().any(|(fc, _)| {
        let on = |e: usize| fc.contains(&EDGES[e][0]) && fc.contains(&EDGES[e][1]);
        on(a) && on(b)
    })
}

/// Triangulates one loop. A fan diagonal between two points on one cube face could be drawn by
/// the neighbouring cube too, making that edge non-manifold; so the fan apex is chosen so that
/// no diagonal lies on a face, and loops without such an apex get a centroid vertex.
fn triangulate(lp: &[usize]) -> Vec<[u8; 3]> {
    let n = lp.len();
    for r in 0..n {
        let apex = lp[r];
        let ok = (2..n - 1).all(|i| !share_face(apex, lp[(r + i) % n]));
        if ok {
            return (1..n - 1).map(|i| [apex as u8, lp[(r + i) % n] as u8, lp[(r + i + 1) % n] as u8]).collect();
        }
    }
    (0..n).map(|i| [CENTROID, lp[i] as u8, lp[(i + 1) % n] as u8]).collect()
}

/// Builds the polygons of one case from the face rule (see the module docs).
fn build_case(mask: usize) -> Vec<Polygon> {
    let inside = |c: usize| mask >> c & 1 == 1;
    // next[e] = the edge the directed segment starting at edge e ends at.
    let mut next = [usize::MAX; 12];
    for (fc, n) in FACES {
        let n = Vec3::new(n[0] as f32, n[1] as f32, n[2] as f32);
        let ins: Vec<bool> = fc.iter().map(|&c| inside(c)).collect();
        let crossings: Vec<usize> = (0..4).filter(|&i| ins[i] != ins[(i + 1) % 4]).collect();
        // Pairs of (edge a, edge b, an inside corner on the cut side).
        let mut segments: Vec<(usize, usize, usize)> = Vec::new();
        let face_edge = |i: usize| edge_between(fc[i], fc[(i + 1) % 4]);
        match crossings.len() {
            0 => {}
            2 => {
                let (a, b) = (face_edge(crossings[0]), face_edge(crossings[1]));
                let c = fc[(0..4).find(|&i| ins[i]).unwrap_or(0)];
                segments.push((a, b, c));
            }
            4 => {
                // Ambiguous: cut off each inside corner on its own.
                for i in (0..4).filter(|&i| ins[i]) {
                    let before = face_edge((i + 3) % 4);
                    let after = face_edge(i);
                    segments.push((before, after, fc[i]));
                }
            }
            _ => unreachable!("a closed cycle of 4 corners has an even number of sign changes"),
        }
        for (a, b, c) in segments {
            let (pa, pb, pc) = (edge_mid(a), edge_mid(b), corner_pos(c));
            let s = (pb - pa).cross(pc - pa).dot(n);
            let (from, to) = if s < 0.0 { (a, b) } else { (b, a) };
            debug_assert_eq!(next[from], usize::MAX, "edge point with two outgoing segments");
            next[from] = to;
        }
    }
    let mut polys = Vec::new();
    let mut used = [false; 12];
    for start in 0..12 {
        if next[start] == usize::MAX || used[start] {
            continue;
        }
        let mut lp = vec![start];
        used[start] = true;
        let mut e = next[start];
        while e != start {
            used[e] = true;
            lp.push(e);
            e = next[e];
        }
        polys.push(Polygon { tris: triangulate(&lp), edges: lp.iter().map(|&e| e as u8).collect() });
    }
    polys
}

/// The surface vertex [`marching_cubes`] puts on the grid edge from `node` one cell along
/// `axis` (0 = x) whose end values are `v0` and `v1`: the same bits, so that other code can
/// meet its vertices.
#[inline]
pub fn edge_point(spec: &GridSpec, node: [usize; 3], axis: usize, v0: f32, v1: f32, iso: f32) -> Vec3 {
    // Never exactly on a node: two edges meeting there would get coincident vertices and
    // zero-area triangles (which upset pseudo-normal signs).
    let t = ((iso - v0) / (v1 - v0)).clamp(1e-4, 1.0 - 1e-4);
    let mut off = Vec3::ZERO;
    off[axis] = t * spec.cell_m;
    spec.node_position(node[0], node[1], node[2]) + off
}

/// Extracts the surface `value == iso` of a node-valued field, where `value < iso` is inside
/// (signed-distance convention; for an occupancy grid pass `0.5 − occupancy`). Vertices are
/// placed by linear interpolation along grid edges. Nodes on the grid border should be outside
/// for the surface to be closed.
pub fn marching_cubes(field: &ScalarGrid, iso: f32) -> Mesh {
    let spec = field.spec;
    let [nx, ny, nz] = spec.dims;
    if nx < 2 || ny < 2 || nz < 2 {
        return Mesh::default();
    }
    let table = case_table();
    let inside = |v: f32| v < iso;
    // Vertex ids per grid edge (u32::MAX = none yet), only for the two node layers of the
    // current row of cubes: the x and y edges of layers k and k + 1 (slot `layer % 2`) and
    // the z edges from layer k. (Whole-grid arrays were 65 MB of memset and page faults for a
    // hairstyle's grid.)
    let plane = nx * ny;
    let mut in_layer: [Vec<u32>; 2] = std::array::from_fn(|_| vec![u32::MAX; 2 * plane]);
    let mut up = vec![u32::MAX; plane];
    let mut vertices: Vec<Vec3> = Vec::new();
    let mut faces: Vec<[u32; 3]> = Vec::new();
    let values = &field.values;
    for k in 0..nz - 1 {
        // Layer k + 1 takes the slot layer k − 1 had; z edges start afresh.
        for t in &mut in_layer {
            t[((k + 1) % 2) * plane..][..plane].fill(u32::MAX);
        }
        up.fill(u32::MAX);
        for j in 0..ny - 1 {
            for i in 0..nx - 1 {
                let mut mask = 0usize;
                let mut vals = [0f32; 8];
                for (c, v) in vals.iter_mut().enumerate() {
                    let [dx, dy, dz] = corner(c);
                    *v = values[spec.index(i + dx, j + dy, k + dz)];
                    if inside(*v) {
                        mask |= 1 << c;
                    }
                }
                let polys = &table[mask];
                if polys.is_empty() {
                    continue;
                }
                let mut local = [u32::MAX; 13];
                for poly in polys {
                    for &e in &poly.edges {
                        let e = e as usize;
                        if local[e] != u32::MAX {
                            continue;
                        }
                        let [c0, c1] = EDGES[e];
                        let [ax, ay, az] = corner(c0);
                        let axis = e / 4;
                        let at = (i + ax) + nx * (j + ay);
                        let id = if axis == 2 { &mut up[at] } else { &mut in_layer[axis][((k + az) % 2) * plane + at] };
                        if *id == u32::MAX {
                            *id = vertices.len() as u32;
                            vertices.push(edge_point(&spec, [i + ax, j + ay, k + az], axis, vals[c0], vals[c1], iso));
                        }
                        local[e] = *id;
                    }
                    if poly.tris.iter().any(|t| t.contains(&CENTROID)) {
                        let sum: Vec3 = poly.edges.iter().map(|&e| vertices[local[e as usize] as usize]).sum();
                        local[CENTROID as usize] = vertices.len() as u32;
                        vertices.push(sum / poly.edges.len() as f32);
                    }
                    faces.extend(poly.tris.iter().map(|t| t.map(|e| local[e as usize])));
                }
            }
        }
    }
    Mesh::new(vertices, faces)
}

#[cfg(test)]
mod tests {
    use std::collections::HashMap;

    use super::*;
    use rand::{Rng, SeedableRng};

    /// Every directed edge must appear once and its reverse once: closed, edge-manifold and
    /// consistently oriented.
    fn assert_closed_oriented(m: &Mesh) {
        let mut count: HashMap<(u32, u32), i32> = HashMap::new();
        for f in &m.faces {
            for e in 0..3 {
                *count.entry((f[e], f[(e + 1) % 3])).or_default() += 1;
            }
        }
        for (&(a, b), &n) in &count {
            assert_eq!(n, 1, "directed edge ({a},{b}) used {n} times");
            assert_eq!(count.get(&(b, a)), Some(&1), "edge ({a},{b}) has no opposite");
        }
    }

    #[test]
    fn every_case_has_closed_loops() {
        for mask in 0..256 {
            let polys = build_case(mask);
            assert_eq!(polys.is_empty(), mask == 0 || mask == 255, "case {mask}");
            for p in &polys {
                assert!(p.edges.len() >= 3, "case {mask}: loop of {}", p.edges.len());
            }
        }
    }

    #[test]
    fn sphere_is_closed_with_area_and_volume_within_one_percent() {
        let r = 0.1f32;
        let spec = GridSpec::covering(Vec3::splat(-r), Vec3::splat(r), 0.004, 2);
        let f = ScalarGrid::from_fn(spec, |p| p.length() - r);
        let m = marching_cubes(&f, 0.0);
        assert_closed_oriented(&m);
        let (r, pi) = (r as f64, std::f64::consts::PI);
        let (vol, area) = (m.signed_volume(), m.area());
        let (v_ref, a_ref) = (4.0 / 3.0 * pi * r * r * r, 4.0 * pi * r * r);
        assert!((vol / v_ref - 1.0).abs() < 0.01, "volume {vol} vs {v_ref}");
        assert!((area / a_ref - 1.0).abs() < 0.01, "area {area} vs {a_ref}");
        // Euler characteristic 2 for a sphere.
        let edges = m.faces.len() * 3 / 2;
        assert_eq!(m.vertices.len() as i64 - edges as i64 + m.faces.len() as i64, 2);
    }

    #[test]
    fn random_occupancy_grids_give_closed_oriented_surfaces() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for trial in 0..20 {
            let spec = GridSpec { origin: Vec3::ZERO, cell_m: 1.0, dims: [9, 8, 10] };
            let fill = 0.2 + 0.6 * (trial as f32 / 20.0);
            let mut g = ScalarGrid { spec, values: vec![0.5; spec.len()] };
            for k in 1..spec.dims[2] - 1 {
                for j in 1..spec.dims[1] - 1 {
                    for i in 1..spec.dims[0] - 1 {
                        if rng.random::<f32>() < fill {
                            g.values[spec.index(i, j, k)] = -0.5;
                        }
                    }
                }
            }
            let m = marching_cubes(&g, 0.0);
            assert_closed_oriented(&m);
            assert!(m.signed_volume() > 0.0);
        }
    }
}
