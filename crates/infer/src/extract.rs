//! Hybrid strand extraction from the (corrected) orientation field (SPEC §4 step 6, the
//! paper's "Strands Extraction"): guide strands `G` grown CT2Hair-style from the field's point
//! cloud, plus extra strands `E` advected from the scalp roots that `G` leaves uncovered.
//!
//! 1. **Mean-shift** (CT2Hair, after Nam et al. 2019). Each hair sample `(x, o)` is shifted
//!    towards the weighted mean of the hair samples within `mean_shift_radius_mm` whose
//!    orientation is within `mean_shift_max_angle_deg` of `o` as lines, with an Epanechnikov
//!    kernel on the distance **perpendicular** to `o`, and only perpendicular to `o` (points
//!    slide across strands onto their centre-lines, not along them). The orientation becomes
//!    the kernel-weighted mean of the sign-aligned neighbour orientations, and its sign the
//!    sign of the un-aligned (decoded) mean: a sample whose decoded sign is the odd one out in
//!    its neighbourhood is flipped. `mean_shift_iterations` rounds at most, fewer once a round
//!    moves the sample by less than 1 % of a voxel and turns it by less than 0.5°
//!    (non-blurring: neighbours are always the original samples, read through the field's
//!    dense lookup, no search structure). On a decoded field the voxel density is uniform
//!    inside the hair, so the shift mostly pulls the boundary layer inwards and the
//!    orientation smoothing and sign vote dominate (unlike CT2Hair's CT density, which
//!    concentrates on the strands).
//! 2. **Segment tracing.** Hair samples are visited in a seeded random order; a sample whose
//!    cell of a `segment_spacing_mm` grid no segment has crossed yet (and whose mean-shifted
//!    position is outside the bust) seeds a segment: traced both ways from its mean-shifted
//!    position along the mean-shifted field, `segment_points` steps each way at most, under
//!    the stopping rules below. Every cell a segment crosses is marked, so segments tile the
//!    hair volume about `segment_spacing_mm` apart. Each segment is oriented root → tip by the
//!    vote `Σ tangent · decoded orientation` along it.
//! 3. **Guided growing.** Candidate links tail(a) → head(b) join segment ends within
//!    `connect_radius_mm` whose tangents agree within `connect_max_angle_deg`, with the gap
//!    going forward and its straight fill inside the hair and outside the bust; links are
//!    accepted greedily by cost (gap / radius + tangent disagreement + gap bend), each end at
//!    most once, never closing a cycle (union-find). The chains are then grown at both ends
//!    by advection in the mean-shifted field until a stopping rule fires (towards the root
//!    that is normally the scalp: growing towards the root stops at the bust, it does not
//!    glide). The root is the end nearer a scalp root; a chain becomes a guide when that end
//!    is within `scalp_snap_mm` of a scalp root not claimed by a longer guide (longest
//!    first: complete strands beat fragments), or of one claimed already when its tip lies
//!    more than `duplicate_tip_mm` from the tip of every guide there (at most
//!    `max_guides_per_root`: the chains through a ponytail's tail all grow back through the
//!    tie to a few roots, and they are the tail). Guides cover the scalp roots within
//!    `coverage_radius_mm` of their own root. Guide roots are where the growing met the
//!    scalp, not moved onto the root they claim.
//! 4. **Extra strands.** From every root not covered, forward advection in the field as given
//!    (the corrected field, SPEC §4 step 6), in parallel.
//!
//! **Advection** (both for growing and for the extra strands) is a midpoint (RK2) step of
//! `step_mm` in the field around the current heading (trilinear, see
//! [`Field::orientation_near`]). With `signed_advection` the field's sign is followed: nodes
//! whose orientation opposes the heading are left out of the blend (growing towards the root
//! reads the reversed field), so a strand does not run backwards along hair flowing the other
//! way beside it; without, every node is flipped to agree (a line field). Where no node
//! agrees (or none is hair) the step goes straight on, counted as outside the hair. Where the
//! field turns from the heading by more than `acos(min_dot)` (MonoHair's 0.8) the heading
//! turns by that angle instead, for up to `turn_steps` consecutive steps (a tight bend such as
//! the hair's turn at a ponytail's tie), and the trace stops after that. A next point outside
//! the hair is first moved sideways towards hair agreeing with the heading within
//! `recentre_mm` of its line, by at most `step_mm · tan(recentre_max_deg)` a step, unless the
//! hair around lies behind it (it leaves through the end of the hair): a thin layer's field
//! holds nothing that pulls a drifting strand back onto it. It stops too when it
//! has been outside the hair volume (the nearest node is not a hair sample) for more than
//! `max_gap_mm` (the part outside is then dropped; `lookahead_gap_mm` instead where, as it
//! leaves the hair, a hair node agreeing with the heading lies ahead on it within that
//! distance: a hole the hair goes on beyond), when the next point
//! is inside the bust (`bust_sdf < 0`), where the field is absent, or at `max_points`. Tracing towards the tip,
//! a next point less than half a voxel inside the bust is pushed back onto its surface
//! (along the gradient of `bust_sdf`) instead: near the scalp the corrected field is
//! tangent to it and a straight step is a chord, so hair lying on the head glides along it;
//! deeper, the trace stops. The bust is asked only where the strand may have come within
//! reach of it (80 % of the last distance it returned, minus the steps since). Near a root the scalp is where the decoded class changes from
//! body to hair, so for the first two voxels of arc length from a root the hair test is
//! waived (and, where no field is there yet, the step goes straight on).
//!
//! **Initial heading at a root.** The field's line at the root (its samples aligned with the
//! heaviest one), with its sign taken from the geometry when that is unambiguous
//! (`|o·n| > 0.3` for the bust's outward normal `n = ∇bust_sdf`: hair leaves the scalp, never
//! enters it) and otherwise (hair lying tangent on the scalp) from the vote of the decoded
//! signs of the hair samples within two voxels. Roots whose surroundings (up to two voxels
//! outwards) hold no hair get no strand.
//!
//! **Cost.** Mean-shift is `O(hair samples · (2·radius / voxel + 1)³ · iterations)` reading the
//! dense lookup (the default 4 mm radius suits 2 mm voxels: 125 nodes per sample; at 1 mm
//! voxels it is 729, so scale the radius with the voxel); tracing, linking and advection are
//! linear in the samples, segments and roots (hash grids and a dense bitset, no all-pairs
//! search; only the candidate links, a few per segment, are sorted); the stages are parallel
//! where the work is independent (mean-shift, linking, growing, extra strands).

use std::collections::HashMap;
use std::time::Instant;

use glam::{IVec3, Vec3};
use hairtool_strands::Hairstyle;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::field::Field;

/// Parameters of [`extract_strands`]. Lengths in millimetres.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExtractConfig {
    /// Advection and tracing step (about one voxel of the field).
    pub step_mm: f32,
    /// Most points of a strand (root included).
    pub max_points: usize,
    /// Stop when the next step direction · the current one falls below this (MonoHair: 0.8).
    pub min_dot: f32,
    /// Strands with fewer points are dropped.
    pub min_strand_points: usize,
    /// At most this many of the given roots are used (an even stride through them).
    pub roots: usize,
    /// Grow guide strands `G` (steps 1–3); when false only the advected strands `E` are made.
    pub guide_strands: bool,
    /// Mean-shift kernel radius.
    pub mean_shift_radius_mm: f32,
    /// Mean-shift rounds.
    pub mean_shift_iterations: usize,
    /// Neighbours whose line orientation differs more are ignored by the mean-shift.
    pub mean_shift_max_angle_deg: f32,
    /// Most steps of a segment each way from its seed.
    pub segment_points: usize,
    /// Cell of the grid whose crossed cells seed no further segment (spacing of the segments).
    pub segment_spacing_mm: f32,
    /// Segment ends farther apart are not linked.
    pub connect_radius_mm: f32,
    /// Segment ends whose tangents differ more (or whose gap bends more) are not linked.
    pub connect_max_angle_deg: f32,
    /// A grown chain is a guide when its root end is this close to a scalp root.
    pub scalp_snap_mm: f32,
    /// Scalp roots this close to a guide's root get no extra strand.
    pub coverage_radius_mm: f32,
    /// A chain whose root end snaps to a root a longer guide has claimed is kept as well when
    /// its tip is farther than this from the tip of every guide kept at that root (0: never):
    /// the chains through a ponytail's tail grow back through the tie to a few roots, and one
    /// guide per root left most of a wide tail empty (oracle twin-ponytails_0004: truth within
    /// 5 mm 83 → 98 %, IoU 0.88 → 0.94 at 8 mm).
    pub duplicate_tip_mm: f32,
    /// Most guides kept at one scalp root (with `duplicate_tip_mm`).
    pub max_guides_per_root: usize,
    /// An extra strand that leaves the hair (or the field) within this distance of a guide
    /// point heading its way (see `join_min_dot`) goes on along that guide's remaining path,
    /// kept at its offset (0: never): guided growing past the holes a guide got through (at
    /// 4 mm, one grid cell, the oracle ponytails' median lengths from −17.8 and −15.4 % of the
    /// truth's to −16.4 and −15.0 %).
    pub join_guide_mm: f32,
    /// A guide heads the strand's way when its tangent · the strand's heading is at least this.
    pub join_min_dot: f32,
    /// A trace crosses gaps of the hair volume up to this long (0: it stops where it leaves
    /// the hair). Thin hair (a layer on the scalp, a ponytail) is hair at only some nodes of a
    /// 4 mm grid; 8 mm (two such cells) raised the demo model's short case from IoU 0.46 to
    /// 0.57 and the truth covered within 5 mm from 47 % to 63 %.
    pub max_gap_mm: f32,
    /// A trace leaving the hair may cross a gap up to this long instead of `max_gap_mm` when
    /// hair agreeing with its heading (see `lookahead_min_dot`) lies ahead on the heading
    /// within this distance: the holes of a ponytail's tie on a 4 mm grid, crossed by hair
    /// that goes on beyond them (16 mm: the oracle ponytails' median strand lengths from 26 and
    /// 22 % short of the truth's to 17 and 15 %, IoU and coverage elsewhere kept; a blanket
    /// 16 mm `max_gap_mm` lost coverage). Not longer than `max_gap_mm`: off.
    pub lookahead_gap_mm: f32,
    /// Hair ahead agrees with the heading when its node's orientation · the heading is at
    /// least this (with `signed_advection`; otherwise its absolute value, as lines).
    pub lookahead_min_dot: f32,
    /// A step that would leave the hair is moved sideways (perpendicular to the heading)
    /// towards the nearest hair node within this distance of its line that agrees with the
    /// heading by `lookahead_min_dot` (0: never; 4 mm, one cell of the default grid). The field
    /// follows a thin layer (the hair lying on the scalp towards a ponytail's tie, one or two
    /// nodes thick) but holds nothing that pulls a strand back onto it: a step along it drifts
    /// off the layer's nodes though the hair goes on beside it (the oracle twin-ponytails_0010:
    /// half of the strands ended 20–80 mm before the tie, 2 mm from a hair node, heading along
    /// the field, where the truth goes on).
    pub recentre_mm: f32,
    /// No sideways move where the hair nodes around the step lie behind it: where the
    /// direction to their centroid · the heading is below −this, the strand leaves through the
    /// end of the hair (the tips of a hanging bundle, the outer surface short hair points out
    /// of), not off the side of a layer, and stops as before.
    pub recentre_end_dot: f32,
    /// The sideways move of one step is at most `step_mm · tan(recentre_max_deg)`: a strand
    /// off the layer comes back over a few steps (crossing the gap meanwhile) instead of
    /// jumping a node's distance, which kinks it. 15°: half a cell of the default grid is made
    /// up within `max_gap_mm` (tan 15° ≈ 2 mm / 8 mm).
    pub recentre_max_deg: f32,
    /// Advection follows the field's sign (root → tip): nodes whose orientation opposes the
    /// current heading are left out of the blend instead of flipped, so a strand does not run
    /// backwards along hair flowing the other way beside it (the nape hair going up to a
    /// ponytail's tie and the tail hanging from it).
    pub signed_advection: bool,
    /// Where the field turns from the heading by more than `acos(min_dot)`, the heading turns
    /// by that much instead of the trace stopping, for up to this many consecutive steps
    /// (0: stop at once): a tight bend, like the turn of the hair at a ponytail's tie, is
    /// followed over a few steps; a field that keeps turning away still stops the trace.
    pub turn_steps: usize,
    /// Seed of the segment seeding order.
    pub seed: u64,
}

impl Default for ExtractConfig {
    fn default() -> Self {
        Self {
            step_mm: 2.0,
            max_points: 300,
            min_dot: 0.8,
            min_strand_points: 5,
            roots: 10_000,
            guide_strands: true,
            mean_shift_radius_mm: 4.0,
            mean_shift_iterations: 3,
            mean_shift_max_angle_deg: 30.0,
            segment_points: 12,
            segment_spacing_mm: 4.0,
            connect_radius_mm: 6.0,
            connect_max_angle_deg: 30.0,
            scalp_snap_mm: 4.0,
            coverage_radius_mm: 2.0,
            duplicate_tip_mm: 8.0,
            max_guides_per_root: 4,
            join_guide_mm: 4.0,
            join_min_dot: 0.9,
            max_gap_mm: 8.0,
            lookahead_gap_mm: 16.0,
            lookahead_min_dot: 0.9,
            recentre_mm: 4.0,
            recentre_end_dot: 0.5,
            recentre_max_deg: 15.0,
            signed_advection: true,
            turn_steps: 3,
            seed: 0,
        }
    }
}

/// Why an advected strand stopped (counted in [`ExtractReport`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// The next point's nearest node is not a hair sample.
    LeftHair,
    /// The next direction turned more than `acos(min_dot)` from the current one.
    Turned,
    /// The next point is inside the bust.
    Bust,
    /// No hair sample around the current point.
    NoField,
    /// The strand has `max_points` points (or the segment its steps).
    MaxPoints,
}

/// Counts of [`StopReason`]s.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct StopCounts {
    pub left_hair: usize,
    pub turned: usize,
    pub bust: usize,
    pub no_field: usize,
    pub max_points: usize,
}

impl StopCounts {
    fn add(&mut self, r: StopReason) {
        match r {
            StopReason::LeftHair => self.left_hair += 1,
            StopReason::Turned => self.turned += 1,
            StopReason::Bust => self.bust += 1,
            StopReason::NoField => self.no_field += 1,
            StopReason::MaxPoints => self.max_points += 1,
        }
    }
}

/// What [`extract_strands`] did, stage by stage.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ExtractReport {
    /// Hair samples of the field.
    pub hair_samples: usize,
    /// Roots used (after the `roots` cap).
    pub roots_used: usize,
    /// Mean distance the mean-shift moved the hair samples.
    pub mean_shift_mean_move_mm: f32,
    /// Mean angle between decoded and mean-shifted orientations (as lines).
    pub mean_shift_mean_turn_deg: f32,
    /// Decoded signs the mean-shift flipped to agree with their neighbourhood.
    pub mean_shift_sign_flips: usize,
    /// Segments traced.
    pub segments: usize,
    /// Links accepted between segments.
    pub links: usize,
    /// Chains of linked segments (guide candidates).
    pub chains: usize,
    /// Chains dropped because their root end is not near a scalp root.
    pub chains_unrooted: usize,
    /// Chains dropped because a longer guide claimed the same root.
    pub chains_duplicate: usize,
    /// Chains kept beside a longer guide at the same root (`duplicate_tip_mm`).
    pub chains_duplicate_kept: usize,
    /// Extra strands that went on along a guide (`join_guide_mm`).
    pub extra_joined: usize,
    /// Roots covered by the guides (no extra strand).
    pub roots_covered_by_guides: usize,
    /// Roots with no hair around them (no strand).
    pub roots_without_hair: usize,
    /// Roots whose advected strand was shorter than `min_strand_points` (dropped).
    pub extra_too_short: usize,
    /// Why the extra strands stopped.
    pub extra_stops: StopCounts,
    /// Points of the output.
    pub points: usize,
    pub mean_shift_ms: f64,
    pub segments_ms: f64,
    pub guides_ms: f64,
    pub extra_ms: f64,
}

/// The extracted hairstyle: guides first, then the extra strands.
#[derive(Debug, Clone)]
pub struct ExtractResult {
    /// `G ∪ E`, root → tip, metres; strands `0..guide_count` are the guides.
    pub hairstyle: Hairstyle,
    pub guide_count: usize,
    pub extra_count: usize,
    pub report: ExtractReport,
}

/// A field's sample lattice read with replacement orientations (the decoded ones, or the
/// mean-shifted ones), as a line field.
#[derive(Clone, Copy)]
struct LineField<'a> {
    field: &'a Field,
    orientation: &'a [Vec3],
    /// Nodes whose orientation opposes the heading are left out of the blend (see
    /// [`ExtractConfig::signed_advection`]) instead of flipped.
    signed: bool,
    /// Every orientation read negated: the field as seen tracing towards the root.
    reversed: bool,
}

impl LineField<'_> {
    /// Orientation of sample `s`, negated when the field is `reversed`.
    fn orientation(&self, s: usize) -> Vec3 {
        let o = self.orientation[s];
        if self.reversed {
            -o
        } else {
            o
        }
    }

    /// Trilinear blend over the hair nodes around `p`; each orientation flipped to agree with
    /// `heading` (or, `signed`, left out when it opposes it) unless `heading` is zero (then
    /// the signs are kept as they are). Unnormalised.
    fn blend(&self, p: Vec3, heading: Vec3) -> Vec3 {
        self.field
            .hair_corners(p)
            .map(|(s, w)| {
                let o = self.orientation(s);
                if heading == Vec3::ZERO || o.dot(heading) >= 0.0 {
                    w * o
                } else if self.signed {
                    Vec3::ZERO
                } else {
                    -w * o
                }
            })
            .sum()
    }

    /// Decoded orientation of the heaviest hair node around `p` (a reference to align the
    /// others with where no heading is known yet).
    fn dominant(&self, p: Vec3) -> Option<Vec3> {
        let heaviest =
            self.field.hair_corners(p).fold(
                None,
                |best: Option<(usize, f32)>, (s, w)| if best.is_none_or(|b| w > b.1) { Some((s, w)) } else { best },
            );
        heaviest.map(|(s, _)| self.orientation(s))
    }

    /// Vote of the decoded signs of the hair nodes within `reach` nodes of `p` on the line
    /// `o`: positive when most agree with `o` (each weighted by how parallel it is).
    fn sign_vote(&self, p: Vec3, o: Vec3, reach: i64) -> f32 {
        self.field.hair_within(p, reach).map(|s| self.orientation(s).dot(o)).sum()
    }

    /// `true` when sample `s`'s orientation agrees with `heading` (unit) by at least `min_dot`
    /// (as lines unless `signed`).
    fn agrees(&self, s: usize, heading: Vec3, min_dot: f32) -> bool {
        let c = self.orientation(s).dot(heading);
        (if self.signed { c } else { c.abs() }) >= min_dot
    }

    /// `true` when `p` rounds to a hair node whose orientation agrees with `heading` (unit)
    /// by at least `min_dot` (as lines unless `signed`).
    fn agrees_at(&self, p: Vec3, heading: Vec3, min_dot: f32) -> bool {
        self.field.nearest_sample(p).is_some_and(|s| self.field.hair[s] && self.agrees(s, heading, min_dot))
    }

    /// Unit line-field direction at `p` agreeing with `heading`.
    fn aligned(&self, p: Vec3, heading: Vec3) -> Option<Vec3> {
        let acc = self.blend(p, heading);
        let len = acc.length();
        (len > 1e-6).then(|| acc / len)
    }
}

/// Fraction of a bust distance trusted as free space (bust SDFs of meshes sampled on grids,
/// or analytic bounds like the procedural bust's, are only about 1-Lipschitz).
const SDF_SAFETY: f32 = 0.8;

/// Advection in a line field with the stopping rules of the module docs.
struct Tracer<'a> {
    lines: LineField<'a>,
    bust_sdf: &'a (dyn Fn(Vec3) -> f32 + Sync),
    step_m: f32,
    min_dot: f32,
    /// Penetrations of the bust up to this deep are pushed back onto its surface.
    glide_m: f32,
    /// Outside the hair volume a trace goes on for up to this far (straight where no field is
    /// near), so a gap between hair nodes does not end a strand; what it has traced outside
    /// the hair when it stops is dropped.
    gap_m: f32,
    /// The longer gap crossed where agreeing hair lies ahead within it, and the agreement.
    lookahead_m: f32,
    lookahead_min_dot: f32,
    /// Steps leaving the hair are moved up to this far sideways onto it (see [`Tracer::recentre`]).
    recentre_m: f32,
    /// No move where the hair around lies behind the step by more than this (see [`Tracer::recentre`]).
    recentre_end_dot: f32,
    /// The longest sideways move of one step (`step · tan(recentre_max_deg)`).
    recentre_cap_m: f32,
    /// Consecutive steps that may turn by the limit instead of stopping.
    turn_steps: usize,
}

/// `t` (unit) turned towards `o` (unit) by the angle `acos(min_dot)` (`o` itself when that is
/// closer; `t` when `o` is opposite or parallel to it).
fn turn_towards(t: Vec3, o: Vec3, min_dot: f32) -> Vec3 {
    let c = min_dot.clamp(-1.0, 1.0);
    if o.dot(t) >= c {
        return o;
    }
    let perp = (o - o.dot(t) * t).normalize_or_zero();
    if perp == Vec3::ZERO {
        return t;
    }
    (t * c + perp * (1.0 - c * c).sqrt()).normalize_or(t)
}

impl<'a> Tracer<'a> {
    /// The tracer of `cfg`'s step, turn limit and gap allowance on `lines`; shallow bust
    /// penetrations up to half a voxel glide.
    fn new(lines: LineField<'a>, bust_sdf: &'a (dyn Fn(Vec3) -> f32 + Sync), cfg: &ExtractConfig) -> Self {
        Self {
            lines,
            bust_sdf,
            step_m: cfg.step_mm / 1000.0,
            min_dot: cfg.min_dot,
            glide_m: 0.5 * lines.field.grid.cell_m,
            gap_m: cfg.max_gap_mm / 1000.0,
            lookahead_m: cfg.lookahead_gap_mm / 1000.0,
            lookahead_min_dot: cfg.lookahead_min_dot,
            recentre_m: cfg.recentre_mm.max(0.0) / 1000.0,
            recentre_end_dot: cfg.recentre_end_dot,
            recentre_cap_m: cfg.step_mm / 1000.0 * cfg.recentre_max_deg.clamp(0.0, 89.0).to_radians().tan(),
            turn_steps: cfg.turn_steps,
        }
    }

    /// Steps a trace leaving the hair at `p` with heading `t` (unit) may take outside it: the
    /// look-ahead gap's where a hair node agreeing with `t` lies on the heading within it,
    /// `gap_m`'s otherwise.
    fn gap_steps(&self, p: Vec3, t: Vec3) -> usize {
        let short = (self.gap_m / self.step_m).floor() as usize;
        let long = (self.lookahead_m / self.step_m).floor() as usize;
        let ahead = |k: usize| self.lines.agrees_at(p + t * (k as f32 * self.step_m), t, self.lookahead_min_dot);
        if long > short && t != Vec3::ZERO && (1..=long).any(ahead) {
            long
        } else {
            short
        }
    }

    /// `q`, a step with heading `t` (unit) that left the hair, moved perpendicular to `t`
    /// towards the nearest of the hair nodes around it that agrees with `t` (by
    /// `lookahead_min_dot`) and lies within `recentre_m` of the line through `q` along `t`,
    /// by at most `recentre_cap_m`, staying outside the bust. `None` where no such node is
    /// near, or where the hair around lies behind `q` (`recentre_end_dot`: the strand leaves
    /// through the end of the hair, not off its side).
    fn recentre(&self, q: Vec3, t: Vec3) -> Option<Vec3> {
        if self.recentre_m <= 0.0 || t == Vec3::ZERO {
            return None;
        }
        let field = self.lines.field;
        let reach = (self.recentre_m / field.grid.cell_m).ceil() as i64;
        let mut near: Vec<(f32, Vec3)> = Vec::new();
        let (mut centroid, mut hair) = (Vec3::ZERO, 0usize);
        for s in field.hair_within(q, reach) {
            let off = field.position(s) - q;
            centroid += off;
            hair += 1;
            let perp = off - off.dot(t) * t;
            if perp.length() <= self.recentre_m && self.lines.agrees(s, t, self.lookahead_min_dot) {
                near.push((perp.length(), perp));
            }
        }
        // The hair around lies behind: the strand leaves through the end of the hair (the tips
        // of a hanging bundle, short hair's outer surface), not off the side of a layer.
        if hair == 0 || (centroid / hair as f32).normalize_or_zero().dot(t) < -self.recentre_end_dot {
            return None;
        }
        // Nearest first (a node straight ahead or behind gives no move and the next is tried):
        // the least move of at most `recentre_cap_m` that puts `q` in the hair, or, where none
        // does, that much of the way towards the nearest node, so the strand comes back over
        // a few steps (crossing the gap meanwhile) without a kink.
        near.sort_by(|a, b| a.0.total_cmp(&b.0));
        let cap = self.recentre_cap_m;
        let capped = |perp: Vec3| if perp.length() > cap { perp * (cap / perp.length()) } else { perp };
        // A quarter, half, three quarters or all of the way, up to the first that the cap
        // shortens (the fractions after it would end at the same point).
        let moves = |perp: Vec3| {
            let len = perp.length();
            let capped_from = [0.25f32, 0.5, 0.75].iter().position(|&f| f * len > cap).unwrap_or(3);
            [0.25f32, 0.5, 0.75, 1.0][..=capped_from].iter().map(move |&f| capped(f * perp))
        };
        let inside = |c: Vec3| field.is_hair_at(c) && (self.bust_sdf)(c) >= 0.0;
        let landed = near.iter().find_map(|&(_, perp)| moves(perp).map(|m| q + m).find(|&c| inside(c)));
        landed.or_else(|| {
            let c = q + capped(near.first()?.1);
            ((self.bust_sdf)(c) >= 0.0).then_some(c)
        })
    }

    /// Extends `points` (non-empty; its last point is the current one, `heading` the current
    /// direction) until a stopping rule fires or it holds `max_len` points. Within `grace` of
    /// `grace.0` (a root), leaving the hair volume is allowed and where the field is absent
    /// the step goes straight on. With `glide`, shallow penetrations of the bust are pushed
    /// back onto its surface (tracing towards the tip); without, they stop the trace (growing
    /// towards the root, which is where the strand meets the scalp).
    fn trace(
        &self,
        points: &mut Vec<Vec3>,
        heading: Vec3,
        max_len: usize,
        grace: Option<(Vec3, f32)>,
        glide: bool,
    ) -> StopReason {
        let h = self.step_m;
        let mut t = heading.normalize_or_zero();
        let Some(&start) = points.last() else { return StopReason::NoField };
        let mut p = start;
        let mut clearance = 0.0f32;
        let in_grace = |q: Vec3| grace.is_some_and(|(root, r)| (q - root).length() <= r);
        // Points traced since the trace last was in the hair (dropped if it ends out there).
        let mut outside = 0usize;
        // Steps allowed outside in the gap being crossed, decided where the trace leaves the hair.
        let mut gap_steps = None;
        // Consecutive steps turned at the limit.
        let mut bends = 0usize;
        let stop = |points: &mut Vec<Vec3>, outside: usize, why: StopReason| {
            points.truncate(points.len() - outside);
            why
        };
        loop {
            if points.len() >= max_len {
                return stop(points, outside, StopReason::MaxPoints);
            }
            let mut blind = false;
            let dir = match self.lines.aligned(p, t) {
                Some(o1) => {
                    let mid = p + 0.5 * h * o1;
                    let o2 = self.lines.aligned(mid, o1).unwrap_or(o1);
                    if t != Vec3::ZERO && (o1.dot(t) < self.min_dot || o2.dot(t) < self.min_dot) {
                        if bends >= self.turn_steps {
                            return stop(points, outside, StopReason::Turned);
                        }
                        bends += 1;
                        turn_towards(t, o2, self.min_dot)
                    } else {
                        bends = 0;
                        o2
                    }
                }
                None if t != Vec3::ZERO
                    && (in_grace(p) || outside < *gap_steps.get_or_insert_with(|| self.gap_steps(p, t))) =>
                {
                    blind = true;
                    t
                }
                None => return stop(points, outside, StopReason::NoField),
            };
            let mut next = p + h * dir;
            // The bust is only asked where the strand may have come within reach of it:
            // `clearance` is what is left of the last distance after the steps since.
            clearance -= h;
            if clearance <= 0.0 {
                let sdf = (self.bust_sdf)(next);
                if sdf < 0.0 {
                    // Hair lying on the scalp glides along it: shallow penetrations (the field
                    // is tangent there, the step is a chord) are pushed back onto the surface.
                    if !glide || -sdf > self.glide_m {
                        return stop(points, outside, StopReason::Bust);
                    }
                    let n = bust_normal(self.bust_sdf, next, 0.25 * self.glide_m.max(1e-4));
                    next += n * (1e-5 - sdf);
                    if (self.bust_sdf)(next) < 0.0 {
                        return stop(points, outside, StopReason::Bust);
                    }
                    clearance = 0.0;
                } else {
                    clearance = SDF_SAFETY * sdf;
                }
            }
            let (mut hair_here, mut grace_here) = (self.lines.field.is_hair_at(next), in_grace(next));
            if !hair_here && !grace_here {
                if let Some(moved) = self.recentre(next, dir) {
                    next = moved;
                    (hair_here, grace_here) = (self.lines.field.is_hair_at(next), in_grace(next));
                    // The sideways move was checked against the bust itself.
                    clearance = 0.0;
                }
            }
            if (hair_here && !blind) || grace_here {
                outside = 0;
                gap_steps = None;
            } else if outside < *gap_steps.get_or_insert_with(|| self.gap_steps(p, dir)) {
                outside += 1;
            } else {
                return stop(points, outside, StopReason::LeftHair);
            }
            points.push(next);
            p = next;
            t = dir;
        }
    }
}

/// Points bucketed in a hash grid of cubic cells (for neighbour queries up to one cell).
struct PointHash {
    cell_m: f32,
    cells: HashMap<IVec3, Vec<u32>>,
}

impl PointHash {
    fn new(points: impl Iterator<Item = Vec3>, cell_m: f32) -> Self {
        let mut cells: HashMap<IVec3, Vec<u32>> = HashMap::new();
        let cell_m = cell_m.max(1e-6);
        for (i, p) in points.enumerate() {
            cells.entry(Self::key_of(p, cell_m)).or_default().push(i as u32);
        }
        Self { cell_m, cells }
    }

    fn key_of(p: Vec3, cell_m: f32) -> IVec3 {
        (p / cell_m).floor().as_ivec3()
    }

    /// Calls `f` with every point index in the 27 cells around `p` (a superset of those within
    /// one cell of `p`).
    fn for_each_near(&self, p: Vec3, mut f: impl FnMut(u32)) {
        let k = Self::key_of(p, self.cell_m);
        for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    if let Some(v) = self.cells.get(&(k + IVec3::new(dx, dy, dz))) {
                        v.iter().for_each(|&i| f(i));
                    }
                }
            }
        }
    }

    /// Nearest of `points` to `p` within `radius_m` (≤ the cell).
    fn nearest_within(&self, points: &[Vec3], p: Vec3, radius_m: f32) -> Option<(u32, f32)> {
        self.nearest_where(p, radius_m, |i| points[i as usize], |_| true)
    }

    /// Nearest point `i` (at `point(i)`) to `p` within `radius_m` (≤ the cell) for which
    /// `keep(i)` holds (asked only of points nearer than the best so far).
    fn nearest_where(
        &self,
        p: Vec3,
        radius_m: f32,
        point: impl Fn(u32) -> Vec3,
        keep: impl Fn(u32) -> bool,
    ) -> Option<(u32, f32)> {
        let mut best: Option<(u32, f32)> = None;
        self.for_each_near(p, |i| {
            let d = (point(i) - p).length();
            if d <= radius_m && best.is_none_or(|(_, bd)| d < bd) && keep(i) {
                best = Some((i, d));
            }
        });
        best
    }
}

/// A dense bitset over a grid of cubic cells covering the field (cells outside count as set).
struct CellBits {
    origin: Vec3,
    cell_m: f32,
    dims: [usize; 3],
    bits: Vec<u64>,
}

impl CellBits {
    fn covering(field: &Field, cell_m: f32) -> Self {
        let (lo, hi) = field.grid.bounds();
        let cell_m = cell_m.max(field.grid.cell_m * 0.5);
        let n = |e: f32| (e / cell_m).floor() as usize + 1;
        let dims = [n(hi.x - lo.x), n(hi.y - lo.y), n(hi.z - lo.z)];
        let len = dims[0] * dims[1] * dims[2];
        Self { origin: lo, cell_m, dims, bits: vec![0; len.div_ceil(64)] }
    }

    fn index(&self, p: Vec3) -> Option<usize> {
        let g = ((p - self.origin) / self.cell_m).floor();
        let ok = |v: f32, d: usize| v >= 0.0 && (v as usize) < d;
        (ok(g.x, self.dims[0]) && ok(g.y, self.dims[1]) && ok(g.z, self.dims[2]))
            .then(|| g.x as usize + self.dims[0] * (g.y as usize + self.dims[1] * g.z as usize))
    }

    fn get(&self, p: Vec3) -> bool {
        self.index(p).is_none_or(|i| self.bits[i / 64] >> (i % 64) & 1 == 1)
    }

    fn set(&mut self, p: Vec3) {
        if let Some(i) = self.index(p) {
            self.bits[i / 64] |= 1 << (i % 64);
        }
    }
}

/// Step 1: mean-shifted positions and orientations of every sample (non-hair samples keep
/// theirs). Returns also (mean move, mean turn in degrees, sign flips).
fn mean_shift(field: &Field, cfg: &ExtractConfig) -> (Vec<Vec3>, Vec<Vec3>, (f32, f32, usize)) {
    let grid = field.grid;
    let r = cfg.mean_shift_radius_mm / 1000.0;
    let reach = (r / grid.cell_m).ceil() as i64;
    let cos_max = cfg.mean_shift_max_angle_deg.to_radians().cos();
    let dims = [grid.dims[0] as i64, grid.dims[1] as i64, grid.dims[2] as i64];
    let shifted: Vec<(Vec3, Vec3, f32, f32, bool)> = (0..field.len())
        .into_par_iter()
        .map(|i| {
            let x0 = field.position(i);
            let o0 = field.orientation[i];
            if !field.hair[i] || cfg.mean_shift_iterations == 0 || r <= 0.0 {
                return (x0, o0, 0.0, 0.0, false);
            }
            let (mut q, mut o) = (x0, o0);
            let mut raw = o0;
            for _ in 0..cfg.mean_shift_iterations {
                let g = grid.grid_from_world(q).round();
                let (gx, gy, gz) = (g.x as i64, g.y as i64, g.z as i64);
                let (mut acc_shift, mut acc_w, mut acc_o, mut acc_raw) = (Vec3::ZERO, 0.0f32, Vec3::ZERO, Vec3::ZERO);
                for k in (gz - reach).max(0)..=(gz + reach).min(dims[2] - 1) {
                    for j in (gy - reach).max(0)..=(gy + reach).min(dims[1] - 1) {
                        for ii in (gx - reach).max(0)..=(gx + reach).min(dims[0] - 1) {
                            let Some(s) = field.sample_at(ii as usize, j as usize, k as usize) else { continue };
                            if !field.hair[s] {
                                continue;
                            }
                            let os = field.orientation[s];
                            let c = os.dot(o);
                            if c.abs() < cos_max {
                                continue;
                            }
                            let d = grid.node_position(ii as usize, j as usize, k as usize) - q;
                            if d.length_squared() > r * r {
                                continue;
                            }
                            let perp = d - d.dot(o) * o;
                            let w = 1.0 - perp.length_squared() / (r * r);
                            acc_shift += w * perp;
                            acc_w += w;
                            acc_o += w * if c < 0.0 { -os } else { os };
                            acc_raw += w * os;
                        }
                    }
                }
                if acc_w <= 0.0 {
                    break;
                }
                let shift = acc_shift / acc_w;
                let o_new = acc_o.normalize_or(o);
                q += shift;
                let settled = shift.length() < 0.01 * grid.cell_m && o_new.dot(o) > 0.99996;
                o = o_new;
                raw = acc_raw;
                if settled {
                    break; // converged (inside uniform hair: at once)
                }
            }
            // The sign of the neighbourhood's decoded orientations.
            let flipped = raw.dot(o) < 0.0;
            if flipped {
                o = -o;
            }
            if !field.is_hair_at(q) {
                q = x0;
            }
            let turn = o.dot(o0).abs().min(1.0).acos().to_degrees();
            (q, o, (q - x0).length(), turn, flipped && o.dot(o0) < 0.0)
        })
        .collect();
    let hair = field.hair_count().max(1) as f64;
    let (mut mv, mut turn, mut flips) = (0.0f64, 0.0f64, 0usize);
    for (i, s) in shifted.iter().enumerate() {
        if field.hair[i] {
            mv += s.2 as f64;
            turn += s.3 as f64;
            flips += s.4 as usize;
        }
    }
    let positions = shifted.iter().map(|s| s.0).collect();
    let orientations = shifted.iter().map(|s| s.1).collect();
    (positions, orientations, ((mv / hair * 1000.0) as f32, (turn / hair) as f32, flips))
}

/// Unit tangents at the start of `s` and at its end, over up to 3 steps (the last step
/// before a stop is often already bent by whatever stopped the trace).
fn end_tangents(s: &[Vec3]) -> (Vec3, Vec3) {
    let n = s.len();
    if n < 2 {
        return (Vec3::ZERO, Vec3::ZERO);
    }
    let k = 3.min(n - 1);
    let head = (s[k] - s[0]).normalize_or_zero();
    let tail = (s[n - 1] - s[n - 1 - k]).normalize_or_zero();
    (head, tail)
}

/// Straight fill points strictly between `a` and `b` at about `step_m` spacing.
fn gap_fill(a: Vec3, b: Vec3, step_m: f32) -> Vec<Vec3> {
    let d = (b - a).length();
    let n = (d / step_m).round() as usize;
    (1..n).map(|k| a.lerp(b, k as f32 / n as f32)).collect()
}

fn find(parent: &mut [u32], mut a: u32) -> u32 {
    while parent[a as usize] != a {
        let up = parent[parent[a as usize] as usize];
        parent[a as usize] = up;
        a = up;
    }
    a
}

/// Outward bust normal at `p` (central differences of step `h`).
fn bust_normal(bust_sdf: &(dyn Fn(Vec3) -> f32 + Sync), p: Vec3, h: f32) -> Vec3 {
    Vec3::new(
        bust_sdf(p + Vec3::X * h) - bust_sdf(p - Vec3::X * h),
        bust_sdf(p + Vec3::Y * h) - bust_sdf(p - Vec3::Y * h),
        bust_sdf(p + Vec3::Z * h) - bust_sdf(p - Vec3::Z * h),
    )
    .normalize_or_zero()
}

/// Steps 2–3: guide strands (root → tip) and the indices of the roots they cover.
fn guides(
    field: &Field,
    ms_pos: &[Vec3],
    ms_orient: &[Vec3],
    roots: &[Vec3],
    bust_sdf: &(dyn Fn(Vec3) -> f32 + Sync),
    cfg: &ExtractConfig,
    report: &mut ExtractReport,
) -> (Vec<Vec<Vec3>>, Vec<bool>) {
    let mut covered = vec![false; roots.len()];
    let step_m = cfg.step_mm / 1000.0;
    let lines = LineField { field, orientation: ms_orient, signed: cfg.signed_advection, reversed: false };
    let tracer = Tracer::new(lines, bust_sdf, cfg);
    // Tracing towards the root reads the reversed field (every orientation negated on read).
    let back_tracer = Tracer::new(LineField { reversed: true, ..lines }, bust_sdf, cfg);
    let t = Instant::now();

    // Segment tracing.
    let mut order: Vec<u32> = (0..field.len() as u32).filter(|&i| field.hair[i as usize]).collect();
    order.shuffle(&mut rand_chacha::ChaCha8Rng::seed_from_u64(cfg.seed));
    let mut crossed = CellBits::covering(field, cfg.segment_spacing_mm / 1000.0);
    let mut segments: Vec<Vec<Vec3>> = Vec::new();
    for &i in &order {
        let (q, o) = (ms_pos[i as usize], ms_orient[i as usize]);
        if crossed.get(q) || bust_sdf(q) < 0.0 {
            continue;
        }
        crossed.set(q);
        let mut fwd = vec![q];
        tracer.trace(&mut fwd, o, cfg.segment_points + 1, None, false);
        let mut bwd = vec![q];
        back_tracer.trace(&mut bwd, -o, cfg.segment_points + 1, None, false);
        let mut seg: Vec<Vec3> = bwd.into_iter().rev().collect();
        seg.extend_from_slice(&fwd[1..]);
        if seg.len() < 3 {
            continue;
        }
        for &p in &seg {
            crossed.set(p);
        }
        // Root → tip by the decoded (sign-denoised) orientations along the segment.
        let vote: f32 = seg.windows(2).map(|w| (w[1] - w[0]).dot(lines.blend(0.5 * (w[0] + w[1]), Vec3::ZERO))).sum();
        if vote < 0.0 {
            seg.reverse();
        }
        segments.push(seg);
    }
    report.segments = segments.len();
    report.segments_ms = t.elapsed().as_secs_f64() * 1000.0;
    let t = Instant::now();
    if segments.is_empty() || roots.is_empty() {
        report.chains = 0;
        report.guides_ms = t.elapsed().as_secs_f64() * 1000.0;
        return (Vec::new(), covered);
    }

    // Candidate links tail(a) → head(b), accepted greedily by cost.
    let connect_m = cfg.connect_radius_mm / 1000.0;
    let cos_link = cfg.connect_max_angle_deg.to_radians().cos();
    let ends: Vec<(Vec3, Vec3)> = segments.iter().map(|s| end_tangents(s)).collect();
    let heads = PointHash::new(segments.iter().map(|s| s[0]), connect_m);
    let mut candidates: Vec<(f32, u32, u32)> = (0..segments.len())
        .into_par_iter()
        .flat_map_iter(|a| {
            let tail = *segments[a].last().unwrap_or(&segments[a][0]);
            let te = ends[a].1;
            let mut found = Vec::new();
            heads.for_each_near(tail, |b| {
                let b = b as usize;
                if b == a {
                    return;
                }
                let th = ends[b].0;
                let gap = segments[b][0] - tail;
                let dist = gap.length();
                if dist > connect_m || te.dot(th) < cos_link {
                    return;
                }
                let bend = if dist > 0.5 * step_m { gap.dot(te) / dist } else { 1.0 };
                if bend < cos_link {
                    return;
                }
                let fill_ok =
                    gap_fill(tail, segments[b][0], step_m).iter().all(|&p| field.is_hair_at(p) && bust_sdf(p) >= 0.0);
                if fill_ok {
                    let cost = dist / connect_m + (1.0 - te.dot(th)) + (1.0 - bend);
                    found.push((cost, a as u32, b as u32));
                }
            });
            found
        })
        .collect();
    candidates.sort_unstable_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)).then(x.2.cmp(&y.2)));
    let n = segments.len();
    let (mut succ, mut has_pred) = (vec![u32::MAX; n], vec![false; n]);
    let mut parent: Vec<u32> = (0..n as u32).collect();
    for &(_, a, b) in &candidates {
        if succ[a as usize] != u32::MAX || has_pred[b as usize] {
            continue;
        }
        let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
        if ra == rb {
            continue;
        }
        parent[ra as usize] = rb;
        succ[a as usize] = b;
        has_pred[b as usize] = true;
        report.links += 1;
    }
    // Chains (paths: every segment has at most one successor and predecessor, no cycles).
    let mut chains: Vec<Vec<Vec3>> = Vec::new();
    for start in 0..n {
        if has_pred[start] {
            continue;
        }
        let mut poly = segments[start].clone();
        let mut s = succ[start];
        while s != u32::MAX {
            let next = &segments[s as usize];
            let last = *poly.last().unwrap_or(&next[0]);
            if (next[0] - last).length() < 0.5 * step_m {
                poly.extend_from_slice(&next[1..]);
            } else {
                poly.extend(gap_fill(last, next[0], step_m));
                poly.extend_from_slice(next);
            }
            s = succ[s as usize];
        }
        chains.push(poly);
    }
    report.chains = chains.len();

    // Growing at both ends, then the root end is the one nearer a scalp root.
    let snap_m = cfg.scalp_snap_mm / 1000.0;
    let root_hash = PointHash::new(roots.iter().copied(), snap_m.max(cfg.coverage_radius_mm / 1000.0));
    let max_points = cfg.max_points.max(2);
    // Per chain: the grown polyline, and the scalp root near its root end (index, distance).
    type Grown = (Vec<Vec3>, Option<(u32, f32)>);
    let mut grown: Vec<Grown> = chains
        .into_par_iter()
        .map(|chain| {
            let (th, _) = end_tangents(&chain);
            let mut back = vec![chain[0]];
            let budget = max_points.saturating_sub(chain.len()) + 1;
            back_tracer.trace(&mut back, -th, budget, None, false);
            let mut poly: Vec<Vec3> = back.into_iter().rev().collect();
            poly.extend_from_slice(&chain[1..]);
            let (_, te) = end_tangents(&poly);
            if poly.len() < max_points {
                tracer.trace(&mut poly, te, max_points, None, true);
            }
            let first = root_hash.nearest_within(roots, poly[0], snap_m);
            let last = root_hash.nearest_within(roots, poly[poly.len() - 1], snap_m);
            let root = match (first, last) {
                (Some(f), Some(l)) if l.1 < f.1 => {
                    poly.reverse();
                    Some(l)
                }
                (None, Some(l)) => {
                    poly.reverse();
                    Some(l)
                }
                (f, _) => f,
            };
            poly.truncate(max_points);
            (poly, root)
        })
        .collect();
    // Longest first: the longest chain to a scalp root claims it; shorter ones to the same
    // root are kept when their tips lie apart (`duplicate_tip_mm`).
    grown.sort_by_key(|g| std::cmp::Reverse(g.0.len()));
    // The tips of the guides kept at each root (a root is claimed when it has one).
    let mut tips: Vec<Vec<Vec3>> = vec![Vec::new(); roots.len()];
    let (dup_m, per_root) = (cfg.duplicate_tip_mm / 1000.0, cfg.max_guides_per_root.max(1));
    let cover_m = cfg.coverage_radius_mm / 1000.0;
    let mut out = Vec::new();
    for (poly, root) in grown {
        let Some((r, _)) = root else {
            report.chains_unrooted += 1;
            continue;
        };
        if poly.len() < cfg.min_strand_points.max(2) {
            report.chains_unrooted += 1;
            continue;
        }
        let tip = poly[poly.len() - 1];
        let kept = &mut tips[r as usize];
        if !kept.is_empty() {
            if dup_m > 0.0 && kept.len() < per_root && kept.iter().all(|t| (*t - tip).length() > dup_m) {
                kept.push(tip);
                report.chains_duplicate_kept += 1;
                out.push(poly);
            } else {
                report.chains_duplicate += 1;
            }
            continue;
        }
        kept.push(tip);
        covered[r as usize] = true;
        root_hash.for_each_near(poly[0], |i| {
            if (roots[i as usize] - poly[0]).length() <= cover_m {
                covered[i as usize] = true;
            }
        });
        out.push(poly);
    }
    report.roots_covered_by_guides = covered.iter().filter(|&&c| c).count();
    report.guides_ms = t.elapsed().as_secs_f64() * 1000.0;
    (out, covered)
}

/// The guides' points (but each guide's last) in a [`PointHash`] of `join_m`, as
/// `(guide, point)` references into the guides.
struct GuideHash<'a> {
    guides: &'a [Vec<Vec3>],
    hash: PointHash,
    refs: Vec<(u32, u32)>,
    join_m: f32,
}

impl<'a> GuideHash<'a> {
    fn new(guides: &'a [Vec<Vec3>], join_m: f32) -> Self {
        let refs: Vec<(u32, u32)> = if join_m > 0.0 {
            (0..guides.len() as u32)
                .flat_map(|g| (0..guides[g as usize].len().saturating_sub(1) as u32).map(move |k| (g, k)))
                .collect()
        } else {
            Vec::new()
        };
        let point = |&(g, k): &(u32, u32)| guides[g as usize][k as usize];
        Self { guides, hash: PointHash::new(refs.iter().map(point), join_m), refs, join_m }
    }

    /// The guide of reference `i` and the index of its point.
    fn guide_point(&self, i: u32) -> (&'a [Vec3], usize) {
        let (g, k) = self.refs[i as usize];
        (&self.guides[g as usize], k as usize)
    }
}

/// Continues `points` (an extra strand that stopped) along the nearest guide point within
/// `join_guide_mm` whose tangent agrees with the strand's heading (`join_min_dot`), at the
/// offset between them, up to `max_points`, the bust, or a stretch out of `field`'s hair longer
/// than `max_gap_mm` or `lookahead_gap_mm` (the guide is the hair ahead; the points out of the
/// hair at its end are dropped); true when it did.
fn join_guide(
    points: &mut Vec<Vec3>,
    hash: &GuideHash<'_>,
    field: &Field,
    bust_sdf: &(dyn Fn(Vec3) -> f32 + Sync),
    cfg: &ExtractConfig,
    max_points: usize,
) -> bool {
    let n = points.len();
    if hash.join_m <= 0.0 || n < 2 || n >= max_points {
        return false;
    }
    let p = points[n - 1];
    let heading = (p - points[n - 2]).normalize_or_zero();
    let point = |i: u32| {
        let (s, k) = hash.guide_point(i);
        s[k]
    };
    let heads_our_way = |i: u32| {
        let (s, k) = hash.guide_point(i);
        (s[k + 1] - s[k]).normalize_or_zero().dot(heading) >= cfg.join_min_dot
    };
    let Some((i, _)) = hash.hash.nearest_where(p, hash.join_m, point, heads_our_way) else { return false };
    let (s, k) = hash.guide_point(i);
    let offset = p - s[k];
    let before = points.len();
    // The guide went on through the hair here: gaps up to the look-ahead's are crossed.
    let max_gap_m = cfg.max_gap_mm.max(cfg.lookahead_gap_mm).max(0.0) / 1000.0;
    // Points pushed since the last one in the hair, and their length.
    let (mut out, mut gap_m) = (0usize, 0.0f32);
    for &q in &s[k + 1..] {
        let q = q + offset;
        if points.len() >= max_points || bust_sdf(q) < 0.0 {
            break;
        }
        if field.is_hair_at(q) {
            (out, gap_m) = (0, 0.0);
        } else {
            gap_m += (q - points[points.len() - 1]).length();
            out += 1;
            if gap_m > max_gap_m {
                break;
            }
        }
        points.push(q);
    }
    points.truncate(points.len() - out);
    points.len() > before
}

/// Initial heading at `root` (see the module docs), or `None` without hair nearby.
fn root_heading(lines: LineField<'_>, bust_sdf: &(dyn Fn(Vec3) -> f32 + Sync), root: Vec3) -> Option<Vec3> {
    let cell = lines.field.grid.cell_m;
    let n = bust_normal(bust_sdf, root, 0.5 * cell);
    let (probe, reference) =
        (0..=4).map(|k| root + n * (0.5 * cell * k as f32)).find_map(|p| lines.dominant(p).map(|o| (p, o)))?;
    // The line through the root, its samples aligned with one of them (aligning with the
    // normal would split a field tangent to the scalp).
    let o = lines.aligned(probe, reference)?;
    let geometric = o.dot(n);
    if geometric.abs() > 0.3 {
        return Some(if geometric < 0.0 { -o } else { o });
    }
    let decoded = lines.sign_vote(probe, o, 2);
    Some(if decoded < 0.0 || (decoded == 0.0 && geometric < 0.0) { -o } else { o })
}

/// Extracts `G ∪ E` from `field` (see the module docs). `roots` are scalp positions in the
/// bust frame (e.g. [`hairtool_geometry::bust::sample_roots`] on the bust, or the points of
/// HairStep's `roots10k.obj`); `bust_sdf` is the bust's signed distance (negative inside),
/// e.g. [`hairtool_geometry::bust::bust_sdf`] or a mesh SDF. It should be about a distance
/// (1-Lipschitz): advection asks it only once the strand may have come within 80 % of the
/// last distance it returned, so away from the bust it is rarely called and an exact but
/// slow mesh query is affordable.
pub fn extract_strands(
    field: &Field,
    roots: &[Vec3],
    bust_sdf: &(dyn Fn(Vec3) -> f32 + Sync),
    cfg: &ExtractConfig,
) -> ExtractResult {
    let mut report = ExtractReport { hair_samples: field.hair_count(), ..Default::default() };
    // The roots cap: an even stride.
    let roots: Vec<Vec3> = if roots.len() > cfg.roots {
        (0..cfg.roots).map(|k| roots[k * roots.len() / cfg.roots]).collect()
    } else {
        roots.to_vec()
    };
    report.roots_used = roots.len();
    let step_m = cfg.step_mm / 1000.0;
    if report.hair_samples == 0 || !step_m.is_finite() || step_m <= 0.0 {
        return ExtractResult { hairstyle: Hairstyle::new(), guide_count: 0, extra_count: 0, report };
    }

    let (guide_strands, covered) = if cfg.guide_strands {
        let t = Instant::now();
        let (ms_pos, ms_orient, (mv, turn, flips)) = mean_shift(field, cfg);
        report.mean_shift_ms = t.elapsed().as_secs_f64() * 1000.0;
        report.mean_shift_mean_move_mm = mv;
        report.mean_shift_mean_turn_deg = turn;
        report.mean_shift_sign_flips = flips;
        guides(field, &ms_pos, &ms_orient, &roots, bust_sdf, cfg, &mut report)
    } else {
        (Vec::new(), vec![false; roots.len()])
    };

    let t = Instant::now();
    let guide_hash = GuideHash::new(&guide_strands, cfg.join_guide_mm / 1000.0);
    let lines = LineField { field, orientation: &field.orientation, signed: cfg.signed_advection, reversed: false };
    let tracer = Tracer::new(lines, bust_sdf, cfg);
    let grace_m = 2.0 * field.grid.cell_m;
    let max_points = cfg.max_points.max(1);
    let extra: Vec<Option<(Vec<Vec3>, StopReason, bool)>> = roots
        .par_iter()
        .zip(covered.par_iter())
        .map(|(&root, &cov)| {
            if cov {
                return None;
            }
            let Some(heading) = root_heading(lines, bust_sdf, root) else {
                return Some((Vec::new(), StopReason::NoField, false));
            };
            let mut points = vec![root];
            let stop = tracer.trace(&mut points, heading, max_points, Some((root, grace_m)), true);
            let joined = matches!(stop, StopReason::LeftHair | StopReason::NoField)
                && join_guide(&mut points, &guide_hash, field, bust_sdf, cfg, max_points);
            Some((points, stop, joined))
        })
        .collect();
    let guide_count = guide_strands.len();
    let mut hairstyle = Hairstyle::from_strands(&guide_strands);
    let mut extra_count = 0;
    for (points, stop, joined) in extra.into_iter().flatten() {
        if points.is_empty() {
            report.roots_without_hair += 1;
            continue;
        }
        if points.len() < cfg.min_strand_points.max(2) {
            report.extra_too_short += 1;
            continue;
        }
        report.extra_stops.add(stop);
        report.extra_joined += usize::from(joined);
        hairstyle.push_strand(&points);
        extra_count += 1;
    }
    report.extra_ms = t.elapsed().as_secs_f64() * 1000.0;
    report.points = hairstyle.num_points();
    ExtractResult { hairstyle, guide_count, extra_count, report }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(from: Vec3, to: Vec3, n: usize) -> Vec<Vec3> {
        (0..n).map(|k| from.lerp(to, k as f32 / (n - 1) as f32)).collect()
    }

    /// A 4 mm field over x, z ∈ ±20 mm, y ∈ [−250, 20] mm, hair (heading −y) where `hair` holds.
    fn field(hair: impl Fn(Vec3) -> bool) -> Field {
        let spec = hairtool_geometry::grid::GridSpec::covering(
            Vec3::new(-0.02, -0.25, -0.02),
            Vec3::new(0.02, 0.02, 0.02),
            0.004,
            1,
        );
        let samples = (0..spec.len() as u32)
            .map(|n| {
                let [i, j, k] = spec.unindex(n as usize);
                (n, Vec3::NEG_Y, hair(spec.node_position(i, j, k)))
            })
            .collect();
        Field::new(spec, samples)
    }

    #[test]
    fn a_stopped_strand_goes_on_along_a_guide_heading_its_way_at_its_offset() {
        // A guide 200 mm straight down; a strand 3 mm beside it stopped after 50 mm.
        let guides = vec![line(Vec3::ZERO, Vec3::new(0.0, -0.2, 0.0), 101)];
        let cfg = ExtractConfig::default();
        let hash = GuideHash::new(&guides, cfg.join_guide_mm / 1000.0);
        let no_bust = |_: Vec3| 1.0f32;
        let all = field(|_| true);
        let beside = Vec3::new(0.003, 0.0, 0.0);
        let stopped = line(beside, beside + Vec3::new(0.0, -0.05, 0.0), 26);
        let mut s = stopped.clone();
        assert!(join_guide(&mut s, &hash, &all, &no_bust, &cfg, 300));
        assert_eq!(s.len(), 26 + 75);
        assert!((s[s.len() - 1] - Vec3::new(0.003, -0.2, 0.0)).length() < 1e-5, "{:?}", s.last());
        // Capped by max_points; stopped at the bust.
        let mut s = stopped.clone();
        assert!(join_guide(&mut s, &hash, &all, &no_bust, &cfg, 40));
        assert_eq!(s.len(), 40);
        let floor = |p: Vec3| p.y + 0.1;
        let mut s = stopped.clone();
        assert!(join_guide(&mut s, &hash, &all, &floor, &cfg, 300));
        assert!(s.iter().all(|p| p.y >= -0.1) && s[s.len() - 1].y < -0.097, "{:?}", s.last());
        // The hair ends at y = −150 mm: the continuation ends on its last point in the hair,
        // after crossing a hole shorter than max_gap_mm (the node at y = −82 mm).
        let ends = field(|p| p.y > -0.15 && !(-0.084..-0.080).contains(&p.y));
        let mut s = stopped.clone();
        assert!(join_guide(&mut s, &hash, &ends, &no_bust, &cfg, 300));
        let tip = s[s.len() - 1];
        assert!(ends.is_hair_at(tip) && tip.y < -0.145 && tip.y > -0.155, "{tip:?}");
        // Heading the other way, farther than join_guide_mm, or off: no join.
        let mut up: Vec<Vec3> = stopped.iter().rev().copied().collect();
        assert!(!join_guide(&mut up, &hash, &all, &no_bust, &cfg, 300));
        let far = Vec3::new(0.006, 0.0, 0.0);
        let mut s = line(far, far + Vec3::new(0.0, -0.05, 0.0), 26);
        assert!(!join_guide(&mut s, &hash, &all, &no_bust, &cfg, 300));
        assert_eq!(s.len(), 26);
        let off = ExtractConfig { join_guide_mm: 0.0, ..cfg.clone() };
        let mut s = stopped.clone();
        assert!(!join_guide(&mut s, &GuideHash::new(&guides, 0.0), &all, &no_bust, &off, 300));
        assert_eq!(s, stopped);
    }
}
