//! Host side: one depth frame or point cloud to its sequence of wire frames
//! (`BeginFrame`, chunks, `EndFrame`), with the numbers for the link budget.

use super::points::{point_to_wire, PointData, MAX_POINTS_PER_CHUNK};
use super::rows::DepthRowsPacker;
use super::{encode_host, FrameKind, HostMsg, WireError, MAX_CHUNK_DATA_BYTES};

/// Bits per byte on a UART with 8 data bits, no parity and one stop bit (8N1): start + 8 + stop.
pub const UART_BITS_PER_BYTE: u32 = 10;

/// Bytes per masked pixel (or per point): `None` when there are no pixels.
pub fn bytes_per_masked_pixel(bytes: u32, masked_pixels: u32) -> Option<f32> {
    (masked_pixels > 0).then(|| bytes as f32 / masked_pixels as f32)
}

/// What a frame cost on the link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct FrameStats {
    /// Points, or masked pixels, announced and sent.
    pub points: u32,
    /// Chunk messages.
    pub chunks: u16,
    /// Chunk payload bytes (point or row data, before framing).
    pub data_bytes: u32,
    /// Everything written to the wire for the frame: `BeginFrame`, chunks and `EndFrame`, with
    /// CRC, COBS and delimiters.
    pub wire_bytes: u32,
    /// Skin-ring pixels sent (`SkinRowsChunk`s; not in `points`).
    pub skin_pixels: u32,
}

impl FrameStats {
    /// Wire bytes per point or masked pixel.
    pub fn wire_bytes_per_point(&self) -> Option<f32> {
        bytes_per_masked_pixel(self.wire_bytes, self.points)
    }
    /// Payload bytes per point or masked pixel.
    pub fn data_bytes_per_point(&self) -> Option<f32> {
        bytes_per_masked_pixel(self.data_bytes, self.points)
    }
    /// Frames per second that a UART at `baud` (8N1) could carry if it carried nothing else.
    pub fn frames_per_second(&self, baud: u32) -> Option<f32> {
        let bits = self.wire_bytes as f32 * UART_BITS_PER_BYTE as f32;
        (self.wire_bytes > 0).then(|| baud as f32 / bits)
    }
}

#[derive(Debug, Clone)]
enum Source<'a> {
    Points {
        points_mm: &'a [[f32; 3]],
        next: usize,
    },
    DepthRows {
        rows: DepthRowsPacker<'a>,
        /// The skin ring's pixels, sent after the rows.
        skin: Option<DepthRowsPacker<'a>>,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Stage {
    Begin,
    Chunks,
    Done,
}

/// Turns one frame into the wire frames to send, one [`FrameEncoder::next_frame`] at a time.
/// Holds a [`MAX_CHUNK_DATA_BYTES`] scratch buffer for the chunk being built, nothing else.
///
/// ```
/// use mouthpose_kernel::wire::{FrameEncoder, MAX_FRAME_BYTES};
///
/// let cloud = [[1.0f32, 2.0, 300.0], [1.5, 2.0, 300.2]];
/// let mut enc = FrameEncoder::points(7, &cloud).unwrap();
/// let mut buf = [0u8; MAX_FRAME_BYTES];
/// let mut frames = 0;
/// while let Some(frame) = enc.next_frame(&mut buf) {
///     let n = frame.unwrap();
///     // write &buf[..n] to the UART here
///     frames += 1;
/// }
/// assert_eq!(frames, 3); // BeginFrame, one PointChunk, EndFrame
/// assert_eq!(enc.stats().points, 2);
/// ```
#[derive(Debug, Clone)]
pub struct FrameEncoder<'a> {
    seq: u32,
    kind: FrameKind,
    source: Source<'a>,
    stage: Stage,
    stats: FrameStats,
    data: [u8; MAX_CHUNK_DATA_BYTES],
}

impl<'a> FrameEncoder<'a> {
    /// A frame of camera-frame points (mm). Every point must be representable
    /// ([`point_to_wire`]): drop non-finite points first.
    pub fn points(seq: u32, points_mm: &'a [[f32; 3]]) -> Result<Self, WireError> {
        if let Some(Err(e)) = points_mm
            .iter()
            .map(|p| point_to_wire(*p))
            .find(|r| r.is_err())
        {
            return Err(e);
        }
        let points = u32::try_from(points_mm.len()).map_err(|_| WireError::TooManyChunks)?;
        if points_mm.len().div_ceil(MAX_POINTS_PER_CHUNK) > usize::from(u16::MAX) {
            return Err(WireError::TooManyChunks);
        }
        Ok(Self::with(
            seq,
            FrameKind::Points,
            points,
            Source::Points { points_mm, next: 0 },
        ))
    }

    /// A frame of masked depth rows: `depth` and `mask` row-major, `width` pixels per row,
    /// nonzero mask byte = masked ([`DepthRowsPacker::new`]).
    pub fn depth_rows(
        seq: u32,
        width: u16,
        depth: &'a [u16],
        mask: &'a [u8],
    ) -> Result<Self, WireError> {
        let packer = DepthRowsPacker::new(width, depth, mask)?;
        let points = packer.masked_pixels();
        Ok(Self::with(
            seq,
            FrameKind::DepthRows,
            points,
            Source::DepthRows {
                rows: packer,
                skin: None,
            },
        ))
    }

    /// [`FrameEncoder::depth_rows`], then the skin ring's pixels (`skin`: nonzero = ring, the
    /// same shape as `mask`) as `SkinRowsChunk`s.
    pub fn depth_rows_with_skin(
        seq: u32,
        width: u16,
        depth: &'a [u16],
        mask: &'a [u8],
        skin: &'a [u8],
    ) -> Result<Self, WireError> {
        let mut e = Self::depth_rows(seq, width, depth, mask)?;
        if let Source::DepthRows { skin: s, .. } = &mut e.source {
            *s = Some(DepthRowsPacker::new(width, depth, skin)?);
        }
        Ok(e)
    }

    fn with(seq: u32, kind: FrameKind, points: u32, source: Source<'a>) -> Self {
        FrameEncoder {
            seq,
            kind,
            source,
            stage: Stage::Begin,
            stats: FrameStats {
                points,
                ..FrameStats::default()
            },
            data: [0; MAX_CHUNK_DATA_BYTES],
        }
    }

    /// What the frame has cost so far (all of it once [`FrameEncoder::next_frame`] returned
    /// `None`).
    pub fn stats(&self) -> FrameStats {
        self.stats
    }

    /// Writes the next wire frame into `out` ([`super::MAX_FRAME_BYTES`] always suffices) and
    /// returns its length; `None` after `EndFrame`. After an `Err` the encoder is done.
    pub fn next_frame(&mut self, out: &mut [u8]) -> Option<Result<usize, WireError>> {
        let r = match self.stage {
            Stage::Begin => {
                self.stage = Stage::Chunks;
                encode_host(
                    &HostMsg::BeginFrame {
                        seq: self.seq,
                        kind: self.kind,
                        points: self.stats.points,
                    },
                    out,
                )
            }
            Stage::Chunks => match self.next_chunk(out) {
                Some(r) => r,
                None => {
                    self.stage = Stage::Done;
                    encode_host(
                        &HostMsg::EndFrame {
                            seq: self.seq,
                            chunks: self.stats.chunks,
                        },
                        out,
                    )
                }
            },
            Stage::Done => return None,
        };
        match r {
            Ok(n) => {
                let n32 = u32::try_from(n).unwrap_or(u32::MAX);
                self.stats.wire_bytes = self.stats.wire_bytes.saturating_add(n32);
            }
            Err(_) => self.stage = Stage::Done,
        }
        Some(r)
    }

    /// The next chunk, or `None` when all data has been sent.
    fn next_chunk(&mut self, out: &mut [u8]) -> Option<Result<usize, WireError>> {
        let FrameEncoder {
            seq,
            source,
            stats,
            data,
            ..
        } = self;
        let chunk = stats.chunks;
        let (r, data_len) = match source {
            Source::Points { points_mm, next } => {
                let rest = points_mm.get(*next..).unwrap_or(&[]);
                if rest.is_empty() {
                    return None;
                }
                let (points, n) = match PointData::pack_mm(rest, data) {
                    Ok(v) => v,
                    Err(e) => return Some(Err(e)),
                };
                *next += n;
                let len = points.as_bytes().len();
                let msg = HostMsg::PointChunk {
                    seq: *seq,
                    chunk,
                    points,
                };
                (encode_host(&msg, out), len)
            }
            Source::DepthRows { rows, skin } => {
                let (packed, is_skin) = match rows.pack(data) {
                    Ok(Some((r, _pixels))) => (r, false),
                    Ok(None) => match skin.as_mut().map(|p| p.pack(data)) {
                        Some(Ok(Some((r, pixels)))) => {
                            stats.skin_pixels = stats.skin_pixels.saturating_add(pixels);
                            (r, true)
                        }
                        Some(Err(e)) => return Some(Err(e)),
                        Some(Ok(None)) | None => return None,
                    },
                    Err(e) => return Some(Err(e)),
                };
                let len = packed.as_bytes().len();
                let msg = if is_skin {
                    HostMsg::SkinRowsChunk {
                        seq: *seq,
                        chunk,
                        rows: packed,
                    }
                } else {
                    HostMsg::DepthRowsChunk {
                        seq: *seq,
                        chunk,
                        rows: packed,
                    }
                };
                (encode_host(&msg, out), len)
            }
        };
        if r.is_ok() {
            let Some(next) = stats.chunks.checked_add(1) else {
                return Some(Err(WireError::TooManyChunks));
            };
            stats.chunks = next;
            stats.data_bytes = stats
                .data_bytes
                .saturating_add(u32::try_from(data_len).unwrap_or(u32::MAX));
        }
        Some(r)
    }
}
