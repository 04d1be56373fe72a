//! `mouthpose fit --figure`: one PNG per input, as the paper's Figures 8-10 show a fit: the
//! cloud (red, darker = farther), the skin ring around the mask that the robust mode checks the
//! lips against (cyan, depth frames), the fitted model (blue: the quadric surface as a wireframe
//! over the lips for a closed mouth, the spatial ellipse for a half-open one, the circle for an
//! open one), the traced contour (magenta) and the posture arrow (green, [`ARROW_MM`] from the
//! centre along the outward normal), with the true normal and contour (dark grey) when the
//! scene has a `truth.json`. Three panels: an oblique 3-D view ([`OBLIQUE_TILT_DEG`] off the
//! normal, from below), the camera's front view (x-y) and a side view (z-y), each at equal
//! scale on both axes. The title gives the input, state, mode, centre, normal, Euler angles and
//! quality; a failed input still gets a figure: its cloud, with the error in the title.

use std::path::Path;

use anyhow::Context;
use mouthpose_kernel::estimate::Model;
use mouthpose_kernel::pose::angle_between_rad;
use mouthpose_kernel::state::StateSource;
use mouthpose_kernel::Estimate;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use super::canvas::{plot_err, render, Area, FAMILY};
use super::view::{add, dot, normalize, v3, Extent, View, V3};
pub use crate::export::ARROW_MM;

/// Figure size, px.
pub const SIZE_PX: (u32, u32) = (1500, 640);
/// Height of the title and legend block, px.
pub const HEADER_PX: u32 = 104;
/// Width of the oblique 3-D panel, px (the front and side views share the rest).
pub const OBLIQUE_PX: u32 = 560;
/// Angle between the oblique view's line of sight and the mouth normal, deg: the disc of an
/// ellipse or circle reads as tilted, and the arrow keeps most of its length.
pub const OBLIQUE_TILT_DEG: f64 = 50.0;
/// Where the oblique view looks from, measured from the person's up towards the camera's +x,
/// deg: 200 = from below and a little to the person's right, the way a spoon comes in, so that
/// the arrow rises from the mouth.
pub const OBLIQUE_AZIMUTH_DEG: f64 = 200.0;
/// Depth shades of the cloud.
const SHADES: f64 = 6.0;
/// At most this many cloud points are drawn (an even subsample of larger clouds).
pub const MAX_DRAWN_POINTS: usize = 60_000;

/// The cloud, nearest to the viewer.
pub const CLOUD_NEAR: RGBColor = RGBColor(235, 45, 40);
/// The cloud, farthest from the viewer.
pub const CLOUD_FAR: RGBColor = RGBColor(130, 20, 20);
/// The fitted model.
pub const MODEL_BLUE: RGBColor = RGBColor(40, 80, 230);
/// The traced contour.
pub const CONTOUR_MAGENTA: RGBColor = RGBColor(210, 40, 210);
/// The skin ring.
pub const SKIN_CYAN: RGBColor = RGBColor(60, 190, 215);
/// The posture arrow.
pub const ARROW_GREEN: RGBColor = RGBColor(20, 185, 50);
/// The true normal.
pub const TRUTH_GREY: RGBColor = RGBColor(70, 70, 70);

/// What the kernel made of the input.
#[derive(Debug, Clone, Copy)]
pub enum Outcome<'a> {
    /// An estimate.
    Estimated(&'a Estimate),
    /// No estimate: the stage that failed (`input`, or the kernel error's kind) and why.
    Failed {
        /// `input` or the kernel error kind (`too_few_points`, `degenerate`, ...).
        kind: &'a str,
        /// The error message.
        message: &'a str,
    },
}

/// The scene's ground truth, drawn in dark grey: the normal as an arrow, the contour as a
/// thin line.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TruthOverlay {
    /// True mouth centre, camera frame, mm.
    pub centre_mm: [f32; 3],
    /// True outward unit normal.
    pub normal: [f32; 3],
    /// Points along the true inner lip contour (the lip line for a closed mouth), in order,
    /// camera frame, mm; may be empty.
    pub contour_mm: Vec<[f32; 3]>,
}

impl TruthOverlay {
    /// The overlay of a `truth.json`.
    pub fn of(t: &crate::truth::Truth) -> TruthOverlay {
        let f3 = |v: [f64; 3]| [v[0] as f32, v[1] as f32, v[2] as f32];
        TruthOverlay {
            centre_mm: f3(t.centre_mm),
            normal: f3(t.normal),
            contour_mm: t.contour_mm.iter().map(|p| f3(*p)).collect(),
        }
    }
}

/// Everything one fit figure shows.
#[derive(Debug, Clone, Copy)]
pub struct FitFigure<'a> {
    /// The input's name (title).
    pub name: &'a str,
    /// The cloud as the kernel saw it before down-sampling, camera frame, mm.
    pub cloud_mm: &'a [[f32; 3]],
    /// The traced contour, camera frame, mm (empty if none).
    pub contour_mm: &'a [[f32; 3]],
    /// The skin ring the kernel was fed, camera frame, mm (empty if none).
    pub skin_mm: &'a [[f32; 3]],
    /// The estimate or the failure.
    pub outcome: Outcome<'a>,
    /// Ground truth, if known.
    pub truth: Option<&'a TruthOverlay>,
}

/// The 3-D things to draw, camera frame, mm.
struct Scene {
    cloud: Vec<V3>,
    cloud_total: usize,
    /// The skin ring (every `n / MAX_DRAWN_POINTS`-th point) and how many points it has.
    skin: Vec<V3>,
    skin_total: usize,
    contour: Vec<V3>,
    /// Polylines of the model.
    model: Vec<Vec<V3>>,
    /// The model is a closed planar curve (ellipse, circle): its inside is tinted.
    model_is_conic: bool,
    /// Posture arrow (start, end).
    arrow: Option<(V3, V3)>,
    truth: Option<(V3, V3)>,
    /// The true contour, closed into a loop when its ends meet.
    truth_contour: Vec<V3>,
    /// Where the oblique view looks from: the mouth's outward normal (estimated, else true,
    /// else towards the camera).
    facing: V3,
}

fn arrow_of(centre: [f32; 3], normal: [f32; 3]) -> Option<(V3, V3)> {
    let (c, n) = (v3(centre), normalize(v3(normal))?);
    c.iter()
        .all(|v| v.is_finite())
        .then(|| (c, add(c, n, f64::from(ARROW_MM))))
}

/// Edge of the cells that mark where the quadric has lip points under it, mm.
const FOOTPRINT_CELL_MM: f64 = 2.5;

/// Lines of constant `u` and of constant `v` of the quadric, every ~3 mm, kept only over the
/// lip points (in a [`FOOTPRINT_CELL_MM`] cell that holds one), so that the wireframe shows
/// the patch that was fitted, not the surface's extrapolation.
fn quadric_wireframe(
    q: &mouthpose_kernel::fit::quadric::QuadricSurface,
    centre: [f32; 3],
    cloud: &[V3],
) -> Vec<Vec<V3>> {
    let o = v3(q.frame.origin_mm);
    let (fx, fy, fz) = (v3(q.frame.x), v3(q.frame.y), v3(q.frame.z));
    let local = |p: V3| {
        let d = add(p, o, -1.0);
        (dot(d, fx), dot(d, fy), dot(d, fz))
    };
    let lc = local(v3(centre));
    let cell = |u: f64, v: f64| {
        (
            (u / FOOTPRINT_CELL_MM).floor() as i64,
            (v / FOOTPRINT_CELL_MM).floor() as i64,
        )
    };
    // The lip points: within 6 mm of the surface and 40 mm of the centre.
    let mut us = Vec::new();
    let mut vs = Vec::new();
    let mut occupied = std::collections::HashSet::new();
    for &p in cloud {
        let (u, v, w) = local(p);
        let near = (w - f64::from(q.height_mm(u as f32, v as f32))).abs() < 6.0;
        if near && (u - lc.0).hypot(v - lc.1) < 40.0 {
            us.push(u);
            vs.push(v);
            occupied.insert(cell(u, v));
        }
    }
    let mask = occupied.len() >= 10;
    let covered = |u: f64, v: f64| {
        if !mask {
            return true;
        }
        occupied.contains(&cell(u, v))
    };
    let range = |mut s: Vec<f64>, c: f64, half: f64| {
        if s.len() < 20 {
            return (c - half, c + half);
        }
        s.sort_by(f64::total_cmp);
        let q = |f: f64| s[((s.len() - 1) as f64 * f).round() as usize];
        (q(0.01), q(0.99))
    };
    let (u0, u1) = range(us, lc.0, 20.0);
    let (v0, v1) = range(vs, lc.1, 8.0);
    let at = |u: f64, v: f64| {
        let w = f64::from(q.height_mm(u as f32, v as f32));
        add(add(add(o, fx, u), fy, v), fz, w)
    };
    let steps =
        |lo: f64, hi: f64, n: usize| (0..=n).map(move |i| lo + (hi - lo) * i as f64 / n as f64);
    let n_u = ((u1 - u0) / 3.0).round().clamp(4.0, 24.0) as usize;
    let n_v = ((v1 - v0) / 3.0).round().clamp(2.0, 16.0) as usize;
    let mut out = Vec::new();
    // Each grid line, split where it leaves the lip points.
    let mut keep = |samples: Vec<(f64, f64)>| {
        let mut run = Vec::new();
        for (u, v) in samples {
            if covered(u, v) {
                run.push(at(u, v));
            } else if run.len() > 1 {
                out.push(std::mem::take(&mut run));
            } else {
                run.clear();
            }
        }
        if run.len() > 1 {
            out.push(run);
        }
    };
    for u in steps(u0, u1, n_u) {
        keep(steps(v0, v1, 60).map(|v| (u, v)).collect());
    }
    for v in steps(v0, v1, n_v) {
        keep(steps(u0, u1, 120).map(|u| (u, v)).collect());
    }
    out
}

/// The finite points of `points`, as drawn.
fn finite(points: &[[f32; 3]]) -> Vec<V3> {
    points
        .iter()
        .filter(|p| p.iter().all(|v| v.is_finite()))
        .map(|p| v3(*p))
        .collect()
}

/// At most about [`MAX_DRAWN_POINTS`] of `points`, evenly spaced.
fn thinned(points: &[V3]) -> Vec<V3> {
    let stride = points.len().div_ceil(MAX_DRAWN_POINTS).max(1);
    points.iter().step_by(stride).copied().collect()
}

impl Scene {
    fn new(fig: &FitFigure<'_>) -> Scene {
        let finite_cloud = finite(fig.cloud_mm);
        let cloud_total = finite_cloud.len();
        let cloud = thinned(&finite_cloud);
        let finite_skin = finite(fig.skin_mm);
        let skin_total = finite_skin.len();
        let skin = thinned(&finite_skin);
        let contour = finite(fig.contour_mm);
        let truth = fig.truth.and_then(|t| arrow_of(t.centre_mm, t.normal));
        let truth_contour = fig
            .truth
            .map_or_else(Vec::new, |t| closed_if_round(&t.contour_mm));
        let model_is_conic = matches!(
            fig.outcome,
            Outcome::Estimated(Estimate {
                model: Model::Ellipse(_) | Model::Circle(_),
                ..
            })
        );
        let (model, arrow) = match fig.outcome {
            Outcome::Estimated(e) => {
                let model = match &e.model {
                    Model::Ellipse(c) | Model::Circle(c) => vec![(0..=360)
                        .map(|k| v3(c.point_at((k as f32).to_radians())))
                        .collect()],
                    Model::Quadric(q) => quadric_wireframe(q, e.pose.centre_mm, &finite_cloud),
                };
                (model, arrow_of(e.pose.centre_mm, e.pose.normal))
            }
            Outcome::Failed { .. } => (Vec::new(), None),
        };
        let towards_camera = median(&cloud).and_then(|m| normalize([-m[0], -m[1], -m[2]]));
        let facing = arrow
            .or(truth)
            .and_then(|(a, b)| normalize(add(b, a, -1.0)))
            .or(towards_camera)
            .unwrap_or([0.0, 0.0, -1.0]);
        Scene {
            cloud,
            cloud_total,
            skin,
            skin_total,
            contour,
            model,
            model_is_conic,
            arrow,
            truth,
            truth_contour,
            facing,
        }
    }
}

/// The finite points of an ordered curve, with the first appended when the gap between the
/// ends is at most twice the median step (a loop).
fn closed_if_round(curve: &[[f32; 3]]) -> Vec<V3> {
    let mut c: Vec<V3> = curve
        .iter()
        .filter(|p| p.iter().all(|v| v.is_finite()))
        .map(|p| v3(*p))
        .collect();
    let dist = |a: V3, b: V3| dot(add(a, b, -1.0), add(a, b, -1.0)).sqrt();
    let mut steps: Vec<f64> = c.windows(2).map(|w| dist(w[0], w[1])).collect();
    if steps.len() >= 3 {
        steps.sort_by(f64::total_cmp);
        let median = steps[steps.len() / 2];
        if dist(c[0], c[c.len() - 1]) <= 2.0 * median {
            c.push(c[0]);
        }
    }
    c
}

fn median(points: &[V3]) -> Option<V3> {
    if points.is_empty() {
        return None;
    }
    let mut m = [0.0; 3];
    for (a, out) in m.iter_mut().enumerate() {
        let mut c: Vec<f64> = points.iter().map(|p| p[a]).collect();
        c.sort_by(f64::total_cmp);
        *out = c[c.len() / 2];
    }
    Some(m)
}

type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Mixes `a` (t = 0) and `b` (t = 1).
fn lerp(a: RGBColor, b: RGBColor, t: f64) -> RGBColor {
    let t = t.clamp(0.0, 1.0);
    let m = |x: u8, y: u8| (f64::from(x) + (f64::from(y) - f64::from(x)) * t).round() as u8;
    RGBColor(m(a.0, b.0), m(a.1, b.1), m(a.2, b.2))
}

/// The runs of `line` (screen mm) that stay inside `ext`.
fn clipped(line: &[(f64, f64)], ext: &Extent) -> Vec<Vec<(f64, f64)>> {
    let mut runs = vec![Vec::new()];
    for &p in line {
        if ext.contains(p) {
            if let Some(r) = runs.last_mut() {
                r.push(p);
            }
        } else if runs.last().is_some_and(|r| !r.is_empty()) {
            runs.push(Vec::new());
        }
    }
    runs.retain(|r| r.len() > 1);
    runs
}

/// An arrow from `a` to `b` (screen mm) with a filled head `head_px` long.
fn draw_arrow(
    chart: &mut Chart<'_, '_>,
    ext: &Extent,
    scale: f64,
    (a, b): ((f64, f64), (f64, f64)),
    colour: RGBColor,
    width: u32,
    head_px: f64,
) -> anyhow::Result<()> {
    let style = colour.stroke_width(width);
    for run in clipped(&[a, b], ext) {
        chart
            .draw_series(std::iter::once(PathElement::new(run, style)))
            .map_err(plot_err)?;
    }
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len_px = dx.hypot(dy) * scale;
    if len_px > 1.5 * head_px && ext.contains(b) {
        let (ux, uy) = (dx / dx.hypot(dy), dy / dx.hypot(dy));
        let h = head_px / scale;
        let back = (b.0 - ux * h, b.1 - uy * h);
        let side = (-uy * 0.45 * h, ux * 0.45 * h);
        let tri = vec![
            b,
            (back.0 + side.0, back.1 + side.1),
            (back.0 - side.0, back.1 - side.1),
        ];
        chart
            .draw_series(std::iter::once(Polygon::new(tri, colour.filled())))
            .map_err(plot_err)?;
    } else if ext.contains(b) {
        // Seen head-on: the arrow comes out of the picture; a ring marks its tip.
        chart
            .draw_series(std::iter::once(Circle::new(
                b,
                (head_px * 0.45) as i32,
                colour.stroke_width(width.max(2)),
            )))
            .map_err(plot_err)?;
    }
    if ext.contains(a) {
        chart
            .draw_series(std::iter::once(Circle::new(a, 4, colour.filled())))
            .map_err(plot_err)?;
    }
    Ok(())
}

/// One panel's content, projected by `view`, scaled to fit the panel at equal aspect.
struct Panel<'s> {
    scene: &'s Scene,
    view: View,
    title: &'s str,
    /// Axis labels (`None`: the oblique view has no axes, a scale bar instead).
    axes: Option<(&'s str, &'s str)>,
}

/// Screen extent of a panel: the bulk of the cloud and the skin ring, and all of the fitted
/// geometry.
fn extent_of(scene: &Scene, view: &View) -> Option<Extent> {
    let cloud: Vec<(f64, f64)> = scene
        .cloud
        .iter()
        .chain(&scene.skin)
        .map(|p| view.project(*p))
        .collect();
    let geometry = Extent::of(
        scene
            .model
            .iter()
            .flatten()
            .chain(&scene.contour)
            .chain(&scene.truth_contour)
            .copied()
            .chain(
                scene
                    .arrow
                    .iter()
                    .chain(&scene.truth)
                    .flat_map(|(a, b)| [*a, *b]),
            )
            .map(|p| view.project(p)),
    );
    match Extent::robust(&cloud) {
        Some(c) => Some(c.union(geometry)),
        None => geometry,
    }
}

fn draw_panel(area: &Area<'_>, p: &Panel<'_>) -> anyhow::Result<()> {
    let (w, _) = area.dim_in_pixel();
    area.draw(&Text::new(
        p.title.to_string(),
        (12, 6),
        FontDesc::new(FAMILY, 17.0, FontStyle::Bold),
    ))
    .map_err(plot_err)?;
    let body = area.margin(30, 8, 8, 8);
    let (xl, yl) = if p.axes.is_some() { (40, 52) } else { (0, 0) };
    let builder = |x: (f64, f64), y: (f64, f64)| {
        ChartBuilder::on(&body)
            .margin(6)
            .x_label_area_size(xl)
            .y_label_area_size(yl)
            .build_cartesian_2d(x.0..x.1, y.0..y.1)
            .map_err(plot_err)
    };
    let Some(ext) = extent_of(p.scene, &p.view) else {
        let mut chart = builder((0.0, 1.0), (0.0, 1.0))?;
        chart
            .draw_series(std::iter::once(Text::new(
                "no points",
                (0.42, 0.5),
                (FAMILY, 18).into_font(),
            )))
            .map_err(plot_err)?;
        return Ok(());
    };
    let (pw, ph) = builder((0.0, 1.0), (0.0, 1.0))?
        .plotting_area()
        .dim_in_pixel();
    let (ext, scale) = ext.fit_to(pw, ph, 0.06, 10.0);
    let mut chart = builder(ext.x, ext.y)?;
    if let Some((xd, yd)) = p.axes {
        chart
            .configure_mesh()
            .x_desc(xd)
            .y_desc(yd)
            // The views show -y upwards: label the camera's y.
            .x_label_formatter(&|v| mm_label(*v))
            .y_label_formatter(&|v| mm_label(-*v))
            .label_style((FAMILY, 13))
            .axis_desc_style((FAMILY, 14))
            .light_line_style(WHITE)
            .bold_line_style(RGBColor(222, 222, 222))
            .draw()
            .map_err(plot_err)?;
    } else {
        let frame = RGBColor(200, 200, 200);
        chart
            .plotting_area()
            .draw(&Rectangle::new(
                [(ext.x.0, ext.y.0), (ext.x.1, ext.y.1)],
                frame.stroke_width(1),
            ))
            .map_err(plot_err)?;
    }
    let v = &p.view;
    let s = p.scene;
    // Points of one colour as dots of `radius_px`, those inside the panel only.
    let dots = |chart: &mut ChartContext<'_, _, _>, points: &[V3], radius_px, colour: RGBColor| {
        chart
            .draw_series(
                points
                    .iter()
                    .map(|q| v.project(*q))
                    .filter(|xy| ext.contains(*xy))
                    .map(|xy| Circle::new(xy, radius_px, colour.filled())),
            )
            .map(|_| ())
            .map_err(plot_err)
    };

    // The skin ring under the cloud: small dots, one colour.
    dots(&mut chart, &s.skin, 1, SKIN_CYAN)?;
    // Cloud: far to near, darker when farther.
    let mut pts: Vec<(f64, (f64, f64))> = s
        .cloud
        .iter()
        .map(|q| (v.depth(*q), v.project(*q)))
        .collect();
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (d_lo, d_hi) = if pts.is_empty() {
        (0.0, 1.0)
    } else {
        let q = |f: f64| pts[((pts.len() - 1) as f64 * f).round() as usize].0;
        (q(0.02), q(0.98).max(q(0.02) + 1e-6))
    };
    chart
        .draw_series(
            pts.iter()
                .filter(|(_, xy)| ext.contains(*xy))
                .map(|(d, xy)| {
                    // A few shades only: enough for depth, and the PNG stays small.
                    let t = ((d - d_lo) / (d_hi - d_lo) * SHADES).round() / SHADES;
                    let c = lerp(CLOUD_FAR, CLOUD_NEAR, t);
                    Circle::new(*xy, 2, c.filled())
                }),
        )
        .map_err(plot_err)?;

    // The plane of an ellipse or circle, tinted, so that its tilt reads as a disc.
    if s.model_is_conic {
        if let Some(line) = s.model.first() {
            let l: Vec<(f64, f64)> = line.iter().map(|q| v.project(*q)).collect();
            if l.iter().all(|p| ext.contains(*p)) {
                chart
                    .draw_series(std::iter::once(Polygon::new(
                        l,
                        MODEL_BLUE.mix(0.13).filled(),
                    )))
                    .map_err(plot_err)?;
            }
        }
    }
    // Contour under the model line, so that both show.
    dots(&mut chart, &s.contour, 3, CONTOUR_MAGENTA)?;
    let model_width = if s.model.len() > 1 { 2 } else { 3 };
    for line in &s.model {
        let l: Vec<(f64, f64)> = line.iter().map(|q| v.project(*q)).collect();
        for run in clipped(&l, &ext) {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    run,
                    MODEL_BLUE.stroke_width(model_width),
                )))
                .map_err(plot_err)?;
        }
    }
    if s.truth_contour.len() > 1 {
        let l: Vec<(f64, f64)> = s.truth_contour.iter().map(|q| v.project(*q)).collect();
        for run in clipped(&l, &ext) {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    run,
                    TRUTH_GREY.stroke_width(1),
                )))
                .map_err(plot_err)?;
        }
    }
    if let Some((a, b)) = s.truth {
        draw_arrow(
            &mut chart,
            &ext,
            scale,
            (v.project(a), v.project(b)),
            TRUTH_GREY,
            2,
            12.0,
        )?;
    }
    if let Some((a, b)) = s.arrow {
        draw_arrow(
            &mut chart,
            &ext,
            scale,
            (v.project(a), v.project(b)),
            ARROW_GREEN,
            4,
            18.0,
        )?;
    }
    if p.axes.is_none() {
        draw_scale_and_axes(&chart, &ext, scale, v)?;
    }
    let _ = w;
    Ok(())
}

/// The oblique view's 10 mm scale bar (bottom left) and the camera axes (top right).
fn draw_scale_and_axes(
    chart: &Chart<'_, '_>,
    ext: &Extent,
    scale: f64,
    v: &View,
) -> anyhow::Result<()> {
    let area = chart.plotting_area();
    let px = |x: f64, y: f64| (ext.x.0 + x / scale, ext.y.0 + y / scale);
    let (pw, ph) = area.dim_in_pixel();
    let (pw, ph) = (f64::from(pw), f64::from(ph));
    let black = RGBColor(30, 30, 30);
    let bar = 10.0 * scale;
    area.draw(&PathElement::new(
        vec![px(16.0, 16.0), px(16.0 + bar, 16.0)],
        black.stroke_width(3),
    ))
    .map_err(plot_err)?;
    area.draw(&Text::new(
        "10 mm",
        px(16.0, 40.0),
        (FAMILY, 14).into_font().color(&black),
    ))
    .map_err(plot_err)?;
    let o = (pw - 60.0, ph - 70.0);
    for (axis, name) in [
        ([1.0, 0.0, 0.0], "x"),
        ([0.0, 1.0, 0.0], "y"),
        ([0.0, 0.0, 1.0], "z"),
    ] {
        let (dx, dy) = v.project(axis);
        let tip = (o.0 + 32.0 * dx, o.1 + 32.0 * dy);
        area.draw(&PathElement::new(
            vec![px(o.0, o.1), px(tip.0, tip.1)],
            RGBColor(110, 110, 110).stroke_width(2),
        ))
        .map_err(plot_err)?;
        area.draw(&Text::new(
            name,
            px(o.0 + 40.0 * dx - 4.0, o.1 + 40.0 * dy + 8.0),
            (FAMILY, 13).into_font().color(&RGBColor(90, 90, 90)),
        ))
        .map_err(plot_err)?;
    }
    area.draw(&Text::new(
        "camera axes",
        px(o.0 - 40.0, o.1 - 46.0),
        (FAMILY, 12).into_font().color(&RGBColor(90, 90, 90)),
    ))
    .map_err(plot_err)?;
    Ok(())
}

/// An axis label, mm: `-5`, `12.5` (never `-0`).
fn mm_label(v: f64) -> String {
    let v = v + 0.0;
    if (v - v.round()).abs() < 1e-6 {
        format!("{:.0}", v.round() + 0.0)
    } else {
        format!("{v:.1}")
    }
}

fn fmt3(v: [f32; 3], digits: usize) -> String {
    format!("[{:.d$}, {:.d$}, {:.d$}]", v[0], v[1], v[2], d = digits)
}

/// The three title lines.
fn title_lines(fig: &FitFigure<'_>, scene: &Scene) -> [String; 3] {
    let truth_err = |e: &Estimate| {
        fig.truth.map(|t| {
            let c = e.pose.centre_mm;
            let d = (0..3)
                .map(|i| f64::from(c[i] - t.centre_mm[i]).powi(2))
                .sum::<f64>()
                .sqrt();
            format!(
                "   truth: normal off {:.1} deg, centre off {d:.1} mm",
                angle_between_rad(e.pose.normal, t.normal).to_degrees()
            )
        })
    };
    match fig.outcome {
        Outcome::Estimated(e) => {
            let src = match e.state_source {
                StateSource::Given => "given",
                StateSource::Auto => "auto",
            };
            let flags: Vec<_> = e.quality.flags.names().collect();
            let flags = if flags.is_empty() {
                String::new()
            } else {
                format!(" ({})", flags.join(", "))
            };
            let c = e.pose.centre_mm;
            let tilt = angle_between_rad(e.pose.normal, [-c[0], -c[1], -c[2]]).to_degrees();
            let eu = e.pose.euler_zyx_rad();
            let model = match &e.model {
                Model::Quadric(_) => format!(
                    "quadric surface, RMSE {:.2} mm, R2 {:.3}",
                    e.fit.rmse_mm, e.fit.r2
                ),
                Model::Ellipse(c) => format!(
                    "ellipse {:.1} x {:.1} mm, contour RMS {:.2} mm",
                    2.0 * c.semi_major_mm,
                    2.0 * c.semi_minor_mm,
                    e.fit.rmse_mm
                ),
                Model::Circle(c) => format!(
                    "circle d {:.1} mm, contour RMS {:.2} mm",
                    2.0 * c.semi_major_mm,
                    e.fit.rmse_mm
                ),
            };
            [
                format!(
                    "{}: {} ({src}), {} mode, quality {:.2}{flags}",
                    fig.name,
                    e.state,
                    e.mode.as_str(),
                    e.quality.score
                ),
                format!(
                    "centre {} mm   normal {} ({tilt:.1} deg from the line of sight)   \
                     Euler ZYX theta {:.1}, phi {:.1}, omega {:.1} deg",
                    fmt3(c, 1),
                    fmt3(e.pose.normal, 3),
                    eu[0].to_degrees(),
                    eu[1].to_degrees(),
                    eu[2].to_degrees()
                ),
                format!(
                    "model {model}   points {} valid, {} on the lips, {} fitted{}",
                    e.points.valid,
                    e.points.surface,
                    e.points.inliers,
                    truth_err(e).unwrap_or_default()
                ),
            ]
        }
        Outcome::Failed { kind, message } => [
            format!("{}: FAILED ({kind})", fig.name),
            message.to_string(),
            format!(
                "{}; no model, no posture{}",
                match scene.cloud_total {
                    0 => "no points to show".to_string(),
                    n => format!("{n} cloud points shown"),
                },
                if fig.truth.is_some() {
                    "; grey: the truth"
                } else {
                    ""
                }
            ),
        ],
    }
}

/// The legend row: a swatch and a label for each thing drawn.
fn draw_legend(area: &Area<'_>, fig: &FitFigure<'_>, scene: &Scene, y: i32) -> anyhow::Result<()> {
    let font: TextStyle = (FAMILY, 15).into();
    let mut x = 14;
    let mut item = |swatch: &dyn Fn(&Area<'_>, i32) -> anyhow::Result<()>,
                    label: String|
     -> anyhow::Result<()> {
        swatch(area, x)?;
        area.draw(&Text::new(label.clone(), (x + 30, y - 8), font.clone()))
            .map_err(plot_err)?;
        let (tw, _) = area.estimate_text_size(&label, &font).map_err(plot_err)?;
        x += 30 + tw as i32 + 28;
        Ok(())
    };
    let dot = |c: RGBColor| {
        move |a: &Area<'_>, x: i32| {
            a.draw(&Circle::new((x + 12, y), 5, c.filled()))
                .map_err(plot_err)
        }
    };
    let line = |c: RGBColor, w: u32| {
        move |a: &Area<'_>, x: i32| {
            a.draw(&PathElement::new(
                vec![(x, y), (x + 24, y)],
                c.stroke_width(w),
            ))
            .map_err(plot_err)
        }
    };
    let shown = if scene.cloud.len() < scene.cloud_total {
        format!(
            ", every {}th drawn",
            scene.cloud_total.div_ceil(scene.cloud.len().max(1))
        )
    } else {
        String::new()
    };
    if scene.cloud_total > 0 {
        item(
            &dot(CLOUD_NEAR),
            format!(
                "cloud, {} points{shown} (darker = farther)",
                scene.cloud_total
            ),
        )?;
    }
    if scene.skin_total > 0 {
        item(
            &dot(SKIN_CYAN),
            format!("skin ring, {} points", scene.skin_total),
        )?;
    }
    if !scene.contour.is_empty() {
        item(
            &dot(CONTOUR_MAGENTA),
            format!("traced contour, {} points", scene.contour.len()),
        )?;
    }
    if let Outcome::Estimated(e) = fig.outcome {
        let what = match e.model {
            Model::Quadric(_) => "fitted quadric surface (wireframe)",
            Model::Ellipse(_) => "fitted ellipse",
            Model::Circle(_) => "fitted circle",
        };
        item(&line(MODEL_BLUE, 3), what.into())?;
        item(
            &line(ARROW_GREEN, 4),
            format!("posture: outward normal, {ARROW_MM} mm"),
        )?;
    }
    if scene.truth.is_some() {
        let what = if scene.truth_contour.len() > 1 {
            "truth: normal, contour"
        } else {
            "true normal"
        };
        item(&line(TRUTH_GREY, 2), what.into())?;
    }
    Ok(())
}

/// Draws `fig` and writes it to `path` as a [`SIZE_PX`] PNG (the parent directory is created
/// if missing).
pub fn write_fit(path: &Path, fig: &FitFigure<'_>) -> anyhow::Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("{}: cannot create the directory", dir.display()))?;
    }
    let scene = Scene::new(fig);
    let oblique =
        View::oblique(scene.facing, OBLIQUE_TILT_DEG, OBLIQUE_AZIMUTH_DEG).unwrap_or(View::FRONT);
    render(path, SIZE_PX, |root| {
        let lines = title_lines(fig, &scene);
        let failed = matches!(fig.outcome, Outcome::Failed { .. });
        let first = if failed {
            RGBColor(190, 0, 0)
        } else {
            RGBColor(0, 0, 0)
        };
        root.draw(&Text::new(
            lines[0].clone(),
            (14, 8),
            FontDesc::new(FAMILY, 21.0, FontStyle::Bold).color(&first),
        ))
        .map_err(plot_err)?;
        for (i, l) in lines[1..].iter().enumerate() {
            root.draw(&Text::new(
                l.clone(),
                (14, 36 + 22 * i as i32),
                (FAMILY, 16),
            ))
            .map_err(plot_err)?;
        }
        draw_legend(root, fig, &scene, 92)?;
        let (_, body) = root.split_vertically(HEADER_PX);
        let (left, rest) = body.split_horizontally(OBLIQUE_PX);
        let (front, side) = rest.split_horizontally((SIZE_PX.0 - OBLIQUE_PX) / 2);
        let oblique_title = format!(
            "3-D view: from below, {OBLIQUE_TILT_DEG:.0} deg off the {} normal",
            if scene.arrow.is_some() {
                "estimated"
            } else if scene.truth.is_some() {
                "true"
            } else {
                "camera's"
            }
        );
        draw_panel(
            &left,
            &Panel {
                scene: &scene,
                view: oblique,
                title: &oblique_title,
                axes: None,
            },
        )?;
        draw_panel(
            &front,
            &Panel {
                scene: &scene,
                view: View::FRONT,
                title: "front: the camera's view",
                axes: Some(("x (mm)", "y (mm)")),
            },
        )?;
        draw_panel(
            &side,
            &Panel {
                scene: &scene,
                view: View::SIDE,
                title: "side: from the person's left, camera at left",
                axes: Some(("z (mm, depth)", "y (mm)")),
            },
        )?;
        Ok(())
    })
}
