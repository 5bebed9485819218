//! Loading the bust every command shares: the procedural one by default, or a user's mesh,
//! welded and checked.

use std::path::Path;

use anyhow::{bail, Context};
use hairtool_geometry::bust::procedural_bust;
use hairtool_geometry::mesh_io::read_mesh;
use hairtool_geometry::topology::{orient_outward, TopologyReport};
use hairtool_geometry::weld::{weld, WeldTolerance};
use hairtool_geometry::Mesh;

/// Cell size of the built-in bust mesh.
pub const PROCEDURAL_BUST_CELL_MM: f32 = 4.0;

/// The bust at `path`, welded, checked closed and manifold, oriented outward; or the procedural
/// bust when `path` is `None`.
pub fn load_bust(path: Option<&Path>) -> anyhow::Result<Mesh> {
    let Some(path) = path else {
        return Ok(procedural_bust(PROCEDURAL_BUST_CELL_MM));
    };
    let mut mesh = read_mesh(path).with_context(|| format!("reading the bust {}", path.display()))?;
    weld(&mut mesh, WeldTolerance::default());
    let report = TopologyReport::of(&mesh);
    if mesh.faces.is_empty() {
        bail!("the bust has no faces, in {}", path.display());
    }
    if !report.is_closed() || !report.is_manifold() {
        bail!("the bust is not a closed manifold after welding ({}), in {}", report.summary(), path.display());
    }
    orient_outward(&mut mesh);
    Ok(mesh)
}
