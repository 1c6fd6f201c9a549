//! Bad input to every command: a clear message naming what is wrong, a
//! non-zero exit, and never a panic.

use std::net::UdpSocket;
use std::process::{Command, Output};

fn pcs(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pcs"))
        .args(args)
        .output()
        .expect("running pcs")
}

/// Runs `pcs args`, expects failure, returns stderr.
fn fails(args: &[&str]) -> String {
    let out = pcs(args);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(
        !out.status.success(),
        "pcs {args:?} succeeded; stderr: {stderr}"
    );
    assert!(
        !stderr.contains("panicked"),
        "pcs {args:?} panicked: {stderr}"
    );
    stderr
}

fn assert_mentions(stderr: &str, words: &[&str]) {
    for w in words {
        assert!(stderr.contains(w), "expected {w:?} in: {stderr}");
    }
}

#[test]
fn unknown_option_values_are_named() {
    let e = fails(&["up", "--stages", "acquire,smooth"]);
    assert_mentions(&e, &["smooth", "acquire, transform, filter or publish"]);
    let e = fails(&[
        "up",
        "--cameras",
        "7",
        "--no-client",
        "--instance",
        "cli_cam7",
    ]);
    assert_mentions(&e, &["--camera", "7", "1–4"]);
    let e = fails(&["up", "--cameras", "1,1"]);
    assert_mentions(&e, &["camera 1 given twice"]);
    let e = fails(&[
        "up",
        "--source-fault",
        "1:90:2000",
        "--source-fault",
        "1:10:500",
    ]);
    assert_mentions(&e, &["--source-fault", "camera 1 given twice"]);
    let e = fails(&["up", "--crop-length-mm=-5"]);
    assert_mentions(&e, &["crop", "x"]);
    let e = fails(&["up", "--instance", "no/slash"]);
    assert_mentions(&e, &["--instance", "no/slash"]);
    let e = fails(&["acquire", "--camera", "9", "--instance", "cli_acq9"]);
    assert_mentions(&e, &["--camera 9", "1–4"]);
    let e = fails(&["client", "--endpoint", "1=239.1.1.1"]);
    assert_mentions(&e, &["ID=GROUP:PORT", "239.1.1.1"]);
}

#[test]
fn a_bad_interface_address_is_named() {
    // 192.0.2.1 is TEST-NET-1: never an address of this host. Binding to it
    // fails locally; nothing is sent anywhere.
    let e = fails(&["up", "--interface", "192.0.2.1", "--instance", "cli_iface"]);
    assert_mentions(
        &e,
        &["--interface 192.0.2.1", "not an address of this host"],
    );
    let e = fails(&[
        "publish",
        "--camera",
        "1",
        "--interface",
        "192.0.2.1",
        "--instance",
        "cli_iface_pub",
    ]);
    assert_mentions(
        &e,
        &["--interface 192.0.2.1", "not an address of this host"],
    );
    let e = fails(&[
        "publish",
        "--camera",
        "1",
        "--group",
        "10.1.2.3",
        "--instance",
        "cli_grp",
    ]);
    assert_mentions(&e, &["--group 10.1.2.3", "not a multicast address"]);
    let e = fails(&["client", "--interface", "192.0.2.1", "--seconds", "1"]);
    assert_mentions(&e, &["192.0.2.1"]);
}

/// `pcs transform` with this calibration file must fail; returns stderr.
fn transform_fails(calibration: &std::path::Path) -> String {
    fails(&[
        "transform",
        "--camera",
        "1",
        "--calibration",
        calibration.to_str().unwrap(),
        "--instance",
        "cli_cal",
    ])
}

#[test]
fn unreadable_or_invalid_calibrations_name_file_and_key() {
    let dir = std::env::temp_dir().join(format!("pcs-cli-cal-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let missing = dir.join("missing.toml");
    let e = transform_fails(&missing);
    assert_mentions(&e, &["missing.toml", "cannot read"]);

    let good = pcs(&["sim-calibration", "--camera", "1"]);
    assert!(good.status.success());
    let good = String::from_utf8(good.stdout).unwrap();
    let cases = [
        (good.replace("fy = ", "fyy = "), "fyy"),
        (
            good.replace("translation_mm", "translation"),
            "translation_mm",
        ),
        (scale_first_rotation_entry(&good), "rotation"),
    ];
    for (i, (text, key)) in cases.iter().enumerate() {
        let path = dir.join(format!("bad{i}.toml"));
        std::fs::write(&path, text).unwrap();
        let e = transform_fails(&path);
        assert_mentions(&e, &[&format!("bad{i}.toml"), key]);
    }
    // The same check runs before `pcs up` starts anything.
    std::fs::write(dir.join("camera1.toml"), &cases[0].0).unwrap();
    let e = fails(&[
        "up",
        "--cameras",
        "1",
        "--calibration-dir",
        dir.to_str().unwrap(),
        "--instance",
        "cli_cal_up",
    ]);
    assert_mentions(&e, &["camera1.toml", "fyy"]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_port_in_use_is_named() {
    // A plain socket without SO_REUSEADDR holds the port.
    let holder = UdpSocket::bind("0.0.0.0:0").unwrap();
    let port = holder.local_addr().unwrap().port();
    let endpoint = format!("1=239.255.203.1:{port}");
    let e = fails(&[
        "client",
        "--cameras",
        "1",
        "--endpoint",
        &endpoint,
        "--seconds",
        "1",
    ]);
    assert_mentions(&e, &[&port.to_string(), "in use"]);
}

/// The calibration with its first rotation entry replaced by 1.5, which no
/// orthonormal matrix beside the rest of that row can have.
fn scale_first_rotation_entry(calibration: &str) -> String {
    let start = calibration.find("rotation = [[").expect("rotation key") + "rotation = [[".len();
    let end = start + calibration[start..].find(',').expect("first entry");
    format!("{}1.5{}", &calibration[..start], &calibration[end..])
}

#[test]
fn devices_names_the_libraries_built_in_or_how_to_build_with_one() {
    use pcs_acquire::SourceKind;
    let out = pcs(&["devices"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    let built: Vec<String> = [
        (SourceKind::Kinect2, "libfreenect2"),
        (SourceKind::Kinect1, "libfreenect"),
    ]
    .into_iter()
    .filter(|(kind, _)| kind.is_built())
    .map(|(kind, library)| format!("{library} (--source {})", kind.name()))
    .collect();
    if built.is_empty() {
        assert!(out.status.success(), "{stderr}");
        assert!(
            stdout.starts_with("device libraries: none: build with --features kinect1/kinect2"),
            "{stdout}"
        );
    } else {
        // Whether each library loads depends on the machine; which ones
        // are named does not.
        let first = format!("device libraries: {}\n", built.join(", "));
        assert!(stdout.starts_with(&first), "{stdout}");
    }
}
