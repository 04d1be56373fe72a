//! Consistent Overhead Byte Stuffing (Cheshire and Baker, 1999), the variant postcard and the
//! `cobs` crate use: the data is cut at every `0x00` and after every 254 non-zero bytes; each
//! block is sent as a code byte (block length + 1) followed by its non-zero bytes. A code of
//! `0xFF` means 254 bytes with no zero after them. The encoded bytes contain no `0x00`, so
//! `0x00` can delimit frames.
//!
//! Overhead: at most one byte per 254 bytes plus one ([`max_encoded_len`]).

use super::WireError;

/// The longest COBS encoding of `n` bytes, without the frame delimiter.
pub const fn max_encoded_len(n: usize) -> usize {
    n + n / 254 + 1
}

/// A streaming COBS encoder into a caller's slice; it never writes past the slice's end.
pub(crate) struct Encoder<'a> {
    out: &'a mut [u8],
    /// Where the current block's code byte goes.
    code_at: usize,
    /// Bytes used so far (including the reserved code slot).
    len: usize,
    /// The current block's code: its length so far + 1.
    code: u8,
}

impl<'a> Encoder<'a> {
    /// An encoder writing from the start of `out`. Slot 0 is the first code byte; an empty
    /// `out` makes every later call fail with [`WireError::BufferTooSmall`].
    pub(crate) fn new(out: &'a mut [u8]) -> Self {
        Encoder {
            out,
            code_at: 0,
            len: 1,
            code: 1,
        }
    }

    pub(crate) fn push(&mut self, b: u8) -> Result<(), WireError> {
        if b == 0 {
            return self.close_block();
        }
        let slot = self
            .out
            .get_mut(self.len)
            .ok_or(WireError::BufferTooSmall)?;
        *slot = b;
        self.len += 1;
        self.code += 1;
        if self.code == 0xFF {
            self.close_block()?;
        }
        Ok(())
    }

    /// Writes the current block's code and reserves the next block's code slot.
    fn close_block(&mut self) -> Result<(), WireError> {
        self.write_code()?;
        if self.len >= self.out.len() {
            return Err(WireError::BufferTooSmall);
        }
        self.code_at = self.len;
        self.len += 1;
        self.code = 1;
        Ok(())
    }

    fn write_code(&mut self) -> Result<(), WireError> {
        let slot = self
            .out
            .get_mut(self.code_at)
            .ok_or(WireError::BufferTooSmall)?;
        *slot = self.code;
        Ok(())
    }

    /// Closes the last block and appends the `0x00` delimiter; returns the frame length.
    pub(crate) fn finish_with_delimiter(mut self) -> Result<usize, WireError> {
        self.write_code()?;
        let slot = self
            .out
            .get_mut(self.len)
            .ok_or(WireError::BufferTooSmall)?;
        *slot = 0;
        Ok(self.len + 1)
    }
}

/// Decodes a COBS frame (without its delimiter) in place; returns the decoded length.
///
/// Any structural fault (a `0x00` inside, a block running past the end) is
/// [`WireError::FrameBadCobs`]. Never reads or writes outside `buf`.
pub(crate) fn decode_in_place(buf: &mut [u8]) -> Result<usize, WireError> {
    let len = buf.len();
    let (mut read, mut write) = (0usize, 0usize);
    while read < len {
        let code = *buf.get(read).ok_or(WireError::FrameBadCobs)?;
        if code == 0 {
            return Err(WireError::FrameBadCobs);
        }
        read += 1;
        let n = usize::from(code) - 1;
        if n > len - read {
            return Err(WireError::FrameBadCobs);
        }
        // `write < read` throughout, so the copy never overtakes unread bytes.
        for k in 0..n {
            let b = *buf.get(read + k).ok_or(WireError::FrameBadCobs)?;
            if b == 0 {
                return Err(WireError::FrameBadCobs);
            }
            *buf.get_mut(write).ok_or(WireError::FrameBadCobs)? = b;
            write += 1;
        }
        read += n;
        if code != 0xFF && read < len {
            *buf.get_mut(write).ok_or(WireError::FrameBadCobs)? = 0;
            write += 1;
        }
    }
    Ok(write)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn encode(data: &[u8], out: &mut [u8]) -> Result<usize, WireError> {
        let mut e = Encoder::new(out);
        for &b in data {
            e.push(b)?;
        }
        e.finish_with_delimiter()
    }

    #[test]
    fn known_vectors() {
        // Wikipedia's examples, with the delimiter this module appends.
        let cases: [(&[u8], &[u8]); 5] = [
            (&[0x00], &[0x01, 0x01, 0x00]),
            (&[0x00, 0x00], &[0x01, 0x01, 0x01, 0x00]),
            (
                &[0x11, 0x22, 0x00, 0x33],
                &[0x03, 0x11, 0x22, 0x02, 0x33, 0x00],
            ),
            (
                &[0x11, 0x22, 0x33, 0x44],
                &[0x05, 0x11, 0x22, 0x33, 0x44, 0x00],
            ),
            (
                &[0x11, 0x00, 0x00, 0x00],
                &[0x02, 0x11, 0x01, 0x01, 0x01, 0x00],
            ),
        ];
        for (data, wire) in cases {
            let mut out = [0u8; 16];
            let n = encode(data, &mut out).unwrap();
            assert_eq!(&out[..n], wire);
            let mut frame = [0u8; 16];
            frame[..n - 1].copy_from_slice(&wire[..n - 1]);
            let m = decode_in_place(&mut frame[..n - 1]).unwrap();
            assert_eq!(&frame[..m], data);
        }
    }

    #[test]
    fn long_blocks_round_trip_within_the_bound() {
        for n in [253usize, 254, 255, 508, 509, 1000] {
            let data: [u8; 1000] = core::array::from_fn(|i| (i % 251 + 1) as u8);
            let data = &data[..n];
            let mut out = [0u8; 1100];
            let len = encode(data, &mut out).unwrap();
            assert!(len - 1 <= max_encoded_len(n), "n = {n}");
            assert!(!out[..len - 1].contains(&0));
            let m = decode_in_place(&mut out[..len - 1]).unwrap();
            assert_eq!(&out[..m], data);
        }
    }

    #[test]
    fn bad_structure_is_rejected() {
        assert_eq!(
            decode_in_place(&mut [0x05, 0x11]),
            Err(WireError::FrameBadCobs)
        );
        assert_eq!(
            decode_in_place(&mut [0x02, 0x00]),
            Err(WireError::FrameBadCobs)
        );
        assert_eq!(decode_in_place(&mut [0x00]), Err(WireError::FrameBadCobs));
        assert_eq!(decode_in_place(&mut []), Ok(0));
    }

    #[test]
    fn small_output_is_an_error_not_a_panic() {
        let mut out = [0u8; 3];
        assert_eq!(encode(&[1, 2, 3], &mut out), Err(WireError::BufferTooSmall));
        assert_eq!(encode(&[], &mut []), Err(WireError::BufferTooSmall));
    }
}
