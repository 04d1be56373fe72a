//! The kernel's plane fits against the `f64` references: total least squares on random planes
//! of any orientation, the paper's `z` regression on camera-facing planes, invariants, and
//! typed errors on degenerate inputs.

// Per-axis loops over several parallel arrays read better indexed than zipped.
#![allow(clippy::needless_range_loop)]

use mouthpose_kernel::fit::plane::{fit_tls, fit_z_regression};
use mouthpose_kernel::{Degeneracy, Error};
use mouthpose_tests::gen::{
    all_to_f32, all_to_f64, any_unit_vector, facing_normal, gaussian, plane_basis, rotate,
};
use mouthpose_tests::plane as refp;
use mouthpose_tests::pose::{angle_between, angle_between_lines, dot, norm};
use mouthpose_tests::tolerance::{
    self, GENERATOR_NORMAL_RAD, ORIENTATION_AMBIGUITY_REL, PLANE_CENTROID_MM, REFERENCE_EXACT_MM,
    REFERENCE_SHIFT_MM, UNIT_NORM_EPS,
};
use proptest::prelude::*;

/// A noisy planar patch: unit normal, centre at 200-500 mm depth, half-extents 5-40 mm along
/// two in-plane axes, Gaussian noise 0-0.5 mm along the normal, 10-2000 points.
#[derive(Debug, Clone)]
struct Patch {
    normal: [f64; 3],
    sigma: f64,
    points: Vec<[f32; 3]>,
}

fn patch(normal: impl Strategy<Value = [f64; 3]>) -> impl Strategy<Value = Patch> {
    (
        normal,
        (-150.0..150.0f64, -120.0..120.0f64, 200.0..500.0f64),
        (5.0..40.0f64, 5.0..40.0f64),
        prop_oneof![Just(0.0), 0.0..0.5f64],
        prop::collection::vec(
            (-1.0..1.0f64, -1.0..1.0f64, 0.0..1.0f64, 0.0..1.0f64),
            10..=2000,
        ),
    )
        .prop_map(|(n, (cx, cy, cz), (hu, hv), sigma, unit)| {
            let (u, w) = plane_basis(n);
            let pts: Vec<[f64; 3]> = unit
                .iter()
                .map(|&(s, t, g1, g2)| {
                    let d = sigma * gaussian(g1, g2);
                    let (a, b) = (s * hu, t * hv);
                    [
                        cx + a * u[0] + b * w[0] + d * n[0],
                        cy + a * u[1] + b * w[1] + d * n[1],
                        cz + a * u[2] + b * w[2] + d * n[2],
                    ]
                })
                .collect();
            Patch {
                normal: n,
                sigma,
                points: all_to_f32(&pts),
            }
        })
}

fn f64v(a: [f32; 3]) -> [f64; 3] {
    a.map(f64::from)
}

/// Covariance eigenvalues (descending) of the reference fit.
fn eigenvalues(r: &refp::TlsPlane, n: usize) -> [f64; 3] {
    r.singular_values.map(|s| s * s / n as f64)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: mouthpose_tests::gen::cases(96), ..ProptestConfig::default() })]

    /// TLS normal, point and RMS agree with the dense-SVD reference; the normal faces the
    /// camera whenever the plane does not pass (nearly) through the camera.
    #[test]
    fn tls_matches_reference(p in patch(any_unit_vector())) {
        let pts = all_to_f64(&p.points);
        // The reference first (see `regression_matches_reference`), well-spread patches only.
        let r = refp::fit_tls(&pts);
        prop_assume!(r.as_ref().is_ok_and(|r| r.singular_values[1] >= 1e-2 * r.singular_values[0]));
        let r = r.unwrap();
        let k = fit_tls(p.points.iter().copied());
        prop_assert!(k.is_ok(), "kernel refused a patch with singular values {:?}: {:?}", r.singular_values, k);
        let k = k.unwrap();
        let l = eigenvalues(&r, pts.len());
        let tol = tolerance::plane_normal_rad(l[0], l[1] - l[2]);
        if p.sigma == 0.0 {
            // Generator sanity: without noise the reference finds the generating plane (up to
            // the f32 rounding of the inputs, 1.5e-5 mm over >= 5 mm).
            prop_assert!(angle_between_lines(r.normal, p.normal) < GENERATOR_NORMAL_RAD);
        }
        let kn = f64v(k.plane.normal);
        let err = angle_between_lines(kn, r.normal);
        prop_assert!(err <= tol, "normal off by {:e} rad > {:e}: kernel {:?} ref {:?}", err, tol, kn, r.normal);
        prop_assert!((norm(kn) - 1.0).abs() <= UNIT_NORM_EPS * f64::from(f32::EPSILON), "|n| - 1 = {:e}", norm(kn) - 1.0);
        // Orientation: both face the camera unless the plane nearly contains the origin.
        let c = r.centroid_mm;
        if dot(r.normal, c).abs() > ORIENTATION_AMBIGUITY_REL * norm(c) {
            prop_assert!(dot(kn, f64v(k.plane.point_mm)) < 0.0, "kernel normal faces away: {:?}", kn);
            prop_assert!(angle_between(kn, r.normal) <= tol);
        }
        for a in 0..3 {
            prop_assert!((f64::from(k.plane.point_mm[a]) - c[a]).abs() <= PLANE_CENTROID_MM, "centroid axis {}", a);
        }
        let rms_sq = f64::from(k.rms_mm).powi(2);
        prop_assert!((rms_sq - r.rms_distance_mm.powi(2)).abs() <= tolerance::plane_rms_sq_mm2(l[0]), "rms {} vs {}", k.rms_mm, r.rms_distance_mm);
        prop_assert_eq!(k.count as usize, pts.len());
    }

    /// The regression normal and slopes agree with the reference regression (camera-facing
    /// planes within 60 degrees of the optical axis: the regression's own domain).
    #[test]
    fn regression_matches_reference(p in patch(facing_normal(60f64.to_radians()))) {
        let pts = all_to_f64(&p.points);
        // The reference first, so that shrinking cannot wander into degenerate inputs (all
        // points at the patch centre) and report those instead of the real failure.
        let r = refp::fit_z_regression(&pts);
        prop_assume!(r.is_ok());
        let r = r.unwrap();
        // Condition number of the (x, y) covariance.
        let c = refp::centroid(&pts);
        let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
        for q in &pts {
            let (dx, dy) = (q[0] - c[0], q[1] - c[1]);
            sxx += dx * dx;
            sxy += dx * dy;
            syy += dy * dy;
        }
        let (tr, det) = (sxx + syy, sxx * syy - sxy * sxy);
        let disc = (tr * tr / 4.0 - det).max(0.0).sqrt();
        let cond = (tr / 2.0 + disc) / (tr / 2.0 - disc);
        // Well-spread patches only (the generator gives cond <= ~256 before shrinking).
        prop_assume!(cond <= 1e3);
        let k = fit_z_regression(p.points.iter().copied());
        prop_assert!(k.is_ok(), "kernel refused a patch with (x, y) condition {:.1}, spread {:.3e} mm^2: {:?}", cond, tr / pts.len() as f64, k);
        let (plane, abc) = k.unwrap();
        let tol = tolerance::regression_normal_rad(cond, r.a.abs() + r.b.abs());
        // Both oriented towards the camera (the kernel's documented convention), unless the
        // plane nearly contains the camera origin, where only the line is defined.
        let rn = r.normal_towards_camera(c);
        let err = if dot(rn, c).abs() > ORIENTATION_AMBIGUITY_REL * norm(c) {
            angle_between(f64v(plane.normal), rn)
        } else {
            angle_between_lines(f64v(plane.normal), rn)
        };
        prop_assert!(err <= tol, "normal off by {:e} > {:e}", err, tol);
        prop_assert!((f64::from(abc[0]) - r.a).abs() <= tol * (1.0 + r.a * r.a + r.b * r.b));
        prop_assert!((f64::from(abc[1]) - r.b).abs() <= tol * (1.0 + r.a * r.a + r.b * r.b));
        // c is the intercept at the camera axis, far from the data: compare the plane's z at
        // the centroid instead, where it is well determined.
        let zk = f64::from(abc[0]) * c[0] + f64::from(abc[1]) * c[1] + f64::from(abc[2]);
        prop_assert!((zk - r.z_at(c[0], c[1])).abs() <= PLANE_CENTROID_MM + tol * norm(c), "z at centroid {} vs {}", zk, r.z_at(c[0], c[1]));
    }

    /// Translating the cloud translates the plane and keeps the normal; permuting the points
    /// changes nothing beyond rounding.
    #[test]
    fn tls_is_translation_and_permutation_invariant(
        p in patch(any_unit_vector()),
        t in (-50.0..50.0f64, -50.0..50.0f64, -50.0..50.0f64),
        seed in any::<u64>(),
    ) {
        let pts = all_to_f64(&p.points);
        let moved: Vec<[f32; 3]> = all_to_f32(&pts.iter().map(|q| [q[0] + t.0, q[1] + t.1, q[2] + t.2]).collect::<Vec<_>>());
        let mut perm = p.points.clone();
        // Fisher-Yates with a fixed LCG from the seed (proptest prints the seed on failure).
        let mut s = seed | 1;
        for i in (1..perm.len()).rev() {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            perm.swap(i, (s >> 33) as usize % (i + 1));
        }
        let a = fit_tls(p.points.iter().copied()).unwrap();
        let b = fit_tls(moved.iter().copied()).unwrap();
        let c = fit_tls(perm.iter().copied()).unwrap();
        let ra = refp::fit_tls(&pts).unwrap();
        let rb = refp::fit_tls(&all_to_f64(&moved)).unwrap();
        let la = eigenvalues(&ra, pts.len());
        let lb = eigenvalues(&rb, pts.len());
        // Each kernel result is within its own tolerance of the reference on its own input,
        // and the two references differ only by the rounding of the moved input.
        let tol = tolerance::plane_normal_rad(la[0], la[1] - la[2]) + tolerance::plane_normal_rad(lb[0], lb[1] - lb[2])
            + angle_between_lines(ra.normal, rb.normal);
        prop_assert!(angle_between_lines(f64v(a.plane.normal), f64v(b.plane.normal)) <= tol);
        prop_assert!(angle_between_lines(f64v(a.plane.normal), f64v(c.plane.normal)) <= 2.0 * tolerance::plane_normal_rad(la[0], la[1] - la[2]));
        let shift = [t.0, t.1, t.2];
        for ax in 0..3 {
            let moved_ref = rb.centroid_mm[ax] - ra.centroid_mm[ax];
            prop_assert!((moved_ref - shift[ax]).abs() < REFERENCE_SHIFT_MM, "reference centroid moved by {} not {}", moved_ref, shift[ax]);
            let d = f64::from(b.plane.point_mm[ax]) - f64::from(a.plane.point_mm[ax]) - moved_ref;
            prop_assert!(d.abs() <= 2.0 * PLANE_CENTROID_MM, "axis {}: {}", ax, d);
            prop_assert!((f64::from(c.plane.point_mm[ax]) - f64::from(a.plane.point_mm[ax])).abs() <= 2.0 * PLANE_CENTROID_MM);
        }
    }

    /// Rotating the cloud about its centroid rotates the TLS normal (up to the orientation
    /// flip that facing the camera may require).
    #[test]
    fn tls_is_rotation_covariant(p in patch(any_unit_vector()), axis in any_unit_vector(), angle in -3.0..3.0f64) {
        let pts = all_to_f64(&p.points);
        let c = refp::centroid(&pts);
        let rot = |v: [f64; 3]| rotate(axis, angle, v);
        let turned: Vec<[f64; 3]> = pts
            .iter()
            .map(|q| {
                let r = rot([q[0] - c[0], q[1] - c[1], q[2] - c[2]]);
                [r[0] + c[0], r[1] + c[1], r[2] + c[2]]
            })
            .collect();
        let turned32 = all_to_f32(&turned);
        let a = fit_tls(p.points.iter().copied()).unwrap();
        let b = fit_tls(turned32.iter().copied()).unwrap();
        let ra = refp::fit_tls(&pts).unwrap();
        let rb = refp::fit_tls(&all_to_f64(&turned32)).unwrap();
        let (la, lb) = (eigenvalues(&ra, pts.len()), eigenvalues(&rb, pts.len()));
        let tol = tolerance::plane_normal_rad(la[0], la[1] - la[2]) + tolerance::plane_normal_rad(lb[0], lb[1] - lb[2])
            + angle_between_lines(rot(ra.normal), rb.normal);
        let err = angle_between_lines(rot(f64v(a.plane.normal)), f64v(b.plane.normal));
        prop_assert!(err <= tol, "{:e} > {:e}", err, tol);
    }

    /// Too few, coincident, collinear and non-finite inputs are typed errors, never Ok.
    #[test]
    fn degenerate_inputs_are_typed_errors(
        at in (-150.0..150.0f32, -120.0..120.0f32, 200.0..500.0f32),
        dir in any_unit_vector(),
        n in 3usize..200,
        step in 0.05..2.0f64,
    ) {
        let at = [at.0, at.1, at.2];
        for k in 0..3usize {
            let few = vec![at; k];
            match fit_tls(few.iter().copied()) {
                Err(Error::TooFewPoints { got, .. }) => prop_assert_eq!(got as usize, k),
                other => prop_assert!(false, "{} points: {:?}", k, other),
            }
            let r = fit_z_regression(few.iter().copied());
            prop_assert!(matches!(r, Err(Error::TooFewPoints { .. })), "regression, {} points: {:?}", k, r);
        }
        let same = vec![at; n];
        prop_assert_eq!(fit_tls(same.iter().copied()).unwrap_err(), Error::Degenerate(Degeneracy::Coincident));
        prop_assert_eq!(fit_z_regression(same.iter().copied()).unwrap_err(), Error::Degenerate(Degeneracy::Coincident));
        let line: Vec<[f32; 3]> = (0..n)
            .map(|i| {
                let s = step * i as f64;
                [at[0] + (s * dir[0]) as f32, at[1] + (s * dir[1]) as f32, at[2] + (s * dir[2]) as f32]
            })
            .collect();
        prop_assert_eq!(fit_tls(line.iter().copied()).unwrap_err(), Error::Degenerate(Degeneracy::Collinear));
        prop_assert!(fit_z_regression(line.iter().copied()).is_err());
        let mut bad = line.clone();
        bad[n / 2][n % 3] = f32::NAN;
        prop_assert_eq!(fit_tls(bad.iter().copied()).unwrap_err(), Error::NonFiniteInput);
        prop_assert_eq!(fit_z_regression(bad.iter().copied()).unwrap_err(), Error::NonFiniteInput);
    }
}

/// A vertical plane (`x` constant) has no `z = a x + b y + c` form: the regression must refuse
/// it, while TLS fits it.
#[test]
fn vertical_plane_is_refused_by_the_regression_only() {
    let pts: Vec<[f32; 3]> = (0..100)
        .map(|i| [25.0, (i % 10) as f32 * 2.0, 300.0 + (i / 10) as f32 * 2.0])
        .collect();
    let k = fit_tls(pts.iter().copied()).unwrap();
    assert!(
        (f64::from(k.plane.normal[0]).abs() - 1.0).abs() <= UNIT_NORM_EPS * f64::from(f32::EPSILON)
    );
    assert_eq!(
        fit_z_regression(pts.iter().copied()).unwrap_err(),
        Error::Degenerate(Degeneracy::Collinear)
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: mouthpose_tests::gen::cases(128), ..ProptestConfig::default() })]

    /// Exactly three points: the plane through them, normal orthogonal to both edges.
    #[test]
    fn exactly_three_points_give_their_plane(
        p1 in (-150.0..150.0f32, -120.0..120.0f32, 200.0..500.0f32),
        e1 in (5.0..40.0f64, -3.1..3.1f64),
        e2 in (5.0..40.0f64, 0.3..2.8f64),
        tilt in any_unit_vector(),
    ) {
        let (u, w) = plane_basis(tilt);
        let dir = |len: f64, ang: f64| [0, 1, 2].map(|i| len * (ang.cos() * u[i] + ang.sin() * w[i]));
        let (d1, d2) = (dir(e1.0, e1.1), dir(e2.0, e1.1 + e2.1));
        let p1 = [p1.0, p1.1, p1.2];
        let pts = [p1, [0, 1, 2].map(|i| p1[i] + d1[i] as f32), [0, 1, 2].map(|i| p1[i] + d2[i] as f32)];
        let k = fit_tls(pts.iter().copied()).unwrap();
        let r = refp::fit_tls(&all_to_f64(&pts)).unwrap();
        let l = eigenvalues(&r, 3);
        let tol = tolerance::plane_normal_rad(l[0], l[1] - l[2]);
        prop_assert!(angle_between_lines(f64v(k.plane.normal), r.normal) <= tol);
        prop_assert!(r.rms_distance_mm < REFERENCE_EXACT_MM);
        prop_assert!(f64::from(k.rms_mm).powi(2) <= tolerance::plane_rms_sq_mm2(l[0]));
    }
}
