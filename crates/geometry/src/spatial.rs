//! Building blocks of the spatial search structures (the triangle BVH of [`crate::closest`],
//! the synth label tree, the Morton orders of batched queries): Morton (Z-curve) codes and
//! squared box distances computed lane by lane.

/// Spreads the low 21 bits of `v` to every third bit.
#[inline]
pub fn spread21(v: u64) -> u64 {
    let mut x = v & 0x1f_ffff;
    x = (x | x << 32) & 0x001f_0000_0000_ffff;
    x = (x | x << 16) & 0x001f_0000_ff00_00ff;
    x = (x | x << 8) & 0x100f_00f0_0f00_f00f;
    x = (x | x << 4) & 0x10c3_0c30_c30c_30c3;
    x = (x | x << 2) & 0x1249_2492_4924_9249;
    x
}

/// The Morton code of grid coordinates `g` (the low 21 bits of each; x in the lowest bit).
/// Coordinates below 2¹⁰ give codes below 2³⁰.
#[inline]
pub fn morton3(g: [u64; 3]) -> u64 {
    spread21(g[0]) | spread21(g[1]) << 1 | spread21(g[2]) << 2
}

/// Squared distances from `q` to `N` boxes stored lane by lane (`lo[axis][lane]`), as
/// `(dx² + dy²) + dz²` in f32, 0 inside a box. An empty lane (`lo = +∞`, `hi = −∞`) is at
/// +∞. `q` must be finite (a NaN coordinate counts as inside on that axis). Plain comparisons
/// rather than `f32::max` let the loop compile to packed min/max; the rounding is monotone, so
/// a box is never farther than a point inside it.
#[inline(always)]
#[allow(clippy::needless_range_loop)] // lane loops, kept index-shaped for vectorisation
pub fn box_distance2<const N: usize>(lo: &[[f32; N]; 3], hi: &[[f32; N]; 3], q: [f32; 3]) -> [f32; N] {
    let mut out = [0f32; N];
    for l in 0..N {
        let axis = |a: usize| {
            let (below, above) = (lo[a][l] - q[a], q[a] - hi[a][l]);
            let m = if below > above { below } else { above };
            if m > 0.0 {
                m
            } else {
                0.0
            }
        };
        let (x, y, z) = (axis(0), axis(1), axis(2));
        out[l] = (x * x + y * y) + z * z;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn morton_codes_interleave_the_bits() {
        assert_eq!(morton3([1, 0, 0]), 1);
        assert_eq!(morton3([0, 1, 0]), 2);
        assert_eq!(morton3([0, 0, 1]), 4);
        assert_eq!(morton3([3, 0, 0]), 0b1001);
        // Every bit of every coordinate lands in its own place.
        let all = (1u64 << 21) - 1;
        assert_eq!(morton3([all, all, all]), (1u64 << 63) - 1);
        assert_eq!(morton3([1023, 1023, 1023]), (1 << 30) - 1);
        // Bits above 21 are ignored.
        assert_eq!(morton3([1 << 21, 0, 0]), 0);
    }

    #[test]
    fn box_distances_are_the_distances_to_the_boxes() {
        let lo = [[0.0, 1.0, f32::INFINITY], [0.0, 0.0, f32::INFINITY], [0.0, 0.0, f32::INFINITY]];
        let hi = [[1.0, 2.0, f32::NEG_INFINITY], [1.0, 1.0, f32::NEG_INFINITY], [1.0, 1.0, f32::NEG_INFINITY]];
        let d = box_distance2(&lo, &hi, [0.5, 0.5, 3.0]);
        assert_eq!(d[0], 4.0);
        assert_eq!(d[1], 0.25 + 4.0);
        assert_eq!(d[2], f32::INFINITY);
        assert_eq!(box_distance2(&lo, &hi, [0.5, 0.5, 0.5])[0], 0.0);
    }
}
