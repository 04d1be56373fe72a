//! The payload of a `PointChunk`: camera-frame points in fixed point, delta coded.
//!
//! # Layout
//! Each coordinate is an `i32` in units of [`POINT_UNIT_MM`] (0.01 mm = 10 µm: a tenth of the
//! D405's best depth resolution, and ±21 km of range). A chunk is a sequence of points, each
//! three varints `zigzag(x - x_prev)`, `zigzag(y - y_prev)`, `zigzag(z - z_prev)` where the
//! previous point starts at `(0, 0, 0)` in every chunk and the differences wrap (so every `i32`
//! point is representable and a point costs at most [`MAX_POINT_BYTES`]). The number of points
//! is implied by the length; at most [`MAX_POINTS_PER_CHUNK`].
//!
//! A cloud in scan order (neighbours about 0.5 mm apart) costs about 4-5 bytes per point,
//! against 12 for three `f32`.

use super::varint::{unzigzag32, varint_len, zigzag32, Reader, Writer, MAX_VARINT_BYTES};
use super::WireError;

/// Wire unit of a point coordinate, mm.
pub const POINT_UNIT_MM: f32 = 0.01;
/// Wire coordinates per millimetre (`1 / POINT_UNIT_MM`).
const UNITS_PER_MM: f32 = 100.0;
/// Most bytes one point can take (three 5-byte varints).
pub const MAX_POINT_BYTES: usize = 3 * MAX_VARINT_BYTES;
/// Most points in one `PointChunk`; any 64 points fit in [`super::MAX_CHUNK_DATA_BYTES`].
pub const MAX_POINTS_PER_CHUNK: usize = 64;

/// Converts a camera-frame point (mm) to wire units, rounding to the nearest 0.01 mm.
/// Non-finite points and points beyond ±21 km are [`WireError::PointNotRepresentable`]:
/// drop them before sending (the device would count them as invalid anyway).
pub fn point_to_wire(p_mm: [f32; 3]) -> Result<[i32; 3], WireError> {
    let mut q = [0i32; 3];
    for (q, &v) in q.iter_mut().zip(&p_mm) {
        let scaled = libm::roundf(v * UNITS_PER_MM);
        // 2^31 is exact in f32; NaN fails both comparisons.
        if !(-2_147_483_648.0..2_147_483_648.0).contains(&scaled) {
            return Err(WireError::PointNotRepresentable);
        }
        *q = scaled as i32;
    }
    Ok(q)
}

/// Converts wire units back to millimetres (what the device feeds the estimator): the nearest
/// `f32` to `q / 100`.
pub fn point_from_wire(q: [i32; 3]) -> [f32; 3] {
    q.map(|v| v as f32 / UNITS_PER_MM)
}

/// Delta-coded points: borrowed bytes, checked when iterated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct PointData<'a>(&'a [u8]);

impl<'a> PointData<'a> {
    /// Wraps encoded bytes (for example a decoded message's).
    pub const fn from_bytes(bytes: &'a [u8]) -> Self {
        PointData(bytes)
    }

    /// The encoded bytes.
    pub const fn as_bytes(&self) -> &'a [u8] {
        self.0
    }

    /// Packs up to [`MAX_POINTS_PER_CHUNK`] points (wire units) into `out`, as many as fit;
    /// returns the data and how many points it holds.
    pub fn pack(points: &[[i32; 3]], out: &'a mut [u8]) -> (PointData<'a>, usize) {
        pack_with(points, out, |p| Ok(*p)).unwrap_or((PointData(&[]), 0))
    }

    /// Like [`PointData::pack`] from millimetres ([`point_to_wire`]); a point that cannot be
    /// represented is an error.
    pub fn pack_mm(
        points_mm: &[[f32; 3]],
        out: &'a mut [u8],
    ) -> Result<(PointData<'a>, usize), WireError> {
        pack_with(points_mm, out, |p| point_to_wire(*p))
    }

    /// The points, in wire units; a fault ends the iteration after one `Err`.
    pub fn iter(&self) -> PointIter<'a> {
        PointIter {
            reader: Reader::new(self.0),
            prev: [0; 3],
            count: 0,
            failed: false,
        }
    }
}

fn pack_with<'a, T>(
    points: &[T],
    out: &'a mut [u8],
    to_wire: impl Fn(&T) -> Result<[i32; 3], WireError>,
) -> Result<(PointData<'a>, usize), WireError> {
    let mut w = Writer::new(out);
    let mut prev = [0i32; 3];
    let mut n = 0;
    for p in points.iter().take(MAX_POINTS_PER_CHUNK) {
        let q = to_wire(p)?;
        let mut codes = [0u32; 3];
        for ((c, &v), &p) in codes.iter_mut().zip(&q).zip(&prev) {
            *c = zigzag32(v.wrapping_sub(p));
        }
        if codes.iter().map(|&c| varint_len(c)).sum::<usize>() > w.remaining() {
            break;
        }
        for c in codes {
            w.varint(c)?;
        }
        prev = q;
        n += 1;
    }
    Ok((PointData(w.into_written()), n))
}

/// Iterator over [`PointData`]; see [`PointData::iter`].
#[derive(Debug, Clone)]
pub struct PointIter<'a> {
    reader: Reader<'a>,
    prev: [i32; 3],
    count: usize,
    failed: bool,
}

impl Iterator for PointIter<'_> {
    type Item = Result<[i32; 3], WireError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed || self.reader.is_empty() {
            return None;
        }
        let r = self.decode_one();
        self.failed = r.is_err();
        Some(r)
    }
}

impl PointIter<'_> {
    fn decode_one(&mut self) -> Result<[i32; 3], WireError> {
        if self.count >= MAX_POINTS_PER_CHUNK {
            return Err(WireError::DataTooManyPoints);
        }
        let mut q = [0i32; 3];
        for (q, prev) in q.iter_mut().zip(&self.prev) {
            *q = prev.wrapping_add(unzigzag32(self.reader.varint()?));
        }
        self.prev = q;
        self.count += 1;
        Ok(q)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantisation_rounds_to_the_nearest_hundredth_mm() {
        assert_eq!(
            point_to_wire([1.004, -1.006, 300.0]),
            Ok([100, -101, 30000])
        );
        assert_eq!(point_from_wire([100, -101, 30000]), [1.0, -1.01, 300.0]);
        for bad in [f32::NAN, f32::INFINITY, -f32::INFINITY, 3.0e7] {
            assert_eq!(
                point_to_wire([0.0, bad, 0.0]),
                Err(WireError::PointNotRepresentable)
            );
        }
    }

    #[test]
    fn pack_then_iterate_round_trips_extremes() {
        let pts = [
            [0, 0, 0],
            [i32::MAX, i32::MIN, 1],
            [i32::MIN, i32::MAX, -1],
            [5, -5, 30000],
        ];
        let mut buf = [0u8; 128];
        let (data, n) = PointData::pack(&pts, &mut buf);
        assert_eq!(n, pts.len());
        let back: [[i32; 3]; 4] = core::array::from_fn(|i| data.iter().nth(i).unwrap().unwrap());
        assert_eq!(back, pts);
        assert_eq!(data.iter().count(), 4);
    }

    #[test]
    fn pack_stops_at_whole_points_and_at_the_chunk_limit() {
        let pts = [[1000, 2000, 30000]; 100];
        let mut small = [0u8; 10];
        let (data, n) = PointData::pack(&pts, &mut small);
        // First point: 2 + 2 + 3 bytes; the next (all deltas 0) 3 bytes would make 10.
        assert_eq!((n, data.as_bytes().len()), (2, 10));
        let mut big = [0u8; 1024];
        let (_, n) = PointData::pack(&pts, &mut big);
        assert_eq!(n, MAX_POINTS_PER_CHUNK);
    }

    #[test]
    fn truncated_and_oversized_data_are_errors() {
        let data = PointData::from_bytes(&[0x02, 0x02]);
        let mut it = data.iter();
        assert_eq!(it.next(), Some(Err(WireError::DataTruncated)));
        assert_eq!(it.next(), None);
        let zeros = [0u8; 3 * (MAX_POINTS_PER_CHUNK + 1)];
        let r: Result<usize, WireError> = PointData::from_bytes(&zeros)
            .iter()
            .try_fold(0, |n, p| p.map(|_| n + 1));
        assert_eq!(r, Err(WireError::DataTooManyPoints));
    }
}
