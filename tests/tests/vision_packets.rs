//! `pcs up` with its vision: the league's packets as a team's software
//! receives them (a socket on the vision group), decoded by prost and by an
//! independent protobuf implementation (Python's, when `.ci/run` installed
//! it), every required field set; and `pcs vision` without cameras sends
//! geometry only and says why.

use std::collections::BTreeSet;
use std::net::{Ipv4Addr, UdpSocket};
use std::path::Path;
use std::time::{Duration, Instant};

use pcs_ssl::{Message, TrackerWrapperPacket, WrapperPacket};
use pcs_tests::{Watched, stop_cleanly, test_endpoints, unique_instance, up_args};

/// This test's own group, so no other run's packets arrive.
const GROUP: Ipv4Addr = Ipv4Addr::new(239, 255, 79, 1);

fn listen(port: u16) -> UdpSocket {
    let s = UdpSocket::bind((GROUP, port)).expect("bind the vision port");
    s.join_multicast_v4(&GROUP, &Ipv4Addr::LOCALHOST)
        .expect("join on loopback");
    s.set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    s
}

fn receive(socket: &UdpSocket, until: Instant) -> Vec<Vec<u8>> {
    receive_timed(socket, until)
        .into_iter()
        .map(|(_, b)| b)
        .collect()
}

/// Packets with the time each arrived.
fn receive_timed(socket: &UdpSocket, until: Instant) -> Vec<(Instant, Vec<u8>)> {
    let mut out = Vec::new();
    let mut buf = [0u8; 65536];
    while Instant::now() < until {
        if let Ok(n) = socket.recv(&mut buf) {
            out.push((Instant::now(), buf[..n].to_vec()));
        }
    }
    out
}

fn vision_args(vision_port: u16, tracker_port: u16) -> Vec<String> {
    [
        "--vision-group".to_string(),
        GROUP.to_string(),
        "--vision-port".to_string(),
        vision_port.to_string(),
        "--tracker-port".to_string(),
        tracker_port.to_string(),
    ]
    .into()
}

/// What Python's protobuf says of each packet file: initialised, and the
/// message as JSON; `None` when no such Python is installed.
fn decode_with_python(files: &[std::path::PathBuf]) -> Option<serde_json::Value> {
    let Ok(python) = std::env::var("PCS_PROTOBUF_PYTHON") else {
        eprintln!(
            "SKIPPED (part): PCS_PROTOBUF_PYTHON is not set; the independent decoding of the \
             packets pcs up sent did not run"
        );
        return None;
    };
    let ssl = Path::new(env!("CARGO_MANIFEST_DIR")).join("../crates/ssl");
    let out = std::process::Command::new(python)
        .arg(ssl.join("tests/decode_packets.py"))
        .arg(ssl.join("proto"))
        .args(files)
        .output()
        .expect("running the Python reader");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    Some(serde_json::from_slice(&out.stdout).unwrap())
}

#[test]
fn pcs_up_sends_detections_geometry_and_tracks_a_league_consumer_decodes() {
    let (vision_port, tracker_port) = (40906, 40910);
    let vision = listen(vision_port);
    let tracker = listen(tracker_port);
    let instance = unique_instance("vision");
    let endpoints = test_endpoints(223, &[1, 2, 3, 4]);
    // With its client (where vision runs), without the viewer.
    let mut args: Vec<String> = up_args(&instance, &endpoints)
        .into_iter()
        .filter(|a| a != "--no-client")
        .collect();
    args.push("--no-view".into());
    args.push("--no-foxglove".into());
    args.extend(vision_args(vision_port, tracker_port));
    // Camera 2's source goes away after 150 frames (5 s) for 3 s.
    args.extend(["--source-fault".into(), "2:150:3000".into()]);
    let mut up = Watched::spawn(&args);
    let until = Instant::now() + Duration::from_secs(12);
    let tracker_thread = std::thread::spawn(move || receive(&tracker, until));
    let timed = receive_timed(&vision, until);
    let vision_packets: Vec<Vec<u8>> = timed.iter().map(|(_, b)| b.clone()).collect();
    let tracker_packets = tracker_thread.join().unwrap();
    stop_cleanly(&mut up.process, &instance);

    let decoded: Vec<WrapperPacket> = vision_packets
        .iter()
        .map(|b| WrapperPacket::decode(&b[..]).expect("an SSL_WrapperPacket"))
        .collect();
    let geometry: Vec<&WrapperPacket> = decoded.iter().filter(|p| p.geometry.is_some()).collect();
    let detections: Vec<_> = decoded
        .iter()
        .filter_map(|p| p.detection.as_ref())
        .collect();
    // 12 s at a geometry packet every 3 s, the first at the start (once
    // the sockets are up, which may be a moment after the listener's).
    assert!(geometry.len() >= 3, "{} geometry packets", geometry.len());
    let field = &geometry[0].geometry.as_ref().unwrap().field;
    assert_eq!(
        (field.field_length, field.field_width),
        (4050, 3025),
        "the simulated field"
    );
    assert!(
        detections.len() > 100,
        "{} detection packets",
        detections.len()
    );
    let numbers: Vec<u32> = detections.iter().map(|d| d.frame_number).collect();
    assert!(
        numbers.windows(2).all(|w| w[1] == w[0] + 1),
        "frame numbers count up"
    );
    // The match has 3 yellow and 3 blue robots and one ball.
    let steady = &detections[detections.len() / 2..];
    let robots: usize = steady
        .iter()
        .map(|d| d.robots_yellow.len() + d.robots_blue.len())
        .sum();
    let robots_mean = robots as f64 / steady.len() as f64;
    assert!(
        (5.5..=6.0).contains(&robots_mean),
        "robots a frame: {robots_mean}"
    );
    assert!(
        steady
            .iter()
            .all(|d| d.robots_yellow.len() <= 3 && d.robots_blue.len() <= 3)
    );
    let balls = steady.iter().filter(|d| d.balls.len() == 1).count();
    assert!(
        balls as f64 >= 0.95 * steady.len() as f64,
        "ball in {balls} of {}",
        steady.len()
    );
    for d in steady {
        assert!(
            d.t_sent >= d.t_capture && d.t_sent - d.t_capture < 1.0,
            "{d:?}"
        );
        for r in d.robots_yellow.iter().chain(&d.robots_blue) {
            assert!(r.robot_id.is_some_and(|id| id < 3), "{r:?}");
            // 170–190 mm standing, 140–160 lying, up to 230 mid-fall (the
            // back of the head swings up as the robot tips over its feet).
            assert!(
                r.height.is_some_and(|h| (130.0..=240.0).contains(&h)),
                "{r:?}"
            );
        }
    }
    // While camera 2 is away (from 5 s after its first frame, for 3 s;
    // pcs up took a moment to start), the other three go on being detected.
    let offline_since = up
        .stderr_lines()
        .into_iter()
        .find(|(_, l)| l.contains("camera 2: source lost"))
        .map(|(at, _)| at)
        .expect("camera 2 went offline");
    let during: Vec<WrapperPacket> = timed
        .iter()
        .filter(|(at, _)| {
            *at > offline_since + Duration::from_millis(500)
                && *at < offline_since + Duration::from_millis(2500)
        })
        .map(|(_, b)| WrapperPacket::decode(&b[..]).unwrap())
        .filter(|p| p.detection.is_some())
        .collect();
    assert!(
        during.len() >= 40,
        "{} detection packets in 2 s without camera 2",
        during.len()
    );
    let robots_during: usize = during
        .iter()
        .map(|p| {
            let d = p.detection.as_ref().unwrap();
            d.robots_yellow.len() + d.robots_blue.len()
        })
        .sum();
    let mean_during = robots_during as f64 / during.len() as f64;
    assert!(
        mean_during >= 5.0,
        "robots a frame without camera 2: {mean_during}"
    );

    let tracks: Vec<TrackerWrapperPacket> = tracker_packets
        .iter()
        .map(|b| TrackerWrapperPacket::decode(&b[..]).expect("a TrackerWrapperPacket"))
        .collect();
    assert!(tracks.len() > 100);
    let uuids: BTreeSet<&str> = tracks.iter().map(|t| t.uuid.as_str()).collect();
    assert_eq!(uuids.len(), 1, "one uuid while one tracker runs");
    let last = tracks.last().unwrap().tracked_frame.as_ref().unwrap();
    assert_eq!(last.robots.len(), 6, "{last:?}");
    assert!(
        last.robots
            .iter()
            .all(|r| r.pos.x.abs() < 2.1 && r.pos.y.abs() < 1.6),
        "metres"
    );

    let dir = std::env::temp_dir().join(format!("pcs-vision-packets-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let first_geometry = vision_packets
        .iter()
        .zip(&decoded)
        .find(|(_, p)| p.geometry.is_some())
        .unwrap()
        .0;
    let files = [
        ("geometry.bin", first_geometry),
        ("detection.bin", &vision_packets[vision_packets.len() - 1]),
        ("tracker.bin", &tracker_packets[tracker_packets.len() - 1]),
    ]
    .map(|(name, bytes)| {
        let path = dir.join(name);
        std::fs::write(&path, bytes).unwrap();
        path
    });
    let python = decode_with_python(&files);
    std::fs::remove_dir_all(&dir).unwrap();
    if let Some(python) = python {
        for d in python.as_array().unwrap() {
            assert_eq!(
                d["initialized"], true,
                "missing required fields: {}",
                d["errors"]
            );
        }
        let field = &python[0]["message"]["geometry"]["field"];
        assert_eq!(field["field_length"], 4050);
        let robots = &python[2]["message"]["tracked_frame"]["robots"];
        assert_eq!(robots.as_array().unwrap().len(), 6);
    }
}

#[test]
fn without_cameras_vision_sends_geometry_only_and_says_so() {
    let (vision_port, tracker_port) = (40916, 40920);
    let vision = listen(vision_port);
    let mut args: Vec<String> = ["vision", "--cameras", "9", "--seconds", "4"]
        .map(String::from)
        .into();
    args.extend(vision_args(vision_port, tracker_port));
    let mut run = Watched::spawn(&args);
    let packets = receive(&vision, Instant::now() + Duration::from_secs(5));
    let status = run
        .wait_exit(Duration::from_secs(10))
        .expect("pcs vision ends");
    assert!(status.success());
    assert!(!packets.is_empty());
    for p in &packets {
        let p = WrapperPacket::decode(&p[..]).unwrap();
        assert!(p.geometry.is_some() && p.detection.is_none(), "{p:?}");
    }
    let stderr: Vec<String> = run.stderr_lines().into_iter().map(|(_, l)| l).collect();
    assert!(
        stderr
            .iter()
            .any(|l| l.contains("no camera live: no detection packets")),
        "{stderr:?}"
    );
}
