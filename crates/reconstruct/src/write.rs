//! The files of a reconstruction, written from a [`Reconstruction`]:
//!
//! | file | what |
//! |---|---|
//! | `strands.data`, `.hair`, `.ply`, `.usda` | the output strands (bust frame, metres, root → tip) |
//! | `strands.abc` | the same as an Alembic groom (centimetres, y up), with `write_alembic` |
//! | `strands_before_refinement.data` | the first pass's strands (when refined) |
//! | `field.h5` | the corrected field: `/points`, `/orientation`, `/hair` at the Ω nodes |
//! | `preview_input_view.png` | the strands over the bust from the input camera |
//! | `preview_views.png` | front, left, back, right |
//! | `maps.png` | the input strand map beside the one rendered from the strands, and the masks |
//! | `report.json` | the [`InferReport`], last: a folder with a `report.json` is complete |
//!
//! Every file is written whole or not at all (atomic renames), so a killed run leaves no
//! half-written output under its final name.

use std::path::Path;
use std::time::Instant;

use hairtool_dataset::{write_field, FieldFile};
use hairtool_geometry::Mesh;
use hairtool_render::orientation::StrandMapAxes;
use hairtool_render::png::{save_rgb_png, side_by_side};
use hairtool_render::scene::{render_gallery, render_view, Gallery, RenderStyle};
use hairtool_render::View;
use hairtool_strands::{write_strands, WriteOptions};

use crate::error::{ReconstructError, Result};
use crate::inputs::Labels;
use crate::reconstructor::Reconstruction;
use crate::report::{InferReport, StageTime};

/// What [`write_outputs`] needs besides the reconstruction.
pub struct OutputOptions<'a> {
    /// The labels the reconstruction was made from (the input view and `maps.png`).
    pub labels: &'a Labels,
    /// The template bust (drawn in the previews).
    pub bust: &'a Mesh,
    /// Side of the preview tiles, pixels.
    pub preview_px: u32,
}

/// Writes every file of the table above into `out` (created if missing) and returns the
/// report as written: its `outputs` list the files, its stages end with `outputs`.
pub fn write_outputs(out: &Path, rec: &Reconstruction, opts: &OutputOptions<'_>) -> Result<InferReport> {
    let started = Instant::now();
    std::fs::create_dir_all(out).map_err(|e| ReconstructError::write(out, format!("creating the folder: {e}")))?;
    let mut written = Vec::new();
    let alembic = rec.report.config.write_alembic.then_some("abc");
    for ext in ["data", "hair", "ply", "usda"].into_iter().chain(alembic) {
        let name = format!("strands.{ext}");
        let path = out.join(&name);
        write_strands(&path, &rec.strands, &WriteOptions::default()).map_err(|e| ReconstructError::write(&path, e))?;
        written.push(name);
    }
    if let Some(b) = &rec.before_refinement {
        let name = "strands_before_refinement.data".to_string();
        let path = out.join(&name);
        write_strands(&path, b, &WriteOptions::default()).map_err(|e| ReconstructError::write(&path, e))?;
        written.push(name);
    }
    let f = &rec.field;
    let file = FieldFile {
        points: (0..f.len()).map(|i| f.position(i).to_array()).collect(),
        orientation: f.orientation.iter().map(|o| o.to_array()).collect(),
        hair: f.hair.iter().map(|&h| u8::from(h)).collect(),
        attributes: serde_json::json!({
            "grid_origin_m": f.grid.origin.to_array(),
            "cell_mm": f.grid.cell_m * 1000.0,
            "dims": f.grid.dims,
            "frame": "usc",
            "hairtool_version": env!("CARGO_PKG_VERSION"),
        }),
    };
    let path = out.join("field.h5");
    write_field(&path, &file, 4).map_err(|e| ReconstructError::write(&path, e))?;
    written.push("field.h5".into());

    // The input view lives in the input's frame.
    let to_input = rec.transform.inverse();
    let camera = &opts.labels.camera;
    let hair_in = to_input.apply_hairstyle(&rec.strands);
    let bust_in = to_input.apply_mesh(opts.bust);
    let style = RenderStyle::default();
    let render = |cause| ReconstructError::Render { what: "rendering the previews", cause };
    let view = render_view(Some(&hair_in), Some(&bust_in), camera, &style).map_err(render)?;
    let path = out.join("preview_input_view.png");
    save_rgb_png(&path, &view).map_err(|e| ReconstructError::write(&path, e))?;
    written.push("preview_input_view.png".into());
    let gallery = Gallery {
        views: vec![View::Front, View::Left, View::Back, View::Right],
        tile_width: opts.preview_px,
        tile_height: opts.preview_px,
        ..Gallery::default()
    };
    let views = render_gallery(Some(&rec.strands), Some(opts.bust), &gallery, &style).map_err(render)?;
    let path = out.join("preview_views.png");
    save_rgb_png(&path, &views).map_err(|e| ReconstructError::write(&path, e))?;
    written.push("preview_views.png".into());

    let axes = StrandMapAxes::default();
    let maps = side_by_side(&[
        opts.labels.map.to_strand_map(axes),
        rec.rendered_map.to_strand_map(axes),
        image::DynamicImage::ImageLuma8(opts.labels.mask.to_image()).to_rgb8(),
        image::DynamicImage::ImageLuma8(rec.rendered_map.hair.to_image()).to_rgb8(),
    ]);
    let path = out.join("maps.png");
    save_rgb_png(&path, &maps).map_err(|e| ReconstructError::write(&path, e))?;
    written.push("maps.png".into());

    let mut report = rec.report.clone();
    report.outputs = written;
    let seconds = started.elapsed().as_secs_f64();
    report.stages.push(StageTime { stage: "outputs".into(), seconds });
    report.total_seconds += seconds;
    let path = out.join("report.json");
    let text = serde_json::to_string_pretty(&report).map_err(|e| ReconstructError::write(&path, e))?;
    hairtool_strands::atomic::write_atomic(&path, text.as_bytes()).map_err(|e| ReconstructError::write(&path, e))?;
    Ok(report)
}
