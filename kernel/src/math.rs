//! Square roots at the speed of the FPU, and sines and cosines in `f32` alone.
//!
//! `libm::sqrtf` is a portable software routine (no `arm` arch module in libm), so on the
//! Cortex-M4F every square root costs a loop of integer steps, although the FPU has `VSQRT.F32`
//! (14 cycles, correctly rounded like IEEE 754 `sqrt`). [`sqrt`] uses that instruction when the
//! target has a VFP unit and `libm::sqrtf` everywhere else; both return the correctly rounded
//! square root, so results are bit-identical across the two paths.
//!
//! `libm::sinf`, `cosf` and `hypotf` compute in `f64` (musl's algorithms), which the M4F's
//! single-precision FPU does not have: every call ran software double additions and
//! multiplications. [`sin_cos`] reduces the angle with a three-part `π/2` (Cody and Waite) and
//! evaluates two short polynomials in `f32`; [`hypot`] scales by a power of two. Measured on
//! the firmware (thirteenth session, docs/BENCHMARKS.md): 5,236 B less flash (the three
//! functions, musl's argument reduction for huge angles and every software `f64` routine went),
//! 1 % fewer instructions per bench frame.

/// Correctly rounded square root (`NaN` for negative input, like IEEE 754 `sqrt`).
#[inline(always)]
pub fn sqrt(x: f32) -> f32 {
    #[cfg(all(target_arch = "arm", target_abi = "eabihf"))]
    {
        let out: u32;
        // SAFETY: moves `x` into s15, takes its square root there with `vsqrt.f32`, and moves
        // the result back; s15 is declared clobbered. No memory, stack or flags are touched
        // (VSQRT sets only the FPSCR cumulative exception bits). General registers carry the
        // value in and out because stable Rust gates the `sreg` class behind `vfp2`.
        #[allow(unsafe_code)]
        unsafe {
            core::arch::asm!(
                "vmov s15, {x}",
                "vsqrt.f32 s15, s15",
                "vmov {out}, s15",
                x = in(reg) x.to_bits(),
                out = lateout(reg) out,
                out("s15") _,
                options(pure, nomem, nostack, preserves_flags)
            );
        }
        f32::from_bits(out)
    }
    #[cfg(not(all(target_arch = "arm", target_abi = "eabihf")))]
    {
        libm::sqrtf(x)
    }
}

/// `sqrt(x² + y²)` without overflow or underflow in the intermediate squares.
///
/// The fast path (both magnitudes within `[2^-60, 2^60]`, or zero) squares directly; anything
/// else (huge or tiny) is first scaled by the power of two that brings the larger magnitude
/// to `[1, 2)`, which is exact. Infinite if either is infinite (even with a NaN, as IEEE 754
/// `hypot`), else NaN if either is NaN.
#[inline]
pub fn hypot(x: f32, y: f32) -> f32 {
    const BIG: f32 = 1.152_921_5e18; // 2^60
    const SMALL: f32 = 8.673_617e-19; // 2^-60
    let (ax, ay) = (libm::fabsf(x), libm::fabsf(y));
    let fits = |a: f32| a == 0.0 || (SMALL..=BIG).contains(&a);
    if fits(ax) && fits(ay) {
        return sqrt(ax * ax + ay * ay);
    }
    if ax.is_infinite() || ay.is_infinite() {
        return f32::INFINITY;
    }
    if ax.is_nan() || ay.is_nan() {
        return f32::NAN;
    }
    // 2^-e for the larger magnitude's binary exponent e (a subnormal's counts as -127),
    // kept a normal number: the scaled larger magnitude then lies in [1, 4).
    let exponent = ((ax.max(ay).to_bits() >> 23) & 0xff) as i32 - 127;
    let scale = f32::from_bits(((127 - exponent).clamp(1, 254) as u32) << 23);
    let (sx, sy) = (ax * scale, ay * scale);
    sqrt(sx * sx + sy * sy) / scale
}

/// Angles up to this magnitude are reduced by the three-part `π/2` alone (the quadrant count
/// then has at most 12 bits, so `q × PIO2_1` and `q × PIO2_2` are exact); larger ones are first
/// taken modulo the `f32` nearest `2π` (`libm::remainderf`, exact and in `f32`), rad.
const CODY_WAITE_MAX_RAD: f32 = 4096.0;
/// `π/2` as the sum of three `f32`: 8 significant bits, 11 more, then the rest.
const PIO2_1: f32 = 1.570_312_5;
const PIO2_2: f32 = 4.837_513e-4;
const PIO2_3: f32 = 7.549_79e-8;
/// Odd polynomial for `sin r - r` on `|r| <= π/4`, in `r³ (S1 + S2 r² + S3 r⁴)`; a weighted
/// least-squares fit to the relative error (3.8e-9 in exact arithmetic, below `f32`'s 6e-8).
const SIN_COEFFS: [f32; 3] = [-0.166_666_55, 0.008_332_161, -1.951_539_5e-4];
/// Even polynomial for `cos r - 1 + r²/2` on `|r| <= π/4`, in `r⁴ (C1 + C2 r² + C3 r⁴)`
/// (relative error 1.2e-10 in exact arithmetic).
const COS_COEFFS: [f32; 3] = [0.041_666_646, -0.001_388_731_6, 2.443_324_4e-5];

/// `(sin x, cos x)` of `x` radians, in `f32` arithmetic only: at most 8.8e-8 from the true
/// values over `|x| <= 4096` (about 1.5 ulp near 1; measured against `f64`, the tests assert
/// 1.2e-7), and always in `[-1, 1]`. Beyond 4,096 rad (no angle the kernel computes comes
/// near) the error grows by 1.75e-7 per turn in `x` (the `f32` `2π`'s own error). NaN for an
/// infinite or NaN angle. One reduction serves both (the callers need both).
pub fn sin_cos(x: f32) -> (f32, f32) {
    if !x.is_finite() {
        return (f32::NAN, f32::NAN);
    }
    let x = if libm::fabsf(x) > CODY_WAITE_MAX_RAD {
        libm::remainderf(x, core::f32::consts::TAU)
    } else {
        x
    };
    let q = libm::roundf(x * core::f32::consts::FRAC_2_PI);
    let r = ((x - q * PIO2_1) - q * PIO2_2) - q * PIO2_3;
    let z = r * r;
    let [s1, s2, s3] = SIN_COEFFS;
    let [c1, c2, c3] = COS_COEFFS;
    let sin_r = r + r * z * (s1 + z * (s2 + z * s3));
    let cos_r = 1.0 - 0.5 * z + z * z * (c1 + z * (c2 + z * c3));
    let (sin_r, cos_r) = (sin_r.clamp(-1.0, 1.0), cos_r.min(1.0));
    match (q as i32) & 3 {
        0 => (sin_r, cos_r),
        1 => (cos_r, -sin_r),
        2 => (-sin_r, -cos_r),
        _ => (-cos_r, sin_r),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sqrt_matches_libm_bit_for_bit() {
        let mut x = 1.0e-30_f32;
        while x < 1.0e30 {
            assert_eq!(sqrt(x).to_bits(), libm::sqrtf(x).to_bits(), "x = {x}");
            x *= 1.37;
        }
        assert!(sqrt(-1.0).is_nan());
        assert_eq!(sqrt(0.0), 0.0);
        assert_eq!(sqrt(f32::INFINITY), f32::INFINITY);
    }

    #[test]
    fn hypot_is_close_to_libm_and_safe_at_the_extremes() {
        for &(x, y) in &[
            (3.0, 4.0),
            (-1.5, 2.25),
            (1.0e-3, 7.0),
            (250.0, -310.0),
            (0.0, 0.0),
        ] {
            let (a, b) = (hypot(x, y), libm::hypotf(x, y));
            assert!((a - b).abs() <= 1.0e-6 * b.max(1.0), "{x}, {y}: {a} vs {b}");
        }
        // Beyond the fast path: scaled, to within an ulp of the exact value.
        for &(x, y) in &[
            (3.0e30f32, 4.0e30f32),
            (3.0e-30, 4.0e-30),
            (2.0e38, 2.0e38),
            (1.0e-40, 3.0e-41),
            (1.0e30, 1.0e-30),
            (-7.5e-25, 0.0),
        ] {
            let exact = (f64::from(x).powi(2) + f64::from(y).powi(2)).sqrt();
            let got = f64::from(hypot(x, y));
            // A subnormal result has only the subnormals' absolute precision.
            let ulp = (1.2e-7 * exact).max(f64::from(f32::from_bits(1)));
            assert!((got - exact).abs() <= ulp, "{x}, {y}: {got} vs {exact}");
        }
        assert_eq!(hypot(3.0e38, 3.0e38), f32::INFINITY);
        assert_eq!(hypot(f32::INFINITY, f32::NAN), f32::INFINITY);
        assert_eq!(hypot(f32::NAN, f32::NEG_INFINITY), f32::INFINITY);
        assert!(hypot(f32::NAN, 1.0).is_nan());
        assert!(hypot(1.0e30, f32::NAN).is_nan());
    }

    /// Against `f64` over the reduction's whole range, densely near the quadrant boundaries
    /// and at the angles the kernel uses, then beyond it.
    #[test]
    fn sin_cos_is_within_its_bound_of_f64() {
        let check = |x: f32, bound: f64| {
            let (s, c) = sin_cos(x);
            let (es, ec) = (f64::from(x).sin(), f64::from(x).cos());
            assert!(
                (f64::from(s) - es).abs() <= bound && (f64::from(c) - ec).abs() <= bound,
                "x = {x}: ({s}, {c}) against ({es}, {ec})"
            );
            assert!(
                (-1.0..=1.0).contains(&s) && (-1.0..=1.0).contains(&c),
                "x = {x}"
            );
        };
        let mut worst = 0.0f64;
        let mut x = -4096.0f32;
        while x <= 4096.0 {
            check(x, 1.2e-7);
            let (s, c) = sin_cos(x);
            worst = worst.max((f64::from(s) - f64::from(x).sin()).abs());
            worst = worst.max((f64::from(c) - f64::from(x).cos()).abs());
            x += 0.000_977 * (1.0 + libm::fabsf(x));
        }
        assert!(worst > 1.0e-9, "the sweep measured nothing: {worst}");
        for k in -64..=64 {
            let edge = k as f32 * core::f32::consts::FRAC_PI_4;
            for step in -8..=8 {
                check(edge + step as f32 * 1.0e-4, 1.2e-7);
            }
        }
        // Small angles keep their relative accuracy (sin x ≈ x).
        for &x in &[1.0e-3f32, -2.5e-5, 1.0e-20, 0.0] {
            let s = f64::from(sin_cos(x).0);
            let exact = f64::from(x).sin();
            assert!((s - exact).abs() <= 1.2e-7 * exact.abs(), "x = {x}");
            check(x, 1.2e-7);
        }
        assert_eq!(sin_cos(0.0), (0.0, 1.0));
        // Beyond 4096 rad: taken modulo the f32 2π, so within what that costs (q ulps of
        // 2π's rounding, 1.7e-7 per turn).
        for &x in &[5000.0f32, -1.0e5, 3.0e7] {
            let turns = f64::from(x).abs() / core::f64::consts::TAU;
            check(x, 1.2e-7 + 1.8e-7 * turns);
        }
        for x in [f32::INFINITY, f32::NEG_INFINITY, f32::NAN] {
            let (s, c) = sin_cos(x);
            assert!(s.is_nan() && c.is_nan());
        }
    }
}
