//! Pinhole camera intrinsics and deprojection of masked depth pixels (paper Eq. 1).
//!
//! Camera frame (RealSense convention): x to the right, y down, z forward along the optical
//! axis, all in millimetres. A surface that faces the camera has a normal with negative z.

use crate::error::ConfigError;

/// RealSense D405 depth unit: 0.1 mm per count (other D4xx cameras use 1 mm).
pub const D405_DEPTH_UNIT_MM: f32 = 0.1;

/// Pinhole intrinsics of the depth stream (aligned to colour or not, as the caller decided).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Intrinsics {
    /// Image width in pixels.
    pub width: u16,
    /// Image height in pixels.
    pub height: u16,
    /// Focal length along x, pixels.
    pub fx_px: f32,
    /// Focal length along y, pixels.
    pub fy_px: f32,
    /// Principal point x, pixels.
    pub ppx_px: f32,
    /// Principal point y, pixels.
    pub ppy_px: f32,
    /// Millimetres per depth count (0.1 for the D405).
    pub depth_unit_mm: f32,
}

impl Intrinsics {
    /// Checks that the intrinsics can deproject: finite positive focal lengths and depth unit,
    /// finite principal point, non-empty image.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let pos = |v: f32| v.is_finite() && v > 0.0;
        if !pos(self.fx_px) || !pos(self.fy_px) {
            return Err(ConfigError::FocalLength);
        }
        if !self.ppx_px.is_finite() || !self.ppy_px.is_finite() {
            return Err(ConfigError::PrincipalPoint);
        }
        if self.width == 0 || self.height == 0 {
            return Err(ConfigError::ImageSize);
        }
        if !pos(self.depth_unit_mm) {
            return Err(ConfigError::DepthUnit);
        }
        Ok(())
    }

    /// Deprojects pixel (`u`, `v`) with depth `z_mm` (Eq. 1): `x = z (u - cx) / fx`,
    /// `y = z (v - cy) / fy`. Returns millimetres in the camera frame.
    #[inline]
    pub fn deproject(&self, u_px: f32, v_px: f32, z_mm: f32) -> [f32; 3] {
        [
            z_mm * (u_px - self.ppx_px) / self.fx_px,
            z_mm * (v_px - self.ppy_px) / self.fy_px,
            z_mm,
        ]
    }

    /// Projects a camera-frame point (mm) to pixel coordinates; `None` behind the camera.
    #[inline]
    pub fn project(&self, p_mm: [f32; 3]) -> Option<[f32; 2]> {
        if !(p_mm[2] > 0.0) {
            return None;
        }
        Some([
            self.fx_px * p_mm[0] / p_mm[2] + self.ppx_px,
            self.fy_px * p_mm[1] / p_mm[2] + self.ppy_px,
        ])
    }
}

/// Mask bytes [`deproject_row`] tests for "all unmasked" at once.
const MASK_SKIP: usize = 16;

/// Deprojects one image row: calls `sink` with every pixel whose mask byte is nonzero and whose
/// depth count is nonzero (zero depth = no measurement). Returns (masked pixels, valid pixels).
///
/// Rows are fed one at a time so that a frame never has to be stored whole. `depth` and `mask`
/// must both be `width` long and `row` below `height`; otherwise nothing is emitted and
/// [`ConfigError::RowShape`] is returned.
pub fn deproject_row(
    intrinsics: &Intrinsics,
    row: u16,
    depth: &[u16],
    mask: &[u8],
    mut sink: impl FnMut([f32; 3]),
) -> Result<(u32, u32), ConfigError> {
    let w = usize::from(intrinsics.width);
    if depth.len() != w || mask.len() != w || row >= intrinsics.height {
        return Err(ConfigError::RowShape);
    }
    let v = f32::from(row);
    let (mut masked, mut valid) = (0u32, 0u32);
    // A mouth mask covers a few percent of a frame: runs of MASK_SKIP unmasked pixels are
    // skipped with one OR over their mask bytes (vectorised on hosts), not pixel by pixel.
    for (chunk, (mask_chunk, depth_chunk)) in mask
        .chunks(MASK_SKIP)
        .zip(depth.chunks(MASK_SKIP))
        .enumerate()
    {
        if mask_chunk.iter().fold(0u8, |any, &m| any | m) == 0 {
            continue;
        }
        let u0 = chunk * MASK_SKIP;
        for (i, (&d, &m)) in depth_chunk.iter().zip(mask_chunk).enumerate() {
            if m == 0 {
                continue;
            }
            masked += 1;
            if d == 0 {
                continue;
            }
            valid += 1;
            let u = (u0 + i) as f32;
            sink(intrinsics.deproject(u, v, f32::from(d) * intrinsics.depth_unit_mm));
        }
    }
    Ok((masked, valid))
}

/// Deprojects a run of masked pixels `u_start..u_start + depth.len()` on image row `row`
/// (the wire format's run-length form). Zero counts are skipped. Returns the valid count.
pub fn deproject_run(
    intrinsics: &Intrinsics,
    row: u16,
    u_start: u16,
    depth: &[u16],
    mut sink: impl FnMut([f32; 3]),
) -> Result<u32, ConfigError> {
    let end = usize::from(u_start) + depth.len();
    if row >= intrinsics.height || end > usize::from(intrinsics.width) {
        return Err(ConfigError::RowShape);
    }
    let v = f32::from(row);
    let mut valid = 0;
    for (i, &d) in depth.iter().enumerate() {
        if d == 0 {
            continue;
        }
        valid += 1;
        let u = f32::from(u_start) + i as f32;
        sink(intrinsics.deproject(u, v, f32::from(d) * intrinsics.depth_unit_mm));
    }
    Ok(valid)
}

/// D405-like intrinsics (848 x 480, 0.1 mm depth units) for the kernel's own tests.
#[cfg(test)]
pub(crate) fn test_d405() -> Intrinsics {
    Intrinsics {
        width: 848,
        height: 480,
        fx_px: 426.5,
        fy_px: 426.5,
        ppx_px: 424.25,
        ppy_px: 240.5,
        depth_unit_mm: D405_DEPTH_UNIT_MM,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn d405() -> Intrinsics {
        Intrinsics {
            width: 848,
            height: 480,
            fx_px: 426.6,
            fy_px: 426.6,
            ppx_px: 434.6,
            ppy_px: 242.0,
            depth_unit_mm: D405_DEPTH_UNIT_MM,
        }
    }

    #[test]
    fn deproject_then_project_is_identity() {
        let k = d405();
        let p = k.deproject(600.0, 100.0, 300.0);
        let uv = k.project(p).unwrap();
        assert!((uv[0] - 600.0).abs() < 1e-3 && (uv[1] - 100.0).abs() < 1e-3);
    }

    #[test]
    fn principal_point_deprojects_onto_the_axis() {
        let k = d405();
        let p = k.deproject(434.6, 242.0, 250.0);
        assert!(p[0].abs() < 1e-4 && p[1].abs() < 1e-4 && p[2] == 250.0);
    }

    #[test]
    fn row_skips_unmasked_and_zero_depth() {
        let mut k = d405();
        k.width = 4;
        let mut got = [[0.0; 3]; 4];
        let mut n = 0;
        let r = deproject_row(&k, 3, &[3000, 0, 2500, 2000], &[1, 1, 0, 255], |p| {
            got[n] = p;
            n += 1;
        });
        assert_eq!(r, Ok((3, 2)));
        assert_eq!(n, 2);
        assert_eq!(got[0][2], 300.0);
        assert_eq!(got[1][2], 200.0);
    }

    #[test]
    fn row_emits_every_masked_pixel_in_order_across_skipped_runs() {
        // Masked pixels scattered over a full-width row, with long unmasked runs between them
        // and one in the last, partial chunk: the same points, in order, as pixel by pixel.
        let k = d405();
        let w = usize::from(k.width);
        let mut mask = [0u8; 848];
        let mut depth = [0u16; 848];
        for (u, (m, d)) in mask.iter_mut().zip(depth.iter_mut()).enumerate() {
            *d = 2000 + u as u16;
            if u % 37 == 5 || (100..140).contains(&u) || u == w - 1 {
                *m = 1;
            }
        }
        depth[110] = 0;
        let mut got = [[0.0f32; 3]; 848];
        let mut n = 0;
        let r = deproject_row(&k, 7, &depth, &mask, |p| {
            got[n] = p;
            n += 1;
        })
        .unwrap();
        let mut want = 0;
        let mut masked = 0;
        for u in 0..w {
            if mask[u] == 0 {
                continue;
            }
            masked += 1;
            if depth[u] == 0 {
                continue;
            }
            let p = k.deproject(u as f32, 7.0, f32::from(depth[u]) * k.depth_unit_mm);
            assert_eq!(got[want], p, "pixel {u}");
            want += 1;
        }
        assert_eq!(r, (masked, want as u32));
        assert_eq!(n, want);
    }

    #[test]
    fn wrong_row_shape_is_an_error() {
        let mut k = d405();
        k.width = 4;
        assert_eq!(
            deproject_row(&k, 0, &[1, 2, 3], &[1, 1, 1, 1], |_| {}),
            Err(ConfigError::RowShape)
        );
        assert_eq!(
            deproject_row(&k, 480, &[1; 4], &[1; 4], |_| {}),
            Err(ConfigError::RowShape)
        );
        assert_eq!(
            deproject_run(&k, 0, 2, &[1, 2, 3], |_| {}),
            Err(ConfigError::RowShape)
        );
    }

    #[test]
    fn absurd_intrinsics_are_rejected() {
        let mut k = d405();
        k.fx_px = 0.0;
        assert_eq!(k.validate(), Err(ConfigError::FocalLength));
        let mut k = d405();
        k.fy_px = -1.0;
        assert_eq!(k.validate(), Err(ConfigError::FocalLength));
        let mut k = d405();
        k.ppx_px = f32::NAN;
        assert_eq!(k.validate(), Err(ConfigError::PrincipalPoint));
        let mut k = d405();
        k.depth_unit_mm = 0.0;
        assert_eq!(k.validate(), Err(ConfigError::DepthUnit));
        assert_eq!(d405().validate(), Ok(()));
    }
}
