//! Where the bytes received on USART1 go, and where the reply bytes come from.
//!
//! The main loop ([`crate::serve`]) only moves bytes: it drains the RX queue in chunks of up
//! to 64 bytes, calls [`Hook::on_bytes`] with each chunk, and writes whatever the hook passes
//! to `reply` to USART1 before it reads more. Everything protocol-shaped lives behind this
//! trait. (The method is `on_bytes`, like `Service::on_bytes`, because `Service` already has an
//! inherent `handle` for decoded messages.)
//!
//! # Swapping in `mouthpose_kernel::service`
//! Until the kernel's `Service` state machine (COBS + postcard + CRC frames) is part of the
//! kernel, the hook is [`Echo`]: it sends every byte back, so that the host side can test the
//! link. To switch, as the service looks today (`Service::from_storage(storage, identity)`,
//! `on_bytes(&mut self, input: &[u8], out: &mut impl FnMut(&[u8]))`):
//!
//! 1. `Cargo.toml`: kernel features `["defmt", "wire"]` (`wire` brings `serde` and postcard),
//!    then `cargo update -p mouthpose-kernel` to lock postcard.
//! 2. Here, add:
//!    ```ignore
//!    use mouthpose_kernel::service::{Identity, Service};
//!    use mouthpose_kernel::wire::FirmwareVersion;
//!    use mouthpose_kernel::voxel::Voxel;
//!
//!    /// What `Info` reports.
//!    pub const IDENTITY: Identity = Identity {
//!        board: "stm32f405",
//!        firmware: FirmwareVersion { major: 0, minor: 1, patch: 0 },
//!    };
//!
//!    impl<S: AsRef<[Voxel]> + AsMut<[Voxel]>> Hook for Service<S> {
//!        fn on_bytes(&mut self, bytes: &[u8], reply: &mut dyn FnMut(&[u8])) {
//!            Service::on_bytes(self, bytes, &mut |frame: &[u8]| reply(frame));
//!        }
//!    }
//!    ```
//! 3. In `main.rs`, at the line marked `HOOK`, build the service on the same static grid:
//!    `let mut hook = Service::from_storage(voxels, hook::IDENTITY);` (about 1.4 KiB of
//!    receive/transmit buffers on `main`'s stack frame, which never returns; or put it in a
//!    `static_cell::StaticCell`).
//!
//! [`Echo`] can then go. The self-test and `bench` keep using the kernel directly.

use crate::Grid;

/// Consumes received bytes and produces reply bytes.
pub trait Hook {
    /// Handles `bytes` (any split of the stream: a chunk may end mid-frame) and calls `reply`
    /// zero or more times with bytes to transmit, in order.
    fn on_bytes(&mut self, bytes: &[u8], reply: &mut dyn FnMut(&[u8]));
}

/// Placeholder hook: echoes every byte. It takes the voxel grid that the service will own,
/// so that the swap is one constructor.
pub struct Echo {
    _grid: &'static mut Grid,
    echoed: u32,
}

impl Echo {
    /// Takes the grid the service will use.
    pub fn new(grid: &'static mut Grid) -> Self {
        Echo {
            _grid: grid,
            echoed: 0,
        }
    }
}

impl Hook for Echo {
    fn on_bytes(&mut self, bytes: &[u8], reply: &mut dyn FnMut(&[u8])) {
        self.echoed = self.echoed.wrapping_add(bytes.len() as u32);
        defmt::debug!(
            "echo: {=usize} bytes ({=u32} so far)",
            bytes.len(),
            self.echoed
        );
        reply(bytes);
    }
}
