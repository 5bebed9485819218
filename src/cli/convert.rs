//! `hairtool convert`: any readable strand format to any writable one.

use std::path::PathBuf;

use anyhow::Context;
use hairtool_strands::formats::{write_strands, NonFinitePolicy, PlyEncoding, PlyLayout, ReadOptions, WriteOptions};
use hairtool_strands::frames::{parse_matrix, read_matrix_json, FramePreset, FrameSpec};

/// Convert a strand file to another format (chosen by OUT's extension: .data .hair .bin .ply
/// .obj .npz .usda .abc), optionally moving it between dataset frames. `.abc` is an Alembic
/// groom for Unreal and Blender, in centimetres, y up (docs/formats.md).
///
/// The transform is `matrix · preset · scale`: `--scale` first, then the frame preset, then
/// the matrix.
#[derive(Debug, Clone, clap::Args)]
pub struct ConvertCommand {
    /// Input strand file.
    pub input: PathBuf,
    /// Output strand file; its extension picks the format.
    pub output: PathBuf,
    /// Uniform scale applied first (e.g. 0.001 for millimetres → metres).
    #[arg(long, default_value_t = 1.0)]
    pub scale: f32,
    /// Dataset frame preset to move into the USC frame: usc, difflocks, ct2hair, mm, cm.
    #[arg(long, default_value = "usc")]
    pub frame: FramePreset,
    /// A row-major 4×4 matrix applied last: 16 numbers separated by commas or spaces, or the
    /// path of a JSON file holding them (a flat list or a list of 4 rows).
    #[arg(long)]
    pub matrix: Option<String>,
    /// Write PLY as ascii instead of binary little endian.
    #[arg(long)]
    pub ascii: bool,
    /// PLY layout: hairutil (vertices + strand/nsegs) or lineset (Open3D: double vertices + edge list).
    #[arg(long, default_value = "hairutil", value_parser = ["hairutil", "lineset"])]
    pub ply_layout: String,
    /// Drop strands with NaN or infinite coordinates instead of failing.
    #[arg(long)]
    pub drop_non_finite: bool,
}

impl ConvertCommand {
    pub fn run(&self) -> anyhow::Result<()> {
        let opts = ReadOptions {
            non_finite: if self.drop_non_finite { NonFinitePolicy::Drop } else { NonFinitePolicy::Error },
        };
        let (mut hair, report) = super::read_strands_or_hint(&self.input, &opts)?;
        let matrix = match &self.matrix {
            None => None,
            Some(m) if std::path::Path::new(m).is_file() => Some(read_matrix_json(std::path::Path::new(m))?),
            Some(m) => Some(parse_matrix(m).context("parsing --matrix")?),
        };
        let frame = FrameSpec { preset: self.frame, scale: self.scale, matrix };
        frame.apply(&mut hair).context("applying the frame transform")?;
        let wopts = WriteOptions {
            format: None,
            ply_layout: if self.ply_layout == "lineset" { PlyLayout::LineSet } else { PlyLayout::Hairutil },
            ply_encoding: if self.ascii { PlyEncoding::Ascii } else { PlyEncoding::BinaryLittleEndian },
        };
        let written = write_strands(&self.output, &hair, &wopts)?;
        println!(
            "{} ({}) → {} ({}): {} strands, {} points{}",
            self.input.display(),
            report.format.describe(),
            self.output.display(),
            written.describe(),
            hair.num_strands(),
            hair.num_points(),
            if report.dropped_non_finite > 0 {
                format!(", {} non-finite strands dropped", report.dropped_non_finite)
            } else {
                String::new()
            }
        );
        Ok(())
    }
}
