//! `pcs calibrate` and `pcs agreement` as an operator runs them, on the
//! simulator's calibration scene: files written and readable, figures
//! reported, failures that keep what was there, checks and agreement that
//! see a wrong calibration.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use pcs_geometry::CalibrationFile;

fn pcs(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pcs"))
        .args(args)
        .output()
        .expect("running pcs")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// Runs `pcs calibrate ARGS`, expects a clean failure, returns stderr.
fn calibrate_fails(args: &[&str]) -> String {
    let o = pcs(&[&["calibrate"], args].concat());
    let stderr = text(&o.stderr);
    assert!(
        !o.status.success(),
        "pcs calibrate {args:?} succeeded: {stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    stderr
}

fn scratch(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("pcs-cal-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn sim_truth() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../sim/calibration")
}

#[test]
fn calibrates_a_simulated_camera_into_a_file_the_pipeline_reads() {
    let dir = scratch("write");
    let out = dir.join("camera3.toml");
    let o = pcs(&[
        "calibrate",
        "--camera",
        "3",
        "--sim",
        "--clutter",
        "--frames",
        "4",
        "--out",
        out.to_str().unwrap(),
    ]);
    let stderr = text(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(
        stderr.contains("quadrant 3") && stderr.contains("angles"),
        "{stderr}"
    );
    let found = CalibrationFile::load(&out).unwrap();
    let truth = CalibrationFile::load(&sim_truth().join("camera3.toml")).unwrap();
    let (f, t) = (found.pose().unwrap(), truth.pose().unwrap());
    let rot_deg = (t.rotation().inverse() * f.rotation()).angle().to_degrees();
    let pos_mm = (t.position_mm() - f.position_mm()).norm();
    assert!(rot_deg < 0.05 && pos_mm < 2.0, "{rot_deg}° {pos_mm} mm");
    let quality = found.quality.expect("a [quality] table");
    assert_eq!(quality["quadrant"].as_integer(), Some(3));
    assert_eq!(quality["planes"].as_array().map(|p| p.len()), Some(3));

    // The file is never replaced without --force, and a failed run leaves it.
    let before = std::fs::read(&out).unwrap();
    let one_frame = ["--camera", "3", "--sim", "--frames", "1"];
    let out_args = ["--out", out.to_str().unwrap()];
    let stderr = calibrate_fails(&[&one_frame[..], &out_args].concat());
    assert!(stderr.contains("--force"), "{stderr}");
    let no_planes = ["--min-inliers", "1000000", "--force"];
    let stderr = calibrate_fails(&[&one_frame[..], &no_planes, &out_args].concat());
    assert!(stderr.contains("both boards missing"), "{stderr}");
    let after = std::fs::read(&out).unwrap();
    assert_eq!(after, before, "a failed run changed the file");

    let stderr = calibrate_fails(&["--camera", "3", "--sim", "--quadrant", "7"]);
    assert!(stderr.contains("quadrants are 1 to 4"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The paper's setup as a new user tries it: both boards laid toward
/// camera 2 (quadrant 2: the xz board along −x, the yz board along +y) and
/// `--quadrant 2`. The quadrant decides which board is which, and the file
/// lands on the truth as with the documented layout. Without it the
/// documented layout is assumed: the same view puts the camera in
/// quadrant 1, turned 90° about the origin.
#[test]
fn boards_laid_toward_the_camera_calibrate_with_its_quadrant() {
    let dir = scratch("toward");
    let out = dir.join("camera2.toml");
    let view = [
        "calibrate",
        "--camera",
        "2",
        "--sim",
        "--clutter",
        "--sim-boards",
        "toward-camera",
        "--frames",
        "4",
    ];
    let o = pcs(&[
        &view[..],
        &["--quadrant", "2", "--out", out.to_str().unwrap()],
    ]
    .concat());
    let stderr = text(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(stderr.contains("quadrant 2"), "{stderr}");
    let found = CalibrationFile::load(&out).unwrap();
    let truth = CalibrationFile::load(&sim_truth().join("camera2.toml")).unwrap();
    let (f, t) = (found.pose().unwrap(), truth.pose().unwrap());
    let rot_deg = (t.rotation().inverse() * f.rotation()).angle().to_degrees();
    let pos_mm = (t.position_mm() - f.position_mm()).norm();
    println!("boards toward camera 2, --quadrant 2: {rot_deg:.4}° {pos_mm:.2} mm");
    assert!(rot_deg < 0.05 && pos_mm < 2.0, "{rot_deg}° {pos_mm} mm");
    let quality = found.quality.expect("a [quality] table");
    assert_eq!(quality["quadrant"].as_integer(), Some(2));
    assert_eq!(quality["quadrant_from"].as_str(), Some("given"));

    let o = pcs(&[&view[..], &["--json"]].concat());
    assert!(o.status.success(), "{}", text(&o.stderr));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(report["quadrant"], 1, "{report}");
    assert_eq!(report["quadrant_from"], "board_layout", "{report}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn empty_and_unreadable_views_are_clear_errors() {
    let dir = scratch("empty");
    let blank = dir.join("blank.png");
    let file = std::fs::File::create(&blank).unwrap();
    let mut enc = png::Encoder::new(file, 512, 424);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(png::BitDepth::Sixteen);
    enc.write_header()
        .unwrap()
        .write_image_data(&vec![0u8; 512 * 424 * 2])
        .unwrap();
    let stderr = calibrate_fails(&["--camera", "1", "--depth", blank.to_str().unwrap()]);
    assert!(stderr.contains("no points"), "{stderr}");

    let junk = dir.join("junk.pcd");
    std::fs::write(&junk, b"not a point cloud").unwrap();
    let stderr = calibrate_fails(&["--camera", "1", "--cloud", junk.to_str().unwrap()]);
    assert!(stderr.contains("junk.pcd"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn check_and_agreement_see_a_camera_that_moved() {
    let dir = scratch("moved");
    for id in 1..=4 {
        std::fs::copy(
            sim_truth().join(format!("camera{id}.toml")),
            dir.join(format!("camera{id}.toml")),
        )
        .unwrap();
    }
    // Camera 2's file says it stands 30 mm further along +y than it does.
    let path = dir.join("camera2.toml");
    let mut cal = CalibrationFile::load(&path).unwrap();
    cal.field_from_camera.translation_mm[1] += 30.0;
    std::fs::write(&path, cal.to_toml()).unwrap();

    let check = |file: &Path| {
        let o = pcs(&[
            "calibrate",
            "--camera",
            "2",
            "--sim",
            "--frames",
            "3",
            "--json",
            "--check",
            file.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", text(&o.stderr));
        serde_json::from_slice::<serde_json::Value>(&o.stdout).unwrap()
    };
    let offset = |report: &serde_json::Value, role: &str| {
        report["planes"]
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["role"] == role)
            .unwrap_or_else(|| panic!("no {role} in {report}"))["offset_mm"]
            .as_f64()
            .unwrap()
    };
    let good = check(&sim_truth().join("camera2.toml"));
    for role in ["floor", "yz board"] {
        assert!(offset(&good, role).abs() < 1.0, "{role}: {good}");
    }
    let moved = check(&path);
    // The xz board (y = 0) appears 30 mm off; the floor does not move.
    assert!((offset(&moved, "xz board") - 30.0).abs() < 3.0, "{moved}");
    assert!(offset(&moved, "floor").abs() < 1.0, "{moved}");
    assert!(!moved["warnings"].as_array().unwrap().is_empty(), "{moved}");

    let o = pcs(&[
        "agreement",
        "--cameras",
        "1,2,3",
        "--calibration-dir",
        dir.to_str().unwrap(),
        "--sim",
        "--frames",
        "2",
        "--json",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let pairs: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let vertical = |a: u64, b: u64| {
        pairs
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["cameras"][0] == a && p["cameras"][1] == b)
            .unwrap()["vertical"]["rms_mm"]
            .as_f64()
            .unwrap()
    };
    println!("{pairs}");
    assert!(vertical(1, 3) < 10.0, "{pairs}");
    assert!(vertical(1, 2) > 1.5 * vertical(1, 3), "{pairs}");
    let _ = std::fs::remove_dir_all(&dir);
}
