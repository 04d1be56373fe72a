//! Ending the program: [`exit`], the panic handler and the HardFault handler.
//!
//! Under QEMU (feature `semihosting`) every end is a semihosting exit, so QEMU itself exits
//! with the status: 0 for success, 1 for a failed self-test, a panic or a fault. A fault can
//! never leave QEMU spinning (and the runner puts QEMU under `timeout` as well).
//!
//! On a real board (feature `rtt`) the same calls exit `probe-rs run` through semihosting when
//! a debugger is attached; without one a semihosting call would itself fault, so the board
//! resets instead: the host sees the link go quiet and the boot banner again.

use cortex_m_rt::{exception, ExceptionFrame};

/// How the program ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, defmt::Format)]
pub enum Exit {
    /// Everything asked for was done and passed.
    Success,
    /// A check failed, or a panic or fault happened.
    Failure,
}

/// Ends the program (see the module docs). Flushes nothing: defmt-semihosting writes each
/// frame synchronously, and defmt-rtt's buffer is read by the probe.
pub fn exit(status: Exit) -> ! {
    use cortex_m_semihosting::debug;
    let code = match status {
        Exit::Success => debug::EXIT_SUCCESS,
        Exit::Failure => debug::EXIT_FAILURE,
    };
    #[cfg(feature = "rtt")]
    {
        // Semihosting needs a debugger to catch its breakpoint; without one, reset.
        if !cortex_m::peripheral::DCB::is_debugger_attached() {
            cortex_m::peripheral::SCB::sys_reset();
        }
    }
    debug::exit(code);
    // Only reached if the host ignored the exit request.
    loop {
        cortex_m::asm::bkpt();
    }
}

#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    defmt::error!("panic: {}", defmt::Display2Format(info));
    exit(Exit::Failure)
}

/// Logs the stacked exception frame and the fault status registers, then exits with failure.
///
/// The frame is on the stack that faulted (MSP: the firmware never uses PSP). A stack overflow
/// runs off the bottom of CCM into unmapped memory, and the exception entry's own push faults
/// too: the core locks up and QEMU stops (its `timeout` still ends the run).
#[exception]
unsafe fn HardFault(frame: &ExceptionFrame) -> ! {
    // SAFETY: SCB's fault status and address registers are read-only here; the fault
    // handler runs at the highest configurable priority and nothing else is running.
    let scb = unsafe { &*cortex_m::peripheral::SCB::PTR };
    let (hfsr, cfsr) = (scb.hfsr.read(), scb.cfsr.read());
    let (mmfar, bfar) = (scb.mmfar.read(), scb.bfar.read());
    defmt::error!(
        "HardFault: pc={=u32:#010x} lr={=u32:#010x} xpsr={=u32:#010x} r0={=u32:#x} r1={=u32:#x} r2={=u32:#x} r3={=u32:#x} r12={=u32:#x}",
        frame.pc(),
        frame.lr(),
        frame.xpsr(),
        frame.r0(),
        frame.r1(),
        frame.r2(),
        frame.r3(),
        frame.r12()
    );
    defmt::error!(
        "HardFault: hfsr={=u32:#010x} cfsr={=u32:#010x} mmfar={=u32:#010x} bfar={=u32:#010x}",
        hfsr,
        cfsr,
        mmfar,
        bfar
    );
    exit(Exit::Failure)
}

#[exception]
unsafe fn DefaultHandler(irqn: i16) {
    defmt::error!("unexpected exception or interrupt {=i16}", irqn);
    exit(Exit::Failure)
}
