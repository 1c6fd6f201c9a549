//! What perception must know about the field and what plays on it, with
//! SSL Humanoid (RoboCup Japan Open) defaults, read from a TOML file whose
//! every key is optional.

use std::path::Path;

use serde::Deserialize;

use crate::detect::Team;

/// A colour as `#rrggbb`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Colour {
    pub r: u8,
    pub g: u8,
    pub b: u8,
}

impl Colour {
    pub const fn new(r: u8, g: u8, b: u8) -> Colour {
        Colour { r, g, b }
    }

    /// Parses `#rrggbb` (the `#` optional).
    pub fn parse(s: &str) -> Option<Colour> {
        let hex = s.strip_prefix('#').unwrap_or(s);
        if hex.len() != 6 || !hex.bytes().all(|b| b.is_ascii_hexdigit()) {
            return None;
        }
        let byte = |i: usize| u8::from_str_radix(&hex[i..i + 2], 16).ok();
        Some(Colour::new(byte(0)?, byte(2)?, byte(4)?))
    }

    /// Hue in degrees (0–360), saturation and value (0–1).
    pub fn hsv(self) -> (f32, f32, f32) {
        hsv(self.r, self.g, self.b)
    }
}

impl std::fmt::Display for Colour {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "#{:02x}{:02x}{:02x}", self.r, self.g, self.b)
    }
}

/// Hue in degrees (0–360), saturation and value (0–1) of an 8-bit colour.
pub fn hsv(r: u8, g: u8, b: u8) -> (f32, f32, f32) {
    let (r, g, b) = (f32::from(r), f32::from(g), f32::from(b));
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let delta = max - min;
    let value = max / 255.0;
    let saturation = if max > 0.0 { delta / max } else { 0.0 };
    if delta == 0.0 {
        return (0.0, saturation, value);
    }
    let sector = if max == r {
        ((g - b) / delta).rem_euclid(6.0)
    } else if max == g {
        (b - r) / delta + 2.0
    } else {
        (r - g) / delta + 4.0
    };
    (sector * 60.0, saturation, value)
}

/// The field as the league's geometry packet describes it (mm).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FieldConfig {
    /// Goal line to goal line.
    pub length_mm: f64,
    /// Touch line to touch line.
    pub width_mm: f64,
    pub goal_width_mm: f64,
    pub goal_depth_mm: f64,
    pub goal_height_mm: f64,
    /// Goal posts and crossbar are square bars this thick; perception
    /// ignores points on them.
    pub goal_post_mm: f64,
    /// Carpet beyond the lines.
    pub boundary_width_mm: f64,
    pub line_width_mm: f64,
    pub centre_circle_radius_mm: f64,
}

/// A robot's number, by the spot it stands on when it is first seen (put
/// there before kick-off).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobotNumber {
    pub team: Team,
    pub robot_id: u32,
    pub start_mm: nalgebra::Vector2<f64>,
}

/// Everything perception is told, not measured.
#[derive(Clone, Debug, PartialEq)]
pub struct VisionConfig {
    pub field: FieldConfig,
    pub ball_diameter_mm: f64,
    pub ball_colour: Colour,
    pub yellow_colour: Colour,
    pub blue_colour: Colour,
    /// The mark on a robot's chest: the side it faces.
    pub chest_colour: Colour,
    /// Standing robots' heights: objects much taller (people, furniture)
    /// are not robots.
    pub robot_min_height_mm: f64,
    pub robot_max_height_mm: f64,
    /// Robots a team has on the field: the tracker follows no more.
    pub robots_per_team: usize,
    /// The numbers the game controller knows robots by, given by where each
    /// stands when its track starts (`[[robots.number]]`).
    pub robot_numbers: Vec<RobotNumber>,
    /// A colour matches when its hue is within this many degrees.
    pub hue_tolerance_deg: f64,
}

impl Default for VisionConfig {
    /// SSL Humanoid at RoboCup Japan Open: a 4505 × 3005 mm field, a
    /// 70 mm orange ball, robots 250–450 mm tall.
    fn default() -> VisionConfig {
        VisionConfig {
            field: FieldConfig {
                length_mm: 4505.0,
                width_mm: 3005.0,
                goal_width_mm: 1200.0,
                goal_depth_mm: 300.0,
                goal_height_mm: 600.0,
                goal_post_mm: 40.0,
                boundary_width_mm: 300.0,
                line_width_mm: 50.0,
                centre_circle_radius_mm: 500.0,
            },
            ball_diameter_mm: 70.0,
            ball_colour: Colour::new(255, 120, 0),
            yellow_colour: Colour::new(230, 210, 30),
            blue_colour: Colour::new(30, 80, 220),
            chest_colour: Colour::new(230, 40, 200),
            robot_min_height_mm: 250.0,
            robot_max_height_mm: 450.0,
            robots_per_team: 3,
            robot_numbers: Vec::new(),
            hue_tolerance_deg: 12.0,
        }
    }
}

/// A configuration value that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Syntax { path: String, message: String },
    #[error("{path}: {key} = {value}: {message}")]
    Invalid {
        path: String,
        key: String,
        value: String,
        message: String,
    },
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct FileField {
    length_mm: Option<f64>,
    width_mm: Option<f64>,
    goal_width_mm: Option<f64>,
    goal_depth_mm: Option<f64>,
    goal_height_mm: Option<f64>,
    goal_post_mm: Option<f64>,
    boundary_width_mm: Option<f64>,
    line_width_mm: Option<f64>,
    centre_circle_radius_mm: Option<f64>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct FileBall {
    diameter_mm: Option<f64>,
    colour: Option<String>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct FileRobots {
    min_height_mm: Option<f64>,
    max_height_mm: Option<f64>,
    per_team: Option<usize>,
    #[serde(default)]
    number: Vec<FileNumber>,
    yellow_colour: Option<String>,
    blue_colour: Option<String>,
    chest_colour: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileNumber {
    team: String,
    id: u32,
    start_mm: [f64; 2],
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct File {
    #[serde(default)]
    field: FileField,
    #[serde(default)]
    ball: FileBall,
    #[serde(default)]
    robots: FileRobots,
    hue_tolerance_deg: Option<f64>,
}

impl VisionConfig {
    /// Reads a vision file; `path` names it in errors.
    pub fn load(path: &Path) -> Result<VisionConfig, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.display().to_string(),
            source,
        })?;
        VisionConfig::parse(&text, &path.display().to_string())
    }

    /// Parses a vision file's text over the defaults.
    pub fn parse(text: &str, path: &str) -> Result<VisionConfig, ConfigError> {
        let file: File = toml::from_str(text).map_err(|e| ConfigError::Syntax {
            path: path.to_string(),
            message: e.message().to_string(),
        })?;
        let mut c = VisionConfig::default();
        let f = &mut c.field;
        for (value, slot) in [
            (file.field.length_mm, &mut f.length_mm),
            (file.field.width_mm, &mut f.width_mm),
            (file.field.goal_width_mm, &mut f.goal_width_mm),
            (file.field.goal_depth_mm, &mut f.goal_depth_mm),
            (file.field.goal_height_mm, &mut f.goal_height_mm),
            (file.field.goal_post_mm, &mut f.goal_post_mm),
            (file.field.boundary_width_mm, &mut f.boundary_width_mm),
            (file.field.line_width_mm, &mut f.line_width_mm),
            (
                file.field.centre_circle_radius_mm,
                &mut f.centre_circle_radius_mm,
            ),
            (file.ball.diameter_mm, &mut c.ball_diameter_mm),
            (file.robots.min_height_mm, &mut c.robot_min_height_mm),
            (file.robots.max_height_mm, &mut c.robot_max_height_mm),
            (file.hue_tolerance_deg, &mut c.hue_tolerance_deg),
        ] {
            if let Some(v) = value {
                *slot = v;
            }
        }
        if let Some(n) = file.robots.per_team {
            if !(1..=16).contains(&n) {
                return Err(invalid(
                    path,
                    "robots.per_team",
                    &n.to_string(),
                    "must be 1 to 16 (SSL-Vision numbers robots 0–15)",
                ));
            }
            c.robots_per_team = n;
        }
        for (i, n) in file.robots.number.iter().enumerate() {
            let key = |field: &str| format!("robots.number[{i}].{field}");
            let team = match n.team.as_str() {
                "yellow" => Team::Yellow,
                "blue" => Team::Blue,
                other => {
                    return Err(invalid(path, &key("team"), other, "must be yellow or blue"));
                }
            };
            if n.id > 15 {
                return Err(invalid(
                    path,
                    &key("id"),
                    &n.id.to_string(),
                    "must be 0 to 15 (SSL-Vision numbers robots 0–15)",
                ));
            }
            if !n.start_mm.iter().all(|v| v.is_finite()) {
                return Err(invalid(
                    path,
                    &key("start_mm"),
                    &format!("{:?}", n.start_mm),
                    "must be two finite numbers (field mm)",
                ));
            }
            if c.robot_numbers
                .iter()
                .any(|m| m.team == team && m.robot_id == n.id)
            {
                return Err(invalid(
                    path,
                    &key("id"),
                    &n.id.to_string(),
                    &format!("given to two {} robots", n.team),
                ));
            }
            c.robot_numbers.push(RobotNumber {
                team,
                robot_id: n.id,
                start_mm: nalgebra::Vector2::new(n.start_mm[0], n.start_mm[1]),
            });
        }
        for (value, slot) in [
            (&file.ball.colour, &mut c.ball_colour),
            (&file.robots.yellow_colour, &mut c.yellow_colour),
            (&file.robots.blue_colour, &mut c.blue_colour),
            (&file.robots.chest_colour, &mut c.chest_colour),
        ] {
            if let Some(v) = value {
                // Checked with its key below.
                *slot = Colour::parse(v).unwrap_or(Colour::new(0, 0, 0));
            }
        }
        let colour_keys = [
            ("ball.colour", &file.ball.colour),
            ("robots.yellow_colour", &file.robots.yellow_colour),
            ("robots.blue_colour", &file.robots.blue_colour),
            ("robots.chest_colour", &file.robots.chest_colour),
        ];
        for (key, value) in colour_keys {
            if let Some(v) = value
                && Colour::parse(v).is_none()
            {
                return Err(invalid(path, key, v, "not a colour: write #rrggbb"));
            }
        }
        c.check()
            .map_err(|(key, value, message)| ConfigError::Invalid {
                path: path.to_string(),
                key,
                value,
                message,
            })?;
        Ok(c)
    }

    /// Every value usable: sizes positive, heights ordered, colours
    /// saturated enough to be told apart by hue and apart from each other.
    /// Returns the key, its value and what is wrong.
    pub fn check(&self) -> Result<(), (String, String, String)> {
        let f = &self.field;
        let positive = [
            ("field.length_mm", f.length_mm),
            ("field.width_mm", f.width_mm),
            ("field.goal_width_mm", f.goal_width_mm),
            ("field.goal_depth_mm", f.goal_depth_mm),
            ("field.goal_height_mm", f.goal_height_mm),
            ("field.goal_post_mm", f.goal_post_mm),
            ("field.line_width_mm", f.line_width_mm),
            ("field.centre_circle_radius_mm", f.centre_circle_radius_mm),
            ("ball.diameter_mm", self.ball_diameter_mm),
            ("robots.min_height_mm", self.robot_min_height_mm),
            ("robots.max_height_mm", self.robot_max_height_mm),
            ("hue_tolerance_deg", self.hue_tolerance_deg),
        ];
        for (key, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(key, v, "must be a positive number"));
            }
        }
        if !(f.boundary_width_mm.is_finite() && f.boundary_width_mm >= 0.0) {
            return Err(bad(
                "field.boundary_width_mm",
                f.boundary_width_mm,
                "must be zero or more",
            ));
        }
        if f.length_mm > 30_000.0 || f.width_mm > 30_000.0 {
            return Err(bad(
                "field.length_mm",
                f.length_mm.max(f.width_mm),
                "a field over 30 m does not fit the wire's ±32.767 m coordinates",
            ));
        }
        if self.robot_max_height_mm < self.robot_min_height_mm {
            return Err(bad(
                "robots.max_height_mm",
                self.robot_max_height_mm,
                "is below robots.min_height_mm",
            ));
        }
        if self.hue_tolerance_deg > 45.0 {
            return Err(bad(
                "hue_tolerance_deg",
                self.hue_tolerance_deg,
                "over 45° every colour matches its neighbours",
            ));
        }
        let colours = [
            ("ball.colour", self.ball_colour),
            ("robots.yellow_colour", self.yellow_colour),
            ("robots.blue_colour", self.blue_colour),
            ("robots.chest_colour", self.chest_colour),
        ];
        for (key, c) in colours {
            let (_, s, v) = c.hsv();
            if s < 0.5 || v < 0.3 {
                return Err((
                    key.to_string(),
                    c.to_string(),
                    "not a saturated colour: perception tells colours by hue".to_string(),
                ));
            }
        }
        for (i, (ka, a)) in colours.iter().enumerate() {
            for (kb, b) in &colours[i + 1..] {
                if hue_distance(a.hsv().0, b.hsv().0) < 2.0 * self.hue_tolerance_deg as f32 {
                    return Err((
                        (*kb).to_string(),
                        b.to_string(),
                        format!(
                            "too close in hue to {ka} = {a} (less than twice hue_tolerance_deg)"
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    /// The field's lines and goals from pcs's own description of a field
    /// (what the simulator draws and the viewer shows); goal depth and
    /// boundary stay.
    pub fn with_field(mut self, field: &pcs_geometry::field::FieldDimensions) -> VisionConfig {
        let f = &mut self.field;
        f.length_mm = field.length_mm;
        f.width_mm = field.width_mm;
        f.goal_width_mm = field.goal_inner_width_mm;
        f.goal_height_mm = field.goal_height_mm;
        f.goal_post_mm = field.goal_post_mm;
        f.line_width_mm = field.line_width_mm;
        f.centre_circle_radius_mm = field.centre_circle_radius_mm;
        self
    }

    pub fn ball_radius_mm(&self) -> f64 {
        self.ball_diameter_mm / 2.0
    }
}

/// Degrees between two hues, 0–180.
pub fn hue_distance(a: f32, b: f32) -> f32 {
    let d = (a - b).rem_euclid(360.0);
    d.min(360.0 - d)
}

fn bad(key: &str, value: f64, message: &str) -> (String, String, String) {
    (key.to_string(), value.to_string(), message.to_string())
}

fn invalid(path: &str, key: &str, value: &str, message: &str) -> ConfigError {
    ConfigError::Invalid {
        path: path.to_string(),
        key: key.to_string(),
        value: value.to_string(),
        message: message.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_are_ssl_humanoid_and_valid() {
        let c = VisionConfig::default();
        assert_eq!((c.field.length_mm, c.field.width_mm), (4505.0, 3005.0));
        assert_eq!(c.ball_diameter_mm, 70.0);
        assert_eq!(
            (c.robot_min_height_mm, c.robot_max_height_mm),
            (250.0, 450.0)
        );
        c.check().unwrap();
        assert_eq!(VisionConfig::parse("", "empty.toml").unwrap(), c);
    }

    #[test]
    fn a_file_overrides_only_its_keys() {
        let c = VisionConfig::parse(
            "[field]\nlength_mm = 9000\nwidth_mm = 6000\n[robots]\nyellow_colour = \"#ff0000\"\nmax_height_mm = 1000\n",
            "kidsize.toml",
        )
        .unwrap();
        assert_eq!((c.field.length_mm, c.field.width_mm), (9000.0, 6000.0));
        assert_eq!(c.yellow_colour, Colour::new(255, 0, 0));
        assert_eq!(c.robot_max_height_mm, 1000.0);
        assert_eq!(c.ball_diameter_mm, 70.0);
    }

    fn error(text: &str) -> String {
        VisionConfig::parse(text, "v.toml").unwrap_err().to_string()
    }

    #[test]
    fn bad_values_name_their_key() {
        assert_eq!(
            error("[ball]\ncolour = \"orange\"\n"),
            "v.toml: ball.colour = orange: not a colour: write #rrggbb"
        );
        assert_eq!(
            error("[ball]\ndiameter_mm = -70\n"),
            "v.toml: ball.diameter_mm = -70: must be a positive number"
        );
        assert_eq!(
            error("[robots]\nmin_height_mm = 500\n"),
            "v.toml: robots.max_height_mm = 450: is below robots.min_height_mm"
        );
        assert!(
            error("[robots]\nblue_colour = \"#808080\"\n")
                .starts_with("v.toml: robots.blue_colour = #808080: not a saturated colour")
        );
        assert!(
            error("[robots]\nyellow_colour = \"#ff8000\"\n")
                .contains("too close in hue to ball.colour")
        );
        assert!(error("[field]\nlenght_mm = 1\n").contains("unknown field `lenght_mm`"));
    }

    #[test]
    fn robot_numbers_are_read_and_checked() {
        let c = VisionConfig::parse(
            "[[robots.number]]\nteam = \"blue\"\nid = 4\nstart_mm = [-1000, 500]\n",
            "n.toml",
        )
        .unwrap();
        assert_eq!(c.robot_numbers.len(), 1);
        assert_eq!(
            (c.robot_numbers[0].team, c.robot_numbers[0].robot_id),
            (Team::Blue, 4)
        );
        assert_eq!(
            error("[[robots.number]]\nteam = \"red\"\nid = 1\nstart_mm = [0, 0]\n"),
            "v.toml: robots.number[0].team = red: must be yellow or blue"
        );
        let twice = "[[robots.number]]\nteam = \"blue\"\nid = 1\nstart_mm = [0, 0]\n";
        assert_eq!(
            error(&format!("{twice}{twice}")),
            "v.toml: robots.number[1].id = 1: given to two blue robots"
        );
    }

    #[test]
    fn hue_of_primary_colours() {
        assert_eq!(hsv(255, 0, 0).0, 0.0);
        assert_eq!(hsv(0, 255, 0).0, 120.0);
        assert_eq!(hsv(0, 0, 255).0, 240.0);
        assert_eq!(hue_distance(350.0, 10.0), 20.0);
    }
}
