//! The streaming pipeline every entry point uses: points or masked depth rows go straight into
//! the voxel grid; [`Estimator::finish`] fits the model chosen by the state and returns the
//! [`Estimate`] or a typed [`Error`].
//!
//! ```
//! use mouthpose_kernel::pipeline::{Config, Estimator};
//! use mouthpose_kernel::voxel::Voxel;
//!
//! let mut est = Estimator::from_storage([Voxel::EMPTY; 512]);
//! est.begin(&Config::default()).unwrap();
//! est.push_point([0.0, 0.0, 300.0]);
//! // Far too few points for any model: a typed error, not a panic.
//! assert!(est.finish().is_err());
//! ```

use crate::camera::{self, Intrinsics};
use crate::error::{ConfigError, Error};
use crate::estimate::{Estimate, Mode, PointCounts, Quality, QualityFlags};
use crate::pose::angle_between_rad;
use crate::skin::{self, SkinRing};
use crate::skin_curve::CurveMoments;
use crate::state::StatePolicy;
use crate::voxel::{Anchor, Voxel, VoxelGrid};
use crate::{paper, robust};

/// What to do with a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Config {
    /// Voxel edge, mm; 0 = no down-sampling (the paper used 1, 2 and 3).
    pub voxel_mm: f32,
    /// Voxel grid anchoring.
    pub anchor: Anchor,
    /// Algorithm.
    pub mode: Mode,
    /// Given or classified state.
    pub state: StatePolicy,
}

impl Default for Config {
    /// 1 mm world-anchored voxels, robust mode, automatic state.
    fn default() -> Self {
        Config {
            voxel_mm: 1.0,
            anchor: Anchor::World,
            mode: Mode::Robust,
            state: StatePolicy::Auto,
        }
    }
}

/// The streaming estimator over voxel storage `S` (`[Voxel; N]` on a device: `N * 20` bytes),
/// plus the skin ring's plane moments ([`crate::skin`], 480 bytes more) and its moments of
/// degree 6 ([`crate::skin_curve`], 364 bytes more).
#[derive(Debug, Clone)]
pub struct Estimator<S> {
    grid: VoxelGrid<S>,
    skin: SkinRing,
    curve: CurveMoments,
    config: Config,
    input: u32,
}

impl<S: AsRef<[Voxel]> + AsMut<[Voxel]>> Estimator<S> {
    /// Wraps caller-provided voxel storage. Call [`Estimator::begin`] before each frame.
    pub fn from_storage(storage: S) -> Self {
        Estimator {
            grid: VoxelGrid::from_storage(storage),
            skin: SkinRing::new(),
            curve: CurveMoments::new(),
            config: Config::default(),
            input: 0,
        }
    }

    /// Starts a frame with `config`; everything from the previous frame is discarded.
    pub fn begin(&mut self, config: &Config) -> Result<(), Error> {
        self.grid
            .reset(config.voxel_mm, config.anchor)
            .map_err(Error::InvalidConfig)?;
        self.skin.reset();
        self.curve = CurveMoments::new();
        self.config = *config;
        self.input = 0;
        Ok(())
    }

    /// The configuration of the current frame.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// The voxel grid (for the `voxel` command and for inspection).
    pub fn grid(&self) -> &VoxelGrid<S> {
        &self.grid
    }

    /// Adds one camera-frame point, mm. Non-finite points are counted, not stored.
    pub fn push_point(&mut self, p_mm: [f32; 3]) {
        self.input = self.input.saturating_add(1);
        self.grid.push(p_mm);
    }

    /// Adds one image row of depth counts and mask bytes (nonzero = mouth). Masked pixels with
    /// zero depth are counted as input but not valid.
    pub fn push_depth_row(
        &mut self,
        intrinsics: &Intrinsics,
        row: u16,
        depth: &[u16],
        mask: &[u8],
    ) -> Result<(), Error> {
        intrinsics.validate().map_err(Error::InvalidConfig)?;
        let grid = &mut self.grid;
        // Masked pixels are the input; the grid counts those with a measurement itself.
        let (masked, _) = camera::deproject_row(intrinsics, row, depth, mask, |p| grid.push(p))
            .map_err(Error::InvalidConfig)?;
        self.input = self.input.saturating_add(masked);
        Ok(())
    }

    /// Adds a run of masked pixels `u_start..u_start + depth.len()` on `row`.
    pub fn push_depth_run(
        &mut self,
        intrinsics: &Intrinsics,
        row: u16,
        u_start: u16,
        depth: &[u16],
    ) -> Result<(), Error> {
        intrinsics.validate().map_err(Error::InvalidConfig)?;
        let grid = &mut self.grid;
        camera::deproject_run(intrinsics, row, u_start, depth, |p| grid.push(p))
            .map_err(Error::InvalidConfig)?;
        let n = depth.len() as u32;
        self.input = self.input.saturating_add(n);
        Ok(())
    }

    /// The skin ring of the current frame.
    pub fn skin(&self) -> &SkinRing {
        &self.skin
    }

    /// Places the skin ring's bins around the mouth points' mean, once per frame (one pass
    /// over the grid's storage at the first ring point). Where the points behind that mean
    /// lie more than [`skin::BACKGROUND_BEHIND_MM`] behind it, they are background (a mask
    /// leaking to the wall behind) and have dragged the mean behind the face: the bins go
    /// round the points in front instead (a second pass, only when some voxel lies that far
    /// behind the mean).
    fn place_skin(&mut self) {
        if self.skin.has_origin() {
            return;
        }
        let all = self.grid.means_around_mm(f32::INFINITY);
        let Some(mean) = all.front_mm else {
            return;
        };
        let far_behind = |z_mm: f32| z_mm - mean[2] > skin::BACKGROUND_BEHIND_MM;
        let mut origin = mean;
        if far_behind(all.deepest_mm) {
            let split = self.grid.means_around_mm(mean[2]);
            if let (Some(front), Some(behind)) = (split.front_mm, split.behind_mm) {
                if far_behind(behind[2]) {
                    origin = front;
                }
            }
        }
        self.skin.set_origin(origin);
        self.curve.reset(origin);
    }

    /// Adds a run of skin-ring pixels `u_start..u_start + depth.len()` on `row`: pixels just
    /// outside the mouth mask ([`crate::skin`]). Push these after the mouth's own pixels: the
    /// ring's depth bins are placed around the mouth points' mean when the first ring pixel
    /// arrives. Ring pixels are not mouth pixels: they are not counted as input. Zero counts
    /// are skipped.
    pub fn push_skin_run(
        &mut self,
        intrinsics: &Intrinsics,
        row: u16,
        u_start: u16,
        depth: &[u16],
    ) -> Result<(), Error> {
        intrinsics.validate().map_err(Error::InvalidConfig)?;
        self.place_skin();
        let (skin, curve) = (&mut self.skin, &mut self.curve);
        camera::deproject_run(intrinsics, row, u_start, depth, |p| {
            skin.push(p);
            curve.push(p);
        })
        .map_err(Error::InvalidConfig)?;
        Ok(())
    }

    /// Finishes the frame: down-sampled cloud -> model -> posture.
    ///
    /// A grid overflow is an error ([`Error::CapacityExceeded`] with the dropped count): a
    /// posture from a truncated cloud could be silently wrong.
    pub fn finish(&mut self) -> Result<Estimate, Error> {
        self.finish_traced(None)
    }

    /// [`Estimator::finish`], also handing every traced contour point (camera frame, mm) to
    /// `contour_sink`: the inner contour of an opening, or the outer lip border of a closed
    /// mouth (robust mode only). For figures, exports and diagnostics.
    pub fn finish_traced(
        &mut self,
        contour_sink: Option<&mut dyn FnMut([f32; 3])>,
    ) -> Result<Estimate, Error> {
        self.grid.check_capacity()?;
        let stats = self.grid.stats();
        let counts = PointCounts {
            input: self.input,
            valid: stats.accepted,
            voxels: 0,
            surface: 0,
            inliers: 0,
        };
        let voxel_on = self.grid.voxel_mm() > 0.0;
        let cells = self.grid.finalize_mut();
        let counts = PointCounts {
            voxels: cells.len() as u32,
            ..counts
        };
        let result = match self.config.mode {
            Mode::Robust => {
                // Occluders (a spoon) go to the end of the cloud, out of the estimate's slice.
                robust::skin_front::estimate(
                    cells,
                    voxel_on,
                    self.config.state,
                    counts,
                    &self.skin,
                    contour_sink,
                )
                .map(|e| robust::skin_check::apply(e, &self.skin, &self.curve))
            }
            Mode::Paper => paper::estimate(cells, self.config.state, counts),
        };
        result.map(flag_oblique)
    }
}

/// Flags and distrusts an estimate whose normal lies more than [`Quality::OBLIQUE_MIN_RAD`]
/// from the line of sight (or that its mode found oblique already): seen at such a grazing
/// angle the opening is nearly edge-on, and no fit of it is trustworthy. The posture itself is
/// left as it is.
fn flag_oblique(mut e: Estimate) -> Estimate {
    let c = e.pose.centre_mm;
    let grazing =
        angle_between_rad(e.pose.normal, [-c[0], -c[1], -c[2]]) > Quality::OBLIQUE_MIN_RAD;
    if grazing || e.quality.flags.has(QualityFlags::OBLIQUE) {
        e.quality.flags.0 |= QualityFlags::OBLIQUE;
        e.quality.score *= Quality::DISTRUST_FACTOR;
    }
    e
}

impl<const N: usize> Estimator<[Voxel; N]> {
    /// An estimator with an inline grid of `N` cells (`N * 20` bytes); `const` for statics.
    pub const fn new() -> Self {
        Estimator {
            grid: VoxelGrid::new(),
            skin: SkinRing::new(),
            curve: CurveMoments::new(),
            config: DEFAULT_CONFIG,
            input: 0,
        }
    }
}

impl<const N: usize> Default for Estimator<[Voxel; N]> {
    fn default() -> Self {
        Self::new()
    }
}

const DEFAULT_CONFIG: Config = Config {
    voxel_mm: 1.0,
    anchor: Anchor::World,
    mode: Mode::Robust,
    state: StatePolicy::Auto,
};

/// Validates a configuration without touching any grid.
pub fn validate_config(config: &Config) -> Result<(), ConfigError> {
    crate::voxel::validate_voxel_mm(config.voxel_mm)?;
    if let Anchor::Open3d { min_bound_mm } = config.anchor {
        if !min_bound_mm.iter().all(|v| v.is_finite()) {
            return Err(ConfigError::AnchorBound);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A frame of 800 mouth points (a 40 x 20 mm patch at `z_mm`), `extra` more at
    /// `extra_z_mm` (a cavity behind the lips, or a wall the mask leaked to), then one ring
    /// row at `z_mm`: the ring's origin, points offered and dropped.
    fn ring_origin(z_mm: f32, extra: u32, extra_z_mm: f32) -> (Option<[f32; 3]>, u32, u32) {
        let mut est = Estimator::<[Voxel; 4096]>::new();
        est.begin(&Config::default()).unwrap();
        for i in 0..800u32 {
            let (x, y) = ((i % 40) as f32 - 20.0, (i / 40) as f32 - 10.0);
            est.push_point([x, y, z_mm]);
        }
        for i in 0..extra {
            let (x, y) = ((i % 40) as f32 * 4.0, (i / 40) as f32 * 4.0 + 40.0);
            est.push_point([x, y, extra_z_mm]);
        }
        let depth = [(z_mm * 10.0) as u16; 60];
        est.push_skin_run(&camera::test_d405(), 200, 400, &depth)
            .unwrap();
        let skin = est.skin();
        (skin.origin_mm(), skin.offered(), skin.dropped())
    }

    #[test]
    fn the_skin_bins_go_round_the_face_when_background_drags_the_mean() {
        // A leak to a wall 1 m away, as many points as the mouth: the mean lies 350 mm behind
        // the face; the bins go round the points in front and keep the ring.
        let (origin, offered, dropped) = ring_origin(300.0, 800, 1000.0);
        let o = origin.unwrap();
        assert!((o[2] - 300.0).abs() < 0.01, "{o:?}");
        assert_eq!((offered, dropped), (60, 0));
        // A cavity 25 mm behind the lips: the bins stay round the mean of all the points.
        let (origin, _, dropped) = ring_origin(300.0, 400, 325.0);
        let o = origin.unwrap();
        let mean_z = (800.0 * 300.0 + 400.0 * 325.0) / 1200.0;
        assert!((o[2] - mean_z).abs() < 0.01, "{o:?}");
        assert_eq!(dropped, 0);
    }
}
