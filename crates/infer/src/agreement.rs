//! Image agreement, the paper's Table 2 (SPEC §5): render strands under the input camera;
//! IoU of the hair silhouette with the input mask, and the directed angular error between the
//! rendered 2D orientation and the input map over the pixels both call hair.

use hairtool_geometry::Mesh;
use hairtool_render::orientation::{line_orientation_error_deg, orientation_error_deg, render_orientation_map};
use hairtool_render::{iou, Camera, Mask, OrientationMap, RenderError};
use hairtool_strands::hairstyle::Hairstyle;
use serde::{Deserialize, Serialize};

/// Table 2's metrics of one view.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
) -> Result<(ImageAgreement, OrientationMap), RenderError> {
    let rendered = render_orientation_map(hair, occluder, camera, line_width_px)?;
    let i = iou(&rendered.hair, input_mask)?;
    let directed = orientation_error_deg(&rendered, input_map, None)?;
    let line = line_orientation_error_deg(&rendered, input_map, None)?;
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

/// 3D orientation agreement of reconstructed strands with ground-truth strands.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StrandAgreement {
    /// Directed angle (0–180°) between each reconstructed segment and the nearest ground-truth
    /// segment within `radius_mm`: mean and median.
    pub mean_deg: Option<f64>,
    pub median_deg: Option<f64>,
    /// Reconstructed segments with a ground-truth segment within the radius.
    pub matched_fraction: f64,
    /// Ground-truth segments with a reconstructed one within the radius (coverage).
    pub covered_fraction: f64,
    pub radius_mm: f32,
    /// The truth's points within the radius of a reconstructed strand (the strand as a
    /// polyline, densified every 1 mm: within 0.5 mm of the exact distance).
    #[serde(default)]
    pub truth_points_near: f64,
    /// The reconstructed strands' points within the radius of a truth strand.
    #[serde(default)]
    pub reconstructed_points_near: f64,
    /// Strand arc lengths, millimetres.
    #[serde(default)]
    pub reconstructed_length_mm: Option<LengthQuantiles>,
    #[serde(default)]
    pub truth_length_mm: Option<LengthQuantiles>,
}

/// Median and 90th percentile of strand lengths.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LengthQuantiles {
    pub median: f64,
    pub p90: f64,
    pub strands: usize,
}

impl LengthQuantiles {
    /// Of `hair`'s strands with at least two points; `None` without any.
    pub fn of(hair: &Hairstyle) -> Option<Self> {
        let mut l: Vec<f64> =
            hair.strands().filter(|s| s.len() >= 2).map(|s| 1000.0 * hairtool_strands::stats::arc_length(s)).collect();
        if l.is_empty() {
            return None;
        }
        l.sort_by(f64::total_cmp);
        let at = |q: f64| l[((q * (l.len() - 1) as f64).round() as usize).min(l.len() - 1)];
        Some(Self { median: at(0.5), p90: at(0.9), strands: l.len() })
    }
}

/// The share of `points` within `radius_m` of `strands` (densified every 1 mm).
pub fn points_near_strands(points: &[glam::Vec3], strands: &Hairstyle, radius_m: f32) -> f64 {
    use rayon::prelude::*;
    if points.is_empty() {
        return 0.0;
    }
    let dense = hairtool_synth::densify::densify(strands, 0.001);
    if dense.positions.is_empty() {
        return 0.0;
    }
    let cloud: Vec<[f32; 3]> = dense.positions.iter().map(|p| p.to_array()).collect();
    let tree = hairtool_synth::labels::PointTree::new(&cloud);
    let r2 = radius_m * radius_m;
    let near = points.par_iter().filter(|p| tree.nearest(p.to_array()).is_some_and(|(_, d2)| d2 <= r2)).count();
    near as f64 / points.len() as f64
}

/// `hairtool compare --json`: the image agreement, and the 3D one when ground truth is given.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Comparison {
    pub image: ImageAgreement,
    pub strands_3d: Option<StrandAgreement>,
}

/// Segment midpoints and unit tangents of a hairstyle.
fn segments(hair: &Hairstyle) -> Vec<(glam::Vec3, glam::Vec3)> {
    hair.strands()
        .flat_map(|s| s.windows(2).map(|w| ((w[0] + w[1]) * 0.5, (w[1] - w[0]).normalize_or_zero())))
        .filter(|(_, t)| *t != glam::Vec3::ZERO)
        .collect()
}

/// Spatial hash of segment midpoints.
struct SegmentGrid {
    cell: f32,
    cells: std::collections::HashMap<[i32; 3], Vec<usize>>,
    segments: Vec<(glam::Vec3, glam::Vec3)>,
}

impl SegmentGrid {
    fn new(segments: Vec<(glam::Vec3, glam::Vec3)>, cell: f32) -> Self {
        let mut cells: std::collections::HashMap<[i32; 3], Vec<usize>> = std::collections::HashMap::new();
        for (i, (p, _)) in segments.iter().enumerate() {
            cells.entry(Self::key(*p, cell)).or_default().push(i);
        }
        Self { cell, cells, segments }
    }

    fn key(p: glam::Vec3, cell: f32) -> [i32; 3] {
        (p / cell).floor().as_ivec3().to_array()
    }

    /// The nearest segment within one cell's reach.
    fn nearest(&self, p: glam::Vec3) -> Option<usize> {
        let k = Self::key(p, self.cell);
        let mut best: Option<(f32, usize)> = None;
        for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let Some(list) = self.cells.get(&[k[0] + dx, k[1] + dy, k[2] + dz]) else { continue };
                    for &i in list {
                        let d = (self.segments[i].0 - p).length_squared();
                        if d <= self.cell * self.cell && best.is_none_or(|(b, _)| d < b) {
                            best = Some((d, i));
                        }
                    }
                }
            }
        }
        best.map(|b| b.1)
    }
}

/// See [`StrandAgreement`]; both hairstyles in the same frame (metres).
pub fn strand_agreement(reconstructed: &Hairstyle, truth: &Hairstyle, radius_mm: f32) -> StrandAgreement {
    let r = radius_mm / 1000.0;
    let rec = segments(reconstructed);
    let gt = SegmentGrid::new(segments(truth), r);
    let mut angles: Vec<f64> = rec
        .iter()
        .filter_map(|(p, t)| {
            gt.nearest(*p).map(|i| (t.dot(gt.segments[i].1) as f64).clamp(-1.0, 1.0).acos().to_degrees())
        })
        .collect();
    let matched_fraction = if rec.is_empty() { 0.0 } else { angles.len() as f64 / rec.len() as f64 };
    let rec_grid = SegmentGrid::new(rec, r);
    let covered = gt.segments.iter().filter(|(p, _)| rec_grid.nearest(*p).is_some()).count();
    let covered_fraction = if gt.segments.is_empty() { 0.0 } else { covered as f64 / gt.segments.len() as f64 };
    angles.sort_by(f64::total_cmp);
    let n = angles.len();
    StrandAgreement {
        mean_deg: (n > 0).then(|| angles.iter().sum::<f64>() / n as f64),
        median_deg: (n > 0).then(|| angles[n / 2]),
        matched_fraction,
        covered_fraction,
        radius_mm,
        truth_points_near: points_near_strands(truth.points(), reconstructed, r),
        reconstructed_points_near: points_near_strands(reconstructed.points(), truth, r),
        reconstructed_length_mm: LengthQuantiles::of(reconstructed),
        truth_length_mm: LengthQuantiles::of(truth),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    #[test]
    fn strand_agreement_of_known_hairstyles() {
        let straight = |dx: f32, flip: bool| {
            let pts: Vec<Vec3> = (0..20).map(|k| Vec3::new(dx, 1.8 - k as f32 * 0.005, 0.0)).collect();
            if flip {
                pts.into_iter().rev().collect()
            } else {
                pts
            }
        };
        let truth = Hairstyle::from_strands([straight(0.0, false)]);
        let same = strand_agreement(&truth, &truth, 5.0);
        assert!(same.mean_deg.unwrap() < 1e-3 && same.matched_fraction == 1.0 && same.covered_fraction == 1.0);
        let flipped = strand_agreement(&Hairstyle::from_strands([straight(0.001, true)]), &truth, 5.0);
        assert!((flipped.mean_deg.unwrap() - 180.0).abs() < 1e-2);
        let far = strand_agreement(&Hairstyle::from_strands([straight(0.5, false)]), &truth, 5.0);
        assert!(far.mean_deg.is_none() && far.matched_fraction == 0.0 && far.covered_fraction == 0.0);
        assert_eq!((same.truth_points_near, same.reconstructed_points_near), (1.0, 1.0));
        assert_eq!((far.truth_points_near, far.reconstructed_points_near), (0.0, 0.0));
        // The root half: all of it lies on the truth; of the truth's 20 points (5 mm apart) the
        // first 10 and the 11th (5 mm past the half's end) are within 6 mm of it.
        let half = Hairstyle::from_strands([straight(0.0, false)[..10].to_vec()]);
        let h = strand_agreement(&half, &truth, 6.0);
        assert_eq!(h.reconstructed_points_near, 1.0);
        assert!((h.truth_points_near - 11.0 / 20.0).abs() < 1e-9, "{}", h.truth_points_near);
        let (lr, lt) = (h.reconstructed_length_mm.unwrap(), h.truth_length_mm.unwrap());
        assert!((lr.median - 45.0).abs() < 1e-3 && (lt.median - 95.0).abs() < 1e-3, "{lr:?} {lt:?}");
    }
}
