//! The last check between the planner's command and the robot: a velocity that keeps clear of
//! the people and vehicles the tracker predicts, over the next seconds.
//!
//! The planner's rules (stop when an object comes within 0.5 m of the path ahead, then plan
//! anew) keep the path clear, but people walk where they like: a robot that stands still while
//! someone walks into it has still collided. [`choose_velocity`] takes the velocity the path
//! follower wants and a set of candidates around it (every direction at full and two lesser
//! speeds, and standing still), rolls each out over [`AvoidConfig::horizon`] with the robot's
//! acceleration limit against every mover's predictions and the static lethal cells, and keeps
//! the wanted velocity if it stays clear, else the candidate with the least cost: intrusion
//! into the margin, weighted to trust near predictions more than far ones, against deviation
//! from the wanted velocity.
//!
//! - A mover is predicted straight on at its velocity and, given a [`FlowMap`], along the ways
//!   others were seen to take from where it is; a candidate is charged the worse of the two.
//!   Straight on, a cart at the end of its aisle drives into the wall; it turns round.
//! - A step aside is judged held for the whole horizon and also held for a while and then
//!   braked, by the better of these: the robot decides anew every cycle, and a step of a metre
//!   that clears one walker should not be refused because three metres would meet another.
//!
//! Hard thresholds ("the nearest safe candidate, else the one with most clearance") did worse
//! in simulation: with no safe candidate they picked moves that kept clearance for 3 s at the
//! price of running out of room. Turning hypotheses (left and right on a metre's circle) made
//! the robot give way to turns nobody made, and collide more.

use nalgebra::{Point2, Vector2};

use crate::error::{finite, CoreError, Result};
use crate::nav::{FlowMap, NavMap};

/// A moving object as the tracker predicts it: constant velocity from its current position.
/// Its footprint is a capsule: the points within `radius` of the segment of `half_length` on
/// either side of the centre along the velocity (a disc when `half_length` is 0 or the object
/// stands still), so that a cart 1.2 m long and 0.7 m wide is not a disc 1.4 m across.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MovingObstacle {
    /// Current centre (m).
    pub position: Point2<f64>,
    /// Velocity (m/s).
    pub velocity: Vector2<f64>,
    /// Radius of its footprint around its axis (m).
    pub radius: f64,
    /// Half the length of its axis along the velocity (m).
    pub half_length: f64,
}

/// Most steps a roll-out may have: a step of a microsecond would make a check take hours.
const MAX_STEPS: f64 = 10_000.0;

/// Below this speed (m/s) a mover's heading is unknown and its footprint a disc.
const HEADING_SPEED: f64 = 0.2;

impl MovingObstacle {
    /// Where the footprint is `t` seconds ahead, straight on at its velocity.
    fn predicted(&self, t: f64) -> Placement {
        let speed = self.velocity.norm();
        let axis = (speed >= HEADING_SPEED).then(|| self.velocity / speed);
        Placement {
            centre: self.position + self.velocity * t,
            axis,
        }
    }
}

/// A mover's footprint at one moment of a prediction.
#[derive(Debug, Clone, Copy)]
struct Placement {
    centre: Point2<f64>,
    /// Unit heading, or None when the mover stands (its heading unknown).
    axis: Option<Vector2<f64>>,
}

impl Placement {
    /// Distance from `p` to the footprint's axis: the segment of `half_length` either side of
    /// the centre along the heading, or the centre itself (less `half_length`) when standing.
    fn axis_distance(&self, p: Point2<f64>, half_length: f64) -> f64 {
        match self.axis {
            Some(axis) if half_length > 0.0 => {
                let along = (p - self.centre)
                    .dot(&axis)
                    .clamp(-half_length, half_length);
                (p - (self.centre + axis * along)).norm()
            }
            _ => (p - self.centre).norm() - half_length.max(0.0),
        }
    }
}

/// Every mover's placements at every step of the horizon, under each hypothesis of its
/// motion: straight on, and along the ways others were seen to take (when a [`FlowMap`] is
/// given).
struct Forecast {
    /// Steps of the horizon (placements per hypothesis: one more).
    steps: usize,
    /// Per mover: per hypothesis (straight first), its weight and its placements per step.
    placements: Vec<Vec<(f64, Vec<Placement>)>>,
}

impl Forecast {
    fn new(
        movers: &[MovingObstacle],
        steps: usize,
        flow: Option<&FlowMap>,
        lethal: Option<&LethalCells<'_>>,
        config: &AvoidConfig,
    ) -> Self {
        let placements = movers
            .iter()
            .map(|m| {
                let mut straight: Vec<Placement> = (0..=steps)
                    .map(|k| m.predicted(k as f64 * config.step))
                    .collect();
                if let Some(lethal) = lethal.filter(|_| config.stop_at_walls) {
                    stop_at_walls(&mut straight, lethal);
                }
                let mut hypotheses = vec![(1.0, straight)];
                if m.velocity.norm() < HEADING_SPEED {
                    return hypotheses;
                }
                if let Some(flow) = flow.filter(|f| !f.is_empty() && config.flow_weight > 0.0) {
                    let speed = m.velocity.norm();
                    let mut path = vec![Placement {
                        centre: m.position,
                        axis: Some(m.velocity / speed),
                    }];
                    path.extend(
                        flow.predict(
                            m.position,
                            m.velocity,
                            steps,
                            config.step,
                            config.flow_max_turn,
                        )
                        .into_iter()
                        .map(|(centre, axis)| Placement { centre, axis }),
                    );
                    hypotheses.push((config.flow_weight, path));
                }
                hypotheses
            })
            .collect();
        Self { steps, placements }
    }
}

/// Holds a straight-on prediction where it would first walk from free space into a wall (a
/// lethal cell): people and carts do not walk through walls, they stop or turn, and a robot
/// that steps aside from a walker heading for the end wall of a dead end may step into the
/// walker's turn. A mover that starts in a lethal cell (walking along a wall closer than the
/// robot's radius) is not held by it.
fn stop_at_walls(placements: &mut [Placement], lethal: &LethalCells<'_>) {
    let Some(first) = placements.first() else { return };
    if lethal.lethal(first.centre) {
        return;
    }
    if let Some(k) = placements.iter().position(|p| lethal.lethal(p.centre)) {
        let held = placements[k - 1];
        for p in &mut placements[k..] {
            *p = held;
        }
    }
}

/// Static cells the robot's centre must not enter: a row-major mask, row 0 at the bottom.
#[derive(Debug, Clone, Copy)]
pub struct LethalCells<'a> {
    /// One entry a cell, nonzero where the robot's centre may not be.
    pub cells: &'a [u8],
    /// Cells a row.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// World position of the lower-left corner of cell (0, 0).
    pub origin: Point2<f64>,
    /// Metres a cell.
    pub resolution: f64,
}

impl<'a> LethalCells<'a> {
    /// The static lethal cells of a navigation map: walls and shelves inflated by the map's
    /// robot radius, without the dynamic objects (the movers are checked on their own).
    pub fn of_map(map: &'a NavMap) -> Self {
        Self {
            cells: map.static_lethal(),
            width: map.width(),
            height: map.height(),
            origin: map.origin(),
            resolution: map.resolution(),
        }
    }

    fn check(&self) -> Result<()> {
        if self.cells.len() != self.width.saturating_mul(self.height) {
            return Err(CoreError::LengthMismatch {
                what: "lethal cells",
                left_name: "cells",
                left: self.cells.len(),
                right_name: "width * height",
                right: self.width.saturating_mul(self.height),
            });
        }
        finite("lethal.origin.x", self.origin.x)?;
        finite("lethal.origin.y", self.origin.y)?;
        if !(self.resolution.is_finite() && self.resolution > 0.0) {
            return Err(CoreError::OutOfRange {
                field: "lethal.resolution".into(),
                value: self.resolution,
                expected: "> 0".into(),
            });
        }
        Ok(())
    }

    /// Whether `p` is in a lethal cell; outside the grid counts as free (unknown to the map).
    fn lethal(&self, p: Point2<f64>) -> bool {
        let fx = (p.x - self.origin.x) / self.resolution;
        let fy = (p.y - self.origin.y) / self.resolution;
        if !(fx >= 0.0 && fy >= 0.0) {
            return false;
        }
        let (ix, iy) = (fx as usize, fy as usize);
        ix < self.width && iy < self.height && self.cells[iy * self.width + ix] != 0
    }
}

/// Settings of [`choose_velocity`]. The defaults are the ones the navigation runs with; the
/// Python bindings expose them (`_core.AvoidConfig`) and the navigation's config reads them
/// from there, so that they are written here only.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AvoidConfig {
    /// Radius of the robot's footprint (m). Default 0.3.
    pub robot_radius: f64,
    /// Gap (m) to keep between the robot's footprint and a mover's over the horizon. Default
    /// 0.25: collisions are counted below 0.1, and predictions drift as people change pace.
    pub margin: f64,
    /// Seconds to look ahead. Default 3.0: long enough that backing away from a walker who
    /// keeps coming (safe for 2 s, caught up after) loses to stepping aside, and a walker at
    /// 1.5 m/s is seen 4.5 m ahead, where a robot at 0.6 m/s still has time to step 0.7 m aside.
    pub horizon: f64,
    /// Seconds of each roll-out checked against the lethal cells. Default 0.6: the path
    /// follower turns with the path, so a straight roll-out of 3 s would run into walls the
    /// path goes around, and a robot approaching a narrow gap would refuse every velocity.
    pub static_horizon: f64,
    /// Seconds of an evasive candidate's roll-out (one other than the wanted velocity) checked
    /// against the lethal cells. Default 1.5: a robot stepping out of a walker's way must not
    /// back itself into a corner where the walker still reaches it.
    pub evade_static_horizon: f64,
    /// Seconds between the points of a roll-out. Default 0.1.
    pub step: f64,
    /// Fastest speed (m/s) the check may give the robot. Default 1.0, above its cruising speed
    /// on a path: walkers go 0.8-1.5 m/s, and one that catches up from behind cannot be escaped
    /// at 0.6 m/s.
    pub max_speed: f64,
    /// Largest change of velocity per second (m/s²), the platform's. Default 1.0.
    pub max_accel: f64,
    /// Directions tried around the circle. Default 16.
    pub directions: usize,
    /// Weight of the prediction along the ways others took (a [`FlowMap`]) against straight
    /// on. Default 1.0: where people and vehicles keep to ways, that is where they go.
    pub flow_weight: f64,
    /// Fastest turn (rad/s) of a prediction along the ways others took. Default 3.0: a walker
    /// turning round on half a metre at 1.5 m/s.
    pub flow_max_turn: f64,
    /// Whether steps aside are also judged held for a while and then braked (see
    /// [`choose_velocity`]). Default true.
    pub braking: bool,
    /// Weight of the change from the previous cycle's step aside (in units of the top speed,
    /// squared) in a candidate's cost. Default 1.0, as much as deviating from the wanted
    /// velocity: a platform under `max_accel` needs |Δv| / `max_accel` seconds to carry out a
    /// step aside (up to 2 s for a reversal), so a check that re-chooses every cycle among
    /// near-equal steps, as the predictions jitter, has the robot execute their average, which
    /// no roll-out judged: in the closed loop (seeds 7094 and 7015) eight directions in a second
    /// kept the robot braking at half its rate towards the walker, 0.3 m further. A robot whose
    /// radio passes a velocity about every half second needs it all the more. (It was 0.0 in
    /// the simulator, taken for a platform whose every command acts at once, which its
    /// acceleration limit is not; 0.0 measured 12 against 15 collisions in 40 oblivious explore
    /// runs then, within the noise of such counts.)
    pub commit_weight: f64,
    /// Whether a straight-on prediction stops where it would walk from free space into a
    /// lethal cell (see `stop_at_walls`). Default true.
    pub stop_at_walls: bool,
}

impl Default for AvoidConfig {
    fn default() -> Self {
        Self {
            robot_radius: 0.3,
            margin: 0.25,
            horizon: 3.0,
            static_horizon: 0.6,
            evade_static_horizon: 1.5,
            step: 0.1,
            max_speed: 1.0,
            max_accel: 1.0,
            directions: 16,
            flow_weight: 1.0,
            flow_max_turn: 3.0,
            braking: true,
            commit_weight: 1.0,
            stop_at_walls: true,
        }
    }
}

impl AvoidConfig {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<()> {
        let positive = |field: &str, v: f64, hi: f64| -> Result<()> {
            finite(field, v)?;
            if v > 0.0 && v <= hi {
                Ok(())
            } else {
                Err(CoreError::OutOfRange {
                    field: field.into(),
                    value: v,
                    expected: format!("> 0 and <= {hi}"),
                })
            }
        };
        positive("robot_radius", self.robot_radius, 100.0)?;
        finite("margin", self.margin)?;
        if !(0.0..=100.0).contains(&self.margin) {
            return Err(CoreError::OutOfRange {
                field: "margin".into(),
                value: self.margin,
                expected: "0..=100".into(),
            });
        }
        positive("horizon", self.horizon, 60.0)?;
        positive("step", self.step, self.horizon)?;
        if self.horizon / self.step > MAX_STEPS {
            return Err(CoreError::OutOfRange {
                field: "step".into(),
                value: self.step,
                expected: format!("at least horizon / {MAX_STEPS} (at most {MAX_STEPS} steps a roll-out)"),
            });
        }
        positive("static_horizon", self.static_horizon, 60.0)?;
        positive("evade_static_horizon", self.evade_static_horizon, 60.0)?;
        positive("max_speed", self.max_speed, 100.0)?;
        positive("max_accel", self.max_accel, 1000.0)?;
        for (field, v) in [
            ("flow_weight", self.flow_weight),
            ("flow_max_turn", self.flow_max_turn),
            ("commit_weight", self.commit_weight),
        ] {
            finite(field, v)?;
            if !(0.0..=100.0).contains(&v) {
                return Err(CoreError::OutOfRange {
                    field: field.into(),
                    value: v,
                    expected: "0..=100".into(),
                });
            }
        }
        if !(1..=360).contains(&self.directions) {
            return Err(CoreError::OutOfRange {
                field: "directions".into(),
                value: self.directions as f64,
                expected: "1..=360".into(),
            });
        }
        Ok(())
    }
}

/// The velocity [`choose_velocity`] picked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Choice {
    /// The velocity to command (m/s, world frame).
    pub velocity: Vector2<f64>,
    /// Smallest predicted gap (m) between footprints over the horizon with it (infinite when
    /// nothing moves nearby).
    pub clearance: f64,
    /// Whether it differs from the wanted velocity because that one was unsafe.
    pub evasive: bool,
}

/// Picks the velocity to command: `wanted` if it keeps [`AvoidConfig::margin`] from every
/// mover and out of `lethal` over the horizon; else, of the candidates that stay out of
/// `lethal`, the one that best trades intrusion into the margin (deeper and sooner costs more,
/// overlap ten times more) against deviation from `wanted`. `current` is the robot's velocity now; the roll-outs
/// reach each candidate within the acceleration limit. Non-finite inputs are errors.
#[allow(clippy::too_many_arguments)] // the robot's state, its movers and its map: each a separate input
pub fn choose_velocity(
    position: Point2<f64>,
    current: Vector2<f64>,
    wanted: Vector2<f64>,
    previous: Option<Vector2<f64>>,
    movers: &[MovingObstacle],
    lethal: Option<&LethalCells<'_>>,
    flow: Option<&FlowMap>,
    config: &AvoidConfig,
) -> Result<Choice> {
    config.validate()?;
    for (field, v) in [
        ("position.x", position.x),
        ("position.y", position.y),
        ("current.x", current.x),
        ("current.y", current.y),
        ("wanted.x", wanted.x),
        ("wanted.y", wanted.y),
    ] {
        finite(field, v)?;
    }
    for (i, m) in movers.iter().enumerate() {
        for (name, v) in [
            ("x", m.position.x),
            ("y", m.position.y),
            ("vx", m.velocity.x),
            ("vy", m.velocity.y),
            ("radius", m.radius),
            ("half_length", m.half_length),
        ] {
            finite(&format!("movers[{i}].{name}"), v)?;
        }
        for (name, v) in [("radius", m.radius), ("half_length", m.half_length)] {
            if v < 0.0 {
                return Err(CoreError::OutOfRange {
                    field: format!("movers[{i}].{name}"),
                    value: v,
                    expected: ">= 0".into(),
                });
            }
        }
    }
    if let Some(l) = lethal {
        l.check()?;
    }
    let wanted = clamp_norm(wanted, config.max_speed);
    let steps = (config.horizon / config.step).ceil().max(1.0) as usize;
    let forecast = Forecast::new(movers, steps, flow, lethal, config);
    let first = rollout(
        position,
        current,
        wanted,
        None,
        movers,
        &forecast,
        lethal,
        config.static_horizon,
        config,
    );
    // A step aside is judged by its best variant: held, or held for a while and then braked
    // to a stop. A robot that would dodge one walker by 3 m at 1 m/s and meet another on the
    // way is better judged by the metre it needs and then standing still; it decides anew
    // every cycle anyway.
    let evade = |target: Vector2<f64>| {
        let held = rollout(
            position,
            current,
            target,
            None,
            movers,
            &forecast,
            lethal,
            config.evade_static_horizon,
            config,
        );
        // Standing still braked is standing still.
        if !config.braking || target == Vector2::zeros() {
            return held;
        }
        BRAKE_AFTER
            .iter()
            .map(|&hold| {
                rollout(
                    position,
                    current,
                    target,
                    Some(hold),
                    movers,
                    &forecast,
                    lethal,
                    config.horizon,
                    config,
                )
            })
            .fold(held, |best, r| {
                if !r.hits_static && (best.hits_static || r.intrusion < best.intrusion) {
                    r
                } else {
                    best
                }
            })
    };
    if !first.hits_static && first.intrusion == 0.0 {
        return Ok(Choice {
            velocity: wanted,
            clearance: first.clearance,
            evasive: false,
        });
    }
    let mut best: Option<(f64, Vector2<f64>, f64)> = None;
    let mut consider = |v: Vector2<f64>, r: Rollout| {
        if r.hits_static {
            return;
        }
        let deviation = (v - wanted).norm() / config.max_speed;
        // Once stepping aside, keep to the step: a robot that swings from one side to the
        // other every cycle crosses the walker's way, above all when its commands go over a
        // radio that passes one every half second.
        let swing = previous.map_or(0.0, |p| (v - p).norm() / config.max_speed);
        let cost = INTRUSION_WEIGHT * r.intrusion + deviation * deviation + config.commit_weight * swing * swing;
        if best.is_none_or(|(c, _, _)| cost < c) {
            best = Some((cost, v, r.clearance));
        }
    };
    consider(wanted, first);
    consider(Vector2::zeros(), evade(Vector2::zeros()));
    // The previous step aside is a candidate of its own only where committing to it counts.
    if let Some(p) = previous.filter(|_| config.commit_weight > 0.0).map(|p| clamp_norm(p, config.max_speed)) {
        consider(p, evade(p));
    }
    for k in 0..config.directions {
        let a = std::f64::consts::TAU * k as f64 / config.directions as f64;
        let dir = Vector2::new(a.cos(), a.sin());
        for fraction in [1.0, 2.0 / 3.0, 1.0 / 3.0] {
            let v = dir * config.max_speed * fraction;
            consider(v, evade(v));
        }
    }
    Ok(match best {
        Some((_, v, c)) => Choice {
            velocity: v,
            clearance: c,
            evasive: v != wanted,
        },
        // Every candidate runs into a wall: stand still and let the planner find a way.
        None => Choice {
            velocity: Vector2::zeros(),
            clearance: first.clearance,
            evasive: true,
        },
    })
}

/// Weight of the intrusion (m² s) against the squared deviation from the wanted velocity (in
/// units of the top speed): 1 cm of intrusion for 1 s outweighs turning 30 % of the top speed.
const INTRUSION_WEIGHT: f64 = 1000.0;
/// Seconds a step aside is held before braking, in its braked variants.
const BRAKE_AFTER: [f64; 3] = [0.5, 1.0, 2.0];
/// Metres a mover's predicted footprint grows per second ahead: a walker who slows, speeds up
/// or turns by 10 % of 1.5 m/s is 0.15 m off after a second.
const GROWTH_PER_S: f64 = 0.15;
/// Time constant (s) of the trust in a prediction: intrusions 1.5 s ahead count 37 % as much
/// as intrusions now, as people change course.
const TRUST_TIME: f64 = 1.5;

fn clamp_norm(v: Vector2<f64>, max: f64) -> Vector2<f64> {
    let n = v.norm();
    if n > max {
        v * (max / n)
    } else {
        v
    }
}

/// What one roll-out of a candidate velocity found.
#[derive(Debug, Clone, Copy)]
struct Rollout {
    /// Smallest footprint gap to a mover (m).
    clearance: f64,
    /// Sum over the roll-out of (margin - gap)² · step · trust(t) where the gap is below the
    /// margin, ten times more where the footprints overlap.
    intrusion: f64,
    /// Whether the robot's centre enters a lethal cell.
    hits_static: bool,
}

/// Rolls the robot out from `current` towards `target` (held for `hold` seconds then braked to
/// a stop, or held throughout) within the acceleration limit, against
/// the movers' constant-velocity predictions and the lethal cells.
#[allow(clippy::too_many_arguments)] // one roll-out's inputs; a struct would only rename them
fn rollout(
    start: Point2<f64>,
    current: Vector2<f64>,
    target: Vector2<f64>,
    hold: Option<f64>,
    movers: &[MovingObstacle],
    forecast: &Forecast,
    lethal: Option<&LethalCells<'_>>,
    static_horizon: f64,
    config: &AvoidConfig,
) -> Rollout {
    let dv_max = config.max_accel * config.step;
    let (mut p, mut v) = (start, current);
    let mut out = Rollout {
        clearance: f64::INFINITY,
        intrusion: 0.0,
        hits_static: false,
    };
    let account = |p: Point2<f64>, k: usize, out: &mut Rollout| {
        let t = k as f64 * config.step;
        // The footprint grows with the time ahead: people change pace and course.
        let growth = GROWTH_PER_S * t;
        let mut penalty = 0.0_f64;
        for (m, hypotheses) in movers.iter().zip(&forecast.placements) {
            let grown = m.radius + growth;
            let mut worst = 0.0_f64;
            for (h, (weight, placements)) in hypotheses.iter().enumerate() {
                let gap =
                    placements[k].axis_distance(p, m.half_length) - grown - config.robot_radius;
                if h == 0 {
                    out.clearance = out.clearance.min(gap);
                }
                if gap < config.margin {
                    let depth = config.margin - gap;
                    let overlap = if gap < 0.0 { 10.0 } else { 1.0 };
                    worst = worst.max(weight * overlap * depth * depth);
                }
            }
            penalty += worst;
        }
        out.intrusion += penalty * config.step * (-t / TRUST_TIME).exp();
    };
    account(p, 0, &mut out);
    for k in 1..=forecast.steps {
        let t = k as f64 * config.step;
        let aim = if hold.is_some_and(|h| t > h + 1e-9) {
            Vector2::zeros()
        } else {
            target
        };
        v += clamp_norm(aim - v, dv_max);
        p += v * config.step;
        account(p, k, &mut out);
        // Moving away from a wall the robot already touches is allowed; entering one is not.
        if t <= static_horizon + 1e-9 && lethal.is_some_and(|l| l.lethal(p) && !l.lethal(start)) {
            out.hits_static = true;
            return out;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The choice for a robot standing at `at` that wants to stay there.
    fn standing(
        at: Point2<f64>,
        movers: &[MovingObstacle],
        lethal: Option<&LethalCells<'_>>,
        flow: Option<&FlowMap>,
        config: &AvoidConfig,
    ) -> Result<Choice> {
        choose_velocity(at, Vector2::zeros(), Vector2::zeros(), None, movers, lethal, flow, config)
    }

    /// 100 x 100 lethal cells of 0.1 m from (-5, -5).
    fn grid_100(cells: &[u8]) -> LethalCells<'_> {
        LethalCells { cells, width: 100, height: 100, origin: Point2::new(-5.0, -5.0), resolution: 0.1 }
    }

    fn walker(x: f64, y: f64, vx: f64, vy: f64) -> MovingObstacle {
        MovingObstacle {
            position: Point2::new(x, y),
            velocity: Vector2::new(vx, vy),
            radius: 0.25,
            half_length: 0.0,
        }
    }

    #[test]
    fn keeps_the_wanted_velocity_when_nothing_is_near() {
        let c = AvoidConfig::default();
        let wanted = Vector2::new(0.5, 0.0);
        let choice = choose_velocity(
            Point2::origin(),
            wanted,
            wanted,
            None,
            &[walker(0.0, 6.0, 1.0, 0.0)],
            None,
            None,
            &c,
        )
        .expect("ok");
        assert_eq!(choice.velocity, wanted);
        assert!(!choice.evasive);
    }

    #[test]
    fn a_standing_robot_steps_aside_from_a_walker_coming_at_it() {
        let c = AvoidConfig::default();
        // A walker 2.5 m ahead walking straight at the robot at 1.2 m/s.
        let movers = [walker(2.5, 0.0, -1.2, 0.0)];
        let choice = standing(Point2::origin(), &movers, None, None, &c)
        .expect("ok");
        assert!(choice.evasive);
        assert!(choice.clearance > 0.15, "{choice:?}");
        // It steps sideways, not backwards along the walker's line.
        assert!(choice.velocity.y.abs() > 0.2, "{choice:?}");
    }

    /// Drives the robot under the acceleration limit, 0.1 s a cycle, as the closed loop does,
    /// against a walker coming head-on at 1.2 m/s whose tracked sideways velocity jitters by
    /// `jitter` m/s from cycle to cycle; returns the sides (sign of y) of the steps aside
    /// chosen, in order, and the smallest true gap between footprints.
    fn head_on_with_jitter(config: &AvoidConfig, jitter: f64) -> (Vec<f64>, f64) {
        let dt = 0.1;
        let (mut p, mut v) = (Point2::origin(), Vector2::new(0.5, 0.0));
        let mut w = Point2::new(4.0, 0.0);
        let wv = Vector2::new(-1.2, 0.0);
        let mut previous = None;
        let (mut sides, mut gap) = (Vec::new(), f64::INFINITY);
        for k in 0..40 {
            let seen = walker(w.x, w.y, wv.x, if k % 2 == 0 { jitter } else { -jitter });
            let choice =
                choose_velocity(p, v, Vector2::new(0.5, 0.0), previous, &[seen], None, None, config).expect("ok");
            previous = choice.evasive.then_some(choice.velocity);
            if choice.evasive && choice.velocity.y.abs() > 0.1 {
                sides.push(choice.velocity.y.signum());
            }
            v += clamp_norm(choice.velocity - v, config.max_accel * dt);
            p += v * dt;
            w += wv * dt;
            gap = gap.min((p - w).norm() - 0.25 - config.robot_radius);
        }
        (sides, gap)
    }

    #[test]
    fn keeps_to_the_side_it_stepped_to_while_the_prediction_jitters() {
        // Either side will do; a tracker's velocity jitters by a few cm/s from scan to scan. A
        // check that re-chooses the side every cycle has the robot, which needs a second to
        // change its velocity by 1 m/s, execute the average of both: straight on.
        let reversals = |sides: &[f64]| sides.windows(2).filter(|s| s[0] != s[1]).count();
        let defaults = AvoidConfig::default();
        for jitter in [0.0, 0.05, 0.1] {
            let (sides, gap) = head_on_with_jitter(&defaults, jitter);
            assert!(!sides.is_empty(), "it steps aside");
            assert_eq!(reversals(&sides), 0, "jitter {jitter}: {sides:?}");
            assert!(gap > 0.25, "jitter {jitter}: gap {gap}");
        }
        // Without the commitment the same jitter swings it from side to side.
        let swinging = AvoidConfig { commit_weight: 0.0, ..defaults };
        let (sides, _) = head_on_with_jitter(&swinging, 0.1);
        assert!(reversals(&sides) >= 2, "{sides:?}");
    }

    #[test]
    fn does_not_step_into_a_wall() {
        let c = AvoidConfig::default();
        // A wall of lethal cells along y >= 0.5 (grid of 0.1 m from (-5, -5), 100 x 100).
        let cells: Vec<u8> = (0..100 * 100)
            .map(|i| u8::from((i / 100) as f64 * 0.1 - 5.0 >= 0.5))
            .collect();
        let lethal = grid_100(&cells);
        let movers = [walker(2.5, 0.0, -1.2, 0.0)];
        let choice = standing(Point2::origin(), &movers, Some(&lethal), None, &c)
        .expect("ok");
        assert!(choice.velocity.y < 0.0, "{choice:?}");
    }

    #[test]
    fn the_walls_of_a_navigation_map_are_its_static_lethal_cells() {
        // Occupied cells along y >= 0.8 (0.1 m cells from (-5, -5)), lethal within 0.3 m.
        let values: Vec<i8> = (0..100 * 100).map(|i| if (i / 100) as f64 * 0.1 - 5.0 >= 0.8 { 100 } else { 0 }).collect();
        let mut map = NavMap::from_classes(&values, 100, 100, 0.1, Point2::new(-5.0, -5.0), crate::nav::NavConfig::default())
            .expect("valid");
        // A person stamped on the robot's other side is not a wall to the velocity check.
        let person = crate::nav::DynamicFootprint::new(Point2::new(0.0, -0.8), 0.3, Vector2::zeros());
        map.set_dynamic_objects(&[person], 0.0, 0.25).expect("ok");
        let lethal = LethalCells::of_map(&map);
        assert!(lethal.lethal(Point2::new(0.0, 0.7)) && !lethal.lethal(Point2::new(0.0, -0.8)));
        let movers = [walker(2.5, 0.0, -1.2, 0.0)];
        let choice = standing(Point2::origin(), &movers, Some(&lethal), None, &AvoidConfig::default()).expect("ok");
        assert!(choice.evasive && choice.velocity.y < 0.0, "{choice:?}");
    }

    #[test]
    fn a_walker_heading_for_a_wall_is_not_foreseen_through_it() {
        let c = AvoidConfig::default();
        // A shelf of lethal cells over x 0..1, y -1..1 (0.1 m cells from (-5, -5)); the robot
        // stands behind it at (1.8, 0), and a walker heads for its other side at 1.2 m/s.
        let cells: Vec<u8> = (0..100 * 100)
            .map(|i| {
                let (x, y) = ((i % 100) as f64 * 0.1 - 5.0, (i / 100) as f64 * 0.1 - 5.0);
                u8::from((0.0..1.0).contains(&x) && (-1.0..1.0).contains(&y))
            })
            .collect();
        let lethal = grid_100(&cells);
        let movers = [walker(-2.0, 0.0, 1.2, 0.0)];
        let at = Point2::new(1.8, 0.0);
        // Foreseen through the shelf it would reach the robot in 3 s; it stops at the shelf.
        let choice = standing(at, &movers, Some(&lethal), None, &c).expect("ok");
        assert!(!choice.evasive, "{choice:?}");
        assert!(choice.clearance > 0.5, "{choice:?}");
        // Without the map the same walker is foreseen walking on, and the robot steps aside.
        assert!(standing(at, &movers, None, None, &c).expect("ok").evasive);
        // A walker seen in lethal cells (along a wall, closer than the robot fits) walks on.
        let along = [walker(0.5, -0.5, 0.0, 1.2)];
        let beside = standing(Point2::new(0.5, 1.6), &along, Some(&lethal), None, &c).expect("ok");
        assert!(beside.evasive, "{beside:?}");
    }

    #[test]
    fn a_cart_is_a_capsule_along_its_way_not_a_wide_disc() {
        // A cart 1.2 m long, 0.7 m wide, driving along x at 2 m/s, 0.9 m beside the robot's lane.
        let cart = MovingObstacle {
            position: Point2::new(-3.0, 0.9),
            velocity: Vector2::new(2.0, 0.0),
            radius: 0.35,
            half_length: 0.25,
        };
        // Beside its axis the gap is 0.9 - 0.35; ahead of it, the length counts.
        let now = cart.predicted(0.0);
        assert!((now.axis_distance(Point2::new(-3.0, 0.0), cart.half_length) - 0.9).abs() < 1e-12);
        assert!((now.axis_distance(Point2::new(-1.0, 0.9), cart.half_length) - 1.75).abs() < 1e-12);
        // Standing still it is a disc of the half length plus its radius.
        let still = MovingObstacle {
            velocity: Vector2::zeros(),
            ..cart
        };
        let now = still.predicted(0.0);
        assert!(
            (now.axis_distance(Point2::new(-3.0, 0.0), still.half_length) - 0.65).abs() < 1e-12
        );
        // The robot in its lane, going along, keeps going: the capsule leaves the lane clear.
        let c = AvoidConfig {
            margin: 0.1,
            ..AvoidConfig::default()
        };
        let wanted = Vector2::new(0.5, 0.0);
        let choice =
            choose_velocity(Point2::origin(), wanted, wanted, None, &[cart], None, None, &c).expect("ok");
        assert!(choice.velocity.y.abs() < 0.2, "{choice:?}");
    }

    #[test]
    fn a_mover_is_foreseen_along_the_way_others_took() {
        // Others have come along y = 0 heading +x, turned left on a quarter circle of 1 m at
        // x = 2 and gone on up along x = 3; the robot stands at (3.35, 1.8), far from the
        // straight line. With the flow map it steps away.
        let mut flow = FlowMap::new(0.2, 0.5).expect("valid");
        let mut pts = Vec::new();
        let mut vel = Vec::new();
        for k in 0..20 {
            pts.push(Point2::new(k as f64 * 0.1, 0.0));
            vel.push(Vector2::new(1.0, 0.0));
            pts.push(Point2::new(3.0, 1.0 + k as f64 * 0.1));
            vel.push(Vector2::new(0.0, 1.0));
        }
        for k in 0..16 {
            let a = -std::f64::consts::FRAC_PI_2 + k as f64 * 0.1;
            pts.push(Point2::new(2.0 + a.cos(), 1.0 + a.sin()));
            vel.push(Vector2::new(-a.sin(), a.cos()));
        }
        for _ in 0..10 {
            flow.record(&pts, &vel, 0.1).expect("ok");
        }
        let movers = [walker(1.0, 0.0, 1.0, 0.0)];
        let c = AvoidConfig::default();
        let robot = Point2::new(3.35, 1.8);
        let blind = standing(robot, &movers, None, None, &c)
        .expect("ok");
        assert!(!blind.evasive, "{blind:?}");
        let seeing = standing(robot, &movers, None, Some(&flow), &c)
        .expect("ok");
        assert!(seeing.evasive, "{seeing:?}");
    }

    #[test]
    fn bad_input_is_an_error_naming_it() {
        let c = AvoidConfig::default();
        let movers = [MovingObstacle {
            position: Point2::new(f64::NAN, 0.0),
            velocity: Vector2::zeros(),
            radius: 0.2,
            half_length: 0.0,
        }];
        let err = standing(Point2::origin(), &movers, None, None, &c)
        .unwrap_err();
        assert!(err.to_string().contains("movers[0].x"), "{err}");
        let bad = AvoidConfig { horizon: 0.0, ..c };
        assert!(standing(Point2::origin(), &[], None, None, &bad)
        .is_err());
        let bad = AvoidConfig {
            flow_weight: f64::NAN,
            ..c
        };
        let err = standing(Point2::origin(), &[], None, None, &bad)
        .unwrap_err();
        assert!(err.to_string().contains("flow_weight"), "{err}");
        let short = [0u8; 3];
        let lethal = LethalCells {
            cells: &short,
            width: 2,
            height: 2,
            origin: Point2::origin(),
            resolution: 0.1,
        };
        assert!(standing(Point2::origin(), &[], Some(&lethal), None, &c)
        .is_err());
    }
}
