//! Recording and playing back: `pcs record` taps a live simulated camera,
//! the replay source plays the file through the real transform, filter and
//! publish processes, and the points received are bit-exactly those the
//! live pipeline computes for the same sequence numbers. Also the image
//! folder source and `pcs export` on real captures in `../shared/data`.

use std::process::{Command, Stdio};
use std::time::Duration;

use pcs_client::{Client, ClientConfig};
use pcs_formats::recording::{self, RecordingHeader};
use pcs_geometry::CropBox;
use pcs_tests::{
    PcsProcess, StagesAfterAcquire, args, collect_frames, pcs_bin, record, reference_points,
    remove_instance_domain, sim_calibration, stale_resources, temp_dir, test_endpoints,
    unique_instance, wait_exit,
};

#[test]
fn a_recorded_simulation_replays_to_the_same_points() {
    let dir = temp_dir("rr");
    let file = dir.join("camera1.pcsrec");
    let calibration = sim_calibration(1);
    record("rrrec", &file, 20, &[], &["--calibration", &calibration]);

    // The file: 20 frames, the simulator's depth bit for bit, seq in order.
    let (header, frames, error) = recording::read_all(&file).expect("recording opens");
    assert!(error.is_none(), "{error:?}");
    assert_eq!(frames.len(), 20);
    assert_eq!(
        (header.camera_id, header.width, header.height),
        (1, 512, 424)
    );
    assert_eq!(header.fx, pcs_geometry::Intrinsics::KINECT_V2.fx);
    assert!(header.calibration_toml.contains("field_from_camera"));
    let mut sim = pcs_acquire::simulated_camera(1).unwrap();
    let mut depth = vec![0u16; 512 * 424];
    let mut colour = vec![pcs_geometry::Rgb8::default(); 512 * 424];
    for w in frames.windows(2) {
        assert!(w[1].seq > w[0].seq && w[1].capture_time_ns > w[0].capture_time_ns);
    }
    for f in [&frames[0], &frames[19]] {
        sim.render(f.seq, &mut depth, &mut colour);
        assert_eq!(f.depth_mm, depth, "recorded depth of seq {}", f.seq);
        let c: Vec<[u8; 3]> = colour.iter().map(|c| [c.r, c.g, c.b]).collect();
        assert_eq!(f.colour, c, "recorded colour of seq {}", f.seq);
    }
    let seqs: Vec<u64> = frames.iter().map(|f| f.seq).collect();

    // Beside it, the simulator's ground truth of every recorded frame.
    let mut truth_file = file.as_os_str().to_owned();
    truth_file.push(".truth.jsonl");
    let truth_text =
        std::fs::read_to_string(&truth_file).expect("ground truth beside the recording");
    let mut truth_seqs = Vec::new();
    for line in truth_text.lines() {
        let v: serde_json::Value = serde_json::from_str(line).expect("one JSON object per line");
        let seq = v["seq"].as_u64().expect("seq");
        let truth: pcs_sim::GroundTruth =
            serde_json::from_value(v["truth"].clone()).expect("a GroundTruth");
        assert_eq!(truth, sim.ground_truth(seq), "ground truth of seq {seq}");
        truth_seqs.push(seq);
    }
    truth_seqs.sort_unstable();
    assert_eq!(
        truth_seqs, seqs,
        "ground truth of exactly the recorded frames"
    );

    // Recording again to the same file is refused and keeps it intact.
    let before = std::fs::read(&file).unwrap();
    let out = Command::new(pcs_bin())
        .args(["record", "--camera", "1", "--out"])
        .arg(&file)
        .args(["--instance", &unique_instance("rrno")])
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--force"));
    assert_eq!(std::fs::read(&file).unwrap(), before);

    // Replay through the real stages to a loopback client.
    let instance = unique_instance("rrplay");
    let endpoints = test_endpoints(205, &[1]);
    // Frames are compared point for point with the recording: a frame that
    // lost a datagram on a loaded machine is left out, not compared.
    let client = Client::start(ClientConfig {
        accept_partial: false,
        ..ClientConfig::new(endpoints.clone())
    })
    .expect("client");
    let stages = StagesAfterAcquire::spawn(&instance, 1, &endpoints[0], &calibration);
    let file_s = file.to_string_lossy().into_owned();
    // --fps 0: as fast as publish takes them, so no hop drops a frame.
    let mut replay = PcsProcess::spawn(&args(&[
        "acquire",
        "--camera",
        "1",
        "--instance",
        &instance,
        "--source",
        "replay",
        "--recording",
        &file_s,
        "--fps",
        "0",
    ]));

    let received = collect_frames(&client, &[1], seqs.len(), Duration::from_secs(60))
        .remove(&1)
        .unwrap_or_default();
    // The end of the recording ends acquire cleanly.
    let status = wait_exit(&mut replay, Duration::from_secs(30), "replay");
    assert!(status.success(), "replaying acquire exited with {status}");
    assert!(
        received.len() >= 15,
        "only {} of 20 replayed frames arrived",
        received.len()
    );
    let crop = CropBox::default();
    for f in &received {
        let seq = u64::from(f.frame_seq);
        assert!(seqs.contains(&seq), "seq {seq} was not recorded");
        let expected = reference_points(1, seq, &crop);
        assert!(expected.len() > 500);
        assert_eq!(
            f.points, expected,
            "replayed seq {seq}: points differ from live"
        );
    }
    eprintln!(
        "replayed {} of {} recorded frames; points identical to the live pipeline's",
        received.len(),
        seqs.len()
    );
    client.stop();
    stages.stop();

    // A corrupted frame ends playback with an error naming frame and offset.
    let mut bad = before.clone();
    let frame_len = RecordingHeader {
        width: 512,
        height: 424,
        ..Default::default()
    }
    .frame_len();
    let first = bad.len() - 20 * frame_len;
    let offset = first + 10 * frame_len;
    bad[offset + 1000] ^= 0x01;
    let bad_file = dir.join("corrupt.pcsrec");
    std::fs::write(&bad_file, &bad).unwrap();
    let out = Command::new(pcs_bin())
        .args([
            "acquire",
            "--camera",
            "1",
            "--source",
            "replay",
            "--recording",
        ])
        .arg(&bad_file)
        .args(["--instance", &instance, "--fps", "200"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "corrupt replay succeeded");
    assert!(
        stderr.contains("frame 10") && stderr.contains(&format!("byte {offset}")),
        "{stderr}"
    );
    std::thread::sleep(Duration::from_millis(200));
    assert!(stale_resources(&instance).is_empty());
    remove_instance_domain(&instance);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_folder_of_tum_depth_images_plays_in_millimetres() {
    let Some(data) = pcs_tests::shared_data_dir() else {
        return;
    };
    let dir = temp_dir("img");
    let (depth_dir, colour_dir) = (dir.join("depth"), dir.join("rgb"));
    std::fs::create_dir_all(&depth_dir).unwrap();
    std::fs::create_dir_all(&colour_dir).unwrap();
    std::fs::copy(data.join("tum_depth.png"), depth_dir.join("0001.png")).unwrap();
    std::fs::copy(data.join("tum_color.png"), colour_dir.join("a.png")).unwrap();
    let file = dir.join("tum.pcsrec");
    let (d, c) = (depth_dir.to_string_lossy(), colour_dir.to_string_lossy());
    record(
        "img",
        &file,
        1,
        &[
            "--source",
            "images",
            "--depth-dir",
            &d,
            "--colour-dir",
            &c,
            "--depth-scale",
            "5000",
            "--fx",
            "525",
            "--fy",
            "525",
            "--cx",
            "319.5",
            "--cy",
            "239.5",
        ],
        &[],
    );
    let (header, frames, error) = recording::read_all(&file).unwrap();
    assert!(error.is_none(), "{error:?}");
    assert_eq!((header.width, header.height), (640, 480));
    // Without --calibration the recording keeps the intrinsics acquire
    // sent with the frames: here the ones it was given.
    assert!(header.has_intrinsics(), "the frames' intrinsics recorded");
    assert_eq!(
        (header.fx, header.fy, header.cx, header.cy),
        (525.0, 525.0, 319.5, 239.5)
    );
    assert_eq!(frames.len(), 1);
    let expected = pcs_formats::image::read_depth(data.join("tum_depth.png"), 5000.0).unwrap();
    assert_eq!(frames[0].depth_mm, expected.depth);
    let colour = pcs_formats::image::read_colour(data.join("tum_color.png")).unwrap();
    assert_eq!(frames[0].colour, colour.pixels);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn export_of_pcls_grabber_frame_matches_pcls_cloud() {
    let Some(data) = pcs_tests::shared_data_dir() else {
        return;
    };
    let dir = temp_dir("export");
    let out = dir.join("frame0.pcd");
    let status = Command::new(pcs_bin())
        .arg("export")
        .arg("--depth")
        .arg(data.join("pcl_gs_frame0_depth.tiff"))
        .arg("--color")
        .arg(data.join("pcl_gs_frame0_rgb.tiff"))
        .args(["--fx", "525", "--fy", "525", "--cx", "320", "--cy", "240"])
        .args(["--organized", "--encoding", "binary_compressed", "--out"])
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    let ours = pcs_formats::pcd::read(&out).unwrap();
    let pcl = pcs_formats::pcd::read(data.join("pcl_gs_frame0.pcd")).unwrap();
    assert_eq!((ours.width, ours.height), (pcl.width, pcl.height));
    let mut valid = 0;
    for (a, b) in ours.points.iter().zip(&pcl.points) {
        assert_eq!(a.is_valid(), b.is_valid());
        assert_eq!(a.rgb, b.rgb);
        if a.is_valid() {
            valid += 1;
            for (x, y) in [(a.x, b.x), (a.y, b.y), (a.z, b.z)] {
                assert!((x - y).abs() <= 1e-6, "{a:?} vs {b:?}");
            }
        }
    }
    assert_eq!(valid, 271_575);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sigint_stops_a_compressed_pcs_record_keeping_every_frame_and_export_reads_one() {
    let instance = unique_instance("rrint");
    let dir = temp_dir("int");
    let file = dir.join("int.pcsrec");
    let file_s = file.to_string_lossy().into_owned();
    let mut rec = PcsProcess::spawn(&args(&[
        "record",
        "--camera",
        "1",
        "--out",
        &file_s,
        "--compress",
        "--instance",
        &instance,
    ]));
    std::thread::sleep(Duration::from_millis(800));
    let mut acquire = PcsProcess::spawn(&args(&[
        "acquire",
        "--camera",
        "1",
        "--instance",
        &instance,
    ]));
    std::thread::sleep(Duration::from_millis(1500));
    rec.signal(nix::sys::signal::Signal::SIGINT);
    let status = wait_exit(&mut rec, Duration::from_secs(10), "pcs record after SIGINT");
    assert!(
        status.success(),
        "pcs record exited with {status} on SIGINT"
    );
    let _ = acquire.terminate(Duration::from_secs(10));
    let (header, frames, error) = recording::read_all(&file).unwrap();
    assert!(error.is_none(), "{error:?}");
    assert!(frames.len() >= 10, "only {} frames in 1.5 s", frames.len());
    // The simulator's own intrinsics, sent with its frames.
    let k = pcs_geometry::Intrinsics::KINECT_V2;
    assert_eq!(
        (header.fx, header.fy, header.cx, header.cy),
        (k.fx, k.fy, k.cx, k.cy)
    );
    assert!(header.compressed);
    // LZF shrinks the simulator's frames several times.
    let len = std::fs::metadata(&file).unwrap().len() as usize;
    assert!(len * 2 < frames.len() * header.frame_len(), "{len} bytes");

    // Frame 2 exported in field coordinates (metres) with the camera's pose.
    let out = dir.join("frame2.ply");
    let calibration = sim_calibration(1);
    let status = Command::new(pcs_bin())
        .args(["export", "--recording", &file_s, "--frame", "2"])
        .args([
            "--intrinsics",
            &calibration,
            "--pose",
            &calibration,
            "--out",
        ])
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    let cloud = pcs_formats::ply::read(&out).unwrap();
    let readings = frames[2].depth_mm.iter().filter(|&&d| d != 0).count();
    assert_eq!(cloud.points.len(), readings);
    // Most of what a camera sees is the floor: field z ≈ 0 m.
    let floor = cloud.points.iter().filter(|p| p.z.abs() < 0.02).count();
    assert!(
        floor * 2 > readings,
        "{floor} of {readings} points on the floor"
    );
    std::thread::sleep(Duration::from_millis(200));
    assert!(stale_resources(&instance).is_empty());
    remove_instance_domain(&instance);
    let _ = std::fs::remove_dir_all(&dir);
}
