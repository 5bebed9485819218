//! Growing strands from roots under gravity, around a collider, per style.

use glam::Vec3;
use hairtool_geometry::bust::{Roots, HEAD_CENTRE};
use hairtool_strands::Hairstyle;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::collider::Collider;

/// A procedural hairstyle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Style {
    /// Long straight hair falling on the shoulders.
    Straight,
    /// Long hair with side-to-side waves.
    Wavy,
    /// Long hair in helical clumps (ringlets).
    Curly,
    /// Gathered at one tie behind the head, a tail hanging down the back.
    Ponytail,
    /// Two ties at the sides of the head.
    TwinPonytails,
    /// A short cut lying on the head.
    Short,
}

impl Style {
    pub const ALL: [Style; 6] =
        [Style::Straight, Style::Wavy, Style::Curly, Style::Ponytail, Style::TwinPonytails, Style::Short];

    /// The name used on the command line and in manifests.
    pub fn name(self) -> &'static str {
        match self {
            Style::Straight => "straight",
            Style::Wavy => "wavy",
            Style::Curly => "curly",
            Style::Ponytail => "ponytail",
            Style::TwinPonytails => "twin-ponytails",
            Style::Short => "short",
        }
    }

    /// Parses a name as printed by [`Style::name`] (also `twin_ponytails`, `twin`).
    pub fn from_name(s: &str) -> Option<Style> {
        let s = s.to_ascii_lowercase().replace('_', "-");
        Style::ALL.into_iter().find(|st| st.name() == s).or(match s.as_str() {
            "twin" | "twintails" => Some(Style::TwinPonytails),
            _ => None,
        })
    }
}

impl std::fmt::Display for Style {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Parameters of [`generate`].
#[derive(Debug, Clone)]
pub struct GenerateParams {
    pub style: Style,
    /// Points per strand (the USC datasets use 100).
    pub points_per_strand: usize,
    pub seed: u64,
    /// Multiplies every strand length.
    pub length_scale: f32,
}

impl GenerateParams {
    pub fn new(style: Style, seed: u64) -> Self {
        Self { style, points_per_strand: 100, seed, length_scale: 1.0 }
    }
}

/// Where strands are pulled to before they hang.
#[derive(Debug, Clone, Copy)]
enum Tie {
    None,
    /// One tie behind the head.
    Back(Vec3),
    /// Two ties; strands take the one on their side (x sign).
    Sides(Vec3),
}

/// The numbers that make a style.
#[derive(Debug, Clone, Copy)]
struct Profile {
    length_m: (f32, f32),
    /// Downward pull per metre of growth (1/m).
    gravity_per_m: f32,
    /// Arc length over which gravity ramps in (root stiffness), metres.
    stiff_m: f32,
    /// Weight of the combing direction at the root.
    comb: f32,
    /// Weight of the scalp normal at the root (how much hair stands up).
    lift: f32,
    /// Distance kept from the bust, metres: (min, max) over strands, layered.
    clearance_m: (f32, f32),
    /// Waves: (amplitude, wavelength) in metres.
    wave: Option<(f32, f32)>,
    /// Curls: (radius, period) in metres.
    curl: Option<(f32, f32)>,
    tie: Tie,
}

fn profile(style: Style) -> Profile {
    let long = Profile {
        length_m: (0.26, 0.34),
        gravity_per_m: 40.0,
        stiff_m: 0.03,
        comb: 1.2,
        lift: 0.6,
        clearance_m: (0.0015, 0.012),
        wave: None,
        curl: None,
        tie: Tie::None,
    };
    match style {
        Style::Straight => long,
        Style::Wavy => Profile { wave: Some((0.009, 0.07)), ..long },
        Style::Curly => {
            Profile { length_m: (0.22, 0.30), curl: Some((0.011, 0.028)), clearance_m: (0.002, 0.018), ..long }
        }
        Style::Ponytail => Profile {
            length_m: (0.22, 0.30),
            clearance_m: (0.0015, 0.004),
            tie: Tie::Back(Vec3::new(0.0, 1.80, -0.125)),
            ..long
        },
        Style::TwinPonytails => Profile {
            length_m: (0.20, 0.26),
            clearance_m: (0.0015, 0.004),
            tie: Tie::Sides(Vec3::new(0.095, 1.81, -0.06)),
            ..long
        },
        Style::Short => Profile {
            length_m: (0.045, 0.075),
            stiff_m: 0.015,
            comb: 2.0,
            lift: 0.25,
            gravity_per_m: 20.0,
            clearance_m: (0.0015, 0.006),
            ..long
        },
    }
}

/// Grows one strand per root. Deterministic for a given seed and roots (each strand has its own
/// RNG stream, so the result does not depend on thread scheduling).
pub fn generate(params: &GenerateParams, roots: &Roots, collider: &dyn Collider) -> Hairstyle {
    let prof = profile(params.style);
    let n = params.points_per_strand.max(2);
    let clumps = clump_assignment(roots, params.seed);
    let strands: Vec<Vec<Vec3>> = (0..roots.positions.len())
        .into_par_iter()
        .map(|i| {
            let mut rng = ChaCha8Rng::seed_from_u64(params.seed ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
            let mut clump_rng = ChaCha8Rng::seed_from_u64(params.seed.wrapping_add(clumps[i] as u64 * 7919));
            let root = roots.positions[i];
            let normal = if roots.normals[i].length_squared() > 0.5 { roots.normals[i] } else { collider.normal(root) };
            grow_strand(&prof, params.length_scale, n, root, normal, collider, &mut rng, &mut clump_rng)
        })
        .collect();
    Hairstyle::from_strands(strands)
}

/// Assigns each root to one of about `len / 40` clumps (nearest seed root).
fn clump_assignment(roots: &Roots, seed: u64) -> Vec<usize> {
    let n = roots.positions.len();
    if n == 0 {
        return Vec::new();
    }
    let k = (n / 40).max(1);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xC1u64);
    let centres: Vec<Vec3> = (0..k).map(|_| roots.positions[rng.random_range(0..n)]).collect();
    roots
        .positions
        .par_iter()
        .map(|p| {
            let mut best = (f32::MAX, 0);
            for (c, q) in centres.iter().enumerate() {
                let d = p.distance_squared(*q);
                if d < best.0 {
                    best = (d, c);
                }
            }
            best.1
        })
        .collect()
}

/// Direction hair is combed at a root: away from a centre parting (sideways), down, and back
/// at the front so the face stays free; along the scalp.
fn comb_direction(root: Vec3, normal: Vec3) -> Vec3 {
    let side = if root.x >= 0.0 { 1.0 } else { -1.0 };
    let front = ((root.z - HEAD_CENTRE.z) / 0.11).clamp(0.0, 1.0);
    let want = Vec3::new(side * (0.05 + 1.15 * front), -0.6, -0.6 * front - 0.2);
    let tangent = want - normal * want.dot(normal);
    tangent.normalize_or(Vec3::NEG_Y)
}

/// A keep-out volume in front of the face used while growing (not a collider of the final
/// strands): hair that would fall over the face slides to the sides instead.
fn face_shield(p: Vec3) -> f32 {
    hairtool_geometry::bust::ellipsoid(p, Vec3::new(0.0, 1.62, 0.10), Vec3::new(0.07, 0.17, 0.10))
}

/// The bust plus the face shield, for growing.
struct Growing<'a>(&'a dyn Collider);

impl Collider for Growing<'_> {
    fn distance(&self, p: Vec3) -> f32 {
        self.0.distance(p).min(face_shield(p))
    }
}

/// Moves `p` out of the collider until it is `clearance` outside.
fn push_out(p: Vec3, clearance: f32, collider: &dyn Collider) -> Vec3 {
    let mut p = p;
    for _ in 0..3 {
        let d = collider.distance(p);
        if d >= clearance {
            break;
        }
        p += collider.normal(p) * (clearance - d);
    }
    p
}

#[allow(clippy::too_many_arguments)]
fn grow_strand(
    prof: &Profile,
    length_scale: f32,
    n: usize,
    root: Vec3,
    normal: Vec3,
    collider: &dyn Collider,
    rng: &mut ChaCha8Rng,
    clump_rng: &mut ChaCha8Rng,
) -> Vec<Vec3> {
    let layer: f32 = rng.random::<f32>().powf(0.7);
    let clearance = prof.clearance_m.0 + (prof.clearance_m.1 - prof.clearance_m.0) * layer;
    let root = root + normal * 0.001;
    let tail = rng.random_range(prof.length_m.0..prof.length_m.1) * length_scale;
    let tie = match prof.tie {
        Tie::None => None,
        Tie::Back(t) => Some(t),
        Tie::Sides(t) => Some(Vec3::new(if root.x >= 0.0 { t.x } else { -t.x }, t.y, t.z)),
    };
    // Ponytail strands first travel over the head to the tie (about 1.3 × the chord).
    let to_tie = tie.map_or(0.0, |t| 1.3 * root.distance(t));
    let length = to_tie + tail;
    let step = length / (n - 1) as f32;
    let comb = comb_direction(root, normal);
    let mut dir = (normal * prof.lift + comb * prof.comb).normalize_or(Vec3::NEG_Y);
    if let Some(t) = tie {
        dir = (normal * 0.3 + (t - root).normalize_or_zero()).normalize_or(Vec3::NEG_Y);
    }
    // Spread of a tail around the bundle axis.
    let spread =
        Vec3::new(rng.random_range(-1.0..1.0), rng.random_range(-0.3..0.3), rng.random_range(-1.0..1.0)) * 0.012;
    let growing = Growing(collider);
    let mut reached_tie = tie.is_none();
    let mut base = Vec::with_capacity(n);
    base.push(root);
    let mut p = root;
    for k in 1..n {
        let s = k as f32 * step;
        if let (Some(t), false) = (tie, reached_tie) {
            let pull = (t - p).normalize_or_zero();
            dir = (dir * 0.4 + pull).normalize_or(dir);
            if p.distance(t) < 0.015 || s > to_tie {
                reached_tie = true;
            }
        } else {
            let since = if tie.is_some() { (s - to_tie).max(0.0) } else { s };
            let ramp = (since / prof.stiff_m).clamp(0.15, 1.0);
            dir = (dir + Vec3::NEG_Y * prof.gravity_per_m * ramp * step).normalize_or(Vec3::NEG_Y);
            if tie.is_some() {
                // Fan the tail out slowly around its axis.
                dir = (dir + spread * step * 8.0).normalize_or(dir);
            }
        }
        let mut next = push_out(p + dir * step, clearance, &growing);
        let moved = next - p;
        if moved.length() > 1e-9 {
            dir = moved.normalize();
            next = p + dir * step;
        }
        next = push_out(next, clearance * 0.8, &growing);
        base.push(next);
        p = next;
    }
    let mut pts = displace(prof, &base, normal, step, rng, clump_rng);
    let min_clear = 0.001;
    for q in pts.iter_mut().skip(1) {
        *q = push_out(*q, min_clear, collider);
    }
    pts
}

/// Adds waves or helical curls along the grown path, in a rotation-minimising frame.
fn displace(
    prof: &Profile,
    base: &[Vec3],
    root_normal: Vec3,
    step: f32,
    rng: &mut ChaCha8Rng,
    clump_rng: &mut ChaCha8Rng,
) -> Vec<Vec3> {
    if prof.wave.is_none() && prof.curl.is_none() {
        return base.to_vec();
    }
    let n = base.len();
    let tangent = |i: usize| (base[(i + 1).min(n - 1)] - base[i.saturating_sub(1)]).normalize_or(Vec3::NEG_Y);
    let t0 = tangent(0);
    let mut normal = (root_normal - t0 * root_normal.dot(t0)).normalize_or(t0.any_orthonormal_vector());
    let mut prev_t = t0;
    let phase = clump_rng.random_range(0.0..std::f32::consts::TAU) + rng.random_range(-0.3..0.3);
    let size_jitter = clump_rng.random_range(0.8..1.2);
    let mut out = Vec::with_capacity(n);
    for (i, &at) in base.iter().enumerate() {
        let t = tangent(i);
        // Parallel transport of the normal from the previous tangent.
        let axis = prev_t.cross(t);
        if axis.length() > 1e-6 {
            let angle = prev_t.dot(t).clamp(-1.0, 1.0).acos();
            normal = glam::Quat::from_axis_angle(axis.normalize(), angle) * normal;
        }
        normal = (normal - t * normal.dot(t)).normalize_or(t.any_orthonormal_vector());
        prev_t = t;
        let binormal = t.cross(normal);
        let s = i as f32 * step;
        let ramp = (s / 0.04).clamp(0.0, 1.0);
        let mut off = Vec3::ZERO;
        if let Some((amp, wavelength)) = prof.wave {
            let a = amp * size_jitter * ramp;
            off += binormal * a * (std::f32::consts::TAU * s / (wavelength * size_jitter) + phase).sin();
        }
        if let Some((radius, period)) = prof.curl {
            let r = radius * size_jitter * ramp;
            let th = std::f32::consts::TAU * s / (period * size_jitter) + phase;
            off += (normal * th.cos() + binormal * th.sin()) * r;
        }
        out.push(at + off);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::collider::AnalyticCollider;
    use hairtool_geometry::bust::{bust_sdf, is_scalp, procedural_bust, sample_roots};

    fn turning(s: &[Vec3]) -> f32 {
        s.windows(3)
            .map(|w| {
                let (a, b) = ((w[1] - w[0]).normalize_or_zero(), (w[2] - w[1]).normalize_or_zero());
                a.dot(b).clamp(-1.0, 1.0).acos()
            })
            .sum()
    }

    fn median(mut v: Vec<f32>) -> f32 {
        v.sort_by(f32::total_cmp);
        v[v.len() / 2]
    }

    #[test]
    fn every_style_stays_outside_the_bust_and_curly_turns_more() {
        let bust = procedural_bust(5.0);
        let roots = sample_roots(&bust, 400, 1, is_scalp);
        let collider = AnalyticCollider(bust_sdf);
        let mut turn = std::collections::HashMap::new();
        for style in Style::ALL {
            let hair = generate(&GenerateParams::new(style, 1), &roots, &collider);
            assert_eq!(hair.num_strands(), 400);
            assert!(hair.strand_lengths().all(|n| n == 100));
            let inside = hair.points().iter().filter(|p| bust_sdf(**p) < 0.0).count();
            assert!(
                (inside as f64) < 0.001 * hair.num_points() as f64,
                "{style}: {inside} of {} points inside",
                hair.num_points()
            );
            assert!(hair.points().iter().all(|p| p.is_finite()));
            turn.insert(style, median(hair.strands().map(turning).collect()));
            let again = generate(&GenerateParams::new(style, 1), &roots, &collider);
            assert_eq!(hair, again, "{style} is deterministic");
        }
        assert!(turn[&Style::Curly] > 2.0 * turn[&Style::Straight], "{turn:?}");
        assert!(turn[&Style::Wavy] > turn[&Style::Straight], "{turn:?}");
    }

    #[test]
    fn style_names_round_trip() {
        for s in Style::ALL {
            assert_eq!(Style::from_name(s.name()), Some(s));
        }
        assert_eq!(Style::from_name("twin_ponytails"), Some(Style::TwinPonytails));
        assert_eq!(Style::from_name("bald"), None);
    }
}
