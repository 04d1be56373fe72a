//! Options shared by `fit`, `eval` and `stream`.
//!
//! Kernel options are checked while the arguments are parsed ([`parse_voxel_mm`],
//! [`parse_capacity`]), so a value that cannot work stops every command before it reads an
//! input, with clap's usage error (exit status 2) naming the option, the value and the range.

use std::path::PathBuf;

use mouthpose_kernel::pipeline::Config;

use crate::skin_ring::{RingSpec, DEFAULT_RING};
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
    /// Voxel edge in mm; 0 = no down-sampling (the paper used 1, 2 and 3); else 0.05-50.
    #[arg(
        long = "voxel",
        value_name = "MM",
        default_value_t = 1.0,
        allow_negative_numbers = true,
        value_parser = parse_voxel_mm
    )]
    pub voxel_mm: f32,
    /// Voxel grid anchoring.
    #[arg(long, value_enum, default_value_t = AnchorArg::World)]
    pub anchor: AnchorArg,
    /// Voxel grid capacity in cells, 1 to 16777216 (default: room for every point; 4096 = the
    /// firmware's). 20 bytes per cell.
    #[arg(long, value_name = "CELLS", value_parser = parse_capacity)]
    pub capacity: Option<usize>,
    /// For scene directories holding both, read the depth frame or the cloud.
    #[arg(long, value_enum, default_value_t = Prefer::Depth)]
    pub prefer: Prefer,
    /// Depth frames: leave out the skin ring around the mouth mask (2.5-10 mm outside it),
    /// which the robust mode checks the lips' facing against; the lips alone, as the paper.
    #[arg(long)]
    pub no_skin: bool,
}

impl KernelArgs {
    /// The skin ring to feed with depth frames ([`crate::skin_ring`]), unless `--no-skin`.
    pub fn skin(&self) -> Option<RingSpec> {
        (!self.no_skin).then_some(DEFAULT_RING)
    }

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

/// Largest `--capacity`, cells: 16,777,216 cells = 320 MiB of grid (a D405 frame has at most
/// 921,600 pixels). Larger values are refused rather than left to fail the allocation.
pub const MAX_CAPACITY_CELLS: usize = 1 << 24;

/// `--voxel MM`: a number that [`mouthpose_kernel::voxel::validate_voxel_mm`] accepts: 0 (no
/// down-sampling) or 0.05..=50 mm.
///
/// # Errors
/// A sentence for clap's message: not a number, or outside the range (negative, NaN, infinite,
/// too small or too large).
pub fn parse_voxel_mm(text: &str) -> Result<f32, String> {
    let v: f32 = text
        .trim()
        .parse()
        .map_err(|_| format!("'{text}' is not a number of millimetres"))?;
    mouthpose_kernel::voxel::validate_voxel_mm(v).map_err(|e| e.to_string())?;
    Ok(v)
}

/// `--capacity CELLS`: a whole number of voxel cells, 1..=[`MAX_CAPACITY_CELLS`].
///
/// # Errors
/// A sentence for clap's message.
pub fn parse_capacity(text: &str) -> Result<usize, String> {
    let range = || format!("the grid capacity must be 1..={MAX_CAPACITY_CELLS} cells");
    let n: u64 = text
        .trim()
        .parse()
        .map_err(|_| format!("'{text}' is not a whole number of cells; {}", range()))?;
    usize::try_from(n)
        .ok()
        .filter(|n| (1..=MAX_CAPACITY_CELLS).contains(n))
        .ok_or_else(range)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn voxel_sizes_zero_and_in_range_parse_others_are_refused() {
        assert_eq!(parse_voxel_mm("0"), Ok(0.0));
        assert_eq!(parse_voxel_mm("1.5"), Ok(1.5));
        assert_eq!(parse_voxel_mm("0.05"), Ok(0.05));
        assert_eq!(parse_voxel_mm("50"), Ok(50.0));
        for bad in [
            "-1", "-0.5", "NaN", "nan", "inf", "-inf", "1e9", "0.01", "50.1",
        ] {
            let e = parse_voxel_mm(bad).unwrap_err();
            assert!(e.contains("0 (off) or within 0.05..=50 mm"), "{bad}: {e}");
        }
        assert!(parse_voxel_mm("one")
            .unwrap_err()
            .contains("'one' is not a number"));
    }

    #[test]
    fn capacities_from_1_to_the_maximum_parse_others_are_refused() {
        assert_eq!(parse_capacity("1"), Ok(1));
        assert_eq!(parse_capacity("4096"), Ok(4096));
        assert_eq!(
            parse_capacity(&MAX_CAPACITY_CELLS.to_string()),
            Ok(MAX_CAPACITY_CELLS)
        );
        for bad in [
            "0",
            "16777217",
            "99999999999999",
            "99999999999999999999999",
            "-1",
            "1.5",
            "x",
        ] {
            let e = parse_capacity(bad).unwrap_err();
            assert!(e.contains("must be 1..=16777216 cells"), "{bad}: {e}");
        }
    }
}
