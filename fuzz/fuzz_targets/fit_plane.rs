//! `fit_plane`: arbitrary small clouds into the total-least-squares plane and the paper's
//! `z = a x + b y + c` regression.
//!
//! Asserts:
//! - a finite plane or a typed error: `NonFiniteInput` exactly when a point is not finite (or
//!   when coordinates overflow: beyond 1e15 mm for the moments, 1e8 mm for the regression's
//!   products), `TooFewPoints { 3, n }` below 3 points (`{ 1, 0 }` when empty), else
//!   `Degenerate` / `NotConverged`;
//! - three passes over the cloud, no more (the moments, then the spread across the main axis);
//! - an `Ok` TLS plane: unit normal facing the camera, orthonormal axes, ascending
//!   eigenvalues, `rms = sqrt(λ_min)`, and it really is the least-squares plane: its mean
//!   squared orthogonal distance (in f64) is within a rounding bound of the smallest of the
//!   three axis-aligned planes through the centroid;
//! - an `Ok` regression plane: finite, unit normal facing the camera, `n ∝ (a, b, -1)`.
#![no_main]
// Per-axis loops over several parallel arrays read better indexed than zipped.
#![allow(clippy::needless_range_loop)]

use libfuzzer_sys::fuzz_target;
use mouthpose_fuzz::check::{finite, is_unit, within_passes};
use mouthpose_fuzz::input::{cloud, PlaneInput};
use mouthpose_kernel::fit::plane::{fit_tls, fit_z_regression};
use mouthpose_kernel::Error;

const EPS: f64 = f32::EPSILON as f64;

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Errors every finite input may get; `NonFiniteInput` only from coordinates beyond
/// `overflow_mm`, where the moments (TLS: squares) or their products (regression: fourth
/// powers) overflow f32.
fn assert_typed(what: &str, e: Error, pts: &[[f32; 3]], overflow_mm: f32) {
    let all_finite = pts.iter().all(|p| finite(*p));
    let max_abs = pts.iter().flatten().fold(0.0f32, |m, v| m.max(v.abs()));
    match e {
        Error::NonFiniteInput => assert!(
            !all_finite || max_abs > overflow_mm,
            "{what}: NonFiniteInput for finite points up to {max_abs} mm"
        ),
        _ if !all_finite => panic!("{what}: {e:?} for a non-finite point, not NonFiniteInput"),
        // An empty cloud fails in the moments, which need 1 point (the kernel's own test).
        Error::TooFewPoints { needed, got } => assert!(
            got as usize == pts.len() && (needed == 3 || (needed, got) == (1, 0)),
            "{what}: {e:?} for {} points",
            pts.len()
        ),
        _ if pts.len() < 3 => panic!("{what}: {e:?} for {} points", pts.len()),
        Error::Degenerate(_) | Error::NotConverged(_) => {}
        other => panic!("{what}: unexpected error {other:?}"),
    }
}

fuzz_target!(|input: PlaneInput| {
    let pts = cloud(&input.points);
    let n = pts.len();
    match within_passes("fit_tls", &pts, 3, |it| fit_tls(it)) {
        Ok(f) => {
            assert_eq!(f.count as usize, n);
            let p = &f.plane;
            assert!(finite(p.point_mm) && finite(p.normal), "{f:?}");
            assert!(is_unit(p.normal, 1e-4), "normal not unit: {f:?}");
            assert!(
                dot(p.normal, p.point_mm) <= 0.0,
                "normal faces away from the camera: {f:?}"
            );
            assert!(
                finite(f.eigenvalues_mm2) && f.rms_mm.is_finite() && f.rms_mm >= 0.0,
                "{f:?}"
            );
            let ev = f.eigenvalues_mm2;
            assert!(
                ev[0] <= ev[1] && ev[1] <= ev[2],
                "eigenvalues not ascending: {f:?}"
            );
            assert_eq!(f.rms_mm, ev[0].max(0.0).sqrt());
            for i in 0..3 {
                assert!(is_unit(f.axes[i], 1e-3), "axis {i} not unit: {f:?}");
                for j in 0..i {
                    assert!(
                        dot(f.axes[i], f.axes[j]).abs() < 1e-3,
                        "axes not orthogonal: {f:?}"
                    );
                }
            }
            // Least squares, checked in f64 on the f32 inputs.
            let p64: Vec<[f64; 3]> = pts.iter().map(|p| p.map(f64::from)).collect();
            let nf = n as f64;
            let mean: [f64; 3] = [0, 1, 2].map(|a| p64.iter().map(|p| p[a]).sum::<f64>() / nf);
            let var: [f64; 3] =
                [0, 1, 2].map(|a| p64.iter().map(|p| (p[a] - mean[a]).powi(2)).sum::<f64>() / nf);
            let trace = var.iter().sum::<f64>();
            let (q, nn) = (p.point_mm.map(f64::from), p.normal.map(f64::from));
            let msd = p64
                .iter()
                .map(|x| {
                    ((x[0] - q[0]) * nn[0] + (x[1] - q[1]) * nn[1] + (x[2] - q[2]) * nn[2]).powi(2)
                })
                .sum::<f64>()
                / nf;
            let best_axis = var.iter().copied().fold(f64::INFINITY, f64::min);
            let shift2: f64 = (0..3).map(|a| (q[a] - mean[a]).powi(2)).sum();
            // f32 moments err by <= n eps of the trace (running sums); the eigen-solver finds
            // the minimum of the perturbed quadratic form; the f32 centroid adds its offset².
            let tol = 2.0 * (nf + 16.0) * EPS * trace + 2.0 * shift2 + 1e-30;
            assert!(
                msd <= best_axis + tol,
                "TLS plane is not least squares: msd {msd:e} > axis plane {best_axis:e} + {tol:e}: {f:?}"
            );
        }
        Err(e) => assert_typed("fit_tls", e, &pts, 1e15),
    }
    match within_passes("fit_z_regression", &pts, 3, |it| fit_z_regression(it)) {
        Ok((plane, abc)) => {
            assert!(
                finite(plane.point_mm) && finite(plane.normal) && finite(abc),
                "{plane:?} {abc:?}"
            );
            assert!(is_unit(plane.normal, 1e-4), "normal not unit: {plane:?}");
            assert!(
                dot(plane.normal, plane.point_mm) <= 0.0,
                "faces away: {plane:?}"
            );
            // n is parallel to (a, b, -1).
            let g = [abc[0], abc[1], -1.0];
            let gn = dot(g, g).sqrt();
            let c = dot(g, plane.normal).abs() / gn;
            assert!(
                (c - 1.0).abs() < 1e-4,
                "normal not along (a, b, -1): {plane:?} {abc:?}"
            );
        }
        Err(e) => assert_typed("fit_z_regression", e, &pts, 1e8),
    }
});
