//! What the commands read: a point cloud (PLY) or a depth frame (depth PNG + mask PNG +
//! intrinsics JSON), given as files or as a scene directory as `mouthpose synth` writes it.

use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail};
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

    /// Reads the files and checks that they can hold a mouth at all (see [`check_points`]).
    ///
    /// Every error message starts with the path of the file concerned (and names the other
    /// file where two disagree), so it needs no further context.
    pub fn load(&self) -> anyhow::Result<Input> {
        Ok(match self {
            InputSpec::Cloud(p) => {
                let points = io::read_ply(p)?;
                check_points(points.iter().copied(), PointSource::Cloud)
                    .map_err(|problem| anyhow!("{}: {problem}", p.display()))?;
                Input::Cloud(points)
            }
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
                check_depth_frame(&d, &m, &k, (depth, mask, intrinsics))?;
                Input::Depth {
                    depth: d,
                    mask: m,
                    intrinsics: k,
                }
            }
        })
    }
}

/// Farthest a point may lie from the camera, mm (10 m; the D405 measures 7-50 cm). An input
/// whose every point lies farther is refused: a wrong unit or depth scale, not a mouth.
pub const MAX_RANGE_MM: f32 = 10_000.0;
/// Nearest a point may lie to the camera, mm. An input whose every point lies nearer is
/// refused: a cloud in metres (a mouth at 0.3 "mm"), or a depth scale far too small.
pub const MIN_RANGE_MM: f32 = 10.0;

/// What the points of [`check_points`] came from, for the hint in its messages.
#[derive(Debug, Clone, Copy)]
pub enum PointSource {
    /// A PLY cloud (mm, camera frame).
    Cloud,
    /// A depth frame, deprojected with its intrinsics.
    Depth,
}

/// Checks that camera-frame points (mm) can hold a mouth at all: some points, some finite,
/// not all behind the camera (`z <= 0`), not all nearer than [`MIN_RANGE_MM`] or farther than
/// [`MAX_RANGE_MM`]. Such inputs would only fail later, in the kernel, with a bare
/// `too few points` (or give a posture of garbage): this says what is wrong instead.
///
/// # Errors
/// The problem, as a sentence without the file name.
pub fn check_points(
    points: impl Iterator<Item = [f32; 3]>,
    source: PointSource,
) -> Result<(), String> {
    let (mut total, mut finite, mut behind, mut near, mut far) = (0u64, 0u64, 0u64, 0u64, 0u64);
    for p in points {
        total += 1;
        if !p.iter().all(|v| v.is_finite()) {
            continue;
        }
        finite += 1;
        let range = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        behind += u64::from(p[2] <= 0.0);
        near += u64::from(range < MIN_RANGE_MM);
        far += u64::from(range > MAX_RANGE_MM);
    }
    let (hint, near_hint) = match source {
        PointSource::Cloud => (
            "is the cloud in millimetres, in the camera frame?",
            "is the cloud in metres? mouthpose reads millimetres",
        ),
        PointSource::Depth => (
            "check depth_scale and the focal lengths in the intrinsics",
            "check depth_scale in the intrinsics (metres per depth count)",
        ),
    };
    if total == 0 {
        return Err("holds no points (element vertex 0)".to_owned());
    }
    if finite == 0 {
        return Err(format!(
            "all {total} points have NaN or infinite coordinates"
        ));
    }
    if behind == finite {
        return Err(format!(
            "all {finite} finite points lie at z <= 0 mm, behind the camera (camera frame: x \
             right, y down, z forward); {hint}"
        ));
    }
    if near == finite {
        return Err(format!(
            "all {finite} finite points lie within {MIN_RANGE_MM} mm of the camera; {near_hint}"
        ));
    }
    if far == finite {
        return Err(format!(
            "all {finite} finite points lie farther than {} m from the camera; {hint}",
            MAX_RANGE_MM / 1000.0
        ));
    }
    Ok(())
}

/// Checks a depth frame before it goes to the kernel: some mouth pixels in the mask, some
/// depth measured under them, and deprojected points passing [`check_points`].
fn check_depth_frame(
    depth: &DepthImage,
    mask: &MaskImage,
    k: &Intrinsics,
    (depth_path, mask_path, intrinsics_path): (&Path, &Path, &Path),
) -> anyhow::Result<()> {
    let w = depth.width as usize;
    let pixels = || {
        depth
            .data
            .iter()
            .zip(&mask.data)
            .enumerate()
            .filter(|(_, (_, m))| **m != 0)
            .map(move |(i, (d, _))| (i % w.max(1), i / w.max(1), *d))
    };
    let masked = pixels().count();
    if masked == 0 {
        bail!(
            "{}: the mask marks no pixel as mouth (every pixel is 0)",
            mask_path.display()
        );
    }
    let measured = pixels().filter(|(_, _, d)| *d != 0).count();
    if measured == 0 {
        bail!(
            "{}: none of the {masked} mouth pixels of {} has a depth measurement (all 0)",
            depth_path.display(),
            mask_path.display()
        );
    }
    let points = pixels()
        .filter(|(_, _, d)| *d != 0)
        .map(|(u, v, d)| k.deproject(u as f32, v as f32, f32::from(d) * k.depth_unit_mm));
    check_points(points, PointSource::Depth).map_err(|problem| {
        anyhow!(
            "{}: the {measured} measured mouth pixels, deprojected with {}: {}",
            depth_path.display(),
            intrinsics_path.display(),
            problem.replacen("finite points", "points", 1)
        )
    })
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

#[cfg(test)]
mod tests {
    use super::*;

    fn check(points: &[[f32; 3]]) -> Result<(), String> {
        check_points(points.iter().copied(), PointSource::Cloud)
    }

    #[test]
    fn clouds_that_cannot_hold_a_mouth_are_named() {
        assert!(check(&[]).unwrap_err().contains("holds no points"));
        let nan = [[f32::NAN, 0.0, 300.0], [0.0, f32::INFINITY, 1.0]];
        assert!(check(&nan)
            .unwrap_err()
            .contains("all 2 points have NaN or infinite"));
        let behind = [[0.0, 0.0, -300.0], [1.0, 0.0, 0.0]];
        assert!(check(&behind).unwrap_err().contains("behind the camera"));
        let metres = [[0.01, 0.02, 0.3], [0.0, 0.0, 0.31]];
        assert!(check(&metres).unwrap_err().contains("metres?"));
        let far = [[0.0, 0.0, 20_000.0], [f32::NAN; 3]];
        assert!(check(&far).unwrap_err().contains("farther than 10 m"));
        let e = check_points(far.iter().copied(), PointSource::Depth).unwrap_err();
        assert!(e.contains("depth_scale"), "{e}");
    }

    #[test]
    fn one_plausible_point_is_enough_to_pass() {
        // The kernel judges the rest: NaN points are counted, far ones fall out of the grid.
        let mixed = [
            [f32::NAN; 3],
            [0.0, 0.0, -5.0],
            [0.0, 0.0, 1.0e6],
            [10.0, -4.0, 250.0],
        ];
        assert_eq!(check(&mixed), Ok(()));
    }
}
