//! The kernel's posture helpers against the `f64` reference: Euler ZYX both ways, the round
//! trip (including gimbal lock), the angle between normals, the posture transform `T_mp`, the
//! three-point normal, and the Euler deviation.

// Per-axis loops over several parallel arrays read better indexed than zipped.
#![allow(clippy::needless_range_loop)]

use std::f64::consts::{FRAC_PI_2, PI};

use mouthpose_kernel::pose::{
    angle_between_rad, euler_deviation_rad, euler_zyx_from_rotation, rotation_from_euler_zyx,
    three_point_normal, wrap_pi, Pose,
};
use mouthpose_tests::gen::any_unit_vector;
use mouthpose_tests::pose::{
    self as refp, angle_between, angle_between_lines, column, cross, det, dot, norm,
    orthonormality_error, EulerZyx, Mat3,
};
use mouthpose_tests::tolerance::{
    ANGLE_EPS, ANGLE_SYMMETRY_EPS, DEVIATION_SYMMETRY_EPS, EULER_EPS, EULER_MATRIX_ROUND_TRIP,
    ORIENTATION_AMBIGUITY_REL, ORTHONORMAL_EPS, ROTATION_EPS, ULP_512_MM, UNIT_NORM_EPS, WRAP_EPS,
};
use proptest::prelude::*;

const EPS: f64 = f32::EPSILON as f64;

fn m64(m: &[[f32; 3]; 3]) -> Mat3 {
    m.map(|r| r.map(f64::from))
}

fn max_entry_diff(a: &Mat3, b: &Mat3) -> f64 {
    (0..3)
        .flat_map(|i| (0..3).map(move |j| (a[i][j] - b[i][j]).abs()))
        .fold(0.0, f64::max)
}

fn unit32(v: [f64; 3]) -> [f32; 3] {
    v.map(|x| x as f32)
}

/// Angles with `phi` anywhere in [-pi/2, pi/2].
fn euler_any() -> impl Strategy<Value = [f64; 3]> {
    (-PI..PI, -FRAC_PI_2..=FRAC_PI_2, -PI..PI).prop_map(|(t, p, w)| [t, p, w])
}

/// Angles with `phi` within 0.01 rad of +-pi/2 (gimbal lock): its own generator, since a
/// uniform `phi` lands there only once in ~150 cases.
fn euler_near_lock() -> impl Strategy<Value = [f64; 3]> {
    (-PI..PI, 0.0..0.01f64, any::<bool>(), -PI..PI)
        .prop_map(|(t, d, up, w)| [t, if up { FRAC_PI_2 - d } else { d - FRAC_PI_2 }, w])
}

proptest! {
    #![proptest_config(ProptestConfig { cases: mouthpose_tests::gen::cases(256), ..ProptestConfig::default() })]

    /// `Rz(theta) Ry(phi) Rx(omega)` entry by entry, orthonormal with det +1.
    #[test]
    fn rotation_from_angles_matches_reference(e in euler_any()) {
        let k = m64(&rotation_from_euler_zyx(e.map(|v| v as f32)));
        let ef = e.map(|v| f64::from(v as f32));
        let r = refp::rotation_from_euler(EulerZyx { theta_rad: ef[0], phi_rad: ef[1], omega_rad: ef[2] });
        prop_assert!(max_entry_diff(&k, &r) <= ROTATION_EPS * EPS, "{:?} vs {:?}", k, r);
        prop_assert!(orthonormality_error(&k) <= ORTHONORMAL_EPS * EPS);
        prop_assert!((det(&k) - 1.0).abs() <= ORTHONORMAL_EPS * EPS);
    }

    /// Angles -> R -> angles returns the angles, away from gimbal lock, within
    /// `EULER_EPS eps / cos(phi)`; the kernel's decomposition of an exact (reference) matrix
    /// matches the reference decomposition likewise.
    #[test]
    fn euler_round_trip_away_from_lock(e in (-PI..PI, -(FRAC_PI_2 - 0.05)..(FRAC_PI_2 - 0.05), -PI..PI)) {
        let e32 = [e.0 as f32, e.1 as f32, e.2 as f32];
        let back = euler_zyx_from_rotation(&rotation_from_euler_zyx(e32));
        let tol = EULER_EPS * EPS / e.1.cos();
        for k in 0..3 {
            let d = f64::from(wrap_pi(back[k] - e32[k])).abs();
            prop_assert!(d <= tol, "angle {}: {} -> {} ({:e} > {:e})", k, e32[k], back[k], d, tol);
        }
        let r = refp::rotation_from_euler(EulerZyx { theta_rad: e.0, phi_rad: e.1, omega_rad: e.2 });
        let k = euler_zyx_from_rotation(&r.map(|row| row.map(|v| v as f32)));
        let want = refp::euler_from_rotation(&r);
        for (i, w) in [want.theta_rad, want.phi_rad, want.omega_rad].iter().enumerate() {
            let d = (f64::from(k[i]) - w + PI).rem_euclid(2.0 * PI) - PI;
            prop_assert!(d.abs() <= tol, "angle {}: kernel {} ref {}", i, k[i], w);
        }
    }

    /// R -> angles -> R reproduces R for every phi, gimbal lock included (where the angles
    /// themselves are not unique but the rotation is).
    #[test]
    fn matrix_round_trip_everywhere(e in prop_oneof![euler_any(), euler_near_lock()]) {
        let r = refp::rotation_from_euler(EulerZyx { theta_rad: e[0], phi_rad: e[1], omega_rad: e[2] });
        let r32 = r.map(|row| row.map(|v| v as f32));
        let angles = euler_zyx_from_rotation(&r32);
        prop_assert!(angles.iter().all(|a| a.is_finite()));
        prop_assert!(angles[1].abs() <= std::f32::consts::FRAC_PI_2, "phi {} outside [-pi/2, pi/2]", angles[1]);
        let back = refp::rotation_from_euler(EulerZyx {
            theta_rad: f64::from(angles[0]),
            phi_rad: f64::from(angles[1]),
            omega_rad: f64::from(angles[2]),
        });
        let d = max_entry_diff(&back, &r);
        prop_assert!(d <= EULER_MATRIX_ROUND_TRIP, "phi = pi/2 - {:e}: entries off by {:e} (angles {:?})", FRAC_PI_2 - e[1].abs(), d, angles);
    }

    /// The angle between normals is the reference angle, symmetric, and within [0, pi].
    #[test]
    fn angle_between_normals(a in any_unit_vector(), b in any_unit_vector(), sa in 0.5..2.0f64, sb in 0.5..2.0f64, near in 0.0..1.0f64) {
        // Mix in near-parallel and near-antiparallel pairs, where acos would lose digits.
        let b = if near < 0.25 { let v = [a[0] + 1e-3 * b[0], a[1] + 1e-3 * b[1], a[2] + 1e-3 * b[2]]; v.map(|x| x / norm(v)) }
            else if near < 0.5 { let v = [-a[0] + 1e-3 * b[0], -a[1] + 1e-3 * b[1], -a[2] + 1e-3 * b[2]]; v.map(|x| x / norm(v)) }
            else { b };
        let (ka, kb) = (unit32(a.map(|v| v * sa)), unit32(b.map(|v| v * sb)));
        let k = angle_between_rad(ka, kb);
        let k2 = angle_between_rad(kb, ka);
        let r = angle_between(ka.map(f64::from), kb.map(f64::from));
        prop_assert!((0.0..=std::f32::consts::PI).contains(&k), "{} outside [0, pi]", k);
        prop_assert!((f64::from(k) - f64::from(k2)).abs() <= ANGLE_SYMMETRY_EPS * EPS, "not symmetric: {} vs {}", k, k2);
        prop_assert!((f64::from(k) - r).abs() <= ANGLE_EPS * EPS, "{} vs {}", k, r);
    }

    /// `T_mp`: rotation orthonormal with det +1, third column the (unit) normal, first column
    /// the hint made orthogonal to it, translation the centre, last row (0, 0, 0, 1); its Euler
    /// angles are those of the reference decomposition.
    #[test]
    fn posture_transform_is_a_proper_frame(
        n in any_unit_vector(),
        scale in 0.2..5.0f64,
        hint in any_unit_vector(),
        c in (-150.0..150.0f32, -120.0..120.0f32, 200.0..500.0f32),
    ) {
        let h_perp = {
            let d = dot(hint, n);
            [hint[0] - d * n[0], hint[1] - d * n[1], hint[2] - d * n[2]]
        };
        prop_assume!(norm(h_perp) >= 0.1);
        let centre = [c.0, c.1, c.2];
        let pose = Pose::new(centre, unit32(n.map(|v| v * scale)), unit32(hint)).unwrap();
        let t = pose.transform();
        let r: Mat3 = [0, 1, 2].map(|i| [0, 1, 2].map(|j| f64::from(t[i][j])));
        let gs = ORTHONORMAL_EPS * EPS / norm(h_perp);
        prop_assert!(orthonormality_error(&r) <= gs, "R^T R - I = {:e} > {:e}", orthonormality_error(&r), gs);
        prop_assert!((det(&r) - 1.0).abs() <= gs, "det {}", det(&r));
        let n32 = unit32(n.map(|v| v * scale)).map(f64::from);
        let nu = n32.map(|v| v / norm(n32));
        prop_assert!(angle_between(column(&r, 2), nu) <= ORTHONORMAL_EPS * EPS, "third column {:?} vs normal {:?}", column(&r, 2), nu);
        prop_assert!(angle_between(pose.normal.map(f64::from), nu) <= ORTHONORMAL_EPS * EPS);
        let hp = {
            let h = unit32(hint).map(f64::from);
            let d = dot(h, nu);
            let v = [h[0] - d * nu[0], h[1] - d * nu[1], h[2] - d * nu[2]];
            v.map(|x| x / norm(v))
        };
        prop_assert!(angle_between(column(&r, 0), hp) <= ORTHONORMAL_EPS * EPS / norm(h_perp), "x column {:?} vs {:?}", column(&r, 0), hp);
        prop_assert!(angle_between(column(&r, 1), cross(nu, hp)) <= 2.0 * ORTHONORMAL_EPS * EPS / norm(h_perp));
        prop_assert_eq!([t[0][3], t[1][3], t[2][3]], centre);
        prop_assert_eq!(t[3], [0.0, 0.0, 0.0, 1.0]);
        let cos_phi = r[0][0].hypot(r[1][0]);
        prop_assume!(cos_phi > 0.05);
        let e = pose.euler_zyx_rad();
        let want = refp::euler_from_rotation(&r);
        for (i, w) in [want.theta_rad, want.phi_rad, want.omega_rad].iter().enumerate() {
            let d = (f64::from(e[i]) - w + PI).rem_euclid(2.0 * PI) - PI;
            prop_assert!(d.abs() <= EULER_EPS * EPS / cos_phi, "Euler {}: {} vs {}", i, e[i], w);
        }
    }

    /// The three-point normal is the unit, camera-facing `(p2 - p1) x (p3 - p1)` direction.
    #[test]
    fn three_point_normal_matches_reference(
        p1 in (-150.0..150.0f32, -120.0..120.0f32, 200.0..500.0f32),
        e1 in (5.0..40.0f64, -PI..PI),
        e2 in (5.0..40.0f64, 0.3..(PI - 0.3)),
        tilt in any_unit_vector(),
    ) {
        let p1 = [p1.0, p1.1, p1.2];
        let (u, w) = mouthpose_tests::gen::plane_basis(tilt);
        let dir = |len: f64, ang: f64| [len * (ang.cos() * u[0] + ang.sin() * w[0]), len * (ang.cos() * u[1] + ang.sin() * w[1]), len * (ang.cos() * u[2] + ang.sin() * w[2])];
        let (d1, d2) = (dir(e1.0, e1.1), dir(e2.0, e1.1 + e2.1));
        let p2 = [p1[0] + d1[0] as f32, p1[1] + d1[1] as f32, p1[2] + d1[2] as f32];
        let p3 = [p1[0] + d2[0] as f32, p1[1] + d2[1] as f32, p1[2] + d2[2] as f32];
        let k = three_point_normal(p1, p2, p3).unwrap().map(f64::from);
        let (q1, q2, q3) = (p1.map(f64::from), p2.map(f64::from), p3.map(f64::from));
        let a = [q2[0] - q1[0], q2[1] - q1[1], q2[2] - q1[2]];
        let b = [q3[0] - q1[0], q3[1] - q1[1], q3[2] - q1[2]];
        let r = cross(a, b);
        let cond = norm(a) * norm(b) / norm(r);
        let tol = ORTHONORMAL_EPS * EPS + 4.0 * ULP_512_MM / e1.0.min(e2.0) * cond;
        prop_assert!(angle_between_lines(k, r) <= tol, "{:e} > {:e}", angle_between_lines(k, r), tol);
        prop_assert!((norm(k) - 1.0).abs() <= UNIT_NORM_EPS * EPS);
        if dot(r, q1).abs() > ORIENTATION_AMBIGUITY_REL * norm(r) * norm(q1) {
            prop_assert!(dot(k, q1) < 0.0, "normal {:?} faces away from the camera at {:?}", k, q1);
        }
    }

    /// `wrap_pi` lands in (-pi, pi] and differs from its input by a multiple of 2 pi; the Euler
    /// deviation is zero on equal normals, symmetric and non-negative.
    #[test]
    fn wrap_and_deviation(a in -40.0..40.0f32, n in any_unit_vector(), m in any_unit_vector()) {
        let w = wrap_pi(a);
        prop_assert!(w > -std::f32::consts::PI && w <= std::f32::consts::PI, "{} -> {}", a, w);
        let turns = (f64::from(a) - f64::from(w)) / (2.0 * PI);
        prop_assert!((turns - turns.round()).abs() <= WRAP_EPS * EPS * (1.0 + f64::from(a).abs()), "{} -> {} is {} turns", a, w, turns);
        let (n32, m32) = (unit32(n), unit32(m));
        prop_assert_eq!(euler_deviation_rad(n32, n32), 0.0);
        let (d1, d2) = (euler_deviation_rad(n32, m32), euler_deviation_rad(m32, n32));
        prop_assert!(d1 >= 0.0 && f64::from((d1 - d2).abs()) <= DEVIATION_SYMMETRY_EPS * EPS * f64::from(d1.max(1.0)), "{} vs {}", d1, d2);
    }
}

/// Edge cases: the angle of a zero or NaN vector is pi (documented: a broken estimate counts
/// as worst); exactly parallel and antiparallel normals give 0 and pi; collinear three points
/// give no normal; exact gimbal lock decomposes into finite angles.
#[test]
fn pose_edge_cases() {
    let z = [0.0, 0.0, 1.0];
    assert_eq!(angle_between_rad([0.0; 3], z), std::f32::consts::PI);
    assert_eq!(
        angle_between_rad([f32::NAN, 0.0, 0.0], z),
        std::f32::consts::PI
    );
    assert_eq!(angle_between_rad(z, z), 0.0);
    assert_eq!(angle_between_rad(z, [0.0, 0.0, -2.0]), std::f32::consts::PI);
    assert_eq!(
        three_point_normal([0.0, 0.0, 300.0], [1.0, 1.0, 301.0], [2.0, 2.0, 302.0]),
        None
    );
    assert_eq!(three_point_normal([1.0; 3], [1.0; 3], [1.0; 3]), None);
    for phi in [std::f32::consts::FRAC_PI_2, -std::f32::consts::FRAC_PI_2] {
        let r = rotation_from_euler_zyx([0.3, phi, -0.2]);
        let e = euler_zyx_from_rotation(&r);
        assert!(e.iter().all(|v| v.is_finite()));
        let back = rotation_from_euler_zyx(e);
        assert!(
            max_entry_diff(&m64(&back), &m64(&r)) <= EULER_MATRIX_ROUND_TRIP,
            "{e:?}"
        );
    }
    assert!(Pose::new([0.0; 3], [0.0; 3], [1.0, 0.0, 0.0]).is_none());
}

/// The minimal failing input proptest found for `matrix_round_trip_everywhere`, kept as a
/// named case: `phi` 1.04e-3 rad short of -pi/2. `R -> Euler -> R` must reproduce `R` to
/// [`EULER_MATRIX_ROUND_TRIP`]; a gimbal-lock branch that takes effect while `cos(phi)` is
/// still 1e-3 and sets `omega = 0` drops ~1e-3 of the rotation.
#[test]
fn near_gimbal_lock_keeps_the_rotation() {
    let e = [0.0, -1.5697567371571026, 2.48533563275611];
    let r = refp::rotation_from_euler(EulerZyx {
        theta_rad: e[0],
        phi_rad: e[1],
        omega_rad: e[2],
    });
    let angles = euler_zyx_from_rotation(&r.map(|row| row.map(|v| v as f32)));
    let back = refp::rotation_from_euler(EulerZyx {
        theta_rad: f64::from(angles[0]),
        phi_rad: f64::from(angles[1]),
        omega_rad: f64::from(angles[2]),
    });
    let d = max_entry_diff(&back, &r);
    assert!(
        d <= EULER_MATRIX_ROUND_TRIP,
        "entries off by {d:e} (angles {angles:?})"
    );
}
