//! `hairtool infer` (SPEC §4): from an LRM mesh, a strand map, a mask and a camera to strands.
//!
//! Stages, each timed in `report.json`:
//!
//! 1. **fit** — the similarity `T` taking the input mesh into the template bust frame
//!    ([`hairtool_infer::fit`]); `--fit none` keeps the input's frame (it must already be the
//!    bust frame, e.g. HairStep's meshes).
//! 2. **lift** — the input mesh rasterised under the input camera *in its own frame*, the
//!    strand map lifted onto it ([`hairtool_infer::lift`]), strokes too; the lifted points and
//!    orientations are then moved by `T`.
//! 3. **surface** — the fitted mesh closed if open and united with the bust ([`surface`]).
//! 4. **optimise** — latent optimisation from the checkpoint's mean latent ([`optimise`]).
//! 5. **field** — decoded inside Ω ([`decode`]); **correct** — Algorithm 1; **extract** —
//!    strands from the scalp roots ([`hairtool_infer::extract`]).
//! 6. **refine** — the strands encoded again ([`refine`]), optimised from that code with the
//!    same budget, field, correction and extraction again.
//! 7. **outputs** — strands (`.data .hair .ply .usda`), `field.h5`, previews, `report.json`.

pub mod decode;
pub mod metrics;
pub mod optimise;
pub mod outputs;
pub mod refine;
pub mod surface;
pub mod targets;

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use glam::Vec3;
use hairtool_doae::burn::module::Module;
use hairtool_doae::burn::tensor::{Device, Tensor};
use hairtool_doae::checkpoint::{latest_checkpoint, load_checkpoint};
use hairtool_doae::loss::LossValues;
use hairtool_doae::Doae;
use hairtool_geometry::bust::{is_scalp, sample_roots};
use hairtool_geometry::grid::GridSpec;
use hairtool_geometry::mesh_io::read_mesh;
use hairtool_geometry::sdf::MeshSdf;
use hairtool_geometry::weld::{weld, WeldTolerance};
use hairtool_geometry::Mesh;
use hairtool_infer::correct::{correct_field, CorrectionConfig, CorrectionReport};
use hairtool_infer::extract::{extract_strands, ExtractConfig, ExtractReport};
use hairtool_infer::fit::{fit_to_bust, FitConfig, FitReport, Similarity};
use hairtool_infer::lift::LiftConfig;
use hairtool_infer::Field;
use hairtool_render::orientation::StrandMapAxes;
use hairtool_render::{Camera, Mask, OrientationMap};
use hairtool_strands::hairstyle::Hairstyle;
use hairtool_synth::pipeline::Shared;
use hairtool_synth::SynthConfig;
use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};

use self::decode::{decode_field, omega_nodes, DecodeReport};
use self::metrics::ImageAgreement;
use self::optimise::{optimise_latent, OptimiseConfig, OptimiseLog};
use self::surface::{prepare_surface, SurfaceReport};
use self::targets::{Observations, SdfPool};

/// How the input mesh is brought into the bust frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum, Default)]
#[serde(rename_all = "kebab-case")]
pub enum FitMode {
    /// Region-aware ICP (plus landmarks when given); if the fit is poor and the mesh already
    /// lies in the bust frame's box, keep it as is (with a warning in the report).
    #[default]
    Auto,
    /// Region-aware ICP; a poor fit is an error.
    Icp,
    /// The mesh is already in the bust frame.
    None,
}

/// Every setting of `hairtool infer` (`--config FILE.toml`; defaults in `configs/infer.toml`).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InferConfig {
    pub fit_mode: FitMode,
    pub fit: FitConfig,
    pub lift: LiftConfig,
    /// Use the 2D labels (orientation and class terms); false: the SDF term only (ablation).
    pub use_labels: bool,
    /// Weight of a stroke's orientation samples relative to the map's.
    pub stroke_weight: f32,
    /// Voxel size of the re-meshing that closes an open input mesh.
    pub close_voxel_mm: f32,
    pub optimise: OptimiseConfig,
    /// Grid spacing of the decoded field (the paper decodes 512³ on a GPU).
    pub field_cell_mm: f32,
    /// Nodes deeper than this inside the bust are not decoded.
    pub bust_margin_mm: f32,
    /// Ω also takes the nodes this close to a scalp root, so every root starts in the field
    /// (an input mesh that does not reach the scalp would otherwise grow no strand).
    pub scalp_band_mm: f32,
    /// Queries decoded at once.
    pub decode_chunk: usize,
    /// Surface-guided correction (false: ablation).
    pub correct: bool,
    pub correction: CorrectionConfig,
    pub extract: ExtractConfig,
    /// Scalp roots sampled on the bust when `--roots` is not given.
    pub roots: usize,
    /// The refinement loop (false: ablation).
    pub refine: bool,
    /// Synthesis of the encoder input in the refinement (steps 2–6).
    pub synth: SynthConfig,
    /// Side of the preview images (pixels).
    pub preview_px: u32,
    /// Strand line width of the rendered orientation map used for the metrics.
    pub metric_line_px: f32,
}

impl Default for InferConfig {
    fn default() -> Self {
        let synth = SynthConfig {
            queries: 1000,
            bust_points: 20_000,
            salient_points: 8192,
            clusters: 64,
            uniform_cell_mm: 3.0,
            keep_dist_mm: 3.0,
            ..SynthConfig::default()
        };
        Self {
            fit_mode: FitMode::Auto,
            fit: FitConfig::default(),
            lift: LiftConfig::default(),
            use_labels: true,
            stroke_weight: 4.0,
            close_voxel_mm: 4.0,
            optimise: OptimiseConfig::default(),
            field_cell_mm: 4.0,
            bust_margin_mm: 4.0,
            scalp_band_mm: 12.0,
            decode_chunk: 8192,
            correct: true,
            correction: CorrectionConfig::default(),
            extract: ExtractConfig { roots: 4000, ..ExtractConfig::default() },
            roots: 4000,
            refine: true,
            synth,
            preview_px: 512,
            metric_line_px: 2.0,
        }
    }
}

impl InferConfig {
    /// Reads a TOML (or JSON) configuration; missing fields keep their defaults.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let config = if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("json")) {
            serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?
        } else {
            toml::from_str(&text).with_context(|| format!("parsing {}", path.display()))?
        };
        Ok(config)
    }
}

/// The inputs of one reconstruction.
#[derive(Debug, Clone)]
pub struct InferInputs {
    pub mesh: PathBuf,
    pub strand_map: PathBuf,
    pub mask: Option<PathBuf>,
    /// Camera JSON, or HairStep's `param.npy`.
    pub camera: PathBuf,
    pub checkpoint: PathBuf,
    pub out: PathBuf,
    pub strokes: Option<PathBuf>,
    pub landmarks: Option<PathBuf>,
    pub bust: Option<PathBuf>,
    /// Scalp roots (OBJ/PLY vertices), e.g. HairStep's `roots10k.obj`.
    pub roots: Option<PathBuf>,
    pub config: InferConfig,
    pub progress: bool,
}

/// One stage's time.
#[derive(Debug, Clone, Serialize)]
pub struct StageTime {
    pub stage: String,
    pub seconds: f64,
}

/// One pass of optimise → field → correct → extract.
#[derive(Debug, Clone, Serialize)]
pub struct PassReport {
    pub optimise: OptimiseLog,
    pub field: DecodeReport,
    pub correction: Option<CorrectionReport>,
    pub extraction: ExtractReport,
    pub strands: usize,
    pub guide_strands: usize,
}

/// `report.json`.
#[derive(Debug, Clone, Serialize)]
pub struct InferReport {
    pub hairtool_version: String,
    pub inputs: serde_json::Value,
    pub config: InferConfig,
    pub fit: Option<FitReport>,
    pub transform: Similarity,
    pub warnings: Vec<String>,
    pub lift: serde_json::Value,
    pub surface: SurfaceReport,
    pub first: PassReport,
    pub refined: Option<PassReport>,
    /// Whether the refined pass's strands are the output (it must end at a lower loss than the
    /// first pass); `None` without refinement.
    pub refinement_kept: Option<bool>,
    /// Table 2 of the final strands under the input view.
    pub image_agreement: ImageAgreement,
    /// Table 2 of the strands before refinement (when refined).
    pub image_agreement_before_refinement: Option<ImageAgreement>,
    pub stages: Vec<StageTime>,
    pub total_seconds: f64,
    pub outputs: Vec<String>,
}

/// The loaded 2D inputs.
pub struct Labels {
    pub map: OrientationMap,
    pub mask: Mask,
    pub camera: Camera,
}

/// Loads the strand map, mask and camera (JSON or HairStep `param.npy`).
pub fn load_labels(strand_map: &Path, mask: Option<&Path>, camera_path: &Path) -> Result<Labels> {
    let camera = camera_path;
    let map = OrientationMap::load_strand_map(strand_map, StrandMapAxes::default())
        .with_context(|| format!("reading the strand map {}", strand_map.display()))?;
    let mask_image = match mask {
        Some(p) => Mask::load(p).with_context(|| format!("reading the mask {}", p.display()))?,
        None => map.hair.clone(),
    };
    if (mask_image.width, mask_image.height) != (map.hair.width, map.hair.height) {
        bail!(
            "the mask is {}×{} but the strand map {} is {}×{}, in {}",
            mask_image.width,
            mask_image.height,
            strand_map.display(),
            map.hair.width,
            map.hair.height,
            mask.map(|p| p.display().to_string()).unwrap_or_default()
        );
    }
    let mask = mask_image;
    let camera = if camera.extension().is_some_and(|e| e.eq_ignore_ascii_case("npy")) {
        let param = hairtool_infer::hairstep::load_param(camera)
            .with_context(|| format!("reading the HairStep camera {}", camera.display()))?;
        param.camera(map.hair.width).with_context(|| format!("the HairStep camera {}", camera.display()))?
    } else {
        Camera::load(camera).with_context(|| format!("reading the camera {}", camera.display()))?
    };
    if (camera.width, camera.height) != (map.hair.width, map.hair.height) {
        bail!(
            "the camera is {}×{} but the strand map is {}×{}, in {}",
            camera.width,
            camera.height,
            map.hair.width,
            map.hair.height,
            camera_path.display()
        );
    }
    Ok(Labels { map, mask, camera })
}

/// Landmarks JSON: `{"mesh": [[x,y,z],…], "template": [[x,y,z],…]}`, corresponding by index.
#[derive(Debug, Clone, Deserialize)]
pub struct Landmarks {
    pub mesh: Vec<[f32; 3]>,
    pub template: Vec<[f32; 3]>,
}

fn read_points(path: &Path) -> Result<Vec<Vec3>> {
    // A mesh file without faces is fine: only its vertices are used.
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let text = String::from_utf8_lossy(&bytes);
    if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("obj")) {
        let mut points = Vec::new();
        for (n, line) in text.lines().enumerate() {
            let mut it = line.split_whitespace();
            if it.next() == Some("v") {
                let v: Vec<f32> = it
                    .take(3)
                    .map(|t| t.parse::<f32>())
                    .collect::<Result<_, _>>()
                    .map_err(|e| anyhow::anyhow!("line {}: bad vertex ({e}), in {}", n + 1, path.display()))?;
                if v.len() != 3 || v.iter().any(|c| !c.is_finite()) {
                    bail!("line {}: a vertex needs three finite numbers, in {}", n + 1, path.display());
                }
                points.push(Vec3::new(v[0], v[1], v[2]));
            }
        }
        if points.is_empty() {
            bail!("no vertices, in {}", path.display());
        }
        return Ok(points);
    }
    let mesh = read_mesh(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(mesh.vertices)
}

/// A stage timer with an indicatif spinner.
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

/// Everything a pass needs.
pub struct PassContext<'a> {
    pub model: &'a Doae,
    pub plain_model: &'a Doae,
    pub autodiff: &'a Device,
    pub device: &'a Device,
    pub pool: &'a SdfPool,
    pub observations: &'a Observations,
    pub input_sdf: &'a MeshSdf,
    pub bust_sdf: &'a MeshSdf,
    pub spec: GridSpec,
    pub omega: &'a [u32],
    pub roots: &'a [Vec3],
    pub config: &'a InferConfig,
}

/// optimise → field → correct → extract, from `z0`.
fn run_pass(
    ctx: &PassContext<'_>,
    z0: Tensor<3>,
    stages: &mut Stages,
    label: &str,
) -> Result<(Hairstyle, Field, Tensor<3>, PassReport)> {
    let cfg = ctx.config;
    let (z, log) = stages.run(&format!("{label}optimise"), |bar| {
        let total = cfg.optimise.iterations;
        Ok(optimise_latent(ctx.model, z0, ctx.pool, ctx.observations, &cfg.optimise, ctx.autodiff, &|s, v| {
            if s % 5 == 0 {
                bar.set_message(loss_message(s, total, v));
            }
        }))
    })?;
    let z = z.to_device(ctx.device);
    let (mut field, decode_seconds) = stages.run(&format!("{label}field"), |bar| {
        bar.set_message(format!("{} nodes", ctx.omega.len()));
        Ok(decode_field(ctx.plain_model, z.clone(), ctx.spec, ctx.omega.to_vec(), cfg.decode_chunk))
    })?;
    let field_report = DecodeReport {
        grid_dims: ctx.spec.dims,
        cell_mm: cfg.field_cell_mm,
        omega_nodes: field.len(),
        hair_nodes: field.hair_count(),
        omega_seconds: 0.0,
        decode_seconds,
    };
    let correction = if cfg.correct {
        Some(
            stages
                .run(&format!("{label}correct"), |_| Ok(correct_field(&mut field, ctx.input_sdf, &cfg.correction)))?,
        )
    } else {
        None
    };
    let bust = |p: Vec3| ctx.bust_sdf.signed_distance(p);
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
    Ok((extracted.hairstyle, field, z, report))
}

/// Mean total loss of the last (up to) 10 steps of an optimisation.
fn tail_loss(log: &OptimiseLog) -> f64 {
    let tail = &log.losses[log.losses.len().saturating_sub(10)..];
    if tail.is_empty() {
        return f64::INFINITY;
    }
    tail.iter().map(|l| l.total as f64).sum::<f64>() / tail.len() as f64
}

/// Loads a run's (or checkpoint's) model on `device` with its mean latent.
pub fn load_model(
    checkpoint: &Path,
    device: &Device,
) -> Result<(hairtool_doae::checkpoint::LoadedCheckpoint, Tensor<3>)> {
    let dir = latest_checkpoint(checkpoint)
        .with_context(|| format!("looking for checkpoints in {}", checkpoint.display()))?
        .ok_or_else(|| anyhow::anyhow!("no complete checkpoint, in {}", checkpoint.display()))?;
    let loaded = load_checkpoint(&dir, device).with_context(|| format!("loading {}", dir.display()))?;
    let Some(z) = loaded.mean_latent.clone() else {
        bail!("the checkpoint has no mean latent (it is saved with a run's final checkpoint), in {}", dir.display())
    };
    Ok((loaded, z))
}

/// Runs the whole reconstruction (see the module docs) and writes the outputs.
pub fn run_infer(inputs: &InferInputs) -> Result<InferReport> {
    hairtool_dataset::alloc::keep_freed_memory(hairtool_dataset::alloc::Arenas::PerThread);
    let started = Instant::now();
    let cfg = &inputs.config;
    let mut stages = Stages { times: Vec::new(), progress: inputs.progress };
    let mut warnings = Vec::new();
    std::fs::create_dir_all(&inputs.out).with_context(|| format!("creating {}", inputs.out.display()))?;

    // Inputs.
    let (mut mesh, bust, labels, roots_in) = stages.run("load", |_| {
        let mut mesh =
            read_mesh(&inputs.mesh).with_context(|| format!("reading the mesh {}", inputs.mesh.display()))?;
        if mesh.faces.is_empty() {
            bail!("the mesh has no faces, in {}", inputs.mesh.display());
        }
        weld(&mut mesh, WeldTolerance::default());
        let bust = crate::cli::bust::load_bust(inputs.bust.as_deref())?;
        let labels = load_labels(&inputs.strand_map, inputs.mask.as_deref(), &inputs.camera)?;
        let roots = inputs.roots.as_deref().map(read_points).transpose()?;
        Ok((mesh, bust, labels, roots))
    })?;

    // 1. Fit.
    let landmarks = match &inputs.landmarks {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            let l: Landmarks =
                serde_json::from_str(&text).with_context(|| format!("parsing the landmarks {}", p.display()))?;
            if l.mesh.len() != l.template.len() || l.mesh.len() < 3 {
                bail!("landmarks need ≥ 3 pairs with as many mesh as template points, in {}", p.display());
            }
            Some((
                l.mesh.iter().map(|&v| Vec3::from(v)).collect::<Vec<_>>(),
                l.template.iter().map(|&v| Vec3::from(v)).collect::<Vec<_>>(),
            ))
        }
        None => None,
    };
    let (fit, transform) = stages.run("fit", |_| {
        if cfg.fit_mode == FitMode::None {
            return Ok((None, Similarity::identity()));
        }
        let lm = landmarks.as_ref().map(|(a, b)| (a.as_slice(), b.as_slice()));
        match fit_to_bust(&mesh, &bust, lm, &cfg.fit) {
            Ok(r) => {
                let t = r.transform;
                Ok((Some(r), t))
            }
            Err(e) if cfg.fit_mode == FitMode::Auto && in_bust_box(&mesh, &bust) => {
                warnings.push(format!(
                    "fitting failed ({e}); the mesh already lies around the bust, kept in its own frame"
                ));
                Ok((None, Similarity::identity()))
            }
            Err(e) => Err(anyhow::Error::new(e).context(format!("fitting {} to the bust", inputs.mesh.display()))),
        }
    })?;

    // 2. Lift (in the input's frame), then into the bust frame.
    let (observations, lift_report) = stages.run("lift", |_| {
        let lifted = hairtool_infer::lift::lift(
            &mesh,
            &labels.camera,
            &labels.map,
            &labels.mask,
            (labels.map.body.count() > 0).then_some(&labels.map.body),
            &cfg.lift,
        )
        .context("lifting the strand map onto the mesh")?;
        let mut obs = Observations {
            orientation_points: lifted.hair_points.clone(),
            orientations: lifted.hair_orientations.clone(),
            orientation_weights: vec![1.0; lifted.hair_points.len()],
            label_points: lifted.label_points.clone(),
            label_is_hair: lifted.label_is_hair.clone(),
        };
        let mut report = serde_json::json!({
            "hair_points": lifted.hair_points.len(),
            "label_points": lifted.label_points.len(),
        });
        if let Some(path) = &inputs.strokes {
            let strokes = hairtool_infer::lift::Strokes::load(path)
                .with_context(|| format!("reading the strokes {}", path.display()))?;
            let s = hairtool_infer::lift::lift_strokes(&mesh, &strokes, &cfg.lift)
                .with_context(|| format!("lifting the strokes {}", path.display()))?;
            report["stroke_points"] = serde_json::json!(s.hair_points.len());
            obs.orientation_points.extend(&s.hair_points);
            obs.orientations.extend(&s.hair_orientations);
            obs.orientation_weights.extend(std::iter::repeat_n(cfg.stroke_weight, s.hair_points.len()));
        }
        if !cfg.use_labels {
            obs = Observations::default();
        }
        let obs = obs.transformed(|p| transform.apply(p), |d| transform.apply_direction(d));
        Ok((obs, report))
    })?;
    for v in &mut mesh.vertices {
        *v = transform.apply(*v);
    }

    // 3. Surface.
    let surface = stages.run("surface", |_| prepare_surface(mesh.clone(), &bust, cfg.close_voxel_mm))?;
    let bust_sdf = MeshSdf::new(&bust).context("indexing the bust")?;
    let roots: Vec<Vec3> = match roots_in {
        Some(r) => r,
        None => sample_roots(&bust, cfg.roots, 0, is_scalp).positions,
    };
    if roots.is_empty() {
        bail!("no scalp roots: pass --roots FILE (e.g. HairStep's roots10k.obj)");
    }

    // Model.
    let device = Device::flex();
    let autodiff = device.clone().autodiff();
    let (loaded, mean_latent) = stages.run("model", |_| load_model(&inputs.checkpoint, &autodiff))?;
    let model = loaded.model.clone().frozen();
    let plain = model.valid();
    let mean_latent = mean_latent.inner();

    // Pools and Ω.
    let (pool, spec, omega) = stages.run("prepare", |_| {
        let pool = SdfPool::new(&surface.surface, &surface.surface_sdf, cfg.optimise.sdf_pool, cfg.optimise.seed);
        let Some((lo, hi)) = surface.input.bounds() else { bail!("the input mesh is empty") };
        let (lo, hi) = roots.iter().fold((lo, hi), |(a, b), &p| (a.min(p), b.max(p)));
        let (lo, hi) = (lo - Vec3::splat(cfg.scalp_band_mm / 1000.0), hi + Vec3::splat(cfg.scalp_band_mm / 1000.0));
        let spec = GridSpec::covering(lo, hi, cfg.field_cell_mm / 1000.0, 1);
        if spec.len() > 60_000_000 {
            bail!(
                "the field grid would have {} nodes at {} mm: use a larger field_cell_mm",
                spec.len(),
                cfg.field_cell_mm
            );
        }
        let omega = omega_nodes(
            &spec,
            &surface.input_sdf,
            &bust_sdf,
            cfg.bust_margin_mm / 1000.0,
            &roots,
            cfg.scalp_band_mm / 1000.0,
        );
        Ok((pool, spec, omega))
    })?;
    if omega.is_empty() {
        bail!("no field node lies inside the input mesh (outside the bust): is the mesh in the bust frame?");
    }
    let ctx = PassContext {
        model: &model,
        plain_model: &plain,
        autodiff: &autodiff,
        device: &device,
        pool: &pool,
        observations: &observations,
        input_sdf: &surface.input_sdf,
        bust_sdf: &bust_sdf,
        spec,
        omega: &omega,
        roots: &roots,
        config: cfg,
    };
    let (strands_first, field_first, _z_first, first) = run_pass(&ctx, mean_latent, &mut stages, "")?;

    // Refinement.
    let mut refinement_kept = None;
    let (strands, field, refined, before) = if cfg.refine && !strands_first.is_empty() {
        let shared = stages.run("refine-prep", |_| {
            Shared::new(bust.clone(), &cfg.synth).context("preparing the bust for synthesis")
        })?;
        let z_star = stages.run("encode", |_| {
            refine::encode_strands(&plain, &loaded.config, &strands_first, &shared, &cfg.synth, "refine", &device)
        })?;
        let (s, f, _z, r) = run_pass(&ctx, z_star, &mut stages, "refine-")?;
        // Both passes minimise the same objective on the same targets: keep the refined code
        // only when it reached a lower loss (mean of the last steps).
        let (l0, l1) = (tail_loss(&first.optimise), tail_loss(&r.optimise));
        if l1 <= l0 {
            refinement_kept = Some(true);
            (s, f, Some(r), Some(strands_first))
        } else {
            refinement_kept = Some(false);
            warnings.push(format!(
                "the refinement ended at a higher loss ({l1:.4e} > {l0:.4e}): the first pass's strands are kept"
            ));
            (strands_first.clone(), field_first, Some(r), Some(strands_first))
        }
    } else {
        if cfg.refine {
            warnings.push("no strands after the first pass: refinement skipped".into());
        }
        (strands_first, field_first, None, None)
    };
    if strands.is_empty() {
        warnings.push("no strands were extracted".into());
    }

    // Outputs.
    let inverse = transform.inverse();
    let (agreement, agreement_before, written) = stages.run("outputs", |_| {
        outputs::write_all(&outputs::OutputRequest {
            out: &inputs.out,
            strands: &strands,
            before: before.as_ref(),
            field: &field,
            bust: &bust,
            labels: &labels,
            to_input: &inverse,
            config: cfg,
        })
    })?;
    let report = InferReport {
        hairtool_version: env!("CARGO_PKG_VERSION").to_string(),
        inputs: serde_json::json!({
            "mesh": inputs.mesh, "strand_map": inputs.strand_map, "mask": inputs.mask, "camera": inputs.camera,
            "checkpoint": loaded.dir, "strokes": inputs.strokes, "landmarks": inputs.landmarks,
            "bust": inputs.bust, "roots": inputs.roots,
        }),
        config: cfg.clone(),
        fit,
        transform,
        warnings,
        lift: lift_report,
        surface: surface.report.clone(),
        first,
        refined,
        refinement_kept,
        image_agreement: agreement,
        image_agreement_before_refinement: agreement_before,
        stages: stages.times.clone(),
        total_seconds: started.elapsed().as_secs_f64(),
        outputs: written,
    };
    let path = inputs.out.join("report.json");
    let text = serde_json::to_string_pretty(&report)?;
    hairtool_strands::atomic::write_atomic(&path, text.as_bytes())
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(report)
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

#[cfg(test)]
mod tests {
    use super::*;

    /// configs/infer.toml holds the defaults (regenerate it with HAIRTOOL_WRITE_CONFIG=1).
    #[test]
    fn shipped_config_is_the_defaults() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/infer.toml");
        let defaults = InferConfig::default();
        if std::env::var_os("HAIRTOOL_WRITE_CONFIG").is_some() {
            let body = toml::to_string(&defaults).expect("serialise");
            let head = "# hairtool infer: every setting with its default (SPEC §4). Pass a copy with --config;\n# missing fields keep these values. Lengths carry their unit in the name.\n\n";
            std::fs::write(&path, format!("{head}{body}")).expect("write");
        }
        let shipped = InferConfig::load(&path).expect("configs/infer.toml parses");
        assert_eq!(
            serde_json::to_value(&shipped).expect("json"),
            serde_json::to_value(&defaults).expect("json"),
            "configs/infer.toml differs from InferConfig::default()"
        );
    }
}
