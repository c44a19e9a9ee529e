//! The text description of a scenario (TOML or JSON) and its validation.
//!
//! Unknown keys are errors, so a typo in a world file is reported rather than ignored. Every
//! numeric field is checked; the error names the field, e.g. `movers[2].speed`.

use serde::{Deserialize, Serialize};

use crate::error::{CoreError, Result};
use crate::geometry::Pose2;

/// A whole scenario: the world, its movers, the lidar and how the sensor moves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioSpec {
    /// Short name, used for file names.
    pub name: String,
    /// One line on what the scenario tests.
    #[serde(default)]
    pub description: String,
    /// Number of scans to record.
    pub scans: usize,
    /// Seconds between recorded scans; defaults to one lidar revolution (1 / `lidar.rate_hz`).
    #[serde(default)]
    pub scan_interval: Option<f64>,
    /// The lidar model.
    #[serde(default)]
    pub lidar: LidarSpec,
    /// How the sensor moves.
    #[serde(default)]
    pub sensor: SensorSpec,
    /// Opaque walls as polylines.
    #[serde(default)]
    pub walls: Vec<WallSpec>,
    /// Round static obstacles (pillars, bins).
    #[serde(default)]
    pub circles: Vec<CircleSpec>,
    /// Rectangular static obstacles (shelves, machines).
    #[serde(default)]
    pub boxes: Vec<BoxSpec>,
    /// Glass panes, through which beams pass or off which they reflect.
    #[serde(default)]
    pub glass: Vec<GlassSpec>,
    /// People and vehicles.
    #[serde(default)]
    pub movers: Vec<MoverSpec>,
}

/// How faithful to a real scanner the simulated lidar is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum NoiseModel {
    /// Exact geometry and poses, Gaussian range noise of `noise_std`, independent dropouts of
    /// `dropout`: the simulator as it always was (the same scans for the same seed).
    #[default]
    Ideal,
    /// A real scanner's faults on top (see [`crate::sim::realistic`]): range noise that grows
    /// with range and incidence, mixed pixels at depth edges, angular jitter, dropouts that depend
    /// on reflectivity, range and incidence, intermittent glass, and logged poses that drift like
    /// wheel odometry. `noise_std` is not used (the model has its own); `dropout` stays the floor
    /// of the dropout probability.
    Realistic,
}

impl NoiseModel {
    /// Both models, by name.
    pub const ALL: [NoiseModel; 2] = [NoiseModel::Ideal, NoiseModel::Realistic];

    /// The name used in world files and on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            NoiseModel::Ideal => "ideal",
            NoiseModel::Realistic => "realistic",
        }
    }

    /// The model called `name` (`ideal` or `realistic`); the error names `field`.
    pub fn parse(name: &str, field: &str) -> Result<Self> {
        Self::ALL.into_iter().find(|m| m.as_str() == name).ok_or_else(|| CoreError::Config {
            source_name: field.to_string(),
            message: format!("unknown noise model {name:?}; expected \"ideal\" or \"realistic\""),
        })
    }
}

/// The lidar model; the defaults are the SICK LD-OEM 1000 at 10 Hz, 360° at 0.5°.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LidarSpec {
    /// Field of view in degrees, centred on the sensor's heading (360 for a full turn).
    pub fov_deg: f64,
    /// Angle between beams in degrees.
    pub step_deg: f64,
    /// Revolutions per second.
    pub rate_hz: f64,
    /// Shortest valid range in metres.
    pub range_min: f64,
    /// Maximum range in metres; beyond it there is no return.
    pub range_max: f64,
    /// Standard deviation of the Gaussian range noise in metres.
    pub noise_std: f64,
    /// Probability that a beam returns nothing.
    pub dropout: f64,
    /// `"ideal"` (the default) or `"realistic"` (see [`NoiseModel`]).
    pub noise: NoiseModel,
}

impl Default for LidarSpec {
    fn default() -> Self {
        Self {
            fov_deg: 360.0,
            step_deg: 0.5,
            rate_hz: 10.0,
            range_min: 0.1,
            range_max: 30.0,
            noise_std: 0.01,
            dropout: 0.002,
            noise: NoiseModel::Ideal,
        }
    }
}

/// How the sensor moves from scan to scan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorSpec {
    /// Pose [x, y, theta (rad)] of the first scan, used as is when `path` is empty.
    pub pose: [f64; 3],
    /// Waypoints of a scripted path; empty for a fixed or commanded sensor.
    pub path: Vec<[f64; 2]>,
    /// Speed along the path in m/s.
    pub speed: f64,
    /// Heading relative to the path's tangent (radians); the sensor faces along the path.
    pub heading_offset: f64,
    /// A polygon [[x, y], ...] in the laser frame (metres, x forward): a part of the robot's own
    /// body that the lidar sees, at close range in every scan, moving with the sensor. Its returns
    /// are labelled static structure. Empty (the default) for none. The laser must lie outside it.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub body: Vec<[f64; 2]>,
}

impl SensorSpec {
    /// Where a commanded robot starts: the first point of the scripted path facing +x, or
    /// `pose` when there is no path.
    pub fn start_pose(&self) -> Pose2 {
        match self.path.first() {
            Some(&[x, y]) => Pose2::new(x, y, 0.0),
            None => Pose2::new(self.pose[0], self.pose[1], self.pose[2]),
        }
    }
}

impl Default for SensorSpec {
    fn default() -> Self {
        Self { pose: [0.0; 3], path: Vec::new(), speed: 0.0, heading_offset: 0.0, body: Vec::new() }
    }
}

/// Reflectivity fields: the diffuse reflectance (0..1, 0.9 for white paper, 0.05 for black
/// cloth) of a surface at the lidar's wavelength. Used by the realistic model only (dark surfaces
/// drop out sooner); `None` for the model's default for that kind of surface.
pub type Reflectivity = Option<f64>;

/// An opaque wall.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WallSpec {
    /// Corner points, at least two.
    pub points: Vec<[f64; 2]>,
    /// Whether the last point joins the first.
    #[serde(default)]
    pub closed: bool,
    /// Diffuse reflectance 0..1 (see [`Reflectivity`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reflectivity: Reflectivity,
}

/// A round obstacle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CircleSpec {
    /// Centre [x, y].
    pub center: [f64; 2],
    /// Radius in metres.
    pub radius: f64,
    /// Diffuse reflectance 0..1 (see [`Reflectivity`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reflectivity: Reflectivity,
}

/// A rectangular obstacle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxSpec {
    /// Centre [x, y].
    pub center: [f64; 2],
    /// Width and depth [w, h] in metres.
    pub size: [f64; 2],
    /// Rotation in degrees.
    #[serde(default)]
    pub angle_deg: f64,
    /// Diffuse reflectance 0..1 (see [`Reflectivity`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reflectivity: Reflectivity,
}

/// A glass pane: a beam that meets it passes through with `pass_prob`, comes back as a spurious
/// mirrored return with `reflect_prob`, and otherwise returns from the glass itself.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GlassSpec {
    /// Corner points of the pane, at least two.
    pub points: Vec<[f64; 2]>,
    /// Probability that a beam passes through.
    #[serde(default = "default_pass")]
    pub pass_prob: f64,
    /// Probability that a beam is reflected (a ghost return behind the pane).
    #[serde(default = "default_reflect")]
    pub reflect_prob: f64,
}

fn default_pass() -> f64 {
    0.7
}
fn default_reflect() -> f64 {
    0.2
}

/// What a mover is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MoverKind {
    /// A person: two swinging legs or one body circle.
    Person,
    /// A cart or vehicle: a box facing along its path.
    Cart,
}

/// How a person's body appears to the lidar.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Body {
    /// Two legs that swing with the gait (a lidar at knee height).
    #[default]
    Legs,
    /// One circle (a lidar at torso height).
    Circle,
}

/// What a mover does at the end of its path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum EndMode {
    /// Stand still at the last waypoint.
    #[default]
    Stop,
    /// Start again from the first waypoint (for closed paths).
    Loop,
    /// Walk back along the path, and again, with a U-turn at each end (see [`MoverSpec::turn`]).
    Pingpong,
}

/// Which way a pingpong mover makes its U-turns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum TurnSide {
    /// Turn to the left of the way it walks.
    #[default]
    Left,
    /// Turn to the right.
    Right,
}

/// A person or vehicle moving along a smooth path through waypoints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MoverSpec {
    /// Person or cart.
    pub kind: MoverKind,
    /// A name for reports.
    #[serde(default)]
    pub name: String,
    /// Legs or body circle, for a person.
    #[serde(default)]
    pub body: Body,
    /// Waypoints; one waypoint and speed 0 is a person standing still.
    pub path: Vec<[f64; 2]>,
    /// Mean speed in m/s: people 0 or 0.3..1.8, carts up to 3.
    #[serde(default)]
    pub speed: f64,
    /// Time in seconds at which the mover sets off; it stands at the first waypoint before.
    #[serde(default)]
    pub start: f64,
    /// What happens at the end of the path.
    #[serde(default)]
    pub end: EndMode,
    /// The side of a pingpong mover's U-turns (half circles of 0.5 m for people, 1 m for carts,
    /// beyond the ends of the path); choose the side with room.
    #[serde(default)]
    pub turn: TurnSide,
    /// Cart footprint [length, width] in metres.
    #[serde(default = "default_cart_size")]
    pub size: [f64; 2],
    /// Amplitude in metres of a weave across the path, so that people do not walk on rails.
    #[serde(default)]
    pub wander: f64,
    /// How far (metres) the seed may move each interior waypoint.
    #[serde(default = "default_jitter")]
    pub jitter: f64,
    /// Diffuse reflectance 0..1 of clothes or paint (see [`Reflectivity`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reflectivity: Reflectivity,
}

fn default_cart_size() -> [f64; 2] {
    [1.2, 0.7]
}
fn default_jitter() -> f64 {
    0.2
}

impl ScenarioSpec {
    /// Parses a TOML description; `source` names it in errors.
    pub fn from_toml(text: &str, source: &str) -> Result<Self> {
        let spec: Self = toml::from_str(text).map_err(|e| world_err(source, e.to_string()))?;
        spec.validate(source)?;
        Ok(spec)
    }

    /// Parses a JSON description; `source` names it in errors.
    pub fn from_json(text: &str, source: &str) -> Result<Self> {
        let spec: Self = serde_json::from_str(text).map_err(|e| world_err(source, e.to_string()))?;
        spec.validate(source)?;
        Ok(spec)
    }

    /// The description as JSON (for the truth file).
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }

    /// The same scenario with the lidar's noise model replaced (a per-run override of the world
    /// file's `lidar.noise`).
    pub fn with_noise(mut self, noise: NoiseModel) -> Self {
        self.lidar.noise = noise;
        self
    }

    /// The seconds between recorded scans.
    pub fn interval(&self) -> f64 {
        self.scan_interval.unwrap_or(1.0 / self.lidar.rate_hz)
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self, source: &str) -> Result<()> {
        let check = Checker { source };
        if self.scans == 0 {
            return Err(world_err(source, "scans must be at least 1".into()));
        }
        if let Some(dt) = self.scan_interval {
            check.range("scan_interval", dt, 1e-3, 3600.0)?;
        }
        let l = &self.lidar;
        check.range("lidar.fov_deg", l.fov_deg, 1.0, 360.0)?;
        check.range("lidar.step_deg", l.step_deg, 0.01, 10.0)?;
        check.range("lidar.rate_hz", l.rate_hz, 0.1, 100.0)?;
        check.range("lidar.range_min", l.range_min, 0.0, 10.0)?;
        check.range("lidar.range_max", l.range_max, l.range_min + 0.1, 1000.0)?;
        check.range("lidar.noise_std", l.noise_std, 0.0, 1.0)?;
        check.range("lidar.dropout", l.dropout, 0.0, 1.0)?;
        for (i, v) in self.sensor.pose.iter().enumerate() {
            check.finite(&format!("sensor.pose[{i}]"), *v)?;
        }
        check.points("sensor.path", &self.sensor.path, 0)?;
        check.range("sensor.speed", self.sensor.speed, 0.0, 5.0)?;
        check.finite("sensor.heading_offset", self.sensor.heading_offset)?;
        check.body("sensor.body", &self.sensor.body)?;
        for (i, w) in self.walls.iter().enumerate() {
            check.points(&format!("walls[{i}].points"), &w.points, 2)?;
            check.reflectivity(&format!("walls[{i}].reflectivity"), w.reflectivity)?;
        }
        for (i, c) in self.circles.iter().enumerate() {
            check.points(&format!("circles[{i}].center"), &[c.center], 1)?;
            check.range(&format!("circles[{i}].radius"), c.radius, 1e-3, 100.0)?;
            check.reflectivity(&format!("circles[{i}].reflectivity"), c.reflectivity)?;
        }
        for (i, b) in self.boxes.iter().enumerate() {
            check.points(&format!("boxes[{i}].center"), &[b.center], 1)?;
            check.range(&format!("boxes[{i}].size[0]"), b.size[0], 1e-3, 1000.0)?;
            check.range(&format!("boxes[{i}].size[1]"), b.size[1], 1e-3, 1000.0)?;
            check.finite(&format!("boxes[{i}].angle_deg"), b.angle_deg)?;
            check.reflectivity(&format!("boxes[{i}].reflectivity"), b.reflectivity)?;
        }
        for (i, g) in self.glass.iter().enumerate() {
            check.points(&format!("glass[{i}].points"), &g.points, 2)?;
            check.range(&format!("glass[{i}].pass_prob"), g.pass_prob, 0.0, 1.0)?;
            check.range(&format!("glass[{i}].reflect_prob"), g.reflect_prob, 0.0, 1.0)?;
            if g.pass_prob + g.reflect_prob > 1.0 + 1e-12 {
                return Err(world_err(
                    source,
                    format!("glass[{i}]: pass_prob + reflect_prob must not exceed 1"),
                ));
            }
        }
        for (i, m) in self.movers.iter().enumerate() {
            let name = format!("movers[{i}]");
            check.points(&format!("{name}.path"), &m.path, 1)?;
            let top = match m.kind {
                MoverKind::Person => 1.8,
                MoverKind::Cart => 3.0,
            };
            check.range(&format!("{name}.speed"), m.speed, 0.0, top)?;
            check.range(&format!("{name}.start"), m.start, 0.0, 1e6)?;
            check.range(&format!("{name}.wander"), m.wander, 0.0, 2.0)?;
            check.range(&format!("{name}.jitter"), m.jitter, 0.0, 2.0)?;
            check.range(&format!("{name}.size[0]"), m.size[0], 0.05, 20.0)?;
            check.range(&format!("{name}.size[1]"), m.size[1], 0.05, 20.0)?;
            check.reflectivity(&format!("{name}.reflectivity"), m.reflectivity)?;
        }
        Ok(())
    }
}

fn world_err(source: &str, message: String) -> CoreError {
    CoreError::World { source_name: source.to_string(), message }
}

struct Checker<'a> {
    source: &'a str,
}

impl Checker<'_> {
    fn finite(&self, field: &str, v: f64) -> Result<()> {
        if v.is_finite() {
            Ok(())
        } else {
            Err(world_err(self.source, format!("{field} = {v} is not finite")))
        }
    }

    fn range(&self, field: &str, v: f64, lo: f64, hi: f64) -> Result<()> {
        self.finite(field, v)?;
        if v < lo || v > hi {
            return Err(world_err(self.source, format!("{field} = {v} must be in [{lo}, {hi}]")));
        }
        Ok(())
    }

    fn reflectivity(&self, field: &str, v: Reflectivity) -> Result<()> {
        v.map_or(Ok(()), |v| self.range(field, v, 0.0, 1.0))
    }

    /// A body polygon: none, or at least 3 finite points within 5 m of the laser, which must not
    /// lie inside it (every beam would end on the robot).
    fn body(&self, field: &str, points: &[[f64; 2]]) -> Result<()> {
        if points.is_empty() {
            return Ok(());
        }
        self.points(field, points, 3)?;
        for (i, p) in points.iter().enumerate() {
            let r = p[0].hypot(p[1]);
            if r > 5.0 {
                return Err(world_err(self.source, format!("{field}[{i}] is {r} m from the laser; at most 5 m")));
            }
        }
        if polygon_contains_origin(points) {
            return Err(world_err(
                self.source,
                format!("{field}: the laser (the origin of the laser frame) lies inside the body polygon"),
            ));
        }
        Ok(())
    }

    fn points(&self, field: &str, points: &[[f64; 2]], min: usize) -> Result<()> {
        if points.len() < min {
            return Err(world_err(
                self.source,
                format!("{field} needs at least {min} points, has {}", points.len()),
            ));
        }
        for (i, p) in points.iter().enumerate() {
            self.finite(&format!("{field}[{i}][0]"), p[0])?;
            self.finite(&format!("{field}[{i}][1]"), p[1])?;
        }
        Ok(())
    }
}

/// Whether (0, 0) lies inside the closed polygon (even-odd rule, a point on an edge counts).
fn polygon_contains_origin(points: &[[f64; 2]]) -> bool {
    let mut inside = false;
    let n = points.len();
    for i in 0..n {
        let (a, b) = (points[i], points[(i + 1) % n]);
        // On the edge: collinear with it and between its ends.
        let cross = a[0] * b[1] - a[1] * b[0];
        let dot = a[0] * b[0] + a[1] * b[1];
        if cross.abs() < 1e-12 && dot <= 0.0 {
            return true;
        }
        if (a[1] > 0.0) != (b[1] > 0.0) {
            let x = a[0] + (0.0 - a[1]) * (b[0] - a[0]) / (b[1] - a[1]);
            if x > 0.0 {
                inside = !inside;
            }
        }
    }
    inside
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_commanded_robot_starts_at_the_pose_or_the_path_s_first_point() {
        let mut sensor = SensorSpec { pose: [1.0, 2.0, 0.5], ..SensorSpec::default() };
        assert_eq!(sensor.start_pose(), Pose2::new(1.0, 2.0, 0.5));
        sensor.path = vec![[3.0, 4.0], [5.0, 4.0]];
        assert_eq!(sensor.start_pose(), Pose2::new(3.0, 4.0, 0.0));
    }

    #[test]
    fn minimal_toml_parses_with_defaults() {
        let spec = ScenarioSpec::from_toml("name = \"a\"\nscans = 3\n", "t.toml").expect("parses");
        assert_eq!(spec.lidar.step_deg, 0.5);
        assert!((spec.interval() - 0.1).abs() < 1e-12);
    }

    #[test]
    fn errors_name_source_line_and_field() {
        let err = ScenarioSpec::from_toml("name = \"a\"\nscans = 3\nbogus = 1\n", "w.toml")
            .expect_err("unknown key");
        let msg = err.to_string();
        assert!(msg.contains("w.toml") && msg.contains("bogus") && msg.contains("line 3"), "{msg}");
        let text = "name = \"a\"\nscans = 3\n[[movers]]\nkind = \"person\"\npath = [[0.0, 0.0]]\nspeed = 2.5\n";
        let msg = ScenarioSpec::from_toml(text, "w.toml").expect_err("too fast").to_string();
        assert!(msg.contains("movers[0].speed"), "{msg}");
    }

    #[test]
    fn json_is_accepted_and_glass_probabilities_checked() {
        let text = r#"{"name": "g", "scans": 2, "glass": [{"points": [[0,0],[1,0]], "pass_prob": 0.9, "reflect_prob": 0.2}]}"#;
        let msg = ScenarioSpec::from_json(text, "g.json").expect_err("sum > 1").to_string();
        assert!(msg.contains("glass[0]"), "{msg}");
    }

    #[test]
    fn noise_model_defaults_to_ideal_and_is_named_in_errors() {
        let spec = ScenarioSpec::from_toml("name = \"a\"\nscans = 3\n", "t.toml").expect("parses");
        assert_eq!(spec.lidar.noise, NoiseModel::Ideal);
        let spec = ScenarioSpec::from_toml("name = \"a\"\nscans = 3\n[lidar]\nnoise = \"realistic\"\n", "t.toml")
            .expect("parses");
        assert_eq!(spec.lidar.noise, NoiseModel::Realistic);
        assert_eq!(spec.clone().with_noise(NoiseModel::Ideal).lidar.noise, NoiseModel::Ideal);
        // It survives the round trip through the truth file's JSON.
        assert_eq!(ScenarioSpec::from_json(&spec.to_json(), "j").expect("json").lidar.noise, NoiseModel::Realistic);
        let msg = ScenarioSpec::from_toml("name = \"a\"\nscans = 3\n[lidar]\nnoise = \"fuzzy\"\n", "t.toml")
            .expect_err("unknown model")
            .to_string();
        assert!(msg.contains("t.toml") && msg.contains("noise") && msg.contains("realistic"), "{msg}");
        assert_eq!(NoiseModel::parse("realistic", "noise").expect("known"), NoiseModel::Realistic);
        let msg = NoiseModel::parse("Realistic", "--noise").expect_err("case matters").to_string();
        assert!(msg.contains("--noise") && msg.contains("Realistic"), "{msg}");
    }

    #[test]
    fn reflectivity_and_body_are_checked() {
        let base = "name = \"a\"\nscans = 3\n";
        let bright = format!("{base}[[walls]]\npoints = [[0.0, 0.0], [1.0, 0.0]]\nreflectivity = 1.5\n");
        let msg = ScenarioSpec::from_toml(&bright, "w").expect_err("too bright").to_string();
        assert!(msg.contains("walls[0].reflectivity"), "{msg}");
        let msg = ScenarioSpec::from_toml(
            &format!("{base}[[movers]]\nkind = \"person\"\npath = [[0.0, 0.0]]\nreflectivity = nan\n"),
            "w",
        )
        .expect_err("nan")
        .to_string();
        assert!(msg.contains("movers[0].reflectivity"), "{msg}");
        let ok = format!("{base}[sensor]\nbody = [[0.2, 0.1], [0.3, 0.1], [0.3, 0.2]]\n");
        assert_eq!(ScenarioSpec::from_toml(&ok, "w").expect("valid").sensor.body.len(), 3);
        for (body, what) in [
            ("[[0.2, 0.1], [0.3, 0.1]]", "at least 3"),
            ("[[-0.2, -0.2], [0.2, -0.2], [0.2, 0.2], [-0.2, 0.2]]", "inside"),
            ("[[0.0, 0.0], [0.2, 0.0], [0.2, 0.2]]", "inside"),
            ("[[9.0, 0.0], [9.2, 0.0], [9.2, 0.2]]", "5 m"),
        ] {
            let msg = ScenarioSpec::from_toml(&format!("{base}[sensor]\nbody = {body}\n"), "w")
                .expect_err(what)
                .to_string();
            assert!(msg.contains("sensor.body") && msg.contains(what), "{body}: {msg}");
        }
    }
}
