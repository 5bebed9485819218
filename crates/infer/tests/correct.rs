//! Surface-guided correction (Algorithm 1) against a sphere: analytic distances and normals.

use glam::Vec3;
use hairtool_geometry::grid::{GridSpec, ScalarGrid};
use hairtool_geometry::marching_cubes::marching_cubes;
use hairtool_geometry::sdf::MeshSdf;
use hairtool_infer::correct::{correct_field, correct_orientation, CorrectionConfig};
use hairtool_infer::Field;
use rand::{Rng, SeedableRng};

const R: f32 = 0.1;

fn sphere_sdf() -> MeshSdf {
    let spec = GridSpec::covering(Vec3::splat(-R - 0.005), Vec3::splat(R + 0.005), 0.0015, 2);
    let mesh = marching_cubes(&ScalarGrid::from_fn(spec, |p| p.length() - R), 0.0);
    MeshSdf::new(&mesh).expect("sphere mesh")
}

fn random_unit(rng: &mut impl Rng) -> Vec3 {
    loop {
        let v = Vec3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
        let l = v.length();
        if l > 0.1 && l <= 1.0 {
            return v / l;
        }
    }
}

/// Hair samples of random orientation in the shell r ∈ [75, 125] mm (both sides of the
/// sphere), plus a few non-hair samples; a 2.5 mm grid.
fn random_field(seed: u64) -> Field {
    let grid = GridSpec::covering(Vec3::splat(-0.13), Vec3::splat(0.13), 0.0025, 0);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut samples = Vec::new();
    for idx in 0..grid.len() {
        let [i, j, k] = grid.unindex(idx);
        let r = grid.node_position(i, j, k).length();
        if (0.075..=0.125).contains(&r) {
            let hair = rng.random::<f32>() > 0.05;
            samples.push((idx as u32, random_unit(&mut rng), hair));
        }
    }
    Field::new(grid, samples)
}

#[test]
fn blend_weight_spans_the_papers_range() {
    let cfg = CorrectionConfig::default();
    assert_eq!(cfg.epsilon_mm, 16.0);
    assert!((cfg.blend_weight(0.0) - 1.0).abs() < 1e-6);
    assert!((cfg.blend_weight(0.016) - 0.1).abs() < 1e-5);
    assert_eq!(cfg.blend_weight(0.0161), 0.0);
    let mut last = 1.0;
    for k in 0..=160 {
        let w = cfg.blend_weight(k as f32 * 0.0001);
        assert!((0.1 - 1e-5..=1.0).contains(&w) && w <= last, "w({k}) = {w}");
        last = w;
    }
    // On the surface the projection is complete; at ε_d the original keeps 90 %.
    let o = Vec3::new(0.6, 0.8, 0.0);
    let on = correct_orientation(o, Vec3::Y, 0.0, &cfg).expect("tangent");
    assert!((on - Vec3::X).length() < 1e-6);
    let far = correct_orientation(o, Vec3::Y, 0.016, &cfg).expect("tangent");
    let expect = (0.1 * Vec3::X + 0.9 * o).normalize();
    assert!((far - expect).length() < 1e-5);
    assert!(correct_orientation(Vec3::Y, Vec3::Y, 0.0, &cfg).is_none());
}

#[test]
fn sphere_field_becomes_tangent_at_the_surface_and_is_untouched_beyond_epsilon() {
    let cfg = CorrectionConfig::default();
    let sdf = sphere_sdf();
    let before = random_field(7);
    let mut field = before.clone();
    let t = std::time::Instant::now();
    let report = correct_field(&mut field, &sdf, &cfg);
    eprintln!("correct_field: {} samples in {:.2?}: {report:?}", field.len(), t.elapsed());

    let eps = cfg.epsilon_mm / 1000.0;
    let alpha = cfg.alpha_per_m();
    let (mut on_surface, mut beyond, mut blended, mut expected_within) = (0, 0, 0, 0);
    let mut angle_sum = 0.0f64;
    let (mut max_err, mut max_w_err) = (0.0f32, 0.0f32);
    let (mut err_sum, mut err_n) = (0.0f64, 0usize);
    for i in 0..field.len() {
        let (o0, o1) = (before.orientation[i], field.orientation[i]);
        if !before.hair[i] {
            assert_eq!(o1, Vec3::ZERO);
            assert!(!field.hair[i]);
            continue;
        }
        let p = field.position(i);
        let d = (p.length() - R).abs(); // the mesh is within ~0.01 mm of the sphere
        let n = p / p.length();
        if d < eps - 2e-4 {
            expected_within += 1;
        }
        if d > eps + 2e-4 {
            // Beyond ε_d: bit for bit unchanged.
            assert_eq!(o0, o1, "sample {i} at d = {d} changed");
            beyond += 1;
            continue;
        }
        if d > eps - 2e-4 {
            continue; // the faceted mesh decides on which side of ε_d these are
        }
        assert!((o1.length() - 1.0).abs() < 1e-5);
        angle_sum += o0.dot(o1).clamp(-1.0, 1.0).acos().to_degrees() as f64;
        if d < 5e-5 {
            assert!(o1.dot(n).abs() < 0.05, "sample {i} at d = {d}: |o·n| = {}", o1.dot(n).abs());
            on_surface += 1;
        }
        // The oracle: Algorithm 1 with the sphere's analytic distance and normal. The mesh is
        // faceted (its normals are off by a fraction of a degree), and the projection divides
        // that error by |o − (o·n)n|: compare where that is not small.
        let t0 = (o0 - o0.dot(n) * n).length();
        if t0 > 0.3 {
            let expected = correct_orientation(o0, n, d, &cfg).expect("not along the normal");
            let err = o1.dot(expected).clamp(-1.0, 1.0).acos().to_degrees();
            max_err = max_err.max(err);
            err_sum += err as f64;
            err_n += 1;
            // A normal off by δ moves o_proj by about δ/|t|: the facets are within 0.5°.
            assert!(err * t0 < 0.5, "sample {i} at d = {d}: {err}° from the analytic correction");
        }
        // The normal component shrinks and keeps its sign (the blend never flips it).
        assert!(o1.dot(n) * o0.dot(n) >= -1e-3 && o1.dot(n).abs() <= o0.dot(n).abs() + 0.01);
        // Recover the blend weight from the result where that is well conditioned:
        // o1 ∝ (w/|t| + 1 − w) t + (1 − w)(o0·n) n.
        let on0 = o0.dot(n).abs();
        if on0 > 0.3 && t0 > 0.3 && d > 0.004 {
            let rho = o1.dot(n).abs() / (o1 - o1.dot(n) * n).length();
            let w = (on0 - rho * t0) / (rho * (1.0 - t0) + on0);
            assert!((0.1 - 0.01..=1.0 + 0.01).contains(&w), "sample {i}: w = {w}");
            let w_expected = 1.0 / (1.0 + alpha * d);
            max_w_err = max_w_err.max((w - w_expected).abs());
            blended += 1;
        }
    }
    eprintln!("max error {max_err}°, mean {}, max w error {max_w_err}", err_sum / err_n as f64);
    assert!(max_w_err < 0.02);
    assert!(err_sum / (err_n as f64) < 0.2);
    eprintln!("on surface {on_surface}, blended {blended}, beyond {beyond}, expected within {expected_within}");
    assert!(on_surface > 100, "too few samples at the surface: {on_surface}");
    assert!(beyond > 1000 && blended > 1000, "{beyond} {blended}");
    assert!(report.within_epsilon >= expected_within && report.within_epsilon < expected_within + expected_within / 20);
    assert_eq!(report.hair_samples, before.hair_count());
    let mean = angle_sum / expected_within as f64;
    assert!((report.mean_angle_change_deg as f64 - mean).abs() < 1.0, "{} vs {mean}", report.mean_angle_change_deg);
    assert!(report.mean_distance_mm > 0.0 && report.mean_distance_mm < cfg.epsilon_mm);
}

#[test]
fn corrected_field_is_idempotent_at_the_surface() {
    // Applying the correction twice leaves on-surface samples tangent and never moves a
    // tangent sample: a tangent orientation has no normal component to remove.
    let sdf = sphere_sdf();
    let cfg = CorrectionConfig::default();
    let mut field = random_field(11);
    correct_field(&mut field, &sdf, &cfg);
    let once = field.clone();
    correct_field(&mut field, &sdf, &cfg);
    for i in 0..field.len() {
        let d = (field.position(i).length() - R).abs();
        if field.hair[i] && d < 5e-5 {
            assert!((field.orientation[i] - once.orientation[i]).length() < 0.05);
        }
    }
}

#[test]
fn empty_field_and_zero_epsilon() {
    let sdf = sphere_sdf();
    let grid = GridSpec { origin: Vec3::ZERO, cell_m: 0.01, dims: [2, 2, 2] };
    let mut empty = Field::new(grid, Vec::new());
    let report = correct_field(&mut empty, &sdf, &CorrectionConfig::default());
    assert_eq!(report.within_epsilon, 0);
    let mut field = random_field(3);
    let before = field.clone();
    let report = correct_field(&mut field, &sdf, &CorrectionConfig { epsilon_mm: 0.0, w_min: 0.1 });
    assert_eq!(report.within_epsilon, 0);
    assert_eq!(field.orientation, before.orientation);
}
