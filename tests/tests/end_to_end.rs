//! The whole chain as a user runs it: `pcs up` starts the real stage
//! processes of four simulated cameras; an in-process client on loopback
//! receives them; what arrives is compared with what the same code computes
//! in-process on the same frames.

use std::time::{Duration, Instant};

use pcs_client::{Client, ClientConfig};
use pcs_geometry::CropBox;
use pcs_tests::{
    PcsProcess, Watched, assert_points_match, child_processes, collect_frames, independent_points,
    reference_points, remove_instance_domain, stale_resources, stop_cleanly, test_endpoints,
    unique_instance, up_args,
};

const CAMERAS: [u16; 4] = [1, 2, 3, 4];

#[test]
fn four_simulated_cameras_arrive_exactly_as_computed_in_process() {
    let instance = unique_instance("e2e");
    let endpoints = test_endpoints(201, &CAMERAS);
    let mut config = ClientConfig::new(endpoints.clone());
    config.max_age = Duration::from_millis(2000);
    // Frames are compared point for point with the reference: a frame that
    // lost a datagram on a loaded machine is left out, not compared.
    config.accept_partial = false;
    let client = Client::start(config).expect("client starts on loopback");
    let mut up = PcsProcess::spawn(&up_args(&instance, &endpoints));

    let frames = collect_frames(&client, &CAMERAS, 4, Duration::from_secs(60));
    let crop = CropBox::default();
    for &camera in &CAMERAS {
        let got = frames
            .get(&camera)
            .unwrap_or_else(|| panic!("no frame of camera {camera} arrived"));
        assert!(got.len() >= 4, "camera {camera}: only {} frames", got.len());
        for frame in got {
            assert_eq!(frame.camera_id, camera);
            let expected = reference_points(camera, u64::from(frame.frame_seq), &crop);
            assert_points_match(frame, &expected, "");

            // Independently of the stages' code: f64 deprojection and the
            // crop-box rule give the same cloud up to boundary rounding.
            let independent = independent_points(camera, u64::from(frame.frame_seq), &crop);
            let diff = independent.len().abs_diff(frame.points.len());
            assert!(
                diff * 1000 <= independent.len().max(1000),
                "camera {camera}: {} points received, {} by the crop/floor rule",
                frame.points.len(),
                independent.len()
            );
            assert!(
                frame.points.len() > 500,
                "camera {camera}: only {} points: robots and ball should be seen",
                frame.points.len()
            );
            for p in &frame.points {
                assert!(
                    p.z_mm >= 5 && crop.contains(p.x_mm as f32, p.y_mm as f32, p.z_mm as f32 + 0.5),
                    "camera {camera}: point {p:?} outside the crop box or on the floor"
                );
            }
        }
    }

    let stats = client.stats();
    for &camera in &CAMERAS {
        let c = &stats.cameras[&camera];
        assert_eq!(
            c.foreign_camera, 0,
            "camera {camera} received another camera's datagrams"
        );
        assert_eq!(c.decode_errors, 0, "camera {camera}: undecodable datagrams");
    }

    // SIGTERM stops everything cleanly and leaves nothing behind ...
    stop_cleanly(&mut up, &instance);

    // ... so a second run on the same instance works at once.
    let mut again = PcsProcess::spawn(&up_args(&instance, &endpoints));
    let before: u64 = client.stats().cameras.values().map(|c| c.frames).sum();
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut after = before;
    while Instant::now() < deadline && after < before + 20 {
        std::thread::sleep(Duration::from_millis(200));
        after = client.stats().cameras.values().map(|c| c.frames).sum();
    }
    assert!(
        after >= before + 20,
        "second pcs up delivered {} frames",
        after - before
    );
    let status = again
        .terminate(Duration::from_secs(10))
        .expect("second pcs up stops");
    assert!(status.success(), "second pcs up exited with {status}");
    client.stop();
    let left = stale_resources(&instance);
    assert!(
        left.is_empty(),
        "stale iceoryx2 resources after the second run: {left:?}"
    );
    remove_instance_domain(&instance);
}

#[test]
fn a_killed_stage_is_restarted_and_a_second_pcs_up_is_refused() {
    let instance = unique_instance("kill");
    let endpoints = test_endpoints(202, &[1]);
    let up = Watched::spawn(&up_args(&instance, &endpoints));
    // Find the transform child of this pcs up.
    let deadline = Instant::now() + Duration::from_secs(30);
    let transform = loop {
        if let Some(pid) = child_processes(up.process.child.id())
            .iter()
            .find(|(_, cmd)| cmd.contains("transform") && cmd.contains(&instance))
            .map(|(pid, _)| *pid)
        {
            break pid;
        }
        assert!(Instant::now() < deadline, "transform child never started");
        std::thread::sleep(Duration::from_millis(100));
    };
    std::thread::sleep(Duration::from_millis(500));

    // A second pcs up on the same instance would send on the same hops.
    let second = std::process::Command::new(pcs_tests::pcs_bin())
        .args(up_args(&instance, &endpoints))
        .output()
        .expect("running a second pcs up");
    let stderr = String::from_utf8_lossy(&second.stderr);
    assert!(
        !second.status.success(),
        "a second pcs up on a running instance must fail"
    );
    assert!(
        stderr.contains("camera 1") && stderr.contains("already running"),
        "{stderr}"
    );

    // A killed stage is no reason to stop: pcs up starts it again.
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(transform),
        nix::sys::signal::Signal::SIGKILL,
    )
    .expect("kill transform");
    let (_, line) = up
        .wait_stderr(Duration::from_secs(15), 0, |l| {
            l.contains("camera 1 transform stage restarted: restart 1")
        })
        .expect("pcs up restarts the killed transform");
    assert!(
        up.stderr_lines()
            .iter()
            .any(|(_, l)| l.contains("camera 1 transform stage exited (signal: 9 (SIGKILL))")),
        "pcs up must name the dead stage and how it died"
    );
    let mut up = up;
    assert!(
        matches!(up.process.child.try_wait(), Ok(None)),
        "pcs up must keep running: {line}"
    );
    stop_cleanly(&mut up.process, &instance);
    remove_instance_domain(&instance);
}

#[test]
fn the_field_hop_colour_is_the_wire_colour() {
    // The field hop packs colour once (pcs-frame), clients decode it with
    // pcs-wire: both must agree on every 24-bit colour.
    for rgb in 0..1u32 << 24 {
        let [r, g, b, _] = rgb.to_le_bytes();
        assert_eq!(
            pcs_geometry::Rgb8::new(r, g, b).to_rgb555(),
            pcs_wire::pack_rgb555(r, g, b),
            "colour {r} {g} {b}"
        );
    }
}
