//! Preview pictures: strands over a shaded bust, from one camera or as a gallery of views.
//!
//! # Conventions
//!
//! - The bust is lit by a headlight (light at the eye): `ambient + (1 − ambient)·|n·l|`,
//!   two-sided, with normals interpolated from vertex normals ([`RenderStyle::smooth_bust`])
//!   or per face.
//! - Strands are depth-tested capsules `line_width_px` wide (in output pixels), occluded by
//!   the bust and by each other.
//! - [`ColorMode::Orientation`] maps the unit world tangent t (root → tip) to
//!   `RGB = (t + 1) / 2`, the normal-map encoding: it keeps the growth direction (hair
//!   hanging down, t ≈ −y, is purple-magenta; strands running towards the viewer in a front
//!   view are bluish, towards +x reddish). [`ColorMode::Depth`] ramps camera depth over the
//!   hairstyle's own depth range in this view, near = yellow to far = dark purple
//!   (viridis, reversed). [`ColorMode::Flat`] shades one colour with the Kajiya–Kay diffuse
//!   term `sqrt(1 − (t·l)²)` under the headlight.
//! - With `supersample = k > 1` the picture is rendered k× larger and box-filtered down.

use glam::Vec3;
use hairtool_geometry::Mesh;
use hairtool_strands::Hairstyle;
use image::{Rgb, RgbImage};

use crate::camera::{Camera, Lens, View};
use crate::error::RenderError;
use crate::raster::{rasterize_segments, render_face_map, LineMap, NO_FACE, NO_SEGMENT};
use crate::strands::HairSegments;

/// How strands are coloured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ColorMode {
    /// World tangent t as `RGB = (t + 1) / 2`.
    Orientation,
    /// Camera depth over the hairstyle's depth range: near yellow, far dark purple.
    Depth,
    /// One colour, shaded by the Kajiya–Kay diffuse term.
    Flat([u8; 3]),
}

/// Appearance of a preview picture.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderStyle {
    /// Background colour (default white).
    pub background: [u8; 3],
    pub color_mode: ColorMode,
    /// Strand width in output pixels.
    pub line_width_px: f32,
    /// Albedo of the bust (default a neutral light grey-beige).
    pub bust_color: [u8; 3],
    /// Ambient light fraction in [0, 1] for the bust and flat-shaded hair.
    pub ambient: f32,
    /// Interpolate vertex normals across faces (smooth shading) instead of face normals.
    pub smooth_bust: bool,
    /// Supersampling factor per axis (1 = none).
    pub supersample: u32,
}

impl Default for RenderStyle {
    fn default() -> Self {
        Self {
            background: [255, 255, 255],
            color_mode: ColorMode::Orientation,
            line_width_px: 1.0,
            bust_color: [200, 192, 184],
            ambient: 0.25,
            smooth_bust: true,
            supersample: 2,
        }
    }
}

/// Renders `hair` over `bust` (either may be absent) under `camera`.
pub fn render_view(
    hair: Option<&Hairstyle>,
    bust: Option<&Mesh>,
    camera: &Camera,
    style: &RenderStyle,
) -> Result<RgbImage, RenderError> {
    camera.validate()?;
    let k = style.supersample.max(1);
    if !(0.0..=1.0).contains(&style.ambient) {
        return Err(RenderError::InvalidRequest(format!("ambient {} must be in [0, 1]", style.ambient)));
    }
    if camera.width.checked_mul(k).zip(camera.height.checked_mul(k)).is_none_or(|(w, h)| w as u64 * h as u64 > 1 << 30)
    {
        return Err(RenderError::InvalidRequest(format!(
            "{}×{} pixels supersampled {k}× is too large",
            camera.width, camera.height
        )));
    }
    let big = camera.scaled(k);
    let big_image = render_exact(hair, bust, &big, style, style.line_width_px * k as f32)?;
    Ok(if k == 1 { big_image } else { downsample(&big_image, k) })
}

fn render_exact(
    hair: Option<&Hairstyle>,
    bust: Option<&Mesh>,
    camera: &Camera,
    style: &RenderStyle,
    line_width_px: f32,
) -> Result<RgbImage, RenderError> {
    let (w, h) = (camera.width, camera.height);
    let face_map = bust.map(|m| render_face_map(m, camera)).transpose()?;
    let segments = hair.map(HairSegments::new).unwrap_or_default();
    let mut lines = match &face_map {
        Some(f) => LineMap::with_occluder(f),
        None => LineMap::new(w, h),
    };
    if !segments.is_empty() {
        rasterize_segments(camera, &segments.segments, line_width_px, &mut lines)?;
    }

    let vertex_normals = match (bust, style.smooth_bust) {
        (Some(m), true) => Some(m.vertex_normals()),
        _ => None,
    };
    let depth_range = match (style.color_mode, hair) {
        (ColorMode::Depth, Some(hair)) => depth_range(hair, camera),
        _ => None,
    };
    let ambient = style.ambient;
    let forward = camera.forward();

    let mut image = RgbImage::from_pixel(w, h, Rgb(style.background));
    for (i, px) in image.pixels_mut().enumerate() {
        let (x, y) = ((i % w as usize) as u32, (i / w as usize) as u32);
        let s = lines.segment[i];
        if s != NO_SEGMENT {
            let t = segments.tangents[s as usize];
            *px = Rgb(match style.color_mode {
                ColorMode::Orientation => (t + 1.0) * 0.5,
                ColorMode::Depth => {
                    let (near, far) = depth_range.unwrap_or((0.0, 1.0));
                    viridis_reversed((lines.depth[i] - near) / (far - near).max(1e-9))
                }
                ColorMode::Flat(color) => {
                    let l = -forward; // headlight; per-pixel eye direction matters little for lines
                    let diffuse = (1.0 - t.dot(l).powi(2)).max(0.0).sqrt();
                    rgb_f32(color) * (ambient + (1.0 - ambient) * diffuse)
                }
            }
            .to_array()
            .map(to_u8));
            continue;
        }
        let Some(face_map) = &face_map else { continue };
        let f = face_map.face[i];
        if f == NO_FACE {
            continue;
        }
        let Some(mesh) = bust else { continue };
        let corners = mesh.faces[f as usize];
        let bary = face_map.barycentric[i];
        let normal = vertex_normals
            .as_ref()
            .map(|n| (0..3).map(|k| bary[k] * n[corners[k] as usize]).sum::<Vec3>().normalize_or_zero())
            .filter(|n| *n != Vec3::ZERO)
            .unwrap_or_else(|| mesh.face_normal_scaled(f as usize).normalize_or_zero());
        let hit = face_map.hit_point(mesh, x, y).unwrap_or(Vec3::ZERO);
        let l = camera.towards_viewer(hit);
        let shade = ambient + (1.0 - ambient) * normal.dot(l).abs();
        *px = Rgb((rgb_f32(style.bust_color) * shade).to_array().map(to_u8));
    }
    Ok(image)
}

/// Camera-depth range `(near, far)` of the finite points of `hair` in front of the camera.
fn depth_range(hair: &Hairstyle, camera: &Camera) -> Option<(f32, f32)> {
    let mut range: Option<(f32, f32)> = None;
    for p in hair.points() {
        if let Some((_, z)) = camera.project(*p) {
            range = Some(range.map_or((z, z), |(a, b)| (a.min(z), b.max(z))));
        }
    }
    range
}

fn rgb_f32(c: [u8; 3]) -> Vec3 {
    Vec3::new(c[0] as f32, c[1] as f32, c[2] as f32) / 255.0
}

fn to_u8(v: f32) -> u8 {
    (v.clamp(0.0, 1.0) * 255.0).round() as u8
}

/// Viridis reversed: 0 → yellow, 1 → dark purple (five stops, linear between them).
fn viridis_reversed(t: f32) -> Vec3 {
    const STOPS: [[u8; 3]; 5] = [[253, 231, 37], [94, 201, 98], [33, 145, 140], [59, 82, 139], [68, 1, 84]];
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 } * (STOPS.len() - 1) as f32;
    let i = (t.floor() as usize).min(STOPS.len() - 2);
    let f = t - i as f32;
    rgb_f32(STOPS[i]).lerp(rgb_f32(STOPS[i + 1]), f)
}

/// Box-filters `image` down by `k` per axis (dimensions must be multiples of `k`).
fn downsample(image: &RgbImage, k: u32) -> RgbImage {
    let (w, h) = (image.width() / k, image.height() / k);
    RgbImage::from_fn(w, h, |x, y| {
        let mut sum = [0u32; 3];
        for dy in 0..k {
            for dx in 0..k {
                let p = image.get_pixel(x * k + dx, y * k + dy).0;
                for c in 0..3 {
                    sum[c] += p[c] as u32;
                }
            }
        }
        let n = k * k;
        Rgb(sum.map(|s| ((s + n / 2) / n) as u8))
    })
}

/// Several views of the same scene side by side, sharing one scale.
#[derive(Debug, Clone, PartialEq)]
pub struct Gallery {
    /// Views left to right (default front, side, back: [`View::GALLERY`]).
    pub views: Vec<View>,
    /// Size of each view in pixels.
    pub tile_width: u32,
    pub tile_height: u32,
    pub lens: Lens,
    /// Fraction of each tile left free around the framed scene.
    pub margin: f32,
}

impl Default for Gallery {
    fn default() -> Self {
        Self {
            views: View::GALLERY.to_vec(),
            tile_width: 512,
            tile_height: 512,
            lens: Lens::Orthographic,
            margin: 0.05,
        }
    }
}

impl Gallery {
    /// The cameras of the tiles, framing `bounds` with one shared scale.
    pub fn cameras(&self, bounds: (Vec3, Vec3)) -> Result<Vec<Camera>, RenderError> {
        if self.views.is_empty() {
            return Err(RenderError::InvalidRequest("a gallery needs at least one view".into()));
        }
        Camera::orbit_all(&self.views, bounds, self.tile_width, self.tile_height, self.lens, self.margin)
    }
}

/// The box around the finite points of `hair` and the vertices of `bust`.
pub fn scene_bounds(hair: Option<&Hairstyle>, bust: Option<&Mesh>) -> Option<(Vec3, Vec3)> {
    let points = hair.into_iter().flat_map(|h| h.points()).chain(bust.into_iter().flat_map(|m| &m.vertices));
    points.filter(|p| p.is_finite()).fold(None, |acc, p| match acc {
        None => Some((*p, *p)),
        Some((lo, hi)) => Some((lo.min(*p), hi.max(*p))),
    })
}

/// Renders the gallery's views of `hair` over `bust` side by side: an image
/// `views.len() · tile_width` wide and `tile_height` high.
pub fn render_gallery(
    hair: Option<&Hairstyle>,
    bust: Option<&Mesh>,
    gallery: &Gallery,
    style: &RenderStyle,
) -> Result<RgbImage, RenderError> {
    let bounds = scene_bounds(hair, bust)
        .ok_or_else(|| RenderError::InvalidRequest("nothing to render: no strands and no bust".into()))?;
    let cameras = gallery.cameras(bounds)?;
    let mut out = RgbImage::new(gallery.tile_width * cameras.len() as u32, gallery.tile_height);
    for (i, camera) in cameras.iter().enumerate() {
        let tile = render_view(hair, bust, camera, style)?;
        image::imageops::replace(&mut out, &tile, (i as u32 * gallery.tile_width) as i64, 0);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::{head_mesh, helix_hairstyle};

    #[test]
    fn gallery_has_expected_size_and_distinct_views() {
        let hair = helix_hairstyle(60, 30);
        let bust = head_mesh(3);
        let gallery = Gallery { tile_width: 96, tile_height: 80, ..Gallery::default() };
        let img = render_gallery(Some(&hair), Some(&bust), &gallery, &RenderStyle::default()).unwrap();
        assert_eq!(img.dimensions(), (3 * 96, 80));
        let tile = |i: u32| image::imageops::crop_imm(&img, i * 96, 0, 96, 80).to_image();
        assert_ne!(tile(0), tile(1));
        assert_ne!(tile(0), tile(2));
        // Background stays white in the corners.
        assert_eq!(img.get_pixel(0, 0).0, [255, 255, 255]);
        let err = render_gallery(None, None, &gallery, &RenderStyle::default()).unwrap_err();
        assert!(err.to_string().contains("nothing to render"));
    }

    #[test]
    fn strands_in_front_of_bust_are_drawn_and_behind_are_hidden() {
        let bust = head_mesh(3);
        let camera =
            Camera::orbit(View::Front, scene_bounds(None, Some(&bust)).unwrap(), 100, 100, Lens::Orthographic, 0.1)
                .unwrap();
        let style = RenderStyle {
            supersample: 1,
            color_mode: ColorMode::Flat([255, 0, 0]),
            ambient: 1.0,
            ..RenderStyle::default()
        };
        let c = crate::synthetic::HEAD_CENTRE;
        let in_front = Hairstyle::from_strands([vec![c + Vec3::new(-0.02, 0.0, 0.2), c + Vec3::new(0.02, 0.0, 0.2)]]);
        let behind = Hairstyle::from_strands([vec![c + Vec3::new(-0.02, 0.0, -0.2), c + Vec3::new(0.02, 0.0, -0.2)]]);
        let (centre_px, _) = camera.project(c).unwrap();
        let (x, y) = (centre_px.x as u32, centre_px.y as u32);
        let img = render_view(Some(&in_front), Some(&bust), &camera, &style).unwrap();
        assert_eq!(img.get_pixel(x, y).0, [255, 0, 0]);
        let img = render_view(Some(&behind), Some(&bust), &camera, &style).unwrap();
        let p = img.get_pixel(x, y).0;
        assert!(p != [255, 0, 0] && p != [255, 255, 255], "{p:?}");
        // Without the bust the hidden strand shows.
        let img = render_view(Some(&behind), None, &camera, &style).unwrap();
        assert_eq!(img.get_pixel(x, y).0, [255, 0, 0]);
    }

    #[test]
    fn bust_shading_is_brightest_facing_the_camera() {
        let bust = head_mesh(4);
        let camera =
            Camera::orbit(View::Front, scene_bounds(None, Some(&bust)).unwrap(), 100, 100, Lens::Orthographic, 0.05)
                .unwrap();
        let style = RenderStyle { supersample: 1, ..RenderStyle::default() };
        let img = render_view(None, Some(&bust), &camera, &style).unwrap();
        let (c, _) = camera.project(crate::synthetic::HEAD_CENTRE).unwrap();
        let centre = img.get_pixel(c.x as u32, c.y as u32).0;
        let rim = img.get_pixel(c.x as u32 + 44, c.y as u32).0;
        assert!(centre[0] > rim[0] + 40, "{centre:?} vs {rim:?}");
        assert!((centre[0] as i32 - 200).abs() <= 2, "{centre:?}");
    }
}
