//! Ground truth: the `truth.json` record of a scene (format `mouthpose-truth/1`).
//!
//! The same format is meant for recorded data (a person's mouth measured by hand), so only
//! `format`, `state`, `centre_mm` and `normal` are required when reading; the generator writes
//! every field. Full description with an example: `docs/GROUND_TRUTH.md`.
//!
//! ```json
//! {
//!   "format": "mouthpose-truth/1",
//!   "state": "open",
//!   "centre_mm": [12.3456, -8.1, 287.4],
//!   "normal": [0.21, -0.05, -0.976],
//!   "head_ypr_deg": [-12.5, 3.1, 20.0],
//!   "shape": "pear",
//!   "opening_mm": {"width": 24.1, "height": 21.9},
//!   "perturbations": ["poor_seg:leak", "spoon"],
//!   "range_mm": 287.4,
//!   "seed": 1234567,
//!   "intrinsics": {"width": 848, "height": 480, "fx": 426.6, "fy": 426.6,
//!                  "ppx": 434.6, "ppy": 242.0, "depth_scale": 0.0001},
//!   "mouth_width_mm": 47.0,
//!   "contour_mm": [[x, y, z], ...],
//!   "synth": {...}
//! }
//! ```
//!
//! - `centre_mm`: the mouth centre in the camera frame (x right, y down, z forward), mm:
//!   the centre of the inner lip contour (half-open/open: midway between the corners and
//!   between its top-most and bottom-most points, at the contour's mean depth; closed: the
//!   middle of the lip line).
//! - `normal`: unit outward mouth normal in the camera frame, pointing from the mouth towards
//!   the camera (so `nz < 0`): the face's forward axis, which is the normal of the inner
//!   contour's plane (and, for a closed mouth, the outward surface normal at the mouth centre of
//!   the ideal symmetric face).
//! - `head_ypr_deg`: head rotation `R = Ry(yaw) Rx(pitch) Rz(roll)` about the camera's y, x, z
//!   axes (right-handed), degrees; `normal = R (0, 0, -1)`.
//! - `opening_mm`: full width and height of the inner contour's bounding box in the mouth
//!   plane, mm (closed: width = corner to corner, height 0).
//! - `range_mm`: camera z of the centre, mm.

use serde::{Deserialize, Serialize};

use super::face::FaceModel;
use super::render::{Background, Camera, Frame, Pose};
use super::segment::PoorSegInfo;
use super::sensor::SensorInfo;
use super::spoon::Spoon;
use super::{MouthState, SceneSpec, Surface, DEPTH_UNIT_MM};

/// The `format` value of this version.
pub const TRUTH_FORMAT: &str = "mouthpose-truth/1";

/// Points of the inner contour recorded in `contour_mm`.
const CONTOUR_POINTS: usize = 36;

/// Full axes of the inner contour, mm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OpeningMm {
    /// Corner to corner (full width of the inner contour), mm.
    pub width: f64,
    /// Top-most to bottom-most (0 for a closed mouth), mm.
    pub height: f64,
}

/// Intrinsics in the flat RealSense-style form of `intrinsics.json`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TruthIntrinsics {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal length along x, pixels.
    pub fx: f32,
    /// Focal length along y, pixels.
    pub fy: f32,
    /// Principal point x, pixels.
    pub ppx: f32,
    /// Principal point y, pixels.
    pub ppy: f32,
    /// Metres per depth count (0.0001 on the D405).
    pub depth_scale: f64,
}

/// Masked pixels by true surface (before sensor effects), and the valid ones.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct MaskCounts {
    /// Masked pixels.
    pub mask_px: usize,
    /// Masked pixels with depth data (the cloud's size).
    pub valid_px: usize,
    /// Masked pixels seeing skin.
    pub skin_px: usize,
    /// Masked pixels seeing lip vermilion.
    pub lip_px: usize,
    /// Masked pixels seeing the inner wall, teeth, tongue or cavity.
    pub interior_px: usize,
    /// Masked pixels seeing the spoon (bowl, food, handle).
    pub spoon_px: usize,
    /// Masked pixels seeing the background wall.
    pub background_px: usize,
}

/// Generator parameters worth knowing when judging an estimator (synthetic scenes only).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SynthDetails {
    /// Corners of the inner contour behind its top and bottom middle (closed: lip-line corners
    /// behind its middle), mm.
    pub bowl_depth_mm: f64,
    /// Vermilion height at the middle, upper and lower lip, mm.
    pub vermilion_mm: [f64; 2],
    /// Crest protrusion from the skin at the middle, upper and lower lip, mm.
    pub protrusion_mm: [f64; 2],
    /// How far the background wall is behind the mouth centre, mm.
    pub background_behind_mm: f64,
    /// Poor segmentation mode (`erode`, `dilate`, `leak`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub poor_seg: Option<String>,
    /// Disk radius (erode/dilate) or strip width (leak), pixels.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub poor_seg_px: Option<f64>,
    /// Leak direction in the image, degrees (0 = +u, 90 = down).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub leak_direction_deg: Option<f64>,
    /// Clearance between the spoon and the face, mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub spoon_gap_mm: Option<f64>,
    /// Spoon bowl length, width, depth, mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub spoon_bowl_mm: Option<[f64; 3]>,
    /// Noise sigma at 200 mm, mm.
    pub noise_sigma0_mm: f64,
    /// Probability that a depth-edge pixel flies.
    pub flying_probability: f64,
    /// Pixel counts in the mask.
    pub mask: MaskCounts,
}

/// The ground truth of one scene (see the module docs and `docs/GROUND_TRUTH.md`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    /// Always [`TRUTH_FORMAT`].
    pub format: String,
    /// Mouth state.
    pub state: MouthState,
    /// Mouth centre, camera frame, mm.
    pub centre_mm: [f64; 3],
    /// Unit outward normal, camera frame, towards the camera (`nz < 0`).
    pub normal: [f64; 3],
    /// Head yaw, pitch, roll, degrees (`R = Ry(yaw) Rx(pitch) Rz(roll)`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub head_ypr_deg: Option<[f64; 3]>,
    /// Name of the contour shape (half-open/open) or lip-line shape (closed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shape: Option<String>,
    /// Inner contour full axes, mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub opening_mm: Option<OpeningMm>,
    /// Perturbations applied: `"poor_seg:erode"`, `"poor_seg:dilate"`, `"poor_seg:leak"`,
    /// `"spoon"`; empty for a clean scene.
    #[serde(default)]
    pub perturbations: Vec<String>,
    /// Camera z of the centre, mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub range_mm: Option<f64>,
    /// Scene seed: `mouthpose::synth::generate(spec, seed)` regenerates the scene.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// The depth stream's intrinsics.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub intrinsics: Option<TruthIntrinsics>,
    /// Mouth width corner to corner, mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mouth_width_mm: Option<f64>,
    /// Points on the inner lip contour (closed: the lip line corner to corner), camera frame,
    /// mm; the generator writes 36.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub contour_mm: Vec<[f64; 3]>,
    /// Generator details (synthetic scenes only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub synth: Option<SynthDetails>,
}

/// Everything [`build`] reads.
pub(crate) struct TruthInputs<'a> {
    pub spec: &'a SceneSpec,
    pub seed: u64,
    pub camera: &'a Camera,
    pub pose: &'a Pose,
    pub background: &'a Background,
    pub face: &'a FaceModel,
    pub spoon: Option<&'a Spoon>,
    pub frame: &'a Frame,
    pub mask: &'a [u8],
    pub counts: &'a [u16],
    pub poor: Option<&'a PoorSegInfo>,
    pub sensor: &'a SensorInfo,
}

/// `v` rounded to `decimals` decimal places, as the `f64` nearest that decimal (so JSON shows
/// the short form).
fn round_to(v: f64, decimals: i32) -> f64 {
    let scale = 10f64.powi(decimals);
    (v * scale).round() / scale
}

fn round3(p: [f64; 3], decimals: i32) -> [f64; 3] {
    [
        round_to(p[0], decimals),
        round_to(p[1], decimals),
        round_to(p[2], decimals),
    ]
}

pub(crate) fn build(inp: TruthInputs<'_>) -> Truth {
    let TruthInputs {
        spec,
        seed,
        camera,
        pose,
        background,
        face,
        spoon,
        frame,
        mask,
        counts,
        poor,
        sensor,
    } = inp;
    let mut perturbations = Vec::new();
    if let Some(p) = poor {
        perturbations.push(format!("poor_seg:{}", p.mode.name().unwrap_or("any")));
    }
    if spoon.is_some() {
        perturbations.push("spoon".to_owned());
    }
    let mut mc = MaskCounts::default();
    for ((&m, &s), &c) in mask.iter().zip(&frame.surface).zip(counts) {
        if m == 0 {
            continue;
        }
        mc.mask_px += 1;
        mc.valid_px += usize::from(c != 0);
        match s {
            Surface::Skin => mc.skin_px += 1,
            Surface::Lip => mc.lip_px += 1,
            Surface::Background => mc.background_px += 1,
            s if s.is_interior() => mc.interior_px += 1,
            s if s.is_spoon() => mc.spoon_px += 1,
            _ => {}
        }
    }
    let k = camera.intrinsics();
    let n = pose.normal();
    let norm = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    debug_assert!(spec.state == face.state);
    Truth {
        format: TRUTH_FORMAT.to_owned(),
        state: face.state,
        centre_mm: round3(pose.centre_mm, 4),
        normal: [n[0] / norm, n[1] / norm, n[2] / norm],
        head_ypr_deg: Some(round3(pose.ypr_deg, 4)),
        shape: Some(face.shape.to_owned()),
        opening_mm: Some(OpeningMm {
            width: round_to(face.opening_mm[0], 4),
            height: if face.state == MouthState::Closed {
                0.0
            } else {
                round_to(face.opening_mm[1], 4)
            },
        }),
        perturbations,
        range_mm: Some(round_to(pose.centre_mm[2], 4)),
        seed: Some(seed),
        intrinsics: Some(TruthIntrinsics {
            width: u32::from(k.width),
            height: u32::from(k.height),
            fx: k.fx_px,
            fy: k.fy_px,
            ppx: k.ppx_px,
            ppy: k.ppy_px,
            depth_scale: DEPTH_UNIT_MM / 1000.0,
        }),
        mouth_width_mm: Some(round_to(face.mouth_width_mm, 4)),
        contour_mm: face
            .inner_contour(CONTOUR_POINTS)
            .into_iter()
            .map(|q| round3(pose.to_camera(q), 4))
            .collect(),
        synth: Some(SynthDetails {
            bowl_depth_mm: round_to(face.bowl_depth_mm, 4),
            vermilion_mm: [
                round_to(face.vermilion_mm[0], 4),
                round_to(face.vermilion_mm[1], 4),
            ],
            protrusion_mm: [
                round_to(face.protrusion_mm[0], 4),
                round_to(face.protrusion_mm[1], 4),
            ],
            background_behind_mm: round_to(background.behind_mm, 4),
            poor_seg: poor.and_then(|p| p.mode.name()).map(str::to_owned),
            poor_seg_px: poor.map(|p| round_to(p.size_px, 3)),
            leak_direction_deg: poor.and_then(|p| p.direction_deg).map(|d| round_to(d, 3)),
            spoon_gap_mm: spoon.map(|s| round_to(s.gap_mm, 4)),
            spoon_bowl_mm: spoon.map(|s| {
                round3(
                    [
                        2.0 * s.semi_axes_mm[0],
                        2.0 * s.semi_axes_mm[1],
                        s.semi_axes_mm[2],
                    ],
                    4,
                )
            }),
            noise_sigma0_mm: round_to(sensor.sigma0_mm, 5),
            flying_probability: round_to(sensor.flying_probability, 5),
            mask: mc,
        }),
    }
}
