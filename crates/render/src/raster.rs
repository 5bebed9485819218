//! Rasterisation with a z-buffer: triangles into a pixel → face map, and line segments of a
//! given pixel width (strands).
//!
//! # Conventions
//!
//! - Pixels follow [`crate::camera`]: pixel `(x, y)` is sampled once, at its centre
//!   `(x + 0.5, y + 0.5)`; buffers are row-major, index `y · width + x`, row 0 at the top.
//! - **Triangles** cover a pixel when its centre is strictly inside, or exactly on an edge that
//!   is a *top* or *left* edge (the Direct3D / OpenGL top-left fill rule). Edge functions are
//!   evaluated in `f64` with the two end points in a canonical order, so two triangles that
//!   share an edge never both cover, nor both miss, a pixel centre on it: a closed mesh has
//!   no cracks and no double coverage. Both windings are drawn (no back-face culling).
//! - **Depth** is camera-space z ([`crate::camera`]); a fragment is kept when it is strictly
//!   nearer than what the buffer holds, so at equal depth the primitive drawn first wins
//!   (lower face or segment index). Perspective depth and barycentrics are
//!   perspective-correct (1/z is interpolated linearly in the image); perspective geometry is
//!   clipped at [`PERSPECTIVE_NEAR_M`].
//! - **Segments** cover the pixels whose centres lie within `line_width_px / 2` of the
//!   projected segment (a capsule: round caps, so the segments of a polyline join without
//!   gaps). A width of at least 1 px leaves no gaps along a line. The depth of a covered pixel
//!   is the segment's depth at the closest point (perspective-correct).
//! - Work is split into bands of rows processed in parallel; results do not depend on the
//!   number of threads.

use glam::{DVec2, Vec2, Vec3};
use hairtool_geometry::Mesh;
use rayon::prelude::*;

use crate::camera::{Camera, Projection, PERSPECTIVE_NEAR_M};
use crate::error::RenderError;
use crate::mask::Mask;

/// Face id of a pixel that no face covers.
pub const NO_FACE: u32 = u32::MAX;
/// Segment id of a pixel that no segment covers.
pub const NO_SEGMENT: u32 = u32::MAX;

/// Rows per parallel work unit.
const BAND_ROWS: usize = 16;

/// A pixel → face map with its z-buffer.
#[derive(Debug, Clone, PartialEq)]
pub struct FaceMap {
    pub width: u32,
    pub height: u32,
    /// Camera-space depth of the visible surface; `f32::INFINITY` where empty.
    pub depth: Vec<f32>,
    /// Index of the visible face; [`NO_FACE`] where empty.
    pub face: Vec<u32>,
    /// Perspective-correct barycentric weights, at the pixel centre, of the visible face's
    /// three corners (in the order of `mesh.faces[f]`); zeros where empty. The hit point is
    /// `Σ weight_i · corner_i` ([`FaceMap::hit_point`]).
    pub barycentric: Vec<[f32; 3]>,
}

impl FaceMap {
    /// An empty map (infinite depth, no faces).
    pub fn new(width: u32, height: u32) -> Self {
        let n = width as usize * height as usize;
        Self { width, height, depth: vec![f32::INFINITY; n], face: vec![NO_FACE; n], barycentric: vec![[0.0; 3]; n] }
    }

    /// Buffer index of pixel `(x, y)`.
    pub fn index(&self, x: u32, y: u32) -> usize {
        y as usize * self.width as usize + x as usize
    }

    /// The face visible at pixel `(x, y)`, if any (and if the pixel is inside the map).
    pub fn face_at(&self, x: u32, y: u32) -> Option<u32> {
        if x >= self.width || y >= self.height {
            return None;
        }
        Some(self.face[self.index(x, y)]).filter(|&f| f != NO_FACE)
    }

    /// The depth of the visible surface at pixel `(x, y)`, if any.
    pub fn depth_at(&self, x: u32, y: u32) -> Option<f32> {
        self.face_at(x, y).map(|_| self.depth[self.index(x, y)])
    }

    /// The 3D point of `mesh` seen at the centre of pixel `(x, y)` (world frame), from the
    /// stored barycentrics. `mesh` must be the mesh the map was rendered from.
    pub fn hit_point(&self, mesh: &Mesh, x: u32, y: u32) -> Option<Vec3> {
        let f = self.face_at(x, y)?;
        let corners = mesh.faces.get(f as usize)?;
        let b = self.barycentric[self.index(x, y)];
        let mut p = Vec3::ZERO;
        for (w, &v) in b.iter().zip(corners) {
            p += *w * *mesh.vertices.get(v as usize)?;
        }
        Some(p)
    }

    /// Pixels covered by some face.
    pub fn mask(&self) -> Mask {
        Mask::from_fn(self.width, self.height, |x, y| self.face[self.index(x, y)] != NO_FACE)
    }

    /// Number of covered pixels.
    pub fn covered_pixels(&self) -> usize {
        self.face.iter().filter(|&&f| f != NO_FACE).count()
    }
}

/// A pixel → segment map with its z-buffer, for line rendering.
#[derive(Debug, Clone, PartialEq)]
pub struct LineMap {
    pub width: u32,
    pub height: u32,
    /// Depth of the nearest fragment so far (segments or a pre-filled occluder);
    /// `f32::INFINITY` where empty.
    pub depth: Vec<f32>,
    /// Index of the visible segment; [`NO_SEGMENT`] where no segment is visible.
    pub segment: Vec<u32>,
}

impl LineMap {
    /// An empty map.
    pub fn new(width: u32, height: u32) -> Self {
        let n = width as usize * height as usize;
        Self { width, height, depth: vec![f32::INFINITY; n], segment: vec![NO_SEGMENT; n] }
    }

    /// An empty map whose z-buffer starts from an occluder's depth (for example the bust's
    /// [`FaceMap`]): segments behind it stay hidden.
    pub fn with_occluder(occluder: &FaceMap) -> Self {
        Self {
            width: occluder.width,
            height: occluder.height,
            depth: occluder.depth.clone(),
            segment: vec![NO_SEGMENT; occluder.depth.len()],
        }
    }

    /// The segment visible at pixel `(x, y)`, if any.
    pub fn segment_at(&self, x: u32, y: u32) -> Option<u32> {
        if x >= self.width || y >= self.height {
            return None;
        }
        Some(self.segment[y as usize * self.width as usize + x as usize]).filter(|&s| s != NO_SEGMENT)
    }

    /// Pixels where a segment is visible.
    pub fn mask(&self) -> Mask {
        Mask::from_fn(self.width, self.height, |x, y| {
            self.segment[y as usize * self.width as usize + x as usize] != NO_SEGMENT
        })
    }
}

/// Checks that every face index of `mesh` names an existing vertex.
pub fn validate_mesh(mesh: &Mesh) -> Result<(), RenderError> {
    let n = mesh.vertices.len();
    for (face, corners) in mesh.faces.iter().enumerate() {
        if let Some(&vertex) = corners.iter().find(|&&v| v as usize >= n) {
            return Err(RenderError::InvalidMesh { face, vertex, num_vertices: n });
        }
    }
    Ok(())
}

/// Rasterises `mesh` under `camera` into a fresh pixel → face map.
pub fn render_face_map(mesh: &Mesh, camera: &Camera) -> Result<FaceMap, RenderError> {
    let mut map = FaceMap::new(camera.width, camera.height);
    rasterize_mesh(mesh, camera, &mut map)?;
    Ok(map)
}

/// Rasterises `mesh` into an existing map, depth-tested against its content. Face ids are
/// indices into `mesh.faces`.
pub fn rasterize_mesh(mesh: &Mesh, camera: &Camera, map: &mut FaceMap) -> Result<(), RenderError> {
    check_size(camera, map.width, map.height, "face map")?;
    validate_mesh(mesh)?;
    let camera_points: Vec<Vec3> = mesh.vertices.par_iter().map(|&p| camera.to_camera(p)).collect();
    let perspective = camera.projection.is_perspective();

    // Triangle setup (near clipping, projection), in face order.
    let setups: Vec<TriangleSetup> = mesh
        .faces
        .par_iter()
        .enumerate()
        .flat_map_iter(|(f, corners)| {
            let c = corners.map(|v| camera_points[v as usize]);
            setup_face(camera, f as u32, c)
        })
        .collect();

    let width = map.width as usize;
    let height = map.height as usize;
    let bins = bin_by_band(height, setups.iter().map(|s| (s.rows.0, s.rows.1)));
    let band_len = BAND_ROWS * width;
    map.depth
        .par_chunks_mut(band_len)
        .zip(map.face.par_chunks_mut(band_len))
        .zip(map.barycentric.par_chunks_mut(band_len))
        .zip(bins.par_iter())
        .enumerate()
        .for_each(|(band, (((depth, face), bary), bin))| {
            let y0 = band * BAND_ROWS;
            let y1 = (y0 + BAND_ROWS).min(height);
            for &t in bin {
                let s = &setups[t as usize];
                for y in s.rows.0.max(y0)..=s.rows.1.min(y1 - 1) {
                    let row = (y - y0) * width;
                    for x in s.cols.0..=s.cols.1 {
                        let Some((z, b)) = s.sample(DVec2::new(x as f64 + 0.5, y as f64 + 0.5), perspective) else {
                            continue;
                        };
                        let i = row + x;
                        if z < depth[i] {
                            depth[i] = z;
                            face[i] = s.face;
                            bary[i] = b;
                        }
                    }
                }
            }
        });
    Ok(())
}

/// A clipped, projected triangle ready for scan conversion.
struct TriangleSetup {
    face: u32,
    /// Screen positions (pixels).
    screen: [DVec2; 3],
    /// Camera-space depths.
    depth: [f32; 3],
    /// Barycentric weights of each corner with respect to the original face.
    bary: [[f32; 3]; 3],
    /// Edge `k` is the edge opposite corner `k`: `(from, to)` indices in canonical order,
    /// and the sign that turns the canonical edge function into the oriented one.
    edges: [(usize, usize, f64); 3],
    /// Whether a pixel centre exactly on edge `k` is covered (top-left rule).
    include_ties: [bool; 3],
    /// Twice the (oriented, positive) area.
    area2: f64,
    rows: (usize, usize),
    cols: (usize, usize),
}

impl TriangleSetup {
    /// Depth and perspective-correct barycentrics at `p`, when `p` is covered.
    fn sample(&self, p: DVec2, perspective: bool) -> Option<(f32, [f32; 3])> {
        let mut lambda = [0.0f64; 3];
        for ((l, &(a, b, sign)), &ties) in lambda.iter_mut().zip(&self.edges).zip(&self.include_ties) {
            let (a, b) = (self.screen[a], self.screen[b]);
            let e = sign * ((b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x));
            if e < 0.0 || (e == 0.0 && !ties) {
                return None;
            }
            *l = e / self.area2;
        }
        let (z, w) = if perspective {
            let w: [f64; 3] = std::array::from_fn(|k| lambda[k] / self.depth[k] as f64);
            let inv_z = w[0] + w[1] + w[2];
            if inv_z <= 0.0 {
                return None;
            }
            (1.0 / inv_z, w.map(|wk| wk / inv_z))
        } else {
            (lambda.iter().zip(self.depth).map(|(l, d)| l * d as f64).sum(), lambda)
        };
        let mut b = [0.0f32; 3];
        for (wk, corner) in w.iter().zip(&self.bary) {
            for (bj, cj) in b.iter_mut().zip(corner) {
                *bj += (wk * *cj as f64) as f32;
            }
        }
        Some((z as f32, b))
    }
}

/// Clips face `f` (camera-space corners) and returns its screen triangles (0, 1 or 2).
fn setup_face(camera: &Camera, f: u32, corners: [Vec3; 3]) -> Vec<TriangleSetup> {
    const UNIT: [[f32; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    if !corners.iter().all(|c| c.is_finite()) {
        return Vec::new();
    }
    let mut poly: Vec<(Vec3, [f32; 3])> = corners.iter().copied().zip(UNIT).collect();
    if camera.projection.is_perspective() {
        poly = clip_near(&poly);
        if poly.len() < 3 {
            return Vec::new();
        }
    }
    let projected: Option<Vec<(Vec2, f32, [f32; 3])>> =
        poly.iter().map(|(c, b)| camera.project_camera_point(*c).map(|(px, z)| (px, z, *b))).collect();
    let Some(projected) = projected else { return Vec::new() };
    (1..projected.len() - 1)
        .filter_map(|i| triangle_setup(camera, f, [projected[0], projected[i], projected[i + 1]]))
        .collect()
}

/// Sutherland–Hodgman clip of a convex polygon against `z >= PERSPECTIVE_NEAR_M`.
fn clip_near(poly: &[(Vec3, [f32; 3])]) -> Vec<(Vec3, [f32; 3])> {
    let near = PERSPECTIVE_NEAR_M;
    if poly.iter().all(|(c, _)| c.z >= near) {
        return poly.to_vec();
    }
    let mut out = Vec::with_capacity(poly.len() + 1);
    for i in 0..poly.len() {
        let (a, ba) = poly[i];
        let (b, bb) = poly[(i + 1) % poly.len()];
        let (ina, inb) = (a.z >= near, b.z >= near);
        if ina {
            out.push((a, ba));
        }
        if ina != inb {
            let t = (near - a.z) / (b.z - a.z);
            let mut p = a.lerp(b, t);
            p.z = near;
            let bary = std::array::from_fn(|j| ba[j] + t * (bb[j] - ba[j]));
            out.push((p, bary));
        }
    }
    out
}

fn triangle_setup(camera: &Camera, face: u32, v: [(Vec2, f32, [f32; 3]); 3]) -> Option<TriangleSetup> {
    let screen = v.map(|(p, _, _)| DVec2::new(p.x as f64, p.y as f64));
    let area = (screen[1] - screen[0]).perp_dot(screen[2] - screen[0]);
    if area == 0.0 || !area.is_finite() {
        return None;
    }
    let orientation = area.signum();
    let mut edges = [(0, 0, 0.0); 3];
    let mut include_ties = [false; 3];
    for k in 0..3 {
        // Edge opposite corner k, traversed k+1 → k+2.
        let (a, b) = ((k + 1) % 3, (k + 2) % 3);
        let (pa, pb) = (screen[a], screen[b]);
        let canonical = (pa.x, pa.y) < (pb.x, pb.y);
        edges[k] = if canonical { (a, b, orientation) } else { (b, a, -orientation) };
        // Direction of the edge once the triangle is oriented with a positive area.
        let d = (pb - pa) * orientation;
        include_ties[k] = (d.y == 0.0 && d.x > 0.0) || d.y < 0.0;
    }
    let (w, h) = (camera.width as f64, camera.height as f64);
    let lo = screen[0].min(screen[1]).min(screen[2]);
    let hi = screen[0].max(screen[1]).max(screen[2]);
    // Pixel i is sampled at i + 0.5.
    let first = |m: f64| (m - 0.5).ceil().max(0.0);
    let last_x = (hi.x - 0.5).floor().min(w - 1.0);
    let last_y = (hi.y - 0.5).floor().min(h - 1.0);
    let (x0, y0) = (first(lo.x), first(lo.y));
    if last_x < x0 || last_y < y0 {
        return None;
    }
    Some(TriangleSetup {
        face,
        screen,
        depth: v.map(|(_, z, _)| z),
        bary: v.map(|(_, _, b)| b),
        edges,
        include_ties,
        area2: area.abs(),
        rows: (y0 as usize, last_y as usize),
        cols: (x0 as usize, last_x as usize),
    })
}

/// For each band of [`BAND_ROWS`] rows, the primitives whose (inclusive) row range meets it,
/// in primitive order.
fn bin_by_band(height: usize, rows: impl Iterator<Item = (usize, usize)>) -> Vec<Vec<u32>> {
    let bands = height.div_ceil(BAND_ROWS);
    let mut bins = vec![Vec::new(); bands];
    for (i, (r0, r1)) in rows.enumerate() {
        if r0 > r1 || r0 >= height {
            continue;
        }
        for bin in &mut bins[r0 / BAND_ROWS..=(r1.min(height - 1)) / BAND_ROWS] {
            bin.push(i as u32);
        }
    }
    bins
}

fn check_size(camera: &Camera, width: u32, height: u32, what: &str) -> Result<(), RenderError> {
    if (camera.width, camera.height) != (width, height) {
        return Err(RenderError::SizeMismatch {
            what: what.into(),
            expected: (camera.width, camera.height),
            found: (width, height),
        });
    }
    Ok(())
}

/// A segment projected to the image.
#[derive(Debug, Clone, Copy)]
struct ScreenSegment {
    a: Vec2,
    b: Vec2,
    za: f32,
    zb: f32,
    rows: (usize, usize),
    cols: (usize, usize),
}

/// Projects (and near-clips) a world segment; `None` when nothing of it can be in the image.
fn project_segment(camera: &Camera, seg: [Vec3; 2], half_width: f32) -> Option<ScreenSegment> {
    let mut a = camera.to_camera(seg[0]);
    let mut b = camera.to_camera(seg[1]);
    if !(a.is_finite() && b.is_finite()) {
        return None;
    }
    if let Projection::Perspective { .. } = camera.projection {
        let near = PERSPECTIVE_NEAR_M;
        match (a.z >= near, b.z >= near) {
            (false, false) => return None,
            (true, false) => b = a.lerp(b, (near - a.z) / (b.z - a.z)),
            (false, true) => a = b.lerp(a, (near - b.z) / (a.z - b.z)),
            (true, true) => {}
        }
        a.z = a.z.max(near);
        b.z = b.z.max(near);
    }
    let (pa, za) = camera.project_camera_point(a)?;
    let (pb, zb) = camera.project_camera_point(b)?;
    let lo = pa.min(pb) - half_width;
    let hi = pa.max(pb) + half_width;
    let (w, h) = (camera.width as f32, camera.height as f32);
    let x0 = (lo.x - 0.5).ceil().max(0.0);
    let y0 = (lo.y - 0.5).ceil().max(0.0);
    let x1 = (hi.x - 0.5).floor().min(w - 1.0);
    let y1 = (hi.y - 0.5).floor().min(h - 1.0);
    if !(x1 >= x0 && y1 >= y0) {
        return None;
    }
    Some(ScreenSegment { a: pa, b: pb, za, zb, rows: (y0 as usize, y1 as usize), cols: (x0 as usize, x1 as usize) })
}

/// Rasterises world-space segments `[a, b]` as capsules `line_width_px` wide into `map`,
/// depth-tested against its content. Segment ids are indices into `segments`.
pub fn rasterize_segments(
    camera: &Camera,
    segments: &[[Vec3; 2]],
    line_width_px: f32,
    map: &mut LineMap,
) -> Result<(), RenderError> {
    check_size(camera, map.width, map.height, "line map")?;
    if !(line_width_px.is_finite() && line_width_px > 0.0) {
        return Err(RenderError::InvalidRequest(format!("line width {line_width_px} px must be positive")));
    }
    let half = 0.5 * line_width_px;
    let perspective = camera.projection.is_perspective();
    let projected: Vec<Option<ScreenSegment>> =
        segments.par_iter().map(|s| project_segment(camera, *s, half)).collect();
    let width = map.width as usize;
    let height = map.height as usize;
    let bins = bin_by_band(height, projected.iter().map(|s| s.map_or((1, 0), |s| s.rows)));
    let band_len = BAND_ROWS * width;
    let r2 = half * half;
    map.depth
        .par_chunks_mut(band_len)
        .zip(map.segment.par_chunks_mut(band_len))
        .zip(bins.par_iter())
        .enumerate()
        .for_each(|(band, ((depth, ids), bin))| {
            let y0 = band * BAND_ROWS;
            let y1 = (y0 + BAND_ROWS).min(height);
            for &id in bin {
                let Some(s) = projected[id as usize] else { continue };
                let d = s.b - s.a;
                let len2 = d.length_squared();
                for y in s.rows.0.max(y0)..=s.rows.1.min(y1 - 1) {
                    let row = (y - y0) * width;
                    for x in s.cols.0..=s.cols.1 {
                        let p = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
                        let t = if len2 > 0.0 { ((p - s.a).dot(d) / len2).clamp(0.0, 1.0) } else { 0.0 };
                        if (p - (s.a + d * t)).length_squared() > r2 {
                            continue;
                        }
                        let z =
                            if perspective { 1.0 / ((1.0 - t) / s.za + t / s.zb) } else { s.za + t * (s.zb - s.za) };
                        let i = row + x;
                        if z < depth[i] {
                            depth[i] = z;
                            ids[i] = id;
                        }
                    }
                }
            }
        });
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Affine3A;

    /// Orthographic front camera, 1 px = 1 mm, image centre at world (0, 0).
    fn ortho(width: u32, height: u32) -> Camera {
        Camera::look_at(
            Vec3::new(0.0, 0.0, 1.0),
            Vec3::ZERO,
            Vec3::Y,
            width,
            height,
            Projection::Orthographic {
                pixels_per_metre_x: 1000.0,
                pixels_per_metre_y: 1000.0,
                cx: width as f32 / 2.0,
                cy: height as f32 / 2.0,
            },
        )
        .unwrap()
    }

    fn square(half: f32, z: f32) -> Mesh {
        Mesh::new(
            vec![
                Vec3::new(-half, -half, z),
                Vec3::new(half, -half, z),
                Vec3::new(half, half, z),
                Vec3::new(-half, half, z),
            ],
            vec![[0, 1, 2], [0, 2, 3]],
        )
    }

    #[test]
    fn square_covers_expected_pixels_without_cracks_or_overlap() {
        // 20 mm square → 20 × 20 px exactly (edges on pixel boundaries).
        let map = render_face_map(&square(0.010, 0.0), &ortho(64, 48)).unwrap();
        assert_eq!(map.covered_pixels(), 400);
        // Shifted by a fraction of a pixel and of an odd size: ±one edge row.
        let mut mesh = square(0.0103, 0.0);
        mesh.vertices.iter_mut().for_each(|v| *v += Vec3::new(0.00037, -0.00021, 0.0));
        let map = render_face_map(&mesh, &ortho(64, 48)).unwrap();
        let expected = 20.6f32 * 20.6;
        assert!((map.covered_pixels() as f32 - expected).abs() <= 2.0 * 21.0, "{}", map.covered_pixels());

        // A fan of thin triangles around a centre covers each pixel of the disc exactly once:
        // count coverage per triangle and compare with the union.
        let n = 37;
        let mut vertices = vec![Vec3::new(0.0003, 0.0001, 0.0)];
        for i in 0..n {
            let a = i as f32 / n as f32 * std::f32::consts::TAU;
            vertices.push(Vec3::new(0.015 * a.cos(), 0.015 * a.sin(), 0.0));
        }
        let faces: Vec<[u32; 3]> = (0..n).map(|i| [0, 1 + i, 1 + (i + 1) % n]).collect();
        let fan = Mesh::new(vertices.clone(), faces.clone());
        let union = render_face_map(&fan, &ortho(40, 40)).unwrap().covered_pixels();
        let sum: usize = faces
            .iter()
            .map(|f| render_face_map(&Mesh::new(vertices.clone(), vec![*f]), &ortho(40, 40)).unwrap().covered_pixels())
            .sum();
        assert_eq!(sum, union, "shared edges must be covered exactly once");
    }

    #[test]
    fn edges_through_pixel_centres_follow_the_top_left_rule() {
        // Pixel units: world (x, y) lands at pixel (x, y). A grid of quads with corners on
        // pixel centres, split along alternating diagonals: many centres lie exactly on edges.
        let camera = Camera::new(
            20,
            20,
            Projection::Orthographic { pixels_per_metre_x: 1.0, pixels_per_metre_y: 1.0, cx: 0.0, cy: 0.0 },
            Affine3A::IDENTITY,
        )
        .unwrap();
        let n = 6u32;
        let cell = 2.0;
        let mut vertices = Vec::new();
        for j in 0..=n {
            for i in 0..=n {
                vertices.push(Vec3::new(3.5 + cell * i as f32, 2.5 + cell * j as f32, 1.0));
            }
        }
        let id = |i: u32, j: u32| j * (n + 1) + i;
        let mut faces = Vec::new();
        for j in 0..n {
            for i in 0..n {
                let (a, b, c, d) = (id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
                if (i + j) % 2 == 0 {
                    faces.extend([[a, b, c], [a, c, d]]);
                } else {
                    faces.extend([[a, b, d], [b, c, d]]);
                }
            }
        }
        let mesh = Mesh::new(vertices.clone(), faces.clone());
        let map = render_face_map(&mesh, &camera).unwrap();
        // Centres x ∈ {3.5 .. 15.5}, y ∈ {2.5 .. 14.5}: right and bottom edges excluded.
        assert_eq!(map.covered_pixels(), 12 * 12);
        assert_eq!(map.face_at(3, 2).map(|_| ()), Some(()));
        assert_eq!(map.face_at(15, 8), None);
        assert_eq!(map.face_at(8, 14), None);
        let sum: usize = faces
            .iter()
            .map(|f| render_face_map(&Mesh::new(vertices.clone(), vec![*f]), &camera).unwrap().covered_pixels())
            .sum();
        assert_eq!(sum, 12 * 12, "every centre on a shared edge is covered exactly once");
    }

    #[test]
    fn nearer_triangle_wins_regardless_of_draw_order() {
        let near = square(0.005, 0.1); // nearer to the camera at z = 1 (depth 0.9)
        let far = square(0.010, 0.0); // depth 1.0
        for order in [[0, 1], [1, 0]] {
            let parts = [&near, &far];
            let mut vertices = Vec::new();
            let mut faces = Vec::new();
            for &k in &order {
                let base = vertices.len() as u32;
                vertices.extend_from_slice(&parts[k].vertices);
                faces.extend(parts[k].faces.iter().map(|f| f.map(|v| v + base)));
            }
            let mesh = Mesh::new(vertices, faces);
            let map = render_face_map(&mesh, &ortho(64, 48)).unwrap();
            let near_faces = if order[0] == 0 { [0, 1] } else { [2, 3] };
            let centre = map.face_at(32, 24).unwrap();
            assert!(near_faces.contains(&centre), "order {order:?}: face {centre}");
            assert!((map.depth_at(32, 24).unwrap() - 0.9).abs() < 1e-6);
            let ring = map.face_at(32 + 8, 24).unwrap();
            assert!(!near_faces.contains(&ring));
            assert!((map.depth_at(40, 24).unwrap() - 1.0).abs() < 1e-6);
        }
    }

    #[test]
    fn face_ids_and_barycentrics_name_the_right_face_and_point() {
        let mesh = square(0.010, 0.0);
        let camera = ortho(64, 48);
        let map = render_face_map(&mesh, &camera).unwrap();
        // Face 0 = (0,1,2) is the lower-right half (below the diagonal y = x in world),
        // face 1 the upper-left half. Image y points down.
        assert_eq!(map.face_at(32 + 5, 24 + 5), Some(0)); // world (+5, −5) mm
        assert_eq!(map.face_at(32 - 5, 24 - 5), Some(1)); // world (−5, +5) mm
        assert_eq!(map.face_at(2, 2), None);
        for (x, y) in [(37, 29), (27, 19), (41, 15)] {
            let hit = map.hit_point(&mesh, x, y).unwrap();
            let expected = camera.unproject(Vec2::new(x as f32 + 0.5, y as f32 + 0.5), map.depth_at(x, y).unwrap());
            assert!((hit - expected).length() < 1e-6, "{hit} vs {expected}");
        }
    }

    #[test]
    fn perspective_depth_and_barycentrics_are_perspective_correct() {
        // A slanted triangle: the hit point at each pixel must lie on the pixel's ray.
        let camera =
            Camera::new(64, 64, Projection::Perspective { fx: 60.0, fy: 60.0, cx: 32.0, cy: 32.0 }, Affine3A::IDENTITY)
                .unwrap();
        let mesh = Mesh::new(
            vec![Vec3::new(-1.0, -1.0, 1.0), Vec3::new(1.5, -0.5, 4.0), Vec3::new(-0.5, 1.5, 2.5)],
            vec![[0, 1, 2]],
        );
        let map = render_face_map(&mesh, &camera).unwrap();
        assert!(map.covered_pixels() > 200);
        let n = (mesh.vertices[1] - mesh.vertices[0]).cross(mesh.vertices[2] - mesh.vertices[0]);
        for y in 0..64 {
            for x in 0..64 {
                let Some(hit) = map.hit_point(&mesh, x, y) else { continue };
                let z = map.depth_at(x, y).unwrap();
                let on_ray = camera.unproject(Vec2::new(x as f32 + 0.5, y as f32 + 0.5), z);
                assert!((hit - on_ray).length() < 1e-4, "{hit} vs {on_ray}");
                assert!((hit - mesh.vertices[0]).dot(n).abs() < 1e-4);
            }
        }
    }

    #[test]
    fn near_plane_clipping_keeps_the_visible_part() {
        let camera =
            Camera::new(32, 32, Projection::Perspective { fx: 16.0, fy: 16.0, cx: 16.0, cy: 16.0 }, Affine3A::IDENTITY)
                .unwrap();
        // A floor triangle running from behind the camera to far ahead.
        let mesh = Mesh::new(
            vec![Vec3::new(-1.0, 0.5, -1.0), Vec3::new(1.0, 0.5, -1.0), Vec3::new(0.0, 0.5, 10.0)],
            vec![[0, 1, 2]],
        );
        let map = render_face_map(&mesh, &camera).unwrap();
        assert!(map.covered_pixels() > 0);
        assert!(map.depth.iter().all(|&d| d == f32::INFINITY || d >= PERSPECTIVE_NEAR_M));
        // Nothing above the horizon (y < cy) on a floor below the eye.
        for y in 0..16 {
            for x in 0..32 {
                assert_eq!(map.face_at(x, y), None);
            }
        }
    }

    #[test]
    fn invalid_face_index_is_an_error() {
        let mesh = Mesh::new(vec![Vec3::ZERO; 3], vec![[0, 1, 3]]);
        let err = render_face_map(&mesh, &ortho(8, 8)).unwrap_err();
        assert!(err.to_string().contains("vertex 3"), "{err}");
    }

    #[test]
    fn segments_have_width_depth_and_occlusion() {
        let camera = ortho(64, 48);
        // Horizontal segment at world y = 0.25 mm → image row 23 (centre 23.5), x from 10 to 50 px.
        let seg = [Vec3::new(-0.022, 0.0005, 0.2), Vec3::new(0.018, 0.0005, 0.0)];
        let mut map = LineMap::new(64, 48);
        rasterize_segments(&camera, &[seg], 1.0, &mut map).unwrap();
        let rows: Vec<u32> = (0..48).filter(|&y| map.segment_at(30, y).is_some()).collect();
        assert_eq!(rows, vec![23]);
        let mut map3 = LineMap::new(64, 48);
        rasterize_segments(&camera, &[seg], 3.0, &mut map3).unwrap();
        let rows: Vec<u32> = (0..48).filter(|&y| map3.segment_at(30, y).is_some()).collect();
        assert_eq!(rows, vec![22, 23, 24]);
        // Depth interpolates linearly from 0.8 (left end) to 1.0 (right end).
        let i = 23 * 64 + 30;
        let t = (30.5 - 10.0) / 40.0;
        assert!((map.depth[i] - (0.8 + 0.2 * t)).abs() < 1e-5, "{}", map.depth[i]);

        // Occluded by a nearer square, whichever way round.
        let occluder = render_face_map(&square(0.005, 0.5), &camera).unwrap();
        let mut map = LineMap::with_occluder(&occluder);
        rasterize_segments(&camera, &[seg], 1.0, &mut map).unwrap();
        assert_eq!(map.segment_at(32, 23), None);
        assert_eq!(map.segment_at(20, 23), Some(0));
        // A nearer segment crossing the first wins at the crossing, regardless of order.
        let cross = [Vec3::new(0.0, -0.01, 0.5), Vec3::new(0.0, 0.01, 0.5)];
        for segs in [[seg, cross], [cross, seg]] {
            let mut map = LineMap::new(64, 48);
            rasterize_segments(&camera, &segs, 1.0, &mut map).unwrap();
            let winner = map.segment_at(32, 23).unwrap() as usize;
            assert_eq!(segs[winner], cross);
        }
    }
}
