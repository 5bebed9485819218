//! `hairtool demo`: the whole pipeline on the built-in default, no download needed.
//!
//! Every stage runs a real subcommand in-process, from the command line it prints (the report
//! lists them), so the demo exercises exactly what a user types:
//!
//! | stage | subcommands | output in OUT |
//! |---|---|---|
//! | collection | `collection`, `render` (one picture per style) | `collection/`, `styles/` |
//! | synth | `synth` | `synth/` (tuples, manifest) |
//! | train | `train --minutes` | `run/` (checkpoints, metrics, loss curve) |
//! | eval | `eval` (model, mean-latent, nearest-training) | `eval/` (Table 1) |
//! | cases | `case`, `render` (ground truth views) | `cases/NAME/` |
//! | infer | `infer` | `infer/NAME/` (Table 2) |
//! | report | — | `report.md`, `report.html` |
//!
//! Time budget (`--minutes`): training gets what the other stages leave. Measured on this
//! project's 2-core machine while other jobs kept it busy (load ≈ 7): collection 0.14 s and
//! synth 2.4 s per hairstyle (configs/demo/synth.toml), training 1.4 s per iteration
//! (configs/demo/train.toml), eval 1.5 s per held-out hairstyle and predictor (nearest-training
//! 0.5 s), one inference case 30 s with configs/demo/infer.toml (90 s with infer's defaults).
//! After collection and synth the demo reserves the estimated time of eval, the cases and the
//! report, and gives training the rest (at least a quarter of a minute).
//!
//! Rerunning with the same `--out` skips what is complete: the collection and synth when all
//! their files are there, training when its final checkpoint is written (an interrupted run
//! is resumed with `train --resume`), eval and inference when their outputs name the current
//! checkpoint, cases when their files exist. `OUT/demo.json` records the settings and the time
//! of each stage; a rerun with another `--count`, `--strands` or `--seed` is refused.

use std::collections::BTreeMap;
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{anyhow, bail, Context, Result};
use clap::Parser;
use hairtool_dataset::{Manifest, ManifestEntry, Split};
use hairtool_doae::checkpoint::{latest_checkpoint, read_state};
use hairtool_doae::metrics::read_metrics;
use hairtool_procedural::Style;
use serde::{Deserialize, Serialize};

use super::report::{self, CaseRow, DatasetSummary, Link, Report, StageRow, Table1, TrainingSummary};
use super::Cli;

/// The configurations the demo runs with, written into OUT/configs/ (kept when already there,
/// so that a rerun resumes with the same ones; edit them there to experiment).
const SYNTH_CONFIG: &str = include_str!("../../configs/demo/synth.toml");
const TRAIN_CONFIG: &str = include_str!("../../configs/demo/train.toml");
const INFER_CONFIG: &str = include_str!("../../configs/demo/infer.toml");

/// Estimates for the time budget, seconds (measured, see the module documentation).
const EVAL_SECONDS_PER_HAIRSTYLE: f64 = 3.5; // model + mean-latent + nearest-training
const EVAL_FIXED_SECONDS: f64 = 3.0; // loading the checkpoint, three times
const CASE_SECONDS: f64 = 45.0; // case + ground-truth views + infer (100 latent steps per pass)
const MEAN_LATENT_SECONDS_PER_HAIRSTYLE: f64 = 0.2; // the final checkpoint's mean latent
const REPORT_SECONDS: f64 = 5.0;
/// Training never gets less than this, minutes (it always runs at least one iteration).
const MIN_TRAIN_MINUTES: f64 = 0.25;

const STAGES: usize = 7;

/// Run the whole pipeline on the built-in default, with no download: a procedural collection
/// of mixed styles on the procedural bust → synth → train a tiny model within the time budget
/// → eval (Table 1, with the mean-latent and nearest-training baselines) → infer on held-out
/// synthetic portraits (Table 2) → OUT/report.md and OUT/report.html.
///
/// Each stage runs the real subcommand (the report lists the command lines). Rerunning with
/// the same --out skips the finished stages and resumes an interrupted training.
#[derive(Debug, Clone, clap::Args)]
pub struct DemoCommand {
    /// Output folder.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Time budget of all stages together, in minutes: training gets what the other stages
    /// are estimated to leave (at least a quarter of a minute).
    #[arg(long, default_value_t = 10.0)]
    pub minutes: f64,
    /// Hairstyles in the procedural collection (the six styles in turn). The default, 42, is
    /// the smallest multiple of six whose test split (by the names' hash) holds a curly
    /// hairstyle, so that Table 1 has both groups: 26 train, 9 val, 7 test.
    #[arg(long, default_value_t = 42)]
    pub count: usize,
    /// Strands per hairstyle (±20 % per hairstyle).
    #[arg(long, default_value_t = 2000)]
    pub strands: usize,
    /// Held-out hairstyles reconstructed by `infer` (Table 2).
    #[arg(long, default_value_t = 3)]
    pub cases: usize,
    /// Seed of the collection, the synthesis and the cases' random poses.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// `OUT/demo.json`: the settings that shape the outputs, and each finished stage's seconds.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
struct DemoState {
    count: usize,
    strands: usize,
    seed: u64,
    /// Seconds per stage ("collection", "synth", "train", "eval", "case:NAME", "infer:NAME").
    #[serde(default)]
    seconds: BTreeMap<String, f64>,
    #[serde(default)]
    train_budget_minutes: Option<f64>,
    /// The command lines each stage ran, by the same keys.
    #[serde(default)]
    commands: BTreeMap<String, Vec<String>>,
}

impl DemoState {
    /// Records a finished stage (its seconds and the commands the runner ran), saves the
    /// state, marks the stage as run by this invocation and prints the time.
    fn finish(
        &mut self,
        key: &str,
        seconds: f64,
        runner: &mut Runner,
        path: &Path,
        ran_now: &mut BTreeMap<String, bool>,
    ) -> Result<()> {
        self.seconds.insert(key.to_string(), seconds);
        self.commands.insert(key.to_string(), std::mem::take(&mut runner.commands));
        self.save(path)?;
        ran_now.insert(key.to_string(), true);
        done_in(seconds);
        Ok(())
    }

    fn save(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self)?;
        hairtool_strands::atomic::write_atomic(path, text.as_bytes())
            .with_context(|| format!("writing {}", path.display()))
    }
}

/// Runs subcommands from command lines and remembers them for the report.
#[derive(Default)]
struct Runner {
    commands: Vec<String>,
}

fn quoted(s: &str) -> String {
    if !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || "-_./,:=+@%".contains(c)) {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

impl Runner {
    fn run(&mut self, args: Vec<OsString>) -> Result<()> {
        let line = args.iter().map(|a| quoted(&a.to_string_lossy())).collect::<Vec<_>>().join(" ");
        println!("  $ hairtool {line}");
        let cli = Cli::try_parse_from(std::iter::once(OsString::from("hairtool")).chain(args))
            .map_err(|e| anyhow!("the demo built a command line `hairtool {line}` that does not parse: {e}"))?;
        self.commands.push(line.clone());
        cli.command.run().with_context(|| format!("`hairtool {line}`"))
    }
}

/// Command-line arguments from strings and paths.
macro_rules! argv {
    ($($a:expr),* $(,)?) => { vec![$(OsString::from($a)),*] };
}

fn stage(i: usize, name: &str, what: &str) {
    println!("demo [{i}/{STAGES}] {name}: {what}");
}

fn done_in(seconds: f64) {
    println!("  done in {seconds:.1} s");
}

fn skipped(why: &str) {
    println!("  complete already ({why}), skipped");
}

/// The checkpoint's folder name (`ckpt-00000200`), to match against the paths other outputs record.
fn checkpoint_name(dir: &Path) -> String {
    dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default()
}

/// Whether a JSON output (eval or infer) was made from the checkpoint `name`, by the path it
/// records at `pointer`.
fn made_from(path: &Path, pointer: &str, name: &str) -> bool {
    std::fs::read_to_string(path)
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| v.pointer(pointer).and_then(|c| c.as_str()).map(|c| c.trim_end_matches('/').ends_with(name)))
        .unwrap_or(false)
}

fn curl_of(e: &ManifestEntry) -> String {
    e.tags.get("curl").and_then(|c| c.as_str()).unwrap_or("untagged").to_string()
}

/// Up to `k` held-out hairstyles, curliness classes in turn (curly, straight, wavy, others),
/// names in order within a class: the cases get mixed styles.
fn pick_cases<'a>(held_out: &[&'a ManifestEntry], k: usize) -> Vec<&'a ManifestEntry> {
    let mut classes: BTreeMap<usize, Vec<&ManifestEntry>> = BTreeMap::new();
    for e in held_out {
        let rank = match curl_of(e).as_str() {
            "curly" => 0,
            "straight" => 1,
            "wavy" => 2,
            _ => 3,
        };
        classes.entry(rank).or_default().push(e);
    }
    for v in classes.values_mut() {
        v.sort_by(|a, b| a.name.cmp(&b.name));
    }
    let mut out = Vec::new();
    let mut round = 0;
    while out.len() < k && classes.values().any(|v| v.len() > round) {
        for v in classes.values() {
            if out.len() < k {
                if let Some(e) = v.get(round) {
                    out.push(*e);
                }
            }
        }
        round += 1;
    }
    out
}

fn plural(n: usize, what: &str) -> String {
    format!("{n} {what}{}", if n == 1 { "" } else { "s" })
}

/// A path relative to the report folder, with forward slashes.
fn rel(out: &Path, p: &Path) -> String {
    p.strip_prefix(out).unwrap_or(p).to_string_lossy().replace('\\', "/")
}

impl DemoCommand {
    pub fn run(&self) -> Result<()> {
        let started = Instant::now();
        let out = &self.out;
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        if self.count == 0 || self.strands == 0 {
            bail!("--count and --strands must be at least 1");
        }
        if !(self.minutes > 0.0 && self.minutes.is_finite()) {
            bail!("--minutes must be a positive number");
        }

        // Settings and the record of earlier runs into this folder.
        let state_path = out.join("demo.json");
        let mut state = if state_path.exists() {
            let text =
                std::fs::read_to_string(&state_path).with_context(|| format!("reading {}", state_path.display()))?;
            let s: DemoState =
                serde_json::from_str(&text).with_context(|| format!("parsing {}", state_path.display()))?;
            if (s.count, s.strands, s.seed) != (self.count, self.strands, self.seed) {
                bail!(
                    "{} was made with --count {} --strands {} --seed {}; rerun with those or choose another --out",
                    out.display(),
                    s.count,
                    s.strands,
                    s.seed
                );
            }
            s
        } else {
            DemoState { count: self.count, strands: self.strands, seed: self.seed, ..DemoState::default() }
        };
        state.save(&state_path)?;

        // The configurations, copied where the report can point at them.
        let config_dir = out.join("configs");
        let mut configs = Vec::new();
        for (name, text) in [("synth.toml", SYNTH_CONFIG), ("train.toml", TRAIN_CONFIG), ("infer.toml", INFER_CONFIG)] {
            let path = config_dir.join(name);
            if !path.exists() {
                hairtool_strands::atomic::write_atomic(&path, text.as_bytes())
                    .with_context(|| format!("writing {}", path.display()))?;
            } else if std::fs::read_to_string(&path).ok().as_deref() != Some(text) {
                println!("note: {} differs from the built-in one; using it as it is", path.display());
            }
            configs.push(path);
        }
        let [synth_config, train_config, infer_config] = [&configs[0], &configs[1], &configs[2]];
        let mut runner = Runner::default();
        let mut ran_now: BTreeMap<String, bool> = BTreeMap::new();
        let mut notes: Vec<String> = Vec::new();

        // 1. The procedural collection, and one picture per style.
        let collection = out.join("collection");
        let names: Vec<String> =
            (0..self.count).map(|i| format!("{}_{i:04}", Style::ALL[i % Style::ALL.len()].name())).collect();
        stage(1, "collection", &format!("{} procedural hairstyles of mixed styles on the procedural bust", self.count));
        let styles_dir = out.join("styles");
        let style_pictures: Vec<(String, PathBuf, PathBuf)> = Style::ALL
            .iter()
            .zip(&names)
            .map(|(style, name)| {
                (
                    style.name().to_string(),
                    collection.join(format!("{name}.data")),
                    styles_dir.join(format!("{}.png", style.name())),
                )
            })
            .collect();
        let collection_complete = names.iter().all(|n| collection.join(format!("{n}.data")).is_file())
            && style_pictures.iter().all(|(_, _, png)| png.is_file());
        if collection_complete {
            skipped("every hairstyle and picture is there");
        } else {
            let t = Instant::now();
            if !names.iter().all(|n| collection.join(format!("{n}.data")).is_file()) {
                runner.run(argv![
                    "collection",
                    "--count",
                    self.count.to_string(),
                    "--strands",
                    self.strands.to_string(),
                    "--seed",
                    self.seed.to_string(),
                    "--out",
                    &collection,
                ])?;
            }
            for (_, data, png) in &style_pictures {
                runner.run(argv!["render", data, "-o", png, "--size", "320"])?;
            }
            state.finish("collection", t.elapsed().as_secs_f64(), &mut runner, &state_path, &mut ran_now)?;
        }

        // 2. Synthesis (resumes by itself; skipped when the manifest lists every hairstyle).
        let synth = out.join("synth");
        let manifest_path = synth.join("manifest.json");
        stage(2, "synth", &format!("training tuples of the {} hairstyles", self.count));
        let complete = Manifest::load(&manifest_path)
            .ok()
            .is_some_and(|m| m.entries.len() == self.count && m.entries.iter().all(|e| synth.join(&e.file).is_file()));
        if complete {
            skipped("the manifest lists every hairstyle");
        } else {
            let t = Instant::now();
            runner.run(argv![
                "synth",
                &collection,
                "--out",
                &synth,
                "--config",
                synth_config,
                "--seed",
                self.seed.to_string(),
            ])?;
            state.finish("synth", t.elapsed().as_secs_f64(), &mut runner, &state_path, &mut ran_now)?;
        }
        let manifest =
            Manifest::load(&manifest_path).with_context(|| format!("reading {}", manifest_path.display()))?;
        let in_split = |s: Split| manifest.entries.iter().filter(move |e| e.split == s).collect::<Vec<_>>();
        let (train_entries, val_entries, test_entries) =
            (in_split(Split::Train), in_split(Split::Val), in_split(Split::Test));
        if train_entries.is_empty() {
            bail!("the dataset has no train hairstyles (in {}); use a larger --count", manifest_path.display());
        }
        let (eval_split, eval_entries) = if !test_entries.is_empty() {
            ("test", &test_entries)
        } else if !val_entries.is_empty() {
            notes.push("The test split is empty at this --count: Table 1 and the cases use the val split.".into());
            ("val", &val_entries)
        } else {
            bail!(
                "the dataset has no held-out (val or test) hairstyles at --count {}; use a larger --count",
                self.count
            );
        };
        let other_held_out = if eval_split == "test" { &val_entries } else { &test_entries };
        let held_out: Vec<&ManifestEntry> = eval_entries.iter().chain(other_held_out.iter()).copied().collect();
        let case_entries = {
            // Test hairstyles first, then val ones if there are too few.
            let first = pick_cases(eval_entries, self.cases);
            let mut rest: Vec<&ManifestEntry> =
                held_out.iter().copied().filter(|e| !first.iter().any(|f| f.name == e.name)).collect();
            rest = pick_cases(&rest, self.cases.saturating_sub(first.len()));
            first.into_iter().chain(rest).collect::<Vec<_>>()
        };
        if case_entries.len() < self.cases {
            notes.push(format!("Only {} held-out hairstyles for --cases {}.", case_entries.len(), self.cases));
        }

        // 3. Training, within what the budget leaves.
        let run_dir = out.join("run");
        let reserve_seconds = EVAL_FIXED_SECONDS
            + EVAL_SECONDS_PER_HAIRSTYLE * eval_entries.len() as f64
            + CASE_SECONDS * case_entries.len() as f64
            + MEAN_LATENT_SECONDS_PER_HAIRSTYLE * train_entries.len() as f64
            + REPORT_SECONDS;
        let before_seconds: f64 = ["collection", "synth"].iter().filter_map(|k| state.seconds.get(*k)).sum();
        let existing = latest_checkpoint(&run_dir).with_context(|| format!("reading {}", run_dir.display()))?;
        let existing_state = match &existing {
            Some(dir) => Some(read_state(dir).with_context(|| format!("reading {}", dir.display()))?.1),
            None => None,
        };
        stage(
            3,
            "train",
            &format!("a tiny DOAE on {} train hairstyles ({} val)", train_entries.len(), val_entries.len()),
        );
        if existing_state.as_ref().is_some_and(|s| s.finished) {
            skipped("the run's final checkpoint is written; delete OUT/run to train again");
        } else {
            // Time an interrupted run already trained (the metrics lines its checkpoint keeps).
            let already_seconds = match &existing_state {
                Some(s) => read_metrics(&run_dir.join("metrics.jsonl"))
                    .map(|lines| lines.iter().take(s.metrics_lines).map(|l| l.seconds).sum::<f64>())
                    .unwrap_or(0.0),
                None => 0.0,
            };
            let minutes = ((self.minutes * 60.0 - before_seconds - reserve_seconds - already_seconds) / 60.0)
                .max(MIN_TRAIN_MINUTES);
            println!(
                "  budget {minutes:.2} min of --minutes {}: collection + synth took {:.1} min, {:.1} min kept for eval, {} and the report{}",
                self.minutes,
                before_seconds / 60.0,
                reserve_seconds / 60.0,
                plural(case_entries.len(), "case"),
                if already_seconds > 0.0 { format!(", {:.1} min trained before", already_seconds / 60.0) } else { String::new() }
            );
            let t = Instant::now();
            let mut args = argv![
                "train",
                "--data",
                &synth,
                "--config",
                train_config,
                "--out",
                &run_dir,
                "--minutes",
                format!("{minutes:.3}"),
            ];
            if existing.is_some() {
                args.push("--resume".into());
            }
            runner.run(args)?;
            state.train_budget_minutes = Some(minutes + already_seconds / 60.0);
            let s = t.elapsed().as_secs_f64() + already_seconds;
            state.finish("train", s, &mut runner, &state_path, &mut ran_now)?;
        }
        let checkpoint =
            latest_checkpoint(&run_dir)?.ok_or_else(|| anyhow!("no checkpoint in {}", run_dir.display()))?;
        let (_, train_state) = read_state(&checkpoint)?;
        let ckpt = checkpoint_name(&checkpoint);

        // 4. Table 1: the model and the two baselines.
        let eval_dir = out.join("eval");
        stage(
            4,
            "eval",
            &format!(
                "Table 1 on {}, model and two baselines",
                plural(eval_entries.len(), &format!("{eval_split} hairstyle"))
            ),
        );
        let predictors = [
            ("model", format!("eval-{eval_split}.json")),
            ("mean-latent", format!("eval-{eval_split}-mean-latent.json")),
            ("nearest-training", format!("eval-{eval_split}-nearest-training.json")),
        ];
        if predictors.iter().all(|(_, f)| made_from(&eval_dir.join(f), "/checkpoint", &ckpt)) {
            skipped("every eval report names the current checkpoint");
        } else {
            let t = Instant::now();
            for (predictor, file) in &predictors {
                if made_from(&eval_dir.join(file), "/checkpoint", &ckpt) {
                    continue;
                }
                runner.run(argv![
                    "eval",
                    "--checkpoint",
                    &run_dir,
                    "--data",
                    &synth,
                    "--split",
                    eval_split,
                    "--predictor",
                    *predictor,
                    "--out",
                    &eval_dir,
                ])?;
            }
            state.finish("eval", t.elapsed().as_secs_f64(), &mut runner, &state_path, &mut ran_now)?;
        }

        // 5. Inference cases from held-out hairstyles, with ground-truth pictures.
        let cases_dir = out.join("cases");
        let infer_dir = out.join("infer");
        stage(
            5,
            "cases",
            &format!(
                "{} of held-out hairstyles ({})",
                plural(case_entries.len(), "synthetic portrait"),
                case_entries.iter().map(|e| e.name.as_str()).collect::<Vec<_>>().join(", ")
            ),
        );
        let mut case_ok: BTreeMap<String, bool> = BTreeMap::new();
        for (i, e) in case_entries.iter().enumerate() {
            let dir = cases_dir.join(&e.name);
            let key = format!("case:{}", e.name);
            if dir.join("truth.json").is_file() && dir.join("truth_views.png").is_file() {
                skipped(&format!("{} is there", dir.display()));
                case_ok.insert(e.name.clone(), true);
                continue;
            }
            let t = Instant::now();
            let strands = collection.join(format!("{}.data", e.name));
            let strands = if strands.is_file() { strands } else { PathBuf::from(&e.source) };
            let made = runner
                .run(argv![
                    "case",
                    "--strands",
                    &strands,
                    "--tuple",
                    synth.join(&e.file),
                    "--out",
                    &dir,
                    "--seed",
                    (self.seed.wrapping_mul(1000).wrapping_add(i as u64)).to_string(),
                ])
                .and_then(|()| {
                    runner.run(argv![
                        "render",
                        dir.join("truth.data"),
                        "-o",
                        dir.join("truth_views.png"),
                        "--views",
                        "front,left,back,right",
                        "--size",
                        "512",
                    ])
                });
            match made {
                Ok(()) => {
                    case_ok.insert(e.name.clone(), true);
                    state.finish(&key, t.elapsed().as_secs_f64(), &mut runner, &state_path, &mut ran_now)?;
                }
                Err(err) => {
                    runner.commands.clear();
                    println!("  case {} failed: {err:#}", e.name);
                    notes.push(format!("Making the case {} failed: {err:#}", e.name));
                    case_ok.insert(e.name.clone(), false);
                }
            }
        }

        // 6. Inference (Table 2).
        stage(6, "infer", &format!("strands from each portrait with the checkpoint {ckpt}"));
        for e in &case_entries {
            if case_ok.get(&e.name) != Some(&true) {
                continue;
            }
            let dir = cases_dir.join(&e.name);
            let rec = infer_dir.join(&e.name);
            let key = format!("infer:{}", e.name);
            if made_from(&rec.join("report.json"), "/inputs/checkpoint", &ckpt) {
                skipped(&format!("{} names the current checkpoint", rec.join("report.json").display()));
                continue;
            }
            let t = Instant::now();
            let result = runner.run(argv![
                "infer",
                "--mesh",
                dir.join("lrm.obj"),
                "--strand-map",
                dir.join("strand_map.png"),
                "--mask",
                dir.join("mask.png"),
                "--camera",
                dir.join("camera.json"),
                "--checkpoint",
                &run_dir,
                "--out",
                &rec,
                "--config",
                infer_config,
            ]);
            match result {
                Ok(()) => {
                    state.finish(&key, t.elapsed().as_secs_f64(), &mut runner, &state_path, &mut ran_now)?;
                }
                Err(err) => {
                    runner.commands.clear();
                    println!("  infer on {} failed: {err:#}", e.name);
                    notes.push(format!("Inference on {} failed: {err:#}", e.name));
                }
            }
        }

        // 7. The report.
        stage(7, "report", &format!("{} and {}", out.join("report.md").display(), out.join("report.html").display()));
        let t = Instant::now();
        let mut stages = Vec::new();
        let mut row = |name: &str, keys: &[String], note: String| {
            let secs: Vec<f64> = keys.iter().filter_map(|k| state.seconds.get(k).copied()).collect();
            stages.push(StageRow {
                name: name.to_string(),
                seconds: (!secs.is_empty()).then(|| secs.iter().sum()),
                ran_now: keys.iter().any(|k| ran_now.get(k).copied().unwrap_or(false)),
                note,
            });
        };
        let case_keys = |prefix: &str| case_entries.iter().map(|e| format!("{prefix}:{}", e.name)).collect::<Vec<_>>();
        row(
            "collection",
            &["collection".into()],
            format!("{} hairstyles, {} strands ± 20 %, one picture per style", self.count, self.strands),
        );
        row("synth", &["synth".into()], format!("{} tuples ({})", manifest.entries.len(), rel(out, synth_config)));
        let budget = state.train_budget_minutes;
        row(
            "train",
            &["train".into()],
            format!(
                "{} iterations{}",
                train_state.iteration,
                budget.map(|b| format!(", budget {b:.1} min")).unwrap_or_default()
            ),
        );
        row(
            "eval",
            &["eval".into()],
            format!("{} × 3 predictors", plural(eval_entries.len(), &format!("{eval_split} hairstyle"))),
        );
        row("cases", &case_keys("case"), format!("{} + ground-truth views", plural(case_entries.len(), "portrait")));
        row(
            "infer",
            &case_keys("infer"),
            format!("{} ({})", plural(case_entries.len(), "reconstruction"), rel(out, infer_config)),
        );

        let mut dataset = DatasetSummary::default();
        for (name, entries) in [("train", &train_entries), ("val", &val_entries), ("test", &test_entries)] {
            let n = |c: &str| entries.iter().filter(|e| curl_of(e) == c).count();
            dataset.splits.push((name.to_string(), entries.len(), n("curly"), n("straight"), n("wavy")));
        }

        let metrics = read_metrics(&run_dir.join("metrics.jsonl")).unwrap_or_default();
        let train_lines: Vec<_> = metrics.iter().filter(|l| l.split == "train").collect();
        let training = TrainingSummary {
            iterations: train_state.iteration,
            budget_minutes: budget.unwrap_or(f64::NAN),
            train_seconds: state.seconds.get("train").copied().unwrap_or(f64::NAN),
            seconds_per_iteration: (!train_lines.is_empty())
                .then(|| train_lines.iter().map(|l| l.seconds).sum::<f64>() / train_lines.len() as f64),
            first_loss: train_lines.first().map(|l| l.loss.total as f64),
            last_loss: train_lines.last().map(|l| l.loss.total as f64),
            last_val_loss: metrics.iter().rev().find(|l| l.split == "val").map(|l| l.loss.total as f64),
            checkpoint: rel(out, &checkpoint),
        };

        let mut table1 = Table1 { split: eval_split.to_string(), rows: Vec::new() };
        for ((predictor, file), label) in
            predictors.iter().zip(["model", "baseline: mean latent", "baseline: nearest training"])
        {
            let path = eval_dir.join(file);
            match report::load_eval(&path, label, &rel(out, &path)) {
                Ok(r) => table1.rows.push(r),
                Err(err) => notes.push(format!("No Table 1 row for {predictor}: {err:#}")),
            }
        }

        let mut cases = Vec::new();
        for e in &case_entries {
            let dir = cases_dir.join(&e.name);
            let rec = infer_dir.join(&e.name);
            let mut c = CaseRow {
                name: e.name.clone(),
                curl: curl_of(e),
                strand_map: rel(out, &dir.join("strand_map.png")),
                maps: rel(out, &rec.join("maps.png")),
                reconstruction_views: rel(out, &rec.join("preview_views.png")),
                truth_views: rel(out, &dir.join("truth_views.png")),
                folder: rel(out, &rec),
                ..CaseRow::default()
            };
            if let Err(err) = report::load_case_metrics(&mut c, &rec.join("report.json"), &dir.join("truth.json")) {
                notes.push(format!("No Table 2 row for {}: {err:#}", e.name));
            }
            cases.push(c);
        }

        // Every command line of the stages, in stage order (from this run or the earlier ones).
        let mut keys: Vec<String> = ["collection", "synth", "train", "eval"].map(String::from).to_vec();
        keys.extend(case_keys("case"));
        keys.extend(case_keys("infer"));
        let commands: Vec<String> = keys.iter().filter_map(|k| state.commands.get(k)).flatten().cloned().collect();
        let total_seconds: f64 = stages.iter().filter_map(|s| s.seconds).sum();
        notes.insert(
            0,
            format!(
                "Time budget --minutes {}: the stages took {:.1} min together (this invocation: {:.1} min); training was given what the estimates for eval ({} held-out hairstyles), the cases ({} × {CASE_SECONDS:.0} s) and the report left.",
                self.minutes,
                total_seconds / 60.0,
                started.elapsed().as_secs_f64() / 60.0,
                eval_entries.len(),
                case_entries.len()
            ),
        );
        let mut config_links = Vec::new();
        for p in &configs {
            let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            config_links.push((Link { label: rel(out, p), path: rel(out, p) }, text));
        }
        let report = Report {
            version: env!("CARGO_PKG_VERSION").to_string(),
            commit: env!("HAIRTOOL_GIT_COMMIT").to_string(),
            created_utc: report::utc_now(),
            command_line: std::iter::once("hairtool".to_string())
                .chain(std::env::args().skip(1).map(|a| quoted(&a)))
                .collect::<Vec<_>>()
                .join(" "),
            settings: vec![
                ("out".into(), out.display().to_string()),
                ("minutes".into(), self.minutes.to_string()),
                ("count".into(), self.count.to_string()),
                ("strands".into(), self.strands.to_string()),
                ("cases".into(), self.cases.to_string()),
                ("seed".into(), self.seed.to_string()),
            ],
            configs: config_links,
            stages,
            commands,
            dataset,
            styles: style_pictures
                .iter()
                .filter(|(_, _, png)| png.is_file())
                .map(|(style, _, png)| Link { label: style.clone(), path: rel(out, png) })
                .collect(),
            training: Some(training),
            loss_curve: run_dir.join("loss.png").is_file().then(|| rel(out, &run_dir.join("loss.png"))),
            table1,
            cases,
            notes,
        };
        let (md, html) = report.write(out)?;
        done_in(t.elapsed().as_secs_f64());
        println!(
            "demo: finished in {:.1} min; open {} (or {})",
            started.elapsed().as_secs_f64() / 60.0,
            html.display(),
            md.display()
        );
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entry(name: &str, curl: &str) -> ManifestEntry {
        ManifestEntry {
            name: name.into(),
            file: PathBuf::from(format!("tuples/{name}.h5")),
            source: format!("{name}.data"),
            split: Split::Test,
            tags: serde_json::json!({ "curl": curl }),
            counts: serde_json::Value::Null,
        }
    }

    #[test]
    fn cases_take_the_curliness_classes_in_turn() {
        let all = [
            entry("b", "straight"),
            entry("a", "straight"),
            entry("c", "wavy"),
            entry("d", "curly"),
            entry("e", "curly"),
        ];
        let refs: Vec<&ManifestEntry> = all.iter().collect();
        let names = |k| pick_cases(&refs, k).iter().map(|e| e.name.clone()).collect::<Vec<_>>();
        assert_eq!(names(3), ["d", "a", "c"]);
        assert_eq!(names(5), ["d", "a", "c", "e", "b"]);
        assert_eq!(names(9).len(), 5);
        assert!(names(0).is_empty());
    }

    #[test]
    fn command_lines_quote_what_a_shell_would_split() {
        assert_eq!(quoted("out/demo/run"), "out/demo/run");
        assert_eq!(quoted("my runs/a"), "'my runs/a'");
        assert_eq!(quoted("it's"), "'it'\\''s'");
        assert_eq!(quoted(""), "''");
    }

    #[test]
    fn the_embedded_configurations_parse() {
        let dir = tempfile::tempdir().unwrap();
        let train = dir.path().join("train.toml");
        std::fs::write(&train, TRAIN_CONFIG).unwrap();
        hairtool_doae::TrainConfig::load(&train).unwrap();
        let synth = dir.path().join("synth.toml");
        std::fs::write(&synth, SYNTH_CONFIG).unwrap();
        hairtool_synth::SynthConfig::load(&synth).unwrap().validate().unwrap();
        let infer = dir.path().join("infer.toml");
        std::fs::write(&infer, INFER_CONFIG).unwrap();
        hairtool_reconstruct::InferConfig::load(&infer).unwrap();
    }
}
