//! Synthetic D405-like mouth scenes with ground truth (`mouthpose synth`).
//!
//! Each scene is one RealSense D405 depth frame (848x480, 0.1 mm counts) of a person's lower face
//! at 200-350 mm, the "segmenter's" mouth mask, the deprojected masked cloud and the true mouth
//! posture (centre + outward normal). The scenes are meant to be hard in the ways real frames are
//! (see `/work/shared/METHOD.md`, "What a mouth looks like to a depth camera"): the cavity inside
//! an open mouth, the inner lip wall seen obliquely, a bowl-shaped inner contour, asymmetric lips,
//! depth noise growing with z², flying pixels, dropouts, poor masks and a spoon in front.
//!
//! # Pipeline
//! 1. [`face`]: a random face in the *mouth frame* (skin, nose, chin, lips, inner contour of one
//!    of several named shapes, inner lip wall, teeth, tongue, throat) as one height field, and
//!    [`spoon`]: an optional spoon (ellipsoidal bowl, food, handle) in front of the lower lip.
//! 2. [`render`]: a random head pose and camera; one ray per pixel intersects the height field
//!    (bounded sphere tracing + bisection), the spoon (analytic) and a background wall.
//! 3. [`segment`]: the mask (lips + opening, jittered outline, spoon bowl), then the optional
//!    poor-segmentation perturbation (erode, dilate or leak to the background).
//! 4. [`sensor`]: stereo occlusion shadows, flying pixels, z²-growing noise, dropouts (many in
//!    the dark throat), quantisation to 0.1 mm counts.
//! 5. [`truth`]: the ground-truth record written as `truth.json` (format in
//!    `docs/GROUND_TRUTH.md`).
//!
//! # Determinism
//! [`generate`] depends only on its [`SceneSpec`] and seed: all randomness comes from
//! [`rand_chacha::ChaCha8Rng`] seeded with the scene seed (stream 0 for the scene, 1 for the
//! mask, 2 for the sensor's scene-level draws, 1000 + k for the sensor's 16-row chunk k), and
//! the result does not depend on the number of threads. [`run`] derives every scene's seed
//! from the master seed, the scene's cell (state x perturbation) and its index in the cell
//! ([`scene_seed`]), so a scene does not change when other cells or counts are added, and the
//! scene seed recorded in `truth.json` regenerates that one scene.
//!
//! # Timing
//! In a release build one scene (default range 200-350 mm) takes about 30 ms of CPU time:
//! 10-40 ms of ray casting (more at 200 mm, where the face covers more pixels) and about 8 ms of
//! sensor simulation; [`generate`] spreads both over all cores, [`run`] generates whole scenes
//! in parallel instead. Writing the five files (mostly PNG compression) costs more than
//! generating them. A debug build is about 30 times slower.

pub mod face;
pub mod render;
pub mod segment;
pub mod sensor;
pub mod spoon;
pub mod truth;

#[cfg(test)]
mod tests;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use anyhow::{bail, Context};
use mouthpose_kernel::camera::Intrinsics;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::io::{self, DepthImage, MaskImage, PlyFormat};

pub use truth::{OpeningMm, SynthDetails, Truth, TruthIntrinsics, TRUTH_FORMAT};

/// Image width of the D405 depth stream used here, pixels.
pub const IMAGE_WIDTH_PX: u16 = 848;
/// Image height of the D405 depth stream used here, pixels.
pub const IMAGE_HEIGHT_PX: u16 = 480;
/// Nominal D405 focal length at 848x480, pixels (each scene draws fx, fy within +-1 %).
pub const NOMINAL_FOCAL_PX: f64 = 426.6;
/// Nominal D405 principal point x at 848x480, pixels (each scene draws +-3 px).
pub const NOMINAL_PPX_PX: f64 = 434.6;
/// Nominal D405 principal point y at 848x480, pixels (each scene draws +-3 px).
pub const NOMINAL_PPY_PX: f64 = 242.0;
/// D405 depth unit, millimetres per count.
pub const DEPTH_UNIT_MM: f64 = 0.1;

/// Mouth state, as the segmentation network classifies it.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, clap::ValueEnum, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum MouthState {
    /// Lips together: the inner contour is a (slightly curved) line.
    Closed,
    /// Ellipse-like opening, full width 30-50 mm, full height 6-16 mm.
    #[value(name = "half-open", alias = "half_open")]
    HalfOpen,
    /// Near-circular opening, larger axis 18-32 mm, aspect 0.8-1.0.
    Open,
}

impl MouthState {
    /// All states, in the order `closed, half_open, open`.
    pub const ALL: [MouthState; 3] = [MouthState::Closed, MouthState::HalfOpen, MouthState::Open];

    /// Snake-case name, as in `truth.json` and in scene directory names.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            MouthState::Closed => "closed",
            MouthState::HalfOpen => "half_open",
            MouthState::Open => "open",
        }
    }
}

impl From<MouthState> for mouthpose_kernel::MouthState {
    fn from(state: MouthState) -> Self {
        match state {
            MouthState::Closed => mouthpose_kernel::MouthState::Closed,
            MouthState::HalfOpen => mouthpose_kernel::MouthState::HalfOpen,
            MouthState::Open => mouthpose_kernel::MouthState::Open,
        }
    }
}

/// How a poor segmentation spoils the mask (perturbation `poor-seg`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PoorSeg {
    /// One of the three modes below, drawn per scene (uniformly).
    Any,
    /// Mask eroded by a disk of radius 2-5 px: thin lips lose most of their points.
    Erode,
    /// Mask dilated by a disk of radius 3-8 px: it takes in the skin around the lips.
    Dilate,
    /// A strip (with a blob at its end) runs from the mouth off the face onto the background
    /// 500-1000 mm behind, sized so that after 1 mm voxel down-sampling the background points
    /// number 0.8-2.5 times the lip voxels.
    Leak,
}

impl PoorSeg {
    /// Name used in `truth.json` (`"poor_seg:<name>"`); `None` for [`PoorSeg::Any`].
    #[must_use]
    pub fn name(self) -> Option<&'static str> {
        match self {
            PoorSeg::Any => None,
            PoorSeg::Erode => Some("erode"),
            PoorSeg::Dilate => Some("dilate"),
            PoorSeg::Leak => Some("leak"),
        }
    }
}

/// One perturbation cell of the command line (`--perturb`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, clap::ValueEnum)]
pub enum Perturb {
    /// Clean mask, no spoon.
    None,
    /// Poor segmentation: erode, dilate or leak, drawn per scene.
    #[value(name = "poor-seg", alias = "poor_seg")]
    PoorSeg,
    /// A spoon in front of the lower lip.
    Spoon,
    /// Shorthand for `none,poor-seg,spoon`.
    All,
}

impl Perturb {
    /// Snake-case name, as in scene directory names.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Perturb::None => "none",
            Perturb::PoorSeg => "poor_seg",
            Perturb::Spoon => "spoon",
            Perturb::All => "all",
        }
    }

    fn id(self) -> u64 {
        match self {
            Perturb::None => 0,
            Perturb::PoorSeg => 1,
            Perturb::Spoon => 2,
            Perturb::All => 3,
        }
    }
}

/// What to generate: the distribution one scene is drawn from.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneSpec {
    /// Mouth state.
    pub state: MouthState,
    /// Poor segmentation, if any.
    pub poor_seg: Option<PoorSeg>,
    /// Whether a spoon is held in front of the lower lip.
    pub spoon: bool,
    /// Largest head rotation, degrees: yaw, pitch and roll are each drawn within +-this, and
    /// the angle between the mouth normal and the camera's -z axis is kept within it too.
    /// 0-80.
    pub max_tilt_deg: f64,
    /// Depth (camera z) of the mouth centre, millimetres, drawn uniformly in `[min, max]`.
    /// Both within 80-1000 mm.
    pub range_mm: [f64; 2],
}

impl SceneSpec {
    /// A clean scene of `state` with the default tilt (35 degrees) and range (200-350 mm).
    #[must_use]
    pub fn new(state: MouthState) -> SceneSpec {
        SceneSpec {
            state,
            poor_seg: None,
            spoon: false,
            max_tilt_deg: 35.0,
            range_mm: [200.0, 350.0],
        }
    }

    /// The spec of one command-line cell.
    #[must_use]
    pub fn for_cell(
        state: MouthState,
        perturb: Perturb,
        max_tilt_deg: f64,
        range_mm: [f64; 2],
    ) -> SceneSpec {
        SceneSpec {
            state,
            poor_seg: (perturb == Perturb::PoorSeg).then_some(PoorSeg::Any),
            spoon: perturb == Perturb::Spoon,
            max_tilt_deg,
            range_mm,
        }
    }

    fn check(&self) -> anyhow::Result<()> {
        if !(0.0..=80.0).contains(&self.max_tilt_deg) {
            bail!("max tilt {} deg is outside 0-80 deg", self.max_tilt_deg);
        }
        let [lo, hi] = self.range_mm;
        if !(lo.is_finite() && hi.is_finite() && 80.0 <= lo && lo <= hi && hi <= 1000.0) {
            bail!("range {lo}..{hi} mm must satisfy 80 <= min <= max <= 1000");
        }
        Ok(())
    }
}

/// The first surface each pixel's ray meets (noise-free), for tests and diagnostics.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[repr(u8)]
pub enum Surface {
    /// Nothing (cannot happen in a full frame: the background wall is everywhere).
    #[default]
    Nothing = 0,
    /// Facial skin (cheeks, chin, nose, philtrum).
    Skin,
    /// Lip vermilion (upper or lower lip, outside the inner contour).
    Lip,
    /// The inner lip wall just inside the contour (1-3 mm behind the lip edge).
    InnerWall,
    /// Upper or lower incisors.
    Teeth,
    /// The tongue.
    Tongue,
    /// Palate, cheeks and throat: the dark cavity.
    Cavity,
    /// The spoon bowl.
    SpoonBowl,
    /// Food in the spoon bowl.
    Food,
    /// The spoon handle.
    SpoonHandle,
    /// The wall behind the person.
    Background,
}

impl Surface {
    /// True for the surfaces inside the mouth opening (wall, teeth, tongue, cavity).
    #[must_use]
    pub fn is_interior(self) -> bool {
        matches!(
            self,
            Surface::InnerWall | Surface::Teeth | Surface::Tongue | Surface::Cavity
        )
    }

    /// True for the spoon's surfaces (bowl, food, handle).
    #[must_use]
    pub fn is_spoon(self) -> bool {
        matches!(
            self,
            Surface::SpoonBowl | Surface::Food | Surface::SpoonHandle
        )
    }
}

/// One generated scene, in memory.
#[derive(Debug, Clone)]
pub struct Scene {
    /// The depth stream's intrinsics (drawn per scene around the D405's).
    pub intrinsics: Intrinsics,
    /// Depth counts (0.1 mm each, 0 = no data), `width x height`.
    pub depth: DepthImage,
    /// The segmenter's mask: 255 = mouth, 0 = not.
    pub mask: MaskImage,
    /// Deprojection of every masked pixel with nonzero depth (paper Eq. 1), camera frame, mm,
    /// in row-major pixel order: exactly what `depth` + `mask` + `intrinsics` give.
    pub cloud_mm: Vec<[f32; 3]>,
    /// The ground truth written as `truth.json`.
    pub truth: Truth,
    /// Per pixel (row-major), the first surface the pixel's ray meets, before sensor effects.
    pub surfaces: Vec<Surface>,
}

/// Mixes 64 bits (SplitMix64's finaliser).
fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of scene `index` of cell (`state`, `perturb`) in a run with master seed `master`:
/// `splitmix64(splitmix64(splitmix64(master) ^ cell) ^ index)` with
/// `cell = 16 * state_id + perturb_id` (closed 0, half-open 1, open 2; none 0, poor-seg 1,
/// spoon 2). Independent of the other cells and of `--count`.
#[must_use]
pub fn scene_seed(master: u64, state: MouthState, perturb: Perturb, index: u64) -> u64 {
    let state_id = match state {
        MouthState::Closed => 0,
        MouthState::HalfOpen => 1,
        MouthState::Open => 2,
    };
    let cell = 16 * state_id + perturb.id();
    splitmix64(splitmix64(splitmix64(master) ^ cell) ^ index)
}

/// A ChaCha8 generator for one part of a scene (stream 0: scene, 1: mask, 2: sensor).
pub(crate) fn scene_rng(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

/// Generates one scene of `spec` from `seed`: same inputs, same scene, bit for bit.
///
/// # Panics
/// If `spec` is out of range (tilt outside 0-80 degrees, range outside 80-1000 mm or
/// min > max); [`run`] checks its arguments first.
#[must_use]
pub fn generate(spec: &SceneSpec, seed: u64) -> Scene {
    generate_on(
        spec,
        seed,
        std::thread::available_parallelism().map_or(1, |n| n.get()),
    )
}

/// [`generate`], rendering on `threads` threads (the scene does not depend on the number).
fn generate_on(spec: &SceneSpec, seed: u64, threads: usize) -> Scene {
    if let Err(e) = spec.check() {
        panic!("invalid SceneSpec: {e:#}");
    }
    let mut rng = scene_rng(seed, 0);
    let camera = render::Camera::sample(&mut rng);
    let face = face::FaceModel::sample(spec.state, &mut rng);
    let pose = render::Pose::sample(&mut rng, &camera, spec.max_tilt_deg, spec.range_mm);
    let background = render::Background::sample(&mut rng, &pose);
    let spoon = spec.spoon.then(|| spoon::Spoon::place(&face, &mut rng));

    let frame = render::render(&camera, &pose, &face, spoon.as_ref(), &background, threads);

    let mut mask_rng = scene_rng(seed, 1);
    let mut mask = segment::nominal_mask(&camera, &pose, &face, &frame, &mut mask_rng);
    let poor = spec.poor_seg.map(|mode| {
        segment::apply_poor_seg(&mut mask, mode, &camera, &pose, &frame, &mut mask_rng)
    });

    let mut sensor_rng = scene_rng(seed, 2);
    let (counts, sensor_info) = sensor::simulate(&frame, &camera, &mut sensor_rng, seed, threads);

    let intrinsics = camera.intrinsics();
    let width = u32::from(intrinsics.width);
    let mut cloud_mm = Vec::new();
    for (row, (depth_row, mask_row)) in counts
        .chunks(width as usize)
        .zip(mask.chunks(width as usize))
        .enumerate()
    {
        mouthpose_kernel::camera::deproject_row(
            &intrinsics,
            row as u16,
            depth_row,
            mask_row,
            |p| cloud_mm.push(p),
        )
        .expect("rows have the image width");
    }

    let truth = truth::build(truth::TruthInputs {
        spec,
        seed,
        camera: &camera,
        pose: &pose,
        background: &background,
        face: &face,
        spoon: spoon.as_ref(),
        frame: &frame,
        mask: &mask,
        counts: &counts,
        poor: poor.as_ref(),
        sensor: &sensor_info,
    });

    Scene {
        intrinsics,
        depth: DepthImage {
            width,
            height: u32::from(intrinsics.height),
            data: counts,
        },
        mask: MaskImage {
            width,
            height: u32::from(intrinsics.height),
            data: mask,
        },
        cloud_mm,
        truth,
        surfaces: frame.surface,
    }
}

/// Writes `scene` into `dir` (created if missing): `depth.png` (16-bit counts),
/// `mask.png` (8-bit, 255 = mouth), `intrinsics.json` (RealSense-style, see
/// [`crate::io::write_intrinsics`]), `cloud.ply` (binary little-endian float32 x, y, z in mm)
/// and `truth.json` (see [`Truth`] and `docs/GROUND_TRUTH.md`).
///
/// # Errors
/// Directory creation, file creation or write failures, with the path in the message.
pub fn write_scene(dir: &Path, scene: &Scene) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("{}: cannot create directory", dir.display()))?;
    io::write_depth_png(&dir.join("depth.png"), &scene.depth)?;
    io::write_mask_png(&dir.join("mask.png"), &scene.mask)?;
    io::write_intrinsics(&dir.join("intrinsics.json"), &scene.intrinsics)?;
    io::write_ply(
        &dir.join("cloud.ply"),
        &scene.cloud_mm,
        PlyFormat::BinaryLittleEndian,
    )?;
    let path = dir.join("truth.json");
    let mut text = serde_json::to_string_pretty(&scene.truth).context("serialising truth")?;
    text.push('\n');
    std::fs::write(&path, text).with_context(|| format!("{}: cannot write", path.display()))?;
    Ok(())
}

/// A range of mouth-centre depths, millimetres, written `MIN..MAX` on the command line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangeMm {
    /// Nearest mouth-centre depth, mm.
    pub min_mm: f64,
    /// Farthest mouth-centre depth, mm.
    pub max_mm: f64,
}

impl std::str::FromStr for RangeMm {
    type Err = String;

    /// Parses `MIN..MAX` (or a single value `Z` for a fixed depth), millimetres.
    fn from_str(s: &str) -> Result<RangeMm, String> {
        let parse = |t: &str| {
            t.trim()
                .parse::<f64>()
                .map_err(|e| format!("'{t}' is not a number of millimetres: {e}"))
        };
        let (min_mm, max_mm) = match s.split_once("..") {
            Some((a, b)) => (parse(a)?, parse(b)?),
            None => {
                let z = parse(s)?;
                (z, z)
            }
        };
        if !(min_mm.is_finite()
            && max_mm.is_finite()
            && 80.0 <= min_mm
            && min_mm <= max_mm
            && max_mm <= 1000.0)
        {
            return Err(format!(
                "range {min_mm}..{max_mm} mm must satisfy 80 <= MIN <= MAX <= 1000"
            ));
        }
        Ok(RangeMm { min_mm, max_mm })
    }
}

/// Options of `mouthpose synth`.
#[derive(clap::Args, Debug, Clone)]
pub struct SynthArgs {
    /// Output directory; one sub-directory per scene (`<state>_<perturbation>_<index>`, e.g.
    /// `open_spoon_0003`) is written in it.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Scenes per (state x perturbation) cell.
    #[arg(long, value_name = "N", default_value_t = 4)]
    pub count: usize,
    /// Master seed; every scene's own seed is derived from it (and recorded in truth.json).
    #[arg(long, value_name = "S", default_value_t = 1)]
    pub seed: u64,
    /// Mouth states to generate, comma-separated.
    #[arg(
        long,
        value_name = "LIST",
        value_delimiter = ',',
        default_value = "closed,half-open,open"
    )]
    pub states: Vec<MouthState>,
    /// Perturbations, comma-separated (`all` = none,poor-seg,spoon).
    #[arg(
        long,
        value_name = "LIST",
        value_delimiter = ',',
        default_value = "none"
    )]
    pub perturb: Vec<Perturb>,
    /// Largest head yaw/pitch/roll and normal-to-camera angle, degrees.
    #[arg(long, value_name = "DEG", default_value_t = 35.0)]
    pub max_tilt_deg: f64,
    /// Depth of the mouth centre, millimetres: `MIN..MAX` (or one value).
    #[arg(long, value_name = "MIN..MAX", default_value = "200..350")]
    pub range_mm: RangeMm,
}

impl SynthArgs {
    /// The cells to generate, in order, with `all` expanded and duplicates removed.
    fn cells(&self) -> Vec<(MouthState, Perturb)> {
        let mut perturbs = Vec::new();
        for &p in &self.perturb {
            let expanded: &[Perturb] = if p == Perturb::All {
                &[Perturb::None, Perturb::PoorSeg, Perturb::Spoon]
            } else {
                &[p]
            };
            for &q in expanded {
                if !perturbs.contains(&q) {
                    perturbs.push(q);
                }
            }
        }
        let mut states = Vec::new();
        for &s in &self.states {
            if !states.contains(&s) {
                states.push(s);
            }
        }
        states
            .iter()
            .flat_map(|&s| perturbs.iter().map(move |&p| (s, p)))
            .collect()
    }
}

/// Runs `mouthpose synth`: generates `count` scenes for every (state x perturbation) cell,
/// writes each into its own directory under `--out`, prints a one-line summary and returns the
/// directories in cell order (states outer, perturbations inner, then index).
///
/// # Errors
/// Invalid arguments (tilt outside 0-80 degrees, empty state or perturbation list) and any
/// failure to create or write a file.
pub fn run(args: &SynthArgs) -> anyhow::Result<Vec<PathBuf>> {
    let cells = args.cells();
    if cells.is_empty() {
        bail!("nothing to generate: --states and --perturb must each name at least one value");
    }
    let range_mm = [args.range_mm.min_mm, args.range_mm.max_mm];
    let jobs: Vec<(SceneSpec, u64, PathBuf)> = cells
        .iter()
        .flat_map(|&(state, perturb)| {
            let spec = SceneSpec::for_cell(state, perturb, args.max_tilt_deg, range_mm);
            (0..args.count).map(move |i| {
                let name = format!("{}_{}_{i:04}", state.name(), perturb.name());
                (
                    spec.clone(),
                    scene_seed(args.seed, state, perturb, i as u64),
                    args.out.join(name),
                )
            })
        })
        .collect();
    if let Some((spec, _, _)) = jobs.first() {
        spec.check()?;
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("{}: cannot create directory", args.out.display()))?;

    let started = Instant::now();
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<anyhow::Result<()>>>> =
        Mutex::new((0..jobs.len()).map(|_| None).collect());
    let generate_ns = std::sync::atomic::AtomicU64::new(0);
    let workers = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(jobs.len().max(1));
    std::thread::scope(|scope| {
        for _ in 0..workers {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some((spec, seed, dir)) = jobs.get(i) else {
                    break;
                };
                let t0 = Instant::now();
                let scene = generate_on(spec, *seed, 1);
                generate_ns.fetch_add(t0.elapsed().as_nanos() as u64, Ordering::Relaxed);
                let result = write_scene(dir, &scene);
                results
                    .lock()
                    .expect("no worker panics while holding the lock")[i] = Some(result);
            });
        }
    });
    for (slot, (_, _, dir)) in results
        .into_inner()
        .expect("workers finished")
        .into_iter()
        .zip(&jobs)
    {
        slot.unwrap_or_else(|| Err(anyhow::anyhow!("scene was not generated")))
            .with_context(|| format!("writing scene {}", dir.display()))?;
    }
    let n = jobs.len();
    let per_scene_ms = generate_ns.load(Ordering::Relaxed) as f64 / 1e6 / n.max(1) as f64;
    println!(
        "synth: wrote {n} scenes ({} cells x {}) to {} with seed {} in {:.2} s ({per_scene_ms:.1} ms/scene to generate, {workers} threads)",
        cells.len(),
        args.count,
        args.out.display(),
        args.seed,
        started.elapsed().as_secs_f64(),
    );
    Ok(jobs.into_iter().map(|(_, _, dir)| dir).collect())
}
