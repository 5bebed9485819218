//! One hairstyle through every synthesis step, in the order of SPEC section 2.

use std::sync::Arc;
use std::time::Instant;

use glam::Vec3;
use hairtool_dataset::layout::{arrange_salient, kept_rows, uniform_picks};
use hairtool_dataset::{Queries, Tuple, TupleInfo};
use hairtool_geometry::sdf::MeshSdf;
use hairtool_geometry::Mesh;
use hairtool_strands::tags::StyleTags;
use hairtool_strands::Hairstyle;
use rand::SeedableRng;
use rayon::prelude::*;

use crate::config::SynthConfig;
use crate::densify::{densify_with_tags, DensePoints};
use crate::fibonacci::fibonacci_sphere;
use crate::hair_mesh::hair_surface;
use crate::labels::{bins, Labeller};
use crate::queries::{away_points, near_surface_points, signed_distances};
use crate::salient::{salient_points, salient_strands};
use crate::uniform::HairCells;
use crate::union::hair_bust_union;

/// Why one hairstyle could not be synthesised.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error("no usable strand left after cleaning ({0})")]
    Empty(String),
    #[error("hair mesh: {0}")]
    HairMesh(String),
    #[error("union with the bust: {0}")]
    Union(String),
    #[error("signed distance: {0}")]
    Sdf(String),
    #[error("tuple layout: {0}")]
    Layout(hairtool_dataset::LayoutError),
}

// By hand, not `#[from]`: that would also make the layout error the `source`, and it is already
// in the message.
impl From<hairtool_dataset::LayoutError> for SynthError {
    fn from(e: hairtool_dataset::LayoutError) -> Self {
        SynthError::Layout(e)
    }
}

/// What every hairstyle of a run shares: the bust, its signed distance, its interior samples
/// (drawn once per run from the run's seed, so every tuple of a dataset has the same bust
/// points) and the orientation anchors.
pub struct Shared {
    pub bust: Mesh,
    pub bust_sdf: MeshSdf,
    pub bust_points: Vec<Vec3>,
    pub anchors: Vec<Vec3>,
}

impl Shared {
    /// Prepares the bust for a run; it must be closed, manifold, outward and finite.
    pub fn new(bust: Mesh, cfg: &SynthConfig) -> Result<Self, SynthError> {
        // Checked once here; every hairstyle's union then skips the check of the bust.
        hairtool_geometry::boolean::check_solid(&bust).map_err(|e| SynthError::Union(format!("the bust: {e}")))?;
        let sdf = MeshSdf::new(&bust).map_err(|e| SynthError::Sdf(e.to_string()))?;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(cfg.seed ^ 0xB057);
        let bust_points = hairtool_geometry::sampling::sample_inside(&bust, &sdf, cfg.bust_points, &mut rng);
        Ok(Self { bust, bust_sdf: sdf, bust_points, anchors: fibonacci_sphere(cfg.direction_bins) })
    }
}

/// What cleaning removed from a hairstyle (SPEC step 1).
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct Cleaning {
    pub strands_in: usize,
    pub too_short: usize,
    pub non_finite: usize,
    pub zero_length: usize,
    pub strands_kept: usize,
}

/// Why [`clean`] drops a strand.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Fault {
    TooShort,
    NonFinite,
    ZeroLength,
}

/// The fault of a strand, if any (the first that applies, in [`Cleaning`]'s order).
fn fault(s: &[Vec3]) -> Option<Fault> {
    if s.len() < 2 {
        Some(Fault::TooShort)
    } else if s.iter().any(|p| !p.is_finite()) {
        Some(Fault::NonFinite)
    } else if s.windows(2).all(|w| w[0] == w[1]) {
        Some(Fault::ZeroLength)
    } else {
        None
    }
}

/// Drops strands with fewer than 2 points, non-finite points or zero length (every strand
/// judged in parallel, then the faults counted).
pub fn clean(hair: &mut Hairstyle) -> Cleaning {
    let mut c = Cleaning { strands_in: hair.num_strands(), ..Cleaning::default() };
    let this = &*hair;
    let faults: Vec<Option<Fault>> = (0..this.num_strands()).into_par_iter().map(|i| fault(this.strand(i))).collect();
    for f in faults.iter().flatten() {
        match f {
            Fault::TooShort => c.too_short += 1,
            Fault::NonFinite => c.non_finite += 1,
            Fault::ZeroLength => c.zero_length += 1,
        }
    }
    hair.retain_strands(|i, _| faults[i].is_none());
    c.strands_kept = hair.num_strands();
    c
}

/// The per-hairstyle seed: the run's seed mixed with a stable hash of the hairstyle's name, so
/// a hairstyle gives the same tuple whichever shard or order it runs in.
pub fn hairstyle_seed(run_seed: u64, name: &str) -> u64 {
    hairtool_dataset::manifest::fnv1a(name.as_bytes()) ^ run_seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)
}

/// What the pipeline computes beside the union (see [`synthesize`]).
struct Away {
    /// The hair cells, then the bust samples.
    uniform: Arc<Vec<[f32; 7]>>,
    hair_uniform: usize,
    /// Labels of the queries away from the surface.
    labels: (Vec<[f32; 3]>, Vec<u8>),
    times: StageTimes,
}

/// What the pipeline computes after the union, in its branch (see [`synthesize`]).
struct Near {
    surface: Mesh,
    report: crate::union::UnionReport,
    points: Vec<Vec3>,
    labels: (Vec<[f32; 3]>, Vec<u8>),
    /// Signed distances of `points`, then of the queries away from the surface.
    values: Vec<f32>,
    times: StageTimes,
}

/// Names and seconds of the stages, in order.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct StageTimes(pub Vec<(String, f64)>);

/// `f()` and the wall seconds it took.
fn timed<T>(f: impl FnOnce() -> T) -> (T, f64) {
    let t = Instant::now();
    let out = f();
    (out, t.elapsed().as_secs_f64())
}

impl StageTimes {
    fn push(&mut self, name: &str, seconds: f64) {
        self.0.push((name.to_string(), seconds));
    }

    /// Records the seconds since `since` as stage `name`; returns now.
    fn record(&mut self, name: &str, since: Instant) -> Instant {
        self.push(name, since.elapsed().as_secs_f64());
        Instant::now()
    }

    /// Runs `f` as stage `name`.
    fn time<T>(&mut self, name: &str, f: impl FnOnce() -> T) -> T {
        let (out, seconds) = timed(f);
        self.push(name, seconds);
        out
    }

    pub fn to_json(&self) -> serde_json::Value {
        let mut m = serde_json::Map::new();
        for (k, v) in &self.0 {
            m.insert(k.clone(), serde_json::json!((v * 1000.0).round() / 1000.0));
        }
        serde_json::Value::Object(m)
    }
}

/// A hairstyle cleaned and densified (SPEC steps 1–2): what needs no bust.
pub struct Prepared {
    hair: Hairstyle,
    cleaning: Cleaning,
    dense: DensePoints,
    tags: Option<StyleTags>,
    started: Instant,
    times: StageTimes,
}

/// Cleans and densifies a hairstyle (already in the USC frame); an error when no strand is
/// left.
pub fn prepare(
    mut hair: Hairstyle,
    cfg: &SynthConfig,
    on_stage: &(dyn Fn(&str) + Sync),
) -> Result<Prepared, SynthError> {
    let started = Instant::now();
    let mut times = StageTimes::default();
    on_stage("clean");
    let cleaning = clean(&mut hair);
    if hair.is_empty() {
        return Err(SynthError::Empty(format!(
            "{} strands in: {} under 2 points, {} non-finite, {} of zero length",
            cleaning.strands_in, cleaning.too_short, cleaning.non_finite, cleaning.zero_length
        )));
    }
    on_stage("densify");
    let (dense, tags) = densify_with_tags(&hair, cfg.densify_step_mm / 1000.0);
    times.record("densify", started);
    Ok(Prepared { hair, cleaning, dense, tags, started, times })
}

/// Synthesises the tuple of one cleaned hairstyle (already in the USC frame). `on_stage` is
/// told the name of each stage as it starts (for progress display).
pub fn synthesize(
    hair: Hairstyle,
    name: &str,
    source: &str,
    shared: &Shared,
    cfg: &SynthConfig,
    on_stage: &(dyn Fn(&str) + Sync),
) -> Result<Tuple, SynthError> {
    synthesize_with(prepare(hair, cfg, on_stage)?, name, source, shared, cfg, on_stage, None)
}

/// Takes parts of a tuple as soon as they are computed, while synthesis goes on (`hairtool
/// synth` writes the uniform cloud into the tuple file meanwhile).
pub trait EarlyParts: Sync {
    /// The uniform cloud as stored (the layout's random order and row budget). A clone of the `Arc` may be kept
    /// until [`EarlyParts::settle`].
    fn uniform(&self, rows: &Arc<Vec<[f32; 7]>>);
    /// Called when every stage is done, before the tuple is assembled: drop the clones.
    fn settle(&self);
}

/// [`synthesize`] from a [`prepare`]d hairstyle, handing parts to `early` (if any) as they are
/// done.
pub fn synthesize_with(
    prepared: Prepared,
    name: &str,
    source: &str,
    shared: &Shared,
    cfg: &SynthConfig,
    on_stage: &(dyn Fn(&str) + Sync),
    early: Option<&dyn EarlyParts>,
) -> Result<Tuple, SynthError> {
    let Prepared { hair, cleaning, dense, tags, started, mut times } = prepared;
    let seed = hairstyle_seed(cfg.seed, name);
    let mut t = Instant::now();
    on_stage("hair mesh + label index + salient");
    // The label index beside the hair mesh, whose marching cubes run on one thread, and the
    // salient strands beside both (they need only the strands): the k-means fills the cores
    // the other two leave idle (the label index's sort, the mesh's serial steps).
    let ((m_hair, (labeller, t_index)), ((salient_ids, salient), t_salient)) = rayon::join(
        || {
            rayon::join(
                || hair_surface(&dense.positions, cfg.occupancy_voxel_mm / 1000.0, cfg.closing_voxels),
                || timed(|| Labeller::new(&dense, &shared.bust_points)),
            )
        },
        || {
            timed(|| {
                let ids = salient_strands(&hair, cfg.kmeans_points, cfg.clusters, cfg.kmeans_max_iter, seed);
                let mut points = salient_points(&hair, &ids, cfg.salient_points);
                arrange_salient(&mut points, seed);
                (ids, points)
            })
        },
    );
    // The strands are not read again: their 307 MB (a DiffLocks-size hairstyle) go back to the
    // allocator for the stages below.
    let strands = hair.num_strands();
    drop(hair);
    let m_hair = m_hair.map_err(|e| SynthError::HairMesh(e.to_string()))?;
    times.push("label_index", t_index);
    times.push("salient", t_salient);
    t = times.record("hair_mesh", t);

    // Two branches. The union (manifold3d, one thread), then what needs its surface: the
    // signed-distance index and, beside it, the near-surface queries with their labels, then
    // the signed distances of all queries. Beside that, everything else: the uniform
    // sampling and the labels of the queries away from the surface.
    on_stage("union + uniform + labels");
    // The queries away from the surface need no surface: drawn now, their signed distances
    // are computed in the union's branch and their labels in the other.
    let away_queries = away_points(&dense.positions, cfg, seed);
    let (near, away) = rayon::join(
        || -> Result<Near, SynthError> {
            let mut times = StageTimes::default();
            // Both inputs are checked already: the hair mesh by `hair_surface`, the bust at load.
            let (surface, report) = times
                .time("union", || hair_bust_union(&m_hair, &shared.bust, &shared.bust_sdf))
                .map_err(|e| SynthError::Union(e.to_string()))?;
            // Indexing the surface beside drawing and labelling the near-surface queries.
            let ((points, labels), (sdf, t_index)) = rayon::join(
                || {
                    let near = near_surface_points(&surface, cfg, seed);
                    let labels = labeller.label(&near);
                    (near, labels)
                },
                || timed(|| MeshSdf::new(&surface)),
            );
            times.push("sdf_index", t_index);
            let sdf = sdf.map_err(|e| SynthError::Sdf(e.to_string()))?;
            let values = times.time("sdf", || {
                let mut values = signed_distances(&sdf, &points);
                values.extend(signed_distances(&sdf, &away_queries));
                values
            });
            Ok(Near { surface, report, points, labels, values, times })
        },
        || {
            let mut times = StageTimes::default();
            let (uniform, hair_uniform) = times.time("uniform", || {
                let cells = HairCells::new(
                    &dense,
                    Vec3::from(cfg.box_min_m),
                    Vec3::from(cfg.box_max_m),
                    cfg.uniform_cell_mm / 1000.0,
                    cfg.keep_dist_mm / 1000.0,
                );
                // The stored cloud: random order, at most `uniform_max_rows` (the sampling
                // layout): the rows of `uniform_cloud` that `arrange_uniform` picks, made only
                // for the picked cells.
                let (hair_rows, bust) = (cells.len(), &shared.bust_points);
                let picks = uniform_picks(hair_rows + bust.len(), hair_rows, cfg.uniform_max_rows, seed);
                (cells.picked_rows(bust, &picks), hair_rows)
            });
            let uniform = Arc::new(uniform);
            if let Some(early) = early {
                early.uniform(&uniform);
            }
            let labels = times.time("away_labels", || labeller.label(&away_queries));
            Away { uniform, hair_uniform, labels, times }
        },
    );
    let Near {
        surface,
        report: union_report,
        mut points,
        labels: (mut orientation, mut class),
        values: sdf_values,
        times: near_times,
    } = near?;
    let Away { uniform, hair_uniform, labels: away_labels, times: away_times } = away;
    if let Some(early) = early {
        early.settle();
    }
    // Only a copy when an `EarlyParts` kept its clone (it should not).
    let uniform = Arc::try_unwrap(uniform).unwrap_or_else(|shared| shared.as_ref().clone());
    times.0.extend(near_times.0);
    times.0.extend(away_times.0);
    t = times.record("union_parallel", t);

    on_stage("queries");
    points.extend(away_queries);
    orientation.extend(away_labels.0);
    class.extend(away_labels.1);
    let bin = bins(&orientation, &class, &shared.anchors);
    let mut queries = Queries {
        points: points.iter().map(|p| p.to_array()).collect(),
        sdf: sdf_values,
        orientation,
        class,
        bin,
        bin_offsets: Vec::new(),
        even: Vec::new(),
    };
    queries.arrange_with(cfg.direction_bins, seed, cfg.even_rounds)?;
    times.record("bins", t);
    let bust_rows = shared.bust_points.len();
    let (kept_hair, kept_bust) = kept_rows(hair_uniform, bust_rows, cfg.uniform_max_rows);

    let counts = serde_json::json!({
        "strands": strands,
        "cleaning": cleaning,
        "dense": dense.len(),
        "hair_mesh_faces": m_hair.mesh.faces.len(),
        "union": union_report,
        "surface_vertices": surface.vertices.len(),
        "surface_faces": surface.faces.len(),
        "salient_strands": salient_ids.len(),
        "salient": salient.len(),
        "uniform_hair": kept_hair,
        "uniform_bust": kept_bust,
        "uniform": uniform.len(),
        "uniform_hair_synthesised": hair_uniform,
        "uniform_bust_synthesised": bust_rows,
        "queries": queries.len(),
    });
    times.push("total", started.elapsed().as_secs_f64());
    Ok(Tuple {
        info: TupleInfo {
            name: name.to_string(),
            source: source.to_string(),
            frame: cfg.frame.clone(),
            hairtool_version: env!("CARGO_PKG_VERSION").to_string(),
            params: serde_json::to_value(cfg).unwrap_or_default(),
            tags: tags.map(|t| serde_json::to_value(t).unwrap_or_default()).unwrap_or_default(),
            counts,
            seconds: times.to_json(),
        },
        uniform,
        salient,
        queries,
        mesh_vertices: surface.vertices.iter().map(|p| p.to_array()).collect(),
        mesh_faces: surface.faces,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cleaning_counts_each_fault_and_keeps_the_rest_in_order() {
        let p = |x: f32| Vec3::new(x, 1.0, 0.0);
        let strands = [
            vec![p(0.0), p(0.1)],
            vec![p(0.0)],
            vec![p(0.0), Vec3::new(f32::NAN, 0.0, 0.0)],
            vec![],
            vec![p(0.2), p(0.2), p(0.2)],
            vec![p(0.3), p(0.3), p(0.4)],
            // Too short wins over non-finite, as the order of `Cleaning` says.
            vec![Vec3::splat(f32::INFINITY)],
        ];
        let mut hair = Hairstyle::from_strands(strands.iter().cloned());
        let c = clean(&mut hair);
        assert_eq!((c.strands_in, c.too_short, c.non_finite, c.zero_length, c.strands_kept), (7, 3, 1, 1, 2));
        assert_eq!(hair, Hairstyle::from_strands([strands[0].clone(), strands[5].clone()]));
        // Nothing to drop: nothing moves.
        let before = hair.clone();
        assert_eq!(clean(&mut hair).strands_kept, 2);
        assert_eq!(hair, before);
    }
}
