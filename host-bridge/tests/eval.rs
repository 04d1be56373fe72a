//! `mouthpose eval` end to end on a small generated scene set (one scene per state x
//! perturbation, seed 21): the files it writes, their rows and columns, the summaries against
//! the per-scene rows, the per-scene rows against `mouthpose fit`, the same results on 1 and 2
//! threads, the old flags, and clear errors on bad input.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use mouthpose::commands::eval::csv::{RESULTS_COLUMNS, SUMMARY_COLUMNS};
use mouthpose::synth::{self, MouthState, Perturb, SceneSpec};

const MASTER_SEED: u64 = 21;
const STATES: [MouthState; 3] = [MouthState::Closed, MouthState::HalfOpen, MouthState::Open];
const PERTURBS: [Perturb; 3] = [Perturb::None, Perturb::PoorSeg, Perturb::Spoon];
/// The voxel sizes every run here uses, mm (0 = none), in this order.
const VOXELS: [&str; 2] = ["2", "0"];
const MODES: [&str; 2] = ["robust", "paper"];
/// Summary CSVs `--out` must hold (one per table).
const SUMMARIES: [&str; 7] = [
    "state_voxel",
    "closed_fit",
    "perturbation_voxel",
    "state_perturbation",
    "tilt",
    "shape",
    "time",
];
/// Columns that hold timings (they vary from run to run).
const TIMING_COLUMNS: [&str; 8] = [
    "voxel_us",
    "fit_us",
    "time_us",
    "cpu_us",
    "time_mean_ms",
    "time_median_ms",
    "cpu_mean_ms",
    "cpu_median_ms",
];

fn tmp() -> PathBuf {
    PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
}

/// The scene set, written once per test process (names as `mouthpose synth` writes them).
fn scenes_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tmp().join("eval-scenes");
        let _ = std::fs::remove_dir_all(&dir);
        for state in STATES {
            for perturb in PERTURBS {
                let spec = SceneSpec::for_cell(state, perturb, 35.0, [200.0, 350.0]);
                let scene =
                    synth::generate(&spec, synth::scene_seed(MASTER_SEED, state, perturb, 0));
                let name = format!("{}_{}_0000", state.name(), perturb.name());
                synth::write_scene(&dir.join(name), &scene).expect("write scene");
            }
        }
        dir
    })
}

fn mouthpose(args: &[&str], threads: &str) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mouthpose"))
        .args(args)
        .env("RAYON_NUM_THREADS", threads)
        .output()
        .expect("run mouthpose")
}

fn ok(out: &Output, what: &str) -> String {
    assert!(
        out.status.success(),
        "{what}: {:?}\nstderr: {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout.clone()).expect("utf-8 output")
}

/// `eval --given-state --voxels 2,0 --out DIR` on `threads` threads, run once per process.
fn eval_out(threads: &'static str) -> &'static Path {
    static ONE: OnceLock<PathBuf> = OnceLock::new();
    static TWO: OnceLock<PathBuf> = OnceLock::new();
    let cell = if threads == "1" { &ONE } else { &TWO };
    cell.get_or_init(|| {
        let out = tmp().join(format!("eval-out-{threads}"));
        let _ = std::fs::remove_dir_all(&out);
        let dir = scenes_dir().to_str().unwrap().to_owned();
        let o = mouthpose(
            &[
                "eval",
                &dir,
                "--given-state",
                "--modes",
                "robust,paper",
                "--voxels",
                &VOXELS.join(","),
                "--out",
                out.to_str().unwrap(),
                "--quiet",
            ],
            threads,
        );
        let stdout = ok(&o, "eval");
        assert_eq!(
            stdout,
            std::fs::read_to_string(out.join("tables.md")).unwrap(),
            "stdout is tables.md"
        );
        out
    })
}

/// RFC 4180 records: quoted fields, doubled quotes.
fn parse_csv(text: &str) -> Vec<Vec<String>> {
    let mut rows = vec![];
    let mut row = vec![];
    let mut field = String::new();
    let mut quoted = false;
    let mut chars = text.chars().peekable();
    while let Some(c) = chars.next() {
        match (quoted, c) {
            (true, '"') if chars.peek() == Some(&'"') => {
                chars.next();
                field.push('"');
            }
            (true, '"') => quoted = false,
            (true, c) => field.push(c),
            (false, '"') => quoted = true,
            (false, ',') => row.push(std::mem::take(&mut field)),
            (false, '\n') => {
                row.push(std::mem::take(&mut field));
                rows.push(std::mem::take(&mut row));
            }
            (false, c) => field.push(c),
        }
    }
    assert!(
        !quoted && field.is_empty() && row.is_empty(),
        "CSV ends mid-record"
    );
    rows
}

/// A CSV as a header and rows of name -> value.
struct Csv {
    header: Vec<String>,
    rows: Vec<BTreeMap<String, String>>,
}

fn read_csv(path: &Path) -> Csv {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut records = parse_csv(&text);
    assert!(!records.is_empty(), "{}: empty", path.display());
    let header = records.remove(0);
    let rows = records
        .into_iter()
        .map(|r| {
            assert_eq!(
                r.len(),
                header.len(),
                "{}: ragged row {r:?}",
                path.display()
            );
            header.iter().cloned().zip(r).collect()
        })
        .collect();
    Csv { header, rows }
}

fn f(row: &BTreeMap<String, String>, col: &str) -> f64 {
    let v = &row[col];
    match v.as_str() {
        "inf" => f64::INFINITY,
        "" => f64::NAN,
        _ => v.parse().unwrap_or_else(|e| panic!("{col} = {v:?}: {e}")),
    }
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a.is_nan() && b.is_nan()) || a == b || (a - b).abs() <= tol
}

fn scene_names() -> Vec<String> {
    let mut v: Vec<String> = STATES
        .iter()
        .flat_map(|s| {
            PERTURBS
                .iter()
                .map(move |p| format!("{}_{}_0000", s.name(), p.name()))
        })
        .collect();
    v.sort();
    v
}

#[test]
fn out_holds_every_file_with_the_expected_rows_and_columns() {
    let out = eval_out("2");
    for png in ["error_vs_tilt.png", "error_cdf.png"] {
        let bytes = std::fs::read(out.join(png)).unwrap();
        assert!(
            bytes.len() > 1000 && bytes.starts_with(b"\x89PNG\r\n\x1a\n"),
            "{png}"
        );
    }

    let results = read_csv(&out.join("results.csv"));
    assert_eq!(results.header, RESULTS_COLUMNS);
    // One row per scene x mode x voxel size, in scene, mode, voxel order.
    let mut expected = vec![];
    for s in scene_names() {
        for m in MODES {
            for v in VOXELS {
                expected.push((s.clone(), m.to_owned(), v.to_owned()));
            }
        }
    }
    let got: Vec<_> = results
        .rows
        .iter()
        .map(|r| (r["scene"].clone(), r["mode"].clone(), r["voxel_mm"].clone()))
        .collect();
    assert_eq!(got, expected);
    for r in &results.rows {
        assert_eq!(r["state_policy"], "given");
        assert_eq!(r["source"], "synthetic");
        match r["ok"].as_str() {
            "true" => {
                assert!(
                    f(r, "angle_deg") >= 0.0 && f(r, "centre_mm") >= 0.0,
                    "{r:?}"
                );
                assert_eq!(r["estimated_state"], r["state"], "given state: {r:?}");
                assert!(r["error_kind"].is_empty());
            }
            "false" => assert!(!r["error_kind"].is_empty() && r["angle_deg"].is_empty()),
            other => panic!("ok = {other:?}"),
        }
        assert!(f(r, "time_us") > 0.0, "{r:?}");
        #[cfg(unix)]
        assert!(f(r, "cpu_us") > 0.0, "{r:?}");
    }

    for name in SUMMARIES {
        let t = read_csv(&out.join(format!("{name}.csv")));
        assert!(
            t.header.ends_with(&SUMMARY_COLUMNS.map(str::to_owned)),
            "{name}: {:?}",
            t.header
        );
        assert!(!t.rows.is_empty(), "{name}: no rows");
    }
    // State x voxel: the clean scene of each state, and all three, per voxel size and mode.
    let sv = read_csv(&out.join("state_voxel.csv"));
    let keys: Vec<_> = sv
        .rows
        .iter()
        .map(|r| {
            (
                r["state"].as_str(),
                r["voxel_mm"].as_str(),
                r["mode"].as_str(),
                r["n"].as_str(),
            )
        })
        .collect();
    let mut want = vec![];
    for s in ["closed", "half_open", "open", "all"] {
        for v in VOXELS {
            for m in MODES {
                want.push((s, v, m, if s == "all" { "3" } else { "1" }));
            }
        }
    }
    assert_eq!(keys, want);
    // Closed fit: the quadric metrics are there for the clean closed scene.
    let cf = read_csv(&out.join("closed_fit.csv"));
    assert_eq!(cf.rows.len(), VOXELS.len() * MODES.len());
    for r in &cf.rows {
        assert_eq!(r["state"], "closed");
        if r["failures"] == "0" {
            assert_eq!(r["quadric_n"], "1", "{r:?}");
            let (rmse, mae, r2) = (
                f(r, "quadric_rmse_mean_mm"),
                f(r, "quadric_mae_mean_mm"),
                f(r, "quadric_r2_mean"),
            );
            assert!(
                rmse > 0.0 && mae > 0.0 && mae <= rmse + 1e-4 && r2 <= 1.0,
                "{r:?}"
            );
        }
    }
    // Perturbations: clean, the drawn poor-segmentation modes, spoon, all.
    let pv = read_csv(&out.join("perturbation_voxel.csv"));
    let kinds: BTreeSet<_> = pv.rows.iter().map(|r| r["perturbation"].clone()).collect();
    assert!(
        kinds.contains("clean") && kinds.contains("spoon") && kinds.contains("all"),
        "{kinds:?}"
    );
    assert!(
        kinds.iter().any(|k| k.starts_with("poor_seg:")),
        "{kinds:?}"
    );

    // tables.md: seven numbered tables, each with a consistent column count and the modes side
    // by side.
    let md = std::fs::read_to_string(out.join("tables.md")).unwrap();
    let headings: Vec<_> = md.lines().filter(|l| l.starts_with("## ")).collect();
    assert_eq!(headings.len(), SUMMARIES.len(), "{headings:?}");
    for (i, h) in headings.iter().enumerate() {
        assert!(h.starts_with(&format!("## {}. ", i + 1)), "{h}");
    }
    for block in md.split("\n## ").skip(1) {
        let rows: Vec<_> = block.lines().filter(|l| l.starts_with('|')).collect();
        assert!(rows.len() >= 3, "{block}");
        let cols = rows[0].matches('|').count();
        assert!(
            rows.iter().all(|r| r.matches('|').count() == cols),
            "{block}"
        );
        // Every metric column comes once per mode, robust then paper.
        let header: Vec<&str> = rows[0]
            .trim_matches('|')
            .split('|')
            .map(str::trim)
            .collect();
        let robust = header.iter().filter(|h| h.starts_with("robust ")).count();
        let paper = header.iter().filter(|h| h.starts_with("paper ")).count();
        assert!(robust > 0 && robust == paper, "{}", rows[0]);
    }
}

fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

/// Checks a summary row against the results rows it summarises (the CSV's 4-decimal rounding
/// is the only difference allowed).
fn check_summary(row: &BTreeMap<String, String>, members: &[&BTreeMap<String, String>]) {
    assert_eq!(f(row, "n") as usize, members.len(), "{row:?}");
    let fitted: Vec<_> = members.iter().filter(|r| r["ok"] == "true").collect();
    assert_eq!(
        f(row, "failures") as usize,
        members.len() - fitted.len(),
        "{row:?}"
    );
    let col = |c: &str| fitted.iter().map(|r| f(r, c)).collect::<Vec<_>>();
    for (summary, per_scene) in [
        ("angle_mean_deg", "angle_deg"),
        ("euler_dev_mean_deg", "euler_dev_deg"),
        ("centre_mean_mm", "centre_mm"),
    ] {
        assert!(
            close(f(row, summary), mean(&col(per_scene)), 2e-4),
            "{summary}: {} vs {} in {row:?}",
            f(row, summary),
            mean(&col(per_scene))
        );
    }
    // The target mean counts a failure as 180 deg.
    let fail180: Vec<f64> = members
        .iter()
        .map(|r| {
            if r["ok"] == "true" {
                f(r, "angle_deg")
            } else {
                180.0
            }
        })
        .collect();
    assert!(
        close(f(row, "angle_mean_fail180_deg"), mean(&fail180), 2e-4),
        "angle_mean_fail180_deg: {} vs {} in {row:?}",
        f(row, "angle_mean_fail180_deg"),
        mean(&fail180)
    );
    // The median ranks a failure worst.
    let mut ranked: Vec<f64> = members
        .iter()
        .map(|r| {
            if r["ok"] == "true" {
                f(r, "angle_deg")
            } else {
                f64::INFINITY
            }
        })
        .collect();
    ranked.sort_by(f64::total_cmp);
    let n = ranked.len();
    let median = if n % 2 == 1 {
        ranked[n / 2]
    } else if ranked[n / 2].is_infinite() {
        f64::INFINITY
    } else {
        0.5 * (ranked[n / 2 - 1] + ranked[n / 2])
    };
    assert!(
        close(f(row, "angle_median_deg"), median, 2e-4),
        "median {median} in {row:?}"
    );
    let quadrics: Vec<f64> = fitted
        .iter()
        .map(|r| f(r, "quadric_rmse_mm"))
        .filter(|v| !v.is_nan())
        .collect();
    assert_eq!(f(row, "quadric_n") as usize, quadrics.len(), "{row:?}");
    assert!(
        close(f(row, "quadric_rmse_mean_mm"), mean(&quadrics), 2e-4),
        "{row:?}"
    );
}

#[test]
fn summaries_agree_with_the_per_scene_rows() {
    let out = eval_out("2");
    let results = read_csv(&out.join("results.csv"));
    let rows_of = |mode: &str, voxel: &str, keep: &dyn Fn(&BTreeMap<String, String>) -> bool| {
        results
            .rows
            .iter()
            .filter(|r| r["mode"] == mode && r["voxel_mm"] == voxel && keep(r))
            .collect::<Vec<_>>()
    };
    let mut checked = 0;
    for row in &read_csv(&out.join("state_voxel.csv")).rows {
        let state = row["state"].clone();
        let members = rows_of(&row["mode"], &row["voxel_mm"], &|r| {
            r["perturbation"] == "clean" && (state == "all" || r["state"] == state)
        });
        check_summary(row, &members);
        checked += 1;
    }
    for row in &read_csv(&out.join("perturbation_voxel.csv")).rows {
        let p = row["perturbation"].clone();
        let members = rows_of(&row["mode"], &row["voxel_mm"], &|r| {
            p == "all" || r["perturbation"] == p
        });
        check_summary(row, &members);
        checked += 1;
    }
    for row in &read_csv(&out.join("state_perturbation.csv")).rows {
        assert_eq!(row["voxel_mm"], VOXELS[0], "the first voxel size");
        let (s, p) = (row["state"].clone(), row["perturbation"].clone());
        let members = rows_of(&row["mode"], &row["voxel_mm"], &|r| {
            (s == "all" || r["state"] == s) && (p == "all" || r["condition"] == p)
        });
        check_summary(row, &members);
        checked += 1;
    }
    assert!(checked >= 16 + 20 + 20, "checked {checked} summary rows");
}

#[test]
fn per_scene_rows_agree_with_fit() {
    let out = eval_out("2");
    let results = read_csv(&out.join("results.csv"));
    let dir = scenes_dir();
    let mut compared = 0;
    for state in STATES {
        let inputs: Vec<String> = PERTURBS
            .iter()
            .map(|p| {
                dir.join(format!("{}_{}_0000", state.name(), p.name()))
                    .display()
                    .to_string()
            })
            .collect();
        let state_arg = match state {
            MouthState::Closed => "closed",
            MouthState::HalfOpen => "half-open",
            MouthState::Open => "open",
        };
        for mode in MODES {
            for voxel in VOXELS {
                let mut args = vec![
                    "fit", "--json", "--mode", mode, "--voxel", voxel, "--state", state_arg,
                ];
                args.extend(inputs.iter().map(String::as_str));
                let o = mouthpose(&args, "2");
                // Exit status 3 = some inputs failed (each reported).
                assert!(
                    o.status.success() || o.status.code() == Some(3),
                    "fit: {o:?}"
                );
                for line in String::from_utf8(o.stdout).unwrap().lines() {
                    let v: serde_json::Value = serde_json::from_str(line).unwrap();
                    let scene = Path::new(v["input"].as_str().unwrap())
                        .file_name()
                        .unwrap()
                        .to_str()
                        .unwrap()
                        .to_owned();
                    let row = results
                        .rows
                        .iter()
                        .find(|r| {
                            r["scene"] == scene && r["mode"] == mode && r["voxel_mm"] == voxel
                        })
                        .unwrap_or_else(|| panic!("no results row for {scene} {mode} {voxel}"));
                    let fit_ok = v["ok"].as_bool().unwrap();
                    assert_eq!(row["ok"], fit_ok.to_string(), "{scene} {mode} {voxel}: {v}");
                    if fit_ok {
                        let t = &v["truth_error"];
                        for (json, csv) in [
                            ("angle_deg", "angle_deg"),
                            ("euler_dev_deg", "euler_dev_deg"),
                            ("centre_mm", "centre_mm"),
                        ] {
                            let a = t[json].as_f64().unwrap();
                            assert!(
                                close(a, f(row, csv), 6e-4),
                                "{scene} {mode} {voxel} {csv}: fit {a}, eval {}",
                                f(row, csv)
                            );
                        }
                        assert_eq!(row["estimated_state"], v["state"].as_str().unwrap());
                        if let Some(r) = v["fit"]["rmse_mm"]
                            .as_f64()
                            .filter(|_| v["model"]["kind"] == "quadric")
                        {
                            assert!(
                                close(r, f(row, "quadric_rmse_mm"), 6e-4),
                                "{scene}: rmse {r}"
                            );
                        }
                    } else {
                        assert_eq!(row["error_kind"], v["error"]["kind"].as_str().unwrap());
                    }
                    compared += 1;
                }
            }
        }
    }
    assert_eq!(
        compared,
        results.rows.len(),
        "every results row compared with fit"
    );
}

/// `text` without the columns named in [`TIMING_COLUMNS`] (CSV) or holding `ms/frame`
/// (Markdown tables).
fn without_timing(name: &str, text: &str) -> String {
    if name.ends_with(".csv") {
        let records = parse_csv(text);
        let drop: Vec<bool> = records[0]
            .iter()
            .map(|h| TIMING_COLUMNS.contains(&h.as_str()))
            .collect();
        assert!(name != "results.csv" || drop.iter().filter(|d| **d).count() == 4);
        return records
            .iter()
            .map(|r| {
                r.iter()
                    .zip(&drop)
                    .filter(|(_, d)| !**d)
                    .map(|(c, _)| c.as_str())
                    .collect::<Vec<_>>()
                    .join(",")
            })
            .collect::<Vec<_>>()
            .join("\n");
    }
    let mut out = String::new();
    let mut drop: Vec<bool> = vec![];
    for line in text.lines() {
        if let Some(inner) = line.strip_prefix('|') {
            let cells: Vec<&str> = inner.trim_end_matches('|').split('|').collect();
            if drop.is_empty() {
                drop = cells.iter().map(|c| c.contains("ms/frame")).collect();
                assert!(drop.iter().any(|d| *d), "no timing column in {line}");
            }
            let kept: Vec<&str> = cells
                .iter()
                .zip(&drop)
                .filter(|(_, d)| !**d)
                .map(|(c, _)| *c)
                .collect();
            out += &kept.join("|");
        } else {
            drop.clear();
            out += line;
        }
        out.push('\n');
    }
    out
}

#[test]
fn one_and_two_threads_give_the_same_results() {
    let (a, b) = (eval_out("1"), eval_out("2"));
    let mut names: Vec<String> = std::fs::read_dir(a)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    let mut want: Vec<String> = SUMMARIES.iter().map(|s| format!("{s}.csv")).collect();
    want.extend(
        [
            "error_cdf.png",
            "error_vs_tilt.png",
            "results.csv",
            "tables.md",
        ]
        .map(String::from),
    );
    want.sort();
    assert_eq!(names, want);
    for name in &names {
        let (x, y) = (
            std::fs::read(a.join(name)).unwrap(),
            std::fs::read(b.join(name)).unwrap(),
        );
        if name.ends_with(".png") {
            // The plots hold no timing.
            assert!(x == y, "{name} differs between 1 and 2 threads");
        } else {
            let (x, y) = (String::from_utf8(x).unwrap(), String::from_utf8(y).unwrap());
            assert_eq!(without_timing(name, &x), without_timing(name, &y), "{name}");
        }
    }
}

#[test]
fn the_old_flags_still_work() {
    let dir = scenes_dir().to_str().unwrap().to_owned();
    let out = tmp().join("eval-old-flags");
    std::fs::create_dir_all(&out).unwrap();
    let (md, csv) = (out.join("t.md"), out.join("r.csv"));
    let o = mouthpose(
        &[
            "eval",
            &dir,
            "--mode",
            "paper",
            "--voxel",
            "3",
            "--markdown",
            md.to_str().unwrap(),
            "--csv",
            csv.to_str().unwrap(),
        ],
        "2",
    );
    let stdout = ok(&o, "eval --mode --voxel");
    assert_eq!(stdout, std::fs::read_to_string(&md).unwrap());
    assert!(stdout.contains("paper fail") && !stdout.contains("robust fail"));
    let r = read_csv(&csv);
    assert_eq!(r.rows.len(), scene_names().len());
    assert!(r
        .rows
        .iter()
        .all(|x| x["mode"] == "paper" && x["voxel_mm"] == "3" && x["state_policy"] == "auto"));
}

#[test]
fn bad_input_is_a_clear_error() {
    let base = tmp().join("eval-bad");
    let _ = std::fs::remove_dir_all(&base);
    let empty = base.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let o = mouthpose(&["eval", empty.to_str().unwrap()], "1");
    assert_eq!(o.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("no scene directories"),
        "{o:?}"
    );

    let broken = base.join("broken");
    std::fs::create_dir_all(broken.join("scene_a")).unwrap();
    std::fs::write(broken.join("scene_a/truth.json"), "{\"format\": ").unwrap();
    let o = mouthpose(&["eval", broken.to_str().unwrap()], "1");
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("scene_a") && err.contains("truth.json"),
        "{err}"
    );

    // A truth without the scene's frame: the scene is named.
    let no_input = base.join("no_input");
    std::fs::create_dir_all(no_input.join("scene_b")).unwrap();
    std::fs::write(
        no_input.join("scene_b/truth.json"),
        r#"{"format": "mouthpose-truth/1", "state": "open", "centre_mm": [0, 0, 250], "normal": [0, 0, -1]}"#,
    )
    .unwrap();
    let o = mouthpose(&["eval", no_input.to_str().unwrap()], "1");
    assert_eq!(o.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("scene_b"),
        "{o:?}"
    );

    let dir = scenes_dir().to_str().unwrap().to_owned();
    // Refused while parsing the arguments (clap's usage error), before any scene is read.
    let o = mouthpose(&["eval", &dir, "--voxels", "1,-2"], "1");
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--voxels") && err.contains("-2"), "{err}");
}
