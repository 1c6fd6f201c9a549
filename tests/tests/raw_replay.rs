//! A raw Kinect v2 recording replays through the decoder and the real
//! transform, filter and publish processes to a loopback client: a small
//! recording of synthetic packets (`pcs_kinect2_decode::synthetic`) and
//! the fixture colour JPEG, written with the raw format's writer, played
//! by `pcs acquire --source replay --decode-threads 2`; every frame
//! received holds exactly the points the in-process pipeline computes from
//! what the one-thread decoder gives for that frame's packet, with the
//! recorded sequence numbers.

use std::path::Path;
use std::time::Duration;

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion};
use pcs_acquire::kinect2::raw::{RawDecoder, synthetic_camera};
use pcs_client::{Client, ClientConfig};
use pcs_formats::kinect2_raw::{RawFrameInfo, RawRecordingWriter};
use pcs_frame::DepthFrame;
use pcs_geometry::{CalibrationFile, CameraPose, CropBox};
use pcs_kinect2_decode::DecodeThreads;
use pcs_kinect2_decode::synthetic::{synthetic_packet, synthetic_tables};
use pcs_tests::{
    PcsProcess, StagesAfterAcquire, args, assert_points_match, collect_frames, default_filter,
    reference_points_of, remove_instance_domain, stale_resources, temp_dir, test_endpoints,
    unique_instance, wait_exit,
};

const FRAMES: u64 = 6;
const CAMERA_SEED: u64 = 9;
/// The recorded sequence numbers start here (a camera's later frames).
const FIRST_SEQ: u64 = 500;

fn fixture_jpeg() -> Vec<u8> {
    std::fs::read(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../acquire/tests/fixtures/colour-1920x1080.jpg"),
    )
    .expect("the fixture JPEG")
}

/// The packet of frame `i` (its own seed, so frames differ).
fn packet(i: u64) -> Vec<u8> {
    synthetic_packet(&synthetic_tables(CAMERA_SEED), 100 + i)
}

/// A raw recording of `FRAMES` synthetic frames at `file`; its camera.
fn write_recording(file: &Path) -> pcs_formats::kinect2_raw::RawHeader {
    let camera = synthetic_camera(1, CAMERA_SEED);
    let jpeg = fixture_jpeg();
    let mut w = RawRecordingWriter::create(file, &camera, false).expect("create");
    for i in 0..FRAMES {
        let info = RawFrameInfo {
            seq: FIRST_SEQ + i,
            capture_time_ns: 1_797_000_000_000_000_000 + i * 33_333_333,
            depth_timestamp: 1000 + 267 * i as u32,
            depth_sequence: i as u32,
            colour_timestamp: 990 + 267 * i as u32,
            colour_sequence: i as u32,
            ..RawFrameInfo::default()
        };
        w.append(&info, &packet(i), &jpeg).expect("append");
    }
    w.finish().expect("finish");
    camera
}

#[test]
fn a_raw_recording_replays_through_the_decoder_to_the_client() {
    let dir = temp_dir("rawreplay");
    let file = dir.join("camera1.pcsraw");
    let camera = write_recording(&file);
    let jpeg = fixture_jpeg();

    // The pose: 3 m above the field centre looking straight down, so the
    // synthetic scene's 1–3 m readings land on the field above the floor.
    let decoder = RawDecoder::new(&camera, DecodeThreads::One).expect("decoder");
    let down = Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);
    let pose = CameraPose {
        field_from_camera: Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 3000.0),
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(down)),
        ),
    };
    let calibration = CalibrationFile::new(decoder.intrinsics(), &pose);
    let calibration_file = dir.join("camera1.toml");
    std::fs::write(&calibration_file, calibration.to_toml()).unwrap();
    // As the transform stage reads it.
    let calibration = CalibrationFile::load(&calibration_file).expect("calibration");

    // What the pipeline must send for each frame: the decoder's frame
    // through the in-process transform, filter and packing.
    let crop = CropBox::default();
    let mut reference = RawDecoder::new(&camera, DecodeThreads::One).expect("decoder");
    let expected: Vec<_> = (0..FRAMES)
        .map(|i| {
            let mut frame: Box<DepthFrame> = DepthFrame::boxed_zeroed();
            frame.header.width = 512;
            frame.header.height = 424;
            let (depth, colour) = frame.pixels_mut();
            reference
                .decode(&packet(i), &jpeg, depth, colour)
                .expect("decodes");
            reference_points_of(&frame, &calibration, &mut default_filter(&crop))
        })
        .collect();
    for (i, points) in expected.iter().enumerate() {
        assert!(points.len() > 5000, "frame {i}: {} points", points.len());
        assert!(points.iter().any(|p| p.rgb555 != 0), "frame {i}: no colour");
    }
    assert_ne!(expected[0], expected[1], "frames differ");

    let instance = unique_instance("rawplay");
    let endpoints = test_endpoints(241, &[1]);
    let client = Client::start(ClientConfig {
        accept_partial: false,
        ..ClientConfig::new(endpoints.clone())
    })
    .expect("client");
    let stages = StagesAfterAcquire::spawn(
        &instance,
        1,
        &endpoints[0],
        &calibration_file.to_string_lossy(),
    );
    let file_s = file.to_string_lossy().into_owned();
    // Decoded on two threads, checked against the one-thread reference.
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
        "--decode-threads",
        "2",
    ]));

    let received = collect_frames(&client, &[1], FRAMES as usize, Duration::from_secs(90))
        .remove(&1)
        .unwrap_or_default();
    let status = wait_exit(&mut replay, Duration::from_secs(60), "raw replay");
    assert!(status.success(), "replaying acquire exited with {status}");
    assert!(
        received.len() >= FRAMES as usize - 1,
        "only {} of {FRAMES} replayed frames arrived",
        received.len()
    );
    for f in &received {
        let seq = u64::from(f.frame_seq);
        let i = seq
            .checked_sub(FIRST_SEQ)
            .filter(|&i| i < FRAMES)
            .unwrap_or_else(|| panic!("seq {seq} was not recorded"));
        assert_points_match(f, &expected[i as usize], &format!(" (raw frame {i})"));
    }
    eprintln!(
        "raw replay: {} of {FRAMES} frames arrived, each the decoder's points ({} to {})",
        received.len(),
        expected.iter().map(Vec::len).min().unwrap_or(0),
        expected.iter().map(Vec::len).max().unwrap_or(0)
    );
    client.stop();
    stages.stop();
    std::thread::sleep(Duration::from_millis(200));
    assert!(stale_resources(&instance).is_empty());
    remove_instance_domain(&instance);
    let _ = std::fs::remove_dir_all(&dir);
}

/// `pcs export` takes a frame of a raw recording as it takes one of a pcs
/// recording: decoded as the replay decodes it, deprojected with the
/// recorded IR camera's intrinsics; and every frame to MCAP.
#[test]
fn export_decodes_a_raw_recordings_frame_to_the_decoders_cloud() {
    let dir = temp_dir("rawexport");
    let file = dir.join("camera1.pcsraw");
    let camera = write_recording(&file);
    let out = dir.join("frame2.pcd");
    let status = std::process::Command::new(pcs_tests::pcs_bin())
        .arg("export")
        .arg("--recording")
        .arg(&file)
        .args(["--frame", "2", "--organized", "--out"])
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success(), "pcs export exited with {status}");
    let ours = pcs_formats::pcd::read(&out).unwrap();

    let mut decoder = RawDecoder::new(&camera, DecodeThreads::One).expect("decoder");
    let mut depth = vec![0u16; 512 * 424];
    let mut colour = vec![pcs_geometry::Rgb8::default(); 512 * 424];
    decoder
        .decode(&packet(2), &fixture_jpeg(), &mut depth, &mut colour)
        .expect("decodes");
    let k = decoder.intrinsics();
    let rgb: Vec<[u8; 3]> = colour.iter().map(|c| [c.r, c.g, c.b]).collect();
    let intrinsics = pcs_formats::Intrinsics {
        fx: k.fx,
        fy: k.fy,
        cx: k.cx,
        cy: k.cy,
    };
    let expected =
        pcs_formats::depth_to_cloud(&depth, 512, 424, intrinsics, 1000.0, Some(&rgb), true)
            .unwrap();
    // Point by point (an organized cloud's missing points are NaN, which
    // no comparison equals).
    assert_eq!((ours.width, ours.height), (512, 424));
    assert_eq!(ours.points.len(), expected.points.len());
    for (i, (a, b)) in ours.points.iter().zip(&expected.points).enumerate() {
        assert_eq!(a.is_valid(), b.is_valid(), "point {i}");
        if a.is_valid() {
            assert_eq!((a.x, a.y, a.z, a.rgb), (b.x, b.y, b.z, b.rgb), "point {i}");
        }
    }
    let valid = ours.valid_points().count();
    assert!(valid > 50_000, "{valid} valid points");

    let mcap = dir.join("all.mcap");
    let status = std::process::Command::new(pcs_tests::pcs_bin())
        .arg("export")
        .arg("--recording")
        .arg(&file)
        .arg("--out")
        .arg(&mcap)
        .status()
        .unwrap();
    assert!(status.success(), "pcs export to MCAP exited with {status}");
    let mut reader = pcs_formats::mcap::McapReader::open(&mcap).unwrap();
    let mut depth_times = Vec::new();
    while let Some(m) = reader.next_message().unwrap() {
        if m.channel.topic == "/pcs/camera1/depth" {
            depth_times.push(m.log_time);
        }
    }
    let recorded: Vec<u64> = (0..FRAMES)
        .map(|i| 1_797_000_000_000_000_000 + i * 33_333_333)
        .collect();
    assert_eq!(
        depth_times, recorded,
        "one depth image a frame, at its capture time"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
