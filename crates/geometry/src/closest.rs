//! Closest points on a triangle mesh: a bounding volume hierarchy over its triangles and an
//! exact point–triangle projection that also says which feature (face, edge or vertex) the
//! closest point lies on, for the pseudo-normal sign of [`crate::sdf`].
//!
//! # Why not parry's BVH
//!
//! parry3d's `TriMesh` (what `sdf` used first) keeps one triangle per leaf, builds its tree on
//! one thread with binned SAH, and projects onto triangles through a general routine with
//! robust Voronoi edge checks. On the 650 k-triangle synth surface its build and the 500 k
//! signed-distance queries of a tuple were a quarter of the CPU time of `hairtool synth`.
//! This tree is made for the one query synthesis asks:
//!
//! - **Build**: triangles sorted along a Morton curve of their centroids (a parallel sort),
//!   split where the highest differing bit of the codes changes (Karras 2012), leaves of up to
//!   [`LEAF`] consecutive triangles, tight boxes bottom-up; the top levels build in parallel.
//! - **Nodes** have up to four children (the largest of their ranges split until there are
//!   four) and hold their boxes lane by lane, so one node visit tests four boxes at once;
//!   children are visited nearest first and a pending sibling is dropped when the best
//!   distance found since has passed its box. (Two-wide nodes were 30 % slower on the synth
//!   queries, eight-wide 4 %; leaves of 2 triangles beat 1, 3, 4 and 8.)
//! - **Triangles** are stored in leaf order with their unit normal: the plane distance bounds
//!   the triangle's distance from below, so most triangles of a visited leaf cost one dot
//!   product (less a rounding margin). The projection is Ericson's (Real-Time Collision
//!   Detection §5.1.5), which names the Voronoi region of the closest point as it finds it.
//!
//! Distances are exact up to f32 rounding (tested against a brute-force scan with the same
//! projection, and against parry and f64 references).

use glam::Vec3;
use rayon::prelude::*;

use crate::spatial::{box_distance2, morton3, sort_keyed};

/// Most triangles per leaf.
pub const LEAF: usize = 2;

/// Ranges at least this long build their two halves in parallel.
const PARALLEL_BUILD: usize = 32 * 1024;

/// Relative error allowed for the plane distance (a few f32 ulps of the unit normal and the
/// dot product, times the L1 length of the offset).
const PLANE_SLACK: f32 = 1e-6;

/// Search stack entries: a node pushes at most `ARITY − 1` children, and a path has at most
/// 95 nodes below the root (each node splits its range at least once, and each split consumes
/// at least one of the 63 bits of the Morton codes or halves a range of equal codes, ≤ 32
/// times).
const STACK: usize = (ARITY - 1) * 96;

/// Which part of a triangle `[a, b, c]` a closest point lies on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Feature {
    /// Inside the face.
    Face,
    /// On edge `k`: from corner `k` to corner `(k + 1) % 3` (AB, BC, CA).
    Edge(u8),
    /// On corner `k`.
    Vertex(u8),
}

/// The closest point of a mesh to a query point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Closest {
    /// The point on the surface.
    pub point: Vec3,
    /// Squared distance from the query to `point`.
    pub distance2: f32,
    /// Index of the face (in the mesh's face order).
    pub face: u32,
    /// Where on that face `point` lies.
    pub feature: Feature,
}

/// A triangle prepared for queries: corners and unit normal (zero when degenerate).
#[derive(Debug, Clone, Copy)]
#[repr(C)]
struct Tri {
    a: Vec3,
    b: Vec3,
    c: Vec3,
    n: Vec3,
}

impl Tri {
    fn new(a: Vec3, b: Vec3, c: Vec3) -> Self {
        Self { a, b, c, n: (b - a).cross(c - a).try_normalize().unwrap_or(Vec3::ZERO) }
    }
}

/// The closest point of triangle `abc` to `p` and its feature (Ericson §5.1.5). Degenerate
/// triangles fall back to their edges.
#[inline]
pub fn closest_on_triangle(p: Vec3, a: Vec3, b: Vec3, c: Vec3) -> (Vec3, Feature) {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(ap), ac.dot(ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return (a, Feature::Vertex(0));
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(bp), ac.dot(bp));
    if d3 >= 0.0 && d4 <= d3 {
        return (b, Feature::Vertex(1));
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return (a + ab * (d1 / (d1 - d3)), Feature::Edge(0));
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(cp), ac.dot(cp));
    if d6 >= 0.0 && d5 <= d6 {
        return (c, Feature::Vertex(2));
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return (a + ac * (d2 / (d2 - d6)), Feature::Edge(2));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && d4 - d3 >= 0.0 && d5 - d6 >= 0.0 {
        return (b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6))), Feature::Edge(1));
    }
    let sum = va + vb + vc;
    if sum > 0.0 {
        let (v, w) = (vb / sum, vc / sum);
        return (a + ab * v + ac * w, Feature::Face);
    }
    closest_on_edges(p, [a, b, c])
}

/// The closest point of the three edges of a (degenerate) triangle.
#[cold]
fn closest_on_edges(p: Vec3, corners: [Vec3; 3]) -> (Vec3, Feature) {
    let mut best = (corners[0], Feature::Vertex(0), (corners[0] - p).length_squared());
    for k in 0..3 {
        let (s, e) = (corners[k], corners[(k + 1) % 3]);
        let d = e - s;
        let len2 = d.length_squared();
        let t = if len2 > 0.0 { ((p - s).dot(d) / len2).clamp(0.0, 1.0) } else { 0.0 };
        let q = s + d * t;
        let d2 = (q - p).length_squared();
        if d2 < best.2 {
            let feature = if t <= 0.0 {
                Feature::Vertex(k as u8)
            } else if t >= 1.0 {
                Feature::Vertex(((k + 1) % 3) as u8)
            } else {
                Feature::Edge(k as u8)
            };
            best = (q, feature, d2);
        }
    }
    (best.0, best.1)
}

/// A child reference: a node index, or (high bit set) a leaf's first triangle, with the
/// triangle count beside it.
const LEAF_BIT: u32 = 1 << 31;

/// Children per inner node.
const ARITY: usize = 4;

/// An inner node: the boxes of its up to [`ARITY`] children (coordinates lane by lane; unused
/// lanes are empty boxes) and where they are.
#[derive(Debug, Clone, Copy)]
#[repr(C, align(64))]
struct Node {
    lo: [[f32; ARITY]; 3],
    hi: [[f32; ARITY]; 3],
    child: [u32; ARITY],
    count: [u32; ARITY],
}

impl Node {
    const EMPTY: Self = Self {
        lo: [[f32::INFINITY; ARITY]; 3],
        hi: [[f32::NEG_INFINITY; ARITY]; 3],
        child: [LEAF_BIT; ARITY],
        count: [0; ARITY],
    };
}

/// An axis-aligned box.
#[derive(Debug, Clone, Copy)]
struct Aabb {
    lo: Vec3,
    hi: Vec3,
}

impl Aabb {
    const EMPTY: Self = Self { lo: Vec3::INFINITY, hi: Vec3::NEG_INFINITY };

    fn union(self, o: Self) -> Self {
        Self { lo: self.lo.min(o.lo), hi: self.hi.max(o.hi) }
    }
}

/// A built subtree: its nodes (indices local, root first) or a single leaf, and its box.
enum Sub {
    Nodes(Vec<Node>, Aabb),
    Leaf { first: u32, count: u32, bounds: Aabb },
}

impl Sub {
    fn bounds(&self) -> Aabb {
        match self {
            Sub::Nodes(_, b) | Sub::Leaf { bounds: b, .. } => *b,
        }
    }
}

/// A bounding volume hierarchy over the triangles of a mesh (see the module docs).
pub struct TriangleBvh {
    nodes: Vec<Node>,
    tris: Vec<Tri>,
    /// The mesh face of each triangle of `tris`.
    face_of: Vec<u32>,
}

impl TriangleBvh {
    /// Indexes the faces of a mesh (`vertices` in metres). Faces with an out-of-range index or
    /// a non-finite corner are left out (they can never be the closest).
    pub fn new(vertices: &[Vec3], faces: &[[u32; 3]]) -> Self {
        let corners = |f: &[u32; 3]| -> Option<[Vec3; 3]> {
            let c = [vertices.get(f[0] as usize)?, vertices.get(f[1] as usize)?, vertices.get(f[2] as usize)?];
            c.iter().all(|v| v.is_finite()).then(|| c.map(|v| *v))
        };
        let usable: Vec<(u32, [Vec3; 3])> =
            faces.par_iter().enumerate().filter_map(|(i, f)| Some((i as u32, corners(f)?))).collect();
        let bounds = usable
            .par_iter()
            .map(|(_, c)| Aabb { lo: c[0].min(c[1]).min(c[2]), hi: c[0].max(c[1]).max(c[2]) })
            .reduce(|| Aabb::EMPTY, Aabb::union);
        let scale = Vec3::splat(((1u64 << 21) - 1) as f32) / (bounds.hi - bounds.lo).max(Vec3::splat(1e-30));
        let mut keyed: Vec<(u64, u32)> = usable
            .par_iter()
            .enumerate()
            .map(|(k, (_, c))| {
                let g = (((c[0] + c[1] + c[2]) / 3.0 - bounds.lo) * scale).max(Vec3::ZERO);
                (morton3([g.x as u64, g.y as u64, g.z as u64]), k as u32)
            })
            .collect();
        sort_keyed(&mut keyed, 63);
        let (tris, face_of): (Vec<Tri>, Vec<u32>) = keyed
            .par_iter()
            .map(|&(_, k)| {
                let (face, [a, b, c]) = usable[k as usize];
                (Tri::new(a, b, c), face)
            })
            .unzip();
        let keys: Vec<u64> = keyed.into_iter().map(|(key, _)| key).collect();
        let nodes = match build(&keys, &tris, 0) {
            Sub::Nodes(nodes, _) => nodes,
            // A single leaf (or nothing): a root with one used lane.
            leaf => vec![node_of(&[leaf]).0],
        };
        Self { nodes, tris, face_of }
    }

    /// How many triangles are indexed.
    pub fn len(&self) -> usize {
        self.tris.len()
    }

    /// Whether no triangle is indexed.
    pub fn is_empty(&self) -> bool {
        self.tris.is_empty()
    }

    /// The closest point of the mesh to `p` if it is closer than `max_dist_m` (`None`
    /// otherwise, for an empty mesh and for a non-finite `p`). Of several equally close
    /// triangles, one is taken.
    pub fn closest_within(&self, p: Vec3, max_dist_m: f32) -> Option<Closest> {
        if !p.is_finite() {
            return None;
        }
        let q = p.to_array();
        let mut best = if max_dist_m.is_finite() { max_dist_m * max_dist_m } else { f32::INFINITY };
        let mut found: Option<(u32, Vec3, Feature)> = None;
        let mut stack = [(0u32, 0f32); STACK];
        let mut top = 0usize;
        let mut node = 0u32;
        loop {
            let n = &self.nodes[node as usize];
            let d = box_distance2(&n.lo, &n.hi, q);
            // The lanes nearer than the best so far, nearest first.
            let mut order = [0usize; ARITY];
            let mut live = 0;
            for (l, &dl) in d.iter().enumerate() {
                if dl < best {
                    let mut k = live;
                    while k > 0 && d[order[k - 1]] > dl {
                        order[k] = order[k - 1];
                        k -= 1;
                    }
                    order[k] = l;
                    live += 1;
                }
            }
            let mut next = None;
            let base = top;
            for &l in &order[..live] {
                if d[l] >= best {
                    // The best improved below this box while testing a nearer leaf; the
                    // remaining lanes are farther still.
                    break;
                }
                let child = n.child[l];
                if child & LEAF_BIT != 0 {
                    let first = (child & !LEAF_BIT) as usize;
                    let last = first + n.count[l] as usize;
                    for (i, t) in self.tris[first..last].iter().enumerate() {
                        // The plane distance, less a margin for the rounding of the unit
                        // normal and the dot product, bounds the distance from below.
                        let ap = p - t.a;
                        let plane = t.n.dot(ap).abs() - PLANE_SLACK * (ap.x.abs() + ap.y.abs() + ap.z.abs());
                        if plane > 0.0 && plane * plane >= best {
                            continue;
                        }
                        let (point, feature) = closest_on_triangle(p, t.a, t.b, t.c);
                        let d2 = (point - p).length_squared();
                        if d2 < best {
                            best = d2;
                            found = Some(((first + i) as u32, point, feature));
                        }
                    }
                } else if next.is_none() {
                    next = Some(child);
                } else {
                    stack[top] = (child, d[l]);
                    top += 1;
                }
            }
            // This node's pushes are in increasing distance: reversed, the nearest pops first.
            stack[base..top].reverse();
            node = match next {
                Some(c) => c,
                None => loop {
                    if top == 0 {
                        return found.map(|(t, point, feature)| Closest {
                            point,
                            distance2: best,
                            face: self.face_of[t as usize],
                            feature,
                        });
                    }
                    top -= 1;
                    let (c, dc) = stack[top];
                    if dc < best {
                        break c;
                    }
                },
            };
        }
    }

    /// The closest point of the mesh to `p` (`None` for an empty mesh or a non-finite `p`).
    pub fn closest(&self, p: Vec3) -> Option<Closest> {
        self.closest_within(p, f32::INFINITY)
    }
}

/// A node over up to [`ARITY`] built subtrees (their nodes appended after it, indices
/// shifted), and the nodes it heads.
fn node_of(subs: &[Sub]) -> (Node, usize) {
    let mut root = Node::EMPTY;
    let mut len = 1;
    for (l, sub) in subs.iter().enumerate() {
        let b = sub.bounds();
        for a in 0..3 {
            root.lo[a][l] = b.lo[a];
            root.hi[a][l] = b.hi[a];
        }
        match sub {
            Sub::Leaf { first, count, .. } => {
                root.child[l] = first | LEAF_BIT;
                root.count[l] = *count;
            }
            Sub::Nodes(nodes, _) => {
                root.child[l] = len as u32;
                len += nodes.len();
            }
        }
    }
    (root, len)
}

/// Builds the subtree of the sorted triangles `first .. first + keys.len()`: each node splits
/// its range twice (into up to four children).
fn build(keys: &[u64], tris: &[Tri], first: usize) -> Sub {
    let n = keys.len();
    if n <= LEAF {
        let bounds = tris[first..first + n]
            .iter()
            .fold(Aabb::EMPTY, |b, t| b.union(Aabb { lo: t.a.min(t.b).min(t.c), hi: t.a.max(t.b).max(t.c) }));
        return Sub::Leaf { first: first as u32, count: n as u32, bounds };
    }
    // Up to ARITY ranges: the largest range split again and again while lanes are free (a
    // range of two becomes two single-triangle leaves then: fuller nodes, tighter boxes; 3 %
    // faster signed distances than stopping at leaf size).
    let mut ranges: Vec<(usize, usize)> = Vec::with_capacity(ARITY);
    ranges.push((0, n));
    while ranges.len() < ARITY {
        let Some((k, &(s, e))) =
            ranges.iter().enumerate().filter(|(_, r)| r.1 - r.0 > 1).max_by_key(|(_, r)| r.1 - r.0)
        else {
            break;
        };
        let m = s + split_of(&keys[s..e]);
        ranges[k] = (s, m);
        ranges.insert(k + 1, (m, e));
    }
    let sub = |&(s, e): &(usize, usize)| build(&keys[s..e], tris, first + s);
    let subs: Vec<Sub> =
        if n >= PARALLEL_BUILD { ranges.par_iter().map(sub).collect() } else { ranges.iter().map(sub).collect() };
    let bounds = subs.iter().fold(Aabb::EMPTY, |b, s| b.union(s.bounds()));
    let (root, len) = node_of(&subs);
    let mut nodes = Vec::with_capacity(len);
    nodes.push(root);
    for sub in subs {
        if let Sub::Nodes(sub_nodes, _) = sub {
            let offset = nodes.len() as u32;
            nodes.extend(sub_nodes.into_iter().map(|mut m| {
                for c in &mut m.child {
                    if *c & LEAF_BIT == 0 {
                        *c += offset;
                    }
                }
                m
            }));
        }
    }
    Sub::Nodes(nodes, bounds)
}

/// Where to split sorted `keys` (2 or more): at the first key whose highest bit differing
/// between the first and the last key is set; in the middle when all keys are equal.
fn split_of(keys: &[u64]) -> usize {
    let (first, last) = (keys[0], keys[keys.len() - 1]);
    if first == last {
        return keys.len() / 2;
    }
    let bit = 63 - (first ^ last).leading_zeros();
    let prefix = first >> bit;
    // Keys below the split share `prefix` (whose lowest bit is 0); the rest have it 1.
    keys.partition_point(|k| k >> bit == prefix)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::{GridSpec, ScalarGrid};
    use crate::marching_cubes::marching_cubes;
    use crate::Mesh;
    use glam::DVec3;
    use rand::{Rng, SeedableRng};

    fn blobs(cell: f32) -> Mesh {
        let field = |p: Vec3| {
            let a = (p - Vec3::new(-0.04, 0.0, 0.0)).length() - 0.06;
            let b = (p - Vec3::new(0.05, 0.01, 0.0)).length() - 0.05;
            let torus = Vec3::new(Vec3::new(p.x, 0.0, p.z).length() - 0.07, p.y + 0.05, 0.0).length() - 0.02;
            a.min(b).min(torus)
        };
        let spec = GridSpec::covering(Vec3::splat(-0.13), Vec3::splat(0.13), cell, 2);
        marching_cubes(&ScalarGrid::from_fn(spec, field), 0.0)
    }

    /// The brute-force answer: the smallest squared distance over every face.
    fn brute_force(m: &Mesh, p: Vec3) -> f32 {
        (0..m.faces.len())
            .map(|f| {
                let [a, b, c] = m.triangle(f);
                (closest_on_triangle(p, a, b, c).0 - p).length_squared()
            })
            .fold(f32::INFINITY, f32::min)
    }

    fn random_point(rng: &mut impl Rng, m: &Mesh, i: usize) -> Vec3 {
        match i % 3 {
            0 => Vec3::new(rng.random_range(-0.3..0.3), rng.random_range(-0.3..0.3), rng.random_range(-0.3..0.3)),
            1 => {
                let v = m.vertices[rng.random_range(0..m.vertices.len())];
                v + Vec3::new(
                    rng.random_range(-0.01..0.01),
                    rng.random_range(-0.01..0.01),
                    rng.random_range(-0.01..0.01),
                )
            }
            // Exactly on a vertex or an edge midpoint: ties between faces.
            _ => {
                let f = m.faces[rng.random_range(0..m.faces.len())];
                let (a, b) = (m.vertices[f[0] as usize], m.vertices[f[1] as usize]);
                if rng.random::<bool>() {
                    a
                } else {
                    (a + b) * 0.5
                }
            }
        }
    }

    #[test]
    fn tree_search_equals_brute_force() {
        let m = blobs(0.01);
        let bvh = TriangleBvh::new(&m.vertices, &m.faces);
        assert_eq!(bvh.len(), m.faces.len());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for i in 0..3000 {
            let p = random_point(&mut rng, &m, i);
            let got = bvh.closest(p).unwrap();
            // Equal up to rounding (a triangle whose plane is as far as the best may be
            // skipped: the two distances are then equal in exact arithmetic).
            let want = brute_force(&m, p);
            assert!((got.distance2.sqrt() - want.sqrt()).abs() < 1e-7, "at {p}: {} vs {want}", got.distance2);
            // The point is on the face it names, at the distance it says.
            let [a, b, c] = m.triangle(got.face as usize);
            let (q, feature) = closest_on_triangle(p, a, b, c);
            assert_eq!((q, feature), (got.point, got.feature));
            assert_eq!((q - p).length_squared(), got.distance2);
            // A bound just above the distance finds it; one below finds nothing.
            let d = got.distance2.sqrt();
            let Some(bounded) = bvh.closest_within(p, d * 1.001 + 1e-9) else {
                panic!("bounded search at {p} found nothing, unbounded {got:?}");
            };
            assert!((bounded.distance2.sqrt() - d).abs() < 1e-7);
            if d > 1e-6 {
                assert!(bvh.closest_within(p, d * 0.999).is_none());
            }
        }
    }

    /// f64 closest point on a triangle by minimising over a fine barycentric grid plus the
    /// edges: a reference independent of Ericson's case analysis.
    fn reference_distance(p: DVec3, t: [DVec3; 3]) -> f64 {
        let seg = |s: DVec3, e: DVec3| {
            let d = e - s;
            let u = ((p - s).dot(d) / d.length_squared()).clamp(0.0, 1.0);
            (s + d * u - p).length()
        };
        let n = (t[1] - t[0]).cross(t[2] - t[0]).normalize();
        let q = p - n * n.dot(p - t[0]);
        // Inside test of the plane projection by barycentric signs.
        let area = |x: DVec3, y: DVec3, z: DVec3| (y - x).cross(z - x).dot(n);
        let inside = area(t[0], t[1], q) >= 0.0 && area(t[1], t[2], q) >= 0.0 && area(t[2], t[0], q) >= 0.0;
        let edges = seg(t[0], t[1]).min(seg(t[1], t[2])).min(seg(t[2], t[0]));
        if inside {
            (q - p).length().min(edges)
        } else {
            edges
        }
    }

    #[test]
    fn projection_matches_an_f64_reference_and_names_the_right_feature() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut seen = [0usize; 3];
        for _ in 0..20_000 {
            let mut v =
                || Vec3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
            let (a, b, c, p) = (v(), v(), v(), v() * 1.2);
            if (b - a).cross(c - a).length() < 1e-2 {
                continue;
            }
            let (q, feature) = closest_on_triangle(p, a, b, c);
            let want = reference_distance(p.as_dvec3(), [a, b, c].map(|x| x.as_dvec3()));
            assert!(((q - p).length() as f64 - want).abs() < 1e-5, "{p} to {a} {b} {c}: {q} vs {want}");
            let corners = [a, b, c];
            match feature {
                Feature::Vertex(k) => {
                    seen[0] += 1;
                    assert_eq!(q, corners[k as usize]);
                }
                Feature::Edge(k) => {
                    seen[1] += 1;
                    let (s, e) = (corners[k as usize], corners[(k as usize + 1) % 3]);
                    assert!((q - s).cross(e - s).length() < 1e-5, "{q} is not on edge {k}");
                }
                Feature::Face => {
                    seen[2] += 1;
                    let n = (b - a).cross(c - a).normalize();
                    // The offset is along the normal.
                    assert!((p - q).cross(n).length() < 1e-4);
                }
            }
        }
        assert!(seen.iter().all(|&s| s > 500), "features seen: {seen:?}");
    }

    #[test]
    fn degenerate_triangles_project_onto_their_edges() {
        let (a, b, c) = (Vec3::ZERO, Vec3::X, Vec3::X * 2.0);
        let (q, f) = closest_on_triangle(Vec3::new(0.5, 1.0, 0.0), a, b, c);
        assert!((q - Vec3::new(0.5, 0.0, 0.0)).length() < 1e-6, "{q}");
        assert!(matches!(f, Feature::Edge(_)));
        let p = Vec3::new(0.3, 0.2, 0.1);
        let (q, f) = closest_on_triangle(p, Vec3::ONE, Vec3::ONE, Vec3::ONE);
        assert_eq!((q, f), (Vec3::ONE, Feature::Vertex(0)));
    }

    #[test]
    fn small_empty_and_bad_inputs() {
        // One triangle: a root with one leaf.
        let v = [Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::NAN];
        let one = TriangleBvh::new(&v, &[[0, 1, 2]]);
        let c = one.closest(Vec3::new(0.2, 0.2, 1.0)).unwrap();
        assert_eq!((c.face, c.feature), (0, Feature::Face));
        assert!((c.distance2 - 1.0).abs() < 1e-6);
        assert!(one.closest(Vec3::NAN).is_none());
        // Faces with a NaN corner or a bad index are left out; their neighbours still answer.
        let bad = TriangleBvh::new(&v, &[[0, 1, 3], [0, 1, 9], [0, 1, 2]]);
        assert_eq!(bad.len(), 1);
        assert_eq!(bad.closest(Vec3::new(0.2, 0.2, 1.0)).unwrap().face, 2);
        let empty = TriangleBvh::new(&v, &[]);
        assert!(empty.is_empty() && empty.closest(Vec3::ZERO).is_none());
    }

    #[test]
    fn equal_centroids_split_in_the_middle() {
        // Many copies of one triangle (equal Morton codes) still build a valid tree.
        let v = [Vec3::ZERO, Vec3::X, Vec3::Y];
        let faces = vec![[0u32, 1, 2]; 1000];
        let bvh = TriangleBvh::new(&v, &faces);
        let c = bvh.closest(Vec3::new(0.1, 0.1, 0.5)).unwrap();
        assert!((c.distance2 - 0.25).abs() < 1e-6);
    }
}
