//! Binary image masks (hair silhouettes, body masks) and their intersection over union.

use std::path::Path;

use image::GrayImage;

use crate::error::RenderError;

/// A binary mask, row-major (index `y · width + x`, row 0 at the top).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Mask {
    pub width: u32,
    pub height: u32,
    pub pixels: Vec<bool>,
}

impl Mask {
    /// An all-false mask.
    pub fn new(width: u32, height: u32) -> Self {
        Self { width, height, pixels: vec![false; width as usize * height as usize] }
    }

    /// A mask with `f(x, y)` at every pixel.
    pub fn from_fn(width: u32, height: u32, mut f: impl FnMut(u32, u32) -> bool) -> Self {
        let mut pixels = Vec::with_capacity(width as usize * height as usize);
        for y in 0..height {
            for x in 0..width {
                pixels.push(f(x, y));
            }
        }
        Self { width, height, pixels }
    }

    /// The value at pixel `(x, y)`; false outside the mask.
    pub fn get(&self, x: u32, y: u32) -> bool {
        x < self.width && y < self.height && self.pixels[y as usize * self.width as usize + x as usize]
    }

    /// Number of set pixels.
    pub fn count(&self) -> usize {
        self.pixels.iter().filter(|&&p| p).count()
    }

    /// Pixel-wise AND (sizes must agree).
    pub fn and(&self, other: &Mask) -> Result<Mask, RenderError> {
        check_same_size(self, other, "second mask")?;
        Ok(Mask {
            width: self.width,
            height: self.height,
            pixels: self.pixels.iter().zip(&other.pixels).map(|(a, b)| *a && *b).collect(),
        })
    }

    /// The mask as a greyscale image: 255 set, 0 unset.
    pub fn to_image(&self) -> GrayImage {
        GrayImage::from_fn(self.width, self.height, |x, y| image::Luma([if self.get(x, y) { 255 } else { 0 }]))
    }

    /// A mask from a greyscale image: set where the value is at least 128.
    pub fn from_image(image: &GrayImage) -> Self {
        Self::from_fn(image.width(), image.height(), |x, y| image.get_pixel(x, y).0[0] >= 128)
    }

    /// Saves as a greyscale PNG (255 / 0), atomically.
    pub fn save_png(&self, path: &Path) -> Result<(), RenderError> {
        crate::png::save_gray_png(path, &self.to_image())
    }

    /// Reads a mask image (PNG or JPEG, detected from the content). A pixel is set where its
    /// luminance is at least 128; for images with transparency, where it is also at least
    /// half opaque.
    pub fn load(path: &Path) -> Result<Self, RenderError> {
        let image = crate::png::read_image(path)?;
        let rgba = image.to_luma_alpha8();
        Ok(Self::from_fn(rgba.width(), rgba.height(), |x, y| {
            let [l, a] = rgba.get_pixel(x, y).0;
            l >= 128 && a >= 128
        }))
    }
}

pub(crate) fn check_same_size(a: &Mask, b: &Mask, what: &str) -> Result<(), RenderError> {
    if (a.width, a.height) != (b.width, b.height) {
        return Err(RenderError::SizeMismatch {
            what: what.into(),
            expected: (a.width, a.height),
            found: (b.width, b.height),
        });
    }
    Ok(())
}

/// Intersection over union of two masks of the same size: |a ∧ b| / |a ∨ b|, in [0, 1].
/// Two empty masks are identical and give 1.
pub fn iou(a: &Mask, b: &Mask) -> Result<f64, RenderError> {
    check_same_size(a, b, "second mask")?;
    let (mut inter, mut union) = (0usize, 0usize);
    for (&p, &q) in a.pixels.iter().zip(&b.pixels) {
        inter += (p && q) as usize;
        union += (p || q) as usize;
    }
    Ok(if union == 0 { 1.0 } else { inter as f64 / union as f64 })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iou_of_identical_disjoint_and_half_overlapping_masks() {
        let a = Mask::from_fn(10, 10, |x, _| x < 5);
        let b = Mask::from_fn(10, 10, |x, _| x >= 5);
        let c = Mask::from_fn(10, 10, |x, _| (3..8).contains(&x));
        assert_eq!(iou(&a, &a).unwrap(), 1.0);
        assert_eq!(iou(&a, &b).unwrap(), 0.0);
        assert!((iou(&a, &c).unwrap() - 20.0 / 80.0).abs() < 1e-12);
        assert_eq!(iou(&Mask::new(4, 4), &Mask::new(4, 4)).unwrap(), 1.0);
        assert!(iou(&a, &Mask::new(10, 9)).is_err());
    }

    #[test]
    fn png_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("mask.png");
        let a = Mask::from_fn(9, 7, |x, y| (x * y) % 3 == 0);
        a.save_png(&path).unwrap();
        assert_eq!(Mask::load(&path).unwrap(), a);
    }
}
