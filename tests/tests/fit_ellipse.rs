//! The kernel's ellipse fits (direct, the paper's conic, geometric refinement) and its
//! foot-point distance against the `f64` references: random shapes, poses, partial arcs
//! (>= 180 degrees) and noise, with invariants and typed errors.

// Per-axis loops over several parallel arrays read better indexed than zipped.
#![allow(clippy::needless_range_loop)]

use std::f64::consts::{PI, TAU};

use mouthpose_kernel::fit::ellipse::{fit_conic_paper, fit_direct, refine_geometric, Ellipse2};
use mouthpose_kernel::{Degeneracy, Error};
use mouthpose_tests::ellipse::{self as refe, axis_angle_difference, Ellipse};
use mouthpose_tests::gen::{
    all_to_f32, all_to_f64, arc_samples, degenerate_2d, ellipse, ellipse_point_normal,
};
use mouthpose_tests::tolerance::{
    self, ALGEBRAIC_EXACT_REL, CONIC_ROUND_TRIP_MM, CONIC_ROUND_TRIP_RAD, ELLIPSE_FOOT_REL,
    ELLIPSE_WELL_POSED_NOISE_REL, FIT2D_PARAM_FLOOR, FIT2D_RESIDUAL_MM, FIT2D_RMS_REL,
    FIT2D_STEP_GAIN_REL, FIT2D_VALLEY_GAIN_REL, FIT2D_VALLEY_RATIO,
};
use proptest::prelude::*;

/// Iteration cap passed to the kernel's refinement.
const MAX_ITER: u32 = 100;

#[derive(Debug, Clone)]
struct Arc {
    truth: Ellipse,
    sigma: f64,
    points: Vec<[f32; 2]>,
}

/// An ellipse (centre +-60 mm, semi-major 8-30 mm, minor/major 0.3-0.9, any angle) sampled
/// over a parameter arc of 180-360 degrees with normal noise 0-0.5 mm (capped at
/// `max_noise_over_b` times the semi-minor axis), 12-300 points, then moved by up to +-100 mm
/// (so coordinates reach ~190 mm, as camera-frame x, y do).
fn arc_with_noise(max_noise_over_b: f64) -> impl Strategy<Value = Arc> {
    (
        ellipse(0.3..0.9),
        (-PI..PI, PI..=TAU),
        prop_oneof![Just(0.0), 0.0..1.0f64],
        prop::collection::vec((0.0..1.0f64, 0.0..1.0f64, 0.0..1.0f64), 12..=300),
        (-100.0..100.0f64, -100.0..100.0f64),
    )
        .prop_map(move |(e, (t0, span), u, unit, shift)| {
            let truth = e.transformed(0.0, [shift.0, shift.1]);
            let sigma = u * 0.5f64.min(max_noise_over_b * truth.semi_minor_mm);
            let pts = arc_samples(|t| ellipse_point_normal(&truth, t), t0, span, sigma, &unit);
            Arc {
                truth,
                sigma,
                points: all_to_f32(&pts),
            }
        })
}

/// The whole domain (noise up to 0.5 mm whatever the shape).
fn arc() -> impl Strategy<Value = Arc> {
    arc_with_noise(f64::INFINITY)
}

/// The well-posed part: noise at most [`ELLIPSE_WELL_POSED_NOISE_REL`] of the semi-minor axis.
fn well_posed_arc() -> impl Strategy<Value = Arc> {
    arc_with_noise(ELLIPSE_WELL_POSED_NOISE_REL)
}

fn to_ref(e: Ellipse2) -> Ellipse {
    Ellipse {
        centre_mm: e.centre_mm.map(f64::from),
        semi_major_mm: f64::from(e.semi_major_mm),
        semi_minor_mm: f64::from(e.semi_minor_mm),
        angle_rad: f64::from(e.angle_rad),
    }
}

/// Parameter differences `(xc, yc, a, b, angle mod pi)`.
fn differences(a: &Ellipse, b: &Ellipse) -> [f64; 5] {
    [
        (a.centre_mm[0] - b.centre_mm[0]).abs(),
        (a.centre_mm[1] - b.centre_mm[1]).abs(),
        (a.semi_major_mm - b.semi_major_mm).abs(),
        (a.semi_minor_mm - b.semi_minor_mm).abs(),
        axis_angle_difference(a.angle_rad, b.angle_rad),
    ]
}

/// Whether the kernel's ellipse `e` lies in a valley of the cost that runs away from it: an
/// `f64` Levenberg-Marquardt started at `e` finds no minimum, or one with more than
/// [`FIT2D_VALLEY_RATIO`] times its semi-major axis (a short flat arc that does not fix the
/// ellipse's size).
fn in_a_valley(pts: &[[f64; 2]], e: &Ellipse) -> bool {
    match refe::refine_from(pts, e) {
        Ok(m) => m.semi_major_mm > FIT2D_VALLEY_RATIO * e.semi_major_mm,
        Err(_) => true,
    }
}

/// The relative cost gain a step may still find from the kernel's ellipse `e`:
/// [`FIT2D_STEP_GAIN_REL`], or [`FIT2D_VALLEY_GAIN_REL`] in a valley ([`in_a_valley`]).
fn step_gain_tolerance(pts: &[[f64; 2]], e: &Ellipse) -> f64 {
    if in_a_valley(pts, e) {
        FIT2D_VALLEY_GAIN_REL
    } else {
        FIT2D_STEP_GAIN_REL
    }
}

fn kernel_fit(pts: &[[f32; 2]]) -> Result<(Ellipse2, f32), Error> {
    let start = fit_direct(pts.iter().copied())?;
    refine_geometric(pts.iter().copied(), start, MAX_ITER)
}

/// The residual slack for an ellipse of semi-major `a`: f32 evaluation or the kernel's
/// documented foot-point accuracy, whichever is larger.
fn residual_slack(a: f64) -> f64 {
    FIT2D_RESIDUAL_MM.max(ELLIPSE_FOOT_REL * a)
}

fn reference_with_tolerances(pts: &[[f64; 2]]) -> (Ellipse, f64, f64, Vec<f64>) {
    let r = refe::fit_geometric(pts).unwrap();
    let cost = refe::geometric_cost(pts, &r);
    let slack = tolerance::fit2d_cost_slack(pts.len(), cost, residual_slack(r.semi_major_mm));
    let tol = tolerance::fit2d_param_tolerances(&refe::normal_matrix(pts, &r), slack);
    (r, cost, slack, tol)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: mouthpose_tests::gen::cases(64), ..ProptestConfig::default() })]

    /// In the well-posed domain, direct fit + refinement reaches the reference's (global)
    /// geometric optimum: cost within the slack, parameters within the tolerances the slack
    /// implies, RMS self-consistent.
    #[test]
    fn refined_ellipse_matches_reference(a in well_posed_arc()) {
        let pts = all_to_f64(&a.points);
        let (r, cost, slack, tol) = reference_with_tolerances(&pts);
        let (k, rms) = kernel_fit(&a.points).unwrap();
        let ke = to_ref(k);
        prop_assert!(ke.semi_major_mm >= ke.semi_minor_mm && ke.semi_minor_mm > 0.0, "not normalised: {:?}", k);
        prop_assert!(k.angle_rad > -std::f32::consts::FRAC_PI_2 && k.angle_rad <= std::f32::consts::FRAC_PI_2, "angle {}", k.angle_rad);
        let k_cost = refe::geometric_cost(&pts, &ke);
        prop_assert!(k_cost <= cost + slack, "cost {:e} > optimum {:e} + {:e}; kernel {:?} ref {:?}", k_cost, cost, slack, ke, r);
        let d = differences(&ke, &r);
        for i in 0..5 {
            prop_assert!(d[i] <= tol[i], "param {}: |d| = {:e} > {:e}; kernel {:?} ref {:?}", i, d[i], tol[i], ke, r);
        }
        let rms_ref = (k_cost / pts.len() as f64).sqrt();
        let rms_tol = residual_slack(r.semi_major_mm) + FIT2D_RMS_REL * rms_ref;
        prop_assert!((f64::from(rms) - rms_ref).abs() <= rms_tol, "rms {} vs {}", rms, rms_ref);
    }

    /// Everywhere (noise up to 0.5 mm on any shape), the refined ellipse is stationary: no
    /// damped `f64` Gauss-Newton step from it lowers the true geometric cost by more than
    /// [`FIT2D_STEP_GAIN_REL`] (the kernel stops when its own trusted steps gain under 1e-4).
    /// This found a near circle (13.2 x 11.9 mm, a 100° arc) left 3.7 % above its optimum by a
    /// first step that moved the weakly held angle far for little gain. Not "a
    /// local minimum within the slack": on a short flat arc the cost falls along a valley
    /// towards an ever larger ellipse (a parabola in the limit, no minimum at a finite one; the
    /// sixth session found such an arc where an `f64` LM from the kernel's ellipse ran to
    /// semi-axes of 60 km), or to a minimum several times larger than the arc, and the kernel
    /// stops on the valley's floor 0.1-2 % above its end. There ([`in_a_valley`]) a step may
    /// keep [`FIT2D_VALLEY_GAIN_REL`] (the f32 normal equations lose the valley's direction
    /// first). Well-posed arcs are held to the global
    /// optimum by `refined_ellipse_matches_reference`.
    #[test]
    fn refined_ellipse_is_stationary(a in arc()) {
        let pts = all_to_f64(&a.points);
        let (k, _) = kernel_fit(&a.points).unwrap();
        let ke = to_ref(k);
        let k_cost = refe::geometric_cost(&pts, &ke);
        // An exact fit's residuals are f32 rounding: relative gains of them mean nothing.
        let floor = pts.len() as f64 * residual_slack(ke.semi_major_mm).powi(2);
        let gain = refe::best_step_gain(&pts, &ke);
        let rel = step_gain_tolerance(&pts, &ke);
        prop_assert!(gain * k_cost <= rel * k_cost + floor, "a step from the kernel's ellipse gains {:e} of the cost {:e} (allowed {:e}); kernel {:?}", gain, k_cost, rel, ke);
    }

    /// The paper's conic fit, when it returns an ellipse, refines to the same optimum.
    #[test]
    fn refinement_from_the_paper_conic_agrees(a in well_posed_arc()) {
        let pts = all_to_f64(&a.points);
        match fit_conic_paper(a.points.iter().copied()) {
            Err(Error::Degenerate(Degeneracy::NotAnEllipse)) => {}
            Err(e) => prop_assert!(false, "unexpected error {:?}", e),
            Ok(start) => {
                let (r, cost, slack, _) = reference_with_tolerances(&pts);
                let (k, _) = refine_geometric(a.points.iter().copied(), start, MAX_ITER).unwrap();
                let k_cost = refe::geometric_cost(&pts, &to_ref(k));
                prop_assert!(k_cost <= cost + slack, "cost {:e} > {:e} + {:e}: {:?} vs {:?}", k_cost, cost, slack, k, r);
            }
        }
    }

    /// On noise-free arcs the direct fit and the paper's conic are exact (to f32).
    #[test]
    fn algebraic_fits_are_exact_on_exact_points(a in arc().prop_filter("noise-free", |a| a.sigma == 0.0)) {
        let pts = all_to_f64(&a.points);
        let n = pts.len() as f64;
        for (name, fit) in [("direct", fit_direct(a.points.iter().copied())), ("paper", fit_conic_paper(a.points.iter().copied()))] {
            let e = to_ref(fit.unwrap());
            let rms = (refe::geometric_cost(&pts, &e) / n).sqrt();
            prop_assert!(rms <= ALGEBRAIC_EXACT_REL * a.truth.semi_major_mm + FIT2D_RESIDUAL_MM, "{}: rms {:e}; {:?} vs {:?}", name, rms, e, a.truth);
        }
    }

    /// The kernel's foot-point distance equals the exact one within its documented accuracy
    /// (points up to twice the semi-major axis from the centre, aspect up to 5:1).
    #[test]
    fn signed_distance_matches_exact_foot_points(
        e in ellipse(0.2..1.0),
        q in (0.0..2.0f64, -PI..PI),
    ) {
        let e32 = Ellipse2 {
            centre_mm: e.centre_mm.map(|v| v as f32),
            semi_major_mm: e.semi_major_mm as f32,
            semi_minor_mm: e.semi_minor_mm as f32,
            angle_rad: e.angle_rad as f32,
        };
        let er = to_ref(e32);
        let p = [er.centre_mm[0] + q.0 * er.semi_major_mm * q.1.cos(), er.centre_mm[1] + q.0 * er.semi_major_mm * q.1.sin()];
        let p32 = [p[0] as f32, p[1] as f32];
        let (_, d) = refe::foot_point(&er, p32.map(f64::from));
        let k = f64::from(e32.signed_distance_mm(p32));
        let tol = ELLIPSE_FOOT_REL * er.semi_major_mm + FIT2D_PARAM_FLOOR;
        prop_assert!((k - d).abs() <= tol, "distance {} vs exact {} (|d| = {:e} > {:e})", k, d, (k - d).abs(), tol);
        prop_assert!((f64::from(e32.distance_mm(p32)) - d.abs()).abs() <= tol);
    }

    /// Translating or rotating the points moves the ellipse with them; permuting them does
    /// not matter.
    #[test]
    fn translation_rotation_and_permutation(
        a in well_posed_arc(),
        t in (-50.0..50.0f64, -50.0..50.0f64),
        alpha in -PI..PI,
        seed in any::<u64>(),
    ) {
        let pts = all_to_f64(&a.points);
        let (s, c) = alpha.sin_cos();
        let moved32 = all_to_f32(&pts.iter().map(|p| [c * p[0] - s * p[1] + t.0, s * p[0] + c * p[1] + t.1]).collect::<Vec<_>>());
        let moved = all_to_f64(&moved32);
        let mut perm = a.points.clone();
        let mut st = seed | 1;
        for i in (1..perm.len()).rev() {
            st = st.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            perm.swap(i, (st >> 33) as usize % (i + 1));
        }
        let (r1, _, _, tol1) = reference_with_tolerances(&pts);
        let (r2, _, _, tol2) = reference_with_tolerances(&moved);
        let k1 = to_ref(kernel_fit(&a.points).unwrap().0);
        let k2 = to_ref(kernel_fit(&moved32).unwrap().0);
        let kp = to_ref(kernel_fit(&perm).unwrap().0);
        let m1 = k1.transformed(alpha, [t.0, t.1]);
        let rm1 = r1.transformed(alpha, [t.0, t.1]);
        let d = differences(&m1, &k2);
        let dr = differences(&rm1, &r2);
        let tc1 = tol1[0].max(tol1[1]) * std::f64::consts::SQRT_2;
        for i in 0..5 {
            let t1 = if i < 2 { tc1 } else { tol1[i] };
            prop_assert!(d[i] <= t1 + tol2[i] + dr[i], "moved param {}: {:e}; {:?} vs {:?}", i, d[i], m1, k2);
        }
        let dp = differences(&k1, &kp);
        for i in 0..5 {
            prop_assert!(dp[i] <= 2.0 * tol1[i], "permuted param {}: {:e}", i, dp[i]);
        }
    }

    /// Too few, coincident, collinear and non-finite inputs are typed errors for every fit.
    #[test]
    fn degenerate_inputs_are_typed_errors(
        at in (-150.0..150.0f64, -150.0..150.0f64),
        dir in -PI..PI,
        n in 5usize..100,
    ) {
        let start = Ellipse2 { centre_mm: [at.0 as f32, at.1 as f32], semi_major_mm: 12.0, semi_minor_mm: 6.0, angle_rad: 0.3 };
        for k in 0..5usize {
            let few: Vec<[f32; 2]> = (0..k).map(|i| start.point_at(i as f32)).collect();
            for (name, got) in [
                ("direct", fit_direct(few.iter().copied()).map(|_| ())),
                ("paper", fit_conic_paper(few.iter().copied()).map(|_| ())),
                ("refine", refine_geometric(few.iter().copied(), start, MAX_ITER).map(|_| ())),
            ] {
                prop_assert!(matches!(got, Err(Error::TooFewPoints { .. })), "{} with {} points: {:?}", name, k, got);
            }
        }
        for (kind, pts) in degenerate_2d(n, [at.0, at.1], dir) {
            let pts = all_to_f32(&pts);
            let want = if kind == "coincident" { Degeneracy::Coincident } else { Degeneracy::Collinear };
            prop_assert_eq!(fit_direct(pts.iter().copied()).unwrap_err(), Error::Degenerate(want), "direct {}", kind);
            prop_assert_eq!(fit_conic_paper(pts.iter().copied()).unwrap_err(), Error::Degenerate(want), "paper {}", kind);
            prop_assert_eq!(refine_geometric(pts.iter().copied(), start, MAX_ITER).unwrap_err(), Error::Degenerate(want), "refine {}", kind);
        }
        let mut bad: Vec<[f32; 2]> = (0..n).map(|i| start.point_at(i as f32)).collect();
        bad[n / 2][0] = f32::INFINITY;
        prop_assert_eq!(fit_direct(bad.iter().copied()).unwrap_err(), Error::NonFiniteInput);
        prop_assert_eq!(fit_conic_paper(bad.iter().copied()).unwrap_err(), Error::NonFiniteInput);
        prop_assert_eq!(refine_geometric(bad.iter().copied(), start, MAX_ITER).unwrap_err(), Error::NonFiniteInput);
    }
}

/// Conic round trip: `from_conic(to_conic(e)) == e` for a fixed set of shapes, and a
/// hyperbola is refused.
#[test]
fn conic_round_trip() {
    for (x, y, a, b, t) in [
        (0.0, 0.0, 10.0, 5.0, 0.0),
        (30.0, -20.0, 25.0, 9.0, 1.2),
        (-5.0, 7.0, 8.0, 7.5, -0.7),
    ] {
        let e = Ellipse2 {
            centre_mm: [x, y],
            semi_major_mm: a,
            semi_minor_mm: b,
            angle_rad: t,
        };
        let back = Ellipse2::from_conic(e.to_conic()).unwrap();
        let d = differences(&to_ref(back), &to_ref(e));
        assert!(
            d.iter().take(4).all(|v| *v < CONIC_ROUND_TRIP_MM) && d[4] < CONIC_ROUND_TRIP_RAD,
            "{back:?} vs {e:?}"
        );
        let q = refe::ellipse_from_conic(e.to_conic().map(f64::from)).unwrap();
        assert!(
            differences(&q, &to_ref(e))
                .iter()
                .take(4)
                .all(|v| *v < CONIC_ROUND_TRIP_MM)
                && differences(&q, &to_ref(e))[4] < CONIC_ROUND_TRIP_RAD,
            "{q:?}"
        );
    }
    assert_eq!(
        Ellipse2::from_conic([1.0, 0.0, -1.0, 0.0, 0.0, -1.0]).unwrap_err(),
        Error::Degenerate(Degeneracy::NotAnEllipse)
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: mouthpose_tests::gen::cases(128), ..ProptestConfig::default() })]

    /// Exactly five points spread around an ellipse: the conic through them is that ellipse,
    /// and both algebraic fits return it.
    #[test]
    fn exactly_five_points_give_their_ellipse(
        e in ellipse(0.3..0.9),
        t0 in -PI..PI,
        jitter in prop::collection::vec(-0.3..0.3f64, 5),
    ) {
        let pts32 = all_to_f32(&(0..5).map(|i| e.point_at(t0 + i as f64 * TAU / 5.0 + jitter[i])).collect::<Vec<_>>());
        let pts = all_to_f64(&pts32);
        for (name, fit) in [("direct", fit_direct(pts32.iter().copied())), ("paper", fit_conic_paper(pts32.iter().copied()))] {
            let k = to_ref(fit.unwrap());
            let rms = (refe::geometric_cost(&pts, &k) / 5.0).sqrt();
            prop_assert!(rms <= ALGEBRAIC_EXACT_REL * e.semi_major_mm + FIT2D_RESIDUAL_MM, "{}: rms {:e}", name, rms);
        }
    }
}

/// A short flat arc (36 points over 7 mm, 0.37 mm noise; found by the property test) whose
/// geometric fit runs along a valley to a 65 mm ellipse: the kernel stops there, where its f32
/// normal equations find no descent, with 0.15 % of the cost left to an f64 step. It is in a
/// valley, inside that tolerance, and far outside the ordinary one.
#[test]
fn a_valley_arc_stops_within_the_valley_tolerance() {
    let pts: Vec<[f32; 2]> = vec![
        [-40.78379, -85.32389],
        [-41.301712, -85.36257],
        [-42.242622, -86.06599],
        [-42.864075, -86.45824],
        [-43.012936, -86.53016],
        [-43.90653, -87.06248],
        [-44.276623, -87.819214],
        [-44.852028, -88.195595],
        [-45.287296, -88.78155],
        [-45.796944, -88.572136],
        [-46.468952, -88.418495],
        [-46.335526, -89.661606],
        [-47.040596, -89.23053],
        [-47.496502, -89.72066],
        [-48.485786, -89.712494],
        [-47.571613, -90.35423],
        [-47.25579, -90.52994],
        [-47.447937, -90.63774],
        [-48.05059, -91.29387],
        [-47.48404, -91.56221],
        [-46.876904, -91.17394],
        [-46.675365, -91.170166],
        [-46.286102, -91.28653],
        [-45.869125, -91.7964],
        [-45.438637, -90.400925],
        [-44.526985, -91.692444],
        [-44.41844, -91.392715],
        [-43.278976, -91.23876],
        [-42.919807, -91.0754],
        [-42.024426, -90.83487],
        [-41.266403, -90.46268],
        [-41.003365, -91.18148],
        [-40.03754, -90.98147],
        [-39.47077, -90.240776],
        [-38.63032, -90.30662],
        [-37.745014, -90.50192],
    ];
    let p64 = all_to_f64(&pts);
    let (k, _) = kernel_fit(&pts).unwrap();
    let ke = to_ref(k);
    assert!(in_a_valley(&p64, &ke), "{ke:?}");
    let gain = refe::best_step_gain(&p64, &ke);
    assert!(
        gain > FIT2D_STEP_GAIN_REL && gain < FIT2D_VALLEY_GAIN_REL,
        "gain {gain:e}"
    );
}
