//! Bindings of the detector and tracker.

use dynslam_core::detect::detector::{Detector, DetectorConfig, DynamicObject, ScanInput};
use dynslam_core::RangeLimits;
use numpy::PyReadonlyArray1;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::{convert, to_py_err};

/// The streaming detector of dynamic objects, with its tracker.
#[pyclass(name = "Detector", module = "dynslam._core")]
pub struct PyDetector {
    inner: Detector,
}

#[pymethods]
impl PyDetector {
    /// A detector from a JSON object of parameters; `source` names it in errors.
    #[new]
    #[pyo3(signature = (config_json = "{}", source = "detector config"))]
    fn new(config_json: &str, source: &str) -> PyResult<Self> {
        let config = DetectorConfig::from_json(config_json, source).map_err(to_py_err)?;
        Ok(Self { inner: Detector::new(config).map_err(to_py_err)? })
    }

    /// The configuration as JSON (all defaults filled in).
    fn config_json(&self) -> String {
        self.inner.config().to_json()
    }

    /// Detects the dynamic objects of one scan; returns a list of dicts.
    #[allow(clippy::too_many_arguments)]
    fn update<'py>(
        &mut self,
        py: Python<'py>,
        ranges: PyReadonlyArray1<'py, f64>,
        angles: PyReadonlyArray1<'py, f64>,
        stamp: f64,
        index: usize,
        range_min: f64,
        range_max: f64,
        pose: Vec<f64>,
    ) -> PyResult<Vec<Bound<'py, PyDict>>> {
        let ranges = convert::slice("ranges", &ranges)?;
        let angles = convert::slice("angles", &angles)?;
        let pose = convert::pose("pose", &pose)?;
        let scan = ScanInput { index, stamp, ranges, angles, limits: RangeLimits { min: range_min, max: range_max } };
        let inner = &mut self.inner;
        let objects = py.detach(|| inner.update(&scan, pose)).map_err(to_py_err)?;
        objects_list(py, &objects)
    }

    /// The objects still waiting for later scans (the config's `lag`); call after the last scan.
    fn finish<'py>(&mut self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyDict>>> {
        let inner = &mut self.inner;
        let objects = py.detach(|| inner.finish()).map_err(to_py_err)?;
        objects_list(py, &objects)
    }

    /// Beams of the last scan with evidence of motion (returns where earlier scans saw free
    /// space), before clustering; for maps.
    fn moving_beams<'py>(&self, py: Python<'py>) -> Bound<'py, numpy::PyArray1<i64>> {
        beams_array(py, self.inner.moving_beams())
    }

    /// Scans so far that disagreed with the scan before them on the pose (no objects there;
    /// see `DetectorConfig.max_see_through`).
    #[getter]
    fn pose_breaks(&self) -> usize {
        self.inner.pose_breaks()
    }

    /// Beams of the scans so far that have never returned; the free-space test does not ask
    /// them (a sector the robot's own body blocks reads "no return" in every scan).
    #[getter]
    fn blind_beams(&self) -> usize {
        self.inner.blind_beams()
    }

    /// The live tracks as dicts: id, confirmed, velocity_known, position, velocity, speed,
    /// speed_kmh, hits.
    fn tracks<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyDict>>> {
        self.inner
            .tracker()
            .tracks()
            .iter()
            .map(|t| {
                let d = PyDict::new(py);
                let (p, v) = (t.position(), t.velocity());
                d.set_item("id", t.id().0)?;
                d.set_item("confirmed", t.confirmed())?;
                d.set_item("velocity_known", t.velocity_known())?;
                d.set_item("position", [p.x, p.y])?;
                d.set_item("velocity", [v.x, v.y])?;
                d.set_item("speed", t.speed())?;
                d.set_item("speed_kmh", t.speed_kmh())?;
                d.set_item("hits", t.hits())?;
                Ok(d)
            })
            .collect()
    }

    /// Predicted positions of the confirmed tracks every `step` s up to `horizon` s:
    /// a list of (track id, (k, 2) array).
    fn predictions<'py>(&self, py: Python<'py>, horizon: f64, step: f64) -> PyResult<Vec<(u64, Bound<'py, numpy::PyArray2<f64>>)>> {
        let preds = self.inner.tracker().predictions(horizon, step).map_err(to_py_err)?;
        Ok(preds.into_iter().map(|(id, pts)| (id.0, convert::points_array(py, &pts))).collect())
    }
}

/// The default detector configuration as JSON.
#[pyfunction]
fn default_detector_config() -> String {
    DetectorConfig::default().to_json()
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyDetector>()?;
    m.add_function(wrap_pyfunction!(default_detector_config, m)?)?;
    Ok(())
}

/// Objects as the dicts the Python layer reads.
fn objects_list<'py>(py: Python<'py>, objects: &[DynamicObject]) -> PyResult<Vec<Bound<'py, PyDict>>> {
    objects
        .iter()
        .map(|o| {
            let d = PyDict::new(py);
            d.set_item("scan", o.scan_index)?;
            d.set_item("stamp", o.stamp)?;
            d.set_item("points", convert::points_array(py, &o.points))?;
            d.set_item("beams", beams_array(py, &o.beams))?;
            d.set_item("bbox", [o.bbox.min.x, o.bbox.min.y, o.bbox.max.x, o.bbox.max.y])?;
            d.set_item("center", [o.center.x, o.center.y])?;
            d.set_item("track", o.track)?;
            d.set_item("confirmed", o.confirmed)?;
            d.set_item("velocity", o.velocity.map(|v| [v.x, v.y]))?;
            Ok(d)
        })
        .collect()
}

/// Beam indices as the int64 array numpy indexing takes.
fn beams_array<'py>(py: Python<'py>, beams: &[usize]) -> Bound<'py, numpy::PyArray1<i64>> {
    let beams: Vec<i64> = beams.iter().map(|&b| b as i64).collect();
    numpy::IntoPyArray::into_pyarray(beams, py)
}
