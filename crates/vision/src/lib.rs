//! Shared vision for the league: robots and balls found in each merged
//! cloud of all cameras, followed from cloud to cloud, and written as the
//! league's own packets (SSL-Vision's `SSL_WrapperPacket` and the
//! tracker's `TrackerWrapperPacket`), so existing team software, the game
//! controller and autorefs can use pcs unchanged.
//!
//! It works on what [`pcs_client`] delivers and needs nothing else, so a
//! team can run it on its own PC next to the client. What it is not: a
//! receiver (that is `pcs-client`), a socket (the `pcs vision` command
//! sends the packets), or the messages' schema (that is `pcs-ssl`).
//!
//! `docs/VISION.md` describes the method, every field sent, the
//! configuration and the measured accuracy.

#![forbid(unsafe_code)]

pub mod config;
pub mod detect;
pub mod eval;
pub mod ssl;
pub mod track;

pub use config::{Colour, ConfigError, RobotNumber, VisionConfig};
pub use detect::{BallDetection, Detections, Perception, Posture, RobotDetection, Team};
pub use track::{BallTrack, RobotTrack, Tracker};
