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
use crate::sim::raycast::{nearest_hit, nearest_hit_with_normal, polyline, Obstacle, Shape, Surface};
use crate::sim::realistic::{gauss, incidence, Odometry, OdometryModel, RealisticModel};
use crate::sim::spec::{MoverKind, NoiseModel, ScenarioSpec};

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
    /// The laser pose (the truth).
    pub pose: Pose2,
    /// The laser pose as a robot would log it: with `noise = "realistic"` it drifts like wheel
    /// odometry (see [`crate::sim::realistic::OdometryModel`]); with `"ideal"` it is `pose`.
    /// The first scan's logged pose is its true pose.
    pub logged_pose: Pose2,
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
    /// Reflectivity of each mover's shapes.
    mover_reflectivity: Vec<f64>,
    /// The realistic model's state, `None` for the ideal model.
    realism: Option<Realism>,
    /// The logged poses' odometry, `None` for the ideal model (logged = true pose).
    odometry: Option<Odometry>,
}

/// What the realistic model keeps over a run.
#[derive(Debug, Clone)]
struct Realism {
    model: RealisticModel,
    /// The run's systematic range offset (m).
    bias: f64,
    /// The spot's sub-rays: (position across the spot -1..1, weight).
    spot: Vec<(f64, f64)>,
}

/// Where one sub-ray of a beam's spot ended.
#[derive(Debug, Clone, Copy)]
struct SubHit {
    range: f64,
    label: i32,
    incidence: f64,
    /// Beam-profile weight.
    weight: f64,
    reflectivity: f64,
}

/// What a realistic beam saw before dropout and noise.
#[derive(Debug, Clone, Copy)]
struct Echo {
    range: f64,
    label: i32,
    incidence: f64,
    /// Reflectivity times the fraction of the spot that returned it.
    rho: f64,
}

/// Seconds of the robot's positions kept for the movers' reaction delays.
const ROBOT_HISTORY: f64 = 2.0;

impl Simulator {
    /// A simulator for a validated scenario and a seed.
    pub fn new(spec: ScenarioSpec, seed: u64) -> Result<Self> {
        spec.validate(&spec.name)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let lidar = Lidar::from_spec(&spec.lidar);
        let model = RealisticModel::default();
        let reflect = |r: Option<f64>| r.unwrap_or(crate::sim::raycast::DEFAULT_REFLECTIVITY);
        let mut statics = Vec::new();
        for w in &spec.walls {
            let rho = reflect(w.reflectivity);
            statics.extend(polyline(&w.points, w.closed, Surface::Static).into_iter().map(|o| o.with_reflectivity(rho)));
        }
        for c in &spec.circles {
            statics.push(
                Obstacle::new(Isometry2::translation(c.center[0], c.center[1]), Shape::Ball(c.radius), Surface::Static)
                    .with_reflectivity(reflect(c.reflectivity)),
            );
        }
        for b in &spec.boxes {
            statics.push(
                Obstacle::new(
                    Isometry2::new(Vector2::new(b.center[0], b.center[1]), b.angle_deg.to_radians()),
                    Shape::Cuboid(Vector2::new(b.size[0] / 2.0, b.size[1] / 2.0)),
                    Surface::Static,
                )
                .with_reflectivity(reflect(b.reflectivity)),
            );
        }
        for g in &spec.glass {
            let surface = Surface::Glass { pass: g.pass_prob, reflect: g.reflect_prob };
            statics.extend(polyline(&g.points, false, surface));
        }
        let movers = spec.movers.iter().enumerate().map(|(i, m)| Mover::new(i, m, &mut rng)).collect();
        let mover_reflectivity = spec
            .movers
            .iter()
            .map(|m| {
                m.reflectivity.unwrap_or(match m.kind {
                    MoverKind::Person => model.person_reflectivity,
                    MoverKind::Cart => model.cart_reflectivity,
                })
            })
            .collect();
        // The realistic model's per-run draws come after the movers', so that a seed gives the
        // same movers in both models.
        let (realism, odometry) = match spec.lidar.noise {
            NoiseModel::Ideal => (None, None),
            NoiseModel::Realistic => {
                let bias = model.draw_bias(&mut rng);
                let odometry = Odometry::new(OdometryModel::default(), &mut rng);
                (Some(Realism { spot: model.spot(), model, bias }), Some(odometry))
            }
        };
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
            mover_reflectivity,
            realism,
            odometry,
        })
    }

    /// The lidar's noise model.
    pub fn noise(&self) -> NoiseModel {
        self.spec.lidar.noise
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
        let logged = match self.odometry.as_mut() {
            Some(odometry) => odometry.update(pose, &mut self.rng),
            None => pose,
        };
        let mut scan = self.scan_at(index, stamp, pose);
        scan.logged_pose = logged;
        scan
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
            let rho = self.mover_reflectivity.get(m.id).copied().unwrap_or(crate::sim::raycast::DEFAULT_REFLECTIVITY);
            for (placement, shape) in m.shapes(t) {
                obstacles.push(Obstacle::new(placement, shape, Surface::Mover(m.id)).with_reflectivity(rho));
            }
        }
        obstacles
    }

    /// The robot's own body (`sensor.body`) around the laser at `pose`, as static segments.
    pub fn body_at(&self, pose: Pose2) -> Vec<Obstacle> {
        let body = &self.spec.sensor.body;
        if body.is_empty() {
            return Vec::new();
        }
        let iso = pose.isometry();
        let points: Vec<[f64; 2]> = body
            .iter()
            .map(|p| {
                let q = iso * Point2::new(p[0], p[1]);
                [q.x, q.y]
            })
            .collect();
        polyline(&points, true, Surface::Static)
    }

    fn scan_at(&mut self, index: usize, stamp: f64, pose: Pose2) -> SimScan {
        let mut obstacles = self.obstacles_at(stamp);
        obstacles.extend(self.body_at(pose));
        if let Some(realism) = self.realism.take() {
            let scan = self.scan_realistic(&realism, &obstacles, index, stamp, pose);
            self.realism = Some(realism);
            return scan;
        }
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
        let movers = self.mover_states(stamp, &sums);
        SimScan { index, stamp, pose, logged_pose: pose, ranges, labels, movers }
    }

    /// One scan with the realistic model: every beam with its spot, jitter, dropout and noise.
    fn scan_realistic(
        &mut self,
        realism: &Realism,
        obstacles: &[Obstacle],
        index: usize,
        stamp: f64,
        pose: Pose2,
    ) -> SimScan {
        let model = &realism.model;
        let origin = pose.position();
        let n = self.angles.len();
        let mut ranges = Vec::with_capacity(n);
        let mut labels = Vec::with_capacity(n);
        let mut sums = vec![(0usize, Vector2::zeros()); self.movers.len()];
        let scan_offset = model.scan_jitter * gauss(&mut self.rng);
        let flicker: Vec<f64> = obstacles
            .iter()
            .map(|o| match o.surface {
                Surface::Glass { .. } => model.draw_flicker(&mut self.rng),
                _ => 1.0,
            })
            .collect();
        for k in 0..n {
            let nominal = pose.theta + self.angles[k];
            let a = nominal + scan_offset + model.angle_jitter * gauss(&mut self.rng);
            let dir = Vector2::new(a.cos(), a.sin());
            let echo = self.realistic_echo(realism, obstacles, &flicker, origin, dir);
            let measured = echo.and_then(|e| self.detect(realism, e));
            match measured {
                Some((range, label)) => {
                    if let Ok(id) = usize::try_from(label) {
                        // Where the return lands for a reader of the log who knows the true
                        // pose: along the nominal beam angle.
                        sums[id].0 += 1;
                        sums[id].1 += (origin + Vector2::new(nominal.cos(), nominal.sin()) * range).coords;
                    }
                    ranges.push(range);
                    labels.push(label);
                }
                None => {
                    ranges.push(self.lidar.range_max);
                    labels.push(LABEL_NO_RETURN);
                }
            }
        }
        let movers = self.mover_states(stamp, &sums);
        SimScan { index, stamp, pose, logged_pose: pose, ranges, labels, movers }
    }

    /// Every mover's state at `stamp`, with the count and sum of the returns this scan had on it.
    fn mover_states(&self, stamp: f64, sums: &[(usize, Vector2<f64>)]) -> Vec<MoverState> {
        self.movers
            .iter()
            .zip(sums)
            .map(|(m, (hits, sum))| MoverState {
                id: m.id,
                pose: m.pose(stamp),
                velocity: m.velocity(stamp),
                hits: *hits,
                hit_centroid: (*hits > 0).then(|| Point2::from(sum / *hits as f64)),
            })
            .collect()
    }

    /// Dropout and noise of an echo: its measured range and label, or `None` for no return.
    fn detect(&mut self, realism: &Realism, echo: Echo) -> Option<(f64, i32)> {
        let (min, max) = (self.lidar.range_min, self.lidar.range_max);
        if !(echo.range.is_finite() && echo.range > min && echo.range < max) {
            return None;
        }
        let model = &realism.model;
        let p = model.return_probability(echo.range, echo.rho, echo.incidence, max) * (1.0 - self.lidar.dropout);
        if self.rng.random::<f64>() >= p {
            return None;
        }
        let sigma = model.range_sigma(echo.range, echo.incidence);
        let noisy = echo.range + realism.bias + model.walk(echo.rho) + sigma * gauss(&mut self.rng);
        (noisy.is_finite() && noisy > min && noisy < max).then_some((noisy, echo.label))
    }

    /// What a beam of finite width along `dir` sees: the sub-rays across its spot find the
    /// surfaces; on one surface (or glass) the beam's axis is traced through the panes; across
    /// a depth edge the echoes merge into a mixed pixel or the scanner picks one of them.
    fn realistic_echo(
        &mut self,
        realism: &Realism,
        obstacles: &[Obstacle],
        flicker: &[f64],
        origin: Point2<f64>,
        dir: Vector2<f64>,
    ) -> Option<Echo> {
        let model = &realism.model;
        let max = self.lidar.range_max;
        let across = Vector2::new(-dir.y, dir.x);
        let mut subs: Vec<SubHit> = Vec::with_capacity(realism.spot.len());
        let mut total = 0.0;
        let mut glass = false;
        for &(u, weight) in &realism.spot {
            total += weight;
            let from = origin + across * (u * model.aperture / 2.0);
            let (s, c) = (u * model.divergence / 2.0).sin_cos();
            let d = Vector2::new(c * dir.x - s * dir.y, s * dir.x + c * dir.y);
            let Some(hit) = nearest_hit_with_normal(obstacles, from, d, max, None) else { continue };
            let o = &obstacles[hit.obstacle];
            let label = match o.surface {
                Surface::Static => LABEL_STATIC,
                Surface::Mover(id) => id as i32,
                Surface::Glass { .. } => {
                    glass = true;
                    LABEL_STATIC
                }
            };
            subs.push(SubHit {
                range: hit.range,
                label,
                incidence: incidence(d, hit.normal),
                weight,
                reflectivity: o.reflectivity,
            });
        }
        if subs.is_empty() || total <= 0.0 {
            return None;
        }
        let on = subs.iter().map(|h| h.weight).sum::<f64>() / total;
        let (near, far) = subs.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), h| (lo.min(h.range), hi.max(h.range)));
        if glass || far - near <= model.edge_gap {
            // One surface under the whole spot (or part of it in the void): the axis decides.
            let (range, label, obstacle, inc) = self.trace_realistic(model, obstacles, flicker, origin, dir)?;
            return Some(Echo { range, label, incidence: inc, rho: obstacles[obstacle].reflectivity * on });
        }
        // A depth edge inside the spot: group the sub-rays by depth.
        subs.sort_by(|a, b| a.range.total_cmp(&b.range));
        let mut groups: Vec<Vec<SubHit>> = Vec::new();
        for h in subs {
            match groups.last_mut() {
                Some(g) if g.last().is_some_and(|l| h.range - l.range <= model.edge_gap) => g.push(h),
                _ => groups.push(vec![h]),
            }
        }
        // Each group's echo: its energy (profile × reflectivity × cos incidence), range and label.
        let echoes: Vec<(f64, Echo)> = groups
            .iter()
            .map(|g| {
                let energy: f64 = g.iter().map(|h| h.weight * h.reflectivity * h.incidence.cos()).sum();
                let w: f64 = g.iter().map(|h| h.weight).sum();
                let range = g.iter().map(|h| h.weight * h.range).sum::<f64>() / w;
                let inc = g.iter().map(|h| h.weight * h.incidence).sum::<f64>() / w;
                let main = g.iter().fold(g[0], |best, h| if h.weight > best.weight { *h } else { best });
                let rho = g.iter().map(|h| h.weight * h.reflectivity).sum::<f64>() / total;
                (energy, Echo { range, label: main.label, incidence: inc, rho })
            })
            .collect();
        let energy: f64 = echoes.iter().map(|(e, _)| e).sum();
        if energy.is_nan() || energy <= 0.0 {
            return None;
        }
        let rho = echoes.iter().map(|(_, e)| e.rho).sum::<f64>();
        let depth = far - near;
        if depth <= model.mix_depth || self.rng.random::<f64>() < model.far_mix_prob {
            // The mixed pixel: one echo in between, labelled with the surface it lies nearest.
            let range = echoes.iter().map(|(e, h)| e * h.range).sum::<f64>() / energy;
            let nearest = echoes
                .iter()
                .min_by(|a, b| (a.1.range - range).abs().total_cmp(&(b.1.range - range).abs()))
                .map(|(_, h)| *h)?;
            return Some(Echo { range, rho, ..nearest });
        }
        // Separate echoes: the first strong enough one, else the strongest.
        let chosen = echoes
            .iter()
            .find(|(e, _)| e / energy >= model.echo_fraction)
            .or_else(|| echoes.iter().max_by(|a, b| a.0.total_cmp(&b.0)))
            .map(|(_, h)| *h)?;
        Some(chosen)
    }

    /// Follows one beam through glass panes with the realistic glass model; returns its range,
    /// label, the obstacle it ended on and the incidence there, or `None` for no return.
    fn trace_realistic(
        &mut self,
        model: &RealisticModel,
        obstacles: &[Obstacle],
        flicker: &[f64],
        origin: Point2<f64>,
        dir: Vector2<f64>,
    ) -> Option<(f64, i32, usize, f64)> {
        let max = self.lidar.range_max;
        let mut path = BeamPath::new(origin, dir);
        for _ in 0..=MAX_GLASS_EVENTS {
            let hit = nearest_hit_with_normal(obstacles, path.from, path.dir, max - path.travelled, path.skip)?;
            let range = path.travelled + hit.range;
            let obstacle = obstacles[hit.obstacle];
            let inc = incidence(path.dir, hit.normal);
            let label = match obstacle.surface {
                Surface::Static => LABEL_STATIC,
                Surface::Mover(id) => id as i32,
                Surface::Glass { pass, reflect } => {
                    let f = flicker.get(hit.obstacle).copied().unwrap_or(1.0);
                    let (pass, reflect) = model.glass(pass, reflect, inc, f);
                    let roll: f64 = self.rng.random();
                    if path.cross_pane(roll, pass, reflect, &obstacle, hit.obstacle, hit.range) {
                        continue;
                    }
                    LABEL_STATIC
                }
            };
            return Some((range, path.label(label), hit.obstacle, inc));
        }
        None
    }

    /// Follows one beam through glass panes; returns its range and label.
    fn trace(&mut self, obstacles: &[Obstacle], origin: Point2<f64>, dir: Vector2<f64>) -> (f64, i32) {
        let max = self.lidar.range_max;
        let mut path = BeamPath::new(origin, dir);
        for _ in 0..=MAX_GLASS_EVENTS {
            let Some(hit) = nearest_hit(obstacles, path.from, path.dir, max - path.travelled, path.skip) else {
                return (f64::INFINITY, LABEL_NO_RETURN);
            };
            let range = path.travelled + hit.range;
            let obstacle = obstacles[hit.obstacle];
            let label = match obstacle.surface {
                Surface::Static => LABEL_STATIC,
                Surface::Mover(id) => id as i32,
                Surface::Glass { pass, reflect } => {
                    let roll: f64 = self.rng.random();
                    if path.cross_pane(roll, pass, reflect, &obstacle, hit.obstacle, hit.range) {
                        continue;
                    }
                    LABEL_STATIC
                }
            };
            return (range, path.label(label));
        }
        (f64::INFINITY, LABEL_NO_RETURN)
    }
}

/// A beam on its way through glass panes: where it goes on from, in which direction, how far it
/// has come, the pane it just crossed and whether a pane mirrored it.
struct BeamPath {
    from: Point2<f64>,
    dir: Vector2<f64>,
    travelled: f64,
    skip: Option<usize>,
    mirrored: bool,
}

impl BeamPath {
    fn new(from: Point2<f64>, dir: Vector2<f64>) -> Self {
        Self { from, dir, travelled: 0.0, skip: None, mirrored: false }
    }

    /// With `roll` below `pass + reflect` the beam goes through the pane `index` it hit after
    /// `hit_range` m (below `pass`) or is mirrored off it, and true is returned: it goes on.
    fn cross_pane(&mut self, roll: f64, pass: f64, reflect: f64, pane: &Obstacle, index: usize, hit_range: f64) -> bool {
        if roll >= pass + reflect {
            return false;
        }
        self.from += self.dir * hit_range;
        if roll >= pass {
            let normal = pane.segment_normal().unwrap_or_else(Vector2::zeros);
            self.dir -= 2.0 * self.dir.dot(&normal) * normal;
            self.mirrored = true;
        }
        self.travelled += hit_range;
        self.skip = Some(index);
        true
    }

    /// The label of the surface the beam ended on; a mirrored beam reports its whole path as a
    /// range, a ghost behind the pane.
    fn label(&self, surface: i32) -> i32 {
        if self.mirrored {
            LABEL_SPURIOUS
        } else {
            surface
        }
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

    /// FNV-1a over the bits of every range, label, pose and mover truth of a run.
    fn fingerprint(name: &str, seed: u64, scans: usize) -> u64 {
        let spec = crate::sim::scenarios::get(name).expect("built in").with_noise(crate::sim::NoiseModel::Ideal);
        let mut sim = Simulator::new(spec, seed).expect("sim");
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        let mut eat = |bits: u64| {
            for b in bits.to_le_bytes() {
                h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
            }
        };
        for _ in 0..scans {
            let Some(s) = sim.next_scan() else { break };
            for r in &s.ranges {
                eat(r.to_bits());
            }
            for l in &s.labels {
                eat(*l as u64);
            }
            for v in [s.pose.x, s.pose.y, s.pose.theta] {
                eat(v.to_bits());
            }
            for m in &s.movers {
                eat(m.hits as u64);
                let c = m.hit_centroid.unwrap_or_else(Point2::origin);
                eat(c.x.to_bits());
                eat(c.y.to_bits());
            }
        }
        h
    }

    /// The ideal model is exactly what it was before the realistic one was added: these are
    /// the fingerprints of runs recorded before the change.
    #[test]
    fn ideal_mode_is_bit_for_bit_what_it_was() {
        for (name, seed, scans, expected) in [
            ("busy-hall", 0, 20, 0xdac6_4353_3fac_04c7u64),
            ("glass-wall", 3, 20, 0xb96b_e4ec_a054_fe60),
            ("stationary-walker", 1, 16, 0x5359_7fb6_ed5c_6c5e),
            ("moving-sensor", 7, 16, 0xcecd_480f_5fc8_18f7),
        ] {
            assert_eq!(fingerprint(name, seed, scans), expected, "{name} seed {seed}");
        }
        let spec = crate::sim::scenarios::get("busy-hall").expect("built in").with_noise(crate::sim::NoiseModel::Ideal);
        let mut sim = Simulator::new(spec, 0).expect("sim");
        let s = sim.next_scan().expect("scan");
        let before = [4.0101855140665545, 4.023888875579114, 4.008911645445886, 4.021130372006844, 4.014132222714809];
        assert_eq!(&s.ranges[..5], &before);
        assert_eq!(s.logged_pose, s.pose);
        assert!((0..30).filter_map(|_| sim.next_scan()).all(|s| s.logged_pose == s.pose));
    }

    /// A world with the realistic model, a sensor held at the origin facing +x and `extra` TOML.
    fn realistic(extra: &str, scans: usize) -> ScenarioSpec {
        let text = format!("name = \"r\"\nscans = {scans}\n[lidar]\nnoise = \"realistic\"\ndropout = 0.0\n{extra}");
        ScenarioSpec::from_toml(&text, "r").expect("valid")
    }

    /// Mean and standard deviation.
    fn mean_std(v: &[f64]) -> (f64, f64) {
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n;
        (mean, (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt())
    }

    /// Range errors (measured - exact) of the beams within 2° of `angle_deg` on a long wall
    /// x = `d`, over many scans of a stationary sensor.
    fn wall_errors(d: f64, angle_deg: f64) -> Vec<f64> {
        let extra = format!("[[walls]]\npoints = [[{d}, -500.0], [{d}, 500.0]]\n");
        let mut sim = Simulator::new(realistic(&extra, 400), 11).expect("sim");
        let angles = sim.angles().to_vec();
        let beams: Vec<usize> =
            (0..angles.len()).filter(|&k| (angles[k].to_degrees() - angle_deg).abs() <= 2.0 + 1e-9).collect();
        let mut errors = Vec::new();
        while let Some(scan) = sim.next_scan() {
            for &k in &beams {
                if scan.labels[k] == LABEL_STATIC {
                    errors.push(scan.ranges[k] - d / angles[k].cos());
                }
            }
        }
        errors
    }

    #[test]
    fn realistic_noise_grows_with_range_and_incidence() {
        let model = RealisticModel::default();
        // The beam's own jitter moves it along an oblique wall: dr/dθ = d sin θ / cos² θ.
        let jitter = (model.angle_jitter.powi(2) + model.scan_jitter.powi(2)).sqrt();
        let expect = |d: f64, a: f64| {
            let a = a.to_radians();
            let r = d / a.cos();
            let bias = model.walk(0.5);
            (bias, (model.range_sigma(r, a).powi(2) + (jitter * d * a.sin() / a.cos().powi(2)).powi(2)).sqrt())
        };
        let mut stds = Vec::new();
        for (d, a) in [(2.0, 0.0), (4.0, 0.0), (20.0, 0.0), (2.0, 60.0)] {
            let errors = wall_errors(d, a);
            let (mean, std) = mean_std(&errors);
            let (walk, sigma) = expect(d, a);
            println!(
                "realistic noise: wall at {d} m, incidence {a}°: std {:.1} mm (model {:.1} mm), mean error {:.1} mm, {} returns",
                std * 1e3,
                sigma * 1e3,
                mean * 1e3,
                errors.len()
            );
            assert!(errors.len() > 3000, "{d} {a}: {}", errors.len());
            assert!((std / sigma - 1.0).abs() < 0.15, "{d} m {a}°: std {std}, model {sigma}");
            // The mean error is the run's calibration offset plus the range walk, within bounds.
            assert!((mean - walk).abs() <= model.bias_max + 0.005, "{mean}");
            stds.push(std);
        }
        // Further is noisier, and oblique noisier than normal at the same range (4 m).
        assert!(stds[2] > 1.5 * stds[0], "{stds:?}");
        assert!(stds[3] > 1.7 * stds[1], "{stds:?}");
    }

    /// Returns between a pillar's face and the wall behind it, in `scans` scans of beams within
    /// 10° of the axis: (in-between count, beams returned).
    fn between_returns(noise: &str, pillar_x: f64, scans: usize) -> (usize, usize) {
        let extra = format!(
            "[[walls]]\npoints = [[6.0, -10.0], [6.0, 10.0]]\n[[boxes]]\ncenter = [{pillar_x}, 0.0]\nsize = [0.4, 0.4]\n"
        );
        let spec = realistic(&extra, scans).with_noise(NoiseModel::parse(noise, "noise").expect("known"));
        let mut sim = Simulator::new(spec, 5).expect("sim");
        let angles = sim.angles().to_vec();
        let (front, back) = (pillar_x - 0.2, 6.0);
        let (mut inside, mut returned) = (0, 0);
        while let Some(scan) = sim.next_scan() {
            for (k, a) in angles.iter().enumerate() {
                if a.abs().to_degrees() > 10.0 || scan.labels[k] == LABEL_NO_RETURN {
                    continue;
                }
                returned += 1;
                let x = scan.ranges[k] * a.cos();
                if x > front + 0.1 && x < back - 0.1 {
                    inside += 1;
                }
            }
        }
        (inside, returned)
    }

    #[test]
    fn depth_edges_give_mixed_pixels_in_realistic_mode_only() {
        for pillar_x in [3.0, 5.5] {
            let (ideal, _) = between_returns("ideal", pillar_x, 200);
            let (mixed, returned) = between_returns("realistic", pillar_x, 200);
            // Two edges, each straddled by a beam's spot some of the time.
            println!(
                "mixed pixels: pillar face {:.1} m before a wall at 6 m: {mixed} of {returned} returns in between \
                 over 200 scans (ideal: {ideal})",
                6.0 - (pillar_x - 0.2)
            );
            assert_eq!(ideal, 0);
            assert!(mixed >= 20, "{pillar_x}: {mixed}");
            // But they stay the exception: about an edge's beam a scan at most.
            assert!(mixed < 2 * 200, "{pillar_x}: {mixed}");
        }
    }

    /// Logged-pose errors (position, heading) of a sensor driving 40 m straight at 1 m/s, at
    /// 10 m and at 40 m.
    fn drift(seed: u64) -> [(f64, f64); 2] {
        let extra = "scan_interval = 1.0\n[sensor]\npath = [[-20.0, 0.0], [20.0, 0.0]]\nspeed = 1.0\n\
                     [[walls]]\npoints = [[-25.0, -5.0], [25.0, -5.0], [25.0, 5.0], [-25.0, 5.0]]\nclosed = true\n";
        // scan_interval is a top-level key: put it before the tables.
        let lidar = "[lidar]\nnoise = \"realistic\"\nfov_deg = 90.0\nstep_deg = 1.0\n";
        let text = format!("name = \"d\"\nscans = 41\n{extra}{lidar}");
        let spec = ScenarioSpec::from_toml(&text, "d").expect("valid");
        let mut sim = Simulator::new(spec, seed).expect("sim");
        let scans: Vec<SimScan> = std::iter::from_fn(|| sim.next_scan()).collect();
        assert_eq!(scans[0].logged_pose, scans[0].pose);
        let err = |s: &SimScan| {
            ((s.logged_pose.position() - s.pose.position()).norm(), wrap_angle(s.logged_pose.theta - s.pose.theta).abs())
        };
        [err(&scans[10]), err(&scans[40])]
    }

    #[test]
    fn logged_poses_drift_with_distance_and_turns_but_not_standing_still() {
        let runs: Vec<[(f64, f64); 2]> = (0..30).map(drift).collect();
        let at10 = runs.iter().map(|r| r[0].0).sum::<f64>() / runs.len() as f64;
        let at40 = runs.iter().map(|r| r[1].0).sum::<f64>() / runs.len() as f64;
        let heading40 = runs.iter().map(|r| r[1].1).sum::<f64>() / runs.len() as f64;
        println!(
            "odometry drift, 30 seeds: mean position error {at10:.3} m after 10 m, {at40:.3} m after 40 m ({:.1} %), \
             mean heading error {:.2}° after 40 m",
            100.0 * at40 / 40.0,
            heading40.to_degrees()
        );
        assert!(at40 > 2.0 * at10, "{at10} {at40}");
        assert!((0.005..0.10).contains(&(at40 / 40.0)), "{at40}");
        assert!(heading40 > 0.5f64.to_radians() && heading40 < 15f64.to_radians(), "{heading40}");

        // Turning on the spot: a few degrees per full turn, no position error.
        let mut turns = Vec::new();
        for seed in 0..30 {
            let mut sim = Simulator::new(realistic("", 100), seed).expect("sim");
            sim.step();
            for _ in 0..36 {
                sim.command(0.0, 0.0, 10f64.to_radians(), 1.0).expect("finite");
                let s = sim.step();
                assert!((s.logged_pose.position() - s.pose.position()).norm() < 1e-9);
                if sim.next_index() == 37 {
                    turns.push(wrap_angle(s.logged_pose.theta - s.pose.theta).abs());
                }
            }
        }
        let turn = turns.iter().sum::<f64>() / turns.len() as f64;
        println!("odometry drift, 30 seeds: mean heading error {:.2}° after a full turn on the spot", turn.to_degrees());
        assert!(turn > 0.5f64.to_radians() && turn < 10f64.to_radians(), "{turn}");

        // Standing still: no drift at all, whatever the seed.
        for seed in 0..5 {
            let mut sim = Simulator::new(realistic("[sensor]\npose = [1.0, 2.0, -2.5]\n", 50), seed).expect("sim");
            while let Some(s) = sim.next_scan() {
                assert_eq!(s.logged_pose, s.pose);
            }
        }
    }

    /// Fraction of the beams within 10° of the axis that return nothing, on a wall at x = `d` of
    /// reflectivity `rho`.
    fn dropout_on(d: f64, rho: f64) -> f64 {
        let extra = format!("[[walls]]\npoints = [[{d}, -10.0], [{d}, 10.0]]\nreflectivity = {rho}\n");
        let mut sim = Simulator::new(realistic(&extra, 100), 2).expect("sim");
        let angles = sim.angles().to_vec();
        let (mut lost, mut all) = (0, 0);
        while let Some(scan) = sim.next_scan() {
            for (k, a) in angles.iter().enumerate() {
                if a.abs().to_degrees() <= 10.0 {
                    all += 1;
                    lost += usize::from(scan.labels[k] == LABEL_NO_RETURN);
                }
            }
        }
        lost as f64 / all as f64
    }

    #[test]
    fn dark_surfaces_drop_out_at_long_range() {
        let cases = [(5.0, 0.05), (20.0, 0.05), (20.0, 0.9), (25.0, 0.3)];
        let figures: Vec<(f64, f64, f64)> = cases.iter().map(|&(d, rho)| (d, rho, dropout_on(d, rho))).collect();
        for (d, rho, p) in &figures {
            println!("dropout: wall at {d} m, reflectivity {rho}: {:.1} % of beams lost", 100.0 * p);
        }
        assert!(figures[0].2 < 0.01, "{figures:?}");
        assert!(figures[1].2 > 0.3, "{figures:?}");
        assert!(figures[2].2 < 0.01, "{figures:?}");
        // In ideal mode reflectivity means nothing.
        let extra = "[[walls]]\npoints = [[20.0, -10.0], [20.0, 10.0]]\nreflectivity = 0.05\n";
        let mut sim = Simulator::new(realistic(extra, 20).with_noise(NoiseModel::Ideal), 2).expect("sim");
        assert!(sim.next_scan().expect("scan").labels[355..366].iter().all(|&l| l == LABEL_STATIC));
    }

    #[test]
    fn grazing_beams_drop_out() {
        // A wall along y = 1: the beam at angle a meets it at incidence 90° - a.
        let extra = "[[walls]]\npoints = [[-100.0, 1.0], [100.0, 1.0]]\n";
        let mut sim = Simulator::new(realistic(extra, 100), 4).expect("sim");
        let angles = sim.angles().to_vec();
        let (mut grazing, mut grazing_lost, mut steep, mut steep_lost) = (0, 0, 0, 0);
        while let Some(scan) = sim.next_scan() {
            for (k, a) in angles.iter().enumerate() {
                let incidence = 90.0 - a.to_degrees();
                let lost = usize::from(scan.labels[k] == LABEL_NO_RETURN);
                if (80.0..86.0).contains(&incidence) {
                    grazing += 1;
                    grazing_lost += lost;
                } else if (20.0..60.0).contains(&incidence) {
                    steep += 1;
                    steep_lost += lost;
                }
            }
        }
        let (g, s) = (grazing_lost as f64 / grazing as f64, steep_lost as f64 / steep as f64);
        println!("dropout: incidence 80-86°: {:.1} % lost, 20-60°: {:.2} % lost", 100.0 * g, 100.0 * s);
        assert!(g > 0.4 && s < 0.01, "{g} {s}");
    }

    /// Per scan, how many beams within 30° of the axis return from a pane at x = 3.
    fn pane_returns(noise: NoiseModel) -> Vec<f64> {
        let extra = "[[walls]]\npoints = [[6.0, -10.0], [6.0, 10.0]]\n\
                     [[glass]]\npoints = [[3.0, -5.0], [3.0, 5.0]]\npass_prob = 0.65\nreflect_prob = 0.2\n";
        let mut sim = Simulator::new(realistic(extra, 200).with_noise(noise), 8).expect("sim");
        let angles = sim.angles().to_vec();
        std::iter::from_fn(|| sim.next_scan())
            .map(|scan| {
                angles
                    .iter()
                    .enumerate()
                    .filter(|(k, a)| {
                        let hit = scan.labels[*k] == LABEL_STATIC && (scan.ranges[*k] * a.cos() - 3.0).abs() < 0.2;
                        a.abs().to_degrees() <= 30.0 && a.abs().to_degrees() > 5.0 && hit
                    })
                    .count() as f64
            })
            .collect()
    }

    #[test]
    fn glass_comes_and_goes_more_in_realistic_mode() {
        let (mi, si) = mean_std(&pane_returns(NoiseModel::Ideal));
        let (mr, sr) = mean_std(&pane_returns(NoiseModel::Realistic));
        println!("glass: pane returns per scan (5-30° off normal), ideal {mi:.1} ± {si:.1}, realistic {mr:.1} ± {sr:.1}");
        assert!(sr / mr > 3.0 * si / mi, "ideal {mi} ± {si}, realistic {mr} ± {sr}");
        assert!(mr > 0.0);
    }

    #[test]
    fn realistic_scans_are_valid_reproducible_and_keep_the_movers() {
        for name in crate::sim::scenarios::names() {
            let spec = crate::sim::scenarios::get(name).expect("built in");
            let mut real = Simulator::new(spec.clone().with_noise(NoiseModel::Realistic), 3).expect("sim");
            let mut again = Simulator::new(spec.clone().with_noise(NoiseModel::Realistic), 3).expect("sim");
            let mut ideal = Simulator::new(spec, 3).expect("sim");
            let (min, max) = (real.lidar().range_min, real.lidar().range_max);
            for _ in 0..5 {
                let (a, b, c) = (real.step(), again.step(), ideal.step());
                assert_eq!(a, b, "{name}");
                assert_eq!(a.pose, c.pose, "{name}");
                for (m, n) in a.movers.iter().zip(&c.movers) {
                    assert_eq!((m.pose, m.velocity), (n.pose, n.velocity), "{name}");
                }
                for (r, l) in a.ranges.iter().zip(&a.labels) {
                    assert!(r.is_finite(), "{name}: {r}");
                    if *l == LABEL_NO_RETURN {
                        assert_eq!(*r, max);
                    } else {
                        assert!(*r > min && *r < max, "{name}: {r}");
                    }
                }
                for m in &a.movers {
                    assert_eq!(a.labels.iter().filter(|&&l| l == m.id as i32).count(), m.hits);
                }
            }
        }
        let spec = crate::sim::scenarios::get("busy-hall").expect("built in").with_noise(NoiseModel::Realistic);
        let a = Simulator::new(spec.clone(), 1).expect("sim").step();
        let b = Simulator::new(spec, 2).expect("sim").step();
        assert_ne!(a.ranges, b.ranges);
    }

    #[test]
    fn the_robots_body_is_seen_every_scan_and_moves_with_it() {
        // A post 0.3 m ahead of the laser, 0.1 m wide, on a sensor driving along x.
        let text = "name = \"b\"\nscans = 10\n[lidar]\nnoise_std = 0.0\ndropout = 0.0\n\
                    [sensor]\npath = [[-3.0, 0.0], [3.0, 0.0]]\nspeed = 1.0\n\
                    body = [[0.3, -0.05], [0.4, -0.05], [0.4, 0.05], [0.3, 0.05]]\n\
                    [[walls]]\npoints = [[-5.0, -5.0], [5.0, -5.0], [5.0, 5.0], [-5.0, 5.0]]\nclosed = true\n";
        let spec = ScenarioSpec::from_toml(text, "b").expect("valid");
        for noise in NoiseModel::ALL {
            let mut sim = Simulator::new(spec.clone().with_noise(noise), 1).expect("sim");
            while let Some(scan) = sim.next_scan() {
                let r = scan.ranges[360];
                assert!((r - 0.3).abs() < 0.15, "{noise:?} scan {}: {r}", scan.index);
                assert_eq!(scan.labels[360], LABEL_STATIC);
                // Sideways and behind, the room's walls.
                assert!(scan.ranges[540] > 4.0 && scan.ranges[0] > 1.0, "{noise:?}");
            }
        }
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
