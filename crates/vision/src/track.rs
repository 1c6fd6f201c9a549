//! Following robots and balls from one merged cloud to the next.
//!
//! Each track is an alpha–beta filter (position and velocity) fed by the
//! nearest detection within a gate; a track not seen coasts on its velocity
//! for [`COAST_S`] and is then dropped. Robot tracks take the team of their
//! first marker and keep it when the marker is hidden, pick the heading's
//! side when the chest mark is not seen, and get the smallest robot number
//! of their team not in use (see `docs/VISION.md` for how numbers are
//! given).

use nalgebra::{Point3, Vector2, Vector3};

use crate::config::RobotNumber;
use crate::detect::{BallDetection, Detections, Posture, RobotDetection, Team};

/// A track starting this close to a listed start spot takes its number.
pub const NUMBER_REACH_MM: f64 = 500.0;

/// How long a track lives on its prediction without a detection.
pub const COAST_S: f64 = 1.0;
/// Robots walk well under 1.5 m/s; a detection further than this from a
/// track's prediction (plus the distance it could walk) is not it.
const ROBOT_GATE_MM: f64 = 150.0;
const ROBOT_SPEED_MM_S: f64 = 1500.0;
const BALL_GATE_MM: f64 = 150.0;
const BALL_SPEED_MM_S: f64 = 8000.0;
/// Standard gravity: a ball in the air falls.
const GRAVITY_MM_S2: f64 = 9806.65;
/// A ball's centre this far above its radius is in the air (the fit's
/// height error is a few mm)...
const BALL_AIRBORNE_MM: f64 = 15.0;
/// ...or it is, whatever its height, when it rises or falls this fast (the
/// frame it is kicked up or lands).
const BALL_RISING_MM_S: f64 = 300.0;
const DEFAULT_BALL_RADIUS_MM: f64 = 35.0;
/// Faster than this, a robot's track's velocity says which way it faces.
const WALKING_MM_S: f64 = 80.0;
/// Filter gains: detections are precise (millimetres), so the position
/// follows them closely and the velocity is smoothed.
const ALPHA: f64 = 0.85;
const BETA: f64 = 0.3;
/// The heading's filter gains (see [`RobotTrack::follow_heading`]).
const HEADING_ALPHA: f64 = 0.4;
const HEADING_BETA: f64 = 0.08;
/// The update rate the heading gains are for (the cameras').
const HEADING_RATE_HZ: f64 = 30.0;
/// A heading this far from the predicted one is a new start, not noise.
const HEADING_JUMP_RAD: f64 = 0.5;

/// A robot being followed.
#[derive(Clone, Debug, PartialEq)]
pub struct RobotTrack {
    pub robot_id: u32,
    pub team: Team,
    pub position_mm: Vector2<f64>,
    pub velocity_mm_s: Vector2<f64>,
    pub heading_rad: f64,
    pub angular_velocity_rad_s: f64,
    pub height_mm: f64,
    pub posture: Posture,
    pub last_seen_s: f64,
    /// Detections that fed it.
    pub seen: u64,
}

/// A ball being followed.
#[derive(Clone, Debug, PartialEq)]
pub struct BallTrack {
    pub track_id: u32,
    pub centre_mm: Point3<f64>,
    pub velocity_mm_s: Vector3<f64>,
    pub last_seen_s: f64,
    pub seen: u64,
}

impl RobotTrack {
    /// Feeds a detection's heading to the track's alpha–beta filter on the
    /// angle, and gives the detection the filtered heading: a standing
    /// robot's faces give its heading to a few degrees a frame, and it
    /// turns smoothly, so the filter halves the error without lag at a
    /// steady turn. A jump (a fall, getting up, a flip) starts it afresh.
    fn follow_heading(&mut self, det: &mut RobotDetection, dt: f64) {
        let predicted = wrap(self.heading_rad + self.angular_velocity_rad_s * dt);
        let turn = angle_between(det.heading_rad, predicted);
        let steady = dt > 0.0
            && turn.abs() <= HEADING_JUMP_RAD
            && !det.posture.is_fallen()
            && !self.posture.is_fallen();
        if steady {
            // The gains are per frame at 30 Hz; updates further apart
            // trust the detection more, as the prediction has had longer
            // to drift.
            let frames = dt * HEADING_RATE_HZ;
            let alpha = 1.0 - (1.0 - HEADING_ALPHA).powf(frames);
            let beta = HEADING_BETA * frames.min(1.0);
            self.heading_rad = wrap(predicted + alpha * turn);
            self.angular_velocity_rad_s += beta * turn / dt;
            det.heading_rad = self.heading_rad;
        } else {
            self.heading_rad = det.heading_rad;
            self.angular_velocity_rad_s = 0.0;
        }
    }

    /// 1 when seen in the latest cloud, falling to 0 over the coasting time.
    pub fn visibility(&self, now_s: f64) -> f64 {
        (1.0 - (now_s - self.last_seen_s) / COAST_S).clamp(0.0, 1.0)
    }
}

impl BallTrack {
    pub fn visibility(&self, now_s: f64) -> f64 {
        (1.0 - (now_s - self.last_seen_s) / COAST_S).clamp(0.0, 1.0)
    }
}

/// The tracks of one match.
#[derive(Debug)]
pub struct Tracker {
    robots: Vec<RobotTrack>,
    balls: Vec<BallTrack>,
    last_s: Option<f64>,
    next_ball: u32,
    robots_per_team: usize,
    numbers: Vec<RobotNumber>,
    ball_radius_mm: f64,
}

/// Where a ball at `centre_mm` moving at `velocity_mm_s` is `dt_s` later,
/// and how fast: in the air it falls (a kicked ball's height changes by
/// centimetres a frame, and a straight-line prediction lags it), on the
/// floor (its centre within a few mm of `radius_mm`) it rolls straight; it
/// never goes through the floor.
pub fn ball_flight(
    centre_mm: Point3<f64>,
    velocity_mm_s: Vector3<f64>,
    dt_s: f64,
    radius_mm: f64,
) -> (Point3<f64>, Vector3<f64>) {
    let airborne =
        centre_mm.z > radius_mm + BALL_AIRBORNE_MM || velocity_mm_s.z.abs() > BALL_RISING_MM_S;
    let fall = if airborne { GRAVITY_MM_S2 } else { 0.0 };
    let mut centre = centre_mm + velocity_mm_s * dt_s;
    centre.z -= 0.5 * fall * dt_s * dt_s;
    let mut velocity = velocity_mm_s;
    velocity.z -= fall * dt_s;
    if centre.z < radius_mm {
        centre.z = radius_mm;
        velocity.z = velocity.z.max(0.0);
    }
    (centre, velocity)
}

impl Default for Tracker {
    fn default() -> Tracker {
        Tracker::new(3)
    }
}

impl Tracker {
    /// A team has at most `robots_per_team` robots on the field: a
    /// detection beyond that takes over a track not seen in this cloud (the
    /// robot came back elsewhere) or is not followed.
    pub fn new(robots_per_team: usize) -> Tracker {
        Tracker {
            robots: Vec::new(),
            balls: Vec::new(),
            last_s: None,
            next_ball: 0,
            robots_per_team,
            numbers: Vec::new(),
            ball_radius_mm: DEFAULT_BALL_RADIUS_MM,
        }
    }

    /// The ball's radius, the height of its centre when on the floor
    /// (default: SSL Humanoid's 70 mm ball).
    pub fn with_ball_radius(mut self, radius_mm: f64) -> Tracker {
        self.ball_radius_mm = radius_mm;
        self
    }

    /// The instant the tracks are at (the last update's), if any.
    pub fn time_s(&self) -> Option<f64> {
        self.last_s
    }

    pub fn ball_radius_mm(&self) -> f64 {
        self.ball_radius_mm
    }

    /// Numbers by start spot: a track that starts within
    /// [`NUMBER_REACH_MM`] of a listed spot of its team takes that number
    /// (the nearest free one); any other takes the smallest number its team
    /// neither uses nor lists.
    pub fn with_numbers(mut self, numbers: Vec<RobotNumber>) -> Tracker {
        self.numbers = numbers;
        self
    }

    fn number_for(&self, team: Team, at: Vector2<f64>) -> u32 {
        let used = |id: u32| {
            self.robots
                .iter()
                .any(|t| t.team == team && t.robot_id == id)
        };
        let listed = self
            .numbers
            .iter()
            .filter(|n| n.team == team && !used(n.robot_id))
            .map(|n| (n.robot_id, (n.start_mm - at).norm()))
            .filter(|(_, d)| *d <= NUMBER_REACH_MM)
            .min_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((id, _)) = listed {
            return id;
        }
        let is_listed = |id: u32| {
            self.numbers
                .iter()
                .any(|n| n.team == team && n.robot_id == id)
        };
        (0..16)
            .find(|&id| !used(id) && !is_listed(id))
            .or_else(|| (0..).find(|&id| !used(id)))
            .unwrap_or(0)
    }

    pub fn robots(&self) -> &[RobotTrack] {
        &self.robots
    }

    pub fn balls(&self) -> &[BallTrack] {
        &self.balls
    }

    /// Feeds the detections of the cloud captured at `time_s`. Returns,
    /// per robot detection, the track it fed (an index into
    /// [`Tracker::robots`] after the call), and changes each detection's
    /// team and heading side to its track's where the detection did not
    /// see them.
    pub fn update(&mut self, time_s: f64, detections: &mut Detections) -> Vec<Option<usize>> {
        let dt = self.last_s.map_or(0.0, |t| (time_s - t).max(0.0));
        self.last_s = Some(time_s);
        let assigned = self.update_robots(time_s, dt, &mut detections.robots);
        self.update_balls(time_s, dt, &detections.balls);
        self.robots.retain(|t| time_s - t.last_seen_s <= COAST_S);
        self.balls.retain(|t| time_s - t.last_seen_s <= COAST_S);
        // Indices into the retained list: every fed track was seen now.
        assigned
            .into_iter()
            .map(|a| {
                a.and_then(|id| {
                    self.robots
                        .iter()
                        .position(|t| t.robot_id == id.0 && t.team == id.1)
                })
            })
            .collect()
    }

    fn update_robots(
        &mut self,
        now_s: f64,
        dt: f64,
        detections: &mut [RobotDetection],
    ) -> Vec<Option<(u32, Team)>> {
        let predicted: Vec<Vector2<f64>> = self
            .robots
            .iter()
            .map(|t| t.position_mm + t.velocity_mm_s * dt)
            .collect();
        let gate = ROBOT_GATE_MM + ROBOT_SPEED_MM_S * dt;
        let (track_of, mut taken) = nearest_pairs(detections.len(), self.robots.len(), |d, t| {
            let (det, track) = (&detections[d], &self.robots[t]);
            if det.team.is_some_and(|team| team != track.team) {
                return None;
            }
            // Without a marker only a track's own neighbourhood: other
            // things (furniture, flying pixels) must not take it over.
            let gate = if det.team.is_some() {
                gate
            } else {
                ROBOT_GATE_MM
            };
            let distance = candidates(det)
                .map(|(p, _)| (p - predicted[t]).norm())
                .fold(f64::INFINITY, f64::min);
            (distance <= gate).then_some(distance)
        });
        let mut fed = vec![None; detections.len()];
        for (d, det) in detections.iter_mut().enumerate() {
            match track_of[d] {
                Some(t) => {
                    let track = &mut self.robots[t];
                    det.team = Some(track.team);
                    // A lying body without its marker: the end whose feet
                    // stand where the track stood.
                    if det.ends.is_some()
                        && let Some((p, h)) = candidates(det).min_by(|a, b| {
                            (a.0 - predicted[t])
                                .norm()
                                .total_cmp(&(b.0 - predicted[t]).norm())
                        })
                    {
                        det.position_mm = p;
                        det.heading_rad = h;
                        det.heading_sure = true;
                    }
                    if !det.heading_sure {
                        // Robots walk forwards: a walking track's velocity
                        // tells front from back; a standing one keeps its
                        // side.
                        let speed = track.velocity_mm_s.norm();
                        let reference = if speed > WALKING_MM_S {
                            track.velocity_mm_s.y.atan2(track.velocity_mm_s.x)
                        } else {
                            track.heading_rad
                        };
                        if angle_between(det.heading_rad, reference).abs()
                            > std::f64::consts::FRAC_PI_2
                        {
                            det.heading_rad = wrap(det.heading_rad + std::f64::consts::PI);
                        }
                    }
                    let residual = det.position_mm - predicted[t];
                    track.position_mm = predicted[t] + residual * ALPHA;
                    if dt > 0.0 {
                        track.velocity_mm_s += residual * (BETA / dt);
                    }
                    track.follow_heading(det, dt);
                    track.height_mm = det.height_mm;
                    track.posture = det.posture;
                    track.last_seen_s = now_s;
                    track.seen += 1;
                    fed[d] = Some((track.robot_id, track.team));
                }
                None => {
                    let Some(team) = det.team else { continue };
                    let of_team = self.robots.iter().filter(|t| t.team == team).count();
                    if of_team >= self.robots_per_team {
                        // The team is complete: the robot reappeared where
                        // none of its tracks expected it, or this is not a
                        // robot. Take over the nearest unseen track, if any.
                        let free = (0..taken.len())
                            .filter(|&t| !taken[t] && self.robots[t].team == team)
                            .min_by(|&a, &b| {
                                let da = (det.position_mm - predicted[a]).norm();
                                let db = (det.position_mm - predicted[b]).norm();
                                da.total_cmp(&db)
                            });
                        if let Some(t) = free {
                            taken[t] = true;
                            let track = &mut self.robots[t];
                            track.position_mm = det.position_mm;
                            track.velocity_mm_s = Vector2::zeros();
                            track.heading_rad = det.heading_rad;
                            track.height_mm = det.height_mm;
                            track.posture = det.posture;
                            track.last_seen_s = now_s;
                            track.seen += 1;
                            fed[d] = Some((track.robot_id, track.team));
                        }
                        continue;
                    }
                    let robot_id = self.number_for(team, det.position_mm);
                    self.robots.push(RobotTrack {
                        robot_id,
                        team,
                        position_mm: det.position_mm,
                        velocity_mm_s: Vector2::zeros(),
                        heading_rad: det.heading_rad,
                        angular_velocity_rad_s: 0.0,
                        height_mm: det.height_mm,
                        posture: det.posture,
                        last_seen_s: now_s,
                        seen: 1,
                    });
                    fed[d] = Some((robot_id, team));
                }
            }
        }
        // Tracks not seen coast on their velocity.
        for (t, track) in self.robots.iter_mut().enumerate() {
            if !taken.get(t).copied().unwrap_or(true) {
                track.position_mm = predicted[t];
            }
        }
        fed
    }

    fn update_balls(&mut self, now_s: f64, dt: f64, detections: &[BallDetection]) {
        let radius = self.ball_radius_mm;
        let predicted: Vec<(Point3<f64>, Vector3<f64>)> = self
            .balls
            .iter()
            .map(|t| ball_flight(t.centre_mm, t.velocity_mm_s, dt, radius))
            .collect();
        let gate = BALL_GATE_MM + BALL_SPEED_MM_S * dt;
        let (track_of, taken) = nearest_pairs(detections.len(), self.balls.len(), |d, t| {
            let distance = (detections[d].centre_mm - predicted[t].0).norm();
            (distance <= gate).then_some(distance)
        });
        let used: Vec<bool> = track_of.iter().map(Option::is_some).collect();
        for (d, t) in track_of.iter().enumerate() {
            let Some(t) = *t else { continue };
            let track = &mut self.balls[t];
            let (centre, velocity) = predicted[t];
            let residual = detections[d].centre_mm - centre;
            track.centre_mm = centre + residual * ALPHA;
            track.velocity_mm_s = velocity;
            if dt > 0.0 {
                track.velocity_mm_s += residual * (BETA / dt);
            }
            track.last_seen_s = now_s;
            track.seen += 1;
        }
        for (t, track) in self.balls.iter_mut().enumerate() {
            if !taken[t] {
                (track.centre_mm, track.velocity_mm_s) = predicted[t];
            }
        }
        for (d, det) in detections.iter().enumerate() {
            if !used[d] {
                self.balls.push(BallTrack {
                    track_id: self.next_ball,
                    centre_mm: det.centre_mm,
                    velocity_mm_s: Vector3::zeros(),
                    last_seen_s: now_s,
                    seen: 1,
                });
                self.next_ball += 1;
            }
        }
    }
}

/// Where a detection may be: its position, or either end's of a lying body
/// without a marker.
fn candidates(det: &RobotDetection) -> impl Iterator<Item = (Vector2<f64>, f64)> + '_ {
    let lying = det.ends.is_some();
    std::iter::once((det.position_mm, det.heading_rad))
        .filter(move |_| !lying)
        .chain(det.ends.into_iter().flatten())
}

/// Pairs detections with tracks, nearest first, each used once, where
/// `distance(d, t)` allows it. Returns each detection's track and which
/// tracks were taken.
fn nearest_pairs(
    detections: usize,
    tracks: usize,
    distance: impl Fn(usize, usize) -> Option<f64>,
) -> (Vec<Option<usize>>, Vec<bool>) {
    let mut pairs = Vec::new();
    for d in 0..detections {
        for t in 0..tracks {
            if let Some(e) = distance(d, t) {
                pairs.push((e, d, t));
            }
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut track_of = vec![None; detections];
    let mut taken = vec![false; tracks];
    for (_, d, t) in pairs {
        if track_of[d].is_none() && !taken[t] {
            track_of[d] = Some(t);
            taken[t] = true;
        }
    }
    (track_of, taken)
}

/// `a − b` in (−π, π].
pub fn angle_between(a: f64, b: f64) -> f64 {
    wrap(a - b)
}

/// An angle in (−π, π].
pub fn wrap(a: f64) -> f64 {
    let w = a.rem_euclid(std::f64::consts::TAU);
    if w > std::f64::consts::PI {
        w - std::f64::consts::TAU
    } else {
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn robot(x: f64, y: f64, team: Option<Team>) -> RobotDetection {
        RobotDetection {
            team,
            position_mm: Vector2::new(x, y),
            heading_rad: 0.0,
            heading_sure: true,
            height_mm: 300.0,
            posture: Posture::Standing,
            confidence: 1.0,
            points: 200,
            ends: None,
        }
    }

    /// The robot number of each detection's track.
    fn numbers(tracker: &Tracker, fed: &[Option<usize>]) -> Vec<u32> {
        fed.iter()
            .map(|f| tracker.robots()[f.unwrap()].robot_id)
            .collect()
    }

    fn frame(robots: Vec<RobotDetection>) -> Detections {
        Detections {
            robots,
            ..Detections::default()
        }
    }

    #[test]
    fn ids_stay_with_robots_and_velocity_is_measured() {
        let mut tracker = Tracker::default();
        for k in 0..30 {
            let t = f64::from(k) / 30.0;
            // Yellow walks +x at 300 mm/s; blue stands.
            let mut d = frame(vec![
                robot(1000.0, 0.0, Some(Team::Blue)),
                robot(300.0 * t, 0.0, Some(Team::Yellow)),
            ]);
            let fed = tracker.update(t, &mut d);
            assert!(fed.iter().all(Option::is_some));
        }
        let yellow = tracker
            .robots()
            .iter()
            .find(|t| t.team == Team::Yellow)
            .unwrap();
        assert_eq!(yellow.robot_id, 0);
        assert!((yellow.velocity_mm_s.x - 300.0).abs() < 15.0, "{yellow:?}");
        assert_eq!(tracker.robots().len(), 2);
    }

    #[test]
    fn a_hidden_marker_keeps_the_team_and_a_short_occlusion_the_id() {
        let mut tracker = Tracker::default();
        let mut d = frame(vec![
            robot(0.0, 0.0, Some(Team::Blue)),
            robot(500.0, 0.0, Some(Team::Blue)),
        ]);
        tracker.update(0.0, &mut d);
        let mut unknown = frame(vec![robot(505.0, 0.0, None)]);
        tracker.update(1.0 / 30.0, &mut unknown);
        assert_eq!(unknown.robots[0].team, Some(Team::Blue));
        // Unseen for half a second: still the same robot numbers.
        let mut back = frame(vec![
            robot(2.0, 0.0, Some(Team::Blue)),
            robot(505.0, 0.0, Some(Team::Blue)),
        ]);
        let fed = tracker.update(0.5, &mut back);
        let ids = numbers(&tracker, &fed);
        assert_eq!(ids, [0, 1]);
    }

    #[test]
    fn an_unsure_heading_takes_the_tracks_side() {
        let mut tracker = Tracker::default();
        let mut d = frame(vec![robot(0.0, 0.0, Some(Team::Yellow))]);
        d.robots[0].heading_rad = 0.1;
        tracker.update(0.0, &mut d);
        let mut flipped = frame(vec![robot(0.0, 0.0, Some(Team::Yellow))]);
        flipped.robots[0].heading_rad = 0.1 - std::f64::consts::PI;
        flipped.robots[0].heading_sure = false;
        tracker.update(1.0 / 30.0, &mut flipped);
        assert!((flipped.robots[0].heading_rad - 0.1).abs() < 1e-9);
    }

    #[test]
    fn a_complete_team_gets_no_fourth_track() {
        let mut tracker = Tracker::new(3);
        let mut d = frame(
            (0..4)
                .map(|k| robot(f64::from(k) * 500.0, 0.0, Some(Team::Blue)))
                .collect(),
        );
        let fed = tracker.update(0.0, &mut d);
        assert_eq!(fed.iter().filter(|f| f.is_some()).count(), 3);
        assert_eq!(tracker.robots().len(), 3);
        // Robot 2 unseen, a blue robot far from every track: it is robot 2
        // come back (its number kept).
        let mut back = frame(vec![
            robot(0.0, 0.0, Some(Team::Blue)),
            robot(500.0, 0.0, Some(Team::Blue)),
            robot(-900.0, 800.0, Some(Team::Blue)),
        ]);
        let fed = tracker.update(1.0 / 30.0, &mut back);
        let ids = numbers(&tracker, &fed);
        assert_eq!(ids, [0, 1, 2]);
    }

    #[test]
    fn a_robot_starting_on_a_listed_spot_gets_its_number() {
        let spot = |id, x| RobotNumber {
            team: Team::Yellow,
            robot_id: id,
            start_mm: Vector2::new(x, 0.0),
        };
        let mut tracker = Tracker::new(3).with_numbers(vec![spot(7, -1000.0), spot(3, 1000.0)]);
        let mut d = frame(vec![
            robot(980.0, 30.0, Some(Team::Yellow)),
            robot(-1020.0, 0.0, Some(Team::Yellow)),
            robot(0.0, 900.0, Some(Team::Yellow)),
        ]);
        let fed = tracker.update(0.0, &mut d);
        let ids = numbers(&tracker, &fed);
        // The third stands on no listed spot: the smallest unlisted number.
        assert_eq!(ids, [3, 7, 0]);
    }

    #[test]
    fn tracks_end_after_coasting() {
        let mut tracker = Tracker::default();
        tracker.update(0.0, &mut frame(vec![robot(0.0, 0.0, Some(Team::Yellow))]));
        tracker.update(COAST_S + 0.1, &mut frame(Vec::new()));
        assert!(tracker.robots().is_empty());
    }

    #[test]
    fn a_ball_in_the_air_falls_and_one_on_the_floor_rolls() {
        let still = Vector3::zeros();
        let (c, v) = ball_flight(Point3::new(0.0, 0.0, 500.0), still, 0.1, 35.0);
        // ½ g t² = 49 mm after 0.1 s; 981 mm/s down.
        assert!(
            (c.z - (500.0 - 0.5 * GRAVITY_MM_S2 * 0.01)).abs() < 1e-9,
            "{c}"
        );
        assert!((v.z + GRAVITY_MM_S2 * 0.1).abs() < 1e-9, "{v}");
        let rolling = Vector3::new(2000.0, 0.0, 0.0);
        let (c, v) = ball_flight(Point3::new(0.0, 0.0, 37.0), rolling, 0.1, 35.0);
        assert_eq!((c, v), (Point3::new(200.0, 0.0, 37.0), rolling));
        // Never through the floor: it lands.
        let falling = Vector3::new(0.0, 0.0, -3000.0);
        let (c, v) = ball_flight(Point3::new(0.0, 0.0, 60.0), falling, 0.1, 35.0);
        assert_eq!((c.z, v.z), (35.0, 0.0));
    }

    #[test]
    fn a_kicked_balls_track_follows_its_arc() {
        // Up at 3 m/s and along x at 2 m/s, 30 detections a second: a
        // straight-line filter lags the arc by centimetres.
        let at = |t: f64| {
            Point3::new(
                2000.0 * t,
                0.0,
                35.0 + 3000.0 * t - 0.5 * GRAVITY_MM_S2 * t * t,
            )
        };
        let mut tracker = Tracker::default();
        let mut worst: f64 = 0.0;
        for k in 0..18 {
            let t = f64::from(k) / 30.0;
            let mut d = Detections {
                balls: vec![BallDetection {
                    centre_mm: at(t),
                    confidence: 1.0,
                    points: 40,
                }],
                ..Detections::default()
            };
            tracker.update(t, &mut d);
            if k >= 8 {
                let b = &tracker.balls()[0];
                let (next, _) = ball_flight(b.centre_mm, b.velocity_mm_s, 1.0 / 30.0, 35.0);
                worst = worst.max((next - at(t + 1.0 / 30.0)).norm());
            }
        }
        assert!(worst < 5.0, "the next frame's prediction is {worst} mm off");
    }

    #[test]
    fn a_turning_robots_heading_is_smoothed_without_lag_and_a_flip_is_followed() {
        // Turning at 1 rad/s, each detection off by ±3°, alternating.
        let noise = 3f64.to_radians();
        let mut tracker = Tracker::default();
        let (mut raw, mut sent) = (0.0, 0.0);
        for k in 0..60 {
            let t = f64::from(k) / 30.0;
            let truth = wrap(t);
            let mut d = frame(vec![robot(0.0, 0.0, Some(Team::Blue))]);
            d.robots[0].heading_rad = wrap(truth + if k % 2 == 0 { noise } else { -noise });
            tracker.update(t, &mut d);
            if k >= 15 {
                raw += noise.powi(2);
                sent += angle_between(d.robots[0].heading_rad, truth).powi(2);
            }
        }
        assert!(sent < raw / 4.0, "sent heading error² {sent} against {raw}");
        // Turned round at once (a detection after a fall, say): taken as is.
        let mut d = frame(vec![robot(0.0, 0.0, Some(Team::Blue))]);
        d.robots[0].heading_rad = wrap(2.0 + 1.5);
        tracker.update(2.0, &mut d);
        assert!((d.robots[0].heading_rad - wrap(3.5)).abs() < 1e-9);
    }
}
