//! Orientation helpers in `f64`: Euler ZYX angles with `R = Rz(theta) Ry(phi) Rx(omega)`
//! (paper Eq. 11), their inverse, and the angle between two unit vectors.
//!
//! Matrices are plain row-major `[[f64; 3]; 3]` built from the elementary rotations, so the
//! reference shares no code path with nalgebra's rotation types that the kernel might use.

/// A row-major 3x3 matrix.
pub type Mat3 = [[f64; 3]; 3];

/// Matrix product `a b`.
pub fn mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut m = [[0.0; 3]; 3];
    for (i, row) in m.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    m
}

/// Transpose.
pub fn transpose(a: &Mat3) -> Mat3 {
    let mut m = [[0.0; 3]; 3];
    for (i, row) in a.iter().enumerate() {
        for (j, v) in row.iter().enumerate() {
            m[j][i] = *v;
        }
    }
    m
}

/// Determinant.
pub fn det(m: &Mat3) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
}

/// Largest absolute entry of `R^T R - I` (0 for an exactly orthonormal matrix).
pub fn orthonormality_error(r: &Mat3) -> f64 {
    let p = mul(&transpose(r), r);
    let mut e: f64 = 0.0;
    for (i, row) in p.iter().enumerate() {
        for (j, v) in row.iter().enumerate() {
            e = e.max((v - if i == j { 1.0 } else { 0.0 }).abs());
        }
    }
    e
}

/// Rotation about x by `w` radians.
pub fn rot_x(w: f64) -> Mat3 {
    let (s, c) = w.sin_cos();
    [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]
}

/// Rotation about y by `p` radians.
pub fn rot_y(p: f64) -> Mat3 {
    let (s, c) = p.sin_cos();
    [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
}

/// Rotation about z by `t` radians.
pub fn rot_z(t: f64) -> Mat3 {
    let (s, c) = t.sin_cos();
    [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
}

/// Euler ZYX angles in radians: `theta` about Z, `phi` about Y, `omega` about X.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EulerZyx {
    /// About Z, `(-pi, pi]`.
    pub theta_rad: f64,
    /// About Y, `[-pi/2, pi/2]`.
    pub phi_rad: f64,
    /// About X, `(-pi, pi]`.
    pub omega_rad: f64,
}

/// `Rz(theta) Ry(phi) Rx(omega)`.
pub fn rotation_from_euler(e: EulerZyx) -> Mat3 {
    mul(
        &rot_z(e.theta_rad),
        &mul(&rot_y(e.phi_rad), &rot_x(e.omega_rad)),
    )
}

/// The Euler ZYX angles of a rotation matrix. `phi = atan2(-r20, hypot(r00, r10))` stays
/// accurate near +-pi/2; at gimbal lock (`cos phi` = 0) `theta` is set to 0 and the combined
/// rotation is put into `omega`.
pub fn euler_from_rotation(r: &Mat3) -> EulerZyx {
    let cp = r[0][0].hypot(r[1][0]);
    let phi = (-r[2][0]).atan2(cp);
    if cp > 1e-12 {
        EulerZyx {
            theta_rad: r[1][0].atan2(r[0][0]),
            phi_rad: phi,
            omega_rad: r[2][1].atan2(r[2][2]),
        }
    } else {
        // phi = +-pi/2: R = [[0, +-sin(omega -+ theta), ..], [0, cos(omega -+ theta), ..], ..].
        EulerZyx {
            theta_rad: 0.0,
            phi_rad: phi,
            omega_rad: (-r[2][0] * r[0][1]).atan2(r[1][1]),
        }
    }
}

/// Dot product.
pub fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Cross product.
pub fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// Euclidean norm.
pub fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

/// The angle between two (not necessarily unit) nonzero vectors, in `[0, pi]`, by
/// `atan2(|a x b|, a . b)`: accurate near 0 and pi, where `acos` of the dot loses half the
/// digits.
pub fn angle_between(a: [f64; 3], b: [f64; 3]) -> f64 {
    norm(cross(a, b)).atan2(dot(a, b))
}

/// The angle between two lines (directions up to sign), in `[0, pi/2]`.
pub fn angle_between_lines(a: [f64; 3], b: [f64; 3]) -> f64 {
    let t = angle_between(a, b);
    t.min(std::f64::consts::PI - t)
}

/// Column `j` of a matrix.
pub fn column(m: &Mat3, j: usize) -> [f64; 3] {
    [m[0][j], m[1][j], m[2][j]]
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

    fn close(a: &Mat3, b: &Mat3, tol: f64) -> bool {
        (0..3).all(|i| (0..3).all(|j| (a[i][j] - b[i][j]).abs() < tol))
    }

    #[test]
    fn elementary_rotations_move_the_axes() {
        assert!((column(&rot_z(FRAC_PI_2), 0)[1] - 1.0).abs() < 1e-15); // x -> y
        assert!((column(&rot_y(FRAC_PI_2), 2)[0] - 1.0).abs() < 1e-15); // z -> x
        assert!((column(&rot_x(FRAC_PI_2), 1)[2] - 1.0).abs() < 1e-15); // y -> z
    }

    #[test]
    fn composition_order_is_z_then_y_then_x_applied_right_to_left() {
        // R e_x with theta = 90 deg, phi = 0: e_y. With phi = -90 deg, theta = 0: Ry(-90) e_x = +e_z.
        let r = rotation_from_euler(EulerZyx {
            theta_rad: FRAC_PI_2,
            phi_rad: 0.0,
            omega_rad: 0.7,
        });
        assert!((column(&r, 0)[1] - 1.0).abs() < 1e-15);
        let r = rotation_from_euler(EulerZyx {
            theta_rad: 0.0,
            phi_rad: -FRAC_PI_2,
            omega_rad: 0.0,
        });
        assert!((column(&r, 0)[2] - 1.0).abs() < 1e-15);
    }

    #[test]
    fn euler_round_trip_including_gimbal_lock() {
        for e in [
            EulerZyx {
                theta_rad: 0.3,
                phi_rad: -0.4,
                omega_rad: 2.5,
            },
            EulerZyx {
                theta_rad: -3.0,
                phi_rad: 1.2,
                omega_rad: -0.1,
            },
            EulerZyx {
                theta_rad: 0.0,
                phi_rad: 0.0,
                omega_rad: 0.0,
            },
        ] {
            let back = euler_from_rotation(&rotation_from_euler(e));
            assert!((back.theta_rad - e.theta_rad).abs() < 1e-12);
            assert!((back.phi_rad - e.phi_rad).abs() < 1e-12);
            assert!((back.omega_rad - e.omega_rad).abs() < 1e-12);
        }
        for phi in [FRAC_PI_2, -FRAC_PI_2] {
            let r = rotation_from_euler(EulerZyx {
                theta_rad: 0.4,
                phi_rad: phi,
                omega_rad: -0.9,
            });
            let back = euler_from_rotation(&r);
            assert!((back.phi_rad - phi).abs() < 1e-7);
            assert!(close(&rotation_from_euler(back), &r, 1e-12));
        }
    }

    #[test]
    fn rotations_are_orthonormal_with_det_one() {
        let r = rotation_from_euler(EulerZyx {
            theta_rad: 1.0,
            phi_rad: 0.5,
            omega_rad: -2.0,
        });
        assert!(orthonormality_error(&r) < 1e-15);
        assert!((det(&r) - 1.0).abs() < 1e-15);
        assert!(orthonormality_error(&[[2.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]) > 1.0);
    }

    #[test]
    fn angles_between_vectors() {
        assert_eq!(angle_between([1.0, 0.0, 0.0], [1.0, 0.0, 0.0]), 0.0);
        assert!((angle_between([1.0, 0.0, 0.0], [0.0, 3.0, 0.0]) - FRAC_PI_2).abs() < 1e-15);
        assert!((angle_between([1.0, 1.0, 0.0], [1.0, 0.0, 0.0]) - FRAC_PI_4).abs() < 1e-15);
        assert!((angle_between([0.0, 0.0, 1.0], [0.0, 0.0, -1.0]) - PI).abs() < 1e-15);
        // Tiny angles keep their digits: acos(cos(1e-9)) would give 0 or 2.1e-8.
        let t = 1e-9f64;
        assert!((angle_between([1.0, 0.0, 0.0], [t.cos(), t.sin(), 0.0]) - t).abs() < 1e-20);
        assert!(
            (angle_between_lines([0.0, 0.0, 1.0], [0.0, 0.1, -1.0]) - 0.1f64.atan()).abs() < 1e-15
        );
    }
}
