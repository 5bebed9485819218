//! Triangle meshes and the geometry the hair pipeline needs.

pub mod boolean;
pub mod bust;
pub mod bust_file;
pub mod clean;
pub mod closest;
pub mod grid;
pub mod marching_cubes;
pub mod mesh;
pub mod mesh_io;
pub mod morphology;
pub mod sampling;
pub mod sdf;
pub mod spatial;
pub mod topology;
pub mod weld;

pub use mesh::Mesh;
