//! The humanoid match ([`SceneKind::HumanoidMatch`]): 3 v 3 robots of
//! seeded shapes walking on seeded paths on the SSL Humanoid field, one of
//! them falling now and then, a ball that rolls, is kicked into the air
//! and passes under a robot, and a referee walking beside the field.
//!
//! Every object is a pure function of (seed, frame index): each camera
//! process renders on its own, and all four must see the same match. So
//! nothing is integrated over time; random draws come from a PRNG seeded
//! by (seed, what is drawn), and collisions are resolved at each instant by
//! pushing objects apart from where their paths put them.

use super::*;

/// Radius of the humanoid match's ball (70 mm diameter), mm.
pub const HUMANOID_BALL_RADIUS_MM: f64 = 35.0;
/// Primitives of a person: two legs and a torso.
pub(crate) const PERSON_PARTS: usize = 3;

const SSL_FIELD: FieldDimensions = FieldDimensions::SSL_HUMANOID;
const ROBOTS: usize = 6;
/// Six robots (yellow ×3, blue ×3), the ball, the referee.
pub(crate) const OBJECTS: usize = ROBOTS + 2;
/// The robot that falls and gets up (a side robot, never the ball's).
const FALLER: usize = 0;
/// The two centre robots walk mirrored paths that meet near the centre
/// line, so they touch and hide each other.
const PAIR: [usize; 2] = [1, 4];
/// Closest the two centre robots' paths come to the x axis, mm: where
/// their paths put them is never nearer than twice this, so pushing them
/// apart has a well-defined direction.
const PAIR_GAP_MM: f64 = 40.0;
/// Room left between a side robot's path and the field lines, mm.
const SIDE_SLACK_MM: f64 = 60.0;
/// The ball's events repeat in cycles of this length, s.
const CYCLE_S: f64 = 20.0;
const GRAVITY_MM_S2: f64 = 9810.0;
/// Vertical speed kept at each bounce.
const BOUNCE_RESTITUTION: f64 = 0.45;
const BOUNCES: i32 = 2;
/// Pushing apart is repeated this many times (it converges geometrically).
const RELAXATION_PASSES: usize = 8;

/// splitmix64: a few lines, good enough to draw a scene from.
struct Rng(u64);

impl Rng {
    /// A stream for one kind of draw (`stream`) of one seed.
    fn new(seed: u64, stream: u64) -> Rng {
        let mut rng = Rng(seed ^ stream.wrapping_mul(0xD1B5_4A32_D192_ED03));
        rng.next_u64();
        rng
    }

    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    fn sign(&mut self) -> f64 {
        if self.next_u64() & 1 == 0 { 1.0 } else { -1.0 }
    }
}

/// Streams of [`Rng`]: the scene layout, and one per ball cycle after it.
const LAYOUT_STREAM: u64 = 1;
const CYCLE_STREAM: u64 = 1000;

/// A path on the floor: a circle walked at a steady speed plus a slower
/// wobble, `centre + R (cos θ, m sin θ) + (ax sin ψ, ay cos ψ)`.
struct Path {
    centre_mm: [f64; 2],
    radius_mm: f64,
    /// +1, or −1 to mirror the circle about its centre's x axis.
    mirror_y: f64,
    omega_rad_s: f64,
    phase_rad: f64,
    wobble_mm: [f64; 2],
    wobble_omega_rad_s: f64,
    wobble_phase_rad: f64,
}

impl Path {
    /// The ellipse `centre + (ax sin ψ, ay cos ψ)`: the wobble alone.
    fn ellipse(centre_mm: [f64; 2], radii_mm: [f64; 2], omega_rad_s: f64, phase_rad: f64) -> Path {
        Path {
            centre_mm,
            radius_mm: 0.0,
            mirror_y: 1.0,
            omega_rad_s: 0.0,
            phase_rad: 0.0,
            wobble_mm: radii_mm,
            wobble_omega_rad_s: omega_rad_s,
            wobble_phase_rad: phase_rad,
        }
    }

    /// Position on the floor and heading (along the velocity) at `t_s`.
    fn at(&self, t_s: f64) -> (Vector2<f64>, f64) {
        let (s, c) = (self.phase_rad + self.omega_rad_s * t_s).sin_cos();
        let (ws, wc) = (self.wobble_phase_rad + self.wobble_omega_rad_s * t_s).sin_cos();
        let (r, m, [ax, ay]) = (self.radius_mm, self.mirror_y, self.wobble_mm);
        let position = Vector2::new(
            self.centre_mm[0] + r * c + ax * ws,
            self.centre_mm[1] + m * r * s + ay * wc,
        );
        let velocity = Vector2::new(
            -r * s * self.omega_rad_s + ax * wc * self.wobble_omega_rad_s,
            m * r * c * self.omega_rad_s - ay * ws * self.wobble_omega_rad_s,
        );
        (position, velocity.y.atan2(velocity.x))
    }
}

struct Walker {
    team: Team,
    size_mm: [f64; 3],
    path: Path,
    falls: Option<FallSchedule>,
}

/// The match's fixed layout, drawn from the seed.
struct Layout {
    walkers: [Walker; ROBOTS],
    /// The ball's path before it is kicked, drawn under a robot or pushed.
    ball: Path,
    referee: Path,
}

/// Robot `k`'s column (−1, 0, +1 along x) and row (±1 along y): teams
/// alternate across the field, the centre pair faces each other.
fn place(k: usize) -> (f64, f64) {
    let column = (k % 3) as f64 - 1.0;
    let yellow_row = if k % 3 == 1 { -1.0 } else { 1.0 };
    (column, if k < 3 { yellow_row } else { -yellow_row })
}

fn layout(seed: u64) -> Layout {
    let mut rng = Rng::new(seed, LAYOUT_STREAM);
    let inner_x = SSL_FIELD.length_mm / 2.0 - SSL_FIELD.line_width_mm;
    let inner_y = SSL_FIELD.width_mm / 2.0 - SSL_FIELD.line_width_mm;
    let pair_radius_mm = rng.uniform(250.0, 420.0);
    let pair_omega_rad_s = rng.sign() * rng.uniform(180.0, 300.0) / pair_radius_mm;
    let pair_phase_rad = rng.uniform(0.0, TAU);
    let pair_wobble = [
        rng.uniform(40.0, 80.0),
        rng.uniform(0.3, 0.7),
        rng.uniform(0.0, TAU),
    ];
    let walkers = std::array::from_fn(|k| {
        let height = rng.uniform(250.0, 450.0);
        let size_mm = [
            height * rng.uniform(0.3, 0.45),
            height * rng.uniform(0.5, 0.7),
            height,
        ];
        let half_span = size_mm[1] / 2.0;
        let (column, row) = place(k);
        let in_pair = PAIR.contains(&k);
        let radius_mm = if in_pair {
            pair_radius_mm
        } else {
            rng.uniform(250.0, 420.0)
        };
        // The pair shares one wobble, along x only: their paths are mirror
        // images about the x axis, 2 × PAIR_GAP_MM apart at the closest,
        // nearer than any two robots' half-spans, so they touch each lap.
        let [ax, ay, wobble_omega_rad_s, wobble_phase_rad] = if in_pair {
            [pair_wobble[0], 0.0, pair_wobble[1], pair_wobble[2]]
        } else {
            [
                rng.uniform(40.0, 80.0),
                rng.uniform(40.0, 80.0),
                rng.uniform(0.3, 0.7),
                rng.uniform(0.0, TAU),
            ]
        };
        let wobble_mm = [ax, ay];
        let centre_mm = if in_pair {
            [0.0, row * (radius_mm + PAIR_GAP_MM)]
        } else {
            let edge =
                |inner: f64, wobble: f64| inner - half_span - radius_mm - wobble - SIDE_SLACK_MM;
            [
                column * edge(inner_x, wobble_mm[0]),
                row * edge(inner_y, wobble_mm[1]),
            ]
        };
        // Mirrored circles in lockstep: both reach the x axis together.
        let (omega_rad_s, phase_rad, mirror_y) = if in_pair {
            (pair_omega_rad_s, pair_phase_rad, -row)
        } else {
            let speed_mm_s = rng.uniform(180.0, 300.0);
            (
                rng.sign() * speed_mm_s / radius_mm,
                rng.uniform(0.0, TAU),
                1.0,
            )
        };
        Walker {
            team: if k < 3 { Team::Yellow } else { Team::Blue },
            size_mm,
            path: Path {
                centre_mm,
                radius_mm,
                mirror_y,
                omega_rad_s,
                phase_rad,
                wobble_mm,
                wobble_omega_rad_s,
                wobble_phase_rad,
            },
            falls: None,
        }
    });
    let mut walkers: [Walker; ROBOTS] = walkers;
    walkers[FALLER].falls = Some(FallSchedule {
        first_s: rng.uniform(3.0, 10.0),
        period_s: rng.uniform(20.0, 35.0),
    });
    let ball = Path::ellipse(
        [rng.uniform(-200.0, 200.0), rng.uniform(-150.0, 150.0)],
        [rng.uniform(900.0, 1400.0), rng.uniform(500.0, 800.0)],
        rng.sign() * rng.uniform(0.5, 0.7),
        rng.uniform(0.0, TAU),
    );
    // The referee walks up and down just outside one touch line, turning
    // smoothly (a small loop) at each end, and short of the corners so as
    // not to stand a metre from cameras 1 and 2.
    let referee = Path::ellipse(
        [0.0, SSL_FIELD.width_mm / 2.0 + REFEREE_OFFSET_MM],
        [rng.uniform(700.0, 1200.0), 120.0],
        rng.uniform(0.15, 0.22),
        rng.uniform(0.0, TAU),
    );
    Layout {
        walkers,
        ball,
        referee,
    }
}

/// The referee: depth × span × height, mm; legs to 0.9 m, torso to 1.5 m.
const REFEREE_MM: [f64; 3] = [250.0, 450.0, 1500.0];
const REFEREE_LEG_TOP_MM: f64 = 900.0;
const REFEREE_LEG_RADIUS_MM: f64 = 70.0;
const REFEREE_LEG_Y_MM: f64 = 110.0;
const REFEREE_STEP_HZ: f64 = 0.9;
/// Beyond the touch line's outer edge to the referee's path, mm.
const REFEREE_OFFSET_MM: f64 = 450.0;

/// Two leg cylinders and a torso box.
pub(crate) fn push_person(object: &SceneObject, out: &mut Vec<Part>) {
    let [d, s, h] = [object.size_mm.x, object.size_mm.y, object.size_mm.z];
    let body = object.field_from_object();
    let legs = Paint::plain(palette::REFEREE_LEGS);
    let leg_x = LEG_SWING_D * d * object.swing;
    for side in [1.0, -1.0] {
        out.push(Part::new(
            Shape::Cylinder {
                radius_mm: REFEREE_LEG_RADIUS_MM,
                half_height_mm: REFEREE_LEG_TOP_MM / 2.0,
            },
            body * Isometry3::translation(
                side * leg_x,
                side * REFEREE_LEG_Y_MM,
                REFEREE_LEG_TOP_MM / 2.0,
            ),
            legs,
            true,
        ));
    }
    out.push(Part::new(
        Shape::Box {
            half_mm: Vector3::new(d, s, h - REFEREE_LEG_TOP_MM) / 2.0,
        },
        body * Isometry3::translation(0.0, 0.0, (h + REFEREE_LEG_TOP_MM) / 2.0),
        Paint::plain(palette::REFEREE_SHIRT),
        false,
    ));
}

/// The radius about a robot's feet that other robots keep out of: its
/// half-span standing, growing to what it covers lying as it tips over.
pub(crate) fn exclusion_radius_mm(robot: &SceneObject) -> f64 {
    let half_span = robot.size_mm.y / 2.0;
    let lying = (robot.tilt_rad.abs() / FRAC_PI_2).min(1.0);
    half_span + lying * (robot.footprint_radius_mm() - half_span)
}

/// Robot-frame x of the point in front of the feet where the ball stops
/// under a robot: its front edge, or farther if the legs (swinging) need
/// it, so the ball touches neither leg and is partly under the torso.
fn under_robot_x_mm(robot: &SceneObject) -> f64 {
    let (d, s) = (robot.size_mm.x, robot.size_mm.y);
    let leg_y = LEG_Y_S * s;
    let clearance = LEG_RADIUS_S * s + HUMANOID_BALL_RADIUS_MM + 3.0;
    // Distance from the point to the line through both (swinging) legs.
    let along = (LEG_SWING_D * d).hypot(leg_y) / leg_y;
    (d / 2.0).max(clearance * along)
}

fn smoothstep(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    u * u * (3.0 - 2.0 * u)
}

/// One ball cycle's events, drawn from (seed, cycle).
struct BallCycle {
    /// Kick times (cycle-relative) and the vertical speeds they give, s
    /// and mm/s.
    kicks: [(f64, f64); 2],
    /// When the ball stops under robot `under_robot`, cycle-relative s.
    under_s: f64,
    under_robot: usize,
}

/// Blending toward and away from the point under the robot, and the time
/// held there, s.
const UNDER_RAMP_S: f64 = 2.5;
const UNDER_HOLD_S: f64 = 0.5;

fn ball_cycle(seed: u64, cycle: u64) -> BallCycle {
    let mut rng = Rng::new(seed, CYCLE_STREAM.wrapping_add(cycle));
    let first = rng.uniform(0.3, 1.2);
    let second = rng.uniform(10.0, 12.5);
    let mut speed = || rng.uniform(2000.0, 3000.0);
    let kicks = [(first, speed()), (second, speed())];
    let under_s = rng.uniform(5.5, 6.5);
    // Any robot but the one that falls.
    let under_robot = 1 + (rng.next_u64() % (ROBOTS as u64 - 1)) as usize;
    BallCycle {
        kicks,
        under_s,
        under_robot,
    }
}

/// Height of the ball's bottom above the floor `since_s` after a kick of
/// vertical speed `speed_mm_s`: a parabola and damped bounces, then 0.
fn flight_mm(since_s: f64, speed_mm_s: f64) -> f64 {
    let mut t = since_s;
    let mut v = speed_mm_s;
    if t < 0.0 {
        return 0.0;
    }
    for _ in 0..=BOUNCES {
        let airborne_s = 2.0 * v / GRAVITY_MM_S2;
        if t < airborne_s {
            return v * t - GRAVITY_MM_S2 * t * t / 2.0;
        }
        t -= airborne_s;
        v *= BOUNCE_RESTITUTION;
    }
    0.0
}

/// Moves `p` out of the disc of `radius` about the segment `a`–`b`
/// (`away` if `p` is on it).
fn push_out_of_capsule(
    p: &mut Vector2<f64>,
    a: Vector2<f64>,
    b: Vector2<f64>,
    radius: f64,
    away: Vector2<f64>,
) {
    let ab = b - a;
    let u = if ab.norm_squared() > 0.0 {
        ((*p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let nearest = a + ab * u;
    let offset = *p - nearest;
    let distance = offset.norm();
    if distance < radius {
        let direction = if distance > 1e-9 {
            offset / distance
        } else {
            away
        };
        *p = nearest + direction * radius;
    }
}

/// Where the robots stand at `t_s`: each on its path, then pushed apart
/// (a robot that is down is not pushed) and kept inside the field lines.
fn robots_at(layout: &Layout, t_s: f64) -> [SceneObject; ROBOTS] {
    let mut robots: [SceneObject; ROBOTS] = std::array::from_fn(|k| {
        let walker = &layout.walkers[k];
        let motion = match &walker.falls {
            Some(falls) => falls.motion(t_s),
            None => Motion {
                walk_s: t_s,
                posture: Posture::Standing,
                tilt_rad: 0.0,
            },
        };
        let (position, heading_rad) = walker.path.at(motion.walk_s);
        SceneObject {
            label: label::object(k),
            kind: ObjectKind::Robot { team: walker.team },
            position_mm: Point3::new(position.x, position.y, 0.0),
            centre_mm: Point3::origin(),
            heading_rad,
            size_mm: Vector3::from(walker.size_mm),
            posture: motion.posture,
            tilt_rad: motion.tilt_rad,
            swing: (TAU * STEP_HZ * motion.walk_s + k as f64).sin(),
        }
    });
    let inner_x = SSL_FIELD.length_mm / 2.0 - SSL_FIELD.line_width_mm;
    let inner_y = SSL_FIELD.width_mm / 2.0 - SSL_FIELD.line_width_mm;
    let movable = |r: &SceneObject| if r.tilt_rad == 0.0 { 1.0 } else { 0.0 };
    for _ in 0..RELAXATION_PASSES {
        for a in 0..ROBOTS {
            for b in a + 1..ROBOTS {
                let (ra, rb) = (&robots[a], &robots[b]);
                let least = exclusion_radius_mm(ra) + exclusion_radius_mm(rb);
                let offset = (rb.position_mm - ra.position_mm).xy();
                let distance = offset.norm();
                let (wa, wb) = (movable(ra), movable(rb));
                if distance >= least || wa + wb == 0.0 {
                    continue;
                }
                let direction = if distance > 1e-9 {
                    offset / distance
                } else {
                    Vector2::x()
                };
                let shift = direction * (least - distance) / (wa + wb);
                robots[a].position_mm.coords -= (shift * wa).push(0.0);
                robots[b].position_mm.coords += (shift * wb).push(0.0);
            }
        }
        for robot in &mut robots {
            let half_span = robot.size_mm.y / 2.0;
            let p = &mut robot.position_mm;
            p.x = p.x.clamp(-inner_x + half_span, inner_x - half_span);
            p.y = p.y.clamp(-inner_y + half_span, inner_y - half_span);
        }
    }
    for robot in &mut robots {
        robot.centre_mm =
            robot.field_from_object() * Point3::new(0.0, 0.0, TORSO_CENTRE_H * robot.size_mm.z);
    }
    robots
}

/// The ball's centre at `t_s` among `robots`: on its free path, drawn
/// toward the point under a robot once a cycle, lifted by kicks, and
/// pushed out of every robot's body.
fn ball_at(seed: u64, layout: &Layout, robots: &[SceneObject; ROBOTS], t_s: f64) -> Point3<f64> {
    let cycle = (t_s / CYCLE_S).floor().max(0.0);
    let events = ball_cycle(seed, cycle as u64);
    let in_cycle_s = t_s - cycle * CYCLE_S;
    let (free, _) = layout.ball.at(t_s);
    let from_under_s = (in_cycle_s - events.under_s).abs();
    let pull = 1.0 - smoothstep((from_under_s - UNDER_HOLD_S) / UNDER_RAMP_S);
    let host = &robots[events.under_robot];
    let under = host.position_mm.coords.xy() + host.heading().xy() * under_robot_x_mm(host);
    let mut p = free + (under - free) * pull;
    let radius = HUMANOID_BALL_RADIUS_MM;
    let bottom_mm = events
        .kicks
        .iter()
        .map(|&(at_s, speed)| flight_mm(in_cycle_s - at_s, speed))
        .fold(0.0, f64::max);
    let z = radius + bottom_mm;
    for _ in 0..RELAXATION_PASSES {
        for robot in robots {
            let (d, s, h) = (robot.size_mm.x, robot.size_mm.y, robot.size_mm.z);
            let feet = robot.position_mm.coords.xy();
            let forward = robot.heading().xy();
            let body_radius = (d / 2.0).hypot(s / 2.0);
            if robot.tilt_rad != 0.0 {
                let lying = (robot.tilt_rad.abs() / FRAC_PI_2).min(1.0);
                let r = body_radius + lying * (robot.footprint_radius_mm() - body_radius);
                push_out_of_capsule(&mut p, feet, feet, r + radius, forward);
            } else if z - radius >= h {
                continue;
            } else if z + radius <= ARM_BOTTOM_H * h {
                // Below arms and torso only the legs are in the way.
                let side = Vector2::new(-forward.y, forward.x);
                let leg_x = LEG_SWING_D * d * robot.swing;
                let leg = |sign: f64| feet + (forward * leg_x + side * LEG_Y_S * s) * sign;
                let r = LEG_RADIUS_S * s + radius;
                push_out_of_capsule(&mut p, leg(1.0), leg(-1.0), r, forward);
            } else {
                push_out_of_capsule(&mut p, feet, feet, body_radius + radius, forward);
            }
        }
    }
    Point3::new(p.x, p.y, z)
}

/// The match at scene time `t_s`: robots (yellow ×3, blue ×3), the ball,
/// the referee.
pub(crate) fn objects_at_s(seed: u64, t_s: f64) -> [SceneObject; OBJECTS] {
    let layout = layout(seed);
    let robots = robots_at(&layout, t_s);
    let centre = ball_at(seed, &layout, &robots, t_s);
    // Rolling direction: toward where the ball is a frame later.
    let later_s = t_s + 1.0 / super::super::SimulatedKinect::FPS;
    let later = ball_at(seed, &layout, &robots_at(&layout, later_s), later_s);
    let step = (later - centre).xy();
    let ball = SceneObject {
        label: label::object(ROBOTS),
        kind: ObjectKind::Ball,
        position_mm: Point3::new(centre.x, centre.y, 0.0),
        centre_mm: centre,
        heading_rad: step.y.atan2(step.x),
        size_mm: Vector3::repeat(2.0 * HUMANOID_BALL_RADIUS_MM),
        posture: Posture::Standing,
        tilt_rad: 0.0,
        swing: 0.0,
    };
    let (position, heading_rad) = layout.referee.at(t_s);
    let mut referee = SceneObject {
        label: label::object(ROBOTS + 1),
        kind: ObjectKind::Person,
        position_mm: Point3::new(position.x, position.y, 0.0),
        centre_mm: Point3::origin(),
        heading_rad,
        size_mm: Vector3::from(REFEREE_MM),
        posture: Posture::Standing,
        tilt_rad: 0.0,
        swing: (TAU * REFEREE_STEP_HZ * t_s).sin(),
    };
    referee.centre_mm = referee.field_from_object()
        * Point3::new(0.0, 0.0, (REFEREE_MM[2] + REFEREE_LEG_TOP_MM) / 2.0);
    let mut objects = [ball; OBJECTS];
    objects[..ROBOTS].copy_from_slice(&robots);
    objects[ROBOTS + 1] = referee;
    objects
}
