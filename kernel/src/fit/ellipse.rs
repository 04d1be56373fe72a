//! Ellipse fits in the plane of the mouth (half-open mouth, the paper's Algorithm S2,
//! Eqs. 2-10).
//!
//! * [`fit_conic_paper`]: the paper's literal unconstrained conic fit (smallest eigenvector of
//!   the 6x6 scatter matrix). It can return a hyperbola or parabola, which is reported as
//!   [`Degeneracy::NotAnEllipse`].
//! * [`fit_direct`]: Fitzgibbon's direct least-squares ellipse fit in the numerically stable
//!   form of Halir & Flusser; it can only return an ellipse.
//! * [`refine_geometric`]: bounded Levenberg-Marquardt on orthogonal distances, started from
//!   either algebraic fit. Algebraic fits are biased on arcs and noisy points; this is not.
//!
//! Every fit centres the points on their mean and scales them by their RMS distance from it
//! before accumulating moments, and scales the result back to millimetres.

use core::f32::consts::{FRAC_1_SQRT_2, FRAC_PI_2, PI};

use nalgebra::{Matrix3, Matrix6, SVector, Schur, SymmetricEigen, Vector3};

use super::circle::{levenberg_marquardt, Frame2, NormalEquations, EIGEN_MAX_ITER};
use crate::error::{Degeneracy, Error, Solver};

/// Fewest points any ellipse fit accepts (a conic has five degrees of freedom).
pub const MIN_POINTS: u32 = 5;

/// Iterations of the foot-point solver in [`Ellipse2::distance_mm`] and [`refine_geometric`].
/// Each is a handful of multiplications, two `hypot`s and two divisions. For points up to
/// twice the semi-major axis from the centre and aspect ratios up to 5:1 (tested), three
/// iterations leave errors up to 1.5e-4 of the semi-major axis, four 3e-5, five reach f32
/// rounding (2.4e-7).
pub const FOOT_POINT_ITERATIONS: u32 = 5;

/// An ellipse in the plane of the mouth.
///
/// Every ellipse a fit returns is normalised: `semi_major_mm >= semi_minor_mm > 0` and
/// `angle_rad` in `(-pi/2, pi/2]`. For a (near) circle the angle carries no information.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Ellipse2 {
    /// Centre, millimetres (plane coordinates).
    pub centre_mm: [f32; 2],
    /// Semi-major axis, millimetres.
    pub semi_major_mm: f32,
    /// Semi-minor axis, millimetres.
    pub semi_minor_mm: f32,
    /// Angle of the major axis from +x, radians, in `(-pi/2, pi/2]`.
    pub angle_rad: f32,
}

/// An [`Ellipse2`] ready to measure many points (see [`Ellipse2::prepared`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PreparedEllipse {
    ellipse: Ellipse2,
    sin: f32,
    cos: f32,
}

impl PreparedEllipse {
    /// [`Ellipse2::signed_distance_mm`], millimetres: positive outside, negative inside.
    #[inline]
    pub fn signed_distance_mm(&self, p_mm: [f32; 2]) -> f32 {
        let e = &self.ellipse;
        let (s, c) = (self.sin, self.cos);
        let (dx, dy) = (p_mm[0] - e.centre_mm[0], p_mm[1] - e.centre_mm[1]);
        let (u, v) = (c * dx + s * dy, -s * dx + c * dy);
        foot_point_local(e.semi_major_mm, e.semi_minor_mm, u, v).signed_distance
    }

    /// [`Ellipse2::distance_mm`], millimetres.
    #[inline]
    pub fn distance_mm(&self, p_mm: [f32; 2]) -> f32 {
        libm::fabsf(self.signed_distance_mm(p_mm))
    }
}

impl Ellipse2 {
    /// The point at parameter `t_rad`:
    /// `centre + R(angle) (semi_major cos t, semi_minor sin t)`, millimetres.
    #[inline]
    pub fn point_at(&self, t_rad: f32) -> [f32; 2] {
        let (s, c) = crate::math::sin_cos(self.angle_rad);
        let (st, ct) = crate::math::sin_cos(t_rad);
        let (u, v) = (self.semi_major_mm * ct, self.semi_minor_mm * st);
        [
            self.centre_mm[0] + c * u - s * v,
            self.centre_mm[1] + s * u + c * v,
        ]
    }

    /// General conic coefficients `[A, B, C, D, E, F]` of
    /// `A x² + B xy + C y² + D x + E y + F = 0` (x, y in millimetres), scaled so that the
    /// left-hand side equals `(p - c)ᵀ Q (p - c) - 1` with `Q = R diag(1/a², 1/b²) Rᵀ`:
    /// negative inside, zero on, positive outside the ellipse.
    ///
    /// Far from the origin (hundreds of millimetres) these f32 coefficients cancel badly when
    /// evaluated; use [`Ellipse2::distance_mm`] to measure points.
    pub fn to_conic(&self) -> [f32; 6] {
        let (s, c) = crate::math::sin_cos(self.angle_rad);
        let ia2 = 1.0 / (self.semi_major_mm * self.semi_major_mm);
        let ib2 = 1.0 / (self.semi_minor_mm * self.semi_minor_mm);
        let a = c * c * ia2 + s * s * ib2;
        let b = 2.0 * s * c * (ia2 - ib2);
        let cc = s * s * ia2 + c * c * ib2;
        let [x0, y0] = self.centre_mm;
        [
            a,
            b,
            cc,
            -2.0 * a * x0 - b * y0,
            -b * x0 - 2.0 * cc * y0,
            a * x0 * x0 + b * x0 * y0 + cc * y0 * y0 - 1.0,
        ]
    }

    /// The ellipse of general conic coefficients `[A, B, C, D, E, F]` (any scale or sign),
    /// normalised as described on [`Ellipse2`].
    ///
    /// # Errors
    /// [`Error::NonFiniteInput`] for non-finite coefficients;
    /// [`Error::Degenerate`]`(`[`Degeneracy::NotAnEllipse`]`)` for a hyperbola, parabola,
    /// point or imaginary ellipse.
    pub fn from_conic(conic: [f32; 6]) -> Result<Self, Error> {
        if !conic.iter().all(|v| v.is_finite()) {
            return Err(Error::NonFiniteInput);
        }
        let e = conic_to_ellipse(conic)?;
        if e.is_valid() {
            Ok(e)
        } else {
            Err(Error::Degenerate(Degeneracy::NotAnEllipse))
        }
    }

    /// The foot point: the point of the ellipse nearest to `p_mm`, millimetres (approximated
    /// by [`FOOT_POINT_ITERATIONS`] iterations of a trigonometry-free solver, see
    /// [`Ellipse2::signed_distance_mm`]).
    pub fn foot_point_mm(&self, p_mm: [f32; 2]) -> [f32; 2] {
        let (s, c) = crate::math::sin_cos(self.angle_rad);
        let (dx, dy) = (p_mm[0] - self.centre_mm[0], p_mm[1] - self.centre_mm[1]);
        let (u, v) = (c * dx + s * dy, -s * dx + c * dy);
        let f = foot_point_local(self.semi_major_mm, self.semi_minor_mm, u, v);
        [
            self.centre_mm[0] + c * f.u - s * f.v,
            self.centre_mm[1] + s * f.u + c * f.v,
        ]
    }

    /// Signed orthogonal distance from `p_mm` to the ellipse, millimetres: positive outside,
    /// negative inside.
    ///
    /// The foot point is found in the ellipse's own frame, reduced to the first quadrant, by
    /// [`FOOT_POINT_ITERATIONS`] iterations of the trigonometry-free evolute method (each step
    /// approximates the ellipse locally by its circle of curvature). It is bounded, never
    /// divides by zero for `semi_major, semi_minor > 0`, and works inside, outside and at the
    /// centre. The distance is `n · (p - foot)` with `n` the outward normal at the foot, so
    /// an error `e` in the foot point changes it only by `O(e²)`; the tests hold it within
    /// 1e-5 of the semi-major axis of a dense-sampling f64 reference (aspect ratios 1 to 5).
    pub fn signed_distance_mm(&self, p_mm: [f32; 2]) -> f32 {
        self.prepared().signed_distance_mm(p_mm)
    }

    /// Orthogonal (absolute) distance from `p_mm` to the ellipse, millimetres; the absolute
    /// value of [`Ellipse2::signed_distance_mm`].
    #[inline]
    pub fn distance_mm(&self, p_mm: [f32; 2]) -> f32 {
        libm::fabsf(self.signed_distance_mm(p_mm))
    }

    /// The ellipse with the sine and cosine of its angle worked out once, for measuring many
    /// points: [`PreparedEllipse::signed_distance_mm`] equals
    /// [`Ellipse2::signed_distance_mm`] bit for bit without a sine and a cosine per point.
    #[inline]
    pub fn prepared(&self) -> PreparedEllipse {
        let (sin, cos) = crate::math::sin_cos(self.angle_rad);
        PreparedEllipse {
            ellipse: *self,
            sin,
            cos,
        }
    }

    /// Finite with both semi-axes positive.
    fn is_valid(&self) -> bool {
        self.centre_mm[0].is_finite()
            && self.centre_mm[1].is_finite()
            && self.semi_major_mm.is_finite()
            && self.semi_minor_mm.is_finite()
            && self.angle_rad.is_finite()
            && self.semi_major_mm > 0.0
            && self.semi_minor_mm > 0.0
    }

    /// Swaps the axes if needed so that `semi_major >= semi_minor` and wraps the angle into
    /// `(-pi/2, pi/2]`.
    fn normalised(self) -> Self {
        let mut e = self;
        if e.semi_minor_mm > e.semi_major_mm {
            core::mem::swap(&mut e.semi_major_mm, &mut e.semi_minor_mm);
            e.angle_rad += FRAC_PI_2;
        }
        e.angle_rad = wrap_half_turn(e.angle_rad);
        e
    }
}

/// Wraps an axis angle (defined modulo pi) into `(-pi/2, pi/2]`, for any finite angle (the
/// IEEE remainder is exact; `a - pi round(a / pi)` is not beyond about 1e7 rad).
fn wrap_half_turn(angle_rad: f32) -> f32 {
    let mut a = libm::remainderf(angle_rad, PI);
    if a <= -FRAC_PI_2 {
        a += PI;
    }
    if a > FRAC_PI_2 {
        a -= PI;
    }
    a
}

/// Fitzgibbon-Pilu-Fisher direct least-squares ellipse fit (1999) in the numerically stable
/// form of Halir & Flusser (1998), "Numerically stable direct least squares fitting of
/// ellipses".
///
/// Minimises `Σ (a x² + b xy + c y² + d x + e y + f)²` subject to `4ac - b² = 1`. The design
/// matrix is split into its quadratic part `D1 = [x², xy, y²]` and linear part
/// `D2 = [x, y, 1]`; with `S1 = D1ᵀD1`, `S2 = D1ᵀD2`, `S3 = D2ᵀD2` the linear coefficients are
/// eliminated (`a2 = T a1`, `T = -S3⁻¹ S2ᵀ`), leaving the 3x3 generalised eigenproblem
/// `(S1 + S2 T) a1 = λ C1 a1` with `C1 = [[0, 0, 2], [0, -1, 0], [2, 0, 0]]`. Its eigenvalues
/// come from a bounded real Schur decomposition of `C1⁻¹ (S1 + S2 T)`; each eigenvector is the
/// null vector of the symmetric matrix `S1 + S2 T - λ C1` (best cross product of two rows), and
/// among those with `4ac - b² > 0` the one with the least algebraic cost is taken. This can
/// only be an ellipse.
///
/// Cost: four passes over `points` (three for the centring frame, then the 15 moments up to
/// order four), a 3x3 inverse and a 3x3 Schur decomposition.
///
/// # Errors
/// [`Error::NonFiniteInput`], [`Error::TooFewPoints`] (fewer than [`MIN_POINTS`]),
/// [`Error::Degenerate`] with [`Degeneracy::Coincident`] or [`Degeneracy::Collinear`],
/// [`Degeneracy::SingularSystem`] if the linear part cannot be eliminated,
/// [`Degeneracy::NotAnEllipse`] if rounding leaves no admissible eigenvector or an imaginary
/// ellipse (degenerate point sets only), and
/// [`Error::NotConverged`]`(`[`Solver::SymmetricEigen`]`)` if the eigen-solver hits its cap
/// (the problem is a symmetric generalised eigenproblem).
pub fn fit_direct<I>(points: I) -> Result<Ellipse2, Error>
where
    I: Iterator<Item = [f32; 2]> + Clone,
{
    let frame = Frame2::new(points.clone(), MIN_POINTS)?;
    if frame.is_collinear() {
        return Err(Error::Degenerate(Degeneracy::Collinear));
    }
    let m = ConicMoments::accumulate(points, &frame);
    let (s1, s2, s3) = m.scatter_blocks();
    let s3_inv = s3
        .try_inverse()
        .ok_or(Error::Degenerate(Degeneracy::SingularSystem))?;
    let t = -(s3_inv * s2.transpose());
    let reduced = s1 + s2 * t;
    let reduced = (reduced + reduced.transpose()) * 0.5;
    // C1⁻¹ = [[0, 0, 1/2], [0, -1, 0], [1/2, 0, 0]].
    let mut k = Matrix3::<f32>::zeros();
    for j in 0..3 {
        k[(0, j)] = 0.5 * reduced[(2, j)];
        k[(1, j)] = -reduced[(1, j)];
        k[(2, j)] = 0.5 * reduced[(0, j)];
    }
    let schur = Schur::try_new(k, f32::EPSILON, EIGEN_MAX_ITER)
        .ok_or(Error::NotConverged(Solver::SymmetricEigen))?;
    let c1 = Matrix3::new(0.0, 0.0, 2.0, 0.0, -1.0, 0.0, 2.0, 0.0, 0.0);
    let mut best: Option<(f32, Vector3<f32>)> = None;
    for lam in schur.complex_eigenvalues().iter() {
        if !lam.re.is_finite() {
            continue;
        }
        let Some(a1) = null_vector3(&(reduced - c1 * lam.re)) else {
            continue;
        };
        let g = 4.0 * a1[0] * a1[2] - a1[1] * a1[1];
        let feasible = g > 0.0;
        if !feasible {
            continue;
        }
        let cost = a1.dot(&(reduced * a1)) / g;
        if best.is_none_or(|(c, _)| cost < c) {
            best = Some((cost, a1));
        }
    }
    let (_, a1) = best.ok_or(Error::Degenerate(Degeneracy::NotAnEllipse))?;
    let a2 = t * a1;
    let local = conic_to_ellipse([a1[0], a1[1], a1[2], a2[0], a2[1], a2[2]])?;
    ellipse_to_world(&frame, local)
}

/// The paper's literal conic fit (Algorithm S2): minimises `||M q||²` with `||q|| = 1` over the
/// rows `[x², xy, y², x, y, 1]`, i.e. takes the eigenvector of the smallest eigenvalue of the
/// 6x6 scatter matrix `MᵀM` (bounded symmetric eigen-decomposition), computed on centred and
/// scaled points.
///
/// The semi-axes are `sqrt(-f₀/λ₂)` and `sqrt(-f₀/λ₁)` with `λ₁ >= λ₂` the eigenvalues of
/// `[[a, b/2], [b/2, c]]`, and the centre is the zero of the conic's gradient. The paper writes
/// `f` for `f₀`; that is only right for a conic centred at the origin, so the constant of the
/// conic translated to its centre, `f₀ = f + (d x₀ + e y₀)/2`, is used. The angle is
/// `atan2(-b, c - a)/2` (the paper's `atan(b/(a - c))/2` up to the quadrant).
///
/// Cost: four passes over `points` (three for the centring frame, one for the moments) and a
/// 6x6 symmetric eigen-decomposition.
///
/// # Errors
/// As [`fit_direct`], plus [`Error::Degenerate`]`(`[`Degeneracy::NotAnEllipse`]`)` whenever
/// the best conic is a hyperbola, parabola or imaginary ellipse (which an unconstrained fit
/// can return, for example on short or noisy arcs).
pub fn fit_conic_paper<I>(points: I) -> Result<Ellipse2, Error>
where
    I: Iterator<Item = [f32; 2]> + Clone,
{
    let frame = Frame2::new(points.clone(), MIN_POINTS)?;
    if frame.is_collinear() {
        return Err(Error::Degenerate(Degeneracy::Collinear));
    }
    let m = ConicMoments::accumulate(points, &frame);
    let (s1, s2, s3) = m.scatter_blocks();
    let mut scatter = Matrix6::<f32>::zeros();
    scatter.fixed_view_mut::<3, 3>(0, 0).copy_from(&s1);
    scatter.fixed_view_mut::<3, 3>(0, 3).copy_from(&s2);
    scatter
        .fixed_view_mut::<3, 3>(3, 0)
        .copy_from(&s2.transpose());
    scatter.fixed_view_mut::<3, 3>(3, 3).copy_from(&s3);
    let eig = SymmetricEigen::try_new(scatter, f32::EPSILON, EIGEN_MAX_ITER)
        .ok_or(Error::NotConverged(Solver::SymmetricEigen))?;
    let i_min = eig.eigenvalues.imin();
    let q = eig.eigenvectors.column(i_min);
    let local = conic_to_ellipse([q[0], q[1], q[2], q[3], q[4], q[5]])?;
    ellipse_to_world(&frame, local)
}

/// Geometric ellipse fit: bounded Levenberg-Marquardt on the signed orthogonal distances, five
/// parameters (centre, semi-axes, angle), started from `initial` (for example
/// [`fit_direct`]).
///
/// Each residual is `d_i = n · (p_i - x(t_i))` with `x(t_i)` the foot point (see
/// [`Ellipse2::signed_distance_mm`]) and `n` the outward normal there; its gradient with
/// respect to the parameters is `-n · ∂x/∂β` at fixed `t_i` (the foot-point condition removes
/// the `t` term), so no per-point unknowns and no buffer are needed. Work is done in the
/// centred and scaled frame of the points.
///
/// Cost per iteration (one trial step): one pass over `points`, per point
/// [`FOOT_POINT_ITERATIONS`] foot-point iterations (two `hypot`, one division, about 30 flops
/// each) plus a 5x5 normal-equation update (20 multiply-adds), then one 5x5 Cholesky solve.
/// Four extra passes set up the centring frame (three) and evaluate `initial` (one).
///
/// Stops after `max_iter` trial steps, when the cost decrease of a step the Gauss-Newton model
/// predicted well (below 1e-4 of the cost) or the step becomes negligible, after four failed
/// trial steps in a row up to a damping of 1, or when the damping exceeds its cap, and returns
/// the best ellipse so far with its RMS orthogonal residual in millimetres (hitting the cap is
/// not an error). Only steps that lower the cost are taken; if none does (including
/// `max_iter == 0`), `initial` is returned bit for bit. On a (near) circle the angle is
/// unidentifiable and is held by the damping. Where the arc does not fix the ellipse's size (a
/// short flat arc: the cost keeps falling along a valley towards ever larger ellipses), the
/// result is a point on the valley's floor, not its far end; no damped step from it gains more
/// than 1e-4 of the cost (`refined_ellipse_is_stationary` in `tests/`).
///
/// # Errors
/// [`Error::NonFiniteInput`] (points or `initial` not finite, or a semi-axis of `initial`
/// beyond 10⁶ times the spread of the points), [`Error::TooFewPoints`] (fewer than
/// [`MIN_POINTS`]), [`Error::Degenerate`] with [`Degeneracy::Coincident`] or
/// [`Degeneracy::Collinear`], or [`Degeneracy::NotAnEllipse`] if a semi-axis of `initial` is
/// not `> 0`.
pub fn refine_geometric<I>(
    points: I,
    initial: Ellipse2,
    max_iter: u32,
) -> Result<(Ellipse2, f32), Error>
where
    I: Iterator<Item = [f32; 2]> + Clone,
{
    let finite = initial.centre_mm[0].is_finite()
        && initial.centre_mm[1].is_finite()
        && initial.semi_major_mm.is_finite()
        && initial.semi_minor_mm.is_finite()
        && initial.angle_rad.is_finite();
    if !finite {
        return Err(Error::NonFiniteInput);
    }
    if !(initial.semi_major_mm > 0.0 && initial.semi_minor_mm > 0.0) {
        return Err(Error::Degenerate(Degeneracy::NotAnEllipse));
    }
    let frame = Frame2::new(points.clone(), MIN_POINTS)?;
    if frame.is_collinear() {
        return Err(Error::Degenerate(Degeneracy::Collinear));
    }
    let c0 = frame.to_local(initial.centre_mm);
    let start = SVector::<f32, 5>::from([
        c0[0],
        c0[1],
        initial.semi_major_mm * frame.inv_scale,
        initial.semi_minor_mm * frame.inv_scale,
        initial.angle_rad,
    ]);
    let eval = |x: &SVector<f32, 5>| -> Option<NormalEquations<5>> {
        let (a, b) = (x[2], x[3]);
        let in_domain = a > 0.0 && b > 0.0 && a < MAX_LOCAL_AXIS && b < MAX_LOCAL_AXIS;
        if !in_domain || !x.iter().all(|v| v.is_finite()) {
            return None;
        }
        let (s, c) = crate::math::sin_cos(x[4]);
        let mut ne = NormalEquations::<5>::zero();
        for p in points.clone() {
            let q = frame.to_local(p);
            let (dx, dy) = (q[0] - x[0], q[1] - x[1]);
            let (u, v) = (c * dx + s * dy, -s * dx + c * dy);
            let f = foot_point_local(a, b, u, v);
            // Outward normal in the world frame.
            let (wx, wy) = (c * f.nu - s * f.nv, s * f.nu + c * f.nv);
            let j = SVector::<f32, 5>::from([
                -wx,
                -wy,
                -f.nu * (f.u / a),
                -f.nv * (f.v / b),
                f.nu * f.v - f.nv * f.u,
            ]);
            ne.add(&j, f.signed_distance);
        }
        ne.is_finite().then_some(ne)
    };
    let out = levenberg_marquardt(start, max_iter, eval).ok_or(Error::NonFiniteInput)?;
    let rms_mm = frame.rms_mm(out.cost);
    if !out.improved {
        return Ok((initial, rms_mm));
    }
    let p = out.params;
    let local = Ellipse2 {
        centre_mm: [p[0], p[1]],
        semi_major_mm: p[2],
        semi_minor_mm: p[3],
        angle_rad: p[4],
    };
    Ok((ellipse_to_world(&frame, local)?, rms_mm))
}

/// Semi-axis (in units of the RMS spread of the points) beyond which refinement rejects a step.
const MAX_LOCAL_AXIS: f32 = 1.0e6;

/// Foot point of a point on an axis-aligned, origin-centred ellipse.
#[derive(Debug, Clone, Copy)]
struct FootPoint {
    /// Foot point, ellipse frame.
    u: f32,
    /// Foot point, ellipse frame.
    v: f32,
    /// Outward unit normal at the foot point, ellipse frame.
    nu: f32,
    /// Outward unit normal at the foot point, ellipse frame.
    nv: f32,
    /// `n · (p - foot)`: positive outside.
    signed_distance: f32,
}

/// Nearest point of the ellipse `u²/a² + v²/b² = 1` to `(pu, pv)` (`a, b > 0`).
///
/// Works in the first quadrant on `(cos t, sin t) = (tx, ty)`: each iteration takes the current
/// point's centre of curvature `e` (on the evolute), moves along the ellipse by the arc that
/// subtends the same angle at `e` as the query point, and renormalises. Bounded by
/// [`FOOT_POINT_ITERATIONS`]; starts at `t = pi/4`.
fn foot_point_local(a: f32, b: f32, pu: f32, pv: f32) -> FootPoint {
    let (px, py) = (libm::fabsf(pu), libm::fabsf(pv));
    if b < FLAT_ASPECT * a {
        return foot_point_on_segment(a, b, pu, pv);
    }
    let (mut tx, mut ty) = (FRAC_1_SQRT_2, FRAC_1_SQRT_2);
    let k = a * a - b * b;
    for _ in 0..FOOT_POINT_ITERATIONS {
        let (x, y) = (a * tx, b * ty);
        let ex = k * tx * tx * tx / a;
        let ey = -k * ty * ty * ty / b;
        let r = crate::math::hypot(x - ex, y - ey);
        let (qx, qy) = (px - ex, py - ey);
        let q = crate::math::hypot(qx, qy);
        let off_evolute = q > 0.0;
        if !off_evolute {
            break;
        }
        let nx = ((qx * r / q + ex) / a).clamp(0.0, 1.0);
        let ny = ((qy * r / q + ey) / b).clamp(0.0, 1.0);
        let t = crate::math::hypot(nx, ny);
        let nonzero = t > 0.0;
        if !nonzero {
            break;
        }
        tx = nx / t;
        ty = ny / t;
    }
    let u = libm::copysignf(a * tx, pu);
    let v = libm::copysignf(b * ty, pv);
    // Gradient of u²/a² + v²/b² at the foot point, (tx/a, ty/b), times a·b: no division, so
    // it stays finite when b² underflows (a semi-minor axis below ~1e-19 mm).
    let (gu, gv) = (libm::copysignf(b * tx, pu), libm::copysignf(a * ty, pv));
    let g = crate::math::hypot(gu, gv);
    let (nu, nv) = if g > 0.0 {
        (gu / g, gv / g)
    } else {
        (1.0, 0.0)
    };
    FootPoint {
        u,
        v,
        nu,
        nv,
        signed_distance: nu * (pu - u) + nv * (pv - v),
    }
}

/// Below this ratio of semi-minor to semi-major axis the ellipse is taken for its major-axis
/// segment: the evolute iteration loses its accuracy there (its steps divide by `b`) and `b²`
/// can underflow, while the segment is within `b` of the ellipse everywhere.
const FLAT_ASPECT: f32 = 1e-3;

/// The foot point of an ellipse flatter than [`FLAT_ASPECT`], as on its segment `[-a, a]` of
/// the major axis: exact to within `b`. The normal is the segment's (along the minor axis,
/// towards the point) between the ends and radial beyond them; the sign is that of the
/// point's offset from the ellipse's own boundary (negative strictly inside it).
fn foot_point_on_segment(a: f32, b: f32, pu: f32, pv: f32) -> FootPoint {
    // (`max`/`min`, not `clamp`, which panics on NaN bounds: the kernel has no panic path.)
    let u = pu.max(-a).min(a);
    let (du, dv) = (pu - u, pv);
    let d = crate::math::hypot(du, dv);
    let (nu, nv) = if d > 0.0 {
        (du / d, dv / d)
    } else {
        (0.0, libm::copysignf(1.0, pv))
    };
    // The ellipse's half-height over u: b sqrt(1 - u²/a²), itself below b.
    let half = b * crate::math::sqrt((1.0 - (u / a) * (u / a)).max(0.0));
    FootPoint {
        u,
        v: libm::copysignf(half, pv),
        nu,
        nv,
        signed_distance: if du == 0.0 { libm::fabsf(pv) - half } else { d },
    }
}

/// Mean moments of the local points up to order four, as needed by the conic scatter matrix.
#[derive(Debug, Clone, Copy, Default)]
struct ConicMoments {
    x4: f32,
    x3y: f32,
    x2y2: f32,
    xy3: f32,
    y4: f32,
    x3: f32,
    x2y: f32,
    xy2: f32,
    y3: f32,
    x2: f32,
    xy: f32,
    y2: f32,
    x: f32,
    y: f32,
}

impl ConicMoments {
    /// One pass over `points`, in the local coordinates of `frame`.
    fn accumulate<I>(points: I, frame: &Frame2) -> Self
    where
        I: Iterator<Item = [f32; 2]>,
    {
        let mut s = ConicMoments::default();
        for p in points {
            let [x, y] = frame.to_local(p);
            let (xx, xy, yy) = (x * x, x * y, y * y);
            s.x4 += xx * xx;
            s.x3y += xx * xy;
            s.x2y2 += xx * yy;
            s.xy3 += xy * yy;
            s.y4 += yy * yy;
            s.x3 += xx * x;
            s.x2y += xx * y;
            s.xy2 += x * yy;
            s.y3 += yy * y;
            s.x2 += xx;
            s.xy += xy;
            s.y2 += yy;
            s.x += x;
            s.y += y;
        }
        let k = 1.0 / frame.count as f32;
        ConicMoments {
            x4: s.x4 * k,
            x3y: s.x3y * k,
            x2y2: s.x2y2 * k,
            xy3: s.xy3 * k,
            y4: s.y4 * k,
            x3: s.x3 * k,
            x2y: s.x2y * k,
            xy2: s.xy2 * k,
            y3: s.y3 * k,
            x2: s.x2 * k,
            xy: s.xy * k,
            y2: s.y2 * k,
            x: s.x * k,
            y: s.y * k,
        }
    }

    /// `(S1, S2, S3)` = `(D1ᵀD1, D1ᵀD2, D2ᵀD2)` / n for `D1 = [x², xy, y²]`, `D2 = [x, y, 1]`.
    fn scatter_blocks(&self) -> (Matrix3<f32>, Matrix3<f32>, Matrix3<f32>) {
        let m = self;
        let s1 = Matrix3::new(
            m.x4, m.x3y, m.x2y2, //
            m.x3y, m.x2y2, m.xy3, //
            m.x2y2, m.xy3, m.y4,
        );
        let s2 = Matrix3::new(
            m.x3, m.x2y, m.x2, //
            m.x2y, m.xy2, m.xy, //
            m.xy2, m.y3, m.y2,
        );
        let s3 = Matrix3::new(
            m.x2, m.xy, m.x, //
            m.xy, m.y2, m.y, //
            m.x, m.y, 1.0,
        );
        (s1, s2, s3)
    }
}

/// Unit null vector of a (numerically) rank-2 3x3 matrix: the longest cross product of two of
/// its rows. `None` if the matrix has rank below 2 (relative to its norm) or is not finite.
fn null_vector3(m: &Matrix3<f32>) -> Option<Vector3<f32>> {
    let r0 = m.row(0).transpose();
    let r1 = m.row(1).transpose();
    let r2 = m.row(2).transpose();
    let cands = [r0.cross(&r1), r0.cross(&r2), r1.cross(&r2)];
    let mut best = cands[0];
    for c in &cands[1..] {
        if c.norm_squared() > best.norm_squared() {
            best = *c;
        }
    }
    let n = best.norm();
    let scale = m.norm_squared();
    if !(n.is_finite() && n > f32::EPSILON * f32::EPSILON * scale) {
        return None;
    }
    Some(best / n)
}

/// Ellipse parameters of the conic `A x² + B xy + C y² + D x + E y + F = 0` (in whatever frame
/// the coefficients are given), not yet checked for finiteness.
fn conic_to_ellipse(q: [f32; 6]) -> Result<Ellipse2, Error> {
    let [mut a, mut b, mut c, d, e, f] = q;
    let disc = 4.0 * a * c - b * b;
    let elliptic = disc > f32::EPSILON * (a * a + b * b + c * c);
    if !elliptic {
        return Err(Error::Degenerate(Degeneracy::NotAnEllipse));
    }
    let x0 = (b * e - 2.0 * c * d) / disc;
    let y0 = (b * d - 2.0 * a * e) / disc;
    let mut f0 = f + 0.5 * (d * x0 + e * y0);
    if a + c < 0.0 {
        a = -a;
        b = -b;
        c = -c;
        f0 = -f0;
    }
    let real = f0 < 0.0;
    if !real {
        return Err(Error::Degenerate(Degeneracy::NotAnEllipse));
    }
    // Eigenvalues l1 >= l2 > 0 of [[a, b/2], [b/2, c]]; l2 from the determinant for accuracy.
    let l1 = 0.5 * (a + c) + crate::math::hypot(0.5 * (a - c), 0.5 * b);
    let l2 = 0.25 * disc / l1;
    let e = Ellipse2 {
        centre_mm: [x0, y0],
        semi_major_mm: crate::math::sqrt(-f0 / l2),
        semi_minor_mm: crate::math::sqrt(-f0 / l1),
        // Direction of the eigenvector of l2 (the major axis).
        angle_rad: 0.5 * libm::atan2f(-b, c - a),
    };
    Ok(e.normalised())
}

/// A local ellipse back in millimetres, checked finite and positive.
fn ellipse_to_world(frame: &Frame2, local: Ellipse2) -> Result<Ellipse2, Error> {
    let e = Ellipse2 {
        centre_mm: frame.to_world(local.centre_mm),
        semi_major_mm: local.semi_major_mm * frame.scale_mm,
        semi_minor_mm: local.semi_minor_mm * frame.scale_mm,
        angle_rad: local.angle_rad,
    }
    .normalised();
    if e.is_valid() {
        Ok(e)
    } else {
        Err(Error::Degenerate(Degeneracy::SingularSystem))
    }
}

#[cfg(test)]
mod tests {
    use super::super::circle::tests::Rng;
    use super::*;
    use std::vec::Vec;

    /// Ground truth in f64: centre, semi-axes, angle.
    #[derive(Debug, Clone, Copy)]
    struct Truth {
        c: [f64; 2],
        a: f64,
        b: f64,
        th: f64,
    }

    impl Truth {
        fn at(&self, t: f64) -> [f64; 2] {
            let (s, c) = self.th.sin_cos();
            let (u, v) = (self.a * t.cos(), self.b * t.sin());
            [self.c[0] + c * u - s * v, self.c[1] + s * u + c * v]
        }

        fn ellipse(&self) -> Ellipse2 {
            Ellipse2 {
                centre_mm: [self.c[0] as f32, self.c[1] as f32],
                semi_major_mm: self.a as f32,
                semi_minor_mm: self.b as f32,
                angle_rad: self.th as f32,
            }
            .normalised()
        }
    }

    /// `n` points at evenly spaced parameters over `span_deg` from `start_deg`, moved by
    /// isotropic Gaussian noise of `sigma_mm` per axis.
    fn sample(
        e: &Truth,
        start_deg: f64,
        span_deg: f64,
        n: usize,
        sigma_mm: f64,
        rng: &mut Rng,
    ) -> Vec<[f32; 2]> {
        let full = span_deg >= 360.0;
        (0..n)
            .map(|i| {
                let f = if full {
                    i as f64 / n as f64
                } else {
                    i as f64 / (n - 1) as f64
                };
                let p = e.at((start_deg + span_deg * f).to_radians());
                [
                    (p[0] + sigma_mm * rng.gauss()) as f32,
                    (p[1] + sigma_mm * rng.gauss()) as f32,
                ]
            })
            .collect()
    }

    /// Axis angle difference modulo pi, in [0, pi/2].
    fn angle_diff(a: f64, b: f64) -> f64 {
        let d = (a - b).rem_euclid(std::f64::consts::PI);
        d.min(std::f64::consts::PI - d)
    }

    /// (centre error, max semi-axis error, angle error modulo pi) in mm, mm, rad.
    fn errs(e: &Ellipse2, t: &Truth) -> (f64, f64, f64) {
        let dc = ((e.centre_mm[0] as f64 - t.c[0]).powi(2)
            + (e.centre_mm[1] as f64 - t.c[1]).powi(2))
        .sqrt();
        let da = (e.semi_major_mm as f64 - t.a.max(t.b)).abs();
        let db = (e.semi_minor_mm as f64 - t.a.min(t.b)).abs();
        let dth = angle_diff(e.angle_rad as f64, t.th);
        (dc, da.max(db), dth)
    }

    fn check_normalised(e: &Ellipse2) {
        assert!(
            e.semi_major_mm >= e.semi_minor_mm && e.semi_minor_mm > 0.0,
            "{e:?}"
        );
        assert!(
            e.angle_rad > -FRAC_PI_2 && e.angle_rad <= FRAC_PI_2,
            "{e:?}"
        );
    }

    const FAR: [f64; 2] = [300.0, -250.0];

    /// Reference distance: dense sampling in f64, then a local golden-section polish.
    fn brute_distance(t: &Truth, p: [f64; 2]) -> f64 {
        let d = |s: f64| {
            let q = t.at(s);
            ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2)).sqrt()
        };
        let n = 20_000;
        let step = 2.0 * std::f64::consts::PI / n as f64;
        let (mut best, mut bt) = (f64::INFINITY, 0.0);
        for i in 0..n {
            let s = i as f64 * step;
            if d(s) < best {
                best = d(s);
                bt = s;
            }
        }
        let (mut lo, mut hi) = (bt - step, bt + step);
        for _ in 0..100 {
            let m1 = lo + (hi - lo) * 0.382;
            let m2 = lo + (hi - lo) * 0.618;
            if d(m1) < d(m2) {
                hi = m2;
            } else {
                lo = m1;
            }
        }
        d(0.5 * (lo + hi))
    }

    #[test]
    fn distance_matches_dense_reference() {
        let mut worst = 0.0f64;
        // The last case is not normalised (first axis shorter): distance_mm must not care.
        for (a, b) in [
            (30.0, 8.0),
            (20.0, 18.0),
            (15.0, 15.0),
            (25.0, 5.0),
            (8.0, 30.0),
        ] {
            let t = Truth {
                c: FAR,
                a,
                b,
                th: 0.7,
            };
            let e = Ellipse2 {
                centre_mm: [FAR[0] as f32, FAR[1] as f32],
                semi_major_mm: a as f32,
                semi_minor_mm: b as f32,
                angle_rad: 0.7,
            };
            let big = a.max(b);
            let mut rng = Rng::new(99);
            for _ in 0..400 {
                // Points from the centre out to twice the major axis.
                let ang = 2.0 * std::f64::consts::PI * rng.uniform();
                let rad = 2.0 * big * rng.uniform();
                let p = [FAR[0] + rad * ang.cos(), FAR[1] + rad * ang.sin()];
                let pf = [p[0] as f32, p[1] as f32];
                let want = brute_distance(&t, [pf[0] as f64, pf[1] as f64]);
                let got = e.distance_mm(pf) as f64;
                let err = (got - want).abs();
                worst = worst.max(err / big);
                // 1e-5 of the semi-major axis plus f32 rounding at 400 mm.
                assert!(err < 1e-5 * big + 1e-4, "{a}x{b} at {p:?}: {got} vs {want}");
                // Sign: negative inside.
                let (s, c) = (0.7f64).sin_cos();
                let (dx, dy) = (pf[0] as f64 - FAR[0], pf[1] as f64 - FAR[1]);
                let (u, v) = (c * dx + s * dy, -s * dx + c * dy);
                let inside = (u / a).powi(2) + (v / b).powi(2) < 1.0;
                if want > 1e-3 {
                    assert_eq!(e.signed_distance_mm(pf) < 0.0, inside);
                }
            }
        }
        println!("distance_mm worst error {worst:.2e} x semi-major");
    }

    /// An ellipse flattened to a segment (semi-minor axis down to a subnormal, where b²
    /// underflows): the distance stays finite and at most the distance to the centre plus
    /// the semi-major axis, and at least the distance to the segment [-a, a] minus 1e-3 mm.
    /// (Found by the `fit_ellipse` fuzzer: `corpus/fit_ellipse/regression_distance_axis_1e-38`.)
    #[test]
    fn distance_to_a_flattened_ellipse_is_finite() {
        for b in [1e-2f32, 1e-10, 1e-19, 1e-25, 1e-38, 1e-44] {
            let e = Ellipse2 {
                centre_mm: [3.0, -2.0],
                semi_major_mm: 10.0,
                semi_minor_mm: b,
                angle_rad: 0.4,
            };
            let (s, c) = libm::sincosf(0.4);
            for (u, v) in [
                (0.0, 0.0),
                (5.0, 0.5),
                (-12.0, 3.0),
                (0.0, -7.0),
                (10.0, 0.0),
            ] {
                let p = [3.0 + c * u - s * v, -2.0 + s * u + c * v];
                let d = e.signed_distance_mm(p);
                let segment = libm::hypotf((libm::fabsf(u) - 10.0).max(0.0), v);
                assert!(d.is_finite(), "b {b:e} at ({u}, {v}): {d}");
                assert!(
                    libm::fabsf(d) <= libm::hypotf(u, v) + 10.0 + 1e-3
                        && libm::fabsf(d) >= segment - b - 1e-3,
                    "b {b:e} at ({u}, {v}): {d} vs segment {segment}"
                );
            }
        }
    }

    /// Noiseless full ellipses 390 mm from the origin, several orientations: both algebraic
    /// fits and the refinement are exact to f32 precision (f32 spacing there is 3e-5 mm).
    #[test]
    fn exact_rotated_ellipses_far_from_origin() {
        let mut worst = (0.0f64, 0.0f64, 0.0f64);
        for th in [-1.5, -0.8, 0.0, 0.3, 1.2, FRAC_PI_2 as f64, 2.9] {
            let t = Truth {
                c: FAR,
                a: 25.0,
                b: 12.0,
                th,
            };
            let mut rng = Rng::new(1);
            let pts = sample(&t, 5.0, 360.0, 80, 0.0, &mut rng);
            let it = || pts.iter().copied();
            let direct = fit_direct(it()).unwrap();
            let paper = fit_conic_paper(it()).unwrap();
            let (geo, rms) = refine_geometric(it(), direct, 20).unwrap();
            for (name, e) in [("direct", direct), ("paper", paper), ("geo", geo)] {
                check_normalised(&e);
                let (dc, da, dth) = errs(&e, &t);
                worst = (worst.0.max(dc), worst.1.max(da), worst.2.max(dth));
                assert!(
                    dc < 1e-3 && da < 1e-3 && dth < 1e-4,
                    "{name} th={th}: {e:?}"
                );
            }
            assert!(rms < 1e-3, "rms {rms}");
        }
        println!(
            "exact ellipses: worst centre {:.2e} mm, axis {:.2e} mm, angle {:.2e} rad",
            worst.0, worst.1, worst.2
        );
    }

    #[test]
    fn exactly_five_points() {
        let t = Truth {
            c: FAR,
            a: 20.0,
            b: 9.0,
            th: 0.4,
        };
        let pts: Vec<[f32; 2]> = [0.1, 1.3, 2.2, 3.9, 5.0]
            .iter()
            .map(|&s| {
                let p = t.at(s);
                [p[0] as f32, p[1] as f32]
            })
            .collect();
        for e in [
            fit_direct(pts.iter().copied()).unwrap(),
            fit_conic_paper(pts.iter().copied()).unwrap(),
        ] {
            let (dc, da, dth) = errs(&e, &t);
            println!("five points: centre {dc:.2e} mm, axis {da:.2e} mm, angle {dth:.2e} rad");
            assert!(dc < 5e-4 && da < 5e-4 && dth < 5e-5, "{e:?}");
        }
    }

    /// A circle and a nearly circular ellipse: the angle is meaningless and only the centre and
    /// semi-axes are checked, but the result must be a valid normalised ellipse.
    #[test]
    fn near_circular() {
        for (a, b) in [(15.0, 15.0), (15.0, 14.999), (15.0, 14.9)] {
            let t = Truth {
                c: FAR,
                a,
                b,
                th: 0.9,
            };
            let mut rng = Rng::new(2);
            let pts = sample(&t, 0.0, 360.0, 60, 0.0, &mut rng);
            let it = || pts.iter().copied();
            let direct = fit_direct(it()).unwrap();
            let (geo, _) = refine_geometric(it(), direct, 20).unwrap();
            for e in [direct, fit_conic_paper(it()).unwrap(), geo] {
                check_normalised(&e);
                let (dc, da, _) = errs(&e, &t);
                assert!(dc < 1e-3 && da < 1e-3, "{a}x{b}: {e:?}");
            }
            // With 0.1 mm of ellipticity the angle is still determined.
            if a - b >= 0.1 {
                assert!(angle_diff(direct.angle_rad as f64, 0.9) < 0.01);
            }
        }
    }

    /// Monte Carlo on arcs (a spoon hides part of the contour): the direct fit is biased
    /// (it shrinks the ellipse and drifts the centre), the geometric refinement started from it
    /// is not, and is far more accurate.
    #[test]
    fn arcs_refinement_beats_direct() {
        const TRIALS: usize = 200;
        let t = Truth {
            c: FAR,
            a: 22.0,
            b: 12.0,
            th: 0.35,
        };
        // (arc, noise, refined mean centre error bound, refined mean axis error bound), mm.
        // A 120-degree arc leaves five parameters poorly determined even for the optimal
        // (geometric) fit: its errors are variance, not bias.
        for (span, sigma, ce_max, ax_max) in [(120.0, 0.3, 4.0, 3.5), (200.0, 0.5, 0.75, 0.75)] {
            let mut rng = Rng::new(21 + span as u64);
            let (mut ce_d, mut ax_d, mut ce_g, mut ax_g) = (0.0, 0.0, 0.0, 0.0);
            let mut bias_minor_d = 0.0;
            let mut bias_minor_g = 0.0;
            for _ in 0..TRIALS {
                let start = 360.0 * rng.uniform();
                let pts = sample(&t, start, span, 60, sigma, &mut rng);
                let it = || pts.iter().copied();
                let d = fit_direct(it()).unwrap();
                let (g, rms) = refine_geometric(it(), d, 50).unwrap();
                assert!(rms < 2.0 * sigma as f32, "rms {rms}");
                let (c, a, _) = errs(&d, &t);
                ce_d += c;
                ax_d += a;
                bias_minor_d += d.semi_minor_mm as f64 - t.b;
                let (c, a, _) = errs(&g, &t);
                ce_g += c;
                ax_g += a;
                bias_minor_g += g.semi_minor_mm as f64 - t.b;
            }
            let k = 1.0 / TRIALS as f64;
            let (ce_d, ax_d, ce_g, ax_g) = (ce_d * k, ax_d * k, ce_g * k, ax_g * k);
            let (bias_minor_d, bias_minor_g) = (bias_minor_d * k, bias_minor_g * k);
            println!(
                "ellipse arc {span} deg, sigma {sigma} mm: mean centre err direct {ce_d:.3} \
                 refined {ce_g:.3} mm, mean worst-axis err direct {ax_d:.3} refined {ax_g:.3} mm, \
                 minor-axis bias direct {bias_minor_d:.3} refined {bias_minor_g:.3} mm"
            );
            assert!(ce_g < ce_max && ax_g < ax_max, "refined {ce_g} {ax_g}");
            assert!(
                ce_g < 0.8 * ce_d && ax_g < 0.8 * ax_d,
                "{ce_g} vs {ce_d}, {ax_g} vs {ax_d}"
            );
            assert!(
                bias_minor_d < -0.1,
                "direct fit should shrink the ellipse: {bias_minor_d}"
            );
            assert!(
                bias_minor_g.abs() < 0.3 * bias_minor_d.abs(),
                "{bias_minor_g}"
            );
        }
    }

    #[test]
    fn noisy_full_ellipse() {
        let t = Truth {
            c: FAR,
            a: 24.0,
            b: 10.0,
            th: -0.6,
        };
        let mut rng = Rng::new(4);
        let pts = sample(&t, 0.0, 360.0, 400, 0.2, &mut rng);
        let it = || pts.iter().copied();
        let direct = fit_direct(it()).unwrap();
        let (geo, rms) = refine_geometric(it(), direct, 50).unwrap();
        for (name, e) in [
            ("direct", direct),
            ("paper", fit_conic_paper(it()).unwrap()),
            ("geo", geo),
        ] {
            let (dc, da, dth) = errs(&e, &t);
            println!(
                "noisy full ellipse {name}: centre {dc:.3} mm, axis {da:.3} mm, angle {dth:.4} rad"
            );
            assert!(dc < 0.05 && da < 0.1 && dth < 0.01, "{name}: {e:?}");
        }
        // Isotropic noise 0.2 mm per axis is 0.2 mm along the normal.
        assert!((rms - 0.2).abs() < 0.03, "rms {rms}");
    }

    #[test]
    fn too_few_points() {
        let t = Truth {
            c: FAR,
            a: 20.0,
            b: 9.0,
            th: 0.4,
        };
        let mut rng = Rng::new(6);
        let pts = sample(&t, 0.0, 360.0, 4, 0.0, &mut rng);
        let want = Err(Error::TooFewPoints { needed: 5, got: 4 });
        assert_eq!(fit_direct(pts.iter().copied()), want);
        assert_eq!(fit_conic_paper(pts.iter().copied()), want);
        assert_eq!(
            refine_geometric(pts.iter().copied(), t.ellipse(), 5).map(|r| r.0),
            want
        );
    }

    #[test]
    fn collinear_points() {
        let pts: Vec<[f32; 2]> = (0..30)
            .map(|i| {
                let s = i as f64 * 0.9 - 10.0;
                [(300.0 + 0.6 * s) as f32, (-250.0 - 0.8 * s) as f32]
            })
            .collect();
        let want = Err(Error::Degenerate(Degeneracy::Collinear));
        assert_eq!(fit_direct(pts.iter().copied()), want);
        assert_eq!(fit_conic_paper(pts.iter().copied()), want);
        let e = Truth {
            c: FAR,
            a: 20.0,
            b: 9.0,
            th: 0.4,
        }
        .ellipse();
        assert_eq!(
            refine_geometric(pts.iter().copied(), e, 5).map(|r| r.0),
            want
        );
    }

    #[test]
    fn coincident_points() {
        let pts = [[300.0f32, -250.0]; 12];
        let want = Err(Error::Degenerate(Degeneracy::Coincident));
        assert_eq!(fit_direct(pts.iter().copied()), want);
        assert_eq!(fit_conic_paper(pts.iter().copied()), want);
    }

    #[test]
    fn non_finite_input() {
        let t = Truth {
            c: FAR,
            a: 20.0,
            b: 9.0,
            th: 0.4,
        };
        let mut rng = Rng::new(8);
        let mut pts = sample(&t, 0.0, 360.0, 20, 0.0, &mut rng);
        for bad in [f32::NAN, f32::INFINITY] {
            pts[7][0] = bad;
            assert_eq!(fit_direct(pts.iter().copied()), Err(Error::NonFiniteInput));
            assert_eq!(
                fit_conic_paper(pts.iter().copied()),
                Err(Error::NonFiniteInput)
            );
            assert_eq!(
                refine_geometric(pts.iter().copied(), t.ellipse(), 5).map(|r| r.0),
                Err(Error::NonFiniteInput)
            );
        }
        let pts = sample(&t, 0.0, 360.0, 20, 0.0, &mut rng);
        let mut e = t.ellipse();
        e.angle_rad = f32::NAN;
        assert_eq!(
            refine_geometric(pts.iter().copied(), e, 5).map(|r| r.0),
            Err(Error::NonFiniteInput)
        );
        let mut e = t.ellipse();
        e.semi_minor_mm = 0.0;
        assert_eq!(
            refine_geometric(pts.iter().copied(), e, 5).map(|r| r.0),
            Err(Error::Degenerate(Degeneracy::NotAnEllipse))
        );
        assert_eq!(
            Ellipse2::from_conic([1.0, 0.0, 1.0, 0.0, 0.0, f32::NAN]),
            Err(Error::NonFiniteInput)
        );
    }

    /// Points on one branch of a hyperbola: the paper's unconstrained fit finds the hyperbola
    /// and reports it; the direct fit still returns an ellipse (its only possible output).
    #[test]
    fn hyperbola_is_not_an_ellipse() {
        // x²/a² - y²/b² = 1, right branch, rotated by 0.3 rad and moved far from the origin.
        let (a, b, th) = (8.0f64, 5.0f64, 0.3f64);
        let (s, c) = th.sin_cos();
        let pts: Vec<[f32; 2]> = (0..40)
            .map(|i| {
                let u = -1.5 + 3.0 * i as f64 / 39.0;
                let (x, y) = (a * u.cosh(), b * u.sinh());
                [
                    (FAR[0] + c * x - s * y) as f32,
                    (FAR[1] + s * x + c * y) as f32,
                ]
            })
            .collect();
        assert_eq!(
            fit_conic_paper(pts.iter().copied()),
            Err(Error::Degenerate(Degeneracy::NotAnEllipse))
        );
        let e = fit_direct(pts.iter().copied()).unwrap();
        check_normalised(&e);
        let k = e.to_conic();
        assert!(4.0 * k[0] * k[2] - k[1] * k[1] > 0.0);
        assert_eq!(
            Ellipse2::from_conic([1.0 / 64.0, 0.0, -1.0 / 25.0, 0.0, 0.0, -1.0]),
            Err(Error::Degenerate(Degeneracy::NotAnEllipse))
        );
        // An imaginary ellipse (x² + y² + 1 = 0) is not one either.
        assert_eq!(
            Ellipse2::from_conic([1.0, 0.0, 1.0, 0.0, 0.0, 1.0]),
            Err(Error::Degenerate(Degeneracy::NotAnEllipse))
        );
    }

    #[test]
    fn refine_improves_perturbed_start() {
        let t = Truth {
            c: FAR,
            a: 22.0,
            b: 11.0,
            th: 0.5,
        };
        let mut rng = Rng::new(10);
        // Noiseless 220-degree arc; start 2.5 mm, 3 mm, 0.25 rad off.
        let pts = sample(&t, 40.0, 220.0, 60, 0.0, &mut rng);
        let start = Ellipse2 {
            centre_mm: [302.0, -251.5],
            semi_major_mm: 25.0,
            semi_minor_mm: 9.0,
            angle_rad: 0.75,
        };
        let (_, rms0) = refine_geometric(pts.iter().copied(), start, 0).unwrap();
        let (e, rms) = refine_geometric(pts.iter().copied(), start, 100).unwrap();
        let (dc, da, dth) = errs(&e, &t);
        println!(
            "ellipse refine from perturbed start: rms {rms0:.3} -> {rms:.2e} mm; centre {dc:.2e} mm, \
             axis {da:.2e} mm, angle {dth:.2e} rad"
        );
        check_normalised(&e);
        assert!(rms0 > 1.0 && rms < 1e-3, "{rms0} -> {rms}");
        assert!(dc < 1e-3 && da < 1e-3 && dth < 1e-4, "{e:?}");
    }

    #[test]
    fn refine_never_worsens() {
        let t = Truth {
            c: FAR,
            a: 22.0,
            b: 11.0,
            th: 0.5,
        };
        let mut rng = Rng::new(12);
        let pts = sample(&t, 0.0, 150.0, 50, 0.4, &mut rng);
        let d = fit_direct(pts.iter().copied()).unwrap();
        let (e0, rms0) = refine_geometric(pts.iter().copied(), d, 0).unwrap();
        assert_eq!(e0, d);
        let (e1, rms1) = refine_geometric(pts.iter().copied(), d, 100).unwrap();
        assert!(rms1 < rms0, "{rms1} vs {rms0}");
        // From the optimum nothing better is found; the result is the start or no worse.
        let (_, rms2) = refine_geometric(pts.iter().copied(), e1, 100).unwrap();
        assert!(rms2 <= rms1 * (1.0 + 1e-5), "{rms2} > {rms1}");
        // The RMS agrees with distance_mm.
        let n = pts.len() as f32;
        let direct_rms = (pts.iter().map(|&p| e1.distance_mm(p).powi(2)).sum::<f32>() / n).sqrt();
        assert!(
            (direct_rms - rms1).abs() < 1e-3 * rms1,
            "{direct_rms} vs {rms1}"
        );
    }

    #[test]
    fn conic_round_trip_and_point_at() {
        let t = Truth {
            c: FAR,
            a: 18.0,
            b: 7.0,
            th: -1.1,
        };
        let e = t.ellipse();
        check_normalised(&e);
        let back = Ellipse2::from_conic(e.to_conic()).unwrap();
        // The coefficients at 390 mm from the origin lose f32 digits: 0.05 mm.
        let (dc, da, dth) = errs(&back, &t);
        assert!(dc < 0.05 && da < 0.05 && dth < 1e-3, "{back:?}");
        // Near the origin the round trip is tight.
        let near = Truth {
            c: [3.0, -2.0],
            ..t
        };
        let back = Ellipse2::from_conic(near.ellipse().to_conic()).unwrap();
        let (dc, da, dth) = errs(&back, &near);
        assert!(dc < 1e-4 && da < 1e-4 && dth < 1e-5, "{back:?}");
        let k = near.ellipse().to_conic();
        for i in 0..12 {
            let p = e.point_at(i as f32 * 0.5);
            assert!(e.distance_mm(p) < 1e-4, "{p:?}");
            let q = near.ellipse().point_at(i as f32 * 0.5);
            let (x, y) = (q[0], q[1]);
            let val = k[0] * x * x + k[1] * x * y + k[2] * y * y + k[3] * x + k[4] * y + k[5];
            assert!(val.abs() < 1e-5, "{val}");
        }
        // Inside is negative, outside positive.
        let [x, y] = near.ellipse().centre_mm;
        assert!(k[0] * x * x + k[1] * x * y + k[2] * y * y + k[3] * x + k[4] * y + k[5] < 0.0);
        assert!((e.signed_distance_mm(e.centre_mm) + 7.0).abs() < 1e-4);
    }

    #[test]
    fn normalisation_wraps_and_swaps() {
        let e = Ellipse2 {
            centre_mm: [0.0, 0.0],
            semi_major_mm: 5.0,
            semi_minor_mm: 9.0,
            angle_rad: 3.0,
        }
        .normalised();
        assert_eq!((e.semi_major_mm, e.semi_minor_mm), (9.0, 5.0));
        assert!(
            (e.angle_rad as f64 - (3.0 + std::f64::consts::FRAC_PI_2 - std::f64::consts::PI)).abs()
                < 1e-6
        );
        for a in [-10.0f32, -FRAC_PI_2, FRAC_PI_2, PI, 7.5] {
            let w = wrap_half_turn(a);
            assert!(w > -FRAC_PI_2 && w <= FRAC_PI_2, "{a} -> {w}");
            assert!(angle_diff(w as f64, a as f64) < 1e-5);
        }
        // Found by the `fit_ellipse` fuzz target: a refinement started at 2^31 rad returned
        // that angle unwrapped.
        for a in [2147483648.0f32, -3.0e9, 1.0e30, -f32::MAX, 16_777_217.0] {
            let w = wrap_half_turn(a);
            assert!(w > -FRAC_PI_2 && w <= FRAC_PI_2, "{a} -> {w}");
        }
    }

    /// Arbitrary small point sets (random, duplicated, nearly collinear, huge spreads): every
    /// fit returns a finite, normalised ellipse or a typed error, and never panics.
    #[test]
    fn arbitrary_point_sets_give_ellipse_or_error() {
        let mut rng = Rng::new(1234);
        let mut oks = 0;
        for case in 0..3000 {
            let n = 5 + (rng.next_u64() % 12) as usize;
            let spread = [1e-3, 1.0, 30.0, 1e4][case % 4];
            let mut pts: Vec<[f32; 2]> = (0..n)
                .map(|_| {
                    [
                        (300.0 + spread * (rng.uniform() - 0.5)) as f32,
                        (-250.0 + spread * (rng.uniform() - 0.5) * [1.0, 1e-4][case % 2]) as f32,
                    ]
                })
                .collect();
            if case % 7 == 0 {
                let p = pts[0];
                pts[1] = p;
                pts[2] = p;
            }
            let it = || pts.iter().copied();
            for r in [fit_direct(it()), fit_conic_paper(it())] {
                match r {
                    Ok(e) => {
                        oks += 1;
                        check_normalised(&e);
                        assert!(e.is_valid(), "{e:?}");
                        let (g, rms) = refine_geometric(it(), e, 30).unwrap();
                        check_normalised(&g);
                        assert!(g.is_valid() && rms.is_finite(), "{g:?}");
                    }
                    Err(Error::Degenerate(_)) | Err(Error::NotConverged(_)) => {}
                    Err(other) => panic!("unexpected {other:?}"),
                }
            }
        }
        assert!(oks > 1000, "{oks}");
    }
}
