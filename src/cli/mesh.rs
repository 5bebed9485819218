//! `hairtool mesh`: read, weld and check a mesh.

use std::path::PathBuf;

use hairtool_geometry::mesh_io::{read_mesh, write_mesh};
use hairtool_geometry::topology::{orient_outward, TopologyReport};
use hairtool_geometry::weld::{weld, WeldTolerance};

/// Read a mesh (OBJ, PLY, STL), weld its vertices by position and report whether it is closed,
/// manifold and outward-oriented, and its genus. Optionally write the welded mesh.
#[derive(Debug, Clone, clap::Args)]
pub struct MeshCommand {
    /// The mesh file.
    pub file: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
    /// Skip welding (report the topology as stored).
    #[arg(long)]
    pub no_weld: bool,
    /// Write the welded (and, if closed, outward-oriented) mesh here (.obj or .ply).
    #[arg(short, long)]
    pub output: Option<PathBuf>,
}

impl MeshCommand {
    pub fn run(&self) -> anyhow::Result<()> {
        let mut mesh = read_mesh(&self.file)?;
        let records = mesh.vertices.len();
        let welded = (!self.no_weld).then(|| weld(&mut mesh, WeldTolerance::default()));
        let report = TopologyReport::of(&mesh);
        if self.json {
            let v = serde_json::json!({
                "file": self.file,
                "vertex_records": records,
                "weld": welded,
                "topology": report,
                "closed": report.is_closed(),
                "manifold": report.is_manifold(),
                "outward": report.is_oriented_outward(),
                "genus": report.genus(),
            });
            println!("{}", serde_json::to_string_pretty(&v)?);
        } else {
            println!("file: {}", self.file.display());
            if let Some(w) = welded {
                println!("welded: {} vertex records → {} positions", w.vertices_before, w.vertices_after);
            }
            println!("{}", report.summary());
        }
        if let Some(out) = &self.output {
            if report.is_closed() {
                orient_outward(&mut mesh);
            }
            write_mesh(out, &mesh)?;
        }
        Ok(())
    }
}
