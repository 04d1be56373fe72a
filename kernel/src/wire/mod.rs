//! The serial protocol between the host and the device: COBS-framed postcard messages with a
//! CRC-32, one frame per message. `docs/PROTOCOL.md` is the full description, with every
//! message's exact bytes; the golden tests at the bottom of this module hold it to them.
//!
//! # Frame
//! ```text
//! frame   := COBS(message ‖ crc32_le(message)) 0x00
//! message := postcard(HostMsg) | postcard(DeviceMsg)
//! ```
//! - The CRC is CRC-32/ISO-HDLC (zlib's) over the postcard bytes, sent little-endian.
//! - COBS removes every `0x00`, so `0x00` ends a frame and nothing else; a receiver that loses
//!   its place starts again after the next `0x00` ([`FrameAccumulator`]).
//! - A frame is at most [`MAX_FRAME_BYTES`] on the wire, delimiter included, so a message is at
//!   most [`MAX_MESSAGE_BYTES`].
//!
//! # API
//! - [`encode_host`] / [`encode_device`]: a message to the bytes to write to the UART.
//! - [`FrameAccumulator`]: bytes as they arrive to intact messages, or typed losses.
//! - [`decode_host`] / [`decode_device`]: a message's bytes (from the accumulator) to the message.
//! - [`FrameEncoder`] (host side): a whole depth frame or point cloud to its sequence of wire
//!   frames, with [`FrameStats`] for the link budget.
//!
//! Nothing here allocates, panics on outside bytes or indexes unchecked: every buffer is a
//! named constant or the caller's slice.
//!
//! # Example
//! ```
//! use mouthpose_kernel::wire::{self, DeviceMsg, Feed, FrameAccumulator, HostMsg};
//!
//! let mut tx = [0u8; wire::MAX_FRAME_BYTES];
//! let n = wire::encode_host(&HostMsg::Hello { protocol: wire::PROTOCOL_VERSION }, &mut tx).unwrap();
//! assert_eq!(&tx[..n], &[0x01, 0x06, 0x02, 0xD3, 0x73, 0xD7, 0xAF, 0x00]);
//!
//! let mut rx = FrameAccumulator::<{ wire::MAX_FRAME_BYTES }>::new();
//! if let Feed::Frame { message, .. } = rx.feed(&tx[..n]) {
//!     assert_eq!(wire::decode_host(message), Ok(HostMsg::Hello { protocol: 2 }));
//! }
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

use core::fmt;

use serde::{Deserialize, Serialize};

use crate::camera::Intrinsics;
use crate::error::{ConfigError, Error};
use crate::estimate::Estimate;
use crate::pipeline::Config;

pub mod cobs;
pub mod crc;
mod encoder;
mod frame;
pub mod points;
pub mod rows;
pub mod varint;

pub use encoder::{bytes_per_masked_pixel, FrameEncoder, FrameStats, UART_BITS_PER_BYTE};
pub use frame::{unframe, Feed, FrameAccumulator};
pub use points::{point_from_wire, point_to_wire, PointData, MAX_POINTS_PER_CHUNK, POINT_UNIT_MM};
pub use rows::{masked_pixels, DepthRowData, DepthRowsPacker, DepthRun};

/// Version of this protocol; [`HostMsg::Hello`] and [`Info::protocol`] carry it. Any change to a
/// message's bytes increments it, and so does a new message the host relies on (2: the skin
/// ring, [`HostMsg::SkinRowsChunk`]).
pub const PROTOCOL_VERSION: u16 = 2;

/// Longest frame on the wire, bytes: COBS-encoded message and CRC plus the `0x00` delimiter.
/// The receive buffer of each side ([`FrameAccumulator`]) is this big: 1 KiB of RAM.
pub const MAX_FRAME_BYTES: usize = 1024;

/// Bytes of the CRC-32 after each message.
pub const CRC_BYTES: usize = 4;

/// Longest message (postcard bytes before the CRC): what still fits [`MAX_FRAME_BYTES`] after
/// CRC, COBS overhead and delimiter. Encoding a longer one is [`WireError::MessageTooLong`].
pub const MAX_MESSAGE_BYTES: usize = 1012;

/// Longest payload of a `PointChunk` or `DepthRowsChunk`, bytes (the chunk header takes at
/// most 11 more: tag 1, `seq` 5, `chunk` 3, length 2).
pub const MAX_CHUNK_DATA_BYTES: usize = 960;

/// Longest frame the device sends, bytes (a `Result` with every field at its longest is 194):
/// the service's transmit buffer.
pub const MAX_DEVICE_FRAME_BYTES: usize = 256;

/// Longest board name in [`Info`], bytes of UTF-8; the service cuts longer names.
pub const MAX_BOARD_NAME_BYTES: usize = 32;

const _: () = {
    assert!(
        cobs::max_encoded_len(MAX_MESSAGE_BYTES + CRC_BYTES) < MAX_FRAME_BYTES,
        "the largest message must fit a frame with its delimiter"
    );
    assert!(MAX_CHUNK_DATA_BYTES + 11 <= MAX_MESSAGE_BYTES);
    assert!(points::MAX_POINTS_PER_CHUNK * points::MAX_POINT_BYTES <= MAX_CHUNK_DATA_BYTES);
};

/// Everything that can go wrong on the wire, on either side.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum WireError {
    /// The output buffer is too small for the encoded frame or payload.
    BufferTooSmall,
    /// The message is longer than [`MAX_MESSAGE_BYTES`].
    MessageTooLong,
    /// More bytes than the accumulator holds arrived before a `0x00`; the frame was dropped.
    FrameTooLong,
    /// The frame is not valid COBS (it was cut short or corrupted).
    FrameBadCobs,
    /// The frame is too short to hold a message and its CRC.
    FrameTooShort,
    /// The CRC does not match the message: the frame was corrupted.
    FrameBadCrc,
    /// An intact frame whose message tag this side does not know (a newer peer?).
    UnknownTag(u32),
    /// An intact frame with a known tag whose fields do not decode, or with bytes left over.
    Malformed,
    /// Chunk data ended inside a varint.
    DataTruncated,
    /// A varint in chunk data is over-long or does not fit 32 bits.
    DataBadVarint,
    /// Chunk data decodes to something impossible: a pixel outside the image, an empty run, a
    /// non-canonical depth code.
    DataOutOfRange,
    /// A `PointChunk` holds more than [`MAX_POINTS_PER_CHUNK`] points.
    DataTooManyPoints,
    /// Depth and mask slices do not form the same whole number of rows.
    ImageShape,
    /// A point is not finite or lies beyond the ±21 km that 0.01 mm in an `i32` can hold.
    PointNotRepresentable,
    /// A frame would need more than 65,535 chunks.
    TooManyChunks,
}

impl fmt::Display for WireError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            WireError::BufferTooSmall => f.write_str("output buffer too small"),
            WireError::MessageTooLong => {
                write!(f, "message longer than {MAX_MESSAGE_BYTES} bytes")
            }
            WireError::FrameTooLong => write!(f, "frame longer than the receive buffer"),
            WireError::FrameBadCobs => f.write_str("frame is not valid COBS"),
            WireError::FrameTooShort => f.write_str("frame too short for a message and its CRC"),
            WireError::FrameBadCrc => f.write_str("frame CRC mismatch"),
            WireError::UnknownTag(t) => write!(f, "unknown message tag {t}"),
            WireError::Malformed => f.write_str("malformed message"),
            WireError::DataTruncated => f.write_str("chunk data truncated inside a varint"),
            WireError::DataBadVarint => f.write_str("chunk data holds an invalid varint"),
            WireError::DataOutOfRange => f.write_str("chunk data out of range for the image"),
            WireError::DataTooManyPoints => {
                write!(f, "more than {MAX_POINTS_PER_CHUNK} points in a chunk")
            }
            WireError::ImageShape => f.write_str("depth and mask do not form whole rows"),
            WireError::PointNotRepresentable => {
                f.write_str("point not finite or out of the wire's range")
            }
            WireError::TooManyChunks => f.write_str("frame needs more than 65535 chunks"),
        }
    }
}

impl core::error::Error for WireError {}

/// What a frame carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum FrameKind {
    /// `PointChunk`s of camera-frame points.
    Points,
    /// `DepthRowsChunk`s of masked depth rows (needs the configured intrinsics).
    DepthRows,
}

/// Messages from the host to the device. The variant order is the wire tag: append only.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum HostMsg<'a> {
    /// Tag 0. Who are you? Answered by [`DeviceMsg::Info`], or [`DeviceMsg::VersionMismatch`]
    /// when `protocol` is not the device's [`PROTOCOL_VERSION`].
    Hello {
        /// The host's protocol version.
        protocol: u16,
    },
    /// Tag 1. Answered by [`DeviceMsg::Pong`] with the same nonce, even mid-frame.
    Ping {
        /// Echoed back.
        nonce: u32,
    },
    /// Tag 2. Sets the camera and the pipeline for the frames that follow. Answered by
    /// [`DeviceMsg::Configured`] or [`DeviceMsg::ConfigRejected`]; refused with
    /// [`DeviceMsg::Busy`] while a frame is open.
    Configure {
        /// Depth stream intrinsics (used by depth-row frames).
        intrinsics: Intrinsics,
        /// Voxel size (mm), anchor, mode and state policy.
        config: Config,
    },
    /// Tag 3. Opens frame `seq`. An open frame is aborted ([`DeviceMsg::Aborted`]).
    BeginFrame {
        /// Frame sequence number, chosen by the host (normally +1 per frame).
        seq: u32,
        /// Which chunks follow.
        kind: FrameKind,
        /// Points, or masked pixels (zero depth included), the chunks will carry.
        points: u32,
    },
    /// Tag 4. Points of frame `seq`.
    PointChunk {
        /// The open frame.
        seq: u32,
        /// 0 for the first chunk of the frame, +1 for each next.
        chunk: u16,
        /// Up to [`MAX_POINTS_PER_CHUNK`] delta-coded points, 0.01 mm.
        #[serde(borrow)]
        points: PointData<'a>,
    },
    /// Tag 5. Masked depth rows of frame `seq`.
    DepthRowsChunk {
        /// The open frame.
        seq: u32,
        /// 0 for the first chunk of the frame, +1 for each next.
        chunk: u16,
        /// Row records (run-length mask, delta-coded depth counts).
        #[serde(borrow)]
        rows: DepthRowData<'a>,
    },
    /// Tag 6. Closes frame `seq`; answered by [`DeviceMsg::Result`].
    EndFrame {
        /// The open frame.
        seq: u32,
        /// Chunks sent for it.
        chunks: u16,
    },
    /// Tag 7. Skin-ring pixels of depth-row frame `seq` ([`crate::skin`]): the same row
    /// records as [`HostMsg::DepthRowsChunk`], of the pixels just outside the mouth mask. Sent
    /// after the frame's `DepthRowsChunk`s, numbered on with them; not counted in the frame's
    /// `points`.
    SkinRowsChunk {
        /// The open frame.
        seq: u32,
        /// The frame's next chunk number (after its `DepthRowsChunk`s).
        chunk: u16,
        /// Row records of ring pixels.
        #[serde(borrow)]
        rows: DepthRowData<'a>,
    },
}

/// Number of [`HostMsg`] tags.
pub const HOST_MSG_TAGS: u32 = 8;

/// Firmware version, semantic.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct FirmwareVersion {
    /// Major.
    pub major: u16,
    /// Minor.
    pub minor: u16,
    /// Patch.
    pub patch: u16,
}

/// What the device can take.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Capacities {
    /// Voxel grid cells (distinct voxels per frame).
    pub voxel_cells: u32,
    /// Longest frame it receives, bytes ([`MAX_FRAME_BYTES`]).
    pub max_frame_bytes: u16,
    /// Most points per `PointChunk` ([`MAX_POINTS_PER_CHUNK`]).
    pub max_points_per_chunk: u16,
    /// Longest chunk payload, bytes ([`MAX_CHUNK_DATA_BYTES`]).
    pub max_chunk_data_bytes: u16,
}

/// The device's answer to [`HostMsg::Hello`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Info<'a> {
    /// [`PROTOCOL_VERSION`] of the device.
    pub protocol: u16,
    /// Firmware version.
    pub firmware: FirmwareVersion,
    /// Board name, at most [`MAX_BOARD_NAME_BYTES`].
    pub board: &'a str,
    /// Limits.
    pub capacities: Capacities,
}

/// Why a frame was dropped for its sequence.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum SequenceFault {
    /// A chunk or `EndFrame` came with no frame open.
    NoFrameOpen,
    /// A chunk or `EndFrame` of frame `got` came while another frame was open.
    WrongFrame {
        /// The `seq` the message carried.
        got: u32,
    },
    /// Chunk `got` came where chunk `expected` was due: one was lost or repeated.
    ChunkSkipped {
        /// The chunk index due.
        expected: u16,
        /// The chunk index received.
        got: u16,
    },
    /// A chunk of the other kind than the frame's `BeginFrame` announced.
    WrongKind,
    /// `EndFrame` counted `expected` chunks, `got` arrived.
    ChunkCount {
        /// Chunks the host says it sent.
        expected: u16,
        /// Chunks received.
        got: u16,
    },
    /// `BeginFrame` announced `expected` points or masked pixels, `got` arrived.
    PointCount {
        /// Announced.
        expected: u32,
        /// Received.
        got: u32,
    },
}

/// Messages from the device to the host. The variant order is the wire tag: append only.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum DeviceMsg<'a> {
    /// Tag 0. Answer to `Hello`.
    Info(#[serde(borrow)] Info<'a>),
    /// Tag 1. Answer to `Ping`.
    Pong {
        /// The ping's nonce.
        nonce: u32,
    },
    /// Tag 2. The configuration was accepted; it applies from the next `BeginFrame`.
    Configured,
    /// Tag 3. The configuration was refused; the previous one (if any) still applies.
    ConfigRejected {
        /// Why.
        error: ConfigError,
    },
    /// Tag 4. The outcome of frame `seq`: the estimate, or the typed error the CLI would print.
    Result {
        /// The frame.
        seq: u32,
        /// `Ok(estimate)` or `Err(error)`.
        outcome: core::result::Result<Estimate, Error>,
    },
    /// Tag 5. Frame `seq` was open when `BeginFrame` of frame `by` arrived; it is dropped.
    Aborted {
        /// The dropped frame.
        seq: u32,
        /// The frame that replaced it.
        by: u32,
    },
    /// Tag 6. Frame `seq` was dropped: its messages came out of order or incomplete.
    OutOfSequence {
        /// The dropped frame (the message's own `seq` when none was open).
        seq: u32,
        /// What was wrong.
        fault: SequenceFault,
    },
    /// Tag 7. `Configure` was refused because frame `seq` is open; nothing changed.
    Busy {
        /// The open frame.
        seq: u32,
    },
    /// Tag 8. `BeginFrame` of frame `seq` before any accepted `Configure`; not opened.
    NotConfigured {
        /// The refused frame.
        seq: u32,
    },
    /// Tag 9. Answer to a `Hello` of another protocol version.
    VersionMismatch {
        /// The device's [`PROTOCOL_VERSION`].
        device: u16,
        /// The version the host sent.
        host: u16,
    },
    /// Tag 10. A frame arrived damaged (bad CRC, bad COBS, too short) and was dropped.
    BadCrc,
    /// Tag 11. A frame was longer than the device's receive buffer and was dropped.
    TooLong {
        /// The device's [`MAX_FRAME_BYTES`].
        max_frame_bytes: u16,
    },
    /// Tag 12. An intact frame with a message tag the device does not know.
    UnknownMessage {
        /// The tag.
        tag: u32,
    },
    /// Tag 13. An intact frame whose message (or chunk data) does not decode.
    Malformed {
        /// The message's tag.
        tag: u32,
        /// `Some(seq)`: the message was a chunk of open frame `seq`, which is dropped.
        dropped: Option<u32>,
    },
}

/// Number of [`DeviceMsg`] tags.
pub const DEVICE_MSG_TAGS: u32 = 14;

fn encode<T: Serialize>(msg: &T, out: &mut [u8]) -> Result<usize, WireError> {
    let mut fault = None;
    match postcard::serialize_with_flavor(msg, frame::WireFlavor::new(out, &mut fault)) {
        Ok(n) => Ok(n),
        Err(_) => Err(fault.unwrap_or(WireError::BufferTooSmall)),
    }
}

/// The tag (first varint) of a message's bytes.
pub fn message_tag(message: &[u8]) -> Option<u32> {
    varint::Reader::new(message).varint().ok()
}

fn decode<'a, T: Deserialize<'a>>(message: &'a [u8], tags: u32) -> Result<T, WireError> {
    // What the encoder refuses the decoder refuses too: every decoded message re-encodes.
    if message.len() > MAX_MESSAGE_BYTES {
        return Err(WireError::MessageTooLong);
    }
    let tag = message_tag(message).ok_or(WireError::Malformed)?;
    if tag >= tags {
        return Err(WireError::UnknownTag(tag));
    }
    match postcard::take_from_bytes(message) {
        Ok((msg, [])) => Ok(msg),
        _ => Err(WireError::Malformed),
    }
}

/// Encodes `msg` as a complete frame (COBS, CRC, `0x00`) into `out`; returns its length.
/// `out` of [`MAX_FRAME_BYTES`] always suffices for a message that is not too long.
pub fn encode_host(msg: &HostMsg<'_>, out: &mut [u8]) -> Result<usize, WireError> {
    encode(msg, out)
}

/// Encodes `msg` as a complete frame into `out`; [`MAX_DEVICE_FRAME_BYTES`] always suffices.
pub fn encode_device(msg: &DeviceMsg<'_>, out: &mut [u8]) -> Result<usize, WireError> {
    encode(msg, out)
}

/// Decodes a host message from its bytes (a [`Feed::Frame`]'s `message`); chunk payloads are
/// borrowed from `message` and checked when iterated.
///
/// # Errors
/// [`WireError::MessageTooLong`] for more than [`MAX_MESSAGE_BYTES`] (no frame the
/// [`FrameAccumulator`] delivers is: a message the encoder would refuse is refused here too),
/// [`WireError::UnknownTag`] for a tag past the host messages', [`WireError::Malformed`]
/// otherwise.
pub fn decode_host(message: &[u8]) -> Result<HostMsg<'_>, WireError> {
    decode(message, HOST_MSG_TAGS)
}

/// Decodes a device message from its bytes (a [`Feed::Frame`]'s `message`).
///
/// # Errors
/// As [`decode_host`], for the device messages' tags.
pub fn decode_device(message: &[u8]) -> Result<DeviceMsg<'_>, WireError> {
    decode(message, DEVICE_MSG_TAGS)
}

#[cfg(test)]
pub(crate) mod tests;
