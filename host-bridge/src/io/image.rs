//! Depth and mask frames as PNG files (the `png` crate), and RGB figures.
//!
//! A depth frame is a 16-bit grayscale PNG of raw depth counts, as `rs-save-to-disk` and
//! `cv2.imwrite` write them; multiply a count by
//! [`Intrinsics::depth_unit_mm`](mouthpose_kernel::camera::Intrinsics::depth_unit_mm) for
//! millimetres (0.1 mm per count on the D405). A mask is the segmentation network's mouth mask
//! at the same size, any nonzero pixel being mouth.

use std::fs::File;
use std::io::{BufReader, Write};
use std::path::Path;

use png::{BitDepth, ColorType, Transformations};

use super::error::{IoError, Result};

/// A depth frame: one raw depth count per pixel, row-major.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DepthImage {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width * height` depth counts, row-major: pixel (u, v) is `data[v * width + u]`.
    /// One count is `depth_unit_mm` millimetres (0.1 mm on the D405); 0 means no measurement.
    pub data: Vec<u16>,
}

/// A segmentation mask: one byte per pixel, row-major; nonzero means mouth.
///
/// [`read_mask_png`] gives only 0 and 255; other nonzero values mean mouth too.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MaskImage {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width * height` mask values, row-major: pixel (u, v) is `data[v * width + u]`.
    pub data: Vec<u8>,
}

impl DepthImage {
    /// Row `v_px` (`width` counts), or `None` past the last row or if `data` is too short.
    #[must_use]
    pub fn row(&self, v_px: u32) -> Option<&[u16]> {
        row_of(&self.data, self.width, self.height, v_px)
    }
}

impl MaskImage {
    /// Row `v_px` (`width` values), or `None` past the last row or if `data` is too short.
    #[must_use]
    pub fn row(&self, v_px: u32) -> Option<&[u8]> {
        row_of(&self.data, self.width, self.height, v_px)
    }
}

fn row_of<T>(data: &[T], width: u32, height: u32, v_px: u32) -> Option<&[T]> {
    if v_px >= height {
        return None;
    }
    let w = usize::try_from(width).ok()?;
    let start = usize::try_from(v_px).ok()?.checked_mul(w)?;
    data.get(start..start.checked_add(w)?)
}

/// Reads a depth frame from a 16-bit grayscale PNG (interlaced or not).
///
/// # Errors
/// [`IoError::Format`] for any other kind of PNG, naming what was found: an 8-bit image is
/// usually a visualisation that has lost the depth values, and a colour image a colourised
/// depth map. [`IoError::Png`] for a corrupt or truncated PNG, [`IoError::Open`] /
/// [`IoError::Read`] from the operating system.
pub fn read_depth_png(path: &Path) -> Result<DepthImage> {
    let mut reader = open_png(path, Transformations::IDENTITY)?;
    let (color, depth) = reader.output_color_type();
    if color != ColorType::Grayscale || depth != BitDepth::Sixteen {
        let hint = match (color, depth) {
            (ColorType::Grayscale, _) => " (a depth visualisation? the raw counts need 16 bits)",
            (_, _) => " (a colourised depth map? raw depth is one 16-bit channel)",
        };
        return Err(IoError::format(
            path,
            format!(
                "depth PNG must be 16-bit grayscale, found {}{hint}",
                describe(color, depth)
            ),
        ));
    }
    let (width, height, bytes) = decode(path, &mut reader)?;
    let data = bytes
        .chunks_exact(2)
        .map(|b| u16::from_be_bytes([b[0], b[1]]))
        .collect();
    Ok(DepthImage {
        width,
        height,
        data,
    })
}

/// Reads a mask PNG and normalises it to 0 (background) and 255 (mouth).
///
/// Grayscale of any bit depth (1, 2, 4, 8, 16), grayscale + alpha, RGB, RGBA and palette images
/// are accepted. A pixel is mouth when any of its colour channels (gray, or red, green or blue)
/// is nonzero; alpha is ignored, so a fully transparent but coloured pixel is still mouth.
///
/// # Errors
/// [`IoError::Png`] for a corrupt or truncated PNG, [`IoError::Open`] / [`IoError::Read`] from
/// the operating system.
pub fn read_mask_png(path: &Path) -> Result<MaskImage> {
    // EXPAND: palette to RGB(A), 1/2/4-bit gray to 8 bits, tRNS to an alpha channel. 16-bit
    // samples are kept (stripping them to 8 bits would turn a value of 1 into 0).
    let mut reader = open_png(path, Transformations::EXPAND)?;
    let (color, depth) = reader.output_color_type();
    let (samples, colour_samples) = match color {
        ColorType::Grayscale => (1, 1),
        ColorType::GrayscaleAlpha => (2, 1),
        ColorType::Rgb => (3, 3),
        ColorType::Rgba => (4, 3),
        ColorType::Indexed => {
            return Err(IoError::format(
                path,
                "palette mask was not expanded to RGB by the decoder",
            ))
        }
    };
    let sample_bytes = if depth == BitDepth::Sixteen { 2 } else { 1 };
    let (width, height, bytes) = decode(path, &mut reader)?;
    let pixel_bytes = samples * sample_bytes;
    let colour_bytes = colour_samples * sample_bytes;
    let data = bytes
        .chunks_exact(pixel_bytes)
        .map(|px| {
            if px[..colour_bytes].iter().any(|&b| b != 0) {
                255
            } else {
                0
            }
        })
        .collect();
    Ok(MaskImage {
        width,
        height,
        data,
    })
}

/// Reads a depth frame and its mask, and checks that they are the same size.
///
/// # Errors
/// Those of [`read_depth_png`] and [`read_mask_png`], and [`IoError::Shape`] (on the depth
/// path, naming both files and both sizes) when the sizes differ.
pub fn read_depth_frame(depth: &Path, mask: &Path) -> Result<(DepthImage, MaskImage)> {
    let d = read_depth_png(depth)?;
    let m = read_mask_png(mask)?;
    if (d.width, d.height) != (m.width, m.height) {
        return Err(IoError::shape(
            depth,
            format!(
                "depth image is {}x{} px but mask {} is {}x{} px",
                d.width,
                d.height,
                mask.display(),
                m.width,
                m.height
            ),
        ));
    }
    Ok((d, m))
}

/// Writes a depth frame as a 16-bit grayscale PNG of the raw counts.
///
/// # Errors
/// [`IoError::Shape`] if `data` does not hold `width * height` counts or the image is empty
/// (nothing is written then); [`IoError::Create`] / [`IoError::Write`] from the operating system.
pub fn write_depth_png(path: &Path, image: &DepthImage) -> Result<()> {
    check_len(path, image.data.len(), image.width, image.height, 1)?;
    let bytes: Vec<u8> = image.data.iter().flat_map(|d| d.to_be_bytes()).collect();
    write_png(
        path,
        image.width,
        image.height,
        ColorType::Grayscale,
        BitDepth::Sixteen,
        &bytes,
    )
}

/// Writes a mask as an 8-bit grayscale PNG with 0 for background and 255 for every nonzero
/// (mouth) value, so that the file is viewable and reads back through [`read_mask_png`]
/// unchanged.
///
/// # Errors
/// As [`write_depth_png`].
pub fn write_mask_png(path: &Path, image: &MaskImage) -> Result<()> {
    check_len(path, image.data.len(), image.width, image.height, 1)?;
    let bytes: Vec<u8> = image
        .data
        .iter()
        .map(|&m| if m != 0 { 255 } else { 0 })
        .collect();
    write_png(
        path,
        image.width,
        image.height,
        ColorType::Grayscale,
        BitDepth::Eight,
        &bytes,
    )
}

/// Writes an 8-bit sRGB image (figures, overlays). `rgb` holds `width * height` pixels,
/// row-major, 3 bytes (red, green, blue) each.
///
/// # Errors
/// As [`write_depth_png`], with `rgb` needing `3 * width * height` bytes.
pub fn write_rgb_png(path: &Path, width: u32, height: u32, rgb: &[u8]) -> Result<()> {
    check_len(path, rgb.len(), width, height, 3)?;
    write_png(path, width, height, ColorType::Rgb, BitDepth::Eight, rgb)
}

fn describe(color: ColorType, depth: BitDepth) -> String {
    let colour = match color {
        ColorType::Grayscale => "grayscale",
        ColorType::GrayscaleAlpha => "grayscale+alpha",
        ColorType::Rgb => "RGB",
        ColorType::Rgba => "RGBA",
        ColorType::Indexed => "palette",
    };
    format!("{}-bit {colour}", depth as u8)
}

fn open_png(path: &Path, transform: Transformations) -> Result<png::Reader<BufReader<File>>> {
    let file = File::open(path).map_err(|e| IoError::open(path, e))?;
    let mut decoder = png::Decoder::new(BufReader::new(file));
    decoder.set_transformations(transform);
    decoder.read_info().map_err(|e| decoding_error(path, e))
}

/// Largest decoded image accepted, bytes (256 MiB: a 16-bit 11,585 x 11,585 px frame; a D405
/// depth frame is at most 1280 x 720 x 2 bytes = 1.8 MiB). A header claiming more is refused
/// before anything is allocated, so a 100-byte file cannot ask for gigabytes.
pub const MAX_IMAGE_BYTES: usize = 256 << 20;

/// Decodes the first frame: (width, height, sample bytes in the reader's output format).
fn decode(path: &Path, reader: &mut png::Reader<BufReader<File>>) -> Result<(u32, u32, Vec<u8>)> {
    let (width, height) = (reader.info().width, reader.info().height);
    let size = reader
        .output_buffer_size()
        .filter(|&n| n <= MAX_IMAGE_BYTES)
        .ok_or_else(|| {
            IoError::format(
                path,
                format!(
                    "image of {width}x{height} px is too large (more than {} MiB decoded)",
                    MAX_IMAGE_BYTES >> 20
                ),
            )
        })?;
    let mut buf = vec![0; size];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| decoding_error(path, e))?;
    buf.truncate(info.buffer_size());
    Ok((info.width, info.height, buf))
}

fn decoding_error(path: &Path, e: png::DecodingError) -> IoError {
    match e {
        png::DecodingError::IoError(io) if io.kind() == std::io::ErrorKind::UnexpectedEof => {
            IoError::png(path, "file ends early (truncated PNG)")
        }
        png::DecodingError::IoError(io) => IoError::read(path, io),
        other => IoError::png(path, other.to_string()),
    }
}

/// Checks that a buffer of `len` values holds `width * height` pixels of `per_pixel` values.
fn check_len(path: &Path, len: usize, width: u32, height: u32, per_pixel: usize) -> Result<()> {
    if width == 0 || height == 0 {
        return Err(IoError::shape(
            path,
            format!("cannot write an empty {width}x{height} px image"),
        ));
    }
    let needed = (width as usize)
        .checked_mul(height as usize)
        .and_then(|n| n.checked_mul(per_pixel))
        .ok_or_else(|| IoError::shape(path, format!("{width}x{height} px is too large")))?;
    if len != needed {
        return Err(IoError::shape(
            path,
            format!("pixel buffer holds {len} values but {width}x{height} px needs {needed}"),
        ));
    }
    Ok(())
}

/// Encodes in memory, then writes the file, so that encoder and OS errors are told apart and
/// no half-encoded image is left behind by an encoder error.
fn write_png(
    path: &Path,
    width: u32,
    height: u32,
    color: ColorType,
    depth: BitDepth,
    bytes: &[u8],
) -> Result<()> {
    let mut encoded = Vec::new();
    let mut encoder = png::Encoder::new(&mut encoded, width, height);
    encoder.set_color(color);
    encoder.set_depth(depth);
    encoder
        .write_header()
        .and_then(|mut w| {
            w.write_image_data(bytes)?;
            w.finish()
        })
        .map_err(|e| IoError::png(path, format!("cannot encode: {e}")))?;
    let mut file = File::create(path).map_err(|e| IoError::create(path, e))?;
    file.write_all(&encoded)
        .and_then(|()| file.sync_all())
        .map_err(|e| IoError::write(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::testdir::TestDir;

    /// Encodes `bytes` as a PNG of the given kind, straight through the `png` crate.
    fn png_file(
        dir: &TestDir,
        name: &str,
        w: u32,
        h: u32,
        kind: (ColorType, BitDepth),
        bytes: &[u8],
    ) -> std::path::PathBuf {
        png_with(dir, name, w, h, kind, bytes, |_| {})
    }

    fn png_with(
        dir: &TestDir,
        name: &str,
        w: u32,
        h: u32,
        (color, depth): (ColorType, BitDepth),
        bytes: &[u8],
        configure: impl FnOnce(&mut png::Encoder<'_, &mut Vec<u8>>),
    ) -> std::path::PathBuf {
        let mut out = Vec::new();
        {
            let mut e = png::Encoder::new(&mut out, w, h);
            e.set_color(color);
            e.set_depth(depth);
            configure(&mut e);
            let mut wr = e.write_header().unwrap();
            wr.write_image_data(bytes).unwrap();
            wr.finish().unwrap();
        }
        dir.file(name, &out)
    }

    #[test]
    fn depth_round_trips_every_count() {
        let dir = TestDir::new("png-depth");
        let data: Vec<u16> = (0..7 * 5)
            .map(|i: u32| (i * 1873 % 65536) as u16)
            .chain([0, u16::MAX])
            .collect();
        let image = DepthImage {
            width: 37,
            height: 1,
            data,
        };
        let p = dir.path("d.png");
        write_depth_png(&p, &image).unwrap();
        assert_eq!(read_depth_png(&p).unwrap(), image);
        let image = DepthImage {
            width: 3,
            height: 2,
            data: vec![1, 2, 3, 40000, 0, 65535],
        };
        write_depth_png(&p, &image).unwrap();
        let back = read_depth_png(&p).unwrap();
        assert_eq!(back, image);
        assert_eq!(back.row(1), Some(&[40000, 0, 65535][..]));
        assert_eq!(back.row(2), None);
    }

    #[test]
    fn eight_bit_and_colour_depth_images_are_rejected_with_what_was_found() {
        let dir = TestDir::new("png-depth-8bit");
        let p = png_file(
            &dir,
            "d8.png",
            2,
            2,
            (ColorType::Grayscale, BitDepth::Eight),
            &[1, 2, 3, 4],
        );
        let e = read_depth_png(&p).unwrap_err();
        assert!(matches!(e, IoError::Format { .. }), "{e:?}");
        let msg = e.to_string();
        assert!(msg.starts_with(&format!("{}: ", p.display())), "{msg}");
        assert!(
            msg.contains("must be 16-bit grayscale, found 8-bit grayscale"),
            "{msg}"
        );
        let p = png_file(
            &dir,
            "rgb.png",
            1,
            1,
            (ColorType::Rgb, BitDepth::Eight),
            &[1, 2, 3],
        );
        let msg = read_depth_png(&p).unwrap_err().to_string();
        assert!(
            msg.contains("found 8-bit RGB (a colourised depth map?"),
            "{msg}"
        );
        let p = png_file(
            &dir,
            "ga16.png",
            1,
            1,
            (ColorType::GrayscaleAlpha, BitDepth::Sixteen),
            &[0, 1, 0, 2],
        );
        let msg = read_depth_png(&p).unwrap_err().to_string();
        assert!(msg.contains("found 16-bit grayscale+alpha"), "{msg}");
    }

    #[test]
    fn mask_round_trips_normalised_to_0_and_255() {
        let dir = TestDir::new("png-mask");
        let p = dir.path("m.png");
        let mask = MaskImage {
            width: 3,
            height: 2,
            data: vec![0, 1, 255, 7, 0, 0],
        };
        write_mask_png(&p, &mask).unwrap();
        let back = read_mask_png(&p).unwrap();
        assert_eq!(
            back,
            MaskImage {
                width: 3,
                height: 2,
                data: vec![0, 255, 255, 255, 0, 0]
            }
        );
        assert_eq!(back.row(0), Some(&[0, 255, 255][..]));
        // Writing the normalised mask again is a fixed point.
        write_mask_png(&p, &back).unwrap();
        assert_eq!(read_mask_png(&p).unwrap(), back);
    }

    #[test]
    fn masks_of_every_gray_bit_depth_and_colour_type_read_alike() {
        let dir = TestDir::new("png-mask-kinds");
        // Four pixels in a row: background, mouth, mouth, background.
        let want = vec![0, 255, 255, 0];
        let cases: Vec<(&str, (ColorType, BitDepth), Vec<u8>)> = vec![
            (
                "g1",
                (ColorType::Grayscale, BitDepth::One),
                vec![0b0110_0000],
            ),
            (
                "g2",
                (ColorType::Grayscale, BitDepth::Two),
                vec![0b0001_1100],
            ),
            (
                "g4",
                (ColorType::Grayscale, BitDepth::Four),
                vec![0x01, 0xF0],
            ),
            (
                "g8",
                (ColorType::Grayscale, BitDepth::Eight),
                vec![0, 1, 200, 0],
            ),
            // 16-bit: a value of 1 (only the low byte set) is mouth, not lost to 8-bit stripping.
            (
                "g16",
                (ColorType::Grayscale, BitDepth::Sixteen),
                vec![0, 0, 0, 1, 1, 0, 0, 0],
            ),
            // Alpha alone never makes mouth; a colour value does even when fully transparent.
            (
                "ga8",
                (ColorType::GrayscaleAlpha, BitDepth::Eight),
                vec![0, 255, 9, 255, 9, 0, 0, 255],
            ),
            (
                "ga16",
                (ColorType::GrayscaleAlpha, BitDepth::Sixteen),
                vec![0, 0, 255, 255, 0, 1, 0, 0, 2, 0, 0, 0, 0, 0, 1, 1],
            ),
            (
                "rgb8",
                (ColorType::Rgb, BitDepth::Eight),
                vec![0, 0, 0, 255, 0, 0, 0, 0, 1, 0, 0, 0],
            ),
            (
                "rgba8",
                (ColorType::Rgba, BitDepth::Eight),
                vec![0, 0, 0, 255, 0, 3, 0, 255, 0, 0, 4, 0, 0, 0, 0, 9],
            ),
            (
                "rgb16",
                (ColorType::Rgb, BitDepth::Sixteen),
                [
                    vec![0; 6],
                    vec![0, 0, 0, 1, 0, 0],
                    vec![1, 0, 0, 0, 0, 0],
                    vec![0; 6],
                ]
                .concat(),
            ),
        ];
        for (name, kind, bytes) in &cases {
            let p = png_file(&dir, &format!("{name}.png"), 4, 1, *kind, bytes);
            let m = read_mask_png(&p).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!((m.width, m.height), (4, 1), "{name}");
            assert_eq!(m.data, want, "{name}");
        }
        // A palette image whose entry 1 is black counts as background: colour decides, not index.
        let p = png_with(
            &dir,
            "pal.png",
            4,
            1,
            (ColorType::Indexed, BitDepth::Eight),
            &[0, 1, 2, 0],
            |e| {
                e.set_palette(vec![0, 0, 0, 0, 0, 0, 255, 255, 255]);
            },
        );
        assert_eq!(read_mask_png(&p).unwrap().data, vec![0, 0, 255, 0]);
    }

    #[test]
    fn frame_of_matching_sizes_reads_and_mismatch_names_both_files() {
        let dir = TestDir::new("png-frame");
        let depth = DepthImage {
            width: 4,
            height: 3,
            data: (0..12).collect(),
        };
        let dp = dir.path("depth.png");
        write_depth_png(&dp, &depth).unwrap();
        let mask = MaskImage {
            width: 4,
            height: 3,
            data: vec![1; 12],
        };
        let mp = dir.path("mask.png");
        write_mask_png(&mp, &mask).unwrap();
        let (d, m) = read_depth_frame(&dp, &mp).unwrap();
        assert_eq!(d, depth);
        assert_eq!(m.data, vec![255; 12]);

        let other = dir.path("small.png");
        write_mask_png(
            &other,
            &MaskImage {
                width: 5,
                height: 3,
                data: vec![0; 15],
            },
        )
        .unwrap();
        let e = read_depth_frame(&dp, &other).unwrap_err();
        assert!(matches!(e, IoError::Shape { .. }), "{e:?}");
        let msg = e.to_string();
        assert_eq!(
            msg,
            format!(
                "{}: depth image is 4x3 px but mask {} is 5x3 px",
                dp.display(),
                other.display()
            )
        );
    }

    #[test]
    fn rgb_round_trips_through_the_png_crate() {
        let dir = TestDir::new("png-rgb");
        let p = dir.path("fig.png");
        let rgb: Vec<u8> = (0..2 * 3 * 3).map(|i| (i * 13) as u8).collect();
        write_rgb_png(&p, 2, 3, &rgb).unwrap();
        let mut reader = open_png(&p, Transformations::IDENTITY).unwrap();
        assert_eq!(
            reader.output_color_type(),
            (ColorType::Rgb, BitDepth::Eight)
        );
        let (w, h, bytes) = decode(&p, &mut reader).unwrap();
        assert_eq!((w, h, bytes), (2, 3, rgb));
    }

    #[test]
    fn writers_reject_buffers_of_the_wrong_length_and_empty_images() {
        let dir = TestDir::new("png-shape");
        let p = dir.path("x.png");
        let e = write_depth_png(
            &p,
            &DepthImage {
                width: 3,
                height: 2,
                data: vec![0; 5],
            },
        )
        .unwrap_err();
        assert!(
            e.to_string().contains("holds 5 values but 3x2 px needs 6"),
            "{e}"
        );
        let e = write_mask_png(
            &p,
            &MaskImage {
                width: 0,
                height: 2,
                data: vec![],
            },
        )
        .unwrap_err();
        assert!(
            matches!(e, IoError::Shape { .. }) && e.to_string().contains("empty 0x2"),
            "{e}"
        );
        let e = write_rgb_png(&p, 2, 2, &[0; 4]).unwrap_err();
        assert!(
            e.to_string().contains("holds 4 values but 2x2 px needs 12"),
            "{e}"
        );
        assert!(!p.exists(), "nothing written on a shape error");
    }

    #[test]
    fn corrupt_truncated_and_missing_pngs_are_reported() {
        let dir = TestDir::new("png-corrupt");
        let e = read_mask_png(&dir.file("g.png", b"definitely not a png file")).unwrap_err();
        assert!(matches!(e, IoError::Png { .. }), "{e:?}");
        let good = dir.path("good.png");
        write_depth_png(
            &good,
            &DepthImage {
                width: 64,
                height: 64,
                data: (0..4096).collect(),
            },
        )
        .unwrap();
        let bytes = std::fs::read(&good).unwrap();
        let cut = dir.file("cut.png", &bytes[..bytes.len() / 2]);
        let e = read_depth_png(&cut).unwrap_err();
        assert!(matches!(e, IoError::Png { .. }), "{e:?}");
        assert!(
            e.to_string()
                .starts_with(&format!("{}: PNG: ", cut.display())),
            "{e}"
        );
        let e = read_depth_png(&dir.path("absent.png")).unwrap_err();
        assert!(matches!(e, IoError::Open { .. }), "{e:?}");
    }

    /// A PNG whose header claims `w` x `h` px but whose data is a few bytes.
    fn lying_png(w: u32, h: u32, bit_depth: u8, colour_type: u8) -> Vec<u8> {
        fn chunk(out: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]) {
            out.extend_from_slice(&(data.len() as u32).to_be_bytes());
            let start = out.len();
            out.extend_from_slice(kind);
            out.extend_from_slice(data);
            let crc = crc32(&out[start..]);
            out.extend_from_slice(&crc.to_be_bytes());
        }
        fn crc32(bytes: &[u8]) -> u32 {
            let mut c = !0u32;
            for &b in bytes {
                c ^= u32::from(b);
                for _ in 0..8 {
                    c = if c & 1 != 0 {
                        0xEDB8_8320 ^ (c >> 1)
                    } else {
                        c >> 1
                    };
                }
            }
            !c
        }
        let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
        let mut ihdr = Vec::new();
        ihdr.extend_from_slice(&w.to_be_bytes());
        ihdr.extend_from_slice(&h.to_be_bytes());
        ihdr.extend_from_slice(&[bit_depth, colour_type, 0, 0, 0]);
        chunk(&mut out, b"IHDR", &ihdr);
        // A zlib stream holding two zero bytes: header, one stored block, Adler-32.
        chunk(
            &mut out,
            b"IDAT",
            &[
                0x78, 0x01, 0x01, 0x02, 0x00, 0xfd, 0xff, 0, 0, 0x00, 0x02, 0x00, 0x01,
            ],
        );
        chunk(&mut out, b"IEND", &[]);
        out
    }

    #[test]
    fn a_header_claiming_a_giant_image_is_refused_before_allocating() {
        let dir = TestDir::new("png-giant");
        let p = dir.file("giant.png", &lying_png(60_000, 60_000, 16, 0));
        let e = read_depth_png(&p).unwrap_err();
        assert!(matches!(e, IoError::Format { .. }), "{e:?}");
        assert!(e.to_string().contains("60000x60000 px is too large"), "{e}");
        let e = read_mask_png(&dir.file("giant-mask.png", &lying_png(30_000, 30_000, 8, 6)))
            .unwrap_err();
        assert!(e.to_string().contains("30000x30000 px is too large"), "{e}");
        // A small image with the same lie about its data is a plain truncation error.
        let e = read_depth_png(&dir.file("small.png", &lying_png(64, 64, 16, 0))).unwrap_err();
        assert!(matches!(e, IoError::Png { .. }), "{e:?}");
    }
}
