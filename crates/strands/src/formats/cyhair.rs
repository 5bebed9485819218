//! Cem Yuksel's `.hair` (cyHair) and the headerless `.hair` of NeuralHDHair / MonoHair /
//! DiffLocks.
//!
//! **cyHair** (signature `"HAIR"`, or lowercase `"hair"` as NeuralHDHair writes it — its
//! `result.hair` has the full 128-byte header): a 128-byte header
//!
//! | offset | field |
//! |---|---|
//! | 0 | `char signature[4]` |
//! | 4 | `u32 hair_count` |
//! | 8 | `u32 point_count` |
//! | 12 | `u32 arrays` — bits SEGMENTS=1 POINTS=2 THICKNESS=4 TRANSPARENCY=8 COLORS=16 |
//! | 16 | `u32 d_segments` — segments of every strand when SEGMENTS is clear |
//! | 20 | `f32 d_thickness, d_transparency, d_color[3]` |
//! | 40 | `char info[88]` |
//!
//! then, in this order and only when their bit is set: `u16 segments[hair_count]`
//! (points − 1 per strand), `f32 points[point_count][3]`, `f32 thickness[point_count]`,
//! `f32 transparency[point_count]`, `f32 colors[point_count][3]`. Thickness, transparency and
//! colour are checked to be present and skipped. Bytes after the last array, and flag bits
//! above 16, are ignored, as Cem Yuksel's reference loader does.
//!
//! **Headerless**: `u32 hair_count, u32 point_count, u16 points_per_strand[hair_count],
//! f32 xyz[point_count][3]`; the per-strand counts are point counts (not segments) and must
//! sum to `point_count`. Told apart from cyHair by the missing signature.
//!
//! cyHair stores points − 1 in a u16, so it cannot hold empty strands nor strands of more than
//! 65 536 points; the headerless layout holds 0..=65 535 points per strand. The writers refuse
//! what they cannot store.

use crate::bytes::{ByteReader, ParseError};
use crate::Hairstyle;

/// Size of the cyHair header.
pub const HEADER_BYTES: usize = 128;
/// Array flag: a `u16` segment count per strand follows the header.
pub const SEGMENTS: u32 = 1;
/// Array flag: point positions are present.
pub const POINTS: u32 = 2;
/// Array flag: one f32 thickness per point.
pub const THICKNESS: u32 = 4;
/// Array flag: one f32 transparency per point.
pub const TRANSPARENCY: u32 = 8;
/// Array flag: one f32 RGB colour per point.
pub const COLORS: u32 = 16;
/// Most points a cyHair strand can have (`segments` is a u16 holding points − 1).
pub const MAX_POINTS_PER_STRAND: usize = u16::MAX as usize + 1;

/// The header fields hairtool uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Header {
    hair_count: u32,
    point_count: u32,
    arrays: u32,
    d_segments: u32,
}

/// Parses a cyHair `.hair` file (`"HAIR"` or `"hair"` signature).
pub fn read(bytes: &[u8]) -> Result<Hairstyle, ParseError> {
    let mut r = ByteReader::new(bytes);
    let header = read_header(&mut r)?;
    let counts = strand_point_counts(&mut r, &header)?;
    let point_count = header.point_count as usize;
    // The point array must fit before anything is allocated from the counts.
    r.require(u64::from(header.point_count), 12, "point array (POINTS flag set)")?;
    let mut points = r.vec3s(point_count, 12, "point array")?;
    let mut hair = Hairstyle::with_capacity(counts.len(), point_count);
    for n in counts {
        hair.push_strand_iter(points.by_ref().take(n));
    }
    skip_per_point_arrays(&mut r, &header)?;
    Ok(hair)
}

/// Reads and checks the 128-byte header.
fn read_header(r: &mut ByteReader<'_>) -> Result<Header, ParseError> {
    let signature = r.take(4, "signature")?;
    if signature != b"HAIR" && signature != b"hair" {
        return Err(ParseError::new(0, "signature", format!("\"HAIR\" or \"hair\", found {signature:02x?}")));
    }
    let hair_count = r.u32("hair count")?;
    let point_count = r.u32("point count")?;
    let arrays = r.u32("array flags")?;
    let d_segments = r.u32("default segment count")?;
    // d_thickness, d_transparency, d_color[3] and info[88] are not needed.
    r.take(HEADER_BYTES - 20, "rest of the 128-byte header")?;
    if arrays & POINTS == 0 {
        return Err(ParseError::new(
            12,
            "array flags",
            format!("the POINTS bit (2) set, found {arrays:#x}: this file carries no point positions"),
        ));
    }
    Ok(Header { hair_count, point_count, arrays, d_segments })
}

/// Points of every strand, from the segments array or `d_segments`; the sum must be
/// `point_count`.
fn strand_point_counts(r: &mut ByteReader<'_>, h: &Header) -> Result<Vec<usize>, ParseError> {
    if h.arrays & SEGMENTS == 0 {
        let per_strand = u64::from(h.d_segments) + 1;
        if u64::from(h.hair_count) * per_strand != u64::from(h.point_count) {
            return Err(ParseError::new(
                8,
                "point count",
                format!(
                    "hair count × (default segments + 1) = {} × {per_strand} (SEGMENTS flag clear), found {}",
                    h.hair_count, h.point_count
                ),
            ));
        }
        // Bounded: point_count × 12 bytes are checked to be in the file before use, and
        // hair_count ≤ point_count here.
        r.require(u64::from(h.point_count), 12, "point array (POINTS flag set)")?;
        return Ok(vec![per_strand as usize; h.hair_count as usize]);
    }
    let at = r.offset();
    r.require(u64::from(h.hair_count), 2, "segments array (SEGMENTS flag set)")?;
    let raw = r.take(2 * h.hair_count as usize, "segments array")?;
    let counts: Vec<usize> = raw.chunks_exact(2).map(|c| usize::from(u16::from_le_bytes([c[0], c[1]])) + 1).collect();
    check_sum(&counts, h.point_count, at, "segments array (points − 1 per strand)")?;
    Ok(counts)
}

/// Fails unless `counts` sums to `point_count`.
fn check_sum(counts: &[usize], point_count: u32, at: usize, what: &str) -> Result<(), ParseError> {
    let sum: u64 = counts.iter().map(|&n| n as u64).sum();
    if sum == u64::from(point_count) {
        return Ok(());
    }
    Err(ParseError::new(
        at as u64,
        what,
        format!("per-strand point counts summing to the header's point count {point_count}, found {sum}"),
    ))
}

/// Skips (bounds-checked) the thickness, transparency and colour arrays that are present.
fn skip_per_point_arrays(r: &mut ByteReader<'_>, h: &Header) -> Result<(), ParseError> {
    let n = h.point_count as usize;
    for (flag, floats, what) in [
        (THICKNESS, 1, "thickness array (THICKNESS flag set)"),
        (TRANSPARENCY, 1, "transparency array (TRANSPARENCY flag set)"),
        (COLORS, 3, "colour array (COLORS flag set)"),
    ] {
        if h.arrays & flag != 0 {
            r.require(n as u64, 4 * floats, what)?;
            r.take(n * 4 * floats as usize, what)?;
        }
    }
    Ok(())
}

/// Parses a headerless `.hair` (NeuralHDHair / MonoHair / DiffLocks).
pub fn read_headerless(bytes: &[u8]) -> Result<Hairstyle, ParseError> {
    let mut r = ByteReader::new(bytes);
    let what = "hair count of a headerless .hair (the file has no \"HAIR\"/\"hair\" signature)";
    let hair_count = r.u32_count(2, what)?;
    let point_count = r.u32("point count")?;
    let at = r.offset();
    let raw = r.take(2 * hair_count, "points-per-strand array")?;
    let counts: Vec<usize> = raw.chunks_exact(2).map(|c| usize::from(u16::from_le_bytes([c[0], c[1]]))).collect();
    check_sum(&counts, point_count, at, "points-per-strand array")?;
    r.require(u64::from(point_count), 12, "point array")?;
    let mut points = r.vec3s(point_count as usize, 12, "point array")?;
    let mut hair = Hairstyle::with_capacity(hair_count, point_count as usize);
    for n in counts {
        hair.push_strand_iter(points.by_ref().take(n));
    }
    r.expect_end(&format!("data after the {point_count} points"))?;
    Ok(hair)
}

/// Encodes a cyHair `.hair` with the given signature (`b"HAIR"` or `b"hair"`): SEGMENTS and
/// POINTS arrays, default thickness 1, transparency 0, colour white, like hairutil writes.
/// Fails on empty strands and strands of more than 65 536 points.
pub fn write(hair: &Hairstyle, magic: &[u8; 4]) -> Result<Vec<u8>, String> {
    let (hair_count, point_count) = header_counts(hair)?;
    let mut out = Vec::with_capacity(HEADER_BYTES + 2 * hair.num_strands() + 12 * hair.num_points());
    out.extend_from_slice(magic);
    for v in [hair_count, point_count, SEGMENTS | POINTS, 0] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    for v in [1.0f32, 0.0, 1.0, 1.0, 1.0] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    let mut info = [0u8; 88];
    let note = b"written by hairtool";
    info[..note.len()].copy_from_slice(note);
    out.extend_from_slice(&info);
    for (i, n) in hair.strand_lengths().enumerate() {
        if n == 0 || n > MAX_POINTS_PER_STRAND {
            return Err(format!(
                "store strand {i} with {n} points: cyHair stores points − 1 in a u16, so a strand needs 1..={MAX_POINTS_PER_STRAND} points (drop or split it first)"
            ));
        }
        out.extend_from_slice(&((n - 1) as u16).to_le_bytes());
    }
    super::usc::push_points(&mut out, hair.points());
    Ok(out)
}

/// Encodes a headerless `.hair`. Fails on strands of more than 65 535 points.
pub fn write_headerless(hair: &Hairstyle) -> Result<Vec<u8>, String> {
    let (hair_count, point_count) = header_counts(hair)?;
    let mut out = Vec::with_capacity(8 + 2 * hair.num_strands() + 12 * hair.num_points());
    out.extend_from_slice(&hair_count.to_le_bytes());
    out.extend_from_slice(&point_count.to_le_bytes());
    for (i, n) in hair.strand_lengths().enumerate() {
        let n = u16::try_from(n).map_err(|_| {
            format!("store strand {i} with {n} points: a headerless .hair holds at most 65535 points per strand (split it first)")
        })?;
        out.extend_from_slice(&n.to_le_bytes());
    }
    super::usc::push_points(&mut out, hair.points());
    Ok(out)
}

/// Strand and point counts as the u32 both layouts store.
fn header_counts(hair: &Hairstyle) -> Result<(u32, u32), String> {
    let c = |n: usize, what: &str| u32::try_from(n).map_err(|_| format!("store {what} {n}: it does not fit in a u32"));
    Ok((c(hair.num_strands(), "the strand count")?, c(hair.num_points(), "the point count")?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    fn two_strands() -> Hairstyle {
        Hairstyle::from_strands([vec![Vec3::ZERO, Vec3::X, Vec3::Y], vec![Vec3::Z]])
    }

    #[test]
    fn cyhair_round_trip_and_layout() {
        let hair = two_strands();
        let bytes = write(&hair, b"HAIR").unwrap();
        assert_eq!(bytes.len(), 128 + 2 * 2 + 4 * 12);
        assert_eq!(&bytes[128..132], &[2, 0, 0, 0]);
        assert_eq!(read(&bytes).unwrap(), hair);
        assert_eq!(read(&write(&hair, b"hair").unwrap()).unwrap(), hair);
    }

    #[test]
    fn default_segments_and_optional_arrays() {
        let hair = Hairstyle::from_strands([vec![Vec3::ZERO, Vec3::X], vec![Vec3::Y, Vec3::Z]]);
        let mut bytes = write(&hair, b"HAIR").unwrap();
        // Drop the segments array, use d_segments = 1 and add all three optional arrays.
        bytes.drain(128..132);
        bytes[12..16].copy_from_slice(&(POINTS | THICKNESS | TRANSPARENCY | COLORS).to_le_bytes());
        bytes[16..20].copy_from_slice(&1u32.to_le_bytes());
        bytes.extend(std::iter::repeat_n(0u8, 4 * 4 + 4 * 4 + 4 * 12));
        assert_eq!(read(&bytes).unwrap(), hair);
        // A truncated colour array is an error.
        bytes.pop();
        let e = read(&bytes).unwrap_err();
        assert!(e.what.contains("colour"), "{e}");
    }

    #[test]
    fn points_flag_is_required() {
        let mut bytes = write(&two_strands(), b"HAIR").unwrap();
        bytes[12..16].copy_from_slice(&SEGMENTS.to_le_bytes());
        let e = read(&bytes).unwrap_err();
        assert_eq!(e.offset, 12);
        assert!(e.to_string().contains("POINTS"), "{e}");
    }

    #[test]
    fn unwritable_strands_are_refused() {
        let empty = Hairstyle::from_strands([vec![Vec3::ZERO], vec![]]);
        assert!(write(&empty, b"HAIR").unwrap_err().contains("strand 1 with 0 points"));
        let long = Hairstyle::from_strands([vec![Vec3::ZERO; MAX_POINTS_PER_STRAND + 1]]);
        assert!(write(&long, b"HAIR").unwrap_err().contains("65537 points"));
        assert!(write(&Hairstyle::from_strands([vec![Vec3::ZERO; MAX_POINTS_PER_STRAND]]), b"HAIR").is_ok());
        assert!(write_headerless(&Hairstyle::from_strands([vec![Vec3::ZERO; 65_536]])).is_err());
    }

    #[test]
    fn headerless_round_trip_with_empty_strand() {
        let hair = Hairstyle::from_strands([vec![Vec3::ZERO, Vec3::X], vec![], vec![Vec3::Y]]);
        let bytes = write_headerless(&hair).unwrap();
        assert_eq!(bytes.len(), 8 + 3 * 2 + 3 * 12);
        assert_eq!(read_headerless(&bytes).unwrap(), hair);
    }

    #[test]
    fn headerless_counts_must_sum() {
        let mut bytes = write_headerless(&two_strands()).unwrap();
        bytes[4] = 5;
        let e = read_headerless(&bytes).unwrap_err();
        assert_eq!(e.offset, 8);
        assert!(e.to_string().contains("found 4"), "{e}");
    }
}
