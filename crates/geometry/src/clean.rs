//! Head-penetration cleanup of strands against a bust (what game engines and DCC tools need
//! before import): points inside the bust are pushed out along the direction to its surface
//! to `margin_mm` outside it, roots inside it are moved onto it, strands whose root lies farther
//! than `max_root_distance_mm` from the bust are dropped or re-rooted (a root point on the bust
//! added in front), and strands with fewer than two points, a non-finite point or less than
//! `min_length_mm` of length are dropped.

use glam::Vec3;
use hairtool_strands::Hairstyle;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::sdf::MeshSdf;

/// What happens to a strand whose root is off the scalp.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OffScalp {
    /// Dropped.
    #[default]
    Drop,
    /// A root point added on the bust, at the surface point nearest the old root.
    Reroot,
}

impl std::str::FromStr for OffScalp {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "drop" => Ok(Self::Drop),
            "reroot" => Ok(Self::Reroot),
            other => Err(format!("`{other}`: drop or reroot")),
        }
    }
}

/// Settings of [`clean_strands`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CleanConfig {
    /// Points inside the bust end up this far outside it.
    pub margin_mm: f32,
    /// A root farther than this from the bust is off the scalp.
    pub max_root_distance_mm: f32,
    pub off_scalp: OffScalp,
    /// Shorter strands are dropped.
    pub min_length_mm: f32,
}

impl Default for CleanConfig {
    fn default() -> Self {
        Self { margin_mm: 1.0, max_root_distance_mm: 10.0, off_scalp: OffScalp::Drop, min_length_mm: 1.0 }
    }
}

/// What [`clean_strands`] changed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct CleanReport {
    pub strands_in: usize,
    pub strands_out: usize,
    pub dropped_degenerate: usize,
    pub dropped_off_scalp: usize,
    pub rerooted: usize,
    /// Points moved out of the bust (roots onto it included).
    pub points_moved: usize,
    /// The deepest point inside the bust before cleaning, millimetres (0 when none was).
    pub max_depth_mm: f32,
}

enum Outcome {
    Kept { points: Vec<Vec3>, moved: usize, depth_m: f32, rerooted: bool },
    Degenerate,
    OffScalp,
}

/// The outward unit direction at `p` whose nearest surface point is `q`.
fn outward(sdf: &MeshSdf, p: Vec3, q: Vec3, inside: bool) -> Vec3 {
    let d = if inside { q - p } else { p - q };
    if d.length() > 1e-7 {
        return d.normalize();
    }
    // On the surface: the gradient of the signed distance.
    let h = 1e-4;
    Vec3::new(
        sdf.signed_distance(p + Vec3::X * h) - sdf.signed_distance(p - Vec3::X * h),
        sdf.signed_distance(p + Vec3::Y * h) - sdf.signed_distance(p - Vec3::Y * h),
        sdf.signed_distance(p + Vec3::Z * h) - sdf.signed_distance(p - Vec3::Z * h),
    )
    .normalize_or_zero()
}

fn clean_one(s: &[Vec3], sdf: &MeshSdf, cfg: &CleanConfig) -> Outcome {
    if s.len() < 2
        || !s.iter().all(|p| p.is_finite())
        || hairtool_strands::stats::arc_length(s) * 1000.0 < cfg.min_length_mm as f64
    {
        return Outcome::Degenerate;
    }
    let margin = cfg.margin_mm / 1000.0;
    let mut points = Vec::with_capacity(s.len() + 1);
    let (mut moved, mut depth_m, mut rerooted) = (0, 0.0f32, false);
    let (q, inside) = sdf.closest_point(s[0]);
    let root_distance = (q - s[0]).length();
    if inside {
        depth_m = depth_m.max(root_distance);
        points.push(q);
        moved += 1;
    } else if root_distance * 1000.0 > cfg.max_root_distance_mm {
        match cfg.off_scalp {
            OffScalp::Drop => return Outcome::OffScalp,
            OffScalp::Reroot => {
                points.extend([q, s[0]]);
                rerooted = true;
            }
        }
    } else {
        points.push(s[0]);
    }
    for &p in &s[1..] {
        let (q, inside) = sdf.closest_point(p);
        if inside {
            depth_m = depth_m.max((q - p).length());
            points.push(q + outward(sdf, p, q, true) * margin);
            moved += 1;
        } else {
            points.push(p);
        }
    }
    Outcome::Kept { points, moved, depth_m, rerooted }
}

/// Cleans `hair` against the bust whose signed distance is `sdf` (see the module docs).
pub fn clean_strands(hair: &Hairstyle, sdf: &MeshSdf, cfg: &CleanConfig) -> (Hairstyle, CleanReport) {
    let outcomes: Vec<Outcome> =
        hair.strands().collect::<Vec<_>>().par_iter().map(|s| clean_one(s, sdf, cfg)).collect();
    let mut out = Hairstyle::new();
    let mut report = CleanReport { strands_in: hair.num_strands(), ..CleanReport::default() };
    for o in outcomes {
        match o {
            Outcome::Kept { points, moved, depth_m, rerooted } => {
                out.push_strand(&points);
                report.points_moved += moved;
                report.max_depth_mm = report.max_depth_mm.max(1000.0 * depth_m);
                report.rerooted += usize::from(rerooted);
            }
            Outcome::Degenerate => report.dropped_degenerate += 1,
            Outcome::OffScalp => report.dropped_off_scalp += 1,
        }
    }
    report.strands_out = out.num_strands();
    (out, report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::{GridSpec, ScalarGrid};
    use crate::marching_cubes::marching_cubes;

    const R: f32 = 0.1;

    fn sphere() -> MeshSdf {
        let field = ScalarGrid::from_fn(GridSpec::covering(Vec3::splat(-0.12), Vec3::splat(0.12), 0.004, 2), |p| {
            p.length() - R
        });
        MeshSdf::new(&marching_cubes(&field, 0.0)).expect("sdf")
    }

    fn line(a: Vec3, b: Vec3, n: usize) -> Vec<Vec3> {
        (0..n).map(|k| a.lerp(b, k as f32 / (n - 1) as f32)).collect()
    }

    #[test]
    fn penetrations_are_pushed_out_and_bad_strands_dropped_or_rerooted() {
        let sdf = sphere();
        let hair = Hairstyle::from_strands([
            // Rooted on the top, then straight through the sphere.
            line(Vec3::new(0.0, R, 0.0), Vec3::new(0.0, -0.15, 0.0), 60),
            // Outside all the way: unchanged.
            line(Vec3::new(0.0, R + 0.001, 0.0), Vec3::new(0.05, 0.2, 0.0), 10),
            // Root 5 cm off the sphere.
            line(Vec3::new(0.15, 0.0, 0.0), Vec3::new(0.2, -0.05, 0.0), 10),
            // Degenerate.
            vec![Vec3::ONE],
        ]);
        let cfg = CleanConfig::default();
        let (out, report) = clean_strands(&hair, &sdf, &cfg);
        assert_eq!((report.strands_in, report.strands_out), (4, 2));
        assert_eq!((report.dropped_off_scalp, report.dropped_degenerate, report.rerooted), (1, 1, 0));
        assert!((report.max_depth_mm - 1000.0 * R).abs() < 5.0, "{}", report.max_depth_mm);
        // Every point but the root at least the margin outside (within the meshing error).
        for s in out.strands() {
            for p in &s[1..] {
                assert!(sdf.signed_distance(*p) >= 0.001 - 1e-4, "{p}: {}", sdf.signed_distance(*p));
            }
        }
        assert_eq!(out.strand(1), hair.strand(1));
        assert!(report.points_moved > 20);

        let (rerooted, r) = clean_strands(&hair, &sdf, &CleanConfig { off_scalp: OffScalp::Reroot, ..cfg });
        assert_eq!((r.strands_out, r.rerooted), (3, 1));
        let s = rerooted.strand(2);
        assert_eq!(s.len(), 11);
        assert!(sdf.signed_distance(s[0]).abs() < 1e-4 && (s[0] - Vec3::new(R, 0.0, 0.0)).length() < 0.003, "{}", s[0]);
    }
}
