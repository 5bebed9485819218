//! Pins the strand-map axis convention on a real HairStep output,
//! `hairstep_example/strand_map.png` (JPEG data despite the name): a profile photo of a
//! mannequin, face to the left, whose hair hangs down and, at the back (image right),
//! sweeps down and to the right. Decoded with the default [`StrandMapAxes`], the root → tip
//! directions must point down overall and down-right at the back.
//!
//! (The fixture's `param.npy` cannot be used to render `hair3D.ply` against the map: its
//! landmark fit on this profile photo did not converge — `R`'s first two rows are far from
//! a rotation — and the bust projects into the image's top-left corner.)
//!
//! The fixtures live in `../shared/fixtures/` next to the repository. When they are missing
//! the test fails on CI (`CI=true`) and is skipped with a notice elsewhere.

use std::path::PathBuf;

use glam::Vec2;
use hairtool_render::mask::Mask;
use hairtool_render::orientation::{orientation_error_deg, OrientationMap, StrandMapAxes};

fn fixtures() -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/fixtures");
    if dir.join("hairstep_example/strand_map.png").is_file() {
        return Some(dir);
    }
    if std::env::var("CI").is_ok_and(|v| v == "true") {
        panic!("fixtures missing at {}", dir.display());
    }
    eprintln!("skipping: fixtures not found at {}", dir.display());
    None
}

fn mean_direction(map: &OrientationMap, region: impl Fn(u32, u32) -> bool) -> (Vec2, usize) {
    let mut sum = Vec2::ZERO;
    let mut n = 0;
    for y in 0..map.height {
        for x in 0..map.width {
            if let Some(d) = map.direction_at(x, y).filter(|_| region(x, y)) {
                sum += d;
                n += 1;
            }
        }
    }
    (sum / n.max(1) as f32, n)
}

#[test]
fn hairstep_strand_map_decodes_root_to_tip_downwards() {
    let Some(dir) = fixtures() else { return };
    let path = dir.join("hairstep_example/strand_map.png");
    let map = OrientationMap::load_strand_map(&path, StrandMapAxes::default()).unwrap();
    assert_eq!((map.width, map.height), (512, 512));
    // R = mask + 0.5·body: about a quarter of the image is hair, some is body.
    assert!(map.hair.count() > 50_000 && map.hair.count() < 70_000, "{}", map.hair.count());
    assert!(map.body.count() > 10_000, "{}", map.body.count());
    // The separate hair mask agrees with the strand map's R channel.
    let seg = Mask::load(&dir.join("hairstep_example/seg.png")).unwrap();
    let agreement = hairtool_render::mask::iou(&seg, &map.hair).unwrap();
    assert!(agreement > 0.95, "IoU with seg.png {agreement}");

    // Image axes: x right, y down. Hair hangs: mostly downwards.
    let (all, n) = mean_direction(&map, |_, _| true);
    eprintln!("mean root → tip direction over {n} hair pixels: {all}");
    assert!(all.y > 0.8, "{all}");
    // Lower back hair (image right, below the head) runs down and to the right.
    let (back, n) = mean_direction(&map, |x, y| x >= 320 && y >= 300);
    eprintln!("lower back hair ({n} px): {back}");
    assert!(back.y > 0.6 && back.x > 0.3, "{back}");

    // Every other axis convention disagrees with the default by a wide margin on the same
    // file, so the choice is not a matter of noise.
    for axes in StrandMapAxes::ALL {
        let other = OrientationMap::load_strand_map(&path, axes).unwrap();
        let err = orientation_error_deg(&map, &other, None).unwrap().unwrap();
        eprintln!("{axes:?}: {:.1}° from the default", err.mean_deg);
        if axes != StrandMapAxes::default() {
            assert!(err.mean_deg > 30.0, "{axes:?}");
        }
    }
}

/// A full-size hairstyle over the real USC bust, for a person to look at
/// (`target/tmp/render-demo/usc_*.png`); checks only sizes and that hair and bust show.
#[test]
fn usc_bust_gallery_renders() {
    use hairtool_render::raster::render_face_map;
    use hairtool_render::scene::{render_gallery, ColorMode, Gallery, RenderStyle};
    let Some(dir) = fixtures() else { return };
    let hair_path = dir.join("../bench/wavy_10k.data");
    if !hair_path.is_file() {
        eprintln!("skipping: {} not found", hair_path.display());
        return;
    }
    let (hair, _) = hairtool_strands::read_strands(&hair_path, &Default::default()).unwrap();
    let bust = hairtool_geometry::mesh_io::read_mesh(&dir.join("usc/head_model.obj")).unwrap();
    let out = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("render-demo");
    let gallery = Gallery { tile_width: 384, tile_height: 384, ..Gallery::default() };
    let start = std::time::Instant::now();
    for (name, mode) in [("orientation", ColorMode::Orientation), ("flat", ColorMode::Flat([90, 60, 40]))] {
        let style = RenderStyle { color_mode: mode, ..RenderStyle::default() };
        let img = render_gallery(Some(&hair), Some(&bust), &gallery, &style).unwrap();
        assert_eq!(img.dimensions(), (3 * 384, 384));
        hairtool_render::png::save_rgb_png(&out.join(format!("usc_{name}.png")), &img).unwrap();
    }
    eprintln!("two galleries of {} strands in {:?}", hair.num_strands(), start.elapsed());
    // Every 25th strand, so the bust shows through.
    let mut sparse = hair.clone();
    sparse.retain_strands(|i, _| i % 25 == 0);
    let style = RenderStyle { color_mode: ColorMode::Depth, ..RenderStyle::default() };
    let img = render_gallery(Some(&sparse), Some(&bust), &gallery, &style).unwrap();
    hairtool_render::png::save_rgb_png(&out.join("usc_sparse_depth.png"), &img).unwrap();
    // The bust alone covers a good part of the front view.
    let bounds = hairtool_render::scene::scene_bounds(None, Some(&bust)).unwrap();
    let camera = hairtool_render::camera::Camera::orbit(
        hairtool_render::camera::View::Front,
        bounds,
        256,
        256,
        hairtool_render::camera::Lens::Orthographic,
        0.05,
    )
    .unwrap();
    let faces = render_face_map(&bust, &camera).unwrap();
    assert!(faces.covered_pixels() > 256 * 256 / 4);
}
