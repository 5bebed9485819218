//! What `hairtool infer` leaves in `--out`:
//!
//! | file | what |
//! |---|---|
//! | `strands.data`, `.hair`, `.ply`, `.usda` | the final strands (bust frame, metres, root → tip) |
//! | `strands_before_refinement.data` | the first pass's strands (when refined) |
//! | `field.h5` | the corrected field: `/points`, `/orientation`, `/hair` at the Ω nodes |
//! | `preview_input_view.png` | the strands over the bust from the input camera |
//! | `preview_views.png` | front, left, back, right |
//! | `maps.png` | the input strand map beside the one rendered from the strands, and the masks |
//! | `report.json` | every stage's time, the losses, the fit, Table 2's metrics |

use std::path::Path;

use anyhow::{Context, Result};
use glam::Affine3A;
use hairtool_dataset::{write_field, FieldFile};
use hairtool_geometry::Mesh;
use hairtool_infer::fit::Similarity;
use hairtool_infer::Field;
use hairtool_render::orientation::StrandMapAxes;
use hairtool_render::png::save_rgb_png;
use hairtool_render::scene::{render_gallery, render_view, Gallery, RenderStyle};
use hairtool_render::View;
use hairtool_strands::frames::apply_transform;
use hairtool_strands::hairstyle::Hairstyle;
use hairtool_strands::{write_strands, WriteOptions};
use image::RgbImage;

use super::metrics::{image_agreement, ImageAgreement};
use super::{InferConfig, Labels};

/// Everything [`write_all`] writes from.
pub struct OutputRequest<'a> {
    pub out: &'a Path,
    pub strands: &'a Hairstyle,
    pub before: Option<&'a Hairstyle>,
    pub field: &'a Field,
    pub bust: &'a Mesh,
    pub labels: &'a Labels,
    /// Bust frame → the input's frame (where the camera lives).
    pub to_input: &'a Similarity,
    pub config: &'a InferConfig,
}

/// `hair` moved by `t`.
pub fn transform_hairstyle(hair: &Hairstyle, t: &Similarity) -> Hairstyle {
    let mut moved = hair.clone();
    apply_transform(&mut moved, &Affine3A::from_mat4(t.to_mat4()));
    moved
}

/// `mesh` moved by `t`.
pub fn transform_mesh(mesh: &Mesh, t: &Similarity) -> Mesh {
    Mesh::new(mesh.vertices.iter().map(|&p| t.apply(p)).collect(), mesh.faces.clone())
}

/// Images side by side (top-aligned, white background).
pub fn side_by_side(images: &[RgbImage]) -> RgbImage {
    let w = images.iter().map(|i| i.width()).sum::<u32>().max(1);
    let h = images.iter().map(|i| i.height()).max().unwrap_or(1).max(1);
    let mut out = RgbImage::from_pixel(w, h, image::Rgb([255, 255, 255]));
    let mut x = 0i64;
    for i in images {
        image::imageops::replace(&mut out, i, x, 0);
        x += i.width() as i64;
    }
    out
}

/// Writes the strands in every format, the field, the previews; returns Table 2 of the final
/// strands, of the strands before refinement, and the files written.
pub fn write_all(r: &OutputRequest<'_>) -> Result<(ImageAgreement, Option<ImageAgreement>, Vec<String>)> {
    let mut written = Vec::new();
    let mut put = |name: &str| written.push(name.to_string());
    for ext in ["data", "hair", "ply", "usda"] {
        let path = r.out.join(format!("strands.{ext}"));
        write_strands(&path, r.strands, &WriteOptions::default())
            .with_context(|| format!("writing {}", path.display()))?;
        put(&format!("strands.{ext}"));
    }
    if let Some(b) = r.before {
        let path = r.out.join("strands_before_refinement.data");
        write_strands(&path, b, &WriteOptions::default()).with_context(|| format!("writing {}", path.display()))?;
        put("strands_before_refinement.data");
    }
    let f = r.field;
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
    let path = r.out.join("field.h5");
    write_field(&path, &file, 4).with_context(|| format!("writing {}", path.display()))?;
    put("field.h5");

    // The input view lives in the input's frame.
    let camera = &r.labels.camera;
    let hair_in = transform_hairstyle(r.strands, r.to_input);
    let bust_in = transform_mesh(r.bust, r.to_input);
    let style = RenderStyle::default();
    let view = render_view(Some(&hair_in), Some(&bust_in), camera, &style).context("rendering the input view")?;
    let path = r.out.join("preview_input_view.png");
    save_rgb_png(&path, &view).with_context(|| format!("writing {}", path.display()))?;
    put("preview_input_view.png");
    let gallery = Gallery {
        views: vec![View::Front, View::Left, View::Back, View::Right],
        tile_width: r.config.preview_px,
        tile_height: r.config.preview_px,
        ..Gallery::default()
    };
    let views = render_gallery(Some(r.strands), Some(r.bust), &gallery, &style).context("rendering the previews")?;
    let path = r.out.join("preview_views.png");
    save_rgb_png(&path, &views).with_context(|| format!("writing {}", path.display()))?;
    put("preview_views.png");

    let (agreement, rendered) =
        image_agreement(&hair_in, Some(&bust_in), camera, &r.labels.map, &r.labels.mask, r.config.metric_line_px)?;
    let axes = StrandMapAxes::default();
    let maps = side_by_side(&[
        r.labels.map.to_strand_map(axes),
        rendered.to_strand_map(axes),
        image::DynamicImage::ImageLuma8(r.labels.mask.to_image()).to_rgb8(),
        image::DynamicImage::ImageLuma8(rendered.hair.to_image()).to_rgb8(),
    ]);
    let path = r.out.join("maps.png");
    save_rgb_png(&path, &maps).with_context(|| format!("writing {}", path.display()))?;
    put("maps.png");
    let before = match r.before {
        Some(b) => {
            let b_in = transform_hairstyle(b, r.to_input);
            Some(
                image_agreement(&b_in, Some(&bust_in), camera, &r.labels.map, &r.labels.mask, r.config.metric_line_px)?
                    .0,
            )
        }
        None => None,
    };
    Ok((agreement, before, written))
}
