//! Typed errors. Every failure the kernel can report is one of these small `Copy` values.

use core::fmt;

/// Why a frame could not be turned into a posture estimate.
///
/// Errors are values, never panics: a frame that cannot be fitted is reported with the
/// reason, and nothing inside an [`crate::Estimate`] is ever a sentinel for failure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[non_exhaustive]
pub enum Error {
    /// Fewer usable points than the model needs.
    TooFewPoints {
        /// Points the failing stage needed.
        needed: u32,
        /// Points it had.
        got: u32,
    },
    /// The points do not determine the model (collinear, coincident, flat where a
    /// surface is needed, an opening seen edge-on, ...).
    Degenerate(Degeneracy),
    /// An iterative solver hit its iteration cap before converging.
    NotConverged(Solver),
    /// More distinct voxels (or points, with down-sampling off) than the grid can hold.
    CapacityExceeded {
        /// The grid capacity in cells.
        capacity: u32,
        /// Points that could not be stored.
        dropped: u32,
    },
    /// A NaN or infinity reached a place where only finite numbers are allowed.
    NonFiniteInput,
    /// The configuration or intrinsics are unusable (reason attached).
    InvalidConfig(ConfigError),
}

/// What made a geometric problem degenerate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[non_exhaustive]
pub enum Degeneracy {
    /// All points (nearly) on a line: no plane is defined.
    Collinear,
    /// All points (nearly) at one place.
    Coincident,
    /// The normal-equation or scatter matrix is singular.
    SingularSystem,
    /// The conic found is not an ellipse.
    NotAnEllipse,
    /// No lip surface could be told apart from the rest of the mask.
    NoSurface,
    /// No contour could be traced around the opening.
    NoContour,
}

/// Which bounded solver failed to converge.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[non_exhaustive]
pub enum Solver {
    /// Symmetric eigen-decomposition (Jacobi/QR sweeps).
    SymmetricEigen,
    /// Singular value decomposition.
    Svd,
    /// Geometric (Gauss-Newton / Levenberg-Marquardt) refinement.
    GeometricRefinement,
}

/// A configuration value that cannot work.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[non_exhaustive]
pub enum ConfigError {
    /// Focal length zero, negative or not finite.
    FocalLength,
    /// Principal point not finite.
    PrincipalPoint,
    /// Image width or height zero.
    ImageSize,
    /// Depth unit zero, negative or not finite.
    DepthUnit,
    /// Voxel size negative, not finite, or outside
    /// [`crate::voxel::MIN_VOXEL_MM`]..=[`crate::voxel::MAX_VOXEL_MM`] (0 means no down-sampling).
    VoxelSize,
    /// A depth row or mask row does not match the image width, or the row index is out of range.
    RowShape,
    /// The Open3D anchor's minimum bound is not finite.
    AnchorBound,
}

impl Error {
    /// A short, stable, snake_case name for the error kind (used as `error.kind` in JSON).
    pub const fn kind(&self) -> &'static str {
        match self {
            Error::TooFewPoints { .. } => "too_few_points",
            Error::Degenerate(_) => "degenerate",
            Error::NotConverged(_) => "not_converged",
            Error::CapacityExceeded { .. } => "capacity_exceeded",
            Error::NonFiniteInput => "non_finite_input",
            Error::InvalidConfig(_) => "invalid_config",
        }
    }
}

impl fmt::Display for Degeneracy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Degeneracy::Collinear => "points are collinear",
            Degeneracy::Coincident => "points are coincident",
            Degeneracy::SingularSystem => "the least-squares system is singular",
            Degeneracy::NotAnEllipse => "the fitted conic is not an ellipse",
            Degeneracy::NoSurface => "no lip surface found among the points",
            Degeneracy::NoContour => "no contour found around the mouth opening",
        })
    }
}

impl fmt::Display for Solver {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Solver::SymmetricEigen => "symmetric eigen-decomposition",
            Solver::Svd => "singular value decomposition",
            Solver::GeometricRefinement => "geometric refinement",
        })
    }
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            ConfigError::FocalLength => "focal length must be finite and > 0 px",
            ConfigError::PrincipalPoint => "principal point must be finite",
            ConfigError::ImageSize => "image width and height must be > 0 px",
            ConfigError::DepthUnit => "depth unit must be finite and > 0 mm",
            ConfigError::VoxelSize => "voxel size must be 0 (off) or within 0.05..=50 mm",
            ConfigError::RowShape => "depth/mask row does not fit the image",
            ConfigError::AnchorBound => "Open3D anchor bound must be finite",
        })
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::TooFewPoints { needed, got } => {
                write!(f, "too few points: needed {needed}, got {got}")
            }
            Error::Degenerate(d) => write!(f, "degenerate geometry: {d}"),
            Error::NotConverged(s) => write!(f, "{s} did not converge within its iteration cap"),
            Error::CapacityExceeded { capacity, dropped } => write!(
                f,
                "capacity exceeded: {dropped} points dropped (grid holds {capacity} cells)"
            ),
            Error::NonFiniteInput => f.write_str("non-finite (NaN or infinite) input"),
            Error::InvalidConfig(c) => write!(f, "invalid configuration: {c}"),
        }
    }
}

impl core::error::Error for Error {}
