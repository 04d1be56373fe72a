//! Every tolerance the property suites use, in one table, each with the reason for its value.
//!
//! Conventions: `_MM` is an absolute tolerance in millimetres, `_RAD` in radians, `_REL` is
//! relative to the reference value's magnitude, `_VOXELS` is in voxel-edge units.
//!
//! `f32` has a 24-bit mantissa (`f32::EPSILON` = 1.19e-7). At 256-512 mm one ulp is
//! 2^-15 = 3.05e-5 mm, so one correctly rounded operation there errs by <= 1.53e-5 mm. The
//! reference always receives the exact `f64` images of the kernel's `f32` inputs, so input
//! rounding never counts against a tolerance; only the kernel's arithmetic does.

/// Half-width of the band around voxel faces (in voxel units, on the `f64` fractional index)
/// from which generated points are removed before comparing voxel sets.
///
/// The kernel computes `floor((p - anchor) / v)` in `f32`: the anchor `min_bound - v/2` and
/// the subtraction each round by <= 1.53e-5 mm (<= 3.1e-5 voxels at v = 0.5 mm), and the
/// quotient (<= 1000 voxels) by <= 3.1e-5 voxels: <= 1e-4 voxels in all. A point nearer than
/// that to a face may legitimately land on the other side in `f32`. The band is 10x that bound
/// and removes ~0.6 % of the points; outside it the voxel sets must be equal exactly.
pub const VOXEL_BOUNDARY_BAND_VOXELS: f64 = 1e-3;

/// Fixed part of the centroid tolerance, mm.
///
/// The kernel sums the points' offsets from the voxel corner in `f32` and adds the mean back
/// to the same corner (recomputed identically, so the corner's own rounding cancels, and
/// `p - corner` is exact by Sterbenz's lemma). What is left besides the running sum (next
/// constant) is the mean's scaling (~4e-7 mm) and the final `corner + mean` (<= 1.53e-5 mm):
/// 1e-4 mm is a 5x margin.
pub const VOXEL_CENTROID_MM: f64 = 1e-4;

/// Per-point part of the centroid tolerance, in units of `count * voxel_mm * f32::EPSILON`.
///
/// A running `f32` sum of `k` offsets below `v` errs by <= `k` half-ulps of a partial sum
/// below `k v`, i.e. <= `k^2 v eps / 2`, which is `k v eps / 2` on the mean. The factor 2
/// is a 4x margin over that worst case.
pub const VOXEL_CENTROID_PER_POINT: f64 = 2.0;

/// The centroid tolerance for a voxel of `count` points and edge `voxel_mm`:
/// [`VOXEL_CENTROID_MM`] `+` [`VOXEL_CENTROID_PER_POINT`] `* count * voxel_mm * f32::EPSILON`.
pub fn voxel_centroid_mm(count: usize, voxel_mm: f64) -> f64 {
    VOXEL_CENTROID_MM + VOXEL_CENTROID_PER_POINT * count as f64 * voxel_mm * f64::from(f32::EPSILON)
}

/// Relative tolerance of a deprojected coordinate.
///
/// The kernel evaluates `z = d * unit`, `u - ppx`, `z * (u - ppx)` and `/ fx` in `f32`: four
/// roundings of <= eps/2 = 6e-8 each, so <= 2.4e-7 relative; 1e-6 is a 4x margin and still
/// only 1e-4 mm at 100 mm lateral offset.
pub const DEPROJECT_REL: f64 = 1e-6;

/// Absolute floor of the deprojection tolerance, mm: coordinates at the principal point are
/// exactly 0 in both implementations; the floor only absorbs subnormal noise.
pub const DEPROJECT_MM: f64 = 1e-12;

/// Davis-Kahan factor for plane normals, in units of `f32::EPSILON`.
///
/// The kernel forms the centred covariance in `f32` and solves a 3x3 symmetric eigenproblem
/// in `f32`; both perturb the matrix by `E` with `|E| ~ k eps lambda_max` (k: a few roundings
/// per entry and per Jacobi sweep). By the Davis-Kahan sin-theta theorem the normal then turns
/// by at most `|E| / gap`, `gap` = the distance of the smallest eigenvalue from the next. The
/// bound used is `PLANE_NORMAL_EPS * eps * lambda_max / gap` rad, i.e. k = 64, a generous
/// count that is still below 1e-5 rad for a well-spread patch (gap ~ lambda_max).
pub const PLANE_NORMAL_EPS: f64 = 64.0;

/// Fixed floor of the plane-normal tolerance, rad: the kernel returns a unit vector rounded to
/// `f32` (<= eps/2 per component), so agreement better than ~1e-7 rad cannot be expected.
pub const PLANE_NORMAL_FLOOR_RAD: f64 = 4.0 * f32::EPSILON as f64;

/// The plane-normal tolerance, rad, for covariance eigenvalues `l_max` and `gap` (see
/// [`PLANE_NORMAL_EPS`]).
pub fn plane_normal_rad(l_max: f64, gap: f64) -> f64 {
    PLANE_NORMAL_FLOOR_RAD + PLANE_NORMAL_EPS * f64::from(f32::EPSILON) * l_max / gap
}

/// Tolerance of the plane's point (the centroid), mm.
///
/// The kernel sums offsets from the first point in `f32`: `n` offsets of at most the cloud's
/// extent `E` (<= 100 mm here) err by <= `n eps E / 2` on the sum, `eps E / 2 ~ 6e-6 mm` on
/// the mean per point in the worst case; random rounding grows like `sqrt(n)`. With
/// n <= 2000 the worst case is 1.2e-2 mm, the realistic one ~3e-4 mm; the adding back of the
/// first point costs 1.53e-5 mm. 1e-3 mm is the realistic bound with a 3x margin.
pub const PLANE_CENTROID_MM: f64 = 1e-3;

/// Relative tolerance of the RMS orthogonal distance, checked on its square (the smallest
/// covariance eigenvalue): an eigenvalue error of `k eps lambda_max` (see
/// [`PLANE_NORMAL_EPS`]) is the only attainable accuracy; the square root would amplify it
/// without bound at zero noise.
pub fn plane_rms_sq_mm2(l_max: f64) -> f64 {
    PLANE_NORMAL_EPS * f64::from(f32::EPSILON) * l_max
}

/// Regression-plane normal tolerance factor: the 2x2 normal equations of `z = a x + b y + c`
/// are solved in `f32` by Cramer's rule, so the slopes err by ~`k eps cond` with `cond` the
/// condition number of the (x, y) covariance. The bound is
/// `PLANE_NORMAL_FLOOR_RAD + REGRESSION_EPS * eps * cond * (1 + |a| + |b|)` rad, k = 64 as for
/// the TLS normal.
pub const REGRESSION_EPS: f64 = 64.0;

/// The regression-normal tolerance, rad (see [`REGRESSION_EPS`]).
pub fn regression_normal_rad(cond_xy: f64, slope_sum: f64) -> f64 {
    PLANE_NORMAL_FLOOR_RAD + REGRESSION_EPS * f64::from(f32::EPSILON) * cond_xy * (1.0 + slope_sum)
}

/// Quadric height tolerance factor, in units of `f32::EPSILON * kappa^2 * w_rms`.
///
/// The kernel solves the 6x6 normal equations of the scaled design `[1, u, v, u^2, uv, v^2]`
/// in `f32` (Cholesky). Forming and solving normal equations perturbs the solution by about
/// `eps kappa^2` relative, `kappa` the condition number of the design matrix it works with
/// (its documented scaling: `u`, `v` about the frame origin over their RMS radius), and the
/// right-hand side is on the scale of the heights `w`. So fitted heights may differ from the
/// `f64` solution by `~ eps kappa^2 w_rms`; 16 allows for the dozen roundings per entry.
pub const QUADRIC_EPS: f64 = 16.0;

/// Floor of the quadric height tolerance, mm: one rounding of a coordinate at 500 mm
/// (1.53e-5 mm) as it is moved into the local frame, twice, with margin.
pub const QUADRIC_FLOOR_MM: f64 = 1e-4;

/// The quadric height tolerance, mm, for design condition number `kappa` and RMS height
/// `w_rms` (see [`QUADRIC_EPS`]).
pub fn quadric_height_mm(kappa: f64, w_rms: f64) -> f64 {
    QUADRIC_FLOOR_MM + QUADRIC_EPS * f64::from(f32::EPSILON) * kappa * kappa * w_rms
}

/// Relative tolerance of the `f32` metric sums (RMSE, MAE, SS): a sum of `n <= 2000`
/// non-negative terms errs by <= `n eps / 2` relative in the worst case, ~`sqrt(n) eps` in
/// practice (5e-6); 1e-4 covers the worst case of 1.2e-4 for the largest clouds nearly.
pub const METRIC_SUM_REL: f64 = 1e-4;

/// Relative slack on the geometric cost for 2D fits: the kernel's refined circle/ellipse may
/// cost at most this fraction more than the `f64` optimum (plus [`FIT2D_RESIDUAL_MM`]).
///
/// The kernel's Levenberg-Marquardt stops when an accepted step lowers the cost by less than
/// 1e-4 of it (`LM_REL_COST_TOL`, documented on `refine_geometric`); near the optimum the gain
/// still to be had is at most about the last step's. This was 1e-5 ("ten final steps of 1e-6"),
/// which did not match that rule: a random case of the fifth session's CI run stopped 1.004e-5
/// above the `f64` local minimum (`tests/tests/fit_ellipse.proptest-regressions`, re-run first).
pub const FIT2D_COST_REL: f64 = 1e-4;

/// Largest relative cost decrease a damped `f64` Gauss-Newton step may still find from the
/// kernel's refined ellipse (`mouthpose_tests::ellipse::best_step_gain`). The kernel stops
/// when an accepted step its Gauss-Newton model predicted well gains under 1e-4 of the cost
/// (`LM_REL_COST_TOL`, `LM_TRUSTED_GAIN_RATIO`); a step with another damping may gain somewhat
/// more. Measured (sixth session, 20,000 random arcs, 9,924 of them with noise): at most
/// 6.1e-5, median 8.5e-10; 5e-4 is the stopping rule times 5. Before the trusted-step rule the
/// same run found a near circle left with 3.6e-2 to gain.
pub const FIT2D_STEP_GAIN_REL: f64 = 5e-4;

/// A kernel ellipse lies in a valley of the cost when an `f64` Levenberg-Marquardt started at
/// it finds no minimum, or one with more than this many times its semi-major axis: a short flat
/// arc whose fit runs towards ever larger ellipses, where the kernel's f32 normal equations lose
/// the descent direction before an f64 step does. Over about 160,000 random arcs of the sixth
/// session two ended in one with more left than [`FIT2D_STEP_GAIN_REL`].
pub const FIT2D_VALLEY_RATIO: f64 = 2.0;

/// [`FIT2D_STEP_GAIN_REL`] in a valley ([`FIT2D_VALLEY_RATIO`]): the two such arcs the
/// property test found kept 0.6e-3 to 3.3e-3 of their cost for an f64 step (RMS residuals
/// 0.03-0.17 % above where a step would take them: micrometres). 1e-2 still fails a refinement that
/// stopped early for want of trust (the near circle's 3.6e-2).
pub const FIT2D_VALLEY_GAIN_REL: f64 = 1e-2;

/// Per-point absolute slack on the geometric cost, as an RMS residual error, mm.
///
/// A residual `|p - c| - r` evaluated in `f32` at coordinates up to ~200 mm errs by ~1e-5 mm;
/// with noise-free points the optimum cost is ~0 and only this term remains. 1e-4 mm is 10x.
pub const FIT2D_RESIDUAL_MM: f64 = 1e-4;

/// Accuracy of the kernel's ellipse foot-point distance, relative to the semi-major axis, as
/// the kernel documents it ("within 1e-5 of the semi-major axis", points up to twice the
/// semi-major axis from the centre, aspect ratios up to 5). The kernel minimises a cost built
/// from these distances, so its optimum may move by that much per residual.
pub const ELLIPSE_FOOT_REL: f64 = 1e-5;

/// Floor of every 2D parameter tolerance (mm for centres and axes, rad for the angle): the
/// `f32` rounding of a result near 200 mm is 1.53e-5 mm; 1e-4 is a 6x margin.
pub const FIT2D_PARAM_FLOOR: f64 = 1e-4;

/// Allowed excess of the kernel's geometric cost over the `f64` optimum `cost_opt` for `n`
/// points, with a per-point residual slack `residual_mm`: `FIT2D_COST_REL * cost_opt +
/// n * residual_mm^2`.
pub fn fit2d_cost_slack(n: usize, cost_opt: f64, residual_mm: f64) -> f64 {
    FIT2D_COST_REL * cost_opt + n as f64 * residual_mm * residual_mm
}

/// Per-parameter tolerances implied by a cost slack: near the optimum
/// `cost(p + d) - cost(p) ~ d^T H d` (`H = J^T J`), so a cost within `slack` of the optimum
/// keeps parameter `k` within `sqrt(slack * (H^-1)_kk)`. Tripled for the curvature of the
/// cost beyond second order (on a short arc the valley is flatter than its quadratic model:
/// with the cost slack matched to the kernel's stopping rule, 1,500 random arcs of the fifth
/// session reached 2.004 times the bound), plus [`FIT2D_PARAM_FLOOR`]. An unidentifiable
/// parameter (singular `H`) gets an infinite tolerance: it is not tested, the cost is.
pub fn fit2d_param_tolerances(h: &nalgebra::DMatrix<f64>, slack: f64) -> Vec<f64> {
    match h.clone().try_inverse() {
        Some(inv) => (0..h.nrows())
            .map(|k| 3.0 * (slack * inv[(k, k)].max(0.0)).sqrt() + FIT2D_PARAM_FLOOR)
            .collect(),
        None => vec![f64::INFINITY; h.nrows()],
    }
}

/// RMS geometric distance of a noise-free shape's points to an algebraic fit (Kasa, Hyper,
/// direct, the paper's conic), relative to the shape's size. Algebraic fits are exact on exact
/// points; in `f32` they solve moment systems up to fourth order on centred, scaled points,
/// whose condition number on a half arc reaches ~1e3: `eps * 1e3 ~ 1e-4`.
pub const ALGEBRAIC_EXACT_REL: f64 = 1e-4;

/// Relative tolerance of the reported RMS residual against the reference's evaluation of the
/// same (kernel) shape, plus [`FIT2D_RESIDUAL_MM`] absolute: the kernel accumulates the RMS in
/// `f32` over <= 400 points (see [`METRIC_SUM_REL`]).
pub const FIT2D_RMS_REL: f64 = METRIC_SUM_REL;

/// Rotation-matrix entry tolerance in units of `f32::EPSILON` for matrices built from angles
/// (`Rz Ry Rx` in `f32`): `sinf`/`cosf` are within 1 ulp, each entry is a product of up to
/// three of them plus one sum, so <= ~5 roundings of eps/2 on values <= 1; 8 eps is a margin
/// of ~3.
pub const ROTATION_EPS: f64 = 8.0;

/// Tolerance of an orthonormality or determinant check on an `f32` rotation, in units of
/// `f32::EPSILON`: a Gram-Schmidt frame in `f32` (normalise, project, normalise, cross) leaves
/// `R^T R - I` at a few eps per entry; 16 eps. When the frame's x axis comes from projecting a
/// unit hint off the normal, the projection cancels and the error grows like
/// `1 / |hint - (hint . n) n|`; the tests divide by that length.
pub const ORTHONORMAL_EPS: f64 = 16.0;

/// Euler-angle round-trip factor: angles recovered by `atan2`/`asin` from `f32` entries with
/// errors of ~eps lose `eps / cos(phi)` near gimbal lock (the `theta`, `omega` atan2 arguments
/// scale with `cos(phi)`, and `d asin(x)/dx = 1/cos(phi)`). The bound is
/// `EULER_EPS * eps / cos(phi)` rad, tested for `|phi| <= pi/2 - 0.05`.
pub const EULER_EPS: f64 = 16.0;

/// Matrix round trip `R -> Euler ZYX -> R` in `f32`, max entry error, valid for every `phi`
/// including gimbal lock. An `asin`-based `phi` has infinite slope at +-pi/2 and loses half
/// the digits there: `sqrt(2 eps) = 4.9e-4`; 2 sqrt(eps) = 6.9e-4 is that worst case with
/// margin. Anything larger means part of the rotation was dropped.
pub const EULER_MATRIX_ROUND_TRIP: f64 = 6.9e-4;

/// Angle between two unit-ish vectors by `atan2(|a x b|, a . b)` in `f32`, rad: the cross and
/// dot products carry absolute errors of ~2 eps, which the atan2 turns into <= ~2 eps of
/// angle; 8 eps.
pub const ANGLE_EPS: f64 = 8.0;

/// `f32` ulp at 512 mm, the largest coordinate magnitude the pose tests use: one rounding of a
/// point (half this) perturbs a 5 mm edge direction by up to 3e-6 rad.
pub const ULP_512_MM: f64 = 6.103515625e-5;

/// Tolerance of one quadric coefficient, weighted by the RMS radius `s` to its degree
/// (`|dc_k| s^deg`, the height change it makes at the edge of the data), mm: the height
/// tolerance times `kappa`, because a coefficient error along the design's weakest direction
/// changes the heights `kappa` times less than it changes the coefficients.
pub fn quadric_coeff_mm(kappa: f64, w_rms: f64) -> f64 {
    kappa * quadric_height_mm(kappa, w_rms)
}

/// Length error of a unit vector the kernel returns, in units of `f32::EPSILON`. An explicit
/// `f32` normalisation leaves `| |n| - 1 |` at <= ~2 eps, but eigenvectors of an iterative
/// symmetric solver are products of plane rotations, each of which may add ~1 eps of length
/// drift, and a 3x3 Jacobi solve applies a dozen or so: 16 eps.
pub const UNIT_NORM_EPS: f64 = 16.0;

/// Noise limit, relative to the semi-minor axis, of the domain where the kernel's single-start
/// ellipse pipeline (direct fit, then geometric refinement) is required to reach the *global*
/// geometric optimum (the reference takes the best of several starts).
///
/// This is a domain bound, not an accuracy allowance. Above it, on thin ellipses seen over half
/// arcs, the geometric cost has further local minima and the direct fit can start in the wrong
/// basin: measured with a = 9.5 mm, b = 2.95 mm, sigma = 0.45 mm (sigma/b = 0.15), 32 of 1000
/// arcs ended in a local minimum up to 4 % costlier than the global one (semi-minor axis off by
/// up to 1 mm), while 0 of 300 did at sigma/b <= 0.1. Everywhere, including above this limit,
/// the refined result must still be a local minimum (see `fit_ellipse.rs`).
pub const ELLIPSE_WELL_POSED_NOISE_REL: f64 = 0.1;

/// Below this `|n . c| / |c|` a plane (nearly) contains the camera origin, so "oriented
/// towards the camera" is decided by rounding: only the normal's line is compared then, not
/// its sign. 1e-3 is ~1000x the `f32` rounding of a normal.
pub const ORIENTATION_AMBIGUITY_REL: f64 = 1e-3;

/// Generator self-check, rad: on a noise-free generated plane the `f64` reference must find
/// the generating normal up to the `f32` rounding of the points (1.53e-5 mm over a >= 5 mm
/// patch, 3e-6 rad); 1e-4 rad flags a broken generator, not a kernel property.
pub const GENERATOR_NORMAL_RAD: f64 = 1e-4;

/// Reference self-check, mm: translating `f32` points and rounding them again moves the `f64`
/// centroid by at most one rounding of a coordinate at 550 mm (3.05e-5 mm); 1e-4 mm.
pub const REFERENCE_SHIFT_MM: f64 = 1e-4;

/// Reference self-check, mm: the `f64` reference on exactly consistent inputs (three points
/// and their plane) leaves residuals at `f64` rounding, ~1e-13 mm; 1e-9 mm.
pub const REFERENCE_EXACT_MM: f64 = 1e-9;

/// Conic round trip `from_conic(to_conic(e))` in `f32`, centre and axes, mm. The kernel
/// documents that `f32` conic coefficients cancel badly far from the origin: at a centre 36 mm
/// out the constant term is ~1e1, so its rounding (~1e-6) moves the centre by ~1e-4 mm and
/// the axes alike; 1e-3 mm is a 10x margin for the shapes tested (centres <= 36 mm).
pub const CONIC_ROUND_TRIP_MM: f64 = 1e-3;

/// Conic round trip, axis angle, rad: the same rounding over axes >= 7.5 mm, ~1e-5 rad; 1e-4.
pub const CONIC_ROUND_TRIP_RAD: f64 = 1e-4;

/// Symmetry of `angle_between(a, b)` against `angle_between(b, a)`, in units of
/// `f32::EPSILON` rad: the cross product changes sign exactly and the dot product is
/// commutative, so any asymmetry is the last rounding of an implementation that, e.g.,
/// normalises one argument first; 2 eps.
pub const ANGLE_SYMMETRY_EPS: f64 = 2.0;

/// Symmetry of the Euler deviation, in units of `f32::EPSILON` relative (to max(d, 1 rad)):
/// each of the two Euler decompositions and the three wrapped differences round, <= ~6 eps
/// in all; 8 eps.
pub const DEVIATION_SYMMETRY_EPS: f64 = 8.0;

/// `wrap_pi(a)` differs from `a` by a whole number of turns to within this many
/// `f32::EPSILON` times `1 + |a|` turns: `f32` 2 pi is off by 1.7e-7 rad per turn, plus the
/// roundings of `fmodf` and the shifts; 16.
pub const WRAP_EPS: f64 = 16.0;

/// The skin ring's consensus plane (`mouthpose::skin_ring::consensus_plane`) on a noisy
/// patch with outliers in front: every patch point lies within this of it, mm. The consensus
/// only starts the ring's plane fits, which then take the pixels within its 14 mm reach: a
/// plane through three noisy patch points (0-0.5 mm noise, at least 10 mm² of triangle) is
/// tilted by a few degrees, 2-3 mm at the patch's edge; half the reach, 7 mm, leaves the
/// refits all of the patch.
pub const CONSENSUS_PATCH_MM: f64 = 7.0;

/// ... and its normal is within this of the patch's, rad (15°: the same tilt, with the
/// truncated quadratic's weak preference among near planes; the refits fix the rest).
pub const CONSENSUS_NORMAL_RAD: f64 = 0.2618;

/// `mouthpose_kernel::math::sin_cos` against `f64` `sin` / `cos` for angles up to 4,096 rad,
/// absolute: the three-part `π/2` reduces exactly there (the quadrant count has at most 12
/// bits) up to the last part's rounding, and the two polynomials err by less than 4e-9 in exact
/// arithmetic; what is left is `f32` rounding of the Horner steps and the final sum, about
/// 1.5 ulp of 1 (8.8e-8 measured over a dense sweep). 1.2e-7: 2 ulp of values near 1.
pub const SIN_COS_ABS: f64 = 1.2e-7;

/// ... beyond 4,096 rad the angle is first taken modulo the `f32` nearest `2π`, which is
/// 1.75e-7 rad off: this much more per whole turn in the angle (rad; 1.1e-4 just beyond
/// 4,096 rad, no angle the kernel computes comes near).
pub const SIN_COS_PER_TURN: f64 = 1.8e-7;

/// `mouthpose_kernel::math::hypot` against `f64`, relative: one rounding of the sum of squares
/// and one of the square root (each half an ulp, 6e-8 relative), the power-of-two scaling is
/// exact; 1.2e-7, 2 ulp. (A subnormal result has only the subnormals' absolute precision.)
pub const HYPOT_REL: f64 = 1.2e-7;
