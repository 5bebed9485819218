//! Triangle meshes and the geometry the hair pipeline needs.

pub mod mesh;

pub use mesh::Mesh;
