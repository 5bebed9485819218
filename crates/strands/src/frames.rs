//! Coordinate frames: named presets that bring a dataset's hairstyles into hairtool's frame
//! (the USC-HairSalon bust frame, metres, y up), a uniform `--scale`, and a free 4×4 matrix.
//!
//! A [`FrameSpec`] composes them as
//!
//! ```text
//! p_out = matrix · preset · (scale · p_file)
//! ```
//!
//! i.e. the scale first (a unit fix of the file, e.g. `0.01` for centimetres), then the
//! preset, then the free matrix (e.g. a fitted alignment). Matrices are written row-major as
//! mathematicians write them (the translation is the last column: elements 3, 7, 11), and must
//! be affine (last row `0 0 0 1`).

use std::path::Path;
use std::str::FromStr;

use glam::{Affine3A, Mat4, Vec3, Vec4};
use serde::{Deserialize, Serialize};

use crate::Hairstyle;

/// A named dataset frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FramePreset {
    /// USC-HairSalon bust frame, metres: identity. Also right for HairStep, NeuralHDHair's
    /// USC-derived data and anything already converted.
    #[default]
    Usc,
    /// DiffLocks → USC: `p · 1.05 + (0, 1.437, 0.009)`.
    Difflocks,
    /// CT2Hair files are in millimetres: `p · 0.001`. This fixes the unit only; CT2Hair's head
    /// is not the USC bust, so align it with a matrix (from mesh fitting) if you need to.
    Ct2hair,
    /// Any file in millimetres: `p · 0.001`.
    Mm,
    /// Any file in centimetres (e.g. Perm): `p · 0.01`. Unit only; Perm's head differs from
    /// the USC bust.
    Cm,
}

impl FramePreset {
    /// Every preset, in the order `--help` lists them.
    pub const ALL: [Self; 5] = [Self::Usc, Self::Difflocks, Self::Ct2hair, Self::Mm, Self::Cm];

    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Usc => "usc",
            Self::Difflocks => "difflocks",
            Self::Ct2hair => "ct2hair",
            Self::Mm => "mm",
            Self::Cm => "cm",
        }
    }

    /// The transform from the dataset's frame into the USC frame (metres).
    pub fn usc_from_dataset(self) -> Affine3A {
        match self {
            Self::Usc => Affine3A::IDENTITY,
            Self::Difflocks => {
                Affine3A::from_translation(Vec3::new(0.0, 1.437, 0.009)) * Affine3A::from_scale(Vec3::splat(1.05))
            }
            Self::Ct2hair | Self::Mm => Affine3A::from_scale(Vec3::splat(0.001)),
            Self::Cm => Affine3A::from_scale(Vec3::splat(0.01)),
        }
    }

    /// The transform from the USC frame into the dataset's frame: the inverse of
    /// [`Self::usc_from_dataset`] (to write a hairstyle as the dataset stores it).
    pub fn dataset_from_usc(self) -> Affine3A {
        self.usc_from_dataset().inverse()
    }
}

impl FromStr for FramePreset {
    type Err = FrameError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let s = s.trim().to_ascii_lowercase();
        Self::ALL.into_iter().find(|p| p.name() == s).ok_or_else(|| FrameError::UnknownPreset {
            name: s,
            known: Self::ALL.iter().map(|p| p.name()).collect::<Vec<_>>().join(", "),
        })
    }
}

/// Problems with a frame description.
#[derive(Debug, thiserror::Error)]
pub enum FrameError {
    #[error("unknown frame preset {name:?}; known presets: {known}")]
    UnknownPreset { name: String, known: String },
    /// Fix: give 16 numbers, row by row.
    #[error("a 4×4 matrix needs 16 numbers (row-major, comma or space separated), found {found}")]
    WrongCount { found: usize },
    #[error("matrix element {index} is not a finite number: {text:?}")]
    BadNumber { index: usize, text: String },
    /// Fix: projective matrices cannot move points rigidly; give an affine one.
    #[error("the matrix's last row must be 0 0 0 1 (affine), found {row:?}")]
    NotAffine { row: [f32; 4] },
    #[error("scale must be a finite, non-zero number, found {0}")]
    BadScale(f32),
    #[error("matrix JSON must be 16 numbers, 4 rows of 4, or {{\"matrix\": …}} of either: {reason}, in {path}")]
    Json { reason: String, path: String },
    #[error("reading a matrix failed: {cause}, in {path}")]
    Io { cause: std::io::Error, path: String },
}

/// A preset, scale and matrix, applied as `matrix · preset · scale`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameSpec {
    pub preset: FramePreset,
    /// Uniform scale applied first (1 = none).
    pub scale: f32,
    /// Free affine transform applied last.
    pub matrix: Option<Affine3A>,
}

impl Default for FrameSpec {
    fn default() -> Self {
        Self { preset: FramePreset::Usc, scale: 1.0, matrix: None }
    }
}

impl FrameSpec {
    /// A spec from a preset alone.
    pub fn preset(preset: FramePreset) -> Self {
        Self { preset, ..Self::default() }
    }

    /// The composed transform `matrix · preset · scale`.
    pub fn transform(&self) -> Result<Affine3A, FrameError> {
        if !self.scale.is_finite() || self.scale == 0.0 {
            return Err(FrameError::BadScale(self.scale));
        }
        let scale = Affine3A::from_scale(Vec3::splat(self.scale));
        Ok(self.matrix.unwrap_or(Affine3A::IDENTITY) * self.preset.usc_from_dataset() * scale)
    }

    /// Applies the composed transform to every point of `hair`.
    pub fn apply(&self, hair: &mut Hairstyle) -> Result<(), FrameError> {
        apply_transform(hair, &self.transform()?);
        Ok(())
    }

    /// True when the spec changes nothing.
    pub fn is_identity(&self) -> bool {
        self.transform().is_ok_and(|t| t == Affine3A::IDENTITY)
    }
}

/// Applies an affine transform to every point.
pub fn apply_transform(hair: &mut Hairstyle, transform: &Affine3A) {
    use rayon::prelude::*;
    hair.points_mut().par_iter_mut().for_each(|p| *p = transform.transform_point3(*p));
}

/// Parses 16 numbers, row-major, separated by commas and/or whitespace (brackets ignored),
/// e.g. `"1 0 0 0.1, 0 1 0 0, 0 0 1 0, 0 0 0 1"`.
pub fn parse_matrix(text: &str) -> Result<Affine3A, FrameError> {
    let tokens: Vec<&str> = text
        .split(|c: char| c == ',' || c == ';' || c == '[' || c == ']' || c.is_whitespace())
        .filter(|t| !t.is_empty())
        .collect();
    if tokens.len() != 16 {
        return Err(FrameError::WrongCount { found: tokens.len() });
    }
    let mut rows = [0f32; 16];
    for (index, (v, t)) in rows.iter_mut().zip(&tokens).enumerate() {
        *v = t
            .parse::<f32>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| FrameError::BadNumber { index, text: (*t).to_string() })?;
    }
    affine_from_rows(rows)
}

/// Parses a matrix from JSON: 16 numbers, 4 rows of 4 numbers, or an object with a `matrix`
/// field holding either (row-major).
pub fn matrix_from_json(text: &str, path: &str) -> Result<Affine3A, FrameError> {
    let err = |reason: String| FrameError::Json { reason, path: path.to_string() };
    let value: serde_json::Value = serde_json::from_str(text).map_err(|e| err(e.to_string()))?;
    let value = match &value {
        serde_json::Value::Object(o) => {
            o.get("matrix").ok_or_else(|| err("the object has no \"matrix\" field".into()))?
        }
        v => v,
    };
    let mut numbers = Vec::with_capacity(16);
    flatten_numbers(value, &mut numbers, 0).map_err(err)?;
    if numbers.len() != 16 {
        return Err(FrameError::WrongCount { found: numbers.len() });
    }
    let mut rows = [0f32; 16];
    rows.copy_from_slice(&numbers);
    affine_from_rows(rows)
}

/// Reads a JSON matrix file (see [`matrix_from_json`]).
pub fn read_matrix_json(path: &Path) -> Result<Affine3A, FrameError> {
    let shown = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|cause| FrameError::Io { cause, path: shown.clone() })?;
    matrix_from_json(&text, &shown)
}

/// Collects the numbers of a JSON array of numbers or of arrays of numbers.
fn flatten_numbers(v: &serde_json::Value, out: &mut Vec<f32>, depth: usize) -> Result<(), String> {
    match v {
        serde_json::Value::Number(n) => {
            let x = n.as_f64().map(|x| x as f32).filter(|x| x.is_finite());
            out.push(x.ok_or_else(|| format!("{n} is not a finite f32"))?);
            Ok(())
        }
        serde_json::Value::Array(items) if depth < 2 => {
            items.iter().try_for_each(|item| flatten_numbers(item, out, depth + 1))
        }
        other => Err(format!("expected numbers, found {other}")),
    }
}

/// Row-major 4×4 → affine transform; fails unless the last row is `0 0 0 1`.
fn affine_from_rows(rows: [f32; 16]) -> Result<Affine3A, FrameError> {
    let m = Mat4::from_cols_array(&rows).transpose();
    let last = m.row(3);
    if (last - Vec4::W).abs().max_element() > 1e-6 {
        return Err(FrameError::NotAffine { row: last.to_array() });
    }
    Ok(Affine3A::from_mat4(m))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: Vec3, b: Vec3) -> bool {
        (a - b).abs().max_element() < 1e-6
    }

    #[test]
    fn difflocks_preset_on_a_known_point() {
        let t = FramePreset::Difflocks.usc_from_dataset();
        assert!(close(t.transform_point3(Vec3::ZERO), Vec3::new(0.0, 1.437, 0.009)));
        assert!(close(t.transform_point3(Vec3::new(0.1, 0.2, -0.1)), Vec3::new(0.105, 0.21 + 1.437, -0.105 + 0.009)));
        let mut hair = Hairstyle::from_strands([vec![Vec3::new(1.0, 2.0, 3.0)]]);
        FrameSpec::preset("difflocks".parse().unwrap()).apply(&mut hair).unwrap();
        assert!(close(hair.strand(0)[0], Vec3::new(1.05, 2.1 + 1.437, 3.15 + 0.009)));
    }

    #[test]
    fn dataset_from_usc_undoes_every_preset() {
        let p = Vec3::new(0.031, 1.702, -0.044);
        for preset in FramePreset::ALL {
            let back = preset.usc_from_dataset().transform_point3(preset.dataset_from_usc().transform_point3(p));
            assert!((back - p).abs().max_element() < 1e-6, "{}: {back} vs {p}", preset.name());
        }
        let d = FramePreset::Difflocks.dataset_from_usc().transform_point3(Vec3::new(0.0, 1.437, 0.009));
        assert!(d.abs().max_element() < 1e-6, "{d}");
    }

    #[test]
    fn order_is_matrix_preset_scale() {
        let matrix = parse_matrix("1 0 0 0.5, 0 1 0 0, 0 0 1 0, 0 0 0 1").unwrap();
        let spec = FrameSpec { preset: FramePreset::Ct2hair, scale: 10.0, matrix: Some(matrix) };
        // (100 · 10) mm = 1 m, then +0.5 m in x.
        assert!(close(spec.transform().unwrap().transform_point3(Vec3::X * 100.0), Vec3::X * 1.5));
        assert!(FrameSpec::default().is_identity());
        assert!(FrameSpec { scale: 0.0, ..FrameSpec::default() }.transform().is_err());
    }

    #[test]
    fn matrix_parsing() {
        assert!(matches!(parse_matrix("1 2 3"), Err(FrameError::WrongCount { found: 3 })));
        assert!(matches!(parse_matrix("1 0 0 0 0 1 0 0 0 0 1 0 0 0 1 1"), Err(FrameError::NotAffine { .. })));
        assert!(matches!(
            parse_matrix("1 0 0 0 0 1 0 0 0 0 x 0 0 0 0 1"),
            Err(FrameError::BadNumber { index: 10, .. })
        ));
        let rows = "[[0,-1,0,0],[1,0,0,2],[0,0,1,0],[0,0,0,1]]";
        let m = matrix_from_json(rows, "m.json").unwrap();
        assert!(close(m.transform_point3(Vec3::X), Vec3::new(0.0, 3.0, 0.0)));
        let flat = format!("{{\"matrix\": {}}}", "[0,-1,0,0,1,0,0,2,0,0,1,0,0,0,0,1]");
        assert_eq!(matrix_from_json(&flat, "m.json").unwrap(), m);
        assert_eq!(parse_matrix(rows).unwrap(), m);
        let e = matrix_from_json("{\"m\": 1}", "m.json").unwrap_err();
        assert!(e.to_string().ends_with("in m.json"), "{e}");
        assert!("nope".parse::<FramePreset>().unwrap_err().to_string().contains("difflocks"));
    }
}
