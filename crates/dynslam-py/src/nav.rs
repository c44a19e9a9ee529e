//! Bindings of navigation: the cost map, planning, goals, smoothing, path conflicts and
//! geometry, frontiers, the flood fill, and the A* bench helpers.

use std::cell::RefCell;

use dynslam_core::nav::astar::{AStar, BinaryGrid};
use dynslam_core::nav::frontier::{frontier_groups, next_frontier_goal_excluding, FrontierConfig};
use dynslam_core::nav::testgrid::{generate, GridKind};
use dynslam_core::nav::{
    distance_to_path as core_distance_to_path, distances_to_polyline as core_distances_to_polyline,
    first_conflict as core_first_conflict, flood_fill as core_flood_fill, free_goal_near,
    path_ahead as core_path_ahead, reachable_goal_near, resample, shortcut, simplify, DynamicFootprint, FlowMap,
    NavConfig, NavMap, UnknownPolicy,
};
use nalgebra::{Point2, Vector2};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::grid::PyOccupancyGrid;
use crate::{convert, to_py_err, DynslamError};

/// A (height, width) array from a row-major buffer.
fn grid_array<'py, T: numpy::Element>(py: Python<'py>, data: Vec<T>, h: usize, w: usize) -> PyResult<Bound<'py, PyArray2<T>>> {
    Array2::from_shape_vec((h, w), data)
        .map(|a| a.into_pyarray(py))
        .map_err(|e| DynslamError::new_err(format!("grid array: {e}")))
}

/// Cells (ix, iy) as an (n, 2) int64 array.
fn cells_array<'py>(py: Python<'py>, cells: &[(usize, usize)]) -> Bound<'py, PyArray2<i64>> {
    let flat: Vec<i64> = cells.iter().flat_map(|&(x, y)| [x as i64, y as i64]).collect();
    Array2::from_shape_vec((cells.len(), 2), flat).unwrap_or_else(|_| Array2::zeros((0, 2))).into_pyarray(py)
}

/// Points from an (n, 2) float64 array.
pub(crate) fn points(name: &str, array: &PyReadonlyArray2<'_, f64>) -> PyResult<Vec<Point2<f64>>> {
    let a = array.as_array();
    if a.ncols() != 2 {
        return Err(DynslamError::new_err(format!("{name} must have shape (n, 2), got {:?}", a.shape())));
    }
    Ok(a.rows().into_iter().map(|r| Point2::new(r[0], r[1])).collect())
}

fn xy(name: &str, value: &[f64]) -> PyResult<Point2<f64>> {
    match value {
        [x, y] => Ok(Point2::new(*x, *y)),
        _ => Err(DynslamError::new_err(format!("{name} must have 2 elements [x, y], got {}", value.len()))),
    }
}

fn unknown_policy(value: &Bound<'_, PyAny>) -> PyResult<UnknownPolicy> {
    if let Ok(s) = value.extract::<String>() {
        return UnknownPolicy::parse("nav.unknown", &s).map_err(to_py_err);
    }
    match value.extract::<f64>() {
        Ok(c) => UnknownPolicy::parse("nav.unknown", &c.to_string()).map_err(to_py_err),
        Err(_) => Err(DynslamError::new_err("nav.unknown must be \"free\", \"lethal\" or a cost in [0, 1]")),
    }
}

/// The settings of a `NavMap`, validated; an argument left out (None) takes the core's default,
/// which is where the defaults are written (see dynslam_core::nav::NavConfig).
#[pyclass(name = "NavConfig", module = "dynslam._core", frozen)]
#[derive(Clone)]
pub struct PyNavConfig {
    inner: NavConfig,
}

#[pymethods]
impl PyNavConfig {
    /// The settings; the error names the first field out of range.
    #[new]
    #[pyo3(signature = (*, robot_radius = None, inflation_radius = None, cost_decay = None, cost_scale = None,
        unknown = None, occupied_threshold = None, free_threshold = None, small_obstacle_size = None,
        small_obstacle_berth = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        robot_radius: Option<f64>,
        inflation_radius: Option<f64>,
        cost_decay: Option<f64>,
        cost_scale: Option<f64>,
        unknown: Option<&Bound<'_, PyAny>>,
        occupied_threshold: Option<f64>,
        free_threshold: Option<f64>,
        small_obstacle_size: Option<f64>,
        small_obstacle_berth: Option<f64>,
    ) -> PyResult<Self> {
        let d = NavConfig::default();
        let inner = NavConfig {
            robot_radius: robot_radius.unwrap_or(d.robot_radius),
            inflation_radius: inflation_radius.unwrap_or(d.inflation_radius),
            cost_decay: cost_decay.unwrap_or(d.cost_decay),
            cost_scale: cost_scale.unwrap_or(d.cost_scale),
            unknown: unknown.map(unknown_policy).transpose()?.unwrap_or(d.unknown),
            occupied_threshold: occupied_threshold.unwrap_or(d.occupied_threshold),
            free_threshold: free_threshold.unwrap_or(d.free_threshold),
            small_obstacle_size: small_obstacle_size.unwrap_or(d.small_obstacle_size),
            small_obstacle_berth: small_obstacle_berth.unwrap_or(d.small_obstacle_berth),
        };
        inner.validate().map_err(to_py_err)?;
        Ok(Self { inner })
    }

    /// Radius of the robot (m); obstacles are grown by it into lethal space.
    #[getter]
    fn robot_radius(&self) -> f64 {
        self.inner.robot_radius
    }
    /// Distance (m) from an obstacle out to which the inflation cost is non-zero.
    #[getter]
    fn inflation_radius(&self) -> f64 {
        self.inner.inflation_radius
    }
    /// Decay rate (1/m) of the inflation cost beyond the robot radius.
    #[getter]
    fn cost_decay(&self) -> f64 {
        self.inner.cost_decay
    }
    /// Weight of a cell's cost against its length.
    #[getter]
    fn cost_scale(&self) -> f64 {
        self.inner.cost_scale
    }
    /// What unknown cells become: "free", "lethal", or their cost in [0, 1].
    #[getter]
    fn unknown<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        Ok(match self.inner.unknown {
            UnknownPolicy::Free => "free".into_pyobject(py)?.into_any(),
            UnknownPolicy::Lethal => "lethal".into_pyobject(py)?.into_any(),
            UnknownPolicy::Cost(c) => c.into_pyobject(py)?.into_any(),
        })
    }
    /// A ROS occupancy value v is occupied when v / 100 exceeds this.
    #[getter]
    fn occupied_threshold(&self) -> f64 {
        self.inner.occupied_threshold
    }
    /// A ROS occupancy value v is free when v / 100 is below this.
    #[getter]
    fn free_threshold(&self) -> f64 {
        self.inner.free_threshold
    }
    /// Largest extent (m) of a blob of occupied cells given the extra berth; 0: none.
    #[getter]
    fn small_obstacle_size(&self) -> f64 {
        self.inner.small_obstacle_size
    }
    /// Extra distance (m) kept from small obstacles.
    #[getter]
    fn small_obstacle_berth(&self) -> f64 {
        self.inner.small_obstacle_berth
    }
}

/// The settings given, or the core's defaults.
fn config_or_default(config: Option<&PyNavConfig>) -> NavConfig {
    config.map_or_else(NavConfig::default, |c| c.inner.clone())
}

/// The navigation cost map: inflated obstacles, unknown space per policy, dynamic objects;
/// plans with A* (8-connected, octile, no corner cutting).
#[pyclass(name = "NavMap", module = "dynslam._core")]
pub struct PyNavMap {
    pub(crate) map: NavMap,
    planner: AStar,
}

/// ROS values of a grid, row-major, with its shape (width, height), resolution and origin.
struct Classes {
    values: Vec<i8>,
    width: usize,
    height: usize,
    resolution: f64,
    origin: Point2<f64>,
}

fn classes_of_array(values: &PyReadonlyArray2<'_, i8>, resolution: f64, origin: Point2<f64>) -> Classes {
    let (height, width) = values.as_array().dim();
    let values = match values.as_slice() {
        Ok(s) => s.to_vec(),
        Err(_) => values.as_array().iter().copied().collect(),
    };
    Classes { values, width, height, resolution, origin }
}

/// The classes of `grid`: a core `OccupancyGrid` read without a copy through numpy, or any
/// object with `classify()`, `resolution` and `origin`.
fn classes_of_grid(grid: &Bound<'_, PyAny>) -> PyResult<Classes> {
    if let Ok(g) = grid.extract::<PyRef<'_, PyOccupancyGrid>>() {
        let g = &g.inner;
        return Ok(Classes {
            values: g.classify(),
            width: g.width(),
            height: g.height(),
            resolution: g.resolution(),
            origin: g.origin(),
        });
    }
    let not_grid = |_| DynslamError::new_err("grid must be an OccupancyGrid (classify(), resolution, origin)");
    let values: PyReadonlyArray2<'_, i8> = grid.call_method0("classify").map_err(not_grid)?.extract().map_err(not_grid)?;
    let resolution: f64 = grid.getattr("resolution").map_err(not_grid)?.extract().map_err(not_grid)?;
    let (ox, oy): (f64, f64) = grid.getattr("origin").map_err(not_grid)?.extract().map_err(not_grid)?;
    Ok(classes_of_array(&values, resolution, Point2::new(ox, oy)))
}

fn build(py: Python<'_>, c: &Classes, config: NavConfig) -> PyResult<PyNavMap> {
    let map = py.detach(|| NavMap::from_classes(&c.values, c.width, c.height, c.resolution, c.origin, config)).map_err(to_py_err)?;
    Ok(PyNavMap { planner: AStar::with_size(map.width(), map.height()), map })
}

#[pymethods]
impl PyNavMap {
    /// The map of an `OccupancyGrid` (its cells classified by the grid's own thresholds).
    #[new]
    #[pyo3(signature = (
        grid,
        *,
        config = None,
    ))]
    fn new(
        py: Python<'_>,
        grid: &Bound<'_, PyAny>,
        config: Option<PyRef<'_, PyNavConfig>>,
    ) -> PyResult<Self> {
        let config = config_or_default(config.as_deref());
        build(py, &classes_of_grid(grid)?, config)
    }

    /// The map of an `OccupancyGrid` (or any object with `classify()`, `resolution` and
    /// `origin`) grown with unknown cells to hold the points of `include` ((x, y) pairs: the
    /// goal, the robot), with `padding` m of unknown space around them and around the grid.
    /// An error when they lie too far off (more than 4 x 10^7 cells).
    #[staticmethod]
    #[pyo3(signature = (
        grid,
        padding = 0.0,
        include = Vec::new(),
        *,
        config = None,
    ))]
    fn from_grid(
        py: Python<'_>,
        grid: &Bound<'_, PyAny>,
        padding: f64,
        include: Vec<(f64, f64)>,
        config: Option<PyRef<'_, PyNavConfig>>,
    ) -> PyResult<Self> {
        let config = config_or_default(config.as_deref());
        let c = classes_of_grid(grid)?;
        let include: Vec<Point2<f64>> = include.iter().map(|&(x, y)| Point2::new(x, y)).collect();
        let map = py
            .detach(|| NavMap::padded(&c.values, c.width, c.height, c.resolution, c.origin, &include, padding, config))
            .map_err(to_py_err)?;
        Ok(PyNavMap { planner: AStar::with_size(map.width(), map.height()), map })
    }

    /// The map of raw ROS occupancy values: an int8 (height, width) array, row 0 at the bottom,
    /// -1 unknown and 0..100 percent; `origin` is the lower-left corner of cell (0, 0).
    #[staticmethod]
    #[pyo3(signature = (
        values,
        resolution,
        origin,
        *,
        config = None,
    ))]
    fn from_classes(
        py: Python<'_>,
        values: PyReadonlyArray2<'_, i8>,
        resolution: f64,
        origin: Vec<f64>,
        config: Option<PyRef<'_, PyNavConfig>>,
    ) -> PyResult<Self> {
        let config = config_or_default(config.as_deref());
        build(py, &classes_of_array(&values, resolution, xy("origin", &origin)?), config)
    }

    /// Cost per cell (float32, (height, width)): 0..1 traversable, inf lethal.
    fn costs<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        grid_array(py, self.map.costs().to_vec(), self.map.height(), self.map.width())
    }

    /// Lethal cells (bool, (height, width)).
    fn lethal<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<bool>>> {
        grid_array(py, self.map.lethal_mask(), self.map.height(), self.map.width())
    }

    /// Distance (m, float32) from each cell centre to the nearest static obstacle (inf: none).
    fn distances<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        grid_array(py, self.map.distances().to_vec(), self.map.height(), self.map.width())
    }

    /// Cell classes (int8): -1 unknown, 0 free, 100 occupied.
    fn classes<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<i8>>> {
        grid_array(py, self.map.classes().to_vec(), self.map.height(), self.map.width())
    }

    /// The parameters as a dict (`unknown` is "free", "lethal" or the cost).
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let c = self.map.config();
        let d = PyDict::new(py);
        d.set_item("robot_radius", c.robot_radius)?;
        d.set_item("inflation_radius", c.inflation_radius)?;
        d.set_item("cost_decay", c.cost_decay)?;
        d.set_item("cost_scale", c.cost_scale)?;
        match c.unknown {
            UnknownPolicy::Free => d.set_item("unknown", "free")?,
            UnknownPolicy::Lethal => d.set_item("unknown", "lethal")?,
            UnknownPolicy::Cost(v) => d.set_item("unknown", v)?,
        }
        d.set_item("occupied_threshold", c.occupied_threshold)?;
        d.set_item("free_threshold", c.free_threshold)?;
        d.set_item("small_obstacle_size", c.small_obstacle_size)?;
        d.set_item("small_obstacle_berth", c.small_obstacle_berth)?;
        Ok(d)
    }

    /// World (x, y) of the lower-left corner of cell (0, 0).
    #[getter]
    fn origin(&self) -> (f64, f64) {
        let o = self.map.origin();
        (o.x, o.y)
    }

    /// Cell size in metres.
    #[getter]
    fn resolution(&self) -> f64 {
        self.map.resolution()
    }

    /// (height, width) in cells.
    #[getter]
    fn shape(&self) -> (usize, usize) {
        (self.map.height(), self.map.width())
    }

    /// Columns.
    #[getter]
    fn width(&self) -> usize {
        self.map.width()
    }

    /// Rows.
    #[getter]
    fn height(&self) -> usize {
        self.map.height()
    }

    /// The cell (ix, iy) holding (x, y), or None off the map.
    fn world_to_cell(&self, x: f64, y: f64) -> Option<(usize, usize)> {
        self.map.world_to_cell(Point2::new(x, y))
    }

    /// The world (x, y) of the centre of cell (ix, iy).
    fn cell_to_world(&self, ix: usize, iy: usize) -> (f64, f64) {
        let p = self.map.cell_to_world(ix, iy);
        (p.x, p.y)
    }

    /// Whether the robot may stand at (x, y): on the map and not lethal.
    fn is_free(&self, x: f64, y: f64) -> PyResult<bool> {
        self.map.is_free(Point2::new(x, y)).map_err(to_py_err)
    }

    /// The index of the first of `points` ((n, 2) float64) where the robot may not stand (off
    /// the map or lethal), or None when it may stand at all of them.
    fn first_blocked(&self, points: PyReadonlyArray2<'_, f64>) -> PyResult<Option<usize>> {
        let pts = crate::nav::points("points", &points)?;
        self.map.first_blocked(&pts).map_err(to_py_err)
    }

    /// Replaces the dynamic objects: a list of (x, y, radius, vx, vy), each stamped at its
    /// positions every `step` s up to `horizon` s. Returns the number of cells stamped.
    #[pyo3(signature = (objects, horizon = 2.0, step = 0.25))]
    fn set_dynamic_objects(&mut self, py: Python<'_>, objects: Vec<(f64, f64, f64, f64, f64)>, horizon: f64, step: f64) -> PyResult<usize> {
        let fp: Vec<DynamicFootprint> = objects
            .iter()
            .map(|&(x, y, r, vx, vy)| DynamicFootprint::new(Point2::new(x, y), r, Vector2::new(vx, vy)))
            .collect();
        let map = &mut self.map;
        py.detach(|| map.set_dynamic_objects(&fp, horizon, step)).map_err(to_py_err)
    }

    /// Removes every dynamic object.
    fn clear_dynamic_objects(&mut self) {
        self.map.clear_dynamic_objects();
    }

    /// The cheapest path from `start` (x, y) to `goal` (x, y), GIL released: a dict with
    /// `path` ((n, 2) float64 cell centres), `cells` ((n, 2) int64), `cost` (m, weighted) and
    /// `expanded`; None when the goal is lethal or unreachable.
    fn plan<'py>(&mut self, py: Python<'py>, start: Vec<f64>, goal: Vec<f64>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let (s, g) = (xy("start", &start)?, xy("goal", &goal)?);
        let (map, planner) = (&self.map, &mut self.planner);
        let Some(plan) = py.detach(|| map.plan(planner, s, g)).map_err(to_py_err)? else {
            return Ok(None);
        };
        let d = PyDict::new(py);
        d.set_item("path", convert::points_array(py, &plan.points))?;
        d.set_item("cells", cells_array(py, &plan.cells))?;
        d.set_item("cost", plan.cost)?;
        d.set_item("expanded", plan.expanded)?;
        Ok(Some(d))
    }

    /// The path ((n, 2) float64) with line-of-sight shortcuts that cross no lethal cell and add
    /// at most `tolerance` relative cost, then resampled every `spacing` m if given.
    #[pyo3(signature = (path, tolerance = 0.05, spacing = None))]
    fn smooth<'py>(&self, py: Python<'py>, path: PyReadonlyArray2<'py, f64>, tolerance: f64, spacing: Option<f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let pts = points("path", &path)?;
        let map = &self.map;
        let out = py
            .detach(|| {
                let s = shortcut(map, &pts, tolerance)?;
                match spacing {
                    Some(sp) => resample(&s, sp),
                    None => Ok(s),
                }
            })
            .map_err(to_py_err)?;
        Ok(convert::points_array(py, &out))
    }

    /// (x, y) itself if free, else the centre of the nearest free cell within `max_radius` m
    /// (and reachable from `from_xy` when given); None if there is none.
    #[pyo3(signature = (x, y, max_radius = 1.0, from_xy = None))]
    fn free_goal_near(&mut self, py: Python<'_>, x: f64, y: f64, max_radius: f64, from_xy: Option<Vec<f64>>) -> PyResult<Option<(f64, f64)>> {
        let goal = Point2::new(x, y);
        let from = from_xy.map(|f| xy("from_xy", &f)).transpose()?;
        let (map, planner) = (&self.map, &mut self.planner);
        let found = py
            .detach(|| match from {
                Some(f) => reachable_goal_near(map, planner, f, goal, max_radius),
                None => free_goal_near(map, goal, max_radius),
            })
            .map_err(to_py_err)?;
        Ok(found.map(|p| (p.x, p.y)))
    }

    /// The next exploration goal from `robot_xy`, GIL released: a dict with `target` (x, y),
    /// `cell`, `score`, `gain` (m²), `travel_cost` (m), `group`, `groups` and `candidates`;
    /// None when no reachable frontier group of `min_size` cells is left.
    /// `exclude` lists discs (x, y, radius) whose frontier targets are left out. `static_only`
    /// searches the map without its dynamic objects: whether any frontier is left at all.
    #[pyo3(signature = (robot_xy, min_size = 5, travel_weight = 1.0, sensor_range = 3.0, exclude = Vec::new(), static_only = false))]
    fn next_frontier_goal<'py>(
        &mut self,
        py: Python<'py>,
        robot_xy: Vec<f64>,
        min_size: usize,
        travel_weight: f64,
        sensor_range: f64,
        exclude: Vec<(f64, f64, f64)>,
        static_only: bool,
    ) -> PyResult<Option<Bound<'py, PyDict>>> {
        let robot = xy("robot_xy", &robot_xy)?;
        let config = FrontierConfig { min_size, travel_weight, sensor_range, static_only };
        let exclude: Vec<(Point2<f64>, f64)> = exclude.iter().map(|&(x, y, r)| (Point2::new(x, y), r)).collect();
        let (map, planner) = (&self.map, &mut self.planner);
        let Some(g) =
            py.detach(|| next_frontier_goal_excluding(map, planner, robot, &config, &exclude)).map_err(to_py_err)?
        else {
            return Ok(None);
        };
        let d = PyDict::new(py);
        d.set_item("target", (g.target.x, g.target.y))?;
        d.set_item("cell", g.cell)?;
        d.set_item("score", g.score)?;
        d.set_item("gain", g.gain)?;
        d.set_item("travel_cost", g.travel_cost)?;
        d.set_item("group", g.group)?;
        d.set_item("groups", g.groups)?;
        d.set_item("candidates", g.candidates)?;
        Ok(Some(d))
    }

    /// The frontier groups, for drawing: dicts with `cells` ((k, 2) float64 cell centres),
    /// `size`, `centroid` (x, y) and `target` (x, y).
    fn frontiers<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyDict>>> {
        let map = &self.map;
        let groups = py.detach(|| frontier_groups(map));
        groups
            .iter()
            .map(|g| {
                let d = PyDict::new(py);
                let pts: Vec<Point2<f64>> = g.cells.iter().map(|&(x, y)| map.cell_to_world(x, y)).collect();
                let t = map.cell_to_world(g.target.0, g.target.1);
                d.set_item("cells", convert::points_array(py, &pts))?;
                d.set_item("size", g.size())?;
                d.set_item("centroid", (g.centroid.x, g.centroid.y))?;
                d.set_item("target", (t.x, t.y))?;
                Ok(d)
            })
            .collect()
    }

    fn __repr__(&self) -> String {
        let o = self.map.origin();
        format!(
            "NavMap(resolution={}, shape=({}, {}), origin=({:.3}, {:.3}), dynamic_cells={})",
            self.map.resolution(),
            self.map.height(),
            self.map.width(),
            o.x,
            o.y,
            self.map.dynamic_cell_count()
        )
    }
}

/// The first segment of `path[from_index:]` ((n, 2)) within `clearance` m of one of `centers`
/// ((m, 2)): (object_index, path_index, distance), or None when the path ahead is clear.
#[pyfunction]
#[pyo3(signature = (path, from_index, centers, clearance = 0.5))]
fn first_conflict(
    path: PyReadonlyArray2<'_, f64>,
    from_index: usize,
    centers: PyReadonlyArray2<'_, f64>,
    clearance: f64,
) -> PyResult<Option<(usize, usize, f64)>> {
    let p = points("path", &path)?;
    let c = points("centers", &centers)?;
    let hit = core_first_conflict(&p, from_index, &c, clearance).map_err(to_py_err)?;
    Ok(hit.map(|h| (h.object, h.path_index, h.distance)))
}

/// Distance from (x, y) to `path[from_index:]` ((n, 2)): (distance, segment index), or None for
/// an empty path.
#[pyfunction]
fn distance_to_path(path: PyReadonlyArray2<'_, f64>, from_index: usize, x: f64, y: f64) -> PyResult<Option<(f64, usize)>> {
    let p = points("path", &path)?;
    let d = core_distance_to_path(&p, from_index, Point2::new(x, y)).map_err(to_py_err)?;
    Ok(d.map(|d| (d.distance, d.segment)))
}

/// Douglas-Peucker: the points of `points` ((n, 2) float64) needed to keep every point within
/// `tolerance` m of the result, the first and last always kept.
#[pyfunction]
fn simplify_path<'py>(py: Python<'py>, points: PyReadonlyArray2<'py, f64>, tolerance: f64) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let p = crate::nav::points("points", &points)?;
    let out = py.detach(|| simplify(&p, tolerance)).map_err(to_py_err)?;
    Ok(convert::points_array(py, &out))
}

/// The part of `path` ((n, 2) float64) after the robot's projection on it at `here` (x, y),
/// without the points within `skip` m of the robot (but the last).
#[pyfunction]
fn path_ahead<'py>(py: Python<'py>, path: PyReadonlyArray2<'py, f64>, here: (f64, f64), skip: f64) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let p = points("path", &path)?;
    let out = core_path_ahead(&p, Point2::new(here.0, here.1), skip).map_err(to_py_err)?;
    Ok(convert::points_array(py, &out))
}

/// The distance (m, float64 (n,)) from each of `points` ((n, 2)) to the polyline `line`
/// ((m, 2), m >= 1).
#[pyfunction]
fn distances_to_polyline<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    line: PyReadonlyArray2<'py, f64>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let p = crate::nav::points("points", &points)?;
    let l = crate::nav::points("line", &line)?;
    let d = py.detach(|| core_distances_to_polyline(&p, &l)).map_err(to_py_err)?;
    Ok(d.into_pyarray(py))
}

/// The cells of `open` (bool (height, width), row 0 at the bottom) 4-connected to `seed`
/// (ix, iy) through open cells: bool (height, width), all False when the seed is closed.
#[pyfunction]
fn flood_fill<'py>(py: Python<'py>, open: PyReadonlyArray2<'py, bool>, seed: (usize, usize)) -> PyResult<Bound<'py, PyArray2<bool>>> {
    let (h, w) = open.as_array().dim();
    let cells: Vec<bool> = match open.as_slice() {
        Ok(s) => s.to_vec(),
        Err(_) => open.as_array().iter().copied().collect(),
    };
    let reached = py.detach(|| core_flood_fill(&cells, w, h, seed)).map_err(to_py_err)?;
    grid_array(py, reached, h, w)
}

thread_local! {
    /// The planner of `astar_grid`, kept so that repeated queries reuse its buffers.
    static GRID_PLANNER: RefCell<AStar> = RefCell::new(AStar::new());
}

/// A* on a binary grid (uint8 (height, width), non-zero blocked; unit/√2 steps, no corner
/// cutting) from `start` (ix, iy) to `goal` (ix, iy), GIL released: (cost, cells (n, 2) int64
/// of (ix, iy)), or None when unreachable.
#[pyfunction]
fn astar_grid<'py>(
    py: Python<'py>,
    blocked: PyReadonlyArray2<'py, u8>,
    start: (usize, usize),
    goal: (usize, usize),
) -> PyResult<Option<(f64, Bound<'py, PyArray2<i64>>)>> {
    let (h, w) = blocked.as_array().dim();
    let cells = blocked.as_slice().map_err(|_| DynslamError::new_err("blocked must be a C-contiguous uint8 array"))?;
    let grid = BinaryGrid::new(w, h, cells).map_err(to_py_err)?;
    let found = py
        .detach(|| GRID_PLANNER.with(|p| p.borrow_mut().search(&grid, start, goal)))
        .map_err(to_py_err)?;
    Ok(found.map(|p| (p.cost, cells_array(py, &p.cells))))
}

/// The benchmark grid `kind` ("open", "cluttered", "maze") of side `size`, from `seed`: uint8
/// (size, size), 1 blocked. The corner query runs from (1, 1) to (size-2, size-2).
#[pyfunction]
fn bench_grid<'py>(py: Python<'py>, kind: &str, size: usize, seed: u64) -> PyResult<Bound<'py, PyArray2<u8>>> {
    let kind = GridKind::parse(kind).map_err(to_py_err)?;
    let cells = py.detach(|| generate(kind, size, seed)).map_err(to_py_err)?;
    grid_array(py, cells, size, size)
}

/// Where and which way people and vehicles have been seen moving, to predict movers along
/// the ways others took (see dynslam_core::nav::flow).
#[pyclass(name = "FlowMap", module = "dynslam._core")]
pub struct PyFlowMap {
    pub(crate) flow: FlowMap,
}

#[pymethods]
impl PyFlowMap {
    /// An empty map of cells `resolution` m wide; a cell steers predictions once it has seen
    /// `min_seconds` of motion.
    #[new]
    #[pyo3(signature = (resolution = 0.2, min_seconds = 1.0))]
    fn new(resolution: f64, min_seconds: f64) -> PyResult<Self> {
        Ok(Self {
            flow: FlowMap::new(resolution, min_seconds).map_err(to_py_err)?,
        })
    }

    /// Adds `seconds` of motion for each row of `positions` (N, 2) moving at the same row of
    /// `velocities` (N, 2). Checks every row before recording any.
    fn record(
        &mut self,
        py: Python<'_>,
        positions: PyReadonlyArray2<'_, f64>,
        velocities: PyReadonlyArray2<'_, f64>,
        seconds: f64,
    ) -> PyResult<()> {
        let p = points("positions", &positions)?;
        let v: Vec<Vector2<f64>> = points("velocities", &velocities)?
            .into_iter()
            .map(|q| q.coords)
            .collect();
        let flow = &mut self.flow;
        py.detach(|| flow.record(&p, &v, seconds))
            .map_err(to_py_err)
    }

    /// Predicted positions (steps, 2) of a mover at (x, y) moving at (vx, vy), every `step` s.
    #[pyo3(signature = (x, y, vx, vy, steps = 30, step = 0.1, max_turn = 3.0))]
    #[allow(clippy::too_many_arguments)]
    fn predict<'py>(
        &self,
        py: Python<'py>,
        x: f64,
        y: f64,
        vx: f64,
        vy: f64,
        steps: usize,
        step: f64,
        max_turn: f64,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        for (name, v) in [
            ("x", x),
            ("y", y),
            ("vx", vx),
            ("vy", vy),
            ("step", step),
            ("max_turn", max_turn),
        ] {
            if !v.is_finite() {
                return Err(DynslamError::new_err(format!(
                    "predict: {name} must be finite, got {v}"
                )));
            }
        }
        if steps > 100_000 {
            return Err(DynslamError::new_err(format!(
                "predict: steps must be at most 100000, got {steps}"
            )));
        }
        let path = self.flow.predict(
            Point2::new(x, y),
            Vector2::new(vx, vy),
            steps,
            step,
            max_turn,
        );
        let flat: Vec<f64> = path.iter().flat_map(|(p, _)| [p.x, p.y]).collect();
        grid_array(py, flat, steps, 2)
    }

    fn __len__(&self) -> usize {
        self.flow.len()
    }

    fn __repr__(&self) -> String {
        format!(
            "FlowMap(resolution={}, cells={})",
            self.flow.resolution(),
            self.flow.len()
        )
    }
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyNavConfig>()?;
    m.add_class::<PyNavMap>()?;
    m.add_class::<PyFlowMap>()?;
    m.add_function(wrap_pyfunction!(first_conflict, m)?)?;
    m.add_function(wrap_pyfunction!(distance_to_path, m)?)?;
    m.add_function(wrap_pyfunction!(simplify_path, m)?)?;
    m.add_function(wrap_pyfunction!(path_ahead, m)?)?;
    m.add_function(wrap_pyfunction!(distances_to_polyline, m)?)?;
    m.add_function(wrap_pyfunction!(flood_fill, m)?)?;
    Ok(())
}

/// The benchmarks' scaffolding, kept out of the public `_core`: `_core.testing`.
pub(crate) fn register_testing(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(astar_grid, m)?)?;
    m.add_function(wrap_pyfunction!(bench_grid, m)?)?;
    Ok(())
}
