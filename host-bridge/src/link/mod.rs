//! `link`: the host end of the serial protocol (`docs/PROTOCOL.md`), over a serial port.
//!
//! A [`Link`] sends [`HostMsg`] frames (encoded by `kernel::wire`) and cuts the reply stream
//! into [`DeviceMsg`] frames with a [`FrameAccumulator`]. It knows the exchanges, not the
//! maths:
//! - [`Link::connect`]: `Hello` -> `Info` (checks the protocol version);
//! - [`Link::configure`]: `Configure` -> `Configured` / `ConfigRejected`;
//! - [`Link::frame`]: `BeginFrame`, chunks (depth rows or points), `EndFrame` -> `Result` of
//!   the same `seq`;
//! - [`Link::ping`]: `Ping` -> `Pong`.
//!
//! # Timeouts and retries
//! Every exchange waits at most [`LinkOptions::timeout`] for its answer (for a frame: after
//! the last byte was written, plus the time the bytes take at [`LinkOptions::baud`]). On a
//! timeout, a `BadCrc` / `TooLong`, an `OutOfSequence` or `Malformed` for the frame, or a
//! damaged reply, the whole exchange is sent again, up to [`LinkOptions::retries`] more
//! times, after a `0x00` that flushes the device's receiver and with the input discarded.
//! Each frame attempt has a fresh `seq`, so that a late answer to an abandoned attempt cannot
//! be taken for the answer to the new one. After the last attempt the error names the
//! exchange ([`LinkError::Timeout`], [`LinkError::Failed`]).
//!
//! # What is accepted
//! Every frame is CRC-checked by the accumulator; a damaged one fails the attempt. A `Result`
//! is only taken for the `seq` of the attempt in flight; any other answer is stale and
//! ignored. `Configured` carries no sequence number, so [`Link::configure`] sends a `Ping` with
//! a fresh nonce just before the `Configure` and takes a configuration answer only after that
//! `Pong`: the device answers in order, so an answer after the `Pong` can only be the
//! `Configure`'s. A device that answers `NotConfigured` has lost its state (a reset): the link
//! shakes hands again (`Hello` -> `Info`, protocol checked), sends the configuration again and
//! goes on with the next attempt; that answer costs no attempt, once per frame (the attempt the
//! reset broke was counted), so a frame takes at most `retries + 2` attempts. [`Link::stats`] counts what was detected and retried
//! (`docs/PROTOCOL.md`, "Faults and recovery").
//!
//! # Costs
//! [`Link::traffic`] counts every byte written and read; [`FrameReport`] has the wire cost of
//! one frame ([`FrameStats`]) and its timings.

mod error;
pub mod fault;
mod port;
#[cfg(unix)]
pub mod pty;
#[cfg(unix)]
pub mod signal;
#[cfg(test)]
mod tests;

use std::collections::VecDeque;
use std::io;
use std::time::{Duration, Instant};

use mouthpose_kernel::camera::Intrinsics;
use mouthpose_kernel::pipeline::Config;
use mouthpose_kernel::wire::{
    decode_device, encode_host, Capacities, DeviceMsg, Feed, FirmwareVersion, FrameAccumulator,
    FrameEncoder, FrameStats, HostMsg, WireError, MAX_FRAME_BYTES, PROTOCOL_VERSION,
    UART_BITS_PER_BYTE,
};
use mouthpose_kernel::{Error, Estimate};

pub use error::{Fault, LinkError};
pub use port::{list_ports, open, PortInfo, SerialTransport, Transport};

/// Default baud rate: the firmware's (921,600, 8N1).
pub const DEFAULT_BAUD: u32 = 921_600;
/// Default read timeout per attempt, ms.
pub const DEFAULT_TIMEOUT_MS: u64 = 2000;
/// Default retries after the first attempt.
pub const DEFAULT_RETRIES: u32 = 2;

/// Intrinsics sent with a configuration for point frames, which do not use them (the device
/// needs valid ones): the D405 depth stream at 848 x 480.
pub const POINTS_INTRINSICS: Intrinsics = Intrinsics {
    width: 848,
    height: 480,
    fx_px: 426.6,
    fy_px: 426.6,
    ppx_px: 424.0,
    ppy_px: 240.0,
    depth_unit_mm: 0.1,
};

/// How patient the link is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LinkOptions {
    /// Longest wait for an answer, per attempt.
    pub timeout: Duration,
    /// Attempts after the first one.
    pub retries: u32,
    /// Baud rate of the line (8N1), for the time the bytes of a frame take on the wire.
    pub baud: u32,
}

impl Default for LinkOptions {
    fn default() -> Self {
        LinkOptions {
            timeout: Duration::from_millis(DEFAULT_TIMEOUT_MS),
            retries: DEFAULT_RETRIES,
            baud: DEFAULT_BAUD,
        }
    }
}

/// The device's `Info`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DeviceInfo {
    /// Its protocol version.
    pub protocol: u16,
    /// Firmware version.
    pub firmware: FirmwareVersion,
    /// Board name.
    pub board: String,
    /// Limits (voxel cells, frame and chunk sizes).
    pub capacities: Capacities,
}

/// Bytes moved, counted at the port.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Traffic {
    /// Written to the device.
    pub bytes_sent: u64,
    /// Read from the device.
    pub bytes_received: u64,
}

impl Traffic {
    /// What moved since `before`.
    pub fn since(&self, before: Traffic) -> Traffic {
        Traffic {
            bytes_sent: self.bytes_sent - before.bytes_sent,
            bytes_received: self.bytes_received - before.bytes_received,
        }
    }
}

/// What the link detected and did about it, since it was opened: the host's half of a fault
/// run's figures (`mouthpose relay` counts what was injected).
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct LinkStats {
    /// Frames asked for ([`Link::frame`] calls).
    pub frames: u64,
    /// Frames answered with a `Result` (an estimate or the kernel's typed error).
    pub answered: u64,
    /// Frames given up after the last attempt (the error says why).
    pub lost: u64,
    /// Frames (answered or lost) that took more than one attempt.
    pub retried: u64,
    /// Frame attempts beyond the first, in all.
    pub retries: u64,
    /// Failed attempts of any exchange (frame, `Configure`, `Hello`, `Ping`): every fault the
    /// link detected.
    pub detected: u64,
    /// [`LinkStats::detected`] by [`Fault::kind`].
    pub detected_by: std::collections::BTreeMap<String, u64>,
    /// [`LinkStats::lost`] by the [`Fault::kind`] of the last attempt.
    pub lost_by: std::collections::BTreeMap<String, u64>,
    /// Handshakes again after the device had lost its configuration (a reset).
    pub reconnects: u64,
    /// Configuration answers (`Configured`, `ConfigRejected`, `Busy`) that came before the
    /// fence's `Pong`: late answers to an abandoned `Configure`, ignored.
    pub stale: u64,
}

impl LinkStats {
    fn detect(&mut self, fault: Fault) {
        self.detected += 1;
        *self
            .detected_by
            .entry(fault.kind().to_string())
            .or_default() += 1;
    }
}

/// One frame's content.
#[derive(Debug, Clone, Copy)]
pub enum FrameData<'a> {
    /// Camera-frame points, mm; each must be finite (see [`mouthpose_kernel::wire::point_to_wire`]).
    Points(&'a [[f32; 3]]),
    /// A masked depth image, row-major, `width` pixels per row (nonzero mask = masked).
    DepthRows {
        /// Pixels per row.
        width: u16,
        /// Depth counts.
        depth: &'a [u16],
        /// Mask.
        mask: &'a [u8],
        /// The skin ring around the mask (same shape, nonzero = ring pixel), sent after the
        /// masked rows as `SkinRowsChunk`s; `None` sends none.
        skin: Option<&'a [u8]>,
    },
}

/// What a frame came to.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameReport {
    /// `seq` of the attempt that got the answer.
    pub seq: u32,
    /// The device's answer: the estimate or the kernel's typed error.
    pub outcome: Result<Estimate, Error>,
    /// What one clean send of the frame costs (the answered attempt).
    pub wire: FrameStats,
    /// Attempts beyond the first.
    pub retries: u32,
    /// From the first byte of the first attempt to the `Result`: what the caller waited.
    pub round_trip: Duration,
    /// Writing the answered attempt (`BeginFrame` to `EndFrame`).
    pub send: Duration,
    /// From the end of that write to the `Result`.
    pub wait: Duration,
}

/// Something read from the line.
#[derive(Debug)]
enum Incoming {
    /// An intact frame's message bytes.
    Message(Vec<u8>),
    /// A damaged frame.
    Damaged(WireError),
}

/// What an answer means to the exchange waiting for it.
enum Step<R> {
    /// Not for this exchange (a stale answer): keep waiting.
    Ignore,
    /// The answer.
    Done(R),
    /// This attempt failed.
    Retry(Fault),
    /// The exchange cannot succeed.
    Fail(LinkError),
}

/// Host end of the protocol over a [`Transport`].
pub struct Link<T: Transport> {
    transport: T,
    options: LinkOptions,
    rx: Box<FrameAccumulator<MAX_FRAME_BYTES>>,
    read_buf: Vec<u8>,
    inbox: VecDeque<Incoming>,
    traffic: Traffic,
    next_seq: u32,
    next_nonce: u32,
    info: DeviceInfo,
    setup: Option<(Intrinsics, Config)>,
    stats: LinkStats,
}

impl<T: Transport> std::fmt::Debug for Link<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Link")
            .field("port", &self.transport.name())
            .field("info", &self.info)
            .field("traffic", &self.traffic)
            .finish_non_exhaustive()
    }
}

impl<T: Transport> Link<T> {
    /// Flushes the line and shakes hands: `Hello` -> `Info`, checking the protocol version.
    pub fn connect(transport: T, options: LinkOptions) -> Result<Self, LinkError> {
        let mut link = Link {
            transport,
            options,
            rx: Box::new(FrameAccumulator::new()),
            read_buf: vec![0; 4096],
            inbox: VecDeque::new(),
            traffic: Traffic::default(),
            next_seq: 1,
            next_nonce: 1,
            info: DeviceInfo {
                protocol: 0,
                firmware: FirmwareVersion {
                    major: 0,
                    minor: 0,
                    patch: 0,
                },
                board: String::new(),
                capacities: Capacities {
                    voxel_cells: 0,
                    max_frame_bytes: 0,
                    max_points_per_chunk: 0,
                    max_chunk_data_bytes: 0,
                },
            },
            setup: None,
            stats: LinkStats::default(),
        };
        link.resync()?;
        link.hello()?;
        Ok(link)
    }

    /// `Hello` -> `Info`, checking the protocol version.
    fn hello(&mut self) -> Result<(), LinkError> {
        let hello = HostMsg::Hello {
            protocol: PROTOCOL_VERSION,
        };
        self.info = self.request("Hello", &hello, |msg| match msg {
            DeviceMsg::Info(i) if i.protocol == PROTOCOL_VERSION => Step::Done(DeviceInfo {
                protocol: i.protocol,
                firmware: i.firmware,
                board: i.board.to_string(),
                capacities: i.capacities,
            }),
            DeviceMsg::Info(i) => Step::Fail(LinkError::VersionMismatch {
                device: i.protocol,
                host: PROTOCOL_VERSION,
            }),
            DeviceMsg::VersionMismatch { device, host } => {
                Step::Fail(LinkError::VersionMismatch { device, host })
            }
            _ => Step::Ignore,
        })?;
        Ok(())
    }

    /// After the device lost its state (a reset): hands shaken again, configuration sent again.
    fn reconnect(&mut self) -> Result<(), LinkError> {
        self.stats.reconnects += 1;
        self.hello()?;
        if let Some((k, c)) = self.setup.take() {
            self.configure(k, c)?;
        }
        Ok(())
    }

    /// What the link detected and retried so far.
    pub fn stats(&self) -> &LinkStats {
        &self.stats
    }

    /// The device's `Info`.
    pub fn info(&self) -> &DeviceInfo {
        &self.info
    }

    /// Every byte written and read so far.
    pub fn traffic(&self) -> Traffic {
        self.traffic
    }

    /// The configuration last accepted by the device.
    pub fn setup(&self) -> Option<(Intrinsics, Config)> {
        self.setup
    }

    /// Sets the camera and pipeline configuration, unless the device already has exactly it.
    pub fn configure(&mut self, intrinsics: Intrinsics, config: Config) -> Result<(), LinkError> {
        if self.setup == Some((intrinsics, config)) {
            return Ok(());
        }
        self.setup = None;
        let msg = HostMsg::Configure { intrinsics, config };
        let mut busy = None;
        let attempts = self.options.retries + 1;
        let mut fault = Fault::Timeout;
        for attempt in 0..attempts {
            if attempt > 0 {
                self.resync()?;
                if let Some(seq) = busy.take() {
                    // A frame left open (by an earlier session) blocks Configure: close it.
                    self.send_msg(&HostMsg::EndFrame { seq, chunks: 0 })?;
                }
            }
            // The fence: answers before this Pong are not the Configure's.
            let nonce = self.nonce();
            self.send_msg(&HostMsg::Ping { nonce })?;
            self.send_msg(&msg)?;
            let mut fenced = false;
            let mut stale = 0;
            let step = self.await_step(self.deadline(0), &mut |m| match m {
                DeviceMsg::Pong { nonce: n } if n == nonce && !fenced => {
                    fenced = true;
                    Step::Ignore
                }
                DeviceMsg::BadCrc => Step::Retry(Fault::BadCrc),
                DeviceMsg::TooLong { .. } => Step::Retry(Fault::TooLong),
                DeviceMsg::Malformed { tag, dropped: None } => {
                    Step::Retry(Fault::Malformed { tag })
                }
                DeviceMsg::Configured
                | DeviceMsg::ConfigRejected { .. }
                | DeviceMsg::Busy { .. }
                    if !fenced =>
                {
                    stale += 1;
                    Step::Ignore
                }
                _ if !fenced => Step::Ignore,
                DeviceMsg::Configured => Step::Done(()),
                DeviceMsg::ConfigRejected { error } => Step::Fail(LinkError::ConfigRejected(error)),
                DeviceMsg::Busy { seq } => {
                    busy = Some(seq);
                    Step::Retry(Fault::Busy)
                }
                _ => Step::Ignore,
            })?;
            self.stats.stale += stale;
            match step {
                Step::Done(()) => {
                    self.setup = Some((intrinsics, config));
                    return Ok(());
                }
                Step::Fail(e) => return Err(e),
                Step::Retry(f) => {
                    self.stats.detect(f);
                    fault = f;
                }
                Step::Ignore => {}
            }
        }
        Err(self.gave_up("Configure".into(), attempts, fault))
    }

    fn nonce(&mut self) -> u32 {
        let n = self.next_nonce;
        self.next_nonce = self.next_nonce.wrapping_add(1);
        n
    }

    /// Sends a `Ping` and returns the time to its `Pong`.
    pub fn ping(&mut self) -> Result<Duration, LinkError> {
        let nonce = self.nonce();
        let t0 = Instant::now();
        self.request("Ping", &HostMsg::Ping { nonce }, |m| match m {
            DeviceMsg::Pong { nonce: n } if n == nonce => Step::Done(()),
            _ => Step::Ignore,
        })?;
        Ok(t0.elapsed())
    }

    /// Sends one frame and waits for its `Result`; `label` names it in errors. The device must
    /// have been configured ([`Link::configure`]); if it lost its configuration (a reset), the
    /// last one is sent again.
    pub fn frame(&mut self, label: &str, data: FrameData<'_>) -> Result<FrameReport, LinkError> {
        self.stats.frames += 1;
        let mut attempts_made = 0;
        let r = self.frame_attempts(label, data, &mut attempts_made);
        let extra = u64::from(attempts_made.saturating_sub(1));
        self.stats.retries += extra;
        if extra > 0 {
            self.stats.retried += 1;
        }
        match &r {
            Ok(_) => self.stats.answered += 1,
            Err(e @ (LinkError::Timeout { .. } | LinkError::Failed { .. })) => {
                self.stats.lost += 1;
                let why = match e {
                    LinkError::Failed { fault, .. } => fault.kind(),
                    _ => Fault::Timeout.kind(),
                };
                *self.stats.lost_by.entry(why.to_string()).or_default() += 1;
            }
            Err(_) => {}
        }
        r
    }

    fn frame_attempts(
        &mut self,
        label: &str,
        data: FrameData<'_>,
        attempts_made: &mut u32,
    ) -> Result<FrameReport, LinkError> {
        let start = Instant::now();
        let mut attempts = self.options.retries + 1;
        let mut reset_seen = false;
        let mut buf = [0u8; MAX_FRAME_BYTES];
        let mut seq = self.next_seq;
        let mut fault = Fault::Timeout;
        let mut attempt = 0;
        while attempt < attempts {
            *attempts_made = attempt + 1;
            if attempt > 0 {
                self.resync()?;
                if fault == Fault::NotConfigured {
                    self.reconnect()?;
                }
            }
            seq = self.next_seq;
            self.next_seq = self.next_seq.wrapping_add(1);
            let mut enc = match data {
                FrameData::Points(p) => FrameEncoder::points(seq, p),
                FrameData::DepthRows {
                    width,
                    depth,
                    mask,
                    skin: None,
                } => FrameEncoder::depth_rows(seq, width, depth, mask),
                FrameData::DepthRows {
                    width,
                    depth,
                    mask,
                    skin: Some(skin),
                } => FrameEncoder::depth_rows_with_skin(seq, width, depth, mask, skin),
            }
            .map_err(LinkError::Encode)?;
            let t0 = Instant::now();
            let mut early = Step::Ignore;
            while let Some(frame) = enc.next_frame(&mut buf) {
                let n = frame.map_err(LinkError::Encode)?;
                self.send(&buf[..n])?;
                // Anything the device said already is bad news for this frame: stop early.
                self.pump_now()?;
                early = self.drain_step(&mut |m| frame_step(seq, m));
                if !matches!(early, Step::Ignore) {
                    break;
                }
            }
            let sent = Instant::now();
            let stats = enc.stats();
            let step = match early {
                Step::Ignore => {
                    let deadline = self.deadline(stats.wire_bytes);
                    self.await_step(deadline, &mut |m| frame_step(seq, m))?
                }
                step => step,
            };
            match step {
                Step::Done(outcome) => {
                    let now = Instant::now();
                    return Ok(FrameReport {
                        seq,
                        outcome,
                        wire: stats,
                        retries: attempt,
                        round_trip: now - start,
                        send: sent - t0,
                        wait: now - sent,
                    });
                }
                Step::Retry(f) => {
                    self.stats.detect(f);
                    fault = f;
                    // Finding out that the device was reset costs no attempt, once per frame:
                    // the attempt the reset broke has been counted already.
                    if f == Fault::NotConfigured && !reset_seen {
                        reset_seen = true;
                        attempts += 1;
                    }
                }
                Step::Fail(e) => return Err(e),
                Step::Ignore => {}
            }
            attempt += 1;
        }
        Err(self.gave_up(format!("frame {label} (seq {seq})"), attempts, fault))
    }

    /// The error after the last attempt.
    fn gave_up(&self, what: String, attempts: u32, fault: Fault) -> LinkError {
        match fault {
            Fault::Timeout => LinkError::Timeout {
                port: self.transport.name().to_string(),
                hint: if what == "Hello" {
                    " (is the mouthpose firmware running on it, at this baud rate?)"
                } else {
                    ""
                },
                what,
                attempts,
                timeout_ms: self.options.timeout.as_millis() as u64,
            },
            fault => LinkError::Failed {
                what,
                attempts,
                fault,
            },
        }
    }

    /// When to give up waiting after writing `bytes`: the timeout plus their time on the wire.
    fn deadline(&self, bytes: u32) -> Instant {
        Instant::now() + self.patience(u64::from(bytes))
    }

    /// The timeout plus the time `bytes` take on the wire at the baud rate.
    fn patience(&self, bytes: u64) -> Duration {
        let bits = bytes * u64::from(UART_BITS_PER_BYTE);
        self.options.timeout
            + Duration::from_micros(bits * 1_000_000 / u64::from(self.options.baud.max(1)))
    }

    /// Sends `msg` and waits for the answer that `accept` takes, with retries.
    fn request<R>(
        &mut self,
        what: &str,
        msg: &HostMsg<'_>,
        mut accept: impl FnMut(DeviceMsg<'_>) -> Step<R>,
    ) -> Result<R, LinkError> {
        let attempts = self.options.retries + 1;
        let mut fault = Fault::Timeout;
        for attempt in 0..attempts {
            if attempt > 0 {
                self.resync()?;
            }
            self.send_msg(msg)?;
            match self.await_step(self.deadline(0), &mut accept)? {
                Step::Done(r) => return Ok(r),
                Step::Fail(e) => return Err(e),
                Step::Retry(f) => {
                    self.stats.detect(f);
                    fault = f;
                }
                Step::Ignore => {}
            }
        }
        Err(self.gave_up(what.to_string(), attempts, fault))
    }

    /// Hands what has been received to `accept`, reading more until `deadline`; returns the
    /// first step that is not [`Step::Ignore`], or `Retry(Timeout)` at the deadline.
    fn await_step<R>(
        &mut self,
        deadline: Instant,
        accept: &mut dyn FnMut(DeviceMsg<'_>) -> Step<R>,
    ) -> Result<Step<R>, LinkError> {
        loop {
            let step = self.drain_step(accept);
            if !matches!(step, Step::Ignore) {
                return Ok(step);
            }
            if !self.pump(deadline)? {
                return Ok(Step::Retry(Fault::Timeout));
            }
        }
    }

    /// Hands what has been received to `accept` until it takes something; [`Step::Ignore`]
    /// once the inbox is empty.
    fn drain_step<R>(&mut self, accept: &mut dyn FnMut(DeviceMsg<'_>) -> Step<R>) -> Step<R> {
        while let Some(item) = self.inbox.pop_front() {
            let step = match &item {
                Incoming::Message(bytes) => match decode_device(bytes) {
                    Ok(msg) => accept(msg),
                    // A newer device's message this host does not know: not an answer.
                    Err(WireError::UnknownTag(_)) => Step::Ignore,
                    Err(e) => Step::Retry(Fault::DamagedReply(e)),
                },
                Incoming::Damaged(e) => Step::Retry(Fault::DamagedReply(*e)),
            };
            if !matches!(step, Step::Ignore) {
                return step;
            }
        }
        Step::Ignore
    }

    /// Reads what arrives before `deadline` into the inbox; `false` if nothing did.
    fn pump(&mut self, deadline: Instant) -> Result<bool, LinkError> {
        loop {
            let now = Instant::now();
            if now >= deadline {
                return Ok(false);
            }
            match self.read(deadline - now)? {
                0 => continue,
                _ => return Ok(true),
            }
        }
    }

    /// Reads what has already arrived, without waiting.
    fn pump_now(&mut self) -> Result<(), LinkError> {
        self.read(Duration::ZERO).map(|_| ())
    }

    /// One read of up to `timeout`; the bytes go through the accumulator into the inbox.
    /// Returns the bytes read (0 on a timeout).
    fn read(&mut self, timeout: Duration) -> Result<usize, LinkError> {
        let n = match self.transport.read_timeout(&mut self.read_buf, timeout) {
            Ok(0) => return Err(self.disconnected()),
            Ok(n) => n,
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock
                ) =>
            {
                return Ok(0)
            }
            Err(e) if e.kind() == io::ErrorKind::Interrupted => return Ok(0),
            Err(e) => return Err(self.io_error("reading", e)),
        };
        self.traffic.bytes_received += n as u64;
        let Link {
            rx,
            read_buf,
            inbox,
            ..
        } = self;
        let mut rest = read_buf.get(..n).unwrap_or(&[]);
        loop {
            match rx.feed(rest) {
                Feed::Consumed => break,
                Feed::Frame { message, remaining } => {
                    inbox.push_back(Incoming::Message(message.to_vec()));
                    rest = remaining;
                }
                Feed::Error { error, remaining } => {
                    inbox.push_back(Incoming::Damaged(error));
                    rest = remaining;
                }
            }
        }
        Ok(n)
    }

    /// Before a retry: a `0x00` ends whatever half frame the device holds, and everything
    /// received so far (answers to the abandoned attempt) is dropped.
    fn resync(&mut self) -> Result<(), LinkError> {
        self.send(&[0])?;
        self.transport
            .discard_input()
            .map_err(|e| self.io_error("flushing", e))?;
        self.inbox.clear();
        self.rx.reset();
        Ok(())
    }

    fn send_msg(&mut self, msg: &HostMsg<'_>) -> Result<(), LinkError> {
        let mut buf = [0u8; MAX_FRAME_BYTES];
        let n = encode_host(msg, &mut buf).map_err(LinkError::Encode)?;
        self.send(&buf[..n])
    }

    fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError> {
        let patience = self.patience(bytes.len() as u64);
        match self.transport.write_all(bytes, patience) {
            Ok(()) => {}
            Err(e) if e.kind() == io::ErrorKind::TimedOut => {
                return Err(LinkError::WriteTimeout {
                    port: self.transport.name().to_string(),
                    timeout_ms: patience.as_millis() as u64,
                })
            }
            Err(e) => return Err(self.io_error("writing", e)),
        }
        self.traffic.bytes_sent += bytes.len() as u64;
        Ok(())
    }

    fn disconnected(&self) -> LinkError {
        LinkError::Disconnected {
            port: self.transport.name().to_string(),
        }
    }

    fn io_error(&self, op: &'static str, e: io::Error) -> LinkError {
        // A pty whose master closed answers EIO (raw OS error 5) or a hang-up (BrokenPipe).
        if e.kind() == io::ErrorKind::BrokenPipe || e.raw_os_error() == Some(5) {
            return self.disconnected();
        }
        LinkError::Io {
            port: self.transport.name().to_string(),
            op,
            source: e,
        }
    }
}

/// What a device message means to frame `seq` while it is sent or awaited.
fn frame_step(seq: u32, msg: DeviceMsg<'_>) -> Step<Result<Estimate, Error>> {
    match msg {
        DeviceMsg::Result { seq: s, outcome } if s == seq => Step::Done(outcome),
        DeviceMsg::OutOfSequence { seq: s, fault } if s == seq => {
            Step::Retry(Fault::OutOfSequence(fault))
        }
        DeviceMsg::Malformed {
            tag,
            dropped: Some(s),
        } if s == seq => Step::Retry(Fault::Malformed { tag }),
        // An undecodable message of this frame (its BeginFrame, say): the frame is lost.
        DeviceMsg::Malformed { tag, dropped: None } => Step::Retry(Fault::Malformed { tag }),
        DeviceMsg::NotConfigured { seq: s } if s == seq => Step::Retry(Fault::NotConfigured),
        DeviceMsg::BadCrc => Step::Retry(Fault::BadCrc),
        DeviceMsg::TooLong { .. } => Step::Retry(Fault::TooLong),
        // Answers about other (abandoned) frames, Pongs, Aborted: not for this frame.
        _ => Step::Ignore,
    }
}
