//! The host's skin-ring consensus plane (`mouthpose::skin_ring::consensus_plane`), which
//! starts the ring's plane trim: on a noisy camera-facing patch with up to a third of its
//! points lifted 20-60 mm in front of it (a spoon's pixels mixed into the ring), the plane it
//! picks is the patch's; it is the same on every call; too few or collinear points give none.

use mouthpose::skin_ring::{consensus_plane, CONSENSUS_BAND_MM};
use mouthpose_tests::gen::{all_to_f32, facing_normal, gaussian, plane_basis};
use mouthpose_tests::pose::{angle_between_lines, dot};
use mouthpose_tests::tolerance::{CONSENSUS_NORMAL_RAD, CONSENSUS_PATCH_MM};
use proptest::prelude::*;

/// Patch points and outliers (camera frame, mm) and the patch's unit normal and centre.
#[derive(Debug, Clone)]
struct Scene {
    normal: [f64; 3],
    centre: [f64; 3],
    patch: Vec<[f32; 3]>,
    outliers: Vec<[f32; 3]>,
}

fn scene() -> impl Strategy<Value = Scene> {
    (
        // Facing the camera within 40°, seen within 21° of the optical axis: within 61° of
        // the line of sight (the consensus tries no plane seen beyond 70°).
        facing_normal(0.7),
        (-60.0..60.0f64, -50.0..50.0f64, 200.0..400.0f64),
        (20.0..40.0f64, 15.0..30.0f64),
        0.0..0.5f64,
        prop::collection::vec((0.0..1.0f64, 0.0..1.0f64), 60..600),
        0.0..0.4f64,
        any::<u64>(),
    )
        .prop_map(|(n, c, (hu, hv), sigma, unit, share, seed)| {
            let (u, w) = plane_basis(n);
            let mut patch = vec![];
            let mut outliers = vec![];
            // Every k-th point (k >= 3; the seed picks the phase) is lifted 20-60 mm in front
            // of the patch, towards the camera (the normal faces it).
            let every = if share > 0.0 {
                (1.0 / share).round() as usize
            } else {
                usize::MAX
            };
            let count = unit.len() as f64;
            for (i, &(g1, g2)) in unit.iter().enumerate() {
                // Spread over the whole patch whatever the draws (a golden-ratio sequence
                // across, evenly down): a shrunk case of identical points has no plane.
                let s = 2.0 * (i as f64 * 0.618_034).fract() - 1.0;
                let t = 2.0 * (i as f64 + 0.5) / count - 1.0;
                let lift = if every != usize::MAX && (i + (seed as usize % every)) % every == 0 {
                    20.0 + 40.0 * g1
                } else {
                    sigma * gaussian(g1, g2)
                };
                let (a, b) = (s * hu, t * hv);
                let centre = [c.0, c.1, c.2];
                let p = [0, 1, 2].map(|k| centre[k] + a * u[k] + b * w[k] + lift * n[k]);
                if lift >= 20.0 {
                    outliers.push(p);
                } else {
                    patch.push(p);
                }
            }
            Scene {
                normal: n,
                centre: [c.0, c.1, c.2],
                patch: all_to_f32(&patch),
                outliers: all_to_f32(&outliers),
            }
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn the_consensus_plane_is_the_patch_behind_the_outliers(s in scene()) {
        let all: Vec<[f32; 3]> = s.patch.iter().chain(&s.outliers).copied().collect();
        let plane = consensus_plane(&all, CONSENSUS_BAND_MM).expect("a plane");
        prop_assert_eq!(consensus_plane(&all, CONSENSUS_BAND_MM), Some(plane));
        let n = plane.normal.map(f64::from);
        let tilt = angle_between_lines(n, s.normal);
        prop_assert!(tilt < CONSENSUS_NORMAL_RAD, "tilt {} rad", tilt);
        let p0 = plane.point_mm.map(f64::from);
        let far = s
            .patch
            .iter()
            .map(|p| dot([0, 1, 2].map(|k| f64::from(p[k]) - p0[k]), n).abs())
            .fold(0.0f64, f64::max);
        prop_assert!(far < CONSENSUS_PATCH_MM, "a patch point {} mm off (centre {:?})", far, s.centre);
    }
}

#[test]
fn too_few_or_collinear_points_give_no_plane() {
    assert_eq!(
        consensus_plane(&[[0.0, 0.0, 300.0]; 2], CONSENSUS_BAND_MM),
        None
    );
    let line: Vec<[f32; 3]> = (0..100).map(|i| [i as f32 * 0.5, 0.0, 300.0]).collect();
    assert_eq!(consensus_plane(&line, CONSENSUS_BAND_MM), None);
    let square: Vec<[f32; 3]> = (0..100)
        .map(|i| [(i % 10) as f32 * 3.0, (i / 10) as f32 * 3.0, 300.0])
        .collect();
    assert_eq!(consensus_plane(&square, 0.0), None);
    assert!(consensus_plane(&square, CONSENSUS_BAND_MM).is_some());
    // The same square seen edge-on (80° from its normal) is no face.
    let edge_on: Vec<[f32; 3]> = square
        .iter()
        .map(|p| [p[0] * 0.17, p[1], 300.0 + p[0] * 0.98])
        .collect();
    assert_eq!(consensus_plane(&edge_on, CONSENSUS_BAND_MM), None);
}
