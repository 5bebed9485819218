//! The template bust every command shares: the procedural one by default, or a user's mesh,
//! welded, checked closed and manifold, and oriented outward (synthesis unites hair with it
//! and inference measures signed distances to it, so an open bust is refused up front).

use std::path::{Path, PathBuf};

use crate::bust::procedural_bust;
use crate::mesh_io::{read_mesh, MeshError};
use crate::topology::{orient_outward, TopologyReport};
use crate::weld::{weld, WeldTolerance};
use crate::Mesh;

/// Cell size of the built-in bust mesh.
pub const PROCEDURAL_BUST_CELL_MM: f32 = 4.0;

/// Why a bust file cannot be used. The path comes last.
#[derive(Debug, thiserror::Error)]
pub enum BustError {
    /// The mesh file cannot be read (the inner error says why, and names the path).
    #[error("reading the bust: {0}")]
    Read(MeshError),
    #[error("the bust has no faces, in {path}")]
    NoFaces { path: PathBuf },
    #[error("the bust is not a closed manifold after welding ({summary}), in {path}")]
    NotClosed { summary: String, path: PathBuf },
}

// By hand, not `#[from]`: that would also make the mesh error the `source`, and it is already in
// the message.
impl From<MeshError> for BustError {
    fn from(e: MeshError) -> Self {
        BustError::Read(e)
    }
}

/// The bust at `path`, welded, checked closed and manifold, oriented outward; or the
/// procedural bust when `path` is `None`.
pub fn load_bust(path: Option<&Path>) -> Result<Mesh, BustError> {
    let Some(path) = path else {
        return Ok(procedural_bust(PROCEDURAL_BUST_CELL_MM));
    };
    let mut mesh = read_mesh(path)?;
    weld(&mut mesh, WeldTolerance::default());
    if mesh.faces.is_empty() {
        return Err(BustError::NoFaces { path: path.to_path_buf() });
    }
    let report = TopologyReport::of(&mesh);
    if !report.is_closed() || !report.is_manifold() {
        return Err(BustError::NotClosed { summary: report.summary(), path: path.to_path_buf() });
    }
    orient_outward(&mut mesh);
    Ok(mesh)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh_io::write_obj;

    #[test]
    fn default_is_the_procedural_bust_and_bad_files_are_named() {
        let bust = load_bust(None).expect("procedural bust");
        assert!(TopologyReport::of(&bust).is_closed());
        let dir = tempfile::tempdir().expect("tempdir");
        // One triangle: open.
        let open = Mesh::new(vec![glam::Vec3::ZERO, glam::Vec3::X, glam::Vec3::Y], vec![[0, 1, 2]]);
        let path = dir.path().join("open.obj");
        write_obj(&path, &open).expect("write");
        let err = load_bust(Some(&path)).expect_err("open bust");
        assert!(matches!(err, BustError::NotClosed { .. }), "{err}");
        assert!(err.to_string().contains("open.obj"), "{err}");
        let missing = dir.path().join("missing.obj");
        let err = load_bust(Some(&missing)).expect_err("missing");
        assert!(matches!(err, BustError::Read(_)) && err.to_string().contains("missing.obj"), "{err}");
        // A closed bust written inside out comes back outward.
        let mut inside_out = bust.clone();
        for f in &mut inside_out.faces {
            f.swap(1, 2);
        }
        let path = dir.path().join("inside_out.obj");
        write_obj(&path, &inside_out).expect("write");
        let back = load_bust(Some(&path)).expect("closed bust");
        assert!(back.signed_volume() > 0.0);
    }
}
