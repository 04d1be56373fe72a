//! Lip contour tracing: the inner contour of an opening, or the outer border of the lips.
//!
//! Around a centre estimate, the plane of the lip ring is divided into [`BINS`] angular sectors
//! (in the coordinates of the current ellipse estimate, so that sectors are spread evenly along
//! an elongated opening). Three passes over the cloud (two for the outer border, which has no
//! crest), per sector:
//! 1. the innermost (outermost) lip point;
//! 2. the sector's crest: the highest lip point within [`CREST_WINDOW_MM`] of it;
//! 3. the contour point: the innermost lip point no more than [`CREST_DROP_MM`] below the
//!    crest ([`LOWER_CREST_DROP_MM`] on the fuller lower lip); for the outer border the
//!    outermost point, the mask's edge on the skin. Inside an opening this is the top of the
//!    inner lip wall, however much of the wall an oblique view shows, so every sector finds
//!    the same feature.
//!
//! A sector where an occluder (a spoon: points in front of the lip surface) reaches further in
//! than the lips is left out, so a hidden arc is missing rather than wrong.
//!
//! Memory: `BINS * 40` bytes of stack (~ 2.5 KiB).

use crate::fit::quadric::QuadricSurface;
use crate::geom::Frame;
use crate::voxel::Voxel;

/// Angular sectors around the opening.
pub(crate) const BINS: usize = 64;
/// Radial window, from the innermost lip point, in which a sector's crest is looked for, mm.
const CREST_WINDOW_MM: f32 = 5.0;
/// Contour points lie at most this far below their sector's crest on the upper lip, mm (the
/// inner wall of the lips falls steeply beyond it; the rounded lip edge lies 1-2 mm below the
/// crest).
const CREST_DROP_MM: f32 = 2.5;
/// The same on the lower lip, mm. The lower lip is the fuller one (anatomically, and in the
/// generator: its crest stands 1.1-4.5 mm above its inner edge, the upper's 0.6-2.0 mm): with
/// the upper lip's drop its contour stopped on the lip's rising flank, 0.7 mm in front of and
/// 0.4 mm outside the true edge on average, and tilted the opening's plane up by 1-2°. With
/// 3.5 mm both lips' traced points lie within 0.2 mm of the edge on average (308 clean
/// development openings per state: open mean 1.95 -> 1.60°, half-open 2.34 -> 2.26°;
/// docs/DEVELOPING.md, seventh session).
const LOWER_CREST_DROP_MM: f32 = 3.5;

/// The surface band: residuals to the lip surface in `[-BEHIND_MM, FRONT_MM]` are lip points.
pub(crate) const BEHIND_MM: f32 = 2.5;
/// For the outer border, residuals down to `-OUTER_BEHIND_MM` count (the skin at the lip
/// border lies below the lip surface), mm.
pub(crate) const OUTER_BEHIND_MM: f32 = 8.0;
/// Residuals above this are in front of the lips (occluder, flying pixels), mm.
pub(crate) const FRONT_MM: f32 = 3.0;

/// An ellipse-shaped normaliser: centre, major axis angle and semi-axes in the lip frame (mm).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Normaliser {
    pub centre: [f32; 2],
    pub cos: f32,
    pub sin: f32,
    pub a_mm: f32,
    pub b_mm: f32,
}

impl Normaliser {
    pub fn circle(centre: [f32; 2]) -> Self {
        Normaliser {
            centre,
            cos: 1.0,
            sin: 0.0,
            a_mm: 1.0,
            b_mm: 1.0,
        }
    }
    /// `(e1, e2)`: coordinates in units of the semi-axes, along the major/minor axes.
    #[inline]
    pub fn normalise(&self, u: f32, v: f32) -> (f32, f32) {
        let (du, dv) = (u - self.centre[0], v - self.centre[1]);
        (
            (du * self.cos + dv * self.sin) / self.a_mm,
            (-du * self.sin + dv * self.cos) / self.b_mm,
        )
    }
}

/// Which boundary of the lip region to trace.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Side {
    /// The inner contour around the opening.
    Inner,
    /// The outer border of the lips (the mask's edge on the skin).
    Outer,
}

/// The traced contour: one local point (u, v, w in the lip frame, mm) per traced sector.
#[derive(Debug, Clone)]
pub(crate) struct Contour {
    pub points: [[f32; 3]; BINS],
    pub traced: [bool; BINS],
    /// Sectors left out because an occluder reached further in than the lips.
    pub occluded: u32,
    /// Mean height (lip-frame w, mm) of the boundary-most lip point of each traced sector
    /// relative to the traced point: where the visible lip surface ends, behind the crest the
    /// contour follows (0 for the outer border, which has no crest).
    pub edge_offset_mm: f32,
}

impl Contour {
    pub fn count(&self) -> usize {
        self.traced.iter().filter(|t| **t).count()
    }
    /// The traced points (local lip-frame coordinates).
    pub fn iter(&self) -> impl Iterator<Item = [f32; 3]> + Clone + '_ {
        self.points
            .iter()
            .zip(&self.traced)
            .filter(|(_, t)| **t)
            .map(|(p, _)| *p)
    }
}

/// Sector of normalised coordinates, without atan2: an octant plus a ratio (monotonic in the
/// angle, so sectors are contiguous; they are equal in "pseudo-angle", close to equal in angle).
#[inline]
fn sector(e1: f32, e2: f32) -> usize {
    // Pseudo-angle in [0, 4): 0 at +e1, 1 at +e2, 2 at -e1, 3 at -e2.
    let s = libm::fabsf(e1) + libm::fabsf(e2);
    if !(s > 0.0) {
        return 0;
    }
    let r = e1 / s;
    let pa = if e2 >= 0.0 { 1.0 - r } else { 3.0 + r };
    let b = (pa * (BINS as f32 / 4.0)) as usize;
    b.min(BINS - 1)
}

/// One classified point: sector, normalised radius (negated for the outer side, so that
/// "smaller" always means "nearer the boundary being traced"), distance from the centre (mm),
/// local coordinates and residual to the lip surface.
#[derive(Debug, Clone, Copy)]
struct Sample {
    sector: usize,
    key: f32,
    dist_mm: f32,
    local: [f32; 3],
    residual_mm: f32,
}

/// What [`trace`] needs to classify a cell (see [`Sampler::sample`]).
struct Sampler<'a, G> {
    gate: G,
    frame: &'a Frame,
    surface: &'a QuadricSurface,
    norm: &'a Normaliser,
    max_rho: f32,
    side: Side,
}

impl<G: Fn([f32; 3]) -> bool> Sampler<'_, G> {
    /// The cell as a [`Sample`], unless it is off the gate, far behind the lip surface or
    /// beyond `max_rho`. Always inlined into the passes' loops: at opt-level "s" a call per
    /// cell through the iterator adapter, returning the sample through memory, cost about a
    /// fifth of the trace on the M4F.
    #[inline(always)]
    fn sample(&self, c: &Voxel) -> Option<Sample> {
        let p = c.centroid_mm();
        if !(self.gate)(p) {
            return None;
        }
        let l = self.frame.to_local(p);
        let r = l[2] - self.surface.height_mm(l[0], l[1]);
        // The outer border lies on the skin, below the lip surface; the cavity, which is
        // far behind it too, is never outermost.
        let behind = match self.side {
            Side::Inner => BEHIND_MM,
            Side::Outer => OUTER_BEHIND_MM,
        };
        if r < -behind {
            return None;
        }
        let (e1, e2) = self.norm.normalise(l[0], l[1]);
        let rho = crate::math::sqrt(e1 * e1 + e2 * e2);
        if !(rho <= self.max_rho) {
            return None;
        }
        let (du, dv) = (l[0] - self.norm.centre[0], l[1] - self.norm.centre[1]);
        let dist_mm = crate::math::sqrt(du * du + dv * dv);
        let (key, dist_mm) = match self.side {
            Side::Inner => (rho, dist_mm),
            Side::Outer => (-rho, -dist_mm),
        };
        Some(Sample {
            sector: sector(e1, e2),
            key,
            dist_mm,
            local: l,
            residual_mm: r,
        })
    }
}

/// Traces a contour. `max_rho` bounds how far (in normaliser units) a contour point may be
/// from the centre.
pub(crate) fn trace(
    cells: &[Voxel],
    gate: impl Fn([f32; 3]) -> bool,
    frame: &Frame,
    surface: &QuadricSurface,
    norm: &Normaliser,
    max_rho: f32,
    side: Side,
) -> Contour {
    let sampler = Sampler {
        gate,
        frame,
        surface,
        norm,
        max_rho,
        side,
    };
    // Pass 1: the boundary-most lip point per sector, and how far in occluders reach.
    let mut first_dist = [f32::INFINITY; BINS];
    let mut first_key = [f32::INFINITY; BINS];
    let mut first_w = [0.0f32; BINS];
    let mut front_key = [f32::INFINITY; BINS];
    for s in cells.iter().filter_map(|c| sampler.sample(c)) {
        if s.residual_mm > FRONT_MM {
            front_key[s.sector] = front_key[s.sector].min(s.key);
        } else if s.key < first_key[s.sector] {
            first_key[s.sector] = s.key;
            first_dist[s.sector] = s.dist_mm;
            first_w[s.sector] = s.local[2];
        }
    }
    // Pass 2: the crest within the window. The outer border is the mask's edge: the
    // outermost point itself, no crest (and no pass).
    let mut crest = [f32::INFINITY; BINS];
    if side == Side::Inner {
        crest = [f32::NEG_INFINITY; BINS];
        for s in cells.iter().filter_map(|c| sampler.sample(c)) {
            if s.residual_mm <= FRONT_MM && s.dist_mm <= first_dist[s.sector] + CREST_WINDOW_MM {
                crest[s.sector] = crest[s.sector].max(s.residual_mm);
            }
        }
    }
    // Pass 3: the boundary-most point near the crest.
    let mut best_key = [f32::INFINITY; BINS];
    let mut out = Contour {
        points: [[0.0; 3]; BINS],
        traced: [false; BINS],
        occluded: 0,
        edge_offset_mm: 0.0,
    };
    // The lower lip: the side of the normaliser's major axis that lies lower in the image
    // (camera +y is down), from the sign of the minor axis's image-y component.
    // Only sectors with a crest (the inner contour) ask for it.
    let minor_y = -norm.sin * frame.x[1] + norm.cos * frame.y[1];
    let down = if minor_y >= 0.0 { 1.0 } else { -1.0 };
    let drop_mm = |l: [f32; 3]| {
        let (du, dv) = (l[0] - norm.centre[0], l[1] - norm.centre[1]);
        if (-du * norm.sin + dv * norm.cos) * down > 0.0 {
            LOWER_CREST_DROP_MM
        } else {
            CREST_DROP_MM
        }
    };
    for s in cells.iter().filter_map(|c| sampler.sample(c)) {
        let b = s.sector;
        let near_crest = !crest[b].is_finite() || s.residual_mm >= crest[b] - drop_mm(s.local);
        if s.residual_mm <= FRONT_MM && near_crest && s.key < best_key[b] {
            best_key[b] = s.key;
            out.points[b] = s.local;
            out.traced[b] = true;
        }
    }
    let (mut offset_sum, mut offset_n) = (0.0f32, 0u32);
    for b in 0..BINS {
        if out.traced[b] && front_key[b] < best_key[b] {
            out.traced[b] = false;
            out.occluded += 1;
        }
        if out.traced[b] {
            offset_sum += first_w[b] - out.points[b][2];
            offset_n += 1;
        }
    }
    if offset_n > 0 {
        out.edge_offset_mm = offset_sum / offset_n as f32;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sectors_cover_the_circle_in_order() {
        let mut last = 0;
        for k in 0..360 {
            let t = (k as f32 + 0.5).to_radians();
            let b = sector(libm::cosf(t), libm::sinf(t));
            assert!(b >= last && b < BINS, "angle {k}: {b} after {last}");
            last = b;
        }
        assert_eq!(sector(1.0, 0.001), 0);
        assert_eq!(last, BINS - 1);
    }
}
