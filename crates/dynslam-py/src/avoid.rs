//! Bindings of the velocity check against predicted movers.

use dynslam_core::nav::avoid::{
    choose_velocity as core_choose, AvoidConfig, LethalCells, MovingObstacle,
};
use nalgebra::{Point2, Vector2};
use numpy::{PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;

use crate::nav::PyFlowMap;
use crate::{to_py_err, DynslamError};

/// Picks a safe velocity near `wanted` (see dynslam_core::nav::avoid). `movers` is an (M, 6) array of
/// x, y, vx, vy, radius, half_length (a capsule along the velocity); `lethal` an optional (H, W) uint8 mask of static cells the robot's centre
/// must not enter, row 0 at the bottom, its lower-left corner at `origin`. Returns
/// (vx, vy, clearance, evasive).
#[pyfunction]
#[pyo3(signature = (position, current, wanted, movers, previous = None, lethal = None, origin = (0.0, 0.0), resolution = 0.05, flow = None,
    robot_radius = 0.3, margin = 0.25, horizon = 3.0, static_horizon = 0.6, evade_static_horizon = 1.5, step = 0.1, max_speed = 0.6, max_accel = 0.8, directions = 16,
    flow_weight = 1.0, flow_max_turn = 3.0, braking = true, commit_weight = 1.0, stop_at_walls = true))]
#[allow(clippy::too_many_arguments)]
fn choose_velocity(
    py: Python<'_>,
    position: (f64, f64),
    current: (f64, f64),
    wanted: (f64, f64),
    movers: PyReadonlyArray2<'_, f64>,
    previous: Option<(f64, f64)>,
    lethal: Option<PyReadonlyArray2<'_, u8>>,
    origin: (f64, f64),
    resolution: f64,
    flow: Option<PyRef<'_, PyFlowMap>>,
    robot_radius: f64,
    margin: f64,
    horizon: f64,
    static_horizon: f64,
    evade_static_horizon: f64,
    step: f64,
    max_speed: f64,
    max_accel: f64,
    directions: usize,
    flow_weight: f64,
    flow_max_turn: f64,
    braking: bool,
    commit_weight: f64,
    stop_at_walls: bool,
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
    let (cells, width, height) = match &lethal {
        Some(l) => {
            let (h, w) = (l.shape()[0], l.shape()[1]);
            (l.as_array().iter().copied().collect::<Vec<u8>>(), w, h)
        }
        None => (Vec::new(), 0, 0),
    };
    let has_lethal = lethal.is_some();
    drop(lethal);
    let config = AvoidConfig {
        robot_radius,
        margin,
        horizon,
        static_horizon,
        evade_static_horizon,
        step,
        max_speed,
        max_accel,
        directions,
        flow_weight,
        flow_max_turn,
        braking,
        commit_weight,
        stop_at_walls,
    };
    let flow_map: Option<&dynslam_core::nav::FlowMap> = flow.as_deref().map(|f| &f.flow);
    let choice = py
        .detach(|| {
            let grid = LethalCells {
                cells: &cells,
                width,
                height,
                origin: Point2::new(origin.0, origin.1),
                resolution,
            };
            core_choose(
                Point2::new(position.0, position.1),
                Vector2::new(current.0, current.1),
                Vector2::new(wanted.0, wanted.1),
                previous.map(|p| Vector2::new(p.0, p.1)),
                &movers,
                has_lethal.then_some(&grid),
                flow_map,
                &config,
            )
        })
        .map_err(to_py_err)?;
    Ok((
        choice.velocity.x,
        choice.velocity.y,
        choice.clearance,
        choice.evasive,
    ))
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(choose_velocity, m)?)?;
    Ok(())
}
