//! Stack high-water mark.
//!
//! cortex-m-rt's `paint-stack` feature fills the whole stack region, `_stack_end..
//! _stack_start` (all of CCM, see `memory.x`), with [`STACK_PAINT_VALUE`] in the reset handler,
//! before any Rust code runs. The stack grows down from `_stack_start`; the lowest word that is
//! no longer painted is as deep as it has ever reached. (A frame that reserved stack without
//! writing all of it can hide a few words below that mark; the figure is a lower bound, good to
//! within one such frame.)

use cortex_m_rt::STACK_PAINT_VALUE;

extern "C" {
    // Linker symbols from cortex-m-rt's link.x / our memory.x: only their addresses matter.
    static _stack_start: u32;
    static _stack_end: u32;
}

/// Stack usage figures, bytes.
#[derive(Debug, Clone, Copy, defmt::Format)]
pub struct StackUsage {
    /// Size of the stack region.
    pub size_bytes: u32,
    /// Deepest use so far (high-water mark).
    pub used_bytes: u32,
    /// In use right now (top of stack minus the current stack pointer).
    pub current_bytes: u32,
}

/// Scans the painted region from its bottom for the first word that is no longer painted.
#[inline(never)]
pub fn usage() -> StackUsage {
    let top = core::ptr::addr_of!(_stack_start) as usize;
    let bottom = core::ptr::addr_of!(_stack_end) as usize;
    let sp = cortex_m::register::msp::read() as usize;
    let mut addr = bottom;
    // Only the words below the current stack pointer are read: they belong to no live Rust
    // object (the stack has no owner there), and the scan stops at the stack pointer at worst.
    while addr < sp {
        // SAFETY: `addr` is word-aligned (both bounds are, per the linker script's asserts)
        // and lies in `_stack_end..sp`, mapped RAM below the live stack that nothing else
        // references; a volatile read of it has no effect on the program.
        let word = unsafe { core::ptr::read_volatile(addr as *const u32) };
        if word != STACK_PAINT_VALUE {
            break;
        }
        addr += 4;
    }
    StackUsage {
        size_bytes: (top - bottom) as u32,
        used_bytes: (top - addr) as u32,
        current_bytes: (top - sp) as u32,
    }
}
