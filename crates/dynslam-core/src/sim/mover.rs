//! People and vehicles: where they are at a time, how fast they go, and the shapes a lidar sees.

use nalgebra::{Isometry2, Point2, Vector2};
use rand::Rng;

use crate::geometry::Pose2;
use crate::sim::path::SmoothPath;
use crate::sim::raycast::Shape;
use crate::sim::spec::{Body, EndMode, MoverKind, MoverSpec, TurnSide};

/// Leg radius of a person seen at knee height (m).
pub const LEG_RADIUS: f64 = 0.065;
/// Half the distance between a person's legs (m).
pub const LEG_HALF_GAP: f64 = 0.1;
/// Radius of a person seen at torso height (m).
pub const BODY_RADIUS: f64 = 0.22;
/// Relative amplitude of the slow speed changes of a walker.
const SPEED_VARIATION: f64 = 0.12;
/// Radius (m) of the U-turn a person makes at the ends of a pingpong path: a half circle of
/// 0.5 m takes 1.3 s at 1.2 m/s, with 2.9 m/s² towards its centre, as people turn while walking.
const PERSON_TURN_RADIUS: f64 = 0.5;
/// Radius (m) of a cart's U-turn at the ends of a pingpong path.
const CART_TURN_RADIUS: f64 = 1.0;
/// Distance (m) over which a mover's sideways weave fades out towards the start of its path
/// and its U-turns, so that it starts on its first waypoint and turns on a clean curve.
const WANDER_FADE: f64 = 1.0;

/// One mover, with the per-seed variations drawn when it is built.
#[derive(Debug, Clone)]
pub struct Mover {
    /// Index in the scenario, the id in ground truth.
    pub id: usize,
    /// Its spec (kind, name, size...).
    pub spec: MoverSpec,
    path: SmoothPath,
    /// Points where the weave fades out: the start, the end or the U-turns.
    quiet: Vec<Point2<f64>>,
    speed: f64,
    speed_omega: f64,
    speed_phase: f64,
    wander_wavelength: f64,
    wander_phase: f64,
    gait_phase: f64,
    /// Seconds of its schedule the mover has lost giving way to the robot.
    lag: f64,
    /// The share of its scheduled speed it moves at now (1 unless it gives way).
    pace: f64,
    /// Seconds it has stood waiting for the robot.
    waited: f64,
    /// Seconds left during which it has lost patience and walks on regardless.
    walk_on: f64,
}

/// How a mover gives way to a robot in its way: it sees the robot with a reaction delay, slows
/// down as the robot gets near along its way, and stands `stop` short of it.
#[derive(Debug, Clone, Copy)]
struct Manners {
    /// How far along its way (m) it looks for the robot.
    look: f64,
    /// Distance (m) short of the robot at which it stands.
    stop: f64,
    /// Its footprint's reach from its centre plus the room it leaves (m): the robot is in its
    /// way where the centre's future path passes closer than this plus the robot's radius.
    reach: f64,
    /// Braking and starting again (m/s²).
    decel: f64,
    accel: f64,
    /// Seconds between the robot's move and the mover's reaction.
    reaction: f64,
}

/// A person sees a robot 2 m ahead, brakes hard on foot and stops 0.3 m short of it.
const PERSON_MANNERS: Manners =
    Manners { look: 2.0, stop: 0.3, reach: 0.25 + 0.15, decel: 2.0, accel: 1.0, reaction: 0.4 };
/// A cart's driver looks 3.5 m ahead, brakes at 1.5 m/s² after 0.6 s, and stops 0.4 m short.
const CART_MANNERS: Manners =
    Manners { look: 3.5, stop: 0.4, reach: 0.7 + 0.2, decel: 1.5, accel: 0.7, reaction: 0.6 };
/// Seconds a mover waits for a robot that stays in its way before it walks on regardless, and
/// how long it then ignores the robot (people do not wait for ever).
const PATIENCE: f64 = 6.0;
const WALK_ON: f64 = 3.0;

impl Mover {
    /// Builds mover `id` from its spec, drawing waypoint jitter, speed and phases from `rng`.
    pub fn new(id: usize, spec: &MoverSpec, rng: &mut impl Rng) -> Self {
        let n = spec.path.len();
        let waypoints: Vec<[f64; 2]> = spec
            .path
            .iter()
            .enumerate()
            .map(|(i, w)| {
                // The ends stay put so that scenarios keep their entry and exit points.
                if i == 0 || i + 1 == n || spec.jitter == 0.0 {
                    *w
                } else {
                    let a = rng.random_range(0.0..std::f64::consts::TAU);
                    let r = spec.jitter * rng.random::<f64>().sqrt();
                    [w[0] + r * a.cos(), w[1] + r * a.sin()]
                }
            })
            .collect();
        let top = match spec.kind {
            MoverKind::Person => 1.8,
            MoverKind::Cart => 3.0,
        };
        let speed = if spec.speed > 0.0 {
            (spec.speed * rng.random_range(0.92..1.08)).min(top)
        } else {
            0.0
        };
        let turn_radius = match spec.kind {
            MoverKind::Person => PERSON_TURN_RADIUS,
            MoverKind::Cart => CART_TURN_RADIUS,
        };
        let (path, quiet) = match (spec.end, pingpong_loop(&waypoints, turn_radius, spec.turn)) {
            (EndMode::Pingpong, Some((way, quiet))) => (SmoothPath::closed(&way), quiet),
            _ => {
                let ends = [waypoints.first(), waypoints.last()];
                let quiet = ends.into_iter().flatten().map(|w| Point2::new(w[0], w[1])).collect();
                (SmoothPath::new(&waypoints), quiet)
            }
        };
        Self {
            id,
            spec: spec.clone(),
            path,
            quiet,
            speed,
            speed_omega: std::f64::consts::TAU / rng.random_range(3.0..7.0),
            speed_phase: rng.random_range(0.0..std::f64::consts::TAU),
            wander_wavelength: rng.random_range(3.0..6.0),
            wander_phase: rng.random_range(0.0..std::f64::consts::TAU),
            gait_phase: rng.random_range(0.0..std::f64::consts::TAU),
            lag: 0.0,
            pace: 1.0,
            waited: 0.0,
            walk_on: 0.0,
        }
    }

    /// The time on the mover's own schedule at world time `t`: behind by the seconds it gave way.
    fn schedule(&self, t: f64) -> f64 {
        t - self.lag
    }

    /// Advances the mover's giving way by `dt` seconds at world time `t`, for a robot of
    /// `robot_radius` that was at `robot` one reaction time ago (see [`Mover::reaction`]). It
    /// slows down and stands short of the robot where the robot is in its way ahead, and goes on
    /// when the way is clear, or when it has waited longer than its patience.
    pub fn give_way(&mut self, t: f64, dt: f64, robot: Point2<f64>, robot_radius: f64) {
        let manners = self.manners();
        if self.speed == 0.0 || dt.is_nan() || dt <= 0.0 {
            return;
        }
        let target = if self.walk_on > 0.0 {
            self.walk_on -= dt;
            1.0
        } else {
            match self.free_way(t, robot, manners.reach + robot_radius, manners.look) {
                Some(free) => ((free - manners.stop) / (manners.look - manners.stop)).clamp(0.0, 1.0),
                None => 1.0,
            }
        };
        let (down, up) = (manners.decel * dt / self.speed, manners.accel * dt / self.speed);
        self.pace = target.clamp(self.pace - down, self.pace + up).clamp(0.0, 1.0);
        self.lag += (1.0 - self.pace) * dt;
        self.waited = if self.pace < 0.05 { self.waited + dt } else { 0.0 };
        if self.waited > PATIENCE {
            self.waited = 0.0;
            self.walk_on = WALK_ON;
        }
    }

    /// Seconds between a robot's move and this mover's reaction to it.
    pub fn reaction(&self) -> f64 {
        self.manners().reaction
    }

    fn manners(&self) -> Manners {
        match self.spec.kind {
            MoverKind::Person => PERSON_MANNERS,
            MoverKind::Cart => CART_MANNERS,
        }
    }

    /// Distance (m) along the mover's way, within `look`, to where its centre would come closer
    /// than `clearance` to `robot`; `None` when the robot is not in its way (or behind it).
    fn free_way(&self, t: f64, robot: Point2<f64>, clearance: f64, look: f64) -> Option<f64> {
        const STEP: f64 = 0.1;
        let now = self.schedule(t);
        let here = self.center(now);
        let dt = STEP / self.speed;
        let mut walked = 0.0;
        let mut previous = here;
        let mut k = 1;
        while walked < look {
            let ahead = self.center(now + k as f64 * dt);
            walked += (ahead - previous).norm();
            previous = ahead;
            k += 1;
            // A robot it is already leaving behind is not in its way.
            let dist = (ahead - robot).norm();
            if dist < clearance && dist < (here - robot).norm() {
                return Some(walked);
            }
            if k > 200 {
                break;
            }
        }
        None
    }

    /// Distance walked by time `t`, with the slow speed changes of a real walker integrated.
    fn distance(&self, t: f64) -> f64 {
        let tau = (t - self.spec.start).max(0.0);
        if self.speed == 0.0 || tau == 0.0 {
            return 0.0;
        }
        let (w, phi, a) = (self.speed_omega, self.speed_phase, SPEED_VARIATION);
        self.speed * (tau - a / w * ((w * tau + phi).cos() - phi.cos()))
    }

    /// Arc length on the path for a distance walked, and whether the mover walks backwards.
    fn on_path(&self, d: f64) -> (f64, bool) {
        let len = self.path.length();
        if len <= 0.0 {
            return (0.0, false);
        }
        match self.spec.end {
            EndMode::Stop => (d.min(len), false),
            // A pingpong path is built as a closed loop with its U-turns in it.
            EndMode::Loop | EndMode::Pingpong => (d.rem_euclid(len), false),
        }
    }

    /// Centre position at time `t`, before the heading is known.
    fn center(&self, t: f64) -> Point2<f64> {
        let d = self.distance(t);
        let (s, _) = self.on_path(d);
        let (p, tangent) = self.path.at(s);
        if self.spec.wander == 0.0 {
            return p;
        }
        let nearest_quiet = self.quiet.iter().map(|q| (p - q).norm()).fold(f64::INFINITY, f64::min);
        let fade = (nearest_quiet / WANDER_FADE).clamp(0.0, 1.0);
        let normal = Vector2::new(-tangent.y, tangent.x);
        let offset = self.spec.wander
            * fade
            * (std::f64::consts::TAU * s / self.wander_wavelength + self.wander_phase).sin();
        p + normal * offset
    }

    /// Velocity at time `t`, with the pace at which it gives way.
    pub fn velocity(&self, t: f64) -> Vector2<f64> {
        self.pace * self.scheduled_velocity(self.schedule(t))
    }

    /// Velocity at schedule time `t` (central difference of the centre's motion).
    fn scheduled_velocity(&self, t: f64) -> Vector2<f64> {
        const H: f64 = 1e-3;
        (self.center(t + H) - self.center(t - H)) / (2.0 * H)
    }

    /// Pose at time `t`: the centre, facing where it moves (or along the path when still).
    pub fn pose(&self, t: f64) -> Pose2 {
        let t = self.schedule(t);
        let c = self.center(t);
        let v = self.scheduled_velocity(t);
        let theta = if v.norm() > 1e-6 {
            v.y.atan2(v.x)
        } else {
            let (s, backwards) = self.on_path(self.distance(t));
            let (_, tangent) = self.path.at(s);
            let tangent = if backwards { -tangent } else { tangent };
            tangent.y.atan2(tangent.x)
        };
        Pose2::new(c.x, c.y, theta)
    }

    /// The shapes the lidar sees at time `t`, with their placements.
    pub fn shapes(&self, t: f64) -> Vec<(Isometry2<f64>, Shape)> {
        let pose = self.pose(t);
        let iso = pose.isometry();
        match (self.spec.kind, self.spec.body) {
            (MoverKind::Cart, _) => vec![(
                iso,
                Shape::Cuboid(Vector2::new(self.spec.size[0] / 2.0, self.spec.size[1] / 2.0)),
            )],
            (MoverKind::Person, Body::Circle) => vec![(iso, Shape::Ball(BODY_RADIUS))],
            (MoverKind::Person, Body::Legs) => {
                let swing = self.leg_swing(t);
                [(swing, LEG_HALF_GAP), (-swing, -LEG_HALF_GAP)]
                    .into_iter()
                    .map(|(along, across)| {
                        let offset = Isometry2::translation(along, across);
                        (iso * offset, Shape::Ball(LEG_RADIUS))
                    })
                    .collect()
            }
        }
    }

    /// Forward offset of the left leg (the right leg has the opposite one). The amplitude keeps
    /// the stance leg nearly still, as in a real gait; it is zero for a person standing.
    fn leg_swing(&self, t: f64) -> f64 {
        let v = self.velocity(t).norm();
        if v < 0.05 {
            return 0.0;
        }
        let stride = (0.9 + 0.3 * v).clamp(0.8, 1.5);
        let amplitude = 0.9 * stride / std::f64::consts::TAU;
        amplitude * (std::f64::consts::TAU * self.distance(self.schedule(t)) / stride + self.gait_phase).sin()
    }
}

/// The closed loop a pingpong mover walks: out along `way`, a U-turn of `radius` beyond the last
/// waypoint, back along `way`, and a U-turn before the first waypoint that ends on it heading out
/// again. People and carts do not reverse on the spot at full speed; an instant reversal would
/// also be an infinite acceleration that no tracker could follow. Returns the loop's waypoints
/// and the apexes of its two U-turns, or `None` for a path without length.
fn pingpong_loop(
    way: &[[f64; 2]],
    radius: f64,
    side: TurnSide,
) -> Option<(Vec<[f64; 2]>, Vec<Point2<f64>>)> {
    /// Points on each half circle: dense enough that the smooth curve follows the circle.
    const TURN_POINTS: usize = 6;
    let points: Vec<Point2<f64>> = way.iter().map(|w| Point2::new(w[0], w[1])).collect();
    let (first, last) = (*points.first()?, *points.last()?);
    let second = *points.iter().find(|p| (*p - first).norm() > 1e-9)?;
    let before_last = *points.iter().rev().find(|p| (*p - last).norm() > 1e-9)?;
    let sign = match side {
        TurnSide::Left => 1.0,
        TurnSide::Right => -1.0,
    };
    let aside = |v: Vector2<f64>| sign * Vector2::new(-v.y, v.x);
    // The half circle entered at `entry` heading `heading`, from just after entry to its exit.
    let half_circle = |entry: Point2<f64>, heading: Vector2<f64>| {
        let centre = entry + radius * aside(heading);
        (1..=TURN_POINTS).map(move |k| {
            let phi = std::f64::consts::PI * k as f64 / TURN_POINTS as f64;
            centre - radius * phi.cos() * aside(heading) + radius * phi.sin() * heading
        })
    };
    let out = (last - before_last).normalize();
    let back = (first - second).normalize();
    // Enter the turn at the start so that it ends on the first waypoint.
    let start_entry = first - 2.0 * radius * aside(back);
    let end_apex = last + radius * (out + aside(out));
    let start_apex = start_entry + radius * (back + aside(back));
    let inner = &points[1..points.len() - 1];
    let loop_points: Vec<Point2<f64>> = points
        .iter()
        .copied()
        .chain(half_circle(last, out))
        .chain(inner.iter().rev().copied())
        .chain(std::iter::once(start_entry))
        // The last point of the start turn is the first waypoint, where the loop closes.
        .chain(half_circle(start_entry, back).take(TURN_POINTS - 1))
        .collect();
    let loop_way = loop_points.iter().map(|p| [p.x, p.y]).collect();
    Some((loop_way, vec![first, end_apex, start_apex]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn walker(end: EndMode) -> MoverSpec {
        MoverSpec {
            kind: MoverKind::Person,
            name: "w".into(),
            body: Body::Legs,
            path: vec![[0.0, 0.0], [10.0, 0.0]],
            speed: 1.0,
            start: 1.0,
            end,
            turn: TurnSide::Left,
            size: [1.0, 1.0],
            wander: 0.0,
            jitter: 0.0,
            reflectivity: None,
        }
    }

    #[test]
    fn walker_waits_then_walks_at_about_its_speed() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let m = Mover::new(0, &walker(EndMode::Stop), &mut rng);
        assert_eq!(m.pose(0.5).x, 0.0);
        let speed = m.velocity(4.0).norm();
        assert!(speed > 0.75 && speed < 1.25, "{speed}");
        // Stops at the end of the path.
        assert!((m.pose(100.0).x - 10.0).abs() < 1e-9);
        assert!(m.velocity(100.0).norm() < 1e-9);
    }

    #[test]
    fn pingpong_turns_back() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let m = Mover::new(0, &walker(EndMode::Pingpong), &mut rng);
        // Find a time well into the way back.
        let t = (1..400).map(|k| k as f64 * 0.1).find(|&t| m.velocity(t).x < -0.5);
        assert!(t.is_some(), "never walked back");
    }

    #[test]
    fn pingpong_turns_around_on_a_curve_without_stopping() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let m = Mover::new(0, &walker(EndMode::Pingpong), &mut rng);
        let (mut slowest, mut fastest, mut max_accel) = (f64::INFINITY, 0.0_f64, 0.0_f64);
        for k in 0..4000 {
            let t = 1.5 + k as f64 * 0.01;
            let v = m.velocity(t);
            slowest = slowest.min(v.norm());
            fastest = fastest.max(v.norm());
            max_accel = max_accel.max(((m.velocity(t + 0.01) - v) / 0.01).norm());
        }
        // Two round trips of the 10 m path: the speed stays near 1 m/s through the turns, and
        // the acceleration stays within what a person manages.
        assert!(slowest > 0.7 && fastest < 1.3, "{slowest}..{fastest}");
        assert!(max_accel < 5.0, "{max_accel}");
        // The walk still reaches both ends.
        let xs: Vec<f64> = (0..4000).map(|k| m.pose(1.5 + k as f64 * 0.01).x).collect();
        assert!(xs.iter().any(|&x| x > 9.9) && xs.iter().any(|&x| x < 0.1));
    }

    #[test]
    fn two_legs_stay_near_the_centre() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let m = Mover::new(0, &walker(EndMode::Stop), &mut rng);
        for k in 0..50 {
            let t = 1.0 + k as f64 * 0.1;
            let c = m.pose(t).position();
            for (iso, _) in m.shapes(t) {
                let leg = Point2::from(iso.translation.vector);
                assert!((leg - c).norm() < 0.35);
            }
        }
    }
}
