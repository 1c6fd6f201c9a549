//! Tests of the simulator against independent geometry and the documented
//! noise model.

use std::f64::consts::FRAC_PI_2;

use nalgebra::{Rotation3, Translation3, UnitQuaternion, Vector2};

use super::geometry::Shape;
use super::*;

struct Frame {
    depth: Vec<u16>,
    colour: Vec<Rgb8>,
    labels: Vec<u8>,
}

fn render(camera: &mut SimulatedKinect, frame_index: u64) -> Frame {
    let pixels = camera.intrinsics().pixels();
    let mut f = Frame {
        depth: vec![0xffff; pixels],
        colour: vec![Rgb8::new(1, 2, 3); pixels],
        labels: vec![0xee; pixels],
    };
    camera.render_labelled(frame_index, &mut f.depth, &mut f.colour, &mut f.labels);
    f
}

fn exact_config(scene: SceneKind) -> SimConfig {
    SimConfig::new(scene, SimConfig::DEFAULT_SEED).with_noise(false)
}

fn exact_camera(id: u16) -> SimulatedKinect {
    SimulatedKinect::paper_camera_with(id, &exact_config(SceneKind::Match)).unwrap()
}

fn cameras() -> impl Iterator<Item = (u16, SimulatedKinect)> {
    (1..=4).map(|id| (id, SimulatedKinect::paper_camera(id).unwrap()))
}

fn exact_cameras() -> impl Iterator<Item = (u16, SimulatedKinect)> {
    (1..=4).map(|id| (id, exact_camera(id)))
}

/// Pixel `i`'s ray in field coordinates (camera-z component 1).
fn ray(camera: &SimulatedKinect, i: usize) -> Vector3<f64> {
    let k = camera.intrinsics();
    let (u, v) = ((i % k.width as usize) as f64, (i / k.width as usize) as f64);
    camera.pose().rotation() * Vector3::new((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0)
}

/// The pinhole model the transform stage inverts.
fn deproject(camera: &SimulatedKinect, i: usize, depth_mm: u16) -> Point3<f64> {
    camera.pose().position_mm() + ray(camera, i) * f64::from(depth_mm)
}

/// Where a field point lands in the image: (u, v, camera depth).
fn project(camera: &SimulatedKinect, p: &Point3<f64>) -> (f64, f64, f64) {
    let k = camera.intrinsics();
    let c = camera.pose().field_from_camera.inverse() * p;
    (k.fx * c.x / c.z + k.cx, k.fy * c.y / c.z + k.cy, c.z)
}

/// A camera at `eye` looking at `target`, exact sensor, scene `scene`.
fn camera_at(eye: Point3<f64>, target: Point3<f64>, config: &SimConfig) -> SimulatedKinect {
    SimulatedKinect::with_config(
        Intrinsics::KINECT_V2,
        CameraPose::looking_at(eye, target),
        config,
    )
}

/// Signed distance from a point to a part's surface (negative inside).
fn part_distance(part: &Part, p: &Point3<f64>) -> f64 {
    let q = part.field_from_part.inverse() * p;
    match part.shape {
        Shape::Box { half_mm } => {
            let d = q.coords.abs() - half_mm;
            d.map(|c| c.max(0.0)).norm() + d.max().min(0.0)
        }
        Shape::Cylinder {
            radius_mm,
            half_height_mm,
        } => {
            let dr = q.coords.xy().norm() - radius_mm;
            let dz = q.z.abs() - half_height_mm;
            Vector2::new(dr.max(0.0), dz.max(0.0)).norm() + dr.max(dz).min(0.0)
        }
        Shape::Sphere { radius_mm } => q.coords.norm() - radius_mm,
        Shape::Rect { half_mm } => {
            let dx = (q.x.abs() - half_mm.x).max(0.0);
            let dy = (q.y.abs() - half_mm.y).max(0.0);
            (dx * dx + dy * dy + q.z * q.z).sqrt()
        }
    }
}

fn parts_of_object(object: &SceneObject) -> Vec<Part> {
    let mut parts = Vec::new();
    scene::push_parts(object, 100, &mut parts);
    parts
}

fn object_distance(object: &SceneObject, p: &Point3<f64>) -> f64 {
    parts_of_object(object)
        .iter()
        .map(|part| part_distance(part, p).abs())
        .fold(f64::INFINITY, f64::min)
}

fn is_robot_colour(c: Rgb8) -> bool {
    [
        palette::ROBOT_BODY,
        palette::ROBOT_ARM,
        palette::ROBOT_HEAD,
        palette::CHEST_MARK,
        palette::YELLOW_TOP,
        palette::BLUE_TOP,
    ]
    .contains(&c)
}

fn noise_params() -> KinectNoise {
    KinectNoise::KINECT_V2
}

#[test]
fn paper_cameras_stand_where_the_paper_puts_them() {
    let expected = [
        (2800.0, 2000.0, 1000.0),
        (-2900.0, 1700.0, 1100.0),
        (-2800.0, -2100.0, 1000.0),
        (2800.0, -2000.0, 1100.0),
    ];
    for ((id, camera), (x, y, z)) in cameras().zip(expected) {
        assert_eq!(camera.intrinsics(), Intrinsics::KINECT_V2, "camera {id}");
        let pose = camera.pose();
        assert!((pose.position_mm() - Point3::new(x, y, z)).norm() < 1e-9);
        let axis = pose.rotation() * Vector3::z();
        let to_origin = (Point3::origin() - pose.position_mm()).normalize();
        assert!((axis - to_origin).norm() < 1e-9, "camera {id}");
        // 70° × 60° field of view.
        let k = camera.intrinsics();
        let h_fov = 2.0 * (f64::from(k.width) / 2.0 / k.fx).atan().to_degrees();
        let v_fov = 2.0 * (f64::from(k.height) / 2.0 / k.fy).atan().to_degrees();
        assert!((h_fov - 70.0).abs() < 0.5 && (v_fov - 60.0).abs() < 0.5);
    }
    assert!(SimulatedKinect::paper_camera(0).is_none());
    assert!(SimulatedKinect::paper_camera(5).is_none());
    // Every scene and seed has the same true pose.
    let calibration =
        SimulatedKinect::paper_camera_in(3, SceneKind::Calibration { clutter: true }, 7).unwrap();
    assert_eq!(calibration.pose(), SimulatedKinect::paper_pose(3).unwrap());
}

#[test]
fn floor_pixels_deproject_onto_the_painted_floor() {
    for (id, mut camera) in exact_cameras() {
        for frame in [0, 777] {
            let f = render(&mut camera, frame);
            let mut floor = 0;
            let (mut centre_line, mut carpet, mut outside) = (0, 0, 0);
            for (i, (&d, &c)) in f.depth.iter().zip(&f.colour).enumerate() {
                if d == 0 || f.labels[i] != label::FLOOR {
                    continue;
                }
                floor += 1;
                let p = deproject(&camera, i, d);
                // Rounding to 1 mm of camera depth moves a point ≤ 0.5 mm
                // along its ray.
                assert!(p.z.abs() < 0.6, "camera {id} pixel {i}: {p} {c:?}");
                if p.x.abs() < 20.0 && p.y.abs() < 1400.0 {
                    assert_eq!(c, palette::LINE, "camera {id}: centre line at {p}");
                    centre_line += 1;
                }
                let r = p.coords.xy().norm();
                if (30.0..1900.0).contains(&p.x.abs())
                    && p.y.abs() < 1400.0
                    && (r - FIELD.centre_circle_radius_mm).abs() > 30.0
                {
                    assert_eq!(c, palette::CARPET, "camera {id}: carpet at {p}");
                    carpet += 1;
                }
                if p.x.abs() > 2100.0 || p.y.abs() > 1600.0 {
                    assert_eq!(c, palette::CARPET_OUTSIDE, "camera {id}: outside at {p}");
                    outside += 1;
                }
            }
            let pixels = f.depth.len();
            assert!(floor > pixels / 2, "camera {id}: {floor} floor pixels");
            assert!(
                centre_line > 100 && carpet > pixels / 8 && outside > 1000,
                "camera {id}: {centre_line} {carpet} {outside}"
            );
        }
    }
}

#[test]
fn the_centre_pixel_hits_the_field_origin() {
    // Integer principal point, so a pixel's ray is the optical axis.
    let intrinsics = Intrinsics {
        width: 320,
        height: 240,
        fx: 200.0,
        fy: 200.0,
        cx: 160.0,
        cy: 120.0,
    };
    for (id, paper) in exact_cameras() {
        let config = exact_config(SceneKind::Match);
        let mut camera = SimulatedKinect::with_config(intrinsics, paper.pose(), &config);
        for frame in [0, 1000] {
            let f = render(&mut camera, frame);
            let i = 120 * 320 + 160;
            let p = deproject(&camera, i, f.depth[i]);
            assert!(p.coords.norm() < 1.0, "camera {id} frame {frame}: {p}");
            assert_eq!(f.colour[i], palette::LINE, "the centre line");
        }
    }
}

#[test]
fn object_pixels_lie_on_their_objects_with_the_right_paint() {
    for (id, mut camera) in exact_cameras() {
        for frame in [0, 100, 137, 2001] {
            let objects = SimulatedKinect::objects_at(frame);
            let f = render(&mut camera, frame);
            let mut counts = [0usize; scene::MATCH_OBJECTS];
            for (i, &d) in f.depth.iter().enumerate() {
                let Some(k) = label::object_index(f.labels[i]) else {
                    continue;
                };
                let c = f.colour[i];
                if d == 0 {
                    continue;
                }
                let object = &objects[k];
                let p = deproject(&camera, i, d);
                let distance = object_distance(object, &p);
                assert!(
                    distance < 1.0,
                    "camera {id} frame {frame} pixel {i} {c:?}: {p} is {distance} mm from {object:?}"
                );
                let q = object.field_from_object().inverse() * p;
                let s = object.size_mm;
                match object.kind {
                    ObjectKind::Ball => assert_eq!(c, palette::BALL),
                    ObjectKind::Robot { team } => {
                        assert!(is_robot_colour(c), "{c:?}");
                        if c == palette::YELLOW_TOP || c == palette::BLUE_TOP {
                            assert_eq!(c, team.top_colour());
                            assert!((q.z - s.z).abs() < 1.0, "head top: {q}");
                        }
                        if c == palette::CHEST_MARK {
                            assert!((q.x - s.x / 2.0).abs() < 1.0, "chest: {q}");
                            assert!(q.y.abs() < s.y * 0.2, "chest mark centred: {q}");
                        }
                    }
                    ObjectKind::Box | ObjectKind::Person => unreachable!(),
                }
                counts[k] += 1;
            }
            assert!(counts.iter().sum::<usize>() > 1000, "{counts:?}");
        }
    }
}

/// First hit of a ray with a part in f64 and the cosine of its incidence.
fn reference_hit(part: &Part, origin: &Point3<f64>, dir: &Vector3<f64>) -> Option<(f64, f64)> {
    let from = part.field_from_part.inverse();
    let o = from * origin;
    let d = from * dir;
    let cos = |n: Vector3<f64>| n.normalize().dot(&d).abs() / d.norm();
    let mut best: Option<(f64, f64)> = None;
    let mut offer = |t: f64, n: Vector3<f64>| {
        if t > 0.0 && best.is_none_or(|b| t < b.0) {
            best = Some((t, cos(n)));
        }
    };
    match part.shape {
        Shape::Box { half_mm } => {
            for axis in 0..3 {
                for sign in [-1.0, 1.0] {
                    let t = (sign * half_mm[axis] - o[axis]) / d[axis];
                    let p = o + d * t;
                    let inside = (0..3)
                        .filter(|&a| a != axis)
                        .all(|a| p[a].abs() <= half_mm[a]);
                    if inside {
                        let mut n = Vector3::zeros();
                        n[axis] = sign;
                        offer(t, n);
                    }
                }
            }
        }
        Shape::Cylinder {
            radius_mm,
            half_height_mm,
        } => {
            let (a, b) = (d.xy().norm_squared(), o.coords.xy().dot(&d.xy()));
            let c = o.coords.xy().norm_squared() - radius_mm * radius_mm;
            let disc = b * b - a * c;
            if disc >= 0.0 {
                for t in [(-b - disc.sqrt()) / a, (-b + disc.sqrt()) / a] {
                    let p = o + d * t;
                    if p.z.abs() <= half_height_mm {
                        offer(t, Vector3::new(p.x, p.y, 0.0));
                    }
                }
            }
            for sign in [-1.0, 1.0] {
                let t = (sign * half_height_mm - o.z) / d.z;
                let p = o + d * t;
                if p.coords.xy().norm() <= radius_mm {
                    offer(t, Vector3::z());
                }
            }
        }
        Shape::Sphere { radius_mm } => {
            let t_closest = -o.coords.dot(&d) / d.norm_squared();
            let miss = (o + d * t_closest).coords.norm();
            if miss <= radius_mm {
                let t = t_closest - (radius_mm * radius_mm - miss * miss).sqrt() / d.norm();
                offer(t, (o + d * t).coords);
            }
        }
        Shape::Rect { half_mm } => {
            let t = -o.z / d.z;
            let p = o + d * t;
            if p.x.abs() <= half_mm.x && p.y.abs() <= half_mm.y {
                offer(t, Vector3::z());
            }
        }
    }
    best
}

/// An independent f64 ray caster over every pixel and every primitive, with
/// no bounding rectangles.
fn reference_depth(camera: &SimulatedKinect, frame: u64) -> Vec<u16> {
    let k = camera.intrinsics();
    let mut parts: Vec<Part> = scene::goal_parts(&FIELD).to_vec();
    for object in &SimulatedKinect::objects_at(frame) {
        scene::push_parts(object, 100, &mut parts);
    }
    let origin = camera.pose().position_mm();
    let cos_max = 80f64.to_radians().cos();
    (0..k.pixels())
        .map(|i| {
            let dir = ray(camera, i);
            let mut best = None;
            if dir.z < 0.0 {
                best = Some((-origin.z / dir.z, dir.z.abs() / dir.norm()));
            }
            for part in &parts {
                if let Some(hit) = reference_hit(part, &origin, &dir)
                    && best.is_none_or(|b: (f64, f64)| hit.0 < b.0)
                {
                    best = Some(hit);
                }
            }
            match best {
                Some((t, cos)) if cos >= cos_max => {
                    let z = t.round();
                    if (500.0..=8000.0).contains(&z) {
                        z as u16
                    } else {
                        0
                    }
                }
                _ => 0,
            }
        })
        .collect()
}

#[test]
fn depth_matches_an_independent_brute_force_caster() {
    for (id, mut camera) in exact_cameras() {
        for frame in [0, 100, 137] {
            let f = render(&mut camera, frame);
            let reference = reference_depth(&camera, frame);
            let mut off_by_one = 0;
            let mut by_label = std::collections::BTreeMap::new();
            let mut wrong = Vec::new();
            for (i, (&a, &b)) in f.depth.iter().zip(&reference).enumerate() {
                match a.abs_diff(b) {
                    0 => {}
                    1 if a != 0 && b != 0 => {
                        off_by_one += 1;
                        *by_label.entry(f.labels[i]).or_insert(0usize) += 1;
                    }
                    _ => wrong.push((i, a, b)),
                }
            }
            // f32 against f64: rounding can tip at .5; a ray grazing a
            // silhouette edge or the incidence cut-off can go either way.
            assert!(
                off_by_one < 100,
                "camera {id} frame {frame}: {off_by_one} {by_label:?}"
            );
            assert!(
                wrong.len() <= 10,
                "camera {id} frame {frame}: {} pixels differ: {:?}",
                wrong.len(),
                &wrong[..wrong.len().min(20)]
            );
        }
    }
}

#[test]
fn rendering_is_deterministic_in_any_order_and_seeded() {
    let bytes = |f: &Frame| (f.depth.clone(), f.colour.clone(), f.labels.clone());
    let mut camera = SimulatedKinect::paper_camera(2).unwrap();
    let first = bytes(&render(&mut camera, 10));
    assert!(first == bytes(&render(&mut camera, 10)));
    let _ = render(&mut camera, 500);
    assert!(first == bytes(&render(&mut camera, 10)));
    let mut fresh = SimulatedKinect::paper_camera(2).unwrap();
    assert!(first == bytes(&render(&mut fresh, 10)));
    // Plain render gives the same depth and colour.
    let (mut depth, mut colour) = (vec![0; first.0.len()], vec![Rgb8::default(); first.0.len()]);
    fresh.render(10, &mut depth, &mut colour);
    assert!(depth == first.0 && colour == first.1);
    // The scene moves, and the noise changes from frame to frame.
    assert!(first.0 != render(&mut fresh, 40).depth);
    let mut calibration =
        SimulatedKinect::paper_camera_in(2, SceneKind::Calibration { clutter: false }, 5).unwrap();
    let (a, b) = (render(&mut calibration, 1), render(&mut calibration, 2));
    assert!(
        a.colour == b.colour && a.depth != b.depth,
        "static scene, new noise"
    );

    // Another seed: other noise, same scene.
    let mut other = SimulatedKinect::paper_camera_in(2, SceneKind::Match, 12345).unwrap();
    let reseeded = bytes(&render(&mut other, 10));
    assert!(reseeded.1 == first.1);
    let masked = |l: &[u8]| l.iter().map(|l| l & !label::MIXED).collect::<Vec<_>>();
    assert!(masked(&reseeded.2) == masked(&first.2));
    let differ = reseeded
        .0
        .iter()
        .zip(&first.0)
        .filter(|(a, b)| a != b)
        .count();
    assert!(differ > first.0.len() / 2, "{differ} pixels differ");
    // Other cameras draw other noise even where they see the same depth.
    let key = |id| {
        let c = SimulatedKinect::paper_camera(id).unwrap();
        noise::frame_key(c.stream_key, 0)
    };
    assert!(key(1) != key(2) && key(2) != key(3));

    // Without noise the seed does not matter and every reading is exact.
    let exact = |seed| {
        let config = SimConfig::new(SceneKind::Match, seed).with_noise(false);
        let mut c = SimulatedKinect::paper_camera_with(2, &config).unwrap();
        bytes(&render(&mut c, 10))
    };
    assert!(exact(1) == exact(2));
    assert!(exact(1).2.iter().all(|l| l & label::MIXED == 0));
}

#[test]
fn every_paper_camera_sees_the_ball_and_robots() {
    for (id, mut camera) in cameras() {
        let f = render(&mut camera, 0);
        let mut counts = [0usize; scene::MATCH_OBJECTS];
        for (&d, &l) in f.depth.iter().zip(&f.labels) {
            if let Some(k) = label::object_index(l)
                && d != 0
            {
                counts[k] += 1;
            }
        }
        let valid = f.depth.iter().filter(|&&d| d != 0).count();
        let pixels = camera.intrinsics().pixels();
        println!("camera {id}: valid {valid} of {pixels}, objects {counts:?}");
        assert!(valid > pixels / 2, "camera {id}: {valid} valid pixels");
        assert!(counts[6] >= 10, "camera {id}: ball {counts:?}");
        let robots_seen = counts[..6].iter().filter(|&&n| n >= 50).count();
        assert!(robots_seen >= 4, "camera {id}: robots {counts:?}");
    }
}

#[test]
fn objects_never_overlap_stay_on_the_field_walk_and_fall() {
    let dt = 3.0 / SimulatedKinect::FPS;
    let mut fallen_frames = [0usize; 6];
    let mut falls = [0usize; 6];
    let mut directions = std::collections::BTreeSet::new();
    let frames = (0..30 * 600u64).step_by(3);
    let n_frames = 30 * 600 / 3;
    for frame in frames {
        let now = scene::match_objects_at(frame);
        let next = scene::match_objects_at(frame + 3);
        for (k, (a, b)) in now.iter().zip(&next).enumerate() {
            let r = a.footprint_radius_mm();
            assert!(
                a.position_mm.x.abs() + r < FIELD.length_mm / 2.0,
                "{k} {a:?}"
            );
            assert!(
                a.position_mm.y.abs() + r < FIELD.width_mm / 2.0,
                "{k} {a:?}"
            );
            assert_eq!(a.position_mm.z, 0.0);
            assert_eq!(a.label, label::object(k));
            let velocity = (b.position_mm - a.position_mm) / dt;
            let speed = velocity.norm();
            let walking = a.posture == Posture::Standing && b.posture == Posture::Standing;
            let down = a.posture != Posture::Standing && b.posture != Posture::Standing;
            match a.kind {
                ObjectKind::Ball => assert!((0.4e3..1.0e3).contains(&speed), "ball {speed}"),
                ObjectKind::Robot { .. } if walking => {
                    assert!((0.1e3..0.4e3).contains(&speed), "{k}: {speed} mm/s");
                    // Heading along the direction of travel.
                    assert!(
                        a.heading().dot(&velocity) / speed > 0.95,
                        "{k} frame {frame}"
                    );
                }
                ObjectKind::Robot { .. } if down => {
                    assert!(speed < 1e-9, "a robot that is down does not walk");
                    assert!((b.heading_rad - a.heading_rad).abs() < 1e-12);
                }
                ObjectKind::Robot { .. } => {} // falls or gets up in between
                ObjectKind::Box | ObjectKind::Person => unreachable!(),
            }
            if k < 6 {
                if a.posture == Posture::Fallen {
                    fallen_frames[k] += 1;
                    assert!((a.tilt_rad.abs() - FRAC_PI_2).abs() < 1e-12);
                    directions.insert(a.tilt_rad > 0.0);
                }
                if a.posture == Posture::Standing && b.posture == Posture::Falling {
                    falls[k] += 1;
                }
                if a.posture == Posture::Standing {
                    assert_eq!(a.tilt_rad, 0.0);
                    assert!((a.centre_mm.z - 0.61 * a.size_mm.z).abs() < 1e-9);
                }
            }
            for other in &now[k + 1..] {
                let gap = (a.position_mm - other.position_mm).xy().norm()
                    - r
                    - other.footprint_radius_mm();
                assert!(gap > 0.0, "frame {frame}: {a:?} touches {other:?}");
            }
        }
    }
    // Three robots fall now and then (a few seconds each), forward and
    // backward; the others never do.
    println!("falls {falls:?}, fallen frames {fallen_frames:?} of {n_frames}");
    assert_eq!(falls.iter().filter(|&&n| n > 0).count(), 3);
    for (k, &n) in fallen_frames.iter().enumerate() {
        if falls[k] > 0 {
            let seconds_each = n as f64 * dt / falls[k] as f64;
            assert!((3.0..4.0).contains(&seconds_each), "{k}: {seconds_each} s");
        }
    }
    assert_eq!(directions.len(), 2, "falls both ways");
    let objects = SimulatedKinect::objects_at(0);
    assert_eq!(objects.len(), 7);
    let yellow = objects
        .iter()
        .filter(|o| o.kind == ObjectKind::Robot { team: Team::Yellow })
        .count();
    assert_eq!(yellow, 3);
    let small = objects
        .iter()
        .filter(|o| o.size_mm == Vector3::from(SMALL_ROBOT_MM))
        .count();
    assert_eq!(small, 3);
    assert_eq!(objects[6].kind, ObjectKind::Ball);
    // Robot 0 is down at frame 100 (it falls at 2 s).
    assert_eq!(objects_at_100()[0].posture, Posture::Fallen);
}

fn objects_at_100() -> Vec<SceneObject> {
    SimulatedKinect::objects_at(100)
}

#[test]
fn a_surface_too_near_reads_zero_and_hides_what_is_behind() {
    let robot = scene::match_objects_at(0)[2];
    let side = robot.field_from_object() * Vector3::y();
    let eye = robot.centre_mm + side * 300.0;
    for noise in [false, true] {
        let config = SimConfig::default().with_noise(noise);
        let mut camera = camera_at(eye, robot.centre_mm, &config);
        let f = render(&mut camera, 0);
        let blind = f
            .depth
            .iter()
            .zip(&f.labels)
            .filter(|(d, l)| **d == 0 && **l == robot.label)
            .count();
        assert!(blind > 10_000, "{blind} pixels see the robot too near");
        let i = 205 * 512 + 255;
        assert_eq!(f.depth[i], 0);
        assert_eq!(f.labels[i], robot.label);
        assert!(is_robot_colour(f.colour[i]));
        // Every reading is in range.
        assert!(
            f.depth
                .iter()
                .all(|&d| d == 0 || (MIN_DEPTH_MM..=MAX_DEPTH_MM).contains(&d))
        );
    }
}

#[test]
fn sky_and_grazing_floor_read_zero_and_dropout_rises_toward_grazing() {
    let cut = 80f64.to_radians();
    for (noise, mut camera) in [
        (false, exact_camera(1)),
        (true, SimulatedKinect::paper_camera(1).unwrap()),
    ] {
        let f = render(&mut camera, 0);
        // The top row looks above the horizon.
        assert!(f.depth[..512].iter().all(|&d| d == 0));
        assert!(f.colour[..512].iter().all(|&c| c == palette::NO_SURFACE));
        assert!(f.labels[..512].iter().all(|&l| l == label::NONE));
        // Floor pixels binned by incidence angle: (pixels, zero readings).
        let mut bins = [(0usize, 0usize); 4];
        for (i, (&d, &l)) in f.depth.iter().zip(&f.labels).enumerate() {
            if l & !label::MIXED != label::FLOOR {
                continue;
            }
            let r = ray(&camera, i);
            let incidence = (r.z.abs() / r.norm()).acos();
            let bin = match incidence.to_degrees() {
                a if a < 60.0 => 0,
                a if (68.0..72.0).contains(&a) => 1,
                a if (77.0..79.5).contains(&a) => 2,
                a if a > 80.5 => 3,
                _ => continue,
            };
            bins[bin].0 += 1;
            if d == 0 {
                bins[bin].1 += 1;
            }
            if incidence > cut + 1e-3 {
                assert_eq!(d, 0, "pixel {i} at {:.2}°", incidence.to_degrees());
            }
        }
        println!("noise {noise}: floor by incidence (pixels, zeros) {bins:?}");
        assert!(bins.iter().all(|b| b.0 > 1000), "{bins:?}");
        assert_eq!(bins[3].0, bins[3].1, "beyond the cut-off");
        let rate = |b: (usize, usize)| b.1 as f64 / b.0 as f64;
        assert_eq!(bins[0].1, 0, "no dropout at moderate incidence");
        if noise {
            let k = noise_params();
            let expect = |deg: f64| k.dropout(deg.to_radians(), cut, false);
            assert!((rate(bins[1]) - expect(70.0)).abs() < 0.05, "{bins:?}");
            assert!((rate(bins[2]) - expect(78.25)).abs() < 0.08, "{bins:?}");
            assert!(rate(bins[2]) > rate(bins[1]) + 0.2);
        } else {
            assert_eq!(bins[1].1 + bins[2].1, 0, "no dropout without noise");
        }
    }
}

#[test]
#[should_panic(expected = "depth buffer length")]
fn a_wrong_buffer_size_panics() {
    let mut camera = SimulatedKinect::paper_camera(1).unwrap();
    let mut depth = vec![0; 100];
    let mut colour = vec![Rgb8::default(); 512 * 424];
    camera.render(0, &mut depth, &mut colour);
}

/// The acceptance check of the ground truth: every true object centre
/// projects onto a pixel that sees that object at about that depth, or an
/// object in front of it.
#[test]
fn ground_truth_agrees_with_the_images() {
    let mut seen = 0;
    let mut occluded = 0;
    for (id, mut camera) in cameras() {
        for frame in [0, 100, 400, 1234, 2500] {
            let truth = camera.ground_truth(frame);
            assert_eq!(truth.frame_index, frame);
            assert!((truth.time_s - frame as f64 / 30.0).abs() < 1e-12);
            assert_eq!(
                truth.camera,
                TruthCamera::new(camera.intrinsics(), &camera.pose())
            );
            assert_eq!(truth.objects.len(), 7);
            let f = render(&mut camera, frame);
            let exact = {
                let config = exact_config(SceneKind::Match);
                let mut c =
                    SimulatedKinect::with_config(camera.intrinsics(), camera.pose(), &config);
                render(&mut c, frame)
            };
            for object in &truth.objects {
                let centre = Point3::from(object.centre_mm);
                let (u, v, z) = project(&camera, &centre);
                let (u, v) = (u.round(), v.round());
                if !(0.0..512.0).contains(&u) || !(0.0..424.0).contains(&v) {
                    continue;
                }
                let i = v as usize * 512 + u as usize;
                let here = f.labels[i] & !label::MIXED;
                if here == object.label {
                    seen += 1;
                    let half_extent = object.size_mm.iter().cloned().fold(0.0, f64::max) / 2.0;
                    let d = f64::from(exact.depth[i]);
                    assert!(
                        d == 0.0 || (d - z).abs() <= half_extent + 1.0,
                        "camera {id} frame {frame} {object:?}: depth {d}, centre at {z}"
                    );
                    if f.depth[i] != 0 && f.labels[i] & label::MIXED == 0 {
                        assert!((f64::from(f.depth[i]) - d).abs() < 40.0);
                    }
                    let c = f.colour[i];
                    match object.kind {
                        TruthKind::Ball => assert_eq!(c, palette::BALL),
                        _ => assert!(is_robot_colour(c), "{c:?}"),
                    }
                } else {
                    // Something nearer hides it: another object or a goal.
                    let occluder = label::object_index(here).is_some() || here == label::GOAL;
                    assert!(
                        occluder && f64::from(exact.depth[i]) < z,
                        "camera {id} frame {frame}: {object:?} projects onto label {here} at depth {}",
                        exact.depth[i]
                    );
                    occluded += 1;
                }
            }
        }
    }
    println!("object centres seen {seen}, occluded {occluded}");
    assert!(
        seen > 100 && occluded * 5 < seen,
        "{seen} seen, {occluded} occluded"
    );
}

/// A camera `height_mm` above the floor at (x, y) looking straight down.
fn looking_down(x: f64, y: f64, height_mm: f64) -> CameraPose {
    let rotation = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
        1.0, 0.0, 0.0, //
        0.0, -1.0, 0.0, //
        0.0, 0.0, -1.0,
    ));
    CameraPose {
        field_from_camera: Isometry3::from_parts(
            Translation3::new(x, y, height_mm),
            UnitQuaternion::from_rotation_matrix(&rotation),
        ),
    }
}

#[test]
fn floor_noise_matches_the_documented_model() {
    let k = noise_params();
    for height_mm in [1000.0, 4000.0] {
        // Far from the robots' and the ball's paths; the floor parallel to
        // the image plane, so the true depth of every pixel is the height.
        let mut camera =
            SimulatedKinect::new(Intrinsics::KINECT_V2, looking_down(-1350.0, 0.0, height_mm));
        let (mut n, mut sum, mut sum2, mut sum_expected2) = (0.0, 0.0, 0.0, 0.0);
        for frame in 0..10 {
            let f = render(&mut camera, frame);
            for v in 192..232 {
                for u in 235..275 {
                    let i = v * 512 + u;
                    assert_eq!(f.labels[i], label::FLOOR);
                    assert_ne!(f.depth[i], 0, "no dropout looking straight down");
                    let error = f64::from(f.depth[i]) - height_mm;
                    let r = ray(&camera, i);
                    let sigma = k.sigma_mm(height_mm, (r.z.abs() / r.norm()).acos());
                    n += 1.0;
                    sum += error;
                    sum2 += error * error;
                    // Rounding to 1 mm adds 1/12 mm².
                    sum_expected2 += sigma * sigma + 1.0 / 12.0;
                }
            }
        }
        let mean = sum / n;
        let std = (sum2 / n - mean * mean).sqrt();
        let expected = (sum_expected2 / n).sqrt();
        println!("floor at {height_mm} mm: mean {mean:.3}, σ {std:.3} mm, model {expected:.3} mm");
        assert!(mean.abs() < 0.1 * expected, "mean {mean}");
        assert!((std / expected - 1.0).abs() < 0.1, "σ {std} vs {expected}");
    }
    // And the model itself: 1–2 mm at 1 m, several mm at 4 m.
    assert!((1.0..2.0).contains(&k.sigma_mm(1000.0, 0.0)));
    assert!((3.5..6.0).contains(&k.sigma_mm(4000.0, 0.0)));
}

#[test]
fn dark_paint_drops_out_at_the_documented_rate() {
    // A still robot of the cluttered calibration scene, from 1.2 m in
    // front at torso height: its faces are seen nearly head-on, so little
    // grazing dropout adds to the dark paint's.
    let config = SimConfig::new(SceneKind::Calibration { clutter: true }, 3);
    let robot = scene::clutter_objects()[3];
    let eye = robot.centre_mm + robot.heading() * 1200.0;
    let mut camera = camera_at(eye, robot.centre_mm, &config);
    let (mut dark, mut dark_zero, mut bright, mut bright_zero) = (0, 0, 0, 0);
    for frame in 0..5 {
        let f = render(&mut camera, frame);
        for (i, (&d, &c)) in f.depth.iter().zip(&f.colour).enumerate() {
            if f.labels[i] != robot.label {
                continue;
            }
            let (counter, zeros) = match c {
                palette::ROBOT_BODY => (&mut dark, &mut dark_zero),
                palette::ROBOT_ARM | palette::ROBOT_HEAD | palette::CHEST_MARK => {
                    (&mut bright, &mut bright_zero)
                }
                _ => continue,
            };
            *counter += 1;
            if d == 0 {
                *zeros += 1;
            }
        }
    }
    let dark_rate = f64::from(dark_zero) / f64::from(dark);
    let bright_rate = f64::from(bright_zero) / f64::from(bright);
    println!("dark {dark} px, {dark_rate:.3} zero; bright {bright} px, {bright_rate:.3} zero");
    assert!(dark > 2000 && bright > 2000);
    let expected = noise_params().dark_dropout;
    assert!((dark_rate - expected).abs() < 0.05, "{dark_rate}");
    assert!(bright_rate < 0.05, "{bright_rate}");
}

#[test]
fn mixed_pixels_fly_along_robot_silhouettes_only_with_noise() {
    let mut total = 0;
    for id in 1..=4 {
        let mut noisy = SimulatedKinect::paper_camera(id).unwrap();
        let mut exact = exact_camera(id);
        for frame in [0, 333] {
            let f = render(&mut noisy, frame);
            let e = render(&mut exact, frame);
            assert!(e.labels.iter().all(|l| l & label::MIXED == 0));
            let mut on_robots = 0;
            let mut off_surface = 0;
            for (i, (&d, &l)) in f.depth.iter().zip(&f.labels).enumerate() {
                if l & label::MIXED == 0 || d == 0 {
                    continue;
                }
                // Between the depths of the pixel and its neighbours.
                let (u, v) = (i % 512, i / 512);
                let mut low = f64::INFINITY;
                let mut high: f64 = 0.0;
                for (du, dv) in [(0, 0), (-1, 0), (1, 0), (0, -1), (0, 1)] {
                    let (nu, nv) = (u as i64 + du, v as i64 + dv);
                    if (0..512).contains(&nu) && (0..424).contains(&nv) {
                        let z = f64::from(e.depth[nv as usize * 512 + nu as usize]);
                        if z > 0.0 {
                            low = low.min(z);
                            high = high.max(z);
                        }
                    }
                }
                let z = f64::from(d);
                let sigma = noise_params().sigma_mm(z, 1.4) * 1.5;
                assert!(
                    z > low - 3.0 * sigma && z < high + 3.0 * sigma,
                    "camera {id} pixel {i}: {z} outside {low}..{high}"
                );
                if (z - f64::from(e.depth[i])).abs() > 10.0 {
                    off_surface += 1;
                }
                if label::object_index(l).is_some_and(|k| k < 6) {
                    on_robots += 1;
                }
            }
            println!(
                "camera {id} frame {frame}: {on_robots} mixed robot pixels, {off_surface} off their surface"
            );
            assert!(on_robots > 20, "camera {id} frame {frame}: {on_robots}");
            assert!(off_surface > on_robots / 2);
            total += on_robots;
        }
    }
    assert!(total > 200);
}

/// Labelled points of object `label` in an exact render.
fn points_of(
    camera: &mut SimulatedKinect,
    frame: u64,
    object_label: u8,
) -> Vec<(Point3<f64>, Rgb8)> {
    let f = render(camera, frame);
    (0..f.depth.len())
        .filter(|&i| f.labels[i] == object_label && f.depth[i] != 0)
        .map(|i| (deproject(camera, i, f.depth[i]), f.colour[i]))
        .collect()
}

#[test]
fn humanoids_stand_tall_lie_low_and_face_their_chest_mark() {
    let config = exact_config(SceneKind::Match);
    // Standing: robot 2 (large, never falls), seen from 1.5 m in front.
    let frame = 0;
    let robot = scene::match_objects_at(frame)[2];
    assert_eq!(robot.posture, Posture::Standing);
    let eye = robot.position_mm + robot.heading() * 1500.0 + Vector3::z() * 500.0;
    let mut camera = camera_at(eye, robot.centre_mm, &config);
    let points = points_of(&mut camera, frame, robot.label);
    let across = robot.field_from_object() * Vector3::y();
    let (z_min, z_max) = min_max(points.iter().map(|p| p.0.z));
    let (y_min, y_max) = min_max(
        points
            .iter()
            .map(|p| (p.0 - robot.position_mm).dot(&across)),
    );
    let s = robot.size_mm;
    println!(
        "standing: z {z_min:.0}..{z_max:.0}, across {y_min:.0}..{y_max:.0}, {} points",
        points.len()
    );
    assert!(
        (z_max - s.z).abs() < 2.0 && z_min < 0.1 * s.z,
        "height {z_min}..{z_max}"
    );
    assert!(
        (y_max - y_min - s.y).abs() < 0.05 * s.y,
        "span {}",
        y_max - y_min
    );
    // Humanoid, not a box: at leg height the points are two legs with a
    // gap between them; at arm height the torso is narrower than the arms.
    let legs: Vec<f64> = points
        .iter()
        .filter(|p| p.0.z < 0.3 * s.z)
        .map(|p| (p.0 - robot.position_mm).dot(&across))
        .collect();
    assert!(legs.iter().any(|y| *y > 0.1 * s.y) && legs.iter().any(|y| *y < -0.1 * s.y));
    assert!(
        legs.iter().all(|y| y.abs() > 0.04 * s.y),
        "a gap between the legs"
    );
    assert!(
        legs.iter().all(|y| y.abs() < 0.3 * s.y),
        "legs under the body"
    );
    // The chest mark faces the heading.
    let chest: Vec<&(Point3<f64>, Rgb8)> = points
        .iter()
        .filter(|p| p.1 == palette::CHEST_MARK)
        .collect();
    assert!(chest.len() > 50, "{} chest pixels", chest.len());
    for (p, _) in chest {
        let ahead = (p - robot.centre_mm).dot(&robot.heading());
        assert!(
            (ahead - s.x / 2.0).abs() < 1.0,
            "chest mark {ahead} mm ahead"
        );
    }
    let top = points.iter().filter(|p| p.1 == palette::YELLOW_TOP).count();
    assert!(top > 20, "team colour on top of the head: {top}");

    // Fallen: robot 0 at frame 100 (fell forward at 2 s), from its side.
    let frame = 100;
    let robot = scene::match_objects_at(frame)[0];
    assert_eq!(robot.posture, Posture::Fallen);
    let side = robot.field_from_object() * Vector3::y();
    let lying_centre = robot.centre_mm;
    let eye = lying_centre
        + Vector3::new(side.x, side.y, 0.0).normalize() * 1500.0
        + Vector3::z() * 800.0;
    let mut camera = camera_at(eye, lying_centre, &config);
    let points = points_of(&mut camera, frame, robot.label);
    let (z_min, z_max) = min_max(points.iter().map(|p| p.0.z));
    let (a_min, a_max) = min_max(
        points
            .iter()
            .map(|p| (p.0 - robot.position_mm).dot(&robot.heading())),
    );
    let s = robot.size_mm;
    println!(
        "fallen: z {z_min:.0}..{z_max:.0}, along heading {a_min:.0}..{a_max:.0}, {} points",
        points.len()
    );
    assert!(points.len() > 500);
    assert!(z_max <= s.x + 1.0 && z_max < 150.0, "lying low: {z_max}");
    assert!(
        a_max - a_min > 0.9 * s.z,
        "spread along the floor: {}",
        a_max - a_min
    );
    assert!(
        a_min > s.x / 2.0 - 2.0,
        "lies ahead of its feet (fell forward)"
    );
    assert!(lying_centre.z < 0.5 * s.x + 1.0);
}

fn min_max(values: impl Iterator<Item = f64>) -> (f64, f64) {
    values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    })
}

#[test]
fn calibration_boards_and_floor_lie_on_their_planes() {
    let k = noise_params();
    for clutter in [false, true] {
        for noise in [false, true] {
            let config = SimConfig::new(SceneKind::Calibration { clutter }, 11).with_noise(noise);
            for id in 1..=4 {
                let mut camera = SimulatedKinect::paper_camera_with(id, &config).unwrap();
                let truth = camera.ground_truth(0);
                assert_eq!(truth.boards.len(), 2);
                assert!(truth.objects.len() == if clutter { 5 } else { 0 });
                let f = render(&mut camera, 0);
                // Per plane label: (pixels, Σ normalised residual²).
                let mut stats = std::collections::BTreeMap::<u8, (usize, f64)>::new();
                for (i, (&d, &l)) in f.depth.iter().zip(&f.labels).enumerate() {
                    let normal = match l {
                        label::FLOOR => Vector3::z(),
                        label::BOARD_XZ => Vector3::y(),
                        label::BOARD_YZ => Vector3::x(),
                        label::WALL => Vector3::y(),
                        _ => continue,
                    };
                    if d == 0 {
                        continue;
                    }
                    let p = deproject(&camera, i, d);
                    let offset = if l == label::WALL { WALL_Y_MM } else { 0.0 };
                    let residual = p.coords.dot(&normal) - offset;
                    let r = ray(&camera, i);
                    let along = r.dot(&normal).abs();
                    // Camera depth error δ moves the point by δ·r.
                    let sigma = if noise {
                        let incidence = (along / r.norm()).acos();
                        let true_z = f64::from(d) - residual / r.dot(&normal);
                        k.sigma_mm(true_z, incidence) * along
                    } else {
                        0.0
                    };
                    let rounding = 0.5 * along + 0.01;
                    assert!(
                        residual.abs() <= rounding + 3.0 * sigma,
                        "camera {id} label {l}: {p} is {residual} mm off its plane (σ {sigma})"
                    );
                    let e = stats.entry(l).or_default();
                    e.0 += 1;
                    if noise {
                        e.1 += (residual / sigma).powi(2);
                    }
                }
                println!(
                    "clutter {clutter} noise {noise} camera {id}: {:?}",
                    stats.iter().map(|(l, s)| (l, s.0)).collect::<Vec<_>>()
                );
                for l in [label::FLOOR, label::BOARD_XZ, label::BOARD_YZ] {
                    let (n, sum) = stats.get(&l).copied().unwrap_or_default();
                    // Cameras 2 and 4 see one board over the top of the
                    // other (the boards extend into x ≥ 0, y ≥ 0).
                    let hidden =
                        (id == 2 && l == label::BOARD_XZ) || (id == 4 && l == label::BOARD_YZ);
                    let least = if hidden { 200 } else { 2000 };
                    assert!(n > least, "camera {id}: only {n} pixels of label {l}");
                    if noise {
                        let normalised = (sum / n as f64).sqrt();
                        assert!(
                            (0.85..1.1).contains(&normalised),
                            "camera {id} label {l}: {normalised}"
                        );
                    }
                }
                assert_eq!(stats.contains_key(&label::WALL), clutter && id <= 2);
            }
        }
    }
}

#[test]
fn clutter_does_not_hide_the_boards() {
    let count = |clutter, id| {
        let config = exact_config(SceneKind::Calibration { clutter });
        let mut camera = SimulatedKinect::paper_camera_with(id, &config).unwrap();
        let f = render(&mut camera, 0);
        let objects = f
            .labels
            .iter()
            .filter(|l| label::object_index(**l).is_some())
            .count();
        let boards = [label::BOARD_XZ, label::BOARD_YZ]
            .map(|b| f.labels.iter().filter(|&&l| l == b).count());
        (boards, objects)
    };
    for id in 1..=4 {
        let (bare, none) = count(false, id);
        let (cluttered, objects) = count(true, id);
        println!("camera {id}: boards {bare:?} bare, {cluttered:?} with {objects} clutter pixels");
        assert_eq!(none, 0);
        assert!(objects > 1000, "camera {id} sees the clutter");
        for b in 0..2 {
            assert!(cluttered[b] * 100 >= bare[b] * 95, "camera {id} board {b}");
        }
    }
}

#[test]
fn ground_truth_serialises_and_describes_the_boards() {
    let camera = SimulatedKinect::paper_camera(1).unwrap();
    let truth = camera.ground_truth(100);
    let json = serde_json::to_string(&truth).unwrap();
    let back: GroundTruth = serde_json::from_str(&json).unwrap();
    // serde_json parses floats to within an ulp or so.
    assert!(json_close(
        &serde_json::to_value(&back).unwrap(),
        &serde_json::to_value(&truth).unwrap()
    ));
    assert!(json.contains("\"posture\":\"fallen\""), "{json}");
    assert!(json.contains("\"team\":\"yellow\""));
    assert!(json.contains("\"scene\":\"match\""));
    assert_eq!(truth.objects[0].kind, TruthKind::Robot);
    assert_eq!(truth.objects[6].kind, TruthKind::Ball);
    assert_eq!(truth.objects[6].team, None);
    assert!(truth.noise && truth.seed == SimConfig::DEFAULT_SEED);

    let camera =
        SimulatedKinect::paper_camera_in(1, SceneKind::Calibration { clutter: true }, 9).unwrap();
    let truth = camera.ground_truth(0);
    let json = serde_json::to_string(&truth).unwrap();
    assert!(
        json.contains("\"calibration\":{\"clutter\":true}"),
        "{json}"
    );
    let [xz, yz] = [&truth.boards[0], &truth.boards[1]];
    assert_eq!((xz.name.as_str(), xz.label), ("xz", label::BOARD_XZ));
    assert_eq!(xz.plane, [0.0, 1.0, 0.0, 0.0]);
    assert_eq!(yz.plane, [1.0, 0.0, 0.0, 0.0]);
    assert_eq!(xz.corners_mm[0], [0.0, 0.0, 0.0]);
    assert_eq!(xz.corners_mm[2], [1100.0, 0.0, 600.0]);
    assert_eq!(yz.corners_mm[2], [0.0, 1000.0, 600.0]);
    assert_eq!(truth.objects.len(), 5);
    for (k, o) in truth.objects.iter().enumerate() {
        assert_eq!(o.label, label::object(k));
        assert_eq!(o.posture, Posture::Standing);
    }
}

fn json_close(a: &serde_json::Value, b: &serde_json::Value) -> bool {
    use serde_json::Value;
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            (x - y).abs() <= 1e-12 * x.abs().max(1.0)
        }
        (Value::Array(x), Value::Array(y)) => {
            x.len() == y.len() && x.iter().zip(y).all(|(x, y)| json_close(x, y))
        }
        (Value::Object(x), Value::Object(y)) => {
            x.len() == y.len()
                && x.iter()
                    .all(|(k, v)| y.get(k).is_some_and(|w| json_close(v, w)))
        }
        _ => a == b,
    }
}

/// `cargo test --release -p pcs-acquire -- --ignored --nocapture render_timing`
#[test]
#[ignore = "timing report, not a check"]
fn render_timing() {
    let mut depth = vec![0; 512 * 424];
    let mut colour = vec![Rgb8::default(); 512 * 424];
    let mut labels = vec![0; 512 * 424];
    let configs = [
        ("match, noise", SimConfig::DEFAULT),
        ("match, exact", SimConfig::DEFAULT.with_noise(false)),
        (
            "calibration+clutter, noise",
            SimConfig::new(SceneKind::Calibration { clutter: true }, 1),
        ),
    ];
    for (name, config) in configs {
        for id in 1..=4 {
            let mut camera = SimulatedKinect::paper_camera_with(id, &config).unwrap();
            let frames = 600;
            let start = std::time::Instant::now();
            for frame in 0..frames {
                camera.render(frame, &mut depth, &mut colour);
            }
            let per_frame = start.elapsed().as_secs_f64() * 1e3 / frames as f64;
            let start = std::time::Instant::now();
            for frame in 0..frames {
                camera.render_labelled(frame, &mut depth, &mut colour, &mut labels);
            }
            let labelled = start.elapsed().as_secs_f64() * 1e3 / frames as f64;
            println!(
                "{name}: camera {id}: {per_frame:.3} ms per frame ({labelled:.3} ms labelled)"
            );
        }
    }
    let start = std::time::Instant::now();
    let camera = SimulatedKinect::paper_camera(1).unwrap();
    let elapsed_ms = start.elapsed().as_secs_f64() * 1e3;
    println!("new(): {elapsed_ms:.1} ms for {} pixels", camera.rays.len());
}

/// The humanoid match's seeds the tests sample.
const HUMANOID_SEEDS: [u64; 3] = [1, SimConfig::DEFAULT_SEED, 987_654_321];

fn humanoid_objects(seed: u64, frame_index: u64) -> Vec<SceneObject> {
    scene::moving_objects_at(SceneKind::HumanoidMatch, seed, frame_index)
        .as_slice()
        .to_vec()
}

/// Whether the ball rests on the floor partly under a standing robot's
/// torso (between or right beside its feet).
fn ball_under(ball: &SceneObject, robot: &SceneObject) -> bool {
    let local = robot.field_from_object().inverse() * ball.centre_mm;
    let (d, s) = (robot.size_mm.x, robot.size_mm.y);
    let radius = HUMANOID_BALL_RADIUS_MM;
    robot.posture == Posture::Standing
        && (ball.centre_mm.z - radius).abs() < 1e-9
        && local.x - radius < d / 2.0
        && local.x + radius > -d / 2.0
        && local.y.abs() < 0.3 * s
}

#[test]
fn humanoid_match_objects_never_interpenetrate_and_stay_in_place() {
    let field = FieldDimensions::SSL_HUMANOID;
    let inner = [
        field.length_mm / 2.0 - field.line_width_mm,
        field.width_mm / 2.0 - field.line_width_mm,
    ];
    let step = 3;
    let seconds = 60;
    let dt = step as f64 / SimulatedKinect::FPS;
    for seed in HUMANOID_SEEDS {
        let (mut contact, mut airborne, mut fallen) = (0, 0, 0);
        let mut under_per_cycle = [0usize; 3];
        for frame in (0..30 * seconds).step_by(step as usize) {
            let now = humanoid_objects(seed, frame);
            let next = humanoid_objects(seed, frame + step);
            assert_eq!(now.len(), 8);
            let (robots, ball, referee) = (&now[..6], &now[6], &now[7]);
            assert_eq!(ball.kind, ObjectKind::Ball);
            assert_eq!(referee.kind, ObjectKind::Person);
            let anyone_down = robots.iter().any(|r| r.posture != Posture::Standing);
            for (k, robot) in robots.iter().enumerate() {
                let team = if k < 3 { Team::Yellow } else { Team::Blue };
                assert_eq!(robot.kind, ObjectKind::Robot { team });
                assert_eq!(robot.label, label::object(k));
                let [d, s, h] = [robot.size_mm.x, robot.size_mm.y, robot.size_mm.z];
                assert!((250.0..=450.0).contains(&h), "{seed}: height {h}");
                assert!((0.3..=0.45).contains(&(d / h)), "{seed}: depth {d} of {h}");
                assert!((0.5..=0.7).contains(&(s / h)), "{seed}: span {s} of {h}");
                for (axis, half_mm) in inner.iter().enumerate() {
                    let reach = robot.position_mm[axis].abs() + s / 2.0;
                    assert!(reach <= half_mm + 1e-6, "{seed} frame {frame}: {robot:?}");
                }
                let mut alone = true;
                for other in &robots[k + 1..] {
                    let distance = (robot.position_mm - other.position_mm).xy().norm();
                    let least = scene::humanoid_exclusion_radius_mm(robot)
                        + scene::humanoid_exclusion_radius_mm(other);
                    assert!(
                        distance > least - 1.0,
                        "{seed} frame {frame}: {distance} < {least}: {robot:?} {other:?}"
                    );
                    if distance < least + 1.0 && !anyone_down {
                        contact += 1;
                    }
                    alone &= distance > least + 30.0;
                }
                // Walking speed (away from pushes), heading along it.
                let later = &next[k];
                let velocity = (later.position_mm - robot.position_mm) / dt;
                let speed = velocity.norm();
                let walking = robot.posture == Posture::Standing
                    && later.posture == Posture::Standing
                    && !anyone_down;
                let pushed = robots.iter().zip(&next[..6]).any(|(a, b)| {
                    robots.iter().zip(&next[..6]).any(|(c, e)| {
                        a.label != c.label
                            && (a.position_mm - c.position_mm)
                                .xy()
                                .norm()
                                .min((b.position_mm - e.position_mm).xy().norm())
                                < scene::humanoid_exclusion_radius_mm(a)
                                    + scene::humanoid_exclusion_radius_mm(c)
                                    + 30.0
                    })
                });
                if walking && alone && !pushed {
                    assert!((90.0..410.0).contains(&speed), "{seed} {k}: {speed} mm/s");
                    assert!(robot.heading().dot(&velocity) / speed > 0.9, "{seed} {k}");
                }
                if robot.posture == Posture::Fallen {
                    fallen += 1;
                }
                if ball_under(ball, robot) {
                    under_per_cycle[(frame / (30 * 20)) as usize] += 1;
                }
                // The ball touches no part of a robot.
                let gap = parts_of_object(robot)
                    .iter()
                    .map(|part| part_distance(part, &ball.centre_mm))
                    .fold(f64::INFINITY, f64::min);
                assert!(
                    gap > HUMANOID_BALL_RADIUS_MM - 2.0,
                    "{seed} frame {frame}: ball {gap} mm from robot {k}: {ball:?} {robot:?}"
                );
            }
            if ball.centre_mm.z > HUMANOID_BALL_RADIUS_MM + 100.0 {
                airborne += 1;
            }
            assert!(ball.centre_mm.z >= HUMANOID_BALL_RADIUS_MM - 1e-9);
            // The referee walks outside the touch line.
            assert!(
                referee.position_mm.y - referee.size_mm.y / 2.0 > field.width_mm / 2.0,
                "{referee:?}"
            );
            assert!(referee.position_mm.x.abs() < field.length_mm / 2.0);
        }
        println!(
            "seed {seed}: contact {contact}, airborne {airborne}, fallen {fallen}, \
             under the robots {under_per_cycle:?} (of {} frames)",
            30 * seconds / step
        );
        assert!(contact > 0, "{seed}: no two robots touch");
        assert!(airborne > 0, "{seed}: the ball never flies");
        assert!(fallen > 0, "{seed}: no robot falls");
        assert!(
            under_per_cycle.iter().all(|&n| n > 0),
            "{seed}: the ball passes under a robot every 20 s: {under_per_cycle:?}"
        );
    }
}

#[test]
fn humanoid_match_is_seeded_and_deterministic() {
    for frame in [0, 77, 1234] {
        let a = humanoid_objects(5, frame);
        assert_eq!(a, humanoid_objects(5, frame), "one seed, one scene");
        let b = humanoid_objects(6, frame);
        for (x, y) in a.iter().zip(&b).take(7) {
            assert_ne!(x.position_mm, y.position_mm, "two seeds, two scenes");
        }
        assert_ne!(a[0].size_mm, b[0].size_mm);
    }
    // Any camera, any order: each process draws the same match.
    let config = exact_config(SceneKind::HumanoidMatch);
    let one = SimulatedKinect::paper_camera_with(1, &config).unwrap();
    let three = SimulatedKinect::paper_camera_with(3, &config).unwrap();
    assert_eq!(
        one.ground_truth(300).objects,
        three.ground_truth(300).objects
    );
}

#[test]
fn humanoid_match_renders_every_robot_ball_and_field() {
    let config = exact_config(SceneKind::HumanoidMatch);
    let mut camera = SimulatedKinect::paper_camera_with(1, &config).unwrap();
    let mut seen = [0usize; 8];
    for frame in [0, 150, 300] {
        let f = render(&mut camera, frame);
        for (&d, &l) in f.depth.iter().zip(&f.labels) {
            if let Some(k) = label::object_index(l)
                && d != 0
            {
                seen[k] += 1;
            }
        }
        let truth = camera.ground_truth(frame);
        assert_eq!(truth.objects.len(), 8);
        assert_eq!(truth.objects[7].kind, TruthKind::Person);
        let json = serde_json::to_string(&truth).unwrap();
        // pcs-frame's TRUTH_CAPACITY: the truth travels beside each frame.
        assert!(json.len() < 16 * 1024, "{} bytes", json.len());
        assert!(json.contains("\"kind\":\"person\""), "{json}");
        assert!(json.contains("\"scene\":\"humanoid_match\""), "{json}");
    }
    println!("pixels of each object {seen:?}");
    assert!(seen[..7].iter().all(|&n| n > 0), "{seen:?}");
    // The floor is the SSL Humanoid field: a line where the paper's field
    // has none.
    let field = FieldDimensions::SSL_HUMANOID;
    let x = field.length_mm / 2.0 - 10.0;
    assert_eq!(scene::floor_colour(&field, x, 0.0), palette::LINE);
    assert_eq!(scene::floor_colour(&FIELD, x, 0.0), palette::CARPET_OUTSIDE);
}
