//! Closed mouth: locate the lip line (the groove where the lips meet) on the fitted lip
//! surface, and take the mouth centre as the middle of the groove between the corners.
//!
//! The surface residuals are binned on a grid of [`U_BINS`] x [`V_BINS`] cells of 2 mm x 1 mm
//! (u along the mouth width, v across it) around the lip points' centroid; in each u column
//! the lip line is the v cell of lowest mean residual, if it dips at least [`MIN_DIP_MM`] below
//! the cells [`DIP_SPAN`] mm either side. The columns are binned in [`U_STRIPS`] strips, one pass
//! over the cells each; one more pass finds the groove's depth at the centre. Memory:
//! `U_BINS / U_STRIPS * V_BINS * 6` bytes (2.8 KiB) of stack for the grid, `U_BINS * 12`
//! (480 B) for the groove samples and `U_BINS * 8` (320 B) for the groove pass.

use crate::fit::quadric::QuadricSurface;
use crate::geom::Frame;
use crate::voxel::Voxel;

const U_BINS: usize = 40;
/// The u columns are binned in this many strips, one pass over the cells each.
const U_STRIPS: usize = 2;
const STRIP_COLUMNS: usize = U_BINS / U_STRIPS;
const _: () = assert!(U_BINS % U_STRIPS == 0);
const V_BINS: usize = 24;
const U_BIN_MM: f32 = 2.0;
const V_BIN_MM: f32 = 1.0;
const MIN_DIP_MM: f32 = 0.35;
const DIP_SPAN: usize = 3;

/// The lip line found on a closed mouth, lip-frame coordinates (mm).
#[derive(Debug, Clone, Copy)]
pub(crate) struct LipLine {
    /// Mouth centre (u, v) and its depth `w` at the groove.
    pub centre: [f32; 3],
    /// Width between the outermost groove samples, mm.
    pub width_mm: f32,
    /// Slope dv/du of the line (the mouth's roll in the lip plane).
    pub slope: f32,
}

/// Finds the lip line; `None` when fewer than 3 columns show a groove. Never inlined: its
/// binning grid must not sit in the caller's frame while the caller traces the outer border.
#[inline(never)]
pub(crate) fn lip_line(
    cells: &[Voxel],
    is_surface: impl Fn([f32; 3]) -> bool,
    frame: &Frame,
    surface: &QuadricSurface,
    centroid: [f32; 2],
) -> Option<LipLine> {
    let u0 = centroid[0] - U_BINS as f32 * U_BIN_MM * 0.5;
    let v0 = centroid[1] - V_BINS as f32 * V_BIN_MM * 0.5;
    // Groove samples: (u, v, residual).
    let mut samples = [[0.0f32; 3]; U_BINS];
    let mut ns = 0;
    // The grid is binned a strip of columns at a time (one pass over the cells per strip),
    // which divides its stack cost by the strip count.
    for strip in 0..U_STRIPS {
        let first = strip * STRIP_COLUMNS;
        let mut sum = [[0.0f32; V_BINS]; STRIP_COLUMNS];
        let mut cnt = [[0u16; V_BINS]; STRIP_COLUMNS];
        for c in cells {
            let p = c.centroid_mm();
            if !is_surface(p) {
                continue;
            }
            let l = frame.to_local(p);
            let (fu, fv) = ((l[0] - u0) / U_BIN_MM, (l[1] - v0) / V_BIN_MM);
            if !(fu >= 0.0 && fv >= 0.0 && fu < U_BINS as f32 && fv < V_BINS as f32) {
                continue;
            }
            let (iu, iv) = (fu as usize, fv as usize);
            let Some(column) = iu.checked_sub(first).filter(|&k| k < STRIP_COLUMNS) else {
                continue;
            };
            // A full bin keeps the mean of its first 65,535 points.
            if cnt[column][iv] < u16::MAX {
                sum[column][iv] += l[2] - surface.height_mm(l[0], l[1]);
                cnt[column][iv] += 1;
            }
        }
        for column in 0..STRIP_COLUMNS {
            let mean = |iv: usize| {
                if cnt[column][iv] > 0 {
                    Some(sum[column][iv] / cnt[column][iv] as f32)
                } else {
                    None
                }
            };
            let mut best: Option<(usize, f32)> = None;
            for iv in DIP_SPAN..V_BINS - DIP_SPAN {
                if let Some(m) = mean(iv) {
                    if best.is_none_or(|(_, b)| m < b) {
                        best = Some((iv, m));
                    }
                }
            }
            let Some((iv, m)) = best else { continue };
            let (Some(lo), Some(hi)) = (mean(iv - DIP_SPAN), mean(iv + DIP_SPAN)) else {
                continue;
            };
            if lo - m >= MIN_DIP_MM && hi - m >= MIN_DIP_MM {
                samples[ns] = [
                    u0 + ((first + column) as f32 + 0.5) * U_BIN_MM,
                    v0 + (iv as f32 + 0.5) * V_BIN_MM,
                    m,
                ];
                ns += 1;
            }
        }
    }
    if ns < 3 {
        return None;
    }
    let s = &samples[..ns];
    // Line v = p + q u by least squares (centred), then one trimmed refit.
    let fit_line = |keep: &dyn Fn(&[f32; 3]) -> bool| -> Option<(f32, f32, f32)> {
        let (mut n, mut mu, mut mv) = (0.0f32, 0.0f32, 0.0f32);
        for x in s.iter().filter(|x| keep(x)) {
            n += 1.0;
            mu += x[0];
            mv += x[1];
        }
        if n < 2.0 {
            return None;
        }
        mu /= n;
        mv /= n;
        let (mut suu, mut suv) = (0.0f32, 0.0f32);
        for x in s.iter().filter(|x| keep(x)) {
            suu += (x[0] - mu) * (x[0] - mu);
            suv += (x[0] - mu) * (x[1] - mv);
        }
        let q = if suu > 1.0e-6 { suv / suu } else { 0.0 };
        Some((mv - q * mu, q, mu))
    };
    let (p, q, _) = fit_line(&|_| true)?;
    let (p, q, _) = fit_line(&|x| libm::fabsf(x[1] - (p + q * x[0])) <= 2.0).unwrap_or((p, q, 0.0));
    let on_line = |x: &&[f32; 3]| libm::fabsf(x[1] - (p + q * x[0])) <= 2.0;
    let (mut u_lo, mut u_hi) = (f32::INFINITY, f32::NEG_INFINITY);
    for x in s.iter().filter(on_line) {
        u_lo = u_lo.min(x[0]);
        u_hi = u_hi.max(x[0]);
    }
    if !(u_hi > u_lo) {
        return None;
    }
    let uc = 0.5 * (u_lo + u_hi);
    let mut vc = p + q * uc;
    // The groove near the centre (the middle half of the line): in each column, the lowest lip
    // voxel within a bin of the line; their mean residual is the groove's depth, their mean
    // offset from the line the line's position. The lips meet in a cusp and a voxel astride it
    // averages both flanks, so a bin's mean reads 0.3-0.5 mm shallow, and the line through the
    // bins' centres is quantised to them (30 clean closed dev-5 mouths: the centre's median
    // error 1.28 mm with bin means, 0.84 mm of it along the normal; 0.92 and 0.53 mm with the
    // column minima; without down-sampling, where a column holds many noisy points and the
    // minimum could read deep, 1.29 -> 0.86 mm, at 2 mm voxels 1.49 -> 1.42 mm). The bins'
    // means serve when no voxel is that close.
    let half = 0.25 * (u_hi - u_lo);
    let mut column_min = [f32::INFINITY; U_BINS];
    let mut column_offset = [0.0f32; U_BINS];
    for c in cells {
        let pt = c.centroid_mm();
        if !is_surface(pt) {
            continue;
        }
        let l = frame.to_local(pt);
        let near_line = libm::fabsf(l[1] - (p + q * l[0])) <= V_BIN_MM;
        let fu = (l[0] - u0) / U_BIN_MM;
        if !(libm::fabsf(l[0] - uc) <= half && near_line && fu >= 0.0 && fu < U_BINS as f32) {
            continue;
        }
        let k = fu as usize;
        let r = l[2] - surface.height_mm(l[0], l[1]);
        if r < column_min[k] {
            column_min[k] = r;
            column_offset[k] = l[1] - (p + q * l[0]);
        }
    }
    let (mut depth_sum, mut offset_sum, mut depth_n) = (0.0f32, 0.0f32, 0u32);
    for (m, o) in column_min.iter().zip(&column_offset) {
        if m.is_finite() {
            depth_sum += m;
            offset_sum += o;
            depth_n += 1;
        }
    }
    if depth_n > 0 {
        vc += offset_sum / depth_n as f32;
    } else {
        for x in s.iter().filter(on_line) {
            if libm::fabsf(x[0] - uc) <= half {
                depth_sum += x[2];
                depth_n += 1;
            }
        }
    }
    let groove = if depth_n > 0 {
        depth_sum / depth_n as f32
    } else {
        0.0
    };
    Some(LipLine {
        centre: [uc, vc, surface.height_mm(uc, vc) + groove],
        width_mm: u_hi - u_lo + U_BIN_MM,
        slope: q,
    })
}
