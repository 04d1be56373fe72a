//! Proptest strategies over bounded, realistic domains, and edge-case generators.
//!
//! Every strategy produces kernel-precision (`f32`) values; the reference receives their exact
//! `f64` images (`f64::from`), so any difference in the results comes from the algorithms and
//! their arithmetic, never from the inputs.

use std::f64::consts::{PI, TAU};

use proptest::prelude::*;

use crate::ellipse::Ellipse;

/// Exact `f64` image of an `f32` point.
pub fn to_f64<const D: usize>(p: [f32; D]) -> [f64; D] {
    p.map(f64::from)
}

/// Exact `f64` images of a slice of `f32` points.
pub fn all_to_f64<const D: usize>(pts: &[[f32; D]]) -> Vec<[f64; D]> {
    pts.iter().map(|p| to_f64(*p)).collect()
}

/// `f64` points rounded to `f32` (what the kernel is given).
pub fn all_to_f32<const D: usize>(pts: &[[f64; D]]) -> Vec<[f32; D]> {
    pts.iter().map(|p| p.map(|v| v as f32)).collect()
}

/// A mouth-sized cloud: a box of 2-60 mm per axis centred at x in +-150 mm, y in +-120 mm,
/// z in 230-470 mm (so every point lies at 200-500 mm depth), with `n` uniform points.
pub fn cloud(n: std::ops::RangeInclusive<usize>) -> impl Strategy<Value = Vec<[f32; 3]>> {
    (
        (-150.0..150.0f64, -120.0..120.0f64, 230.0..470.0f64),
        (2.0..60.0f64, 2.0..60.0f64, 2.0..60.0f64),
        prop::collection::vec((0.0..1.0f64, 0.0..1.0f64, 0.0..1.0f64), n),
    )
        .prop_map(|((cx, cy, cz), (ex, ey, ez), unit)| {
            unit.into_iter()
                .map(|(a, b, c)| {
                    [
                        (cx + (a - 0.5) * ex) as f32,
                        (cy + (b - 0.5) * ey) as f32,
                        (cz + (c - 0.5) * ez) as f32,
                    ]
                })
                .collect()
        })
}

/// A voxel edge in the tested range 0.5-3 mm.
pub fn voxel_mm() -> impl Strategy<Value = f32> {
    0.5f32..=3.0f32
}

/// A unit vector facing the camera (negative z) within `max_tilt_rad` of the optical axis.
pub fn facing_normal(max_tilt_rad: f64) -> impl Strategy<Value = [f64; 3]> {
    (0.0..max_tilt_rad, -PI..PI)
        .prop_map(|(tilt, az)| [tilt.sin() * az.cos(), tilt.sin() * az.sin(), -tilt.cos()])
}

/// A uniformly random unit vector (any orientation).
pub fn any_unit_vector() -> impl Strategy<Value = [f64; 3]> {
    (-1.0..1.0f64, -PI..PI).prop_map(|(z, az)| {
        let r = (1.0 - z * z).sqrt();
        [r * az.cos(), r * az.sin(), z]
    })
}

/// Two unit vectors spanning the plane orthogonal to the unit vector `n`.
pub fn plane_basis(n: [f64; 3]) -> ([f64; 3], [f64; 3]) {
    let t = if n[0].abs() < 0.9 {
        [1.0, 0.0, 0.0]
    } else {
        [0.0, 1.0, 0.0]
    };
    let u = crate::pose::cross(n, t);
    let lu = crate::pose::norm(u);
    let u = u.map(|v| v / lu);
    (u, crate::pose::cross(n, u))
}

/// A deterministic standard-normal sample from two uniforms (Box-Muller), so that noise is
/// drawn from proptest's own seeded source.
pub fn gaussian(u1: f64, u2: f64) -> f64 {
    (-2.0 * (1.0 - u1).ln()).sqrt() * (TAU * u2).cos()
}

/// A random ellipse in a mouth plane: centre within +-60 mm, semi-major 8-30 mm, axis ratio
/// (minor/major) in `ratio`, any angle.
pub fn ellipse(ratio: std::ops::Range<f64>) -> impl Strategy<Value = Ellipse> {
    (-60.0..60.0f64, -60.0..60.0f64, 8.0..30.0f64, ratio, -PI..PI).prop_map(|(x, y, a, r, t)| {
        Ellipse {
            centre_mm: [x, y],
            semi_major_mm: a,
            semi_minor_mm: a * r,
            angle_rad: t,
        }
        .canonical()
    })
}

/// Points on an arc of a parametric curve: `n` parameters spread over `[t0, t0 + span]`
/// (jittered), each displaced along `normal_at(t)` by Gaussian noise of `sigma` mm.
pub fn arc_samples(
    curve: impl Fn(f64) -> ([f64; 2], [f64; 2]),
    t0: f64,
    span: f64,
    sigma: f64,
    unit: &[(f64, f64, f64)],
) -> Vec<[f64; 2]> {
    let n = unit.len();
    unit.iter()
        .enumerate()
        .map(|(i, (j, u1, u2))| {
            let t = t0 + span * (i as f64 + j) / n as f64;
            let (p, nrm) = curve(t);
            let d = sigma * gaussian(*u1, *u2);
            [p[0] + d * nrm[0], p[1] + d * nrm[1]]
        })
        .collect()
}

/// The point and outward unit normal of `e` at parameter `t`.
pub fn ellipse_point_normal(e: &Ellipse, t: f64) -> ([f64; 2], [f64; 2]) {
    let p = e.point_at(t);
    let (gx, gy) = (t.cos() / e.semi_major_mm, t.sin() / e.semi_minor_mm);
    let g = gx.hypot(gy);
    let (s, c) = e.angle_rad.sin_cos();
    (p, [(c * gx - s * gy) / g, (s * gx + c * gy) / g])
}

/// Edge-case point sets in 2D that no fit may accept: each is `(name, points)`.
pub fn degenerate_2d(n: usize, at: [f64; 2], dir: f64) -> Vec<(&'static str, Vec<[f64; 2]>)> {
    let (s, c) = dir.sin_cos();
    vec![
        ("coincident", vec![at; n]),
        (
            "collinear",
            (0..n)
                .map(|i| [at[0] + c * i as f64 * 1.5, at[1] + s * i as f64 * 1.5])
                .collect(),
        ),
    ]
}

/// The proptest case count for a suite: `default` (kept moderate so that the whole suite runs
/// in seconds in debug builds), or `MOUTHPOSE_PROPTEST_CASES` from the environment for a
/// deeper run (e.g. `MOUTHPOSE_PROPTEST_CASES=5000 cargo test --release -p mouthpose-tests`).
pub fn cases(default: u32) -> u32 {
    std::env::var("MOUTHPOSE_PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// Rotation of `v` about the unit `axis` by `angle_rad` (Rodrigues' formula).
pub fn rotate(axis: [f64; 3], angle_rad: f64, v: [f64; 3]) -> [f64; 3] {
    let (s, c) = angle_rad.sin_cos();
    let kxv = crate::pose::cross(axis, v);
    let kv = crate::pose::dot(axis, v);
    [0, 1, 2].map(|i| v[i] * c + kxv[i] * s + axis[i] * kv * (1.0 - c))
}
