//! The Kinect v1 source (`--source kinect1 [--index N]`): a device read
//! through libfreenect 0.5, behind the `kinect1` feature. Each frame is
//! 640 × 480: depth in mm registered to the colour camera (libfreenect's
//! `FREENECT_DEPTH_REGISTERED`) with the colour of the latest RGB frame
//! (the two streams are not synchronised by the device), and the device's
//! 32-bit frame timestamp kept as `FrameHeader::device_ticks`.
//!
//! Parts: [`convert`], libfreenect's buffers into a frame, plain Rust and
//! built without the feature; `ffi` (with the feature), the C functions,
//! loaded at run time (its module doc says why), and the only `unsafe`;
//! this module, the source on top of them. Under fakenect (libfreenect's
//! replay library, no registration) depth comes raw and is converted by
//! [`convert::RawToMm`], and the intrinsics are [`DEFAULT_INTRINSICS`].
//!
//! A device that is unplugged (libfreenect reports an error) or stalls
//! (no depth frame for [`STALL`]) is `SourceError::Failed`, so acquire
//! `--reconnect` reports the camera offline and reopens it. What it is not:
//! no tilt motor, LED or audio; the geometry of depth is the transform
//! stage's.

pub mod convert;
#[cfg(feature = "kinect1")]
mod ffi;

use std::time::Duration;

use pcs_geometry::Intrinsics;

use crate::{AcquireArgs, Source};

/// The intrinsics of registered depth (the colour camera's) when the
/// library cannot say (fakenect): the usual Kinect v1 colour camera at
/// 640 × 480, as ROS and most datasets take it.
pub const DEFAULT_INTRINSICS: Intrinsics = Intrinsics {
    width: convert::WIDTH as u32,
    height: convert::HEIGHT as u32,
    fx: 525.0,
    fy: 525.0,
    cx: 319.5,
    cy: 239.5,
};

/// No depth frame for this long is a stalled device (30 fps normally).
pub const STALL: Duration = Duration::from_secs(1);

/// How long a newly opened device may take for its first frame (a Kinect
/// v1 takes about a second after its streams start).
pub const FIRST_FRAME_PATIENCE: Duration = Duration::from_secs(5);

/// The camera `--index` names (default 0), streaming.
pub fn open(args: &AcquireArgs) -> anyhow::Result<Box<dyn Source>> {
    #[cfg(feature = "kinect1")]
    {
        let index = args.index.unwrap_or(0);
        let source = device::Kinect1Source::open(index)
            .map_err(|e| anyhow::anyhow!("--source kinect1 --index {index}: {e}"))?;
        Ok(Box::new(source))
    }
    #[cfg(not(feature = "kinect1"))]
    Err(args.source.not_built("--source kinect1"))
}

/// The Kinect v1 cameras libfreenect sees.
#[cfg(feature = "kinect1")]
pub fn list_devices() -> anyhow::Result<Vec<crate::devices::DeviceInfo>> {
    let devices = ffi::list().map_err(|e| anyhow::anyhow!(e))?;
    Ok(devices
        .into_iter()
        .map(|(index, serial)| crate::devices::DeviceInfo {
            index,
            serial: serial.unwrap_or_else(|| "unknown (the library does not tell)".into()),
            model: "Kinect v1".into(),
            firmware: None,
        })
        .collect())
}

#[cfg(feature = "kinect1")]
mod device {
    use std::time::{Duration, Instant};

    use pcs_geometry::{Intrinsics, Rgb8};

    use super::convert::{self, RawToMm};
    use super::ffi::{self, DepthFormat};
    use super::{DEFAULT_INTRINSICS, FIRST_FRAME_PATIENCE, STALL};
    use crate::{Source, SourceError};

    /// One events call waits at most this long, so a stall is seen.
    const EVENTS_TIMEOUT: Duration = Duration::from_millis(100);

    pub struct Kinect1Source {
        /// `None` once a read failed: closed at once, so acquire's reopen
        /// finds the camera free (its old context no longer claims it).
        device: Option<ffi::Device>,
        intrinsics: Intrinsics,
        /// Raw depth's conversion (fakenect); `None`: registered mm.
        raw: Option<RawToMm>,
        /// The depth frame last handed on (`Frames::depth_count`).
        last_depth: u64,
        ticks: u64,
    }

    impl Kinect1Source {
        pub fn open(index: u32) -> Result<Kinect1Source, String> {
            let mut device = ffi::Device::open(index)?;
            let intrinsics = registered_intrinsics(&device).unwrap_or(DEFAULT_INTRINSICS);
            let raw = (device.depth_format == DepthFormat::Raw11).then(RawToMm::new);
            // A device that opens but sends nothing is not open.
            wait_for_frames(&mut device, 0, FIRST_FRAME_PATIENCE).map_err(|e| {
                format!(
                    "{e} (no first frame within {} s)",
                    FIRST_FRAME_PATIENCE.as_secs()
                )
            })?;
            Ok(Kinect1Source {
                device: Some(device),
                intrinsics,
                raw,
                last_depth: 0,
                ticks: 0,
            })
        }
    }

    /// Processes events until a depth frame newer than `after` and some
    /// RGB frame have come, or `patience` passes without one.
    fn wait_for_frames(
        device: &mut ffi::Device,
        after: u64,
        patience: Duration,
    ) -> Result<(), String> {
        let deadline = Instant::now() + patience;
        loop {
            let ready = ffi::with_frames(|f| f.depth_count > after && f.rgb_count > 0);
            if ready {
                return Ok(());
            }
            if Instant::now() >= deadline {
                return Err(format!(
                    "the Kinect v1 sent no frame for {:.1} s (stalled or unplugged)",
                    patience.as_secs_f64()
                ));
            }
            device.process_events(EVENTS_TIMEOUT)?;
        }
    }

    /// The pinhole libfreenect's own `freenect_camera_to_world` describes
    /// for registered depth: four corners at 1 m give scale and centre.
    fn registered_intrinsics(device: &ffi::Device) -> Option<Intrinsics> {
        let z = 1000;
        let (w, h) = (convert::WIDTH as i32, convert::HEIGHT as i32);
        let (x0, y0) = device.camera_to_world(0, 0, z)?;
        let (x1, y1) = device.camera_to_world(w, h, z)?;
        let (sx, sy) = ((x1 - x0) / f64::from(w), (y1 - y0) / f64::from(h));
        if !(sx > 0.0 && sy > 0.0) {
            return None;
        }
        Some(Intrinsics {
            width: w as u32,
            height: h as u32,
            fx: f64::from(z) / sx,
            fy: f64::from(z) / sy,
            cx: -x0 / sx,
            cy: -y0 / sy,
        })
    }

    impl Source for Kinect1Source {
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
            _index: u64,
            depth_mm: &mut [u16],
            colour: &mut [Rgb8],
        ) -> Result<(), SourceError> {
            let Some(device) = self.device.as_mut() else {
                return Err(SourceError::Failed(
                    "the Kinect v1 was closed after an error".into(),
                ));
            };
            if let Err(e) = wait_for_frames(device, self.last_depth, STALL) {
                self.device = None;
                return Err(SourceError::Failed(e));
            }
            ffi::with_frames(|f| {
                match &self.raw {
                    Some(table) => convert::depth_from_raw(&f.depth, table, depth_mm),
                    None => convert::depth_from_registered(&f.depth, depth_mm),
                }
                .and_then(|()| convert::colour_from_rgb(&f.rgb, colour))
                .map_err(|e| SourceError::Failed(e.to_string()))?;
                self.last_depth = f.depth_count;
                self.ticks = u64::from(f.depth_ticks);
                Ok(())
            })
        }
    }
}
