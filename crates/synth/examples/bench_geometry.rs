//! Times the geometry stages of synthesis on the benchmark hairstyle and prints the counts.
//!
//! ```text
//! cargo run --release -p hairtool-synth --example bench_geometry -- \
//!     [STRANDS.data] [BUST.obj] [--compare] [--best-of N] [--dump DIR]
//! ```
//!
//! Defaults: `../shared/bench/wavy_10k.data` and `../shared/fixtures/usc/head_model.obj`
//! (relative to the workspace). `--compare` also times the plain, unsorted parallel signed
//! distance queries and checks they give the same values. `--best-of N` runs the timed
//! library calls N times and reports the fastest (the machine may be shared); CPU seconds are
//! the process's user + system time over the call. `--dump DIR` writes raw arrays
//! (little-endian, with `shapes.json`) for cross-checks with scipy / libigl.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use hairtool_geometry::boolean::{mesh_boolean, BooleanOp};
use hairtool_geometry::mesh_io::read_mesh;
use hairtool_geometry::morphology::VoxelGrid;
use hairtool_geometry::sdf::MeshSdf;
use hairtool_geometry::topology::TopologyReport;
use hairtool_geometry::weld::{weld, WeldTolerance};
use hairtool_synth::hair_mesh::{point_occupancy, solid_surface, solidify, MIN_PAD_VOXELS};
use hairtool_synth::queries::{query_points, signed_distances};
use hairtool_synth::SynthConfig;
use rayon::prelude::*;

fn peak_rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1).and_then(|v| v.parse::<f64>().ok()))
        })
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

fn secs(t: Instant) -> f64 {
    t.elapsed().as_secs_f64()
}

/// CPU seconds (user + system) of this process so far, from `/proc/self/stat` (10 ms steps).
fn cpu_secs() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<&str> = rest.split_whitespace().collect();
    let field = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok());
    match (field(11), field(12)) {
        (Some(u), Some(s)) => (u + s) / 100.0,
        _ => f64::NAN,
    }
}

/// Runs `f` `runs` times; its last result and the least wall and CPU seconds of one run (the
/// machine is shared: the minimum is the least disturbed run).
fn best_of<T>(runs: usize, mut f: impl FnMut() -> T) -> (T, f64, f64) {
    let (mut wall, mut cpu) = (f64::INFINITY, f64::INFINITY);
    let mut out = None;
    for _ in 0..runs.max(1) {
        let (t, c) = (Instant::now(), cpu_secs());
        out = Some(f());
        wall = wall.min(secs(t));
        cpu = cpu.min(cpu_secs() - c);
    }
    (out.expect("ran at least once"), wall, cpu)
}

fn grid_bytes(g: &VoxelGrid) -> Vec<u8> {
    let [nx, ny, nz] = g.dims();
    let mut out = Vec::with_capacity(g.len());
    // C order [x][y][z] like the peer's numpy array (z fastest).
    for i in 0..nx {
        for j in 0..ny {
            for k in 0..nz {
                out.push(g.get(i, j, k) as u8);
            }
        }
    }
    out
}

fn f32_bytes(v: impl IntoIterator<Item = f32>) -> Vec<u8> {
    v.into_iter().flat_map(f32::to_le_bytes).collect()
}

fn main() -> anyhow::Result<()> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../..");
    let mut args = std::env::args().skip(1);
    let mut positional = Vec::new();
    let (mut compare, mut dump, mut runs) = (false, None::<PathBuf>, 1usize);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--compare" => compare = true,
            "--best-of" => runs = args.next().context("--best-of needs a count")?.parse()?,
            "--dump" => dump = Some(args.next().context("--dump needs a folder")?.into()),
            _ => positional.push(PathBuf::from(a)),
        }
    }
    let strands = positional.first().cloned().unwrap_or_else(|| root.join("shared/bench/wavy_10k.data"));
    let bust_path = positional.get(1).cloned().unwrap_or_else(|| root.join("shared/fixtures/usc/head_model.obj"));
    let cfg = SynthConfig::default();
    println!("threads: {}", rayon::current_num_threads());

    let t = Instant::now();
    let (hair, _) = hairtool_strands::read_strands(&strands, &Default::default())
        .with_context(|| format!("reading {}", strands.display()))?;
    let dense = hairtool_synth::densify::densify(&hair, cfg.densify_step_mm / 1000.0);
    println!("load + densify      {:7.3} s   {} strands, {} dense points", secs(t), hair.num_strands(), dense.len());

    let t = Instant::now();
    let mut bust = read_mesh(&bust_path).with_context(|| format!("reading {}", bust_path.display()))?;
    weld(&mut bust, WeldTolerance::default());
    println!("bust load + weld    {:7.3} s   {} faces", secs(t), bust.faces.len());

    let t = Instant::now();
    let bust_sdf = MeshSdf::new(&bust)?;
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(cfg.seed);
    let bust_points = hairtool_geometry::sampling::sample_inside(&bust, &bust_sdf, cfg.bust_points, &mut rng);
    println!("bust sample_inside  {:7.3} s   {} points (once per run)", secs(t), bust_points.len());

    // Hair mesh, stage by stage, then in one call.
    let voxel = cfg.occupancy_voxel_mm / 1000.0;
    let t_all = Instant::now();
    let t = Instant::now();
    let occ = point_occupancy(&dense.positions, voxel, MIN_PAD_VOXELS.max(cfg.closing_voxels + 1))?;
    let t_occ = secs(t);
    let t = Instant::now();
    let closed = occ.close(cfg.closing_voxels);
    let t_close = secs(t);
    let t = Instant::now();
    let solid = closed.fill_holes();
    let t_fill = secs(t);
    let t = Instant::now();
    let m_hair = solid_surface(&solid)?;
    let t_mc = secs(t);
    let t_stages = secs(t_all);
    let t = Instant::now();
    let _ = TopologyReport::of(&m_hair);
    let t_topo = secs(t);
    println!(
        "hair mesh, stages   {t_stages:7.3} s   grid {:?}, occupied {} → closed {} → filled {}, M_hair {} faces",
        occ.dims(),
        occ.count(),
        closed.count(),
        solid.count(),
        m_hair.faces.len()
    );
    println!(
        "  occupancy {t_occ:.3} s, closing {t_close:.3} s, fill {t_fill:.3} s, marching cubes + check {t_mc:.3} s (of which one TopologyReport {t_topo:.3} s)"
    );
    let (again, w, c) =
        best_of(runs, || hairtool_synth::hair_mesh::hair_mesh(&dense.positions, voxel, cfg.closing_voxels));
    let again = again?;
    println!("  hair_mesh() in one call {w:.3} s (cpu {c:.2} s), same mesh: {}", again == m_hair);
    let t_hair = w;
    assert_eq!(solidify(&occ, cfg.closing_voxels), solid);

    let (surface, t_union, c_union) = best_of(runs, || mesh_boolean(&m_hair, &bust, BooleanOp::Union));
    let surface = surface?;
    let rep = TopologyReport::of(&surface);
    println!(
        "union               {t_union:7.3} s (cpu {c_union:.2} s)   M_surface {} faces, {} vertices, closed {}, manifold {}, outward {}",
        surface.faces.len(),
        surface.vertices.len(),
        rep.is_closed(),
        rep.is_manifold(),
        rep.is_oriented_outward()
    );

    let (sdf, t_bvh, c_bvh) = best_of(runs, || MeshSdf::new(&surface));
    let sdf = sdf?;
    let (points, t_q, c_q) = best_of(runs, || query_points(&surface, &dense.positions, &cfg, 1234));
    let (d, t_sdf, c_sdf) = best_of(runs, || signed_distances(&sdf, &points));
    println!("MeshSdf::new        {t_bvh:7.3} s (cpu {c_bvh:.2} s)");
    println!("query_points        {t_q:7.3} s (cpu {c_q:.2} s)   {} queries", points.len());
    println!(
        "signed_distances    {t_sdf:7.3} s (cpu {c_sdf:.2} s)   {} inside",
        d.iter().filter(|v| **v < 0.0).count()
    );
    // Labels of the same queries: the labeller's index, then nearest labelled points.
    let (labeller, t_lab_index, c_lab_index) =
        best_of(runs, || hairtool_synth::labels::Labeller::new(&dense, &bust_points));
    let (_, t_lab, c_lab) = best_of(runs, || labeller.label(&points));
    println!("Labeller::new       {t_lab_index:7.3} s (cpu {c_lab_index:.2} s)   {} labelled points", labeller.len());
    println!("Labeller::label     {t_lab:7.3} s (cpu {c_lab:.2} s)");
    if compare {
        let t = Instant::now();
        let plain: Vec<f32> = points.par_iter().map(|p| sdf.signed_distance(*p)).collect();
        println!("  plain par_iter signed_distance {:.3} s, identical: {}", secs(t), plain == d);
        let k = hairtool_synth::queries::QueryCounts::of(&cfg);
        let mut at = 0;
        for (name, n) in
            [("near fine", k.near_fine), ("near coarse", k.near_coarse), ("box", k.in_box), ("hair", k.hair)]
        {
            let t = Instant::now();
            let _ = signed_distances(&sdf, &points[at..at + n]);
            println!("  {name:12} {n:7} points {:.3} s", secs(t));
            at += n;
        }
    }
    let total = t_hair + t_union + t_bvh + t_q + t_sdf;
    println!("total (hair mesh + union + sdf build + queries + sdf) {total:.3} s; peak RSS {:.0} MB", peak_rss_mb());

    if let Some(dir) = dump {
        std::fs::create_dir_all(&dir)?;
        std::fs::write(dir.join("occ0.u8"), grid_bytes(&occ))?;
        std::fs::write(dir.join("solid.u8"), grid_bytes(&solid))?;
        std::fs::write(dir.join("points.f32"), f32_bytes(points.iter().flat_map(|p| p.to_array())))?;
        std::fs::write(dir.join("sdf.f32"), f32_bytes(d.iter().copied()))?;
        std::fs::write(dir.join("surface_v.f32"), f32_bytes(surface.vertices.iter().flat_map(|p| p.to_array())))?;
        let faces: Vec<u8> = surface.faces.iter().flatten().flat_map(|i| i.to_le_bytes()).collect();
        std::fs::write(dir.join("surface_f.u32"), faces)?;
        let shapes = serde_json::json!({ "grid": occ.dims(), "closing": cfg.closing_voxels });
        std::fs::write(dir.join("shapes.json"), shapes.to_string())?;
        println!("dumped to {}", dir.display());
    }
    Ok(())
}
