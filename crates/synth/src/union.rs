//! The union `M_surface = M_hair ∪ M_bust` (SPEC section 2, step 4), giving manifold3d only the
//! part of the hair mesh that meets the bust.
//!
//! manifold3d's boolean costs time in proportion to the faces it is given, and on a full
//! hairstyle the marching-cubes hair mesh has 640 k of them (1.2–1.3 s on one thread, the
//! longest step of a tuple), while only ~8 % lie within 6 mm of the bust. So the marching-cubes
//! grid is cut into blocks of [`BLOCK`]³ cubes, classified by the bust's signed distance at
//! their centres: **near** (the bust surface may pass within [`MARGIN_CELLS`] cells of the
//! block), **outside** or **inside** the bust. Then
//!
//! 1. the hair faces of the near blocks, closed off with **caps** on the faces between near and
//!    other blocks (the part of each such block face inside the solid, cut by the same face
//!    rule as [`hairtool_geometry::marching_cubes`], so the caps meet the marching-cubes
//!    segments exactly, and triangulated face by face with as few triangles as its boundary
//!    allows, [`crate::cap`]: 4.6 k cap faces on `wavy_10k` instead of 60 k square by square,
//!    and the union 0.50 → 0.34 s), form a closed solid `C`;
//! 2. manifold3d computes `C ∪ M_bust`; the caps towards inside blocks lie inside the bust and
//!    vanish, the caps towards outside blocks lie at least the margin away from it and come
//!    back unchanged;
//! 3. those caps are removed again and the hair faces of the outside blocks joined on (vertices
//!    meet by their exact positions); the faces of inside blocks are dropped (they are inside
//!    the bust).
//!
//! The result is the same surface as the union of the whole meshes (tested: same faces up to
//! their order, same volume); nothing is approximated. Near blocks are grown where blocks meet
//! only along an edge or at a corner (a well-composed set), so that the caps form a manifold
//! surface. Each step is checked — `C` closed and manifold, every outside cap found again, the
//! joined mesh closed, manifold and outward — and if any check fails the whole meshes go to
//! manifold3d instead (the report says why).

use std::collections::{HashMap, HashSet};

use glam::Vec3;
use hairtool_geometry::boolean::{mesh_boolean_prechecked, BooleanError, BooleanOp};
use hairtool_geometry::grid::GridSpec;
use hairtool_geometry::marching_cubes::edge_point;
use hairtool_geometry::morphology::VoxelGrid;
use hairtool_geometry::sdf::MeshSdf;
use hairtool_geometry::spatial::morton3;
use hairtool_geometry::topology::is_closed_manifold_outward;
use hairtool_geometry::Mesh;
use rayon::prelude::*;

use crate::cap::{self, Lat};
use crate::hair_mesh::HairSurface;

/// Marching-cubes cubes per block side.
pub const BLOCK: usize = 4;

/// How close (in cells) the bust surface may come to a block that is not near.
pub const MARGIN_CELLS: f32 = 1.5;

/// How the union was computed.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct UnionReport {
    /// Hair faces given to manifold3d (all of them after a fallback).
    pub hair_faces_in_boolean: usize,
    /// Hair faces passed through unchanged (outside blocks).
    pub hair_faces_passed: usize,
    /// Hair faces dropped for lying deep inside the bust.
    pub hair_faces_dropped: usize,
    /// Cap faces added to close the near part.
    pub cap_faces: usize,
    /// Why the whole meshes went to manifold3d, if they did.
    pub fallback: Option<String>,
}

/// Block classes.
const OUT: u8 = 0;
const NEAR: u8 = 1;
const IN: u8 = 2;

/// `hair ∪ bust` (see the module docs). `bust_sdf` must be the bust's; both meshes closed,
/// manifold and outward (the hair by construction, the bust checked at load).
pub fn hair_bust_union(
    hair: &HairSurface,
    bust: &Mesh,
    bust_sdf: &MeshSdf,
) -> Result<(Mesh, UnionReport), BooleanError> {
    match split_union(hair, bust, bust_sdf) {
        Ok(done) => Ok(done),
        Err(reason) => {
            let mesh = mesh_boolean_prechecked(&hair.mesh, bust, BooleanOp::Union)?;
            let report = UnionReport {
                hair_faces_in_boolean: hair.mesh.faces.len(),
                fallback: Some(reason),
                ..UnionReport::default()
            };
            Ok((mesh, report))
        }
    }
}

/// A position as a hashable key (exact bits).
fn key(p: Vec3) -> [u32; 3] {
    [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()]
}

/// A triangle as a key independent of which corner comes first (orientation kept).
fn tri_key(p: [Vec3; 3]) -> [[u32; 3]; 3] {
    let k = p.map(key);
    let first = (0..3).min_by_key(|&i| k[i]).unwrap_or(0);
    [k[first], k[(first + 1) % 3], k[(first + 2) % 3]]
}

/// The block grid over the cubes of the marching-cubes grid.
struct Blocks {
    /// Blocks per axis.
    n: [usize; 3],
    class: Vec<u8>,
}

impl Blocks {
    fn index(&self, b: [usize; 3]) -> usize {
        b[0] + self.n[0] * (b[1] + self.n[1] * b[2])
    }

    fn near(&self, b: [usize; 3]) -> bool {
        self.class[self.index(b)] == NEAR
    }

    /// Grows the near set until no two near (or two non-near) blocks meet only along an edge
    /// or at a corner; returns how many blocks it added.
    fn make_well_composed(&mut self) -> usize {
        let [nx, ny, nz] = self.n;
        let mut added = 0;
        loop {
            let mut grow: Vec<usize> = Vec::new();
            // 2 × 2 blocks around an edge along `axis`: diagonal pairs alike, the other pair not.
            for axis in 0..3 {
                let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
                for k in 0..self.n[axis] {
                    for i in 0..self.n[u].saturating_sub(1) {
                        for j in 0..self.n[v].saturating_sub(1) {
                            let at = |di: usize, dj: usize| on_plane(axis, k, i + di, j + dj);
                            let q = [at(0, 0), at(1, 0), at(0, 1), at(1, 1)];
                            let s = q.map(|b| self.near(b));
                            if s[0] == s[3] && s[1] == s[2] && s[0] != s[1] {
                                grow.extend(q.iter().filter(|b| !self.near(**b)).map(|b| self.index(*b)));
                            }
                        }
                    }
                }
            }
            // 2 × 2 × 2 blocks around a corner: exactly two antipodal blocks alike.
            for k in 0..nz.saturating_sub(1) {
                for j in 0..ny.saturating_sub(1) {
                    for i in 0..nx.saturating_sub(1) {
                        let c: [[usize; 3]; 8] =
                            std::array::from_fn(|m| [i + (m & 1), j + (m >> 1 & 1), k + (m >> 2 & 1)]);
                        let s = c.map(|b| self.near(b));
                        let count = s.iter().filter(|&&x| x).count();
                        let odd = |want: bool| (0..4).any(|m| s[m] == want && s[7 - m] == want);
                        if (count == 2 && odd(true)) || (count == 6 && odd(false)) {
                            grow.extend(c.iter().filter(|b| !self.near(**b)).map(|b| self.index(*b)));
                        }
                    }
                }
            }
            if grow.is_empty() {
                return added;
            }
            for b in grow {
                if self.class[b] != NEAR {
                    self.class[b] = NEAR;
                    added += 1;
                }
            }
        }
    }
}

/// Grid coordinates: `k` along `axis`, `i` and `j` along the next two axes (cyclically).
fn on_plane(axis: usize, k: usize, i: usize, j: usize) -> [usize; 3] {
    let mut g = [0; 3];
    g[axis] = k;
    g[(axis + 1) % 3] = i;
    g[(axis + 2) % 3] = j;
    g
}

/// The closed solid `C` of the module docs as it is built: the near hair faces, then caps.
struct CutSolid<'g> {
    spec: GridSpec,
    grid: &'g VoxelGrid,
    vertices: Vec<Vec3>,
    faces: Vec<[u32; 3]>,
    /// The near hair vertices by exact position (where the caps meet them).
    hair_at: HashMap<[u32; 3], u32>,
    /// Cap corners by grid node index.
    corners: HashMap<usize, u32>,
    /// The caps towards outside blocks, by [`tri_key`].
    out_caps: HashSet<[[u32; 3]; 3]>,
}

impl CutSolid<'_> {
    /// The marching-cubes field value at a grid node (inside: −½).
    fn value(&self, node: [usize; 3]) -> f32 {
        if self.grid.get(node[0], node[1], node[2]) {
            -0.5
        } else {
            0.5
        }
    }

    /// The vertex at a grid node (a cap corner inside the solid).
    fn corner(&mut self, c: [usize; 3]) -> u32 {
        let (vertices, spec) = (&mut self.vertices, &self.spec);
        *self.corners.entry(spec.index(c[0], c[1], c[2])).or_insert_with(|| {
            vertices.push(spec.node_position(c[0], c[1], c[2]));
            (vertices.len() - 1) as u32
        })
    }

    /// The hair vertex marching cubes put on the grid edge between nodes `a` and `z` (one
    /// cell apart along `axis`).
    fn side_point(&self, a: [usize; 3], z: [usize; 3], axis: usize) -> Result<u32, String> {
        let (lower, upper) = if a[axis] < z[axis] { (a, z) } else { (z, a) };
        let p = edge_point(&self.spec, lower, axis, self.value(lower), self.value(upper), 0.0);
        self.hair_at.get(&key(p)).copied().ok_or_else(|| format!("a cap vertex at {p} has no hair vertex"))
    }

    /// The vertex of a lattice point of the cap face at `plane` along `axis` whose lowest grid
    /// node is `origin` (on the other two axes): a cap corner at a node, the hair vertex at a
    /// side midpoint.
    fn lattice_vertex(&mut self, axis: usize, plane: usize, origin: [usize; 2], p: Lat) -> Result<u32, String> {
        let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
        let node = |a: i64, b: i64| on_plane(axis, plane, origin[0] + a as usize / 2, origin[1] + b as usize / 2);
        match (p[0] % 2 == 1, p[1] % 2 == 1) {
            (false, false) => Ok(self.corner(node(p[0], p[1]))),
            (true, false) => self.side_point(node(p[0] - 1, p[1]), node(p[0] + 1, p[1]), u),
            (false, true) => self.side_point(node(p[0], p[1] - 1), node(p[0], p[1] + 1), v),
            (true, true) => Err(format!("lattice point {p:?} is no cap vertex")),
        }
    }

    /// Caps the block face at `plane` along `axis` over grid squares `ru × rv` of the other two
    /// axes: the part inside the solid, cut like marching cubes cuts a cube face, in few
    /// triangles ([`crate::cap`]), facing `normal`. `outside`: the face looks at an outside
    /// block (its caps come back).
    fn cap_face(
        &mut self,
        axis: usize,
        plane: usize,
        ru: std::ops::Range<usize>,
        rv: std::ops::Range<usize>,
        normal: Vec3,
        outside: bool,
    ) -> Result<(), String> {
        let inside = |i: usize, j: usize| self.value(on_plane(axis, plane, ru.start + i, rv.start + j)) < 0.0;
        let loops = cap::face_loops(ru.len(), rv.len(), inside)?;
        if loops.is_empty() {
            return Ok(());
        }
        for t in cap::triangulate(&loops)? {
            let mut f = [0u32; 3];
            for (slot, p) in f.iter_mut().zip(t) {
                *slot = self.lattice_vertex(axis, plane, [ru.start, rv.start], p)?;
            }
            let [a, b, c] = f.map(|x| self.vertices[x as usize]);
            if (b - a).cross(c - a).dot(normal) < 0.0 {
                f.swap(1, 2);
            }
            if outside {
                self.out_caps.insert(tri_key(f.map(|x| self.vertices[x as usize])));
            }
            self.faces.push(f);
        }
        Ok(())
    }
}

/// The split union, or why it could not be used.
fn split_union(hair: &HairSurface, bust: &Mesh, bust_sdf: &MeshSdf) -> Result<(Mesh, UnionReport), String> {
    let grid = &hair.grid;
    let spec = grid.spec();
    let dims = spec.dims;
    if dims.iter().any(|&d| d < 2) {
        return Err("the hair grid is flat".into());
    }
    let cubes = dims.map(|d| d - 1);
    let n = cubes.map(|c| c.div_ceil(BLOCK));
    // Blocks by the bust's signed distance at their centres.
    let cell = spec.cell_m;
    let margin = MARGIN_CELLS * cell;
    let geometry = |b: usize| {
        let bb = [b % n[0], (b / n[0]) % n[1], b / (n[0] * n[1])];
        let lo = bb.map(|x| (x * BLOCK) as f32);
        let hi: [f32; 3] = std::array::from_fn(|a| ((bb[a] + 1) * BLOCK).min(cubes[a]) as f32);
        let centre = spec.origin + Vec3::new(lo[0] + hi[0], lo[1] + hi[1], lo[2] + hi[2]) * (0.5 * cell);
        let half = Vec3::new(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]).length() * 0.5 * cell;
        (centre, half)
    };
    let count = n[0] * n[1] * n[2];
    // Blocks in Morton order, in chunks. A block whose centre is closer to the previous centre
    // `q` than `|d(q)|` less its reach lies wholly on q's side, far from the bust: no query
    // (deep inside the bust, where a closest-point search looks at most of its surface, that is
    // most blocks). The others get a query bounded by `|d(q)| + |p − q|`.
    let mut order: Vec<(u64, u32)> = (0..count)
        .into_par_iter()
        .map(|b| {
            let (x, y, z) = (b % n[0], (b / n[0]) % n[1], b / (n[0] * n[1]));
            (morton3([x as u64, y as u64, z as u64]), b as u32)
        })
        .collect();
    order.par_sort_unstable();
    let mut class = vec![NEAR; count];
    let classified: Vec<(u32, u8)> = order
        .par_chunks(256)
        .flat_map_iter(|chunk| {
            let mut last: Option<(Vec3, f32)> = None;
            chunk.iter().map(move |&(_, b)| {
                let (p, half) = geometry(b as usize);
                let reach = half + margin;
                let d = match last {
                    Some((q, dq)) => {
                        let gap = (p - q).length();
                        if gap + reach < dq.abs() * (1.0 - 1e-4) {
                            return (b, if dq < 0.0 { IN } else { OUT });
                        }
                        let bound = (dq.abs() + gap) * (1.0 + 1e-5) + 1e-7;
                        bust_sdf.signed_distance_within(p, bound).unwrap_or_else(|| bust_sdf.signed_distance(p))
                    }
                    None => bust_sdf.signed_distance(p),
                };
                last = d.is_finite().then_some((p, d));
                let c = if d.is_nan() || d.abs() <= reach {
                    NEAR
                } else if d < 0.0 {
                    IN
                } else {
                    OUT
                };
                (b, c)
            })
        })
        .collect();
    for (b, c) in classified {
        class[b as usize] = c;
    }
    let mut blocks = Blocks { n, class };
    blocks.make_well_composed();

    // Each hair face by the block of its cube (its centroid lies strictly inside the cube).
    let m = &hair.mesh;
    let face_class: Vec<u8> = m
        .faces
        .par_iter()
        .map(|f| {
            let c = (m.vertices[f[0] as usize] + m.vertices[f[1] as usize] + m.vertices[f[2] as usize]) / 3.0;
            let g = (c - spec.origin) / cell;
            let b: [usize; 3] = std::array::from_fn(|a| (g[a].max(0.0) as usize).min(cubes[a] - 1) / BLOCK);
            blocks.class[blocks.index(b)]
        })
        .collect();

    // C: the near faces and the caps.
    let mut in_c = vec![u32::MAX; m.vertices.len()];
    let mut c_vertices: Vec<Vec3> = Vec::new();
    let mut c_faces: Vec<[u32; 3]> = Vec::new();
    for (f, _) in m.faces.iter().zip(&face_class).filter(|(_, &c)| c == NEAR) {
        c_faces.push(f.map(|v| {
            let slot = &mut in_c[v as usize];
            if *slot == u32::MAX {
                *slot = c_vertices.len() as u32;
                c_vertices.push(m.vertices[v as usize]);
            }
            *slot
        }));
    }
    let near_faces = c_faces.len();
    let hair_at = c_vertices.iter().enumerate().map(|(i, p)| (key(*p), i as u32)).collect();
    let mut cut = CutSolid {
        spec,
        grid,
        vertices: c_vertices,
        faces: c_faces,
        hair_at,
        corners: HashMap::new(),
        out_caps: HashSet::new(),
    };
    for (index, _) in blocks.class.iter().enumerate().filter(|(_, &c)| c == NEAR) {
        let b = [index % n[0], (index / n[0]) % n[1], index / (n[0] * n[1])];
        for (axis, up) in (0..3).flat_map(|a| [(a, false), (a, true)]) {
            let other = if up { b[axis] + 1 } else { b[axis].wrapping_sub(1) };
            if other >= n[axis] {
                continue; // the grid's border: no solid there
            }
            let mut nb = b;
            nb[axis] = other;
            let kind = blocks.class[blocks.index(nb)];
            if kind == NEAR {
                continue;
            }
            let plane = if up { ((b[axis] + 1) * BLOCK).min(cubes[axis]) } else { b[axis] * BLOCK };
            let range = |a: usize| b[a] * BLOCK..((b[a] + 1) * BLOCK).min(cubes[a]);
            let mut normal = Vec3::ZERO;
            normal[axis] = if up { 1.0 } else { -1.0 };
            cut.cap_face(axis, plane, range((axis + 1) % 3), range((axis + 2) % 3), normal, kind == OUT)?;
        }
    }
    let CutSolid { vertices: c_vertices, faces: c_faces, out_caps, .. } = cut;
    let cap_faces = c_faces.len() - near_faces;
    let passed = face_class.iter().filter(|&&c| c == OUT).count();
    let report = UnionReport {
        hair_faces_in_boolean: near_faces,
        hair_faces_passed: passed,
        hair_faces_dropped: m.faces.len() - near_faces - passed,
        cap_faces,
        fallback: None,
    };

    // C ∪ bust.
    let near_part = if c_faces.is_empty() {
        bust.clone()
    } else {
        let c = Mesh::new(c_vertices, c_faces);
        if !is_closed_manifold_outward(&c) {
            return Err("the near part of the hair with its caps is not a closed, manifold, outward solid".into());
        }
        mesh_boolean_prechecked(&c, bust, BooleanOp::Union).map_err(|e| format!("the union of the near part: {e}"))?
    };

    // Without the outside caps, with the outside hair faces.
    let mut used = vec![u32::MAX; near_part.vertices.len()];
    let mut vertices: Vec<Vec3> = Vec::with_capacity(near_part.vertices.len() + m.vertices.len());
    let mut faces: Vec<[u32; 3]> = Vec::with_capacity(near_part.faces.len() + passed);
    let mut removed = 0usize;
    for f in &near_part.faces {
        if out_caps.contains(&tri_key(f.map(|v| near_part.vertices[v as usize]))) {
            removed += 1;
            continue;
        }
        faces.push(f.map(|v| {
            let slot = &mut used[v as usize];
            if *slot == u32::MAX {
                *slot = vertices.len() as u32;
                vertices.push(near_part.vertices[v as usize]);
            }
            *slot
        }));
    }
    if removed != out_caps.len() {
        return Err(format!("{} of the {} outside caps came back from the union", removed, out_caps.len()));
    }
    let at_position: HashMap<[u32; 3], u32> = vertices.iter().enumerate().map(|(i, p)| (key(*p), i as u32)).collect();
    let mut in_final = vec![u32::MAX; m.vertices.len()];
    for (f, _) in m.faces.iter().zip(&face_class).filter(|(_, &c)| c == OUT) {
        let mut out = [0u32; 3];
        for (o, &v) in out.iter_mut().zip(f) {
            let slot = &mut in_final[v as usize];
            if *slot == u32::MAX {
                let p = m.vertices[v as usize];
                *slot = if in_c[v as usize] != u32::MAX {
                    // On the cut: the union's copy of the vertex.
                    *at_position.get(&key(p)).ok_or_else(|| format!("the cut vertex at {p} is gone from the union"))?
                } else {
                    vertices.push(p);
                    (vertices.len() - 1) as u32
                };
            }
            *o = *slot;
        }
        faces.push(out);
    }
    let mesh = Mesh::new(vertices, faces);
    if !is_closed_manifold_outward(&mesh) {
        return Err("the joined surface is not closed, manifold and outward".into());
    }
    Ok((mesh, report))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hair_mesh::solid_surface_with_grid;
    use hairtool_geometry::grid::{GridSpec, ScalarGrid};
    use hairtool_geometry::marching_cubes::marching_cubes;
    use hairtool_geometry::morphology::VoxelGrid;

    /// A voxelised blob crossing a sphere "bust", as the pipeline would make it.
    fn hair_and_bust(offset: Vec3) -> (HairSurface, Mesh) {
        let bust_spec = GridSpec::covering(Vec3::splat(-0.1), Vec3::splat(0.1), 0.006, 2);
        let bust = marching_cubes(&ScalarGrid::from_fn(bust_spec, |p| p.length() - 0.08), 0.0);
        let mut solid = VoxelGrid::new(Vec3::splat(-0.2), 0.003, [140, 140, 140]);
        for k in 0..140 {
            for j in 0..140 {
                for i in 0..140 {
                    let p = solid.spec().node_position(i, j, k) - offset;
                    // A thick shell cap over the sphere's top and a torus around it.
                    let shell = (p.length() - 0.085).abs() < 0.012 && p.y > -0.02;
                    let ring = Vec3::new(Vec3::new(p.x, 0.0, p.z).length() - 0.1, p.y + 0.03, 0.0).length() < 0.015;
                    if shell || ring {
                        solid.set(i, j, k, true);
                    }
                }
            }
        }
        (solid_surface_with_grid(&solid).unwrap(), bust)
    }

    fn sorted_faces(m: &Mesh) -> Vec<[[u32; 3]; 3]> {
        let mut f: Vec<_> = m.faces.iter().map(|f| tri_key(f.map(|v| m.vertices[v as usize]))).collect();
        f.sort_unstable();
        f
    }

    #[test]
    fn split_union_equals_the_whole_union() {
        for offset in [Vec3::ZERO, Vec3::new(0.011, -0.007, 0.004)] {
            let (hair, bust) = hair_and_bust(offset);
            let sdf = MeshSdf::new(&bust).unwrap();
            let (split, report) = hair_bust_union(&hair, &bust, &sdf).unwrap();
            assert_eq!(report.fallback, None, "{report:?}");
            assert!(report.hair_faces_passed > 0 && report.hair_faces_in_boolean > 0, "{report:?}");
            assert!(report.hair_faces_in_boolean < hair.mesh.faces.len() / 2, "{report:?}");
            let whole = mesh_boolean_prechecked(&hair.mesh, &bust, BooleanOp::Union).unwrap();
            assert!(is_closed_manifold_outward(&split));
            assert_eq!(split.faces.len(), whole.faces.len(), "{report:?}");
            // The same faces, but for a few polygons along the intersection curves that
            // manifold3d triangulates another way (same corners, same plane).
            let (a, b) = (sorted_faces(&split), sorted_faces(&whole));
            let sb: HashSet<_> = b.iter().collect();
            let differ = a.iter().filter(|f| !sb.contains(f)).count();
            assert!(differ * 1000 < a.len(), "{differ} of {} faces differ", a.len());
            let corners = |m: &Mesh| {
                let mut c: Vec<[u32; 3]> = m.faces.iter().flatten().map(|&v| key(m.vertices[v as usize])).collect();
                c.sort_unstable();
                c.dedup();
                c
            };
            assert_eq!(corners(&split), corners(&whole));
            assert!((split.area() - whole.area()).abs() < 1e-9 * whole.area());
            let (a, b) = (split.signed_volume(), whole.signed_volume());
            assert!((a - b).abs() < 1e-9 * b.abs(), "{a} vs {b}");
        }
    }

    #[test]
    fn hair_away_from_the_bust_passes_through_and_hair_inside_is_dropped() {
        // Far away: nothing near, the union is both meshes side by side.
        let (hair, bust) = hair_and_bust(Vec3::ZERO);
        let far = Mesh::new(bust.vertices.iter().map(|p| *p + Vec3::new(1.0, 0.0, 0.0)).collect(), bust.faces.clone());
        let sdf = MeshSdf::new(&far).unwrap();
        let (u, report) = hair_bust_union(&hair, &far, &sdf).unwrap();
        assert_eq!(report.fallback, None);
        assert_eq!(report.hair_faces_in_boolean, 0);
        assert_eq!(u.faces.len(), hair.mesh.faces.len() + far.faces.len());
        // A huge bust around everything: the union is the bust.
        let big_spec = GridSpec::covering(Vec3::splat(-0.5), Vec3::splat(0.5), 0.05, 2);
        let big = marching_cubes(&ScalarGrid::from_fn(big_spec, |p| p.length() - 0.45), 0.0);
        let sdf = MeshSdf::new(&big).unwrap();
        let (u, report) = hair_bust_union(&hair, &big, &sdf).unwrap();
        assert_eq!((report.fallback, report.hair_faces_dropped), (None, hair.mesh.faces.len()));
        assert_eq!(sorted_faces(&u), sorted_faces(&big));
    }

    #[test]
    fn blocks_meeting_at_an_edge_or_a_corner_are_joined() {
        let mut b = Blocks { n: [3, 3, 3], class: vec![OUT; 27] };
        let (i0, i1) = (b.index([0, 0, 1]), b.index([1, 1, 1]));
        b.class[i0] = NEAR;
        b.class[i1] = NEAR;
        assert!(b.make_well_composed() > 0);
        let mut c = Blocks { n: [2, 2, 2], class: vec![OUT; 8] };
        let (j0, j1) = (c.index([0, 0, 0]), c.index([1, 1, 1]));
        c.class[j0] = NEAR;
        c.class[j1] = NEAR;
        assert!(c.make_well_composed() > 0);
        assert!(c.make_well_composed() == 0);
    }
}
