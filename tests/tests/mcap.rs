//! MCAP in and out against the ecosystem's Python readers and writers
//! (`mcap`, `mcap-ros2-support` from PyPI; `.ci/run` installs them and
//! names the Python in `PCS_MCAP_PYTHON`, which makes this test required
//! there; without it the test says loudly that it skipped).
//!
//! In: Python writes a ROS 2 bag (CDR `sensor_msgs/msg/Image` depth 16UC1
//! mm on even frames and 32FC1 metres on odd ones, colour bgr8, `sensor_msgs/msg/CameraInfo`) of the simulator's frames
//! rendered here; `pcs acquire --source mcap` plays it through transform,
//! filter and publish to a loopback client, and every frame received equals
//! the in-process reference for that depth. Out: `pcs client --save
//! run.mcap` beside it; Python's reader finds the schema, the channel, log
//! times and a point cloud equal to what was sent.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use pcs_client::{Client, ClientConfig};
use pcs_geometry::CropBox;
use pcs_tests::{
    PcsProcess, StagesAfterAcquire, args, reference_points, sim_calibration, temp_dir,
    test_endpoints, unique_instance,
};

const FRAMES: u64 = 12;

const WRITER: &str = r#"
import struct, sys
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
        # Odd frames as 32FC1 metres (no reading: NaN), even ones 16UC1 mm:
        # both of the drivers' depth encodings through the same pipeline.
        if i % 2 == 1:
            mm = struct.unpack(f"<{w * h}H", depth)
            depth = struct.pack(f"<{w * h}f", *[d / 1000.0 if d else float("nan") for d in mm])
        writer.write_message("/kinect2/sd/image_depth_rect", image, {"header": header, "height": h, "width": w,
            "encoding": "32FC1" if i % 2 else "16UC1", "is_bigendian": 0, "step": w * (4 if i % 2 else 2), "data": depth}, t, t)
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

/// The Python with `mcap` and `mcap-ros2-support`, or `None` after saying
/// loudly that the test skips.
fn mcap_python() -> Option<std::ffi::OsString> {
    let python = std::env::var_os("PCS_MCAP_PYTHON");
    if python.is_none() {
        eprintln!(
            "SKIPPED: PCS_MCAP_PYTHON not set (a Python with mcap and mcap-ros2-support; .ci/run sets it)"
        );
    }
    python
}

#[test]
fn a_ros2_bag_plays_through_the_pipeline_and_the_saved_mcap_reads_in_python() {
    let Some(python) = mcap_python() else {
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
    let stages = StagesAfterAcquire::spawn(&instance, 1, e, &sim_calibration(1));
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
    stages.stop();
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

/// Every message of an MCAP file as Python's reader sees it, bytes fields
/// replaced by their CRC32.
const IMAGE_READER: &str = r#"
import base64, json, sys, zlib
from mcap.reader import make_reader
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f)
    summary = reader.get_summary()
    channels = sorted({(c.topic, summary.schemas[c.schema_id].name, summary.schemas[c.schema_id].encoding,
                        c.message_encoding) for c in summary.channels.values()})
    counts = {summary.channels[k].topic: v for k, v in summary.statistics.channel_message_counts.items()}
    messages = []
    for schema, channel, message in reader.iter_messages():
        m = json.loads(message.data)
        if "data" in m:
            m["crc"] = zlib.crc32(base64.b64decode(m.pop("data")))
        messages.append({"topic": channel.topic, "log_time": message.log_time, "m": m})
print(json.dumps({"channels": channels, "counts": counts, "messages": messages}))
"#;

fn python_read(python: &std::ffi::OsStr, file: &Path) -> serde_json::Value {
    let out = Command::new(python)
        .arg("-c")
        .arg(IMAGE_READER)
        .arg(file)
        .output()
        .expect("running the Python reader");
    assert!(
        out.status.success(),
        "Python reader of {}: {}",
        file.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn depth_crc(depth: &[u16]) -> u32 {
    let bytes: Vec<u8> = depth.iter().flat_map(|d| d.to_le_bytes()).collect();
    crc32fast::hash(&bytes)
}

fn colour_crc(colour: &[pcs_geometry::Rgb8]) -> u32 {
    let bytes: Vec<u8> = colour.iter().flat_map(|c| [c.r, c.g, c.b]).collect();
    crc32fast::hash(&bytes)
}

/// The messages of `topic`, in file order.
fn on_topic<'a>(v: &'a serde_json::Value, topic: &str) -> Vec<&'a serde_json::Value> {
    v["messages"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|m| m["topic"] == topic)
        .collect()
}

/// A camera's MCAP as `pcs record --format mcap` and `pcs export` write it:
/// the channels, one calibration and pose, and per frame depth and colour.
fn assert_camera_mcap(v: &serde_json::Value, frames: usize) {
    assert_eq!(
        v["channels"],
        serde_json::json!([
            [
                "/pcs/camera1/camera_info",
                "foxglove.CameraCalibration",
                "jsonschema",
                "json"
            ],
            [
                "/pcs/camera1/colour",
                "foxglove.RawImage",
                "jsonschema",
                "json"
            ],
            [
                "/pcs/camera1/depth",
                "foxglove.RawImage",
                "jsonschema",
                "json"
            ],
            ["/tf", "foxglove.FrameTransform", "jsonschema", "json"],
        ])
    );
    for (topic, n) in [
        ("/pcs/camera1/depth", frames),
        ("/pcs/camera1/colour", frames),
        ("/pcs/camera1/camera_info", 1),
        ("/tf", 1),
    ] {
        assert_eq!(v["counts"][topic], n, "{topic}");
    }
    let calibration = pcs_geometry::CalibrationFile::load(Path::new(&sim_calibration(1))).unwrap();
    let k = calibration.intrinsics;
    let info = &on_topic(v, "/pcs/camera1/camera_info")[0]["m"];
    assert_eq!(
        info["K"],
        serde_json::json!([k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0])
    );
    let tf = &on_topic(v, "/tf")[0]["m"];
    assert_eq!(
        (&tf["parent_frame_id"], &tf["child_frame_id"]),
        (&serde_json::json!("field"), &serde_json::json!("camera1"))
    );
    let t = calibration
        .pose()
        .unwrap()
        .field_from_camera
        .translation
        .vector
        / 1000.0;
    for (axis, want) in [("x", t.x), ("y", t.y), ("z", t.z)] {
        assert!((tf["translation"][axis].as_f64().unwrap() - want).abs() < 1e-12);
    }
    for (topic, encoding, step) in [
        ("/pcs/camera1/depth", "16UC1", 1024),
        ("/pcs/camera1/colour", "rgb8", 1536),
    ] {
        for m in on_topic(v, topic) {
            let s = &m["m"];
            assert_eq!(
                (&s["encoding"], &s["width"], &s["height"], &s["step"]),
                (
                    &serde_json::json!(encoding),
                    &serde_json::json!(512),
                    &serde_json::json!(424),
                    &serde_json::json!(step)
                )
            );
            let stamp = s["timestamp"]["sec"].as_u64().unwrap() * 1_000_000_000
                + s["timestamp"]["nsec"].as_u64().unwrap();
            assert_eq!(
                m["log_time"], stamp,
                "{topic}: log time is the capture time"
            );
        }
    }
}

/// Writes `frames` simulated frames of camera 1 as a pcs recording with its
/// calibration; returns each frame's (capture time, depth CRC, colour CRC).
fn sim_recording(path: &Path, frames: u64) -> Vec<(u64, u32, u32)> {
    let calibration = sim_calibration(1);
    let text = std::fs::read_to_string(&calibration).unwrap();
    let k = pcs_geometry::CalibrationFile::parse(&text)
        .unwrap()
        .intrinsics;
    let header = pcs_formats::recording::RecordingHeader {
        camera_id: 1,
        width: 512,
        height: 424,
        fx: k.fx,
        fy: k.fy,
        cx: k.cx,
        cy: k.cy,
        frame_rate: 30.0,
        calibration_toml: text,
        ..Default::default()
    };
    let mut w = pcs_formats::recording::RecordingWriter::create(path, header, true).unwrap();
    let mut sim = pcs_acquire::simulated_camera(1).unwrap();
    let n = 512 * 424;
    let (mut depth, mut colour) = (vec![0u16; n], vec![pcs_geometry::Rgb8::default(); n]);
    let mut sent = Vec::new();
    for i in 0..frames {
        sim.render(i, &mut depth, &mut colour);
        let time = 1_700_000_000_000_000_000 + i * 33_333_333;
        let rgb: Vec<[u8; 3]> = colour.iter().map(|c| [c.r, c.g, c.b]).collect();
        w.append(i, time, &depth, &rgb).unwrap();
        sent.push((time, depth_crc(&depth), colour_crc(&colour)));
    }
    w.finish().unwrap();
    sent
}

/// `pcs export --recording REC --out OUT`.
fn export(rec: &Path, out: &Path) {
    let run = Command::new(pcs_tests::pcs_bin())
        .arg("export")
        .arg("--recording")
        .arg(rec)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "pcs export: {}",
        String::from_utf8_lossy(&run.stderr)
    );
}

#[test]
fn record_and_export_write_mcap_the_python_reader_reads() {
    let Some(python) = mcap_python() else {
        return;
    };
    let dir = temp_dir("mcapout");

    // pcs export of a recording: every frame, bit for bit, at its time.
    let rec = dir.join("cam1.pcsrec");
    let sent = sim_recording(&rec, 4);
    let exported = dir.join("cam1.mcap");
    export(&rec, &exported);
    let v = python_read(&python, &exported);
    assert_camera_mcap(&v, sent.len());
    let depth = on_topic(&v, "/pcs/camera1/depth");
    let colour = on_topic(&v, "/pcs/camera1/colour");
    for (i, &(time, d, c)) in sent.iter().enumerate() {
        assert_eq!(depth[i]["log_time"], time, "frame {i}");
        assert_eq!(depth[i]["m"]["crc"], d, "frame {i}: depth");
        assert_eq!(colour[i]["log_time"], time, "frame {i}");
        assert_eq!(colour[i]["m"]["crc"], c, "frame {i}: colour");
    }

    // pcs record --format mcap of a running simulated camera.
    let recorded = dir.join("live.mcap");
    let calibration = sim_calibration(1);
    pcs_tests::record(
        "mcaprec",
        &recorded,
        5,
        &[],
        &["--format", "mcap", "--calibration", &calibration],
    );
    let v = python_read(&python, &recorded);
    assert_camera_mcap(&v, 5);
    // Simulator frames in order (a loaded machine may drop one at the
    // hop, which record counts), depth and colour bit for bit.
    let mut sim = pcs_acquire::simulated_camera(1).unwrap();
    let n = 512 * 424;
    let (mut d, mut c) = (vec![0u16; n], vec![pcs_geometry::Rgb8::default(); n]);
    let depth = on_topic(&v, "/pcs/camera1/depth");
    let colour = on_topic(&v, "/pcs/camera1/colour");
    let mut next = 0;
    for (i, (dm, cm)) in depth.iter().zip(&colour).enumerate() {
        let seq = (next..next + 60)
            .find(|&seq| {
                sim.render(seq, &mut d, &mut c);
                dm["m"]["crc"] == depth_crc(&d)
            })
            .unwrap_or_else(|| panic!("recorded depth {i} is no simulator frame from {next} on"));
        assert_eq!(
            cm["m"]["crc"],
            colour_crc(&c),
            "recorded colour {i} (seq {seq})"
        );
        assert_eq!(dm["log_time"], cm["log_time"]);
        next = seq + 1;
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A bag cut short plays every frame before the cut and then fails naming
/// the file, the message and the topic; what it played stays delivered (a
/// `pcs record` beside it has those frames).
#[test]
fn a_cut_bag_plays_to_the_cut_then_fails_clearly() {
    let dir = temp_dir("mcapcut");
    let rec = dir.join("cam1.pcsrec");
    let sent = sim_recording(&rec, 10);
    let whole = dir.join("whole.mcap");
    export(&rec, &whole);
    // 4 MiB chunks of about three frames: the cut loses the last ones.
    let bytes = std::fs::read(&whole).unwrap();
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 3 / 4]).unwrap();

    let instance = unique_instance("mcapcut");
    let delivered = dir.join("delivered.pcsrec");
    let delivered_s = delivered.to_string_lossy().into_owned();
    let mut tap = PcsProcess::spawn(&args(&[
        "record",
        "--camera",
        "1",
        "--out",
        &delivered_s,
        "--instance",
        &instance,
    ]));
    std::thread::sleep(Duration::from_millis(800));
    let cut_s = cut.to_string_lossy().into_owned();
    let out = Command::new(pcs_tests::pcs_bin())
        .args(args(&[
            "acquire",
            "--camera",
            "1",
            "--instance",
            &instance,
            "--source",
            "mcap",
            "--file",
            &cut_s,
            "--depth-topic",
            "/pcs/camera1/depth",
            "--colour-topic",
            "/pcs/camera1/colour",
        ]))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "a cut bag is an error: {err}");
    assert!(!err.contains("panicked"), "{err}");
    for part in [
        cut_s.as_str(),
        "message ",
        "topic /pcs/camera1/",
        "--depth-topic /pcs/camera1/depth",
    ] {
        assert!(err.contains(part), "{part:?} not in {err}");
    }
    std::thread::sleep(Duration::from_millis(500));
    assert!(
        tap.terminate(Duration::from_secs(10))
            .is_some_and(|s| s.success())
    );
    pcs_tests::remove_instance_domain(&instance);
    let (_, frames, error) = pcs_formats::recording::read_all(&delivered).unwrap();
    assert!(error.is_none(), "{error:?}");
    assert!(
        (1..sent.len()).contains(&frames.len()),
        "{} of {} frames before the cut delivered",
        frames.len(),
        sent.len()
    );
    for (f, &(_, d, _)) in frames.iter().zip(&sent) {
        assert_eq!(
            depth_crc(&f.depth_mm),
            d,
            "delivered frame {}",
            f.frame_number
        );
    }
    eprintln!(
        "{} of {} frames played before the cut; error: {}",
        frames.len(),
        sent.len(),
        err.trim()
    );
    let _ = std::fs::remove_dir_all(&dir);
}
