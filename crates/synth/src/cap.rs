//! The caps of the split union ([`crate::union`]): the part of one block face inside the hair
//! solid, in few triangles that still meet the marching-cubes surface and the neighbouring caps
//! edge to edge.
//!
//! A block face is `nu × nv` grid squares. Its cap region is the union of what the
//! marching-cubes face rule keeps of each square: the square's inside corners, cut at the
//! midpoints of the sides whose ends differ (the two inside corners of a saddle square stay
//! apart). Fanning that square by square (what the caps were first) gives two triangles per
//! full square, about as many cap faces as hair faces went into manifold3d. Instead,
//! [`face_loops`] traces the region's boundary — the marching-cubes segments and the parts of
//! the face's border inside the solid — and keeps every point of it but the grid nodes on the
//! border between two straight pieces. Those nodes are the only points a neighbouring cap could
//! share beyond the side midpoints and the face corners, and it drops them by the same rule:
//! the occupancy along a block edge is the same for every face that contains it. The
//! marching-cubes faces meet a cap only at side midpoints, which are all kept. So the caps
//! still meet everything edge to edge. [`triangulate`] then ear-clips the loops (holes joined
//! to their outer loop by a bridge first) and checks the result: every triangle positive, every
//! inner edge shared by two triangles in opposite directions, every loop edge used once, which
//! makes the triangles tile the region exactly.
//!
//! Coordinates are doubled lattice units on the face, exact in `i64`: grid node `(i, j)` of the
//! face is `(2i, 2j)`; the midpoint of a square side has one odd coordinate.

/// A point of a face's lattice (doubled units, see the module docs).
pub type Lat = [i64; 2];

/// Most squares along a side of a face.
pub const MAX_SIDE: usize = 16;

/// Twice the signed area of triangle `abc` (positive counter-clockwise).
#[inline]
fn orient(a: Lat, b: Lat, c: Lat) -> i64 {
    (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
}

/// Whether `p` lies on the closed segment `ab`.
fn on_segment(p: Lat, a: Lat, b: Lat) -> bool {
    orient(a, b, p) == 0
        && a[0].min(b[0]) <= p[0]
        && p[0] <= a[0].max(b[0])
        && a[1].min(b[1]) <= p[1]
        && p[1] <= a[1].max(b[1])
}

/// Whether the closed segments `ab` and `cd` meet.
fn segments_meet(a: Lat, b: Lat, c: Lat, d: Lat) -> bool {
    let (o1, o2, o3, o4) = (orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b));
    if o1.signum() * o2.signum() < 0 && o3.signum() * o4.signum() < 0 {
        return true;
    }
    on_segment(c, a, b) || on_segment(d, a, b) || on_segment(a, c, d) || on_segment(b, c, d)
}

/// Whether the edge `ef` keeps segment `st` from being a diagonal or a bridge: they meet
/// anywhere but at a shared endpoint (an edge lying on the segment blocks it too).
fn blocks(s: Lat, t: Lat, e: Lat, f: Lat) -> bool {
    let shared = |p: Lat| p == s || p == t;
    match (shared(e), shared(f)) {
        (false, false) => segments_meet(s, t, e, f),
        // Touching only at the shared end is fine; overlapping along the segment is not.
        (true, false) => on_segment(f, s, t) || on_segment(if e == s { t } else { s }, e, f),
        (false, true) => on_segment(e, s, t) || on_segment(if f == s { t } else { s }, e, f),
        (true, true) => true,
    }
}

/// The winding number of the closed polygons `loops` around `p`, or `None` when `p` lies on
/// one of their edges. Coordinates of `p` are in the loops' units times two (so that midpoints
/// of lattice segments are integers).
fn winding2(p: Lat, loops: &[&[Lat]]) -> Option<i64> {
    let mut w = 0;
    for l in loops {
        for k in 0..l.len() {
            let (a, b) = (l[k].map(|x| 2 * x), l[(k + 1) % l.len()].map(|x| 2 * x));
            if on_segment(p, a, b) {
                return None;
            }
            if a[1] <= p[1] {
                if b[1] > p[1] && orient(a, b, p) > 0 {
                    w += 1;
                }
            } else if b[1] <= p[1] && orient(a, b, p) < 0 {
                w -= 1;
            }
        }
    }
    Some(w)
}

/// Whether the open segment `st` runs inside the region bounded by `loops` without touching
/// their edges or vertices (its ends may be loop vertices).
fn inside_segment(s: Lat, t: Lat, loops: &[&[Lat]]) -> bool {
    for l in loops {
        for k in 0..l.len() {
            if blocks(s, t, l[k], l[(k + 1) % l.len()]) {
                return false;
            }
        }
    }
    winding2([s[0] + t[0], s[1] + t[1]], loops).is_some_and(|w| w != 0)
}

/// Twice the signed area of a closed polygon.
fn area2(l: &[Lat]) -> i64 {
    (0..l.len()).map(|k| orient([0, 0], l[k], l[(k + 1) % l.len()])).sum()
}

/// The polygons the face rule keeps of the square with lowest node `o`, given which of its
/// corners `(0,0), (1,0), (1,1), (0,1)` (in that cyclic order) are inside: counter-clockwise,
/// each as up to 6 points and a length.
fn square_polygons(o: Lat, inside: [bool; 4]) -> ([([Lat; 6], usize); 2], usize) {
    let corner = |k: usize| {
        let d = [[0, 0], [2, 0], [2, 2], [0, 2]][k];
        [o[0] + d[0], o[1] + d[1]]
    };
    let side = |k: usize| {
        let (a, b) = (corner(k), corner((k + 1) % 4));
        [(a[0] + b[0]) / 2, (a[1] + b[1]) / 2]
    };
    let crossing = |k: usize| inside[k] != inside[(k + 1) % 4];
    let mut out = [([[0; 2]; 6], 0usize); 2];
    if (0..4).all(crossing) {
        // A saddle: the two inside corners apart, one triangle around each.
        let mut n = 0;
        for k in (0..4).filter(|&k| inside[k]) {
            out[n] = ([side((k + 3) % 4), corner(k), side(k), [0; 2], [0; 2], [0; 2]], 3);
            n += 1;
        }
        return (out, n);
    }
    if !inside.iter().any(|&x| x) {
        return (out, 0);
    }
    let (poly, len) = &mut out[0];
    for (k, &corner_inside) in inside.iter().enumerate() {
        if corner_inside {
            poly[*len] = corner(k);
            *len += 1;
        }
        if crossing(k) {
            poly[*len] = side(k);
            *len += 1;
        }
    }
    (out, 1)
}

/// Whether a lattice point is a side midpoint (a marching-cubes vertex).
#[inline]
fn is_midpoint(p: Lat) -> bool {
    (p[0] & 1) != (p[1] & 1)
}

/// The boundary loops of the cap region of an `nu × nv` face whose grid node `(i, j)` is inside
/// the solid when `inside(i, j)`: counter-clockwise around the region, clockwise around holes,
/// without the grid nodes between two straight pieces of the border (see the module docs).
/// Empty when no node is inside.
pub fn face_loops(nu: usize, nv: usize, inside: impl Fn(usize, usize) -> bool) -> Result<Vec<Vec<Lat>>, String> {
    if nu == 0 || nv == 0 || nu > MAX_SIDE || nv > MAX_SIDE {
        return Err(format!("a cap face of {nu} × {nv} squares"));
    }
    let (wu, wv) = (2 * nu + 1, 2 * nv + 1);
    let (lu, lv) = (2 * nu as i64, 2 * nv as i64);
    let id = |p: Lat| p[0] as usize * wv + p[1] as usize;
    let at = |q: usize| [(q / wv) as i64, (q % wv) as i64];
    let flags: Vec<bool> = (0..(nu + 1) * (nv + 1)).map(|q| inside(q / (nv + 1), q % (nv + 1))).collect();
    let node = |i: usize, j: usize| flags[i * (nv + 1) + j];
    let on_border =
        |a: Lat, b: Lat| (a[0] == b[0] && (a[0] == 0 || a[0] == lu)) || (a[1] == b[1] && (a[1] == 0 || a[1] == lv));
    const NONE: u32 = u32::MAX;
    let mut next = vec![NONE; wu * wv];
    for i in 0..nu {
        for j in 0..nv {
            let corners = [node(i, j), node(i + 1, j), node(i + 1, j + 1), node(i, j + 1)];
            let (polys, n) = square_polygons([2 * i as i64, 2 * j as i64], corners);
            for (poly, len) in &polys[..n] {
                for k in 0..*len {
                    let (a, b) = (poly[k], poly[(k + 1) % len]);
                    // Marching-cubes segments and border pieces bound the region; sides
                    // between two squares of the face are inside it.
                    if (is_midpoint(a) && is_midpoint(b)) || on_border(a, b) {
                        let slot = &mut next[id(a)];
                        if *slot != NONE {
                            return Err(format!("two cap boundary edges leave lattice point {a:?}"));
                        }
                        *slot = id(b) as u32;
                    }
                }
            }
        }
    }
    let corner = |p: Lat| (p[0] == 0 || p[0] == lu) && (p[1] == 0 || p[1] == lv);
    let mut seen = vec![false; wu * wv];
    let mut loops = Vec::new();
    for start in 0..wu * wv {
        if next[start] == NONE || seen[start] {
            continue;
        }
        let mut full = Vec::new();
        let mut q = start;
        loop {
            seen[q] = true;
            full.push(at(q));
            q = next[q] as usize;
            if q == start {
                break;
            }
            if next[q] == NONE || seen[q] {
                return Err(format!("the cap boundary does not close at lattice point {:?}", at(q)));
            }
        }
        let n = full.len();
        let kept: Vec<Lat> = (0..n)
            .filter(|&k| {
                let (prev, p, succ) = (full[(k + n - 1) % n], full[k], full[(k + 1) % n]);
                let node = p[0] % 2 == 0 && p[1] % 2 == 0;
                !(node && !corner(p) && orient(prev, p, succ) == 0)
            })
            .map(|k| full[k])
            .collect();
        loops.push(kept);
    }
    Ok(loops)
}

/// Joins `hole` (clockwise) to `poly` (the outer loop, counter-clockwise, maybe holding earlier
/// holes already) by the shortest bridge that runs inside the region; `rest` are the holes not
/// joined yet.
fn bridge(poly: &[Lat], hole: &[Lat], rest: &[&[Lat]]) -> Option<Vec<Lat>> {
    let mut all: Vec<&[Lat]> = vec![poly, hole];
    all.extend_from_slice(rest);
    let mut best: Option<(i64, usize, usize)> = None;
    for (i, &p) in poly.iter().enumerate() {
        for (j, &h) in hole.iter().enumerate() {
            let d2 = (p[0] - h[0]).pow(2) + (p[1] - h[1]).pow(2);
            if best.is_some_and(|b| b.0 <= d2) || d2 == 0 {
                continue;
            }
            if inside_segment(p, h, &all) {
                best = Some((d2, i, j));
            }
        }
    }
    let (_, i, j) = best?;
    let mut out = Vec::with_capacity(poly.len() + hole.len() + 2);
    out.extend_from_slice(&poly[..=i]);
    out.extend_from_slice(&hole[j..]);
    out.extend_from_slice(&hole[..=j]);
    out.push(poly[i]);
    out.extend_from_slice(&poly[i + 1..]);
    Some(out)
}

/// Ear clipping of a (weakly) simple counter-clockwise polygon.
fn ear_clip(mut poly: Vec<Lat>, out: &mut Vec<[Lat; 3]>) -> Option<()> {
    while poly.len() > 3 {
        let n = poly.len();
        let ear = (0..n).find(|&k| {
            let (a, b, c) = (poly[(k + n - 1) % n], poly[k], poly[(k + 1) % n]);
            if orient(a, b, c) <= 0 {
                return false;
            }
            // No other vertex in the closed triangle, and the diagonal `ac` inside.
            let empty = poly.iter().all(|&v| {
                v == a || v == b || v == c || !(orient(a, b, v) >= 0 && orient(b, c, v) >= 0 && orient(c, a, v) >= 0)
            });
            empty && inside_segment(a, c, &[&poly])
        })?;
        out.push([poly[(ear + n - 1) % n], poly[ear], poly[(ear + 1) % n]]);
        poly.remove(ear);
    }
    (poly.len() == 3 && orient(poly[0], poly[1], poly[2]) > 0).then(|| out.push([poly[0], poly[1], poly[2]]))
}

/// Whether `tris` tile the region bounded by `loops` exactly (see the module docs).
fn tiles(tris: &[[Lat; 3]], loops: &[Vec<Lat>]) -> bool {
    if tris.iter().any(|t| orient(t[0], t[1], t[2]) <= 0) {
        return false;
    }
    let mut edges: Vec<(Lat, Lat)> = tris.iter().flat_map(|t| (0..3).map(move |k| (t[k], t[(k + 1) % 3]))).collect();
    edges.sort_unstable();
    if edges.windows(2).any(|w| w[0] == w[1]) {
        return false;
    }
    let mut boundary: Vec<(Lat, Lat)> =
        loops.iter().flat_map(|l| (0..l.len()).map(move |k| (l[k], l[(k + 1) % l.len()]))).collect();
    boundary.sort_unstable();
    let has = |v: &[(Lat, Lat)], e: (Lat, Lat)| v.binary_search(&e).is_ok();
    // Every loop edge once, never backwards; every other edge with its twin.
    boundary.iter().all(|&e| has(&edges, e) && !has(&edges, (e.1, e.0)))
        && edges.iter().all(|&e| has(&boundary, e) || (has(&edges, (e.1, e.0)) && !has(&boundary, (e.1, e.0))))
}

/// Triangles (counter-clockwise) tiling the region bounded by `loops` ([`face_loops`]), using
/// only loop points.
pub fn triangulate(loops: &[Vec<Lat>]) -> Result<Vec<[Lat; 3]>, String> {
    let areas: Vec<i64> = loops.iter().map(|l| area2(l)).collect();
    if areas.contains(&0) {
        return Err("a cap boundary loop without area".into());
    }
    let outer: Vec<usize> = (0..loops.len()).filter(|&k| areas[k] > 0).collect();
    let mut holes_of: Vec<Vec<usize>> = vec![Vec::new(); loops.len()];
    for h in (0..loops.len()).filter(|&k| areas[k] < 0) {
        // The smallest outer loop around the hole (loops never touch, so any hole point tells).
        let p = loops[h][0].map(|x| 2 * x);
        let host = outer
            .iter()
            .copied()
            .filter(|&o| winding2(p, &[&loops[o]]).is_some_and(|w| w != 0))
            .min_by_key(|&o| areas[o])
            .ok_or("a hole of a cap lies in no outer loop")?;
        holes_of[host].push(h);
    }
    let mut tris = Vec::new();
    for &o in &outer {
        let mut poly = loops[o].clone();
        let holes = &holes_of[o];
        for (k, &h) in holes.iter().enumerate() {
            let rest: Vec<&[Lat]> = holes[k + 1..].iter().map(|&r| loops[r].as_slice()).collect();
            poly = bridge(&poly, &loops[h], &rest).ok_or("no bridge to a hole of a cap")?;
        }
        ear_clip(poly, &mut tris).ok_or("a cap loop could not be ear-clipped")?;
    }
    if !tiles(&tris, loops) {
        return Err("the cap triangles do not tile the cap".into());
    }
    Ok(tris)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Twice the area the face rule keeps, square by square (the old caps), in doubled units.
    fn square_area2(nu: usize, nv: usize, inside: &impl Fn(usize, usize) -> bool) -> i64 {
        let mut sum = 0;
        for i in 0..nu {
            for j in 0..nv {
                let c = [inside(i, j), inside(i + 1, j), inside(i + 1, j + 1), inside(i, j + 1)];
                let (polys, n) = square_polygons([2 * i as i64, 2 * j as i64], c);
                sum += polys[..n].iter().map(|(p, len)| area2(&p[..*len])).sum::<i64>();
            }
        }
        sum
    }

    fn check(nu: usize, nv: usize, inside: impl Fn(usize, usize) -> bool) -> (usize, usize) {
        let loops = face_loops(nu, nv, &inside).unwrap();
        let tris = triangulate(&loops).unwrap();
        let area: i64 = tris.iter().map(|t| orient(t[0], t[1], t[2])).sum();
        assert_eq!(area, square_area2(nu, nv, &inside), "{nu}×{nv}");
        let (lu, lv) = (2 * nu as i64, 2 * nv as i64);
        for p in tris.iter().flatten() {
            // Only midpoints and face corners.
            let corner = (p[0] == 0 || p[0] == lu) && (p[1] == 0 || p[1] == lv);
            assert!(is_midpoint(*p) || corner, "{p:?} in a {nu}×{nv} cap");
        }
        // Every midpoint of the region's boundary is used.
        for l in &loops {
            for p in l {
                assert!(tris.iter().flatten().any(|q| q == p));
            }
        }
        (tris.len(), loops.iter().filter(|l| area2(l) < 0).count())
    }

    #[test]
    fn full_faces_take_two_triangles() {
        assert_eq!(check(4, 4, |_, _| true), (2, 0));
        assert_eq!(check(3, 2, |_, _| true), (2, 0));
        assert!(face_loops(4, 4, |_, _| false).unwrap().is_empty());
    }

    #[test]
    fn holes_and_islands_tile_exactly() {
        // A ring of inside nodes around an outside node: one hole.
        let (_, holes) = check(4, 4, |i, j| !(i == 2 && j == 2));
        assert_eq!(holes, 1);
        // Two holes, and a ring around a hole around an inside island.
        let (_, holes) = check(4, 4, |i, j| !((i, j) == (1, 1) || (i, j) == (3, 3)));
        assert_eq!(holes, 2);
        let ring = |i: usize, j: usize| {
            let r = (i as i64 - 2).abs().max((j as i64 - 2).abs());
            r != 1
        };
        let (_, holes) = check(4, 4, ring);
        assert_eq!(holes, 1);
    }

    #[test]
    fn random_faces_tile_exactly_with_few_triangles() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let (mut ours, mut per_square, mut holes) = (0, 0, 0);
        for round in 0..4000 {
            let (nu, nv) = (rng.random_range(1..=5), rng.random_range(1..=5));
            let density = [0.3, 0.6, 0.9][round % 3];
            let flags: Vec<bool> = (0..(nu + 1) * (nv + 1)).map(|_| rng.random::<f64>() < density).collect();
            let inside = |i: usize, j: usize| flags[i * (nv + 1) + j];
            let (n, h) = check(nu, nv, inside);
            ours += n;
            holes += h;
            for i in 0..nu {
                for j in 0..nv {
                    let c = [inside(i, j), inside(i + 1, j), inside(i + 1, j + 1), inside(i, j + 1)];
                    let (polys, k) = square_polygons([0, 0], c);
                    per_square += polys[..k].iter().map(|(_, len)| len - 2).sum::<usize>();
                }
            }
        }
        assert!(holes > 50, "only {holes} holes drawn");
        assert!(ours * 2 < per_square, "{ours} triangles against {per_square} square by square");
    }

    #[test]
    fn a_tiling_check_rejects_overlaps_and_gaps() {
        let square = vec![vec![[0, 0], [2, 0], [2, 2], [0, 2]]];
        assert!(tiles(&[[[0, 0], [2, 0], [2, 2]], [[0, 0], [2, 2], [0, 2]]], &square));
        // One triangle short, one twice, one flipped.
        assert!(!tiles(&[[[0, 0], [2, 0], [2, 2]]], &square));
        assert!(!tiles(&[[[0, 0], [2, 0], [2, 2]], [[0, 0], [2, 0], [2, 2]], [[0, 0], [2, 2], [0, 2]]], &square));
        assert!(!tiles(&[[[0, 0], [2, 2], [2, 0]], [[0, 0], [2, 2], [0, 2]]], &square));
    }
}
