//! Mouth state (closed / half-open / open): given by the caller (the segmenter's class) or
//! classified from the geometry of the fitted opening.

use core::fmt;

/// The three states of the FP-MODs method; each selects a model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum MouthState {
    /// Lips together: quadric surface; posture = outward surface normal at the lip-line centre.
    Closed,
    /// Partly open: spatial ellipse through the inner lip contour.
    HalfOpen,
    /// Wide open: spatial circle through the inner lip contour.
    Open,
}

impl MouthState {
    /// `closed`, `half_open` or `open`.
    pub const fn as_str(self) -> &'static str {
        match self {
            MouthState::Closed => "closed",
            MouthState::HalfOpen => "half_open",
            MouthState::Open => "open",
        }
    }
}

impl fmt::Display for MouthState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Where the state used for a frame comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum StatePolicy {
    /// Classify from the geometry ([`classify`]).
    #[default]
    Auto,
    /// Use the caller's state (for example the segmenter's class).
    Given(MouthState),
}

/// Whether the reported state was given or classified.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum StateSource {
    /// Taken from the caller.
    Given,
    /// Classified from the geometry.
    Auto,
}

/// The geometric evidence behind a state decision.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct StateEvidence {
    /// Full width of the opening (major axis of the inner contour), mm; 0 if none was found.
    pub opening_width_mm: f32,
    /// Full height of the opening (minor axis of the inner contour), mm; 0 if none was found.
    pub opening_height_mm: f32,
    /// `opening_height / opening_width`, 0..=1.
    pub aspect: f32,
    /// Fraction of the surface-gated points lying well behind the lip surface (oral cavity).
    pub cavity_fraction: f32,
}

/// Openings lower than this are a closed mouth, mm.
pub const CLOSED_MAX_HEIGHT_MM: f32 = 3.5;
/// Openings at least this round (height / width) are an open mouth.
pub const OPEN_MIN_ASPECT: f32 = 0.62;
/// With less cavity than this fraction of the points and no traced opening, the mouth is closed.
pub const CLOSED_MAX_CAVITY_FRACTION: f32 = 0.03;

/// Classifies a state from the evidence (thresholds above; see the README for how they were
/// chosen: half-open mouths are at least 6 mm high and at most ~0.55 round, open ones ~0.8-1).
pub fn classify(e: &StateEvidence) -> MouthState {
    if e.opening_height_mm < CLOSED_MAX_HEIGHT_MM {
        MouthState::Closed
    } else if e.aspect >= OPEN_MIN_ASPECT {
        MouthState::Open
    } else {
        MouthState::HalfOpen
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classification_thresholds() {
        let ev = |h: f32, w: f32| StateEvidence {
            opening_width_mm: w,
            opening_height_mm: h,
            aspect: h / w,
            cavity_fraction: 0.2,
        };
        assert_eq!(classify(&ev(1.0, 40.0)), MouthState::Closed);
        assert_eq!(classify(&ev(8.0, 40.0)), MouthState::HalfOpen);
        assert_eq!(classify(&ev(22.0, 25.0)), MouthState::Open);
        assert_eq!(classify(&StateEvidence::default()), MouthState::Closed);
    }

    #[test]
    fn names_are_snake_case() {
        assert_eq!(MouthState::HalfOpen.as_str(), "half_open");
        assert_eq!(MouthState::Closed.as_str(), "closed");
    }
}
