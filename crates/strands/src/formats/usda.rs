//! USD ascii (`.usda`) export: one `BasisCurves` prim of linear curves, for DCC tools
//! (usd-core / usdview, Blender, Houdini).
//!
//! The stage is Y-up with `metersPerUnit = 1` (hairtool works in metres), its default prim is
//! the `BasisCurves` prim `/Hair`, which carries `curveVertexCounts`, `points`, an `extent` and
//! one constant width of [`STRAND_WIDTH_M`]. USD linear curves need at least two vertices, so
//! **strands with fewer than two points are skipped** (they carry no curve to draw). Non-finite
//! coordinates are refused. This format is write-only here.

use std::fmt::Write as _;

use crate::Hairstyle;

/// Width of every curve, in metres (0.1 mm, a thick human hair).
pub const STRAND_WIDTH_M: f32 = 1e-4;

/// Encodes a hairstyle as a `.usda` stage. Fails on non-finite coordinates.
pub fn write(hair: &Hairstyle) -> Result<Vec<u8>, String> {
    let curves: Vec<&[glam::Vec3]> = hair.strands().filter(|s| s.len() >= 2).collect();
    if let Some((i, _)) = hair.strands().enumerate().find(|(_, s)| s.iter().any(|p| !p.is_finite())) {
        return Err(format!("store strand {i}: it has a non-finite coordinate, which USD cannot hold"));
    }
    let n_points: usize = curves.iter().map(|s| s.len()).sum();
    let mut out = String::with_capacity(512 + 48 * n_points + 8 * curves.len());
    // Writing to a String cannot fail.
    let _ = write!(
        out,
        "#usda 1.0\n(\n    defaultPrim = \"Hair\"\n    doc = \"hairtool: {} strands, {} of them with at least 2 points\"\n    metersPerUnit = 1\n    upAxis = \"Y\"\n)\n\ndef BasisCurves \"Hair\"\n{{\n    uniform token type = \"linear\"\n    uniform token wrap = \"nonperiodic\"\n",
        hair.num_strands(),
        curves.len()
    );
    out.push_str("    int[] curveVertexCounts = [");
    write_list(&mut out, curves.iter(), |o, s| {
        let _ = write!(o, "{}", s.len());
    });
    out.push_str("]\n    point3f[] points = [");
    write_list(&mut out, curves.iter().flat_map(|s| s.iter()), |o, p| {
        let _ = write!(o, "({}, {}, {})", p.x, p.y, p.z);
    });
    out.push_str("]\n");
    if let Some((lo, hi)) = bounds(&curves) {
        let _ = writeln!(out, "    float3[] extent = [({}, {}, {}), ({}, {}, {})]", lo.x, lo.y, lo.z, hi.x, hi.y, hi.z);
    }
    let _ = write!(out, "    float[] widths = [{STRAND_WIDTH_M}] (\n        interpolation = \"constant\"\n    )\n}}\n");
    Ok(out.into_bytes())
}

/// Writes `items` separated by `, `.
fn write_list<T>(out: &mut String, items: impl Iterator<Item = T>, mut one: impl FnMut(&mut String, T)) {
    for (k, item) in items.enumerate() {
        if k > 0 {
            out.push_str(", ");
        }
        one(out, item);
    }
}

/// Bounding box of the points written, padded by half a width (the `extent` of curves
/// includes their width).
fn bounds(curves: &[&[glam::Vec3]]) -> Option<(glam::Vec3, glam::Vec3)> {
    let mut points = curves.iter().flat_map(|s| s.iter());
    let first = *points.next()?;
    let (lo, hi) = points.fold((first, first), |(lo, hi), p| (lo.min(*p), hi.max(*p)));
    let pad = glam::Vec3::splat(STRAND_WIDTH_M / 2.0);
    Some((lo - pad, hi + pad))
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    #[test]
    fn skips_short_strands_and_writes_counts() {
        let hair = Hairstyle::from_strands([vec![Vec3::ZERO, Vec3::X], vec![Vec3::Y], vec![], vec![Vec3::Z; 3]]);
        let text = String::from_utf8(write(&hair).unwrap()).unwrap();
        assert!(text.starts_with("#usda 1.0\n"));
        assert!(text.contains("upAxis = \"Y\""));
        assert!(text.contains("metersPerUnit = 1\n"));
        assert!(text.contains("int[] curveVertexCounts = [2, 3]"), "{text}");
        assert!(text.contains("point3f[] points = [(0, 0, 0), (1, 0, 0), (0, 0, 1), (0, 0, 1), (0, 0, 1)]"), "{text}");
        assert!(text.contains("float[] widths = [0.0001]"));
        assert_eq!(text.matches("def BasisCurves").count(), 1);
    }

    #[test]
    fn non_finite_is_refused_and_empty_is_valid() {
        assert!(write(&Hairstyle::from_strands([vec![Vec3::NAN, Vec3::ONE]])).is_err());
        let text = String::from_utf8(write(&Hairstyle::new()).unwrap()).unwrap();
        assert!(text.contains("curveVertexCounts = []") && !text.contains("extent"));
    }
}
