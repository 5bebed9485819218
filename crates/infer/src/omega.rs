//! Ω (SPEC §4 step 4): the grid nodes where the field is decoded — inside the input mesh,
//! near the scalp roots, not deep inside the bust.
//!
//! Inside tests run coarse to fine: the signed distance at every other node decides the sign of
//! the nodes around it when it is farther from the surface than they are from it; only nodes
//! near the surface are tested themselves. Work is linear in the grid's nodes near the surface
//! plus one eighth of the others.

use glam::Vec3;
use hairtool_geometry::grid::GridSpec;
use hairtool_geometry::sdf::MeshSdf;
use rayon::prelude::*;

/// Per node of `spec`: `sdf(p) < −offset_m`, evaluated coarse to fine (see the module docs).
pub fn nodes_below(spec: &GridSpec, sdf: &MeshSdf, offset_m: f32) -> Vec<bool> {
    let coarse =
        GridSpec { origin: spec.origin, cell_m: spec.cell_m * 2.0, dims: spec.dims.map(|d| d.div_ceil(2) + 1) };
    let coarse_sdf: Vec<f32> = (0..coarse.len())
        .into_par_iter()
        .map(|idx| {
            let [i, j, k] = coarse.unindex(idx);
            sdf.signed_distance(coarse.node_position(i, j, k)) + offset_m
        })
        .collect();
    // A fine node is within √3·cell of its nearest coarse node.
    let reach = spec.cell_m * 3f32.sqrt() * 1.01;
    (0..spec.len())
        .into_par_iter()
        .map(|idx| {
            let [i, j, k] = spec.unindex(idx);
            let c = coarse.index(i.div_ceil(2), j.div_ceil(2), k.div_ceil(2));
            let d = coarse_sdf[c];
            if d.abs() > reach {
                d < 0.0
            } else {
                sdf.signed_distance(spec.node_position(i, j, k)) + offset_m < 0.0
            }
        })
        .collect()
}

/// Ω: the nodes of `spec` inside `input`, plus those within `band_m` of a scalp root (so that
/// every root starts in the field even where the input mesh does not reach the scalp), and
/// not deeper than `bust_margin_m` inside `bust`.
pub fn omega_nodes(
    spec: &GridSpec,
    input: &MeshSdf,
    bust: &MeshSdf,
    bust_margin_m: f32,
    roots: &[Vec3],
    band_m: f32,
) -> Vec<u32> {
    let mut inside = nodes_below(spec, input, 0.0);
    if band_m > 0.0 {
        let r = (band_m / spec.cell_m).ceil() as i64;
        for &p in roots {
            let g = spec.grid_from_world(p).round();
            for dz in -r..=r {
                for dy in -r..=r {
                    for dx in -r..=r {
                        let (i, j, k) = (g.x as i64 + dx, g.y as i64 + dy, g.z as i64 + dz);
                        if i < 0 || j < 0 || k < 0 {
                            continue;
                        }
                        let (i, j, k) = (i as usize, j as usize, k as usize);
                        if i >= spec.dims[0] || j >= spec.dims[1] || k >= spec.dims[2] {
                            continue;
                        }
                        if (spec.node_position(i, j, k) - p).length() <= band_m {
                            inside[spec.index(i, j, k)] = true;
                        }
                    }
                }
            }
        }
    }
    let deep = nodes_below(spec, bust, bust_margin_m);
    (0..spec.len() as u32).filter(|&n| inside[n as usize] && !deep[n as usize]).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use hairtool_geometry::grid::ScalarGrid;
    use hairtool_geometry::marching_cubes::marching_cubes;

    /// Coarse to fine gives exactly the brute-force inside test on every node.
    #[test]
    fn nodes_below_equals_brute_force() {
        let c = Vec3::new(0.01, 1.7, -0.02);
        let field =
            ScalarGrid::from_fn(GridSpec::covering(c - Vec3::splat(0.12), c + Vec3::splat(0.12), 0.006, 2), |p| {
                (p - c).length() - 0.1
            });
        let sphere = marching_cubes(&field, 0.0);
        let sdf = MeshSdf::new(&sphere).expect("sdf");
        let spec = GridSpec::covering(c - Vec3::splat(0.13), c + Vec3::splat(0.13), 0.007, 1);
        for offset in [0.0, 0.01] {
            let fast = nodes_below(&spec, &sdf, offset);
            let brute: Vec<bool> = (0..spec.len())
                .map(|idx| {
                    let [i, j, k] = spec.unindex(idx);
                    sdf.signed_distance(spec.node_position(i, j, k)) + offset < 0.0
                })
                .collect();
            assert_eq!(fast, brute, "offset {offset}");
            assert!(fast.iter().filter(|&&b| b).count() > 1000);
        }
    }
}
