//! Times indexing a surface for signed distance: parry's BVH alone, with parry's pseudo-normals,
//! and `MeshSdf::new` (the BVH beside our parallel pseudo-normals).
//!   cargo run --release -p hairtool-geometry --example sdf_index -- SURFACE.ply
use std::time::Instant;

use parry3d::shape::{TriMesh, TriMeshFlags};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args().nth(1).ok_or("usage: sdf_index SURFACE")?;
    let mesh = hairtool_geometry::mesh_io::read_mesh(std::path::Path::new(&path))?;
    println!("{} vertices, {} faces", mesh.vertices.len(), mesh.faces.len());
    for _ in 0..3 {
        let t = Instant::now();
        let _plain = TriMesh::with_flags(mesh.vertices.clone(), mesh.faces.clone(), TriMeshFlags::empty())
            .map_err(|e| format!("{e:?}"))?;
        let plain = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let _oriented = TriMesh::with_flags(mesh.vertices.clone(), mesh.faces.clone(), TriMeshFlags::ORIENTED)
            .map_err(|e| format!("{e:?}"))?;
        let oriented = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let _sdf = hairtool_geometry::sdf::MeshSdf::new(&mesh)?;
        println!(
            "parry BVH only {plain:.3} s, parry BVH + its pseudo-normals {oriented:.3} s, MeshSdf::new {:.3} s",
            t.elapsed().as_secs_f64()
        );
    }
    Ok(())
}
