//! The skin ring: the pixels of a depth frame a few millimetres outside the mouth mask, which
//! the kernel's robust mode checks the lips' facing against and blends into it
//! (`mouthpose_kernel::skin`).
//!
//! The ring is the set of unmasked pixels whose Euclidean distance (in pixels) to the nearest
//! masked pixel lies in `(inner, outer]`, the two radii converted from millimetres at the
//! face's depth in the mask ([`face_depth_mm`], `r_px = r_mm * fx / z`). Exact distances,
//! computed in the mask's bounding box grown by the outer radius only, in O(pixels of the
//! box) and row-major passes only: per pixel the distance along its column to the nearest
//! masked pixel (a sweep down and one up), then per output row the lower envelope of the
//! columns' parabolas (Felzenszwalb and Huttenlocher's distance transform).
//!
//! A mask that leaks (a strip of face from the mouth out to the background, a segmenter's
//! common failure) would give a ring along both sides of the strip, over the chin or the cheek,
//! whose plane is 7-10° off the mouth's. Where more than [`LEAK_MIN_FRACTION`] of the masked
//! pixels lie [`LEAK_BEHIND_MM`] or more behind the face's depth, the ring is kept only
//! within [`LEAK_RING_REACH_MM`] plus the ring's outer radius of the mouth's place in the image
//! ([`leak_centre_px`]). Measured (tenth session, `docs/DEVELOPING.md`): on 57 leaking masks of
//! three sets the robust mode's mean error went 12.95 -> 6.19° (closed), 8.39 -> 3.58
//! (half-open) and 3.87 -> 2.33 (open); no other mask's ring changed.
//!
//! What the band holds is not all skin: a face seen from above puts the underside of the nose
//! into the band over the upper lip, a spoon lies in it, the chin rolls away below it. The
//! ring pixels farther than [`RingSpec::plane_max_mm`] (4 mm) from the ring's own plane
//! (fitted to the rest, [`PLANE_PASSES`] times) are left out ([`keep_near_plane`]). The first
//! of those fits starts from the plane the most ring pixels lie near ([`consensus_plane`]), not
//! from a least-squares plane through them all: that one lies between the skin and whatever
//! else is in the band (a spoon, a far cheek curving away), and the trim then kept the wrong
//! part. Measured (twelfth session, 1,350 development scenes): behind a spoon 3.96 -> 3.67°
//! (closed), 3.24 -> 2.95 (half-open), 1.79 -> 1.81 (open); clean scenes within 0.005°.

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
    /// Pixels farther than this from the ring's own plane are left out (the nose, a spoon,
    /// the chin's roll); 0 keeps them all, mm.
    pub plane_max_mm: f32,
    /// The first of those plane fits takes the pixels within this of the ring's consensus
    /// plane ([`consensus_plane`]); 0 takes every pixel within [`RING_DEPTH_GATE_MM`] of the
    /// ring's median depth (a least-squares start), mm.
    pub consensus_mm: f32,
}

/// The ring the CLI uses: 2.5-10 mm outside the mask (measured, `docs/DEVELOPING.md`, sixth
/// session: 2-8 and 3-12 mm gave the same accuracy within 0.3°; eleventh session, with the
/// skin's face prior and the plane limit: 2.5-10 mm is still the best within 0.07°), pixels
/// within 4 mm of the ring's plane. The plane limit on the 1,440 development scenes (eleventh
/// session; robust, 1 mm, given state; mean degrees closed / half-open / open, clean, then
/// poor segmentation, then behind a spoon):
///
/// | limit | clean | poor segmentation | spoon |
/// | --- | --- | --- | --- |
/// | none | 1.61 / 1.24 / 1.11 | 2.35 / 1.67 / 1.84 | 8.61 / 4.50 / 3.27 |
/// | 12 mm | 1.40 / 1.24 / 1.11 | 2.21 / 1.56 / 1.80 | 4.70 / 3.28 / 2.15 |
/// | 8 mm | 1.24 / 1.19 / 1.10 | 2.09 / 1.52 / 1.76 | 4.47 / 3.10 / 2.09 |
/// | 5 mm | 1.21 / 1.16 / 1.08 | 2.03 / 1.59 / 1.71 | 4.25 / 3.04 / 1.96 |
/// | **4 mm** | 1.19 / 1.12 / 1.07 | 1.96 / 1.60 / 1.69 | 4.60 / 3.24 / 1.79 |
/// | 3 mm | 1.28 / 1.10 / 1.04 | 2.08 / 1.70 / 1.67 | 5.43 / 3.73 / 1.72 |
/// | 2 mm | 1.71 / 1.27 / 1.04 | 2.58 / 1.95 / 1.71 | 8.85 / 4.52 / 1.96 |
///
/// 4 mm is the best on clean scenes and for open mouths behind a spoon (whose target is 2°);
/// below 3 mm the skin's own curvature over the band is cut. Trimming only what lies in
/// front of the plane (8 mm) is within 0.06° of trimming both sides. (That table has the
/// least-squares start; the ring now starts from its consensus plane, [`CONSENSUS_BAND_MM`].)
pub const DEFAULT_RING: RingSpec = RingSpec {
    inner_mm: 2.5,
    outer_mm: 10.0,
    row_step: 2,
    plane_max_mm: 4.0,
    consensus_mm: CONSENSUS_BAND_MM,
};

/// Ring pixels more than this in front of or behind the ring's median depth are left out
/// before its plane is fitted (the background past the face's edge), mm.
pub const RING_DEPTH_GATE_MM: f32 = 40.0;

/// At most about this many of the ring's pixels (every `n / PLANE_FIT_POINTS`-th) are fitted
/// in each pass; all are tested against the plane. A ring this large fixes a plane far better
/// than the skin is flat, and a 50,000-pixel mask has a 34,000-pixel ring (its fits cost 0.8 ms
/// a frame before the limit).
pub const PLANE_FIT_POINTS: usize = 2048;

/// How many times the ring's plane is fitted to the pixels near the last one
/// ([`RingSpec::plane_max_mm`]); the first fit takes the pixels near the consensus plane
/// ([`RingSpec::consensus_mm`]).
pub const PLANE_PASSES: usize = 3;

/// Planes through three ring pixels tried for the consensus start of [`keep_near_plane`]
/// (a fixed pseudo-random sequence: the same frame always gives the same ring). On the
/// development scenes (1,350 of nine sets, `docs/DEVELOPING.md`, twelfth session) 32, 64 and
/// 256 planes gave the same means within 0.01°.
pub const CONSENSUS_PLANES: usize = 64;
/// At most about this many of the ring's pixels (every `n / CONSENSUS_POINTS`-th) are drawn
/// from and scored by [`consensus_plane`]: the start need only be near the skin, the plane
/// fits after it take up to [`PLANE_FIT_POINTS`].
pub const CONSENSUS_POINTS: usize = 512;
/// The consensus plane's reach, mm: a ring pixel `d` from a plane supports it by
/// `max(0, 1 - (d / reach)²)` (MSAC's truncated quadratic, so that a plane slanted through
/// the skin and a spoon alike scores less than the skin's own). Wide enough for the whole band
/// of curved skin (it curves 5-8 mm back over the ring), so that the start is the face's
/// surface and not a patch of it; a spoon in front or the nose 10-20 mm off supports it half
/// as much as skin on it, or not at all.
/// Measured with 64 planes on the development scenes (robust, 1 mm, given state; mean degrees
/// closed / half-open / open, clean and behind a spoon), against the least-squares start
/// through every ring pixel (clean 1.195 / 1.123 / 1.061, spoon 3.96 / 3.24 / 1.79):
///
/// | reach | clean | spoon |
/// | --- | --- | --- |
/// | 6 mm | 1.312 / 1.216 / 1.060 | 3.70 / 2.98 / 1.80 |
/// | 8 mm | 1.238 / 1.159 / 1.061 | 3.67 / 2.91 / 1.81 |
/// | 10 mm | 1.212 / 1.140 / 1.061 | 3.67 / 2.91 / 1.81 |
/// | **14 mm** | 1.199 / 1.128 / 1.061 | 3.67 / 2.95 / 1.81 |
///
/// A count of the pixels within 10 mm instead (plain RANSAC) gave 1.195 / 1.127 / 1.061 and
/// 3.73 / 2.95 / 1.82, but a plane slanted through a spoon and the skin can hold more pixels
/// within a fixed band than the skin's own.
pub const CONSENSUS_BAND_MM: f32 = 14.0;
/// Three pixels whose triangle has less than half this area (mm², the cross product's norm)
/// are too nearly in a line to give a plane.
const CONSENSUS_MIN_CROSS_MM2: f32 = 20.0;
/// A consensus plane seen at a grazing angle (its normal farther than the kernel's
/// `Quality::OBLIQUE_MIN_RAD`, 70°, from the line of sight to its point) is no face: such a
/// plane cuts the ring across, through the skin and a spoon alike.
const CONSENSUS_MIN_FACING_COS: f32 = 0.342;

/// A mask leaks when more than this fraction of its measured pixels lie [`LEAK_BEHIND_MM`] or
/// more behind the face's depth ([`face_depth_mm`]). Of the 149 leaking masks of the tenth
/// session's sets 142 have 5-50 % there (the other 7 reach no background that far); of 661 clean,
/// eroded, dilated and spoon masks the most is 3.5 % (a dilated mask at the face's edge).
pub const LEAK_MIN_FRACTION: f32 = 0.05;
/// How far behind the face's depth a masked pixel is background, mm (an
/// opening's cavity lies 15-40 mm behind the lips, a wall 0.4-1 m behind the face).
pub const LEAK_BEHIND_MM: f32 = 150.0;
/// The window of the mean shift that finds the mouth in a leaking mask, radius in mm.
pub const LEAK_WINDOW_MM: f32 = 20.0;
/// Mean-shift steps (each one pass over the masked pixels).
pub const LEAK_MEAN_SHIFT_STEPS: usize = 8;
/// In a leaking mask, ring pixels farther than this plus the ring's outer radius from the
/// mouth's place are left out, mm. Measured on the 47 leaking masks of leak-10a
/// (`docs/DEVELOPING.md`; mean degrees, closed / half-open / open): 20 mm 5.5 / 4.1 / 2.6,
/// 25 mm 6.1 / 4.2 / 2.8, 15 mm (with a 15 mm window) 5.6 / 4.1 / 2.9; without a reach 16.1 /
/// 6.6 / 3.2 (the ring lost: the kernel's bins sat behind the face) or 11.9 / 8.4 / 5.8 (the
/// bins placed round the face, the ring along the whole strip).
pub const LEAK_RING_REACH_MM: f32 = 20.0;

/// The share of a mask's measured pixels nearer than which its face lies: the near end of the
/// depths, not their median, is on the face even when a leak has put more than half the mask on
/// the background. A spoon in the mask lies in front of the face, but within about 50 mm of it,
/// and a pixel in front of the face is rare (flying pixels lie between it and the background).
pub const FACE_NEAR_FRACTION: f32 = 0.1;

/// The depth of the face in a mask, mm: the median of the masked depths (`depths`, in the
/// frame's units of `depth_unit_mm`; reordered) that lie less than [`LEAK_BEHIND_MM`] behind
/// the [`FACE_NEAR_FRACTION`] nearest. The ring's radii in pixels and the leak test are taken at
/// this depth. For a mask on the face alone it is the median (within 3 mm on the 1,995 scenes
/// of the development, held-out and fresh sets without a leak); of their 165 leaking masks it
/// moved 3 whose leak covered more than half the mask (background 850-1,300 mm, face 240-350),
/// whose median had placed the face on the background: the leak was not seen and the ring's
/// radii were 2.5-4 times too small (held-out `open_poor_seg_0006`: the skin plane 7.6° off).
/// NaN when `depths` is empty.
pub fn face_depth_mm(depths: &mut [u16], depth_unit_mm: f32) -> f32 {
    if depths.is_empty() {
        return f32::NAN;
    }
    let near_at = ((depths.len() as f32 * FACE_NEAR_FRACTION) as usize).min(depths.len() - 1);
    let near_mm = f32::from(*depths.select_nth_unstable(near_at).1) * depth_unit_mm;
    // The face's depths to the front (an unstable partition in place; the nearest tenth's own
    // depth is among them, so there is at least one), then their median.
    let mut n_face = 0;
    for i in 0..depths.len() {
        if f32::from(depths[i]) * depth_unit_mm < near_mm + LEAK_BEHIND_MM {
            depths.swap(n_face, i);
            n_face += 1;
        }
    }
    let face = &mut depths[..n_face];
    let mid = face.len() / 2;
    f32::from(*face.select_nth_unstable(mid).1) * depth_unit_mm
}

/// Where the mouth lies in the image when the mask leaks to the background, pixel
/// coordinates `[u, v]`; `None` when it does not leak ([`LEAK_MIN_FRACTION`]). `z_mm` is the
/// face's depth ([`face_depth_mm`]). The mask's face part (masked, not [`LEAK_BEHIND_MM`] behind
/// `z_mm`) pixel farthest from the background part's centroid is the far end of the mask from
/// where it reached the background: the mouth, or its far corner. [`LEAK_MEAN_SHIFT_STEPS`]
/// steps of a mean shift over the face part (window [`LEAK_WINDOW_MM`]) move it into the
/// mouth, not far enough to enter the strip.
pub fn leak_centre_px(
    depth: &DepthImage,
    mask: &MaskImage,
    intrinsics: &Intrinsics,
    z_mm: f32,
) -> Option<[f32; 2]> {
    let w = mask.width as usize;
    let far_units = (z_mm + LEAK_BEHIND_MM) / intrinsics.depth_unit_mm;
    // First the test alone (most masks do not leak: no buffer for them), then the two parts.
    let (mut masked, mut measured, mut far) = (0usize, 0usize, 0usize);
    crate::run::masked_runs(&mask.data, w, |v, a, b| {
        masked += b - a;
        for &d in &depth.data[v * w + a..v * w + b] {
            measured += usize::from(d != 0);
            far += usize::from(f32::from(d) > far_units);
        }
    });
    if (far as f32) <= LEAK_MIN_FRACTION * measured as f32 {
        return None;
    }
    let (mut far_u, mut far_v) = (0.0f64, 0.0f64);
    let mut face: Vec<[f32; 2]> = Vec::with_capacity(masked - far);
    crate::run::masked_runs(&mask.data, w, |v, a, b| {
        for (u, &d) in (a..b).zip(&depth.data[v * w + a..v * w + b]) {
            if f32::from(d) > far_units {
                far_u += u as f64;
                far_v += v as f64;
            } else {
                face.push([u as f32, v as f32]);
            }
        }
    });
    let background = [(far_u / far as f64) as f32, (far_v / far as f64) as f32];
    let d2 = |p: [f32; 2], q: [f32; 2]| (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2);
    let mut centre = *face
        .iter()
        .fold(None, |best: Option<&[f32; 2]>, p| match best {
            Some(b) if d2(*b, background) >= d2(*p, background) => Some(b),
            _ => Some(p),
        })?;
    let window2 = (LEAK_WINDOW_MM * intrinsics.fx_px / z_mm).powi(2);
    for _ in 0..LEAK_MEAN_SHIFT_STEPS {
        let (mut su, mut sv, mut n) = (0.0f64, 0.0f64, 0usize);
        for p in face.iter().filter(|p| d2(**p, centre) <= window2) {
            su += f64::from(p[0]);
            sv += f64::from(p[1]);
            n += 1;
        }
        if n == 0 {
            break;
        }
        centre = [(su / n as f64) as f32, (sv / n as f64) as f32];
    }
    Some(centre)
}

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
    let band = band_runs(depth, mask, intrinsics, spec);
    if spec.plane_max_mm > 0.0 {
        keep_near_plane(
            band,
            depth,
            intrinsics,
            spec.plane_max_mm,
            spec.consensus_mm,
        )
    } else {
        band
    }
}

/// `runs` without the pixels farther than `max_mm` from the plane of the rest: of the pixels
/// within [`RING_DEPTH_GATE_MM`] of the runs' median depth, those within `consensus_mm` of
/// their [`consensus_plane`] (all of them when `consensus_mm` is 0), then their
/// total-least-squares plane fitted [`PLANE_PASSES`] times (to at most about
/// [`PLANE_FIT_POINTS`] of them), each time to the pixels within `max_mm` of the last plane.
/// `runs` unchanged when they hold too few pixels for a plane (the kernel then finds no skin
/// plane either, or a strip).
pub fn keep_near_plane(
    runs: Vec<(usize, usize, usize)>,
    depth: &DepthImage,
    intrinsics: &Intrinsics,
    max_mm: f32,
    consensus_mm: f32,
) -> Vec<(usize, usize, usize)> {
    let w = depth.width as usize;
    let k = intrinsics;
    // Every pixel of the runs, deprojected as the kernel does (Eq. 1), in run order.
    let points: Vec<[f32; 3]> = runs
        .iter()
        .flat_map(|&(v, a, b)| (a..b).map(move |u| (v, u)))
        .map(|(v, u)| {
            let z_mm = f32::from(depth.data[v * w + u]) * k.depth_unit_mm;
            k.deproject(u as f32, v as f32, z_mm)
        })
        .collect();
    if points.len() < 3 {
        return runs;
    }
    let mut depths: Vec<f32> = points.iter().map(|p| p[2]).collect();
    let mid = depths.len() / 2;
    let median_mm = *depths.select_nth_unstable_by(mid, f32::total_cmp).1;
    let in_gate = |p: &[f32; 3]| (p[2] - median_mm).abs() < RING_DEPTH_GATE_MM;
    let mut keep: Vec<bool> = points.iter().map(in_gate).collect();
    let stride = points.len().div_ceil(PLANE_FIT_POINTS);
    if consensus_mm > 0.0 {
        let sample: Vec<[f32; 3]> = points
            .iter()
            .zip(&keep)
            .step_by(points.len().div_ceil(CONSENSUS_POINTS))
            .filter(|(_, k)| **k)
            .map(|(p, _)| *p)
            .collect();
        if let Some(start) = consensus_plane(&sample, consensus_mm) {
            for (p, k) in points.iter().zip(keep.iter_mut()) {
                *k = in_gate(p) && start.signed_distance_mm(*p).abs() <= consensus_mm;
            }
        }
    }
    for _ in 0..PLANE_PASSES {
        let kept = points
            .iter()
            .zip(&keep)
            .step_by(stride)
            .filter(|(_, k)| **k)
            .map(|(p, _)| *p);
        let Ok(fit) = mouthpose_kernel::fit::plane::fit_tls(kept) else {
            return runs;
        };
        for (p, k) in points.iter().zip(keep.iter_mut()) {
            *k = in_gate(p) && fit.plane.signed_distance_mm(*p).abs() <= max_mm;
        }
    }
    // The kept pixels as runs again, split where a pixel was left out.
    let mut out = Vec::with_capacity(runs.len());
    let mut flags = keep.iter();
    for (v, a, b) in runs {
        let mut start = None;
        for u in a..b {
            match (flags.next().copied().unwrap_or(false), start) {
                (true, None) => start = Some(u),
                (false, Some(s)) => {
                    out.push((v, s, u));
                    start = None;
                }
                _ => {}
            }
        }
        if let Some(s) = start {
            out.push((v, s, b));
        }
    }
    out
}

/// Of [`CONSENSUS_PLANES`] planes through three of `points` (camera frame, mm; drawn by a
/// fixed xorshift sequence), the one `points` support most within `band_mm` (each by
/// `max(0, 1 - (d / band_mm)²)` at a distance `d`; the first one on a tie; the ring's
/// [`CONSENSUS_BAND_MM`]); planes of three points nearly in a line
/// ([`CONSENSUS_MIN_CROSS_MM2`]) or seen at a grazing angle ([`CONSENSUS_MIN_FACING_COS`])
/// are not tried. `None` when no plane was tried.
/// `CONSENSUS_PLANES * points.len()` distance tests.
pub fn consensus_plane(
    points: &[[f32; 3]],
    band_mm: f32,
) -> Option<mouthpose_kernel::fit::plane::Plane> {
    use mouthpose_kernel::fit::plane::Plane;
    use mouthpose_kernel::geom::{cross, dot, norm, scale, sub};
    if points.len() < 3 || band_mm.is_nan() || band_mm <= 0.0 {
        return None;
    }
    let mut state = 0x9E37_79B9u32;
    let mut draw = || {
        state ^= state << 13;
        state ^= state >> 17;
        state ^= state << 5;
        points[state as usize % points.len()]
    };
    let mut best: Option<(f32, Plane)> = None;
    for _ in 0..CONSENSUS_PLANES {
        let (a, b, c) = (draw(), draw(), draw());
        let n = cross(sub(b, a), sub(c, a));
        let len = norm(n);
        if !len.is_finite() || len <= CONSENSUS_MIN_CROSS_MM2 {
            continue;
        }
        let plane = Plane {
            point_mm: a,
            normal: scale(n, 1.0 / len),
        };
        if dot(plane.normal, a).abs() <= CONSENSUS_MIN_FACING_COS * norm(a) {
            continue;
        }
        let support: f32 = points
            .iter()
            .map(|p| {
                let d = plane.signed_distance_mm(*p) / band_mm;
                (1.0 - d * d).max(0.0)
            })
            .sum();
        if best.as_ref().is_none_or(|(s, _)| support > *s) {
            best = Some((support, plane));
        }
    }
    best.map(|(_, plane)| plane)
}

/// The band of [`ring_runs`] before [`keep_near_plane`]: every unmasked, measured pixel in
/// `(inner, outer]` of the mask (near the mouth when the mask leaks).
fn band_runs(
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
    let z_mm = face_depth_mm(&mut masked_depths, intrinsics.depth_unit_mm);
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
    // A leaking mask: only the ring near the mouth.
    let near = leak_centre_px(depth, mask, intrinsics, z_mm).map(|c| {
        let r = LEAK_RING_REACH_MM * px_per_mm + outer;
        (c, r * r)
    });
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
            let near_mouth = near.is_none_or(|(c, r2)| {
                let (du, dv) = ((u0 + u) as f32 - c[0], (v0 + r) as f32 - c[1]);
                du * du + dv * dv <= r2
            });
            let inside = near_mouth && d2 > inner2 && d2 <= outer2 && mrow[u] == 0 && drow[u] != 0;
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

    /// A tilted face with a nose in front of the band and a wall behind it: both are left out,
    /// every other band pixel is kept; a ring too small for a plane is kept whole.
    #[test]
    fn ring_pixels_off_the_rings_plane_are_left_out() {
        let (w, h) = (120u32, 100u32);
        let (k, mut depth, mask) =
            flat_frame(w, h, |u, v| (50..70).contains(&u) && (40..52).contains(&v));
        // A face tilted 17° up and down (0.3 mm deeper per row), with a nose 15 mm in front
        // of it in the band above the mask and a patch of wall 60 mm behind it to the right.
        let nose = |u: u32, v: u32| (55..65).contains(&u) && (30..34).contains(&v);
        let wall = |u: u32, v: u32| (72..80).contains(&u) && (40..52).contains(&v);
        for v in 0..h {
            for u in 0..w {
                let z_mm = 200.0 + 0.3 * (v as f32 - 46.0) - if nose(u, v) { 15.0 } else { 0.0 }
                    + if wall(u, v) { 60.0 } else { 0.0 };
                depth.data[(v * w + u) as usize] = (z_mm * 10.0).round() as u16;
            }
        }
        let band = ring_mask(
            &depth,
            &mask,
            &k,
            RingSpec {
                plane_max_mm: 0.0,
                ..EVERY_ROW
            },
        );
        let n_band = assert_exact_band(&mask, &band);
        let ring = ring_mask(&depth, &mask, &k, EVERY_ROW);
        let (mut n_nose, mut n_wall) = (0, 0);
        for (i, (&b, &r)) in band.iter().zip(&ring).enumerate() {
            let (u, v) = (i as u32 % w, i as u32 / w);
            if nose(u, v) || wall(u, v) {
                n_nose += usize::from(nose(u, v) && b != 0);
                n_wall += usize::from(wall(u, v) && b != 0);
                assert_eq!(r, 0, "pixel ({u}, {v}) off the plane was kept");
            } else {
                assert_eq!(r, b, "pixel ({u}, {v}) on the plane");
            }
        }
        assert!(
            n_nose >= 30 && n_wall >= 30,
            "{n_nose} {n_wall} of {n_band}"
        );
        // A ring too small for a plane is kept whole.
        assert_eq!(
            keep_near_plane(vec![(10, 5, 7)], &depth, &k, 8.0, CONSENSUS_BAND_MM),
            vec![(10, 5, 7)]
        );
    }

    /// The consensus plane is the one most points lie near, and the same on every call.
    #[test]
    fn the_consensus_plane_is_the_larger_surface_and_repeatable() {
        // Over 60 x 40 mm, 600 points on z = 300 + 0.2 x and, mixed in among them, 400 on a
        // parallel sheet 20 mm in front.
        let points: Vec<[f32; 3]> = (0..1000)
            .map(|i| {
                let (x, y) = (1.5 * (i % 40) as f32 - 30.0, 1.6 * (i / 40) as f32 - 20.0);
                let front = if i % 5 < 2 { 20.0 } else { 0.0 };
                [x, y, 300.0 + 0.2 * x - front]
            })
            .collect();
        let plane = consensus_plane(&points, CONSENSUS_BAND_MM).expect("a plane");
        assert_eq!(consensus_plane(&points, CONSENSUS_BAND_MM), Some(plane));
        let n = plane.normal;
        let want = [0.2f32, 0.0, -1.0];
        let cos = (n[0] * want[0] + n[2] * want[2]).abs() / (0.04f32 + 1.0).sqrt();
        assert!(cos > 0.9995, "normal {n:?}");
        assert!(
            plane.signed_distance_mm([0.0, 0.0, 300.0]).abs() < 1.0,
            "{plane:?}"
        );
        assert_eq!(consensus_plane(&points[..2], CONSENSUS_BAND_MM), None);
        // Points in a line span no plane.
        let line: Vec<[f32; 3]> = (0..50).map(|i| [i as f32, 0.0, 300.0]).collect();
        assert_eq!(consensus_plane(&line, CONSENSUS_BAND_MM), None);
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

    /// A mouth (an ellipse 80 x 28 px at (80, 100), 200 mm away: 2 px per mm) whose mask leaks
    /// along a 10 px strip to the right, onto a wall 1 m away from u = 200 on, ending in a blob
    /// of radius 12 px.
    fn leaking_frame(wall_from_u: u32) -> (Intrinsics, DepthImage, MaskImage) {
        leaking_frame_with_blob(wall_from_u, 12.0)
    }

    /// [`leaking_frame`] with a blob of radius `blob_radius_px`.
    fn leaking_frame_with_blob(
        wall_from_u: u32,
        blob_radius_px: f32,
    ) -> (Intrinsics, DepthImage, MaskImage) {
        let in_mouth = |u: u32, v: u32| {
            ((u as f32 - 80.0) / 40.0).powi(2) + ((v as f32 - 100.0) / 14.0).powi(2) <= 1.0
        };
        let in_strip = |u: u32, v: u32| (80..240).contains(&u) && (95..105).contains(&v);
        let in_blob = |u: u32, v: u32| {
            (u as f32 - 240.0).powi(2) + (v as f32 - 100.0).powi(2) <= blob_radius_px.powi(2)
        };
        let (k, mut depth, mask) = flat_frame(300, 200, |u, v| {
            in_mouth(u, v) || in_strip(u, v) || in_blob(u, v)
        });
        for (i, d) in depth.data.iter_mut().enumerate() {
            let (u, v) = (i as u32 % 300, i as u32 / 300);
            if mask.data[i] != 0 && u >= wall_from_u && !in_mouth(u, v) {
                *d = 10_000;
            }
        }
        (k, depth, mask)
    }

    /// In a leaking mask the ring is only the part near the mouth: none along the strip's far
    /// part, the mouth's far corner still in it.
    #[test]
    fn a_leaking_mask_keeps_the_ring_near_the_mouth() {
        let (k, depth, mask) = leaking_frame(200);
        assert_ring_near_the_mouth(&k, &depth, &mask);
    }

    /// A leak that puts most of the mask on the wall (a blob 80 px across: 60 % of the mask) is
    /// seen, and the ring's radii are taken at the face's depth, not the wall's: the same ring
    /// near the mouth. With the masked pixels' median depth (1 m) the leak went unseen and the
    /// ring was a fifth as wide, along the whole strip.
    #[test]
    fn a_leak_onto_most_of_the_mask_is_seen() {
        let (k, depth, mask) = leaking_frame_with_blob(200, 40.0);
        let mut masked: Vec<u16> = mask
            .data
            .iter()
            .zip(&depth.data)
            .filter(|(m, d)| **m != 0 && **d != 0)
            .map(|(_, d)| *d)
            .collect();
        let wall = masked.iter().filter(|d| **d == 10_000).count();
        assert!(2 * wall > masked.len(), "{wall} of {}", masked.len());
        assert_eq!(face_depth_mm(&mut masked, k.depth_unit_mm), 200.0);
        assert_ring_near_the_mouth(&k, &depth, &mask);
    }

    /// The face's depth: the median of the depths near the nearest tenth, NaN for none.
    #[test]
    fn the_face_depth_is_the_near_part_of_the_mask() {
        // 0.1 mm units: 30 % at 300 mm (of which a third 20 mm behind), 70 % at 1.2 m.
        let mut depths: Vec<u16> = [3_000u16; 20]
            .into_iter()
            .chain([3_200; 10])
            .chain([12_000; 70])
            .collect();
        assert_eq!(face_depth_mm(&mut depths, 0.1), 300.0);
        let mut face_only = vec![3_200u16, 3_000, 3_100];
        assert_eq!(face_depth_mm(&mut face_only, 0.1), 310.0);
        assert!(face_depth_mm(&mut [], 0.1).is_nan());
    }

    /// The ring of a mouth at (80, 100) leaking to the right ([`leaking_frame`]) is near the
    /// mouth only.
    fn assert_ring_near_the_mouth(k: &Intrinsics, depth: &DepthImage, mask: &MaskImage) {
        let c = leak_centre_px(depth, mask, k, 200.0).expect("a leak");
        assert!(
            ((c[0] - 80.0) / 40.0).powi(2) + ((c[1] - 100.0) / 14.0).powi(2) <= 1.0,
            "the mouth's place {c:?} is not in the mouth"
        );
        let reach_px = LEAK_RING_REACH_MM * 2.0 + DEFAULT_RING.outer_mm * 2.0;
        let ring = ring_mask(depth, mask, k, EVERY_ROW);
        let mut far_corner = 0;
        for (i, _) in ring.iter().enumerate().filter(|(_, r)| **r != 0) {
            let (u, v) = ((i % 300) as f32, (i / 300) as f32);
            let d = ((u - c[0]).powi(2) + (v - c[1]).powi(2)).sqrt();
            assert!(
                d <= reach_px + 1e-3,
                "ring pixel ({u}, {v}) {d} px from the mouth"
            );
            assert!(u < 170.0, "ring along the strip at ({u}, {v})");
            far_corner += usize::from(u < 40.0);
        }
        assert!(far_corner > 50, "{far_corner}");
        // The same mask on a face without the wall (no leak) has its ring along the strip.
        let (k2, flat, _) = flat_frame(300, 200, |_, _| false);
        let plain = ring_mask(&flat, mask, &k2, EVERY_ROW);
        assert!((0..200).any(|v| plain[v * 300 + 200] != 0));
        assert!((0..200).all(|v| ring[v * 300 + 200] == 0));
    }

    /// Background under the leak fraction is no leak: the ring is the whole band.
    #[test]
    fn a_few_background_pixels_are_no_leak() {
        // The wall only under the blob's far edge: about 1 % of the mask.
        let (k, depth, mask) = leaking_frame(250);
        let far = mask
            .data
            .iter()
            .zip(&depth.data)
            .filter(|(m, d)| **m != 0 && **d == 10_000)
            .count();
        let masked = mask.data.iter().filter(|m| **m != 0).count();
        assert!(
            far > 0 && (far as f32) < LEAK_MIN_FRACTION * masked as f32,
            "{far} of {masked}"
        );
        assert_eq!(leak_centre_px(&depth, &mask, &k, 200.0), None);
        let ring = ring_mask(&depth, &mask, &k, EVERY_ROW);
        assert!(assert_exact_band(&mask, &ring) > 3000);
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
