//! What the viewer's commands write, against a real `pcs up` (viewer off):
//! `pcs client --save` files and the `pcs snapshot` picture.

use std::process::{Command, Output};
use std::time::Duration;

use pcs_tests::{
    PcsProcess, endpoint_args, pcs_bin, remove_instance_domain, test_endpoints, unique_instance,
    up_args,
};

fn pcs(args: &[String]) -> Output {
    Command::new(pcs_bin())
        .args(args)
        .output()
        .expect("running pcs")
}

fn strings(args: &[&str]) -> Vec<String> {
    args.iter().map(|s| s.to_string()).collect()
}

#[test]
fn saved_clouds_and_the_snapshot_hold_the_cameras_points() {
    let instance = unique_instance("viewcmd");
    let endpoints = test_endpoints(211, &[1, 2, 3, 4]);
    let mut up = PcsProcess::spawn(&up_args(&instance, &endpoints));
    let dir = std::env::temp_dir().join(format!("pcs-viewer-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);

    // Snapshot first: it also waits until the cameras are up.
    let png = dir.join("field.png");
    std::fs::create_dir_all(&dir).unwrap();
    let mut args = strings(&[
        "snapshot",
        "--out",
        png.to_str().unwrap(),
        "--timeout-s",
        "30",
    ]);
    args.extend(endpoint_args(&endpoints));
    let out = pcs(&args);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "pcs snapshot: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("from camera(s) 1,2,3,4"), "{stdout}");
    let image = pcs_formats::image::read_colour(&png).expect("a PNG");
    assert_eq!((image.width, image.height), (1200, 889));
    let is = |p: &[u8; 3], c: [u8; 3]| *p == c;
    let field_or_background = image
        .pixels
        .iter()
        .filter(|p| is(p, [24, 26, 30]) || is(p, [32, 78, 44]) || is(p, [225, 225, 225]))
        .count();
    let points = image.pixels.len() - field_or_background;
    assert!(points > 5000, "{points} pixels of points");
    // The centre line runs down the middle column (x = 0 at column 600).
    assert_eq!(image.pixels[444 * 1200 + 600 + 200 * 1200], [225, 225, 225]);

    let saved = dir.join("clouds");
    let mut args = strings(&[
        "client",
        "--seconds",
        "2",
        "--save",
        saved.to_str().unwrap(),
        "--save-every",
        "5",
        "--save-format",
        "ply",
    ]);
    args.extend(endpoint_args(&endpoints));
    let out = pcs(&args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "pcs client --save: {stderr}");
    assert!(stderr.contains("saved "), "progress is shown: {stderr}");
    let mut files: Vec<_> = std::fs::read_dir(&saved)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    // About 30 merged clouds a second for 2 s, every 5th written.
    assert!(
        (6..=16).contains(&files.len()),
        "{} files: {files:?}",
        files.len()
    );
    for f in &files {
        let name = f.file_name().unwrap().to_string_lossy();
        assert!(
            name.len() == "20250101T000000.000000000Z.ply".len() && name.ends_with("Z.ply"),
            "{name}"
        );
    }
    let cloud = pcs_formats::ply::read(files.last().unwrap()).expect("a PLY file");
    assert!(cloud.points.len() > 10_000, "{}", cloud.points.len());
    assert!(cloud.has_colour());
    // Metres, inside the crop box and above the floor.
    assert!(
        cloud
            .points
            .iter()
            .all(|p| p.x.abs() <= 2.5 && p.y.abs() <= 1.8 && p.z > 0.0 && p.z < 3.0)
    );

    let bad = pcs(&strings(&["client", "--save-every", "3"]));
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--save"));

    assert!(up.terminate(Duration::from_secs(10)).is_some());
    remove_instance_domain(&instance);
    let _ = std::fs::remove_dir_all(&dir);
}
