//! Where and which way people and vehicles have been seen moving: a map of motion patterns
//! that predicts a mover along the ways others took, not along a straight line.
//!
//! A constant-velocity prediction of a cart at the end of its aisle runs on into the wall; the
//! cart turns round. Halls have ways that people and vehicles keep to, and a robot that has
//! watched them for a while knows that at this end of the aisle the cart comes back along the
//! other side (the idea of "maps of dynamics", as CLiFF-maps keep them). [`FlowMap`] keeps, per
//! cell of a world-anchored grid, the seconds of motion seen in each of eight headings;
//! [`FlowMap::predict`] moves a mover step by step, at its own speed, turning it towards the
//! headings seen in the cell it is in that lie within 90° of its own. Where nothing has been
//! seen it goes straight on. The map is sparse: a hall's ways touch a few thousand cells.

use std::collections::HashMap;
use std::f64::consts::TAU;

use nalgebra::{Point2, Vector2};

use crate::error::{finite, CoreError, Result};

/// Headings a cell tells apart (45° each).
const BINS: usize = 8;
/// Farthest from the origin (in cells) a record may be: 10^6 cells of 0.1 m is 100 km.
const MAX_INDEX: f64 = 1.0e6;

/// Seconds of motion per cell and heading; see the [module documentation](self).
#[derive(Debug, Clone)]
pub struct FlowMap {
    resolution: f64,
    min_seconds: f64,
    cells: HashMap<(i64, i64), [f32; BINS]>,
}

impl FlowMap {
    /// An empty map of cells `resolution` metres wide (0.05..=5), cell (0, 0) from the world
    /// origin. A cell steers a prediction once it has seen `min_seconds` of motion in the
    /// headings within 90° of the mover's.
    pub fn new(resolution: f64, min_seconds: f64) -> Result<Self> {
        if !(resolution.is_finite() && (0.05..=5.0).contains(&resolution)) {
            return Err(CoreError::OutOfRange {
                field: "flow.resolution".into(),
                value: resolution,
                expected: "0.05..=5 m".into(),
            });
        }
        if !(min_seconds.is_finite() && min_seconds > 0.0 && min_seconds <= 3600.0) {
            return Err(CoreError::OutOfRange {
                field: "flow.min_seconds".into(),
                value: min_seconds,
                expected: "> 0 and <= 3600 s".into(),
            });
        }
        Ok(Self {
            resolution,
            min_seconds,
            cells: HashMap::new(),
        })
    }

    /// Metres a cell.
    pub fn resolution(&self) -> f64 {
        self.resolution
    }

    /// Cells that have seen motion.
    pub fn len(&self) -> usize {
        self.cells.len()
    }

    /// Whether no motion has been recorded.
    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    fn key(&self, p: Point2<f64>) -> (i64, i64) {
        (
            (p.x / self.resolution).floor() as i64,
            (p.y / self.resolution).floor() as i64,
        )
    }

    fn bin(v: Vector2<f64>) -> usize {
        let a = v.y.atan2(v.x).rem_euclid(TAU);
        ((a / TAU * BINS as f64).round() as usize) % BINS
    }

    fn bin_direction(b: usize) -> Vector2<f64> {
        let a = b as f64 * TAU / BINS as f64;
        Vector2::new(a.cos(), a.sin())
    }

    /// Adds `seconds` of motion at `velocity` to the cell holding each `positions[i]` (with
    /// `velocities[i]`); movers slower than 0.2 m/s have no heading and are skipped. Every
    /// entry is checked before any is recorded; an error names the first bad one.
    pub fn record(
        &mut self,
        positions: &[Point2<f64>],
        velocities: &[Vector2<f64>],
        seconds: f64,
    ) -> Result<()> {
        if positions.len() != velocities.len() {
            return Err(CoreError::LengthMismatch {
                what: "flow record",
                left_name: "positions",
                left: positions.len(),
                right_name: "velocities",
                right: velocities.len(),
            });
        }
        finite("flow.seconds", seconds)?;
        if !(0.0..=3600.0).contains(&seconds) {
            return Err(CoreError::OutOfRange {
                field: "flow.seconds".into(),
                value: seconds,
                expected: "0..=3600".into(),
            });
        }
        for (i, (p, v)) in positions.iter().zip(velocities).enumerate() {
            for (field, x) in [("x", p.x), ("y", p.y), ("vx", v.x), ("vy", v.y)] {
                finite(&format!("flow[{i}].{field}"), x)?;
            }
            let far = p.x.abs().max(p.y.abs());
            if far / self.resolution > MAX_INDEX {
                return Err(CoreError::OutOfRange {
                    field: format!("flow[{i}].position"),
                    value: far,
                    expected: format!("within {} m of the origin", MAX_INDEX * self.resolution),
                });
            }
        }
        for (p, v) in positions.iter().zip(velocities) {
            if v.norm() < 0.2 {
                continue;
            }
            let key = self.key(*p);
            self.cells.entry(key).or_insert([0.0; BINS])[Self::bin(*v)] += seconds as f32;
        }
        Ok(())
    }

    /// The heading the cells around `p` suggest for a mover heading along `heading` (a unit
    /// vector): the mean of the headings within 90° of it seen in the cell holding `p` and its
    /// eight neighbours, weighted by their seconds, or None when they have seen less than
    /// `min_seconds` of such motion.
    pub fn steer(&self, p: Point2<f64>, heading: Vector2<f64>) -> Option<Vector2<f64>> {
        let (kx, ky) = self.key(p);
        let mut sum = Vector2::zeros();
        let mut seconds = 0.0;
        for dy in -1..=1 {
            for dx in -1..=1 {
                let Some(bins) = self.cells.get(&(kx + dx, ky + dy)) else {
                    continue;
                };
                for (b, &s) in bins.iter().enumerate() {
                    let d = Self::bin_direction(b);
                    if s > 0.0 && d.dot(&heading) > 1e-9 {
                        sum += d * f64::from(s);
                        seconds += f64::from(s);
                    }
                }
            }
        }
        let n = sum.norm();
        (seconds >= self.min_seconds && n > 1e-9).then(|| sum / n)
    }

    /// Positions and unit headings of a mover at `position` moving at `velocity`, after
    /// `step, 2·step, …, steps·step` seconds: at its own speed, turned at each step towards
    /// the heading its cell suggests ([`FlowMap::steer`]) by at most `max_turn` radians per
    /// second, straight on where the cell suggests nothing. A mover slower than 0.2 m/s stays
    /// where it is with no heading.
    pub fn predict(
        &self,
        position: Point2<f64>,
        velocity: Vector2<f64>,
        steps: usize,
        step: f64,
        max_turn: f64,
    ) -> Vec<(Point2<f64>, Option<Vector2<f64>>)> {
        let speed = velocity.norm();
        if !(speed >= 0.2 && speed.is_finite()) {
            return vec![(position, None); steps];
        }
        let mut heading = velocity / speed;
        let mut p = position;
        let max_angle = (max_turn * step).max(0.0);
        let mut out = Vec::with_capacity(steps);
        for _ in 0..steps {
            if let Some(wanted) = self.steer(p, heading) {
                let angle =
                    (heading.x * wanted.y - heading.y * wanted.x).atan2(heading.dot(&wanted));
                let turn = angle.clamp(-max_angle, max_angle);
                let (s, c) = turn.sin_cos();
                heading =
                    Vector2::new(c * heading.x - s * heading.y, s * heading.x + c * heading.y);
            }
            p += heading * (speed * step);
            out.push((p, Some(heading)));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A map that has watched a mover go along y = 0 to x = 5, turn round on a circle of
    /// radius 1 to the left and come back along y = 2, `laps` times at 1 m/s.
    fn lane(laps: usize) -> FlowMap {
        let mut f = FlowMap::new(0.2, 1.0).expect("valid");
        for _ in 0..laps {
            let mut pts = Vec::new();
            let mut vel = Vec::new();
            for k in 0..50 {
                pts.push(Point2::new(k as f64 * 0.1, 0.0));
                vel.push(Vector2::new(1.0, 0.0));
            }
            for k in 0..=31 {
                let a = -std::f64::consts::FRAC_PI_2 + k as f64 * 0.1;
                pts.push(Point2::new(5.0 + a.cos(), 1.0 + a.sin()));
                vel.push(Vector2::new(-a.sin(), a.cos()));
            }
            for k in 0..50 {
                pts.push(Point2::new(5.0 - k as f64 * 0.1, 2.0));
                vel.push(Vector2::new(-1.0, 0.0));
            }
            f.record(&pts, &vel, 0.1).expect("ok");
        }
        f
    }

    #[test]
    fn a_mover_is_predicted_round_the_turn_others_took() {
        let f = lane(10);
        // From (3, 0) heading +x at 1 m/s: straight on it would be at (9, 0) after 6 s.
        let path = f.predict(Point2::new(3.0, 0.0), Vector2::new(1.0, 0.0), 60, 0.1, 3.0);
        let (end, heading) = path[59];
        assert!(end.y > 1.5, "came round to the way back: {end:?}");
        assert!(end.x < 5.5, "{end:?}");
        assert!(heading.expect("moving").x < -0.7, "{heading:?}");
        // It never runs past the turn's far side.
        assert!(path.iter().all(|(p, _)| p.x < 6.4), "{path:?}");
    }

    #[test]
    fn a_mover_going_the_other_way_or_where_nothing_was_seen_goes_straight() {
        let f = lane(10);
        // Across the lane, heading +y: no heading within 90° at (3, -1) ... nothing seen there.
        let path = f.predict(Point2::new(3.0, -3.0), Vector2::new(0.0, 1.0), 10, 0.1, 3.0);
        assert!(
            (path[9].0 - Point2::new(3.0, -2.0)).norm() < 1e-9,
            "{:?}",
            path[9]
        );
        // On the way out, heading back (-x): the cell's +x motion is behind, it goes straight.
        let path = f.predict(Point2::new(3.0, 0.0), Vector2::new(-1.0, 0.0), 10, 0.1, 3.0);
        assert!(
            (path[9].0 - Point2::new(2.0, 0.0)).norm() < 1e-9,
            "{:?}",
            path[9]
        );
        // Too little seen: one lap of 0.1 s per cell is under min_seconds.
        let thin = lane(1);
        assert!(thin
            .steer(Point2::new(5.9, 1.0), Vector2::new(0.0, 1.0))
            .is_none());
        // A mover standing still stays.
        let still = f.predict(Point2::new(1.0, 1.0), Vector2::new(0.05, 0.0), 3, 0.1, 3.0);
        assert!(still
            .iter()
            .all(|(p, h)| *p == Point2::new(1.0, 1.0) && h.is_none()));
    }

    #[test]
    fn bad_input_is_an_error_naming_it() {
        assert!(FlowMap::new(0.0, 1.0).is_err());
        assert!(FlowMap::new(0.2, f64::NAN).is_err());
        let mut f = FlowMap::new(0.2, 1.0).expect("valid");
        let pts = [Point2::new(0.0, 0.0), Point2::new(f64::NAN, 0.0)];
        let vel = [Vector2::new(1.0, 0.0); 2];
        let err = f.record(&pts, &vel, 0.1).unwrap_err();
        assert!(err.to_string().contains("flow[1].x"), "{err}");
        assert!(f.is_empty(), "nothing recorded when an entry is bad");
        assert!(f.record(&pts[..1], &vel, 0.1).is_err());
        let err = f
            .record(&[Point2::new(1e9, 0.0)], &vel[..1], 0.1)
            .unwrap_err();
        assert!(err.to_string().contains("flow[0].position"), "{err}");
    }
}
