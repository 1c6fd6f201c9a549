//! The live Foxglove endpoint of `pcs up`, as Foxglove uses it: a WebSocket
//! client offering the subprotocol `foxglove.websocket.v1` reads
//! `serverInfo` and `advertise`, subscribes to every camera's cloud and to
//! `/tf`, and checks each cloud (frame `field`, log time the capture time,
//! points equal to what a `pcs-client` beside it received for that frame,
//! which for one frame per camera equal the in-process reference) and each
//! camera's pose (its calibration's).

use std::collections::BTreeMap;
use std::net::TcpStream;
use std::time::{Duration, Instant};

use base64::Engine as _;
use pcs_client::{Client, ClientConfig};
use pcs_geometry::CropBox;
use pcs_tests::{Watched, endpoint_args, reference_points, test_endpoints, unique_instance};
use tungstenite::client::IntoClientRequest;
use tungstenite::{Message, WebSocket, stream::MaybeTlsStream};

const CAMERAS: [u16; 4] = [1, 2, 3, 4];
/// Clouds checked per camera.
const CLOUDS: usize = 3;

type Socket = WebSocket<MaybeTlsStream<TcpStream>>;
/// A cloud as decoded: (x, y, z) metres and RGBA per point.
type Points = Vec<([f32; 3], [u8; 4])>;

fn connect(url: &str) -> Socket {
    let mut request = url.into_client_request().expect("a ws:// url");
    request.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        "foxglove.websocket.v1".parse().expect("header value"),
    );
    let (ws, response) = tungstenite::connect(request).expect("the endpoint accepts");
    assert_eq!(
        response
            .headers()
            .get("sec-websocket-protocol")
            .map(|v| v.to_str().unwrap()),
        Some("foxglove.websocket.v1"),
        "the server selects the subprotocol"
    );
    if let MaybeTlsStream::Plain(s) = ws.get_ref() {
        s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    }
    ws
}

fn read_json(ws: &mut Socket) -> serde_json::Value {
    loop {
        match ws.read().expect("a message") {
            Message::Text(t) => return serde_json::from_str(t.as_str()).expect("JSON"),
            Message::Ping(_) | Message::Pong(_) => continue,
            other => panic!("expected a JSON message, got {other:?}"),
        }
    }
}

#[test]
fn foxglove_clients_receive_every_cameras_cloud_and_pose() {
    let instance = unique_instance("foxglove");
    let endpoints = test_endpoints(237, &CAMERAS);
    let mut args: Vec<String> = [
        "up",
        "--instance",
        &instance,
        "--no-view",
        "--no-vision",
        "--foxglove-port",
        "0",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    args.extend(endpoint_args(&endpoints));
    let mut up = Watched::spawn(&args);
    let client = Client::start(ClientConfig::new(endpoints.clone())).expect("client starts");
    let (_, line) = up
        .wait_stderr(Duration::from_secs(30), 0, |l| {
            l.contains("Foxglove WebSocket at ")
        })
        .expect("pcs up prints the Foxglove address");
    let url = line
        .split("Foxglove WebSocket at ")
        .nth(1)
        .expect("an address")
        .trim()
        .to_string();
    assert!(
        url.starts_with("ws://127.0.0.1:"),
        "loopback by default: {url}"
    );

    let mut ws = connect(&url);
    let info = read_json(&mut ws);
    assert_eq!(info["op"], "serverInfo");
    assert!(info["capabilities"].as_array().is_some());
    let advertise = read_json(&mut ws);
    assert_eq!(advertise["op"], "advertise");
    let channels = advertise["channels"].as_array().expect("channels");
    let by_topic: BTreeMap<String, &serde_json::Value> = channels
        .iter()
        .map(|c| (c["topic"].as_str().unwrap().to_string(), c))
        .collect();
    let mut topics: Vec<String> = CAMERAS
        .iter()
        .map(|c| format!("/pcs/camera{c}/points"))
        .collect();
    topics.extend(["/pcs/points", "/tf", "/pcs/field"].map(String::from));
    topics.sort();
    assert_eq!(by_topic.keys().cloned().collect::<Vec<_>>(), topics);
    for c in channels {
        assert_eq!(c["encoding"], "json");
        assert_eq!(c["schemaEncoding"], "jsonschema");
        let name = c["schemaName"].as_str().unwrap();
        assert_eq!(
            c["schema"].as_str(),
            pcs_formats::foxglove::schema_text(name).as_deref(),
            "{name}: the MCAP writer's schema"
        );
    }

    // Subscription ids of our own choosing: 100 + camera, 7 for /tf.
    let mut subscriptions = vec![serde_json::json!({"id": 7, "channelId": by_topic["/tf"]["id"]})];
    let mut camera_of = BTreeMap::from([(7u32, 0u16)]);
    for &c in &CAMERAS {
        let id = 100 + u32::from(c);
        subscriptions.push(
            serde_json::json!({"id": id, "channelId": by_topic[&format!("/pcs/camera{c}/points")]["id"]}),
        );
        camera_of.insert(id, c);
    }
    ws.send(Message::Text(
        serde_json::json!({"op": "subscribe", "subscriptions": subscriptions})
            .to_string()
            .into(),
    ))
    .unwrap();

    // Clouds per camera: (log time, frame's JSON, points); poses by camera.
    let mut clouds: BTreeMap<u16, Vec<(u64, Points)>> = BTreeMap::new();
    let mut poses: BTreeMap<u16, serde_json::Value> = BTreeMap::new();
    // What the client beside it received: (camera, capture time) → frame.
    let mut received: BTreeMap<(u16, u64), pcs_client::CameraFrame> = BTreeMap::new();
    let deadline = Instant::now() + Duration::from_secs(60);
    while (clouds.len() < CAMERAS.len()
        || clouds.values().any(|c| c.len() < CLOUDS)
        || poses.len() < CAMERAS.len())
        && Instant::now() < deadline
    {
        while let Some(cloud) = client.recv_timeout(Duration::ZERO) {
            for f in cloud.frames {
                received
                    .entry((f.camera_id, f.capture_time_ns))
                    .or_insert(f);
            }
        }
        let bytes = match ws.read().expect("the endpoint keeps sending") {
            Message::Binary(b) => b,
            Message::Text(t) => panic!("unexpected status: {t}"),
            _ => continue,
        };
        assert_eq!(bytes[0], 0x01, "message data opcode");
        let sub = u32::from_le_bytes(bytes[1..5].try_into().unwrap());
        let log_time = u64::from_le_bytes(bytes[5..13].try_into().unwrap());
        let camera = *camera_of.get(&sub).expect("a subscription of ours");
        let m: serde_json::Value = serde_json::from_slice(&bytes[13..]).expect("JSON payload");
        if camera == 0 {
            assert_eq!(m["parent_frame_id"], "field");
            let child = m["child_frame_id"].as_str().unwrap();
            let id: u16 = child.strip_prefix("camera").unwrap().parse().unwrap();
            poses.insert(id, m);
            continue;
        }
        assert_eq!(m["frame_id"], "field");
        let stamp = m["timestamp"]["sec"].as_u64().unwrap() * 1_000_000_000
            + m["timestamp"]["nsec"].as_u64().unwrap();
        assert_eq!(stamp, log_time, "log time is the cloud's capture time");
        assert_eq!(m["point_stride"], 16);
        let data = base64::engine::general_purpose::STANDARD
            .decode(m["data"].as_str().unwrap())
            .unwrap();
        assert_eq!(data.len() % 16, 0);
        let points = data
            .chunks_exact(16)
            .map(|p| {
                let f = |i: usize| f32::from_le_bytes(p[i..i + 4].try_into().unwrap());
                ([f(0), f(4), f(8)], [p[12], p[13], p[14], p[15]])
            })
            .collect();
        let list = clouds.entry(camera).or_default();
        if list.len() < CLOUDS {
            list.push((log_time, points));
        }
    }
    assert_eq!(
        clouds.keys().copied().collect::<Vec<_>>(),
        CAMERAS,
        "clouds of every camera"
    );
    assert!(
        clouds.values().all(|c| c.len() == CLOUDS),
        "{CLOUDS} clouds of each camera in 60 s"
    );

    // Each cloud equals the frame the client received at that capture time.
    std::thread::sleep(Duration::from_millis(300));
    while let Some(cloud) = client.recv_timeout(Duration::ZERO) {
        for f in cloud.frames {
            received
                .entry((f.camera_id, f.capture_time_ns))
                .or_insert(f);
        }
    }
    let crop = CropBox::default();
    for (&camera, list) in &clouds {
        let mut matched = 0;
        for (time, points) in list {
            let Some(frame) = received.get(&(camera, *time)) else {
                continue;
            };
            assert!(!frame.is_partial());
            let expected: Vec<_> = pcs_viewer::foxglove::field_points(&frame.points).collect();
            assert_eq!(points.len(), expected.len(), "camera {camera}");
            assert!(points.len() > 1000, "camera {camera}: {}", points.len());
            assert!(*points == expected, "camera {camera}: points differ");
            if matched == 0 {
                let reference = reference_points(camera, u64::from(frame.frame_seq), &crop);
                let reference: Vec<_> = pcs_viewer::foxglove::field_points(&reference).collect();
                assert!(
                    *points == reference,
                    "camera {camera} frame {}: not the in-process reference",
                    frame.frame_seq
                );
            }
            matched += 1;
        }
        assert!(
            matched > 0,
            "camera {camera}: no cloud matched a received frame"
        );
        eprintln!(
            "camera {camera}: {matched} of {} clouds matched, {} points in the first",
            list.len(),
            list[0].1.len()
        );
    }

    for &camera in &CAMERAS {
        let calibration = pcs_geometry::CalibrationFile::parse(
            &pcs_acquire::simulated_calibration(camera)
                .unwrap()
                .to_toml(),
        )
        .unwrap();
        let iso = calibration.pose().unwrap().field_from_camera;
        let m = &poses[&camera];
        let t = iso.translation.vector / 1000.0;
        let q = iso.rotation;
        for (got, want) in [
            (&m["translation"]["x"], t.x),
            (&m["translation"]["y"], t.y),
            (&m["translation"]["z"], t.z),
            (&m["rotation"]["x"], q.i),
            (&m["rotation"]["y"], q.j),
            (&m["rotation"]["z"], q.k),
            (&m["rotation"]["w"], q.w),
        ] {
            assert!(
                (got.as_f64().unwrap() - want).abs() < 1e-9,
                "camera {camera}: {m}"
            );
        }
    }

    // Still connected and no longer reading: pcs up stops all the same.
    let _ = ws.close(None);
    client.stop();
    assert!(up.process.terminate(Duration::from_secs(10)).is_some());
    pcs_tests::remove_instance_domain(&instance);
}
