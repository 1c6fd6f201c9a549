//! Runs every case of docs/BAD-INPUT.md and checks what the table says:
//! a non-zero exit, no panic, a message containing each quoted fragment of
//! the case's row, and an existing output file left exactly as it was.
//! Every case here has a row there and every row a case here.

use std::collections::BTreeMap;
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::Command;

use pcs_formats::recording::{RecordingHeader, RecordingWriter};

const PROTECTED: &[u8] = b"an earlier result that must survive\n";

/// One case: how to run it and which output must stay untouched.
enum Run {
    Pcs(Vec<String>),
    /// `pcs` with these environment variables set.
    PcsWithEnv(Vec<String>, Vec<(&'static str, String)>),
    /// A library call for files no command reads yet; returns the error.
    Library(Box<dyn Fn() -> String>),
}

/// The rows of the table: case name -> fragments of the message.
fn table() -> BTreeMap<String, Vec<String>> {
    let doc = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/BAD-INPUT.md"),
    )
    .unwrap();
    let mut rows = BTreeMap::new();
    for line in doc.lines().filter(|l| l.starts_with("| `")) {
        let cells: Vec<&str> = line.split(" | ").collect();
        let name = cells[0]
            .trim_start_matches("| ")
            .trim_matches('`')
            .to_string();
        let last = cells.last().unwrap().trim_end_matches(" |");
        let fragments: Vec<String> = last
            .split('`')
            .enumerate()
            .filter(|(i, _)| i % 2 == 1)
            .map(|(_, f)| f.to_string())
            .collect();
        assert!(!fragments.is_empty(), "row {name} quotes no fragment");
        assert!(
            rows.insert(name.clone(), fragments).is_none(),
            "row {name} twice"
        );
    }
    rows
}

struct Fixtures {
    dir: PathBuf,
}

impl Fixtures {
    fn new() -> Fixtures {
        let dir = std::env::temp_dir().join(format!("pcs-bad-input-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Fixtures { dir }
    }

    fn path(&self, name: &str) -> String {
        self.dir.join(name).to_str().unwrap().to_string()
    }

    fn write(&self, name: &str, bytes: impl AsRef<[u8]>) -> String {
        std::fs::write(self.dir.join(name), bytes).unwrap();
        self.path(name)
    }
}

/// An MCAP file with one depth image and its calibration, as `pcs record
/// --format mcap` writes them.
fn good_mcap(f: &Fixtures) -> String {
    let path = f.path("mcap-good.mcap");
    let mut w = pcs_formats::mcap::McapWriter::create(&path, true).unwrap();
    w.raw_image(
        "/pcs/camera1/depth",
        "camera1",
        1,
        pcs_formats::foxglove::ImageLayout {
            width: 4,
            height: 2,
            encoding: "16UC1",
            step: 8,
        },
        &[0; 16],
    )
    .unwrap();
    w.camera_calibration(
        "/pcs/camera1/camera_info",
        "camera1",
        1,
        4,
        2,
        [2.0, 2.0, 2.0, 1.0],
    )
    .unwrap();
    w.finish().unwrap();
    path
}

impl Drop for Fixtures {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn pcs(args: &[&str]) -> std::process::Output {
    pcs_with_env(args, &[])
}

fn pcs_with_env(args: &[&str], env: &[(&str, String)]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_pcs"))
        .args(args)
        .envs(env.iter().map(|(k, v)| (k, v)))
        .output()
        .expect("running pcs")
}

/// Cases that describe a build with (`true`) or without (`false`) a
/// device feature, skipped in the other build.
const FEATURE_CASES: &[(&str, pcs_acquire::SourceKind, bool)] = &[
    (
        "deploy-kinect2-no-feature",
        pcs_acquire::SourceKind::Kinect2,
        false,
    ),
    (
        "deploy-kinect1-no-feature",
        pcs_acquire::SourceKind::Kinect1,
        false,
    ),
    ("kinect1-no-library", pcs_acquire::SourceKind::Kinect1, true),
    // Both assume no Kinect v2 is plugged in and libfreenect2 has no CUDA
    // (true of CI and of the machines the tests run on).
    ("kinect2-no-device", pcs_acquire::SourceKind::Kinect2, true),
    (
        "kinect2-pipeline-not-built",
        pcs_acquire::SourceKind::Kinect2,
        true,
    ),
    (
        "record-raw-no-feature",
        pcs_acquire::SourceKind::Kinect2,
        false,
    ),
    (
        "record-raw-no-device",
        pcs_acquire::SourceKind::Kinect2,
        true,
    ),
];

fn args(a: &[&str]) -> Run {
    Run::Pcs(a.iter().map(|s| s.to_string()).collect())
}

/// A 2 × 1 recording of one frame: header 72 bytes, frame 46 bytes.
fn recording() -> Vec<u8> {
    let header = RecordingHeader {
        camera_id: 1,
        width: 2,
        height: 1,
        ..Default::default()
    };
    let mut w = RecordingWriter::new(Vec::new(), "rec", header).unwrap();
    w.append(7, 1_000, &[1500, 0], &[[1, 2, 3], [4, 5, 6]])
        .unwrap();
    w.finish().unwrap()
}

/// An MCAP file of 12 depth images of 512 × 424 (three 4 MiB chunks) and
/// their calibration, cut in its last chunk: the first frames play.
fn cut_mcap(f: &Fixtures) -> String {
    let whole = f.path("mcap-whole.mcap");
    let mut w = pcs_formats::mcap::McapWriter::create(&whole, true).unwrap();
    w.camera_calibration(
        "/pcs/camera1/camera_info",
        "camera1",
        1,
        512,
        424,
        [365.0, 365.0, 256.0, 212.0],
    )
    .unwrap();
    let depth: Vec<u8> = (0..512 * 424u32)
        .flat_map(|i| (1000 + (i % 997) as u16).to_le_bytes())
        .collect();
    for i in 0..12 {
        w.raw_image(
            "/pcs/camera1/depth",
            "camera1",
            1 + i * 33_333_333,
            pcs_formats::foxglove::ImageLayout {
                width: 512,
                height: 424,
                encoding: "16UC1",
                step: 1024,
            },
            &depth,
        )
        .unwrap();
    }
    w.finish().unwrap();
    let bytes = std::fs::read(&whole).unwrap();
    f.write("mcap-cut.mcap", &bytes[..bytes.len() * 9 / 10])
}

/// A raw Kinect v2 recording of `frames` all-zero packets without JPEG,
/// of the synthetic camera with seed 1 and no serial or description: its
/// header is 3 043 556 bytes, each frame 2 985 028.
fn raw_recording(frames: u32) -> Vec<u8> {
    use pcs_formats::kinect2_raw::{DEPTH_PACKET_BYTES, RawFrameInfo, RawRecordingWriter};
    let mut camera = pcs_acquire::kinect2::raw::synthetic_camera(1, 1);
    camera.serial.clear();
    camera.description.clear();
    let mut w = RawRecordingWriter::new(Vec::new(), "mem", &camera).unwrap();
    for seq in 0..frames {
        let info = RawFrameInfo {
            seq: u64::from(seq),
            capture_time_ns: 1_797_000_000_000_000_000 + u64::from(seq) * 33_333_333,
            ..RawFrameInfo::default()
        };
        w.append(&info, &vec![0; DEPTH_PACKET_BYTES], &[]).unwrap();
    }
    let bytes = w.finish().unwrap();
    assert_eq!(bytes.len(), 3_043_556 + 2_985_028 * frames as usize);
    bytes
}

/// `bytes` with `value` written at `offset`.
fn patched(mut bytes: Vec<u8>, offset: usize, value: &[u8]) -> Vec<u8> {
    bytes[offset..offset + value.len()].copy_from_slice(value);
    bytes
}

/// An 8-bit greyscale 2 × 2 PNG (written with Python's zlib; pcs has no
/// PNG encoder of its own to make it with).
const PNG_8_BIT: &[u8] = &[
    137, 80, 78, 71, 13, 10, 26, 10, 0, 0, 0, 13, 73, 72, 68, 82, 0, 0, 0, 2, 0, 0, 0, 2, 8, 0, 0,
    0, 0, 87, 221, 82, 248, 0, 0, 0, 14, 73, 68, 65, 84, 120, 156, 99, 96, 100, 98, 96, 102, 1, 0,
    0, 29, 0, 11, 13, 181, 82, 6, 0, 0, 0, 0, 73, 69, 78, 68, 174, 66, 96, 130,
];

/// A valid 2×2 16-bit depth PNG (1 m everywhere).
fn png_16_bit() -> Vec<u8> {
    let mut bytes = Vec::new();
    let mut enc = png::Encoder::new(&mut bytes, 2, 2);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(png::BitDepth::Sixteen);
    let pixels: Vec<u8> = [1000u16; 4].iter().flat_map(|d| d.to_be_bytes()).collect();
    let mut writer = enc.write_header().unwrap();
    writer.write_image_data(&pixels).unwrap();
    writer.finish().unwrap();
    bytes
}

fn scale_first_rotation_entry(calibration: &str) -> String {
    let start = calibration.find("rotation = [[").unwrap() + "rotation = [[".len();
    let end = start + calibration[start..].find(',').unwrap();
    format!("{}1.5{}", &calibration[..start], &calibration[end..])
}

#[test]
fn every_bad_input_case_fails_with_its_documented_message() {
    let f = Fixtures::new();
    let good = pcs(&["sim-calibration", "--camera", "1"]);
    assert!(good.status.success());
    let good = String::from_utf8(good.stdout).unwrap();
    let tr = |file: &str| -> Run {
        args(&[
            "transform",
            "--camera",
            "1",
            "--calibration",
            file,
            "--instance",
            "bad_input_tr",
        ])
    };
    let existing_pcd = f.write("existing.pcd", PROTECTED);
    let existing_rec = f.write("existing.pcsrec", PROTECTED);
    let export_rec = |file: &str, frame: &str| -> Run {
        args(&[
            "export",
            "--recording",
            file,
            "--frame",
            frame,
            "--fx",
            "1",
            "--fy",
            "1",
            "--cx",
            "1",
            "--cy",
            "1",
            "--out",
            &existing_pcd,
        ])
    };
    let export_depth = |file: &str, out: &str| -> Run {
        args(&[
            "export", "--depth", file, "--fx", "1", "--fy", "1", "--cx", "1", "--cy", "1", "--out",
            out,
        ])
    };
    let key_short = f.write("key-short.key", b"too short");
    let publish = |more: &[&str]| -> Run {
        let mut a = vec!["publish", "--camera", "1", "--instance", "bad_input_pub"];
        a.extend_from_slice(more);
        args(&a)
    };
    let record = |more: &[&str]| -> Run {
        let mut a = vec![
            "record",
            "--camera",
            "1",
            "--out",
            &existing_rec,
            "--instance",
            "bad_input_rec",
        ];
        a.extend_from_slice(more);
        args(&a)
    };
    let rec = recording();
    let mut crc = rec.clone();
    crc[72 + 32] ^= 0xff;
    let library = |path: String, read: fn(&str) -> Option<String>| -> Run {
        Run::Library(Box::new(move || {
            read(&path).expect("the file was accepted")
        }))
    };
    let pcd = |p: &str| pcs_formats::pcd::read(p).err().map(|e| e.to_string());
    let ply = |p: &str| pcs_formats::ply::read(p).err().map(|e| e.to_string());
    // A plain socket (no SO_REUSEADDR) holds the port.
    let holder = UdpSocket::bind("0.0.0.0:0").unwrap();
    let port = holder.local_addr().unwrap().port().to_string();
    let endpoint = format!("1=239.255.203.2:{port}");
    // And a listener the Foxglove endpoint's port.
    let tcp_holder = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let tcp_port = tcp_holder.local_addr().unwrap().port().to_string();

    let raw_two = raw_recording(2);
    // Never made: each of its cases fails before writing.
    let record_raw_out = f.path("record-raw.pcsraw");
    let replay = |file: &str| {
        args(&[
            "acquire",
            "--camera",
            "1",
            "--source",
            "replay",
            "--recording",
            file,
            "--fps",
            "1000",
            "--instance",
            "bad_input_a",
        ])
    };
    let cal_bad_value = f.write(
        "cal-bad-value.toml",
        good.replace("width = 512", "width = 4096"),
    );
    // Deployment files: one sim camera that is right, then the mistake.
    let cal_good = f.write("camera1.toml", &good);
    let up_config = |name: &str, text: &str| -> Run {
        let file = f.write(name, text);
        args(&["up", "--config", &file, "--instance", "bad_input_up"])
    };
    let sim_camera = "[[camera]]\nid = 1\nsource = \"sim\"\n";
    let vision_config = |name: &str, text: &str| {
        args(&[
            "vision",
            "--seconds",
            "1",
            "--vision-config",
            &f.write(name, text),
        ])
    };
    let cases: Vec<(&str, Run)> = vec![
        ("cal-missing", tr(&f.path("missing.toml"))),
        (
            "cal-malformed",
            tr(&f.write("cal-malformed.toml", "not = toml = [")),
        ),
        (
            "cal-unknown-key",
            tr(&f.write("cal-unknown-key.toml", good.replace("fy = ", "fyy = "))),
        ),
        (
            "cal-missing-key",
            tr(&f.write("cal-missing-key.toml", good.replace("fx = ", "# fx = "))),
        ),
        ("cal-bad-value", tr(&cal_bad_value)),
        (
            "cal-wrong-type",
            tr(&f.write(
                "cal-wrong-type.toml",
                good.replacen("fx = ", "fx = \"fast\" #", 1),
            )),
        ),
        (
            "cal-not-orthonormal",
            tr(&f.write(
                "cal-not-orthonormal.toml",
                scale_first_rotation_entry(&good),
            )),
        ),
        (
            "cal-metres",
            tr(&f.write(
                "cal-metres.toml",
                good.replace("translation_mm = [", "translation_mm = [2.8, 2.0, 1.0] #["),
            )),
        ),
        (
            "crop-min-above-max",
            args(&[
                "filter",
                "--camera",
                "1",
                "--crop-length-mm=-5",
                "--instance",
                "bad_input_f",
            ]),
        ),
        (
            "crop-height-below-floor",
            args(&[
                "filter",
                "--camera",
                "1",
                "--floor-mm",
                "100",
                "--max-height-mm",
                "50",
                "--instance",
                "bad_input_f",
            ]),
        ),
        (
            "background-not-a-background",
            args(&[
                "filter",
                "--camera",
                "1",
                "--background",
                &f.write("bg-text.pcsbg", "hello, not a background"),
                "--instance",
                "bad_input_f",
            ]),
        ),
        (
            "outlier-neighbours-out-of-range",
            args(&[
                "filter",
                "--camera",
                "1",
                "--outlier-min-neighbours",
                "9",
                "--instance",
                "bad_input_f",
            ]),
        ),
        (
            "crop-out-of-range",
            args(&[
                "filter",
                "--camera",
                "1",
                "--crop-width-mm",
                "70000",
                "--instance",
                "bad_input_f",
            ]),
        ),
        (
            "mcap-missing-topic",
            args(&[
                "acquire",
                "--camera",
                "1",
                "--source",
                "mcap",
                "--file",
                &good_mcap(&f),
                "--depth-topic",
                "/nope",
                "--instance",
                "bad_input_a",
            ]),
        ),
        (
            "mcap-not-mcap",
            args(&[
                "acquire",
                "--camera",
                "1",
                "--source",
                "mcap",
                "--file",
                &f.write("mcap-text.mcap", "hello, not an MCAP file"),
                "--depth-topic",
                "/pcs/camera1/depth",
                "--instance",
                "bad_input_a",
            ]),
        ),
        (
            "mcap-cut",
            args(&[
                "acquire",
                "--camera",
                "1",
                "--source",
                "mcap",
                "--file",
                &cut_mcap(&f),
                "--depth-topic",
                "/pcs/camera1/depth",
                "--instance",
                "bad_input_a",
            ]),
        ),
        (
            "record-raw-no-feature",
            args(&["record", "--raw", "--camera", "1", "--out", &record_raw_out]),
        ),
        (
            "record-raw-no-device",
            args(&[
                "record",
                "--raw",
                "--camera",
                "1",
                "--out",
                &record_raw_out,
                "--instance",
                "bad_input_a",
            ]),
        ),
        (
            "record-raw-needs-pcs",
            args(&[
                "acquire",
                "--camera",
                "1",
                "--source",
                "kinect2",
                "--record-raw",
                &record_raw_out,
            ]),
        ),
        (
            "kinect2-exposure-range",
            args(&[
                "acquire",
                "--camera",
                "1",
                "--source",
                "kinect2",
                "--colour-exposure-ms",
                "70",
            ]),
        ),
        (
            "decode-threads-range",
            args(&[
                "acquire",
                "--camera",
                "1",
                "--source",
                "kinect2",
                "--pipeline",
                "pcs",
                "--decode-threads",
                "3",
            ]),
        ),
        (
            "decode-threads-needs-pcs",
            args(&[
                "acquire",
                "--camera",
                "1",
                "--source",
                "kinect2",
                "--decode-threads",
                "2",
            ]),
        ),
        (
            "decode-threads-pipeline-bench",
            args(&["bench", "--decode-threads", "2", "--seconds", "1"]),
        ),
        (
            "decode-threads-not-raw",
            args(&[
                "acquire",
                "--camera",
                "1",
                "--source",
                "replay",
                "--recording",
                &f.write("decode-threads.pcsrec", &rec),
                "--decode-threads",
                "2",
            ]),
        ),
        (
            "raw-truncated",
            replay(&f.write("raw-truncated.pcsraw", &raw_two[..raw_two.len() - 10])),
        ),
        (
            "raw-bad-magic",
            replay(&f.write("raw-bad-magic.pcsraw", "hello, not a recording")),
        ),
        (
            "raw-version",
            replay(&f.write(
                "raw-version.pcsraw",
                patched(raw_two.clone(), 8, &2u32.to_le_bytes()),
            )),
        ),
        (
            "raw-table-size",
            replay(&f.write(
                "raw-table-size.pcsraw",
                patched(raw_two.clone(), 164, &1024u32.to_le_bytes()),
            )),
        ),
        (
            "raw-packet-length",
            replay(&f.write(
                "raw-packet-length.pcsraw",
                patched(raw_two.clone(), 3_043_556 + 56, &1000u32.to_le_bytes()),
            )),
        ),
        (
            "mcap-wrong-type",
            args(&[
                "acquire",
                "--camera",
                "1",
                "--source",
                "mcap",
                "--file",
                &good_mcap(&f),
                "--depth-topic",
                "/pcs/camera1/camera_info",
                "--instance",
                "bad_input_a",
            ]),
        ),
        (
            "rec-missing",
            export_rec(&f.path("rec-missing.pcsrec"), "0"),
        ),
        (
            "rec-bad-magic",
            export_rec(
                &f.write("rec-bad-magic.pcsrec", "hello, not a recording"),
                "0",
            ),
        ),
        (
            "rec-truncated",
            export_rec(
                &f.write("rec-truncated.pcsrec", &rec[..rec.len() - 10]),
                "0",
            ),
        ),
        ("rec-crc", export_rec(&f.write("rec-crc.pcsrec", &crc), "0")),
        (
            "rec-no-such-frame",
            export_rec(&f.write("rec-good.pcsrec", &rec), "5"),
        ),
        (
            "export-exists",
            export_depth(&f.write("depth-16-bit.png", png_16_bit()), &existing_pcd),
        ),
        (
            "depth-8-bit",
            export_depth(&f.write("depth-8-bit.png", PNG_8_BIT), &existing_pcd),
        ),
        (
            "depth-not-image",
            export_depth(&f.write("depth-not-image.png", "hello"), &existing_pcd),
        ),
        (
            "depth-missing",
            export_depth(&f.path("depth-missing.png"), &existing_pcd),
        ),
        (
            "export-bad-extension",
            export_depth(&f.write("depth-ok.png", PNG_8_BIT), &f.path("cloud.xyz")),
        ),
        (
            "pcd-bad-header",
            library(
                f.write(
                    "pcd-bad-header.pcd",
                    "VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH many\n\
                     HEIGHT 1\nPOINTS 1\nDATA ascii\n1 2 3\n",
                ),
                pcd,
            ),
        ),
        (
            "pcd-count-mismatch",
            library(
                f.write(
                    "pcd-count-mismatch.pcd",
                    "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 2\nHEIGHT 1\nPOINTS 7\n\
                     DATA ascii\n1 2 3\n4 5 6\n",
                ),
                pcd,
            ),
        ),
        (
            "pcd-short-data",
            library(
                f.write(
                    "pcd-short-data.pcd",
                    "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 2\nHEIGHT 1\nPOINTS 2\n\
                     DATA ascii\n1 2 3\n",
                ),
                pcd,
            ),
        ),
        (
            "ply-bad-header",
            library(
                f.write(
                    "ply-bad-header.ply",
                    "ply\nformat ascii 1.0\nelement vertex lots\nproperty float x\n\
                     property float y\nproperty float z\nend_header\n1 2 3\n",
                ),
                ply,
            ),
        ),
        (
            "ply-count-mismatch",
            library(
                f.write(
                    "ply-count-mismatch.ply",
                    "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n\
                     property float y\nproperty float z\nend_header\n1 2 3\n4 5 6\n",
                ),
                ply,
            ),
        ),
        ("iface-not-local", publish(&["--interface", "192.0.2.1"])),
        (
            "iface-not-local-client",
            args(&["client", "--interface", "192.0.2.1", "--seconds", "1"]),
        ),
        (
            "iface-not-ipv4",
            args(&["client", "--interface", "::1", "--seconds", "1"]),
        ),
        ("group-not-multicast", publish(&["--group", "10.1.2.3"])),
        (
            "endpoint-not-multicast",
            args(&["client", "--endpoint", "1=10.1.2.3:5000", "--seconds", "1"]),
        ),
        (
            "endpoint-malformed",
            args(&["client", "--endpoint", "1=239.1.1.1", "--seconds", "1"]),
        ),
        (
            "cpu-latency-too-large",
            args(&["bench", "--cpu-latency-us", "3000000000", "--seconds", "1"]),
        ),
        ("port-zero", publish(&["--port", "0"])),
        ("port-out-of-range", publish(&["--port", "70000"])),
        (
            "port-in-use",
            args(&[
                "client",
                "--cameras",
                "1",
                "--endpoint",
                &endpoint,
                "--seconds",
                "1",
            ]),
        ),
        (
            "foxglove-port-in-use",
            args(&[
                "view",
                "--cameras",
                "1",
                "--endpoint",
                "1=239.255.203.3:47001",
                "--http",
                "127.0.0.1:0",
                "--foxglove-port",
                &tcp_port,
                "--seconds",
                "1",
            ]),
        ),
        ("record-exists", record(&[])),
        (
            "record-bad-calibration",
            record(&["--force", "--calibration", &cal_bad_value]),
        ),
        ("record-zero-frames", record(&["--force", "--frames", "0"])),
        ("record-bad-seconds", record(&["--force", "--seconds=-1"])),
        ("wire-bad-version", publish(&["--wire", "3"])),
        ("field-id-needs-v2", publish(&["--field-id", "3"])),
        ("key-file-needs-v2", publish(&["--key-file", &key_short])),
        (
            "key-file-missing",
            publish(&["--wire", "2", "--key-file", &f.path("key-missing.key")]),
        ),
        (
            "key-file-short",
            args(&["client", "--key-file", &key_short, "--seconds", "1"]),
        ),
        (
            "key-file-short-up",
            args(&[
                "up",
                "--no-client",
                "--instance",
                "bad_input_up_key",
                "--wire",
                "2",
                "--key-file",
                &key_short,
            ]),
        ),
        (
            "deploy-missing",
            args(&["up", "--config", &f.path("deploy-missing.toml")]),
        ),
        (
            "deploy-malformed",
            up_config("deploy-malformed.toml", "[[camera]\nid = 1\n"),
        ),
        (
            "deploy-unknown-key",
            up_config(
                "deploy-unknown-key.toml",
                &format!("{sim_camera}[[camera]]\nid = 2\nsource = \"sim\"\nserail = \"0042\"\n"),
            ),
        ),
        (
            "deploy-unknown-source",
            up_config(
                "deploy-unknown-source.toml",
                &format!("{sim_camera}[[camera]]\nid = 2\nsource = \"kinect3\"\n"),
            ),
        ),
        (
            "deploy-duplicate-id",
            up_config(
                "deploy-duplicate-id.toml",
                &format!("{sim_camera}{sim_camera}"),
            ),
        ),
        (
            "deploy-missing-calibration",
            up_config(
                "deploy-missing-calibration.toml",
                &format!("{sim_camera}calibration = \"cal/camera1.toml\"\n"),
            ),
        ),
        (
            "deploy-serial-not-kinect2",
            up_config(
                "deploy-serial-not-kinect2.toml",
                &format!("{sim_camera}serial = \"011054343347\"\n"),
            ),
        ),
        (
            "deploy-bad-group",
            up_config(
                "deploy-bad-group.toml",
                &format!("{sim_camera}endpoint = \"10.1.2.3:47601\"\n"),
            ),
        ),
        (
            "deploy-kinect2-no-feature",
            up_config(
                "deploy-kinect2.toml",
                &format!(
                    "[[camera]]\nid = 1\nsource = \"kinect2\"\nserial = \"011054343347\"\n\
                     calibration = \"{cal_good}\"\n"
                ),
            ),
        ),
        (
            "deploy-kinect1-no-feature",
            up_config(
                "deploy-kinect1.toml",
                &format!(
                    "[[camera]]\nid = 1\nsource = \"kinect1\"\nindex = 0\n\
                     calibration = \"{cal_good}\"\n"
                ),
            ),
        ),
        (
            "deploy-index-not-kinect1",
            up_config(
                "deploy-index-not-kinect1.toml",
                &format!("{sim_camera}[[camera]]\nid = 2\nsource = \"kinect2\"\nindex = 0\n"),
            ),
        ),
        (
            "acquire-index-not-kinect1",
            args(&["acquire", "--camera", "1", "--index", "0"]),
        ),
        (
            "acquire-serial-not-kinect2",
            args(&[
                "acquire", "--camera", "1", "--source", "kinect1", "--serial", "003",
            ]),
        ),
        (
            "kinect1-no-library",
            Run::PcsWithEnv(
                ["acquire", "--camera", "1", "--source", "kinect1"]
                    .map(String::from)
                    .to_vec(),
                vec![("PCS_LIBFREENECT", f.path("no-libfreenect.so"))],
            ),
        ),
        (
            "kinect2-no-device",
            args(&[
                "acquire",
                "--camera",
                "1",
                "--source",
                "kinect2",
                "--serial",
                "011054343347",
            ]),
        ),
        (
            "kinect2-pipeline-not-built",
            args(&[
                "acquire",
                "--camera",
                "1",
                "--source",
                "kinect2",
                "--pipeline",
                "cuda",
            ]),
        ),
        (
            "deploy-replay-no-calibration",
            up_config(
                "deploy-replay-no-calibration.toml",
                &format!(
                    "[[camera]]\nid = 1\nsource = \"replay\"\nrecording = \"{existing_rec}\"\n"
                ),
            ),
        ),
        (
            "deploy-interface-not-local",
            up_config(
                "deploy-interface.toml",
                &format!("interface = \"192.0.2.1\"\n{sim_camera}"),
            ),
        ),
        (
            "vision-unknown-colour",
            vision_config(
                "vision-unknown-colour.toml",
                "[ball]\ncolour = \"orange\"\n",
            ),
        ),
        (
            "vision-negative-size",
            vision_config("vision-negative-size.toml", "[ball]\ndiameter_mm = -70\n"),
        ),
        (
            "vision-unknown-key",
            vision_config("vision-unknown-key.toml", "[robots]\nmax_heigth_mm = 500\n"),
        ),
        (
            "vision-bad-number",
            vision_config(
                "vision-bad-number.toml",
                "[[robots.number]]\nteam = \"red\"\nid = 1\nstart_mm = [0, 0]\n",
            ),
        ),
        (
            "vision-bad-truth",
            args(&[
                "vision",
                "--seconds",
                "1",
                "--eval-truth",
                &f.write(
                    "vision-bad-truth.jsonl",
                    "{\"frame_index\": 0, \"objects\": []}\nnot truth\n",
                ),
            ]),
        ),
        (
            "vision-bad-group",
            args(&["vision", "--seconds", "1", "--vision-group", "10.1.2.3"]),
        ),
        (
            "deploy-wire-bad-version",
            up_config("deploy-wire.toml", &format!("wire = 3\n{sim_camera}")),
        ),
        (
            "deploy-field-id-needs-v2",
            up_config(
                "deploy-field-id.toml",
                &format!("field_id = 4\n{sim_camera}"),
            ),
        ),
        (
            "deploy-field-id-range",
            up_config(
                "deploy-field-id-range.toml",
                &format!("wire = 2\nfield_id = 70000\n{sim_camera}"),
            ),
        ),
        (
            "deploy-key-file-short",
            up_config(
                "deploy-key-file.toml",
                &format!("wire = 2\nkey_file = \"key-short.key\"\n{sim_camera}"),
            ),
        ),
        (
            "deploy-parity-range",
            up_config(
                "deploy-parity.toml",
                &format!("wire = 2\nparity = 40\n{sim_camera}"),
            ),
        ),
        (
            "deploy-parity-needs-v2",
            up_config(
                "deploy-parity-v1.toml",
                &format!("parity = 4\n{sim_camera}"),
            ),
        ),
        ("parity-needs-v2", publish(&["--parity", "4"])),
        ("parity-range", publish(&["--wire", "2", "--parity", "33"])),
        (
            "deploy-and-cameras",
            args(&[
                "up",
                "--config",
                &f.path("deploy-duplicate-id.toml"),
                "--cameras",
                "1",
            ]),
        ),
    ];

    let rows = table();
    let names: Vec<&str> = cases.iter().map(|(n, _)| *n).collect();
    for row in rows.keys() {
        assert!(
            names.contains(&row.as_str()),
            "row {row} of BAD-INPUT.md has no case"
        );
    }
    let mut failures = Vec::new();
    for (name, run) in &cases {
        if let Some((_, kind, with)) = FEATURE_CASES.iter().find(|(n, _, _)| n == name)
            && kind.is_built() != *with
        {
            let feature = kind.feature().unwrap_or_default();
            let this = if kind.is_built() { "with" } else { "without" };
            eprintln!("SKIPPED {name}: this pcs is built {this} the {feature} feature");
            continue;
        }
        let fragments = rows
            .get(*name)
            .unwrap_or_else(|| panic!("case {name} has no row in BAD-INPUT.md"));
        let message = match run {
            Run::Pcs(a) | Run::PcsWithEnv(a, _) => {
                let a: Vec<&str> = a.iter().map(String::as_str).collect();
                let env = match run {
                    Run::PcsWithEnv(_, env) => env.as_slice(),
                    _ => &[],
                };
                let out = pcs_with_env(&a, env);
                let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
                assert!(
                    !out.status.success(),
                    "{name}: pcs {a:?} succeeded: {stderr}"
                );
                assert!(!stderr.contains("panicked"), "{name}: panicked: {stderr}");
                stderr
            }
            Run::Library(read) => read(),
        };
        for fragment in fragments {
            let fragment = fragment
                .replace("{port}", &port)
                .replace("{tcp_port}", &tcp_port);
            if !message.contains(&fragment) {
                failures.push(format!("{name}: {fragment:?} not in: {message}"));
            }
        }
        for protected in [&existing_pcd, &existing_rec] {
            assert_eq!(
                std::fs::read(protected).unwrap(),
                PROTECTED,
                "{name} changed {protected}"
            );
        }
    }
    assert!(!Path::new(&f.path("cloud.xyz")).exists());
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    drop(holder);
    drop(tcp_holder);
}
