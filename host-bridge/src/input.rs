//! What the commands read: a point cloud (PLY) or a depth frame (depth PNG + mask PNG +
//! intrinsics JSON), given as files or as a scene directory as `mouthpose synth` writes it.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use mouthpose_kernel::camera::Intrinsics;

use crate::io::{self, DepthImage, MaskImage};

/// Where one input comes from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum InputSpec {
    /// A `.ply` point cloud (mm, camera frame).
    Cloud(PathBuf),
    /// A depth frame.
    Depth {
        /// 16-bit depth PNG.
        depth: PathBuf,
        /// 8-bit mask PNG (nonzero = mouth).
        mask: PathBuf,
        /// RealSense-style intrinsics JSON.
        intrinsics: PathBuf,
    },
}

/// File names inside a scene directory.
pub const SCENE_DEPTH: &str = "depth.png";
/// Mask file name inside a scene directory.
pub const SCENE_MASK: &str = "mask.png";
/// Intrinsics file name inside a scene directory.
pub const SCENE_INTRINSICS: &str = "intrinsics.json";
/// Cloud file name inside a scene directory.
pub const SCENE_CLOUD: &str = "cloud.ply";
/// Ground-truth file name inside a scene directory.
pub const SCENE_TRUTH: &str = "truth.json";

/// Which representation of a scene directory to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Prefer {
    /// The depth frame if the directory has one, else the cloud.
    #[default]
    Depth,
    /// The cloud if the directory has one, else the depth frame.
    Cloud,
}

impl InputSpec {
    /// Resolves a command-line INPUT: a `.ply` file, or a scene directory.
    pub fn resolve(path: &Path, prefer: Prefer) -> anyhow::Result<InputSpec> {
        if path.is_dir() {
            let depth = path.join(SCENE_DEPTH);
            let has_depth = depth.is_file()
                && path.join(SCENE_MASK).is_file()
                && path.join(SCENE_INTRINSICS).is_file();
            let cloud = path.join(SCENE_CLOUD);
            let as_depth = || InputSpec::Depth {
                depth: depth.clone(),
                mask: path.join(SCENE_MASK),
                intrinsics: path.join(SCENE_INTRINSICS),
            };
            return match (has_depth, cloud.is_file(), prefer) {
                (true, false, _) | (true, true, Prefer::Depth) => Ok(as_depth()),
                (_, true, _) => Ok(InputSpec::Cloud(cloud)),
                (false, false, _) => bail!(
                    "{}: directory holds neither {SCENE_CLOUD} nor {SCENE_DEPTH} + {SCENE_MASK} + {SCENE_INTRINSICS}",
                    path.display()
                ),
            };
        }
        if !path.exists() {
            bail!("{}: no such file or directory", path.display());
        }
        match path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
            Some("ply") => Ok(InputSpec::Cloud(path.to_path_buf())),
            Some("png") => bail!(
                "{}: a depth PNG needs --depth D.png --mask M.png --intrinsics I.json (or a scene directory)",
                path.display()
            ),
            _ => bail!("{}: unknown input kind (expected a .ply file or a scene directory)", path.display()),
        }
    }

    /// The name printed as `input` in reports.
    pub fn name(&self) -> String {
        match self {
            InputSpec::Cloud(p) => p.display().to_string(),
            InputSpec::Depth { depth, .. } => match depth.parent() {
                Some(dir)
                    if depth.file_name().is_some_and(|f| f == SCENE_DEPTH)
                        && !dir.as_os_str().is_empty() =>
                {
                    dir.display().to_string()
                }
                _ => depth.display().to_string(),
            },
        }
    }

    /// The scene directory, if the input is one (for its `truth.json`).
    pub fn scene_dir(&self) -> Option<&Path> {
        let p = match self {
            InputSpec::Cloud(p) => p,
            InputSpec::Depth { depth, .. } => depth,
        };
        p.parent().filter(|d| d.join(SCENE_TRUTH).is_file())
    }

    /// Reads the files.
    pub fn load(&self) -> anyhow::Result<Input> {
        let loaded: anyhow::Result<Input> = (|| {
            Ok(match self {
                InputSpec::Cloud(p) => Input::Cloud(io::read_ply(p)?),
                InputSpec::Depth {
                    depth,
                    mask,
                    intrinsics,
                } => {
                    let (d, m) = io::read_depth_frame(depth, mask)?;
                    let k = io::read_intrinsics(intrinsics)?;
                    if d.width != u32::from(k.width) || d.height != u32::from(k.height) {
                        bail!(
                            "{}: intrinsics are for {}x{} px but {} is {}x{} px",
                            intrinsics.display(),
                            k.width,
                            k.height,
                            depth.display(),
                            d.width,
                            d.height
                        );
                    }
                    Input::Depth {
                        depth: d,
                        mask: m,
                        intrinsics: k,
                    }
                }
            })
        })();
        loaded.with_context(|| format!("reading {}", self.name()))
    }
}

/// One loaded input.
#[derive(Debug, Clone)]
pub enum Input {
    /// Points, mm, camera frame.
    Cloud(Vec<[f32; 3]>),
    /// A depth frame.
    Depth {
        /// Depth counts.
        depth: DepthImage,
        /// Mouth mask.
        mask: MaskImage,
        /// Camera intrinsics.
        intrinsics: Intrinsics,
    },
}

impl Input {
    /// Upper bound on the points this input can produce (cloud points or masked pixels).
    pub fn max_points(&self) -> usize {
        match self {
            Input::Cloud(p) => p.len(),
            Input::Depth { mask, .. } => mask.data.iter().filter(|m| **m != 0).count(),
        }
    }
}
