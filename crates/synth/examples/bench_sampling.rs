//! Times the sampling stages of `hairtool synth` on one hairstyle (a strand file given as the
//! argument, or in `HAIRTOOL_BENCH_STRANDS`; e.g. a 10 000-strand wavy hairstyle): salient
//! strands (k-means), the uniform hair cloud and query labelling, with the default config;
//! prints counts and peak RSS.
//!
//! ```text
//! cargo run --release -p hairtool-synth --example bench_sampling -- STRANDS [--oracle]
//! ```
//! `--oracle` also runs the kiddo-query version of the uniform cloud
//! (`uniform_hair_points_by_candidates` with a kiddo tree, the peer's algorithm) and kiddo nearest-neighbour queries for
//! the labels, and checks that both agree with ours.

use std::time::Instant;

use anyhow::Context;
use glam::Vec3;
use hairtool_synth::densify::densify;
use hairtool_synth::fibonacci::fibonacci_sphere;
use hairtool_synth::labels::{bins, Labeller};
use hairtool_synth::salient::{cluster_strands, salient_points};
use hairtool_synth::uniform::{uniform_hair_points, uniform_hair_points_by_candidates};
use hairtool_synth::SynthConfig;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// Peak resident set size (VmHWM) in MiB.
fn peak_rss_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines().find(|l| l.starts_with("VmHWM:")).and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kib| kib / 1024.0)
}

/// A standard normal (Box–Muller).
fn gaussian(rng: &mut ChaCha8Rng) -> f32 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random();
    ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
}

fn random_in(rng: &mut ChaCha8Rng, lo: Vec3, hi: Vec3) -> Vec3 {
    Vec3::new(rng.random_range(lo.x..hi.x), rng.random_range(lo.y..hi.y), rng.random_range(lo.z..hi.z))
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let oracle = args.iter().any(|a| a == "--oracle");
    let path = match args.iter().find(|a| !a.starts_with("--")) {
        Some(p) => p.clone(),
        None => std::env::var("HAIRTOOL_BENCH_STRANDS")
            .context("give the strand file to time as the argument or in HAIRTOOL_BENCH_STRANDS")?,
    };
    let path = path.as_str();
    let cfg = SynthConfig::default();
    println!("threads: {}", rayon::current_num_threads());

    let t = Instant::now();
    let (hair, _) = hairtool_strands::read_strands(std::path::Path::new(path), &Default::default())?;
    let t_load = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let dense = densify(&hair, cfg.densify_step_mm / 1000.0);
    let t_densify = t.elapsed().as_secs_f64();
    println!(
        "load {t_load:.3} s, densify {t_densify:.3} s: {} strands, {} dense points",
        hair.num_strands(),
        dense.len()
    );

    // Salient: k-means of the strands, then the salient cloud.
    let t = Instant::now();
    let clusters = cluster_strands(&hair, cfg.kmeans_points, cfg.clusters, cfg.kmeans_max_iter, cfg.seed);
    let t_kmeans = t.elapsed().as_secs_f64();
    let salient = salient_points(&hair, &clusters.ids, cfg.salient_points);
    let t_salient = t.elapsed().as_secs_f64();
    println!(
        "salient {t_salient:.3} s (k-means {t_kmeans:.3} s, {} iterations, objective {:.6} → {:.6}): {} salient strands, {} salient points",
        clusters.kmeans.iterations,
        clusters.kmeans.objective.first().copied().unwrap_or(f64::NAN),
        clusters.kmeans.objective.last().copied().unwrap_or(f64::NAN),
        clusters.ids.len(),
        salient.len()
    );

    // Uniform hair cloud.
    let (box_min, box_max) = (Vec3::from_array(cfg.box_min_m), Vec3::from_array(cfg.box_max_m));
    let (cell_m, keep_m) = (cfg.uniform_cell_mm / 1000.0, cfg.keep_dist_mm / 1000.0);
    let t = Instant::now();
    let uniform = uniform_hair_points(&dense, box_min, box_max, cell_m, keep_m);
    let t_uniform = t.elapsed().as_secs_f64();
    println!("uniform {t_uniform:.3} s: {} uniform hair points", uniform.len());
    println!("peak RSS after uniform: {:.0} MiB", peak_rss_mib());

    // Labels: 500 k random queries in the box against dense + 100 k random bust points, then
    // 500 k queries mixed like the pipeline's (40 % near the hair at σ 5 / 20 mm, 20 % in the
    // box, 40 % hair jitter at σ 2 mm).
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let bust: Vec<Vec3> = (0..cfg.bust_points)
        .map(|_| random_in(&mut rng, Vec3::new(-0.1, 1.35, -0.12), Vec3::new(0.1, 1.65, 0.1)))
        .collect();
    let box_queries: Vec<Vec3> = (0..cfg.queries).map(|_| random_in(&mut rng, box_min, box_max)).collect();
    let mixed: Vec<Vec3> = (0..cfg.queries)
        .map(|i| {
            let sigma = match i % 10 {
                0 | 1 => 0.005,
                2 | 3 => 0.020,
                4 | 5 => return random_in(&mut rng, box_min, box_max),
                _ => 0.002,
            };
            let p = dense.positions[rng.random_range(0..dense.len())];
            p + Vec3::new(gaussian(&mut rng), gaussian(&mut rng), gaussian(&mut rng)) * sigma
        })
        .collect();
    let anchors = fibonacci_sphere(cfg.direction_bins);
    let t = Instant::now();
    let labeller = Labeller::new(&dense, &bust);
    let t_build = t.elapsed().as_secs_f64();
    let mut t_labels = t_build;
    for (name, queries) in [("box-uniform", &box_queries), ("pipeline mix", &mixed)] {
        let t = Instant::now();
        let (orientation, class) = labeller.label(queries);
        let t_query = t.elapsed().as_secs_f64();
        let bin = bins(&orientation, &class, &anchors);
        let t_all = t.elapsed().as_secs_f64();
        let hair_queries = class.iter().filter(|&&c| c == 1).count();
        println!(
            "labels, {} {name} queries: {t_query:.3} s + bins {:.3} s: {hair_queries} hair, {} bins",
            queries.len(),
            t_all - t_query,
            bin.len()
        );
        if name == "box-uniform" {
            t_labels += t_all;
        }
    }
    println!(
        "labeller build over {} points: {t_build:.3} s; labels total (build + box-uniform + bins): {t_labels:.3} s",
        labeller.len()
    );
    println!("sampling total (salient + uniform + labels): {:.3} s", t_salient + t_uniform + t_labels);
    println!("peak RSS: {:.0} MiB", peak_rss_mib());

    if oracle {
        let t = Instant::now();
        let pts: Vec<[f32; 3]> = dense.positions.iter().map(|p| p.to_array()).collect();
        let kd = kiddo::ImmutableKdTree::<f32, 3>::new_from_slice(&pts)?;
        let nearest = |q: Vec3| {
            Some(kd.query(&q.to_array()).nearest_one::<kiddo::SquaredEuclidean<f32>>().execute().item as usize)
        };
        let slow = uniform_hair_points_by_candidates(&dense, box_min, box_max, cell_m, keep_m, &nearest);
        let t_slow = t.elapsed().as_secs_f64();
        let same_cells = slow.len() == uniform.len() && slow.iter().zip(&uniform).all(|(a, b)| a[..3] == b[..3]);
        let same_rows = slow.iter().zip(&uniform).filter(|(a, b)| a == b).count();
        println!(
            "oracle (candidates + kiddo queries) {t_slow:.3} s: {} points; same cells: {same_cells}; identical rows: {same_rows} (the rest: exact distance ties)",
            slow.len()
        );
        // kiddo over the same labelled points: its query time, and the exactness of ours.
        let points: Vec<[f32; 3]> = dense.positions.iter().chain(&bust).map(|p| p.to_array()).collect();
        let t = Instant::now();
        let tree = kiddo::ImmutableKdTree::<f32, 3>::new_from_slice(&points)?;
        let t_kd_build = t.elapsed().as_secs_f64();
        for (name, queries) in [("box-uniform", &box_queries), ("pipeline mix", &mixed)] {
            let q: Vec<[f32; 3]> = queries.iter().map(|p| p.to_array()).collect();
            let t = Instant::now();
            let nn: Vec<(u32, f32)> = q
                .par_iter()
                .map(|q| {
                    let r = tree.query(q).nearest_one::<kiddo::SquaredEuclidean<f32>>().execute();
                    (r.item, r.distance)
                })
                .collect();
            let t_kd = t.elapsed().as_secs_f64();
            let ours: Vec<Option<usize>> = queries.par_iter().map(|p| labeller.nearest(*p)).collect();
            let same = ours
                .iter()
                .zip(&nn)
                .zip(&q)
                .filter(|((o, (_, d)), q)| o.is_some_and(|o| hairtool_synth::labels::distance2(points[o], **q) == *d))
                .count();
            println!(
                "kiddo (build {t_kd_build:.3} s) {name}: {t_kd:.3} s; our nearest at kiddo's distance: {same} of {}",
                q.len()
            );
        }
        println!("peak RSS: {:.0} MiB", peak_rss_mib());
    }
    Ok(())
}
