//! Degenerate geometry (issue "Reliability"): collinear and coincident points, a flat disc, a
//! single ring, points all at one depth, an opening seen edge-on, a mask that holds only the
//! oral cavity, and the degenerate inputs of each individual fit.
//!
//! Every case runs the kernel's public pipeline ([`Estimator`]) in both modes with every state
//! policy (auto, given closed, half-open, open), and asserts:
//! - never a panic (proptest reports one as a failure, with the shrunk input);
//! - never a non-finite number in an `Ok` estimate, and a unit normal facing the camera;
//! - where the geometry defines no posture: a typed error or a low-quality estimate
//!   ([`Quality::is_low`]) that names a reason in its flags;
//! - where it does (a flat disc, a ring, a surface at one depth): that every estimate not
//!   flagged low is right.
//!
//! `docs/RELIABILITY.md` has the table of cases and outcomes.

use std::f64::consts::{PI, TAU};

use mouthpose_kernel::camera::Intrinsics;
use mouthpose_kernel::estimate::{Model, Quality, QualityFlags};
use mouthpose_kernel::fit::{circle, ellipse, plane, quadric};
use mouthpose_kernel::geom::Frame;
use mouthpose_kernel::pipeline::{Config, Estimator};
use mouthpose_kernel::voxel::{Anchor, Voxel};
use mouthpose_kernel::{Error, Estimate, Mode, MouthState, StatePolicy};
use mouthpose_tests::gen::{cases, facing_normal, gaussian, plane_basis};
use proptest::prelude::*;
use proptest::test_runner::TestCaseError;

/// Every way the pipeline can be asked to estimate.
const MODES: [Mode; 2] = [Mode::Robust, Mode::Paper];
/// Every state policy.
const POLICIES: [StatePolicy; 4] = [
    StatePolicy::Auto,
    StatePolicy::Given(MouthState::Closed),
    StatePolicy::Given(MouthState::HalfOpen),
    StatePolicy::Given(MouthState::Open),
];

/// A RealSense D405 at 848 x 480 px (0.1 mm depth counts).
const D405: Intrinsics = Intrinsics {
    width: 848,
    height: 480,
    fx_px: 426.6,
    fy_px: 426.6,
    ppx_px: 424.0,
    ppy_px: 240.0,
    depth_unit_mm: 0.1,
};

/// Where a right posture's normal may be, degrees from the truth. The pipeline's clean-scene
/// accuracy is a few degrees (README); a flat disc or a ring is easier than lips.
const RIGHT_NORMAL_DEG: f64 = 5.0;

/// How far the paper mode's opening fit on a mask of only the cavity may face from the
/// cavity's axis, degrees: its `z` regression plane over a z-buffered bowl is biased by the
/// bowl's tilt (12 degrees seen at 30 degrees of tilt).
const PAPER_BOWL_DEG: f64 = 25.0;

// ---------------------------------------------------------------------------------------------
// Running the pipeline
// ---------------------------------------------------------------------------------------------

fn configs(voxel_mm: f32) -> impl Iterator<Item = Config> {
    MODES.into_iter().flat_map(move |mode| {
        POLICIES.into_iter().map(move |state| Config {
            voxel_mm,
            anchor: Anchor::World,
            mode,
            state,
        })
    })
}

/// The pipeline on a cloud, with room for every point.
fn run_points(points: &[[f32; 3]], config: &Config) -> Result<Estimate, Error> {
    let mut est = Estimator::from_storage(vec![Voxel::EMPTY; 2 * points.len() + 1024]);
    est.begin(config)?;
    for p in points {
        est.push_point(*p);
    }
    est.finish()
}

/// The pipeline on a depth frame given as (mask, depth) per pixel, row-major.
fn run_frame(depth: &[u16], mask: &[u8], config: &Config) -> Result<Estimate, Error> {
    let w = usize::from(D405.width);
    let masked = mask.iter().filter(|m| **m != 0).count();
    let mut est = Estimator::from_storage(vec![Voxel::EMPTY; 2 * masked + 1024]);
    est.begin(config)?;
    for v in 0..usize::from(D405.height) {
        est.push_depth_row(
            &D405,
            v as u16,
            &depth[v * w..(v + 1) * w],
            &mask[v * w..(v + 1) * w],
        )?;
    }
    est.finish()
}

fn finite3(v: [f32; 3]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// Every number in an estimate is finite; the normal is a unit vector facing the camera; the
/// quality figures are in range.
fn check_finite(e: &Estimate, what: &str) -> Result<(), TestCaseError> {
    let p = &e.pose;
    let mut numbers: Vec<f32> = Vec::new();
    numbers.extend(p.centre_mm);
    numbers.extend(p.normal);
    numbers.extend(p.euler_zyx_rad());
    numbers.extend(p.transform().iter().flatten());
    numbers.extend(p.rotation().iter().flatten());
    match &e.model {
        Model::Quadric(q) => {
            numbers.extend(q.coeffs);
            numbers.extend(q.frame.origin_mm);
            numbers.extend(q.frame.z);
        }
        Model::Ellipse(c) | Model::Circle(c) => {
            numbers.extend(c.frame.origin_mm);
            numbers.extend(c.frame.x);
            numbers.extend(c.frame.z);
            numbers.extend([c.semi_major_mm, c.semi_minor_mm]);
        }
    }
    numbers.extend([e.fit.rmse_mm, e.fit.mae_mm, e.fit.r2]);
    let ev = &e.evidence;
    numbers.extend([
        ev.opening_width_mm,
        ev.opening_height_mm,
        ev.aspect,
        ev.cavity_fraction,
    ]);
    numbers.extend([e.quality.score, e.quality.arc_coverage]);
    prop_assert!(
        numbers.iter().all(|v| v.is_finite()),
        "{what}: non-finite number in an Ok estimate: {e:?}"
    );
    let n = p.normal;
    let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    prop_assert!(
        (len - 1.0).abs() < 1e-3,
        "{what}: normal of length {len}: {e:?}"
    );
    let c = p.centre_mm;
    prop_assert!(
        n[0] * c[0] + n[1] * c[1] + n[2] * c[2] <= 0.0,
        "{what}: normal faces away from the camera: {e:?}"
    );
    prop_assert!(
        (0.0..=1.0).contains(&e.quality.score) && (0.0..=1.0).contains(&e.quality.arc_coverage),
        "{what}: quality out of range: {:?}",
        e.quality
    );
    Ok(())
}

/// A low-quality estimate must say why.
fn is_flagged_low(q: &Quality) -> bool {
    q.is_low() && q.flags.0 != 0
}

fn angle_deg(a: [f32; 3], b: [f64; 3]) -> f64 {
    let a = a.map(f64::from);
    let d = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let la = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    let lb = (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt();
    (d / (la * lb)).clamp(-1.0, 1.0).acos().to_degrees()
}

/// Geometry that defines no posture: each configuration gives a typed error or an estimate
/// flagged low, never a trusted posture.
fn expect_no_posture(
    what: &str,
    run: impl Fn(&Config) -> Result<Estimate, Error>,
    voxel_mm: f32,
) -> Result<(), TestCaseError> {
    for config in configs(voxel_mm) {
        let label = format!("{what}, {:?} {:?}", config.mode, config.state);
        if let Ok(e) = run(&config) {
            check_finite(&e, &label)?;
            prop_assert!(
                is_flagged_low(&e.quality),
                "{label}: trusted estimate from geometry without a posture: {e:?}"
            );
        }
    }
    Ok(())
}

/// Geometry that defines a posture with outward normal `truth`: each configuration gives a
/// typed error, an estimate flagged low, or the right normal. With `as_line`, the normal's
/// sign is not judged (an opening seen edge-on faces the camera by no margin).
fn expect_right_or_flagged(
    what: &str,
    run: impl Fn(&Config) -> Result<Estimate, Error>,
    voxel_mm: f32,
    truth: [f64; 3],
    tol_deg: f64,
    as_line: bool,
) -> Result<u32, TestCaseError> {
    let mut right = 0;
    for config in configs(voxel_mm) {
        let label = format!("{what}, {:?} {:?}", config.mode, config.state);
        if let Ok(e) = run(&config) {
            check_finite(&e, &label)?;
            let mut off = angle_deg(e.pose.normal, truth);
            if as_line {
                off = off.min(180.0 - off);
            }
            if off <= tol_deg {
                right += 1;
            } else {
                prop_assert!(
                    is_flagged_low(&e.quality),
                    "{label}: trusted normal {off:.2} deg off the truth {truth:?}: {e:?}"
                );
            }
        }
    }
    Ok(right)
}

// ---------------------------------------------------------------------------------------------
// Geometry
// ---------------------------------------------------------------------------------------------

/// A centre anywhere a mouth can be in front of a D405: x +-100, y +-80, z 200-500 mm.
fn centre() -> impl Strategy<Value = [f64; 3]> {
    (-100.0..100.0f64, -80.0..80.0f64, 200.0..500.0f64).prop_map(|(x, y, z)| [x, y, z])
}

fn any_direction() -> impl Strategy<Value = [f64; 3]> {
    (-1.0..1.0f64, -PI..PI).prop_map(|(z, az)| {
        let r = (1.0 - z * z).sqrt();
        [r * az.cos(), r * az.sin(), z]
    })
}

fn add(c: [f64; 3], a: f64, u: [f64; 3], b: f64, v: [f64; 3]) -> [f32; 3] {
    [0, 1, 2].map(|i| (c[i] + a * u[i] + b * v[i]) as f32)
}

/// Keeps the nearest point per D405 pixel: what a depth camera sees of a surface.
fn z_buffer(points: &[[f64; 3]]) -> Vec<[f32; 3]> {
    let mut best: std::collections::HashMap<(i32, i32), [f64; 3]> = Default::default();
    for p in points {
        if p[2] <= 0.0 {
            continue;
        }
        let u = (f64::from(D405.fx_px) * p[0] / p[2] + f64::from(D405.ppx_px)).floor() as i32;
        let v = (f64::from(D405.fy_px) * p[1] / p[2] + f64::from(D405.ppy_px)).floor() as i32;
        let r = |q: &[f64; 3]| q[0] * q[0] + q[1] * q[1] + q[2] * q[2];
        best.entry((u, v))
            .and_modify(|q| {
                if r(p) < r(q) {
                    *q = *p
                }
            })
            .or_insert(*p);
    }
    let mut out: Vec<[f32; 3]> = best.into_values().map(|p| p.map(|x| x as f32)).collect();
    out.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
    out
}

#[derive(Debug, Clone)]
struct Shape {
    points: Vec<[f32; 3]>,
    normal: [f64; 3],
}

/// Points on a segment through `centre` along any direction, 0-80 mm long, optionally
/// jittered across it by at most 1e-4 mm (far below any voxel); or only its two ends, each
/// repeated (the worst case for moment sums: all the spread at two places).
fn collinear() -> impl Strategy<Value = Vec<[f32; 3]>> {
    (
        centre(),
        any_direction(),
        0.0..80.0f64,
        prop_oneof![Just(0.0), 0.0..1.0e-4f64],
        any::<bool>(),
        prop::collection::vec((-0.5..0.5f64, -1.0..1.0f64, -1.0..1.0f64), 0..=3000),
    )
        .prop_map(|(c, d, len, jitter, ends, unit)| {
            let (u, v) = plane_basis(d);
            unit.iter()
                .enumerate()
                .map(|(i, &(t, a, b))| {
                    let t = if ends { [-0.5, 0.5][i % 2] } else { t };
                    let p = add(c, t * len, d, jitter * a, u);
                    [0, 1, 2].map(|k| p[k] + (jitter * b * v[k]) as f32)
                })
                .collect()
        })
}

/// One point repeated 1-3000 times, optionally jittered by at most 1e-5 mm.
fn coincident() -> impl Strategy<Value = Vec<[f32; 3]>> {
    (
        centre(),
        prop_oneof![Just(0.0), 0.0..1.0e-5f64],
        prop::collection::vec((-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64), 1..=3000),
    )
        .prop_map(|(c, jitter, unit)| {
            unit.iter()
                .map(|&(a, b, d)| {
                    [c[0] + jitter * a, c[1] + jitter * b, c[2] + jitter * d].map(|x| x as f32)
                })
                .collect()
        })
}

/// A flat filled disc, radius 8-40 mm, facing the camera within 50 degrees, Gaussian noise
/// 0-0.2 mm along its normal, 200-3000 points, seen through a depth camera.
fn flat_disc() -> impl Strategy<Value = Shape> {
    (
        centre(),
        facing_normal(50f64.to_radians()),
        8.0..40.0f64,
        prop_oneof![Just(0.0), 0.0..0.2f64],
        prop::collection::vec(
            (0.0..1.0f64, 0.0..1.0f64, 0.0..1.0f64, 0.0..1.0f64),
            200..=3000,
        ),
    )
        .prop_map(|(c, n, r, sigma, unit)| {
            let (u, v) = plane_basis(n);
            let pts: Vec<[f64; 3]> = unit
                .iter()
                .map(|&(s, t, g1, g2)| {
                    let (rho, phi) = (r * s.sqrt(), TAU * t);
                    let d = sigma * gaussian(g1, g2);
                    [0, 1, 2]
                        .map(|i| c[i] + rho * phi.cos() * u[i] + rho * phi.sin() * v[i] + d * n[i])
                })
                .collect();
            Shape {
                points: z_buffer(&pts),
                normal: n,
            }
        })
}

/// A single ring: points on a circle of radius 5-30 mm, facing the camera within 60 degrees,
/// radial noise 0-0.3 mm, 16-800 points.
fn ring() -> impl Strategy<Value = Shape> {
    (
        centre(),
        facing_normal(60f64.to_radians()),
        5.0..30.0f64,
        prop_oneof![Just(0.0), 0.0..0.3f64],
        prop::collection::vec((0.0..1.0f64, 0.0..1.0f64, 0.0..1.0f64), 16..=800),
    )
        .prop_map(|(c, n, r, sigma, unit)| {
            let (u, v) = plane_basis(n);
            let points = unit
                .iter()
                .map(|&(t, g1, g2)| {
                    let rr = r + sigma * gaussian(g1, g2);
                    let phi = TAU * t;
                    add(c, rr * phi.cos(), u, rr * phi.sin(), v)
                })
                .collect();
            Shape { points, normal: n }
        })
}

/// A lip-like annulus (inner radius 6-20 mm, 6-12 mm wide, lips bulging 0-4 mm towards the
/// camera) whose plane is turned 84-90 degrees from the line of sight: the opening seen
/// edge-on, through a depth camera (nearest point per pixel).
fn edge_on() -> impl Strategy<Value = Shape> {
    (
        centre(),
        (84.0f64..=90.0, -PI..PI),
        (6.0..20.0f64, 6.0..12.0f64, 0.0..4.0f64),
        prop::collection::vec((0.0..1.0f64, 0.0..1.0f64), 4000..=8000),
    )
        .prop_map(|(c, (tilt_deg, az), (r_in, width, bulge), unit)| {
            // The line of sight to the centre, and a normal `tilt` away from its reverse.
            let l = {
                let n = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
                c.map(|x| -x / n)
            };
            let (a, b) = plane_basis(l);
            let t = tilt_deg.to_radians();
            let n =
                [0, 1, 2].map(|i| t.cos() * l[i] + t.sin() * (az.cos() * a[i] + az.sin() * b[i]));
            let (u, v) = plane_basis(n);
            let pts: Vec<[f64; 3]> = unit
                .iter()
                .map(|&(s, f)| {
                    let rho = r_in + width * s;
                    let h = bulge * (PI * s).sin();
                    let phi = TAU * f;
                    [0, 1, 2]
                        .map(|i| c[i] + rho * phi.cos() * u[i] + rho * phi.sin() * v[i] + h * n[i])
                })
                .collect();
            Shape {
                points: z_buffer(&pts),
                normal: n,
            }
        })
}

/// Only the oral cavity: the inside of a bowl (radius 12-25 mm, 60-100 % of a hemisphere
/// deep) opening towards the camera within 30 degrees, with depth noise up to 1 mm, seen
/// through a depth camera. No lip is in the mask; `normal` is the bowl's axis, the facing of
/// its opening.
fn cavity_only() -> impl Strategy<Value = Shape> {
    (
        centre(),
        facing_normal(30f64.to_radians()),
        (12.0..25.0f64, 0.6..1.0f64),
        0.0..1.0f64,
        prop::collection::vec(
            (0.0..1.0f64, 0.0..1.0f64, 0.0..1.0f64, 0.0..1.0f64),
            2000..=5000,
        ),
    )
        .prop_map(|(c, n, (r, depth), sigma, unit)| {
            let (u, v) = plane_basis(n);
            let pts: Vec<[f64; 3]> = unit
                .iter()
                .map(|&(s, f, g1, g2)| {
                    // Polar angle from the bowl's bottom (0) to its rim (`depth` of 90 deg).
                    let theta = depth * 0.5 * PI * s.sqrt();
                    let phi = TAU * f;
                    let rho = r * theta.sin();
                    let back = r * theta.cos() + sigma * gaussian(g1, g2);
                    // The bowl's bottom lies `r` behind the rim plane through `c`.
                    [0, 1, 2].map(|i| {
                        c[i] + rho * phi.cos() * u[i] + rho * phi.sin() * v[i] - back * n[i]
                    })
                })
                .collect();
            Shape {
                points: z_buffer(&pts),
                normal: n,
            }
        })
}

/// A mask blob (an ellipse of 10-120 x 10-120 px anywhere in the image, optionally with a
/// hole) where every pixel has the same depth count (200-500 mm).
#[derive(Debug, Clone)]
struct OneDepth {
    depth: Vec<u16>,
    mask: Vec<u8>,
}

fn one_depth() -> impl Strategy<Value = OneDepth> {
    (
        (100.0..748.0f64, 80.0..400.0f64),
        (5.0..60.0f64, 5.0..60.0f64, -PI..PI),
        prop_oneof![Just(0.0), 0.2..0.7f64],
        2000u16..=5000,
    )
        .prop_map(|((cu, cv), (a, b, ang), hole, count)| {
            let (w, h) = (usize::from(D405.width), usize::from(D405.height));
            let mut mask = vec![0u8; w * h];
            let (s, c) = ang.sin_cos();
            for v in 0..h {
                for u in 0..w {
                    let (du, dv) = (u as f64 - cu, v as f64 - cv);
                    let (x, y) = ((c * du + s * dv) / a, (-s * du + c * dv) / b);
                    let rho2 = x * x + y * y;
                    if rho2 <= 1.0 && rho2 >= hole * hole {
                        mask[v * w + u] = 255;
                    }
                }
            }
            OneDepth {
                depth: vec![count; w * h],
                mask,
            }
        })
}

// ---------------------------------------------------------------------------------------------
// The pipeline on degenerate geometry
// ---------------------------------------------------------------------------------------------

proptest! {
    #![proptest_config(ProptestConfig { cases: cases(24), ..ProptestConfig::default() })]

    #[test]
    fn collinear_points_give_no_trusted_posture(points in collinear(), voxel in prop_oneof![Just(0.0f32), 0.5f32..3.0]) {
        expect_no_posture("collinear", |c| run_points(&points, c), voxel)?;
    }

    #[test]
    fn coincident_points_give_no_trusted_posture(points in coincident(), voxel in prop_oneof![Just(0.0f32), 0.5f32..3.0]) {
        expect_no_posture("coincident", |c| run_points(&points, c), voxel)?;
    }

    #[test]
    fn a_mask_of_only_the_cavity_gives_no_trusted_posture(shape in cavity_only(), voxel in prop_oneof![Just(0.0f32), 0.5f32..3.0]) {
        // Robust mode, and a closed mouth in either mode: no lips, no posture.
        for config in configs(voxel) {
            let label = format!("cavity only, {:?} {:?}", config.mode, config.state);
            let paper_opening = config.mode == Mode::Paper && config.state != StatePolicy::Given(MouthState::Closed);
            let Ok(e) = run_points(&shape.points, &config) else { continue };
            check_finite(&e, &label)?;
            if paper_opening && e.state != MouthState::Closed {
                // A known limit: the paper's opening fits have no lip model, so they fit the
                // mask as an opening, whose regression plane faces roughly along the bowl's
                // axis (docs/RELIABILITY.md). Only that rough facing is held to.
                let off = angle_deg(e.pose.normal, shape.normal);
                prop_assert!(off <= PAPER_BOWL_DEG || is_flagged_low(&e.quality), "{label}: {off:.1} deg off the bowl's axis: {e:?}");
            } else {
                prop_assert!(is_flagged_low(&e.quality), "{label}: trusted estimate from geometry without a posture: {e:?}");
            }
        }
    }

    #[test]
    fn a_flat_disc_facing_the_camera_gives_its_normal_or_a_flag(shape in flat_disc(), voxel in prop_oneof![Just(0.0f32), 0.5f32..3.0]) {
        expect_right_or_flagged("flat disc", |c| run_points(&shape.points, c), voxel, shape.normal, RIGHT_NORMAL_DEG, false)?;
    }

    #[test]
    fn a_single_ring_gives_its_normal_or_a_flag(shape in ring(), voxel in prop_oneof![Just(0.0f32), 0.5f32..3.0]) {
        expect_right_or_flagged("ring", |c| run_points(&shape.points, c), voxel, shape.normal, RIGHT_NORMAL_DEG, false)?;
    }

    #[test]
    fn an_opening_seen_edge_on_gives_its_plane_or_a_flag(shape in edge_on(), voxel in prop_oneof![Just(0.0f32), 0.5f32..3.0]) {
        expect_right_or_flagged("edge-on", |c| run_points(&shape.points, c), voxel, shape.normal, 10.0, true)?;
    }

    #[test]
    fn a_surface_all_at_one_depth_faces_the_camera_or_is_flagged(frame in one_depth(), voxel in prop_oneof![Just(0.0f32), 0.5f32..3.0]) {
        // Every pixel at one depth lies on the plane z = const: normal (0, 0, -1).
        expect_right_or_flagged("one depth", |c| run_frame(&frame.depth, &frame.mask, c), voxel, [0.0, 0.0, -1.0], RIGHT_NORMAL_DEG, false)?;
    }

    #[test]
    fn non_finite_and_far_points_among_a_disc_change_nothing_but_the_counts(
        shape in flat_disc(),
        junk in prop::collection::vec(prop_oneof![
            Just([f32::NAN, 0.0, 300.0]), Just([0.0, f32::INFINITY, 300.0]), Just([f32::NEG_INFINITY; 3]),
            Just([1.0e30, 1.0e30, 1.0e30]), Just([0.0, 0.0, -1.0e9]),
        ], 1..50),
    ) {
        for config in configs(1.0) {
            let clean = run_points(&shape.points, &config);
            let mut dirty = shape.points.clone();
            dirty.extend(&junk);
            let got = run_points(&dirty, &config);
            match (&clean, &got) {
                (Ok(a), Ok(b)) => {
                    check_finite(b, "disc with junk")?;
                    prop_assert_eq!(a.pose, b.pose);
                    prop_assert_eq!(b.points.input as usize, dirty.len());
                    prop_assert_eq!(b.points.valid, a.points.valid);
                }
                (Err(a), Err(b)) => prop_assert_eq!(a, b),
                _ => prop_assert!(false, "{:?} {:?}: clean {:?}, with junk {:?}", config.mode, config.state, clean, got),
            }
        }
    }
}

#[test]
fn a_handful_of_points_is_a_typed_error_or_flagged_few_points() {
    for n in 0..6 {
        let points: Vec<[f32; 3]> = (0..n)
            .map(|i| [i as f32 * 3.0, (i * i) as f32, 300.0 + i as f32])
            .collect();
        for config in configs(1.0) {
            let label = format!("{n} points, {:?} {:?}", config.mode, config.state);
            match run_points(&points, &config) {
                Err(Error::TooFewPoints { got, .. }) => assert!(got as usize <= n, "{label}"),
                Err(Error::Degenerate(_)) => {}
                // Three points do define a circle (the paper's Kasa fit): but not a mouth.
                Ok(e) => {
                    assert!(check_finite(&e, &label).is_ok(), "{label}: {e:?}");
                    assert!(e.quality.is_low(), "{label}: {e:?}");
                    assert!(
                        e.quality.flags.has(QualityFlags::FEW_POINTS),
                        "{label}: {e:?}"
                    );
                }
                Err(other) => panic!("{label}: {other:?}"),
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The individual fits on degenerate input
// ---------------------------------------------------------------------------------------------

fn finite_or_error<T: std::fmt::Debug>(
    r: &Result<T, Error>,
    finite: impl Fn(&T) -> bool,
    what: &str,
) -> Result<(), TestCaseError> {
    if let Ok(v) = r {
        prop_assert!(finite(v), "{what}: non-finite result {v:?}");
    }
    Ok(())
}

fn is_degenerate(r: &Result<impl std::fmt::Debug, Error>) -> bool {
    matches!(
        r,
        Err(Error::Degenerate(_)) | Err(Error::TooFewPoints { .. })
    )
}

/// Degenerate 2D point sets: on a line, at one place, or two places repeated.
fn degenerate_2d() -> impl Strategy<Value = (&'static str, Vec<[f32; 2]>)> {
    (
        (-150.0..150.0f64, -150.0..150.0f64),
        -PI..PI,
        0.0..60.0f64,
        prop::collection::vec(-1.0..1.0f64, 0..=400),
        0usize..3,
    )
        .prop_map(|((x, y), dir, len, unit, kind)| {
            let (s, c) = dir.sin_cos();
            let pts = unit
                .iter()
                .enumerate()
                .map(|(i, t)| {
                    let t = match kind {
                        0 => *t * len, // on a line
                        1 => 0.0,      // one place
                        _ => {
                            if i % 2 == 0 {
                                0.0
                            } else {
                                len.max(1.0)
                            }
                        } // two places
                    };
                    [(x + c * t) as f32, (y + s * t) as f32]
                })
                .collect();
            (["collinear", "coincident", "two places"][kind], pts)
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: cases(128), ..ProptestConfig::default() })]

    #[test]
    fn plane_fits_refuse_collinear_and_coincident_points(points in prop_oneof![collinear(), coincident()]) {
        let tls = plane::fit_tls(points.iter().copied());
        prop_assert!(is_degenerate(&tls), "TLS plane on a line: {tls:?}");
        let z = plane::fit_z_regression(points.iter().copied());
        prop_assert!(is_degenerate(&z), "z regression on a line: {z:?}");
    }

    #[test]
    fn the_quadric_refuses_collinear_and_coincident_points(points in prop_oneof![collinear(), coincident()], n in facing_normal(1.0)) {
        let frame = Frame::from_normal(points.first().copied().unwrap_or([0.0, 0.0, 300.0]), n.map(|v| v as f32), [1.0, 0.0, 0.0]).unwrap();
        let r = quadric::fit_surface(points.iter().copied(), &frame);
        prop_assert!(is_degenerate(&r), "quadric on a line: {r:?}");
    }

    #[test]
    fn the_quadric_of_a_flat_disc_is_its_plane(shape in flat_disc()) {
        // A disc defines its plane: the height field over the disc's own frame is flat, and
        // over a frame tilted up to 30 degrees it is the same plane.
        let n = shape.points.len() as f32;
        let c = shape
            .points
            .iter()
            .fold([0.0f32; 3], |a, p| [a[0] + p[0] / n, a[1] + p[1] / n, a[2] + p[2] / n]);
        for tilt in [0.0f64, 0.5] {
            let n = shape.normal;
            let (u, _) = plane_basis(n);
            let m = [0, 1, 2].map(|i| (tilt.cos() * n[i] + tilt.sin() * u[i]) as f32);
            let frame = Frame::from_normal(c, m, [1.0, 0.0, 0.0]).unwrap();
            let (surface, metrics) = quadric::fit_surface(shape.points.iter().copied(), &frame).unwrap();
            prop_assert!(surface.coeffs.iter().all(|v| v.is_finite()) && metrics.rmse_mm.is_finite());
            let normal = surface.normal_at(0.0, 0.0).unwrap();
            prop_assert!(angle_deg(normal, shape.normal) < 1.0, "tilt {tilt}: {normal:?} vs {:?}", shape.normal);
        }
    }

    #[test]
    fn ellipse_and_circle_fits_refuse_degenerate_2d_points((kind, points) in degenerate_2d()) {
        let it = || points.iter().copied();
        let direct = ellipse::fit_direct(it());
        prop_assert!(is_degenerate(&direct), "{kind}: direct ellipse {direct:?}");
        let paper = ellipse::fit_conic_paper(it());
        prop_assert!(is_degenerate(&paper), "{kind}: paper conic {paper:?}");
        let kasa = circle::fit_kasa(it());
        prop_assert!(is_degenerate(&kasa), "{kind}: Kasa {kasa:?}");
        let hyper = circle::fit_hyper(it());
        prop_assert!(is_degenerate(&hyper), "{kind}: Hyper {hyper:?}");
        // Refinement from a plausible start refuses them too.
        let start = ellipse::Ellipse2 { centre_mm: [0.0, 0.0], semi_major_mm: 10.0, semi_minor_mm: 5.0, angle_rad: 0.3 };
        let r = ellipse::refine_geometric(it(), start, 25);
        prop_assert!(is_degenerate(&r), "{kind}: ellipse refinement {r:?}");
        let r = circle::refine_geometric(it(), circle::Circle2 { centre_mm: [0.0, 0.0], radius_mm: 10.0 }, 25);
        prop_assert!(is_degenerate(&r), "{kind}: circle refinement {r:?}");
    }

    #[test]
    fn fits_on_extreme_or_tiny_spreads_are_finite_or_typed(
        scale in prop_oneof![Just(1.0e-7f64), Just(1.0e-3), Just(1.0e4), Just(1.0e7)],
        offset in prop_oneof![Just(0.0f64), Just(1.0e6)],
        unit in prop::collection::vec((0.0..1.0f64, -1.0..1.0f64), 5..200),
    ) {
        // An ellipse-ish cloud scaled from 0.1 nm to 10 km across, possibly 1 km off-centre.
        let pts: Vec<[f32; 2]> = unit
            .iter()
            .map(|&(t, j)| {
                let phi = TAU * t;
                [(offset + scale * (2.0 * phi.cos() + 0.01 * j)) as f32, (offset + scale * phi.sin()) as f32]
            })
            .collect();
        let it = || pts.iter().copied();
        let e_ok = |e: &ellipse::Ellipse2| e.centre_mm.iter().chain([&e.semi_major_mm, &e.semi_minor_mm, &e.angle_rad]).all(|v| v.is_finite()) && e.semi_minor_mm > 0.0;
        let c_ok = |c: &circle::Circle2| c.centre_mm.iter().chain([&c.radius_mm]).all(|v| v.is_finite()) && c.radius_mm > 0.0;
        finite_or_error(&ellipse::fit_direct(it()), e_ok, "direct")?;
        finite_or_error(&ellipse::fit_conic_paper(it()), e_ok, "paper conic")?;
        finite_or_error(&circle::fit_kasa(it()), c_ok, "Kasa")?;
        finite_or_error(&circle::fit_hyper(it()), c_ok, "Hyper")?;
        if let Ok(e) = ellipse::fit_direct(it()) {
            finite_or_error(&ellipse::refine_geometric(it(), e, 25), |(e, rms)| e_ok(e) && rms.is_finite(), "ellipse refinement")?;
        }
        if let Ok(c) = circle::fit_hyper(it()) {
            finite_or_error(&circle::refine_geometric(it(), c, 25), |(c, rms)| c_ok(c) && rms.is_finite(), "circle refinement")?;
        }
        let pts3: Vec<[f32; 3]> = pts.iter().enumerate().map(|(i, p)| [p[0], p[1], (offset + scale * 0.1 * (i % 7) as f64) as f32]).collect();
        finite_or_error(&plane::fit_tls(pts3.iter().copied()), |f| finite3(f.plane.normal) && finite3(f.plane.point_mm) && f.rms_mm.is_finite(), "TLS plane")?;
        finite_or_error(&plane::fit_z_regression(pts3.iter().copied()), |(p, abc)| finite3(p.normal) && finite3(*abc), "z regression")?;
    }
}

#[test]
fn non_finite_points_are_refused_by_every_fit() {
    let mut ring: Vec<[f32; 3]> = (0..40)
        .map(|i| {
            let t = i as f32 * 0.157;
            [10.0 * t.cos(), 6.0 * t.sin(), 300.0 + 0.1 * t.sin()]
        })
        .collect();
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        ring[7] = [bad, 1.0, 300.0];
        let r2: Vec<[f32; 2]> = ring.iter().map(|p| [p[0], p[1]]).collect();
        assert_eq!(
            plane::fit_tls(ring.iter().copied()).unwrap_err(),
            Error::NonFiniteInput
        );
        assert_eq!(
            plane::fit_z_regression(ring.iter().copied()).unwrap_err(),
            Error::NonFiniteInput
        );
        let frame =
            Frame::from_normal([0.0, 0.0, 300.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]).unwrap();
        assert_eq!(
            quadric::fit_surface(ring.iter().copied(), &frame).unwrap_err(),
            Error::NonFiniteInput
        );
        for r in [
            ellipse::fit_direct(r2.iter().copied()).map(|_| ()),
            ellipse::fit_conic_paper(r2.iter().copied()).map(|_| ()),
            circle::fit_kasa(r2.iter().copied()).map(|_| ()),
            circle::fit_hyper(r2.iter().copied()).map(|_| ()),
        ] {
            assert_eq!(r, Err(Error::NonFiniteInput), "{bad}");
        }
    }
}
