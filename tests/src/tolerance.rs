//! Every tolerance the property suites use, in one table, each with the reason for its value.
//!
//! Conventions: `_MM` is an absolute tolerance in millimetres, `_RAD` in radians, `_REL` is
//! relative to the reference value's magnitude, `_VOXELS` is in voxel-edge units.
//!
//! `f32` has a 24-bit mantissa (`f32::EPSILON` = 1.19e-7). At 256-512 mm one ulp is
//! 2^-15 = 3.05e-5 mm, so one correctly rounded operation there errs by <= 1.53e-5 mm. The
//! reference always receives the exact `f64` images of the kernel's `f32` inputs, so input
//! rounding never counts against a tolerance; only the kernel's arithmetic does.

/// Half-width of the band around voxel faces (in voxel units, on the `f64` fractional index)
/// from which generated points are removed before comparing voxel sets.
///
/// The kernel computes `floor((p - anchor) / v)` in `f32`: the anchor `min_bound - v/2` and
/// the subtraction each round by <= 1.53e-5 mm (<= 3.1e-5 voxels at v = 0.5 mm), and the
/// quotient (<= 1000 voxels) by <= 3.1e-5 voxels: <= 1e-4 voxels in all. A point nearer than
/// that to a face may legitimately land on the other side in `f32`. The band is 10x that bound
/// and removes ~0.6 % of the points; outside it the voxel sets must be equal exactly.
pub const VOXEL_BOUNDARY_BAND_VOXELS: f64 = 1e-3;

/// Fixed part of the centroid tolerance, mm.
///
/// The kernel sums the points' offsets from the voxel corner in `f32` and adds the mean back
/// to the same corner (recomputed identically, so the corner's own rounding cancels, and
/// `p - corner` is exact by Sterbenz's lemma). What is left besides the running sum (next
/// constant) is the mean's scaling (~4e-7 mm) and the final `corner + mean` (<= 1.53e-5 mm):
/// 1e-4 mm is a 5x margin.
pub const VOXEL_CENTROID_MM: f64 = 1e-4;

/// Per-point part of the centroid tolerance, in units of `count * voxel_mm * f32::EPSILON`.
///
/// A running `f32` sum of `k` offsets below `v` errs by <= `k` half-ulps of a partial sum
/// below `k v`, i.e. <= `k^2 v eps / 2`, which is `k v eps / 2` on the mean. The factor 2
/// is a 4x margin over that worst case.
pub const VOXEL_CENTROID_PER_POINT: f64 = 2.0;

/// The centroid tolerance for a voxel of `count` points and edge `voxel_mm`:
/// [`VOXEL_CENTROID_MM`] `+` [`VOXEL_CENTROID_PER_POINT`] `* count * voxel_mm * f32::EPSILON`.
pub fn voxel_centroid_mm(count: usize, voxel_mm: f64) -> f64 {
    VOXEL_CENTROID_MM + VOXEL_CENTROID_PER_POINT * count as f64 * voxel_mm * f64::from(f32::EPSILON)
}

/// Relative tolerance of a deprojected coordinate.
///
/// The kernel evaluates `z = d * unit`, `u - ppx`, `z * (u - ppx)` and `/ fx` in `f32`: four
/// roundings of <= eps/2 = 6e-8 each, so <= 2.4e-7 relative; 1e-6 is a 4x margin and still
/// only 1e-4 mm at 100 mm lateral offset.
pub const DEPROJECT_REL: f64 = 1e-6;

/// Absolute floor of the deprojection tolerance, mm: coordinates at the principal point are
/// exactly 0 in both implementations; the floor only absorbs subnormal noise.
pub const DEPROJECT_MM: f64 = 1e-12;
