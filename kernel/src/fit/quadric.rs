//! Least-squares quadric surface `w = c0 + c1 u + c2 v + c3 u² + c4 u v + c5 v²` over the
//! points expressed in a local [`Frame`] (paper Algorithm S1 uses the camera frame itself),
//! with the paper's fit metrics RMSE, MAE and R² (Eqs. 12-15) on the `w` residuals.
//!
//! `u` and `v` are centred on the frame origin and scaled by their RMS radius before the 6x6
//! normal equations are accumulated, and the system is solved by Cholesky (no iteration).

use nalgebra::{Matrix6, Vector6};

use crate::error::{Degeneracy, Error};
use crate::geom::{self, is_finite3, towards_camera, Frame};

/// A quadric height field over a local frame. Coefficients are in millimetre units:
/// `w_mm = c0 + c1 u + c2 v + c3 u² + c4 u v + c5 v²` with `u`, `v` in mm.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct QuadricSurface {
    /// The frame the surface is a height field over (`w` along `frame.z`).
    pub frame: Frame,
    /// `[c0, c1, c2, c3, c4, c5]`.
    pub coeffs: [f32; 6],
}

/// Goodness of fit between the fitted and the actual points (paper Eqs. 12-15).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct FitMetrics {
    /// Root-mean-square residual, mm (Eq. 12).
    pub rmse_mm: f32,
    /// Mean absolute residual, mm (Eq. 13).
    pub mae_mm: f32,
    /// Coefficient of determination `1 - SS_res / SS_tot`, the baseline being the mean of the
    /// actual points (Eqs. 14-15). 0 when the points have no spread along `w`.
    pub r2: f32,
    /// Points the metrics were computed over.
    pub count: u32,
}

impl QuadricSurface {
    /// Height of the surface above (`w`) local point (`u`, `v`), mm.
    #[inline]
    pub fn height_mm(&self, u: f32, v: f32) -> f32 {
        let c = &self.coeffs;
        c[0] + c[1] * u + c[2] * v + c[3] * u * u + c[4] * u * v + c[5] * v * v
    }
    /// `(∂w/∂u, ∂w/∂v)` at (`u`, `v`), dimensionless.
    #[inline]
    pub fn gradient(&self, u: f32, v: f32) -> [f32; 2] {
        let c = &self.coeffs;
        [
            c[1] + 2.0 * c[3] * u + c[4] * v,
            c[2] + c[4] * u + 2.0 * c[5] * v,
        ]
    }
    /// `w` residual of a camera-frame point: actual minus fitted, mm.
    #[inline]
    pub fn residual_mm(&self, p_mm: [f32; 3]) -> f32 {
        self.residual_local_mm(self.frame.to_local(p_mm))
    }
    /// `w` residual of a point already in the surface's frame (local `u`, `v`, `w`, mm).
    #[inline]
    pub fn residual_local_mm(&self, l_mm: [f32; 3]) -> f32 {
        l_mm[2] - self.height_mm(l_mm[0], l_mm[1])
    }
    /// The surface point above local (`u`, `v`), camera frame, mm.
    pub fn point_at(&self, u: f32, v: f32) -> [f32; 3] {
        self.frame.to_camera([u, v, self.height_mm(u, v)])
    }
    /// Eigenvalues of the height field's Hessian `[[2 c3, c4], [c4, 2 c5]]`, ascending, 1/mm:
    /// the principal curvatures of the surface along `frame.z` where it is nearly flat. Both
    /// positive: a bowl opening along `+frame.z`.
    pub fn hessian_eigenvalues(&self) -> [f32; 2] {
        let c = &self.coeffs;
        let (a, b, d) = (2.0 * c[3], c[4], 2.0 * c[5]);
        let mid = 0.5 * (a + d);
        let r = crate::math::hypot(0.5 * (a - d), b);
        [mid - r, mid + r]
    }
    /// Unit surface normal at local (`u`, `v`), camera frame, oriented towards the camera.
    pub fn normal_at(&self, u: f32, v: f32) -> Option<[f32; 3]> {
        let g = self.gradient(u, v);
        let n = geom::normalize(self.frame.dir_to_camera([-g[0], -g[1], 1.0]))?;
        Some(towards_camera(n, self.point_at(u, v)))
    }
}

/// RMS radius (about the frame origin, in the frame's `u`, `v`) at or below which the points
/// are coincident, mm. An f32 ulp at 500 mm is 3e-5 mm, so a spread of 1 µm is rounding noise
/// around one place, not a surface: scaled to unit spread it would look well conditioned and
/// give a quadric of pure noise (found by tests/tests/degenerate.rs).
const MIN_SPREAD_MM: f32 = 1.0e-3;

/// Fits the quadric height field over `frame` to at least 6 points and reports its metrics.
///
/// Cost: three passes over `points` (count and spread, normal equations, residuals).
pub fn fit_surface<I: Iterator<Item = [f32; 3]> + Clone>(
    points: I,
    frame: &Frame,
) -> Result<(QuadricSurface, FitMetrics), Error> {
    fit_surface_local(points.map(move |p| frame.to_local(p)), frame)
}

/// [`fit_surface`] of points already in `frame` (local `u`, `v`, `w`, mm): a caller that
/// selects the points by their local coordinates converts each only once.
pub fn fit_surface_local<I: Iterator<Item = [f32; 3]> + Clone>(
    local: I,
    frame: &Frame,
) -> Result<(QuadricSurface, FitMetrics), Error> {
    let (surface, n, mean_height_mm, _) = solve_surface(local.clone(), frame)?;
    with_metrics(surface, local, n, mean_height_mm)
}

/// `surface` with its metrics over `local` (`n` points of mean height `mean_height_mm`).
fn with_metrics<I: Iterator<Item = [f32; 3]>>(
    surface: QuadricSurface,
    local: I,
    n: u32,
    mean_height_mm: f32,
) -> Result<(QuadricSurface, FitMetrics), Error> {
    let metrics = metrics_about_mean(
        local,
        |l| (l[2], surface.height_mm(l[0], l[1])),
        n,
        mean_height_mm,
    );
    // Coordinates so large (beyond about 1e19 mm) that the residuals' squares overflow.
    let finite =
        metrics.rmse_mm.is_finite() && metrics.mae_mm.is_finite() && metrics.r2.is_finite();
    if !finite {
        return Err(Error::NonFiniteInput);
    }
    Ok((surface, metrics))
}

/// [`fit_surface`] without the metrics: two passes over `points`. For the intermediate fits of
/// an iteratively reweighted search, whose metrics nobody reads.
pub fn fit_surface_only<I: Iterator<Item = [f32; 3]> + Clone>(
    points: I,
    frame: &Frame,
) -> Result<QuadricSurface, Error> {
    fit_surface_only_local(points.map(move |p| frame.to_local(p)), frame)
}

/// [`fit_surface_only`] of points already in `frame` (see [`fit_surface_local`]).
pub fn fit_surface_only_local<I: Iterator<Item = [f32; 3]> + Clone>(
    local: I,
    frame: &Frame,
) -> Result<QuadricSurface, Error> {
    solve_surface(local, frame).map(|(surface, _, _, _)| surface)
}

/// [`fit_surface_only_local`] that also returns the scale its normal equations used (the
/// points' RMS radius from the frame's axis, mm), for [`refit_surface_only_local`] and
/// [`refit_surface_local`] of nearly the same points.
pub fn fit_surface_only_local_scaled<I: Iterator<Item = [f32; 3]> + Clone>(
    local: I,
    frame: &Frame,
) -> Result<(QuadricSurface, f32), Error> {
    solve_surface(local, frame).map(|(surface, _, _, scale_mm)| (surface, scale_mm))
}

/// [`fit_surface_only_local`] in one pass: the normal equations are scaled by `scale_mm` (an
/// earlier fit's, see [`fit_surface_only_local_scaled`]) instead of the points' own RMS
/// radius, which would cost a pass of its own. The same least-squares surface up to `f32`
/// rounding, for any scale within a few times the points' spread.
pub fn refit_surface_only_local<I: Iterator<Item = [f32; 3]>>(
    local: I,
    frame: &Frame,
    scale_mm: f32,
) -> Result<QuadricSurface, Error> {
    solve_at_scale(local, frame, scale_mm).map(|(surface, _, _)| surface)
}

/// [`fit_surface_local`] in two passes (the normal equations at `scale_mm`, as
/// [`refit_surface_only_local`], then the metrics).
pub fn refit_surface_local<I: Iterator<Item = [f32; 3]> + Clone>(
    local: I,
    frame: &Frame,
    scale_mm: f32,
) -> Result<(QuadricSurface, FitMetrics), Error> {
    let (surface, n, mean_height_mm) = solve_at_scale(local.clone(), frame, scale_mm)?;
    with_metrics(surface, local, n, mean_height_mm)
}

/// The least-squares quadric over `frame`, the number of points, their mean height (`frame`
/// z, mm) and the scale of the normal equations (their RMS radius, mm): two passes (count
/// and RMS radius for scaling, then the normal equations).
fn solve_surface<I: Iterator<Item = [f32; 3]> + Clone>(
    local: I,
    frame: &Frame,
) -> Result<(QuadricSurface, u32, f32, f32), Error> {
    let (n, s, mean_height_mm) = spread(local.clone())?;
    let (surface, got, _) = solve_at_scale(local, frame, s)?;
    debug_assert_eq!(got, n);
    Ok((surface, n, mean_height_mm, s))
}

/// Pass 1 of [`solve_surface`]: the number of points, their RMS radius from the frame's axis
/// (the scale of the normal equations, mm) and their mean height (mm).
fn spread<I: Iterator<Item = [f32; 3]>>(local: I) -> Result<(u32, f32, f32), Error> {
    // Pass 1: count, RMS radius for scaling, finiteness, mean height (summed relative to the
    // first point's, so that a frame far from the points does not cost the mean its precision).
    let mut n = 0u32;
    let mut r2_sum = 0.0f32;
    let mut first_height: Option<f32> = None;
    let mut height_sum = 0.0f32;
    for l in local {
        if !is_finite3(l) {
            return Err(Error::NonFiniteInput);
        }
        r2_sum += l[0] * l[0] + l[1] * l[1];
        height_sum += l[2] - *first_height.get_or_insert(l[2]);
        n += 1;
    }
    if n < 6 {
        return Err(Error::TooFewPoints { needed: 6, got: n });
    }
    let s = crate::math::sqrt(r2_sum / n as f32);
    if !(s > MIN_SPREAD_MM) {
        return Err(Error::Degenerate(Degeneracy::Coincident));
    }
    Ok((n, s, first_height.unwrap_or(0.0) + height_sum / n as f32))
}

/// The least-squares quadric over `frame` with the normal equations scaled by `scale_mm`
/// (any length within a few times the points' RMS radius conditions them), the number of
/// points and their mean height (mm): one pass.
fn solve_at_scale<I: Iterator<Item = [f32; 3]>>(
    local: I,
    frame: &Frame,
    scale_mm: f32,
) -> Result<(QuadricSurface, u32, f32), Error> {
    if !(scale_mm > MIN_SPREAD_MM) || !scale_mm.is_finite() {
        return Err(Error::Degenerate(Degeneracy::Coincident));
    }
    let s = scale_mm;
    let inv_s = 1.0 / s;
    // Pass 2: normal equations in scaled coordinates. `AᵀA` over the rows
    // `[1, u, v, u², uv, v²]` holds only the 15 moments `Σ uᵃ vᵇ` with `a + b <= 4`; they are
    // accumulated once each (15 multiply-adds per point instead of 36).
    // Plain arrays: nalgebra's element iterators cost more than the arithmetic at opt-level
    // "s" on the M4F.
    let mut m = [0.0f32; 15];
    let mut atb = [0.0f32; 6];
    let mut n = 0u32;
    for l in local {
        if !is_finite3(l) {
            return Err(Error::NonFiniteInput);
        }
        n += 1;
        let (u, v, z) = (l[0] * inv_s, l[1] * inv_s, l[2]);
        let (uu, uv, vv) = (u * u, u * v, v * v);
        let terms = [
            1.0,
            u,
            v,
            uu,
            uv,
            vv,
            uu * u,
            uu * v,
            u * vv,
            vv * v,
            uu * uu,
            uu * uv,
            uu * vv,
            uv * vv,
            vv * vv,
        ];
        for (acc, t) in m.iter_mut().zip(terms) {
            *acc += t;
        }
        for (acc, t) in atb.iter_mut().zip(&terms[..6]) {
            *acc += t * z;
        }
    }
    if n < 6 {
        return Err(Error::TooFewPoints { needed: 6, got: n });
    }
    // The points' own RMS radius (`m[3] + m[5]` is their `Σ (u² + v²)` in units of `s`).
    if !(s * crate::math::sqrt((m[3] + m[5]) / n as f32) > MIN_SPREAD_MM) {
        return Err(Error::Degenerate(Degeneracy::Coincident));
    }
    // Exponents (a, b) of the row's six monomials; moment (a, b) is m[d (d + 1) / 2 + b] with
    // d = a + b (the order of `terms` above).
    const EXP: [(usize, usize); 6] = [(0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2)];
    let ata = Matrix6::<f32>::from_fn(|i, j| {
        let (a, b) = (EXP[i].0 + EXP[j].0, EXP[i].1 + EXP[j].1);
        let d = a + b;
        m[d * (d + 1) / 2 + b]
    });
    let trace = ata.trace();
    let chol = ata
        .cholesky()
        .ok_or(Error::Degenerate(Degeneracy::SingularSystem))?;
    // A tiny pivot means the points do not span the quadric (e.g. all on one line).
    let l = chol.l_dirty();
    let min_pivot = (0..6)
        .map(|i| l[(i, i)] * l[(i, i)])
        .fold(f32::INFINITY, f32::min);
    if !(min_pivot > 1.0e-6 * trace) {
        return Err(Error::Degenerate(Degeneracy::SingularSystem));
    }
    let x = chol.solve(&Vector6::from(atb));
    let coeffs = [
        x[0],
        x[1] * inv_s,
        x[2] * inv_s,
        x[3] * inv_s * inv_s,
        x[4] * inv_s * inv_s,
        x[5] * inv_s * inv_s,
    ];
    if !coeffs.iter().all(|c| c.is_finite()) {
        return Err(Error::Degenerate(Degeneracy::SingularSystem));
    }
    let surface = QuadricSurface {
        frame: *frame,
        coeffs,
    };
    Ok((surface, n, atb[0] / n as f32))
}

/// RMSE, MAE and R² of `(actual, fitted)` pairs produced by `pair` for every point.
pub fn metrics<I: Iterator<Item = [f32; 3]> + Clone>(
    points: I,
    pair: impl Fn([f32; 3]) -> (f32, f32),
) -> FitMetrics {
    let (mut n, mut mean) = (0u32, 0.0f32);
    let mut shift = None;
    for p in points.clone() {
        let (a, _) = pair(p);
        let s0 = *shift.get_or_insert(a);
        mean += a - s0;
        n += 1;
    }
    if n == 0 {
        return FitMetrics::default();
    }
    let s0 = shift.unwrap_or(0.0);
    metrics_about_mean(points, pair, n, s0 + mean / n as f32)
}

/// [`metrics`]' second pass, for `n > 0` pairs whose actual values have the mean `mean`.
fn metrics_about_mean<I: Iterator<Item = [f32; 3]>>(
    points: I,
    pair: impl Fn([f32; 3]) -> (f32, f32),
    n: u32,
    mean: f32,
) -> FitMetrics {
    let (mut ss_res, mut ss_tot, mut abs_sum) = (0.0f32, 0.0f32, 0.0f32);
    for p in points {
        let (a, f) = pair(p);
        let r = a - f;
        ss_res += r * r;
        abs_sum += libm::fabsf(r);
        ss_tot += (a - mean) * (a - mean);
    }
    let nf = n as f32;
    FitMetrics {
        rmse_mm: crate::math::sqrt(ss_res / nf),
        mae_mm: abs_sum / nf,
        r2: if ss_tot > 0.0 {
            1.0 - ss_res / ss_tot
        } else {
            0.0
        },
        count: n,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera_frame(origin: [f32; 3]) -> Frame {
        Frame {
            origin_mm: origin,
            x: [1.0, 0.0, 0.0],
            y: [0.0, 1.0, 0.0],
            z: [0.0, 0.0, 1.0],
        }
    }

    #[test]
    fn recovers_a_known_quadric_far_from_the_camera() {
        let c = [400.0, 0.3, -0.2, 0.01, 0.004, -0.02];
        let f = camera_frame([10.0, -5.0, 0.0]);
        let truth = QuadricSurface {
            frame: f,
            coeffs: c,
        };
        let pts = (0..400).map(|i| {
            let (u, v) = ((i % 20) as f32 * 2.0 - 20.0, (i / 20) as f32 * 1.5 - 15.0);
            f.to_camera([u, v, truth.height_mm(u, v)])
        });
        let (s, m) = fit_surface(pts, &f).unwrap();
        for k in 0..6 {
            assert!(
                (s.coeffs[k] - c[k]).abs() < 2e-3 * c[k].abs().max(1.0),
                "c{k}: {:?}",
                s.coeffs
            );
        }
        assert!(
            m.rmse_mm < 0.01 && m.mae_mm <= m.rmse_mm && m.r2 > 0.999,
            "{m:?}"
        );
    }

    /// A refit at another fit's scale is the same least-squares surface: the scale only
    /// conditions the normal equations. Checked for scales from a third to three times the
    /// points' own RMS radius, and for the refit's own errors.
    #[test]
    fn a_refit_at_a_borrowed_scale_is_the_same_surface() {
        let c = [2.0, 0.3, -0.2, -0.01, 0.004, -0.02];
        let f = camera_frame([10.0, -5.0, 300.0]);
        let truth = QuadricSurface {
            frame: f,
            coeffs: c,
        };
        let local: [[f32; 3]; 400] = core::array::from_fn(|i| {
            let (u, v) = ((i % 20) as f32 * 2.0 - 20.0, (i / 20) as f32 * 1.5 - 15.0);
            // A deterministic +-0.2 mm roughness, so the fit has residuals.
            let noise = 0.2 * ((i as f32 * 0.618).fract() - 0.5);
            [u, v, truth.height_mm(u, v) + noise]
        });
        let pts = || local.iter().copied();
        let (own, own_scale) = fit_surface_only_local_scaled(pts(), &f).unwrap();
        assert_eq!(own, fit_surface_only_local(pts(), &f).unwrap());
        let (own_m, m) = fit_surface_local(pts(), &f).unwrap();
        assert_eq!(own_m, own);
        for factor in [0.33f32, 0.7, 1.0, 1.6, 3.0] {
            let scale = own_scale * factor;
            let re = refit_surface_only_local(pts(), &f, scale).unwrap();
            for k in 0..6 {
                let tol = 2e-5 * own.coeffs[k].abs().max(1.0);
                assert!(
                    (re.coeffs[k] - own.coeffs[k]).abs() < tol,
                    "x{factor} c{k}: {re:?}"
                );
            }
            let (re_m, rm) = refit_surface_local(pts(), &f, scale).unwrap();
            assert_eq!(re_m, re);
            assert_eq!(rm.count, m.count);
            assert!((rm.rmse_mm - m.rmse_mm).abs() < 1e-5 && (rm.r2 - m.r2).abs() < 1e-5);
        }
        assert_eq!(
            refit_surface_only_local(pts().take(5), &f, own_scale).unwrap_err(),
            Error::TooFewPoints { needed: 6, got: 5 }
        );
        let mut bad = local;
        bad[7][2] = f32::NAN;
        assert_eq!(
            refit_surface_only_local(bad.iter().copied(), &f, own_scale).unwrap_err(),
            Error::NonFiniteInput
        );
        for scale in [0.0, -1.0, f32::NAN, f32::INFINITY] {
            assert_eq!(
                refit_surface_only_local(pts(), &f, scale).unwrap_err(),
                Error::Degenerate(Degeneracy::Coincident)
            );
        }
    }

    #[test]
    fn metrics_follow_their_definitions() {
        // actual 0,0,2,2 around mean 1; fitted all 1 -> residuals -1,-1,1,1.
        let pts = [
            [0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0],
            [2.0, 0.0, 0.0],
            [2.0, 0.0, 0.0],
        ];
        let m = metrics(pts.iter().copied(), |p| (p[0], 1.0));
        assert_eq!((m.rmse_mm, m.mae_mm, m.r2, m.count), (1.0, 1.0, 0.0, 4));
    }

    #[test]
    fn a_line_of_points_is_singular() {
        let f = camera_frame([0.0; 3]);
        let line = (0..50).map(|i| [i as f32, 0.0, 300.0 + i as f32]);
        assert_eq!(
            fit_surface(line, &f).unwrap_err(),
            Error::Degenerate(Degeneracy::SingularSystem)
        );
        let few = [[0.0, 0.0, 1.0]; 5];
        assert_eq!(
            fit_surface(few.iter().copied(), &f).unwrap_err(),
            Error::TooFewPoints { needed: 6, got: 5 }
        );
    }

    /// Found by tests/tests/degenerate.rs: points within 1e-5 mm of one place (f32 rounding
    /// at 200 mm), in a frame centred on them, gave an `Ok` quadric of pure noise.
    #[test]
    fn points_within_rounding_of_one_place_are_coincident() {
        let c = [-6.7e-6f32, 3.7e-6, 200.0];
        let f = Frame::from_normal(c, [-0.67, -0.28, -0.69], [1.0, 0.0, 0.0]).unwrap();
        let jitter = (0..200).map(|i| {
            let j = (i as f32 * 0.618).fract() - 0.5;
            [
                c[0] + 2e-5 * j,
                c[1] - 1e-5 * j * j,
                c[2] + 1.5e-5 * (i % 3) as f32,
            ]
        });
        assert_eq!(
            fit_surface(jitter, &f).unwrap_err(),
            Error::Degenerate(Degeneracy::Coincident)
        );
    }

    /// Found by the `fit_quadric` fuzz target: finite but huge coordinates gave an `Ok` fit
    /// with an infinite RMSE.
    #[test]
    fn residuals_too_large_to_square_are_non_finite_input() {
        let f = camera_frame([0.0; 3]);
        // A checkerboard of heights +-1e27 mm: finite coefficients, residuals whose squares
        // overflow f32.
        let pts = (0..36).map(|i| {
            let (u, v) = ((i % 6) as f32, (i / 6) as f32);
            let w = if (i % 6 + i / 6) % 2 == 0 {
                1.0e27
            } else {
                -1.0e27
            };
            [u, v, w]
        });
        assert_eq!(fit_surface(pts, &f).unwrap_err(), Error::NonFiniteInput);
    }

    #[test]
    fn normal_of_a_plane_faces_the_camera() {
        let s = QuadricSurface {
            frame: camera_frame([0.0, 0.0, 300.0]),
            coeffs: [0.0; 6],
        };
        let n = s.normal_at(0.0, 0.0).unwrap();
        assert_eq!(n, [0.0, 0.0, -1.0]);
    }
}
