//! The kernel's circle fits (Kasa, Hyper, geometric refinement) against the `f64` geometric
//! reference on random circles, partial arcs (>= 180 degrees) and noise, with invariants and
//! typed errors.

// Per-axis loops over several parallel arrays read better indexed than zipped.
#![allow(clippy::needless_range_loop)]

use std::f64::consts::{PI, TAU};

use mouthpose_kernel::fit::circle::{fit_hyper, fit_kasa, refine_geometric, Circle2};
use mouthpose_kernel::{Degeneracy, Error};
use mouthpose_tests::circle::{self as refc, Circle};
use mouthpose_tests::gen::{all_to_f32, all_to_f64, arc_samples, degenerate_2d};
use mouthpose_tests::tolerance::{self, ALGEBRAIC_EXACT_REL, FIT2D_RESIDUAL_MM, FIT2D_RMS_REL};
use proptest::prelude::*;

/// Iteration cap passed to the kernel's refinement (generous: the test is about where it
/// converges, not how fast).
const MAX_ITER: u32 = 100;

#[derive(Debug, Clone)]
struct Arc {
    truth: Circle,
    sigma: f64,
    points: Vec<[f32; 2]>,
}

/// Centre within +-150 mm (plane coordinates of a mouth anywhere in the image), radius
/// 5-30 mm, an arc of 180-360 degrees starting anywhere, normal noise 0-0.5 mm, 10-400 points.
fn arc() -> impl Strategy<Value = Arc> {
    (
        (-150.0..150.0f64, -150.0..150.0f64, 5.0..30.0f64),
        (-PI..PI, PI..=TAU),
        prop_oneof![Just(0.0), 0.0..0.5f64],
        prop::collection::vec((0.0..1.0f64, 0.0..1.0f64, 0.0..1.0f64), 10..=400),
    )
        .prop_map(|((x, y, r), (t0, span), sigma, unit)| {
            let truth = Circle {
                centre_mm: [x, y],
                radius_mm: r,
            };
            let pts = arc_samples(
                |t| (truth.point_at(t), [t.cos(), t.sin()]),
                t0,
                span,
                sigma,
                &unit,
            );
            Arc {
                truth,
                sigma,
                points: all_to_f32(&pts),
            }
        })
}

fn to_ref(c: Circle2) -> Circle {
    Circle {
        centre_mm: c.centre_mm.map(f64::from),
        radius_mm: f64::from(c.radius_mm),
    }
}

fn params(c: &Circle) -> [f64; 3] {
    [c.centre_mm[0], c.centre_mm[1], c.radius_mm]
}

/// Kernel pipeline under test: Hyper, then geometric refinement.
fn kernel_fit(pts: &[[f32; 2]]) -> Result<(Circle2, f32), Error> {
    let start = fit_hyper(pts.iter().copied())?;
    refine_geometric(pts.iter().copied(), start, MAX_ITER)
}

/// The reference optimum and the per-parameter tolerances its cost slack allows.
fn reference_with_tolerances(pts: &[[f64; 2]]) -> (Circle, f64, f64, Vec<f64>) {
    let r = refc::fit_geometric(pts).unwrap();
    let cost = refc::geometric_cost(pts, &r);
    let slack = tolerance::fit2d_cost_slack(pts.len(), cost, FIT2D_RESIDUAL_MM);
    let tol = tolerance::fit2d_param_tolerances(&refc::normal_matrix(pts, &r), slack);
    (r, cost, slack, tol)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: mouthpose_tests::gen::cases(128), ..ProptestConfig::default() })]

    /// Hyper + refinement reaches the geometric optimum: its cost is within the slack of the
    /// reference's, its parameters within the tolerances that slack implies, and its reported
    /// RMS is the RMS of its own residuals.
    #[test]
    fn refined_circle_matches_reference(a in arc()) {
        let pts = all_to_f64(&a.points);
        let (r, cost, slack, tol) = reference_with_tolerances(&pts);
        let (k, rms) = kernel_fit(&a.points).unwrap();
        let kc = to_ref(k);
        let k_cost = refc::geometric_cost(&pts, &kc);
        prop_assert!(k_cost <= cost + slack, "cost {:e} > optimum {:e} + {:e}; kernel {:?} ref {:?}", k_cost, cost, slack, kc, r);
        let (pk, pr) = (params(&kc), params(&r));
        for i in 0..3 {
            prop_assert!((pk[i] - pr[i]).abs() <= tol[i], "param {}: kernel {} ref {} (tol {:e})", i, pk[i], pr[i], tol[i]);
        }
        let rms_ref = (k_cost / pts.len() as f64).sqrt();
        prop_assert!((f64::from(rms) - rms_ref).abs() <= FIT2D_RESIDUAL_MM + FIT2D_RMS_REL * rms_ref, "rms {} vs {}", rms, rms_ref);
    }

    /// On noise-free arcs every algebraic fit is exact (to f32), and refinement keeps it so.
    #[test]
    fn algebraic_fits_are_exact_on_exact_points(a in arc().prop_filter("noise-free", |a| a.sigma == 0.0)) {
        let pts = all_to_f64(&a.points);
        let n = pts.len() as f64;
        for (name, fit) in [("kasa", fit_kasa(a.points.iter().copied())), ("hyper", fit_hyper(a.points.iter().copied()))] {
            let c = to_ref(fit.unwrap());
            let rms = (refc::geometric_cost(&pts, &c) / n).sqrt();
            prop_assert!(rms <= ALGEBRAIC_EXACT_REL * a.truth.radius_mm + FIT2D_RESIDUAL_MM, "{}: rms {:e} mm, {:?} vs {:?}", name, rms, c, a.truth);
        }
    }

    /// Translating or rotating the points moves the fitted circle with them; permuting them
    /// changes nothing beyond the tolerances.
    #[test]
    fn translation_rotation_and_permutation(
        a in arc(),
        t in (-50.0..50.0f64, -50.0..50.0f64),
        alpha in -PI..PI,
        seed in any::<u64>(),
    ) {
        let pts = all_to_f64(&a.points);
        let (s, c) = alpha.sin_cos();
        let moved: Vec<[f64; 2]> = pts.iter().map(|p| [c * p[0] - s * p[1] + t.0, s * p[0] + c * p[1] + t.1]).collect();
        let moved32 = all_to_f32(&moved);
        let moved = all_to_f64(&moved32);
        let mut perm = a.points.clone();
        let mut st = seed | 1;
        for i in (1..perm.len()).rev() {
            st = st.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            perm.swap(i, (st >> 33) as usize % (i + 1));
        }
        let (r1, _, _, tol1) = reference_with_tolerances(&pts);
        let (r2, _, _, tol2) = reference_with_tolerances(&moved);
        let map = |q: &Circle| {
            let [x, y] = q.centre_mm;
            [c * x - s * y + t.0, s * x + c * y + t.1, q.radius_mm]
        };
        let k1 = to_ref(kernel_fit(&a.points).unwrap().0);
        let k2 = to_ref(kernel_fit(&moved32).unwrap().0);
        let kp = to_ref(kernel_fit(&perm).unwrap().0);
        let (m1, p2, rm1, rp2) = (map(&k1), params(&k2), map(&r1), params(&r2));
        // Rotating a centre tolerance box turns it; bound by the larger centre tolerance.
        let tc1 = tol1[0].max(tol1[1]);
        let tc2 = tol2[0].max(tol2[1]);
        for i in 0..3 {
            let (t1, t2) = if i < 2 { (std::f64::consts::SQRT_2 * tc1, tc2) } else { (tol1[2], tol2[2]) };
            let input_rounding = (rm1[i] - rp2[i]).abs();
            prop_assert!((m1[i] - p2[i]).abs() <= t1 + t2 + input_rounding, "moved param {}: {} vs {}", i, m1[i], p2[i]);
        }
        let (pk1, pkp) = (params(&k1), params(&kp));
        for i in 0..3 {
            prop_assert!((pk1[i] - pkp[i]).abs() <= 2.0 * tol1[i], "permuted param {}: {} vs {}", i, pk1[i], pkp[i]);
        }
    }

    /// Too few, coincident, collinear and non-finite inputs are typed errors for every fit.
    #[test]
    fn degenerate_inputs_are_typed_errors(
        at in (-150.0..150.0f64, -150.0..150.0f64),
        dir in -PI..PI,
        n in 3usize..100,
    ) {
        let start = Circle2 { centre_mm: [at.0 as f32, at.1 as f32], radius_mm: 10.0 };
        for k in 0..3usize {
            let few = vec![[at.0 as f32 + k as f32, at.1 as f32]; k];
            for (name, got) in [
                ("kasa", fit_kasa(few.iter().copied()).map(|_| ())),
                ("hyper", fit_hyper(few.iter().copied()).map(|_| ())),
                ("refine", refine_geometric(few.iter().copied(), start, MAX_ITER).map(|_| ())),
            ] {
                prop_assert!(matches!(got, Err(Error::TooFewPoints { .. })), "{} with {} points: {:?}", name, k, got);
            }
        }
        for (kind, pts) in degenerate_2d(n, [at.0, at.1], dir) {
            let pts = all_to_f32(&pts);
            let want = if kind == "coincident" { Degeneracy::Coincident } else { Degeneracy::Collinear };
            prop_assert_eq!(fit_kasa(pts.iter().copied()).unwrap_err(), Error::Degenerate(want), "kasa {}", kind);
            prop_assert_eq!(fit_hyper(pts.iter().copied()).unwrap_err(), Error::Degenerate(want), "hyper {}", kind);
            prop_assert_eq!(refine_geometric(pts.iter().copied(), start, MAX_ITER).unwrap_err(), Error::Degenerate(want), "refine {}", kind);
        }
        let mut bad: Vec<[f32; 2]> = (0..n).map(|i| start.point_at(i as f32)).collect();
        bad[n / 2][1] = f32::NAN;
        prop_assert_eq!(fit_kasa(bad.iter().copied()).unwrap_err(), Error::NonFiniteInput);
        prop_assert_eq!(fit_hyper(bad.iter().copied()).unwrap_err(), Error::NonFiniteInput);
        prop_assert_eq!(refine_geometric(bad.iter().copied(), start, MAX_ITER).unwrap_err(), Error::NonFiniteInput);
    }
}

/// On a fixed 180-degree arc with 0.5 mm noise, refinement from either algebraic start never
/// makes the geometric cost worse than the start's, and `max_iter = 0` returns the start.
#[test]
fn refinement_never_increases_the_cost() {
    let truth = Circle {
        centre_mm: [40.0, -25.0],
        radius_mm: 12.0,
    };
    let unit: Vec<(f64, f64, f64)> = (0..60)
        .map(|i| {
            (
                0.5,
                ((i * 37) % 61) as f64 / 61.0 + 0.004,
                ((i * 11) % 17) as f64 / 17.0,
            )
        })
        .collect();
    let pts = all_to_f32(&arc_samples(
        |t| (truth.point_at(t), [t.cos(), t.sin()]),
        0.3,
        PI,
        0.5,
        &unit,
    ));
    let p64 = all_to_f64(&pts);
    for start in [
        fit_kasa(pts.iter().copied()).unwrap(),
        fit_hyper(pts.iter().copied()).unwrap(),
    ] {
        let (k, _) = refine_geometric(pts.iter().copied(), start, MAX_ITER).unwrap();
        let start_cost = refc::geometric_cost(&p64, &to_ref(start));
        let slack = tolerance::fit2d_cost_slack(p64.len(), start_cost, FIT2D_RESIDUAL_MM);
        assert!(refc::geometric_cost(&p64, &to_ref(k)) <= start_cost + slack);
    }
    // max_iter = 0 returns the start bit for bit (documented).
    let start = fit_hyper(pts.iter().copied()).unwrap();
    assert_eq!(
        refine_geometric(pts.iter().copied(), start, 0).unwrap().0,
        start
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: mouthpose_tests::gen::cases(128), ..ProptestConfig::default() })]

    /// Exactly three points: every fit returns their circumcircle.
    #[test]
    fn exactly_three_points_give_their_circumcircle(
        c in (-150.0..150.0f64, -150.0..150.0f64, 5.0..30.0f64),
        t in (-PI..PI, 0.5..2.5f64, 0.5..2.5f64),
    ) {
        let truth = Circle { centre_mm: [c.0, c.1], radius_mm: c.2 };
        let pts32 = all_to_f32(&[truth.point_at(t.0), truth.point_at(t.0 + t.1), truth.point_at(t.0 + t.1 + t.2)]);
        let pts = all_to_f64(&pts32);
        let (r, _, _, tol) = reference_with_tolerances(&pts);
        for (name, fit) in [
            ("kasa", fit_kasa(pts32.iter().copied())),
            ("hyper", fit_hyper(pts32.iter().copied())),
            ("refined", kernel_fit(&pts32).map(|k| k.0)),
        ] {
            let k = to_ref(fit.unwrap());
            let (pk, pr) = (params(&k), params(&r));
            for i in 0..3 {
                prop_assert!((pk[i] - pr[i]).abs() <= tol[i].max(ALGEBRAIC_EXACT_REL * c.2), "{} param {}: {} vs {}", name, i, pk[i], pr[i]);
            }
        }
    }
}
