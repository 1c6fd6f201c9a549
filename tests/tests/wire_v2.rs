//! Wire version 2 across processes and sockets, on loopback: `pcs up --wire
//! 2` delivers exactly the in-process reference; two installations on the
//! same groups with different field ids each see only their own field;
//! datagrams injected without the key are dropped and counted, never
//! merged. And the compact encoding's size on the simulated match.

use std::collections::BTreeMap;
use std::convert::Infallible;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use pcs_client::{CameraEndpoint, CameraFrame, Client, ClientConfig};
use pcs_geometry::CropBox;
use pcs_sim::{SceneKind, SimConfig};
use pcs_tests::{
    PcsProcess, assert_points_match, collect_frames, reference_points_in, remove_instance_domain,
    stop_cleanly, test_endpoints, unique_instance, up_args,
};
use pcs_wire::{AuthKey, FrameEncoder, FrameHeader, V2Options, WirePoint};

/// Every frame has exactly the points the in-process pipeline computes for
/// its sequence number with `sim` (version 2 is lossless at the wire's
/// resolution; the stage processes round as the in-process code does, up
/// to 1 mm as in `end_to_end.rs`).
fn assert_reference(frames: &BTreeMap<u16, Vec<CameraFrame>>, cameras: &[u16], sim: &SimConfig) {
    for &camera in cameras {
        let got = frames
            .get(&camera)
            .unwrap_or_else(|| panic!("no frame of camera {camera} (seed {})", sim.seed));
        assert!(got.len() >= 3, "camera {camera}: only {} frames", got.len());
        for frame in got {
            let expected =
                reference_points_in(sim, camera, u64::from(frame.frame_seq), &CropBox::default());
            assert_points_match(frame, &expected, &format!(" (seed {})", sim.seed));
        }
    }
}

fn key_file(name: &str, key: &[u8]) -> PathBuf {
    let path = std::env::temp_dir().join(format!("pcs-{}-{name}.key", std::process::id()));
    std::fs::write(&path, key).unwrap();
    path
}

fn client(endpoints: &[CameraEndpoint], field_id: u16, key: Option<AuthKey>) -> Client {
    let mut config = ClientConfig::new(endpoints.to_vec());
    config.max_age = Duration::from_millis(2000);
    // Frames are compared point for point: one that lost a datagram on a
    // loaded machine is left out, not compared.
    config.accept_partial = false;
    config.field_id = field_id;
    config.key = key;
    Client::start(config).expect("client starts on loopback")
}

/// A host without the key sends camera 1 frames of its own to `endpoint`
/// until `stop`: untagged, tagged under a guessed key, and version 1, with
/// sequence numbers around the real ones. Returns the datagrams sent.
fn inject(endpoint: CameraEndpoint, field_id: u16, stop: Arc<AtomicBool>) -> u64 {
    let sender = pcs_publish::MulticastSender::new(
        endpoint.group,
        endpoint.port,
        std::net::Ipv4Addr::LOCALHOST,
        1,
    )
    .unwrap();
    let guessed = AuthKey::new(b"a guess at field 1's key").unwrap();
    let mut encoders = [
        FrameEncoder::v2(V2Options {
            field_id,
            key: None,
            parity: 0,
        }),
        FrameEncoder::v2(V2Options {
            field_id,
            key: Some(guessed),
            parity: 0,
        }),
        FrameEncoder::new(),
    ];
    let fake: Vec<WirePoint> = (0..600)
        .map(|i| WirePoint::new(9000 + i, -9000, 3000, 0x7c00))
        .collect();
    let mut sent = 0u64;
    let mut seq = 0u32;
    // Bounded: at most 60 s of one frame every 5 ms.
    let deadline = Instant::now() + Duration::from_secs(60);
    while !stop.load(Ordering::Relaxed) && Instant::now() < deadline {
        seq = (seq + 1) % 400;
        let now_ns = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos() as u64;
        let header = FrameHeader {
            camera_id: endpoint.camera_id,
            frame_seq: seq,
            capture_time_ns: now_ns,
            sent_time_ns: now_ns,
            points_in_frame: fake.len() as u32,
        };
        let encoder = &mut encoders[seq as usize % 3];
        if let Ok(n) = encoder.encode(&header, &fake, |d| sender.send(d)) {
            sent += n as u64;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    sent
}

#[test]
fn two_fields_on_one_network_each_see_their_own_and_no_forged_point() {
    let cameras = [1u16, 2];
    // Both installations use the same groups and ports, as two `pcs up`
    // with default endpoints on one venue network would.
    let endpoints = test_endpoints(230, &cameras);
    let key_a = b"field A's shared key, 32 bytes..";
    let key_path = key_file("field-a", key_a);
    let sim_a = SimConfig::DEFAULT;
    let sim_b = SimConfig::new(SceneKind::Match, 7);

    let client_a = client(&endpoints, 1, Some(AuthKey::new(key_a).unwrap()));
    let client_b = client(&endpoints, 2, None);
    let (instance_a, instance_b) = (unique_instance("w2a"), unique_instance("w2b"));
    let mut args_a = up_args(&instance_a, &endpoints);
    args_a.extend(
        ["--wire", "2", "--field-id", "1", "--key-file"]
            .map(String::from)
            .into_iter()
            .chain([key_path.to_str().unwrap().to_string()]),
    );
    let mut args_b = up_args(&instance_b, &endpoints);
    args_b.extend(["--wire", "2", "--field-id", "2", "--seed", "7"].map(String::from));
    let mut up_a = PcsProcess::spawn(&args_a);
    let mut up_b = PcsProcess::spawn(&args_b);
    let stop = Arc::new(AtomicBool::new(false));
    let injector = {
        let stop = Arc::clone(&stop);
        let endpoint = endpoints[0];
        std::thread::spawn(move || inject(endpoint, 1, stop))
    };

    let frames_a = collect_frames(&client_a, &cameras, 4, Duration::from_secs(60));
    let frames_b = collect_frames(&client_b, &cameras, 4, Duration::from_secs(60));
    stop.store(true, Ordering::Relaxed);
    let injected = injector.join().unwrap();
    // Each client has exactly its installation's frames: A's seed and key,
    // B's seed.
    assert_reference(&frames_a, &cameras, &sim_a);
    assert_reference(&frames_b, &cameras, &sim_b);

    let (a, b) = (client_a.stats(), client_b.stats());
    let (a1, b1) = (&a.cameras[&1], &b.cameras[&1]);
    // A holds the key: B's stream and every injected datagram fail the tag.
    assert!(injected > 100, "{injected} datagrams injected");
    assert!(
        a1.unauthenticated > injected / 2,
        "camera 1 of field A: {} unauthenticated of {injected} injected and B's: {a1:?}",
        a1.unauthenticated
    );
    assert_eq!(a1.decode_errors, a1.unauthenticated, "{a1:?}");
    // B holds no key: it cannot check tags, so it tells A's stream (and
    // the forger claiming field 1) by field id.
    assert!(b1.foreign_field > 0, "{b1:?}");
    assert_eq!(b.cameras[&2].unauthenticated, 0);
    assert!(b.cameras[&2].foreign_field > 0, "{:?}", b.cameras[&2]);
    // Version 1 is field 0: the injected version-1 datagrams are B's
    // foreign field too, never B's frames.
    for stats in [&a, &b] {
        for c in stats.cameras.values() {
            assert_eq!(c.foreign_camera, 0);
            assert_eq!(c.inconsistent, 0, "{c:?}");
        }
    }
    stop_cleanly(&mut up_a, &instance_a);
    stop_cleanly(&mut up_b, &instance_b);
    client_a.stop();
    client_b.stop();
    remove_instance_domain(&instance_a);
    remove_instance_domain(&instance_b);
    let _ = std::fs::remove_file(&key_path);
}

#[test]
fn a_bad_key_file_stops_pcs_up_before_it_starts_anything() {
    let instance = unique_instance("w2key");
    let endpoints = test_endpoints(231, &[1]);
    let short = key_file("short", b"too short");
    let mut args = up_args(&instance, &endpoints);
    args.extend(
        ["--wire", "2", "--key-file"]
            .map(String::from)
            .into_iter()
            .chain([short.to_str().unwrap().to_string()]),
    );
    let out = std::process::Command::new(pcs_tests::pcs_bin())
        .args(&args)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("--key-file") && stderr.contains(short.to_str().unwrap()),
        "{stderr}"
    );
    assert!(
        stderr.contains("9 bytes") && stderr.contains("at least 16"),
        "{stderr}"
    );
    let _ = std::fs::remove_file(&short);
    remove_instance_domain(&instance);
}

/// Bytes on the wire for the simulated match, four cameras, versions 1 and
/// 2 (docs/PROTOCOL.md, "Version 2": the figures quoted there). Runs the
/// in-process pipeline, no process or socket.
#[test]
fn the_compact_encoding_takes_under_3_5_bytes_a_point_on_the_simulated_match() {
    let key = AuthKey::new(b"sixteen byte key").unwrap();
    let mut total_points = 0usize;
    let mut bytes = [0usize; 3];
    let mut datagrams = [0usize; 3];
    eprintln!(
        "camera | points/frame | v1 B/pt | v2 B/pt | v2+tag B/pt | v1 MB/s | v2 MB/s (30 fps)"
    );
    for camera in 1..=4u16 {
        let mut cam_points = 0usize;
        let mut cam_bytes = [0usize; 3];
        let frames = 8;
        for k in 0..frames {
            let seq = k * 37;
            let points = pcs_tests::reference_points(camera, seq, &CropBox::default());
            let header = FrameHeader {
                camera_id: camera,
                frame_seq: seq as u32,
                capture_time_ns: 1,
                sent_time_ns: 2,
                points_in_frame: points.len() as u32,
            };
            let mut encoders = [
                FrameEncoder::new(),
                FrameEncoder::v2(V2Options::default()),
                FrameEncoder::v2(V2Options {
                    field_id: 1,
                    key: Some(key.clone()),
                    parity: 0,
                }),
            ];
            for (v, encoder) in encoders.iter_mut().enumerate() {
                let mut decoded = Vec::new();
                encoder
                    .encode(&header, &points, |d| {
                        assert!(d.len() <= pcs_wire::MAX_DATAGRAM_LEN);
                        cam_bytes[v] += d.len();
                        datagrams[v] += 1;
                        decoded.extend(pcs_wire::decode(d).unwrap().points());
                        Ok::<(), Infallible>(())
                    })
                    .unwrap();
                assert_eq!(decoded, points, "lossless, camera {camera} frame {seq}");
            }
            cam_points += points.len();
        }
        let per_frame = cam_points as f64 / frames as f64;
        let bpp = |v: usize| cam_bytes[v] as f64 / cam_points as f64;
        eprintln!(
            "{camera} | {per_frame:.0} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2}",
            bpp(0),
            bpp(1),
            bpp(2),
            bpp(0) * per_frame * 30.0 / 1e6,
            bpp(1) * per_frame * 30.0 / 1e6,
        );
        total_points += cam_points;
        for v in 0..3 {
            bytes[v] += cam_bytes[v];
        }
    }
    let bpp: Vec<f64> = bytes
        .iter()
        .map(|&b| b as f64 / total_points as f64)
        .collect();
    eprintln!(
        "all | {:.0} | {:.2} | {:.2} | {:.2} | datagrams per frame v1 {:.1}, v2 {:.1}",
        total_points as f64 / 32.0,
        bpp[0],
        bpp[1],
        bpp[2],
        datagrams[0] as f64 / 32.0,
        datagrams[1] as f64 / 32.0
    );
    assert!(bpp[0] > 8.0, "version 1 is 8 bytes a point and its headers");
    assert!(bpp[1] <= 3.5, "version 2: {:.2} bytes per point", bpp[1]);
    assert!(
        bpp[2] <= 3.5,
        "version 2 with tags: {:.2} bytes per point",
        bpp[2]
    );
}
