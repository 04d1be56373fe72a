//! Least-squares quadric surface `z = c0 + c1 x + c2 y + c3 x^2 + c4 x y + c5 y^2`
//! (paper Algorithm S1) with its fit metrics (Eqs. 12-15).
//!
//! The design matrix is built on centred and scaled coordinates `u = (x - xc)/s`,
//! `v = (y - yc)/s` (`s` = RMS distance of (x, y) from the centre) and solved by a dense SVD,
//! then the coefficients are expanded back into the original frame. At 200-500 mm from the
//! origin the raw design matrix has a condition number around 1e10, the centred one near 1.

use nalgebra::{DMatrix, DVector};

use crate::error::{check_finite, RefError, DEGENERACY_RATIO};
use crate::plane::centroid;

/// Number of quadric coefficients (and the minimum number of points).
pub const N_COEFFS: usize = 6;

/// A fitted quadric surface and its metrics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QuadricFit {
    /// `[c0, .., c5]` of `z = c0 + c1 x + c2 y + c3 x^2 + c4 x y + c5 y^2`, original frame (mm).
    pub coeffs: [f64; 6],
    /// The same surface about `centre_xy_mm`: `z = d0 + d1 X + d2 Y + d3 X^2 + d4 X Y + d5 Y^2`
    /// with `X = x - xc`, `Y = y - yc`. Better conditioned for comparisons.
    pub centred_coeffs: [f64; 6],
    /// The (x, y) centroid the centred coefficients refer to, mm.
    pub centre_xy_mm: [f64; 2],
    /// Root-mean-square of the z residuals, mm (Eq. 12).
    pub rmse_mm: f64,
    /// Mean absolute z residual, mm (Eq. 13).
    pub mae_mm: f64,
    /// `1 - SS_res / SS_tot`, `SS_tot` about the mean z (Eqs. 14-15); `None` when all z are
    /// equal (`SS_tot = 0`), where R^2 is undefined.
    pub r_squared: Option<f64>,
}

impl QuadricFit {
    /// The surface's z at (x, y), evaluated in the centred form.
    pub fn z_at(&self, x: f64, y: f64) -> f64 {
        let (xx, yy) = (x - self.centre_xy_mm[0], y - self.centre_xy_mm[1]);
        let d = &self.centred_coeffs;
        d[0] + d[1] * xx + d[2] * yy + d[3] * xx * xx + d[4] * xx * yy + d[5] * yy * yy
    }
}

/// Re-expresses centred coefficients (about `(mx, my)`) in the original frame.
pub fn uncentre(d: [f64; 6], mx: f64, my: f64) -> [f64; 6] {
    [
        d[0] - d[1] * mx - d[2] * my + d[3] * mx * mx + d[4] * mx * my + d[5] * my * my,
        d[1] - 2.0 * d[3] * mx - d[4] * my,
        d[2] - d[4] * mx - 2.0 * d[5] * my,
        d[3],
        d[4],
        d[5],
    ]
}

/// Fits the quadric to at least 6 points whose (x, y) do not all lie on one conic.
pub fn fit(points: &[[f64; 3]]) -> Result<QuadricFit, RefError> {
    let n = points.len();
    if n < N_COEFFS {
        return Err(RefError::TooFewPoints {
            needed: N_COEFFS,
            got: n,
        });
    }
    check_finite(points)?;
    let c = centroid(points);
    let (mx, my) = (c[0], c[1]);
    let s = (points
        .iter()
        .map(|p| (p[0] - mx).powi(2) + (p[1] - my).powi(2))
        .sum::<f64>()
        / n as f64)
        .sqrt();
    if s <= 1e-12 * mx.abs().max(my.abs()).max(1.0) {
        return Err(RefError::Coincident);
    }
    let row = |p: &[f64; 3]| {
        let (u, v) = ((p[0] - mx) / s, (p[1] - my) / s);
        [1.0, u, v, u * u, u * v, v * v]
    };
    let a = DMatrix::from_fn(n, N_COEFFS, |i, j| row(&points[i])[j]);
    let b = DVector::from_fn(n, |i, _| points[i][2]);
    let svd = nalgebra::SVD::try_new(a, true, true, f64::EPSILON, 10_000)
        .ok_or(RefError::NotConverged)?;
    let sv = &svd.singular_values;
    if sv[N_COEFFS - 1] <= DEGENERACY_RATIO * sv[0] {
        return Err(RefError::Singular);
    }
    let e = svd.solve(&b, 0.0).map_err(|_| RefError::Singular)?;
    let centred_coeffs = [
        e[0],
        e[1] / s,
        e[2] / s,
        e[3] / (s * s),
        e[4] / (s * s),
        e[5] / (s * s),
    ];
    let mut fit = QuadricFit {
        coeffs: uncentre(centred_coeffs, mx, my),
        centred_coeffs,
        centre_xy_mm: [mx, my],
        rmse_mm: 0.0,
        mae_mm: 0.0,
        r_squared: None,
    };
    let (mut ss_res, mut abs_sum, mut ss_tot) = (0.0, 0.0, 0.0);
    for p in points {
        let r = p[2] - fit.z_at(p[0], p[1]);
        ss_res += r * r;
        abs_sum += r.abs();
        ss_tot += (p[2] - c[2]).powi(2);
    }
    fit.rmse_mm = (ss_res / n as f64).sqrt();
    fit.mae_mm = abs_sum / n as f64;
    fit.r_squared = (ss_tot > 0.0).then(|| 1.0 - ss_res / ss_tot);
    Ok(fit)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn surface(c: [f64; 6], x: f64, y: f64) -> f64 {
        c[0] + c[1] * x + c[2] * y + c[3] * x * x + c[4] * x * y + c[5] * y * y
    }

    fn grid(c: [f64; 6], x0: f64, y0: f64) -> Vec<[f64; 3]> {
        let mut pts = Vec::new();
        for i in 0..9 {
            for j in 0..7 {
                let (x, y) = (x0 + i as f64 * 2.5, y0 + j as f64 * 3.0);
                pts.push([x, y, surface(c, x, y)]);
            }
        }
        pts
    }

    #[test]
    fn recovers_an_exact_paraboloid_far_from_the_origin() {
        let c = [300.0, 0.1, -0.2, 0.01, -0.004, 0.02];
        let f = fit(&grid(c, 40.0, -60.0)).unwrap();
        // Compare through the better-conditioned centred form and the surface values.
        let d_expected = {
            let (mx, my) = (40.0 + 10.0, -60.0 + 9.0);
            // Taylor expansion of the surface about (mx, my).
            [
                surface(c, mx, my),
                c[1] + 2.0 * c[3] * mx + c[4] * my,
                c[2] + c[4] * mx + 2.0 * c[5] * my,
                c[3],
                c[4],
                c[5],
            ]
        };
        for k in 0..6 {
            assert!(
                (f.centred_coeffs[k] - d_expected[k]).abs() < 1e-9 * d_expected[k].abs().max(1.0),
                "{k}"
            );
        }
        for k in 0..6 {
            assert!(
                (f.coeffs[k] - c[k]).abs() < 1e-7 * c[k].abs().max(1.0),
                "{k}: {:?}",
                f.coeffs
            );
        }
        assert!(f.rmse_mm < 1e-9 && f.mae_mm < 1e-9);
        assert!((f.r_squared.unwrap() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn metrics_on_a_known_residual_pattern() {
        // z = 5 + r_i with r orthogonal to every design column by construction: the fit is
        // exactly z = 5 and the residuals are exactly r_i, so the metrics have closed forms.
        let base = grid([5.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0.0, 0.0);
        let a = DMatrix::from_fn(base.len(), 6, |i, j| {
            let (x, y) = (base[i][0], base[i][1]);
            [1.0, x, y, x * x, x * y, y * y][j]
        });
        // Project an arbitrary vector onto the orthogonal complement of the column space.
        let w = DVector::from_fn(base.len(), |i, _| ((i * 7919) % 13) as f64 - 6.0);
        let q = a.clone().qr().q();
        let r = &w - &q * (q.transpose() * &w);
        let pts: Vec<[f64; 3]> = base
            .iter()
            .zip(r.iter())
            .map(|(p, ri)| [p[0], p[1], 5.0 + ri])
            .collect();
        let f = fit(&pts).unwrap();
        let n = pts.len() as f64;
        let rmse = (r.iter().map(|v| v * v).sum::<f64>() / n).sqrt();
        let mae = r.iter().map(|v| v.abs()).sum::<f64>() / n;
        assert!((f.rmse_mm - rmse).abs() < 1e-10 && (f.mae_mm - mae).abs() < 1e-10);
        // z about its mean: the mean of r is 0 (the constant column), so SS_tot = SS_res: R^2 = 0.
        assert!(f.r_squared.unwrap().abs() < 1e-9);
        assert!((f.centred_coeffs[0] - 5.0).abs() < 1e-9);
    }

    #[test]
    fn flat_z_has_no_r_squared() {
        let f = fit(&grid([7.0, 0.0, 0.0, 0.0, 0.0, 0.0], 1.0, 2.0)).unwrap();
        assert_eq!(f.r_squared, None);
    }

    #[test]
    fn degenerate_inputs_are_typed_errors() {
        assert_eq!(
            fit(&[[0.0; 3]; 5]),
            Err(RefError::TooFewPoints { needed: 6, got: 5 })
        );
        assert_eq!(fit(&[[1.0, 2.0, 3.0]; 8]), Err(RefError::Coincident));
        // All (x, y) on one line: x^2, xy, y^2, x, y, 1 are dependent.
        let line: Vec<[f64; 3]> = (0..12)
            .map(|i| [i as f64, 2.0 * i as f64 + 1.0, 300.0 + (i * i) as f64])
            .collect();
        assert_eq!(fit(&line), Err(RefError::Singular));
        // All (x, y) on one circle: x^2 + y^2 = r^2 makes the columns dependent.
        let ring: Vec<[f64; 3]> = (0..12)
            .map(|i| {
                let t = i as f64 * 0.5;
                [10.0 * t.cos(), 10.0 * t.sin(), 300.0 + t]
            })
            .collect();
        assert_eq!(fit(&ring), Err(RefError::Singular));
    }

    #[test]
    fn uncentre_inverts_the_taylor_shift() {
        let c = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let (mx, my) = (0.7, -1.3);
        let d = [
            surface(c, mx, my),
            c[1] + 2.0 * c[3] * mx + c[4] * my,
            c[2] + c[4] * mx + 2.0 * c[5] * my,
            c[3],
            c[4],
            c[5],
        ];
        let back = uncentre(d, mx, my);
        for k in 0..6 {
            assert!((back[k] - c[k]).abs() < 1e-12);
        }
    }
}
