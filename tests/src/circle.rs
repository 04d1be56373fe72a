//! Circle fits in 2D, `f64`: the algebraic Kasa fit (as a starting point) and the geometric
//! fit minimising `sum (|p_i - c| - r)^2` by Levenberg-Marquardt.

use nalgebra::{DMatrix, DVector};

use crate::error::{check_finite, RefError, DEGENERACY_RATIO};
use crate::lm;
use crate::plane::centroid;

/// A circle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Circle {
    /// Centre, mm.
    pub centre_mm: [f64; 2],
    /// Radius, mm (positive).
    pub radius_mm: f64,
}

impl Circle {
    /// Signed orthogonal distance of `p` to the circle (positive outside).
    pub fn signed_distance(&self, p: [f64; 2]) -> f64 {
        (p[0] - self.centre_mm[0]).hypot(p[1] - self.centre_mm[1]) - self.radius_mm
    }
    /// The point at angle `t` (radians).
    pub fn point_at(&self, t: f64) -> [f64; 2] {
        [
            self.centre_mm[0] + self.radius_mm * t.cos(),
            self.centre_mm[1] + self.radius_mm * t.sin(),
        ]
    }
}

/// Sum of squared orthogonal distances of `points` to `circle` (the geometric cost).
pub fn geometric_cost(points: &[[f64; 2]], circle: &Circle) -> f64 {
    points
        .iter()
        .map(|p| circle.signed_distance(*p).powi(2))
        .sum()
}

/// The Gauss-Newton matrix `J^T J` of the orthogonal residuals at `circle`, parameters
/// `(cx, cy, r)`: the cost's curvature, `cost(p + d) ~ cost(p) + d^T J^T J d` near the
/// optimum. Used to turn a cost tolerance into per-parameter tolerances.
pub fn normal_matrix(points: &[[f64; 2]], circle: &Circle) -> DMatrix<f64> {
    let mut h = DMatrix::zeros(3, 3);
    for p in points {
        let (dx, dy) = (p[0] - circle.centre_mm[0], p[1] - circle.centre_mm[1]);
        let d = dx.hypot(dy);
        let j = if d > 0.0 {
            [-dx / d, -dy / d, -1.0]
        } else {
            [0.0, 0.0, -1.0]
        };
        for a in 0..3 {
            for b in 0..3 {
                h[(a, b)] += j[a] * j[b];
            }
        }
    }
    h
}

/// Checks the point count and classifies coincident/collinear sets (shared with the ellipse).
pub(crate) fn check_spread(points: &[[f64; 2]], needed: usize) -> Result<[f64; 2], RefError> {
    if points.len() < needed {
        return Err(RefError::TooFewPoints {
            needed,
            got: points.len(),
        });
    }
    check_finite(points)?;
    let c = centroid(points);
    let m = DMatrix::from_fn(points.len(), 2, |i, j| points[i][j] - c[j]);
    let s = m.singular_values();
    let (hi, lo) = (s[0].max(s[1]), s[0].min(s[1]));
    let scale = c[0].abs().max(c[1].abs()).max(1.0) * (points.len() as f64).sqrt();
    if hi <= DEGENERACY_RATIO * scale * 1e-3 {
        return Err(RefError::Coincident);
    }
    if lo <= DEGENERACY_RATIO * hi {
        return Err(RefError::Collinear);
    }
    Ok(c)
}

/// Kasa's algebraic fit: least squares on `x^2 + y^2 + D x + E y + F = 0` (centred data).
/// Biased towards small radii on short arcs; used here only to start [`fit_geometric`].
pub fn fit_kasa(points: &[[f64; 2]]) -> Result<Circle, RefError> {
    let c = check_spread(points, 3)?;
    let n = points.len();
    let a = DMatrix::from_fn(n, 3, |i, j| match j {
        0 => points[i][0] - c[0],
        1 => points[i][1] - c[1],
        _ => 1.0,
    });
    let b = DVector::from_fn(n, |i, _| {
        -((points[i][0] - c[0]).powi(2) + (points[i][1] - c[1]).powi(2))
    });
    let sol = a
        .svd(true, true)
        .solve(&b, 0.0)
        .map_err(|_| RefError::Singular)?;
    let (cx, cy) = (-sol[0] / 2.0, -sol[1] / 2.0);
    let r2 = cx * cx + cy * cy - sol[2];
    // Also refuses NaN.
    if r2.is_nan() || r2 <= 0.0 {
        return Err(RefError::Singular);
    }
    Ok(Circle {
        centre_mm: [cx + c[0], cy + c[1]],
        radius_mm: r2.sqrt(),
    })
}

/// Geometric circle fit: minimises the sum of squared orthogonal distances by
/// Levenberg-Marquardt from the Kasa start (on centred data).
pub fn fit_geometric(points: &[[f64; 2]]) -> Result<Circle, RefError> {
    let start = fit_kasa(points)?;
    let c = centroid(points);
    let local: Vec<[f64; 2]> = points.iter().map(|p| [p[0] - c[0], p[1] - c[1]]).collect();
    let x0 = DVector::from_vec(vec![
        start.centre_mm[0] - c[0],
        start.centre_mm[1] - c[1],
        start.radius_mm,
    ]);
    let model = |x: &DVector<f64>| {
        if x[2].is_nan() || x[2] <= 0.0 {
            return None;
        }
        let n = local.len();
        let mut r = DVector::zeros(n);
        let mut j = DMatrix::zeros(n, 3);
        for (i, p) in local.iter().enumerate() {
            let (dx, dy) = (p[0] - x[0], p[1] - x[1]);
            let d = dx.hypot(dy);
            r[i] = d - x[2];
            if d > 0.0 {
                j[(i, 0)] = -dx / d;
                j[(i, 1)] = -dy / d;
            }
            j[(i, 2)] = -1.0;
        }
        Some((r, j))
    };
    let out = lm::minimise(x0, model, 500).ok_or(RefError::Singular)?;
    if !out.converged {
        return Err(RefError::NotConverged);
    }
    let p = out.params;
    Ok(Circle {
        centre_mm: [p[0] + c[0], p[1] + c[1]],
        radius_mm: p[2],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn arc(c: Circle, t0: f64, t1: f64, n: usize) -> Vec<[f64; 2]> {
        (0..n)
            .map(|i| c.point_at(t0 + (t1 - t0) * i as f64 / (n - 1) as f64))
            .collect()
    }

    #[test]
    fn exact_circle_is_recovered_by_both_fits() {
        let c = Circle {
            centre_mm: [120.0, -80.0],
            radius_mm: 17.5,
        };
        for pts in [
            arc(c, 0.0, 6.0, 40),
            arc(c, 1.0, 1.0 + std::f64::consts::PI, 25),
        ] {
            for f in [fit_kasa(&pts).unwrap(), fit_geometric(&pts).unwrap()] {
                assert!(
                    (f.centre_mm[0] - 120.0).abs() < 1e-9 && (f.centre_mm[1] + 80.0).abs() < 1e-9
                );
                assert!((f.radius_mm - 17.5).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn geometric_fit_of_alternating_radii_is_their_mean() {
        // Points at radii 9 and 11 alternately, evenly spaced over the full turn (even count):
        // by symmetry the centre stays put and the optimal radius is the mean radius 10.
        let pts: Vec<[f64; 2]> = (0..24)
            .map(|i| {
                let t = i as f64 * std::f64::consts::TAU / 24.0;
                let r = if i % 2 == 0 { 9.0 } else { 11.0 };
                [5.0 + r * t.cos(), 6.0 + r * t.sin()]
            })
            .collect();
        let f = fit_geometric(&pts).unwrap();
        assert!((f.radius_mm - 10.0).abs() < 1e-9);
        assert!((f.centre_mm[0] - 5.0).abs() < 1e-9 && (f.centre_mm[1] - 6.0).abs() < 1e-9);
        assert!((geometric_cost(&pts, &f) - 24.0).abs() < 1e-9);
    }

    #[test]
    fn geometric_fit_beats_kasa_on_a_noisy_short_arc() {
        let c = Circle {
            centre_mm: [0.0, 0.0],
            radius_mm: 20.0,
        };
        let pts: Vec<[f64; 2]> = (0..30)
            .map(|i| {
                let t = 0.2 + 1.2 * i as f64 / 29.0;
                let dr = if i % 3 == 0 { 0.4 } else { -0.2 };
                [(20.0 + dr) * t.cos(), (20.0 + dr) * t.sin()]
            })
            .collect();
        let g = fit_geometric(&pts).unwrap();
        let k = fit_kasa(&pts).unwrap();
        assert!(geometric_cost(&pts, &g) <= geometric_cost(&pts, &k));
        assert!(geometric_cost(&pts, &g) <= geometric_cost(&pts, &c));
    }

    #[test]
    fn degenerate_inputs_are_typed_errors() {
        assert_eq!(
            fit_geometric(&[[0.0, 0.0], [1.0, 1.0]]),
            Err(RefError::TooFewPoints { needed: 3, got: 2 })
        );
        assert_eq!(fit_geometric(&[[3.0, 4.0]; 6]), Err(RefError::Coincident));
        let line: Vec<[f64; 2]> = (0..8).map(|i| [i as f64, 1.0 - 0.5 * i as f64]).collect();
        assert_eq!(fit_geometric(&line), Err(RefError::Collinear));
    }
}
