//! The skin ring: the pixels of a depth frame a few millimetres outside the mouth mask, which
//! the kernel's robust mode checks the lips' facing against (`mouthpose_kernel::skin`).
//!
//! The ring is the set of unmasked pixels whose Euclidean distance (in pixels) to the nearest
//! masked pixel lies in `(inner, outer]`, the two radii converted from millimetres at the
//! masked pixels' median depth (`r_px = r_mm * fx / z`). Exact distances, computed in the mask's
//! bounding box grown by the outer radius only: per row the distance to the nearest masked
//! pixel of that row (two sweeps), then per pixel the minimum over the rows within the outer
//! radius. A 70 x 30 px mouth at 300 mm (outer radius 14 px) costs about 0.1 ms.

use mouthpose_kernel::camera::Intrinsics;

use crate::io::{DepthImage, MaskImage};

/// The ring's radii around the mask, mm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RingSpec {
    /// Pixels nearer the mask than this are left out (the mask's edge is not exact: the lip
    /// border itself, flying pixels at depth edges), mm.
    pub inner_mm: f32,
    /// Pixels farther from the mask than this are left out (the nose, the chin's curve), mm.
    pub outer_mm: f32,
    /// Only every `row_step`-th image row (rows `v` with `v % row_step == 0`) is taken: the
    /// ring holds as many pixels as the mouth, and a plane needs far fewer; 2 halves what the
    /// ring costs on the wire. 0 counts as 1.
    pub row_step: u16,
}

/// The ring the CLI uses: 2.5-10 mm outside the mask (measured, `docs/DEVELOPING.md`, sixth
/// session: 2-8 and 3-12 mm gave the same accuracy within 0.3°).
pub const DEFAULT_RING: RingSpec = RingSpec {
    inner_mm: 2.5,
    outer_mm: 10.0,
    row_step: 2,
};

/// The ring as a mask (nonzero = ring pixel, only where the depth frame has a measurement) of
/// the frame's size; all zero when the mask is empty or has no measured pixel.
pub fn ring_mask(
    depth: &DepthImage,
    mask: &MaskImage,
    intrinsics: &Intrinsics,
    spec: RingSpec,
) -> Vec<u8> {
    let (w, h) = (mask.width as usize, mask.height as usize);
    let mut ring = vec![0u8; w * h];
    if depth.data.len() != w * h || mask.data.len() != w * h || w == 0 || h == 0 {
        return ring;
    }
    let mut masked_depths: Vec<u16> = mask
        .data
        .iter()
        .zip(&depth.data)
        .filter(|(m, d)| **m != 0 && **d != 0)
        .map(|(_, d)| *d)
        .collect();
    if masked_depths.is_empty() {
        return ring;
    }
    let mid = masked_depths.len() / 2;
    let z_mm = f32::from(*masked_depths.select_nth_unstable(mid).1) * intrinsics.depth_unit_mm;
    if !z_mm.is_finite() || z_mm <= 0.0 {
        return ring;
    }
    let px_per_mm = intrinsics.fx_px / z_mm;
    let inner = (spec.inner_mm * px_per_mm).max(1.0);
    let outer = (spec.outer_mm * px_per_mm).max(inner + 1.0);
    let reach = outer.ceil() as usize;
    // The mask's bounding box, grown by the outer radius.
    let (mut u_min, mut u_max, mut v_min, mut v_max) = (w, 0, h, 0);
    for (i, _) in mask.data.iter().enumerate().filter(|(_, m)| **m != 0) {
        let (u, v) = (i % w, i / w);
        u_min = u_min.min(u);
        u_max = u_max.max(u);
        v_min = v_min.min(v);
        v_max = v_max.max(v);
    }
    let (u0, u1) = (u_min.saturating_sub(reach), (u_max + reach).min(w - 1));
    let (v0, v1) = (v_min.saturating_sub(reach), (v_max + reach).min(h - 1));
    let bw = u1 - u0 + 1;
    // Per row of the box: distance along the row to the nearest masked pixel (capped).
    let far = reach + 1;
    let mut row_dist = vec![far; bw * (v1 - v0 + 1)];
    for v in v0..=v1 {
        let out = &mut row_dist[(v - v0) * bw..(v - v0 + 1) * bw];
        let row = &mask.data[v * w + u0..v * w + u1 + 1];
        let mut d = far;
        for (o, &m) in out.iter_mut().zip(row) {
            d = if m != 0 { 0 } else { (d + 1).min(far) };
            *o = d;
        }
        let mut d = far;
        for (o, &m) in out.iter_mut().zip(row).rev() {
            d = if m != 0 { 0 } else { (d + 1).min(far) };
            *o = (*o).min(d);
        }
    }
    let (inner2, outer2) = (inner * inner, outer * outer);
    let step = usize::from(spec.row_step.max(1));
    for v in (v0..=v1).filter(|v| v % step == 0) {
        let (r0, r1) = (v.saturating_sub(reach).max(v0), (v + reach).min(v1));
        for u in u0..=u1 {
            let i = v * w + u;
            if mask.data[i] != 0 || depth.data[i] == 0 {
                continue;
            }
            let mut best = f32::INFINITY;
            for r in r0..=r1 {
                let du = row_dist[(r - v0) * bw + (u - u0)];
                if du < far {
                    let dv = r.abs_diff(v) as f32;
                    best = best.min(dv * dv + (du * du) as f32);
                }
            }
            if best > inner2 && best <= outer2 {
                ring[i] = 1;
            }
        }
    }
    ring
}

#[cfg(test)]
mod tests {
    use super::*;

    fn intrinsics(w: u16, h: u16) -> Intrinsics {
        Intrinsics {
            width: w,
            height: h,
            fx_px: 400.0,
            fy_px: 400.0,
            ppx_px: f32::from(w) / 2.0,
            ppy_px: f32::from(h) / 2.0,
            depth_unit_mm: 0.1,
        }
    }

    /// A square mask on a flat frame at 200 mm: 2 px per mm, so 2.5-10 mm is 5-20 px. Every
    /// ring pixel's distance to the mask is checked against a brute-force distance.
    #[test]
    fn the_ring_is_the_band_of_distances_around_the_mask() {
        let (w, h) = (120u32, 100u32);
        let k = intrinsics(w as u16, h as u16);
        let depth = DepthImage {
            width: w,
            height: h,
            data: vec![2000; (w * h) as usize],
        };
        let mut mask = MaskImage {
            width: w,
            height: h,
            data: vec![0; (w * h) as usize],
        };
        let inside = |u: u32, v: u32| (50..70).contains(&u) && (40..52).contains(&v);
        for v in 0..h {
            for u in 0..w {
                if inside(u, v) {
                    mask.data[(v * w + u) as usize] = 255;
                }
            }
        }
        let every_row = RingSpec {
            row_step: 1,
            ..DEFAULT_RING
        };
        let ring = ring_mask(&depth, &mask, &k, every_row);
        let mut n = 0;
        for v in 0..h {
            for u in 0..w {
                let mut d2 = f32::INFINITY;
                for (mv, mu) in (40..52).flat_map(|mv| (50..70).map(move |mu| (mv, mu))) {
                    let (du, dv) = (u as f32 - mu as f32, v as f32 - mv as f32);
                    d2 = d2.min(du * du + dv * dv);
                }
                let want = !inside(u, v) && d2 > 25.0 && d2 <= 400.0;
                assert_eq!(ring[(v * w + u) as usize] != 0, want, "({u}, {v}): d2 {d2}");
                n += usize::from(want);
            }
        }
        assert!(n > 1000, "{n}");
        // Every other row: the same pixels on the even rows, none on the odd ones.
        let halved = ring_mask(&depth, &mask, &k, DEFAULT_RING);
        for (i, (&a, &b)) in ring.iter().zip(&halved).enumerate() {
            let even = (i / w as usize) % 2 == 0;
            assert_eq!(b, if even { a } else { 0 }, "pixel {i}");
        }
        // No depth, no ring pixel; an empty mask, no ring.
        let mut holes = depth.clone();
        holes.data[(30 * w + 60) as usize] = 0;
        assert_eq!(
            ring_mask(&holes, &mask, &k, DEFAULT_RING)[(30 * w + 60) as usize],
            0
        );
        let empty = MaskImage {
            data: vec![0; (w * h) as usize],
            ..mask.clone()
        };
        assert!(ring_mask(&depth, &empty, &k, DEFAULT_RING)
            .iter()
            .all(|r| *r == 0));
    }

    /// A mask touching the frame's edges: the ring stops at them.
    #[test]
    fn a_mask_at_the_frame_edge_is_fine() {
        let (w, h) = (40u32, 30u32);
        let k = intrinsics(w as u16, h as u16);
        let depth = DepthImage {
            width: w,
            height: h,
            data: vec![2000; (w * h) as usize],
        };
        let mut mask = MaskImage {
            width: w,
            height: h,
            data: vec![0; (w * h) as usize],
        };
        mask.data[0] = 1;
        mask.data[(w * h - 1) as usize] = 1;
        let ring = ring_mask(&depth, &mask, &k, DEFAULT_RING);
        assert_eq!(ring.len(), (w * h) as usize);
        assert!(ring[(6 * w) as usize] != 0 && ring[0] == 0 && ring[(7 * w) as usize] == 0);
    }
}
