//! Posture: the outward unit normal at the mouth centre, as a frame, Euler ZYX angles and the
//! 4x4 transform of the paper's Eq. 11, plus the error measures used to compare postures.
//!
//! # Conventions
//! - The posture frame has `z` = the outward normal (towards the camera), `x` = the mouth's
//!   width direction (corner to corner) made orthogonal to `z`, `y = z × x`. All in the camera
//!   frame (x right, y down, z forward).
//! - `R = Rz(theta) · Ry(phi) · Rx(omega)` (intrinsic Z-Y'-X'', the paper's order);
//!   [`Pose::euler_zyx_rad`] returns `[theta, phi, omega]` in radians, `phi` in [-π/2, π/2].
//! - `T_mp` = `[[R, centre], [0, 1]]` with the centre in millimetres.
//! - Two normals are compared by the angle between them ([`angle_between_rad`]). The paper's
//!   Euler deviation (Eqs. 17-18, [`euler_deviation_rad`]) compares the Euler angles of the frames
//!   built from each normal with the same `x` hint (camera +x); it depends on that convention,
//!   which is why the angle between normals is reported as well.

use crate::geom::{self, cross, dot, norm, Frame};

/// A mouth posture: centre and orthonormal frame whose `z` axis is the outward normal.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Pose {
    /// Mouth centre, camera frame, mm.
    pub centre_mm: [f32; 3],
    /// Outward unit normal (towards the camera): the approach direction, reversed.
    pub normal: [f32; 3],
    /// Unit mouth-width direction, orthogonal to `normal`.
    pub x_axis: [f32; 3],
}

impl Pose {
    /// Builds the pose with `x` as close to `x_hint` as the normal allows.
    pub fn new(centre_mm: [f32; 3], normal: [f32; 3], x_hint: [f32; 3]) -> Option<Pose> {
        let f = Frame::from_normal(centre_mm, normal, x_hint)?;
        Some(Pose {
            centre_mm,
            normal: f.z,
            x_axis: f.x,
        })
    }
    /// The posture frame.
    pub fn frame(&self) -> Frame {
        Frame {
            origin_mm: self.centre_mm,
            x: self.x_axis,
            y: cross(self.normal, self.x_axis),
            z: self.normal,
        }
    }
    /// Rotation matrix, row-major, columns = (x, y, normal).
    pub fn rotation(&self) -> [[f32; 3]; 3] {
        let f = self.frame();
        let mut r = [[0.0; 3]; 3];
        for (i, row) in r.iter_mut().enumerate() {
            *row = [f.x[i], f.y[i], f.z[i]];
        }
        r
    }
    /// Euler ZYX angles `[theta, phi, omega]`, radians.
    pub fn euler_zyx_rad(&self) -> [f32; 3] {
        euler_zyx_from_rotation(&self.rotation())
    }
    /// The 4x4 homogeneous transform `T_mp` (Eq. 11), row-major, translation in mm.
    pub fn transform(&self) -> [[f32; 4]; 4] {
        let r = self.rotation();
        let c = self.centre_mm;
        [
            [r[0][0], r[0][1], r[0][2], c[0]],
            [r[1][0], r[1][1], r[1][2], c[1]],
            [r[2][0], r[2][1], r[2][2], c[2]],
            [0.0, 0.0, 0.0, 1.0],
        ]
    }
}

/// Euler ZYX angles `[theta, phi, omega]` (radians) of a rotation `R = Rz Ry Rx`.
pub fn euler_zyx_from_rotation(r: &[[f32; 3]; 3]) -> [f32; 3] {
    // cos(phi) from the first column's x and y: accurate right up to the gimbal lock, where
    // asin(-r20) is not.
    let cos_phi = crate::math::hypot(r[0][0], r[1][0]);
    let phi = libm::atan2f(-r[2][0], cos_phi);
    if cos_phi > 1.0e-6 {
        [
            libm::atan2f(r[1][0], r[0][0]),
            phi,
            libm::atan2f(r[2][1], r[2][2]),
        ]
    } else {
        // Gimbal lock: put all of the remaining rotation into theta.
        [libm::atan2f(-r[0][1], r[1][1]), phi, 0.0]
    }
}

/// Rotation `Rz(theta) Ry(phi) Rx(omega)` from `[theta, phi, omega]` (radians), row-major.
pub fn rotation_from_euler_zyx(e: [f32; 3]) -> [[f32; 3]; 3] {
    let (sz, cz) = crate::math::sin_cos(e[0]);
    let (sy, cy) = crate::math::sin_cos(e[1]);
    let (sx, cx) = crate::math::sin_cos(e[2]);
    [
        [cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx],
        [sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx],
        [-sy, cy * sx, cy * cx],
    ]
}

/// Angle between two directions, radians in [0, π] (atan2 form: accurate near 0 and π).
/// Returns π for a zero or non-finite vector, so that a broken estimate counts as worst.
pub fn angle_between_rad(a: [f32; 3], b: [f32; 3]) -> f32 {
    let c = norm(cross(a, b));
    let d = dot(a, b);
    let ang = libm::atan2f(c, d);
    if ang.is_finite() && (c > 0.0 || d != 0.0) {
        ang
    } else {
        core::f32::consts::PI
    }
}

/// Euler ZYX angles of a bare normal: those of the frame with `z` = `normal` and `x` as close
/// as possible to the camera's +x axis.
pub fn euler_zyx_of_normal(normal: [f32; 3]) -> Option<[f32; 3]> {
    Pose::new([0.0; 3], normal, [1.0, 0.0, 0.0]).map(|p| p.euler_zyx_rad())
}

/// The paper's posture deviation for one sample (Eqs. 17-18): `sqrt(dθ² + dφ² + dω²)` of the
/// Euler ZYX angle differences (each wrapped to (-π, π]) between the predicted and actual
/// normals, radians. π·√3 for an unusable normal.
pub fn euler_deviation_rad(predicted: [f32; 3], actual: [f32; 3]) -> f32 {
    match (euler_zyx_of_normal(predicted), euler_zyx_of_normal(actual)) {
        (Some(p), Some(a)) => {
            let mut s = 0.0;
            for k in 0..3 {
                let d = wrap_pi(p[k] - a[k]);
                s += d * d;
            }
            crate::math::sqrt(s)
        }
        _ => core::f32::consts::PI * crate::math::sqrt(3.0),
    }
}

/// Wraps an angle to (-π, π].
pub fn wrap_pi(a: f32) -> f32 {
    use core::f32::consts::PI;
    let mut x = libm::fmodf(a + PI, 2.0 * PI);
    if x < 0.0 {
        x += 2.0 * PI;
    }
    let w = x - PI;
    if w <= -PI {
        w + 2.0 * PI
    } else {
        w
    }
}

/// Unit normal from three non-collinear points `(p2 - p1) × (p3 - p1)` (the paper's form),
/// oriented towards the camera. `None` when the points are collinear.
pub fn three_point_normal(p1: [f32; 3], p2: [f32; 3], p3: [f32; 3]) -> Option<[f32; 3]> {
    let n = geom::normalize(cross(geom::sub(p2, p1), geom::sub(p3, p1)))?;
    Some(geom::towards_camera(n, p1))
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f32::consts::PI;

    #[test]
    fn euler_round_trip() {
        for e in [[0.3, -0.4, 1.2], [-2.0, 0.1, -2.9], [0.0, 0.0, PI - 0.01]] {
            let r = rotation_from_euler_zyx(e);
            let back = euler_zyx_from_rotation(&r);
            for k in 0..3 {
                assert!(wrap_pi(back[k] - e[k]).abs() < 1e-4, "{e:?} -> {back:?}");
            }
        }
    }

    #[test]
    fn pose_frame_is_orthonormal_with_the_normal_as_third_column() {
        let p = Pose::new([1.0, 2.0, 300.0], [0.3, -0.2, -0.9], [1.0, 0.1, 0.0]).unwrap();
        let r = p.rotation();
        let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
            - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
            + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
        assert!((det - 1.0).abs() < 1e-5);
        for i in 0..3 {
            assert!((r[i][2] - p.normal[i]).abs() < 1e-7);
        }
        let t = p.transform();
        assert_eq!([t[0][3], t[1][3], t[2][3], t[3][3]], [1.0, 2.0, 300.0, 1.0]);
        let back = rotation_from_euler_zyx(p.euler_zyx_rad());
        for i in 0..3 {
            for j in 0..3 {
                assert!((back[i][j] - r[i][j]).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn angles_between_normals() {
        assert!(angle_between_rad([0.0, 0.0, -1.0], [0.0, 0.0, -1.0]).abs() < 1e-7);
        assert!((angle_between_rad([1.0, 0.0, 0.0], [0.0, 1.0, 0.0]) - PI / 2.0).abs() < 1e-6);
        assert!((angle_between_rad([0.0, 0.0, 1.0], [0.0, 0.0, -1.0]) - PI).abs() < 1e-6);
        assert_eq!(angle_between_rad([0.0; 3], [0.0, 0.0, 1.0]), PI);
        let small = angle_between_rad([0.0, 0.0, -1.0], [1e-4, 0.0, -1.0]);
        assert!((small - 1e-4).abs() < 1e-6);
    }

    #[test]
    fn euler_deviation_is_zero_for_equal_normals_and_grows_with_tilt() {
        let n = [0.1, 0.2, -0.97];
        assert!(euler_deviation_rad(n, n) < 1e-6);
        let a = euler_deviation_rad([0.0, 0.0, -1.0], [0.0, libm::sinf(0.1), -libm::cosf(0.1)]);
        assert!((a - 0.1).abs() < 1e-3, "{a}");
    }

    #[test]
    fn wrap_pi_stays_in_range() {
        for a in [-10.0, -PI, -0.5, 0.0, PI, 7.0] {
            let w = wrap_pi(a);
            assert!(w > -PI - 1e-6 && w <= PI + 1e-6, "{a} -> {w}");
            assert!(libm::fabsf(libm::sinf(w) - libm::sinf(a)) < 1e-5);
        }
    }

    #[test]
    fn three_point_normal_faces_the_camera_either_winding() {
        let (a, b, c) = ([0.0, 0.0, 300.0], [1.0, 0.0, 300.0], [0.0, 1.0, 300.0]);
        assert_eq!(three_point_normal(a, b, c), Some([0.0, 0.0, -1.0]));
        assert_eq!(three_point_normal(a, c, b), Some([0.0, 0.0, -1.0]));
        assert_eq!(three_point_normal(a, a, b), None);
    }
}
