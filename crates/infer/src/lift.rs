//! Differential lifting of 2D hair labels onto the input mesh (SPEC §4 step 2, the paper's
//! appendix "Reprojection of 2D features"): the reprojected orientations `O_proj`, the
//! reprojected hair / not-hair labels `C_proj`, and user strokes from any number of views.
//!
//! # Method
//!
//! 1. `M_input` (already in the bust frame) is rasterised under the camera into a pixel →
//!    face map ([`render_face_map`]). `C_screen` = input hair mask ∩ rendered coverage.
//! 2. For a hair pixel p of `C_screen` (every [`LiftConfig::pixel_stride`]-th row and column)
//!    with a 2D direction ô, the neighbour is the sub-pixel point `q = centre(p) + δ·ô`
//!    (δ = [`LiftConfig::delta_px`], 2 px as in the paper). Its pixel `floor(q)` must be in
//!    `C_screen` too. Both points are lifted onto the mesh, `P` and `P_next`, and the 3D
//!    orientation is `normalise(P_next − P)`. A pair whose depth along the viewing ray jumps
//!    by more than [`LiftConfig::max_depth_jump_mm`] straddles an occlusion boundary (hair in
//!    front of the shoulder, say) and is skipped, as is a point on a face seen more obliquely
//!    than [`LiftConfig::max_incidence_deg`] (80°) from the ray: at the silhouette a 2D
//!    direction no longer determines the 3D one.
//! 3. Every covered pixel (same stride) gives a label point: its visible surface point, hair
//!    when it is in the input hair mask, not hair otherwise. With a body mask (the strand
//!    map's R = 128 pixels) a covered pixel outside the hair mask is labelled not-hair only
//!    where the body mask confirms it; covered pixels that are neither (the mesh's silhouette
//!    disagrees with the image) then give no label.
//!
//! # Surface points: exact hits, not face centroids
//!
//! The paper takes the centroids of the faces under p and `p_next = floor(p + δ·ô)`. Here a
//! point is the intersection of the camera ray through the exact (sub-pixel) image position
//! with the plane of the face the pixel → face map holds under it: for p (a pixel centre) it
//! is [`hairtool_render::FaceMap::hit_point`]; for q it is not quantised to a pixel centre.
//! So the 3D orientation projects back onto ô exactly, on any mesh resolution: centroids
//! quantise the direction to the faces (useless where faces are larger than δ = 2 px), and
//! pixel-centre hits at `floor(p + δ·ô)` still quantise the 2D step to the pixel grid (up to
//! ±14° at δ = 2).
//!
//! # Sign: step along **+ô** for a root → tip tangent
//!
//! An [`OrientationMap`] holds root → tip directions (`hairtool_render::orientation`;
//! HairStep strand maps decoded with the default [`hairtool_render::StrandMapAxes`]).
//! Stepping along +ô therefore gives root → tip 3D tangents, the project's convention. The
//! paper's `ô = −o` refers to HairStep's raw encoded vector, which points tip → root. This is
//! pinned by the oracle tests (tests/lift.rs): strands on a sphere, rendered to a strand map,
//! encoded, decoded and lifted back agree in sign with the strands' own root → tip tangents.
//!
//! # Strokes
//!
//! [`Strokes`] are polylines in pixels (corner-origin, pixel centres at +0.5, the convention
//! of `hairtool_render::camera`), each with its own camera. A stroke is walked at arc-length
//! steps of δ px; each consecutive pair of samples is lifted as above (hit points from that
//! stroke's camera, the depth-jump test, no hair mask: a stroke is hair by definition) and
//! marked `from_stroke`, so callers can weight them as ground truth (paper appendix,
//! "Optional manual labeling"). Stroke points are not added to the labels.

use std::path::{Path, PathBuf};

use glam::{Vec2, Vec3};
use hairtool_geometry::Mesh;
use hairtool_render::camera::CameraFile;
use hairtool_render::{render_face_map, Camera, FaceMap, Mask, OrientationMap, RenderError};
use serde::{Deserialize, Serialize};

/// Settings of the differential lifting.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LiftConfig {
    /// Step δ along the 2D direction, pixels (the paper's 2).
    pub delta_px: f32,
    /// A pair of surface points whose depths along the viewing ray differ by more than this
    /// lies across an occlusion boundary and is skipped (millimetres).
    pub max_depth_jump_mm: f32,
    /// Sample every `pixel_stride`-th pixel in x and y (1 = every pixel), for orientations
    /// and labels.
    pub pixel_stride: u32,
    /// Surface points whose face is seen more obliquely than this (angle between the face
    /// normal and the viewing ray, degrees) give no orientation: near the silhouette a
    /// 2D direction does not determine the 3D one (the depth step of δ px grows as
    /// tan(angle), and mesh facets tilt it).
    pub max_incidence_deg: f32,
}

impl Default for LiftConfig {
    fn default() -> Self {
        Self { delta_px: 2.0, max_depth_jump_mm: 10.0, pixel_stride: 1, max_incidence_deg: 80.0 }
    }
}

impl LiftConfig {
    /// Checks the values (positive, finite).
    pub fn validate(&self) -> Result<(), LiftError> {
        if !(self.delta_px.is_finite() && self.delta_px > 0.0) {
            return Err(LiftError::Config(format!("delta_px = {} must be positive", self.delta_px)));
        }
        if !(self.max_depth_jump_mm.is_finite() && self.max_depth_jump_mm > 0.0) {
            return Err(LiftError::Config(format!("max_depth_jump_mm = {} must be positive", self.max_depth_jump_mm)));
        }
        if self.pixel_stride == 0 {
            return Err(LiftError::Config("pixel_stride must be at least 1".into()));
        }
        if !(self.max_incidence_deg > 0.0 && self.max_incidence_deg <= 90.0) {
            return Err(LiftError::Config(format!(
                "max_incidence_deg = {} must be in (0, 90]",
                self.max_incidence_deg
            )));
        }
        Ok(())
    }
}

/// What happened to the samples of a lifting run (for reports).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LiftCounts {
    /// Pixels of `C_screen` (input hair mask ∩ mesh coverage), before the stride.
    pub screen_hair_pixels: usize,
    /// Hair pixels visited (after the stride).
    pub sampled: usize,
    /// Hair pixels lifted to an orientation.
    pub lifted: usize,
    /// Visited hair pixels without a 2D direction.
    pub no_direction: usize,
    /// The neighbour `p + δ·ô` leaves the image or the mesh.
    pub next_off_mesh: usize,
    /// The neighbour is on the mesh but not hair.
    pub next_not_hair: usize,
    /// The pair straddles an occlusion boundary.
    pub depth_jump: usize,
    /// A point of the pair lies on a face seen too obliquely ([`LiftConfig::max_incidence_deg`]).
    pub grazing: usize,
    /// Degenerate pairs (both points equal, or a face seen edge-on).
    pub degenerate: usize,
    /// Label points marked hair.
    pub label_hair: usize,
    /// Label points marked not hair.
    pub label_not_hair: usize,
    /// Stroke segments (pairs of samples δ apart) visited.
    pub stroke_segments: usize,
    /// Stroke segments lifted.
    pub stroke_lifted: usize,
    /// Stroke segments skipped (off the mesh, depth jump, grazing or degenerate).
    pub stroke_skipped: usize,
}

impl LiftCounts {
    fn add(&mut self, o: &LiftCounts) {
        self.screen_hair_pixels += o.screen_hair_pixels;
        self.sampled += o.sampled;
        self.lifted += o.lifted;
        self.no_direction += o.no_direction;
        self.next_off_mesh += o.next_off_mesh;
        self.next_not_hair += o.next_not_hair;
        self.depth_jump += o.depth_jump;
        self.grazing += o.grazing;
        self.degenerate += o.degenerate;
        self.label_hair += o.label_hair;
        self.label_not_hair += o.label_not_hair;
        self.stroke_segments += o.stroke_segments;
        self.stroke_lifted += o.stroke_lifted;
        self.stroke_skipped += o.stroke_skipped;
    }
}

/// Lifted 3D supervision: `O_proj` (points with root → tip unit orientations) and `C_proj`
/// (points with hair / not-hair labels), in the mesh's frame.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Lifted {
    /// Surface points with an orientation.
    pub hair_points: Vec<Vec3>,
    /// Unit root → tip tangents, one per hair point.
    pub hair_orientations: Vec<Vec3>,
    /// One per hair point: true for points from user strokes (ground truth).
    pub from_stroke: Vec<bool>,
    /// Visible surface points of covered pixels.
    pub label_points: Vec<Vec3>,
    /// One per label point: in the hair mask or not.
    pub label_is_hair: Vec<bool>,
    pub counts: LiftCounts,
}

impl Lifted {
    /// Appends another result (e.g. strokes to the strand-map lifting).
    pub fn append(&mut self, mut other: Lifted) {
        self.hair_points.append(&mut other.hair_points);
        self.hair_orientations.append(&mut other.hair_orientations);
        self.from_stroke.append(&mut other.from_stroke);
        self.label_points.append(&mut other.label_points);
        self.label_is_hair.append(&mut other.label_is_hair);
        self.counts.add(&other.counts);
    }

    fn push_hair(&mut self, point: Vec3, orientation: Vec3, from_stroke: bool) {
        self.hair_points.push(point);
        self.hair_orientations.push(orientation);
        self.from_stroke.push(from_stroke);
    }
}

/// Errors of the lifting. Messages name the file last.
#[derive(Debug, thiserror::Error)]
pub enum LiftError {
    /// A configuration value is out of range.
    #[error("invalid lifting configuration: {0}")]
    Config(String),

    /// A map's size differs from the camera's image size: render / decode the maps at the
    /// camera's resolution (or scale the camera).
    #[error("{what} is {found:?} pixels but the camera's image is {expected:?}")]
    SizeMismatch { what: &'static str, expected: (u32, u32), found: (u32, u32) },

    /// Rasterising the mesh failed (a face names a missing vertex, or an invalid camera).
    #[error("rasterising the mesh")]
    Render(#[from] RenderError),

    /// A strokes file could not be read.
    #[error("reading strokes {path:?}")]
    StrokesIo {
        #[source]
        source: std::io::Error,
        path: PathBuf,
    },

    /// A strokes document does not follow the layout (see [`Strokes`]).
    #[error("invalid strokes: {message} in {path:?}")]
    StrokesFormat { message: String, path: PathBuf },
}

/// Lifts a strand map onto `mesh` seen by `camera` (see the module documentation).
///
/// `orientation` is the decoded strand map (root → tip directions), `hair_mask` the input
/// hair mask (`C_input`), `body_mask` optionally the body pixels; all at the camera's size.
pub fn lift(
    mesh: &Mesh,
    camera: &Camera,
    orientation: &OrientationMap,
    hair_mask: &Mask,
    body_mask: Option<&Mask>,
    config: &LiftConfig,
) -> Result<Lifted, LiftError> {
    config.validate()?;
    let size = (camera.width, camera.height);
    let check = |what: &'static str, found: (u32, u32)| {
        if found == size {
            Ok(())
        } else {
            Err(LiftError::SizeMismatch { what, expected: size, found })
        }
    };
    check("the orientation map", (orientation.width, orientation.height))?;
    check("the hair mask", (hair_mask.width, hair_mask.height))?;
    if let Some(body) = body_mask {
        check("the body mask", (body.width, body.height))?;
    }
    let map = render_face_map(mesh, camera)?;
    let surface = Surface::new(mesh, camera, &map, config);
    let screen_hair = |x: u32, y: u32| hair_mask.get(x, y) && map.face_at(x, y).is_some();

    let mut out = Lifted::default();
    let c = &mut out.counts;
    c.screen_hair_pixels = (0..camera.height)
        .flat_map(|y| (0..camera.width).map(move |x| (x, y)))
        .filter(|&(x, y)| screen_hair(x, y))
        .count();
    let stride = config.pixel_stride as usize;
    for y in (0..camera.height).step_by(stride) {
        for x in (0..camera.width).step_by(stride) {
            let Some(point) = map.hit_point(mesh, x, y) else { continue };
            let is_hair = hair_mask.get(x, y);
            if is_hair || body_mask.is_none_or(|b| b.get(x, y)) {
                out.label_points.push(point);
                out.label_is_hair.push(is_hair);
                if is_hair {
                    out.counts.label_hair += 1;
                } else {
                    out.counts.label_not_hair += 1;
                }
            }
            if !is_hair {
                continue;
            }
            out.counts.sampled += 1;
            let Some(direction) = orientation.direction_at(x, y) else {
                out.counts.no_direction += 1;
                continue;
            };
            let p = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
            let q = p + config.delta_px * direction;
            let next_pixel = pixel_of(camera, q);
            match next_pixel {
                Some((nx, ny)) if screen_hair(nx, ny) => {}
                Some((nx, ny)) if map.face_at(nx, ny).is_some() => {
                    out.counts.next_not_hair += 1;
                    continue;
                }
                _ => {
                    out.counts.next_off_mesh += 1;
                    continue;
                }
            }
            match surface.tangent(p, q) {
                Ok((from, tangent)) => {
                    out.push_hair(from, tangent, false);
                    out.counts.lifted += 1;
                }
                Err(Skip::OffMesh) => out.counts.next_off_mesh += 1,
                Err(Skip::DepthJump) => out.counts.depth_jump += 1,
                Err(Skip::Grazing) => out.counts.grazing += 1,
                Err(Skip::Degenerate) => out.counts.degenerate += 1,
            }
        }
    }
    Ok(out)
}

/// Lifts user strokes onto `mesh`, each from its own camera (see the module documentation).
/// Every point is marked `from_stroke`.
pub fn lift_strokes(mesh: &Mesh, strokes: &Strokes, config: &LiftConfig) -> Result<Lifted, LiftError> {
    config.validate()?;
    // One face map per distinct camera.
    let mut cameras: Vec<(Camera, FaceMap)> = Vec::new();
    let mut out = Lifted::default();
    for stroke in &strokes.strokes {
        let index = match cameras.iter().position(|(c, _)| *c == stroke.camera) {
            Some(i) => i,
            None => {
                cameras.push((stroke.camera, render_face_map(mesh, &stroke.camera)?));
                cameras.len() - 1
            }
        };
        let (camera, map) = &cameras[index];
        let surface = Surface::new(mesh, camera, map, config);
        let samples = resample_polyline(&stroke.points, config.delta_px);
        for pair in samples.windows(2) {
            out.counts.stroke_segments += 1;
            match surface.tangent(pair[0], pair[1]) {
                Ok((from, tangent)) => {
                    out.push_hair(from, tangent, true);
                    out.counts.stroke_lifted += 1;
                }
                Err(_) => out.counts.stroke_skipped += 1,
            }
        }
    }
    Ok(out)
}

/// Why a pair of image points gave no orientation.
enum Skip {
    OffMesh,
    DepthJump,
    Grazing,
    Degenerate,
}

/// The mesh as seen through one camera's pixel → face map.
struct Surface<'a> {
    mesh: &'a Mesh,
    camera: &'a Camera,
    map: &'a FaceMap,
    max_depth_jump_m: f32,
    /// cos(max_incidence_deg).
    min_facing: f32,
}

impl<'a> Surface<'a> {
    fn new(mesh: &'a Mesh, camera: &'a Camera, map: &'a FaceMap, config: &LiftConfig) -> Self {
        Self {
            mesh,
            camera,
            map,
            max_depth_jump_m: config.max_depth_jump_mm * 1e-3,
            min_facing: config.max_incidence_deg.to_radians().cos().max(0.0),
        }
    }

    /// The surface point seen at the image position `pixel` (sub-pixel): the camera ray
    /// through it meets the plane of the face visible in its pixel.
    fn point(&self, pixel: Vec2) -> Result<Vec3, Skip> {
        let (x, y) = pixel_of(self.camera, pixel).ok_or(Skip::OffMesh)?;
        let face = self.map.face_at(x, y).ok_or(Skip::OffMesh)? as usize;
        let [a, b, c] = self.mesh.triangle(face);
        let normal = (b - a).cross(c - a);
        let (origin, dir) = self.camera.ray(pixel);
        let denom = normal.dot(dir);
        let area2 = normal.length();
        if !area2.is_finite() || area2 == 0.0 || denom == 0.0 {
            return Err(Skip::Degenerate);
        }
        // Faces seen (nearly) edge-on: the intersection and the tangent are ill-conditioned.
        if denom.abs() < self.min_facing * area2 {
            return Err(Skip::Grazing);
        }
        let t = normal.dot(a - origin) / denom;
        let point = origin + dir * t;
        if point.is_finite() {
            Ok(point)
        } else {
            Err(Skip::Degenerate)
        }
    }

    /// `(P, normalise(P_next − P))` for the image points `from` → `to`.
    fn tangent(&self, from: Vec2, to: Vec2) -> Result<(Vec3, Vec3), Skip> {
        let p = self.point(from)?;
        let p_next = self.point(to)?;
        let step = p_next - p;
        let (_, ray) = self.camera.ray(from);
        if step.dot(ray).abs() > self.max_depth_jump_m {
            return Err(Skip::DepthJump);
        }
        let tangent = step.normalize_or_zero();
        if tangent == Vec3::ZERO {
            return Err(Skip::Degenerate);
        }
        Ok((p, tangent))
    }
}

/// The pixel containing the image position `p`, if it is inside the image.
fn pixel_of(camera: &Camera, p: Vec2) -> Option<(u32, u32)> {
    camera.contains_pixel(p).then(|| (p.x.floor() as u32, p.y.floor() as u32))
}

/// Points along a polyline at arc-length steps of `step`, from its first point; the last
/// point is added when the remainder is at least a quarter step.
fn resample_polyline(points: &[Vec2], step: f32) -> Vec<Vec2> {
    let mut out = Vec::new();
    let Some(&first) = points.first() else { return out };
    out.push(first);
    let mut carried = 0.0f32; // arc length since the last sample
    for pair in points.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        let length = (b - a).length();
        if length <= 0.0 {
            continue;
        }
        let mut s = step - carried; // distance along this segment to the next sample
        while s <= length {
            out.push(a + (b - a) * (s / length));
            s += step;
        }
        carried = length - (s - step);
    }
    if carried >= 0.25 * step {
        if let Some(&last) = points.last() {
            out.push(last);
        }
    }
    out
}

/// A user stroke: a polyline in pixels of `camera`'s image, drawn root → tip.
#[derive(Debug, Clone, PartialEq)]
pub struct Stroke {
    pub camera: Camera,
    /// Image positions (pixels, corner origin: the centre of pixel (i, j) is (i + 0.5, j + 0.5)).
    pub points: Vec<Vec2>,
}

/// User strokes from any number of views, read from JSON:
///
/// ```json
/// {"strokes": [
///   {"camera": "front.json", "points": [[250.5, 80.0], [252.0, 96.5], [255.0, 120.0]]},
///   {"camera": {"projection": "orthographic", "intrinsics": {…}, "extrinsics": […]},
///    "points": [[100, 100], [110, 140]]}
/// ]}
/// ```
///
/// `camera` is a camera JSON object (`hairtool_render::camera`) or the path of a camera
/// file, relative to the strokes file. Each stroke needs at least two points, all finite.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Strokes {
    pub strokes: Vec<Stroke>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct StrokesDocument {
    strokes: Vec<StrokeDocument>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct StrokeDocument {
    camera: serde_json::Value,
    points: Vec<[f64; 2]>,
}

impl Strokes {
    /// Reads a strokes JSON file; camera paths inside are relative to its folder.
    pub fn load(path: &Path) -> Result<Self, LiftError> {
        let text =
            std::fs::read_to_string(path).map_err(|source| LiftError::StrokesIo { source, path: path.to_owned() })?;
        let base = path.parent().unwrap_or(Path::new(""));
        Self::from_json(&text, base, path)
    }

    /// Parses a strokes document; camera paths are relative to `base_dir`, and `path` names
    /// the document in messages.
    pub fn from_json(text: &str, base_dir: &Path, path: &Path) -> Result<Self, LiftError> {
        let err = |message: String| LiftError::StrokesFormat { message, path: path.to_owned() };
        let doc: StrokesDocument = serde_json::from_str(text).map_err(|e| {
            err(format!("{e} (expected {{\"strokes\": [{{\"camera\": …, \"points\": [[x, y], …]}}, …]}})"))
        })?;
        let mut strokes = Vec::with_capacity(doc.strokes.len());
        for (i, s) in doc.strokes.into_iter().enumerate() {
            let camera = match s.camera {
                serde_json::Value::String(file) => {
                    let camera_path = base_dir.join(&file);
                    Camera::load(&camera_path)
                        .map_err(|e| err(format!("stroke {i}: camera {file:?}: {}", chain(&e))))?
                }
                value @ serde_json::Value::Object(_) => {
                    let file: CameraFile =
                        serde_json::from_value(value).map_err(|e| err(format!("stroke {i}: camera: {e}")))?;
                    Camera::from_file(&file).map_err(|e| err(format!("stroke {i}: camera: {e}")))?
                }
                other => {
                    return Err(err(format!(
                        "stroke {i}: `camera` must be a camera object or a file path, found {other}"
                    )))
                }
            };
            if s.points.len() < 2 {
                return Err(err(format!("stroke {i} has {} point(s); a stroke needs at least 2", s.points.len())));
            }
            let mut points = Vec::with_capacity(s.points.len());
            for (j, [x, y]) in s.points.into_iter().enumerate() {
                let p = Vec2::new(x as f32, y as f32);
                if !p.is_finite() {
                    return Err(err(format!("stroke {i}, point {j} is not finite")));
                }
                points.push(p);
            }
            strokes.push(Stroke { camera, points });
        }
        Ok(Self { strokes })
    }
}

/// An error and its sources, `a: b: c`.
fn chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut source = e.source();
    while let Some(inner) = source {
        s.push_str(": ");
        s.push_str(&inner.to_string());
        source = inner.source();
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resampling_walks_at_the_step() {
        let poly = [Vec2::new(0.0, 0.0), Vec2::new(3.0, 0.0), Vec2::new(3.0, 5.0)];
        let s = resample_polyline(&poly, 2.0);
        // Arc length 8: samples at 0, 2, 4, 6, 8 (the end point lands exactly on a step).
        let expected =
            [Vec2::new(0.0, 0.0), Vec2::new(2.0, 0.0), Vec2::new(3.0, 1.0), Vec2::new(3.0, 3.0), Vec2::new(3.0, 5.0)];
        assert_eq!(s.len(), expected.len(), "{s:?}");
        for (a, b) in s.iter().zip(expected) {
            assert!((*a - b).length() < 1e-5, "{s:?}");
        }
        // A short stroke still gives its two ends.
        let s = resample_polyline(&[Vec2::ZERO, Vec2::new(1.0, 0.0)], 2.0);
        assert_eq!(s, vec![Vec2::ZERO, Vec2::new(1.0, 0.0)]);
    }
}
