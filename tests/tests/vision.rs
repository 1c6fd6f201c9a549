//! Perception on the simulated match, in-process: the four cameras'
//! clouds as the pipeline sends them, merged, detected, tracked and scored
//! against the simulator's truth (read as the JSON recordings hold).
//! The full measurement is `pcs vision --eval` (docs/VISION.md); this
//! checks a second of frames spread over ten, a fall included.

use pcs_geometry::CropBox;
use pcs_sim::{SimulatedKinect, shutter_phase};
use pcs_tests::reference_points_in;
use pcs_vision::eval::{EvalSummary, Evaluation, TruthFrame, scored_at};
use pcs_vision::{Perception, Tracker, VisionConfig};

/// Detects and tracks `frames` in order, scoring those marked `true`.
fn evaluate(
    scene: &pcs_sim::SimConfig,
    frames: impl Iterator<Item = (u64, bool)>,
    config: VisionConfig,
) -> EvalSummary {
    let crop = CropBox::default();
    // Each camera shows the instant of its shutter phase; the cloud is
    // scored at its newest frame's, as `pcs vision --eval` does.
    let scene_time_s = |camera: u16, seq: u64| (seq as f64 + shutter_phase(camera)) / 30.0;
    let newest = (1..=4u16)
        .max_by(|a, b| shutter_phase(*a).total_cmp(&shutter_phase(*b)))
        .unwrap();
    let camera = SimulatedKinect::paper_camera_with(1, scene)
        .unwrap()
        .with_shutter_phase(shutter_phase(newest));
    let mut tracker = Tracker::default().with_ball_radius(config.ball_radius_mm());
    let mut perception = Perception::new(config);
    let mut eval = Evaluation::new();
    for (seq, scored) in frames {
        let frames: Vec<_> = (1..=4)
            .map(|camera| {
                (
                    scene_time_s(camera, seq),
                    reference_points_in(scene, camera, seq, &crop),
                )
            })
            .collect();
        // As `pcs vision` does: the tracked balls' motion moves each
        // camera's sight to the newest frame's instant.
        perception.set_ball_motion(
            tracker.time_s(),
            tracker
                .balls()
                .iter()
                .map(|b| (b.centre_mm, b.velocity_mm_s)),
        );
        let mut detections = perception.detect_frames(frames.iter().map(|(t, f)| (*t, f)));
        let fed = tracker.update(scene_time_s(newest, seq), &mut detections);
        if !scored {
            continue;
        }
        let (robots, balls) = scored_at(seq, |s| TruthFrame::of(&camera.ground_truth(s)).ok())
            .unwrap()
            .unwrap();
        eval.add(&robots, &balls, &detections, &fed, &tracker);
    }
    eval.summary(30.0)
}

/// The simulator draws the paper's robots (170–190 mm) on the paper's field.
fn simulator_config() -> VisionConfig {
    let mut c = VisionConfig::default().with_field(&pcs_sim::FIELD);
    c.ball_diameter_mm = 2.0 * pcs_sim::BALL_RADIUS_MM;
    c.robot_min_height_mm = 150.0;
    c
}

#[test]
fn robots_and_ball_of_the_simulated_match_are_found_where_they_are() {
    // Every 10th frame of 10 s: robot 0 falls at 2 s and lies until 5.8 s.
    let s = evaluate(
        &pcs_sim::SimConfig::DEFAULT,
        (0..300).step_by(10).map(|seq| (seq, true)),
        simulator_config(),
    );
    println!("{}", serde_json::to_string_pretty(&s).unwrap());
    assert_eq!(s.frames, 30);
    // Robots mid-fall (about 3 % of robot-frames here) are the misses.
    assert!(s.robot_recall >= 0.95, "{s:?}");
    assert!(s.robot_precision >= 0.97, "{s:?}");
    assert!(s.position_error_mm.p95 <= 20.0, "{s:?}");
    assert!(s.heading_error_deg.p95 <= 5.0, "{s:?}");
    assert_eq!(s.team_accuracy, 1.0, "{s:?}");
    assert!(s.fallen_accuracy >= 0.99, "{s:?}");
    assert_eq!(s.id_switches_per_robot_minute, 0.0, "{s:?}");
    assert_eq!(s.ball_recall, 1.0, "{s:?}");
    assert!(s.ball_error_mm.p95 <= 15.0, "{s:?}");
}

#[test]
fn the_humanoid_match_is_found_where_it_is() {
    // Fifteen frames in a row at the start of every 2 s of 20 s of seed 1,
    // the last ten scored (the first five let the tracks' velocities and
    // headings settle, as at 30 Hz): 3 v 3 humanoids of 250–450 mm, two of
    // them touching, a fall, the ball kicked and under a robot.
    let scene = pcs_sim::SimConfig::new(pcs_sim::SceneKind::HumanoidMatch, 1);
    let config =
        VisionConfig::default().with_field(&pcs_geometry::field::FieldDimensions::SSL_HUMANOID);
    let frames = (0..10u64).flat_map(|k| (0..15).map(move |i| (k * 60 + i, i >= 5)));
    let s = evaluate(&scene, frames, config);
    println!("{}", serde_json::to_string_pretty(&s).unwrap());
    assert_eq!(s.frames, 100);
    assert!(s.robot_recall >= 0.97, "{s:?}");
    assert!(s.robot_precision >= 0.97, "{s:?}");
    assert!(s.position_error_mm.p95 <= 20.0, "{s:?}");
    assert!(s.heading_error_deg.p95 <= 5.0, "{s:?}");
    assert_eq!(s.team_accuracy, 1.0, "{s:?}");
    assert!(s.fallen_accuracy >= 0.99, "{s:?}");
    assert!(s.ball_recall >= 0.95, "{s:?}");
    assert!(s.ball_error_mm.p95 <= 15.0, "{s:?}");
}
