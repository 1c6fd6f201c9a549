//! What pcs sends decodes with an independent protobuf implementation:
//! Python's `protobuf`, with `proto/pcs_ssl.proto` compiled by
//! `grpcio-tools`' protoc, both from PyPI. `.ci/run` installs them in a
//! virtualenv and names its Python in `PCS_PROTOBUF_PYTHON`; without it this
//! test says loudly that it skipped.

use std::path::Path;
use std::process::Command;

use pcs_ssl::*;

/// The independent reader, shared with the end-to-end vision test.
const READER: &str = "tests/decode_packets.py";

fn detection() -> WrapperPacket {
    let robot = |id, x: f32, heading: f32| DetectionRobot {
        confidence: 0.9,
        robot_id: Some(id),
        x,
        y: 250.0,
        orientation: Some(heading),
        pixel_x: 0.0,
        pixel_y: 0.0,
        height: Some(310.5),
    };
    WrapperPacket {
        detection: Some(DetectionFrame {
            frame_number: 4242,
            t_capture: 1_765_800_000.25,
            t_sent: 1_765_800_000.257_5,
            camera_id: 0,
            balls: vec![DetectionBall {
                confidence: 0.75,
                area: None,
                x: -120.5,
                y: 33.0,
                z: Some(120.0),
                pixel_x: 0.0,
                pixel_y: 0.0,
            }],
            robots_yellow: vec![robot(1, 500.0, 0.5), robot(2, -700.0, -3.0)],
            robots_blue: vec![robot(0, 1500.0, 1.5)],
            t_capture_camera: None,
        }),
        geometry: None,
        source: Some(Source::VisionProcessor as i32),
    }
}

fn geometry() -> WrapperPacket {
    let p = |x, y| Vector2f { x, y };
    WrapperPacket {
        detection: None,
        geometry: Some(GeometryData {
            field: GeometryFieldSize {
                field_length: 4050,
                field_width: 3025,
                goal_width: 1200,
                goal_depth: 40,
                boundary_width: 475,
                field_lines: vec![FieldLineSegment {
                    name: "TopTouchLine".into(),
                    p1: p(-2000.0, 1487.5),
                    p2: p(2000.0, 1487.5),
                    thickness: 50.0,
                    r#type: Some(FieldShapeType::TopTouchLine as i32),
                }],
                field_arcs: vec![FieldCircularArc {
                    name: "CenterCircle".into(),
                    center: p(0.0, 0.0),
                    radius: 500.0,
                    a1: 0.0,
                    a2: std::f32::consts::TAU,
                    thickness: 50.0,
                    r#type: Some(FieldShapeType::CenterCircle as i32),
                }],
                center_circle_radius: Some(500),
                line_thickness: Some(50),
                goal_height: Some(600),
                ball_radius: Some(35.0),
                max_robot_radius: None,
            },
        }),
        source: Some(Source::VisionProcessor as i32),
    }
}

fn tracker() -> TrackerWrapperPacket {
    TrackerWrapperPacket {
        uuid: "pcs-test-0001".into(),
        source_name: Some("pcs".into()),
        tracked_frame: Some(TrackedFrame {
            frame_number: 7,
            timestamp: 1_765_800_000.5,
            balls: vec![TrackedBall {
                pos: Vector3 {
                    x: 0.25,
                    y: -0.5,
                    z: 0.125,
                },
                vel: Some(Vector3 {
                    x: 1.5,
                    y: 0.0,
                    z: 2.0,
                }),
                visibility: Some(1.0),
            }],
            robots: vec![TrackedRobot {
                robot_id: RobotId {
                    id: 3,
                    team_color: TeamColor::Blue as i32,
                },
                pos: Vector2 { x: 1.0, y: -1.25 },
                orientation: 0.75,
                vel: Some(Vector2 { x: 0.5, y: 0.0 }),
                vel_angular: Some(0.25),
                visibility: Some(0.5),
            }],
            capabilities: vec![
                Capability::DetectFlyingBalls as i32,
                Capability::DetectMultipleBalls as i32,
            ],
        }),
    }
}

#[test]
fn python_protobuf_decodes_every_packet_pcs_sends_with_every_required_field_set() {
    let Ok(python) = std::env::var("PCS_PROTOBUF_PYTHON") else {
        eprintln!(
            "SKIPPED: PCS_PROTOBUF_PYTHON is not set (a Python with protobuf and grpcio-tools); \
             the independent decoding of the SSL packets did not run"
        );
        return;
    };
    let dir = std::env::temp_dir().join(format!("pcs-ssl-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let files = [
        ("detection.bin", detection().encode_to_vec()),
        ("geometry.bin", geometry().encode_to_vec()),
        ("tracker.bin", tracker().encode_to_vec()),
    ];
    for (name, bytes) in &files {
        std::fs::write(dir.join(name), bytes).unwrap();
    }
    let proto = Path::new(env!("CARGO_MANIFEST_DIR")).join("proto");
    let out = Command::new(&python)
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join(READER))
        .arg(&proto)
        .args(files.iter().map(|(name, _)| dir.join(name)))
        .output()
        .expect("running the Python reader");
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let decoded: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for d in decoded.as_array().unwrap() {
        assert_eq!(
            d["initialized"], true,
            "missing required fields: {}",
            d["errors"]
        );
    }
    let det = &decoded[0]["message"]["detection"];
    assert_eq!(det["frame_number"], 4242);
    assert_eq!(det["t_capture"], 1_765_800_000.25);
    assert_eq!(det["camera_id"], 0);
    assert_eq!(det["robots_yellow"].as_array().unwrap().len(), 2);
    assert_eq!(det["robots_yellow"][1]["x"], -700.0);
    assert_eq!(det["robots_yellow"][1]["orientation"], -3.0);
    assert_eq!(det["robots_blue"][0]["robot_id"], 0);
    assert_eq!(det["robots_blue"][0]["height"], 310.5);
    assert_eq!(det["balls"][0]["z"], 120.0);
    assert_eq!(
        decoded[0]["message"]["source"],
        "SSL_SOURCE_VISION_PROCESSOR"
    );
    let field = &decoded[1]["message"]["geometry"]["field"];
    assert_eq!(field["field_length"], 4050);
    assert_eq!(field["boundary_width"], 475);
    assert_eq!(field["field_lines"][0]["p1"]["y"], 1487.5);
    assert_eq!(field["field_lines"][0]["type"], "TopTouchLine");
    assert_eq!(field["field_arcs"][0]["radius"], 500.0);
    let tracked = &decoded[2]["message"];
    assert_eq!(tracked["uuid"], "pcs-test-0001");
    let frame = &tracked["tracked_frame"];
    assert_eq!(frame["balls"][0]["pos"]["z"], 0.125);
    assert_eq!(
        frame["robots"][0]["robot_id"]["team_color"],
        "TEAM_COLOR_BLUE"
    );
    assert_eq!(frame["robots"][0]["vel_angular"], 0.25);
    assert_eq!(
        frame["capabilities"],
        serde_json::json!([
            "CAPABILITY_DETECT_FLYING_BALLS",
            "CAPABILITY_DETECT_MULTIPLE_BALLS"
        ])
    );
}
