//! The kernel's quadric surface fit and its metrics (paper Algorithm S1, Eqs. 12-15) against
//! the `f64` reference, in the frames the estimators use (camera axes at the cloud's mean, and
//! a tilted frame near it), with invariants and typed errors.

// Per-axis loops over several parallel arrays read better indexed than zipped.
#![allow(clippy::needless_range_loop)]

use mouthpose_kernel::fit::quadric::fit_surface;
use mouthpose_kernel::geom::Frame;
use mouthpose_kernel::{Degeneracy, Error};
use mouthpose_tests::gen::{
    all_to_f32, any_unit_vector, facing_normal, gaussian, plane_basis, rotate,
};
use mouthpose_tests::plane::centroid;
use mouthpose_tests::quadric as refq;
use mouthpose_tests::tolerance::{self, METRIC_SUM_REL};
use proptest::prelude::*;

/// A quadric patch in camera coordinates and the frame to fit it in.
#[derive(Debug, Clone)]
struct Case {
    points: Vec<[f32; 3]>,
    frame: Frame,
}

fn f64v(a: [f32; 3]) -> [f64; 3] {
    a.map(f64::from)
}

/// Local coordinates of a camera-frame point in `frame`, in `f64` (the frame's `f32` axes
/// taken exactly).
fn local(frame: &Frame, p: [f32; 3]) -> [f64; 3] {
    let o = f64v(frame.origin_mm);
    let d = [
        f64::from(p[0]) - o[0],
        f64::from(p[1]) - o[1],
        f64::from(p[2]) - o[2],
    ];
    let dot =
        |a: [f32; 3]| d[0] * f64::from(a[0]) + d[1] * f64::from(a[1]) + d[2] * f64::from(a[2]);
    [dot(frame.x), dot(frame.y), dot(frame.z)]
}

/// Surface in a generating frame (random camera-facing tilt up to 50 degrees, origin at
/// 200-500 mm), patch half-extents 5-40 mm, lip-like curvatures (|c3..c5| <= 0.03 / mm),
/// noise 0-0.5 mm, 8-2000 points; fitted either in camera axes at the points' mean (paper
/// mode) or in the generating axes at an origin up to 5 mm off the patch centre (robust mode).
fn case() -> impl Strategy<Value = Case> {
    (
        facing_normal(50f64.to_radians()),
        (-150.0..150.0f64, -120.0..120.0f64, 200.0..500.0f64),
        (5.0..40.0f64, 5.0..40.0f64),
        (
            -5.0..5.0f64,
            -0.5..0.5f64,
            -0.5..0.5f64,
            -0.03..0.03f64,
            -0.03..0.03f64,
            -0.03..0.03f64,
        ),
        prop_oneof![Just(0.0), 0.0..0.5f64],
        prop::collection::vec(
            (-1.0..1.0f64, -1.0..1.0f64, 0.0..1.0f64, 0.0..1.0f64),
            8..=2000,
        ),
        (any::<bool>(), (-5.0..5.0f64, -5.0..5.0f64, -5.0..5.0f64)),
    )
        .prop_map(|(n, o, (hu, hv), c, sigma, unit, (paper, off))| {
            let (ux, uy) = plane_basis(n);
            let c = [c.0, c.1, c.2, c.3, c.4, c.5];
            let pts: Vec<[f64; 3]> = unit
                .iter()
                .map(|&(s, t, g1, g2)| {
                    let (u, v) = (s * hu, t * hv);
                    let w = c[0]
                        + c[1] * u
                        + c[2] * v
                        + c[3] * u * u
                        + c[4] * u * v
                        + c[5] * v * v
                        + sigma * gaussian(g1, g2);
                    [
                        o.0 + u * ux[0] + v * uy[0] + w * n[0],
                        o.1 + u * ux[1] + v * uy[1] + w * n[1],
                        o.2 + u * ux[2] + v * uy[2] + w * n[2],
                    ]
                })
                .collect();
            let points = all_to_f32(&pts);
            let frame = if paper {
                let m = centroid(&pts).map(|v| v as f32);
                Frame {
                    origin_mm: m,
                    x: [1.0, 0.0, 0.0],
                    y: [0.0, 1.0, 0.0],
                    z: [0.0, 0.0, 1.0],
                }
            } else {
                let origin = [
                    (o.0 + off.0) as f32,
                    (o.1 + off.1) as f32,
                    (o.2 + off.2) as f32,
                ];
                Frame::from_normal(origin, n.map(|v| v as f32), ux.map(|v| v as f32)).unwrap()
            };
            Case { points, frame }
        })
}

/// Condition number of the design `[1, u, v, u^2, uv, v^2]` with `u`, `v` about the frame
/// origin scaled by their RMS radius (the kernel's documented working coordinates).
fn design_condition(loc: &[[f64; 3]]) -> f64 {
    let s = (loc.iter().map(|l| l[0] * l[0] + l[1] * l[1]).sum::<f64>() / loc.len() as f64).sqrt();
    // kappa(A) = sqrt(kappa(A^T A)); the 6x6 Gram matrix in f64 resolves kappa(A) up to ~1e7.
    let mut g = nalgebra::Matrix6::<f64>::zeros();
    for l in loc {
        let (u, v) = (l[0] / s, l[1] / s);
        let row = nalgebra::Vector6::new(1.0, u, v, u * u, u * v, v * v);
        g += row * row.transpose();
    }
    let ev = g.symmetric_eigenvalues();
    (ev.max() / ev.min().max(f64::MIN_POSITIVE)).sqrt()
}

fn height(c: &[f32; 6], u: f64, v: f64) -> f64 {
    let c = c.map(f64::from);
    c[0] + c[1] * u + c[2] * v + c[3] * u * u + c[4] * u * v + c[5] * v * v
}

proptest! {
    #![proptest_config(ProptestConfig { cases: mouthpose_tests::gen::cases(96), ..ProptestConfig::default() })]

    /// Fitted heights at every point, coefficients (in height units at the patch's RMS
    /// radius) and the metrics agree with the reference.
    #[test]
    fn surface_and_metrics_match_reference(c in case()) {
        let (surf, m) = fit_surface(c.points.iter().copied(), &c.frame).unwrap();
        let loc: Vec<[f64; 3]> = c.points.iter().map(|p| local(&c.frame, *p)).collect();
        let r = refq::fit(&loc).unwrap();
        let kappa = design_condition(&loc);
        let w_rms = (loc.iter().map(|l| l[2] * l[2]).sum::<f64>() / loc.len() as f64).sqrt();
        let tol = tolerance::quadric_height_mm(kappa, w_rms);
        let mut worst: f64 = 0.0;
        for l in &loc {
            worst = worst.max((height(&surf.coeffs, l[0], l[1]) - r.z_at(l[0], l[1])).abs());
        }
        prop_assert!(worst <= tol, "height off by {:e} mm > {:e} (kappa {:.1}, w_rms {:.2})", worst, tol, kappa, w_rms);
        // Coefficients about the frame origin, each weighted by the RMS radius to its degree:
        // the height change it makes at the edge of the data.
        let s = (loc.iter().map(|l| l[0] * l[0] + l[1] * l[1]).sum::<f64>() / loc.len() as f64).sqrt();
        let deg = [0, 1, 1, 2, 2, 2];
        let coeff_tol = tolerance::quadric_coeff_mm(kappa, w_rms);
        for (k, (kc, rc)) in surf.coeffs.iter().zip(&r.coeffs).enumerate() {
            let d = (f64::from(*kc) - rc).abs() * s.powi(deg[k]);
            prop_assert!(d <= coeff_tol, "c{}: kernel {} ref {} ({:e} mm > {:e})", k, kc, rc, d, coeff_tol);
        }
        // Metrics: the kernel's residuals differ from the reference's by at most `tol` each.
        let n = loc.len() as f64;
        prop_assert_eq!(m.count as usize, loc.len());
        prop_assert!((f64::from(m.rmse_mm) - r.rmse_mm).abs() <= tol + METRIC_SUM_REL * r.rmse_mm, "rmse {} vs {}", m.rmse_mm, r.rmse_mm);
        prop_assert!((f64::from(m.mae_mm) - r.mae_mm).abs() <= tol + METRIC_SUM_REL * r.mae_mm, "mae {} vs {}", m.mae_mm, r.mae_mm);
        prop_assert!(f64::from(m.mae_mm) <= f64::from(m.rmse_mm) * (1.0 + METRIC_SUM_REL));
        let mean_w = loc.iter().map(|l| l[2]).sum::<f64>() / n;
        let var_w = loc.iter().map(|l| (l[2] - mean_w).powi(2)).sum::<f64>() / n;
        if let Some(r2) = r.r_squared {
            // R^2 = 1 - rmse^2 / var: first-order error propagation of the rmse difference.
            let r2_tol = (2.0 * r.rmse_mm * tol + tol * tol) / var_w + 2.0 * METRIC_SUM_REL;
            prop_assert!((f64::from(m.r2) - r2).abs() <= r2_tol, "r2 {} vs {} (tol {:e})", m.r2, r2, r2_tol);
        }
    }

    /// Moving the cloud and the frame together leaves the coefficients alone; permuting the
    /// points changes nothing beyond rounding.
    #[test]
    fn translation_and_permutation_invariance(c in case(), t in (-40.0..40.0f32, -40.0..40.0f32, -40.0..40.0f32), seed in any::<u64>()) {
        let moved: Vec<[f32; 3]> = c.points.iter().map(|p| [p[0] + t.0, p[1] + t.1, p[2] + t.2]).collect();
        let mut f2 = c.frame;
        f2.origin_mm = [f2.origin_mm[0] + t.0, f2.origin_mm[1] + t.1, f2.origin_mm[2] + t.2];
        let mut perm = c.points.clone();
        let mut s = seed | 1;
        for i in (1..perm.len()).rev() {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            perm.swap(i, (s >> 33) as usize % (i + 1));
        }
        let (a, _) = fit_surface(c.points.iter().copied(), &c.frame).unwrap();
        let (b, _) = fit_surface(moved.iter().copied(), &f2).unwrap();
        let (p, _) = fit_surface(perm.iter().copied(), &c.frame).unwrap();
        let loc: Vec<[f64; 3]> = c.points.iter().map(|q| local(&c.frame, *q)).collect();
        let loc2: Vec<[f64; 3]> = moved.iter().map(|q| local(&f2, *q)).collect();
        let w_rms = (loc.iter().map(|l| l[2] * l[2]).sum::<f64>() / loc.len() as f64).sqrt();
        let tol_a = tolerance::quadric_height_mm(design_condition(&loc), w_rms);
        let tol_b = tolerance::quadric_height_mm(design_condition(&loc2), w_rms);
        // Both translated inputs were rounded to f32: the references differ by that much.
        let ra = refq::fit(&loc).unwrap();
        let rb = refq::fit(&loc2).unwrap();
        for (l, l2) in loc.iter().zip(&loc2) {
            let input_shift = (ra.z_at(l[0], l[1]) - rb.z_at(l2[0], l2[1])).abs() + (l[2] - l2[2]).abs();
            let d = (height(&a.coeffs, l[0], l[1]) - height(&b.coeffs, l2[0], l2[1])).abs();
            prop_assert!(d <= tol_a + tol_b + input_shift, "translation: {:e} mm", d);
            let dp = (height(&a.coeffs, l[0], l[1]) - height(&p.coeffs, l[0], l[1])).abs();
            prop_assert!(dp <= 2.0 * tol_a, "permutation: {:e} mm", dp);
        }
    }

    /// Rotating the cloud and the frame together about the frame origin leaves the surface
    /// (its heights over local coordinates) alone.
    #[test]
    fn rotation_invariance(c in case(), axis in any_unit_vector(), angle in -3.0..3.0f64) {
        let o = f64v(c.frame.origin_mm);
        let turn = |p: [f64; 3]| {
            let r = rotate(axis, angle, [p[0] - o[0], p[1] - o[1], p[2] - o[2]]);
            [r[0] + o[0], r[1] + o[1], r[2] + o[2]]
        };
        let turned: Vec<[f32; 3]> = c.points.iter().map(|p| turn(f64v(*p)).map(|v| v as f32)).collect();
        let axis32 = |a: [f32; 3]| rotate(axis, angle, f64v(a)).map(|v| v as f32);
        let f2 = Frame { origin_mm: c.frame.origin_mm, x: axis32(c.frame.x), y: axis32(c.frame.y), z: axis32(c.frame.z) };
        let (a, _) = fit_surface(c.points.iter().copied(), &c.frame).unwrap();
        let (b, _) = fit_surface(turned.iter().copied(), &f2).unwrap();
        let loc: Vec<[f64; 3]> = c.points.iter().map(|q| local(&c.frame, *q)).collect();
        let loc2: Vec<[f64; 3]> = turned.iter().map(|q| local(&f2, *q)).collect();
        let w_rms = (loc.iter().map(|l| l[2] * l[2]).sum::<f64>() / loc.len() as f64).sqrt();
        let tol = tolerance::quadric_height_mm(design_condition(&loc), w_rms)
            + tolerance::quadric_height_mm(design_condition(&loc2), w_rms);
        let ra = refq::fit(&loc).unwrap();
        let rb = refq::fit(&loc2).unwrap();
        for (l, l2) in loc.iter().zip(&loc2) {
            // Rounding the turned points and axes to f32 moves the references this much.
            let input_shift = (ra.z_at(l[0], l[1]) - rb.z_at(l2[0], l2[1])).abs();
            let d = (height(&a.coeffs, l[0], l[1]) - height(&b.coeffs, l2[0], l2[1])).abs();
            prop_assert!(d <= tol + input_shift, "rotation: {:e} mm > {:e} + {:e}", d, tol, input_shift);
        }
    }

    /// Too few points, a single spot, (u, v) on a line or on a circle (both make the quadric
    /// columns dependent) and NaN are typed errors, never Ok.
    #[test]
    fn degenerate_inputs_are_typed_errors(
        o in (-100.0..100.0f32, -100.0..100.0f32, 250.0..450.0f32),
        n in 12usize..300,
        r in 3.0..30.0f32,
        dir in -3.0..3.0f32,
    ) {
        let frame = Frame { origin_mm: [o.0, o.1, o.2], x: [1.0, 0.0, 0.0], y: [0.0, 1.0, 0.0], z: [0.0, 0.0, 1.0] };
        for k in 0..6usize {
            let pts: Vec<[f32; 3]> = (0..k).map(|i| [o.0 + i as f32, o.1 + (i * i) as f32, o.2]).collect();
            prop_assert_eq!(fit_surface(pts.iter().copied(), &frame).unwrap_err(), Error::TooFewPoints { needed: 6, got: k as u32 });
        }
        let spot = vec![[o.0, o.1, o.2 + 1.0]; n];
        prop_assert_eq!(fit_surface(spot.iter().copied(), &frame).unwrap_err(), Error::Degenerate(Degeneracy::Coincident));
        let (s, c) = dir.sin_cos();
        let line: Vec<[f32; 3]> = (0..n).map(|i| {
            let t = i as f32 * 0.5 - 10.0;
            [o.0 + c * t, o.1 + s * t, o.2 + 0.01 * t * t]
        }).collect();
        let got = fit_surface(line.iter().copied(), &frame);
        prop_assert_eq!(got.map(|_| ()), Err(Error::Degenerate(Degeneracy::SingularSystem)), "line");
        let ring: Vec<[f32; 3]> = (0..n).map(|i| {
            let t = i as f32 * std::f32::consts::TAU / n as f32;
            [o.0 + r * t.cos(), o.1 + r * t.sin(), o.2 + 2.0 * t.sin()]
        }).collect();
        let got = fit_surface(ring.iter().copied(), &frame);
        prop_assert_eq!(got.map(|_| ()), Err(Error::Degenerate(Degeneracy::SingularSystem)), "ring of radius {}", r);
        let mut bad = ring.clone();
        bad[n / 3][2] = f32::INFINITY;
        prop_assert_eq!(fit_surface(bad.iter().copied(), &frame).unwrap_err(), Error::NonFiniteInput);
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: mouthpose_tests::gen::cases(128), ..ProptestConfig::default() })]

    /// Exactly six points in general position (a jittered centre-plus-pentagon layout, design
    /// condition number below 100): the quadric interpolates them, so RMSE and MAE vanish to
    /// rounding. (Six points on one conic would be singular; the centre point prevents that.)
    #[test]
    fn exactly_six_points_are_interpolated(
        o in (-100.0..100.0f32, -100.0..100.0f32, 250.0..450.0f32),
        radius in 5.0..20.0f32,
        jitter in prop::collection::vec((-0.3..0.3f32, 0.7..1.3f32, -3.0..3.0f32), 6),
    ) {
        let uv: Vec<(f32, f32, f32)> = jitter
            .iter()
            .enumerate()
            .map(|(i, &(da, dr, w))| {
                if i == 5 {
                    (da * radius * 0.3, (dr - 1.0) * radius, w)
                } else {
                    let t = i as f32 * std::f32::consts::TAU / 5.0 + da;
                    (radius * dr * t.cos(), radius * dr * t.sin(), w)
                }
            })
            .collect();
        let frame = Frame { origin_mm: [o.0, o.1, o.2], x: [1.0, 0.0, 0.0], y: [0.0, 1.0, 0.0], z: [0.0, 0.0, 1.0] };
        let pts: Vec<[f32; 3]> = uv.iter().map(|&(u, v, w)| [o.0 + u, o.1 + v, o.2 + w]).collect();
        let loc: Vec<[f64; 3]> = pts.iter().map(|p| local(&frame, *p)).collect();
        let kappa = design_condition(&loc);
        prop_assume!(kappa < 100.0);
        let (surf, m) = fit_surface(pts.iter().copied(), &frame).unwrap();
        let w_rms = (loc.iter().map(|l| l[2] * l[2]).sum::<f64>() / 6.0).sqrt();
        let tol = tolerance::quadric_height_mm(kappa, w_rms);
        for l in &loc {
            prop_assert!((height(&surf.coeffs, l[0], l[1]) - l[2]).abs() <= tol);
        }
        prop_assert!(f64::from(m.rmse_mm) <= tol && f64::from(m.mae_mm) <= tol, "{:?}", m);
    }
}
