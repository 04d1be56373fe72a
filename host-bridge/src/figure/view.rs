//! Orthographic views of camera-frame points (mm) for the panels of the fit figure, and the
//! equal-aspect extent of what a panel shows.

/// A point or direction, camera frame (mm for points).
pub(crate) type V3 = [f64; 3];

pub(crate) fn v3(p: [f32; 3]) -> V3 {
    [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])]
}
pub(crate) fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
pub(crate) fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
pub(crate) fn add(a: V3, b: V3, s: f64) -> V3 {
    [a[0] + s * b[0], a[1] + s * b[1], a[2] + s * b[2]]
}
pub(crate) fn normalize(a: V3) -> Option<V3> {
    let n = dot(a, a).sqrt();
    (n.is_finite() && n > 1e-12).then(|| [a[0] / n, a[1] / n, a[2] / n])
}

/// "Up" for a person in front of the camera: the image's y axis points down.
pub(crate) const WORLD_UP: V3 = [0.0, -1.0, 0.0];

/// An orthographic view: a point projects to (`right`, `up`) coordinates, mm; `toward` points
/// from the scene to the viewer (larger depth = nearer).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct View {
    pub right: V3,
    pub up: V3,
    pub toward: V3,
}

impl View {
    /// The camera's view: x to the right, y down (shown as `-y` up), looking along +z.
    pub const FRONT: View = View {
        right: [1.0, 0.0, 0.0],
        up: [0.0, -1.0, 0.0],
        toward: [0.0, 0.0, -1.0],
    };
    /// From the person's left (camera +x side): z (away from the camera) to the right, y down.
    pub const SIDE: View = View {
        right: [0.0, 0.0, 1.0],
        up: [0.0, -1.0, 0.0],
        toward: [1.0, 0.0, 0.0],
    };

    /// The view from `tilt_deg` off the mouth's outward `normal`, leaning towards the person's
    /// up by `azimuth_deg` (0 = straight from above the normal, 90 = from the camera's +x side),
    /// with the person's up kept upwards on screen.
    pub fn oblique(normal: V3, tilt_deg: f64, azimuth_deg: f64) -> Option<View> {
        let n = normalize(normal)?;
        let m_up = normalize(add(WORLD_UP, n, -dot(WORLD_UP, n)))
            .or_else(|| normalize(cross(n, [1.0, 0.0, 0.0])))?;
        let m_right = cross(m_up, n);
        let (a, b) = (tilt_deg.to_radians(), azimuth_deg.to_radians());
        let side = add(
            [m_up[0] * b.cos(), m_up[1] * b.cos(), m_up[2] * b.cos()],
            m_right,
            b.sin(),
        );
        let toward = normalize(add(
            [n[0] * a.cos(), n[1] * a.cos(), n[2] * a.cos()],
            side,
            a.sin(),
        ))?;
        let right = normalize(cross(WORLD_UP, toward))?;
        let up = cross(toward, right);
        Some(View { right, up, toward })
    }

    /// Screen coordinates of `p`, mm.
    pub fn project(&self, p: V3) -> (f64, f64) {
        (dot(p, self.right), dot(p, self.up))
    }

    /// Distance of `p` towards the viewer, mm.
    pub fn depth(&self, p: V3) -> f64 {
        dot(p, self.toward)
    }
}

/// An axis-aligned screen rectangle, mm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Extent {
    pub x: (f64, f64),
    pub y: (f64, f64),
}

impl Extent {
    /// The bounds of `points` (non-finite ones skipped); `None` if there is none.
    pub fn of(points: impl Iterator<Item = (f64, f64)>) -> Option<Extent> {
        let mut e: Option<Extent> = None;
        for (x, y) in points.filter(|(x, y)| x.is_finite() && y.is_finite()) {
            e = Some(match e {
                None => Extent {
                    x: (x, x),
                    y: (y, y),
                },
                Some(e) => Extent {
                    x: (e.x.0.min(x), e.x.1.max(x)),
                    y: (e.y.0.min(y), e.y.1.max(y)),
                },
            });
        }
        e
    }

    /// The 1st to 99th percentile box of `points`, so that a few stray points (background
    /// leaking into the mask) do not shrink the mouth to a speck.
    pub fn robust(points: &[(f64, f64)]) -> Option<Extent> {
        let mut xs: Vec<f64> = points
            .iter()
            .map(|p| p.0)
            .filter(|v| v.is_finite())
            .collect();
        let mut ys: Vec<f64> = points
            .iter()
            .map(|p| p.1)
            .filter(|v| v.is_finite())
            .collect();
        if xs.is_empty() || ys.is_empty() {
            return None;
        }
        xs.sort_by(f64::total_cmp);
        ys.sort_by(f64::total_cmp);
        let q = |v: &[f64], f: f64| v[((v.len() - 1) as f64 * f).round() as usize];
        Some(Extent {
            x: (q(&xs, 0.01), q(&xs, 0.99)),
            y: (q(&ys, 0.01), q(&ys, 0.99)),
        })
    }

    pub fn union(self, o: Option<Extent>) -> Extent {
        match o {
            None => self,
            Some(o) => Extent {
                x: (self.x.0.min(o.x.0), self.x.1.max(o.x.1)),
                y: (self.y.0.min(o.y.0), self.y.1.max(o.y.1)),
            },
        }
    }

    /// Grown by `margin` of its size on each side (at least `min_mm` wide and high), then
    /// widened along one axis so that one mm is as long on both axes in a `w_px` x `h_px` plot.
    /// Returns the extent and the scale, px per mm.
    pub fn fit_to(self, w_px: u32, h_px: u32, margin: f64, min_mm: f64) -> (Extent, f64) {
        let grow = |(lo, hi): (f64, f64)| {
            let c = 0.5 * (lo + hi);
            let half = (0.5 * (hi - lo) * (1.0 + 2.0 * margin)).max(0.5 * min_mm);
            (c - half, c + half)
        };
        let (x, y) = (grow(self.x), grow(self.y));
        let (w, h) = (f64::from(w_px.max(1)), f64::from(h_px.max(1)));
        let scale = (w / (x.1 - x.0)).min(h / (y.1 - y.0));
        let widen = |(lo, hi): (f64, f64), px: f64| {
            let c = 0.5 * (lo + hi);
            let half = 0.5 * px / scale;
            (c - half, c + half)
        };
        (
            Extent {
                x: widen(x, w),
                y: widen(y, h),
            },
            scale,
        )
    }

    pub fn contains(&self, (x, y): (f64, f64)) -> bool {
        x >= self.x.0 && x <= self.x.1 && y >= self.y.0 && y <= self.y.1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: V3, b: V3) -> bool {
        (0..3).all(|i| (a[i] - b[i]).abs() < 1e-9)
    }

    #[test]
    fn oblique_with_no_tilt_is_the_cameras_view() {
        let v = View::oblique([0.0, 0.0, -1.0], 0.0, 30.0).unwrap();
        assert!(close(v.right, View::FRONT.right));
        assert!(close(v.up, View::FRONT.up));
        assert!(close(v.toward, View::FRONT.toward));
    }

    #[test]
    fn oblique_views_are_orthonormal_and_tilted_as_asked() {
        let n = normalize([0.3, -0.2, -0.9]).unwrap();
        let v = View::oblique(n, 55.0, 30.0).unwrap();
        for (a, b) in [(v.right, v.up), (v.up, v.toward), (v.right, v.toward)] {
            assert!(dot(a, b).abs() < 1e-9);
        }
        assert!(close(cross(v.right, v.up), v.toward));
        assert!((dot(n, v.toward).acos().to_degrees() - 55.0).abs() < 1e-6);
        assert!(View::oblique([0.0; 3], 55.0, 30.0).is_none());
    }

    #[test]
    fn fitted_extents_have_equal_scales_and_hold_the_points() {
        let e = Extent::of([(0.0, 0.0), (40.0, 10.0)].into_iter()).unwrap();
        let (f, s) = e.fit_to(400, 300, 0.05, 5.0);
        assert!(((f.x.1 - f.x.0) * s - 400.0).abs() < 1e-9);
        assert!(((f.y.1 - f.y.0) * s - 300.0).abs() < 1e-9);
        assert!(f.contains((0.0, 0.0)) && f.contains((40.0, 10.0)));
        assert!(Extent::of([(f64::NAN, 1.0)].into_iter()).is_none());
    }
}
