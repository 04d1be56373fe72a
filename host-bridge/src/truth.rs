//! Ground truth of a scene (`truth.json`, format `mouthpose-truth/1`, see docs/GROUND_TRUTH.md)
//! and the errors of an estimate against it.

use std::path::Path;

use anyhow::Context;
use mouthpose_kernel::pose::{angle_between_rad, euler_deviation_rad};
use mouthpose_kernel::{Estimate, MouthState};

/// The one `truth.json` type: written by `synth`, read here for `fit`, `stream` and `eval`.
pub use crate::synth::Truth;

fn f3(v: [f64; 3]) -> [f32; 3] {
    [v[0] as f32, v[1] as f32, v[2] as f32]
}

impl Truth {
    /// Reads `truth.json`.
    pub fn read(path: &Path) -> anyhow::Result<Truth> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("{}: cannot read", path.display()))?;
        serde_json::from_str(&text)
            .with_context(|| format!("{}: not a mouthpose-truth/1 file", path.display()))
    }
    /// The state as the kernel names it.
    pub fn kernel_state(&self) -> MouthState {
        self.state.into()
    }
    /// Angle between the truth normal and the camera's line of sight to the centre, degrees.
    pub fn tilt_deg(&self) -> f32 {
        let c = f3(self.centre_mm);
        angle_between_rad(f3(self.normal), [-c[0], -c[1], -c[2]]).to_degrees()
    }
    /// `clean`, `poor_seg` or `spoon` (the first perturbation's family).
    pub fn condition(&self) -> &str {
        match self.perturbations.first() {
            None => "clean",
            Some(p) => p.split(':').next().unwrap_or(p),
        }
    }
    /// No perturbation listed.
    pub fn is_clean(&self) -> bool {
        self.perturbations.is_empty()
    }
    /// Every perturbation, joined by `+` in the order listed (`"poor_seg:leak"`,
    /// `"poor_seg:erode+spoon"`), or `clean`.
    pub fn perturbation(&self) -> String {
        if self.is_clean() {
            "clean".to_owned()
        } else {
            self.perturbations.join("+")
        }
    }
}

/// How far an estimate is from the truth.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Errors {
    /// Angle between estimated and true normals, degrees.
    pub angle_deg: f32,
    /// The paper's Euler ZYX deviation (Eqs. 17-18), degrees.
    pub euler_dev_deg: f32,
    /// Distance between estimated and true centres, mm.
    pub centre_mm: f32,
    /// Whether the state matches.
    pub state_ok: bool,
}

/// Errors of `estimate` against `truth`.
pub fn errors(estimate: &Estimate, truth: &Truth) -> Errors {
    let (c, t) = (estimate.pose.centre_mm, f3(truth.centre_mm));
    let d = [c[0] - t[0], c[1] - t[1], c[2] - t[2]];
    Errors {
        angle_deg: angle_between_rad(estimate.pose.normal, f3(truth.normal)).to_degrees(),
        euler_dev_deg: euler_deviation_rad(estimate.pose.normal, f3(truth.normal)).to_degrees(),
        centre_mm: (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt(),
        state_ok: estimate.state == truth.kernel_state(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A minimal recorded-data truth: only the required fields, plus `perturbations`.
    fn truth(perturbations: &str) -> Truth {
        serde_json::from_str(&format!(
            r#"{{"format": "mouthpose-truth/1", "state": "half_open", "centre_mm": [30, 0, 250],
                "normal": [0, 0, -1], "perturbations": {perturbations}}}"#
        ))
        .expect("a minimal truth parses")
    }

    #[test]
    fn perturbations_name_the_whole_list_or_clean() {
        let clean = truth("[]");
        assert!(clean.is_clean());
        assert_eq!(
            (clean.perturbation(), clean.condition()),
            ("clean".into(), "clean")
        );
        let both = truth(r#"["poor_seg:erode", "spoon"]"#);
        assert!(!both.is_clean());
        assert_eq!(both.perturbation(), "poor_seg:erode+spoon");
        assert_eq!(both.condition(), "poor_seg");
        assert_eq!(both.shape, None);
    }

    #[test]
    fn tilt_is_against_the_line_of_sight() {
        // Facing straight down -z from 30 mm right of the axis at 250 mm: atan(30 / 250).
        let t = truth("[]");
        let want = (30.0f32 / 250.0).atan().to_degrees();
        assert!(
            (t.tilt_deg() - want).abs() < 1e-3,
            "{} vs {want}",
            t.tilt_deg()
        );
    }
}
