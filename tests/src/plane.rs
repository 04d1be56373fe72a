//! Plane fits in `f64`.
//!
//! - [`fit_tls`]: total least squares. The normal is the right singular vector of the centred
//!   `N x 3` point matrix with the smallest singular value (a dense SVD, not a 3x3 moment
//!   matrix), so it minimises the sum of squared orthogonal distances.
//! - [`fit_z_regression`]: the paper's literal `z = a x + b y + c` by least squares on the
//!   vertical residuals (Eqs. 2-4), solved by SVD on centred columns; the minimiser is unique,
//!   so this equals the normal-equation solution exactly in exact arithmetic.

use nalgebra::{DMatrix, DVector};

use crate::error::{check_finite, RefError, DEGENERACY_RATIO};

/// SVD iteration cap (nalgebra's `try_new`); dense SVDs of a few thousand rows converge in
/// tens of sweeps.
const SVD_MAX_ITER: usize = 10_000;

/// A total-least-squares plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TlsPlane {
    /// The centroid of the points (a point on the plane), millimetres.
    pub centroid_mm: [f64; 3],
    /// Unit normal, oriented towards the camera origin: `normal . centroid <= 0`.
    pub normal: [f64; 3],
    /// Singular values of the centred cloud, descending.
    pub singular_values: [f64; 3],
    /// Root-mean-square orthogonal distance of the points to the plane, millimetres.
    pub rms_distance_mm: f64,
}

impl TlsPlane {
    /// Signed orthogonal distance of `p` to the plane (positive on the normal's side).
    pub fn signed_distance(&self, p: [f64; 3]) -> f64 {
        (0..3)
            .map(|a| (p[a] - self.centroid_mm[a]) * self.normal[a])
            .sum()
    }
}

/// The centroid of a non-empty cloud.
pub fn centroid<const D: usize>(points: &[[f64; D]]) -> [f64; D] {
    let mut c = [0.0; D];
    for p in points {
        for a in 0..D {
            c[a] += p[a];
        }
    }
    c.map(|s| s / points.len() as f64)
}

/// Total-least-squares plane through at least 3 points.
///
/// Errors: [`RefError::TooFewPoints`] below 3 points, [`RefError::Coincident`] when the
/// largest singular value vanishes (relative to the coordinate scale), [`RefError::Collinear`]
/// when the second one vanishes relative to the first.
pub fn fit_tls(points: &[[f64; 3]]) -> Result<TlsPlane, RefError> {
    if points.len() < 3 {
        return Err(RefError::TooFewPoints {
            needed: 3,
            got: points.len(),
        });
    }
    check_finite(points)?;
    let c = centroid(points);
    let n = points.len();
    let m = DMatrix::from_fn(n, 3, |i, j| points[i][j] - c[j]);
    let svd = nalgebra::SVD::try_new(m, false, true, f64::EPSILON, SVD_MAX_ITER)
        .ok_or(RefError::NotConverged)?;
    let s = &svd.singular_values;
    let v_t = svd.v_t.as_ref().expect("v_t requested");
    let scale = c.iter().map(|v| v.abs()).fold(1.0, f64::max) * (n as f64).sqrt();
    if s[0] <= DEGENERACY_RATIO * scale * 1e-3 {
        return Err(RefError::Coincident);
    }
    if s[1] <= DEGENERACY_RATIO * s[0] {
        return Err(RefError::Collinear);
    }
    let mut normal = [v_t[(2, 0)], v_t[(2, 1)], v_t[(2, 2)]];
    let len = normal.iter().map(|v| v * v).sum::<f64>().sqrt();
    normal = normal.map(|v| v / len);
    if normal.iter().zip(&c).map(|(a, b)| a * b).sum::<f64>() > 0.0 {
        normal = normal.map(|v| -v);
    }
    Ok(TlsPlane {
        centroid_mm: c,
        normal,
        singular_values: [s[0], s[1], s[2]],
        rms_distance_mm: s[2] / (n as f64).sqrt(),
    })
}

/// The paper's regression plane `z = a x + b y + c`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ZPlane {
    /// Slope along x.
    pub a: f64,
    /// Slope along y.
    pub b: f64,
    /// Intercept, millimetres.
    pub c: f64,
}

impl ZPlane {
    /// The plane's z at (x, y).
    pub fn z_at(&self, x: f64, y: f64) -> f64 {
        self.a * x + self.b * y + self.c
    }
    /// Unit normal `(a, b, -1) / |.|`, the one with negative z. (Whether it faces the camera
    /// origin depends on where the plane is: see [`ZPlane::normal_towards_camera`].)
    pub fn normal(&self) -> [f64; 3] {
        let l = (self.a * self.a + self.b * self.b + 1.0).sqrt();
        [self.a / l, self.b / l, -1.0 / l]
    }
    /// The unit normal oriented from the point `at_mm` of the plane towards the camera
    /// origin (`normal . at <= 0`).
    pub fn normal_towards_camera(&self, at_mm: [f64; 3]) -> [f64; 3] {
        let n = self.normal();
        if n[0] * at_mm[0] + n[1] * at_mm[1] + n[2] * at_mm[2] > 0.0 {
            n.map(|v| -v)
        } else {
            n
        }
    }
}

/// Least-squares `z = a x + b y + c` through at least 3 points whose (x, y) are not collinear.
pub fn fit_z_regression(points: &[[f64; 3]]) -> Result<ZPlane, RefError> {
    if points.len() < 3 {
        return Err(RefError::TooFewPoints {
            needed: 3,
            got: points.len(),
        });
    }
    check_finite(points)?;
    let c = centroid(points);
    let n = points.len();
    // Centred: z - zc = a (x - xc) + b (y - yc); then c = zc - a xc - b yc.
    let a = DMatrix::from_fn(n, 2, |i, j| points[i][j] - c[j]);
    let rhs = DVector::from_fn(n, |i, _| points[i][2] - c[2]);
    let svd = nalgebra::SVD::try_new(a, true, true, f64::EPSILON, SVD_MAX_ITER)
        .ok_or(RefError::NotConverged)?;
    let s = &svd.singular_values;
    let scale = c[0].abs().max(c[1].abs()).max(1.0) * (n as f64).sqrt();
    if s[0] <= DEGENERACY_RATIO * scale * 1e-3 {
        return Err(RefError::Coincident);
    }
    if s[1] <= DEGENERACY_RATIO * s[0] {
        return Err(RefError::Collinear);
    }
    let sol = svd.solve(&rhs, 0.0).map_err(|_| RefError::Singular)?;
    let (pa, pb) = (sol[0], sol[1]);
    Ok(ZPlane {
        a: pa,
        b: pb,
        c: c[2] - pa * c[0] - pb * c[1],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid_on_plane(n: [f64; 3], c: [f64; 3]) -> Vec<[f64; 3]> {
        // Two in-plane directions from the normal.
        let t = if n[0].abs() < 0.9 {
            [1.0, 0.0, 0.0]
        } else {
            [0.0, 1.0, 0.0]
        };
        let u = cross(n, t);
        let w = cross(n, u);
        let mut pts = Vec::new();
        for i in -5..=5 {
            for j in -4..=4 {
                let (s, r) = (i as f64 * 1.7, j as f64 * 2.3);
                pts.push([
                    c[0] + s * u[0] + r * w[0],
                    c[1] + s * u[1] + r * w[1],
                    c[2] + s * u[2] + r * w[2],
                ]);
            }
        }
        pts
    }

    fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    }

    #[test]
    fn tls_recovers_an_exact_tilted_plane_oriented_to_the_camera() {
        let l = (0.3f64 * 0.3 + 0.4 * 0.4 + 1.0).sqrt();
        let n = [0.3 / l, -0.4 / l, 1.0 / l]; // points away from the camera on purpose
        let pts = grid_on_plane(n, [20.0, -10.0, 350.0]);
        let p = fit_tls(&pts).unwrap();
        for a in 0..3 {
            assert!((p.normal[a] + n[a]).abs() < 1e-12, "{:?}", p.normal);
        }
        assert!(p.rms_distance_mm < 1e-10);
        assert!((p.centroid_mm[2] - 350.0).abs() < 1e-9);
    }

    #[test]
    fn tls_of_a_vertical_plane_is_not_a_regression() {
        // The plane x = 5: TLS finds it; the z regression cannot (x, y collinear in projection).
        let pts: Vec<[f64; 3]> = (0..20)
            .map(|i| [5.0, (i % 5) as f64, 300.0 + (i / 5) as f64])
            .collect();
        let p = fit_tls(&pts).unwrap();
        assert!((p.normal[0].abs() - 1.0).abs() < 1e-12);
        assert_eq!(fit_z_regression(&pts), Err(RefError::Collinear));
    }

    #[test]
    fn regression_recovers_coefficients() {
        let pts: Vec<[f64; 3]> = (0..30)
            .map(|i| {
                let (x, y) = ((i % 6) as f64 * 3.0 - 7.0, (i / 6) as f64 * 2.0 + 1.0);
                [x, y, 0.25 * x - 0.5 * y + 400.0]
            })
            .collect();
        let z = fit_z_regression(&pts).unwrap();
        assert!(
            (z.a - 0.25).abs() < 1e-12 && (z.b + 0.5).abs() < 1e-12 && (z.c - 400.0).abs() < 1e-10
        );
        let n = z.normal();
        assert!(n[2] < 0.0 && (n.iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-15);
    }

    #[test]
    fn regression_matches_the_normal_equations_on_noisy_data() {
        // Closed form of A^T A x = A^T b for a small fixed set, solved by hand (Cramer).
        let pts = [
            [0.0, 0.0, 1.0],
            [1.0, 0.0, 2.0],
            [0.0, 1.0, 2.5],
            [1.0, 1.0, 4.0],
            [2.0, 1.0, 4.5],
        ];
        let z = fit_z_regression(&pts).unwrap();
        let mut ata = [[0.0f64; 3]; 3];
        let mut atb = [0.0f64; 3];
        for p in &pts {
            let r = [p[0], p[1], 1.0];
            for i in 0..3 {
                atb[i] += r[i] * p[2];
                for j in 0..3 {
                    ata[i][j] += r[i] * r[j];
                }
            }
        }
        let det3 = |m: [[f64; 3]; 3]| {
            m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
                - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
                + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
        };
        let d = det3(ata);
        let sol: Vec<f64> = (0..3)
            .map(|k| {
                let mut m = ata;
                for i in 0..3 {
                    m[i][k] = atb[i];
                }
                det3(m) / d
            })
            .collect();
        assert!(
            (z.a - sol[0]).abs() < 1e-12
                && (z.b - sol[1]).abs() < 1e-12
                && (z.c - sol[2]).abs() < 1e-12
        );
    }

    #[test]
    fn degenerate_inputs_are_typed_errors() {
        assert_eq!(
            fit_tls(&[[0.0; 3], [1.0; 3]]),
            Err(RefError::TooFewPoints { needed: 3, got: 2 })
        );
        assert_eq!(fit_tls(&[[300.0; 3]; 10]), Err(RefError::Coincident));
        let line: Vec<[f64; 3]> = (0..10)
            .map(|i| [i as f64, 2.0 * i as f64, 300.0 - i as f64])
            .collect();
        assert_eq!(fit_tls(&line), Err(RefError::Collinear));
        assert_eq!(
            fit_tls(&[[0.0; 3], [1.0, 0.0, 0.0], [f64::NAN, 1.0, 0.0]]),
            Err(RefError::NonFinite)
        );
        assert_eq!(
            fit_z_regression(&[[2.0, 3.0, 300.0]; 5]),
            Err(RefError::Coincident)
        );
    }
}
