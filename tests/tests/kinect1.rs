//! The Kinect v1 source end to end without a Kinect: a fakenect dump
//! written from the simulator (camera 1's match at 640 × 480, its depth as
//! the raw 11-bit values a Kinect v1 would have measured), played by
//! fakenect, libfreenect's replay library, through `pcs up --config` with
//! a `kinect1` camera; a client on loopback receives it. Every frame must
//! equal, point for point, what the same code computes in-process from the
//! depth the dump holds (raw depth converted as the source converts it).
//! When the dump ends, acquire must report the camera offline (fakenect's
//! error is an unplugged device's), and `pcs devices` must list fakenect's
//! one camera.
//!
//! Skips, saying so, without fakenect's library (Debian's libfreenect0.5);
//! `PCS_REQUIRE_FAKENECT=1` (set by `.ci/run` once it is installed) makes
//! that a failure.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use pcs_acquire::kinect1::convert::{self, PIXELS, RawToMm};
use pcs_acquire::kinect1::{DEFAULT_INTRINSICS, FIRST_FRAME_PATIENCE};
use pcs_client::{CameraFrame, Client, ClientConfig};
use pcs_frame::DepthFrame;
use pcs_geometry::{CalibrationFile, CropBox, Rgb8};
use pcs_tests::fakenect::{DumpFrame, write_dump};
use pcs_tests::{
    Watched, default_filter, pcs_bin, reference_points_of, remove_instance_domain, stop_cleanly,
    temp_dir, test_endpoints, unique_instance,
};

const FRAMES: u32 = 24;
const CAMERA: u16 = 1;

/// fakenect's libfreenect (`PCS_FAKENECT_LIB`, else Debian's path), or
/// `None` after saying loudly that the test skips.
fn fakenect_library() -> Option<PathBuf> {
    let path = std::env::var_os("PCS_FAKENECT_LIB").map_or_else(
        || PathBuf::from("/usr/lib/x86_64-linux-gnu/fakenect/libfreenect.so.0.5"),
        PathBuf::from,
    );
    if path.exists() {
        return Some(path);
    }
    let message = format!(
        "fakenect's library not found at {} (Debian: apt-get install libfreenect0.5, or set \
         PCS_FAKENECT_LIB)",
        path.display()
    );
    assert!(
        std::env::var_os("PCS_REQUIRE_FAKENECT").is_none(),
        "PCS_REQUIRE_FAKENECT is set: {message}"
    );
    eprintln!("SKIPPED: {message}; the Kinect v1 test did not run");
    None
}

/// The dump's frames: raw depth and RGB of the simulated camera.
struct Dump {
    raw: Vec<Vec<u16>>,
    rgb: Vec<Vec<Rgb8>>,
    /// Per frame, the simulator's depth (mm) before it became raw.
    true_mm: Vec<Vec<u16>>,
}

fn render(frames: u32) -> Dump {
    let pose = pcs_sim::SimulatedKinect::paper_pose(CAMERA).expect("paper camera");
    let mut sim = pcs_sim::SimulatedKinect::with_config(
        DEFAULT_INTRINSICS,
        pose,
        &pcs_sim::SimConfig::DEFAULT,
    );
    let mut dump = Dump {
        raw: Vec::new(),
        rgb: Vec::new(),
        true_mm: Vec::new(),
    };
    for i in 0..frames {
        let mut depth = vec![0u16; PIXELS];
        let mut colour = vec![Rgb8::default(); PIXELS];
        sim.render(u64::from(i), &mut depth, &mut colour);
        dump.raw
            .push(depth.iter().map(|&d| convert::mm_to_raw(d)).collect());
        dump.true_mm.push(depth);
        dump.rgb.push(colour);
    }
    dump
}

/// The depth frame the source makes of dump frame `i`, converted by the
/// source's own conversion.
fn frame_of(dump: &Dump, i: usize) -> Box<DepthFrame> {
    let mut frame = DepthFrame::boxed_zeroed();
    frame.header.width = DEFAULT_INTRINSICS.width as u16;
    frame.header.height = DEFAULT_INTRINSICS.height as u16;
    let bytes: Vec<u8> = dump.raw[i].iter().flat_map(|d| d.to_ne_bytes()).collect();
    let (depth, colour) = frame.pixels_mut();
    convert::depth_from_raw(&bytes, &RawToMm::new(), depth).unwrap();
    colour.copy_from_slice(&dump.rgb[i]);
    frame
}

/// Device timestamps as a Kinect's counter would run, wrapping past 2³².
fn ticks(i: u32) -> u32 {
    4_294_000_000u32.wrapping_add(i * 2_000_000)
}

/// Renders the frames and writes them as a dump in `dump_dir`, 30 fps.
fn render_and_write(dump_dir: &Path) -> Dump {
    let dump = render(FRAMES);
    write_dump(
        dump_dir,
        1_700_000_000.0,
        1.0 / 30.0,
        (0..FRAMES as usize).map(|i| DumpFrame {
            raw_depth: &dump.raw[i],
            rgb: &dump.rgb[i],
            timestamp: ticks(i as u32),
        }),
    )
    .unwrap();
    dump
}

fn with_fakenect(cmd: &mut Command, library: &Path, dump: &Path) {
    cmd.env("PCS_LIBFREENECT", library)
        .env("FAKENECT_PATH", dump);
}

#[test]
fn a_fakenect_replay_arrives_exactly_as_computed_in_process_then_goes_offline() {
    let Some(library) = fakenect_library() else {
        return;
    };
    let dir = temp_dir("e2e");
    let dump_dir = dir.join("dump");
    let dump = render_and_write(&dump_dir);

    // What raw depth costs: the simulator's mm against the dump's.
    let (mut worst_mm, mut sum_mm, mut n) = (0u16, 0u64, 0u64);
    let table = RawToMm::new();
    for (truth, raw) in dump.true_mm.iter().zip(&dump.raw) {
        for (&t, &r) in truth.iter().zip(raw) {
            if (500..=8000).contains(&t) {
                let e = table.mm(r).abs_diff(t);
                worst_mm = worst_mm.max(e);
                sum_mm += u64::from(e);
                n += 1;
            }
        }
    }
    eprintln!(
        "raw 11-bit depth of {n} pixels in 0.5–8 m: mean error {:.2} mm, worst {worst_mm} mm",
        sum_mm as f64 / n as f64
    );
    assert!(n > 0 && worst_mm <= 100, "worst {worst_mm} mm");

    // `pcs devices` through fakenect: one camera, whose serial it cannot tell.
    let mut devices = Command::new(pcs_bin());
    devices.arg("devices");
    with_fakenect(&mut devices, &library, &dump_dir);
    let out = devices.output().expect("running pcs devices");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("libfreenect: 1 camera\n  index 0: serial unknown"),
        "{stdout}"
    );

    let pose = pcs_sim::SimulatedKinect::paper_pose(CAMERA).unwrap();
    let calibration = CalibrationFile::new(DEFAULT_INTRINSICS, &pose);
    std::fs::write(dir.join("camera1.toml"), calibration.to_toml()).unwrap();
    let calibration = CalibrationFile::load(&dir.join("camera1.toml")).unwrap();
    let endpoints = test_endpoints(214, &[CAMERA]);
    let e = endpoints[0];
    let config = dir.join("field.toml");
    std::fs::write(
        &config,
        format!(
            "[[camera]]\nid = {CAMERA}\nsource = \"kinect1\"\nindex = 0\n\
             calibration = \"camera1.toml\"\nendpoint = \"{}:{}\"\n",
            e.group, e.port
        ),
    )
    .unwrap();

    let mut client_config = ClientConfig::new(endpoints.clone());
    client_config.max_age = Duration::from_millis(5000);
    // Compared point for point: a frame that lost a datagram is left out.
    client_config.accept_partial = false;
    let client = Client::start(client_config).expect("client starts on loopback");
    let instance = unique_instance("kinect1");
    let mut up = Command::new(pcs_bin());
    up.args(["up", "--no-client", "--instance", &instance, "--config"])
        .arg(&config);
    with_fakenect(&mut up, &library, &dump_dir);
    let mut up = Watched::spawn_command(up);

    let mut frames: BTreeMap<u32, CameraFrame> = BTreeMap::new();
    let deadline = Instant::now() + Duration::from_secs(30) + FIRST_FRAME_PATIENCE;
    while Instant::now() < deadline && !frames.contains_key(&(FRAMES - 1)) {
        if let Some(merged) = client.recv_timeout(Duration::from_millis(100)) {
            for f in merged.frames {
                frames.entry(f.frame_seq).or_insert(f);
            }
        }
    }
    let lost = up.wait_stderr(Duration::from_secs(10), 0, |l| {
        l.contains(&format!("camera {CAMERA}: source lost"))
    });
    stop_cleanly(&mut up.process, &instance);
    remove_instance_domain(&instance);

    eprintln!("{} of {FRAMES} frames arrived complete", frames.len());
    // Most frames arrive (a loaded machine may lose a datagram of some);
    // each is dump frame `seq`, exactly.
    assert!(
        frames.len() as u32 >= FRAMES * 3 / 4,
        "only frames {:?} of 0..{FRAMES} arrived",
        frames.keys().collect::<Vec<_>>()
    );
    let crop = CropBox::default();
    for (seq, frame) in &frames {
        assert!(*seq < FRAMES, "frame {seq}: not in the dump");
        assert_eq!(frame.camera_id, CAMERA);
        let expected = reference_points_of(
            &frame_of(&dump, *seq as usize),
            &calibration,
            &mut default_filter(&crop),
        );
        assert!(
            expected.len() > 1000,
            "frame {seq}: {} points",
            expected.len()
        );
        assert_eq!(
            frame.points, expected,
            "frame {seq}: the points differ from the in-process pipeline's"
        );
    }
    let (_, lost) = lost.expect("acquire reports the camera lost when the replay ends");
    assert!(lost.contains("camera offline"), "{lost}");
    assert!(lost.contains("end of a replay"), "{lost}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn acquire_sends_the_dumps_depth_colour_and_device_timestamps_then_fails_at_its_end() {
    use pcs_frame::{Stage, channel::Shm, service};
    let Some(library) = fakenect_library() else {
        return;
    };
    let dir = temp_dir("acquire");
    let dump_dir = dir.join("dump");
    let dump = render_and_write(&dump_dir);
    let instance = unique_instance("k1acq");
    // The tap first, so it sees the first frame.
    let shm = Shm::open(&instance, "kinect1-tap").expect("shared memory");
    let hop = service::output_of(Stage::Acquire, CAMERA).unwrap();
    let mut tap = shm.receiver::<DepthFrame>(&hop).expect("depth hop");
    let mut acquire = Command::new(pcs_bin());
    acquire.args([
        "acquire",
        "--camera",
        &CAMERA.to_string(),
        "--source",
        "kinect1",
        "--index",
        "0",
        "--instance",
        &instance,
    ]);
    with_fakenect(&mut acquire, &library, &dump_dir);
    let mut acquire = Watched::spawn_command(acquire);

    let mut seen = Vec::new();
    let mut last_capture_ns = 0;
    let deadline = Instant::now() + Duration::from_secs(20) + FIRST_FRAME_PATIENCE;
    while Instant::now() < deadline && seen.last() != Some(&u64::from(FRAMES - 1)) {
        let Some(sample) = tap.receive().expect("receiving") else {
            tap.wait(Duration::from_millis(50)).expect("waiting");
            continue;
        };
        let frame = sample.payload();
        let h = frame.header;
        let i = h.seq as usize;
        assert!(i < FRAMES as usize, "seq {i}: not in the dump");
        assert_eq!((h.camera_id, h.width, h.height), (CAMERA, 640, 480));
        assert_eq!(h.device_ticks, u64::from(ticks(i as u32)), "frame {i}");
        assert!(h.capture_time_ns > last_capture_ns, "frame {i}");
        last_capture_ns = h.capture_time_ns;
        let expected = frame_of(&dump, i);
        let (depth, colour) = frame.pixels();
        let (want_depth, want_colour) = expected.pixels();
        assert!(
            depth == want_depth,
            "frame {i}: depth differs from the dump's"
        );
        assert!(
            colour == want_colour,
            "frame {i}: colour differs from the dump's"
        );
        seen.push(h.seq);
    }
    eprintln!("{} of {FRAMES} frames seen on the depth hop", seen.len());
    assert!(
        seen.len() as u32 >= FRAMES * 3 / 4,
        "only frames {seen:?} of 0..{FRAMES} seen"
    );
    // Without --reconnect the end of the replay ends the stage, naming it.
    let status = acquire
        .wait_exit(Duration::from_secs(10))
        .expect("acquire exits when the replay ends");
    assert!(!status.success());
    let said: Vec<String> = acquire.stderr_lines().into_iter().map(|(_, l)| l).collect();
    assert!(
        said.iter()
            .any(|l| l.contains("camera 1 source:") && l.contains("end of a replay")),
        "{said:?}"
    );
    drop(tap);
    drop(shm);
    remove_instance_domain(&instance);
    let _ = std::fs::remove_dir_all(&dir);
}
