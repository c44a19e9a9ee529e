//! Bindings of the occupancy grid.

use dynslam_core::grid::{GridConfig, IntegrateStats, OccupancyGrid, DEFAULT_MAX_FREE_RANGE};
use dynslam_core::RangeLimits;
use nalgebra::Point2;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::{convert, to_py_err, DynslamError};

/// A 2-D occupancy grid of log-odds cells, row 0 at the bottom (y up, ROS convention).
#[pyclass(name = "OccupancyGrid", module = "dynslam._core")]
pub struct PyOccupancyGrid {
    pub(crate) inner: OccupancyGrid,
}

/// A (height, width) array from a row-major buffer of the grid's shape.
fn grid_array<'py, T: numpy::Element>(
    py: Python<'py>,
    data: Vec<T>,
    height: usize,
    width: usize,
) -> PyResult<Bound<'py, PyArray2<T>>> {
    Array2::from_shape_vec((height, width), data)
        .map(|a| a.into_pyarray(py))
        .map_err(|e| DynslamError::new_err(format!("grid array: {e}")))
}

fn stats_dict<'py>(py: Python<'py>, s: &IntegrateStats) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("hits", s.hits)?;
    d.set_item("excluded", s.excluded)?;
    d.set_item("no_return", s.no_return)?;
    d.set_item("ignored", s.ignored)?;
    d.set_item("cells_updated", s.cells_updated)?;
    Ok(d)
}

#[pymethods]
impl PyOccupancyGrid {
    /// A grid of cell size `resolution` (m). Without `bounds` it grows as scans arrive; with
    /// `bounds = (x_min, y_min, x_max, y_max)` it is fixed and beams are clipped to it.
    #[new]
    #[pyo3(signature = (
        resolution = 0.05,
        *,
        bounds = None,
        log_odds_hit = None,
        log_odds_miss = None,
        clamp_min = -5.0,
        clamp_max = 5.0,
        max_free_range = DEFAULT_MAX_FREE_RANGE,
        occupied_threshold = 0.65,
        free_threshold = 0.35,
        free_stop = 0.1,
    ))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        resolution: f64,
        bounds: Option<Vec<f64>>,
        log_odds_hit: Option<f32>,
        log_odds_miss: Option<f32>,
        clamp_min: f32,
        clamp_max: f32,
        max_free_range: f64,
        occupied_threshold: f64,
        free_threshold: f64,
        free_stop: f64,
    ) -> PyResult<Self> {
        let d = GridConfig::default();
        let config = GridConfig {
            resolution,
            log_odds_hit: log_odds_hit.unwrap_or(d.log_odds_hit),
            log_odds_miss: log_odds_miss.unwrap_or(d.log_odds_miss),
            clamp_min,
            clamp_max,
            max_free_range,
            occupied_threshold,
            free_threshold,
            free_stop,
        };
        let inner = match bounds {
            None => OccupancyGrid::with_config(config).map_err(to_py_err)?,
            Some(b) => {
                let &[x0, y0, x1, y1] = &b[..] else {
                    return Err(DynslamError::new_err(format!(
                        "bounds must have 4 elements [x_min, y_min, x_max, y_max], got {}",
                        b.len()
                    )));
                };
                config.validate().map_err(to_py_err)?;
                if !(x1 > x0 && y1 > y0 && b.iter().all(|v| v.is_finite())) {
                    return Err(DynslamError::new_err(format!(
                        "bounds must be finite with x_max > x_min and y_max > y_min, got {b:?}"
                    )));
                }
                let cells = |len: f64| (len / resolution - 1e-9).ceil().max(1.0);
                let (w, h) = (cells(x1 - x0), cells(y1 - y0));
                if w * h > dynslam_core::grid::MAX_CELLS as f64 {
                    return Err(DynslamError::new_err(format!(
                        "bounds {b:?} at resolution {resolution} need {} cells, more than 2^28",
                        w * h
                    )));
                }
                OccupancyGrid::with_bounds(config, Point2::new(x0, y0), w as usize, h as usize)
                    .map_err(to_py_err)?
            }
        };
        Ok(Self { inner })
    }

    /// Integrates one scan from the laser `pose` [x, y, theta]; `exclude` (bool per beam, e.g.
    /// beams on detected movers) clears their path without marking their end cell occupied.
    /// Returns counts: hits, excluded, no_return, ignored, cells_updated.
    #[pyo3(signature = (ranges, angles, pose, range_min, range_max, exclude = None))]
    #[allow(clippy::too_many_arguments)]
    fn integrate<'py>(
        &mut self,
        py: Python<'py>,
        ranges: PyReadonlyArray1<'py, f64>,
        angles: PyReadonlyArray1<'py, f64>,
        pose: Vec<f64>,
        range_min: f64,
        range_max: f64,
        exclude: Option<PyReadonlyArray1<'py, bool>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let ranges = convert::slice("ranges", &ranges)?;
        let angles = convert::slice("angles", &angles)?;
        let pose = convert::pose("pose", &pose)?;
        let exclude = match &exclude {
            Some(e) => Some(
                e.as_slice()
                    .map_err(|_| DynslamError::new_err("exclude must be a contiguous 1-D bool array"))?,
            ),
            None => None,
        };
        let limits = RangeLimits { min: range_min, max: range_max };
        let inner = &mut self.inner;
        let stats =
            py.detach(|| inner.integrate(pose, ranges, angles, limits, exclude)).map_err(to_py_err)?;
        stats_dict(py, &stats)
    }

    /// Occupancy probability per cell, shape (height, width), row 0 at the bottom.
    fn probabilities<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let g = &self.inner;
        let p: Vec<f64> = g.probabilities().into_iter().map(f64::from).collect();
        grid_array(py, p, g.height(), g.width())
    }

    /// Log-odds per cell (float32), shape (height, width), row 0 at the bottom.
    fn log_odds<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let g = &self.inner;
        grid_array(py, g.log_odds().to_vec(), g.height(), g.width())
    }

    /// ROS occupancy per cell (int8): -1 unknown, 0 free, 100 occupied; shape (height, width).
    fn classify<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<i8>>> {
        let g = &self.inner;
        grid_array(py, g.classify(), g.height(), g.width())
    }

    /// World (x, y) of the lower-left corner of cell (0, 0).
    #[getter]
    fn origin(&self) -> (f64, f64) {
        let o = self.inner.origin();
        (o.x, o.y)
    }

    /// Cell size in metres.
    #[getter]
    fn resolution(&self) -> f64 {
        self.inner.resolution()
    }

    /// (height, width) in cells.
    #[getter]
    fn shape(&self) -> (usize, usize) {
        (self.inner.height(), self.inner.width())
    }

    /// Columns (cells along x).
    #[getter]
    fn width(&self) -> usize {
        self.inner.width()
    }

    /// Rows (cells along y).
    #[getter]
    fn height(&self) -> usize {
        self.inner.height()
    }

    /// Whether the bounds were fixed at construction.
    #[getter]
    fn fixed(&self) -> bool {
        self.inner.is_fixed()
    }

    /// Number of scans integrated.
    #[getter]
    fn scans(&self) -> u64 {
        self.inner.scans()
    }

    /// The parameters as a dict.
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let c = self.inner.config();
        let d = PyDict::new(py);
        d.set_item("resolution", c.resolution)?;
        d.set_item("log_odds_hit", c.log_odds_hit)?;
        d.set_item("log_odds_miss", c.log_odds_miss)?;
        d.set_item("clamp_min", c.clamp_min)?;
        d.set_item("clamp_max", c.clamp_max)?;
        d.set_item("max_free_range", c.max_free_range)?;
        d.set_item("occupied_threshold", c.occupied_threshold)?;
        d.set_item("free_threshold", c.free_threshold)?;
        d.set_item("free_stop", c.free_stop)?;
        Ok(d)
    }

    /// The cell (ix, iy) holding world point (x, y), or None outside the grid.
    fn world_to_cell(&self, x: f64, y: f64) -> Option<(usize, usize)> {
        self.inner.world_to_cell(Point2::new(x, y))
    }

    /// The world (x, y) of the centre of cell (ix, iy).
    fn cell_to_world(&self, ix: usize, iy: usize) -> (f64, f64) {
        let p = self.inner.cell_to_world(ix, iy);
        (p.x, p.y)
    }

    /// Resets every cell to the prior, keeping the bounds (to rebuild after pose optimisation).
    fn clear(&mut self) {
        self.inner.clear();
    }

    fn __repr__(&self) -> String {
        let o = self.inner.origin();
        format!(
            "OccupancyGrid(resolution={}, shape=({}, {}), origin=({:.3}, {:.3}), scans={})",
            self.inner.resolution(),
            self.inner.height(),
            self.inner.width(),
            o.x,
            o.y,
            self.inner.scans()
        )
    }
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyOccupancyGrid>()?;
    Ok(())
}
