//! The raw Kinect v2 recording: what a Kinect v2 sends, kept so a match
//! can be decoded again later (`docs/RECORDING.md`, "The raw Kinect v2
//! recording format", is its byte-by-byte contract).
//!
//! A file holds, once, the device's decoding tables (P0 tables command
//! response, x and z tables, lookup table, as libfreenect2's
//! `DumpPacketPipeline` hands them out) and its IR and colour camera
//! parameters (`getIrCameraParams`, `getColorCameraParams`), then per frame
//! the raw depth packet (ten 11-bit phase images, 2 984 960 bytes) and the
//! colour JPEG that came with it, with the host's capture time and the
//! device's timestamps and sequence numbers. Nothing is compressed: the
//! JPEG already is, and the packets' 11-bit noise gains little.
//!
//! For: `pcs acquire --record-raw` and `pcs record --raw` (writing), the
//! replay source (reading, then decoding through `pcs-kinect2-decode`).
//! Every frame carries a CRC32, so a truncated or corrupted file is
//! detected at the frame where it goes wrong and every frame before it
//! still reads; the writer flushes each frame and can cut a file back to
//! its last whole frame after a failed write.
//!
//! Not for: decoding (this module knows bytes, not depth), random access,
//! other cameras. It depends on no other pcs crate.

use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

use crate::framing::{self, le, le_f32, le_u16, le_u32, le_u64, read_full};

/// First 8 bytes of a raw recording (the CR LF catches text-mode
/// transfers).
pub const FILE_MAGIC: [u8; 8] = *b"PCSRAW\r\n";
/// The format version this module writes and reads.
pub const VERSION: u32 = 1;
/// First 4 bytes of every frame.
pub const FRAME_MAGIC: [u8; 4] = *b"PCSK";
/// Width and height of the depth camera's images.
pub const WIDTH: usize = 512;
pub const HEIGHT: usize = 424;
/// Entries of the x and z tables (one per depth pixel).
pub const PIXELS: usize = WIDTH * HEIGHT;
/// Bytes of a raw depth packet: ten 512 × 424 images of 11-bit codes.
pub const DEPTH_PACKET_BYTES: usize = 10 * PIXELS * 11 / 8;
/// Bytes of the P0 tables command response libfreenect2 reports
/// (`sizeof(P0TablesResponse)`): a 32-byte header and three tables of
/// 512 × 424 `u16`, each between two `u16`.
pub const P0_TABLES_MIN_BYTES: usize = 32 + 3 * (2 + 2 * PIXELS + 2);
/// Largest P0 response accepted (a later firmware may add to it).
pub const P0_TABLES_MAX_BYTES: usize = 2 << 20;
/// Entries of the 11-bit code → `i16` lookup table.
pub const LUT_ENTRIES: usize = 2048;
/// Largest JPEG accepted: libfreenect2's colour frame buffer (1920 × 1080
/// × 4 bytes), which holds every JPEG it delivers.
pub const MAX_JPEG_BYTES: usize = 1920 * 1080 * 4;
/// Longest serial or firmware text.
pub const MAX_NAME_LEN: u32 = 64;
/// Longest description (1 MiB).
pub const MAX_DESCRIPTION_LEN: u32 = 1 << 20;
/// Bytes of the fixed part of the file header (before the tables).
pub const FILE_FIXED_LEN: usize = 168;
/// Bytes of a frame header (magic to JPEG length).
pub const FRAME_HEADER_LEN: usize = 64;
/// Bytes of a frame's CRC32 trailer.
pub const FRAME_CRC_LEN: usize = framing::FRAME_CRC_LEN;

/// libfreenect2's `IrCameraParams`, in its order (pixels; distortion
/// coefficients unitless).
pub const IR_PARAM_NAMES: [&str; 9] = ["fx", "fy", "cx", "cy", "k1", "k2", "k3", "p1", "p2"];
/// libfreenect2's `ColorCameraParams`, in its order.
pub const COLOUR_PARAM_NAMES: [&str; 26] = [
    "fx", "fy", "cx", "cy", "shift_d", "shift_m", "mx_x3y0", "mx_x0y3", "mx_x2y1", "mx_x1y2",
    "mx_x2y0", "mx_x0y2", "mx_x1y1", "mx_x1y0", "mx_x0y1", "mx_x0y0", "my_x3y0", "my_x0y3",
    "my_x2y1", "my_x1y2", "my_x2y0", "my_x0y2", "my_x1y1", "my_x1y0", "my_x0y1", "my_x0y0",
];

/// What the file header holds: the camera and everything its packets need
/// to be decoded.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RawHeader {
    pub camera_id: u16,
    /// `IrCameraParams` in [`IR_PARAM_NAMES`] order.
    pub ir_params: [f32; 9],
    /// `ColorCameraParams` in [`COLOUR_PARAM_NAMES`] order.
    pub colour_params: [f32; 26],
    /// `getDepthP0Tables`'s bytes.
    pub p0_response: Vec<u8>,
    /// `getDepthXTable`, [`PIXELS`] values.
    pub x_table: Vec<f32>,
    /// `getDepthZTable`, [`PIXELS`] values.
    pub z_table: Vec<f32>,
    /// `getDepthLookupTable`, [`LUT_ENTRIES`] values.
    pub lut: Vec<i16>,
    /// The device's serial number and firmware version ("" if not known).
    pub serial: String,
    pub firmware: String,
    /// Free-form: where and when.
    pub description: String,
}

/// What a frame says besides its bytes.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RawFrameInfo {
    /// The pipeline's sequence number of the frame.
    pub seq: u64,
    /// Realtime clock when the host had the frame, ns since the Unix epoch.
    pub capture_time_ns: u64,
    /// The depth packet's device timestamp (0.125 ms ticks) and sequence.
    pub depth_timestamp: u32,
    pub depth_sequence: u32,
    /// The colour packet's device timestamp and sequence (0 without JPEG).
    pub colour_timestamp: u32,
    pub colour_sequence: u32,
    /// The colour camera's exposure, gain and gamma for the JPEG, as the
    /// device reports them (0 without JPEG).
    pub exposure: f32,
    pub gain: f32,
    pub gamma: f32,
}

/// One recorded frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RawFrame {
    /// Index in the file, from 0.
    pub frame_number: u64,
    pub info: RawFrameInfo,
    /// [`DEPTH_PACKET_BYTES`] bytes.
    pub depth_packet: Vec<u8>,
    /// The colour JPEG; empty when the frame has none.
    pub jpeg: Vec<u8>,
}

/// What is wrong, and where.
#[derive(Debug, thiserror::Error)]
pub enum RawProblem {
    #[error("cannot {action} at byte {offset}: {source}")]
    Io {
        action: &'static str,
        offset: u64,
        #[source]
        source: std::io::Error,
    },
    #[error("not a raw Kinect v2 recording (first bytes {found:02x?}, expected {FILE_MAGIC:02x?})")]
    BadMagic { found: Vec<u8> },
    #[error("header: version {found} at byte 8, this reader knows version {VERSION}")]
    Version { found: u32 },
    #[error("header: {key} = {value} at byte {offset}: {why}")]
    BadHeaderValue {
        key: String,
        value: String,
        offset: u64,
        why: &'static str,
    },
    #[error(
        "header truncated in {what} at byte {offset}: {needed} bytes expected, {found} present"
    )]
    HeaderTruncated {
        what: &'static str,
        offset: u64,
        needed: usize,
        found: usize,
    },
    #[error("header CRC32 {stored:08x} at byte {offset} but {computed:08x} computed: corrupted")]
    HeaderCrc {
        offset: u64,
        stored: u32,
        computed: u32,
    },
    #[error("frame {frame} at byte {offset}: truncated: {needed} bytes expected, {found} present")]
    Truncated {
        frame: u64,
        offset: u64,
        needed: usize,
        found: usize,
    },
    #[error(
        "frame {frame} at byte {offset}: frame magic {found:02x?}, expected {FRAME_MAGIC:02x?}"
    )]
    FrameMagic {
        frame: u64,
        offset: u64,
        found: [u8; 4],
    },
    #[error("frame {frame} at byte {offset}: frame_number {found} where {frame} was expected")]
    FrameNumber { frame: u64, offset: u64, found: u64 },
    #[error(
        "frame {frame} at byte {offset}: depth_len {found}, a raw depth packet is {DEPTH_PACKET_BYTES} bytes"
    )]
    DepthLen { frame: u64, offset: u64, found: u64 },
    #[error("frame {frame} at byte {offset}: jpeg_len {found}, more than {MAX_JPEG_BYTES}")]
    JpegLen { frame: u64, offset: u64, found: u64 },
    #[error(
        "frame {frame} at byte {offset}: CRC32 {stored:08x} stored but {computed:08x} computed: corrupted"
    )]
    Crc {
        frame: u64,
        offset: u64,
        stored: u32,
        computed: u32,
    },
    /// What a writer was given that the format cannot hold.
    #[error("header: {what} is {found} long, need {need}")]
    TableSize {
        what: &'static str,
        found: usize,
        need: &'static str,
    },
}

impl RawProblem {
    /// The frame index the problem is at, if it is in a frame.
    pub fn frame(&self) -> Option<u64> {
        match self {
            RawProblem::Truncated { frame, .. }
            | RawProblem::FrameMagic { frame, .. }
            | RawProblem::FrameNumber { frame, .. }
            | RawProblem::DepthLen { frame, .. }
            | RawProblem::JpegLen { frame, .. }
            | RawProblem::Crc { frame, .. } => Some(*frame),
            _ => None,
        }
    }
}

/// A raw recording error, naming the file.
#[derive(Debug, thiserror::Error)]
#[error("raw recording {}: {problem}", file.display())]
pub struct RawRecordingError {
    pub file: PathBuf,
    /// Shown in this error's message, so not also its `source()`: a
    /// chain printed whole would say it twice.
    pub problem: RawProblem,
}

/// Whether `first_bytes` (a file's start) are a raw recording's magic.
pub fn is_raw_recording(first_bytes: &[u8]) -> bool {
    first_bytes.starts_with(&FILE_MAGIC)
}

impl RawHeader {
    /// The header's bytes, or what of it cannot be written.
    fn encode(&self) -> Result<Vec<u8>, RawProblem> {
        let p0_ok = (P0_TABLES_MIN_BYTES..=P0_TABLES_MAX_BYTES).contains(&self.p0_response.len());
        for (what, found, ok, need) in [
            (
                "p0_response",
                self.p0_response.len(),
                p0_ok,
                "1302572 to 2097152 bytes",
            ),
            (
                "x_table",
                self.x_table.len(),
                self.x_table.len() == PIXELS,
                "512 × 424 = 217088 entries",
            ),
            (
                "z_table",
                self.z_table.len(),
                self.z_table.len() == PIXELS,
                "512 × 424 = 217088 entries",
            ),
            (
                "lut",
                self.lut.len(),
                self.lut.len() == LUT_ENTRIES,
                "2048 entries",
            ),
        ] {
            if !ok {
                return Err(RawProblem::TableSize { what, found, need });
            }
        }
        for (what, text, max, need) in [
            ("serial", &self.serial, MAX_NAME_LEN, "at most 64 bytes"),
            ("firmware", &self.firmware, MAX_NAME_LEN, "at most 64 bytes"),
            (
                "description",
                &self.description,
                MAX_DESCRIPTION_LEN,
                "at most 1 MiB",
            ),
        ] {
            if text.len() > max as usize {
                return Err(RawProblem::TableSize {
                    what,
                    found: text.len(),
                    need,
                });
            }
        }
        let mut b = Vec::with_capacity(
            FILE_FIXED_LEN + self.p0_response.len() + 8 * PIXELS + 2 * LUT_ENTRIES + 16,
        );
        b.extend_from_slice(&FILE_MAGIC);
        b.extend_from_slice(&VERSION.to_le_bytes());
        b.extend_from_slice(&self.camera_id.to_le_bytes());
        b.extend_from_slice(&0u16.to_le_bytes());
        for v in self.ir_params.iter().chain(&self.colour_params) {
            b.extend_from_slice(&v.to_le_bytes());
        }
        for n in [self.p0_response.len(), PIXELS, LUT_ENTRIES] {
            b.extend_from_slice(&(n as u32).to_le_bytes());
        }
        debug_assert_eq!(b.len(), FILE_FIXED_LEN);
        b.extend_from_slice(&self.p0_response);
        for v in self.x_table.iter().chain(&self.z_table) {
            b.extend_from_slice(&v.to_le_bytes());
        }
        for v in &self.lut {
            b.extend_from_slice(&v.to_le_bytes());
        }
        for text in [&self.serial, &self.firmware, &self.description] {
            b.extend_from_slice(&(text.len() as u32).to_le_bytes());
            b.extend_from_slice(text.as_bytes());
        }
        let crc = crc32fast::hash(&b);
        b.extend_from_slice(&crc.to_le_bytes());
        Ok(b)
    }
}

/// Writes a raw recording frame by frame; each frame is flushed when
/// appended and earlier bytes are never rewritten, so a crash loses at
/// most the frame being written, and [`RawRecordingWriter::cut_back`]
/// after a failed write leaves every whole frame before it.
pub struct RawRecordingWriter<W: Write> {
    out: W,
    file: PathBuf,
    frames: u64,
    /// Bytes of the header and the whole frames written.
    bytes: u64,
    buffer: Vec<u8>,
}

impl RawRecordingWriter<BufWriter<File>> {
    /// Creates `path` with `header`; fails if it exists unless `overwrite`.
    /// A file whose header could not be written whole is removed.
    pub fn create(
        path: impl AsRef<Path>,
        header: &RawHeader,
        overwrite: bool,
    ) -> Result<Self, RawRecordingError> {
        let path = path.as_ref();
        let error = |problem| RawRecordingError {
            file: path.to_path_buf(),
            problem,
        };
        // Checked before the file exists, so bad tables leave no file.
        let bytes = header.encode().map_err(error)?;
        let mut options = std::fs::OpenOptions::new();
        options.write(true);
        if overwrite {
            options.create(true).truncate(true);
        } else {
            options.create_new(true);
        }
        let file = options.open(path).map_err(|source| {
            error(RawProblem::Io {
                action: "create",
                offset: 0,
                source,
            })
        })?;
        Self::start(BufWriter::with_capacity(1 << 20, file), path, bytes).inspect_err(|_| {
            let _ = std::fs::remove_file(path);
        })
    }

    /// After a failed [`append`](Self::append) (a full disk): cuts the file
    /// back to its last whole frame, dropping what is buffered, so it stays
    /// a valid recording of every frame before. Returns the frames kept.
    pub fn cut_back(self) -> Result<u64, RawRecordingError> {
        let (file, _unwritten) = self.out.into_parts();
        file.set_len(self.bytes)
            .and_then(|()| file.sync_all())
            .map_err(|source| RawRecordingError {
                file: self.file.clone(),
                problem: RawProblem::Io {
                    action: "cut back to its last whole frame",
                    offset: self.bytes,
                    source,
                },
            })?;
        Ok(self.frames)
    }
}

impl<W: Write> RawRecordingWriter<W> {
    /// Writes `header` to `out`; `name` names it in errors.
    pub fn new(
        out: W,
        name: impl AsRef<Path>,
        header: &RawHeader,
    ) -> Result<Self, RawRecordingError> {
        let name = name.as_ref();
        let bytes = header.encode().map_err(|problem| RawRecordingError {
            file: name.to_path_buf(),
            problem,
        })?;
        Self::start(out, name, bytes)
    }

    fn start(mut out: W, name: &Path, header: Vec<u8>) -> Result<Self, RawRecordingError> {
        let io = |source| RawRecordingError {
            file: name.to_path_buf(),
            problem: RawProblem::Io {
                action: "write the header",
                offset: 0,
                source,
            },
        };
        out.write_all(&header).map_err(io)?;
        out.flush().map_err(io)?;
        Ok(RawRecordingWriter {
            out,
            file: name.to_path_buf(),
            frames: 0,
            bytes: header.len() as u64,
            buffer: Vec::new(),
        })
    }

    /// Frames written whole so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Bytes of the header and the frames written whole so far.
    pub fn bytes(&self) -> u64 {
        self.bytes
    }

    /// The file this writes (as named when created).
    pub fn file(&self) -> &Path {
        &self.file
    }

    /// Appends one frame and flushes it. A packet that is not
    /// [`DEPTH_PACKET_BYTES`] long or a JPEG over [`MAX_JPEG_BYTES`] is
    /// refused, and nothing is written.
    pub fn append(
        &mut self,
        info: &RawFrameInfo,
        depth_packet: &[u8],
        jpeg: &[u8],
    ) -> Result<(), RawRecordingError> {
        let (frame, offset) = (self.frames, self.bytes);
        let refuse = |problem| {
            Err(RawRecordingError {
                file: self.file.clone(),
                problem,
            })
        };
        if depth_packet.len() != DEPTH_PACKET_BYTES {
            return refuse(RawProblem::DepthLen {
                frame,
                offset,
                found: depth_packet.len() as u64,
            });
        }
        if jpeg.len() > MAX_JPEG_BYTES {
            return refuse(RawProblem::JpegLen {
                frame,
                offset,
                found: jpeg.len() as u64,
            });
        }
        let b = &mut self.buffer;
        b.clear();
        b.extend_from_slice(&FRAME_MAGIC);
        for v in [frame, info.seq, info.capture_time_ns] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        for v in [
            info.depth_timestamp,
            info.depth_sequence,
            info.colour_timestamp,
            info.colour_sequence,
        ] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        for v in [info.exposure, info.gain, info.gamma] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        b.extend_from_slice(&(depth_packet.len() as u32).to_le_bytes());
        b.extend_from_slice(&(jpeg.len() as u32).to_le_bytes());
        debug_assert_eq!(b.len(), FRAME_HEADER_LEN);
        // The CRC runs over the parts; the payload is not copied.
        let mut crc = crc32fast::Hasher::new();
        crc.update(b);
        crc.update(depth_packet);
        crc.update(jpeg);
        let crc = crc.finalize().to_le_bytes();
        let result = self
            .out
            .write_all(b)
            .and_then(|()| self.out.write_all(depth_packet))
            .and_then(|()| self.out.write_all(jpeg))
            .and_then(|()| self.out.write_all(&crc))
            .and_then(|()| self.out.flush());
        result.map_err(|source| RawRecordingError {
            file: self.file.clone(),
            problem: RawProblem::Io {
                action: "write a frame",
                offset,
                source,
            },
        })?;
        self.bytes += (FRAME_HEADER_LEN + depth_packet.len() + jpeg.len() + FRAME_CRC_LEN) as u64;
        self.frames += 1;
        Ok(())
    }

    /// Flushes and hands back the output.
    pub fn finish(mut self) -> Result<W, RawRecordingError> {
        let offset = self.bytes;
        self.out.flush().map_err(|source| RawRecordingError {
            file: self.file.clone(),
            problem: RawProblem::Io {
                action: "flush",
                offset,
                source,
            },
        })?;
        Ok(self.out)
    }
}

/// Reads a raw recording frame by frame.
pub struct RawRecordingReader<R: Read> {
    input: R,
    file: PathBuf,
    header: RawHeader,
    next_frame: u64,
    offset: u64,
    buffer: Vec<u8>,
    failed: bool,
}

impl RawRecordingReader<BufReader<File>> {
    /// Opens `path` and reads its header.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, RawRecordingError> {
        let path = path.as_ref();
        let file = File::open(path).map_err(|source| RawRecordingError {
            file: path.to_path_buf(),
            problem: RawProblem::Io {
                action: "open",
                offset: 0,
                source,
            },
        })?;
        RawRecordingReader::new(BufReader::with_capacity(1 << 20, file), path)
    }
}

/// The file header as it is read: the bytes so far (for the CRC) and
/// where the next part starts.
struct HeaderInput<'a, R: Read> {
    input: &'a mut R,
    bytes: Vec<u8>,
}

impl<R: Read> HeaderInput<'_, R> {
    /// The next `len` bytes of the header (`what` names them), appended to
    /// `bytes`; returns where they start.
    fn part(&mut self, what: &'static str, len: usize) -> Result<usize, RawProblem> {
        let start = self.bytes.len();
        self.bytes.resize(start + len, 0);
        let buf = self.bytes.get_mut(start..).unwrap_or_default();
        let got = read_full(self.input, buf).map_err(|source| RawProblem::Io {
            action: "read the header",
            offset: start as u64,
            source,
        })?;
        if got < len {
            return Err(RawProblem::HeaderTruncated {
                what,
                offset: start as u64,
                needed: len,
                found: got,
            });
        }
        Ok(start)
    }

    /// A length-prefixed UTF-8 text of at most `max` bytes.
    fn text(&mut self, key: &'static str, max: u32) -> Result<String, RawProblem> {
        let at = self.part(key, 4)?;
        let len = le_u32(&self.bytes, at);
        if len > max {
            return Err(RawProblem::BadHeaderValue {
                key: format!("{key}_len"),
                value: len.to_string(),
                offset: at as u64,
                why: "too long (serial and firmware 64 bytes, description 1 MiB)",
            });
        }
        let start = self.part(key, len as usize)?;
        String::from_utf8(self.bytes.get(start..).unwrap_or_default().to_vec()).map_err(|e| {
            RawProblem::BadHeaderValue {
                key: key.to_owned(),
                value: format!("byte {} of the text", e.utf8_error().valid_up_to()),
                offset: start as u64,
                why: "not UTF-8",
            }
        })
    }
}

impl<R: Read> RawRecordingReader<R> {
    /// Reads the file header from `input`; `name` names it in errors.
    pub fn new(mut input: R, name: impl AsRef<Path>) -> Result<Self, RawRecordingError> {
        let file = name.as_ref().to_path_buf();
        let (header, offset) =
            Self::read_header(&mut input).map_err(|problem| RawRecordingError {
                file: file.clone(),
                problem,
            })?;
        Ok(RawRecordingReader {
            input,
            file,
            header,
            next_frame: 0,
            offset,
            buffer: Vec::new(),
            failed: false,
        })
    }

    fn read_header(input: &mut R) -> Result<(RawHeader, u64), RawProblem> {
        let mut h = HeaderInput {
            input,
            bytes: Vec::new(),
        };
        let mut magic = [0u8; 8];
        let got = read_full(h.input, &mut magic).map_err(|source| RawProblem::Io {
            action: "read the header",
            offset: 0,
            source,
        })?;
        if got < 8 || magic != FILE_MAGIC {
            return Err(RawProblem::BadMagic {
                found: magic.get(..got).unwrap_or_default().to_vec(),
            });
        }
        h.bytes.extend_from_slice(&magic);
        h.part("the fixed fields", FILE_FIXED_LEN - 8)?;
        let b = &h.bytes;
        let version = le_u32(b, 8);
        if version != VERSION {
            return Err(RawProblem::Version { found: version });
        }
        let bad = |key: String, value: String, offset: usize, why| RawProblem::BadHeaderValue {
            key,
            value,
            offset: offset as u64,
            why,
        };
        let flags = le_u16(b, 14);
        if flags != 0 {
            return Err(bad(
                "flags".into(),
                format!("{flags:#06x}"),
                14,
                "no flag is defined in version 1",
            ));
        }
        let mut header = RawHeader {
            camera_id: le_u16(b, 12),
            ..RawHeader::default()
        };
        let params = header
            .ir_params
            .iter_mut()
            .zip(IR_PARAM_NAMES.iter().map(|n| ("ir", n)))
            .chain(
                header
                    .colour_params
                    .iter_mut()
                    .zip(COLOUR_PARAM_NAMES.iter().map(|n| ("colour", n))),
            );
        for (i, (value, (camera, name))) in params.enumerate() {
            let at = 16 + 4 * i;
            *value = le_f32(b, at);
            if !value.is_finite() {
                return Err(bad(
                    format!("{camera}.{name}"),
                    value.to_string(),
                    at,
                    "camera parameters must be finite",
                ));
            }
        }
        let p0_len = le_u32(b, 156) as usize;
        if !(P0_TABLES_MIN_BYTES..=P0_TABLES_MAX_BYTES).contains(&p0_len) {
            return Err(bad(
                "p0_len".into(),
                p0_len.to_string(),
                156,
                "the P0 tables response is 1 302 572 bytes (at most 2 MiB)",
            ));
        }
        let table_len = le_u32(b, 160) as usize;
        if table_len != PIXELS {
            return Err(bad(
                "table_len".into(),
                table_len.to_string(),
                160,
                "the x and z tables have 512 × 424 = 217088 entries",
            ));
        }
        let lut_len = le_u32(b, 164) as usize;
        if lut_len != LUT_ENTRIES {
            return Err(bad(
                "lut_len".into(),
                lut_len.to_string(),
                164,
                "the lookup table has 2048 entries",
            ));
        }
        let at = h.part("p0_response", p0_len)?;
        header.p0_response = h.bytes.get(at..).unwrap_or_default().to_vec();
        for (what, table) in [
            ("x_table", &mut header.x_table),
            ("z_table", &mut header.z_table),
        ] {
            let at = h.part(what, 4 * PIXELS)?;
            let bytes = h.bytes.get(at..).unwrap_or_default();
            *table = bytes
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes(le(c, 0)))
                .collect();
        }
        let at = h.part("lut", 2 * LUT_ENTRIES)?;
        let bytes = h.bytes.get(at..).unwrap_or_default();
        header.lut = bytes
            .chunks_exact(2)
            .map(|c| i16::from_le_bytes(le(c, 0)))
            .collect();
        header.serial = h.text("serial", MAX_NAME_LEN)?;
        header.firmware = h.text("firmware", MAX_NAME_LEN)?;
        header.description = h.text("description", MAX_DESCRIPTION_LEN)?;
        let end = h.bytes.len();
        let computed = crc32fast::hash(&h.bytes);
        let at = h.part("header_crc", 4)?;
        let stored = le_u32(&h.bytes, at);
        if stored != computed {
            return Err(RawProblem::HeaderCrc {
                offset: end as u64,
                stored,
                computed,
            });
        }
        Ok((header, end as u64 + 4))
    }

    pub fn header(&self) -> &RawHeader {
        &self.header
    }

    /// The file this reads (as named when opened).
    pub fn file(&self) -> &Path {
        &self.file
    }

    /// Index of the frame the next read returns.
    pub fn next_frame_number(&self) -> u64 {
        self.next_frame
    }

    /// The next frame; `None` at the clean end of the file (the end falls
    /// exactly after a frame). After an error every further call returns
    /// `None`.
    pub fn next_frame(&mut self) -> Result<Option<RawFrame>, RawRecordingError> {
        let mut frame = RawFrame::default();
        Ok(self.read_into(&mut frame)?.then_some(frame))
    }

    /// Like [`Self::next_frame`], reusing `frame`'s buffers; `false` at the
    /// end.
    pub fn read_into(&mut self, frame: &mut RawFrame) -> Result<bool, RawRecordingError> {
        if self.failed {
            return Ok(false);
        }
        self.read_frame(frame).map_err(|problem| {
            self.failed = true;
            RawRecordingError {
                file: self.file.clone(),
                problem,
            }
        })
    }

    fn read_frame(&mut self, frame: &mut RawFrame) -> Result<bool, RawProblem> {
        let (index, offset) = (self.next_frame, self.offset);
        let fault = |fault| framing::frame_problem!(RawProblem, fault, index, offset);
        let got = framing::read_frame_header(
            &mut self.input,
            &mut self.buffer,
            FRAME_HEADER_LEN,
            &FRAME_MAGIC,
        )
        .map_err(fault)?;
        if got == 0 {
            return Ok(false);
        }
        let b = &self.buffer;
        // Lengths are checked before the payload is read, so a corrupted
        // one cannot make the reader allocate or read past a frame's bound.
        let (depth_len, jpeg_len) = if got == FRAME_HEADER_LEN {
            (u64::from(le_u32(b, 56)), u64::from(le_u32(b, 60)))
        } else {
            (DEPTH_PACKET_BYTES as u64, 0)
        };
        if depth_len != DEPTH_PACKET_BYTES as u64 {
            return Err(RawProblem::DepthLen {
                frame: index,
                offset,
                found: depth_len,
            });
        }
        if jpeg_len > MAX_JPEG_BYTES as u64 {
            return Err(RawProblem::JpegLen {
                frame: index,
                offset,
                found: jpeg_len,
            });
        }
        let len = FRAME_HEADER_LEN + DEPTH_PACKET_BYTES + jpeg_len as usize + FRAME_CRC_LEN;
        framing::read_rest_of_frame(
            &mut self.input,
            &mut self.buffer,
            got,
            FRAME_HEADER_LEN,
            len,
            index,
        )
        .map_err(fault)?;
        let b = &self.buffer;
        let crc_at = len - FRAME_CRC_LEN;
        frame.frame_number = index;
        frame.info = RawFrameInfo {
            seq: le_u64(b, 12),
            capture_time_ns: le_u64(b, 20),
            depth_timestamp: le_u32(b, 28),
            depth_sequence: le_u32(b, 32),
            colour_timestamp: le_u32(b, 36),
            colour_sequence: le_u32(b, 40),
            exposure: le_f32(b, 44),
            gain: le_f32(b, 48),
            gamma: le_f32(b, 52),
        };
        let jpeg_at = FRAME_HEADER_LEN + DEPTH_PACKET_BYTES;
        frame.depth_packet.clear();
        frame
            .depth_packet
            .extend_from_slice(b.get(FRAME_HEADER_LEN..jpeg_at).unwrap_or_default());
        frame.jpeg.clear();
        frame
            .jpeg
            .extend_from_slice(b.get(jpeg_at..crc_at).unwrap_or_default());
        self.next_frame += 1;
        self.offset += len as u64;
        Ok(true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A header with tables of the right sizes whose values tell them apart.
    fn header() -> RawHeader {
        RawHeader {
            camera_id: 3,
            ir_params: [365.5, 365.25, 257.0, 205.0, 0.09, -0.27, 0.09, 0.0, 0.0],
            colour_params: std::array::from_fn(|i| i as f32 * 0.5 - 3.0),
            p0_response: (0..P0_TABLES_MIN_BYTES).map(|i| (i % 251) as u8).collect(),
            x_table: (0..PIXELS).map(|i| i as f32 * 0.25).collect(),
            z_table: (0..PIXELS).map(|i| -(i as f32)).collect(),
            lut: (0..LUT_ENTRIES as i16).map(|i| i * 3 - 3000).collect(),
            serial: "011054343347".into(),
            firmware: "4.0.3911.0".into(),
            description: "camera 3, test".into(),
        }
    }

    fn frame(i: u64, jpeg_len: usize) -> RawFrame {
        RawFrame {
            frame_number: i,
            info: RawFrameInfo {
                seq: 100 + i,
                capture_time_ns: 1_797_000_000_000_000_000 + i * 33_333_333,
                depth_timestamp: 5000 + 267 * i as u32,
                depth_sequence: 70 + i as u32,
                colour_timestamp: 4990 + 267 * i as u32,
                colour_sequence: 69 + i as u32,
                exposure: 12.5,
                gain: 1.25,
                gamma: 0.5,
            },
            depth_packet: (0..DEPTH_PACKET_BYTES)
                .map(|b| (b as u64 * 7 + i) as u8)
                .collect(),
            jpeg: (0..jpeg_len).map(|b| (b as u64 ^ i) as u8).collect(),
        }
    }

    fn recording(frames: &[RawFrame]) -> Vec<u8> {
        let mut w = RawRecordingWriter::new(Vec::new(), "mem.pcsraw", &header()).unwrap();
        for f in frames {
            w.append(&f.info, &f.depth_packet, &f.jpeg).unwrap();
        }
        w.finish().unwrap()
    }

    fn read(bytes: &[u8]) -> Result<(Vec<RawFrame>, Option<RawRecordingError>), RawRecordingError> {
        let mut r = RawRecordingReader::new(bytes, "mem.pcsraw")?;
        let mut frames = Vec::new();
        loop {
            match r.next_frame() {
                Ok(Some(f)) => frames.push(f),
                Ok(None) => return Ok((frames, None)),
                Err(e) => return Ok((frames, Some(e))),
            }
        }
    }

    fn header_len() -> usize {
        FILE_FIXED_LEN
            + P0_TABLES_MIN_BYTES
            + 8 * PIXELS
            + 2 * LUT_ENTRIES
            + 12
            + "011054343347".len()
            + "4.0.3911.0".len()
            + "camera 3, test".len()
            + 4
    }

    #[test]
    fn header_and_frames_round_trip_at_the_documented_offsets() {
        let frames = [frame(0, 1500), frame(1, 0), frame(2, 77)];
        let bytes = recording(&frames);
        let mut r = RawRecordingReader::new(&bytes[..], "mem.pcsraw").unwrap();
        assert_eq!(r.header(), &header());
        let mut got = Vec::new();
        while let Some(f) = r.next_frame().unwrap() {
            got.push(f);
        }
        assert_eq!(got, frames);
        // The byte layout docs/RECORDING.md gives.
        let h = header_len();
        assert_eq!(
            &bytes[156..160],
            &(P0_TABLES_MIN_BYTES as u32).to_le_bytes()
        );
        assert_eq!(&bytes[h..h + 4], b"PCSK");
        let frame0 = FRAME_HEADER_LEN + DEPTH_PACKET_BYTES + 1500 + FRAME_CRC_LEN;
        assert_eq!(&bytes[h + frame0..h + frame0 + 4], b"PCSK");
        assert_eq!(&bytes[h + 12..h + 20], &100u64.to_le_bytes());
        assert_eq!(&bytes[h + 60..h + 64], &1500u32.to_le_bytes());
        assert_eq!(
            bytes.len(),
            h + 3 * (FRAME_HEADER_LEN + DEPTH_PACKET_BYTES + FRAME_CRC_LEN) + 1577
        );
        assert!(is_raw_recording(&bytes));
        assert!(!is_raw_recording(b"PCSREC\r\n"));
    }

    #[test]
    fn a_cut_anywhere_keeps_every_whole_frame_before_it_and_names_the_cut() {
        let frames = [frame(0, 300), frame(1, 200)];
        let bytes = recording(&frames);
        let frame0 = FRAME_HEADER_LEN + DEPTH_PACKET_BYTES + 300 + FRAME_CRC_LEN;
        let h = header_len();
        for cut in [
            h + 1,
            h + 63,
            h + 64,
            h + frame0 - 1,
            h + frame0 + 10,
            bytes.len() - 1,
        ] {
            let (got, error) = read(&bytes[..cut]).unwrap();
            let whole = usize::from(cut >= h + frame0);
            assert_eq!(got, frames[..whole], "cut at {cut}");
            let e = error.expect("a cut frame is an error").to_string();
            let at = if whole == 1 { h + frame0 } else { h };
            assert!(
                e.contains(&format!("frame {whole} at byte {at}: truncated")),
                "{e}"
            );
        }
        let (got, error) = read(&bytes[..h + frame0]).unwrap();
        assert_eq!(
            (got.len(), error.is_none()),
            (1, true),
            "a clean end after frame 0"
        );
        // A header cut in a table names the table.
        let e = read(&bytes[..FILE_FIXED_LEN + P0_TABLES_MIN_BYTES + 100])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("raw recording mem.pcsraw: header truncated in x_table at byte 1302740"),
            "{e}"
        );
    }

    #[test]
    fn every_corruption_is_an_error_naming_field_and_offset_never_a_panic() {
        let bytes = recording(&[frame(0, 10)]);
        let h = header_len();
        let with = |at: usize, v: &[u8]| {
            let mut b = bytes.clone();
            b[at..at + v.len()].copy_from_slice(v);
            b
        };
        let header_error = |b: Vec<u8>| read(&b).unwrap_err().to_string();
        let frame_error = |b: Vec<u8>| read(&b).unwrap().1.unwrap().to_string();
        let cases = [
            (
                header_error(b"hello, not a recording".to_vec()),
                "not a raw Kinect v2 recording",
            ),
            (
                header_error(with(8, &2u32.to_le_bytes())),
                "version 2 at byte 8",
            ),
            (
                header_error(with(14, &1u16.to_le_bytes())),
                "flags = 0x0001 at byte 14",
            ),
            (
                header_error(with(16, &f32::NAN.to_le_bytes())),
                "ir.fx = NaN at byte 16",
            ),
            (
                header_error(with(52 + 4 * 25, &f32::INFINITY.to_le_bytes())),
                "colour.my_x0y0 = inf at byte 152",
            ),
            (
                header_error(with(156, &1000u32.to_le_bytes())),
                "p0_len = 1000 at byte 156",
            ),
            (
                header_error(with(160, &217_000u32.to_le_bytes())),
                "table_len = 217000 at byte 160",
            ),
            (
                header_error(with(164, &1024u32.to_le_bytes())),
                "lut_len = 1024 at byte 164",
            ),
            (header_error(with(200, &[0xff])), "header CRC32"),
            (frame_error(with(h, b"XXXX")), "frame 0 at byte"),
            (
                frame_error(with(h + 56, &1000u32.to_le_bytes())),
                "depth_len 1000, a raw depth packet is 2984960 bytes",
            ),
            (
                frame_error(with(h + 60, &u32::MAX.to_le_bytes())),
                "jpeg_len 4294967295",
            ),
            (frame_error(with(h + 4, &1u64.to_le_bytes())), "CRC32"),
            (frame_error(with(h + 100, &[0x55])), "corrupted"),
        ];
        for (message, fragment) in cases {
            assert!(message.contains(fragment), "{message:?} lacks {fragment:?}");
            assert!(
                message.starts_with("raw recording mem.pcsraw: "),
                "{message}"
            );
        }
        // Every byte of the fixed header and the frame header, flipped.
        for at in (0..FILE_FIXED_LEN).chain(h..h + FRAME_HEADER_LEN + 8) {
            let mut b = bytes.clone();
            b[at] ^= 0x41;
            match read(&b) {
                Err(_) | Ok((_, Some(_))) => {}
                Ok((frames, None)) => panic!("byte {at} flipped read as {} frames", frames.len()),
            }
        }
    }

    #[test]
    fn the_writer_refuses_wrong_packets_and_tables_and_keeps_what_it_wrote() {
        let mut w = RawRecordingWriter::new(Vec::new(), "mem.pcsraw", &header()).unwrap();
        let f = frame(0, 5);
        w.append(&f.info, &f.depth_packet, &f.jpeg).unwrap();
        let e = w
            .append(&f.info, &f.depth_packet[1..], &f.jpeg)
            .unwrap_err();
        assert!(e.to_string().contains("frame 1 at byte"), "{e}");
        assert!(e.to_string().contains("depth_len 2984959"), "{e}");
        assert_eq!(w.frames(), 1);
        let bytes = w.finish().unwrap();
        assert_eq!(read(&bytes).unwrap().0, [f]);
        let mut short = header();
        short.lut.pop();
        let e = RawRecordingWriter::new(Vec::new(), "mem.pcsraw", &short)
            .err()
            .unwrap();
        assert_eq!(
            e.to_string(),
            "raw recording mem.pcsraw: header: lut is 2047 long, need 2048 entries"
        );
    }

    #[test]
    fn a_failed_write_is_cut_back_to_the_last_whole_frame() {
        let dir = std::env::temp_dir().join(format!("pcs-raw-cut-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("cut.pcsraw");
        let mut w = RawRecordingWriter::create(&path, &header(), true).unwrap();
        let f = frame(0, 40);
        w.append(&f.info, &f.depth_packet, &f.jpeg).unwrap();
        // Half a frame reaches the file, as when the disk fills.
        std::io::Write::write_all(&mut w.out, &f.depth_packet[..1000]).unwrap();
        std::io::Write::flush(&mut w.out).unwrap();
        assert_eq!(w.cut_back().unwrap(), 1);
        let mut r = RawRecordingReader::open(&path).unwrap();
        assert_eq!(r.next_frame().unwrap(), Some(f));
        assert_eq!(r.next_frame().unwrap(), None);
        assert!(
            RawRecordingWriter::create(&path, &header(), false).is_err(),
            "an existing file is not replaced without overwrite"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
