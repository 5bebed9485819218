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

    /// Strands of `points_per_strand` points each, from their points in order; `None` when the
    /// points do not divide into such strands (or `points_per_strand` is 0 and points remain).
    pub fn from_equal_strands(points: Vec<Vec3>, points_per_strand: usize) -> Option<Self> {
        if points_per_strand == 0 {
            return points.is_empty().then(Self::new);
        }
        if !points.len().is_multiple_of(points_per_strand) {
            return None;
        }
        let offsets = (0..=points.len() / points_per_strand).map(|i| i * points_per_strand).collect();
        Some(Self { points, offsets })
    }

    /// [`Self::retain_strands`] with `keep` asked of every strand in parallel first (a pass
    /// over a DiffLocks-size hairstyle's 25.6 M points otherwise runs on one core); the strands
    /// then move as there.
    pub fn par_retain_strands(&mut self, keep: impl Fn(usize, &[Vec3]) -> bool + Sync) {
        use rayon::prelude::*;
        let this = &*self;
        let kept: Vec<bool> = (0..this.num_strands()).into_par_iter().map(|i| keep(i, this.strand(i))).collect();
        self.retain_strands(|i, _| kept[i]);
    }

    /// Keeps the strands for which `keep(index, strand)` is true, in place: points move only
    /// behind a dropped strand, so keeping every strand copies nothing (a DiffLocks-size
    /// hairstyle is 307 MB of points).
    pub fn retain_strands(&mut self, mut keep: impl FnMut(usize, &[Vec3]) -> bool) {
        let (mut written, mut kept, mut start) = (0, 0, 0);
        for i in 0..self.num_strands() {
            // Read before anything is written at `i + 1` (only `kept <= i + 1` is written, and
            // `kept == i + 1` means nothing was dropped, so the value is the same).
            let end = self.offsets[i + 1];
            if keep(i, &self.points[start..end]) {
                if written != start {
                    self.points.copy_within(start..end, written);
                }
                written += end - start;
                kept += 1;
                self.offsets[kept] = written;
            }
            start = end;
        }
        self.points.truncate(written);
        self.offsets.truncate(kept + 1);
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

    proptest::proptest! {
        /// In-place retain against the copy of the kept strands, for any lengths and any mask.
        #[test]
        fn retain_in_place_equals_copying_the_kept_strands(
            strands in proptest::collection::vec((0usize..5, proptest::bool::ANY), 0..40),
        ) {
            let mut h = Hairstyle::new();
            for (i, &(n, _)) in strands.iter().enumerate() {
                h.push_strand_iter((0..n).map(|k| Vec3::new(i as f32, k as f32, 0.0)));
            }
            let expect = Hairstyle::from_strands(h.strands().zip(&strands).filter(|(_, k)| k.1).map(|(s, _)| s.to_vec()));
            let mut seen = Vec::new();
            h.retain_strands(|i, s| {
                seen.push((i, s.len()));
                strands[i].1
            });
            proptest::prop_assert_eq!(&h, &expect);
            // Every strand offered once, in order, as it was.
            proptest::prop_assert_eq!(seen, strands.iter().enumerate().map(|(i, s)| (i, s.0)).collect::<Vec<_>>());
            // The parallel variant keeps the same strands.
            let mut p = Hairstyle::from_strands(strands.iter().enumerate().map(|(i, &(n, _))| {
                (0..n).map(|k| Vec3::new(i as f32, k as f32, 0.0)).collect::<Vec<_>>()
            }));
            p.par_retain_strands(|i, s| s.len() == strands[i].0 && strands[i].1);
            proptest::prop_assert_eq!(&p, &expect);
        }
    }

    #[test]
    fn equal_strands_from_flat_points() {
        let points: Vec<Vec3> = (0..6).map(|k| Vec3::splat(k as f32)).collect();
        let h = Hairstyle::from_equal_strands(points.clone(), 3).unwrap();
        assert_eq!(h, Hairstyle::from_strands([&points[..3], &points[3..]]));
        assert_eq!(Hairstyle::from_equal_strands(points.clone(), 4), None);
        assert_eq!(Hairstyle::from_equal_strands(points, 0), None);
        assert_eq!(Hairstyle::from_equal_strands(Vec::new(), 0), Some(Hairstyle::new()));
        assert_eq!(Hairstyle::from_equal_strands(Vec::new(), 3), Some(Hairstyle::new()));
    }
}
