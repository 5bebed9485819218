//! Triangle meshes and the geometry the hair pipeline needs.

pub mod bust;
pub mod grid;
pub mod marching_cubes;
pub mod mesh;
pub mod sdf;

pub use mesh::Mesh;
