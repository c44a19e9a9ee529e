//! Bindings of the velocity check against predicted movers, and of its settings.

use dynslam_core::nav::avoid::{choose_velocity as core_choose, AvoidConfig, LethalCells, MovingObstacle};
use nalgebra::{Point2, Vector2};
use numpy::{PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;

use crate::nav::{PyFlowMap, PyNavMap};
use crate::{to_py_err, DynslamError};

/// The settings of `choose_velocity`, validated; an argument left out (None) takes the core's
/// default, which is where the defaults are written (see dynslam_core::nav::avoid::AvoidConfig).
#[pyclass(name = "AvoidConfig", module = "dynslam._core", frozen)]
pub struct PyAvoidConfig {
    inner: AvoidConfig,
}

#[pymethods]
impl PyAvoidConfig {
    /// The settings; the error names the first field out of range.
    #[new]
    #[pyo3(signature = (*, robot_radius = None, margin = None, horizon = None, static_horizon = None,
        evade_static_horizon = None, step = None, max_speed = None, max_accel = None, directions = None,
        flow_weight = None, flow_max_turn = None, braking = None, commit_weight = None, stop_at_walls = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        robot_radius: Option<f64>,
        margin: Option<f64>,
        horizon: Option<f64>,
        static_horizon: Option<f64>,
        evade_static_horizon: Option<f64>,
        step: Option<f64>,
        max_speed: Option<f64>,
        max_accel: Option<f64>,
        directions: Option<usize>,
        flow_weight: Option<f64>,
        flow_max_turn: Option<f64>,
        braking: Option<bool>,
        commit_weight: Option<f64>,
        stop_at_walls: Option<bool>,
    ) -> PyResult<Self> {
        let d = AvoidConfig::default();
        let inner = AvoidConfig {
            robot_radius: robot_radius.unwrap_or(d.robot_radius),
            margin: margin.unwrap_or(d.margin),
            horizon: horizon.unwrap_or(d.horizon),
            static_horizon: static_horizon.unwrap_or(d.static_horizon),
            evade_static_horizon: evade_static_horizon.unwrap_or(d.evade_static_horizon),
            step: step.unwrap_or(d.step),
            max_speed: max_speed.unwrap_or(d.max_speed),
            max_accel: max_accel.unwrap_or(d.max_accel),
            directions: directions.unwrap_or(d.directions),
            flow_weight: flow_weight.unwrap_or(d.flow_weight),
            flow_max_turn: flow_max_turn.unwrap_or(d.flow_max_turn),
            braking: braking.unwrap_or(d.braking),
            commit_weight: commit_weight.unwrap_or(d.commit_weight),
            stop_at_walls: stop_at_walls.unwrap_or(d.stop_at_walls),
        };
        inner.validate().map_err(to_py_err)?;
        Ok(Self { inner })
    }

    /// Radius of the robot's footprint (m).
    #[getter]
    fn robot_radius(&self) -> f64 {
        self.inner.robot_radius
    }
    /// Gap (m) kept between the robot's footprint and a mover's over the horizon.
    #[getter]
    fn margin(&self) -> f64 {
        self.inner.margin
    }
    /// Seconds looked ahead.
    #[getter]
    fn horizon(&self) -> f64 {
        self.inner.horizon
    }
    /// Seconds of the wanted velocity's roll-out checked against the lethal cells.
    #[getter]
    fn static_horizon(&self) -> f64 {
        self.inner.static_horizon
    }
    /// Seconds of a step aside's roll-out checked against the lethal cells.
    #[getter]
    fn evade_static_horizon(&self) -> f64 {
        self.inner.evade_static_horizon
    }
    /// Seconds between the points of a roll-out.
    #[getter]
    fn step(&self) -> f64 {
        self.inner.step
    }
    /// Fastest speed (m/s) the check may give the robot.
    #[getter]
    fn max_speed(&self) -> f64 {
        self.inner.max_speed
    }
    /// Largest change of velocity per second (m/s²).
    #[getter]
    fn max_accel(&self) -> f64 {
        self.inner.max_accel
    }
    /// Directions tried around the circle.
    #[getter]
    fn directions(&self) -> usize {
        self.inner.directions
    }
    /// Weight of the prediction along the ways others took against straight on.
    #[getter]
    fn flow_weight(&self) -> f64 {
        self.inner.flow_weight
    }
    /// Fastest turn (rad/s) of a prediction along the ways others took.
    #[getter]
    fn flow_max_turn(&self) -> f64 {
        self.inner.flow_max_turn
    }
    /// Whether steps aside are also judged held for a while and then braked.
    #[getter]
    fn braking(&self) -> bool {
        self.inner.braking
    }
    /// Weight of the change from the previous cycle's step aside.
    #[getter]
    fn commit_weight(&self) -> f64 {
        self.inner.commit_weight
    }
    /// Whether a straight-on prediction stops where it would walk into a wall.
    #[getter]
    fn stop_at_walls(&self) -> bool {
        self.inner.stop_at_walls
    }

    fn __repr__(&self) -> String {
        let c = &self.inner;
        format!(
            "AvoidConfig(robot_radius={}, margin={}, horizon={}, static_horizon={}, evade_static_horizon={}, step={}, \
             max_speed={}, max_accel={}, directions={}, flow_weight={}, flow_max_turn={}, braking={}, commit_weight={}, \
             stop_at_walls={})",
            c.robot_radius,
            c.margin,
            c.horizon,
            c.static_horizon,
            c.evade_static_horizon,
            c.step,
            c.max_speed,
            c.max_accel,
            c.directions,
            c.flow_weight,
            c.flow_max_turn,
            c.braking,
            c.commit_weight,
            c.stop_at_walls
        )
    }
}

/// Picks a safe velocity near `wanted` (see dynslam_core::nav::avoid). `nav_map`'s static
/// lethal cells (its walls, not its dynamic objects) are where the robot's centre must not go;
/// None for none. `movers` is an (M, 6) array of x, y, vx, vy, radius, half_length (a capsule
/// along the velocity); `previous` the step aside the robot executes. Returns (vx, vy,
/// clearance, evasive).
#[pyfunction]
#[pyo3(signature = (nav_map, position, current, wanted, movers, previous = None, flow = None, config = None))]
#[allow(clippy::too_many_arguments)]
fn choose_velocity(
    py: Python<'_>,
    nav_map: Option<PyRef<'_, PyNavMap>>,
    position: (f64, f64),
    current: (f64, f64),
    wanted: (f64, f64),
    movers: PyReadonlyArray2<'_, f64>,
    previous: Option<(f64, f64)>,
    flow: Option<PyRef<'_, PyFlowMap>>,
    config: Option<PyRef<'_, PyAvoidConfig>>,
) -> PyResult<(f64, f64, f64, bool)> {
    let shape = movers.shape();
    if shape[1] != 6 {
        return Err(DynslamError::new_err(format!(
            "movers: expected shape (M, 6), got ({}, {})",
            shape[0], shape[1]
        )));
    }
    let movers: Vec<MovingObstacle> = movers
        .as_array()
        .rows()
        .into_iter()
        .map(|r| MovingObstacle {
            position: Point2::new(r[0], r[1]),
            velocity: Vector2::new(r[2], r[3]),
            radius: r[4],
            half_length: r[5],
        })
        .collect();
    let config = config.map_or_else(AvoidConfig::default, |c| c.inner);
    let lethal = nav_map.as_deref().map(|m| LethalCells::of_map(&m.map));
    let flow_map = flow.as_deref().map(|f| &f.flow);
    let choice = py
        .detach(|| {
            core_choose(
                Point2::new(position.0, position.1),
                Vector2::new(current.0, current.1),
                Vector2::new(wanted.0, wanted.1),
                previous.map(|p| Vector2::new(p.0, p.1)),
                &movers,
                lethal.as_ref(),
                flow_map,
                &config,
            )
        })
        .map_err(to_py_err)?;
    Ok((choice.velocity.x, choice.velocity.y, choice.clearance, choice.evasive))
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyAvoidConfig>()?;
    m.add_function(wrap_pyfunction!(choose_velocity, m)?)?;
    Ok(())
}
