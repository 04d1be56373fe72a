//! The reference's own error type (deliberately not the kernel's: the suites map between them).

use std::fmt;

/// Why a reference computation refused its input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RefError {
    /// Fewer points than the model needs.
    TooFewPoints {
        /// Points the model needs.
        needed: usize,
        /// Points given.
        got: usize,
    },
    /// All points at (numerically) one place.
    Coincident,
    /// All points on (numerically) one line.
    Collinear,
    /// The least-squares system is rank deficient for another reason.
    Singular,
    /// An input coordinate is NaN or infinite.
    NonFinite,
    /// An iterative solver used up its iteration budget.
    NotConverged,
}

impl fmt::Display for RefError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RefError::TooFewPoints { needed, got } => {
                write!(f, "too few points: needed {needed}, got {got}")
            }
            RefError::Coincident => f.write_str("points are coincident"),
            RefError::Collinear => f.write_str("points are collinear"),
            RefError::Singular => f.write_str("least-squares system is singular"),
            RefError::NonFinite => f.write_str("non-finite input"),
            RefError::NotConverged => f.write_str("solver did not converge"),
        }
    }
}

impl std::error::Error for RefError {}

/// Checks that every coordinate of every point is finite.
pub(crate) fn check_finite<const D: usize>(points: &[[f64; D]]) -> Result<(), RefError> {
    if points.iter().flatten().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(RefError::NonFinite)
    }
}

/// Relative threshold below which a singular value (over the largest, or over the coordinate
/// scale) counts as zero when classifying a degenerate point set. `f64` sums of a few thousand
/// points carry relative errors around 1e-13, so 1e-9 separates "exactly degenerate" from
/// "thin but real" with a wide margin on both sides.
pub(crate) const DEGENERACY_RATIO: f64 = 1e-9;
