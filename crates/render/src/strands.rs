//! Strands as line segments: the flat segment list that the rasteriser draws, and the
//! per-segment quantities (tangent, strand) that colouring and orientation maps need.

use glam::Vec3;
use hairtool_strands::Hairstyle;

/// Every segment of a hairstyle, strand after strand, root → tip.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct HairSegments {
    /// `[from, to]` in world coordinates (metres), `from` nearer the root.
    pub segments: Vec<[Vec3; 2]>,
    /// Unit world tangent (root → tip) of each segment; zero for a zero-length segment.
    pub tangents: Vec<Vec3>,
    /// Index of the strand each segment belongs to.
    pub strand: Vec<u32>,
}

impl HairSegments {
    /// The segments of `hair`. Strands with fewer than two points contribute nothing;
    /// segments with a non-finite end are kept (so indices stay aligned) but never drawn.
    pub fn new(hair: &Hairstyle) -> Self {
        let n = hair.num_points().saturating_sub(hair.num_strands());
        let mut out =
            Self { segments: Vec::with_capacity(n), tangents: Vec::with_capacity(n), strand: Vec::with_capacity(n) };
        for (s, points) in hair.strands().enumerate() {
            for w in points.windows(2) {
                out.segments.push([w[0], w[1]]);
                out.tangents.push((w[1] - w[0]).normalize_or_zero());
                out.strand.push(s as u32);
            }
        }
        out
    }

    /// Number of segments.
    pub fn len(&self) -> usize {
        self.segments.len()
    }

    /// True when there is no segment.
    pub fn is_empty(&self) -> bool {
        self.segments.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segments_follow_strands() {
        let hair = Hairstyle::from_strands([
            vec![Vec3::ZERO, Vec3::X, Vec3::new(1.0, 2.0, 0.0)],
            vec![Vec3::Y],
            vec![],
            vec![Vec3::Z, Vec3::Z * 3.0],
        ]);
        let segs = HairSegments::new(&hair);
        assert_eq!(segs.len(), 3);
        assert_eq!(segs.strand, vec![0, 0, 3]);
        assert_eq!(segs.tangents, vec![Vec3::X, Vec3::Y, Vec3::Z]);
        assert_eq!(segs.segments[2], [Vec3::Z, Vec3::Z * 3.0]);
    }
}
