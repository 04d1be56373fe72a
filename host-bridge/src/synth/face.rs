//! The geometric face: skin, nose, chin, lips, inner lip contour, inner wall and oral cavity.
//!
//! # Mouth frame
//! Millimetres. Origin at the centre of the inner lip contour (closed mouth: the middle of the
//! lip line, where the lips meet); `X` along the mouth corners from the person's right to their
//! left (camera +x at zero head pose), `Y` down towards the chin, `Z` out of the face towards the
//! camera. (With `Z` towards the camera this frame is left-handed; the pose maps it to the
//! camera frame with a reflection, see [`super::render::Pose`].)
//!
//! For an open or half-open mouth, `X = Y = 0` is the centre of the inner contour's bounding box
//! (midway between the corners, midway between its top-most and bottom-most points) and `Z = 0`
//! is its mean depth (arc-length weighted), so the origin lies on the contour's own plane. For a
//! closed mouth the origin is on the lip line midway between the corners.
//!
//! # One height field
//! Everything the camera can see of the face is the single-valued surface `Z = f(X, Y)`
//! ([`FaceModel::surface`]), with "solid" behind it, built from:
//! - **Skin**: the front of an ellipsoid with horizontal curvature radius 60-90 mm, vertical
//!   100-150 mm above the mouth and 70-110 mm below, ending at the cheeks (half-width 62-75 mm)
//!   and at the chin (menton 26-36 mm below the lower lip border), whose underside rolls back
//!   10-16 mm over its last 8-12 mm. On it: a nose (protruding 16-22 mm, tip 6-10 mm above the
//!   subnasale, which is 11-17 mm above the upper lip), a philtrum groove (0.4-1 mm), a
//!   mentolabial sulcus (1.5-3.5 mm) and a chin prominence (1-4 mm).
//! - **Lips**: bands between the inner boundary (contour or lip line) and the outer vermilion
//!   border: upper vermilion height 5-9 mm, lower 7-12 mm at rest (thinned by a factor 0.8-0.95
//!   when half-open and 0.55-0.8 when open), with a Cupid's bow on the upper border. Across
//!   each band the surface rises from the lip edge to a crest (at 30-50 % of the band) that
//!   protrudes from the skin by 2-5 mm (upper) and 3-7 mm (lower, always at least 0.5 mm more),
//!   then falls smoothly back to the skin; the protrusion tapers to zero at the corners. Mouth
//!   width corner to corner 40-55 mm (at least the opening's width + 6 mm, at most 60 mm); a
//!   wide-open mouth pulls its corners in: opening width + 10-18 mm, 36-55 mm.
//! - **Inner contour** (half-open/open, [`Contour`]): a superellipse-based closed curve with
//!   upper/lower exponents, an upper/lower size ratio, a tubercle dip, and 3rd/4th/6th radial
//!   harmonics, from one of the named shapes of [`CONTOUR_SHAPES`]; then scaled to the exact
//!   drawn full width and height. It is bowl-shaped: its depth is
//!   `d (m - (X/a)^2) + tilt (Y - mean_Y)` with `d` 1-4 mm (corners `d` behind the top and
//!   bottom middle), `m` the contour's arc-length mean of `(X/a)^2`, and `tilt` the small slope
//!   (zero for an up/down-symmetric contour) that makes the depth uncorrelated with Y: so the
//!   contour's mean depth is 0 and its least-squares plane is exactly the mouth plane.
//! - **Closed mouth**: a lip line `Y = c (2X/W)^2 + dip (exp(-(X/4)^2) - 1)` of one of the named
//!   shapes of [`LINE_SHAPES`], lying in a groove: the upper lip's crest is 1-2 mm in front of the
//!   line (the lower lip's more). Its corners lie about 3-12 mm deeper than its middle,
//!   following the face's curvature.
//! - **Inner wall** (inside the contour): the lip surface curls back, dropping 1-3 mm within
//!   0.6-1.3 mm of the edge, then steeply (slope >= 5) into the mouth; seen obliquely it shows
//!   inside the contour, 1-3 mm behind the edge.
//! - **Cavity**: 4-8 mm behind the local lip edge at the rim, growing (as a smoothstep of
//!   `1 - r`, `r` the normalised radius) to 15-40 mm behind at the centre (larger openings
//!   deeper); upper incisors (in most opening mouths; a band 1-6 mm tall, 2-6 mm behind the
//!   edge, curving back along a 16-26 mm arch, with notches between teeth), lower incisors (in
//!   about half), and a tongue with a median groove and bumps (7-16 mm behind the edge at its
//!   top).
//!
//! The union of solids is the maximum of their heights, so [`FaceModel::surface`] returns the
//! highest of the applicable parts and the part's [`Surface`] label.

use std::f64::consts::{FRAC_PI_2, PI, TAU};

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::{MouthState, Surface};

/// Height returned where there is no face (beyond the cheeks, below the chin), mm.
pub const NO_SURFACE_MM: f64 = -1.0e4;

/// Names of the inner-contour shapes of half-open and open mouths (recorded as `shape`).
pub const CONTOUR_SHAPES: [&str; 7] = [
    "oval",
    "superellipse",
    "pear",
    "cupid_bow",
    "almond",
    "wavy",
    "d_shape",
];

/// Names of the lip-line shapes of closed mouths (recorded as `shape`).
pub const LINE_SHAPES: [&str; 4] = ["straight", "smile", "frown", "bow_line"];

/// Samples of the dense contour polyline.
const CONTOUR_SAMPLES: usize = 1440;
/// Angular bins of the contour's polar tables.
const POLAR_BINS: usize = 2048;
/// Samples of the per-column tables over `|X|` in `[0, W/2]`.
const COLUMN_SAMPLES: usize = 1024;
/// Samples of the lip-rise profile.
const RISE_SAMPLES: usize = 512;

/// Uniform draw in `[lo, hi)` (or `lo` when the interval is empty).
pub(crate) fn uni(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    if hi > lo {
        rng.random_range(lo..hi)
    } else {
        lo
    }
}

/// Uniform draw in `[-m, m)`.
pub(crate) fn sym(rng: &mut ChaCha8Rng, m: f64) -> f64 {
    uni(rng, -m, m)
}

/// A compact bell, close to `exp(-d^2)`: `(1 - d^2/4)^4` for `|d| < 2`, else 0 (cheaper than
/// `exp`, and exactly zero far away).
pub(crate) fn bell(d: f64) -> f64 {
    let u = 1.0 - 0.25 * d * d;
    if u <= 0.0 {
        0.0
    } else {
        let u2 = u * u;
        u2 * u2
    }
}

/// A flat-topped window: `(1 - u^4)^2` for `|u| < 1`, else 0.
fn window4(u: f64) -> f64 {
    let u2 = u * u;
    let w = 1.0 - u2 * u2;
    if w <= 0.0 {
        0.0
    } else {
        w * w
    }
}

/// Hermite smoothstep of `x` from `e0` (0) to `e1` (1).
pub(crate) fn smoothstep(e0: f64, e1: f64, x: f64) -> f64 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Shape parameters of an inner contour before scaling (unit half-width, upper half-height 1).
#[derive(Debug, Clone, Copy)]
struct ShapeParams {
    /// Superellipse exponent of the upper half.
    n_upper: f64,
    /// Superellipse exponent of the lower half.
    n_lower: f64,
    /// Lower half-height / upper half-height.
    lower_ratio: f64,
    /// Tubercle dip of the upper contour's middle, fraction of the upper half-height.
    dip: f64,
    /// Width (1/e) of the dip, fraction of the half-width.
    dip_width: f64,
    /// Radial harmonics `1 + c3 sin 3psi + c4 cos 4psi + c6 cos 6psi` (left/right symmetric).
    c3: f64,
    c4: f64,
    c6: f64,
}

impl ShapeParams {
    fn sample(rng: &mut ChaCha8Rng) -> (&'static str, ShapeParams) {
        let name = CONTOUR_SHAPES[rng.random_range(0..CONTOUR_SHAPES.len())];
        // Every shape gets small harmonics, so none is an exact ellipse or circle.
        let mut p = ShapeParams {
            n_upper: 2.0,
            n_lower: 2.0,
            lower_ratio: uni(rng, 0.92, 1.12),
            dip: 0.0,
            dip_width: 0.25,
            c3: sym(rng, 0.012),
            c4: sym(rng, 0.012),
            c6: sym(rng, 0.008),
        };
        match name {
            "oval" => {
                let n = uni(rng, 1.95, 2.1);
                p.n_upper = n;
                p.n_lower = n;
            }
            "superellipse" => {
                let n = uni(rng, 1.8, 2.4);
                p.n_upper = n;
                p.n_lower = n + sym(rng, 0.1);
            }
            "pear" => {
                p.n_upper = uni(rng, 2.1, 2.5);
                p.n_lower = uni(rng, 1.9, 2.2);
                p.lower_ratio = uni(rng, 1.2, 1.6);
            }
            "cupid_bow" => {
                let n = uni(rng, 1.9, 2.2);
                p.n_upper = n;
                p.n_lower = n;
                p.dip = uni(rng, 0.1, 0.25);
                p.dip_width = uni(rng, 0.15, 0.3);
            }
            "almond" => {
                let n = uni(rng, 1.55, 1.85);
                p.n_upper = n;
                p.n_lower = n + sym(rng, 0.1);
            }
            "wavy" => {
                let sign = |rng: &mut ChaCha8Rng| if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                p.n_upper = uni(rng, 1.9, 2.2);
                p.n_lower = uni(rng, 1.9, 2.2);
                p.c3 = sym(rng, 0.03);
                p.c4 = sign(rng) * uni(rng, 0.02, 0.04);
                p.c6 = sign(rng) * uni(rng, 0.015, 0.03);
            }
            _ => {
                // "d_shape": flat-topped upper half, round lower half.
                p.n_upper = uni(rng, 2.6, 3.4);
                p.n_lower = uni(rng, 1.8, 2.1);
                p.lower_ratio = uni(rng, 1.1, 1.4);
            }
        }
        (name, p)
    }

    /// The raw closed polyline, counter-clockwise from the right corner through the lower half.
    fn polyline(&self) -> Vec<[f64; 2]> {
        (0..CONTOUR_SAMPLES)
            .map(|k| {
                let theta = TAU * k as f64 / CONTOUR_SAMPLES as f64;
                let (s, c) = theta.sin_cos();
                let upper = s < 0.0;
                let n = if upper { self.n_upper } else { self.n_lower };
                let b = if upper { 1.0 } else { self.lower_ratio };
                let x = c.signum() * c.abs().powf(2.0 / n);
                let mut y = b * s.signum() * s.abs().powf(2.0 / n);
                if upper {
                    y += self.dip * (-(x / self.dip_width).powi(2)).exp();
                }
                let psi = y.atan2(x);
                let scale = 1.0
                    + self.c3 * (3.0 * psi).sin()
                    + self.c4 * (4.0 * psi).cos()
                    + self.c6 * (6.0 * psi).cos();
                [x * scale, y * scale]
            })
            .collect()
    }
}

/// The inner lip contour of a half-open or open mouth, in the mouth plane.
#[derive(Debug, Clone)]
pub struct Contour {
    /// Contour radius by polar angle (`POLAR_BINS` bins over `[-pi, pi)`), mm.
    radius_mm: Vec<f64>,
    /// Cosine of the angle between the radial direction and the contour normal, by polar angle.
    cos_beta: Vec<f64>,
    /// Dense closed polyline (X, Y), mm.
    pub points_mm: Vec<[f64; 2]>,
    /// Half of the full width (corner X), mm.
    pub half_width_mm: f64,
    /// Full height (bounding box), mm.
    pub height_mm: f64,
    /// Y of the corners (the points of largest |X|), mm.
    pub corner_y_mm: f64,
    /// Y of the contour's top and bottom crossings of X = 0, mm.
    pub top_y_mm: f64,
    /// Y of the bottom crossing of X = 0, mm.
    pub bottom_y_mm: f64,
    /// Arc-length mean of `(X / half_width)^2` over the contour.
    pub mean_xi2: f64,
    /// Arc-length mean of Y over the contour, mm.
    pub mean_y_mm: f64,
    /// Arc-length regression slope of `(X / half_width)^2` on Y, 1/mm (0 for a contour whose
    /// upper and lower halves are alike).
    pub xi2_y_slope_per_mm: f64,
}

impl Contour {
    /// Builds the contour of shape `params`, scaled to full `width_mm` x `height_mm` and
    /// centred on its bounding box.
    fn build(params: &ShapeParams, width_mm: f64, height_mm: f64) -> Contour {
        let mut pts = params.polyline();
        let (mut xmin, mut xmax, mut ymin, mut ymax) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for p in &pts {
            xmin = xmin.min(p[0]);
            xmax = xmax.max(p[0]);
            ymin = ymin.min(p[1]);
            ymax = ymax.max(p[1]);
        }
        let (cx, cy) = (0.5 * (xmin + xmax), 0.5 * (ymin + ymax));
        let (sx, sy) = (width_mm / (xmax - xmin), height_mm / (ymax - ymin));
        for p in &mut pts {
            p[0] = (p[0] - cx) * sx;
            p[1] = (p[1] - cy) * sy;
        }
        let half_width_mm = 0.5 * width_mm;
        let corner = pts.iter().copied().fold([0.0, 0.0], |best: [f64; 2], p| {
            if p[0].abs() > best[0].abs() {
                p
            } else {
                best
            }
        });

        // Arc-length moments of xi^2 = (X/a)^2 and Y (for the bowl's zero-mean, untilted depth).
        let n = pts.len();
        let (mut len, mut s_xi2, mut s_y, mut s_yy, mut s_xi2y) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for k in 0..n {
            let (p, q) = (pts[k], pts[(k + 1) % n]);
            let seg = (q[0] - p[0]).hypot(q[1] - p[1]);
            let mid = [0.5 * (p[0] + q[0]), 0.5 * (p[1] + q[1])];
            let xi2 = (mid[0] / half_width_mm).powi(2);
            len += seg;
            s_xi2 += seg * xi2;
            s_y += seg * mid[1];
            s_yy += seg * mid[1] * mid[1];
            s_xi2y += seg * xi2 * mid[1];
        }
        let (mean_xi2, mean_y) = (s_xi2 / len, s_y / len);
        let var_y = s_yy / len - mean_y * mean_y;
        let cov = s_xi2y / len - mean_xi2 * mean_y;

        // Polar tables: radius and cos(beta) by polar angle, sorted and resampled.
        let mut polar: Vec<(f64, f64, f64)> = (0..n)
            .map(|k| {
                let p = pts[k];
                let (prev, next) = (pts[(k + n - 1) % n], pts[(k + 1) % n]);
                let t = [next[0] - prev[0], next[1] - prev[1]];
                let rho = p[0].hypot(p[1]);
                let e = [p[0] / rho, p[1] / rho];
                let cos_beta = ((t[0] * e[1] - t[1] * e[0]).abs() / t[0].hypot(t[1])).max(0.2);
                (p[1].atan2(p[0]), rho, cos_beta)
            })
            .collect();
        polar.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut radius_mm = Vec::with_capacity(POLAR_BINS + 1);
        let mut cos_beta = Vec::with_capacity(POLAR_BINS + 1);
        let mut j = 0;
        for bin in 0..=POLAR_BINS {
            let psi = -PI + TAU * bin as f64 / POLAR_BINS as f64;
            while j < polar.len() && polar[j].0 < psi {
                j += 1;
            }
            // Neighbours with wrap-around.
            let (a, b) = if j == 0 {
                let last = polar[polar.len() - 1];
                ((last.0 - TAU, last.1, last.2), polar[0])
            } else if j == polar.len() {
                let first = polar[0];
                (polar[j - 1], (first.0 + TAU, first.1, first.2))
            } else {
                (polar[j - 1], polar[j])
            };
            let w = if b.0 > a.0 {
                (psi - a.0) / (b.0 - a.0)
            } else {
                0.0
            };
            radius_mm.push(a.1 + w * (b.1 - a.1));
            cos_beta.push(a.2 + w * (b.2 - a.2));
        }
        let mut contour = Contour {
            radius_mm,
            cos_beta,
            points_mm: pts,
            half_width_mm,
            height_mm,
            corner_y_mm: corner[1],
            top_y_mm: 0.0,
            bottom_y_mm: 0.0,
            mean_xi2,
            mean_y_mm: mean_y,
            xi2_y_slope_per_mm: if var_y > 1e-12 { cov / var_y } else { 0.0 },
        };
        contour.top_y_mm = -contour.radius_at(-FRAC_PI_2);
        contour.bottom_y_mm = contour.radius_at(FRAC_PI_2);
        contour
    }

    fn lookup(table: &[f64], psi: f64) -> f64 {
        let f = (psi + PI) / TAU * POLAR_BINS as f64;
        let i = (f.floor() as usize).min(POLAR_BINS - 1);
        let w = f - i as f64;
        table[i] + w * (table[i + 1] - table[i])
    }

    /// Contour radius in direction `psi` (radians, `atan2(Y, X)`), mm.
    fn radius_at(&self, psi: f64) -> f64 {
        Self::lookup(&self.radius_mm, psi)
    }

    /// `(s, rn)` at (`x`, `y`): `s` the approximate signed distance to the contour (mm,
    /// positive inside: radial gap times cos(beta)), `rn` the normalised radius (0 at the
    /// centre, 1 on the contour).
    fn locate(&self, x: f64, y: f64) -> (f64, f64) {
        let rho = x.hypot(y);
        let psi = y.atan2(x);
        let r = self.radius_at(psi);
        let cb = Self::lookup(&self.cos_beta, psi);
        ((r - rho) * cb, rho / r)
    }

    /// Top and bottom Y of the contour at column `|x|` (`None` beyond the corners).
    fn column(&self, ax: f64) -> Option<(f64, f64)> {
        if ax >= self.half_width_mm {
            return None;
        }
        // March along the polar tables: find where the contour crosses this column. Done
        // only when the column tables are built.
        let mut top: Option<f64> = None;
        let mut bottom: Option<f64> = None;
        let n = self.points_mm.len();
        for k in 0..n {
            let (p, q) = (self.points_mm[k], self.points_mm[(k + 1) % n]);
            if (p[0] - ax) * (q[0] - ax) <= 0.0 && p[0] != q[0] {
                let w = (ax - p[0]) / (q[0] - p[0]);
                let y = p[1] + w * (q[1] - p[1]);
                if y < self.corner_y_mm {
                    top = Some(top.map_or(y, |t: f64| t.min(y)));
                } else {
                    bottom = Some(bottom.map_or(y, |b: f64| b.max(y)));
                }
            }
        }
        Some((
            top.unwrap_or(self.corner_y_mm),
            bottom.unwrap_or(self.corner_y_mm),
        ))
    }
}

/// Incisors: a plateau behind the opening whose free (incisal) edge shows inside it.
#[derive(Debug, Clone)]
struct Teeth {
    /// Upper teeth (solid above the edge) or lower (solid below it).
    upper: bool,
    /// Height of the teeth surface at X = 0, mouth frame, mm.
    z0_mm: f64,
    /// Dental arch radius: the surface curves back by `X^2 / (2 r)`, mm.
    arch_mm: f64,
    /// Y of the incisal edge at X = 0, mm.
    edge_y0_mm: f64,
    /// How far the edge recedes (towards the lip) at |X| = 15 mm, mm.
    edge_curve_mm: f64,
    /// Depth of the notch between neighbouring teeth at the edge, mm.
    notch_mm: f64,
}

/// Tooth boundaries along X (central incisors 8.5 mm, laterals 6.7 mm, canines 7.5 mm), mm.
const TOOTH_BOUNDS_MM: [f64; 7] = [-21.5, -15.2, -8.5, 0.0, 8.5, 15.2, 21.5];

impl Teeth {
    fn surface(&self, x: f64, y: f64) -> Option<f64> {
        if x.abs() > 23.0 {
            return None;
        }
        let mut notch = 0.0f64;
        let mut groove = 0.0f64;
        for b in TOOTH_BOUNDS_MM {
            let d = (x - b).abs();
            notch = notch.max(self.notch_mm * (1.0 - d / 1.3).max(0.0));
            groove = groove.max(0.35 * (1.0 - d / 0.8).max(0.0));
        }
        let recede = self.edge_curve_mm * (x / 15.0).powi(2) + notch;
        let inside = if self.upper {
            y < self.edge_y0_mm - recede
        } else {
            y > self.edge_y0_mm + recede
        };
        inside.then(|| self.z0_mm - x * x / (2.0 * self.arch_mm) - groove)
    }
}

/// The tongue: a hump in the lower part of the cavity.
#[derive(Debug, Clone)]
struct Tongue {
    /// Hump centre Y, mm.
    centre_y_mm: f64,
    /// Half-width and half-height of the hump, mm.
    half_w_mm: f64,
    half_h_mm: f64,
    /// Height of the hump's top, mouth frame, mm.
    top_z_mm: f64,
    /// How much the surface falls from the top to the hump's edge, mm.
    fall_mm: f64,
    /// Depth of the median groove, mm.
    groove_mm: f64,
    /// Small bumps: (x, y, height, radius), mm.
    bumps: [(f64, f64, f64, f64); 3],
}

impl Tongue {
    fn surface(&self, x: f64, y: f64) -> Option<f64> {
        let rr = (x / self.half_w_mm).powi(2) + ((y - self.centre_y_mm) / self.half_h_mm).powi(2);
        if rr > 2.0 {
            return None;
        }
        let mut z = self.top_z_mm - self.fall_mm * rr - self.groove_mm * bell(x / 2.5);
        for (bx, by, h, r) in self.bumps {
            z += h * bell((x - bx).hypot(y - by) / r);
        }
        Some(z)
    }
}

/// The nose, above the upper lip.
#[derive(Debug, Clone)]
struct Nose {
    /// Y of the subnasale (where the nose meets the upper lip skin), mm.
    subnasale_y_mm: f64,
    /// Y of the tip, mm.
    tip_y_mm: f64,
    /// Y of the root (between the eyes), mm.
    root_y_mm: f64,
    /// Protrusion of the tip from the skin, mm.
    protrusion_mm: f64,
    /// Lateral half-widths at the tip, base (alae) and bridge, mm.
    tip_w_mm: f64,
    base_w_mm: f64,
    bridge_w_mm: f64,
}

impl Nose {
    fn height(&self, x: f64, y: f64) -> f64 {
        if y >= self.subnasale_y_mm || x.abs() > 26.0 {
            return 0.0;
        }
        let (h, w) = if y >= self.tip_y_mm {
            // The underside (columella, alae): steep, from the tip down to the subnasale.
            let u = (y - self.tip_y_mm) / (self.subnasale_y_mm - self.tip_y_mm);
            (
                self.protrusion_mm * (1.0 - u * u).max(0.0).sqrt(),
                self.tip_w_mm + u * (self.base_w_mm - self.tip_w_mm),
            )
        } else {
            // The dorsum, falling to 40 % at the root, then fading out.
            let u = (self.tip_y_mm - y) / (self.tip_y_mm - self.root_y_mm);
            let h = if u <= 1.0 {
                self.protrusion_mm * (1.0 - 0.6 * u)
            } else {
                self.protrusion_mm * 0.4 * (1.0 - (u - 1.0) / 0.4).max(0.0)
            };
            (
                h,
                self.tip_w_mm + u.min(1.0) * (self.bridge_w_mm - self.tip_w_mm),
            )
        };
        // Flat-topped across: close to exp(-(x/w)^2) near the middle.
        let u = 1.0 - (x / (1.9 * w)).powi(2);
        if u <= 0.0 {
            0.0
        } else {
            h * u * u * u
        }
    }
}

/// Per-column quantities over `|X|` in `[0, W/2]`.
#[derive(Debug, Clone, Default)]
struct Columns {
    /// Upper inner boundary Y (contour top or lip line), mm.
    in_upper: Vec<f64>,
    /// Lower inner boundary Y, mm.
    in_lower: Vec<f64>,
    /// Y separating upper from lower lip points outside the opening, mm.
    split: Vec<f64>,
    /// Outer vermilion borders, mm.
    out_upper: Vec<f64>,
    out_lower: Vec<f64>,
    /// Height of the upper and lower lip edge (inner boundary), mm.
    edge_z_upper: Vec<f64>,
    edge_z_lower: Vec<f64>,
    /// Crest protrusion over the skin, tapered, mm.
    prot_upper: Vec<f64>,
    prot_lower: Vec<f64>,
}

/// Interpolated column values at `|x|`.
#[derive(Debug, Clone, Copy)]
struct Column {
    in_upper: f64,
    in_lower: f64,
    split: f64,
    out_upper: f64,
    out_lower: f64,
    edge_z_upper: f64,
    edge_z_lower: f64,
    prot_upper: f64,
    prot_lower: f64,
}

/// A drawn face, in the mouth frame (see the module docs).
#[derive(Debug, Clone)]
pub struct FaceModel {
    /// Mouth state.
    pub state: MouthState,
    /// Name of the contour or lip-line shape.
    pub shape: &'static str,
    /// Inner contour (half-open and open).
    pub contour: Option<Contour>,
    /// Mouth width corner to corner, mm.
    pub mouth_width_mm: f64,
    /// Full width and height of the opening (height 0 when closed; width = corner distance
    /// when closed), mm.
    pub opening_mm: [f64; 2],
    /// Bowl depth: how far the contour's corners lie behind its top and bottom middle, mm
    /// (closed: how far the lip line's corners lie behind its middle).
    pub bowl_depth_mm: f64,
    /// Arc-length mean of `(X/a)^2` over the contour.
    bowl_mean_xi2: f64,
    /// Arc-length mean Y of the contour, mm.
    bowl_mean_y_mm: f64,
    /// Slope of the contour depth along Y that makes it uncorrelated with Y, mm/mm.
    bowl_tilt: f64,
    /// Vermilion heights at the middle (upper, lower), mm.
    pub vermilion_mm: [f64; 2],
    /// Crest protrusion from the skin at the middle (upper, lower), mm.
    pub protrusion_mm: [f64; 2],

    // Skin ellipsoid.
    skin_offset_mm: f64,
    face_half_w_mm: f64,
    face_depth_mm: f64,
    face_half_h_up_mm: f64,
    face_half_h_low_mm: f64,
    /// `1 / a^2` of the ellipsoid's X, upper Y and lower Y semi-axes, 1/mm².
    inv_semi_axes2: [f64; 3],
    menton_y_mm: f64,
    chin_roll_len_mm: f64,
    chin_roll_mm: f64,
    sulcus: (f64, f64, f64),
    pogonion: (f64, f64),
    philtrum_mm: f64,
    upper_border_mid_y_mm: f64,
    nose: Nose,

    // Lips.
    half_w_mm: f64,
    corner_half_w_mm: f64,
    line_c_mm: f64,
    line_dip_mm: f64,
    smile_mm: f64,
    line_corner_z_mm: f64,
    line_power: f64,
    edge_mid_z_mm: f64,
    crest_upper: f64,
    crest_lower: f64,
    /// `sin(pi/2 x^k)` at `x = i / RISE_SAMPLES` (`k` 0.55-0.8 closed, 0.75-1 open: how
    /// sharply the lip rises from its edge).
    rise_table: Vec<f64>,
    columns: Columns,
    lip_y_range_mm: [f64; 2],

    // Interior.
    wall_drop_mm: f64,
    wall_width_mm: f64,
    rim_depth_mm: f64,
    centre_depth_mm: f64,
    teeth: Vec<Teeth>,
    tongue: Option<Tongue>,
    z_range_mm: [f64; 2],
}

impl FaceModel {
    /// Draws a face with a mouth in `state`.
    pub fn sample(state: MouthState, rng: &mut ChaCha8Rng) -> FaceModel {
        // The opening and the mouth width.
        let (shape, contour) = match state {
            MouthState::Closed => (LINE_SHAPES[rng.random_range(0..LINE_SHAPES.len())], None),
            MouthState::HalfOpen => {
                let (name, params) = ShapeParams::sample(rng);
                let (w, h) = (uni(rng, 30.0, 50.0), uni(rng, 6.0, 16.0));
                (name, Some(Contour::build(&params, w, h)))
            }
            MouthState::Open => {
                let (name, params) = ShapeParams::sample(rng);
                let d = uni(rng, 18.0, 32.0);
                let aspect = uni(rng, 0.8, 1.0);
                let (w, h) = if rng.random_bool(0.5) {
                    (d, d * aspect)
                } else {
                    (d * aspect, d)
                };
                (name, Some(Contour::build(&params, w, h)))
            }
        };
        let open_w = contour.as_ref().map_or(0.0, |c| 2.0 * c.half_width_mm);
        let mouth_width_mm = match state {
            // A wide-open mouth pulls its corners in towards the opening.
            MouthState::Open => (open_w + uni(rng, 10.0, 18.0)).clamp(36.0, 55.0),
            _ => uni(rng, 40.0, 55.0)
                .max(open_w + uni(rng, 6.0, 10.0))
                .min(60.0),
        };
        let half_w_mm = 0.5 * mouth_width_mm;

        // Lip line (closed) or its lateral continuation (open).
        let (line_c_mm, line_dip_mm) = match shape {
            "straight" => (sym(rng, 0.8), 0.0),
            "smile" => (-uni(rng, 1.0, 3.0), 0.0),
            "frown" => (uni(rng, 0.8, 2.0), 0.0),
            "bow_line" => (sym(rng, 0.8), uni(rng, 0.6, 1.5)),
            _ => (0.0, 0.0),
        };
        let smile_mm = uni(rng, -2.5, 1.5);

        // Lips (vermilion heights at rest, thinned as the mouth opens).
        let stretch = match state {
            MouthState::Closed => 1.0,
            MouthState::HalfOpen => uni(rng, 0.8, 0.95),
            MouthState::Open => uni(rng, 0.55, 0.8),
        };
        let hv_u = uni(rng, 5.0, 9.0) * stretch;
        let hv_l = uni(rng, 7.0, 12.0) * stretch;
        let p_u = uni(rng, 2.0, 5.0);
        let p_l = uni(rng, (p_u + 0.5).max(3.0), (p_u + 2.5).min(7.0));
        let crest_upper = uni(rng, 0.3, 0.45);
        let crest_lower = uni(rng, 0.35, 0.5);
        let rise_power = if state == MouthState::Closed {
            uni(rng, 0.55, 0.8)
        } else {
            uni(rng, 0.75, 1.0)
        };
        let taper_q = uni(rng, 2.0, 3.0);
        let alpha_u = uni(rng, 0.5, 0.8);
        let alpha_l = uni(rng, 0.6, 0.9);
        let bow_peak = uni(rng, 0.5, 1.8);
        let bow_x = uni(rng, 4.5, 7.5);
        let bow_w = uni(rng, 2.5, 4.0);
        let bow_dip = uni(rng, 0.3, 1.2);

        // Bowl and the height of the lip edge.
        let bowl_d = if state == MouthState::Closed {
            0.0
        } else {
            uni(rng, 1.0, 4.0)
        };
        let (mean_xi2, bowl_mean_y_mm, bowl_tilt) = contour.as_ref().map_or((0.0, 0.0, 0.0), |c| {
            (c.mean_xi2, c.mean_y_mm, bowl_d * c.xi2_y_slope_per_mm)
        });
        let edge_mid_z_mm = bowl_d * mean_xi2 - bowl_tilt * bowl_mean_y_mm;
        // Rise from the lip edge to the upper crest (closed: the groove depth).
        let rise_u = if state == MouthState::Closed {
            uni(rng, 1.0, 2.0)
        } else {
            uni(rng, 0.6, 2.0)
        };
        let skin_offset_mm = edge_mid_z_mm + rise_u - p_u;

        // Skin ellipsoid.
        let face_half_w_mm = uni(rng, 62.0, 75.0);
        let r_h = uni(rng, 60.0, 90.0);
        let face_depth_mm = face_half_w_mm * face_half_w_mm / r_h;
        let face_half_h_up_mm = (uni(rng, 100.0, 150.0) * face_depth_mm).sqrt();
        let face_half_h_low_mm = (uni(rng, 70.0, 110.0) * face_depth_mm).sqrt();

        let (corner_half_w_mm, corner_y, top0, bottom0) = match &contour {
            Some(c) => (c.half_width_mm, c.corner_y_mm, c.top_y_mm, c.bottom_y_mm),
            None => (0.0, 0.0, 0.0, 0.0),
        };

        let mut face = FaceModel {
            state,
            shape,
            mouth_width_mm,
            opening_mm: match &contour {
                Some(c) => [2.0 * c.half_width_mm, c.height_mm],
                None => [mouth_width_mm, 0.0],
            },
            contour,
            bowl_depth_mm: bowl_d,
            bowl_mean_xi2: mean_xi2,
            bowl_mean_y_mm,
            bowl_tilt,
            vermilion_mm: [hv_u, hv_l],
            protrusion_mm: [p_u, p_l],
            skin_offset_mm,
            face_half_w_mm,
            face_depth_mm,
            face_half_h_up_mm,
            face_half_h_low_mm,
            inv_semi_axes2: [
                face_half_w_mm.powi(-2),
                face_half_h_up_mm.powi(-2),
                face_half_h_low_mm.powi(-2),
            ],
            menton_y_mm: 0.0,
            chin_roll_len_mm: uni(rng, 8.0, 12.0),
            chin_roll_mm: uni(rng, 10.0, 16.0),
            sulcus: (0.0, uni(rng, 1.5, 3.5), uni(rng, 3.0, 5.0)),
            pogonion: (0.0, uni(rng, 1.0, 4.0)),
            philtrum_mm: uni(rng, 0.4, 1.0),
            upper_border_mid_y_mm: 0.0,
            nose: Nose {
                subnasale_y_mm: 0.0,
                tip_y_mm: 0.0,
                root_y_mm: 0.0,
                protrusion_mm: uni(rng, 16.0, 22.0),
                tip_w_mm: uni(rng, 7.0, 9.0),
                base_w_mm: uni(rng, 13.0, 17.0),
                bridge_w_mm: uni(rng, 6.0, 8.0),
            },
            half_w_mm,
            corner_half_w_mm,
            line_c_mm,
            line_dip_mm,
            smile_mm,
            line_corner_z_mm: 0.0,
            line_power: uni(rng, 1.8, 2.4),
            edge_mid_z_mm,
            crest_upper,
            crest_lower,
            rise_table: (0..=RISE_SAMPLES)
                .map(|k| (FRAC_PI_2 * (k as f64 / RISE_SAMPLES as f64).powf(rise_power)).sin())
                .collect(),
            columns: Columns::default(),
            lip_y_range_mm: [0.0, 0.0],
            wall_drop_mm: uni(rng, 1.0, 3.0),
            wall_width_mm: uni(rng, 0.6, 1.3),
            rim_depth_mm: uni(rng, 4.0, 8.0),
            centre_depth_mm: 0.0,
            teeth: Vec::new(),
            tongue: None,
            z_range_mm: [0.0, 0.0],
        };

        // The commissures lie slightly behind the skin (the bare ellipsoid: the skin's other
        // features are placed relative to the lips, which are not built yet).
        let comm_y = face.line_y(half_w_mm, corner_y);
        face.line_corner_z_mm = face.ellipsoid(half_w_mm, comm_y) - uni(rng, 0.5, 1.5);

        // Per-column tables.
        let mut cols = Columns::default();
        let taper = |ax: f64| (1.0 - (ax / half_w_mm).powf(taper_q)).max(0.0).sqrt();
        for k in 0..COLUMN_SAMPLES {
            let ax = half_w_mm * k as f64 / (COLUMN_SAMPLES - 1) as f64;
            let xi_w = ax / half_w_mm;
            let (in_u, in_l, split, edge_u, edge_l) =
                match face.contour.as_ref().and_then(|c| c.column(ax)) {
                    Some((t, b)) => (t, b, corner_y, face.contour_z(ax, t), face.contour_z(ax, b)),
                    None => {
                        let y = face.line_y(ax, corner_y);
                        let z = face.line_z(ax, corner_y);
                        (y, y, y, z, z)
                    }
                };
            let min_thick = |hv: f64| 0.3 * hv * taper(ax);
            let bow = -bow_peak * (-((ax - bow_x) / bow_w).powi(2)).exp()
                + bow_dip * (-(ax / 2.0).powi(2)).exp();
            let out_u =
                comm_y + (top0 - hv_u - comm_y) * (1.0 - xi_w * xi_w).max(0.0).powf(alpha_u) + bow;
            let out_l =
                comm_y + (bottom0 + hv_l - comm_y) * (1.0 - xi_w * xi_w).max(0.0).powf(alpha_l);
            cols.in_upper.push(in_u);
            cols.in_lower.push(in_l);
            cols.split.push(split);
            cols.out_upper.push(out_u.min(in_u - min_thick(hv_u)));
            cols.out_lower.push(out_l.max(in_l + min_thick(hv_l)));
            cols.edge_z_upper.push(edge_u);
            cols.edge_z_lower.push(edge_l);
            cols.prot_upper.push(p_u * taper(ax));
            cols.prot_lower.push(p_l * taper(ax));
        }
        let y_min = cols.out_upper.iter().copied().fold(f64::MAX, f64::min);
        let y_max = cols.out_lower.iter().copied().fold(f64::MIN, f64::max);
        face.lip_y_range_mm = [y_min - 0.5, y_max + 0.5];
        let out_upper_mid = cols.out_upper[0];
        let out_lower_mid = cols.out_lower[0];
        face.columns = cols;
        face.upper_border_mid_y_mm = out_upper_mid;

        // Chin, sulcus, philtrum, nose.
        face.menton_y_mm = out_lower_mid + uni(rng, 26.0, 36.0);
        face.sulcus.0 = out_lower_mid + uni(rng, 3.0, 6.0);
        face.pogonion.0 = face.menton_y_mm - uni(rng, 10.0, 14.0);
        face.nose.subnasale_y_mm = out_upper_mid - uni(rng, 11.0, 17.0);
        face.nose.tip_y_mm = face.nose.subnasale_y_mm - uni(rng, 6.0, 10.0);
        face.nose.root_y_mm = face.nose.tip_y_mm - uni(rng, 28.0, 36.0);

        // Interior of the opening.
        if let Some(c) = &face.contour {
            let h = c.height_mm;
            face.centre_depth_mm = match state {
                MouthState::Open => uni(rng, 20.0, 40.0),
                _ => uni(rng, 15.0, (12.0 + 1.6 * h).min(40.0)),
            };
            let p_upper = if state == MouthState::Open {
                0.75
            } else {
                0.85
            };
            if rng.random_bool(p_upper) {
                face.teeth.push(Teeth {
                    upper: true,
                    z0_mm: edge_mid_z_mm - uni(rng, 2.0, 6.0),
                    arch_mm: uni(rng, 16.0, 26.0),
                    edge_y0_mm: top0 + uni(rng, 1.0, (0.45 * h).clamp(1.5, 6.0)),
                    edge_curve_mm: uni(rng, 0.5, 2.0),
                    notch_mm: uni(rng, 0.3, 1.0),
                });
            }
            let p_lower = if state == MouthState::Open { 0.5 } else { 0.6 };
            if rng.random_bool(p_lower) {
                face.teeth.push(Teeth {
                    upper: false,
                    z0_mm: edge_mid_z_mm - uni(rng, 3.0, 7.0),
                    arch_mm: uni(rng, 14.0, 22.0),
                    edge_y0_mm: bottom0 - uni(rng, 0.5, (0.3 * h).clamp(1.0, 4.0)),
                    edge_curve_mm: uni(rng, 0.3, 1.5),
                    notch_mm: uni(rng, 0.2, 0.7),
                });
            }
            let p_tongue = if state == MouthState::Open { 0.9 } else { 0.6 };
            if rng.random_bool(p_tongue) {
                let a = c.half_width_mm;
                let centre_y_mm = bottom0 - uni(rng, 0.25, 0.45) * h;
                let half_w_mm = uni(rng, 0.7, 1.0) * a;
                let half_h_mm = uni(rng, 0.35, 0.6) * h;
                let mut bumps = [(0.0, 0.0, 0.0, 1.0); 3];
                for b in &mut bumps {
                    *b = (
                        sym(rng, 0.6 * half_w_mm),
                        centre_y_mm + sym(rng, 0.6 * half_h_mm),
                        sym(rng, 0.8),
                        uni(rng, 1.5, 4.0),
                    );
                }
                face.tongue = Some(Tongue {
                    centre_y_mm,
                    half_w_mm,
                    half_h_mm,
                    top_z_mm: edge_mid_z_mm - uni(rng, (face.rim_depth_mm + 1.0).max(7.0), 16.0),
                    fall_mm: uni(rng, 6.0, 12.0),
                    groove_mm: uni(rng, 0.4, 1.2),
                    bumps,
                });
            }
        }
        let z_top = face.skin_offset_mm + face.nose.protrusion_mm + 2.0;
        let z_lips = face.edge_mid_z_mm + rise_u + (p_l - p_u) + 3.0;
        face.z_range_mm = [
            -(face.face_depth_mm + face.chin_roll_mm + 10.0).max(50.0),
            z_top.max(z_lips),
        ];
        face
    }

    /// Y of the lip line at column `|x|` (closed mouth, or lateral to the opening), mm.
    fn line_y(&self, ax: f64, corner_y: f64) -> f64 {
        if self.contour.is_some() {
            let span = (self.half_w_mm - self.corner_half_w_mm).max(1e-6);
            let u = ((ax - self.corner_half_w_mm) / span).clamp(0.0, 1.0);
            corner_y + self.smile_mm * u.powf(1.5)
        } else {
            let xi = ax / self.half_w_mm;
            self.line_c_mm * xi * xi + self.line_dip_mm * ((-(ax / 4.0).powi(2)).exp() - 1.0)
        }
    }

    /// Height of the inner contour at (`x`, `y`) on it (or inside it), mm:
    /// `d (m - (x/a)^2) + tilt (y - mean_y)`, zero on average along the contour and
    /// uncorrelated with Y, so the contour's least-squares plane is the mouth plane.
    fn contour_z(&self, x: f64, y: f64) -> f64 {
        let xi = x / self.corner_half_w_mm.max(1e-9);
        self.bowl_depth_mm * (self.bowl_mean_xi2 - xi * xi)
            + self.bowl_tilt * (y - self.bowl_mean_y_mm)
    }

    /// Height of the lip line at column `|x|`, mm (`corner_y`: Y of the opening's corners).
    fn line_z(&self, ax: f64, corner_y: f64) -> f64 {
        if self.contour.is_some() {
            let z_corner = self.contour_z(self.corner_half_w_mm, corner_y);
            let span = (self.half_w_mm - self.corner_half_w_mm).max(1e-6);
            let u = ((ax - self.corner_half_w_mm) / span).clamp(0.0, 1.0);
            z_corner + (self.line_corner_z_mm - z_corner) * u.powf(self.line_power.min(1.6))
        } else {
            self.line_corner_z_mm * (ax / self.half_w_mm).powf(self.line_power)
        }
    }

    /// Height of the bare skin ellipsoid at (`x`, `y`), or [`NO_SURFACE_MM`] beyond it, mm.
    fn ellipsoid(&self, x: f64, y: f64) -> f64 {
        let [inv_x2, inv_up2, inv_low2] = self.inv_semi_axes2;
        let arg = 1.0 - x * x * inv_x2 - y * y * if y < 0.0 { inv_up2 } else { inv_low2 };
        if arg <= 1e-6 {
            return NO_SURFACE_MM;
        }
        self.skin_offset_mm + self.face_depth_mm * (arg.sqrt() - 1.0)
    }

    /// Skin height (no lips, no opening) at (`x`, `y`), or [`NO_SURFACE_MM`] off the face, mm.
    pub fn skin(&self, x: f64, y: f64) -> f64 {
        if y >= self.menton_y_mm {
            return NO_SURFACE_MM;
        }
        let mut z = self.ellipsoid(x, y);
        if z <= NO_SURFACE_MM {
            return NO_SURFACE_MM;
        }
        let roll_start = self.menton_y_mm - self.chin_roll_len_mm;
        if y > roll_start {
            let u = (y - roll_start) / self.chin_roll_len_mm;
            z -= self.chin_roll_mm * u * u;
        }
        if y > self.sulcus.0 - 15.0 && x.abs() < 45.0 {
            let (sy, sd, sw) = self.sulcus;
            z -= sd * bell((y - sy) / sw) * window4(x / 30.0);
            let (py, ph) = self.pogonion;
            z += ph * bell((y - py) / 9.0) * bell(x / 16.0);
        }
        let border = self.upper_border_mid_y_mm;
        if y < border + 1.0 && y > self.nose.subnasale_y_mm - 2.0 && x.abs() < 12.0 {
            let window = smoothstep(
                self.nose.subnasale_y_mm - 2.0,
                self.nose.subnasale_y_mm + 2.0,
                y,
            ) * (1.0 - smoothstep(border - 2.0, border + 1.0, y));
            z -= self.philtrum_mm * bell(x / 3.5) * window;
        }
        if y < self.nose.subnasale_y_mm && y > self.nose.root_y_mm - 20.0 {
            z += self.nose.height(x, y);
        }
        z
    }

    /// The lip's rise from its edge to its crest, `sin(pi/2 x^k)` for `x` in `[0, 1]`.
    fn rise(&self, x: f64) -> f64 {
        let f = x.clamp(0.0, 1.0) * RISE_SAMPLES as f64;
        let i = (f as usize).min(RISE_SAMPLES - 1);
        let w = f - i as f64;
        self.rise_table[i] + w * (self.rise_table[i + 1] - self.rise_table[i])
    }

    /// Column values at `|x|` (`ax <= W/2`).
    fn column(&self, ax: f64) -> Column {
        let f = (ax / self.half_w_mm * (COLUMN_SAMPLES - 1) as f64)
            .clamp(0.0, (COLUMN_SAMPLES - 1) as f64);
        let i = (f.floor() as usize).min(COLUMN_SAMPLES - 2);
        let w = f - i as f64;
        let c = &self.columns;
        let lerp = |v: &[f64]| v[i] + w * (v[i + 1] - v[i]);
        Column {
            in_upper: lerp(&c.in_upper),
            in_lower: lerp(&c.in_lower),
            split: lerp(&c.split),
            out_upper: lerp(&c.out_upper),
            out_lower: lerp(&c.out_lower),
            edge_z_upper: lerp(&c.edge_z_upper),
            edge_z_lower: lerp(&c.edge_z_lower),
            prot_upper: lerp(&c.prot_upper),
            prot_lower: lerp(&c.prot_lower),
        }
    }

    /// Height of the face at (`x`, `y`) in the mouth frame, mm, and what is there; the height
    /// is [`NO_SURFACE_MM`] off the face.
    pub fn surface(&self, x: f64, y: f64) -> (f64, Surface) {
        let skin = self.skin(x, y);
        if skin <= NO_SURFACE_MM {
            return (NO_SURFACE_MM, Surface::Nothing);
        }
        let ax = x.abs();
        if ax >= self.half_w_mm || y < self.lip_y_range_mm[0] || y > self.lip_y_range_mm[1] {
            return (skin, Surface::Skin);
        }
        let col = self.column(ax);
        let d_in = match &self.contour {
            Some(c) => {
                let (s, rn) = c.locate(x, y);
                if s > 0.0 {
                    return self.interior(x, y, s, rn, self.contour_z(x, y));
                }
                if ax >= c.half_width_mm {
                    (-s).min((y - col.split).abs())
                } else {
                    -s
                }
            }
            None => (y - col.split).abs(),
        };
        let upper = y < col.split;
        let d_out = if upper {
            y - col.out_upper
        } else {
            col.out_lower - y
        };
        if d_out <= 0.0 {
            return (skin, Surface::Skin);
        }
        let t = d_in / (d_in + d_out);
        let (tp, prot, edge_z) = if upper {
            (self.crest_upper, col.prot_upper, col.edge_z_upper)
        } else {
            (self.crest_lower, col.prot_lower, col.edge_z_lower)
        };
        let z = if t < tp {
            let crest = skin + prot;
            edge_z + (crest - edge_z) * self.rise(t / tp)
        } else {
            let c = (FRAC_PI_2 * (t - tp) / (1.0 - tp)).cos();
            skin + prot * c * c
        };
        (z, Surface::Lip)
    }

    /// Inside the opening: wall, cavity, teeth and tongue, whichever is highest.
    fn interior(&self, x: f64, y: f64, s: f64, rn: f64, edge_z: f64) -> (f64, Surface) {
        let steep = (1.25 * self.wall_drop_mm / self.wall_width_mm).max(5.0);
        let wall = if s <= self.wall_width_mm {
            {
                let x = s / self.wall_width_mm;
                edge_z - self.wall_drop_mm * x * x.sqrt().sqrt()
            }
        } else {
            edge_z - self.wall_drop_mm - steep * (s - self.wall_width_mm)
        };
        let mut best = (wall, Surface::InnerWall);
        // Near the rim the cavity stays close to its rim depth (cheeks, gums, tongue sides),
        // then deepens towards the centre.
        let fill = smoothstep(0.0, 1.0, 1.0 - rn);
        let cavity = edge_z - self.rim_depth_mm - (self.centre_depth_mm - self.rim_depth_mm) * fill;
        if cavity > best.0 {
            best = (cavity, Surface::Cavity);
        }
        for teeth in &self.teeth {
            if let Some(z) = teeth.surface(x, y) {
                if z > best.0 {
                    best = (z, Surface::Teeth);
                }
            }
        }
        if let Some(z) = self.tongue.as_ref().and_then(|t| t.surface(x, y)) {
            if z > best.0 {
                best = (z, Surface::Tongue);
            }
        }
        best
    }

    /// Height of the top and bottom middle of the inner contour (the lip line's middle when
    /// closed), mm: the reference for "behind the lip edge".
    pub fn edge_mid_z_mm(&self) -> f64 {
        self.edge_mid_z_mm
    }

    /// Range of heights the face can take, `[lowest, highest]`, mm (for the ray caster's slab).
    pub fn z_range_mm(&self) -> [f64; 2] {
        self.z_range_mm
    }

    /// A conservative envelope of the face for the ray caster: the surface never rises above
    /// the skin ellipsoid (semi-axes `[X, Y, Z]`, centre `[0, 0, cz]`, using the larger of the
    /// upper and lower Y semi-axes) raised by `raise` mm, except inside the nose box
    /// `[x_min, x_max, y_min, y_max, z_max]`. Returns `(semi_axes, cz + raise, nose_box)`.
    pub fn envelope(&self) -> ([f64; 3], f64, [f64; 5]) {
        let raise = self.protrusion_mm[1] + self.pogonion.1 + 3.0;
        let ay = self.face_half_h_up_mm.max(self.face_half_h_low_mm);
        let cz = self.skin_offset_mm - self.face_depth_mm;
        let nose_top = self.skin_offset_mm + self.nose.protrusion_mm + 1.0;
        (
            [self.face_half_w_mm, ay, self.face_depth_mm],
            cz + raise,
            [
                -26.0,
                26.0,
                self.nose.root_y_mm - 20.0,
                self.nose.subnasale_y_mm,
                nose_top,
            ],
        )
    }

    /// Bounding box of the face in the mouth plane, `[x_min, x_max, y_min, y_max]`, mm.
    pub fn footprint_mm(&self) -> [f64; 4] {
        [
            -self.face_half_w_mm,
            self.face_half_w_mm,
            -self.face_half_h_up_mm,
            self.menton_y_mm,
        ]
    }

    /// The outer lip border as a closed polyline (upper border left to right, lower border
    /// right to left), `n` points per border, in the mouth frame with heights, mm.
    pub fn outer_border(&self, n: usize) -> Vec<[f64; 3]> {
        let mut pts = Vec::with_capacity(2 * n);
        for k in 0..n {
            let x = -self.half_w_mm + 2.0 * self.half_w_mm * k as f64 / (n - 1) as f64;
            let y = self.column(x.abs()).out_upper;
            pts.push([x, y, self.surface(x, y).0]);
        }
        for k in 0..n {
            let x = self.half_w_mm - 2.0 * self.half_w_mm * k as f64 / (n - 1) as f64;
            let y = self.column(x.abs()).out_lower;
            pts.push([x, y, self.surface(x, y).0]);
        }
        pts
    }

    /// The inner lip contour as `n` points equally spaced by arc length (closed: the lip line,
    /// corner to corner, equally spaced in X), in the mouth frame with their heights, mm.
    pub fn inner_contour(&self, n: usize) -> Vec<[f64; 3]> {
        match &self.contour {
            Some(c) => {
                // Equally spaced by arc length, from the right corner through the lower half.
                let pts = &c.points_mm;
                let m = pts.len();
                let seg: Vec<f64> = (0..m)
                    .map(|k| {
                        (pts[(k + 1) % m][0] - pts[k][0]).hypot(pts[(k + 1) % m][1] - pts[k][1])
                    })
                    .collect();
                let total: f64 = seg.iter().sum();
                let (mut k, mut walked) = (0usize, 0.0f64);
                (0..n)
                    .map(|j| {
                        let target = total * j as f64 / n as f64;
                        while k + 1 < m && walked + seg[k] < target {
                            walked += seg[k];
                            k += 1;
                        }
                        let w = if seg[k] > 0.0 {
                            ((target - walked) / seg[k]).clamp(0.0, 1.0)
                        } else {
                            0.0
                        };
                        let (p, q) = (pts[k], pts[(k + 1) % m]);
                        let (x, y) = (p[0] + w * (q[0] - p[0]), p[1] + w * (q[1] - p[1]));
                        [x, y, self.contour_z(x, y)]
                    })
                    .collect()
            }
            None => (0..n)
                .map(|k| {
                    let x = -self.half_w_mm + 2.0 * self.half_w_mm * k as f64 / (n - 1) as f64;
                    let col = self.column(x.abs());
                    [x, col.split, col.edge_z_upper]
                })
                .collect(),
        }
    }

    /// Upper lip crest point at column `x` (mouth frame), mm.
    pub fn upper_lip_point(&self, x: f64) -> [f64; 3] {
        let col = self.column(x.abs().min(self.half_w_mm));
        let y = col.in_upper + self.crest_upper * (col.out_upper - col.in_upper);
        [x, y, self.surface(x, y).0]
    }

    /// Lower lip crest point at column `x` (mouth frame), mm.
    pub fn lower_lip_point(&self, x: f64) -> [f64; 3] {
        let col = self.column(x.abs().min(self.half_w_mm));
        let y = col.in_lower + self.crest_lower * (col.out_lower - col.in_lower);
        [x, y, self.surface(x, y).0]
    }

    /// Y of the opening's bottom at X = 0 (closed: of the lip line), mm.
    pub fn opening_bottom_y_mm(&self) -> f64 {
        self.columns.in_lower[0]
    }

    /// Y of the lower lip's outer border at X = 0, mm.
    pub fn lower_border_y_mm(&self) -> f64 {
        self.columns.out_lower[0]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::scene_rng;

    #[test]
    fn contour_has_the_drawn_size_and_zero_mean_depth() {
        for seed in 0..40 {
            let mut rng = scene_rng(seed, 0);
            let state = if seed % 2 == 0 {
                MouthState::Open
            } else {
                MouthState::HalfOpen
            };
            let face = FaceModel::sample(state, &mut rng);
            let c = face.contour.as_ref().unwrap();
            let (mut xmin, mut xmax, mut ymin, mut ymax) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
            for p in &c.points_mm {
                xmin = xmin.min(p[0]);
                xmax = xmax.max(p[0]);
                ymin = ymin.min(p[1]);
                ymax = ymax.max(p[1]);
            }
            assert!((xmax - xmin - face.opening_mm[0]).abs() < 1e-9);
            assert!((ymax - ymin - face.opening_mm[1]).abs() < 1e-9);
            assert!(
                (xmax + xmin).abs() < 1e-9 && (ymax + ymin).abs() < 1e-9,
                "bbox-centred"
            );
            // Zero arc-length mean depth of the bowl.
            let pts = face.inner_contour(c.points_mm.len());
            let (mut len, mut acc) = (0.0, 0.0);
            for k in 0..pts.len() {
                let (p, q) = (pts[k], pts[(k + 1) % pts.len()]);
                let seg = (q[0] - p[0]).hypot(q[1] - p[1]);
                len += seg;
                acc += seg * 0.5 * (p[2] + q[2]);
            }
            assert!((acc / len).abs() < 1e-3);
            // Depth uncorrelated with Y along the contour: its least-squares plane is Z = 0.
            let pts = face.inner_contour(720);
            let n = pts.len() as f64;
            let (my, mz) = (
                pts.iter().map(|p| p[1]).sum::<f64>() / n,
                pts.iter().map(|p| p[2]).sum::<f64>() / n,
            );
            let cov = pts.iter().map(|p| (p[1] - my) * (p[2] - mz)).sum::<f64>() / n;
            assert!(cov.abs() < 0.02, "seed {seed}: cov(y, z) = {cov}");
            // Corners behind the top and bottom middle.
            let corner = face.surface(c.half_width_mm - 0.01, c.corner_y_mm).0;
            assert!(corner < face.edge_mid_z_mm() - 0.5, "seed {seed}");
        }
    }

    #[test]
    fn lip_edge_is_continuous_across_the_contour() {
        for seed in 0..20 {
            let mut rng = scene_rng(seed, 0);
            let face = FaceModel::sample(MouthState::Open, &mut rng);
            let c = face.contour.as_ref().unwrap();
            for k in (0..c.points_mm.len()).step_by(37) {
                let p = c.points_mm[k];
                let rho = p[0].hypot(p[1]);
                let (u, v) = (p[0] / rho, p[1] / rho);
                let outside = face.surface(p[0] + 0.05 * u, p[1] + 0.05 * v).0;
                let inside = face.surface(p[0] - 0.05 * u, p[1] - 0.05 * v).0;
                assert!(
                    (outside - inside).abs() < 0.8,
                    "seed {seed} k {k}: {outside} vs {inside}"
                );
            }
        }
    }

    #[test]
    fn lower_lip_protrudes_more_than_upper() {
        for seed in 0..20 {
            let mut rng = scene_rng(seed, 0);
            let face = FaceModel::sample(MouthState::Closed, &mut rng);
            let lower = face.lower_lip_point(0.0)[2];
            let upper = face.upper_lip_point(0.0)[2];
            let col = face.column(0.0);
            assert!(lower > upper, "seed {seed}: lower {lower} upper {upper}");
            // The groove: the line is behind both crests by at least 1 mm.
            let line = face.surface(0.0, col.split).0;
            assert!(
                upper - line > 0.9 && lower - line > 0.9,
                "groove {line} {upper} {lower}"
            );
        }
    }
}
