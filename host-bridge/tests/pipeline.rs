//! End-to-end properties of the kernel pipeline on synthetic D405 scenes (`mouthpose synth`):
//! accuracy guards, invariants (rigid motion, point order, input kind) and typed errors.
//!
//! The accuracy bounds are regression guards set well above the measured means (README,
//! "Accuracy"), not the targets themselves; the targets are measured by `mouthpose eval`.

use mouthpose::synth::{self, MouthState as SynthState, Perturb, SceneSpec};
use mouthpose_kernel::estimate::{Quality, QualityFlags};
use mouthpose_kernel::geom::{norm, sub};
use mouthpose_kernel::pipeline::{Config, Estimator};
use mouthpose_kernel::pose::angle_between_rad;
use mouthpose_kernel::voxel::Voxel;
use mouthpose_kernel::{Degeneracy, Error, Estimate, Mode, MouthState, StatePolicy};

fn kernel_state(s: SynthState) -> MouthState {
    match s {
        SynthState::Closed => MouthState::Closed,
        SynthState::HalfOpen => MouthState::HalfOpen,
        SynthState::Open => MouthState::Open,
    }
}

fn run_points(points: &[[f32; 3]], config: &Config) -> Result<Estimate, Error> {
    let mut est = Estimator::from_storage(vec![Voxel::EMPTY; 2 * points.len() + 1024]);
    est.begin(config)?;
    for p in points {
        est.push_point(*p);
    }
    est.finish()
}

fn run_depth(scene: &synth::Scene, config: &Config) -> Result<Estimate, Error> {
    let mut est = Estimator::from_storage(vec![Voxel::EMPTY; 2 * scene.cloud_mm.len() + 1024]);
    est.begin(config)?;
    let w = scene.depth.width as usize;
    for v in 0..scene.depth.height as usize {
        est.push_depth_row(
            &scene.intrinsics,
            v as u16,
            &scene.depth.data[v * w..(v + 1) * w],
            &scene.mask.data[v * w..(v + 1) * w],
        )?;
    }
    est.finish()
}

/// Scene `index` of the cell (`state`, `perturb`) of the set with master seed `seed`, as
/// `mouthpose synth --seed SEED` draws it (head turned up to 35°, 200-350 mm).
fn scene(seed: u64, state: SynthState, perturb: Perturb, index: u64) -> synth::Scene {
    synth::generate(
        &SceneSpec::for_cell(state, perturb, 35.0, [200.0, 350.0]),
        synth::scene_seed(seed, state, perturb, index),
    )
}

fn scenes(state: SynthState, perturb: Perturb, n: u64) -> Vec<synth::Scene> {
    (0..n).map(|i| scene(7, state, perturb, i)).collect()
}

/// Distance from an estimated centre to the scene's true centre, mm.
fn centre_off_mm(centre_mm: [f32; 3], s: &synth::Scene) -> f32 {
    norm(sub(centre_mm, f3(s.truth.centre_mm)))
}

fn deg(a: [f32; 3], b: [f32; 3]) -> f32 {
    angle_between_rad(a, b).to_degrees()
}

/// Regression guards on clean scenes: (state, max median angle error deg, max mean angle error
/// deg, max median centre error mm). Measured on these 12 scenes per state (seed 7) when the
/// guards were set: closed median 3.5 / mean 8.1 (two outliers near 30 deg, see README), half-open
/// median 1.9 / mean 3.6, open under 2. The guards sit a little above, so a regression fails the test.
const CLEAN_GUARDS: [(SynthState, f32, f32, f32); 3] = [
    (SynthState::Closed, 4.5, 10.0, 2.5),
    (SynthState::HalfOpen, 2.5, 4.5, 2.5),
    (SynthState::Open, 2.0, 2.5, 2.5),
];

#[test]
fn robust_mode_is_accurate_on_clean_scenes_with_the_given_state() {
    for (state, max_median_deg, max_mean_deg, max_median_mm) in CLEAN_GUARDS {
        let mut angles = vec![];
        let mut centres = vec![];
        for s in scenes(state, Perturb::None, 12) {
            let cfg = Config {
                state: StatePolicy::Given(kernel_state(state)),
                ..Config::default()
            };
            let e = run_depth(&s, &cfg).unwrap_or_else(|err| {
                panic!("{state:?} seed {}: {err}", s.truth.seed.unwrap_or(0))
            });
            angles.push(deg(e.pose.normal, f3(s.truth.normal)));
            centres.push(centre_off_mm(e.pose.centre_mm, &s));
        }
        let mean = angles.iter().sum::<f32>() / angles.len() as f32;
        centres.sort_by(f32::total_cmp);
        let median = centres[centres.len() / 2];
        let mut sorted = angles.clone();
        sorted.sort_by(f32::total_cmp);
        let median_deg = sorted[sorted.len() / 2];
        assert!(
            median_deg <= max_median_deg,
            "{state:?}: median angle {median_deg:.2} deg > {max_median_deg} ({angles:?})"
        );
        assert!(
            mean <= max_mean_deg,
            "{state:?}: mean angle {mean:.2} deg > {max_mean_deg} ({angles:?})"
        );
        assert!(
            median <= max_median_mm,
            "{state:?}: median centre {median:.2} mm > {max_median_mm}"
        );
    }
}

#[test]
fn auto_state_matches_the_truth_on_clean_scenes() {
    let mut right = 0;
    let mut total = 0;
    let mut wrong = vec![];
    for state in [SynthState::Closed, SynthState::HalfOpen, SynthState::Open] {
        for s in scenes(state, Perturb::None, 10) {
            total += 1;
            match run_depth(&s, &Config::default()) {
                Ok(e) if e.state == kernel_state(state) => right += 1,
                Ok(e) => wrong.push(format!("{state:?} -> {:?} ({:?})", e.state, e.evidence)),
                Err(err) => wrong.push(format!("{state:?} -> error {err}")),
            }
        }
    }
    assert!(
        right as f32 >= 0.9 * total as f32,
        "auto state right {right}/{total}: {wrong:#?}"
    );
}

/// A spoon over a closed mouth (issue #2: "the estimate must then say that its quality is
/// low"): on these 12 scenes (seed 7) every estimate is flagged low. (Before the occluder
/// split's removals set the `occluder` flag, scene 10 was not.)
#[test]
fn closed_mouths_behind_a_spoon_are_flagged_low() {
    let cfg = Config {
        state: StatePolicy::Given(MouthState::Closed),
        ..Config::default()
    };
    for s in scenes(SynthState::Closed, Perturb::Spoon, 12) {
        let seed = s.truth.seed.unwrap_or(0);
        let e = run_depth(&s, &cfg).unwrap_or_else(|err| panic!("seed {seed}: {err}"));
        assert!(
            e.quality.is_low(),
            "seed {seed}: quality {:?} not low",
            e.quality
        );
        assert!(
            e.quality.flags.has(QualityFlags::OCCLUDER)
                || e.quality.flags.has(QualityFlags::INCONSISTENT)
                || e.quality.flags.has(QualityFlags::PARTIAL_CONTOUR),
            "seed {seed}: no reason given: {:?}",
            e.quality
        );
    }
}

/// Spoons that hide so much of the mouth that they are the largest connected surface in the
/// mask (development set seed 4242, `docs/DEVELOPING.md`: scenes `closed_spoon_0007`,
/// `closed_spoon_0011`, `open_spoon_0007`). The posture was fitted to the spoon (38, 27 and
/// 36 deg off); now the spoon is dropped and the lips beside it are fitted (6.4, 1.6 and
/// 1.4 deg when this was written).
#[test]
fn a_spoon_larger_than_the_visible_lips_is_not_fitted() {
    for (state, index) in [
        (SynthState::Closed, 7),
        (SynthState::Closed, 11),
        (SynthState::Open, 7),
    ] {
        let s = scene(4242, state, Perturb::Spoon, index);
        let cfg = Config {
            state: StatePolicy::Given(kernel_state(state)),
            ..Config::default()
        };
        let e = run_depth(&s, &cfg).unwrap_or_else(|err| panic!("{state:?} {index}: {err}"));
        let angle = deg(e.pose.normal, f3(s.truth.normal));
        assert!(angle <= 10.0, "{state:?} {index}: {angle:.1} deg off");
        assert!(
            e.quality.flags.has(QualityFlags::OCCLUDER),
            "{state:?} {index}: {:?}",
            e.quality
        );
    }
}

/// A spoon that hides most of a half-open opening leaves too short an arc of the inner
/// contour for an ellipse ("no contour found" before). With the state given, the estimate
/// comes from the lips' outer border and the traced arc, and says it is partial and low
/// quality (development sets, `docs/DEVELOPING.md`: seed 4242 `half_open_spoon_0000` and seed
/// 2027 `half_open_spoon_0004` 2.8 and 2.5 deg off when this was written), and one whose
/// mask was eroded into the lips, so that there is no lip outline either (seed 2027
/// `half_open_poor_seg_0010`: the lip surface's normal, 12 deg off).
#[test]
fn a_mostly_hidden_opening_gets_a_partial_low_quality_estimate() {
    let cfg = Config {
        state: StatePolicy::Given(MouthState::HalfOpen),
        ..Config::default()
    };
    for (perturb, seed, index, max_deg) in [
        (Perturb::Spoon, 4242, 0, 6.0),
        (Perturb::Spoon, 2027, 4, 6.0),
        // An eroded mask: no lip outline either; the lip surface faces (12 deg off).
        (Perturb::PoorSeg, 2027, 10, 20.0),
    ] {
        let s = scene(seed, SynthState::HalfOpen, perturb, index);
        let e = run_depth(&s, &cfg).unwrap_or_else(|err| panic!("{seed}/{index}: {err}"));
        assert_eq!(e.state, MouthState::HalfOpen);
        assert!(matches!(e.model, mouthpose_kernel::Model::Ellipse(_)));
        assert!(e.quality.is_low(), "{seed}/{index}: {:?}", e.quality);
        // The arc is too short to fit.
        for flag in [QualityFlags::PARTIAL_CONTOUR, QualityFlags::NO_CURVE_FIT] {
            assert!(e.quality.flags.has(flag), "{seed}/{index}: {:?}", e.quality);
        }
        let angle = deg(e.pose.normal, f3(s.truth.normal));
        assert!(angle <= max_deg, "{seed}/{index}: {angle:.1} deg off");
    }
}

/// Two half-open mouths behind a spoon (seed 2027 `half_open_spoon_0002` and `_0016`) where
/// the spoon's plane outscored the lips' and took the lip surface, 53 deg off (54 deg and
/// score 0 for `_0002` since the sixth session), until points in front of a RANSAC hypothesis
/// counted against it (`gate::FRONT_PENALTY`): now the lips are found, 83 and 97 % of the
/// contour traced, 5.2 and 2.3 deg off when this was written, flagged `occluder`.
#[test]
fn a_spoon_in_front_of_the_lips_does_not_take_the_ring_plane() {
    let cfg = Config {
        state: StatePolicy::Given(MouthState::HalfOpen),
        ..Config::default()
    };
    for index in [2, 16] {
        let s = scene(2027, SynthState::HalfOpen, Perturb::Spoon, index);
        let e = run_depth(&s, &cfg).unwrap_or_else(|err| panic!("{index}: {err}"));
        assert!(
            e.quality.flags.has(QualityFlags::OCCLUDER),
            "{index}: {:?}",
            e.quality
        );
        assert!(e.quality.arc_coverage >= 0.75, "{index}: {:?}", e.quality);
        let angle = deg(e.pose.normal, f3(s.truth.normal));
        assert!(angle <= 8.0, "{index}: {angle:.1} deg off");
    }
}

/// The centre's depth (`docs/GROUND_TRUTH.md`). An opening's centre is the centre of its
/// inner contour at the contour's mean depth. The contour is bowl-shaped (corners 1-4 mm
/// deeper than the top and bottom middle); the plane model's value at the centre is the
/// middle's depth, which put half-open centres a median 1.2 mm in front of the truth (also on
/// these scenes); the estimate takes the bowl's mean along the fitted curve. A closed mouth's
/// centre is on the lip line, at the bottom of the groove where the lips meet; the mean
/// residual of 1 mm bins read it shallow (0.8 mm in front); the lowest voxel per column is
/// taken. Signed depth error along the true normal (positive: in front), median over 12 clean
/// scenes per state, and its bound: measured when this was written, closed 1.02 -> 0.73 mm,
/// half-open 1.18 -> -0.29 mm (0.29 mm behind), open 0.2 mm either way.
#[test]
fn the_centre_lies_at_the_contours_mean_depth_or_the_grooves_bottom() {
    for (state, max_mm) in [
        (SynthState::Closed, 0.85),
        (SynthState::HalfOpen, 0.6),
        (SynthState::Open, 0.6),
    ] {
        let cfg = Config {
            state: StatePolicy::Given(kernel_state(state)),
            ..Config::default()
        };
        let mut along = vec![];
        for s in scenes(state, Perturb::None, 12) {
            let e = run_depth(&s, &cfg).expect("an estimate");
            let (c, t, n) = (e.pose.centre_mm, f3(s.truth.centre_mm), f3(s.truth.normal));
            along.push((c[0] - t[0]) * n[0] + (c[1] - t[1]) * n[1] + (c[2] - t[2]) * n[2]);
        }
        along.sort_by(f32::total_cmp);
        let median = along[along.len() / 2];
        assert!(
            median.abs() <= max_mm,
            "{state:?}: median depth error {median:.2} mm > {max_mm} ({along:?})"
        );
    }
}

/// The lip ring is the frontmost large surface: when more points lie in front of RANSAC's best
/// plane than behind it, that plane was the cavity's (its wall or floor), and a smaller
/// surface in front that faces the camera more is the ring (`gate::ransac_plane`). Two
/// open mouths behind a spoon whose cavity took the ring (development sets seed 31337
/// `open_spoon_0003` and seed 2027 `open_spoon_0013`: 54 and 31 deg off before, 1.4 and 4.8 deg
/// when this was written).
#[test]
fn a_cavity_plane_with_the_lips_in_front_is_not_the_lip_ring() {
    let cfg = Config {
        state: StatePolicy::Given(MouthState::Open),
        ..Config::default()
    };
    for (seed, index) in [(31337, 3), (2027, 13)] {
        let s = scene(seed, SynthState::Open, Perturb::Spoon, index);
        let e = run_depth(&s, &cfg).unwrap_or_else(|err| panic!("{seed}/{index}: {err}"));
        let angle = deg(e.pose.normal, f3(s.truth.normal));
        assert!(angle <= 8.0, "{seed}/{index}: {angle:.1} deg off");
    }
}

/// A wide-open mouth whose tongue lies 7-10 mm behind its lips: a plane tilted through one
/// side of the lips and the tongue had more inliers than the lip ring, which then had points
/// in front of it (fresh-15, seed 8675309: the estimates' centres 4.5-10.4 mm off, two
/// open mouths taken for half-open, the half-open one for closed). Points in front of a
/// RANSAC hypothesis now count against it (`gate::FRONT_PENALTY`): centres 0.8-2.6 mm off,
/// states right, when this was written.
#[test]
fn a_tongue_close_behind_the_lips_does_not_take_the_ring_plane() {
    for (state, index) in [
        (SynthState::Open, 0),
        (SynthState::Open, 24),
        (SynthState::HalfOpen, 13),
    ] {
        assert_auto_state_and_centre(8675309, state, index, 3.5);
    }
}

/// Auto mode on clean scene `index` of the cell (`state`, no perturbation) of the set with
/// master seed `seed`: the state must be right and the centre within `max_mm` of the truth.
fn assert_auto_state_and_centre(seed: u64, state: SynthState, index: u64, max_mm: f32) {
    let s = scene(seed, state, Perturb::None, index);
    let e =
        run_depth(&s, &Config::default()).unwrap_or_else(|err| panic!("{state:?} {index}: {err}"));
    assert_eq!(
        e.state,
        kernel_state(state),
        "{state:?} {index}: {:?}",
        e.evidence
    );
    let off = centre_off_mm(e.pose.centre_mm, &s);
    assert!(off <= max_mm, "{state:?} {index}: centre {off:.1} mm off");
}

/// A spoon over most of an opening leaves a short arc of its inner contour, whose direct
/// fit can be a wide flat conic instead of failing: a 141 x 58 mm ellipse 63 mm from the
/// mouth (held-out, seed 9001, `open_spoon_0004` in auto mode, 22.8° off), or centres 56-72
/// mm off with a given state (seeds 141421 `half_open_spoon_0022`, 314159 `_0020`, and 2027
/// `half_open_poor_seg_0001`, whose estimate was not even flagged low). A conic with a
/// semi-axis beyond 35 mm outlines no mouth and is now no fit (`robust::trace_and_fit`):
/// the given state takes the partial estimate, auto mode a closed mouth. When this was
/// written: centres 1.0-7.6 mm off, every conic within 35 mm, each flagged low.
#[test]
fn a_short_arc_does_not_become_a_conic_wider_than_a_mouth() {
    use mouthpose::skin_ring::DEFAULT_RING;
    for (seed, state, perturb, index, given) in [
        (9001, SynthState::Open, Perturb::Spoon, 4, false),
        (141421, SynthState::HalfOpen, Perturb::Spoon, 22, true),
        (314159, SynthState::HalfOpen, Perturb::Spoon, 20, true),
        (2027, SynthState::HalfOpen, Perturb::PoorSeg, 1, true),
    ] {
        let s = scene(seed, state, perturb, index);
        let cfg = Config {
            state: if given {
                StatePolicy::Given(kernel_state(state))
            } else {
                StatePolicy::Auto
            },
            ..Config::default()
        };
        let e = run_fed(&s, &cfg, Some(DEFAULT_RING))
            .unwrap_or_else(|err| panic!("{seed} {state:?} {index}: {err}"));
        let what = format!("{seed} {state:?} {perturb:?} {index}");
        if let mouthpose_kernel::Model::Ellipse(c) | mouthpose_kernel::Model::Circle(c) = e.model {
            assert!(
                c.semi_major_mm <= 35.0,
                "{what}: a conic {:.0} x {:.0} mm",
                2.0 * c.semi_major_mm,
                2.0 * c.semi_minor_mm
            );
        }
        let off = centre_off_mm(e.pose.centre_mm, &s);
        assert!(off <= 12.0, "{what}: centre {off:.1} mm off");
        assert!(e.quality.is_low(), "{what}: not flagged low");
    }
}

/// A wide-open mouth whose tongue comes up close behind the lips: the lip surface sagged
/// onto it (6 mm behind the ring plane at the mouth), the contour was traced round the
/// tongue's top, 10 mm from the true centre, and the state taken for half-open or closed
/// (fresh-15, seed 8675309, `open_none_0004` and `0007`). The surface is now fitted again
/// without what lies behind the plane (`robust::SAG_TRIGGER_MM`): both states right, both
/// centres about 1 mm off (`mouthpose eval`) when this was written.
#[test]
fn a_lip_surface_sagging_onto_the_tongue_is_fitted_again() {
    for index in [4, 7] {
        assert_auto_state_and_centre(8675309, SynthState::Open, index, 2.5);
    }
}

/// A mask eroded into the lips leaves no outer border on the skin (development set seed
/// 2027, scene `closed_poor_seg_0004`): the closed mouth's facing then comes from the lip
/// surface, 26 deg off here, and the estimate must say so (it claimed quality 0.96).
#[test]
fn a_closed_mouth_without_an_outer_border_is_low_quality() {
    let s = scene(2027, SynthState::Closed, Perturb::PoorSeg, 4);
    assert_eq!(s.truth.perturbations, ["poor_seg:erode"]);
    let cfg = Config {
        state: StatePolicy::Given(MouthState::Closed),
        ..Config::default()
    };
    let e = run_depth(&s, &cfg).expect("an estimate");
    assert!(e.quality.is_low(), "{:?}", e.quality);
    assert!(
        e.quality.flags.has(QualityFlags::PARTIAL_CONTOUR),
        "{:?}",
        e.quality
    );
    assert_eq!(e.quality.arc_coverage, 0.0);
}

/// `mouthpose fit` feeds a depth frame as runs of masked pixels (`run::feed`): the estimate
/// must be the one whole rows give, bit for bit, in both modes and every state, with a spoon
/// too (its masked runs are broken by zero depths and mask holes).
#[test]
fn the_cli_run_feed_gives_the_row_feed_estimate() {
    for state in [SynthState::Closed, SynthState::HalfOpen, SynthState::Open] {
        for perturb in [Perturb::None, Perturb::Spoon] {
            let s = &scenes(state, perturb, 1)[0];
            let input = mouthpose::input::Input::Depth {
                depth: s.depth.clone(),
                mask: s.mask.clone(),
                intrinsics: s.intrinsics,
            };
            for mode in [Mode::Robust, Mode::Paper] {
                let cfg = Config {
                    mode,
                    ..Config::default()
                };
                let rows = run_depth(s, &cfg);
                let mut est =
                    Estimator::from_storage(vec![Voxel::EMPTY; 2 * s.cloud_mm.len() + 1024]);
                est.begin(&cfg).expect("begin");
                mouthpose::run::feed(&mut est, &input, None).expect("feed");
                assert_eq!(est.finish(), rows, "{state:?} {perturb:?} {mode:?}");
            }
        }
    }
}

#[test]
fn depth_rows_and_the_deprojected_cloud_give_the_same_estimate() {
    for state in [SynthState::Closed, SynthState::HalfOpen, SynthState::Open] {
        let s = &scenes(state, Perturb::None, 1)[0];
        let a = run_depth(s, &Config::default()).unwrap();
        let b = run_points(&s.cloud_mm, &Config::default()).unwrap();
        assert_eq!(a.state, b.state);
        assert!(
            deg(a.pose.normal, b.pose.normal) < 1e-3,
            "{:?} vs {:?}",
            a.pose.normal,
            b.pose.normal
        );
        assert_eq!(a.points.voxels, b.points.voxels);
    }
}

/// Rotation about the camera origin by small angles (radians): about y then x.
fn rotate(p: [f32; 3], ry: f32, rx: f32) -> [f32; 3] {
    let (s, c) = ry.sin_cos();
    let q = [c * p[0] + s * p[2], p[1], -s * p[0] + c * p[2]];
    let (s, c) = rx.sin_cos();
    [q[0], c * q[1] - s * q[2], s * q[1] + c * q[2]]
}

#[test]
fn a_rigidly_moved_cloud_gives_a_moved_posture() {
    // No down-sampling, so the voxel grid does not change with the motion.
    let cfg = Config {
        voxel_mm: 0.0,
        ..Config::default()
    };
    for state in [SynthState::Closed, SynthState::HalfOpen, SynthState::Open] {
        let s = &scenes(state, Perturb::None, 1)[0];
        let cfg = Config {
            state: StatePolicy::Given(kernel_state(state)),
            ..cfg
        };
        let a = run_points(&s.cloud_mm, &cfg).unwrap();
        let (ry, rx) = (0.06, -0.04);
        let moved: Vec<_> = s.cloud_mm.iter().map(|p| rotate(*p, ry, rx)).collect();
        let b = run_points(&moved, &cfg).unwrap();
        let expect_n = rotate(a.pose.normal, ry, rx);
        let expect_c = rotate(a.pose.centre_mm, ry, rx);
        assert!(
            deg(b.pose.normal, expect_n) < 0.5,
            "{state:?}: normal moved by {:.3} deg",
            deg(b.pose.normal, expect_n)
        );
        let dc = ((b.pose.centre_mm[0] - expect_c[0]).powi(2)
            + (b.pose.centre_mm[1] - expect_c[1]).powi(2)
            + (b.pose.centre_mm[2] - expect_c[2]).powi(2))
        .sqrt();
        assert!(dc < 0.5, "{state:?}: centre moved by {dc:.3} mm");
        // Translation along the line of sight (nearer by 20 mm) as well.
        let nearer: Vec<_> = s
            .cloud_mm
            .iter()
            .map(|p| [p[0], p[1], p[2] - 20.0])
            .collect();
        let c = run_points(&nearer, &cfg).unwrap();
        assert!(deg(c.pose.normal, a.pose.normal) < 0.5);
        assert!((c.pose.centre_mm[2] - (a.pose.centre_mm[2] - 20.0)).abs() < 0.5);
    }
}

#[test]
fn point_order_does_not_matter() {
    for state in [SynthState::Closed, SynthState::Open] {
        let s = &scenes(state, Perturb::None, 1)[0];
        let a = run_points(&s.cloud_mm, &Config::default()).unwrap();
        let mut shuffled = s.cloud_mm.clone();
        // A deterministic permutation: reverse, then interleave halves.
        shuffled.reverse();
        let (x, y) = shuffled.split_at(shuffled.len() / 2);
        let mixed: Vec<_> = x
            .iter()
            .zip(y)
            .flat_map(|(a, b)| [*a, *b])
            .chain(y.iter().skip(x.len()).copied())
            .collect();
        assert_eq!(mixed.len(), s.cloud_mm.len());
        let b = run_points(&mixed, &Config::default()).unwrap();
        assert_eq!(a.state, b.state);
        assert!(
            deg(a.pose.normal, b.pose.normal) < 0.01,
            "{:.4} deg",
            deg(a.pose.normal, b.pose.normal)
        );
    }
}

#[test]
fn paper_mode_runs_on_every_state() {
    for state in [SynthState::Closed, SynthState::HalfOpen, SynthState::Open] {
        let s = &scenes(state, Perturb::None, 1)[0];
        let cfg = Config {
            mode: Mode::Paper,
            state: StatePolicy::Given(kernel_state(state)),
            ..Config::default()
        };
        let e = run_depth(s, &cfg).unwrap();
        assert_eq!(e.mode, Mode::Paper);
        assert!(e.pose.normal.iter().all(|v| v.is_finite()));
        assert!(deg(e.pose.normal, f3(s.truth.normal)) < 60.0);
    }
}

#[test]
fn too_few_or_degenerate_points_are_typed_errors() {
    let cfg = Config::default();
    assert!(matches!(
        run_points(&[], &cfg),
        Err(Error::TooFewPoints { .. })
    ));
    let few: Vec<_> = (0..5).map(|i| [i as f32, 0.0, 300.0]).collect();
    assert!(matches!(
        run_points(&few, &cfg),
        Err(Error::TooFewPoints { .. }) | Err(Error::Degenerate(_))
    ));
    let line: Vec<_> = (0..500)
        .map(|i| [i as f32 * 0.1, i as f32 * 0.05, 300.0])
        .collect();
    let r = run_points(&line, &cfg);
    assert!(
        matches!(
            r,
            Err(Error::Degenerate(_)) | Err(Error::TooFewPoints { .. })
        ),
        "{r:?}"
    );
    let same = vec![[1.0, 2.0, 300.0]; 500];
    assert!(run_points(&same, &cfg).is_err());
    let nan = vec![[f32::NAN, 0.0, 300.0]; 100];
    assert!(matches!(
        run_points(&nan, &cfg),
        Err(Error::TooFewPoints { got: 0, .. })
    ));
    let _ = Degeneracy::NoSurface;
}

#[test]
fn capacity_overflow_is_an_error_with_the_dropped_count() {
    let s = &scenes(SynthState::Open, Perturb::None, 1)[0];
    let mut est = Estimator::from_storage(vec![Voxel::EMPTY; 256]);
    est.begin(&Config::default()).unwrap();
    for p in &s.cloud_mm {
        est.push_point(*p);
    }
    match est.finish() {
        Err(Error::CapacityExceeded {
            capacity: 256,
            dropped,
        }) => assert!(dropped > 0),
        other => panic!("expected CapacityExceeded, got {other:?}"),
    }
}

#[test]
fn non_finite_points_are_counted_not_fitted() {
    let s = &scenes(SynthState::HalfOpen, Perturb::None, 1)[0];
    let mut pts = s.cloud_mm.clone();
    pts.extend(std::iter::repeat_n([f32::NAN, f32::INFINITY, 0.0], 50));
    let e = run_points(&pts, &Config::default()).unwrap();
    assert_eq!(e.points.input as usize, pts.len());
    assert_eq!(e.points.valid as usize, s.cloud_mm.len());
}

fn f3(v: [f64; 3]) -> [f32; 3] {
    [v[0] as f32, v[1] as f32, v[2] as f32]
}

/// An estimator fed a synthetic scene as `mouthpose fit` feeds it (`run::feed`: masked runs,
/// then the skin ring `skin` around the mask), ready to finish.
fn fed(
    s: &synth::Scene,
    config: &Config,
    skin: Option<mouthpose::skin_ring::RingSpec>,
) -> Result<Estimator<Vec<Voxel>>, Error> {
    let input = mouthpose::input::Input::Depth {
        depth: s.depth.clone(),
        mask: s.mask.clone(),
        intrinsics: s.intrinsics,
    };
    let mut est = Estimator::from_storage(vec![Voxel::EMPTY; 2 * s.cloud_mm.len() + 1024]);
    est.begin(config)?;
    mouthpose::run::feed(&mut est, &input, skin)?;
    Ok(est)
}

/// Runs a synthetic scene as `mouthpose fit` does (see [`fed`]).
fn run_fed(
    s: &synth::Scene,
    config: &Config,
    skin: Option<mouthpose::skin_ring::RingSpec>,
) -> Result<Estimate, Error> {
    fed(s, config, skin)?.finish()
}

/// Where the lips face the wrong way (a spoon took their place, an eroded mask, a closed mouth
/// seen from above whose lower border hides behind its crest), the skin ring around the mask
/// overrules them: the posture faces as the skin does, flagged `skin_facing` and low quality
/// (`robust::skin_check`; scenes of the sixth session's validation set, seed 70707, and of
/// fresh-4b, seed 77777: 20-74 deg off without the ring, 2-8 deg with it when measured). The
/// centre and the model stay the lips' but where the estimate is made again
/// (`robust::skin_front`). Two were left out when points in front of a RANSAC hypothesis
/// came to count against it (`gate::FRONT_PENALTY`), as their lips no longer face the wrong
/// way: seed 70707 `half_open_poor_seg_0018` (the lips alone 6 deg off) and `open_spoon_0008`
/// (16 deg off alone; with the ring the estimate made again without the spoon is 4.2 deg off,
/// flagged `occluder` and `partial_contour`).
#[test]
fn the_skin_ring_overrules_lips_that_face_the_wrong_way() {
    use mouthpose::skin_ring::DEFAULT_RING;
    for (state, perturb, seed, index) in [
        (SynthState::Closed, Perturb::Spoon, 70707, 1),
        (SynthState::Closed, Perturb::Spoon, 70707, 3),
        (SynthState::HalfOpen, Perturb::Spoon, 70707, 12),
        (SynthState::Closed, Perturb::None, 77777, 16),
    ] {
        let s = scene(seed, state, perturb, index);
        let cfg = Config {
            state: StatePolicy::Given(kernel_state(state)),
            ..Config::default()
        };
        let name = format!("{seed} {state:?} {perturb:?} {index}");
        let lips = run_fed(&s, &cfg, None).unwrap_or_else(|e| panic!("{name}: {e}"));
        let with = run_fed(&s, &cfg, Some(DEFAULT_RING)).unwrap_or_else(|e| panic!("{name}: {e}"));
        let truth = f3(s.truth.normal);
        let (off, now) = (deg(lips.pose.normal, truth), deg(with.pose.normal, truth));
        assert!(
            off > 20.0,
            "{name}: the lips alone are only {off:.1} deg off"
        );
        assert!(
            now < 10.0,
            "{name}: {off:.1} deg -> {now:.1} deg with the ring"
        );
        assert!(
            with.quality.flags.has(QualityFlags::SKIN_FACING) && with.quality.is_low(),
            "{name}: {:?}",
            with.quality
        );
        assert!(!lips.quality.flags.has(QualityFlags::SKIN_FACING));
        // Only the facing changes: the centre, the state and the fitted model are the lips'.
        // Unless the lips' estimate lay far in front of the skin (a spoon in their place,
        // `robust::skin_front`: here 70707 closed 1, centre 23.4 -> 1.6 mm off): then the
        // estimate was made again without the spoon, and its centre is the nearer one.
        if with.pose.centre_mm == lips.pose.centre_mm {
            assert_eq!((with.state, with.model), (lips.state, lips.model), "{name}");
        } else {
            let (before, after) = (
                centre_off_mm(lips.pose.centre_mm, &s),
                centre_off_mm(with.pose.centre_mm, &s),
            );
            assert!(
                after < 0.5 * before,
                "{name}: centre {before} -> {after} mm off"
            );
            assert!(with.quality.flags.has(QualityFlags::OCCLUDER), "{name}");
        }
    }
}

/// Two skin rings against each other on `scenes(state, perturb, n)` (given state): the
/// number of scenes where both give a skin plane near the estimate's centre, and over those
/// the mean degrees off the truth of the skin plane (`[with a, with b]`) and of the estimate.
fn rings_compared(
    states: &[SynthState],
    perturb: Perturb,
    n: u64,
    rings: [mouthpose::skin_ring::RingSpec; 2],
) -> (usize, [f32; 2], [f32; 2]) {
    use mouthpose_kernel::geom::towards_camera;
    let (mut skin, mut estimate) = ([0.0f32; 2], [0.0f32; 2]);
    let mut both = 0;
    for &state in states {
        for (i, s) in scenes(state, perturb, n).iter().enumerate() {
            let cfg = Config {
                state: StatePolicy::Given(kernel_state(state)),
                ..Config::default()
            };
            let truth = f3(s.truth.normal);
            let mut planes = [None, None];
            let mut normals = [[0.0f32; 3]; 2];
            for (k, spec) in rings.into_iter().enumerate() {
                let mut est = fed(s, &cfg, Some(spec)).unwrap();
                let e = est
                    .finish()
                    .unwrap_or_else(|e| panic!("{state:?} {perturb:?} {i}: {e}"));
                normals[k] = e.pose.normal;
                planes[k] = est
                    .skin()
                    .plane_near(e.pose.centre_mm[2])
                    .map(|p| towards_camera(p.plane.normal, e.pose.centre_mm));
            }
            if let [Some(a), Some(b)] = planes {
                both += 1;
                skin[0] += deg(a, truth);
                skin[1] += deg(b, truth);
                estimate[0] += deg(normals[0], truth);
                estimate[1] += deg(normals[1], truth);
            }
        }
    }
    let mean = |x: [f32; 2]| x.map(|v| v / both.max(1) as f32);
    (both, mean(skin), mean(estimate))
}

/// A spoon held over the lips lies in the skin ring too, in front of the face: the host leaves
/// out the ring pixels more than 4 mm from the ring's own plane (`skin_ring::keep_near_plane`),
/// and the skin plane and the estimate behind a spoon get better for it. On the regression
/// scenes behind a spoon (seed 7, 12 per state), mean degrees off the truth over the scenes
/// with a skin plane, the ring as the CLI feeds it against the same ring untrimmed.
#[test]
fn the_skin_ring_leaves_out_a_spoon() {
    use mouthpose::skin_ring::{RingSpec, DEFAULT_RING};
    let untrimmed = RingSpec {
        plane_max_mm: 0.0,
        ..DEFAULT_RING
    };
    for state in [SynthState::Closed, SynthState::HalfOpen, SynthState::Open] {
        let (n, skin, estimate) =
            rings_compared(&[state], Perturb::Spoon, 12, [DEFAULT_RING, untrimmed]);
        eprintln!("{state:?}: {n} with a skin plane; skin {skin:?}, estimate {estimate:?}");
        assert!(n >= 10, "{state:?}: only {n} of 12 have a skin plane");
        // Measured when written (trimmed / untrimmed): skin plane 5.2 / 8.7 (closed), 3.8 /
        // 4.8 (half-open), 3.9 / 5.1 (open); estimate 3.6 / 7.2, 2.7 / 5.1, 1.6 / 3.6. With
        // the consensus start (twelfth session) the trimmed ring gives skin 5.2 / 4.2 / 4.0,
        // estimate 3.5 / 2.6 / 1.6.
        assert!(skin[0] < skin[1] - 0.3, "{state:?}: skin plane {skin:?}");
        assert!(
            estimate[0] < 0.7 * estimate[1],
            "{state:?}: estimate {estimate:?}"
        );
        let limit = match state {
            SynthState::Closed => 4.0,
            SynthState::HalfOpen => 3.0,
            SynthState::Open => 2.5,
        };
        assert!(estimate[0] < limit, "{state:?}: estimate {estimate:?}");
    }
}

/// The ring's plane starts from its consensus plane (`skin_ring::consensus_plane`), not
/// from a least-squares plane through every ring pixel: on the regression scenes behind a
/// spoon (seed 7, 20 per state) the skin plane is nearer the truth than with the
/// least-squares start, and the estimate is no worse there or on clean scenes.
#[test]
fn the_ring_plane_starts_from_its_consensus() {
    use mouthpose::skin_ring::{RingSpec, DEFAULT_RING};
    let least_squares = RingSpec {
        consensus_mm: 0.0,
        ..DEFAULT_RING
    };
    let all = [SynthState::Closed, SynthState::HalfOpen, SynthState::Open];
    for perturb in [Perturb::Spoon, Perturb::None] {
        let (n, skin, estimate) = rings_compared(&all, perturb, 20, [DEFAULT_RING, least_squares]);
        eprintln!("{perturb:?}: {n} with a skin plane; consensus / least squares: skin {skin:?}, estimate {estimate:?}");
        assert!(n >= 55, "{perturb:?}: only {n} of 60 have a skin plane");
        // Measured when written (consensus / least squares), behind a spoon: skin plane 4.11 /
        // 4.22, estimate 2.48 / 2.69; clean: skin plane 2.79 / 2.79, estimate 1.149 / 1.146.
        // Since the posture is turned by the ring's curved slope as well (fifteenth session),
        // which makes up for much of what the worse plane leaves, behind a spoon the estimate
        // is 2.24 / 2.26, and with the seventeenth session's gains 2.16 / 2.14: on these 60
        // scenes the start no longer shows in the estimate, so it is held to "no worse" like
        // the clean scenes. On the development sets (1,350 scenes) it still does: behind a
        // spoon 2.37 / 2.59 (closed), 1.66 / 1.86 (half-open), 1.27 / 1.27 (open).
        if perturb == Perturb::Spoon {
            assert!(skin[0] < skin[1], "{perturb:?}: skin plane {skin:?}");
        }
        assert!(
            estimate[0] < estimate[1] + 0.05,
            "{perturb:?}: {estimate:?}"
        );
    }
}

/// A spoon that hides most of the mouth took the lips' place: the estimate fitted the spoon,
/// centred 25-50 mm in front of the face, 38-65° off (the development and fresh sets' worst
/// spoon scenes, `mouthpose synth --seed 2027` and `--seed 661661`). With the skin ring the
/// kernel sees that the centre lies far in front of the skin (`robust::skin_front`) and makes
/// the estimate again without what lies in front: within 6° of the truth, flagged low
/// quality with an occluder. Without the ring the lips alone still fit the spoon.
#[test]
fn an_estimate_far_in_front_of_the_skin_is_made_again() {
    use mouthpose::skin_ring::DEFAULT_RING;
    let cases = [
        (2027, SynthState::Closed, 4),
        (2027, SynthState::HalfOpen, 18),
        (661661, SynthState::Closed, 6),
        (661661, SynthState::Closed, 14),
        // A spoon 51 mm in front of the mouth: the skin lies beyond the bins behind the
        // estimate's centre, but in the ring's densest ones (60° off with the former).
        (20261224, SynthState::HalfOpen, 29),
    ];
    for (seed, state, index) in cases {
        let s = scene(seed, state, Perturb::Spoon, index);
        let name = format!("seed {seed} {state:?} spoon {index}");
        let cfg = Config {
            state: StatePolicy::Given(kernel_state(state)),
            ..Config::default()
        };
        let truth = f3(s.truth.normal);
        let lips = run_fed(&s, &cfg, None).unwrap_or_else(|e| panic!("{name}: {e}"));
        let with = run_fed(&s, &cfg, Some(DEFAULT_RING)).unwrap_or_else(|e| panic!("{name}: {e}"));
        let (lips_deg, with_deg) = (deg(lips.pose.normal, truth), deg(with.pose.normal, truth));
        eprintln!("{name}: lips alone {lips_deg:.2}°, with the ring {with_deg:.2}°");
        // Measured when written: lips alone 38-115°; with the ring 1.3-5.3°.
        assert!(
            lips_deg > 30.0,
            "{name}: the lips alone {lips_deg}°: not a spoon in their place"
        );
        assert!(with_deg < 6.0, "{name}: {with_deg}°");
        assert!(
            with.quality.score < Quality::LOW,
            "{name}: {:?}",
            with.quality
        );
        assert!(
            with.quality.flags.has(QualityFlags::OCCLUDER),
            "{name}: {:?}",
            with.quality
        );
    }
}

/// A mask that leaks onto the background over more than half its pixels (fresh-12, seed
/// 20261224, closed with poor segmentation, scene 11: 50 % of the mask 0.75 m behind the face):
/// the ring is taken at the face's depth (`skin_ring::face_depth_mm`), sees the leak and stays
/// near the mouth. Measured when written: 8.3° off with the masked pixels' median depth (the
/// ring a quarter as wide, along the strip), 3.4° now.
#[test]
fn a_mask_mostly_on_the_background_still_gets_the_skin_near_the_mouth() {
    use mouthpose::skin_ring::{face_depth_mm, DEFAULT_RING, LEAK_BEHIND_MM};
    let s = scene(20261224, SynthState::Closed, Perturb::PoorSeg, 11);
    let mut masked: Vec<u16> = s
        .mask
        .data
        .iter()
        .zip(&s.depth.data)
        .filter(|(m, d)| **m != 0 && **d != 0)
        .map(|(_, d)| *d)
        .collect();
    let unit_mm = s.intrinsics.depth_unit_mm;
    let face_mm = face_depth_mm(&mut masked, unit_mm);
    let behind = masked
        .iter()
        .filter(|d| f32::from(**d) * unit_mm > face_mm + LEAK_BEHIND_MM)
        .count();
    assert!(
        2 * behind >= masked.len(),
        "{behind} of {} on the background: not the scene this test is about",
        masked.len()
    );
    let cfg = Config {
        state: StatePolicy::Given(MouthState::Closed),
        ..Config::default()
    };
    let est = run_fed(&s, &cfg, Some(DEFAULT_RING)).expect("an estimate");
    let err = deg(est.pose.normal, f3(s.truth.normal));
    assert!(err < 5.0, "{err}°");
}

/// The ring changes only the facing, and only as `robust::skin_check` says: on the regression
/// scenes (seed 7, every state, clean and behind a spoon), an estimate with the ring has the
/// lips' centre, state and model; its normal is the skin plane's turned up about the mouth's
/// corner axis by the state's tilt and its leans from the line of sight scaled by the state's
/// view gains (flagged `skin_facing`), or the lips' and that normal blended with the state's
/// weight, after it is carried from the ring's centroid to the centre unless the estimate is
/// flagged `occluder` or `background` (`robust::skin_check`'s priors: closed 3°, gains 1 /
/// 0.99, 0.3° per mm across and weight 0.9, half-open 2.5°, 0.98 / 0.97, 0.3° and 0.1° per mm and
/// 0.85, open 2°, 0.93 / 0.95, none and 0.8; behind an occluder closed 0.8, half-open 0.7,
/// open 0.5), or, without a skin plane near the centre or with a disagreeing ring that a spoon lies in, the
/// lips' own, bit for bit; in the paper mode the ring changes nothing at all.
#[test]
fn the_skin_ring_changes_only_the_facing() {
    use mouthpose::skin_ring::DEFAULT_RING;
    use mouthpose_kernel::geom::towards_camera;
    let (mut facing, mut blended) = (0, 0);
    for state in [SynthState::Closed, SynthState::HalfOpen, SynthState::Open] {
        for perturb in [Perturb::None, Perturb::Spoon] {
            for (i, s) in scenes(state, perturb, 6).iter().enumerate() {
                for mode in [Mode::Robust, Mode::Paper] {
                    let name = format!("{state:?} {perturb:?} {i} {mode:?}");
                    let cfg = Config {
                        mode,
                        state: StatePolicy::Given(kernel_state(state)),
                        ..Config::default()
                    };
                    let lips = run_fed(s, &cfg, None);
                    if mode == Mode::Paper {
                        assert_eq!(run_fed(s, &cfg, Some(DEFAULT_RING)), lips, "{name}");
                        continue;
                    }
                    let lips = lips.unwrap_or_else(|e| panic!("{name}: {e}"));
                    // The ring's plane as the check sees it, from the same feed.
                    let mut est = fed(s, &cfg, Some(DEFAULT_RING)).unwrap();
                    let with = est.finish().unwrap_or_else(|e| panic!("{name}: {e}"));
                    let c = lips.pose.centre_mm;
                    assert_eq!(with.pose.centre_mm, c, "{name}");
                    assert_eq!((with.state, with.model), (lips.state, lips.model), "{name}");
                    let Some(skin) = est.skin().plane_near(c[2]) else {
                        assert_eq!(with, lips, "{name}: no skin plane, yet changed");
                        continue;
                    };
                    let plane = towards_camera(skin.plane.normal, c);
                    let occluded = lips.quality.flags.has(QualityFlags::OCCLUDER);
                    // (tilt, weight, view gains across and up the mouth, turn per mm across
                    // and up the mouth in degrees).
                    let (tilt_deg, weight, gains, turn_deg_per_mm) = match (lips.state, occluded) {
                        (MouthState::Closed, false) => (3.0, 0.9, (1.0, 0.99), (0.3, 0.0)),
                        (MouthState::Closed, true) => (3.0, 0.8, (1.0, 0.99), (0.3, 0.0)),
                        (MouthState::HalfOpen, false) => (2.5, 0.85, (0.98, 0.97), (0.3, 0.1)),
                        (MouthState::HalfOpen, true) => (2.5, 0.7, (0.98, 0.97), (0.3, 0.1)),
                        (MouthState::Open, false) => (2.0, 0.8, (0.93, 0.95), (0.0, 0.0)),
                        (MouthState::Open, true) => (2.0, 0.5, (0.93, 0.95), (0.0, 0.0)),
                    };
                    let up = rotated_up(plane, lips.pose.x_axis, tilt_deg);
                    let n = lean_scaled(up, c, lips.pose.x_axis, gains);
                    let disagree = deg(lips.pose.normal, n) > 10.0;
                    let expected = if with.quality.flags.has(QualityFlags::SKIN_FACING) {
                        facing += 1;
                        assert!(disagree, "{name}: flagged, yet agrees");
                        n
                    } else if disagree {
                        // Lips with only a spoon against them and a ring the spoon is in.
                        assert_eq!(with, lips, "{name}: disagrees, yet changed");
                        continue;
                    } else {
                        blended += 1;
                        assert_eq!(with.quality, lips.quality, "{name}");
                        let doubtful = lips.quality.flags.has(QualityFlags::OCCLUDER)
                            || lips.quality.flags.has(QualityFlags::BACKGROUND);
                        let n = if doubtful {
                            n
                        } else {
                            let d = std::array::from_fn(|k| skin.plane.point_mm[k] - c[k]);
                            carried(n, d, lips.pose.normal, lips.pose.x_axis, turn_deg_per_mm)
                        };
                        let b: [f32; 3] = std::array::from_fn(|k| {
                            (1.0 - weight) * lips.pose.normal[k] + weight * n[k]
                        });
                        let len = b.iter().map(|x| x * x).sum::<f32>().sqrt();
                        b.map(|x| x / len)
                    };
                    // Last, the turn by the ring's curved slope, recomputed in f64 from the
                    // ring's points.
                    let input = mouthpose::input::Input::Depth {
                        depth: s.depth.clone(),
                        mask: s.mask.clone(),
                        intrinsics: s.intrinsics,
                    };
                    let ring = mouthpose::run::skin_points_of(&input, &cfg, Some(DEFAULT_RING));
                    let origin = est.skin().origin_mm().expect("a ring origin");
                    let expected =
                        curve_turned(expected, c, lips.pose.x_axis, &ring, origin, &lips);
                    // 0.02°: the kernel's slope comes from f32 moments.
                    assert!(
                        deg(with.pose.normal, expected) < 0.02,
                        "{name}: {:?} against {expected:?}",
                        with.pose.normal
                    );
                }
            }
        }
    }
    // Behind a spoon some lips face the wrong way; most estimates agree with the skin.
    assert!(
        facing < 18,
        "{facing} of 36 robust estimates took the skin's facing"
    );
    assert!(
        blended > 18,
        "only {blended} of 36 robust estimates were blended"
    );
}

/// `n` (the posture at `centre_mm`, corner axis `x_axis`) turned as the robust mode turns it
/// by the ring's curved slope (`kernel::skin_curve`, `robust::skin_check::curved`),
/// recomputed in f64: the height field `w = a + b u + c v + d u² + e u v + f v² + g v³` fitted
/// by least squares to every `POINT_STRIDE`-th ring point within 64 mm of `origin` on every
/// axis, in the frame
/// of `n` and `x_axis`; the normal `z - kx b x - ky (c - c0) y` with the state's gains and
/// offset; unchanged for a leak, too few points or a slope deviation beyond 0.35.
fn curve_turned(
    n: [f32; 3],
    centre_mm: [f32; 3],
    x_axis: [f32; 3],
    ring: &[[f32; 3]],
    origin: [f32; 3],
    lips: &Estimate,
) -> [f32; 3] {
    let flags = lips.quality.flags;
    let occluded = flags.has(QualityFlags::OCCLUDER);
    let (gain, c0) = match (lips.state, occluded) {
        (MouthState::Closed, false) => ([0.3, 0.25], 0.0671),
        (MouthState::Closed, true) => ([0.3, 0.35], 0.0671),
        (MouthState::HalfOpen, false) => ([0.5, 0.35], 0.0425),
        (MouthState::HalfOpen, true) => ([0.35, 0.35], 0.0425),
        (MouthState::Open, false) => ([0.5, 0.35], 0.0203),
        (MouthState::Open, true) => ([0.35, 0.35], 0.0203),
    };
    if flags.has(QualityFlags::BACKGROUND) || gain == [0.0, 0.0] {
        return n;
    }
    let dot = |a: [f64; 3], b: [f64; 3]| (0..3).map(|k| a[k] * b[k]).sum::<f64>();
    let unit = |v: [f64; 3]| v.map(|x| x / dot(v, v).sqrt());
    let z = unit(n.map(f64::from));
    let xh = x_axis.map(f64::from);
    let x = unit(std::array::from_fn(|k| xh[k] - dot(xh, z) * z[k]));
    let y = [
        z[1] * x[2] - z[2] * x[1],
        z[2] * x[0] - z[0] * x[2],
        z[0] * x[1] - z[1] * x[0],
    ];
    let mut a = [[0.0f64; 8]; 7];
    let mut count = 0;
    let within_reach = ring
        .iter()
        .filter(|p| (0..3).all(|k| (p[k] - origin[k]).abs() <= 64.0));
    let stride = mouthpose_kernel::skin_curve::POINT_STRIDE as usize;
    for p in within_reach.step_by(stride) {
        let d: [f64; 3] = std::array::from_fn(|k| f64::from(p[k]) - f64::from(centre_mm[k]));
        let (u, v, w) = (dot(d, x), dot(d, y), dot(d, z));
        let phi = [1.0, u, v, u * u, u * v, v * v, v * v * v];
        for i in 0..7 {
            for j in 0..7 {
                a[i][j] += phi[i] * phi[j];
            }
            a[i][7] += phi[i] * w;
        }
        count += 1;
    }
    if count < 30 {
        return n;
    }
    for col in 0..7 {
        let piv = (col..7)
            .max_by(|&p, &q| a[p][col].abs().total_cmp(&a[q][col].abs()))
            .unwrap_or(col);
        a.swap(col, piv);
        let pivot = a[col];
        for (r, row) in a.iter_mut().enumerate() {
            if r != col {
                let k = row[col] / pivot[col];
                for (x, y) in row.iter_mut().zip(pivot.iter()).skip(col) {
                    *x -= k * y;
                }
            }
        }
    }
    let (b, c) = (a[1][7] / a[1][1], a[2][7] / a[2][2] - c0);
    if b.abs() > 0.35 || c.abs() > 0.35 {
        return n;
    }
    let m: [f64; 3] = std::array::from_fn(|k| z[k] - gain[0] * b * x[k] - gain[1] * c * y[k]);
    unit(m).map(|v| v as f32)
}

/// `n` rotated by `deg` about the part of `axis` normal to it (Rodrigues), the way that moves
/// it up in the image (camera -y).
/// `n` with the tangents of its leans from the line of sight at `centre_mm` (along the
/// corner axis, and across it) multiplied by `gains`, in f64.
fn lean_scaled(n: [f32; 3], centre_mm: [f32; 3], axis: [f32; 3], gains: (f64, f64)) -> [f32; 3] {
    let unit = |v: [f64; 3]| {
        let len = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        v.map(|x| x / len)
    };
    let dot = |a: [f64; 3], b: [f64; 3]| (0..3).map(|k| a[k] * b[k]).sum::<f64>();
    let n = n.map(f64::from);
    let sight = unit(centre_mm.map(|x| -f64::from(x)));
    let axis = axis.map(f64::from);
    let across = unit(std::array::from_fn(|k| {
        axis[k] - dot(axis, sight) * sight[k]
    }));
    let up = [
        sight[1] * across[2] - sight[2] * across[1],
        sight[2] * across[0] - sight[0] * across[2],
        sight[0] * across[1] - sight[1] * across[0],
    ];
    let (tan_across, tan_up) = (dot(n, across) / dot(n, sight), dot(n, up) / dot(n, sight));
    let out: [f64; 3] = std::array::from_fn(|k| {
        sight[k] + gains.0 * tan_across * across[k] + gains.1 * tan_up * up[k]
    });
    unit(out).map(|x| x as f32)
}

/// `n` less the turn a face of curvature `turn_deg_per_mm` (along `x_axis`, and along
/// `normal × x_axis`) gives over the offset `d_mm` from the centre, in f64.
fn carried(
    n: [f32; 3],
    d_mm: [f32; 3],
    normal: [f32; 3],
    x_axis: [f32; 3],
    turn_deg_per_mm: (f64, f64),
) -> [f32; 3] {
    let [n, d, z, x] = [n, d_mm, normal, x_axis].map(|v| v.map(f64::from));
    let up = [
        z[1] * x[2] - z[2] * x[1],
        z[2] * x[0] - z[0] * x[2],
        z[0] * x[1] - z[1] * x[0],
    ];
    let dot = |a: [f64; 3], b: [f64; 3]| (0..3).map(|k| a[k] * b[k]).sum::<f64>();
    let (ta, tu) = (
        turn_deg_per_mm.0.to_radians() * dot(d, x),
        turn_deg_per_mm.1.to_radians() * dot(d, up),
    );
    let m: [f64; 3] = std::array::from_fn(|k| n[k] - ta * x[k] - tu * up[k]);
    let len = dot(m, m).sqrt();
    m.map(|v| (v / len) as f32)
}

fn rotated_up(n: [f32; 3], axis: [f32; 3], deg: f32) -> [f32; 3] {
    let along = axis.iter().zip(&n).map(|(a, b)| a * b).sum::<f32>();
    let a: [f32; 3] = std::array::from_fn(|k| axis[k] - along * n[k]);
    let len = a.iter().map(|x| x * x).sum::<f32>().sqrt();
    let a = a.map(|x| x / len);
    let turn = |t: f32| -> [f32; 3] {
        // n is normal to a: R n = n cos t + (a x n) sin t.
        let axn = [
            a[1] * n[2] - a[2] * n[1],
            a[2] * n[0] - a[0] * n[2],
            a[0] * n[1] - a[1] * n[0],
        ];
        std::array::from_fn(|k| n[k] * t.cos() + axn[k] * t.sin())
    };
    let (plus, minus) = (turn(deg.to_radians()), turn(-deg.to_radians()));
    if plus[1] < minus[1] {
        plus
    } else {
        minus
    }
}

/// A mask that leaks along the face drags an opening's outer lip border out along the leak
/// (its centre 10-26 mm from the inner contour's, its plane on the cheek or chin); such a
/// border is no border: the inner contour alone gives the facing, flagged `partial_contour`
/// (`robust::border_is_around_opening`). Scenes of the sixth session's sets (seeds 60606,
/// 70707) and of dev-4a (2027): 6.5-10 deg off with the leaked border when measured, 0.3-3.2
/// deg without it.
#[test]
fn an_outer_border_dragged_along_a_leaking_mask_is_not_used() {
    use mouthpose::skin_ring::DEFAULT_RING;
    for (state, seed, index) in [
        (SynthState::HalfOpen, 70707, 8),
        (SynthState::HalfOpen, 70707, 12),
        (SynthState::HalfOpen, 60606, 2),
        (SynthState::HalfOpen, 2027, 14),
        (SynthState::HalfOpen, 2027, 16),
        (SynthState::Open, 2027, 10),
    ] {
        let s = scene(seed, state, Perturb::PoorSeg, index);
        let name = format!("{seed} {state:?} {index}");
        assert_eq!(
            s.truth.perturbations,
            ["poor_seg:leak"],
            "{name}: not a leaking mask"
        );
        let cfg = Config {
            state: StatePolicy::Given(kernel_state(state)),
            ..Config::default()
        };
        let e = run_fed(&s, &cfg, Some(DEFAULT_RING)).unwrap_or_else(|e| panic!("{name}: {e}"));
        let off = deg(e.pose.normal, f3(s.truth.normal));
        assert!(off < 3.5, "{name}: {off:.1} deg off");
        assert!(
            e.quality.flags.has(QualityFlags::PARTIAL_CONTOUR)
                && !e.quality.flags.has(QualityFlags::INCONSISTENT),
            "{name}: {:?}",
            e.quality
        );
    }
}

/// A mask that leaks to the background keeps a skin ring, the part near the mouth: the
/// kernel's ring bins go round the face, not round the mean the background drags 100-500 mm
/// behind it (`skin::BACKGROUND_BEHIND_MM`), and the host leaves out the ring along the leak
/// (`skin_ring::leak_centre_px`). Leaking masks of dev-4a (seed 2027) whose estimates were
/// 4.5-44 deg off without a ring (12.3, 14.8, 27.3; 43.6, 14.8; 4.5): measured 1.9-4.6 deg,
/// their skin planes 1.9-4.6 deg off the truth.
#[test]
fn a_leaking_mask_keeps_the_skin_ring_near_the_mouth() {
    use mouthpose::skin_ring::DEFAULT_RING;
    for (state, index) in [
        (SynthState::Closed, 6),
        (SynthState::Closed, 12),
        (SynthState::Closed, 13),
        (SynthState::HalfOpen, 1),
        (SynthState::HalfOpen, 9),
        (SynthState::Open, 6),
    ] {
        let s = scene(2027, state, Perturb::PoorSeg, index);
        let name = format!("2027 {state:?} {index}");
        assert_eq!(s.truth.perturbations, ["poor_seg:leak"], "{name}");
        let cfg = Config {
            state: StatePolicy::Given(kernel_state(state)),
            ..Config::default()
        };
        let mut est = fed(&s, &cfg, Some(DEFAULT_RING)).unwrap();
        let e = est.finish().unwrap_or_else(|e| panic!("{name}: {e}"));
        let truth = f3(s.truth.normal);
        let skin = est
            .skin()
            .plane_near(e.pose.centre_mm[2])
            .unwrap_or_else(|| panic!("{name}: no skin plane"));
        let skin_off = deg(skin.plane.normal, truth).min(180.0 - deg(skin.plane.normal, truth));
        assert!(skin_off < 6.0, "{name}: skin plane {skin_off:.1} deg off");
        let off = deg(e.pose.normal, truth);
        assert!(off < 6.0, "{name}: {off:.1} deg off");
    }
}

/// The inner contour follows the edge of both lips. The lower lip is the fuller one: its
/// crest stands higher above its inner edge, and with the upper lip's crest drop its traced
/// points stopped on its rising flank, 0.5-0.7 mm in front of the edge while the upper lip's
/// lay on it, which tilted the opening's plane up by 1-2° (`robust::contour`,
/// `LOWER_CREST_DROP_MM`). In the head frame of the truth, per clean scene (seed 7), the
/// lower lip's traced points lie this much deeper than the upper lip's relative to the true
/// contour; the median over 30 scenes must be within 0.25 mm of zero (measured: -0.17 mm
/// for both states; -0.54 mm half-open with the upper lip's drop on both lips). The spread
/// between scenes is the view: a lip seen from above or below hides its edge behind its crest.
#[test]
fn the_inner_contour_follows_the_edge_of_both_lips() {
    use mouthpose::skin_ring::DEFAULT_RING;
    for state in [SynthState::HalfOpen, SynthState::Open] {
        let mut differences = Vec::new();
        for (i, s) in scenes(state, Perturb::None, 30).iter().enumerate() {
            let cfg = Config {
                state: StatePolicy::Given(kernel_state(state)),
                ..Config::default()
            };
            let mut est = fed(s, &cfg, Some(DEFAULT_RING)).unwrap();
            let mut traced = Vec::new();
            let mut sink = |p: [f32; 3]| traced.push(p.map(f64::from));
            est.finish_traced(Some(&mut sink))
                .unwrap_or_else(|e| panic!("{state:?} {i}: {e}"));
            let t = &s.truth;
            let ypr_deg = t.head_ypr_deg.expect("synthetic truth has the head pose");
            let r = mouthpose::synth::render::head_rotation(ypr_deg.map(f64::to_radians));
            // Head frame: R^T (p - centre); the truth's normal is (0, 0, -1), y points down.
            let head = |p: [f64; 3]| {
                let d = [0, 1, 2].map(|k| p[k] - t.centre_mm[k]);
                [0, 1, 2].map(|j| (0..3).map(|k| r[k][j] * d[k]).sum::<f64>())
            };
            let truth: Vec<[f64; 3]> = t.contour_mm.iter().map(|p| head(*p)).collect();
            // Sums of the depth offsets (mm, + = behind the true contour) and counts per lip.
            let (mut upper, mut lower) = ((0.0f64, 0u32), (0.0f64, 0u32));
            for p in traced.iter().map(|p| head(*p)) {
                // The true contour point in the same direction from the centre.
                let angle = p[1].atan2(p[0]);
                let gap = |q: &[f64; 3]| {
                    let d = (q[1].atan2(q[0]) - angle).rem_euclid(std::f64::consts::TAU);
                    d.min(std::f64::consts::TAU - d)
                };
                let q = truth
                    .iter()
                    .min_by(|a, b| gap(a).total_cmp(&gap(b)))
                    .unwrap();
                let side = if q[1] > 0.0 { &mut lower } else { &mut upper };
                side.0 += p[2] - q[2];
                side.1 += 1;
            }
            assert!(
                upper.1 >= 10 && lower.1 >= 10,
                "{state:?} {i}: {upper:?} {lower:?}"
            );
            differences.push(lower.0 / lower.1 as f64 - upper.0 / upper.1 as f64);
        }
        differences.sort_by(f64::total_cmp);
        let median = differences[differences.len() / 2];
        eprintln!("{state:?}: lower lip minus upper lip, median {median:+.2} mm");
        assert!(
            median.abs() < 0.25,
            "{state:?}: the lower lip's contour lies {median:+.2} mm from the upper's (median)"
        );
    }
}

/// A circle has no axis, so an open mouth's corner axis (the pose's x axis, about which the
/// skin normal is turned up) comes from the inner contour's bowl: its corners lie behind its
/// top and bottom (`robust::Bowl::corner_axis`). Before, it was the camera's x axis projected
/// into the lips' plane for any ring that is not clearly elongated, so it ignored the head's
/// roll (regression scenes, seed 7, open and clean, roll up to 35°: 16.6° off on average
/// before, 5.3° now).
#[test]
fn an_open_mouths_corner_axis_follows_the_head_roll() {
    let mut errs_deg = Vec::new();
    for (i, s) in scenes(SynthState::Open, Perturb::None, 12)
        .iter()
        .enumerate()
    {
        let cfg = Config {
            state: StatePolicy::Given(MouthState::Open),
            ..Config::default()
        };
        let est = run_depth(s, &cfg).unwrap_or_else(|e| panic!("scene {i}: {e}"));
        let [yaw, pitch, roll] = s
            .truth
            .head_ypr_deg
            .expect("synthetic truth")
            .map(f64::to_radians);
        // R = Ry(yaw) Rx(pitch) Rz(roll) applied to (1, 0, 0).
        let (cr, sr) = (roll.cos(), roll.sin());
        let x = [cr, sr * pitch.cos(), sr * pitch.sin()];
        let corner = [
            x[0] * yaw.cos() + x[2] * yaw.sin(),
            x[1],
            -x[0] * yaw.sin() + x[2] * yaw.cos(),
        ];
        // An axis, not a direction: the angle between the lines.
        let c = deg(est.pose.x_axis, f3(corner));
        errs_deg.push(c.min(180.0 - c));
    }
    let mean = errs_deg.iter().sum::<f32>() / errs_deg.len() as f32;
    assert!(
        mean < 7.0,
        "corner axis {mean:.1}° off on average: {errs_deg:?}"
    );
}

/// Regression guards for the whole robust mode as `mouthpose fit` runs it (the skin ring
/// included), on the clean regression scenes (seed 7, 12 per state): the mean angle error may
/// not exceed (closed, half-open, open) degrees. Measured: at the end of the thirteenth session
/// 1.05 / 0.95 / 0.98; with the fourteenth session's corner axis, view gains and the skin
/// normal carried to the centre 0.87 / 0.79 / 0.67; with the fifteenth session's turn by the
/// ring's curved slope (`kernel::skin_curve`) 0.87 / 0.77 / 0.49; with the sixteenth
/// session's (the front penalty, the sag refit, the curve's gain 0.25 -> 0.35) 0.87 / 0.82 /
/// 0.44 (half-open worse on these 12, better on 3,510 scenes of 18 sets: docs/DEVELOPING.md);
/// with the seventeenth session's curve gains (closed mouths turned in the clear too) 0.89 /
/// 0.83 / 0.43 (closed worse on these 12; on the 554 clean closed mouths of 19 sets 1.04 -> 0.97).
const CLEAN_GUARDS_WITH_RING_DEG: [(SynthState, f32); 3] = [
    (SynthState::Closed, 1.0),
    (SynthState::HalfOpen, 0.85),
    (SynthState::Open, 0.5),
];

/// Checks each state's mean angle error of the robust mode with its skin ring, on the 12
/// regression scenes of `perturb` (seed 7), against `guards`.
fn guard_with_ring(perturb: Perturb, guards: [(SynthState, f32); 3]) {
    use mouthpose::skin_ring::DEFAULT_RING;
    for (state, max_mean_deg) in guards {
        let cfg = Config {
            state: StatePolicy::Given(kernel_state(state)),
            ..Config::default()
        };
        let angles: Vec<f32> = scenes(state, perturb, 12)
            .iter()
            .enumerate()
            .map(|(i, s)| match run_fed(s, &cfg, Some(DEFAULT_RING)) {
                Ok(e) => deg(e.pose.normal, f3(s.truth.normal)),
                Err(err) => panic!("{state:?} {perturb:?} {i}: {err}"),
            })
            .collect();
        let mean = angles.iter().sum::<f32>() / angles.len() as f32;
        assert!(
            mean <= max_mean_deg,
            "{state:?} {perturb:?}: mean {mean:.2}° > {max_mean_deg}° ({angles:?})"
        );
    }
}

#[test]
fn the_robust_mode_with_its_skin_ring_keeps_its_accuracy_on_clean_scenes() {
    guard_with_ring(Perturb::None, CLEAN_GUARDS_WITH_RING_DEG);
}

/// The same guard behind a spoon (seed 7, 12 scenes per state). Measured: before the turn by
/// the ring's curved slope (fourteenth session) 3.53 / 2.33 / 1.67, with it 3.38 / 2.04 /
/// 1.37 (`docs/DEVELOPING.md`, fifteenth session); sixteenth session 3.38 / 2.09 / 1.35;
/// seventeenth session (the closed mouths' gains behind an occluder 0 / 0.25 -> 0.3 / 0.35)
/// 3.01 / 2.09 / 1.35.
const SPOON_GUARDS_WITH_RING_DEG: [(SynthState, f32); 3] = [
    (SynthState::Closed, 3.2),
    (SynthState::HalfOpen, 2.2),
    (SynthState::Open, 1.5),
];

#[test]
fn the_rings_curved_slope_turns_the_posture_behind_a_spoon_too() {
    guard_with_ring(Perturb::Spoon, SPOON_GUARDS_WITH_RING_DEG);
}
