//! Where the bytes received on USART1 go, and where the reply bytes come from.
//!
//! The main loop ([`crate::serve`]) only moves bytes: it drains the RX queue in chunks of up
//! to 64 bytes, calls [`Hook::on_bytes`] with each chunk, and writes whatever the hook passes
//! to `reply` to USART1 before it reads more. Everything protocol-shaped lives behind this
//! trait. (The method is `on_bytes`, like `Service::on_bytes`, because `Service` already has an
//! inherent `handle` for decoded messages.)
//!
//! # The kernel's `Service`
//! The hook is `mouthpose_kernel::service::Service` (COBS + postcard + CRC-32 frames,
//! `docs/PROTOCOL.md`) over the firmware's static voxel grid. It was plugged in as follows,
//! which is also how to plug in another protocol:
//!
//! 1. `Cargo.toml`: kernel features `["defmt", "wire"]` (`wire` brings `serde` and postcard,
//!    no alloc), then `cargo update -p mouthpose-kernel` to lock postcard.
//! 2. Here: [`IDENTITY`] (what `Info` reports) and `impl Hook for Service<S>`, a forward to
//!    `Service::on_bytes`. [`Hook::open_frame`] lets the main loop count the instructions each
//!    streamed frame costs (`serve: frame ...` log lines).
//! 3. `main.rs`, at the line marked `HOOK`: `Service::from_storage(voxels, hook::IDENTITY)` on
//!    the same static grid the self-test used, kept in a `StaticCell` (its 1 KiB receive and
//!    256-byte transmit buffers are then `.bss`, counted by `llvm-size`, not stack).
//!
//! The self-test and `bench` keep using the kernel directly. When testing the link, use a
//! message whose reply differs from the request (`Hello` -> `Info`): the `Ping` frame and its
//! `Pong` reply are the same bytes (tag 1 both ways, same nonce), so an echo would pass a
//! `Ping` test.

use mouthpose_kernel::service::{Identity, Service};
use mouthpose_kernel::voxel::Voxel;
use mouthpose_kernel::wire::FirmwareVersion;

/// What `Info` reports. The version is the crate's (`Cargo.toml`), checked at compile time.
pub const IDENTITY: Identity = Identity {
    board: "stm32f405",
    firmware: FirmwareVersion {
        major: 0,
        minor: 1,
        patch: 0,
    },
};

const _: () = {
    let v = env!("CARGO_PKG_VERSION").as_bytes();
    assert!(
        v.len() == 5 && v[0] == b'0' && v[2] == b'1' && v[4] == b'0',
        "update hook::IDENTITY.firmware to the crate version"
    );
};

/// Consumes received bytes and produces reply bytes.
pub trait Hook {
    /// Handles `bytes` (any split of the stream: a chunk may end mid-frame) and calls `reply`
    /// zero or more times with bytes to transmit, in order.
    fn on_bytes(&mut self, bytes: &[u8], reply: &mut dyn FnMut(&[u8]));

    /// The sequence number of the frame being received, if any (for the per-frame counts).
    fn open_frame(&self) -> Option<u32> {
        None
    }
}

impl<S: AsRef<[Voxel]> + AsMut<[Voxel]>> Hook for Service<S> {
    fn on_bytes(&mut self, bytes: &[u8], reply: &mut dyn FnMut(&[u8])) {
        Service::on_bytes(self, bytes, &mut |frame: &[u8]| reply(frame));
    }

    fn open_frame(&self) -> Option<u32> {
        Service::open_frame(self)
    }
}
