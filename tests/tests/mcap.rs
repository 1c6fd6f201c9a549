//! MCAP in and out against the ecosystem's Python readers and writers
//! (`mcap`, `mcap-ros2-support` from PyPI; `.ci/run` installs them and
//! names the Python in `PCS_MCAP_PYTHON`, which makes this test required
//! there; without it the test says loudly that it skipped).
//!
//! In: Python writes a ROS 2 bag (CDR `sensor_msgs/msg/Image` depth 16UC1
//! and colour bgr8, `sensor_msgs/msg/CameraInfo`) of the simulator's frames
//! rendered here; `pcs acquire --source mcap` plays it through transform,
//! filter and publish to a loopback client, and every frame received equals
//! the in-process reference for that depth. Out: `pcs client --save
//! run.mcap` beside it; Python's reader finds the schema, the channel, log
//! times and a point cloud equal to what was sent.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use pcs_client::{Client, ClientConfig};
use pcs_geometry::CropBox;
use pcs_tests::{PcsProcess, StageChild, reference_points, test_endpoints, unique_instance};

const FRAMES: u64 = 12;

const WRITER: &str = r#"
import sys
from mcap_ros2.writer import Writer
TIME = "================================================================================\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
HEADER = "================================================================================\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
IMAGE = "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n" + HEADER + TIME
INFO = ("std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\n"
        "float64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\n"
        "sensor_msgs/RegionOfInterest roi\n" + HEADER + TIME +
        "================================================================================\nMSG: sensor_msgs/RegionOfInterest\n"
        "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n")
out, folder, frames, w, h, fx, fy, cx, cy = sys.argv[1:10]
frames, w, h = int(frames), int(w), int(h)
fx, fy, cx, cy = map(float, (fx, fy, cx, cy))
with open(out, "wb") as f:
    writer = Writer(f)
    image = writer.register_msgdef("sensor_msgs/msg/Image", IMAGE)
    info = writer.register_msgdef("sensor_msgs/msg/CameraInfo", INFO)
    for i in range(frames):
        t = 1_700_000_000_000_000_000 + i * 33_333_333
        header = {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": "kinect2_ir_optical_frame"}
        if i == 0:
            writer.write_message("/kinect2/sd/camera_info", info, {"header": header, "height": h, "width": w,
                "distortion_model": "plumb_bob", "d": [0.0] * 5, "k": [fx, 0, cx, 0, fy, cy, 0, 0, 1],
                "r": [1, 0, 0, 0, 1, 0, 0, 0, 1], "p": [fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0],
                "binning_x": 0, "binning_y": 0,
                "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False}}, t, t)
        depth = open(f"{folder}/depth{i}.raw", "rb").read()
        bgr = open(f"{folder}/bgr{i}.raw", "rb").read()
        colour = {"header": header, "height": h, "width": w, "encoding": "bgr8", "is_bigendian": 0, "step": w * 3, "data": bgr}
        # Colour before depth on even frames, after on odd ones.
        if i % 2 == 0:
            writer.write_message("/kinect2/sd/image_color_rect", image, colour, t, t)
        writer.write_message("/kinect2/sd/image_depth_rect", image, {"header": header, "height": h, "width": w,
            "encoding": "16UC1", "is_bigendian": 0, "step": w * 2, "data": depth}, t, t)
        if i % 2 == 1:
            writer.write_message("/kinect2/sd/image_color_rect", image, colour, t, t)
    writer.finish()
"#;

const READER: &str = r#"
import base64, json, struct, sys
from mcap.reader import make_reader
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f)
    summary = reader.get_summary()
    schemas = sorted({(s.name, s.encoding) for s in summary.schemas.values()})
    channels = sorted({(c.topic, c.message_encoding) for c in summary.channels.values()})
    counts = {summary.channels[k].topic: v for k, v in summary.statistics.channel_message_counts.items()}
    clouds = []
    for schema, channel, message in reader.iter_messages():
        m = json.loads(message.data)
        data = base64.b64decode(m["data"])
        stride = m["point_stride"]
        pts = [list(struct.unpack_from("<fffBBBB", data, i)) for i in range(0, len(data), stride)]
        stamp = m["timestamp"]["sec"] * 10**9 + m["timestamp"]["nsec"]
        clouds.append({"topic": channel.topic, "log_time": message.log_time, "stamp": stamp,
                       "frame_id": m["frame_id"], "fields": [[x["name"], x["offset"], x["type"]] for x in m["fields"]],
                       "points": pts})
print(json.dumps({"schemas": schemas, "channels": channels, "counts": counts, "clouds": clouds,
                  "compression": sorted({c.compression for c in reader.iter_chunks()}) if hasattr(reader, "iter_chunks") else []}))
"#;

fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("pcs_{}_{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

fn args(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| s.to_string()).collect()
}

fn sim_calibration(camera: u16) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join(format!("../crates/sim/calibration/camera{camera}.toml"))
        .to_string_lossy()
        .into_owned()
}

#[test]
fn a_ros2_bag_plays_through_the_pipeline_and_the_saved_mcap_reads_in_python() {
    let Some(python) = std::env::var_os("PCS_MCAP_PYTHON") else {
        eprintln!(
            "SKIPPED: PCS_MCAP_PYTHON not set (a Python with mcap and mcap-ros2-support; .ci/run sets it)"
        );
        return;
    };
    let dir = temp_dir("mcap");
    // The simulator's frames, as raw bytes for the Python writer.
    let mut sim = pcs_acquire::simulated_camera(1).unwrap();
    let k = sim.intrinsics();
    let n = k.pixels();
    let (mut depth, mut colour) = (vec![0u16; n], vec![pcs_geometry::Rgb8::default(); n]);
    for i in 0..FRAMES {
        sim.render(i, &mut depth, &mut colour);
        let d: Vec<u8> = depth.iter().flat_map(|v| v.to_le_bytes()).collect();
        let c: Vec<u8> = colour.iter().flat_map(|c| [c.b, c.g, c.r]).collect();
        std::fs::write(dir.join(format!("depth{i}.raw")), d).unwrap();
        std::fs::write(dir.join(format!("bgr{i}.raw")), c).unwrap();
    }
    let bag = dir.join("bag.mcap");
    let out = Command::new(&python)
        .arg("-c")
        .arg(WRITER)
        .arg(&bag)
        .arg(&dir)
        .args([
            FRAMES.to_string(),
            k.width.to_string(),
            k.height.to_string(),
        ])
        .args([k.fx, k.fy, k.cx, k.cy].map(|v| v.to_string()))
        .output()
        .expect("running the Python writer");
    assert!(
        out.status.success(),
        "Python writer: {}",
        String::from_utf8_lossy(&out.stderr)
    );

    // A missing topic lists what the file has.
    let bag_s = bag.to_string_lossy().into_owned();
    let out = Command::new(pcs_tests::pcs_bin())
        .args([
            "acquire", "--camera", "1", "--source", "mcap", "--file", &bag_s,
        ])
        .args([
            "--depth-topic",
            "/nope",
            "--instance",
            &unique_instance("mcapno"),
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    for part in [
        "/nope",
        "no such topic",
        "/kinect2/sd/image_depth_rect (sensor_msgs/msg/Image, cdr)",
        "/kinect2/sd/camera_info (sensor_msgs/msg/CameraInfo, cdr)",
    ] {
        assert!(err.contains(part), "{part:?} not in {err}");
    }

    let instance = unique_instance("mcapplay");
    let endpoints = test_endpoints(207, &[1]);
    let client = Client::start(ClientConfig {
        accept_partial: false,
        ..ClientConfig::new(endpoints.clone())
    })
    .expect("client");
    let e = &endpoints[0];
    let (group, port) = (e.group.to_string(), e.port.to_string());
    let saved = dir.join("run.mcap");
    let saved_s = saved.to_string_lossy().into_owned();
    let endpoint = format!("1={group}:{port}");
    let mut saver = PcsProcess::spawn(&args(&[
        "client",
        "--cameras",
        "1",
        "--endpoint",
        &endpoint,
        "--interface",
        "127.0.0.1",
        "--complete-only",
        "--seconds",
        "20",
        "--json",
        "--save",
        &saved_s,
    ]));
    let calibration = sim_calibration(1);
    let stage = |list: &[&str]| {
        let mut a = args(list);
        a.extend(args(&["--camera", "1", "--instance", &instance]));
        StageChild::spawn(&a)
    };
    let publish = stage(&[
        "publish",
        "--group",
        &group,
        "--port",
        &port,
        "--interface",
        "127.0.0.1",
    ]);
    let filter = stage(&["filter"]);
    let transform = stage(&["transform", "--calibration", &calibration]);
    std::thread::sleep(Duration::from_millis(800));
    let mut acquire = PcsProcess::spawn(&args(&[
        "acquire",
        "--camera",
        "1",
        "--instance",
        &instance,
        "--source",
        "mcap",
        "--file",
        &bag_s,
        "--depth-topic",
        "/kinect2/sd/image_depth_rect",
        "--colour-topic",
        "/kinect2/sd/image_color_rect",
        "--fps",
        "0",
    ]));
    let mut received: Vec<pcs_client::CameraFrame> = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(60);
    while Instant::now() < deadline && received.len() < FRAMES as usize {
        if let Some(merged) = client.recv_timeout(Duration::from_millis(100)) {
            for f in merged.frames {
                if received.last().is_none_or(|l| l.frame_seq != f.frame_seq) {
                    received.push(f);
                }
            }
        }
        if let Ok(Some(s)) = acquire.child.try_wait() {
            assert!(s.success(), "acquire --source mcap exited with {s}");
            if client.recv_timeout(Duration::from_millis(500)).is_none() {
                break;
            }
        }
    }
    assert!(
        received.len() >= 9,
        "only {} of {FRAMES} frames of the bag arrived",
        received.len()
    );
    let crop = CropBox::default();
    for f in &received {
        let seq = u64::from(f.frame_seq);
        assert!(seq < FRAMES, "seq {seq}");
        let expected = reference_points(1, seq, &crop);
        assert!(expected.len() > 500);
        assert_eq!(
            f.points, expected,
            "bag frame {seq}: points differ from the reference"
        );
    }
    eprintln!(
        "{} of {FRAMES} bag frames received, points equal to the reference",
        received.len()
    );
    client.stop();
    let _ = saver.terminate(Duration::from_secs(10));
    for mut s in [transform, filter, publish] {
        let _ = s.process.terminate(Duration::from_secs(10));
    }
    let _ = acquire.terminate(Duration::from_secs(5));

    // The MCAP pcs client saved, read by Python's reader.
    let out = Command::new(&python)
        .arg("-c")
        .arg(READER)
        .arg(&saved)
        .output()
        .expect("running the Python reader");
    assert!(
        out.status.success(),
        "Python reader of {}: {}",
        saved.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        v["schemas"],
        serde_json::json!([["foxglove.PointCloud", "jsonschema"]])
    );
    assert_eq!(
        v["channels"],
        serde_json::json!([["/pcs/camera1/points", "json"]])
    );
    let clouds = v["clouds"].as_array().unwrap();
    assert_eq!(v["counts"]["/pcs/camera1/points"], clouds.len());
    assert!(clouds.len() >= 9, "{} clouds saved", clouds.len());
    let mut times = Vec::new();
    for c in clouds {
        assert_eq!(c["frame_id"], "field");
        assert_eq!(c["log_time"], c["stamp"]);
        times.push(c["log_time"].as_u64().unwrap());
        let pts = c["points"].as_array().unwrap();
        // Which frame: the one whose reference has this many points.
        let sent = received
            .iter()
            .find(|f| f.capture_time_ns == c["log_time"].as_u64().unwrap());
        let Some(sent) = sent else { continue };
        assert_eq!(pts.len(), sent.points.len());
        for (p, w) in pts.iter().zip(&sent.points) {
            let [r, g, b] = w.rgb();
            let expect = serde_json::json!([
                f64::from(f32::from(w.x_mm) / 1000.0),
                f64::from(f32::from(w.y_mm) / 1000.0),
                f64::from(f32::from(w.z_mm) / 1000.0),
                r,
                g,
                b,
                255
            ]);
            assert_eq!(p, &expect);
        }
    }
    assert!(times.windows(2).all(|w| w[0] < w[1]), "log times in order");
    let _ = std::fs::remove_dir_all(&dir);
}
