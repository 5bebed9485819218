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
//! Each stage is one method of `Demo` (which holds the settings, the record of runs, the
//! runner and the report's notes) and returns what the later stages need.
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
//! is resumed with `train --resume`), eval and inference when their outputs read as the
//! current report types and name the current checkpoint, cases when their files exist.
//! `OUT/demo.json` records the settings and the time of each stage; a rerun with another
//! `--count`, `--strands` or `--seed` is refused.

use std::collections::BTreeMap;
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{anyhow, bail, Context, Result};
use clap::Parser;
use hairtool_dataset::{Manifest, ManifestEntry, Split};
use hairtool_doae::checkpoint::{latest_checkpoint, read_state};
use hairtool_doae::metrics::read_metrics;
use hairtool_doae::{EvalReport, Predictor};
use hairtool_procedural::Style;
use hairtool_reconstruct::InferReport;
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

/// Whether an eval report was made from the checkpoint `name`, by the path it records.
fn eval_made_from(path: &Path, name: &str) -> bool {
    report::read_report::<EvalReport>(path).is_ok_and(|r| names_checkpoint(&r.checkpoint, name))
}

/// Whether a reconstruction's report was made from the checkpoint `name`, by the path it records.
fn infer_made_from(path: &Path, name: &str) -> bool {
    report::read_report::<InferReport>(path)
        .ok()
        .and_then(|r| r.inputs.checkpoint)
        .is_some_and(|c| names_checkpoint(&c.to_string_lossy(), name))
}

fn names_checkpoint(recorded: &str, name: &str) -> bool {
    recorded.trim_end_matches('/').ends_with(name)
}

/// The one tag the demo reads from a manifest entry's free-form tags.
#[derive(Deserialize)]
struct CurlTag {
    curl: Option<String>,
}

fn curl_of(e: &ManifestEntry) -> String {
    CurlTag::deserialize(&e.tags).ok().and_then(|t| t.curl).unwrap_or_else(|| "untagged".to_string())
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

/// Where the stages write, under OUT.
struct Folders {
    out: PathBuf,
    /// `demo.json`.
    state: PathBuf,
    configs: PathBuf,
    collection: PathBuf,
    styles: PathBuf,
    synth: PathBuf,
    run: PathBuf,
    eval: PathBuf,
    cases: PathBuf,
    infer: PathBuf,
}

impl Folders {
    fn new(out: &Path) -> Self {
        Self {
            out: out.to_path_buf(),
            state: out.join("demo.json"),
            configs: out.join("configs"),
            collection: out.join("collection"),
            styles: out.join("styles"),
            synth: out.join("synth"),
            run: out.join("run"),
            eval: out.join("eval"),
            cases: out.join("cases"),
            infer: out.join("infer"),
        }
    }

    fn manifest(&self) -> PathBuf {
        self.synth.join("manifest.json")
    }
}

/// The configuration files in OUT/configs/.
struct Configs {
    synth: PathBuf,
    train: PathBuf,
    infer: PathBuf,
}

impl Configs {
    /// Writes the built-in configurations where they are missing (one that is there is kept,
    /// with a note when it differs).
    fn write(dir: &Path) -> Result<Self> {
        let write = |name: &str, text: &str| -> Result<PathBuf> {
            let path = dir.join(name);
            if !path.exists() {
                hairtool_strands::atomic::write_atomic(&path, text.as_bytes())
                    .with_context(|| format!("writing {}", path.display()))?;
            } else if std::fs::read_to_string(&path).ok().as_deref() != Some(text) {
                println!("note: {} differs from the built-in one; using it as it is", path.display());
            }
            Ok(path)
        };
        Ok(Self {
            synth: write("synth.toml", SYNTH_CONFIG)?,
            train: write("train.toml", TRAIN_CONFIG)?,
            infer: write("infer.toml", INFER_CONFIG)?,
        })
    }

    fn all(&self) -> [&Path; 3] {
        [&self.synth, &self.train, &self.infer]
    }
}

/// The picture of one style: its first hairstyle's strands rendered.
struct StylePicture {
    style: String,
    strands: PathBuf,
    png: PathBuf,
}

/// The dataset's splits, and the held-out hairstyles Table 1 and the cases use.
struct Splits<'m> {
    train: Vec<&'m ManifestEntry>,
    val: Vec<&'m ManifestEntry>,
    test: Vec<&'m ManifestEntry>,
    /// Table 1's split: "test", or "val" when the test split is empty.
    eval_split: &'static str,
    cases: Vec<&'m ManifestEntry>,
}

impl Splits<'_> {
    fn eval_entries(&self) -> &[&ManifestEntry] {
        if self.eval_split == "test" {
            &self.test
        } else {
            &self.val
        }
    }
}

/// The checkpoint the later stages use: the run's latest.
struct Trained {
    checkpoint: PathBuf,
    /// Its folder name (`ckpt-00000200`).
    name: String,
    iterations: usize,
}

/// Table 1's predictors, with their labels in the report.
const PREDICTORS: [(Predictor, &str); 3] = [
    (Predictor::Model, "model"),
    (Predictor::MeanLatent, "baseline: mean latent"),
    (Predictor::NearestTraining, "baseline: nearest training"),
];

/// The file `eval --predictor` writes into its --out folder.
fn eval_file(split: &str, predictor: Predictor) -> String {
    match predictor {
        Predictor::Model => format!("eval-{split}.json"),
        p => format!("eval-{split}-{}.json", p.name()),
    }
}

/// The keys of `DemoState` for each case's stage (`case:NAME`, `infer:NAME`).
fn case_keys(cases: &[&ManifestEntry], prefix: &str) -> Vec<String> {
    cases.iter().map(|e| format!("{prefix}:{}", e.name)).collect()
}

/// What the stages share: the settings, the folders, the record of runs into OUT
/// (`demo.json`), the runner and the notes for the report.
struct Demo<'a> {
    settings: &'a DemoCommand,
    folders: &'a Folders,
    started: Instant,
    state: DemoState,
    runner: Runner,
    /// The stages (keys of `DemoState::seconds`) this invocation ran.
    ran_now: BTreeMap<String, bool>,
    notes: Vec<String>,
}

impl DemoCommand {
    pub fn run(&self) -> Result<()> {
        let started = Instant::now();
        let folders = Folders::new(&self.out);
        let mut demo = Demo::open(self, &folders, started)?;
        let configs = Configs::write(&folders.configs)?;
        let styles = demo.collection()?;
        let manifest = demo.synth(&configs.synth)?;
        let splits = demo.splits(&manifest)?;
        let trained = demo.train(&configs.train, &splits)?;
        demo.eval(&trained, &splits)?;
        let made = demo.cases(&splits.cases)?;
        demo.infer(&splits.cases, &made, &trained, &configs.infer)?;
        demo.report(&configs, &styles, &manifest, &splits, &trained)
    }
}

impl<'a> Demo<'a> {
    /// Checks the settings and reads the record of earlier runs into this folder (refusing
    /// one made with other settings).
    fn open(settings: &'a DemoCommand, folders: &'a Folders, started: Instant) -> Result<Self> {
        let out = &folders.out;
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        if settings.count == 0 || settings.strands == 0 {
            bail!("--count and --strands must be at least 1");
        }
        if !(settings.minutes > 0.0 && settings.minutes.is_finite()) {
            bail!("--minutes must be a positive number");
        }
        let state_path = &folders.state;
        let state = if state_path.exists() {
            let text =
                std::fs::read_to_string(state_path).with_context(|| format!("reading {}", state_path.display()))?;
            let s: DemoState =
                serde_json::from_str(&text).with_context(|| format!("parsing {}", state_path.display()))?;
            if (s.count, s.strands, s.seed) != (settings.count, settings.strands, settings.seed) {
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
            DemoState { count: settings.count, strands: settings.strands, seed: settings.seed, ..DemoState::default() }
        };
        state.save(state_path)?;
        Ok(Self {
            settings,
            folders,
            started,
            state,
            runner: Runner::default(),
            ran_now: BTreeMap::new(),
            notes: Vec::new(),
        })
    }

    /// Records a finished stage (its seconds and the commands the runner ran), saves the
    /// state, marks the stage as run by this invocation and prints the time.
    fn finish(&mut self, key: &str, seconds: f64) -> Result<()> {
        self.state.seconds.insert(key.to_string(), seconds);
        self.state.commands.insert(key.to_string(), std::mem::take(&mut self.runner.commands));
        self.state.save(&self.folders.state)?;
        self.ran_now.insert(key.to_string(), true);
        done_in(seconds);
        Ok(())
    }

    /// Stage 1: the procedural collection, and one picture per style.
    fn collection(&mut self) -> Result<Vec<StylePicture>> {
        let (settings, folders) = (self.settings, self.folders);
        let collection = &folders.collection;
        let names: Vec<String> =
            (0..settings.count).map(|i| format!("{}_{i:04}", Style::ALL[i % Style::ALL.len()].name())).collect();
        stage(
            1,
            "collection",
            &format!("{} procedural hairstyles of mixed styles on the procedural bust", settings.count),
        );
        let pictures: Vec<StylePicture> = Style::ALL
            .iter()
            .zip(&names)
            .map(|(style, name)| StylePicture {
                style: style.name().to_string(),
                strands: collection.join(format!("{name}.data")),
                png: folders.styles.join(format!("{}.png", style.name())),
            })
            .collect();
        let strands_there = names.iter().all(|n| collection.join(format!("{n}.data")).is_file());
        if strands_there && pictures.iter().all(|p| p.png.is_file()) {
            skipped("every hairstyle and picture is there");
            return Ok(pictures);
        }
        let t = Instant::now();
        if !strands_there {
            self.runner.run(argv![
                "collection",
                "--count",
                settings.count.to_string(),
                "--strands",
                settings.strands.to_string(),
                "--seed",
                settings.seed.to_string(),
                "--out",
                collection,
            ])?;
        }
        for p in &pictures {
            self.runner.run(argv!["render", &p.strands, "-o", &p.png, "--size", "320"])?;
        }
        self.finish("collection", t.elapsed().as_secs_f64())?;
        Ok(pictures)
    }

    /// Stage 2: synthesis (resumes by itself; skipped when the manifest lists every
    /// hairstyle). Returns the manifest.
    fn synth(&mut self, config: &Path) -> Result<Manifest> {
        let (settings, folders) = (self.settings, self.folders);
        let synth = &folders.synth;
        let manifest_path = folders.manifest();
        stage(2, "synth", &format!("training tuples of the {} hairstyles", settings.count));
        let complete = Manifest::load(&manifest_path).ok().is_some_and(|m| {
            m.entries.len() == settings.count && m.entries.iter().all(|e| synth.join(&e.file).is_file())
        });
        if complete {
            skipped("the manifest lists every hairstyle");
        } else {
            let t = Instant::now();
            self.runner.run(argv![
                "synth",
                &folders.collection,
                "--out",
                synth,
                "--config",
                config,
                "--seed",
                settings.seed.to_string(),
            ])?;
            self.finish("synth", t.elapsed().as_secs_f64())?;
        }
        Manifest::load(&manifest_path).with_context(|| format!("reading {}", manifest_path.display()))
    }

    /// The splits of the manifest, Table 1's split (test, or val when test is empty) and the
    /// cases: from Table 1's split first, then from the other held-out one if it has too few.
    fn splits<'m>(&mut self, manifest: &'m Manifest) -> Result<Splits<'m>> {
        let settings = self.settings;
        let in_split = |s: Split| manifest.entries.iter().filter(move |e| e.split == s).collect::<Vec<_>>();
        let (train, val, test) = (in_split(Split::Train), in_split(Split::Val), in_split(Split::Test));
        if train.is_empty() {
            bail!(
                "the dataset has no train hairstyles (in {}); use a larger --count",
                self.folders.manifest().display()
            );
        }
        let eval_split = if !test.is_empty() {
            "test"
        } else if !val.is_empty() {
            self.notes.push("The test split is empty at this --count: Table 1 and the cases use the val split.".into());
            "val"
        } else {
            bail!(
                "the dataset has no held-out (val or test) hairstyles at --count {}; use a larger --count",
                settings.count
            );
        };
        let (eval_entries, other_held_out) = if eval_split == "test" { (&test, &val) } else { (&val, &test) };
        let held_out: Vec<&ManifestEntry> = eval_entries.iter().chain(other_held_out.iter()).copied().collect();
        let first = pick_cases(eval_entries, settings.cases);
        let rest: Vec<&ManifestEntry> =
            held_out.iter().copied().filter(|e| !first.iter().any(|f| f.name == e.name)).collect();
        let rest = pick_cases(&rest, settings.cases.saturating_sub(first.len()));
        let cases: Vec<&ManifestEntry> = first.into_iter().chain(rest).collect();
        if cases.len() < settings.cases {
            self.notes.push(format!("Only {} held-out hairstyles for --cases {}.", cases.len(), settings.cases));
        }
        Ok(Splits { train, val, test, eval_split, cases })
    }

    /// Stage 3: training, within what the budget leaves after the estimates for the later
    /// stages (an interrupted run resumes; a finished one is kept). Returns the latest
    /// checkpoint.
    fn train(&mut self, config: &Path, splits: &Splits) -> Result<Trained> {
        let (settings, folders) = (self.settings, self.folders);
        let run_dir = &folders.run;
        let reserve_seconds = EVAL_FIXED_SECONDS
            + EVAL_SECONDS_PER_HAIRSTYLE * splits.eval_entries().len() as f64
            + CASE_SECONDS * splits.cases.len() as f64
            + MEAN_LATENT_SECONDS_PER_HAIRSTYLE * splits.train.len() as f64
            + REPORT_SECONDS;
        let before_seconds: f64 = ["collection", "synth"].iter().filter_map(|k| self.state.seconds.get(*k)).sum();
        let existing = latest_checkpoint(run_dir).with_context(|| format!("reading {}", run_dir.display()))?;
        let existing_state = match &existing {
            Some(dir) => Some(read_state(dir).with_context(|| format!("reading {}", dir.display()))?.1),
            None => None,
        };
        stage(
            3,
            "train",
            &format!("a tiny DOAE on {} train hairstyles ({} val)", splits.train.len(), splits.val.len()),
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
            let minutes = ((settings.minutes * 60.0 - before_seconds - reserve_seconds - already_seconds) / 60.0)
                .max(MIN_TRAIN_MINUTES);
            println!(
                "  budget {minutes:.2} min of --minutes {}: collection + synth took {:.1} min, {:.1} min kept for eval, {} and the report{}",
                settings.minutes,
                before_seconds / 60.0,
                reserve_seconds / 60.0,
                plural(splits.cases.len(), "case"),
                if already_seconds > 0.0 { format!(", {:.1} min trained before", already_seconds / 60.0) } else { String::new() }
            );
            let t = Instant::now();
            let mut args = argv![
                "train",
                "--data",
                &folders.synth,
                "--config",
                config,
                "--out",
                run_dir,
                "--minutes",
                format!("{minutes:.3}"),
            ];
            if existing.is_some() {
                args.push("--resume".into());
            }
            self.runner.run(args)?;
            self.state.train_budget_minutes = Some(minutes + already_seconds / 60.0);
            self.finish("train", t.elapsed().as_secs_f64() + already_seconds)?;
        }
        let checkpoint =
            latest_checkpoint(run_dir)?.ok_or_else(|| anyhow!("no checkpoint in {}", run_dir.display()))?;
        let (_, train_state) = read_state(&checkpoint)?;
        Ok(Trained { name: checkpoint_name(&checkpoint), iterations: train_state.iteration, checkpoint })
    }

    /// Stage 4: Table 1, the model and the two baselines (each skipped when its report names
    /// the current checkpoint).
    fn eval(&mut self, trained: &Trained, splits: &Splits) -> Result<()> {
        let folders = self.folders;
        let split = splits.eval_split;
        stage(
            4,
            "eval",
            &format!(
                "Table 1 on {}, model and two baselines",
                plural(splits.eval_entries().len(), &format!("{split} hairstyle"))
            ),
        );
        let current = |p: Predictor| eval_made_from(&folders.eval.join(eval_file(split, p)), &trained.name);
        if PREDICTORS.iter().all(|(p, _)| current(*p)) {
            skipped("every eval report names the current checkpoint");
            return Ok(());
        }
        let t = Instant::now();
        for (predictor, _) in PREDICTORS {
            if current(predictor) {
                continue;
            }
            self.runner.run(argv![
                "eval",
                "--checkpoint",
                &folders.run,
                "--data",
                &folders.synth,
                "--split",
                split,
                "--predictor",
                predictor.name(),
                "--out",
                &folders.eval,
            ])?;
        }
        self.finish("eval", t.elapsed().as_secs_f64())
    }

    /// Stage 5: an inference case from each held-out hairstyle, with ground-truth pictures
    /// (kept when its files are there). Returns which cases exist; a failed one is a note.
    fn cases(&mut self, cases: &[&ManifestEntry]) -> Result<BTreeMap<String, bool>> {
        let (settings, folders) = (self.settings, self.folders);
        stage(
            5,
            "cases",
            &format!(
                "{} of held-out hairstyles ({})",
                plural(cases.len(), "synthetic portrait"),
                cases.iter().map(|e| e.name.as_str()).collect::<Vec<_>>().join(", ")
            ),
        );
        let mut case_ok: BTreeMap<String, bool> = BTreeMap::new();
        for (i, e) in cases.iter().enumerate() {
            let dir = folders.cases.join(&e.name);
            let key = format!("case:{}", e.name);
            if dir.join("truth.json").is_file() && dir.join("truth_views.png").is_file() {
                skipped(&format!("{} is there", dir.display()));
                case_ok.insert(e.name.clone(), true);
                continue;
            }
            let t = Instant::now();
            let strands = folders.collection.join(format!("{}.data", e.name));
            let strands = if strands.is_file() { strands } else { PathBuf::from(&e.source) };
            let runner = &mut self.runner;
            let made = runner
                .run(argv![
                    "case",
                    "--strands",
                    &strands,
                    "--tuple",
                    folders.synth.join(&e.file),
                    "--out",
                    &dir,
                    "--seed",
                    (settings.seed.wrapping_mul(1000).wrapping_add(i as u64)).to_string(),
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
                    self.finish(&key, t.elapsed().as_secs_f64())?;
                }
                Err(err) => {
                    self.runner.commands.clear();
                    println!("  case {} failed: {err:#}", e.name);
                    self.notes.push(format!("Making the case {} failed: {err:#}", e.name));
                    case_ok.insert(e.name.clone(), false);
                }
            }
        }
        Ok(case_ok)
    }

    /// Stage 6: inference on each case that was made (Table 2); skipped when its report names
    /// the current checkpoint, a failure is a note.
    fn infer(
        &mut self,
        cases: &[&ManifestEntry],
        made: &BTreeMap<String, bool>,
        trained: &Trained,
        config: &Path,
    ) -> Result<()> {
        let folders = self.folders;
        stage(6, "infer", &format!("strands from each portrait with the checkpoint {}", trained.name));
        for e in cases {
            if made.get(&e.name) != Some(&true) {
                continue;
            }
            let dir = folders.cases.join(&e.name);
            let rec = folders.infer.join(&e.name);
            let key = format!("infer:{}", e.name);
            if infer_made_from(&rec.join("report.json"), &trained.name) {
                skipped(&format!("{} names the current checkpoint", rec.join("report.json").display()));
                continue;
            }
            let t = Instant::now();
            let result = self.runner.run(argv![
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
                &folders.run,
                "--out",
                &rec,
                "--config",
                config,
            ]);
            match result {
                Ok(()) => self.finish(&key, t.elapsed().as_secs_f64())?,
                Err(err) => {
                    self.runner.commands.clear();
                    println!("  infer on {} failed: {err:#}", e.name);
                    self.notes.push(format!("Inference on {} failed: {err:#}", e.name));
                }
            }
        }
        Ok(())
    }

    /// Stage 7: `report.md` and `report.html`, from what the stages left in OUT.
    fn report(
        mut self,
        configs: &Configs,
        styles: &[StylePicture],
        manifest: &Manifest,
        splits: &Splits,
        trained: &Trained,
    ) -> Result<()> {
        let (settings, folders) = (self.settings, self.folders);
        let out = &folders.out;
        stage(7, "report", &format!("{} and {}", out.join("report.md").display(), out.join("report.html").display()));
        let t = Instant::now();
        let stages = self.stage_rows(configs, manifest, splits, trained);
        let mut dataset = DatasetSummary::default();
        for (name, entries) in [("train", &splits.train), ("val", &splits.val), ("test", &splits.test)] {
            let n = |c: &str| entries.iter().filter(|e| curl_of(e) == c).count();
            dataset.splits.push((name.to_string(), entries.len(), n("curly"), n("straight"), n("wavy")));
        }
        let training = self.training_summary(trained);
        let table1 = self.table1(splits.eval_split);
        let cases = self.case_rows(&splits.cases);

        // Every command line of the stages, in stage order (from this run or the earlier ones).
        let mut keys: Vec<String> = ["collection", "synth", "train", "eval"].map(String::from).to_vec();
        keys.extend(case_keys(&splits.cases, "case"));
        keys.extend(case_keys(&splits.cases, "infer"));
        let commands: Vec<String> = keys.iter().filter_map(|k| self.state.commands.get(k)).flatten().cloned().collect();
        let total_seconds: f64 = stages.iter().filter_map(|s| s.seconds).sum();
        self.notes.insert(
            0,
            format!(
                "Time budget --minutes {}: the stages took {:.1} min together (this invocation: {:.1} min); training was given what the estimates for eval ({} held-out hairstyles), the cases ({} × {CASE_SECONDS:.0} s) and the report left.",
                settings.minutes,
                total_seconds / 60.0,
                self.started.elapsed().as_secs_f64() / 60.0,
                splits.eval_entries().len(),
                splits.cases.len()
            ),
        );
        let mut config_links = Vec::new();
        for p in configs.all() {
            let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            config_links.push((Link { label: rel(out, p), path: rel(out, p) }, text));
        }
        let loss_png = folders.run.join("loss.png");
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
                ("minutes".into(), settings.minutes.to_string()),
                ("count".into(), settings.count.to_string()),
                ("strands".into(), settings.strands.to_string()),
                ("cases".into(), settings.cases.to_string()),
                ("seed".into(), settings.seed.to_string()),
            ],
            configs: config_links,
            stages,
            commands,
            dataset,
            styles: styles
                .iter()
                .filter(|p| p.png.is_file())
                .map(|p| Link { label: p.style.clone(), path: rel(out, &p.png) })
                .collect(),
            training: Some(training),
            loss_curve: loss_png.is_file().then(|| rel(out, &loss_png)),
            table1,
            cases,
            notes: self.notes,
        };
        let (md, html) = report.write(out)?;
        done_in(t.elapsed().as_secs_f64());
        println!(
            "demo: finished in {:.1} min; open {} (or {})",
            self.started.elapsed().as_secs_f64() / 60.0,
            html.display(),
            md.display()
        );
        Ok(())
    }

    /// The timings table: each stage's seconds (summed over its cases) and what it made.
    fn stage_rows(&self, configs: &Configs, manifest: &Manifest, splits: &Splits, trained: &Trained) -> Vec<StageRow> {
        let (settings, out) = (self.settings, &self.folders.out);
        let row = |name: &str, keys: &[String], note: String| {
            let secs: Vec<f64> = keys.iter().filter_map(|k| self.state.seconds.get(k).copied()).collect();
            StageRow {
                name: name.to_string(),
                seconds: (!secs.is_empty()).then(|| secs.iter().sum()),
                ran_now: keys.iter().any(|k| self.ran_now.get(k).copied().unwrap_or(false)),
                note,
            }
        };
        let budget = self.state.train_budget_minutes;
        let eval_hairstyles = plural(splits.eval_entries().len(), &format!("{} hairstyle", splits.eval_split));
        vec![
            row(
                "collection",
                &["collection".into()],
                format!("{} hairstyles, {} strands ± 20 %, one picture per style", settings.count, settings.strands),
            ),
            row(
                "synth",
                &["synth".into()],
                format!("{} tuples ({})", manifest.entries.len(), rel(out, &configs.synth)),
            ),
            row(
                "train",
                &["train".into()],
                format!(
                    "{} iterations{}",
                    trained.iterations,
                    budget.map(|b| format!(", budget {b:.1} min")).unwrap_or_default()
                ),
            ),
            row("eval", &["eval".into()], format!("{eval_hairstyles} × 3 predictors")),
            row(
                "cases",
                &case_keys(&splits.cases, "case"),
                format!("{} + ground-truth views", plural(splits.cases.len(), "portrait")),
            ),
            row(
                "infer",
                &case_keys(&splits.cases, "infer"),
                format!("{} ({})", plural(splits.cases.len(), "reconstruction"), rel(out, &configs.infer)),
            ),
        ]
    }

    /// The training paragraph, from the run's metrics.
    fn training_summary(&self, trained: &Trained) -> TrainingSummary {
        let metrics = read_metrics(&self.folders.run.join("metrics.jsonl")).unwrap_or_default();
        let train_lines: Vec<_> = metrics.iter().filter(|l| l.split == "train").collect();
        TrainingSummary {
            iterations: trained.iterations,
            budget_minutes: self.state.train_budget_minutes.unwrap_or(f64::NAN),
            train_seconds: self.state.seconds.get("train").copied().unwrap_or(f64::NAN),
            seconds_per_iteration: (!train_lines.is_empty())
                .then(|| train_lines.iter().map(|l| l.seconds).sum::<f64>() / train_lines.len() as f64),
            first_loss: train_lines.first().map(|l| l.loss.total as f64),
            last_loss: train_lines.last().map(|l| l.loss.total as f64),
            last_val_loss: metrics.iter().rev().find(|l| l.split == "val").map(|l| l.loss.total as f64),
            checkpoint: rel(&self.folders.out, &trained.checkpoint),
        }
    }

    /// Table 1 from the eval reports; a report that does not read is a note.
    fn table1(&mut self, split: &str) -> Table1 {
        let out = &self.folders.out;
        let mut table1 = Table1 { split: split.to_string(), rows: Vec::new() };
        for (predictor, label) in PREDICTORS {
            let path = self.folders.eval.join(eval_file(split, predictor));
            match report::load_eval(&path, label, &rel(out, &path)) {
                Ok(r) => table1.rows.push(r),
                Err(err) => self.notes.push(format!("No Table 1 row for {}: {err:#}", predictor.name())),
            }
        }
        table1
    }

    /// Table 2's rows and the cases' pictures; what does not read is a note.
    fn case_rows(&mut self, cases: &[&ManifestEntry]) -> Vec<CaseRow> {
        let folders = self.folders;
        let out = &folders.out;
        let mut rows = Vec::new();
        for e in cases {
            let dir = folders.cases.join(&e.name);
            let rec = folders.infer.join(&e.name);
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
            self.notes.extend(report::load_case_metrics(&mut c, &rec.join("report.json"), &dir.join("truth.json")));
            rows.push(c);
        }
        rows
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
