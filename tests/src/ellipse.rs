//! Geometric (orthogonal-distance) ellipse fit in 2D, `f64`.
//!
//! - [`foot_point`]: the exact nearest point of an ellipse to a point, by Eberly's robust
//!   bisection on the canonical first-quadrant problem (no closed form exists; bisection on the
//!   monotone secular function converges to the last bit).
//! - [`fit_algebraic`]: the general conic `A x^2 + B xy + C y^2 + D x + E y + F = 0` with
//!   `|q| = 1` (smallest right singular vector of the centred, scaled design matrix), used only
//!   as a start.
//! - [`fit_geometric`]: Levenberg-Marquardt on the signed foot-point distances over
//!   `(xc, yc, a, b, theta)`, with the exact Jacobian `dr/dp = -n . dX/dp` at the fixed foot
//!   parameter (the foot point is stationary, so its own motion drops out). It is started from
//!   the algebraic conic (when that is an ellipse) and from the geometric circle, and keeps
//!   the lower cost.

use std::f64::consts::{FRAC_PI_2, PI};

use nalgebra::{DMatrix, DVector, Matrix2};

use crate::circle;
use crate::error::RefError;
use crate::lm;

/// An ellipse in canonical form.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ellipse {
    /// Centre, mm.
    pub centre_mm: [f64; 2],
    /// Semi-major axis, mm (`>= semi_minor_mm > 0` after [`Ellipse::canonical`]).
    pub semi_major_mm: f64,
    /// Semi-minor axis, mm.
    pub semi_minor_mm: f64,
    /// Angle of the major axis from +x, radians, in `(-pi/2, pi/2]`.
    pub angle_rad: f64,
}

/// Wraps an axis direction (defined modulo pi) into `(-pi/2, pi/2]`.
pub fn wrap_half_turn(a: f64) -> f64 {
    let mut t = a.rem_euclid(PI);
    if t > FRAC_PI_2 {
        t -= PI;
    }
    t
}

/// Difference of two axis directions modulo pi, in `[0, pi/2]`.
pub fn axis_angle_difference(a: f64, b: f64) -> f64 {
    wrap_half_turn(a - b).abs()
}

impl Ellipse {
    /// The same ellipse with `semi_major >= semi_minor` and the angle in `(-pi/2, pi/2]`.
    pub fn canonical(self) -> Ellipse {
        let (mut a, mut b, mut t) = (
            self.semi_major_mm.abs(),
            self.semi_minor_mm.abs(),
            self.angle_rad,
        );
        if b > a {
            std::mem::swap(&mut a, &mut b);
            t += FRAC_PI_2;
        }
        Ellipse {
            centre_mm: self.centre_mm,
            semi_major_mm: a,
            semi_minor_mm: b,
            angle_rad: wrap_half_turn(t),
        }
    }

    /// The point at parameter `t`: `c + R(angle) (a cos t, b sin t)`.
    pub fn point_at(&self, t: f64) -> [f64; 2] {
        let (x, y) = (self.semi_major_mm * t.cos(), self.semi_minor_mm * t.sin());
        let (s, c) = self.angle_rad.sin_cos();
        [
            self.centre_mm[0] + c * x - s * y,
            self.centre_mm[1] + s * x + c * y,
        ]
    }

    /// `p` in the ellipse's own frame (centre at the origin, major axis along +x).
    pub fn to_local(&self, p: [f64; 2]) -> [f64; 2] {
        let (dx, dy) = (p[0] - self.centre_mm[0], p[1] - self.centre_mm[1]);
        let (s, c) = self.angle_rad.sin_cos();
        [c * dx + s * dy, -s * dx + c * dy]
    }

    /// The image of the ellipse under `p -> R(rot) p + shift`.
    pub fn transformed(&self, rot_rad: f64, shift_mm: [f64; 2]) -> Ellipse {
        let (s, c) = rot_rad.sin_cos();
        let [x, y] = self.centre_mm;
        Ellipse {
            centre_mm: [c * x - s * y + shift_mm[0], s * x + c * y + shift_mm[1]],
            angle_rad: self.angle_rad + rot_rad,
            ..*self
        }
        .canonical()
    }

    /// Area, mm^2.
    pub fn area(&self) -> f64 {
        PI * self.semi_major_mm * self.semi_minor_mm
    }
}

/// Bisection for the root `s` of `(r0 z0 / (s + r0))^2 + (z1 / (s + 1))^2 - 1` (Eberly).
fn secular_root(r0: f64, z0: f64, z1: f64, g0: f64) -> f64 {
    let n0 = r0 * z0;
    let mut s0 = z1 - 1.0;
    let mut s1 = if g0 < 0.0 { 0.0 } else { n0.hypot(z1) - 1.0 };
    let mut s = 0.0;
    for _ in 0..2200 {
        s = 0.5 * (s0 + s1);
        if s == s0 || s == s1 {
            break;
        }
        let (q0, q1) = (n0 / (s + r0), z1 / (s + 1.0));
        let g = q0 * q0 + q1 * q1 - 1.0;
        if g > 0.0 {
            s0 = s;
        } else if g < 0.0 {
            s1 = s;
        } else {
            break;
        }
    }
    s
}

/// Nearest point of the axis-aligned ellipse `(x/e0)^2 + (y/e1)^2 = 1`, `e0 >= e1 > 0`, to a
/// first-quadrant point `(y0, y1)`.
fn foot_first_quadrant(e0: f64, e1: f64, y0: f64, y1: f64) -> [f64; 2] {
    if y1 > 0.0 {
        if y0 > 0.0 {
            let (z0, z1) = (y0 / e0, y1 / e1);
            let g = z0 * z0 + z1 * z1 - 1.0;
            if g != 0.0 {
                let r0 = (e0 / e1).powi(2);
                let s = secular_root(r0, z0, z1, g);
                [r0 * y0 / (s + r0), y1 / (s + 1.0)]
            } else {
                [y0, y1]
            }
        } else {
            [0.0, e1]
        }
    } else {
        let (numer0, denom0) = (e0 * y0, e0 * e0 - e1 * e1);
        if numer0 < denom0 {
            let xde0 = numer0 / denom0;
            [e0 * xde0, e1 * (1.0 - xde0 * xde0).max(0.0).sqrt()]
        } else {
            [e0, 0.0]
        }
    }
}

/// The foot point of `p` on `e` in `e`'s local frame, for any positive semi-axes (in either
/// order). Returns `(foot_local, p_local)`.
fn foot_local(a: f64, b: f64, pl: [f64; 2]) -> [f64; 2] {
    let (x, y) = (pl[0].abs(), pl[1].abs());
    let f = if a >= b {
        foot_first_quadrant(a, b, x, y)
    } else {
        let g = foot_first_quadrant(b, a, y, x);
        [g[1], g[0]]
    };
    [f[0].copysign(pl[0]), f[1].copysign(pl[1])]
}

/// Exact nearest point of `e` to `p` (world frame) and the signed distance (positive outside).
pub fn foot_point(e: &Ellipse, p: [f64; 2]) -> ([f64; 2], f64) {
    let pl = e.to_local(p);
    let (a, b) = (e.semi_major_mm, e.semi_minor_mm);
    let f = foot_local(a, b, pl);
    let d = (pl[0] - f[0]).hypot(pl[1] - f[1]);
    let inside = (pl[0] / a).powi(2) + (pl[1] / b).powi(2) < 1.0;
    let (s, c) = e.angle_rad.sin_cos();
    let world = [
        e.centre_mm[0] + c * f[0] - s * f[1],
        e.centre_mm[1] + s * f[0] + c * f[1],
    ];
    (world, if inside { -d } else { d })
}

/// Sum of squared orthogonal (foot-point) distances of `points` to `e`.
pub fn geometric_cost(points: &[[f64; 2]], e: &Ellipse) -> f64 {
    points.iter().map(|p| foot_point(e, *p).1.powi(2)).sum()
}

/// Geometric parameters of a conic `A x^2 + B xy + C y^2 + D x + E y + F = 0`, or `None`
/// when it is not a real, non-degenerate ellipse.
pub fn ellipse_from_conic(q: [f64; 6]) -> Option<Ellipse> {
    let [a, b, c, d, e, f] = q;
    let det = 4.0 * a * c - b * b;
    if det.is_nan() || det <= 0.0 {
        return None;
    }
    // Centre: gradient zero, [2A B; B 2C] [x y]^T = -[D E]^T.
    let xc = (b * e - 2.0 * c * d) / det;
    let yc = (b * d - 2.0 * a * e) / det;
    let f0 = a * xc * xc + b * xc * yc + c * yc * yc + d * xc + e * yc + f;
    let eig = Matrix2::new(a, b / 2.0, b / 2.0, c).symmetric_eigen();
    let (l0, l1) = (eig.eigenvalues[0], eig.eigenvalues[1]);
    let (s0, s1) = (-f0 / l0, -f0 / l1);
    if !(s0 > 0.0 && s1 > 0.0) {
        return None;
    }
    let v0 = eig.eigenvectors.column(0);
    Some(
        Ellipse {
            centre_mm: [xc, yc],
            semi_major_mm: s0.sqrt(),
            semi_minor_mm: s1.sqrt(),
            angle_rad: v0[1].atan2(v0[0]),
        }
        .canonical(),
    )
}

/// Algebraic conic fit with `|q| = 1` on centred, scaled data; `None` when the best conic is
/// not an ellipse (possible on noisy partial arcs).
pub fn fit_algebraic(points: &[[f64; 2]]) -> Result<Option<Ellipse>, RefError> {
    let c = circle::check_spread(points, 5)?;
    let n = points.len();
    let s = (points
        .iter()
        .map(|p| (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2))
        .sum::<f64>()
        / n as f64)
        .sqrt();
    let m = DMatrix::from_fn(n, 6, |i, j| {
        let (u, v) = ((points[i][0] - c[0]) / s, (points[i][1] - c[1]) / s);
        [u * u, u * v, v * v, u, v, 1.0][j]
    });
    let svd = nalgebra::SVD::try_new(m, false, true, f64::EPSILON, 10_000)
        .ok_or(RefError::NotConverged)?;
    let v_t = svd.v_t.as_ref().expect("v_t requested");
    let q: Vec<f64> = (0..6).map(|j| v_t[(5, j)]).collect();
    Ok(
        ellipse_from_conic([q[0], q[1], q[2], q[3], q[4], q[5]]).map(|e| Ellipse {
            centre_mm: [e.centre_mm[0] * s + c[0], e.centre_mm[1] * s + c[1]],
            semi_major_mm: e.semi_major_mm * s,
            semi_minor_mm: e.semi_minor_mm * s,
            angle_rad: e.angle_rad,
        }),
    )
}

/// Residuals and exact Jacobian of the signed foot-point distances at `x = (xc, yc, a, b, t)`.
fn model(points: &[[f64; 2]], x: &DVector<f64>) -> Option<(DVector<f64>, DMatrix<f64>)> {
    let (a, b) = (x[2], x[3]);
    // Finite parameters with positive semi-axes only (NaN fails every comparison).
    if !x.iter().all(|v| v.is_finite()) || a <= 0.0 || b <= 0.0 {
        return None;
    }
    let e = Ellipse {
        centre_mm: [x[0], x[1]],
        semi_major_mm: a,
        semi_minor_mm: b,
        angle_rad: x[4],
    };
    let (s, c) = x[4].sin_cos();
    let n = points.len();
    let mut r = DVector::zeros(n);
    let mut j = DMatrix::zeros(n, 5);
    for (i, p) in points.iter().enumerate() {
        let pl = e.to_local(*p);
        let f = foot_local(a, b, pl);
        // Outward unit normal at the foot point (local frame).
        let (gx, gy) = (f[0] / (a * a), f[1] / (b * b));
        let gl = gx.hypot(gy);
        let (nx, ny) = (gx / gl, gy / gl);
        r[i] = (pl[0] - f[0]) * nx + (pl[1] - f[1]) * ny;
        // dX/d(xc, yc) = unit axes; n_world = R n_local.
        let (nwx, nwy) = (c * nx - s * ny, s * nx + c * ny);
        j[(i, 0)] = -nwx;
        j[(i, 1)] = -nwy;
        // dX/da = R (cos t, 0) = R (f0 / a, 0); dX/db = R (0, f1 / b).
        j[(i, 2)] = -nx * f[0] / a;
        j[(i, 3)] = -ny * f[1] / b;
        // dX/dtheta = J R f_local; n . J f = nx (-f1) + ny f0 in the local frame.
        j[(i, 4)] = -(ny * f[0] - nx * f[1]);
    }
    Some((r, j))
}

/// The Gauss-Newton matrix `J^T J` of the signed foot-point residuals at `e`, parameters
/// `(xc, yc, a, b, angle)`: `cost(p + d) ~ cost(p) + d^T J^T J d` near the optimum. Used to
/// turn a cost tolerance into per-parameter tolerances (an unidentifiable angle, on a near
/// circle, shows up as a huge entry of the inverse).
pub fn normal_matrix(points: &[[f64; 2]], e: &Ellipse) -> DMatrix<f64> {
    let x = DVector::from_vec(vec![
        e.centre_mm[0],
        e.centre_mm[1],
        e.semi_major_mm,
        e.semi_minor_mm,
        e.angle_rad,
    ]);
    let (_, j) = model(points, &x).expect("a valid ellipse");
    j.transpose() * j
}

/// Levenberg-Marquardt on the orthogonal distances from a given `start` only (no other
/// starts): the nearest local minimum downhill of `start`. Used to tell a local minimum from a
/// point where a solver merely stopped.
pub fn refine_from(points: &[[f64; 2]], start: &Ellipse) -> Result<Ellipse, RefError> {
    let c = circle::check_spread(points, 5)?;
    let local: Vec<[f64; 2]> = points.iter().map(|p| [p[0] - c[0], p[1] - c[1]]).collect();
    let x0 = DVector::from_vec(vec![
        start.centre_mm[0] - c[0],
        start.centre_mm[1] - c[1],
        start.semi_major_mm,
        start.semi_minor_mm,
        start.angle_rad,
    ]);
    let out = lm::minimise(x0, |x| model(&local, x), 1000).ok_or(RefError::Singular)?;
    if !out.converged {
        return Err(RefError::NotConverged);
    }
    let p = out.params;
    Ok(Ellipse {
        centre_mm: [p[0] + c[0], p[1] + c[1]],
        semi_major_mm: p[2],
        semi_minor_mm: p[3],
        angle_rad: p[4],
    }
    .canonical())
}

/// The gradient `J^T r` of half the geometric cost at `e`, parameters `(xc, yc, a, b, angle)`:
/// zero at a stationary point.
pub fn cost_gradient(points: &[[f64; 2]], e: &Ellipse) -> DVector<f64> {
    let x = DVector::from_vec(vec![
        e.centre_mm[0],
        e.centre_mm[1],
        e.semi_major_mm,
        e.semi_minor_mm,
        e.angle_rad,
    ]);
    let (r, j) = model(points, &x).expect("a valid ellipse");
    j.transpose() * r
}

/// The largest relative cost decrease one damped Gauss-Newton step from `e` achieves:
/// `max over λ of (cost(e) - cost(e + δ_λ)) / cost(e)`, `δ_λ = -(JᵀJ + λ diag JᵀJ)⁻¹ Jᵀr`, over
/// a ladder of dampings from 1e-9 to 1e3 (parameters `(xc, yc, a, b, angle)`; steps leaving the
/// domain count as no gain). Zero when no step helps: `e` is stationary to first order. Tells
/// where a solver stopped with descent still available, even where the cost has no minimum at
/// a finite ellipse (a short, flat arc whose best fit grows without bound along a valley).
pub fn best_step_gain(points: &[[f64; 2]], e: &Ellipse) -> f64 {
    let cost = geometric_cost(points, e);
    if cost <= 0.0 {
        return 0.0;
    }
    let h = normal_matrix(points, e);
    let g = cost_gradient(points, e);
    let x = [
        e.centre_mm[0],
        e.centre_mm[1],
        e.semi_major_mm,
        e.semi_minor_mm,
        e.angle_rad,
    ];
    let max_diag = h.diagonal().amax().max(1e-300);
    let mut best = 0.0f64;
    for k in -9..=3 {
        let lambda = 10f64.powi(k);
        let mut a = h.clone();
        for i in 0..5 {
            a[(i, i)] += lambda * h[(i, i)].max(1e-12 * max_diag);
        }
        let Some(step) = a.cholesky().map(|c| -c.solve(&g)) else {
            continue;
        };
        let (sa, sb) = (x[2] + step[2], x[3] + step[3]);
        if !(sa > 0.0 && sb > 0.0) {
            continue;
        }
        let trial = Ellipse {
            centre_mm: [x[0] + step[0], x[1] + step[1]],
            semi_major_mm: sa,
            semi_minor_mm: sb,
            angle_rad: x[4] + step[4],
        }
        .canonical();
        best = best.max((cost - geometric_cost(points, &trial)) / cost);
    }
    best
}

/// Geometric ellipse fit (at least 5 points, not collinear or coincident).
pub fn fit_geometric(points: &[[f64; 2]]) -> Result<Ellipse, RefError> {
    let c = circle::check_spread(points, 5)?;
    let local: Vec<[f64; 2]> = points.iter().map(|p| [p[0] - c[0], p[1] - c[1]]).collect();
    let mut starts: Vec<Ellipse> = Vec::new();
    if let Some(e) = fit_algebraic(&local)? {
        starts.push(e);
    }
    if let Ok(ci) = circle::fit_geometric(&local) {
        for (k, t) in [0.0, FRAC_PI_2].into_iter().enumerate() {
            let w = if k == 0 { 1.0 } else { 1.05 };
            starts.push(Ellipse {
                centre_mm: ci.centre_mm,
                semi_major_mm: ci.radius_mm * w,
                semi_minor_mm: ci.radius_mm / w,
                angle_rad: t,
            });
        }
    }
    let mut best: Option<(f64, Ellipse)> = None;
    let mut any_unconverged = false;
    for s in starts {
        let x0 = DVector::from_vec(vec![
            s.centre_mm[0],
            s.centre_mm[1],
            s.semi_major_mm,
            s.semi_minor_mm,
            s.angle_rad,
        ]);
        let Some(out) = lm::minimise(x0, |x| model(&local, x), 1000) else {
            continue;
        };
        if !out.converged {
            any_unconverged = true;
            continue;
        }
        let p = out.params;
        let e = Ellipse {
            centre_mm: [p[0], p[1]],
            semi_major_mm: p[2],
            semi_minor_mm: p[3],
            angle_rad: p[4],
        }
        .canonical();
        if best.is_none_or(|(bc, _)| out.cost < bc) {
            best = Some((out.cost, e));
        }
    }
    match best {
        Some((_, e)) => Ok(Ellipse {
            centre_mm: [e.centre_mm[0] + c[0], e.centre_mm[1] + c[1]],
            ..e
        }),
        None if any_unconverged => Err(RefError::NotConverged),
        None => Err(RefError::Singular),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const E: Ellipse = Ellipse {
        centre_mm: [30.0, -12.0],
        semi_major_mm: 25.0,
        semi_minor_mm: 10.0,
        angle_rad: 0.6,
    };

    fn close(a: Ellipse, b: Ellipse, tol: f64) -> bool {
        (a.centre_mm[0] - b.centre_mm[0]).abs() < tol
            && (a.centre_mm[1] - b.centre_mm[1]).abs() < tol
            && (a.semi_major_mm - b.semi_major_mm).abs() < tol
            && (a.semi_minor_mm - b.semi_minor_mm).abs() < tol
            && axis_angle_difference(a.angle_rad, b.angle_rad) < tol
    }

    #[test]
    fn foot_points_in_closed_form_cases() {
        let e = Ellipse {
            centre_mm: [0.0, 0.0],
            semi_major_mm: 5.0,
            semi_minor_mm: 3.0,
            angle_rad: 0.0,
        };
        // On the major axis outside: the vertex, distance 2.
        let (f, d) = foot_point(&e, [7.0, 0.0]);
        assert!((f[0] - 5.0).abs() < 1e-15 && f[1].abs() < 1e-15 && (d - 2.0).abs() < 1e-15);
        // On the minor axis inside: the co-vertex, distance -1.
        let (f, d) = foot_point(&e, [0.0, -2.0]);
        assert!(f[0].abs() < 1e-15 && (f[1] + 3.0).abs() < 1e-15 && (d + 1.0).abs() < 1e-15);
        // At the centre: the nearest points are the co-vertices, distance -b.
        assert!((foot_point(&e, [0.0, 0.0]).1 + 3.0).abs() < 1e-15);
        // On the major axis inside, beyond the evolute cusp x = (a^2 - b^2)/a = 3.2: vertex.
        assert!((foot_point(&e, [4.0, 0.0]).1 + 1.0).abs() < 1e-15);
        // Inside the cusp: x0 = a^2 px / (a^2 - b^2), distance from the closed form.
        let (f, d) = foot_point(&e, [1.6, 0.0]);
        assert!((f[0] - 2.5).abs() < 1e-12);
        let y = 3.0 * (1.0 - 0.25f64).sqrt();
        assert!(
            (f[1].abs() - y).abs() < 1e-12 && (d + (0.9f64.powi(2) + y * y).sqrt()).abs() < 1e-12
        );
        // On the curve: distance 0.
        assert!(foot_point(&E, E.point_at(2.0)).1.abs() < 1e-12);
        // A circle: radial distance.
        let c = Ellipse {
            centre_mm: [1.0, 1.0],
            semi_major_mm: 4.0,
            semi_minor_mm: 4.0,
            angle_rad: 0.3,
        };
        assert!((foot_point(&c, [4.0, 5.0]).1 - 1.0).abs() < 1e-12);
    }

    #[test]
    fn foot_point_is_the_true_minimum_over_a_dense_sampling() {
        for (k, p) in [
            [70.0, 5.0],
            [31.0, -11.0],
            [10.0, 0.0],
            [30.5, 0.0],
            [-5.0, -40.0],
        ]
        .iter()
        .enumerate()
        {
            let (_, d) = foot_point(&E, *p);
            let brute = (0..200_000)
                .map(|i| {
                    let q = E.point_at(i as f64 * std::f64::consts::TAU / 200_000.0);
                    (q[0] - p[0]).hypot(q[1] - p[1])
                })
                .fold(f64::INFINITY, f64::min);
            // Sampling step 25 mm * 3e-5 rad: the brute minimum overshoots by < 1e-6 mm.
            assert!(
                d.abs() <= brute + 1e-12 && brute - d.abs() < 1e-6,
                "case {k}: {d} vs {brute}"
            );
        }
    }

    #[test]
    fn conic_conversion_round_trips() {
        // x^2/25 + y^2/9 = 1 rotated: expand the implicit form by hand.
        let (s, c) = E.angle_rad.sin_cos();
        let (ia, ib) = (1.0 / E.semi_major_mm.powi(2), 1.0 / E.semi_minor_mm.powi(2));
        let qa = c * c * ia + s * s * ib;
        let qb = 2.0 * c * s * (ia - ib);
        let qc = s * s * ia + c * c * ib;
        let [x0, y0] = E.centre_mm;
        let q = [
            qa,
            qb,
            qc,
            -2.0 * qa * x0 - qb * y0,
            -2.0 * qc * y0 - qb * x0,
            qa * x0 * x0 + qb * x0 * y0 + qc * y0 * y0 - 1.0,
        ];
        assert!(close(ellipse_from_conic(q).unwrap(), E, 1e-9));
        assert!(close(
            ellipse_from_conic(q.map(|v| -3.0 * v)).unwrap(),
            E,
            1e-9
        ));
        // A hyperbola x^2 - y^2 = 1 is refused.
        assert_eq!(ellipse_from_conic([1.0, 0.0, -1.0, 0.0, 0.0, -1.0]), None);
    }

    #[test]
    fn exact_ellipses_are_recovered_from_full_and_half_arcs() {
        for (t0, span) in [(0.0, 6.2), (0.4, PI), (2.0, 4.0)] {
            let pts: Vec<[f64; 2]> = (0..40)
                .map(|i| E.point_at(t0 + span * i as f64 / 39.0))
                .collect();
            assert!(
                close(fit_algebraic(&pts).unwrap().unwrap(), E, 1e-8),
                "algebraic {t0}"
            );
            let g = fit_geometric(&pts).unwrap();
            assert!(close(g, E, 1e-8), "geometric {t0}: {g:?}");
        }
    }

    #[test]
    fn geometric_fit_of_symmetric_offsets_keeps_the_shape() {
        // Points pushed +-0.3 mm along the normal alternately at 4-fold symmetric parameters:
        // the optimum stays near the true ellipse and has lower cost than it.
        let pts: Vec<[f64; 2]> = (0..48)
            .map(|i| {
                let t = i as f64 * std::f64::consts::TAU / 48.0;
                let p = E.point_at(t);
                let l = E.to_local(p);
                let (gx, gy) = (l[0] / 625.0, l[1] / 100.0);
                let g = gx.hypot(gy);
                let (s, c) = E.angle_rad.sin_cos();
                let (nx, ny) = (c * gx / g - s * gy / g, s * gx / g + c * gy / g);
                let d = if i % 2 == 0 { 0.3 } else { -0.3 };
                [p[0] + d * nx, p[1] + d * ny]
            })
            .collect();
        let g = fit_geometric(&pts).unwrap();
        assert!(geometric_cost(&pts, &g) <= geometric_cost(&pts, &E) + 1e-12);
        assert!(close(g, E, 0.05), "{g:?}");
    }

    #[test]
    fn degenerate_inputs_are_typed_errors() {
        assert_eq!(
            fit_geometric(&[[0.0, 0.0]; 4]),
            Err(RefError::TooFewPoints { needed: 5, got: 4 })
        );
        assert_eq!(fit_geometric(&[[2.0, 2.0]; 9]), Err(RefError::Coincident));
        let line: Vec<[f64; 2]> = (0..9).map(|i| [i as f64, 3.0 * i as f64]).collect();
        assert_eq!(fit_geometric(&line), Err(RefError::Collinear));
    }

    #[test]
    fn canonical_form_and_transforms() {
        let e = Ellipse {
            centre_mm: [0.0, 0.0],
            semi_major_mm: 2.0,
            semi_minor_mm: 5.0,
            angle_rad: 0.1,
        }
        .canonical();
        assert_eq!((e.semi_major_mm, e.semi_minor_mm), (5.0, 2.0));
        assert!((e.angle_rad - (0.1 + FRAC_PI_2 - PI)).abs() < 1e-15);
        let t = E.transformed(FRAC_PI_2, [1.0, 2.0]);
        assert!((t.centre_mm[0] - 13.0).abs() < 1e-12 && (t.centre_mm[1] - 32.0).abs() < 1e-12);
        assert!(axis_angle_difference(t.angle_rad, 0.6 + FRAC_PI_2) < 1e-12);
        assert!(
            (wrap_half_turn(PI) - 0.0).abs() < 1e-15
                && (wrap_half_turn(FRAC_PI_2) - FRAC_PI_2).abs() < 1e-15
        );
    }
}
