//! PLY (Stanford polygon format), the point part of it.
//!
//! Reads `ascii`, `binary_little_endian` and `binary_big_endian`; keeps the
//! `vertex` element's `x y z` (any numeric type, as `f32`) and its colour if
//! it has `red green blue` as `uchar`. Every other property is skipped by its
//! type, lists by their count, and other elements (faces, edges, …) are read
//! past and dropped. The result is an unorganized cloud.
//!
//! Writes `ascii` or `binary_little_endian` with `float x y z` and, with
//! colour, `uchar red green blue`.

use std::path::Path;

use crate::error::{read_file, write_file};
use crate::pcd::parse_f32;
use crate::{Error, Point, PointCloud};

/// How a PLY body is stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PlyEncoding {
    Ascii,
    #[default]
    BinaryLittleEndian,
    /// Read only; writing big endian is not offered.
    BinaryBigEndian,
}

/// What to write.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PlyWriteOptions {
    /// `Ascii` or `BinaryLittleEndian` (`BinaryBigEndian` writes little
    /// endian; it is a reading format here).
    pub encoding: PlyEncoding,
    /// Write `red green blue`; points without colour are written black.
    pub colour: bool,
}

impl PlyWriteOptions {
    pub fn new(encoding: PlyEncoding, colour: bool) -> Self {
        PlyWriteOptions { encoding, colour }
    }
}

/// What is wrong with PLY input. Header line numbers count from 1; body
/// positions name the element, its index and the property.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlyError {
    #[error("not a PLY file: it does not start with a `ply` line")]
    NotPly,
    #[error("header line {line} is not text (bytes that are not UTF-8)")]
    HeaderNotText { line: usize },
    #[error("header has no end_header line")]
    NoEndHeader,
    #[error("header line {line}: {reason}: {text:?}")]
    BadHeaderLine {
        line: usize,
        text: String,
        reason: &'static str,
    },
    #[error("header line {line}: unknown property type {value:?}")]
    UnknownType { line: usize, value: String },
    #[error("header has no format line")]
    NoFormat,
    #[error("header has no vertex element")]
    NoVertexElement,
    #[error("vertex element has no {property:?} property; x, y and z are required")]
    MissingProperty { property: &'static str },
    #[error("vertex property {property:?} is a {found}, expected {expected}")]
    BadPropertyType {
        property: String,
        found: String,
        expected: &'static str,
    },
    #[error("vertex element has {present:?} but not {missing:?}; colour needs red, green and blue")]
    PartialColour {
        present: &'static str,
        missing: &'static str,
    },
    #[error(
        "binary data ends at byte {file_len}: {element} {index} of {count}, property {property:?} (at byte {offset}) needs {needed} bytes"
    )]
    Truncated {
        element: String,
        index: u64,
        count: u64,
        property: String,
        offset: usize,
        needed: u64,
        file_len: usize,
    },
    #[error("ascii data ends before {element} {index} of {count}, property {property:?}")]
    AsciiEnded {
        element: String,
        index: u64,
        count: u64,
        property: String,
    },
    #[error(
        "ascii line {line}: {element} {index}, property {property:?}: {value:?} is not a valid {kind}"
    )]
    AsciiBadValue {
        line: usize,
        element: String,
        index: u64,
        property: String,
        value: String,
        kind: &'static str,
    },
    #[error("{element} {index}, property {property:?}: list length {value} is negative")]
    NegativeListLength {
        element: String,
        index: u64,
        property: String,
        value: i64,
    },
    #[error("ascii data is not text (bytes that are not UTF-8) at byte {offset}")]
    AsciiNotText { offset: usize },
}

/// A PLY scalar type.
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
    fn parse(name: &str) -> Option<Scalar> {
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

    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    fn name(self) -> &'static str {
        match self {
            Scalar::I8 => "char",
            Scalar::U8 => "uchar",
            Scalar::I16 => "short",
            Scalar::U16 => "ushort",
            Scalar::I32 => "int",
            Scalar::U32 => "uint",
            Scalar::F32 => "float",
            Scalar::F64 => "double",
        }
    }

    fn is_integer(self) -> bool {
        !matches!(self, Scalar::F32 | Scalar::F64)
    }

    /// Decodes a value of this type from exactly `size()` bytes.
    fn decode(self, bytes: &[u8], big_endian: bool) -> f64 {
        let mut buf = [0u8; 8];
        let n = self.size().min(bytes.len());
        if let (Some(dst), Some(src)) = (buf.get_mut(..n), bytes.get(..n)) {
            dst.copy_from_slice(src);
            if big_endian {
                dst.reverse();
            }
        }
        let [a, b, c, d, e, f, g, h] = buf;
        match self {
            Scalar::I8 => f64::from(a as i8),
            Scalar::U8 => f64::from(a),
            Scalar::I16 => f64::from(i16::from_le_bytes([a, b])),
            Scalar::U16 => f64::from(u16::from_le_bytes([a, b])),
            Scalar::I32 => f64::from(i32::from_le_bytes([a, b, c, d])),
            Scalar::U32 => f64::from(u32::from_le_bytes([a, b, c, d])),
            Scalar::F32 => f64::from(f32::from_le_bytes([a, b, c, d])),
            Scalar::F64 => f64::from_le_bytes([a, b, c, d, e, f, g, h]),
        }
    }

    /// Parses an ascii token of this type.
    fn parse_token(self, token: &str) -> Option<f64> {
        match self {
            Scalar::F32 => parse_f32(token).map(f64::from),
            Scalar::F64 => token.parse::<f64>().ok().or_else(|| {
                let unsigned = token.strip_prefix(['-', '+']).unwrap_or(token);
                unsigned.eq_ignore_ascii_case("nan").then_some(f64::NAN)
            }),
            Scalar::I8 => token.parse::<i8>().ok().map(f64::from),
            Scalar::U8 => token.parse::<u8>().ok().map(f64::from),
            Scalar::I16 => token.parse::<i16>().ok().map(f64::from),
            Scalar::U16 => token.parse::<u16>().ok().map(f64::from),
            Scalar::I32 => token.parse::<i32>().ok().map(f64::from),
            Scalar::U32 => token.parse::<u32>().ok().map(f64::from),
        }
    }
}

#[derive(Debug, Clone)]
enum PropertyKind {
    Scalar(Scalar),
    List { count: Scalar, item: Scalar },
}

#[derive(Debug, Clone)]
struct Property {
    name: String,
    kind: PropertyKind,
}

#[derive(Debug, Clone)]
struct Element {
    name: String,
    count: u64,
    properties: Vec<Property>,
}

struct Header {
    encoding: PlyEncoding,
    elements: Vec<Element>,
    data_offset: usize,
    header_lines: usize,
}

/// Which vertex properties are kept, by property index.
struct VertexPlan {
    element: usize,
    x: usize,
    y: usize,
    z: usize,
    rgb: Option<[usize; 3]>,
}

/// Reads a PLY file.
pub fn read(path: impl AsRef<Path>) -> Result<PointCloud, Error> {
    let path = path.as_ref();
    let bytes = read_file(path)?;
    from_bytes(&bytes).map_err(|source| Error::Ply {
        file: path.to_path_buf(),
        source: Box::new(source),
    })
}

/// Writes a PLY file.
pub fn write(
    path: impl AsRef<Path>,
    cloud: &PointCloud,
    options: &PlyWriteOptions,
) -> Result<(), Error> {
    write_file(path.as_ref(), &to_bytes(cloud, options))
}

/// Decodes a whole PLY file held in memory.
pub fn from_bytes(bytes: &[u8]) -> Result<PointCloud, PlyError> {
    let header = parse_header(bytes)?;
    let plan = plan_vertex(&header)?;
    let data = bytes.get(header.data_offset..).unwrap_or(&[]);
    let points = match header.encoding {
        PlyEncoding::Ascii => read_ascii(&header, &plan, data, header.data_offset)?,
        PlyEncoding::BinaryLittleEndian => read_binary(&header, &plan, data, false, bytes.len())?,
        PlyEncoding::BinaryBigEndian => read_binary(&header, &plan, data, true, bytes.len())?,
    };
    Ok(PointCloud::unorganized(points))
}

fn parse_header(bytes: &[u8]) -> Result<Header, PlyError> {
    let mut encoding = None;
    let mut elements: Vec<Element> = Vec::new();
    let mut pos = 0;
    let mut line_no = 0;
    loop {
        if pos >= bytes.len() {
            return Err(if line_no == 0 {
                PlyError::NotPly
            } else {
                PlyError::NoEndHeader
            });
        }
        let rest = bytes.get(pos..).unwrap_or(&[]);
        let (raw, next) = match rest.iter().position(|&b| b == b'\n') {
            Some(n) => (rest.get(..n).unwrap_or(&[]), pos + n + 1),
            None => (rest, bytes.len()),
        };
        pos = next;
        line_no += 1;
        let Ok(text) = std::str::from_utf8(raw) else {
            return Err(if line_no == 1 {
                PlyError::NotPly
            } else {
                PlyError::HeaderNotText { line: line_no }
            });
        };
        let text = text.trim();
        if line_no == 1 {
            if text != "ply" {
                return Err(PlyError::NotPly);
            }
            continue;
        }
        let words: Vec<&str> = text.split_whitespace().collect();
        let bad = |reason: &'static str| PlyError::BadHeaderLine {
            line: line_no,
            text: text.to_string(),
            reason,
        };
        let scalar = |name: &str| {
            Scalar::parse(name).ok_or_else(|| PlyError::UnknownType {
                line: line_no,
                value: name.to_string(),
            })
        };
        match words.as_slice() {
            [] => {}
            ["comment", ..] | ["obj_info", ..] => {}
            ["format", format, _version] => {
                encoding = Some(match *format {
                    "ascii" => PlyEncoding::Ascii,
                    "binary_little_endian" => PlyEncoding::BinaryLittleEndian,
                    "binary_big_endian" => PlyEncoding::BinaryBigEndian,
                    _ => return Err(bad("unknown format")),
                });
            }
            ["element", name, count] => {
                let count = count
                    .parse::<u64>()
                    .map_err(|_| bad("element count is not a number"))?;
                elements.push(Element {
                    name: name.to_string(),
                    count,
                    properties: Vec::new(),
                });
            }
            ["property", "list", count, item, name] => {
                let count = scalar(count)?;
                if !count.is_integer() {
                    return Err(bad("a list's length type must be an integer type"));
                }
                let item = scalar(item)?;
                let element = elements
                    .last_mut()
                    .ok_or_else(|| bad("property before any element"))?;
                element.properties.push(Property {
                    name: name.to_string(),
                    kind: PropertyKind::List { count, item },
                });
            }
            ["property", kind, name] => {
                let kind = scalar(kind)?;
                let element = elements
                    .last_mut()
                    .ok_or_else(|| bad("property before any element"))?;
                element.properties.push(Property {
                    name: name.to_string(),
                    kind: PropertyKind::Scalar(kind),
                });
            }
            ["end_header"] => {
                return Ok(Header {
                    encoding: encoding.ok_or(PlyError::NoFormat)?,
                    elements,
                    data_offset: pos,
                    header_lines: line_no,
                });
            }
            _ => return Err(bad("not a PLY header line")),
        }
    }
}

fn plan_vertex(header: &Header) -> Result<VertexPlan, PlyError> {
    let element = header
        .elements
        .iter()
        .position(|e| e.name == "vertex")
        .ok_or(PlyError::NoVertexElement)?;
    let vertex = header
        .elements
        .get(element)
        .ok_or(PlyError::NoVertexElement)?;
    let find = |name: &str| -> Result<Option<(usize, Scalar)>, PlyError> {
        let Some(index) = vertex.properties.iter().position(|p| p.name == name) else {
            return Ok(None);
        };
        match vertex.properties.get(index).map(|p| &p.kind) {
            Some(PropertyKind::Scalar(s)) => Ok(Some((index, *s))),
            _ => Err(PlyError::BadPropertyType {
                property: name.to_string(),
                found: "list".to_string(),
                expected: "a scalar",
            }),
        }
    };
    let coord = |name: &'static str| -> Result<usize, PlyError> {
        find(name)?
            .map(|(i, _)| i)
            .ok_or(PlyError::MissingProperty { property: name })
    };
    let colour = |name: &'static str| -> Result<Option<usize>, PlyError> {
        match find(name)? {
            None => Ok(None),
            Some((i, Scalar::U8)) => Ok(Some(i)),
            Some((_, other)) => Err(PlyError::BadPropertyType {
                property: name.to_string(),
                found: other.name().to_string(),
                expected: "uchar",
            }),
        }
    };
    let rgb = match (colour("red")?, colour("green")?, colour("blue")?) {
        (Some(r), Some(g), Some(b)) => Some([r, g, b]),
        (None, None, None) => None,
        (r, g, b) => {
            let names = [("red", r), ("green", g), ("blue", b)];
            let present = names.iter().find(|(_, i)| i.is_some()).map_or("", |n| n.0);
            let missing = names.iter().find(|(_, i)| i.is_none()).map_or("", |n| n.0);
            return Err(PlyError::PartialColour { present, missing });
        }
    };
    Ok(VertexPlan {
        element,
        x: coord("x")?,
        y: coord("y")?,
        z: coord("z")?,
        rgb,
    })
}

/// Collects one vertex's kept values as they are decoded.
struct VertexBuilder<'a> {
    plan: &'a VertexPlan,
    values: [f64; 6],
}

impl<'a> VertexBuilder<'a> {
    fn new(plan: &'a VertexPlan) -> Self {
        VertexBuilder {
            plan,
            values: [0.0; 6],
        }
    }

    fn set(&mut self, property: usize, value: f64) {
        let plan = self.plan;
        let slot = if property == plan.x {
            0
        } else if property == plan.y {
            1
        } else if property == plan.z {
            2
        } else {
            match plan.rgb {
                Some([r, _, _]) if property == r => 3,
                Some([_, g, _]) if property == g => 4,
                Some([_, _, b]) if property == b => 5,
                _ => return,
            }
        };
        if let Some(v) = self.values.get_mut(slot) {
            *v = value;
        }
    }

    fn point(&self) -> Point {
        let [x, y, z, r, g, b] = self.values;
        Point {
            x: x as f32,
            y: y as f32,
            z: z as f32,
            // Colour values are uchar, so these casts are exact.
            rgb: self.plan.rgb.map(|_| [r as u8, g as u8, b as u8]),
        }
    }
}

fn read_binary(
    header: &Header,
    plan: &VertexPlan,
    data: &[u8],
    big_endian: bool,
    file_len: usize,
) -> Result<Vec<Point>, PlyError> {
    let base = header.data_offset;
    let mut points = Vec::new();
    let mut at = 0usize;
    for (e_index, element) in header.elements.iter().enumerate() {
        let is_vertex = e_index == plan.element;
        if element.properties.is_empty() {
            // Nothing to read, however large the count.
            continue;
        }
        if is_vertex {
            // Bounded by the data so a lying count cannot reserve memory.
            points.reserve((element.count as usize).min(data.len() / 3));
        }
        for index in 0..element.count {
            let mut vertex = VertexBuilder::new(plan);
            for (p_index, property) in element.properties.iter().enumerate() {
                let truncated = |needed: u64| PlyError::Truncated {
                    element: element.name.clone(),
                    index,
                    count: element.count,
                    property: property.name.clone(),
                    offset: base + at,
                    needed,
                    file_len,
                };
                match property.kind {
                    PropertyKind::Scalar(s) => {
                        let bytes = data
                            .get(at..at + s.size())
                            .ok_or_else(|| truncated(s.size() as u64))?;
                        if is_vertex {
                            vertex.set(p_index, s.decode(bytes, big_endian));
                        }
                        at += s.size();
                    }
                    PropertyKind::List { count, item } => {
                        let bytes = data
                            .get(at..at + count.size())
                            .ok_or_else(|| truncated(count.size() as u64))?;
                        let len = count.decode(bytes, big_endian);
                        if len < 0.0 {
                            return Err(PlyError::NegativeListLength {
                                element: element.name.clone(),
                                index,
                                property: property.name.clone(),
                                value: len as i64,
                            });
                        }
                        let skip = (len as u64).saturating_mul(item.size() as u64);
                        let end = (at + count.size()) as u64 + skip;
                        if end > data.len() as u64 {
                            return Err(truncated(count.size() as u64 + skip));
                        }
                        at = end as usize;
                    }
                }
            }
            if is_vertex {
                points.push(vertex.point());
            }
        }
    }
    Ok(points)
}

fn read_ascii(
    header: &Header,
    plan: &VertexPlan,
    data: &[u8],
    data_offset: usize,
) -> Result<Vec<Point>, PlyError> {
    let text = std::str::from_utf8(data).map_err(|e| PlyError::AsciiNotText {
        offset: data_offset + e.valid_up_to(),
    })?;
    // Tokens with their file line number; PLY ascii need not put one element
    // per line, so the body is read as one stream of values.
    let mut tokens = text.lines().enumerate().flat_map(|(i, line)| {
        line.split_whitespace()
            .map(move |t| (header.header_lines + 1 + i, t))
    });
    let mut points = Vec::new();
    for (e_index, element) in header.elements.iter().enumerate() {
        let is_vertex = e_index == plan.element;
        if element.properties.is_empty() {
            continue;
        }
        if is_vertex {
            points.reserve((element.count as usize).min(data.len() / 6));
        }
        for index in 0..element.count {
            let mut vertex = VertexBuilder::new(plan);
            for (p_index, property) in element.properties.iter().enumerate() {
                let mut next = |kind: Scalar| -> Result<f64, PlyError> {
                    let (line, token) = tokens.next().ok_or_else(|| PlyError::AsciiEnded {
                        element: element.name.clone(),
                        index,
                        count: element.count,
                        property: property.name.clone(),
                    })?;
                    kind.parse_token(token)
                        .ok_or_else(|| PlyError::AsciiBadValue {
                            line,
                            element: element.name.clone(),
                            index,
                            property: property.name.clone(),
                            value: token.to_string(),
                            kind: kind.name(),
                        })
                };
                match property.kind {
                    PropertyKind::Scalar(s) => {
                        let value = next(s)?;
                        if is_vertex {
                            vertex.set(p_index, value);
                        }
                    }
                    PropertyKind::List { count, item } => {
                        let len = next(count)?;
                        if len < 0.0 {
                            return Err(PlyError::NegativeListLength {
                                element: element.name.clone(),
                                index,
                                property: property.name.clone(),
                                value: len as i64,
                            });
                        }
                        for _ in 0..len as u64 {
                            next(item)?;
                        }
                    }
                }
            }
            if is_vertex {
                points.push(vertex.point());
            }
        }
    }
    Ok(points)
}

/// Encodes a cloud's points as a PLY file (organization is not kept: PLY
/// has no width/height; NaN points are written as they are).
pub fn to_bytes(cloud: &PointCloud, options: &PlyWriteOptions) -> Vec<u8> {
    let ascii = options.encoding == PlyEncoding::Ascii;
    let mut out = format!(
        "ply\nformat {} 1.0\ncomment written by pcs-formats\nelement vertex {}\n\
         property float x\nproperty float y\nproperty float z\n",
        if ascii {
            "ascii"
        } else {
            "binary_little_endian"
        },
        cloud.points.len()
    );
    if options.colour {
        out.push_str("property uchar red\nproperty uchar green\nproperty uchar blue\n");
    }
    out.push_str("end_header\n");
    let mut out = out.into_bytes();
    for p in &cloud.points {
        let [r, g, b] = p.rgb.unwrap_or([0, 0, 0]);
        if ascii {
            use std::io::Write;
            // Writing into a Vec cannot fail.
            let _ = write!(out, "{:?} {:?} {:?}", p.x, p.y, p.z);
            if options.colour {
                let _ = write!(out, " {r} {g} {b}");
            }
            out.push(b'\n');
        } else {
            out.extend_from_slice(&p.x.to_le_bytes());
            out.extend_from_slice(&p.y.to_le_bytes());
            out.extend_from_slice(&p.z.to_le_bytes());
            if options.colour {
                out.extend_from_slice(&[r, g, b]);
            }
        }
    }
    out
}
