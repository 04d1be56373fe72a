//! The lips' facing checked against, and blended with, the skin around them ([`crate::skin`]).
//!
//! Where the lips' own estimate and the plane of the skin ring disagree by more than
//! 10° ([`MIN_AGREEMENT_COS`]), the lips are the ones that are wrong far more often than not: the
//! far lip's border hidden behind its crest (a closed mouth seen from above or below), a spoon
//! over the lips or taking their place, an eroded mask. The posture then faces as the skin
//! does, flagged [`QualityFlags::SKIN_FACING`] and low quality.
//!
//! Below that disagreement the posture is the two blended, [`SKIN_WEIGHT`] of the skin's normal
//! to the rest of the lips'. Their errors are of unrelated kinds: the skin plane is 2-4° off
//! the mouth's (philtrum, sulcus), the lips' contour and border follow what the view shows of
//! them (a lip seen from above or below, or from the side, hides its edge behind its crest).
//!
//! A disagreeing ring does not overrule lips that have nothing against them but a spoon near
//! by, unless the ring is a clean surface: a spoon near the lips lies in the ring too, and
//! pulls its plane 8-14° off.
//!
//! Measured (sixth session, `docs/DEVELOPING.md`; robust mode, 1 mm, given state, the ring
//! 2.5-10 mm outside the mask as `mouthpose fit` feeds it; mean degrees off the truth without
//! the ring -> with the check alone), on a set drawn after the rule was settled (seed 70707,
//! 20 scenes per cell): clean closed 4.05 -> 2.48, half-open 2.64 -> 2.30, open 2.12 -> 2.12;
//! poor segmentation 8.53 -> 7.64, 9.84 -> 3.91, 6.39 -> 3.47; spoon 19.56 -> 5.88, 16.54 ->
//! 5.61, 7.45 -> 4.17. The blend (seventh session), on 1,392 development scenes (308 clean
//! and 78 with each perturbation per state): clean 2.86 -> 2.79 / 2.08 -> 1.75 / 1.60 -> 1.23
//! (closed / half-open / open), the perturbed cells within -0.3..+0.03°.

use crate::estimate::{Estimate, QualityFlags};
use crate::geom::{add, dot, normalize, scale, towards_camera};
use crate::pose::Pose;
use crate::skin::SkinRing;

/// Disagreement between the lips' normal and the skin plane's beyond which the skin's is
/// taken: 10°, as the cosine of the angle between the two unit normals. Not tuned: in the
/// first prototype (numpy, the same sets) 8° and 15° gave the same means within 0.1-0.3°.
const MIN_AGREEMENT_COS: f32 = 0.984_81;

/// A ring whose RMS distance from its plane is below this is a clean surface, mm (the skin's
/// own curvature over a ring 2.5-10 mm wide gives 1-3 mm; a spoon in the ring 5-8 mm).
const CLEAN_RING_MAX_MM: f32 = 2.5;

/// Weight of the skin plane's normal in the posture when it agrees with the lips' (the lips'
/// gets the rest). On the development sets (mean degrees, clean scenes; closed / half-open /
/// open): 0 gives 2.86 / 2.08 / 1.60, 0.25 2.78 / 1.78 / 1.25, 0.3 2.79 / 1.75 / 1.23, 0.35
/// 2.81 / 1.73 / 1.22; 0.5 (two sets only) 0.1-0.2° worse than 0.25 for closed mouths.
pub(crate) const SKIN_WEIGHT: f32 = 0.3;

/// Score factor of an estimate that takes the skin's facing: two estimates of the facing
/// disagreed, so it is low quality (an estimate scores at most 1).
const SKIN_SCORE_FACTOR: f32 = 0.45;

/// `e` with the skin plane's normal when the two disagree (flag
/// [`QualityFlags::SKIN_FACING`]), else with the two normals blended ([`SKIN_WEIGHT`]);
/// unchanged without a skin plane near the centre's depth (no ring pushed, too few ring
/// points, a ring that is a strip). The centre, state and model are always the lips'.
/// Never inlined: its frame (the ring's eigen-decomposition, a copy of the estimate) must not
/// sit in the caller's while the caller runs the robust analysis.
#[inline(never)]
pub(crate) fn apply(mut e: Estimate, ring: &SkinRing) -> Estimate {
    let c = e.pose.centre_mm;
    trace_normal!("lips", e.pose.normal);
    trace_normal!("x_axis", e.pose.x_axis);
    let Some(skin) = ring.plane_near(c[2]) else {
        return e;
    };
    let n = towards_camera(skin.plane.normal, c);
    trace_normal!("skin", n);
    // Both are unit normals: the angle exceeds the limit when their cosine is below its.
    if !(dot(e.pose.normal, n) < MIN_AGREEMENT_COS) {
        // They agree: the blend.
        let blend = add(
            scale(e.pose.normal, 1.0 - SKIN_WEIGHT),
            scale(n, SKIN_WEIGHT),
        );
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
}
