//! PLY point clouds: a streaming reader for the vertex positions of any PLY file, and writers
//! for plain and coloured clouds.
//!
//! # Why a hand-written reader
//!
//! `ply-rs-bw` 4.0.1 (the maintained fork of `ply-rs`) was evaluated against the cases this
//! reader must handle and was not used, because:
//! - its ASCII grammar accepts only `[+-]digits[.digits][e..]`, so `nan`, `-nan`, `inf` (which
//!   Open3D, PCL and C `printf` write for invalid points) and `.5` / `2.` are parse errors, while
//!   NaN coordinates must reach the kernel, which counts them;
//! - it silently accepts an ASCII line with more values than the element has properties, so a
//!   header whose counts are wrong can go unnoticed;
//! - it needs Rust 1.87 (edition 2024) where the workspace promises 1.85, and brings `peg`,
//!   `indexmap` and `byteorder`, plus a map allocation per vertex in its generic reader;
//! - its errors are multi-line parser dumps.
//!
//! It did handle big-endian bodies, list properties, elements before the vertex element and
//! truncated binary bodies correctly. The format is small (a text header, then fixed-layout
//! records or one text line per element), so the reader below is about as long as the glue
//! the crate would have needed.
//!
//! # What is read
//!
//! The header's `format` (`ascii`, `binary_little_endian`, `binary_big_endian`), its elements and
//! their properties (the 8 scalar types under either name, `char`/`int8` ... `double`/`float64`,
//! and `list` properties). `comment` and `obj_info` lines are skipped. Only the `vertex`
//! element's `x`, `y`, `z` are kept, converted to `f32`; every other property and element
//! (normals, colours, faces, edges, PCL's `camera` and `range_grid`, before or after the
//! vertices) is read past and checked for shape. The whole body is read, so a header whose
//! counts disagree with the body is reported, not half-read. NaN and infinite coordinates are
//! passed through unchanged.

use std::fs::File;
use std::io::{self, BufRead, BufReader, BufWriter, Read, Write};
use std::path::Path;

use super::error::{IoError, Result};

/// Longest header accepted, in bytes: real headers are well under 2 KiB, and the limit stops a
/// garbage file without line breaks from being read whole as "the header".
const MAX_HEADER_BYTES: u64 = 1 << 20;

/// Most points reserved up front from the header's count (a garbage count must not allocate
/// gigabytes before the body proves it); larger clouds still load, growing as they are read.
const MAX_PREALLOCATED_POINTS: usize = 1 << 20;

/// Most vertices a cloud may declare: 16,777,216 (192 MiB of `f32` x/y/z once read). A D405
/// frame has at most 1280 x 720 = 921,600 pixels; a header declaring more than this is either
/// wrong or not a mouth cloud, and reading it would hold gigabytes.
pub const MAX_VERTICES: usize = 1 << 24;

/// Body encoding of a PLY file written by [`write_ply`] and [`write_ply_colored`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlyFormat {
    /// `format ascii 1.0`: one text line per point, shortest round-trip decimal for each value.
    Ascii,
    /// `format binary_little_endian 1.0`: 12 bytes per point (15 with colour).
    BinaryLittleEndian,
}

/// Reads the `x`, `y`, `z` of every vertex of a PLY file, in file order.
///
/// Accepts ASCII, binary little-endian and binary big-endian files; coordinates of any numeric
/// type; and any other properties and elements, which are skipped (see the module docs).
/// The values are returned as stored, converted to `f32`: this project's clouds are in
/// millimetres in the camera frame, but the reader does not rescale anything. NaN and infinite
/// coordinates are passed through.
///
/// An empty vertex element (`element vertex 0`) gives an empty `Vec`.
///
/// # Errors
/// [`IoError::Open`] / [`IoError::Read`] for operating-system failures, and [`IoError::Ply`] for
/// a file that is not PLY, a malformed header (no `end_header`, unknown type, bad count, ...),
/// no `vertex` element or no `x`/`y`/`z` property, a truncated body, a value that is not a
/// number, a body longer than the header declares, more than [`MAX_VERTICES`] vertices, or
/// binary float coordinates that only make sense in the other byte order (the header's
/// `format` line is wrong). The message names the file and, where it helps, the header line,
/// body line or element index.
pub fn read_ply(path: &Path) -> Result<Vec<[f32; 3]>> {
    let file = File::open(path).map_err(|e| IoError::open(path, e))?;
    let mut reader = BufReader::new(file);
    let header = read_header(&mut reader, path)?;
    let vertex_index = header
        .elements
        .iter()
        .position(|e| e.name == "vertex")
        .ok_or_else(|| {
            IoError::ply(
                path,
                "header has no 'vertex' element, so the file holds no points",
            )
        })?;
    let xyz = header.elements[vertex_index].xyz_indices(path)?;
    let declared = header.elements[vertex_index].count;
    if declared > MAX_VERTICES {
        return Err(IoError::ply(
            path,
            format!(
                "header declares {declared} vertices, more than the {MAX_VERTICES} this reader \
                 accepts (a D405 frame has at most 921600 pixels)"
            ),
        ));
    }
    let mut body = Body {
        path,
        header: &header,
        vertex_index,
        xyz,
        points: Vec::with_capacity(
            header.elements[vertex_index]
                .count
                .min(MAX_PREALLOCATED_POINTS),
        ),
    };
    match header.encoding {
        Encoding::Ascii => body.read_ascii(&mut reader)?,
        Encoding::BinaryLittleEndian | Encoding::BinaryBigEndian => {
            body.read_binary(&mut reader)?
        }
    }
    Ok(body.points)
}

/// Writes `points` as the `x`, `y`, `z` (`float`, i.e. `f32`) of a PLY vertex element, and
/// nothing else. Coordinates are written exactly as given (millimetres, for this project's
/// clouds), NaN included.
///
/// # Errors
/// [`IoError::Create`] or [`IoError::Write`] from the operating system.
pub fn write_ply(path: &Path, points: &[[f32; 3]], format: PlyFormat) -> Result<()> {
    write_cloud(path, points, None, format)
}

/// Writes `points` with one colour each as PLY: `float x, y, z` then `uchar red, green, blue`
/// (0-255 sRGB), the layout Open3D, CloudCompare and MeshLab read as a coloured cloud. Meant
/// for exporting a cloud together with sampled fitted geometry in another colour.
///
/// # Errors
/// [`IoError::Shape`] if `colors` and `points` differ in length (nothing is written then), and
/// [`IoError::Create`] or [`IoError::Write`] from the operating system.
pub fn write_ply_colored(
    path: &Path,
    points: &[[f32; 3]],
    colors: &[[u8; 3]],
    format: PlyFormat,
) -> Result<()> {
    if colors.len() != points.len() {
        return Err(IoError::shape(
            path,
            format!(
                "cannot write a coloured cloud of {} points with {} colours",
                points.len(),
                colors.len()
            ),
        ));
    }
    write_cloud(path, points, Some(colors), format)
}

fn write_cloud(
    path: &Path,
    points: &[[f32; 3]],
    colors: Option<&[[u8; 3]]>,
    format: PlyFormat,
) -> Result<()> {
    let file = File::create(path).map_err(|e| IoError::create(path, e))?;
    let mut w = BufWriter::new(file);
    emit_cloud(&mut w, points, colors, format)
        .and_then(|()| w.into_inner().map_err(io::IntoInnerError::into_error))
        .and_then(|f| f.sync_all())
        .map_err(|e| IoError::write(path, e))
}

fn emit_cloud(
    w: &mut impl Write,
    points: &[[f32; 3]],
    colors: Option<&[[u8; 3]]>,
    format: PlyFormat,
) -> io::Result<()> {
    let encoding = match format {
        PlyFormat::Ascii => "ascii",
        PlyFormat::BinaryLittleEndian => "binary_little_endian",
    };
    writeln!(w, "ply")?;
    writeln!(w, "format {encoding} 1.0")?;
    writeln!(
        w,
        "comment written by mouthpose {}",
        env!("CARGO_PKG_VERSION")
    )?;
    writeln!(w, "element vertex {}", points.len())?;
    for axis in ["x", "y", "z"] {
        writeln!(w, "property float {axis}")?;
    }
    if colors.is_some() {
        for channel in ["red", "green", "blue"] {
            writeln!(w, "property uchar {channel}")?;
        }
    }
    writeln!(w, "end_header")?;
    for (i, p) in points.iter().enumerate() {
        let color = colors.map(|c| c[i]);
        match format {
            PlyFormat::Ascii => {
                // `Display` for f32 prints the shortest decimal that reads back to the same bits.
                write!(w, "{} {} {}", p[0], p[1], p[2])?;
                if let Some([r, g, b]) = color {
                    write!(w, " {r} {g} {b}")?;
                }
                writeln!(w)?;
            }
            PlyFormat::BinaryLittleEndian => {
                for v in p {
                    w.write_all(&v.to_le_bytes())?;
                }
                if let Some(rgb) = color {
                    w.write_all(&rgb)?;
                }
            }
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Header
// ---------------------------------------------------------------------------------------------

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Encoding {
    Ascii,
    BinaryLittleEndian,
    BinaryBigEndian,
}

/// The 8 PLY scalar types.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    /// Both the original names (`uchar`) and the sized ones (`uint8`) that newer writers use.
    fn from_name(name: &str) -> Option<Self> {
        Some(match name {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }

    fn size_bytes(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    fn is_integer(self) -> bool {
        !matches!(self, Scalar::F32 | Scalar::F64)
    }

    /// Decodes `bytes` (exactly `size_bytes` long). Every scalar type fits `f64` exactly.
    fn decode(self, bytes: &[u8], big_endian: bool) -> f64 {
        macro_rules! num {
            ($t:ty) => {{
                let mut a = [0u8; std::mem::size_of::<$t>()];
                a.copy_from_slice(bytes);
                f64::from(if big_endian {
                    <$t>::from_be_bytes(a)
                } else {
                    <$t>::from_le_bytes(a)
                })
            }};
        }
        match self {
            Scalar::I8 => num!(i8),
            Scalar::U8 => num!(u8),
            Scalar::I16 => num!(i16),
            Scalar::U16 => num!(u16),
            Scalar::I32 => num!(i32),
            Scalar::U32 => num!(u32),
            Scalar::F32 => num!(f32),
            Scalar::F64 => num!(f64),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Scalar(Scalar),
    /// `property list <count type> <item type> name`.
    List {
        count: Scalar,
        item: Scalar,
    },
}

#[derive(Debug)]
struct Property {
    name: String,
    kind: Kind,
}

#[derive(Debug)]
struct Element {
    name: String,
    count: usize,
    properties: Vec<Property>,
}

impl Element {
    /// Indices of the `x`, `y`, `z` properties, which must be scalars.
    fn xyz_indices(&self, path: &Path) -> Result<[usize; 3]> {
        let mut out = [0; 3];
        for (slot, axis) in out.iter_mut().zip(["x", "y", "z"]) {
            let i = self
                .properties
                .iter()
                .position(|p| p.name == axis)
                .ok_or_else(|| {
                    IoError::ply(path, format!("vertex element has no '{axis}' property"))
                })?;
            if matches!(self.properties[i].kind, Kind::List { .. }) {
                return Err(IoError::ply(
                    path,
                    format!("vertex property '{axis}' is a list, expected a number"),
                ));
            }
            *slot = i;
        }
        Ok(out)
    }

    /// "vertices", "faces", "'range_grid' elements": for messages.
    fn plural(&self) -> String {
        match self.name.as_str() {
            "vertex" => "vertices".to_owned(),
            "face" | "edge" => format!("{}s", self.name),
            other => format!("'{other}' elements"),
        }
    }
}

#[derive(Debug)]
struct Header {
    encoding: Encoding,
    elements: Vec<Element>,
    /// Number of lines up to and including `end_header` (body line numbers continue from it).
    lines: usize,
}

/// Reads one `\n`-terminated line of at most `budget` bytes into `line` (cleared first).
/// Returns the bytes consumed (0 at end of file).
fn read_line_limited(
    reader: &mut impl BufRead,
    line: &mut Vec<u8>,
    budget: u64,
) -> io::Result<usize> {
    line.clear();
    reader.take(budget).read_until(b'\n', line)
}

fn read_header(reader: &mut impl BufRead, path: &Path) -> Result<Header> {
    let bad = |line_no: usize, problem: String| {
        IoError::ply(path, format!("malformed header: line {line_no}: {problem}"))
    };
    let mut line = Vec::new();
    let mut used = read_line_limited(reader, &mut line, 8).map_err(|e| IoError::read(path, e))?;
    if line.trim_ascii() != b"ply" {
        return Err(IoError::ply(
            path,
            "not a PLY file: the first line is not 'ply'",
        ));
    }
    let mut line_no = 1;
    let mut encoding = None;
    let mut elements: Vec<Element> = Vec::new();
    loop {
        let budget = MAX_HEADER_BYTES.saturating_sub(used as u64);
        let n = read_line_limited(reader, &mut line, budget).map_err(|e| IoError::read(path, e))?;
        used += n;
        line_no += 1;
        if n == 0 {
            return Err(IoError::ply(
                path,
                format!("malformed header: no 'end_header' line before the end of the file (line {line_no})"),
            ));
        }
        if !line.ends_with(b"\n") && used as u64 >= MAX_HEADER_BYTES {
            return Err(IoError::ply(
                path,
                format!(
                    "malformed header: no 'end_header' within the first {MAX_HEADER_BYTES} bytes"
                ),
            ));
        }
        let trimmed = line.trim_ascii();
        // Comments may hold any bytes (Latin-1 file names, ...): skip them before decoding.
        if trimmed.is_empty() || keyword_is(trimmed, b"comment") || keyword_is(trimmed, b"obj_info")
        {
            continue;
        }
        let text = std::str::from_utf8(trimmed)
            .map_err(|_| bad(line_no, "not text (is the header cut short?)".to_owned()))?;
        let tokens: Vec<&str> = text.split_ascii_whitespace().collect();
        match tokens.as_slice() {
            ["end_header"] => break,
            ["format", enc, version] => {
                if encoding.is_some() {
                    return Err(bad(line_no, "a second 'format' line".to_owned()));
                }
                if !version.starts_with('1') {
                    return Err(bad(line_no, format!("unsupported PLY version '{version}'")));
                }
                encoding = Some(match *enc {
                    "ascii" => Encoding::Ascii,
                    "binary_little_endian" => Encoding::BinaryLittleEndian,
                    "binary_big_endian" => Encoding::BinaryBigEndian,
                    other => return Err(bad(line_no, format!("unknown format '{other}'"))),
                });
            }
            ["element", name, count] => {
                let count = count.parse::<usize>().map_err(|_| {
                    bad(
                        line_no,
                        format!("element '{name}' has count '{count}', not a whole number"),
                    )
                })?;
                if elements.iter().any(|e| e.name == *name) {
                    return Err(bad(line_no, format!("element '{name}' declared twice")));
                }
                elements.push(Element {
                    name: (*name).to_owned(),
                    count,
                    properties: Vec::new(),
                });
            }
            ["property", rest @ ..] => {
                let (kind, name) = parse_property(rest).map_err(|p| bad(line_no, p))?;
                let element = elements
                    .last_mut()
                    .ok_or_else(|| bad(line_no, "property before any element".to_owned()))?;
                if element.properties.iter().any(|p| p.name == name) {
                    return Err(bad(
                        line_no,
                        format!(
                            "property '{name}' declared twice in element '{}'",
                            element.name
                        ),
                    ));
                }
                element.properties.push(Property {
                    name: name.to_owned(),
                    kind,
                });
            }
            [keyword, ..] => {
                let what = match *keyword {
                    "format" | "element" | "end_header" => {
                        format!("'{text}' has the wrong number of words")
                    }
                    other => format!("unknown keyword '{other}'"),
                };
                return Err(bad(line_no, what));
            }
            [] => continue, // not reached: blank lines were skipped above
        }
    }
    let encoding =
        encoding.ok_or_else(|| IoError::ply(path, "malformed header: no 'format' line"))?;
    Ok(Header {
        encoding,
        elements,
        lines: line_no,
    })
}

/// Whether `line` starts with the word `keyword` (followed by whitespace or nothing).
fn keyword_is(line: &[u8], keyword: &[u8]) -> bool {
    line.strip_prefix(keyword)
        .is_some_and(|rest| rest.first().is_none_or(u8::is_ascii_whitespace))
}

/// Parses the words after `property`: `<type> <name>` or `list <count type> <item type> <name>`.
fn parse_property<'a>(words: &[&'a str]) -> std::result::Result<(Kind, &'a str), String> {
    let scalar =
        |w: &str| Scalar::from_name(w).ok_or_else(|| format!("unknown property type '{w}'"));
    match words {
        ["list", count, item, name] => {
            let count = scalar(count)?;
            if !count.is_integer() {
                return Err(format!("list '{name}' has a non-integer count type"));
            }
            Ok((
                Kind::List {
                    count,
                    item: scalar(item)?,
                },
                name,
            ))
        }
        [ty, name] if *ty != "list" => Ok((Kind::Scalar(scalar(ty)?), name)),
        _ => Err(format!(
            "'property {}' is not '<type> <name>' or 'list <type> <type> <name>'",
            words.join(" ")
        )),
    }
}

// ---------------------------------------------------------------------------------------------
// Body
// ---------------------------------------------------------------------------------------------

struct Body<'a> {
    path: &'a Path,
    header: &'a Header,
    vertex_index: usize,
    xyz: [usize; 3],
    points: Vec<[f32; 3]>,
}

/// Parses one ASCII value of type `ty` to `f32`. Accepts everything `str::parse` does for floats
/// (`1`, `-2.5e3`, `.5`, `2.`, `nan`, `inf`, `infinity`) and the `-nan` / `nan(ind)` spellings of
/// C libraries. A `float` value is parsed as `f32` directly, so the shortest round-trip decimal
/// of an `f32` reads back to the same bits; wider types are parsed as `f64` and then rounded.
fn parse_ascii_number(token: &str, ty: Scalar) -> Option<f32> {
    let parsed = if ty == Scalar::F32 {
        token.parse::<f32>().ok()
    } else {
        token.parse::<f64>().ok().map(|v| v as f32)
    };
    parsed.or_else(|| {
        let unsigned = token.strip_prefix(['-', '+']).unwrap_or(token);
        unsigned
            .get(..3)
            .filter(|p| p.eq_ignore_ascii_case("nan"))
            .map(|_| f32::NAN)
    })
}

impl Body<'_> {
    fn read_ascii(&mut self, reader: &mut impl BufRead) -> Result<()> {
        let path = self.path;
        let mut line_no = self.header.lines;
        let mut line = Vec::new();
        // Next non-blank line, or None at end of file.
        let mut next_line = |line: &mut Vec<u8>, line_no: &mut usize| -> Result<bool> {
            loop {
                line.clear();
                if reader
                    .read_until(b'\n', line)
                    .map_err(|e| IoError::read(path, e))?
                    == 0
                {
                    return Ok(false);
                }
                *line_no += 1;
                if !line.trim_ascii().is_empty() {
                    return Ok(true);
                }
            }
        };
        for (ei, element) in self.header.elements.iter().enumerate() {
            if element.properties.is_empty() {
                continue; // Zero-width records have no text at all.
            }
            for i in 0..element.count {
                if !next_line(&mut line, &mut line_no)? {
                    return Err(IoError::ply(
                        path,
                        format!(
                            "truncated ASCII body: expected {} {}, got {i}",
                            element.count,
                            element.plural()
                        ),
                    ));
                }
                let at = |problem: String| {
                    IoError::ply(
                        path,
                        format!("line {line_no} ({} {i}): {problem}", element.name),
                    )
                };
                let text = std::str::from_utf8(&line).map_err(|_| at("not text".to_owned()))?;
                let mut tokens = text.split_ascii_whitespace();
                let mut number = |what: &str, ty: Scalar| -> Result<f32> {
                    let token = tokens.next().ok_or_else(|| {
                        at(format!(
                            "line ends before '{what}' (too few values for the header)"
                        ))
                    })?;
                    parse_ascii_number(token, ty)
                        .ok_or_else(|| at(format!("'{token}' for '{what}' is not a number")))
                };
                let mut xyz = [0.0f32; 3];
                for (pi, property) in element.properties.iter().enumerate() {
                    match property.kind {
                        Kind::Scalar(ty) => {
                            let v = number(&property.name, ty)?;
                            if ei == self.vertex_index {
                                if let Some(axis) = self.xyz.iter().position(|&x| x == pi) {
                                    xyz[axis] = v;
                                }
                            }
                        }
                        Kind::List { count, item } => {
                            let n = number(&property.name, count)?;
                            if !(n >= 0.0 && n.fract() == 0.0) {
                                return Err(at(format!(
                                    "list '{}' has length {n}, not a whole number",
                                    property.name
                                )));
                            }
                            for _ in 0..n as u64 {
                                number(&property.name, item)?;
                            }
                        }
                    }
                }
                if let Some(extra) = tokens.next() {
                    return Err(at(format!(
                        "more values than the header declares (first extra: '{extra}')"
                    )));
                }
                if ei == self.vertex_index {
                    self.points.push(xyz);
                }
            }
        }
        if next_line(&mut line, &mut line_no)? {
            return Err(IoError::ply(
                path,
                format!("line {line_no}: data after the last element (header counts too small?)"),
            ));
        }
        Ok(())
    }

    fn read_binary(&mut self, reader: &mut impl BufRead) -> Result<()> {
        let path = self.path;
        let big_endian = self.header.encoding == Encoding::BinaryBigEndian;
        let mut buf = [0u8; 8];
        let mut byte_order = ByteOrderCheck::default();
        for (ei, element) in self.header.elements.iter().enumerate() {
            if element.properties.is_empty() {
                // Zero-width records occupy no bytes: nothing to read, however large the count
                // (a loop over a count of 2^64 - 1 would never end).
                continue;
            }
            let truncated = |got: usize| {
                IoError::ply(
                    path,
                    format!(
                        "truncated binary body: expected {} {}, got {got}",
                        element.count,
                        element.plural()
                    ),
                )
            };
            // Reads one scalar; `Ok(None)` at end of file. With `swapped`, also what the same
            // bytes mean in the other byte order.
            let mut scalar = |reader: &mut dyn BufRead,
                              ty: Scalar,
                              swapped: Option<&mut f64>|
             -> Result<Option<f64>> {
                let b = &mut buf[..ty.size_bytes()];
                match reader.read_exact(b) {
                    Ok(()) => {
                        if let Some(other) = swapped {
                            *other = ty.decode(b, !big_endian);
                        }
                        Ok(Some(ty.decode(b, big_endian)))
                    }
                    Err(e) if e.kind() == io::ErrorKind::UnexpectedEof => Ok(None),
                    Err(e) => Err(IoError::read(path, e)),
                }
            };
            for i in 0..element.count {
                let mut xyz = [0.0f32; 3];
                for (pi, property) in element.properties.iter().enumerate() {
                    match property.kind {
                        Kind::Scalar(ty) => {
                            let axis = (ei == self.vertex_index)
                                .then(|| self.xyz.iter().position(|&x| x == pi))
                                .flatten();
                            let mut other = 0.0;
                            let check = axis.is_some() && !ty.is_integer();
                            let v = scalar(reader, ty, check.then_some(&mut other))?
                                .ok_or_else(|| truncated(i))?;
                            if let Some(axis) = axis {
                                xyz[axis] = v as f32;
                                if check {
                                    byte_order.add(v, other);
                                }
                            }
                        }
                        Kind::List { count, item } => {
                            let n = scalar(reader, count, None)?.ok_or_else(|| truncated(i))?;
                            if n < 0.0 {
                                return Err(IoError::ply(
                                    path,
                                    format!(
                                        "{} {i}: list '{}' has negative length {n}",
                                        element.name, property.name
                                    ),
                                ));
                            }
                            // n <= u32::MAX and item size <= 8, so this cannot overflow u64.
                            let skip = n as u64 * item.size_bytes() as u64;
                            let skipped =
                                io::copy(&mut reader.by_ref().take(skip), &mut io::sink())
                                    .map_err(|e| IoError::read(path, e))?;
                            if skipped < skip {
                                return Err(truncated(i));
                            }
                        }
                    }
                }
                if ei == self.vertex_index {
                    self.points.push(xyz);
                }
            }
        }
        let extra = io::copy(reader, &mut io::sink()).map_err(|e| IoError::read(path, e))?;
        if extra > 0 {
            return Err(IoError::ply(
                path,
                format!("{extra} bytes after the last element (header counts too small?)"),
            ));
        }
        if byte_order.looks_swapped() {
            let (declared, other) = if big_endian {
                ("binary_big_endian", "binary_little_endian")
            } else {
                ("binary_little_endian", "binary_big_endian")
            };
            return Err(IoError::ply(
                path,
                format!(
                    "the coordinates look byte-swapped: {} of {} x/y/z values are NaN, infinite \
                     or of absurd magnitude read as {declared} (the header's format), {} read as \
                     {other}; is the header's 'format' line wrong?",
                    byte_order.implausible, byte_order.values, byte_order.implausible_swapped
                ),
            ));
        }
        Ok(())
    }
}

/// Largest coordinate magnitude taken as plausible by [`ByteOrderCheck`], mm (1,000 km).
const PLAUSIBLE_MAX_ABS: f64 = 1.0e9;
/// Smallest nonzero coordinate magnitude taken as plausible by [`ByteOrderCheck`], mm.
const PLAUSIBLE_MIN_ABS: f64 = 1.0e-30;
/// Fewest float coordinates [`ByteOrderCheck`] judges (a handful of values proves nothing).
const BYTE_ORDER_MIN_VALUES: u64 = 30;

/// Tells a body written in the other byte order than its header says: floats read with the
/// wrong byte order turn into NaN, infinities and magnitudes like 1e-35 or 1e+30 about half
/// of the time, while the same bytes read the other way are ordinary numbers. A cloud whose
/// invalid points are NaN (PCL's organised clouds) is not taken for one: NaN read the other
/// way is a subnormal, implausible too.
#[derive(Debug, Default)]
struct ByteOrderCheck {
    values: u64,
    implausible: u64,
    implausible_swapped: u64,
}

impl ByteOrderCheck {
    fn plausible(v: f64) -> bool {
        let a = v.abs();
        v == 0.0 || (PLAUSIBLE_MIN_ABS..=PLAUSIBLE_MAX_ABS).contains(&a)
    }

    fn add(&mut self, declared: f64, swapped: f64) {
        self.values += 1;
        self.implausible += u64::from(!Self::plausible(declared));
        self.implausible_swapped += u64::from(!Self::plausible(swapped));
    }

    /// At least a quarter of the values implausible as declared, and at most a tenth as many
    /// the other way.
    fn looks_swapped(&self) -> bool {
        self.values >= BYTE_ORDER_MIN_VALUES
            && 4 * self.implausible >= self.values
            && 10 * self.implausible_swapped <= self.implausible
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::testdir::TestDir;

    /// A binary body built value by value, in either byte order.
    struct Bin {
        big_endian: bool,
        bytes: Vec<u8>,
    }

    impl Bin {
        fn new(header: &str, big_endian: bool) -> Self {
            Bin {
                big_endian,
                bytes: header.as_bytes().to_vec(),
            }
        }
        fn f32(&mut self, v: f32) -> &mut Self {
            let b = if self.big_endian {
                v.to_be_bytes()
            } else {
                v.to_le_bytes()
            };
            self.bytes.extend_from_slice(&b);
            self
        }
        fn f64(&mut self, v: f64) -> &mut Self {
            let b = if self.big_endian {
                v.to_be_bytes()
            } else {
                v.to_le_bytes()
            };
            self.bytes.extend_from_slice(&b);
            self
        }
        fn i32(&mut self, v: i32) -> &mut Self {
            let b = if self.big_endian {
                v.to_be_bytes()
            } else {
                v.to_le_bytes()
            };
            self.bytes.extend_from_slice(&b);
            self
        }
        fn u8(&mut self, v: u8) -> &mut Self {
            self.bytes.push(v);
            self
        }
    }

    fn err(r: Result<Vec<[f32; 3]>>) -> String {
        match r {
            Ok(points) => panic!("expected an error, got {} points", points.len()),
            Err(e) => e.to_string(),
        }
    }

    fn same_bits(a: &[[f32; 3]], b: &[[f32; 3]]) -> bool {
        a.len() == b.len()
            && a.iter()
                .zip(b)
                .all(|(p, q)| p.iter().zip(q).all(|(x, y)| x.to_bits() == y.to_bits()))
    }

    fn awkward_points() -> Vec<[f32; 3]> {
        vec![
            [0.0, -0.0, 1.0],
            [-12.345_678, 1e-30, 3.4e38],
            [f32::NAN, 250.5, f32::INFINITY],
            [0.1, 0.2, 0.3],
            [f32::MIN_POSITIVE, -f32::MAX, f32::NEG_INFINITY],
        ]
    }

    #[test]
    fn plain_cloud_round_trips_bit_exactly_in_both_formats() {
        let dir = TestDir::new("ply-roundtrip");
        let points = awkward_points();
        for format in [PlyFormat::Ascii, PlyFormat::BinaryLittleEndian] {
            let p = dir.path(&format!("{format:?}.ply"));
            write_ply(&p, &points, format).unwrap();
            let back = read_ply(&p).unwrap();
            assert!(same_bits(&points, &back), "{format:?}: {back:?}");
        }
        let binary = std::fs::read(dir.path("BinaryLittleEndian.ply")).unwrap();
        let header_len = binary
            .windows(11)
            .position(|w| w == b"end_header\n")
            .unwrap()
            + 11;
        assert_eq!(binary.len() - header_len, points.len() * 12);
    }

    #[test]
    fn coloured_cloud_round_trips_and_declares_its_colours() {
        let dir = TestDir::new("ply-colour");
        let points = awkward_points();
        let colors: Vec<[u8; 3]> = (0..points.len() as u8).map(|i| [i, 255 - i, 7]).collect();
        for format in [PlyFormat::Ascii, PlyFormat::BinaryLittleEndian] {
            let p = dir.path(&format!("{format:?}.ply"));
            write_ply_colored(&p, &points, &colors, format).unwrap();
            assert!(same_bits(&points, &read_ply(&p).unwrap()));
            let bytes = std::fs::read(&p).unwrap();
            let text = String::from_utf8_lossy(&bytes);
            assert!(
                text.contains("property uchar red\nproperty uchar green\nproperty uchar blue\n")
            );
            if format == PlyFormat::Ascii {
                assert!(text.contains("0.1 0.2 0.3 3 252 7\n"), "{text}");
            } else {
                // Last record: 12 bytes of xyz, then the colour.
                assert_eq!(&bytes[bytes.len() - 3..], &[4, 251, 7]);
            }
        }
    }

    #[test]
    fn colours_of_another_count_are_a_shape_error_and_write_nothing() {
        let dir = TestDir::new("ply-colour-count");
        let p = dir.path("c.ply");
        let e = write_ply_colored(&p, &[[1.0; 3]; 3], &[[0; 3]; 2], PlyFormat::Ascii).unwrap_err();
        assert!(matches!(e, IoError::Shape { .. }));
        assert!(e.to_string().contains("3 points with 2 colours"), "{e}");
        assert!(!p.exists());
    }

    #[test]
    fn ascii_with_comments_extra_properties_and_a_face_element() {
        let dir = TestDir::new("ply-ascii-extra");
        // CloudCompare/Open3D style: normals, colour, alpha, a scalar field, a list in the
        // vertex element itself, then faces.
        // The comment is Latin-1, not UTF-8: comments may hold any bytes.
        let head: &[u8] = b"ply\r\nformat ascii 1.0\r\ncomment Created by caf\xE9\r\n";
        let text = "obj_info num_cols 2\r\n\
            element vertex 3\r\nproperty float nx\r\nproperty float x\r\nproperty float y\r\n\
            property float z\r\nproperty list uchar int neighbours\r\nproperty uchar red\r\n\
            property uchar alpha\r\nproperty float scalar_Curvature\r\n\
            element face 2\r\nproperty list uchar int vertex_indices\r\nend_header\r\n\
            0.5 1 2 3 2 1 2 255 128 0.25\r\n0 4 5 6 0 0 0 -1e-3\r\n0 -7.5 .5 9. 1 0 3 3 nan\r\n\
            3 0 1 2\r\n4 0 1 2 0\r\n\r\n";
        let p = dir.file("a.ply", &[head, text.as_bytes()].concat());
        assert_eq!(
            read_ply(&p).unwrap(),
            vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [-7.5, 0.5, 9.0]]
        );
    }

    #[test]
    fn ascii_nan_and_infinity_spellings_pass_through() {
        let dir = TestDir::new("ply-ascii-nan");
        let text = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n\
            property float z\nend_header\nnan -nan NaN\ninf -inf -nan(ind)\n";
        let points = read_ply(&dir.file("n.ply", text.as_bytes())).unwrap();
        assert_eq!(points.len(), 2);
        assert!(points[0].iter().all(|v| v.is_nan()));
        assert_eq!(points[1][0], f32::INFINITY);
        assert_eq!(points[1][1], f32::NEG_INFINITY);
        assert!(points[1][2].is_nan());
    }

    #[test]
    fn ascii_double_and_integer_coordinates() {
        let dir = TestDir::new("ply-ascii-types");
        let text = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float64 x\nproperty double y\n\
            property int z\nproperty uint8 flag\nend_header\n1.000000001 -2.5 300 1\n0.1 1e2 -4 0\n";
        let points = read_ply(&dir.file("d.ply", text.as_bytes())).unwrap();
        assert_eq!(points, vec![[1.0, -2.5, 300.0], [0.1, 100.0, -4.0]]);
    }

    fn with_extras_header(format: &str) -> String {
        // PCL organised-cloud style: an element before the vertices, lists inside the vertex
        // element and after it.
        format!(
            "ply\nformat {format} 1.0\ncomment PCL\nelement camera 1\nproperty float view_px\n\
             property list uchar int pad\nelement vertex 2\nproperty double x\nproperty uchar red\n\
             property double y\nproperty list uint8 float32 descriptor\nproperty double z\n\
             property float curvature\nelement face 1\nproperty list uchar int vertex_indices\n\
             end_header\n"
        )
    }

    fn with_extras_body(big_endian: bool) -> Vec<u8> {
        let format = if big_endian {
            "binary_big_endian"
        } else {
            "binary_little_endian"
        };
        let mut b = Bin::new(&with_extras_header(format), big_endian);
        // camera: view_px, a 2-long int list
        b.f32(9.0).u8(2).i32(-1).i32(-2);
        // vertex 0: x, red, y, 3-long float list, z, curvature
        b.f64(1.5)
            .u8(200)
            .f64(-2.25)
            .u8(3)
            .f32(1.0)
            .f32(2.0)
            .f32(3.0)
            .f64(1e-9)
            .f32(0.5);
        // vertex 1, with an empty list and a NaN
        b.f64(f64::NAN).u8(0).f64(1e6).u8(0).f64(-0.125).f32(0.0);
        // face
        b.u8(3).i32(0).i32(1).i32(0);
        b.bytes
    }

    #[test]
    fn binary_both_endiannesses_with_extra_elements_lists_and_doubles() {
        let dir = TestDir::new("ply-binary-extra");
        for big_endian in [false, true] {
            let p = dir.file(
                &format!("be-{big_endian}.ply"),
                &with_extras_body(big_endian),
            );
            let points = read_ply(&p).unwrap();
            assert_eq!(points.len(), 2, "big endian {big_endian}");
            assert_eq!(points[0], [1.5, -2.25, 1e-9]);
            assert!(points[1][0].is_nan());
            assert_eq!(&points[1][1..], &[1e6, -0.125]);
        }
    }

    #[test]
    fn ascii_with_the_same_extras_reads_the_same_points() {
        let dir = TestDir::new("ply-ascii-pcl");
        let text = with_extras_header("ascii")
            + "9 2 -1 -2\n1.5 200 -2.25 3 1 2 3 1e-9 0.5\nnan 0 1e6 0 -0.125 0\n3 0 1 0\n";
        let points = read_ply(&dir.file("a.ply", text.as_bytes())).unwrap();
        assert_eq!(points[0], [1.5, -2.25, 1e-9]);
        assert!(points[1][0].is_nan());
    }

    #[test]
    fn truncated_binary_body_says_how_many_vertices_arrived() {
        let dir = TestDir::new("ply-trunc");
        let mut b = Bin::new(
            "ply\nformat binary_little_endian 1.0\nelement vertex 4\nproperty float x\n\
             property float y\nproperty float z\nend_header\n",
            false,
        );
        for v in [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0] {
            b.f32(v); // two whole vertices and a third begun
        }
        let p = dir.file("t.ply", &b.bytes);
        let msg = err(read_ply(&p));
        assert!(msg.starts_with(&format!("{}: ", p.display())), "{msg}");
        assert!(
            msg.ends_with("truncated binary body: expected 4 vertices, got 2"),
            "{msg}"
        );
    }

    #[test]
    fn truncated_list_in_a_later_element_is_reported() {
        let dir = TestDir::new("ply-trunc-face");
        let mut bytes = with_extras_body(false);
        bytes.truncate(bytes.len() - 2); // cut into the face's index list
        let msg = err(read_ply(&dir.file("t.ply", &bytes)));
        assert!(
            msg.ends_with("truncated binary body: expected 1 faces, got 0"),
            "{msg}"
        );
    }

    #[test]
    fn counts_that_disagree_with_the_body_are_errors() {
        let dir = TestDir::new("ply-counts");
        let head = |n: usize, fmt: &str| {
            format!(
                "ply\nformat {fmt} 1.0\nelement vertex {n}\nproperty float x\nproperty float y\n\
                 property float z\nend_header\n"
            )
        };
        let short = head(3, "ascii") + "1 2 3\n4 5 6\n";
        let msg = err(read_ply(&dir.file("short.ply", short.as_bytes())));
        assert!(
            msg.contains("truncated ASCII body: expected 3 vertices, got 2"),
            "{msg}"
        );

        let long = head(1, "ascii") + "1 2 3\n4 5 6\n";
        let msg = err(read_ply(&dir.file("long.ply", long.as_bytes())));
        assert!(msg.contains("line 9: data after the last element"), "{msg}");

        let wide = head(2, "ascii") + "1 2 3\n4 5 6 7\n";
        let msg = err(read_ply(&dir.file("wide.ply", wide.as_bytes())));
        assert!(
            msg.contains("line 9 (vertex 1): more values than the header declares"),
            "{msg}"
        );

        let narrow = head(1, "ascii") + "1 2\n";
        let msg = err(read_ply(&dir.file("narrow.ply", narrow.as_bytes())));
        assert!(msg.contains("line ends before 'z'"), "{msg}");

        let mut b = Bin::new(&head(1, "binary_little_endian"), false);
        b.f32(1.0).f32(2.0).f32(3.0).f32(4.0);
        let msg = err(read_ply(&dir.file("long.bin.ply", &b.bytes)));
        assert!(msg.contains("4 bytes after the last element"), "{msg}");
    }

    #[test]
    fn header_without_end_header_is_malformed() {
        let dir = TestDir::new("ply-no-end");
        let text = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n\
            property float z\n";
        let msg = err(read_ply(&dir.file("h.ply", text.as_bytes())));
        assert!(
            msg.contains("malformed header: no 'end_header' line"),
            "{msg}"
        );
        // ... and with the body glued on, the first data line is not a header keyword.
        let glued = format!("{text}1 2 3\n");
        let msg = err(read_ply(&dir.file("g.ply", glued.as_bytes())));
        assert!(
            msg.contains("malformed header: line 7: unknown keyword '1'"),
            "{msg}"
        );
    }

    #[test]
    fn missing_y_property_is_named() {
        let dir = TestDir::new("ply-no-y");
        let text = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float z\n\
            end_header\n1 3\n";
        let msg = err(read_ply(&dir.file("y.ply", text.as_bytes())));
        assert!(msg.ends_with("vertex element has no 'y' property"), "{msg}");
    }

    #[test]
    fn garbage_and_non_ply_files_are_rejected() {
        let dir = TestDir::new("ply-garbage");
        let garbage: Vec<u8> = (0..4096u32)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
            .collect();
        let msg = err(read_ply(&dir.file("g.ply", &garbage)));
        assert!(msg.contains("not a PLY file"), "{msg}");
        let msg = err(read_ply(&dir.file("e.ply", b"")));
        assert!(msg.contains("not a PLY file"), "{msg}");
        let msg = err(read_ply(
            &dir.file("plyx.ply", b"plywood\nformat ascii 1.0\n"),
        ));
        assert!(msg.contains("not a PLY file"), "{msg}");
        // A 'ply' line followed by a megabyte without a line break stops at the header limit.
        let mut long = b"ply\n".to_vec();
        long.resize(MAX_HEADER_BYTES as usize + 100, b'a');
        let msg = err(read_ply(&dir.file("long.ply", &long)));
        assert!(msg.contains("no 'end_header' within the first"), "{msg}");
    }

    #[test]
    fn malformed_header_lines_are_named() {
        let dir = TestDir::new("ply-bad-header");
        let cases = [
            (
                "format ascii 1.0\nelement vertex 1\nproperty half x\n",
                "unknown property type 'half'",
            ),
            (
                "format ascii 1.0\nelement vertex -1\n",
                "not a whole number",
            ),
            (
                "format ascii 1.0\nproperty float x\n",
                "property before any element",
            ),
            ("format ascii\n", "wrong number of words"),
            ("format utf8 1.0\n", "unknown format 'utf8'"),
            ("format ascii 2.0\n", "unsupported PLY version"),
            (
                "element vertex 0\nproperty float x\nproperty float y\nproperty float z\n",
                "no 'format' line",
            ),
            (
                "format ascii 1.0\nelement vertex 1\nproperty list float int x\n",
                "non-integer count type",
            ),
            (
                "format ascii 1.0\nelement vertex 1\nproperty float x\nproperty float x\n",
                "declared twice",
            ),
        ];
        for (i, (lines, expected)) in cases.iter().enumerate() {
            let text = format!("ply\n{lines}end_header\n");
            let msg = err(read_ply(&dir.file(&format!("{i}.ply"), text.as_bytes())));
            assert!(msg.contains(expected), "case {i}: {msg}");
        }
    }

    #[test]
    fn no_vertex_element_and_list_coordinates_are_errors() {
        let dir = TestDir::new("ply-no-vertex");
        let text = "ply\nformat ascii 1.0\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n";
        let msg = err(read_ply(&dir.file("f.ply", text.as_bytes())));
        assert!(msg.contains("no 'vertex' element"), "{msg}");
        let text = "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\n\
            property list uchar float z\nend_header\n";
        let msg = err(read_ply(&dir.file("l.ply", text.as_bytes())));
        assert!(msg.contains("'z' is a list"), "{msg}");
    }

    #[test]
    fn bad_values_are_reported_with_their_line() {
        let dir = TestDir::new("ply-bad-value");
        let text = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n\
            property float z\nend_header\n1 2 3\n4 five 6\n";
        let msg = err(read_ply(&dir.file("v.ply", text.as_bytes())));
        assert!(
            msg.contains("line 9 (vertex 1): 'five' for 'y' is not a number"),
            "{msg}"
        );
    }

    #[test]
    fn empty_vertex_list_is_an_empty_cloud() {
        let dir = TestDir::new("ply-empty");
        for format in [PlyFormat::Ascii, PlyFormat::BinaryLittleEndian] {
            let p = dir.path(&format!("{format:?}.ply"));
            write_ply(&p, &[], format).unwrap();
            assert_eq!(read_ply(&p).unwrap(), Vec::<[f32; 3]>::new());
        }
        // Hand-written big-endian, with an empty face element too: the body is empty.
        let text = "ply\nformat binary_big_endian 1.0\nelement vertex 0\nproperty float x\n\
            property float y\nproperty float z\nelement face 0\nproperty list uchar int vertex_indices\n\
            end_header\n";
        assert!(read_ply(&dir.file("e.ply", text.as_bytes()))
            .unwrap()
            .is_empty());
    }

    #[test]
    fn a_missing_file_is_an_open_error() {
        let dir = TestDir::new("ply-missing");
        let p = dir.path("absent.ply");
        let e = read_ply(&p).unwrap_err();
        assert!(matches!(e, IoError::Open { .. }), "{e:?}");
        assert!(e
            .to_string()
            .starts_with(&format!("{}: cannot open", p.display())));
        let e = write_ply(&dir.path("no/such/dir.ply"), &[], PlyFormat::Ascii).unwrap_err();
        assert!(matches!(e, IoError::Create { .. }), "{e:?}");
    }

    fn xyz_header(n: usize, format: &str) -> String {
        format!(
            "ply\nformat {format} 1.0\nelement vertex {n}\nproperty float x\nproperty float y\n\
             property float z\nend_header\n"
        )
    }

    /// Mouth-like coordinates with full mantissas (as deprojection produces), mm.
    fn mouth_points(n: usize) -> Vec<[f32; 3]> {
        (0..n)
            .map(|i| {
                let t = i as f32 * 0.731;
                [
                    20.0 * t.cos() + 0.013 * t,
                    12.0 * t.sin() - 3.3,
                    301.7 + 0.37 * t.sin(),
                ]
            })
            .collect()
    }

    #[test]
    fn an_empty_element_with_a_huge_count_is_read_past_at_once() {
        let dir = TestDir::new("ply-zero-width");
        // A record without properties takes no bytes: 2^64 - 1 of them is no body at all, and
        // reading must not loop over the count.
        let header = "ply\nformat binary_little_endian 1.0\nelement junk 18446744073709551615\n\
                      element vertex 1\nproperty float x\nproperty float y\nproperty float z\n\
                      end_header\n";
        let mut b = Bin::new(header, false);
        b.f32(1.0).f32(2.0).f32(3.0);
        let t0 = std::time::Instant::now();
        assert_eq!(
            read_ply(&dir.file("z.ply", &b.bytes)).unwrap(),
            vec![[1.0, 2.0, 3.0]]
        );
        assert!(t0.elapsed() < std::time::Duration::from_secs(5));
    }

    #[test]
    fn more_vertices_than_the_limit_are_refused_before_reading() {
        let dir = TestDir::new("ply-too-many");
        let text = xyz_header(MAX_VERTICES + 1, "binary_little_endian");
        let msg = err(read_ply(&dir.file("big.ply", text.as_bytes())));
        assert!(
            msg.contains(&format!("header declares {} vertices", MAX_VERTICES + 1)),
            "{msg}"
        );
    }

    #[test]
    fn a_body_in_the_other_byte_order_is_reported_as_byte_swapped() {
        let dir = TestDir::new("ply-swapped");
        let points = mouth_points(200);
        for (declared, written_big) in
            [("binary_big_endian", false), ("binary_little_endian", true)]
        {
            let mut b = Bin::new(&xyz_header(points.len(), declared), written_big);
            for p in &points {
                b.f32(p[0]).f32(p[1]).f32(p[2]);
            }
            let msg = err(read_ply(&dir.file(&format!("{declared}.ply"), &b.bytes)));
            assert!(msg.contains("the coordinates look byte-swapped"), "{msg}");
            assert!(
                msg.contains(&format!("read as {declared} (the header's format)")),
                "{msg}"
            );
            // Written as declared, the same points read back exactly.
            let mut b = Bin::new(&xyz_header(points.len(), declared), !written_big);
            for p in &points {
                b.f32(p[0]).f32(p[1]).f32(p[2]);
            }
            assert_eq!(read_ply(&dir.file("ok.ply", &b.bytes)).unwrap(), points);
        }
    }

    #[test]
    fn an_organised_cloud_full_of_nan_is_not_taken_for_byte_swapped() {
        let dir = TestDir::new("ply-nan-organised");
        // PCL writes invalid pixels of an organised cloud as NaN points: here most of them.
        let mut points = mouth_points(20);
        points.extend(std::iter::repeat_n([f32::NAN; 3], 300));
        let mut b = Bin::new(&xyz_header(points.len(), "binary_little_endian"), false);
        for p in &points {
            b.f32(p[0]).f32(p[1]).f32(p[2]);
        }
        let back = read_ply(&dir.file("o.ply", &b.bytes)).unwrap();
        assert_eq!(back.len(), 320);
        assert_eq!(back[..20], points[..20]);
        assert!(back[20..].iter().all(|p| p.iter().all(|v| v.is_nan())));
    }
}
