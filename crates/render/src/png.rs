//! Image files: atomic PNG output and tolerant image input.
//!
//! Output is always PNG, written to a temporary file next to the target and renamed over it,
//! so a reader never sees a partial image. Input guesses the format from the file's content,
//! not its name: HairStep writes JPEG data into its `strand_map/*.png` files.

use std::path::Path;

use image::codecs::png::PngEncoder;
use image::{DynamicImage, ExtendedColorType, GrayImage, ImageEncoder, RgbImage};

use crate::error::RenderError;

/// Atomic output (temporary file + rename), shared with the strand writers.
pub use hairtool_strands::atomic::write_atomic;

fn save_raw(path: &Path, raw: &[u8], width: u32, height: u32, color: ExtendedColorType) -> Result<(), RenderError> {
    let mut bytes = Vec::new();
    PngEncoder::new(&mut bytes).write_image(raw, width, height, color).map_err(|source| RenderError::Image {
        action: "encoding PNG for",
        source,
        path: path.to_owned(),
    })?;
    write_atomic(path, &bytes).map_err(|source| RenderError::Io {
        action: "writing PNG to",
        source,
        path: path.to_owned(),
    })
}

/// Saves an RGB image as PNG, atomically.
pub fn save_rgb_png(path: &Path, image: &RgbImage) -> Result<(), RenderError> {
    save_raw(path, image.as_raw(), image.width(), image.height(), ExtendedColorType::Rgb8)
}

/// Saves a greyscale image as PNG, atomically.
pub fn save_gray_png(path: &Path, image: &GrayImage) -> Result<(), RenderError> {
    save_raw(path, image.as_raw(), image.width(), image.height(), ExtendedColorType::L8)
}

/// Reads an image of any supported format (PNG, JPEG), detected from its content.
pub fn read_image(path: &Path) -> Result<DynamicImage, RenderError> {
    let bytes = std::fs::read(path).map_err(|source| RenderError::Io {
        action: "reading image",
        source,
        path: path.to_owned(),
    })?;
    image::load_from_memory(&bytes).map_err(|source| RenderError::Image {
        action: "decoding image",
        source,
        path: path.to_owned(),
    })
}

/// Images side by side, top-aligned on a white background (previews, interpolations).
pub fn side_by_side(images: &[RgbImage]) -> RgbImage {
    let w = images.iter().map(|i| i.width()).sum::<u32>().max(1);
    let h = images.iter().map(|i| i.height()).max().unwrap_or(1).max(1);
    let mut out = RgbImage::from_pixel(w, h, image::Rgb([255, 255, 255]));
    let mut x = 0i64;
    for i in images {
        image::imageops::replace(&mut out, i, x, 0);
        x += i.width() as i64;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_round_trip_and_no_temp_left() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sub/out.png");
        let img = RgbImage::from_fn(7, 5, |x, y| image::Rgb([x as u8 * 30, y as u8 * 40, 7]));
        save_rgb_png(&path, &img).unwrap();
        let back = read_image(&path).unwrap().to_rgb8();
        assert_eq!(back, img);
        let names: Vec<_> =
            std::fs::read_dir(path.parent().unwrap()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names.len(), 1, "{names:?}");
    }

    #[test]
    fn write_errors_name_the_path_last() {
        let dir = tempfile::tempdir().unwrap();
        let blocker = dir.path().join("file");
        std::fs::write(&blocker, b"x").unwrap();
        let path = blocker.join("out.png"); // parent is a file
        let err = save_gray_png(&path, &GrayImage::new(2, 2)).unwrap_err().to_string();
        assert!(err.ends_with(&format!("{path:?}")), "{err}");
    }
}
