//! A camera's depth frames as MCAP (`pcs record --format mcap`, `pcs export
//! --recording X.pcsrec --out X.mcap`): per frame a `foxglove.RawImage`
//! depth (`16UC1`, mm) on `/pcs/camera<ID>/depth` and colour (`rgb8`) on
//! `/pcs/camera<ID>/colour`, log time the capture time; once, before the
//! first frame, the camera's `foxglove.CameraCalibration` on
//! `/pcs/camera<ID>/camera_info` (when the intrinsics are known) and its
//! `foxglove.FrameTransform` field → `camera<ID>` on `/tf` (when the pose
//! is). `pcs acquire --source mcap --depth-topic /pcs/camera<ID>/depth
//! --colour-topic /pcs/camera<ID>/colour` plays it back.

use pcs_formats::foxglove::ImageLayout;
use pcs_formats::mcap::{McapError, McapWriter};
use pcs_geometry::CalibrationFile;

/// One depth frame with its registered colour, row-major.
pub struct DepthImage<'a> {
    pub time_ns: u64,
    pub width: u16,
    pub height: u16,
    pub depth_mm: &'a [u16],
    pub colour: &'a [[u8; 3]],
}

/// Writes one camera's frames.
pub struct CameraMcap {
    pub writer: McapWriter,
    camera: u16,
    frame_id: String,
    started: bool,
    frames: u64,
    bytes: Vec<u8>,
}

impl CameraMcap {
    pub fn new(writer: McapWriter, camera: u16) -> CameraMcap {
        CameraMcap {
            writer,
            camera,
            frame_id: format!("camera{camera}"),
            started: false,
            frames: 0,
            bytes: Vec::new(),
        }
    }

    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Appends one frame; the first also writes the calibration and pose
    /// (intrinsics: `intrinsics` [fx, fy, cx, cy], or `calibration`'s).
    pub fn append(
        &mut self,
        frame: &DepthImage,
        intrinsics: Option<[f64; 4]>,
        calibration: Option<&CalibrationFile>,
    ) -> Result<(), McapError> {
        let DepthImage {
            time_ns,
            width,
            height,
            depth_mm,
            colour,
        } = *frame;
        let (w, h) = (u32::from(width), u32::from(height));
        let id = self.camera;
        if !self.started {
            self.started = true;
            let k = intrinsics.or(calibration.map(|c| {
                let k = c.intrinsics;
                [k.fx, k.fy, k.cx, k.cy]
            }));
            if let Some(k) = k {
                self.writer.camera_calibration(
                    &format!("/pcs/camera{id}/camera_info"),
                    &self.frame_id,
                    time_ns,
                    w,
                    h,
                    k,
                )?;
            }
            if let Some(pose) = calibration.and_then(|c| c.pose().ok()) {
                let iso = pose.field_from_camera;
                let t = iso.translation.vector / 1000.0;
                let q = iso.rotation;
                self.writer.frame_transform(
                    "/tf",
                    time_ns,
                    "field",
                    &self.frame_id,
                    [t.x, t.y, t.z],
                    [q.i, q.j, q.k, q.w],
                )?;
            }
        }
        self.bytes.clear();
        self.bytes
            .extend(depth_mm.iter().flat_map(|d| d.to_le_bytes()));
        self.writer.raw_image(
            &format!("/pcs/camera{id}/depth"),
            &self.frame_id,
            time_ns,
            ImageLayout {
                width: w,
                height: h,
                encoding: "16UC1",
                step: w * 2,
            },
            &self.bytes,
        )?;
        self.bytes.clear();
        self.bytes.extend(colour.iter().flatten());
        self.writer.raw_image(
            &format!("/pcs/camera{id}/colour"),
            &self.frame_id,
            time_ns,
            ImageLayout {
                width: w,
                height: h,
                encoding: "rgb8",
                step: w * 3,
            },
            &self.bytes,
        )?;
        self.frames += 1;
        Ok(())
    }
}
