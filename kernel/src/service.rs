//! The device side of the serial protocol: a state machine that takes bytes in and gives
//! encoded reply frames out. It knows no UART, no pty and no clock; the firmware and the host's
//! `device-sim` both wrap this same code, so they answer byte for byte alike.
//!
//! Points and depth runs go straight from each chunk into the [`Estimator`]: a frame is never
//! stored, only the voxel accumulators are.
//!
//! # Rules (`docs/PROTOCOL.md` has the long form)
//! - `Hello` -> `Info` (or `VersionMismatch`), `Ping` -> `Pong`, at any time.
//! - `Configure` -> `Configured` or `ConfigRejected`; while a frame is open, `Busy` (nothing
//!   changes). A frame can only begin after an accepted `Configure` (`NotConfigured`).
//! - `BeginFrame n` opens frame `n`; if frame `m` was open, it is dropped with `Aborted { m, by: n }`.
//! - Chunks of frame `n` must come with `chunk` = 0, 1, 2, ... and of the announced kind;
//!   `EndFrame n` must count them and the points must add up to `BeginFrame`'s count. Then the
//!   reply is `Result n`. Any break of these rules drops the frame with one `OutOfSequence`
//!   (or `Malformed` for chunk data that does not decode); the dropped frame's remaining
//!   messages are ignored silently, so every frame gets exactly one final reply.
//! - A damaged frame (bad COBS, too short, bad CRC) is answered with `BadCrc`, an overlong one
//!   with `TooLong`, and the receiver starts again after the next `0x00`. Only the first such
//!   fault between two intact frames is answered, so line noise cannot make the device flood
//!   the link. An open frame stays open: the lost chunk shows up in the chunk count.
//! - Intact frames with an unknown tag get `UnknownMessage`, undecodable ones `Malformed`.
//!
//! # Memory
//! Besides the estimator's voxel storage: the receive buffer ([`MAX_FRAME_BYTES`] = 1 KiB), the
//! transmit buffer ([`MAX_DEVICE_FRAME_BYTES`] = 256 bytes) and about 100 bytes of state. On
//! the stack, handling a frame takes the decoded message, one reply and a 64-byte piece of depth
//! counts.
//!
//! ```
//! use mouthpose_kernel::service::{Identity, Service};
//! use mouthpose_kernel::voxel::Voxel;
//! use mouthpose_kernel::wire::{self, FirmwareVersion, HostMsg};
//!
//! const ID: Identity = Identity {
//!     board: "doc-board",
//!     firmware: FirmwareVersion { major: 0, minor: 1, patch: 0 },
//! };
//! let mut service = Service::<[Voxel; 256]>::new(ID);
//! let mut frame = [0u8; wire::MAX_FRAME_BYTES];
//! let n = wire::encode_host(&HostMsg::Ping { nonce: 42 }, &mut frame).unwrap();
//! let mut replies = 0;
//! service.on_bytes(&frame[..n], &mut |reply: &[u8]| {
//!     // write `reply` to the UART; here, check it is the Pong
//!     assert_eq!(reply, &[0x07, 0x01, 0x2A, 0x68, 0xEA, 0x79, 0x83, 0x00]);
//!     replies += 1;
//! });
//! assert_eq!(replies, 1);
//! ```
#![deny(
    clippy::indexing_slicing,
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic
)]
#![cfg_attr(
    test,
    allow(clippy::indexing_slicing, clippy::unwrap_used, clippy::panic)
)]

use crate::camera::Intrinsics;
use crate::pipeline::{validate_config, Config, Estimator};
use crate::voxel::Voxel;
use crate::wire::{
    decode_host, encode_device, message_tag, point_from_wire, Capacities, DepthRowData, DeviceMsg,
    Feed, FirmwareVersion, FrameAccumulator, FrameKind, HostMsg, Info, PointData, SequenceFault,
    WireError, MAX_BOARD_NAME_BYTES, MAX_CHUNK_DATA_BYTES, MAX_DEVICE_FRAME_BYTES, MAX_FRAME_BYTES,
    MAX_POINTS_PER_CHUNK, PROTOCOL_VERSION,
};

// The capacities are sent as u16.
const _: () = {
    assert!(MAX_FRAME_BYTES <= u16::MAX as usize);
    assert!(MAX_POINTS_PER_CHUNK <= u16::MAX as usize);
    assert!(MAX_CHUNK_DATA_BYTES <= u16::MAX as usize);
};

/// Who the device is, for [`DeviceMsg::Info`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Identity {
    /// Board name; only the first [`MAX_BOARD_NAME_BYTES`] bytes are sent.
    pub board: &'static str,
    /// Firmware version.
    pub firmware: FirmwareVersion,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Setup {
    intrinsics: Intrinsics,
    config: Config,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct OpenFrame {
    seq: u32,
    kind: FrameKind,
    expected_points: u32,
    points: u32,
    chunks: u32,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum FrameState {
    Idle,
    Open(OpenFrame),
    /// Frame `seq` got its final reply early; its remaining messages are ignored.
    Dropped(u32),
}

/// Everything but the receive buffer, so that a received message (borrowed from that buffer)
/// can be handled while the rest changes.
#[derive(Debug, Clone)]
struct Core<S> {
    estimator: Estimator<S>,
    identity: Identity,
    setup: Option<Setup>,
    frame: FrameState,
}

/// The device protocol state machine over voxel storage `S` (as [`Estimator`]).
#[derive(Debug, Clone)]
pub struct Service<S> {
    core: Core<S>,
    rx: FrameAccumulator<MAX_FRAME_BYTES>,
    tx: [u8; MAX_DEVICE_FRAME_BYTES],
    link_fault_reported: bool,
}

impl<const N: usize> Service<[Voxel; N]> {
    /// A service with an inline grid of `N` voxel cells (`N * 20` bytes plus about 1.4 KiB);
    /// `const` so that it can live in a `static`.
    pub const fn new(identity: Identity) -> Self {
        Service {
            core: Core {
                estimator: Estimator::new(),
                identity,
                setup: None,
                frame: FrameState::Idle,
            },
            rx: FrameAccumulator::new(),
            tx: [0; MAX_DEVICE_FRAME_BYTES],
            link_fault_reported: false,
        }
    }
}

impl<S: AsRef<[Voxel]> + AsMut<[Voxel]>> Service<S> {
    /// A service over caller-provided voxel storage.
    pub fn from_storage(storage: S, identity: Identity) -> Self {
        Service {
            core: Core {
                estimator: Estimator::from_storage(storage),
                identity,
                setup: None,
                frame: FrameState::Idle,
            },
            rx: FrameAccumulator::new(),
            tx: [0; MAX_DEVICE_FRAME_BYTES],
            link_fault_reported: false,
        }
    }

    /// Takes bytes as they arrive, in pieces of any size, and calls `out` with each reply
    /// frame (complete, delimiter included) as soon as it is due. Never blocks, never panics.
    pub fn on_bytes(&mut self, input: &[u8], out: &mut impl FnMut(&[u8])) {
        let mut rest = input;
        loop {
            let (reply, remaining) = match self.rx.feed(rest) {
                Feed::Consumed => return,
                Feed::Frame { message, remaining } => {
                    self.link_fault_reported = false;
                    (self.core.on_message(message), remaining)
                }
                Feed::Error { error, remaining } => {
                    let reply = if self.link_fault_reported {
                        None
                    } else {
                        self.link_fault_reported = true;
                        Some(link_fault_reply(error))
                    };
                    (reply, remaining)
                }
            };
            if let Some(reply) = reply {
                if let Ok(n) = encode_device(&reply, &mut self.tx) {
                    if let Some(frame) = self.tx.get(..n) {
                        out(frame);
                    }
                }
            }
            rest = remaining;
        }
    }

    /// Handles one decoded message (no framing involved) and returns the reply, if any.
    pub fn handle(&mut self, msg: &HostMsg<'_>) -> Option<DeviceMsg<'static>> {
        self.core.handle(msg)
    }

    /// Forgets a partly received frame (for example after a UART framing error).
    pub fn reset_link(&mut self) {
        self.rx.reset();
        self.link_fault_reported = false;
    }

    /// The open frame's sequence number.
    pub fn open_frame(&self) -> Option<u32> {
        match self.core.frame {
            FrameState::Open(f) => Some(f.seq),
            _ => None,
        }
    }

    /// Whether a configuration has been accepted.
    pub fn is_configured(&self) -> bool {
        self.core.setup.is_some()
    }

    /// The estimator (for inspection).
    pub fn estimator(&self) -> &Estimator<S> {
        &self.core.estimator
    }

    /// The estimator, to run frames of one's own on it between the host's (a firmware's
    /// self-test at boot, which then needs no estimator of its own on the stack). Every frame
    /// starts with [`Estimator::begin`], so nothing carries over into the host's next frame.
    pub fn estimator_mut(&mut self) -> &mut Estimator<S> {
        &mut self.core.estimator
    }
}

fn link_fault_reply(error: WireError) -> DeviceMsg<'static> {
    match error {
        WireError::FrameTooLong => DeviceMsg::TooLong {
            max_frame_bytes: MAX_FRAME_BYTES as u16,
        },
        _ => DeviceMsg::BadCrc,
    }
}

/// `s` cut to at most `max` bytes at a character boundary.
fn truncate_str(s: &str, max: usize) -> &str {
    let mut end = s.len().min(max);
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    s.get(..end).unwrap_or("")
}

fn saturate_u16(v: u32) -> u16 {
    u16::try_from(v).unwrap_or(u16::MAX)
}

fn push_points<S: AsRef<[Voxel]> + AsMut<[Voxel]>>(
    estimator: &mut Estimator<S>,
    data: PointData<'_>,
) -> Result<u32, WireError> {
    let mut n = 0u32;
    for q in data.iter() {
        estimator.push_point(point_from_wire(q?));
        n += 1;
    }
    Ok(n)
}

/// Decodes row records and pushes their runs: the mouth's pixels, or with `skin` the skin
/// ring's. One function for both, so the record decoder is linked once.
fn push_runs<S: AsRef<[Voxel]> + AsMut<[Voxel]>>(
    estimator: &mut Estimator<S>,
    intrinsics: &Intrinsics,
    data: DepthRowData<'_>,
    skin: bool,
) -> Result<u32, WireError> {
    data.for_each_run(intrinsics.width, intrinsics.height, |run| {
        let pushed = if skin {
            estimator.push_skin_run(intrinsics, run.row, run.u_start, run.depth)
        } else {
            estimator.push_depth_run(intrinsics, run.row, run.u_start, run.depth)
        };
        pushed.map_err(|_| WireError::DataOutOfRange)
    })
}

enum Payload<'a> {
    Points(PointData<'a>),
    Rows(DepthRowData<'a>),
    Skin(DepthRowData<'a>),
}

impl<S: AsRef<[Voxel]> + AsMut<[Voxel]>> Core<S> {
    fn on_message(&mut self, message: &[u8]) -> Option<DeviceMsg<'static>> {
        match decode_host(message) {
            Ok(msg) => self.handle(&msg),
            Err(WireError::UnknownTag(tag)) => Some(DeviceMsg::UnknownMessage { tag }),
            Err(_) => Some(DeviceMsg::Malformed {
                tag: message_tag(message).unwrap_or(u32::MAX),
                dropped: None,
            }),
        }
    }

    fn handle(&mut self, msg: &HostMsg<'_>) -> Option<DeviceMsg<'static>> {
        match *msg {
            HostMsg::Hello { protocol } => Some(if protocol == PROTOCOL_VERSION {
                DeviceMsg::Info(self.info())
            } else {
                DeviceMsg::VersionMismatch {
                    device: PROTOCOL_VERSION,
                    host: protocol,
                }
            }),
            HostMsg::Ping { nonce } => Some(DeviceMsg::Pong { nonce }),
            HostMsg::Configure { intrinsics, config } => Some(self.configure(intrinsics, config)),
            HostMsg::BeginFrame { seq, kind, points } => self.begin(seq, kind, points),
            HostMsg::PointChunk { seq, chunk, points } => {
                self.chunk(seq, chunk, 4, Payload::Points(points))
            }
            HostMsg::DepthRowsChunk { seq, chunk, rows } => {
                self.chunk(seq, chunk, 5, Payload::Rows(rows))
            }
            HostMsg::EndFrame { seq, chunks } => self.end(seq, chunks),
            HostMsg::SkinRowsChunk { seq, chunk, rows } => {
                self.chunk(seq, chunk, 7, Payload::Skin(rows))
            }
        }
    }

    fn info(&self) -> Info<'static> {
        Info {
            protocol: PROTOCOL_VERSION,
            firmware: self.identity.firmware,
            board: truncate_str(self.identity.board, MAX_BOARD_NAME_BYTES),
            capacities: Capacities {
                voxel_cells: u32::try_from(self.estimator.grid().capacity()).unwrap_or(u32::MAX),
                max_frame_bytes: MAX_FRAME_BYTES as u16,
                max_points_per_chunk: MAX_POINTS_PER_CHUNK as u16,
                max_chunk_data_bytes: MAX_CHUNK_DATA_BYTES as u16,
            },
        }
    }

    fn configure(&mut self, intrinsics: Intrinsics, config: Config) -> DeviceMsg<'static> {
        if let FrameState::Open(f) = self.frame {
            return DeviceMsg::Busy { seq: f.seq };
        }
        match intrinsics
            .validate()
            .and_then(|()| validate_config(&config))
        {
            Ok(()) => {
                self.setup = Some(Setup { intrinsics, config });
                DeviceMsg::Configured
            }
            Err(error) => DeviceMsg::ConfigRejected { error },
        }
    }

    fn begin(&mut self, seq: u32, kind: FrameKind, points: u32) -> Option<DeviceMsg<'static>> {
        let aborted = match self.frame {
            FrameState::Open(f) => Some(f.seq),
            _ => None,
        };
        let Some(setup) = self.setup else {
            self.frame = FrameState::Dropped(seq);
            return Some(DeviceMsg::NotConfigured { seq });
        };
        if let Err(e) = self.estimator.begin(&setup.config) {
            // Cannot happen after a validated Configure; the frame's final reply then says why
            // (a host that began a new frame no longer waits for the aborted one).
            self.frame = FrameState::Dropped(seq);
            return Some(DeviceMsg::Result {
                seq,
                outcome: Err(e),
            });
        }
        self.frame = FrameState::Open(OpenFrame {
            seq,
            kind,
            expected_points: points,
            points: 0,
            chunks: 0,
        });
        aborted.map(|old| DeviceMsg::Aborted { seq: old, by: seq })
    }

    fn chunk(
        &mut self,
        seq: u32,
        chunk: u16,
        tag: u32,
        payload: Payload<'_>,
    ) -> Option<DeviceMsg<'static>> {
        let kind = match payload {
            Payload::Points(_) => FrameKind::Points,
            Payload::Rows(_) | Payload::Skin(_) => FrameKind::DepthRows,
        };
        let f = match &mut self.frame {
            FrameState::Open(f) => f,
            FrameState::Dropped(d) if *d == seq => return None,
            _ => {
                self.frame = FrameState::Dropped(seq);
                return Some(DeviceMsg::OutOfSequence {
                    seq,
                    fault: SequenceFault::NoFrameOpen,
                });
            }
        };
        let open = f.seq;
        let fault = if f.seq != seq {
            Some(SequenceFault::WrongFrame { got: seq })
        } else if f.kind != kind {
            Some(SequenceFault::WrongKind)
        } else if u32::from(chunk) != f.chunks {
            Some(SequenceFault::ChunkSkipped {
                expected: saturate_u16(f.chunks),
                got: chunk,
            })
        } else {
            None
        };
        if let Some(fault) = fault {
            self.frame = FrameState::Dropped(open);
            return Some(DeviceMsg::OutOfSequence { seq: open, fault });
        }
        let pushed = match (payload, &self.setup) {
            (Payload::Points(p), _) => push_points(&mut self.estimator, p),
            (Payload::Rows(r), Some(setup)) => {
                push_runs(&mut self.estimator, &setup.intrinsics, r, false)
            }
            // Ring pixels are not the frame's points: counted as none.
            (Payload::Skin(r), Some(setup)) => {
                push_runs(&mut self.estimator, &setup.intrinsics, r, true).map(|_| 0)
            }
            (Payload::Rows(_) | Payload::Skin(_), None) => Err(WireError::DataOutOfRange),
        };
        match pushed {
            Ok(n) => {
                f.points = f.points.saturating_add(n);
                f.chunks = f.chunks.saturating_add(1);
                None
            }
            Err(_) => {
                self.frame = FrameState::Dropped(open);
                Some(DeviceMsg::Malformed {
                    tag,
                    dropped: Some(open),
                })
            }
        }
    }

    fn end(&mut self, seq: u32, chunks: u16) -> Option<DeviceMsg<'static>> {
        let f = match self.frame {
            FrameState::Open(f) => f,
            FrameState::Dropped(d) if d == seq => {
                self.frame = FrameState::Idle;
                return None;
            }
            _ => {
                self.frame = FrameState::Idle;
                return Some(DeviceMsg::OutOfSequence {
                    seq,
                    fault: SequenceFault::NoFrameOpen,
                });
            }
        };
        if f.seq != seq {
            self.frame = FrameState::Dropped(f.seq);
            return Some(DeviceMsg::OutOfSequence {
                seq: f.seq,
                fault: SequenceFault::WrongFrame { got: seq },
            });
        }
        self.frame = FrameState::Idle;
        let fault = if u32::from(chunks) != f.chunks {
            Some(SequenceFault::ChunkCount {
                expected: chunks,
                got: saturate_u16(f.chunks),
            })
        } else if f.points != f.expected_points {
            Some(SequenceFault::PointCount {
                expected: f.expected_points,
                got: f.points,
            })
        } else {
            None
        };
        Some(match fault {
            Some(fault) => DeviceMsg::OutOfSequence { seq, fault },
            None => DeviceMsg::Result {
                seq,
                outcome: self.estimator.finish(),
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use std::vec::Vec;

    use super::*;
    use crate::camera;
    use crate::error::ConfigError;
    use crate::state::StatePolicy;
    use crate::voxel::Anchor;
    use crate::wire::tests::{d405, hex, mouth_scene, Lcg};
    use crate::wire::{
        decode_device, encode_host, unframe, FrameEncoder, MAX_FRAME_BYTES, PROTOCOL_VERSION,
    };
    use crate::{Estimate, Mode};

    const ID: Identity = Identity {
        board: "test-board",
        firmware: FirmwareVersion {
            major: 1,
            minor: 2,
            patch: 3,
        },
    };
    const CELLS: usize = 4096;

    fn config() -> Config {
        Config {
            voxel_mm: 1.0,
            anchor: Anchor::World,
            mode: Mode::Robust,
            state: StatePolicy::Auto,
        }
    }

    /// A service and every reply frame it sent.
    struct Rig {
        svc: Service<Vec<Voxel>>,
        out: Vec<Vec<u8>>,
    }

    impl Rig {
        fn new() -> Self {
            Rig {
                svc: Service::from_storage(std::vec![Voxel::EMPTY; CELLS], ID),
                out: Vec::new(),
            }
        }
        fn feed(&mut self, bytes: &[u8]) {
            let out = &mut self.out;
            self.svc
                .on_bytes(bytes, &mut |r: &[u8]| out.push(r.to_vec()));
        }
        fn send(&mut self, msg: &HostMsg<'_>) {
            let mut f = [0u8; MAX_FRAME_BYTES];
            let n = encode_host(msg, &mut f).unwrap();
            self.feed(&f[..n]);
        }
        fn configure(&mut self) {
            self.send(&HostMsg::Configure {
                intrinsics: d405(),
                config: config(),
            });
            assert_eq!(self.take(), [Reply::Configured]);
        }
        /// The replies so far, decoded and made owned; clears them.
        fn take(&mut self) -> Vec<Reply> {
            let got = self.out.iter().map(|f| Reply::of(f)).collect();
            self.out.clear();
            got
        }
    }

    /// An owned copy of a reply (the Info board name aside).
    #[derive(Debug, Clone, PartialEq)]
    enum Reply {
        Info,
        Pong(u32),
        Configured,
        ConfigRejected(ConfigError),
        Result(u32, Result<Estimate, Error>),
        Aborted(u32, u32),
        OutOfSequence(u32, SequenceFault),
        Busy(u32),
        NotConfigured(u32),
        VersionMismatch(u16, u16),
        BadCrc,
        TooLong(u16),
        UnknownMessage(u32),
        Malformed(u32, Option<u32>),
    }
    use crate::error::Error;

    impl Reply {
        fn of(frame: &[u8]) -> Reply {
            assert!(frame.len() <= MAX_DEVICE_FRAME_BYTES);
            let mut buf = frame.to_vec();
            assert_eq!(buf.pop(), Some(0));
            let message = unframe(&mut buf).unwrap();
            match decode_device(message).unwrap() {
                DeviceMsg::Info(_) => Reply::Info,
                DeviceMsg::Pong { nonce } => Reply::Pong(nonce),
                DeviceMsg::Configured => Reply::Configured,
                DeviceMsg::ConfigRejected { error } => Reply::ConfigRejected(error),
                DeviceMsg::Result { seq, outcome } => Reply::Result(seq, outcome),
                DeviceMsg::Aborted { seq, by } => Reply::Aborted(seq, by),
                DeviceMsg::OutOfSequence { seq, fault } => Reply::OutOfSequence(seq, fault),
                DeviceMsg::Busy { seq } => Reply::Busy(seq),
                DeviceMsg::NotConfigured { seq } => Reply::NotConfigured(seq),
                DeviceMsg::VersionMismatch { device, host } => Reply::VersionMismatch(device, host),
                DeviceMsg::BadCrc => Reply::BadCrc,
                DeviceMsg::TooLong { max_frame_bytes } => Reply::TooLong(max_frame_bytes),
                DeviceMsg::UnknownMessage { tag } => Reply::UnknownMessage(tag),
                DeviceMsg::Malformed { tag, dropped } => Reply::Malformed(tag, dropped),
            }
        }
    }

    fn frames_of(enc: &mut FrameEncoder<'_>) -> Vec<Vec<u8>> {
        let mut out = [0u8; MAX_FRAME_BYTES];
        let mut frames = Vec::new();
        while let Some(r) = enc.next_frame(&mut out) {
            frames.push(out[..r.unwrap()].to_vec());
        }
        frames
    }

    fn direct_depth(depth: &[u16], mask: &[u8]) -> Result<Estimate, Error> {
        let k = d405();
        let mut est = Estimator::from_storage(std::vec![Voxel::EMPTY; CELLS]);
        est.begin(&config()).unwrap();
        for v in 0..k.height {
            let r =
                usize::from(v) * usize::from(k.width)..usize::from(v + 1) * usize::from(k.width);
            est.push_depth_row(&k, v, &depth[r.clone()], &mask[r])
                .unwrap();
        }
        est.finish()
    }

    fn scene_points(depth: &[u16], mask: &[u8]) -> Vec<[f32; 3]> {
        let k = d405();
        let mut pts = Vec::new();
        for v in 0..k.height {
            let r =
                usize::from(v) * usize::from(k.width)..usize::from(v + 1) * usize::from(k.width);
            camera::deproject_row(&k, v, &depth[r.clone()], &mask[r], |p| pts.push(p)).unwrap();
        }
        pts
    }

    #[test]
    fn depth_row_session_gives_the_estimators_result() {
        let (depth, mask) = mouth_scene(0x5EED_0405);
        let mut rig = Rig::new();
        rig.send(&HostMsg::Hello {
            protocol: PROTOCOL_VERSION,
        });
        assert_eq!(rig.take(), [Reply::Info]);
        rig.configure();
        let mut enc = FrameEncoder::depth_rows(1, 848, &depth, &mask).unwrap();
        for f in frames_of(&mut enc) {
            rig.feed(&f);
        }
        let want = direct_depth(&depth, &mask);
        std::println!("depth-row session: {want:?}");
        assert_eq!(rig.take(), [Reply::Result(1, want)]);
        assert_eq!(rig.svc.open_frame(), None);
    }

    #[test]
    fn point_session_gives_the_estimators_result() {
        let (depth, mask) = mouth_scene(7);
        let cloud = scene_points(&depth, &mask);
        let mut est = Estimator::from_storage(std::vec![Voxel::EMPTY; CELLS]);
        est.begin(&config()).unwrap();
        for p in &cloud {
            est.push_point(point_from_wire(crate::wire::point_to_wire(*p).unwrap()));
        }
        let want = est.finish();
        let mut rig = Rig::new();
        rig.configure();
        let mut enc = FrameEncoder::points(2, &cloud).unwrap();
        for f in frames_of(&mut enc) {
            rig.feed(&f);
        }
        let s = enc.stats();
        std::println!(
            "point session: {} points, {} chunks, {} wire bytes ({:.3} per point)",
            s.points,
            s.chunks,
            s.wire_bytes,
            s.wire_bytes_per_point().unwrap()
        );
        assert_eq!(rig.take(), [Reply::Result(2, want)]);
    }

    #[test]
    fn byte_by_byte_and_random_pieces_equal_bulk() {
        let (depth, mask) = mouth_scene(3);
        let mut stream = Vec::new();
        for msg in [
            HostMsg::Hello { protocol: 1 },
            HostMsg::Configure {
                intrinsics: d405(),
                config: config(),
            },
        ] {
            let mut f = [0u8; MAX_FRAME_BYTES];
            let n = encode_host(&msg, &mut f).unwrap();
            stream.extend_from_slice(&f[..n]);
        }
        let mut enc = FrameEncoder::depth_rows(5, 848, &depth, &mask).unwrap();
        for f in frames_of(&mut enc) {
            stream.extend_from_slice(&f);
        }
        stream.extend_from_slice(&[0x33, 0x44, 0x00]); // garbage: BadCrc
        let mut enc = FrameEncoder::depth_rows(6, 848, &depth, &mask).unwrap();
        for f in frames_of(&mut enc) {
            stream.extend_from_slice(&f);
        }
        let mut bulk = Rig::new();
        bulk.feed(&stream);
        let want = bulk.out.clone();
        assert_eq!(want.len(), 5, "Info, Configured, Result, BadCrc, Result");
        let mut single = Rig::new();
        for b in &stream {
            single.feed(core::slice::from_ref(b));
        }
        assert_eq!(single.out, want);
        let mut rng = Lcg(99);
        let mut pieces = Rig::new();
        let mut rest = &stream[..];
        while !rest.is_empty() {
            let n = (rng.next() as usize % 700).min(rest.len());
            pieces.feed(&rest[..n]);
            rest = &rest[n..];
        }
        assert_eq!(pieces.out, want);
    }

    #[test]
    fn corrupted_chunk_drops_the_frame_and_the_next_frame_works() {
        let (depth, mask) = mouth_scene(5);
        let mut rig = Rig::new();
        rig.configure();
        let mut enc = FrameEncoder::depth_rows(10, 848, &depth, &mask).unwrap();
        let frames = frames_of(&mut enc);
        assert!(frames.len() >= 5);
        for (i, f) in frames.iter().enumerate() {
            let mut f = f.clone();
            if i == 2 {
                f[10] ^= 0x40; // the second chunk
            }
            rig.feed(&f);
        }
        assert_eq!(
            rig.take(),
            [
                Reply::BadCrc,
                Reply::OutOfSequence(
                    10,
                    SequenceFault::ChunkSkipped {
                        expected: 1,
                        got: 2
                    }
                )
            ]
        );
        // The rest of frame 10 (chunks 3.., EndFrame) was ignored; frame 11 is whole.
        let mut enc = FrameEncoder::depth_rows(11, 848, &depth, &mask).unwrap();
        for f in frames_of(&mut enc) {
            rig.feed(&f);
        }
        assert_eq!(rig.take(), [Reply::Result(11, direct_depth(&depth, &mask))]);
    }

    #[test]
    fn a_lost_last_chunk_is_caught_by_the_chunk_count() {
        let (depth, mask) = mouth_scene(5);
        let mut rig = Rig::new();
        rig.configure();
        let mut enc = FrameEncoder::depth_rows(3, 848, &depth, &mask).unwrap();
        let frames = frames_of(&mut enc);
        let last_chunk = frames.len() - 2;
        for (i, f) in frames.iter().enumerate() {
            if i != last_chunk {
                rig.feed(f);
            }
        }
        let n = last_chunk as u16;
        assert_eq!(
            rig.take(),
            [Reply::OutOfSequence(
                3,
                SequenceFault::ChunkCount {
                    expected: n,
                    got: n - 1
                }
            )]
        );
    }

    #[test]
    fn sequence_rules() {
        let mut rig = Rig::new();
        let mut buf = [0u8; 64];
        let (pts, _) = PointData::pack(&[[0, 0, 30000], [10, 0, 30000]], &mut buf);
        let chunk = |seq, chunk| HostMsg::PointChunk {
            seq,
            chunk,
            points: pts,
        };
        let begin = |seq, points| HostMsg::BeginFrame {
            seq,
            kind: FrameKind::Points,
            points,
        };
        // Before any Configure: the frame is refused and its messages ignored.
        rig.send(&begin(1, 2));
        rig.send(&chunk(1, 0));
        rig.send(&HostMsg::EndFrame { seq: 1, chunks: 1 });
        assert_eq!(rig.take(), [Reply::NotConfigured(1)]);
        rig.configure();
        // A chunk and an EndFrame with no frame open.
        rig.send(&chunk(2, 0));
        rig.send(&chunk(2, 1));
        assert_eq!(
            rig.take(),
            [Reply::OutOfSequence(2, SequenceFault::NoFrameOpen)]
        );
        rig.send(&HostMsg::EndFrame { seq: 99, chunks: 0 });
        assert_eq!(
            rig.take(),
            [Reply::OutOfSequence(99, SequenceFault::NoFrameOpen)]
        );
        // Skipped chunk.
        rig.send(&begin(3, 4));
        rig.send(&chunk(3, 1));
        assert_eq!(
            rig.take(),
            [Reply::OutOfSequence(
                3,
                SequenceFault::ChunkSkipped {
                    expected: 0,
                    got: 1
                }
            )]
        );
        // Chunk of another frame.
        rig.send(&begin(4, 2));
        rig.send(&chunk(5, 0));
        assert_eq!(
            rig.take(),
            [Reply::OutOfSequence(
                4,
                SequenceFault::WrongFrame { got: 5 }
            )]
        );
        // Wrong kind.
        rig.send(&HostMsg::BeginFrame {
            seq: 6,
            kind: FrameKind::DepthRows,
            points: 2,
        });
        rig.send(&chunk(6, 0));
        assert_eq!(
            rig.take(),
            [Reply::OutOfSequence(6, SequenceFault::WrongKind)]
        );
        // Point count mismatch.
        rig.send(&begin(7, 3));
        rig.send(&chunk(7, 0));
        rig.send(&HostMsg::EndFrame { seq: 7, chunks: 1 });
        assert_eq!(
            rig.take(),
            [Reply::OutOfSequence(
                7,
                SequenceFault::PointCount {
                    expected: 3,
                    got: 2
                }
            )]
        );
        // EndFrame of another frame.
        rig.send(&begin(8, 2));
        rig.send(&HostMsg::EndFrame { seq: 9, chunks: 0 });
        assert_eq!(
            rig.take(),
            [Reply::OutOfSequence(
                8,
                SequenceFault::WrongFrame { got: 9 }
            )]
        );
        // A new BeginFrame aborts the open one; Configure mid-frame is Busy; Ping is answered.
        rig.send(&begin(10, 2));
        rig.send(&chunk(10, 0));
        rig.send(&begin(11, 2));
        rig.send(&HostMsg::Configure {
            intrinsics: d405(),
            config: config(),
        });
        rig.send(&HostMsg::Ping { nonce: 5 });
        rig.send(&chunk(11, 0));
        rig.send(&HostMsg::EndFrame { seq: 11, chunks: 1 });
        let got = rig.take();
        assert_eq!(
            got[..3],
            [Reply::Aborted(10, 11), Reply::Busy(11), Reply::Pong(5)]
        );
        assert!(matches!(got[3], Reply::Result(11, Err(_))), "{got:?}");
        assert_eq!(got.len(), 4);
        // Empty frame: a result (a typed error), not a hang.
        rig.send(&begin(12, 0));
        rig.send(&HostMsg::EndFrame { seq: 12, chunks: 0 });
        assert!(matches!(
            rig.take()[..],
            [Reply::Result(12, Err(Error::TooFewPoints { .. }))]
        ));
    }

    #[test]
    fn configure_is_validated_and_hello_checks_the_version() {
        let mut rig = Rig::new();
        let mut k = d405();
        k.fx_px = 0.0;
        rig.send(&HostMsg::Configure {
            intrinsics: k,
            config: config(),
        });
        let mut c = config();
        c.voxel_mm = -1.0;
        rig.send(&HostMsg::Configure {
            intrinsics: d405(),
            config: c,
        });
        c.voxel_mm = 1.0;
        c.anchor = Anchor::Open3d {
            min_bound_mm: [f32::NAN, 0.0, 0.0],
        };
        rig.send(&HostMsg::Configure {
            intrinsics: d405(),
            config: c,
        });
        rig.send(&HostMsg::Hello {
            protocol: PROTOCOL_VERSION + 1,
        });
        assert_eq!(
            rig.take(),
            [
                Reply::ConfigRejected(ConfigError::FocalLength),
                Reply::ConfigRejected(ConfigError::VoxelSize),
                Reply::ConfigRejected(ConfigError::AnchorBound),
                Reply::VersionMismatch(PROTOCOL_VERSION, PROTOCOL_VERSION + 1),
            ]
        );
        assert!(!rig.svc.is_configured());
    }

    #[test]
    fn info_reports_capacities_and_cuts_long_board_names() {
        let mut svc = Service::<[Voxel; 16]>::new(Identity {
            board: "a-board-name-much-longer-than-32-bytes-é",
            ..ID
        });
        let Some(DeviceMsg::Info(info)) = svc.handle(&HostMsg::Hello {
            protocol: PROTOCOL_VERSION,
        }) else {
            panic!("no Info")
        };
        assert_eq!(info.board.len(), MAX_BOARD_NAME_BYTES);
        assert_eq!(info.capacities.voxel_cells, 16);
        assert_eq!(info.capacities.max_frame_bytes, 1024);
        assert_eq!(info.firmware, ID.firmware);
        assert_eq!(truncate_str("abcé", 4), "abc");
    }

    #[test]
    fn garbage_oversize_unknown_and_malformed_frames_get_typed_replies() {
        let mut rig = Rig::new();
        // Garbage ending in a delimiter, twice: one BadCrc only (no reply storm).
        rig.feed(&[0x12, 0x34, 0x56, 0x00, 0x77, 0x00, 0x01, 0x02, 0x00]);
        rig.send(&HostMsg::Ping { nonce: 1 });
        assert_eq!(rig.take(), [Reply::BadCrc, Reply::Pong(1)]);
        // Oversize.
        rig.feed(&[0xAB; 3000]);
        rig.feed(&[0x00]);
        rig.send(&HostMsg::Ping { nonce: 2 });
        assert_eq!(rig.take(), [Reply::TooLong(1024), Reply::Pong(2)]);
        // A truncated frame is followed directly by the next one.
        let mut f = [0u8; MAX_FRAME_BYTES];
        let n = encode_host(&HostMsg::Ping { nonce: 3 }, &mut f).unwrap();
        rig.feed(&f[..n - 3]);
        rig.feed(&f[..n]);
        rig.send(&HostMsg::Ping { nonce: 4 });
        assert_eq!(rig.take(), [Reply::BadCrc, Reply::Pong(4)]);
        // Intact frames with an unknown tag or undecodable fields.
        let framed = |m: &[u8]| {
            let mut raw = m.to_vec();
            raw.extend_from_slice(&crate::wire::crc::crc32(m).to_le_bytes());
            let mut enc = [0u8; 64];
            let mut e = crate::wire::cobs::Encoder::new(&mut enc);
            for b in raw {
                e.push(b).unwrap();
            }
            let n = e.finish_with_delimiter().unwrap();
            enc[..n].to_vec()
        };
        rig.feed(&framed(&[0x30]));
        rig.feed(&framed(&[0x02, 0x01]));
        assert_eq!(
            rig.take(),
            [Reply::UnknownMessage(0x30), Reply::Malformed(2, None)]
        );
        // Chunk data that does not decode drops the open frame.
        rig.configure();
        rig.send(&HostMsg::BeginFrame {
            seq: 1,
            kind: FrameKind::DepthRows,
            points: 1,
        });
        rig.send(&HostMsg::DepthRowsChunk {
            seq: 1,
            chunk: 0,
            rows: DepthRowData::from_bytes(&[0x90, 0x07, 1, 0, 1, 3]), // row 912 of 480
        });
        rig.send(&HostMsg::EndFrame { seq: 1, chunks: 1 });
        assert_eq!(rig.take(), [Reply::Malformed(5, Some(1))]);
        assert_eq!(rig.svc.open_frame(), None);
    }

    /// Random damage to a real session: no panic (debug build: no overflow either), no reply
    /// larger than the transmit buffer, and a clean Ping after a flush is always answered.
    #[test]
    fn random_damage_never_panics_and_always_recovers() {
        let (depth, mask) = mouth_scene(21);
        let mut clean = Vec::new();
        let mut f = [0u8; MAX_FRAME_BYTES];
        let n = encode_host(
            &HostMsg::Configure {
                intrinsics: d405(),
                config: config(),
            },
            &mut f,
        )
        .unwrap();
        clean.extend_from_slice(&f[..n]);
        let mut enc = FrameEncoder::depth_rows(1, 848, &depth, &mask).unwrap();
        for fr in frames_of(&mut enc) {
            clean.extend_from_slice(&fr);
        }
        let seed = 0xDA7A;
        std::println!("seed {seed:#x}");
        let mut rng = Lcg(seed);
        for round in 0..40 {
            let mut s = clean.clone();
            for _ in 0..(rng.next() % 12) {
                let at = rng.next() as usize % s.len();
                match rng.next() % 4 {
                    0 => s[at] ^= 1 << (rng.next() % 8),
                    1 => s[at] = 0,
                    2 => {
                        s.remove(at);
                    }
                    _ => s.insert(at, rng.next() as u8),
                }
            }
            let mut rig = Rig::new();
            let mut rest = &s[..];
            while !rest.is_empty() {
                let k = (1 + rng.next() as usize % 300).min(rest.len());
                rig.feed(&rest[..k]);
                rest = &rest[k..];
            }
            for r in &rig.out {
                assert!(
                    r.len() <= MAX_DEVICE_FRAME_BYTES,
                    "round {round}: {}",
                    hex(r)
                );
            }
            rig.out.clear();
            rig.feed(&[0x00]);
            rig.send(&HostMsg::Ping { nonce: round });
            assert_eq!(
                rig.take().last(),
                Some(&Reply::Pong(round)),
                "round {round}"
            );
        }
    }
}
