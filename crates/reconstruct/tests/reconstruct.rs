//! The reconstruction library on in-memory inputs (a synthetic case, a tiny untrained model:
//! what is checked here does not depend on training): the fit recovers the case's similarity,
//! strokes, landmarks and roots are used, the writer's files and report agree with the
//! returned reconstruction, and bad inputs are refused with the reason.

#![allow(clippy::unwrap_used)]

use glam::{Vec2, Vec3};
use hairtool_doae::burn::tensor::Device;
use hairtool_doae::DoaeConfig;
use hairtool_geometry::bust::{bust_sdf, is_scalp, sample_roots};
use hairtool_geometry::bust_file::load_bust;
use hairtool_geometry::Mesh;
use hairtool_infer::lift::{Stroke, Strokes};
use hairtool_procedural::{generate, AnalyticCollider, GenerateParams, Style};
use hairtool_reconstruct::case::{hair_surface, synthetic_case, CaseOptions, SyntheticCase};
use hairtool_reconstruct::{
    write_outputs, InferConfig, InferReport, Landmarks, OutputOptions, ReconstructError, Reconstructor, TrainedModel,
};
use hairtool_strands::{read_strands, ReadOptions};

fn config() -> InferConfig {
    let mut c = InferConfig::default();
    c.optimise.iterations = 3;
    c.optimise.sdf_pool = 5000;
    c.field_cell_mm = 10.0;
    c.roots = 300;
    c.extract.roots = 300;
    c.preview_px = 64;
    c
}

fn case(bust: &Mesh, cfg: &InferConfig) -> SyntheticCase {
    let roots = sample_roots(bust, 400, 1, is_scalp);
    let hair = generate(&GenerateParams::new(Style::Wavy, 1), &roots, &AnalyticCollider(bust_sdf));
    let surface = hair_surface(&hair, bust, &cfg.synth).unwrap();
    synthetic_case(&hair, &surface, bust, &CaseOptions { size_px: 128, seed: 4, ..CaseOptions::default() }).unwrap()
}

#[test]
fn in_memory_reconstruction_fits_writes_and_refuses_bad_inputs() {
    let bust = load_bust(None).unwrap();
    let mut cfg = config();
    let case = case(&bust, &cfg);
    let device = Device::flex();
    // The model made on the plain device; the reconstructor forks it to autodiff itself.
    let model = TrainedModel::untrained(DoaeConfig::tiny(), &device, 0);

    // Landmarks (template points and where the similarity put them), strokes, given roots.
    let template: Vec<Vec3> = sample_roots(&bust, 5, 2, |_| true).positions;
    let moved = case.truth_record.lrm_from_bust;
    let mut inputs = case.inputs.clone();
    inputs.landmarks = Some(Landmarks { mesh: template.iter().map(|&p| moved.apply(p)).collect(), template });
    let c = inputs.labels.camera;
    inputs.strokes = Some(Strokes {
        strokes: vec![Stroke {
            camera: c,
            points: vec![Vec2::new(60.0, 30.0), Vec2::new(62.0, 50.0), Vec2::new(64.0, 70.0)],
        }],
    });
    let roots = sample_roots(&bust, 250, 7, is_scalp).positions;
    inputs.roots = Some(roots.clone());
    cfg.refine = true;
    let rec = Reconstructor::new(model.clone(), &device, bust.clone(), cfg.clone()).unwrap();
    let result = rec.run(&inputs).unwrap();
    let report = &result.report;

    let (found, want) = (result.transform, case.truth_record.bust_from_lrm);
    assert!((found.scale / want.scale - 1.0).abs() < 0.02, "scale {} vs {}", found.scale, want.scale);
    assert!(found.rotation_angle_deg_to(&want) < 2.0, "{found:?} vs {want:?}");
    assert!(report.fit.as_ref().is_some_and(|f| f.landmarks.is_some()), "the landmarks were used");
    assert!(report.lift.stroke_points.is_some_and(|n| n > 0), "{:?}", report.lift);
    assert_eq!(report.first.optimise.steps, 3);
    assert_eq!(report.first.extraction.roots_used, roots.len(), "the given roots are used");
    assert_eq!(report.strands, result.strands.num_strands());
    assert_eq!(report.output_pass().strands, result.strands.num_strands());
    assert!(report.inputs.mesh.is_none() && report.inputs.checkpoint.is_none(), "made in memory");

    // The writer: every file, and a report.json equal to the returned report plus the outputs.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let written =
        write_outputs(&out, &result, &OutputOptions { labels: &inputs.labels, bust: &bust, preview_px: 64 }).unwrap();
    for f in &written.outputs {
        assert!(out.join(f).is_file(), "{f}");
    }
    assert!(written.outputs.iter().any(|f| f == "field.h5") && written.outputs.iter().any(|f| f == "maps.png"));
    let back: InferReport = serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    // (serde_json reads floats back to within an ulp, so the typed fields are compared.)
    assert_eq!(back.outputs, written.outputs);
    assert_eq!(back.stages.last().map(|s| s.stage.as_str()), Some("outputs"));
    let stage_names = |r: &InferReport| r.stages.iter().map(|s| s.stage.clone()).collect::<Vec<_>>();
    assert_eq!(stage_names(&back)[..stage_names(report).len()], stage_names(report)[..]);
    assert_eq!((back.strands, back.refinement_kept, back.lift), (report.strands, report.refinement_kept, report.lift));
    assert_eq!(back.first.extraction.segments, report.first.extraction.segments);
    assert_eq!(back.config, report.config);
    assert!((back.image_agreement.iou - report.image_agreement.iou).abs() < 1e-12);
    let (strands, _) = read_strands(&out.join("strands.data"), &ReadOptions::default()).unwrap();
    assert_eq!(strands.num_strands(), back.strands);
    let field = hairtool_dataset::read_field(&out.join("field.h5")).unwrap();
    assert_eq!(field.points.len(), result.field.len());

    // Bad inputs, each refused with its reason before any optimisation.
    let rec = Reconstructor::new(model, &device, bust, config()).unwrap();
    let mut bad = case.inputs.clone();
    bad.mesh.faces.clear();
    assert!(matches!(rec.run(&bad), Err(ReconstructError::Invalid(w)) if w.contains("no faces")));
    let mut bad = case.inputs.clone();
    bad.labels.mask = hairtool_render::Mask::new(64, 64);
    let e = rec.run(&bad).err().unwrap().to_string();
    assert!(e.contains("the mask is 64×64 but the strand map is 128×128"), "{e}");
    let mut bad = case.inputs.clone();
    bad.labels.mask = hairtool_render::Mask::new(128, 128);
    let e = rec.run(&bad).err().unwrap().to_string();
    assert!(e.contains("the mask has no hair pixel"), "{e}");
    let mut bad = case.inputs.clone();
    bad.labels.map.hair = hairtool_render::Mask::new(128, 128);
    let e = rec.run(&bad).err().unwrap().to_string();
    assert!(e.contains("the strand map has no hair pixel"), "{e}");
    let mut bad = case.inputs.clone();
    for v in &mut bad.mesh.vertices {
        *v += Vec3::new(5.0, 0.0, 0.0); // five metres to the side of what the camera sees
    }
    let e = rec.run(&bad).err().unwrap().to_string();
    assert!(e.contains("the camera sees none of the mesh"), "{e}");
    // A mask whose only hair pixel is off the mesh: reconstructed, with a warning.
    let mut corner = case.inputs.clone();
    corner.labels.mask = hairtool_render::Mask::from_fn(128, 128, |x, y| x == 0 && y == 0);
    let warned = rec.run(&corner).unwrap();
    assert!(
        warned.report.warnings.iter().any(|w| w.contains("no hair pixel of the mask")),
        "{:?}",
        warned.report.warnings
    );
    let mut bad = case.inputs.clone();
    bad.roots = Some(Vec::new());
    assert!(rec.run(&bad).err().unwrap().to_string().contains("no scalp roots"));
    let mut bad = case.inputs.clone();
    bad.landmarks = Some(Landmarks { mesh: vec![Vec3::ZERO; 2], template: vec![Vec3::ZERO; 2] });
    assert!(rec.run(&bad).err().unwrap().to_string().contains("≥ 3 pairs"));

    // With `clean`, the output is cleaned against the bust: no point but a root inside it.
    let bust = load_bust(None).unwrap();
    let sdf = hairtool_geometry::sdf::MeshSdf::new(&bust).unwrap();
    let cleaning = Reconstructor::new(TrainedModel::untrained(DoaeConfig::tiny(), &device, 0), &device, bust, {
        let mut c = config();
        c.clean = true;
        c.refine = false;
        c
    })
    .unwrap();
    let cleaned = cleaning.run(&case.inputs).unwrap();
    let r = cleaned.report.cleaning.expect("a cleaning report");
    assert_eq!((r.strands_out, cleaned.report.strands), (cleaned.strands.num_strands(), cleaned.strands.num_strands()));
    for s in cleaned.strands.strands() {
        assert!(s[1..].iter().all(|p| sdf.signed_distance(*p) >= -1e-4), "a point inside the bust");
    }
}
