//! The report of `hairtool demo`: `report.md` and `report.html` in the demo's folder, written
//! from the files the stages left there (eval JSONs, the run's metrics, each case's
//! `truth.json` and each reconstruction's `report.json`). Images are referenced by paths
//! relative to the report, so the folder can be moved or zipped as a whole.
//!
//! The JSON files are read as the types that wrote them ([`EvalReport`], [`InferReport`],
//! [`CaseTruth`]), so a renamed field is a compile error here rather than an empty cell.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};
use hairtool_doae::eval::{GroupMetrics, MeanStd};
use hairtool_doae::EvalReport;
use hairtool_infer::fit::Similarity;
use hairtool_reconstruct::case::CaseTruth;
use hairtool_reconstruct::InferReport;
use serde::de::DeserializeOwned;

/// A file of the demo folder, relative to the report.
#[derive(Debug, Clone)]
pub struct Link {
    pub label: String,
    pub path: String,
}

/// One stage's line in the timings table.
#[derive(Debug, Clone)]
pub struct StageRow {
    pub name: String,
    /// Wall-clock seconds (of the invocation that ran it); `None` when unknown.
    pub seconds: Option<f64>,
    /// Whether this invocation ran it, or found it complete from an earlier one.
    pub ran_now: bool,
    pub note: String,
}

/// Hairstyles per split and curliness class.
#[derive(Debug, Clone, Default)]
pub struct DatasetSummary {
    /// `(split, total, curly, straight, wavy)`.
    pub splits: Vec<(String, usize, usize, usize, usize)>,
}

/// What the training did.
#[derive(Debug, Clone, Default)]
pub struct TrainingSummary {
    pub iterations: usize,
    pub budget_minutes: f64,
    pub train_seconds: f64,
    pub seconds_per_iteration: Option<f64>,
    pub first_loss: Option<f64>,
    pub last_loss: Option<f64>,
    pub last_val_loss: Option<f64>,
    pub checkpoint: String,
}

/// One predictor's row group of Table 1.
#[derive(Debug, Clone)]
pub struct EvalRow {
    pub predictor: String,
    pub file: String,
    /// curly, straight, total (a group without hairstyles has NaN metrics).
    pub groups: [GroupMetrics; 3],
}

/// Table 1: the model and the two baselines on one split.
#[derive(Debug, Clone, Default)]
pub struct Table1 {
    pub split: String,
    pub rows: Vec<EvalRow>,
}

/// One inference case: Table 2's metrics and the pictures.
#[derive(Debug, Clone, Default)]
pub struct CaseRow {
    pub name: String,
    pub curl: String,
    pub iou: Option<f64>,
    pub orientation_error_deg: Option<f64>,
    pub line_orientation_error_deg: Option<f64>,
    pub iou_before_refinement: Option<f64>,
    pub orientation_error_before_refinement_deg: Option<f64>,
    /// Strands written (the refined pass's when the refinement was kept, else the first's).
    pub strands: Option<usize>,
    pub seconds: Option<f64>,
    /// The fit against the case's known similarity: rotation (°), relative scale, translation (mm).
    pub fit_rotation_deg: Option<f64>,
    pub fit_scale_error: Option<f64>,
    pub fit_translation_mm: Option<f64>,
    pub warnings: Vec<String>,
    pub strand_map: String,
    pub maps: String,
    pub reconstruction_views: String,
    pub truth_views: String,
    pub folder: String,
}

impl CaseRow {
    /// Table 2's metrics of a reconstruction.
    pub fn fill(&mut self, report: &InferReport) {
        let a = &report.image_agreement;
        self.iou = Some(a.iou);
        self.orientation_error_deg = a.orientation_error_deg;
        self.line_orientation_error_deg = a.line_orientation_error_deg;
        let b = report.image_agreement_before_refinement.as_ref();
        self.iou_before_refinement = b.map(|b| b.iou);
        self.orientation_error_before_refinement_deg = b.and_then(|b| b.orientation_error_deg);
        self.seconds = Some(report.total_seconds);
        self.strands = Some(report.strands);
        self.warnings = report.warnings.clone();
    }

    /// The fit error of infer's transform (input → bust) against the case's known one.
    pub fn fill_fit(&mut self, transform: &Similarity, truth: &CaseTruth) {
        let e = FitError::of(transform, &truth.bust_from_lrm);
        self.fit_rotation_deg = Some(e.rotation_deg);
        self.fit_scale_error = Some(e.scale_error);
        self.fit_translation_mm = Some(e.translation_mm);
    }
}

/// How far a found similarity is from the known one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitError {
    /// Angle of the rotation between the two rotations, degrees.
    pub rotation_deg: f64,
    /// `s / s0 − 1` (signed: positive when the found scale is too large).
    pub scale_error: f64,
    /// Distance between the two translations, millimetres.
    pub translation_mm: f64,
}

impl FitError {
    pub fn of(found: &Similarity, truth: &Similarity) -> Self {
        Self {
            rotation_deg: f64::from(found.rotation_angle_deg_to(truth)),
            scale_error: f64::from(found.scale) / f64::from(truth.scale) - 1.0,
            translation_mm: (found.translation.as_dvec3() - truth.translation.as_dvec3()).length() * 1000.0,
        }
    }
}

/// Everything the report shows.
#[derive(Debug, Clone, Default)]
pub struct Report {
    pub version: String,
    pub commit: String,
    pub created_utc: String,
    pub command_line: String,
    /// The demo's settings, `(flag, value)`.
    pub settings: Vec<(String, String)>,
    /// The configuration files (their text is shown in the HTML).
    pub configs: Vec<(Link, String)>,
    pub stages: Vec<StageRow>,
    /// The subcommands the stages ran, as command lines.
    pub commands: Vec<String>,
    pub dataset: DatasetSummary,
    pub styles: Vec<Link>,
    pub training: Option<TrainingSummary>,
    pub loss_curve: Option<String>,
    pub table1: Table1,
    pub cases: Vec<CaseRow>,
    pub notes: Vec<String>,
}

/// Reads a JSON file the project wrote as the type `T` that wrote it.
pub fn read_report<T: DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    parse_report(&text, path)
}

/// Parses the text of `path` as `T`.
fn parse_report<T: DeserializeOwned>(text: &str, path: &Path) -> Result<T> {
    let name = std::any::type_name::<T>().rsplit("::").next().unwrap_or("report");
    serde_json::from_str(text).with_context(|| format!("reading the {name} in {}", path.display()))
}

/// Reads one `eval-<split>[-<predictor>].json`.
pub fn load_eval(path: &Path, predictor: &str, file: &str) -> Result<EvalRow> {
    let r: EvalReport = read_report(path)?;
    Ok(EvalRow { predictor: predictor.to_string(), file: file.to_string(), groups: [r.curly, r.straight, r.total] })
}

/// Fills a case's row from the reconstruction's `report.json` and, for the fit error, the
/// case's `truth.json`; returns the notes for the report. A report that cannot be read leaves
/// the row empty; a truth file that cannot be read leaves the fit error empty, and one that is
/// there but does not parse also gets a note.
pub fn load_case_metrics(row: &mut CaseRow, infer_report: &Path, truth: &Path) -> Vec<String> {
    let report: InferReport = match read_report(infer_report) {
        Ok(r) => r,
        Err(err) => return vec![format!("No Table 2 row for {}: {err:#}", row.name)],
    };
    row.fill(&report);
    let Ok(text) = std::fs::read_to_string(truth) else { return Vec::new() };
    match parse_report::<CaseTruth>(&text, truth) {
        Ok(t) => {
            row.fill_fit(&report.transform, &t);
            Vec::new()
        }
        Err(err) => vec![format!("No fit error for {}: {err:#}", row.name)],
    }
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.filter(|x| x.is_finite()).map_or_else(|| "–".to_string(), |x| format!("{x:.digits$}"))
}

/// `mean ± std`; "–" for the NaN of a group without hairstyles.
fn pm(m: MeanStd, digits: usize) -> String {
    let finite = |x: f64| Some(x).filter(|x| x.is_finite());
    match (finite(m.mean), finite(m.std)) {
        (Some(a), Some(s)) => format!("{a:.digits$} ± {s:.digits$}"),
        (Some(a), None) => format!("{a:.digits$}"),
        _ => "–".to_string(),
    }
}

fn mean_of(values: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    let v: Vec<f64> = values.flatten().filter(|x| x.is_finite()).collect();
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

fn duration(seconds: Option<f64>) -> String {
    match seconds {
        None => "–".to_string(),
        Some(s) if s >= 90.0 => format!("{s:.0} s ({:.1} min)", s / 60.0),
        Some(s) => format!("{s:.1} s"),
    }
}

const GROUPS: [&str; 3] = ["curly", "straight", "total"];

/// A table as rows of cells (the first row is the header), for both writers.
struct Table {
    header: Vec<String>,
    rows: Vec<Vec<String>>,
    /// Right-aligned columns.
    numeric: Vec<bool>,
}

impl Table {
    fn markdown(&self) -> String {
        let mut s = format!("| {} |\n|", self.header.join(" | "));
        for (i, _) in self.header.iter().enumerate() {
            s.push_str(if self.numeric.get(i).copied().unwrap_or(false) { "---:|" } else { "---|" });
        }
        s.push('\n');
        for r in &self.rows {
            let cells: Vec<String> = r.iter().map(|c| c.replace('|', "\\|")).collect();
            let _ = writeln!(s, "| {} |", cells.join(" | "));
        }
        s
    }

    fn html(&self) -> String {
        let mut s = String::from("<table>\n<tr>");
        for h in &self.header {
            let _ = write!(s, "<th>{}</th>", esc(h));
        }
        s.push_str("</tr>\n");
        for r in &self.rows {
            s.push_str("<tr>");
            for (i, c) in r.iter().enumerate() {
                let class = if self.numeric.get(i).copied().unwrap_or(false) { " class=\"num\"" } else { "" };
                let _ = write!(s, "<td{class}>{}</td>", esc(c));
            }
            s.push_str("</tr>\n");
        }
        s.push_str("</table>\n");
        s
    }
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

impl Report {
    fn stage_table(&self) -> Table {
        let total: f64 = self.stages.iter().filter_map(|s| s.seconds).sum();
        let mut rows: Vec<Vec<String>> = self
            .stages
            .iter()
            .map(|s| {
                vec![
                    s.name.clone(),
                    duration(s.seconds),
                    if s.ran_now { "ran now".into() } else { "complete from an earlier run".into() },
                    s.note.clone(),
                ]
            })
            .collect();
        rows.push(vec!["all stages".into(), duration(Some(total)), String::new(), String::new()]);
        Table {
            header: vec!["stage".into(), "time".into(), "status".into(), "what".into()],
            rows,
            numeric: vec![false, true, false, false],
        }
    }

    fn dataset_table(&self) -> Table {
        Table {
            header: ["split", "hairstyles", "curly", "straight", "wavy"].map(String::from).to_vec(),
            rows: self
                .dataset
                .splits
                .iter()
                .map(|(s, n, c, st, w)| vec![s.clone(), n.to_string(), c.to_string(), st.to_string(), w.to_string()])
                .collect(),
            numeric: vec![false, true, true, true, true],
        }
    }

    fn table1(&self) -> Table {
        let mut rows = Vec::new();
        for r in &self.table1.rows {
            for (name, g) in GROUPS.iter().zip(&r.groups) {
                rows.push(vec![
                    r.predictor.clone(),
                    (*name).to_string(),
                    g.hairstyles.to_string(),
                    pm(g.mse, 4),
                    pm(g.mean_angle_deg, 2),
                    pm(g.median_angle_deg, 2),
                ]);
            }
        }
        Table {
            header: [
                "predictor",
                "group",
                "hairstyles",
                "orientation MSE",
                "mean angular error (°)",
                "median angular error (°)",
            ]
            .map(String::from)
            .to_vec(),
            rows,
            numeric: vec![false, false, true, true, true, true],
        }
    }

    fn table2(&self) -> Table {
        let mut rows: Vec<Vec<String>> = self
            .cases
            .iter()
            .map(|c| {
                vec![
                    c.name.clone(),
                    c.curl.clone(),
                    opt(c.iou, 3),
                    opt(c.orientation_error_deg, 1),
                    opt(c.line_orientation_error_deg, 1),
                    format!(
                        "{} / {}",
                        opt(c.iou_before_refinement, 3),
                        opt(c.orientation_error_before_refinement_deg, 1)
                    ),
                    format!(
                        "{}° / {} % / {} mm",
                        opt(c.fit_rotation_deg, 2),
                        opt(c.fit_scale_error.map(|e| e * 100.0), 2),
                        opt(c.fit_translation_mm, 2)
                    ),
                    c.strands.map_or_else(|| "–".into(), |s| s.to_string()),
                    duration(c.seconds),
                ]
            })
            .collect();
        if self.cases.len() > 1 {
            let m = |f: fn(&CaseRow) -> Option<f64>| mean_of(self.cases.iter().map(f));
            rows.push(vec![
                "mean".into(),
                String::new(),
                opt(m(|c| c.iou), 3),
                opt(m(|c| c.orientation_error_deg), 1),
                opt(m(|c| c.line_orientation_error_deg), 1),
                format!(
                    "{} / {}",
                    opt(m(|c| c.iou_before_refinement), 3),
                    opt(m(|c| c.orientation_error_before_refinement_deg), 1)
                ),
                format!(
                    "{}° / {} % / {} mm",
                    opt(m(|c| c.fit_rotation_deg), 2),
                    opt(m(|c| c.fit_scale_error.map(f64::abs)).map(|e| e * 100.0), 2),
                    opt(m(|c| c.fit_translation_mm), 2)
                ),
                String::new(),
                duration(m(|c| c.seconds)),
            ]);
        }
        Table {
            header: [
                "case",
                "curl",
                "IoU ↑",
                "Ori-Err (°) ↓",
                "line error (°)",
                "before refinement: IoU / Ori-Err",
                "fit error: rotation / scale / translation",
                "strands",
                "time",
            ]
            .map(String::from)
            .to_vec(),
            rows,
            numeric: vec![false, false, true, true, true, true, true, true, true],
        }
    }

    fn training_lines(&self) -> Vec<String> {
        let Some(t) = &self.training else { return vec!["No training summary (the run has no metrics).".into()] };
        let mut v = vec![format!(
            "{} iterations in {} (budget {:.1} min{}), checkpoint `{}`.",
            t.iterations,
            duration(Some(t.train_seconds)),
            t.budget_minutes,
            t.seconds_per_iteration.map(|s| format!(", {s:.2} s per iteration")).unwrap_or_default(),
            t.checkpoint
        )];
        v.push(format!(
            "Training loss {} → {}; last validation loss {}.",
            t.first_loss.map_or("–".into(), |l| format!("{l:.3e}")),
            t.last_loss.map_or("–".into(), |l| format!("{l:.3e}")),
            t.last_val_loss.map_or("–".into(), |l| format!("{l:.3e}"))
        ));
        v
    }

    fn header_lines(&self) -> Vec<String> {
        vec![
            format!("hairtool {} (commit `{}`), {}", self.version, self.commit, self.created_utc),
            format!("Command: `{}`", self.command_line),
            format!(
                "Settings: {}",
                self.settings.iter().map(|(k, v)| format!("`--{k} {v}`")).collect::<Vec<_>>().join(", ")
            ),
        ]
    }

    /// `report.md`.
    pub fn to_markdown(&self) -> String {
        let mut s = String::from("# hairtool demo report\n\n");
        for l in self.header_lines() {
            let _ = writeln!(s, "{l}  ");
        }
        s.push_str("\nConfigurations: ");
        s.push_str(
            &self.configs.iter().map(|(l, _)| format!("[{}]({})", l.label, l.path)).collect::<Vec<_>>().join(", "),
        );
        s.push_str(". The HTML version of this report shows them inline.\n\n");
        s.push_str("Every stage ran the real subcommand in-process (no demo-only code paths); the commands are listed at the end.\n\n");
        s.push_str("## Stages\n\n");
        s.push_str(&self.stage_table().markdown());
        s.push_str("\n## Dataset\n\nA procedural collection of mixed styles grown on the procedural bust, synthesised into training tuples; splits by a stable hash of the name, curliness classes from the strands' geometry (`tags.curl`).\n\n");
        s.push_str(&self.dataset_table().markdown());
        if !self.styles.is_empty() {
            s.push_str("\nOne hairstyle of each style (front, side, back):\n\n");
            for l in &self.styles {
                let _ = writeln!(s, "![{}]({})", l.label, l.path);
            }
        }
        s.push_str("\n## Training\n\n");
        for l in self.training_lines() {
            let _ = writeln!(s, "{l}  ");
        }
        if let Some(p) = &self.loss_curve {
            let _ = writeln!(s, "\n![loss curve (train and validation)]({p})");
        }
        let _ = write!(
            s,
            "\n## Table 1: field accuracy (split `{}`)\n\nOrientation MSE and angular error at the held-out hair queries, mean ± std over hairstyles; \"straight\" counts straight and wavy. The baselines: mean-latent decodes the training set's mean latent code; nearest-training is the ground-truth field of the training hairstyle whose hair occupancy overlaps most.\n\n",
            self.table1.split
        );
        s.push_str(&self.table1().markdown());
        if !self.table1.rows.is_empty() {
            let files: Vec<String> = self.table1.rows.iter().map(|r| format!("[{}]({})", r.file, r.file)).collect();
            let _ = writeln!(s, "\nFrom {}.", files.join(", "));
        }
        s.push_str("\n## Table 2: image agreement of the reconstructions\n\nEach case is a held-out hairstyle made into an inference input by `hairtool case` (its surface moved by a random similarity plays the LRM mesh; its strands rendered give the strand map, mask and camera); `hairtool infer` reconstructs strands, and they are rendered under the input camera: IoU of the silhouettes and the directed orientation error over the pixels both call hair. The fit error compares infer's transform with the known similarity.\n\n");
        s.push_str(&self.table2().markdown());
        for c in &self.cases {
            let _ = write!(
                s,
                "\n### {} ({})\n\nIoU {}, orientation error {}°. Files: [{}]({}).\n\n",
                c.name,
                c.curl,
                opt(c.iou, 3),
                opt(c.orientation_error_deg, 1),
                c.folder,
                c.folder
            );
            for w in &c.warnings {
                let _ = writeln!(s, "> warning: {w}\n");
            }
            let _ = writeln!(s, "Input strand map | input map, the reconstruction's map, masks\n---|---");
            let _ = writeln!(s, "![input strand map]({}) | ![maps]({})\n", c.strand_map, c.maps);
            let _ = writeln!(
                s,
                "Reconstruction (front, left, back, right):\n\n![reconstruction]({})\n",
                c.reconstruction_views
            );
            let _ = writeln!(s, "Ground truth (front, left, back, right):\n\n![ground truth]({})", c.truth_views);
        }
        if !self.notes.is_empty() {
            s.push_str("\n## Notes\n\n");
            for n in &self.notes {
                let _ = writeln!(s, "- {n}");
            }
        }
        s.push_str("\n## Commands\n\nWhat the stages ran (the same as typing them):\n\n```sh\n");
        for c in &self.commands {
            let _ = writeln!(s, "hairtool {c}");
        }
        s.push_str("```\n");
        s
    }

    /// `report.html`: self-contained apart from the images, referenced by relative path.
    pub fn to_html(&self) -> String {
        let mut s = String::from(concat!(
            "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n",
            "<title>hairtool demo report</title>\n<style>\n",
            "body { font-family: system-ui, sans-serif; max-width: 1200px; margin: 2em auto; padding: 0 1em; color: #222; }\n",
            "table { border-collapse: collapse; margin: 1em 0; }\n",
            "th, td { border: 1px solid #ccc; padding: 0.3em 0.6em; }\n",
            "th { background: #f2f2f2; } td.num { text-align: right; font-variant-numeric: tabular-nums; }\n",
            "img { max-width: 100%; } figure { margin: 0.5em 0; } figcaption { font-size: 0.9em; color: #555; }\n",
            ".case { display: grid; grid-template-columns: 1fr 4fr; gap: 0.8em; align-items: start; }\n",
            "pre { background: #f7f7f7; padding: 0.8em; overflow-x: auto; }\n",
            ".warn { color: #a40; }\n",
            "</style>\n</head>\n<body>\n<h1>hairtool demo report</h1>\n",
        ));
        let _ = writeln!(
            s,
            "<p>hairtool {} (commit <code>{}</code>), {}<br>Command: <code>{}</code><br>Settings: {}</p>",
            esc(&self.version),
            esc(&self.commit),
            esc(&self.created_utc),
            esc(&self.command_line),
            self.settings
                .iter()
                .map(|(k, v)| format!("<code>--{} {}</code>", esc(k), esc(v)))
                .collect::<Vec<_>>()
                .join(", ")
        );
        s.push_str("<p>Configurations:</p>\n");
        for (l, text) in &self.configs {
            let _ = writeln!(
                s,
                "<details><summary><a href=\"{}\">{}</a></summary><pre>{}</pre></details>",
                esc(&l.path),
                esc(&l.label),
                esc(text)
            );
        }
        s.push_str("<p>Every stage ran the real subcommand in-process (no demo-only code paths); the commands are listed at the end.</p>\n<h2>Stages</h2>\n");
        s.push_str(&self.stage_table().html());
        s.push_str("<h2>Dataset</h2>\n<p>A procedural collection of mixed styles grown on the procedural bust, synthesised into training tuples; splits by a stable hash of the name, curliness classes from the strands' geometry (<code>tags.curl</code>).</p>\n");
        s.push_str(&self.dataset_table().html());
        if !self.styles.is_empty() {
            s.push_str("<p>One hairstyle of each style (front, side, back):</p>\n");
            for l in &self.styles {
                let _ = writeln!(
                    s,
                    "<figure><img src=\"{}\" alt=\"{}\" loading=\"lazy\"><figcaption>{}</figcaption></figure>",
                    esc(&l.path),
                    esc(&l.label),
                    esc(&l.label)
                );
            }
        }
        s.push_str("<h2>Training</h2>\n<p>");
        s.push_str(&self.training_lines().iter().map(|l| esc(l)).collect::<Vec<_>>().join("<br>"));
        s.push_str("</p>\n");
        if let Some(p) = &self.loss_curve {
            let _ = writeln!(s, "<figure><img src=\"{}\" alt=\"loss curve\"><figcaption>Total loss, train and validation (log scale).</figcaption></figure>", esc(p));
        }
        let _ = writeln!(
            s,
            "<h2>Table 1: field accuracy (split <code>{}</code>)</h2>\n<p>Orientation MSE and angular error at the held-out hair queries, mean ± std over hairstyles; \"straight\" counts straight and wavy. Baselines: <em>mean-latent</em> decodes the training set's mean latent code; <em>nearest-training</em> is the ground-truth field of the training hairstyle whose hair occupancy overlaps most.</p>",
            esc(&self.table1.split)
        );
        s.push_str(&self.table1().html());
        if !self.table1.rows.is_empty() {
            let files: Vec<String> =
                self.table1.rows.iter().map(|r| format!("<a href=\"{}\">{}</a>", esc(&r.file), esc(&r.file))).collect();
            let _ = writeln!(s, "<p>From {}.</p>", files.join(", "));
        }
        s.push_str("<h2>Table 2: image agreement of the reconstructions</h2>\n<p>Each case is a held-out hairstyle made into an inference input by <code>hairtool case</code> (its surface moved by a random similarity plays the LRM mesh; its strands rendered give the strand map, mask and camera); <code>hairtool infer</code> reconstructs strands, rendered under the input camera: IoU of the silhouettes and the directed orientation error over the pixels both call hair. The fit error compares infer's transform with the known similarity.</p>\n");
        s.push_str(&self.table2().html());
        for c in &self.cases {
            let _ = writeln!(
                s,
                "<h3>{} ({})</h3>\n<p>IoU {}, orientation error {}°. Files: <a href=\"{}\">{}</a>.</p>",
                esc(&c.name),
                esc(&c.curl),
                opt(c.iou, 3),
                opt(c.orientation_error_deg, 1),
                esc(&c.folder),
                esc(&c.folder)
            );
            for w in &c.warnings {
                let _ = writeln!(s, "<p class=\"warn\">warning: {}</p>", esc(w));
            }
            let _ = writeln!(
                s,
                concat!(
                    "<div class=\"case\">\n",
                    "<figure><img src=\"{map}\" alt=\"input strand map\"><figcaption>input strand map</figcaption></figure>\n",
                    "<div>\n",
                    "<figure><img src=\"{rec}\" alt=\"reconstruction\"><figcaption>reconstruction: front, left, back, right</figcaption></figure>\n",
                    "<figure><img src=\"{truth}\" alt=\"ground truth\"><figcaption>ground truth: front, left, back, right</figcaption></figure>\n",
                    "</div>\n</div>\n",
                    "<figure><img src=\"{maps}\" alt=\"maps\" loading=\"lazy\"><figcaption>the input strand map, the one rendered from the reconstruction, and the masks</figcaption></figure>"
                ),
                map = esc(&c.strand_map),
                rec = esc(&c.reconstruction_views),
                truth = esc(&c.truth_views),
                maps = esc(&c.maps)
            );
        }
        if !self.notes.is_empty() {
            s.push_str("<h2>Notes</h2>\n<ul>\n");
            for n in &self.notes {
                let _ = writeln!(s, "<li>{}</li>", esc(n));
            }
            s.push_str("</ul>\n");
        }
        s.push_str("<h2>Commands</h2>\n<p>What the stages ran (the same as typing them):</p>\n<pre>");
        for c in &self.commands {
            let _ = writeln!(s, "hairtool {}", esc(c));
        }
        s.push_str("</pre>\n</body>\n</html>\n");
        s
    }

    /// Writes `report.md` and `report.html` into `dir` (atomically); returns their paths.
    pub fn write(&self, dir: &Path) -> Result<(std::path::PathBuf, std::path::PathBuf)> {
        let md = dir.join("report.md");
        let html = dir.join("report.html");
        hairtool_strands::atomic::write_atomic(&md, self.to_markdown().as_bytes())
            .with_context(|| format!("writing {}", md.display()))?;
        hairtool_strands::atomic::write_atomic(&html, self.to_html().as_bytes())
            .with_context(|| format!("writing {}", html.display()))?;
        Ok((md, html))
    }
}

/// `YYYY-MM-DD HH:MM UTC` of now (no date library needed: days → civil date, Howard Hinnant's
/// algorithm).
pub fn utc_now() -> String {
    let secs =
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs() as i64).unwrap_or(0);
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!("{year:04}-{month:02}-{day:02} {:02}:{:02} UTC", rem / 3600, rem % 3600 / 60)
}

#[cfg(test)]
mod tests {
    use super::*;

    use glam::{Quat, Vec3};
    use hairtool_doae::eval::{EvalPoints, HairstyleMetrics, Predictor};
    use hairtool_doae::loss::LossValues;
    use hairtool_doae::OptimiseLog;
    use hairtool_infer::agreement::ImageAgreement;
    use hairtool_infer::extract::ExtractReport;
    use hairtool_infer::surface::SurfaceReport;
    use hairtool_reconstruct::report::{DecodeReport, InputRecord, LiftCounts, PassReport};
    use hairtool_reconstruct::InferConfig;

    fn group(hairstyles: usize, mse: f64, mean_deg: f64, median_deg: f64) -> GroupMetrics {
        let m = |mean| MeanStd {
            mean,
            std: if hairstyles > 1 {
                0.1
            } else if hairstyles == 1 {
                0.0
            } else {
                f64::NAN
            },
        };
        GroupMetrics { hairstyles, mse: m(mse), mean_angle_deg: m(mean_deg), median_angle_deg: m(median_deg) }
    }

    /// A split without curly hairstyles: eval writes the curly group's NaN metrics as `null`.
    #[test]
    fn an_eval_report_with_an_empty_group_reads_back() {
        let report = EvalReport {
            split: "test".into(),
            checkpoint: "run/ckpt-00000010".into(),
            points: EvalPoints::HairQueries,
            predictor: Predictor::Model,
            curly: group(0, f64::NAN, f64::NAN, f64::NAN),
            straight: group(1, 0.2, 54.3, 50.6),
            total: group(1, 0.2, 54.3, 50.6),
            wavy_in_straight: 1,
            hairstyles: vec![HairstyleMetrics {
                name: "short_0005".into(),
                curl: "wavy".into(),
                curly: false,
                points: 100,
                mse: 0.2,
                mean_angle_deg: 54.3,
                median_angle_deg: 50.6,
            }],
        };
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("eval-test.json");
        std::fs::write(&p, serde_json::to_string_pretty(&report).unwrap()).unwrap();
        assert!(std::fs::read_to_string(&p).unwrap().contains("null"));
        let read: EvalReport = read_report(&p).unwrap();
        assert!(read.curly.mse.mean.is_nan());
        assert_eq!(read.total, report.total);

        let row = load_eval(&p, "model", "eval/eval-test.json").unwrap();
        let table = Report { table1: Table1 { split: "test".into(), rows: vec![row] }, ..Report::default() }.table1();
        assert_eq!(table.rows[0], ["model", "curly", "0", "–", "–", "–"]);
        assert_eq!(table.rows[1], ["model", "straight", "1", "0.2000 ± 0.0000", "54.30 ± 0.00", "50.60 ± 0.00"]);
        assert_eq!(table.rows[2], table.rows[1].iter().map(|c| c.replace("straight", "total")).collect::<Vec<_>>());
    }

    #[test]
    fn a_file_that_is_not_the_report_says_so_with_its_name() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("eval-test.json");
        std::fs::write(&p, r#"{"split": "test"}"#).unwrap();
        let err = format!("{:#}", load_eval(&p, "model", "eval/eval-test.json").unwrap_err());
        assert!(err.contains("EvalReport") && err.contains("eval-test.json") && err.contains("missing field"), "{err}");
    }

    fn pass(strands: usize) -> PassReport {
        let loss = LossValues::default();
        PassReport {
            optimise: OptimiseLog {
                steps: 1,
                early_stopped: false,
                seconds: 1.0,
                first: loss,
                last: loss,
                losses: vec![loss],
            },
            field: DecodeReport {
                grid_dims: [2, 2, 2],
                cell_mm: 4.0,
                omega_nodes: 8,
                hair_nodes: 4,
                omega_seconds: 0.1,
                decode_seconds: 0.2,
            },
            correction: None,
            extraction: ExtractReport::default(),
            strands,
            guide_strands: strands / 10,
        }
    }

    fn agreement(iou: f64, orientation_error_deg: f64) -> ImageAgreement {
        ImageAgreement {
            iou,
            orientation_error_deg: Some(orientation_error_deg),
            orientation_median_deg: Some(orientation_error_deg),
            line_orientation_error_deg: Some(orientation_error_deg - 1.0),
            pixels_compared: 10,
            rendered_hair_pixels: 12,
            input_hair_pixels: 11,
        }
    }

    fn similarity(scale: f32, angle_deg: f32, translation: [f32; 3]) -> Similarity {
        Similarity {
            scale,
            rotation: Quat::from_axis_angle(Vec3::new(1.0, 2.0, 3.0).normalize(), angle_deg.to_radians()),
            translation: Vec3::from_array(translation),
        }
    }

    /// A reconstruction's `report.json` whose refinement was rejected (900 refined strands,
    /// 800 written), assembled from typed parts as infer writes it (fields with a default left
    /// out); its transform is 2° (about the same axis), 2 % and 5 mm off [`truth`].
    fn infer_report_json() -> serde_json::Value {
        serde_json::json!({
            "hairtool_version": "0.1.0",
            "inputs": InputRecord::default(),
            "config": InferConfig::default(),
            "fit": null,
            "transform": similarity(1.1 * 1.02, 32.0, [0.013, 0.024, 0.03]),
            "warnings": ["a warning"],
            "lift": LiftCounts { hair_points: 10, label_points: 20, stroke_points: None },
            "surface": SurfaceReport {
                input_faces: 10,
                input_closed: true,
                remeshed_voxel_mm: None,
                surface_faces: 10,
                surface_volume_m3: 1e-3,
            },
            "first": pass(800),
            "refined": pass(900),
            "refinement_kept": false,
            "strands": 800,
            "image_agreement": agreement(0.4234, 20.94),
            "image_agreement_before_refinement": agreement(0.4234, 20.94),
            "stages": [],
            "total_seconds": 13.8,
            "outputs": ["strands.data"],
        })
    }

    fn truth() -> CaseTruth {
        let bust_from_lrm = similarity(1.1, 30.0, [0.01, 0.02, 0.03]);
        CaseTruth {
            lrm_from_bust: bust_from_lrm.inverse(),
            bust_from_lrm,
            strands: "s.data".into(),
            tuple: "t.h5".into(),
            view: "front".into(),
        }
    }

    /// The old report showed the refined pass's strand count even when infer wrote the first
    /// pass's strands.
    #[test]
    fn the_strand_count_is_the_written_one_when_the_refinement_is_rejected() {
        let dir = tempfile::tempdir().unwrap();
        let (report_path, truth_path) = (dir.path().join("report.json"), dir.path().join("truth.json"));
        std::fs::write(&report_path, serde_json::to_string_pretty(&infer_report_json()).unwrap()).unwrap();
        std::fs::write(&truth_path, serde_json::to_string_pretty(&truth()).unwrap()).unwrap();
        let report: InferReport = read_report(&report_path).unwrap();
        assert_eq!(report.output_pass().strands, 800);

        let mut row = CaseRow { name: "short_0005".into(), curl: "wavy".into(), ..CaseRow::default() };
        assert!(load_case_metrics(&mut row, &report_path, &truth_path).is_empty());
        assert_eq!(row.warnings, ["a warning"]);
        let table = Report { cases: vec![row], ..Report::default() }.table2();
        let expected = [
            "short_0005",
            "wavy",
            "0.423",
            "20.9",
            "19.9",
            "0.423 / 20.9",
            "2.00° / 2.00 % / 5.00 mm",
            "800",
            "13.8 s",
        ];
        assert_eq!(table.rows[0], expected);
    }

    #[test]
    fn a_missing_truth_leaves_the_fit_empty_and_a_broken_one_is_a_note() {
        let dir = tempfile::tempdir().unwrap();
        let (report_path, truth_path) = (dir.path().join("report.json"), dir.path().join("truth.json"));
        let mut row = CaseRow { name: "c".into(), ..CaseRow::default() };
        let notes = load_case_metrics(&mut row, &report_path, &truth_path);
        assert!(notes.len() == 1 && notes[0].starts_with("No Table 2 row for c: reading "), "{notes:?}");
        assert_eq!(row.iou, None);

        std::fs::write(&report_path, serde_json::to_string(&infer_report_json()).unwrap()).unwrap();
        let mut row = CaseRow { name: "c".into(), ..CaseRow::default() };
        assert!(load_case_metrics(&mut row, &report_path, &truth_path).is_empty());
        assert_eq!((row.strands, row.fit_rotation_deg), (Some(800), None));

        std::fs::write(&truth_path, r#"{"bust_from_lrm": {"scale": 1.0}}"#).unwrap();
        let mut row = CaseRow { name: "c".into(), ..CaseRow::default() };
        let notes = load_case_metrics(&mut row, &report_path, &truth_path);
        assert!(notes.len() == 1 && notes[0].starts_with("No fit error for c: reading the CaseTruth in "), "{notes:?}");
        assert!(notes[0].contains("truth.json"), "{notes:?}");
        assert_eq!((row.strands, row.fit_rotation_deg), (Some(800), None));
    }

    /// The fit error is the angle between the two rotations, `2·acos(|q·q0|)`.
    #[test]
    fn the_fit_error_is_the_angle_between_the_rotations() {
        let (a, b) = (similarity(1.0, 10.0, [0.0; 3]), similarity(2.0, -25.0, [0.0, 0.0, 0.001]));
        let e = FitError::of(&a, &b);
        let dot = f64::from(a.rotation.dot(b.rotation)).abs().min(1.0);
        assert!((e.rotation_deg - 2.0 * dot.acos().to_degrees()).abs() < 1e-3);
        assert!((e.rotation_deg - 35.0).abs() < 1e-3);
        assert!((e.scale_error + 0.5).abs() < 1e-12);
        assert!((e.translation_mm - 1.0).abs() < 1e-5);
    }

    #[test]
    fn html_escapes_and_markdown_tables_have_a_rule() {
        let report = Report {
            command_line: "hairtool demo --out <x>".into(),
            stages: vec![StageRow { name: "synth".into(), seconds: Some(12.0), ran_now: true, note: "a | b".into() }],
            ..Report::default()
        };
        assert!(report.to_html().contains("&lt;x&gt;"));
        let md = report.to_markdown();
        assert!(md.contains("|---|---:|---|---|"));
        assert!(md.contains("a \\| b"));
    }

    #[test]
    fn utc_now_is_a_date() {
        let s = utc_now();
        assert_eq!(s.len(), "2026-01-01 00:00 UTC".len());
        assert!(s.starts_with("20"));
    }
}
