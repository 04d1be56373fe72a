//! Structured inputs of the numeric targets (decoded by `arbitrary`) and what they turn into.
//!
//! Every input mixes raw bit patterns (NaN, infinities, subnormals, 1e38) with small steps from
//! the previous point, so that both the typed-error paths and the fits themselves are reached.
//! Field order is the byte order of a seed ([`crate::seed::SeedWriter`]); append only.

use arbitrary::Arbitrary;
use mouthpose_kernel::camera::Intrinsics;
use mouthpose_kernel::estimate::Mode;
use mouthpose_kernel::pipeline::Config;
use mouthpose_kernel::state::{MouthState, StatePolicy};
use mouthpose_kernel::voxel::Anchor;

use crate::scene::Mouth;

/// Where a cloud's step points start, mm (a face about 30 cm in front of the camera).
pub const CLOUD_START_MM: [f32; 3] = [0.0, 0.0, 300.0];
/// Unit of [`PointIn::Step`], mm.
pub const STEP_UNIT_MM: f32 = 0.01;

/// One point of a cloud.
#[derive(Arbitrary, Debug, Clone, Copy, PartialEq)]
pub enum PointIn {
    /// Any bit pattern, mm.
    Raw([f32; 3]),
    /// The previous finite point plus this many [`STEP_UNIT_MM`] per axis.
    Step([i16; 3]),
}

/// The points of `items`; a `Step` is taken from the last finite point (first from
/// [`CLOUD_START_MM`]).
pub fn cloud(items: &[PointIn]) -> Vec<[f32; 3]> {
    let mut at = CLOUD_START_MM;
    items
        .iter()
        .map(|item| {
            let p = match *item {
                PointIn::Raw(p) => p,
                PointIn::Step(d) => [0, 1, 2].map(|a| at[a] + f32::from(d[a]) * STEP_UNIT_MM),
            };
            if p.iter().all(|v| v.is_finite()) {
                at = p;
            }
            p
        })
        .collect()
}

/// A voxel edge.
#[derive(Arbitrary, Debug, Clone, Copy, PartialEq)]
pub enum VoxelSize {
    /// 0: no down-sampling.
    Off,
    /// The paper's sizes.
    Mm1,
    /// 2 mm.
    Mm2,
    /// 3 mm.
    Mm3,
    /// `0.05 + 0.01 k` mm (valid up to k = 4995, invalid beyond).
    Steps(u16),
    /// Any bit pattern (NaN, negative, 0.01, 1e9 ...).
    Bits(f32),
}

impl VoxelSize {
    /// The edge, mm.
    pub fn mm(self) -> f32 {
        match self {
            VoxelSize::Off => 0.0,
            VoxelSize::Mm1 => 1.0,
            VoxelSize::Mm2 => 2.0,
            VoxelSize::Mm3 => 3.0,
            VoxelSize::Steps(k) => 0.05 + 0.01 * f32::from(k),
            VoxelSize::Bits(v) => v,
        }
    }
}

/// A grid anchoring.
#[derive(Arbitrary, Debug, Clone, Copy, PartialEq)]
pub enum AnchorIn {
    /// `floor(p / v)`.
    World,
    /// Open3D's, at the cloud's own minimum bound (of its finite points; `World` if none).
    Open3dOfCloud,
    /// Open3D's at any bound (NaN included: a typed `AnchorBound` error).
    Open3d([f32; 3]),
}

impl AnchorIn {
    /// The kernel's anchor for `points`.
    pub fn anchor(self, points: &[[f32; 3]]) -> Anchor {
        match self {
            AnchorIn::World => Anchor::World,
            AnchorIn::Open3d(min_bound_mm) => Anchor::Open3d { min_bound_mm },
            AnchorIn::Open3dOfCloud => {
                let finite = points.iter().filter(|p| p.iter().all(|v| v.is_finite()));
                let mut min: Option<[f32; 3]> = None;
                for p in finite {
                    let m = min.get_or_insert(*p);
                    for a in 0..3 {
                        m[a] = m[a].min(p[a]);
                    }
                }
                min.map_or(Anchor::World, |min_bound_mm| Anchor::Open3d {
                    min_bound_mm,
                })
            }
        }
    }
}

/// `voxel_grid`: a grid configuration and a cloud.
#[derive(Arbitrary, Debug, Clone, PartialEq)]
pub struct VoxelInput {
    /// Voxel edge.
    pub voxel: VoxelSize,
    /// Anchoring.
    pub anchor: AnchorIn,
    /// Grid cells: `1 + capacity % 4096`.
    pub capacity: u16,
    /// The cloud.
    pub points: Vec<PointIn>,
}

impl VoxelInput {
    /// Grid cells.
    pub fn cells(&self) -> usize {
        1 + usize::from(self.capacity) % 4096
    }
}

/// `fit_plane`: a cloud.
#[derive(Arbitrary, Debug, Clone, PartialEq)]
pub struct PlaneInput {
    /// The cloud.
    pub points: Vec<PointIn>,
}

/// A point of a quadric-fit input.
#[derive(Arbitrary, Debug, Clone, Copy, PartialEq)]
pub enum SurfaceSample {
    /// On the generating surface at local (`u`, `v`) = 0.01 mm units, `noise` 0.01 mm off.
    On {
        /// Local u, 0.01 mm.
        u: i16,
        /// Local v, 0.01 mm.
        v: i16,
        /// Height noise, 0.01 mm.
        noise: i8,
    },
    /// Any other point.
    Point(PointIn),
}

/// `fit_quadric`: a frame, a generating quadric and samples.
#[derive(Arbitrary, Debug, Clone, PartialEq)]
pub struct QuadricInput {
    /// Frame origin: 0.1 mm units from (0, 0, 300) mm.
    pub origin: [i16; 3],
    /// Frame normal (any direction; zero is a skipped input).
    pub normal: [i8; 3],
    /// Hint for the frame's x axis.
    pub x_hint: [i8; 3],
    /// Generating coefficients: c0 in 0.01 mm, c1 c2 in 1e-3, c3 c4 c5 in 1e-4 / mm.
    pub coeffs: [i16; 6],
    /// The points.
    pub samples: Vec<SurfaceSample>,
}

/// Scale of [`QuadricInput::coeffs`].
pub const QUADRIC_COEFF_UNITS: [f32; 6] = [0.01, 1e-3, 1e-3, 1e-4, 1e-4, 1e-4];

/// A point of a circle- or ellipse-fit input.
#[derive(Arbitrary, Debug, Clone, Copy, PartialEq)]
pub enum ConicSample {
    /// On the generating conic at parameter `t` (`2π t / 65536` rad), `offset` 0.01 mm outwards.
    On {
        /// Parameter, 1/65536 turn.
        t: u16,
        /// Radial offset, 0.01 mm.
        offset: i8,
    },
    /// Any bit pattern, mm.
    Raw([f32; 2]),
    /// The previous finite point plus this many 0.01 mm.
    Step([i8; 2]),
}

/// The start of a geometric refinement.
#[derive(Arbitrary, Debug, Clone, Copy, PartialEq)]
pub enum InitialIn {
    /// The algebraic fit's result.
    FromFit,
    /// Any circle or ellipse (NaN, negative axes ...): centre, semi-axes, angle.
    Given([f32; 5]),
}

/// `fit_circle` and `fit_ellipse`: a generating conic, a refinement start and cap, samples.
#[derive(Arbitrary, Debug, Clone, PartialEq)]
pub struct ConicInput {
    /// Centre, 0.01 mm.
    pub centre: [i16; 2],
    /// Semi-axes, 0.001 mm (the circle uses the first).
    pub axes: [u16; 2],
    /// Major-axis angle, `π a / 32768` rad.
    pub angle: i16,
    /// Refinement iteration cap (0 = return the start).
    pub max_iter: u8,
    /// Refinement start.
    pub initial: InitialIn,
    /// The points.
    pub samples: Vec<ConicSample>,
}

impl ConicInput {
    /// The plane points: `circle` takes the first semi-axis for both.
    pub fn points(&self, circle: bool) -> Vec<[f32; 2]> {
        let c = self.centre.map(|v| f32::from(v) * 0.01);
        let a = f32::from(self.axes[0]) * 0.001;
        let b = if circle {
            a
        } else {
            f32::from(self.axes[1]) * 0.001
        };
        let phi = f32::from(self.angle) * core::f32::consts::PI / 32768.0;
        let (sp, cp) = phi.sin_cos();
        let mut at = c;
        self.samples
            .iter()
            .map(|s| {
                let p = match *s {
                    ConicSample::On { t, offset } => {
                        let t = f32::from(t) * core::f32::consts::TAU / 65536.0;
                        let (st, ct) = t.sin_cos();
                        let (u, v) = (a * ct, b * st);
                        let r = (u * u + v * v).sqrt();
                        let k = if r > 0.0 {
                            1.0 + f32::from(offset) * 0.01 / r
                        } else {
                            1.0
                        };
                        [c[0] + k * (cp * u - sp * v), c[1] + k * (sp * u + cp * v)]
                    }
                    ConicSample::Raw(p) => p,
                    ConicSample::Step(d) => [
                        at[0] + f32::from(d[0]) * 0.01,
                        at[1] + f32::from(d[1]) * 0.01,
                    ],
                };
                if p.iter().all(|v| v.is_finite()) {
                    at = p;
                }
                p
            })
            .collect()
    }
}

/// Camera intrinsics.
#[derive(Arbitrary, Debug, Clone, Copy, PartialEq)]
pub enum IntrinsicsIn {
    /// The D405 at 848 x 480.
    D405,
    /// A small image (`1 + width` x `1 + height` px) with D405-like optics.
    Small {
        /// Width - 1, px.
        width: u8,
        /// Height - 1, px.
        height: u8,
    },
    /// Any values (zero sizes, NaN focal lengths ...).
    Raw {
        /// Width, px.
        width: u16,
        /// Height, px.
        height: u16,
        /// fx, fy, ppx, ppy (px), depth unit (mm).
        values: [f32; 5],
    },
}

/// The D405's intrinsics at 848 x 480 (as the kernel's wire tests use).
pub const D405: Intrinsics = Intrinsics {
    width: 848,
    height: 480,
    fx_px: 426.5,
    fy_px: 426.5,
    ppx_px: 424.25,
    ppy_px: 240.5,
    depth_unit_mm: 0.1,
};

impl IntrinsicsIn {
    /// The intrinsics.
    pub fn intrinsics(self) -> Intrinsics {
        match self {
            IntrinsicsIn::D405 => D405,
            IntrinsicsIn::Small { width, height } => {
                let (w, h) = (u16::from(width) + 1, u16::from(height) + 1);
                Intrinsics {
                    width: w,
                    height: h,
                    ppx_px: f32::from(w) / 2.0,
                    ppy_px: f32::from(h) / 2.0,
                    ..D405
                }
            }
            IntrinsicsIn::Raw {
                width,
                height,
                values: [fx, fy, ppx, ppy, unit],
            } => Intrinsics {
                width,
                height,
                fx_px: fx,
                fy_px: fy,
                ppx_px: ppx,
                ppy_px: ppy,
                depth_unit_mm: unit,
            },
        }
    }
}

/// Estimation mode.
#[derive(Arbitrary, Debug, Clone, Copy, PartialEq)]
pub enum ModeIn {
    /// `Mode::Robust`.
    Robust,
    /// `Mode::Paper`.
    Paper,
}

/// State policy.
#[derive(Arbitrary, Debug, Clone, Copy, PartialEq)]
pub enum StateIn {
    /// Classified.
    Auto,
    /// Given closed.
    Closed,
    /// Given half-open.
    HalfOpen,
    /// Given open.
    Open,
}

impl StateIn {
    /// The kernel's policy.
    pub fn policy(self) -> StatePolicy {
        match self {
            StateIn::Auto => StatePolicy::Auto,
            StateIn::Closed => StatePolicy::Given(MouthState::Closed),
            StateIn::HalfOpen => StatePolicy::Given(MouthState::HalfOpen),
            StateIn::Open => StatePolicy::Given(MouthState::Open),
        }
    }
}

/// The parameters of a [`Mouth`] scene.
#[derive(Arbitrary, Debug, Clone, Copy, PartialEq)]
pub struct MouthIn {
    /// 0 closed, 1 half-open, 2 open (modulo 3).
    pub state: u8,
    /// Distance of the mouth centre: `200 + z / 256` mm.
    pub z: u16,
    /// Tilt about camera x and y, `t / 256` rad.
    pub tilt: [i8; 2],
    /// Half width of the lips: `15 + w / 16` mm.
    pub width: u8,
    /// Opening height (half-open, open): `4 + h / 8` mm.
    pub opening: u8,
    /// Noise seed.
    pub seed: u16,
}

impl MouthIn {
    /// The scene.
    pub fn mouth(&self) -> Mouth {
        Mouth {
            state: match self.state % 3 {
                0 => MouthState::Closed,
                1 => MouthState::HalfOpen,
                _ => MouthState::Open,
            },
            centre_mm: [0.0, 0.0, 200.0 + f32::from(self.z) / 256.0],
            tilt_rad: self.tilt.map(|t| f32::from(t) / 256.0),
            half_width_mm: 15.0 + f32::from(self.width) / 16.0,
            opening_mm: 4.0 + f32::from(self.opening) / 8.0,
            seed: u32::from(self.seed),
        }
    }
}

/// One thing fed to the estimator.
#[derive(Arbitrary, Debug, Clone, Copy, PartialEq)]
pub enum Item {
    /// `push_point`.
    Point(PointIn),
    /// `push_depth_run` of `len` pixels from (`u_start`, `row`), depth `depth + slope i` counts
    /// (saturating; 0 = no measurement).
    Run {
        /// Image row.
        row: u16,
        /// First column.
        u_start: u16,
        /// Pixels.
        len: u8,
        /// First depth, counts.
        depth: u16,
        /// Depth step per pixel, counts.
        slope: i8,
    },
    /// `push_depth_row` of a whole row, masked on `mask_start..mask_start + mask_len`, depth as
    /// for `Run` from the mask's start.
    Row {
        /// Image row.
        row: u16,
        /// First masked column.
        mask_start: u16,
        /// Masked pixels.
        mask_len: u16,
        /// First depth, counts.
        depth: u16,
        /// Depth step per pixel, counts.
        slope: i8,
    },
    /// `push_skin_run`: skin-ring pixels, as for `Run` (not counted as input).
    SkinRun {
        /// Image row.
        row: u16,
        /// First column.
        u_start: u16,
        /// Pixels.
        len: u8,
        /// First depth, counts.
        depth: u16,
        /// Depth step per pixel, counts.
        slope: i8,
    },
}

/// Depth counts `depth + slope i`, saturating at 0 and `u16::MAX`.
pub fn depth_ramp(depth: u16, slope: i8, len: usize) -> Vec<u16> {
    (0..len)
        .map(|i| (i64::from(depth) + i64::from(slope) * i as i64).clamp(0, 65535) as u16)
        .collect()
}

/// `pipeline`: a configuration, intrinsics, grid size, an optional mouth scene and items.
#[derive(Arbitrary, Debug, Clone, PartialEq)]
pub struct PipelineInput {
    /// Voxel edge.
    pub voxel: VoxelSize,
    /// Anchoring (of the scene's and points' cloud).
    pub anchor: AnchorIn,
    /// Algorithm.
    pub mode: ModeIn,
    /// State policy.
    pub state: StateIn,
    /// Intrinsics for the depth items.
    pub intrinsics: IntrinsicsIn,
    /// Grid cells: `64 + capacity % 8192`.
    pub capacity: u16,
    /// A mouth scene pushed first.
    pub scene: Option<MouthIn>,
    /// Then these.
    pub items: Vec<Item>,
}

impl PipelineInput {
    /// Grid cells.
    pub fn cells(&self) -> usize {
        64 + usize::from(self.capacity) % 8192
    }
    /// The estimator configuration (`anchor` resolved against `cloud`).
    pub fn config(&self, cloud: &[[f32; 3]]) -> Config {
        Config {
            voxel_mm: self.voxel.mm(),
            anchor: self.anchor.anchor(cloud),
            mode: match self.mode {
                ModeIn::Robust => Mode::Robust,
                ModeIn::Paper => Mode::Paper,
            },
            state: self.state.policy(),
        }
    }
}
