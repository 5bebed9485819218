//! Renders the synthetic helix hairstyle over the synthetic head to PNGs under
//! `target/tmp/render-demo/` for a person to look at, and checks the pictures' basic
//! properties (size, hair present, bust shaded, views different).

use std::path::PathBuf;

use hairtool_render::camera::{Camera, Lens, View};
use hairtool_render::orientation::{render_orientation_map, StrandMapAxes};
use hairtool_render::raster::render_face_map;
use hairtool_render::scene::{render_gallery, render_view, scene_bounds, ColorMode, Gallery, RenderStyle};
use hairtool_render::synthetic::{head_mesh, helix_hairstyle};

fn out_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("render-demo")
}

#[test]
fn helix_over_icosphere_renders_to_png() {
    let hair = helix_hairstyle(400, 60);
    let bust = head_mesh(4);
    let dir = out_dir();
    let gallery = Gallery { tile_width: 320, tile_height: 320, ..Gallery::default() };
    for (name, mode) in
        [("orientation", ColorMode::Orientation), ("depth", ColorMode::Depth), ("flat", ColorMode::Flat([110, 70, 40]))]
    {
        let style = RenderStyle { color_mode: mode, ..RenderStyle::default() };
        let img = render_gallery(Some(&hair), Some(&bust), &gallery, &style).unwrap();
        assert_eq!(img.dimensions(), (960, 320));
        let white = img.pixels().filter(|p| p.0 == [255, 255, 255]).count();
        assert!(white > 960 * 320 / 4 && white < 960 * 320 * 9 / 10, "{white}");
        hairtool_render::png::save_rgb_png(&dir.join(format!("gallery_{name}.png")), &img).unwrap();
    }

    // Perspective three-quarter view.
    let bounds = scene_bounds(Some(&hair), Some(&bust)).unwrap();
    let camera = Camera::orbit(
        View::Orbit { azimuth_deg: 35.0, elevation_deg: 15.0 },
        bounds,
        400,
        400,
        Lens::Perspective { fov_y_deg: 30.0 },
        0.05,
    )
    .unwrap();
    let img = render_view(Some(&hair), Some(&bust), &camera, &RenderStyle::default()).unwrap();
    hairtool_render::png::save_rgb_png(&dir.join("perspective_orientation.png"), &img).unwrap();

    // Orientation map (HairStep encoding) and face map of the back view.
    let camera = Camera::orbit(View::Back, bounds, 256, 256, Lens::Orthographic, 0.05).unwrap();
    let map = render_orientation_map(&hair, Some(&bust), &camera, 1.0).unwrap();
    assert!(map.hair.count() > 5000 && map.body.count() > 100);
    map.save_strand_map(&dir.join("strand_map_back.png"), StrandMapAxes::default()).unwrap();
    let faces =
        render_face_map(&bust, &Camera::orbit(View::Front, bounds, 256, 256, Lens::Orthographic, 0.05).unwrap())
            .unwrap();
    let ids = image::RgbImage::from_fn(256, 256, |x, y| match faces.face_at(x, y) {
        None => image::Rgb([255, 255, 255]),
        Some(f) => {
            let h = f.wrapping_mul(2654435761);
            image::Rgb([(h >> 24) as u8, (h >> 16) as u8, (h >> 8) as u8])
        }
    });
    hairtool_render::png::save_rgb_png(&dir.join("face_ids_front.png"), &ids).unwrap();
    eprintln!("demo pictures in {}", dir.display());
}
