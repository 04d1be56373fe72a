//! A spoon in the lips' place: when the robust estimate's centre lies far in front of the
//! skin around the mouth, what it fitted was not the lips.
//!
//! A spoon that hides most of the mouth is the largest component of the cloud and the lips
//! left beside it are fragments too small for the occluder split's hidden-face rule
//! ([`super::components`]), so the estimate fits the spoon's bowl or handle (the synthetic
//! development and fresh sets' worst spoon scenes, 38-115° off). The skin ring, outside the
//! mask, still says where the face is: its plane from the ring's bins within
//! [`crate::skin::GATE_MM`] of its most populated one ([`crate::skin::SkinRing::densest_depth_mm`],
//! [`crate::skin::SkinRing::plane_near`]; the host leaves a spoon's pixels out of the ring, so
//! that bin is the skin's however far in front of it the spoon is).
//! The mouth's own voxels lie up to 9.5 mm (median over scenes), 11-12 mm (95th percentile)
//! and 20 mm (the largest) in front of the skin's plane on 600 clean development scenes, and
//! a fitted centre less: an estimate centred more than [`CENTRE_FRONT_MM`] in front of it is
//! on something else. The voxels the estimate worked on that lie more than [`CUT_FRONT_MM`]
//! in front of the skin are then set aside, the occluder split runs again on the rest and the
//! estimate is made again, flagged [`crate::estimate::QualityFlags::OCCLUDER`] (its error, if
//! it fails, is the frame's). A depth limit for every frame was tried and not kept: each limit
//! from 15 to 40 mm fixed some spoons and broke others (`docs/DEVELOPING.md`, twelfth
//! session); here only estimates that are already off are made again.
//!
//! An opening's conic wider than a mouth ([`super::OPENING_MAX_SEMI_MM`]) is no fit, but
//! the first estimate takes it: the direct fit of a spoon's edge is such a conic, centred
//! far in front of the face, and that is what tells this module the spoon took the lips'
//! place (fresh-12 `half_open_spoon_0029`, a spoon 51 mm in front). Without the skin test
//! firing, an estimate with such a conic is made again on the same cloud with the bound
//! (seventeenth session: held-out `open_spoon_0004`'s 141 x 58 mm ellipse, 63 mm off
//! centre and 22.8° off, is then taken for a closed mouth 0.6° off), and the skin test
//! looks at that estimate too.
//!
//! Bounded: at most three estimates and one pass over the cloud more. Flash: about 0.5 KiB on
//! the M4F (docs/BENCHMARKS.md).

use super::components::drop_occluders;
use super::OPENING_MAX_SEMI_MM;
use crate::error::Error;
use crate::estimate::{Estimate, Model, PointCounts};
use crate::skin::SkinRing;
use crate::state::StatePolicy;
use crate::voxel::Voxel;

/// An estimate centred more than this in front of the skin ring's plane is not on the lips,
/// mm. Measured with [`CUT_FRONT_MM`] at 15 mm (1,350 development scenes, robust, 1 mm; mean
/// degrees behind a spoon, closed / half-open / open, from 3.67 / 2.95 / 1.82): 15 mm 2.61 /
/// 2.47 / 1.82 but held-out half-open behind a spoon 1.97 -> 2.29 (estimates on the lips,
/// made again), **20 mm** 2.83 / 2.52 / 1.82 with held-out unchanged, 25 mm 3.64 / 2.52 / 1.82.
/// No clean or poor-segmentation scene of the development, held-out or three fresh sets moves.
/// (The scan took the skin's plane round the ring's most populated bins. The twelfth session
/// kept a plane from the bins behind the estimate's centre instead, for 0.1 KiB of flash it
/// lacked; that plane missed the skin of fresh-12's `half_open_spoon_0029`, a spoon 51 mm in
/// front of the mouth, which stayed 60° off. Back to the densest bins in the thirteenth
/// session: that scene 1.3° off, no other of 2,160 scenes of 13 sets moved.)
pub const CENTRE_FRONT_MM: f32 = 20.0;
/// ... and then the voxels more than this in front of it are set aside, mm (20 mm: the same
/// on the development scenes, fresh-12's half-open mouths behind a spoon 2.20 -> 2.30).
pub const CUT_FRONT_MM: f32 = 15.0;

/// The robust estimate of the down-sampled cloud `cells` (key-sorted, as the grid leaves it),
/// occluders split off first ([`drop_occluders`]), made again without what lies far in front
/// of the skin of `ring` when its centre does (see the module doc). With a contour sink
/// (figures and exports) the kept estimate is made once more, so that the sink sees its
/// contour only.
pub(crate) fn estimate(
    cells: &mut [Voxel],
    voxel_on: bool,
    policy: StatePolicy,
    counts: PointCounts,
    ring: &SkinRing,
    contour_sink: Option<&mut dyn FnMut([f32; 3])>,
) -> Result<Estimate, Error> {
    let mut kept = drop_occluders(cells, voxel_on);
    let mut removed = kept < cells.len();
    // The first pass takes any conic, however wide: a spoon's, centred far in front of the
    // face, is what the skin test catches. Once a pass has fitted a conic wider than a mouth,
    // or the cloud has been cut, the passes take none wider than a mouth.
    let (mut bounded, mut cut) = (false, false);
    // The skin: the ring's bins round its most populated one (the ring does not change
    // between passes).
    let skin = ring
        .densest_depth_mm()
        .and_then(|z_mm| ring.plane_near(z_mm))
        .map(|s| s.plane);
    // At most three passes: one with a conic wider than a mouth, once more without it, once
    // more without what lies far in front of the skin. A loop, so that the firmware has one
    // call of the estimate here (two cost the flash it lacks).
    let estimate = loop {
        let max_semi_mm = if bounded {
            OPENING_MAX_SEMI_MM
        } else {
            f32::INFINITY
        };
        let e = super::estimate(&cells[..kept], policy, counts, removed, max_semi_mm, None);
        let Ok(got) = &e else {
            break e;
        };
        let in_front =
            skin.filter(|s| !cut && s.signed_distance_mm(got.pose.centre_mm) > CENTRE_FRONT_MM);
        if let Some(s) = in_front {
            let near = super::components::move_to_end(&mut cells[..kept], |c| {
                s.signed_distance_mm(c.centroid_mm()) > CUT_FRONT_MM
            });
            kept = drop_occluders(&mut cells[..near], voxel_on);
            removed = true;
            cut = true;
        } else if !bounded && conic_wider_than(got, OPENING_MAX_SEMI_MM) {
            // The same cloud again, with the bound.
        } else {
            break e;
        }
        bounded = true;
    };
    // The kept estimate's conic is within the bound either way, so the sink's run with it
    // makes the same estimate.
    match contour_sink {
        Some(sink) => super::estimate(
            &cells[..kept],
            policy,
            counts,
            removed,
            OPENING_MAX_SEMI_MM,
            Some(sink),
        ),
        None => estimate,
    }
}

/// `e`'s conic (an opening's ellipse or circle) has a semi-axis beyond `max_mm`.
fn conic_wider_than(e: &Estimate, max_mm: f32) -> bool {
    match &e.model {
        Model::Ellipse(c) | Model::Circle(c) => c.semi_major_mm > max_mm,
        Model::Quadric(_) => false,
    }
}
