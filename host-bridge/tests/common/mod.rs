//! Shared by the end-to-end tests: child processes that can never outlive or hang a test.

use std::process::{Child, ExitStatus};
use std::thread;
use std::time::{Duration, Instant};

/// The firmware under QEMU (only some tests use it).
#[allow(dead_code)]
pub mod qemu;

/// A child process that is killed (and reaped) when dropped.
pub struct Guard(pub Child);

impl Drop for Guard {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

impl Guard {
    /// Waits for the exit, at most `limit`; panics (the drop then kills it) past it.
    pub fn wait_for(&mut self, limit: Duration, what: &str) -> ExitStatus {
        let t0 = Instant::now();
        loop {
            if let Some(s) = self.0.try_wait().expect("try_wait") {
                return s;
            }
            assert!(
                t0.elapsed() < limit,
                "{what}: still running after {limit:?}, killed"
            );
            thread::sleep(Duration::from_millis(20));
        }
    }
}
