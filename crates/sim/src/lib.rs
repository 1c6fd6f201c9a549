//! A cheap, deterministic simulated Kinect v2 looking at an SSL Humanoid
//! field, with the ground truth of every frame.
//!
//! What it is for: feeding the pipeline realistic depth + registered
//! colour frames (four cameras at 30 fps beside the pipeline on two cores),
//! and testing what comes out against the truth ([`GroundTruth`], per-pixel
//! labels). What it is not: a physically based renderer. Surfaces are a
//! few dozen primitives; there is no lens distortion, no multipath, no
//! colour noise and no lateral noise; the colour is the paint of the
//! surface the depth ray hits (perfect registration).
//!
//! Scenes ([`SceneKind`]):
//! - **match**: the floor `z = 0` (green carpet, white 50 mm lines of the
//!   4050 × 3025 mm playing area, centre line and circle), two white goals,
//!   six humanoids (three of 260 × 140 × 170 mm, three of 350 × 160 ×
//!   190 mm: span × depth × height; two cylinder legs, box torso, arms and
//!   head; team colour on top of the head, a magenta square on the chest)
//!   walking on ellipses, three of them falling over and getting up now and
//!   then, and a 60 mm orange ball rolling round the centre;
//! - **calibration**: floor, goals and two white boards (1100 × 600 mm in the
//!   plane y = 0 along +x, 1000 × 600 mm in the plane x = 0 along +y) with
//!   their common edge on the field origin, or laid toward the camera
//!   ([`BoardLayout`]); optionally clutter (boxes, two still robots, a
//!   wall);
//! - **humanoid match**: a 3 v 3 match on the 4505 × 3005 mm SSL Humanoid
//!   field drawn from the seed: robots 250–450 mm tall of seeded
//!   proportions on seeded paths, two of them touching now and then, one
//!   falling and getting up, a 70 mm ball kicked into the air and passing
//!   under a robot, a referee walking beside the field.
//!
//! Sensor ([`SensorModel`]): 0.5–8 m, no reading beyond 80° incidence,
//! depth noise growing with distance and incidence, dropouts toward grazing
//! and on dark paint, mixed pixels at depth edges; or exact
//! ([`SensorModel::EXACT`]). `docs/SIMULATOR.md` has the model, its
//! parameters and the measured cost.
//!
//! Determinism: a frame is a pure function of (configuration, camera,
//! frame index): scene time is `(frame_index + phase) / 30` s, `phase` the
//! camera's shutter phase ([`SimulatedKinect::with_shutter_phase`], 0
//! unless set), and every random draw is a hash of (seed, camera, frame
//! index, pixel). Any frame renders to
//! the same bytes in any order, in any process.
//!
//! Cost: [`SimulatedKinect::new`] precomputes every pixel's ray and the
//! static background (floor, goals, boards, clutter) with its noise
//! parameters; [`SimulatedKinect::render`] copies the background colour,
//! ray-casts each moving primitive inside its projected screen rectangle,
//! then makes one branch-free pass over the image drawing the noise (a
//! 32-bit hash per pixel). It does not allocate.
//!
//! It depends on `pcs-geometry` only (no stage, no shared memory), so
//! calibration, evaluation and tests use it without pulling in a stage;
//! `pcs-acquire` plays it as `--source sim`. The true calibrations of the
//! four paper cameras are in this crate's `calibration/` folder.

mod geometry;
mod noise;
mod scene;
mod truth;

#[cfg(test)]
mod tests;

use nalgebra::{Isometry3, Point3, Vector3};
use pcs_geometry::field::FieldDimensions;
use pcs_geometry::{CameraPose, Intrinsics, MAX_PIXELS, Rgb8};
use serde::{Deserialize, Serialize};

use geometry::{Part, Rect, Surfaces, Targets, View};
use noise::Shading;

pub use noise::{KinectNoise, MAX_DEPTH_MM, MIN_DEPTH_MM, NoiseModel, SensorModel};
pub use scene::{
    BALL_RADIUS_MM, BOARD_XZ_MM, BOARD_YZ_MM, BoardLayout, FIELD, HUMANOID_BALL_RADIUS_MM,
    LARGE_ROBOT_MM, ObjectKind, Posture, SMALL_ROBOT_MM, SceneKind, SceneObject, Team, WALL_Y_MM,
    label, palette,
};
pub use truth::{GroundTruth, TruthBoard, TruthCamera, TruthKind, TruthObject};

/// How a simulated camera renders: which scene, which random stream, which
/// sensor.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimConfig {
    pub scene: SceneKind,
    pub seed: u64,
    pub sensor: SensorModel,
    /// The calibration scene's boards (other scenes have none).
    #[serde(default)]
    pub boards: BoardLayout,
    /// The scene's field and goals without its robots, ball and referee:
    /// what a background is learned from.
    #[serde(default)]
    pub empty_field: bool,
}

impl SimConfig {
    /// The seed used unless one is given.
    pub const DEFAULT_SEED: u64 = 2019;

    /// The match scene, default seed, Kinect v2 noise.
    pub const DEFAULT: SimConfig = SimConfig {
        scene: SceneKind::Match,
        seed: SimConfig::DEFAULT_SEED,
        sensor: SensorModel::KINECT_V2,
        boards: BoardLayout::Documented,
        empty_field: false,
    };

    pub fn new(scene: SceneKind, seed: u64) -> SimConfig {
        SimConfig {
            scene,
            seed,
            ..SimConfig::DEFAULT
        }
    }

    /// Kinect v2 noise on, or exact geometry.
    pub fn with_noise(self, noise: bool) -> SimConfig {
        SimConfig {
            sensor: if noise {
                SensorModel::KINECT_V2
            } else {
                SensorModel::EXACT
            },
            ..self
        }
    }

    /// The calibration scene's boards laid out as `boards` says.
    pub fn with_boards(self, boards: BoardLayout) -> SimConfig {
        SimConfig { boards, ..self }
    }

    /// The scene emptied of what moves ([`SimConfig::empty_field`]).
    pub fn emptied(self) -> SimConfig {
        SimConfig {
            empty_field: true,
            ..self
        }
    }
}

impl Default for SimConfig {
    fn default() -> SimConfig {
        SimConfig::DEFAULT
    }
}

/// Surface ids of the per-pixel buffers.
const NO_SURFACE: u8 = 0;
const FLOOR_SURFACE: u8 = 1;

/// A simulated Kinect v2 at a fixed pose, rendering one scene.
pub struct SimulatedKinect {
    intrinsics: Intrinsics,
    pose: CameraPose,
    config: SimConfig,
    camera_from_field: Isometry3<f64>,
    width: usize,
    height: usize,
    rays: Vec<Vector3<f32>>,
    inverse_ray_norm: Vec<f32>,
    shading: Shading,
    /// The static scene, with its noise parameters.
    background: Surfaces,
    background_colour: Vec<Rgb8>,
    /// Exact readings of the static scene (the floor rounded from f64).
    background_depth_mm: Vec<u16>,
    /// Static pixels that may read a mixed depth.
    background_edges: Vec<u32>,
    /// Per frame: the background with the moving parts cast in. Between
    /// frames it equals `background` (restored inside the rectangles the
    /// frame touched), so neighbours can be read anywhere.
    scratch: Surfaces,
    /// Label of each surface id.
    surface_labels: [u8; 256],
    /// Objects that never move (calibration clutter).
    static_objects: Vec<SceneObject>,
    /// First surface id of each moving object.
    moving_surfaces: [u8; scene::MAX_MOVING_OBJECTS],
    /// Reused per frame: primitives of the moving objects, and each
    /// object's screen rectangle.
    parts: Vec<Part>,
    rects: [Option<Rect>; scene::MAX_MOVING_OBJECTS],
    stream_key: u64,
    /// Where in each frame interval the shutter opens, as a fraction of it.
    shutter_phase: f64,
}

/// Where in the frame interval camera `camera_id`'s shutter opens, as a
/// fraction of the interval: spread by the golden ratio, so any set of ids
/// lands well apart, as free-running cameras do. The acquire stage paces a
/// simulated camera by it, so a frame's capture time and scene time agree.
pub fn shutter_phase(camera_id: u16) -> f64 {
    const GOLDEN: f64 = 0.618_033_988_749_895;
    (f64::from(camera_id) * GOLDEN).fract()
}

impl SimulatedKinect {
    pub const FPS: f64 = 30.0;

    /// The paper's four camera positions (mm): 1 = (2800, 2000, 1000),
    /// 2 = (−2900, 1700, 1100), 3 = (−2800, −2100, 1000),
    /// 4 = (2800, −2000, 1100), each looking at the field origin with image
    /// rows horizontal. `None` for other ids.
    pub fn paper_pose(camera_id: u16) -> Option<CameraPose> {
        let position = match camera_id {
            1 => Point3::new(2800.0, 2000.0, 1000.0),
            2 => Point3::new(-2900.0, 1700.0, 1100.0),
            3 => Point3::new(-2800.0, -2100.0, 1000.0),
            4 => Point3::new(2800.0, -2000.0, 1100.0),
            _ => return None,
        };
        Some(CameraPose::looking_at(position, Point3::origin()))
    }

    /// A paper camera ([`Self::paper_pose`]) with Kinect v2 intrinsics and the
    /// default configuration (match scene, default seed, noise on).
    pub fn paper_camera(camera_id: u16) -> Option<SimulatedKinect> {
        Self::paper_camera_with(camera_id, &SimConfig::DEFAULT)
    }

    /// A paper camera looking at `scene` with noise seeded by `seed`.
    pub fn paper_camera_in(camera_id: u16, scene: SceneKind, seed: u64) -> Option<SimulatedKinect> {
        Self::paper_camera_with(camera_id, &SimConfig::new(scene, seed))
    }

    pub fn paper_camera_with(camera_id: u16, config: &SimConfig) -> Option<SimulatedKinect> {
        let pose = Self::paper_pose(camera_id)?;
        Some(Self::with_config(Intrinsics::KINECT_V2, pose, config))
    }

    /// A camera of any pose and intrinsics, default configuration.
    ///
    /// # Panics
    /// As [`Self::with_config`].
    pub fn new(intrinsics: Intrinsics, pose: CameraPose) -> SimulatedKinect {
        Self::with_config(intrinsics, pose, &SimConfig::DEFAULT)
    }

    /// A camera of any pose, intrinsics and configuration.
    ///
    /// # Panics
    /// If the image is empty or larger than `MAX_PIXELS` (640 × 480), or a
    /// focal length is not positive and finite.
    pub fn with_config(
        intrinsics: Intrinsics,
        pose: CameraPose,
        config: &SimConfig,
    ) -> SimulatedKinect {
        let (width, height) = (intrinsics.width as usize, intrinsics.height as usize);
        let pixels = width * height;
        assert!(
            pixels > 0 && pixels <= MAX_PIXELS,
            "simulated image {width}×{height} must have 1..={MAX_PIXELS} pixels"
        );
        assert!(
            [intrinsics.fx, intrinsics.fy]
                .iter()
                .all(|f| f.is_finite() && *f > 0.0),
            "focal lengths must be positive: {intrinsics:?}"
        );
        let position = pose.position_mm();
        let shading = Shading::new(&config.sensor);
        let (min_mm, max_mm) = sensor_range(&config.sensor);
        let Floor {
            rays,
            inverse_ray_norm,
            mut background,
            mut background_colour,
            depth_mm: floor_depth_mm,
        } = Floor::cast(
            &intrinsics,
            &pose,
            &config.scene.field(),
            &shading,
            (min_mm, max_mm),
        );

        let mut surfaces = SurfaceTable::new();
        let boards = scene::boards(config.boards, &position);
        let (fixtures, static_objects) = fixtures(config.scene, boards, &mut surfaces);
        let mut moving_surfaces = [NO_SURFACE; scene::MAX_MOVING_OBJECTS];
        let moving = scene::moving_objects_at(config.scene, config.seed, 0);
        for (first, object) in moving_surfaces.iter_mut().zip(moving.as_slice()) {
            *first = surfaces.allocate(object.label, scene::parts_of(object.kind));
        }

        let camera_from_field = pose.field_from_camera.inverse();
        {
            let view = View {
                width,
                height,
                intrinsics,
                position_mm: position,
                camera_from_field,
                rays: &rays,
                inverse_ray_norm: &inverse_ray_norm,
            };
            let mut targets = Targets {
                surfaces: &mut background,
                colour: &mut background_colour,
                shading: &shading,
            };
            for part in &fixtures {
                view.cast(part, &mut targets);
            }
        }
        // Exact readings: the floor's from f64 where nothing covers it.
        let background_depth_mm = (0..pixels)
            .map(|i| match background.surface[i] {
                FLOOR_SURFACE => floor_depth_mm[i],
                _ if background.keep[i] > 0 => noise::reading(background.z_mm[i], min_mm, max_mm),
                _ => 0,
            })
            .collect();
        let background_edges = match config.sensor.noise {
            NoiseModel::Kinect(k) if k.mixed_pixel_probability > 0.0 => {
                let step = k.mixed_pixel_min_step_mm as f32;
                let range = sensor_range(&config.sensor);
                (0..pixels)
                    .filter(|&i| {
                        let pixel = (i % width, i / width);
                        edge_partner(&background, width, height, pixel, step, range).is_some()
                    })
                    .map(|i| i as u32)
                    .collect()
            }
            _ => Vec::new(),
        };

        SimulatedKinect {
            intrinsics,
            pose,
            config: *config,
            camera_from_field,
            width,
            height,
            rays,
            inverse_ray_norm,
            shading,
            scratch: background.clone(),
            background,
            background_colour,
            background_depth_mm,
            background_edges,
            surface_labels: surfaces.labels,
            static_objects,
            moving_surfaces,
            parts: Vec::with_capacity(scene::ROBOT_PARTS),
            rects: [None; scene::MAX_MOVING_OBJECTS],
            stream_key: noise::stream_key(config.seed, camera_key(&intrinsics, &pose)),
            shutter_phase: 0.0,
        }
    }

    /// The same camera with its shutter `phase` (a fraction of the frame
    /// interval, 0..1) into each interval: frame `k` shows the scene at
    /// `(k + phase) / 30` s. Cameras paced at their phases from one start
    /// then show one world at every instant.
    ///
    /// # Panics
    /// If `phase` is not in 0..1.
    pub fn with_shutter_phase(mut self, phase: f64) -> SimulatedKinect {
        assert!(
            (0.0..1.0).contains(&phase),
            "shutter phase {phase} not in 0..1"
        );
        self.shutter_phase = phase;
        self
    }

    /// The scene time frame `frame_index` shows, in seconds.
    pub fn scene_time_s(&self, frame_index: u64) -> f64 {
        (frame_index as f64 + self.shutter_phase) / Self::FPS
    }

    pub fn intrinsics(&self) -> Intrinsics {
        self.intrinsics
    }

    /// The true calibration (the pose the images are rendered from).
    pub fn pose(&self) -> CameraPose {
        self.pose
    }

    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// Renders frame `frame_index` (scene time [`Self::scene_time_s`]) into
    /// row-major buffers: `depth_mm[v·width + u]` is the camera-z reading in
    /// mm of the first surface on the ray through pixel (u, v) (true depth
    /// plus noise, rounded), or 0 for no reading (nothing hit, outside
    /// 500..=8000 mm, beyond the incidence cut-off, dropout); `colour` is
    /// that surface's paint (black where the ray hits nothing), also where
    /// the depth is 0.
    ///
    /// Deterministic: the same index gives the same bytes whatever was
    /// rendered before.
    ///
    /// # Panics
    /// If a buffer's length is not exactly `width · height`.
    pub fn render(&mut self, frame_index: u64, depth_mm: &mut [u16], colour: &mut [Rgb8]) {
        self.render_into(frame_index, depth_mm, colour, None);
    }

    /// [`Self::render`], and per pixel the [`label`] of what the ray hits
    /// first (`label::MIXED` or-ed in where the reading is a mixed pixel).
    ///
    /// # Panics
    /// If a buffer's length is not exactly `width · height`.
    pub fn render_labelled(
        &mut self,
        frame_index: u64,
        depth_mm: &mut [u16],
        colour: &mut [Rgb8],
        labels: &mut [u8],
    ) {
        self.render_into(frame_index, depth_mm, colour, Some(labels));
    }

    fn render_into(
        &mut self,
        frame_index: u64,
        depth_mm: &mut [u16],
        colour: &mut [Rgb8],
        mut labels: Option<&mut [u8]>,
    ) {
        let pixels = self.width * self.height;
        assert_eq!(depth_mm.len(), pixels, "depth buffer length");
        assert_eq!(colour.len(), pixels, "colour buffer length");
        if let Some(labels) = &labels {
            assert_eq!(labels.len(), pixels, "label buffer length");
        }
        colour.copy_from_slice(&self.background_colour);

        // Moving parts into the scratch surfaces.
        self.rects = [None; scene::MAX_MOVING_OBJECTS];
        let moving = self.moving_objects(frame_index);
        if !moving.as_slice().is_empty() {
            let view = View {
                width: self.width,
                height: self.height,
                intrinsics: self.intrinsics,
                position_mm: self.pose.position_mm(),
                camera_from_field: self.camera_from_field,
                rays: &self.rays,
                inverse_ray_norm: &self.inverse_ray_norm,
            };
            let mut targets = Targets {
                surfaces: &mut self.scratch,
                colour,
                shading: &self.shading,
            };
            for (k, object) in moving.as_slice().iter().enumerate() {
                self.parts.clear();
                scene::push_parts(object, self.moving_surfaces[k], &mut self.parts);
                for part in &self.parts {
                    if let Some(rect) = view.cast(part, &mut targets) {
                        self.rects[k] = Some(self.rects[k].map_or(rect, |r| r.union(rect)));
                    }
                }
            }
        }

        let frame_key = noise::frame_key(self.stream_key, frame_index);
        self.write_depth(frame_key, depth_mm);
        if let Some(labels) = labels.as_deref_mut() {
            for (l, &s) in labels.iter_mut().zip(&self.scratch.surface) {
                *l = self.surface_labels[usize::from(s)];
            }
        }
        if let NoiseModel::Kinect(k) = self.config.sensor.noise
            && k.mixed_pixel_probability > 0.0
        {
            self.mix_edges(&k, frame_key, depth_mm, labels);
        }

        for rect in self.rects.iter().flatten() {
            self.scratch.copy_rect(&self.background, *rect, self.width);
        }
    }

    /// The depth reading of every pixel from the scratch surfaces.
    fn write_depth(&self, frame_key: u64, depth_mm: &mut [u16]) {
        let s = &self.scratch;
        let (min, max) = sensor_range(&self.config.sensor);
        if !self.config.sensor.is_noisy() {
            depth_mm.copy_from_slice(&self.background_depth_mm);
            for rect in self.rects.iter().flatten() {
                for row in rect.rows(self.width) {
                    for i in row {
                        depth_mm[i] = if s.keep[i] == 0 {
                            0
                        } else if s.surface[i] == FLOOR_SURFACE {
                            self.background_depth_mm[i]
                        } else {
                            noise::reading(s.z_mm[i], min, max)
                        };
                    }
                }
            }
            return;
        }
        let range = (min as u32, max as u32);
        noise::noisy_depth(frame_key, (&s.z_mm, &s.sigma_mm, &s.keep), range, depth_mm);
    }

    /// Mixed pixels: static edges outside this frame's object rectangles,
    /// then every pixel inside them.
    fn mix_edges(
        &self,
        noise: &KinectNoise,
        frame_key: u64,
        depth_mm: &mut [u16],
        mut labels: Option<&mut [u8]>,
    ) {
        let threshold = (noise.mixed_pixel_probability.clamp(0.0, 1.0) * 65536.0) as u64;
        let step = noise.mixed_pixel_min_step_mm as f32;
        let (min, max) = sensor_range(&self.config.sensor);
        let s = &self.scratch;
        let mut mix = |u: usize, v: usize| {
            let i = v * self.width + u;
            let partner = edge_partner(s, self.width, self.height, (u, v), step, (min, max));
            let Some(partner_mm) = partner else {
                return;
            };
            let word = noise::pixel_word(frame_key, i);
            if !noise::kept(word, s.keep[i]) {
                return;
            }
            let bits = noise::mix_bits(frame_key, i);
            if bits & 0xffff >= threshold {
                return;
            }
            let alpha = 0.1 + 0.8 * ((bits >> 16) & 0xffff) as f32 / 65536.0;
            let z = s.z_mm[i] + alpha * (partner_mm - s.z_mm[i]);
            let (lo, hi) = (min as u32, max as u32);
            depth_mm[i] = noise::noisy_reading(z, s.sigma_mm[i], s.keep[i], word, lo, hi);
            if let Some(labels) = labels.as_deref_mut() {
                labels[i] |= label::MIXED;
            }
        };
        let rects = &self.rects;
        for &i in &self.background_edges {
            let (u, v) = (i as usize % self.width, i as usize / self.width);
            if !rects.iter().flatten().any(|r| r.contains(u, v)) {
                mix(u, v);
            }
        }
        for rect in rects.iter().flatten() {
            for v in rect.v0..=rect.v1 {
                for u in rect.u0..=rect.u1 {
                    mix(u, v);
                }
            }
        }
    }

    /// The scene's objects at a frame (index `k` has label
    /// `label::object(k)`): the match's six robots and ball, the humanoid
    /// match's six robots, ball and referee, or the calibration clutter
    /// (none without clutter).
    pub fn scene_objects(&self, frame_index: u64) -> Vec<SceneObject> {
        match self.config.scene {
            SceneKind::Match | SceneKind::HumanoidMatch => {
                self.moving_objects(frame_index).as_slice().to_vec()
            }
            SceneKind::Calibration { .. } => self.static_objects.clone(),
        }
    }

    /// What moves at a frame: none in an emptied scene.
    fn moving_objects(&self, frame_index: u64) -> scene::MovingObjects {
        if self.config.empty_field {
            return scene::MovingObjects::default();
        }
        scene::moving_objects_at_s(
            self.config.scene,
            self.config.seed,
            self.scene_time_s(frame_index),
        )
    }

    /// The match scene's objects at a frame index: the six robots (yellow,
    /// yellow, yellow, blue, blue, blue), then the ball.
    pub fn objects_at(frame_index: u64) -> Vec<SceneObject> {
        scene::match_objects_at(frame_index).to_vec()
    }

    /// Everything true about frame `frame_index` of this camera.
    pub fn ground_truth(&self, frame_index: u64) -> GroundTruth {
        let boards = match self.config.scene {
            SceneKind::Match | SceneKind::HumanoidMatch => Vec::new(),
            SceneKind::Calibration { .. } => {
                scene::boards(self.config.boards, &self.pose.position_mm())
                    .iter()
                    .map(TruthBoard::from)
                    .collect()
            }
        };
        GroundTruth {
            frame_index,
            time_s: self.scene_time_s(frame_index),
            scene: self.config.scene,
            seed: self.config.seed,
            noise: self.config.sensor.is_noisy(),
            camera: TruthCamera::new(self.intrinsics, &self.pose),
            objects: self
                .scene_objects(frame_index)
                .iter()
                .map(TruthObject::from)
                .collect(),
            boards,
        }
    }
}

/// The per-pixel rays and the floor `z = 0` they hit.
struct Floor {
    rays: Vec<Vector3<f32>>,
    inverse_ray_norm: Vec<f32>,
    background: Surfaces,
    background_colour: Vec<Rgb8>,
    /// Exact readings, rounded from f64.
    depth_mm: Vec<u16>,
}

impl Floor {
    fn cast(
        intrinsics: &Intrinsics,
        pose: &CameraPose,
        field: &FieldDimensions,
        shading: &Shading,
        (min_mm, max_mm): (f32, f32),
    ) -> Floor {
        let (width, height) = (intrinsics.width as usize, intrinsics.height as usize);
        let pixels = width * height;
        let rotation = pose.rotation();
        let position = pose.position_mm();
        let mut floor = Floor {
            rays: Vec::with_capacity(pixels),
            inverse_ray_norm: Vec::with_capacity(pixels),
            background: Surfaces::empty(pixels),
            background_colour: vec![palette::NO_SURFACE; pixels],
            depth_mm: vec![0; pixels],
        };
        for v in 0..height {
            for u in 0..width {
                let ray_camera = Vector3::new(
                    (u as f64 - intrinsics.cx) / intrinsics.fx,
                    (v as f64 - intrinsics.cy) / intrinsics.fy,
                    1.0,
                );
                let ray = rotation * ray_camera;
                let i = v * width + u;
                floor.rays.push(ray.cast::<f32>());
                floor.inverse_ray_norm.push((1.0 / ray.norm()) as f32);
                let t = -position.z / ray.z;
                if !(t.is_finite() && t > 0.0) {
                    continue;
                }
                let hit = position + ray * t;
                let cos_incidence = (ray.z.abs() / ray.norm()) as f32;
                let (sigma, keep) = shading.shade(t as f32, cos_incidence, false);
                let b = &mut floor.background;
                b.z_mm[i] = t as f32;
                b.sigma_mm[i] = sigma;
                b.keep[i] = keep;
                b.surface[i] = FLOOR_SURFACE;
                floor.background_colour[i] = scene::floor_colour(field, hit.x, hit.y);
                let z = t.round();
                if keep > 0 && z >= f64::from(min_mm) && z <= f64::from(max_mm) {
                    floor.depth_mm[i] = z as u16;
                }
            }
        }
        floor
    }
}

/// Surface ids handed out in order, with the label of each.
struct SurfaceTable {
    labels: [u8; 256],
    next: u8,
}

impl SurfaceTable {
    fn new() -> SurfaceTable {
        let mut labels = [label::NONE; 256];
        labels[usize::from(FLOOR_SURFACE)] = label::FLOOR;
        SurfaceTable {
            labels,
            next: FLOOR_SURFACE + 1,
        }
    }

    /// `count` consecutive ids of `label`; the first is returned.
    fn allocate(&mut self, label: u8, count: usize) -> u8 {
        let first = self.next;
        for s in 0..count {
            self.labels[usize::from(first) + s] = label;
        }
        self.next += count as u8;
        first
    }
}

/// The static primitives of a scene besides the floor (goals, boards, wall,
/// clutter) with their surface ids, and the static objects among them.
fn fixtures(
    kind: SceneKind,
    boards: [scene::Board; 2],
    surfaces: &mut SurfaceTable,
) -> (Vec<Part>, Vec<SceneObject>) {
    let mut parts: Vec<Part> = Vec::new();
    for mut goal in scene::goal_parts(&kind.field()) {
        goal.surface = surfaces.allocate(label::GOAL, 1);
        parts.push(goal);
    }
    let objects = match kind {
        SceneKind::Match | SceneKind::HumanoidMatch => Vec::new(),
        SceneKind::Calibration { clutter } => {
            for board in boards {
                let mut part = board.part();
                part.surface = surfaces.allocate(board.label, 1);
                parts.push(part);
            }
            if clutter {
                let mut wall = scene::wall();
                wall.surface = surfaces.allocate(label::WALL, 1);
                parts.push(wall);
                scene::clutter_objects()
            } else {
                Vec::new()
            }
        }
    };
    for object in &objects {
        let first = surfaces.allocate(object.label, scene::parts_of(object.kind));
        scene::push_parts(object, first, &mut parts);
    }
    (parts, objects)
}

/// The depth of the neighbour (4-neighbourhood) of pixel (u, v) across a
/// depth edge: another surface that returns a signal (inside the range and
/// the incidence cut-off), more than `step_mm` nearer or farther; the
/// largest step wins.
#[inline]
fn edge_partner(
    s: &Surfaces,
    width: usize,
    height: usize,
    (u, v): (usize, usize),
    step_mm: f32,
    range_mm: (f32, f32),
) -> Option<f32> {
    let i = v * width + u;
    let surface = &s.surface;
    let own = surface[i];
    // Most pixels are inside a surface: reject them on the ids alone.
    let left = if u > 0 { i - 1 } else { i };
    let right = if u + 1 < width { i + 1 } else { i };
    let up = if v > 0 { i - width } else { i };
    let down = if v + 1 < height { i + width } else { i };
    let neighbours = [left, right, up, down];
    if neighbours.iter().all(|&j| surface[j] == own) {
        return None;
    }
    let z = s.z_mm[i];
    if !z.is_finite() {
        return None;
    }
    let mut best: Option<(f32, f32)> = None;
    for j in neighbours {
        let zj = s.z_mm[j];
        let step = (zj - z).abs();
        let returns = s.keep[j] > 0 && zj >= range_mm.0 && zj <= range_mm.1;
        if surface[j] != own && returns && step > step_mm && best.is_none_or(|b| step > b.0) {
            best = Some((step, zj));
        }
    }
    best.map(|(_, z)| z)
}

fn sensor_range(sensor: &SensorModel) -> (f32, f32) {
    (
        f32::from(sensor.min_depth_mm),
        f32::from(sensor.max_depth_mm),
    )
}

/// A key that tells cameras apart: a hash of the intrinsics and the pose.
fn camera_key(intrinsics: &Intrinsics, pose: &CameraPose) -> u64 {
    let t = pose.field_from_camera.translation.vector;
    let q = pose.field_from_camera.rotation.coords;
    let values = [
        intrinsics.fx,
        intrinsics.fy,
        intrinsics.cx,
        intrinsics.cy,
        f64::from(intrinsics.width),
        f64::from(intrinsics.height),
        t.x,
        t.y,
        t.z,
        q.x,
        q.y,
        q.z,
        q.w,
    ];
    values
        .iter()
        .fold(0, |key, v| noise::mix64(key ^ v.to_bits()))
}
