//! Indexed triangle meshes.

use glam::Vec3;

/// An indexed triangle mesh, positions in metres, counter-clockwise faces seen from outside.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mesh {
    pub vertices: Vec<Vec3>,
    pub faces: Vec<[u32; 3]>,
}

impl Mesh {
    pub fn new(vertices: Vec<Vec3>, faces: Vec<[u32; 3]>) -> Self {
        Self { vertices, faces }
    }

    /// The three corner positions of face `f`.
    pub fn triangle(&self, f: usize) -> [Vec3; 3] {
        let [a, b, c] = self.faces[f];
        [self.vertices[a as usize], self.vertices[b as usize], self.vertices[c as usize]]
    }

    /// Unnormalised face normal (twice the area times the unit normal).
    pub fn face_normal_scaled(&self, f: usize) -> Vec3 {
        let [a, b, c] = self.triangle(f);
        (b - a).cross(c - a)
    }

    /// Axis-aligned bounds, `None` for a mesh without vertices.
    pub fn bounds(&self) -> Option<(Vec3, Vec3)> {
        let first = *self.vertices.first()?;
        Some(self.vertices.iter().fold((first, first), |(lo, hi), p| (lo.min(*p), hi.max(*p))))
    }

    /// Total surface area.
    pub fn area(&self) -> f64 {
        (0..self.faces.len()).map(|f| 0.5 * self.face_normal_scaled(f).length() as f64).sum()
    }

    /// Signed volume (positive for a closed, outward-oriented mesh), by the divergence theorem.
    pub fn signed_volume(&self) -> f64 {
        self.faces
            .iter()
            .map(|&[a, b, c]| {
                let (a, b, c) = (
                    self.vertices[a as usize].as_dvec3(),
                    self.vertices[b as usize].as_dvec3(),
                    self.vertices[c as usize].as_dvec3(),
                );
                a.dot(b.cross(c)) / 6.0
            })
            .sum()
    }

    /// Per-vertex normals, area-weighted average of the incident faces, normalised.
    pub fn vertex_normals(&self) -> Vec<Vec3> {
        let mut n = vec![Vec3::ZERO; self.vertices.len()];
        for (f, face) in self.faces.iter().enumerate() {
            let fn_ = self.face_normal_scaled(f);
            for &v in face {
                n[v as usize] += fn_;
            }
        }
        n.iter().map(|v| v.normalize_or_zero()).collect()
    }
}
