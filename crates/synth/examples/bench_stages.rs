//! Times single synthesis stages on one hairstyle, each the least wall time of several runs
//! (the host is shared: the least is the least disturbed), so a change to one stage can be
//! measured apart from the whole tuple's noise. Run with `RAYON_NUM_THREADS=1` for the CPU
//! work of a stage.
//!
//! ```text
//! RAYON_NUM_THREADS=1 cargo run --release -p hairtool-synth --example bench_stages -- \
//!     STRANDS [--stages densify,occupancy,mesh,labels,queries,uniform,stored,salient,tags,sdf] [--runs N] [--bust BUST.obj]
//! ```
//!
//! `STRANDS` is read in its own frame (give a USC-frame file: `scripts/bench-synth.sh` makes
//! `difflocks_100k_usc.data`). The label index is built over the dense points alone (no bust
//! samples); `queries` labels the pipeline's queries with it, the box-uniform, jittered-hair
//! and near-surface ones (around the hair mesh, not the union) timed apart; `uniform` makes every hair row and
//! `stored` only the rows a tuple stores (the pipeline's work), each printing the count and a
//! hash of the rows' bits, so two builds can be checked for the same rows.

use std::time::Instant;

use anyhow::Context;
use hairtool_dataset::layout::uniform_picks;
use hairtool_synth::densify::densify;
use hairtool_synth::hair_mesh::{point_occupancy, MIN_PAD_VOXELS};
use hairtool_synth::labels::Labeller;
use hairtool_synth::uniform::HairCells;
use hairtool_synth::SynthConfig;

/// The least wall seconds of `runs` calls of `f`, and its last result.
fn least<T>(runs: usize, f: impl Fn() -> T) -> (T, f64) {
    let mut best = f64::INFINITY;
    let mut out = None;
    for _ in 0..runs.max(1) {
        drop(out.take());
        let t = Instant::now();
        out = Some(f());
        best = best.min(t.elapsed().as_secs_f64());
    }
    (out.expect("at least one run"), best)
}

/// The project's FNV-1a over the little-endian bytes of every row.
fn fnv(rows: &[[f32; 7]]) -> u64 {
    hairtool_dataset::manifest::fnv1a(&rows.iter().flatten().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>())
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let value = |flag: &str| args.iter().position(|a| a == flag).and_then(|i| args.get(i + 1)).cloned();
    let path = args.first().filter(|a| !a.starts_with("--")).context("give the strand file to time")?;
    let stages =
        value("--stages").unwrap_or_else(|| "densify,occupancy,mesh,labels,queries,uniform,stored,salient,tags".into());
    let runs: usize = value("--runs").map_or(Ok(3), |v| v.parse()).context("--runs takes a count")?;
    let cfg = SynthConfig::default();
    println!("threads: {}, least of {runs} runs", rayon::current_num_threads());
    let (hair, _) = hairtool_strands::read_strands(std::path::Path::new(path), &Default::default())?;
    let step_m = cfg.densify_step_mm / 1000.0;
    let (dense, s) = least(runs, || densify(&hair, step_m));
    println!("{} strands, {} dense points", hair.num_strands(), dense.len());
    if stages.contains("densify") {
        println!("densify (the style tags measured in its counting pass): {s:.3} s");
    }
    if stages.contains("occupancy") {
        let (_, s) = least(runs, || point_occupancy(&dense.positions, cfg.occupancy_voxel_mm / 1000.0, MIN_PAD_VOXELS));
        println!("occupancy grid: {s:.3} s");
    }
    if stages.contains("mesh") {
        let (voxel, closing) = (cfg.occupancy_voxel_mm / 1000.0, cfg.closing_voxels);
        let (m, s) = least(runs, || hairtool_synth::hair_mesh::hair_mesh(&dense.positions, voxel, closing));
        println!("hair mesh (occupancy, closing, holes, marching cubes): {s:.3} s ({} faces)", m?.faces.len());
    }
    if stages.contains("labels") {
        let (_, s) = least(runs, || Labeller::new(&dense, &[]));
        println!("label index: {s:.3} s");
    }
    if stages.contains("queries") {
        let labeller = Labeller::new(&dense, &[]);
        let away = hairtool_synth::queries::away_points(&dense.positions, &cfg, cfg.seed);
        let (in_box, jittered) = away.split_at(away.len() - away.len() * 2 / 3);
        let surface = hairtool_synth::hair_mesh::hair_mesh(
            &dense.positions,
            cfg.occupancy_voxel_mm / 1000.0,
            cfg.closing_voxels,
        )?;
        let near = hairtool_synth::queries::near_surface_points(&surface, &cfg, cfg.seed);
        for (name, q) in [("box-uniform", in_box), ("jittered hair", jittered), ("near-surface", &near[..])] {
            let (_, s) = least(runs, || labeller.label(q));
            println!("labels of {} {name} queries: {s:.3} s", q.len());
        }
    }
    if stages.contains("uniform") {
        let (lo, hi) = (glam::Vec3::from(cfg.box_min_m), glam::Vec3::from(cfg.box_max_m));
        let (cell, keep) = (cfg.uniform_cell_mm / 1000.0, cfg.keep_dist_mm / 1000.0);
        let (rows, s) = least(runs, || HairCells::new(&dense, lo, hi, cell, keep).rows(0));
        println!("uniform hair rows: {s:.3} s ({} rows, hash {:016x})", rows.len(), fnv(&rows));
    }
    if stages.contains("stored") {
        // What the pipeline makes: the rows a tuple stores (the layout's picks of the hair rows
        // and the bust samples), as `synthesize` does.
        let (lo, hi) = (glam::Vec3::from(cfg.box_min_m), glam::Vec3::from(cfg.box_max_m));
        let (cell, keep) = (cfg.uniform_cell_mm / 1000.0, cfg.keep_dist_mm / 1000.0);
        // The bust rows are only counted here: the picks need their number, not where they are.
        let bust = &vec![glam::Vec3::ZERO; cfg.bust_points];
        let (rows, s) = least(runs, || {
            let cells = HairCells::new(&dense, lo, hi, cell, keep);
            let picks = uniform_picks(cells.len() + bust.len(), cells.len(), cfg.uniform_max_rows, cfg.seed);
            cells.picked_rows(bust, &picks)
        });
        println!("stored uniform rows: {s:.3} s ({} rows, hash {:016x})", rows.len(), fnv(&rows));
    }
    if stages.contains("salient") {
        let (ids, s) = least(runs, || {
            hairtool_synth::salient::salient_strands(
                &hair,
                cfg.kmeans_points,
                cfg.clusters,
                cfg.kmeans_max_iter,
                cfg.seed,
            )
        });
        println!("salient strands (resampling, k-means): {s:.3} s ({} strands)", ids.len());
    }
    if stages.contains("sdf") {
        // The pipeline's surface (the hair mesh's union with the bust of `--bust`) and the
        // signed distances of its queries, each kind timed apart.
        let bust_path = value("--bust").context("the sdf stage needs --bust BUST.obj")?;
        let shared = hairtool_synth::pipeline::Shared::new(
            hairtool_geometry::mesh_io::read_mesh(std::path::Path::new(&bust_path))?,
            &cfg,
        )?;
        let hair_surface = hairtool_synth::hair_mesh::hair_surface(
            &dense.positions,
            cfg.occupancy_voxel_mm / 1000.0,
            cfg.closing_voxels,
        )?;
        let (surface, _) = hairtool_synth::union::hair_bust_union(&hair_surface, &shared.bust, &shared.bust_sdf)?;
        let (sdf, s) = least(runs, || hairtool_geometry::sdf::MeshSdf::new(&surface));
        let sdf = sdf?;
        println!("sdf index: {s:.3} s ({} faces)", surface.faces.len());
        let away = hairtool_synth::queries::away_points(&dense.positions, &cfg, cfg.seed);
        let (in_box, jittered) = away.split_at(away.len() - away.len() * 2 / 3);
        let near = hairtool_synth::queries::near_surface_points(&surface, &cfg, cfg.seed);
        for (name, q) in [("box-uniform", in_box), ("jittered hair", jittered), ("near-surface", &near[..])] {
            let (_, s) = least(runs, || hairtool_synth::queries::signed_distances(&sdf, q));
            println!("signed distances of {} {name} queries: {s:.3} s", q.len());
        }
    }
    if stages.contains("tags") {
        let (_, s) = least(runs, || hairtool_strands::tags::style_tags(&hair));
        println!("style tags on their own (`style_tags`): {s:.3} s");
    }
    Ok(())
}
