//! A Kinect v2's raw data to a complete frame, in pcs: the one place that
//! turns a raw depth packet, the colour JPEG that came with it and the
//! device's tables and camera parameters into depth in mm and colour
//! registered to it. The live source on `--pipeline pcs` and the replay
//! of a raw recording both decode through [`RawDecoder`], so a recorded
//! match decodes to what the live run sent.
//!
//! Steps, all in `pcs-kinect2-decode`: the depth decoder (libfreenect2's
//! CPU depth processor's numbers, its `Config` with pcs's 0.5–8 m range),
//! the JPEG decoder, and registration (libfreenect2's `Registration::apply`:
//! undistorted depth, colour per depth pixel); then [`super::convert`]
//! un-mirrors both into the frame as it does for libfreenect2's own
//! pipelines. Plain Rust, built without the `kinect2` feature.
//!
//! What it is not: no USB, no file reading (the source gives the bytes),
//! no pacing.

use pcs_formats::kinect2_raw::{RawFrameInfo, RawHeader, RawRecordingWriter};
use pcs_geometry::{Intrinsics, Rgb8};
use pcs_kinect2_decode::{
    ColourCameraParams, Config, DecodeThreads, DeviceTables, FrameDecoder, FrameError,
    IrCameraParams,
};

use super::convert;

/// A raw frame that cannot be decoded, naming the part.
#[derive(Debug, thiserror::Error)]
pub enum RawDecodeError {
    #[error("{0}")]
    Depth(#[from] pcs_kinect2_decode::DecodeError),
    #[error("{0}")]
    Colour(#[from] pcs_kinect2_decode::ColourError),
    #[error("registration: {0}")]
    Registration(#[from] pcs_kinect2_decode::RegistrationError),
    #[error("{0}")]
    Frame(#[from] convert::WrongSize),
}

impl From<FrameError> for RawDecodeError {
    fn from(e: FrameError) -> Self {
        match e {
            FrameError::Depth(e) => Self::Depth(e),
            FrameError::Colour(e) => Self::Colour(e),
            FrameError::Registration(e) => Self::Registration(e),
        }
    }
}

/// libfreenect2's `IrCameraParams` from its fields in the raw format's
/// order (`fx fy cx cy k1 k2 k3 p1 p2`).
pub fn ir_params(p: &[f32; 9]) -> IrCameraParams {
    let [fx, fy, cx, cy, k1, k2, k3, p1, p2] = *p;
    IrCameraParams {
        fx,
        fy,
        cx,
        cy,
        k1,
        k2,
        k3,
        p1,
        p2,
    }
}

/// libfreenect2's `ColorCameraParams` from its fields in the raw format's
/// order.
pub fn colour_params(p: &[f32; 26]) -> ColourCameraParams {
    let [
        fx,
        fy,
        cx,
        cy,
        shift_d,
        shift_m,
        mx_x3y0,
        mx_x0y3,
        mx_x2y1,
        mx_x1y2,
        mx_x2y0,
        mx_x0y2,
        mx_x1y1,
        mx_x1y0,
        mx_x0y1,
        mx_x0y0,
        my_x3y0,
        my_x0y3,
        my_x2y1,
        my_x1y2,
        my_x2y0,
        my_x0y2,
        my_x1y1,
        my_x1y0,
        my_x0y1,
        my_x0y0,
    ] = *p;
    ColourCameraParams {
        fx,
        fy,
        cx,
        cy,
        shift_d,
        shift_m,
        mx_x3y0,
        mx_x0y3,
        mx_x2y1,
        mx_x1y2,
        mx_x2y0,
        mx_x0y2,
        mx_x1y1,
        mx_x1y0,
        mx_x0y1,
        mx_x0y0,
        my_x3y0,
        my_x0y3,
        my_x2y1,
        my_x1y2,
        my_x2y0,
        my_x0y2,
        my_x1y1,
        my_x1y0,
        my_x0y1,
        my_x0y0,
    }
}

/// The fields of `p` in the raw format's order, [`ir_params`]'s inverse.
pub fn ir_fields(p: &IrCameraParams) -> [f32; 9] {
    [p.fx, p.fy, p.cx, p.cy, p.k1, p.k2, p.k3, p.p1, p.p2]
}

/// The fields of `c` in the raw format's order, [`colour_params`]'s
/// inverse.
pub fn colour_fields(c: &ColourCameraParams) -> [f32; 26] {
    [
        c.fx, c.fy, c.cx, c.cy, c.shift_d, c.shift_m, c.mx_x3y0, c.mx_x0y3, c.mx_x2y1, c.mx_x1y2,
        c.mx_x2y0, c.mx_x0y2, c.mx_x1y1, c.mx_x1y0, c.mx_x0y1, c.mx_x0y0, c.my_x3y0, c.my_x0y3,
        c.my_x2y1, c.my_x1y2, c.my_x2y0, c.my_x0y2, c.my_x1y1, c.my_x1y0, c.my_x0y1, c.my_x0y0,
    ]
}

/// A camera of `pcs_kinect2_decode::synthetic` (tables and parameters from
/// `seed`) as a raw recording's header describes one: for tests and
/// benchmarks without a Kinect v2.
pub fn synthetic_camera(camera_id: u16, seed: u64) -> RawHeader {
    let tables = pcs_kinect2_decode::synthetic::synthetic_tables(seed);
    let (ir, colour) = pcs_kinect2_decode::synthetic::synthetic_camera_params(seed);
    RawHeader {
        camera_id,
        ir_params: ir_fields(&ir),
        colour_params: colour_fields(&colour),
        p0_response: tables.p0_response,
        x_table: tables.x_table,
        z_table: tables.z_table,
        lut: tables.lut,
        serial: format!("synthetic-{seed}"),
        firmware: String::new(),
        description: format!("pcs_kinect2_decode::synthetic, seed {seed}"),
    }
}

/// The decoders of one camera and the buffers between them.
pub struct RawDecoder {
    frame: FrameDecoder,
    intrinsics: Intrinsics,
}

impl RawDecoder {
    /// The decoders for the camera a raw recording's header (or a live
    /// device, in the same form) describes, decoding each frame on
    /// `threads` (`--decode-threads`). `Err` names the table or parameter
    /// that is unusable.
    pub fn new(camera: &RawHeader, threads: DecodeThreads) -> Result<RawDecoder, String> {
        let tables = DeviceTables::new(
            &camera.p0_response,
            &camera.x_table,
            &camera.z_table,
            &camera.lut,
        )
        .map_err(|e| format!("device tables: {e}"))?;
        let ir = ir_params(&camera.ir_params);
        let intrinsics = convert::intrinsics(ir.fx, ir.fy, ir.cx, ir.cy)?;
        Ok(RawDecoder {
            frame: FrameDecoder::new(
                &tables,
                Config::default(),
                &ir,
                &colour_params(&camera.colour_params),
                threads,
            ),
            intrinsics,
        })
    }

    /// The pinhole of the frames [`decode`](Self::decode) writes (the IR
    /// camera's, un-mirrored as [`convert::intrinsics`] says).
    pub fn intrinsics(&self) -> Intrinsics {
        self.intrinsics
    }

    /// One frame: `packet` (a raw depth packet) and `jpeg` (its colour
    /// JPEG; empty: no colour, every pixel black) into `depth_mm` and
    /// `colour`, 512 × 424 each, as the live source writes them.
    pub fn decode(
        &mut self,
        packet: &[u8],
        jpeg: &[u8],
        depth_mm: &mut [u16],
        colour: &mut [Rgb8],
    ) -> Result<(), RawDecodeError> {
        self.frame.decode(packet, jpeg)?;
        convert::depth_from_float(self.frame.undistorted_mm(), depth_mm)?;
        convert::colour_from_bgrx_pixels(self.frame.registered_bgrx(), colour)?;
        Ok(())
    }

    /// The depth decoder's output of the last frame (libfreenect2's
    /// orientation, before registration), for comparing with it.
    pub fn decoded_depth_mm(&self) -> &[f32] {
        &self.frame.decoded().depth_mm
    }
}

/// Where `--record-raw PATH` writes: `PATH`, or when it exists (the
/// source reopened after a lost device) the first free `STEM.N.EXT`
/// from N = 2, so a reconnect starts a new file and keeps the earlier.
pub fn free_name(path: &std::path::Path) -> std::path::PathBuf {
    let stem = path.file_stem().unwrap_or_default().to_string_lossy();
    let ext = path
        .extension()
        .map(|e| format!(".{}", e.to_string_lossy()))
        .unwrap_or_default();
    std::iter::once(path.to_owned())
        .chain((2u32..).map(|n| path.with_file_name(format!("{stem}.{n}{ext}"))))
        .find(|p| !p.exists())
        .unwrap_or_else(|| path.to_owned())
}

/// Frames a [`RawRecorder`] holds for its writer before it drops one
/// (about 0.3 s at 30 fps, 30 MB).
pub const RECORD_QUEUE_FRAMES: usize = 10;

/// One frame on its way to the disk, its buffers reused.
#[derive(Default)]
struct Queued {
    info: RawFrameInfo,
    packet: Vec<u8>,
    jpeg: Vec<u8>,
}

/// `--record-raw`: a raw recording written by a thread of its own, so a
/// slow disk never holds the camera's frames back; frames it cannot take
/// in time are dropped from the recording and counted. After a failed
/// write (a full disk) the file is cut back to its last whole frame and
/// recording stops; the camera goes on.
pub struct RawRecorder {
    to_writer: Option<std::sync::mpsc::SyncSender<Queued>>,
    spare: std::sync::mpsc::Receiver<Queued>,
    writer: Option<std::thread::JoinHandle<Result<u64, String>>>,
    dropped: u64,
    file: std::path::PathBuf,
}

impl RawRecorder {
    /// Creates `path` (refused if it exists, unless `overwrite`) with the
    /// camera's tables and parameters, and starts its writer.
    pub fn create(
        path: &std::path::Path,
        camera: &RawHeader,
        overwrite: bool,
    ) -> Result<RawRecorder, String> {
        let mut out =
            RawRecordingWriter::create(path, camera, overwrite).map_err(|e| e.to_string())?;
        let (to_writer, queue) = std::sync::mpsc::sync_channel::<Queued>(RECORD_QUEUE_FRAMES);
        let (give_back, spare) = std::sync::mpsc::channel::<Queued>();
        let writer = std::thread::Builder::new()
            .name("record-raw".into())
            .spawn(move || {
                for frame in queue {
                    if let Err(e) = out.append(&frame.info, &frame.packet, &frame.jpeg) {
                        let kept = out.cut_back().map_err(|c| format!("{e}; then {c}"))?;
                        return Err(format!(
                            "{e}; recording stopped, cut back to its last whole frame ({kept} frames kept)"
                        ));
                    }
                    let _ = give_back.send(frame);
                }
                let frames = out.frames();
                out.finish().map_err(|e| e.to_string())?;
                Ok(frames)
            })
            .map_err(|e| format!("--record-raw {}: cannot start its writer: {e}", path.display()))?;
        Ok(RawRecorder {
            to_writer: Some(to_writer),
            spare,
            writer: Some(writer),
            dropped: 0,
            file: path.to_owned(),
        })
    }

    /// Queues one frame. `Err` once, when the writer has stopped on a
    /// failed write (the message says why and what was kept); the frames
    /// after are not recorded.
    pub fn record(
        &mut self,
        info: &RawFrameInfo,
        packet: &[u8],
        jpeg: &[u8],
    ) -> Result<(), String> {
        let Some(to_writer) = &self.to_writer else {
            return Ok(());
        };
        let mut frame = self.spare.try_recv().unwrap_or_default();
        frame.info = *info;
        frame.packet.clear();
        frame.packet.extend_from_slice(packet);
        frame.jpeg.clear();
        frame.jpeg.extend_from_slice(jpeg);
        match to_writer.try_send(frame) {
            Ok(()) => Ok(()),
            Err(std::sync::mpsc::TrySendError::Full(_)) => {
                self.dropped += 1;
                Ok(())
            }
            Err(std::sync::mpsc::TrySendError::Disconnected(_)) => {
                self.to_writer = None;
                Err(self.join().err().unwrap_or_default())
            }
        }
    }

    /// Frames dropped because the writer was behind.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    fn join(&mut self) -> Result<u64, String> {
        let result = match self.writer.take() {
            Some(w) => w
                .join()
                .unwrap_or_else(|_| Err("its writer panicked".into())),
            None => Ok(0),
        };
        result.map_err(|e| format!("--record-raw {}: {e}", self.file.display()))
    }

    /// Writes what is queued and closes the file; the frames written.
    pub fn finish(mut self) -> Result<u64, String> {
        self.to_writer = None;
        self.join()
    }
}

impl Drop for RawRecorder {
    fn drop(&mut self) {
        // What is queued is written and the file closed whole.
        self.to_writer = None;
        if self.writer.is_some() {
            match self.join() {
                Ok(frames) => eprintln!(
                    "pcs acquire: --record-raw {}: {frames} frames written ({} dropped: the disk \
                     was behind)",
                    self.file.display(),
                    self.dropped
                ),
                Err(e) => eprintln!("pcs acquire: {e}"),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use pcs_kinect2_decode::synthetic::{
        synthetic_camera_params, synthetic_packet, synthetic_tables,
    };

    use pcs_kinect2_decode::{ColourDecoder, Decoder, DepthIrFrame, Registration};

    use super::convert::PIXELS;
    use super::*;

    #[test]
    fn parameters_keep_libfreenect2s_field_order() {
        let camera = synthetic_camera(1, 3);
        let (ir, c) = synthetic_camera_params(3);
        assert_eq!(ir_params(&camera.ir_params), ir);
        assert_eq!(colour_params(&camera.colour_params), c);
        assert_eq!(camera.ir_params[..4], [ir.fx, ir.fy, ir.cx, ir.cy]);
        assert_eq!(camera.colour_params[4..6], [c.shift_d, c.shift_m]);
        assert_eq!(camera.colour_params[25], c.my_x0y0);
    }

    #[test]
    fn a_raw_frame_decodes_to_the_decoders_depth_registered_and_unmirrored() {
        let camera = synthetic_camera(1, 7);
        let mut decoder = RawDecoder::new(&camera, DecodeThreads::One).unwrap();
        let tables = synthetic_tables(7);
        let packet = synthetic_packet(&tables, 11);
        let jpeg = std::fs::read(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/fixtures/colour-1920x1080.jpg"
        ))
        .unwrap();
        let mut depth = vec![0u16; PIXELS];
        let mut colour = vec![Rgb8::new(1, 2, 3); PIXELS];
        decoder
            .decode(&packet, &jpeg, &mut depth, &mut colour)
            .unwrap();

        // The same steps by hand: decoder, registration, un-mirroring.
        let device = DeviceTables::new(
            &tables.p0_response,
            &tables.x_table,
            &tables.z_table,
            &tables.lut,
        )
        .unwrap();
        let mut alone = Decoder::new(&device, Config::default());
        let mut decoded = DepthIrFrame::default();
        alone.decode(&packet, &mut decoded).unwrap();
        assert_eq!(decoder.decoded_depth_mm(), &decoded.depth_mm[..]);
        let (ir, c) = synthetic_camera_params(7);
        let image = ColourDecoder::new().decode(&jpeg).unwrap().clone();
        let mut undistorted = vec![0.0; PIXELS];
        let mut registered = vec![[0u8; 4]; PIXELS];
        Registration::new(&ir, &c)
            .apply(&image, &decoded.depth_mm, &mut undistorted, &mut registered)
            .unwrap();
        let mut expected = vec![0u16; PIXELS];
        convert::depth_from_float(&undistorted, &mut expected).unwrap();
        assert_eq!(depth, expected);
        let readings = depth.iter().filter(|&&d| d > 0).count();
        assert!(readings > PIXELS / 2, "{readings} readings");
        // Coloured where registration found a colour pixel, and only the
        // fixture's tile colours (blue 230 − 7·tile ≥ 13, never 0).
        let coloured = colour.iter().filter(|c| c.b > 0).count();
        assert!(coloured > PIXELS / 4, "{coloured} coloured pixels");
        for row in 0..convert::HEIGHT {
            for u in 0..convert::WIDTH {
                let mirrored = row * convert::WIDTH + convert::WIDTH - 1 - u;
                let [b, g, r, _] = registered[mirrored];
                assert_eq!(colour[row * convert::WIDTH + u], Rgb8::new(r, g, b));
            }
        }

        // Without a JPEG: the same depth, no colour.
        decoder
            .decode(&packet, &[], &mut depth, &mut colour)
            .unwrap();
        assert_eq!(depth, expected);
        assert!(colour.iter().all(|&c| c == Rgb8::new(0, 0, 0)));
    }

    #[test]
    fn bad_parts_are_errors_naming_them() {
        let mut camera = synthetic_camera(1, 1);
        camera.lut.pop();
        let e = RawDecoder::new(&camera, DecodeThreads::One).err().unwrap();
        assert_eq!(e, "device tables: lookup table: 2047 entries, need 2048");
        let mut camera = synthetic_camera(1, 1);
        camera.ir_params[0] = 0.0;
        let e = RawDecoder::new(&camera, DecodeThreads::One).err().unwrap();
        assert!(e.contains("unusable IR intrinsics (fx 0"), "{e}");
        let mut decoder = RawDecoder::new(&synthetic_camera(1, 1), DecodeThreads::One).unwrap();
        let (mut depth, mut colour) = (vec![0; PIXELS], vec![Rgb8::new(0, 0, 0); PIXELS]);
        let packet = synthetic_packet(&synthetic_tables(1), 1);
        let e = decoder
            .decode(&packet[..1000], &[], &mut depth, &mut colour)
            .unwrap_err();
        assert!(
            e.to_string().starts_with("raw depth packet: 1000 bytes"),
            "{e}"
        );
        let e = decoder
            .decode(&packet, b"not a jpeg", &mut depth, &mut colour)
            .unwrap_err();
        assert!(e.to_string().contains("colour JPEG (10 bytes)"), "{e}");
    }

    #[test]
    fn the_recorder_writes_every_frame_it_keeps_up_with_and_closes_whole() {
        let dir = std::env::temp_dir().join(format!("pcs-record-raw-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("rec.pcsraw");
        let camera = synthetic_camera(4, 2);
        let packet = synthetic_packet(&synthetic_tables(2), 0);
        let mut recorder = RawRecorder::create(&path, &camera, false).unwrap();
        let mut sent = 0u64;
        for i in 0..5u64 {
            let info = RawFrameInfo {
                seq: i,
                ..RawFrameInfo::default()
            };
            recorder.record(&info, &packet, b"jpeg bytes").unwrap();
            sent += 1;
            // Paced as a camera is, so none is dropped.
            std::thread::sleep(std::time::Duration::from_millis(30));
        }
        assert_eq!(recorder.dropped(), 0);
        assert_eq!(recorder.finish().unwrap(), sent);
        let mut reader = pcs_formats::kinect2_raw::RawRecordingReader::open(&path).unwrap();
        assert_eq!(reader.header(), &camera);
        let mut seqs = Vec::new();
        while let Some(f) = reader.next_frame().unwrap() {
            assert_eq!(f.depth_packet, packet);
            assert_eq!(f.jpeg, b"jpeg bytes");
            seqs.push(f.info.seq);
        }
        assert_eq!(seqs, [0, 1, 2, 3, 4]);
        let e = RawRecorder::create(&path, &camera, false).err().unwrap();
        assert!(e.contains("rec.pcsraw") && e.contains("create"), "{e}");
        // A reopened camera records to the next free name.
        assert_eq!(free_name(&path), dir.join("rec.2.pcsraw"));
        std::fs::write(dir.join("rec.2.pcsraw"), "").unwrap();
        assert_eq!(free_name(&path), dir.join("rec.3.pcsraw"));
        assert_eq!(free_name(&dir.join("new.pcsraw")), dir.join("new.pcsraw"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
