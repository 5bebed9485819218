//! USC-HairSalon `.data`: `i32 n_strands`, then per strand `i32 n` and `f32 xyz[n][3]`,
//! little-endian, nothing after the last strand.
//!
//! Strands with `n = 0` are bald roots of the USC scalp layout; they are kept as empty strands
//! so that strand `i` still means root `i`.

use crate::bytes::{ByteReader, ParseError};
use crate::Hairstyle;

/// Bytes of one point (three f32).
const POINT_BYTES: u64 = 12;

/// Parses a USC-HairSalon `.data` file.
pub fn read(bytes: &[u8]) -> Result<Hairstyle, ParseError> {
    let mut r = ByteReader::new(bytes);
    // Every strand takes at least its 4-byte point count.
    let n_strands = r.i32_count(4, "strand count")?;
    let mut hair = Hairstyle::with_capacity(n_strands, r.remaining() / POINT_BYTES as usize);
    for i in 0..n_strands {
        let n = r.i32_count(POINT_BYTES, "point count").map_err(|e| e.of(format_args!("of strand {i}")))?;
        hair.push_strand_iter(r.vec3s(n, 12, "points").map_err(|e| e.of(format_args!("of strand {i}")))?);
    }
    r.expect_end(&format!("data after the last of {n_strands} strands"))?;
    Ok(hair)
}

/// Encodes a hairstyle as USC-HairSalon `.data`. Fails only when a count does not fit in an
/// `i32`.
pub fn write(hair: &Hairstyle) -> Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(4 + 4 * hair.num_strands() + 12 * hair.num_points());
    out.extend_from_slice(&count_i32(hair.num_strands(), || "the strand count".into())?.to_le_bytes());
    for (i, s) in hair.strands().enumerate() {
        out.extend_from_slice(&count_i32(s.len(), || format!("the point count of strand {i}"))?.to_le_bytes());
        push_points(&mut out, s);
    }
    Ok(out)
}

/// Converts a count to the `i32` the format stores; `what` names it in the error.
pub(crate) fn count_i32(n: usize, what: impl FnOnce() -> String) -> Result<i32, String> {
    i32::try_from(n).map_err(|_| format!("store {} ({n}): it does not fit in an i32", what()))
}

/// Appends packed little-endian xyz f32 triples.
pub(crate) fn push_points(out: &mut Vec<u8>, points: &[glam::Vec3]) {
    for p in points {
        for c in p.to_array() {
            out.extend_from_slice(&c.to_le_bytes());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    #[test]
    fn reads_what_it_writes_with_bald_roots() {
        let hair = Hairstyle::from_strands([vec![Vec3::ONE, Vec3::Y], vec![], vec![Vec3::X]]);
        let bytes = write(&hair).unwrap();
        assert_eq!(bytes.len(), 4 + 3 * 4 + 3 * 12);
        assert_eq!(read(&bytes).unwrap(), hair);
    }

    #[test]
    fn a_lying_strand_count_is_refused_at_byte_0() {
        let e = read(b"\xff\xff\xff\x7f\x05\x00\x00\x00ab").unwrap_err();
        assert_eq!(e.offset, 0);
        assert!(e.to_string().contains("2147483647 items"), "{e}");
    }

    #[test]
    fn negative_and_trailing_data_are_errors() {
        assert!(read(&(-1i32).to_le_bytes()).is_err());
        let mut bytes = write(&Hairstyle::from_strands([vec![Vec3::ONE]])).unwrap();
        bytes.push(0);
        let e = read(&bytes).unwrap_err();
        assert_eq!(e.offset, 20);
    }
}
