//! `error_vs_tilt.png` (the tilt table's scenes, first voxel size, one series per mode) and
//! `error_cdf.png` (every scene, one curve per mode x voxel size), drawn by
//! [`crate::figure`]. Failures are passed as `+inf`: the figures show them, never drop them.

use std::path::Path;

use super::jobs::{voxel_label, Plan, Run, Scene};
use super::tables::clean_or_all;
use crate::figure::{self, Series};

fn short_state(plan: &Plan) -> &'static str {
    use crate::commands::options::StateArg;
    if plan.given_state {
        return "given state";
    }
    match plan.state {
        StateArg::Auto => "auto state",
        StateArg::Closed => "state closed",
        StateArg::HalfOpen => "state half-open",
        StateArg::Open => "state open",
    }
}

/// Angle error against head tilt (deg) per mode, at the first voxel size.
pub fn error_vs_tilt(
    path: &Path,
    scenes: &[Scene],
    plan: &Plan,
    runs: &[Run],
) -> anyhow::Result<()> {
    let per_scene = plan.configs().len();
    let (subset, clean) = clean_or_all(scenes);
    let what = if clean { "clean scenes" } else { "scenes" };
    let series: Vec<Series> = (0..plan.modes.len())
        .map(|m| {
            let c = plan.config_index(m, 0);
            Series {
                label: plan.modes[m].as_str().to_owned(),
                points: subset
                    .iter()
                    .map(|&i| {
                        (
                            f64::from(scenes[i].truth.tilt_deg()),
                            runs[i * per_scene + c].angle_or_inf(),
                        )
                    })
                    .collect(),
            }
        })
        .collect();
    let title = format!(
        "Angle error vs head tilt: {} {what}, voxel {}, {}",
        subset.len(),
        voxel_label(plan.voxels_mm[0]),
        short_state(plan)
    );
    figure::error_vs_tilt(path, &title, &series)
}

/// Empirical CDF of the angle error (deg) per mode x voxel size, every scene.
pub fn error_cdf(path: &Path, scenes: &[Scene], plan: &Plan, runs: &[Run]) -> anyhow::Result<()> {
    let configs = plan.configs();
    let series: Vec<(String, Vec<f64>)> = configs
        .iter()
        .enumerate()
        .map(|(j, c)| {
            (
                format!(
                    "{} {}",
                    plan.modes[c.mode].as_str(),
                    voxel_label(plan.voxels_mm[c.voxel])
                ),
                (0..scenes.len())
                    .map(|i| runs[i * configs.len() + j].angle_or_inf())
                    .collect(),
            )
        })
        .collect();
    let title = format!(
        "Angle error CDF: {} scenes, {}",
        scenes.len(),
        short_state(plan)
    );
    figure::error_cdf(path, &title, &series)
}
