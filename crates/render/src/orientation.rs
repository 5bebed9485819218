//! 2D orientation maps and silhouettes of strands under a camera, HairStep's strand-map PNG
//! encoding, and the image-agreement metrics of the paper's Table 2.
//!
//! # Conventions
//!
//! - In memory, a 2D direction is a unit [`Vec2`] in **image axes: x to the right, y down**
//!   (pixel coordinates), pointing the way the strand runs (root → tip). It is the direction
//!   of the projected segment, `normalise(project(to) − project(from))`.
//! - A pixel is **hair** when the nearest thing the camera sees there is a strand segment,
//!   strands drawn as depth-tested capsules `line_width_px` wide (see [`crate::raster`]); a
//!   bust mesh, when given, occludes the segments behind it. A pixel is **body** when the
//!   bust covers it and it is not hair.
//! - **Strand-map PNG** (HairStep): R = hair mask (255) + 0.5·body (128), background 0;
//!   G, B = the two components of the direction mapped by `(c + 1) / 2` to `[0, 255]` on hair
//!   pixels, 0 elsewhere (as HairStep's `img2strand.py` writes them). Which image axis G and
//!   B hold, and their signs, is a [`StrandMapAxes`] parameter.
//! - The default, [`StrandMapAxes::GDownBLeft`] (G = the downward component, B = the
//!   leftward component of the root → tip direction; equivalently G = up, B = right
//!   components of the tip → root direction), is **measured on a real HairStep output**, the
//!   fixture `hairstep_example/strand_map.png` (a profile photo, face to the left, hair
//!   hanging down and sweeping down-right at the back): over its hair, the decoded
//!   `(2g − 1, 2b − 1)` averages `(+0.86, −0.30)`, G is ≈ +0.9 wherever hair hangs, and B is
//!   negative (−0.4 to −0.7) where the back hair runs down-right and positive where the
//!   front hair falls towards the face. So G is the vertical axis, not x as first assumed
//!   ([`StrandMapAxes::GRightBUp`], kept as a variant). The overall sign rests on the hair
//!   flowing root → tip downwards. The `hairstep_fixture` test pins this. With this decoding
//!   the direction already points root → tip, so differential lifting (SPEC §4, paper
//!   appendix) that wants a root → tip 3D tangent steps along **+d**: the paper's `−o`
//!   corresponds to HairStep's raw tip → root vector.
//! - Decoding: R ≥ 192 is hair, 64 ≤ R < 192 is body; `d = 2·(g, b)/255 − 1`, normalised;
//!   hair pixels whose decoded vector is shorter than [`MIN_DECODED_LENGTH`] get no
//!   direction (zero). Reading detects PNG or JPEG from the content (HairStep writes JPEG
//!   data into its `.png` strand maps).
//! - **Metrics**: [`crate::mask::iou`] of the hair masks, and the angular error between two
//!   maps over the pixels that are hair in both and have a direction in both.
//!   [`orientation_error_deg`] compares *directed* 2D orientations (0–180°): this is what
//!   Table 2 (Ori-Err) uses, since HairStep's strand maps are directed.
//!   [`line_orientation_error_deg`] compares them as undirected lines (0–90°), for
//!   orientation maps that carry no growth direction (e.g. Gabor-filter maps).

use std::path::Path;

use glam::Vec2;
use hairtool_geometry::Mesh;
use hairtool_strands::Hairstyle;
use image::RgbImage;

use crate::camera::Camera;
use crate::error::RenderError;
use crate::mask::{check_same_size, Mask};
use crate::raster::{rasterize_segments, render_face_map, LineMap, NO_FACE, NO_SEGMENT};
use crate::strands::HairSegments;

/// Decoded strand-map directions shorter than this (before normalising) count as undefined.
pub const MIN_DECODED_LENGTH: f32 = 0.05;

/// Which image axis the G and B channels of a strand map hold, and with which sign.
/// Names read "G holds the component towards …, B towards …" of the root → tip direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum StrandMapAxes {
    /// G = x to the right, B = y upwards (the first guess; not what HairStep writes).
    GRightBUp,
    GRightBDown,
    GLeftBUp,
    GLeftBDown,
    GUpBRight,
    GUpBLeft,
    GDownBRight,
    /// G = downwards, B = leftwards: HairStep's strand maps, measured on a real output
    /// (see the module documentation). The default.
    #[default]
    GDownBLeft,
}

impl StrandMapAxes {
    /// All eight variants.
    pub const ALL: [StrandMapAxes; 8] = [
        StrandMapAxes::GRightBUp,
        StrandMapAxes::GRightBDown,
        StrandMapAxes::GLeftBUp,
        StrandMapAxes::GLeftBDown,
        StrandMapAxes::GUpBRight,
        StrandMapAxes::GUpBLeft,
        StrandMapAxes::GDownBRight,
        StrandMapAxes::GDownBLeft,
    ];

    /// The image axes (x right, y down) of the G and B components, as unit vectors.
    fn basis(self) -> (Vec2, Vec2) {
        let (right, left, up, down) = (Vec2::X, Vec2::NEG_X, Vec2::NEG_Y, Vec2::Y);
        match self {
            StrandMapAxes::GRightBUp => (right, up),
            StrandMapAxes::GRightBDown => (right, down),
            StrandMapAxes::GLeftBUp => (left, up),
            StrandMapAxes::GLeftBDown => (left, down),
            StrandMapAxes::GUpBRight => (up, right),
            StrandMapAxes::GUpBLeft => (up, left),
            StrandMapAxes::GDownBRight => (down, right),
            StrandMapAxes::GDownBLeft => (down, left),
        }
    }

    /// `(g, b)` components in `[-1, 1]` of an image direction (x right, y down).
    pub fn encode(self, direction: Vec2) -> Vec2 {
        let (g, b) = self.basis();
        Vec2::new(direction.dot(g), direction.dot(b))
    }

    /// The image direction (x right, y down) of `(g, b)` components.
    pub fn decode(self, gb: Vec2) -> Vec2 {
        let (g, b) = self.basis();
        g * gb.x + b * gb.y
    }
}

/// Per-pixel 2D strand directions, hair mask and body mask. See the module's conventions.
#[derive(Debug, Clone, PartialEq)]
pub struct OrientationMap {
    pub width: u32,
    pub height: u32,
    /// Unit direction in image axes (x right, y down), root → tip; zero where the pixel is
    /// not hair or has no defined direction.
    pub direction: Vec<Vec2>,
    pub hair: Mask,
    pub body: Mask,
}

impl OrientationMap {
    /// An empty map (no hair, no body).
    pub fn new(width: u32, height: u32) -> Self {
        Self {
            width,
            height,
            direction: vec![Vec2::ZERO; width as usize * height as usize],
            hair: Mask::new(width, height),
            body: Mask::new(width, height),
        }
    }

    /// The direction at pixel `(x, y)` when it is hair and has one.
    pub fn direction_at(&self, x: u32, y: u32) -> Option<Vec2> {
        if !self.hair.get(x, y) {
            return None;
        }
        Some(self.direction[y as usize * self.width as usize + x as usize]).filter(|d| *d != Vec2::ZERO)
    }

    /// Encodes as a HairStep strand map (see the module's conventions).
    pub fn to_strand_map(&self, axes: StrandMapAxes) -> RgbImage {
        let quantise = |c: f32| ((c.clamp(-1.0, 1.0) + 1.0) * 0.5 * 255.0).round() as u8;
        RgbImage::from_fn(self.width, self.height, |x, y| {
            let i = y as usize * self.width as usize + x as usize;
            if self.hair.pixels[i] {
                let gb = axes.encode(self.direction[i]);
                image::Rgb([255, quantise(gb.x), quantise(gb.y)])
            } else if self.body.pixels[i] {
                image::Rgb([128, 0, 0])
            } else {
                image::Rgb([0, 0, 0])
            }
        })
    }

    /// Decodes a HairStep strand map (see the module's conventions).
    pub fn from_strand_map(image: &RgbImage, axes: StrandMapAxes) -> Self {
        let (width, height) = image.dimensions();
        let mut map = Self::new(width, height);
        for (i, px) in image.pixels().enumerate() {
            let [r, g, b] = px.0;
            if r >= 192 {
                map.hair.pixels[i] = true;
                let gb = Vec2::new(g as f32, b as f32) * (2.0 / 255.0) - 1.0;
                if gb.length() >= MIN_DECODED_LENGTH {
                    map.direction[i] = axes.decode(gb).normalize();
                }
            } else if r >= 64 {
                map.body.pixels[i] = true;
            }
        }
        map
    }

    /// Saves as a strand-map PNG, atomically.
    pub fn save_strand_map(&self, path: &Path, axes: StrandMapAxes) -> Result<(), RenderError> {
        crate::png::save_rgb_png(path, &self.to_strand_map(axes))
    }

    /// Reads a strand map (PNG or JPEG content).
    pub fn load_strand_map(path: &Path, axes: StrandMapAxes) -> Result<Self, RenderError> {
        Ok(Self::from_strand_map(&crate::png::read_image(path)?.to_rgb8(), axes))
    }
}

/// Renders the orientation map of `hair` under `camera`, strands `line_width_px` wide,
/// occluded by `bust` when given.
pub fn render_orientation_map(
    hair: &Hairstyle,
    bust: Option<&Mesh>,
    camera: &Camera,
    line_width_px: f32,
) -> Result<OrientationMap, RenderError> {
    let segments = HairSegments::new(hair);
    let face_map = bust.map(|mesh| render_face_map(mesh, camera)).transpose()?;
    let mut lines = match &face_map {
        Some(f) => LineMap::with_occluder(f),
        None => LineMap::new(camera.width, camera.height),
    };
    rasterize_segments(camera, &segments.segments, line_width_px, &mut lines)?;
    let directions: Vec<Vec2> = segments
        .segments
        .iter()
        .map(|[a, b]| match (camera.project(*a), camera.project(*b)) {
            (Some((pa, _)), Some((pb, _))) => (pb - pa).normalize_or_zero(),
            _ => Vec2::ZERO,
        })
        .collect();
    let mut map = OrientationMap::new(camera.width, camera.height);
    for i in 0..lines.segment.len() {
        let s = lines.segment[i];
        if s != NO_SEGMENT {
            map.hair.pixels[i] = true;
            map.direction[i] = directions[s as usize];
        } else if face_map.as_ref().is_some_and(|f| f.face[i] != NO_FACE) {
            map.body.pixels[i] = true;
        }
    }
    Ok(map)
}

/// How two 2D orientations are compared.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AngleMode {
    /// As directions: the angle between them, 0–180°. Table 2's Ori-Err.
    Directed,
    /// As undirected lines: d and −d are the same, 0–90°.
    Undirected,
}

/// Angular disagreement between two orientation maps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AngularError {
    pub mean_deg: f64,
    pub median_deg: f64,
    /// Number of pixels compared.
    pub pixels: usize,
}

/// Angular error between `a` and `b` over the pixels that are hair in both, have a direction
/// in both, and are set in `mask` when one is given. `None` when no pixel qualifies.
pub fn angular_error(
    a: &OrientationMap,
    b: &OrientationMap,
    mask: Option<&Mask>,
    mode: AngleMode,
) -> Result<Option<AngularError>, RenderError> {
    check_same_size(&a.hair, &b.hair, "second orientation map")?;
    if let Some(m) = mask {
        check_same_size(&a.hair, m, "mask")?;
    }
    let mut errors = Vec::new();
    for i in 0..a.direction.len() {
        if !(a.hair.pixels[i] && b.hair.pixels[i]) || mask.is_some_and(|m| !m.pixels[i]) {
            continue;
        }
        let (da, db) = (a.direction[i], b.direction[i]);
        if da == Vec2::ZERO || db == Vec2::ZERO {
            continue;
        }
        let cos = (da.as_dvec2().normalize().dot(db.as_dvec2().normalize())).clamp(-1.0, 1.0);
        let cos = match mode {
            AngleMode::Directed => cos,
            AngleMode::Undirected => cos.abs(),
        };
        errors.push(cos.acos().to_degrees());
    }
    if errors.is_empty() {
        return Ok(None);
    }
    let n = errors.len();
    let mean_deg = errors.iter().sum::<f64>() / n as f64;
    errors.sort_by(f64::total_cmp);
    let median_deg = if n % 2 == 1 { errors[n / 2] } else { 0.5 * (errors[n / 2 - 1] + errors[n / 2]) };
    Ok(Some(AngularError { mean_deg, median_deg, pixels: n }))
}

/// Directed angular error (0–180°), the paper's Ori-Err; see [`angular_error`].
pub fn orientation_error_deg(
    a: &OrientationMap,
    b: &OrientationMap,
    mask: Option<&Mask>,
) -> Result<Option<AngularError>, RenderError> {
    angular_error(a, b, mask, AngleMode::Directed)
}

/// Undirected (line) angular error (0–90°); see [`angular_error`].
pub fn line_orientation_error_deg(
    a: &OrientationMap,
    b: &OrientationMap,
    mask: Option<&Mask>,
) -> Result<Option<AngularError>, RenderError> {
    angular_error(a, b, mask, AngleMode::Undirected)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{Lens, Projection, View};
    use glam::Vec3;

    fn front_ortho(size: u32) -> Camera {
        // 1 px = 1 mm, image centre at world (0, 1.72).
        Camera::look_at(
            Vec3::new(0.0, 1.72, 1.0),
            Vec3::new(0.0, 1.72, 0.0),
            Vec3::Y,
            size,
            size,
            Projection::Orthographic {
                pixels_per_metre_x: 1000.0,
                pixels_per_metre_y: 1000.0,
                cx: size as f32 / 2.0,
                cy: size as f32 / 2.0,
            },
        )
        .unwrap()
    }

    #[test]
    fn horizontal_strand_gives_direction_right_and_survives_png() {
        let camera = front_ortho(64);
        let hair = Hairstyle::from_strands([vec![
            Vec3::new(-0.0202, 1.7205, 0.05),
            Vec3::new(0.0, 1.7205, 0.05),
            Vec3::new(0.0202, 1.7205, 0.05),
        ]]);
        let map = render_orientation_map(&hair, None, &camera, 1.0).unwrap();
        // From u = 11.8 to 52.2 px on the row of centre v = 31.5: pixels 11..=52.
        assert_eq!(map.hair.count(), 42);
        assert_eq!(map.direction_at(32, 31), Some(Vec2::new(1.0, 0.0)));
        assert_eq!(map.body.count(), 0);

        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("strand_map.png");
        for axes in StrandMapAxes::ALL {
            map.save_strand_map(&path, axes).unwrap();
            let back = OrientationMap::load_strand_map(&path, axes).unwrap();
            assert_eq!(back.hair, map.hair);
            // 8-bit quantisation: 0 encodes as 128, which decodes to 1/255, about 0.2°.
            let d = back.direction_at(32, 31).unwrap();
            assert!(d.angle_to(Vec2::X).to_degrees().abs() < 0.5, "{axes:?}: {d}");
            let err = orientation_error_deg(&map, &back, None).unwrap().unwrap();
            assert!(err.mean_deg < 0.5 && err.pixels == 42, "{err:?}");
        }
        // G = right → 255, B = up → 128 for a rightward strand.
        let img = map.to_strand_map(StrandMapAxes::GRightBUp);
        assert_eq!(img.get_pixel(32, 31).0, [255, 255, 128]);
        assert_eq!(img.get_pixel(0, 0).0, [0, 0, 0]);
        // HairStep (default): G = down → 128, B = left → 0 for a rightward strand.
        assert_eq!(StrandMapAxes::default(), StrandMapAxes::GDownBLeft);
        assert_eq!(map.to_strand_map(StrandMapAxes::default()).get_pixel(32, 31).0, [255, 128, 0]);
        // A strand running upwards in the image (world +y).
        let up = Hairstyle::from_strands([vec![Vec3::new(0.0005, 1.70, 0.0), Vec3::new(0.0005, 1.74, 0.0)]]);
        let map = render_orientation_map(&up, None, &camera, 1.0).unwrap();
        assert!((map.direction_at(32, 32).unwrap() - Vec2::new(0.0, -1.0)).length() < 1e-6);
        assert_eq!(map.to_strand_map(StrandMapAxes::GRightBUp).get_pixel(32, 32).0, [255, 128, 255]);
        assert_eq!(map.to_strand_map(StrandMapAxes::GDownBLeft).get_pixel(32, 32).0, [255, 0, 128]);
    }

    #[test]
    fn strand_behind_bust_is_hidden_and_body_is_marked() {
        let camera = front_ortho(64);
        // An occluder square 20 mm wide at z = 0.1, strands at z = 0 (behind) and z = 0.2 (in front).
        let bust = Mesh::new(
            vec![
                Vec3::new(-0.01, 1.71, 0.1),
                Vec3::new(0.01, 1.71, 0.1),
                Vec3::new(0.01, 1.73, 0.1),
                Vec3::new(-0.01, 1.73, 0.1),
            ],
            vec![[0, 1, 2], [0, 2, 3]],
        );
        let behind = Hairstyle::from_strands([vec![Vec3::new(-0.005, 1.7205, 0.0), Vec3::new(0.005, 1.7205, 0.0)]]);
        let map = render_orientation_map(&behind, Some(&bust), &camera, 1.0).unwrap();
        assert_eq!(map.hair.count(), 0);
        assert_eq!(map.body.count(), 400);
        let front = Hairstyle::from_strands([vec![Vec3::new(-0.0052, 1.7205, 0.2), Vec3::new(0.0052, 1.7205, 0.2)]]);
        let map = render_orientation_map(&front, Some(&bust), &camera, 1.0).unwrap();
        assert_eq!(map.hair.count(), 12); // u 26.8 ..= 37.2
        assert_eq!(map.body.count(), 400 - 12);
        let img = map.to_strand_map(StrandMapAxes::default());
        assert_eq!(img.get_pixel(22, 22).0[0], 128);
        let back = OrientationMap::from_strand_map(&img, StrandMapAxes::default());
        assert_eq!(back.body, map.body);
        assert_eq!(back.hair, map.hair);
    }

    #[test]
    fn directed_and_undirected_errors() {
        let mut a = OrientationMap::new(2, 1);
        a.hair.pixels = vec![true, true];
        a.direction = vec![Vec2::X, Vec2::Y];
        let mut b = a.clone();
        b.direction = vec![Vec2::NEG_X, Vec2::new(1.0, 1.0).normalize()];
        let directed = orientation_error_deg(&a, &b, None).unwrap().unwrap();
        assert!((directed.mean_deg - (180.0 + 45.0) / 2.0).abs() < 1e-9);
        assert!((directed.median_deg - (180.0 + 45.0) / 2.0).abs() < 1e-9);
        let lines = line_orientation_error_deg(&a, &b, None).unwrap().unwrap();
        assert!((lines.mean_deg - 22.5).abs() < 1e-9);
        let only_first = Mask::from_fn(2, 1, |x, _| x == 0);
        let e = orientation_error_deg(&a, &b, Some(&only_first)).unwrap().unwrap();
        assert_eq!(e.pixels, 1);
        assert!((e.mean_deg - 180.0).abs() < 1e-9);
        let none = Mask::new(2, 1);
        assert_eq!(orientation_error_deg(&a, &b, Some(&none)).unwrap(), None);
        assert!(orientation_error_deg(&a, &OrientationMap::new(3, 1), None).is_err());
    }

    #[test]
    fn axes_variants_are_inverse_and_distinct() {
        let d = Vec2::new(0.6, -0.8);
        let mut seen = Vec::new();
        for axes in StrandMapAxes::ALL {
            let gb = axes.encode(d);
            assert!((axes.decode(gb) - d).length() < 1e-6);
            assert!(!seen.iter().any(|s: &Vec2| (*s - gb).length() < 1e-6));
            seen.push(gb);
        }
    }

    #[test]
    fn self_agreement_of_a_rendered_helix_is_perfect() {
        let hair = crate::synthetic::helix_hairstyle(40, 30);
        let bounds = hair.bounds().unwrap();
        let camera = Camera::orbit(View::Front, bounds, 128, 128, Lens::Orthographic, 0.05).unwrap();
        let a = render_orientation_map(&hair, None, &camera, 1.0).unwrap();
        let b = render_orientation_map(&hair, None, &camera, 1.0).unwrap();
        assert!(a.hair.count() > 500);
        assert_eq!(crate::mask::iou(&a.hair, &b.hair).unwrap(), 1.0);
        assert!(orientation_error_deg(&a, &b, None).unwrap().unwrap().mean_deg < 1e-5);
    }
}
