//! Circle fits in the plane of the mouth (open mouth, the paper's Algorithm S3).
//!
//! Three fits, from literal to careful:
//!
//! * [`fit_kasa`]: the paper's algebraic fit `x² + y² + D x + E y + F = 0` by linear least
//!   squares, radius `|r|`. Cheap, but biased towards small radii on arcs (a spoon hides part of
//!   the contour, so arcs are the normal case).
//! * [`fit_hyper`]: the "Hyper" fit of Al-Sharadqah & Chernov (2009), an algebraic fit whose
//!   constraint removes the essential bias; it stays accurate on arcs.
//! * [`refine_geometric`]: bounded Levenberg-Marquardt on the orthogonal distances
//!   `|p - c| - r`, started from either algebraic fit.
//!
//! Every fit centres the points on their mean and scales them by their RMS distance from it
//! before accumulating moments (see `Frame2`); the result is scaled back to millimetres.
//!
//! This module also holds the crate-private pieces the ellipse fits share with it: the
//! centring frame (`Frame2`) and the bounded Levenberg-Marquardt driver
//! (`levenberg_marquardt`).

use nalgebra::{Cholesky, Matrix3, Matrix4, SMatrix, SVector, Schur, Vector3};

use crate::error::{Degeneracy, Error, Solver};

/// Fewest points any circle fit accepts.
pub const MIN_POINTS: u32 = 3;

/// A circle in the plane of the mouth.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Circle2 {
    /// Centre, millimetres (plane coordinates).
    pub centre_mm: [f32; 2],
    /// Radius, millimetres (> 0 for every circle a fit returns).
    pub radius_mm: f32,
}

impl Circle2 {
    /// The point at parameter `t_rad`: `centre + r (cos t, sin t)`, millimetres.
    #[inline]
    pub fn point_at(&self, t_rad: f32) -> [f32; 2] {
        let (s, c) = crate::math::sin_cos(t_rad);
        [
            self.centre_mm[0] + self.radius_mm * c,
            self.centre_mm[1] + self.radius_mm * s,
        ]
    }

    /// Signed orthogonal distance from `p_mm` to the circle, millimetres: `|p - c| - r`,
    /// positive outside, negative inside. Exact (no iteration).
    #[inline]
    pub fn signed_distance_mm(&self, p_mm: [f32; 2]) -> f32 {
        crate::math::hypot(p_mm[0] - self.centre_mm[0], p_mm[1] - self.centre_mm[1])
            - self.radius_mm
    }

    /// Orthogonal (absolute) distance from `p_mm` to the circle, millimetres:
    /// `| |p - c| - r |`. Exact (no iteration).
    #[inline]
    pub fn distance_mm(&self, p_mm: [f32; 2]) -> f32 {
        libm::fabsf(self.signed_distance_mm(p_mm))
    }
}

/// Algebraic circle fit, the paper's literal style (Kasa): minimises
/// `sum (x² + y² + D x + E y + F)²` by the 3x3 normal equations, then
/// `c = (-D/2, -E/2)`, `r = sqrt(|D²/4 + E²/4 - F|)`.
///
/// Exact on noiseless points; on noisy arcs it underestimates the radius and pulls the centre
/// towards the arc (see the tests for numbers). Prefer [`fit_hyper`].
///
/// Cost: four passes over `points` (three for the centring frame, one for the moments), no
/// iteration.
///
/// # Errors
/// [`Error::NonFiniteInput`], [`Error::TooFewPoints`] (fewer than [`MIN_POINTS`]),
/// [`Error::Degenerate`] with [`Degeneracy::Coincident`] or [`Degeneracy::Collinear`], or
/// [`Degeneracy::SingularSystem`] if the normal equations cannot be solved.
pub fn fit_kasa<I>(points: I) -> Result<Circle2, Error>
where
    I: Iterator<Item = [f32; 2]> + Clone,
{
    let frame = Frame2::new(points.clone(), MIN_POINTS)?;
    if frame.is_collinear() {
        return Err(Error::Degenerate(Degeneracy::Collinear));
    }
    let m = CircleMoments::accumulate(points, &frame);
    // Rows [x, y, 1], target -(x² + y²); mean-normalised normal equations.
    let ata = Matrix3::new(
        m.xx, m.xy, m.x, //
        m.xy, m.yy, m.y, //
        m.x, m.y, 1.0,
    );
    let atb = Vector3::new(-m.xz, -m.yz, -m.z);
    let chol = Cholesky::new(ata).ok_or(Error::Degenerate(Degeneracy::SingularSystem))?;
    let sol = chol.solve(&atb);
    let (d, e, f) = (sol[0], sol[1], sol[2]);
    let centre = [-0.5 * d, -0.5 * e];
    let r = crate::math::sqrt(libm::fabsf(0.25 * (d * d + e * e) - f));
    frame.circle_to_world(centre, r)
}

/// "Hyper" algebraic circle fit of Al-Sharadqah & Chernov (2009), "Error analysis for circle
/// fitting algorithms", Electron. J. Statist. 3, 886-911.
///
/// Minimises `Aᵀ M A` subject to `Aᵀ N A = 1` for the circle `A₀ z + A₁ x + A₂ y + A₃ = 0`
/// (`z = x² + y²`), with `M` the moment matrix of `[z, x, y, 1]` and `N = 2 N_Taubin - N_Pratt`,
/// which on centred points is `[[8 z̄, 0, 0, 2], [0, 1, 0, 0], [0, 0, 1, 0], [2, 0, 0, 0]]`.
/// The solution is the generalised eigenvector of `(M, N)` with the smallest positive eigenvalue
/// `η` (the one with `Aᵀ N A > 0`). `η` comes from a bounded real Schur decomposition of the 4x4
/// matrix `N⁻¹ M`; the centre then follows in closed form from the 2x2 system
/// `(Mxx - η) B + Mxy C = -Mxz`, `Mxy B + (Myy - η) C = -Myz` (with `A₀ = 1`), and
/// `r² = |c|² + z̄ - 2 η`. For noiseless points `η = 0` and the fit is exact; the fit has no
/// essential bias, so it stays accurate on arcs where [`fit_kasa`] is biased.
///
/// Cost: four passes over `points` (three for the centring frame, one for the moments) plus a
/// 4x4 Schur decomposition.
///
/// # Errors
/// [`Error::NonFiniteInput`], [`Error::TooFewPoints`] (fewer than [`MIN_POINTS`]),
/// [`Error::Degenerate`] with [`Degeneracy::Coincident`] or [`Degeneracy::Collinear`] (also for
/// points so close to a line that the radius is beyond 10⁶ times their spread),
/// [`Degeneracy::SingularSystem`] if no admissible eigenvalue exists, and
/// [`Error::NotConverged`]`(`[`Solver::SymmetricEigen`]`)` if the eigen-solver hits its cap
/// (the Hyper problem is a symmetric generalised eigenproblem).
pub fn fit_hyper<I>(points: I) -> Result<Circle2, Error>
where
    I: Iterator<Item = [f32; 2]> + Clone,
{
    let frame = Frame2::new(points.clone(), MIN_POINTS)?;
    if frame.is_collinear() {
        return Err(Error::Degenerate(Degeneracy::Collinear));
    }
    let m = CircleMoments::accumulate(points, &frame);
    let mz = m.xx + m.yy;
    // Moment matrix of [z, x, y, 1] (means). The local points are centred, so x̄ = ȳ ≈ 0.
    let mm = Matrix4::new(
        m.zz, m.xz, m.yz, m.z, //
        m.xz, m.xx, m.xy, m.x, //
        m.yz, m.xy, m.yy, m.y, //
        m.z, m.x, m.y, 1.0,
    );
    // N⁻¹ for the centred Hyper constraint: [[0,0,0,1/2],[0,1,0,0],[0,0,1,0],[1/2,0,0,-2 z̄]].
    let mut k = Matrix4::<f32>::zeros();
    for j in 0..4 {
        k[(0, j)] = 0.5 * mm[(3, j)];
        k[(1, j)] = mm[(1, j)];
        k[(2, j)] = mm[(2, j)];
        k[(3, j)] = 0.5 * mm[(0, j)] - 2.0 * mz * mm[(3, j)];
    }
    let schur = Schur::try_new(k, f32::EPSILON, EIGEN_MAX_ITER)
        .ok_or(Error::NotConverged(Solver::SymmetricEigen))?;
    let eig = schur.complex_eigenvalues();

    let cov_xy = m.xx * m.yy - m.xy * m.xy;
    let mut best: Option<(f32, [f32; 2], f32)> = None;
    for lam in eig.iter() {
        let eta = lam.re;
        if !eta.is_finite() || libm::fabsf(lam.im) > 1.0e-3 * (1.0 + libm::fabsf(eta)) {
            continue;
        }
        let det = eta * eta - eta * mz + cov_xy;
        let solvable = libm::fabsf(det) > f32::MIN_POSITIVE;
        if !solvable {
            continue;
        }
        let cx = (m.xz * (m.yy - eta) - m.yz * m.xy) / (2.0 * det);
        let cy = (m.yz * (m.xx - eta) - m.xz * m.xy) / (2.0 * det);
        let c2 = cx * cx + cy * cy;
        // Aᵀ N A / 4 for A = (1, -2 cx, -2 cy, 2η - z̄): must be positive.
        let constraint = mz + c2 + 2.0 * eta;
        let r2 = c2 + mz - 2.0 * eta;
        let admissible = constraint > 0.0 && r2 > 0.0 && r2.is_finite();
        if !admissible {
            continue;
        }
        if best.is_none_or(|(e, _, _)| eta < e) {
            best = Some((eta, [cx, cy], crate::math::sqrt(r2)));
        }
    }
    let (_, centre, r) = best.ok_or(Error::Degenerate(Degeneracy::SingularSystem))?;
    let bounded = r < MAX_LOCAL_RADIUS;
    if !bounded {
        return Err(Error::Degenerate(Degeneracy::Collinear));
    }
    frame.circle_to_world(centre, r)
}

/// Geometric circle fit: bounded Levenberg-Marquardt on the orthogonal distances
/// `d_i = |p_i - c| - r`, three parameters (centre, radius), started from `initial` (for
/// example [`fit_hyper`]).
///
/// Returns the refined circle and the RMS orthogonal residual in millimetres. Each iteration is
/// one trial step and costs at most one pass over `points` (per point: one `hypot`, a 3x3
/// normal-equation update, about 15 multiply-adds) plus a 3x3 Cholesky solve; four extra
/// passes set up the centring frame (three) and evaluate `initial` (one). Stops after
/// `max_iter` trial steps, when the cost decrease of a step its Gauss-Newton model predicted
/// well (below 1e-4 of the cost) or the step becomes negligible, after four failed trial steps in a row up to a damping of 1, or when the damping
/// exceeds its cap; the best circle so far is returned
/// (never an error for hitting the cap). If no step improves on `initial` (including
/// `max_iter == 0`), `initial` is returned bit for bit.
///
/// # Errors
/// [`Error::NonFiniteInput`] (points or `initial` not finite, or `initial` so large that its
/// radius exceeds 10⁶ times the spread of the points), [`Error::TooFewPoints`] (fewer than
/// [`MIN_POINTS`]), [`Error::Degenerate`] with [`Degeneracy::Coincident`] or
/// [`Degeneracy::Collinear`] (the points cannot determine a circle), or
/// [`Degeneracy::NotAnEllipse`] if `initial.radius_mm` is not `> 0` (not a valid circle).
pub fn refine_geometric<I>(
    points: I,
    initial: Circle2,
    max_iter: u32,
) -> Result<(Circle2, f32), Error>
where
    I: Iterator<Item = [f32; 2]> + Clone,
{
    let finite = initial.centre_mm[0].is_finite()
        && initial.centre_mm[1].is_finite()
        && initial.radius_mm.is_finite();
    if !finite {
        return Err(Error::NonFiniteInput);
    }
    let positive = initial.radius_mm > 0.0;
    if !positive {
        return Err(Error::Degenerate(Degeneracy::NotAnEllipse));
    }
    let frame = Frame2::new(points.clone(), MIN_POINTS)?;
    if frame.is_collinear() {
        return Err(Error::Degenerate(Degeneracy::Collinear));
    }
    let c0 = frame.to_local(initial.centre_mm);
    let start = SVector::<f32, 3>::new(c0[0], c0[1], initial.radius_mm * frame.inv_scale);
    let eval = |x: &SVector<f32, 3>| -> Option<NormalEquations<3>> {
        let in_domain = x[2] > 0.0 && x[2] < MAX_LOCAL_RADIUS && x.iter().all(|v| v.is_finite());
        if !in_domain {
            return None;
        }
        let mut ne = NormalEquations::<3>::zero();
        for p in points.clone() {
            let q = frame.to_local(p);
            let (dx, dy) = (q[0] - x[0], q[1] - x[1]);
            let dist = crate::math::hypot(dx, dy);
            let res = dist - x[2];
            let (ux, uy) = if dist > 0.0 {
                (dx / dist, dy / dist)
            } else {
                (0.0, 0.0)
            };
            ne.add(&SVector::<f32, 3>::new(-ux, -uy, -1.0), res);
        }
        ne.is_finite().then_some(ne)
    };
    let out = levenberg_marquardt(start, max_iter, eval).ok_or(Error::NonFiniteInput)?;
    let rms_mm = frame.rms_mm(out.cost);
    if !out.improved {
        return Ok((initial, rms_mm));
    }
    let c = frame.circle_to_world([out.params[0], out.params[1]], out.params[2])?;
    Ok((c, rms_mm))
}

// ---------------------------------------------------------------------------------------------
// Shared with `ellipse.rs`: centring frame, eigen-solver cap and Levenberg-Marquardt driver.
// ---------------------------------------------------------------------------------------------

/// Iteration cap for the bounded eigen-solvers (nalgebra counts iterations over the whole
/// decomposition; 3x3 to 6x6 matrices typically need well under 30).
pub(crate) const EIGEN_MAX_ITER: usize = 256;

/// A point spread whose RMS radius is at most this times `max(|mean|∞, 1 mm)` is coincident
/// (16 f32 ulps: the rounding noise of coordinates at that distance from the origin).
const COINCIDENT_REL: f32 = 16.0 * f32::EPSILON;

/// Minor-to-major covariance eigenvalue ratio below which points count as collinear (a minor
/// spread under 1/1000 of the major one), measured across the principal axis directly
/// ([`Frame2::minor_ratio`]): exactly collinear points leave about 1e-12; a 20 mm-radius arc
/// must be shorter than about 1 degree to fall below.
const COLLINEAR_RATIO: f32 = 1.0e-6;

/// Radius (in units of the RMS spread of the points) above which a circle is taken as a line.
const MAX_LOCAL_RADIUS: f32 = 1.0e6;

/// Centring and scaling frame of a 2D point set: `local = (p - origin) / scale`, with the origin
/// at the mean and the scale the RMS distance from it, so the local points have mean 0 and
/// RMS radius 1 and their moments are well conditioned in f32.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Frame2 {
    /// Mean of the points, millimetres.
    pub(crate) origin_mm: [f32; 2],
    /// RMS distance of the points from the mean, millimetres (> 0).
    pub(crate) scale_mm: f32,
    /// `1 / scale_mm`.
    pub(crate) inv_scale: f32,
    /// Number of points.
    pub(crate) count: u32,
    /// Covariance `[xx, xy, yy]` of the local points (`xx + yy = 1`).
    pub(crate) cov: [f32; 3],
    /// Spread across the principal axis over the spread along it, measured directly (a third
    /// pass) rather than from the covariance's determinant, whose cancellation leaves about
    /// `sqrt(n) * f32::EPSILON` for exactly collinear points (2e-6 for 400 points at two
    /// places: above [`COLLINEAR_RATIO`]).
    pub(crate) minor_ratio: f32,
}

impl Frame2 {
    /// Three passes: count, finiteness and mean (summed relative to the first point), then the
    /// RMS radius and covariance about the mean, then the spread across the principal axis.
    ///
    /// Errors: [`Error::NonFiniteInput`] for a NaN/infinite coordinate (or coordinates so large,
    /// above about 1e18 mm, that their squares overflow), [`Error::TooFewPoints`] below
    /// `needed`, [`Error::Degenerate`]`(`[`Degeneracy::Coincident`]`)` for a spread at the level
    /// of f32 rounding.
    pub(crate) fn new<I>(points: I, needed: u32) -> Result<Self, Error>
    where
        I: Iterator<Item = [f32; 2]> + Clone,
    {
        let mut first: Option<[f32; 2]> = None;
        let mut count: u32 = 0;
        let (mut sx, mut sy) = (0.0f32, 0.0f32);
        for p in points.clone() {
            if !(p[0].is_finite() && p[1].is_finite()) {
                return Err(Error::NonFiniteInput);
            }
            let f = *first.get_or_insert(p);
            count = count.saturating_add(1);
            sx += p[0] - f[0];
            sy += p[1] - f[1];
        }
        let f = match first {
            Some(f) if count >= needed => f,
            _ => return Err(Error::TooFewPoints { needed, got: count }),
        };
        let n = count as f32;
        let origin_mm = [f[0] + sx / n, f[1] + sy / n];
        if !(origin_mm[0].is_finite() && origin_mm[1].is_finite()) {
            return Err(Error::NonFiniteInput);
        }
        let (mut sxx, mut sxy, mut syy) = (0.0f32, 0.0f32, 0.0f32);
        let points_again = points.clone();
        for p in points {
            let (dx, dy) = (p[0] - origin_mm[0], p[1] - origin_mm[1]);
            sxx += dx * dx;
            sxy += dx * dy;
            syy += dy * dy;
        }
        let ss = sxx + syy;
        if !ss.is_finite() || !sxy.is_finite() {
            return Err(Error::NonFiniteInput);
        }
        let scale_mm = crate::math::sqrt(ss / n);
        let reach = libm::fabsf(origin_mm[0])
            .max(libm::fabsf(origin_mm[1]))
            .max(1.0);
        let spread = scale_mm > COINCIDENT_REL * reach;
        if !spread {
            return Err(Error::Degenerate(Degeneracy::Coincident));
        }
        // Third pass: the spread across the principal axis, directly.
        let angle = 0.5 * libm::atan2f(2.0 * sxy, sxx - syy);
        let (sin, cos) = crate::math::sin_cos(angle);
        let mut s_minor = 0.0f32;
        for p in points_again {
            let (dx, dy) = (p[0] - origin_mm[0], p[1] - origin_mm[1]);
            let across = -dx * sin + dy * cos;
            s_minor += across * across;
        }
        let s_major = (ss - s_minor).max(0.0);
        // A minor spread within the coordinates' rounding noise is none (a short line's
        // rounded points are off it by a good part of its length).
        let noise = COINCIDENT_REL * reach;
        let minor_ratio = if s_minor / n <= noise * noise {
            0.0
        } else if s_major > 0.0 {
            s_minor / s_major
        } else {
            1.0
        };
        Ok(Frame2 {
            origin_mm,
            scale_mm,
            inv_scale: 1.0 / scale_mm,
            count,
            cov: [sxx / ss, sxy / ss, syy / ss],
            minor_ratio,
        })
    }

    /// True when the points lie (within f32 rounding) on a line; see `COLLINEAR_RATIO`.
    pub(crate) fn is_collinear(&self) -> bool {
        let spread_2d = self.minor_ratio > COLLINEAR_RATIO;
        !spread_2d
    }

    /// Millimetres to local coordinates.
    #[inline]
    pub(crate) fn to_local(self, p_mm: [f32; 2]) -> [f32; 2] {
        [
            (p_mm[0] - self.origin_mm[0]) * self.inv_scale,
            (p_mm[1] - self.origin_mm[1]) * self.inv_scale,
        ]
    }

    /// Local coordinates to millimetres.
    #[inline]
    pub(crate) fn to_world(self, q: [f32; 2]) -> [f32; 2] {
        [
            self.origin_mm[0] + q[0] * self.scale_mm,
            self.origin_mm[1] + q[1] * self.scale_mm,
        ]
    }

    /// RMS residual in millimetres from a local sum of squared residuals.
    #[inline]
    pub(crate) fn rms_mm(&self, local_cost: f32) -> f32 {
        crate::math::sqrt(local_cost / self.count as f32) * self.scale_mm
    }

    /// A local circle (centre, radius) back in millimetres, checked finite and positive.
    fn circle_to_world(&self, centre: [f32; 2], radius: f32) -> Result<Circle2, Error> {
        let c = Circle2 {
            centre_mm: self.to_world(centre),
            radius_mm: radius * self.scale_mm,
        };
        let ok = c.centre_mm[0].is_finite()
            && c.centre_mm[1].is_finite()
            && c.radius_mm.is_finite()
            && c.radius_mm > 0.0;
        if ok {
            Ok(c)
        } else {
            Err(Error::Degenerate(Degeneracy::SingularSystem))
        }
    }
}

/// Mean moments of the local points up to the order the circle fits need (`z = x² + y²`).
#[derive(Debug, Clone, Copy, Default)]
struct CircleMoments {
    x: f32,
    y: f32,
    xx: f32,
    xy: f32,
    yy: f32,
    xz: f32,
    yz: f32,
    z: f32,
    zz: f32,
}

impl CircleMoments {
    /// One pass over `points`, in the local coordinates of `frame`.
    fn accumulate<I>(points: I, frame: &Frame2) -> Self
    where
        I: Iterator<Item = [f32; 2]>,
    {
        let mut s = CircleMoments::default();
        for p in points {
            let [x, y] = frame.to_local(p);
            let z = x * x + y * y;
            s.x += x;
            s.y += y;
            s.xx += x * x;
            s.xy += x * y;
            s.yy += y * y;
            s.xz += x * z;
            s.yz += y * z;
            s.z += z;
            s.zz += z * z;
        }
        let k = 1.0 / frame.count as f32;
        CircleMoments {
            x: s.x * k,
            y: s.y * k,
            xx: s.xx * k,
            xy: s.xy * k,
            yy: s.yy * k,
            xz: s.xz * k,
            yz: s.yz * k,
            z: s.z * k,
            zz: s.zz * k,
        }
    }
}

/// Gauss-Newton normal equations `JᵀJ`, `Jᵀr` and cost `Σ r²`, accumulated one residual at
/// a time.
#[derive(Debug, Clone, Copy)]
pub(crate) struct NormalEquations<const N: usize> {
    /// `Σ r²` (local units squared).
    pub(crate) cost: f32,
    /// `JᵀJ`.
    pub(crate) jtj: SMatrix<f32, N, N>,
    /// `Jᵀr`.
    pub(crate) jtr: SVector<f32, N>,
}

impl<const N: usize> NormalEquations<N> {
    /// Empty sums.
    pub(crate) fn zero() -> Self {
        NormalEquations {
            cost: 0.0,
            jtj: SMatrix::zeros(),
            jtr: SVector::zeros(),
        }
    }

    /// Adds one residual `r` with Jacobian row `j` (`∂r/∂params`).
    #[inline]
    pub(crate) fn add(&mut self, j: &SVector<f32, N>, r: f32) {
        self.cost += r * r;
        for a in 0..N {
            self.jtr[a] += j[a] * r;
            for b in a..N {
                self.jtj[(a, b)] += j[a] * j[b];
            }
        }
    }

    /// True when every sum is finite. Also mirrors the upper triangle of `JᵀJ` (filled by
    /// [`NormalEquations::add`]) into the lower one.
    pub(crate) fn is_finite(&mut self) -> bool {
        for a in 0..N {
            for b in 0..a {
                self.jtj[(a, b)] = self.jtj[(b, a)];
            }
        }
        self.cost.is_finite()
            && self.jtj.iter().all(|v| v.is_finite())
            && self.jtr.iter().all(|v| v.is_finite())
    }
}

/// Result of [`levenberg_marquardt`].
#[derive(Debug, Clone, Copy)]
pub(crate) struct LmOutcome<const N: usize> {
    /// Best parameters found (the start if `improved` is false).
    pub(crate) params: SVector<f32, N>,
    /// Cost `Σ r²` at `params`.
    pub(crate) cost: f32,
    /// Whether any step was accepted.
    pub(crate) improved: bool,
}

/// Initial damping `λ` (relative to the diagonal of `JᵀJ`).
const LM_LAMBDA_START: f32 = 1.0e-3;
/// An accepted step that lowers the cost by less than this fraction of the decrease its
/// Gauss-Newton model predicted is not trusted: it cannot end the iteration, and the damping
/// rises. Without this, the first step of a near circle's refinement (the angle, weakly held,
/// moved 0.28 rad for a 7e-6 gain) ended it 3.7 % above the optimum (the sixth session's
/// `refined_ellipse_is_stationary` finding).
const LM_TRUSTED_GAIN_RATIO: f32 = 0.25;
/// Smallest damping kept after successful steps.
const LM_LAMBDA_MIN: f32 = 1.0e-9;
/// Damping above which the search gives up (no descent direction left at f32 precision).
const LM_LAMBDA_MAX: f32 = 1.0e8;
/// Converged when an accepted, trusted step (see [`LM_TRUSTED_GAIN_RATIO`]) lowers the cost by
/// less than this fraction. At 1e-4 the
/// parameters are within about 1 % of the residuals' RMS of the optimum (the cost is quadratic
/// there): micrometres for lip contours, far below the depth noise; smaller fractions only
/// chase f32 rounding.
const LM_REL_COST_TOL: f32 = 1.0e-4;
/// Gives up after this many trial steps in a row fail to lower the cost, provided the last of
/// them was damped with `λ >= LM_GIVE_UP_LAMBDA` (a rejected step raises `λ` tenfold and at
/// least to [`LM_LAMBDA_START`], so four rejects in a row try 1e-3, 1e-2, 1e-1 and 1 at
/// least): a step that short fails only when there is no descent left at f32 precision.
const LM_MAX_REJECTS_IN_A_ROW: u32 = 4;
/// See [`LM_MAX_REJECTS_IN_A_ROW`].
const LM_GIVE_UP_LAMBDA: f32 = 1.0;
/// Converged when an accepted step is shorter than this (local units, parameters are O(1)).
const LM_STEP_TOL: f32 = 1.0e-6;
/// Floor for the damped diagonal, relative to the largest diagonal entry of `JᵀJ`, so that an
/// unidentifiable parameter (an ellipse's angle on a circle) is still damped.
const LM_DIAG_FLOOR: f32 = 1.0e-6;

/// Bounded Levenberg-Marquardt (Marquardt's diagonal scaling): `max_iter` trial steps at most,
/// each solving `(JᵀJ + λ diag) δ = -Jᵀr` by Cholesky and costing one call of `eval` (one pass
/// over the points). Only steps that lower the cost are accepted, so the result is the best
/// seen. `eval` returns `None` for parameters outside the model's domain or non-finite sums;
/// such a trial is rejected like an uphill one. An accepted step that gains much less than its
/// Gauss-Newton model predicted raises the damping instead of lowering it and cannot end the
/// iteration ([`LM_TRUSTED_GAIN_RATIO`]). Returns `None` only if `eval(start)` is `None`.
pub(crate) fn levenberg_marquardt<const N: usize, F>(
    start: SVector<f32, N>,
    max_iter: u32,
    mut eval: F,
) -> Option<LmOutcome<N>>
where
    F: FnMut(&SVector<f32, N>) -> Option<NormalEquations<N>>,
{
    let mut cur = eval(&start)?;
    let mut params = start;
    let mut improved = false;
    let mut lambda = LM_LAMBDA_START;
    let mut rejects_in_a_row = 0;
    for _ in 0..max_iter {
        // `cost` is finite (checked by `eval`); zero means an exact fit.
        if cur.cost <= 0.0 {
            break;
        }
        let max_diag = (0..N).fold(0.0f32, |m, i| m.max(cur.jtj[(i, i)]));
        let mut a = cur.jtj;
        for i in 0..N {
            a[(i, i)] += lambda * a[(i, i)].max(LM_DIAG_FLOOR * max_diag);
        }
        let step = Cholesky::new(a).map(|c| c.solve(&(-cur.jtr)));
        let trial = match step {
            Some(s) if s.iter().all(|v| v.is_finite()) => Some((params + s, s)),
            _ => None,
        };
        let accepted = trial.and_then(|(x, s)| match eval(&x) {
            Some(ne) if ne.cost < cur.cost => Some((x, s, ne)),
            _ => None,
        });
        match accepted {
            Some((x, s, ne)) => {
                let drop = cur.cost - ne.cost;
                let rel_drop = drop / cur.cost;
                // The decrease the Gauss-Newton model `|r + J s|²` promised for this step. A
                // step that delivers much less was taken where the model is poor (a weakly
                // held direction, such as a near circle's angle, moved far): small as its gain
                // is, it says nothing about convergence, and the next step is damped more.
                // With `(JᵀJ + D) s = -Jᵀr` it is `-sᵀJᵀr + sᵀ D s` (D: the damping added to
                // the diagonal), one pass over the parameters.
                let predicted: f32 = (0..N)
                    .map(|i| s[i] * ((a[(i, i)] - cur.jtj[(i, i)]) * s[i] - cur.jtr[i]))
                    .sum();
                let trusted = drop >= LM_TRUSTED_GAIN_RATIO * predicted;
                params = x;
                cur = ne;
                improved = true;
                rejects_in_a_row = 0;
                lambda = if trusted {
                    (lambda * 0.1).max(LM_LAMBDA_MIN)
                } else {
                    (lambda * 10.0).max(LM_LAMBDA_START)
                };
                let converged = trusted && rel_drop < LM_REL_COST_TOL;
                if converged || s.norm() < LM_STEP_TOL * (1.0 + params.norm()) {
                    break;
                }
            }
            None => {
                rejects_in_a_row += 1;
                let given_up =
                    rejects_in_a_row >= LM_MAX_REJECTS_IN_A_ROW && lambda >= LM_GIVE_UP_LAMBDA;
                lambda = (lambda * 10.0).max(LM_LAMBDA_START);
                if given_up || lambda > LM_LAMBDA_MAX {
                    break;
                }
            }
        }
    }
    Some(LmOutcome {
        params,
        cost: cur.cost,
        improved,
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use std::vec::Vec;

    /// SplitMix64: a small deterministic PRNG for the tests (no external crate).
    pub(crate) struct Rng(u64);

    impl Rng {
        pub(crate) fn new(seed: u64) -> Self {
            Rng(seed)
        }

        pub(crate) fn next_u64(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^ (z >> 31)
        }

        /// Uniform in [0, 1).
        pub(crate) fn uniform(&mut self) -> f64 {
            (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
        }

        /// Standard normal (Box-Muller).
        pub(crate) fn gauss(&mut self) -> f64 {
            let u1 = 1.0 - self.uniform(); // (0, 1]
            let u2 = self.uniform();
            (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
        }
    }

    /// `n` points evenly spread over `span_deg` degrees of a circle from `start_deg`, each
    /// moved by isotropic Gaussian noise of `sigma_mm` per axis.
    fn arc(
        c: [f64; 2],
        r: f64,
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
                let t = (start_deg + span_deg * f).to_radians();
                [
                    (c[0] + r * t.cos() + sigma_mm * rng.gauss()) as f32,
                    (c[1] + r * t.sin() + sigma_mm * rng.gauss()) as f32,
                ]
            })
            .collect()
    }

    fn err(c: &Circle2, centre: [f64; 2], r: f64) -> (f64, f64) {
        let dc = ((c.centre_mm[0] as f64 - centre[0]).powi(2)
            + (c.centre_mm[1] as f64 - centre[1]).powi(2))
        .sqrt();
        (dc, c.radius_mm as f64 - r)
    }

    const FAR: [f64; 2] = [300.0, -250.0];

    /// Noiseless points: every fit must be exact to f32 precision at 300-400 mm from the
    /// origin (f32 spacing there is 3e-5 mm).
    #[test]
    fn exact_full_circle_far_from_origin() {
        let mut rng = Rng::new(1);
        let pts = arc(FAR, 20.0, 10.0, 360.0, 64, 0.0, &mut rng);
        let it = || pts.iter().copied();
        let kasa = fit_kasa(it()).unwrap();
        let hyper = fit_hyper(it()).unwrap();
        let (geo, rms) = refine_geometric(it(), hyper, 20).unwrap();
        for (name, c) in [("kasa", kasa), ("hyper", hyper), ("geo", geo)] {
            let (dc, dr) = err(&c, FAR, 20.0);
            println!("exact full circle {name}: centre err {dc:.2e} mm, radius err {dr:.2e} mm");
            assert!(dc < 2e-4 && dr.abs() < 2e-4, "{name}: {dc} {dr}");
        }
        assert!(rms < 1e-4, "rms {rms}");
    }

    /// Naive f32 Kasa (raw moments, no centring) on the same points: the reason the fits
    /// centre and scale. This only documents that the test scene is hard.
    #[test]
    fn naive_uncentred_moments_fail_far_from_origin() {
        let mut rng = Rng::new(1);
        let pts = arc(FAR, 20.0, 10.0, 120.0, 64, 0.0, &mut rng);
        let mut a = Matrix3::<f32>::zeros();
        let mut b = Vector3::<f32>::zeros();
        for p in &pts {
            let row = Vector3::new(p[0], p[1], 1.0);
            a += row * row.transpose();
            b -= row * (p[0] * p[0] + p[1] * p[1]);
        }
        let naive = a.try_inverse().map(|inv| inv * b);
        let ours = fit_kasa(pts.iter().copied()).unwrap();
        let (dc, _) = err(&ours, FAR, 20.0);
        assert!(dc < 1e-3);
        if let Some(s) = naive {
            let nc = Circle2 {
                centre_mm: [-0.5 * s[0], -0.5 * s[1]],
                radius_mm: 0.0,
            };
            let (ndc, _) = err(&nc, FAR, 20.0);
            println!("naive f32 Kasa centre err {ndc:.3} mm vs centred {dc:.2e} mm");
            assert!(ndc > 100.0 * dc.max(1e-5), "naive {ndc} vs {dc}");
        }
    }

    #[test]
    fn exactly_three_points() {
        let pts = [[310.0f32, -250.0], [300.0, -240.0], [290.0, -250.0]];
        for c in [
            fit_kasa(pts.iter().copied()).unwrap(),
            fit_hyper(pts.iter().copied()).unwrap(),
        ] {
            let (dc, dr) = err(&c, FAR, 10.0);
            assert!(dc < 1e-4 && dr.abs() < 1e-4, "{c:?}");
        }
    }

    /// Monte Carlo on arcs: Kasa's radius is biased low, Hyper's is not (beyond its
    /// statistical error), and the geometric refinement keeps Hyper's accuracy.
    #[test]
    fn arcs_hyper_unbiased_where_kasa_is_biased() {
        const TRIALS: usize = 1000;
        // (arc, radius, noise, Kasa bias must be below, |Hyper bias| / |Kasa bias| must be below).
        // Standard error of each mean radius: about 0.01 mm at 1000 trials.
        let cases = [
            (120.0, 20.0, 0.5, -0.15, 0.25),
            (200.0, 10.0, 1.0, -0.04, 0.4),
        ];
        for (span, r, sigma, kasa_max, ratio_max) in cases {
            let mut rng = Rng::new(7 + span as u64);
            let (mut bias_k, mut bias_h, mut bias_g) = (0.0, 0.0, 0.0);
            let (mut ce_k, mut ce_h, mut ce_g) = (0.0, 0.0, 0.0);
            for _ in 0..TRIALS {
                let start = 360.0 * rng.uniform();
                let pts = arc(FAR, r, start, span, 40, sigma, &mut rng);
                let it = || pts.iter().copied();
                let k = fit_kasa(it()).unwrap();
                let h = fit_hyper(it()).unwrap();
                let (g, _) = refine_geometric(it(), h, 50).unwrap();
                let (a, b) = err(&k, FAR, r);
                ce_k += a;
                bias_k += b;
                let (a, b) = err(&h, FAR, r);
                ce_h += a;
                bias_h += b;
                let (a, b) = err(&g, FAR, r);
                ce_g += a;
                bias_g += b;
            }
            let t = TRIALS as f64;
            let (bias_k, bias_h, bias_g) = (bias_k / t, bias_h / t, bias_g / t);
            let (ce_k, ce_h, ce_g) = (ce_k / t, ce_h / t, ce_g / t);
            println!(
                "arc {span} deg, sigma {sigma} mm: radius bias kasa {bias_k:.3} hyper {bias_h:.3} \
                 geo {bias_g:.3} mm; mean centre err kasa {ce_k:.3} hyper {ce_h:.3} geo {ce_g:.3} mm"
            );
            assert!(
                bias_k < kasa_max,
                "Kasa should be biased low on a {span} deg arc: {bias_k}"
            );
            assert!(
                bias_h.abs() < ratio_max * bias_k.abs(),
                "hyper {bias_h} vs kasa {bias_k}"
            );
            assert!(
                bias_h.abs() < 0.1 && bias_g.abs() < 0.1,
                "{bias_h} {bias_g}"
            );
            assert!(ce_h < ce_k && ce_g < ce_k, "{ce_h} {ce_g} {ce_k}");
        }
    }

    #[test]
    fn noisy_full_circle() {
        let mut rng = Rng::new(3);
        let pts = arc(FAR, 15.0, 0.0, 360.0, 300, 0.2, &mut rng);
        let it = || pts.iter().copied();
        let h = fit_hyper(it()).unwrap();
        let (g, rms) = refine_geometric(it(), h, 30).unwrap();
        for c in [fit_kasa(it()).unwrap(), h, g] {
            let (dc, dr) = err(&c, FAR, 15.0);
            assert!(dc < 0.05 && dr.abs() < 0.05, "{c:?}");
        }
        // Radial noise sigma 0.2 mm: the RMS residual estimates it.
        assert!((rms - 0.2).abs() < 0.03, "rms {rms}");
    }

    #[test]
    fn too_few_points() {
        let pts = [[300.0f32, -250.0], [301.0, -249.0]];
        let want = Err(Error::TooFewPoints { needed: 3, got: 2 });
        assert_eq!(fit_kasa(pts.iter().copied()), want);
        assert_eq!(fit_hyper(pts.iter().copied()), want);
        let c = Circle2 {
            centre_mm: [300.0, -250.0],
            radius_mm: 1.0,
        };
        assert_eq!(
            refine_geometric(pts.iter().copied(), c, 5).map(|r| r.0),
            want
        );
        assert_eq!(
            fit_hyper(core::iter::empty()),
            Err(Error::TooFewPoints { needed: 3, got: 0 })
        );
    }

    #[test]
    fn collinear_points() {
        // A tilted line far from the origin, f32-rounded.
        let pts: Vec<[f32; 2]> = (0..20)
            .map(|i| {
                let t = i as f64 * 0.7;
                [(300.0 + 0.8 * t) as f32, (-250.0 + 0.6 * t) as f32]
            })
            .collect();
        let want = Err(Error::Degenerate(Degeneracy::Collinear));
        assert_eq!(fit_kasa(pts.iter().copied()), want);
        assert_eq!(fit_hyper(pts.iter().copied()), want);
        let c = Circle2 {
            centre_mm: [300.0, -240.0],
            radius_mm: 10.0,
        };
        assert_eq!(
            refine_geometric(pts.iter().copied(), c, 5).map(|r| r.0),
            want
        );
    }

    #[test]
    fn many_points_at_two_places_are_collinear() {
        // Regression (tests/tests/degenerate.rs): the covariance determinant of 400 points at
        // two places cancels to about 2e-6 of the major spread, which passed for a 2D spread;
        // the direct fit then drew a 36 x 17 mm ellipse through two points.
        let pts: Vec<[f32; 2]> = (0..400)
            .map(|i| {
                if i % 2 == 0 {
                    [-76.76082, 0.0]
                } else {
                    [-101.48772, -51.500504]
                }
            })
            .collect();
        let want = Err(Error::Degenerate(Degeneracy::Collinear));
        assert_eq!(fit_kasa(pts.iter().copied()), want);
        assert_eq!(fit_hyper(pts.iter().copied()), want);
        assert_eq!(
            crate::fit::ellipse::fit_direct(pts.iter().copied()).map(|_| ()),
            Err(Error::Degenerate(Degeneracy::Collinear))
        );
        assert_eq!(
            crate::fit::ellipse::fit_conic_paper(pts.iter().copied()).map(|_| ()),
            Err(Error::Degenerate(Degeneracy::Collinear))
        );
    }

    #[test]
    fn coincident_points() {
        let pts = [[300.0f32, -250.0]; 10];
        let want = Err(Error::Degenerate(Degeneracy::Coincident));
        assert_eq!(fit_kasa(pts.iter().copied()), want);
        assert_eq!(fit_hyper(pts.iter().copied()), want);
        // Within f32 rounding of each other.
        let pts = [[300.0f32, -250.0], [300.00003, -250.0], [300.0, -250.00003]];
        assert_eq!(fit_hyper(pts.iter().copied()), want);
    }

    #[test]
    fn non_finite_input() {
        let mut rng = Rng::new(5);
        let mut pts = arc(FAR, 20.0, 0.0, 360.0, 10, 0.0, &mut rng);
        let good = fit_hyper(pts.iter().copied()).unwrap();
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            pts[4][1] = bad;
            assert_eq!(fit_kasa(pts.iter().copied()), Err(Error::NonFiniteInput));
            assert_eq!(fit_hyper(pts.iter().copied()), Err(Error::NonFiniteInput));
            assert_eq!(
                refine_geometric(pts.iter().copied(), good, 5).map(|r| r.0),
                Err(Error::NonFiniteInput)
            );
        }
        // Overflowing squares are reported, not turned into garbage.
        let huge = [[3e19f32, 0.0], [-3e19, 0.0], [0.0, 3e19]];
        assert_eq!(fit_hyper(huge.iter().copied()), Err(Error::NonFiniteInput));
    }

    #[test]
    fn refine_bad_initial() {
        let mut rng = Rng::new(5);
        let pts = arc(FAR, 20.0, 0.0, 360.0, 10, 0.0, &mut rng);
        for r in [0.0, -1.0] {
            let c = Circle2 {
                centre_mm: [300.0, -250.0],
                radius_mm: r,
            };
            assert_eq!(
                refine_geometric(pts.iter().copied(), c, 5).map(|r| r.0),
                Err(Error::Degenerate(Degeneracy::NotAnEllipse))
            );
        }
        let c = Circle2 {
            centre_mm: [f32::NAN, -250.0],
            radius_mm: 1.0,
        };
        assert_eq!(
            refine_geometric(pts.iter().copied(), c, 5).map(|r| r.0),
            Err(Error::NonFiniteInput)
        );
    }

    #[test]
    fn refine_improves_perturbed_start() {
        let mut rng = Rng::new(11);
        // Noiseless 150-degree arc, start 3 mm / 4 mm off.
        let pts = arc(FAR, 20.0, 30.0, 150.0, 50, 0.0, &mut rng);
        let start = Circle2 {
            centre_mm: [303.0, -252.0],
            radius_mm: 24.0,
        };
        let (_, rms0) = refine_geometric(pts.iter().copied(), start, 0).unwrap();
        let (c, rms) = refine_geometric(pts.iter().copied(), start, 50).unwrap();
        let (dc, dr) = err(&c, FAR, 20.0);
        println!("circle refine from 3.6/4 mm off: centre err {dc:.2e}, radius err {dr:.2e} mm, rms {rms0:.3} -> {rms:.2e} mm");
        assert!(dc < 1e-3 && dr.abs() < 1e-3, "{c:?}");
        assert!(rms < 1e-3 && rms0 > 1.0);
    }

    #[test]
    fn refine_never_worsens() {
        let mut rng = Rng::new(13);
        let pts = arc(FAR, 20.0, 0.0, 200.0, 60, 0.3, &mut rng);
        let h = fit_hyper(pts.iter().copied()).unwrap();
        // No iterations: the start comes back bit for bit.
        let (c0, rms0) = refine_geometric(pts.iter().copied(), h, 0).unwrap();
        assert_eq!(c0, h);
        let (c1, rms1) = refine_geometric(pts.iter().copied(), h, 50).unwrap();
        assert!(rms1 <= rms0);
        // Restarting from the optimum cannot make it worse.
        let (_, rms2) = refine_geometric(pts.iter().copied(), c1, 50).unwrap();
        // (up to f32 rounding of re-deriving the local frame: 1e-5 relative)
        assert!(rms2 <= rms1 * (1.0 + 1e-5), "{rms2} > {rms1}");
    }

    /// f64 reference of the Hyper fit straight from its definition (generalised eigenproblem
    /// `M A = η N` A with the full, uncentred `N`), to check the f32 closed-form route.
    #[test]
    fn hyper_matches_f64_generalised_eigen_reference() {
        use nalgebra::{Matrix4 as M4, SVD};
        let mut rng = Rng::new(17);
        for span in [90.0, 160.0, 300.0] {
            let pts = arc([30.0, -25.0], 18.0, 20.0, span, 50, 0.4, &mut rng);
            let n = pts.len() as f64;
            let mut m = M4::<f64>::zeros();
            for p in &pts {
                let (x, y) = (p[0] as f64, p[1] as f64);
                let v = nalgebra::Vector4::new(x * x + y * y, x, y, 1.0);
                m += v * v.transpose() / n;
            }
            let (xm, ym, zm) = (m[(1, 3)], m[(2, 3)], m[(0, 3)]);
            let nn = M4::new(
                8.0 * zm,
                4.0 * xm,
                4.0 * ym,
                2.0,
                4.0 * xm,
                1.0,
                0.0,
                0.0,
                4.0 * ym,
                0.0,
                1.0,
                0.0,
                2.0,
                0.0,
                0.0,
                0.0,
            );
            let k = nn.try_inverse().unwrap() * m;
            let eig = Schur::try_new(k, 1e-14, 1000)
                .unwrap()
                .complex_eigenvalues();
            let eta = eig
                .iter()
                .map(|c| c.re)
                .filter(|&e| e > 0.0)
                .fold(f64::INFINITY, f64::min);
            let svd = SVD::try_new(m - nn * eta, false, true, 1e-14, 1000).unwrap();
            let vt = svd.v_t.unwrap();
            let imin = svd.singular_values.imin();
            let a = vt.row(imin);
            let cx = -a[1] / (2.0 * a[0]);
            let cy = -a[2] / (2.0 * a[0]);
            let r = ((a[1] * a[1] + a[2] * a[2] - 4.0 * a[0] * a[3]) / (4.0 * a[0] * a[0])).sqrt();
            let ours = fit_hyper(pts.iter().copied()).unwrap();
            let (dc, dr) = err(&ours, [cx, cy], r);
            println!("hyper vs f64 reference, {span} deg: centre {dc:.2e} mm, radius {dr:.2e} mm");
            assert!(
                dc < 2e-3 && dr.abs() < 2e-3,
                "{span}: {ours:?} vs {cx} {cy} {r}"
            );
        }
    }

    #[test]
    fn distance_signs() {
        let c = Circle2 {
            centre_mm: [300.0, -250.0],
            radius_mm: 10.0,
        };
        assert!((c.signed_distance_mm([313.0, -250.0]) - 3.0).abs() < 1e-4);
        assert!((c.signed_distance_mm([300.0, -246.0]) + 6.0).abs() < 1e-4);
        assert!((c.distance_mm([300.0, -246.0]) - 6.0).abs() < 1e-4);
        assert!(c.distance_mm(c.point_at(1.0)) < 1e-4);
    }

    /// Arbitrary small point sets: every fit returns a finite circle or a typed error, and
    /// never panics.
    #[test]
    fn arbitrary_point_sets_give_circle_or_error() {
        let mut rng = Rng::new(4321);
        let mut oks = 0;
        for case in 0..3000 {
            let n = 3 + (rng.next_u64() % 10) as usize;
            let spread = [1e-3, 1.0, 30.0, 1e4][case % 4];
            let flat = [1.0, 1e-4][case % 2];
            let mut pts: Vec<[f32; 2]> = (0..n)
                .map(|_| {
                    [
                        (300.0 + spread * (rng.uniform() - 0.5)) as f32,
                        (-250.0 + spread * flat * (rng.uniform() - 0.5)) as f32,
                    ]
                })
                .collect();
            if case % 7 == 0 {
                pts[1] = pts[0];
            }
            let it = || pts.iter().copied();
            for r in [fit_kasa(it()), fit_hyper(it())] {
                match r {
                    Ok(c) => {
                        oks += 1;
                        let ok = c.radius_mm > 0.0 && c.radius_mm.is_finite();
                        assert!(ok && c.centre_mm.iter().all(|v| v.is_finite()), "{c:?}");
                        let (g, rms) = refine_geometric(it(), c, 30).unwrap();
                        assert!(g.radius_mm > 0.0 && rms.is_finite(), "{g:?}");
                    }
                    Err(Error::Degenerate(_)) | Err(Error::NotConverged(_)) => {}
                    Err(other) => panic!("unexpected {other:?}"),
                }
            }
        }
        assert!(oks > 1000, "{oks}");
    }
}
