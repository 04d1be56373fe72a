//! Camera, head pose, background and the ray caster.
//!
//! Camera frame (RealSense): x right, y down, z forward, millimetres. A pixel (u, v) (integer
//! coordinates are pixel centres, as [`Intrinsics::deproject`] assumes) looks along
//! `d = ((u - ppx) / fx, (v - ppy) / fy, 1)`, so the ray parameter `t` *is* the camera depth z.
//!
//! Per pixel the ray is intersected with
//! - the face height field (mouth frame, [`FaceModel::surface`]): from where the ray enters a
//!   conservative analytic envelope (the skin ellipsoid raised by the largest lip/chin height,
//!   plus the nose's box), sphere tracing with the conservative step `g / (|e_z| + L |e_xy|)`
//!   (`g` = ray height above the surface, `e` = ray direction in the mouth frame, `L` = 3 a
//!   bound on the surface slope away from cliffs), lengthened towards the secant root by at most
//!   1.5 mm, then false position and bisection once the ray is below the surface; so the
//!   nearest hit is found, occlusion (nose, lips over the cavity, the inner wall seen
//!   obliquely) is right to about 0.005 mm, and cliffs (teeth edges, the chin's underside) are
//!   found by bisection;
//! - the spoon (analytic: ellipsoid, paraboloid food mound, box handle);
//! - the background wall, a plane 500-1000 mm behind the mouth centre tilted up to 15 degrees;
//!
//! and the nearest hit wins. Only pixels whose ray can meet the face (the projection of the
//! face's bounding box) are traced against the height field; the others see the spoon or the
//! wall.

use mouthpose_kernel::camera::Intrinsics;
use rand_chacha::ChaCha8Rng;

use super::face::{sym, uni, FaceModel, NO_SURFACE_MM};
use super::spoon::Spoon;
use super::{
    Surface, DEPTH_UNIT_MM, IMAGE_HEIGHT_PX, IMAGE_WIDTH_PX, NOMINAL_FOCAL_PX, NOMINAL_PPX_PX,
    NOMINAL_PPY_PX,
};

type V3 = [f64; 3];

/// Slope bound used for the sphere-tracing step.
const LIPSCHITZ: f64 = 3.0;
/// A ray this close above the surface (mm, along Z) is a hit.
const HIT_EPS_MM: f64 = 0.005;
/// Smallest and largest sphere-tracing steps (in camera depth), mm.
const MIN_STEP_MM: f64 = 0.01;
const MAX_STEP_MM: f64 = 6.0;
/// Step limit per ray.
const MAX_STEPS: usize = 400;
/// Bracket-narrowing steps (at most) once a ray is below the surface.
const BISECTIONS: usize = 30;
/// Bisection stops when the bracket is this narrow (in camera depth), mm.
const BRACKET_MM: f64 = 0.003;
/// How much longer than the safe step a secant step may be, mm.
const SECANT_EXTRA_MM: f64 = 1.5;

/// A drawn camera: the D405 depth stream's intrinsics, varied per unit.
#[derive(Debug, Clone, Copy)]
pub struct Camera {
    /// Width, height in pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
    /// Focal lengths, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point, pixels.
    pub ppx: f64,
    /// Principal point y, pixels.
    pub ppy: f64,
}

impl Camera {
    /// Draws fx within +-1 % of 426.6 px, fy within +-0.2 % of fx, the principal point within
    /// +-3 px of (434.6, 242.0); values are rounded to 0.001 px and to `f32`, exactly what
    /// `intrinsics.json` records.
    pub fn sample(rng: &mut ChaCha8Rng) -> Camera {
        let round = |v: f64| f64::from(((v * 1000.0).round() / 1000.0) as f32);
        let fx = round(NOMINAL_FOCAL_PX * (1.0 + sym(rng, 0.01)));
        Camera {
            width: usize::from(IMAGE_WIDTH_PX),
            height: usize::from(IMAGE_HEIGHT_PX),
            fx,
            fy: round(fx * (1.0 + sym(rng, 0.002))),
            ppx: round(NOMINAL_PPX_PX + sym(rng, 3.0)),
            ppy: round(NOMINAL_PPY_PX + sym(rng, 3.0)),
        }
    }

    /// The kernel's intrinsics for this camera (depth unit 0.1 mm).
    pub fn intrinsics(&self) -> Intrinsics {
        Intrinsics {
            width: self.width as u16,
            height: self.height as u16,
            fx_px: self.fx as f32,
            fy_px: self.fy as f32,
            ppx_px: self.ppx as f32,
            ppy_px: self.ppy as f32,
            depth_unit_mm: DEPTH_UNIT_MM as f32,
        }
    }

    /// Ray direction of pixel (`u`, `v`), with unit z.
    pub fn ray(&self, u: f64, v: f64) -> V3 {
        [(u - self.ppx) / self.fx, (v - self.ppy) / self.fy, 1.0]
    }

    /// Pixel coordinates of a camera-frame point (`None` at or behind the camera).
    pub fn project(&self, p: V3) -> Option<[f64; 2]> {
        (p[2] > 1e-6).then(|| {
            [
                self.fx * p[0] / p[2] + self.ppx,
                self.fy * p[1] / p[2] + self.ppy,
            ]
        })
    }
}

/// The head pose: where the mouth frame sits in the camera frame.
#[derive(Debug, Clone, Copy)]
pub struct Pose {
    /// Columns: the mouth frame's X, Y, Z axes in the camera frame (`R * diag(1, 1, -1)`).
    pub axes: [V3; 3],
    /// The mouth centre (mouth-frame origin) in the camera frame, mm.
    pub centre_mm: V3,
    /// Head yaw, pitch, roll, degrees: `R = Ry(yaw) Rx(pitch) Rz(roll)` about the camera axes.
    pub ypr_deg: V3,
}

/// `Ry(yaw) Rx(pitch) Rz(roll)` (right-handed rotations about the camera's y, x, z axes) as
/// rows.
pub fn head_rotation(ypr_rad: V3) -> [V3; 3] {
    let (sy, cy) = ypr_rad[0].sin_cos();
    let (sp, cp) = ypr_rad[1].sin_cos();
    let (sr, cr) = ypr_rad[2].sin_cos();
    let ry = [[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]];
    let rx = [[1.0, 0.0, 0.0], [0.0, cp, -sp], [0.0, sp, cp]];
    let rz = [[cr, -sr, 0.0], [sr, cr, 0.0], [0.0, 0.0, 1.0]];
    mat_mul(mat_mul(ry, rx), rz)
}

fn mat_mul(a: [V3; 3], b: [V3; 3]) -> [V3; 3] {
    let mut m = [[0.0; 3]; 3];
    for (i, row) in m.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    m
}

fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

impl Pose {
    /// Draws yaw and pitch uniformly within +-`max_tilt_deg` (rejecting pairs whose normal is
    /// more than `max_tilt_deg` from the camera's -z axis), roll within +-`max_tilt_deg`, the
    /// centre depth uniformly in `range_mm`, and the centre's pixel within +-20 % of the image
    /// size around the principal point.
    pub fn sample(
        rng: &mut ChaCha8Rng,
        camera: &Camera,
        max_tilt_deg: f64,
        range_mm: [f64; 2],
    ) -> Pose {
        let max = max_tilt_deg.to_radians();
        let (yaw, pitch) = loop {
            let (y, p) = (sym(rng, max), sym(rng, max));
            if (y.cos() * p.cos()).clamp(-1.0, 1.0).acos() <= max {
                break (y, p);
            }
        };
        let roll = sym(rng, max);
        let z = uni(rng, range_mm[0], range_mm[1]);
        let u = camera.ppx + sym(rng, 0.2 * camera.width as f64);
        let v = camera.ppy + sym(rng, 0.2 * camera.height as f64);
        let d = camera.ray(u, v);
        Pose::new([yaw, pitch, roll], [d[0] * z, d[1] * z, z])
    }

    /// The pose with head rotation `ypr_rad` (see [`head_rotation`]) and mouth centre
    /// `centre_mm` (camera frame).
    pub fn new(ypr_rad: V3, centre_mm: V3) -> Pose {
        let r = head_rotation(ypr_rad);
        let col = |j: usize, s: f64| [r[0][j] * s, r[1][j] * s, r[2][j] * s];
        Pose {
            axes: [col(0, 1.0), col(1, 1.0), col(2, -1.0)],
            centre_mm,
            ypr_deg: [
                ypr_rad[0].to_degrees(),
                ypr_rad[1].to_degrees(),
                ypr_rad[2].to_degrees(),
            ],
        }
    }

    /// The outward mouth normal (mouth Z) in the camera frame, unit.
    pub fn normal(&self) -> V3 {
        self.axes[2]
    }

    /// Mouth-frame point to camera frame, mm.
    pub fn to_camera(&self, q: V3) -> V3 {
        let [x, y, z] = self.axes;
        let c = self.centre_mm;
        [
            c[0] + x[0] * q[0] + y[0] * q[1] + z[0] * q[2],
            c[1] + x[1] * q[0] + y[1] * q[1] + z[1] * q[2],
            c[2] + x[2] * q[0] + y[2] * q[1] + z[2] * q[2],
        ]
    }

    /// Camera-frame direction to the mouth frame.
    pub fn dir_to_mouth(&self, d: V3) -> V3 {
        [
            dot(self.axes[0], d),
            dot(self.axes[1], d),
            dot(self.axes[2], d),
        ]
    }

    /// Camera-frame point to the mouth frame, mm.
    pub fn to_mouth(&self, p: V3) -> V3 {
        let c = self.centre_mm;
        self.dir_to_mouth([p[0] - c[0], p[1] - c[1], p[2] - c[2]])
    }
}

/// The wall behind the person: the plane `n . p = h` (camera frame, mm).
#[derive(Debug, Clone, Copy)]
pub struct Background {
    /// Unit normal (mostly +z).
    pub normal: V3,
    /// Offset, mm.
    pub offset_mm: f64,
    /// How far behind the mouth centre (along the camera z at the centre) the wall is, mm.
    pub behind_mm: f64,
}

impl Background {
    /// A wall 500-1000 mm behind the mouth centre, tilted within +-15 degrees about x and y.
    pub fn sample(rng: &mut ChaCha8Rng, pose: &Pose) -> Background {
        let behind_mm = uni(rng, 500.0, 1000.0);
        let r = head_rotation([
            sym(rng, 15f64.to_radians()),
            sym(rng, 15f64.to_radians()),
            0.0,
        ]);
        let normal = [r[0][2], r[1][2], r[2][2]];
        let c = pose.centre_mm;
        let p = [c[0], c[1], c[2] + behind_mm];
        Background {
            normal,
            offset_mm: dot(normal, p),
            behind_mm,
        }
    }

    fn depth(&self, d: V3) -> Option<f64> {
        let nd = dot(self.normal, d);
        (nd > 1e-9)
            .then(|| self.offset_mm / nd)
            .filter(|&t| t > 0.0)
    }
}

/// The noise-free rendering of a scene.
#[derive(Debug, Clone)]
pub struct Frame {
    /// Image size, pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
    /// True depth per pixel (camera z), mm; 0 where nothing is hit.
    pub z_mm: Vec<f32>,
    /// First surface per pixel.
    pub surface: Vec<Surface>,
    /// For hits inside the opening: how far behind the top/bottom middle of the lip edge the hit
    /// lies (along the mouth normal), mm; 0 elsewhere.
    pub behind_edge_mm: Vec<f32>,
    /// Pixel box traced against the face: `[u0, u1, v0, v1]` (exclusive ends).
    pub face_box_px: [usize; 4],
}

/// The image box that can see the face: the projection of its mouth-frame bounding box.
fn face_box(camera: &Camera, pose: &Pose, face: &FaceModel) -> [usize; 4] {
    let [x0, x1, y0, y1] = face.footprint_mm();
    let [z0, z1] = face.z_range_mm();
    let (mut umin, mut umax, mut vmin, mut vmax) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for x in [x0, x1] {
        for y in [y0, y1] {
            for z in [z0, z1] {
                match camera.project(pose.to_camera([x, y, z])) {
                    Some([u, v]) => {
                        umin = umin.min(u);
                        umax = umax.max(u);
                        vmin = vmin.min(v);
                        vmax = vmax.max(v);
                    }
                    None => return [0, camera.width, 0, camera.height],
                }
            }
        }
    }
    let clamp = |v: f64, n: usize| v.clamp(0.0, n as f64) as usize;
    [
        clamp(umin.floor() - 2.0, camera.width),
        clamp(umax.ceil() + 3.0, camera.width),
        clamp(vmin.floor() - 2.0, camera.height),
        clamp(vmax.ceil() + 3.0, camera.height),
    ]
}

/// Entry of the ray `q0 + t e` into the face's conservative envelope (see
/// [`FaceModel::envelope`]): no face point lies before it; `None` if the ray misses the
/// envelope, hence the face.
fn envelope_entry(face: &FaceModel, q0: V3, e: V3) -> Option<f64> {
    let (axes, cz, nose) = face.envelope();
    let p = [q0[0] / axes[0], q0[1] / axes[1], (q0[2] - cz) / axes[2]];
    let v = [e[0] / axes[0], e[1] / axes[1], e[2] / axes[2]];
    let (a, b, c) = (dot(v, v), 2.0 * dot(p, v), dot(p, p) - 1.0);
    let disc = b * b - 4.0 * a * c;
    let ellipsoid = (disc >= 0.0)
        .then(|| (-b - disc.sqrt()) / (2.0 * a))
        .filter(|&t| t > 0.0);
    // Nose box: slab test on X and Y, and Z below its top.
    let mut t_in = 0.0f64;
    let mut t_out = f64::INFINITY;
    let mut nose_hit = true;
    for (k, (lo, hi)) in [(nose[0], nose[1]), (nose[2], nose[3]), (-1.0e9, nose[4])]
        .into_iter()
        .enumerate()
    {
        if e[k].abs() < 1e-12 {
            if q0[k] < lo || q0[k] > hi {
                nose_hit = false;
            }
            continue;
        }
        let (t0, t1) = ((lo - q0[k]) / e[k], (hi - q0[k]) / e[k]);
        t_in = t_in.max(t0.min(t1));
        t_out = t_out.min(t0.max(t1));
    }
    let nose = (nose_hit && t_in <= t_out && t_out > 0.0).then_some(t_in);
    match (ellipsoid, nose) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    }
}

/// Nearest intersection of the ray `q0 + t e` (mouth frame; `t` = camera depth, mm) with the
/// face height field.
///
/// Starts where the ray enters the face's envelope, then steps by the conservative sphere-
/// tracing step `g / (|e_z| + L |e_xy|)`, or by the secant estimate of the root when that is
/// larger (at most 1.5 mm more, so no feature wider than that is jumped over); once the ray
/// is below the surface, bisection brackets the crossing to 0.003 mm.
pub fn march_face(face: &FaceModel, q0: V3, e: V3) -> Option<f64> {
    if e[2] > -1e-9 {
        return None;
    }
    let [z_lo, _] = face.z_range_mm();
    let t_start = envelope_entry(face, q0, e)?;
    let t_exit = (z_lo - q0[2]) / e[2];
    if t_exit <= t_start {
        return None;
    }
    let denom = -e[2] + LIPSCHITZ * e[0].hypot(e[1]);
    let g = |t: f64| {
        let h = face.surface(q0[0] + t * e[0], q0[1] + t * e[1]).0;
        q0[2] + t * e[2] - h
    };
    let mut t = t_start;
    let mut gt = g(t);
    if gt <= 0.0 {
        return Some(t);
    }
    let mut prev: Option<(f64, f64)> = None;
    for _ in 0..MAX_STEPS {
        if gt < HIT_EPS_MM {
            return Some(t);
        }
        let step = if gt > -NO_SURFACE_MM * 0.5 {
            MAX_STEP_MM
        } else {
            let safe = (gt / denom).clamp(MIN_STEP_MM, MAX_STEP_MM);
            match prev {
                Some((tp, gp)) if gp > gt && gp < -NO_SURFACE_MM * 0.5 => {
                    let secant = 1.02 * gt * (t - tp) / (gp - gt);
                    secant.min(safe + SECANT_EXTRA_MM).max(safe)
                }
                _ => safe,
            }
        };
        let tn = t + step;
        if tn > t_exit {
            return None;
        }
        let gn = g(tn);
        if gn <= 0.0 {
            return Some(refine(&g, (t, gt), (tn, gn)));
        }
        prev = Some((t, gt));
        t = tn;
        gt = gn;
    }
    Some(t)
}

/// Narrows the bracket `lo` (above the surface, `g > 0`) .. `hi` (`g <= 0`) to the crossing:
/// Illinois false position, with a bisection every third step so that cliffs (where `g`
/// jumps) converge too; stops at a bracket of [`BRACKET_MM`] or `|g| < HIT_EPS_MM / 2`.
fn refine(g: &impl Fn(f64) -> f64, lo: (f64, f64), hi: (f64, f64)) -> f64 {
    let (mut lo, mut hi) = (lo, hi);
    let mut side = 0i8;
    for k in 0..BISECTIONS {
        if hi.0 - lo.0 < BRACKET_MM {
            break;
        }
        let t = if k % 3 == 2 || !(lo.1 - hi.1).is_finite() || lo.1 - hi.1 <= 0.0 {
            0.5 * (lo.0 + hi.0)
        } else {
            (hi.0 - hi.1 * (hi.0 - lo.0) / (hi.1 - lo.1)).clamp(lo.0, hi.0)
        };
        let gt = g(t);
        if gt.abs() < 0.5 * HIT_EPS_MM {
            return t;
        }
        if gt > 0.0 {
            lo = (t, gt);
            if side == 1 {
                hi.1 *= 0.5;
            }
            side = 1;
        } else {
            hi = (t, gt);
            if side == -1 {
                lo.1 *= 0.5;
            }
            side = -1;
        }
    }
    0.5 * (lo.0 + hi.0)
}

/// Renders the scene: per pixel the nearest of face, spoon and wall, on `threads` threads
/// (the result does not depend on the number).
pub fn render(
    camera: &Camera,
    pose: &Pose,
    face: &FaceModel,
    spoon: Option<&Spoon>,
    background: &Background,
    threads: usize,
) -> Frame {
    let (w, h) = (camera.width, camera.height);
    let n = w * h;
    let mut frame = Frame {
        width: w,
        height: h,
        z_mm: vec![0.0; n],
        surface: vec![Surface::Nothing; n],
        behind_edge_mm: vec![0.0; n],
        face_box_px: face_box(camera, pose, face),
    };
    let scene = RowScene {
        camera,
        pose,
        face,
        spoon,
        background,
        face_box_px: frame.face_box_px,
    };
    let threads = threads.clamp(1, 16);
    let rows_per_chunk = h.div_ceil(4 * threads).max(1);
    let chunk = rows_per_chunk * w;
    let jobs: Vec<RowJob<'_>> = frame
        .z_mm
        .chunks_mut(chunk)
        .zip(frame.surface.chunks_mut(chunk))
        .zip(frame.behind_edge_mm.chunks_mut(chunk))
        .enumerate()
        .map(|(k, ((z_mm, surface), behind_edge_mm))| RowJob {
            v0: k * rows_per_chunk,
            z_mm,
            surface,
            behind_edge_mm,
        })
        .collect();
    if threads == 1 {
        for job in jobs {
            scene.rows(job);
        }
    } else {
        let queue = std::sync::Mutex::new(jobs);
        std::thread::scope(|scope| {
            for _ in 0..threads {
                scope.spawn(|| loop {
                    let job = queue
                        .lock()
                        .expect("no panics while holding the lock")
                        .pop();
                    let Some(job) = job else { break };
                    scene.rows(job);
                });
            }
        });
    }
    frame
}

/// A band of rows to render: its first row and its slices of the frame's buffers.
struct RowJob<'a> {
    v0: usize,
    z_mm: &'a mut [f32],
    surface: &'a mut [Surface],
    behind_edge_mm: &'a mut [f32],
}

/// What a rendering thread needs.
struct RowScene<'a> {
    camera: &'a Camera,
    pose: &'a Pose,
    face: &'a FaceModel,
    spoon: Option<&'a Spoon>,
    background: &'a Background,
    face_box_px: [usize; 4],
}

impl RowScene<'_> {
    /// Renders the rows of `job` into its row-major buffers.
    fn rows(&self, job: RowJob<'_>) {
        let RowJob {
            v0,
            z_mm,
            surface,
            behind_edge_mm,
        } = job;
        let w = self.camera.width;
        let [u0, u1, bv0, bv1] = self.face_box_px;
        let q0 = self.pose.to_mouth([0.0; 3]);
        let edge_mid = self.face.edge_mid_z_mm();
        for (k, ((z_out, s_out), b_out)) in z_mm
            .iter_mut()
            .zip(surface.iter_mut())
            .zip(behind_edge_mm.iter_mut())
            .enumerate()
        {
            let (u, v) = (k % w, v0 + k / w);
            let d = self.camera.ray(u as f64, v as f64);
            let e = self.pose.dir_to_mouth(d);
            let mut best: Option<(f64, Surface)> =
                self.background.depth(d).map(|t| (t, Surface::Background));
            let mut behind = 0.0;
            if (u0..u1).contains(&u) && (bv0..bv1).contains(&v) {
                if let Some(t) = march_face(self.face, q0, e) {
                    if best.is_none_or(|b| t < b.0) {
                        let q = [q0[0] + t * e[0], q0[1] + t * e[1], q0[2] + t * e[2]];
                        let hit = self.face.surface(q[0], q[1]).1;
                        if hit.is_interior() {
                            behind = edge_mid - q[2];
                        }
                        best = Some((t, hit));
                    }
                }
            }
            if let Some(hit) = self.spoon.and_then(|s| s.intersect(q0, e)) {
                if best.is_none_or(|b| hit.0 < b.0) {
                    best = Some(hit);
                    behind = 0.0;
                }
            }
            if let Some((t, hit)) = best {
                *z_out = t as f32;
                *s_out = hit;
                *b_out = behind as f32;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_follows_yaw_and_pitch() {
        let pose = Pose::new([0.0, 0.0, 0.3], [0.0, 0.0, 300.0]);
        let n = pose.normal();
        assert!(
            (n[2] + 1.0).abs() < 1e-12,
            "roll keeps the normal on -z: {n:?}"
        );
        let pose = Pose::new([0.2, -0.1, 0.0], [0.0, 0.0, 300.0]);
        let n = pose.normal();
        let expected = [
            -(0.2f64.sin()) * 0.1f64.cos(),
            (-0.1f64).sin(),
            -(0.2f64.cos()) * 0.1f64.cos(),
        ];
        for k in 0..3 {
            assert!((n[k] - expected[k]).abs() < 1e-12);
        }
    }

    #[test]
    fn mouth_and_camera_frames_round_trip() {
        let pose = Pose::new([0.3, -0.2, 0.5], [10.0, -5.0, 280.0]);
        let q = [3.0, -7.0, 2.0];
        let back = pose.to_mouth(pose.to_camera(q));
        for k in 0..3 {
            assert!((back[k] - q[k]).abs() < 1e-9);
        }
        // At zero pose mouth X is camera +x, Y is +y, Z is -z.
        let pose = Pose::new([0.0; 3], [0.0, 0.0, 300.0]);
        assert_eq!(pose.to_camera([1.0, 2.0, 3.0]), [1.0, 2.0, 297.0]);
    }
}
