//! The boot self-test (one synthetic frame through the kernel, checked against its ground
//! truth) and the `bench` measurement (the same frame N times between counter reads).

use mouthpose_kernel::pipeline::Config;
use mouthpose_kernel::pose::angle_between_rad;
use mouthpose_kernel::{Error, Estimate, MouthState};

use crate::synth::OpenMouth;
use crate::Est;

/// Largest accepted centre error against the synthetic truth, mm.
pub const MAX_CENTRE_ERR_MM: f32 = 1.5;
/// Largest accepted normal error against the synthetic truth, degrees.
pub const MAX_NORMAL_ERR_DEG: f32 = 2.0;

/// What the self-test found.
#[derive(Debug, Clone, Copy, defmt::Format)]
pub struct Outcome {
    /// The kernel's estimate.
    pub estimate: Estimate,
    /// Distance between the estimated and the true centre, mm.
    pub centre_err_mm: f32,
    /// Angle between the estimated and the true normal, degrees.
    pub normal_err_deg: f32,
}

impl Outcome {
    /// Open state, centre and normal within the limits above.
    pub fn passed(&self) -> bool {
        self.estimate.state == MouthState::Open
            && self.centre_err_mm <= MAX_CENTRE_ERR_MM
            && self.normal_err_deg <= MAX_NORMAL_ERR_DEG
    }
}

/// One frame: `begin`, push every point of `scene`, `finish`.
pub fn run_frame(est: &mut Est<'_>, scene: &OpenMouth) -> Result<Estimate, Error> {
    est.begin(&Config::default())?;
    for p in scene.iter() {
        est.push_point(p);
    }
    est.finish()
}

/// Runs the default scene through the kernel and compares the estimate with the truth.
pub fn run(est: &mut Est<'_>) -> Result<Outcome, Error> {
    let scene = OpenMouth::DEFAULT;
    let estimate = run_frame(est, &scene)?;
    let c = estimate.pose.centre_mm;
    let d = [
        c[0] - scene.centre_mm[0],
        c[1] - scene.centre_mm[1],
        c[2] - scene.centre_mm[2],
    ];
    let centre_err_mm = libm::sqrtf(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    let normal_err_deg = angle_between_rad(estimate.pose.normal, scene.normal).to_degrees();
    Ok(Outcome {
        estimate,
        centre_err_mm,
        normal_err_deg,
    })
}
