//! The reconstruction pipeline (SPEC §4) on in-memory inputs.
//!
//! 1. **fit** — the similarity `T` taking the input mesh into the template bust frame
//!    ([`hairtool_infer::fit`]); [`FitMode::None`] keeps the input's frame.
//! 2. **lift** — the input mesh rasterised under the input camera *in its own frame*, the
//!    strand map (and strokes) lifted onto it ([`hairtool_infer::lift`]), then moved by `T`.
//! 3. **surface** — the fitted mesh closed if open and united with the bust.
//! 4. **optimise** — the latent code from the mean latent ([`hairtool_doae::optimise`]).
//! 5. **field** — decoded inside Ω; **correct** — Algorithm 1; **extract** — strands from the
//!    scalp roots.
//! 6. **refine** — the strands encoded again, optimised from that code with the same budget,
//!    field, correction and extraction again; kept only if it ends at a lower loss.
//! 7. **agreement** — Table 2 of the output (and of the first pass) under the input view.

use std::sync::OnceLock;
use std::time::Instant;

use glam::Vec3;
use hairtool_doae::burn::module::Module;
use hairtool_doae::burn::tensor::{Device, Tensor};
use hairtool_doae::loss::LossValues;
use hairtool_doae::{optimise_latent, Doae, FitTargets, OptimiseLog};
use hairtool_geometry::bust::{is_scalp, sample_roots};
use hairtool_geometry::grid::GridSpec;
use hairtool_geometry::sdf::MeshSdf;
use hairtool_geometry::weld::{weld, WeldTolerance};
use hairtool_geometry::Mesh;
use hairtool_infer::agreement::{image_agreement, ImageAgreement};
use hairtool_infer::correct::correct_field;
use hairtool_infer::extract::extract_strands;
use hairtool_infer::fit::{fit_to_bust, Similarity};
use hairtool_infer::omega::omega_nodes;
use hairtool_infer::oracle::oracle_field;
use hairtool_infer::surface::prepare_surface;
use hairtool_infer::targets::{Observations, SdfPool};
use hairtool_infer::Field;
use hairtool_render::OrientationMap;
use hairtool_strands::hairstyle::Hairstyle;
use hairtool_synth::pipeline::Shared;
use indicatif::{ProgressBar, ProgressStyle};

use crate::config::{FitMode, InferConfig};
use crate::error::{ReconstructError, Result};
use crate::inputs::{Inputs, Labels};
use crate::model::{decode_field, encode_strands, TrainedModel};
use crate::report::{DecodeReport, InferReport, InputRecord, LiftCounts, PassReport, StageTime};

/// Grids larger than this are refused (a wrong unit or a huge mesh), before any memory goes.
const MAX_FIELD_NODES: usize = 60_000_000;

/// A reconstructor: a trained model on a device, a template bust and the settings. Make it
/// once, run it on many inputs.
pub struct Reconstructor {
    /// Frozen, on the autodiff device (the latent optimisation).
    model: Doae,
    /// The same weights without autodiff (decoding, encoding).
    plain: Doae,
    trained: TrainedModel,
    device: Device,
    autodiff: Device,
    bust: Mesh,
    bust_sdf: MeshSdf,
    bust_path: Option<std::path::PathBuf>,
    /// The bust prepared for synthesis (the refinement's encoder input), made on first use.
    shared: OnceLock<Shared>,
    config: InferConfig,
    progress: bool,
}

/// What a reconstruction returns.
pub struct Reconstruction {
    /// The output strands, in the bust frame (metres, root → tip).
    pub strands: Hairstyle,
    /// The first pass's strands, when a refinement ran (kept or not).
    pub before_refinement: Option<Hairstyle>,
    /// The corrected field the output strands were extracted from.
    pub field: Field,
    /// The output strands' orientation map rendered under the input camera (Table 2).
    pub rendered_map: OrientationMap,
    /// Input frame → bust frame (the report's `transform`).
    pub transform: Similarity,
    pub report: InferReport,
}

/// A stage timer with a spinner.
struct Stages {
    times: Vec<StageTime>,
    progress: bool,
}

impl Stages {
    fn run<T>(&mut self, name: &str, f: impl FnOnce(&ProgressBar) -> Result<T>) -> Result<T> {
        let bar = if self.progress { ProgressBar::new_spinner() } else { ProgressBar::hidden() };
        if let Ok(style) = ProgressStyle::with_template("{spinner} {prefix:>9} {elapsed:>4} {wide_msg}") {
            bar.set_style(style);
        }
        bar.set_prefix(name.to_string());
        bar.enable_steady_tick(std::time::Duration::from_millis(200));
        let t = Instant::now();
        let out = f(&bar);
        let seconds = t.elapsed().as_secs_f64();
        bar.finish_with_message(format!("{seconds:.1} s"));
        self.times.push(StageTime { stage: name.to_string(), seconds });
        out
    }
}

fn loss_message(step: usize, total: usize, v: &LossValues) -> String {
    format!(
        "step {}/{total}: loss {:.3e} (sdf {:.2e} ori {:.2e} cls {:.2e})",
        step + 1,
        v.total,
        v.sdf,
        v.orientation,
        v.class
    )
}

/// Whether the refined pass replaces the first: both minimise the same objective on the same
/// targets, so the refined code is kept only when it reached a lower (or equal) loss, compared
/// by [`OptimiseLog::tail_loss`].
pub fn keep_refinement(first: &OptimiseLog, refined: &OptimiseLog) -> bool {
    refined.tail_loss() <= first.tail_loss()
}

/// One pass's products.
struct Pass {
    strands: Hairstyle,
    field: Field,
    report: PassReport,
}

/// The output of the passes: which strands and field are written, and the report fields that
/// say so.
struct Settled {
    strands: Hairstyle,
    field: Field,
    before: Option<Hairstyle>,
    first: PassReport,
    refined: Option<PassReport>,
    kept: Option<bool>,
    warning: Option<String>,
}

/// Chooses between the first pass and the refinement by [`keep_refinement`].
fn settle(first: Pass, refined: Option<Pass>) -> Settled {
    let Some(r) = refined else {
        return Settled {
            strands: first.strands,
            field: first.field,
            before: None,
            first: first.report,
            refined: None,
            kept: None,
            warning: None,
        };
    };
    if keep_refinement(&first.report.optimise, &r.report.optimise) {
        Settled {
            strands: r.strands,
            field: r.field,
            before: Some(first.strands),
            first: first.report,
            refined: Some(r.report),
            kept: Some(true),
            warning: None,
        }
    } else {
        let warning = format!(
            "the refinement ended at a higher loss ({:.4e} > {:.4e}): the first pass's strands are kept",
            r.report.optimise.tail_loss(),
            first.report.optimise.tail_loss()
        );
        Settled {
            before: Some(first.strands.clone()),
            strands: first.strands,
            field: first.field,
            first: first.report,
            refined: Some(r.report),
            kept: Some(false),
            warning: Some(warning),
        }
    }
}

/// Refuses a camera that sees none of the mesh (both in the input's frame): a wrong camera
/// file or frame would otherwise lift nothing and reconstruct from the mesh alone.
fn check_in_view(mesh: &Mesh, labels: &Labels) -> Result<()> {
    let (w, h) = (labels.camera.width as f32, labels.camera.height as f32);
    let seen = mesh
        .vertices
        .iter()
        .any(|&v| labels.camera.project(v).is_some_and(|(px, _)| px.x >= 0.0 && px.y >= 0.0 && px.x < w && px.y < h));
    if seen {
        Ok(())
    } else {
        Err(ReconstructError::Invalid(
            "the camera sees none of the mesh: is the camera in the mesh's frame (and units)?".into(),
        ))
    }
}

/// Whether `mesh`'s box overlaps the bust's (it is plausibly in the bust frame already).
fn in_bust_box(mesh: &Mesh, bust: &Mesh) -> bool {
    match (mesh.bounds(), bust.bounds()) {
        (Some((a0, a1)), Some((b0, b1))) => {
            let ext = (b1 - b0).max_element();
            a0.cmple(b1 + Vec3::splat(ext)).all()
                && a1.cmpge(b0 - Vec3::splat(ext)).all()
                && (a1 - a0).max_element() < 4.0 * ext
        }
        _ => false,
    }
}

/// What every pass shares.
struct PassContext<'a> {
    pool: &'a SdfPool,
    observations: &'a Observations,
    input_sdf: &'a MeshSdf,
    spec: GridSpec,
    omega: &'a [u32],
    omega_seconds: f64,
    roots: &'a [Vec3],
}

impl Reconstructor {
    /// A reconstructor for `trained` on `device` (any backend: `Device::flex()`, a GPU device
    /// of a build with the `wgpu` or `cuda` feature), with the template `bust` (closed; see
    /// [`hairtool_geometry::bust_file::load_bust`]) and `config`.
    pub fn new(trained: TrainedModel, device: &Device, bust: Mesh, config: InferConfig) -> Result<Self> {
        let autodiff = device.clone().autodiff();
        let model = trained.model.clone().fork(&autodiff).frozen();
        let plain = model.valid();
        let bust_sdf = MeshSdf::new(&bust).map_err(ReconstructError::BustIndex)?;
        Ok(Self {
            model,
            plain,
            trained,
            device: device.clone(),
            autodiff,
            bust,
            bust_sdf,
            bust_path: None,
            shared: OnceLock::new(),
            config,
            progress: false,
        })
    }

    /// Shows a spinner per stage (off by default).
    pub fn with_progress(mut self, progress: bool) -> Self {
        self.progress = progress;
        self
    }

    /// Names the bust's file in the report.
    pub fn with_bust_path(mut self, path: Option<std::path::PathBuf>) -> Self {
        self.bust_path = path;
        self
    }

    pub fn config(&self) -> &InferConfig {
        &self.config
    }

    pub fn bust(&self) -> &Mesh {
        &self.bust
    }

    /// Reconstructs strands from `inputs` (see the module docs).
    pub fn run(&self, inputs: &Inputs) -> Result<Reconstruction> {
        let started = Instant::now();
        let cfg = &self.config;
        let mut stages = Stages { times: Vec::new(), progress: self.progress };
        let mut warnings = Vec::new();
        if inputs.mesh.faces.is_empty() {
            return Err(ReconstructError::Invalid("the input mesh has no faces".into()));
        }
        inputs.labels.check()?;
        if let Some(l) = &inputs.landmarks {
            l.check().map_err(ReconstructError::Invalid)?;
        }
        let labels = &inputs.labels;
        let mut mesh = inputs.mesh.clone();
        weld(&mut mesh, WeldTolerance::default());
        check_in_view(&mesh, labels)?;

        // 1. Fit.
        let (fit, transform) = stages.run("fit", |_| {
            if cfg.fit_mode == FitMode::None {
                return Ok((None, Similarity::identity()));
            }
            let lm = inputs.landmarks.as_ref().map(|l| (l.mesh.as_slice(), l.template.as_slice()));
            match fit_to_bust(&mesh, &self.bust, lm, &cfg.fit) {
                Ok(r) => {
                    let t = r.transform;
                    Ok((Some(r), t))
                }
                Err(e) if cfg.fit_mode == FitMode::Auto && in_bust_box(&mesh, &self.bust) => {
                    warnings.push(format!(
                        "fitting failed ({e}); the mesh already lies around the bust, kept in its own frame"
                    ));
                    Ok((None, Similarity::identity()))
                }
                Err(e) => Err(e.into()),
            }
        })?;

        // 2. Lift (in the input's frame), then into the bust frame.
        let (observations, lift) = stages.run("lift", |_| {
            let lifted = hairtool_infer::lift::lift(
                &mesh,
                &labels.camera,
                &labels.map,
                &labels.mask,
                (labels.map.body.count() > 0).then_some(&labels.map.body),
                &cfg.lift,
            )
            .map_err(|cause| ReconstructError::Lift { what: "lifting the strand map onto the mesh", cause })?;
            let mut counts = LiftCounts {
                hair_points: lifted.hair_points.len(),
                label_points: lifted.label_points.len(),
                stroke_points: None,
            };
            let mut obs = Observations {
                orientation_weights: vec![1.0; lifted.hair_points.len()],
                orientation_points: lifted.hair_points,
                orientations: lifted.hair_orientations,
                label_points: lifted.label_points,
                label_is_hair: lifted.label_is_hair,
            };
            if let Some(strokes) = &inputs.strokes {
                let s = hairtool_infer::lift::lift_strokes(&mesh, strokes, &cfg.lift)
                    .map_err(|cause| ReconstructError::Lift { what: "lifting the strokes", cause })?;
                counts.stroke_points = Some(s.hair_points.len());
                obs.orientation_points.extend(&s.hair_points);
                obs.orientations.extend(&s.hair_orientations);
                obs.orientation_weights.extend(std::iter::repeat_n(cfg.stroke_weight, s.hair_points.len()));
            }
            if cfg.use_labels && obs.orientation_points.is_empty() {
                warnings.push(
                    "no hair pixel of the mask lies on the mesh under the camera: no orientation is lifted, the \
                     reconstruction follows the mesh alone"
                        .into(),
                );
            }
            if !cfg.use_labels {
                obs = Observations::default();
            }
            let obs = obs.transformed(|p| transform.apply(p), |d| transform.apply_direction(d));
            Ok((obs, counts))
        })?;
        for v in &mut mesh.vertices {
            *v = transform.apply(*v);
        }

        // 3. Surface.
        let surface = stages.run("surface", |_| Ok(prepare_surface(mesh, &self.bust, cfg.close_voxel_mm)?))?;
        let roots: Vec<Vec3> = match &inputs.roots {
            Some(r) => r.clone(),
            None => sample_roots(&self.bust, cfg.roots, 0, is_scalp).positions,
        };
        if roots.is_empty() {
            return Err(ReconstructError::Invalid(
                "no scalp roots: give roots (e.g. HairStep's roots10k.obj) or a bust with a scalp".into(),
            ));
        }

        // Pools and Ω.
        let omega_started = Instant::now();
        let (pool, spec, omega) = stages.run("prepare", |_| {
            let pool = SdfPool::new(&surface.surface, &surface.surface_sdf, cfg.optimise.sdf_pool, cfg.optimise.seed);
            let Some((lo, hi)) = surface.input.bounds() else {
                return Err(ReconstructError::Invalid("the input mesh is empty".into()));
            };
            let (lo, hi) = roots.iter().fold((lo, hi), |(a, b), &p| (a.min(p), b.max(p)));
            let band = Vec3::splat(cfg.scalp_band_mm / 1000.0);
            let spec = GridSpec::covering(lo - band, hi + band, cfg.field_cell_mm / 1000.0, 1);
            if spec.len() > MAX_FIELD_NODES {
                return Err(ReconstructError::Invalid(format!(
                    "the field grid would have {} nodes at {} mm: use a larger field_cell_mm",
                    spec.len(),
                    cfg.field_cell_mm
                )));
            }
            let omega = omega_nodes(
                &spec,
                &surface.input_sdf,
                &self.bust_sdf,
                cfg.bust_margin_mm / 1000.0,
                &roots,
                cfg.scalp_band_mm / 1000.0,
            );
            Ok((pool, spec, omega))
        })?;
        let omega_seconds = omega_started.elapsed().as_secs_f64();
        if omega.is_empty() {
            return Err(ReconstructError::Invalid(
                "no field node lies inside the input mesh (outside the bust): is the mesh in the bust frame?".into(),
            ));
        }
        let ctx = PassContext {
            pool: &pool,
            observations: &observations,
            input_sdf: &surface.input_sdf,
            spec,
            omega: &omega,
            omega_seconds,
            roots: &roots,
        };
        let oracle = inputs.oracle_strands.as_ref();
        let first = match oracle {
            Some(truth) => self.oracle_pass(&ctx, truth, &mut stages)?,
            None => {
                let mean_latent = self.trained.mean_latent.clone().to_device(&self.device);
                self.pass(&ctx, mean_latent, &mut stages, "")?
            }
        };

        // Refinement (not of the oracle: its field is already the truth's).
        let refined = if cfg.refine && oracle.is_none() && !first.strands.is_empty() {
            let shared = stages.run("refine-prep", |_| self.shared())?;
            let z_star = stages.run("encode", |_| {
                encode_strands(
                    &self.plain,
                    &self.trained.train,
                    &first.strands,
                    shared,
                    &cfg.synth,
                    "refine",
                    &self.device,
                )
            })?;
            Some(self.pass(&ctx, z_star, &mut stages, "refine-")?)
        } else {
            if cfg.refine {
                warnings.push("no strands after the first pass: refinement skipped".into());
            }
            None
        };
        let mut settled = settle(first, refined);
        warnings.extend(settled.warning.clone());
        let cleaning = if cfg.clean {
            let (cleaned, report) = stages.run("clean", |_| {
                Ok(hairtool_geometry::clean::clean_strands(&settled.strands, &self.bust_sdf, &cfg.cleaning))
            })?;
            settled.strands = cleaned;
            Some(report)
        } else {
            None
        };
        if settled.strands.is_empty() {
            warnings.push("no strands were extracted".into());
        }

        // Table 2 in the input's frame (where the camera lives).
        let to_input = transform.inverse();
        let (agreement, rendered_map, before_agreement) = stages.run("agreement", |_| {
            let bust_in = to_input.apply_mesh(&self.bust);
            let (a, rendered) = agreement(&settled.strands, &to_input, &bust_in, labels, cfg.metric_line_px)?;
            let before = match &settled.before {
                Some(b) => Some(agreement(b, &to_input, &bust_in, labels, cfg.metric_line_px)?.0),
                None => None,
            };
            Ok((a, rendered, before))
        })?;

        let report = InferReport {
            hairtool_version: env!("CARGO_PKG_VERSION").to_string(),
            inputs: InputRecord::new(inputs.files.as_ref(), self.trained.checkpoint.clone(), self.bust_path.clone()),
            config: cfg.clone(),
            fit,
            transform,
            warnings,
            oracle_field: oracle.is_some(),
            lift,
            surface: surface.report.clone(),
            strands: settled.strands.num_strands(),
            cleaning,
            first: settled.first,
            refined: settled.refined,
            refinement_kept: settled.kept,
            image_agreement: agreement,
            image_agreement_before_refinement: before_agreement,
            stages: stages.times,
            total_seconds: started.elapsed().as_secs_f64(),
            outputs: Vec::new(),
        };
        Ok(Reconstruction {
            strands: settled.strands,
            before_refinement: settled.before,
            field: settled.field,
            rendered_map,
            transform,
            report,
        })
    }

    /// The bust prepared for synthesis, made once.
    fn shared(&self) -> Result<&Shared> {
        if let Some(s) = self.shared.get() {
            return Ok(s);
        }
        let made = Shared::new(self.bust.clone(), &self.config.synth)?;
        Ok(self.shared.get_or_init(|| made))
    }

    /// The oracle field of `truth` at Ω, then correct → extract as in a pass.
    fn oracle_pass(&self, ctx: &PassContext<'_>, truth: &Hairstyle, stages: &mut Stages) -> Result<Pass> {
        let cfg = &self.config;
        let (field, seconds) = stages.run("oracle-field", |bar| {
            bar.set_message(format!("{} nodes", ctx.omega.len()));
            let t = Instant::now();
            // A strand through a cell marks its nearest node even on grids coarser than twice
            // the keep distance (half a cell diagonal: 3.5 mm at 4 mm).
            let keep_m = (cfg.synth.keep_dist_mm / 1000.0).max(0.5 * 3f32.sqrt() * ctx.spec.cell_m);
            let f = oracle_field(ctx.spec, ctx.omega, truth, cfg.synth.densify_step_mm / 1000.0, keep_m);
            Ok((f, t.elapsed().as_secs_f64()))
        })?;
        let log = OptimiseLog {
            steps: 0,
            early_stopped: false,
            seconds: 0.0,
            first: LossValues::default(),
            last: LossValues::default(),
            losses: Vec::new(),
        };
        self.finish_pass(ctx, field, seconds, log, stages, "")
    }

    /// optimise → field → correct → extract, from `z0` (plain device).
    fn pass(&self, ctx: &PassContext<'_>, z0: Tensor<3>, stages: &mut Stages, label: &str) -> Result<Pass> {
        let cfg = &self.config;
        let obs = ctx.observations;
        let targets = FitTargets {
            sdf_points: &ctx.pool.points,
            sdf: &ctx.pool.sdf,
            orientation_points: &obs.orientation_points,
            orientations: &obs.orientations,
            orientation_weights: &obs.orientation_weights,
            label_points: &obs.label_points,
            label_is_hair: &obs.label_is_hair,
        };
        let (z, log) = stages.run(&format!("{label}optimise"), |bar| {
            let total = cfg.optimise.iterations;
            Ok(optimise_latent(&self.model, z0, &targets, &cfg.optimise, &self.autodiff, &|s, v| {
                if s % 5 == 0 {
                    bar.set_message(loss_message(s, total, v));
                }
            }))
        })?;
        let z = z.to_device(&self.device);
        let (field, decode_seconds) = stages.run(&format!("{label}field"), |bar| {
            bar.set_message(format!("{} nodes", ctx.omega.len()));
            Ok(decode_field(&self.plain, z, ctx.spec, ctx.omega.to_vec(), cfg.decode_chunk))
        })?;
        self.finish_pass(ctx, field, decode_seconds, log, stages, label)
    }

    /// correct → extract on a field, and the pass's report.
    fn finish_pass(
        &self,
        ctx: &PassContext<'_>,
        mut field: Field,
        decode_seconds: f64,
        log: OptimiseLog,
        stages: &mut Stages,
        label: &str,
    ) -> Result<Pass> {
        let cfg = &self.config;
        let field_report = DecodeReport {
            grid_dims: ctx.spec.dims,
            cell_mm: cfg.field_cell_mm,
            omega_nodes: field.len(),
            hair_nodes: field.hair_count(),
            omega_seconds: if label.is_empty() { ctx.omega_seconds } else { 0.0 },
            decode_seconds,
        };
        let correction =
            if cfg.correct {
                Some(stages.run(&format!("{label}correct"), |_| {
                    Ok(correct_field(&mut field, ctx.input_sdf, &cfg.correction))
                })?)
            } else {
                None
            };
        let bust = |p: Vec3| self.bust_sdf.signed_distance(p);
        let extracted = stages.run(&format!("{label}extract"), |bar| {
            bar.set_message(format!("{} hair nodes, {} roots", field.hair_count(), ctx.roots.len()));
            Ok(extract_strands(&field, ctx.roots, &bust, &cfg.extract))
        })?;
        let report = PassReport {
            optimise: log,
            field: field_report,
            correction,
            strands: extracted.hairstyle.num_strands(),
            guide_strands: extracted.guide_count,
            extraction: extracted.report,
        };
        Ok(Pass { strands: extracted.hairstyle, field, report })
    }
}

/// Table 2 of `hair` (bust frame) under the labels' camera (input frame).
fn agreement(
    hair: &Hairstyle,
    to_input: &Similarity,
    bust_in: &Mesh,
    labels: &Labels,
    line_px: f32,
) -> Result<(ImageAgreement, OrientationMap)> {
    let hair_in = to_input.apply_hairstyle(hair);
    image_agreement(&hair_in, Some(bust_in), &labels.camera, &labels.map, &labels.mask, line_px)
        .map_err(|cause| ReconstructError::Render { what: "comparing the strands with the labels", cause })
}

#[cfg(test)]
mod tests {
    use super::*;
    use hairtool_infer::extract::ExtractReport;

    fn log(losses: &[f32]) -> OptimiseLog {
        let v = |t: f32| LossValues { total: t, ..Default::default() };
        OptimiseLog {
            steps: losses.len(),
            early_stopped: false,
            seconds: 0.0,
            first: v(losses[0]),
            last: v(losses[losses.len() - 1]),
            losses: losses.iter().map(|&t| v(t)).collect(),
        }
    }

    fn pass(strands: usize, losses: &[f32]) -> Pass {
        let hair = Hairstyle::from_strands(
            (0..strands).map(|i| vec![Vec3::new(i as f32 * 0.01, 1.8, 0.0), Vec3::new(i as f32 * 0.01, 1.7, 0.0)]),
        );
        let spec = GridSpec { origin: Vec3::ZERO, cell_m: 0.01, dims: [2, 2, 2] };
        Pass {
            strands: hair,
            field: Field::new(spec, vec![(0, Vec3::Y, strands > 0)]),
            report: PassReport {
                optimise: log(losses),
                field: DecodeReport {
                    grid_dims: spec.dims,
                    cell_mm: 10.0,
                    omega_nodes: 1,
                    hair_nodes: 1,
                    omega_seconds: 0.0,
                    decode_seconds: 0.0,
                },
                correction: None,
                extraction: ExtractReport::default(),
                strands,
                guide_strands: 0,
            },
        }
    }

    /// The refinement is kept only at a lower (or equal) tail loss, and whichever pass wins,
    /// the written strands, the report's strand count and `output_pass` agree.
    #[test]
    fn refinement_is_kept_only_at_a_lower_loss_and_the_count_follows_the_output() {
        // The refinement ends lower: kept.
        let s = settle(pass(7, &[3.0, 2.0, 1.0]), Some(pass(5, &[2.0, 1.0, 0.5])));
        assert_eq!(s.kept, Some(true));
        assert_eq!(s.strands.num_strands(), 5);
        assert_eq!(s.before.as_ref().map(Hairstyle::num_strands), Some(7));
        assert!(s.warning.is_none());
        // The refinement ends higher: the first pass's strands are written, warned about.
        let s = settle(pass(7, &[3.0, 2.0, 1.0]), Some(pass(5, &[3.0, 2.5, 2.4])));
        assert_eq!(s.kept, Some(false));
        assert_eq!(s.strands.num_strands(), 7);
        assert_eq!(s.refined.as_ref().map(|r| r.strands), Some(5));
        assert!(s.warning.as_deref().is_some_and(|w| w.contains("higher loss")));
        // No refinement.
        let s = settle(pass(7, &[1.0]), None);
        assert_eq!((s.kept, s.strands.num_strands()), (None, 7));
        // Ties keep the refinement; only the last ten steps count.
        assert!(keep_refinement(&log(&[1.0; 12]), &log(&[1.0; 12])));
        let mut late = vec![9.0; 20];
        late.extend([0.5; 10]);
        assert!(keep_refinement(&log(&[1.0; 30]), &log(&late)));
    }
}
