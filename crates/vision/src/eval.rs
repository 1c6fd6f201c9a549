//! Scoring detections against ground truth (the simulator's, or a
//! recording's `.truth.jsonl`): the figures `pcs vision --eval` prints.

use nalgebra::{Point3, Vector2};
use serde::Serialize;

use crate::detect::{Detections, Team};
use crate::track::{Tracker, wrap};

/// A detection within this of a true robot (floor position) is that robot.
pub const ROBOT_MATCH_MM: f64 = 50.0;
/// A ball detection within this of the true centre is that ball.
pub const BALL_MATCH_MM: f64 = 50.0;

/// A robot as it truly is in one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrueRobot {
    /// Tells robots apart across frames.
    pub key: u32,
    pub team: Team,
    pub position_mm: Vector2<f64>,
    pub heading_rad: f64,
    pub fallen: bool,
    /// Within half a second of falling or getting up: posture not scored.
    pub near_transition: bool,
}

/// A ball as it truly is in one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrueBall {
    pub centre_mm: Point3<f64>,
}

/// One frame's ground truth as the simulator writes it (`pcs record`'s
/// `.truth.jsonl`, one JSON object a line; `docs/SIMULATOR.md`): only the
/// keys scoring needs are read.
#[derive(Clone, Debug, PartialEq, serde::Deserialize)]
pub struct TruthFrame {
    pub frame_index: u64,
    pub objects: Vec<TruthObject>,
}

/// One object of a [`TruthFrame`].
#[derive(Clone, Debug, PartialEq, serde::Deserialize)]
pub struct TruthObject {
    pub label: u8,
    /// `robot`, `ball` or `box`.
    pub kind: String,
    /// `yellow` or `blue` for robots.
    pub team: Option<String>,
    pub position_mm: [f64; 3],
    pub centre_mm: [f64; 3],
    pub heading_rad: f64,
    /// `standing`, `falling`, `fallen` or `getting_up`.
    pub posture: String,
}

/// The robots and balls one frame is scored by.
pub type Scored = (Vec<TrueRobot>, Vec<TrueBall>);

/// Posture is not scored this many frames (half a second at 30 fps) or
/// nearer before or after it changes.
pub const POSTURE_MARGIN_FRAMES: u64 = 15;

/// What to score the cloud of frame `seq` by: the robots and balls of
/// `truth(seq)`, their posture judged against the frames
/// [`POSTURE_MARGIN_FRAMES`] before and after (those `truth` has).
/// `None` when there is no truth for `seq`.
pub fn scored_at(
    seq: u64,
    truth: impl Fn(u64) -> Option<TruthFrame>,
) -> Option<Result<Scored, String>> {
    let frame = truth(seq)?;
    let around: Vec<TruthFrame> = [
        seq.saturating_sub(POSTURE_MARGIN_FRAMES),
        seq + POSTURE_MARGIN_FRAMES,
    ]
    .into_iter()
    .filter_map(&truth)
    .collect();
    Some(frame.scored(&around.iter().collect::<Vec<_>>()))
}

impl TruthFrame {
    pub fn parse(json: &str) -> Result<TruthFrame, String> {
        serde_json::from_str(json).map_err(|e| e.to_string())
    }

    /// Truth from the simulator's own type, through the JSON recordings
    /// hold: one reader of truth for both.
    pub fn of(truth: &impl serde::Serialize) -> Result<TruthFrame, String> {
        serde_json::to_value(truth)
            .and_then(serde_json::from_value)
            .map_err(|e| e.to_string())
    }

    /// The robots and balls to score, posture not scored where it differs
    /// in `around` (the truth half a second before and after) or is
    /// changing.
    pub fn scored(&self, around: &[&TruthFrame]) -> Result<Scored, String> {
        let mut robots = Vec::new();
        let mut balls = Vec::new();
        for o in &self.objects {
            match o.kind.as_str() {
                "robot" => {
                    let team = match o.team.as_deref() {
                        Some("yellow") => Team::Yellow,
                        Some("blue") => Team::Blue,
                        other => {
                            return Err(format!(
                                "frame {}: object {}: team {other:?} is not yellow or blue",
                                self.frame_index, o.label
                            ));
                        }
                    };
                    let steady = matches!(o.posture.as_str(), "standing" | "fallen");
                    let changes = around.iter().any(|a| {
                        a.objects
                            .iter()
                            .find(|x| x.label == o.label)
                            .is_none_or(|x| x.posture != o.posture)
                    });
                    robots.push(TrueRobot {
                        key: u32::from(o.label),
                        team,
                        position_mm: Vector2::new(o.position_mm[0], o.position_mm[1]),
                        heading_rad: o.heading_rad,
                        fallen: o.posture == "fallen",
                        near_transition: !steady || changes,
                    });
                }
                "ball" => balls.push(TrueBall {
                    centre_mm: Point3::from(o.centre_mm),
                }),
                _ => {}
            }
        }
        Ok((robots, balls))
    }
}

/// p50 and p95 of a list of errors.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Spread {
    pub p50: f64,
    pub p95: f64,
}

/// The evaluation summary, as `pcs vision --eval --json` prints it.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct EvalSummary {
    pub frames: u64,
    pub robot_recall: f64,
    pub robot_precision: f64,
    pub position_error_mm: Spread,
    pub heading_error_deg: Spread,
    pub fallen_accuracy: f64,
    pub team_accuracy: f64,
    pub id_switches_per_robot_minute: f64,
    pub ball_recall: f64,
    pub ball_error_mm: Spread,
}

/// Accumulates frames.
#[derive(Debug, Default)]
pub struct Evaluation {
    frames: u64,
    true_robots: u64,
    sent_robots: u64,
    matched: u64,
    position_errors: Vec<f64>,
    heading_errors: Vec<f64>,
    posture_scored: u64,
    posture_right: u64,
    team_right: u64,
    last_id: std::collections::HashMap<u32, (Team, u32)>,
    id_switches: u64,
    true_balls: u64,
    found_balls: u64,
    ball_errors: Vec<f64>,
}

impl Evaluation {
    pub fn new() -> Evaluation {
        Evaluation::default()
    }

    /// Scores one frame: the detections as sent (robots with a track, see
    /// [`crate::ssl::detection_packet`]) against the truth.
    pub fn add(
        &mut self,
        robots: &[TrueRobot],
        balls: &[TrueBall],
        detections: &Detections,
        track_of: &[Option<usize>],
        tracker: &Tracker,
    ) {
        self.frames += 1;
        let sent: Vec<(usize, (Team, u32))> = track_of
            .iter()
            .enumerate()
            .filter_map(|(d, t)| {
                let t = tracker.robots().get((*t)?)?;
                Some((d, (t.team, t.robot_id)))
            })
            .collect();
        self.true_robots += robots.len() as u64;
        self.sent_robots += sent.len() as u64;
        let mut pairs = Vec::new();
        for (i, truth) in robots.iter().enumerate() {
            for (k, (d, _)) in sent.iter().enumerate() {
                let e = (detections.robots[*d].position_mm - truth.position_mm).norm();
                if e <= ROBOT_MATCH_MM {
                    pairs.push((e, i, k));
                }
            }
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let (mut truth_used, mut sent_used) = (vec![false; robots.len()], vec![false; sent.len()]);
        for (e, i, k) in pairs {
            if truth_used[i] || sent_used[k] {
                continue;
            }
            truth_used[i] = true;
            sent_used[k] = true;
            let truth = &robots[i];
            let (d, id) = sent[k];
            let det = &detections.robots[d];
            self.matched += 1;
            self.position_errors.push(e);
            if !truth.fallen && !truth.near_transition && !det.posture.is_fallen() {
                self.heading_errors
                    .push(wrap(det.heading_rad - truth.heading_rad).abs().to_degrees());
            }
            if !truth.near_transition {
                self.posture_scored += 1;
                self.posture_right += u64::from(det.posture.is_fallen() == truth.fallen);
            }
            self.team_right += u64::from(id.0 == truth.team);
            if let Some(last) = self.last_id.insert(truth.key, id)
                && last != id
            {
                self.id_switches += 1;
            }
        }
        self.true_balls += balls.len() as u64;
        let mut used = vec![false; detections.balls.len()];
        for truth in balls {
            let best = detections
                .balls
                .iter()
                .enumerate()
                .filter(|(j, _)| !used[*j])
                .map(|(j, b)| (j, (b.centre_mm - truth.centre_mm).norm()))
                .min_by(|a, b| a.1.total_cmp(&b.1));
            if let Some((j, e)) = best
                && e <= BALL_MATCH_MM
            {
                used[j] = true;
                self.found_balls += 1;
                self.ball_errors.push(e);
            }
        }
    }

    /// The figures so far; `frame_rate` turns frames into minutes.
    pub fn summary(&self, frame_rate_hz: f64) -> EvalSummary {
        let ratio = |a: u64, b: u64| if b == 0 { 0.0 } else { a as f64 / b as f64 };
        let robot_minutes = self.matched as f64 / frame_rate_hz / 60.0;
        EvalSummary {
            frames: self.frames,
            robot_recall: ratio(self.matched, self.true_robots),
            robot_precision: ratio(self.matched, self.sent_robots),
            position_error_mm: spread(&self.position_errors),
            heading_error_deg: spread(&self.heading_errors),
            fallen_accuracy: ratio(self.posture_right, self.posture_scored),
            team_accuracy: ratio(self.team_right, self.matched),
            id_switches_per_robot_minute: if robot_minutes > 0.0 {
                self.id_switches as f64 / robot_minutes
            } else {
                0.0
            },
            ball_recall: ratio(self.found_balls, self.true_balls),
            ball_error_mm: spread(&self.ball_errors),
        }
    }
}

fn spread(values: &[f64]) -> Spread {
    if values.is_empty() {
        return Spread::default();
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    Spread {
        p50: at(0.5),
        p95: at(0.95),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detect::{Posture, RobotDetection};

    #[test]
    fn posture_is_not_scored_half_a_second_before_a_fall() {
        let frame = |i: u64, posture: &str| TruthFrame {
            frame_index: i,
            objects: vec![TruthObject {
                label: 16,
                kind: "robot".into(),
                team: Some("blue".into()),
                position_mm: [0.0; 3],
                centre_mm: [0.0; 3],
                heading_rad: 0.0,
                posture: posture.into(),
            }],
        };
        // Falls at frame 40: frame 25 is 15 frames before, frame 24 is not.
        let truth = |i: u64| Some(frame(i, if i >= 40 { "fallen" } else { "standing" }));
        let near = |seq| scored_at(seq, truth).unwrap().unwrap().0[0].near_transition;
        assert!(near(25));
        assert!(!near(24));
        assert!(scored_at(3, |i| (i != 3).then(|| frame(i, "standing"))).is_none());
    }

    #[test]
    fn a_robot_found_twice_off_and_once_missing_is_scored_so() {
        let truth = TrueRobot {
            key: 1,
            team: Team::Blue,
            position_mm: Vector2::new(0.0, 0.0),
            heading_rad: 0.0,
            fallen: false,
            near_transition: false,
        };
        let mut eval = Evaluation::new();
        let mut tracker = Tracker::default();
        for (k, x) in [10.0, 20.0, 200.0].into_iter().enumerate() {
            let mut d = Detections {
                robots: vec![RobotDetection {
                    team: Some(Team::Blue),
                    position_mm: Vector2::new(x, 0.0),
                    heading_rad: 0.1,
                    heading_sure: true,
                    height_mm: 300.0,
                    posture: Posture::Standing,
                    confidence: 1.0,
                    points: 100,
                    ends: None,
                }],
                ..Detections::default()
            };
            let fed = tracker.update(k as f64 / 30.0, &mut d);
            eval.add(&[truth], &[], &d, &fed, &tracker);
        }
        let s = eval.summary(30.0);
        assert_eq!(s.frames, 3);
        assert!((s.robot_recall - 2.0 / 3.0).abs() < 1e-9);
        assert!((s.robot_precision - 2.0 / 3.0).abs() < 1e-9);
        assert_eq!(s.position_error_mm.p50, 20.0);
        assert!((s.heading_error_deg.p95 - 0.1f64.to_degrees()).abs() < 1e-9);
        assert_eq!(s.team_accuracy, 1.0);
    }
}
