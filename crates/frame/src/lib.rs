//! The frame contract of pcs: everything that crosses a process boundary
//! inside one camera's pipeline.
//!
//! - [`DepthFrame`] and [`FieldCloud`], the fixed-capacity `#[repr(C)]` values
//!   that stages exchange through iceoryx2 shared memory, with their
//!   [`FrameHeader`] and per-stage [`StageTimes`];
//! - the service names of every hop ([`service`]) and the plumbing that loans,
//!   sends, wakes and counts drops ([`channel`]), and the cleanup after
//!   killed stages that iceoryx2 0.10 misses ([`cleanup`]);
//! - how a stage's options are written back out as its command line
//!   ([`command_line`]);
//! - the receive loop every stage runs ([`stage`]) and its status lines
//!   ([`status`]).
//!
//! The calibration, crop box and other plain geometry are `pcs-geometry`,
//! which links no shared memory; the frame types hold its values.
//!
//! What it is not: it holds no processing (that is the stages' job) and
//! nothing of the network protocol (that is `pcs-wire`, shared with clients,
//! which never see this crate).

// Zero-copy loans: a stage writes straight into an uninitialised iceoryx2
// sample, which takes `unsafe` (two blocks, each with its SAFETY argument).
// This is the only module of pcs allowed it; the workspace denies it
// everywhere else.
#[allow(unsafe_code)]
pub mod channel;
pub mod cleanup;
pub mod command_line;
mod frames;
pub mod service;
pub mod stage;
pub mod status;

pub use frames::{
    DepthFrame, FieldCloud, FrameHeader, PublishedRecord, Stage, StageStamp, StageTimes,
    TRUTH_CAPACITY, TruthRecord,
};
// The capacity of every frame is the largest image pcs accepts.
pub use pcs_geometry::{MAX_HEIGHT, MAX_PIXELS, MAX_WIDTH};
