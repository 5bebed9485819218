//! Mesh fitting (SPEC §4 step 1): the similarity transform that maps an LRM mesh into the
//! template bust frame (USC-HairSalon, metres).
//!
//! The input is a head + hair (+ shoulders) mesh; its hair differs from the template's bald
//! bust, its body does not (much). So everything is measured on the template's **body
//! region**: its surface below `region_below_height_fraction` of its height (neck,
//! shoulders, chin) and the face (in front of `face_front_depth_fraction` of its depth, below
//! `face_below_height_fraction` of its height), without the flat cut at the bottom of a bust.
//! Points sampled there are mapped into the input and paired with their closest points on
//! the input surface; where the input has no such body, the pairs are long and trimmed away.
//!
//! **Hair only adds volume.** The input is body ∪ hair: where hair covers the body (long or
//! curly hair over the shoulders, the neck, the back of the head: 30–60 % of the region), the
//! body's surface is gone and its points lie *inside* the input, their closest points on the
//! hair; a body point can never lie *outside* the input. So the fit is asymmetric: a region
//! point deeper than `hidden_mm` inside the input counts as covered (it steers no ICP step
//! and costs at most `hidden_mm`), one outside it costs up to twice `inlier_mm`. Symmetric
//! costs lock onto the hair volume: a template shrunk to half its size finds surface
//! everywhere among curls, and 30 % trimming cannot drop 50 % covered points.
//!
//! 1. **Start.** With landmarks: [`ransac_similarity`] on the landmark pairs (minimal
//!    samples of 3, [`umeyama`] fits, refit on the inliers; the paper's coarse alignment).
//!    Without: a global search on a coarse *signed* distance grid of the input (64 cells
//!    along its longest side; inside = the cells no path of empty cells joins to the border):
//!    every combination of 15 start rotations (covering ±`max_rotation_deg` about any axis),
//!    9 scales around the ratio of RMS radii (so millimetres, centimetres and metres all
//!    work, and hair or shoulders that make the input larger) and a lattice of positions
//!    over the input's bounds, refined to every grid node around the best, is scored by the
//!    mean asymmetric cost of 200 region points (truncated at `inlier_mm` inside, three times
//!    that outside, and never below 0.3 grid cells, so that a shrunk template gains nothing
//!    from the grid's coarseness); the best poses start short ICPs, the lowest asymmetric
//!    costs are refined.
//! 2. **Region-aware ICP** (paper: "ICP on the body below the head", + landmarks): trimmed
//!    ICP of the region points onto the input, each iteration dropping the points hidden
//!    under the input's surface and the `trim_fraction` longest pairs (graduated: the depth
//!    that counts as hidden starts at twice `inlier_mm`, so that a start still off keeps the
//!    body points it has pushed under the surface, and shrinks to `hidden_mm`), and updating
//!    a similarity: point-to-plane by default (a Gauss-Newton step on the distances to the
//!    tangent planes: converges in a few iterations, from 45° away), or point-to-point by
//!    [`umeyama`] as in the paper ([`IcpMetric`]). Landmark pairs enter as point-to-point
//!    terms with `landmark_weight`.
//! 3. The template → input estimate is inverted: the result maps input → template. A fit
//!    with a trimmed RMS above `max_rms_mm`, with less than `min_overlap_fraction` of the
//!    region on or under the input's surface, or with less than `min_exposed_fraction` on it
//!    (a template sunk into a blob is "covered" everywhere) is a [`FitError::PoorFit`], which
//!    carries the report for callers that go on anyway.
//!
//! Distances in the report and the thresholds of [`FitConfig`] are in the template frame
//! (metres, reported in millimetres), whatever the input's unit. Far-away junk in the input
//! (a floor, a stray piece) widens its bounds and coarsens the search grid: crop it first.

use std::fmt;

use glam::{Affine3A, DQuat, DVec3, Mat3, Mat4, Quat, Vec3};
use hairtool_geometry::bust::sample_roots;
use hairtool_geometry::mesh::Mesh;
use hairtool_geometry::sampling::SurfaceSampler;
use hairtool_geometry::sdf::{MeshSdf, SdfError};
use hairtool_geometry::topology::flip_faces;
use hairtool_geometry::weld::{weld, WeldReport, WeldTolerance};
use hairtool_strands::frames::apply_transform;
use hairtool_strands::hairstyle::Hairstyle;
use rand::seq::index::sample as sample_indices;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

// ---------------------------------------------------------------------------------------------
// Similarity
// ---------------------------------------------------------------------------------------------

/// A similarity transform `x' = scale · R · x + translation` (uniform scale, proper rotation).
///
/// Serialised (`report.json`) as `{scale, rotation_wxyz, rotation_matrix (row-major 3×3),
/// translation, matrix_4x4 (row-major, the same transform)}`; reading back uses `scale`,
/// `rotation_wxyz` and `translation`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(into = "SimilarityRecord", try_from = "SimilarityRecord")]
pub struct Similarity {
    pub scale: f32,
    pub rotation: Quat,
    pub translation: Vec3,
}

impl Default for Similarity {
    fn default() -> Self {
        Self::identity()
    }
}

impl Similarity {
    /// The identity.
    pub fn identity() -> Self {
        Self { scale: 1.0, rotation: Quat::IDENTITY, translation: Vec3::ZERO }
    }

    /// `scale · rotation · p + translation`.
    pub fn apply(&self, p: Vec3) -> Vec3 {
        self.scale * (self.rotation * p) + self.translation
    }

    /// The rotation alone (directions, normals and strand tangents keep unit length).
    pub fn apply_direction(&self, d: Vec3) -> Vec3 {
        self.rotation * d
    }

    /// The inverse transform.
    pub fn inverse(&self) -> Self {
        let rotation = self.rotation.inverse();
        let scale = 1.0 / self.scale;
        Self { scale, rotation, translation: -(scale * (rotation * self.translation)) }
    }

    /// `self` first, then `other`: `a.then(&b).apply(p) == b.apply(a.apply(p))`.
    pub fn then(&self, other: &Similarity) -> Self {
        Self {
            scale: other.scale * self.scale,
            rotation: (other.rotation * self.rotation).normalize(),
            translation: other.apply(self.translation),
        }
    }

    /// `mesh` moved by the transform (faces kept).
    pub fn apply_mesh(&self, mesh: &Mesh) -> Mesh {
        Mesh::new(mesh.vertices.iter().map(|&p| self.apply(p)).collect(), mesh.faces.clone())
    }

    /// `hair` moved by the transform.
    pub fn apply_hairstyle(&self, hair: &Hairstyle) -> Hairstyle {
        let mut moved = hair.clone();
        apply_transform(&mut moved, &Affine3A::from_mat4(self.to_mat4()));
        moved
    }

    /// The 4×4 matrix (glam, column-major storage) of the transform.
    pub fn to_mat4(&self) -> Mat4 {
        Mat4::from_scale_rotation_translation(Vec3::splat(self.scale), self.rotation, self.translation)
    }

    /// The angle in degrees of the rotation taking `self`'s rotation to `other`'s.
    pub fn rotation_angle_deg_to(&self, other: &Similarity) -> f32 {
        let d = self.rotation.as_dquat().normalize().dot(other.rotation.as_dquat().normalize()).abs().min(1.0);
        (2.0 * d.acos()).to_degrees() as f32
    }

    fn to_f64(self) -> Sim64 {
        Sim64 {
            scale: self.scale as f64,
            rotation: self.rotation.as_dquat().normalize(),
            translation: self.translation.as_dvec3(),
        }
    }
}

/// The serialised form of [`Similarity`].
#[derive(Debug, Clone, Serialize, Deserialize)]
struct SimilarityRecord {
    scale: f32,
    rotation_wxyz: [f32; 4],
    #[serde(default, skip_deserializing)]
    rotation_matrix: [[f32; 3]; 3],
    translation: [f32; 3],
    #[serde(default, skip_deserializing)]
    matrix_4x4: [[f32; 4]; 4],
}

impl From<Similarity> for SimilarityRecord {
    fn from(s: Similarity) -> Self {
        let r = Mat3::from_quat(s.rotation).transpose().to_cols_array_2d();
        let m = s.to_mat4().transpose().to_cols_array_2d();
        let q = s.rotation;
        Self {
            scale: s.scale,
            rotation_wxyz: [q.w, q.x, q.y, q.z],
            rotation_matrix: r,
            translation: s.translation.to_array(),
            matrix_4x4: m,
        }
    }
}

impl TryFrom<SimilarityRecord> for Similarity {
    type Error = String;
    fn try_from(r: SimilarityRecord) -> Result<Self, String> {
        let [w, x, y, z] = r.rotation_wxyz;
        let q = Quat::from_xyzw(x, y, z, w);
        let len = q.length();
        if !(r.scale.is_finite() && r.scale > 0.0) {
            return Err(format!("scale must be a positive number, not {}", r.scale));
        }
        if !len.is_finite() || (len - 1.0).abs() > 1e-3 {
            return Err(format!("rotation_wxyz must be a unit quaternion, its length is {len}"));
        }
        if !r.translation.iter().all(|t| t.is_finite()) {
            return Err("translation must be finite".into());
        }
        Ok(Self { scale: r.scale, rotation: q / len, translation: Vec3::from_array(r.translation) })
    }
}

/// A similarity in f64, for the fitting itself.
#[derive(Debug, Clone, Copy)]
struct Sim64 {
    scale: f64,
    rotation: DQuat,
    translation: DVec3,
}

impl Sim64 {
    fn apply(&self, p: DVec3) -> DVec3 {
        self.scale * (self.rotation * p) + self.translation
    }

    fn to_f32(self) -> Similarity {
        Similarity {
            scale: self.scale as f32,
            rotation: self.rotation.normalize().as_quat(),
            translation: self.translation.as_vec3(),
        }
    }

    fn inverse(&self) -> Self {
        let rotation = self.rotation.inverse();
        let scale = 1.0 / self.scale;
        Self { scale, rotation, translation: -(scale * (rotation * self.translation)) }
    }
}

// ---------------------------------------------------------------------------------------------
// Umeyama
// ---------------------------------------------------------------------------------------------

/// The least-squares similarity mapping `src[i]` onto `dst[i]` (Umeyama 1991), with a proper
/// rotation (never a reflection), computed in f64.
///
/// `None` when the lengths differ, there are fewer than 3 pairs, the source points are
/// (nearly) collinear, or the destination points all coincide.
pub fn umeyama(src: &[Vec3], dst: &[Vec3]) -> Option<Similarity> {
    umeyama_weighted(src, dst, None)
}

/// [`umeyama`] with a non-negative weight per pair (`None`: all 1). Pairs of weight 0 are
/// ignored; `None` also when fewer than 3 pairs have a positive weight.
pub fn umeyama_weighted(src: &[Vec3], dst: &[Vec3], weights: Option<&[f32]>) -> Option<Similarity> {
    if src.len() != dst.len() || weights.is_some_and(|w| w.len() != src.len()) {
        return None;
    }
    let pairs = src.iter().zip(dst).enumerate().filter_map(|(i, (s, d))| {
        let w = weights.map_or(1.0, |w| w[i] as f64);
        (w > 0.0).then_some((s.as_dvec3(), d.as_dvec3(), w))
    });
    umeyama64(pairs).map(Sim64::to_f32)
}

/// The Umeyama fit on weighted f64 pairs `(src, dst, weight)`; rotation by Horn's quaternion
/// method (the eigenvector of the largest eigenvalue of the 4×4 matrix built from the
/// cross-covariance), which maximises the same objective as Umeyama's SVD and is a proper
/// rotation by construction.
fn umeyama64(pairs: impl Iterator<Item = (DVec3, DVec3, f64)> + Clone) -> Option<Sim64> {
    let (mut wsum, mut cs, mut cd, mut count) = (0.0, DVec3::ZERO, DVec3::ZERO, 0usize);
    for (s, d, w) in pairs.clone() {
        if !(w.is_finite() && s.is_finite() && d.is_finite()) {
            return None;
        }
        wsum += w;
        cs += w * s;
        cd += w * d;
        count += 1;
    }
    if count < 3 || wsum <= 0.0 {
        return None;
    }
    cs /= wsum;
    cd /= wsum;
    // Cross-covariance m[a][b] = Σ w x_a y_b, source spread, source covariance.
    let mut m = [[0.0f64; 3]; 3];
    let mut cov = [[0.0f64; 3]; 3];
    let (mut var_s, mut var_d) = (0.0, 0.0);
    for (s, d, w) in pairs {
        let (x, y) = ((s - cs).to_array(), (d - cd).to_array());
        for a in 0..3 {
            for b in 0..3 {
                m[a][b] += w * x[a] * y[b];
                cov[a][b] += w * x[a] * x[b];
            }
        }
        var_s += w * (s - cs).length_squared();
        var_d += w * (d - cd).length_squared();
    }
    if var_s <= 0.0 || var_d <= 0.0 {
        return None;
    }
    // Collinear sources leave the rotation about their line undetermined.
    let (ev, _) = jacobi_eigen(cov);
    let mut ev = ev;
    ev.sort_by(|a, b| b.total_cmp(a));
    if ev[1] <= 1e-12 * ev[0] {
        return None;
    }
    let [[sxx, sxy, sxz], [syx, syy, syz], [szx, szy, szz]] = m;
    let n = [
        [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
        [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
        [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
        [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz],
    ];
    let (values, vectors) = jacobi_eigen(n);
    let best = (0..4).max_by(|&a, &b| values[a].total_cmp(&values[b]))?;
    let q = vectors[best];
    let rotation = DQuat::from_xyzw(q[1], q[2], q[3], q[0]).normalize();
    if !rotation.is_finite() {
        return None;
    }
    // Σ w y·(R x) = λ_max; the least-squares scale is that over Σ w |x|².
    let scale = values[best] / var_s;
    if !(scale.is_finite() && scale > 0.0) {
        return None;
    }
    let translation = cd - scale * (rotation * cs);
    Some(Sim64 { scale, rotation, translation })
}

/// Eigenvalues and eigenvectors (`vectors[k]` belongs to `values[k]`) of a symmetric matrix,
/// by cyclic Jacobi rotations.
fn jacobi_eigen<const N: usize>(mut a: [[f64; N]; N]) -> ([f64; N], [[f64; N]; N]) {
    let mut v = [[0.0f64; N]; N];
    for (i, row) in v.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    let scale: f64 = a.iter().flatten().map(|x| x * x).sum::<f64>().sqrt();
    for _sweep in 0..64 {
        let off: f64 = (0..N)
            .flat_map(|i| (0..N).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| a[i][j] * a[i][j])
            .sum();
        if off.sqrt() <= 1e-15 * scale || off == 0.0 {
            break;
        }
        for p in 0..N {
            for q in p + 1..N {
                if a[p][q] == 0.0 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                // a ← Jᵀ a J: the columns p, q, then the rows p, q.
                for row in a.iter_mut() {
                    let (akp, akq) = (row[p], row[q]);
                    row[p] = c * akp - s * akq;
                    row[q] = s * akp + c * akq;
                }
                let (row_p, row_q) = (a[p], a[q]);
                a[p] = std::array::from_fn(|k| c * row_p[k] - s * row_q[k]);
                a[q] = std::array::from_fn(|k| s * row_p[k] + c * row_q[k]);
                for row in v.iter_mut() {
                    let (vp, vq) = (row[p], row[q]);
                    row[p] = c * vp - s * vq;
                    row[q] = s * vp + c * vq;
                }
            }
        }
    }
    let values = std::array::from_fn(|i| a[i][i]);
    let vectors = std::array::from_fn(|k| std::array::from_fn(|i| v[i][k]));
    (values, vectors)
}

// ---------------------------------------------------------------------------------------------
// RANSAC
// ---------------------------------------------------------------------------------------------

/// RANSAC on point correspondences (landmarks: `src[i]` ↔ `dst[i]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RansacConfig {
    /// Most minimal samples drawn (fewer when the consensus is found early).
    pub iterations: usize,
    /// A pair is an inlier when `|T(src) − dst|` is below this, in the units of `dst`
    /// (metres for template landmarks).
    pub inlier_m: f32,
    /// The fit fails when fewer pairs than this fraction are inliers (the paper's τ).
    pub min_inlier_fraction: f32,
    /// Stop early once a sample is this likely to have been drawn from inliers only.
    pub confidence: f64,
    pub seed: u64,
}

impl Default for RansacConfig {
    fn default() -> Self {
        Self { iterations: 2000, inlier_m: 0.01, min_inlier_fraction: 0.5, confidence: 0.999, seed: 0 }
    }
}

/// What [`ransac_similarity`] found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RansacFit {
    /// The least-squares similarity of the inliers, `src` → `dst`.
    pub transform: Similarity,
    /// Indices of the inlier pairs, ascending.
    pub inliers: Vec<usize>,
    pub inlier_fraction: f32,
    /// RMS residual of the inliers, in the units of `dst`.
    pub rms_m: f32,
    /// Minimal samples drawn.
    pub samples: usize,
}

/// The similarity mapping `src[i]` onto `dst[i]` robustly: minimal samples of 3 pairs
/// (seeded ChaCha8), the sample with the most inliers (ties: the lowest truncated squared
/// error) wins, then it is refitted on its inliers until the inlier set is stable.
pub fn ransac_similarity(src: &[Vec3], dst: &[Vec3], cfg: &RansacConfig) -> Result<RansacFit, FitError> {
    if src.len() != dst.len() {
        return Err(FitError::LandmarkCount { input: src.len(), template: dst.len() });
    }
    if src.len() < 3 {
        return Err(FitError::TooFewLandmarks { got: src.len() });
    }
    if let Some(i) = src.iter().zip(dst).position(|(s, d)| !s.is_finite() || !d.is_finite()) {
        return Err(FitError::NonFiniteLandmark { index: i });
    }
    if !(cfg.inlier_m.is_finite() && cfg.inlier_m > 0.0) {
        return Err(FitError::InvalidConfig { field: "ransac.inlier_m", why: "a positive length".into() });
    }
    let src64: Vec<DVec3> = src.iter().map(|p| p.as_dvec3()).collect();
    let dst64: Vec<DVec3> = dst.iter().map(|p| p.as_dvec3()).collect();
    let n = src.len();
    let thr = cfg.inlier_m as f64;
    let score = |t: &Sim64| -> (usize, f64) {
        let mut count = 0;
        let mut cost = 0.0;
        for (s, d) in src64.iter().zip(&dst64) {
            let e = (t.apply(*s) - *d).length_squared();
            if e < thr * thr {
                count += 1;
                cost += e;
            } else {
                cost += thr * thr;
            }
        }
        (count, cost)
    };
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut best: Option<(Sim64, usize, f64)> = None;
    let mut needed = cfg.iterations.max(1);
    let mut drawn = 0;
    while drawn < needed {
        drawn += 1;
        let idx = sample_indices(&mut rng, n, 3).into_vec();
        let pick = idx.iter().map(|&i| (src64[i], dst64[i], 1.0));
        let Some(t) = umeyama64(pick) else { continue };
        let (count, cost) = score(&t);
        if best.as_ref().is_none_or(|b| count > b.1 || (count == b.1 && cost < b.2)) {
            best = Some((t, count, cost));
            // Adaptive stop: samples needed to draw one all-inlier sample with `confidence`.
            let w = count as f64 / n as f64;
            let p_good = w * w * w;
            if p_good >= 1.0 {
                needed = drawn;
            } else if p_good > 0.0 {
                let k = ((1.0 - cfg.confidence).ln() / (1.0 - p_good).ln()).ceil();
                if k.is_finite() && k >= 0.0 {
                    needed = needed.min((k as usize).max(drawn));
                }
            }
        }
    }
    let Some((mut t, _, _)) = best else { return Err(FitError::DegenerateLandmarks) };
    let inliers_of = |t: &Sim64| -> Vec<usize> {
        (0..n).filter(|&i| (t.apply(src64[i]) - dst64[i]).length_squared() < thr * thr).collect()
    };
    let mut inliers = inliers_of(&t);
    for _ in 0..10 {
        let Some(refit) = umeyama64(inliers.iter().map(|&i| (src64[i], dst64[i], 1.0))) else { break };
        let next = inliers_of(&refit);
        if next.len() < inliers.len() {
            break;
        }
        t = refit;
        let stable = next == inliers;
        inliers = next;
        if stable {
            break;
        }
    }
    let fraction = inliers.len() as f32 / n as f32;
    if inliers.len() < 3 || fraction < cfg.min_inlier_fraction {
        return Err(FitError::LandmarkConsensus {
            inliers: inliers.len(),
            total: n,
            needed_fraction: cfg.min_inlier_fraction,
            inlier_mm: cfg.inlier_m * 1000.0,
        });
    }
    let sq: f64 = inliers.iter().map(|&i| (t.apply(src64[i]) - dst64[i]).length_squared()).sum();
    Ok(RansacFit {
        transform: t.to_f32(),
        inlier_fraction: fraction,
        rms_m: (sq / inliers.len() as f64).sqrt() as f32,
        inliers,
        samples: drawn,
    })
}

// ---------------------------------------------------------------------------------------------
// Fitting a mesh to the bust
// ---------------------------------------------------------------------------------------------

/// Settings of [`fit_to_bust`]. Lengths are in the template frame (metres), whatever the
/// input's unit; fractions of the template's bounding box define the body region.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FitConfig {
    /// Points sampled on the template's body region for the final ICP.
    pub region_points: usize,
    /// Of these, the points each short ICP of the start search uses.
    pub coarse_points: usize,
    /// The body region holds the template's surface below this fraction of its height
    /// (from the bottom of its bounding box): neck, shoulders, chin.
    pub region_below_height_fraction: f32,
    /// … and the face: points in front of this fraction of the depth (z, from the back)…
    pub face_front_depth_fraction: f32,
    /// … and below this fraction of the height (the forehead under the hairline).
    pub face_below_height_fraction: f32,
    /// The ICP objective.
    pub icp_metric: IcpMetric,
    /// ICP iterations of the final refinement.
    pub icp_iterations: usize,
    /// ICP iterations of each start of the multi-start search.
    pub coarse_iterations: usize,
    /// The fraction of pairs with the largest distance dropped at each iteration.
    pub trim_fraction: f32,
    /// With a larger value, the trimmed fraction adapts between `trim_fraction` and this
    /// (to the input's overlap with the body region, by the fractional RMSD); equal (the
    /// default): a fixed trim.
    pub max_trim_fraction: f32,
    /// A pair is dropped when the offset to its closest point is farther than this from the
    /// template's normal there (it joins different surfaces); 90 keeps every pair.
    pub max_normal_angle_deg: f32,
    /// A region point is overlapping when the input surface is within this distance.
    pub inlier_mm: f32,
    /// A region point deeper than this inside the input is taken to be covered by hair (hair
    /// only adds volume to the body): it neither steers the ICP nor costs more than this
    /// depth, where a point outside the input costs up to twice `inlier_mm`.
    pub hidden_mm: f32,
    /// The input is upright within this angle about any axis (landmarks lift the limit): the
    /// search covers it, and a fit without landmarks rotated 15° beyond it is a
    /// [`FitError::PoorFit`].
    pub max_rotation_deg: f32,
    /// Starts (after the short ICP) refined in full; the lowest error wins.
    pub refine_starts: usize,
    /// The global search scores poses on a distance grid with this many cells along the
    /// input's longest side.
    pub search_grid_cells: usize,
    /// Region points scored per pose in the global search.
    pub search_points: usize,
    /// Scales tried, spaced geometrically over `[scale_search_min, scale_search_max]` times
    /// the ratio of RMS radii of the two surfaces (hair and shoulders make the input larger).
    pub scale_search_steps: usize,
    pub scale_search_min: f32,
    pub scale_search_max: f32,
    /// Best poses of the global search that start a short ICP.
    pub search_starts: usize,
    /// Total weight of the landmark pairs in the ICP objective, relative to the kept surface
    /// pairs (0 leaves them out of the ICP).
    pub landmark_weight: f32,
    /// A fit with a larger trimmed RMS distance is poor ([`FitError::PoorFit`]).
    pub max_rms_mm: f32,
    /// A fit with fewer region points on the input's surface (within `inlier_mm`) or under it
    /// (covered by hair) is poor ([`FitError::PoorFit`]).
    pub min_overlap_fraction: f32,
    /// A fit with fewer region points on the input's surface (within `inlier_mm`), however
    /// many lie under it, is poor ([`FitError::PoorFit`]): a template sunk into a large blob
    /// is "covered" everywhere. Hair may hide up to about `1 −` this of the body region.
    pub min_exposed_fraction: f32,
    /// RANSAC on the landmarks.
    pub ransac: RansacConfig,
    /// Seeds the surface sampling.
    pub seed: u64,
}

impl Default for FitConfig {
    fn default() -> Self {
        Self {
            region_points: 3000,
            coarse_points: 400,
            region_below_height_fraction: 0.5,
            face_front_depth_fraction: 0.6,
            face_below_height_fraction: 0.75,
            icp_metric: IcpMetric::PointToPlane,
            icp_iterations: 60,
            coarse_iterations: 15,
            trim_fraction: 0.3,
            max_trim_fraction: 0.3,
            max_normal_angle_deg: 45.0,
            inlier_mm: 10.0,
            hidden_mm: 8.0,
            max_rotation_deg: 30.0,
            refine_starts: 3,
            search_grid_cells: 64,
            search_points: 200,
            scale_search_steps: 9,
            scale_search_min: 0.45,
            scale_search_max: 1.6,
            search_starts: 8,
            landmark_weight: 0.25,
            max_rms_mm: 6.0,
            min_overlap_fraction: 0.5,
            min_exposed_fraction: 0.4,
            ransac: RansacConfig::default(),
            seed: 0,
        }
    }
}

impl FitConfig {
    fn validate(&self) -> Result<(), FitError> {
        let fraction = |x: f32| (0.0..=1.0).contains(&x);
        let checks: [(bool, &'static str, &str); 20] = [
            (self.region_points >= 3, "region_points", "at least 3"),
            (self.coarse_points >= 3, "coarse_points", "at least 3"),
            (self.search_points >= 3, "search_points", "at least 3"),
            (fraction(self.region_below_height_fraction), "region_below_height_fraction", "in [0, 1]"),
            (fraction(self.face_front_depth_fraction), "face_front_depth_fraction", "in [0, 1]"),
            (fraction(self.face_below_height_fraction), "face_below_height_fraction", "in [0, 1]"),
            ((0.0..0.95).contains(&self.trim_fraction), "trim_fraction", "in [0, 0.95)"),
            ((0.0..0.95).contains(&self.max_trim_fraction), "max_trim_fraction", "in [0, 0.95)"),
            (self.inlier_mm.is_finite() && self.inlier_mm > 0.0, "inlier_mm", "a positive length"),
            (self.hidden_mm.is_finite() && self.hidden_mm > 0.0, "hidden_mm", "a positive length"),
            ((0.0..=90.0).contains(&self.max_rotation_deg), "max_rotation_deg", "in [0, 90]"),
            ((0.0..=90.0).contains(&self.max_normal_angle_deg), "max_normal_angle_deg", "in [0, 90]"),
            (self.landmark_weight.is_finite() && self.landmark_weight >= 0.0, "landmark_weight", "zero or positive"),
            (!self.max_rms_mm.is_nan(), "max_rms_mm", "a number"),
            (fraction(self.min_overlap_fraction), "min_overlap_fraction", "in [0, 1]"),
            (fraction(self.min_exposed_fraction), "min_exposed_fraction", "in [0, 1]"),
            ((8..=512).contains(&self.search_grid_cells), "search_grid_cells", "in [8, 512]"),
            ((1..=64).contains(&self.scale_search_steps), "scale_search_steps", "in [1, 64]"),
            (self.scale_search_min > 0.0, "scale_search_min", "positive"),
            (self.scale_search_max >= self.scale_search_min, "scale_search_max", "at least scale_search_min"),
        ];
        match checks.into_iter().find(|c| !c.0) {
            Some((_, field, why)) => Err(FitError::InvalidConfig { field, why: why.into() }),
            None => Ok(()),
        }
    }
}

/// The distance ICP minimises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum IcpMetric {
    /// Distances to the closest points, a similarity by [`umeyama`] each iteration (the
    /// paper's choice; converges slowly where the surfaces slide along each other).
    PointToPoint,
    /// Distances to the tangent planes at the closest points (template normals), a
    /// linearised similarity update each iteration: far fewer iterations, same minimum on
    /// matching surfaces.
    PointToPlane,
}

/// How the transform was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FitMethod {
    /// Multi-start region-aware ICP, no landmarks.
    Icp,
    /// RANSAC on the landmarks, then region-aware ICP with the landmarks.
    LandmarksIcp,
}

impl fmt::Display for FitMethod {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Icp => "icp",
            Self::LandmarksIcp => "landmarks+icp",
        })
    }
}

/// The result of [`fit_to_bust`] (goes into `report.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitReport {
    /// Input → template (apply it to the input mesh and everything in its frame).
    pub transform: Similarity,
    /// The starting estimate the final ICP refined (input → template).
    pub initial: Similarity,
    /// RMS distance of the kept (untrimmed) region pairs, template frame, millimetres.
    pub rms_mm: f32,
    /// Fraction of the region points with the input surface within `inlier_mm`.
    pub overlap_fraction: f32,
    /// Fraction of the region points farther than `inlier_mm` inside the input: covered by
    /// its hair.
    pub hidden_fraction: f32,
    /// ICP iterations of the final refinement.
    pub iterations: usize,
    /// Points sampled on the template's body region.
    pub region_points: usize,
    pub method: FitMethod,
    /// Poses of the global search that started a short ICP (1 with landmarks: RANSAC's).
    pub starts: usize,
    /// RANSAC on the landmarks, when given.
    pub landmarks: Option<LandmarkReport>,
    /// RMS distance of the landmark inliers after the final fit (template frame, mm).
    pub landmark_rms_mm: Option<f32>,
    /// Welding of the input mesh (real meshes repeat vertices per face corner).
    pub input_weld: WeldReport,
}

/// The landmark part of a [`FitReport`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LandmarkReport {
    pub count: usize,
    pub inliers: Vec<usize>,
    pub ransac_rms_mm: f32,
    pub ransac_samples: usize,
}

/// Why a mesh cannot be fitted.
#[derive(Debug, thiserror::Error)]
pub enum FitError {
    #[error("nothing to fit: {why}, in the {what} mesh")]
    EmptyMesh { what: &'static str, why: String },
    #[error("the closest-point index of the {what} mesh cannot be built")]
    Index { what: &'static str, source: SdfError },
    #[error(
        "the template has no surface in the body region below the head ({got} of {wanted} sample points): raise \
         region_below_height_fraction, or check that the template is a bust in the USC frame (y up, face +z)"
    )]
    SmallRegion { got: usize, wanted: usize },
    #[error("a fit setting must be {why}: {field}")]
    InvalidConfig { field: &'static str, why: String },
    #[error(
        "the input has {input} landmarks and the template {template}: they must pair up one to one, in the same order"
    )]
    LandmarkCount { input: usize, template: usize },
    #[error("at least 3 landmark pairs are needed for a similarity transform, got {got}")]
    TooFewLandmarks { got: usize },
    #[error("landmark {index} is not a finite position")]
    NonFiniteLandmark { index: usize },
    #[error("the landmarks are degenerate (collinear or coincident): no sample of 3 gives a transform")]
    DegenerateLandmarks,
    #[error(
        "only {inliers} of {total} landmark pairs agree on one similarity within {inlier_mm} mm (needed: \
         {needed_fraction:.2}): check that both landmark lists use the same order, or leave the landmarks out"
    )]
    LandmarkConsensus { inliers: usize, total: usize, needed_fraction: f32, inlier_mm: f32 },
    #[error(
        "the mesh does not fit the template bust ({problems}); {hint}, or skip fitting if the mesh is already in \
         the bust frame"
    )]
    PoorFit {
        rms_mm: f32,
        overlap_fraction: f32,
        /// The rotation's angle from upright (the identity), degrees.
        rotation_deg: f32,
        /// What is wrong, in words (each measure against its limit).
        problems: String,
        /// What to try: landmarks, or (with landmarks) checking them.
        hint: &'static str,
        /// The fit anyway, for callers that go on regardless.
        report: Box<FitReport>,
    },
}

/// A mesh prepared for fitting: welded, faces turned outward (by the sign of its volume).
struct Prepared {
    mesh: Mesh,
    weld: WeldReport,
}

fn prepare(mesh: &Mesh, what: &'static str) -> Result<Prepared, FitError> {
    let mut m = mesh.clone();
    let report = weld(&mut m, WeldTolerance::default());
    if let Some(v) = m.vertices.iter().position(|v| !v.is_finite()) {
        return Err(FitError::EmptyMesh { what, why: format!("vertex {v} is not a finite position") });
    }
    if m.faces.is_empty() {
        return Err(FitError::EmptyMesh { what, why: "no triangle with distinct corners".into() });
    }
    // Inside and outside (hair covers the body, never the reverse) need outward faces.
    if m.signed_volume() < 0.0 {
        flip_faces(&mut m);
    }
    Ok(Prepared { mesh: m, weld: report })
}

/// The RMS radius of a mesh's surface about its area-weighted centroid.
fn rms_radius(mesh: &Mesh) -> Option<f64> {
    let mut area = 0.0;
    let mut c = DVec3::ZERO;
    let mut second = 0.0;
    for f in 0..mesh.faces.len() {
        let [a, b, d] = mesh.triangle(f).map(|p| p.as_dvec3());
        let w = 0.5 * (b - a).cross(d - a).length();
        area += w;
        c += w * (a + b + d) / 3.0;
        // ∫|x|² over a triangle / area = (|a|²+|b|²+|c|² + a·b + b·c + c·a) / 6.
        second +=
            w * (a.length_squared() + b.length_squared() + d.length_squared() + a.dot(b) + b.dot(d) + d.dot(a)) / 6.0;
    }
    if !(area > 0.0 && area.is_finite()) {
        return None;
    }
    let c = c / area;
    let r2 = second / area - c.length_squared();
    Some(r2.max(0.0).sqrt())
}

/// Points on the template's body region with their (outward) surface normals.
struct RegionPoints {
    positions: Vec<DVec3>,
    normals: Vec<DVec3>,
}

impl RegionPoints {
    fn first(&self, n: usize) -> Self {
        let n = n.min(self.positions.len());
        Self { positions: self.positions[..n].to_vec(), normals: self.normals[..n].to_vec() }
    }
}

/// Points on the template's body region (neck, shoulders, chin, face), uniform by area over
/// the faces whose centroid is in the region, seeded.
fn region_points(bust: &Mesh, cfg: &FitConfig) -> Result<RegionPoints, FitError> {
    let Some((lo, hi)) = bust.bounds() else {
        return Err(FitError::EmptyMesh { what: "template bust", why: "no vertices".into() });
    };
    let size = hi - lo;
    let below_y = lo.y + cfg.region_below_height_fraction * size.y;
    let face_y = lo.y + cfg.face_below_height_fraction * size.y;
    let face_z = lo.z + cfg.face_front_depth_fraction * size.z;
    let in_region = |p: Vec3| p.y < below_y || (p.z > face_z && p.y < face_y);
    // A bust is cut off below: that cap is no body surface an input would share.
    let cut_y = lo.y + 0.05 * size.y;
    let on_cut = |p: &Vec3, n: &Vec3| p.y < cut_y && n.y < -0.8;
    let roots = sample_roots(bust, cfg.region_points, cfg.seed, in_region);
    let (positions, normals): (Vec<DVec3>, Vec<DVec3>) = roots
        .positions
        .iter()
        .zip(&roots.normals)
        .filter(|(p, n)| n.length_squared() > 0.5 && !on_cut(p, n))
        .map(|(p, n)| (p.as_dvec3(), n.as_dvec3().normalize()))
        .unzip();
    if positions.len() < 3 {
        return Err(FitError::SmallRegion { got: positions.len(), wanted: cfg.region_points });
    }
    Ok(RegionPoints { positions, normals })
}

/// Landmark pairs for the ICP objective: template position ↔ input position.
struct LandmarkPairs {
    template: Vec<DVec3>,
    input: Vec<DVec3>,
}

/// The state of one ICP run (template → input).
#[derive(Debug, Clone, Copy)]
struct IcpResult {
    input_from_template: Sim64,
    /// Trimmed RMS, template units.
    rms_m: f64,
    /// What ranks the starts: the asymmetric robust cost ([`robust_cost`]).
    score: f64,
    overlap_fraction: f64,
    /// Region points farther than `inlier_mm` inside the input (under hair).
    hidden_fraction: f64,
    iterations: usize,
}

/// A region point's closest point on the input.
#[derive(Debug, Clone, Copy)]
struct Pair {
    /// The closest input point (input frame).
    closest: DVec3,
    /// The distance to it, template units.
    distance: f64,
    /// Whether the region point lies inside the input (under its surface).
    inside: bool,
    /// Whether the offset runs along the point's normal (within `max_normal_angle_deg`, or
    /// shorter than half a millimetre): otherwise the pair joins different surfaces (a
    /// shoulder to the cut of a neck, a cheek to the side of a lock) and steers no update.
    aligned: bool,
}

/// The closest input points of the region points mapped by `t`.
fn correspond(points: &RegionPoints, t: &Sim64, input: &MeshSdf, min_cos: f64) -> Vec<Pair> {
    points
        .positions
        .par_iter()
        .zip(&points.normals)
        .map(|(p, n)| {
            let moved = t.apply(*p);
            let (q, inside) = input.closest_point(moved.as_vec3());
            let closest = q.as_dvec3();
            let offset = closest - moved;
            let distance = offset.length() / t.scale;
            let aligned = distance < 5e-4 || (offset.dot(t.rotation * *n) / offset.length()).abs() >= min_cos;
            Pair { closest, distance, inside, aligned }
        })
        .collect()
}

/// The indices of the `keep` pairs with the smallest keys (all when fewer).
fn nearest(keys: &[f64], keep: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..keys.len()).collect();
    let keep = keep.min(order.len());
    if keep == 0 {
        return Vec::new();
    }
    order.select_nth_unstable_by(keep - 1, |&a, &b| keys[a].total_cmp(&keys[b]));
    order.truncate(keep);
    order
}

/// How many pairs the trim keeps: `keep_max` of them, or with an adaptive trim the count
/// between `keep_min` and `keep_max` that minimises `rms(kept) / fraction³` (the fractional
/// RMSD of Phillips et al. 2007, which estimates the overlap along with the transform).
/// Pairs with an infinite key (hidden) are never kept.
fn keep_count(keys: &[f64], cfg: &FitConfig) -> usize {
    let n = keys.len();
    let finite = keys.iter().filter(|k| k.is_finite()).count();
    let keep_max = (((1.0 - cfg.trim_fraction as f64) * n as f64).round() as usize).clamp(1, n.max(1)).min(finite);
    if cfg.max_trim_fraction <= cfg.trim_fraction || n == 0 || keep_max == 0 {
        return keep_max;
    }
    let keep_min = (((1.0 - cfg.max_trim_fraction as f64) * n as f64).ceil() as usize).clamp(1, keep_max);
    let mut d: Vec<f64> = keys.iter().filter(|k| k.is_finite()).map(|k| k * k).collect();
    d.sort_by(f64::total_cmp);
    let mut sum = 0.0;
    let mut best = (keep_max, f64::INFINITY);
    for (i, x) in d.iter().enumerate().take(keep_max) {
        sum += x;
        let count = i + 1;
        if count >= keep_min {
            let f = count as f64 / n as f64;
            let score = (sum / count as f64).sqrt() / (f * f * f);
            if score < best.1 {
                best = (count, score);
            }
        }
    }
    best.0
}

/// The trim's keys: the distance, or infinite for a region point deeper than `hidden_m`
/// inside the input (under hair, which only adds volume: its closest point is on the hair,
/// not on the body, so it must not steer the fit).
fn trim_keys(pairs: &[Pair], hidden_m: f64) -> Vec<f64> {
    pairs.iter().map(|p| if p.inside && p.distance > hidden_m { f64::INFINITY } else { p.distance }).collect()
}

/// The pairs the trim keeps (see [`trim_keys`] and [`keep_count`]).
fn kept_pairs(pairs: &[Pair], hidden_m: f64, cfg: &FitConfig) -> Vec<usize> {
    let keys = trim_keys(pairs, hidden_m);
    nearest(&keys, keep_count(&keys, cfg))
}

/// The asymmetric robust cost of a pose, template units: the root mean of
/// `min(d, outside_cap)²` over the region points outside the input and `min(d, hidden)²` over
/// those inside. The body lies on or under the input's surface (hair only adds volume):
/// a point under the surface costs at most `hidden` (it may be covered), one outside it up
/// to `outside_cap` (no hair explains it).
fn robust_cost(pairs: &[Pair], hidden_m: f64, outside_cap_m: f64) -> f64 {
    let sum: f64 = pairs
        .iter()
        .map(|p| if p.inside { p.distance.min(hidden_m) } else { p.distance.min(outside_cap_m) }.powi(2))
        .sum();
    (sum / pairs.len().max(1) as f64).sqrt()
}

/// Trimmed ICP of the template's region `points` onto the input surface, from `start`; the
/// scale must stay within `scale_range` (else the result is marked failed).
///
/// Region points deeper inside the input than a threshold are left out as covered by hair
/// (graduated: the threshold starts at twice `inlier_mm`, so that a start that is still off
/// keeps the points it has pushed under the surface, and shrinks to `hidden_mm`).
fn icp(
    points: &RegionPoints,
    input: &MeshSdf,
    start: Sim64,
    landmarks: Option<&LandmarkPairs>,
    iterations: usize,
    scale_range: (f64, f64),
    cfg: &FitConfig,
) -> IcpResult {
    let n = points.positions.len();
    let min_cos = (cfg.max_normal_angle_deg as f64).to_radians().cos();
    let hidden_m = cfg.hidden_mm as f64 / 1000.0;
    let inlier_m = cfg.inlier_mm as f64 / 1000.0;
    let mut threshold = (2.0 * inlier_m).max(hidden_m);
    let mut t = start;
    let mut done = 0;
    let mut failed = false;
    for _ in 0..iterations {
        let pairs = correspond(points, &t, input, min_cos);
        let k: Vec<usize> = kept_pairs(&pairs, threshold, cfg).into_iter().filter(|&i| pairs[i].aligned).collect();
        // Too few pairs left to pin a similarity down: nothing of the body is there.
        if k.len() < 10.max(n / 20) {
            failed = true;
            break;
        }
        let lm_w = match landmarks {
            Some(l) if !l.template.is_empty() => cfg.landmark_weight as f64 * k.len() as f64 / l.template.len() as f64,
            _ => 0.0,
        };
        let step = match cfg.icp_metric {
            IcpMetric::PointToPoint => point_to_point_step(points, &pairs, &k, landmarks, lm_w, &t),
            IcpMetric::PointToPlane => point_to_plane_step(points, &pairs, &k, landmarks, lm_w, &t),
        };
        let Some((next, change)) = step else { break };
        done += 1;
        t = next;
        if !(scale_range.0..=scale_range.1).contains(&t.scale) {
            failed = true;
            break;
        }
        let settled = threshold <= hidden_m;
        threshold = (threshold * HIDDEN_SHRINK).max(hidden_m);
        if change < 1e-6 && settled {
            break;
        }
    }
    // The trimmed RMS counts every kept pair, aligned or not, so that a pose where few pairs
    // align does not look good.
    let pairs = correspond(points, &t, input, min_cos);
    let kept = kept_pairs(&pairs, hidden_m, cfg);
    let rms_m = if kept.is_empty() || failed {
        f64::INFINITY
    } else {
        (kept.iter().map(|&i| pairs[i].distance.powi(2)).sum::<f64>() / kept.len() as f64).sqrt()
    };
    let score = if failed { f64::INFINITY } else { robust_cost(&pairs, hidden_m, 2.0 * inlier_m) };
    let overlap_fraction = pairs.iter().filter(|p| p.distance < inlier_m).count() as f64 / n.max(1) as f64;
    let hidden_fraction = pairs.iter().filter(|p| p.inside && p.distance >= inlier_m).count() as f64 / n.max(1) as f64;
    IcpResult { input_from_template: t, rms_m, score, overlap_fraction, hidden_fraction, iterations: done }
}

/// Per ICP iteration, the hidden threshold shrinks by this factor (down to `hidden_mm`).
const HIDDEN_SHRINK: f64 = 0.8;

/// How far `next` moved the kept points from where `t` put them, relative to their spread.
fn relative_change(points: &[DVec3], k: &[usize], t: &Sim64, next: &Sim64) -> f64 {
    let moved: Vec<DVec3> = k.iter().map(|&i| t.apply(points[i])).collect();
    let c = moved.iter().copied().sum::<DVec3>() / moved.len().max(1) as f64;
    let spread = (moved.iter().map(|m| (*m - c).length_squared()).sum::<f64>() / moved.len().max(1) as f64).sqrt();
    let shift = k.iter().map(|&i| (next.apply(points[i]) - t.apply(points[i])).length()).fold(0.0, f64::max);
    if spread > 0.0 {
        shift / spread
    } else {
        f64::INFINITY
    }
}

/// One Umeyama step: the similarity of the kept pairs (and the landmarks) from scratch.
fn point_to_point_step(
    points: &RegionPoints,
    pairs: &[Pair],
    k: &[usize],
    landmarks: Option<&LandmarkPairs>,
    lm_w: f64,
    t: &Sim64,
) -> Option<(Sim64, f64)> {
    let p = &points.positions;
    let surface = k.iter().map(|&i| (p[i], pairs[i].closest, 1.0));
    let lms = landmarks
        .into_iter()
        .flat_map(|l| l.template.iter().zip(&l.input).map(move |(a, b)| (*a, *b, lm_w)))
        .filter(|x| x.2 > 0.0);
    let next = umeyama64(surface.chain(lms))?;
    Some((next, relative_change(p, k, t, &next)))
}

/// One Gauss-Newton step of the point-to-plane objective `Σ ((m − q)·n)²` (`m` the mapped
/// region point, `q` its closest input point, `n` the template normal mapped along), plus
/// point-to-point landmark terms, over a small similarity update about the centroid of the
/// kept points; returns the composed transform.
fn point_to_plane_step(
    points: &RegionPoints,
    pairs: &[Pair],
    k: &[usize],
    landmarks: Option<&LandmarkPairs>,
    lm_w: f64,
    t: &Sim64,
) -> Option<(Sim64, f64)> {
    if k.len() < 7 {
        return None;
    }
    let p = &points.positions;
    let moved: Vec<DVec3> = k.iter().map(|&i| t.apply(p[i])).collect();
    let c = moved.iter().copied().sum::<DVec3>() / moved.len() as f64;
    let spread = (moved.iter().map(|m| (*m - c).length_squared()).sum::<f64>() / moved.len() as f64).sqrt();
    if !(spread > 0.0 && spread.is_finite()) {
        return None;
    }
    // Unknowns x = (ω, τ/spread, σ): m' = m + ω × (m − c) + τ + σ (m − c), in units of spread.
    let mut h = [[0.0f64; 7]; 7];
    let mut g = [0.0f64; 7];
    let mut add_row = |j: [f64; 7], r: f64, w: f64| {
        for a in 0..7 {
            g[a] -= w * j[a] * r;
            for b in 0..7 {
                h[a][b] += w * j[a] * j[b];
            }
        }
    };
    for (slot, &i) in k.iter().enumerate() {
        let n = t.rotation * points.normals[i];
        let m = (moved[slot] - c) / spread;
        let q = (pairs[i].closest - c) / spread;
        let a = m.cross(n);
        add_row([a.x, a.y, a.z, n.x, n.y, n.z, m.dot(n)], (m - q).dot(n), 1.0);
    }
    if let Some(l) = landmarks.filter(|_| lm_w > 0.0) {
        for (lt, li) in l.template.iter().zip(&l.input) {
            let m = (t.apply(*lt) - c) / spread;
            let e = m - (*li - c) / spread;
            // ∂(ω × m)/∂ω = −[m]×, ∂/∂τ = I, ∂/∂σ = m; one row per axis.
            for axis in 0..3 {
                let mut unit = DVec3::ZERO;
                unit[axis] = 1.0;
                let dw = m.cross(unit); // (−[m]× ω)·unit = ω·(m × unit)
                add_row([dw.x, dw.y, dw.z, unit.x, unit.y, unit.z, m[axis]], e[axis], lm_w);
            }
        }
    }
    let trace: f64 = (0..7).map(|a| h[a][a]).sum();
    for (a, row) in h.iter_mut().enumerate() {
        row[a] += 1e-9 * trace;
    }
    let x = solve7(h, g)?;
    let omega = DVec3::new(x[0], x[1], x[2]).clamp_length_max(0.5);
    let tau = DVec3::new(x[3], x[4], x[5]) * spread;
    let sigma = x[6].clamp(-0.5, 0.5);
    let rotation = DQuat::from_scaled_axis(omega);
    let scale = 1.0 + sigma;
    // U(x) = (1 + σ) R(ω) (x − c) + c + τ, then the new estimate is U ∘ t.
    let update = Sim64 { scale, rotation, translation: c + tau - scale * (rotation * c) };
    let next = Sim64 {
        scale: t.scale * scale,
        rotation: (rotation * t.rotation).normalize(),
        translation: update.apply(t.translation),
    };
    if !(next.scale.is_finite() && next.scale > 0.0 && next.translation.is_finite()) {
        return None;
    }
    Some((next, relative_change(p, k, t, &next)))
}

/// Solves the 7×7 system `h x = g` by Gaussian elimination with partial pivoting.
fn solve7(mut h: [[f64; 7]; 7], mut g: [f64; 7]) -> Option<[f64; 7]> {
    for col in 0..7 {
        let pivot = (col..7).max_by(|&a, &b| h[a][col].abs().total_cmp(&h[b][col].abs()))?;
        let size = h[pivot][col].abs();
        if size.is_nan() || size <= 1e-300 {
            return None;
        }
        h.swap(col, pivot);
        g.swap(col, pivot);
        let pivot_row = h[col];
        for row in col + 1..7 {
            let f = h[row][col] / pivot_row[col];
            for (x, p) in h[row].iter_mut().zip(pivot_row).skip(col) {
                *x -= f * p;
            }
            g[row] -= f * g[col];
        }
    }
    let mut x = [0.0f64; 7];
    for row in (0..7).rev() {
        let rest: f64 = (row + 1..7).map(|k| h[row][k] * x[k]).sum();
        x[row] = (g[row] - rest) / h[row][row];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// Signed distance to the input's surface on a coarse grid (Euclidean distance to the
/// nearest voxel holding a surface sample; negative in the voxels that no path of empty
/// voxels joins to the border, i.e. inside a closed input): cheap enough to score many
/// candidate poses.
struct DistanceGrid {
    origin: Vec3,
    cell: f32,
    dims: [usize; 3],
    /// Signed distance in the input's units, x fastest.
    distance: Vec<f32>,
}

impl DistanceGrid {
    fn new(mesh: &Mesh, cells_along_longest: usize, seed: u64) -> Option<Self> {
        let (lo, hi) = mesh.bounds()?;
        let extent = hi - lo;
        let pad = 0.25 * extent.max_element();
        let (lo, hi) = (lo - Vec3::splat(pad), hi + Vec3::splat(pad));
        let cell = (hi - lo).max_element() / cells_along_longest.max(8) as f32;
        if !(cell > 0.0 && cell.is_finite()) {
            return None;
        }
        let dims = ((hi - lo) / cell).to_array().map(|e| e.ceil() as usize + 1);
        let mut occupied = vec![false; dims[0] * dims[1] * dims[2]];
        let sampler = SurfaceSampler::new(mesh).ok()?;
        // About 16 samples per cell of surface leave (almost) no cell the surface crosses
        // unmarked, so that the marked cells seal the inside from the outside.
        let n = ((16.0 * sampler.area() / (cell as f64 * cell as f64)) as usize).clamp(20_000, 1_000_000);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for _ in 0..n {
            let g = ((sampler.sample(&mut rng) - lo) / cell).round();
            let [i, j, k] = g.to_array().map(|c| c.max(0.0) as usize);
            if i < dims[0] && j < dims[1] && k < dims[2] {
                occupied[i + dims[0] * (j + dims[1] * k)] = true;
            }
        }
        let outside = outside_cells(&occupied, dims);
        let squared = squared_distance_transform(&occupied, dims);
        let distance = squared
            .iter()
            .zip(&outside)
            .map(|(d, &out)| if out { d.sqrt() * cell } else { -d.sqrt() * cell })
            .collect();
        Some(Self { origin: lo, cell, dims, distance })
    }
}

/// The empty cells joined to the border of the grid by 6-connected paths of empty cells.
fn outside_cells(occupied: &[bool], dims: [usize; 3]) -> Vec<bool> {
    let mut outside = vec![false; occupied.len()];
    let mut stack = Vec::new();
    let index = |i: usize, j: usize, k: usize| i + dims[0] * (j + dims[1] * k);
    for k in 0..dims[2] {
        for j in 0..dims[1] {
            for i in 0..dims[0] {
                let border = i == 0 || j == 0 || k == 0 || i + 1 == dims[0] || j + 1 == dims[1] || k + 1 == dims[2];
                let c = index(i, j, k);
                if border && !occupied[c] && !outside[c] {
                    outside[c] = true;
                    stack.push([i, j, k]);
                }
            }
        }
    }
    while let Some([i, j, k]) = stack.pop() {
        let mut visit = |i: usize, j: usize, k: usize| {
            let c = index(i, j, k);
            if !occupied[c] && !outside[c] {
                outside[c] = true;
                stack.push([i, j, k]);
            }
        };
        if i > 0 {
            visit(i - 1, j, k);
        }
        if i + 1 < dims[0] {
            visit(i + 1, j, k);
        }
        if j > 0 {
            visit(i, j - 1, k);
        }
        if j + 1 < dims[1] {
            visit(i, j + 1, k);
        }
        if k > 0 {
            visit(i, j, k - 1);
        }
        if k + 1 < dims[2] {
            visit(i, j, k + 1);
        }
    }
    outside
}

/// Exact squared Euclidean distance (in cells) to the nearest `true` cell, by separable 1D
/// lower envelopes of parabolas (Felzenszwalb & Huttenlocher 2012).
fn squared_distance_transform(occupied: &[bool], dims: [usize; 3]) -> Vec<f32> {
    const FAR: f32 = 1e20;
    let mut d: Vec<f32> = occupied.iter().map(|&o| if o { 0.0 } else { FAR }).collect();
    let strides = [1, dims[0], dims[0] * dims[1]];
    let longest = dims.iter().copied().max().unwrap_or(0);
    let (mut f, mut out, mut v, mut z) =
        (vec![0f32; longest], vec![0f32; longest], vec![0usize; longest], vec![0f32; longest + 1]);
    for axis in 0..3 {
        let n = dims[axis];
        let (a, b) = ((axis + 1) % 3, (axis + 2) % 3);
        for ib in 0..dims[b] {
            for ia in 0..dims[a] {
                let base = ia * strides[a] + ib * strides[b];
                for x in 0..n {
                    f[x] = d[base + x * strides[axis]];
                }
                envelope_1d(&f[..n], &mut out[..n], &mut v, &mut z);
                for x in 0..n {
                    d[base + x * strides[axis]] = out[x];
                }
            }
        }
    }
    d
}

/// `out[q] = min_p (q − p)² + f[p]` over the finite sites `p` (all `FAR` without any).
fn envelope_1d(f: &[f32], out: &mut [f32], v: &mut [usize], z: &mut [f32]) {
    const FAR: f32 = 1e20;
    let mut sites = 0usize;
    for q in 0..f.len() {
        if f[q] >= FAR {
            continue;
        }
        if sites == 0 {
            (v[0], z[0], z[1]) = (q, f32::NEG_INFINITY, f32::INFINITY);
            sites = 1;
            continue;
        }
        // Where the parabola of q overtakes that of the last site; drop the sites it hides.
        let intersect = |p: usize| ((f[q] + (q * q) as f32) - (f[p] + (p * p) as f32)) / (2.0 * (q - p) as f32);
        let mut k = sites - 1;
        let mut s = intersect(v[k]);
        while s <= z[k] {
            // z[0] is −∞, so this stops at k = 0.
            k -= 1;
            s = intersect(v[k]);
        }
        k += 1;
        (v[k], z[k], z[k + 1]) = (q, s, f32::INFINITY);
        sites = k + 1;
    }
    if sites == 0 {
        out.fill(FAR);
        return;
    }
    let mut k = 0usize;
    for (q, o) in out.iter_mut().enumerate() {
        while z[k + 1] < q as f32 {
            k += 1;
        }
        let d = q as f32 - v[k] as f32;
        *o = d * d + f[v[k]];
    }
}

/// Global search for starting poses (template → input) on the signed distance grid: every
/// combination of a start rotation, a scale around `scale_guess` and an anchor position on a
/// lattice over the input's bounds (then every node around the best of them) is scored by
/// the mean asymmetric cost of the template region points (template units): the distance,
/// at least [`SEARCH_FLOOR_CELLS`], truncated at `inlier_mm` inside the input (the body may
/// be covered by hair there) and at three times that outside (hair cannot explain a body
/// point outside the input). The best pose of each (rotation, scale) pair is returned, best
/// first.
fn search_starts(
    points: &RegionPoints,
    grid: &DistanceGrid,
    input_bounds: (Vec3, Vec3),
    scale_guess: f64,
    cfg: &FitConfig,
) -> Vec<(Sim64, f64)> {
    let pts: Vec<Vec3> = points.positions.iter().map(|p| p.as_vec3()).collect();
    let centre = pts.iter().copied().sum::<Vec3>() / pts.len().max(1) as f32;
    let local: Vec<Vec3> = pts.iter().map(|p| *p - centre).collect();
    let inlier_m = cfg.inlier_mm / 1000.0;
    let steps = cfg.scale_search_steps.max(1);
    let scales: Vec<f64> = (0..steps)
        .map(|i| {
            let f = if steps == 1 { 0.5 } else { i as f64 / (steps - 1) as f64 };
            scale_guess * (cfg.scale_search_min as f64).powf(1.0 - f) * (cfg.scale_search_max as f64).powf(f)
        })
        .collect();
    let rotations = start_rotations(cfg.max_rotation_deg);
    // Anchors on a lattice of every third grid node over the input's bounds: a point's node
    // then moves by whole nodes from anchor to anchor, and its lookup is one index addition.
    const STEP: i64 = 3;
    let node = |p: Vec3| ((p - grid.origin) / grid.cell).round().as_i64vec3();
    let (lo, hi) = (node(input_bounds.0), node(input_bounds.1));
    let dims = grid.dims.map(|d| d as i64);
    let strides = [1, dims[0], dims[0] * dims[1]];
    let combos: Vec<(DQuat, f64)> = rotations.iter().flat_map(|r| scales.iter().map(move |s| (*r, *s))).collect();
    let mut best: Vec<(Sim64, f64)> = combos
        .par_iter()
        .map(|&(rotation, scale)| {
            let rq = rotation.as_quat();
            // Each point's node offset from the anchor's node.
            let offsets: Vec<glam::I64Vec3> =
                local.iter().map(|p| (scale as f32 * (rq * *p) / grid.cell).round().as_i64vec3()).collect();
            let (omin, omax) =
                offsets.iter().fold((glam::I64Vec3::MAX, glam::I64Vec3::MIN), |(a, b), o| (a.min(*o), b.max(*o)));
            let s = scale as f32;
            let (cap_out, cap_in, floor) = (3.0 * inlier_m * s, inlier_m * s, SEARCH_FLOOR_CELLS * grid.cell);
            let cost = |g: f32| if g >= 0.0 { g.max(floor).min(cap_out) } else { (-g).max(floor).min(cap_in) };
            let far = cap_out.max(cap_in);
            let score_at = |a: glam::I64Vec3, best_sum: f32| -> f32 {
                let (first, last) = (a + omin, a + omax);
                let inside = first.min_element() >= 0 && last.x < dims[0] && last.y < dims[1] && last.z < dims[2];
                let base = a.x + a.y * strides[1] + a.z * strides[2];
                let mut sum = 0.0f32;
                for o in &offsets {
                    let c = if inside {
                        cost(grid.distance[(base + o.x + o.y * strides[1] + o.z * strides[2]) as usize])
                    } else {
                        let g = a + *o;
                        let ok = g.min_element() >= 0 && g.x < dims[0] && g.y < dims[1] && g.z < dims[2];
                        if ok {
                            cost(grid.distance[(g.x + g.y * strides[1] + g.z * strides[2]) as usize])
                        } else {
                            far
                        }
                    };
                    sum += c;
                    if sum >= best_sum {
                        break;
                    }
                }
                sum
            };
            let (mut best_sum, mut best_anchor) = (f32::INFINITY, lo);
            let mut k = lo.z;
            while k <= hi.z {
                let mut j = lo.y;
                while j <= hi.y {
                    let mut i = lo.x;
                    while i <= hi.x {
                        let a = glam::I64Vec3::new(i, j, k);
                        let sum = score_at(a, best_sum);
                        if sum < best_sum {
                            (best_sum, best_anchor) = (sum, a);
                        }
                        i += STEP;
                    }
                    j += STEP;
                }
                k += STEP;
            }
            // Then every node around the best lattice anchor.
            let coarse_anchor = best_anchor;
            for dz in -(STEP - 1)..STEP {
                for dy in -(STEP - 1)..STEP {
                    for dx in -(STEP - 1)..STEP {
                        let a = coarse_anchor + glam::I64Vec3::new(dx, dy, dz);
                        let sum = score_at(a, best_sum);
                        if sum < best_sum {
                            (best_sum, best_anchor) = (sum, a);
                        }
                    }
                }
            }
            let anchor = grid.origin + best_anchor.as_vec3() * grid.cell;
            let score = best_sum as f64 / (offsets.len() as f64 * scale);
            let translation = anchor.as_dvec3() - scale * (rotation * centre.as_dvec3());
            (Sim64 { scale, rotation, translation }, score)
        })
        .collect();
    best.sort_by(|a, b| a.1.total_cmp(&b.1));
    best
}

/// The least cost of a region point in the search, in grid cells of the input: a point in a
/// cell holding surface is anywhere up to half a cell from it. Without this floor a template
/// shrunk to a few cells would find surface everywhere inside a mass of hair.
const SEARCH_FLOOR_CELLS: f32 = 0.3;

/// How far beyond `max_rotation_deg` a fit without landmarks may rotate the input before it
/// counts as implausible.
const UPRIGHT_SLACK_DEG: f32 = 15.0;

/// Start rotations of the multi-start search: the identity and rotations by 0.7·`max_deg`
/// about the 6 axis and 8 diagonal directions (any rotation within `max_deg` is then within
/// about 0.6·`max_deg` of a start).
fn start_rotations(max_deg: f32) -> Vec<DQuat> {
    let mut out = vec![DQuat::IDENTITY];
    if max_deg <= 0.0 {
        return out;
    }
    let angle = (0.7 * max_deg as f64).to_radians();
    for axis in 0..3 {
        for sign in [1.0, -1.0] {
            let mut a = DVec3::ZERO;
            a[axis] = sign;
            out.push(DQuat::from_axis_angle(a, angle));
        }
    }
    for i in 0..8 {
        let a = DVec3::new(
            if i & 1 == 0 { 1.0 } else { -1.0 },
            if i & 2 == 0 { 1.0 } else { -1.0 },
            if i & 4 == 0 { 1.0 } else { -1.0 },
        )
        .normalize();
        out.push(DQuat::from_axis_angle(a, angle));
    }
    out
}

/// The similarity mapping `input` into the frame of `bust` (the template): multi-start (or
/// landmark RANSAC) initialisation, then region-aware trimmed ICP; see the module docs.
///
/// `landmarks`: `(input landmarks, template landmarks)`, paired by index, in the input's
/// and the template's frames.
pub fn fit_to_bust(
    input: &Mesh,
    bust: &Mesh,
    landmarks: Option<(&[Vec3], &[Vec3])>,
    cfg: &FitConfig,
) -> Result<FitReport, FitError> {
    cfg.validate()?;
    let input = prepare(input, "input")?;
    let bust = prepare(bust, "template bust")?;
    let ri = rms_radius(&input.mesh)
        .ok_or_else(|| FitError::EmptyMesh { what: "input", why: "no triangle with a positive area".into() })?;
    let rt = rms_radius(&bust.mesh)
        .ok_or_else(|| FitError::EmptyMesh { what: "template bust", why: "no triangle with a positive area".into() })?;
    if !(ri > 0.0 && rt > 0.0) {
        return Err(FitError::EmptyMesh { what: "input", why: "all of its surface lies in one point".into() });
    }
    let input_sdf = MeshSdf::new(&input.mesh).map_err(|source| FitError::Index { what: "input", source })?;
    let points = region_points(&bust.mesh, cfg)?;
    let coarse = points.first(cfg.coarse_points);

    let (starts, ransac, lm_pairs, scale_range) = match landmarks {
        Some((input_lm, template_lm)) => {
            let fit = ransac_similarity(input_lm, template_lm, &cfg.ransac)?;
            let pairs = LandmarkPairs {
                template: fit.inliers.iter().map(|&i| template_lm[i].as_dvec3()).collect(),
                input: fit.inliers.iter().map(|&i| input_lm[i].as_dvec3()).collect(),
            };
            let start = fit.transform.to_f64().inverse();
            (vec![start], Some(fit), Some(pairs), (start.scale / 2.0, start.scale * 2.0))
        }
        None => {
            let grid = DistanceGrid::new(&input.mesh, cfg.search_grid_cells, cfg.seed)
                .ok_or_else(|| FitError::EmptyMesh { what: "input", why: "its surface cannot be sampled".into() })?;
            let bounds = input.mesh.bounds().unwrap_or_default();
            let mut found = search_starts(&points.first(cfg.search_points), &grid, bounds, ri / rt, cfg);
            found.truncate(cfg.search_starts.max(1));
            let guess = ri / rt;
            let range = (guess * cfg.scale_search_min as f64 / 2.0, guess * cfg.scale_search_max as f64 * 2.0);
            (found.into_iter().map(|f| f.0).collect(), None, None, range)
        }
    };
    let n_starts = starts.len();
    let best = if n_starts == 1 {
        starts[0]
    } else {
        let mut tried: Vec<IcpResult> = starts
            .iter()
            .map(|s| icp(&coarse, &input_sdf, *s, None, cfg.coarse_iterations, scale_range, cfg))
            .collect();
        tried.sort_by(|a, b| a.score.total_cmp(&b.score));
        tried.truncate(cfg.refine_starts.max(1));
        let refined = tried
            .iter()
            .map(|r| icp(&coarse, &input_sdf, r.input_from_template, None, cfg.icp_iterations, scale_range, cfg))
            .min_by(|a, b| a.score.total_cmp(&b.score));
        refined.map_or(starts[0], |r| r.input_from_template)
    };
    let initial = best;
    let result = icp(&points, &input_sdf, initial, lm_pairs.as_ref(), cfg.icp_iterations, scale_range, cfg);
    let transform = result.input_from_template.inverse();
    let landmark_rms_mm = lm_pairs.as_ref().filter(|l| !l.template.is_empty()).map(|l| {
        let sq: f64 = l.input.iter().zip(&l.template).map(|(i, t)| (transform.apply(*i) - *t).length_squared()).sum();
        ((sq / l.template.len() as f64).sqrt() * 1000.0) as f32
    });
    let report = FitReport {
        transform: transform.to_f32(),
        initial: initial.inverse().to_f32(),
        rms_mm: (result.rms_m * 1000.0) as f32,
        overlap_fraction: result.overlap_fraction as f32,
        hidden_fraction: result.hidden_fraction as f32,
        iterations: result.iterations,
        region_points: points.positions.len(),
        method: if ransac.is_some() { FitMethod::LandmarksIcp } else { FitMethod::Icp },
        starts: n_starts,
        landmarks: ransac.as_ref().map(|f| LandmarkReport {
            count: landmarks.map_or(0, |l| l.0.len()),
            inliers: f.inliers.clone(),
            ransac_rms_mm: f.rms_m * 1000.0,
            ransac_samples: f.samples,
        }),
        landmark_rms_mm,
        input_weld: input.weld,
    };
    // Without landmarks the input is taken to be upright within max_rotation_deg; a fit far
    // beyond that found some other surface.
    let rotation_deg = report.transform.rotation_angle_deg_to(&Similarity::identity());
    let max_rotation_deg = cfg.max_rotation_deg + UPRIGHT_SLACK_DEG;
    let mut problems = Vec::new();
    if report.rms_mm.is_nan() || report.rms_mm > cfg.max_rms_mm {
        problems.push(format!("trimmed RMS distance {:.1} mm, limit {:.1} mm", report.rms_mm, cfg.max_rms_mm));
    }
    // Hair only adds volume: a region point deep inside the input is covered, not missing.
    let accounted = report.overlap_fraction + report.hidden_fraction;
    if accounted < cfg.min_overlap_fraction {
        problems.push(format!(
            "{:.0} % of the body region within {} mm of the input's surface or under it, limit {:.0} %",
            accounted * 100.0,
            cfg.inlier_mm,
            cfg.min_overlap_fraction * 100.0
        ));
    }
    if report.overlap_fraction < cfg.min_exposed_fraction {
        problems.push(format!(
            "{:.0} % of the body region within {} mm of the input's surface, limit {:.0} %",
            report.overlap_fraction * 100.0,
            cfg.inlier_mm,
            cfg.min_exposed_fraction * 100.0
        ));
    }
    if landmarks.is_none() && rotation_deg > max_rotation_deg {
        problems.push(format!("rotated {rotation_deg:.0}° from upright, limit {max_rotation_deg:.0}°"));
    }
    if !problems.is_empty() {
        return Err(FitError::PoorFit {
            rms_mm: report.rms_mm,
            overlap_fraction: report.overlap_fraction,
            rotation_deg,
            problems: problems.join("; "),
            hint: if landmarks.is_some() {
                "check the landmarks (the same points, in the same order, on the input and on the template)"
            } else {
                "give facial landmarks for the coarse alignment"
            },
            report: Box::new(report),
        });
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DMat3;

    #[test]
    fn the_distance_transform_equals_a_brute_force_search() {
        let dims = [13, 7, 9];
        let n = dims[0] * dims[1] * dims[2];
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for density in [0.0, 0.002, 0.02, 0.3] {
            let occupied: Vec<bool> = (0..n).map(|_| rand::Rng::random::<f64>(&mut rng) < density).collect();
            let got = squared_distance_transform(&occupied, dims);
            let coords = |i: usize| [i % dims[0], (i / dims[0]) % dims[1], i / (dims[0] * dims[1])].map(|c| c as f32);
            for (i, got) in got.iter().enumerate() {
                let [x, y, z] = coords(i);
                let want = (0..n)
                    .filter(|&j| occupied[j])
                    .map(|j| {
                        let [a, b, c] = coords(j);
                        (a - x).powi(2) + (b - y).powi(2) + (c - z).powi(2)
                    })
                    .fold(1e20f32, f32::min);
                assert_eq!(*got, want, "density {density}, cell {i}");
            }
        }
    }

    #[test]
    fn point_to_plane_steps_solve_a_small_similarity_exactly_on_a_sphere() {
        // Points on a unit sphere, true map a small similarity; closest points on the moved
        // sphere: Gauss-Newton converges to it.
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let dirs: Vec<DVec3> = (0..200)
            .map(|_| {
                let v = DVec3::new(
                    rand::Rng::random_range(&mut rng, -1.0..1.0),
                    rand::Rng::random_range(&mut rng, -1.0..1.0),
                    rand::Rng::random_range(&mut rng, -1.0..1.0),
                );
                v.normalize()
            })
            .filter(|v| v.y > -0.2)
            .collect();
        let points = RegionPoints { positions: dirs.clone(), normals: dirs.clone() };
        let truth_centre = DVec3::new(0.05, -0.02, 0.03);
        let truth_radius = 1.07;
        let mut t = Sim64 { scale: 1.0, rotation: DQuat::IDENTITY, translation: DVec3::ZERO };
        let k: Vec<usize> = (0..dirs.len()).collect();
        for _ in 0..20 {
            let pairs: Vec<Pair> = dirs
                .iter()
                .map(|p| {
                    let m = t.apply(*p);
                    let q = truth_centre + (m - truth_centre).normalize() * truth_radius;
                    Pair { closest: q, distance: (q - m).length(), inside: false, aligned: true }
                })
                .collect();
            t = point_to_plane_step(&points, &pairs, &k, None, 0.0, &t).unwrap().0;
        }
        assert!((t.scale - truth_radius).abs() < 1e-9 && (t.translation - truth_centre).length() < 1e-9, "{t:?}");
    }

    #[test]
    fn the_cells_inside_a_closed_shell_are_not_outside() {
        // A hollow box of occupied cells (one open face on the second box) in a 12³ grid.
        let dims = [12, 12, 12];
        let index = |i: usize, j: usize, k: usize| i + 12 * (j + 12 * k);
        let mut occupied = vec![false; 12 * 12 * 12];
        for k in 2..10 {
            for j in 2..10 {
                for i in 2..10 {
                    let shell = [i, j, k].iter().any(|&c| c == 2 || c == 9);
                    occupied[index(i, j, k)] = shell;
                }
            }
        }
        let outside = outside_cells(&occupied, dims);
        for k in 0..12 {
            for j in 0..12 {
                for i in 0..12 {
                    let within = [i, j, k].iter().all(|&c| (3..9).contains(&c));
                    let c = index(i, j, k);
                    assert_eq!(outside[c], !within && !occupied[c], "{i} {j} {k}");
                }
            }
        }
        // A hole in the shell lets the outside in.
        occupied[index(5, 5, 9)] = false;
        assert!(outside_cells(&occupied, dims)[index(5, 5, 5)]);
    }

    #[test]
    fn hidden_points_steer_nothing_and_cost_little_where_outside_points_cost_much() {
        let pair = |distance: f64, inside: bool| Pair { closest: DVec3::ZERO, distance, inside, aligned: true };
        // 6 on the surface, 3 deep under hair, 1 far outside.
        let mut pairs: Vec<Pair> = (0..6).map(|i| pair(0.0005 * i as f64, i % 2 == 0)).collect();
        pairs.extend((0..3).map(|_| pair(0.03, true)));
        pairs.push(pair(0.03, false));
        let cfg = FitConfig { trim_fraction: 0.0, max_trim_fraction: 0.0, ..FitConfig::default() };
        let mut kept = kept_pairs(&pairs, 0.008, &cfg);
        kept.sort();
        assert_eq!(kept, vec![0, 1, 2, 3, 4, 5, 9]);
        // Moving the 3 covered points out of the input costs more than they cost hidden.
        let hidden = robust_cost(&pairs, 0.008, 0.02);
        for p in &mut pairs[6..9] {
            p.inside = false;
        }
        assert!(robust_cost(&pairs, 0.008, 0.02) > 1.5 * hidden);
    }

    #[test]
    fn jacobi_diagonalises_a_symmetric_matrix() {
        let a = [[4.0, 1.0, 2.0], [1.0, 3.0, 0.5], [2.0, 0.5, 1.0]];
        let (values, vectors) = jacobi_eigen(a);
        for k in 0..3 {
            let v = DVec3::from_array(vectors[k]);
            let av = DMat3::from_cols_array_2d(&a).transpose() * v;
            assert!((av - values[k] * v).length() < 1e-12, "{k}: {av} vs {}", values[k] * v);
            assert!((v.length() - 1.0).abs() < 1e-12);
        }
    }
}
