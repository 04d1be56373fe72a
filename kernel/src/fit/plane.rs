//! Plane fits: total least squares (the default) and the paper's `z = a x + b y + c`
//! regression (Algorithm S2, Eqs. 2-4), kept for the `paper` mode.
//!
//! Total least squares takes the eigenvector of the smallest eigenvalue of the centred
//! covariance: it minimises orthogonal distances and is unbiased for tilted mouths, where the
//! `z`-regression (vertical residuals only) is not.

use crate::error::{Degeneracy, Error};
use crate::geom::{self, dot, sub, towards_camera};

/// Relative spread below which the cloud counts as collinear (second eigenvalue / largest).
const COLLINEAR_RATIO: f32 = 1.0e-5;
/// How far (a factor) the second eigenvalue must clear the collinearity bounds for
/// [`fit_tls`] to skip measuring the spread across the main axis point by point.
const CLEARLY_PLANAR: f32 = 1000.0;
/// Spread (largest eigenvalue, mm²) below which the cloud counts as coincident.
const COINCIDENT_MM2: f32 = 1.0e-8;

/// A plane through `point_mm` with unit `normal` oriented towards the camera.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Plane {
    /// A point on the plane (the centroid of the fitted points), mm.
    pub point_mm: [f32; 3],
    /// Unit normal, oriented towards the camera (`normal · point < 0`).
    pub normal: [f32; 3],
}

impl Plane {
    /// Signed distance, mm: positive on the camera side.
    #[inline]
    pub fn signed_distance_mm(&self, p_mm: [f32; 3]) -> f32 {
        dot(sub(p_mm, self.point_mm), self.normal)
    }
}

/// A total-least-squares plane and how well it fits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlaneFit {
    /// The plane.
    pub plane: Plane,
    /// RMS orthogonal distance of the points, mm (√ of the smallest eigenvalue).
    pub rms_mm: f32,
    /// Covariance eigenvalues ascending, mm².
    pub eigenvalues_mm2: [f32; 3],
    /// Eigenvectors matching `eigenvalues_mm2` (the last is the direction of largest spread).
    pub axes: [[f32; 3]; 3],
    /// Points used.
    pub count: u32,
}

/// Mean squared distance of `points` from the line through `mean_mm` along the unit `axis`,
/// mm², measured point by point. The covariance's f32 sums leave about `sqrt(n) * eps` of the
/// largest spread in the smaller eigenvalues (1e-5 of it for 2,500 points at two places, as
/// much as [`COLLINEAR_RATIO`] allows), so collinearity is judged on this instead.
fn spread_across_mm2<I: Iterator<Item = [f32; 3]>>(
    points: I,
    mean_mm: [f32; 3],
    axis: [f32; 3],
) -> f32 {
    let (mut sum, mut n) = (0.0f32, 0u32);
    for p in points {
        let d = sub(p, mean_mm);
        let along = dot(d, axis);
        let across = sub(d, geom::scale(axis, along));
        sum += dot(across, across);
        n += 1;
    }
    sum / n.max(1) as f32
}

/// Spread a cloud around `mean_mm` needs in a direction before it counts, mm²: the square of
/// 16 f32 ulps at that distance from the camera (3.8e-4 mm at 200 mm). Below it the
/// coordinates' own rounding makes a line (or a point) look like a plane: three points on a
/// 3 µm segment at 200 mm are off the line by a fifth of their spread.
fn rounding_floor_mm2(mean_mm: [f32; 3]) -> f32 {
    let reach = libm::fabsf(mean_mm[0])
        .max(libm::fabsf(mean_mm[1]))
        .max(libm::fabsf(mean_mm[2]))
        .max(1.0);
    let r = 16.0 * f32::EPSILON * reach;
    r * r
}

/// Total-least-squares plane through at least 3 non-collinear points.
pub fn fit_tls<I: Iterator<Item = [f32; 3]> + Clone>(points: I) -> Result<PlaneFit, Error> {
    let m = geom::moments(points.clone())?;
    if m.count < 3 {
        return Err(Error::TooFewPoints {
            needed: 3,
            got: m.count,
        });
    }
    let (vals, vecs) = geom::sym_eigen3(m.cov_mm2)?;
    let floor = rounding_floor_mm2(m.mean_mm);
    if !(vals[2] > COINCIDENT_MM2) || !(vals[2] > floor) {
        return Err(Error::Degenerate(Degeneracy::Coincident));
    }
    // The point-by-point measure is needed only near the threshold: a second eigenvalue a
    // thousand times above both bounds is far beyond the sums' rounding (about 1e-5 of the
    // largest one), and the spread across the main axis is at least that eigenvalue less it.
    let clearly_planar = vals[1] > CLEARLY_PLANAR * (COLLINEAR_RATIO * vals[2]).max(floor);
    let across = if clearly_planar {
        vals[1]
    } else {
        spread_across_mm2(points, m.mean_mm, vecs[2])
    };
    if !(vals[1] > COLLINEAR_RATIO * vals[2])
        || !(across > COLLINEAR_RATIO * vals[2])
        || !(across > floor)
    {
        return Err(Error::Degenerate(Degeneracy::Collinear));
    }
    let normal = towards_camera(vecs[0], m.mean_mm);
    Ok(PlaneFit {
        plane: Plane {
            point_mm: m.mean_mm,
            normal,
        },
        rms_mm: crate::math::sqrt(vals[0].max(0.0)),
        eigenvalues_mm2: vals,
        axes: vecs,
        count: m.count,
    })
}

/// The paper's plane `z = a x + b y + c` by the (centred) normal equations.
/// Returns the plane and `[a, b, c]`.
pub fn fit_z_regression<I: Iterator<Item = [f32; 3]> + Clone>(
    points: I,
) -> Result<(Plane, [f32; 3]), Error> {
    let m = geom::moments(points.clone())?;
    if m.count < 3 {
        return Err(Error::TooFewPoints {
            needed: 3,
            got: m.count,
        });
    }
    let c = m.cov_mm2;
    let det = c[0][0] * c[1][1] - c[0][1] * c[0][1];
    let spread = c[0][0] + c[1][1];
    let floor = rounding_floor_mm2(m.mean_mm);
    if !(spread > COINCIDENT_MM2) || !(spread > floor) {
        return Err(Error::Degenerate(Degeneracy::Coincident));
    }
    // The x-y spread across its principal axis, measured point by point (see
    // `spread_across_mm2`: the determinant alone cancels to noise for points at two places).
    let angle = 0.5 * libm::atan2f(2.0 * c[0][1], c[0][0] - c[1][1]);
    let (sin, cos) = crate::math::sin_cos(angle);
    let axis = [cos, sin, 0.0];
    let flat = points.map(|p| [p[0], p[1], 0.0]);
    let mean_xy = [m.mean_mm[0], m.mean_mm[1], 0.0];
    let across = spread_across_mm2(flat, mean_xy, axis);
    if !(det > COLLINEAR_RATIO * spread * spread)
        || !(across > COLLINEAR_RATIO * spread)
        || !(across > floor)
    {
        return Err(Error::Degenerate(Degeneracy::Collinear));
    }
    let a = (c[0][2] * c[1][1] - c[1][2] * c[0][1]) / det;
    let b = (c[1][2] * c[0][0] - c[0][2] * c[0][1]) / det;
    let cz = m.mean_mm[2] - a * m.mean_mm[0] - b * m.mean_mm[1];
    let n = geom::normalize([a, b, -1.0]).ok_or(Error::NonFiniteInput)?;
    let plane = Plane {
        point_mm: m.mean_mm,
        normal: towards_camera(n, m.mean_mm),
    };
    Ok((plane, [a, b, cz]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::{norm, normalize};

    fn tilted(n: [f32; 3], origin: [f32; 3]) -> impl Iterator<Item = [f32; 3]> + Clone {
        let f = geom::Frame::from_normal(origin, n, [1.0, 0.0, 0.0]).unwrap();
        (0..100).map(move |i| {
            let (u, v) = ((i % 10) as f32 * 3.0 - 15.0, (i / 10) as f32 * 2.0 - 10.0);
            f.to_camera([u, v, 0.0])
        })
    }

    #[test]
    fn tls_recovers_a_tilted_plane_far_away() {
        let n = normalize([0.4, -0.3, -1.0]).unwrap();
        let fit = fit_tls(tilted(n, [30.0, -20.0, 450.0])).unwrap();
        assert!(
            norm(sub(fit.plane.normal, n)) < 1e-4,
            "{:?}",
            fit.plane.normal
        );
        assert!(fit.rms_mm < 1e-3);
    }

    #[test]
    fn regression_matches_tls_without_noise() {
        let n = normalize([0.2, 0.1, -1.0]).unwrap();
        let (p, abc) = fit_z_regression(tilted(n, [0.0, 0.0, 300.0])).unwrap();
        assert!(norm(sub(p.normal, n)) < 1e-4);
        assert!((abc[0] - 0.2).abs() < 1e-3 && (abc[1] - 0.1).abs() < 1e-3);
    }

    /// Found by tests/tests/degenerate.rs: 2,500 points at the two ends of a 57 mm segment
    /// left a covariance whose middle eigenvalue was 1.3e-5 of the largest (f32 rounding of
    /// the sums), so a plane was fitted through a line.
    #[test]
    fn many_points_at_two_places_are_collinear() {
        let (a, b) = ([19.244759f32, -3.8, 185.2], [-19.2, 3.81, 214.8]);
        let two = || (0..2501).map(move |i| if i % 2 == 0 { a } else { b });
        assert_eq!(
            fit_tls(two()).unwrap_err(),
            Error::Degenerate(Degeneracy::Collinear)
        );
        assert_eq!(
            fit_z_regression(two()).unwrap_err(),
            Error::Degenerate(Degeneracy::Collinear)
        );
    }

    /// Found by tests/tests/degenerate.rs: three points on a 3 µm segment at 200 mm, whose
    /// f32 rounding put them off the line by a fifth of their spread.
    #[test]
    fn a_line_shorter_than_rounding_noise_is_collinear() {
        let d = normalize([0.58, 0.007, 0.81]).unwrap();
        let line = || {
            (0..3).map(move |i| {
                let t = (i as f32 - 1.0) * 1.6e-3;
                [-0.00137 + t * d[0], 2.7e-7 + t * d[1], 199.9981 + t * d[2]]
            })
        };
        assert_eq!(
            fit_tls(line()).unwrap_err(),
            Error::Degenerate(Degeneracy::Collinear)
        );
    }

    #[test]
    fn degenerate_inputs_are_typed_errors() {
        let line = (0..10).map(|i| [i as f32, 2.0 * i as f32, 300.0 + i as f32]);
        assert_eq!(
            fit_tls(line).unwrap_err(),
            Error::Degenerate(Degeneracy::Collinear)
        );
        let same = core::iter::repeat_n([1.0, 2.0, 300.0], 5);
        assert_eq!(
            fit_tls(same).unwrap_err(),
            Error::Degenerate(Degeneracy::Coincident)
        );
        let two = [[0.0; 3], [1.0, 0.0, 0.0]];
        assert_eq!(
            fit_tls(two.iter().copied()).unwrap_err(),
            Error::TooFewPoints { needed: 3, got: 2 }
        );
        let nan = [[0.0; 3], [f32::NAN, 0.0, 0.0], [0.0, 1.0, 0.0]];
        assert_eq!(
            fit_tls(nan.iter().copied()).unwrap_err(),
            Error::NonFiniteInput
        );
        let empty = core::iter::empty();
        assert_eq!(
            fit_tls(empty).unwrap_err(),
            Error::TooFewPoints { needed: 1, got: 0 }
        );
    }
}
