//! The lips' facing checked against, and blended with, the skin around them ([`crate::skin`]).
//!
//! Where the lips' own estimate and the plane of the skin ring disagree by more than
//! 10° ([`MIN_AGREEMENT_COS`]), the lips are the ones that are wrong far more often than not: the
//! far lip's border hidden behind its crest (a closed mouth seen from above or below), a spoon
//! over the lips or taking their place, an eroded mask. The posture then faces as the skin
//! does, flagged [`QualityFlags::SKIN_FACING`] and low quality.
//!
//! Below that disagreement the posture is the two blended ([`SkinPrior::weight`] of the skin's
//! normal, the rest the lips'; [`SkinPrior::weight_occluded`] where an occluder was found,
//! which hides part of the ring as well as of the lips). Their errors are of unrelated kinds:
//! the lips' contour and border follow what the view shows of them (a lip seen from above or
//! below, or from the side, hides its edge behind its crest); the skin plane is unbiased
//! across the mouth and scatters least up and down, but faces **below** the mouth's normal,
//! because the face curves back faster below the mouth than above it (the mentolabial sulcus,
//! the chin). The ring is only 7.5 mm wide, too narrow to tell that one-sided curvature from a
//! tilt (a curved ring model did not, ninth session), so the skin normal is first turned up
//! about the mouth's corner axis by the tilt of [`SkinPrior`]: a **face-model prior**, the
//! skin plane's mean downward lean on the generator's faces (`mouthpose synth`: vertical skin
//! curvature radius 100-150 mm above the mouth and 70-110 mm below, a sulcus 1.5-3.5 mm deep).
//! On recorded faces this lean should be re-measured (`scripts/diag/candidates.py` prints
//! each cue's lean, `docs/DEVELOPING.md`).
//!
//! The skin plane also turns further than the face: the ring is a band of the image around
//! the mask, and on a face turned away from the camera a band of the image reaches farther
//! round the convex face on its far side than on its near side, where the surface curves
//! back. On the clean scenes of the fourteenth session's sets the skin's error grew by 5.2 %
//! of the head's yaw and 2.8 % of its pitch for open mouths (their ring, round the largest
//! mask, reaches farthest out), 2.1 % of the pitch for half-open ones and 1.4 % for closed
//! ones. So the turned normal's lean from the line of sight is scaled down by the state's
//! view gains ([`SkinPrior::view_gain_across`], [`SkinPrior::view_gain_up`]), along the
//! mouth's corner axis and across it. Like the tilt, the gains are the generator's face
//! model and should be re-measured on recorded faces.
//!
//! Last, the ring's plane faces as the face does around the ring's centroid, and that is not
//! the mouth centre: a yawed face's trimmed ring, or a mask that is not centred on the mouth,
//! puts it a few millimetres to one side, where a convex face has turned. Where the lips agree
//! with the skin and their centre is not in doubt (no occluder, no leak onto the background),
//! the skin normal is carried from the centroid to the centre by the face's curvature
//! ([`carried_to_centre`]). On the clean closed mouths of the fourteenth session's sets the
//! skin's left-right error followed the centroid's offset from the true centre with r = 0.79
//! (half-open 0.65); the turn that helps most is 0.3° per mm, under half of what the
//! generator's faces (horizontal radius 60-90 mm: 0.6-1.0° per mm) would give for a point:
//! the plane averages a band, and the offset is measured from the estimated centre. Open
//! mouths, whose rings lie evenly round the mask (90 % within 1.6 mm), gain nothing from it.
//!
//! What each face leans beyond the prior's average is left, and it is most of the up-down
//! scatter. After the check and the blend, the posture is turned by a share of the ring's
//! *curved* slope at the centre ([`curved`]): a cubic height field fitted to the ring in the
//! pose's own frame (`crate::skin_curve`, from the ring's moments of degree 6) has a slope
//! at the centre that follows that face's own lean (fifteenth session: r = -0.62 against the
//! up-down error of clean open mouths; the ring plane's slope, -0.21). A share of its
//! deviation from the average slope ([`SkinPrior::curve_gain`], [`SkinPrior::curve_slope_up`]:
//! 0.25-0.5 of it, by state, along the corner axis and across it) helps every state and
//! condition. A leaking mask's ring (flag [`QualityFlags::BACKGROUND`]) follows its strip,
//! so it is not used there. The gains and the mean slope are the generator's face model
//! again.
//!
//! A disagreeing ring does not overrule lips that have nothing against them but a spoon near
//! by, unless the ring is a clean surface: a spoon near the lips lies in the ring too, and
//! pulls its plane 8-14° off. (The host leaves out the ring pixels more than 4 mm from the
//! ring's own plane, `mouthpose::skin_ring`, which removes most of a spoon; the rule stays for
//! rings fed without that.)
//!
//! Measured (sixth session, `docs/DEVELOPING.md`; robust mode, 1 mm, given state, the ring
//! 2.5-10 mm outside the mask as `mouthpose fit` feeds it; mean degrees off the truth without
//! the ring -> with the check alone), on a set drawn after the rule was settled (seed 70707,
//! 20 scenes per cell): clean closed 4.05 -> 2.48, half-open 2.64 -> 2.30, open 2.12 -> 2.12;
//! poor segmentation 8.53 -> 7.64, 9.84 -> 3.91, 6.39 -> 3.47; spoon 19.56 -> 5.88, 16.54 ->
//! 5.61, 7.45 -> 4.17. The blend (seventh session), on 1,392 development scenes (308 clean
//! and 78 with each perturbation per state): clean 2.86 -> 2.79 / 2.08 -> 1.75 / 1.60 -> 1.23
//! (closed / half-open / open), the perturbed cells within -0.3..+0.03°. The tilt and the
//! per-state weights (eleventh session, 1,440 development scenes, [`SkinPrior`]): clean 2.76 ->
//! 1.60 / 1.73 -> 1.28 / 1.23 -> 1.13, poor segmentation 4.29 -> 2.35 / 2.32 -> 1.80 / 2.07 ->
//! 1.89, behind a spoon 7.65 -> 7.74 / 4.40 -> 4.38 / 2.96 -> 2.96; with the host's ring
//! trimmed to its plane as well: clean 1.19 / 1.12 / 1.07, poor segmentation 1.96 / 1.60 /
//! 1.69, behind a spoon 4.60 / 3.24 / 1.79.

use crate::estimate::{Estimate, QualityFlags};
use crate::geom::{add, cross, dot, normalize, scale, sub, towards_camera};
use crate::pose::Pose;
use crate::skin::SkinRing;
use crate::skin_curve::CurveMoments;
use crate::state::MouthState;

/// Disagreement between the lips' normal and the skin plane's beyond which the skin's is
/// taken: 10°, as the cosine of the angle between the two unit normals. Not tuned: in the
/// first prototype (numpy, the same sets) 8° and 15° gave the same means within 0.1-0.3°.
const MIN_AGREEMENT_COS: f32 = 0.984_81;

/// A ring whose RMS distance from its plane is below this is a clean surface, mm (the skin's
/// own curvature over a ring 2.5-10 mm wide gives 1-3 mm; a spoon in the ring 5-8 mm). 3 mm
/// since the host trims the ring to its plane (eleventh session, 1,440 development scenes,
/// the ring trimmed at 8 mm: 2.5 -> 3 mm took half-open mouths behind a spoon 3.25 -> 3.10°
/// and changed no other cell's mean; 4 mm and no limit gave the same as 3 mm, 1.5-2 mm was
/// worse). Trimmed at 4 mm, a ring's RMS is rarely above 2 mm.
const CLEAN_RING_MAX_MM: f32 = 3.0;

/// How the skin plane enters the posture of one mouth state: turned up by a tilt, then
/// blended with a weight.
#[derive(Clone, Copy, Debug, PartialEq)]
struct SkinPrior {
    /// Cosine of the tilt by which the skin normal is turned up (towards the nose) about the
    /// mouth's corner axis.
    tilt_cos: f32,
    /// Sine of that tilt.
    tilt_sin: f32,
    /// Weight of the (turned) skin normal in the blend; the lips' normal gets the rest.
    weight: f32,
    /// ... and where the estimate is flagged [`QualityFlags::OCCLUDER`] (a spoon in front:
    /// it lies over part of the ring too, and what the host's trim leaves of the ring is
    /// one-sided).
    weight_occluded: f32,
    /// Gain on the (turned) skin normal's lean from the line of sight along the mouth's
    /// corner axis (left-right), after the tilt: below 1, the normal is brought back towards
    /// the camera ([`towards_view`]).
    view_gain_across: f32,
    /// ... and across it (up-down).
    view_gain_up: f32,
    /// How far the skin normal turns per millimetre along the face's surface in the direction
    /// of the corner axis, radians per mm (the face's curvature there, as the ring's plane
    /// shows it: [`carried_to_centre`]).
    turn_across_rad_per_mm: f32,
    /// ... and across the corner axis (up-down).
    turn_up_rad_per_mm: f32,
    /// Share of the ring's curved slope at the centre ([`curved`]) by which the posture is
    /// turned, along the corner axis and across it.
    curve_gain: [f32; 2],
    /// ... where the estimate is flagged [`QualityFlags::OCCLUDER`].
    curve_gain_occluded: [f32; 2],
    /// The up-down slope the ring's curve has at the centre on average once the tilt and the
    /// blend have been applied (the generator's faces: the lean the prior leaves),
    /// dimensionless (`dw/dv`).
    curve_slope_up: f32,
}

/// The skin prior of each state, chosen together on the 1,440 development scenes of
/// `docs/DEVELOPING.md` (eleventh session; robust, 1 mm, given state, mean degrees on clean
/// scenes / poor segmentation). The tilts are close to the skin plane's own mean lean on
/// those scenes (closed 3.1°, half-open 2.3°, open 2.2°, `scripts/diag/candidates.py`); the
/// weights grow as the lips get weaker (a closed mouth's lips scatter 3.3° up and down, an open
/// one's contour 1.4°). Closed: tilt 3°, weight 0.8 (1.60 / 2.35; 3.5° and 0.7: 1.58 / 2.41;
/// 2.5° and 0.8: 1.72 / 2.47). Half-open: 2.5°, 0.7 (1.28 / 1.80; 2.0° and 0.7: 1.31 / 1.84;
/// 3.0° and 0.7: 1.33 / 1.82). Open: 2°, 0.5 (1.13 / 1.89; 1.5°: 1.13 / 1.90; 2.5°: 1.18 /
/// 1.92; weight 0.6: 1.17 / 1.91). Before: no tilt, weight 0.3 for all (2.76 / 4.29, 1.73 /
/// 2.32, 1.23 / 2.07). The same scan on the ring trimmed to its plane at 4 mm (the host's
/// default) kept the same six values: closed 1.19 / 1.96 (2.5° and 0.8: 1.30 / 2.03; 3.5°:
/// 1.18 / 1.98), half-open 1.12 / 1.60 (2.0°: 1.16 / 1.62; weight 0.8: 1.08 / 1.55, but behind
/// a spoon 3.32 against 3.24), open 1.07 / 1.69 (1.5°: 1.05 / 1.68, behind a spoon 2.00
/// against 1.79; 2.5°: 1.12 / 1.73).
///
/// The weights without an occluder (thirteenth session): with the ring trimmed from its
/// consensus plane, a larger skin weight helps the estimates without an occluder on average
/// and hurts those behind a spoon, so the two now differ. Scanned on the traced cues of the 1,350
/// development scenes (`scripts/diag/candidates.py`; the blend recomputed from them matches
/// the pipeline's on every scene), mean degrees clean / poor segmentation / spoon, the
/// occluded weight kept: closed 0.8 1.198 / 1.937 / 2.825, **0.9** 1.153 / 1.920 / 2.825, 0.95
/// 1.158 / 1.940; half-open 0.7 1.127 / 1.580 / 2.509, 0.8 1.081 / 1.556, **0.85** 1.071 /
/// 1.554 / 2.509, 0.9 1.065 / 1.523 but 2.713 behind a spoon with one weight for all; open 0.5
/// 1.061 / 1.694 / 1.816 kept (0.55: 1.065 / 1.684; occluded 0.45: spoon 1.800, held-out and
/// fresh sets 1.756 -> 1.778).
///
/// The view gains and the open weight (fourteenth session), scanned on the traced cues, mean
/// degrees clean / poor segmentation / spoon, the tilts kept (scanned again: still the best).
/// Closed and half-open on the 2,340 scenes of 14 sets (the 1,350 development scenes,
/// held-out and four fresh sets, `docs/DEVELOPING.md`): closed gains 1 / 1 1.172 / 1.962 /
/// 3.047, **1 / 0.99** 1.165 / 1.943 / 3.003, 1 / 0.98 1.186 / 1.930 / 2.959; half-open 1 / 1
/// 1.053 / 1.666 / 2.281, **1 / 0.97** 0.992 / 1.539 / 2.184 (0.99 or 1.01 across: worse).
/// Open on 2,610 scenes (the same and fresh-14a), once its corner axis came from its bowl:
/// gains 0.95 / 0.96 and weight 0.65 (the choice before the axis) 0.908 / 1.366 / 1.725,
/// **0.93 / 0.95 and 0.8** 0.874 / 1.264 / 1.705 (weights 0.75-0.85 within 0.01°).
///
/// The turns per mm (fourteenth session, the same 2,610 scenes, after the gains; the carry
/// only in the blend and not for estimates flagged `occluder` or `background`): closed 0 /
/// 0 1.167 / 1.993 / 3.064, 0.2° / 0 1.079 / 1.996, **0.3° / 0** 1.055 / 2.021 / 3.064,
/// 0.4° / 0 1.053 / 2.061, 0.3° / 0.2° 1.014 / 2.091 (the up-down turn costs the masks that
/// are too big or too small more than it gains); half-open 0 / 0 0.988 / 1.542 / 2.167,
/// **0.3° / 0.1°** 0.902 / 1.457 / 2.167, 0.2° / 0.2° 0.886 / 1.466, 0.4° / 0.1° 0.932 /
/// 1.484; open 0 / 0 0.874 / 1.261 / 1.706, 0.2° / 0 0.884 / 1.260, 0 / 0.1° 0.868 / 1.249
/// (not kept: 0.006°). With the carry, the half-open gain across went 1 -> **0.98** (0.902 /
/// 1.457 / 2.167 -> 0.856 / 1.415 / 2.159; 0.97: 0.870 / 1.414; 1.02: 1.016 / 1.545; closed
/// 0.98: 1.075 / 1.990 / 2.995, not kept). Carried in the disagreement check too, closed behind a spoon went
/// 3.06 -> 3.28 (its 35 estimates without the `occluder` flag all take the skin's facing:
/// the lips disagree with it, and their centre is not to be trusted either).
///
/// The curve's gains and mean slope (fifteenth session, `scripts/diag/ring_quadric.py
/// MODEL=cubic`, chosen on the 1,350 development scenes only; the mean slope is the median
/// over their clean scenes): closed 0 / 0 in the clear (a quarter cost clean closed mouths
/// 0.01-0.03°), 0 / 0.25 behind an occluder; half-open and open 0.25 / 0.25. Then measured
/// by `mouthpose eval` on the held-out and seven fresh sets (1,800 scenes), mean degrees
/// before -> after: clean 1.041 / 0.867 / 0.853 -> 1.041 / 0.761 / 0.699, poor segmentation
/// 2.130 / 1.572 / 1.252 -> 2.130 / 1.457 / 1.103, spoon 3.391 / 2.037 / 1.732 -> 3.158 /
/// 1.656 / 1.509. Scanned again in the kernel in the sixteenth session (development sets,
/// given state, mean degrees half-open / open; clean, poor segmentation, spoon): 0.25 for
/// both 0.769 / 0.666, 1.208 / 1.196, 1.829 / 1.294; 0.35: 0.763 / 0.627, 1.201 / 1.220,
/// 1.686 / 1.268; 0.5: 0.786 / 0.622, 1.219 / 1.304, 1.597 / 1.287; 0.35 and 0.5 for half-open
/// mouths behind an occluder: 0.761 / 0.627, 1.196 / 1.220, 1.620 / 1.268, but the pipeline
/// test's 12 half-open mouths behind a spoon went 1.98 -> 2.29. Kept: **0.35** (that test's
/// 2.09); on the held-out and eight fresh sets (2,160 scenes) clean 0.727 / 0.697 -> 0.721 /
/// 0.673, poor segmentation 1.419 / 1.079 -> 1.411 / 1.052, spoon 1.640 / 1.397 -> 1.548 /
/// 1.362. Open mouths with poor segmentation on the development sets: 1.196 -> 1.220.
///
/// Scanned again in the seventeenth session, each state's two gains in the clear and behind
/// an occluder, on the traced checked normals and slopes of the development sets
/// (`scripts/diag/curve_gains.py`, which replays the kernel's turn to 0.0000°; mean degrees
/// clean / poor segmentation / spoon, old -> new): closed in the clear 0 / 0 -> **0.3 /
/// 0.25** 1.031 -> 0.965, 1.891 -> 1.802 (0.2-0.4 / 0.2-0.25 within 0.01°; the fifteenth
/// session's numpy split model had found a quarter costing 0.01-0.03°, the kernel's cubic
/// does not), behind an occluder 0 / 0.25 -> **0.3 / 0.35** spoon 2.584 -> 2.373 (0.4 /
/// 0.45: 2.335); half-open in the clear 0.35 / 0.35 -> **0.5 / 0.35** 0.763 -> 0.762, 1.201
/// -> 1.180 (0.7: 0.767, 1.160), behind an occluder kept (0.35 / 0.45 gave spoon 1.635, but
/// the sixteenth session's 0.5 failed the seed-7 spoon guard); open in the clear 0.35 /
/// 0.35 -> **0.5 / 0.35** 0.627 -> 0.618, 1.220 -> 1.222 (0.7 / 0.35: 0.615, 1.230; 0.35 /
/// 0.45: 0.620, 1.254), behind an occluder kept (0.5 / 0.35: spoon 1.259, but 1.364 against
/// 1.356 on the test sets). Then measured by `mouthpose eval` on the held-out
/// and nine fresh sets (2,340 scenes): clean 1.051 / 0.718 / 0.676 -> 0.982 / 0.718 / 0.666,
/// poor segmentation 2.088 / 1.699 / 1.039 -> 1.958 / 1.683 / 1.032, spoon 2.881 / 1.532 /
/// 1.356 -> 2.561 / 1.531 / 1.355.
const fn prior(state: MouthState) -> SkinPrior {
    match state {
        // 3.0°.
        MouthState::Closed => SkinPrior {
            tilt_cos: 0.998_629_5,
            tilt_sin: 0.052_335_96,
            weight: 0.9,
            weight_occluded: 0.8,
            view_gain_across: 1.0,
            view_gain_up: 0.99,
            // 0.3° per mm.
            turn_across_rad_per_mm: 5.235_988e-3,
            turn_up_rad_per_mm: 0.0,
            curve_gain: [0.3, 0.25],
            curve_gain_occluded: [0.3, 0.35],
            curve_slope_up: 0.0671,
        },
        // 2.5°.
        MouthState::HalfOpen => SkinPrior {
            tilt_cos: 0.999_048_2,
            tilt_sin: 0.043_619_39,
            weight: 0.85,
            weight_occluded: 0.7,
            view_gain_across: 0.98,
            view_gain_up: 0.97,
            // 0.3° and 0.1° per mm.
            turn_across_rad_per_mm: 5.235_988e-3,
            turn_up_rad_per_mm: 1.745_329e-3,
            curve_gain: [0.5, 0.35],
            curve_gain_occluded: [0.35, 0.35],
            curve_slope_up: 0.0425,
        },
        // 2.0°.
        MouthState::Open => SkinPrior {
            tilt_cos: 0.999_390_8,
            tilt_sin: 0.034_899_5,
            weight: 0.8,
            weight_occluded: 0.5,
            view_gain_across: 0.93,
            view_gain_up: 0.95,
            turn_across_rad_per_mm: 0.0,
            turn_up_rad_per_mm: 0.0,
            curve_gain: [0.5, 0.35],
            curve_gain_occluded: [0.35, 0.35],
            curve_slope_up: 0.0203,
        },
    }
}

/// `n` turned up by the prior's tilt about the corner axis `x_axis`: towards the direction
/// in the plane normal to `x_axis` that points up in the image (camera -y), which is the nose's
/// for any head rolled less than 90°. `n` itself when the axis is parallel to it.
fn turned_up(n: [f32; 3], x_axis: [f32; 3], p: SkinPrior) -> [f32; 3] {
    let Some(across) = normalize(cross(x_axis, n)) else {
        return n;
    };
    let up = if across[1] > 0.0 {
        scale(across, -1.0)
    } else {
        across
    };
    normalize(add(scale(n, p.tilt_cos), scale(up, p.tilt_sin))).unwrap_or(n)
}

/// `n` with its lean from the line of sight at `centre_mm` scaled by the prior's view gains:
/// the components of `n` normal to the line of sight, along the corner axis `x_axis` (made
/// normal to the line of sight) and across it, are multiplied by
/// [`SkinPrior::view_gain_across`] and [`SkinPrior::view_gain_up`] (the tangent of each lean
/// scaled). `n` itself when the centre or the axis gives no frame.
fn towards_view(n: [f32; 3], centre_mm: [f32; 3], x_axis: [f32; 3], p: SkinPrior) -> [f32; 3] {
    let Some(sight) = normalize(scale(centre_mm, -1.0)) else {
        return n;
    };
    let Some(across) = normalize(sub(x_axis, scale(sight, dot(sight, x_axis)))) else {
        return n;
    };
    let up = cross(sight, across);
    let lean = add(
        scale(across, p.view_gain_across * dot(n, across)),
        scale(up, p.view_gain_up * dot(n, up)),
    );
    normalize(add(scale(sight, dot(n, sight)), lean)).unwrap_or(n)
}

/// `n`, the normal of the skin plane through the ring's centroid `ring_mm`, carried to the
/// pose's centre over a face of the prior's curvature: turned by
/// [`SkinPrior::turn_across_rad_per_mm`] per mm that the centroid lies along the pose's corner
/// axis from the centre (towards the centre's side, as a convex face turns), and by
/// [`SkinPrior::turn_up_rad_per_mm`] per mm across it (small-angle: the turns are added to `n`
/// as tangent vectors). `n` itself if that gives no unit vector.
fn carried_to_centre(n: [f32; 3], ring_mm: [f32; 3], pose: Pose, p: SkinPrior) -> [f32; 3] {
    // x: the corner axis, y: up the mouth (normal x corner axis), origin: the centre.
    let f = pose.frame();
    let offset = sub(ring_mm, f.origin_mm);
    let turn = add(
        scale(f.x, p.turn_across_rad_per_mm * dot(offset, f.x)),
        scale(f.y, p.turn_up_rad_per_mm * dot(offset, f.y)),
    );
    normalize(sub(n, turn)).unwrap_or(n)
}

/// Score factor of an estimate that takes the skin's facing: two estimates of the facing
/// disagreed, so it is low quality (an estimate scores at most 1).
const SKIN_SCORE_FACTOR: f32 = 0.45;

/// `e` with the skin plane's normal (turned up by the state's [`SkinPrior`] and brought
/// towards the line of sight by its view gains) when the two disagree (flag
/// [`QualityFlags::SKIN_FACING`]), else with the two normals blended (the skin's first
/// carried from the ring's centroid to the centre, unless the estimate is flagged
/// [`QualityFlags::OCCLUDER`] or [`QualityFlags::BACKGROUND`]); unchanged without a skin plane near the centre's depth (no ring pushed, too few ring
/// points, a ring that is a strip). The centre, state and model are always the lips'.
/// Then the posture is turned by the ring's curved slope at the centre ([`curved`]).
/// Never inlined: its frame (the ring's eigen-decomposition, a copy of the estimate) must not
/// sit in the caller's while the caller runs the robust analysis.
#[inline(never)]
pub(crate) fn apply(e: Estimate, ring: &SkinRing, curve: &CurveMoments) -> Estimate {
    curved(checked(e, ring), curve)
}

/// Largest slope deviation [`curved`] acts on (about 19°): beyond it the ring's curve is not
/// a face's (it is not reached on the development sets' rings).
const MAX_CURVE_SLOPE: f32 = 0.35;

/// `e` turned by the ring's curved slope at its centre: the cubic height field that the ring
/// fits in the pose's frame ([`CurveMoments::slope_at`]) has the slope `(b, c)` there, and the
/// normal becomes `z - kx b x - ky (c - c0) y`, normalised, with the state's
/// [`SkinPrior::curve_gain`] `(kx, ky)` (or [`SkinPrior::curve_gain_occluded`]) and
/// [`SkinPrior::curve_slope_up`] `c0`. Unchanged where the estimate is flagged
/// [`QualityFlags::BACKGROUND`] (a leaking mask's ring follows its strip), the ring gives no
/// slope, or a slope deviates by more than [`MAX_CURVE_SLOPE`].
///
/// Never inlined: the moments' normal equations (`skin_curve`) need not stack on top of the
/// check's frame.
#[inline(never)]
fn curved(mut e: Estimate, curve: &CurveMoments) -> Estimate {
    let flags = e.quality.flags.0;
    // What `scripts/diag/curve_gains.py` needs to replay the turn with other gains: the
    // normal before it, the slope's deviation `(b, c - c0)` and the frame's x and y.
    #[cfg(feature = "trace")]
    {
        trace_normal!("checked", e.pose.normal);
        let f = e.pose.frame();
        if let Some([b, c]) = curve.slope_at(&f) {
            trace_normal!("curve_slope", [b, c - prior(e.state).curve_slope_up, 0.0]);
            trace_normal!("frame_x", f.x);
            trace_normal!("frame_y", f.y);
        }
    }
    if flags & QualityFlags::BACKGROUND != 0 {
        return e;
    }
    let p = prior(e.state);
    let [kx, ky] = if flags & QualityFlags::OCCLUDER != 0 {
        p.curve_gain_occluded
    } else {
        p.curve_gain
    };
    if kx == 0.0 && ky == 0.0 {
        return e;
    }
    let f = e.pose.frame();
    let Some([b, c]) = curve.slope_at(&f) else {
        return e;
    };
    let up = c - p.curve_slope_up;
    // `!(x <= M)` also catches NaN.
    if !(libm::fabsf(b) <= MAX_CURVE_SLOPE && libm::fabsf(up) <= MAX_CURVE_SLOPE) {
        return e;
    }
    let n = sub(f.z, add(scale(f.x, kx * b), scale(f.y, ky * up)));
    if let Some(pose) = normalize(n).and_then(|n| Pose::new(f.origin_mm, n, f.x)) {
        e.pose = pose;
    }
    trace_normal!("curved", e.pose.normal);
    e
}

/// [`apply`]: the skin check and the blend.
#[inline(always)]
fn checked(mut e: Estimate, ring: &SkinRing) -> Estimate {
    let c = e.pose.centre_mm;
    trace_normal!("lips", e.pose.normal);
    trace_normal!("x_axis", e.pose.x_axis);
    let Some(skin) = ring.plane_near(c[2]) else {
        return e;
    };
    let p = prior(e.state);
    let plane = towards_camera(skin.plane.normal, c);
    trace_normal!("skin", plane);
    let n = turned_up(plane, e.pose.x_axis, p);
    trace_normal!("skin_up", n);
    let n = towards_view(n, c, e.pose.x_axis, p);
    trace_normal!("skin_view", n);
    // Both are unit normals: the angle exceeds the limit when their cosine is below its.
    if !(dot(e.pose.normal, n) < MIN_AGREEMENT_COS) {
        // They agree: the blend.
        let flags = e.quality.flags.0;
        let w = if flags & QualityFlags::OCCLUDER != 0 {
            p.weight_occluded
        } else {
            p.weight
        };
        // Where the lips agree with the skin and nothing flags their centre as doubtful, the
        // skin normal is carried from the ring's centroid to the centre.
        let n = if flags & (QualityFlags::OCCLUDER | QualityFlags::BACKGROUND) == 0 {
            carried_to_centre(n, skin.plane.point_mm, e.pose, p)
        } else {
            n
        };
        trace_normal!("skin_carried", n);
        let blend = add(scale(e.pose.normal, 1.0 - w), scale(n, w));
        if let Some(pose) = normalize(blend).and_then(|b| Pose::new(c, b, e.pose.x_axis)) {
            e.pose = pose;
        }
        return e;
    }
    // Lips with nothing against them but a spoon near by (which may lie in the ring too)
    // give way only to a ring that is a clean surface.
    let lips_clean = e.quality.flags.0 & !QualityFlags::OCCLUDER == 0;
    let ring_clean = skin.eigenvalues_mm2[0] < CLEAN_RING_MAX_MM * CLEAN_RING_MAX_MM;
    if lips_clean && !ring_clean {
        return e;
    }
    if let Some(pose) = Pose::new(c, n, e.pose.x_axis) {
        e.pose = pose;
        e.quality.flags.0 |= QualityFlags::SKIN_FACING;
        e.quality.score *= SKIN_SCORE_FACTOR;
    }
    e
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_agreement_limit_is_ten_degrees() {
        assert!((MIN_AGREEMENT_COS - libm::cosf(10f32.to_radians())).abs() < 1e-5);
    }

    #[test]
    fn the_priors_tilt_by_their_documented_angles() {
        for (state, deg) in [
            (MouthState::Closed, 3.0f32),
            (MouthState::HalfOpen, 2.5),
            (MouthState::Open, 2.0),
        ] {
            let p = prior(state);
            let rad = deg.to_radians();
            assert!((p.tilt_cos - libm::cosf(rad)).abs() < 1e-6, "{state:?}");
            assert!((p.tilt_sin - libm::sinf(rad)).abs() < 1e-6, "{state:?}");
            assert!(p.weight > 0.0 && p.weight < 1.0, "{state:?}");
            // Behind an occluder the skin is trusted no more than in a clear view.
            assert!(
                p.weight_occluded > 0.0 && p.weight_occluded <= p.weight,
                "{state:?}"
            );
        }
    }

    /// A unit normal `deg` below (towards +y, the chin) the direction `(0, 0, -1)`, seen with
    /// the head rolled `roll_deg` about the optical axis.
    fn leaning_down(deg: f32, roll_deg: f32) -> ([f32; 3], [f32; 3]) {
        let (s, c) = (libm::sinf(deg.to_radians()), libm::cosf(deg.to_radians()));
        let (sr, cr) = (
            libm::sinf(roll_deg.to_radians()),
            libm::cosf(roll_deg.to_radians()),
        );
        // Down in the head's frame is (0, 1, 0), its corner axis (1, 0, 0); roll both.
        let n = [-sr * s, cr * s, -c];
        let x_axis = [cr, sr, 0.0];
        (n, x_axis)
    }

    #[test]
    fn the_skin_normal_is_turned_up_by_the_tilt_about_the_corner_axis() {
        let p = prior(MouthState::Closed);
        for roll in [-30.0f32, 0.0, 25.0] {
            for x_sign in [1.0f32, -1.0] {
                // A normal leaning down by exactly the tilt comes out facing straight ahead,
                // whichever way the corner axis points.
                let (n, x_axis) = leaning_down(3.0, roll);
                let up = turned_up(n, scale(x_axis, x_sign), p);
                let ahead = [0.0, 0.0, -1.0];
                let off_deg = libm::acosf(dot(up, ahead).min(1.0)).to_degrees();
                assert!(off_deg < 0.01, "roll {roll}: {off_deg}° off");
                // Turning never moves the normal across the mouth (along the corner axis).
                assert!(dot(up, x_axis).abs() < 1e-6, "roll {roll}");
            }
        }
        // A corner axis parallel to the normal gives no direction to turn in.
        let (n, _) = leaning_down(3.0, 10.0);
        assert_eq!(turned_up(n, n, p), n);
    }

    /// The view gains scale the tangent of the normal's lean from the line of sight, along the
    /// corner axis and across it, wherever the mouth is in the image; the line of sight itself
    /// and gains of 1 change nothing.
    #[test]
    fn the_view_gains_scale_the_lean_from_the_line_of_sight() {
        let p = SkinPrior {
            view_gain_across: 0.9,
            view_gain_up: 0.8,
            ..prior(MouthState::Open)
        };
        let unit = SkinPrior {
            view_gain_across: 1.0,
            view_gain_up: 1.0,
            ..p
        };
        for centre in [
            [0.0f32, 0.0, 300.0],
            [-60.0, 40.0, 250.0],
            [80.0, -30.0, 340.0],
        ] {
            let sight = normalize(scale(centre, -1.0)).unwrap();
            // A corner axis across the line of sight, rolled 20° in the image.
            let x_axis = normalize(cross([0.342, -0.940, 0.0], sight)).unwrap();
            let up = cross(sight, x_axis);
            assert!(dot(towards_view(sight, centre, x_axis, p), sight) > 1.0 - 1e-6);
            for (dir, gain) in [(x_axis, 0.9f32), (up, 0.8), (scale(up, -1.0), 0.8)] {
                let tan = libm::tanf(30f32.to_radians());
                let n = normalize(add(sight, scale(dir, tan))).unwrap();
                let m = towards_view(n, centre, x_axis, p);
                let tan_m = dot(m, dir) / dot(m, sight);
                assert!((tan_m - gain * tan).abs() < 1e-5, "{centre:?}: {tan_m}");
                // The other lean stays zero.
                let other = cross(sight, dir);
                assert!(dot(m, other).abs() < 1e-6, "{centre:?}");
                let same = towards_view(n, centre, x_axis, unit);
                assert!(dot(same, n) > 1.0 - 1e-6, "{centre:?}");
            }
        }
        // A corner axis along the line of sight gives no frame: unchanged.
        let n = normalize([0.1, 0.2, -1.0]).unwrap();
        assert_eq!(towards_view(n, [0.0, 0.0, 300.0], [0.0, 0.0, -1.0], p), n);
    }

    /// On a face curved as the prior says, the plane of a ring whose centroid lies off the
    /// centre faces as the surface does at the centroid; carried to the centre it faces as the
    /// surface does there. No offset or no curvature changes nothing.
    #[test]
    fn the_skin_normal_is_carried_from_the_rings_centroid_to_the_centre() {
        let (r_across_mm, r_up_mm) = (80.0f32, 120.0f32);
        let p = SkinPrior {
            turn_across_rad_per_mm: 1.0 / r_across_mm,
            turn_up_rad_per_mm: 1.0 / r_up_mm,
            ..prior(MouthState::Closed)
        };
        let centre = [20.0f32, -10.0, 300.0];
        let facing = normalize([0.2, -0.1, -1.0]).unwrap();
        let x_axis = normalize(cross([0.0, 1.0, 0.0], facing)).unwrap();
        let pose = Pose::new(centre, facing, x_axis).unwrap();
        let up = cross(pose.normal, pose.x_axis);
        for (du, dv) in [(3.0f32, -2.0f32), (-5.0, 1.5), (0.5, 4.0)] {
            let ring = add(centre, add(scale(pose.x_axis, du), scale(up, dv)));
            // The surface normal at the centroid: leaning by du / r and dv / r.
            let at_ring = normalize(add(
                pose.normal,
                add(
                    scale(pose.x_axis, du / r_across_mm),
                    scale(up, dv / r_up_mm),
                ),
            ))
            .unwrap();
            let carried = carried_to_centre(at_ring, ring, pose, p);
            assert!(
                dot(carried, pose.normal) > 1.0 - 1e-6,
                "{du} {dv}: {carried:?}"
            );
            // No curvature: as it was.
            let flat = SkinPrior {
                turn_across_rad_per_mm: 0.0,
                turn_up_rad_per_mm: 0.0,
                ..p
            };
            let same = carried_to_centre(at_ring, ring, pose, flat);
            assert!(dot(same, at_ring) > 1.0 - 1e-6, "{du} {dv}: {same:?}");
        }
        // A ring centred on the centre: as it was.
        let same = carried_to_centre(pose.normal, centre, pose, p);
        assert!(dot(same, pose.normal) > 1.0 - 1e-6, "{same:?}");
    }

    /// An estimate of `state` at (0, 10, 300) mm facing the camera, x along the camera's x,
    /// flagged `flags`.
    fn facing_camera(state: MouthState, flags: u16) -> Estimate {
        use crate::estimate::{Mode, Model, PointCounts, Quality, SpatialConic};
        use crate::fit::quadric::FitMetrics;
        use crate::geom::Frame;
        use crate::state::{StateEvidence, StateSource};
        let frame = Frame {
            origin_mm: [0.0, 10.0, 300.0],
            x: [1.0, 0.0, 0.0],
            y: [0.0, -1.0, 0.0],
            z: [0.0, 0.0, -1.0],
        };
        Estimate {
            state,
            state_source: StateSource::Given,
            evidence: StateEvidence {
                opening_width_mm: 20.0,
                opening_height_mm: 20.0,
                aspect: 1.0,
                cavity_fraction: 0.3,
            },
            mode: Mode::Robust,
            pose: Pose {
                centre_mm: frame.origin_mm,
                normal: frame.z,
                x_axis: frame.x,
            },
            model: Model::Circle(SpatialConic {
                frame,
                semi_major_mm: 10.0,
                semi_minor_mm: 10.0,
            }),
            fit: FitMetrics {
                rmse_mm: 0.2,
                mae_mm: 0.2,
                r2: 1.0,
                count: 100,
            },
            points: PointCounts {
                input: 2000,
                valid: 2000,
                voxels: 900,
                surface: 600,
                inliers: 100,
            },
            quality: Quality {
                score: 1.0,
                arc_coverage: 1.0,
                flags: QualityFlags(flags),
            },
        }
    }

    /// The moments of a ring 20-35 mm round `e`'s centre on the surface
    /// `w = b u + c v + 0.004 u² + 0.006 v²` of `e`'s pose frame.
    fn ring_sloped(e: &Estimate, b: f32, c: f32) -> CurveMoments {
        let f = e.pose.frame();
        let mut m = CurveMoments::new();
        m.reset(f.to_camera([3.0, -2.0, -4.0]));
        for i in 0..800 {
            let phi = i as f32 * 0.047;
            let r = 20.0 + 15.0 * (i % 5) as f32 / 4.0;
            let (u, v) = (r * libm::cosf(phi), 0.6 * r * libm::sinf(phi));
            let w = b * u + c * v + 0.004 * u * u + 0.006 * v * v;
            m.push(f.to_camera([u, v, w]));
        }
        m
    }

    #[test]
    fn the_posture_is_turned_by_a_share_of_the_rings_curved_slope() {
        for state in [MouthState::Closed, MouthState::HalfOpen, MouthState::Open] {
            for flags in [0, QualityFlags::OCCLUDER] {
                let e = facing_camera(state, flags);
                let p = prior(state);
                let (b, c) = (0.1, p.curve_slope_up + 0.08);
                let turned = curved(e, &ring_sloped(&e, b, c));
                let f = e.pose.frame();
                // The gains of the estimate's state, in the clear or behind an occluder.
                let [kx, ky] = if flags == 0 {
                    p.curve_gain
                } else {
                    p.curve_gain_occluded
                };
                let want =
                    normalize(sub(f.z, add(scale(f.x, kx * 0.1), scale(f.y, ky * 0.08)))).unwrap();
                let off = libm::acosf(dot(turned.pose.normal, want).min(1.0)).to_degrees();
                assert!(off < 0.01, "{state:?} {flags:#x}: {off}° from {want:?}");
                // It did turn: by atan(|(kx 0.1, ky 0.08)|), 2.3-3.3° with these gains.
                let by = libm::acosf(dot(turned.pose.normal, f.z).min(1.0)).to_degrees();
                let expected = libm::atanf(libm::hypotf(kx * 0.1, ky * 0.08)).to_degrees();
                assert!(
                    by > 1.0 && (by - expected).abs() < 0.02,
                    "{state:?} {flags:#x}: {by}° ({expected}°)"
                );
                assert_eq!(turned.pose.centre_mm, e.pose.centre_mm);
            }
        }
    }

    #[test]
    fn a_leak_is_not_turned_by_the_curve() {
        for (state, flags, turned) in [
            (MouthState::Open, QualityFlags::BACKGROUND, false),
            (
                MouthState::HalfOpen,
                QualityFlags::BACKGROUND | QualityFlags::OCCLUDER,
                false,
            ),
            (MouthState::Closed, QualityFlags::BACKGROUND, false),
            (MouthState::Closed, 0, true),
            (MouthState::Closed, QualityFlags::OCCLUDER, true),
            (MouthState::HalfOpen, QualityFlags::OCCLUDER, true),
        ] {
            let e = facing_camera(state, flags);
            let ring = ring_sloped(&e, 0.1, prior(state).curve_slope_up + 0.08);
            let moved = curved(e, &ring).pose.normal != e.pose.normal;
            assert_eq!(moved, turned, "{state:?} flags {flags:#x}");
        }
        // No ring: no turn.
        let e = facing_camera(MouthState::Open, 0);
        assert_eq!(curved(e, &CurveMoments::new()).pose, e.pose);
    }
}
