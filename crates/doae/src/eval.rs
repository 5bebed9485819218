//! Field accuracy on held-out hairstyles (the paper's Table 1, SPEC section 5).
//!
//! For every hairstyle of the split: encode it (one fixed draw of the training sizes, FPS
//! from the first drawn point, the latent *mean* as code — no noise, no optimisation), decode
//! the orientation at its held-out hair points and compare with the ground-truth tangent:
//!
//! - **points**: the tuple's supervision queries of class 1 (hair), which the encoder never
//!   sees (default), or the hair rows (c = 1) of `P_uniform` (`EvalPoints::UniformHair`); at
//!   most `max_points` of them, a seeded subset read as windows (every hair bin in proportion
//!   to its size; a run of the shuffled uniform cloud);
//! - **orientation MSE**: mean over points and components of `(ô − o)²`, with ô the raw
//!   decoder output (the training loss's O term);
//! - **angular error**: `acos(clamp(ô/|ô| · o, −1, 1))` in degrees (strand direction
//!   matters, root → tip: a flipped tangent is 180°), its mean (MAE) and median per hairstyle.
//!
//! Each metric is then given as mean ± standard deviation (sample, n − 1) over the
//! hairstyles of a group: **curly** (manifest `tags.curl == "curly"`), **straight** (every
//! other hairstyle: `straight` *and* `wavy`, the paper's curly/straight split has no third
//! class), and **total**. `wavy` hairstyles are also counted separately in the report.

use std::collections::HashMap;

use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::config::TrainConfig;
use crate::data::TupleSource;
use crate::error::{DoaeError, Result};
use crate::model::Doae;
use crate::sampling::{curl_is_curly, draw, hair_queries, stream_rng, streams, uniform_hair_rows};

/// Which hair points are scored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EvalPoints {
    /// Supervision queries with class 1 (held out from the encoder).
    #[default]
    HairQueries,
    /// Hair rows of the uniform cloud.
    UniformHair,
}

/// What predicts the orientation at the held-out points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Predictor {
    /// The trained model: encode the hairstyle, decode its latent mean (Table 1).
    #[default]
    Model,
    /// Baseline: the decoder of the training set's mean latent code (what inference starts
    /// from), the same code for every hairstyle.
    MeanLatent,
    /// Baseline: the ground-truth field of the nearest training hairstyle (largest IoU of the
    /// two hair occupancies at [`NEAREST_CELL_M`]); the orientation at a point is the tangent
    /// of that hairstyle's nearest hair row of `P_uniform`.
    NearestTraining,
}

impl Predictor {
    /// The name used in file names and reports.
    pub fn name(self) -> &'static str {
        match self {
            Predictor::Model => "model",
            Predictor::MeanLatent => "mean-latent",
            Predictor::NearestTraining => "nearest-training",
        }
    }
}

/// Cell of the hair occupancy that picks the nearest training hairstyle, and of the hash grid
/// that finds its nearest hair row.
pub const NEAREST_CELL_M: f32 = 0.01;

/// Hair rows of `P_uniform` the nearest-training baseline reads per hairstyle (a random subset
/// of the shuffled cloud: occupancy at 1 cm needs far fewer than a tuple stores).
pub const NEAREST_ROWS: usize = 262_144;

/// How [`evaluate`] runs.
#[derive(Debug, Clone)]
pub struct EvalOptions {
    pub points: EvalPoints,
    /// At most this many points per hairstyle (0: all).
    pub max_points: usize,
    /// Queries decoded at once.
    pub chunk: usize,
    /// Seeds the encoder draw and the point subset.
    pub seed: u64,
    pub predictor: Predictor,
}

impl Default for EvalOptions {
    fn default() -> Self {
        Self {
            points: EvalPoints::HairQueries,
            max_points: 100_000,
            chunk: 16_384,
            seed: 0,
            predictor: Predictor::Model,
        }
    }
}

/// The metrics of one hairstyle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HairstyleMetrics {
    pub name: String,
    /// The `curl` tag as written ("straight", "wavy", "curly", or "" when absent).
    pub curl: String,
    pub curly: bool,
    pub points: usize,
    #[serde(deserialize_with = "null_as_nan")]
    pub mse: f64,
    #[serde(deserialize_with = "null_as_nan")]
    pub mean_angle_deg: f64,
    #[serde(deserialize_with = "null_as_nan")]
    pub median_angle_deg: f64,
}

/// Mean and standard deviation over hairstyles (NaN over none).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct MeanStd {
    #[serde(deserialize_with = "null_as_nan")]
    pub mean: f64,
    #[serde(deserialize_with = "null_as_nan")]
    pub std: f64,
}

/// serde_json writes a NaN as `null`; this reads `null` back as NaN, so a report reads back
/// what was written (a group without hairstyles has NaN metrics).
fn null_as_nan<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

impl MeanStd {
    /// Over the finite values (a hairstyle without hair points has none and is left out).
    fn of(values: &[f64]) -> Self {
        let values: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
        if values.is_empty() {
            return Self { mean: f64::NAN, std: f64::NAN };
        }
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let std = if values.len() > 1 {
            (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
        } else {
            0.0
        };
        Self { mean, std }
    }
}

/// One row of Table 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroupMetrics {
    pub hairstyles: usize,
    pub mse: MeanStd,
    pub mean_angle_deg: MeanStd,
    pub median_angle_deg: MeanStd,
}

impl GroupMetrics {
    fn of(rows: &[&HairstyleMetrics]) -> Self {
        let col = |f: fn(&HairstyleMetrics) -> f64| rows.iter().map(|r| f(r)).collect::<Vec<_>>();
        Self {
            hairstyles: rows.len(),
            mse: MeanStd::of(&col(|r| r.mse)),
            mean_angle_deg: MeanStd::of(&col(|r| r.mean_angle_deg)),
            median_angle_deg: MeanStd::of(&col(|r| r.median_angle_deg)),
        }
    }
}

/// The evaluation of a split.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    pub split: String,
    pub checkpoint: String,
    pub points: EvalPoints,
    #[serde(default)]
    pub predictor: Predictor,
    pub curly: GroupMetrics,
    /// Straight and wavy.
    pub straight: GroupMetrics,
    pub total: GroupMetrics,
    /// How many of the "straight" hairstyles are tagged wavy.
    pub wavy_in_straight: usize,
    pub hairstyles: Vec<HairstyleMetrics>,
}

impl EvalReport {
    /// Table 1 as markdown.
    pub fn to_markdown(&self) -> String {
        let mut s = format!(
            "# Field accuracy, split `{}`\n\nPredictor: {}; checkpoint `{}`; points: {}; mean ± std over hairstyles. \"straight\" counts straight and wavy ({} wavy).\n\n",
            self.split,
            match self.predictor {
                Predictor::Model => "the model (encode → latent mean → decode)",
                Predictor::MeanLatent => "baseline: decoder of the training set's mean latent",
                Predictor::NearestTraining => "baseline: field of the nearest training hairstyle (hair-occupancy IoU)",
            },
            self.checkpoint,
            match self.points {
                EvalPoints::HairQueries => "held-out hair queries (class 1)",
                EvalPoints::UniformHair => "hair points of the uniform cloud",
            },
            self.wavy_in_straight
        );
        s.push_str("| group | hairstyles | orientation MSE | mean angular error (°) | median angular error (°) |\n|---|---:|---:|---:|---:|\n");
        for (name, g) in [("curly", &self.curly), ("straight", &self.straight), ("total", &self.total)] {
            if g.hairstyles == 0 {
                s.push_str(&format!("| {name} | 0 | – | – | – |\n"));
                continue;
            }
            s.push_str(&format!(
                "| {name} | {} | {:.4} ± {:.4} | {:.2} ± {:.2} | {:.2} ± {:.2} |\n",
                g.hairstyles,
                g.mse.mean,
                g.mse.std,
                g.mean_angle_deg.mean,
                g.mean_angle_deg.std,
                g.median_angle_deg.mean,
                g.median_angle_deg.std
            ));
        }
        s
    }
}

/// Orientation MSE, mean and median angle (degrees) of predictions against unit targets.
pub fn orientation_errors(predicted: &[[f32; 3]], target: &[[f32; 3]]) -> (f64, f64, f64) {
    let n = predicted.len().min(target.len());
    if n == 0 {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    let mut sq = 0.0f64;
    let mut angles = Vec::with_capacity(n);
    for (p, t) in predicted.iter().zip(target) {
        let p = [p[0] as f64, p[1] as f64, p[2] as f64];
        let t = [t[0] as f64, t[1] as f64, t[2] as f64];
        sq += (0..3).map(|k| (p[k] - t[k]).powi(2)).sum::<f64>();
        let (np, nt) =
            ((p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt(), (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt());
        let cos = if np > 0.0 && nt > 0.0 { (p[0] * t[0] + p[1] * t[1] + p[2] * t[2]) / (np * nt) } else { 0.0 };
        angles.push(cos.clamp(-1.0, 1.0).acos().to_degrees());
    }
    angles.sort_unstable_by(f64::total_cmp);
    let median = if n % 2 == 1 { angles[n / 2] } else { 0.5 * (angles[n / 2 - 1] + angles[n / 2]) };
    (sq / (3 * n) as f64, angles.iter().sum::<f64>() / n as f64, median)
}

/// What the baselines need besides the model.
#[derive(Default)]
pub struct BaselineInputs<'a> {
    /// The checkpoint's mean latent `[1, 2T, latent]` ([`Predictor::MeanLatent`]).
    pub mean_latent: Option<Tensor<3>>,
    /// The training split ([`Predictor::NearestTraining`]).
    pub train: Option<&'a dyn TupleSource>,
}

/// Evaluates `options.predictor` (the model without autodiff: `model.valid()`, or a
/// baseline) on every hairstyle of `source`.
#[allow(clippy::too_many_arguments)]
pub fn evaluate(
    model: &Doae,
    source: &dyn TupleSource,
    config: &TrainConfig,
    options: &EvalOptions,
    device: &Device,
    split: &str,
    checkpoint: &str,
    baselines: &BaselineInputs<'_>,
) -> Result<EvalReport> {
    let nearest = match options.predictor {
        Predictor::NearestTraining => {
            let train = baselines.train.ok_or_else(|| DoaeError::Data {
                what: "the nearest-training baseline needs the training split".into(),
            })?;
            Some(NearestIndex::new(train)?)
        }
        _ => None,
    };
    let mean_latent = match options.predictor {
        Predictor::MeanLatent => Some(baselines.mean_latent.clone().ok_or_else(|| DoaeError::Data {
            what: "the checkpoint has no mean latent (mean_latent.bpk; it is saved with the final checkpoint)".into(),
        })?),
        _ => None,
    };
    let m = config.model()?;
    let mut sampling = config.sampling.clone();
    sampling.random_fps_start = false;
    sampling.queries_per_iter = 1;
    let mut rows = Vec::with_capacity(source.len());
    for i in 0..source.len() {
        let mut src = source.open(i)?;
        let mut rng = stream_rng(options.seed, i as u64, streams::INFERENCE);
        let d = draw(src.as_mut(), &sampling, m.tokens, &mut rng)?;
        let uniform =
            crate::model::Cloud::from_rows_and_tokens(&[&d.uniform], std::slice::from_ref(&d.uniform_tokens), device);
        let salient =
            crate::model::Cloud::from_rows_and_tokens(&[&d.salient], std::slice::from_ref(&d.salient_tokens), device);
        let (mean, _) = model.encode(uniform, salient);
        // Only the evaluated rows are read: a uniform sample of at most `max_points`.
        let (points, target): (Vec<[f32; 3]>, Vec<[f32; 3]>) = match options.points {
            EvalPoints::HairQueries => {
                let q = hair_queries(src.as_mut(), options.max_points, &mut rng)?;
                (q.points, q.orientation)
            }
            EvalPoints::UniformHair => uniform_hair_rows(src.as_mut(), options.max_points, &mut rng)?
                .iter()
                .map(|r| ([r[0], r[1], r[2]], [r[3], r[4], r[5]]))
                .unzip(),
        };
        let predicted = match options.predictor {
            Predictor::Model => model.decode_chunked(mean, &points, options.chunk).orientation,
            Predictor::MeanLatent => match &mean_latent {
                Some(z) => model.decode_chunked(z.clone(), &points, options.chunk).orientation,
                None => Vec::new(),
            },
            Predictor::NearestTraining => match &nearest {
                Some(index) => {
                    let rows = uniform_hair_rows(src.as_mut(), NEAREST_ROWS, &mut rng)?;
                    index.predict(&rows, &points)
                }
                None => Vec::new(),
            },
        };
        let tags = source.tags(i);
        let (mse, mae, median) = orientation_errors(&predicted, &target);
        let curl = tags.get("curl").and_then(|c| c.as_str()).unwrap_or("").to_string();
        rows.push(HairstyleMetrics {
            name: source.name(i),
            curly: curl_is_curly(&tags),
            curl,
            points: points.len(),
            mse,
            mean_angle_deg: mae,
            median_angle_deg: median,
        });
    }
    let curly: Vec<&HairstyleMetrics> = rows.iter().filter(|r| r.curly).collect();
    let straight: Vec<&HairstyleMetrics> = rows.iter().filter(|r| !r.curly).collect();
    let all: Vec<&HairstyleMetrics> = rows.iter().collect();
    Ok(EvalReport {
        split: split.to_string(),
        checkpoint: checkpoint.to_string(),
        points: options.points,
        predictor: options.predictor,
        curly: GroupMetrics::of(&curly),
        straight: GroupMetrics::of(&straight),
        total: GroupMetrics::of(&all),
        wavy_in_straight: straight.iter().filter(|r| r.curl.eq_ignore_ascii_case("wavy")).count(),
        hairstyles: rows,
    })
}

/// Hair occupancy cells of a cloud's hair rows (`c = 1`).
fn hair_cells(rows: &[[f32; 7]]) -> Vec<[i32; 3]> {
    let mut cells: Vec<[i32; 3]> = rows.iter().filter(|r| r[6] > 0.5).map(|r| cell_of([r[0], r[1], r[2]])).collect();
    cells.sort_unstable();
    cells.dedup();
    cells
}

fn cell_of(p: [f32; 3]) -> [i32; 3] {
    [0, 1, 2].map(|k| (p[k] / NEAREST_CELL_M).floor() as i32)
}

/// IoU of two sorted, deduplicated cell lists.
fn cell_iou(a: &[[i32; 3]], b: &[[i32; 3]]) -> f64 {
    let (mut i, mut j, mut both) = (0, 0, 0usize);
    while i < a.len() && j < b.len() {
        match a[i].cmp(&b[j]) {
            std::cmp::Ordering::Less => i += 1,
            std::cmp::Ordering::Greater => j += 1,
            std::cmp::Ordering::Equal => {
                both += 1;
                i += 1;
                j += 1;
            }
        }
    }
    let union = a.len() + b.len() - both;
    if union == 0 {
        0.0
    } else {
        both as f64 / union as f64
    }
}

/// Hair rows (position, tangent) hashed by their occupancy cell.
type RowsByCell = HashMap<[i32; 3], Vec<[f32; 6]>>;

/// The training hairstyles' hair occupancies and hair rows, for the nearest-training baseline.
struct NearestIndex {
    /// Per training hairstyle: occupancy cells, and its hair rows hashed by cell.
    hairstyles: Vec<(Vec<[i32; 3]>, RowsByCell)>,
}

impl NearestIndex {
    fn new(train: &dyn TupleSource) -> Result<Self> {
        if train.is_empty() {
            return Err(DoaeError::Data { what: "the training split is empty".into() });
        }
        let mut hairstyles = Vec::with_capacity(train.len());
        for i in 0..train.len() {
            let mut rng = stream_rng(0, i as u64, streams::INFERENCE);
            let rows = uniform_hair_rows(train.open(i)?.as_mut(), NEAREST_ROWS, &mut rng)?;
            let mut grid: HashMap<[i32; 3], Vec<[f32; 6]>> = HashMap::new();
            for r in &rows {
                grid.entry(cell_of([r[0], r[1], r[2]])).or_default().push([r[0], r[1], r[2], r[3], r[4], r[5]]);
            }
            hairstyles.push((hair_cells(&rows), grid));
        }
        Ok(Self { hairstyles })
    }

    /// Tangents at `points` from the training hairstyle whose hair occupancy best matches
    /// `uniform`'s; zero where it has no hair row within two cells.
    fn predict(&self, uniform: &[[f32; 7]], points: &[[f32; 3]]) -> Vec<[f32; 3]> {
        let cells = hair_cells(uniform);
        let best = self
            .hairstyles
            .iter()
            .map(|(c, _)| cell_iou(&cells, c))
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(i, _)| i)
            .unwrap_or(0);
        let grid = &self.hairstyles[best].1;
        points
            .iter()
            .map(|&p| {
                let c = cell_of(p);
                let mut found: Option<(f32, [f32; 3])> = None;
                for reach in [1, 2] {
                    for dz in -reach..=reach {
                        for dy in -reach..=reach {
                            for dx in -reach..=reach {
                                let Some(rows) = grid.get(&[c[0] + dx, c[1] + dy, c[2] + dz]) else { continue };
                                for r in rows {
                                    let d = (r[0] - p[0]).powi(2) + (r[1] - p[1]).powi(2) + (r[2] - p[2]).powi(2);
                                    if found.is_none_or(|(best, _)| d < best) {
                                        found = Some((d, [r[3], r[4], r[5]]));
                                    }
                                }
                            }
                        }
                    }
                    if found.is_some() {
                        break;
                    }
                }
                found.map(|f| f.1).unwrap_or([0.0; 3])
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angular_errors_of_known_rotations() {
        let t = vec![[0.0, -1.0, 0.0]; 4];
        let a = 10f32.to_radians();
        let p = vec![[a.sin(), -a.cos(), 0.0], [0.0, -2.0, 0.0], [0.0, 1.0, 0.0], [2.0 * a.sin(), -2.0 * a.cos(), 0.0]];
        let (mse, mean, median) = orientation_errors(&p, &t);
        assert!((mean - (10.0 + 0.0 + 180.0 + 10.0) / 4.0).abs() < 1e-3, "{mean}");
        assert!((median - 10.0).abs() < 1e-3, "{median}");
        assert!(mse > 0.0);
        let s = MeanStd::of(&[1.0, 3.0]);
        assert_eq!((s.mean, s.std), (2.0, 2f64.sqrt()));
    }

    /// A report with an empty group (NaN metrics, written as null) reads back.
    #[test]
    fn reports_with_empty_groups_read_back() {
        let h = HairstyleMetrics {
            name: "a".into(),
            curl: "straight".into(),
            curly: false,
            points: 0,
            mse: f64::NAN,
            mean_angle_deg: 1.5,
            median_angle_deg: 1.0,
        };
        let g = GroupMetrics::of(&[&h]);
        let report = EvalReport {
            split: "test".into(),
            checkpoint: "ckpt".into(),
            points: EvalPoints::HairQueries,
            predictor: Predictor::Model,
            curly: GroupMetrics::of(&[]),
            straight: g.clone(),
            total: g,
            wavy_in_straight: 0,
            hairstyles: vec![h],
        };
        let text = serde_json::to_string(&report).expect("json");
        assert!(text.contains("null"), "{text}");
        let back: EvalReport = serde_json::from_str(&text).expect("reads back");
        assert!(back.curly.mse.mean.is_nan() && back.curly.hairstyles == 0);
        assert!(back.hairstyles[0].mse.is_nan());
        assert_eq!(back.total.mean_angle_deg.mean, 1.5);
    }

    #[test]
    fn cell_iou_counts_shared_cells() {
        let a = vec![[0, 0, 0], [0, 0, 1], [1, 2, 3]];
        let b = vec![[0, 0, 1], [1, 2, 3], [5, 5, 5], [6, 6, 6]];
        assert!((cell_iou(&a, &b) - 2.0 / 5.0).abs() < 1e-12);
        assert_eq!(cell_iou(&a, &a), 1.0);
        assert_eq!(cell_iou(&[], &[]), 0.0);
    }
}
