//! Finding robots and balls in one merged cloud.
//!
//! What: every point a little above the floor and off the goal frames is
//! given a colour class (ball, yellow, blue, chest mark, other) by a
//! 32768-entry table over the wire's RGB555 colour. Ball-coloured points
//! are grouped and each group fitted with a sphere of the configured
//! radius, which gives the ball's centre including its height. The other
//! points are binned into 20 mm floor cells; cells within 40 mm of each
//! other form an object. In an object, each patch of team colour is a
//! robot's head marker: the object is split between its markers by
//! nearest marker (robots touching each other are one object with two
//! markers), and each robot's floor position is its marker's centre, the
//! body's vertical axis, not the centroid an outstretched arm would pull.
//! A marker lying flat means the robot stands; on edge, that it lies, and
//! the body's long axis then runs from its feet to its head. The heading is
//! across the shoulders (the long axis of the torso seen from above), the
//! chest mark telling front from back.
//!
//! Why this way: the cloud is small (tens of thousands of points) and
//! already in field coordinates, so a floor grid and one pass of flood
//! fill cost far less than 3-D clustering, and the league's robots carry
//! team colour on top of the head, which every camera above the field sees.
//!
//! Cost: one table look-up and one cell index per point, a counting sort
//! over the grid, and work per object proportional to its points: about
//! 1 ms for a 27,000-point cloud of six robots on this machine
//! (`pcs vision --seconds S --json` prints `detect_us`).

use nalgebra::{Matrix2, Matrix3, Point3, SymmetricEigen, Vector2, Vector3};
use pcs_wire::WirePoint;

use crate::config::{Colour, VisionConfig, hsv, hue_distance};
use crate::track::ball_flight;

/// What a point's colour says it may belong to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum ColourClass {
    Other = 0,
    Ball = 1,
    Yellow = 2,
    Blue = 3,
    Chest = 4,
}

/// The team a robot's head marker shows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Team {
    Yellow,
    Blue,
}

/// How a robot is found standing or lying.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Posture {
    Standing,
    /// Lying face down: the chest mark is against the floor.
    LyingFront,
    /// Lying face up: the chest mark faces the ceiling.
    LyingBack,
    /// Lying on its side: the chest mark faces across the floor.
    LyingSide,
}

impl Posture {
    pub fn is_fallen(self) -> bool {
        self != Posture::Standing
    }
}

/// One robot in one merged cloud (field mm, rad).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobotDetection {
    /// `None` when no head marker was seen (a tracker may know it).
    pub team: Option<Team>,
    /// Where the body's vertical axis meets the floor; for a lying robot,
    /// the floor point between its feet where it stood.
    pub position_mm: Vector2<f64>,
    /// The way its chest faces, anticlockwise from field +x.
    pub heading_rad: f64,
    /// Whether the chest mark told front from back; otherwise the heading
    /// may be half a turn off and a tracker picks the side.
    pub heading_sure: bool,
    /// Top of the head above the floor (standing) or of the lying body.
    pub height_mm: f64,
    pub posture: Posture,
    pub confidence: f64,
    pub points: usize,
    /// A lying body whose head marker no camera sees: where it stood and
    /// its heading if one end or the other is its feet. A tracker that knows
    /// where the robot stood picks the end.
    pub ends: Option<[(Vector2<f64>, f64); 2]>,
}

/// One ball in one merged cloud.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BallDetection {
    /// Its centre: z is the radius when it lies on the floor.
    pub centre_mm: Point3<f64>,
    pub confidence: f64,
    pub points: usize,
}

/// What one merged cloud shows.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Detections {
    pub robots: Vec<RobotDetection>,
    pub balls: Vec<BallDetection>,
    /// Objects too tall to be a robot (people, furniture), left out.
    pub rejected_tall: usize,
}

/// Points this close to the floor are left to the filter's floor removal
/// (its threshold and the depth noise leave some carpet below this).
const MIN_Z_MM: f32 = 12.0;
const CELL_MM: f32 = 20.0;
/// Cells this many apart (in x and y) still join one object: a 40 mm gap.
const JOIN_CELLS: i32 = 2;
/// Marker points further than this from its plane are not used for its tilt.
const MARKER_PLANE_MM: f64 = 10.0;
/// Cells with fewer points are left out: flying pixels, which smear along
/// the rays behind an edge, are sparse; a body's surfaces are not.
const MIN_CELL_POINTS: u32 = 3;
/// A head marker patch needs this many points, and a tenth of the largest
/// marker's in its object: flying pixels keep the colour of the edge they
/// fly from, a few of them in a cluster of their own (the tenth rule drops
/// those beside a real marker), while the head of a 300 mm humanoid seen at
/// a grazing angle, its neighbour hiding half of it, shows barely more
/// (with 6, two touching robots were found as one in 1 % of frames).
const MIN_MARKER_POINTS: usize = 3;
/// Team-coloured points in floor cells this size that touch are one marker:
/// it bridges gaps in a partly hidden marker, and the heads of robots whose
/// bodies touch are further apart (shoulders are wider than heads).
const MARKER_JOIN_MM: f32 = 25.0;
const MIN_OBJECT_POINTS: usize = 20;
/// A robot with this many points is well seen: its confidence is 1.
const WELL_SEEN_ROBOT_POINTS: f64 = 150.0;
/// A camera's sight of a ball moves with the tracked ball this close.
const BALL_MOTION_REACH_MM: f64 = 300.0;
/// A head marker tipped less than this lies flat on a standing robot;
/// more than `LYING_TILT_RAD`, on a lying one; between, the robot is tipping
/// over or getting up.
const STANDING_TILT_RAD: f64 = 0.26;
const LYING_TILT_RAD: f64 = 1.05;
/// Points this low on a tipping robot are its feet.
const FEET_MM: f32 = 40.0;

#[derive(Clone, Copy, Debug)]
struct Point {
    p: Vector3<f32>,
    class: ColourClass,
}

/// The detector, with its colour table and scratch memory.
pub struct Perception {
    config: VisionConfig,
    classes: Vec<ColourClass>,
    origin: Vector2<f32>,
    cells_x: i32,
    cells_y: i32,
    body: Vec<Point>,
    ball: Vec<Point>,
    cell_of: Vec<u32>,
    cell_start: Vec<u32>,
    /// Scratch of the counting sort: the next free slot of each cell.
    fill: Vec<u32>,
    sorted: Vec<u32>,
    label: Vec<u32>,
    stamp: u32,
    stack: Vec<u32>,
    ball_motion: Vec<(Point3<f64>, Vector3<f64>)>,
    /// The instant of `ball_motion`.
    ball_motion_s: Option<f64>,
    /// The standing robots of the previous cloud (head position, faces'
    /// direction): where a robot's faces were is where the sweep looks
    /// first.
    previous_faces: Vec<(Vector2<f64>, f64)>,
    /// The newest frame's instant of the previous cloud (s).
    previous_s: Option<f64>,
    /// Counts clouds, to take turns at a full sweep.
    clouds: usize,
}

impl Perception {
    pub fn new(config: VisionConfig) -> Perception {
        let classes = (0..1u32 << 15)
            .map(|c| classify(WirePoint::new(0, 0, 0, c as u16).rgb(), &config))
            .collect();
        let f = &config.field;
        // The crop box may reach past the boundary; the grid covers half a
        // metre more all round (a robot that left the field is still
        // seen) and ignores points beyond.
        let half_x = (f.length_mm / 2.0 + f.boundary_width_mm + 500.0) as f32;
        let half_y = (f.width_mm / 2.0 + f.boundary_width_mm + 500.0) as f32;
        let cells_x = (2.0 * half_x / CELL_MM).ceil() as i32;
        let cells_y = (2.0 * half_y / CELL_MM).ceil() as i32;
        let cells = (cells_x * cells_y) as usize;
        Perception {
            config,
            classes,
            origin: Vector2::new(-half_x, -half_y),
            cells_x,
            cells_y,
            body: Vec::new(),
            ball: Vec::new(),
            cell_of: Vec::new(),
            cell_start: vec![0; cells + 1],
            fill: Vec::new(),
            sorted: Vec::new(),
            label: vec![0; cells],
            stamp: 0,
            stack: Vec::new(),
            ball_motion: Vec::new(),
            ball_motion_s: None,
            previous_faces: Vec::new(),
            previous_s: None,
            clouds: 0,
        }
    }

    pub fn config(&self) -> &VisionConfig {
        &self.config
    }

    /// The colour class the table gives a wire colour.
    pub fn class_of(&self, rgb555: u16) -> ColourClass {
        self.classes[usize::from(rgb555 & 0x7fff)]
    }

    /// Robots and balls in the points of one merged cloud.
    pub fn detect<'a>(&mut self, points: impl IntoIterator<Item = &'a WirePoint>) -> Detections {
        self.detect_frames([(0.0, points)])
    }

    /// How the balls a tracker follows move (centre, velocity, mm and
    /// mm/s) at instant `at_s` (s, the tracker's [`crate::Tracker::time_s`]):
    /// [`Perception::detect_frames`] moves each camera's sight of a ball to
    /// the newest frame's instant along the flight ([`crate::track::ball_flight`])
    /// of the ball nearest it.
    pub fn set_ball_motion(
        &mut self,
        at_s: Option<f64>,
        balls: impl IntoIterator<Item = (Point3<f64>, Vector3<f64>)>,
    ) {
        self.ball_motion_s = at_s;
        self.ball_motion.clear();
        self.ball_motion.extend(balls);
    }

    /// Robots and balls in the camera frames of one merged cloud, each
    /// frame with its capture time (s). Balls are fitted in each camera's
    /// frame, moved to the newest frame's instant (cameras do not capture
    /// at the same instant, and a kicked ball flies centimetres between two
    /// cameras' frames) and joined.
    pub fn detect_frames<'a, F, P>(&mut self, frames: F) -> Detections
    where
        F: IntoIterator<Item = (f64, P)>,
        P: IntoIterator<Item = &'a WirePoint>,
    {
        self.body.clear();
        let goals = GoalFrames::new(&self.config);
        let radius = self.config.ball_radius_mm();
        let mut fits = Vec::new();
        let mut newest_s = f64::NEG_INFINITY;
        for (time_s, frame) in frames {
            newest_s = newest_s.max(time_s);
            self.ball.clear();
            for w in frame {
                let p = Vector3::new(f32::from(w.x_mm), f32::from(w.y_mm), f32::from(w.z_mm));
                if p.z < MIN_Z_MM || goals.contains(&p) {
                    continue;
                }
                let class = self.classes[usize::from(w.rgb555 & 0x7fff)];
                let point = Point { p, class };
                if class == ColourClass::Ball {
                    self.ball.push(point);
                } else {
                    self.body.push(point);
                }
            }
            fits.extend(
                ball_sights(&self.ball, radius)
                    .into_iter()
                    .map(|b| (time_s, b)),
            );
        }
        for (time_s, sight) in &mut fits {
            let at = Point3::from(sight.centre);
            // The nearest track's velocity at the sight's instant, then
            // its flight to the newest frame's.
            let velocity = self
                .ball_motion
                .iter()
                .filter(|(c, _)| (c - at).norm() < BALL_MOTION_REACH_MM)
                .min_by(|a, b| (a.0 - at).norm().total_cmp(&(b.0 - at).norm()))
                .map_or(Vector3::zeros(), |(c, v)| {
                    let since_s = self.ball_motion_s.map_or(0.0, |t| *time_s - t);
                    if since_s > 0.0 {
                        ball_flight(*c, *v, since_s, radius).1
                    } else {
                        *v
                    }
                });
            let (moved, _) = ball_flight(at, velocity, newest_s - *time_s, radius);
            let shift = moved - at;
            sight.centre += shift;
            for p in &mut sight.points {
                *p += shift;
            }
        }
        let mut out = Detections {
            balls: join_balls(fits.into_iter().map(|(_, b)| b).collect(), radius),
            ..Detections::default()
        };
        self.bin();
        let objects = self.objects();
        // A robot turns little in a frame or two, not across a gap.
        if self
            .previous_s
            .is_none_or(|s| (newest_s - s).abs() > HINT_MAX_AGE_S)
        {
            self.previous_faces.clear();
        }
        let mut faces = Vec::new();
        for object in objects {
            let points: Vec<Point> = object.iter().map(|&i| self.body[i as usize]).collect();
            self.robots_in(&points, &mut out, &mut faces);
        }
        self.clouds = self.clouds.wrapping_add(1);
        self.previous_faces = faces;
        self.previous_s = Some(newest_s);
        out
    }

    /// Where to look for the faces of the robot whose head is at `head`:
    /// its faces' direction in the previous cloud, unless it is this robot's
    /// turn at a full sweep (every `FULL_SWEEP_EVERY` clouds, taken in
    /// turn), which frees a sweep stuck on the wrong peak.
    fn faces_hint(&self, head: Vector2<f32>) -> Option<f64> {
        let head: Vector2<f64> = head.cast();
        let (index, (_, faces)) = self
            .previous_faces
            .iter()
            .enumerate()
            .filter(|(_, (p, _))| (p - head).norm_squared() < HINT_REACH_MM * HINT_REACH_MM)
            .min_by(|a, b| {
                (a.1.0 - head)
                    .norm_squared()
                    .total_cmp(&(b.1.0 - head).norm_squared())
            })?;
        (!(self.clouds + index).is_multiple_of(FULL_SWEEP_EVERY)).then_some(*faces)
    }

    /// Counting sort of the body points by floor cell.
    fn bin(&mut self) {
        let (nx, ny) = (self.cells_x, self.cells_y);
        self.cell_of.clear();
        self.cell_start.fill(0);
        let per_mm = 1.0 / CELL_MM;
        let (width, depth) = (nx as f32, ny as f32);
        for pt in &self.body {
            let fx = (pt.p.x - self.origin.x) * per_mm;
            let fy = (pt.p.y - self.origin.y) * per_mm;
            let cell = if (0.0..width).contains(&fx) && (0.0..depth).contains(&fy) {
                (fy as i32 * nx + fx as i32) as u32
            } else {
                u32::MAX
            };
            self.cell_of.push(cell);
            if cell != u32::MAX {
                self.cell_start[cell as usize + 1] += 1;
            }
        }
        for i in 1..self.cell_start.len() {
            self.cell_start[i] += self.cell_start[i - 1];
        }
        self.sorted.clear();
        self.sorted
            .resize(*self.cell_start.last().unwrap_or(&0) as usize, 0);
        self.fill.clone_from(&self.cell_start);
        for (i, &cell) in self.cell_of.iter().enumerate() {
            if cell != u32::MAX {
                let slot = &mut self.fill[cell as usize];
                self.sorted[*slot as usize] = i as u32;
                *slot += 1;
            }
        }
    }

    fn cell_points(&self, cell: usize) -> &[u32] {
        &self.sorted[self.cell_start[cell] as usize..self.cell_start[cell + 1] as usize]
    }

    /// Groups of body-point indices whose cells are within `JOIN_CELLS`.
    fn objects(&mut self) -> Vec<Vec<u32>> {
        self.stamp = self.stamp.wrapping_add(1);
        if self.stamp == 0 {
            self.label.fill(0);
            self.stamp = 1;
        }
        let nx = self.cells_x;
        let mut objects = Vec::new();
        for start in 0..self.cell_of.len() {
            let first = self.cell_of[start];
            if first == u32::MAX
                || self.label[first as usize] == self.stamp
                || self.cell_points(first as usize).len() < MIN_CELL_POINTS as usize
            {
                continue;
            }
            self.label[first as usize] = self.stamp;
            self.stack.clear();
            self.stack.push(first);
            let mut members = Vec::new();
            while let Some(cell) = self.stack.pop() {
                members.extend_from_slice(self.cell_points(cell as usize));
                let (cx, cy) = (cell as i32 % nx, cell as i32 / nx);
                for dy in -JOIN_CELLS..=JOIN_CELLS {
                    for dx in -JOIN_CELLS..=JOIN_CELLS {
                        let (x, y) = (cx + dx, cy + dy);
                        if x < 0 || y < 0 || x >= nx || y >= self.cells_y {
                            continue;
                        }
                        let n = (y * nx + x) as usize;
                        if self.label[n] != self.stamp
                            && self.cell_start[n + 1] - self.cell_start[n] >= MIN_CELL_POINTS
                        {
                            self.label[n] = self.stamp;
                            self.stack.push(n as u32);
                        }
                    }
                }
            }
            objects.push(members);
        }
        objects
    }

    /// The robots of one object (none, one, or several touching); the
    /// faces' direction of each standing one with a marker into `faces`.
    fn robots_in(
        &self,
        points: &[Point],
        out: &mut Detections,
        faces: &mut Vec<(Vector2<f64>, f64)>,
    ) {
        let c = &self.config;
        if points.len() < MIN_OBJECT_POINTS {
            return;
        }
        let top = percentile_z(points, 0.99);
        if f64::from(top) > c.robot_max_height_mm * 1.3 {
            out.rejected_tall += 1;
            return;
        }
        // Lying robots are about as high as they are deep; smaller objects
        // are not robots.
        if f64::from(top) < c.robot_min_height_mm * 0.35 {
            return;
        }
        let mut markers = markers(points);
        let largest = markers.iter().map(|m| m.points.len()).max().unwrap_or(0);
        markers.retain(|m| m.points.len() * 10 >= largest);
        join_markers(&mut markers, (0.3 * c.robot_min_height_mm).max(60.0) as f32);
        if markers.is_empty() {
            // No marker seen (head hidden): one robot of unknown team.
            if let Some((r, _)) = robot(points, None, f64::INFINITY, None) {
                out.robots.push(r);
            }
            return;
        }
        let mut parts: Vec<Vec<Point>> = vec![Vec::new(); markers.len()];
        for pt in points {
            let nearest = markers
                .iter()
                .enumerate()
                .min_by(|(_, a), (_, b)| {
                    let da = (a.centre - pt.p.xy()).norm_squared();
                    let db = (b.centre - pt.p.xy()).norm_squared();
                    da.total_cmp(&db)
                })
                .map_or(0, |(i, _)| i);
            parts[nearest].push(*pt);
        }
        for (i, (marker, part)) in markers.iter().zip(&parts).enumerate() {
            // A touching neighbour's arm reaches across the line between
            // the heads: the heading looks at the body within half the
            // distance to the nearest other head only.
            let reach = markers
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != i)
                .map(|(_, m)| f64::from((m.centre - marker.centre).norm()) / 2.0)
                .fold(f64::INFINITY, f64::min);
            if let Some((r, found)) =
                robot(part, Some(marker), reach, self.faces_hint(marker.centre))
            {
                if let Some(f) = found {
                    faces.push((marker.centre.cast(), f));
                }
                out.robots.push(r);
            }
        }
    }
}

/// A head marker: a patch of one team's colour.
#[derive(Clone, Debug)]
struct Marker {
    team: Team,
    centre: Vector2<f32>,
    points: Vec<Vector3<f32>>,
}

/// Patches of team colour in an object, of at least `MIN_MARKER_POINTS`.
fn markers(points: &[Point]) -> Vec<Marker> {
    // Each team apart: the heads of two robots of either team side by side
    // stay two markers however close.
    let mut out = Vec::new();
    for (team, class) in [
        (Team::Yellow, ColourClass::Yellow),
        (Team::Blue, ColourClass::Blue),
    ] {
        let positions: Vec<Vector3<f32>> = points
            .iter()
            .filter(|pt| pt.class == class)
            .map(|pt| pt.p)
            .collect();
        out.extend(
            clusters(&positions, MARKER_JOIN_MM)
                .into_iter()
                .filter(|members| members.len() >= MIN_MARKER_POINTS)
                .map(|members| {
                    let points: Vec<Vector3<f32>> = members.iter().map(|&i| positions[i]).collect();
                    let centre =
                        points.iter().map(|p| p.xy()).sum::<Vector2<f32>>() / points.len() as f32;
                    Marker {
                        team,
                        centre,
                        points,
                    }
                }),
        );
    }
    out
}

/// Joins markers of one team closer than `within_mm`: one head seen by two
/// cameras a frame or two apart (a moving robot) gives two patches a few
/// centimetres apart, while the heads of two robots whose bodies touch are
/// further apart than that (shoulders are wider than heads).
fn join_markers(markers: &mut Vec<Marker>, within_mm: f32) {
    let mut i = 0;
    while i < markers.len() {
        let near = (i + 1..markers.len()).find(|&j| {
            markers[j].team == markers[i].team
                && (markers[j].centre - markers[i].centre).norm() < within_mm
        });
        match near {
            Some(j) => {
                let other = markers.swap_remove(j);
                let m = &mut markers[i];
                m.points.extend(other.points);
                m.centre =
                    m.points.iter().map(|p| p.xy()).sum::<Vector2<f32>>() / m.points.len() as f32;
            }
            None => i += 1,
        }
    }
}

/// Groups of points whose floor cells (`cell_mm` square) touch, as indices.
/// For the few coloured points of markers and balls, where a hash map of
/// cells costs less than clearing a grid.
fn clusters(points: &[Vector3<f32>], cell_mm: f32) -> Vec<Vec<usize>> {
    use std::collections::{HashMap, HashSet};
    let cell = |p: &Vector3<f32>| {
        (
            (p.x / cell_mm).floor() as i32,
            (p.y / cell_mm).floor() as i32,
        )
    };
    let mut cells: HashMap<(i32, i32), Vec<usize>> = HashMap::new();
    for (i, p) in points.iter().enumerate() {
        cells.entry(cell(p)).or_default().push(i);
    }
    let mut seen = HashSet::new();
    let mut out = Vec::new();
    for p in points {
        let start = cell(p);
        if !seen.insert(start) {
            continue;
        }
        let mut stack = vec![start];
        let mut members = Vec::new();
        while let Some((cx, cy)) = stack.pop() {
            members.extend_from_slice(&cells[&(cx, cy)]);
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let n = (cx + dx, cy + dy);
                    if cells.contains_key(&n) && seen.insert(n) {
                        stack.push(n);
                    }
                }
            }
        }
        out.push(members);
    }
    out
}

/// One robot from its points and head marker.
/// `reach_mm`: how far from the axis the body's points are its own for the
/// heading (infinite when no other robot touches it). `faces_hint`: its
/// faces' direction a cloud ago, if known; a standing robot's is returned
/// beside it.
fn robot(
    points: &[Point],
    marker: Option<&Marker>,
    reach_mm: f64,
    faces_hint: Option<f64>,
) -> Option<(RobotDetection, Option<f64>)> {
    if points.len() < MIN_OBJECT_POINTS {
        return None;
    }
    let top = f64::from(percentile_z(points, 0.99));
    let xy: Vec<Vector2<f64>> = points.iter().map(|p| p.p.xy().cast()).collect();
    let chest: Vec<Vector3<f64>> = points
        .iter()
        .filter(|p| p.class == ColourClass::Chest)
        .map(|p| p.p.cast())
        .collect();
    // A lying robot's marker is halfway up its lying body; standing or
    // tipping, the head is its top. That holds where the plane through a
    // small marker seen from one side is unsure.
    let low_marker = marker.is_some_and(|m| f64::from(mean_z(&m.points)) < 0.7 * top);
    let tilt = marker
        .and_then(|m| marker_tilt(&m.points))
        .map(|(t, facing)| {
            if low_marker {
                (t.max(LYING_TILT_RAD), facing)
            } else {
                (t, facing)
            }
        });
    let standing = tilt.is_none_or(|(t, _)| t < STANDING_TILT_RAD);
    let confidence = (points.len() as f64 / WELL_SEEN_ROBOT_POINTS).min(1.0)
        * if marker.is_some() { 1.0 } else { 0.5 };
    if let Some((t, facing)) = tilt
        && (STANDING_TILT_RAD..LYING_TILT_RAD).contains(&t)
    {
        // Tipping over or getting up: the feet stay where it stood.
        let feet: Vec<Vector2<f64>> = points
            .iter()
            .filter(|p| p.p.z < FEET_MM)
            .map(|p| p.p.xy().cast())
            .collect();
        if feet.len() >= 5 {
            let marker = marker?;
            return Some((
                RobotDetection {
                    team: Some(marker.team),
                    position_mm: mean(feet.iter().copied()),
                    heading_rad: facing.y.atan2(facing.x),
                    heading_sure: false,
                    height_mm: top,
                    posture: if t < std::f64::consts::FRAC_PI_4 {
                        Posture::Standing
                    } else {
                        Posture::LyingFront
                    },
                    confidence: confidence * 0.5,
                    points: points.len(),
                    ends: None,
                },
                None,
            ));
        }
    }
    if marker.is_none()
        && let Some(ends) = lying_ends(&xy, top)
    {
        return Some((
            RobotDetection {
                team: None,
                position_mm: ends[0].0,
                heading_rad: ends[0].1,
                heading_sure: false,
                height_mm: top,
                posture: Posture::LyingFront,
                confidence: confidence * 0.5,
                points: points.len(),
                ends: Some(ends),
            },
            None,
        ));
    }
    if standing {
        let axis: Vector2<f64> = match marker {
            Some(m) => mean(m.points.iter().map(|p| p.xy().cast())),
            None => {
                let upper = points.iter().filter(|p| f64::from(p.p.z) > 0.7 * top);
                mean(upper.map(|p| p.p.xy().cast()))
            }
        };
        let height = marker.map_or(top, |m| f64::from(mean_z(&m.points)));
        // Shoulders: the long axis of the torso and arms seen from above.
        let band: Vec<Vector2<f64>> = points
            .iter()
            .filter(|p| {
                let z = f64::from(p.p.z);
                z > 0.42 * height && z < 1.01 * height
            })
            .map(|p| p.p.xy().cast())
            .filter(|p: &Vector2<f64>| (p - axis).norm_squared() <= reach_mm * reach_mm)
            .collect();
        let shoulders = major_axis(if band.len() >= 10 { &band } else { &xy })?;
        let rough = shoulders.y.atan2(shoulders.x);
        // The faces' direction, a quarter turn either way (a robot almost
        // as deep as it is wide has no telling long axis): one of the four
        // directions square to the faces is the heading.
        let faces = align_to_faces(&band, rough, FACE_SEARCH_RAD, faces_hint);
        let square = |k: i32| faces + f64::from(k) * std::f64::consts::FRAC_PI_2;
        let (heading_rad, sure) = if chest.len() >= 3 {
            // The chest mark says which of the four it is.
            let to_chest = mean(chest.iter().map(|p| p.xy())) - axis;
            let towards = to_chest.y.atan2(to_chest.x);
            let best = (0..4)
                .map(square)
                .min_by(|a, b| {
                    crate::track::angle_between(*a, towards)
                        .abs()
                        .total_cmp(&crate::track::angle_between(*b, towards).abs())
                })
                .unwrap_or(faces);
            (best, true)
        } else {
            // Across the shoulders (the long axis), the side unknown.
            let across =
                if crate::track::angle_between(faces, rough).abs() < std::f64::consts::FRAC_PI_4 {
                    faces
                } else {
                    square(1)
                };
            (across + std::f64::consts::FRAC_PI_2, false)
        };
        let heading = Vector2::new(heading_rad.cos(), heading_rad.sin());
        Some((
            RobotDetection {
                team: marker.map(|m| m.team),
                position_mm: axis,
                heading_rad: heading.y.atan2(heading.x),
                heading_sure: sure,
                height_mm: height,
                posture: Posture::Standing,
                confidence,
                points: points.len(),
                ends: None,
            },
            Some(faces),
        ))
    } else {
        let marker = marker?;
        // Lying: feet to head along the body's long axis.
        // The marker is on the top of the head, at one end of the body;
        // the body's box faces give the exact direction.
        let centre = mean(xy.iter().copied());
        let head: Vector2<f64> = mean(marker.points.iter().map(|p| p.xy().cast()));
        let to_head = (head - centre).try_normalize(1e-6)?;
        let theta = align_to_faces(&xy, to_head.y.atan2(to_head.x), LYING_FACE_SEARCH_RAD, None);
        let along = Vector2::new(theta.cos(), theta.sin());
        // From the head along the body to its feet (the head marker is
        // across the body's middle, whichever side the cameras see more of).
        let mut projections: Vec<f64> = xy.iter().map(|p| (p - head).dot(&along)).collect();
        projections.sort_by(f64::total_cmp);
        let feet_end = projections[projections.len() / 50];
        // The body rotated about the feet's edge: the lying height is the
        // feet's length, half of which lies beyond where it stood.
        let position = head + along * (feet_end - top / 2.0);
        // Where the chest mark is tells which side is down: hidden, face
        // down; on top, face up; at mid height, on its side, the chest
        // facing across the body's long axis.
        let (posture, heading) = if chest.len() >= 3 {
            let n = chest.len() as f64;
            let chest_z = chest.iter().map(|p| p.z).sum::<f64>() / n;
            if chest_z > 0.6 * top {
                (Posture::LyingBack, -along)
            } else {
                let to_chest = mean(chest.iter().map(|p| p.xy())) - head;
                let across = Vector2::new(-along.y, along.x);
                let side = if to_chest.dot(&across) >= 0.0 {
                    across
                } else {
                    -across
                };
                (Posture::LyingSide, side)
            }
        } else {
            (Posture::LyingFront, along)
        };
        Some((
            RobotDetection {
                team: Some(marker.team),
                position_mm: position,
                heading_rad: heading.y.atan2(heading.x),
                heading_sure: true,
                height_mm: top,
                posture,
                confidence,
                points: points.len(),
                ends: None,
            },
            None,
        ))
    }
}

/// A standing robot's faces are looked for a quarter turn either way of the
/// long axis; a lying one's within 26° of the line from its middle to its
/// head.
const FACE_SEARCH_RAD: f64 = std::f64::consts::FRAC_PI_4;
const LYING_FACE_SEARCH_RAD: f64 = 0.454;
/// The profiles' bins: finer blurs less of a face, coarser is noise.
const FACE_BIN_MM: f64 = 2.0;

/// The body's parts are boxes square to its heading, and a box's faces seen
/// from above are lines: the direction, within `search_rad` of `rough`
/// (rad), along which the points' top-view profiles along and across are
/// sharpest (the sum of squared 2 mm bin counts), found by a sweep of 3°
/// steps and then one of 0.5° steps. Unlike the long
/// axis of the points, it does not turn with arms swinging forward and
/// back. With a `hint` (the faces a cloud ago, rad: the profiles repeat
/// every quarter turn, so any of the four headings square to them) the
/// 3° sweep covers `HINT_SEARCH_STEPS` either side of it, a fifth of the
/// full sweep's cost, and falls back to the full sweep when the sharpest
/// is at the window's edge (the robot turned further).
fn align_to_faces(points: &[Vector2<f64>], rough: f64, search_rad: f64, hint: Option<f64>) -> f64 {
    if points.len() < 10 {
        return rough;
    }
    let centre = mean(points.iter().copied());
    let coarse_step = 3f64.to_radians();
    let Some(mut profile) = FaceProfile::new(points, centre, FACE_BIN_MM) else {
        return rough;
    };
    let steps = (search_rad / coarse_step).ceil() as i32;
    // The hinted sweep keeps the full sweep's steps (from `rough`), so it
    // finds what the full sweep would whenever the sharpest lies inside its
    // window; steps from the hint itself would favour the hint and lag a
    // turning robot.
    let hinted = hint.and_then(|hint| {
        let quarter = std::f64::consts::FRAC_PI_2;
        let offset = (hint - rough + quarter / 2.0).rem_euclid(quarter) - quarter / 2.0;
        let centre = (offset / coarse_step).round() as i32;
        let (lo, hi) = (
            (centre - HINT_SEARCH_STEPS).max(-steps),
            (centre + HINT_SEARCH_STEPS).min(steps),
        );
        let k = profile.sharpest(rough, coarse_step, lo..=hi);
        (lo < k && k < hi).then_some(k)
    });
    let k = hinted.unwrap_or_else(|| profile.sharpest(rough, coarse_step, -steps..=steps));
    let coarse = rough + f64::from(k) * coarse_step;
    let fine_step = 0.5f64.to_radians();
    coarse + f64::from(profile.sharpest(coarse, fine_step, -6..=6)) * fine_step
}

/// A robot's head within this of where one was a cloud ago is that robot,
/// for the heading sweep's hint.
const HINT_REACH_MM: f64 = 100.0;
/// Hints from a cloud further back than this (s) are not used.
const HINT_MAX_AGE_S: f64 = 0.1;
/// The hinted sweep: 3° steps either side of the hint.
const HINT_SEARCH_STEPS: i32 = 3;
/// Each robot has a full sweep once in this many clouds.
const FULL_SWEEP_EVERY: usize = 8;

/// Points as weighted cells of the bins' width about a centre: points
/// stacked on one vertical face share their floor position, so a sweep over
/// cells costs a fraction of one over points. The sweep is most of a
/// robot's detection cost, so a step is two passes: the cells' bins
/// (multiply-adds over arrays, which vectorise), then the counts, into a
/// table of `FACE_TABLE` bins that a masked index needs no bounds check on.
struct FaceProfile {
    /// Cell positions in bins from the centre, and points in each.
    xs: Vec<f32>,
    ys: Vec<f32>,
    weights: Vec<u32>,
    /// Scratch: each cell's bin along and across.
    along: Vec<u32>,
    across: Vec<u32>,
    /// The profile along, then the one across.
    bins: Box<[u32; FACE_TABLE]>,
    /// Bins either side of the centre in one profile.
    half: f32,
}

/// Room for both profiles of an object up to 2·1447 bins (5.8 m at 2 mm)
/// across; a larger one is no robot, and keeps its rough direction.
const FACE_TABLE: usize = 1 << 13;

impl FaceProfile {
    fn new(points: &[Vector2<f64>], centre: Vector2<f64>, bin_mm: f64) -> Option<FaceProfile> {
        // The nearest bin, by truncating a positive offset (`round` is a
        // library call here, and this runs for every point).
        const OFFSET: f64 = 1_048_576.5;
        let nearest = |v: f64| (v + OFFSET) as i32 - OFFSET as i32;
        let keys: Vec<(i32, i32)> = points
            .iter()
            .map(|p| {
                let d = (p - centre) / bin_mm;
                (nearest(d.x), nearest(d.y))
            })
            .collect();
        let cells = cells_of(&keys);
        let reach = cells
            .iter()
            .map(|&(x, y, _)| x.abs().max(y.abs()))
            .max()
            .unwrap_or(0);
        // Offsets lie within ±reach·√2 whatever the angle: one row of bins
        // per direction, indices kept positive.
        let half = (f64::from(reach) * std::f64::consts::SQRT_2).ceil() + 1.0;
        if 4.0 * half + 2.0 > FACE_TABLE as f64 {
            return None;
        }
        let bins: Box<[u32; FACE_TABLE]> = vec![0; FACE_TABLE]
            .into_boxed_slice()
            .try_into()
            .unwrap_or_else(|_| unreachable!("the table is FACE_TABLE long"));
        Some(FaceProfile {
            xs: cells.iter().map(|c| c.0 as f32).collect(),
            ys: cells.iter().map(|c| c.1 as f32).collect(),
            weights: cells.iter().map(|c| c.2).collect(),
            along: vec![0; cells.len()],
            across: vec![0; cells.len()],
            bins,
            half: half as f32,
        })
    }

    /// The sum of squared bin counts of the profiles along and across
    /// `theta` (rad): largest when the faces line up with the bins.
    fn sharpness(&mut self, theta: f64) -> u64 {
        let (c, s) = (theta.cos() as f32, theta.sin() as f32);
        let (half, row) = (self.half, 2.0 * self.half + 1.0);
        for (((along, across), &x), &y) in self
            .along
            .iter_mut()
            .zip(&mut self.across)
            .zip(&self.xs)
            .zip(&self.ys)
        {
            *along = nearest_of_positive(x * c + y * s + half);
            *across = nearest_of_positive(y * c - x * s + half + row);
        }
        let used = &mut self.bins[..2 * row as usize];
        used.fill(0);
        let mask = FACE_TABLE as u32 - 1;
        for ((&along, &across), &w) in self.along.iter().zip(&self.across).zip(&self.weights) {
            self.bins[(along & mask) as usize] += w;
            self.bins[(across & mask) as usize] += w;
        }
        self.bins[..2 * row as usize]
            .iter()
            .map(|&n| u64::from(n) * u64::from(n))
            .sum()
    }

    /// The `k` in `ks` whose `from + k·step` is sharpest.
    fn sharpest(&mut self, from: f64, step: f64, ks: std::ops::RangeInclusive<i32>) -> i32 {
        let start = *ks.start();
        ks.max_by_key(|&k| self.sharpness(from + f64::from(k) * step))
            .unwrap_or(start)
    }
}

/// `v` to the nearest whole number (ties to even) for 0 ≤ v < 2²³, without
/// `as`'s range checks, so the loop around it vectorises: adding 2²³ leaves
/// whole units in the low bits of the mantissa.
fn nearest_of_positive(v: f32) -> u32 {
    const TWO_POW_23: f32 = 8_388_608.0;
    (v + TWO_POW_23).to_bits() - TWO_POW_23.to_bits()
}

/// Equal keys counted, in order of (x, y). A dense count over the keys'
/// box is linear in the points (a robot's box of 2 mm bins is a few tens
/// of thousands); a sort is the fallback for a sprawling object.
fn cells_of(keys: &[(i32, i32)]) -> Vec<(i32, i32, u32)> {
    let Some((x0, x1, y0, y1)) = keys.iter().fold(None, |b, &(x, y)| {
        let (x0, x1, y0, y1) = b.unwrap_or((x, x, y, y));
        Some((x0.min(x), x1.max(x), y0.min(y), y1.max(y)))
    }) else {
        return Vec::new();
    };
    let (w, h) = ((x1 - x0) as usize + 1, (y1 - y0) as usize + 1);
    if w * h > 16 * keys.len() + (1 << 16) {
        let mut sorted = keys.to_vec();
        sorted.sort_unstable();
        let mut cells: Vec<(i32, i32, u32)> = Vec::with_capacity(sorted.len());
        for (x, y) in sorted {
            match cells.last_mut() {
                Some((lx, ly, n)) if (*lx, *ly) == (x, y) => *n += 1,
                _ => cells.push((x, y, 1)),
            }
        }
        return cells;
    }
    let mut counts = vec![0u32; w * h];
    for &(x, y) in keys {
        counts[(x - x0) as usize * h + (y - y0) as usize] += 1;
    }
    let mut cells = Vec::with_capacity(keys.len());
    for (x, column) in (x0..).zip(counts.chunks_exact(h)) {
        for (y, &n) in (y0..).zip(column) {
            if n > 0 {
                cells.push((x, y, n));
            }
        }
    }
    cells
}

/// A body lying flat (at least 1.5 times as long as it is high): for each
/// end, where the robot stood if that end is its feet (half the lying
/// height beyond it, as it tipped over its feet's edge) and its heading
/// (from there along the body).
fn lying_ends(xy: &[Vector2<f64>], top: f64) -> Option<[(Vector2<f64>, f64); 2]> {
    let along = major_axis(xy)?;
    let centre = mean(xy.iter().copied());
    let mut projections: Vec<f64> = xy.iter().map(|p| (p - centre).dot(&along)).collect();
    projections.sort_by(f64::total_cmp);
    let (lo, hi) = (
        projections[projections.len() / 50],
        projections[projections.len() - 1 - projections.len() / 50],
    );
    if hi - lo < 1.5 * top {
        return None;
    }
    let angle = |v: Vector2<f64>| v.y.atan2(v.x);
    Some([
        (centre + along * (lo - top / 2.0), angle(along)),
        (centre + along * (hi + top / 2.0), angle(-along)),
    ])
}

/// How far a marker (on top of the head) is tipped from lying flat, in
/// radians, and the floor direction its top faces: the normal of the plane
/// through its points (the direction they spread least in).
fn marker_tilt(points: &[Vector3<f32>]) -> Option<(f64, Vector2<f64>)> {
    let all: Vec<Vector3<f64>> = points.iter().map(|p| p.cast()).collect();
    let (centre, normal) = plane(&all)?;
    // Again without the points far off the plane: flying pixels keep the
    // marker's colour at depths between the head and what is behind it.
    let near: Vec<Vector3<f64>> = all
        .iter()
        .copied()
        .filter(|p| (p - centre).dot(&normal).abs() <= MARKER_PLANE_MM)
        .collect();
    let (_, mut normal) = if near.len() >= 3 && near.len() < all.len() {
        plane(&near)?
    } else {
        (centre, normal)
    };
    if normal.z < 0.0 {
        normal = -normal;
    }
    let facing = normal.xy().try_normalize(1e-9).unwrap_or_else(Vector2::x);
    Some((normal.z.clamp(-1.0, 1.0).acos(), facing))
}

/// The least-squares plane through points: centroid and unit normal.
fn plane(points: &[Vector3<f64>]) -> Option<(Vector3<f64>, Vector3<f64>)> {
    if points.len() < 3 {
        return None;
    }
    let n = points.len() as f64;
    let m = points.iter().sum::<Vector3<f64>>() / n;
    let c = points.iter().fold(Matrix3::zeros(), |acc, p| {
        let d = p - m;
        acc + d * d.transpose()
    }) / n;
    let eig = SymmetricEigen::new(c);
    let normal: Vector3<f64> = eig.eigenvectors.column(eig.eigenvalues.imin()).into_owned();
    Some((m, normal))
}

fn mean<I: Iterator<Item = Vector2<f64>>>(it: I) -> Vector2<f64> {
    let (sum, n) = it.fold((Vector2::zeros(), 0usize), |(s, n), p| (s + p, n + 1));
    if n == 0 { sum } else { sum / n as f64 }
}

fn mean_z(points: &[Vector3<f32>]) -> f32 {
    points.iter().map(|p| p.z).sum::<f32>() / points.len().max(1) as f32
}

fn covariance(points: &[Vector2<f64>]) -> Option<Matrix2<f64>> {
    if points.len() < 3 {
        return None;
    }
    let m = mean(points.iter().copied());
    let c = points.iter().fold(Matrix2::zeros(), |acc, p| {
        acc + (p - m) * (p - m).transpose()
    });
    Some(c / points.len() as f64)
}

/// The unit direction along which points spread most.
fn major_axis(points: &[Vector2<f64>]) -> Option<Vector2<f64>> {
    let eig = SymmetricEigen::new(covariance(points)?);
    let i = eig.eigenvalues.imax();
    Some(eig.eigenvectors.column(i).into_owned().normalize())
}

/// The z below which `fraction` of the points lie.
fn percentile_z(points: &[Point], fraction: f64) -> f32 {
    let mut zs: Vec<f32> = points.iter().map(|p| p.p.z).collect();
    let k = ((zs.len() as f64 - 1.0) * fraction) as usize;
    let (_, z, _) = zs.select_nth_unstable_by(k, f32::total_cmp);
    *z
}

/// One camera's sight of a ball: its points and the sphere fitted to them.
struct BallSight {
    points: Vec<Vector3<f64>>,
    centre: Vector3<f64>,
}

/// Groups one camera's ball-coloured points (touching floor cells of half
/// a radius) and fits each group with a sphere of the ball's radius.
fn ball_sights(points: &[Point], radius_mm: f64) -> Vec<BallSight> {
    let positions: Vec<Vector3<f32>> = points.iter().map(|p| p.p).collect();
    clusters(&positions, (radius_mm / 2.0) as f32)
        .into_iter()
        .filter(|m| m.len() >= 4)
        .filter_map(|members| {
            let m: Vec<Vector3<f64>> = members.iter().map(|&i| positions[i].cast()).collect();
            let centre = ball_fit(&m, radius_mm)?;
            Some(BallSight { points: m, centre })
        })
        .collect()
}

/// The sphere fitted to points, if they are ball-sized: an orange shirt or
/// box fits a ball's sphere badly, most of its points far off the surface.
fn ball_fit(points: &[Vector3<f64>], radius_mm: f64) -> Option<Vector3<f64>> {
    let centre = fit_sphere(points, radius_mm)?;
    let far = points
        .iter()
        .filter(|p| ((*p - centre).norm() - radius_mm).abs() > 0.5 * radius_mm)
        .count();
    (far * 2 <= points.len()).then_some(centre)
}

/// One ball per group of sights within two diameters of each other, fitted
/// again to all their points together (several sides of a ball fix its
/// centre better than any one).
fn join_balls(sights: Vec<BallSight>, radius_mm: f64) -> Vec<BallDetection> {
    let mut groups: Vec<BallSight> = Vec::new();
    for sight in sights {
        match groups
            .iter_mut()
            .find(|g| (g.centre - sight.centre).norm() < 4.0 * radius_mm)
        {
            Some(g) => g.points.extend(sight.points),
            None => groups.push(sight),
        }
    }
    groups
        .into_iter()
        .map(|g| {
            let centre = ball_fit(&g.points, radius_mm).unwrap_or(g.centre);
            BallDetection {
                centre_mm: Point3::from(centre),
                confidence: (g.points.len() as f64 / 30.0).min(1.0),
                points: g.points.len(),
            }
        })
        .collect()
}

/// The centre of the sphere of radius `r` nearest (least squares of the
/// distance to its surface) to points on part of it, by Gauss–Newton from
/// below their centroid: cameras see a ball's upper half.
fn fit_sphere(points: &[Vector3<f64>], r: f64) -> Option<Vector3<f64>> {
    let n = points.len() as f64;
    let mut c = points.iter().sum::<Vector3<f64>>() / n - Vector3::z() * (r / 2.0);
    for _ in 0..10 {
        let mut jtj = Matrix3::zeros();
        let mut jtr = Vector3::zeros();
        for p in points {
            let d = p - c;
            let len = d.norm();
            if len < 1e-6 {
                continue;
            }
            let j = -d / len;
            jtj += j * j.transpose();
            jtr += j * (len - r);
        }
        let step = jtj.try_inverse()? * jtr;
        c -= step;
        if step.norm() < 0.01 {
            break;
        }
    }
    c.iter().all(|v| v.is_finite()).then_some(c)
}

/// The goal frames (posts and crossbar), which stand still and are not
/// robots: points within a post's width of them are ignored.
struct GoalFrames {
    post_x: f32,
    post_y: f32,
    height: f32,
    reach: f32,
}

impl GoalFrames {
    fn new(c: &VisionConfig) -> GoalFrames {
        let f = &c.field;
        GoalFrames {
            post_x: (f.length_mm / 2.0 + f.goal_post_mm / 2.0) as f32,
            post_y: ((f.goal_width_mm + f.goal_post_mm) / 2.0) as f32,
            height: (f.goal_height_mm - f.goal_post_mm / 2.0) as f32,
            reach: f.goal_post_mm as f32,
        }
    }

    fn contains(&self, p: &Vector3<f32>) -> bool {
        let dx = (p.x.abs() - self.post_x).abs();
        if dx > self.reach || p.z > self.height + self.reach {
            return false;
        }
        let post = (p.y.abs() - self.post_y).abs() <= self.reach;
        let bar = p.y.abs() <= self.post_y + self.reach && (p.z - self.height).abs() <= self.reach;
        post || bar
    }
}

fn classify(rgb: [u8; 3], c: &VisionConfig) -> ColourClass {
    let (h, s, v) = hsv(rgb[0], rgb[1], rgb[2]);
    if s < 0.45 || v < 0.2 {
        return ColourClass::Other;
    }
    let tol = c.hue_tolerance_deg as f32;
    let near = |colour: Colour| hue_distance(h, colour.hsv().0) <= tol;
    if near(c.ball_colour) {
        ColourClass::Ball
    } else if near(c.yellow_colour) {
        ColourClass::Yellow
    } else if near(c.blue_colour) {
        ColourClass::Blue
    } else if near(c.chest_colour) {
        ColourClass::Chest
    } else {
        ColourClass::Other
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wire(p: [f64; 3], c: Colour) -> WirePoint {
        WirePoint::from_mm_f32(p[0] as f32, p[1] as f32, p[2] as f32, [c.r, c.g, c.b])
    }

    /// Points on a sphere's upper half, as cameras above see a ball.
    fn ball_points(centre: [f64; 3], r: f64, c: Colour) -> Vec<WirePoint> {
        let mut out = Vec::new();
        for i in 0..12 {
            for j in 1..6 {
                let (a, e) = (f64::from(i) * 0.52, f64::from(j) * 0.25);
                out.push(wire(
                    [
                        centre[0] + r * e.cos() * a.cos(),
                        centre[1] + r * e.cos() * a.sin(),
                        centre[2] + r * e.sin(),
                    ],
                    c,
                ));
            }
        }
        out
    }

    #[test]
    fn colours_are_classed_by_hue_whatever_their_brightness() {
        let c = VisionConfig::default();
        let p = Perception::new(c.clone());
        let dim = |k: Colour| WirePoint::from_mm_f32(0.0, 0.0, 0.0, [k.r / 2, k.g / 2, k.b / 2]);
        assert_eq!(p.class_of(dim(c.ball_colour).rgb555), ColourClass::Ball);
        assert_eq!(p.class_of(dim(c.yellow_colour).rgb555), ColourClass::Yellow);
        assert_eq!(p.class_of(dim(c.blue_colour).rgb555), ColourClass::Blue);
        assert_eq!(p.class_of(dim(c.chest_colour).rgb555), ColourClass::Chest);
        let grey = WirePoint::from_mm_f32(0.0, 0.0, 0.0, [150, 150, 160]);
        assert_eq!(p.class_of(grey.rgb555), ColourClass::Other);
    }

    #[test]
    fn a_ball_in_the_air_is_fitted_with_its_height() {
        let c = VisionConfig::default();
        let mut p = Perception::new(c.clone());
        let points = ball_points([400.0, -300.0, 250.0], 35.0, c.ball_colour);
        let d = p.detect(&points);
        assert_eq!(d.balls.len(), 1);
        let e = d.balls[0].centre_mm - Point3::new(400.0, -300.0, 250.0);
        assert!(e.norm() < 2.0, "{e:?}");
    }

    #[test]
    fn an_orange_thing_larger_than_a_ball_is_not_one() {
        let c = VisionConfig::default();
        let mut p = Perception::new(c.clone());
        // The top of an orange box, 200 mm square, 300 mm up.
        let mut points = Vec::new();
        for i in 0..40 {
            for j in 0..40 {
                let (x, y) = (f64::from(i) * 5.0, f64::from(j) * 5.0);
                points.push(wire([x, y, 300.0], c.ball_colour));
            }
        }
        assert!(p.detect(&points).balls.is_empty());
    }

    #[test]
    fn two_balls_apart_are_two_detections() {
        let c = VisionConfig::default();
        let mut p = Perception::new(c.clone());
        let mut points = ball_points([0.0, 0.0, 35.0], 35.0, c.ball_colour);
        points.extend(ball_points([1000.0, 0.0, 35.0], 35.0, c.ball_colour));
        assert_eq!(p.detect(&points).balls.len(), 2);
    }

    /// A box of points: a body with a flat marker on top.
    fn column(at: [f64; 2], height: f64, marker: Colour, c: &VisionConfig) -> Vec<WirePoint> {
        let mut out = Vec::new();
        let body = Colour::new(45, 45, 50);
        for i in -4..=4 {
            for j in -2..=2 {
                for k in 1..(height / 20.0) as i32 {
                    let (x, y) = (at[0] + f64::from(j) * 15.0, at[1] + f64::from(i) * 15.0);
                    let z = f64::from(k) * 20.0;
                    out.push(wire([x, y, z], body));
                }
                let (x, y) = (at[0] + f64::from(j) * 10.0, at[1] + f64::from(i) * 5.0);
                out.push(wire([x, y, height], marker));
            }
        }
        // The chest mark on the +x face.
        for k in 0..4 {
            out.push(wire(
                [at[0] + 35.0, at[1], height * 0.6 + f64::from(k) * 5.0],
                c.chest_colour,
            ));
        }
        out
    }

    #[test]
    fn touching_robots_are_split_by_their_markers() {
        let c = VisionConfig::default();
        let mut p = Perception::new(c.clone());
        let mut points = column([0.0, 0.0], 300.0, c.yellow_colour, &c);
        points.extend(column([0.0, 140.0], 300.0, c.blue_colour, &c));
        let mut d = p.detect(&points);
        d.robots.sort_by_key(|r| r.team);
        assert_eq!(d.robots.len(), 2, "{d:?}");
        assert_eq!(d.robots[0].team, Some(Team::Yellow));
        assert_eq!(d.robots[1].team, Some(Team::Blue));
        assert!((d.robots[0].position_mm - Vector2::new(0.0, 0.0)).norm() < 5.0);
        assert!((d.robots[1].position_mm - Vector2::new(0.0, 140.0)).norm() < 5.0);
        for r in &d.robots {
            assert_eq!(r.posture, Posture::Standing);
            assert!(r.heading_sure && r.heading_rad.abs() < 0.05, "{r:?}");
            assert!((r.height_mm - 300.0).abs() < 1.0);
        }
    }

    #[test]
    fn a_person_at_the_field_edge_is_not_a_robot() {
        let c = VisionConfig::default();
        let mut p = Perception::new(c.clone());
        let points = column([2300.0, 1600.0], 1200.0, c.blue_colour, &c);
        let d = p.detect(&points);
        assert!(d.robots.is_empty());
        assert_eq!(d.rejected_tall, 1);
    }

    #[test]
    fn goal_frames_are_ignored() {
        let c = VisionConfig::default();
        let mut p = Perception::new(c.clone());
        let g = GoalFrames::new(&c);
        let white = Colour::new(235, 235, 235);
        let mut points = Vec::new();
        for k in 1..30 {
            let z = f64::from(k) * 20.0;
            points.push(wire([f64::from(g.post_x), f64::from(g.post_y), z], white));
            points.push(wire(
                [f64::from(g.post_x) - 15.0, f64::from(g.post_y), z],
                white,
            ));
        }
        assert_eq!(p.detect(&points), Detections::default());
    }
    #[test]
    fn nearest_of_positive_rounds() {
        for i in 0..200_000u32 {
            let v = i as f32 * 0.013;
            assert_eq!(nearest_of_positive(v), v.round_ties_even() as u32, "{v}");
        }
        assert_eq!(nearest_of_positive(7.0), 7);
        assert_eq!(nearest_of_positive(6.5), 6);
        assert_eq!(nearest_of_positive(3_999_999.7), 4_000_000);
    }

    /// The outline of a box `w` × `d` mm turned by `angle` (rad), as the
    /// faces of a standing robot's body are seen from above.
    fn box_outline(w: f64, d: f64, angle: f64) -> Vec<Vector2<f64>> {
        let (c, s) = (angle.cos(), angle.sin());
        let mut out = Vec::new();
        for k in 0..200 {
            let t = f64::from(k) / 200.0;
            for (x, y) in [
                (w * (t - 0.5), d / 2.0),
                (w * (t - 0.5), -d / 2.0),
                (w / 2.0, d * (t - 0.5)),
                (-w / 2.0, d * (t - 0.5)),
            ] {
                out.push(Vector2::new(c * x - s * y + 700.0, s * x + c * y - 300.0));
            }
        }
        out
    }

    #[test]
    fn the_faces_are_found_with_or_without_a_hint() {
        let angle = 0.3;
        let outline = box_outline(180.0, 90.0, angle);
        let full = align_to_faces(&outline, 0.1, FACE_SEARCH_RAD, None);
        let hinted = align_to_faces(&outline, 0.1, FACE_SEARCH_RAD, Some(angle - 0.05));
        for found in [full, hinted] {
            assert!((found - angle).abs() < 0.5f64.to_radians(), "{found}");
        }
        // A hint from a robot that has turned since (20° off) is left for
        // the full sweep, which finds the faces all the same.
        let stale = align_to_faces(&outline, 0.1, FACE_SEARCH_RAD, Some(angle - 0.35));
        assert!((stale - angle).abs() < 0.5f64.to_radians(), "{stale}");
    }

    #[test]
    fn each_robot_takes_its_turn_at_a_full_sweep() {
        let mut p = Perception::new(VisionConfig::default());
        p.previous_faces = vec![
            (Vector2::new(0.0, 0.0), 0.2),
            (Vector2::new(900.0, 0.0), 1.0),
        ];
        let head = Vector2::new(30.0f32, -20.0);
        let hints: Vec<Option<f64>> = (0..FULL_SWEEP_EVERY)
            .map(|k| {
                p.clouds = k;
                p.faces_hint(head)
            })
            .collect();
        assert_eq!(hints.iter().filter(|h| h.is_none()).count(), 1);
        assert!(hints.iter().flatten().all(|&h| h == 0.2));
        // No robot was near: no hint.
        p.clouds = 1;
        assert_eq!(p.faces_hint(Vector2::new(400.0, 400.0)), None);
    }
}
