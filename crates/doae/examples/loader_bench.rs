//! The training loader alone, for `scripts/bench-data.sh`: draws the batches of a training
//! configuration from a dataset's train split as fast as the loader makes them (no step) and
//! prints one JSON line: samples per second, bytes read per sample (the process's own I/O
//! counters: `rchar`, what it asked for, and `read_bytes`, what came from the disk).
//!
//!   loader_bench DATA CONFIG [--layout windows|whole] [--iterations N] [--threads T] [--cold]
//!
//! `windows` is the loader `hairtool train` uses (window reads by a pool of reader threads);
//! `whole` reads every drawn hairstyle's whole training arrays first (`read_tuple` with
//! clouds and queries), as the loader of the first tuple layout did. `--cold` evicts every
//! tuple of the dataset from the page cache first (`posix_fadvise(DONTNEED)`). For `windows`,
//! `samples_per_s` counts from the start, the headers' check included (what a short run
//! sees), and `draws_per_s` from the first draw: the tuples are evicted again once the
//! headers are read, so it is the steady state of a long run over a dataset larger than the
//! page cache.

use std::path::{Path, PathBuf};
use std::time::Instant;

use hairtool_dataset::{read_tuple, Manifest, Parts, Split, TupleRows};
use hairtool_doae::sampling::{draw, stream_rng};
use hairtool_doae::train::{batch_indices, Prefetch, Skips};
use hairtool_doae::{Hdf5Source, TrainConfig, TupleSource};

fn io_counters() -> (u64, u64) {
    let text = std::fs::read_to_string("/proc/self/io").unwrap_or_default();
    let field = |name: &str| {
        text.lines().find_map(|l| l.strip_prefix(name).map(|v| v.trim().parse::<u64>().unwrap_or(0))).unwrap_or(0)
    };
    (field("rchar:"), field("read_bytes:"))
}

#[cfg(target_os = "linux")]
fn evict(path: &Path) {
    use std::os::fd::AsRawFd;
    if let Ok(f) = std::fs::File::open(path) {
        // SAFETY: a valid descriptor; advice only.
        unsafe { libc::posix_fadvise(f.as_raw_fd(), 0, 0, libc::POSIX_FADV_DONTNEED) };
    }
}

#[cfg(not(target_os = "linux"))]
fn evict(_path: &Path) {}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let usage = "loader_bench DATA CONFIG [--layout windows|whole] [--iterations N] [--threads T] [--cold]";
    let (data, config_path) = match (args.get(1), args.get(2)) {
        (Some(d), Some(c)) => (PathBuf::from(d), PathBuf::from(c)),
        _ => return Err(usage.into()),
    };
    let flag = |name: &str| args.iter().position(|a| a == name).and_then(|k| args.get(k + 1)).cloned();
    let layout = flag("--layout").unwrap_or_else(|| "windows".into());
    let iterations: usize = flag("--iterations").map_or(Ok(50), |v| v.parse())?;
    let mut config = TrainConfig::load(&config_path)?;
    if let Some(t) = flag("--threads") {
        config.loader_threads = t.parse()?;
    }
    let manifest = Manifest::load(&data.join("manifest.json"))?;
    if args.iter().any(|a| a == "--cold") {
        for e in &manifest.entries {
            evict(&data.join(&e.file));
        }
    }
    let (io0, disk0) = io_counters();
    let started = Instant::now();
    let samples = iterations * config.batch_size;
    match layout.as_str() {
        "windows" => {
            let (source, bad) = Hdf5Source::open(&data, Split::Train, &|_, _| {})?;
            if !bad.is_empty() {
                return Err(format!("{} bad tuples", bad.len()).into());
            }
            let (header_io, _) = io_counters();
            let header_seconds = started.elapsed().as_secs_f64();
            if args.iter().any(|a| a == "--cold") {
                for e in &manifest.entries {
                    evict(&data.join(&e.file));
                }
            }
            let (_, disk_draws) = io_counters();
            let draws_started = Instant::now();
            let prefetch = Prefetch::new(0, iterations, config.prefetch_batches);
            let skips = Skips::default();
            std::thread::scope(|scope| -> Result<(), Box<dyn std::error::Error>> {
                for _ in 0..config.loader_threads {
                    scope.spawn(|| prefetch.read(&source, &config, &skips));
                }
                let result = (0..iterations).try_for_each(|i| prefetch.take(i).map(|_| ()));
                prefetch.stop();
                Ok(result?)
            })?;
            let (seconds, draw_seconds) = (started.elapsed().as_secs_f64(), draws_started.elapsed().as_secs_f64());
            let (io1, disk1) = io_counters();
            print_line(&layout, samples, seconds, io1 - header_io, disk1 - disk_draws, io1 - io0, source.len());
            println!(
                "{{\"headers_s\": {header_seconds:.3}, \"draw_seconds\": {draw_seconds:.3}, \"draws_per_s\": {:.1}}}",
                samples as f64 / draw_seconds
            );
        }
        "whole" => {
            let files: Vec<PathBuf> = manifest.split(Split::Train).map(|e| data.join(&e.file)).collect::<Vec<_>>();
            let model = config.model()?.clone();
            let next = std::sync::atomic::AtomicUsize::new(0);
            std::thread::scope(|scope| {
                for _ in 0..config.loader_threads {
                    scope.spawn(|| loop {
                        let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        if k >= samples {
                            break;
                        }
                        let (it, b) = (k / config.batch_size, k % config.batch_size);
                        let i = batch_indices(config.seed, it, config.batch_size, files.len())[b];
                        let Ok(mut t) = read_tuple(&files[i], Parts::TRAINING) else { continue };
                        if !t.queries.is_arranged() {
                            let _ = t.queries.arrange(64, 0);
                        }
                        if let Ok(mut rows) = TupleRows::new(&t) {
                            let _ = draw(
                                &mut rows,
                                &config.sampling,
                                model.tokens,
                                &mut stream_rng(0, it as u64, b as u64),
                            );
                        }
                    });
                }
            });
            let seconds = started.elapsed().as_secs_f64();
            let (io1, disk1) = io_counters();
            print_line(&layout, samples, seconds, io1 - io0, disk1 - disk0, io1 - io0, files.len());
        }
        other => return Err(format!("unknown --layout {other}: windows or whole").into()),
    }
    Ok(())
}

fn print_line(layout: &str, samples: usize, seconds: f64, draw_io: u64, disk: u64, all_io: u64, tuples: usize) {
    let s = samples as f64;
    println!(
        "{{\"layout\": \"{layout}\", \"tuples\": {tuples}, \"samples\": {samples}, \"seconds\": {seconds:.3}, \
         \"samples_per_s\": {:.1}, \"mb_read_per_sample\": {:.3}, \"mb_from_disk_per_sample\": {:.3}, \
         \"mb_read_in_all\": {:.1}}}",
        s / seconds,
        draw_io as f64 / s / 1e6,
        disk as f64 / s / 1e6,
        all_io as f64 / 1e6
    );
}
