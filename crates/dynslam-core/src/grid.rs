//! Occupancy grid mapping: log-odds cells updated by ray casting each beam of a scan.
//!
//! # Cells and frames
//! Cells are squares of side [`GridConfig::resolution`] (default [`DEFAULT_RESOLUTION`], 5 cm).
//! Each holds the log-odds `l = ln(p / (1 - p))` of being occupied, as `f32`; `0` is the prior
//! `p = 0.5`. The data are row-major with **row 0 at the bottom** (y up), the convention of ROS
//! `nav_msgs/OccupancyGrid` and of `map_server`, whose `origin` is the lower-left pixel: cell
//! `(ix, iy)` covers `[origin.x + ix·res, origin.x + (ix+1)·res) × [origin.y + iy·res, …)` and
//! sits at index `iy·width + ix`. [`OccupancyGrid::origin`] is the world position of the
//! lower-left corner of cell (0, 0).
//!
//! # Bounds
//! [`OccupancyGrid::new`] starts empty and grows as scans arrive: before a scan is cast, the
//! box holding the laser and every beam end is made to fit, reallocating once if needed. Growth
//! is in chunks of [`GROWTH_CHUNK`] cells and, on a side that must grow, by at least half the
//! current size, so a robot driving steadily one way causes O(log n) reallocations and the
//! copying is amortised O(1) per cell. Cells never move on the world lattice (the origin only
//! steps by whole cells), so growing never resamples. [`OccupancyGrid::with_bounds`] fixes the
//! bounds up front; beams are clipped to them and nothing outside is stored.
//!
//! # The update (per scan)
//! For each beam `i` with range `r` and angle `φ` (sensor frame), from the laser pose:
//! - a real return (`range_min < r < range_max`, finite) marks the cell of its end point
//!   **occupied** (`+log_odds_hit`) and every cell the segment crosses before it **free**
//!   (`+log_odds_miss`), found by an exact grid traversal (Amanatides & Woo, 1987: every cell
//!   the segment passes through, 4-connected, no cell skipped);
//! - a beam flagged in `exclude` (a point the detector gave to a moving object) clears its path
//!   the same way but leaves its end cell untouched: the space in front of a person is free, the
//!   person is not a wall;
//! - a beam with no return (`r >= range_max`, or `+inf`) clears its path up to
//!   `min(range_max, max_free_range)`, end cell included. [`DEFAULT_MAX_FREE_RANGE`] is 5 m, the
//!   value of Cartographer's `missing_data_ray_length`: far enough to clear open space, short
//!   enough that a dropout on a dark or glass wall does not wipe the room behind it. `0`
//!   disables clearing with no-return beams;
//! - NaN, `r <= 0`, `r <= range_min`, `-inf` and non-finite angles are ignored.
//!
//! Each cell is updated **at most once per scan**, and a hit wins over a miss: the end cells are
//! marked first, then the paths clear only cells not yet touched by this scan. This is the rule
//! of Cartographer's probability-grid inserter; it keeps the many near-parallel beams close to
//! the laser from hammering the same cells, and stops a beam grazing a wall from erasing the
//! wall cell its neighbour just hit. Log-odds are clamped to `[clamp_min, clamp_max]`.
//!
//! # Defaults
//! `p_hit = 0.7` → `+0.847` and `p_miss = 0.4` → `−0.405`, the textbook inverse sensor model
//! (Thrun, Burgard & Fox, *Probabilistic Robotics*, ch. 9) used by many GMapping-style mappers;
//! Cartographer ships more cautious values (`hit_probability = 0.55`, `miss_probability = 0.49`),
//! which [`GridConfig`] can be set to with [`log_odds`]. Clamps `±5.0` (p in [0.0067, 0.9933])
//! let a cell change its mind after a handful of contrary scans. A cell is *occupied* when
//! `p > 0.65`, *free* when `p < 0.35`, else *unknown*: from the prior, one hit makes a cell
//! occupied and two misses make it free; a cell already seen free needs several hits, which is
//! why a person walking across free floor leaves few occupied cells even without `exclude`.
//!
//! # Speed
//! A 720-beam scan with ranges up to 26 m in a 30 m × 20 m hall at 5 cm (about 230 000 cell
//! visits) takes about 0.55 ms in a release build on a busy two-core machine; a busy-hall scan
//! of the simulator (mean range 9 m) about 0.5 ms. The walk carries no unpredictable branch (the
//! choice of step is a conditional move on fixed-point crossing parameters), the once-per-scan
//! marks are one byte per cell, and the cells a walk reaches first are updated in a second,
//! branch-free loop. `cargo test --release -p dynslam-core grid::tests::timing -- --ignored
//! --nocapture` measures it.

use nalgebra::Point2;

use crate::error::{CoreError, Result};
use crate::geometry::{Pose2, RangeLimits};

/// Default cell size in metres.
pub const DEFAULT_RESOLUTION: f64 = 0.05;
/// Default length (m) to which a beam with no return clears free space.
pub const DEFAULT_MAX_FREE_RANGE: f64 = 5.0;
/// Growing grids are allocated in multiples of this many cells along each axis.
pub const GROWTH_CHUNK: i64 = 64;
/// The largest number of cells a grid may hold (2^28: 1 GiB of cells).
pub const MAX_CELLS: usize = 1 << 28;

/// Log-odds of a probability: `ln(p / (1 - p))`.
pub fn log_odds(p: f64) -> f64 {
    (p / (1.0 - p)).ln()
}

/// Probability of a log-odds value: `1 - 1 / (1 + e^l)`; always in [0, 1].
pub fn probability(l: f64) -> f64 {
    1.0 - 1.0 / (1.0 + l.exp())
}

/// Parameters of an occupancy grid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridConfig {
    /// Cell side in metres.
    pub resolution: f64,
    /// Log-odds added to a cell holding a beam end (`ln(0.7/0.3)` = 0.847 by default).
    pub log_odds_hit: f32,
    /// Log-odds added to a cell a beam passes through (`ln(0.4/0.6)` = −0.405 by default).
    pub log_odds_miss: f32,
    /// Lower clamp of a cell's log-odds (−5 by default).
    pub clamp_min: f32,
    /// Upper clamp of a cell's log-odds (+5 by default).
    pub clamp_max: f32,
    /// Beams with no return clear up to `min(range_max, max_free_range)` metres; 0 disables.
    pub max_free_range: f64,
    /// Metres short of its return where a beam stops clearing (0.1 by default: two cells of
    /// 5 cm, three standard deviations of a 2-3 cm range noise). A beam that overshoots a wall by
    /// its noise would otherwise clear the wall cell that its neighbours hit.
    pub free_stop: f64,
    /// A cell with probability above this is occupied (0.65 by default).
    pub occupied_threshold: f64,
    /// A cell with probability below this is free (0.35 by default).
    pub free_threshold: f64,
}

impl Default for GridConfig {
    fn default() -> Self {
        Self {
            resolution: DEFAULT_RESOLUTION,
            log_odds_hit: log_odds(0.7) as f32,
            log_odds_miss: log_odds(0.4) as f32,
            clamp_min: -5.0,
            clamp_max: 5.0,
            max_free_range: DEFAULT_MAX_FREE_RANGE,
            free_stop: 0.1,
            occupied_threshold: 0.65,
            free_threshold: 0.35,
        }
    }
}

fn out_of_range(field: &str, value: f64, expected: &str) -> CoreError {
    CoreError::OutOfRange { field: field.to_string(), value, expected: expected.to_string() }
}

impl GridConfig {
    /// The default configuration with another resolution.
    pub fn with_resolution(resolution: f64) -> Self {
        Self { resolution, ..Self::default() }
    }

    /// The configuration, or an error naming the first field out of range.
    pub fn validate(&self) -> Result<()> {
        if !(self.resolution.is_finite() && self.resolution > 0.0) {
            return Err(out_of_range("grid.resolution", self.resolution, "a finite size > 0 m"));
        }
        if !(self.log_odds_hit.is_finite() && self.log_odds_hit >= 0.0) {
            return Err(out_of_range("grid.log_odds_hit", self.log_odds_hit.into(), "finite and >= 0"));
        }
        if !(self.log_odds_miss.is_finite() && self.log_odds_miss <= 0.0) {
            return Err(out_of_range("grid.log_odds_miss", self.log_odds_miss.into(), "finite and <= 0"));
        }
        if !(self.clamp_min.is_finite() && self.clamp_min < 0.0) {
            return Err(out_of_range("grid.clamp_min", self.clamp_min.into(), "finite and < 0"));
        }
        if !(self.clamp_max.is_finite() && self.clamp_max > 0.0) {
            return Err(out_of_range("grid.clamp_max", self.clamp_max.into(), "finite and > 0"));
        }
        if self.max_free_range.is_nan() || self.max_free_range < 0.0 {
            return Err(out_of_range("grid.max_free_range", self.max_free_range, ">= 0 m (inf allowed)"));
        }
        if !(self.free_stop.is_finite() && (0.0..=5.0).contains(&self.free_stop)) {
            return Err(out_of_range("grid.free_stop", self.free_stop, "in [0, 5] m"));
        }
        if !(self.free_threshold > 0.0 && self.free_threshold < 1.0) {
            return Err(out_of_range("grid.free_threshold", self.free_threshold, "in (0, 1)"));
        }
        if !(self.occupied_threshold >= self.free_threshold && self.occupied_threshold < 1.0) {
            return Err(out_of_range(
                "grid.occupied_threshold",
                self.occupied_threshold,
                "in [free_threshold, 1)",
            ));
        }
        Ok(())
    }
}

/// The state of a cell under the thresholds of its grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CellState {
    /// Probability below the free threshold.
    Free,
    /// Probability above the occupied threshold.
    Occupied,
    /// Neither.
    Unknown,
}

impl CellState {
    /// The ROS `nav_msgs/OccupancyGrid` value: −1 unknown, 0 free, 100 occupied.
    pub fn ros_value(self) -> i8 {
        match self {
            CellState::Free => 0,
            CellState::Occupied => 100,
            CellState::Unknown => -1,
        }
    }
}

/// What one call of [`OccupancyGrid::integrate`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct IntegrateStats {
    /// Beams whose end cell was marked occupied.
    pub hits: usize,
    /// Real returns flagged in `exclude`: path cleared, end cell left alone.
    pub excluded: usize,
    /// Beams with no return that cleared free space.
    pub no_return: usize,
    /// Beams ignored (NaN, `r <= 0`, `r <= range_min`, non-finite angle, or no-return beams
    /// when clearing is disabled).
    pub ignored: usize,
    /// Cells updated (each at most once per scan).
    pub cells_updated: usize,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum BeamKind {
    Hit,
    Excluded,
    Clear,
}

#[derive(Debug, Clone, Copy)]
struct Beam {
    end: [f64; 2],
    kind: BeamKind,
}

/// A 2-D occupancy grid of log-odds cells; see the [module documentation](self).
#[derive(Debug, Clone)]
pub struct OccupancyGrid {
    config: GridConfig,
    /// World position of the corner of lattice index (0, 0).
    anchor: [f64; 2],
    /// Lattice index of cell (0, 0) of the stored array.
    offset: [i64; 2],
    width: usize,
    height: usize,
    fixed: bool,
    cells: Vec<f32>,
    /// The scan (modulo 255) that last touched each cell, for the once-per-scan rule. One
    /// byte: small enough to stay in cache, and set with a plain store (a bit would need a
    /// read-modify-write, chaining each visit to the one before).
    stamps: Vec<u8>,
    stamp: u8,
    scans: u64,
    beams: Vec<Beam>,
    /// Scratch: indices of the cells a scan's paths reach first.
    fresh: Vec<u32>,
}

impl OccupancyGrid {
    /// An empty grid of cell size `resolution` that grows as scans arrive; other parameters at
    /// their defaults.
    pub fn new(resolution: f64) -> Result<Self> {
        Self::with_config(GridConfig::with_resolution(resolution))
    }

    /// An empty growing grid with `config`.
    pub fn with_config(config: GridConfig) -> Result<Self> {
        config.validate()?;
        Ok(Self {
            config,
            anchor: [0.0, 0.0],
            offset: [0, 0],
            width: 0,
            height: 0,
            fixed: false,
            cells: Vec::new(),
            stamps: Vec::new(),
            stamp: 0,
            scans: 0,
            beams: Vec::new(),
            fresh: Vec::new(),
        })
    }

    /// A grid with fixed bounds: `width × height` cells whose cell (0, 0) has its lower-left
    /// corner at `origin`. Beams are clipped to the bounds.
    pub fn with_bounds(config: GridConfig, origin: Point2<f64>, width: usize, height: usize) -> Result<Self> {
        config.validate()?;
        if !(origin.x.is_finite() && origin.y.is_finite()) {
            let bad = if origin.x.is_finite() { origin.y } else { origin.x };
            return Err(CoreError::NotFinite { field: "grid.origin".into(), value: bad });
        }
        if width == 0 || height == 0 {
            return Err(out_of_range("grid.shape", width.min(height) as f64, "width and height >= 1 cell"));
        }
        let n = width.checked_mul(height).filter(|&n| n <= MAX_CELLS);
        let Some(n) = n else {
            return Err(out_of_range("grid.shape", width as f64 * height as f64, "at most 2^28 cells"));
        };
        let mut grid = Self::with_config(config)?;
        grid.anchor = [origin.x, origin.y];
        grid.width = width;
        grid.height = height;
        grid.fixed = true;
        grid.cells = vec![0.0; n];
        grid.stamps = vec![0; n];
        Ok(grid)
    }

    /// The parameters.
    pub fn config(&self) -> &GridConfig {
        &self.config
    }

    /// Cell side in metres.
    pub fn resolution(&self) -> f64 {
        self.config.resolution
    }

    /// World position of the lower-left corner of cell (0, 0).
    pub fn origin(&self) -> Point2<f64> {
        let r = self.config.resolution;
        Point2::new(self.anchor[0] + self.offset[0] as f64 * r, self.anchor[1] + self.offset[1] as f64 * r)
    }

    /// Number of columns (cells along x).
    pub fn width(&self) -> usize {
        self.width
    }

    /// Number of rows (cells along y).
    pub fn height(&self) -> usize {
        self.height
    }

    /// Whether the bounds were fixed at construction.
    pub fn is_fixed(&self) -> bool {
        self.fixed
    }

    /// Number of scans integrated.
    pub fn scans(&self) -> u64 {
        self.scans
    }

    /// The log-odds of every cell, row-major, row 0 at the bottom.
    pub fn log_odds(&self) -> &[f32] {
        &self.cells
    }

    /// The log-odds of cell `(ix, iy)`, or `None` outside the grid.
    pub fn log_odds_at(&self, ix: usize, iy: usize) -> Option<f32> {
        (ix < self.width && iy < self.height).then(|| self.cells[iy * self.width + ix])
    }

    /// The occupancy probability of cell `(ix, iy)`, or `None` outside the grid.
    pub fn probability(&self, ix: usize, iy: usize) -> Option<f64> {
        self.log_odds_at(ix, iy).map(|l| probability(l.into()))
    }

    /// The state of cell `(ix, iy)` under the grid's thresholds, or `None` outside the grid.
    pub fn state(&self, ix: usize, iy: usize) -> Option<CellState> {
        let (occ, free) = self.thresholds();
        self.log_odds_at(ix, iy).map(|l| classify_one(l, occ, free))
    }

    /// Occupancy probabilities of every cell, laid out like [`log_odds`](Self::log_odds).
    pub fn probabilities(&self) -> Vec<f32> {
        self.cells.iter().map(|&l| probability(l.into()) as f32).collect()
    }

    /// Every cell as a ROS value (−1 unknown, 0 free, 100 occupied), laid out like
    /// [`log_odds`](Self::log_odds).
    pub fn classify(&self) -> Vec<i8> {
        let (occ, free) = self.thresholds();
        self.cells.iter().map(|&l| classify_one(l, occ, free).ros_value()).collect()
    }

    /// The thresholds in log-odds.
    fn thresholds(&self) -> (f32, f32) {
        (log_odds(self.config.occupied_threshold) as f32, log_odds(self.config.free_threshold) as f32)
    }

    /// The cell holding world point `p`, or `None` outside the grid.
    pub fn world_to_cell(&self, p: Point2<f64>) -> Option<(usize, usize)> {
        let o = self.origin();
        let r = self.config.resolution;
        let gx = ((p.x - o.x) / r).floor();
        let gy = ((p.y - o.y) / r).floor();
        if gx >= 0.0 && gy >= 0.0 && gx < self.width as f64 && gy < self.height as f64 {
            Some((gx as usize, gy as usize))
        } else {
            None
        }
    }

    /// The world position of the centre of cell `(ix, iy)` (also for cells outside the grid).
    pub fn cell_to_world(&self, ix: usize, iy: usize) -> Point2<f64> {
        let o = self.origin();
        let r = self.config.resolution;
        Point2::new(o.x + (ix as f64 + 0.5) * r, o.y + (iy as f64 + 0.5) * r)
    }

    /// Resets every cell to the prior (log-odds 0), keeping the bounds: for rebuilding the map
    /// after the poses were optimised.
    pub fn clear(&mut self) {
        self.cells.fill(0.0);
        self.stamps.fill(0);
        self.stamp = 0;
        self.scans = 0;
    }

    /// Integrates one scan taken from the laser `pose`; see the [module documentation](self)
    /// for the update. `ranges` and `angles` pair up per beam (angles in the sensor frame);
    /// `exclude`, if given, flags per beam the returns that must not mark their cell occupied.
    pub fn integrate(
        &mut self,
        pose: Pose2,
        ranges: &[f64],
        angles: &[f64],
        limits: RangeLimits,
        exclude: Option<&[bool]>,
    ) -> Result<IntegrateStats> {
        if ranges.len() != angles.len() {
            return Err(CoreError::LengthMismatch {
                what: "grid scan",
                left_name: "ranges",
                left: ranges.len(),
                right_name: "angles",
                right: angles.len(),
            });
        }
        if let Some(ex) = exclude {
            if ex.len() != ranges.len() {
                return Err(CoreError::LengthMismatch {
                    what: "grid scan",
                    left_name: "ranges",
                    left: ranges.len(),
                    right_name: "exclude",
                    right: ex.len(),
                });
            }
        }
        let pose = pose.checked("pose")?;
        if limits.min.is_nan() || limits.max.is_nan() {
            let field = if limits.min.is_nan() { "range_min" } else { "range_max" };
            return Err(CoreError::NotFinite { field: field.into(), value: f64::NAN });
        }
        let mut stats = IntegrateStats::default();
        let clear_len = limits.max.min(self.config.max_free_range);
        let mut beams = std::mem::take(&mut self.beams);
        beams.clear();
        let (mut lo, mut hi) = ([pose.x, pose.y], [pose.x, pose.y]);
        for (i, (&r, &phi)) in ranges.iter().zip(angles).enumerate() {
            if !phi.is_finite() {
                stats.ignored += 1;
                continue;
            }
            let (kind, len) = if limits.is_valid(r) {
                if exclude.is_some_and(|ex| ex[i]) {
                    stats.excluded += 1;
                    (BeamKind::Excluded, r)
                } else {
                    (BeamKind::Hit, r)
                }
            } else if r >= limits.max && clear_len > 0.0 && clear_len.is_finite() {
                // r >= max also holds for +inf; NaN fails the comparison.
                stats.no_return += 1;
                (BeamKind::Clear, clear_len)
            } else {
                stats.ignored += 1;
                continue;
            };
            let (s, c) = (pose.theta + phi).sin_cos();
            let end = [pose.x + len * c, pose.y + len * s];
            for k in 0..2 {
                lo[k] = lo[k].min(end[k]);
                hi[k] = hi[k].max(end[k]);
            }
            beams.push(Beam { end, kind });
        }
        let result = self.cast(pose, &beams, lo, hi, &mut stats);
        self.beams = beams;
        result?;
        self.scans += 1;
        Ok(stats)
    }

    fn cast(
        &mut self,
        pose: Pose2,
        beams: &[Beam],
        lo: [f64; 2],
        hi: [f64; 2],
        stats: &mut IntegrateStats,
    ) -> Result<()> {
        if !self.fixed {
            self.ensure_contains(lo, hi)?;
        }
        if self.width == 0 || self.height == 0 {
            return Ok(());
        }
        let res = self.config.resolution;
        let o = self.origin();
        self.stamp = self.stamp.wrapping_add(1);
        if self.stamp == 0 {
            self.stamps.fill(0);
            self.stamp = 1;
        }
        let stamp = self.stamp;
        let to_grid = |p: [f64; 2]| [(p[0] - o.x) / res, (p[1] - o.y) / res];
        let start = to_grid([pose.x, pose.y]);
        let (w, h) = (self.width as f64, self.height as f64);
        let (hit, miss) = (self.config.log_odds_hit, self.config.log_odds_miss);
        let (cmin, cmax) = (self.config.clamp_min, self.config.clamp_max);

        // Pass 1: the end cells of real returns.
        for b in beams.iter().filter(|b| b.kind == BeamKind::Hit) {
            let g = to_grid(b.end);
            let (fx, fy) = (g[0].floor(), g[1].floor());
            if fx >= 0.0 && fy >= 0.0 && fx < w && fy < h {
                let i = fy as usize * self.width + fx as usize;
                stats.hits += 1;
                if self.stamps[i] != stamp {
                    self.stamps[i] = stamp;
                    self.cells[i] = (self.cells[i] + hit).clamp(cmin, cmax);
                    stats.cells_updated += 1;
                }
            }
        }

        // Pass 2: the free cells along every path, skipping cells this scan already touched.
        // The walk only records the cells it is first to reach (branch-free: whether a cell is
        // new flips unpredictably where beams start to diverge); the updates follow in one loop.
        let width = self.width;
        let stamps = &mut self.stamps;
        let mut fresh = std::mem::take(&mut self.fresh);
        let mut n = 0usize;
        // Just inside the far edges: clipped points on an edge then floor to a cell of the grid,
        // and a walk between two cells of the grid never leaves it.
        let (w_in, h_in) = (w * (1.0 - 1e-12), h * (1.0 - 1e-12));
        let inside = |p: [f64; 2]| [p[0].clamp(0.0, w_in), p[1].clamp(0.0, h_in)];
        let stop = self.config.free_stop;
        // Beams that returned first, then those that returned nothing: a cell both cross counts
        // as crossed by a return.
        let mut returned = 0usize;
        for pass_clear in [false, true] {
            for b in beams.iter().filter(|b| (b.kind == BeamKind::Clear) == pass_clear) {
                let end = if b.kind == BeamKind::Clear || stop <= 0.0 {
                    to_grid(b.end)
                } else {
                    let (dx, dy) = (b.end[0] - pose.x, b.end[1] - pose.y);
                    let keep = (1.0 - stop / dx.hypot(dy).max(f64::MIN_POSITIVE)).max(0.0);
                    to_grid([pose.x + keep * dx, pose.y + keep * dy])
                };
                let Some((t0, t1)) = clip(start, end, w, h) else { continue };
                let a = inside(lerp(start, end, t0));
                let z = inside(lerp(start, end, t1));
                // The end cell is skipped for returns, unless clipping cut the segment short.
                let include_end = b.kind == BeamKind::Clear || t1 < 1.0;
                let steps = (z[0].floor() - a[0].floor()).abs() + (z[1].floor() - a[1].floor()).abs();
                let need = n + steps as usize + 1;
                if fresh.len() < need {
                    fresh.resize(need.max(2 * fresh.len()), 0);
                }
                traverse(a, z, include_end, width as i64, |_, _, k| {
                    let i = k as usize;
                    let new = stamps[i] != stamp;
                    stamps[i] = stamp;
                    fresh[n] = i as u32;
                    n += new as usize;
                });
            }
            if !pass_clear {
                returned = n;
            }
        }
        let cells = &mut self.cells;
        for &i in &fresh[..returned] {
            let i = i as usize;
            cells[i] = (cells[i] + miss).clamp(cmin, cmax);
        }
        // A beam that returned nothing is no evidence against a surface that has returned: dark,
        // shiny and grazed walls return only now and then. It clears only cells with no
        // occupied evidence.
        let mut updated = returned;
        for &i in &fresh[returned..n] {
            let i = i as usize;
            if cells[i] <= 0.0 {
                cells[i] = (cells[i] + miss).clamp(cmin, cmax);
                updated += 1;
            }
        }
        self.fresh = fresh;
        stats.cells_updated += updated;
        Ok(())
    }

    /// Grows the grid (not a fixed one) so that the world box `[lo, hi]` fits.
    fn ensure_contains(&mut self, lo: [f64; 2], hi: [f64; 2]) -> Result<()> {
        let res = self.config.resolution;
        let mut need_lo = [0i64; 2];
        let mut need_hi = [0i64; 2];
        for k in 0..2 {
            let a = ((lo[k] - self.anchor[k]) / res).floor();
            let b = ((hi[k] - self.anchor[k]) / res).floor();
            // Keeps the casts exact; any such grid is far past MAX_CELLS anyway.
            const LIMIT: f64 = (1u64 << 40) as f64;
            if !(a.abs() < LIMIT && b.abs() < LIMIT) {
                let value = if a.abs() < LIMIT { hi[k] } else { lo[k] };
                return Err(out_of_range(
                    "grid extent",
                    value,
                    "a beam end or pose within 2^40 cells of the map anchor",
                ));
            }
            need_lo[k] = a as i64;
            need_hi[k] = b as i64;
        }
        let size = [self.width as i64, self.height as i64];
        let (mut new_lo, mut new_hi) = (need_lo, need_hi);
        if self.width > 0 {
            let cur_lo = self.offset;
            let cur_hi = [cur_lo[0] + size[0] - 1, cur_lo[1] + size[1] - 1];
            if (0..2).all(|k| need_lo[k] >= cur_lo[k] && need_hi[k] <= cur_hi[k]) {
                return Ok(());
            }
            for k in 0..2 {
                new_lo[k] =
                    if need_lo[k] < cur_lo[k] { need_lo[k].min(cur_lo[k] - size[k] / 2) } else { cur_lo[k] };
                new_hi[k] =
                    if need_hi[k] > cur_hi[k] { need_hi[k].max(cur_hi[k] + size[k] / 2) } else { cur_hi[k] };
            }
        }
        for k in 0..2 {
            new_lo[k] = new_lo[k].div_euclid(GROWTH_CHUNK) * GROWTH_CHUNK;
            new_hi[k] = (new_hi[k].div_euclid(GROWTH_CHUNK) + 1) * GROWTH_CHUNK - 1;
        }
        let nw = (new_hi[0] - new_lo[0] + 1) as u64;
        let nh = (new_hi[1] - new_lo[1] + 1) as u64;
        if nw.saturating_mul(nh) > MAX_CELLS as u64 {
            return Err(out_of_range(
                "grid size",
                nw as f64 * nh as f64,
                "at most 2^28 cells; a pose or beam end lies too far from the rest of the map",
            ));
        }
        let (nw, nh) = (nw as usize, nh as usize);
        let mut cells = vec![0.0f32; nw * nh];
        if self.width > 0 {
            let dx = (self.offset[0] - new_lo[0]) as usize;
            let dy = (self.offset[1] - new_lo[1]) as usize;
            for (y, row) in self.cells.chunks_exact(self.width).enumerate() {
                let start = (y + dy) * nw + dx;
                cells[start..start + self.width].copy_from_slice(row);
            }
        }
        self.cells = cells;
        // Stamps restart at 0; the stamp of a scan is never 0.
        self.stamps = vec![0; nw * nh];
        self.offset = new_lo;
        self.width = nw;
        self.height = nh;
        Ok(())
    }
}

fn classify_one(l: f32, occ: f32, free: f32) -> CellState {
    if l > occ {
        CellState::Occupied
    } else if l < free {
        CellState::Free
    } else {
        CellState::Unknown
    }
}

fn lerp(a: [f64; 2], b: [f64; 2], t: f64) -> [f64; 2] {
    if t == 0.0 {
        a
    } else if t == 1.0 {
        b
    } else {
        [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t]
    }
}

/// The parameter interval `[t0, t1] ⊆ [0, 1]` of segment `a → b` inside `[0, w] × [0, h]`
/// (Liang–Barsky), or `None` if it misses the box.
fn clip(a: [f64; 2], b: [f64; 2], w: f64, h: f64) -> Option<(f64, f64)> {
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    let d = [b[0] - a[0], b[1] - a[1]];
    for (k, max) in [(0, w), (1, h)] {
        for (p, q) in [(-d[k], a[k]), (d[k], max - a[k])] {
            if p == 0.0 {
                if q < 0.0 {
                    return None;
                }
            } else {
                let t = q / p;
                if p < 0.0 {
                    t0 = t0.max(t);
                } else {
                    t1 = t1.min(t);
                }
            }
        }
    }
    (t0 <= t1).then_some((t0, t1))
}

/// Visits every cell the segment `a → b` (grid coordinates: cell (i, j) is `[i, i+1) × [j, j+1)`)
/// passes through, in order, by the traversal of Amanatides & Woo; the last cell (that of `b`)
/// only if `include_end`. Exactly `|Δi| + |Δj| + 1` cells: the walk counts the steps left on
/// each axis, so rounding can never make it overshoot the end cell. `visit` gets `(i, j, k)`
/// with `k = j·row + i`, the linear index in an array of rows of length `row`.
///
/// The choice between an x and a y step is computed without a branch (it flips unpredictably
/// along a slanted beam), and the crossing parameters `t` are kept in 2^-48 fixed point: the
/// walk is one long chain of compare-and-add, and integer adds keep that chain short.
fn traverse(a: [f64; 2], b: [f64; 2], include_end: bool, row: i64, mut visit: impl FnMut(i64, i64, i64)) {
    const SCALE: f64 = (1u64 << 48) as f64;
    const FAR: i64 = i64::MAX / 4;
    let fixed = |t: f64| if t < 1e6 { (t * SCALE) as i64 } else { FAR };
    let (mut ix, mut iy) = (a[0].floor() as i64, a[1].floor() as i64);
    let (ex, ey) = (b[0].floor() as i64, b[1].floor() as i64);
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let step_x = if dx > 0.0 { 1 } else { -1 };
    let step_y = if dy > 0.0 { 1 } else { -1 };
    // An axis with no cell boundary to cross (rem = 0) never steps, so FAR is never added.
    let t_delta_x = if dx != 0.0 { fixed(1.0 / dx.abs()) } else { FAR };
    let t_delta_y = if dy != 0.0 { fixed(1.0 / dy.abs()) } else { FAR };
    let mut t_max_x = if dx > 0.0 {
        fixed(((ix + 1) as f64 - a[0]) / dx)
    } else if dx < 0.0 {
        fixed((a[0] - ix as f64) / -dx)
    } else {
        FAR
    };
    let mut t_max_y = if dy > 0.0 {
        fixed(((iy + 1) as f64 - a[1]) / dy)
    } else if dy < 0.0 {
        fixed((a[1] - iy as f64) / -dy)
    } else {
        FAR
    };
    let mut rem_x = (ex - ix).abs();
    let mut rem_y = (ey - iy).abs();
    let mut k = iy * row + ix;
    let (step_kx, step_ky) = (step_x, step_y * row);
    for _ in 0..rem_x + rem_y {
        visit(ix, iy, k);
        let go_x = (rem_y == 0) | ((rem_x != 0) & (t_max_x < t_max_y));
        // Selects rather than branches or multiplies: conditional moves keep the chain short.
        (ix, iy) = if go_x { (ix + step_x, iy) } else { (ix, iy + step_y) };
        (rem_x, rem_y) = if go_x { (rem_x - 1, rem_y) } else { (rem_x, rem_y - 1) };
        k += if go_x { step_kx } else { step_ky };
        (t_max_x, t_max_y) =
            if go_x { (t_max_x + t_delta_x, t_max_y) } else { (t_max_x, t_max_y + t_delta_y) };
    }
    if include_end {
        visit(ix, iy, k);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashSet;

    const LIMITS: RangeLimits = RangeLimits { min: 0.05, max: 30.0 };

    fn cell(g: &OccupancyGrid, x: f64, y: f64) -> (usize, usize) {
        g.world_to_cell(Point2::new(x, y)).expect("point inside the grid")
    }

    /// A 0.1 m grid whose beams clear right up to the cell of their return.
    fn exact_walk() -> OccupancyGrid {
        OccupancyGrid::with_config(GridConfig { free_stop: 0.0, ..GridConfig::with_resolution(0.1) }).expect("valid")
    }

    #[test]
    fn a_return_stops_clearing_short_of_itself() {
        let mut g = OccupancyGrid::new(0.1).expect("valid");
        let miss = g.config().log_odds_miss;
        g.integrate(Pose2::new(0.05, 0.05, 0.0), &[1.0], &[0.0], LIMITS, None).expect("ok");
        // free_stop 0.1: clearing ends at 0.95 m, so cell 9 (0.9-1.0 m) keeps its noise margin.
        assert_eq!(lo(&g, 0.85, 0.05), miss);
        assert_eq!(lo(&g, 0.95, 0.05), 0.0);
        assert_eq!(lo(&g, 1.05, 0.05), g.config().log_odds_hit);
    }

    #[test]
    fn a_beam_without_a_return_does_not_clear_a_surface_that_returned() {
        let mut g = exact_walk();
        let miss = g.config().log_odds_miss;
        // A wall cell at 1 m hit once, then a scan whose beam there returned nothing.
        g.integrate(Pose2::new(0.05, 0.05, 0.0), &[1.0], &[0.0], LIMITS, None).expect("ok");
        let wall = lo(&g, 1.05, 0.05);
        assert!(wall > 0.0);
        g.integrate(Pose2::new(0.05, 0.05, 0.0), &[LIMITS.max], &[0.0], LIMITS, None).expect("ok");
        assert_eq!(lo(&g, 1.05, 0.05), wall, "a dark wall that returned now and then stays");
        assert_eq!(lo(&g, 0.55, 0.05), 2.0 * miss, "free space before it is cleared again");
        assert_eq!(lo(&g, 2.05, 0.05), miss, "unknown space beyond it is cleared");
        // A return that passes through the wall's cell does clear it.
        g.integrate(Pose2::new(0.05, 0.05, 0.0), &[3.0], &[0.0], LIMITS, None).expect("ok");
        assert_eq!(lo(&g, 1.05, 0.05), wall + miss);
    }

    fn lo(g: &OccupancyGrid, x: f64, y: f64) -> f32 {
        let (ix, iy) = cell(g, x, y);
        g.log_odds_at(ix, iy).expect("inside")
    }

    #[test]
    fn beam_along_x_marks_cells_free_then_one_occupied() {
        let mut g = exact_walk();
        let hit = g.config().log_odds_hit;
        let miss = g.config().log_odds_miss;
        // Laser at the centre of a cell, 1.0 m along +x: cells 0..9 free, cell 10 occupied.
        let stats = g.integrate(Pose2::new(0.05, 0.05, 0.0), &[1.0], &[0.0], LIMITS, None).expect("ok");
        assert_eq!(stats.hits, 1);
        assert_eq!(stats.cells_updated, 11);
        for k in 0..10 {
            assert_eq!(lo(&g, 0.05 + 0.1 * k as f64, 0.05), miss, "cell {k}");
        }
        assert_eq!(lo(&g, 1.05, 0.05), hit);
        assert_eq!(lo(&g, 1.15, 0.05), 0.0);
        assert_eq!(lo(&g, 0.05, 0.15), 0.0);
        let (ix, iy) = cell(&g, 1.05, 0.05);
        assert_eq!(g.state(ix, iy), Some(CellState::Occupied));
        // One miss gives p = 0.4: unknown; a second makes it free.
        let (fx, fy) = cell(&g, 0.55, 0.05);
        assert_eq!(g.state(fx, fy), Some(CellState::Unknown));
        g.integrate(Pose2::new(0.05, 0.05, 0.0), &[1.0], &[0.0], LIMITS, None).expect("ok");
        assert_eq!(g.state(fx, fy), Some(CellState::Free));
        assert!((lo(&g, 1.05, 0.05) - 2.0 * hit).abs() < 1e-6);
        assert!((g.probability(ix, iy).unwrap() - 0.7 * 0.7 / (0.7 * 0.7 + 0.3 * 0.3)).abs() < 1e-6);
    }

    #[test]
    fn heading_and_beam_angle_add_up() {
        let mut g = OccupancyGrid::new(0.1).expect("valid");
        // Heading 90°, beam at -90°: the beam points along +x.
        g.integrate(
            Pose2::new(0.05, 0.05, std::f64::consts::FRAC_PI_2),
            &[0.5],
            &[-std::f64::consts::FRAC_PI_2],
            LIMITS,
            None,
        )
        .expect("ok");
        assert_eq!(lo(&g, 0.55, 0.05), g.config().log_odds_hit);
        // Heading 90°, beam at 0: along +y.
        g.integrate(Pose2::new(0.05, 0.05, std::f64::consts::FRAC_PI_2), &[0.5], &[0.0], LIMITS, None)
            .expect("ok");
        assert_eq!(lo(&g, 0.05, 0.55), g.config().log_odds_hit);
    }

    #[test]
    fn diagonal_beam_walks_a_connected_staircase() {
        let mut g = exact_walk();
        let miss = g.config().log_odds_miss;
        let r = 2f64.sqrt();
        g.integrate(Pose2::new(0.05, 0.05, 0.0), &[r], &[std::f64::consts::FRAC_PI_4], LIMITS, None)
            .expect("ok");
        let (ox, oy) = cell(&g, 0.05, 0.05);
        let (hx, hy) = cell(&g, 1.05, 1.05);
        assert_eq!((hx - ox, hy - oy), (10, 10));
        assert_eq!(g.log_odds_at(hx, hy), Some(g.config().log_odds_hit));
        let mut free = 0;
        for iy in 0..g.height() {
            for ix in 0..g.width() {
                let l = g.log_odds_at(ix, iy).unwrap();
                if l == miss {
                    free += 1;
                    // Every free cell lies on the diagonal band.
                    assert!((ix as i64 - iy as i64 - (ox as i64 - oy as i64)).abs() <= 1);
                }
            }
        }
        // 4-connected walk from (0,0) to (10,10): 20 steps, the end cell occupied.
        assert_eq!(free, 20);
        for k in 0..10 {
            assert_eq!(g.log_odds_at(ox + k, oy + k), Some(miss), "diagonal cell {k}");
        }
    }

    #[test]
    fn traversal_is_exact() {
        // Compare with dense sampling: every cell the segment touches is visited, and the walk
        // has exactly Manhattan-distance + 1 cells.
        let segs = [
            ([0.3, 0.7], [7.9, 3.2]),
            ([5.5, 5.5], [-3.1, 2.2]),
            ([2.2, 9.9], [2.7, -4.4]),
            ([0.1, 0.1], [0.1, 8.6]),
            ([-1.5, 3.3], [12.25, 3.3]),
            ([3.7, 1.2], [-6.6, -7.9]),
        ];
        for (a, b) in segs {
            let mut seen = Vec::new();
            traverse(a, b, true, 0, |x, y, _| seen.push((x, y)));
            let set: HashSet<_> = seen.iter().copied().collect();
            assert_eq!(set.len(), seen.len(), "no cell twice");
            let manhattan = (b[0].floor() as i64 - a[0].floor() as i64).abs()
                + (b[1].floor() as i64 - a[1].floor() as i64).abs();
            assert_eq!(seen.len() as i64, manhattan + 1);
            for w in seen.windows(2) {
                assert_eq!((w[0].0 - w[1].0).abs() + (w[0].1 - w[1].1).abs(), 1, "4-connected");
            }
            for k in 0..=100_000 {
                let t = k as f64 / 100_000.0;
                let p = lerp(a, b, t);
                assert!(set.contains(&(p[0].floor() as i64, p[1].floor() as i64)), "{a:?}->{b:?} at t={t}");
            }
            assert_eq!(*seen.last().unwrap(), (b[0].floor() as i64, b[1].floor() as i64));
        }
    }

    /// Ranges from `(x, y)` to the inside of the axis-aligned box `[x0, x1] × [y0, y1]`.
    fn box_scan(x: f64, y: f64, bx: [f64; 4], n: usize) -> (Vec<f64>, Vec<f64>) {
        let angles: Vec<f64> =
            (0..n).map(|i| -std::f64::consts::PI + i as f64 * std::f64::consts::TAU / n as f64).collect();
        let ranges = angles
            .iter()
            .map(|&a| {
                let (s, c) = a.sin_cos();
                let tx = if c > 0.0 {
                    (bx[1] - x) / c
                } else if c < 0.0 {
                    (bx[0] - x) / c
                } else {
                    f64::INFINITY
                };
                let ty = if s > 0.0 {
                    (bx[3] - y) / s
                } else if s < 0.0 {
                    (bx[2] - y) / s
                } else {
                    f64::INFINITY
                };
                tx.min(ty)
            })
            .collect();
        (ranges, angles)
    }

    #[test]
    fn closed_room_gives_a_closed_occupied_ring() {
        let mut g = OccupancyGrid::new(0.05).expect("valid");
        let room = [-2.02, 1.98, -1.51, 2.47];
        let (ranges, angles) = box_scan(0.13, -0.21, room, 720);
        g.integrate(
            Pose2::new(0.13, -0.21, 0.3),
            &ranges,
            &angles.iter().map(|a| a - 0.3).collect::<Vec<_>>(),
            LIMITS,
            None,
        )
        .expect("ok");
        let classes = g.classify();
        let (w, h) = (g.width(), g.height());
        // Flood fill (4-connected) from the laser through cells that are not occupied.
        let start = cell(&g, 0.13, -0.21);
        let mut seen = vec![false; w * h];
        let mut stack = vec![start];
        seen[start.1 * w + start.0] = true;
        while let Some((x, y)) = stack.pop() {
            assert!(x > 0 && y > 0 && x + 1 < w && y + 1 < h, "the flood left the map at ({x}, {y})");
            for (nx, ny) in [(x - 1, y), (x + 1, y), (x, y - 1), (x, y + 1)] {
                let i = ny * w + nx;
                if !seen[i] && classes[i] != 100 {
                    seen[i] = true;
                    stack.push((nx, ny));
                }
            }
        }
        // The flood stays inside the room; the walls are occupied, the inside free.
        for iy in 0..h {
            for ix in 0..w {
                let p = g.cell_to_world(ix, iy);
                let inside = p.x > room[0] && p.x < room[1] && p.y > room[2] && p.y < room[3];
                if seen[iy * w + ix] {
                    assert!(inside, "flood reached {p:?} outside the room");
                }
                if classes[iy * w + ix] == 100 {
                    let near_wall = (p.x - room[0]).abs() < 0.05
                        || (p.x - room[1]).abs() < 0.05
                        || (p.y - room[2]).abs() < 0.05
                        || (p.y - room[3]).abs() < 0.05;
                    assert!(near_wall, "occupied cell {p:?} off the walls");
                }
            }
        }
        let (cx, cy) = cell(&g, 0.5, 0.5);
        assert_eq!(g.state(cx, cy), Some(CellState::Unknown), "one miss: p = 0.4");
        g.integrate(Pose2::new(0.13, -0.21, 0.0), &ranges, &angles, LIMITS, None).expect("ok");
        assert_eq!(g.state(cx, cy), Some(CellState::Free));
    }

    #[test]
    fn excluded_beams_clear_their_path_but_mark_nothing_occupied() {
        let mut g = exact_walk();
        let miss = g.config().log_odds_miss;
        let stats = g
            .integrate(
                Pose2::new(0.05, 0.05, 0.0),
                &[1.0, 1.0],
                &[0.0, std::f64::consts::FRAC_PI_2],
                LIMITS,
                Some(&[true, false]),
            )
            .expect("ok");
        assert_eq!((stats.hits, stats.excluded), (1, 1));
        for k in 1..10 {
            assert_eq!(lo(&g, 0.05 + 0.1 * k as f64, 0.05), miss, "cell {k} in front of the person");
        }
        assert_eq!(lo(&g, 1.05, 0.05), 0.0, "the person's cell stays unknown");
        assert_eq!(lo(&g, 0.05, 1.05), g.config().log_odds_hit, "the other beam still hits");
        // A whole scan of a person in a room, excluded: no occupied cell near the person.
        let mut a = OccupancyGrid::new(0.05).expect("valid");
        let mut b = OccupancyGrid::new(0.05).expect("valid");
        let (mut ranges, angles) = box_scan(0.0, 0.0, [-3.0, 3.0, -3.0, 3.0], 720);
        let mut person = vec![false; ranges.len()];
        for (i, &phi) in angles.iter().enumerate() {
            // A post of radius 0.2 m at (1.5, 0): beams within its angular width stop on it.
            let (s, c) = phi.sin_cos();
            let along = 1.5 * c;
            let off2 = 1.5 * 1.5 - along * along;
            if along > 0.0 && off2 < 0.04 {
                ranges[i] = along - (0.04 - off2).sqrt();
                person[i] = true;
                let _ = s;
            }
        }
        assert!(person.iter().filter(|&&p| p).count() > 5);
        for _ in 0..3 {
            a.integrate(Pose2::default(), &ranges, &angles, LIMITS, None).expect("ok");
            b.integrate(Pose2::default(), &ranges, &angles, LIMITS, Some(&person)).expect("ok");
        }
        let near_person = |g: &OccupancyGrid| {
            let c = g.classify();
            (0..g.height())
                .flat_map(|iy| (0..g.width()).map(move |ix| (ix, iy)))
                .filter(|&(ix, iy)| {
                    let p = g.cell_to_world(ix, iy);
                    c[iy * g.width() + ix] == 100 && (p - Point2::new(1.5, 0.0)).norm() < 0.35
                })
                .count()
        };
        assert!(near_person(&a) > 3, "without exclusion the person is mapped");
        assert_eq!(near_person(&b), 0, "with exclusion it is not");
        let (fx, fy) = cell(&b, 1.0, 0.0);
        assert_eq!(b.state(fx, fy), Some(CellState::Free), "the space before the person is free");
    }

    #[test]
    fn no_return_beams_clear_to_max_free_range_and_invalid_ones_are_ignored() {
        let mut g = OccupancyGrid::new(0.1).expect("valid");
        let miss = g.config().log_odds_miss;
        let ranges = [30.0, f64::INFINITY, f64::NAN, 0.0, -1.0, 0.01, f64::NEG_INFINITY];
        let angles = [0.0, std::f64::consts::PI, 0.5, 0.5, 0.5, 0.5, 0.5];
        let stats = g.integrate(Pose2::new(0.05, 0.05, 0.0), &ranges, &angles, LIMITS, None).expect("ok");
        assert_eq!((stats.no_return, stats.ignored, stats.hits), (2, 5, 0));
        // Clears 5 m: up to x = 5.05 (cell 50 inclusive), nothing beyond.
        assert_eq!(lo(&g, 4.95, 0.05), miss);
        assert_eq!(lo(&g, 5.05, 0.05), miss);
        assert_eq!(lo(&g, 5.15, 0.05), 0.0);
        assert_eq!(lo(&g, -4.85, 0.05), miss);
        assert!(g.classify().iter().all(|&c| c != 100));
        // Clearing disabled: no-return beams are ignored.
        let cfg = GridConfig { max_free_range: 0.0, ..GridConfig::with_resolution(0.1) };
        let mut g = OccupancyGrid::with_config(cfg).expect("valid");
        let stats = g.integrate(Pose2::default(), &[30.0], &[0.0], LIMITS, None).expect("ok");
        assert_eq!((stats.no_return, stats.ignored, stats.cells_updated), (0, 1, 0));
    }

    #[test]
    fn growing_keeps_old_cells_in_place() {
        let mut g = OccupancyGrid::new(0.05).expect("valid");
        g.integrate(Pose2::new(0.0, 0.0, 0.0), &[2.0], &[0.0], LIMITS, None).expect("ok");
        let before = lo(&g, 2.01, 0.01);
        let (w0, h0) = (g.width(), g.height());
        assert!(g.origin().x <= 0.0 && g.origin().y <= 0.0);
        // Far to the lower left and upper right: the grid grows both ways.
        g.integrate(Pose2::new(-20.0, -15.0, 0.0), &[1.0], &[0.0], LIMITS, None).expect("ok");
        g.integrate(Pose2::new(25.0, 18.0, 0.0), &[1.0], &[1.0], LIMITS, None).expect("ok");
        assert!(g.width() > w0 && g.height() > h0);
        assert_eq!(lo(&g, 2.01, 0.01), before);
        assert_eq!(lo(&g, -19.0, -15.0), g.config().log_odds_hit);
        let o = g.origin();
        assert!(o.x <= -20.0 && o.y <= -15.0);
        assert!((o.x / 0.05 - (o.x / 0.05).round()).abs() < 1e-9, "origin on the cell lattice");
        // World/cell conversions are inverse.
        let (ix, iy) = cell(&g, 3.333, -7.777);
        let c = g.cell_to_world(ix, iy);
        assert!((c.x - 3.333).abs() <= 0.025 + 1e-12 && (c.y + 7.777).abs() <= 0.025 + 1e-12);
        assert_eq!(g.world_to_cell(Point2::new(o.x - 0.01, 0.0)), None);
        g.clear();
        assert!(g.log_odds().iter().all(|&l| l == 0.0));
    }

    #[test]
    fn fixed_bounds_clip_beams_and_never_grow() {
        let cfg = GridConfig::with_resolution(0.1);
        let mut g = OccupancyGrid::with_bounds(cfg, Point2::new(-1.0, -1.0), 20, 20).expect("valid");
        // Laser outside the box, beam crossing it; and a beam ending outside.
        g.integrate(Pose2::new(-3.0, 0.05, 0.0), &[6.0], &[0.0], LIMITS, None).expect("ok");
        assert_eq!((g.width(), g.height()), (20, 20));
        assert!(
            (0..20).all(|ix| g.log_odds_at(ix, 10) == Some(cfg.log_odds_miss)),
            "whole row cleared, no hit"
        );
        g.integrate(Pose2::new(0.05, 0.05, 0.0), &[0.5], &[std::f64::consts::FRAC_PI_2], LIMITS, None)
            .expect("ok");
        assert_eq!(lo(&g, 0.05, 0.55), cfg.log_odds_hit);
        // A beam that misses the box entirely.
        let stats = g.integrate(Pose2::new(5.0, 5.0, 0.0), &[1.0], &[0.0], LIMITS, None).expect("ok");
        assert_eq!(stats.cells_updated, 0);
        assert!(OccupancyGrid::with_bounds(cfg, Point2::new(0.0, f64::NAN), 2, 2).is_err());
        assert!(OccupancyGrid::with_bounds(cfg, Point2::new(0.0, 0.0), 0, 2).is_err());
    }

    #[test]
    fn clamps_hold() {
        let mut g = OccupancyGrid::new(0.1).expect("valid");
        for _ in 0..50 {
            g.integrate(Pose2::new(0.05, 0.05, 0.0), &[1.0], &[0.0], LIMITS, None).expect("ok");
        }
        assert_eq!(lo(&g, 1.05, 0.05), 5.0);
        assert_eq!(lo(&g, 0.55, 0.05), -5.0);
    }

    #[test]
    fn bad_inputs_are_errors_naming_the_field() {
        let mut g = OccupancyGrid::new(0.05).expect("valid");
        let err = g.integrate(Pose2::default(), &[1.0, 2.0], &[0.0], LIMITS, None).unwrap_err();
        assert!(err.to_string().contains("angles"), "{err}");
        let err = g.integrate(Pose2::default(), &[1.0], &[0.0], LIMITS, Some(&[true, false])).unwrap_err();
        assert!(err.to_string().contains("exclude"), "{err}");
        let err = g.integrate(Pose2::new(f64::NAN, 0.0, 0.0), &[1.0], &[0.0], LIMITS, None).unwrap_err();
        assert!(err.to_string().contains("pose.x"), "{err}");
        let err = g
            .integrate(Pose2::default(), &[1.0], &[0.0], RangeLimits { min: 0.0, max: f64::NAN }, None)
            .unwrap_err();
        assert!(err.to_string().contains("range_max"), "{err}");
        let err = g.integrate(Pose2::new(1e300, 0.0, 0.0), &[1.0], &[0.0], LIMITS, None).unwrap_err();
        assert!(err.to_string().contains("grid extent"), "{err}");
        assert_eq!(g.scans(), 0);
        g.integrate(Pose2::default(), &[1.0], &[0.0], LIMITS, None).expect("ok");
        let err = g.integrate(Pose2::new(1e6, 0.0, 0.0), &[1.0], &[0.0], LIMITS, None).unwrap_err();
        assert!(err.to_string().contains("grid size"), "{err}");
        assert_eq!(g.scans(), 1);
        for (cfg, field) in [
            (GridConfig { resolution: 0.0, ..GridConfig::default() }, "grid.resolution"),
            (GridConfig { log_odds_hit: -1.0, ..GridConfig::default() }, "grid.log_odds_hit"),
            (GridConfig { log_odds_miss: 0.5, ..GridConfig::default() }, "grid.log_odds_miss"),
            (GridConfig { clamp_min: 1.0, ..GridConfig::default() }, "grid.clamp_min"),
            (GridConfig { clamp_max: f32::NAN, ..GridConfig::default() }, "grid.clamp_max"),
            (GridConfig { max_free_range: -1.0, ..GridConfig::default() }, "grid.max_free_range"),
            (GridConfig { free_threshold: 0.0, ..GridConfig::default() }, "grid.free_threshold"),
            (GridConfig { occupied_threshold: 0.2, ..GridConfig::default() }, "grid.occupied_threshold"),
        ] {
            let err = OccupancyGrid::with_config(cfg).unwrap_err();
            assert!(err.to_string().contains(field), "{err}");
        }
    }

    #[test]
    fn defaults_are_the_documented_values() {
        let c = GridConfig::default();
        assert!((c.log_odds_hit - 0.8473).abs() < 1e-4);
        assert!((c.log_odds_miss + 0.4055).abs() < 1e-4);
        assert_eq!((c.clamp_min, c.clamp_max), (-5.0, 5.0));
        assert_eq!(c.resolution, 0.05);
        assert!((probability(log_odds(0.3)) - 0.3).abs() < 1e-12);
        assert_eq!(probability(1e9), 1.0);
        assert_eq!(probability(-1e9), 0.0);
    }

    /// Release-mode timing: `cargo test --release -p dynslam-core grid::tests::timing -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn timing_720_beams() {
        // The busy-hall geometry: a 30 m × 20 m hall, 720 beams over 360°, ranges up to ~26 m.
        let mut g = OccupancyGrid::new(0.05).expect("valid");
        let room = [-15.0, 15.0, -10.0, 10.0];
        let scans: Vec<_> = (0..20)
            .map(|k| {
                let x = -10.0 + k as f64;
                (x, box_scan(x, -5.0, room, 720))
            })
            .collect();
        let mut visits = 0i64;
        for (x, (r, a)) in &scans {
            for (&r, &a) in r.iter().zip(a) {
                let (s, c) = a.sin_cos();
                let cellx = |v: f64| (v / 0.05).floor() as i64;
                visits += (cellx(x + r * c) - cellx(*x)).abs() + (cellx(-5.0 + r * s) - cellx(-5.0)).abs();
            }
        }
        // Batches of 50 scans; the fastest batch is the least disturbed by other processes.
        let mut per_batch = Vec::new();
        for batch in 0..40 {
            let t = std::time::Instant::now();
            for i in 0..50 {
                let (x, (r, a)) = &scans[(batch * 50 + i) % scans.len()];
                g.integrate(Pose2::new(*x, -5.0, 0.0), r, a, LIMITS, None).expect("ok");
            }
            per_batch.push(t.elapsed().as_secs_f64() / 50.0);
        }
        per_batch.sort_by(f64::total_cmp);
        println!(
            "grid {}x{}: 720-beam scan min {:.1} us, median {:.1} us (~{} cell visits per scan)",
            g.width(),
            g.height(),
            per_batch[0] * 1e6,
            per_batch[per_batch.len() / 2] * 1e6,
            visits / scans.len() as i64
        );
    }

    mod props {
        use super::*;
        use proptest::prelude::*;

        fn range() -> impl Strategy<Value = f64> {
            prop_oneof![
                8 => 0.0f64..40.0,
                1 => Just(f64::NAN),
                1 => Just(f64::INFINITY),
                1 => Just(-1.0),
                1 => Just(30.0),
            ]
        }

        proptest! {
            #![proptest_config(ProptestConfig::with_cases(64))]
            #[test]
            fn random_scans_keep_probabilities_in_range(
                scans in proptest::collection::vec(
                    (-20.0f64..20.0, -20.0f64..20.0, -7.0f64..7.0,
                     proptest::collection::vec((range(), -4.0f64..4.0, any::<bool>()), 0..80)),
                    1..6),
                res in 0.02f64..0.5,
                fixed in any::<bool>(),
            ) {
                let cfg = GridConfig::with_resolution(res);
                let mut g = if fixed {
                    OccupancyGrid::with_bounds(cfg, Point2::new(-10.0, -10.0), (20.0 / res) as usize + 1, (20.0 / res) as usize + 1).unwrap()
                } else {
                    OccupancyGrid::with_config(cfg).unwrap()
                };
                for (x, y, th, beams) in scans {
                    let ranges: Vec<f64> = beams.iter().map(|b| b.0).collect();
                    let angles: Vec<f64> = beams.iter().map(|b| b.1).collect();
                    let ex: Vec<bool> = beams.iter().map(|b| b.2).collect();
                    g.integrate(Pose2::new(x, y, th), &ranges, &angles, LIMITS, Some(&ex)).unwrap();
                }
                prop_assert_eq!(g.log_odds().len(), g.width() * g.height());
                for &l in g.log_odds() {
                    prop_assert!(l.is_finite() && l >= cfg.clamp_min && l <= cfg.clamp_max);
                }
                for p in g.probabilities() {
                    prop_assert!(p.is_finite() && (0.0..=1.0).contains(&p));
                }
                prop_assert!(g.classify().iter().all(|&c| c == -1 || c == 0 || c == 100));
            }
        }
    }
}
