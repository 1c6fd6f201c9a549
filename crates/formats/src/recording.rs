//! pcs's own recording format: a camera's depth + colour frames, lossless,
//! streamed to one file (`docs/RECORDING.md` is its byte-by-byte contract).
//!
//! For: `pcs record` (writing what a camera's acquire stage sends), the
//! replay source (playing it back with the recorded sequence numbers) and
//! `pcs export --recording`. Every frame carries a CRC32 over its header and
//! payload, so a truncated or corrupted file is detected at the frame where
//! it goes wrong and every frame before it still reads.
//!
//! Payloads are raw (a minute of Kinect v2 is about 2 GB) or, when the
//! header asks for it, LZF-compressed frame by frame where that is smaller
//! ([`crate::lzf`], lossless).
//!
//! Not for: random access by seq (read sequentially), or other tools' formats
//! (see [`crate::pcd`], [`crate::ply`], [`crate::image`]). It depends on no
//! other pcs crate: a team can read recordings with this module alone.

use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

use crate::framing::{self, le_u16, le_u32, le_u64, read_full};

/// First 8 bytes of a recording (the CR LF catches text-mode transfers).
pub const FILE_MAGIC: [u8; 8] = *b"PCSREC\r\n";
/// The format version this module writes and reads.
pub const VERSION: u32 = 1;
/// First 4 bytes of every frame.
pub const FRAME_MAGIC: [u8; 4] = *b"PCSF";
/// Bytes of a frame header (magic to payload length).
pub const FRAME_HEADER_LEN: usize = 32;
/// Bytes of a frame's CRC32 trailer.
pub const FRAME_CRC_LEN: usize = framing::FRAME_CRC_LEN;
/// Bytes of the fixed part of the file header (before the two strings).
pub const FILE_FIXED_LEN: usize = 60;
/// Largest image a recording may declare (so a corrupted header cannot
/// make a reader allocate gigabytes): 4096 × 4096 pixels.
pub const MAX_PIXELS: usize = 4096 * 4096;
/// Longest calibration text or description accepted (1 MiB each).
pub const MAX_TEXT_LEN: u32 = 1 << 20;
/// Header flag: payloads may be LZF-compressed.
pub const FLAG_LZF: u16 = 1;
/// Bytes per pixel of the payload: depth u16 + colour RGB8.
pub const BYTES_PER_PIXEL: usize = 5;

/// What the file header says about every frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RecordingHeader {
    pub camera_id: u16,
    pub width: u16,
    pub height: u16,
    /// Pinhole intrinsics in pixels; all 0 when the recorder was not told
    /// them (no calibration given).
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// Nominal frames per second; 0 = unknown (replay then paces by the
    /// capture times).
    pub frame_rate: f64,
    /// The camera's calibration TOML (`docs/CALIBRATION.md`) as given to the
    /// recorder, or empty.
    pub calibration_toml: String,
    /// Free-form: where the frames came from.
    pub description: String,
    /// Payloads LZF-compressed ([`crate::lzf`]) where that makes them
    /// smaller (header flag bit 0); lossless either way.
    pub compressed: bool,
}

impl RecordingHeader {
    pub fn pixels(&self) -> usize {
        usize::from(self.width) * usize::from(self.height)
    }

    /// Bytes of one frame's payload.
    pub fn payload_len(&self) -> usize {
        self.pixels() * BYTES_PER_PIXEL
    }

    /// Bytes of one whole uncompressed frame on disk (header, payload,
    /// CRC); the most a compressed frame takes.
    pub fn frame_len(&self) -> usize {
        FRAME_HEADER_LEN + self.payload_len() + FRAME_CRC_LEN
    }

    /// Whether the intrinsics were recorded (not all zero).
    pub fn has_intrinsics(&self) -> bool {
        self.fx != 0.0 || self.fy != 0.0
    }

    fn encode(&self) -> Vec<u8> {
        let mut b = Vec::with_capacity(
            FILE_FIXED_LEN + 12 + self.calibration_toml.len() + self.description.len(),
        );
        b.extend_from_slice(&FILE_MAGIC);
        b.extend_from_slice(&VERSION.to_le_bytes());
        b.extend_from_slice(&self.camera_id.to_le_bytes());
        b.extend_from_slice(&self.width.to_le_bytes());
        b.extend_from_slice(&self.height.to_le_bytes());
        let flags = if self.compressed { FLAG_LZF } else { 0 };
        b.extend_from_slice(&flags.to_le_bytes());
        for v in [self.fx, self.fy, self.cx, self.cy, self.frame_rate] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        for text in [&self.calibration_toml, &self.description] {
            b.extend_from_slice(&(text.len() as u32).to_le_bytes());
            b.extend_from_slice(text.as_bytes());
        }
        let crc = crc32fast::hash(&b);
        b.extend_from_slice(&crc.to_le_bytes());
        b
    }
}

/// One recorded frame.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct RecordedFrame {
    /// Index in the file, from 0.
    pub frame_number: u64,
    /// The camera's sequence number as the pipeline numbered it.
    pub seq: u64,
    /// Realtime clock at capture, ns since the Unix epoch.
    pub capture_time_ns: u64,
    /// Depth in millimetres, row-major, 0 = no reading.
    pub depth_mm: Vec<u16>,
    /// Registered colour, row-major.
    pub colour: Vec<[u8; 3]>,
}

/// What is wrong, and where.
#[derive(Debug, thiserror::Error)]
pub enum RecordingProblem {
    #[error("cannot {action} at byte {offset}: {source}")]
    Io {
        action: &'static str,
        offset: u64,
        #[source]
        source: std::io::Error,
    },
    #[error("not a pcs recording (first bytes {found:02x?}, expected {FILE_MAGIC:02x?})")]
    BadMagic { found: Vec<u8> },
    #[error("header: version {found} at byte 8, this reader knows version {VERSION}")]
    Version { found: u32 },
    #[error("header: {key} = {value} at byte {offset}: {why}")]
    BadHeaderValue {
        key: &'static str,
        value: String,
        offset: u64,
        why: &'static str,
    },
    #[error("header truncated at byte {offset}: {needed} bytes expected, {found} present")]
    HeaderTruncated {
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
        "frame {frame} at byte {offset}: payload_len {found}, but width × height × 5 = {expected} \
         {}", if *compressed { "and an LZF payload is 1 to that minus 1" } else { "and the recording is not compressed" }
    )]
    PayloadLen {
        frame: u64,
        offset: u64,
        found: u32,
        expected: usize,
        compressed: bool,
    },
    #[error("frame {frame} at byte {offset}: LZF payload: {source}")]
    Lzf {
        frame: u64,
        offset: u64,
        #[source]
        source: crate::lzf::LzfError,
    },
    #[error(
        "frame {frame} at byte {offset}: CRC32 {stored:08x} stored but {computed:08x} computed: corrupted"
    )]
    Crc {
        frame: u64,
        offset: u64,
        stored: u32,
        computed: u32,
    },
    #[error("frame {frame}: {what} has {found} pixels, the recording is {width}×{height}")]
    FrameSize {
        frame: u64,
        what: &'static str,
        found: usize,
        width: u16,
        height: u16,
    },
}

/// A recording error, naming the file.
#[derive(Debug, thiserror::Error)]
#[error("recording {}: {problem}", file.display())]
pub struct RecordingError {
    pub file: PathBuf,
    /// Shown in this error's message, so not also its `source()`: a
    /// chain printed whole would say it twice.
    pub problem: RecordingProblem,
}

impl RecordingProblem {
    /// The frame index the problem is at, if it is in a frame.
    pub fn frame(&self) -> Option<u64> {
        match self {
            RecordingProblem::Truncated { frame, .. }
            | RecordingProblem::FrameMagic { frame, .. }
            | RecordingProblem::FrameNumber { frame, .. }
            | RecordingProblem::PayloadLen { frame, .. }
            | RecordingProblem::Lzf { frame, .. }
            | RecordingProblem::Crc { frame, .. }
            | RecordingProblem::FrameSize { frame, .. } => Some(*frame),
            _ => None,
        }
    }
}

/// Writes a recording frame by frame; each frame is flushed when appended
/// and earlier frames are never rewritten, so a crash loses at most the
/// frame being written.
pub struct RecordingWriter<W: Write> {
    out: W,
    file: PathBuf,
    header: RecordingHeader,
    frames: u64,
    bytes: u64,
    buffer: Vec<u8>,
    raw: Vec<u8>,
}

impl RecordingWriter<BufWriter<File>> {
    /// Creates `path`; fails if it exists unless `overwrite`.
    pub fn create(
        path: impl AsRef<Path>,
        header: RecordingHeader,
        overwrite: bool,
    ) -> Result<Self, RecordingError> {
        let path = path.as_ref();
        let mut options = std::fs::OpenOptions::new();
        options.write(true);
        if overwrite {
            options.create(true).truncate(true);
        } else {
            options.create_new(true);
        }
        let file = options.open(path).map_err(|source| RecordingError {
            file: path.to_path_buf(),
            problem: RecordingProblem::Io {
                action: "create",
                offset: 0,
                source,
            },
        })?;
        RecordingWriter::new(BufWriter::new(file), path, header).inspect_err(|_| {
            // A file without a whole header is no recording: absent instead.
            let _ = std::fs::remove_file(path);
        })
    }

    /// Cuts the file back to its first `bytes` bytes (the header and the
    /// frames up to [`RecordingWriter::bytes`] at some earlier point), what
    /// is buffered and not written included, so a write that failed half-way
    /// (a full disk) leaves a valid recording of every frame before it.
    pub fn truncate_to(self, bytes: u64) -> Result<(), RecordingError> {
        // Unwritten bytes are dropped, not flushed: they are what is cut.
        let (file, _unwritten) = self.out.into_parts();
        file.set_len(bytes)
            .and_then(|()| file.sync_all())
            .map_err(|source| RecordingError {
                file: self.file.clone(),
                problem: RecordingProblem::Io {
                    action: "cut back to its last whole frame",
                    offset: bytes,
                    source,
                },
            })
    }
}

impl<W: Write> RecordingWriter<W> {
    /// Writes the file header to `out`; `name` names it in errors.
    pub fn new(
        mut out: W,
        name: impl AsRef<Path>,
        header: RecordingHeader,
    ) -> Result<Self, RecordingError> {
        let file = name.as_ref().to_path_buf();
        let bytes = header.encode();
        let io = |source| RecordingError {
            file: file.clone(),
            problem: RecordingProblem::Io {
                action: "write the header",
                offset: 0,
                source,
            },
        };
        out.write_all(&bytes).map_err(io)?;
        out.flush().map_err(io)?;
        Ok(RecordingWriter {
            out,
            bytes: bytes.len() as u64,
            file,
            header,
            frames: 0,
            buffer: Vec::new(),
            raw: Vec::new(),
        })
    }

    pub fn header(&self) -> &RecordingHeader {
        &self.header
    }

    /// Frames written so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Bytes written so far (header included).
    pub fn bytes(&self) -> u64 {
        self.bytes
    }

    /// Appends one frame (`depth_mm` and `colour` exactly width × height)
    /// and flushes it.
    pub fn append(
        &mut self,
        seq: u64,
        capture_time_ns: u64,
        depth_mm: &[u16],
        colour: &[[u8; 3]],
    ) -> Result<(), RecordingError> {
        let n = self.header.pixels();
        for (what, found) in [("depth", depth_mm.len()), ("colour", colour.len())] {
            if found != n {
                return Err(RecordingError {
                    file: self.file.clone(),
                    problem: RecordingProblem::FrameSize {
                        frame: self.frames,
                        what,
                        found,
                        width: self.header.width,
                        height: self.header.height,
                    },
                });
            }
        }
        let raw = &mut self.raw;
        raw.clear();
        raw.reserve(self.header.payload_len());
        for d in depth_mm {
            raw.extend_from_slice(&d.to_le_bytes());
        }
        for c in colour {
            raw.extend_from_slice(c);
        }
        // Compressed only where it is smaller: a shorter payload_len is
        // what tells the reader a frame is LZF.
        let packed = self
            .header
            .compressed
            .then(|| crate::lzf::compress(raw))
            .filter(|p| !p.is_empty() && p.len() < raw.len());
        let payload = packed.as_deref().unwrap_or(raw);
        let b = &mut self.buffer;
        b.clear();
        b.reserve(FRAME_HEADER_LEN + payload.len() + FRAME_CRC_LEN);
        b.extend_from_slice(&FRAME_MAGIC);
        b.extend_from_slice(&self.frames.to_le_bytes());
        b.extend_from_slice(&seq.to_le_bytes());
        b.extend_from_slice(&capture_time_ns.to_le_bytes());
        b.extend_from_slice(&(payload.len() as u32).to_le_bytes());
        b.extend_from_slice(payload);
        let crc = crc32fast::hash(b);
        b.extend_from_slice(&crc.to_le_bytes());
        let offset = self.bytes;
        let result = self.out.write_all(b).and_then(|()| self.out.flush());
        result.map_err(|source| RecordingError {
            file: self.file.clone(),
            problem: RecordingProblem::Io {
                action: "write a frame",
                offset,
                source,
            },
        })?;
        self.bytes += b.len() as u64;
        self.frames += 1;
        Ok(())
    }

    /// Flushes and hands back the output.
    pub fn finish(mut self) -> Result<W, RecordingError> {
        let offset = self.bytes;
        self.out.flush().map_err(|source| RecordingError {
            file: self.file.clone(),
            problem: RecordingProblem::Io {
                action: "flush",
                offset,
                source,
            },
        })?;
        Ok(self.out)
    }
}

/// Reads a recording frame by frame.
pub struct RecordingReader<R: Read> {
    input: R,
    file: PathBuf,
    header: RecordingHeader,
    next_frame: u64,
    offset: u64,
    buffer: Vec<u8>,
    failed: bool,
}

impl RecordingReader<BufReader<File>> {
    /// Opens `path` and reads its header.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, RecordingError> {
        let path = path.as_ref();
        let file = File::open(path).map_err(|source| RecordingError {
            file: path.to_path_buf(),
            problem: RecordingProblem::Io {
                action: "open",
                offset: 0,
                source,
            },
        })?;
        RecordingReader::new(BufReader::with_capacity(1 << 20, file), path)
    }
}

/// Reads until `buf` is full or the input ends; how many bytes were read.
/// Reads exactly `buf.len()` bytes of the file header, which start at
/// `offset`, or says which read failed or where the file ended.
fn read_header_part(
    input: &mut impl Read,
    buf: &mut [u8],
    offset: u64,
) -> Result<(), (RecordingProblem, ())> {
    let got = read_full(input, buf).map_err(|source| {
        (
            RecordingProblem::Io {
                action: "read the header",
                offset,
                source,
            },
            (),
        )
    })?;
    if got < buf.len() {
        return Err((
            RecordingProblem::HeaderTruncated {
                offset,
                needed: buf.len(),
                found: got,
            },
            (),
        ));
    }
    Ok(())
}

impl<R: Read> RecordingReader<R> {
    /// Reads the file header from `input`; `name` names it in errors.
    pub fn new(mut input: R, name: impl AsRef<Path>) -> Result<Self, RecordingError> {
        let file = name.as_ref().to_path_buf();
        let header = Self::read_header(&mut input).map_err(|(problem, _)| RecordingError {
            file: file.clone(),
            problem,
        });
        let (header, offset) = header?;
        Ok(RecordingReader {
            input,
            file,
            header,
            next_frame: 0,
            offset,
            buffer: Vec::new(),
            failed: false,
        })
    }

    fn read_header(input: &mut R) -> Result<(RecordingHeader, u64), (RecordingProblem, ())> {
        let fail = |p| Err((p, ()));
        let mut all = vec![0u8; FILE_FIXED_LEN];
        let got = read_full(input, &mut all).map_err(|source| {
            (
                RecordingProblem::Io {
                    action: "read the header",
                    offset: 0,
                    source,
                },
                (),
            )
        })?;
        if all.get(..got.min(8)) != FILE_MAGIC.get(..got.min(8)) || got < 8 {
            return fail(RecordingProblem::BadMagic {
                found: all.iter().take(got.min(8)).copied().collect(),
            });
        }
        if got < FILE_FIXED_LEN {
            return fail(RecordingProblem::HeaderTruncated {
                offset: 0,
                needed: FILE_FIXED_LEN,
                found: got,
            });
        }
        let version = le_u32(&all, 8);
        if version != VERSION {
            return fail(RecordingProblem::Version { found: version });
        }
        let f64_at = |at: usize| f64::from_bits(le_u64(&all, at));
        let mut header = RecordingHeader {
            camera_id: le_u16(&all, 12),
            width: le_u16(&all, 14),
            height: le_u16(&all, 16),
            fx: f64_at(20),
            fy: f64_at(28),
            cx: f64_at(36),
            cy: f64_at(44),
            frame_rate: f64_at(52),
            ..Default::default()
        };
        let flags = le_u16(&all, 18);
        if flags & !FLAG_LZF != 0 {
            return fail(RecordingProblem::BadHeaderValue {
                key: "flags",
                value: format!("{flags:#06x}"),
                offset: 18,
                why: "only bit 0 (LZF) is defined in version 1",
            });
        }
        header.compressed = flags & FLAG_LZF != 0;
        for (key, value, offset) in [
            ("width", header.width, 14u64),
            ("height", header.height, 16),
        ] {
            if value == 0 {
                return fail(RecordingProblem::BadHeaderValue {
                    key,
                    value: value.to_string(),
                    offset,
                    why: "must be at least 1",
                });
            }
        }
        if header.pixels() > MAX_PIXELS {
            return fail(RecordingProblem::BadHeaderValue {
                key: "width × height",
                value: header.pixels().to_string(),
                offset: 14,
                why: "more than 4096 × 4096 pixels",
            });
        }
        for (key, value, offset) in [
            ("fx", header.fx, 20u64),
            ("fy", header.fy, 28),
            ("cx", header.cx, 36),
            ("cy", header.cy, 44),
            ("frame_rate", header.frame_rate, 52),
        ] {
            if !value.is_finite() || value < 0.0 && key == "frame_rate" {
                return fail(RecordingProblem::BadHeaderValue {
                    key,
                    value: value.to_string(),
                    offset,
                    why: "must be finite (frame_rate ≥ 0)",
                });
            }
        }
        for key in ["calibration", "description"] {
            let offset = all.len() as u64;
            let mut len = [0u8; 4];
            read_header_part(input, &mut len, offset)?;
            all.extend_from_slice(&len);
            let len = u32::from_le_bytes(len);
            if len > MAX_TEXT_LEN {
                return fail(RecordingProblem::BadHeaderValue {
                    key: if key == "calibration" {
                        "calibration_len"
                    } else {
                        "description_len"
                    },
                    value: len.to_string(),
                    offset,
                    why: "more than 1 MiB",
                });
            }
            let start = all.len();
            all.resize(start + len as usize, 0);
            let text = all.get_mut(start..).unwrap_or_default();
            read_header_part(input, text, start as u64)?;
            let text =
                String::from_utf8(all.get(start..).unwrap_or_default().to_vec()).map_err(|e| {
                    (
                        RecordingProblem::BadHeaderValue {
                            key,
                            value: format!("byte {} of the text", e.utf8_error().valid_up_to()),
                            offset: start as u64,
                            why: "not UTF-8",
                        },
                        (),
                    )
                })?;
            if key == "calibration" {
                header.calibration_toml = text;
            } else {
                header.description = text;
            }
        }
        let offset = all.len() as u64;
        let mut crc = [0u8; 4];
        read_header_part(input, &mut crc, offset)?;
        let stored = u32::from_le_bytes(crc);
        let computed = crc32fast::hash(&all);
        if stored != computed {
            return fail(RecordingProblem::HeaderCrc {
                offset,
                stored,
                computed,
            });
        }
        Ok((header, offset + 4))
    }

    pub fn header(&self) -> &RecordingHeader {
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
    pub fn next_frame(&mut self) -> Result<Option<RecordedFrame>, RecordingError> {
        let mut frame = RecordedFrame::default();
        Ok(self.read_into(&mut frame)?.then_some(frame))
    }

    /// Like [`Self::next_frame`], reusing `frame`'s buffers; `false` at the
    /// end.
    pub fn read_into(&mut self, frame: &mut RecordedFrame) -> Result<bool, RecordingError> {
        if self.failed {
            return Ok(false);
        }
        match self.read_frame(frame) {
            Ok(more) => Ok(more),
            Err(problem) => {
                self.failed = true;
                Err(RecordingError {
                    file: self.file.clone(),
                    problem,
                })
            }
        }
    }

    fn read_frame(&mut self, frame: &mut RecordedFrame) -> Result<bool, RecordingProblem> {
        let index = self.next_frame;
        let offset = self.offset;
        let fault = |fault| framing::frame_problem!(RecordingProblem, fault, index, offset);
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
        let raw_len = self.header.payload_len();
        // A raw frame's length is known; read as much of it as there is so
        // a truncation reports what a whole frame needs.
        let payload_len = if got == FRAME_HEADER_LEN {
            le_u32(&self.buffer, 28) as usize
        } else {
            raw_len
        };
        // Checked before reading so a corrupted length cannot make the
        // reader allocate or read past a frame's bound.
        let compressed = payload_len < raw_len;
        if payload_len > raw_len || payload_len == 0 || compressed && !self.header.compressed {
            return Err(RecordingProblem::PayloadLen {
                frame: index,
                offset,
                found: payload_len as u32,
                expected: raw_len,
                compressed: self.header.compressed,
            });
        }
        let len = FRAME_HEADER_LEN + payload_len + FRAME_CRC_LEN;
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
        let payload_end = len - FRAME_CRC_LEN;
        frame.frame_number = index;
        frame.seq = le_u64(b, 12);
        frame.capture_time_ns = le_u64(b, 20);
        let stored_payload = b.get(FRAME_HEADER_LEN..payload_end).unwrap_or_default();
        let unpacked;
        let payload = if compressed {
            unpacked = crate::lzf::decompress(stored_payload, raw_len).map_err(|source| {
                RecordingProblem::Lzf {
                    frame: index,
                    offset,
                    source,
                }
            })?;
            &unpacked[..]
        } else {
            stored_payload
        };
        let n = self.header.pixels();
        let (depth, colour) = payload.split_at_checked(n * 2).unwrap_or((payload, &[]));
        frame.depth_mm.clear();
        frame.depth_mm.extend(depth.chunks_exact(2).map(|c| {
            u16::from_le_bytes([
                c.first().copied().unwrap_or(0),
                c.get(1).copied().unwrap_or(0),
            ])
        }));
        frame.colour.clear();
        frame.colour.extend(colour.chunks_exact(3).map(|c| {
            let mut p = [0u8; 3];
            p.copy_from_slice(c);
            p
        }));
        self.next_frame += 1;
        self.offset += len as u64;
        Ok(true)
    }
}

/// Every frame of the file before the first error, and that error if any
/// (for tools that want what is readable of a damaged recording).
pub fn read_all(
    path: impl AsRef<Path>,
) -> Result<(RecordingHeader, Vec<RecordedFrame>, Option<RecordingError>), RecordingError> {
    let mut reader = RecordingReader::open(path)?;
    let mut frames = Vec::new();
    loop {
        match reader.next_frame() {
            Ok(Some(f)) => frames.push(f),
            Ok(None) => return Ok((reader.header.clone(), frames, None)),
            Err(e) => return Ok((reader.header.clone(), frames, Some(e))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header() -> RecordingHeader {
        RecordingHeader {
            camera_id: 3,
            width: 4,
            height: 3,
            fx: 365.5,
            fy: 365.5,
            cx: 2.0,
            cy: 1.5,
            frame_rate: 30.0,
            calibration_toml: "[intrinsics]\nwidth = 4\n".into(),
            description: "unit test".into(),
            compressed: false,
        }
    }

    fn frame(i: u64) -> (Vec<u16>, Vec<[u8; 3]>) {
        let depth = (0..12).map(|p| (i * 100 + p) as u16).collect();
        let colour = (0..12).map(|p| [i as u8, p as u8, 7]).collect();
        (depth, colour)
    }

    fn recording(frames: u64) -> Vec<u8> {
        let mut w = RecordingWriter::new(Vec::new(), "mem", header()).unwrap();
        for i in 0..frames {
            let (d, c) = frame(i);
            w.append(1000 + i, 5_000_000 + i * 33_333_333, &d, &c)
                .unwrap();
        }
        w.finish().unwrap()
    }

    fn read(bytes: &[u8]) -> (Vec<RecordedFrame>, Option<RecordingError>) {
        let mut r = RecordingReader::new(bytes, "mem").unwrap();
        let mut out = Vec::new();
        loop {
            match r.next_frame() {
                Ok(Some(f)) => out.push(f),
                Ok(None) => return (out, None),
                Err(e) => return (out, Some(e)),
            }
        }
    }

    #[test]
    fn frames_round_trip_with_their_header_fields() {
        let bytes = recording(5);
        let r = RecordingReader::new(&bytes[..], "mem").unwrap();
        assert_eq!(r.header(), &header());
        let (frames, err) = read(&bytes);
        assert!(err.is_none());
        assert_eq!(frames.len(), 5);
        for (i, f) in frames.iter().enumerate() {
            let (d, c) = frame(i as u64);
            assert_eq!(f.frame_number, i as u64);
            assert_eq!(f.seq, 1000 + i as u64);
            assert_eq!(f.capture_time_ns, 5_000_000 + i as u64 * 33_333_333);
            assert_eq!((&f.depth_mm, &f.colour), (&d, &c));
        }
        let header_len = bytes.len() - 5 * header().frame_len();
        assert_eq!(
            header_len,
            FILE_FIXED_LEN + 8 + header().calibration_toml.len() + header().description.len() + 4
        );
    }

    #[test]
    fn truncation_names_the_frame_and_offset_and_keeps_earlier_frames() {
        let bytes = recording(4);
        let frame_len = header().frame_len();
        let first = bytes.len() - 4 * frame_len;
        for cut in [first + 2 * frame_len + 1, first + 3 * frame_len - 1] {
            let (frames, err) = read(&bytes[..cut]);
            assert_eq!(frames.len(), 2, "cut at {cut}");
            let e = err.expect("truncation is an error");
            assert_eq!(e.problem.frame(), Some(2));
            let text = e.to_string();
            assert!(
                text.contains("frame 2") && text.contains("truncated"),
                "{text}"
            );
            assert!(
                text.contains(&format!("byte {}", first + 2 * frame_len)),
                "{text}"
            );
        }
        // Cut exactly between frames: a clean, shorter recording.
        let (frames, err) = read(&bytes[..first + frame_len]);
        assert_eq!(frames.len(), 1);
        assert!(err.is_none());
        // Cut inside the header.
        for cut in [0, 5, 30, first - 1] {
            assert!(RecordingReader::new(&bytes[..cut], "mem").is_err(), "{cut}");
        }
    }

    #[test]
    fn every_flipped_byte_is_detected_at_its_frame() {
        let bytes = recording(3);
        let frame_len = header().frame_len();
        let first = bytes.len() - 3 * frame_len;
        for at in 0..bytes.len() {
            let mut bad = bytes.clone();
            bad[at] ^= 0x10;
            let Ok(mut r) = RecordingReader::new(&bad[..], "mem") else {
                assert!(at < first, "header error for byte {at} in a frame");
                continue;
            };
            assert!(at >= first, "flipped header byte {at} not detected");
            let frame = ((at - first) / frame_len) as u64;
            for _ in 0..frame {
                r.next_frame()
                    .expect("earlier frames read")
                    .expect("a frame");
            }
            let e = r.next_frame().expect_err("corruption is detected");
            assert_eq!(e.problem.frame(), Some(frame), "byte {at}: {e}");
            let offset = first + frame as usize * frame_len;
            assert!(e.to_string().contains(&format!("byte {offset}")), "{e}");
            assert!(r.next_frame().unwrap().is_none());
        }
    }

    /// A compressed recording of 64 × 8 frames that LZF shrinks (flat
    /// areas, as a floor is), and one frame of noise it cannot.
    type Frames = Vec<(Vec<u16>, Vec<[u8; 3]>)>;

    fn compressed_recording() -> (RecordingHeader, Frames, Vec<u8>) {
        let header = RecordingHeader {
            width: 64,
            height: 8,
            compressed: true,
            ..header()
        };
        let mut frames = Vec::new();
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut noise = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        for i in 0..4u8 {
            let (depth, colour): (Vec<u16>, Vec<[u8; 3]>) = (0..512u16)
                .map(|p| {
                    if i == 2 {
                        let r = noise().to_le_bytes();
                        (u16::from_le_bytes([r[0], r[1]]), [r[2], r[3], r[4]])
                    } else {
                        (1500 + p / 64, [90, 90, i])
                    }
                })
                .unzip();
            frames.push((depth, colour));
        }
        let mut w = RecordingWriter::new(Vec::new(), "mem", header.clone()).unwrap();
        for (i, (d, c)) in frames.iter().enumerate() {
            w.append(i as u64, 0, d, c).unwrap();
        }
        (header, frames, w.finish().unwrap())
    }

    #[test]
    fn compressed_frames_round_trip_smaller_and_corruption_is_still_caught() {
        let (header, frames, bytes) = compressed_recording();
        assert!(
            bytes.len() < 3 * header.frame_len() + 1000,
            "{} bytes",
            bytes.len()
        );
        let r = RecordingReader::new(&bytes[..], "mem").unwrap();
        assert!(r.header().compressed);
        let (got, err) = read(&bytes);
        assert!(err.is_none(), "{err:?}");
        assert_eq!(got.len(), 4);
        for (f, (d, c)) in got.iter().zip(&frames) {
            assert_eq!((&f.depth_mm, &f.colour), (d, c));
        }
        // Frame starts, from the payload lengths.
        let header_len =
            FILE_FIXED_LEN + 12 + header.calibration_toml.len() + header.description.len();
        let mut starts = Vec::new();
        let mut at = header_len;
        while at < bytes.len() {
            starts.push(at);
            at += FRAME_HEADER_LEN + le_u32(&bytes, at + 28) as usize + FRAME_CRC_LEN;
        }
        assert_eq!((at, starts.len()), (bytes.len(), 4));
        // The noise frame did not shrink: stored raw; the others as LZF.
        let lens: Vec<u32> = starts.iter().map(|&s| le_u32(&bytes, s + 28)).collect();
        assert_eq!(lens[2] as usize, header.payload_len());
        assert!(
            lens.iter()
                .enumerate()
                .all(|(i, &l)| i == 2 || (l as usize) < header.payload_len() / 4),
            "{lens:?}"
        );
        let ends: Vec<usize> = starts
            .iter()
            .skip(1)
            .copied()
            .chain([bytes.len()])
            .collect();
        for cut in header_len..bytes.len() {
            let (got, err) = read(&bytes[..cut]);
            let whole = ends.iter().filter(|&&e| e <= cut).count();
            assert_eq!(got.len(), whole, "cut {cut}");
            if cut == header_len || ends.contains(&cut) {
                assert!(err.is_none(), "cut {cut}");
            } else {
                let e = err.expect("truncated");
                assert_eq!(e.problem.frame(), Some(whole as u64), "cut {cut}: {e}");
            }
        }
        for at in header_len..bytes.len() {
            let mut bad = bytes.clone();
            bad[at] ^= 0x04;
            let frame = starts.iter().filter(|&&s| s <= at).count() - 1;
            let (got, err) = read(&bad);
            assert_eq!(got.len(), frame, "byte {at}");
            let e = err.expect("corruption is detected");
            assert_eq!(e.problem.frame(), Some(frame as u64), "byte {at}: {e}");
            assert!(
                e.to_string().contains(&format!("byte {}", starts[frame])),
                "{e}"
            );
        }
    }

    #[test]
    fn a_file_cut_back_after_a_half_written_frame_reads_back_whole() {
        let dir = std::env::temp_dir().join(format!("pcs_cutback_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("cut.pcsrec");
        let mut w = RecordingWriter::create(&path, header(), true).unwrap();
        for i in 0..2 {
            let (d, c) = frame(i);
            w.append(i, 1000 + i, &d, &c).unwrap();
        }
        let whole = w.bytes();
        // What a write that failed half-way leaves: the start of frame 2.
        let third = recording(3)[whole as usize..][..40].to_vec();
        let mut file = std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .unwrap();
        file.write_all(&third).unwrap();
        let (_, _, error) = read_all(&path).unwrap();
        assert!(
            matches!(
                error.map(|e| e.problem),
                Some(RecordingProblem::Truncated { frame: 2, .. })
            ),
            "the half frame is there before the cut"
        );
        w.truncate_to(whole).unwrap();
        let (_, frames, error) = read_all(&path).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        assert!(error.is_none(), "{error:?}");
        assert_eq!(frames.len(), 2);
        assert_eq!(frames[1].depth_mm, frame(1).0);
    }

    #[test]
    fn writer_refuses_frames_of_the_wrong_size() {
        let mut w = RecordingWriter::new(Vec::new(), "mem", header()).unwrap();
        let e = w.append(0, 0, &[0; 11], &[[0; 3]; 12]).unwrap_err();
        assert!(e.to_string().contains("depth has 11 pixels"), "{e}");
    }

    #[test]
    fn garbage_headers_are_errors_not_panics() {
        let bytes = recording(1);
        let reversed: Vec<u8> = bytes.iter().rev().copied().collect();
        for len in 0..bytes.len() {
            assert!(RecordingReader::new(&reversed[..len], "mem").is_err());
        }
        let mut big = bytes.clone();
        big[14..18].copy_from_slice(&[0xff; 4]);
        let e = RecordingReader::new(&big[..], "mem").err().unwrap();
        assert!(e.to_string().contains("4096"), "{e}");
        assert!(RecordingReader::new(&b"PCSREC\r\n"[..], "x.rec").is_err());
        let e = RecordingReader::new(&b"hello"[..], "x.rec").err().unwrap();
        assert!(e.to_string().contains("x.rec"), "{e}");
    }
}
