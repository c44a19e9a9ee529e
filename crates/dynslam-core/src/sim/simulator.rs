//! The simulator: scans of a scenario with the ground truth of every beam.

use std::collections::VecDeque;

use nalgebra::{Isometry2, Point2, Vector2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::error::{CoreError, Result};
use crate::geometry::{wrap_angle, Pose2};
use crate::sim::lidar::Lidar;
use crate::sim::mover::Mover;
use crate::sim::path::SmoothPath;
use crate::sim::raycast::{nearest_hit, polyline, Obstacle, Shape, Surface};
use crate::sim::spec::ScenarioSpec;

/// Beam label: no return (dropout or nothing within range).
pub const LABEL_NO_RETURN: i32 = -2;
/// Beam label: walls, static obstacles, or the surface of a glass pane.
pub const LABEL_STATIC: i32 = -1;
/// Beam label: a spurious return, mirrored off glass.
pub const LABEL_SPURIOUS: i32 = -3;

/// Most glass panes a beam may cross or bounce off before it is given up as lost.
const MAX_GLASS_EVENTS: usize = 4;

/// The truth about one mover in one scan.
#[derive(Debug, Clone, PartialEq)]
pub struct MoverState {
    /// The mover's id (its index in the scenario).
    pub id: usize,
    /// Centre and heading.
    pub pose: Pose2,
    /// Velocity in m/s.
    pub velocity: Vector2<f64>,
    /// Number of beams that returned from it.
    pub hits: usize,
    /// Centroid of those returns (with their noise), if any.
    pub hit_centroid: Option<Point2<f64>>,
}

/// One simulated scan.
#[derive(Debug, Clone, PartialEq)]
pub struct SimScan {
    /// 0-based index.
    pub index: usize,
    /// Time in seconds.
    pub stamp: f64,
    /// The laser pose.
    pub pose: Pose2,
    /// One range per beam; `range_max` where there is no return.
    pub ranges: Vec<f64>,
    /// One label per beam: a mover id (>= 0) or one of the `LABEL_*` constants.
    pub labels: Vec<i32>,
    /// Every mover's state at the scan's time.
    pub movers: Vec<MoverState>,
}

/// How the sensor's pose is set.
#[derive(Debug, Clone)]
enum SensorMotion {
    /// Fixed, or commanded from outside through [`Simulator::set_pose`] / [`Simulator::command`].
    Held(Pose2),
    /// Along a path at a constant speed.
    Scripted { path: SmoothPath, speed: f64, heading_offset: f64 },
}

/// Produces the scans of a scenario, one at a time, reproducibly for a seed.
#[derive(Debug, Clone)]
pub struct Simulator {
    spec: ScenarioSpec,
    lidar: Lidar,
    angles: Vec<f64>,
    statics: Vec<Obstacle>,
    movers: Vec<Mover>,
    sensor: SensorMotion,
    interval: f64,
    next_index: usize,
    rng: ChaCha8Rng,
    noise: Normal<f64>,
    /// The robot's radius when the movers give way to it (see [`Simulator::set_give_way`]).
    give_way: Option<f64>,
    /// Recent (time, position) of the commanded robot, for the movers' reaction delay.
    robot_history: VecDeque<(f64, Point2<f64>)>,
}

/// Seconds of the robot's positions kept for the movers' reaction delays.
const ROBOT_HISTORY: f64 = 2.0;

impl Simulator {
    /// A simulator for a validated scenario and a seed.
    pub fn new(spec: ScenarioSpec, seed: u64) -> Result<Self> {
        spec.validate(&spec.name)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let lidar = Lidar::from_spec(&spec.lidar);
        let mut statics = Vec::new();
        for w in &spec.walls {
            statics.extend(polyline(&w.points, w.closed, Surface::Static));
        }
        for c in &spec.circles {
            statics.push(Obstacle {
                placement: Isometry2::translation(c.center[0], c.center[1]),
                shape: Shape::Ball(c.radius),
                surface: Surface::Static,
            });
        }
        for b in &spec.boxes {
            statics.push(Obstacle {
                placement: Isometry2::new(Vector2::new(b.center[0], b.center[1]), b.angle_deg.to_radians()),
                shape: Shape::Cuboid(Vector2::new(b.size[0] / 2.0, b.size[1] / 2.0)),
                surface: Surface::Static,
            });
        }
        for g in &spec.glass {
            let surface = Surface::Glass { pass: g.pass_prob, reflect: g.reflect_prob };
            statics.extend(polyline(&g.points, false, surface));
        }
        let movers = spec.movers.iter().enumerate().map(|(i, m)| Mover::new(i, m, &mut rng)).collect();
        let s = &spec.sensor;
        let sensor = if s.path.len() >= 2 && s.speed > 0.0 {
            SensorMotion::Scripted { path: SmoothPath::new(&s.path), speed: s.speed, heading_offset: s.heading_offset }
        } else {
            SensorMotion::Held(Pose2::new(s.pose[0], s.pose[1], s.pose[2]))
        };
        let noise = Normal::new(0.0, spec.lidar.noise_std).map_err(|e| CoreError::OutOfRange {
            field: "lidar.noise_std".into(),
            value: spec.lidar.noise_std,
            expected: e.to_string(),
        })?;
        Ok(Self {
            interval: spec.interval(),
            angles: lidar.angles(),
            lidar,
            statics,
            movers,
            sensor,
            next_index: 0,
            rng,
            noise,
            spec,
            give_way: None,
            robot_history: VecDeque::new(),
        })
    }

    /// The scenario this simulator runs.
    pub fn spec(&self) -> &ScenarioSpec {
        &self.spec
    }

    /// The lidar model.
    pub fn lidar(&self) -> &Lidar {
        &self.lidar
    }

    /// Beam angles in the sensor frame.
    pub fn angles(&self) -> &[f64] {
        &self.angles
    }

    /// Seconds between scans.
    pub fn interval(&self) -> f64 {
        self.interval
    }

    /// Index of the scan the next call to [`Simulator::next_scan`] returns.
    pub fn next_index(&self) -> usize {
        self.next_index
    }

    /// Whether the scenario's scans are all produced.
    pub fn finished(&self) -> bool {
        self.next_index >= self.spec.scans
    }

    /// The sensor pose at the next scan.
    pub fn sensor_pose(&self) -> Pose2 {
        self.sensor_pose_at(self.next_index as f64 * self.interval)
    }

    /// Holds the sensor at `pose` from now on (a commanded robot whose pose comes from outside).
    pub fn set_pose(&mut self, pose: Pose2) -> Result<()> {
        self.sensor = SensorMotion::Held(pose.checked("sensor pose")?);
        Ok(())
    }

    /// Moves the sensor for `dt` seconds with the body-frame twist (vx, vy, ω) of a holonomic
    /// robot, integrated exactly for a constant twist.
    pub fn command(&mut self, vx: f64, vy: f64, omega: f64, dt: f64) -> Result<Pose2> {
        for (field, v) in [("vx", vx), ("vy", vy), ("omega", omega), ("dt", dt)] {
            crate::error::finite(field, v)?;
        }
        let p = self.sensor_pose();
        let (dx, dy) = if omega.abs() < 1e-9 {
            (vx * dt, vy * dt)
        } else {
            let th = omega * dt;
            let (s, c) = th.sin_cos();
            ((vx * s - vy * (1.0 - c)) / omega, (vx * (1.0 - c) + vy * s) / omega)
        };
        let next = p.compose(&Pose2::new(dx, dy, omega * dt));
        self.sensor = SensorMotion::Held(next);
        Ok(next)
    }

    fn sensor_pose_at(&self, t: f64) -> Pose2 {
        match &self.sensor {
            SensorMotion::Held(p) => *p,
            SensorMotion::Scripted { path, speed, heading_offset } => {
                let (p, tangent) = path.at(speed * t);
                Pose2::new(p.x, p.y, wrap_angle(tangent.y.atan2(tangent.x) + heading_offset))
            }
        }
    }

    /// The next scan, or `None` once the scenario's scans are all produced.
    pub fn next_scan(&mut self) -> Option<SimScan> {
        if self.finished() {
            return None;
        }
        Some(self.step())
    }

    /// The next scan regardless of the scenario's scan count (for closed-loop runs).
    pub fn step(&mut self) -> SimScan {
        let index = self.next_index;
        let stamp = index as f64 * self.interval;
        let pose = self.sensor_pose_at(stamp);
        self.next_index += 1;
        self.give_way_to(stamp, pose.position());
        self.scan_at(index, stamp, pose)
    }

    /// Makes the movers give way to a commanded robot of `robot_radius` (m), as people and
    /// drivers in a hall do: each sees the robot after its reaction time, slows down and stands
    /// short of it where it is in its way, and walks on when the way is clear or its patience is
    /// over. `None` (the default) keeps them oblivious: they walk their schedule through the
    /// robot, the worst case. A scripted sensor is never given way to.
    pub fn set_give_way(&mut self, robot_radius: Option<f64>) -> Result<()> {
        if let Some(r) = robot_radius {
            if !(r.is_finite() && (0.0..=5.0).contains(&r)) {
                return Err(CoreError::OutOfRange { field: "robot_radius".into(), value: r, expected: "0..=5 m".into() });
            }
        }
        self.give_way = robot_radius;
        Ok(())
    }

    fn give_way_to(&mut self, stamp: f64, robot: Point2<f64>) {
        let Some(radius) = self.give_way else { return };
        if !matches!(self.sensor, SensorMotion::Held(_)) {
            return;
        }
        self.robot_history.push_back((stamp, robot));
        while self.robot_history.front().is_some_and(|(t, _)| *t < stamp - ROBOT_HISTORY) {
            self.robot_history.pop_front();
        }
        for m in &mut self.movers {
            let seen_at = stamp - m.reaction();
            let seen = self
                .robot_history
                .iter()
                .rev()
                .find(|(t, _)| *t <= seen_at + 1e-9)
                .or(self.robot_history.front())
                .map_or(robot, |(_, p)| *p);
            m.give_way(stamp, self.interval, seen, radius);
        }
    }

    /// The bounding box (min, max corners) of the static world, or `None` for an empty world.
    pub fn static_bounds(&self) -> Option<(Point2<f64>, Point2<f64>)> {
        use parry2d_f64::bounding_volume::BoundingVolume;
        let mut boxes = self.statics.iter().map(|o| o.aabb());
        let first = boxes.next()?;
        let all = boxes.fold(first, |acc, b| acc.merged(&b));
        Some((all.mins, all.maxs))
    }

    /// Distance from the centre of every cell of a grid to the nearest static obstacle (walls,
    /// boxes, circles and glass; 0 inside a solid one): the ground truth that planners and
    /// exploration are measured against. Cells are row-major with row 0 at the bottom, cell
    /// (ix, iy) centred on `origin + resolution * (ix + 0.5, iy + 0.5)`.
    pub fn static_clearance(&self, origin: Point2<f64>, width: usize, height: usize, resolution: f64) -> Result<Vec<f32>> {
        crate::error::finite("origin.x", origin.x)?;
        crate::error::finite("origin.y", origin.y)?;
        if !(resolution.is_finite() && resolution > 0.0) {
            return Err(CoreError::OutOfRange { field: "resolution".into(), value: resolution, expected: "> 0".into() });
        }
        const MAX_CELLS: usize = 50_000_000;
        if width == 0 || height == 0 || width.saturating_mul(height) > MAX_CELLS {
            return Err(CoreError::OutOfRange {
                field: "width * height".into(),
                value: width as f64 * height as f64,
                expected: format!("between 1 and {MAX_CELLS} cells"),
            });
        }
        let mut out = Vec::with_capacity(width * height);
        for iy in 0..height {
            for ix in 0..width {
                let p = origin + Vector2::new(ix as f64 + 0.5, iy as f64 + 0.5) * resolution;
                let d = self.statics.iter().map(|o| o.distance_to_point(p)).fold(f64::INFINITY, f64::min);
                out.push(d.min(f64::from(f32::MAX)) as f32);
            }
        }
        Ok(out)
    }

    /// Every obstacle at time `t`: the static ones, then the movers' shapes.
    pub fn obstacles_at(&self, t: f64) -> Vec<Obstacle> {
        let mut obstacles = self.statics.clone();
        for m in &self.movers {
            for (placement, shape) in m.shapes(t) {
                obstacles.push(Obstacle { placement, shape, surface: Surface::Mover(m.id) });
            }
        }
        obstacles
    }

    fn scan_at(&mut self, index: usize, stamp: f64, pose: Pose2) -> SimScan {
        let obstacles = self.obstacles_at(stamp);
        let origin = pose.position();
        let n = self.angles.len();
        let mut ranges = Vec::with_capacity(n);
        let mut labels = Vec::with_capacity(n);
        let mut sums = vec![(0usize, Vector2::zeros()); self.movers.len()];
        for k in 0..n {
            let a = pose.theta + self.angles[k];
            let dir = Vector2::new(a.cos(), a.sin());
            let (range, label) = self.trace(&obstacles, origin, dir);
            let valid = range.is_finite() && range > self.lidar.range_min && range < self.lidar.range_max;
            if valid && self.rng.random::<f64>() >= self.lidar.dropout {
                let noisy = range + self.noise.sample(&mut self.rng);
                if noisy > self.lidar.range_min && noisy < self.lidar.range_max {
                    if let Ok(id) = usize::try_from(label) {
                        sums[id].0 += 1;
                        sums[id].1 += (origin + dir * noisy).coords;
                    }
                    ranges.push(noisy);
                    labels.push(label);
                    continue;
                }
            }
            ranges.push(self.lidar.range_max);
            labels.push(LABEL_NO_RETURN);
        }
        let movers = self
            .movers
            .iter()
            .zip(&sums)
            .map(|(m, (hits, sum))| MoverState {
                id: m.id,
                pose: m.pose(stamp),
                velocity: m.velocity(stamp),
                hits: *hits,
                hit_centroid: (*hits > 0).then(|| Point2::from(sum / *hits as f64)),
            })
            .collect();
        SimScan { index, stamp, pose, ranges, labels, movers }
    }

    /// Follows one beam through glass panes; returns its range and label.
    fn trace(&mut self, obstacles: &[Obstacle], origin: Point2<f64>, dir: Vector2<f64>) -> (f64, i32) {
        let max = self.lidar.range_max;
        let (mut from, mut dir, mut travelled, mut skip) = (origin, dir, 0.0, None);
        let mut mirrored = false;
        for _ in 0..=MAX_GLASS_EVENTS {
            let Some(hit) = nearest_hit(obstacles, from, dir, max - travelled, skip) else {
                return (f64::INFINITY, LABEL_NO_RETURN);
            };
            let range = travelled + hit.range;
            let obstacle = obstacles[hit.obstacle];
            let label = match obstacle.surface {
                Surface::Static => LABEL_STATIC,
                Surface::Mover(id) => id as i32,
                Surface::Glass { pass, reflect } => {
                    let roll: f64 = self.rng.random();
                    if roll < pass + reflect {
                        // Through the pane, or mirrored off it: either way the beam goes on.
                        from += dir * hit.range;
                        if roll >= pass {
                            let normal = obstacle.segment_normal().unwrap_or_else(Vector2::zeros);
                            dir -= 2.0 * dir.dot(&normal) * normal;
                            mirrored = true;
                        }
                        travelled = range;
                        skip = Some(hit.obstacle);
                        continue;
                    }
                    LABEL_STATIC
                }
            };
            // A mirrored beam reports its whole path as a range: a ghost behind the pane.
            return (range, if mirrored { LABEL_SPURIOUS } else { label });
        }
        (f64::INFINITY, LABEL_NO_RETURN)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::spec::ScenarioSpec;

    fn room(extra: &str) -> ScenarioSpec {
        let text = format!(
            "name = \"room\"\nscans = 5\n[lidar]\nnoise_std = 0.0\ndropout = 0.0\n\
             [[walls]]\npoints = [[-5.0, -5.0], [5.0, -5.0], [5.0, 5.0], [-5.0, 5.0]]\nclosed = true\n{extra}"
        );
        ScenarioSpec::from_toml(&text, "room").expect("valid")
    }

    #[test]
    fn static_clearance_measures_the_distance_to_walls_and_boxes() {
        let sim = Simulator::new(room("[[boxes]]\ncenter = [2.0, 0.0]\nsize = [1.0, 1.0]"), 0).expect("sim");
        let (lo, hi) = sim.static_bounds().expect("walls");
        assert!((lo - Point2::new(-5.0, -5.0)).norm() < 1e-9 && (hi - Point2::new(5.0, 5.0)).norm() < 1e-9);
        // 10 x 10 cells of 1 m over the room: centres at -4.5 .. 4.5.
        let c = sim.static_clearance(Point2::new(-5.0, -5.0), 10, 10, 1.0).expect("grid");
        let at = |x: f64, y: f64| c[((y + 4.5) as usize) * 10 + (x + 4.5) as usize];
        assert!((at(-4.5, -4.5) - 0.5).abs() < 1e-6);
        assert!((at(-0.5, -0.5) - 2.0).abs() < 1e-6, "{}", at(-0.5, -0.5)); // 2 m to the box's left side
        assert_eq!(at(1.5, -0.5), 0.0); // inside the box
        assert!(sim.static_clearance(Point2::new(0.0, 0.0), 0, 3, 1.0).is_err());
        assert!(sim.static_clearance(Point2::new(f64::NAN, 0.0), 3, 3, 1.0).is_err());
        assert!(sim.static_clearance(Point2::new(0.0, 0.0), 3, 3, -1.0).is_err());
    }

    /// A walker along y = 0 from x = -4 towards x = 4, and a robot held at `robot`.
    fn walker_towards(robot: [f64; 2], give_way: bool) -> (Simulator, f64) {
        let extra = "[[movers]]\nkind = \"person\"\npath = [[-4.0, 0.0], [4.0, 0.0]]\nspeed = 1.2\njitter = 0.0\n";
        let mut spec = room(extra);
        spec.scans = 10_000;
        let mut sim = Simulator::new(spec, 3).expect("sim");
        sim.set_pose(Pose2::new(robot[0], robot[1], 0.0)).expect("pose");
        sim.set_give_way(give_way.then_some(0.3)).expect("radius");
        let mut closest = f64::INFINITY;
        for _ in 0..100 {
            let scan = sim.step();
            closest = closest.min((scan.movers[0].pose.position() - Point2::new(robot[0], robot[1])).norm());
        }
        (sim, closest)
    }

    #[test]
    fn movers_stand_short_of_a_robot_in_their_way_and_walk_on_after_their_patience() {
        let (mut sim, closest) = walker_towards([1.0, 0.1], true);
        // It stands about 0.3 m short of where it would touch (0.25 + 0.3 + 0.15 m).
        assert!(closest > 0.25 + 0.3 + 0.1, "{closest}");
        let standing = sim.step().movers[0].clone();
        assert!(standing.velocity.norm() < 0.05, "{:?}", standing.velocity);
        // After its patience it walks on, through the robot that never moved.
        let walked_on = (0..100).map(|_| sim.step()).any(|s| s.movers[0].pose.x > 1.0);
        assert!(walked_on);
        // Oblivious, it walks through; beside its way, it passes without slowing.
        let (_, oblivious) = walker_towards([1.0, 0.1], false);
        assert!(oblivious < 0.15, "{oblivious}");
        let (mut aside, _) = walker_towards([1.0, 1.5], true);
        assert!(aside.step().movers[0].pose.x > 3.0);
    }

    #[test]
    fn movers_go_on_once_the_robot_leaves_their_way() {
        let (mut sim, _) = walker_towards([1.0, 0.0], true);
        sim.set_pose(Pose2::new(1.0, 2.0, 0.0)).expect("pose");
        let scans: Vec<SimScan> = (0..20).map(|_| sim.step()).collect();
        assert!(scans[19].movers[0].velocity.x > 0.9, "{:?}", scans[19].movers[0].velocity);
        assert!(sim.set_give_way(Some(f64::NAN)).is_err());
    }

    #[test]
    fn empty_room_ranges_are_exact() {
        let mut sim = Simulator::new(room(""), 1).expect("sim");
        let scan = sim.next_scan().expect("scan");
        assert_eq!(scan.ranges.len(), 720);
        // Beam 360 points along +x (angle 0), beam 0 along -x, beam 540 along +y.
        assert!((scan.ranges[360] - 5.0).abs() < 1e-12);
        assert!((scan.ranges[0] - 5.0).abs() < 1e-12);
        assert!((scan.ranges[540] - 5.0).abs() < 1e-12);
        // 45°: the corner, 5√2.
        assert!((scan.ranges[450] - 50f64.sqrt()).abs() < 1e-9);
        assert!(scan.labels.iter().all(|&l| l == LABEL_STATIC));
    }

    #[test]
    fn mover_hits_are_labelled_and_centroid_lies_on_it() {
        let extra = "[[movers]]\nkind = \"person\"\nbody = \"circle\"\npath = [[2.0, -3.0], [2.0, 3.0]]\nspeed = 1.0\njitter = 0.0\n";
        let mut sim = Simulator::new(room(extra), 7).expect("sim");
        while let Some(scan) = sim.next_scan() {
            let m = &scan.movers[0];
            assert!(m.hits >= 5, "scan {} has {} hits", scan.index, m.hits);
            let c = m.hit_centroid.expect("centroid");
            assert!((c - m.pose.position()).norm() < crate::sim::mover::BODY_RADIUS);
            assert_eq!(scan.labels.iter().filter(|&&l| l == 0).count(), m.hits);
        }
    }

    #[test]
    fn glass_lets_beams_through_or_mirrors_them() {
        let extra = "[[glass]]\npoints = [[3.0, -5.0], [3.0, 5.0]]\npass_prob = 0.5\nreflect_prob = 0.5\n";
        let mut sim = Simulator::new(room(extra), 2).expect("sim");
        let scan = sim.next_scan().expect("scan");
        // Straight ahead: through (5 m) or mirrored back to the wall behind the sensor (3 + 8).
        let r = scan.ranges[360];
        assert!((r - 5.0).abs() < 1e-9 || (r - 11.0).abs() < 1e-9, "{r}");
        let spurious = scan.labels.iter().filter(|&&l| l == LABEL_SPURIOUS).count();
        assert!(spurious > 20, "{spurious}");
    }

    #[test]
    fn same_seed_same_scans_other_seed_other_noise() {
        let spec = room("");
        let spec = ScenarioSpec { lidar: crate::sim::spec::LidarSpec::default(), ..spec };
        let a = Simulator::new(spec.clone(), 5).expect("sim").next_scan();
        let b = Simulator::new(spec.clone(), 5).expect("sim").next_scan();
        let c = Simulator::new(spec, 6).expect("sim").next_scan();
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn commanded_motion_integrates_the_twist() {
        let mut sim = Simulator::new(room(""), 1).expect("sim");
        let p = sim.command(1.0, 0.0, 0.0, 2.0).expect("finite");
        assert!((p.x - 2.0).abs() < 1e-12 && p.y.abs() < 1e-12);
        // A quarter turn at 1 m/s forward with ω = π/2 ends on a circle of radius 2/π.
        let q = sim.command(1.0, 0.0, std::f64::consts::FRAC_PI_2, 1.0).expect("finite");
        let r = 2.0 / std::f64::consts::PI;
        assert!((q.x - (2.0 + r)).abs() < 1e-9 && (q.y - r).abs() < 1e-9, "{q:?}");
        assert!(sim.command(f64::NAN, 0.0, 0.0, 1.0).is_err());
        assert_eq!(sim.next_scan().map(|s| s.pose), Some(q));
    }
}
