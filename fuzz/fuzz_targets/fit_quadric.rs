//! `fit_quadric`: arbitrary small clouds, and samples of a generating quadric over an arbitrary
//! frame, into the quadric height-field fit and its metrics.
//!
//! Asserts:
//! - a finite surface with finite metrics, or a typed error: `NonFiniteInput` exactly when a
//!   point is not finite, `TooFewPoints { 6, n }` below 6 points, else `Degenerate`;
//! - at most four passes over the cloud (scale, normal equations, metrics);
//! - `Ok` metrics are consistent: `0 <= MAE <= RMSE`, `R² <= 1`, `count = n`, and the RMSE is
//!   the RMS of `residual_mm` over the points (recomputed here);
//! - the normal at the frame origin, when defined, is a finite unit vector facing the camera.
#![no_main]
// Per-axis loops over several parallel arrays read better indexed than zipped.
#![allow(clippy::needless_range_loop)]

use libfuzzer_sys::fuzz_target;
use mouthpose_fuzz::check::{finite, is_unit, within_passes};
use mouthpose_fuzz::input::{cloud, PointIn, QuadricInput, SurfaceSample, QUADRIC_COEFF_UNITS};
use mouthpose_kernel::fit::quadric::{fit_surface, QuadricSurface};
use mouthpose_kernel::geom::Frame;
use mouthpose_kernel::Error;

fuzz_target!(|input: QuadricInput| {
    let origin = [0, 1, 2].map(|a| f32::from(input.origin[a]) * 0.1 + [0.0, 0.0, 300.0][a]);
    let Some(frame) = Frame::from_normal(
        origin,
        input.normal.map(f32::from),
        input.x_hint.map(f32::from),
    ) else {
        return;
    };
    let truth = QuadricSurface {
        frame,
        coeffs: [0, 1, 2, 3, 4, 5].map(|k| f32::from(input.coeffs[k]) * QUADRIC_COEFF_UNITS[k]),
    };
    // Samples on the surface, with the other points spliced in where they came.
    let mut others: Vec<PointIn> = Vec::new();
    let mut order = Vec::new();
    for s in &input.samples {
        match *s {
            SurfaceSample::On { u, v, noise } => {
                let (u, v) = (f32::from(u) * 0.01, f32::from(v) * 0.01);
                let mut p = truth.point_at(u, v);
                let dz = f32::from(noise) * 0.01;
                for a in 0..3 {
                    p[a] += dz * frame.z[a];
                }
                order.push(Ok(p));
            }
            SurfaceSample::Point(p) => {
                order.push(Err(others.len()));
                others.push(p);
            }
        }
    }
    let other_pts = cloud(&others);
    let pts: Vec<[f32; 3]> = order
        .into_iter()
        .map(|o| match o {
            Ok(p) => p,
            Err(i) => other_pts[i],
        })
        .collect();
    let n = pts.len();
    let all_finite = pts.iter().all(|p| finite(*p));
    match within_passes("fit_surface", &pts, 4, |it| fit_surface(it, &frame)) {
        Ok((s, m)) => {
            assert!(all_finite, "Ok for non-finite points");
            assert!(finite(s.coeffs), "coefficients {s:?}");
            assert_eq!(s.frame, frame);
            assert_eq!(m.count as usize, n);
            assert!(
                m.rmse_mm.is_finite() && m.mae_mm.is_finite() && m.r2.is_finite(),
                "an Ok fit with non-finite metrics: {m:?} {s:?}"
            );
            assert!(
                // Squares below f32::MIN_POSITIVE are subnormal: an RMSE under its square
                // root (1.1e-19 mm) can read below the MAE (`regression_subnormal_mae`).
                m.mae_mm >= 0.0 && m.mae_mm <= m.rmse_mm * (1.0 + 1e-4) + f32::MIN_POSITIVE.sqrt(),
                "MAE > RMSE: {m:?}"
            );
            assert!(m.r2 <= 1.0 + 1e-6, "R² > 1: {m:?}");
            let ss: f64 = pts
                .iter()
                .map(|p| f64::from(s.residual_mm(*p)).powi(2))
                .sum();
            let rmse = (ss / n as f64).sqrt();
            // A running f32 sum of n positive terms errs by <= n eps / 2, relative; residuals
            // below sqrt(f32::MIN_POSITIVE) = 1.1e-19 mm square to subnormals, so an RMSE that
            // small is only good to about that (`regression_subnormal_rmse`: 3.7e-23 against
            // 4.2e-23 mm).
            let tol = rmse * (n as f64 * f64::from(f32::EPSILON) + 1e-6)
                + f64::from(f32::MIN_POSITIVE).sqrt();
            assert!(
                (f64::from(m.rmse_mm) - rmse).abs() <= tol,
                "RMSE {} is not the RMS residual {rmse}: {s:?}",
                m.rmse_mm
            );
            if let Some(nrm) = s.normal_at(0.0, 0.0) {
                assert!(finite(nrm) && is_unit(nrm, 1e-3), "normal {nrm:?}");
                let at = s.point_at(0.0, 0.0);
                let d = nrm[0] * at[0] + nrm[1] * at[1] + nrm[2] * at[2];
                assert!(
                    d <= 0.0,
                    "normal faces away from the camera: {nrm:?} at {at:?}"
                );
            }
        }
        Err(Error::NonFiniteInput) => {
            let max_abs = pts.iter().flatten().fold(0.0f32, |m, v| m.max(v.abs()));
            assert!(
                !all_finite || max_abs > 1e15,
                "NonFiniteInput for finite points up to {max_abs}"
            );
        }
        Err(e) if !all_finite => panic!("{e:?} for a non-finite point, not NonFiniteInput"),
        Err(Error::TooFewPoints { needed, got }) => assert_eq!((needed, got as usize), (6, n)),
        Err(e) if n < 6 => panic!("{e:?} for {n} points"),
        Err(Error::Degenerate(_)) => {}
        Err(e) => panic!("unexpected error {e:?}"),
    }
});
