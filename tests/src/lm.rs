//! A small dense Levenberg-Marquardt solver in `f64` (Marquardt's diagonal scaling), shared by
//! the geometric circle and ellipse fits.

use nalgebra::{DMatrix, DVector};

/// Result of a Levenberg-Marquardt run.
#[derive(Debug, Clone)]
pub(crate) struct LmOutcome {
    /// Final parameters.
    pub params: DVector<f64>,
    /// Final cost, the sum of squared residuals.
    pub cost: f64,
    /// Whether a convergence test was met before the iteration cap.
    pub converged: bool,
}

/// Minimises `|r(x)|^2` from `x0`. `model(x)` returns the residuals and their Jacobian, or
/// `None` when `x` is outside the model's domain (e.g. a negative radius); such steps are
/// rejected like uphill steps.
///
/// Converges when a step no longer lowers the cost by more than 1e-15 of itself, when the step
/// is below 1e-13 of the parameter scale, when the gradient vanishes, or when no damping up to
/// 1e16 finds a lower cost (the minimum is resolved to `f64` precision).
pub(crate) fn minimise(
    x0: DVector<f64>,
    model: impl Fn(&DVector<f64>) -> Option<(DVector<f64>, DMatrix<f64>)>,
    max_iter: usize,
) -> Option<LmOutcome> {
    let mut x = x0;
    let (mut r, mut j) = model(&x)?;
    let mut cost = r.norm_squared();
    let mut lambda = 1e-3;
    for _ in 0..max_iter {
        let g = j.transpose() * &r;
        let h = j.transpose() * &j;
        if g.amax() <= 1e-300 || cost == 0.0 {
            return Some(LmOutcome {
                params: x,
                cost,
                converged: true,
            });
        }
        let max_diag = h.diagonal().amax().max(1e-300);
        let mut accepted = None;
        while lambda <= 1e16 {
            let mut a = h.clone();
            for k in 0..a.nrows() {
                a[(k, k)] += lambda * h[(k, k)].max(1e-12 * max_diag);
            }
            let step = a.cholesky().map(|c| -c.solve(&g));
            if let Some(step) = step {
                let xn = &x + &step;
                if let Some((rn, jn)) = model(&xn) {
                    let cn = rn.norm_squared();
                    if cn < cost {
                        accepted = Some((xn, rn, jn, cn, step));
                        lambda = (lambda / 3.0).max(1e-12);
                        break;
                    }
                }
            }
            lambda *= 4.0;
        }
        let Some((xn, rn, jn, cn, step)) = accepted else {
            // No damping lowers the cost: a minimum to f64 precision.
            return Some(LmOutcome {
                params: x,
                cost,
                converged: true,
            });
        };
        let small_gain = cost - cn <= 1e-15 * cost;
        let small_step = step.norm() <= 1e-13 * (1.0 + xn.norm());
        x = xn;
        r = rn;
        j = jn;
        cost = cn;
        if small_gain || small_step {
            return Some(LmOutcome {
                params: x,
                cost,
                converged: true,
            });
        }
    }
    Some(LmOutcome {
        params: x,
        cost,
        converged: false,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_rosenbrock() {
        // r = (10 (y - x^2), 1 - x): minimum at (1, 1) with cost 0.
        let out = minimise(
            DVector::from_vec(vec![-1.2, 1.0]),
            |p| {
                let (x, y) = (p[0], p[1]);
                let r = DVector::from_vec(vec![10.0 * (y - x * x), 1.0 - x]);
                let j = DMatrix::from_row_slice(2, 2, &[-20.0 * x, 10.0, -1.0, 0.0]);
                Some((r, j))
            },
            200,
        )
        .unwrap();
        assert!(out.converged);
        assert!((out.params[0] - 1.0).abs() < 1e-8 && (out.params[1] - 1.0).abs() < 1e-8);
    }
}
