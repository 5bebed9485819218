//! `hairtool resample`, `subsample`, `filter`: hairutil's dataset verbs, any readable strand
//! format in, any writable one out (by the output's extension).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use glam::Vec3;
use hairtool_strands::edit::{self, EditReport, Filter, Resample};
use hairtool_strands::{write_strands, Hairstyle, ReadOptions, WriteOptions};

fn read(path: &Path) -> anyhow::Result<Hairstyle> {
    Ok(super::read_strands_or_hint(path, &ReadOptions::default())?.0)
}

/// Writes `hair` to `out` and prints the report (JSON with `json`).
fn finish(verb: &str, out: &Path, hair: &Hairstyle, report: &EditReport, json: bool) -> anyhow::Result<()> {
    write_strands(out, hair, &WriteOptions::default())?;
    if json {
        println!("{}", serde_json::to_string_pretty(report)?);
    } else {
        println!(
            "{verb}: {} strands ({} points) → {} strands ({} points), {} dropped; written {}",
            report.strands_in,
            report.points_in,
            report.strands_out,
            report.points_out,
            report.strands_dropped,
            out.display()
        );
    }
    Ok(())
}

/// Resample every strand to N points (evenly by arc length, root and tip kept) or to a point
/// every S millimetres; strands with fewer than 2 points, no length or a non-finite point are
/// dropped and counted.
#[derive(Debug, Clone, clap::Args)]
pub struct ResampleCommand {
    pub input: PathBuf,
    pub output: PathBuf,
    /// Points per strand (e.g. 100, as the USC datasets).
    #[arg(long, conflicts_with = "spacing_mm", required_unless_present = "spacing_mm")]
    pub points: Option<usize>,
    /// A point every this many millimetres of arc length, and the tip.
    #[arg(long)]
    pub spacing_mm: Option<f32>,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

impl ResampleCommand {
    pub fn run(&self) -> anyhow::Result<()> {
        let hair = read(&self.input)?;
        let how = match (self.points, self.spacing_mm) {
            (Some(n), _) => Resample::Points(n),
            (None, Some(s)) => Resample::SpacingMm(s),
            (None, None) => bail!("give --points N or --spacing-mm S"),
        };
        let (out, report) = edit::resample(&hair, how).context("check --points (≥ 2) or --spacing-mm (> 0)")?;
        finish("resample", &self.output, &out, &report, self.json)
    }
}

/// Keep N strands chosen uniformly at random (seeded), in their original order.
#[derive(Debug, Clone, clap::Args)]
pub struct SubsampleCommand {
    pub input: PathBuf,
    pub output: PathBuf,
    /// Strands to keep (all when the file has no more).
    #[arg(long)]
    pub strands: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

impl SubsampleCommand {
    pub fn run(&self) -> anyhow::Result<()> {
        let hair = read(&self.input)?;
        let (out, report) = edit::subsample(&hair, self.strands, self.seed);
        finish("subsample", &self.output, &out, &report, self.json)
    }
}

/// Keep the strands within bounds of length, point count and position (all inclusive).
#[derive(Debug, Clone, clap::Args)]
pub struct FilterCommand {
    pub input: PathBuf,
    pub output: PathBuf,
    #[arg(long)]
    pub min_length_mm: Option<f64>,
    #[arg(long)]
    pub max_length_mm: Option<f64>,
    #[arg(long)]
    pub min_points: Option<usize>,
    #[arg(long)]
    pub max_points: Option<usize>,
    /// Keep strands with every point in this box, metres: `x0,y0,z0,x1,y1,z1`.
    #[arg(long, value_parser = parse_box, allow_hyphen_values = true)]
    pub inside: Option<Bounds>,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

/// An axis-aligned box (corners).
#[derive(Debug, Clone, Copy)]
pub struct Bounds(pub Vec3, pub Vec3);

fn parse_box(s: &str) -> Result<Bounds, String> {
    let v: Vec<f32> = s
        .split([',', ' '])
        .filter(|t| !t.is_empty())
        .map(|t| t.parse::<f32>().map_err(|e| format!("`{t}`: {e}")))
        .collect::<Result<_, _>>()?;
    if v.len() != 6 || v.iter().any(|c| !c.is_finite()) {
        return Err("six finite numbers: x0,y0,z0,x1,y1,z1".into());
    }
    let (a, b) = (Vec3::new(v[0], v[1], v[2]), Vec3::new(v[3], v[4], v[5]));
    Ok(Bounds(a.min(b), a.max(b)))
}

impl FilterCommand {
    pub fn run(&self) -> anyhow::Result<()> {
        let hair = read(&self.input)?;
        let f = Filter {
            min_length_mm: self.min_length_mm,
            max_length_mm: self.max_length_mm,
            min_points: self.min_points,
            max_points: self.max_points,
            inside: self.inside.map(|b| (b.0, b.1)),
        };
        let (out, report) = edit::filter(&hair, &f)?;
        finish("filter", &self.output, &out, &report, self.json)
    }
}

/// Clean strands against a bust: points inside it pushed out along the direction to its
/// surface to --margin-mm outside, roots inside it moved onto it, strands rooted farther than
/// --max-root-distance-mm from it dropped (or re-rooted with --off-scalp reroot), strands with
/// fewer than 2 points, a non-finite point or under --min-length-mm dropped.
#[derive(Debug, Clone, clap::Args)]
pub struct CleanCommand {
    pub input: PathBuf,
    pub output: PathBuf,
    /// The bust (OBJ/PLY/STL, closed; default: the procedural bust).
    #[arg(long)]
    pub bust: Option<PathBuf>,
    #[arg(long, default_value_t = 1.0)]
    pub margin_mm: f32,
    #[arg(long, default_value_t = 10.0)]
    pub max_root_distance_mm: f32,
    /// drop or reroot.
    #[arg(long, default_value = "drop")]
    pub off_scalp: hairtool_geometry::clean::OffScalp,
    #[arg(long, default_value_t = 1.0)]
    pub min_length_mm: f32,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

impl CleanCommand {
    pub fn run(&self) -> anyhow::Result<()> {
        use hairtool_geometry::clean::{clean_strands, CleanConfig};
        let hair = read(&self.input)?;
        let bust = hairtool_geometry::bust_file::load_bust(self.bust.as_deref())?;
        let sdf = hairtool_geometry::sdf::MeshSdf::new(&bust).context("indexing the bust")?;
        let cfg = CleanConfig {
            margin_mm: self.margin_mm,
            max_root_distance_mm: self.max_root_distance_mm,
            off_scalp: self.off_scalp,
            min_length_mm: self.min_length_mm,
        };
        let (out, r) = clean_strands(&hair, &sdf, &cfg);
        write_strands(&self.output, &out, &WriteOptions::default())?;
        if self.json {
            println!("{}", serde_json::to_string_pretty(&r)?);
        } else {
            println!(
                "clean: {} → {} strands ({} degenerate and {} off the scalp dropped, {} re-rooted); {} points moved out \
                 of the bust (deepest {:.1} mm); written {}",
                r.strands_in,
                r.strands_out,
                r.dropped_degenerate,
                r.dropped_off_scalp,
                r.rerooted,
                r.points_moved,
                r.max_depth_mm,
                self.output.display()
            );
        }
        Ok(())
    }
}
