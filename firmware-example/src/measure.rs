//! `bench`: instructions (QEMU) or cycles (real board) per 3,000-point frame.
//!
//! # Method
//! SysTick runs on the processor clock as a 64-bit counter ([`SysTickCounter`]). The kernel
//! runs the synthetic frame ([`crate::synth::OpenMouth::DEFAULT`], 1 mm voxels, robust mode,
//! automatic state) `frames` times between two SysTick reads; the difference over `frames` is
//! the cost of one frame: the frame's `begin` (grid reset), the 3,000 pushes (with the point
//! generator that produces them, logged separately) and `finish`.
//!
//! - On a real STM32F405, SysTick counts core cycles: the figure is cycles per frame (flash
//!   wait states and the ART accelerator included).
//! - Under QEMU there are no cycles (DWT CYCCNT is not emulated). `qemu-run.sh` passes
//!   `-icount shift=0`: virtual time advances exactly 1 ns per executed instruction. QEMU's
//!   netduinoplus2 clocks SysTick at 168 MHz of that virtual time, so one SysTick tick is
//!   1000/168 ~ 5.95 instructions, and instructions = ticks * 1000 / 168. TIM2 (QEMU's
//!   STM32F2xx timer model counts at 1 GHz of virtual time) counts instructions one for one
//!   and is logged next to it. [`calibrate`] checks both against a loop of known length
//!   (`cortex_m::asm::delay`: 2 instructions per iteration) before the frames run.
//!
//! The SysTick exception that extends the 24-bit counter runs once per 2^24 ticks (about
//! 100 M instructions under QEMU) and costs a few instructions; the frames it lands in count
//! them too, so per-frame figures are compared only between frames without a wrap.
//!
//! Instruction counts are deterministic (same ELF, same count on every run), which makes them
//! the number to compare across kernel changes. They are not cycles: a Cortex-M4F takes 1 to
//! 14 cycles per instruction (FPU divide and square root 14, loads with flash wait states,
//! taken branches 2-4).

use core::hint::black_box;

use mouthpose_kernel::pipeline::Config;

use crate::board::SysTickCounter;
#[cfg(feature = "semihosting")]
use crate::board::Tim2Counter;
use crate::synth::OpenMouth;
use crate::{selftest, Est};

/// QEMU netduinoplus2's SysTick (processor) clock, Hz of virtual time.
pub const QEMU_SYSTICK_HZ: u64 = 168_000_000;
/// Frames whose individual counts are kept and logged.
const KEEP: usize = 8;

/// SysTick ticks to instructions under `-icount shift=0` (1 instruction = 1 ns), rounded to
/// the nearest: `ticks * 1e9 / 168e6 = ticks * 125 / 21`. In 32 bits, since a 64-bit
/// division would link the runtime's `__aeabi_uldivmod` (about 0.9 KiB of flash, for logging
/// alone): exact up to [`MAX_TICKS_EXACT`] ticks (204 M instructions, 13 frames' worth),
/// saturating there.
pub fn qemu_ticks_to_instructions(ticks: u64) -> u64 {
    const { assert!(1_000_000_000 * 21 == QEMU_SYSTICK_HZ * 125) };
    let t = u32::try_from(ticks)
        .unwrap_or(u32::MAX)
        .min(MAX_TICKS_EXACT);
    // 21 is odd, so `t * 125 / 21` is never halfway: adding 10 rounds it to the nearest.
    u64::from((t * 125 + 10) / 21)
}

/// Most SysTick ticks [`qemu_ticks_to_instructions`] converts exactly (`t * 125 + 10` fits
/// 32 bits).
pub const MAX_TICKS_EXACT: u32 = (u32::MAX - 10) / 125;

/// `a / b` in 32 bits (no 64-bit division in the firmware, [`qemu_ticks_to_instructions`]),
/// `a` saturated at `u32::MAX` (25 s of SysTick at 168 MHz); `b` at least 1.
fn div_u32(a: u64, b: u32) -> u64 {
    u64::from(u32::try_from(a).unwrap_or(u32::MAX) / b.max(1))
}

/// The counters a bench reads.
pub struct Counters {
    /// Processor-clock SysTick.
    pub systick: SysTickCounter,
    /// QEMU's 1 GHz TIM2, the instruction-exact cross-check.
    #[cfg(feature = "semihosting")]
    pub tim2: Tim2Counter,
}

impl Counters {
    /// TIM2 (QEMU), or SysTick's low 32 bits on a real board (TIM2 counts the 84 MHz APB1
    /// timer clock there, which measures nothing useful here).
    pub fn fine(&self) -> u32 {
        #[cfg(feature = "semihosting")]
        {
            self.tim2.now()
        }
        #[cfg(not(feature = "semihosting"))]
        {
            self.systick.now() as u32
        }
    }
}

/// One measured frame.
#[derive(Debug, Clone, Copy, Default, defmt::Format)]
pub struct FrameCount {
    /// SysTick ticks.
    pub ticks: u64,
    /// TIM2 counts (instructions under QEMU).
    pub fine: u32,
    /// SysTick wraps during the frame.
    pub wraps: u32,
}

/// Result of [`run`].
#[derive(Debug, Clone, Copy, defmt::Format)]
pub struct BenchResult {
    /// Frames run.
    pub frames: u32,
    /// SysTick ticks for all frames, between two reads.
    pub total_ticks: u64,
    /// Frames that did not produce an estimate (0 expected).
    pub failures: u32,
    /// Every kept frame without a SysTick wrap had the same TIM2 count.
    pub repeatable: bool,
}

/// Logs the calibration loop: ticks for a known instruction count.
pub fn calibrate(c: &Counters) {
    const ITERATIONS: u32 = 1_000_000;
    let (s0, t0) = (c.systick.now(), c.fine());
    // `delay(n)` runs n + 1 iterations of `subs; bne`: 2 * (n + 1) instructions.
    cortex_m::asm::delay(ITERATIONS - 1);
    let (s1, t1) = (c.systick.now(), c.fine());
    let ticks = s1 - s0;
    defmt::info!(
        "calibration: loop of {=u32} instructions (+ the counter reads) = {=u64} SysTick ticks = {=u64} instructions at 168 MHz per 1 GHz; TIM2 {=u32}",
        2 * ITERATIONS,
        ticks,
        qemu_ticks_to_instructions(ticks),
        t1.wrapping_sub(t0)
    );
}

/// Runs `frames` frames of the default scene, logs the cost per frame and a breakdown.
pub fn run(est: &mut Est<'_>, c: &Counters, frames: u32) -> BenchResult {
    let scene = OpenMouth::DEFAULT;
    let frames = frames.max(1);
    let mut kept = [FrameCount::default(); KEEP];
    let mut failures = 0u32;

    let start = c.systick.now();
    for i in 0..frames {
        let (s0, t0, w0) = (c.systick.now(), c.fine(), c.systick.wraps());
        if selftest::run_frame(est, &scene).is_err() {
            failures += 1;
        }
        let (s1, t1, w1) = (c.systick.now(), c.fine(), c.systick.wraps());
        if (i as usize) < KEEP {
            kept[i as usize] = FrameCount {
                ticks: s1 - s0,
                fine: t1.wrapping_sub(t0),
                wraps: w1 - w0,
            };
        }
    }
    let total_ticks = c.systick.now() - start;

    let kept = &kept[..(frames as usize).min(KEEP)];
    let mut reference = None;
    let mut repeatable = true;
    for f in kept.iter().filter(|f| f.wraps == 0) {
        match reference {
            None => reference = Some(f.fine),
            Some(r) => repeatable &= r == f.fine,
        }
    }
    defmt::info!("bench: per frame (first {=usize}): {}", kept.len(), kept);
    let per_frame = div_u32(total_ticks, frames);
    if cfg!(feature = "semihosting") {
        defmt::info!(
            "bench: {=u32} frames x {=u32} points at 1 mm voxels: {=u64} SysTick ticks/frame = {=u64} instructions/frame (SysTick); {=u32} instructions/frame (TIM2, frames without a SysTick wrap); {=u32} failed",
            frames,
            scene.points,
            per_frame,
            qemu_ticks_to_instructions(per_frame),
            reference.unwrap_or(0),
            failures
        );
    } else {
        defmt::info!(
            "bench: {=u32} frames x {=u32} points at 1 mm voxels: {=u64} cycles/frame = {=u64} us at {=u32} MHz; {=u32} failed",
            frames,
            scene.points,
            per_frame,
            div_u32(per_frame, crate::board::SYSCLK_HZ / 1_000_000),
            crate::board::SYSCLK_HZ / 1_000_000,
            failures
        );
    }
    breakdown(est, c, &scene);
    BenchResult {
        frames,
        total_ticks,
        failures,
        repeatable,
    }
}

/// One more frame, phase by phase (TIM2 under QEMU: instructions).
fn breakdown(est: &mut Est<'_>, c: &Counters, scene: &OpenMouth) {
    let t0 = c.fine();
    let generated = scene.iter().fold(0.0f32, |acc, p| acc + black_box(p)[2]);
    black_box(generated);
    let t1 = c.fine();
    let begun = est.begin(&Config::default()).is_ok();
    let t2 = c.fine();
    for p in scene.iter() {
        est.push_point(p);
    }
    let t3 = c.fine();
    let finished = est.finish().is_ok();
    let t4 = c.fine();
    let generate = t1.wrapping_sub(t0);
    let push_all = t3.wrapping_sub(t2);
    defmt::info!(
        "bench: breakdown: begin (grid reset) {=u32}, {=u32} pushes {=u32} ({=u32} per point without the generator's {=u32}), finish {=u32}; ok={=bool}",
        t2.wrapping_sub(t1),
        scene.points,
        push_all,
        push_all.saturating_sub(generate) / scene.points,
        generate,
        t4.wrapping_sub(t3),
        begun && finished
    );
    // libm's sqrtf is a software routine on this target (the kernel uses it throughout); the
    // M4F's VSQRT.F32 would be one instruction (14 cycles).
    const CALLS: u32 = 1000;
    let t5 = c.fine();
    let mut acc = 0.0f32;
    for i in 0..CALLS {
        acc += libm::sqrtf(black_box(100.0 + i as f32));
    }
    black_box(acc);
    let t6 = c.fine();
    defmt::info!(
        "bench: libm::sqrtf {=u32} instructions per call (with the loop)",
        t6.wrapping_sub(t5) / CALLS
    );
}

/// What one frame streamed through the service cost (`serve` mode), from [`FrameMeter`].
#[derive(Debug, Clone, Copy, defmt::Format)]
pub struct FrameCost {
    /// The frame's sequence number.
    pub seq: u32,
    /// Calls of the hook, from the one that opened the frame to the one that closed it.
    pub calls: u32,
    /// Bytes received in those calls (the frame's messages, and whatever shared their chunks).
    pub bytes_in: u32,
    /// Bytes sent in those calls (the final reply: `Result`, or the reason it was dropped).
    pub bytes_out: u32,
    /// Instructions (QEMU, TIM2) or cycles (board) spent in those calls.
    pub instructions: u32,
    /// Of which the last call: the one holding `EndFrame`, i.e. the estimate (`finish`), the
    /// reply's encoding and its transmission.
    pub last_call: u32,
}

/// Adds up the cost of the hook's calls frame by frame, using [`crate::hook::Hook::open_frame`]
/// before and after each call. A frame whose `BeginFrame` and `EndFrame` arrive in the same
/// call (only a frame of a few points can) is not reported.
pub struct FrameMeter {
    open: Option<FrameCost>,
}

impl FrameMeter {
    /// No frame open.
    pub const fn new() -> Self {
        FrameMeter { open: None }
    }

    /// Records one call that took `cost` counts, received `bytes_in` and sent `bytes_out`;
    /// returns the cost of the frame it closed, if it closed one.
    pub fn on_call(
        &mut self,
        before: Option<u32>,
        after: Option<u32>,
        bytes_in: usize,
        bytes_out: usize,
        cost: u32,
    ) -> Option<FrameCost> {
        let (bytes_in, bytes_out) = (bytes_in as u32, bytes_out as u32);
        if let Some(f) = self.open.as_mut() {
            f.calls += 1;
            f.bytes_in = f.bytes_in.saturating_add(bytes_in);
            f.bytes_out = f.bytes_out.saturating_add(bytes_out);
            f.instructions = f.instructions.saturating_add(cost);
            f.last_call = cost;
        }
        let closed = if before.is_some() && after != before {
            self.open.take()
        } else {
            None
        };
        if let Some(seq) = after {
            if after != before {
                self.open = Some(FrameCost {
                    seq,
                    calls: 1,
                    bytes_in,
                    bytes_out: 0,
                    instructions: cost,
                    last_call: cost,
                });
            }
        }
        closed
    }
}
