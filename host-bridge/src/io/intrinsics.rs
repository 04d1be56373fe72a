//! Camera intrinsics as RealSense-style JSON.
//!
//! The flat form, which [`write_intrinsics`] writes:
//!
//! ```json
//! {"width": 848, "height": 480, "fx": 426.6, "fy": 426.6, "ppx": 434.6, "ppy": 242.1,
//!  "depth_scale": 0.0001}
//! ```
//!
//! `width`/`height` in pixels, `fx`/`fy`/`ppx`/`ppy` in pixels, `depth_scale` in metres per
//! depth count (pyrealsense2's `get_depth_scale()`; 0.0001 on the D405). [`read_intrinsics`] also
//! takes the same fields nested under `"intrinsics"` or `"depth"`, with `depth_scale` inside that
//! object or at the top level, and ignores other fields (`model`, `coeffs`, serial numbers, ...).

use std::fs::File;
use std::io::{BufReader, Write};
use std::path::Path;

use mouthpose_kernel::camera::Intrinsics;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::error::{IoError, Result};

/// Metres to millimetres, for `depth_scale` (m per count) to `depth_unit_mm` (mm per count).
const MM_PER_M: f64 = 1000.0;

/// The JSON fields, in the JSON's own units.
#[derive(Debug, Serialize, Deserialize)]
struct Fields {
    /// Pixels.
    width: u64,
    /// Pixels.
    height: u64,
    /// Pixels.
    fx: f64,
    /// Pixels.
    fy: f64,
    /// Pixels.
    ppx: f64,
    /// Pixels.
    ppy: f64,
    /// Metres per depth count. Optional here because it may sit at the top level instead.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    depth_scale: Option<f64>,
}

/// Reads depth-stream intrinsics from RealSense-style JSON (see the module docs for the forms
/// accepted) and checks them with [`Intrinsics::validate`].
///
/// `depth_unit_mm` is `depth_scale * 1000`. Nothing is defaulted: a file without `depth_scale`
/// is an error, because the D405's 0.1 mm unit differs from other D4xx cameras' 1 mm.
///
/// # Errors
/// [`IoError::Json`] for malformed JSON or a missing or mistyped field (serde names it),
/// [`IoError::Format`] for a width or height that does not fit `u16` (65 535 px) or a
/// principal point more than one image size outside the image (`ppx` outside
/// `-width..=2 width`, `ppy` likewise),
/// [`IoError::Config`] for values that cannot deproject (zero, negative or non-finite focal
/// length or depth scale, empty image, ...), and [`IoError::Open`] / [`IoError::Read`].
pub fn read_intrinsics(path: &Path) -> Result<Intrinsics> {
    let file = File::open(path).map_err(|e| IoError::open(path, e))?;
    let json_error = |json: serde_json::Error| match json.io_error_kind() {
        Some(_) => IoError::read(path, json.into()),
        None => IoError::Json {
            path: path.to_path_buf(),
            json,
        },
    };
    let root: Value = serde_json::from_reader(BufReader::new(file)).map_err(json_error)?;
    let fields_object = if root.get("fx").is_some() {
        &root
    } else {
        ["intrinsics", "depth"]
            .iter()
            .find_map(|key| root.get(key).filter(|v| v.is_object()))
            .unwrap_or(&root)
    };
    let fields = Fields::deserialize(fields_object).map_err(json_error)?;
    let depth_scale_m = match fields.depth_scale {
        Some(s) => s,
        None => match root.get("depth_scale") {
            Some(v) => f64::deserialize(v).map_err(json_error)?,
            None => {
                return Err(IoError::Json {
                    path: path.to_path_buf(),
                    json: serde::de::Error::missing_field("depth_scale"),
                })
            }
        },
    };
    let pixels = |what: &str, v: u64| {
        u16::try_from(v).map_err(|_| {
            IoError::format(
                path,
                format!("{what} {v} px does not fit the intrinsics' u16 (max 65535)"),
            )
        })
    };
    let intrinsics = Intrinsics {
        width: pixels("width", fields.width)?,
        height: pixels("height", fields.height)?,
        fx_px: fields.fx as f32,
        fy_px: fields.fy as f32,
        ppx_px: fields.ppx as f32,
        ppy_px: fields.ppy as f32,
        depth_unit_mm: (depth_scale_m * MM_PER_M) as f32,
    };
    intrinsics.validate().map_err(|reason| IoError::Config {
        path: path.to_path_buf(),
        reason,
    })?;
    for (name, pp_px, size_px, extent) in [
        ("ppx", intrinsics.ppx_px, intrinsics.width, "wide"),
        ("ppy", intrinsics.ppy_px, intrinsics.height, "high"),
    ] {
        let size = f32::from(size_px);
        if !(-size..=2.0 * size).contains(&pp_px) {
            let pp = if pp_px.abs() < 1.0e6 {
                format!("{pp_px}")
            } else {
                format!("{pp_px:e}")
            };
            return Err(IoError::format(
                path,
                format!(
                    "{name} {pp} px lies far outside the {size_px} px {extent} image (the \
                     principal point is near the image centre; more than one image size away \
                     is refused)"
                ),
            ));
        }
    }
    Ok(intrinsics)
}

/// Writes intrinsics in the flat JSON form (pretty-printed), with `depth_scale` in metres per
/// count. Values are written as the shortest decimals that read back to the same `f32`
/// (`426.6`, not `426.600006103515625`), so [`read_intrinsics`] returns exactly `intrinsics`.
///
/// # Errors
/// [`IoError::Config`] if `intrinsics` fails [`Intrinsics::validate`] (nothing is written: the
/// file could not be read back), and [`IoError::Create`] / [`IoError::Write`].
pub fn write_intrinsics(path: &Path, intrinsics: &Intrinsics) -> Result<()> {
    intrinsics.validate().map_err(|reason| IoError::Config {
        path: path.to_path_buf(),
        reason,
    })?;
    let fields = Fields {
        width: intrinsics.width.into(),
        height: intrinsics.height.into(),
        fx: shortest(intrinsics.fx_px),
        fy: shortest(intrinsics.fy_px),
        ppx: shortest(intrinsics.ppx_px),
        ppy: shortest(intrinsics.ppy_px),
        depth_scale: Some(shortest(intrinsics.depth_unit_mm) / MM_PER_M),
    };
    let mut text = serde_json::to_string_pretty(&fields).map_err(|e| IoError::Json {
        path: path.to_path_buf(),
        json: e,
    })?;
    text.push('\n');
    let mut file = File::create(path).map_err(|e| IoError::create(path, e))?;
    file.write_all(text.as_bytes())
        .and_then(|()| file.sync_all())
        .map_err(|e| IoError::write(path, e))
}

/// The `f64` nearest the shortest decimal that reads back as `v` (426.6f32 -> 426.6, not
/// 426.600006103515625). `Display` for `f32` prints that decimal; it always parses.
fn shortest(v: f32) -> f64 {
    v.to_string().parse().unwrap_or(f64::from(v))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::testdir::TestDir;
    use mouthpose_kernel::ConfigError;

    fn d405() -> Intrinsics {
        Intrinsics {
            width: 848,
            height: 480,
            fx_px: 426.6,
            fy_px: 426.6,
            ppx_px: 434.6,
            ppy_px: 242.1,
            depth_unit_mm: 0.1,
        }
    }

    const FLAT: &str = r#"{"width":848,"height":480,"fx":426.6,"fy":426.6,"ppx":434.6,"ppy":242.1,"depth_scale":0.0001}"#;

    #[test]
    fn flat_form_reads_with_depth_scale_converted_to_mm() {
        let dir = TestDir::new("intr-flat");
        assert_eq!(
            read_intrinsics(&dir.file("k.json", FLAT.as_bytes())).unwrap(),
            d405()
        );
        let d435 = FLAT.replace("0.0001", "0.001");
        assert_eq!(
            read_intrinsics(&dir.file("d435.json", d435.as_bytes()))
                .unwrap()
                .depth_unit_mm,
            1.0
        );
    }

    #[test]
    fn round_trip_is_exact_and_the_file_is_the_flat_form() {
        let dir = TestDir::new("intr-roundtrip");
        let p = dir.path("k.json");
        let odd = Intrinsics {
            width: 1,
            height: 65535,
            fx_px: 1e-3,
            fy_px: 3.3e4,
            ppx_px: -0.5,
            ppy_px: 0.0,
            depth_unit_mm: 0.0125,
        };
        for k in [d405(), odd] {
            write_intrinsics(&p, &k).unwrap();
            assert_eq!(read_intrinsics(&p).unwrap(), k);
        }
        write_intrinsics(&p, &d405()).unwrap();
        let v: Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
        let want: Value = serde_json::from_str(FLAT).unwrap();
        assert_eq!(v, want);
    }

    #[test]
    fn nested_forms_with_extra_fields_read_alike() {
        let dir = TestDir::new("intr-nested");
        let inner = r#""width":848,"height":480,"fx":426.6,"fy":426.6,"ppx":434.6,"ppy":242.1,"model":"Brown Conrady","coeffs":[0,0,0,0,0]"#;
        let docs = [
            format!(r#"{{"intrinsics":{{{inner}}},"depth_scale":0.0001,"serial":"123"}}"#),
            format!(r#"{{"depth":{{{inner},"depth_scale":0.0001}},"color":{{"width":1280}}}}"#),
            format!(r#"{{"intrinsics":{{{inner},"depth_scale":0.0001}}}}"#),
            format!(r#"{{{inner},"depth_scale":0.0001,"extrinsics":{{"rotation":[1,0,0]}}}}"#),
        ];
        for (i, doc) in docs.iter().enumerate() {
            let k = read_intrinsics(&dir.file(&format!("{i}.json"), doc.as_bytes()));
            assert_eq!(k.unwrap(), d405(), "form {i}: {doc}");
        }
    }

    fn read_err(dir: &TestDir, name: &str, doc: &str) -> IoError {
        let p = dir.file(name, doc.as_bytes());
        let e = read_intrinsics(&p).unwrap_err();
        assert!(
            e.to_string().starts_with(&format!("{}: ", p.display())),
            "{e}"
        );
        e
    }

    #[test]
    fn zero_and_negative_focal_lengths_are_config_errors() {
        let dir = TestDir::new("intr-focal");
        let e = read_err(
            &dir,
            "fx0.json",
            &FLAT.replace(r#""fx":426.6"#, r#""fx":0"#),
        );
        assert!(
            matches!(
                e,
                IoError::Config {
                    reason: ConfigError::FocalLength,
                    ..
                }
            ),
            "{e:?}"
        );
        assert!(
            e.to_string().contains("invalid intrinsics: focal length"),
            "{e}"
        );
        let e = read_err(
            &dir,
            "fy-.json",
            &FLAT.replace(r#""fy":426.6"#, r#""fy":-426.6"#),
        );
        assert!(
            matches!(
                e,
                IoError::Config {
                    reason: ConfigError::FocalLength,
                    ..
                }
            ),
            "{e:?}"
        );
        let e = read_err(&dir, "ds0.json", &FLAT.replace("0.0001", "0"));
        assert!(
            matches!(
                e,
                IoError::Config {
                    reason: ConfigError::DepthUnit,
                    ..
                }
            ),
            "{e:?}"
        );
        let e = read_err(
            &dir,
            "w0.json",
            &FLAT.replace(r#""width":848"#, r#""width":0"#),
        );
        assert!(
            matches!(
                e,
                IoError::Config {
                    reason: ConfigError::ImageSize,
                    ..
                }
            ),
            "{e:?}"
        );
        // Refused on writing too: such a file could not be read back.
        let bad = Intrinsics {
            fx_px: 0.0,
            ..d405()
        };
        let p = dir.path("w.json");
        assert!(matches!(
            write_intrinsics(&p, &bad),
            Err(IoError::Config { .. })
        ));
        assert!(!p.exists());
    }

    #[test]
    fn missing_and_mistyped_fields_are_named() {
        let dir = TestDir::new("intr-missing");
        let e = read_err(&dir, "nofy.json", &FLAT.replace(r#""fy":426.6,"#, ""));
        assert!(matches!(e, IoError::Json { .. }), "{e:?}");
        assert!(e.to_string().contains("missing field `fy`"), "{e}");
        let e = read_err(
            &dir,
            "nods.json",
            &FLAT.replace(r#","depth_scale":0.0001"#, ""),
        );
        assert!(e.to_string().contains("missing field `depth_scale`"), "{e}");
        let e = read_err(
            &dir,
            "str.json",
            &FLAT.replace("426.6,\"fy\"", "\"426.6\",\"fy\""),
        );
        assert!(e.to_string().contains("invalid type: string"), "{e}");
        let e = read_err(
            &dir,
            "neg.json",
            &FLAT.replace(r#""height":480"#, r#""height":-480"#),
        );
        assert!(matches!(e, IoError::Json { .. }), "{e:?}");
        let e = read_err(&dir, "syntax.json", r#"{"width": 848,"#);
        assert!(matches!(e, IoError::Json { .. }), "{e:?}");
        let e = read_err(
            &dir,
            "nested-missing.json",
            r#"{"depth":{"width":848},"depth_scale":0.0001}"#,
        );
        assert!(e.to_string().contains("missing field `height`"), "{e}");
    }

    #[test]
    fn sizes_beyond_u16_are_format_errors() {
        let dir = TestDir::new("intr-u16");
        let e = read_err(
            &dir,
            "big.json",
            &FLAT.replace(r#""width":848"#, r#""width":70000"#),
        );
        assert!(matches!(e, IoError::Format { .. }), "{e:?}");
        assert!(e.to_string().contains("width 70000 px does not fit"), "{e}");
    }

    #[test]
    fn a_missing_file_is_an_open_error() {
        let dir = TestDir::new("intr-absent");
        let e = read_intrinsics(&dir.path("absent.json")).unwrap_err();
        assert!(matches!(e, IoError::Open { .. }), "{e:?}");
    }

    #[test]
    fn a_principal_point_far_outside_the_image_is_a_format_error() {
        let dir = TestDir::new("intr-pp");
        let e = read_err(
            &dir,
            "ppx.json",
            &FLAT.replace(r#""ppx":434.6"#, r#""ppx":1e30"#),
        );
        assert!(matches!(e, IoError::Format { .. }), "{e:?}");
        assert!(
            e.to_string()
                .contains("ppx 1e30 px lies far outside the 848 px wide image"),
            "{e}"
        );
        let e = read_err(
            &dir,
            "ppy.json",
            &FLAT.replace(r#""ppy":242.1"#, r#""ppy":-481"#),
        );
        assert!(
            e.to_string()
                .contains("ppy -481 px lies far outside the 480 px high image"),
            "{e}"
        );
        // Off-centre but within one image size: accepted (a crop keeps the full frame's point).
        let k = read_intrinsics(&dir.file(
            "crop.json",
            FLAT.replace(r#""ppx":434.6"#, r#""ppx":-800"#).as_bytes(),
        ));
        assert_eq!(k.unwrap().ppx_px, -800.0);
    }
}
