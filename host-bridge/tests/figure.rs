//! The PNG figures (`fit --figure`, `eval`'s plots): each file exists, decodes, has the
//! documented size, and shows the expected colours where they belong: the red cloud, the blue
//! model and the green posture arrow in every panel of a fit, the contour in the front view,
//! an honest CDF for a series with failures. Scenes come from `mouthpose synth` (seed 7).
//!
//! The figures need a TrueType font (`fonts-dejavu-core`); without one these tests fail with
//! the install hint, they are not skipped.

use std::path::{Path, PathBuf};
use std::process::Command;

use mouthpose::figure::fit::{
    ARROW_GREEN, CONTOUR_MAGENTA, HEADER_PX, MODEL_BLUE, OBLIQUE_PX, SIZE_PX, SKIN_CYAN,
};
use mouthpose::figure::{self, FitFigure, Outcome, Series, TruthOverlay};
use mouthpose::input::Input;
use mouthpose::run;
use mouthpose::skin_ring::DEFAULT_RING;
use mouthpose::synth::{self, MouthState as SynthState, Perturb, SceneSpec};
use mouthpose_kernel::pipeline::Config;
use mouthpose_kernel::{MouthState, StatePolicy};

/// A fresh scratch directory for one test.
fn scratch(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("figure-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("create scratch directory");
    d
}

/// Decodes a PNG (any colour type) to 8-bit RGB: (width, height, pixels).
fn decode(path: &Path) -> (u32, u32, Vec<[u8; 3]>) {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut dec = png::Decoder::new(std::io::BufReader::new(file));
    dec.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = dec.read_info().expect("PNG header");
    let mut buf = vec![0; reader.output_buffer_size().expect("size")];
    let info = reader.next_frame(&mut buf).expect("PNG data");
    let channels = info.color_type.samples();
    assert!(
        channels >= 3,
        "expected a colour PNG, got {:?}",
        info.color_type
    );
    let px = buf[..info.buffer_size()]
        .chunks_exact(channels)
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    (info.width, info.height, px)
}

struct Image {
    w: u32,
    px: Vec<[u8; 3]>,
}

/// A pixel rectangle: x0..x1, y0..y1.
type Region = (u32, u32, u32, u32);

impl Image {
    fn open(path: &Path) -> Image {
        let (w, h, px) = decode(path);
        assert_eq!((w, h), SIZE_PX, "{}: size", path.display());
        Image { w, px }
    }
    /// Pixels in `r` for which `is` holds.
    fn find(&self, r: Region, is: impl Fn([u8; 3]) -> bool) -> Vec<(u32, u32)> {
        let mut out = Vec::new();
        for y in r.2..r.3 {
            for x in r.0..r.1 {
                if is(self.px[(y * self.w + x) as usize]) {
                    out.push((x, y));
                }
            }
        }
        out
    }
}

fn near(c: plotters::style::RGBColor, tol: i32) -> impl Fn([u8; 3]) -> bool {
    move |p| {
        (i32::from(p[0]) - i32::from(c.0)).abs() <= tol
            && (i32::from(p[1]) - i32::from(c.1)).abs() <= tol
            && (i32::from(p[2]) - i32::from(c.2)).abs() <= tol
    }
}

/// The cloud's reds, from far (130, 20, 20) to near (235, 45, 40).
fn is_cloud_red(p: [u8; 3]) -> bool {
    p[0] >= 120 && p[1] <= 60 && p[2] <= 60 && u16::from(p[0]) > 2 * u16::from(p[1]) + 40
}

const PANELS: [(&str, Region); 3] = [
    ("3-D", (0, OBLIQUE_PX, HEADER_PX, SIZE_PX.1)),
    (
        "front",
        (
            OBLIQUE_PX,
            OBLIQUE_PX + (SIZE_PX.0 - OBLIQUE_PX) / 2,
            HEADER_PX,
            SIZE_PX.1,
        ),
    ),
    (
        "side",
        (
            OBLIQUE_PX + (SIZE_PX.0 - OBLIQUE_PX) / 2,
            SIZE_PX.0,
            HEADER_PX,
            SIZE_PX.1,
        ),
    ),
];
const HEADER: Region = (0, SIZE_PX.0, 0, HEADER_PX);

fn bbox(px: &[(u32, u32)]) -> (u32, u32, u32, u32) {
    let xs = px.iter().map(|p| p.0);
    let ys = px.iter().map(|p| p.1);
    (
        xs.clone().min().unwrap(),
        xs.max().unwrap(),
        ys.clone().min().unwrap(),
        ys.max().unwrap(),
    )
}

fn centroid(px: &[(u32, u32)]) -> (f64, f64) {
    let n = px.len() as f64;
    (
        px.iter().map(|p| f64::from(p.0)).sum::<f64>() / n,
        px.iter().map(|p| f64::from(p.1)).sum::<f64>() / n,
    )
}

fn inside(c: (f64, f64), b: (u32, u32, u32, u32)) -> bool {
    c.0 >= f64::from(b.0) && c.0 <= f64::from(b.1) && c.1 >= f64::from(b.2) && c.1 <= f64::from(b.3)
}

fn scene(state: SynthState) -> synth::Scene {
    synth::generate(
        &SceneSpec::for_cell(state, Perturb::None, 35.0, [200.0, 350.0]),
        synth::scene_seed(7, state, Perturb::None, 0),
    )
}

fn depth_input(s: &synth::Scene) -> Input {
    Input::Depth {
        depth: s.depth.clone(),
        mask: s.mask.clone(),
        intrinsics: s.intrinsics,
    }
}

#[test]
fn fit_figures_show_cloud_model_contour_and_arrow_in_every_panel_for_each_state() {
    figure::check_font().expect("the figure font");
    let dir = scratch("states");
    for (state, kernel_state) in [
        (SynthState::Closed, MouthState::Closed),
        (SynthState::HalfOpen, MouthState::HalfOpen),
        (SynthState::Open, MouthState::Open),
    ] {
        let s = scene(state);
        let input = depth_input(&s);
        let config = Config {
            state: StatePolicy::Given(kernel_state),
            ..Config::default()
        };
        let mut contour = Vec::new();
        let (result, _) = run::estimate_traced(
            &input,
            &config,
            None,
            Some(DEFAULT_RING),
            Some(&mut contour),
        );
        let e = result.unwrap_or_else(|err| panic!("{state:?}: {err}"));
        let cloud = run::points_of(&input, &config);
        let skin = run::skin_points_of(&input, &config, Some(DEFAULT_RING));
        assert!(skin.len() > 500, "{state:?}: {} ring points", skin.len());
        let path = dir.join(format!("{}.png", kernel_state.as_str()));
        let truth = TruthOverlay::of(&s.truth);
        let fig = FitFigure {
            name: kernel_state.as_str(),
            cloud_mm: &cloud,
            skin_mm: &skin,
            contour_mm: &contour,
            outcome: Outcome::Estimated(&e),
            truth: Some(&truth),
        };
        figure::write_fit(&path, &fig).expect("write the figure");
        let img = Image::open(&path);
        let bytes = std::fs::metadata(&path).unwrap().len();
        assert!(bytes < 200_000, "{state:?}: {bytes} bytes");
        for (panel, region) in PANELS {
            let red = img.find(region, is_cloud_red);
            let blue = img.find(region, near(MODEL_BLUE, 12));
            let green = img.find(region, near(ARROW_GREEN, 12));
            let what = format!("{state:?}, {panel} panel");
            assert!(red.len() > 1000, "{what}: {} red pixels", red.len());
            assert!(blue.len() > 150, "{what}: {} blue pixels", blue.len());
            assert!(green.len() > 40, "{what}: {} green pixels", green.len());
            // The skin ring is drawn round the cloud: its box holds the cloud's middle.
            let cyan = img.find(region, near(SKIN_CYAN, 12));
            assert!(cyan.len() > 100, "{what}: {} ring pixels", cyan.len());
            assert!(
                inside(centroid(&red), bbox(&cyan)),
                "{what}: the ring is not round the cloud"
            );
            // The model lies on the cloud, and the arrow starts on it.
            let cloud_box = bbox(&red);
            assert!(
                inside(centroid(&blue), cloud_box),
                "{what}: model off the cloud"
            );
            if panel == "front" {
                assert!(
                    inside(centroid(&green), cloud_box),
                    "{what}: arrow off the cloud"
                );
                let magenta = img.find(region, near(CONTOUR_MAGENTA, 12));
                assert!(
                    magenta.len() > 30,
                    "{what}: {} contour pixels",
                    magenta.len()
                );
            }
        }
        // A success has a black title, no failure red.
        let fail_red = img.find(HEADER, near(plotters::style::RGBColor(190, 0, 0), 20));
        assert!(fail_red.is_empty(), "{state:?}: failure-red title");
    }
}

#[test]
fn a_failed_fit_still_gets_a_figure_with_its_cloud_and_the_error() {
    figure::check_font().expect("the figure font");
    let dir = scratch("failed");
    // A straight line of points: no lip surface.
    let line: Vec<[f32; 3]> = (-40..40)
        .map(|t| [t as f32 * 0.5, t as f32 * 0.25, 300.0 + t as f32 * 0.1])
        .collect();
    let (result, _) = run::estimate(&Input::Cloud(line.clone()), &Config::default(), None, None);
    let err = result.expect_err("a line cannot be fitted");
    let message = err.to_string();
    let path = dir.join("line.png");
    let fig = FitFigure {
        name: "line.ply",
        cloud_mm: &line,
        skin_mm: &[],
        contour_mm: &[],
        outcome: Outcome::Failed {
            kind: err.kind(),
            message: &message,
        },
        truth: None,
    };
    figure::write_fit(&path, &fig).expect("write the figure");
    let img = Image::open(&path);
    for (panel, region) in PANELS {
        let red = img.find(region, is_cloud_red);
        assert!(red.len() > 200, "{panel}: {} red pixels", red.len());
        assert!(
            img.find(region, near(MODEL_BLUE, 12)).is_empty(),
            "{panel}: a model"
        );
        assert!(
            img.find(region, near(ARROW_GREEN, 12)).is_empty(),
            "{panel}: an arrow"
        );
        assert!(
            img.find(region, near(SKIN_CYAN, 12)).is_empty(),
            "{panel}: a skin ring"
        );
    }
    let title = img.find(HEADER, near(plotters::style::RGBColor(190, 0, 0), 20));
    assert!(
        title.len() > 50,
        "no failure-red title ({} px)",
        title.len()
    );

    // An input that could not be read: no points at all, still a figure.
    let path = dir.join("missing.png");
    let fig = FitFigure {
        name: "missing.ply",
        cloud_mm: &[],
        skin_mm: &[],
        contour_mm: &[],
        outcome: Outcome::Failed {
            kind: "input",
            message: "missing.ply: no such file or directory",
        },
        truth: None,
    };
    figure::write_fit(&path, &fig).expect("write the figure");
    let img = Image::open(&path);
    for (panel, region) in PANELS {
        assert!(img.find(region, is_cloud_red).is_empty(), "{panel}: red");
    }
}

#[test]
fn fit_figure_writes_one_named_png_per_input_into_a_directory() {
    let dir = scratch("cli");
    let scene_dir = dir.join("open_scene");
    synth::write_scene(&scene_dir, &scene(SynthState::Open)).expect("write the scene");
    let bad = dir.join("few.ply");
    std::fs::write(
        &bad,
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
         property float z\nend_header\n0 0 300\n1 0 300\n0 1 300\n",
    )
    .unwrap();
    let figs = dir.join("figs");
    let out = Command::new(env!("CARGO_BIN_EXE_mouthpose"))
        .arg("fit")
        .arg(&scene_dir)
        .arg(&bad)
        .arg("--figure")
        .arg(format!("{}/", figs.display()))
        .output()
        .expect("run mouthpose");
    let stderr = String::from_utf8_lossy(&out.stderr);
    // One input failed (too few points): exit status 3, and both figures are there.
    assert_eq!(out.status.code(), Some(3), "stderr: {stderr}");
    for name in ["open_scene.png", "few.png"] {
        let img = Image::open(&figs.join(name));
        assert!(
            !img.find(PANELS[1].1, is_cloud_red).is_empty(),
            "{name}: no cloud"
        );
    }
    let ok = Image::open(&figs.join("open_scene.png"));
    // The scene has a truth.json: the true normal is drawn too (dark grey).
    let grey = ok.find(PANELS[2].1, near(mouthpose::figure::fit::TRUTH_GREY, 8));
    assert!(grey.len() > 20, "no true-normal arrow ({} px)", grey.len());
}

#[test]
fn a_missing_or_broken_font_is_a_clear_error_not_a_panic() {
    let dir = scratch("font");
    let scene_dir = dir.join("s");
    synth::write_scene(&scene_dir, &scene(SynthState::HalfOpen)).expect("write the scene");
    let garbage = dir.join("garbage.ttf");
    std::fs::write(&garbage, b"not a font at all").unwrap();
    for (font, expected) in [
        (dir.join("no-such-font.ttf"), "cannot read"),
        (garbage, "not a TrueType or OpenType font"),
    ] {
        let png = dir.join("out.png");
        let out = Command::new(env!("CARGO_BIN_EXE_mouthpose"))
            .arg("fit")
            .arg(&scene_dir)
            .arg("--figure")
            .arg(&png)
            .env(figure::FONT_ENV, &font)
            .output()
            .expect("run mouthpose");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "stderr: {stderr}");
        assert!(
            stderr.contains(figure::FONT_ENV) && stderr.contains(expected),
            "{stderr}"
        );
        assert!(!stderr.contains("panicked"), "{stderr}");
        assert!(!png.exists(), "a figure was written without a font");
    }
}

/// Rows (y px) of the top-most and bottom-most pixel of colour `c` in the plot (left of the
/// legend column).
fn rows_of(img: &(u32, u32, Vec<[u8; 3]>), c: plotters::style::RGBColor) -> Option<(u32, u32)> {
    let (w, _, px) = img;
    let plot_w = w - mouthpose::figure::eval_plots::LEGEND_PX;
    let ys: Vec<u32> = px
        .iter()
        .enumerate()
        .filter(|(i, p)| (*i as u32 % w) < plot_w && near(c, 10)(**p))
        .map(|(i, _)| i as u32 / w)
        .collect();
    Some((*ys.iter().min()?, *ys.iter().max()?))
}

const TAB_BLUE: plotters::style::RGBColor = plotters::style::RGBColor(31, 119, 180);
const TAB_ORANGE: plotters::style::RGBColor = plotters::style::RGBColor(255, 127, 14);
const FAIL_BAND: plotters::style::RGBColor = mouthpose::figure::eval_plots::FAILED_BAND;

#[test]
fn eval_plots_draw_every_series_and_show_failures_honestly() {
    figure::check_font().expect("the figure font");
    let dir = scratch("eval");
    let complete: Vec<(f64, f64)> = (0..40)
        .map(|i| (f64::from(i), 1.0 + f64::from(i) / 10.0))
        .collect();
    // Half of its scenes failed.
    let half_failed: Vec<(f64, f64)> = (0..40)
        .map(|i| {
            let e = if i % 2 == 0 { f64::INFINITY } else { 2.0 };
            (f64::from(i), e)
        })
        .collect();
    let tilt = dir.join("tilt.png");
    figure::error_vs_tilt(
        &tilt,
        "angle error vs tilt",
        &[
            Series {
                label: "robust".into(),
                points: complete.clone(),
            },
            Series {
                label: "paper".into(),
                points: half_failed.clone(),
            },
        ],
    )
    .expect("error_vs_tilt");
    let img = decode(&tilt);
    assert_eq!((img.0, img.1), mouthpose::figure::eval_plots::SIZE_PX);
    assert!(rows_of(&img, TAB_BLUE).is_some(), "no first series");
    let (fail_top, _) = rows_of(&img, TAB_ORANGE).expect("no second series");
    let (band_top, band_bottom) = rows_of(&img, FAIL_BAND).expect("no failure band");
    assert!(
        band_bottom - band_top > 20,
        "failure band {band_top}..{band_bottom}"
    );
    // The failed scenes are crosses in the band at the top.
    assert!(
        fail_top <= band_bottom,
        "failures not in the band ({fail_top})"
    );

    // Without failures there is no band.
    let clean = dir.join("tilt-clean.png");
    figure::error_vs_tilt(
        &clean,
        "clean",
        &[Series {
            label: "robust".into(),
            points: complete.clone(),
        }],
    )
    .expect("error_vs_tilt");
    assert!(
        rows_of(&decode(&clean), FAIL_BAND).is_none(),
        "a failure band without failures"
    );

    let cdf = dir.join("cdf.png");
    figure::error_cdf(
        &cdf,
        "angle error CDF",
        &[
            ("robust".into(), complete.iter().map(|p| p.1).collect()),
            ("paper".into(), half_failed.iter().map(|p| p.1).collect()),
        ],
    )
    .expect("error_cdf");
    let img = decode(&cdf);
    assert_eq!((img.0, img.1), mouthpose::figure::eval_plots::SIZE_PX);
    let (top_complete, _) = rows_of(&img, TAB_BLUE).expect("no first CDF");
    let (top_failed, _) = rows_of(&img, TAB_ORANGE).expect("no second CDF");
    // The complete series reaches 1; the half-failed one stops at 0.5: about half the plot's
    // height (~540 px) lower.
    assert!(
        top_failed > top_complete + 200,
        "CDF tops at rows {top_complete} (complete) and {top_failed} (half failed)"
    );

    // Degenerate input: no series, empty series, only failures.
    figure::error_cdf(&dir.join("empty.png"), "empty", &[]).expect("no series");
    figure::error_cdf(
        &dir.join("fails.png"),
        "fails",
        &[("x".into(), vec![]), ("y".into(), vec![f64::INFINITY; 3])],
    )
    .expect("only failures");
    figure::error_vs_tilt(&dir.join("tilt-empty.png"), "empty", &[]).expect("no series");
}
