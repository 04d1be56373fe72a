//! The skin ring: the pixels of a depth frame a few millimetres outside the mouth mask, which
//! the kernel's robust mode checks the lips' facing against and blends into it
//! (`mouthpose_kernel::skin`).
//!
//! The ring is the set of unmasked pixels whose Euclidean distance (in pixels) to the nearest
//! masked pixel lies in `(inner, outer]`, the two radii converted from millimetres at the
//! masked pixels' median depth (`r_px = r_mm * fx / z`). Exact distances, computed in the mask's
//! bounding box grown by the outer radius only, in O(pixels of the box) and row-major passes
//! only: per pixel the distance along its column to the nearest masked pixel (a sweep down and
//! one up), then per output row the lower envelope of the columns' parabolas (Felzenszwalb and
//! Huttenlocher's distance transform).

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
    let w = mask.width as usize;
    let mut ring = vec![0u8; w * mask.height as usize];
    for (v, a, b) in ring_runs(depth, mask, intrinsics, spec) {
        ring[v * w + a..v * w + b].fill(1);
    }
    ring
}

/// The ring as runs `(row, start, end)` of pixels `start..end`, row by row (what
/// [`ring_mask`] marks, without a frame-sized buffer).
pub fn ring_runs(
    depth: &DepthImage,
    mask: &MaskImage,
    intrinsics: &Intrinsics,
    spec: RingSpec,
) -> Vec<(usize, usize, usize)> {
    let (w, h) = (mask.width as usize, mask.height as usize);
    let mut ring = Vec::new();
    if depth.data.len() != w * h || mask.data.len() != w * h || w == 0 || h == 0 {
        return ring;
    }
    // The masked pixels' depths and bounding box, from the mask's runs (zero bytes skipped 16
    // at a time, as the kernel is fed).
    let mut masked_depths: Vec<u16> = Vec::new();
    let (mut u_min, mut u_max, mut v_min, mut v_max) = (w, 0, h, 0);
    crate::run::masked_runs(&mask.data, w, |v, a, b| {
        u_min = u_min.min(a);
        u_max = u_max.max(b - 1);
        v_min = v_min.min(v);
        v_max = v_max.max(v);
        masked_depths.extend(depth.data[v * w + a..v * w + b].iter().filter(|d| **d != 0));
    });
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
    let (u0, u1) = (u_min.saturating_sub(reach), (u_max + reach).min(w - 1));
    let (v0, v1) = (v_min.saturating_sub(reach), (v_max + reach).min(h - 1));
    let (bw, bh) = (u1 - u0 + 1, v1 - v0 + 1);
    // Per pixel of the box: the distance along its column to the nearest masked pixel (capped
    // at `far`), in two row-major sweeps (down, then up).
    let far = (reach + 1) as u32;
    let mut col_dist = vec![far; bw * bh];
    for r in 0..bh {
        let row = &mask.data[(v0 + r) * w + u0..(v0 + r) * w + u1 + 1];
        let (above, here) = col_dist.split_at_mut(r * bw);
        let above = above.get(above.len().saturating_sub(bw)..).unwrap_or(&[]);
        for (u, (o, &m)) in here[..bw].iter_mut().zip(row).enumerate() {
            *o = if m != 0 {
                0
            } else {
                above.get(u).map_or(far, |a| (a + 1).min(far))
            };
        }
    }
    for r in (0..bh.saturating_sub(1)).rev() {
        let (here, below) = col_dist.split_at_mut((r + 1) * bw);
        let here = &mut here[r * bw..];
        for (o, b) in here.iter_mut().zip(&below[..bw]) {
            *o = (*o).min(b + 1);
        }
    }
    // Per output row: the exact squared distance, the minimum over the columns of (column
    // offset² + column distance²), by the lower envelope of parabolas (Felzenszwalb and
    // Huttenlocher): O(columns) per row.
    let (inner2, outer2) = (inner * inner, outer * outer);
    let step = usize::from(spec.row_step.max(1));
    // Columns with no masked pixel within reach lie beyond the ring: a large finite value.
    let beyond = 4.0 * (far * far) as f32 + 4.0 * (bw * bw) as f32;
    let (mut f, mut d) = (vec![0.0f32; bw], vec![0.0f32; bw]);
    let (mut hull, mut bounds) = (vec![0usize; bw], vec![0.0f32; bw + 1]);
    for r in (0..bh).filter(|r| (v0 + r) % step == 0) {
        let cd = &col_dist[r * bw..(r + 1) * bw];
        for (fu, &c) in f.iter_mut().zip(cd) {
            *fu = if c < far { (c * c) as f32 } else { beyond };
        }
        lower_envelope(&f, &mut d, &mut hull, &mut bounds);
        let i0 = (v0 + r) * w + u0;
        let (mrow, drow) = (&mask.data[i0..i0 + bw], &depth.data[i0..i0 + bw]);
        let mut start = None;
        for (u, &d2) in d.iter().enumerate() {
            let inside = d2 > inner2 && d2 <= outer2 && mrow[u] == 0 && drow[u] != 0;
            match (inside, start) {
                (true, None) => start = Some(u),
                (false, Some(a)) => {
                    ring.push((v0 + r, u0 + a, u0 + u));
                    start = None;
                }
                _ => {}
            }
        }
        if let Some(a) = start {
            ring.push((v0 + r, u0 + a, u0 + bw));
        }
    }
    ring
}

/// `d[q] = min over p of ((q - p)² + f[p])`, exactly, in O(n) (the lower envelope of the
/// parabolas rooted at each `p`; Felzenszwalb and Huttenlocher, "Distance transforms of
/// sampled functions", 2012). `hull` and `bounds` are work space of `f.len()` and
/// `f.len() + 1`.
fn lower_envelope(f: &[f32], d: &mut [f32], hull: &mut [usize], bounds: &mut [f32]) {
    let n = f.len();
    if n == 0 {
        return;
    }
    let sq = |q: usize| (q * q) as f32;
    let mut k = 0;
    hull[0] = 0;
    bounds[0] = f32::NEG_INFINITY;
    bounds[1] = f32::INFINITY;
    for q in 1..n {
        // Drop the parabolas the new one hides; `bounds[0]` is -inf, so `k` stops at 0.
        let s = loop {
            let p = hull[k];
            let s = ((f[q] + sq(q)) - (f[p] + sq(p))) / (2.0 * (q - p) as f32);
            if s > bounds[k] {
                break s;
            }
            k -= 1;
        };
        k += 1;
        hull[k] = q;
        bounds[k] = s;
        bounds[k + 1] = f32::INFINITY;
    }
    let mut k = 0;
    for (q, dq) in d.iter_mut().enumerate() {
        while bounds[k + 1] < q as f32 {
            k += 1;
        }
        let p = hull[k];
        *dq = sq(q.abs_diff(p)) + f[p];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A flat frame `w` x `h` at 200 mm (fx = 400 px: 2 px per mm, so the default ring is the
    /// band 5-20 px from the mask) whose mask holds the pixels `inside` accepts.
    fn flat_frame(
        w: u32,
        h: u32,
        inside: impl Fn(u32, u32) -> bool,
    ) -> (Intrinsics, DepthImage, MaskImage) {
        let k = Intrinsics {
            width: w as u16,
            height: h as u16,
            fx_px: 400.0,
            fy_px: 400.0,
            ppx_px: w as f32 / 2.0,
            ppy_px: h as f32 / 2.0,
            depth_unit_mm: 0.1,
        };
        let depth = DepthImage {
            width: w,
            height: h,
            data: vec![2000; (w * h) as usize],
        };
        let mask = MaskImage {
            width: w,
            height: h,
            data: (0..w * h).map(|i| u8::from(inside(i % w, i / w))).collect(),
        };
        (k, depth, mask)
    }

    const EVERY_ROW: RingSpec = RingSpec {
        row_step: 1,
        ..DEFAULT_RING
    };

    /// Checks every pixel of `ring` against a brute-force distance to the mask: in the ring
    /// exactly when unmasked and 5 px < distance <= 20 px. Returns the ring's size.
    fn assert_exact_band(mask: &MaskImage, ring: &[u8]) -> usize {
        let w = mask.width;
        let masked: Vec<(f32, f32)> = (0..mask.data.len() as u32)
            .filter(|i| mask.data[*i as usize] != 0)
            .map(|i| ((i % w) as f32, (i / w) as f32))
            .collect();
        let mut n = 0;
        for (i, (&r, &m)) in ring.iter().zip(&mask.data).enumerate() {
            let (u, v) = ((i as u32 % w) as f32, (i as u32 / w) as f32);
            let d2 = masked
                .iter()
                .map(|(mu, mv)| (u - mu).powi(2) + (v - mv).powi(2))
                .fold(f32::INFINITY, f32::min);
            let want = m == 0 && d2 > 25.0 && d2 <= 400.0;
            assert_eq!(r != 0, want, "({u}, {v}): d2 {d2}");
            n += usize::from(want);
        }
        n
    }

    /// A rectangular mask: the exact band; every other row with the default spec; no ring
    /// pixel without depth; no ring without a mask.
    #[test]
    fn the_ring_is_the_band_of_distances_around_the_mask() {
        let (w, h) = (120u32, 100u32);
        let (k, depth, mask) =
            flat_frame(w, h, |u, v| (50..70).contains(&u) && (40..52).contains(&v));
        let ring = ring_mask(&depth, &mask, &k, EVERY_ROW);
        let n = assert_exact_band(&mask, &ring);
        assert!(n > 1000, "{n}");
        // Every other row: the same pixels on the even rows, none on the odd ones.
        let halved = ring_mask(&depth, &mask, &k, DEFAULT_RING);
        for (i, (&a, &b)) in ring.iter().zip(&halved).enumerate() {
            let even = (i / w as usize) % 2 == 0;
            assert_eq!(b, if even { a } else { 0 }, "pixel {i}");
        }
        // The runs are the mask's.
        let mut from_runs = vec![0u8; ring.len()];
        for (v, a, b) in ring_runs(&depth, &mask, &k, EVERY_ROW) {
            from_runs[v * w as usize + a..v * w as usize + b].fill(1);
        }
        assert_eq!(from_runs, ring);
        let mut holes = depth.clone();
        holes.data[(30 * w + 60) as usize] = 0;
        assert_eq!(
            ring_mask(&holes, &mask, &k, EVERY_ROW)[(30 * w + 60) as usize],
            0
        );
        let (_, _, empty) = flat_frame(w, h, |_, _| false);
        assert!(ring_mask(&depth, &empty, &k, DEFAULT_RING)
            .iter()
            .all(|r| *r == 0));
    }

    /// An irregular mask (an ellipse with a notch, and a small blob): the exact band.
    #[test]
    fn an_irregular_mask_gets_the_exact_band() {
        let (k, depth, mask) = flat_frame(90, 70, |u, v| {
            let (x, y) = (u as f32 - 40.0, v as f32 - 35.0);
            let ellipse = (x / 18.0).powi(2) + (y / 7.0).powi(2) <= 1.0 && !(x > 5.0 && y < 0.0);
            let blob = (u as f32 - 75.0).powi(2) + (v as f32 - 20.0).powi(2) <= 9.0;
            ellipse || blob
        });
        let ring = ring_mask(&depth, &mask, &k, EVERY_ROW);
        assert!(assert_exact_band(&mask, &ring) > 1000);
    }

    /// A mask touching the frame's edges: the ring stops at them.
    #[test]
    fn a_mask_at_the_frame_edge_is_fine() {
        let (w, h) = (40u32, 30u32);
        let (k, depth, mask) =
            flat_frame(w, h, |u, v| (u, v) == (0, 0) || (u, v) == (w - 1, h - 1));
        let ring = ring_mask(&depth, &mask, &k, DEFAULT_RING);
        assert_eq!(ring.len(), (w * h) as usize);
        assert!(ring[(6 * w) as usize] != 0 && ring[0] == 0 && ring[(7 * w) as usize] == 0);
    }
}
