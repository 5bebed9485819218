//! `hairtool generate`: a procedural hairstyle on the procedural bust or a user's bust.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use hairtool_geometry::bust::{is_scalp, sample_roots, Roots};
use hairtool_geometry::mesh_io::read_mesh;
use hairtool_procedural::{collider_for, generate, roots_from_points, Collider, GenerateParams, Style};
use hairtool_strands::formats::{write_strands, WriteOptions};
use hairtool_strands::frames::{apply_transform, FramePreset};
use hairtool_strands::Hairstyle;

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
        let collider = collider_for(&bust, self.bust.is_none())?;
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

/// Roots from a point file (its vertices), `n` of them; see [`roots_from_points`].
fn roots_from_file(path: &Path, n: usize, seed: u64, collider: &dyn Collider) -> anyhow::Result<Roots> {
    let points = read_mesh(path).context("reading the roots")?.vertices;
    roots_from_points(&points, n, seed, collider).map_err(|e| anyhow::anyhow!("{e}, in {}", path.display()))
}

fn write(path: &Path, hair: &Hairstyle) -> anyhow::Result<()> {
    write_strands(path, hair, &WriteOptions::default())?;
    Ok(())
}
