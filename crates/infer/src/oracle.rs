//! The oracle field: the field a perfect model would decode, made from ground-truth strands at
//! the same nodes — orientation = the tangent of the nearest point of the densified strands,
//! hair where that point is within the synthesis keep distance (what the model is trained to
//! predict; see `hairtool_synth::uniform`). Reconstructing from it bounds what correction and
//! strand extraction can reach from a correct field. The reconstruction passes a keep distance
//! of at least half a cell diagonal, so that on a grid coarser than twice the keep distance a
//! strand through a cell still marks its nearest node (a 4 mm grid and a 3 mm keep distance
//! would otherwise leave a thin layer of hair with holes no model's smooth field has).

use glam::Vec3;
use hairtool_geometry::grid::GridSpec;
use hairtool_strands::hairstyle::Hairstyle;
use hairtool_synth::densify::densify;
use hairtool_synth::labels::PointTree;
use rayon::prelude::*;

use crate::Field;

/// The oracle field of `truth` (bust frame) at `nodes` of `spec`: strands densified every
/// `step_m`, hair within `keep_m` of a densified point.
pub fn oracle_field(spec: GridSpec, nodes: &[u32], truth: &Hairstyle, step_m: f32, keep_m: f32) -> Field {
    let dense = densify(truth, step_m);
    let points: Vec<[f32; 3]> = dense.positions.iter().map(|p| p.to_array()).collect();
    let tree = PointTree::new(&points);
    let keep2 = keep_m * keep_m;
    let samples = nodes
        .par_iter()
        .map(|&n| {
            let [i, j, k] = spec.unindex(n as usize);
            let p = spec.node_position(i, j, k);
            match tree.nearest(p.to_array()) {
                Some((id, d2)) if d2 <= keep2 => (n, dense.tangent(id as usize), true),
                _ => (n, Vec3::ZERO, false),
            }
        })
        .collect();
    Field::new(spec, samples)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A straight vertical strand: the nodes within the keep distance are hair with the
    /// strand's direction (root → tip, downwards), the others are not.
    #[test]
    fn oracle_of_a_straight_strand() {
        let strand: Vec<Vec3> = (0..50).map(|k| Vec3::new(0.0, 1.8 - k as f32 * 0.002, 0.0)).collect();
        let truth = Hairstyle::from_strands([strand]);
        let spec = GridSpec { origin: Vec3::new(-0.02, 1.68, -0.02), cell_m: 0.004, dims: [11, 34, 11] };
        let nodes: Vec<u32> = (0..spec.len() as u32).collect();
        let field = oracle_field(spec, &nodes, &truth, 0.001, 0.003);
        let mut hair = 0;
        for (s, &n) in field.nodes.iter().enumerate() {
            let [i, j, k] = spec.unindex(n as usize);
            let p = spec.node_position(i, j, k);
            let d = Vec3::new(p.x, 0.0, p.z).length();
            if d < 0.0029 && (1.703..=1.799).contains(&p.y) {
                assert!(field.hair[s], "{p}");
            }
            if field.hair[s] {
                hair += 1;
                assert!(field.orientation[s].dot(-Vec3::Y) > 0.999, "{}", field.orientation[s]);
                assert!(d <= 0.0031, "{p}");
            }
        }
        assert!(hair >= 20, "{hair}");
    }
}
