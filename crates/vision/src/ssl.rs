//! Detections and tracks as the league's packets (`docs/VISION.md` says
//! which field carries what).

use pcs_ssl::{
    Capability, DetectionBall, DetectionFrame, DetectionRobot, FieldCircularArc, FieldLineSegment,
    FieldShapeType, GeometryData, GeometryFieldSize, RobotId, TeamColor, TrackedBall, TrackedFrame,
    TrackedRobot, TrackerWrapperPacket, Vector2, Vector2f, Vector3, WrapperPacket,
};

use crate::config::VisionConfig;
use crate::detect::{Detections, Team};
use crate::track::Tracker;

/// The one camera id pcs's detection frames carry: each is the merged
/// view of every camera, not one camera's.
pub const MERGED_CAMERA_ID: u32 = 0;

/// One merged cloud's detections. `track_of` is what
/// [`Tracker::update`] returned for them: a robot gets its track's
/// number; robots without a track (no team seen yet) are not sent, as the
/// league's frame lists robots by team.
pub fn detection_packet(
    frame_number: u32,
    t_capture_s: f64,
    t_sent_s: f64,
    detections: &Detections,
    track_of: &[Option<usize>],
    tracker: &Tracker,
) -> WrapperPacket {
    let mut frame = DetectionFrame {
        frame_number,
        t_capture: t_capture_s,
        t_sent: t_sent_s,
        camera_id: MERGED_CAMERA_ID,
        balls: Vec::new(),
        robots_yellow: Vec::new(),
        robots_blue: Vec::new(),
        t_capture_camera: None,
    };
    for (r, track) in detections.robots.iter().zip(track_of) {
        let Some(track) = track.and_then(|t| tracker.robots().get(t)) else {
            continue;
        };
        let robot = DetectionRobot {
            confidence: r.confidence as f32,
            robot_id: Some(track.robot_id),
            x: r.position_mm.x as f32,
            y: r.position_mm.y as f32,
            orientation: Some(r.heading_rad as f32),
            pixel_x: 0.0,
            pixel_y: 0.0,
            height: Some(r.height_mm as f32),
        };
        match track.team {
            Team::Yellow => frame.robots_yellow.push(robot),
            Team::Blue => frame.robots_blue.push(robot),
        }
    }
    for b in &detections.balls {
        frame.balls.push(DetectionBall {
            confidence: b.confidence as f32,
            area: Some(b.points as u32),
            x: b.centre_mm.x as f32,
            y: b.centre_mm.y as f32,
            z: Some(b.centre_mm.z as f32),
            pixel_x: 0.0,
            pixel_y: 0.0,
        });
    }
    WrapperPacket {
        detection: Some(frame),
        geometry: None,
        source: None,
    }
}

/// The field as SSL-Vision describes it: lines through the field's
/// dimensions (a line's middle on the length and width), mm.
pub fn geometry_packet(config: &VisionConfig) -> WrapperPacket {
    let f = &config.field;
    let (hl, hw) = ((f.length_mm / 2.0) as f32, (f.width_mm / 2.0) as f32);
    let t = f.line_width_mm as f32;
    let line =
        |name: &str, kind: FieldShapeType, p1: (f32, f32), p2: (f32, f32)| FieldLineSegment {
            name: name.to_string(),
            p1: Vector2f { x: p1.0, y: p1.1 },
            p2: Vector2f { x: p2.0, y: p2.1 },
            thickness: t,
            r#type: Some(kind as i32),
        };
    let field = GeometryFieldSize {
        field_length: f.length_mm.round() as i32,
        field_width: f.width_mm.round() as i32,
        goal_width: f.goal_width_mm.round() as i32,
        goal_depth: f.goal_depth_mm.round() as i32,
        boundary_width: f.boundary_width_mm.round() as i32,
        field_lines: vec![
            line(
                "TopTouchLine",
                FieldShapeType::TopTouchLine,
                (-hl, hw),
                (hl, hw),
            ),
            line(
                "BottomTouchLine",
                FieldShapeType::BottomTouchLine,
                (-hl, -hw),
                (hl, -hw),
            ),
            line(
                "LeftGoalLine",
                FieldShapeType::LeftGoalLine,
                (-hl, -hw),
                (-hl, hw),
            ),
            line(
                "RightGoalLine",
                FieldShapeType::RightGoalLine,
                (hl, -hw),
                (hl, hw),
            ),
            line(
                "HalfwayLine",
                FieldShapeType::HalfwayLine,
                (0.0, -hw),
                (0.0, hw),
            ),
            line(
                "CenterLine",
                FieldShapeType::CenterLine,
                (-hl, 0.0),
                (hl, 0.0),
            ),
        ],
        field_arcs: vec![FieldCircularArc {
            name: "CenterCircle".to_string(),
            center: Vector2f { x: 0.0, y: 0.0 },
            radius: f.centre_circle_radius_mm as f32,
            a1: 0.0,
            a2: std::f32::consts::TAU,
            thickness: t,
            r#type: Some(FieldShapeType::CenterCircle as i32),
        }],
        center_circle_radius: Some(f.centre_circle_radius_mm.round() as i32),
        line_thickness: Some(f.line_width_mm.round() as i32),
        goal_height: Some(f.goal_height_mm.round() as i32),
        ball_radius: Some(config.ball_radius_mm() as f32),
        max_robot_radius: None,
    };
    WrapperPacket {
        detection: None,
        geometry: Some(GeometryData { field }),
        source: None,
    }
}

/// The tracks at `timestamp_s`, in metres and m/s as the tracker protocol
/// has them.
pub fn tracker_packet(
    uuid: &str,
    frame_number: u32,
    timestamp_s: f64,
    tracker: &Tracker,
) -> TrackerWrapperPacket {
    let m = |mm: f64| (mm / 1000.0) as f32;
    let robots = tracker
        .robots()
        .iter()
        .map(|t| TrackedRobot {
            robot_id: RobotId {
                id: t.robot_id,
                team_color: match t.team {
                    Team::Yellow => TeamColor::Yellow,
                    Team::Blue => TeamColor::Blue,
                } as i32,
            },
            pos: Vector2 {
                x: m(t.position_mm.x),
                y: m(t.position_mm.y),
            },
            orientation: t.heading_rad as f32,
            vel: Some(Vector2 {
                x: m(t.velocity_mm_s.x),
                y: m(t.velocity_mm_s.y),
            }),
            vel_angular: Some(t.angular_velocity_rad_s as f32),
            visibility: Some(t.visibility(timestamp_s) as f32),
        })
        .collect();
    let balls = tracker
        .balls()
        .iter()
        .map(|b| TrackedBall {
            pos: Vector3 {
                x: m(b.centre_mm.x),
                y: m(b.centre_mm.y),
                z: m(b.centre_mm.z),
            },
            vel: Some(Vector3 {
                x: m(b.velocity_mm_s.x),
                y: m(b.velocity_mm_s.y),
                z: m(b.velocity_mm_s.z),
            }),
            visibility: Some(b.visibility(timestamp_s) as f32),
        })
        .collect();
    TrackerWrapperPacket {
        uuid: uuid.to_string(),
        source_name: Some("pcs".to_string()),
        tracked_frame: Some(TrackedFrame {
            frame_number,
            timestamp: timestamp_s,
            balls,
            robots,
            capabilities: vec![
                Capability::DetectFlyingBalls as i32,
                Capability::DetectMultipleBalls as i32,
            ],
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detect::{BallDetection, Posture, RobotDetection};
    use nalgebra::Point3;
    use pcs_ssl::Message;

    #[test]
    fn a_detection_packet_has_every_robot_by_team_with_its_track_number() {
        let mut detections = Detections {
            robots: vec![
                RobotDetection {
                    team: Some(Team::Blue),
                    position_mm: nalgebra::Vector2::new(100.0, -200.0),
                    heading_rad: 0.5,
                    heading_sure: true,
                    height_mm: 310.0,
                    posture: Posture::Standing,
                    confidence: 0.9,
                    points: 300,
                    ends: None,
                },
                RobotDetection {
                    team: None,
                    position_mm: nalgebra::Vector2::new(900.0, 0.0),
                    heading_rad: 0.0,
                    heading_sure: false,
                    height_mm: 300.0,
                    posture: Posture::Standing,
                    confidence: 0.4,
                    points: 60,
                    ends: None,
                },
            ],
            balls: vec![BallDetection {
                centre_mm: Point3::new(10.0, 20.0, 35.0),
                confidence: 1.0,
                points: 40,
            }],
            rejected_tall: 0,
        };
        let mut tracker = Tracker::default();
        let fed = tracker.update(1.0, &mut detections);
        let packet = detection_packet(7, 1.0, 1.002, &detections, &fed, &tracker);
        let bytes = packet.encode_to_vec();
        let back = WrapperPacket::decode(&bytes[..]).unwrap();
        let d = back.detection.unwrap();
        assert_eq!((d.frame_number, d.camera_id), (7, MERGED_CAMERA_ID));
        assert!(d.robots_yellow.is_empty());
        assert_eq!(d.robots_blue.len(), 1, "the teamless robot is not sent");
        let r = &d.robots_blue[0];
        assert_eq!(
            (r.robot_id, r.x, r.y, r.height),
            (Some(0), 100.0, -200.0, Some(310.0))
        );
        assert_eq!(d.balls[0].z, Some(35.0));

        let t = tracker_packet("u", 7, 1.0, &tracker);
        let f = t.tracked_frame.unwrap();
        assert_eq!(f.robots.len(), 1);
        assert_eq!(f.robots[0].pos.x, 0.1);
        assert_eq!(f.balls[0].pos.z, 0.035);
    }

    #[test]
    fn geometry_describes_the_configured_field() {
        let g = geometry_packet(&VisionConfig::default())
            .geometry
            .unwrap()
            .field;
        assert_eq!((g.field_length, g.field_width), (4505, 3005));
        assert_eq!(g.field_lines[0].p1.y, 1502.5);
        assert_eq!(g.ball_radius, Some(35.0));
    }
}
