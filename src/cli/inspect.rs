//! `hairtool inspect`: what is inside a synthesis tuple, in numbers and pictures.

use std::path::PathBuf;

use anyhow::Context;
use glam::Vec3;
use hairtool_dataset::{read_tuple, Parts, Tuple};
use hairtool_geometry::Mesh;
use hairtool_render::png::{save_rgb_png, side_by_side};
use hairtool_render::points::{orientation_color, render_points, sdf_color};
use hairtool_render::{render_gallery, Camera, Gallery, Lens, RenderStyle, View};

/// Print the counts of a synthesis tuple (.h5) and render pictures of it into a folder: the
/// surface mesh, the uniform and salient clouds coloured by orientation, and the queries of the
/// mid-sagittal slab coloured by signed distance (blue inside, red outside).
#[derive(Debug, Clone, clap::Args)]
pub struct InspectCommand {
    /// A tuple written by `hairtool synth`.
    pub file: PathBuf,
    /// Folder for the pictures (default: next to the file, NAME-inspect/).
    #[arg(short, long)]
    pub out: Option<PathBuf>,
    /// Size of each view in pixels.
    #[arg(long, default_value_t = 400)]
    pub size: u32,
    /// Print the counts only.
    #[arg(long)]
    pub no_pictures: bool,
}

fn v3(p: &[f32]) -> Vec3 {
    Vec3::new(p[0], p[1], p[2])
}

impl InspectCommand {
    pub fn run(&self) -> anyhow::Result<()> {
        let t = read_tuple(&self.file, Parts::ALL)?;
        print_counts(&t);
        // Timings live beside tuples/ in timings/NAME.json.
        let timings = self
            .file
            .parent()
            .and_then(|d| d.parent())
            .map(|d| d.join("timings").join(format!("{}.json", t.info.name)));
        if let Some(text) = timings.and_then(|p| std::fs::read_to_string(p).ok()) {
            println!("seconds:  {}", text.trim());
        }
        if self.no_pictures {
            return Ok(());
        }
        let out = self.out.clone().unwrap_or_else(|| {
            let stem = self.file.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
            self.file.with_file_name(format!("{stem}-inspect"))
        });
        std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
        let mesh = Mesh::new(t.mesh_vertices.iter().map(|p| v3(p)).collect(), t.mesh_faces.clone());
        let style = RenderStyle::default();
        let gallery = Gallery { tile_width: self.size, tile_height: self.size, ..Gallery::default() };
        let bounds = mesh.bounds().context("the tuple's mesh is empty")?;
        let cams = gallery.cameras(bounds)?;

        let img = render_gallery(None, Some(&mesh), &gallery, &style)?;
        save_rgb_png(&out.join("surface.png"), &img)?;
        let cloud = |rows: &[[f32; 7]], name: &str, hair_only: bool| -> anyhow::Result<()> {
            let step = (rows.len() / 400_000).max(1);
            let pick: Vec<&[f32; 7]> = rows.iter().step_by(step).filter(|r| !hair_only || r[6] > 0.5).collect();
            let pts: Vec<Vec3> = pick.iter().map(|r| v3(&r[..3])).collect();
            let cols: Vec<[u8; 3]> = pick
                .iter()
                .map(|r| if r[6] > 0.5 { orientation_color(v3(&r[3..6])) } else { [150, 150, 150] })
                .collect();
            let tiles: Vec<_> =
                cams.iter().map(|c| render_points(&pts, &cols, None, c, &style, 1.0)).collect::<Result<_, _>>()?;
            save_rgb_png(&out.join(name), &side_by_side(&tiles))?;
            Ok(())
        };
        cloud(&t.uniform, "uniform.png", false)?;
        cloud(&t.salient, "salient.png", true)?;

        let slab: Vec<usize> = (0..t.queries.len()).filter(|&i| t.queries.points[i][0].abs() < 0.004).collect();
        let pts: Vec<Vec3> = slab.iter().map(|&i| v3(&t.queries.points[i])).collect();
        let cols: Vec<[u8; 3]> = slab.iter().map(|&i| sdf_color(t.queries.sdf[i], 0.02)).collect();
        let side = Camera::orbit(View::Right, bounds, self.size, self.size, Lens::Orthographic, 0.05)?;
        let img = render_points(&pts, &cols, None, &side, &style, 1.5)?;
        save_rgb_png(&out.join("queries_sdf_slab.png"), &img)?;
        println!("pictures: {}/{{surface,uniform,salient,queries_sdf_slab}}.png", out.display());
        Ok(())
    }
}

fn print_counts(t: &Tuple) {
    let hair_u = t.uniform.iter().filter(|r| r[6] > 0.5).count();
    let hair_q = t.queries.class.iter().filter(|&&c| c == 1).count();
    let inside = t.queries.sdf.iter().filter(|&&d| d < 0.0).count();
    let bins_used = {
        let mut seen = std::collections::BTreeSet::new();
        seen.extend(t.queries.bin.iter().copied());
        seen.len()
    };
    println!("tuple:    {} (from {}, frame {})", t.info.name, t.info.source, t.info.frame);
    println!("uniform:  {} points ({} hair, {} bust)", t.uniform.len(), hair_u, t.uniform.len() - hair_u);
    println!("salient:  {} points", t.salient.len());
    println!(
        "queries:  {} ({} hair, {} bust; {} inside the surface; {} orientation bins used)",
        t.queries.len(),
        hair_q,
        t.queries.len() - hair_q,
        inside,
        bins_used
    );
    println!("surface:  {} vertices, {} faces", t.mesh_vertices.len(), t.mesh_faces.len());
    println!("tags:     {}", t.info.tags);
}
