//! Hairstyle statistics, as printed by `hairtool info` (and its `--json`).
//!
//! Lengths are in the units of the points given (the file's own units when computed before a
//! frame is applied); [`UnitGuess`] says which unit the bounding box suggests.

use std::fmt;

use glam::Vec3;
use serde::Serialize;

use crate::Hairstyle;

/// What `hairtool info` reports about a hairstyle.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HairStats {
    /// Strands, empty ones included.
    pub strands: usize,
    /// Points over all strands.
    pub points: usize,
    /// Strands without points (bald roots of USC `.data`).
    pub empty_strands: usize,
    /// Strands of exactly one point (no segment, no length).
    pub single_point_strands: usize,
    /// Points per strand over all strands (empty ones count as 0); `None` without strands.
    pub points_per_strand: Option<CountSummary>,
    /// Arc length (sum of segment lengths) of the strands that have points; `None` if none.
    pub arc_length: Option<LengthSummary>,
    /// Axis-aligned bounding box of all points; `None` without points.
    pub bounds: Option<Bounds>,
    /// The unit the bounding box suggests.
    pub unit_guess: UnitGuess,
}

/// Min / median / max of a count.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CountSummary {
    pub min: usize,
    /// Middle value; the mean of the two middle values for an even number of strands.
    pub median: f64,
    pub max: usize,
}

/// Min / median / mean / max of a length.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LengthSummary {
    pub min: f64,
    pub median: f64,
    pub mean: f64,
    pub max: f64,
}

/// An axis-aligned box.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Bounds {
    pub min: [f32; 3],
    pub max: [f32; 3],
    /// `max − min` per axis.
    pub extent: [f32; 3],
}

/// The length unit a hairstyle's size suggests.
///
/// A head of hair is about 0.2–0.6 m across and at most ~1.5 m long, so its largest
/// bounding-box extent `E` is read as:
///
/// | `E` (file units) | guess | as metres |
/// |---|---|---|
/// | `[0.02, 5)` | metres | 2 cm – 5 m |
/// | `[5, 150)` | centimetres | 5 cm – 1.5 m |
/// | `[150, 5000)` | millimetres | 15 cm – 5 m |
/// | otherwise | unknown | |
///
/// The centimetre / millimetre ranges overlap for real hair between 10 and 200: the split at
/// 150 sends floor-length hair in centimetres (rare) and small partial hairstyles in
/// millimetres below 15 cm (rare, e.g. a handful of strands) to the wrong side. The CT2Hair
/// bangs of hairutil's test data (236 mm) read as millimetres, full USC hairstyles as metres.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum UnitGuess {
    #[serde(rename = "m")]
    Metres,
    #[serde(rename = "cm")]
    Centimetres,
    #[serde(rename = "mm")]
    Millimetres,
    #[serde(rename = "unknown")]
    Unknown,
}

impl UnitGuess {
    /// Lower bound of the metre range of the largest extent.
    pub const METRES_FROM: f32 = 0.02;
    /// Extent from which a hairstyle reads as centimetres.
    pub const CENTIMETRES_FROM: f32 = 5.0;
    /// Extent from which a hairstyle reads as millimetres.
    pub const MILLIMETRES_FROM: f32 = 150.0;
    /// Extent from which the guess gives up.
    pub const UNKNOWN_FROM: f32 = 5000.0;

    /// The guess for a largest bounding-box extent.
    pub fn from_extent(largest_extent: f32) -> Self {
        match largest_extent {
            e if !e.is_finite() => Self::Unknown,
            e if e < Self::METRES_FROM => Self::Unknown,
            e if e < Self::CENTIMETRES_FROM => Self::Metres,
            e if e < Self::MILLIMETRES_FROM => Self::Centimetres,
            e if e < Self::UNKNOWN_FROM => Self::Millimetres,
            _ => Self::Unknown,
        }
    }

    /// The factor that turns this unit into metres, if known.
    pub fn metres_per_unit(self) -> Option<f32> {
        match self {
            Self::Metres => Some(1.0),
            Self::Centimetres => Some(0.01),
            Self::Millimetres => Some(0.001),
            Self::Unknown => None,
        }
    }

    /// Short name: `m`, `cm`, `mm` or `unknown`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Metres => "m",
            Self::Centimetres => "cm",
            Self::Millimetres => "mm",
            Self::Unknown => "unknown",
        }
    }
}

/// Arc length of a polyline (0 for fewer than two points), accumulated in f64.
pub fn arc_length(strand: &[Vec3]) -> f64 {
    strand.windows(2).map(|w| f64::from(w[0].distance(w[1]))).sum()
}

impl HairStats {
    /// Computes the statistics of a hairstyle.
    pub fn compute(hair: &Hairstyle) -> Self {
        let counts: Vec<usize> = hair.strand_lengths().collect();
        let lengths: Vec<f64> = hair.strands().filter(|s| !s.is_empty()).map(arc_length).collect();
        let bounds = hair.bounds().map(|(lo, hi)| Bounds {
            min: lo.to_array(),
            max: hi.to_array(),
            extent: (hi - lo).to_array(),
        });
        let largest = bounds.map_or(f32::NAN, |b| b.extent.into_iter().fold(0.0, f32::max));
        Self {
            strands: hair.num_strands(),
            points: hair.num_points(),
            empty_strands: counts.iter().filter(|&&n| n == 0).count(),
            single_point_strands: counts.iter().filter(|&&n| n == 1).count(),
            points_per_strand: count_summary(counts),
            arc_length: length_summary(lengths),
            bounds,
            unit_guess: UnitGuess::from_extent(largest),
        }
    }
}

fn count_summary(mut v: Vec<usize>) -> Option<CountSummary> {
    v.sort_unstable();
    let median = median_sorted(&v.iter().map(|&n| n as f64).collect::<Vec<_>>())?;
    Some(CountSummary { min: *v.first()?, median, max: *v.last()? })
}

fn length_summary(mut v: Vec<f64>) -> Option<LengthSummary> {
    v.sort_unstable_by(f64::total_cmp);
    let median = median_sorted(&v)?;
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    Some(LengthSummary { min: *v.first()?, median, mean, max: *v.last()? })
}

/// Median of sorted values (mean of the two middle ones for an even count).
pub(crate) fn median_sorted(v: &[f64]) -> Option<f64> {
    let n = v.len();
    match n {
        0 => None,
        _ if n % 2 == 1 => Some(v[n / 2]),
        _ => Some((v[n / 2 - 1] + v[n / 2]) / 2.0),
    }
}

impl fmt::Display for HairStats {
    /// A few human-readable lines.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "strands: {} ({} empty, {} single-point), points: {}",
            self.strands, self.empty_strands, self.single_point_strands, self.points
        )?;
        if let Some(c) = &self.points_per_strand {
            writeln!(f, "points per strand: min {} / median {} / max {}", c.min, c.median, c.max)?;
        }
        if let Some(l) = &self.arc_length {
            writeln!(
                f,
                "strand length: min {:.4} / median {:.4} / mean {:.4} / max {:.4}",
                l.min, l.median, l.mean, l.max
            )?;
        }
        if let Some(b) = &self.bounds {
            writeln!(f, "bounds: min {:?} max {:?} extent {:?}", b.min, b.max, b.extent)?;
        }
        write!(f, "unit guess: {}", self.unit_guess.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_lengths_bounds() {
        let hair = Hairstyle::from_strands([
            vec![Vec3::ZERO, Vec3::new(0.3, 0.0, 0.0), Vec3::new(0.3, 0.4, 0.0)],
            vec![],
            vec![Vec3::new(0.0, 0.0, 0.1)],
            vec![Vec3::ZERO, Vec3::new(0.0, 0.0, -0.1)],
        ]);
        let s = HairStats::compute(&hair);
        assert_eq!((s.strands, s.points, s.empty_strands, s.single_point_strands), (4, 6, 1, 1));
        assert_eq!(s.points_per_strand, Some(CountSummary { min: 0, median: 1.5, max: 3 }));
        let l = s.arc_length.unwrap();
        assert!((l.max - 0.7).abs() < 1e-6 && l.min == 0.0 && (l.median - 0.1).abs() < 1e-6);
        assert!((l.mean - 0.8 / 3.0).abs() < 1e-6);
        assert_eq!(s.bounds.unwrap().extent, [0.3, 0.4, 0.2]);
        assert_eq!(s.unit_guess, UnitGuess::Metres);
        let json = serde_json::to_value(&s).unwrap();
        assert_eq!(json["unit_guess"], "m");
        assert!(s.to_string().contains("unit guess: m"));
    }

    #[test]
    fn empty_hairstyle_has_no_summaries() {
        let s = HairStats::compute(&Hairstyle::new());
        assert_eq!((s.points_per_strand, s.arc_length, s.bounds), (None, None, None));
        assert_eq!(s.unit_guess, UnitGuess::Unknown);
    }

    #[test]
    fn unit_thresholds() {
        for (e, u) in [
            (0.01, UnitGuess::Unknown),
            (0.1, UnitGuess::Metres),
            (2.0, UnitGuess::Metres),
            (10.0, UnitGuess::Centimetres),
            (60.0, UnitGuess::Centimetres),
            (149.0, UnitGuess::Centimetres),
            (236.0, UnitGuess::Millimetres),
            (2000.0, UnitGuess::Millimetres),
            (1e5, UnitGuess::Unknown),
        ] {
            assert_eq!(UnitGuess::from_extent(e), u, "extent {e}");
        }
    }
}
