//! The payload of a `DepthRowsChunk`: masked depth pixels in the camera's own form, run-length
//! masks and delta-coded depth counts.
//!
//! # Layout
//! A chunk is a sequence of row records, each complete in itself:
//! ```text
//! record := row  nruns  run{nruns}
//! run    := gap  len  code{len}
//! ```
//! all unsigned varints:
//! - `row`: the image row (`< height`);
//! - `nruns >= 1`: runs of masked pixels in this record;
//! - `gap`: the run starts `gap` pixels after the end of the previous run of the record (the
//!   first run: after column 0, so `gap` is its start column); `gap >= 1` for every run but the
//!   first, since the runs of a mask are separated by unmasked pixels;
//! - `len >= 1`: masked pixels in the run; the run must end within the image width;
//! - `code`: one per masked pixel. `0` = no measurement (depth count 0); otherwise
//!   `1 + zigzag16(d - prev)` with the difference taken modulo 2^16, where `prev` is the last
//!   nonzero depth of the record, 0 at its start. A code that gives a depth of 0, or that exceeds
//!   `2^16`, is malformed.
//!
//! Depth is in the camera's counts (0.1 mm on the D405, see the configured
//! [`crate::camera::Intrinsics::depth_unit_mm`]). On a face, neighbouring counts differ by a few
//! units, so almost every pixel costs one byte; a record costs about six bytes more. A row that
//! does not fit in the chunk is continued by a new record for the same row in the next chunk,
//! so chunks can be cut at any pixel.

use super::varint::{unzigzag16, varint_len, zigzag16, Reader, Writer};
use super::WireError;

/// Pixels decoded at a time before they are handed on: the decoder's only buffer, 64 bytes of
/// stack.
pub const RUN_PIECE_PIXELS: usize = 32;

/// Row records: borrowed bytes, checked when decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct DepthRowData<'a>(&'a [u8]);

/// A piece of a run of masked pixels: `depth[i]` is the count at column `u_start + i` of `row`
/// (0 = no measurement). At most [`RUN_PIECE_PIXELS`] long.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DepthRun<'r> {
    /// Image row.
    pub row: u16,
    /// Column of `depth[0]`.
    pub u_start: u16,
    /// Depth counts.
    pub depth: &'r [u16],
}

#[inline]
fn depth_code(d: u16, prev: &mut u16) -> u32 {
    if d == 0 {
        return 0;
    }
    let delta = d.wrapping_sub(*prev) as i16;
    *prev = d;
    u32::from(zigzag16(delta)) + 1
}

#[inline]
fn depth_from_code(code: u32, prev: &mut u16) -> Result<u16, WireError> {
    if code == 0 {
        return Ok(0);
    }
    let z = u16::try_from(code - 1).map_err(|_| WireError::DataOutOfRange)?;
    let d = prev.wrapping_add(unzigzag16(z) as u16);
    if d == 0 {
        return Err(WireError::DataOutOfRange);
    }
    *prev = d;
    Ok(d)
}

impl<'a> DepthRowData<'a> {
    /// Wraps encoded bytes (for example a decoded message's).
    pub const fn from_bytes(bytes: &'a [u8]) -> Self {
        DepthRowData(bytes)
    }

    /// The encoded bytes.
    pub const fn as_bytes(&self) -> &'a [u8] {
        self.0
    }

    /// Decodes the records of an image `width` x `height` pixels and hands every run, in
    /// pieces of at most [`RUN_PIECE_PIXELS`], to `sink`; returns the masked pixels seen.
    ///
    /// Runs are handed on as they are decoded, so a fault found later in the data (returned as
    /// `Err`) comes after some pieces were delivered: a caller that must be all-or-nothing
    /// discards what it got (the service drops the frame). An `Err` from `sink` stops the
    /// decoding and is returned.
    pub fn for_each_run(
        &self,
        width: u16,
        height: u16,
        mut sink: impl FnMut(DepthRun<'_>) -> Result<(), WireError>,
    ) -> Result<u32, WireError> {
        let mut r = Reader::new(self.0);
        let mut buf = [0u16; RUN_PIECE_PIXELS];
        let mut pixels = 0u32;
        while !r.is_empty() {
            let row = u16::try_from(r.varint()?)
                .ok()
                .filter(|&v| v < height)
                .ok_or(WireError::DataOutOfRange)?;
            let runs = r.varint()?;
            if runs == 0 {
                return Err(WireError::DataOutOfRange);
            }
            let (mut cursor, mut prev) = (0u32, 0u16);
            for i in 0..runs {
                let gap = r.varint()?;
                let len = r.varint()?;
                if len == 0 || (i > 0 && gap == 0) {
                    return Err(WireError::DataOutOfRange);
                }
                let end = cursor
                    .checked_add(gap)
                    .and_then(|s| s.checked_add(len))
                    .filter(|&e| e <= u32::from(width))
                    .ok_or(WireError::DataOutOfRange)?;
                let mut u = cursor + gap;
                while u < end {
                    let k = (end - u).min(RUN_PIECE_PIXELS as u32) as usize;
                    let piece = buf.get_mut(..k).ok_or(WireError::DataOutOfRange)?;
                    for d in piece.iter_mut() {
                        *d = depth_from_code(r.varint()?, &mut prev)?;
                    }
                    let u_start = u16::try_from(u).map_err(|_| WireError::DataOutOfRange)?;
                    sink(DepthRun {
                        row,
                        u_start,
                        depth: piece,
                    })?;
                    u += k as u32;
                }
                cursor = end;
                pixels = pixels.saturating_add(len);
            }
        }
        Ok(pixels)
    }
}

/// Masked pixels (nonzero mask bytes) of a mask.
pub fn masked_pixels(mask: &[u8]) -> u32 {
    u32::try_from(mask.iter().filter(|&&m| m != 0).count()).unwrap_or(u32::MAX)
}

/// The first run of nonzero mask bytes at or after `from`: `(start, end)`.
fn next_run(mask_row: &[u8], from: usize) -> Option<(usize, usize)> {
    let start = from + mask_row.get(from..)?.iter().position(|&m| m != 0)?;
    let tail = mask_row.get(start..)?;
    Some((
        start,
        start + tail.iter().position(|&m| m == 0).unwrap_or(tail.len()),
    ))
}

/// How much of a row's remaining runs goes into one record.
struct Plan {
    /// Whole runs.
    runs: usize,
    /// Pixels of one more run, cut short (0 = none).
    partial: usize,
}

/// Host side: cuts a row-major depth image and its mask into `DepthRowsChunk` payloads.
///
/// Nothing is copied: the packer walks the caller's slices and remembers where it stopped.
///
/// ```
/// use mouthpose_kernel::wire::{DepthRowsPacker, MAX_CHUNK_DATA_BYTES};
///
/// let (depth, mask) = ([0, 3000, 3001, 0, 2999, 0u16], [0, 1, 1, 0, 1, 0u8]);
/// let mut packer = DepthRowsPacker::new(3, &depth, &mask).unwrap();
/// let mut buf = [0u8; MAX_CHUNK_DATA_BYTES];
/// let (data, pixels) = packer.pack(&mut buf).unwrap().unwrap();
/// assert_eq!(pixels, 3);
/// // Row 0: one run at column 1, two pixels; row 1: one run at column 1, one pixel.
/// assert_eq!(data.as_bytes(), &[0, 1, 1, 2, 0xF1, 0x2E, 3, 1, 1, 1, 1, 0xEF, 0x2E]);
/// assert!(packer.is_done());
/// ```
#[derive(Debug, Clone)]
pub struct DepthRowsPacker<'a> {
    width: usize,
    height: usize,
    depth: &'a [u16],
    mask: &'a [u8],
    row: usize,
    col: usize,
}

impl<'a> DepthRowsPacker<'a> {
    /// A packer over `depth` and `mask`, both row-major, `width` pixels per row (nonzero mask
    /// byte = masked). [`WireError::ImageShape`] unless both have the same whole number of rows
    /// (at most 65,535).
    pub fn new(width: u16, depth: &'a [u16], mask: &'a [u8]) -> Result<Self, WireError> {
        let w = usize::from(width);
        if w == 0
            || depth.len() != mask.len()
            || depth.len() % w != 0
            || depth.len() / w > usize::from(u16::MAX)
        {
            return Err(WireError::ImageShape);
        }
        Ok(DepthRowsPacker {
            width: w,
            height: depth.len() / w,
            depth,
            mask,
            row: 0,
            col: 0,
        })
    }

    /// Masked pixels of the whole image (what `BeginFrame` announces).
    pub fn masked_pixels(&self) -> u32 {
        masked_pixels(self.mask)
    }

    /// True once every masked pixel has been packed.
    pub fn is_done(&self) -> bool {
        self.row >= self.height
    }

    /// Starts again from the first row.
    pub fn rewind(&mut self) {
        self.row = 0;
        self.col = 0;
    }

    fn row_slices(&self, row: usize) -> Option<(&'a [u16], &'a [u8])> {
        let start = row.checked_mul(self.width)?;
        let end = start.checked_add(self.width)?;
        Some((self.depth.get(start..end)?, self.mask.get(start..end)?))
    }

    /// Fills `out` with as many records as fit and returns them with the number of masked
    /// pixels they hold; `Ok(None)` once everything has been packed. An `out` too small for a
    /// single pixel is [`WireError::BufferTooSmall`].
    pub fn pack<'o>(
        &mut self,
        out: &'o mut [u8],
    ) -> Result<Option<(DepthRowData<'o>, u32)>, WireError> {
        let mut w = Writer::new(out);
        let mut pixels = 0u32;
        while let Some((depth_row, mask_row)) = self.row_slices(self.row) {
            let Some(plan) = plan_record(self.row, depth_row, mask_row, self.col, w.remaining())
            else {
                // Nothing (more) masked in this row.
                self.row += 1;
                self.col = 0;
                continue;
            };
            if plan.runs == 0 && plan.partial == 0 {
                break;
            }
            let (n, next_col) =
                write_record(&mut w, self.row, depth_row, mask_row, self.col, &plan)?;
            pixels = pixels.saturating_add(n);
            match next_col {
                Some(col) => {
                    self.col = col;
                    break;
                }
                None => {
                    self.row += 1;
                    self.col = 0;
                }
            }
        }
        if w.len() == 0 {
            return if self.is_done() {
                Ok(None)
            } else {
                Err(WireError::BufferTooSmall)
            };
        }
        Ok(Some((DepthRowData(w.into_written()), pixels)))
    }
}

/// Bytes of the depth codes of `depth`, advancing `prev`.
fn codes_len(depth: &[u16], prev: &mut u16) -> usize {
    depth.iter().map(|&d| varint_len(depth_code(d, prev))).sum()
}

/// Plans the record for `row` from column `col` within `cap` bytes; `None` when nothing is
/// masked from `col` on.
fn plan_record(
    row: usize,
    depth_row: &[u16],
    mask_row: &[u8],
    col: usize,
    cap: usize,
) -> Option<Plan> {
    let head = varint_len(row as u32);
    let (mut used, mut prev, mut cursor, mut runs) = (0usize, 0u16, 0usize, 0usize);
    let mut run = Some(next_run(mask_row, col)?);
    while let Some((s, e)) = run {
        let depth = depth_row.get(s..e)?;
        let gap = varint_len((s - cursor) as u32);
        let mut p = prev;
        let cost = gap + varint_len((e - s) as u32) + codes_len(depth, &mut p);
        if head + varint_len(runs as u32 + 1) + used + cost <= cap {
            (used, prev, cursor, runs) = (used + cost, p, e, runs + 1);
            run = next_run(mask_row, e);
            continue;
        }
        // Cut this run short: as many pixels as fit.
        let fixed = head + varint_len(runs as u32 + 1) + used + gap;
        let (mut codes, mut partial) = (0usize, 0usize);
        for (i, &d) in depth.iter().enumerate() {
            codes += varint_len(depth_code(d, &mut prev));
            if fixed + varint_len(i as u32 + 1) + codes > cap {
                break;
            }
            partial = i + 1;
        }
        return Some(Plan { runs, partial });
    }
    Some(Plan { runs, partial: 0 })
}

/// Writes the planned record; returns its pixels and, if the row goes on in another record,
/// the column to resume at.
fn write_record(
    w: &mut Writer<'_>,
    row: usize,
    depth_row: &[u16],
    mask_row: &[u8],
    col: usize,
    plan: &Plan,
) -> Result<(u32, Option<usize>), WireError> {
    let nruns = plan.runs + usize::from(plan.partial > 0);
    w.varint(row as u32)?;
    w.varint(nruns as u32)?;
    let (mut cursor, mut prev, mut from, mut pixels) = (0usize, 0u16, col, 0u32);
    for i in 0..nruns {
        let (s, mut e) = next_run(mask_row, from).ok_or(WireError::ImageShape)?;
        let cut = i == plan.runs;
        if cut {
            e = s + plan.partial;
        }
        w.varint((s - cursor) as u32)?;
        w.varint((e - s) as u32)?;
        for &d in depth_row.get(s..e).ok_or(WireError::ImageShape)? {
            w.varint(depth_code(d, &mut prev))?;
        }
        pixels += (e - s) as u32;
        if cut {
            return Ok((pixels, Some(e)));
        }
        (cursor, from) = (e, e);
    }
    let more = next_run(mask_row, from).is_some();
    Ok((pixels, more.then_some(from)))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Decodes everything into a full image for comparison.
    fn unpack_all(
        chunks: &[&[u8]],
        width: u16,
        height: u16,
        depth: &mut [u16],
        mask: &mut [u8],
    ) -> u32 {
        let mut total = 0;
        for c in chunks {
            total += DepthRowData::from_bytes(c)
                .for_each_run(width, height, |run| {
                    for (i, &d) in run.depth.iter().enumerate() {
                        let at = usize::from(run.row) * usize::from(width)
                            + usize::from(run.u_start)
                            + i;
                        assert_eq!(mask[at], 0, "pixel delivered twice");
                        mask[at] = 1;
                        depth[at] = d;
                    }
                    Ok(())
                })
                .unwrap();
        }
        total
    }

    fn lcg(state: &mut u32) -> u32 {
        *state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        *state >> 8
    }

    #[test]
    fn small_chunks_cut_rows_anywhere_and_lose_nothing() {
        const W: u16 = 300;
        const H: u16 = 4;
        let n = usize::from(W) * usize::from(H);
        let mut depth = [0u16; 1200];
        let mut mask = [0u8; 1200];
        let mut s = 7;
        for i in 0..n {
            mask[i] = u8::from(lcg(&mut s) % 5 != 0);
            depth[i] = match lcg(&mut s) % 23 {
                0 => 0,
                1 => 65535,
                2 => 1,
                _ => 3000 + (lcg(&mut s) % 9) as u16,
            };
        }
        for cap in [12usize, 13, 17, 40, 255, 960] {
            let mut packer = DepthRowsPacker::new(W, &depth, &mask).unwrap();
            let mut chunks: Vec<Vec<u8>> = Vec::new();
            let mut sent = 0;
            let mut buf = [0u8; 960];
            while let Some((data, px)) = packer.pack(&mut buf[..cap]).unwrap() {
                assert!(data.as_bytes().len() <= cap);
                chunks.push(data.as_bytes().to_vec());
                sent += px;
            }
            let chunks: Vec<&[u8]> = chunks.iter().map(|c| c.as_slice()).collect();
            let (mut d2, mut m2) = ([0u16; 1200], [0u8; 1200]);
            let got = unpack_all(&chunks, W, H, &mut d2, &mut m2);
            assert_eq!(got, masked_pixels(&mask), "cap {cap}");
            assert_eq!(sent, got);
            for i in 0..n {
                assert_eq!(m2[i] != 0, mask[i] != 0, "cap {cap}, pixel {i}");
                if mask[i] != 0 {
                    assert_eq!(d2[i], depth[i], "cap {cap}, pixel {i}");
                }
            }
        }
    }

    #[test]
    fn tiny_buffers_and_bad_shapes_are_errors() {
        let depth = [3000u16; 8];
        let mask = [1u8; 8];
        let mut p = DepthRowsPacker::new(4, &depth, &mask).unwrap();
        assert_eq!(p.pack(&mut [0u8; 5]), Err(WireError::BufferTooSmall));
        assert!(matches!(p.pack(&mut [0u8; 6]), Ok(Some((_, 1)))));
        assert_eq!(
            DepthRowsPacker::new(3, &depth, &mask).err(),
            Some(WireError::ImageShape)
        );
        assert_eq!(
            DepthRowsPacker::new(4, &depth, &mask[..4]).err(),
            Some(WireError::ImageShape)
        );
        assert_eq!(
            DepthRowsPacker::new(0, &[], &[]).err(),
            Some(WireError::ImageShape)
        );
        let mut empty = DepthRowsPacker::new(4, &depth, &[0u8; 8]).unwrap();
        assert_eq!(empty.pack(&mut [0u8; 64]), Ok(None));
    }

    #[test]
    fn malformed_records_are_rejected() {
        let run = |bytes: &[u8]| DepthRowData::from_bytes(bytes).for_each_run(4, 2, |_| Ok(()));
        // row 2 of 2
        assert_eq!(run(&[2, 1, 0, 1, 1]), Err(WireError::DataOutOfRange));
        // no runs
        assert_eq!(run(&[0, 0]), Err(WireError::DataOutOfRange));
        // run past the width
        assert_eq!(run(&[0, 1, 3, 2, 1, 1]), Err(WireError::DataOutOfRange));
        // zero-length run
        assert_eq!(run(&[0, 1, 0, 0]), Err(WireError::DataOutOfRange));
        // second run without a gap
        assert_eq!(
            run(&[0, 2, 0, 1, 3, 0, 1, 3]),
            Err(WireError::DataOutOfRange)
        );
        // a code that makes depth 0 (prev 0, delta 0), and one beyond 2^16
        assert_eq!(run(&[0, 1, 0, 1, 1]), Err(WireError::DataOutOfRange));
        assert_eq!(
            run(&[0, 1, 0, 1, 0x81, 0x80, 0x04]),
            Err(WireError::DataOutOfRange)
        );
        // truncated
        assert_eq!(run(&[0, 1, 0, 2, 3]), Err(WireError::DataTruncated));
        assert_eq!(run(&[]), Ok(0));
        // A valid record: row 1, one run at 0..2, depths 1 and 0.
        assert_eq!(run(&[1, 1, 0, 2, 3, 0]), Ok(2));
    }
}
