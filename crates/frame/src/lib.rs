//! The frame contract of pcs: everything that crosses a process boundary
//! inside one camera's pipeline.
//!
//! - [`DepthFrame`] and [`FieldCloud`], the fixed-capacity `#[repr(C)]` values
//!   that stages exchange through iceoryx2 shared memory, with their
//!   [`FrameHeader`] and per-stage [`StageTimes`];
//! - the service names of every hop ([`service`]) and the plumbing that loans,
//!   sends, wakes and counts drops ([`channel`]);
//! - the files a stage reads: the per-camera calibration ([`calibration`]) and
//!   the filter settings ([`config`]).
//!
//! What it is not: it holds no processing (that is the stages' job) and
//! nothing of the network protocol (that is `pcs-wire`, shared with clients,
//! which never see this crate).

pub mod calibration;
// Zero-copy loans: a stage writes straight into an uninitialised iceoryx2
// sample, which takes `unsafe` (two blocks, each with its SAFETY argument).
// This is the only module of pcs allowed it; the workspace denies it
// everywhere else.
#[allow(unsafe_code)]
pub mod channel;
pub mod config;
mod frames;
pub mod service;
pub mod stage;
pub mod status;

pub use calibration::{CalibrationError, CalibrationFile, CameraPose, Intrinsics};
pub use config::{CropBox, DepthRange};
pub use frames::{
    DepthFrame, FieldCloud, FrameHeader, MAX_HEIGHT, MAX_PIXELS, MAX_WIDTH, PublishedRecord, Rgb8,
    Stage, StageStamp, StageTimes, TRUTH_CAPACITY, TruthRecord,
};
