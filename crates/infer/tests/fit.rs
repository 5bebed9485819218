//! Mesh fitting: Umeyama and RANSAC against known similarities, and `fit_to_bust` on busts
//! with hair, moved by random similarities (rotation ≤ 30°, scale 0.5–2 and millimetres).

#![allow(clippy::unwrap_used)] // test helpers: a failed step should fail the test

use std::sync::OnceLock;
use std::time::Instant;

use glam::{Quat, Vec3};
use hairtool_geometry::boolean::{mesh_boolean, BooleanOp};
use hairtool_geometry::bust::{bust_sdf, ellipsoid, is_scalp, procedural_bust, sample_roots};
use hairtool_geometry::grid::{GridSpec, ScalarGrid};
use hairtool_geometry::marching_cubes::marching_cubes;
use hairtool_geometry::mesh::Mesh;
use hairtool_geometry::mesh_io::read_mesh;
use hairtool_geometry::morphology::VoxelGrid;
use hairtool_geometry::topology::flip_faces;
use hairtool_infer::fit::{
    fit_to_bust, ransac_similarity, umeyama, umeyama_weighted, FitConfig, FitError, FitMethod, FitReport, IcpMetric,
    RansacConfig, Similarity,
};
use hairtool_procedural::{generate, AnalyticCollider, GenerateParams, Style};
use hairtool_strands::fixtures::fixture;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

fn random_unit(r: &mut impl Rng) -> Vec3 {
    loop {
        let v = Vec3::new(r.random_range(-1.0..1.0), r.random_range(-1.0..1.0), r.random_range(-1.0..1.0));
        if v.length_squared() > 0.01 && v.length_squared() <= 1.0 {
            return v.normalize();
        }
    }
}

/// A random similarity: rotation up to `max_deg` about a random axis, scale log-uniform in
/// `scale_range` times `unit`, translation up to `max_t` per axis (in the moved frame).
fn random_similarity(r: &mut impl Rng, max_deg: f32, scale_range: (f32, f32), unit: f32, max_t: f32) -> Similarity {
    let angle = r.random_range(0.0..max_deg).to_radians();
    let (lo, hi) = (scale_range.0.ln(), scale_range.1.ln());
    let scale = r.random_range(lo..hi).exp() * unit;
    let translation =
        Vec3::new(r.random_range(-1.0..1.0), r.random_range(-1.0..1.0), r.random_range(-1.0..1.0)) * max_t * scale;
    Similarity { scale, rotation: Quat::from_axis_angle(random_unit(r), angle), translation }
}

fn random_points(r: &mut impl Rng, n: usize) -> Vec<Vec3> {
    (0..n)
        .map(|_| Vec3::new(r.random_range(-0.2..0.2), r.random_range(1.5..1.9), r.random_range(-0.15..0.15)))
        .collect()
}

fn assert_close(got: &Similarity, want: &Similarity, max_deg: f32, max_scale_rel: f32, max_t: f32, what: &str) {
    let deg = got.rotation_angle_deg_to(want);
    let scale = (got.scale / want.scale - 1.0).abs();
    let t = (got.translation - want.translation).length();
    assert!(
        deg <= max_deg && scale <= max_scale_rel && t <= max_t,
        "{what}: rotation off by {deg}°, scale by {:.4} %, translation by {t}\n got  {got:?}\n want {want:?}",
        scale * 100.0
    );
}

fn moved(mesh: &Mesh, s: &Similarity) -> Mesh {
    Mesh::new(mesh.vertices.iter().map(|p| s.apply(*p)).collect(), mesh.faces.clone())
}

/// One vertex per face corner, as STL and many OBJ exporters store a mesh.
fn soup(mesh: &Mesh) -> Mesh {
    let vertices: Vec<Vec3> = (0..mesh.faces.len()).flat_map(|f| mesh.triangle(f)).collect();
    let faces = (0..mesh.faces.len() as u32).map(|f| [3 * f, 3 * f + 1, 3 * f + 2]).collect();
    Mesh::new(vertices, faces)
}

// ---------------------------------------------------------------------------------------------
// Similarity, Umeyama, RANSAC
// ---------------------------------------------------------------------------------------------

#[test]
fn similarity_inverse_composition_and_matrix_agree_with_apply() {
    let mut r = rng(1);
    for _ in 0..50 {
        let a = random_similarity(&mut r, 180.0, (0.01, 100.0), 1.0, 1.0);
        let b = random_similarity(&mut r, 180.0, (0.01, 100.0), 1.0, 1.0);
        let p = random_unit(&mut r) * 0.3 + Vec3::Y * 1.7;
        let tol = 1e-4 * (1.0 + a.apply(p).length() + b.apply(a.apply(p)).length());
        assert!((a.inverse().apply(a.apply(p)) - p).length() < 1e-4 * (1.0 + p.length()));
        assert!((a.then(&b).apply(p) - b.apply(a.apply(p))).length() < tol);
        assert!((a.to_mat4().transform_point3(p) - a.apply(p)).length() < tol);
        let d = random_unit(&mut r);
        assert!((a.apply_direction(d) - (a.apply(p + d) - a.apply(p)) / a.scale).length() < 1e-3);
        assert!(a.rotation_angle_deg_to(&a) < 0.05);
        assert!(a.then(&a.inverse()).rotation_angle_deg_to(&Similarity::identity()) < 0.05);
    }
    let quarter = Similarity { rotation: Quat::from_rotation_y(0.5), ..Similarity::identity() };
    assert!((Similarity::identity().rotation_angle_deg_to(&quarter) - 0.5f32.to_degrees()).abs() < 1e-3);
}

#[test]
fn similarity_serialises_with_a_row_major_matrix_and_reads_back() {
    let s = Similarity {
        scale: 2.0,
        rotation: Quat::from_rotation_z(std::f32::consts::FRAC_PI_2),
        translation: Vec3::new(1.0, 2.0, 3.0),
    };
    let json = serde_json::to_value(s).unwrap();
    let m = &json["matrix_4x4"];
    // Row-major: the translation is the last column, x maps to 2·y.
    assert_eq!((m[0][3].as_f64(), m[1][3].as_f64(), m[2][3].as_f64()), (Some(1.0), Some(2.0), Some(3.0)));
    assert!((m[1][0].as_f64().unwrap() - 2.0).abs() < 1e-6, "{m}");
    assert_eq!(m[3], serde_json::json!([0.0, 0.0, 0.0, 1.0]));
    assert!(json["rotation_wxyz"].is_array() && json["rotation_matrix"].is_array() && json["scale"] == 2.0);
    let back: Similarity = serde_json::from_value(json).unwrap();
    assert_close(&back, &s, 1e-3, 1e-6, 1e-6, "round trip");
    let bad = serde_json::json!({"scale": -1.0, "rotation_wxyz": [1.0, 0.0, 0.0, 0.0], "translation": [0.0, 0.0, 0.0]});
    assert!(serde_json::from_value::<Similarity>(bad).is_err());
}

#[test]
fn umeyama_recovers_a_random_similarity_exactly_from_noiseless_points() {
    let mut r = rng(2);
    for (case, unit) in [1.0, 1.0, 1.0, 1000.0, 0.01].into_iter().enumerate() {
        let truth = random_similarity(&mut r, 180.0, (0.5, 2.0), unit, 1.0);
        let src = random_points(&mut r, 3 + case * 20);
        let dst: Vec<Vec3> = src.iter().map(|p| truth.apply(*p)).collect();
        let got = umeyama(&src, &dst).unwrap();
        assert_close(&got, &truth, 0.01, 1e-5, 2e-5 * unit * 2.0, &format!("case {case}"));
        for (s, d) in src.iter().zip(&dst) {
            assert!((got.apply(*s) - *d).length() < 1e-5 * unit * 2.0, "case {case}: {s} → {} vs {d}", got.apply(*s));
        }
    }
}

#[test]
fn umeyama_never_returns_a_reflection_and_refuses_degenerate_input() {
    let mut r = rng(3);
    let src = random_points(&mut r, 30);
    // A mirror image: the best proper rotation, not the reflection.
    let dst: Vec<Vec3> = src.iter().map(|p| Vec3::new(-p.x, p.y, p.z)).collect();
    let got = umeyama(&src, &dst).unwrap();
    assert!((got.rotation.length() - 1.0).abs() < 1e-5);
    assert!(glam::Mat3::from_quat(got.rotation).determinant() > 0.99);
    let line: Vec<Vec3> = (0..10).map(|i| Vec3::X * i as f32).collect();
    assert!(umeyama(&line, &line).is_none(), "collinear sources");
    assert!(umeyama(&src[..2], &dst[..2]).is_none(), "two pairs");
    assert!(umeyama(&src, &dst[..5]).is_none(), "length mismatch");
    assert!(umeyama(&src, &vec![Vec3::ONE; src.len()]).is_none(), "coincident destinations");
}

#[test]
fn weighted_umeyama_ignores_zero_weight_outliers() {
    let mut r = rng(4);
    let truth = random_similarity(&mut r, 60.0, (0.5, 2.0), 1.0, 1.0);
    let src = random_points(&mut r, 40);
    let mut dst: Vec<Vec3> = src.iter().map(|p| truth.apply(*p)).collect();
    let mut w = vec![1.0f32; 40];
    for i in 0..10 {
        dst[i] += random_unit(&mut r) * 0.5;
        w[i] = 0.0;
    }
    let got = umeyama_weighted(&src, &dst, Some(&w)).unwrap();
    assert_close(&got, &truth, 0.01, 1e-5, 1e-4, "weighted");
}

#[test]
fn ransac_recovers_a_similarity_with_30_percent_outliers() {
    let mut r = rng(5);
    for case in 0..5 {
        let unit = if case == 4 { 0.001 } else { 1.0 }; // src in mm, dst in metres
        let truth = random_similarity(&mut r, 180.0, (0.5, 2.0), unit, 1.0);
        let dst = random_points(&mut r, 40);
        // src → dst is `truth`, so src = truth⁻¹(dst).
        let inv = truth.inverse();
        let mut src: Vec<Vec3> = dst.iter().map(|p| inv.apply(*p)).collect();
        let outliers: Vec<usize> = (0..40).filter(|i| i % 10 < 3).collect();
        for &i in &outliers {
            src[i] = inv.apply(dst[i] + random_unit(&mut r) * r.random_range(0.05..0.3));
        }
        let cfg = RansacConfig { seed: case, ..RansacConfig::default() };
        let fit = ransac_similarity(&src, &dst, &cfg).unwrap();
        assert_close(&fit.transform, &truth, 0.01, 1e-4, 1e-4, &format!("case {case}"));
        let expected: Vec<usize> = (0..40).filter(|i| !outliers.contains(i)).collect();
        assert_eq!(fit.inliers, expected, "case {case}");
        assert!((fit.inlier_fraction - 0.7).abs() < 1e-6 && fit.rms_m < 1e-5);
        assert!(fit.samples < cfg.iterations, "adaptive stop: {} samples", fit.samples);
    }
}

#[test]
fn ransac_reports_too_few_landmarks_and_no_consensus() {
    let mut r = rng(6);
    let a = random_points(&mut r, 10);
    let b = random_points(&mut r, 10);
    let cfg = RansacConfig::default();
    assert!(matches!(ransac_similarity(&a[..2], &b[..2], &cfg), Err(FitError::TooFewLandmarks { got: 2 })));
    assert!(matches!(ransac_similarity(&a, &b[..9], &cfg), Err(FitError::LandmarkCount { input: 10, template: 9 })));
    let err = ransac_similarity(&a, &b, &cfg).unwrap_err();
    assert!(matches!(err, FitError::LandmarkConsensus { total: 10, .. }), "{err}");
    eprintln!("{err}");
    let line: Vec<Vec3> = (0..6).map(|i| Vec3::X * i as f32).collect();
    assert!(matches!(ransac_similarity(&line, &line, &cfg), Err(FitError::DegenerateLandmarks)));
}

// ---------------------------------------------------------------------------------------------
// fit_to_bust
// ---------------------------------------------------------------------------------------------

/// "Hair": a cap over the cranium (top, sides, back, down to the forehead) and a long sheet
/// down the back over the nape, the back of the neck and the upper back.
fn hair_sdf(p: Vec3) -> f32 {
    let cap = ellipsoid(p, Vec3::new(0.0, 1.80, -0.03), Vec3::new(0.118, 0.112, 0.13));
    let back = ellipsoid(p, Vec3::new(0.0, 1.62, -0.10), Vec3::new(0.125, 0.20, 0.06));
    cap.min(back)
}

/// The template: the procedural bust at 4 mm.
fn template() -> &'static Mesh {
    static T: OnceLock<Mesh> = OnceLock::new();
    T.get_or_init(|| procedural_bust(4.0))
}

/// The "LRM mesh": bust ∪ hair meshed on another grid (3 mm), so its triangles differ from
/// the template's and the scalp is gone under the hair.
fn bust_with_hair() -> &'static Mesh {
    static M: OnceLock<Mesh> = OnceLock::new();
    M.get_or_init(|| {
        let spec = GridSpec::covering(Vec3::new(-0.215, 1.41, -0.17), Vec3::new(0.215, 1.925, 0.155), 0.003, 2);
        marching_cubes(&ScalarGrid::from_fn(spec, |p| bust_sdf(p).min(hair_sdf(p))), 0.0)
    })
}

/// Fits `truth⁻¹(mesh)` and checks that the fit recovers `truth` (input → template).
fn check_fit(
    input_in_template: &Mesh,
    template: &Mesh,
    truth: &Similarity,
    cfg: &FitConfig,
    unwelded: bool,
    what: &str,
) -> FitReport {
    // The input is the template-frame mesh moved by truth⁻¹; fitting must give back truth.
    let input = moved(input_in_template, &truth.inverse());
    let input = if unwelded { soup(&input) } else { input };
    let t0 = Instant::now();
    let report = match fit_to_bust(&input, template, None, cfg) {
        Ok(r) => r,
        Err(e) => panic!("{what}: {e}"),
    };
    eprintln!(
        "{what}: {:.2}° off, scale {:+.3} %, rms {:.2} mm, overlap {:.2}, {} iterations, {:.2} s",
        report.transform.rotation_angle_deg_to(truth),
        (report.transform.scale / truth.scale - 1.0) * 100.0,
        report.rms_mm,
        report.overlap_fraction,
        report.iterations,
        t0.elapsed().as_secs_f32()
    );
    assert_eq!(report.method, FitMethod::Icp);
    // 2° and 2 % as asked; the translation within 5 mm in the template frame.
    assert_close(&report.transform, truth, 2.0, 0.02, 0.005, what);
    // Points of the input land on the template (in metres).
    let p = Vec3::new(0.05, 1.6, 0.02);
    assert!((report.transform.apply(truth.inverse().apply(p)) - p).length() < 0.005, "{what}");
    report
}

#[test]
fn fit_recovers_random_similarities_of_a_bust_with_hair() {
    let mut r = rng(7);
    let cfg = FitConfig::default();
    for case in 0..6 {
        let unit = if case >= 4 { 1.0 / 1000.0 } else { 1.0 }; // truth maps mm → m
        let truth = random_similarity(&mut r, 30.0, (0.5, 2.0), unit, 0.5);
        check_fit(bust_with_hair(), template(), &truth, &cfg, false, &format!("case {case} (unit {unit})"));
    }
}

#[test]
fn fit_recovers_the_similarity_of_an_unwelded_mesh_in_millimetres() {
    let mut r = rng(8);
    let cfg = FitConfig::default();
    for case in 0..2 {
        let truth = random_similarity(&mut r, 30.0, (0.5, 2.0), 1.0 / 1000.0, 0.5);
        check_fit(bust_with_hair(), template(), &truth, &cfg, true, &format!("unwelded case {case}"));
    }
}

/// Template points in the face, as landmark stand-ins (a detector's would be eyes, nose,
/// mouth corners, chin).
fn face_landmarks(template: &Mesh, n: usize) -> Vec<Vec3> {
    let face: Vec<Vec3> = template.vertices.iter().copied().filter(|p| p.z > 0.06 && p.y < 1.80).collect();
    (0..n).map(|i| face[i * face.len() / n]).collect()
}

#[test]
fn landmarks_give_the_start_for_any_rotation_despite_outliers_and_noise() {
    let mut r = rng(9);
    let cfg = FitConfig::default();
    let template_lm = face_landmarks(template(), 20);
    for case in 0..2 {
        // 150° about a random axis: far outside the landmark-free search.
        let mut truth = random_similarity(&mut r, 30.0, (0.5, 2.0), 1.0 / 1000.0, 0.5);
        truth.rotation = Quat::from_axis_angle(random_unit(&mut r), 150f32.to_radians());
        let to_input = truth.inverse();
        let mut input_lm: Vec<Vec3> =
            template_lm.iter().map(|p| to_input.apply(*p + random_unit(&mut r) * 0.001)).collect();
        for p in input_lm.iter_mut().take(4) {
            *p = to_input.apply(Vec3::new(0.0, 1.7, 0.0) + random_unit(&mut r) * 0.1);
        }
        let input = moved(bust_with_hair(), &to_input);
        let report = fit_to_bust(&input, template(), Some((&input_lm, &template_lm)), &cfg).unwrap();
        eprintln!(
            "landmarks case {case}: {:.2}° off, landmark rms {:?} mm, inliers {:?}",
            report.transform.rotation_angle_deg_to(&truth),
            report.landmark_rms_mm,
            report.landmarks.as_ref().map(|l| l.inliers.len())
        );
        assert_eq!(report.method, FitMethod::LandmarksIcp);
        assert_eq!(report.starts, 1);
        let lm = report.landmarks.as_ref().unwrap();
        assert!(lm.inliers.iter().all(|&i| i >= 4) && lm.inliers.len() >= 14, "{:?}", lm.inliers);
        // Noisy landmarks (1 mm) only start the ICP, which the surface then pins down.
        assert_close(&report.initial, &truth, 2.0, 0.02, 0.01, "landmark start");
        assert_close(&report.transform, &truth, 0.5, 0.005, 0.003, &format!("landmarks case {case}"));
        assert!(report.landmark_rms_mm.unwrap() < 3.0);
    }
}

#[test]
fn the_point_to_point_metric_of_the_paper_also_recovers_the_similarity() {
    let mut r = rng(10);
    let cfg = FitConfig { icp_metric: IcpMetric::PointToPoint, icp_iterations: 150, ..FitConfig::default() };
    let truth = random_similarity(&mut r, 30.0, (0.5, 2.0), 1.0, 0.5);
    check_fit(bust_with_hair(), template(), &truth, &cfg, false, "point-to-point");
}

#[test]
fn an_adaptive_trim_also_recovers_the_similarity() {
    let mut r = rng(16);
    let cfg = FitConfig { trim_fraction: 0.1, max_trim_fraction: 0.6, ..FitConfig::default() };
    let truth = random_similarity(&mut r, 30.0, (0.5, 2.0), 1.0, 0.5);
    check_fit(bust_with_hair(), template(), &truth, &cfg, false, "adaptive trim");
}

fn usc_bust() -> Option<Mesh> {
    let path = fixture("usc/head_model.obj")?;
    Some(read_mesh(&path).unwrap_or_else(|e| panic!("{e}")))
}

#[test]
fn the_usc_bust_fits_a_moved_copy_of_itself() {
    let Some(usc) = usc_bust() else { return };
    let mut r = rng(11);
    let cfg = FitConfig::default();
    for case in 0..4 {
        let unit = if case % 2 == 1 { 1.0 / 1000.0 } else { 1.0 };
        let truth = random_similarity(&mut r, 30.0, (0.5, 2.0), unit, 0.5);
        check_fit(&usc, &usc, &truth, &cfg, case == 3, &format!("usc case {case}"));
    }
}

#[test]
fn the_usc_bust_with_boolean_hair_fits_the_usc_bust() {
    let Some(usc) = usc_bust() else { return };
    let spec = GridSpec::covering(Vec3::new(-0.15, 1.40, -0.18), Vec3::new(0.15, 1.94, 0.12), 0.004, 2);
    let hair = marching_cubes(&ScalarGrid::from_fn(spec, hair_sdf), 0.0);
    let with_hair = mesh_boolean(&usc, &hair, BooleanOp::Union).unwrap();
    let mut r = rng(12);
    let cfg = FitConfig::default();
    for case in 0..2 {
        let truth = random_similarity(&mut r, 30.0, (0.5, 2.0), if case == 1 { 0.01 } else { 1.0 }, 0.5);
        check_fit(&with_hair, &usc, &truth, &cfg, false, &format!("usc with hair, case {case}"));
    }
}

/// A different body: the procedural bust (with shoulders, hair) onto the USC template (head
/// and neck only). The procedural bust copies the USC proportions, so the fit is close to
/// the moved truth, though not equal; without landmarks it finds what the landmark start
/// finds.
#[test]
fn a_different_body_fits_the_usc_template_as_it_does_from_landmarks() {
    let Some(usc) = usc_bust() else { return };
    let mut r = rng(13);
    let cfg = FitConfig::default();
    let template_lm: Vec<Vec3> = face_landmarks(&usc, 12);
    for case in 0..2 {
        let truth = random_similarity(&mut r, 30.0, (0.5, 2.0), if case == 1 { 0.001 } else { 1.0 }, 0.5);
        let input = moved(bust_with_hair(), &truth.inverse());
        let free = fit_to_bust(&input, &usc, None, &cfg).unwrap();
        let input_lm: Vec<Vec3> = template_lm.iter().map(|p| truth.inverse().apply(*p)).collect();
        let anchored = fit_to_bust(
            &input,
            &usc,
            Some((&input_lm, &template_lm)),
            &FitConfig { landmark_weight: 0.0, ..cfg.clone() },
        )
        .unwrap();
        eprintln!(
            "different body, case {case}: {:.2}° and {:+.2} % from the truth, rms {:.2} mm, overlap {:.2}",
            free.transform.rotation_angle_deg_to(&truth),
            (free.transform.scale / truth.scale - 1.0) * 100.0,
            free.rms_mm,
            free.overlap_fraction
        );
        // The objective is flat along the neck where the two bodies differ: the two fits may
        // settle a little apart. Compared where they put the head and the neck (template frame).
        let gap = |a: &Similarity, b: &Similarity| {
            [Vec3::new(0.0, 1.75, 0.0), Vec3::new(0.0, 1.62, 0.0), Vec3::new(0.0, 1.70, 0.12)]
                .iter()
                .map(|p| (a.apply(truth.inverse().apply(*p)) - b.apply(truth.inverse().apply(*p))).length())
                .fold(0.0, f32::max)
        };
        let (d_lm, d_truth) = (gap(&free.transform, &anchored.transform), gap(&free.transform, &truth));
        eprintln!("  {:.1} mm from the landmark fit, {:.1} mm from the truth", d_lm * 1e3, d_truth * 1e3);
        assert_close(
            &free.transform,
            &anchored.transform,
            2.0,
            0.015,
            f32::INFINITY,
            &format!("case {case} vs landmarks"),
        );
        assert_close(&free.transform, &truth, 5.0, 0.15, f32::INFINITY, &format!("case {case} vs truth"));
        assert!(d_lm < 0.01 && d_truth < 0.03, "case {case}");
        assert!(free.rms_mm < 6.0 && free.overlap_fraction > 0.6);
    }
}

#[test]
fn a_mesh_that_is_no_bust_is_a_poor_fit_with_a_hint() {
    let spec = GridSpec::covering(Vec3::splat(-0.2), Vec3::splat(0.2), 0.01, 2);
    let ball = marching_cubes(&ScalarGrid::from_fn(spec, |p| p.length() - 0.15), 0.0);
    let err = fit_to_bust(&ball, template(), None, &FitConfig::default()).unwrap_err();
    let message = err.to_string();
    eprintln!("{message}");
    let FitError::PoorFit { rms_mm, overlap_fraction, report, .. } = err else { panic!("{message}") };
    assert!(rms_mm > 6.0 || overlap_fraction < 0.5);
    assert_eq!((report.rms_mm, report.overlap_fraction), (rms_mm, overlap_fraction));
    // The library says what is wrong and what to try; the command-line flags are the CLI's to add.
    assert!(message.contains("landmarks") && message.contains("skip fitting"), "{message}");
    assert!(!message.contains("--"), "{message}");
}

#[test]
fn an_upside_down_bust_without_landmarks_is_a_poor_fit() {
    let truth = Similarity { rotation: Quat::from_rotation_z(std::f32::consts::PI), ..Similarity::identity() };
    let input = moved(bust_with_hair(), &truth.inverse());
    let err = fit_to_bust(&input, template(), None, &FitConfig::default()).unwrap_err();
    eprintln!("{err}");
    assert!(matches!(err, FitError::PoorFit { .. }), "{err}");
}

#[test]
fn empty_meshes_and_bad_settings_are_errors() {
    let cfg = FitConfig::default();
    let err = fit_to_bust(&Mesh::default(), template(), None, &cfg).unwrap_err();
    assert!(matches!(err, FitError::EmptyMesh { what: "input", .. }), "{err}");
    assert!(err.to_string().ends_with("the input mesh"), "{err}");
    let bad = FitConfig { trim_fraction: 1.5, ..cfg.clone() };
    assert!(matches!(
        fit_to_bust(template(), template(), None, &bad),
        Err(FitError::InvalidConfig { field: "trim_fraction", .. })
    ));
    let nowhere = FitConfig { region_below_height_fraction: 0.0, face_front_depth_fraction: 1.0, ..cfg };
    let err = fit_to_bust(template(), template(), None, &nowhere).unwrap_err();
    assert!(matches!(err, FitError::SmallRegion { .. }), "{err}");
}

#[test]
fn the_config_reads_partial_json_and_refuses_unknown_fields() {
    let cfg: FitConfig = serde_json::from_str(r#"{"inlier_mm": 5.0, "icp_metric": "point_to_point"}"#).unwrap();
    assert_eq!(cfg, FitConfig { inlier_mm: 5.0, icp_metric: IcpMetric::PointToPoint, ..FitConfig::default() });
    let back: FitConfig = serde_json::from_str(&serde_json::to_string(&FitConfig::default()).unwrap()).unwrap();
    assert_eq!(back, FitConfig::default());
    assert_eq!(FitConfig::default().max_rotation_deg, 30.0);
    assert!(serde_json::from_str::<FitConfig>(r#"{"inlier_m": 5.0}"#).is_err());
}

#[test]
fn the_report_serialises_for_report_json() {
    let mut r = rng(14);
    let truth = random_similarity(&mut r, 20.0, (0.8, 1.2), 1.0, 0.2);
    let report =
        fit_to_bust(&moved(bust_with_hair(), &truth.inverse()), template(), None, &FitConfig::default()).unwrap();
    let json = serde_json::to_value(&report).unwrap();
    for key in
        ["transform", "initial", "rms_mm", "overlap_fraction", "iterations", "region_points", "method", "input_weld"]
    {
        assert!(json.get(key).is_some(), "{key} missing in {json}");
    }
    assert_eq!(json["method"], "icp");
    assert_eq!(json["transform"]["matrix_4x4"].as_array().map(Vec::len), Some(4));
}

/// The brief's budget: well under 5 s for a 300 k-face input (on 2 cores). The bound here
/// is loose, for loaded machines; the time is printed.
#[test]
fn fitting_a_300k_face_input_takes_seconds() {
    let spec = GridSpec::covering(Vec3::new(-0.215, 1.41, -0.17), Vec3::new(0.215, 1.925, 0.155), 0.0021, 2);
    let big = marching_cubes(&ScalarGrid::from_fn(spec, |p| bust_sdf(p).min(hair_sdf(p))), 0.0);
    let truth = random_similarity(&mut rng(15), 30.0, (0.5, 2.0), 1.0 / 1000.0, 0.5);
    let input = soup(&moved(&big, &truth.inverse()));
    let t0 = Instant::now();
    let report = fit_to_bust(&input, template(), None, &FitConfig::default()).unwrap();
    let secs = t0.elapsed().as_secs_f32();
    eprintln!("{} faces (unwelded, {} vertices): fitted in {secs:.2} s", input.faces.len(), input.vertices.len());
    assert!(big.faces.len() > 300_000, "{} faces", big.faces.len());
    assert_close(&report.transform, &truth, 2.0, 0.02, 0.005, "300k faces");
    assert!(secs < 20.0, "{secs} s");
}

// ---------------------------------------------------------------------------------------------
// A synthetic inference case: the procedural bust under procedural hair
// ---------------------------------------------------------------------------------------------

/// What `hairtool case` makes of a hairstyle, built here: a procedural hairstyle of `style`
/// grown on the procedural bust, its strands voxelised (4 mm), closed, filled and thickened by
/// `thicken_voxels` so that the hair volume lies on the body where the strands rest on it (the
/// body there is hidden, as under real hair), meshed and united with the bust meshed at 3 mm
/// (so its triangles differ from the 4 mm template's).
fn bust_under_hair(style: Style, seed: u64, thicken_voxels: usize) -> Mesh {
    let bust = procedural_bust(3.0);
    let roots = sample_roots(&bust, 4000, seed, is_scalp);
    let hair = generate(&GenerateParams::new(style, seed), &roots, &AnalyticCollider(bust_sdf));
    let voxel = 0.004;
    let (lo, hi) = (Vec3::new(-0.32, 1.05, -0.32), Vec3::new(0.32, 2.05, 0.32));
    let dims = ((hi - lo) / voxel).to_array().map(|d| d.ceil() as usize + 1);
    let mut grid = VoxelGrid::new(lo, voxel, dims);
    for strand in hair.strands() {
        for w in strand.windows(2) {
            let steps = ((w[1] - w[0]).length() / (0.4 * voxel)).ceil().max(1.0) as usize;
            for s in 0..steps {
                grid.insert_point(w[0].lerp(w[1], s as f32 / steps as f32));
            }
        }
        if let Some(p) = strand.last() {
            grid.insert_point(*p);
        }
    }
    let solid = grid.close(2).fill_holes().dilate(thicken_voxels);
    let hair_mesh = marching_cubes(&solid.to_field(), 0.0);
    mesh_boolean(&bust, &hair_mesh, BooleanOp::Union).unwrap()
}

/// Fits `bust_under_hair` moved by random similarities like `hairtool case` draws them
/// (rotation ≤ 30°, scale 0.8–1.25, some in millimetres) and checks 2° and 2 %; the hair
/// must hide at least `min_hidden` of the body region (else the case tests nothing).
fn check_under_hair(mesh: &Mesh, seed: u64, cases: usize, min_hidden: f32, what: &str) {
    let mut r = rng(seed);
    let cfg = FitConfig::default();
    for case in 0..cases {
        let unit = if case == 1 { 1.0 / 1000.0 } else { 1.0 };
        let truth = random_similarity(&mut r, 30.0, (0.8, 1.25), unit, 0.2);
        let report = check_fit(mesh, template(), &truth, &cfg, false, &format!("{what}, case {case}"));
        assert!(report.hidden_fraction >= min_hidden, "{what}, case {case}: {} hidden", report.hidden_fraction);
    }
}

/// The cases the product makes (the body hidden under long curly hair over the shoulders,
/// the neck and the back of the head) used to lock onto the hair volume: a template shrunk
/// to half its size finds surface everywhere inside curls.
#[test]
fn fit_recovers_random_similarities_of_a_bust_under_curly_hair() {
    let t0 = Instant::now();
    let mesh = bust_under_hair(Style::Curly, 1, 5);
    eprintln!("bust under curly hair: {} faces, {:.2} s", mesh.faces.len(), t0.elapsed().as_secs_f32());
    check_under_hair(&mesh, 21, 3, 0.25, "curly");
    // Inside-out (faces wound inwards, as some exporters write them): inside and outside
    // matter to the fit.
    let mut inverted = mesh;
    flip_faces(&mut inverted);
    check_under_hair(&inverted, 23, 1, 0.25, "curly, inside out");
}

/// Thick wavy hair hiding more than half of the body region (the face's sides included).
#[test]
fn fit_recovers_a_bust_with_more_than_half_its_body_region_under_hair() {
    let mesh = bust_under_hair(Style::Wavy, 4, 8);
    check_under_hair(&mesh, 22, 2, 0.45, "wavy");
}
