//! The `robust` mode: what a careful engineer ships on top of FP-MODs.
//!
//! 1. **Face gate** ([`gate`]): background that leaked into the mask is cut by depth clusters;
//!    a bounded RANSAC plane finds the lip ring.
//! 2. **Lip surface**: a quadric height field over the ring's plane, refitted on the points in
//!    an asymmetric band around it. Points well behind it are the oral cavity (and the inner
//!    wall of the lips), points in front are an occluder (spoon) or flying pixels.
//! 3. **Open / half-open** ([`contour`]): the inner lip contour is traced sector by sector,
//!    fitted with a direct (Halir-Flusser) ellipse or a Hyper circle, refined geometrically,
//!    trimmed, traced again in the ellipse's own coordinates and refitted. The posture plane is
//!    fitted to the 3D contour with a symmetric bowl term (the corners of the inner contour lie
//!    deeper than its top and bottom), so a missing arc does not tilt it. A circle has no axis:
//!    an open mouth's corner axis is where that bowl lies deepest ([`Bowl::corner_axis`]).
//! 4. **Closed** ([`closed`]): the lip line is the groove on the lip surface; the centre is
//!    its middle between the corners. The normal is the outer lip border's plane (on the skin,
//!    past the lips' asymmetry), refitted to the points behind it when lip points lie behind
//!    it (the far lip's border hidden behind its crest); the lip surface's normal at the
//!    centre when there is no usable border.
//! 5. **Skin** ([`skin_check`], after the estimate, with a skin ring): the plane of the skin
//!    around the mask, turned up by a face prior (it faces below the mouth's normal) and
//!    brought back towards the line of sight (it turns further than the face), checks the
//!    facing and is blended with it. An estimate centred far in front of that plane fitted
//!    a spoon in the lips' place, and is made again without what lies in front
//!    ([`skin_front`]).
//!
//! Every stage is bounded: fixed bin counts, fixed iteration caps, a few passes over the cloud.

pub(crate) mod closed;
pub(crate) mod components;
pub(crate) mod contour;
pub(crate) mod gate;
pub(crate) mod skin_check;
pub(crate) mod skin_front;

use crate::error::{Degeneracy, Error};
use crate::estimate::{Estimate, Mode, Model, PointCounts, Quality, QualityFlags, SpatialConic};
use crate::fit::circle::{self, Circle2};
use crate::fit::ellipse::{self, Ellipse2};
use crate::fit::quadric::{self, FitMetrics, QuadricSurface};
use crate::geom::{dot, normalize, scale, towards_camera, Frame};
use crate::pose::{angle_between_rad, Pose};
use crate::state::{self, MouthState, StateEvidence, StatePolicy, StateSource};
use crate::voxel::Voxel;
use contour::{Contour, Normaliser, Side, BEHIND_MM, BINS, FRONT_MM};
use gate::DepthGate;

/// Points this far behind the lip surface are oral cavity, mm.
const CAVITY_MM: f32 = BEHIND_MM + 0.5;
/// Score factor of an estimate with an occluder in front of the lips (takes it below
/// [`Quality::LOW`]).
const OCCLUDED_SCORE_FACTOR: f32 = 0.45;
/// Score factor of an inconsistent estimate (takes it below [`Quality::LOW`]).
const INCONSISTENT_SCORE_FACTOR: f32 = 0.45;
/// Cavity fraction above which a closed-mouth estimate is inconsistent (clean closed mouths
/// measured up to 0.14: the groove and the stereo shadow).
const CLOSED_MAX_CAVITY_FRACTION: f32 = 0.2;
/// Inner-contour and outer-border normals further apart than this are inconsistent (14°).
const INNER_OUTER_MAX_RAD: f32 = 0.2443;
/// Weight of the outer border's normal in a half-open mouth's posture (the inner contour's
/// gets the rest). First measured on two synthetic dev sets (71 clean half-open mouths): 1.0
/// gave a mean error of 2.88°, 0.8 2.36°, 0.5 3.01°, 0.0 5.72°. Since the lower lip's contour
/// follows its edge ([`contour`], seventh session) the inner contour is the better half: on
/// 308 clean development half-open mouths 0.8 gives 2.26°, 0.7 2.11°, 0.6 2.08°, 0.5 2.11°;
/// with poor segmentation (78) 4.15, 3.76, 3.64, 3.75°.
const HALF_OPEN_OUTER_WEIGHT: f32 = 0.6;
/// Behind-the-surface limits of the successive lip-surface refits, mm.
const SURFACE_BEHIND_SCHEDULE_MM: [f32; 4] = [3.0, 2.0, 1.5, 1.5];
/// Iteration cap of the geometric ellipse/circle refinements.
const REFINE_MAX_ITER: u32 = 25;
/// Contour points farther than this from the fitted curve are trimmed (or 3 RMS), mm.
const TRIM_MIN_MM: f32 = 1.5;
/// A contour needs at least this many traced sectors.
const MIN_CONTOUR: usize = 10;

/// What stage 1 and 2 found out about a cloud.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Analysis {
    pub gate: DepthGate,
    pub frame: Frame,
    pub surface: QuadricSurface,
    pub surface_metrics: FitMetrics,
    pub gated: u32,
    pub surface_points: u32,
    pub front_points: u32,
    pub cavity_points: u32,
    pub surface_centroid: [f32; 2],
    pub cavity_centroid: [f32; 2],
}

impl Analysis {
    fn residual(&self, p: [f32; 3]) -> Option<f32> {
        if !self.gate.contains(p) {
            return None;
        }
        Some(self.surface.residual_mm(p))
    }
    fn is_surface(&self, p: [f32; 3]) -> bool {
        self.residual(p)
            .is_some_and(|r| (-BEHIND_MM..=FRONT_MM).contains(&r))
    }
    fn cavity_fraction(&self) -> f32 {
        self.cavity_points as f32 / self.gated.max(1) as f32
    }
    /// Are many points still in front of the lip surface (an occluder that touches the lips,
    /// which the connected-component split could not take away)?
    fn occluder_in_front(&self) -> bool {
        self.front_points as f32 > 0.03 * self.gated as f32
    }
}

/// A lip surface whose height at the lip frame's origin (the ring plane's centroid, on the
/// mouth) lies more than this behind the ring plane has sagged into the opening, mm. Lips
/// stand in front of their ring plane there: on 588 clean development openings the height
/// was above +1 mm on 533 (median centre error 0.78 mm) and below -3 mm on 7, four of them
/// with the contour traced on a tongue close behind the lips (centre 7.5-11 mm off;
/// `docs/DEVELOPING.md`, sixteenth session).
const SAG_TRIGGER_MM: f32 = 2.5;
/// ... and then it is fitted again without the points more than this behind the ring plane,
/// mm. Chosen on the nine development sets with the trigger (mean degrees, given state, open
/// mouths clean / poor segmentation / spoon): without 0.674 / 1.208 / 1.315; trigger 2.5 or
/// 2, floor **3**: 0.666 / 1.196 / 1.294; floor 2: 0.669 / 1.205 / 1.296. No closed mouth's
/// normal moved; of the half-open ones on 18 sets three did, by 0.17° at most.
const SAG_FLOOR_MM: f32 = 3.0;

/// The lip surface among the gated points (`local`: their lip-frame coordinates), from the
/// ring plane's band, then refitted in front-biased bands. Points lower than `floor_mm` in
/// the lip frame (negative: behind the ring plane) are left out of every fit.
fn lip_surface<I: Iterator<Item = [f32; 3]> + Clone>(
    local: &impl Fn() -> I,
    frame: &Frame,
    floor_mm: f32,
) -> Result<(QuadricSurface, FitMetrics), Error> {
    let band = gate::PLANE_BAND_MM + 1.0;
    let local = || local().filter(|l| l[2] >= floor_mm);
    // The refits take the first fit's scale for their normal equations: one pass each.
    let (mut surface, scale_mm) = quadric::fit_surface_only_local_scaled(
        local().filter(|l| libm::fabsf(l[2]) < band),
        frame,
    )?;
    // Front-biased refits: the band behind the surface narrows, so that the cavity rim and
    // the inner lip wall stop pulling the lip surface back into the opening. Only the last
    // fit's metrics are kept.
    const REFITS: usize = SURFACE_BEHIND_SCHEDULE_MM.len();
    let last = SURFACE_BEHIND_SCHEDULE_MM[REFITS - 1];
    for &behind in &SURFACE_BEHIND_SCHEDULE_MM[..REFITS - 1] {
        let s = surface;
        surface = quadric::refit_surface_only_local(
            local().filter(|l| (-behind..=FRONT_MM).contains(&s.residual_local_mm(*l))),
            frame,
            scale_mm,
        )?;
    }
    let s = surface;
    quadric::refit_surface_local(
        local().filter(|l| (-last..=FRONT_MM).contains(&s.residual_local_mm(*l))),
        frame,
        scale_mm,
    )
}

/// Stages 1 and 2: gate, lip-ring plane, lip frame, lip surface, point classes. Never
/// inlined, so that its working memory (the depth histogram, RANSAC's samples) is off the
/// stack before the contour and closed-mouth stages start.
#[inline(never)]
pub(crate) fn analyse(cells: &[Voxel]) -> Result<Analysis, Error> {
    let gate = gate::depth_gate(cells)?;
    let mut gate = gate;
    let ring = gate::ransac_plane(cells, &gate)?;
    let ring = gate::focus(cells, &mut gate, &ring)?;
    let v = ring.eigenvalues_mm2;
    // Mouth width direction: the ring's largest spread if it is clearly elongated, else the
    // camera's x axis projected into the plane. Sign: towards camera +x.
    let mut x_hint = if v[2] > 1.3 * v[1] {
        ring.axes[2]
    } else {
        [1.0, 0.0, 0.0]
    };
    if x_hint[0] < 0.0 {
        x_hint = [-x_hint[0], -x_hint[1], -x_hint[2]];
    }
    let frame = Frame::from_normal(ring.plane.point_mm, ring.plane.normal, x_hint)
        .ok_or(Error::Degenerate(Degeneracy::NoSurface))?;
    let pts = || {
        cells
            .iter()
            .map(|c| c.centroid_mm())
            .filter(|p| gate.contains(*p))
    };
    // Each selection is made on the points' lip-frame coordinates, which the fits take as
    // they are (one conversion per point and pass).
    let local = || pts().map(|p| frame.to_local(p));
    // A lip surface sagging far behind the ring plane at the mouth took in a tongue or
    // cavity floor close behind the lips: fitted again without what lies behind the plane
    // (the first fit is kept if too little is left for that).
    let fit = lip_surface(&local, &frame, f32::NEG_INFINITY)?;
    let (surface, metrics) = if fit.0.height_mm(0.0, 0.0) < -SAG_TRIGGER_MM {
        lip_surface(&local, &frame, -SAG_FLOOR_MM).unwrap_or(fit)
    } else {
        fit
    };
    let mut a = Analysis {
        gate,
        frame,
        surface,
        surface_metrics: metrics,
        gated: 0,
        surface_points: 0,
        front_points: 0,
        cavity_points: 0,
        surface_centroid: [0.0; 2],
        cavity_centroid: [0.0; 2],
    };
    let (mut s_sum, mut c_sum) = ([0.0f32; 2], [0.0f32; 2]);
    for l in local() {
        a.gated += 1;
        let r = surface.residual_local_mm(l);
        if r > FRONT_MM {
            a.front_points += 1;
        } else if r >= -BEHIND_MM {
            a.surface_points += 1;
            s_sum = [s_sum[0] + l[0], s_sum[1] + l[1]];
        } else if r < -CAVITY_MM {
            a.cavity_points += 1;
            c_sum = [c_sum[0] + l[0], c_sum[1] + l[1]];
        }
    }
    if a.surface_points < 6 {
        return Err(Error::TooFewPoints {
            needed: 6,
            got: a.surface_points,
        });
    }
    let ns = a.surface_points as f32;
    a.surface_centroid = [s_sum[0] / ns, s_sum[1] / ns];
    if a.cavity_points > 0 {
        let nc = a.cavity_points as f32;
        a.cavity_centroid = [c_sum[0] / nc, c_sum[1] / nc];
    }
    Ok(a)
}

/// An ellipse or a circle fitted to the traced contour.
#[derive(Debug, Clone, Copy)]
enum Curve {
    Ellipse(Ellipse2),
    Circle(Circle2),
}

impl Curve {
    /// Orthogonal distance from a point to the curve, mm, as a function: an ellipse's
    /// rotation is worked out once for all the points measured with it.
    fn distance_fn(&self) -> impl Fn([f32; 2]) -> f32 {
        enum Prepared {
            Ellipse(ellipse::PreparedEllipse),
            Circle(Circle2),
        }
        let prepared = match *self {
            Curve::Ellipse(e) => Prepared::Ellipse(e.prepared()),
            Curve::Circle(c) => Prepared::Circle(c),
        };
        move |p| match &prepared {
            Prepared::Ellipse(e) => e.distance_mm(p),
            Prepared::Circle(c) => c.distance_mm(p),
        }
    }
    fn normaliser(&self) -> Normaliser {
        match self {
            Curve::Ellipse(e) => {
                let (sin, cos) = crate::math::sin_cos(e.angle_rad);
                Normaliser {
                    centre: e.centre_mm,
                    cos,
                    sin,
                    a_mm: e.semi_major_mm.max(1.0),
                    b_mm: e.semi_minor_mm.max(1.0),
                }
            }
            Curve::Circle(c) => Normaliser {
                a_mm: c.radius_mm.max(1.0),
                b_mm: c.radius_mm.max(1.0),
                ..Normaliser::circle(c.centre_mm)
            },
        }
    }
    fn centre(&self) -> [f32; 2] {
        match self {
            Curve::Ellipse(e) => e.centre_mm,
            Curve::Circle(c) => c.centre_mm,
        }
    }
    /// (semi-major, semi-minor), mm.
    fn semi_axes_mm(&self) -> (f32, f32) {
        match self {
            Curve::Ellipse(e) => (e.semi_major_mm, e.semi_minor_mm),
            Curve::Circle(c) => (c.radius_mm, c.radius_mm),
        }
    }
}

fn uv(p: [f32; 3]) -> [f32; 2] {
    [p[0], p[1]]
}

/// Fits the curve to the traced contour, refines it, trims outliers and refits.
fn fit_curve(contour: &mut Contour, circle_model: bool) -> Result<(Curve, f32), Error> {
    let mut curve = fit_once(contour, circle_model)?;
    for _ in 0..2 {
        let rms = contour_rms(contour, &curve);
        let limit = (3.0 * rms).max(TRIM_MIN_MM);
        let mut trimmed = false;
        let distance_mm = curve.distance_fn();
        for b in 0..BINS {
            if contour.traced[b] && distance_mm(uv(contour.points[b])) > limit {
                contour.traced[b] = false;
                trimmed = true;
            }
        }
        if !trimmed {
            break;
        }
        curve = fit_once(contour, circle_model)?;
    }
    Ok((curve, contour_rms(contour, &curve)))
}

fn fit_once(contour: &Contour, circle_model: bool) -> Result<Curve, Error> {
    if contour.count() < MIN_CONTOUR {
        return Err(Error::Degenerate(Degeneracy::NoContour));
    }
    let pts = contour.iter().map(uv);
    Ok(if circle_model {
        let c = circle::fit_hyper(pts.clone())?;
        Curve::Circle(
            circle::refine_geometric(pts, c, REFINE_MAX_ITER)
                .map(|r| r.0)
                .unwrap_or(c),
        )
    } else {
        let e = ellipse::fit_direct(pts.clone())?;
        Curve::Ellipse(
            ellipse::refine_geometric(pts, e, REFINE_MAX_ITER)
                .map(|r| r.0)
                .unwrap_or(e),
        )
    })
}

fn contour_rms(contour: &Contour, curve: &Curve) -> f32 {
    let (mut s, mut n) = (0.0f32, 0u32);
    let distance_mm = curve.distance_fn();
    for p in contour.iter() {
        let d = distance_mm(uv(p));
        s += d * d;
        n += 1;
    }
    if n == 0 {
        0.0
    } else {
        crate::math::sqrt(s / n as f32)
    }
}

/// Terms of the contour-plane model (see [`contour_plane`]).
const PLANE_TERMS: usize = 5;

/// The posture plane of the 3D contour: `w = α + β du + γ dv + κ e1² + μ e1 e2` around the
/// curve's centre, `e1`, `e2` along the curve's axes. The quadratic terms absorb the bowl of
/// the inner contour (corners deeper than top and bottom) whatever its axis, so that a
/// partially traced contour does not tilt the plane; on a closed curve `e2²` is a combination
/// of `1` and `e1²` and is left out. Falls back to the plane alone when the quadratic terms
/// are not determined.
fn contour_plane(
    contour: &mut Contour,
    centre: [f32; 2],
    axis: (f32, f32),
) -> Result<ContourPlane, Error> {
    type M = nalgebra::SMatrix<f32, PLANE_TERMS, PLANE_TERMS>;
    type V = nalgebra::SVector<f32, PLANE_TERMS>;
    let basis = |p: [f32; 3], s: f32, with_bowl: bool| -> V {
        let (du, dv) = ((p[0] - centre[0]) / s, (p[1] - centre[1]) / s);
        let e1 = du * axis.0 + dv * axis.1;
        let e2 = -du * axis.1 + dv * axis.0;
        let k = if with_bowl { 1.0 } else { 0.0 };
        V::from([1.0, du, dv, k * e1 * e1, k * e1 * e2])
    };
    let solve = |contour: &Contour, with_bowl: bool| -> Option<([f32; PLANE_TERMS], f32)> {
        let mut s2 = 0.0f32;
        let mut n = 0u32;
        for p in contour.iter() {
            let (du, dv) = (p[0] - centre[0], p[1] - centre[1]);
            s2 += du * du + dv * dv;
            n += 1;
        }
        if n < 8 {
            return None;
        }
        let s = crate::math::sqrt(s2 / n as f32).max(1.0e-3);
        let mut ata = M::zeros();
        let mut atb = V::zeros();
        for p in contour.iter() {
            let row = basis(p, s, with_bowl);
            ata += row * row.transpose();
            atb += row * p[2];
        }
        if !with_bowl {
            ata[(3, 3)] = 1.0;
            ata[(4, 4)] = 1.0;
        }
        let trace = ata.trace();
        let chol = ata.cholesky()?;
        let l = chol.l_dirty();
        let min_pivot = (0..PLANE_TERMS)
            .map(|i| l[(i, i)] * l[(i, i)])
            .fold(f32::INFINITY, f32::min);
        if !(min_pivot > 2.0e-3 * trace) {
            return None;
        }
        let x = chol.solve(&atb);
        let c: [f32; PLANE_TERMS] = x.into();
        c.iter().all(|v| v.is_finite()).then_some((c, s))
    };
    let model = |c: &([f32; PLANE_TERMS], f32), p: [f32; 3]| basis(p, c.1, true).dot(&V::from(c.0));
    // The bowl terms need most of the closed curve; on a short arc they trade off against the
    // tilt.
    let fit = |contour: &Contour| {
        let full = 5 * contour.count() >= 3 * BINS;
        full.then(|| solve(contour, true))
            .flatten()
            .or_else(|| solve(contour, false))
    };
    let mut c = fit(contour).ok_or(Error::Degenerate(Degeneracy::NoContour))?;
    let m = quadric::metrics(contour.iter(), |p| (p[2], model(&c, p)));
    let limit = (3.0 * m.rmse_mm).max(0.8);
    let mut trimmed = false;
    for b in 0..BINS {
        if contour.traced[b]
            && libm::fabsf(contour.points[b][2] - model(&c, contour.points[b])) > limit
        {
            contour.traced[b] = false;
            trimmed = true;
        }
    }
    if trimmed {
        c = fit(contour).ok_or(Error::Degenerate(Degeneracy::NoContour))?;
    }
    let metrics = quadric::metrics(contour.iter(), |p| (p[2], model(&c, p)));
    let (k, s) = c;
    let n = normalize([-k[1] / s, -k[2] / s, 1.0]).ok_or(Error::NonFiniteInput)?;
    Ok(ContourPlane {
        normal_local: n,
        w_centre_mm: k[0],
        bowl: Bowl {
            kappa: k[3],
            mu: k[4],
            scale_mm: s,
        },
        metrics,
    })
}

/// The bowl of [`contour_plane`]'s model along the axis it was fitted on (the curve's major
/// axis): `κ e1² + μ e1 e2`, `e1` and `e2` in units of `scale_mm` (both 0 when the plane was
/// fitted without the bowl terms).
#[derive(Debug, Clone, Copy)]
struct Bowl {
    /// The `κ e1²` term's coefficient, mm.
    kappa: f32,
    /// The `μ e1 e2` term's coefficient, mm.
    mu: f32,
    /// The contour's RMS distance from its centre, mm (the unit of `e1` and `e2`).
    scale_mm: f32,
}

/// A bowl shallower than this at the contour's RMS radius gives no corner axis
/// ([`Bowl::corner_axis`]), mm.
const BOWL_AXIS_MIN_MM: f32 = 0.5;

/// Arc-length samples of [`Bowl::mean_on_ellipse_mm`].
const RIM_SAMPLES: usize = 64;

impl Bowl {
    /// The in-plane direction (lip-frame `u`, `v`, unit, `u >= 0`) in which the bowl lies
    /// furthest behind its centre: the mouth's corner axis, for a contour that is nearly
    /// round (`κ e1² + μ e1 e2` on a circle is `κ/2 (1 + cos 2θ) + μ/2 sin 2θ`, deepest,
    /// at the least `w`, where `2θ` points along `(-κ, -μ)`). `axis` is the model's `e1`
    /// direction. `None` for a bowl shallower than [`BOWL_AXIS_MIN_MM`] or a non-finite one.
    fn corner_axis(&self, axis: (f32, f32)) -> Option<(f32, f32)> {
        let depth_mm = crate::math::hypot(self.kappa, self.mu);
        if !(depth_mm >= BOWL_AXIS_MIN_MM) || !depth_mm.is_finite() {
            return None;
        }
        let (cos_2t, sin_2t) = (-self.kappa / depth_mm, -self.mu / depth_mm);
        // Half the angle: cos θ >= 0, sin θ with the sign of sin 2θ.
        let cos_t = crate::math::sqrt(((1.0 + cos_2t) * 0.5).max(0.0));
        let sin_t = libm::copysignf(crate::math::sqrt(((1.0 - cos_2t) * 0.5).max(0.0)), sin_2t);
        let (u, v) = (
            axis.0 * cos_t - axis.1 * sin_t,
            axis.1 * cos_t + axis.0 * sin_t,
        );
        Some(if u < 0.0 { (-u, -v) } else { (u, v) })
    }

    /// The bowl's mean over the ellipse (semi-axes `a_mm` along the model's major axis, `b_mm`
    /// across, around its centre), weighted by arc length, mm: how far the contour's mean
    /// depth lies from its depth at the centre. The `μ e1 e2` term averages to zero on a
    /// centred ellipse. [`RIM_SAMPLES`] samples, the angle stepped by a rotation.
    fn mean_on_ellipse_mm(&self, a_mm: f32, b_mm: f32) -> f32 {
        let usable = |v: f32| v.is_finite() && v >= 0.0;
        if self.kappa == 0.0 || !(self.scale_mm > 0.0) || !usable(a_mm) || !usable(b_mm) {
            return 0.0;
        }
        let step = core::f32::consts::TAU / RIM_SAMPLES as f32;
        let (sin_step, cos_step) = crate::math::sin_cos(step);
        let (mut cos_t, mut sin_t) = (1.0f32, 0.0f32);
        let (mut sum, mut length) = (0.0f32, 0.0f32);
        for _ in 0..RIM_SAMPLES {
            let ds = crate::math::hypot(a_mm * sin_t, b_mm * cos_t);
            sum += ds * cos_t * cos_t;
            length += ds;
            (cos_t, sin_t) = (
                cos_t * cos_step - sin_t * sin_step,
                sin_t * cos_step + cos_t * sin_step,
            );
        }
        if !(length > 0.0) {
            return 0.0;
        }
        let e1_scale = a_mm / self.scale_mm;
        let mean = self.kappa * e1_scale * e1_scale * sum / length;
        if mean.is_finite() {
            mean
        } else {
            0.0
        }
    }
}

/// What [`contour_plane`] fitted.
#[derive(Debug, Clone, Copy)]
struct ContourPlane {
    /// The plane's normal, lip frame (not yet oriented).
    normal_local: [f32; 3],
    /// `α`: the model's depth at the curve's centre (lip-frame w, mm).
    w_centre_mm: f32,
    bowl: Bowl,
    metrics: FitMetrics,
}

impl ContourPlane {
    /// The depth (lip-frame w, mm) of the contour's plane at the curve's centre: the mean depth
    /// of the contour along the curve (semi-axes `a_mm`, `b_mm`), which is where the truth
    /// puts an opening's centre (docs/GROUND_TRUTH.md), not the depth of its top and bottom
    /// middle (`α`), which the bowl puts 0.3-2 mm in front of it.
    fn mean_depth_mm(&self, a_mm: f32, b_mm: f32) -> f32 {
        self.w_centre_mm + self.bowl.mean_on_ellipse_mm(a_mm, b_mm)
    }
}

/// The contour path for an open or half-open mouth (or the attempt, in auto mode).
struct ContourResult {
    curve: Curve,
    curve_rms_mm: f32,
    contour: Contour,
    evidence: StateEvidence,
}

/// Traces and fits the opening's inner contour ([`trace_ring`]). A conic with a semi-axis
/// beyond `max_semi_mm` ([`OPENING_MAX_SEMI_MM`], or unbounded) outlines no mouth: the direct
/// fit of a short arc (a spoon over most of the opening) that came out as a wide flat
/// ellipse rather than failing (seen: held-out `open_spoon_0004`, 141 x 58 mm, 63 mm off
/// centre and 22.8° off). It is [`Degeneracy::NoContour`], as a failed fit is: a given
/// opening then takes the partial estimate ([`partial_opening`]), auto mode a closed mouth.
/// (`skin_front` first fits without the bound: a wide conic on a spoon far in front of the
/// face is what tells it the spoon took the lips' place.)
fn trace_and_fit(
    cells: &[Voxel],
    a: &Analysis,
    circle_model: Option<bool>,
    max_semi_mm: f32,
) -> Result<ContourResult, Error> {
    let r = trace_ring(cells, a, Side::Inner, opening_seed(a), circle_model)?;
    // `!(x <= M)` also catches NaN.
    if !(r.curve.semi_axes_mm().0 <= max_semi_mm) {
        return Err(Error::Degenerate(Degeneracy::NoContour));
    }
    Ok(r)
}

/// Traces a lip boundary twice (around `c0`, then in the first fit's own coordinates) and
/// fits it. `circle_model`: `Some(true)` circle, `Some(false)` ellipse, `None` decide from the
/// first fit's shape.
fn trace_ring(
    cells: &[Voxel],
    a: &Analysis,
    side: Side,
    c0: [f32; 2],
    circle_model: Option<bool>,
) -> Result<ContourResult, Error> {
    let gate = |p: [f32; 3]| a.gate.contains(p);
    let far = match side {
        Side::Inner => 40.0,
        Side::Outer => 80.0,
    };
    let norm = Normaliser::circle(c0);
    let mut contour = contour::trace(cells, gate, &a.frame, &a.surface, &norm, far, side);
    // First round: an ellipse unless a circle is known to be wanted.
    let (first, _) = fit_curve(&mut contour, circle_model == Some(true))?;
    let ev = evidence_of(&first, a);
    let circle = circle_model.unwrap_or(state::classify(&ev) == MouthState::Open);
    // Second round in the first curve's own coordinates.
    // (Reassigned, not shadowed: one contour on the stack, not two.)
    let norm = first.normaliser();
    contour = contour::trace(cells, gate, &a.frame, &a.surface, &norm, 2.5, side);
    let (curve, rms) = fit_curve(&mut contour, circle)?;
    let evidence = if circle {
        evidence_of(&fit_once(&contour, false).unwrap_or(curve), a)
    } else {
        evidence_of(&curve, a)
    };
    Ok(ContourResult {
        curve,
        curve_rms_mm: rms,
        contour,
        evidence,
    })
}

fn evidence_of(curve: &Curve, a: &Analysis) -> StateEvidence {
    let (w, h) = match curve {
        Curve::Ellipse(e) => (2.0 * e.semi_major_mm, 2.0 * e.semi_minor_mm),
        Curve::Circle(c) => (2.0 * c.radius_mm, 2.0 * c.radius_mm),
    };
    StateEvidence {
        opening_width_mm: w,
        opening_height_mm: h,
        aspect: if w > 0.0 { h / w } else { 0.0 },
        cavity_fraction: a.cavity_fraction(),
    }
}

/// Robust estimate of one down-sampled cloud.
///
/// `occluder_removed`: the connected-component split took an occluder out of the cloud
/// before (`components::drop_occluders`); the estimate is flagged [`QualityFlags::OCCLUDER`].
/// `max_opening_semi_mm`: an inner contour's conic with a larger semi-axis is no fit
/// ([`trace_and_fit`]; [`OPENING_MAX_SEMI_MM`], or `f32::INFINITY` for none).
pub(crate) fn estimate(
    cells: &[Voxel],
    policy: StatePolicy,
    counts: PointCounts,
    occluder_removed: bool,
    max_opening_semi_mm: f32,
    contour_sink: Option<&mut dyn FnMut([f32; 3])>,
) -> Result<Estimate, Error> {
    let a = analyse(cells)?;
    let mut flags = 0u16;
    if a.gate.rejected as f32 > 0.05 * cells.len() as f32 {
        flags |= QualityFlags::BACKGROUND;
    }
    if occluder_removed || a.occluder_in_front() {
        flags |= QualityFlags::OCCLUDER;
    }
    if a.surface_points < 60 {
        flags |= QualityFlags::FEW_POINTS;
    }
    let counts = PointCounts {
        surface: a.surface_points,
        ..counts
    };
    let mut sink = contour_sink;
    let source = match policy {
        StatePolicy::Given(MouthState::Closed) => StateSource::Given,
        _ => {
            let reborrow = sink.as_mut().map(|s| &mut **s as &mut dyn FnMut([f32; 3]));
            match opening(
                cells,
                &a,
                policy,
                flags,
                counts,
                max_opening_semi_mm,
                reborrow,
            )? {
                Opening::Estimate(e) => return Ok(e),
                Opening::Closed => StateSource::Auto,
            }
        }
    };
    closed_estimate(cells, &a, source, flags, counts, sink)
}

/// What [`opening`] found.
enum Opening {
    /// An opening, estimated.
    Estimate(Estimate),
    /// No opening (auto mode only): a closed mouth.
    Closed,
}

/// The opening's estimate, or (in auto mode) that there is none. Never inlined: the contours
/// it traces and fits must be off the stack before [`closed_estimate`] traces its own.
#[inline(never)]
fn opening(
    cells: &[Voxel],
    a: &Analysis,
    policy: StatePolicy,
    mut flags: u16,
    counts: PointCounts,
    max_semi_mm: f32,
    contour_sink: Option<&mut dyn FnMut([f32; 3])>,
) -> Result<Opening, Error> {
    let (state, source, mut r) = match policy {
        StatePolicy::Given(s) => {
            match trace_and_fit(cells, a, Some(s == MouthState::Open), max_semi_mm) {
                Ok(r) => (s, StateSource::Given, r),
                // Most of the opening hidden (a spoon, a mask eroded into the lips): the partial
                // estimate faces by the lips' outer border, or by the lip surface.
                Err(
                    e
                    @ (Error::Degenerate(_) | Error::TooFewPoints { .. } | Error::NotConverged(_)),
                ) => {
                    return partial_opening(cells, a, s, flags, counts, contour_sink)
                        .map(Opening::Estimate)
                        .map_err(|_| e);
                }
                Err(e) => return Err(e),
            }
        }
        StatePolicy::Auto => match trace_and_fit(cells, a, None, max_semi_mm) {
            Ok(r) => {
                // The model was chosen from the first contour round's shape; the second
                // round's evidence can fall on the other side of the aspect threshold. An
                // opening keeps the state its model stands for, so that a `half_open` estimate
                // always carries an ellipse and an `open` one a circle.
                let s = match (state::classify(&r.evidence), &r.curve) {
                    (MouthState::HalfOpen, Curve::Circle(_)) => MouthState::Open,
                    (MouthState::Open, Curve::Ellipse(_)) => MouthState::HalfOpen,
                    (s, _) => s,
                };
                if s == MouthState::Closed || interior_filled(cells, a, &r.curve) {
                    return Ok(Opening::Closed);
                }
                (s, StateSource::Auto, r)
            }
            Err(Error::Degenerate(_))
            | Err(Error::TooFewPoints { .. })
            | Err(Error::NotConverged(_)) => return Ok(Opening::Closed),
            Err(e) => return Err(e),
        },
    };
    if source == StateSource::Given && state::classify(&r.evidence) != state {
        flags |= QualityFlags::STATE_MISMATCH;
    }
    // A given opening whose inside is lip surface is none (auto mode takes such a mouth for
    // closed): the contour went round something else, a bowl of cavity points or the crests
    // of closed lips. Measured on the synthetic scenes, every such estimate was 8-75 degrees
    // off.
    let filled = source == StateSource::Given && interior_filled(cells, a, &r.curve);
    if filled {
        flags |= QualityFlags::STATE_MISMATCH;
    }
    let mut contour_sink = contour_sink;
    let reborrow = contour_sink
        .as_mut()
        .map(|s| &mut **s as &mut dyn FnMut([f32; 3]));
    match open_estimate(cells, a, &mut r, (state, source), flags, counts, reborrow) {
        Ok(mut e) => {
            if filled {
                e.quality.score *= Quality::DISTRUST_FACTOR;
            }
            Ok(Opening::Estimate(e))
        }
        // In auto mode an opening that cannot be fitted is taken for a closed mouth.
        Err(Error::Degenerate(_)) if source == StateSource::Auto => Ok(Opening::Closed),
        Err(e @ Error::Degenerate(_)) => {
            partial_opening(cells, a, state, flags, counts, contour_sink)
                .map(Opening::Estimate)
                .map_err(|_| e)
        }
        Err(e) => Err(e),
    }
}

/// Largest plausible semi-axis of an opening, mm (a mouth is at most ~60 mm wide).
pub(crate) const OPENING_MAX_SEMI_MM: f32 = 35.0;

/// The estimate of a given opening whose inner contour could not be fitted: a spoon or a mask
/// eroded into the lips leaves too short an arc for an ellipse or a circle (the direct fit of
/// a short arc is a needle hundreds of mm long). The lips' outer border, if it looks like a lip
/// outline, gives the centre across the face and the facing (blended with the traced arc's
/// plane as in [`open_estimate`] when the two agree; without an outline, the lip surface's
/// normal at the opening's seed, [`opening_seed`], which is then also the centre across the
/// face); the arc's plane (at least 8 traced
/// sectors) gives the depth; the conic's semi-axes are the arc's extent along and across the
/// border's axis, and the fit figures are the arc plane's depth residuals (not residuals to a
/// curve). Always low quality, `partial_contour` and [`QualityFlags::NO_CURVE_FIT`]. Never inlined, and the outer border is traced before the frame that
/// traces the arc ([`partial_estimate`]) starts: the two contours are never on the stack at
/// once (together they took the firmware's stack 1.9 KiB past its other paths).
#[inline(never)]
fn partial_opening(
    cells: &[Voxel],
    a: &Analysis,
    state: MouthState,
    flags: u16,
    counts: PointCounts,
    contour_sink: Option<&mut dyn FnMut([f32; 3])>,
) -> Result<Estimate, Error> {
    let outer = match outer_border(cells, a, None) {
        Some(o) => o,
        // No lip outline either (a mask eroded into the lips): the lip surface's normal around
        // the opening, which the lips' asymmetry alone turns 10-20° off the face's (as a
        // closed mouth without a border, `closed_estimate`). Development and held-out sets: 4
        // such failures -> 4.5, 12, 30 and 44 deg off, all low quality.
        None => {
            let c0 = opening_seed(a);
            OuterBorder {
                normal: a.surface.normal_at(c0[0], c0[1]),
                centre: c0,
                axis: (1.0, 0.0),
                coverage: 0.0,
                offset_mm: 0.0,
            }
        }
    };
    partial_estimate(cells, a, state, &outer, flags, counts, contour_sink)
}

/// Where the opening is looked for first (lip frame, mm): the cavity points' centroid, or the
/// lip points' when there is hardly any cavity.
fn opening_seed(a: &Analysis) -> [f32; 2] {
    if a.cavity_points >= 8 {
        a.cavity_centroid
    } else {
        a.surface_centroid
    }
}

/// [`partial_opening`] once the outer border is known.
#[inline(never)]
fn partial_estimate(
    cells: &[Voxel],
    a: &Analysis,
    state: MouthState,
    outer: &OuterBorder,
    mut flags: u16,
    counts: PointCounts,
    contour_sink: Option<&mut dyn FnMut([f32; 3])>,
) -> Result<Estimate, Error> {
    let no_contour = Error::Degenerate(Degeneracy::NoContour);
    let outer_normal = outer.normal.ok_or(no_contour)?;
    let gate = |p: [f32; 3]| a.gate.contains(p);
    let norm = Normaliser::circle(opening_seed(a));
    let mut contour = contour::trace(cells, gate, &a.frame, &a.surface, &norm, 40.0, Side::Inner);
    let centre2 = outer.centre;
    let axis = outer.axis;
    // The arc's extent along and across the outline's axis, before the plane fit trims it.
    let (mut along, mut across) = (0.0f32, 0.0f32);
    for p in contour.iter() {
        let (du, dv) = (p[0] - centre2[0], p[1] - centre2[1]);
        along = along.max(libm::fabsf(du * axis.0 + dv * axis.1));
        across = across.max(libm::fabsf(-du * axis.1 + dv * axis.0));
    }
    let (along, across) = (
        along.clamp(1.0, OPENING_MAX_SEMI_MM),
        across.clamp(1.0, OPENING_MAX_SEMI_MM),
    );
    let plane = contour_plane(&mut contour, centre2, axis)?;
    let plane_metrics = plane.metrics;
    let f = &a.frame;
    // The bowl lies along the outline's axis, whichever extent is the larger.
    let w_c = plane.mean_depth_mm(along, across) + contour.edge_offset_mm;
    let centre = f.to_camera([centre2[0], centre2[1], w_c]);
    let inner_normal = towards_camera(f.dir_to_camera(plane.normal_local), centre);
    trace_normal!("inner", inner_normal);
    trace_normal!("outer", outer_normal);
    flags |= QualityFlags::PARTIAL_CONTOUR | QualityFlags::NO_CURVE_FIT;
    let normal = if angle_between_rad(outer_normal, inner_normal) > INNER_OUTER_MAX_RAD {
        flags |= QualityFlags::INCONSISTENT;
        outer_normal
    } else {
        let w = if state == MouthState::Open {
            0.5
        } else {
            HALF_OPEN_OUTER_WEIGHT
        };
        normalize(crate::geom::add(
            scale(outer_normal, w),
            scale(inner_normal, 1.0 - w),
        ))
        .unwrap_or(outer_normal)
    };
    let normal = towards_camera(normal, centre);
    // The conic's x axis is its major axis: the outline's, or across it when the arc spreads
    // further that way.
    let (sa, sb, x_local) = if state == MouthState::Open {
        let r = along.max(across);
        (r, r, [axis.0, axis.1, 0.0])
    } else if along >= across {
        (along, across, [axis.0, axis.1, 0.0])
    } else {
        (across, along, [-axis.1, axis.0, 0.0])
    };
    let x_dir = f.dir_to_camera(x_local);
    let pose = Pose::new(centre, normal, x_dir).ok_or(no_contour)?;
    if let Some(sink) = contour_sink {
        contour.iter().for_each(|p| sink(f.to_camera(p)));
    }
    let conic = SpatialConic {
        frame: pose.frame(),
        semi_major_mm: sa,
        semi_minor_mm: sb,
    };
    let model = if state == MouthState::Open {
        Model::Circle(conic)
    } else {
        Model::Ellipse(conic)
    };
    let traced = contour.count();
    let coverage = traced as f32 / BINS as f32;
    let fit = FitMetrics {
        count: traced as u32,
        ..plane_metrics
    };
    let evidence = StateEvidence {
        opening_width_mm: 2.0 * sa,
        opening_height_mm: 2.0 * sb,
        aspect: sb / sa,
        cavity_fraction: a.cavity_fraction(),
    };
    Ok(Estimate {
        state,
        state_source: StateSource::Given,
        evidence,
        mode: Mode::Robust,
        pose,
        model,
        fit,
        points: PointCounts {
            inliers: traced as u32,
            ..counts
        },
        quality: Quality {
            score: Quality::DISTRUST_FACTOR * ((coverage - 0.1) / 0.5).clamp(0.0, 1.0),
            arc_coverage: coverage,
            flags: QualityFlags(flags),
        },
    })
}

/// Points well inside the traced opening (normalised radius below this) are its interior.
const INTERIOR_RHO: f32 = 0.7;
/// An opening whose interior points lie mostly on the lip surface is no opening: the crests of
/// closed lips traced around the lip line (fraction).
const FILLED_INTERIOR_FRACTION: f32 = 0.5;

/// True when the region inside `curve` is filled with lip-surface points rather than showing
/// the cavity (points well behind the lips) or nothing (dark, dropped pixels).
fn interior_filled(cells: &[Voxel], a: &Analysis, curve: &Curve) -> bool {
    let norm = curve.normaliser();
    let (mut inside, mut on_surface) = (0u32, 0u32);
    for p in cells.iter().map(|c| c.centroid_mm()) {
        let Some(r) = a.residual(p) else { continue };
        let l = a.frame.to_local(p);
        let (e1, e2) = norm.normalise(l[0], l[1]);
        if e1 * e1 + e2 * e2 < INTERIOR_RHO * INTERIOR_RHO {
            inside += 1;
            if r >= -CAVITY_MM {
                on_surface += 1;
            }
        }
    }
    inside >= 5 && on_surface as f32 > FILLED_INTERIOR_FRACTION * inside as f32
}

fn open_estimate(
    cells: &[Voxel],
    a: &Analysis,
    r: &mut ContourResult,
    (state, source): (MouthState, StateSource),
    mut flags: u16,
    counts: PointCounts,
    contour_sink: Option<&mut dyn FnMut([f32; 3])>,
) -> Result<Estimate, Error> {
    let centre2 = r.curve.centre();
    let axis = match r.curve {
        Curve::Ellipse(e) => {
            let (sin, cos) = crate::math::sin_cos(e.angle_rad);
            (cos, sin)
        }
        Curve::Circle(_) => (1.0, 0.0),
    };
    let mut plane = contour_plane(&mut r.contour, centre2, axis)?;
    // A circle has no axis of its own: the mouth's corners are where its bowl is deepest,
    // unless an occluder may have taken part of it. The bowl is then fitted again along them.
    let mut x_local = axis;
    if matches!(r.curve, Curve::Circle(_)) && flags & QualityFlags::OCCLUDER == 0 {
        if let Some(corners) = plane.bowl.corner_axis(axis) {
            if let Ok(refit) = contour_plane(&mut r.contour, centre2, corners) {
                x_local = refit.bowl.corner_axis(corners).unwrap_or(corners);
                plane = refit;
            }
        }
    }
    let plane_metrics = plane.metrics;
    let (sa, sb) = r.curve.semi_axes_mm();
    let f = &a.frame;
    // The contour follows the lips' crest; the opening itself (and the reported centre) lies
    // where the visible lip surface ends, behind it. Measured on the synthetic dev set, the
    // crest put the centre 1.9 mm (half-open) and 0.8 mm (open) in front of the true one;
    // the edge offset leaves 1.4 and 0.2 mm, and the contour's mean depth instead of its
    // middle's about 0.2 mm behind (dev-5, 60 clean openings).
    let w_c = plane.mean_depth_mm(sa, sb) + r.contour.edge_offset_mm;
    let centre = f.to_camera([centre2[0], centre2[1], w_c]);
    let inner_normal = towards_camera(f.dir_to_camera(plane.normal_local), centre);
    let outer_normal = outer_border(cells, a, None)
        .filter(|o| border_is_around_opening(o, centre2, &r.contour, flags))
        .and_then(|o| o.normal);
    trace_normal!("inner", inner_normal);
    if let Some(o) = outer_normal {
        trace_normal!("outer", o);
    }
    // Two estimates of the mouth's facing: the inner contour's plane and the outer lip
    // border's. The outer border lies on the skin and sees past the lips' own asymmetry and
    // the silhouette of a near lip that hides the true edge; it is the better one for a
    // narrow (half-open) opening, where it gets [`HALF_OPEN_OUTER_WEIGHT`]. For a round
    // opening the two err in unrelated ways and their mean beats either. When they disagree by
    // much, one of them followed something else (the cavity, an occluder): the estimate says
    // so. A border that is not around the opening (a leaking mask) is no border: the inner
    // contour alone gives the facing, flagged as without an outer border.
    let normal = match outer_normal {
        Some(o) => {
            if angle_between_rad(o, inner_normal) > INNER_OUTER_MAX_RAD {
                flags |= QualityFlags::INCONSISTENT;
            }
            let w = if state == MouthState::Open {
                0.5
            } else {
                HALF_OPEN_OUTER_WEIGHT
            };
            let blend = crate::geom::add(scale(o, w), scale(inner_normal, 1.0 - w));
            normalize(blend).unwrap_or(o)
        }
        None => {
            flags |= QualityFlags::PARTIAL_CONTOUR;
            inner_normal
        }
    };
    let x_dir = f.dir_to_camera([x_local.0, x_local.1, 0.0]);
    // Outward at the centre itself: the outer border's normal was oriented at another point,
    // which at a grazing angle can lie on the other side of the line of sight.
    let normal = towards_camera(normal, centre);
    let pose = Pose::new(centre, normal, x_dir).ok_or(Error::Degenerate(Degeneracy::NoContour))?;
    if let Some(sink) = contour_sink {
        r.contour.iter().for_each(|p| sink(f.to_camera(p)));
    }
    let conic = SpatialConic {
        frame: pose.frame(),
        semi_major_mm: sa,
        semi_minor_mm: sb,
    };
    let model = if matches!(r.curve, Curve::Circle(_)) {
        Model::Circle(conic)
    } else {
        Model::Ellipse(conic)
    };
    let traced = r.contour.count();
    let coverage = traced as f32 / BINS as f32;
    if coverage < 0.6 {
        flags |= QualityFlags::PARTIAL_CONTOUR;
    }
    let rms = r.curve_rms_mm;
    if rms > 1.5 || plane_metrics.rmse_mm > 1.5 {
        flags |= QualityFlags::HIGH_RESIDUAL;
    }
    let mut score = ((coverage - 0.3) / 0.5).clamp(0.0, 1.0)
        * (1.5 - 0.5 * rms.max(plane_metrics.rmse_mm)).clamp(0.2, 1.0);
    if a.occluder_in_front() {
        // Measured: with a spoon touching the lips the posture is often far off (README,
        // "Accuracy"); until it is not, such an estimate is a low-quality one. A spoon the
        // split took away leaves a good estimate of an opening in most cases: the flag says
        // that it was there, the contour's coverage how much of the opening it hid.
        score *= OCCLUDED_SCORE_FACTOR;
    }
    if flags & QualityFlags::FEW_POINTS != 0 {
        score *= 0.5;
    }
    if flags & QualityFlags::INCONSISTENT != 0 {
        score *= INCONSISTENT_SCORE_FACTOR;
    }
    if flags & QualityFlags::STATE_MISMATCH != 0 {
        score *= 0.8;
    }
    // The contour's own figures: orthogonal residuals to the curve, R² of the contour plane.
    let mut curve_abs = 0.0f32;
    let distance_mm = r.curve.distance_fn();
    for p in r.contour.iter() {
        curve_abs += distance_mm(uv(p));
    }
    let fit = FitMetrics {
        rmse_mm: contour_rms(&r.contour, &r.curve),
        mae_mm: curve_abs / traced.max(1) as f32,
        r2: plane_metrics.r2,
        count: traced as u32,
    };
    Ok(Estimate {
        state,
        state_source: source,
        evidence: r.evidence,
        mode: Mode::Robust,
        pose,
        model,
        fit,
        points: PointCounts {
            inliers: traced as u32,
            ..counts
        },
        quality: Quality {
            score,
            arc_coverage: coverage,
            flags: QualityFlags(flags),
        },
    })
}

/// The closed mouth's estimate. Never inlined, so that its frame is not under
/// [`opening`]'s.
#[inline(never)]
fn closed_estimate(
    cells: &[Voxel],
    a: &Analysis,
    source: StateSource,
    mut flags: u16,
    counts: PointCounts,
    contour_sink: Option<&mut dyn FnMut([f32; 3])>,
) -> Result<Estimate, Error> {
    let f = &a.frame;
    // The outer border of the lips lies on the skin: its plane (with the symmetric bowl term)
    // faces where the face faces, whatever the lips' own asymmetry.
    let mut contour_sink = contour_sink;
    let reborrow = contour_sink
        .as_mut()
        .map(|s| &mut **s as &mut dyn FnMut([f32; 3]));
    let outer = outer_border(cells, a, reborrow);
    let line = closed::lip_line(
        cells,
        |p| a.is_surface(p),
        f,
        &a.surface,
        a.surface_centroid,
    );
    let (slope, width) = line.map_or((0.0, 0.0), |l| (l.slope, l.width_mm));
    let mut centre_l = match line {
        Some(l) => l.centre,
        None => {
            flags |= QualityFlags::PARTIAL_CONTOUR;
            let c = a.surface_centroid;
            [c[0], c[1], a.surface.height_mm(c[0], c[1])]
        }
    };
    // The outer border's traced share (none traced without a border).
    let mut coverage = 0.0;
    let mut normal = None;
    if let Some(o) = outer {
        normal = o.normal;
        coverage = o.coverage;
        if let Some(n) = o.normal {
            trace_normal!("outer", n);
            if lips_behind_border(cells, a, n, o.offset_mm) {
                flags |= QualityFlags::INCONSISTENT;
                // Without an occluder, the points at or behind the border's plane (the border
                // that was traced, the far lip's hidden one, the deep corners) hold the face's
                // plane better than the traced border does.
                if flags & QualityFlags::OCCLUDER == 0 {
                    normal = back_plane_normal(cells, a, n, o.offset_mm).or(normal);
                }
            }
        }
        // The mouth is symmetric left to right: the middle of the lip outline along the mouth
        // width, on the lip line.
        if let Some(l) = line {
            let (c2, axis) = (o.centre, o.axis);
            let t = (c2[0] - l.centre[0]) * axis.0 + (c2[1] - l.centre[1]) * axis.1;
            let (u, v) = (l.centre[0] + t * axis.0, l.centre[1] + t * axis.1);
            let groove = l.centre[2] - a.surface.height_mm(l.centre[0], l.centre[1]);
            centre_l = [u, v, a.surface.height_mm(u, v) + groove];
        }
    }
    if coverage < 0.6 {
        flags |= QualityFlags::PARTIAL_CONTOUR;
    }
    let centre = f.to_camera(centre_l);
    // Without an outer border to face by (a mask eroded into the lips, a spoon over most of
    // them), the lip surface's own normal, which the fuller lower lip turns 10-20° off the
    // face's (docs/DEVELOPING.md): the estimate says so and is low quality.
    let surface_fallback = normal.is_none();
    let normal = match normal {
        Some(n) => n,
        None => {
            flags |= QualityFlags::PARTIAL_CONTOUR;
            a.surface
                .normal_at(centre_l[0], centre_l[1])
                .ok_or(Error::Degenerate(Degeneracy::NoSurface))?
        }
    };
    let x_dir = f.dir_to_camera([1.0, slope, 0.0]);
    // Outward at the centre itself (see `open_estimate`).
    let normal = towards_camera(normal, centre);
    let pose = Pose::new(centre, normal, x_dir).ok_or(Error::Degenerate(Degeneracy::NoSurface))?;
    // Balance of lip points above and below the lip line: a spoon hiding one lip leaves the
    // fit one-sided.
    let (mut above, mut below) = (0u32, 0u32);
    for c in cells {
        let p = c.centroid_mm();
        if a.is_surface(p) {
            let l = f.to_local(p);
            if l[1] < centre_l[1] + slope * (l[0] - centre_l[0]) {
                above += 1;
            } else {
                below += 1;
            }
        }
    }
    let balance = above.min(below) as f32 / above.max(below).max(1) as f32;
    if balance < 0.4 {
        flags |= QualityFlags::ONE_SIDED;
    }
    // Lips that are together hide the cavity: a "closed" mouth with much behind its lip surface
    // is either an opening that was not traced, or the lips were not what was fitted (a spoon
    // in front took the surface).
    if a.cavity_fraction() > CLOSED_MAX_CAVITY_FRACTION {
        flags |= QualityFlags::INCONSISTENT;
    }
    let m = a.surface_metrics;
    if m.rmse_mm > 1.5 {
        flags |= QualityFlags::HIGH_RESIDUAL;
    }
    // `frame.z` points towards the camera: lips bulge towards it (a negative Hessian); a
    // surface curving towards the camera in every direction is a bowl, the oral cavity.
    let concave = a.surface.hessian_eigenvalues()[0] > Quality::CONCAVE_MIN_CURVATURE_PER_MM;
    if concave {
        flags |= QualityFlags::CONCAVE;
    }
    let mut score = (balance / 0.6).clamp(0.0, 1.0)
        * (1.5 - 0.5 * m.rmse_mm).clamp(0.2, 1.0)
        * ((coverage - 0.3) / 0.5).clamp(0.2, 1.0);
    if line.is_none() {
        score *= 0.5;
    }
    if concave || surface_fallback {
        score *= Quality::DISTRUST_FACTOR;
    }
    if flags & QualityFlags::INCONSISTENT != 0 {
        score *= INCONSISTENT_SCORE_FACTOR;
    }
    if flags & QualityFlags::OCCLUDER != 0 {
        // Measured: with a spoon in front of the lips the posture is often far off (README,
        // "Accuracy"); until it is not, an occluded estimate is a low-quality one.
        score *= OCCLUDED_SCORE_FACTOR;
    }
    if flags & QualityFlags::FEW_POINTS != 0 {
        score *= 0.5;
    }
    let evidence = StateEvidence {
        opening_width_mm: width,
        cavity_fraction: a.cavity_fraction(),
        ..StateEvidence::default()
    };
    debug_assert!(dot(pose.normal, normal) > 0.99);
    Ok(Estimate {
        state: MouthState::Closed,
        state_source: source,
        evidence,
        mode: Mode::Robust,
        pose,
        model: Model::Quadric(a.surface),
        fit: m,
        points: PointCounts {
            inliers: m.count,
            ..counts
        },
        quality: Quality {
            score,
            arc_coverage: coverage,
            flags: QualityFlags(flags),
        },
    })
}

/// Lip points further than this behind the outer border's plane are behind the face, mm.
const BEHIND_BORDER_MM: f32 = 1.0;
/// A closed mouth whose lip points lie behind its outer border's plane in more than this
/// fraction has a wrong border plane: lips protrude from the face. Seen from above or below,
/// the far lip's outer border hides behind its own crest and the trace follows the crest's
/// silhouette, which tilts the plane (by 20-45° in the synthetic failures). Measured on 100
/// clean closed dev mouths (seed 777): above 5 % for 13 of the 17 estimates more than 10° off,
/// for 3 of the 76 within 5°.
const BEHIND_BORDER_MAX_FRACTION: f32 = 0.05;

/// True when more than [`BEHIND_BORDER_MAX_FRACTION`] of the gated points (lips, and for a
/// closed mouth the little cavity it shows; the threshold was measured this way) lie more than
/// [`BEHIND_BORDER_MM`] behind the plane `normal · p = offset_mm` (camera frame).
fn lips_behind_border(cells: &[Voxel], a: &Analysis, normal: [f32; 3], offset_mm: f32) -> bool {
    let (mut n, mut behind) = (0u32, 0u32);
    for p in cells.iter().map(|c| c.centroid_mm()) {
        if a.gate.contains(p) {
            n += 1;
            if dot(normal, p) < offset_mm - BEHIND_BORDER_MM {
                behind += 1;
            }
        }
    }
    behind as f32 > BEHIND_BORDER_MAX_FRACTION * n as f32
}

/// The normal (towards the camera) of the total-least-squares plane of the gated points at or
/// behind the plane `normal · p = offset_mm`. Measured on the 24 of 100 clean closed dev
/// mouths (seed 777) whose lips lie behind their border's plane: 18 closer to the truth, 6
/// further (one 34° -> 50°); mean error of all clean closed mouths of three dev sets
/// 3.4-6.3° -> 3.4-4.7°, p95 on the 100: 29.9° -> 16.4°.
fn back_plane_normal(
    cells: &[Voxel],
    a: &Analysis,
    normal: [f32; 3],
    offset_mm: f32,
) -> Option<[f32; 3]> {
    let behind = cells
        .iter()
        .map(|c| c.centroid_mm())
        .filter(|p| a.gate.contains(*p) && dot(normal, *p) < offset_mm);
    let fit = crate::fit::plane::fit_tls(behind).ok()?;
    Some(towards_camera(fit.plane.normal, fit.plane.point_mm))
}

/// Farthest an opening's outer lip border may be centred from its inner contour's centre,
/// mm. The lips are a ring around the opening: on the 40 clean openings of the held-out set
/// the two centres lie at most 2.9 mm apart, and none of 360 clean development openings is
/// past this limit. A mask that leaks along the face drags the outer border out along the
/// leak (30-40 mm semi-major axes) and its centre 8-26 mm away, and the border's plane then
/// follows the cheek or chin.
const OUTER_MAX_CENTRE_SHIFT_MM: f32 = 6.0;
/// The inner contour's centre is the reference for [`OUTER_MAX_CENTRE_SHIFT_MM`] only when at
/// least this fraction of it was traced (a spoon over part of the opening moves that centre,
/// and the outer border is then the better of the two).
const WHOLE_CONTOUR_FRACTION: f32 = 0.8;

/// Is the outer border `o` a ring around the opening whose inner contour, centred at
/// `inner_centre` (lip frame, mm), is `contour`? Not when the inner contour is whole and no
/// occluder was seen (`flags`), yet the two are centred more than
/// [`OUTER_MAX_CENTRE_SHIFT_MM`] apart: the mask leaked past the lips (docs/DEVELOPING.md,
/// seventh session).
fn border_is_around_opening(
    o: &OuterBorder,
    inner_centre: [f32; 2],
    contour: &Contour,
    flags: u16,
) -> bool {
    let whole = contour.count() as f32 >= WHOLE_CONTOUR_FRACTION * BINS as f32;
    if !whole || flags & QualityFlags::OCCLUDER != 0 {
        return true;
    }
    let shift = crate::math::hypot(o.centre[0] - inner_centre[0], o.centre[1] - inner_centre[1]);
    !(shift > OUTER_MAX_CENTRE_SHIFT_MM)
}

/// Largest plausible semi-axis of a lip outline, mm.
const OUTER_MAX_SEMI_MM: f32 = 40.0;
/// Smallest plausible semi-minor axis of a lip outline, mm.
const OUTER_MIN_SEMI_MM: f32 = 4.0;
/// Farthest the outline's centre may lie from the lip points' centroid, mm.
const OUTER_MAX_OFFSET_MM: f32 = 12.0;

/// What the outer lip border tells, when it looks like a lip outline (see [`outer_border`]).
#[derive(Debug, Clone, Copy)]
struct OuterBorder {
    /// Normal of its plane (with the bowl terms), camera frame, towards the camera; `None`
    /// when that plane cannot be fitted.
    normal: Option<[f32; 3]>,
    /// Centre of the fitted outline, lip frame (mm).
    centre: [f32; 2],
    /// Direction of the outline's major axis in the lip frame (cos, sin).
    axis: (f32, f32),
    /// Fraction of the angular bins traced.
    coverage: f32,
    /// Median of `normal · p` over the traced border points `p` (camera frame, mm): where the
    /// border's plane lies along its normal (0 without a normal).
    offset_mm: f32,
}

/// The outer lip border, traced and fitted, if it looks like a lip outline: at least half of
/// it traced (an occluder hides the rest), a plausible size, centred on the lips. A border
/// fitted to a short arc can put its centre anywhere; such a border is not used. Its traced
/// points go to `contour_sink` (camera frame). Never inlined: the contour stays in this
/// frame, and only the small [`OuterBorder`] goes back.
#[inline(never)]
fn outer_border(
    cells: &[Voxel],
    a: &Analysis,
    contour_sink: Option<&mut dyn FnMut([f32; 3])>,
) -> Option<OuterBorder> {
    let mut o = trace_ring(cells, a, Side::Outer, a.surface_centroid, Some(false)).ok()?;
    if let Curve::Ellipse(e) = o.curve {
        let c = a.surface_centroid;
        let offset = crate::math::hypot(e.centre_mm[0] - c[0], e.centre_mm[1] - c[1]);
        let plausible = 2 * o.contour.count() >= BINS
            && e.semi_major_mm <= OUTER_MAX_SEMI_MM
            && e.semi_minor_mm >= OUTER_MIN_SEMI_MM
            && offset <= OUTER_MAX_OFFSET_MM;
        if !plausible {
            return None;
        }
    }
    let centre = o.curve.centre();
    let axis = match o.curve {
        Curve::Ellipse(e) => {
            let (sin, cos) = crate::math::sin_cos(e.angle_rad);
            (cos, sin)
        }
        Curve::Circle(_) => (1.0, 0.0),
    };
    let f = &a.frame;
    let normal = contour_plane(&mut o.contour, centre, axis)
        .ok()
        .map(|p| towards_camera(f.dir_to_camera(p.normal_local), f.origin_mm));
    let coverage = o.contour.count() as f32 / BINS as f32;
    let mut offset_mm = 0.0;
    if let Some(n) = normal {
        let mut along = [0.0f32; BINS];
        let mut k = 0;
        for p in o.contour.iter() {
            along[k] = dot(n, f.to_camera(p));
            k += 1;
        }
        // Insertion sort of at most 64 values: a library sort would link another 4 KB of
        // quicksort into the firmware for it.
        let along = &mut along[..k];
        for i in 1..along.len() {
            let x = along[i];
            let mut j = i;
            while j > 0 && along[j - 1] > x {
                along[j] = along[j - 1];
                j -= 1;
            }
            along[j] = x;
        }
        offset_mm = along.get(k / 2).copied().unwrap_or(0.0);
    }
    if let Some(sink) = contour_sink {
        o.contour.iter().for_each(|p| sink(f.to_camera(p)));
    }
    Some(OuterBorder {
        normal,
        centre,
        axis,
        coverage,
        offset_mm,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A contour traced in every bin, bin `k`'s point `point(t)` at the bin's angle
    /// `t = 2π k / BINS`.
    fn whole_contour(point: impl Fn(f32) -> [f32; 3]) -> Contour {
        let mut contour = Contour {
            points: [[0.0; 3]; BINS],
            traced: [true; BINS],
            occluded: 0,
            edge_offset_mm: 0.0,
        };
        for (k, p) in contour.points.iter_mut().enumerate() {
            *p = point(k as f32 * core::f32::consts::TAU / BINS as f32);
        }
        contour
    }

    /// `κ e1²` averaged by arc length: on a circle of radius `r` the mean of `cos² t` is 1/2;
    /// on a needle-thin ellipse the arc length goes with `|sin t|` and the mean is 1/3.
    #[test]
    fn the_bowl_mean_weights_the_curve_by_arc_length() {
        let bowl = Bowl {
            kappa: -1.2,
            mu: 0.0,
            scale_mm: 10.0,
        };
        let circle = bowl.mean_on_ellipse_mm(20.0, 20.0);
        let expect = -1.2 * 4.0 * 0.5;
        assert!((circle - expect).abs() < 1e-3 * expect.abs(), "{circle}");
        // 64 samples: 1.6e-3 relative off the integral on the needle.
        let needle = bowl.mean_on_ellipse_mm(20.0, 1.0e-3);
        let expect = -1.2 * 4.0 / 3.0;
        assert!((needle - expect).abs() < 5e-3 * expect.abs(), "{needle}");
        // Between the two for an ordinary half-open opening.
        let oval = bowl.mean_on_ellipse_mm(20.0, 6.0);
        assert!(oval < -1.2 * 4.0 / 3.0 && oval > -1.2 * 4.0 * 0.5, "{oval}");
        // No bowl (the plane fitted without its quadratic terms): no shift.
        let flat = Bowl {
            kappa: 0.0,
            mu: 0.0,
            scale_mm: 10.0,
        };
        assert_eq!(flat.mean_on_ellipse_mm(20.0, 6.0), 0.0);
        // Axes that are not finite shift nothing, never to NaN or infinity.
        for (a, b) in [
            (f32::NAN, 6.0),
            (20.0, f32::INFINITY),
            (1.0e20, 1.0e20),
            (-1.0, 2.0),
        ] {
            assert_eq!(bowl.mean_on_ellipse_mm(a, b), 0.0, "{a} {b}");
        }
    }

    /// The plane's depth at the centre is the contour's mean depth, not its middle's: a bowl
    /// contour `w = d (m - (x/a)²)` (mean 0 along the curve) gives the centre at `w = 0`.
    #[test]
    fn an_opening_centre_lies_at_its_contours_mean_depth() {
        let (a_mm, b_mm, d_mm) = (20.0f32, 6.0f32, 3.0f32);
        let bowl_only = Bowl {
            kappa: 1.0,
            mu: 0.0,
            scale_mm: a_mm,
        };
        // m: the arc-length mean of (x/a)² on this ellipse.
        let m = bowl_only.mean_on_ellipse_mm(a_mm, b_mm);
        let mut contour = whole_contour(|t| {
            let (x, y) = (a_mm * libm::cosf(t), b_mm * libm::sinf(t));
            [x, y, d_mm * (m - (x / a_mm) * (x / a_mm))]
        });
        let plane = contour_plane(&mut contour, [0.0, 0.0], (1.0, 0.0)).expect("a plane");
        // The middle (x = 0) lies d m in front of the mean.
        assert!((plane.w_centre_mm - d_mm * m).abs() < 0.05, "{plane:?}");
        let mean = plane.mean_depth_mm(a_mm, b_mm);
        assert!(mean.abs() < 0.05, "mean depth {mean} ({plane:?})");
        assert!(plane.normal_local[2] > 0.999, "{plane:?}");
    }

    /// A round contour whose corners (along `φ`) lie `d` behind its top and bottom, on a
    /// tilted plane, fitted along the lip frame's x axis: the corner axis comes out along `φ`
    /// (as a line: `u >= 0`), and again when the bowl is fitted along it; a bowl shallower
    /// than [`BOWL_AXIS_MIN_MM`] gives none.
    #[test]
    fn a_round_contours_corner_axis_is_where_its_bowl_is_deepest() {
        let r_mm = 15.0f32;
        let contour_of = |phi: f32, d_mm: f32| {
            let (sp, cp) = crate::math::sin_cos(phi);
            whole_contour(|t| {
                let (s, c) = crate::math::sin_cos(t);
                let (u, v) = (r_mm * c, r_mm * s);
                let along = (u * cp + v * sp) / r_mm;
                [u, v, 4.0 + 0.3 * u - 0.2 * v - d_mm * along * along]
            })
        };
        for phi_deg in [-80.0f32, -35.0, -10.0, 0.0, 20.0, 45.0, 70.0, 90.0] {
            let phi = phi_deg.to_radians();
            let mut contour = contour_of(phi, 2.0);
            let plane = contour_plane(&mut contour, [0.0, 0.0], (1.0, 0.0)).expect("a plane");
            let corners = plane.bowl.corner_axis((1.0, 0.0)).expect("a corner axis");
            let (sp, cp) = crate::math::sin_cos(phi);
            assert!(corners.0 >= 0.0, "{phi_deg}: {corners:?}");
            assert!(
                (corners.0 * cp + corners.1 * sp).abs() > 0.9995,
                "{phi_deg}: {corners:?}"
            );
            // Fitted along the corner axis, the bowl is `κ e1²` alone and gives it again.
            let refit = contour_plane(&mut contour, [0.0, 0.0], corners).expect("a plane");
            assert!(
                refit.bowl.mu.abs() < 1e-3 * refit.bowl.kappa.abs(),
                "{refit:?}"
            );
            let again = refit.bowl.corner_axis(corners).expect("a corner axis");
            assert!(
                (again.0 * cp + again.1 * sp).abs() > 0.9995,
                "{phi_deg}: {again:?}"
            );
            // The tilt is the plane's whichever the bowl's axis.
            for p in [plane, refit] {
                let n = p.normal_local;
                assert!((n[0] / n[2] + 0.3).abs() < 1e-3 && (n[1] / n[2] - 0.2).abs() < 1e-3);
            }
        }
        let mut shallow = contour_of(0.3, 0.4);
        let plane = contour_plane(&mut shallow, [0.0, 0.0], (1.0, 0.0)).expect("a plane");
        assert_eq!(plane.bowl.corner_axis((1.0, 0.0)), None, "{plane:?}");
    }
}
