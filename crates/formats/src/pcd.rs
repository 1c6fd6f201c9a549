//! PCD, PCL's point cloud file format (version 0.7 and the older 0.5/0.6
//! headers that say `COLUMNS` for `FIELDS`).
//!
//! A file is a text header, one `KEY values…` per line, ending with the
//! `DATA` line, then the points:
//!
//! - `ascii`: one point a line, the values of every field in order;
//! - `binary`: points back to back, each field little endian;
//! - `binary_compressed`: a `u32` compressed size, a `u32` uncompressed size
//!   and one [`crate::lzf`] block; inside, each field is stored contiguously
//!   (all `x`, then all `y`, …), not point by point.
//!
//! Reading keeps `x y z` (any numeric type, converted to `f32`) and the
//! colour of a 4-byte `rgb` or `rgba` field (`0x00RRGGBB`, alpha in the top
//! byte ignored); every other field is skipped by its SIZE × COUNT bytes
//! (or COUNT tokens in `ascii`).
//!
//! Writing produces `x y z` as `F 4` and, with colour, `rgb`: `F 4` in
//! `binary`/`binary_compressed` (PCL's `PointXYZRGB` layout; the bits are
//! the packed integer), `U 4` in `ascii` so the text is an unambiguous
//! integer (packed colours as floats are subnormals or NaNs, which several
//! readers mangle).

use std::path::Path;

use crate::error::{read_file, write_file};
use crate::lzf::{self, LzfError};
use crate::{CloudShapeError, Error, Point, PointCloud};

/// How the points of a PCD file are stored (its `DATA` line).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PcdEncoding {
    Ascii,
    #[default]
    Binary,
    BinaryCompressed,
}

impl PcdEncoding {
    /// The word on the `DATA` line.
    pub fn keyword(self) -> &'static str {
        match self {
            PcdEncoding::Ascii => "ascii",
            PcdEncoding::Binary => "binary",
            PcdEncoding::BinaryCompressed => "binary_compressed",
        }
    }
}

/// A field's `TYPE`: `F` float, `U` unsigned, `I` signed integer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PcdType {
    Float,
    Unsigned,
    Signed,
}

/// One column of the header: a name with its `SIZE`, `TYPE` and `COUNT`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PcdField {
    pub name: String,
    /// Bytes per value: 1, 2, 4 or 8 (4 or 8 for floats).
    pub size: u8,
    pub kind: PcdType,
    /// Values per point (e.g. 33 for an FPFH histogram).
    pub count: u32,
}

impl PcdField {
    /// Bytes this field takes in one point.
    pub fn bytes(&self) -> u64 {
        u64::from(self.size) * u64::from(self.count)
    }
}

/// A parsed and validated PCD header.
#[derive(Debug, Clone, PartialEq)]
pub struct PcdHeader {
    /// The `VERSION` value, if the file has one (e.g. `0.7`).
    pub version: Option<String>,
    pub fields: Vec<PcdField>,
    pub width: u32,
    pub height: u32,
    /// `VIEWPOINT`: translation then quaternion (tx ty tz qw qx qy qz).
    pub viewpoint: [f64; 7],
    /// `POINTS`; equal to `width × height` once validated.
    pub points: u64,
    pub encoding: PcdEncoding,
    /// Byte offset of the first data byte (just after the `DATA` line).
    pub data_offset: usize,
    /// Number of header lines, so ascii errors can give file line numbers.
    pub header_lines: usize,
}

impl PcdHeader {
    /// Bytes of one point in `binary` data.
    pub fn point_size(&self) -> u64 {
        self.fields
            .iter()
            .fold(0u64, |sum, f| sum.saturating_add(f.bytes()))
    }
}

/// What is wrong with PCD input. Line numbers count from 1 over the whole
/// file; byte offsets are from the start of the file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PcdError {
    #[error("header line {line} is not text (bytes that are not UTF-8)")]
    HeaderNotText { line: usize },
    #[error("header has no DATA line (the header ends with `DATA ascii|binary|binary_compressed`)")]
    NoDataLine,
    #[error("header line {line}: unknown key {key:?}")]
    UnknownKey { line: usize, key: String },
    #[error("header line {line}: {key} appears a second time")]
    DuplicateKey { line: usize, key: String },
    #[error("header has no {key} line")]
    MissingKey { key: &'static str },
    #[error("header line {line}: {key} value {value:?} is not valid: {reason}")]
    BadValue {
        line: usize,
        key: &'static str,
        value: String,
        reason: &'static str,
    },
    #[error("header line {line}: {key} has {found} values but FIELDS names {expected} fields")]
    FieldCountMismatch {
        line: usize,
        key: &'static str,
        expected: usize,
        found: usize,
    },
    #[error("field {field:?} has SIZE {size} TYPE {kind}, which is not a PCD type")]
    UnsupportedField { field: String, size: u8, kind: char },
    #[error("field {field:?} is named twice in FIELDS")]
    DuplicateField { field: String },
    #[error("header has no {field:?} field; x, y and z are required")]
    MissingField { field: &'static str },
    #[error("field {field:?} must have {expected}, but has SIZE {size} COUNT {count}")]
    BadFieldShape {
        field: String,
        expected: &'static str,
        size: u8,
        count: u32,
    },
    #[error("POINTS {points} is not WIDTH × HEIGHT = {width} × {height}")]
    PointsMismatch {
        points: u64,
        width: u32,
        height: u32,
    },
    #[error("the cloud ({points} points of {point_size} bytes) is too large to address")]
    TooLarge { points: u64, point_size: u64 },
    #[error(
        "binary data is truncated: point {point} of {points} (starting at byte {offset}) needs {point_size} bytes but the file ends at byte {file_len}"
    )]
    Truncated {
        point: u64,
        points: u64,
        offset: u64,
        point_size: u64,
        file_len: usize,
    },
    #[error(
        "binary_compressed data at byte {offset} is too short for its 8-byte size prefix (file ends at byte {file_len})"
    )]
    CompressedPrefixTruncated { offset: usize, file_len: usize },
    #[error(
        "binary_compressed uncompressed size {declared} (at byte {offset}) is not POINTS × point size = {points} × {point_size} = {expected}"
    )]
    UncompressedSizeMismatch {
        offset: usize,
        declared: u32,
        points: u64,
        point_size: u64,
        expected: u64,
    },
    #[error(
        "binary_compressed block declared as {declared} bytes from byte {offset}, but the file ends at byte {file_len}"
    )]
    CompressedTruncated {
        offset: usize,
        declared: u32,
        file_len: usize,
    },
    #[error("binary_compressed block at byte {offset}: {source}")]
    Lzf {
        offset: usize,
        #[source]
        source: LzfError,
    },
    #[error("ascii data line {line} is not text (bytes that are not UTF-8)")]
    AsciiNotText { line: usize },
    #[error("ascii line {line} (point {point}) has {found} values, the fields need {expected}")]
    AsciiValueCount {
        line: usize,
        point: u64,
        expected: usize,
        found: usize,
    },
    #[error(
        "ascii line {line} (point {point}): field {field:?} value {value:?} is not a valid {kind}"
    )]
    AsciiBadValue {
        line: usize,
        point: u64,
        field: String,
        value: String,
        kind: &'static str,
    },
    #[error("ascii data has {found} points but POINTS declares {declared}")]
    AsciiTooFewPoints { found: u64, declared: u64 },
    #[error("ascii line {line}: more points than the {declared} POINTS declares")]
    AsciiTooManyPoints { line: usize, declared: u64 },
    #[error(transparent)]
    Shape(#[from] CloudShapeError),
}

/// What to write: the encoding, and whether to write an `rgb` field.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PcdWriteOptions {
    pub encoding: PcdEncoding,
    /// Write `rgb`; points without colour are written black.
    pub colour: bool,
}

impl PcdWriteOptions {
    pub fn new(encoding: PcdEncoding, colour: bool) -> Self {
        PcdWriteOptions { encoding, colour }
    }
}

/// Reads a PCD file.
pub fn read(path: impl AsRef<Path>) -> Result<PointCloud, Error> {
    let path = path.as_ref();
    let bytes = read_file(path)?;
    from_bytes(&bytes).map_err(|source| Error::Pcd {
        file: path.to_path_buf(),
        source: Box::new(source),
    })
}

/// Reads only the header of a PCD file (the whole file is read, since the
/// header's end is only known by finding the `DATA` line).
pub fn read_header(path: impl AsRef<Path>) -> Result<PcdHeader, Error> {
    let path = path.as_ref();
    let bytes = read_file(path)?;
    parse_header(&bytes).map_err(|source| Error::Pcd {
        file: path.to_path_buf(),
        source: Box::new(source),
    })
}

/// Writes a PCD file.
pub fn write(
    path: impl AsRef<Path>,
    cloud: &PointCloud,
    options: &PcdWriteOptions,
) -> Result<(), Error> {
    let path = path.as_ref();
    let bytes = to_bytes(cloud, options).map_err(|source| Error::Pcd {
        file: path.to_path_buf(),
        source: Box::new(source),
    })?;
    write_file(path, &bytes)
}

/// Decodes a whole PCD file held in memory.
pub fn from_bytes(bytes: &[u8]) -> Result<PointCloud, PcdError> {
    let header = parse_header(bytes)?;
    let layout = Layout::new(&header)?;
    let data = bytes.get(header.data_offset..).unwrap_or(&[]);
    let points = match header.encoding {
        PcdEncoding::Ascii => read_ascii(&header, &layout, data)?,
        PcdEncoding::Binary => read_binary(&header, &layout, data, bytes.len())?,
        PcdEncoding::BinaryCompressed => read_compressed(&header, &layout, data, bytes.len())?,
    };
    Ok(PointCloud {
        width: header.width,
        height: header.height,
        points,
    })
}

/// Parses and validates the header at the start of `bytes`.
pub fn parse_header(bytes: &[u8]) -> Result<PcdHeader, PcdError> {
    let mut version = None;
    let mut names: Option<(usize, Vec<String>)> = None;
    let mut sizes: Option<(usize, Vec<u8>)> = None;
    let mut types: Option<(usize, Vec<PcdType>)> = None;
    let mut counts: Option<(usize, Vec<u32>)> = None;
    let mut width: Option<u32> = None;
    let mut height: Option<u32> = None;
    let mut viewpoint: Option<[f64; 7]> = None;
    let mut points: Option<u64> = None;

    let mut pos = 0;
    let mut line_no = 0;
    loop {
        if pos >= bytes.len() {
            return Err(PcdError::NoDataLine);
        }
        let rest = bytes.get(pos..).unwrap_or(&[]);
        let (raw, next) = match rest.iter().position(|&b| b == b'\n') {
            Some(n) => (rest.get(..n).unwrap_or(&[]), pos + n + 1),
            None => (rest, bytes.len()),
        };
        pos = next;
        line_no += 1;
        let line = std::str::from_utf8(raw)
            .map_err(|_| PcdError::HeaderNotText { line: line_no })?
            .trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut words = line.split_whitespace();
        let key = words.next().unwrap_or("");
        let values: Vec<&str> = words.collect();
        let line = line_no;
        let first = |key: &'static str| -> Result<&str, PcdError> {
            match values.as_slice() {
                [one] => Ok(one),
                _ => Err(PcdError::BadValue {
                    line,
                    key,
                    value: values.join(" "),
                    reason: "expected exactly one value",
                }),
            }
        };
        let duplicate = || PcdError::DuplicateKey {
            line,
            key: key.to_string(),
        };
        match key {
            "VERSION" => {
                if version.is_some() {
                    return Err(duplicate());
                }
                version = Some(values.join(" "));
            }
            "FIELDS" | "COLUMNS" => {
                if names.is_some() {
                    return Err(duplicate());
                }
                if values.is_empty() {
                    return Err(PcdError::BadValue {
                        line,
                        key: "FIELDS",
                        value: String::new(),
                        reason: "at least one field is needed",
                    });
                }
                names = Some((line, values.iter().map(|s| s.to_string()).collect()));
            }
            "SIZE" => {
                if sizes.is_some() {
                    return Err(duplicate());
                }
                let parsed = values
                    .iter()
                    .map(|v| parse_num::<u8>(v, line, "SIZE", "not a byte count"))
                    .collect::<Result<_, _>>()?;
                sizes = Some((line, parsed));
            }
            "TYPE" => {
                if types.is_some() {
                    return Err(duplicate());
                }
                let parsed = values
                    .iter()
                    .map(|v| match *v {
                        "F" => Ok(PcdType::Float),
                        "U" => Ok(PcdType::Unsigned),
                        "I" => Ok(PcdType::Signed),
                        other => Err(PcdError::BadValue {
                            line,
                            key: "TYPE",
                            value: other.to_string(),
                            reason: "expected F, U or I",
                        }),
                    })
                    .collect::<Result<_, _>>()?;
                types = Some((line, parsed));
            }
            "COUNT" => {
                if counts.is_some() {
                    return Err(duplicate());
                }
                let parsed = values
                    .iter()
                    .map(|v| {
                        let n = parse_num::<u32>(v, line, "COUNT", "not a count")?;
                        if n == 0 {
                            return Err(PcdError::BadValue {
                                line,
                                key: "COUNT",
                                value: v.to_string(),
                                reason: "a count must be at least 1",
                            });
                        }
                        Ok(n)
                    })
                    .collect::<Result<_, _>>()?;
                counts = Some((line, parsed));
            }
            "WIDTH" => {
                if width.is_some() {
                    return Err(duplicate());
                }
                width = Some(parse_num(first("WIDTH")?, line, "WIDTH", "not a u32")?);
            }
            "HEIGHT" => {
                if height.is_some() {
                    return Err(duplicate());
                }
                height = Some(parse_num(first("HEIGHT")?, line, "HEIGHT", "not a u32")?);
            }
            "VIEWPOINT" => {
                if viewpoint.is_some() {
                    return Err(duplicate());
                }
                let bad = || PcdError::BadValue {
                    line,
                    key: "VIEWPOINT",
                    value: values.join(" "),
                    reason: "expected 7 numbers (tx ty tz qw qx qy qz)",
                };
                let parsed: Vec<f64> = values
                    .iter()
                    .map(|v| v.parse::<f64>().map_err(|_| bad()))
                    .collect::<Result<_, _>>()?;
                viewpoint = Some(parsed.try_into().map_err(|_| bad())?);
            }
            "POINTS" => {
                if points.is_some() {
                    return Err(duplicate());
                }
                points = Some(parse_num(first("POINTS")?, line, "POINTS", "not a count")?);
            }
            "DATA" => {
                let value = first("DATA")?;
                let encoding = match value {
                    "ascii" => PcdEncoding::Ascii,
                    "binary" => PcdEncoding::Binary,
                    "binary_compressed" => PcdEncoding::BinaryCompressed,
                    other => {
                        return Err(PcdError::BadValue {
                            line,
                            key: "DATA",
                            value: other.to_string(),
                            reason: "expected ascii, binary or binary_compressed",
                        });
                    }
                };
                return finish_header(
                    version, names, sizes, types, counts, width, height, viewpoint, points,
                    encoding, pos, line,
                );
            }
            other => {
                return Err(PcdError::UnknownKey {
                    line,
                    key: other.to_string(),
                });
            }
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn finish_header(
    version: Option<String>,
    names: Option<(usize, Vec<String>)>,
    sizes: Option<(usize, Vec<u8>)>,
    types: Option<(usize, Vec<PcdType>)>,
    counts: Option<(usize, Vec<u32>)>,
    width: Option<u32>,
    height: Option<u32>,
    viewpoint: Option<[f64; 7]>,
    points: Option<u64>,
    encoding: PcdEncoding,
    data_offset: usize,
    header_lines: usize,
) -> Result<PcdHeader, PcdError> {
    let (_, names) = names.ok_or(PcdError::MissingKey { key: "FIELDS" })?;
    let (size_line, sizes) = sizes.ok_or(PcdError::MissingKey { key: "SIZE" })?;
    let (type_line, types) = types.ok_or(PcdError::MissingKey { key: "TYPE" })?;
    // COUNT is optional in old headers: one value per field then.
    let (count_line, counts) = counts.unwrap_or((0, vec![1; names.len()]));
    for (line, key, found) in [
        (size_line, "SIZE", sizes.len()),
        (type_line, "TYPE", types.len()),
        (count_line, "COUNT", counts.len()),
    ] {
        if found != names.len() {
            return Err(PcdError::FieldCountMismatch {
                line,
                key,
                expected: names.len(),
                found,
            });
        }
    }
    let mut fields: Vec<PcdField> = Vec::with_capacity(names.len());
    for (((name, size), kind), count) in names.into_iter().zip(sizes).zip(types).zip(counts) {
        let valid = match kind {
            PcdType::Float => matches!(size, 4 | 8),
            PcdType::Unsigned | PcdType::Signed => matches!(size, 1 | 2 | 4 | 8),
        };
        if !valid {
            return Err(PcdError::UnsupportedField {
                field: name,
                size,
                kind: type_char(kind),
            });
        }
        // Padding columns ("_") may repeat; real names may not.
        if name != "_" && fields.iter().any(|f| f.name == name) {
            return Err(PcdError::DuplicateField { field: name });
        }
        fields.push(PcdField {
            name,
            size,
            kind,
            count,
        });
    }
    let width = width.ok_or(PcdError::MissingKey { key: "WIDTH" })?;
    // HEIGHT is absent in 0.5 headers, whose clouds are all unorganized.
    let height = height.unwrap_or(1);
    let product = u64::from(width) * u64::from(height);
    let points = points.unwrap_or(product);
    if points != product {
        return Err(PcdError::PointsMismatch {
            points,
            width,
            height,
        });
    }
    Ok(PcdHeader {
        version,
        fields,
        width,
        height,
        viewpoint: viewpoint.unwrap_or([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]),
        points,
        encoding,
        data_offset,
        header_lines,
    })
}

fn parse_num<T: std::str::FromStr>(
    value: &str,
    line: usize,
    key: &'static str,
    reason: &'static str,
) -> Result<T, PcdError> {
    value.parse().map_err(|_| PcdError::BadValue {
        line,
        key,
        value: value.to_string(),
        reason,
    })
}

fn type_char(kind: PcdType) -> char {
    match kind {
        PcdType::Float => 'F',
        PcdType::Unsigned => 'U',
        PcdType::Signed => 'I',
    }
}

/// Where one kept value lives in a point.
#[derive(Debug, Clone, Copy)]
struct Slot {
    field: usize,
    /// Byte offset within a binary point.
    byte: usize,
    /// Index of the value among an ascii line's values.
    token: usize,
    size: u8,
    kind: PcdType,
}

/// Where x, y, z and the colour are, worked out once from the header.
struct Layout {
    x: Slot,
    y: Slot,
    z: Slot,
    rgb: Option<Slot>,
    point_size: usize,
    tokens_per_point: usize,
    /// Byte offset of each field within a binary point.
    field_offsets: Vec<usize>,
    total_bytes: usize,
}

impl Layout {
    fn new(header: &PcdHeader) -> Result<Layout, PcdError> {
        let too_large = || PcdError::TooLarge {
            points: header.points,
            point_size: header.point_size(),
        };
        let mut byte = 0usize;
        let mut token = 0usize;
        let mut field_offsets = Vec::with_capacity(header.fields.len());
        let mut slots = Vec::with_capacity(header.fields.len());
        for (index, field) in header.fields.iter().enumerate() {
            field_offsets.push(byte);
            slots.push(Slot {
                field: index,
                byte,
                token,
                size: field.size,
                kind: field.kind,
            });
            let field_bytes = usize::try_from(field.bytes()).map_err(|_| too_large())?;
            byte = byte.checked_add(field_bytes).ok_or_else(too_large)?;
            token = token
                .checked_add(field.count as usize)
                .ok_or_else(too_large)?;
        }
        let find = |name: &str| header.fields.iter().position(|f| f.name == name);
        let scalar = |name: &'static str| -> Result<Slot, PcdError> {
            let index = find(name).ok_or(PcdError::MissingField { field: name })?;
            let field = header
                .fields
                .get(index)
                .ok_or(PcdError::MissingField { field: name })?;
            if field.count != 1 {
                return Err(PcdError::BadFieldShape {
                    field: field.name.clone(),
                    expected: "COUNT 1",
                    size: field.size,
                    count: field.count,
                });
            }
            slots
                .get(index)
                .copied()
                .ok_or(PcdError::MissingField { field: name })
        };
        let rgb = match find("rgb").or_else(|| find("rgba")) {
            None => None,
            Some(index) => {
                let field = header
                    .fields
                    .get(index)
                    .ok_or(PcdError::MissingField { field: "rgb" })?;
                if field.size != 4 || field.count != 1 {
                    return Err(PcdError::BadFieldShape {
                        field: field.name.clone(),
                        expected: "SIZE 4 COUNT 1 (packed 0x00RRGGBB)",
                        size: field.size,
                        count: field.count,
                    });
                }
                slots.get(index).copied()
            }
        };
        let points = usize::try_from(header.points).map_err(|_| too_large())?;
        let total_bytes = points.checked_mul(byte).ok_or_else(too_large)?;
        Ok(Layout {
            x: scalar("x")?,
            y: scalar("y")?,
            z: scalar("z")?,
            rgb,
            point_size: byte,
            tokens_per_point: token,
            field_offsets,
            total_bytes,
        })
    }
}

/// A little-endian value as `f32` (coordinates of any numeric type).
fn coord_from(bytes: &[u8], kind: PcdType) -> f32 {
    match (kind, bytes) {
        (PcdType::Float, &[a, b, c, d]) => f32::from_le_bytes([a, b, c, d]),
        (PcdType::Float, &[a, b, c, d, e, f, g, h]) => {
            f64::from_le_bytes([a, b, c, d, e, f, g, h]) as f32
        }
        (PcdType::Unsigned, _) => le_u64(bytes) as f32,
        (PcdType::Signed, _) => {
            // Sign-extend from the field's width.
            let bits = 8 * bytes.len() as u32;
            let raw = le_u64(bytes);
            let shift = 64u32.saturating_sub(bits);
            (((raw << shift) as i64) >> shift) as f32
        }
        // Sizes are validated in the header; anything else reads as NaN
        // rather than panicking.
        (PcdType::Float, _) => f32::NAN,
    }
}

fn le_u64(bytes: &[u8]) -> u64 {
    bytes
        .iter()
        .rev()
        .fold(0u64, |acc, &b| (acc << 8) | u64::from(b))
}

fn unpack_rgb(packed: u32) -> [u8; 3] {
    let [b, g, r, _] = packed.to_le_bytes();
    [r, g, b]
}

fn read_binary(
    header: &PcdHeader,
    layout: &Layout,
    data: &[u8],
    file_len: usize,
) -> Result<Vec<Point>, PcdError> {
    if data.len() < layout.total_bytes {
        let point = data.len().checked_div(layout.point_size).unwrap_or(0) as u64;
        return Err(PcdError::Truncated {
            point,
            points: header.points,
            offset: header.data_offset as u64 + point * layout.point_size as u64,
            point_size: layout.point_size as u64,
            file_len,
        });
    }
    fn get<'a>(point: &'a [u8], slot: &Slot) -> Option<&'a [u8]> {
        point.get(slot.byte..slot.byte + usize::from(slot.size))
    }
    let mut points = Vec::with_capacity(header.points as usize);
    if layout.point_size == 0 {
        return Ok(points);
    }
    for raw in data
        .chunks_exact(layout.point_size)
        .take(header.points as usize)
    {
        let coord = |slot: &Slot| get(raw, slot).map_or(f32::NAN, |b| coord_from(b, slot.kind));
        let rgb = layout.rgb.as_ref().and_then(|slot| {
            let b = get(raw, slot)?;
            Some(unpack_rgb(le_u64(b) as u32))
        });
        points.push(Point {
            x: coord(&layout.x),
            y: coord(&layout.y),
            z: coord(&layout.z),
            rgb,
        });
    }
    Ok(points)
}

fn read_compressed(
    header: &PcdHeader,
    layout: &Layout,
    data: &[u8],
    file_len: usize,
) -> Result<Vec<Point>, PcdError> {
    let offset = header.data_offset;
    let prefix = |at: usize| -> Option<u32> {
        let b = data.get(at..at + 4)?;
        Some(u32::from_le_bytes([
            *b.first()?,
            *b.get(1)?,
            *b.get(2)?,
            *b.get(3)?,
        ]))
    };
    let (Some(compressed_size), Some(uncompressed_size)) = (prefix(0), prefix(4)) else {
        return Err(PcdError::CompressedPrefixTruncated { offset, file_len });
    };
    if u64::from(uncompressed_size) != layout.total_bytes as u64 {
        return Err(PcdError::UncompressedSizeMismatch {
            offset: offset + 4,
            declared: uncompressed_size,
            points: header.points,
            point_size: layout.point_size as u64,
            expected: layout.total_bytes as u64,
        });
    }
    let block = data
        .get(8..8 + compressed_size as usize)
        .ok_or(PcdError::CompressedTruncated {
            offset: offset + 8,
            declared: compressed_size,
            file_len,
        })?;
    let soa = lzf::decompress(block, layout.total_bytes).map_err(|source| PcdError::Lzf {
        offset: offset + 8,
        source,
    })?;
    let n = header.points as usize;
    // Field f of point i is at n × offset(f) + i × size(f).
    let column = |slot: &Slot, i: usize| -> Option<&[u8]> {
        let base = layout.field_offsets.get(slot.field)?.checked_mul(n)?;
        let size = usize::from(slot.size);
        let start = base.checked_add(i.checked_mul(size)?)?;
        soa.get(start..start.checked_add(size)?)
    };
    let mut points = Vec::with_capacity(n);
    for i in 0..n {
        let coord = |slot: &Slot| column(slot, i).map_or(f32::NAN, |b| coord_from(b, slot.kind));
        let rgb = layout
            .rgb
            .as_ref()
            .and_then(|slot| Some(unpack_rgb(le_u64(column(slot, i)?) as u32)));
        points.push(Point {
            x: coord(&layout.x),
            y: coord(&layout.y),
            z: coord(&layout.z),
            rgb,
        });
    }
    Ok(points)
}

fn read_ascii(header: &PcdHeader, layout: &Layout, data: &[u8]) -> Result<Vec<Point>, PcdError> {
    let declared = header.points;
    // Capacity bounded by the data: a point takes at least two bytes.
    let mut points = Vec::with_capacity((declared as usize).min(data.len() / 2));
    let lines = data.split(|&b| b == b'\n');
    for (line_no, raw) in (header.header_lines + 1..).zip(lines) {
        let line =
            std::str::from_utf8(raw).map_err(|_| PcdError::AsciiNotText { line: line_no })?;
        if line.trim().is_empty() {
            continue;
        }
        let point = points.len() as u64;
        if point >= declared {
            return Err(PcdError::AsciiTooManyPoints {
                line: line_no,
                declared,
            });
        }
        let tokens: Vec<&str> = line.split_whitespace().collect();
        if tokens.len() != layout.tokens_per_point {
            return Err(PcdError::AsciiValueCount {
                line: line_no,
                point,
                expected: layout.tokens_per_point,
                found: tokens.len(),
            });
        }
        let bad = |slot: &Slot, value: &str, kind: &'static str| PcdError::AsciiBadValue {
            line: line_no,
            point,
            field: header
                .fields
                .get(slot.field)
                .map(|f| f.name.clone())
                .unwrap_or_default(),
            value: value.to_string(),
            kind,
        };
        let coord = |slot: &Slot| -> Result<f32, PcdError> {
            let token = tokens.get(slot.token).copied().unwrap_or("");
            let parsed = match slot.kind {
                PcdType::Float => parse_f32(token),
                PcdType::Unsigned => token.parse::<u64>().ok().map(|v| v as f32),
                PcdType::Signed => token.parse::<i64>().ok().map(|v| v as f32),
            };
            parsed.ok_or_else(|| bad(slot, token, "number"))
        };
        let rgb = match &layout.rgb {
            None => None,
            Some(slot) => {
                let token = tokens.get(slot.token).copied().unwrap_or("");
                // Current PCL writes packed colour as an integer even for
                // TYPE F; older writers printed the float whose bits it is.
                let packed = token
                    .parse::<u32>()
                    .ok()
                    .or_else(|| token.parse::<i32>().ok().map(|v| v as u32))
                    .or_else(|| match slot.kind {
                        PcdType::Float => parse_f32(token).map(f32::to_bits),
                        _ => None,
                    })
                    .ok_or_else(|| bad(slot, token, "packed colour"))?;
                Some(unpack_rgb(packed))
            }
        };
        points.push(Point {
            x: coord(&layout.x)?,
            y: coord(&layout.y)?,
            z: coord(&layout.z)?,
            rgb,
        });
    }
    if (points.len() as u64) < declared {
        return Err(PcdError::AsciiTooFewPoints {
            found: points.len() as u64,
            declared,
        });
    }
    Ok(points)
}

/// Encodes a cloud as a PCD file.
pub fn to_bytes(cloud: &PointCloud, options: &PcdWriteOptions) -> Result<Vec<u8>, PcdError> {
    cloud.check_shape()?;
    let colour = options.colour;
    let packed = |p: &Point| -> u32 {
        let [r, g, b] = p.rgb.unwrap_or([0, 0, 0]);
        u32::from_le_bytes([b, g, r, 0])
    };
    let (fields, sizes, types, counts) = if colour {
        let rgb_type = if options.encoding == PcdEncoding::Ascii {
            "U"
        } else {
            "F"
        };
        (
            "x y z rgb".to_string(),
            "4 4 4 4",
            format!("F F F {rgb_type}"),
            "1 1 1 1",
        )
    } else {
        ("x y z".to_string(), "4 4 4", "F F F".to_string(), "1 1 1")
    };
    let mut out = format!(
        "# .PCD v0.7 - Point Cloud Data file format\n\
         VERSION 0.7\n\
         FIELDS {fields}\n\
         SIZE {sizes}\n\
         TYPE {types}\n\
         COUNT {counts}\n\
         WIDTH {}\n\
         HEIGHT {}\n\
         VIEWPOINT 0 0 0 1 0 0 0\n\
         POINTS {}\n\
         DATA {}\n",
        cloud.width,
        cloud.height,
        cloud.points.len(),
        options.encoding.keyword()
    )
    .into_bytes();
    match options.encoding {
        PcdEncoding::Ascii => {
            use std::io::Write;
            for p in &cloud.points {
                // Writing into a Vec cannot fail.
                let _ = write!(
                    out,
                    "{} {} {}",
                    ascii_float(p.x),
                    ascii_float(p.y),
                    ascii_float(p.z)
                );
                if colour {
                    let _ = write!(out, " {}", packed(p));
                }
                out.push(b'\n');
            }
        }
        PcdEncoding::Binary => {
            for p in &cloud.points {
                out.extend_from_slice(&p.x.to_le_bytes());
                out.extend_from_slice(&p.y.to_le_bytes());
                out.extend_from_slice(&p.z.to_le_bytes());
                if colour {
                    out.extend_from_slice(&packed(p).to_le_bytes());
                }
            }
        }
        PcdEncoding::BinaryCompressed => {
            let mut soa = Vec::with_capacity(cloud.points.len() * 16);
            soa.extend(cloud.points.iter().flat_map(|p| p.x.to_le_bytes()));
            soa.extend(cloud.points.iter().flat_map(|p| p.y.to_le_bytes()));
            soa.extend(cloud.points.iter().flat_map(|p| p.z.to_le_bytes()));
            if colour {
                soa.extend(cloud.points.iter().flat_map(|p| packed(p).to_le_bytes()));
            }
            let packed_block = lzf::compress(&soa);
            let too_large = || PcdError::TooLarge {
                points: cloud.points.len() as u64,
                point_size: if colour { 16 } else { 12 },
            };
            let compressed = u32::try_from(packed_block.len()).map_err(|_| too_large())?;
            let uncompressed = u32::try_from(soa.len()).map_err(|_| too_large())?;
            out.extend_from_slice(&compressed.to_le_bytes());
            out.extend_from_slice(&uncompressed.to_le_bytes());
            out.extend_from_slice(&packed_block);
        }
    }
    Ok(out)
}

/// A float as written by PCL (C++ streams print `nan`, `-nan`, `inf`) or by
/// Rust; `-nan` is the one spelling Rust's parser does not take.
pub(crate) fn parse_f32(token: &str) -> Option<f32> {
    token.parse::<f32>().ok().or_else(|| {
        let unsigned = token.strip_prefix(['-', '+']).unwrap_or(token);
        unsigned.eq_ignore_ascii_case("nan").then_some(f32::NAN)
    })
}

/// A float as PCL writes and reads it: shortest text that reads back to the
/// same value, `nan` for missing points.
fn ascii_float(v: f32) -> String {
    if v.is_nan() {
        "nan".to_string()
    } else if v.is_infinite() {
        if v > 0.0 { "inf" } else { "-inf" }.to_string()
    } else {
        format!("{v:?}")
    }
}
