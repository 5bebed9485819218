//! Image agreement, the paper's Table 2 (SPEC §5): render strands under the input camera;
//! IoU of the hair silhouette with the input mask, and the directed angular error between the
//! rendered 2D orientation and the input map over the pixels both call hair.

use anyhow::{Context, Result};
use hairtool_geometry::Mesh;
use hairtool_render::orientation::{line_orientation_error_deg, orientation_error_deg, render_orientation_map};
use hairtool_render::{iou, Camera, Mask, OrientationMap};
use hairtool_strands::hairstyle::Hairstyle;
use serde::Serialize;

/// Table 2's metrics of one view.
#[derive(Debug, Clone, Serialize)]
pub struct ImageAgreement {
    pub iou: f64,
    /// Directed (root → tip matters), 0–180°: the paper's Ori-Err.
    pub orientation_error_deg: Option<f64>,
    pub orientation_median_deg: Option<f64>,
    /// Undirected (line) error, 0–90°.
    pub line_orientation_error_deg: Option<f64>,
    /// Pixels where both maps are hair.
    pub pixels_compared: usize,
    pub rendered_hair_pixels: usize,
    pub input_hair_pixels: usize,
}

/// Renders `hair` (occluded by `occluder`, e.g. the bust) under `camera` and compares with
/// the input map and mask. Returns the metrics and the rendered map.
pub fn image_agreement(
    hair: &Hairstyle,
    occluder: Option<&Mesh>,
    camera: &Camera,
    input_map: &OrientationMap,
    input_mask: &Mask,
    line_width_px: f32,
) -> Result<(ImageAgreement, OrientationMap)> {
    let rendered = render_orientation_map(hair, occluder, camera, line_width_px).context("rendering the strands")?;
    let i = iou(&rendered.hair, input_mask).context("comparing silhouettes")?;
    let directed = orientation_error_deg(&rendered, input_map, None).context("comparing orientations")?;
    let line = line_orientation_error_deg(&rendered, input_map, None).context("comparing orientations")?;
    Ok((
        ImageAgreement {
            iou: i,
            orientation_error_deg: directed.map(|e| e.mean_deg),
            orientation_median_deg: directed.map(|e| e.median_deg),
            line_orientation_error_deg: line.map(|e| e.mean_deg),
            pixels_compared: directed.map(|e| e.pixels).unwrap_or(0),
            rendered_hair_pixels: rendered.hair.count(),
            input_hair_pixels: input_mask.count(),
        },
        rendered,
    ))
}
