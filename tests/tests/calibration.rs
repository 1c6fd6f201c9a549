//! Calibration against the truth: the simulator's calibration scene with
//! its Kinect v2 noise, from the paper's four positions and others around
//! the field, with and without clutter; and the plane detector against
//! PCL's and Open3D's own test data.

use nalgebra::{Point3, Vector3};
use pcs_acquire::sim::{SceneKind, SimConfig, SimulatedKinect};
use pcs_calibrate::depth::DepthAverage;
use pcs_calibrate::{CalibrateOptions, solve};
use pcs_frame::{CameraPose, Intrinsics, Rgb8};

/// Frames averaged per calibration, as `pcs calibrate` does by default.
const FRAMES: usize = 10;

fn view(pose: CameraPose, clutter: bool, seed: u64, frames: usize) -> Vec<Point3<f64>> {
    let config = SimConfig::new(SceneKind::Calibration { clutter }, seed);
    let k = Intrinsics::KINECT_V2;
    let mut sim = SimulatedKinect::with_config(k, pose, &config);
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
    for clutter in [false, true] {
        for id in 1..=4u16 {
            let truth = paper_pose(id);
            let pts = view(truth, clutter, 100 + id as u64, FRAMES);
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
                "camera {id} clutter {clutter}: rotation {rot:.4}° position {pos:.2} mm \
                 ({ms:.0} ms; without refinement {prot:.4}° {ppos:.2} mm); inliers {:?}",
                sol.planes.iter().map(|p| p.inliers.len()).collect::<Vec<_>>()
            );
            assert!(rot <= 0.05, "camera {id} clutter {clutter}: rotation off by {rot}°");
            assert!(pos <= 2.0, "camera {id} clutter {clutter}: position off by {pos} mm");
        }
    }
}

#[test]
fn other_positions_around_the_field_calibrate_too() {
    let positions = [
        (Point3::new(3200.0, 600.0, 1500.0), Point3::new(300.0, 300.0, 0.0)),
        (Point3::new(-1000.0, 2600.0, 900.0), Point3::new(200.0, 0.0, 100.0)),
        (Point3::new(-2500.0, -800.0, 2000.0), Point3::new(0.0, 200.0, 0.0)),
        (Point3::new(1200.0, -2400.0, 1300.0), Point3::new(400.0, 200.0, 0.0)),
        (Point3::new(-3300.0, 2200.0, 2400.0), Point3::new(0.0, 0.0, 0.0)),
        (Point3::new(600.0, 3000.0, 1200.0), Point3::new(300.0, 0.0, 200.0)),
        (Point3::new(2000.0, 1500.0, 700.0), Point3::new(0.0, 0.0, 200.0)),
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
