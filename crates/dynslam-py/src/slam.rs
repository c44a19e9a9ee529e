//! Bindings of the SLAM pipeline.

use dynslam_core::slam::{Slam, SlamConfig};
use dynslam_core::{Pose2, RangeLimits};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::{convert, to_py_err};

/// An (n, 3) float64 array of poses.
fn poses_array<'py>(py: Python<'py>, poses: &[Pose2]) -> Bound<'py, PyArray2<f64>> {
    let flat: Vec<f64> = poses.iter().flat_map(|p| [p.x, p.y, p.theta]).collect();
    // The shape always matches the buffer: three numbers per pose.
    Array2::from_shape_vec((poses.len(), 3), flat).unwrap_or_else(|_| Array2::zeros((0, 3))).into_pyarray(py)
}

/// The streaming 2D SLAM: scans in, laser poses out.
#[pyclass(name = "Slam", module = "dynslam._core")]
pub struct PySlam {
    inner: Slam,
}

#[pymethods]
impl PySlam {
    /// A pipeline from a JSON object of parameters; `source` names it in errors.
    #[new]
    #[pyo3(signature = (config_json = "{}", source = "SLAM config"))]
    fn new(config_json: &str, source: &str) -> PyResult<Self> {
        let config = SlamConfig::from_json(config_json, source).map_err(to_py_err)?;
        Ok(Self { inner: Slam::new(config).map_err(to_py_err)? })
    }

    /// The configuration as JSON (all defaults filled in).
    fn config_json(&self) -> String {
        self.inner.config().to_json()
    }

    /// Takes one scan; returns a dict: pose (x, y, theta), keyframe (int or None), matched,
    /// score, loop_closures, and the match's quality: points, inliers, constraint (x, y, theta),
    /// weakest, reach, under_constrained, jump, unmatched, fallback.
    #[pyo3(signature = (ranges, angles, stamp, range_min, range_max, odometry = None))]
    #[allow(clippy::too_many_arguments)]
    fn update<'py>(
        &mut self,
        py: Python<'py>,
        ranges: PyReadonlyArray1<'py, f64>,
        angles: PyReadonlyArray1<'py, f64>,
        stamp: f64,
        range_min: f64,
        range_max: f64,
        odometry: Option<Vec<f64>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let ranges = convert::slice("ranges", &ranges)?;
        let angles = convert::slice("angles", &angles)?;
        let odometry = odometry.map(|o| convert::pose("odometry", &o)).transpose()?;
        let limits = RangeLimits { min: range_min, max: range_max };
        let inner = &mut self.inner;
        let out = py.detach(|| inner.update(ranges, angles, limits, stamp, odometry)).map_err(to_py_err)?;
        let d = PyDict::new(py);
        d.set_item("pose", (out.pose.x, out.pose.y, out.pose.theta))?;
        d.set_item("keyframe", out.keyframe)?;
        d.set_item("matched", out.matched)?;
        d.set_item("score", out.score)?;
        d.set_item("loop_closures", out.loop_closures)?;
        let q = &out.quality;
        d.set_item("points", q.points)?;
        d.set_item("inliers", q.inliers)?;
        d.set_item("constraint", (q.constraint[0], q.constraint[1], q.constraint[2]))?;
        d.set_item("weakest", q.weakest)?;
        d.set_item("reach", q.reach)?;
        d.set_item("under_constrained", q.under_constrained)?;
        d.set_item("jump", q.jump)?;
        d.set_item("unmatched", q.unmatched)?;
        d.set_item("fallback", q.fallback())?;
        Ok(d)
    }

    /// Optimises the pose graph to convergence; call after the last scan.
    fn finish(&mut self, py: Python<'_>) -> PyResult<()> {
        let inner = &mut self.inner;
        py.detach(|| inner.finish()).map_err(to_py_err)
    }

    /// Every scan's stamp and current laser pose: (stamps (n,), poses (n, 3)).
    fn trajectory<'py>(&self, py: Python<'py>) -> (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray2<f64>>) {
        let traj = self.inner.trajectory();
        let stamps: Vec<f64> = traj.iter().map(|(s, _)| *s).collect();
        let poses: Vec<Pose2> = traj.iter().map(|(_, p)| *p).collect();
        (stamps.into_pyarray(py), poses_array(py, &poses))
    }

    /// The keyframes' current poses, (k, 3).
    fn keyframe_poses<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        poses_array(py, self.inner.graph().poses())
    }

    /// The pose graph's edges as (from, to, robust) tuples.
    fn edges(&self) -> Vec<(usize, usize, bool)> {
        self.inner.graph().edges().iter().map(|e| (e.from, e.to, e.robust)).collect()
    }

    /// The keyframes' points in the world frame, (m, 2).
    fn map_points<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        convert::points_array(py, &self.inner.map_points())
    }

    /// Scans taken.
    #[getter]
    fn scans(&self) -> usize {
        self.inner.scans()
    }

    /// Keyframes made.
    #[getter]
    fn keyframes(&self) -> usize {
        self.inner.keyframes()
    }

    /// Loop closures accepted.
    #[getter]
    fn loop_closures(&self) -> usize {
        self.inner.loop_closures()
    }

    /// Scans whose match could not be trusted, by reason: a dict of unmatched, jumps,
    /// under_constrained and total.
    fn warnings<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let w = self.inner.warnings();
        let d = PyDict::new(py);
        d.set_item("unmatched", w.unmatched)?;
        d.set_item("jumps", w.jumps)?;
        d.set_item("under_constrained", w.under_constrained)?;
        d.set_item("total", w.total())?;
        Ok(d)
    }
}

/// The default SLAM configuration as JSON.
#[pyfunction]
fn default_slam_config() -> String {
    SlamConfig::default().to_json()
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySlam>()?;
    m.add_function(wrap_pyfunction!(default_slam_config, m)?)?;
    Ok(())
}
