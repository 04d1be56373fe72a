//! Writes values in the byte format that `arbitrary` (1.x) reads them back from, so that a
//! named seed holds exactly the structured input its name says.
//!
//! The format, as `arbitrary` 1.5 reads it: integers and floats are little-endian bytes (a
//! float is its bit pattern), `bool` is a byte whose low bit is the value, a derived enum's
//! variant is a `u32` `v` with index `(v * variants) >> 32`, and a `Vec` in last position
//! (`arbitrary_take_rest`) is a sequence of elements each preceded by a `true` byte. The seed
//! generator's test decodes every seed with `arbitrary` and compares, so a change of format
//! fails loudly.

/// A byte buffer in `arbitrary`'s format.
#[derive(Debug, Default, Clone)]
pub struct SeedWriter {
    bytes: Vec<u8>,
}

impl SeedWriter {
    /// An empty seed.
    pub fn new() -> Self {
        SeedWriter::default()
    }
    /// The bytes written.
    pub fn into_bytes(self) -> Vec<u8> {
        self.bytes
    }
    /// A `u8`.
    pub fn u8(&mut self, v: u8) -> &mut Self {
        self.bytes.push(v);
        self
    }
    /// An `i8`.
    pub fn i8(&mut self, v: i8) -> &mut Self {
        self.bytes.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// A `u16`.
    pub fn u16(&mut self, v: u16) -> &mut Self {
        self.bytes.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// An `i16`.
    pub fn i16(&mut self, v: i16) -> &mut Self {
        self.bytes.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// A `u32`.
    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.bytes.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// An `f32` (its bits).
    pub fn f32(&mut self, v: f32) -> &mut Self {
        self.u32(v.to_bits())
    }
    /// A `bool`.
    pub fn bool(&mut self, v: bool) -> &mut Self {
        self.u8(u8::from(v))
    }
    /// The tag of variant `index` of a derived enum with `variants` variants.
    pub fn variant(&mut self, index: u32, variants: u32) -> &mut Self {
        assert!(index < variants);
        // Smallest v with (v * variants) >> 32 == index.
        let v = ((u64::from(index) << 32).div_ceil(u64::from(variants))) as u32;
        self.u32(v)
    }
    /// The "one more element" marker before each element of a trailing `Vec`.
    pub fn more(&mut self) -> &mut Self {
        self.bool(true)
    }
}
