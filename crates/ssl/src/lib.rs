//! The league's vision messages as pcs sends them: SSL-Vision's
//! `SSL_WrapperPacket` (detection and geometry) and the tracker's
//! `TrackerWrapperPacket`, the packets the game controller, autorefs,
//! ssl-vision-client and every team's software already receive.
//!
//! The messages are written for pcs from the field numbers the league
//! publishes (`proto/pcs_ssl.proto` is the same schema as a `.proto` file,
//! for other languages; a test decodes what this crate encodes with
//! Python's `protobuf` compiled from it). Only the messages and fields pcs
//! sends are here. Every `required` field is a plain value, so a packet
//! without one cannot be built: league consumers reject such packets.
//!
//! What it is not: detection or tracking (that is the perception crate),
//! and no sockets (the sender sets its multicast interface like
//! `pcs-publish` does).

#![forbid(unsafe_code)]

use std::net::Ipv4Addr;

pub use prost::Message;

/// SSL-Vision's default multicast group.
pub const VISION_GROUP: Ipv4Addr = Ipv4Addr::new(224, 5, 23, 2);
/// SSL-Vision's default port for `SSL_WrapperPacket`s.
pub const VISION_PORT: u16 = 10006;
/// The tracker's default port for `TrackerWrapperPacket`s (same group).
pub const TRACKER_PORT: u16 = 10010;
/// How often SSL-Vision re-sends the geometry.
pub const GEOMETRY_INTERVAL_S: f64 = 3.0;

/// `SSL_WrapperPacket`.
#[derive(Clone, PartialEq, Message)]
pub struct WrapperPacket {
    #[prost(message, optional, tag = "1")]
    pub detection: Option<DetectionFrame>,
    #[prost(message, optional, tag = "2")]
    pub geometry: Option<GeometryData>,
    #[prost(enumeration = "Source", optional, tag = "3")]
    pub source: Option<i32>,
}

/// `SSL_Source`: who made a wrapper packet.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, prost::Enumeration)]
#[repr(i32)]
pub enum Source {
    Unknown = 0,
    Other = 1,
    SslVision = 2,
    VisionProcessor = 3,
    Grsim = 4,
    ErforceSim = 5,
}

/// `SSL_DetectionFrame`: times in seconds since the Unix epoch.
#[derive(Clone, PartialEq, Message)]
pub struct DetectionFrame {
    #[prost(uint32, required, tag = "1")]
    pub frame_number: u32,
    #[prost(double, required, tag = "2")]
    pub t_capture: f64,
    #[prost(double, required, tag = "3")]
    pub t_sent: f64,
    #[prost(uint32, required, tag = "4")]
    pub camera_id: u32,
    #[prost(message, repeated, tag = "5")]
    pub balls: Vec<DetectionBall>,
    #[prost(message, repeated, tag = "6")]
    pub robots_yellow: Vec<DetectionRobot>,
    #[prost(message, repeated, tag = "7")]
    pub robots_blue: Vec<DetectionRobot>,
    #[prost(double, optional, tag = "8")]
    pub t_capture_camera: Option<f64>,
}

/// `SSL_DetectionBall`: mm.
#[derive(Clone, PartialEq, Message)]
pub struct DetectionBall {
    #[prost(float, required, tag = "1")]
    pub confidence: f32,
    #[prost(uint32, optional, tag = "2")]
    pub area: Option<u32>,
    #[prost(float, required, tag = "3")]
    pub x: f32,
    #[prost(float, required, tag = "4")]
    pub y: f32,
    #[prost(float, optional, tag = "5")]
    pub z: Option<f32>,
    #[prost(float, required, tag = "6")]
    pub pixel_x: f32,
    #[prost(float, required, tag = "7")]
    pub pixel_y: f32,
}

/// `SSL_DetectionRobot`: mm and radians.
#[derive(Clone, PartialEq, Message)]
pub struct DetectionRobot {
    #[prost(float, required, tag = "1")]
    pub confidence: f32,
    #[prost(uint32, optional, tag = "2")]
    pub robot_id: Option<u32>,
    #[prost(float, required, tag = "3")]
    pub x: f32,
    #[prost(float, required, tag = "4")]
    pub y: f32,
    #[prost(float, optional, tag = "5")]
    pub orientation: Option<f32>,
    #[prost(float, required, tag = "6")]
    pub pixel_x: f32,
    #[prost(float, required, tag = "7")]
    pub pixel_y: f32,
    #[prost(float, optional, tag = "8")]
    pub height: Option<f32>,
}

/// `SSL_GeometryData`.
#[derive(Clone, PartialEq, Message)]
pub struct GeometryData {
    #[prost(message, required, tag = "1")]
    pub field: GeometryFieldSize,
}

/// `SSL_GeometryFieldSize`: mm.
#[derive(Clone, PartialEq, Message)]
pub struct GeometryFieldSize {
    #[prost(int32, required, tag = "1")]
    pub field_length: i32,
    #[prost(int32, required, tag = "2")]
    pub field_width: i32,
    #[prost(int32, required, tag = "3")]
    pub goal_width: i32,
    #[prost(int32, required, tag = "4")]
    pub goal_depth: i32,
    #[prost(int32, required, tag = "5")]
    pub boundary_width: i32,
    #[prost(message, repeated, tag = "6")]
    pub field_lines: Vec<FieldLineSegment>,
    #[prost(message, repeated, tag = "7")]
    pub field_arcs: Vec<FieldCircularArc>,
    #[prost(int32, optional, tag = "10")]
    pub center_circle_radius: Option<i32>,
    #[prost(int32, optional, tag = "11")]
    pub line_thickness: Option<i32>,
    #[prost(int32, optional, tag = "13")]
    pub goal_height: Option<i32>,
    #[prost(float, optional, tag = "14")]
    pub ball_radius: Option<f32>,
    #[prost(float, optional, tag = "15")]
    pub max_robot_radius: Option<f32>,
}

/// `Vector2f` of the geometry: mm.
#[derive(Clone, Copy, PartialEq, Message)]
pub struct Vector2f {
    #[prost(float, required, tag = "1")]
    pub x: f32,
    #[prost(float, required, tag = "2")]
    pub y: f32,
}

/// `SSL_FieldLineSegment`.
#[derive(Clone, PartialEq, Message)]
pub struct FieldLineSegment {
    #[prost(string, required, tag = "1")]
    pub name: String,
    #[prost(message, required, tag = "2")]
    pub p1: Vector2f,
    #[prost(message, required, tag = "3")]
    pub p2: Vector2f,
    #[prost(float, required, tag = "4")]
    pub thickness: f32,
    #[prost(enumeration = "FieldShapeType", optional, tag = "5")]
    pub r#type: Option<i32>,
}

/// `SSL_FieldCircularArc`: angles in radians.
#[derive(Clone, PartialEq, Message)]
pub struct FieldCircularArc {
    #[prost(string, required, tag = "1")]
    pub name: String,
    #[prost(message, required, tag = "2")]
    pub center: Vector2f,
    #[prost(float, required, tag = "3")]
    pub radius: f32,
    #[prost(float, required, tag = "4")]
    pub a1: f32,
    #[prost(float, required, tag = "5")]
    pub a2: f32,
    #[prost(float, required, tag = "6")]
    pub thickness: f32,
    #[prost(enumeration = "FieldShapeType", optional, tag = "7")]
    pub r#type: Option<i32>,
}

/// `SSL_FieldShapeType`, the shapes pcs's field has.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, prost::Enumeration)]
#[repr(i32)]
pub enum FieldShapeType {
    Undefined = 0,
    CenterCircle = 1,
    TopTouchLine = 2,
    BottomTouchLine = 3,
    LeftGoalLine = 4,
    RightGoalLine = 5,
    HalfwayLine = 6,
    CenterLine = 7,
}

/// `TrackerWrapperPacket`.
#[derive(Clone, PartialEq, Message)]
pub struct TrackerWrapperPacket {
    /// Stays the same while one tracker runs, so consumers can tell
    /// several trackers apart.
    #[prost(string, required, tag = "1")]
    pub uuid: String,
    #[prost(string, optional, tag = "2")]
    pub source_name: Option<String>,
    #[prost(message, optional, tag = "3")]
    pub tracked_frame: Option<TrackedFrame>,
}

/// `TrackedFrame`: the timestamp in seconds since the Unix epoch.
#[derive(Clone, PartialEq, Message)]
pub struct TrackedFrame {
    #[prost(uint32, required, tag = "1")]
    pub frame_number: u32,
    #[prost(double, required, tag = "2")]
    pub timestamp: f64,
    #[prost(message, repeated, tag = "3")]
    pub balls: Vec<TrackedBall>,
    #[prost(message, repeated, tag = "4")]
    pub robots: Vec<TrackedRobot>,
    #[prost(enumeration = "Capability", repeated, packed = "false", tag = "6")]
    pub capabilities: Vec<i32>,
}

/// `Vector2` of the tracker: m or m/s.
#[derive(Clone, Copy, PartialEq, Message)]
pub struct Vector2 {
    #[prost(float, required, tag = "1")]
    pub x: f32,
    #[prost(float, required, tag = "2")]
    pub y: f32,
}

/// `Vector3` of the tracker: m or m/s.
#[derive(Clone, Copy, PartialEq, Message)]
pub struct Vector3 {
    #[prost(float, required, tag = "1")]
    pub x: f32,
    #[prost(float, required, tag = "2")]
    pub y: f32,
    #[prost(float, required, tag = "3")]
    pub z: f32,
}

/// `TeamColor`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, prost::Enumeration)]
#[repr(i32)]
pub enum TeamColor {
    Unknown = 0,
    Yellow = 1,
    Blue = 2,
}

/// `RobotId`.
#[derive(Clone, Copy, PartialEq, Message)]
pub struct RobotId {
    #[prost(uint32, required, tag = "1")]
    pub id: u32,
    #[prost(enumeration = "TeamColor", required, tag = "2")]
    pub team_color: i32,
}

/// `Capability`: what a tracker can do.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, prost::Enumeration)]
#[repr(i32)]
pub enum Capability {
    Unknown = 0,
    DetectFlyingBalls = 1,
    DetectMultipleBalls = 2,
    DetectKickedBalls = 3,
}

/// `TrackedBall`: m and m/s.
#[derive(Clone, Copy, PartialEq, Message)]
pub struct TrackedBall {
    #[prost(message, required, tag = "1")]
    pub pos: Vector3,
    #[prost(message, optional, tag = "2")]
    pub vel: Option<Vector3>,
    #[prost(float, optional, tag = "3")]
    pub visibility: Option<f32>,
}

/// `TrackedRobot`: m, m/s, radians and rad/s.
#[derive(Clone, Copy, PartialEq, Message)]
pub struct TrackedRobot {
    #[prost(message, required, tag = "1")]
    pub robot_id: RobotId,
    #[prost(message, required, tag = "2")]
    pub pos: Vector2,
    #[prost(float, required, tag = "3")]
    pub orientation: f32,
    #[prost(message, optional, tag = "4")]
    pub vel: Option<Vector2>,
    #[prost(float, optional, tag = "5")]
    pub vel_angular: Option<f32>,
    #[prost(float, optional, tag = "6")]
    pub visibility: Option<f32>,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn example() -> WrapperPacket {
        WrapperPacket {
            detection: Some(DetectionFrame {
                frame_number: 1,
                t_capture: 0.5,
                t_sent: 0.75,
                camera_id: 0,
                balls: vec![DetectionBall {
                    confidence: 1.0,
                    area: None,
                    x: 100.0,
                    y: -50.0,
                    z: Some(35.0),
                    pixel_x: 0.0,
                    pixel_y: 0.0,
                }],
                robots_yellow: Vec::new(),
                robots_blue: Vec::new(),
                t_capture_camera: None,
            }),
            geometry: None,
            source: None,
        }
    }

    /// The bytes worked out by hand from the protobuf encoding rules: a
    /// check of the tags and types above that does not use prost.
    #[test]
    fn the_worked_example_encodes_byte_for_byte() {
        let expected: Vec<u8> = [
            &[0x0a, 0x36][..],                     // detection, 54 bytes
            &[0x08, 0x01],                         // frame_number 1
            &[0x11, 0, 0, 0, 0, 0, 0, 0xe0, 0x3f], // t_capture 0.5
            &[0x19, 0, 0, 0, 0, 0, 0, 0xe8, 0x3f], // t_sent 0.75
            &[0x20, 0x00],                         // camera_id 0 (required: sent)
            &[0x2a, 0x1e],                         // one ball, 30 bytes
            &[0x0d, 0, 0, 0x80, 0x3f],             // confidence 1
            &[0x1d, 0, 0, 0xc8, 0x42],             // x 100 mm
            &[0x25, 0, 0, 0x48, 0xc2],             // y −50 mm
            &[0x2d, 0, 0, 0x0c, 0x42],             // z 35 mm
            &[0x35, 0, 0, 0, 0],                   // pixel_x 0
            &[0x3d, 0, 0, 0, 0],                   // pixel_y 0
        ]
        .concat();
        assert_eq!(example().encode_to_vec(), expected);
        assert_eq!(WrapperPacket::decode(&expected[..]).unwrap(), example());
    }
}
