//! Hair mesh (SPEC section 2, step 3): the solid hair volume `M_hair` from the dense points.
//!
//! Like the reference (`synth_peer.py`): an occupancy grid of the dense points (voxel
//! `floor((p − lo) / voxel)` with `lo = min − pad · voxel`, `pad = 4` voxels, more when the
//! closing needs it), morphological closing with the 6-neighbourhood, hole filling, then
//! marching cubes of `0.5 − occupancy` at iso 0 (occupancy 0.5). The mesh is closed, manifold
//! and outward by construction of [`marching_cubes`]; it is checked anyway.
//!
//! One difference from the peer: a voxel's value sits at its **centre**,
//! `lo + (i + ½) · voxel`, where the peer (scikit-image on the bare array) puts it at the
//! corner `lo + i · voxel`, half a voxel (1.5 mm by default) off the points. Counts and
//! volumes are the same either way.

use glam::Vec3;
use hairtool_geometry::marching_cubes::marching_cubes;
use hairtool_geometry::morphology::VoxelGrid;
use hairtool_geometry::spatial::finite_bounds;
use hairtool_geometry::topology::{is_closed_manifold_outward, TopologyReport};
use hairtool_geometry::Mesh;
use rayon::prelude::*;

/// Most voxels an occupancy grid may have (marching cubes then needs about 16 bytes each).
pub const MAX_VOXELS: usize = 64 << 20;

/// Empty voxels kept around the points (the peer's 4).
pub const MIN_PAD_VOXELS: usize = 4;

/// Why no hair mesh could be made.
#[derive(Debug, thiserror::Error)]
pub enum HairMeshError {
    /// There are no points.
    #[error("there are no dense hair points: the hairstyle has no strand with a length after cleaning")]
    NoPoints,
    /// A point is NaN or infinite.
    #[error("dense point {index} is not finite ({point:?}): drop non-finite strands before densifying")]
    NonFinite { index: usize, point: [f32; 3] },
    /// The voxel size is not a positive length.
    #[error("the occupancy voxel must be a positive length, not {voxel_m} m (occupancy_voxel_mm)")]
    BadVoxel { voxel_m: f32 },
    /// The grid would be too large.
    #[error(
        "the occupancy grid would have {dims:?} voxels, more than {MAX_VOXELS}: the hair spans {extent_m:?} m; \
         check the frame / units of the strands or use a larger occupancy_voxel_mm"
    )]
    TooLarge { dims: [usize; 3], extent_m: [f32; 3] },
    /// Marching cubes gave a surface that is not closed, manifold and outward (a bug).
    #[error(
        "the hair surface from marching cubes is not closed, manifold and outward (please report this): {summary}"
    )]
    BadMesh { summary: String },
}

/// The occupancy grid of `dense`: voxels of side `voxel_m` that contain a point, with at least
/// `pad_voxels` empty voxels on every side. Voxel `i` along an axis spans
/// `[lo + i · voxel, lo + (i + 1) · voxel)` with `lo = min − pad_voxels · voxel`.
pub fn point_occupancy(dense: &[Vec3], voxel_m: f32, pad_voxels: usize) -> Result<VoxelGrid, HairMeshError> {
    if !(voxel_m.is_finite() && voxel_m > 0.0) {
        return Err(HairMeshError::BadVoxel { voxel_m });
    }
    if dense.is_empty() {
        return Err(HairMeshError::NoPoints);
    }
    // The index of a bad point is looked for only when there is one.
    let Some((min, max)) = finite_bounds(dense) else {
        let index = dense.iter().position(|p| !p.is_finite()).unwrap_or(0);
        return Err(HairMeshError::NonFinite { index, point: dense[index].to_array() });
    };
    let pad = pad_voxels as f32 * voxel_m;
    let lo = min - Vec3::splat(pad);
    let top = ((max - lo) / voxel_m).floor();
    let dims = top.to_array().map(|t| t as usize + pad_voxels + 1);
    if dims.iter().try_fold(1usize, |a, &d| a.checked_mul(d)).is_none_or(|n| n > MAX_VOXELS) {
        return Err(HairMeshError::TooLarge { dims, extent_m: (max - min).to_array() });
    }
    let origin = lo + Vec3::splat(0.5 * voxel_m);
    // Chunks fill grids of their own (a bit per voxel: small), OR-ed together.
    let grid = dense
        .par_chunks(1 << 18)
        .map(|chunk| {
            let mut g = VoxelGrid::new(origin, voxel_m, dims);
            for p in chunk {
                let v = (*p - lo) / voxel_m;
                // `as usize` truncates: the floor of a non-negative value (no libm `floorf`
                // call per coordinate on baseline x86-64). Clamped: rounding can put a point a
                // hair outside the padded range.
                let at = |c: f32, a: usize| (c.max(0.0) as usize).min(dims[a] - 1);
                g.set(at(v.x, 0), at(v.y, 1), at(v.z, 2), true);
            }
            g
        })
        .reduce_with(|mut a, b| {
            a.union_with(&b);
            a
        })
        .unwrap_or_else(|| VoxelGrid::new(origin, voxel_m, dims));
    Ok(grid)
}

/// The solid hair volume: `closing_voxels` iterations of closing (6-neighbourhood), then the
/// enclosed holes filled.
pub fn solidify(occupancy: &VoxelGrid, closing_voxels: usize) -> VoxelGrid {
    occupancy.close(closing_voxels).fill_holes()
}

/// `M_hair` with the voxel grid its marching cubes ran on (what [`crate::union`] needs to cut
/// it along grid planes).
#[derive(Debug, Clone)]
pub struct HairSurface {
    /// The closed, manifold, outward surface.
    pub mesh: Mesh,
    /// The solid voxels, cropped to one empty voxel around them; marching cubes of its
    /// [`VoxelGrid::to_field`] at iso 0 gave `mesh`.
    pub grid: VoxelGrid,
}

/// The closed surface of a solid voxel set (marching cubes at occupancy 0.5), checked closed,
/// manifold and outward; vertices in world coordinates.
pub fn solid_surface(solid: &VoxelGrid) -> Result<Mesh, HairMeshError> {
    solid_surface_with_grid(solid).map(|s| s.mesh)
}

/// [`solid_surface`] and the grid it was extracted from.
pub fn solid_surface_with_grid(solid: &VoxelGrid) -> Result<HairSurface, HairMeshError> {
    let Some((lo, hi)) = solid.occupied_bounds() else { return Err(HairMeshError::NoPoints) };
    // One empty voxel around the set is all marching cubes needs; less grid, less work.
    let tight = solid.cropped(lo.map(|v| v.saturating_sub(1)), hi.map(|v| v + 1));
    let tight = if lo.contains(&0) || (0..3).any(|a| hi[a] + 1 >= solid.dims()[a]) { tight.padded(1) } else { tight };
    let mesh = marching_cubes(&tight.to_field(), 0.0);
    if is_closed_manifold_outward(&mesh) {
        return Ok(HairSurface { mesh, grid: tight });
    }
    let report = TopologyReport::of(&mesh);
    if !(report.is_closed() && report.is_manifold() && report.is_oriented_outward()) {
        return Err(HairMeshError::BadMesh { summary: report.summary() });
    }
    Ok(HairSurface { mesh, grid: tight })
}

/// `M_hair`: the closed, manifold, outward surface of the hair volume of `dense` (see the
/// module docs), with voxels of `voxel_m` and `closing_voxels` iterations of closing.
pub fn hair_mesh(dense: &[Vec3], voxel_m: f32, closing_voxels: usize) -> Result<Mesh, HairMeshError> {
    hair_surface(dense, voxel_m, closing_voxels).map(|s| s.mesh)
}

/// [`hair_mesh`] with its voxel grid.
pub fn hair_surface(dense: &[Vec3], voxel_m: f32, closing_voxels: usize) -> Result<HairSurface, HairMeshError> {
    let pad = MIN_PAD_VOXELS.max(closing_voxels + 1);
    let occupancy = point_occupancy(dense, voxel_m, pad)?;
    solid_surface_with_grid(&solidify(&occupancy, closing_voxels))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    /// A cubic lattice of points `step` apart, kept where `keep` holds.
    fn lattice(r: f32, step: f32, keep: impl Fn(Vec3) -> bool) -> Vec<Vec3> {
        let n = (r / step).ceil() as i32;
        let mut out = Vec::new();
        for k in -n..=n {
            for j in -n..=n {
                for i in -n..=n {
                    let p = Vec3::new(i as f32, j as f32, k as f32) * step + Vec3::new(0.0, 1.7, 0.0);
                    if keep(p - Vec3::new(0.0, 1.7, 0.0)) {
                        out.push(p);
                    }
                }
            }
        }
        out
    }

    #[test]
    fn a_solid_ball_of_points_gives_a_closed_mesh_of_the_ball_volume() {
        let r = 0.05f32;
        let pts = lattice(r, 0.001, |p| p.length() <= r);
        let m = hair_mesh(&pts, 0.003, 2).unwrap();
        let rep = TopologyReport::of(&m);
        assert!(rep.is_closed() && rep.is_manifold() && rep.is_oriented_outward(), "{}", rep.summary());
        assert_eq!(rep.components.len(), 1);
        // Occupied voxels reach past the points by half a voxel on average, and the surface
        // passes half-way to the next voxel centre: the ball of radius r + voxel / 2.
        let want = 4.0 / 3.0 * PI * (r as f64 + 0.0015).powi(3);
        assert!((m.signed_volume() / want - 1.0).abs() < 0.03, "volume {} vs {want}", m.signed_volume());
        // World coordinates: centred on the ball within half a voxel.
        let (lo, hi) = m.bounds().unwrap();
        let c = (lo + hi) * 0.5;
        assert!((c - Vec3::new(0.0, 1.7, 0.0)).length() < 0.0015, "centre {c}");
        // Along an axis the surface lies 0 to 1 voxel past the extreme point, by alignment.
        let e = hi - lo;
        assert!(e.cmpge(Vec3::splat(2.0 * r)).all() && e.cmple(Vec3::splat(2.0 * r + 0.006)).all(), "extent {e}");
    }

    #[test]
    fn a_shell_of_points_is_filled_to_a_solid() {
        // Points only on a sphere: without hole filling the mesh would have an inner surface
        // and the volume of a thin shell.
        let r = 0.05f32;
        let pts = lattice(r, 0.001, |p| (p.length() - r).abs() < 0.001);
        let m = hair_mesh(&pts, 0.003, 2).unwrap();
        let rep = TopologyReport::of(&m);
        assert_eq!(rep.components.len(), 1, "{}", rep.summary());
        // The shell's outer radius r + 1 mm, plus half a voxel (see the solid ball).
        let want = 4.0 / 3.0 * PI * (r as f64 + 0.001 + 0.0015).powi(3);
        assert!((m.signed_volume() / want - 1.0).abs() < 0.03, "volume {} vs {want}", m.signed_volume());
    }

    #[test]
    fn closing_joins_two_sheets_a_voxel_apart() {
        // Two parallel sheets of points 7.5 mm (2.5 voxels) apart, so a gap of one or two
        // voxels between their voxels whatever the rounding at the first sheet (which sits on
        // a voxel boundary, since the grid starts at the smallest point): separate without
        // closing, one solid with it.
        let sheet = |x: f32| {
            (0..60).flat_map(move |i| (0..60).map(move |k| Vec3::new(x, 1.6 + i as f32 * 0.0005, k as f32 * 0.0005)))
        };
        let pts: Vec<Vec3> = sheet(0.0).chain(sheet(0.0075)).collect();
        let open = hair_mesh(&pts, 0.003, 0).unwrap();
        assert_eq!(TopologyReport::of(&open).components.len(), 2);
        let closed = hair_mesh(&pts, 0.003, 1).unwrap();
        assert_eq!(TopologyReport::of(&closed).components.len(), 1);
    }

    #[test]
    fn bad_inputs_are_errors() {
        assert!(matches!(hair_mesh(&[], 0.003, 2), Err(HairMeshError::NoPoints)));
        let e = hair_mesh(&[Vec3::ZERO, Vec3::new(f32::NAN, 0.0, 0.0)], 0.003, 2).unwrap_err();
        assert!(matches!(e, HairMeshError::NonFinite { index: 1, .. }), "{e}");
        assert!(matches!(hair_mesh(&[Vec3::ZERO], 0.0, 2), Err(HairMeshError::BadVoxel { .. })));
        assert!(matches!(hair_mesh(&[Vec3::ZERO], f32::NAN, 2), Err(HairMeshError::BadVoxel { .. })));
        // Millimetres read as metres: a 1.7 km tall head.
        let e = hair_mesh(&[Vec3::ZERO, Vec3::new(100.0, 1700.0, 100.0)], 0.003, 2).unwrap_err();
        assert!(matches!(e, HairMeshError::TooLarge { .. }), "{e}");
        assert!(e.to_string().contains("units"), "{e}");
        // One point is a valid (tiny) hair volume.
        let one = hair_mesh(&[Vec3::ZERO], 0.003, 2).unwrap();
        assert!(one.signed_volume() > 0.0);
    }

    #[test]
    fn wavy_10k_face_count_is_the_peers() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/bench/wavy_10k.data");
        if !path.is_file() {
            eprintln!("notice: {} is missing, skipping", path.display());
            return;
        }
        let (hair, _) = hairtool_strands::read_strands(&path, &Default::default()).unwrap();
        let dense = crate::densify::densify(&hair, 0.001);
        let m = hair_mesh(&dense.positions, 0.003, 2).unwrap();
        // synth_peer.py: skimage marching cubes of the same grid gives 653 898 faces.
        let peer = 653_898f64;
        let faces = m.faces.len() as f64;
        eprintln!("wavy_10k: {} dense points, hair mesh {} faces (peer {peer})", dense.len(), m.faces.len());
        assert!((faces / peer - 1.0).abs() < 0.05, "{faces} faces vs the peer's {peer}");
    }
}
