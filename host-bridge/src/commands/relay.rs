//! `mouthpose relay`: a fault-injecting relay between the host and the device, for testing the
//! link's recovery.
//!
//! It opens the device's tty (a serial port, device-sim's pty, QEMU's `-serial pty`), makes a
//! pty of its own for the host (printed on the first line of stdout, like device-sim's:
//! `relay: listening on /dev/pts/N`) and forwards bytes both ways. Each direction is cut into
//! wire frames at the `0x00` delimiters and each frame goes through a seeded
//! [`Injector`](crate::link::fault::Injector): bit flips, dropped and inserted bytes,
//! truncation, garbage between frames, delays, and device resets in the middle of a frame to
//! the device (`link::fault` has the fault model and the `--faults` grammar). Order is kept:
//! a delay holds up the whole direction.
//!
//! A reset needs a way to reset the device: `--reset-pid PID` sends `SIGUSR1` to device-sim
//! (which then rebuilds its service, as at power-on), `--reset-qemu SOCKET` sends
//! `system_reset` to a QEMU monitor started with `-monitor unix:SOCKET,server,nowait`.
//!
//! `SIGUSR1` turns the injection off, and on again at the next `SIGUSR1` (a fault burst, then a
//! clean line: the test for the session recovering by itself); frames forwarded meanwhile are
//! counted, and left as they are.
//!
//! The relay counts what it did per direction and writes it as JSON to `--stats FILE` (every
//! half second while it changes, and at the end); it ends on `SIGTERM` / `SIGINT` or when the
//! device goes away, printing the counts on stderr.

use std::io::Write;
use std::path::PathBuf;

use crate::link::fault::FaultSpec;

/// `mouthpose relay` arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct RelayArgs {
    /// The device's serial port or pty (device-sim's, or QEMU's `-serial pty`).
    #[arg(long, value_name = "PATH")]
    pub device: String,
    /// Faults per wire frame: `none`, or comma-separated KIND=P items, KIND one of flip, drop,
    /// insert, truncate, garbage, delay (delay=P:MS, longest delay in ms), reset; `to-device.`
    /// or `to-host.` before a kind limits it to one direction. Example:
    /// flip=0.01,drop=0.005,garbage=0.005,delay=0.02:30,reset=0.001
    #[arg(long, value_name = "SPEC", default_value = "none")]
    pub faults: FaultSpec,
    /// Seed of the fault generator (the same seed and bytes give the same faults).
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub seed: u64,
    /// Write the counts here as JSON (while running and at the end).
    #[arg(long, value_name = "FILE")]
    pub stats: Option<PathBuf>,
    /// Reset device-sim by sending SIGUSR1 to this process id.
    #[arg(long, value_name = "PID", conflicts_with = "reset_qemu")]
    pub reset_pid: Option<u32>,
    /// Reset QEMU by sending `system_reset` to this monitor socket
    /// (`-monitor unix:SOCKET,server,nowait`).
    #[arg(long, value_name = "SOCKET")]
    pub reset_qemu: Option<PathBuf>,
    /// Also make a symlink to the relay's pty here (replaced if it is a symlink already).
    #[arg(long, value_name = "PATH")]
    pub link: Option<PathBuf>,
    /// Log every injected fault on stderr.
    #[arg(long)]
    pub verbose: bool,
}

/// Runs the relay until `SIGTERM` / `SIGINT` or until the device goes away.
#[cfg(unix)]
pub fn run(args: &RelayArgs, out: &mut dyn Write) -> anyhow::Result<()> {
    unix::run(args, out)
}

/// The relay needs Unix pseudo-terminals.
#[cfg(not(unix))]
pub fn run(_args: &RelayArgs, _out: &mut dyn Write) -> anyhow::Result<()> {
    anyhow::bail!("relay needs a Unix pseudo-terminal (openpty)")
}

#[cfg(unix)]
mod unix {
    use std::collections::VecDeque;
    use std::fs::File;
    use std::io::{Read, Write};
    use std::os::unix::io::{AsRawFd, RawFd};
    use std::os::unix::net::UnixStream;
    use std::path::Path;
    use std::time::{Duration, Instant};

    use anyhow::{bail, Context};
    use nix::poll::{poll, PollFd, PollFlags};
    use serde_json::json;

    use super::RelayArgs;
    use crate::link::fault::{Direction, FaultCounts, FaultSpec, Framer, Injector, Piece};
    use crate::link::pty::{self, Pty, ReadOutcome};
    use crate::link::signal::{self, Flag};

    /// Bytes of a frame without its delimiter are forwarded as they are after this long.
    const TAIL_FLUSH: Duration = Duration::from_millis(50);
    /// ... or once this many are held.
    const TAIL_MAX_BYTES: usize = 4096;
    /// Bytes the other end does not take for this long are dropped (a UART sends regardless).
    const WRITE_WAIT: Duration = Duration::from_secs(1);
    /// How often the stats file is rewritten while the counts change.
    const STATS_EVERY: Duration = Duration::from_millis(500);
    /// Longest sleep while idle (for `release_exclusive` and the stop flag).
    const IDLE: Duration = Duration::from_millis(200);

    /// How a `reset` fault reaches the device.
    enum Resetter {
        None,
        Signal(i32),
        Qemu(UnixStream),
    }

    impl Resetter {
        fn reset(&mut self) -> anyhow::Result<()> {
            match self {
                Resetter::None => bail!("a reset fault with no --reset-pid or --reset-qemu"),
                Resetter::Signal(pid) => {
                    // SAFETY: kill(2) with a plain pid and signal number has no memory effects.
                    let r = unsafe { nix::libc::kill(*pid, nix::libc::SIGUSR1) };
                    if r != 0 {
                        return Err(std::io::Error::last_os_error())
                            .with_context(|| format!("SIGUSR1 to device-sim (pid {pid})"));
                    }
                    Ok(())
                }
                Resetter::Qemu(s) => {
                    s.write_all(b"system_reset\n")
                        .context("system_reset to the QEMU monitor")?;
                    Ok(())
                }
            }
        }

        /// Reads and forgets what the QEMU monitor says (its prompt and echo).
        fn drain(&mut self) {
            if let Resetter::Qemu(s) = self {
                let mut buf = [0u8; 1024];
                while matches!(s.read(&mut buf), Ok(n) if n > 0) {}
            }
        }
    }

    /// One direction: what came in, what is waiting to go out.
    struct Lane {
        dir: Direction,
        framer: Framer,
        injector: Injector,
        /// Frames forwarded as they came while the injection was off.
        clean: Injector,
        injecting: bool,
        tail_since: Option<Instant>,
        queue: VecDeque<Piece>,
        /// Bytes of the front `Piece::Bytes` already written.
        written: usize,
        paused_until: Option<Instant>,
        blocked_since: Option<Instant>,
        undeliverable_bytes: u64,
        verbose: bool,
    }

    impl Lane {
        fn new(dir: Direction, args: &RelayArgs) -> Lane {
            Lane {
                dir,
                framer: Framer::new(),
                injector: Injector::new(args.seed, dir, &args.faults),
                clean: Injector::new(args.seed, dir, &FaultSpec::none()),
                injecting: true,
                tail_since: None,
                queue: VecDeque::new(),
                written: 0,
                paused_until: None,
                blocked_since: None,
                undeliverable_bytes: 0,
                verbose: args.verbose,
            }
        }

        fn take_in(&mut self, bytes: &[u8], now: Instant) {
            let Lane {
                framer,
                injector,
                clean,
                injecting,
                queue,
                dir,
                verbose,
                ..
            } = self;
            let injector = if *injecting { injector } else { clean };
            framer.push(bytes, &mut |frame| {
                let before = injector.counts();
                queue.extend(injector.frame(frame));
                if *verbose {
                    log_faults(*dir, &before, &injector.counts());
                }
            });
            self.tail_since = match (self.framer.pending(), self.tail_since) {
                (0, _) => None,
                (_, Some(t)) => Some(t),
                (_, None) => Some(now),
            };
        }

        /// Forwards the unfinished tail once it is old or long.
        fn flush_tail(&mut self, now: Instant) {
            let stale = self.tail_since.is_some_and(|t| now - t >= TAIL_FLUSH)
                || self.framer.pending() >= TAIL_MAX_BYTES;
            if stale && self.framer.pending() > 0 {
                let tail = self.framer.take_pending();
                self.queue.push_back(self.injector.pass_unframed(&tail));
                self.tail_since = None;
            }
        }

        /// Whether the front of the queue is bytes that may go now.
        fn ready_to_write(&self, now: Instant) -> bool {
            self.paused_until.is_none_or(|t| now >= t)
                && matches!(self.queue.front(), Some(Piece::Bytes(_)))
        }

        /// Does what the queue says until it is empty, paused or the destination is full.
        fn pump(
            &mut self,
            dest: &mut impl Write,
            resetter: &mut Resetter,
            now: Instant,
        ) -> anyhow::Result<()> {
            loop {
                if self.paused_until.is_some_and(|t| now < t) {
                    return Ok(());
                }
                self.paused_until = None;
                match self.queue.front() {
                    None => return Ok(()),
                    Some(Piece::Pause(d)) => {
                        self.paused_until = Some(now + *d);
                        self.queue.pop_front();
                    }
                    Some(Piece::Reset) => {
                        resetter.reset()?;
                        if self.verbose {
                            eprintln!("relay: device reset");
                        }
                        self.queue.pop_front();
                    }
                    Some(Piece::Bytes(b)) => {
                        let n = pty::write_now(dest, &b[self.written..])
                            .with_context(|| format!("writing {}", self.dir.name()))?;
                        self.written += n;
                        if self.written < b.len() {
                            let since = *self.blocked_since.get_or_insert(now);
                            if now - since >= WRITE_WAIT {
                                // Nobody reads: drop what is queued, as a UART would send it
                                // into the void.
                                let lost: usize = self
                                    .queue
                                    .iter()
                                    .map(|p| match p {
                                        Piece::Bytes(b) => b.len(),
                                        _ => 0,
                                    })
                                    .sum::<usize>()
                                    - self.written;
                                self.undeliverable_bytes += lost as u64;
                                self.queue.retain(|p| !matches!(p, Piece::Bytes(_)));
                                self.written = 0;
                                self.blocked_since = None;
                                continue;
                            }
                            return Ok(());
                        }
                        self.blocked_since = None;
                        self.written = 0;
                        self.queue.pop_front();
                    }
                }
            }
        }

        /// When this lane next needs attention.
        fn next_wake(&self) -> Option<Instant> {
            let pause = self.paused_until.filter(|_| !self.queue.is_empty());
            let tail = self.tail_since.map(|t| t + TAIL_FLUSH);
            [pause, tail].into_iter().flatten().min()
        }
    }

    fn log_faults(dir: Direction, a: &FaultCounts, b: &FaultCounts) {
        let mut what = Vec::new();
        for (name, x, y) in [
            ("flip", a.flip, b.flip),
            ("drop", a.drop, b.drop),
            ("insert", a.insert, b.insert),
            ("truncate", a.truncate, b.truncate),
            ("garbage", a.garbage, b.garbage),
            ("reset", a.reset, b.reset),
        ] {
            if y > x {
                what.push(name.to_string());
            }
        }
        if b.delay > a.delay {
            what.push(format!("delay {} ms", b.delay_ms - a.delay_ms));
        }
        if !what.is_empty() {
            eprintln!(
                "relay: {} frame {}: {}",
                dir.name(),
                b.frames - 1,
                what.join(", ")
            );
        }
    }

    fn stats_json(
        args: &RelayArgs,
        pty: &str,
        lanes: &[Lane; 2],
        t0: Instant,
    ) -> serde_json::Value {
        let [down, up] = lanes;
        let (d, u) = (down.injector.counts(), up.injector.counts());
        json!({
            "seed": args.seed,
            "faults": args.faults.to_string(),
            "device": args.device,
            "pty": pty,
            "elapsed_s": (t0.elapsed().as_secs_f64() * 1000.0).round() / 1000.0,
            "to_device": d,
            "to_host": u,
            "clean_frames": {
                "to_device": down.clean.counts().frames,
                "to_host": up.clean.counts().frames,
            },
            "undeliverable_bytes": {
                "to_device": down.undeliverable_bytes,
                "to_host": up.undeliverable_bytes,
            },
            "total": {
                "frames": d.frames + u.frames,
                "corrupted": d.corrupted + u.corrupted,
                "resets": d.reset,
                "delays": d.delay + u.delay,
            },
        })
    }

    fn write_stats(path: &Path, v: &serde_json::Value) -> anyhow::Result<()> {
        let tmp = path.with_extension("tmp");
        std::fs::write(&tmp, format!("{v:#}\n"))
            .with_context(|| format!("writing {}", tmp.display()))?;
        std::fs::rename(&tmp, path).with_context(|| format!("writing {}", path.display()))
    }

    fn poll_fd(fd: RawFd, write: bool) -> PollFd {
        let mut f = PollFlags::POLLIN;
        if write {
            f |= PollFlags::POLLOUT;
        }
        PollFd::new(fd, f)
    }

    pub(super) fn run(args: &RelayArgs, out: &mut dyn Write) -> anyhow::Result<()> {
        let mut resetter = match (args.reset_pid, &args.reset_qemu) {
            (Some(pid), _) => {
                Resetter::Signal(i32::try_from(pid).with_context(|| format!("--reset-pid {pid}"))?)
            }
            (None, Some(sock)) => {
                let s = UnixStream::connect(sock).with_context(|| {
                    format!(
                        "--reset-qemu {}: cannot connect to the QEMU monitor (start QEMU with -monitor unix:{},server,nowait)",
                        sock.display(),
                        sock.display()
                    )
                })?;
                s.set_nonblocking(true)?;
                Resetter::Qemu(s)
            }
            (None, None) => Resetter::None,
        };
        if args.faults.resets() && matches!(resetter, Resetter::None) {
            bail!("--faults has resets: give --reset-pid PID (device-sim) or --reset-qemu SOCKET (QEMU)");
        }
        signal::watch(Flag::Stop).context("installing the SIGTERM handler")?;
        signal::watch(Flag::User1).context("installing the SIGUSR1 handler")?;
        let mut device: File =
            pty::open_tty(&args.device).with_context(|| format!("--device {}", args.device))?;
        let mut host = Pty::open().context("opening a pty")?;
        if let Some(link) = &args.link {
            pty::make_link(link, &host.path)
                .with_context(|| format!("--link {}", link.display()))?;
        }
        writeln!(out, "relay: listening on {}", host.path)?;
        out.flush()?;
        eprintln!(
            "relay: {} <-> {}, faults {}, seed {}; stop with SIGTERM or Ctrl-C",
            host.path, args.device, args.faults, args.seed
        );
        let t0 = Instant::now();
        let mut lanes = [
            Lane::new(Direction::ToDevice, args),
            Lane::new(Direction::ToHost, args),
        ];
        let (dev_fd, host_fd) = (device.as_raw_fd(), host.master.as_raw_fd());
        let mut buf = vec![0u8; 4096];
        let mut last_stats = Instant::now();
        let mut written_counts = None;
        let ended = loop {
            if signal::take(Flag::Stop) {
                break "stopped";
            }
            if signal::take(Flag::User1) {
                for lane in &mut lanes {
                    lane.injecting = !lane.injecting;
                }
                eprintln!(
                    "relay: fault injection {}",
                    if lanes[0].injecting { "on" } else { "off" }
                );
            }
            host.release_exclusive();
            resetter.drain();
            let now = Instant::now();
            let [down, up] = &mut lanes;
            down.flush_tail(now);
            up.flush_tail(now);
            down.pump(&mut device, &mut resetter, now)?;
            up.pump(&mut host.master, &mut resetter, now)?;
            if let Some(path) = &args.stats {
                let counts = (down.injector.counts(), up.injector.counts());
                if written_counts != Some(counts) && now - last_stats >= STATS_EVERY {
                    write_stats(path, &stats_json(args, &host.path, &lanes, t0))?;
                    written_counts = Some(counts);
                    last_stats = now;
                }
            }
            let [down, up] = &lanes;
            let wake = [down.next_wake(), up.next_wake(), Some(now + IDLE)]
                .into_iter()
                .flatten()
                .min()
                .unwrap_or(now + IDLE);
            let ms = wake
                .saturating_duration_since(now)
                .as_millis()
                .clamp(1, 1000) as i32;
            let mut fds = [
                poll_fd(dev_fd, down.ready_to_write(now)),
                poll_fd(host_fd, up.ready_to_write(now)),
            ];
            match poll(&mut fds, ms) {
                Ok(_) | Err(nix::errno::Errno::EINTR) => {}
                Err(e) => return Err(e).context("poll"),
            }
            let now = Instant::now();
            let [down, up] = &mut lanes;
            match pty::read_now(&mut device, &mut buf)
                .with_context(|| format!("reading {}", args.device))?
            {
                ReadOutcome::Data(n) => up.take_in(&buf[..n], now),
                ReadOutcome::Nothing => {}
                ReadOutcome::Closed => break "the device closed",
            }
            match pty::read_now(&mut host.master, &mut buf).context("reading the host's pty")? {
                ReadOutcome::Data(n) => down.take_in(&buf[..n], now),
                // We hold the slave open ourselves, so this does not happen; nothing to do.
                ReadOutcome::Nothing | ReadOutcome::Closed => {}
            }
        };
        let v = stats_json(args, &host.path, &lanes, t0);
        if let Some(path) = &args.stats {
            write_stats(path, &v)?;
        }
        eprintln!("relay: {ended}; {v}");
        Ok(())
    }
}
