//! What can go wrong on the link, as typed errors with messages a person can act on.

use std::fmt;
use std::io;

use mouthpose_kernel::error::ConfigError;
use mouthpose_kernel::wire::{SequenceFault, WireError};

/// Why one attempt at an exchange (a handshake message or a whole frame) failed and was
/// retried.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// No answer within the read timeout.
    Timeout,
    /// The device got a damaged frame from us (`BadCrc`).
    BadCrc,
    /// The device got a frame longer than its receive buffer (`TooLong`).
    TooLong,
    /// The device dropped the frame: its messages came out of order or incomplete.
    OutOfSequence(SequenceFault),
    /// The device could not decode one of our messages (`Malformed`).
    Malformed {
        /// Tag of the message it could not decode.
        tag: u32,
    },
    /// A reply arrived damaged (bad COBS or CRC, overlong, or undecodable).
    DamagedReply(WireError),
    /// The device had lost its configuration (`NotConfigured`: it was reset?).
    NotConfigured,
    /// The device had a frame open and refused to be reconfigured (`Busy`).
    Busy,
}

impl Fault {
    /// A short, stable, snake_case name (for counts).
    pub fn kind(&self) -> &'static str {
        match self {
            Fault::Timeout => "timeout",
            Fault::BadCrc => "bad_crc",
            Fault::TooLong => "too_long",
            Fault::OutOfSequence(_) => "out_of_sequence",
            Fault::Malformed { .. } => "malformed",
            Fault::DamagedReply(_) => "damaged_reply",
            Fault::NotConfigured => "not_configured",
            Fault::Busy => "busy",
        }
    }
}

impl fmt::Display for Fault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Fault::Timeout => f.write_str("no reply within the timeout"),
            Fault::BadCrc => f.write_str("the device received a damaged frame (BadCrc)"),
            Fault::TooLong => f.write_str("the device received an overlong frame (TooLong)"),
            Fault::OutOfSequence(s) => write!(f, "the device dropped the frame ({s:?})"),
            Fault::Malformed { tag } => {
                write!(
                    f,
                    "the device could not decode message tag {tag} (Malformed)"
                )
            }
            Fault::DamagedReply(e) => write!(f, "a reply arrived damaged ({e})"),
            Fault::NotConfigured => f.write_str("the device had lost its configuration"),
            Fault::Busy => f.write_str("the device had a frame open (Busy)"),
        }
    }
}

/// A link failure. [`LinkError::kind`] is the stable name used as `error.kind` in JSON.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LinkError {
    /// The port does not exist.
    #[error("no such port {port}; run `mouthpose ports`")]
    NoSuchPort {
        /// The path given.
        port: String,
    },
    /// Another program holds the port.
    #[error("{port} is busy: another program has it open (a serial monitor, another mouthpose?)")]
    PortBusy {
        /// The path given.
        port: String,
    },
    /// Not allowed to open the port.
    #[error("permission denied opening {port}: add yourself to the port's group (often `dialout`) or check its permissions")]
    PermissionDenied {
        /// The path given.
        port: String,
    },
    /// The port exists but cannot be used as a serial port.
    #[error("cannot use {port} as a serial port: {detail}")]
    Unusable {
        /// The path given.
        port: String,
        /// What the system said.
        detail: String,
    },
    /// Reading from or writing to the port failed.
    #[error("{op} {port} failed: {source}")]
    Io {
        /// The port.
        port: String,
        /// `reading` or `writing`.
        op: &'static str,
        /// The system's error.
        source: io::Error,
    },
    /// The other end went away (a pty whose device-sim exited, a USB adapter unplugged).
    #[error("{port} closed: the device went away (unplugged, or device-sim stopped)")]
    Disconnected {
        /// The port.
        port: String,
    },
    /// Every attempt at an exchange timed out.
    #[error("timeout: no reply from {port} to {what} after {attempts} attempt(s) of {timeout_ms} ms each{hint}")]
    Timeout {
        /// The port.
        port: String,
        /// The exchange (`Hello`, `Configure`, `frame 3 (scene_0001)`).
        what: String,
        /// Attempts made (1 + retries).
        attempts: u32,
        /// Read timeout per attempt, ms.
        timeout_ms: u64,
        /// What to check, when there is something to say (starts with a space).
        hint: &'static str,
    },
    /// The port would not take bytes (flow control, a stalled USB device).
    #[error(
        "timeout: {port} took no bytes for {timeout_ms} ms (a stalled device, or flow control?)"
    )]
    WriteTimeout {
        /// The port.
        port: String,
        /// How long the write waited, ms.
        timeout_ms: u64,
    },
    /// Every attempt at an exchange failed, the last one for `fault`.
    #[error("{what} failed after {attempts} attempt(s): {fault}")]
    Failed {
        /// The exchange.
        what: String,
        /// Attempts made.
        attempts: u32,
        /// Why the last attempt failed.
        fault: Fault,
    },
    /// The device speaks another protocol version.
    #[error("protocol version mismatch: the device speaks version {device}, this host version {host}; update the firmware or mouthpose")]
    VersionMismatch {
        /// The device's version.
        device: u16,
        /// Ours.
        host: u16,
    },
    /// The device refused the configuration.
    #[error("the device rejected the configuration: {0}")]
    ConfigRejected(ConfigError),
    /// The frame cannot be encoded (too many chunks, unrepresentable points, bad image shape).
    #[error("cannot encode the frame: {0}")]
    Encode(WireError),
}

impl LinkError {
    /// A short, stable, snake_case name (used as `error.kind` in JSON).
    pub fn kind(&self) -> &'static str {
        match self {
            LinkError::NoSuchPort { .. } => "no_such_port",
            LinkError::PortBusy { .. } => "port_busy",
            LinkError::PermissionDenied { .. } => "permission_denied",
            LinkError::Unusable { .. } => "port_unusable",
            LinkError::Io { .. } => "link_io",
            LinkError::Disconnected { .. } => "disconnected",
            LinkError::Timeout { .. } | LinkError::WriteTimeout { .. } => "timeout",
            LinkError::Failed { .. } => "link_failed",
            LinkError::VersionMismatch { .. } => "version_mismatch",
            LinkError::ConfigRejected(_) => "config_rejected",
            LinkError::Encode(_) => "encode",
        }
    }

    /// Whether the link cannot be used any more (the error is not about one input).
    pub fn is_fatal(&self) -> bool {
        !matches!(
            self,
            LinkError::ConfigRejected(_)
                | LinkError::Encode(_)
                | LinkError::Timeout { .. }
                | LinkError::WriteTimeout { .. }
                | LinkError::Failed { .. }
        )
    }
}
