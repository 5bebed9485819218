//! Differential lifting: oracles with known 3D tangents (a sphere carrying a tangent field,
//! seen through orthographic, perspective and HairStep-style affine cameras; strands on it
//! rendered to a HairStep strand map, encoded, decoded and lifted back), occlusion, labels,
//! strokes from several views, errors, and HairStep's real output.

#![allow(clippy::unwrap_used)] // helpers outside #[test] functions

use std::path::Path;

use glam::{Mat3, Vec2, Vec3};
use hairtool_geometry::mesh_io::read_mesh;
use hairtool_geometry::Mesh;
use hairtool_infer::hairstep::load_param;
use hairtool_infer::lift::{lift, lift_strokes, LiftConfig, LiftError, Lifted, Stroke, Strokes};
use hairtool_render::synthetic::unit_icosphere;
use hairtool_render::{
    render_face_map, render_orientation_map, Camera, Mask, OrientationMap, Projection, StrandMapAxes,
};
use hairtool_strands::fixtures::fixture;
use hairtool_strands::formats::{read_strands, ReadOptions};
use hairtool_strands::Hairstyle;

const CENTRE: Vec3 = Vec3::new(0.0, 1.7, 0.0);
const RADIUS: f32 = 0.1;
/// Angle of the field from "straight down" towards the east, so that strands spiral down.
const SWIRL_DEG: f32 = 35.0;

fn sphere(centre: Vec3, radius: f32) -> Mesh {
    let mut mesh = unit_icosphere(5);
    for v in &mut mesh.vertices {
        *v = centre + *v * radius;
    }
    mesh
}

/// The root → tip field on a sphere about `centre`: down the meridian, swirled towards the
/// east by [`SWIRL_DEG`].
fn field(centre: Vec3, p: Vec3) -> Vec3 {
    let n = (p - centre).normalize();
    let east = Vec3::Y.cross(n).normalize();
    let south = east.cross(n);
    let a = SWIRL_DEG.to_radians();
    (south * a.cos() + east * a.sin()).normalize()
}

fn cameras() -> Vec<(&'static str, Camera)> {
    let ortho = Camera::look_at(
        CENTRE + Vec3::Z,
        CENTRE,
        Vec3::Y,
        256,
        256,
        Projection::Orthographic { pixels_per_metre_x: 1000.0, pixels_per_metre_y: 1000.0, cx: 128.0, cy: 128.0 },
    )
    .unwrap();
    let perspective = Camera::look_at(
        CENTRE + Vec3::new(0.25, 0.12, 0.4),
        CENTRE,
        Vec3::Y,
        256,
        256,
        Projection::Perspective { fx: 480.0, fy: 480.0, cx: 128.0, cy: 128.0 },
    )
    .unwrap();
    // HairStep-style affine camera with the real fixture's non-orthonormal R (singular values
    // 1.02, 0.37, 0.13), a scale that frames the sphere.
    let r = Mat3::from_cols_array(&[
        0.235_547_78,
        -0.090_292_95,
        -0.360_660_34,
        -0.170_636,
        0.283_916_83,
        0.294_420_3,
        0.037,
        -0.026,
        0.89,
    ])
    .transpose();
    let affine = Camera::from_pifu_orthographic(r, CENTRE, 1000.0, 0.2, 1024, 256).unwrap();
    vec![("orthographic", ortho), ("perspective", perspective), ("HairStep affine", affine)]
}

/// Angles (degrees, sign-aware) between lifted tangents and the field, and the fraction
/// pointing the same way.
fn compare_with_field(lifted: &Lifted, field: impl Fn(Vec3) -> Vec3) -> (f32, f32, f32) {
    let mut angles: Vec<f32> = lifted
        .hair_points
        .iter()
        .zip(&lifted.hair_orientations)
        .map(|(&p, &t)| t.dot(field(p)).clamp(-1.0, 1.0).acos().to_degrees())
        .collect();
    assert!(!angles.is_empty());
    let same_sign = angles.iter().filter(|&&a| a < 90.0).count() as f32 / angles.len() as f32;
    let mean = angles.iter().sum::<f32>() / angles.len() as f32;
    angles.sort_by(f32::total_cmp);
    let p95 = angles[(angles.len() * 95) / 100];
    (mean, p95, same_sign)
}

/// The orientation map of `field` painted exactly: at each covered pixel, the projected
/// direction of the field at the visible surface point.
fn painted_map(mesh: &Mesh, camera: &Camera, centre: Vec3) -> OrientationMap {
    let faces = render_face_map(mesh, camera).unwrap();
    let mut map = OrientationMap::new(camera.width, camera.height);
    for y in 0..camera.height {
        for x in 0..camera.width {
            let Some(p) = faces.hit_point(mesh, x, y) else { continue };
            let t = field(centre, p);
            let (a, _) = camera.project(p).unwrap();
            let (b, _) = camera.project(p + t * 1e-4).unwrap();
            let i = (y * camera.width + x) as usize;
            map.hair.pixels[i] = true;
            map.direction[i] = (b - a).normalize_or_zero();
        }
    }
    map
}

#[test]
fn lifting_recovers_an_analytic_tangent_field_under_every_camera() {
    let mesh = sphere(CENTRE, RADIUS);
    for (name, camera) in cameras() {
        let map = painted_map(&mesh, &camera, CENTRE);
        let lifted = lift(&mesh, &camera, &map, &map.hair, None, &LiftConfig::default()).unwrap();
        let (mean, p95, same_sign) = compare_with_field(&lifted, |p| field(CENTRE, p));
        let c = &lifted.counts;
        eprintln!(
            "{name}: {} of {} hair pixels lifted (off mesh {}, depth jump {}), angle to the field mean {mean:.2}°, \
             p95 {p95:.2}°, same sign {:.2} %",
            c.lifted,
            c.screen_hair_pixels,
            c.next_off_mesh,
            c.depth_jump,
            100.0 * same_sign
        );
        assert!(mean < 2.0 && p95 < 5.0, "{name}: mean {mean}°, p95 {p95}°");
        assert_eq!(same_sign, 1.0, "{name}");
        assert!(c.lifted as f32 > 0.9 * c.screen_hair_pixels as f32, "{name}: {c:?}");
        // Every orientation is a unit vector and every point lies on the sphere.
        for (p, t) in lifted.hair_points.iter().zip(&lifted.hair_orientations) {
            assert!((t.length() - 1.0).abs() < 1e-4);
            assert!(((*p - CENTRE).length() - RADIUS).abs() < 1e-3 * RADIUS + 2e-4, "{p}");
        }
        assert!(lifted.from_stroke.iter().all(|s| !s));
    }
}

/// Loxodrome-like strands along [`field`], slightly above the sphere, root → tip.
fn strands_on_sphere(centre: Vec3, radius: f32, count: usize) -> Hairstyle {
    let mut hair = Hairstyle::new();
    let golden = std::f32::consts::PI * (3.0 - 5f32.sqrt());
    let lift_off = radius * 1.004;
    for i in 0..count {
        // Roots spread over latitudes 75° … −10° (Fibonacci in that band).
        let y = 0.97 - 1.14 * (i as f32 + 0.5) / count as f32;
        let r = (1.0 - y * y).sqrt();
        let phi = golden * i as f32;
        let mut p = centre + Vec3::new(r * phi.cos(), y, r * phi.sin()) * lift_off;
        let mut strand = vec![p];
        for _ in 0..40 {
            p += field(centre, p) * 0.004;
            p = centre + (p - centre).normalize() * lift_off;
            if (p - centre).normalize().y < -0.85 {
                break;
            }
            strand.push(p);
        }
        hair.push_strand(&strand);
    }
    hair
}

#[test]
fn strands_rendered_to_a_strand_map_lift_back_root_to_tip() {
    let mesh = sphere(CENTRE, RADIUS);
    let hair = strands_on_sphere(CENTRE, RADIUS, 3000);
    for (name, camera) in cameras() {
        let rendered = render_orientation_map(&hair, Some(&mesh), &camera, 3.0).unwrap();
        // Through HairStep's encoding and back (8-bit G, B).
        let image = rendered.to_strand_map(StrandMapAxes::default());
        let decoded = OrientationMap::from_strand_map(&image, StrandMapAxes::default());
        let config = LiftConfig::default();
        let lifted = lift(&mesh, &camera, &decoded, &decoded.hair, None, &config).unwrap();
        let (mean, p95, same_sign) = compare_with_field(&lifted, |p| field(CENTRE, p));
        eprintln!(
            "{name}: strands → strand map → lift: {} points, mean {mean:.2}°, p95 {p95:.2}°, same sign {:.2} %",
            lifted.counts.lifted,
            100.0 * same_sign
        );
        assert!(lifted.counts.lifted > 2000, "{name}: {:?}", lifted.counts);
        assert!(mean < 10.0, "{name}: mean {mean}°");
        assert!(same_sign > 0.98, "{name}: {same_sign}");

        // The paper's −ô applied to our (root → tip) decoding gives tip → root tangents: the
        // sign test discriminates.
        let mut flipped = decoded.clone();
        for d in &mut flipped.direction {
            *d = -*d;
        }
        let reversed = lift(&mesh, &camera, &flipped, &flipped.hair, None, &config).unwrap();
        let (_, _, same_sign_reversed) = compare_with_field(&reversed, |p| field(CENTRE, p));
        assert!(same_sign_reversed < 0.02, "{name}: {same_sign_reversed}");
    }
}

#[test]
fn occlusion_boundaries_are_skipped() {
    // A small sphere in front of a large one; the field is that of the sphere each point is on.
    let front_centre = CENTRE + Vec3::new(0.04, 0.02, 0.16);
    let back = sphere(CENTRE, RADIUS);
    let front = sphere(front_centre, 0.04);
    let n = back.vertices.len() as u32;
    let mesh = Mesh::new(
        back.vertices.iter().chain(&front.vertices).copied().collect(),
        back.faces.iter().copied().chain(front.faces.iter().map(|f| f.map(|v| v + n))).collect(),
    );
    let on_front = |p: Vec3| ((p - front_centre).length() - 0.04).abs() < 0.002;
    let field_of = |p: Vec3| if on_front(p) { field(front_centre, p) } else { field(CENTRE, p) };
    let camera = cameras()[0].1;
    let faces = render_face_map(&mesh, &camera).unwrap();
    let mut map = OrientationMap::new(256, 256);
    for y in 0..256 {
        for x in 0..256 {
            let Some(p) = faces.hit_point(&mesh, x, y) else { continue };
            let (a, _) = camera.project(p).unwrap();
            let (b, _) = camera.project(p + field_of(p) * 1e-4).unwrap();
            let i = (y * 256 + x) as usize;
            map.hair.pixels[i] = true;
            map.direction[i] = (b - a).normalize_or_zero();
        }
    }
    let lifted = lift(&mesh, &camera, &map, &map.hair, None, &LiftConfig::default()).unwrap();
    let (mean, p95, same_sign) = compare_with_field(&lifted, field_of);
    eprintln!("occlusion: {:?}; mean {mean:.2}°, p95 {p95:.2}°", lifted.counts);
    assert!(lifted.counts.depth_jump > 20, "{:?}", lifted.counts);
    assert!(mean < 2.0 && p95 < 5.0 && same_sign == 1.0, "{mean} {p95} {same_sign}");
    // No lifted pair spans the two spheres.
    let worst =
        lifted.hair_orientations.iter().zip(&lifted.hair_points).map(|(t, p)| t.dot(field_of(*p))).fold(1.0, f32::min);
    assert!(worst > 0.8, "{worst}");
}

#[test]
fn labels_follow_the_masks() {
    let mesh = sphere(CENTRE, RADIUS);
    let camera = cameras()[0].1;
    let map = painted_map(&mesh, &camera, CENTRE);
    let faces = render_face_map(&mesh, &camera).unwrap();
    let covered = faces.mask();
    // Hair: the upper half of the image (part of it off the sphere); body: the lower left.
    let hair = Mask::from_fn(256, 256, |_, y| y < 128);
    let body = Mask::from_fn(256, 256, |x, y| y >= 128 && x < 128);
    let config = LiftConfig::default();

    let lifted = lift(&mesh, &camera, &map, &hair, None, &config).unwrap();
    let c = lifted.counts;
    let hair_on_mesh = covered.and(&hair).unwrap().count();
    assert_eq!(c.screen_hair_pixels, hair_on_mesh);
    assert_eq!(c.label_hair, hair_on_mesh);
    assert_eq!(c.label_not_hair, covered.count() - hair_on_mesh);
    assert_eq!(lifted.label_points.len(), covered.count());
    // Labels are the visible surface points, hair exactly where the mask says.
    let mut i = 0;
    for y in 0..256 {
        for x in 0..256 {
            if let Some(p) = faces.hit_point(&mesh, x, y) {
                assert_eq!(lifted.label_points[i], p);
                assert_eq!(lifted.label_is_hair[i], hair.get(x, y));
                i += 1;
            }
        }
    }
    // Orientations only inside the hair mask, and the neighbour inside it too.
    for p in &lifted.hair_points {
        let (px, _) = camera.project(*p).unwrap();
        assert!(px.y < 128.0, "{px}");
    }
    assert!(c.next_not_hair > 0, "{c:?}");

    // With a body mask, not-hair labels only where the body mask confirms them.
    let with_body = lift(&mesh, &camera, &map, &hair, Some(&body), &config).unwrap();
    let body_on_mesh = covered.and(&body).unwrap().count();
    assert_eq!(with_body.counts.label_not_hair, body_on_mesh);
    assert_eq!(with_body.counts.label_hair, hair_on_mesh);
    assert_eq!(with_body.hair_points, lifted.hair_points);

    // Stride 2: a quarter of the samples.
    let strided = lift(&mesh, &camera, &map, &hair, None, &LiftConfig { pixel_stride: 2, ..config.clone() }).unwrap();
    let ratio = strided.counts.sampled as f32 / lifted.counts.sampled as f32;
    assert!((ratio - 0.25).abs() < 0.02, "{ratio}");
    assert_eq!(strided.counts.screen_hair_pixels, c.screen_hair_pixels);
}

/// A stroke drawn over the projection of a curve along the field, root → tip.
fn stroke_along_field(camera: &Camera, start: Vec3, steps: usize) -> (Vec<Vec2>, Vec<Vec3>) {
    let mut p = start;
    let (mut pixels, mut points) = (Vec::new(), Vec::new());
    for _ in 0..steps {
        pixels.push(camera.project(p).unwrap().0);
        points.push(p);
        p += field(CENTRE, p) * 0.003;
        p = CENTRE + (p - CENTRE).normalize() * RADIUS;
    }
    (pixels, points)
}

#[test]
fn strokes_from_two_views_lift_to_the_drawn_curves() {
    let mesh = sphere(CENTRE, RADIUS);
    let dir = tempfile::tempdir().unwrap();
    let front = cameras()[0].1;
    let back = Camera::look_at(
        CENTRE - Vec3::Z,
        CENTRE,
        Vec3::Y,
        200,
        300,
        Projection::Orthographic { pixels_per_metre_x: 900.0, pixels_per_metre_y: 900.0, cx: 100.0, cy: 150.0 },
    )
    .unwrap();
    back.save(&dir.path().join("back.json")).unwrap();
    let start_front = CENTRE + Vec3::new(-0.03, 0.05, 1.0).normalize() * RADIUS;
    let start_front = CENTRE + (start_front - CENTRE).normalize() * RADIUS;
    let start_back = CENTRE + Vec3::new(0.02, 0.06, -1.0).normalize() * RADIUS;
    let (front_pixels, _) = stroke_along_field(&front, start_front, 25);
    let (back_pixels, _) = stroke_along_field(&back, start_back, 25);
    let points_json =
        |px: &[Vec2]| serde_json::to_string(&px.iter().map(|p| [p.x as f64, p.y as f64]).collect::<Vec<_>>()).unwrap();
    let text = format!(
        r#"{{"strokes": [
            {{"camera": {}, "points": {}}},
            {{"camera": "back.json", "points": {}}}
        ]}}"#,
        front.to_json(),
        points_json(&front_pixels),
        points_json(&back_pixels)
    );
    let path = dir.path().join("strokes.json");
    std::fs::write(&path, text).unwrap();
    let strokes = Strokes::load(&path).unwrap();
    assert_eq!(strokes.strokes.len(), 2);
    assert_eq!(strokes.strokes[0].camera, front);
    assert_eq!(strokes.strokes[1].camera, back);

    let lifted = lift_strokes(&mesh, &strokes, &LiftConfig::default()).unwrap();
    let c = lifted.counts;
    eprintln!("strokes: {c:?}");
    assert!(c.stroke_lifted > 40 && c.stroke_skipped == 0, "{c:?}");
    assert_eq!(lifted.hair_points.len(), c.stroke_lifted);
    assert!(lifted.from_stroke.iter().all(|s| *s));
    assert!(lifted.label_points.is_empty());
    let (mean, p95, same_sign) = compare_with_field(&lifted, |p| field(CENTRE, p));
    eprintln!("strokes: mean {mean:.2}°, p95 {p95:.2}°, same sign {same_sign}");
    assert!(mean < 3.0 && same_sign == 1.0, "{mean} {same_sign}");
    // Points from both sides of the sphere.
    assert!(lifted.hair_points.iter().any(|p| p.z > CENTRE.z + 0.05));
    assert!(lifted.hair_points.iter().any(|p| p.z < CENTRE.z - 0.05));

    // Appending to a strand-map lifting keeps the flags apart.
    let map = painted_map(&mesh, &front, CENTRE);
    let mut all = lift(&mesh, &front, &map, &map.hair, None, &LiftConfig::default()).unwrap();
    let from_map = all.hair_points.len();
    all.append(lifted);
    assert_eq!(all.from_stroke.iter().filter(|s| **s).count(), c.stroke_lifted);
    assert_eq!(all.hair_points.len(), from_map + c.stroke_lifted);
    assert_eq!(all.counts.stroke_lifted, c.stroke_lifted);

    // A stroke running off the sphere: the samples off the mesh are skipped.
    let off = Strokes {
        strokes: vec![Stroke { camera: front, points: vec![Vec2::new(128.0, 128.0), Vec2::new(250.0, 128.0)] }],
    };
    let lifted = lift_strokes(&mesh, &off, &LiftConfig::default()).unwrap();
    assert!(lifted.counts.stroke_skipped > 0 && lifted.counts.stroke_lifted > 0, "{:?}", lifted.counts);
}

#[test]
fn stroke_errors_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.json");
    let camera = cameras()[0].1.to_json();
    let cases = [
        ("{\"strokes\": [", "expected"),
        (r#"{"strokes": [{"camera": "missing.json", "points": [[1, 2], [3, 4]]}]}"#, "missing.json"),
        (&format!(r#"{{"strokes": [{{"camera": {camera}, "points": [[1, 2]]}}]}}"#), "at least 2"),
        (r#"{"strokes": [{"camera": 5, "points": [[1, 2], [3, 4]]}]}"#, "camera object or a file path"),
        (r#"{"strokes": [{"camera": {"projection": "fisheye"}, "points": [[1, 2], [3, 4]]}]}"#, "stroke 0: camera"),
        (r#"{"strokes": [{"camera": "c.json", "pts": []}]}"#, "pts"),
    ];
    for (text, needle) in cases {
        std::fs::write(&path, text).unwrap();
        let err = Strokes::load(&path).unwrap_err().to_string();
        assert!(err.contains(needle) && err.contains("s.json"), "{err:?} should mention {needle:?}");
    }
    let err = Strokes::load(Path::new("/nonexistent/strokes.json")).unwrap_err().to_string();
    assert!(err.contains("/nonexistent/strokes.json"), "{err}");
    // An empty list is fine.
    std::fs::write(&path, r#"{"strokes": []}"#).unwrap();
    assert!(Strokes::load(&path).unwrap().strokes.is_empty());
}

#[test]
fn config_and_size_errors() {
    let mesh = sphere(CENTRE, RADIUS);
    let camera = cameras()[0].1;
    let map = OrientationMap::new(256, 256);
    let small = Mask::new(128, 128);
    let err = lift(&mesh, &camera, &map, &small, None, &LiftConfig::default()).unwrap_err();
    assert!(matches!(err, LiftError::SizeMismatch { what: "the hair mask", .. }), "{err}");
    for bad in [
        LiftConfig { delta_px: 0.0, ..Default::default() },
        LiftConfig { max_depth_jump_mm: f32::NAN, ..Default::default() },
        LiftConfig { pixel_stride: 0, ..Default::default() },
    ] {
        assert!(matches!(lift(&mesh, &camera, &map, &map.hair, None, &bad), Err(LiftError::Config(_))));
    }
    // Defaults and serde: {} is the default, unknown fields are refused.
    let config: LiftConfig = serde_json::from_str("{}").unwrap();
    assert_eq!(config, LiftConfig::default());
    assert_eq!((config.delta_px, config.pixel_stride), (2.0, 1));
    let config: LiftConfig = serde_json::from_str(r#"{"delta_px": 3}"#).unwrap();
    assert_eq!(config.delta_px, 3.0);
    assert!(serde_json::from_str::<LiftConfig>(r#"{"delta": 3}"#).is_err());
    // A mesh face naming a missing vertex is an error, not a panic.
    let broken = Mesh::new(vec![Vec3::ZERO], vec![[0, 1, 2]]);
    assert!(matches!(lift(&broken, &camera, &map, &map.hair, None, &LiftConfig::default()), Err(LiftError::Render(_))));
}

/// HairStep's real output: its strand map lifted onto its own mesh with its own camera,
/// against its own strands. Reported, with sanity checks only: HairStep's camera fit failed on
/// this portrait (see tests/hairstep.rs), so its mesh covers a sliver of the hair and its
/// strands, grown from the USC scalp, lie elsewhere.
#[test]
fn hairstep_fixture_lifting_is_reported() {
    let (Some(param), Some(mesh_path), Some(map_path), Some(seg_path), Some(strands_path)) = (
        fixture("hairstep_example/param.npy"),
        fixture("hairstep_example/mesh.obj"),
        fixture("hairstep_example/strand_map.png"),
        fixture("hairstep_example/seg.png"),
        fixture("hairstep_example/hair3D.ply"),
    ) else {
        return;
    };
    let camera = load_param(&param).unwrap().camera(512).unwrap();
    let mesh = read_mesh(&mesh_path).unwrap();
    let map = OrientationMap::load_strand_map(&map_path, StrandMapAxes::default()).unwrap();
    let seg = Mask::load(&seg_path).unwrap();
    let body = map.body.clone();
    let started = std::time::Instant::now();
    let lifted = lift(&mesh, &camera, &map, &seg, Some(&body), &LiftConfig::default()).unwrap();
    let secs = started.elapsed().as_secs_f64();
    eprintln!("HairStep fixture: {:?} in {secs:.3} s (with rasterisation)", lifted.counts);
    assert_eq!(lifted.hair_points.len(), lifted.counts.lifted);
    assert!(lifted.hair_orientations.iter().all(|t| (t.length() - 1.0).abs() < 1e-4));

    let (hair, _) = read_strands(&strands_path, &ReadOptions::default()).unwrap();
    let segments: Vec<(Vec3, Vec3)> = hair
        .strands()
        .flat_map(|s| s.windows(2).map(|w| (w[0], w[1])))
        .filter(|(a, b)| (*b - *a).length() > 1e-6)
        .collect();
    if lifted.hair_points.is_empty() || segments.is_empty() {
        eprintln!("nothing to compare");
        return;
    }
    let (mut same_sign, mut line_angle, mut distances) = (0usize, 0.0f64, Vec::new());
    for (p, t) in lifted.hair_points.iter().zip(&lifted.hair_orientations) {
        let (a, b) = segments
            .iter()
            .min_by(|x, y| point_segment_distance(*p, x.0, x.1).total_cmp(&point_segment_distance(*p, y.0, y.1)))
            .unwrap();
        distances.push(point_segment_distance(*p, *a, *b));
        let d = (*b - *a).normalize();
        same_sign += (t.dot(d) > 0.0) as usize;
        line_angle += t.dot(d).abs().min(1.0).acos().to_degrees() as f64;
    }
    distances.sort_by(f32::total_cmp);
    let n = lifted.hair_points.len();
    eprintln!(
        "against hair3D.ply ({} segments): same sign {:.1} %, mean line angle {:.1}°, nearest segment median {:.1} mm",
        segments.len(),
        100.0 * same_sign as f64 / n as f64,
        line_angle / n as f64,
        distances[n / 2] * 1e3
    );
}

fn point_segment_distance(p: Vec3, a: Vec3, b: Vec3) -> f32 {
    let ab = b - a;
    let t = ((p - a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0);
    (a + ab * t - p).length()
}
