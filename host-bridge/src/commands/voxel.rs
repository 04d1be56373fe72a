//! `mouthpose voxel`: the down-sampling step alone, a drop-in for Open3D's `voxel_down_sample`.

use std::path::PathBuf;

use anyhow::{bail, Context};
use mouthpose_kernel::voxel::{Anchor, VoxelGrid};

use super::options::AnchorArg;
use crate::input::{InputSpec, Prefer};
use crate::io::{self, PlyFormat};
use crate::run;

/// `mouthpose voxel` arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct VoxelArgs {
    /// A PLY cloud or a scene directory.
    pub input: PathBuf,
    /// Voxel edge, mm (> 0).
    #[arg(long = "voxel", value_name = "MM", allow_negative_numbers = true)]
    pub voxel_mm: f32,
    /// Grid anchoring; `open3d` reproduces Open3D's voxel set and centroids.
    #[arg(long, value_enum, default_value_t = AnchorArg::Open3d)]
    pub anchor: AnchorArg,
    /// Output PLY.
    #[arg(long)]
    pub out: PathBuf,
    /// Write ASCII instead of binary little-endian.
    #[arg(long)]
    pub ascii: bool,
}

/// Runs `voxel`; returns the number of voxels written.
pub fn run(args: &VoxelArgs) -> anyhow::Result<usize> {
    if args.voxel_mm.is_nan() || args.voxel_mm <= 0.0 {
        bail!(
            "--voxel {}: the voxel edge must be > 0 mm for down-sampling",
            args.voxel_mm
        );
    }
    let spec = InputSpec::resolve(&args.input, Prefer::Cloud)?;
    let input = spec.load()?;
    // A depth frame is deprojected through the kernel with down-sampling off.
    let points = run::points_of(&input, &mouthpose_kernel::Config::default());
    let anchor = match args.anchor {
        AnchorArg::World => Anchor::World,
        AnchorArg::Open3d => Anchor::Open3d {
            min_bound_mm: run::min_bound(&points),
        },
    };
    let mut grid = VoxelGrid::from_storage(vec![
        mouthpose_kernel::voxel::Voxel::EMPTY;
        (2 * points.len()).max(16)
    ]);
    grid.reset(args.voxel_mm, anchor)
        .map_err(|e| anyhow::anyhow!("--voxel {}: {e}", args.voxel_mm))?;
    for p in &points {
        grid.push(*p);
    }
    grid.check_capacity()?;
    let stats = grid.stats();
    let centroids: Vec<[f32; 3]> = {
        grid.finalize();
        grid.points().collect()
    };
    let format = if args.ascii {
        PlyFormat::Ascii
    } else {
        PlyFormat::BinaryLittleEndian
    };
    io::write_ply(&args.out, &centroids, format)
        .with_context(|| format!("writing {}", args.out.display()))?;
    eprintln!(
        "{}: {} points -> {} voxels of {} mm ({} non-finite, {} out of range, {} beyond a voxel's 65,535) -> {}",
        spec.name(),
        stats.pushed,
        centroids.len(),
        args.voxel_mm,
        stats.non_finite,
        stats.out_of_range,
        stats.saturated,
        args.out.display()
    );
    Ok(centroids.len())
}
