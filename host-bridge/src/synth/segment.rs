//! The "segmenter": the mouth mask and its poor-segmentation perturbations.
//!
//! The nominal mask covers the lips **and** the opening: the image region inside the projected
//! outer lip (vermilion) border, traced at 64 points per lip, with the outline jittered by a
//! smooth random offset of 0.3-1.0 px amplitude plus a -0.5..+0.5 px bias (a network's outline
//! is neither exact nor smooth), and restricted to pixels that see the face or the spoon. A
//! spoon's bowl and food pixels are added (the segmenter takes the spoon for mouth); its handle
//! is in the mask only where it crosses the mouth region.
//!
//! Poor segmentation ([`PoorSeg`]), one mode per scene:
//! - **erode** by a disk of radius 2-5 px;
//! - **dilate** by a disk of radius 3-8 px;
//! - **leak**: a strip 6-30 px wide (its width wobbling by +-25 %) from the mouth centre in
//!   one of the directions down, down-left, down-right, left, right (+-15 degrees), until it
//!   has covered `N` background pixels, then a blob (disk of 0.6-1.2 strip widths) at its end.
//!   `N` = 0.8-2.5 x the lip pixels' area in mm² (about the number of 1 mm voxels the lips
//!   occupy), so after 1 mm voxel down-sampling the background (one voxel per pixel at
//!   0.7-1.35 m) is comparable to or outnumbers the lips.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::face::{sym, uni, FaceModel};
use super::render::{Camera, Frame, Pose};
use super::{PoorSeg, Surface};

/// Mask value for mouth pixels.
pub const MASK_ON: u8 = 255;

/// What the poor segmentation did.
#[derive(Debug, Clone, PartialEq)]
pub struct PoorSegInfo {
    /// The mode applied (never [`PoorSeg::Any`]).
    pub mode: PoorSeg,
    /// Disk radius (erode/dilate) or strip width (leak), pixels.
    pub size_px: f64,
    /// Masked pixels on the background (leak), pixels.
    pub background_px: usize,
    /// Leak direction in the image, degrees (0 = +u, 90 = +v, i.e. down).
    pub direction_deg: Option<f64>,
}

/// Fills the polygon `poly` (pixel coordinates) into `mask` (even-odd rule; a pixel is in when
/// its centre is).
fn fill_polygon(mask: &mut [u8], width: usize, height: usize, poly: &[[f64; 2]]) {
    let vmin = poly
        .iter()
        .map(|p| p[1])
        .fold(f64::MAX, f64::min)
        .ceil()
        .max(0.0) as usize;
    let vmax = poly
        .iter()
        .map(|p| p[1])
        .fold(f64::MIN, f64::max)
        .floor()
        .min(height as f64 - 1.0);
    if vmax < 0.0 {
        return;
    }
    let mut xs = Vec::new();
    for v in vmin..=vmax as usize {
        let y = v as f64;
        xs.clear();
        for k in 0..poly.len() {
            let (a, b) = (poly[k], poly[(k + 1) % poly.len()]);
            if (a[1] <= y) != (b[1] <= y) {
                xs.push(a[0] + (y - a[1]) / (b[1] - a[1]) * (b[0] - a[0]));
            }
        }
        xs.sort_by(f64::total_cmp);
        for pair in xs.chunks_exact(2) {
            let u0 = pair[0].ceil().max(0.0);
            let u1 = pair[1].floor().min(width as f64 - 1.0);
            if u1 < u0 {
                continue;
            }
            for u in u0 as usize..=u1 as usize {
                mask[v * width + u] = MASK_ON;
            }
        }
    }
}

/// The nominal segmenter output (see the module docs).
pub fn nominal_mask(
    camera: &Camera,
    pose: &Pose,
    face: &FaceModel,
    frame: &Frame,
    rng: &mut ChaCha8Rng,
) -> Vec<u8> {
    let (w, h) = (camera.width, camera.height);
    let mut mask = vec![0u8; w * h];
    let border = face.outer_border(64);
    let mut poly: Vec<[f64; 2]> = border
        .iter()
        .filter_map(|&q| camera.project(pose.to_camera(q)))
        .collect();
    if poly.len() == border.len() {
        let n = poly.len() as f64;
        let c = poly
            .iter()
            .fold([0.0, 0.0], |a, p| [a[0] + p[0] / n, a[1] + p[1] / n]);
        let amp = uni(rng, 0.3, 1.0);
        let bias = sym(rng, 0.5);
        let k1 = f64::from(rng.random_range(2..6u8));
        let k2 = f64::from(rng.random_range(6..12u8));
        let (ph1, ph2) = (
            uni(rng, 0.0, std::f64::consts::TAU),
            uni(rng, 0.0, std::f64::consts::TAU),
        );
        for (k, p) in poly.iter_mut().enumerate() {
            let s = std::f64::consts::TAU * k as f64 / n;
            let off = bias + amp * (0.6 * (k1 * s + ph1).sin() + 0.4 * (k2 * s + ph2).sin());
            let (dx, dy) = (p[0] - c[0], p[1] - c[1]);
            let r = dx.hypot(dy).max(1e-9);
            p[0] += dx / r * off;
            p[1] += dy / r * off;
        }
        fill_polygon(&mut mask, w, h, &poly);
    }
    for (m, s) in mask.iter_mut().zip(&frame.surface) {
        if *m != 0 && matches!(s, Surface::Background | Surface::Nothing) {
            *m = 0;
        }
        if matches!(s, Surface::SpoonBowl | Surface::Food) {
            *m = MASK_ON;
        }
    }
    mask
}

/// Bounding box `[u0, u1, v0, v1]` (exclusive ends) of the nonzero pixels grown by `margin`.
fn bbox(mask: &[u8], w: usize, h: usize, margin: usize) -> Option<[usize; 4]> {
    let (mut u0, mut u1, mut v0, mut v1) = (usize::MAX, 0, usize::MAX, 0);
    for (i, &m) in mask.iter().enumerate() {
        if m != 0 {
            let (u, v) = (i % w, i / w);
            u0 = u0.min(u);
            u1 = u1.max(u + 1);
            v0 = v0.min(v);
            v1 = v1.max(v + 1);
        }
    }
    (u0 != usize::MAX).then(|| {
        [
            u0.saturating_sub(margin),
            (u1 + margin).min(w),
            v0.saturating_sub(margin),
            (v1 + margin).min(h),
        ]
    })
}

/// Dilates (`grow`) or erodes the mask by a disk of `radius` pixels.
pub fn morph_disk(mask: &[u8], w: usize, h: usize, radius: usize, grow: bool) -> Vec<u8> {
    let Some([u0, u1, v0, v1]) = bbox(mask, w, h, radius + 1) else {
        return mask.to_vec();
    };
    let bw = u1 - u0;
    // Row prefix sums over the box.
    let mut prefix = vec![0u32; (v1 - v0) * (bw + 1)];
    for v in v0..v1 {
        let row = &mut prefix[(v - v0) * (bw + 1)..(v - v0 + 1) * (bw + 1)];
        for u in u0..u1 {
            row[u - u0 + 1] = row[u - u0] + u32::from(mask[v * w + u] != 0);
        }
    }
    let r = radius as i64;
    let half_widths: Vec<i64> = (-r..=r)
        .map(|dy| (((r * r - dy * dy) as f64).sqrt()).floor() as i64)
        .collect();
    let mut out = if grow {
        mask.to_vec()
    } else {
        vec![0u8; w * h]
    };
    for v in v0..v1 {
        for u in u0..u1 {
            let mut any = false;
            let mut all = true;
            for (k, dy) in (-r..=r).enumerate() {
                let vv = v as i64 + dy;
                let hw = half_widths[k];
                let (a, b) = (u as i64 - hw, u as i64 + hw);
                let window = (b - a + 1) as u32;
                let count = if vv < v0 as i64 || vv >= v1 as i64 {
                    0
                } else {
                    let row = &prefix[(vv as usize - v0) * (bw + 1)..];
                    let lo = (a.max(u0 as i64) - u0 as i64) as usize;
                    let hi = ((b + 1).min(u1 as i64) - u0 as i64) as usize;
                    if hi > lo {
                        row[hi] - row[lo]
                    } else {
                        0
                    }
                };
                any |= count > 0;
                all &= count == window;
                if (grow && any) || (!grow && !all) {
                    break;
                }
            }
            let on = if grow { any } else { all };
            out[v * w + u] = if on { MASK_ON } else { 0 };
        }
    }
    out
}

/// Applies poor segmentation `mode` to `mask` and says what it did.
pub fn apply_poor_seg(
    mask: &mut Vec<u8>,
    mode: PoorSeg,
    camera: &Camera,
    pose: &Pose,
    frame: &Frame,
    rng: &mut ChaCha8Rng,
) -> PoorSegInfo {
    let mode = match mode {
        PoorSeg::Any => [PoorSeg::Erode, PoorSeg::Dilate, PoorSeg::Leak][rng.random_range(0..3)],
        m => m,
    };
    let (w, h) = (camera.width, camera.height);
    match mode {
        PoorSeg::Erode | PoorSeg::Any => {
            let r = rng.random_range(2..=5usize);
            *mask = morph_disk(mask, w, h, r, false);
            PoorSegInfo {
                mode: PoorSeg::Erode,
                size_px: r as f64,
                background_px: 0,
                direction_deg: None,
            }
        }
        PoorSeg::Dilate => {
            let r = rng.random_range(3..=8usize);
            *mask = morph_disk(mask, w, h, r, true);
            let background_px = count_background(mask, frame);
            PoorSegInfo {
                mode,
                size_px: r as f64,
                background_px,
                direction_deg: None,
            }
        }
        PoorSeg::Leak => leak(mask, camera, pose, frame, rng),
    }
}

fn count_background(mask: &[u8], frame: &Frame) -> usize {
    mask.iter()
        .zip(&frame.surface)
        .filter(|(m, s)| **m != 0 && **s == Surface::Background)
        .count()
}

/// The leak (see the module docs).
fn leak(
    mask: &mut [u8],
    camera: &Camera,
    pose: &Pose,
    frame: &Frame,
    rng: &mut ChaCha8Rng,
) -> PoorSegInfo {
    let (w, h) = (camera.width, camera.height);
    let lip_px = mask
        .iter()
        .zip(&frame.surface)
        .filter(|(m, s)| **m != 0 && **s == Surface::Lip)
        .count();
    let z = pose.centre_mm[2];
    let px_area_mm2 = (z / camera.fx) * (z / camera.fy);
    let target = ((lip_px as f64 * px_area_mm2 * uni(rng, 0.8, 2.5)).round() as usize).max(150);
    let c = camera
        .project(pose.centre_mm)
        .unwrap_or([w as f64 / 2.0, h as f64 / 2.0]);
    let mouth_rows = bbox(mask, w, h, 0).map_or(20.0, |b| (b[3] - b[2]) as f64);
    let width_px = (uni(rng, 0.3, 0.7) * mouth_rows).clamp(6.0, 30.0);
    let wobble_phase = uni(rng, 0.0, std::f64::consts::TAU);
    let blob = uni(rng, 0.6, 1.2);

    // Candidate directions in random order; the first that reaches the target (else the one
    // that got most) is kept.
    let mut dirs = [90.0, 135.0, 45.0, 180.0, 0.0];
    for i in (1..dirs.len()).rev() {
        let j = rng.random_range(0..=i);
        dirs.swap(i, j);
    }
    let jitter: Vec<f64> = dirs.iter().map(|_| sym(rng, 15.0)).collect();
    let mut best: Option<(Vec<u8>, usize, f64)> = None;
    for (dir, jit) in dirs.iter().zip(&jitter) {
        let angle = (dir + jit).to_radians();
        let mut trial = mask.to_vec();
        let bg = paint_strip(
            &mut trial,
            frame,
            c,
            angle,
            width_px,
            wobble_phase,
            blob,
            target,
        );
        let better = best.as_ref().is_none_or(|b| bg > b.1);
        if better {
            best = Some((trial, bg, dir + jit));
        }
        if bg >= target {
            break;
        }
    }
    let (trial, _, angle_deg) = best.expect("at least one direction");
    mask.copy_from_slice(&trial);
    PoorSegInfo {
        mode: PoorSeg::Leak,
        size_px: width_px,
        background_px: count_background(mask, frame),
        direction_deg: Some(angle_deg),
    }
}

/// Paints a strip from `c` along `angle` until `target` background pixels are covered (or the
/// image ends), then a blob; returns the number of background pixels covered.
#[allow(clippy::too_many_arguments)]
fn paint_strip(
    mask: &mut [u8],
    frame: &Frame,
    c: [f64; 2],
    angle: f64,
    width_px: f64,
    phase: f64,
    blob: f64,
    target: usize,
) -> usize {
    let (w, h) = (frame.width, frame.height);
    let (dx, dy) = (angle.cos(), angle.sin());
    let (px, py) = (-dy, dx);
    let mut bg = 0usize;
    let set = |mask: &mut [u8], u: f64, v: f64, bg: &mut usize| {
        let (ui, vi) = (u.round(), v.round());
        if ui < 0.0 || vi < 0.0 || ui >= w as f64 || vi >= h as f64 {
            return;
        }
        let i = vi as usize * w + ui as usize;
        if mask[i] == 0 {
            mask[i] = MASK_ON;
            if frame.surface[i] == Surface::Background {
                *bg += 1;
            }
        }
    };
    let mut s = 0.0;
    let mut end = c;
    loop {
        let (u, v) = (c[0] + s * dx, c[1] + s * dy);
        if u < -1.0 || v < -1.0 || u > w as f64 || v > h as f64 || bg >= target {
            break;
        }
        end = [u, v];
        let half = 0.5 * width_px * (1.0 + 0.25 * (s / 17.0 + phase).sin());
        let mut o = -half;
        while o <= half {
            set(mask, u + o * px, v + o * py, &mut bg);
            o += 0.5;
        }
        s += 0.5;
    }
    let r = blob * width_px;
    let mut oy = -r;
    while oy <= r {
        let mut ox = -r;
        while ox <= r {
            if ox * ox + oy * oy <= r * r {
                set(mask, end[0] + ox, end[1] + oy, &mut bg);
            }
            ox += 0.5;
        }
        oy += 0.5;
    }
    bg
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn disk_morphology_grows_and_shrinks_a_square() {
        let (w, h) = (40, 30);
        let mut mask = vec![0u8; w * h];
        for v in 10..20 {
            for u in 10..30 {
                mask[v * w + u] = MASK_ON;
            }
        }
        let count = |m: &[u8]| m.iter().filter(|&&x| x != 0).count();
        let grown = morph_disk(&mask, w, h, 3, true);
        let shrunk = morph_disk(&mask, w, h, 3, false);
        assert_eq!(count(&mask), 200);
        assert_eq!(count(&shrunk), 14 * 4);
        // The grown square: 26 x 16 minus the rounded corners.
        assert!(count(&grown) > 26 * 16 - 4 * 9 && count(&grown) < 26 * 16);
        assert_eq!(grown[10 * w + 7], MASK_ON);
        assert_eq!(grown[10 * w + 6], 0);
        // Erosion then dilation stays within the original.
        let opened = morph_disk(&shrunk, w, h, 3, true);
        assert!(opened.iter().zip(&mask).all(|(o, m)| *o == 0 || *m != 0));
    }

    #[test]
    fn polygon_fill_counts_pixel_centres() {
        let (w, h) = (20, 20);
        let mut mask = vec![0u8; w * h];
        fill_polygon(
            &mut mask,
            w,
            h,
            &[[2.5, 2.5], [12.5, 2.5], [12.5, 7.5], [2.5, 7.5]],
        );
        assert_eq!(mask.iter().filter(|&&x| x != 0).count(), 10 * 5);
    }
}
