//! LEB128 varints and the zig-zag map, byte for byte the same as postcard's, for the chunk
//! payloads that `wire` packs itself (points and depth rows).
//!
//! A varint stores 7 bits per byte, least significant group first; bit 7 says "more follows".
//! A `u32` takes 1 to [`MAX_VARINT_BYTES`] bytes. Decoding is strict: a varint longer than
//! needed (a trailing `0x00` group) or one that does not fit a `u32` is rejected, so every value
//! has exactly one encoding.
//!
//! Zig-zag maps signed to unsigned so that small magnitudes stay small:
//! 0 -> 0, -1 -> 1, 1 -> 2, -2 -> 3, ...

use super::WireError;

/// Longest `u32` varint, bytes.
pub const MAX_VARINT_BYTES: usize = 5;

/// Zig-zag map of an `i32`.
#[inline]
pub const fn zigzag32(v: i32) -> u32 {
    ((v << 1) ^ (v >> 31)) as u32
}

/// Inverse of [`zigzag32`].
#[inline]
pub const fn unzigzag32(v: u32) -> i32 {
    ((v >> 1) as i32) ^ -((v & 1) as i32)
}

/// Zig-zag map of an `i16`.
#[inline]
pub const fn zigzag16(v: i16) -> u16 {
    ((v << 1) ^ (v >> 15)) as u16
}

/// Inverse of [`zigzag16`].
#[inline]
pub const fn unzigzag16(v: u16) -> i16 {
    ((v >> 1) as i16) ^ -((v & 1) as i16)
}

/// Encoded length of `v`, bytes (1..=5).
#[inline]
pub const fn varint_len(v: u32) -> usize {
    let bits = 32 - v.leading_zeros() as usize;
    if bits == 0 {
        1
    } else {
        bits.div_ceil(7)
    }
}

/// Appends bytes to a caller's slice; never writes past its end.
pub(crate) struct Writer<'a> {
    buf: &'a mut [u8],
    len: usize,
}

impl<'a> Writer<'a> {
    pub(crate) fn new(buf: &'a mut [u8]) -> Self {
        Writer { buf, len: 0 }
    }

    /// Bytes written so far.
    pub(crate) fn len(&self) -> usize {
        self.len
    }

    /// Bytes still free.
    pub(crate) fn remaining(&self) -> usize {
        self.buf.len().saturating_sub(self.len)
    }

    pub(crate) fn push(&mut self, b: u8) -> Result<(), WireError> {
        let slot = self
            .buf
            .get_mut(self.len)
            .ok_or(WireError::BufferTooSmall)?;
        *slot = b;
        self.len += 1;
        Ok(())
    }

    pub(crate) fn varint(&mut self, mut v: u32) -> Result<(), WireError> {
        loop {
            // Truncation to the low 7 bits is the point of the cast.
            let low = (v & 0x7F) as u8;
            v >>= 7;
            if v == 0 {
                return self.push(low);
            }
            self.push(low | 0x80)?;
        }
    }

    /// The bytes written.
    pub(crate) fn into_written(self) -> &'a [u8] {
        let len = self.len;
        let buf: &'a [u8] = self.buf;
        buf.get(..len).unwrap_or(&[])
    }
}

/// Reads varints from untrusted bytes; every failure is a typed error.
#[derive(Debug, Clone)]
pub(crate) struct Reader<'a> {
    rest: &'a [u8],
}

impl<'a> Reader<'a> {
    pub(crate) const fn new(bytes: &'a [u8]) -> Self {
        Reader { rest: bytes }
    }

    pub(crate) fn is_empty(&self) -> bool {
        self.rest.is_empty()
    }

    pub(crate) fn varint(&mut self) -> Result<u32, WireError> {
        let mut v = 0u32;
        for i in 0..MAX_VARINT_BYTES {
            let (&b, rest) = self.rest.split_first().ok_or(WireError::DataTruncated)?;
            self.rest = rest;
            let last = b & 0x80 == 0;
            // The fifth byte holds bits 28..=31 only.
            if i == MAX_VARINT_BYTES - 1 && b > 0x0F {
                return Err(WireError::DataBadVarint);
            }
            // A final group of zero after the first byte is an over-long encoding.
            if last && b == 0 && i > 0 {
                return Err(WireError::DataBadVarint);
            }
            v |= u32::from(b & 0x7F) << (7 * i);
            if last {
                return Ok(v);
            }
        }
        Err(WireError::DataBadVarint)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zigzag_maps_small_magnitudes_to_small_codes() {
        assert_eq!(
            [0, -1, 1, -2, 2].map(zigzag32),
            [0, 1, 2, 3, 4],
            "postcard's mapping"
        );
        for v in [0, 1, -1, 1234, -1234, i32::MAX, i32::MIN] {
            assert_eq!(unzigzag32(zigzag32(v)), v);
        }
        for v in [0i16, 1, -1, 300, -300, i16::MAX, i16::MIN] {
            assert_eq!(unzigzag16(zigzag16(v)), v);
        }
        assert_eq!(zigzag16(i16::MIN), u16::MAX);
    }

    #[test]
    fn varint_round_trip_and_lengths() {
        for (v, bytes) in [
            (0u32, &[0x00][..]),
            (1, &[0x01]),
            (127, &[0x7F]),
            (128, &[0x80, 0x01]),
            (300, &[0xAC, 0x02]),
            (u32::MAX, &[0xFF, 0xFF, 0xFF, 0xFF, 0x0F]),
        ] {
            let mut buf = [0u8; 8];
            let mut w = Writer::new(&mut buf);
            w.varint(v).unwrap();
            assert_eq!(w.into_written(), bytes);
            assert_eq!(varint_len(v), bytes.len());
            let mut r = Reader::new(bytes);
            assert_eq!(r.varint(), Ok(v));
            assert!(r.is_empty());
        }
    }

    #[test]
    fn bad_varints_are_typed_errors() {
        assert_eq!(Reader::new(&[]).varint(), Err(WireError::DataTruncated));
        assert_eq!(Reader::new(&[0x80]).varint(), Err(WireError::DataTruncated));
        assert_eq!(
            Reader::new(&[0xFF, 0xFF, 0xFF, 0xFF, 0x10]).varint(),
            Err(WireError::DataBadVarint)
        );
        assert_eq!(
            Reader::new(&[0x80, 0x00]).varint(),
            Err(WireError::DataBadVarint)
        );
        let mut small = [0u8; 1];
        let mut w = Writer::new(&mut small);
        assert_eq!(w.varint(128), Err(WireError::BufferTooSmall));
    }
}
