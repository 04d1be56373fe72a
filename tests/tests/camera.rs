//! The kernel's deprojection against the `f64` pinhole reference.

// Per-axis loops over several parallel arrays read better indexed than zipped.
#![allow(clippy::needless_range_loop)]

use mouthpose_kernel::camera::{deproject_row, deproject_run, Intrinsics};
use mouthpose_tests::camera::Pinhole;
use mouthpose_tests::tolerance::{DEPROJECT_MM, DEPROJECT_REL};
use proptest::prelude::*;

fn reference_of(k: &Intrinsics) -> Pinhole {
    Pinhole {
        fx_px: f64::from(k.fx_px),
        fy_px: f64::from(k.fy_px),
        ppx_px: f64::from(k.ppx_px),
        ppy_px: f64::from(k.ppy_px),
        depth_unit_mm: f64::from(k.depth_unit_mm),
    }
}

/// Intrinsics of a small image (width 1-160 px keeps the rows short) with realistic focal
/// lengths, principal points anywhere in the image, and D405 (0.1 mm) or D4xx (1 mm) units.
fn intrinsics() -> impl Strategy<Value = Intrinsics> {
    (
        1u16..=160,
        1u16..=120,
        300.0f32..700.0,
        300.0f32..700.0,
        0.0f32..1.0,
        0.0f32..1.0,
        prop_oneof![Just(0.1f32), Just(1.0f32), 0.05f32..2.0],
    )
        .prop_map(|(w, h, fx, fy, px, py, unit)| Intrinsics {
            width: w,
            height: h,
            fx_px: fx,
            fy_px: fy,
            ppx_px: px * f32::from(w),
            ppy_px: py * f32::from(h),
            depth_unit_mm: unit,
        })
}

/// A row of depth counts with ~25 % zeros (no measurement) and a mask with ~25 % zeros.
fn row_data(width: u16) -> impl Strategy<Value = (Vec<u16>, Vec<u8>)> {
    let n = usize::from(width);
    (
        prop::collection::vec(prop_oneof![1 => Just(0u16), 3 => 1u16..=u16::MAX], n),
        prop::collection::vec(prop_oneof![1 => Just(0u8), 3 => 1u8..=255], n),
    )
}

fn close(k: f32, r: f64) -> bool {
    (f64::from(k) - r).abs() <= DEPROJECT_REL * r.abs() + DEPROJECT_MM
}

proptest! {
    #![proptest_config(ProptestConfig { cases: mouthpose_tests::gen::cases(256), ..ProptestConfig::default() })]

    /// Every valid pixel is deprojected as the reference does, in column order; zero depth
    /// and zero mask are skipped, and the returned counts say so.
    #[test]
    fn row_matches_reference_per_pixel(
        (k, row, (depth, mask)) in intrinsics().prop_flat_map(|k| (Just(k), 0..k.height, row_data(k.width)))
    ) {
        let mut got = Vec::new();
        let counts = deproject_row(&k, row, &depth, &mask, |p| got.push(p)).unwrap();
        let want = reference_of(&k).deproject_row(u32::from(row), &depth, &mask);
        let masked = mask.iter().filter(|&&m| m != 0).count() as u32;
        prop_assert_eq!(counts, (masked, want.len() as u32));
        prop_assert_eq!(got.len(), want.len());
        for (g, (u, w)) in got.iter().zip(&want) {
            for a in 0..3 {
                prop_assert!(close(g[a], w[a]), "pixel ({}, {}) axis {}: kernel {} ref {}", u, row, a, g[a], w[a]);
            }
        }
    }

    /// The run form deprojects the same pixels as the row form with an all-ones mask.
    #[test]
    fn run_matches_reference_per_pixel(
        (k, row, start, depth) in intrinsics().prop_flat_map(|k| {
            (Just(k), 0..k.height, 0..k.width).prop_flat_map(move |(k2, r, s)| {
                let room = usize::from(k2.width - s);
                (Just(k2), Just(r), Just(s), prop::collection::vec(prop_oneof![1 => Just(0u16), 3 => 1u16..=u16::MAX], 0..=room))
            })
        })
    ) {
        let mut got = Vec::new();
        let valid = deproject_run(&k, row, start, &depth, |p| got.push(p)).unwrap();
        let pin = reference_of(&k);
        let want: Vec<(usize, [f64; 3])> = depth
            .iter()
            .enumerate()
            .filter(|(_, &d)| d != 0)
            .map(|(i, &d)| (i, pin.deproject_count(f64::from(start) + i as f64, f64::from(row), d)))
            .collect();
        prop_assert_eq!(valid as usize, want.len());
        prop_assert_eq!(got.len(), want.len());
        for (g, (i, w)) in got.iter().zip(&want) {
            for a in 0..3 {
                prop_assert!(close(g[a], w[a]), "run offset {} axis {}: kernel {} ref {}", i, a, g[a], w[a]);
            }
        }
    }
}

/// A row that is all zero depth or all zero mask emits nothing.
#[test]
fn zero_depth_and_zero_mask_emit_nothing() {
    let k = Intrinsics {
        width: 8,
        height: 2,
        fx_px: 400.0,
        fy_px: 400.0,
        ppx_px: 4.0,
        ppy_px: 1.0,
        depth_unit_mm: 0.1,
    };
    let mut n = 0;
    assert_eq!(
        deproject_row(&k, 1, &[0; 8], &[1; 8], |_| n += 1),
        Ok((8, 0))
    );
    assert_eq!(
        deproject_row(&k, 1, &[3000; 8], &[0; 8], |_| n += 1),
        Ok((0, 0))
    );
    assert_eq!(deproject_run(&k, 0, 3, &[0; 5], |_| n += 1), Ok(0));
    assert_eq!(n, 0);
}
