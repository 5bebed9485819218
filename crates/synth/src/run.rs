//! Synthesising a collection: resumable, atomic, parallel, shardable, with a progress bar and
//! a failure summary.
//!
//! Layout of an output folder:
//! - `tuples/NAME.h5` — one tuple per hairstyle, written atomically (temp file + rename), so a
//!   file that exists is complete and a rerun skips it; a rerun also removes the temporary
//!   files (`.NAME.h5.tmpPID`) of killed runs whose process is gone;
//! - `manifests/shard-I-of-N.json` — the manifest of one shard's finished tuples;
//! - `failures/shard-I-of-N.json` — hairstyles that failed, with the reason;
//! - `timings/NAME.json` — seconds per stage (kept out of the tuple, whose bytes are
//!   deterministic);
//! - `manifest.json` — the merged manifest (written directly when there is one shard, or by
//!   [`merge_manifests`] / `hairtool manifest`).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use hairtool_dataset::manifest::{Manifest, ManifestEntry, Split};
use hairtool_dataset::{
    read_tuple, remove_stale_temporaries, tuple_schema_version, write_tuple, DatasetError, Parts, TupleWriter,
    SCHEMA_VERSION,
};
use hairtool_geometry::Mesh;
use hairtool_strands::formats::{read_strands, NonFinitePolicy, ReadOptions};
use hairtool_strands::frames::{FramePreset, FrameSpec};
use indicatif::{ProgressBar, ProgressStyle};

use crate::config::SynthConfig;
use crate::inputs::Input;
use crate::pipeline::{prepare, synthesize_with, EarlyParts, Prepared, Shared};

/// How a collection run behaves.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub out: PathBuf,
    /// `(index, count)`: this run's share of the inputs.
    pub shard: (usize, usize),
    /// Hairstyles processed at the same time (each one also uses every core inside).
    pub jobs: usize,
    /// The bar the run advances, one step per hairstyle (`ProgressBar::hidden()` for none). The
    /// caller makes it, so that it can share the terminal with its other output.
    pub progress: ProgressBar,
}

/// What a run did. Its JSON adds the counts (`written_count`, `failed_count`,
/// `removed_temporaries_count`) to the fields, for readers that want the figures only.
#[derive(Debug, Clone, Default, serde::Serialize)]
#[serde(into = "RunSummaryJson")]
pub struct RunSummary {
    pub written: Vec<String>,
    pub skipped_existing: usize,
    pub failed: Vec<Failure>,
    pub seconds: f64,
    pub manifest: PathBuf,
    /// Temporary files of killed runs removed at the start (their writers were gone).
    pub removed_temporaries: Vec<PathBuf>,
}

/// [`RunSummary`] as JSON: its fields and their counts.
#[derive(serde::Serialize)]
struct RunSummaryJson {
    written_count: usize,
    skipped_existing: usize,
    failed_count: usize,
    removed_temporaries_count: usize,
    seconds: f64,
    manifest: PathBuf,
    written: Vec<String>,
    failed: Vec<Failure>,
    removed_temporaries: Vec<PathBuf>,
}

impl From<RunSummary> for RunSummaryJson {
    fn from(s: RunSummary) -> Self {
        RunSummaryJson {
            written_count: s.written.len(),
            skipped_existing: s.skipped_existing,
            failed_count: s.failed.len(),
            removed_temporaries_count: s.removed_temporaries.len(),
            seconds: s.seconds,
            manifest: s.manifest,
            written: s.written,
            failed: s.failed,
            removed_temporaries: s.removed_temporaries,
        }
    }
}

/// One hairstyle that failed, and why.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Failure {
    pub name: String,
    pub source: PathBuf,
    pub reason: String,
}

/// Errors that stop the whole run (a single hairstyle's failure does not). Causes are printed in
/// the message and are not also the `source`.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("{what}: {cause}, in {path}")]
    Io { what: &'static str, cause: std::io::Error, path: PathBuf },
    #[error("preparing the bust: {0}")]
    Bust(String),
    #[error("frame preset {0:?} is unknown (usc, difflocks, ct2hair, mm, cm)")]
    Frame(String),
    #[error(transparent)]
    Dataset(#[from] hairtool_dataset::DatasetError),
}

/// The tuple file of a hairstyle.
pub fn tuple_path(out: &Path, name: &str) -> PathBuf {
    out.join("tuples").join(format!("{name}.h5"))
}

fn shard_file(out: &Path, folder: &str, shard: (usize, usize)) -> PathBuf {
    out.join(folder).join(format!("shard-{}-of-{}.json", shard.0, shard.1))
}

/// Synthesises every input not done yet; see the module docs.
pub fn run(inputs: &[Input], bust: Mesh, cfg: &SynthConfig, opts: &RunOptions) -> Result<RunSummary, RunError> {
    let started = Instant::now();
    let preset: FramePreset = cfg.frame.parse().map_err(|_| RunError::Frame(cfg.frame.clone()))?;
    for sub in ["tuples", "manifests", "failures"] {
        let d = opts.out.join(sub);
        std::fs::create_dir_all(&d).map_err(|cause| RunError::Io {
            what: "creating the output folder",
            cause,
            path: d,
        })?;
    }
    // A run killed by SIGKILL leaves `.NAME.h5.tmpPID` files that nobody else removes.
    let removed_temporaries = remove_stale_temporaries(&opts.out.join("tuples"))?;
    // Tuples of an older layout are made again (replaced atomically).
    let done = |i: &&Input| {
        let p = tuple_path(&opts.out, &i.name);
        p.exists() && tuple_schema_version(&p).is_ok_and(|v| v == SCHEMA_VERSION)
    };
    let todo: Vec<&Input> = inputs.iter().filter(|i| !done(i)).collect();
    let skipped_existing = inputs.len() - todo.len();
    // The bust is prepared beside reading and densifying the first hairstyle.
    let (shared, first) = match todo.first() {
        None => (None, None),
        Some(input) => {
            let (shared, first) =
                rayon::join(|| Shared::new(bust, cfg), || read_prepared(input, preset, cfg, &|_: &str| {}));
            (Some(shared.map_err(|e| RunError::Bust(e.to_string()))?), Some(first))
        }
    };
    let first = Mutex::new(first);

    let bar = opts.progress.clone();
    bar.set_length(todo.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{spinner} synth [{bar:30}] {pos}/{len} {elapsed_precise} eta {eta} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    let next = AtomicUsize::new(0);
    let written = Mutex::new(Vec::new());
    let failed = Mutex::new(Vec::new());
    if let Some(shared) = &shared {
        std::thread::scope(|scope| {
            for _ in 0..opts.jobs.max(1).min(todo.len().max(1)) {
                scope.spawn(|| loop {
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    let Some(input) = todo.get(k) else { break };
                    let show = |stage: &str| bar.set_message(format!("{} · {stage}", input.name));
                    let ready = if k == 0 { first.lock().ok().and_then(|mut f| f.take()) } else { None };
                    let prepared = ready.unwrap_or_else(|| read_prepared(input, preset, cfg, &show));
                    match prepared.and_then(|p| finish(input, p, shared, cfg, &opts.out, &show)) {
                        Ok(()) => written.lock().map(|mut w| w.push(input.name.clone())).unwrap_or(()),
                        Err(reason) => {
                            bar.println(format!("failed: {}: {reason}", input.path.display()));
                            failed
                                .lock()
                                .map(|mut f| {
                                    f.push(Failure { name: input.name.clone(), source: input.path.clone(), reason })
                                })
                                .unwrap_or(())
                        }
                    }
                    bar.inc(1);
                });
            }
        });
    }
    bar.finish_and_clear();
    let mut written = written.into_inner().unwrap_or_default();
    written.sort();
    let mut failed = failed.into_inner().unwrap_or_default();
    failed.sort_by(|a, b| a.name.cmp(&b.name));

    let manifest = shard_manifest(inputs, cfg, &opts.out)?;
    let mpath = shard_file(&opts.out, "manifests", opts.shard);
    manifest.save(&mpath)?;
    let fpath = shard_file(&opts.out, "failures", opts.shard);
    let ftext = serde_json::to_string_pretty(&failed).unwrap_or_default();
    std::fs::write(&fpath, ftext).map_err(|cause| RunError::Io {
        what: "writing the failure list",
        cause,
        path: fpath,
    })?;
    let merged = if opts.shard.1 == 1 {
        let p = opts.out.join("manifest.json");
        manifest.save(&p)?;
        p
    } else {
        mpath
    };
    Ok(RunSummary {
        written,
        skipped_existing,
        failed,
        seconds: started.elapsed().as_secs_f64(),
        manifest: merged,
        removed_temporaries,
    })
}

/// Reads, converts, cleans and densifies one hairstyle; the error is the reason.
fn read_prepared(
    input: &Input,
    preset: FramePreset,
    cfg: &SynthConfig,
    on_stage: &(dyn Fn(&str) + Sync),
) -> Result<Prepared, String> {
    on_stage("read");
    let (mut hair, _) =
        read_strands(&input.path, &ReadOptions { non_finite: NonFinitePolicy::Drop }).map_err(|e| e.to_string())?;
    FrameSpec::preset(preset).apply(&mut hair).map_err(|e| e.to_string())?;
    prepare(hair, cfg, on_stage).map_err(|e| format!("{e}, in {}", input.path.to_string_lossy()))
}

/// Synthesises a prepared hairstyle and writes its tuple; the error is the reason.
fn finish(
    input: &Input,
    prepared: Prepared,
    shared: &Shared,
    cfg: &SynthConfig,
    out: &Path,
    on_stage: &(dyn Fn(&str) + Sync),
) -> Result<(), String> {
    let source = input.path.to_string_lossy();
    let path = tuple_path(out, &input.name);
    // Uncompressed, the uniform cloud (four fifths of the file) is written while the signed
    // distances are computed.
    let early = EarlyTuple { path: &path, writer: Mutex::new(None) };
    let early_parts: Option<&dyn EarlyParts> = (cfg.compression == 0).then_some(&early);
    let tuple = synthesize_with(prepared, &input.name, &source, shared, cfg, on_stage, early_parts)
        .map_err(|e| format!("{e}, in {source}"))?;
    on_stage("write");
    let timings = out.join("timings").join(format!("{}.json", input.name));
    hairtool_strands::atomic::write_atomic(&timings, tuple.info.seconds.to_string().as_bytes())
        .map_err(|e| format!("writing {}: {e}", timings.display()))?;
    match early.writer.into_inner().ok().flatten() {
        Some(Ok(writer)) => writer.finish(&tuple, cfg.compression),
        Some(Err(e)) => Err(e),
        None => write_tuple(&path, &tuple, cfg.compression),
    }
    .map_err(|e| e.to_string())
}

/// The tuple file of one hairstyle, started with its uniform cloud (see [`EarlyParts`]).
struct EarlyTuple<'a> {
    path: &'a Path,
    /// The writer once the cloud came (or why it could not start).
    writer: Mutex<Option<Result<TupleWriter, DatasetError>>>,
}

impl EarlyParts for EarlyTuple<'_> {
    fn uniform(&self, rows: &Arc<Vec<[f32; 7]>>) {
        if let Ok(mut w) = self.writer.lock() {
            *w = Some(TupleWriter::start(self.path, Arc::clone(rows)));
        }
    }

    fn settle(&self) {
        if let Ok(mut w) = self.writer.lock() {
            if let Some(Ok(writer)) = w.as_mut() {
                if let Err(e) = writer.wait() {
                    *w = Some(Err(e));
                }
            }
        }
    }
}

/// The manifest of the inputs whose tuples exist, from the tuples' own attributes.
fn shard_manifest(inputs: &[Input], cfg: &SynthConfig, out: &Path) -> Result<Manifest, RunError> {
    let mut entries = Vec::new();
    for i in inputs {
        let p = tuple_path(out, &i.name);
        if !p.exists() {
            continue;
        }
        let t = read_tuple(&p, Parts::INFO)?;
        entries.push(ManifestEntry {
            name: i.name.clone(),
            file: PathBuf::from("tuples").join(format!("{}.h5", i.name)),
            source: t.info.source,
            split: Split::of(&i.name, cfg.val_fraction, cfg.test_fraction),
            tags: t.info.tags,
            counts: t.info.counts,
        });
    }
    let mut m = Manifest {
        hairtool_version: env!("CARGO_PKG_VERSION").to_string(),
        params: serde_json::to_value(cfg).unwrap_or_default(),
        entries,
    };
    m.normalise();
    Ok(m)
}

/// Merges the shard manifests of one or more output folders into `DIR/manifest.json` of the
/// first (entries' files made relative to it). Returns the merged manifest.
pub fn merge_manifests(dirs: &[PathBuf]) -> Result<(PathBuf, Manifest), RunError> {
    let first = dirs.first().cloned().unwrap_or_else(|| PathBuf::from("."));
    let mut merged = Manifest { hairtool_version: env!("CARGO_PKG_VERSION").to_string(), ..Manifest::default() };
    for d in dirs {
        let mdir = d.join("manifests");
        let rd = std::fs::read_dir(&mdir).map_err(|cause| RunError::Io {
            what: "listing shard manifests",
            cause,
            path: mdir.clone(),
        })?;
        let mut files: Vec<PathBuf> = rd
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e == "json"))
            .collect();
        files.sort();
        for f in files {
            let m = Manifest::load(&f)?;
            if merged.params.is_null() {
                merged.params = m.params.clone();
            }
            for mut e in m.entries {
                if d != &first {
                    e.file = pathdiff(&d.join(&e.file), &first);
                }
                merged.entries.push(e);
            }
        }
    }
    merged.normalise();
    let path = first.join("manifest.json");
    merged.save(&path)?;
    Ok((path, merged))
}

/// `target` relative to `base` when it lies under it, else absolute.
fn pathdiff(target: &Path, base: &Path) -> PathBuf {
    target
        .strip_prefix(base)
        .map(Path::to_path_buf)
        .unwrap_or_else(|_| std::fs::canonicalize(target).unwrap_or_else(|_| target.to_path_buf()))
}

#[cfg(test)]
mod tests {
    use glam::Vec3;
    use hairtool_strands::formats::{write_strands, WriteOptions};
    use hairtool_strands::Hairstyle;

    use super::*;

    /// A bust that cannot be prepared stops the run with the bust's error and leaves no tuple,
    /// no temporary file and no manifest behind.
    #[test]
    fn a_bust_that_cannot_be_prepared_stops_the_run_and_writes_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let strands: Vec<Vec<Vec3>> = (0..50)
            .map(|i| (0..20).map(|k| Vec3::new(i as f32 * 0.002, 1.6 - k as f32 * 0.005, 0.1)).collect())
            .collect();
        let file = dir.path().join("h.data");
        write_strands(&file, &Hairstyle::from_strands(strands), &WriteOptions::default()).unwrap();
        // One triangle: open, so the bust check fails.
        let bust = Mesh {
            vertices: vec![Vec3::new(0.0, 1.5, 0.0), Vec3::new(0.1, 1.5, 0.0), Vec3::new(0.0, 1.6, 0.0)],
            faces: vec![[0, 1, 2]],
        };
        let out = dir.path().join("out");
        let opts = RunOptions { out: out.clone(), shard: (0, 1), jobs: 2, progress: ProgressBar::hidden() };
        let inputs = vec![Input { name: "h".into(), path: file }];
        let err = run(&inputs, bust, &SynthConfig::default(), &opts).unwrap_err().to_string();
        assert!(err.starts_with("preparing the bust"), "{err}");
        let left: Vec<_> = std::fs::read_dir(out.join("tuples")).unwrap().filter_map(|e| e.ok()).collect();
        assert!(left.is_empty(), "{left:?}");
        assert!(!out.join("manifest.json").exists());
    }
}
