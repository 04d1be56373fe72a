//! `mouthpose device-sim`: `kernel::service::Service` on a pseudo-terminal, so that `stream`
//! can be run without a board.
//!
//! It holds no logic of its own: bytes read from the pty go to [`Service::on_bytes`], the
//! reply frames it produces are written back. The service is built like the firmware's
//! (`firmware-example`: the same kernel code over a grid of [`FIRMWARE_GRID_CELLS`] voxel
//! cells), so with the default `--capacity` its `Result`s are byte for byte the firmware's.
//! Only `Info` tells them apart: its board name is [`BOARD`].
//!
//! The pty is in raw mode (no echo, no line editing, 8-bit clean). device-sim keeps the slave
//! side open itself, so the pty stays up while hosts come and go; it runs until it is killed.
//!
//! # Reset
//! `SIGUSR1` (`kill -USR1 PID`; the PID is on the second line, on stderr) resets the device as
//! a power cycle resets the board: the service is built anew, so its configuration, its open
//! frame and any half-received frame are gone, and nothing is sent. Bytes that arrived before
//! the signal are handled first, so a reset sent in the middle of a frame (as `mouthpose
//! relay` does) falls in the middle of that frame. The protocol itself has no reset message:
//! the host finds out from `NotConfigured` or a broken frame, as it would with a board.

use std::io::Write;
use std::path::PathBuf;

/// Voxel cells of the firmware's grid (`firmware-example`, `GRID_CELLS`).
pub const FIRMWARE_GRID_CELLS: usize = 4096;

/// Board name device-sim reports in `Info`.
pub const BOARD: &str = "device-sim";

/// `mouthpose device-sim` arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct DeviceSimArgs {
    /// Voxel grid cells (the firmware has 4096).
    #[arg(long, value_name = "CELLS", default_value_t = FIRMWARE_GRID_CELLS)]
    pub capacity: usize,
    /// Also make a symlink to the pty here (replaced if it is a symlink already).
    #[arg(long, value_name = "PATH")]
    pub link: Option<PathBuf>,
}

/// Runs device-sim: prints `device-sim: listening on /dev/pts/N` as the first line of `out`,
/// then serves until killed.
#[cfg(unix)]
pub fn run(args: &DeviceSimArgs, out: &mut dyn Write) -> anyhow::Result<()> {
    unix::run(args, out)
}

/// device-sim needs a Unix pseudo-terminal.
#[cfg(not(unix))]
pub fn run(_args: &DeviceSimArgs, _out: &mut dyn Write) -> anyhow::Result<()> {
    anyhow::bail!("device-sim needs a Unix pseudo-terminal (openpty)")
}

#[cfg(unix)]
mod unix {
    use std::io::Write;
    use std::os::unix::io::AsRawFd;

    use anyhow::{bail, Context};
    use mouthpose_kernel::service::{Identity, Service};
    use mouthpose_kernel::voxel::Voxel;
    use mouthpose_kernel::wire::FirmwareVersion;
    use nix::poll::{poll, PollFd, PollFlags};

    use super::{DeviceSimArgs, BOARD};
    use crate::link::pty::{self, Pty, ReadOutcome};
    use crate::link::signal::{self, Flag};

    /// What `Info` reports: the firmware's version, device-sim's name.
    const IDENTITY: Identity = Identity {
        board: BOARD,
        firmware: FirmwareVersion {
            major: 0,
            minor: 1,
            patch: 0,
        },
    };

    /// Longest wait for the host to take a reply, ms; a UART sends regardless, so after this
    /// the rest of the reply is dropped (nobody is reading the pty).
    const WRITE_WAIT_MS: i32 = 1000;

    /// Wake-up period while idle, ms (for [`Pty::release_exclusive`]).
    const IDLE_MS: i32 = 200;

    fn power_on(cells: usize) -> Service<Vec<Voxel>> {
        Service::from_storage(vec![Voxel::EMPTY; cells], IDENTITY)
    }

    pub(super) fn run(args: &DeviceSimArgs, out: &mut dyn Write) -> anyhow::Result<()> {
        if args.capacity == 0 {
            bail!("--capacity must be at least 1 cell");
        }
        signal::watch(Flag::User1).context("installing the SIGUSR1 (reset) handler")?;
        let mut pty = Pty::open().context("opening a pty")?;
        let fd = pty.master.as_raw_fd();
        if let Some(link) = &args.link {
            pty::make_link(link, &pty.path)
                .with_context(|| format!("--link {}", link.display()))?;
        }
        writeln!(out, "device-sim: listening on {}", pty.path)?;
        out.flush()?;
        eprintln!(
            "device-sim: {} voxel cells ({} KiB), protocol {}; reset with SIGUSR1 (kill -USR1 {}), stop with Ctrl-C",
            args.capacity,
            args.capacity * Voxel::SIZE_BYTES / 1024,
            mouthpose_kernel::wire::PROTOCOL_VERSION,
            std::process::id()
        );
        let mut service = power_on(args.capacity);
        let mut resets = 0u64;
        let mut buf = vec![0u8; 4096];
        let mut replies = Vec::new();
        loop {
            pty.release_exclusive();
            let mut fds = [PollFd::new(fd, PollFlags::POLLIN)];
            match poll(&mut fds, IDLE_MS) {
                Ok(_) | Err(nix::errno::Errno::EINTR) => {}
                Err(e) => return Err(e).context("poll on the pty"),
            }
            // Whatever has arrived is handled before a reset that was asked for meanwhile, so
            // that a reset sent in the middle of a frame falls in the middle of that frame.
            loop {
                let n = match pty::read_now(&mut pty.master, &mut buf).context("reading the pty")? {
                    ReadOutcome::Data(n) => n,
                    ReadOutcome::Nothing => break,
                    ReadOutcome::Closed => {
                        eprintln!("device-sim: the pty closed");
                        return Ok(());
                    }
                };
                replies.clear();
                service.on_bytes(&buf[..n], &mut |frame: &[u8]| {
                    replies.extend_from_slice(frame)
                });
                let dropped = pty::write_waiting(&mut pty.master, fd, &replies, WRITE_WAIT_MS)
                    .context("writing the pty")?;
                if dropped > 0 {
                    eprintln!("device-sim: nobody reads the pty; {dropped} reply bytes dropped");
                }
            }
            if signal::take(Flag::User1) {
                // As at power-on: no configuration, no open frame, an empty receive buffer.
                service = power_on(args.capacity);
                resets += 1;
                eprintln!("device-sim: reset ({resets} so far)");
            }
        }
    }
}
