//! Stage 1 of the robust mode: find the lip/face surface among everything a mouth mask holds.
//!
//! 1. [`depth_gate`]: a coarse depth histogram splits the cloud into clusters separated by
//!    wide empty gaps; background leaking into the mask (0.5-1 m behind) is a separate cluster.
//!    The nearest cluster holding a fair share of the points is the face.
//! 2. [`ransac_plane`]: a deterministic, bounded RANSAC plane through the gated points finds
//!    the lip ring (points in front of a hypothesis count against it: [`FRONT_PENALTY`]),
//!    refined by total least squares; then the same search among the points in
//!    front of it, whose surface is taken when it holds at least 30 % of the first plane's
//!    inliers (the floor of a wide-open mouth's cavity can outnumber the lips), or 10 % when
//!    more points lie in front of the first plane than behind it and that surface faces the
//!    camera more (the first plane was a cavity wall or floor). A spoon in
//!    front is usually removed before (`components::drop_occluders`); one that touches the
//!    lips, or any occluder with down-sampling off, can win this second search: such frames
//!    are flagged `occluder` by the surface stage.

use crate::error::{Degeneracy, Error};
use crate::fit::plane::{self, Plane, PlaneFit};
use crate::geom::{cross, dot, norm, normalize, sub, towards_camera};
use crate::voxel::Voxel;

/// Depth histogram bin, mm.
const BIN_MM: f32 = 8.0;
/// Histogram bins (covers 2,048 mm beyond the nearest point; farther points share the last).
const BINS: usize = 256;
/// Consecutive empty bins that separate two clusters (48 mm: wider than a face's depth gaps,
/// narrower than the face-to-background distance).
const GAP_BINS: usize = 6;
/// A cluster holding at least this fraction of all points can be the face.
const FACE_MIN_FRACTION: f32 = 0.15;

/// The region kept as the mouth: a depth interval, then a sphere around the mouth, mm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct DepthGate {
    pub z_min_mm: f32,
    pub z_max_mm: f32,
    /// Centre of the region of interest (after [`focus`]).
    pub roi_centre_mm: [f32; 3],
    /// Radius of the region of interest (infinite before [`focus`]).
    pub roi_radius_mm: f32,
    /// Points outside the depth interval.
    pub rejected: u32,
}

impl DepthGate {
    #[inline]
    pub fn contains(&self, p: [f32; 3]) -> bool {
        p[2] >= self.z_min_mm
            && p[2] <= self.z_max_mm
            && (!self.roi_radius_mm.is_finite() || {
                let d = sub(p, self.roi_centre_mm);
                dot(d, d) <= self.roi_radius_mm * self.roi_radius_mm
            })
    }
}

/// Mean-shift window for locating the mouth on the face surface, mm.
const FOCUS_WINDOW_MM: f32 = 24.0;
/// Mean-shift iterations.
const FOCUS_ITERATIONS: usize = 10;
/// Radius of the region of interest around the mouth, mm: a mouth is at most ~60 mm wide, a
/// dilated mask adds a few mm, the cavity reaches 40 mm behind the lips.
pub(crate) const ROI_RADIUS_MM: f32 = 42.0;

/// Locates the mouth on the lip-ring plane by mean shift (a leaking mask drags skin and
/// background along, but the mouth is the densest blob), restricts the gate to a sphere around
/// it and refits the plane there. Bounded: [`FOCUS_ITERATIONS`] passes plus three refits.
pub(crate) fn focus(
    cells: &[Voxel],
    gate: &mut DepthGate,
    ring: &PlaneFit,
) -> Result<PlaneFit, Error> {
    let plane = ring.plane;
    let on_plane =
        |p: &[f32; 3]| gate.contains(*p) && plane.signed_distance_mm(*p).abs() < PLANE_BAND_MM;
    let mut centre = plane.point_mm;
    for _ in 0..FOCUS_ITERATIONS {
        let (mut sum, mut n) = ([0.0f32; 3], 0u32);
        for p in cells.iter().map(|c| c.centroid_mm()).filter(on_plane) {
            let d = sub(p, centre);
            if norm(d) <= FOCUS_WINDOW_MM {
                sum = [sum[0] + d[0], sum[1] + d[1], sum[2] + d[2]];
                n += 1;
            }
        }
        if n == 0 {
            break;
        }
        let step = [sum[0] / n as f32, sum[1] / n as f32, sum[2] / n as f32];
        centre = [
            centre[0] + step[0],
            centre[1] + step[1],
            centre[2] + step[2],
        ];
        if norm(step) < 0.05 {
            break;
        }
    }
    gate.roi_centre_mm = centre;
    gate.roi_radius_mm = ROI_RADIUS_MM;
    let g = *gate;
    let gated = || {
        cells
            .iter()
            .map(|c| c.centroid_mm())
            .filter(move |p| g.contains(*p))
    };
    let mut plane = ring.plane;
    let mut fit = None;
    for band in [PLANE_BAND_MM + 1.0, PLANE_BAND_MM, PLANE_BAND_MM] {
        let p = plane;
        let f = plane::fit_tls(gated().filter(move |q| p.signed_distance_mm(*q).abs() < band))?;
        plane = f.plane;
        fit = Some(f);
    }
    fit.ok_or(Error::Degenerate(Degeneracy::NoSurface))
}

/// Finds the face's depth interval. O(points + BINS), 512 bytes of stack.
pub(crate) fn depth_gate(cells: &[Voxel]) -> Result<DepthGate, Error> {
    let n = cells.len() as u32;
    if n == 0 {
        return Err(Error::TooFewPoints { needed: 1, got: 0 });
    }
    let z_near = cells
        .iter()
        .map(|c| c.centroid_mm()[2])
        .fold(f32::INFINITY, f32::min);
    let bin_of = |z: f32| -> usize {
        let b = (z - z_near) / BIN_MM;
        if b >= (BINS - 1) as f32 {
            BINS - 1
        } else {
            b as usize
        }
    };
    let mut hist = [0u16; BINS];
    for c in cells {
        let b = bin_of(c.centroid_mm()[2]);
        hist[b] = hist[b].saturating_add(1);
    }
    // Sparse bins (flying pixels bridging face and background) count as empty.
    let empty_max = (n / 200).max(1);
    let occupied = |b: usize| u32::from(hist[b]) > empty_max;
    let mut best: Option<(usize, usize, u32)> = None; // (first, last, count)
    let mut largest: Option<(usize, usize, u32)> = None;
    let mut b = 0;
    while b < BINS {
        if !occupied(b) {
            b += 1;
            continue;
        }
        let first = b;
        let mut last = b;
        let mut gap = 0;
        let mut count = 0u32;
        let mut k = b;
        while k < BINS && gap < GAP_BINS {
            if occupied(k) {
                last = k;
                gap = 0;
            } else {
                gap += 1;
            }
            k += 1;
        }
        for h in &hist[first..=last] {
            count += u32::from(*h);
        }
        if best.is_none() && count as f32 >= FACE_MIN_FRACTION * n as f32 {
            best = Some((first, last, count));
        }
        if largest.is_none_or(|l| count > l.2) {
            largest = Some((first, last, count));
        }
        b = last + 1;
    }
    let (first, last, count) = best
        .or(largest)
        .ok_or(Error::Degenerate(Degeneracy::NoSurface))?;
    // Take in the sparse bins right at the cluster's edges (one bin either side).
    let z_min_mm = z_near + first.saturating_sub(1) as f32 * BIN_MM;
    let z_max_mm = if last + 1 >= BINS - 1 {
        f32::INFINITY
    } else {
        z_near + (last + 2) as f32 * BIN_MM
    };
    let kept = cells.iter().filter(|c| {
        let z = c.centroid_mm()[2];
        z >= z_min_mm && z <= z_max_mm
    });
    let kept = kept.count() as u32;
    let _ = count;
    Ok(DepthGate {
        z_min_mm,
        z_max_mm,
        roi_centre_mm: [0.0; 3],
        roi_radius_mm: f32::INFINITY,
        rejected: n - kept,
    })
}

/// RANSAC hypotheses tried.
const RANSAC_ITERATIONS: u32 = 96;
/// Points scored per hypothesis at most (a fixed stride through the cloud).
const RANSAC_SCORED: usize = 384;
/// Inlier band of the RANSAC plane, mm (covers face curvature and lip protrusion).
pub(crate) const PLANE_BAND_MM: f32 = 4.5;
/// Hypotheses whose normal is more than ~76° from the line of sight are rejected (cos).
const MAX_OBLIQUE_COS: f32 = 0.25;

/// A tiny deterministic PRNG (xorshift32): same cloud, same hypotheses, same result.
struct XorShift(u32);
impl XorShift {
    fn next(&mut self) -> u32 {
        let mut x = self.0;
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        self.0 = x;
        x
    }
    fn below(&mut self, n: usize) -> usize {
        ((self.next() as u64 * n as u64) >> 32) as usize
    }
}

/// Points lying this far in front of a RANSAC plane (towards the camera) are "in front" of it,
/// mm: beyond its inlier band plus the lips' protrusion.
const FRONT_OF_PLANE_MM: f32 = PLANE_BAND_MM + 2.0;
/// A surface in front of the best plane that holds at least this fraction of the best plane's
/// inliers is the lip ring, and the best plane something behind it (mm-scale fractions of a
/// wide-open mouth's cavity can outnumber its lips).
const FRONT_SURFACE_SHARE: f32 = 0.3;
/// When more points lie well in front of the best plane than behind it, the best plane is no
/// lip ring (the ring has the cavity behind it and nothing in front but an occluder the split
/// missed): a surface in front holding this fraction of its inliers is taken if it faces the
/// camera more (see [`BURIED_MIN_FACING_GAIN`]). Seen in a mask eroded into the lips, where the
/// upper lip's inner wall is the largest plane, and in a wide-open mouth whose cavity fills the
/// opening at 350 mm (RANSAC's plane 41-77 deg from the true mouth plane).
const BURIED_FRONT_SURFACE_SHARE: f32 = 0.1;
/// ... by at least this much in the cosine of its normal to the line of sight: lips face the
/// camera, the cavity's walls and floor face across it (and a spoon the split missed may face
/// anywhere). On three development sets (seeds 4242, 2027, 31337: 336 scenes with
/// perturbations) and the held-out set this changed 7 estimates: 6 from 16-76 deg off to
/// 1.4-11 deg, one already 51 deg off to 58 deg (low quality either way); of the clean scenes
/// only the held-out wide-open mouth it was found on (31 -> 3.7 deg); none of 210 clean ones
/// of seeds 5555 and 77777.
const BURIED_MIN_FACING_GAIN: f32 = 0.1;

/// Bounded RANSAC + TLS refinement of the lip-ring plane among the gated points, then the same
/// in front of it: the lip ring is the frontmost large surface. A wide-open mouth shows a
/// cavity floor that can hold more points than the lips (the plane with most inliers is then
/// the cavity's); when the points in front of the best plane hold a surface of at least
/// [`FRONT_SURFACE_SHARE`] of its inliers, that surface is taken; when more points lie in front
/// of the best plane than behind it, one of [`BURIED_FRONT_SURFACE_SHARE`] (and at least
/// [`MIN_RANSAC_POINTS`]) that faces the camera more. Bounded: two RANSAC runs and one pass
/// counting the points either side.
pub(crate) fn ransac_plane(cells: &[Voxel], gate: &DepthGate) -> Result<PlaneFit, Error> {
    let best = ransac_plane_among(cells, gate, |_| true, MIN_RANSAC_POINTS)?;
    let plane = best.plane;
    let in_front = |p: [f32; 3]| plane.signed_distance_mm(p) > FRONT_OF_PLANE_MM;
    let (mut front, mut behind) = (0u32, 0u32);
    for p in cells.iter().map(|c| c.centroid_mm()) {
        if gate.contains(p) {
            let d = plane.signed_distance_mm(p);
            if d > FRONT_OF_PLANE_MM {
                front += 1;
            } else if d < -FRONT_OF_PLANE_MM {
                behind += 1;
            }
        }
    }
    let buried = front > behind;
    let share_of = |fraction: f32| libm::ceilf(fraction * best.count as f32) as u32;
    let share = share_of(FRONT_SURFACE_SHARE);
    // Fewer points in front than the share needed cannot hold such a surface: no search.
    let needed = if buried {
        share_of(BURIED_FRONT_SURFACE_SHARE).max(MIN_RANSAC_POINTS)
    } else {
        share
    };
    match ransac_plane_among(cells, gate, in_front, needed) {
        Ok(f) if f.count >= share => Ok(f),
        Ok(f)
            if buried
                && f.count >= needed
                && facing(&f) > facing(&best) + BURIED_MIN_FACING_GAIN =>
        {
            Ok(f)
        }
        _ => Ok(best),
    }
}

/// How squarely a fitted plane faces the camera: `|cos|` of the angle between its normal and
/// the line of sight to its centroid.
fn facing(f: &PlaneFit) -> f32 {
    let view = normalize(f.plane.point_mm).unwrap_or([0.0, 0.0, 1.0]);
    libm::fabsf(dot(f.plane.normal, view))
}

/// Fewest gated points a RANSAC plane is searched among.
const MIN_RANSAC_POINTS: u32 = 12;

/// A RANSAC hypothesis scores [`INLIER_WEIGHT`] for each scored point within its band and
/// loses [`FRONT_PENALTY`] for each one more than [`FRONT_OF_PLANE_MM`] in front of it: the
/// lip ring is the frontmost surface, with nothing in front of it but an occluder. Without the
/// penalty, a plane tilted 12-15° through one side of the lips and a tongue 7-10 mm behind the
/// other side could outscore the ring in a wide-open mouth (fresh-15 `open_none_0000` and
/// `0024`: centres 7.6 and 4.5 mm off, taken for half-open). Penalty per inlier weight, chosen
/// on the nine development sets (robust, 1 mm, given state, mean degrees clean / poor
/// segmentation / spoon, half-open and open): 0 (before) 0.776 0.672 / 1.243 1.203 / 1.889
/// 1.354; 0.5: 0.772 0.673 / 1.233 1.208 / 1.827 1.323; **0.75**: 0.769 0.674 / 1.208 1.208 /
/// 1.827 1.315; 1: one half-open mouth behind a spoon fails; 1.5 and 2: open clean 0.687.
/// No clean closed mouth moves by 0.01° (`docs/DEVELOPING.md`, sixteenth session).
const FRONT_PENALTY: i32 = 3;
/// See [`FRONT_PENALTY`].
const INLIER_WEIGHT: i32 = 4;

/// [`ransac_plane`]'s search among the gated points that `keep` accepts, of which there must
/// be at least `needed` (and [`MIN_RANSAC_POINTS`]).
fn ransac_plane_among(
    cells: &[Voxel],
    gate: &DepthGate,
    keep: impl Fn([f32; 3]) -> bool,
    needed: u32,
) -> Result<PlaneFit, Error> {
    let n = cells.len();
    let usable = |p: [f32; 3]| gate.contains(p) && keep(p);
    let gated = || {
        cells
            .iter()
            .map(|c| c.centroid_mm())
            .filter(move |p| usable(*p))
    };
    let n_gated = gated().count() as u32;
    let needed = needed.max(MIN_RANSAC_POINTS);
    if n_gated < needed {
        return Err(Error::TooFewPoints {
            needed,
            got: n_gated,
        });
    }
    let stride = (n / RANSAC_SCORED).max(1);
    let mut rng = XorShift(0x9E37_79B9 ^ n as u32);
    let mut best: Option<(i32, Plane)> = None;
    let pick = |rng: &mut XorShift| -> Option<[f32; 3]> {
        for _ in 0..16 {
            let p = cells[rng.below(n)].centroid_mm();
            if usable(p) {
                return Some(p);
            }
        }
        None
    };
    for _ in 0..RANSAC_ITERATIONS {
        let (Some(a), Some(b), Some(c)) = (pick(&mut rng), pick(&mut rng), pick(&mut rng)) else {
            continue;
        };
        let Some(nrm) = normalize(cross(sub(b, a), sub(c, a))) else {
            continue;
        };
        let centroid = [
            (a[0] + b[0] + c[0]) / 3.0,
            (a[1] + b[1] + c[1]) / 3.0,
            (a[2] + b[2] + c[2]) / 3.0,
        ];
        let nrm = towards_camera(nrm, centroid);
        let Some(view) = normalize(centroid) else {
            continue;
        };
        if -dot(nrm, view) < MAX_OBLIQUE_COS {
            continue;
        }
        let hyp = Plane {
            point_mm: a,
            normal: nrm,
        };
        // Scored on every `stride`-th cell (`FRONT_PENALTY`); given up as soon as the cells
        // left cannot lift it above the best so far (exact: the same hypothesis wins as with
        // full scoring).
        let to_beat = best.map_or(i32::MIN, |(s, _)| s + 1);
        let mut left = n.div_ceil(stride) as i32 * INLIER_WEIGHT;
        let mut score = 0i32;
        // An index loop rather than `step_by`: fewer instructions on the M4F at opt-level "s".
        let mut i = 0;
        while i < n {
            if score + left < to_beat {
                break;
            }
            left -= INLIER_WEIGHT;
            let p = cells[i].centroid_mm();
            if usable(p) {
                let d = hyp.signed_distance_mm(p);
                if d.abs() < PLANE_BAND_MM {
                    score += INLIER_WEIGHT;
                } else if d > FRONT_OF_PLANE_MM {
                    score -= FRONT_PENALTY;
                }
            }
            i += stride;
        }
        if score >= to_beat && best.is_none_or(|(s, _)| score > s) {
            best = Some((score, hyp));
        }
    }
    let (_, mut plane) = best.ok_or(Error::Degenerate(Degeneracy::NoSurface))?;
    let mut fit = None;
    for band in [PLANE_BAND_MM + 1.0, PLANE_BAND_MM, PLANE_BAND_MM] {
        let p = plane;
        let f = plane::fit_tls(gated().filter(move |q| p.signed_distance_mm(*q).abs() < band))?;
        plane = f.plane;
        fit = Some(f);
    }
    fit.ok_or(Error::Degenerate(Degeneracy::NoSurface))
}
