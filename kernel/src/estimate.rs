//! [`Estimate`]: the single result type. The CLI prints it, the wire carries it, the tests
//! compare it. Failures are a typed [`crate::Error`], never a special value in here.

use crate::fit::quadric::{FitMetrics, QuadricSurface};
use crate::geom::Frame;
use crate::pose::Pose;
use crate::state::{MouthState, StateEvidence, StateSource};

/// Which algorithm produced an estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum Mode {
    /// Lip/cavity separation, inner-contour tracing, direct ellipse / Hyper circle fits with
    /// geometric refinement, occlusion-aware; a posture for every state.
    #[default]
    Robust,
    /// The published algorithm as written (Eqs. 2-10, Algorithms S1-S3), for comparison.
    Paper,
}

impl Mode {
    /// `robust` or `paper`.
    pub const fn as_str(self) -> &'static str {
        match self {
            Mode::Robust => "robust",
            Mode::Paper => "paper",
        }
    }
}

/// A spatial ellipse or circle: `frame.origin_mm` is its centre, `frame.x` its major axis,
/// `frame.z` its plane's outward normal.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct SpatialConic {
    /// Centre and axes.
    pub frame: Frame,
    /// Semi-axis along `frame.x`, mm (the radius for a circle).
    pub semi_major_mm: f32,
    /// Semi-axis along `frame.y`, mm (the radius for a circle).
    pub semi_minor_mm: f32,
}

impl SpatialConic {
    /// The point at parameter `t_rad`, camera frame, mm.
    pub fn point_at(&self, t_rad: f32) -> [f32; 3] {
        self.frame.to_camera([
            self.semi_major_mm * libm::cosf(t_rad),
            self.semi_minor_mm * libm::sinf(t_rad),
            0.0,
        ])
    }
}

/// The fitted geometric model.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum Model {
    /// Quadric surface (closed mouth).
    Quadric(QuadricSurface),
    /// Spatial ellipse (half-open mouth).
    Ellipse(SpatialConic),
    /// Spatial circle (open mouth); both semi-axes equal the radius.
    Circle(SpatialConic),
}

/// How many points each stage saw.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct PointCounts {
    /// Points (or masked pixels) offered.
    pub input: u32,
    /// Of those, with a measurement and finite coordinates.
    pub valid: u32,
    /// After voxel down-sampling (cells in the grid).
    pub voxels: u32,
    /// Voxels on the lip surface (after background, cavity and occluder rejection).
    pub surface: u32,
    /// Points the final model was fitted to (contour samples, or surface points when closed).
    pub inliers: u32,
}

/// Bit flags that lower the trust in an estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct QualityFlags(pub u16);

impl QualityFlags {
    /// Less than 60 % of the contour could be traced (occlusion, poor segmentation), or there
    /// is no usable outer lip border: none found, or (an opening) one not centred on the
    /// inner contour, from a mask that leaked along the face; for a closed mouth also: no lip
    /// line.
    pub const PARTIAL_CONTOUR: u16 = 1 << 0;
    /// Points in front of the lips (a spoon or another occluder) were rejected.
    pub const OCCLUDER: u16 = 1 << 1;
    /// The lip points lie mostly on one side of the mouth centre.
    pub const ONE_SIDED: u16 = 1 << 2;
    /// Few surface points for a trustworthy fit.
    pub const FEW_POINTS: u16 = 1 << 3;
    /// Large fit residual.
    pub const HIGH_RESIDUAL: u16 = 1 << 4;
    /// Many points far behind the face (background leaking into the mask) were rejected.
    pub const BACKGROUND: u16 = 1 << 5;
    /// The given state disagrees with the geometry: the opening classifies as another state,
    /// or (which alone makes the estimate low) the inside of the given opening is lip surface.
    pub const STATE_MISMATCH: u16 = 1 << 6;
    /// Two independent estimates of the facing (inner contour, outer lip border) disagree, or
    /// the parts of the estimate contradict each other: a closed mouth with much behind its
    /// lip surface, or with lip points behind its outer border's plane.
    pub const INCONSISTENT: u16 = 1 << 7;
    /// The posture plane is seen at a grazing angle (normal more than
    /// [`Quality::OBLIQUE_MIN_RAD`] from the line of sight): the fit is ill-conditioned, and
    /// the opening may be seen edge-on.
    pub const OBLIQUE: u16 = 1 << 8;
    /// The fitted surface is concave towards the camera in every direction (a bowl): the mask
    /// holds the oral cavity, not the lips.
    pub const CONCAVE: u16 = 1 << 9;
    /// A given opening's ellipse or circle could not be fitted (too short an arc of the inner
    /// contour: a spoon or an eroded mask hides most of it). The facing and the centre across
    /// the face come from the outer lip border, the depth from the traced arc; the conic's
    /// semi-axes are the arc's extent, and the fit figures the arc plane's depth residuals.
    /// Always low quality.
    pub const NO_CURVE_FIT: u16 = 1 << 10;
    /// The lips' own facing disagreed with the plane of the skin around the mouth mask by
    /// more than 10° ([`crate::skin`]); the posture's normal is the skin's (the centre and the
    /// fitted model are the lips'). Seen when the far lip's border hides behind its crest, a
    /// spoon covers the lips or takes their place, or an eroded mask leaves too little lip.
    /// Always low quality.
    pub const SKIN_FACING: u16 = 1 << 11;

    /// Is `flag` set?
    pub const fn has(self, flag: u16) -> bool {
        self.0 & flag != 0
    }
    /// Names of the set flags, for printing.
    pub fn names(self) -> impl Iterator<Item = &'static str> {
        const NAMES: [(u16, &str); 12] = [
            (QualityFlags::PARTIAL_CONTOUR, "partial_contour"),
            (QualityFlags::OCCLUDER, "occluder"),
            (QualityFlags::ONE_SIDED, "one_sided"),
            (QualityFlags::FEW_POINTS, "few_points"),
            (QualityFlags::HIGH_RESIDUAL, "high_residual"),
            (QualityFlags::BACKGROUND, "background"),
            (QualityFlags::STATE_MISMATCH, "state_mismatch"),
            (QualityFlags::INCONSISTENT, "inconsistent"),
            (QualityFlags::OBLIQUE, "oblique"),
            (QualityFlags::CONCAVE, "concave"),
            (QualityFlags::NO_CURVE_FIT, "no_curve_fit"),
            (QualityFlags::SKIN_FACING, "skin_facing"),
        ];
        NAMES
            .into_iter()
            .filter(move |(f, _)| self.has(*f))
            .map(|(_, n)| n)
    }
}

/// How far to trust an estimate.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Quality {
    /// 0 (do not use) ..= 1 (clean, complete, well fitted). Below [`Quality::LOW`] the robot
    /// should not rely on the posture.
    pub score: f32,
    /// Fraction of the contour's angular bins traced (1 for a closed mouth's full lip line).
    pub arc_coverage: f32,
    /// What lowered the score.
    pub flags: QualityFlags,
}

impl Quality {
    /// Scores below this are low quality.
    pub const LOW: f32 = 0.5;
    /// Normals further than this from the line of sight are [`QualityFlags::OBLIQUE`] (70°;
    /// the synthetic scenes' estimates that were not far off stayed under 60°).
    pub const OBLIQUE_MIN_RAD: f32 = 1.2217;
    /// Score factor of a flag that alone makes an estimate low ([`QualityFlags::OBLIQUE`],
    /// [`QualityFlags::CONCAVE`], [`QualityFlags::NO_CURVE_FIT`], the paper mode's
    /// [`QualityFlags::FEW_POINTS`], and a closed mouth's [`QualityFlags::PARTIAL_CONTOUR`]
    /// when no outer lip border could be fitted).
    pub const DISTRUST_FACTOR: f32 = 0.45;
    /// A fitted surface whose principal curvatures both exceed this towards the camera is
    /// [`QualityFlags::CONCAVE`], 1/mm (a bowl of radius under 100 mm; lips bulge towards the
    /// camera, so their surface is convex; on the synthetic scenes only estimates already low
    /// came near it).
    pub const CONCAVE_MIN_CURVATURE_PER_MM: f32 = 0.01;
    /// True when the score is below [`Quality::LOW`].
    pub fn is_low(&self) -> bool {
        self.score < Self::LOW
    }
}

/// One frame's mouth posture estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Estimate {
    /// State used to choose the model.
    pub state: MouthState,
    /// Whether `state` was given or classified.
    pub state_source: StateSource,
    /// The geometry behind the classification (also filled when the state was given).
    pub evidence: StateEvidence,
    /// Algorithm used.
    pub mode: Mode,
    /// Centre, outward normal and frame.
    pub pose: Pose,
    /// The fitted model.
    pub model: Model,
    /// Fit metrics: the quadric's for a closed mouth, the contour's (orthogonal residuals
    /// against the fitted ellipse/circle, and R² of the contour plane) otherwise.
    pub fit: FitMetrics,
    /// Point counts per stage.
    pub points: PointCounts,
    /// Trust in the estimate.
    pub quality: Quality,
}
