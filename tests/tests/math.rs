//! The kernel's `f32` sine, cosine and hypot (`mouthpose_kernel::math`, which replace libm's
//! `f64`-based ones on the M4F) against `f64`, on random angles and magnitudes across the
//! whole `f32` range, with the tolerances of `tolerance.rs`.

use mouthpose_kernel::math::{hypot, sin_cos};
use mouthpose_tests::tolerance::{HYPOT_REL, SIN_COS_ABS, SIN_COS_PER_TURN};
use proptest::prelude::*;

/// Any finite `f32`: random bits, the non-finite ones left out.
fn any_finite() -> impl Strategy<Value = f32> {
    any::<u32>()
        .prop_map(f32::from_bits)
        .prop_filter("finite", |x| x.is_finite())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(4096))]

    #[test]
    fn sin_cos_is_within_its_tolerance_of_f64(x in prop_oneof![
        -7.0f32..7.0,
        -4096.0f32..4096.0,
        any_finite(),
    ]) {
        let (s, c) = sin_cos(x);
        let beyond = f64::from(x).abs() > 4096.0;
        let turns = if beyond { f64::from(x).abs() / core::f64::consts::TAU } else { 0.0 };
        let tolerance = SIN_COS_ABS + SIN_COS_PER_TURN * turns;
        // Beyond about 1e7 rad a turn is below an ulp of the angle: no value is wrong there.
        if tolerance < 1.0 {
            let (es, ec) = (f64::from(x).sin(), f64::from(x).cos());
            prop_assert!((f64::from(s) - es).abs() <= tolerance, "sin {}: {} vs {}", x, s, es);
            prop_assert!((f64::from(c) - ec).abs() <= tolerance, "cos {}: {} vs {}", x, c, ec);
        }
        prop_assert!((-1.0..=1.0).contains(&s) && (-1.0..=1.0).contains(&c), "{} {} {}", x, s, c);
    }

    #[test]
    fn hypot_is_within_its_tolerance_of_f64(x in any_finite(), y in any_finite()) {
        let exact = (f64::from(x).powi(2) + f64::from(y).powi(2)).sqrt();
        let got = hypot(x, y);
        if exact > f64::from(f32::MAX) {
            prop_assert!(got.is_infinite(), "{} {}: {}", x, y, got);
        } else {
            let ulp = (HYPOT_REL * exact).max(f64::from(f32::from_bits(1)));
            let err = (f64::from(got) - exact).abs();
            prop_assert!(err <= ulp, "{} {}: {} vs {}", x, y, got, exact);
        }
    }
}
