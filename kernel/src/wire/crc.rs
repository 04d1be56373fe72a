//! CRC-32/ISO-HDLC, the CRC-32 of zlib, PNG and Ethernet: reflected polynomial `0xEDB88320`,
//! initial value and final XOR `0xFFFFFFFF`; the check value of `b"123456789"` is `0xCBF43926`.
//!
//! Table driven, one table lookup per byte. The table is built at compile time and costs
//! [`TABLE_BYTES`] = 1 KiB of flash and no RAM.

/// Flash cost of the lookup table, bytes.
pub const TABLE_BYTES: usize = core::mem::size_of::<[u32; 256]>();

const POLY: u32 = 0xEDB8_8320;

// Compile-time loop over 0..256 into a 256-entry array.
#[allow(clippy::indexing_slicing)]
const TABLE: [u32; 256] = {
    let mut table = [0u32; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u32;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 { (c >> 1) ^ POLY } else { c >> 1 };
            k += 1;
        }
        table[i] = c;
        i += 1;
    }
    table
};

/// A running CRC-32 over bytes fed in any number of pieces.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Crc32 {
    state: u32,
}

impl Crc32 {
    /// A CRC over no bytes yet.
    pub const fn new() -> Self {
        Crc32 { state: 0xFFFF_FFFF }
    }

    /// Adds one byte.
    #[inline]
    pub fn push(&mut self, b: u8) {
        let index = (self.state ^ u32::from(b)) as u8;
        // An u8 index into a 256-entry table is always in bounds.
        #[allow(clippy::indexing_slicing)]
        let entry = TABLE[usize::from(index)];
        self.state = (self.state >> 8) ^ entry;
    }

    /// Adds bytes.
    pub fn update(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.push(b);
        }
    }

    /// The CRC of everything fed so far.
    pub const fn finish(&self) -> u32 {
        self.state ^ 0xFFFF_FFFF
    }
}

impl Default for Crc32 {
    fn default() -> Self {
        Self::new()
    }
}

/// CRC-32 of `bytes`.
pub fn crc32(bytes: &[u8]) -> u32 {
    let mut c = Crc32::new();
    c.update(bytes);
    c.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn check_values() {
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        assert_eq!(crc32(b""), 0);
        assert_eq!(
            crc32(b"The quick brown fox jumps over the lazy dog"),
            0x414F_A339
        );
    }

    #[test]
    fn pieces_equal_whole() {
        let mut c = Crc32::new();
        c.update(b"1234");
        c.update(b"56789");
        assert_eq!(c.finish(), crc32(b"123456789"));
    }
}
