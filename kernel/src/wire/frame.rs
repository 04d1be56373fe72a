//! Framing: `COBS(message ‖ CRC-32 LE(message)) ‖ 0x00`, and the [`FrameAccumulator`] that
//! cuts a UART byte stream back into intact messages.

use super::cobs;
use super::crc::{crc32, Crc32};
use super::{WireError, CRC_BYTES, MAX_MESSAGE_BYTES};

/// A postcard output flavor that COBS-encodes on the fly and appends the CRC: one pass, no
/// scratch buffer. A fault is left in `fault` because postcard's own error is coarser.
pub(crate) struct WireFlavor<'a, 'f> {
    cobs: cobs::Encoder<'a>,
    crc: Crc32,
    message_len: usize,
    fault: &'f mut Option<WireError>,
}

impl<'a, 'f> WireFlavor<'a, 'f> {
    pub(crate) fn new(out: &'a mut [u8], fault: &'f mut Option<WireError>) -> Self {
        WireFlavor {
            cobs: cobs::Encoder::new(out),
            crc: Crc32::new(),
            message_len: 0,
            fault,
        }
    }

    fn fail(&mut self, e: WireError) -> postcard::Error {
        if self.fault.is_none() {
            *self.fault = Some(e);
        }
        postcard::Error::SerializeBufferFull
    }
}

impl postcard::ser_flavors::Flavor for WireFlavor<'_, '_> {
    type Output = usize;

    fn try_push(&mut self, b: u8) -> postcard::Result<()> {
        if self.fault.is_some() {
            return Err(postcard::Error::SerializeBufferFull);
        }
        self.message_len += 1;
        if self.message_len > MAX_MESSAGE_BYTES {
            return Err(self.fail(WireError::MessageTooLong));
        }
        self.crc.push(b);
        self.cobs.push(b).map_err(|e| self.fail(e))
    }

    fn finalize(mut self) -> postcard::Result<usize> {
        if self.fault.is_some() {
            return Err(postcard::Error::SerializeBufferFull);
        }
        for b in self.crc.finish().to_le_bytes() {
            if let Err(e) = self.cobs.push(b) {
                return Err(self.fail(e));
            }
        }
        let fault = self.fault;
        self.cobs.finish_with_delimiter().map_err(|e| {
            *fault = Some(e);
            postcard::Error::SerializeBufferFull
        })
    }
}

/// Unframes one frame in place (its bytes between delimiters): COBS-decodes it, checks its
/// length and CRC, and returns the message bytes.
pub fn unframe(frame: &mut [u8]) -> Result<&[u8], WireError> {
    let n = cobs::decode_in_place(frame)?;
    let decoded: &[u8] = frame.get(..n).ok_or(WireError::FrameBadCobs)?;
    if n < CRC_BYTES + 1 {
        return Err(WireError::FrameTooShort);
    }
    let (message, crc) = decoded
        .split_at_checked(n - CRC_BYTES)
        .ok_or(WireError::FrameTooShort)?;
    let crc: [u8; CRC_BYTES] = crc.try_into().map_err(|_| WireError::FrameTooShort)?;
    if u32::from_le_bytes(crc) != crc32(message) {
        return Err(WireError::FrameBadCrc);
    }
    Ok(message)
}

/// What [`FrameAccumulator::feed`] found.
#[derive(Debug, PartialEq, Eq)]
pub enum Feed<'buf, 'input> {
    /// Every input byte was taken; no frame is complete yet.
    Consumed,
    /// An intact frame: `message` is its postcard bytes (CRC checked and removed), valid until
    /// the next call to `feed`. `remaining` is the input after the frame's delimiter.
    Frame {
        /// The message bytes, for [`super::decode_host`] or [`super::decode_device`].
        message: &'buf [u8],
        /// Input not yet looked at.
        remaining: &'input [u8],
    },
    /// A frame was lost: [`WireError::FrameTooLong`] (reported at the first byte past the
    /// capacity; the rest, up to the next `0x00`, is dropped silently),
    /// [`WireError::FrameBadCobs`], [`WireError::FrameTooShort`] or [`WireError::FrameBadCrc`].
    Error {
        /// Why.
        error: WireError,
        /// Input not yet looked at.
        remaining: &'input [u8],
    },
}

/// Collects frames from a byte stream that arrives in arbitrary pieces (like postcard's
/// `CobsAccumulator`), with room for `N` bytes between delimiters: `N` bytes of RAM plus two
/// words. Use `N =` [`super::MAX_FRAME_BYTES`] for any message of this protocol.
///
/// Resynchronisation is built in: whatever happens (garbage, a frame cut short, a bad CRC, an
/// overflow), the accumulator starts afresh after the next `0x00`. Empty frames (two `0x00` in a
/// row, or a `0x00` sent to flush the line) are skipped silently.
///
/// ```
/// use mouthpose_kernel::wire::{encode_host, decode_host, Feed, FrameAccumulator, HostMsg,
///     MAX_FRAME_BYTES};
///
/// let mut wire = [0u8; MAX_FRAME_BYTES];
/// let n = encode_host(&HostMsg::Ping { nonce: 7 }, &mut wire).unwrap();
/// let mut acc = FrameAccumulator::<MAX_FRAME_BYTES>::new();
/// // The first half arrives, then the rest.
/// assert_eq!(acc.feed(&wire[..3]), Feed::Consumed);
/// match acc.feed(&wire[3..n]) {
///     Feed::Frame { message, remaining } => {
///         assert_eq!(decode_host(message), Ok(HostMsg::Ping { nonce: 7 }));
///         assert!(remaining.is_empty());
///     }
///     other => panic!("{other:?}"),
/// }
/// ```
#[derive(Debug, Clone)]
pub struct FrameAccumulator<const N: usize> {
    buf: [u8; N],
    len: usize,
    discarding: bool,
}

impl<const N: usize> FrameAccumulator<N> {
    /// An empty accumulator; `const` so that it can live in a `static`.
    pub const fn new() -> Self {
        const {
            assert!(
                N > CRC_BYTES + 1,
                "a frame needs at least one message byte and the CRC"
            )
        };
        FrameAccumulator {
            buf: [0; N],
            len: 0,
            discarding: false,
        }
    }

    /// Bytes of the frame in progress held so far.
    pub fn buffered(&self) -> usize {
        self.len
    }

    /// Forgets the frame in progress; the next byte starts a new one.
    pub fn reset(&mut self) {
        self.len = 0;
        self.discarding = false;
    }

    /// Takes bytes until a frame completes or fails, or the input runs out. Call again with
    /// `remaining` until [`Feed::Consumed`].
    pub fn feed<'s, 'i>(&'s mut self, input: &'i [u8]) -> Feed<'s, 'i> {
        let mut rest = input;
        while let Some((&b, tail)) = rest.split_first() {
            rest = tail;
            if b == 0 {
                let n = self.len;
                self.len = 0;
                if core::mem::replace(&mut self.discarding, false) || n == 0 {
                    continue;
                }
                return match self.buf.get_mut(..n).map(unframe) {
                    Some(Ok(message)) => Feed::Frame {
                        message,
                        remaining: rest,
                    },
                    Some(Err(error)) => Feed::Error {
                        error,
                        remaining: rest,
                    },
                    None => Feed::Error {
                        error: WireError::FrameTooLong,
                        remaining: rest,
                    },
                };
            }
            if self.discarding {
                continue;
            }
            match self.buf.get_mut(self.len) {
                Some(slot) => {
                    *slot = b;
                    self.len += 1;
                }
                None => {
                    self.len = 0;
                    self.discarding = true;
                    return Feed::Error {
                        error: WireError::FrameTooLong,
                        remaining: rest,
                    };
                }
            }
        }
        Feed::Consumed
    }
}

impl<const N: usize> Default for FrameAccumulator<N> {
    fn default() -> Self {
        Self::new()
    }
}
