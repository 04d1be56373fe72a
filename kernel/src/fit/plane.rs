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

/// Total-least-squares plane through at least 3 non-collinear points.
pub fn fit_tls<I: Iterator<Item = [f32; 3]> + Clone>(points: I) -> Result<PlaneFit, Error> {
    let m = geom::moments(points)?;
    if m.count < 3 {
        return Err(Error::TooFewPoints {
            needed: 3,
            got: m.count,
        });
    }
    let (vals, vecs) = geom::sym_eigen3(m.cov_mm2)?;
    if !(vals[2] > COINCIDENT_MM2) {
        return Err(Error::Degenerate(Degeneracy::Coincident));
    }
    if !(vals[1] > COLLINEAR_RATIO * vals[2]) {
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
    let m = geom::moments(points)?;
    if m.count < 3 {
        return Err(Error::TooFewPoints {
            needed: 3,
            got: m.count,
        });
    }
    let c = m.cov_mm2;
    let det = c[0][0] * c[1][1] - c[0][1] * c[0][1];
    let spread = c[0][0] + c[1][1];
    if !(spread > COINCIDENT_MM2) {
        return Err(Error::Degenerate(Degeneracy::Coincident));
    }
    if !(det > COLLINEAR_RATIO * spread * spread) {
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
