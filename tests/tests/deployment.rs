//! The deployment files in `examples/`: every one is tested here. The test
//! bench (a simulated and a replayed camera) runs through `pcs up --config`
//! and its built-in client receives both; the Kinect v2 field PC is refused
//! by a build without device support, naming the feature, and run by one
//! with it until acquire finds no Kinect v2.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use pcs_tests::{
    PcsProcess, pcs_bin, remove_instance_domain, stale_resources, test_endpoints, unique_instance,
};

fn examples_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples")
}

fn strings(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| s.to_string()).collect()
}

#[test]
fn every_example_has_a_test_here() {
    let mut names: Vec<String> = std::fs::read_dir(examples_dir())
        .expect("examples/")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".toml"))
        .collect();
    names.sort();
    assert_eq!(names, ["field-pc-kinect2.toml", "test-bench.toml"]);
}

#[test]
fn the_kinect2_field_pc_parses_and_a_build_without_the_feature_names_it() {
    if pcs_acquire::SourceKind::Kinect2.is_built() {
        return; // the next test covers a build with the feature
    }
    let file = examples_dir().join("field-pc-kinect2.toml");
    let out = Command::new(pcs_bin())
        .arg("up")
        .arg("--config")
        .arg(&file)
        .args(["--instance", &unique_instance("depk2")])
        .output()
        .expect("running pcs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "accepted: {stderr}");
    // Past the syntax and every key: the source is the one thing refused.
    for fragment in [
        "field-pc-kinect2.toml",
        "camera 1",
        "source = \"kinect2\"",
        "built without the `kinect2` feature",
        "cargo build --release --features kinect2",
    ] {
        assert!(stderr.contains(fragment), "{fragment:?} not in: {stderr}");
    }
}

/// With the feature, the field PC's file is accepted as it is, but for
/// what only the field PC has: here its LAN address becomes loopback, its
/// group one away from the defaults, and its calibration a simulated
/// camera's. Without a Kinect v2 plugged in (CI, this machine), acquire's
/// first open fails and `pcs up` stops naming the camera and the serial.
#[test]
fn the_kinect2_field_pc_runs_with_the_feature_until_acquire_finds_no_device() {
    if !pcs_acquire::SourceKind::Kinect2.is_built() {
        return;
    }
    let dir = std::env::temp_dir().join(format!("pcs-field-pc-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("cal")).unwrap();
    std::fs::copy(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../crates/sim/calibration/camera1.toml"),
        dir.join("cal/camera1.toml"),
    )
    .unwrap();
    let shipped = std::fs::read_to_string(examples_dir().join("field-pc-kinect2.toml")).unwrap();
    let endpoint = test_endpoints(231, &[1])[0];
    let text = shipped
        .replace("\"192.168.76.11\"", "\"127.0.0.1\"")
        .replace(
            "\"239.255.76.1:47601\"",
            &format!("\"{}:{}\"", endpoint.group, endpoint.port),
        );
    assert!(
        text.contains("127.0.0.1") && !text.contains("47601"),
        "the shipped file changed: {shipped}"
    );
    let file = dir.join("field.toml");
    std::fs::write(&file, text).unwrap();
    let out = Command::new(pcs_bin())
        .arg("up")
        .arg("--config")
        .arg(&file)
        .args(["--no-client", "--no-view", "--seconds", "30"])
        .args(["--instance", &unique_instance("depk2dev")])
        .output()
        .expect("running pcs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "ran without a Kinect v2: {stderr}");
    for fragment in [
        "camera 1",
        "acquire",
        "--source kinect2 --serial 011054343347",
        "no Kinect v2 connected",
    ] {
        assert!(stderr.contains(fragment), "{fragment:?} not in: {stderr}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Records `frames` frames of simulated camera `camera` to `out`.
fn record_sim(camera: u16, out: &Path, frames: u64) {
    let instance = unique_instance("deprec");
    let camera = camera.to_string();
    let mut record = PcsProcess::spawn(
        &[
            strings(&["record", "--camera", &camera, "--out"]),
            vec![out.to_string_lossy().into_owned()],
            strings(&["--frames", &frames.to_string(), "--instance", &instance]),
        ]
        .concat(),
    );
    // The tap's receiver must exist before the first frame is sent.
    std::thread::sleep(Duration::from_millis(800));
    let mut acquire = PcsProcess::spawn(&strings(&[
        "acquire",
        "--camera",
        &camera,
        "--instance",
        &instance,
    ]));
    let deadline = Instant::now() + Duration::from_secs(60);
    let status = loop {
        if let Ok(Some(s)) = record.child.try_wait() {
            break s;
        }
        assert!(Instant::now() < deadline, "pcs record did not finish");
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(status.success(), "pcs record exited with {status}");
    let _ = acquire.terminate(Duration::from_secs(10));
    std::thread::sleep(Duration::from_millis(200));
    assert!(stale_resources(&instance).is_empty());
    remove_instance_domain(&instance);
}

/// The example with test endpoints, and its calibrations (which point into
/// the workspace) made absolute; the recording stays relative, so it is
/// looked for beside the copy.
fn test_copy(example: &str, endpoints: &[pcs_client::CameraEndpoint]) -> String {
    let text = std::fs::read_to_string(examples_dir().join(example)).unwrap();
    let mut file: toml::Table = toml::from_str(&text).unwrap();
    let cameras = file["camera"].as_array_mut().expect("[[camera]]");
    assert_eq!(cameras.len(), endpoints.len());
    for (camera, endpoint) in cameras.iter_mut().zip(endpoints) {
        let camera = camera.as_table_mut().unwrap();
        assert_eq!(
            camera["id"].as_integer(),
            Some(i64::from(endpoint.camera_id))
        );
        camera.insert(
            "endpoint".into(),
            format!("{}:{}", endpoint.group, endpoint.port).into(),
        );
        let calibration = camera["calibration"].as_str().unwrap();
        let absolute = examples_dir().join(calibration);
        camera.insert(
            "calibration".into(),
            absolute.to_string_lossy().into_owned().into(),
        );
    }
    toml::to_string(&file).unwrap()
}

/// [`test_copy`] with a key file beside it: every camera's publish tags
/// with it and the built-in client needs it.
fn test_copy_with_key(
    example: &str,
    endpoints: &[pcs_client::CameraEndpoint],
    dir: &Path,
) -> String {
    std::fs::write(dir.join("field.key"), b"test bench field key 0123").unwrap();
    let mut file: toml::Table = toml::from_str(&test_copy(example, endpoints)).unwrap();
    file.insert("key_file".into(), "field.key".into());
    toml::to_string(&file).unwrap()
}

/// The `camera N: … fps …` lines of `pcs up`'s end-of-run client summary.
fn client_summary(stdout: &str) -> Vec<String> {
    stdout
        .lines()
        .skip_while(|l| *l != "client, whole run:")
        .skip(1)
        .map(|l| l.trim().to_string())
        .filter(|l| l.starts_with("camera "))
        .collect()
}

#[test]
fn the_test_bench_runs_a_simulated_and_a_replayed_camera_and_the_client_sees_both() {
    let dir = std::env::temp_dir().join(format!("pcs_{}_deploy", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("test-bench")).unwrap();
    record_sim(2, &dir.join("test-bench/camera2.pcsrec"), 20);
    let endpoints = test_endpoints(226, &[1, 2]);
    let config = dir.join("test-bench.toml");
    std::fs::write(
        &config,
        test_copy_with_key("test-bench.toml", &endpoints, &dir),
    )
    .unwrap();

    let instance = unique_instance("depbench");
    let out = Command::new(pcs_bin())
        .arg("up")
        .arg("--config")
        .arg(&config)
        .args([
            "--seconds",
            "8",
            "--no-view",
            "--no-foxglove",
            "--instance",
            &instance,
        ])
        .stdin(Stdio::null())
        .output()
        .expect("running pcs up");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "pcs up failed: {stderr}");
    assert!(
        stdout.contains("no stage restarted"),
        "a stage restarted: {stdout}\n{stderr}"
    );
    let summary = client_summary(&stdout);
    assert_eq!(summary.len(), 2, "one line per camera: {stdout}");
    for (line, camera) in summary.iter().zip([1, 2]) {
        let fps: f64 = line
            .strip_prefix(&format!("camera {camera}:"))
            .and_then(|rest| rest.split_whitespace().next())
            .and_then(|fps| fps.parse().ok())
            .unwrap_or_else(|| panic!("no fps for camera {camera} in {line:?}"));
        // 30 fps each; a loaded test machine may lose a few frames, never
        // a camera.
        assert!(
            (20.0..=33.0).contains(&fps),
            "camera {camera}: {fps} fps: {line}"
        );
        assert!(!line.contains("OFFLINE"), "{line}");
        // The file's parity reached publish and the client (which shows
        // repairs only for a stream with parity); the key let it in.
        assert!(line.contains(", repaired "), "{line}");
        assert!(!line.contains("unauthenticated"), "{line}");
    }
    std::thread::sleep(Duration::from_millis(200));
    assert!(stale_resources(&instance).is_empty());
    remove_instance_domain(&instance);
    let _ = std::fs::remove_dir_all(&dir);
}
