//! Field accuracy on held-out hairstyles (the paper's Table 1, SPEC section 5).
//!
//! For every hairstyle of the split: encode it (one fixed draw of the training sizes, FPS
//! from the first drawn point, the latent *mean* as code — no noise, no optimisation), decode
//! the orientation at its held-out hair points and compare with the ground-truth tangent:
//!
//! - **points**: the tuple's supervision queries of class 1 (hair), which the encoder never
//!   sees (default), or the hair rows (c = 1) of `P_uniform` (`EvalPoints::UniformHair`); at
//!   most `max_points` of them, a seeded subset;
//! - **orientation MSE**: mean over points and components of `(ô − o)²`, with ô the raw
//!   decoder output (the training loss's O term);
//! - **angular error**: `acos(clamp(ô/|ô| · o, −1, 1))` in degrees (strand direction
//!   matters, root → tip: a flipped tangent is 180°), its mean (MAE) and median per hairstyle.
//!
//! Each metric is then given as mean ± standard deviation (sample, n − 1) over the
//! hairstyles of a group: **curly** (manifest `tags.curl == "curly"`), **straight** (every
//! other hairstyle: `straight` *and* `wavy`, the paper's curly/straight split has no third
//! class), and **total**. `wavy` hairstyles are also counted separately in the report.

use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use crate::config::TrainConfig;
use crate::data::TupleSource;
use crate::error::Result;
use crate::model::Doae;
use crate::sampling::{curl_is_curly, draw, stream_rng, streams};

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
}

impl Default for EvalOptions {
    fn default() -> Self {
        Self { points: EvalPoints::HairQueries, max_points: 100_000, chunk: 16_384, seed: 0 }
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
    pub mse: f64,
    pub mean_angle_deg: f64,
    pub median_angle_deg: f64,
}

/// Mean and standard deviation over hairstyles.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct MeanStd {
    pub mean: f64,
    pub std: f64,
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
            "# Field accuracy, split `{}`\n\nCheckpoint `{}`; points: {}; mean ± std over hairstyles. \"straight\" counts straight and wavy ({} wavy).\n\n",
            self.split,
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

/// Evaluates `model` (without autodiff: `model.valid()`) on every hairstyle of `source`.
pub fn evaluate(
    model: &Doae,
    source: &dyn TupleSource,
    config: &TrainConfig,
    options: &EvalOptions,
    device: &Device,
    split: &str,
    checkpoint: &str,
) -> Result<EvalReport> {
    let m = config.model()?;
    let mut sampling = config.sampling.clone();
    sampling.random_fps_start = false;
    sampling.queries_per_iter = 1;
    let mut rows = Vec::with_capacity(source.len());
    for i in 0..source.len() {
        let t = source.get(i)?;
        let mut rng = stream_rng(options.seed, i as u64, streams::INFERENCE);
        let d = draw(&t, &sampling, m.tokens, &mut rng);
        let uniform =
            crate::model::Cloud::from_rows_and_tokens(&[&d.uniform], std::slice::from_ref(&d.uniform_tokens), device);
        let salient =
            crate::model::Cloud::from_rows_and_tokens(&[&d.salient], std::slice::from_ref(&d.salient_tokens), device);
        let (mean, _) = model.encode(uniform, salient);
        let (points, target): (Vec<[f32; 3]>, Vec<[f32; 3]>) = match options.points {
            EvalPoints::HairQueries => {
                let q = &t.queries;
                (0..q.len()).filter(|&k| q.class[k] == 1).map(|k| (q.points[k], q.orientation[k])).unzip()
            }
            EvalPoints::UniformHair => {
                t.uniform.iter().filter(|r| r[6] > 0.5).map(|r| ([r[0], r[1], r[2]], [r[3], r[4], r[5]])).unzip()
            }
        };
        let (points, target) = if options.max_points > 0 && points.len() > options.max_points {
            let pick = rand::seq::index::sample(&mut rng, points.len(), options.max_points).into_vec();
            (pick.iter().map(|&k| points[k]).collect(), pick.iter().map(|&k| target[k]).collect())
        } else {
            (points, target)
        };
        let decoded = model.decode_chunked(mean, &points, options.chunk);
        let (mse, mae, median) = orientation_errors(&decoded.orientation, &target);
        let curl = t.tags.get("curl").and_then(|c| c.as_str()).unwrap_or("").to_string();
        rows.push(HairstyleMetrics {
            name: t.name.clone(),
            curly: curl_is_curly(&t.tags),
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
        curly: GroupMetrics::of(&curly),
        straight: GroupMetrics::of(&straight),
        total: GroupMetrics::of(&all),
        wavy_in_straight: straight.iter().filter(|r| r.curl.eq_ignore_ascii_case("wavy")).count(),
        hairstyles: rows,
    })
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
}
