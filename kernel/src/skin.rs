//! The skin around the mouth: depth pixels in a ring just outside the mouth mask, reduced on
//! the fly to plane moments binned by depth, so that the ring is never stored.
//!
//! The lips alone do not always say where the face faces: seen from above or below, the far
//! lip's border hides behind its own crest; a spoon can cover most of the lips; an eroded mask
//! leaves a remnant too small to hold a plane. The skin just outside the mask is seen in all of
//! these. Its plane is not the mouth's (the face curves back faster below the mouth than above
//! it, the mentolabial sulcus: the plane faces 2-3° below the mouth's normal), so the robust
//! mode turns its normal up by a face prior, uses it as a check on the lips' own facing and
//! blends it into a facing that agrees with it (`robust::skin_check`).
//!
//! # Memory and time
//! [`BINS`] bins of [`BIN_MM`] of depth, each with a count and nine `f32` moments (40 bytes):
//! 480 bytes in all, inside the [`crate::pipeline::Estimator`]. Per pushed point: one
//! subtraction, a bin index and ten additions. The bins span [`SPAN_MM`] around the
//! [`SkinRing::set_origin`] point (the mouth points' mean, taken when the first ring point
//! arrives, or the mean of the points in front of it when background drags it behind the face,
//! [`BACKGROUND_BEHIND_MM`]; that first ring point itself when no mouth point came first);
//! points outside the span are counted and dropped. Moments are taken relative to that origin,
//! so `f32` sums of a few thousand points within 100 mm keep sub-micrometre means.

use crate::fit::plane::Plane;
use crate::geom::{is_finite3, sub, sym_eigen3, towards_camera};

/// Depth bins.
pub const BINS: usize = 12;
/// Depth bin width, mm.
pub const BIN_MM: f32 = 8.0;
/// The bins' total depth span around the origin, mm (half in front, half behind): 96 mm,
/// enough for the skin within [`GATE_MM`] of the lips' centre when the mouth points' mean lies
/// up to 20 mm behind it (an opening's cavity) or in front of it (a spoon).
pub const SPAN_MM: f32 = BINS as f32 * BIN_MM;
/// Bins whose middle lies within this depth of the mouth's centre make the plane, mm: the
/// skin around the lips lies within 10-15 mm of their centre's depth; background, hair and a
/// spoon beyond this are left out.
pub const GATE_MM: f32 = 25.0;
/// Mouth points behind their own mean by more than this on average are background, mm: the
/// bins are then placed round the points in front. A mask that leaks to the background (a
/// wall 0.7-1.35 m away) puts the mean 100-500 mm behind the face, outside the bins' span from
/// the skin: the ring was lost in every leaking mask of the development sets. Far from what the
/// mouth's own points do: an opening's cavity lies 15-40 mm behind the lips, and behind a spoon
/// held close to the camera the points behind the mean are the face, 15-60 mm away (a rule on
/// the points in front instead, 30 mm in front of the mean, took a spoon 45 mm in front for
/// the face). Of 483 scenes without a leak in three sets, one moved: a dilated mask at the
/// face's edge, 3.5 % background (2.02 -> 1.96°).
pub const BACKGROUND_BEHIND_MM: f32 = 100.0;
/// Fewest ring points a skin plane is fitted to.
pub const MIN_POINTS: u32 = 30;
/// The ring must go round the mouth, not be a strip along one side of it: its middle
/// covariance eigenvalue must be at least this many mm² (an RMS spread of 6.3 mm; a ring
/// around a closed mouth 45 x 12 mm has about 80).
pub const MIN_SPREAD_MM2: f32 = 40.0;
/// ... and no wider than a mouth and its surroundings: the largest eigenvalue at most this
/// many mm² (an RMS spread of 30 mm; a ring around a 60 mm wide mouth has about 600). More is
/// background leaking into the ring.
pub const MAX_SPREAD_MM2: f32 = 900.0;

/// Count and moments of the points of one bin, relative to the ring's origin.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Moments {
    count: u32,
    /// Σ d (d = p - origin), mm.
    sum: [f32; 3],
    /// Σ d dᵀ, upper triangle `xx, xy, xz, yy, yz, zz`, mm².
    sq: [f32; 6],
}

impl Moments {
    const ZERO: Moments = Moments {
        count: 0,
        sum: [0.0; 3],
        sq: [0.0; 6],
    };

    #[inline]
    fn add(&mut self, d: [f32; 3]) {
        self.count += 1;
        for i in 0..3 {
            self.sum[i] += d[i];
        }
        self.sq[0] += d[0] * d[0];
        self.sq[1] += d[0] * d[1];
        self.sq[2] += d[0] * d[2];
        self.sq[3] += d[1] * d[1];
        self.sq[4] += d[1] * d[2];
        self.sq[5] += d[2] * d[2];
    }

    fn merge(&mut self, o: &Moments) {
        self.count += o.count;
        for i in 0..3 {
            self.sum[i] += o.sum[i];
        }
        for i in 0..6 {
            self.sq[i] += o.sq[i];
        }
    }
}

/// The skin ring's plane moments for one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct SkinRing {
    origin_mm: Option<[f32; 3]>,
    bins: [Moments; BINS],
    offered: u32,
    dropped: u32,
}

/// The plane of the skin around the mouth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SkinPlane {
    /// Through the ring points' centroid, normal towards the camera.
    pub plane: Plane,
    /// Ring points it was fitted to.
    pub count: u32,
    /// Covariance eigenvalues ascending, mm² (the first is the mean squared distance from the
    /// plane).
    pub eigenvalues_mm2: [f32; 3],
}

impl Default for SkinRing {
    fn default() -> Self {
        Self::new()
    }
}

impl SkinRing {
    /// An empty ring.
    pub const fn new() -> Self {
        SkinRing {
            origin_mm: None,
            bins: [Moments::ZERO; BINS],
            offered: 0,
            dropped: 0,
        }
    }

    /// Forgets everything (a new frame).
    pub fn reset(&mut self) {
        // In place: a `*self = Self::new()` builds the 480-byte value on the stack first.
        self.origin_mm = None;
        self.bins.iter_mut().for_each(|b| *b = Moments::ZERO);
        self.offered = 0;
        self.dropped = 0;
    }

    /// Whether the bins are placed yet.
    pub fn has_origin(&self) -> bool {
        self.origin_mm.is_some()
    }

    /// Where the bins are placed (camera frame, mm); `None` before the first ring point.
    pub fn origin_mm(&self) -> Option<[f32; 3]> {
        self.origin_mm
    }

    /// Places the bins around `origin_mm` (camera frame, mm). Only the first call of a frame
    /// counts, and only with a finite origin.
    pub fn set_origin(&mut self, origin_mm: [f32; 3]) {
        if self.origin_mm.is_none() && is_finite3(origin_mm) {
            self.origin_mm = Some(origin_mm);
        }
    }

    /// Adds one ring point (camera frame, mm). Without an origin yet, the point becomes it.
    /// Non-finite points and points outside the bins' span are counted as dropped.
    pub fn push(&mut self, p_mm: [f32; 3]) {
        self.offered = self.offered.saturating_add(1);
        if !is_finite3(p_mm) {
            self.dropped = self.dropped.saturating_add(1);
            return;
        }
        self.set_origin(p_mm);
        let Some(origin) = self.origin_mm else {
            return;
        };
        let d = sub(p_mm, origin);
        // `!(x >= 0)` also rejects NaN (not possible here, but cheap to be sure of).
        let k = (d[2] + 0.5 * SPAN_MM) / BIN_MM;
        if !(k >= 0.0 && k < BINS as f32) {
            self.dropped = self.dropped.saturating_add(1);
            return;
        }
        self.bins[k as usize].add(d);
    }

    /// The middle of the bin holding the most ring points (the nearest of equals), mm (camera
    /// z); `None` while no bin holds any.
    pub fn densest_depth_mm(&self) -> Option<f32> {
        let origin = self.origin_mm?;
        let mut best: Option<(u32, usize)> = None;
        for (k, bin) in self.bins.iter().enumerate() {
            if bin.count > best.map_or(0, |b| b.0) {
                best = Some((bin.count, k));
            }
        }
        best.map(|(_, k)| origin[2] - 0.5 * SPAN_MM + (k as f32 + 0.5) * BIN_MM)
    }

    /// Ring points offered this frame.
    pub fn offered(&self) -> u32 {
        self.offered
    }

    /// Ring points dropped (non-finite, or outside the bins' span).
    pub fn dropped(&self) -> u32 {
        self.dropped
    }

    /// The total-least-squares plane of the ring points in the bins whose middle lies within
    /// [`GATE_MM`] of `depth_mm`; `None` with fewer than [`MIN_POINTS`] of them, a ring that is
    /// a strip or too wide ([`MIN_SPREAD_MM2`], [`MAX_SPREAD_MM2`]), or a degenerate covariance.
    pub fn plane_near(&self, depth_mm: f32) -> Option<SkinPlane> {
        let origin = self.origin_mm?;
        if !depth_mm.is_finite() {
            return None;
        }
        let mut m = Moments::ZERO;
        for (k, bin) in self.bins.iter().enumerate() {
            let middle = origin[2] - 0.5 * SPAN_MM + (k as f32 + 0.5) * BIN_MM;
            if libm::fabsf(middle - depth_mm) <= GATE_MM {
                m.merge(bin);
            }
        }
        if m.count < MIN_POINTS {
            return None;
        }
        let n = m.count as f32;
        let mean = [m.sum[0] / n, m.sum[1] / n, m.sum[2] / n];
        let c = |i: usize, a: usize, b: usize| m.sq[i] / n - mean[a] * mean[b];
        let cov = [
            [c(0, 0, 0), c(1, 0, 1), c(2, 0, 2)],
            [c(1, 0, 1), c(3, 1, 1), c(4, 1, 2)],
            [c(2, 0, 2), c(4, 1, 2), c(5, 2, 2)],
        ];
        let (values, vectors) = sym_eigen3(cov).ok()?;
        if !(values[1] >= MIN_SPREAD_MM2 && values[2] <= MAX_SPREAD_MM2) {
            return None;
        }
        let point = [
            origin[0] + mean[0],
            origin[1] + mean[1],
            origin[2] + mean[2],
        ];
        Some(SkinPlane {
            plane: Plane {
                point_mm: point,
                normal: towards_camera(vectors[0], point),
            },
            count: m.count,
            eigenvalues_mm2: values,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::{dot, normalize};

    /// Points of the plane through `c` with unit normal `n` (towards the camera), on an annulus
    /// of radii 12-20 mm, with a deterministic ±0.2 mm ripple.
    fn annulus(c: [f32; 3], n: [f32; 3]) -> impl Iterator<Item = [f32; 3]> {
        let t = normalize(if n[0].abs() < 0.9 {
            [0.0, n[2], -n[1]]
        } else {
            [n[2], 0.0, -n[0]]
        })
        .unwrap();
        let b = [
            n[1] * t[2] - n[2] * t[1],
            n[2] * t[0] - n[0] * t[2],
            n[0] * t[1] - n[1] * t[0],
        ];
        (0..400).map(move |i| {
            let a = i as f32 * 0.137;
            let r = 12.0 + (i % 9) as f32;
            let w = 0.2 * libm::sinf(i as f32 * 1.7);
            let (ca, sa) = (libm::cosf(a), libm::sinf(a));
            [
                c[0] + r * (ca * t[0] + sa * b[0]) + w * n[0],
                c[1] + r * (ca * t[1] + sa * b[1]) + w * n[1],
                c[2] + r * (ca * t[2] + sa * b[2]) + w * n[2],
            ]
        })
    }

    #[test]
    fn a_tilted_ring_far_away_gives_its_plane() {
        let n = normalize([0.3, -0.2, -0.9]).unwrap();
        let c = [40.0, -25.0, 310.0];
        let mut ring = SkinRing::new();
        ring.set_origin([38.0, -20.0, 318.0]);
        annulus(c, n).for_each(|p| ring.push(p));
        let s = ring.plane_near(312.0).expect("a plane");
        assert_eq!(s.count, 400);
        assert!(dot(s.plane.normal, n) > 0.9999, "{s:?}");
        assert!(s.plane.signed_distance_mm(c).abs() < 0.05, "{s:?}");
    }

    /// The densest bin is the skin's, wherever the mouth points put the origin, and the plane
    /// round it is the skin's; a sparser patch 40 mm in front (a spoon's rim the host's trim
    /// kept) does not move it.
    #[test]
    fn the_densest_bin_is_the_skins() {
        let n = normalize([0.1, 0.2, -0.97]).unwrap();
        let mut ring = SkinRing::new();
        assert_eq!(ring.densest_depth_mm(), None);
        ring.set_origin([0.0, 0.0, 285.0]);
        assert_eq!(ring.densest_depth_mm(), None, "bins placed, but empty");
        annulus([5.0, 0.0, 305.0], n).for_each(|p| ring.push(p));
        annulus([5.0, 0.0, 265.0], [0.0, 0.0, -1.0])
            .step_by(4)
            .for_each(|p| ring.push(p));
        let z = ring.densest_depth_mm().expect("a bin");
        assert!((z - 305.0).abs() <= BIN_MM, "{z}");
        let s = ring.plane_near(z).expect("a plane");
        assert_eq!(s.count, 400);
        assert!(dot(s.plane.normal, n) > 0.9999, "{s:?}");
    }

    #[test]
    fn background_beyond_the_gate_is_left_out() {
        let n = [0.0, 0.0, -1.0];
        let mut ring = SkinRing::new();
        ring.set_origin([0.0, 0.0, 300.0]);
        annulus([0.0, 0.0, 300.0], n).for_each(|p| ring.push(p));
        // A wall 44 mm behind, tilted 45 degrees (330-358 mm deep): partly inside the bins'
        // span (which ends at 348 mm), all of it outside the gate.
        let wall = normalize([0.7, 0.0, -0.7]).unwrap();
        annulus([0.0, 0.0, 344.0], wall).for_each(|p| ring.push(p));
        // Far background, beyond the span: dropped.
        annulus([0.0, 0.0, 900.0], n).for_each(|p| ring.push(p));
        assert_eq!(ring.offered(), 1200);
        assert!((401..800).contains(&ring.dropped()), "{}", ring.dropped());
        let s = ring.plane_near(300.0).expect("a plane");
        assert_eq!(s.count, 400);
        assert!(dot(s.plane.normal, n) > 0.9999, "{s:?}");
    }

    #[test]
    fn too_few_points_a_strip_or_bad_input_give_no_plane() {
        let mut ring = SkinRing::new();
        assert!(ring.plane_near(300.0).is_none());
        ring.push([f32::NAN, 0.0, 300.0]);
        assert!(!ring.has_origin());
        for i in 0..(MIN_POINTS - 1) {
            ring.push([i as f32, 0.0, 300.0]);
        }
        assert!(ring.plane_near(300.0).is_none());
        assert!(ring.plane_near(f32::NAN).is_none());
        // A straight strip 1 mm wide: many points, no plane.
        let mut strip = SkinRing::new();
        for i in 0..200 {
            strip.push([i as f32 * 0.2, (i % 2) as f32, 300.0]);
        }
        assert!(strip.plane_near(300.0).is_none());
        // The origin is the first finite point and does not move.
        let mut r = SkinRing::new();
        r.push([0.0, 0.0, 300.0]);
        r.set_origin([0.0, 0.0, 500.0]);
        r.push([0.0, 0.0, 500.0]);
        assert_eq!(r.dropped(), 1);
        r.reset();
        assert_eq!((r.offered(), r.dropped(), r.has_origin()), (0, 0, false));
    }
}
