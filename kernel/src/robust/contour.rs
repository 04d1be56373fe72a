//! Inner lip contour tracing.
//!
//! Around a centre estimate, the plane of the lip ring is divided into [`BINS`] angular sectors
//! (in the coordinates of the current ellipse estimate, so that sectors are spread evenly along
//! an elongated opening). In each sector the contour is the innermost point that lies on the
//! front lip surface: of the [`CANDIDATES`] innermost surface points, those more than
//! [`CREST_DROP_MM`] below the sector's crest are the inner wall of the lip (visible when the
//! mouth is seen obliquely) and are skipped. A sector where an occluder (a spoon: points in
//! front of the lip surface) reaches further in than the lips is left out, so a hidden arc is
//! missing rather than wrong.
//!
//! Memory: `BINS * (CANDIDATES * 20 + 4)` bytes of stack (~ 6 KiB); one pass over the cloud.

use crate::fit::quadric::QuadricSurface;
use crate::geom::Frame;
use crate::voxel::Voxel;

/// Angular sectors around the opening.
pub(crate) const BINS: usize = 64;
/// Innermost surface points kept per sector.
const CANDIDATES: usize = 6;
/// Points this far below a sector's crest are on the inner wall, not the lip edge, mm.
const CREST_DROP_MM: f32 = 1.0;

/// The surface band: residuals to the lip surface in `[-BEHIND_MM, FRONT_MM]` are lip points.
pub(crate) const BEHIND_MM: f32 = 2.5;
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

#[derive(Debug, Clone, Copy)]
struct Candidate {
    rho: f32,
    local: [f32; 3],
    residual_mm: f32,
}

/// The traced contour: one local point (u, v, w in the lip frame, mm) per traced sector.
#[derive(Debug, Clone)]
pub(crate) struct Contour {
    pub points: [[f32; 3]; BINS],
    pub traced: [bool; BINS],
    /// Sectors left out because an occluder reached further in than the lips.
    pub occluded: u32,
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

/// Traces the inner contour. `max_rho` bounds how far (in normaliser units) a contour point
/// may be from the centre.
pub(crate) fn trace(
    cells: &[Voxel],
    gate: impl Fn([f32; 3]) -> bool,
    frame: &Frame,
    surface: &QuadricSurface,
    norm: &Normaliser,
    max_rho: f32,
) -> Contour {
    let empty = Candidate {
        rho: f32::INFINITY,
        local: [0.0; 3],
        residual_mm: 0.0,
    };
    let mut cand = [[empty; CANDIDATES]; BINS];
    let mut front_min = [f32::INFINITY; BINS];
    for c in cells {
        let p = c.centroid_mm();
        if !gate(p) {
            continue;
        }
        let l = frame.to_local(p);
        let r = l[2] - surface.height_mm(l[0], l[1]);
        if r < -BEHIND_MM {
            continue;
        }
        let (e1, e2) = norm.normalise(l[0], l[1]);
        let rho = libm::sqrtf(e1 * e1 + e2 * e2);
        if !(rho <= max_rho) {
            continue;
        }
        let b = sector(e1, e2);
        if r > FRONT_MM {
            front_min[b] = front_min[b].min(rho);
            continue;
        }
        let list = &mut cand[b];
        if rho < list[CANDIDATES - 1].rho {
            let mut k = CANDIDATES - 1;
            while k > 0 && list[k - 1].rho > rho {
                list[k] = list[k - 1];
                k -= 1;
            }
            list[k] = Candidate {
                rho,
                local: l,
                residual_mm: r,
            };
        }
    }
    let mut out = Contour {
        points: [[0.0; 3]; BINS],
        traced: [false; BINS],
        occluded: 0,
    };
    for b in 0..BINS {
        let list = &cand[b];
        let crest = list
            .iter()
            .filter(|c| c.rho.is_finite())
            .map(|c| c.residual_mm)
            .fold(f32::NEG_INFINITY, f32::max);
        let Some(edge) = list
            .iter()
            .find(|c| c.rho.is_finite() && c.residual_mm >= crest - CREST_DROP_MM)
        else {
            continue;
        };
        if front_min[b] < edge.rho {
            out.occluded += 1;
            continue;
        }
        out.points[b] = edge.local;
        out.traced[b] = true;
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
