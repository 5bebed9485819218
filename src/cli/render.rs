//! `hairtool render`: pictures of strands over the bust, and 2D orientation maps.

use std::path::PathBuf;

use anyhow::bail;
use hairtool_render::png::save_rgb_png;
use hairtool_render::{
    render_gallery, render_orientation_map, Camera, ColorMode, Gallery, Lens, RenderStyle, StrandMapAxes, View,
};
use hairtool_strands::formats::{read_strands, NonFinitePolicy, ReadOptions};

use hairtool_geometry::bust_file::load_bust;

/// Render strands over the shaded bust: front, side and back views side by side (configurable),
/// coloured by orientation, depth or a flat hair colour.
///
/// With `--camera`, renders that one view instead, and can also write the 2D orientation map
/// (HairStep strand-map encoding) and the hair silhouette seen by that camera.
#[derive(Debug, Clone, clap::Args)]
pub struct RenderCommand {
    /// Strand file to render.
    pub file: PathBuf,
    /// Bust mesh (OBJ/PLY/STL, welded and checked). Default: the procedural bust.
    #[arg(long, conflicts_with = "no_bust")]
    pub bust: Option<PathBuf>,
    /// Render the strands alone.
    #[arg(long)]
    pub no_bust: bool,
    /// Output PNG.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Views, comma separated: front, back, left, right, side, top, or AZIMUTH:ELEVATION degrees.
    #[arg(long, value_delimiter = ',', default_value = "front,side,back")]
    pub views: Vec<View>,
    /// Size of each view in pixels (square).
    #[arg(long, default_value_t = 512)]
    pub size: u32,
    /// Colouring: orientation (tangent as RGB), depth, or flat (brown, shaded).
    #[arg(long, default_value = "orientation", value_parser = ["orientation", "depth", "flat"])]
    pub color: String,
    /// Perspective views with this vertical field of view (degrees) instead of orthographic.
    #[arg(long)]
    pub perspective_fov_deg: Option<f32>,
    /// Strand width in pixels.
    #[arg(long, default_value_t = 1.0)]
    pub line_width_px: f32,
    /// A camera JSON (intrinsics or orthographic scale + 4×4 world→camera extrinsics): render
    /// this single view.
    #[arg(long)]
    pub camera: Option<PathBuf>,
    /// With --camera: also write the 2D orientation map as a HairStep strand map PNG.
    #[arg(long, requires = "camera")]
    pub strand_map: Option<PathBuf>,
    /// With --camera: also write the hair silhouette mask PNG.
    #[arg(long, requires = "camera")]
    pub mask: Option<PathBuf>,
}

impl RenderCommand {
    pub fn run(&self) -> anyhow::Result<()> {
        let (hair, _) = read_strands(&self.file, &ReadOptions { non_finite: NonFinitePolicy::Drop })?;
        let bust = if self.no_bust { None } else { Some(load_bust(self.bust.as_deref())?) };
        let style = RenderStyle {
            color_mode: match self.color.as_str() {
                "depth" => ColorMode::Depth,
                "flat" => ColorMode::Flat([110, 70, 40]),
                _ => ColorMode::Orientation,
            },
            line_width_px: self.line_width_px,
            ..RenderStyle::default()
        };
        if let Some(cam_path) = &self.camera {
            let camera = Camera::load(cam_path)?;
            let img = hairtool_render::render_view(Some(&hair), bust.as_ref(), &camera, &style)?;
            save_rgb_png(&self.output, &img)?;
            if self.strand_map.is_some() || self.mask.is_some() {
                let map = render_orientation_map(&hair, bust.as_ref(), &camera, self.line_width_px.max(1.0))?;
                if let Some(p) = &self.strand_map {
                    map.save_strand_map(p, StrandMapAxes::default())?;
                }
                if let Some(p) = &self.mask {
                    map.hair.save_png(p)?;
                }
            }
        } else {
            if self.views.is_empty() {
                bail!("--views needs at least one view");
            }
            let gallery = Gallery {
                views: self.views.clone(),
                tile_width: self.size,
                tile_height: self.size,
                lens: match self.perspective_fov_deg {
                    Some(fov_y_deg) => Lens::Perspective { fov_y_deg },
                    None => Lens::Orthographic,
                },
                ..Gallery::default()
            };
            let img = render_gallery(Some(&hair), bust.as_ref(), &gallery, &style)?;
            save_rgb_png(&self.output, &img)?;
        }
        println!("{}", self.output.display());
        Ok(())
    }
}
