//! `hairtool synth` and `hairtool manifest`: training tuples from strand collections.

use std::path::PathBuf;

use anyhow::{bail, Context};
use hairtool_synth::inputs::{collect_inputs, shard};
use hairtool_synth::run::{merge_manifests, run, RunOptions};
use hairtool_synth::SynthConfig;
use tracing::{info, warn};

use hairtool_geometry::bust_file::load_bust;

use super::PartialFailure;

/// Turn strand hairstyles into training tuples (SPEC section 2): hair mesh ∪ bust, salient and
/// uniform clouds, supervision queries with signed distance and orientation bins; one HDF5 file
/// per hairstyle in OUT/tuples/, a manifest in OUT/manifest.json.
///
/// Reruns skip finished tuples (resume after a kill); outputs appear atomically; a hairstyle
/// that fails is reported and the rest go on (exit status 3 when some failed).
#[derive(Debug, Clone, clap::Args)]
pub struct SynthCommand {
    /// Strand files, folders (searched recursively for .data .hair .bin .ply .obj .npz) or list
    /// files (.txt/.lst: one path per line).
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// Bust mesh in the USC frame (welded and checked closed). Default: the procedural bust.
    #[arg(long)]
    pub bust: Option<PathBuf>,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Synthesis parameters (TOML; see configs/synth.toml). Default: the SPEC's defaults.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// This run's deterministic share, I/N (0-based): e.g. `--shard $SLURM_ARRAY_TASK_ID/100`.
    #[arg(long, value_parser = parse_shard, default_value = "0/1")]
    pub shard: (usize, usize),
    /// Hairstyles processed at once (each also uses every core): about 0.6 GB of memory each
    /// at the default parameters.
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
    /// Override the config's seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Override the config's frame preset (usc, difflocks, ct2hair, mm, cm).
    #[arg(long)]
    pub frame: Option<String>,
    /// Print the run summary as one JSON object on stdout (counts, tuples written, failures
    /// with their reasons, the manifest's path) instead of text.
    #[arg(long)]
    pub json: bool,
}

pub fn parse_shard(s: &str) -> Result<(usize, usize), String> {
    let (i, n) = s.split_once('/').ok_or_else(|| format!("expected I/N, got {s:?}"))?;
    let i: usize = i.trim().parse().map_err(|_| format!("bad shard index in {s:?}"))?;
    let n: usize = n.trim().parse().map_err(|_| format!("bad shard count in {s:?}"))?;
    if n == 0 || i >= n {
        return Err(format!("shard {i}/{n}: need 0 <= I < N"));
    }
    Ok((i, n))
}

impl SynthCommand {
    pub fn run(&self) -> anyhow::Result<()> {
        let mut cfg = match &self.config {
            Some(p) => SynthConfig::load(p)?,
            None => SynthConfig::default(),
        };
        if let Some(s) = self.seed {
            cfg.seed = s;
        }
        if let Some(f) = &self.frame {
            cfg.frame = f.clone();
        }
        cfg.validate()?;
        let all = collect_inputs(&self.inputs)?;
        if all.is_empty() {
            bail!("no strand files found in {:?}", self.inputs);
        }
        let mine = shard(all.clone(), self.shard.0, self.shard.1);
        let bust = load_bust(self.bust.as_deref())?;
        info!(
            "synth: {} hairstyles found, {} in shard {}/{}, output {}",
            all.len(),
            mine.len(),
            self.shard.0,
            self.shard.1,
            self.out.display()
        );
        let progress = super::log::progress_bar(0);
        let opts = RunOptions { out: self.out.clone(), shard: self.shard, jobs: self.jobs, progress };
        let summary = run(&mine, bust, &cfg, &opts).context("synthesis run")?;
        if !summary.removed_temporaries.is_empty() {
            info!(
                "synth: removed {} temporary files of killed runs from {}",
                summary.removed_temporaries.len(),
                self.out.join("tuples").display()
            );
        }
        for f in &summary.failed {
            warn!("failed {}: {}", f.name, f.reason);
        }
        if self.json {
            println!("{}", serde_json::to_string_pretty(&summary)?);
        } else {
            println!(
                "synth: {} written, {} already there, {} failed in {:.1} s; manifest {}",
                summary.written.len(),
                summary.skipped_existing,
                summary.failed.len(),
                summary.seconds,
                summary.manifest.display()
            );
        }
        if !summary.failed.is_empty() {
            return Err(PartialFailure(format!(
                "{} of {} hairstyles failed (listed above and in {})",
                summary.failed.len(),
                mine.len(),
                self.out.join("failures").display()
            ))
            .into());
        }
        Ok(())
    }
}

/// Merge the shard manifests of synth output folders into one manifest.json (in the first);
/// with --check, check every tuple the manifest lists instead.
#[derive(Debug, Clone, clap::Args)]
pub struct ManifestCommand {
    /// Output folders of `hairtool synth` (their manifests/ subfolders are merged).
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// Check the dataset in each folder instead of merging: every tuple listed in its
    /// manifest.json is opened and its header, shapes and layout checked (what `hairtool
    /// train` checks before its first step); every bad file is listed with its reason, and the
    /// exit status is 3 when there is one.
    #[arg(long)]
    pub check: bool,
}

impl ManifestCommand {
    pub fn run(&self) -> anyhow::Result<()> {
        if self.check {
            return self.check();
        }
        let (path, m) = merge_manifests(&self.dirs)?;
        let count = |s| m.split(s).count();
        use hairtool_dataset::Split;
        println!(
            "{}: {} hairstyles (train {}, val {}, test {})",
            path.display(),
            m.entries.len(),
            count(Split::Train),
            count(Split::Val),
            count(Split::Test)
        );
        Ok(())
    }

    fn check(&self) -> anyhow::Result<()> {
        let mut bad_total = 0;
        for dir in &self.dirs {
            let bar = super::log::progress_bar(0);
            let (good, bad) = hairtool_dataset::index_dataset(dir, None, &|done, total| {
                bar.set_length(total as u64);
                bar.set_position(done as u64);
            })
            .context("checking the dataset")?;
            bar.finish_and_clear();
            println!("{}: {} tuples, {} good, {} bad", dir.display(), good.len() + bad.len(), good.len(), bad.len());
            for b in &bad {
                println!("  bad {}: {}", b.name, b.reason);
            }
            bad_total += bad.len();
        }
        if bad_total > 0 {
            return Err(PartialFailure(format!(
                "{bad_total} bad tuples (listed above); rerunning `hairtool synth` with the same inputs and --out \
                 makes them again (tuples of older layouts included)"
            ))
            .into());
        }
        Ok(())
    }
}
