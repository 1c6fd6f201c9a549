//! Calibration against the truth: the simulator's calibration scene with
//! its Kinect v2 noise, from the paper's four positions and others around
//! the field, with and without clutter; and the plane detector against
//! PCL's and Open3D's own test data.

use nalgebra::{Point3, Vector3};
use pcs_calibrate::depth::DepthAverage;
use pcs_calibrate::{CalibrateOptions, Quadrant, RansacOptions, ransac_plane, solve};
use pcs_geometry::{CameraPose, Intrinsics, Rgb8};
use pcs_sim::{BoardLayout, SceneKind, SimConfig, SimulatedKinect};

/// Frames averaged per calibration, as `pcs calibrate` does by default.
const FRAMES: usize = 10;

fn view(pose: CameraPose, clutter: bool, seed: u64, frames: usize) -> Vec<Point3<f64>> {
    let config = SimConfig::new(SceneKind::Calibration { clutter }, seed);
    view_of(pose, &config, frames)
}

fn view_of(pose: CameraPose, config: &SimConfig, frames: usize) -> Vec<Point3<f64>> {
    let k = Intrinsics::KINECT_V2;
    let mut sim = SimulatedKinect::with_config(k, pose, config);
    let mut depth = vec![0u16; k.pixels()];
    let mut colour = vec![Rgb8::default(); k.pixels()];
    let mut avg = DepthAverage::new(k.width as usize, k.height as usize);
    for f in 0..frames {
        sim.render(f as u64, &mut depth, &mut colour);
        avg.add(&depth).unwrap();
    }
    avg.points(&k)
}

/// (rotation error °, position error mm) of a calibration of `truth`.
fn errors(truth: &CameraPose, found: &CameraPose) -> (f64, f64) {
    let r = truth.rotation().inverse() * found.rotation();
    (
        r.angle().to_degrees(),
        (truth.position_mm() - found.position_mm()).norm(),
    )
}

fn paper_pose(id: u16) -> CameraPose {
    SimulatedKinect::paper_pose(id).unwrap()
}

#[test]
fn paper_cameras_calibrate_to_a_twentieth_of_a_degree_and_two_mm() {
    for (clutter, seed) in [(false, 2019), (true, 2019), (true, 7)] {
        for id in 1..=4u16 {
            let truth = paper_pose(id);
            let pts = view(truth, clutter, seed + id as u64, FRAMES);
            let t0 = std::time::Instant::now();
            let sol = solve(&pts, &CalibrateOptions::default())
                .unwrap_or_else(|e| panic!("camera {id} clutter {clutter}: {e}"));
            let ms = t0.elapsed().as_secs_f64() * 1e3;
            let (rot, pos) = errors(&truth, &sol.pose);
            let paper = solve(
                &pts,
                &CalibrateOptions {
                    refine: false,
                    ..CalibrateOptions::default()
                },
            )
            .unwrap();
            let (prot, ppos) = errors(&truth, &paper.pose);
            println!(
                "camera {id} clutter {clutter} seed {seed}: rotation {rot:.4}° position {pos:.2} mm \
                 ({ms:.0} ms; without refinement {prot:.4}° {ppos:.2} mm); inliers {:?}",
                sol.planes
                    .iter()
                    .map(|p| p.inliers.len())
                    .collect::<Vec<_>>()
            );
            assert!(
                rot <= 0.05,
                "camera {id} clutter {clutter}: rotation off by {rot}°"
            );
            assert!(
                pos <= 2.0,
                "camera {id} clutter {clutter}: position off by {pos} mm"
            );
        }
    }
}

/// Where the boards of a view extend from the origin, from their points
/// through the true pose: the mean field x of the xz board's points and
/// the mean field y of the yz board's (mm).
fn board_extensions(points: &[Point3<f64>], truth: &CameraPose) -> (f64, f64) {
    let (mut x, mut y) = ((0.0, 0usize), (0.0, 0usize));
    for p in points {
        let f = truth.field_from_camera * p;
        // Above the floor and inside the boards' reach (the goals are
        // 2 m out).
        if f.z < 100.0 || f.x.abs() > 1200.0 || f.y.abs() > 1200.0 {
            continue;
        }
        if f.y.abs() < 20.0 {
            x = (x.0 + f.x, x.1 + 1);
        } else if f.x.abs() < 20.0 {
            y = (y.0 + f.y, y.1 + 1);
        }
    }
    (x.0 / x.1.max(1) as f64, y.0 / y.1.max(1) as f64)
}

/// The paper's sign rule: with `--quadrant`, the quadrant decides which
/// board is which and the signs of the axes, whichever way the boards
/// extend from the corner. From each of the paper's cameras (one per
/// quadrant), with and without clutter, boards laid as documented (along
/// +x and +y) and laid toward the camera (along the signs of its x and y)
/// calibrate within the same bound.
#[test]
fn with_the_quadrant_given_boards_laid_either_way_calibrate_alike() {
    const ROTATION_BOUND_DEG: f64 = 0.05;
    const POSITION_BOUND_MM: f64 = 2.0;
    for (layout, clutter) in [
        (BoardLayout::Documented, false),
        (BoardLayout::TowardCamera, false),
        (BoardLayout::Documented, true),
        (BoardLayout::TowardCamera, true),
    ] {
        for id in 1..=4u16 {
            let truth = paper_pose(id);
            let at = truth.position_mm();
            let quadrant = Quadrant::of(&at).unwrap();
            let seed = 900 + id as u64;
            let config =
                SimConfig::new(SceneKind::Calibration { clutter }, seed).with_boards(layout);
            let pts = view_of(truth, &config, FRAMES);
            // The scene shows the boards as laid.
            let (sx, sy) = match layout {
                BoardLayout::Documented => (1.0, 1.0),
                BoardLayout::TowardCamera => quadrant.signs(),
            };
            let (x_mm, y_mm) = board_extensions(&pts, &truth);
            assert!(
                x_mm * sx > 100.0 && y_mm * sy > 100.0,
                "camera {id} {layout:?} clutter {clutter}: the boards extend to x {x_mm:.0} mm \
                 and y {y_mm:.0} mm"
            );
            let options = CalibrateOptions {
                quadrant: Some(quadrant),
                ..CalibrateOptions::default()
            };
            let sol = solve(&pts, &options)
                .unwrap_or_else(|e| panic!("camera {id} {layout:?} clutter {clutter}: {e}"));
            let (rot, pos) = errors(&truth, &sol.pose);
            println!(
                "camera {id} (quadrant {}) boards {layout:?} (xz board's mean x {x_mm:+.0} mm, \
                 yz board's mean y {y_mm:+.0} mm) clutter {clutter}: rotation {rot:.4}° \
                 position {pos:.2} mm",
                quadrant.0
            );
            assert!(
                rot <= ROTATION_BOUND_DEG && pos <= POSITION_BOUND_MM,
                "camera {id} {layout:?} clutter {clutter}: rotation off by {rot}°, position by \
                 {pos} mm"
            );
        }
    }
}

#[test]
fn other_positions_around_the_field_calibrate_too() {
    let positions = [
        (
            Point3::new(3200.0, 600.0, 1500.0),
            Point3::new(300.0, 300.0, 0.0),
        ),
        (
            Point3::new(-1000.0, 2600.0, 900.0),
            Point3::new(200.0, 0.0, 100.0),
        ),
        (
            Point3::new(-2500.0, -800.0, 2000.0),
            Point3::new(0.0, 200.0, 0.0),
        ),
        (
            Point3::new(1200.0, -2400.0, 1300.0),
            Point3::new(400.0, 200.0, 0.0),
        ),
        (
            Point3::new(-3300.0, 2200.0, 2400.0),
            Point3::new(0.0, 0.0, 0.0),
        ),
        (
            Point3::new(600.0, 3000.0, 1200.0),
            Point3::new(300.0, 0.0, 200.0),
        ),
        (
            Point3::new(2000.0, 1500.0, 700.0),
            Point3::new(0.0, 0.0, 200.0),
        ),
    ];
    for (k, (at, target)) in positions.into_iter().enumerate() {
        let truth = CameraPose::looking_at(at, target);
        let pts = view(truth, k % 2 == 1, 300 + k as u64, FRAMES);
        let sol = solve(&pts, &CalibrateOptions::default())
            .unwrap_or_else(|e| panic!("camera at {at}: {e}"));
        let (rot, pos) = errors(&truth, &sol.pose);
        println!("camera at {at:?}: rotation {rot:.4}° position {pos:.2} mm");
        assert!(rot <= 0.05, "camera at {at}: rotation off by {rot}°");
        assert!(pos <= 2.0, "camera at {at}: position off by {pos} mm");
    }
}

fn shared_cloud_points(name: &str) -> Option<Vec<Point3<f64>>> {
    let dir = pcs_tests::shared_data_dir()?;
    let cloud = pcs_formats::pcd::read(dir.join(name)).unwrap();
    Some(
        cloud
            .points
            .iter()
            .filter(|p| p.is_valid())
            .map(|p| Point3::new(f64::from(p.x), f64::from(p.y), f64::from(p.z)))
            .collect(),
    )
}

/// PCL's own test (`test/segmentation/test_segmentation.cpp`, SAC plane):
/// threshold 0.03 m, its default 50 iterations.
#[test]
fn pcl_oracle_plane() {
    let Some(pts) = shared_cloud_points("pcl_sac_plane_test.pcd") else {
        return;
    };
    for seed in 0..5 {
        let options = RansacOptions {
            seed,
            ..RansacOptions::pcl(0.03)
        };
        let model = ransac_plane(&pts, &options).unwrap();
        let [a, b, c, d] = model.plane.coefficients();
        println!(
            "seed {seed}: {} inliers of {}, (a/d, b/d, c/d) = ({:.4}, {:.4}, {:.4}), {} iterations",
            model.inliers.len(),
            pts.len(),
            a / d,
            b / d,
            c / d,
            model.iterations
        );
        assert!(model.inliers.len() > 2000, "{}", model.inliers.len());
        for (got, want) in [(a / d, -0.8964), (b / d, -0.5868), (c / d, -1.208)] {
            assert!((got - want).abs() < 0.1, "seed {seed}: {got} vs {want}");
        }
    }
}

/// Open3D's `segment_plane(distance_threshold=0.01, ransac_n=3,
/// num_iterations=1000)` on its fragment.
#[test]
fn open3d_oracle_plane() {
    let Some(pts) = shared_cloud_points("o3d_fragment.pcd") else {
        return;
    };
    let options = RansacOptions {
        max_iterations: 1000,
        probability: 0.999_999_99,
        ..RansacOptions::pcl(0.01)
    };
    let model = ransac_plane(&pts, &options).unwrap();
    let mut coefficients = model.plane.coefficients();
    if coefficients[2] < 0.0 {
        coefficients = coefficients.map(|v| -v);
    }
    println!(
        "{} inliers of {}: {coefficients:.3?}",
        model.inliers.len(),
        pts.len()
    );
    for (got, want) in coefficients.iter().zip([-0.06, -0.10, 0.99, -1.06]) {
        assert!((got - want).abs() < 0.1, "{coefficients:?}");
    }
}

/// The method exactly as the paper has it (RANSAC, 0.05 m, 50 iterations,
/// the three largest planes, no refinement) against ours, on the same
/// noisy single frames: ours must be at least ten times closer.
#[test]
fn an_order_of_magnitude_better_than_the_paper_method() {
    let (mut ours, mut paper) = ((0.0f64, 0.0f64), (0.0f64, 0.0f64));
    for id in [1u16, 3] {
        let truth = paper_pose(id);
        let pts = view(truth, false, 500 + id as u64, 1);
        let sol = solve(&pts, &CalibrateOptions::default()).unwrap();
        let e = errors(&truth, &sol.pose);
        ours = (ours.0.max(e.0), ours.1.max(e.1));
        let base = paper_method(&pts, &truth);
        let b = errors(&truth, &base);
        paper = (paper.0.max(b.0), paper.1.max(b.1));
        println!(
            "camera {id}, one frame: ours {:.4}° {:.2} mm, paper's method {:.3}° {:.1} mm",
            e.0, e.1, b.0, b.1
        );
    }
    assert!(
        ours.0 * 10.0 <= paper.0,
        "rotation: ours {ours:?}, paper {paper:?}"
    );
    assert!(
        ours.1 * 10.0 <= paper.1,
        "position: ours {ours:?}, paper {paper:?}"
    );
}

/// The paper's pipeline; roles and signs taken from the truth, so only
/// the method's accuracy is measured.
fn paper_method(pts: &[Point3<f64>], truth: &CameraPose) -> CameraPose {
    let options = RansacOptions {
        optimize_coefficients: false,
        ..RansacOptions::pcl(50.0)
    };
    let planes = pcs_calibrate::extract_planes(pts, &options, 3, 3);
    assert_eq!(planes.len(), 3);
    let axes = [2usize, 1, 0].map(|axis| {
        let want = truth.rotation().inverse() * Vector3::ith(axis, 1.0);
        let best = planes
            .iter()
            .max_by(|a, b| {
                a.plane
                    .normal
                    .dot(&want)
                    .abs()
                    .total_cmp(&b.plane.normal.dot(&want).abs())
            })
            .unwrap();
        let p = best.plane;
        if p.normal.dot(&want) < 0.0 {
            p.flipped()
        } else {
            p
        }
    });
    let [floor, xz, yz] = axes;
    let corner = pcs_calibrate::Plane::intersection(&floor, &xz, &yz).unwrap();
    pcs_calibrate::paper_pose(&floor, &yz, &corner)
}

#[test]
fn missing_planes_and_empty_views_are_errors_that_say_what_is_missing() {
    let e = solve(&[], &CalibrateOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("no points"), "{e}");

    // The match scene from a paper position: floor, goals and robots, no
    // boards.
    let truth = paper_pose(1);
    let config = SimConfig::new(SceneKind::Match, 4);
    let k = Intrinsics::KINECT_V2;
    let mut sim = SimulatedKinect::with_config(k, truth, &config);
    let mut depth = vec![0u16; k.pixels()];
    let mut colour = vec![Rgb8::default(); k.pixels()];
    sim.render(0, &mut depth, &mut colour);
    let mut avg = DepthAverage::new(k.width as usize, k.height as usize);
    avg.add(&depth).unwrap();
    let e = solve(&avg.points(&k), &CalibrateOptions::default())
        .unwrap_err()
        .to_string();
    println!("{e}");
    assert!(e.contains("corner") || e.contains("missing"), "{e}");

    // Only the floor and one board: the points of one board removed.
    let pts = view(truth, false, 7, 3);
    let camera_from_field = truth.field_from_camera.inverse();
    let one_board: Vec<Point3<f64>> = pts
        .iter()
        .copied()
        .filter(|p| {
            let f = truth.field_from_camera * p;
            !(f.x.abs() < 30.0 && f.y > -30.0 && f.z > 10.0)
        })
        .collect();
    let _ = camera_from_field;
    let e = solve(&one_board, &CalibrateOptions::default())
        .unwrap_err()
        .to_string();
    println!("{e}");
    assert!(e.contains("board"), "{e}");

    assert!(Quadrant::new(5).is_err());
}

/// The quadrant decides, whatever the boards' layout: camera 1's view of
/// the documented layout (boards along +x and +y, toward it) given
/// quadrant 3 is read as a camera in quadrant 3 with the boards laid
/// toward it, that is the truth turned 180° about the field z axis; given
/// quadrant 1, it is the truth.
#[test]
fn the_given_quadrant_decides_which_board_is_which() {
    let truth = paper_pose(1);
    let pts = view(truth, false, 7, 3);
    let solve_in = |q: u8| {
        let options = CalibrateOptions {
            quadrant: Some(Quadrant::new(q).unwrap()),
            ..CalibrateOptions::default()
        };
        solve(&pts, &options).unwrap_or_else(|e| panic!("quadrant {q}: {e}"))
    };
    let (rot, pos) = errors(&truth, &solve_in(1).pose);
    assert!(rot < 0.05 && pos < 2.0, "quadrant 1: {rot}° {pos} mm");
    let half_turn = nalgebra::Isometry3::rotation(Vector3::z() * std::f64::consts::PI);
    let turned = CameraPose {
        field_from_camera: half_turn * truth.field_from_camera,
    };
    let found = solve_in(3).pose;
    let (rot, pos) = errors(&turned, &found);
    println!(
        "camera 1 given quadrant 3: at {:.0?}, {rot:.4}° and {pos:.2} mm from the truth turned",
        found.position_mm()
    );
    assert!(rot < 0.05 && pos < 2.0, "quadrant 3: {rot}° {pos} mm");
}

/// Camera 1's acquire stage showing the calibration scene with clutter.
fn calibration_scene_acquire(instance: &str) -> std::process::Child {
    std::process::Command::new(pcs_tests::pcs_bin())
        .args(["acquire", "--camera", "1", "--instance", instance])
        .args(["--scene", "calibration", "--clutter"])
        .stdout(std::process::Stdio::null())
        .spawn()
        .expect("starting acquire")
}

/// Stops a stage with SIGTERM; its exit status.
fn stop_stage(mut stage: std::process::Child) -> std::process::ExitStatus {
    let _ = nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(stage.id() as i32),
        nix::sys::signal::Signal::SIGTERM,
    );
    stage.wait().expect("stage reaped")
}

/// The camera position of a `pcs calibrate --json` report of camera 1 and
/// its distance from the truth (mm).
fn camera1_position_error(report: &serde_json::Value) -> (Vec<f64>, f64) {
    let p: Vec<f64> = report["camera_position_mm"]
        .as_array()
        .expect("camera_position_mm")
        .iter()
        .map(|v| v.as_f64().expect("a number"))
        .collect();
    let error = (Point3::new(p[0], p[1], p[2]) - paper_pose(1).position_mm()).norm();
    (p, error)
}

/// `pcs calibrate --live` against a running acquire stage showing the
/// calibration scene: frames averaged off shared memory, pose within the
/// acceptance of the truth.
#[test]
fn calibrates_live_from_a_running_acquire_stage() {
    let instance = pcs_tests::unique_instance("cal_live");
    let acquire = calibration_scene_acquire(&instance);
    let out = std::process::Command::new(pcs_tests::pcs_bin())
        .args([
            "calibrate",
            "--camera",
            "1",
            "--live",
            "--instance",
            &instance,
        ])
        .args(["--frames", "5", "--json"])
        .output()
        .expect("running pcs calibrate");
    let stopped = stop_stage(acquire);
    let left = pcs_tests::stale_resources(&instance);
    pcs_tests::remove_instance_domain(&instance);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stopped.success(), "acquire stops on SIGTERM: {stopped}");
    assert!(left.is_empty(), "calibrate and acquire left {left:?}");
    assert!(stderr.contains("frame 5/5"), "progress expected: {stderr}");
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["frames_averaged"], 5);
    let (p, error) = camera1_position_error(&report);
    assert!(
        error < 2.0,
        "live calibration {p:?} is {error} mm from the truth"
    );
}

/// The same view as a 16-bit PNG depth image and as a PCD cloud in metres:
/// `pcs calibrate --depth` and `--cloud` both land within the acceptance.
#[test]
fn calibrates_from_a_depth_image_and_from_a_pcd_file() {
    let dir = std::env::temp_dir().join(format!("pcs-cal-files-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let truth = paper_pose(4);
    let k = Intrinsics::KINECT_V2;
    let config = SimConfig::new(SceneKind::Calibration { clutter: true }, 41);
    let mut sim = SimulatedKinect::with_config(k, truth, &config);
    let mut depth = vec![0u16; k.pixels()];
    let mut colour = vec![Rgb8::default(); k.pixels()];
    sim.render(0, &mut depth, &mut colour);

    let png_path = dir.join("corner.png");
    let mut enc = png::Encoder::new(std::fs::File::create(&png_path).unwrap(), k.width, k.height);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(png::BitDepth::Sixteen);
    let bytes: Vec<u8> = depth.iter().flat_map(|d| d.to_be_bytes()).collect();
    enc.write_header()
        .unwrap()
        .write_image_data(&bytes)
        .unwrap();

    let mut avg = DepthAverage::new(k.width as usize, k.height as usize);
    avg.add(&depth).unwrap();
    let cloud = pcs_formats::PointCloud {
        width: 0,
        height: 1,
        points: avg
            .points(&k)
            .iter()
            .map(|p| {
                let m = p / 1000.0;
                pcs_formats::Point::new(m.x as f32, m.y as f32, m.z as f32)
            })
            .collect(),
    };
    let cloud = pcs_formats::PointCloud {
        width: cloud.points.len() as u32,
        ..cloud
    };
    let pcd_path = dir.join("corner.pcd");
    pcs_formats::pcd::write(
        &pcd_path,
        &cloud,
        &pcs_formats::PcdWriteOptions::new(pcs_formats::PcdEncoding::Binary, false),
    )
    .unwrap();

    for source in [
        ["--depth", png_path.to_str().unwrap()],
        ["--cloud", pcd_path.to_str().unwrap()],
    ] {
        let out_path = dir.join("camera4.toml");
        let _ = std::fs::remove_file(&out_path);
        let out = std::process::Command::new(pcs_tests::pcs_bin())
            .args(["calibrate", "--camera", "4"])
            .args(source)
            .args(["--out", out_path.to_str().unwrap()])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{source:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let found = pcs_geometry::CalibrationFile::load(&out_path)
            .unwrap()
            .pose()
            .unwrap();
        let (rot, pos) = errors(&truth, &found);
        println!("{source:?}: rotation {rot:.4}° position {pos:.2} mm");
        assert!(rot <= 0.05 && pos <= 2.0, "{source:?}: {rot}° {pos} mm");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A camera close to the corner whose view cuts off the far end of the yz
/// board (its corner at y = 1000 mm projects outside the image).
#[test]
fn a_board_partly_out_of_view_still_calibrates() {
    let truth = CameraPose::looking_at(
        Point3::new(1400.0, 500.0, 900.0),
        Point3::new(300.0, -300.0, 0.0),
    );
    let k = Intrinsics::KINECT_V2;
    let camera_from_field = truth.field_from_camera.inverse();
    let u = |p: Point3<f64>| {
        let c = camera_from_field * p;
        k.fx * c.x / c.z + k.cx
    };
    let far_end = [
        Point3::new(0.0, 1000.0, 0.0),
        Point3::new(0.0, 1000.0, 600.0),
    ];
    assert!(
        far_end
            .iter()
            .all(|&p| !(0.0..k.width as f64).contains(&u(p))),
        "the test view must cut the board: u = {:?}",
        far_end.map(u)
    );
    let pts = view(truth, true, 77, FRAMES);
    let sol = solve(&pts, &CalibrateOptions::default()).unwrap();
    let (rot, pos) = errors(&truth, &sol.pose);
    println!("board cut by the image edge: rotation {rot:.4}° position {pos:.2} mm");
    assert!(rot <= 0.05 && pos <= 2.0, "{rot}° {pos} mm");
}

/// `pcs calibrate --recording` on a `pcs record` of the calibration scene:
/// the intrinsics come from the recording (stored with `--calibration`), the
/// frames are averaged, and the pose is within the acceptance of the truth.
#[test]
fn calibrates_from_a_recording_of_the_calibration_scene() {
    let instance = pcs_tests::unique_instance("cal_rec");
    let dir = std::env::temp_dir().join(format!("pcs-{instance}"));
    std::fs::create_dir_all(&dir).unwrap();
    let calibration = dir.join("camera1.toml");
    let toml = pcs_acquire::simulated_calibration(1).unwrap().to_toml();
    std::fs::write(&calibration, toml).unwrap();
    let recording = dir.join("corner.pcsrec");
    let acquire = calibration_scene_acquire(&instance);
    let record = std::process::Command::new(pcs_tests::pcs_bin())
        .args([
            "record",
            "--camera",
            "1",
            "--frames",
            "5",
            "--instance",
            &instance,
        ])
        .arg("--out")
        .arg(&recording)
        .arg("--calibration")
        .arg(&calibration)
        .output()
        .expect("running pcs record");
    stop_stage(acquire);
    pcs_tests::remove_instance_domain(&instance);
    assert!(
        record.status.success(),
        "{}",
        String::from_utf8_lossy(&record.stderr)
    );

    let out = std::process::Command::new(pcs_tests::pcs_bin())
        .args(["calibrate", "--camera", "1", "--json", "--recording"])
        .arg(&recording)
        .output()
        .expect("running pcs calibrate");
    let _ = std::fs::remove_dir_all(&dir);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["frames_averaged"], 5, "{report}");
    let (p, error) = camera1_position_error(&report);
    eprintln!("calibrated from a 5-frame recording: {p:?}, {error:.2} mm from the truth");
    assert!(
        error < 2.0,
        "calibration from the recording {p:?} is {error} mm from the truth"
    );
}
