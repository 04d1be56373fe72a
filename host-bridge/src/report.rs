//! How results are printed: one JSON object per input (NDJSON) or a readable summary.

use mouthpose_kernel::estimate::Model;
use mouthpose_kernel::state::StateSource;
use mouthpose_kernel::{Error, Estimate};
use serde_json::{json, Value};

use crate::run::Timing;
use crate::truth::Errors;

fn r3(v: f32, digits: i32) -> f64 {
    let s = 10f64.powi(digits);
    (f64::from(v) * s).round() / s
}
fn v3(v: [f32; 3], digits: i32) -> Value {
    json!([r3(v[0], digits), r3(v[1], digits), r3(v[2], digits)])
}

/// The model as JSON: `kind` plus its parameters (mm, unit vectors).
pub fn model_json(model: &Model) -> Value {
    match model {
        Model::Quadric(q) => json!({
            "kind": "quadric",
            "equation": "w = c0 + c1 u + c2 v + c3 u^2 + c4 u v + c5 v^2 (mm, local frame)",
            "coeffs": q.coeffs.iter().map(|c| f64::from(*c)).collect::<Vec<_>>(),
            "frame": {"origin_mm": v3(q.frame.origin_mm, 3), "x": v3(q.frame.x, 6), "y": v3(q.frame.y, 6), "z": v3(q.frame.z, 6)},
        }),
        Model::Ellipse(c) => json!({
            "kind": "ellipse",
            "centre_mm": v3(c.frame.origin_mm, 3),
            "normal": v3(c.frame.z, 6),
            "major_axis": v3(c.frame.x, 6),
            "semi_major_mm": r3(c.semi_major_mm, 3),
            "semi_minor_mm": r3(c.semi_minor_mm, 3),
        }),
        Model::Circle(c) => json!({
            "kind": "circle",
            "centre_mm": v3(c.frame.origin_mm, 3),
            "normal": v3(c.frame.z, 6),
            "radius_mm": r3(c.semi_major_mm, 3),
        }),
    }
}

/// The JSON line of a successful input.
pub fn estimate_json(input: &str, e: &Estimate, timing: &Timing, truth: Option<&Errors>) -> Value {
    let euler = e.pose.euler_zyx_rad();
    let t = e.pose.transform();
    let mut v = json!({
        "input": input,
        "ok": true,
        "state": e.state.as_str(),
        "state_source": match e.state_source { StateSource::Given => "given", StateSource::Auto => "auto" },
        "evidence": {
            "opening_width_mm": r3(e.evidence.opening_width_mm, 3),
            "opening_height_mm": r3(e.evidence.opening_height_mm, 3),
            "aspect": r3(e.evidence.aspect, 4),
            "cavity_fraction": r3(e.evidence.cavity_fraction, 4),
        },
        "mode": e.mode.as_str(),
        "centre_mm": v3(e.pose.centre_mm, 3),
        "normal": v3(e.pose.normal, 6),
        "euler_zyx_deg": v3([euler[0].to_degrees(), euler[1].to_degrees(), euler[2].to_degrees()], 3),
        "transform": t.iter().map(|row| row.iter().map(|x| r3(*x, 6)).collect::<Vec<_>>()).collect::<Vec<_>>(),
        "model": model_json(&e.model),
        "fit": {"rmse_mm": r3(e.fit.rmse_mm, 4), "mae_mm": r3(e.fit.mae_mm, 4), "r2": r3(e.fit.r2, 5), "count": e.fit.count},
        "points": {"input": e.points.input, "valid": e.points.valid, "voxels": e.points.voxels, "surface": e.points.surface, "inliers": e.points.inliers},
        "quality": {
            "score": r3(e.quality.score, 3),
            "low": e.quality.is_low(),
            "arc_coverage": r3(e.quality.arc_coverage, 3),
            "flags": e.quality.flags.names().collect::<Vec<_>>(),
        },
        "timing_us": {"voxel": (timing.voxel_us * 10.0).round() / 10.0, "fit": (timing.fit_us * 10.0).round() / 10.0, "total": (timing.total * 10.0).round() / 10.0},
    });
    if let Some(err) = truth {
        v["truth_error"] = json!({
            "angle_deg": r3(err.angle_deg, 3), "euler_dev_deg": r3(err.euler_dev_deg, 3),
            "centre_mm": r3(err.centre_mm, 3), "state_ok": err.state_ok,
        });
    }
    v
}

/// The JSON line of a failed input.
pub fn error_json(input: &str, kind: &str, message: &str) -> Value {
    json!({"input": input, "ok": false, "error": {"kind": kind, "message": message}})
}

/// The JSON line of a kernel failure.
pub fn kernel_error_json(input: &str, e: &Error) -> Value {
    error_json(input, e.kind(), &e.to_string())
}

/// A readable multi-line summary.
pub fn estimate_text(input: &str, e: &Estimate, timing: &Timing, truth: Option<&Errors>) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let src = match e.state_source {
        StateSource::Given => "given".to_string(),
        StateSource::Auto => format!(
            "auto: opening {:.1} x {:.1} mm, aspect {:.2}",
            e.evidence.opening_width_mm, e.evidence.opening_height_mm, e.evidence.aspect
        ),
    };
    let _ = writeln!(s, "{input}: {} ({src}), {} mode", e.state, e.mode.as_str());
    let c = e.pose.centre_mm;
    let n = e.pose.normal;
    let tilt = mouthpose_kernel::pose::angle_between_rad(n, [-c[0], -c[1], -c[2]]).to_degrees();
    let _ = writeln!(s, "  centre   [{:8.2} {:8.2} {:8.2}] mm", c[0], c[1], c[2]);
    let _ = writeln!(
        s,
        "  normal   [{:8.4} {:8.4} {:8.4}]   ({tilt:.1} deg from the line of sight)",
        n[0], n[1], n[2]
    );
    let eu = e.pose.euler_zyx_rad();
    let _ = writeln!(
        s,
        "  euler    ZYX theta {:.2}  phi {:.2}  omega {:.2} deg",
        eu[0].to_degrees(),
        eu[1].to_degrees(),
        eu[2].to_degrees()
    );
    let model = match &e.model {
        Model::Quadric(_) => format!(
            "quadric surface, RMSE {:.3} mm, MAE {:.3} mm, R2 {:.3}",
            e.fit.rmse_mm, e.fit.mae_mm, e.fit.r2
        ),
        Model::Ellipse(c) => format!(
            "ellipse {:.1} x {:.1} mm, contour RMS {:.3} mm",
            2.0 * c.semi_major_mm,
            2.0 * c.semi_minor_mm,
            e.fit.rmse_mm
        ),
        Model::Circle(c) => format!(
            "circle d {:.1} mm, contour RMS {:.3} mm",
            2.0 * c.semi_major_mm,
            e.fit.rmse_mm
        ),
    };
    let _ = writeln!(s, "  model    {model}");
    let p = &e.points;
    let _ = writeln!(
        s,
        "  points   {} input, {} valid, {} voxels, {} on the lips, {} fitted",
        p.input, p.valid, p.voxels, p.surface, p.inliers
    );
    let flags: Vec<_> = e.quality.flags.names().collect();
    let _ = writeln!(
        s,
        "  quality  {:.2}{} (contour {:.0} %{}{})",
        e.quality.score,
        if e.quality.is_low() { " LOW" } else { "" },
        100.0 * e.quality.arc_coverage,
        if flags.is_empty() { "" } else { "; " },
        flags.join(", ")
    );
    let _ = writeln!(
        s,
        "  time     {:.2} ms in the kernel",
        timing.total / 1000.0
    );
    if let Some(t) = truth {
        let _ = writeln!(
            s,
            "  truth    normal off by {:.2} deg, centre off by {:.2} mm, state {}",
            t.angle_deg,
            t.centre_mm,
            if t.state_ok { "right" } else { "WRONG" }
        );
    }
    s
}
