//! Bindings of the simulator.

use dynslam_core::sim::{scenarios, MoverState, NoiseModel, ScenarioSpec, SimScan, Simulator};
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::{convert, to_py_err};

/// A simulator of a scenario: walls, glass, movers and a lidar with ground truth per beam.
#[pyclass(name = "Simulator", module = "dynslam._core")]
pub struct PySimulator {
    inner: Simulator,
}

/// A simulator of `spec` with its noise model replaced by `noise` ("ideal" or "realistic") when
/// given.
fn build(spec: ScenarioSpec, seed: u64, noise: Option<&str>) -> PyResult<PySimulator> {
    let spec = match noise {
        Some(name) => spec.with_noise(NoiseModel::parse(name, "noise").map_err(to_py_err)?),
        None => spec,
    };
    Ok(PySimulator { inner: Simulator::new(spec, seed).map_err(to_py_err)? })
}

#[pymethods]
impl PySimulator {
    /// The built-in scenario `name` with `seed`; `noise` ("ideal" or "realistic") overrides the
    /// scenario's lidar noise model.
    #[staticmethod]
    #[pyo3(signature = (name, seed = 0, noise = None))]
    fn scenario(name: &str, seed: u64, noise: Option<&str>) -> PyResult<Self> {
        build(scenarios::get(name).map_err(to_py_err)?, seed, noise)
    }

    /// A scenario from TOML text; `source` names it in error messages; `noise` overrides the
    /// world file's `lidar.noise`.
    #[staticmethod]
    #[pyo3(signature = (text, source, seed = 0, noise = None))]
    fn from_toml(text: &str, source: &str, seed: u64, noise: Option<&str>) -> PyResult<Self> {
        build(ScenarioSpec::from_toml(text, source).map_err(to_py_err)?, seed, noise)
    }

    /// A scenario from JSON text; `source` names it in error messages; `noise` overrides the
    /// description's `lidar.noise`.
    #[staticmethod]
    #[pyo3(signature = (text, source, seed = 0, noise = None))]
    fn from_json(text: &str, source: &str, seed: u64, noise: Option<&str>) -> PyResult<Self> {
        build(ScenarioSpec::from_json(text, source).map_err(to_py_err)?, seed, noise)
    }

    /// The lidar's noise model: "ideal" or "realistic".
    #[getter]
    fn noise(&self) -> &'static str {
        self.inner.noise().as_str()
    }

    /// Scenario name.
    #[getter]
    fn name(&self) -> String {
        self.inner.spec().name.clone()
    }

    /// One line on what the scenario tests.
    #[getter]
    fn description(&self) -> String {
        self.inner.spec().description.clone()
    }

    /// Number of scans the scenario records.
    #[getter]
    fn scans(&self) -> usize {
        self.inner.spec().scans
    }

    /// Seconds between scans.
    #[getter]
    fn interval(&self) -> f64 {
        self.inner.interval()
    }

    /// Beam angles in the sensor frame (radians).
    #[getter]
    fn angles<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.angles().to_vec().into_pyarray(py)
    }

    /// Shortest valid range (m).
    #[getter]
    fn range_min(&self) -> f64 {
        self.inner.lidar().range_min
    }

    /// Maximum range (m); ranges at it mean no return.
    #[getter]
    fn range_max(&self) -> f64 {
        self.inner.lidar().range_max
    }

    /// The lidar's revolutions per second.
    #[getter]
    fn rate_hz(&self) -> f64 {
        self.inner.lidar().rate_hz
    }

    /// The scenario as JSON text (what was simulated, for the truth file).
    fn spec_json(&self) -> String {
        self.inner.spec().to_json()
    }

    /// Index of the next scan.
    #[getter]
    fn next_index(&self) -> usize {
        self.inner.next_index()
    }

    /// The next scan, or None when the scenario's scans are done.
    fn next_scan(&mut self, py: Python<'_>) -> Option<PySimScan> {
        let inner = &mut self.inner;
        py.detach(|| inner.next_scan()).map(PySimScan::from)
    }

    /// The next scan, past the scenario's scan count if need be (closed-loop runs).
    fn step(&mut self, py: Python<'_>) -> PySimScan {
        let inner = &mut self.inner;
        PySimScan::from(py.detach(|| inner.step()))
    }

    /// Holds the sensor at `pose` [x, y, theta] from the next scan on.
    fn set_pose(&mut self, pose: Vec<f64>) -> PyResult<()> {
        self.inner.set_pose(convert::pose("pose", &pose)?).map_err(to_py_err)
    }

    /// (x_min, y_min, x_max, y_max) of the static world, or None for an empty world.
    fn static_bounds(&self) -> Option<(f64, f64, f64, f64)> {
        self.inner.static_bounds().map(|(a, b)| (a.x, a.y, b.x, b.y))
    }

    /// Distance (m) from each cell centre of a grid to the nearest static obstacle, shape
    /// (height, width), row 0 at the bottom, cell (0, 0) with its lower-left corner at `origin`.
    fn static_clearance<'py>(
        &self,
        py: Python<'py>,
        origin: (f64, f64),
        width: usize,
        height: usize,
        resolution: f64,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let inner = &self.inner;
        let cells = py
            .detach(|| inner.static_clearance(nalgebra::Point2::new(origin.0, origin.1), width, height, resolution))
            .map_err(to_py_err)?;
        let array = numpy::ndarray::Array2::from_shape_vec((height, width), cells)
            .map_err(|e| pyo3::exceptions::PyValueError::new_err(e.to_string()))?;
        Ok(array.into_pyarray(py))
    }

    /// The movers of the world, by id: dicts with id, kind ("person" or "cart"), name, body
    /// ("legs" or "circle", a person's) and size (length, width: a cart's footprint).
    fn movers<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyDict>>> {
        use dynslam_core::sim::spec::{Body, MoverKind};
        self.inner
            .spec()
            .movers
            .iter()
            .enumerate()
            .map(|(id, m)| {
                let d = PyDict::new(py);
                d.set_item("id", id)?;
                d.set_item("kind", match m.kind {
                    MoverKind::Person => "person",
                    MoverKind::Cart => "cart",
                })?;
                d.set_item("name", &m.name)?;
                d.set_item("body", match m.body {
                    Body::Legs => "legs",
                    Body::Circle => "circle",
                })?;
                d.set_item("size", (m.size[0], m.size[1]))?;
                Ok(d)
            })
            .collect()
    }

    /// Where a commanded robot starts (x, y, theta): the first point of the scenario's scripted
    /// sensor path facing +x, or the sensor's pose when it has no path.
    #[getter]
    fn start_pose(&self) -> (f64, f64, f64) {
        let p = self.inner.spec().sensor.start_pose();
        (p.x, p.y, p.theta)
    }

    /// Moves the sensor by the body-frame twist (vx, vy, omega) for dt seconds; returns the pose.
    fn command(&mut self, vx: f64, vy: f64, omega: f64, dt: f64) -> PyResult<(f64, f64, f64)> {
        let p = self.inner.command(vx, vy, omega, dt).map_err(to_py_err)?;
        Ok((p.x, p.y, p.theta))
    }

    /// Makes people and carts give way to the commanded robot of ``robot_radius`` (m), after
    /// their reaction time; ``None`` (the default) keeps them oblivious, walking through it.
    #[pyo3(signature = (robot_radius))]
    fn set_give_way(&mut self, robot_radius: Option<f64>) -> PyResult<()> {
        self.inner.set_give_way(robot_radius).map_err(to_py_err)
    }
}

/// One simulated scan with its ground truth.
#[pyclass(name = "SimScan", module = "dynslam._core", frozen)]
pub struct PySimScan {
    scan: SimScan,
}

impl From<SimScan> for PySimScan {
    fn from(scan: SimScan) -> Self {
        Self { scan }
    }
}

#[pymethods]
impl PySimScan {
    /// 0-based index.
    #[getter]
    fn index(&self) -> usize {
        self.scan.index
    }

    /// Time in seconds.
    #[getter]
    fn stamp(&self) -> f64 {
        self.scan.stamp
    }

    /// Laser pose (x, y, theta): the truth.
    #[getter]
    fn pose(&self) -> (f64, f64, f64) {
        let p = self.scan.pose;
        (p.x, p.y, p.theta)
    }

    /// Laser pose (x, y, theta) as the robot logs it: drifting like wheel odometry with the
    /// realistic noise model, the true pose with the ideal one.
    #[getter]
    fn logged_pose(&self) -> (f64, f64, f64) {
        let p = self.scan.logged_pose;
        (p.x, p.y, p.theta)
    }

    /// Range of each beam; the maximum range where there is no return.
    #[getter]
    fn ranges<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.scan.ranges.clone().into_pyarray(py)
    }

    /// Label of each beam: a mover id (>= 0), -1 static, -2 no return, -3 spurious (glass).
    #[getter]
    fn labels<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i32>> {
        self.scan.labels.clone().into_pyarray(py)
    }

    /// Every mover's truth: a list of dicts with id, pose, velocity, speed, hits, hit_centroid.
    #[getter]
    fn movers<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyDict>>> {
        self.scan.movers.iter().map(|m| mover_dict(py, m)).collect()
    }
}

fn mover_dict<'py>(py: Python<'py>, m: &MoverState) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("id", m.id)?;
    d.set_item("pose", [m.pose.x, m.pose.y, m.pose.theta])?;
    d.set_item("velocity", [m.velocity.x, m.velocity.y])?;
    d.set_item("speed", m.velocity.norm())?;
    d.set_item("hits", m.hits)?;
    d.set_item("hit_centroid", m.hit_centroid.map(|c| [c.x, c.y]))?;
    Ok(d)
}

/// Names of the built-in scenarios, the default first.
#[pyfunction]
fn scenario_names() -> Vec<&'static str> {
    scenarios::names()
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySimulator>()?;
    m.add_class::<PySimScan>()?;
    m.add_function(wrap_pyfunction!(scenario_names, m)?)?;
    m.add("DEFAULT_SCENARIO", scenarios::DEFAULT)?;
    Ok(())
}
