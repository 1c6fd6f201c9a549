//! The values that live in shared memory.
//!
//! Every type here is `#[repr(C)]`, [`bytemuck::Pod`] (every bit pattern is a
//! valid value, which is what lets a stage write a loaned sample in place
//! without first initialising megabytes of it) and `ZeroCopySend`.

use bytemuck::{Pod, Zeroable};
use iceoryx2::prelude::ZeroCopySend;
use pcs_geometry::{Intrinsics, MAX_PIXELS, Rgb8};

/// The stages of a camera's pipeline, in order. Serialised by
/// [`name`](Stage::name), as status lines carry it.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum Stage {
    Acquire,
    Transform,
    Filter,
    Publish,
}

impl Stage {
    pub const ALL: [Stage; 4] = [
        Stage::Acquire,
        Stage::Transform,
        Stage::Filter,
        Stage::Publish,
    ];

    pub const fn name(self) -> &'static str {
        match self {
            Stage::Acquire => "acquire",
            Stage::Transform => "transform",
            Stage::Filter => "filter",
            Stage::Publish => "publish",
        }
    }

    pub fn from_name(name: &str) -> Option<Stage> {
        Stage::ALL.into_iter().find(|s| s.name() == name)
    }
}

impl std::fmt::Display for Stage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// When one stage took a frame in and when it handed it on (realtime clock,
/// ns since the Unix epoch; 0 = not yet).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable, ZeroCopySend)]
pub struct StageStamp {
    pub received_ns: u64,
    pub done_ns: u64,
}

/// The timestamp record every frame carries so each hop can be measured.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable, ZeroCopySend)]
pub struct StageTimes {
    pub acquired: StageStamp,
    pub transformed: StageStamp,
    pub filtered: StageStamp,
    pub published: StageStamp,
}

impl StageTimes {
    pub fn stamp(&self, stage: Stage) -> &StageStamp {
        match stage {
            Stage::Acquire => &self.acquired,
            Stage::Transform => &self.transformed,
            Stage::Filter => &self.filtered,
            Stage::Publish => &self.published,
        }
    }

    pub fn stamp_mut(&mut self, stage: Stage) -> &mut StageStamp {
        match stage {
            Stage::Acquire => &mut self.acquired,
            Stage::Transform => &mut self.transformed,
            Stage::Filter => &mut self.filtered,
            Stage::Publish => &mut self.published,
        }
    }
}

/// What every frame says about itself, whatever stage it is at.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable, ZeroCopySend)]
pub struct FrameHeader {
    pub camera_id: u16,
    /// Image size in pixels of the depth frame this came from.
    pub width: u16,
    pub height: u16,
    pub _reserved: u16,
    /// Per camera, +1 per captured frame; kept through every stage.
    pub seq: u64,
    /// Realtime clock at capture, ns since the Unix epoch.
    pub capture_time_ns: u64,
    /// The device's own clock at capture, in its own ticks (a Kinect v1's
    /// 32-bit frame timestamp), kept beside the host's time so a device's
    /// frame spacing can be checked; 0 = the source has no clock of its
    /// own. Not comparable between cameras.
    pub device_ticks: u64,
    /// The pinhole of the source's frames, `fx fy cx cy` in pixels as
    /// `f64` bit patterns ([`FrameHeader::intrinsics`]); all 0 = not
    /// known. Set by acquire from its source (a Kinect v2's factory
    /// values, a calibration's, the simulator's), so a tap on the depth
    /// hop (`pcs record`, `pcs calibrate --live`) has a device's own.
    pub intrinsics_f64_bits: [u64; 4],
    /// How many samples the publisher of this hop had sent before this one:
    /// a gap at the receiver is the number of frames dropped on this hop.
    pub hop_index: u64,
    pub times: StageTimes,
}

impl FrameHeader {
    pub fn pixels(&self) -> usize {
        usize::from(self.width) * usize::from(self.height)
    }

    /// The frame's intrinsics (its width and height, the source's
    /// `fx fy cx cy`), if the source gave them.
    pub fn intrinsics(&self) -> Option<Intrinsics> {
        if self.intrinsics_f64_bits == [0; 4] {
            return None;
        }
        let [fx, fy, cx, cy] = self.intrinsics_f64_bits.map(f64::from_bits);
        Some(Intrinsics {
            width: u32::from(self.width),
            height: u32::from(self.height),
            fx,
            fy,
            cx,
            cy,
        })
    }

    /// Carries `k`'s `fx fy cx cy` (`None`: not known).
    pub fn set_intrinsics(&mut self, k: Option<&Intrinsics>) {
        self.intrinsics_f64_bits = k.map_or([0; 4], |k| [k.fx, k.fy, k.cx, k.cy].map(f64::to_bits));
    }
}

/// A depth image with the registered colour of every pixel, row-major,
/// `width × height` of the arrays in use.
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
pub struct DepthFrame {
    pub header: FrameHeader,
    /// Depth along the optical axis in millimetres; 0 = no reading.
    pub depth_mm: [u16; MAX_PIXELS],
    pub colour: [Rgb8; MAX_PIXELS],
}

// SAFETY: `DepthFrame` is `#[repr(C)]` and `Pod`: plain integers and
// `Rgb8` (three `u8`, `#[repr(C)]`), no pointers or references, so the same
// bytes mean the same value in every process that maps them. The derive
// cannot be used because `Rgb8` lives in `pcs-geometry`, which does not
// link iceoryx2; the type name is the one the derive gave.
#[allow(unsafe_code)]
unsafe impl ZeroCopySend for DepthFrame {
    unsafe fn type_name() -> &'static str {
        "pcs::DepthFrame/3"
    }
}

impl std::fmt::Debug for DepthFrame {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DepthFrame")
            .field("header", &self.header)
            .finish_non_exhaustive()
    }
}

impl DepthFrame {
    /// The depth and colour of the pixels in use.
    pub fn pixels(&self) -> (&[u16], &[Rgb8]) {
        let n = self.header.pixels().min(MAX_PIXELS);
        (&self.depth_mm[..n], &self.colour[..n])
    }

    pub fn pixels_mut(&mut self) -> (&mut [u16], &mut [Rgb8]) {
        let n = self.header.pixels().min(MAX_PIXELS);
        (&mut self.depth_mm[..n], &mut self.colour[..n])
    }

    /// A zeroed frame on the heap, for tests and in-process use; stages write
    /// loaned shared-memory samples instead.
    pub fn boxed_zeroed() -> Box<DepthFrame> {
        bytemuck::zeroed_box()
    }
}

/// Coloured points in field coordinates (origin at the field centre, z up,
/// x along the goal-to-goal line), structure of arrays so the per-point
/// loops vectorise. The first `len` entries of each array are used.
///
/// Points are already at the wire's resolution, 8 bytes each: the stages
/// are bound by memory traffic, not arithmetic, so bytes per point decide
/// their time.
/// - x and y: whole millimetres, nearest (±32.767 m).
/// - z: half millimetres, rounded *up* (`⌈2z⌉`, ±16.383 m), so the floor
///   test `z > 5 mm` is exact (`⌈2z⌉ > 10 ⟺ z > 5`) although floor points
///   are noise of a few millimetres around it; the wire's nearest millimetre
///   is `z_half_mm >> 1` (see [`FieldCloud::wire_z_mm`]). A height beyond
///   the limit saturates at ±32767 half millimetres.
/// - colour: RGB555 as on the wire ([`Rgb8::to_rgb555`]).
///
/// A point without a reading has x = y = z = [`FieldCloud::MISSING`].
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable, ZeroCopySend)]
#[type_name("pcs::FieldCloud/5")]
pub struct FieldCloud {
    pub header: FrameHeader,
    pub len: u32,
    pub _reserved: u32,
    pub x_mm: [i16; MAX_PIXELS],
    pub y_mm: [i16; MAX_PIXELS],
    pub z_half_mm: [i16; MAX_PIXELS],
    pub rgb555: [u16; MAX_PIXELS],
}

impl std::fmt::Debug for FieldCloud {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FieldCloud")
            .field("header", &self.header)
            .field("len", &self.len)
            .finish_non_exhaustive()
    }
}

impl FieldCloud {
    pub fn len(&self) -> usize {
        (self.len as usize).min(MAX_PIXELS)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// x, y and z of a point without a reading.
    pub const MISSING: i16 = i16::MIN;

    /// The largest height the field hop represents (mm).
    pub const Z_LIMIT_MM: f32 = pcs_geometry::HEIGHT_LIMIT_MM;

    /// A height in half millimetres as the wire's nearest millimetre:
    /// `⌈2z⌉ >> 1` is `z` rounded to the nearest millimetre (halves down).
    #[inline(always)]
    pub const fn wire_z_mm(z_half_mm: i16) -> i16 {
        z_half_mm >> 1
    }

    /// The point at `i` as (x, y, z) in mm and its RGB555 colour.
    pub fn point(&self, i: usize) -> ([f32; 3], u16) {
        (
            [
                f32::from(self.x_mm[i]),
                f32::from(self.y_mm[i]),
                f32::from(self.z_half_mm[i]) * 0.5,
            ],
            self.rgb555[i],
        )
    }

    pub fn boxed_zeroed() -> Box<FieldCloud> {
        bytemuck::zeroed_box()
    }
}

/// What `publish` reports after sending a frame: its header with every
/// stage's timestamps filled in. Small, so taps (the benchmark, `--fps 0`
/// flow control in acquire) can follow every frame.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable, ZeroCopySend)]
#[type_name("pcs::PublishedRecord/3")]
pub struct PublishedRecord {
    pub header: FrameHeader,
    pub points: u32,
    pub datagrams: u32,
}

/// Bytes of ground truth one [`TruthRecord`] carries.
pub const TRUTH_CAPACITY: usize = 16 * 1024;

/// What a source knows to be true about one frame (a simulator's objects
/// and calibration), as UTF-8 JSON, sent by `acquire` beside the frame so
/// recorders and tests can keep it with the frame it belongs to.
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable, ZeroCopySend)]
#[type_name("pcs::TruthRecord/3")]
pub struct TruthRecord {
    /// The header of the frame this is the truth of (same `seq`).
    pub header: FrameHeader,
    pub len: u32,
    pub _reserved: u32,
    pub json: [u8; TRUTH_CAPACITY],
}

impl std::fmt::Debug for TruthRecord {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TruthRecord")
            .field("header", &self.header)
            .field("len", &self.len)
            .finish_non_exhaustive()
    }
}

impl TruthRecord {
    /// The JSON text, if the record holds valid UTF-8.
    pub fn json(&self) -> Option<&str> {
        let n = (self.len as usize).min(TRUTH_CAPACITY);
        std::str::from_utf8(&self.json[..n]).ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_are_plain_data_with_the_expected_size() {
        // Stable layout: both ends of a hop must agree byte for byte.
        assert_eq!(std::mem::size_of::<FrameHeader>(), 8 + 32 + 32 + 64);
        assert_eq!(
            std::mem::size_of::<DepthFrame>(),
            std::mem::size_of::<FrameHeader>() + MAX_PIXELS * 5
        );
        assert_eq!(
            std::mem::size_of::<FieldCloud>(),
            std::mem::size_of::<FrameHeader>() + 8 + MAX_PIXELS * 8,
            "8 bytes per point, as on the wire"
        );
        let f = DepthFrame::boxed_zeroed();
        assert_eq!(f.pixels().0.len(), 0);
    }

    #[test]
    fn intrinsics_travel_in_the_header_exactly_or_not_at_all() {
        let mut h = FrameHeader {
            width: 512,
            height: 424,
            ..Default::default()
        };
        assert_eq!(h.intrinsics(), None);
        let k = Intrinsics {
            cx: 254.878_123_456_789,
            ..Intrinsics::KINECT_V2
        };
        h.set_intrinsics(Some(&k));
        assert_eq!(h.intrinsics(), Some(k));
        h.set_intrinsics(None);
        assert_eq!(h.intrinsics(), None);
    }
}
