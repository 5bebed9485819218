//! Coloured point clouds as depth-tested round splats, optionally over a shaded mesh — for
//! looking at synthesis tuples (clouds coloured by orientation, queries by signed distance).

use glam::Vec3;
use hairtool_geometry::Mesh;
use image::{Rgb, RgbImage};

use crate::camera::Camera;
use crate::error::RenderError;
use crate::raster::render_face_map;
use crate::scene::{render_view, RenderStyle};

/// Renders `points` (with one colour each) as disks of `radius_px`, hidden by `mesh` and by
/// nearer points, over the shaded `mesh` (or the background).
pub fn render_points(
    points: &[Vec3],
    colors: &[[u8; 3]],
    mesh: Option<&Mesh>,
    camera: &Camera,
    style: &RenderStyle,
    radius_px: f32,
) -> Result<RgbImage, RenderError> {
    if points.len() != colors.len() {
        return Err(RenderError::InvalidRequest(format!("{} points but {} colours", points.len(), colors.len())));
    }
    let mut img = render_view(None, mesh, camera, style)?;
    let (w, h) = (camera.width as usize, camera.height as usize);
    let mut depth = match mesh {
        Some(m) => render_face_map(m, camera)?.depth,
        None => vec![f32::INFINITY; w * h],
    };
    let r = radius_px.max(0.5);
    let reach = r.ceil() as i64;
    for (p, c) in points.iter().zip(colors) {
        let Some((px, z)) = camera.project(*p) else { continue };
        let (cx, cy) = (px.x as i64, px.y as i64);
        for dy in -reach..=reach {
            for dx in -reach..=reach {
                let (x, y) = (cx + dx, cy + dy);
                if x < 0 || y < 0 || x >= w as i64 || y >= h as i64 {
                    continue;
                }
                let (fx, fy) = (x as f32 + 0.5 - px.x, y as f32 + 0.5 - px.y);
                if fx * fx + fy * fy > r * r {
                    continue;
                }
                let i = y as usize * w + x as usize;
                if z < depth[i] {
                    depth[i] = z;
                    img.put_pixel(x as u32, y as u32, Rgb(*c));
                }
            }
        }
    }
    Ok(img)
}

/// Orientation colour `(o + 1) / 2`, as the strand renders use.
pub fn orientation_color(o: Vec3) -> [u8; 3] {
    let c = (o.normalize_or_zero() + Vec3::ONE) * 0.5 * 255.0;
    [c.x as u8, c.y as u8, c.z as u8]
}

/// Diverging colour for a signed distance: blue inside, white at 0, red outside, saturated at
/// `range_m`.
pub fn sdf_color(sdf_m: f32, range_m: f32) -> [u8; 3] {
    let t = (sdf_m / range_m).clamp(-1.0, 1.0);
    let lerp = |a: f32, b: f32, t: f32| (a + (b - a) * t) as u8;
    if t < 0.0 {
        let t = -t;
        [lerp(255.0, 40.0, t), lerp(255.0, 80.0, t), lerp(255.0, 200.0, t)]
    } else {
        [lerp(255.0, 200.0, t), lerp(255.0, 40.0, t), lerp(255.0, 40.0, t)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{Lens, View};

    #[test]
    fn a_point_in_front_shows_and_one_behind_the_mesh_does_not() {
        let mesh = crate::synthetic::head_mesh(2);
        let (lo, hi) = mesh.bounds().unwrap();
        let cam = Camera::orbit(View::Front, (lo, hi), 64, 64, Lens::Orthographic, 0.1).unwrap();
        let centre = (lo + hi) * 0.5;
        let front = Vec3::new(centre.x, centre.y, hi.z + 0.05);
        let back = Vec3::new(centre.x + 0.01, centre.y, lo.z - 0.05);
        let style = RenderStyle { supersample: 1, ..RenderStyle::default() };
        let img = render_points(&[front, back], &[[255, 0, 0], [0, 255, 0]], Some(&mesh), &cam, &style, 2.0).unwrap();
        let reds = img.pixels().filter(|p| p.0 == [255, 0, 0]).count();
        let greens = img.pixels().filter(|p| p.0 == [0, 255, 0]).count();
        assert!(reds > 0);
        assert_eq!(greens, 0);
        assert_eq!(sdf_color(0.0, 0.01), [255, 255, 255]);
    }
}
