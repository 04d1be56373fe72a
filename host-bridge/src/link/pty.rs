//! Pseudo-terminals for the programs that stand in for a serial port (`device-sim`, `relay`):
//! a raw-mode pty pair whose slave path a host opens like a serial port, plus the few tty
//! calls around it. Unix only.
//!
//! The owner keeps the slave side open itself ([`Pty::slave`]), so that the pty stays up while
//! hosts come and go (reading a master whose slave is closed by everyone gives `EIO`).

use std::fs::{File, OpenOptions};
use std::io::{self, ErrorKind, Read, Write};
use std::os::unix::fs::OpenOptionsExt;
use std::os::unix::io::{AsRawFd, RawFd};
use std::path::Path;

use nix::fcntl::{fcntl, FcntlArg, OFlag};
use nix::poll::{poll, PollFd, PollFlags};
use nix::pty::{grantpt, posix_openpt, ptsname_r, unlockpt, PtyMaster};
use nix::sys::termios::{cfmakeraw, tcgetattr, tcsetattr, SetArg};

/// A pty pair in raw mode (no echo, no line editing, 8-bit clean); the master is non-blocking.
#[derive(Debug)]
pub struct Pty {
    /// The side this program reads and writes.
    pub master: PtyMaster,
    /// The other side, kept open so that the pty survives hosts closing it.
    pub slave: File,
    /// The slave's path (`/dev/pts/N`): what a host opens.
    pub path: String,
}

fn nix_err(what: &str, e: nix::Error) -> io::Error {
    io::Error::new(io::Error::from(e).kind(), format!("{what}: {e}"))
}

impl Pty {
    /// Opens a new pty pair in raw mode.
    pub fn open() -> io::Result<Pty> {
        let master = posix_openpt(OFlag::O_RDWR | OFlag::O_NOCTTY)
            .map_err(|e| nix_err("posix_openpt", e))?;
        grantpt(&master).map_err(|e| nix_err("grantpt", e))?;
        unlockpt(&master).map_err(|e| nix_err("unlockpt", e))?;
        let path = ptsname_r(&master).map_err(|e| nix_err("ptsname", e))?;
        let slave = OpenOptions::new()
            .read(true)
            .write(true)
            .custom_flags(nix::libc::O_NOCTTY)
            .open(&path)
            .map_err(|e| io::Error::new(e.kind(), format!("opening {path}: {e}")))?;
        make_raw(slave.as_raw_fd())?;
        set_nonblocking(master.as_raw_fd())?;
        Ok(Pty {
            master,
            slave,
            path,
        })
    }

    /// Lets the next host open the pty even if the last one was killed before it could clear
    /// TIOCEXCL (which, on a pty, outlives its holder while the pair stays open). A live host
    /// keeps its flock(2), so a second `mouthpose stream` still finds the port busy.
    pub fn release_exclusive(&self) {
        // SAFETY: `slave` is an open tty descriptor for the duration of the call, and TIOCNXCL
        // takes no argument.
        unsafe {
            nix::libc::ioctl(self.slave.as_raw_fd(), nix::libc::TIOCNXCL);
        }
    }
}

/// Puts the tty `fd` in raw mode (`cfmakeraw`: 8N1, no echo, no line editing, no translation).
pub fn make_raw(fd: RawFd) -> io::Result<()> {
    let mut t = tcgetattr(fd).map_err(|e| nix_err("tcgetattr", e))?;
    cfmakeraw(&mut t);
    tcsetattr(fd, SetArg::TCSANOW, &t).map_err(|e| nix_err("tcsetattr", e))
}

/// Makes reads and writes on `fd` return `WouldBlock` instead of waiting.
pub fn set_nonblocking(fd: RawFd) -> io::Result<()> {
    let flags = fcntl(fd, FcntlArg::F_GETFL).map_err(|e| nix_err("fcntl", e))?;
    let flags = OFlag::from_bits_truncate(flags) | OFlag::O_NONBLOCK;
    fcntl(fd, FcntlArg::F_SETFL(flags)).map_err(|e| nix_err("fcntl", e))?;
    Ok(())
}

/// Opens a tty (a serial port, or another program's pty) for non-blocking reads and writes,
/// in raw mode, without making it the controlling terminal.
pub fn open_tty(path: &str) -> io::Result<File> {
    let f = OpenOptions::new()
        .read(true)
        .write(true)
        .custom_flags(nix::libc::O_NOCTTY | nix::libc::O_NONBLOCK)
        .open(path)
        .map_err(|e| io::Error::new(e.kind(), format!("opening {path}: {e}")))?;
    make_raw(f.as_raw_fd())?;
    Ok(f)
}

/// Makes `link` a symlink to `target`, replacing `link` only if it is a symlink already.
pub fn make_link(link: &Path, target: &str) -> io::Result<()> {
    if let Ok(meta) = link.symlink_metadata() {
        if !meta.file_type().is_symlink() {
            return Err(io::Error::new(
                ErrorKind::AlreadyExists,
                format!(
                    "{}: exists and is not a symlink; not replacing it",
                    link.display()
                ),
            ));
        }
        std::fs::remove_file(link)?;
    }
    std::os::unix::fs::symlink(target, link)
}

/// What one non-blocking read gave.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReadOutcome {
    /// `n` bytes.
    Data(usize),
    /// Nothing available now.
    Nothing,
    /// The other side is gone for good (end of file, or `EIO` on a pty).
    Closed,
}

/// One non-blocking read.
pub fn read_now(r: &mut impl Read, buf: &mut [u8]) -> io::Result<ReadOutcome> {
    match r.read(buf) {
        Ok(0) => Ok(ReadOutcome::Closed),
        Ok(n) => Ok(ReadOutcome::Data(n)),
        Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::Interrupted) => {
            Ok(ReadOutcome::Nothing)
        }
        Err(e) if e.raw_os_error() == Some(nix::libc::EIO) => Ok(ReadOutcome::Closed),
        Err(e) => Err(e),
    }
}

/// Writes as much of `bytes` as the descriptor takes now; returns how many it took (`EIO`,
/// nobody on the other side of a pty, counts as taking everything: a UART sends regardless).
pub fn write_now(w: &mut impl Write, bytes: &[u8]) -> io::Result<usize> {
    let mut done = 0;
    while done < bytes.len() {
        match w.write(&bytes[done..]) {
            Ok(0) => break,
            Ok(n) => done += n,
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) if e.kind() == ErrorKind::WouldBlock => break,
            Err(e) if e.raw_os_error() == Some(nix::libc::EIO) => return Ok(bytes.len()),
            Err(e) => return Err(e),
        }
    }
    Ok(done)
}

/// Writes all of `bytes` to the non-blocking `w` (descriptor `fd`), waiting up to `wait_ms`
/// for room each time; returns the bytes dropped because nobody took them in time.
pub fn write_waiting(
    w: &mut impl Write,
    fd: RawFd,
    mut bytes: &[u8],
    wait_ms: i32,
) -> io::Result<usize> {
    while !bytes.is_empty() {
        let n = write_now(w, bytes)?;
        bytes = &bytes[n..];
        if bytes.is_empty() {
            break;
        }
        let mut fds = [PollFd::new(fd, PollFlags::POLLOUT)];
        if matches!(poll(&mut fds, wait_ms), Ok(0)) {
            return Ok(bytes.len());
        }
    }
    Ok(0)
}
