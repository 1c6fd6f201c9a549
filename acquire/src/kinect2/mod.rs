//! The Kinect v2 source (`--source kinect2 [--serial S] [--pipeline
//! cpu|gl|cl|cuda|pcs] [--record-raw FILE] [--colour-exposure-ms MS]`): a
//! device read through libfreenect2, behind the `kinect2` feature, its
//! colour exposure the camera's own or fixed. Each frame is 512 × 424:
//! the undistorted depth in mm with the colour registered to it
//! (`Registration::apply`), un-mirrored. On libfreenect2's pipelines
//! (`cpu|gl|cl|cuda`) the library decodes and registers; on `--pipeline
//! pcs` it only does USB (its `DumpPacketPipeline`: raw depth packets,
//! colour JPEGs, the device tables) and pcs decodes ([`raw`], the same
//! code the replay of a raw recording runs), and `--record-raw` keeps the
//! raw data ([`raw::RawRecorder`]); the intrinsics are the device's own IR camera's
//! (`getIrCameraParams`), carried with every frame (`FrameHeader`'s
//! intrinsics, so `pcs record` stores them); the device's timestamp is
//! kept as `FrameHeader::device_ticks` (0.125 ms ticks) beside the host's
//! capture time.
//!
//! Parts: [`convert`], libfreenect2's buffers into a frame, and [`raw`],
//! raw packets into a frame, both plain Rust and built without the feature; `ffi` (with the feature), pcs's C++ shim
//! (`acquire/kinect2-shim/`, built by `build.rs`) and the only `unsafe`;
//! this module, the source on top of them. A device that stalls or is
//! unplugged (no frame for [`STALL`]) or that libfreenect2 reports failing
//! is `SourceError::Failed`, so acquire `--reconnect` reports the camera
//! offline and reopens it. What it is not: no IR stream or LED settings,
//! and of the colour camera's only its exposure (fixed, or the camera's
//! own); the geometry of depth is the transform stage's.

#[cfg(feature = "kinect2")]
mod colour_timing;
pub mod convert;
#[cfg(feature = "kinect2")]
mod ffi;
pub mod raw;

/// libfreenect2's colour processor and registration, to time pcs's against.
#[cfg(feature = "kinect2")]
pub use colour_timing::ColourTiming;

/// libfreenect2's CPU depth processor alone, to time pcs's decoder against.
#[cfg(feature = "kinect2")]
pub use ffi::CpuDepthTiming;

use std::time::Duration;

use crate::{AcquireArgs, Source};

/// No frame for this long is a stalled or unplugged device (30 fps
/// normally; libfreenect2 drops frames its pipeline cannot keep up with,
/// so a slow PC still delivers several a second).
pub const STALL: Duration = Duration::from_secs(1);

/// How long a newly started device may take for its first frame (a
/// Kinect v2 takes 1–2 s after its streams start; OpenCL builds its
/// kernels first).
pub const FIRST_FRAME_PATIENCE: Duration = Duration::from_secs(10);

/// The farthest depth asked of libfreenect2, in m (`Config::MaxDepth`).
pub const MAX_DEPTH_M: f32 = convert::MAX_DEPTH_MM as f32 / 1000.0;

/// The camera `--serial` names (or the first), on `--pipeline`.
pub fn open(args: &AcquireArgs) -> anyhow::Result<Box<dyn Source>> {
    args.source.check_built("--source kinect2")?;
    #[cfg(feature = "kinect2")]
    {
        let what = match &args.serial {
            Some(serial) => format!("--source kinect2 --serial {serial}"),
            None => "--source kinect2".to_owned(),
        };
        let record_path = args.record_raw.as_deref().map(raw::free_name);
        if let (Some(asked), Some(path)) = (&args.record_raw, &record_path)
            && asked != path
        {
            eprintln!(
                "pcs acquire: --record-raw {}: exists (kept); recording to {}",
                asked.display(),
                path.display()
            );
        }
        let record = record_path.as_deref().map(|path| device::RecordRaw {
            path,
            camera_id: args.camera,
        });
        let source = device::Kinect2Source::open(
            args.serial.as_deref(),
            args.pipeline,
            args.colour_exposure_ms,
            record,
            args.kinect2_decode_threads(),
        )
        .map_err(|e| anyhow::anyhow!("{what}: {e}"))?;
        Ok(Box::new(source))
    }
    #[cfg(not(feature = "kinect2"))]
    unreachable!("check_built refuses kinect2 without the feature")
}

/// The Kinect v2 cameras libfreenect2 sees, by serial. Their firmware is
/// not read: that needs libfreenect2's `openDevice`, which resets the
/// device's USB connection and would break a running `pcs up`'s stream
/// (acquire logs it when it opens the device).
#[cfg(feature = "kinect2")]
pub fn list_devices() -> anyhow::Result<Vec<crate::devices::DeviceInfo>> {
    let devices = ffi::list().map_err(|e| anyhow::anyhow!(e))?;
    Ok(devices
        .into_iter()
        .enumerate()
        .map(|(index, d)| crate::devices::DeviceInfo {
            index: index as u32,
            serial: d.serial,
            model: "Kinect v2".into(),
            firmware: None,
        })
        .collect())
}

#[cfg(feature = "kinect2")]
mod device {
    use std::time::Duration;

    use pcs_geometry::{Intrinsics, Rgb8};

    use pcs_formats::kinect2_raw::{RawFrameInfo, RawHeader};
    use pcs_kinect2_decode::DecodeThreads;

    use super::convert::{self, DeviceClock, PIXELS};
    use super::ffi::{self, Pipeline};
    use super::raw::{RawDecodeError, RawDecoder, RawRecorder};
    use super::{FIRST_FRAME_PATIENCE, MAX_DEPTH_M, STALL};
    use crate::{PipelineArg, Source, SourceError};

    /// `--record-raw`: where, and the camera id the file names.
    pub struct RecordRaw<'a> {
        pub path: &'a std::path::Path,
        pub camera_id: u16,
    }

    /// On `--pipeline pcs`: the raw frame in hand and pcs's decoders.
    struct PcsDecoding {
        decoder: RawDecoder,
        packet: Vec<u8>,
        jpeg: Vec<u8>,
        info: ffi::RawFrameStamps,
        recorder: Option<RawRecorder>,
        /// Frames whose JPEG did not decode (sent without colour).
        bad_jpegs: u64,
    }

    pub struct Kinect2Source {
        /// `None` once a read failed: a stalled device's USB interface
        /// stays claimed until it is closed, and acquire's reopen (while
        /// this source still exists) needs it.
        device: Option<ffi::Device>,
        serial: String,
        intrinsics: Intrinsics,
        /// The library's float depth and BGRX colour, before conversion.
        depth: Vec<f32>,
        bgrx: Vec<u32>,
        clock: DeviceClock,
        ticks: u64,
        /// `Some` on `--pipeline pcs`.
        pcs: Option<PcsDecoding>,
    }

    fn pipeline_of(arg: PipelineArg) -> Pipeline {
        match arg {
            PipelineArg::Cpu => Pipeline::Cpu,
            PipelineArg::Gl => Pipeline::Gl,
            PipelineArg::Cl => Pipeline::Cl,
            PipelineArg::Cuda => Pipeline::Cuda,
            PipelineArg::Pcs => Pipeline::Pcs,
        }
    }

    fn name(p: Pipeline) -> &'static str {
        match p {
            Pipeline::Cpu => "cpu",
            Pipeline::Gl => "gl",
            Pipeline::Cl => "cl",
            Pipeline::Cuda => "cuda",
            Pipeline::Pcs => "pcs",
        }
    }

    /// Without `--pipeline`: the pipelines built, fastest first. A GPU
    /// pipeline that does not work on this PC (no OpenCL device, no
    /// display for OpenGL) delivers nothing; the next is tried then.
    fn candidates(given: Option<PipelineArg>) -> Vec<Pipeline> {
        match given {
            Some(p) => vec![pipeline_of(p)],
            None => [Pipeline::Cuda, Pipeline::Cl, Pipeline::Gl, Pipeline::Cpu]
                .into_iter()
                .filter(|p| p.is_built())
                .collect(),
        }
    }

    impl Kinect2Source {
        pub fn open(
            serial: Option<&str>,
            pipeline: Option<PipelineArg>,
            colour_exposure_ms: Option<f32>,
            record: Option<RecordRaw>,
            decode_threads: DecodeThreads,
        ) -> Result<Kinect2Source, String> {
            if record.is_some() && pipeline != Some(PipelineArg::Pcs) {
                return Err(
                    "--record-raw: needs --pipeline pcs (only it hands out the raw packets)".into(),
                );
            }
            let mut failures = Vec::new();
            for p in candidates(pipeline) {
                match Kinect2Source::open_on(
                    serial,
                    p,
                    colour_exposure_ms,
                    record.as_ref(),
                    decode_threads,
                ) {
                    Ok(source) => {
                        if !failures.is_empty() {
                            eprintln!(
                                "pcs acquire: Kinect v2 {}: on the {} pipeline ({})",
                                source.serial,
                                name(p),
                                failures.join("; ")
                            );
                        }
                        return Ok(source);
                    }
                    // No device, or the one named missing: no pipeline helps.
                    Err((e, false)) => return Err(e),
                    Err((e, true)) => failures.push(format!("{}: {e}", name(p))),
                }
            }
            Err(failures.join("; "))
        }

        /// `Err((message, whether another pipeline might work))`.
        fn open_on(
            serial: Option<&str>,
            pipeline: Pipeline,
            colour_exposure_ms: Option<f32>,
            record: Option<&RecordRaw>,
            decode_threads: DecodeThreads,
        ) -> Result<Kinect2Source, (String, bool)> {
            let device = ffi::Device::open(serial, pipeline, MAX_DEPTH_M, colour_exposure_ms)
                .map_err(|e| (e, false))?;
            let (described, ir) = device.describe();
            let intrinsics =
                convert::intrinsics(ir.fx, ir.fy, ir.cx, ir.cy).map_err(|e| (e, false))?;
            let pcs = if pipeline == Pipeline::Pcs {
                let camera = camera_of(&device, &described, record.map_or(0, |r| r.camera_id))
                    .map_err(|e| (e, false))?;
                let decoder = RawDecoder::new(&camera, decode_threads).map_err(|e| (e, false))?;
                let recorder = record
                    .map(|r| RawRecorder::create(r.path, &camera, false))
                    .transpose()
                    .map_err(|e| (e, false))?;
                Some(PcsDecoding {
                    decoder,
                    packet: vec![0; ffi::DEPTH_PACKET_BYTES],
                    jpeg: Vec::with_capacity(ffi::JPEG_CAPACITY),
                    info: ffi::RawFrameStamps::default(),
                    recorder,
                    bad_jpegs: 0,
                })
            } else {
                None
            };
            let mut source = Kinect2Source {
                device: Some(device),
                serial: described.serial,
                intrinsics,
                depth: vec![0.0; PIXELS],
                bgrx: vec![0; PIXELS],
                clock: DeviceClock::default(),
                ticks: 0,
                pcs,
            };
            // A device that opens but sends nothing is not open. The frame
            // is dropped: handed out later, its capture time would be late.
            source.wait(FIRST_FRAME_PATIENCE).map_err(|e| {
                (
                    format!(
                        "{e} (no first frame within {} s on the {} pipeline)",
                        FIRST_FRAME_PATIENCE.as_secs(),
                        name(pipeline)
                    ),
                    true,
                )
            })?;
            eprintln!(
                "pcs acquire: Kinect v2 {} (firmware {}) on the {} pipeline, fx {:.3} fy {:.3} cx {:.3} cy {:.3}",
                source.serial,
                described.firmware,
                name(pipeline),
                intrinsics.fx,
                intrinsics.fy,
                intrinsics.cx,
                intrinsics.cy
            );
            Ok(source)
        }

        /// The next frame into the library-side buffers.
        fn wait(&mut self, patience: Duration) -> Result<(), String> {
            let Some(device) = self.device.as_mut() else {
                return Err(format!(
                    "the Kinect v2 {} was closed after a failure",
                    self.serial
                ));
            };
            let got = match self.pcs.as_mut() {
                Some(pcs) => match device.read_raw(patience, &mut pcs.packet, &mut pcs.jpeg)? {
                    ffi::ReadRaw::Frame(info) => {
                        pcs.info = info;
                        Some(info.depth_timestamp)
                    }
                    ffi::ReadRaw::Timeout => None,
                },
                None => match device.read(patience, &mut self.depth, &mut self.bgrx)? {
                    ffi::Read::Frame { device_timestamp } => Some(device_timestamp),
                    ffi::Read::Timeout => None,
                },
            };
            match got {
                Some(device_timestamp) => {
                    self.ticks = self.clock.extend(device_timestamp);
                    Ok(())
                }
                None => {
                    let said = ffi::last_log();
                    Err(format!(
                        "the Kinect v2 {} sent no frame for {:.1} s (stalled or unplugged){}",
                        self.serial,
                        patience.as_secs_f64(),
                        if said.is_empty() {
                            String::new()
                        } else {
                            format!("; libfreenect2 last said: {said}")
                        }
                    ))
                }
            }
        }
    }

    impl Source for Kinect2Source {
        fn intrinsics(&self) -> Intrinsics {
            self.intrinsics
        }

        fn frame_interval(&self) -> Option<Duration> {
            None
        }

        fn device_ticks(&self) -> u64 {
            self.ticks
        }

        fn read_frame(
            &mut self,
            index: u64,
            depth_mm: &mut [u16],
            colour: &mut [Rgb8],
        ) -> Result<(), SourceError> {
            if let Err(e) = self.wait(STALL) {
                // Closed at once (stopped and closed by the shim), so the
                // reopen finds the device free.
                self.device = None;
                return Err(SourceError::Failed(e));
            }
            if let Some(pcs) = self.pcs.as_mut() {
                return pcs.frame(&self.serial, index, depth_mm, colour);
            }
            convert::depth_from_float(&self.depth, depth_mm)
                .and_then(|()| convert::colour_from_bgrx(&self.bgrx, colour))
                .map_err(|e| SourceError::Failed(e.to_string()))
        }
    }

    /// The camera as a raw recording's header describes it: the device's
    /// tables and parameters, its serial and firmware.
    fn camera_of(
        device: &ffi::Device,
        described: &ffi::Described,
        camera_id: u16,
    ) -> Result<RawHeader, String> {
        let tables = device.raw_tables()?;
        let params = device.camera_params();
        Ok(RawHeader {
            camera_id,
            ir_params: params.ir,
            colour_params: params.colour,
            p0_response: tables.p0_response,
            x_table: tables.x_table,
            z_table: tables.z_table,
            lut: tables.lut,
            serial: described.serial.clone(),
            firmware: described.firmware.clone(),
            description: format!(
                "Kinect v2 {} (firmware {}), camera {camera_id}, recorded by pcs {} at {} ns",
                described.serial,
                described.firmware,
                env!("CARGO_PKG_VERSION"),
                pcs_metrics::now_ns()
            ),
        })
    }

    impl PcsDecoding {
        /// The raw frame in hand: recorded (`--record-raw`), then decoded.
        fn frame(
            &mut self,
            serial: &str,
            index: u64,
            depth_mm: &mut [u16],
            colour: &mut [Rgb8],
        ) -> Result<(), SourceError> {
            if let Some(recorder) = self.recorder.as_mut() {
                let i = self.info;
                let info = RawFrameInfo {
                    // The stage numbers a device's frames by index.
                    seq: index,
                    capture_time_ns: pcs_metrics::now_ns(),
                    depth_timestamp: i.depth_timestamp,
                    depth_sequence: i.depth_sequence,
                    colour_timestamp: i.colour_timestamp,
                    colour_sequence: i.colour_sequence,
                    exposure: i.exposure,
                    gain: i.gain,
                    gamma: i.gamma,
                };
                if let Err(e) = recorder.record(&info, &self.packet, &self.jpeg) {
                    // The camera goes on; what was recorded stays whole.
                    eprintln!("pcs acquire: Kinect v2 {serial}: {e}");
                    self.recorder = None;
                }
            }
            let failed = |e| SourceError::Failed(format!("Kinect v2 {serial}: {e}"));
            match self
                .decoder
                .decode(&self.packet, &self.jpeg, depth_mm, colour)
            {
                // A JPEG damaged on USB costs the frame its colour, not the
                // camera a reopen.
                Err(RawDecodeError::Colour(e)) => {
                    self.bad_jpegs += 1;
                    if self.bad_jpegs.is_power_of_two() {
                        eprintln!(
                            "pcs acquire: Kinect v2 {serial}: {e}; frame sent without colour \
                             ({} such frames so far)",
                            self.bad_jpegs
                        );
                    }
                    self.decoder
                        .decode(&self.packet, &[], depth_mm, colour)
                        .map_err(failed)
                }
                other => other.map_err(failed),
            }
        }
    }

    #[cfg(test)]
    mod tests {
        use super::*;

        #[test]
        fn without_pipeline_the_built_ones_are_tried_fastest_first_ending_on_cpu() {
            let all = candidates(None);
            assert_eq!(all.last(), Some(&Pipeline::Cpu));
            assert!(all.iter().all(|p| p.is_built()), "{all:?}");
            let order = [Pipeline::Cuda, Pipeline::Cl, Pipeline::Gl, Pipeline::Cpu];
            let rank = |p: &Pipeline| order.iter().position(|o| o == p).unwrap();
            assert!(all.windows(2).all(|w| rank(&w[0]) < rank(&w[1])), "{all:?}");
            // Given, it is the only one, built or not (the shim refuses it
            // naming the pipelines built).
            assert_eq!(candidates(Some(PipelineArg::Cuda)), [Pipeline::Cuda]);
            assert_eq!(candidates(Some(PipelineArg::Cpu)), [Pipeline::Cpu]);
        }
    }
}
