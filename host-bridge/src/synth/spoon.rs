//! A spoon held in front of the lower lip (perturbation `spoon`).
//!
//! Built in the mouth frame (see [`super::face`]), millimetres:
//! - **Bowl**: the back half (`s3 <= 0`) of an ellipsoid with semi-axes 14-17 x 9-11.5 x 5-8 mm
//!   (a bowl about 30 x 20 mm, 5-8 mm deep), a thin shell: a ray sees its convex back or, through
//!   the open rim, its concave inside. Its long axis lies within +-25 degrees of the mouth's X
//!   axis; its opening faces the camera, tilted up (towards -Y) by -15 to 45 degrees.
//! - **Food** (60 % of spoons): a mound `s3 = top - k ((s1/a)^2 + (s2/b)^2)` inside the bowl.
//! - **Handle**: a flat bar 8-11 mm wide, 2.2 mm thick, 70-110 mm long, leaving the bowl's outer
//!   end and rising 15-35 degrees towards the camera.
//!
//! Placement: the bowl's upper rim is put over the lower part of the opening (half-open/open:
//! 0-40 % of the opening height above its bottom) or near the lip line (closed: 1 mm above to
//! 4 mm below it), so it hides part of the lower lip and of the contour's lower arc; then the
//! spoon is pushed along +Z until its nearest point is 3-15 mm in front of the face (the gap;
//! the nearest face point is normally the lower lip).

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::face::{sym, uni, FaceModel};
use super::{MouthState, Surface};

type V3 = [f64; 3];

fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn scale(a: V3, s: f64) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn normalize(a: V3) -> V3 {
    scale(a, 1.0 / dot(a, a).sqrt())
}

/// Smallest root `> t_min` of `a t^2 + b t + c = 0` accepted by `ok`.
fn first_root(a: f64, b: f64, c: f64, t_min: f64, mut ok: impl FnMut(f64) -> bool) -> Option<f64> {
    let roots: [f64; 2] = if a.abs() < 1e-12 {
        if b.abs() < 1e-12 {
            return None;
        }
        [-c / b, f64::INFINITY]
    } else {
        let disc = b * b - 4.0 * a * c;
        if disc < 0.0 {
            return None;
        }
        let sq = disc.sqrt();
        // Numerically stable pair.
        let q = -0.5 * (b + b.signum() * sq);
        let (r1, r2) = (q / a, if q != 0.0 { c / q } else { -b / a });
        [r1.min(r2), r1.max(r2)]
    };
    roots
        .into_iter()
        .find(|&t| t.is_finite() && t > t_min && ok(t))
}

/// The spoon, in the mouth frame.
#[derive(Debug, Clone)]
pub struct Spoon {
    /// Bowl centre (centre of the rim ellipse), mm.
    centre_mm: V3,
    /// Bowl axes: long, wide, opening direction (unit vectors).
    axes: [V3; 3],
    /// Bowl semi-axes (long, wide, depth), mm.
    pub semi_axes_mm: V3,
    /// Food mound: (top height along s3, fall to the rim), mm.
    food_mm: Option<(f64, f64)>,
    /// Handle: start point, axes (length, width, thickness), half-extents, mm.
    handle_start_mm: V3,
    handle_axes: [V3; 3],
    handle_half_mm: V3,
    /// Bounding sphere of the whole spoon (centre, radius), mm.
    bound: (V3, f64),
    /// Drawn clearance between the spoon and the face, mm.
    pub gap_mm: f64,
}

impl Spoon {
    /// Draws and places a spoon in front of `face`'s lower lip.
    pub fn place(face: &FaceModel, rng: &mut ChaCha8Rng) -> Spoon {
        let a = uni(rng, 14.0, 17.0);
        let b = uni(rng, 9.0, 11.5);
        let c = uni(rng, 5.0, 8.0);
        let gamma = sym(rng, 25f64.to_radians());
        let tau = uni(rng, -15f64.to_radians(), 45f64.to_radians());
        let s1 = [gamma.cos(), gamma.sin(), 0.0];
        let s2_flat = [-gamma.sin(), gamma.cos(), 0.0];
        // Opening direction: +Z tilted up (towards -Y, i.e. against s2_flat) by tau.
        let s3 = add(
            scale([0.0, 0.0, 1.0], tau.cos()),
            scale(s2_flat, -tau.sin()),
        );
        let s2 = normalize(cross(s3, s1));
        let axes = [s1, s2, s3];

        // Where the bowl's upper rim goes.
        let bottom = face.opening_bottom_y_mm();
        let rim_top_y = match face.state {
            MouthState::Closed => bottom + uni(rng, -1.0, 4.0),
            MouthState::HalfOpen => bottom - uni(rng, 0.0, 0.4) * face.opening_mm[1],
            MouthState::Open => bottom - uni(rng, 0.0, 0.35) * face.opening_mm[1],
        };
        // Extent of the rim along -Y from its centre.
        let rim_up = (a * s1[1]).hypot(b * s2[1]);
        let centre_xy = [sym(rng, 8.0), rim_top_y + rim_up];

        let food_mm = rng
            .random_bool(0.6)
            .then(|| (uni(rng, -0.7 * c, 0.1 * c), uni(rng, 0.0, 0.3 * c)));

        // Handle from the outer end of the bowl, towards the camera.
        let side = if centre_xy[0].abs() > 1.0 {
            centre_xy[0].signum()
        } else if rng.random_bool(0.5) {
            1.0
        } else {
            -1.0
        };
        // s1 points to +X (|gamma| < 90 degrees), so the handle leaves along side * s1.
        let out = scale(s1, side);
        let rise = uni(rng, 15f64.to_radians(), 35f64.to_radians());
        let droop = uni(rng, 0.0, 0.4);
        let h_dir = normalize(add(
            add(scale(out, rise.cos()), [0.0, 0.0, rise.sin()]),
            [0.0, droop, 0.0],
        ));
        let h_w = normalize(sub(s2, scale(h_dir, dot(s2, h_dir))));
        let h_n = cross(h_dir, h_w);
        let half_len = 0.5 * uni(rng, 70.0, 110.0);
        let handle_half_mm = [half_len, 0.5 * uni(rng, 8.0, 11.0), 1.1];
        let gap_mm = uni(rng, 3.0, 15.0);

        let mut spoon = Spoon {
            centre_mm: [centre_xy[0], centre_xy[1], 0.0],
            axes,
            semi_axes_mm: [a, b, c],
            food_mm,
            handle_start_mm: [0.0; 3],
            handle_axes: [h_dir, h_w, h_n],
            handle_half_mm,
            bound: ([0.0; 3], 0.0),
            gap_mm,
        };
        spoon.set_handle();

        // Push along +Z until the nearest bowl point is `gap` in front of the face and the
        // handle clears it by 2 mm.
        let mut need: f64 = f64::MIN;
        for p in spoon.bowl_samples() {
            let z_face = face.surface(p[0], p[1]).0;
            need = need.max(z_face + gap_mm - p[2]);
        }
        for p in spoon.handle_samples() {
            let z_face = face.surface(p[0], p[1]).0;
            need = need.max(z_face + 2.0 - p[2]);
        }
        spoon.centre_mm[2] += need;
        spoon.set_handle();
        spoon
    }

    /// Positions the handle at the bowl's outer end and updates the bounding sphere.
    fn set_handle(&mut self) {
        let [a, _, _] = self.semi_axes_mm;
        let h_dir = self.handle_axes[0];
        let s1 = self.axes[0];
        let out_sign = if dot(h_dir, s1) >= 0.0 { 1.0 } else { -1.0 };
        // Start slightly inside the rim so that bowl and handle join.
        let start = add(self.centre_mm, scale(s1, out_sign * (a - 1.5)));
        self.handle_start_mm = add(start, scale(h_dir, self.handle_half_mm[0]));
        let radius = a.max(self.semi_axes_mm[1]) + 2.0 * self.handle_half_mm[0] + 5.0;
        self.bound = (self.centre_mm, radius);
    }

    /// Points on the bowl's back and rim, mm (for placement).
    fn bowl_samples(&self) -> Vec<V3> {
        let [a, b, c] = self.semi_axes_mm;
        let mut pts = Vec::new();
        for i in 0..=8 {
            for j in 0..=8 {
                let (u, v) = (-1.0 + i as f64 / 4.0, -1.0 + j as f64 / 4.0);
                let r2 = u * u + v * v;
                if r2 > 1.0 {
                    continue;
                }
                let local = [u * a, v * b, -c * (1.0 - r2).sqrt()];
                pts.push(self.to_mouth(local));
            }
        }
        for k in 0..24 {
            let t = std::f64::consts::TAU * k as f64 / 24.0;
            pts.push(self.to_mouth([a * t.cos(), b * t.sin(), 0.0]));
        }
        pts
    }

    /// Points along the handle's underside edges, mm (for placement).
    fn handle_samples(&self) -> Vec<V3> {
        let [h, w, n] = self.handle_axes;
        let [hl, hw, ht] = self.handle_half_mm;
        let mut pts = Vec::new();
        for i in 0..=10 {
            let s = -hl + 2.0 * hl * i as f64 / 10.0;
            for sw in [-hw, hw] {
                for sn in [-ht, ht] {
                    pts.push(add(
                        add(add(self.handle_start_mm, scale(h, s)), scale(w, sw)),
                        scale(n, sn),
                    ));
                }
            }
        }
        pts
    }

    fn to_mouth(&self, local: V3) -> V3 {
        let [s1, s2, s3] = self.axes;
        add(
            self.centre_mm,
            add(
                add(scale(s1, local[0]), scale(s2, local[1])),
                scale(s3, local[2]),
            ),
        )
    }

    /// First intersection of the ray `q0 + t e` (mouth frame, `t` = camera depth, mm) with
    /// the spoon: `(t, surface)`.
    pub fn intersect(&self, q0: V3, e: V3) -> Option<(f64, Surface)> {
        // Bounding sphere.
        let (bc, br) = self.bound;
        let oc = sub(q0, bc);
        let (qa, qb, qc) = (dot(e, e), 2.0 * dot(oc, e), dot(oc, oc) - br * br);
        if qb * qb - 4.0 * qa * qc < 0.0 {
            return None;
        }
        let mut best: Option<(f64, Surface)> = None;
        let mut keep = |hit: Option<(f64, Surface)>| {
            if let Some(h) = hit {
                if best.is_none_or(|b| h.0 < b.0) {
                    best = Some(h);
                }
            }
        };
        keep(self.hit_bowl(q0, e));
        keep(self.hit_handle(q0, e));
        best
    }

    fn hit_bowl(&self, q0: V3, e: V3) -> Option<(f64, Surface)> {
        let [s1, s2, s3] = self.axes;
        let [a, b, c] = self.semi_axes_mm;
        let o = sub(q0, self.centre_mm);
        let p = [dot(o, s1), dot(o, s2), dot(o, s3)];
        let v = [dot(e, s1), dot(e, s2), dot(e, s3)];
        let (pn, vn) = (
            [p[0] / a, p[1] / b, p[2] / c],
            [v[0] / a, v[1] / b, v[2] / c],
        );
        let bowl = first_root(
            dot(vn, vn),
            2.0 * dot(pn, vn),
            dot(pn, pn) - 1.0,
            1.0,
            |t| p[2] + t * v[2] <= 0.0,
        );
        let mut best = bowl.map(|t| (t, Surface::SpoonBowl));
        if let Some((top, fall)) = self.food_mm {
            // s3 = top - fall (s1^2/a^2 + s2^2/b^2), inside the bowl.
            let k1 = fall / (a * a);
            let k2 = fall / (b * b);
            let qa = k1 * v[0] * v[0] + k2 * v[1] * v[1];
            let qb = 2.0 * (k1 * p[0] * v[0] + k2 * p[1] * v[1]) + v[2];
            let qc = k1 * p[0] * p[0] + k2 * p[1] * p[1] + p[2] - top;
            let food = first_root(qa, qb, qc, 1.0, |t| {
                let s = [p[0] + t * v[0], p[1] + t * v[1], p[2] + t * v[2]];
                let depth = s[2].min(0.0) / c;
                (s[0] / a).powi(2) + (s[1] / b).powi(2) + depth * depth <= 0.97
            });
            if let Some(t) = food {
                if best.is_none_or(|(tb, _)| t < tb) {
                    best = Some((t, Surface::Food));
                }
            }
        }
        best
    }

    fn hit_handle(&self, q0: V3, e: V3) -> Option<(f64, Surface)> {
        let o = sub(q0, self.handle_start_mm);
        let (mut t_in, mut t_out) = (1.0f64, f64::INFINITY);
        for (axis, half) in self.handle_axes.iter().zip(self.handle_half_mm) {
            let (po, vo) = (dot(o, *axis), dot(e, *axis));
            if vo.abs() < 1e-12 {
                if po.abs() > half {
                    return None;
                }
                continue;
            }
            let (t0, t1) = ((-half - po) / vo, (half - po) / vo);
            t_in = t_in.max(t0.min(t1));
            t_out = t_out.min(t0.max(t1));
            if t_in > t_out {
                return None;
            }
        }
        Some((t_in, Surface::SpoonHandle))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::scene_rng;

    #[test]
    fn spoon_clears_the_face() {
        for seed in 0..30 {
            let mut rng = scene_rng(seed, 0);
            let state =
                [MouthState::Closed, MouthState::HalfOpen, MouthState::Open][seed as usize % 3];
            let face = FaceModel::sample(state, &mut rng);
            let spoon = Spoon::place(&face, &mut rng);
            for p in spoon.bowl_samples() {
                let z = face.surface(p[0], p[1]).0;
                assert!(
                    p[2] >= z + spoon.gap_mm - 1e-6,
                    "seed {seed}: bowl point {p:?} behind the face at {z}"
                );
            }
            // A ray straight down -Z through the bowl centre hits the spoon first.
            let c = spoon.centre_mm;
            let hit = spoon.intersect([c[0], c[1], 300.0], [0.0, 0.0, -1.0]);
            assert!(hit.is_some(), "seed {seed}");
        }
    }
}
