//! Options shared by `fit`, `eval` and (later) `stream`.

use std::path::PathBuf;

use mouthpose_kernel::pipeline::Config;
use mouthpose_kernel::voxel::Anchor;
use mouthpose_kernel::{Mode, MouthState, StatePolicy};

use crate::input::Prefer;

/// `--mode`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ModeArg {
    /// Lip/cavity separation, contour tracing, direct fits (default).
    Robust,
    /// The published algorithm as written.
    Paper,
}

/// `--state`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum StateArg {
    /// Classify from the geometry.
    Auto,
    /// Lips together.
    Closed,
    /// Partly open.
    HalfOpen,
    /// Wide open.
    Open,
}

/// `--anchor`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum AnchorArg {
    /// Grid at the camera origin, `floor(p / v)`.
    World,
    /// Open3D's grid, `floor((p - (min - v/2)) / v)`.
    Open3d,
}

/// How the kernel is configured.
#[derive(Debug, Clone, clap::Args)]
pub struct KernelArgs {
    /// Algorithm.
    #[arg(long, value_enum, default_value_t = ModeArg::Robust)]
    pub mode: ModeArg,
    /// Mouth state: classified from the geometry, or given (the segmenter's class).
    #[arg(long, value_enum, default_value_t = StateArg::Auto)]
    pub state: StateArg,
    /// Voxel edge in mm; 0 = no down-sampling (the paper used 1, 2 and 3).
    #[arg(
        long = "voxel",
        value_name = "MM",
        default_value_t = 1.0,
        allow_negative_numbers = true
    )]
    pub voxel_mm: f32,
    /// Voxel grid anchoring.
    #[arg(long, value_enum, default_value_t = AnchorArg::World)]
    pub anchor: AnchorArg,
    /// Voxel grid capacity in cells (default: room for every point; 4096 = the firmware's).
    #[arg(long, value_name = "CELLS")]
    pub capacity: Option<usize>,
    /// For scene directories holding both, read the depth frame or the cloud.
    #[arg(long, value_enum, default_value_t = Prefer::Depth)]
    pub prefer: Prefer,
}

impl KernelArgs {
    /// The kernel configuration (the Open3D bound is filled in per input).
    pub fn config(&self) -> Config {
        Config {
            voxel_mm: self.voxel_mm,
            anchor: match self.anchor {
                AnchorArg::World => Anchor::World,
                AnchorArg::Open3d => Anchor::Open3d {
                    min_bound_mm: [0.0; 3],
                },
            },
            mode: match self.mode {
                ModeArg::Robust => Mode::Robust,
                ModeArg::Paper => Mode::Paper,
            },
            state: match self.state {
                StateArg::Auto => StatePolicy::Auto,
                StateArg::Closed => StatePolicy::Given(MouthState::Closed),
                StateArg::HalfOpen => StatePolicy::Given(MouthState::HalfOpen),
                StateArg::Open => StatePolicy::Given(MouthState::Open),
            },
        }
    }
}

/// Inputs: positional files/directories, or one explicit depth frame.
#[derive(Debug, Clone, clap::Args)]
pub struct InputArgs {
    /// PLY clouds or scene directories (depth.png + mask.png + intrinsics.json, or cloud.ply).
    #[arg(value_name = "INPUT")]
    pub inputs: Vec<PathBuf>,
    /// A 16-bit depth PNG (with --mask and --intrinsics).
    #[arg(long, requires_all = ["mask", "intrinsics"])]
    pub depth: Option<PathBuf>,
    /// An 8-bit mask PNG, nonzero = mouth.
    #[arg(long, requires = "depth")]
    pub mask: Option<PathBuf>,
    /// RealSense-style intrinsics JSON (width height fx fy ppx ppy depth_scale).
    #[arg(long, requires = "depth")]
    pub intrinsics: Option<PathBuf>,
}
