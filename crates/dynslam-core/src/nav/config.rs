//! [`NavConfig`]: the parameters of the navigation map, with their defaults and validation.

use crate::error::{CoreError, Result};

/// What the navigation map makes of unknown cells (ROS value −1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum UnknownPolicy {
    /// Unknown space is free: cost 0, not an obstacle.
    Free,
    /// Unknown space is an obstacle: lethal, and inflated like an occupied cell.
    Lethal,
    /// Unknown space is traversable at this cost in `[0, 1]` (not inflated); the planner
    /// prefers known free space but may cross unknown space when it saves enough travel.
    Cost(f64),
}

impl UnknownPolicy {
    /// Reads `"free"`, `"lethal"`, or a number in `[0, 1]` (the cost), as a command line or a
    /// binding would pass it. `field` names the value in errors.
    pub fn parse(field: &str, text: &str) -> Result<Self> {
        let t = text.trim();
        match t.to_ascii_lowercase().as_str() {
            "free" => return Ok(Self::Free),
            "lethal" => return Ok(Self::Lethal),
            _ => {}
        }
        let cost: f64 = t.parse().map_err(|_| CoreError::Config {
            source_name: field.to_string(),
            message: format!("unknown policy {text:?}: expected \"free\", \"lethal\" or a cost in [0, 1]"),
        })?;
        let policy = Self::Cost(cost);
        policy.validate(field)?;
        Ok(policy)
    }

    fn validate(&self, field: &str) -> Result<()> {
        if let Self::Cost(c) = *self {
            if !c.is_finite() {
                return Err(CoreError::NotFinite { field: field.to_string(), value: c });
            }
            if !(0.0..=1.0).contains(&c) {
                return Err(out_of_range(field, c, "a cost in [0, 1]"));
            }
        }
        Ok(())
    }
}

/// Default robot radius (m): cells whose centre is at most this far from an obstacle centre are
/// lethal.
pub const DEFAULT_ROBOT_RADIUS: f64 = 0.3;
/// Default inflation radius (m): beyond it the inflation cost is 0.
pub const DEFAULT_INFLATION_RADIUS: f64 = 0.8;
/// Default decay (1/m) of the inflation cost `exp(−decay · (d − robot_radius))`.
pub const DEFAULT_COST_DECAY: f64 = 5.0;
/// Default cost scale: a cell of cost `c` costs `1 + cost_scale · c` times its length to cross.
pub const DEFAULT_COST_SCALE: f64 = 5.0;
/// Default cost of unknown space under [`UnknownPolicy::Cost`].
pub const DEFAULT_UNKNOWN_COST: f64 = 0.5;

/// Parameters of a [`NavMap`](super::navmap::NavMap).
///
/// # Costs
/// Each traversable cell has a cost `c` in `[0, 1]`; entering it over a step of length `ℓ`
/// costs `ℓ · (1 + cost_scale · c)`, so free space costs its length and the planner's octile
/// heuristic stays admissible. With `d` the distance from the cell centre to the nearest
/// obstacle cell centre:
/// - `d <= robot_radius`: lethal (never entered);
/// - `robot_radius < d <= inflation_radius`: `c = exp(−cost_decay · (d − robot_radius))`;
/// - farther: `c = 0`, or the unknown cost for unknown cells under [`UnknownPolicy::Cost`].
///
/// A *small obstacle* (a blob of occupied cells at most `small_obstacle_size` across, such as a
/// person standing, whose two legs are all the lidar sees of them) is measured as if it were
/// `small_obstacle_berth` nearer: the robot keeps that much more room from it.
///
/// # Defaults
/// `robot_radius` 0.3 m, `inflation_radius` 0.8 m, `cost_decay` 5 /m (the cost falls to 0.08
/// at the inflation radius), `cost_scale` 5, `unknown` [`UnknownPolicy::Cost`]`(0.5)`,
/// `occupied_threshold` 0.65 and `free_threshold` 0.35 (those of
/// [`GridConfig`](crate::grid::GridConfig)), no small-obstacle berth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavConfig {
    /// Radius of the robot (m); obstacles are grown by it into lethal space.
    pub robot_radius: f64,
    /// Distance (m) from an obstacle out to which the inflation cost is non-zero; at least
    /// `robot_radius`.
    pub inflation_radius: f64,
    /// Decay rate (1/m) of the inflation cost beyond the robot radius.
    pub cost_decay: f64,
    /// Weight of a cell's cost against its length (0: costs ignored, shortest paths).
    pub cost_scale: f64,
    /// What unknown cells become.
    pub unknown: UnknownPolicy,
    /// A raw value `v` in `0..=100` (ROS occupancy in percent) is occupied when
    /// `v / 100 > occupied_threshold`.
    pub occupied_threshold: f64,
    /// A raw value `v` in `0..=100` is free when `v / 100 < free_threshold`; values in between
    /// and `-1` are unknown.
    pub free_threshold: f64,
    /// Largest extent (m, along x and along y) of a blob of occupied cells given the extra
    /// berth; 0: none.
    pub small_obstacle_size: f64,
    /// Extra distance (m) kept from small obstacles.
    pub small_obstacle_berth: f64,
}

impl Default for NavConfig {
    fn default() -> Self {
        Self {
            robot_radius: DEFAULT_ROBOT_RADIUS,
            inflation_radius: DEFAULT_INFLATION_RADIUS,
            cost_decay: DEFAULT_COST_DECAY,
            cost_scale: DEFAULT_COST_SCALE,
            unknown: UnknownPolicy::Cost(DEFAULT_UNKNOWN_COST),
            occupied_threshold: 0.65,
            free_threshold: 0.35,
            small_obstacle_size: 0.0,
            small_obstacle_berth: 0.0,
        }
    }
}

pub(crate) fn out_of_range(field: &str, value: f64, expected: &str) -> CoreError {
    CoreError::OutOfRange { field: field.to_string(), value, expected: expected.to_string() }
}

/// `value` if it is finite and at least `min`, else an error naming `field`.
pub(crate) fn finite_at_least(field: &str, value: f64, min: f64, expected: &str) -> Result<f64> {
    if !value.is_finite() {
        return Err(CoreError::NotFinite { field: field.to_string(), value });
    }
    if value < min {
        return Err(out_of_range(field, value, expected));
    }
    Ok(value)
}

impl NavConfig {
    /// The configuration, or an error naming the first field that is not finite or out of range.
    pub fn validate(&self) -> Result<()> {
        finite_at_least("nav.robot_radius", self.robot_radius, 0.0, "a radius >= 0 m")?;
        finite_at_least(
            "nav.inflation_radius",
            self.inflation_radius,
            self.robot_radius,
            "a radius >= robot_radius",
        )?;
        finite_at_least("nav.cost_decay", self.cost_decay, 0.0, "a rate >= 0 per m")?;
        finite_at_least("nav.cost_scale", self.cost_scale, 0.0, ">= 0")?;
        if self.cost_scale > 1e6 {
            return Err(out_of_range("nav.cost_scale", self.cost_scale, "at most 1e6"));
        }
        self.unknown.validate("nav.unknown")?;
        for (field, value) in
            [("nav.small_obstacle_size", self.small_obstacle_size), ("nav.small_obstacle_berth", self.small_obstacle_berth)]
        {
            finite_at_least(field, value, 0.0, "a distance >= 0 m")?;
            if value > 10.0 {
                return Err(out_of_range(field, value, "at most 10 m"));
            }
        }
        if !(self.free_threshold > 0.0 && self.free_threshold <= 1.0) {
            return Err(out_of_range("nav.free_threshold", self.free_threshold, "in (0, 1]"));
        }
        if !(self.occupied_threshold >= self.free_threshold && self.occupied_threshold < 1.0) {
            return Err(out_of_range(
                "nav.occupied_threshold",
                self.occupied_threshold,
                "in [free_threshold, 1)",
            ));
        }
        Ok(())
    }

    /// The step weight `1 + cost_scale · cost` of a traversable cell of cost `cost`.
    pub fn weight(&self, cost: f32) -> f32 {
        1.0 + self.cost_scale as f32 * cost
    }

    /// The inflation cost of a cell at distance `d` (m) from the nearest obstacle: `None` if
    /// lethal, else a cost in `[0, 1]`.
    pub fn inflation_cost(&self, d: f64) -> Option<f32> {
        if d <= self.robot_radius {
            None
        } else if d <= self.inflation_radius {
            Some((-self.cost_decay * (d - self.robot_radius)).exp() as f32)
        } else {
            Some(0.0)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_documented() {
        let c = NavConfig::default();
        c.validate().expect("valid");
        assert_eq!((c.robot_radius, c.inflation_radius), (0.3, 0.8));
        assert_eq!(c.unknown, UnknownPolicy::Cost(0.5));
        assert_eq!(c.inflation_cost(0.3), None);
        assert_eq!(c.inflation_cost(0.31).map(|v| v > 0.9), Some(true));
        assert_eq!(c.inflation_cost(0.81), Some(0.0));
        assert!((c.inflation_cost(0.8).unwrap_or(0.0) - (-2.5f32).exp()).abs() < 1e-6);
    }

    #[test]
    fn bad_fields_are_named() {
        let d = NavConfig::default();
        for (cfg, field) in [
            (NavConfig { robot_radius: f64::NAN, ..d }, "nav.robot_radius"),
            (NavConfig { robot_radius: -0.1, ..d }, "nav.robot_radius"),
            (NavConfig { inflation_radius: 0.1, ..d }, "nav.inflation_radius"),
            (NavConfig { cost_decay: f64::INFINITY, ..d }, "nav.cost_decay"),
            (NavConfig { cost_scale: -1.0, ..d }, "nav.cost_scale"),
            (NavConfig { unknown: UnknownPolicy::Cost(2.0), ..d }, "nav.unknown"),
            (NavConfig { unknown: UnknownPolicy::Cost(f64::NAN), ..d }, "nav.unknown"),
            (NavConfig { free_threshold: 0.0, ..d }, "nav.free_threshold"),
            (NavConfig { occupied_threshold: 0.1, ..d }, "nav.occupied_threshold"),
            (NavConfig { small_obstacle_size: f64::NAN, ..d }, "nav.small_obstacle_size"),
            (NavConfig { small_obstacle_berth: -0.2, ..d }, "nav.small_obstacle_berth"),
            (NavConfig { small_obstacle_berth: 1e9, ..d }, "nav.small_obstacle_berth"),
        ] {
            let err = cfg.validate().expect_err("invalid");
            assert!(err.to_string().contains(field), "{err}");
        }
    }

    #[test]
    fn policies_parse() {
        assert_eq!(UnknownPolicy::parse("u", "free"), Ok(UnknownPolicy::Free));
        assert_eq!(UnknownPolicy::parse("u", " Lethal "), Ok(UnknownPolicy::Lethal));
        assert_eq!(UnknownPolicy::parse("u", "0.25"), Ok(UnknownPolicy::Cost(0.25)));
        assert!(UnknownPolicy::parse("u", "maybe").is_err());
        assert!(UnknownPolicy::parse("u", "1.5").is_err());
        assert!(UnknownPolicy::parse("u", "nan").is_err());
    }
}
