//! The drawing surface shared by every figure: a font check, an RGB buffer that plotters draws
//! into, and the palette PNG it becomes.

use std::collections::HashMap;
use std::path::Path;
use std::sync::OnceLock;

use anyhow::{anyhow, Context};
use plotters::coord::Shift;
use plotters::prelude::*;

/// The font family every figure uses (registered by [`check_font`]).
pub(crate) const FAMILY: FontFamily<'static> = FontFamily::SansSerif;

/// Names a TrueType/OpenType font file for the figures, instead of the search in
/// [`FONT_CANDIDATES`].
pub const FONT_ENV: &str = "MOUTHPOSE_FONT";

/// Where [`check_font`] looks for a sans-serif font, in order (regular, bold): Debian/Ubuntu's
/// `fonts-dejavu-core` first, then other distributions' DejaVu, Liberation, FreeFont, macOS and
/// Windows fonts.
pub const FONT_CANDIDATES: [(&str, &str); 9] = [
    (
        "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
        "/usr/share/fonts/truetype/dejavu/DejaVuSans-Bold.ttf",
    ),
    (
        "/usr/share/fonts/dejavu/DejaVuSans.ttf",
        "/usr/share/fonts/dejavu/DejaVuSans-Bold.ttf",
    ),
    (
        "/usr/share/fonts/dejavu-sans-fonts/DejaVuSans.ttf",
        "/usr/share/fonts/dejavu-sans-fonts/DejaVuSans-Bold.ttf",
    ),
    (
        "/usr/share/fonts/TTF/DejaVuSans.ttf",
        "/usr/share/fonts/TTF/DejaVuSans-Bold.ttf",
    ),
    (
        "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
        "/usr/share/fonts/truetype/liberation/LiberationSans-Bold.ttf",
    ),
    (
        "/usr/share/fonts/truetype/freefont/FreeSans.ttf",
        "/usr/share/fonts/truetype/freefont/FreeSansBold.ttf",
    ),
    (
        "/System/Library/Fonts/Supplemental/Arial.ttf",
        "/System/Library/Fonts/Supplemental/Arial Bold.ttf",
    ),
    ("/Library/Fonts/Arial.ttf", "/Library/Fonts/Arial Bold.ttf"),
    (
        "C:\\Windows\\Fonts\\arial.ttf",
        "C:\\Windows\\Fonts\\arialbd.ttf",
    ),
];

/// Reads `path` and registers it as the figures' font in `style`.
fn register(path: &Path, style: FontStyle) -> Result<(), String> {
    let bytes =
        std::fs::read(path).map_err(|e| format!("{}: cannot read ({e})", path.display()))?;
    // plotters keeps fonts for the whole process; one or two files, read once.
    let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
    plotters::style::register_font(FAMILY.as_str(), style, bytes)
        .map_err(|_| format!("{}: not a TrueType or OpenType font", path.display()))
}

fn find_and_register() -> Result<(), String> {
    if let Some(path) = std::env::var_os(FONT_ENV) {
        return register(Path::new(&path), FontStyle::Normal)
            .map_err(|e| format!("{FONT_ENV}: {e}"));
    }
    for (regular, bold) in FONT_CANDIDATES {
        if Path::new(regular).is_file() {
            register(Path::new(regular), FontStyle::Normal)?;
            // Without a bold face, bold text falls back to the regular one.
            if Path::new(bold).is_file() {
                let _ = register(Path::new(bold), FontStyle::Bold);
            }
            return Ok(());
        }
    }
    Err(format!(
        "figures need a TrueType font and none was found (looked for {}); on Debian/Ubuntu \
         apt-get install fonts-dejavu-core, or set {FONT_ENV}=/path/to/font.ttf",
        FONT_CANDIDATES[0].0
    ))
}

/// Finds and loads the figures' font (the file [`FONT_ENV`] names, else the first of
/// [`FONT_CANDIDATES`] present), so that a missing font is one clear error before any figure is
/// drawn. Text is rasterised in-process (plotters' `ab_glyph`): no fontconfig or FreeType.
/// The answer is found once per process.
pub fn check_font() -> anyhow::Result<()> {
    static FOUND: OnceLock<Result<(), String>> = OnceLock::new();
    FOUND
        .get_or_init(find_and_register)
        .clone()
        .map_err(|e| anyhow!(e))
}

/// An RGB drawing area over a caller's buffer.
pub(crate) type Area<'b> = DrawingArea<BitMapBackend<'b>, Shift>;

/// Draws a `size_px` (width, height) figure with `draw` on white and writes it to `path` as PNG.
pub(crate) fn render(
    path: &Path,
    size_px: (u32, u32),
    draw: impl FnOnce(&Area<'_>) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    check_font()?;
    let (w, h) = size_px;
    let mut rgb = vec![255u8; 3 * w as usize * h as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, size_px).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        draw(&root)?;
        root.present().map_err(plot_err)?;
    }
    write_png(path, w, h, &rgb)
        .with_context(|| format!("{}: cannot write the figure", path.display()))
}

/// Colours of a palette PNG.
const PALETTE_SIZE: usize = 256;

/// A figure's pixels as an 8-bit palette: exact when it has at most [`PALETTE_SIZE`] colours;
/// otherwise the most frequent ones, every other colour (anti-aliased edges) mapped to the
/// nearest. Returns (palette as RGB triples, one index per pixel).
pub(crate) fn to_palette(rgb: &[u8]) -> (Vec<u8>, Vec<u8>) {
    let mut count: HashMap<[u8; 3], u32> = HashMap::new();
    for p in rgb.chunks_exact(3) {
        *count.entry([p[0], p[1], p[2]]).or_insert(0) += 1;
    }
    let mut by_use: Vec<([u8; 3], u32)> = count.into_iter().collect();
    by_use.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
    let palette: Vec<[u8; 3]> = by_use.iter().take(PALETTE_SIZE).map(|c| c.0).collect();
    let index: HashMap<[u8; 3], u8> = by_use
        .iter()
        .map(|(c, _)| {
            let nearest = palette
                .iter()
                .enumerate()
                .min_by_key(|(_, p)| {
                    (0..3)
                        .map(|i| (i32::from(p[i]) - i32::from(c[i])).pow(2))
                        .sum::<i32>()
                })
                .map_or(0, |(i, _)| i as u8);
            (*c, nearest)
        })
        .collect();
    let pixels = rgb
        .chunks_exact(3)
        .map(|p| index.get(&[p[0], p[1], p[2]]).copied().unwrap_or(0))
        .collect();
    (palette.into_iter().flatten().collect(), pixels)
}

/// Writes `rgb` (`width x height` pixels) as a palette PNG: a figure is a few flat colours,
/// and a palette keeps it to about a third of the RGB file.
fn write_png(path: &Path, width: u32, height: u32, rgb: &[u8]) -> anyhow::Result<()> {
    let (palette, pixels) = to_palette(rgb);
    let file = std::fs::File::create(path)?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), width, height);
    enc.set_color(png::ColorType::Indexed);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_palette(palette);
    enc.set_compression(png::Compression::High);
    let mut writer = enc.write_header()?;
    writer.write_image_data(&pixels)?;
    writer.finish()?;
    Ok(())
}

/// A plotters error as an `anyhow` error (its backend error type borrows the buffer).
pub(crate) fn plot_err<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow!("drawing the figure: {e}")
}

/// Ten distinct series colours (matplotlib's `tab10`).
pub(crate) const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// The colour of series `index`.
pub(crate) fn series_colour(index: usize) -> RGBColor {
    PALETTE[index % PALETTE.len()]
}

/// The smallest "nice" number (1, 2, 2.5, 5 times a power of ten) at or above `v` (> 0).
pub(crate) fn nice_ceil(v: f64) -> f64 {
    if !(v.is_finite() && v > 0.0) {
        return 1.0;
    }
    let p = 10f64.powf(v.log10().floor());
    [1.0, 2.0, 2.5, 5.0, 10.0]
        .into_iter()
        .map(|m| m * p)
        .find(|c| *c >= v * (1.0 - 1e-12))
        .unwrap_or(10.0 * p)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_palette_is_exact_for_few_colours_and_nearest_for_many() {
        let rgb = [255, 255, 255, 220, 40, 40, 255, 255, 255];
        let (pal, px) = to_palette(&rgb);
        assert_eq!(pal, vec![255, 255, 255, 220, 40, 40]);
        assert_eq!(px, vec![0, 1, 0]);
        // 300 grey levels, white most used: the rarest map to a near grey, never far.
        let mut many: Vec<u8> = vec![255; 3 * 1000];
        for i in 0..300u32 {
            let g = (i * 255 / 299) as u8;
            many.extend([g, g, g.saturating_sub(1)]);
        }
        let (pal, px) = to_palette(&many);
        assert_eq!(pal.len(), 3 * PALETTE_SIZE);
        for (p, i) in many.chunks_exact(3).zip(&px) {
            let q = &pal[3 * *i as usize..3 * *i as usize + 3];
            assert!((0..3).all(|k| (i32::from(p[k]) - i32::from(q[k])).abs() <= 2));
        }
    }

    #[test]
    fn nice_ceil_rounds_up_to_1_2_2_5_5() {
        assert_eq!(nice_ceil(0.7), 1.0);
        assert_eq!(nice_ceil(1.0), 1.0);
        assert_eq!(nice_ceil(1.3), 2.0);
        assert_eq!(nice_ceil(23.0), 25.0);
        assert_eq!(nice_ceil(26.0), 50.0);
        assert_eq!(nice_ceil(51.0), 100.0);
        assert_eq!(nice_ceil(f64::NAN), 1.0);
        assert_eq!(nice_ceil(-3.0), 1.0);
    }
}
