//! Pinhole and orthographic cameras: projection, unprojection, framing presets and the camera
//! JSON interchange format.
//!
//! # Conventions
//!
//! - **Camera axes** follow OpenCV: x to the right of the image, y down the image, z forward
//!   into the scene. `camera_from_world` maps world points (metres, USC-HairSalon bust frame:
//!   y up, face towards +z) into that frame.
//! - **Pixels**: pixel `(0, 0)` is the *top-left corner* of the top-left pixel; pixel `(i, j)`
//!   covers `[i, i+1) × [j, j+1)` and its centre is `(i + 0.5, j + 0.5)`. A principal point
//!   `(cx, cy) = (width/2, height/2)` is therefore the exact image centre. OpenCV calibrations
//!   put pixel centres on integers: add 0.5 to their `cx`, `cy` when importing them.
//! - **Depth** is the camera-space z of a point (metres for a rigid `camera_from_world`),
//!   for both projections: larger is farther. A perspective camera sees only points with
//!   `z >= PERSPECTIVE_NEAR_M`; an orthographic camera sees every finite point, including
//!   points with negative depth (behind its nominal position).
//! - **Projection**: perspective `u = fx·x/z + cx`, `v = fy·y/z + cy`; orthographic
//!   `u = pixels_per_metre_x·x + cx`, `v = pixels_per_metre_y·y + cy`.
//! - **Views** ([`View`]): azimuth is measured about world +y from +z towards +x, elevation
//!   towards +y. `Front` is the camera on +z looking towards −z at the face; `Left` is the
//!   camera on +x, the subject's left side (the subject faces +z with y up, so its left hand
//!   is at +x); `Right` is on −x; `Back` on −z; `Top` above (+y) with the face at the bottom
//!   of the image.
//!
//! # JSON interchange format
//!
//! Cameras are exchanged as JSON (see [`CameraFile`]); every field is required except the
//! ones belonging to the other projection:
//!
//! ```json
//! {
//!   "projection": "perspective",
//!   "intrinsics": { "width": 512, "height": 512,
//!                   "fx": 1200.0, "fy": 1200.0, "cx": 256.0, "cy": 256.0 },
//!   "extrinsics": [[1, 0, 0, 0], [0, -1, 0, 1.72], [0, 0, -1, 0.6], [0, 0, 0, 1]]
//! }
//! ```
//!
//! `"projection": "orthographic"` takes `pixels_per_metre_x`, `pixels_per_metre_y`, `cx`,
//! `cy`, `width`, `height` as intrinsics. `extrinsics` is the 4×4 world → camera matrix in
//! the axes above, row-major: a list of 4 rows of 4 numbers, or a flat list of 16 numbers.
//! Its last row must be `0 0 0 1`.

use std::fmt;
use std::path::Path;
use std::str::FromStr;

use glam::{Affine3A, Mat3, Mat4, Vec2, Vec3};
use serde::{Deserialize, Serialize};

use crate::error::RenderError;

/// The nearest camera-space depth (metres) a perspective camera projects. Geometry closer to
/// the eye is clipped away by the rasterisers.
pub const PERSPECTIVE_NEAR_M: f32 = 1e-3;

/// How camera-space points map to pixels. See the module's conventions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Projection {
    /// Pinhole camera: focal lengths and principal point in pixels.
    Perspective { fx: f32, fy: f32, cx: f32, cy: f32 },
    /// Parallel projection: scale in pixels per metre of camera space, and the pixel that the
    /// camera's optical axis (x = y = 0) goes through.
    Orthographic { pixels_per_metre_x: f32, pixels_per_metre_y: f32, cx: f32, cy: f32 },
}

impl Projection {
    /// The principal point `(cx, cy)` in pixels.
    pub fn principal_point(&self) -> Vec2 {
        match *self {
            Projection::Perspective { cx, cy, .. } | Projection::Orthographic { cx, cy, .. } => Vec2::new(cx, cy),
        }
    }

    /// True for [`Projection::Perspective`].
    pub fn is_perspective(&self) -> bool {
        matches!(self, Projection::Perspective { .. })
    }

    /// The same projection for an image `factor` times larger in both directions (pixel
    /// coordinates multiply by `factor`, which the corner-origin convention makes exact).
    pub fn scaled(&self, factor: f32) -> Self {
        match *self {
            Projection::Perspective { fx, fy, cx, cy } => {
                Projection::Perspective { fx: fx * factor, fy: fy * factor, cx: cx * factor, cy: cy * factor }
            }
            Projection::Orthographic { pixels_per_metre_x, pixels_per_metre_y, cx, cy } => Projection::Orthographic {
                pixels_per_metre_x: pixels_per_metre_x * factor,
                pixels_per_metre_y: pixels_per_metre_y * factor,
                cx: cx * factor,
                cy: cy * factor,
            },
        }
    }
}

/// A camera: image size, projection and pose. See the module's conventions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    pub projection: Projection,
    /// World → camera (OpenCV axes). Usually rigid; any invertible affine map is accepted.
    pub camera_from_world: Affine3A,
}

/// The lens used by the framing presets [`Camera::orbit`] and [`Camera::orbit_all`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Lens {
    /// Parallel projection with square pixels.
    Orthographic,
    /// Pinhole with the given vertical field of view in degrees and square pixels.
    Perspective { fov_y_deg: f32 },
}

/// A viewing direction around the subject. See the module's conventions for the axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum View {
    /// Camera on +z looking towards −z (at the face).
    Front,
    /// Camera on −z looking towards +z (at the back of the head).
    Back,
    /// Camera on +x, the subject's left side.
    Left,
    /// Camera on −x, the subject's right side.
    Right,
    /// Camera above (+y) looking down, face at the bottom of the image.
    Top,
    /// Any direction: azimuth about +y from +z towards +x, elevation towards +y, in degrees.
    Orbit { azimuth_deg: f32, elevation_deg: f32 },
}

impl View {
    /// The views of a default gallery: front, side (the subject's right, face pointing to the
    /// right of the image) and back.
    pub const GALLERY: [View; 3] = [View::Front, View::Right, View::Back];

    /// `(azimuth_deg, elevation_deg)` of the camera position.
    pub fn azimuth_elevation_deg(self) -> (f32, f32) {
        match self {
            View::Front => (0.0, 0.0),
            View::Back => (180.0, 0.0),
            View::Left => (90.0, 0.0),
            View::Right => (-90.0, 0.0),
            View::Top => (0.0, 90.0),
            View::Orbit { azimuth_deg, elevation_deg } => (azimuth_deg, elevation_deg),
        }
    }

    /// Unit vector from the subject towards the camera, and the image-up direction (world).
    fn direction_and_up(self) -> (Vec3, Vec3) {
        let (az, el) = self.azimuth_elevation_deg();
        let (az, el) = (az.to_radians(), el.to_radians());
        let dir = Vec3::new(az.sin() * el.cos(), el.sin(), az.cos() * el.cos());
        // The direction of increasing elevation: never parallel to `dir`.
        let up = Vec3::new(-az.sin() * el.sin(), el.cos(), -az.cos() * el.sin());
        (dir, up)
    }
}

impl fmt::Display for View {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            View::Front => f.write_str("front"),
            View::Back => f.write_str("back"),
            View::Left => f.write_str("left"),
            View::Right => f.write_str("right"),
            View::Top => f.write_str("top"),
            View::Orbit { azimuth_deg, elevation_deg } => write!(f, "{azimuth_deg}:{elevation_deg}"),
        }
    }
}

impl FromStr for View {
    type Err = RenderError;

    /// Parses `front`, `back`, `left`, `right`, `side` (= `right`), `top`, or
    /// `AZIMUTH:ELEVATION` in degrees (for example `45:10`).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let lower = s.trim().to_ascii_lowercase();
        Ok(match lower.as_str() {
            "front" => View::Front,
            "back" => View::Back,
            "left" => View::Left,
            "right" | "side" => View::Right,
            "top" => View::Top,
            other => {
                let parsed = other
                    .split_once(':')
                    .and_then(|(a, e)| Some((a.trim().parse::<f32>().ok()?, e.trim().parse::<f32>().ok()?)));
                match parsed {
                    Some((azimuth_deg, elevation_deg)) if azimuth_deg.is_finite() && elevation_deg.is_finite() => {
                        View::Orbit { azimuth_deg, elevation_deg }
                    }
                    _ => {
                        return Err(RenderError::InvalidRequest(format!(
                            "unknown view {s:?}: expected front, back, left, right, side, top or \
                             AZIMUTH:ELEVATION in degrees (e.g. 45:10)"
                        )))
                    }
                }
            }
        })
    }
}

impl Camera {
    /// A validated camera.
    pub fn new(
        width: u32,
        height: u32,
        projection: Projection,
        camera_from_world: Affine3A,
    ) -> Result<Self, RenderError> {
        let camera = Self { width, height, projection, camera_from_world };
        camera.validate()?;
        Ok(camera)
    }

    /// Checks the image size, projection parameters and extrinsics.
    pub fn validate(&self) -> Result<(), RenderError> {
        let bad = |m: String| Err(RenderError::InvalidCamera(m));
        if self.width == 0 || self.height == 0 {
            return bad(format!("image size {}×{} has a zero side", self.width, self.height));
        }
        let (a, b, cx, cy, names) = match self.projection {
            Projection::Perspective { fx, fy, cx, cy } => (fx, fy, cx, cy, ("fx", "fy")),
            Projection::Orthographic { pixels_per_metre_x, pixels_per_metre_y, cx, cy } => {
                (pixels_per_metre_x, pixels_per_metre_y, cx, cy, ("pixels_per_metre_x", "pixels_per_metre_y"))
            }
        };
        for (value, name) in [(a, names.0), (b, names.1)] {
            if !(value.is_finite() && value > 0.0) {
                return bad(format!(
                    "{name} = {value} must be positive and finite (image y points down; flip the \
                     extrinsics rather than the scale)"
                ));
            }
        }
        if !(cx.is_finite() && cy.is_finite()) {
            return bad(format!("principal point ({cx}, {cy}) is not finite"));
        }
        let m = self.camera_from_world;
        if !m.is_finite() {
            return bad("extrinsics contain a non-finite value".into());
        }
        let det = m.matrix3.determinant();
        if det.abs() < 1e-12 {
            return bad(format!("extrinsics are singular (determinant {det})"));
        }
        Ok(())
    }

    /// World → camera-space point (OpenCV axes).
    pub fn to_camera(&self, point_in_world: Vec3) -> Vec3 {
        self.camera_from_world.transform_point3(point_in_world)
    }

    /// Camera → world.
    pub fn world_from_camera(&self) -> Affine3A {
        self.camera_from_world.inverse()
    }

    /// Projects a camera-space point: `(pixel, depth)`, or `None` when the point is not
    /// finite or (perspective) nearer than [`PERSPECTIVE_NEAR_M`]. Points outside the image
    /// still get their (outside) pixel coordinates.
    pub fn project_camera_point(&self, point_in_camera: Vec3) -> Option<(Vec2, f32)> {
        if !point_in_camera.is_finite() {
            return None;
        }
        let p = point_in_camera;
        let pixel = match self.projection {
            Projection::Perspective { fx, fy, cx, cy } => {
                if p.z < PERSPECTIVE_NEAR_M {
                    return None;
                }
                Vec2::new(fx * p.x / p.z + cx, fy * p.y / p.z + cy)
            }
            Projection::Orthographic { pixels_per_metre_x, pixels_per_metre_y, cx, cy } => {
                Vec2::new(pixels_per_metre_x * p.x + cx, pixels_per_metre_y * p.y + cy)
            }
        };
        Some((pixel, p.z))
    }

    /// Projects a world point: `(pixel, depth)`; see [`Camera::project_camera_point`].
    pub fn project(&self, point_in_world: Vec3) -> Option<(Vec2, f32)> {
        self.project_camera_point(self.to_camera(point_in_world))
    }

    /// The camera-space point at `pixel` and camera-space `depth` (inverse of the projection).
    pub fn unproject_camera_point(&self, pixel: Vec2, depth: f32) -> Vec3 {
        match self.projection {
            Projection::Perspective { fx, fy, cx, cy } => {
                Vec3::new((pixel.x - cx) / fx * depth, (pixel.y - cy) / fy * depth, depth)
            }
            Projection::Orthographic { pixels_per_metre_x, pixels_per_metre_y, cx, cy } => {
                Vec3::new((pixel.x - cx) / pixels_per_metre_x, (pixel.y - cy) / pixels_per_metre_y, depth)
            }
        }
    }

    /// The world point at `pixel` and camera-space `depth`: `project(unproject(p, d)) == (p, d)`.
    pub fn unproject(&self, pixel: Vec2, depth: f32) -> Vec3 {
        self.world_from_camera().transform_point3(self.unproject_camera_point(pixel, depth))
    }

    /// The world-space ray through `pixel`: `(origin, unit direction)`. Perspective rays start
    /// at the eye, orthographic ones on the camera's z = 0 plane.
    pub fn ray(&self, pixel: Vec2) -> (Vec3, Vec3) {
        let world_from_camera = self.world_from_camera();
        let (origin, dir) = match self.projection {
            Projection::Perspective { .. } => (Vec3::ZERO, self.unproject_camera_point(pixel, 1.0)),
            Projection::Orthographic { .. } => (self.unproject_camera_point(pixel, 0.0), Vec3::Z),
        };
        (world_from_camera.transform_point3(origin), world_from_camera.transform_vector3(dir).normalize_or_zero())
    }

    /// The world direction of the camera's optical axis (+z), unit length.
    pub fn forward(&self) -> Vec3 {
        self.world_from_camera().transform_vector3(Vec3::Z).normalize_or_zero()
    }

    /// Unit vector from `point_in_world` towards the viewer (the headlight direction).
    pub fn towards_viewer(&self, point_in_world: Vec3) -> Vec3 {
        match self.projection {
            Projection::Perspective { .. } => {
                let eye = self.world_from_camera().transform_point3(Vec3::ZERO);
                (eye - point_in_world).normalize_or_zero()
            }
            Projection::Orthographic { .. } => -self.forward(),
        }
    }

    /// True when `pixel` lies inside the image.
    pub fn contains_pixel(&self, pixel: Vec2) -> bool {
        pixel.x >= 0.0 && pixel.y >= 0.0 && pixel.x < self.width as f32 && pixel.y < self.height as f32
    }

    /// The same view rendered `factor` times larger in both directions (for supersampling).
    pub fn scaled(&self, factor: u32) -> Self {
        Self {
            width: self.width * factor,
            height: self.height * factor,
            projection: self.projection.scaled(factor as f32),
            camera_from_world: self.camera_from_world,
        }
    }

    /// A camera at `eye` looking at `target`, with `up` pointing up in the image (it need not
    /// be orthogonal to the viewing direction, only not parallel to it).
    pub fn look_at(
        eye: Vec3,
        target: Vec3,
        up: Vec3,
        width: u32,
        height: u32,
        projection: Projection,
    ) -> Result<Self, RenderError> {
        let camera_from_world = camera_from_world_look_at(eye, target, up)?;
        Self::new(width, height, projection, camera_from_world)
    }

    /// A camera looking at the box `bounds = (min, max)` from `view`, framing it with `margin`
    /// (a fraction of the image size left free on every side, e.g. 0.05).
    ///
    /// Orthographic framing fits the box's projection tightly (principal point shifted to
    /// centre it); perspective framing looks at the box centre from the nearest distance at
    /// which all eight corners fit.
    pub fn orbit(
        view: View,
        bounds: (Vec3, Vec3),
        width: u32,
        height: u32,
        lens: Lens,
        margin: f32,
    ) -> Result<Self, RenderError> {
        let mut cameras = Self::orbit_all(&[view], bounds, width, height, lens, margin)?;
        cameras.pop().ok_or_else(|| RenderError::InvalidRequest("no view".into()))
    }

    /// Cameras for several views of the same box that share one image scale (the largest
    /// scale at which the box fits every view), so the views of a gallery compare directly.
    pub fn orbit_all(
        views: &[View],
        bounds: (Vec3, Vec3),
        width: u32,
        height: u32,
        lens: Lens,
        margin: f32,
    ) -> Result<Vec<Self>, RenderError> {
        let (lo, hi) = bounds;
        if !(lo.is_finite() && hi.is_finite()) || lo.cmpgt(hi).any() {
            return Err(RenderError::InvalidRequest(format!("cannot frame the bounds {lo} .. {hi}")));
        }
        if !(0.0..0.5).contains(&margin) {
            return Err(RenderError::InvalidRequest(format!("margin {margin} must be in [0, 0.5)")));
        }
        if width == 0 || height == 0 {
            return Err(RenderError::InvalidCamera(format!("image size {width}×{height} has a zero side")));
        }
        let centre = (lo + hi) * 0.5;
        let radius = ((hi - lo) * 0.5).length().max(1e-6);
        let (w, h) = (width as f32, height as f32);
        let usable = 1.0 - 2.0 * margin;
        match lens {
            Lens::Perspective { fov_y_deg } => {
                if !(fov_y_deg > 0.0 && fov_y_deg < 179.0) {
                    return Err(RenderError::InvalidRequest(format!("field of view {fov_y_deg}° must be in (0, 179)")));
                }
                let f = 0.5 * h / (fov_y_deg.to_radians() * 0.5).tan();
                // Tangents of the usable half-angles; the eye looks at the box centre.
                let tan_x = 0.5 * w / f * usable;
                let tan_y = 0.5 * h / f * usable;
                let corners = box_corners(lo, hi);
                let mut distance = 0.0f32;
                let mut rotations = Vec::with_capacity(views.len());
                for view in views {
                    let (dir, up) = view.direction_and_up();
                    // Camera rotation only: corners relative to the centre in camera axes.
                    let camera_from_world = camera_from_world_look_at(centre + dir, centre, up)?;
                    for c in &corners {
                        let q = camera_from_world.transform_vector3(*c - centre);
                        // Need |q.x| ≤ tan_x·(d + q.z), |q.y| ≤ tan_y·(d + q.z), d + q.z > 0.
                        let need = (q.x.abs() / tan_x).max(q.y.abs() / tan_y) - q.z;
                        distance = distance.max(need).max(PERSPECTIVE_NEAR_M - q.z + radius * 1e-3);
                    }
                    rotations.push(dir);
                }
                let projection = Projection::Perspective { fx: f, fy: f, cx: 0.5 * w, cy: 0.5 * h };
                views
                    .iter()
                    .zip(rotations)
                    .map(|(view, dir)| {
                        let (_, up) = view.direction_and_up();
                        Self::look_at(centre + dir * distance, centre, up, width, height, projection)
                    })
                    .collect()
            }
            Lens::Orthographic => {
                let corners = box_corners(lo, hi);
                // Per view: camera pose, and the box's projected extent (min, max) in camera xy.
                let mut posed = Vec::with_capacity(views.len());
                let mut scale = f32::INFINITY;
                for view in views {
                    let (dir, up) = view.direction_and_up();
                    let camera_from_world = camera_from_world_look_at(centre + dir * 2.0 * radius, centre, up)?;
                    let (mut min, mut max) = (Vec2::splat(f32::INFINITY), Vec2::splat(f32::NEG_INFINITY));
                    for c in &corners {
                        let p = camera_from_world.transform_point3(*c).truncate();
                        min = min.min(p);
                        max = max.max(p);
                    }
                    let extent = (max - min).max(Vec2::splat(1e-6));
                    scale = scale.min((w * usable / extent.x).min(h * usable / extent.y));
                    posed.push((camera_from_world, (min + max) * 0.5));
                }
                posed
                    .into_iter()
                    .map(|(camera_from_world, mid)| {
                        let projection = Projection::Orthographic {
                            pixels_per_metre_x: scale,
                            pixels_per_metre_y: scale,
                            cx: 0.5 * w - scale * mid.x,
                            cy: 0.5 * h - scale * mid.y,
                        };
                        Self::new(width, height, projection, camera_from_world)
                    })
                    .collect()
            }
        }
    }

    /// The orthographic camera of a PIFu-style calibration as HairStep's `param.npy` stores it
    /// (`R` 3×3, `center`, `scale`, `ortho_ratio`), for a square image of `image_size` pixels.
    ///
    /// PIFu maps a world point p to `q = R·(p − center)`, then to "pixels" by
    /// `diag(scale/ortho_ratio, −scale/ortho_ratio)` (PIFu's camera y points up, its z towards
    /// the viewer), then to `uv ∈ [−1, 1]` by `1/(calib_size/2)`, and `uv` spans the image.
    /// In this crate's axes that is `camera_from_world = diag(1, −1, −1)·[R | −R·center]`,
    /// `pixels_per_metre = scale/ortho_ratio · image_size/calib_size`, principal point at the
    /// image centre.
    ///
    /// `calib_size` is PIFu's `loadSize` used when the calibration was made. HairStep's
    /// `load_calib` and its landmark fitting (`lib/util/opt_lmk.py`) both use 1024 while its
    /// images are 512², so for HairStep pass `calib_size = 1024, image_size = 512` (a scale of
    /// half `scale/ortho_ratio` pixels per metre). HairStep's landmark projection also puts
    /// pixel centres on integers and subtracts one (`uv·256 + 255`); that sub-pixel offset is
    /// not reproduced here.
    pub fn from_pifu_orthographic(
        r: Mat3,
        center: Vec3,
        scale: f32,
        ortho_ratio: f32,
        calib_size: u32,
        image_size: u32,
    ) -> Result<Self, RenderError> {
        if calib_size == 0 || !(ortho_ratio.is_finite() && ortho_ratio > 0.0) {
            return Err(RenderError::InvalidCamera(format!(
                "PIFu calibration needs calib_size > 0 and ortho_ratio > 0 (got {calib_size}, {ortho_ratio})"
            )));
        }
        let flip = Mat3::from_diagonal(Vec3::new(1.0, -1.0, -1.0));
        let linear = flip * r;
        let camera_from_world = Affine3A::from_mat3_translation(linear, -(linear * center));
        let ppm = scale / ortho_ratio * image_size as f32 / calib_size as f32;
        let c = 0.5 * image_size as f32;
        let projection = Projection::Orthographic { pixels_per_metre_x: ppm, pixels_per_metre_y: ppm, cx: c, cy: c };
        Self::new(image_size, image_size, projection, camera_from_world)
    }

    /// The interchange layout of this camera.
    pub fn to_file(&self) -> CameraFile {
        let (kind, fx, fy, ppx, ppy, cx, cy) = match self.projection {
            Projection::Perspective { fx, fy, cx, cy } => {
                (ProjectionKind::Perspective, Some(fx as f64), Some(fy as f64), None, None, cx, cy)
            }
            Projection::Orthographic { pixels_per_metre_x, pixels_per_metre_y, cx, cy } => (
                ProjectionKind::Orthographic,
                None,
                None,
                Some(pixels_per_metre_x as f64),
                Some(pixels_per_metre_y as f64),
                cx,
                cy,
            ),
        };
        let m = Mat4::from(self.camera_from_world).transpose().to_cols_array_2d(); // rows
        let extrinsics = serde_json::Value::Array(
            m.iter()
                .map(|row| serde_json::Value::Array(row.iter().map(|&v| serde_json::Value::from(v as f64)).collect()))
                .collect(),
        );
        CameraFile {
            projection: Some(kind),
            intrinsics: Some(IntrinsicsFile {
                width: Some(self.width),
                height: Some(self.height),
                fx,
                fy,
                cx: Some(cx as f64),
                cy: Some(cy as f64),
                pixels_per_metre_x: ppx,
                pixels_per_metre_y: ppy,
            }),
            extrinsics: Some(extrinsics),
        }
    }

    /// The camera described by an interchange document, validated.
    pub fn from_file(file: &CameraFile) -> Result<Self, RenderError> {
        let missing = |what: &str| RenderError::CameraJson { message: format!("`{what}` is missing") };
        let kind = file.projection.ok_or_else(|| missing("projection"))?;
        let intr = file.intrinsics.as_ref().ok_or_else(|| missing("intrinsics"))?;
        let width = intr.width.ok_or_else(|| missing("intrinsics.width"))?;
        let height = intr.height.ok_or_else(|| missing("intrinsics.height"))?;
        let cx = intr.cx.ok_or_else(|| missing("intrinsics.cx"))? as f32;
        let cy = intr.cy.ok_or_else(|| missing("intrinsics.cy"))? as f32;
        let projection = match kind {
            ProjectionKind::Perspective => {
                if intr.pixels_per_metre_x.is_some() || intr.pixels_per_metre_y.is_some() {
                    return Err(RenderError::CameraJson {
                        message: "a perspective camera takes `fx`, `fy`, not `pixels_per_metre_*`".into(),
                    });
                }
                Projection::Perspective {
                    fx: intr.fx.ok_or_else(|| missing("intrinsics.fx (focal length in pixels)"))? as f32,
                    fy: intr.fy.ok_or_else(|| missing("intrinsics.fy (focal length in pixels)"))? as f32,
                    cx,
                    cy,
                }
            }
            ProjectionKind::Orthographic => {
                if intr.fx.is_some() || intr.fy.is_some() {
                    return Err(RenderError::CameraJson {
                        message: "an orthographic camera takes `pixels_per_metre_x`, `pixels_per_metre_y`, \
                                  not `fx`, `fy`"
                            .into(),
                    });
                }
                Projection::Orthographic {
                    pixels_per_metre_x: intr
                        .pixels_per_metre_x
                        .ok_or_else(|| missing("intrinsics.pixels_per_metre_x"))?
                        as f32,
                    pixels_per_metre_y: intr
                        .pixels_per_metre_y
                        .ok_or_else(|| missing("intrinsics.pixels_per_metre_y"))?
                        as f32,
                    cx,
                    cy,
                }
            }
        };
        let rows = parse_extrinsics(file.extrinsics.as_ref().ok_or_else(|| missing("extrinsics"))?)?;
        for (j, &v) in rows[3].iter().enumerate() {
            let expected = if j == 3 { 1.0 } else { 0.0 };
            if (v - expected).abs() > 1e-6 {
                return Err(RenderError::CameraJson {
                    message: format!("the last row of `extrinsics` must be [0, 0, 0, 1], found {:?}", rows[3]),
                });
            }
        }
        let m = Mat4::from_cols_array_2d(&rows.map(|r| r.map(|v| v as f32))).transpose();
        let camera_from_world = Affine3A::from_mat4(m);
        Self::new(width, height, projection, camera_from_world)
    }

    /// Serialises to the JSON interchange format (pretty-printed).
    pub fn to_json(&self) -> String {
        // Serialising plain numbers and strings cannot fail.
        serde_json::to_string_pretty(&self.to_file()).unwrap_or_default()
    }

    /// Parses the JSON interchange format.
    pub fn from_json(text: &str) -> Result<Self, RenderError> {
        let file: CameraFile =
            serde_json::from_str(text).map_err(|e| RenderError::CameraJson { message: e.to_string() })?;
        Self::from_file(&file)
    }

    /// Reads a camera JSON file.
    pub fn load(path: &Path) -> Result<Self, RenderError> {
        let text = std::fs::read_to_string(path).map_err(|source| RenderError::Io {
            action: "reading camera",
            source,
            path: path.to_owned(),
        })?;
        Self::from_json(&text).map_err(|e| RenderError::CameraFile { source: Box::new(e), path: path.to_owned() })
    }

    /// Writes a camera JSON file atomically.
    pub fn save(&self, path: &Path) -> Result<(), RenderError> {
        let mut text = self.to_json();
        text.push('\n');
        crate::png::write_atomic(path, text.as_bytes()).map_err(|source| RenderError::Io {
            action: "writing camera to",
            source,
            path: path.to_owned(),
        })
    }
}

/// The eight corners of the box `lo ..= hi`.
fn box_corners(lo: Vec3, hi: Vec3) -> [Vec3; 8] {
    std::array::from_fn(|i| {
        Vec3::new(
            if i & 1 == 0 { lo.x } else { hi.x },
            if i & 2 == 0 { lo.y } else { hi.y },
            if i & 4 == 0 { lo.z } else { hi.z },
        )
    })
}

/// World → camera for a camera at `eye` looking at `target` (OpenCV axes).
fn camera_from_world_look_at(eye: Vec3, target: Vec3, up: Vec3) -> Result<Affine3A, RenderError> {
    let forward = (target - eye).normalize_or_zero();
    let right = forward.cross(up).normalize_or_zero();
    if forward == Vec3::ZERO || right == Vec3::ZERO || !eye.is_finite() {
        return Err(RenderError::InvalidCamera(format!(
            "cannot look from {eye} at {target} with up {up}: the eye equals the target or up is parallel \
             to the viewing direction"
        )));
    }
    let down = forward.cross(right);
    let world_from_camera = Affine3A::from_mat3_translation(Mat3::from_cols(right, down, forward), eye);
    Ok(world_from_camera.inverse())
}

fn parse_extrinsics(value: &serde_json::Value) -> Result<[[f64; 4]; 4], RenderError> {
    let err = |m: String| RenderError::CameraJson { message: m };
    let shape_msg = "`extrinsics` must be 4 rows of 4 numbers (or 16 numbers), row-major world → camera";
    let items = value.as_array().ok_or_else(|| err(shape_msg.into()))?;
    let numbers: Vec<f64> = if items.len() == 4 && items.iter().all(|r| r.is_array()) {
        let mut out = Vec::with_capacity(16);
        for row in items {
            let row = row.as_array().ok_or_else(|| err(shape_msg.into()))?;
            if row.len() != 4 {
                return Err(err(shape_msg.into()));
            }
            for v in row {
                out.push(v.as_f64().ok_or_else(|| err(format!("{shape_msg}; found {v}")))?);
            }
        }
        out
    } else if items.len() == 16 {
        items
            .iter()
            .map(|v| v.as_f64().ok_or_else(|| err(format!("{shape_msg}; found {v}"))))
            .collect::<Result<_, _>>()?
    } else {
        return Err(err(shape_msg.into()));
    };
    let mut rows = [[0.0; 4]; 4];
    for (i, v) in numbers.into_iter().enumerate() {
        rows[i / 4][i % 4] = v;
    }
    Ok(rows)
}

/// `"perspective"` or `"orthographic"` in a camera file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ProjectionKind {
    Perspective,
    Orthographic,
}

/// The camera JSON document, field for field (see the module documentation). Fields are
/// optional here only so that a missing one is reported by name by [`Camera::from_file`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraFile {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub projection: Option<ProjectionKind>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub intrinsics: Option<IntrinsicsFile>,
    /// 4×4 world → camera, row-major: `[[..4], ×4]` or 16 numbers.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub extrinsics: Option<serde_json::Value>,
}

/// The `intrinsics` object of a camera file: image size, principal point (pixels, corner
/// origin), and either focal lengths (perspective) or scales (orthographic).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntrinsicsFile {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub width: Option<u32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub height: Option<u32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fx: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fy: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cx: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cy: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pixels_per_metre_x: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pixels_per_metre_y: Option<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn perspective() -> Camera {
        Camera::look_at(
            Vec3::new(0.3, 1.8, 0.6),
            Vec3::new(0.0, 1.72, 0.0),
            Vec3::Y,
            640,
            480,
            Projection::Perspective { fx: 800.0, fy: 810.0, cx: 321.5, cy: 238.0 },
        )
        .unwrap()
    }

    fn orthographic() -> Camera {
        Camera::look_at(
            Vec3::new(0.0, 1.72, 1.0),
            Vec3::new(0.0, 1.72, 0.0),
            Vec3::Y,
            512,
            256,
            Projection::Orthographic { pixels_per_metre_x: 1000.0, pixels_per_metre_y: 1000.0, cx: 256.0, cy: 128.0 },
        )
        .unwrap()
    }

    #[test]
    fn project_unproject_round_trip_both_projections() {
        for camera in [perspective(), orthographic()] {
            for i in 0..50 {
                let t = i as f32 * 0.37;
                let p = Vec3::new(0.1 * t.sin(), 1.72 + 0.1 * (1.3 * t).cos(), 0.12 * (0.7 * t).sin());
                let (pixel, depth) = camera.project(p).unwrap();
                let back = camera.unproject(pixel, depth);
                assert!((back - p).length() < 1e-5, "{p} -> {pixel} {depth} -> {back}");
                let (pixel2, depth2) = camera.project(back).unwrap();
                assert!((pixel2 - pixel).length() < 1e-3 && (depth2 - depth).abs() < 1e-5);
                // The ray through the pixel passes through the point.
                let (o, d) = camera.ray(pixel);
                let along = (p - o).dot(d);
                assert!((o + d * along - p).length() < 1e-5);
            }
        }
    }

    #[test]
    fn known_point_lands_at_expected_pixel() {
        // Front orthographic camera: world +x is image right, world +y is image up.
        let camera = orthographic();
        let (pixel, depth) = camera.project(Vec3::new(0.0, 1.72, 0.0)).unwrap();
        assert!((pixel - Vec2::new(256.0, 128.0)).length() < 1e-3);
        assert!((depth - 1.0).abs() < 1e-6);
        let (pixel, depth) = camera.project(Vec3::new(0.01, 1.73, 0.2)).unwrap();
        assert!((pixel - Vec2::new(266.0, 118.0)).length() < 1e-3, "{pixel}");
        assert!((depth - 0.8).abs() < 1e-6);

        // Perspective camera at the origin looking down +z with identity extrinsics.
        let camera = Camera::new(
            100,
            80,
            Projection::Perspective { fx: 100.0, fy: 100.0, cx: 50.0, cy: 40.0 },
            Affine3A::IDENTITY,
        )
        .unwrap();
        let (pixel, depth) = camera.project(Vec3::new(0.1, -0.2, 2.0)).unwrap();
        assert!((pixel - Vec2::new(55.0, 30.0)).length() < 1e-4);
        assert_eq!(depth, 2.0);
        assert!(camera.project(Vec3::new(0.0, 0.0, -1.0)).is_none());
    }

    #[test]
    fn orbit_views_point_where_documented() {
        let bounds = (Vec3::new(-0.12, 1.55, -0.12), Vec3::new(0.12, 1.89, 0.14));
        let centre = (bounds.0 + bounds.1) * 0.5;
        for lens in [Lens::Orthographic, Lens::Perspective { fov_y_deg: 30.0 }] {
            let front = Camera::orbit(View::Front, bounds, 256, 256, lens, 0.05).unwrap();
            assert!((front.forward() - Vec3::NEG_Z).length() < 1e-5);
            let back = Camera::orbit(View::Back, bounds, 256, 256, lens, 0.05).unwrap();
            assert!((back.forward() - Vec3::Z).length() < 1e-5);
            let left = Camera::orbit(View::Left, bounds, 256, 256, lens, 0.05).unwrap();
            assert!((left.forward() - Vec3::NEG_X).length() < 1e-5);
            let right = Camera::orbit(View::Right, bounds, 256, 256, lens, 0.05).unwrap();
            assert!((right.forward() - Vec3::X).length() < 1e-5);
            let top = Camera::orbit(View::Top, bounds, 256, 256, lens, 0.05).unwrap();
            assert!((top.forward() - Vec3::NEG_Y).length() < 1e-5);
            // Face (+z) at the bottom of the top view.
            let above_face = top.project(centre + Vec3::Z * 0.1).unwrap().0;
            let above_back = top.project(centre - Vec3::Z * 0.1).unwrap().0;
            assert!(above_face.y > above_back.y);
            // Front view: +x to the image right, +y up.
            let a = front.project(centre).unwrap().0;
            let b = front.project(centre + Vec3::new(0.05, 0.05, 0.0)).unwrap().0;
            assert!(b.x > a.x && b.y < a.y);
            // Every corner of the box lands inside the image, within the margin.
            for cam in [front, back, left, right, top] {
                for i in 0..8 {
                    let c = Vec3::new(
                        if i & 1 == 0 { bounds.0.x } else { bounds.1.x },
                        if i & 2 == 0 { bounds.0.y } else { bounds.1.y },
                        if i & 4 == 0 { bounds.0.z } else { bounds.1.z },
                    );
                    let (p, d) = cam.project(c).unwrap();
                    assert!(d > 0.0);
                    assert!(p.x >= 256.0 * 0.05 - 1e-2 && p.x <= 256.0 * 0.95 + 1e-2, "{p}");
                    assert!(p.y >= 256.0 * 0.05 - 1e-2 && p.y <= 256.0 * 0.95 + 1e-2, "{p}");
                }
            }
        }
        // Orthographic framing is tight: the box's height fills the usable height in front view.
        let front = Camera::orbit(View::Front, bounds, 256, 256, Lens::Orthographic, 0.05).unwrap();
        let top = front.project(Vec3::new(0.0, bounds.1.y, 0.0)).unwrap().0;
        let bottom = front.project(Vec3::new(0.0, bounds.0.y, 0.0)).unwrap().0;
        assert!(((bottom.y - top.y) - 256.0 * 0.9).abs() < 1e-2);
    }

    #[test]
    fn orbit_all_shares_one_scale() {
        let bounds = (Vec3::new(-0.2, 1.5, -0.05), Vec3::new(0.2, 1.9, 0.05));
        let cams = Camera::orbit_all(&View::GALLERY, bounds, 200, 300, Lens::Orthographic, 0.0).unwrap();
        let scales: Vec<f32> = cams
            .iter()
            .map(|c| match c.projection {
                Projection::Orthographic { pixels_per_metre_x, .. } => pixels_per_metre_x,
                Projection::Perspective { .. } => unreachable!(),
            })
            .collect();
        assert!(scales.iter().all(|s| *s == scales[0]));
        assert!((scales[0] - 200.0 / 0.4).abs() < 1e-2);
    }

    #[test]
    fn view_parses_names_and_angles() {
        assert_eq!("front".parse::<View>().unwrap(), View::Front);
        assert_eq!("Side".parse::<View>().unwrap(), View::Right);
        assert_eq!("45:-10".parse::<View>().unwrap(), View::Orbit { azimuth_deg: 45.0, elevation_deg: -10.0 });
        assert!("sideways".parse::<View>().is_err());
        for v in [
            View::Front,
            View::Back,
            View::Left,
            View::Right,
            View::Top,
            View::Orbit { azimuth_deg: 30.0, elevation_deg: 5.5 },
        ] {
            assert_eq!(v.to_string().parse::<View>().unwrap(), v);
        }
    }

    #[test]
    fn json_round_trip_is_exact() {
        for camera in [perspective(), orthographic()] {
            let text = camera.to_json();
            let back = Camera::from_json(&text).unwrap();
            assert_eq!(back, camera, "{text}");
        }
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("cam.json");
        perspective().save(&path).unwrap();
        assert_eq!(Camera::load(&path).unwrap(), perspective());
    }

    #[test]
    fn json_accepts_flat_extrinsics() {
        let text = r#"{"projection": "perspective",
            "intrinsics": {"width": 10, "height": 20, "fx": 5, "fy": 6, "cx": 5, "cy": 10},
            "extrinsics": [1,0,0,0.5, 0,1,0,0, 0,0,1,2, 0,0,0,1]}"#;
        let cam = Camera::from_json(text).unwrap();
        assert_eq!(cam.to_camera(Vec3::ZERO), Vec3::new(0.5, 0.0, 2.0));
        assert_eq!((cam.width, cam.height), (10, 20));
    }

    #[test]
    fn json_missing_or_misspelt_fields_are_named() {
        let cases = [
            (
                r#"{"projection": "perspective", "intrinsics": {"width": 10, "height": 20, "fy": 6, "cx": 5, "cy": 10}, "extrinsics": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]}"#,
                "intrinsics.fx",
            ),
            (
                r#"{"projection": "orthographic", "intrinsics": {"width": 10, "height": 20, "pixels_per_metre_x": 6, "cx": 5, "cy": 10}, "extrinsics": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]}"#,
                "pixels_per_metre_y",
            ),
            (
                r#"{"projection": "perspective", "intrinsics": {"width": 10, "height": 20, "fx": 5, "fy": 6, "cx": 5, "cy": 10}}"#,
                "extrinsics",
            ),
            (
                r#"{"projection": "perspective", "intrinsics": {"width": 10, "height": 20, "fX": 5, "fy": 6, "cx": 5, "cy": 10}, "extrinsics": []}"#,
                "fX",
            ),
            (
                r#"{"projection": "perspective", "intrinsics": {"width": 10, "height": 20, "fx": 5, "fy": 6, "cx": 5, "cy": 10}, "extrinsics": [[1,0,0]]}"#,
                "4 rows of 4",
            ),
            (
                r#"{"projection": "perspective", "intrinsics": {"width": 10, "height": 20, "fx": 5, "fy": 6, "cx": 5, "cy": 10}, "extrinsics": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,1,1]}"#,
                "last row",
            ),
            (r#"{"projection": "fisheye"}"#, "fisheye"),
            (
                r#"{"projection": "perspective", "intrinsics": {"width": 0, "height": 20, "fx": 5, "fy": 6, "cx": 5, "cy": 10}, "extrinsics": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]}"#,
                "zero side",
            ),
        ];
        for (text, needle) in cases {
            let err = Camera::from_json(text).unwrap_err().to_string();
            assert!(err.contains(needle), "{err:?} should mention {needle:?}");
        }
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.json");
        std::fs::write(&path, cases[0].0).unwrap();
        let err = Camera::load(&path).unwrap_err();
        let chain = format!("{err}: {}", std::error::Error::source(&err).unwrap());
        assert!(chain.contains("bad.json") && chain.contains("intrinsics.fx"), "{chain}");
    }

    #[test]
    fn pifu_calibration_matches_its_formula() {
        let r = Mat3::from_cols_array(&[0.9, 0.1, -0.2, -0.1, 0.95, 0.05, 0.2, -0.03, 0.97]).transpose();
        let center = Vec3::new(0.01, 1.7, 0.02);
        let (scale, ortho_ratio) = (180.0, 0.4);
        for (calib_size, size) in [(512, 512), (1024, 512)] {
            let cam = Camera::from_pifu_orthographic(r, center, scale, ortho_ratio, calib_size, size).unwrap();
            let p = Vec3::new(0.05, 1.75, 0.1);
            let q = r * (p - center);
            // PIFu: uv = q.xy · (scale/ortho_ratio, −scale/ortho_ratio) / (calib_size/2), and
            // uv ∈ [−1, 1] spans the image left → right and top → bottom.
            let uv = Vec2::new(q.x, -q.y) * (scale / ortho_ratio) / (calib_size as f32 / 2.0);
            let expected = (uv + 1.0) * 0.5 * size as f32;
            let (pixel, depth) = cam.project(p).unwrap();
            assert!((pixel - expected).length() < 1e-3, "{pixel} vs {expected}");
            // PIFu's z points towards the viewer; depth grows away from it.
            let (_, farther) = cam.project(p - r.transpose() * Vec3::Z * 0.01).unwrap();
            assert!(farther > depth);
        }
    }
}
