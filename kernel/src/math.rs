//! Square roots at the speed of the FPU.
//!
//! `libm::sqrtf` is a portable software routine (no `arm` arch module in libm), so on the
//! Cortex-M4F every square root costs a loop of integer steps, although the FPU has `VSQRT.F32`
//! (14 cycles, correctly rounded like IEEE 754 `sqrt`). [`sqrt`] uses that instruction when the
//! target has a VFP unit and `libm::sqrtf` everywhere else; both return the correctly rounded
//! square root, so results are bit-identical across the two paths.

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
/// else (huge, tiny, infinite or NaN) goes to `libm::hypotf`, which handles it exactly.
#[inline]
pub fn hypot(x: f32, y: f32) -> f32 {
    const BIG: f32 = 1.152_921_5e18; // 2^60
    const SMALL: f32 = 8.673_617e-19; // 2^-60
    let (ax, ay) = (libm::fabsf(x), libm::fabsf(y));
    let fits = |a: f32| a == 0.0 || (SMALL..=BIG).contains(&a);
    if fits(ax) && fits(ay) {
        sqrt(ax * ax + ay * ay)
    } else {
        libm::hypotf(x, y)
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
        assert_eq!(hypot(3.0e30, 4.0e30), libm::hypotf(3.0e30, 4.0e30));
        assert_eq!(hypot(3.0e-30, 4.0e-30), libm::hypotf(3.0e-30, 4.0e-30));
        assert_eq!(hypot(f32::INFINITY, f32::NAN), f32::INFINITY);
        assert!(hypot(f32::NAN, 1.0).is_nan());
    }
}
