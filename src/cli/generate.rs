//! `hairtool generate`: a procedural hairstyle on the procedural bust or a user's bust.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use glam::Vec3;
use hairtool_geometry::bust::{bust_sdf, is_scalp, sample_roots, Roots};
use hairtool_geometry::grid::GridSpec;
use hairtool_geometry::mesh_io::read_mesh;
use hairtool_geometry::sdf::MeshSdf;
use hairtool_geometry::Mesh;
use hairtool_procedural::{generate, AnalyticCollider, Collider, GenerateParams, GridCollider, Style};
use hairtool_strands::formats::{write_strands, WriteOptions};
use hairtool_strands::frames::{apply_transform, FramePreset};
use hairtool_strands::Hairstyle;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};

use hairtool_geometry::bust_file::load_bust;

/// Grow a procedural hairstyle: strands start on the scalp, follow gravity and the head shape,
/// and stay outside the bust.
#[derive(Debug, Clone, clap::Args)]
pub struct GenerateCommand {
    /// straight, wavy, curly, ponytail, twin-ponytails or short.
    #[arg(long, value_parser = parse_style)]
    pub style: Style,
    /// Number of strands.
    #[arg(long, default_value_t = 10_000)]
    pub strands: usize,
    /// Random seed: the same seed gives the same hairstyle.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Points per strand.
    #[arg(long, default_value_t = 100)]
    pub points_per_strand: usize,
    /// Multiplies every strand length.
    #[arg(long, default_value_t = 1.0)]
    pub length_scale: f32,
    /// Bust mesh in the USC frame (OBJ/PLY/STL; welded and checked). Default: the procedural bust.
    #[arg(long)]
    pub bust: Option<PathBuf>,
    /// Root positions (an OBJ/PLY of vertices, e.g. HairStep's roots10k.obj). Default: sampled
    /// on the scalp region of the bust.
    #[arg(long)]
    pub roots: Option<PathBuf>,
    /// Write the hairstyle in this dataset's frame (usc, difflocks, ct2hair, mm, cm): the
    /// inverse of the preset that `convert --frame` and `synth`'s `frame` apply, so reading it
    /// back with that preset gives the grown hairstyle (e.g. `--frame difflocks -o h.npz`).
    #[arg(long, default_value = "usc")]
    pub frame: FramePreset,
    /// Output strand file (format from the extension).
    #[arg(short, long)]
    pub output: PathBuf,
}

pub fn parse_style(s: &str) -> Result<Style, String> {
    Style::from_name(s).ok_or_else(|| {
        let names: Vec<&str> = Style::ALL.iter().map(|s| s.name()).collect();
        format!("unknown style {s:?}; one of {}", names.join(", "))
    })
}

impl GenerateCommand {
    pub fn run(&self) -> anyhow::Result<()> {
        let bust = load_bust(self.bust.as_deref())?;
        let collider = collider_for(self.bust.is_some(), &bust)?;
        let roots = match &self.roots {
            Some(path) => roots_from_file(path, self.strands, self.seed, collider.as_ref())?,
            None => sample_roots(&bust, self.strands, self.seed, is_scalp),
        };
        if roots.positions.is_empty() {
            bail!("no scalp found on the bust to grow roots from; pass --roots");
        }
        let params = GenerateParams {
            style: self.style,
            points_per_strand: self.points_per_strand,
            seed: self.seed,
            length_scale: self.length_scale,
        };
        let mut hair = generate(&params, &roots, collider.as_ref());
        if self.frame != FramePreset::Usc {
            apply_transform(&mut hair, &self.frame.dataset_from_usc());
        }
        write(&self.output, &hair)?;
        println!(
            "{}: {} {} strands, {} points",
            self.output.display(),
            self.style,
            hair.num_strands(),
            hair.num_points()
        );
        Ok(())
    }
}

/// The collider of a bust: the analytic SDF for the procedural bust, a narrow-band SDF grid
/// (2 mm) for a mesh.
pub fn collider_for(user_mesh: bool, bust: &Mesh) -> anyhow::Result<Box<dyn Collider>> {
    if !user_mesh {
        return Ok(Box::new(AnalyticCollider(bust_sdf)));
    }
    let sdf = MeshSdf::new(bust).context("indexing the bust for distance queries")?;
    let (lo, hi) = bust.bounds().context("the bust has no vertices")?;
    let spec = GridSpec::covering(lo - Vec3::splat(0.04), hi + Vec3::splat(0.04), 0.002, 1);
    Ok(Box::new(GridCollider(sdf.to_grid_narrow_band(spec, 0.02))))
}

/// Roots from a point file: `n` of them (a seeded subset, or all plus jittered copies when the
/// file has fewer), normals from the collider.
fn roots_from_file(path: &Path, n: usize, seed: u64, collider: &dyn Collider) -> anyhow::Result<Roots> {
    let points = read_mesh(path).with_context(|| format!("reading roots from {}", path.display()))?.vertices;
    if points.is_empty() {
        bail!("no root positions (v lines / vertices), in {}", path.display());
    }
    if let Some(i) = points.iter().position(|p| !p.is_finite()) {
        bail!("root {i} is not finite, in {}", path.display());
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x5EED);
    let mut order: Vec<usize> = (0..points.len()).collect();
    order.shuffle(&mut rng);
    let mut roots = Roots::default();
    for k in 0..n {
        let mut p = points[order[k % order.len()]];
        if k >= order.len() {
            // Extra roots: a jittered copy, moved back onto the surface.
            p += Vec3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0))
                * 0.003;
            p -= collider.normal(p) * collider.distance(p);
        }
        roots.positions.push(p);
        roots.normals.push(collider.normal(p));
    }
    Ok(roots)
}

fn write(path: &Path, hair: &Hairstyle) -> anyhow::Result<()> {
    write_strands(path, hair, &WriteOptions::default())
        .with_context(|| format!("writing strands to {}", path.display()))?;
    Ok(())
}
