//! A small parametric mouth, so that the pipeline target reaches the fits and the posture and
//! not only the early errors: the lip region is an elliptical patch of a bowl facing the camera,
//! with a groove along the lip line when closed and, when open, the opening's points 15 mm
//! behind the lips (the oral cavity). Not a face model: the synthesiser in `host-bridge` is;
//! this only has to look enough like one to drive every stage.

use mouthpose_kernel::state::MouthState;

/// Sampling pitch of the lip patch, mm.
pub const PITCH_MM: f32 = 0.7;
/// Depth of the cavity behind the lip surface, mm.
pub const CAVITY_DEPTH_MM: f32 = 15.0;

/// A mouth scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mouth {
    /// Which opening.
    pub state: MouthState,
    /// Centre of the lips, camera frame, mm.
    pub centre_mm: [f32; 3],
    /// Rotation of the face about camera x, then y, rad (0: facing the camera).
    pub tilt_rad: [f32; 2],
    /// Half width of the lip region, mm (its half height is 0.65 of it).
    pub half_width_mm: f32,
    /// Height of the opening, mm (ignored when closed; its width is 1.1 half widths).
    pub opening_mm: f32,
    /// Noise seed.
    pub seed: u32,
}

/// SplitMix-style noise in [-1, 1).
fn noise(state: &mut u32) -> f32 {
    *state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
    (*state >> 8) as f32 / (1u32 << 23) as f32 - 1.0
}

fn rotate(v: [f32; 3], tilt: [f32; 2]) -> [f32; 3] {
    let (sx, cx) = tilt[0].sin_cos();
    let (sy, cy) = tilt[1].sin_cos();
    let r1 = [v[0], cx * v[1] - sx * v[2], sx * v[1] + cx * v[2]];
    [cy * r1[0] + sy * r1[2], r1[1], -sy * r1[0] + cy * r1[2]]
}

impl Mouth {
    /// The scene's camera-frame points, mm (a few thousand).
    pub fn cloud(&self) -> Vec<[f32; 3]> {
        let x = rotate([1.0, 0.0, 0.0], self.tilt_rad);
        let y = rotate([0.0, 1.0, 0.0], self.tilt_rad);
        // Outward normal: towards the camera.
        let n = rotate([0.0, 0.0, -1.0], self.tilt_rad);
        let (a, b) = (self.half_width_mm, 0.65 * self.half_width_mm);
        let (ia, ib) = match self.state {
            MouthState::Closed => (0.0, 0.0),
            MouthState::HalfOpen | MouthState::Open => {
                (0.55 * a, (0.5 * self.opening_mm).min(0.9 * b))
            }
        };
        let mut rng = self.seed ^ 0x9E37_79B9;
        let mut out = Vec::new();
        let (nu, nv) = ((a / PITCH_MM) as i32, (b / PITCH_MM) as i32);
        for j in -nv..=nv {
            for i in -nu..=nu {
                let (u, v) = (i as f32 * PITCH_MM, j as f32 * PITCH_MM);
                let outer = (u / a).powi(2) + (v / b).powi(2);
                if outer > 1.0 {
                    continue;
                }
                let inside = ia > 0.0 && (u / ia).powi(2) + (v / ib).powi(2) < 1.0;
                let mut w = 3.0 * (1.0 - outer) - 0.004 * (u * u + v * v);
                if inside {
                    w -= CAVITY_DEPTH_MM;
                } else if self.state == MouthState::Closed {
                    w -= 1.2 * (-(v / 1.2).powi(2)).exp();
                }
                w += 0.05 * noise(&mut rng);
                out.push([0, 1, 2].map(|k| self.centre_mm[k] + u * x[k] + v * y[k] + w * n[k]));
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mouthpose_kernel::pipeline::{Config, Estimator};
    use mouthpose_kernel::state::StatePolicy;
    use mouthpose_kernel::voxel::Voxel;

    /// The scenes are good enough for the robust pipeline to return a posture facing the
    /// camera: otherwise the pipeline target would only ever see errors.
    #[test]
    fn robust_mode_estimates_every_state_of_the_scene() {
        for state in [MouthState::Closed, MouthState::HalfOpen, MouthState::Open] {
            let m = Mouth {
                state,
                centre_mm: [0.0, 0.0, 280.0],
                tilt_rad: [0.1, -0.05],
                half_width_mm: 25.0,
                opening_mm: if state == MouthState::Open { 24.0 } else { 8.0 },
                seed: 1,
            };
            let cloud = m.cloud();
            let mut est = Estimator::from_storage(vec![Voxel::EMPTY; 8192]);
            est.begin(&Config {
                state: StatePolicy::Given(state),
                ..Config::default()
            })
            .unwrap();
            for p in &cloud {
                est.push_point(*p);
            }
            let e = est.finish().unwrap_or_else(|e| panic!("{state:?}: {e}"));
            assert!(e.pose.normal[2] < -0.9, "{state:?}: {:?}", e.pose);
        }
    }
}
