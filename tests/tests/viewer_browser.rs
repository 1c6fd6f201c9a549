//! The web viewer in a real browser: `pcs up` with the four simulated
//! cameras, headless Chromium driven by playwright-core
//! (`tests/browser/viewer.mjs`) checks the status panel (four cameras above
//! 20 fps), that points are drawn, and that a stopped camera (its acquire
//! process under SIGSTOP) is shown offline.
//!
//! Needs `/usr/bin/chromium`, `node` and `npm ci` in `tests/browser`. Without
//! them the test prints `SKIPPED: …`, unless `PCS_REQUIRE_BROWSER=1` (set by
//! `.ci/run` once it installed them), when it fails.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use pcs_tests::{
    PcsProcess, endpoint_args, pcs_bin, remove_instance_domain, test_endpoints, unique_instance,
};

const CHROMIUM: &str = "/usr/bin/chromium";
const STOPPED_CAMERA: u16 = 4;

fn browser_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("browser")
}

/// What is missing to run the browser, if anything.
fn missing_tools() -> Option<String> {
    let chromium = std::env::var("PCS_CHROMIUM").unwrap_or_else(|_| CHROMIUM.to_string());
    if !Path::new(&chromium).exists() {
        return Some(format!("{chromium} not found (apt-get install chromium)"));
    }
    if Command::new("node").arg("--version").output().is_err() {
        return Some("node not found".into());
    }
    if !browser_dir().join("node_modules/playwright-core").is_dir() {
        return Some(format!(
            "playwright-core not installed (run `npm ci` in {})",
            browser_dir().display()
        ));
    }
    None
}

/// The pid of `stage` of `camera` among the children of `parent`.
fn stage_pid(parent: u32, stage: &str, camera: u16) -> Option<i32> {
    let camera = camera.to_string();
    for entry in std::fs::read_dir("/proc").ok()?.flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(entry.path().join("stat")) else {
            continue;
        };
        // Fields after the parenthesised name: state, ppid, …
        let ppid = stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().nth(1))
            .and_then(|p| p.parse::<u32>().ok());
        if ppid != Some(parent) {
            continue;
        }
        let Ok(cmdline) = std::fs::read(entry.path().join("cmdline")) else {
            continue;
        };
        let args: Vec<String> = cmdline
            .split(|&b| b == 0)
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect();
        let is_camera = args
            .windows(2)
            .any(|w| w[0] == "--camera" && w[1] == camera);
        if args.get(1).map(String::as_str) == Some(stage) && is_camera {
            return Some(pid);
        }
    }
    None
}

/// Resumes the stopped stage even if the test fails half-way, so `pcs up`
/// can stop it.
struct ContinueOnDrop(Option<i32>);

impl Drop for ContinueOnDrop {
    fn drop(&mut self) {
        if let Some(pid) = self.0 {
            let _ = kill(Pid::from_raw(pid), Signal::SIGCONT);
        }
    }
}

#[test]
fn the_viewer_in_chromium_shows_four_live_cameras_points_and_an_offline_camera() {
    if let Some(missing) = missing_tools() {
        if std::env::var("PCS_REQUIRE_BROWSER").as_deref() == Ok("1") {
            panic!("PCS_REQUIRE_BROWSER=1 but the browser test cannot run: {missing}");
        }
        eprintln!("SKIPPED: the viewer's browser test did not run: {missing}");
        return;
    }
    let instance = unique_instance("viewer");
    let endpoints = test_endpoints(210, &[1, 2, 3, 4]);
    let mut args = vec![
        "up".to_string(),
        "--instance".into(),
        instance.clone(),
        "--view-port".into(),
        "0".into(),
        "--no-foxglove".into(),
    ];
    args.extend(endpoint_args(&endpoints));
    let child = Command::new(pcs_bin())
        .args(&args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starting pcs up");
    let mut up = PcsProcess { child };
    let stderr = up.child.stderr.take().expect("piped stderr");
    let (url_tx, url_rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines() {
            let Ok(line) = line else { break };
            eprintln!("pcs up: {line}");
            if let Some(url) = line.strip_prefix("pcs: web viewer at ") {
                let _ = url_tx.send(url.trim().to_string());
            }
        }
    });
    let url = url_rx
        .recv_timeout(Duration::from_secs(30))
        .expect("pcs up printed the viewer's address");

    let mut acquire = None;
    for _ in 0..100 {
        acquire = stage_pid(up.child.id(), "acquire", STOPPED_CAMERA);
        if acquire.is_some() {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let acquire = acquire.expect("camera 4's acquire process is running");
    let _resume = ContinueOnDrop(Some(acquire));

    let mut node = Command::new("node");
    node.current_dir(browser_dir())
        .arg("viewer.mjs")
        .arg(&url)
        .args([
            "--stop-pid",
            &acquire.to_string(),
            "--stop-camera",
            &STOPPED_CAMERA.to_string(),
        ]);
    if let Some(shot) = std::env::var_os("PCS_VIEWER_SCREENSHOT") {
        node.arg("--screenshot").arg(shot);
    }
    let out = node.output().expect("running node");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    eprintln!("browser: {stdout}{stderr}");
    assert!(
        out.status.success(),
        "the browser's checks failed: {stderr}"
    );
    let figures: serde_json::Value =
        serde_json::from_str(stdout.trim().lines().last().unwrap_or_default())
            .expect("the script's figures as JSON");
    let fps = figures["fps"].as_array().expect("fps per camera");
    assert_eq!(fps.len(), 4);
    assert!(
        fps.iter().all(|f| f.as_f64().unwrap_or(0.0) > 20.0),
        "{fps:?}"
    );
    assert!(figures["non_background_pixels"].as_u64().unwrap_or(0) >= 3000);

    drop(_resume);
    assert!(up.terminate(Duration::from_secs(10)).is_some());
    remove_instance_domain(&instance);
}
