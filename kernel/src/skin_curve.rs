//! The skin ring's curved tangent at the mouth centre, from the ring's moments.
//!
//! The robust mode corrects its posture by this slope (`robust::skin_check`);
//! `docs/DEVELOPING.md` ("What the fifteenth session learned") has why it is built this way
//! and what it gains.
//!
//! The ring's plane leans from the face's normal at the mouth, because a face curves back
//! faster below the mouth than above it; the robust mode takes out the *average* lean with a
//! face prior. A height field fitted to the ring in the estimate's own frame (u along the
//! corner axis, v across it, w along the normal, origin at the centre),
//! `w = a + b u + c v + d u² + e u v + f v² + g v³`, has a slope `(b, c)` at the centre that
//! says how far *this* face leans beyond that average.
//!
//! That frame is only known once the lips are fitted, after the ring has streamed past. The
//! model is a polynomial, so its least-squares normal equations in any frame are sums of
//! polynomials of degree <= 6 in the points: the ring is reduced on the fly to its moments of
//! degree <= 6 in camera coordinates ([`MONOMIALS`] sums), and [`CurveMoments::slope_at`]
//! turns them into the normal equations of a given frame (products of linear forms
//! contracted with the moments) and solves them.
//!
//! # Numerics
//! Points are taken relative to an origin near the mouth ([`CurveMoments::reset`]: the
//! ring's own origin) and scaled by [`SCALE_MM`], so that the sums of sixth powers of a few
//! thousand points stay O(10⁴) in `f32`; points beyond [`REACH_MM`] of the origin on any axis
//! (background, a leak's strip) are counted and left out, since one of them would swamp the
//! sixth powers. The solve is a Gaussian elimination whose pivots must stay above
//! [`MIN_PIVOT`] of their diagonal, else there is no slope (a ring on one side of the centre,
//! a strip). Checked in numpy on 2,870 estimates: within 0.00014° of a direct `f64` fit
//! (median), 0.21° at worst.
//!
//! # Memory and time
//! [`MONOMIALS`] `f32` sums, the origin and three counts: 364 bytes. Per point taken (every
//! [`POINT_STRIDE`]-th within reach): 18 multiplications for the powers, then 168
//! multiplications and 84 additions (each monomial from its parent, 83 multiplications
//! through a table and a buffer of values, cost the M4F 0.19 M more per frame: more loads
//! and stores). Per
//! [`CurveMoments::slope_at`]: 35 sums, each a product of at most six linear forms expanded
//! by the multinomial theorem (1,586 terms in all; term by term, as the fifteenth session
//! did, they had 10,253: about 1.06 M instructions per frame on the M4F, now about 0.22 M),
//! and a 7 x 7 elimination in place; no iteration, a few hundred bytes of stack.

use crate::geom::{dot, is_finite3, Frame};

/// Highest degree of the moments: twice the model's (cubic) degree.
pub const MAX_DEGREE: usize = 6;
/// Monomials `x^a y^b z^c` with `a + b + c <= 6`: `C(9, 3)`.
pub const MONOMIALS: usize = 84;
/// Coordinates are divided by this before their powers are taken, mm.
pub const SCALE_MM: f32 = 32.0;
/// Points farther than this from the origin on any axis are left out, mm: the ring round a
/// 60 mm wide mouth reaches about 40 mm from its centre.
pub const REACH_MM: f32 = 64.0;
/// Every this many-th ring point within reach is taken into the moments. The ring has
/// 1,000-5,000 points for 7 unknowns; the turn's means with every point, every second and
/// every third agree within 0.005° in the prototype (`scripts/diag/ring_quadric.py`) and
/// every point against every third within 0.008° in the kernel (3,420 scenes of 18 sets,
/// fifteenth session), and each point taken costs the M4F about 1,900 instructions.
pub const POINT_STRIDE: u32 = 3;
/// Fewest points a slope is fitted to (7 unknowns).
pub const MIN_POINTS: u32 = 30;
/// Smallest elimination pivot, relative to its diagonal entry.
pub const MIN_PIVOT: f32 = 1.0e-6;

/// Unknowns of the height field: 1, u, v, u², u v, v², v³.
const TERMS: usize = 7;
/// The powers of `u` and `v` in each term.
const POWERS: [[usize; 2]; TERMS] = [[0, 0], [1, 0], [0, 1], [2, 0], [1, 1], [0, 2], [0, 3]];

/// Position of `x^a y^b z^c` among the moments: by degree, then `a`, then `b` ascending.
const fn index(a: usize, b: usize, c: usize) -> usize {
    let d = a + b + c;
    // Monomials of lower degree, then those of degree d with a smaller `a`, then `b`.
    d * (d + 1) * (d + 2) / 6 + a * (2 * d + 3 - a) / 2 + b
}

/// The ring's moments of degree <= [`MAX_DEGREE`] for one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct CurveMoments {
    origin_mm: Option<[f32; 3]>,
    sums: [f32; MONOMIALS],
    count: u32,
    within_reach: u32,
    left_out: u32,
}

impl Default for CurveMoments {
    fn default() -> Self {
        Self::new()
    }
}

impl CurveMoments {
    /// No origin, no points.
    pub const fn new() -> Self {
        CurveMoments {
            origin_mm: None,
            sums: [0.0; MONOMIALS],
            count: 0,
            within_reach: 0,
            left_out: 0,
        }
    }

    /// Starts over about `origin_mm` (a point within a few mm of the mouth, camera frame),
    /// if it is finite.
    pub fn reset(&mut self, origin_mm: [f32; 3]) {
        *self = Self::new();
        if is_finite3(origin_mm) {
            self.origin_mm = Some(origin_mm);
        }
    }

    /// The origin the moments are taken about, mm.
    pub fn origin_mm(&self) -> Option<[f32; 3]> {
        self.origin_mm
    }

    /// Points accumulated: every [`POINT_STRIDE`]-th of those within reach.
    pub fn count(&self) -> u32 {
        self.count
    }

    /// Points left out: not finite, or beyond [`REACH_MM`] of the origin.
    pub fn left_out(&self) -> u32 {
        self.left_out
    }

    /// Adds a ring point (camera frame, mm). Without an origin yet, a finite point becomes it
    /// (as in [`crate::skin::SkinRing::push`]). Not inlined: one copy of the 84 sums' code.
    #[inline(never)]
    pub fn push(&mut self, p_mm: [f32; 3]) {
        if self.origin_mm.is_none() && is_finite3(p_mm) {
            self.origin_mm = Some(p_mm);
        }
        let Some(o) = self.origin_mm else {
            self.left_out = self.left_out.saturating_add(1);
            return;
        };
        let d = [p_mm[0] - o[0], p_mm[1] - o[1], p_mm[2] - o[2]];
        // `!(x <= R)` also catches NaN.
        if !is_finite3(p_mm) || d.iter().any(|v| !(libm::fabsf(*v) <= REACH_MM)) {
            self.left_out = self.left_out.saturating_add(1);
            return;
        }
        self.within_reach = self.within_reach.saturating_add(1);
        if (self.within_reach - 1) % POINT_STRIDE != 0 {
            return;
        }
        let mut pow = [[1.0f32; MAX_DEGREE + 1]; 3];
        for (axis, p) in pow.iter_mut().enumerate() {
            let s = d[axis] / SCALE_MM;
            for k in 1..=MAX_DEGREE {
                p[k] = p[k - 1] * s;
            }
        }
        let mut sums = self.sums.iter_mut();
        for d in 0..=MAX_DEGREE {
            for (a, x) in pow[0].iter().enumerate().take(d + 1) {
                for (y, z) in pow[1].iter().zip(pow[2][..=d - a].iter().rev()) {
                    if let Some(sum) = sums.next() {
                        *sum += x * y * z;
                    }
                }
            }
        }
        self.count = self.count.saturating_add(1);
    }

    /// The slope `(b, c)` (dimensionless, `dw/du` and `dw/dv`) at `frame`'s origin of the height
    /// field `w = a + b u + c v + d u² + e u v + f v² + g v³` fitted to the ring in `frame`'s
    /// axes (`u` along `x`, `v` along `y`, `w` along `z`); `None` with fewer than
    /// [`MIN_POINTS`] points, for a normal matrix that is not positive definite enough (a
    /// ring that does not go round the centre), or a non-finite result.
    #[inline(never)]
    pub fn slope_at(&self, frame: &Frame) -> Option<[f32; 2]> {
        let o = self.origin_mm?;
        if self.count < MIN_POINTS {
            return None;
        }
        // In scaled coordinates d: u = x·(o + S d - c) / S = x·d + x·(o - c) / S.
        let t = [
            (o[0] - frame.origin_mm[0]) / SCALE_MM,
            (o[1] - frame.origin_mm[1]) / SCALE_MM,
            (o[2] - frame.origin_mm[2]) / SCALE_MM,
        ];
        let pw = form_powers(frame, t);
        let mut g = [[0.0f32; TERMS]; TERMS];
        let mut h = [0.0f32; TERMS];
        for (i, &[pi, qi]) in POWERS.iter().enumerate() {
            for (j, &[pj, qj]) in POWERS.iter().enumerate().take(i + 1) {
                g[i][j] = self.sum_of(&pw, [pi + pj, qi + qj, 0]);
            }
            h[i] = self.sum_of(&pw, [pi, qi, 1]);
        }
        solve_spd(&mut g, &mut h)?;
        (h[1].is_finite() && h[2].is_finite()).then_some([h[1], h[2]])
    }

    /// Sum over the points of `u^p v^q w^r` for `powers` `[p, q, r]` (`p + q + r` at most
    /// [`MAX_DEGREE`], `r` at most 1: the normal equations need no more), with `u`, `v`, `w`
    /// the linear forms whose coefficients' powers are `pw` ([`Powers`]): `u^p` and `v^q`
    /// expanded by the multinomial theorem ([`expand`]: `C(n + 3, 3)` terms for the n-th
    /// power, 84 at most, where a term-by-term expansion has 4^n), each product of their terms
    /// times `w`'s four, contracted with the moments. 1,586 terms for the 35 sums of a slope
    /// (10,253 term by term). No coefficient array: a few words of stack.
    #[inline(never)]
    fn sum_of(&self, pw: &Powers, powers: [usize; 3]) -> f32 {
        let [p, q, r] = powers;
        debug_assert!(r <= 1, "w^{r}: only its powers 0 and 1 are expanded");
        let w = &pw[2];
        let at = |e: [usize; 3]| self.sums[index(e[0], e[1], e[2])];
        let mut total = 0.0f32;
        expand(&pw[0], p, &mut |eu, cu| {
            expand(&pw[1], q, &mut |ev, cv| {
                // w^0 = 1 (the constant's term alone, `pw[2][3][0]` = 1); w^1 = l_x x + l_y y
                // + l_z z + l_0 (`pw[2][k][1]` = l_k).
                let base = [eu[0] + ev[0], eu[1] + ev[1], eu[2] + ev[2]];
                let mut s = 0.0f32;
                for k in if r > 0 { 0..4 } else { 3..4 } {
                    let mut e = base;
                    if k < 3 {
                        e[k] += 1;
                    }
                    s += w[k][r] * at(e);
                }
                total += cu * cv * s;
            });
        });
        total
    }
}

/// Powers 0 to [`MAX_DEGREE`] of each coefficient (x, y, z, constant) of the three linear
/// forms `u`, `v`, `w`, each divided by its factorial: `[form][coefficient][k]` = `l^k / k!`.
type Powers = [[[f32; MAX_DEGREE + 1]; 4]; 3];

/// The [`Powers`] of the forms `u = x·d + x·t`, `v`, `w` (`frame`'s axes `x`, `y`, `z`) in the
/// scaled coordinates `d`, for the scaled offset `t` of the moments' origin from `frame`'s.
fn form_powers(frame: &Frame, t: [f32; 3]) -> Powers {
    let mut pw: Powers = [[[1.0; MAX_DEGREE + 1]; 4]; 3];
    for (form, axis) in pw.iter_mut().zip([frame.x, frame.y, frame.z]) {
        let l = [axis[0], axis[1], axis[2], dot(axis, t)];
        for (p, lc) in form.iter_mut().zip(l) {
            for k in 1..=MAX_DEGREE {
                p[k] = p[k - 1] * lc / k as f32;
            }
        }
    }
    pw
}

/// `k!` for `k` up to [`MAX_DEGREE`], exact in `f32`.
const FACTORIAL: [f32; MAX_DEGREE + 1] = [1.0, 1.0, 2.0, 6.0, 24.0, 120.0, 720.0];

/// The terms of `(l_x x + l_y y + l_z z + l_0)^n` (`n` at most [`MAX_DEGREE`]) for the linear
/// form whose scaled coefficients' powers are `pw` (`pw[coefficient][k] = l^k / k!`):
/// `f([a, b, c], coef)` for each `a + b + c + e = n`, with `coef = n! / (a! b! c! e!) l_x^a
/// l_y^b l_z^c l_0^e`, the coefficient of `x^a y^b z^c`. One copy for the three forms (a
/// `dyn` callback: flash is short, and a call per term costs little next to the
/// term-by-term expansion it replaced).
#[inline(never)]
fn expand(pw: &[[f32; MAX_DEGREE + 1]; 4], n: usize, f: &mut dyn FnMut([usize; 3], f32)) {
    let n = n.min(MAX_DEGREE);
    let whole = FACTORIAL[n];
    for (a, xa) in pw[0][..=n].iter().enumerate() {
        let rest = n - a;
        for (b, yb) in pw[1][..=rest].iter().enumerate() {
            let left = rest - b;
            let cab = whole * xa * yb;
            // `c` runs up while the constant's power `e = left - c` runs down.
            for (c, (zc, le)) in pw[2][..=left]
                .iter()
                .zip(pw[3][..=left].iter().rev())
                .enumerate()
            {
                f([a, b, c], cab * zc * le);
            }
        }
    }
}

/// Solves `g x = h` in place for a symmetric positive definite `g` given by its lower
/// triangle (Gaussian elimination without pivoting, which such a matrix does not need): `h`
/// becomes `x`. `None` when a pivot falls below [`MIN_PIVOT`] of its diagonal entry (the
/// matrix is not positive definite enough: a ring that does not go round the centre). In
/// place, so that no copy of the system sits on the stack.
#[inline(never)]
fn solve_spd(g: &mut [[f32; TERMS]; TERMS], h: &mut [f32; TERMS]) -> Option<()> {
    let mut diagonal = [0.0f32; TERMS];
    for i in 0..TERMS {
        diagonal[i] = g[i][i];
        for j in i + 1..TERMS {
            g[i][j] = g[j][i];
        }
    }
    for c in 0..TERMS {
        let pivot = g[c][c];
        if !(pivot > MIN_PIVOT * diagonal[c]) {
            return None;
        }
        let (row, hc) = (g[c], h[c]);
        for r in c + 1..TERMS {
            let k = g[r][c] / pivot;
            for (x, y) in g[r].iter_mut().zip(row.iter()).skip(c) {
                *x -= k * y;
            }
            h[r] -= k * hc;
        }
    }
    for i in (0..TERMS).rev() {
        let mut s = h[i];
        for k in i + 1..TERMS {
            s -= g[i][k] * h[k];
        }
        h[i] = s / g[i][i];
    }
    Some(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Monomials of degree at most `d`.
    const fn up_to_degree(d: usize) -> usize {
        (d + 1) * (d + 2) * (d + 3) / 6
    }

    /// Calls `f(i, [a, b, c])` for each monomial `x^a y^b z^c` of degree at most `max_degree`,
    /// by degree, then `a`, then `b` ascending (the order `CurveMoments::push` accumulates them
    /// in); `i` is its position.
    fn for_each_monomial(max_degree: usize, mut f: impl FnMut(usize, [usize; 3])) {
        let mut i = 0;
        for d in 0..=max_degree {
            for a in 0..=d {
                for b in 0..=d - a {
                    f(i, [a, b, d - a - b]);
                    i += 1;
                }
            }
        }
    }

    #[test]
    fn the_moments_take_the_documented_memory() {
        assert_eq!(core::mem::size_of::<CurveMoments>(), 364);
    }

    #[test]
    fn each_moment_is_the_sum_of_its_monomial_over_the_points() {
        let (_, pts, origin, m) = noisy_turned_ring();
        let scaled: Vec<[f64; 3]> = pts
            .iter()
            .step_by(POINT_STRIDE as usize)
            .map(|p| core::array::from_fn(|k| f64::from(p[k] - origin[k]) / f64::from(SCALE_MM)))
            .collect();
        for_each_monomial(MAX_DEGREE, |i, [a, b, c]| {
            let term =
                |d: &[f64; 3]| d[0].powi(a as i32) * d[1].powi(b as i32) * d[2].powi(c as i32);
            let direct: f64 = scaled.iter().map(term).sum();
            let scale: f64 = scaled.iter().map(|d| term(d).abs()).sum();
            let got = f64::from(m.sums[i]);
            assert!(
                (got - direct).abs() <= 1e-5 * scale.max(1.0),
                "x^{a} y^{b} z^{c}: {got} against {direct}"
            );
        });
    }

    #[test]
    fn the_moments_are_indexed_as_they_are_listed() {
        assert_eq!(up_to_degree(MAX_DEGREE), MONOMIALS);
        let mut seen = 0;
        for_each_monomial(MAX_DEGREE, |i, [a, b, c]| {
            assert_eq!(index(a, b, c), i, "{a} {b} {c}");
            assert_eq!(i, seen);
            seen += 1;
        });
        assert_eq!(seen, MONOMIALS);
    }

    /// A frame turned by yaw, pitch and roll (radians) with its origin at `c`.
    fn frame(c: [f32; 3], ypr: [f32; 3]) -> Frame {
        let (sy, cy) = libm::sincosf(ypr[0]);
        let (sp, cp) = libm::sincosf(ypr[1]);
        let (sr, cr) = libm::sincosf(ypr[2]);
        // R = Ry Rx Rz; the columns are the axes.
        let r = [
            [cy * cr + sy * sp * sr, -cy * sr + sy * sp * cr, sy * cp],
            [cp * sr, cp * cr, -sp],
            [-sy * cr + cy * sp * sr, sy * sr + cy * sp * cr, cy * cp],
        ];
        Frame {
            origin_mm: c,
            x: [r[0][0], r[1][0], r[2][0]],
            y: [r[0][1], r[1][1], r[2][1]],
            z: [r[0][2], r[1][2], r[2][2]],
        }
    }

    /// The height field's coefficients `a, b, c, d, e, f, g`.
    const SURFACE: [f64; 7] = [0.4, 0.05, -0.08, 0.004, 0.001, 0.006, 0.0001];

    fn height(u: f64, v: f64, noise: f64) -> f64 {
        let k = SURFACE;
        k[0] + k[1] * u
            + k[2] * v
            + k[3] * u * u
            + k[4] * u * v
            + k[5] * v * v
            + k[6] * v * v * v
            + noise
    }

    /// Ring points 20-35 mm round the frame's origin on the height field, with `noise_mm` of
    /// deterministic pseudo-noise; local coordinates and the camera-frame points.
    fn ring(f: &Frame, noise_mm: f64) -> (Vec<[f64; 3]>, Vec<[f32; 3]>) {
        let mut state = 12345u32;
        let mut rnd = || {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (state >> 8) as f64 / (1u32 << 24) as f64 - 0.5
        };
        let (mut local, mut cam) = (Vec::new(), Vec::new());
        for i in 0..1500 {
            let phi = i as f64 * 0.0419;
            let r = 20.0 + 15.0 * (i % 7) as f64 / 6.0;
            let (u, v) = (r * phi.cos(), 0.6 * r * phi.sin());
            let w = height(u, v, noise_mm * rnd());
            local.push([u, v, w]);
            cam.push(f.to_camera([u as f32, v as f32, w as f32]));
        }
        (local, cam)
    }

    fn moments_of(points: &[[f32; 3]], origin: [f32; 3]) -> CurveMoments {
        let mut m = CurveMoments::new();
        m.reset(origin);
        for p in points {
            m.push(*p);
        }
        m
    }

    /// A noisy ring in a turned frame, and its moments about an origin a few mm off the
    /// frame's (as the ring's own origin is).
    fn noisy_turned_ring() -> (Frame, Vec<[f32; 3]>, [f32; 3], CurveMoments) {
        let f = frame([12.0, -25.0, 310.0], [0.5, -0.4, 0.3]);
        let (_, pts) = ring(&f, 0.3);
        let origin = [19.0f32, -21.0, 304.0];
        let m = moments_of(&pts, origin);
        (f, pts, origin, m)
    }

    #[test]
    fn each_sum_in_a_turned_frame_is_the_direct_sum_over_the_points() {
        let (f, pts, origin, m) = noisy_turned_ring();
        let s = f64::from(SCALE_MM);
        let t = core::array::from_fn(|k| (origin[k] - f.origin_mm[k]) / SCALE_MM);
        let pw = form_powers(&f, t);
        // The points the moments took, in the frame's scaled u, v, w.
        let local: Vec<[f64; 3]> = pts
            .iter()
            .step_by(POINT_STRIDE as usize)
            .map(|p| {
                let d: [f64; 3] = core::array::from_fn(|k| f64::from(p[k] - f.origin_mm[k]));
                let on = |a: [f32; 3]| (0..3).map(|k| f64::from(a[k]) * d[k]).sum::<f64>() / s;
                [on(f.x), on(f.y), on(f.z)]
            })
            .collect();
        assert_eq!(local.len() as u32, m.count());
        let mut checked = 0;
        for p in 0..=MAX_DEGREE {
            for q in 0..=MAX_DEGREE - p {
                // The normal equations take `w` to the power 0 or 1 only.
                for r in 0..=(MAX_DEGREE - p - q).min(1) {
                    let term = |l: &[f64; 3]| {
                        l[0].powi(p as i32) * l[1].powi(q as i32) * l[2].powi(r as i32)
                    };
                    let direct: f64 = local.iter().map(term).sum();
                    let scale: f64 = local.iter().map(|l| term(l).abs()).sum();
                    let got = f64::from(m.sum_of(&pw, [p, q, r]));
                    assert!(
                        (got - direct).abs() <= 1e-4 * scale.max(1.0),
                        "u^{p} v^{q} w^{r}: {got} against {direct} (scale {scale})"
                    );
                    checked += 1;
                }
            }
        }
        // 28 sums with `p + q <= 6` and `r = 0`, 21 with `p + q <= 5` and `r = 1`.
        assert_eq!(checked, 49);
    }

    #[test]
    fn an_exact_cubic_surface_gives_its_slope_in_a_turned_frame() {
        let f = frame([12.0, -25.0, 310.0], [0.5, -0.4, 0.3]);
        let (_, pts) = ring(&f, 0.0);
        // The moments' origin a few mm off the centre, as the ring's origin is.
        let m = moments_of(&pts, [19.0, -21.0, 304.0]);
        assert_eq!(m.count(), 1500 / POINT_STRIDE);
        let s = m.slope_at(&f).expect("a slope");
        assert!(
            (s[0] - 0.05).abs() < 2e-4 && (s[1] + 0.08).abs() < 2e-4,
            "{s:?}"
        );
    }

    /// Least squares in `f64` on the local coordinates, by normal equations (Gaussian
    /// elimination with partial pivoting): the reference for the moments' slope.
    fn direct_slope(local: &[[f64; 3]]) -> [f64; 2] {
        let mut a = [[0.0f64; 8]; 7];
        for p in local {
            let (u, v) = (p[0], p[1]);
            let phi = [1.0, u, v, u * u, u * v, v * v, v * v * v];
            for i in 0..7 {
                for j in 0..7 {
                    a[i][j] += phi[i] * phi[j];
                }
                a[i][7] += phi[i] * p[2];
            }
        }
        for c in 0..7 {
            let piv = (c..7)
                .max_by(|&x, &y| a[x][c].abs().total_cmp(&a[y][c].abs()))
                .unwrap();
            a.swap(c, piv);
            for r in 0..7 {
                if r != c {
                    let k = a[r][c] / a[c][c];
                    for j in c..8 {
                        a[r][j] -= k * a[c][j];
                    }
                }
            }
        }
        [a[1][7] / a[1][1], a[2][7] / a[2][2]]
    }

    #[test]
    fn the_slope_from_f32_moments_matches_a_direct_f64_fit_on_noisy_points() {
        for (k, ypr) in [[0.0, 0.0, 0.0], [0.6, 0.3, -0.5], [-0.5, -0.6, 0.6]]
            .iter()
            .enumerate()
        {
            let f = frame(
                [-40.0 + 30.0 * k as f32, 10.0, 250.0 + 40.0 * k as f32],
                *ypr,
            );
            let (local, pts) = ring(&f, 0.8);
            let m = moments_of(&pts, f.to_camera([4.0, -6.0, -3.0]));
            let s = m.slope_at(&f).expect("a slope");
            // The same points as the moments: every POINT_STRIDE-th.
            let taken: Vec<[f64; 3]> = local
                .iter()
                .step_by(POINT_STRIDE as usize)
                .copied()
                .collect();
            let want = direct_slope(&taken);
            for i in 0..2 {
                // 1e-4 in slope is 0.006°.
                assert!(
                    (s[i] as f64 - want[i]).abs() < 1e-4,
                    "{ypr:?}: {s:?} vs {want:?}"
                );
            }
        }
    }

    #[test]
    fn a_strip_or_too_few_points_have_no_slope() {
        let f = frame([0.0, 0.0, 300.0], [0.2, 0.1, 0.0]);
        let strip: Vec<[f32; 3]> = (0..200)
            .map(|i| f.to_camera([-30.0 + 0.3 * i as f32, 12.0, 0.5]))
            .collect();
        assert_eq!(moments_of(&strip, f.origin_mm).slope_at(&f), None);
        let (_, pts) = ring(&f, 0.0);
        let few = moments_of(&pts[..(MIN_POINTS as usize - 1)], f.origin_mm);
        assert_eq!(few.slope_at(&f), None);
        assert_eq!(CurveMoments::new().slope_at(&f), None);
    }

    #[test]
    fn far_and_non_finite_points_are_counted_and_left_out() {
        let f = frame([5.0, 5.0, 280.0], [0.3, -0.2, 0.1]);
        let (_, pts) = ring(&f, 0.3);
        let clean = moments_of(&pts, f.origin_mm);
        let mut dirty = moments_of(&pts, f.origin_mm);
        for p in [
            [f32::NAN, 0.0, 280.0],
            [5.0, 5.0, f32::INFINITY],
            [5.0, 5.0, 280.0 + REACH_MM + 1.0],
            [5.0, 900.0, 1200.0],
        ] {
            dirty.push(p);
        }
        assert_eq!(dirty.left_out(), 4);
        assert_eq!(dirty.count(), clean.count());
        assert_eq!(dirty.slope_at(&f), clean.slope_at(&f));
        // Without an origin the first finite point becomes it.
        let mut first = CurveMoments::new();
        first.push([f32::NAN, 0.0, 300.0]);
        first.push([1.0, 2.0, 300.0]);
        assert_eq!(first.origin_mm(), Some([1.0, 2.0, 300.0]));
        assert_eq!((first.count(), first.left_out()), (1, 1));
    }
}
