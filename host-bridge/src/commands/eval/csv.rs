//! The CSV files: `results.csv` (one row per scene x mode x voxel size) and one summary CSV per
//! table (one row per table row x mode).
//!
//! RFC 4180: comma-separated, a header line, fields holding a comma, quote or line break
//! quoted with `"` (quotes doubled); `\n` line ends. Numbers are plain decimals; a failure's
//! quantile is `inf`, a missing number (no data, or a failed run's errors) an empty field.
//! Voxel sizes are in mm, 0 = no down-sampling.

use super::jobs::{Plan, Run, Scene};
use super::stats::Summary;
use super::tables::Table;

/// The columns of `results.csv`.
pub const RESULTS_COLUMNS: [&str; 35] = [
    "scene",
    "state",
    "perturbation",
    "condition",
    "shape",
    "tilt_deg",
    "yaw_deg",
    "pitch_deg",
    "roll_deg",
    "range_mm",
    "opening_width_mm",
    "opening_height_mm",
    "mode",
    "voxel_mm",
    "state_policy",
    "ok",
    "estimated_state",
    "state_ok",
    "angle_deg",
    "euler_dev_deg",
    "centre_mm",
    "quality_score",
    "low_quality",
    "quadric_rmse_mm",
    "quadric_mae_mm",
    "quadric_r2",
    "voxel_us",
    "fit_us",
    "time_us",
    "cpu_us",
    "error_kind",
    "error",
    "seed",
    "mouth_width_mm",
    "source",
];

/// The columns of every summary CSV after the table's own keys.
pub const SUMMARY_COLUMNS: [&str; 21] = [
    "mode",
    "voxel_mm",
    "n",
    "failures",
    "angle_mean_deg",
    "angle_median_deg",
    "angle_p95_deg",
    "angle_mean_fail180_deg",
    "euler_dev_mean_deg",
    "centre_mean_mm",
    "centre_median_mm",
    "state_ok_fraction",
    "low_quality_fraction",
    "quadric_n",
    "quadric_rmse_mean_mm",
    "quadric_mae_mean_mm",
    "quadric_r2_mean",
    "time_mean_ms",
    "time_median_ms",
    "cpu_mean_ms",
    "cpu_median_ms",
];

/// One field, quoted when it must be.
pub fn field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_owned()
    }
}

/// A number with `decimals` decimals; `inf` / `-inf`; empty for NaN.
pub fn number(v: f64, decimals: usize) -> String {
    if v.is_nan() {
        String::new()
    } else if v.is_infinite() {
        if v > 0.0 { "inf" } else { "-inf" }.to_owned()
    } else {
        format!("{v:.decimals$}")
    }
}

fn opt(v: Option<f64>, decimals: usize) -> String {
    v.map_or_else(String::new, |x| number(x, decimals))
}

fn line(fields: &[String]) -> String {
    let mut s = fields
        .iter()
        .map(|f| field(f))
        .collect::<Vec<_>>()
        .join(",");
    s.push('\n');
    s
}

fn state_policy(plan: &Plan) -> &'static str {
    use crate::commands::options::StateArg;
    if plan.given_state {
        return "given";
    }
    match plan.state {
        StateArg::Auto => "auto",
        StateArg::Closed => "closed",
        StateArg::HalfOpen => "half_open",
        StateArg::Open => "open",
    }
}

/// `results.csv`: one row per scene x mode x voxel size, in scene order, then mode, then voxel
/// size as given.
pub fn results(scenes: &[Scene], plan: &Plan, runs: &[Run]) -> String {
    let configs = plan.configs();
    let mut s = line(&RESULTS_COLUMNS.map(str::to_owned));
    for (i, scene) in scenes.iter().enumerate() {
        let t = &scene.truth;
        let ypr = t.head_ypr_deg;
        let source = if t.synth.is_some() {
            "synthetic"
        } else {
            "recorded"
        };
        for (j, c) in configs.iter().enumerate() {
            let run = &runs[i * configs.len() + j];
            let mut f: Vec<String> = vec![
                scene.name.clone(),
                t.state.name().to_owned(),
                t.perturbation(),
                t.condition().to_owned(),
                t.shape.clone().unwrap_or_default(),
                number(f64::from(t.tilt_deg()), 3),
                opt(ypr.map(|v| v[0]), 3),
                opt(ypr.map(|v| v[1]), 3),
                opt(ypr.map(|v| v[2]), 3),
                opt(t.range_mm, 2),
                opt(t.opening_mm.map(|o| o.width), 3),
                opt(t.opening_mm.map(|o| o.height), 3),
                plan.modes[c.mode].as_str().to_owned(),
                plan.voxels_mm[c.voxel].to_string(),
                state_policy(plan).to_owned(),
            ];
            match &run.result {
                Ok(r) => {
                    let q = r.quadric;
                    f.extend([
                        "true".to_owned(),
                        r.state.as_str().to_owned(),
                        r.errors.state_ok.to_string(),
                        number(f64::from(r.errors.angle_deg), 4),
                        number(f64::from(r.errors.euler_dev_deg), 4),
                        number(f64::from(r.errors.centre_mm), 4),
                        number(f64::from(r.quality_score), 4),
                        r.low_quality.to_string(),
                        opt(q.map(|m| f64::from(m.rmse_mm)), 4),
                        opt(q.map(|m| f64::from(m.mae_mm)), 4),
                        opt(q.map(|m| f64::from(m.r2)), 5),
                    ]);
                }
                Err(_) => {
                    f.push("false".to_owned());
                    f.extend(std::iter::repeat_n(String::new(), 10));
                }
            }
            f.extend([
                number(run.timing.voxel_us, 1),
                number(run.timing.fit_us, 1),
                number(run.timing.total, 1),
                opt(run.cpu_us, 1),
            ]);
            match &run.result {
                Ok(_) => f.extend([String::new(), String::new()]),
                Err(e) => f.extend([e.kind.to_owned(), e.message.clone()]),
            }
            f.extend([
                t.seed.map(|x| x.to_string()).unwrap_or_default(),
                opt(t.mouth_width_mm, 3),
                source.to_owned(),
            ]);
            debug_assert_eq!(f.len(), RESULTS_COLUMNS.len());
            s += &line(&f);
        }
    }
    s
}

fn summary_fields(st: &Summary) -> [String; 19] {
    [
        st.n.to_string(),
        st.failures.to_string(),
        number(st.angle_mean_deg, 4),
        number(st.angle_median_deg, 4),
        number(st.angle_p95_deg, 4),
        number(st.angle_mean_fail180_deg, 4),
        number(st.euler_mean_deg, 4),
        number(st.centre_mean_mm, 4),
        number(st.centre_median_mm, 4),
        number(st.state_ok, 4),
        number(st.low_quality, 4),
        st.quadric_n.to_string(),
        number(st.quadric_rmse_mm, 4),
        number(st.quadric_mae_mm, 4),
        number(st.quadric_r2, 5),
        number(st.time_mean_ms, 4),
        number(st.time_median_ms, 4),
        number(st.cpu_mean_ms, 4),
        number(st.cpu_median_ms, 4),
    ]
}

/// The summary CSV of `table`: its key columns, then [`SUMMARY_COLUMNS`]; one row per table
/// row x mode.
pub fn summary(table: &Table, plan: &Plan) -> String {
    let mut header: Vec<String> = table.key_names.iter().map(|k| (*k).to_owned()).collect();
    header.extend(SUMMARY_COLUMNS.map(str::to_owned));
    let mut s = line(&header);
    for g in &table.groups {
        for (m, st) in g.stats.iter().enumerate() {
            let mut f = g.keys.clone();
            f.push(plan.modes[m].as_str().to_owned());
            f.push(plan.voxels_mm[g.voxel].to_string());
            f.extend(summary_fields(st));
            s += &line(&f);
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fields_are_quoted_only_when_needed() {
        assert_eq!(field("plain"), "plain");
        assert_eq!(field("a,b"), "\"a,b\"");
        assert_eq!(field("say \"hi\""), "\"say \"\"hi\"\"\"");
        assert_eq!(field("two\nlines"), "\"two\nlines\"");
    }

    #[test]
    fn numbers_spell_failures_and_gaps() {
        assert_eq!(number(1.23456, 2), "1.23");
        assert_eq!(number(f64::INFINITY, 2), "inf");
        assert_eq!(number(f64::NAN, 2), "");
    }
}
