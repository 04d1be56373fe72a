//! Unix signals as flags, for the long-running commands (`device-sim`: `SIGUSR1` resets its
//! service; `relay`: `SIGTERM` / `SIGINT` end it after writing its statistics). The handler
//! only sets an atomic flag; the command's loop polls it. Unix only.

use std::sync::atomic::{AtomicBool, Ordering};

/// Which flag a signal sets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flag {
    /// `SIGUSR1`.
    User1,
    /// `SIGTERM` or `SIGINT`.
    Stop,
}

static USER1: AtomicBool = AtomicBool::new(false);
static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_user1(_: nix::libc::c_int) {
    USER1.store(true, Ordering::SeqCst);
}

extern "C" fn on_stop(_: nix::libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

fn install(
    signal: nix::libc::c_int,
    handler: extern "C" fn(nix::libc::c_int),
) -> std::io::Result<()> {
    // SAFETY: the handler only stores to an atomic (async-signal-safe); `sigaction` is given a
    // zeroed, then filled, struct that lives for the call. No SA_RESTART: a blocking poll(2)
    // returns EINTR, so the loop sees the flag at once.
    let r = unsafe {
        let mut action: nix::libc::sigaction = std::mem::zeroed();
        action.sa_sigaction = handler as usize;
        nix::libc::sigemptyset(&mut action.sa_mask);
        action.sa_flags = 0;
        nix::libc::sigaction(signal, &action, std::ptr::null_mut())
    };
    if r == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// Installs the handler that sets `flag`.
pub fn watch(flag: Flag) -> std::io::Result<()> {
    match flag {
        Flag::User1 => install(nix::libc::SIGUSR1, on_user1),
        Flag::Stop => {
            install(nix::libc::SIGTERM, on_stop)?;
            install(nix::libc::SIGINT, on_stop)
        }
    }
}

/// Whether the signal came since the last call (and clears the flag).
pub fn take(flag: Flag) -> bool {
    match flag {
        Flag::User1 => USER1.swap(false, Ordering::SeqCst),
        Flag::Stop => STOP.swap(false, Ordering::SeqCst),
    }
}
