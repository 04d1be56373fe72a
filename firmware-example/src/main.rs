//! mouthpose firmware example for the STM32F405 (Cortex-M4F, 168 MHz, 128 KiB SRAM + 64 KiB
//! CCM), run under QEMU's `netduinoplus2` or flashed with probe-rs.
//!
//! At boot: log the stack and grid sizes, run the self-test (one synthetic 3,000-point open mouth
//! through `mouthpose_kernel`, checked against its ground truth), log the stack high-water
//! mark, then do what the mode says:
//! - `selftest` (default under QEMU): exit with the self-test's status.
//! - `bench [N]`: measure N frames (default 4), see [`measure`]; then exit.
//! - `serve` (always on a real board, unless feature `bench`): the main loop, bytes from
//!   USART1 to the kernel's `service::Service` (the [`hook::Hook`]) and its replies back to
//!   USART1, with the instructions (QEMU) or cycles (board) each streamed frame cost logged.
//! - `fault` / `panic`: provoke a HardFault / a panic, to check that both end the run.
//!
//! Under QEMU the mode is the semihosting command line (`cargo run --release -- bench 8`).
//!
//! Memory: the 80 KiB voxel grid (4,096 cells by default, [`GRID_CELLS`]), the service's
//! buffers and the 1 KiB RX queue are zero-initialised statics (`.bss`); the stack has the
//! bottom 32 KiB of SRAM to itself, so that an overflow faults (`memory.x`).
#![no_std]
#![no_main]
#![deny(unsafe_op_in_unsafe_fn)]
#![warn(clippy::undocumented_unsafe_blocks)]

#[cfg(all(feature = "semihosting", feature = "rtt"))]
compile_error!("features `semihosting` (QEMU) and `rtt` (real board) select the defmt transport: enable exactly one (`--no-default-features --features rtt` for a board)");
#[cfg(not(any(feature = "semihosting", feature = "rtt")))]
compile_error!("enable feature `semihosting` (QEMU, the default) or `rtt` (real board)");

#[cfg(feature = "rtt")]
use defmt_rtt as _;
#[cfg(feature = "semihosting")]
use defmt_semihosting as _;
// The panic handler is in `fault` (defmt log, then semihosting exit or reset).

mod board;
mod fault;
mod hook;
mod measure;
mod selftest;
mod stack;
mod synth;

use cortex_m_rt::entry;
use mouthpose_kernel::service::Service;
use mouthpose_kernel::voxel::Voxel;
use mouthpose_kernel::Estimator;
use static_cell::{ConstStaticCell, StaticCell};
use stm32f4::stm32f405 as pac;

use board::Usart1;
use fault::{exit, Exit};
use hook::Hook;

/// Voxel grid capacity, cells: 4,096 x 20 bytes = 80 KiB of SRAM by default; the build
/// variable `MOUTHPOSE_FW_GRID_CELLS` changes it (`build.rs`; the sizes table in
/// `docs/BENCHMARKS.md` was made with it). The self-test frame fills about 2,200 cells (54 %
/// of 4,096); a frame with more distinct voxels than fit is reported by the kernel as
/// `Error::CapacityExceeded`, never truncated silently.
pub const GRID_CELLS: usize = parse_cells(env!("MOUTHPOSE_FW_GRID_CELLS"));

/// `MOUTHPOSE_FW_GRID_CELLS` as a number (`build.rs` has checked that it is one).
const fn parse_cells(s: &str) -> usize {
    let b = s.as_bytes();
    let mut i = 0;
    let mut n = 0usize;
    while i < b.len() {
        assert!(
            b[i].is_ascii_digit(),
            "MOUTHPOSE_FW_GRID_CELLS: digits only"
        );
        n = n * 10 + (b[i] - b'0') as usize;
        i += 1;
    }
    assert!(n > 0, "MOUTHPOSE_FW_GRID_CELLS must be positive");
    n
}

/// The voxel grid as this firmware stores it: one static array, handed to the service (the
/// hook) for good; the self-test and the bench run on the service's estimator.
pub type Grid = [Voxel; GRID_CELLS];

/// The service's estimator, which the self-test and the bench use, over the static grid.
///
/// Storage by reference rather than a static `Estimator<[Voxel; N]>`: the estimator's default
/// configuration (1 mm voxels) is not all zero bytes, which puts the whole static in `.data`
/// (measured: 82,004 bytes of `.data`, so 80 KiB more flash for its initial image and an
/// 80 KiB copy at every boot). The bare grid is all zeros and lands in `.bss`.
pub type Est<'a> = Estimator<&'a mut Grid>;

/// The voxel grid's storage.
static VOXELS: ConstStaticCell<Grid> = ConstStaticCell::new([Voxel::EMPTY; GRID_CELLS]);

/// The protocol service that `serve` runs, over the static grid. In a `StaticCell` (`.bss`,
/// built in place at run time) rather than on `main`'s stack: its 1 KiB receive and 256-byte
/// transmit buffers then show in the static RAM figures.
static SERVICE: StaticCell<Service<&'static mut Grid>> = StaticCell::new();

/// Bytes moved from the RX queue to the hook at a time.
const CHUNK_BYTES: usize = 64;
/// Frames measured by `bench` without a count.
const DEFAULT_BENCH_FRAMES: u32 = 4;

/// What to do after the self-test.
#[derive(Debug, Clone, Copy, PartialEq, Eq, defmt::Format)]
// A real board (no semihosting command line) only ever serves or benches.
#[cfg_attr(not(feature = "semihosting"), allow(dead_code))]
enum Mode {
    SelfTest,
    Bench(u32),
    Serve,
    Fault,
    Panic,
}

#[entry]
fn main() -> ! {
    let cp = cortex_m::Peripherals::take().unwrap_or_else(|| exit(Exit::Failure));
    let dp = pac::Peripherals::take().unwrap_or_else(|| exit(Exit::Failure));
    let boot_stack = stack::usage();
    defmt::info!(
        "mouthpose firmware-example {=str}: stack {=u32} B painted ({=u32} B in use at boot), voxel grid {=usize} cells = {=usize} B",
        env!("CARGO_PKG_VERSION"),
        boot_stack.size_bytes,
        boot_stack.used_bytes,
        GRID_CELLS,
        GRID_CELLS * Voxel::SIZE_BYTES
    );
    let mode = mode();
    defmt::info!("mode: {}", mode);

    let counters = measure::Counters {
        systick: board::SysTickCounter::start(cp.SYST),
        #[cfg(feature = "semihosting")]
        tim2: board::Tim2Counter::start(dp.TIM2, &dp.RCC),
    };
    let voxels: &'static mut Grid = VOXELS.take();
    // ---- HOOK -------------------------------------------------------------------------------
    // The kernel's protocol service on the same static grid (see `hook.rs`).
    let hook = start_service(voxels);
    // -----------------------------------------------------------------------------------------
    // The checks run on the service's estimator (no second one on the stack: its skin ring's
    // moments are 844 bytes); only `serve` returns.
    let passed = boot_checks(hook.estimator_mut(), mode, &counters);
    if !passed {
        // Serve anyway: the host can still talk to a board whose self-test failed, and the
        // defmt log says why.
        defmt::warn!("serving with a failed self-test");
    }

    let mut uart = Usart1::new(dp.USART1, &dp.RCC, &dp.GPIOA);
    defmt::info!(
        "serve: USART1 {=u32} baud, kernel service (protocol {=u16}, board {=str}, {=usize} voxel cells), waiting for the host",
        board::BAUD,
        mouthpose_kernel::wire::PROTOCOL_VERSION,
        hook::IDENTITY.board,
        GRID_CELLS
    );
    serve(&mut uart, hook, &counters)
}

/// The protocol service, built in place in its static. Never inlined: building it takes an
/// 808-byte frame, which would otherwise stay in `main`'s, under `serve`, for good.
#[inline(never)]
fn start_service(voxels: &'static mut Grid) -> &'static mut Service<&'static mut Grid> {
    SERVICE.init_with(|| Service::from_storage(voxels, hook::IDENTITY))
}

/// The self-test on the service's estimator, then the mode's own work. Returns (the
/// self-test's verdict) only in `serve` mode; every other mode ends the program here. Never
/// inlined: its frame must be off the stack before `serve` runs.
#[inline(never)]
fn boot_checks(estimator: &mut Est<'_>, mode: Mode, counters: &measure::Counters) -> bool {
    let t0 = counters.systick.now();
    let outcome = selftest::run(estimator);
    let ticks = counters.systick.now() - t0;
    let passed = match &outcome {
        Ok(o) => {
            let e = &o.estimate;
            defmt::info!("selftest: estimate {}", e);
            if o.passed() {
                defmt::info!(
                    "selftest: PASS state={} centre_err_mm={=f32} normal_err_deg={=f32} voxels={=u32} quality={=f32} ticks={=u64}",
                    e.state,
                    o.centre_err_mm,
                    o.normal_err_deg,
                    e.points.voxels,
                    e.quality.score,
                    ticks
                );
            } else {
                defmt::error!(
                    "selftest: FAIL state={} centre_err_mm={=f32} (max {=f32}) normal_err_deg={=f32} (max {=f32})",
                    e.state,
                    o.centre_err_mm,
                    selftest::MAX_CENTRE_ERR_MM,
                    o.normal_err_deg,
                    selftest::MAX_NORMAL_ERR_DEG
                );
            }
            o.passed()
        }
        Err(e) => {
            defmt::error!("selftest: FAIL kernel error {}", e);
            false
        }
    };
    defmt::info!("stack: {}", stack::usage());

    match mode {
        Mode::SelfTest => exit(if passed { Exit::Success } else { Exit::Failure }),
        Mode::Bench(frames) => {
            measure::calibrate(counters);
            let r = measure::run(estimator, counters, frames);
            defmt::info!("stack: {}", stack::usage());
            if !r.repeatable {
                defmt::error!(
                    "bench: frames without a SysTick wrap differ (see the per-frame list)"
                );
            }
            let ok = passed && r.repeatable && r.failures == 0;
            exit(if ok { Exit::Success } else { Exit::Failure })
        }
        Mode::Fault => provoke_fault(),
        Mode::Panic => panic!("panic requested on the command line"),
        Mode::Serve => passed,
    }
}

/// The main loop: queued RX bytes to the hook, its replies to TX; sleeps while idle.
///
/// Each call of the hook is timed ([`measure::Counters::fine`]: instructions under QEMU,
/// cycles on a board) and a `serve: frame` line logs what each streamed frame cost, from the
/// call that opened it to the one that produced its final reply (`EndFrame`: the estimate).
/// Under QEMU (feature `semihosting`) interrupts are masked during each call, so that the RX
/// interrupts of bytes arriving meanwhile do not count: QEMU's USART holds further input back
/// while a received byte is unread (its `can_receive` is false while RXNE is set), so nothing
/// is lost. On a board the RX interrupt must keep running (a frame's `finish` takes longer
/// than the RX queue lasts at 921,600 baud), so the figure includes it.
fn serve(uart: &mut Usart1, hook: &mut impl Hook, counters: &measure::Counters) -> ! {
    let mut chunk = [0u8; CHUNK_BYTES];
    let mut errors = uart.rx_errors();
    let mut meter = measure::FrameMeter::new();
    loop {
        let n = uart.read_available(&mut chunk);
        if n > 0 {
            let before = hook.open_frame();
            let mut sent = 0usize;
            let mut call = || {
                let t0 = counters.fine();
                hook.on_bytes(&chunk[..n], &mut |reply: &[u8]| {
                    sent += reply.len();
                    uart.write_all(reply)
                });
                counters.fine().wrapping_sub(t0)
            };
            #[cfg(feature = "semihosting")]
            let cost = cortex_m::interrupt::free(|_| call());
            #[cfg(not(feature = "semihosting"))]
            let cost = call();
            if let Some(frame) = meter.on_call(before, hook.open_frame(), n, sent, cost) {
                defmt::info!("serve: frame {}, {}", frame, stack::usage());
            }
        }
        let now = uart.rx_errors();
        if now != errors {
            defmt::warn!("serve: RX lost bytes: {}", now);
            errors = now;
        }
        // Sleep until an interrupt unless a byte is already queued; checking and sleeping with
        // interrupts masked closes the race with an RX interrupt in between (a pending
        // interrupt still wakes WFI, and runs as soon as the mask is lifted).
        cortex_m::interrupt::free(|_| {
            if !uart.rx_ready() {
                cortex_m::asm::wfi();
            }
        });
    }
}

/// The mode: the semihosting command line under QEMU, `serve` on a real board (or `bench`
/// with the feature of that name).
fn mode() -> Mode {
    if cfg!(feature = "bench") {
        return Mode::Bench(DEFAULT_BENCH_FRAMES);
    }
    #[cfg(feature = "semihosting")]
    {
        mode_from_cmdline()
    }
    #[cfg(not(feature = "semihosting"))]
    {
        Mode::Serve
    }
}

/// `[prog] [selftest | bench [N] | serve | fault | panic]`; anything unknown is a self-test,
/// with a warning.
#[cfg(feature = "semihosting")]
fn mode_from_cmdline() -> Mode {
    let Ok(args) = semihosting::experimental::env::args::<128>() else {
        return Mode::SelfTest;
    };
    let mut it = (&args).skip(1).map(|a| a.unwrap_or(""));
    match it.next() {
        None | Some("selftest") => Mode::SelfTest,
        Some("bench") => Mode::Bench(
            it.next()
                .and_then(|n| n.parse().ok())
                .unwrap_or(DEFAULT_BENCH_FRAMES),
        ),
        Some("serve") => Mode::Serve,
        Some("fault") => Mode::Fault,
        Some("panic") => Mode::Panic,
        Some(other) => {
            defmt::warn!("unknown mode {=str}: running the self-test", other);
            Mode::SelfTest
        }
    }
}

/// Reads an address where nothing is mapped (just below SRAM, where an overflowing stack
/// would go), which must end in the HardFault handler with a precise bus fault.
fn provoke_fault() -> ! {
    const UNMAPPED: usize = 0x1FFF_FFF0;
    // SAFETY: deliberately invalid: the read faults before it returns, and the HardFault
    // handler exits. Nothing observes a value.
    let v = unsafe { core::ptr::read_volatile(UNMAPPED as *const u32) };
    defmt::error!(
        "fault: read of {=usize:#x} returned {=u32:#x} instead of faulting",
        UNMAPPED,
        v
    );
    exit(Exit::Failure)
}
