//! The in-memory hairstyle: flat points plus strand offsets.

use glam::Vec3;

/// A set of strands (polylines), each running root → tip, positions in metres.
///
/// Points are stored flat: strand `i` is `points[offsets[i]..offsets[i + 1]]`. Empty strands
/// (bald roots in USC `.data`) and single-point strands are representable; cleaning them away
/// is the caller's choice.
#[derive(Debug, Clone, PartialEq)]
pub struct Hairstyle {
    points: Vec<Vec3>,
    /// `offsets.len() == num_strands() + 1`, `offsets[0] == 0`, non-decreasing.
    offsets: Vec<usize>,
}

impl Default for Hairstyle {
    /// An empty hairstyle, same as [`Hairstyle::new`]. (A derived `Default` would leave
    /// `offsets` empty and break `num_strands`.)
    fn default() -> Self {
        Self::new()
    }
}

impl Hairstyle {
    /// An empty hairstyle.
    pub fn new() -> Self {
        Self { points: Vec::new(), offsets: vec![0] }
    }

    /// An empty hairstyle with room for `strands` strands and `points` points.
    pub fn with_capacity(strands: usize, points: usize) -> Self {
        let mut offsets = Vec::with_capacity(strands + 1);
        offsets.push(0);
        Self { points: Vec::with_capacity(points), offsets }
    }

    /// Builds a hairstyle from any iterator of strands.
    pub fn from_strands<I, S>(strands: I) -> Self
    where
        I: IntoIterator<Item = S>,
        S: AsRef<[Vec3]>,
    {
        let mut hair = Self::new();
        for s in strands {
            hair.push_strand(s.as_ref());
        }
        hair
    }

    /// Appends one strand.
    pub fn push_strand(&mut self, points: &[Vec3]) {
        self.points.extend_from_slice(points);
        self.offsets.push(self.points.len());
    }

    /// Appends one strand from an iterator of points.
    pub fn push_strand_iter(&mut self, points: impl IntoIterator<Item = Vec3>) {
        self.points.extend(points);
        self.offsets.push(self.points.len());
    }

    /// Number of strands, empty ones included.
    pub fn num_strands(&self) -> usize {
        self.offsets.len() - 1
    }

    /// Number of points over all strands.
    pub fn num_points(&self) -> usize {
        self.points.len()
    }

    /// True when there is no strand at all.
    pub fn is_empty(&self) -> bool {
        self.num_strands() == 0
    }

    /// Strand `i`, root first. Panics when `i >= num_strands()`.
    pub fn strand(&self, i: usize) -> &[Vec3] {
        &self.points[self.offsets[i]..self.offsets[i + 1]]
    }

    /// Mutable strand `i`.
    pub fn strand_mut(&mut self, i: usize) -> &mut [Vec3] {
        let (a, b) = (self.offsets[i], self.offsets[i + 1]);
        &mut self.points[a..b]
    }

    /// All strands in order.
    pub fn strands(&self) -> impl ExactSizeIterator<Item = &[Vec3]> + '_ {
        self.offsets.windows(2).map(move |w| &self.points[w[0]..w[1]])
    }

    /// Number of points of every strand.
    pub fn strand_lengths(&self) -> impl ExactSizeIterator<Item = usize> + '_ {
        self.offsets.windows(2).map(|w| w[1] - w[0])
    }

    /// All points, strand after strand.
    pub fn points(&self) -> &[Vec3] {
        &self.points
    }

    /// All points, mutable (strand structure unchanged).
    pub fn points_mut(&mut self) -> &mut [Vec3] {
        &mut self.points
    }

    /// Strand offsets: strand `i` is `points()[offsets()[i]..offsets()[i + 1]]`.
    pub fn offsets(&self) -> &[usize] {
        &self.offsets
    }

    /// Keeps the strands for which `keep(index, strand)` is true.
    pub fn retain_strands(&mut self, mut keep: impl FnMut(usize, &[Vec3]) -> bool) {
        let mut out = Self::with_capacity(self.num_strands(), self.num_points());
        for (i, s) in self.strands().enumerate() {
            if keep(i, s) {
                out.push_strand(s);
            }
        }
        *self = out;
    }

    /// Applies `f` to every point.
    pub fn map_points(&mut self, f: impl Fn(Vec3) -> Vec3) {
        for p in &mut self.points {
            *p = f(*p);
        }
    }

    /// Axis-aligned bounding box `(min, max)` of all points, `None` when there are none.
    pub fn bounds(&self) -> Option<(Vec3, Vec3)> {
        let first = *self.points.first()?;
        Some(self.points.iter().fold((first, first), |(lo, hi), p| (lo.min(*p), hi.max(*p))))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strands_and_offsets_agree() {
        let mut h = Hairstyle::new();
        h.push_strand(&[Vec3::ZERO, Vec3::X]);
        h.push_strand(&[]);
        h.push_strand(&[Vec3::Y]);
        assert_eq!(h.num_strands(), 3);
        assert_eq!(h.num_points(), 3);
        assert_eq!(h.strand(1).len(), 0);
        assert_eq!(h.strand(2), &[Vec3::Y]);
        assert_eq!(h.strand_lengths().collect::<Vec<_>>(), vec![2, 0, 1]);
        h.retain_strands(|_, s| !s.is_empty());
        assert_eq!(h.num_strands(), 2);
        assert_eq!(h.bounds(), Some((Vec3::ZERO, Vec3::new(1.0, 1.0, 0.0))));
    }

    #[test]
    fn derived_default_left_offsets_empty() {
        assert_eq!(Hairstyle::default(), Hairstyle::new());
        assert_eq!(Hairstyle::default().num_strands(), 0);
        assert!(Hairstyle::default().is_empty());
    }
}
