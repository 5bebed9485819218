//! Welding: merge vertices that share a position, so that a mesh stored with one vertex per
//! face corner (STL, many OBJ exporters) gets its real topology back.
//!
//! Positions are quantised to a grid of cell size `tolerance` (`round(p / tolerance)` per
//! axis) and vertices falling into the same cell are merged into the first of them (its
//! position is kept, nothing is averaged). Only positions count: normals and texture
//! coordinates, which the readers here drop anyway, never keep two corners apart — the USC
//! bust needs exactly this plain position welding.
//!
//! The default tolerance is **relative**: `1e-7 × the largest absolute coordinate`, about one
//! `f32` rounding step of the coordinates, so a mesh in metres or in millimetres welds the
//! same corners, and only (near-)identical positions merge. Because this is quantisation, two
//! positions closer than the tolerance can still land in neighbouring cells and stay apart;
//! identical positions always merge. Non-finite positions merge only with bit-identical ones.
//!
//! After merging, faces with two equal indices (degenerate) are dropped, then vertices that no
//! face uses; faces that index a vertex that does not exist are dropped as well.

use std::collections::HashMap;

use crate::Mesh;

/// The cell size used to quantise positions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum WeldTolerance {
    /// A fraction of the largest absolute coordinate of the mesh (scale-free).
    Relative(f64),
    /// An absolute length, in the mesh's units (metres in this project).
    Absolute(f64),
}

impl Default for WeldTolerance {
    /// `Relative(1e-7)`: about one `f32` step of the coordinates.
    fn default() -> Self {
        Self::Relative(1e-7)
    }
}

/// What [`weld`] changed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct WeldReport {
    /// Vertices before welding.
    pub vertices_before: usize,
    /// Vertices after welding and removing unused ones.
    pub vertices_after: usize,
    /// Vertices merged into another one with the same (quantised) position.
    pub merged_vertices: usize,
    /// Distinct positions no face used, removed.
    pub unused_vertices_removed: usize,
    /// Faces before welding.
    pub faces_before: usize,
    /// Faces after welding.
    pub faces_after: usize,
    /// Faces removed because two of their corners became the same vertex.
    pub degenerate_faces_removed: usize,
    /// Faces removed because they indexed a vertex that does not exist.
    pub invalid_faces_removed: usize,
}

/// A vertex's quantised position, or its exact bits when it cannot be quantised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum Key {
    Cell([i64; 3]),
    Bits([u32; 3]),
}

/// The cell size for `mesh` (0 means: compare bits exactly).
fn cell_size(mesh: &Mesh, tolerance: WeldTolerance) -> f64 {
    let cell = match tolerance {
        WeldTolerance::Absolute(a) => a,
        WeldTolerance::Relative(r) => {
            let scale = mesh
                .vertices
                .iter()
                .flat_map(|v| v.to_array())
                .filter(|c| c.is_finite())
                .fold(0f64, |m, c| m.max(c.abs() as f64));
            r * scale
        }
    };
    if cell.is_finite() && cell > 0.0 {
        cell
    } else {
        0.0
    }
}

fn key(p: glam::Vec3, cell: f64) -> Key {
    let exact = Key::Bits(p.to_array().map(f32::to_bits));
    if cell == 0.0 || !p.is_finite() {
        return exact;
    }
    let q = p.to_array().map(|c| (c as f64 / cell).round());
    // Beyond 2^62 cells the cast would saturate and merge distinct points.
    if q.iter().any(|c| c.abs() > 4.6e18) {
        return exact;
    }
    Key::Cell(q.map(|c| c as i64))
}

/// For every vertex, the index of the first vertex with the same key.
fn representatives(mesh: &Mesh, cell: f64) -> Vec<u32> {
    let mut first: HashMap<Key, u32> = HashMap::with_capacity(mesh.vertices.len());
    mesh.vertices.iter().enumerate().map(|(i, &p)| *first.entry(key(p, cell)).or_insert(i as u32)).collect()
}

/// Welds `mesh` in place (see the module docs) and reports what changed.
pub fn weld(mesh: &mut Mesh, tolerance: WeldTolerance) -> WeldReport {
    let cell = cell_size(mesh, tolerance);
    let rep = representatives(mesh, cell);
    let mut report = WeldReport {
        vertices_before: mesh.vertices.len(),
        faces_before: mesh.faces.len(),
        merged_vertices: rep.iter().enumerate().filter(|&(i, &r)| r as usize != i).count(),
        ..WeldReport::default()
    };
    let mut faces = Vec::with_capacity(mesh.faces.len());
    for f in &mesh.faces {
        let Some(g) = f.iter().map(|&v| rep.get(v as usize).copied()).collect::<Option<Vec<u32>>>() else {
            report.invalid_faces_removed += 1;
            continue;
        };
        if g[0] == g[1] || g[1] == g[2] || g[0] == g[2] {
            report.degenerate_faces_removed += 1;
        } else {
            faces.push([g[0], g[1], g[2]]);
        }
    }
    let mut new_index = vec![u32::MAX; mesh.vertices.len()];
    for f in &faces {
        for &v in f {
            new_index[v as usize] = 0;
        }
    }
    let mut vertices = Vec::new();
    for (i, slot) in new_index.iter_mut().enumerate() {
        if *slot == 0 {
            *slot = vertices.len() as u32;
            vertices.push(mesh.vertices[i]);
        }
    }
    for f in &mut faces {
        *f = f.map(|v| new_index[v as usize]);
    }
    let distinct = rep.iter().enumerate().filter(|&(i, &r)| r as usize == i).count();
    report.unused_vertices_removed = distinct - vertices.len();
    report.vertices_after = vertices.len();
    report.faces_after = faces.len();
    *mesh = Mesh::new(vertices, faces);
    report
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh_io::test_support::cube;
    use glam::Vec3;

    /// One vertex per face corner, as STL stores it.
    fn soup(mesh: &Mesh) -> Mesh {
        let vertices: Vec<Vec3> = (0..mesh.faces.len()).flat_map(|f| mesh.triangle(f)).collect();
        let faces = (0..mesh.faces.len() as u32).map(|f| [3 * f, 3 * f + 1, 3 * f + 2]).collect();
        Mesh::new(vertices, faces)
    }

    #[test]
    fn a_triangle_soup_cube_welds_back_to_8_vertices() {
        let mut m = soup(&cube());
        assert_eq!(m.vertices.len(), 36);
        let r = weld(&mut m, WeldTolerance::default());
        let c = cube();
        assert!((0..12).all(|f| m.triangle(f) == c.triangle(f)), "same triangles, corner for corner");
        assert_eq!(
            r,
            WeldReport {
                vertices_before: 36,
                vertices_after: 8,
                merged_vertices: 28,
                unused_vertices_removed: 0,
                faces_before: 12,
                faces_after: 12,
                degenerate_faces_removed: 0,
                invalid_faces_removed: 0,
            }
        );
        assert_eq!(weld(&mut m, WeldTolerance::default()).merged_vertices, 0, "welding is idempotent");
    }

    #[test]
    fn collapsed_faces_and_unused_vertices_are_removed() {
        let v = vec![Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::new(1e-9, 0.0, 0.0), Vec3::splat(5.0), Vec3::NAN];
        let mut m = Mesh::new(v, vec![[0, 1, 2], [3, 1, 2], [0, 3, 1], [0, 1, 9]]);
        let r = weld(&mut m, WeldTolerance::Absolute(1e-6));
        assert_eq!(m.faces, [[0, 1, 2], [0, 1, 2]]);
        assert_eq!(m.vertices, [Vec3::ZERO, Vec3::X, Vec3::Y]);
        assert_eq!((r.merged_vertices, r.degenerate_faces_removed, r.invalid_faces_removed), (1, 1, 1));
        assert_eq!(r.unused_vertices_removed, 2, "the far vertex and the NaN one");
    }

    #[test]
    fn the_default_tolerance_scales_with_the_coordinates() {
        for scale in [1e-3f32, 1.0, 1e3] {
            let p = Vec3::new(0.3, 1.7, -0.1) * scale;
            // One f32 step away in x: well inside the tolerance (1.7e-7 of the scale).
            let near = Vec3::new(f32::from_bits(p.x.to_bits() + 1), p.y, p.z);
            let far = p + Vec3::new(1e-5 * scale, 0.0, 0.0);
            let mut m = Mesh::new(vec![p, near, far, Vec3::ZERO], vec![[0, 2, 3], [1, 2, 3]]);
            let r = weld(&mut m, WeldTolerance::default());
            assert_eq!((r.merged_vertices, m.vertices.len(), m.faces.len()), (1, 3, 2), "scale {scale}");
        }
    }
}
