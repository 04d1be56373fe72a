//! A deterministic synthetic open mouth, generated point by point so that no frame buffer is
//! needed: the lip ring (an elliptical annulus with a rounded lip profile) and the oral cavity
//! behind it, tilted and offset in the camera frame, with a little pseudo-random noise.
//!
//! Points come from an R2 low-discrepancy sequence (Roberts 2018) and an xorshift32 noise
//! source with a fixed seed, so every run (host or target) produces the same floats and the
//! kernel sees exactly the same frame: the instruction count of a frame is repeatable.
//!
//! The generator is cheap (about 40 instructions a point, no `sinf`/`cosf` per point: the
//! R2 angle advances by a fixed step, so its cosine and sine follow a rotation recurrence),
//! so that it barely shows in the `bench` figures; `bench` logs its cost separately.
//!
//! The ground truth is [`OpenMouth::centre_mm`] and [`OpenMouth::normal`]: the centre of the
//! inner lip contour and the outward normal of the lip plane (towards the camera).

use mouthpose_kernel::geom::{cross, normalize, Frame};

/// Scene parameters, mm and dimensionless.
#[derive(Debug, Clone, Copy)]
pub struct OpenMouth {
    /// Centre of the inner lip contour, camera frame, mm.
    pub centre_mm: [f32; 3],
    /// Outward unit normal of the lip plane (towards the camera, so `z < 0`).
    pub normal: [f32; 3],
    /// Semi-axes of the inner contour (the opening): width, height, mm.
    pub opening_mm: [f32; 2],
    /// Outer edge of the lips as a multiple of the opening's semi-axes.
    pub outer_scale: f32,
    /// How far the lip profile bulges towards the camera, mm.
    pub lip_bulge_mm: f32,
    /// Depth of the cavity behind the lip plane: at its rim, and extra at its centre, mm.
    pub cavity_depth_mm: [f32; 2],
    /// Lip points; the rest of [`OpenMouth::points`] are cavity points.
    pub lip_points: u32,
    /// Total points.
    pub points: u32,
    /// Peak-to-peak noise added along the normal, mm.
    pub noise_mm: f32,
}

impl OpenMouth {
    /// A wide-open, nearly round mouth (40 x 38 mm opening: classified open, and the open
    /// state's circle model fits it), 320 mm from the camera, tilted by about 12 degrees;
    /// 2,400 lip and 600 cavity points, about 2,200 voxels at 1 mm.
    pub const DEFAULT: OpenMouth = OpenMouth {
        centre_mm: [12.0, -8.0, 320.0],
        // normalize([0.17, -0.12, -1]).
        normal: [0.166_434_9, -0.117_483_4, -0.979_028_6],
        opening_mm: [20.0, 19.0],
        outer_scale: 1.6,
        lip_bulge_mm: 1.5,
        cavity_depth_mm: [9.0, 10.0],
        lip_points: 2_400,
        points: 3_000,
        noise_mm: 0.3,
    };

    /// The points, in a fixed order.
    pub fn iter(&self) -> Points {
        // The frame's x as close to camera +x as the normal allows.
        let frame =
            Frame::from_normal(self.centre_mm, self.normal, [1.0, 0.0, 0.0]).unwrap_or(Frame {
                origin_mm: self.centre_mm,
                x: [1.0, 0.0, 0.0],
                y: [0.0, 1.0, 0.0],
                z: [0.0, 0.0, 1.0],
            });
        debug_assert!(normalize(cross(frame.x, frame.y)).is_some());
        let step = core::f32::consts::TAU * R2_A1;
        let (sin_step, cos_step) = mouthpose_kernel::math::sin_cos(step);
        Points {
            scene: *self,
            frame,
            i: 0,
            rng: 0x9E37_79B9,
            rot: [-1.0, 0.0],
            step: [cos_step, sin_step],
        }
    }
}

/// Iterator over the points of an [`OpenMouth`].
#[derive(Debug, Clone)]
pub struct Points {
    scene: OpenMouth,
    frame: Frame,
    i: u32,
    rng: u32,
    /// `(cos, sin)` of the current R2 angle `2 pi (0.5 + R2_A1 k)`.
    rot: [f32; 2],
    /// `(cos, sin)` of the angle step `2 pi R2_A1`.
    step: [f32; 2],
}

/// R2 sequence constants: `1/g` and `1/g^2` with `g` the plastic number.
const R2_A1: f32 = 0.754_877_7;
const R2_A2: f32 = 0.569_840_3;

fn frac(x: f32) -> f32 {
    x - libm::floorf(x)
}

impl Points {
    /// xorshift32, mapped to [-0.5, 0.5).
    fn noise(&mut self) -> f32 {
        let mut x = self.rng;
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        self.rng = x;
        (x >> 8) as f32 / (1u32 << 24) as f32 - 0.5
    }
}

impl Iterator for Points {
    type Item = [f32; 3];

    fn next(&mut self) -> Option<[f32; 3]> {
        let s = &self.scene;
        if self.i >= s.points {
            return None;
        }
        let i = self.i;
        self.i += 1;
        let (lip, k) = if i < s.lip_points {
            (true, i)
        } else {
            (false, i - s.lip_points)
        };
        if k == 0 {
            // Each part (lips, cavity) starts its R2 sequence at index 0: angle pi.
            self.rot = [-1.0, 0.0];
        }
        // Low-discrepancy pair (angle, r2) in [0, 1)^2 at index k + 1 (the first R2 point is
        // not 0): advance the angle by one step, renormalising against rounding drift.
        let [c, sn] = self.rot;
        let [cs, ss] = self.step;
        let (c, sn) = (c * cs - sn * ss, sn * cs + c * ss);
        let g = 1.5 - 0.5 * (c * c + sn * sn);
        self.rot = [c * g, sn * g];
        let [cos_t, sin_t] = self.rot;
        let r2 = frac(0.5 + R2_A2 * (k + 1) as f32);
        let (radial, w) = if lip {
            // Uniform in area over the annulus 1..outer_scale (in opening units); a rounded
            // lip profile, highest halfway across.
            let o2 = s.outer_scale * s.outer_scale;
            let rho = libm::sqrtf(1.0 + (o2 - 1.0) * r2);
            let x = (rho - 1.0) / (s.outer_scale - 1.0);
            (rho, s.lip_bulge_mm * 4.0 * x * (1.0 - x))
        } else {
            // Uniform in area over the opening, up to 0.9 of it; a bowl behind the lips.
            let rho = 0.9 * libm::sqrtf(r2);
            (
                rho,
                -(s.cavity_depth_mm[0] + s.cavity_depth_mm[1] * (1.0 - rho * rho)),
            )
        };
        let u = s.opening_mm[0] * radial * cos_t;
        let v = s.opening_mm[1] * radial * sin_t;
        let w = w + s.noise_mm * self.noise();
        Some(self.frame.to_camera([u, v, w]))
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        let n = (self.scene.points - self.i) as usize;
        (n, Some(n))
    }
}

impl ExactSizeIterator for Points {}
