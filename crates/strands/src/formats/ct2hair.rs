//! CT2Hair `.bin`: `i32 n_strands`, then per strand `i32 n` and `n × 7` f32
//! `x, y, z, dx, dy, dz, label`, little-endian, nothing after the last strand.
//!
//! CT2Hair's files are in millimetres in the CT2Hair head frame (use the `ct2hair` frame preset
//! to get metres). Reading keeps the positions only: the direction and label columns are
//! recomputed by the tools that need them. Writing stores, for every point, the unit tangent
//! towards the next point (the last point repeats its incoming direction; a single-point
//! strand or a zero-length segment gets `(0, 0, 0)`) and label 0. The real files in hairutil's
//! test data carry zero directions and labels, so readers must not rely on either.

use glam::Vec3;

use super::usc::count_i32;
use crate::bytes::{ByteReader, ParseError};
use crate::Hairstyle;

/// Bytes of one point record (seven f32).
const RECORD_BYTES: usize = 28;

/// Parses a CT2Hair `.bin` file.
pub fn read(bytes: &[u8]) -> Result<Hairstyle, ParseError> {
    let mut r = ByteReader::new(bytes);
    let n_strands = r.i32_count(4, "strand count")?;
    let mut hair = Hairstyle::with_capacity(n_strands, r.remaining() / RECORD_BYTES);
    for i in 0..n_strands {
        let n = r.i32_count(RECORD_BYTES as u64, "point count").map_err(|e| e.of(format_args!("of strand {i}")))?;
        hair.push_strand_iter(r.vec3s(n, RECORD_BYTES, "points").map_err(|e| e.of(format_args!("of strand {i}")))?);
    }
    r.expect_end(&format!("data after the last of {n_strands} strands"))?;
    Ok(hair)
}

/// Encodes a hairstyle as CT2Hair `.bin` with unit tangents and label 0.
pub fn write(hair: &Hairstyle) -> Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(4 + 4 * hair.num_strands() + RECORD_BYTES * hair.num_points());
    out.extend_from_slice(&count_i32(hair.num_strands(), || "the strand count".into())?.to_le_bytes());
    for (i, s) in hair.strands().enumerate() {
        out.extend_from_slice(&count_i32(s.len(), || format!("the point count of strand {i}"))?.to_le_bytes());
        for (k, p) in s.iter().enumerate() {
            let record = [p.x, p.y, p.z];
            let t = tangent(s, k);
            for c in record.into_iter().chain(t.to_array()).chain([0.0]) {
                out.extend_from_slice(&c.to_le_bytes());
            }
        }
    }
    Ok(out)
}

/// Unit tangent at point `k`: towards the next point, or from the previous one at the tip;
/// zero where that is undefined.
pub fn tangent(strand: &[Vec3], k: usize) -> Vec3 {
    let d = match (strand.get(k + 1), k.checked_sub(1).and_then(|j| strand.get(j))) {
        (Some(next), _) => *next - strand[k],
        (None, Some(prev)) => strand[k] - *prev,
        (None, None) => Vec3::ZERO,
    };
    d.normalize_or_zero()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_tangents_and_reads_positions_back() {
        let hair =
            Hairstyle::from_strands([vec![Vec3::ZERO, Vec3::X * 2.0, Vec3::X * 2.0 + Vec3::Y], vec![], vec![Vec3::Z]]);
        let bytes = write(&hair).unwrap();
        assert_eq!(bytes.len(), 4 + 3 * 4 + 4 * RECORD_BYTES);
        let f = |i: usize| f32::from_le_bytes(bytes[i..i + 4].try_into().unwrap());
        // First record starts at byte 8: tangent (1, 0, 0), label 0.
        assert_eq!([f(20), f(24), f(28), f(32)], [1.0, 0.0, 0.0, 0.0]);
        // Tip of strand 0 repeats its incoming direction (0, 1, 0).
        assert_eq!([f(8 + 2 * 28 + 12), f(8 + 2 * 28 + 16)], [0.0, 1.0]);
        assert_eq!(read(&bytes).unwrap(), hair);
    }

    #[test]
    fn lying_point_count_names_its_offset() {
        let mut bytes = write(&Hairstyle::from_strands([vec![Vec3::ONE]])).unwrap();
        bytes[4] = 2;
        let e = read(&bytes).unwrap_err();
        assert_eq!(e.offset, 4);
        assert!(e.to_string().contains("strand 0"), "{e}");
    }
}
