//! `hairtool info`: what is in a strand file.

use std::path::PathBuf;

use hairtool_strands::formats::{NonFinitePolicy, ReadOptions};
use hairtool_strands::stats::HairStats;
use hairtool_strands::tags::style_tags;

/// Print the strands, points, points per strand, lengths, bounding box, unit guess and style
/// tags of a strand file, and which format was detected.
#[derive(Debug, Clone, clap::Args)]
pub struct InfoCommand {
    /// A strand file: .data .hair .bin .ply .obj .npz
    pub file: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
    /// Drop strands with NaN or infinite coordinates instead of failing.
    #[arg(long)]
    pub drop_non_finite: bool,
}

impl InfoCommand {
    pub fn run(&self) -> anyhow::Result<()> {
        let opts = ReadOptions {
            non_finite: if self.drop_non_finite { NonFinitePolicy::Drop } else { NonFinitePolicy::Error },
        };
        let (hair, report) = super::read_strands_or_hint(&self.file, &opts)?;
        let stats = HairStats::compute(&hair);
        // Style thresholds are in metres: tag a copy scaled by the guessed unit.
        let metres_per_unit = stats.unit_guess.metres_per_unit().unwrap_or(1.0);
        let tags = if metres_per_unit == 1.0 {
            style_tags(&hair)
        } else {
            let mut scaled = hair.clone();
            scaled.map_points(|p| p * metres_per_unit);
            style_tags(&scaled)
        };
        if self.json {
            let mut v = serde_json::to_value(&stats)?;
            if let Some(obj) = v.as_object_mut() {
                obj.insert("file".into(), serde_json::json!(self.file));
                obj.insert("format".into(), serde_json::to_value(report.format)?);
                obj.insert("format_name".into(), serde_json::json!(report.format.describe()));
                obj.insert("dropped_non_finite".into(), serde_json::json!(report.dropped_non_finite));
                obj.insert("tags".into(), serde_json::to_value(tags)?);
            }
            println!("{}", serde_json::to_string_pretty(&v)?);
        } else {
            println!("file:    {}", self.file.display());
            println!("format:  {}", report.format.describe());
            if report.dropped_non_finite > 0 {
                println!("dropped: {} strands with non-finite coordinates", report.dropped_non_finite);
            }
            println!("{stats}");
            match tags {
                Some(t) => println!(
                    "style: {:?} ({:.1} rad/m), {:?} (median length {:.3} m){}",
                    t.curl,
                    t.curliness_rad_per_m,
                    t.length,
                    t.median_length_m,
                    if metres_per_unit == 1.0 {
                        String::new()
                    } else {
                        format!(", tagged as {}", stats.unit_guess.name())
                    }
                ),
                None => println!("style: none (no strand has two points)"),
            }
        }
        Ok(())
    }
}
