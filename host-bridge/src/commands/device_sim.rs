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
    use std::fs::{File, OpenOptions};
    use std::io::{ErrorKind, Read, Write};
    use std::os::unix::fs::OpenOptionsExt;
    use std::os::unix::io::AsRawFd;
    use std::path::Path;

    use anyhow::{bail, Context};
    use mouthpose_kernel::service::{Identity, Service};
    use mouthpose_kernel::voxel::Voxel;
    use mouthpose_kernel::wire::FirmwareVersion;
    use nix::fcntl::{fcntl, FcntlArg, OFlag};
    use nix::poll::{poll, PollFd, PollFlags};
    use nix::pty::{grantpt, posix_openpt, ptsname_r, unlockpt, PtyMaster};
    use nix::sys::termios::{cfmakeraw, tcgetattr, tcsetattr, SetArg};

    use super::{DeviceSimArgs, BOARD};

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

    /// Wake-up period while idle, ms (for [`release_exclusive`]).
    const IDLE_MS: i32 = 200;

    pub(super) fn run(args: &DeviceSimArgs, out: &mut dyn Write) -> anyhow::Result<()> {
        if args.capacity == 0 {
            bail!("--capacity must be at least 1 cell");
        }
        let (mut master, slave, path) = open_pty()?;
        if let Some(link) = &args.link {
            make_link(link, &path)?;
        }
        writeln!(out, "device-sim: listening on {path}")?;
        out.flush()?;
        eprintln!(
            "device-sim: {} voxel cells ({} KiB), protocol {}; stop with Ctrl-C",
            args.capacity,
            args.capacity * Voxel::SIZE_BYTES / 1024,
            mouthpose_kernel::wire::PROTOCOL_VERSION
        );
        let mut service = Service::from_storage(vec![Voxel::EMPTY; args.capacity], IDENTITY);
        let mut buf = vec![0u8; 4096];
        let mut replies = Vec::new();
        loop {
            release_exclusive(&slave);
            let mut fds = [PollFd::new(master.as_raw_fd(), PollFlags::POLLIN)];
            match poll(&mut fds, IDLE_MS) {
                Ok(0) => continue,
                Ok(_) => {}
                Err(nix::errno::Errno::EINTR) => continue,
                Err(e) => return Err(e).context("poll on the pty"),
            }
            let n = match master.read(&mut buf) {
                Ok(0) => break,
                Ok(n) => n,
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::Interrupted) => {
                    continue
                }
                // EIO: the pty's other side is gone for good.
                Err(e) if e.raw_os_error() == Some(nix::libc::EIO) => break,
                Err(e) => return Err(e).context("reading the pty"),
            };
            replies.clear();
            service.on_bytes(&buf[..n], &mut |frame: &[u8]| {
                replies.extend_from_slice(frame)
            });
            write_replies(&mut master, &replies)?;
        }
        eprintln!("device-sim: the pty closed");
        Ok(())
    }

    /// Lets the next host open the pty even if the last one was killed before it could clear
    /// TIOCEXCL (which, on a pty, outlives its holder while device-sim keeps the pair open).
    /// A live host keeps its flock(2), so a second `mouthpose stream` still finds it busy.
    fn release_exclusive(slave: &File) {
        // SAFETY: `slave` is an open tty descriptor for the duration of the call, and TIOCNXCL
        // takes no argument.
        unsafe {
            nix::libc::ioctl(slave.as_raw_fd(), nix::libc::TIOCNXCL);
        }
    }

    /// A pty pair in raw mode: the master, the slave (kept open) and the slave's path.
    fn open_pty() -> anyhow::Result<(PtyMaster, File, String)> {
        let master = posix_openpt(OFlag::O_RDWR | OFlag::O_NOCTTY).context("posix_openpt")?;
        grantpt(&master).context("grantpt")?;
        unlockpt(&master).context("unlockpt")?;
        let path = ptsname_r(&master).context("ptsname")?;
        let slave = OpenOptions::new()
            .read(true)
            .write(true)
            .custom_flags(nix::libc::O_NOCTTY)
            .open(&path)
            .with_context(|| format!("opening {path}"))?;
        let mut t = tcgetattr(slave.as_raw_fd()).context("tcgetattr")?;
        cfmakeraw(&mut t);
        tcsetattr(slave.as_raw_fd(), SetArg::TCSANOW, &t).context("tcsetattr")?;
        fcntl(master.as_raw_fd(), FcntlArg::F_SETFL(OFlag::O_NONBLOCK)).context("fcntl")?;
        Ok((master, slave, path))
    }

    fn make_link(link: &Path, target: &str) -> anyhow::Result<()> {
        if let Ok(meta) = link.symlink_metadata() {
            if !meta.file_type().is_symlink() {
                bail!(
                    "--link {}: exists and is not a symlink; not replacing it",
                    link.display()
                );
            }
            std::fs::remove_file(link)
                .with_context(|| format!("removing the old link {}", link.display()))?;
        }
        std::os::unix::fs::symlink(target, link)
            .with_context(|| format!("--link {}: cannot create the symlink", link.display()))
    }

    /// Writes `bytes` to the master, waiting up to [`WRITE_WAIT_MS`] for room each time.
    fn write_replies(master: &mut PtyMaster, mut bytes: &[u8]) -> anyhow::Result<()> {
        while !bytes.is_empty() {
            match master.write(bytes) {
                Ok(n) => bytes = &bytes[n..],
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) if e.kind() == ErrorKind::WouldBlock => {
                    let mut fds = [PollFd::new(master.as_raw_fd(), PollFlags::POLLOUT)];
                    if matches!(poll(&mut fds, WRITE_WAIT_MS), Ok(0)) {
                        eprintln!(
                            "device-sim: nobody reads the pty; {} reply bytes dropped",
                            bytes.len()
                        );
                        return Ok(());
                    }
                }
                Err(e) if e.raw_os_error() == Some(nix::libc::EIO) => return Ok(()),
                Err(e) => return Err(e).context("writing the pty"),
            }
        }
        Ok(())
    }
}
