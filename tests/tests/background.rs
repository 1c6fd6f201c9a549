//! The filter stage's background model on the simulated matches: learned
//! from frames of the empty field, it drops the goals and keeps the robots
//! and balls, every pixel's truth known (`render_labelled`).

use pcs_filter::{BackgroundLearner, Filter, OutlierRule};
use pcs_frame::{DepthFrame, FieldCloud};
use pcs_geometry::{CropBox, DepthRange};
use pcs_sim::{SceneKind, SimConfig, label};

/// Points the crop and the outlier rule keep, and of them what the
/// background also keeps, per kind of surface.
#[derive(Debug, Default)]
struct Tally {
    points: u64,
    points_kept: u64,
    objects: u64,
    objects_kept: u64,
    goals: u64,
    goals_kept: u64,
}

fn tally(config: &SimConfig) -> Tally {
    let crop = CropBox::default();
    let mut t = Tally::default();
    for camera in 1..=4 {
        let mut empty = pcs_acquire::simulated_camera_with(camera, &config.emptied()).unwrap();
        let mut sim = pcs_acquire::simulated_camera_with(camera, config).unwrap();
        let intrinsics = sim.intrinsics();
        let width = intrinsics.width as usize;
        let deprojector =
            pcs_transform::Deprojector::new(&intrinsics, &sim.pose(), DepthRange::default());
        let mut depth: Box<DepthFrame> = DepthFrame::boxed_zeroed();
        depth.header.width = intrinsics.width as u16;
        depth.header.height = intrinsics.height as u16;
        let mut field = FieldCloud::boxed_zeroed();
        // Two seconds of the empty field, its noise drawn anew each frame.
        let mut learner = BackgroundLearner::new(intrinsics, sim.pose());
        for seq in 0..60 {
            let (d, c) = depth.pixels_mut();
            empty.render(seq, d, c);
            let (d, c) = depth.pixels();
            deprojector.deproject(d, c, &mut field);
            learner.add(&field);
        }
        let background = learner.background();
        let mut without = Filter::new(crop, Some(OutlierRule::default()));
        let mut with = Filter::new(crop, Some(OutlierRule::default())).with_background(background);
        let mut labels = vec![0u8; intrinsics.pixels()];
        let mut out = FieldCloud::boxed_zeroed();
        // The match, later than the learning and at other instants.
        for seq in (100..400).step_by(30) {
            let (d, c) = depth.pixels_mut();
            sim.render_labelled(seq, d, c, &mut labels);
            let (d, c) = depth.pixels();
            deprojector.deproject(d, c, &mut field);
            with.apply(&field, width, &mut out);
            without.apply(&field, width, &mut out);
            let kept: std::collections::HashSet<u32> = with.kept_pixels().iter().copied().collect();
            for &i in without.kept_pixels() {
                let l = labels[i as usize];
                let in_kept = kept.contains(&i);
                let object = label::object_index(l).is_some() && l & label::MIXED == 0;
                let goal = l == label::GOAL;
                t.points += 1;
                t.points_kept += u64::from(in_kept);
                t.objects += u64::from(object);
                t.objects_kept += u64::from(object && in_kept);
                t.goals += u64::from(goal);
                t.goals_kept += u64::from(goal && in_kept);
            }
        }
    }
    t
}

#[test]
fn the_background_drops_the_goals_and_keeps_the_robots_and_balls() {
    for (name, config) in [
        ("paper match", SimConfig::DEFAULT),
        (
            "humanoid match",
            SimConfig::new(SceneKind::HumanoidMatch, 2),
        ),
    ] {
        let t = tally(&config);
        let share = |a: u64, b: u64| a as f64 / b.max(1) as f64;
        println!(
            "{name}: {} points after crop and outliers, {:.1} % dropped as background; goal points dropped {:.1} % ({} of them); object points kept {:.2} %",
            t.points,
            100.0 * (1.0 - share(t.points_kept, t.points)),
            100.0 * (1.0 - share(t.goals_kept, t.goals)),
            t.goals,
            100.0 * share(t.objects_kept, t.objects)
        );
        assert!(share(t.objects_kept, t.objects) >= 0.995, "{name}: {t:?}");
        assert!(t.goals * 20 > t.points, "{name}: the goals are seen: {t:?}");
        assert!(share(t.goals_kept, t.goals) <= 0.1, "{name}: {t:?}");
    }
}

#[test]
fn pcs_background_learns_the_empty_field_and_pcs_up_drops_it_exactly_as_in_process() {
    use pcs_client::{Client, ClientConfig};
    use pcs_tests::{
        PcsProcess, endpoint_args, pcs_bin, stop_cleanly, test_endpoints, unique_instance,
    };
    use std::time::{Duration, Instant};

    let dir = std::env::temp_dir().join(format!("pcs_{}_background", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("camera1.pcsbg");
    let endpoints = test_endpoints(233, &[1]);

    // The empty field, learned through the real stages.
    let instance = unique_instance("bglearn");
    let mut args: Vec<String> = [
        "up",
        "--empty-field",
        "--no-client",
        "--no-view",
        "--no-vision",
        "--instance",
        &instance,
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    args.extend(endpoint_args(&endpoints));
    let mut up = PcsProcess::spawn(&args);
    let learned = std::process::Command::new(pcs_bin())
        .args([
            "background",
            "--camera",
            "1",
            "--frames",
            "20",
            "--instance",
            &instance,
        ])
        .arg("--out")
        .arg(&file)
        .output()
        .expect("running pcs background");
    stop_cleanly(&mut up, &instance);
    let stderr = String::from_utf8_lossy(&learned.stderr);
    assert!(learned.status.success(), "pcs background failed: {stderr}");
    assert!(stderr.contains("pixels have a background"), "{stderr}");
    let background = pcs_filter::load_background(&file).unwrap();
    assert_eq!(background.frames, 20);
    let with = background.range_mm.iter().filter(|&&r| r > 0).count();
    assert!(with > 1000, "the goals are background: {with} pixels");

    // The match, through a deployment file naming the background.
    let config_file = dir.join("field.toml");
    std::fs::write(
        &config_file,
        format!(
            "[[camera]]\nid = 1\nsource = \"sim\"\nbackground = \"camera1.pcsbg\"\nendpoint = \"{}:{}\"\n",
            endpoints[0].group, endpoints[0].port
        ),
    )
    .unwrap();
    let mut client_config = ClientConfig::new(endpoints.clone());
    client_config.accept_partial = false;
    let client = Client::start(client_config).expect("client on loopback");
    let instance = unique_instance("bgmatch");
    let mut up = PcsProcess::spawn(
        &[
            "up",
            "--config",
            config_file.to_str().unwrap(),
            "--no-client",
            "--no-view",
            "--no-vision",
            "--instance",
            &instance,
        ]
        .map(String::from),
    );
    let mut frames = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(60);
    while frames.len() < 3 && Instant::now() < deadline {
        if let Some(merged) = client.recv_timeout(Duration::from_millis(100)) {
            frames.extend(
                merged
                    .frames
                    .into_iter()
                    .filter(|f| f.camera_id == 1)
                    .take(1),
            );
        }
    }
    stop_cleanly(&mut up, &instance);
    assert!(frames.len() >= 3, "only {} frames arrived", frames.len());
    let mut filter =
        Filter::new(CropBox::default(), Some(OutlierRule::default())).with_background(background);
    for frame in &frames {
        let seq = u64::from(frame.frame_seq);
        let expected =
            pcs_tests::reference_points_filtered(&SimConfig::DEFAULT, 1, seq, &mut filter);
        let without = pcs_tests::reference_points(1, seq, &CropBox::default());
        assert_eq!(frame.points, expected, "frame {seq}");
        // The goals are gone: a real share of the points.
        assert!(
            expected.len() * 10 < without.len() * 9,
            "{} of {}",
            expected.len(),
            without.len()
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
