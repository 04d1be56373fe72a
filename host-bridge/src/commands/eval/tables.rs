//! The tables: which scenes each row holds, its summaries per mode, and the Markdown.
//!
//! | id | rows | scenes | voxel sizes |
//! | --- | --- | --- | --- |
//! | `state_voxel` | state x voxel size (the paper's Tables IV-VI) | clean | all |
//! | `closed_fit` | voxel size: the closed-mouth quadric's RMSE / MAE / R² | clean closed | all |
//! | `perturbation_voxel` | perturbation x voxel size | all | all |
//! | `state_perturbation` | state x perturbation family | all | the first |
//! | `tilt` | head tilt bins (normal against the line of sight) | clean | the first |
//! | `shape` | state x mouth shape | clean | the first |
//! | `time` | state x voxel size: kernel wall-clock and thread CPU time per frame | all | all |
//!
//! "Clean" means no perturbation; if the directory has no clean scene those tables use all
//! scenes and say so. Each table has an `all` row per voxel size where it is not a repeat.

use std::collections::BTreeMap;
use std::path::Path;

use super::jobs::{voxel_label, Plan, Run, Scene};
use super::stats::{summarise, Summary};
use crate::input::Prefer;

/// Edges of the head-tilt bins, deg: `[0, 10)`, `[10, 20)`, `[20, 30)`, `[30, inf)`.
pub const TILT_EDGES_DEG: [f64; 3] = [10.0, 20.0, 30.0];

/// One column of a Markdown table (repeated per mode).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Col {
    /// Failed runs.
    Fail,
    /// Angle error mean / median / p95, deg.
    Angle,
    /// Mean angle error with failures counted as 180 deg.
    AngleFail180,
    /// Mean Euler deviation, deg.
    Euler,
    /// Median centre error, mm.
    Centre,
    /// Fraction of estimates with the true state.
    StateOk,
    /// Fraction of estimates flagged low quality.
    LowQuality,
    /// Quadric fits counted.
    QuadricN,
    /// Mean quadric RMSE, mm.
    Rmse,
    /// Mean quadric MAE, mm.
    Mae,
    /// Mean quadric R².
    R2,
    /// Median kernel time per frame, ms.
    Time,
    /// Mean kernel time per frame, ms.
    TimeMean,
    /// Median thread CPU time per frame, ms.
    Cpu,
    /// Mean thread CPU time per frame, ms.
    CpuMean,
}

impl Col {
    fn header(self) -> &'static str {
        match self {
            Col::Fail => "fail",
            Col::Angle => "angle° mean / med / p95",
            Col::AngleFail180 => "mean° fail=180",
            Col::Euler => "Euler°",
            Col::Centre => "centre mm (med)",
            Col::StateOk => "state ok",
            Col::LowQuality => "low q",
            Col::QuadricN => "fits",
            Col::Rmse => "RMSE mm",
            Col::Mae => "MAE mm",
            Col::R2 => "R²",
            Col::Time => "ms/frame (med)",
            Col::TimeMean => "ms/frame (mean)",
            Col::Cpu => "CPU ms/frame (med)",
            Col::CpuMean => "CPU ms/frame (mean)",
        }
    }

    fn cell(self, s: &Summary) -> String {
        match self {
            Col::Fail => s.failures.to_string(),
            Col::Angle => format!(
                "{} / {} / {}",
                num(s.angle_mean_deg, 2),
                num(s.angle_median_deg, 2),
                num(s.angle_p95_deg, 2)
            ),
            Col::AngleFail180 => num(s.angle_mean_fail180_deg, 2),
            Col::Euler => num(s.euler_mean_deg, 2),
            Col::Centre => num(s.centre_median_mm, 2),
            Col::StateOk => percent(s.state_ok),
            Col::LowQuality => percent(s.low_quality),
            Col::QuadricN => s.quadric_n.to_string(),
            Col::Rmse => num(s.quadric_rmse_mm, 3),
            Col::Mae => num(s.quadric_mae_mm, 3),
            Col::R2 => num(s.quadric_r2, 3),
            Col::Time => num(s.time_median_ms, 2),
            Col::TimeMean => num(s.time_mean_ms, 2),
            Col::Cpu => num(s.cpu_median_ms, 2),
            Col::CpuMean => num(s.cpu_mean_ms, 2),
        }
    }
}

/// `1.23`, `∞` (a failure), `–` (no data).
fn num(v: f64, decimals: usize) -> String {
    if v.is_nan() {
        "–".to_owned()
    } else if v.is_infinite() {
        "∞".to_owned()
    } else {
        format!("{v:.decimals$}")
    }
}

fn percent(v: f64) -> String {
    if v.is_nan() {
        "–".to_owned()
    } else {
        format!("{:.0} %", 100.0 * v)
    }
}

/// One row: its keys, voxel size, scenes and one summary per mode.
#[derive(Debug, Clone)]
pub struct Group {
    /// Key values, one per [`Table::key_names`].
    pub keys: Vec<String>,
    /// Index into [`Plan::voxels_mm`].
    pub voxel: usize,
    /// Indices into the scenes.
    pub scenes: Vec<usize>,
    /// Summary per mode (index into [`Plan::modes`]).
    pub stats: Vec<Summary>,
}

/// One table.
#[derive(Debug, Clone)]
pub struct Table {
    /// Stem of its summary CSV and anchor.
    pub id: &'static str,
    /// Heading.
    pub title: String,
    /// Names of the key columns.
    pub key_names: Vec<&'static str>,
    /// Whether the voxel size is a row key (else every row is at the first voxel size).
    pub by_voxel: bool,
    /// Columns shown in Markdown (the CSV has every field).
    pub cols: Vec<Col>,
    /// Rows.
    pub groups: Vec<Group>,
}

/// A key value with its sort rank (rows sort by rank, then by name).
type Key = (u32, String);

fn state_key(s: &Scene) -> Key {
    let rank = crate::synth::MouthState::ALL
        .iter()
        .position(|x| *x == s.truth.state)
        .unwrap_or(0) as u32;
    (rank, s.truth.state.name().to_owned())
}

/// The bin of a head tilt, deg: `0-10°`, `10-20°`, `20-30°`, `>= 30°` (`unknown` if not finite).
pub fn tilt_bin(tilt_deg: f64) -> Key {
    if !tilt_deg.is_finite() {
        return (u32::MAX - 1, "unknown".to_owned());
    }
    let k = TILT_EDGES_DEG.iter().filter(|e| tilt_deg >= **e).count();
    let label = match k {
        0 => format!("0-{}°", TILT_EDGES_DEG[0]),
        k if k < TILT_EDGES_DEG.len() => {
            format!("{}-{}°", TILT_EDGES_DEG[k - 1], TILT_EDGES_DEG[k])
        }
        _ => format!(">= {}°", TILT_EDGES_DEG[TILT_EDGES_DEG.len() - 1]),
    };
    (k as u32, label)
}

fn tilt_key(s: &Scene) -> Key {
    tilt_bin(f64::from(s.truth.tilt_deg()))
}

fn shape_key(s: &Scene) -> Key {
    match &s.truth.shape {
        Some(name) => (0, name.clone()),
        None => (1, "unknown".to_owned()),
    }
}

fn perturbation_key(s: &Scene) -> Key {
    let p = s.truth.perturbation();
    (u32::from(!s.truth.is_clean()), p)
}

fn family_key(s: &Scene) -> Key {
    let f = s.truth.condition();
    let rank = match f {
        "clean" => 0,
        "poor_seg" => 1,
        "spoon" => 2,
        _ => 3,
    };
    (rank, f.to_owned())
}

const ALL: &str = "all";

/// Groups `scenes` (indices) by `dims`, in key order; with `all_row`, one more group of every
/// scene (keys `all`) when there is more than one group.
fn group_by(
    all: &[Scene],
    scenes: &[usize],
    dims: &[fn(&Scene) -> Key],
    all_row: bool,
) -> Vec<(Vec<String>, Vec<usize>)> {
    let mut map: BTreeMap<Vec<Key>, Vec<usize>> = BTreeMap::new();
    for &i in scenes {
        map.entry(dims.iter().map(|d| d(&all[i])).collect())
            .or_default()
            .push(i);
    }
    let many = map.len() > 1;
    let mut out: Vec<(Vec<String>, Vec<usize>)> = map
        .into_iter()
        .map(|(k, v)| (k.into_iter().map(|(_, s)| s).collect(), v))
        .collect();
    if all_row && many {
        out.push((vec![ALL.to_owned(); dims.len()], scenes.to_vec()));
    }
    out
}

fn summaries(plan: &Plan, runs: &[Run], scenes: &[usize], voxel: usize) -> Vec<Summary> {
    let per_scene = plan.configs().len();
    (0..plan.modes.len())
        .map(|m| {
            let c = plan.config_index(m, voxel);
            summarise(scenes.iter().map(|&s| &runs[s * per_scene + c]))
        })
        .collect()
}

struct Builder<'a> {
    scenes: &'a [Scene],
    plan: &'a Plan,
    runs: &'a [Run],
}

impl Builder<'_> {
    #[allow(clippy::too_many_arguments)]
    fn table(
        &self,
        id: &'static str,
        title: String,
        key_names: Vec<&'static str>,
        dims: &[fn(&Scene) -> Key],
        subset: &[usize],
        by_voxel: bool,
        all_row: bool,
        cols: Vec<Col>,
    ) -> Option<Table> {
        let rows = group_by(self.scenes, subset, dims, all_row);
        let voxels: Vec<usize> = if by_voxel {
            (0..self.plan.voxels_mm.len()).collect()
        } else {
            vec![0]
        };
        let groups: Vec<Group> = rows
            .into_iter()
            .flat_map(|(keys, scenes)| {
                voxels.iter().map(move |&voxel| Group {
                    stats: summaries(self.plan, self.runs, &scenes, voxel),
                    keys: keys.clone(),
                    voxel,
                    scenes: scenes.clone(),
                })
            })
            .collect();
        (!groups.is_empty()).then_some(Table {
            id,
            title,
            key_names,
            by_voxel,
            cols,
            groups,
        })
    }
}

/// The scenes of the clean-scene tables and of the tilt plot: the clean ones (then `true`),
/// or every scene if none is clean (`false`).
pub fn clean_or_all(scenes: &[Scene]) -> (Vec<usize>, bool) {
    let clean: Vec<usize> = (0..scenes.len())
        .filter(|&i| scenes[i].truth.is_clean())
        .collect();
    if clean.is_empty() {
        ((0..scenes.len()).collect(), false)
    } else {
        (clean, true)
    }
}

/// Builds every table (see the module docs) from `runs` (`runs[scene * configs + config]`).
pub fn build(scenes: &[Scene], plan: &Plan, runs: &[Run]) -> Vec<Table> {
    let b = Builder { scenes, plan, runs };
    let every: Vec<usize> = (0..scenes.len()).collect();
    let (subset, clean) = clean_or_all(scenes);
    let which = if clean {
        "clean scenes"
    } else {
        "all scenes: none is clean"
    };
    let closed: Vec<usize> = subset
        .iter()
        .copied()
        .filter(|&i| scenes[i].truth.state == crate::synth::MouthState::Closed)
        .collect();
    let v0 = voxel_label(plan.voxels_mm[0]);
    // The thread's CPU time where there is a clock for it: on a shared machine the wall-clock
    // time mostly measures the other processes.
    let time = if runs.iter().all(|r| r.cpu_us.is_some()) {
        Col::Cpu
    } else {
        Col::Time
    };
    let core = vec![
        Col::Fail,
        Col::Angle,
        Col::AngleFail180,
        Col::Euler,
        Col::Centre,
        time,
    ];
    let mut trust = vec![
        Col::Fail,
        Col::Angle,
        Col::AngleFail180,
        Col::Euler,
        Col::Centre,
    ];
    if !plan.given_state {
        trust.push(Col::StateOk);
    }
    trust.extend([Col::LowQuality, time]);
    [
        b.table(
            "state_voxel",
            format!("By state and voxel size ({which})"),
            vec!["state"],
            &[state_key],
            &subset,
            true,
            true,
            core.clone(),
        ),
        b.table(
            "closed_fit",
            format!("Closed mouths: quadric surface fit ({which}; the paper's RMSE / MAE / R²)"),
            vec!["state"],
            &[state_key],
            &closed,
            true,
            false,
            vec![Col::QuadricN, Col::Rmse, Col::Mae, Col::R2, time],
        ),
        b.table(
            "perturbation_voxel",
            "By perturbation and voxel size (all scenes)".to_owned(),
            vec!["perturbation"],
            &[perturbation_key],
            &every,
            true,
            true,
            core.clone(),
        ),
        b.table(
            "state_perturbation",
            format!("By state and perturbation (all scenes, voxel {v0})"),
            vec!["state", "perturbation"],
            &[state_key, family_key],
            &every,
            false,
            true,
            trust,
        ),
        b.table(
            "tilt",
            format!(
                "By head tilt: the true normal against the line of sight ({which}, voxel {v0})"
            ),
            vec!["tilt"],
            &[tilt_key],
            &subset,
            false,
            true,
            core.clone(),
        ),
        b.table(
            "shape",
            format!("By mouth shape ({which}, voxel {v0})"),
            vec!["state", "shape"],
            &[state_key, shape_key],
            &subset,
            false,
            false,
            core,
        ),
        b.table(
            "time",
            "Time per frame (all scenes): kernel wall-clock time and the thread's CPU time"
                .to_owned(),
            vec!["state"],
            &[state_key],
            &every,
            true,
            true,
            vec![Col::Time, Col::TimeMean, Col::Cpu, Col::CpuMean],
        ),
    ]
    .into_iter()
    .flatten()
    .collect()
}

/// `robust, paper`.
pub fn modes_label(plan: &Plan) -> String {
    plan.modes
        .iter()
        .map(|m| m.as_str())
        .collect::<Vec<_>>()
        .join(", ")
}

/// The Markdown of one table.
pub fn table_markdown(t: &Table, plan: &Plan) -> String {
    let mut header: Vec<String> = t.key_names.iter().map(|k| (*k).to_owned()).collect();
    if t.by_voxel {
        header.push("voxel".to_owned());
    }
    header.push("n".to_owned());
    let keys_n = header.len();
    for c in &t.cols {
        for m in &plan.modes {
            header.push(format!("{} {}", m.as_str(), c.header()));
        }
    }
    let mut s = format!("| {} |\n|", header.join(" | "));
    for i in 0..header.len() {
        s += if i + 1 < keys_n { "---|" } else { "---:|" };
    }
    s.push('\n');
    for g in &t.groups {
        let mut cells = g.keys.clone();
        if t.by_voxel {
            cells.push(voxel_label(plan.voxels_mm[g.voxel]));
        }
        cells.push(g.scenes.len().to_string());
        for c in &t.cols {
            for st in &g.stats {
                cells.push(c.cell(st));
            }
        }
        s += &format!("| {} |\n", cells.join(" | "));
    }
    s
}

/// The whole `tables.md`: what was run, the conventions, then every table.
pub fn markdown(dir: &Path, scenes: &[Scene], plan: &Plan, tables: &[Table]) -> String {
    let clean = scenes.iter().filter(|s| s.truth.is_clean()).count();
    let mut by_state = String::new();
    for st in crate::synth::MouthState::ALL {
        let k = scenes.iter().filter(|s| s.truth.state == st).count();
        if k > 0 {
            by_state += &format!(
                "{}{} {k}",
                if by_state.is_empty() { "; " } else { ", " },
                st.name()
            );
        }
    }
    let voxels: Vec<String> = plan.voxels_mm.iter().map(|v| voxel_label(*v)).collect();
    let mut s = String::from("# mouthpose eval\n\n");
    s += &format!(
        "- Scenes: {} in `{}` ({clean} clean, {} perturbed{by_state}).\n",
        scenes.len(),
        dir.display(),
        scenes.len() - clean
    );
    s += &format!(
        "- Modes: {}; voxel sizes: {}; state: {}; grid anchor: {}; input: {}.\n",
        modes_label(plan),
        voxels.join(", "),
        plan.state_label(),
        match plan.anchor {
            crate::commands::options::AnchorArg::World => "world",
            crate::commands::options::AnchorArg::Open3d => "open3d",
        },
        match plan.prefer {
            Prefer::Depth => "the depth frame (the cloud where there is none)",
            Prefer::Cloud => "the cloud (the depth frame where there is none)",
        }
    );
    s += "- Angle: between the estimated and the true normal, deg. Euler: the paper's Euler ZYX \
          deviation (Eqs. 17-18), mean, deg. Centre: distance between the estimated and the true \
          centre, median, mm. RMSE / MAE / R²: the closed-mouth quadric's (Eqs. 12-15), mean.\n";
    s += "- A failure (a typed error, no estimate) is counted in `fail`, left out of every mean \
          but `mean° fail=180` (which counts it as 180°, the rule of issue #2's targets) and of \
          the centre median, and ranked worst in the angle median and p95 (shown as ∞ when it \
          is reached) and in the CDF plot. Quantiles interpolate linearly.\n";
    s += "- Time per frame, ms, median unless marked, failures included. `CPU ms/frame`: the \
          thread's CPU time over the whole in-process run (the kernel plus the host's voxel \
          storage, which scans the mask: about 0.1-0.2 ms); it does not grow when other \
          processes share the cores. `ms/frame` (last table): the kernel's wall-clock time \
          (deprojection, voxel grid, fit), as `fit --json` reports it. Timings vary from run to \
          run; every other number is the same whatever the number of threads.\n";
    for (i, t) in tables.iter().enumerate() {
        s += &format!("\n## {}. {}\n\n", i + 1, t.title);
        s += &table_markdown(t, plan);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tilt_bins_have_closed_lower_edges() {
        assert_eq!(tilt_bin(0.0), (0, "0-10°".to_owned()));
        assert_eq!(tilt_bin(9.99), (0, "0-10°".to_owned()));
        assert_eq!(tilt_bin(10.0), (1, "10-20°".to_owned()));
        assert_eq!(tilt_bin(29.9), (2, "20-30°".to_owned()));
        assert_eq!(tilt_bin(30.0), (3, ">= 30°".to_owned()));
        assert_eq!(tilt_bin(75.0), (3, ">= 30°".to_owned()));
        assert_eq!(tilt_bin(f64::NAN).1, "unknown");
    }

    #[test]
    fn numbers_show_failures_and_missing_data() {
        assert_eq!(num(1.234, 2), "1.23");
        assert_eq!(num(f64::INFINITY, 2), "∞");
        assert_eq!(num(f64::NAN, 2), "–");
        assert_eq!(percent(0.5), "50 %");
    }
}
