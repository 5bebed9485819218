//! Synthetic scenes in the bust frame, for tests, examples and smoke checks: an ellipsoidal
//! "head" (a subdivided icosahedron) and a hairstyle of helical strands growing from its
//! scalp. Deterministic, no randomness.

use glam::Vec3;
use hairtool_geometry::Mesh;
use hairtool_strands::Hairstyle;

/// Centre of the synthetic head, roughly that of the USC bust's head.
pub const HEAD_CENTRE: Vec3 = Vec3::new(0.0, 1.72, 0.01);
/// Semi-axes of the synthetic head (metres).
pub const HEAD_RADII: Vec3 = Vec3::new(0.08, 0.10, 0.095);

/// A unit icosphere: the icosahedron subdivided `subdivisions` times, projected to the unit
/// sphere; faces counter-clockwise seen from outside.
pub fn unit_icosphere(subdivisions: u32) -> Mesh {
    let t = (1.0 + 5f32.sqrt()) / 2.0;
    let mut vertices: Vec<Vec3> = [
        (-1.0, t, 0.0),
        (1.0, t, 0.0),
        (-1.0, -t, 0.0),
        (1.0, -t, 0.0),
        (0.0, -1.0, t),
        (0.0, 1.0, t),
        (0.0, -1.0, -t),
        (0.0, 1.0, -t),
        (t, 0.0, -1.0),
        (t, 0.0, 1.0),
        (-t, 0.0, -1.0),
        (-t, 0.0, 1.0),
    ]
    .iter()
    .map(|&(x, y, z)| Vec3::new(x, y, z).normalize())
    .collect();
    let mut faces: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..subdivisions {
        let mut midpoint = std::collections::HashMap::new();
        let mut mid = |a: u32, b: u32, vertices: &mut Vec<Vec3>| -> u32 {
            *midpoint.entry((a.min(b), a.max(b))).or_insert_with(|| {
                vertices.push(((vertices[a as usize] + vertices[b as usize]) * 0.5).normalize());
                vertices.len() as u32 - 1
            })
        };
        let mut next = Vec::with_capacity(faces.len() * 4);
        for [a, b, c] in faces {
            let ab = mid(a, b, &mut vertices);
            let bc = mid(b, c, &mut vertices);
            let ca = mid(c, a, &mut vertices);
            next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        faces = next;
    }
    Mesh::new(vertices, faces)
}

/// The synthetic head: an ellipsoid with [`HEAD_RADII`] at [`HEAD_CENTRE`].
pub fn head_mesh(subdivisions: u32) -> Mesh {
    let mut mesh = unit_icosphere(subdivisions);
    for v in &mut mesh.vertices {
        *v = HEAD_CENTRE + *v * HEAD_RADII;
    }
    mesh
}

/// Point on the head's surface in unit-sphere direction `n`, and the outward normal there.
fn head_surface(n: Vec3) -> (Vec3, Vec3) {
    let p = HEAD_CENTRE + n * HEAD_RADII;
    let normal = (n / HEAD_RADII).normalize();
    (p, normal)
}

/// `strands` helical strands of `points` points each, rooted on the top and back of
/// [`head_mesh`] (Fibonacci-distributed roots, the face region left bare), growing out and
/// then down and slightly backwards (−z) in a helix while staying outside the head.
/// Root → tip.
pub fn helix_hairstyle(strands: usize, points: usize) -> Hairstyle {
    let mut hair = Hairstyle::with_capacity(strands, strands * points);
    let golden = std::f32::consts::PI * (3.0 - 5f32.sqrt());
    let points = points.max(2);
    let mut made = 0;
    let mut k = 0usize;
    // Fibonacci sphere over many candidates; keep those on the scalp.
    let candidates = strands * 4 + 16;
    while made < strands && k < candidates * 4 {
        let i = k % candidates;
        k += 1;
        let y = 1.0 - 2.0 * (i as f32 + 0.5) / candidates as f32;
        let r = (1.0 - y * y).sqrt();
        let phi = golden * i as f32;
        let n = Vec3::new(r * phi.cos(), y, r * phi.sin());
        let on_scalp = n.y > 0.05 && n.z < 0.45 - 0.4 * n.y;
        if !on_scalp {
            continue;
        }
        let (root, normal) = head_surface(n);
        let length = 0.18 + 0.06 * ((i as f32 * 0.61).sin() * 0.5 + 0.5);
        let phase = i as f32 * 1.7;
        let turns = 3.0;
        let radius = 0.008;
        let mut strand = Vec::with_capacity(points);
        let mut prev = root;
        for j in 0..points {
            let t = j as f32 / (points - 1) as f32;
            // Out along the normal, then falling under gravity.
            let rise = 0.02 * (1.0 - (-t * 12.0).exp());
            let fall = length * t * t.sqrt();
            let mut axis = root + normal * rise - Vec3::new(0.0, 1.0, 0.3) * fall;
            // Keep the axis outside the head (scaled-space push).
            let rel = (axis - HEAD_CENTRE) / HEAD_RADII;
            if rel.length() < 1.12 {
                axis = HEAD_CENTRE + rel.normalize() * 1.12 * HEAD_RADII;
            }
            let angle = phase + turns * std::f32::consts::TAU * t;
            let amplitude = radius * t.min(0.15) / 0.15;
            let p = axis + Vec3::new(angle.cos(), 0.0, angle.sin()) * amplitude;
            // Avoid repeated points (zero-length segments).
            if j == 0 || p.distance(prev) > 1e-6 {
                strand.push(p);
                prev = p;
            }
        }
        hair.push_strand(&strand);
        made += 1;
    }
    hair
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn icosphere_is_closed_and_outward() {
        let m = unit_icosphere(2);
        assert_eq!(m.faces.len(), 20 * 16);
        assert_eq!(m.vertices.len(), 10 * 16 + 2);
        let v = m.signed_volume();
        assert!((v - 4.0 / 3.0 * std::f64::consts::PI).abs() < 0.15, "{v}");
    }

    #[test]
    fn helix_strands_stay_outside_the_head() {
        let hair = helix_hairstyle(50, 40);
        assert_eq!(hair.num_strands(), 50);
        for s in hair.strands() {
            assert!(s.len() >= 2);
            for p in &s[1..] {
                let rel = (*p - HEAD_CENTRE) / HEAD_RADII;
                assert!(rel.length() > 0.99, "{p}");
            }
        }
    }
}
