//! [`NavMap`]: the cost map the planner searches, built from an occupancy grid.
//!
//! # Layers
//! - **Static**: the exact Euclidean distance `d` from each cell centre to the nearest obstacle
//!   cell centre ([`distance_transform`](super::distance::distance_transform)); the cost of `d` is given by
//!   [`NavConfig`] (lethal within the robot radius, `exp(−decay·(d − r))` out to the inflation
//!   radius). Obstacles are the occupied cells, plus the unknown ones under
//!   [`UnknownPolicy::Lethal`]; under [`UnknownPolicy::Cost`] unknown cells cost at least the
//!   given cost.
//! - **Dynamic**: [`NavMap::set_dynamic_objects`] stamps each object's disc at its current and
//!   predicted positions over a short horizon, inflated like a static obstacle but measured from
//!   the disc's edge; the previous stamps are removed first, so objects not passed again vanish
//!   from the map ([`DynamicLayer`](super::dynamic::DynamicLayer) handles expiry by time).
//!
//! The combined cost of a cell is the larger of the two. Entering a traversable cell of cost
//! `c` over a step of length `ℓ` costs `ℓ · (1 + cost_scale · c)`; see [`astar`](super::astar).

use nalgebra::Point2;

use crate::error::{finite, CoreError, Result};
use crate::grid::OccupancyGrid;
use crate::nav::astar::{AStar, GridCosts};
use crate::nav::config::{finite_at_least, out_of_range, NavConfig, UnknownPolicy};
use crate::nav::distance::squared_distance_transform;
use crate::nav::dynamic::{prediction_times, DynamicFootprint};

/// ROS value of an unknown cell.
pub const UNKNOWN: i8 = -1;
/// ROS value of a free cell.
pub const FREE: i8 = 0;
/// ROS value of an occupied cell.
pub const OCCUPIED: i8 = 100;

/// Most cells of a map [`NavMap::padded`] builds (4 · 10^7: a 316 m square at 5 cm).
pub const MAX_PADDED_CELLS: usize = 40_000_000;

/// A path planned by [`NavMap::plan`].
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Cells (ix, iy) from the start's cell to the goal's.
    pub cells: Vec<(usize, usize)>,
    /// World points of the path: the centres of `cells`.
    pub points: Vec<Point2<f64>>,
    /// Its cost in metres of free travel (length weighted by the cells' costs).
    pub cost: f64,
    /// Cells the search expanded.
    pub expanded: usize,
}

/// The navigation cost map; see the [module documentation](self).
#[derive(Debug, Clone)]
pub struct NavMap {
    config: NavConfig,
    width: usize,
    height: usize,
    resolution: f64,
    origin: Point2<f64>,
    classes: Vec<i8>,
    distance: Vec<f32>,
    static_cost: Vec<f32>,
    /// 1 where the static layer is lethal: what the velocity check keeps the robot out of.
    static_lethal: Vec<u8>,
    cost: Vec<f32>,
    weight: Vec<f32>,
    dynamic: Vec<bool>,
    dynamic_cells: Vec<u32>,
}

impl NavMap {
    /// The map of an occupancy grid, its cells classified by the grid's own thresholds
    /// ([`OccupancyGrid::classify`]).
    pub fn from_grid(grid: &OccupancyGrid, config: NavConfig) -> Result<Self> {
        Self::from_classes(&grid.classify(), grid.width(), grid.height(), grid.resolution(), grid.origin(), config)
    }

    /// The map of an occupancy grid grown with unknown cells to hold `include` (the goal, the
    /// robot) with `padding` m (finite, `>= 0`) of unknown space around them and around the
    /// grid: beyond the mapped area's edge lie frontiers, and goals beyond it can be planned to.
    /// See [`NavMap::padded`].
    pub fn from_grid_padded(grid: &OccupancyGrid, include: &[Point2<f64>], padding: f64, config: NavConfig) -> Result<Self> {
        Self::padded(&grid.classify(), grid.width(), grid.height(), grid.resolution(), grid.origin(), include, padding, config)
    }

    /// [`NavMap::from_classes`] of `values` grown with unknown cells, whole cells on every side,
    /// to cover the values' extent and every point of `include`, each with `padding` m
    /// (finite, `>= 0`) to spare. At most [`MAX_PADDED_CELLS`]: a goal typed far off the map
    /// is an error, not a request for gigabytes.
    #[allow(clippy::too_many_arguments)] // from_classes' inputs and the two of the padding
    pub fn padded(
        values: &[i8],
        width: usize,
        height: usize,
        resolution: f64,
        origin: Point2<f64>,
        include: &[Point2<f64>],
        padding: f64,
        config: NavConfig,
    ) -> Result<Self> {
        finite_at_least("padding", padding, 0.0, "a distance >= 0 m")?;
        finite("origin.x", origin.x)?;
        finite("origin.y", origin.y)?;
        finite_at_least("resolution", resolution, f64::MIN_POSITIVE, "a cell size > 0 m")?;
        let (mut lo, mut hi) = (origin, Point2::new(origin.x + width as f64 * resolution, origin.y + height as f64 * resolution));
        for (i, p) in include.iter().enumerate() {
            finite(&format!("include[{i}].x"), p.x)?;
            finite(&format!("include[{i}].y"), p.y)?;
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        // Cell offsets of the grown map's corners from the values' cell (0, 0).
        let x0 = ((lo.x - padding - origin.x) / resolution).floor();
        let y0 = ((lo.y - padding - origin.y) / resolution).floor();
        let x1 = ((hi.x + padding - origin.x) / resolution).ceil();
        let y1 = ((hi.y + padding - origin.y) / resolution).ceil();
        let cells = (x1 - x0) * (y1 - y0);
        // NaN where a far-off point overflows the cell counts.
        if cells.is_nan() || cells > MAX_PADDED_CELLS as f64 {
            return Err(CoreError::OutOfRange {
                field: "navigation map cells".into(),
                value: cells,
                expected: format!(
                    "at most {MAX_PADDED_CELLS}: the points to include lie too far from the mapped area ({} x {} cells of {resolution} m)",
                    x1 - x0,
                    y1 - y0
                ),
            });
        }
        if values.len() != width.saturating_mul(height) {
            return Err(CoreError::LengthMismatch {
                what: "navigation map",
                left_name: "width * height",
                left: width.saturating_mul(height),
                right_name: "values",
                right: values.len(),
            });
        }
        // Within the bound just checked, and x0, y0 <= 0 <= the values' extent <= x1, y1.
        let (left, bottom) = ((-x0) as usize, (-y0) as usize);
        // Never narrower than the values, whatever the rounding of far-off origins.
        let (w, h) = (((x1 - x0) as usize).max(left + width), ((y1 - y0) as usize).max(bottom + height));
        let mut grown = vec![UNKNOWN; w * h];
        for (row, src) in values.chunks_exact(width.max(1)).enumerate() {
            let start = (row + bottom) * w + left;
            grown[start..start + width].copy_from_slice(src);
        }
        let grown_origin = Point2::new(origin.x - left as f64 * resolution, origin.y - bottom as f64 * resolution);
        Self::from_classes(&grown, w, h, resolution, grown_origin, config)
    }

    /// The map of raw ROS occupancy values (row-major, row 0 at the bottom, `origin` the world
    /// position of the lower-left corner of cell (0, 0)): `-1` unknown, `0..=100` the occupancy
    /// in percent, classified with the config's thresholds. Other values are an error.
    pub fn from_classes(
        values: &[i8],
        width: usize,
        height: usize,
        resolution: f64,
        origin: Point2<f64>,
        config: NavConfig,
    ) -> Result<Self> {
        config.validate()?;
        finite("origin.x", origin.x)?;
        finite("origin.y", origin.y)?;
        finite_at_least("resolution", resolution, f64::MIN_POSITIVE, "a cell size > 0 m")?;
        if width == 0 || height == 0 {
            return Err(out_of_range("width", width.min(height) as f64, "a map of at least 1 x 1 cells"));
        }
        let n = width.saturating_mul(height);
        if n > crate::grid::MAX_CELLS {
            return Err(out_of_range("width * height", n as f64, "at most 2^28 cells"));
        }
        if values.len() != n {
            return Err(CoreError::LengthMismatch {
                what: "navigation map",
                left_name: "width * height",
                left: n,
                right_name: "values",
                right: values.len(),
            });
        }
        let mut classes = Vec::with_capacity(n);
        for (i, &v) in values.iter().enumerate() {
            let c = match v {
                -1 => UNKNOWN,
                0..=100 => {
                    let p = f64::from(v) / 100.0;
                    if p > config.occupied_threshold {
                        OCCUPIED
                    } else if p < config.free_threshold {
                        FREE
                    } else {
                        UNKNOWN
                    }
                }
                _ => {
                    return Err(out_of_range(&format!("values[{i}]"), v.into(), "-1 (unknown) or 0..=100"));
                }
            };
            classes.push(c);
        }
        let lethal_unknown = config.unknown == UnknownPolicy::Lethal;
        let obstacle: Vec<bool> =
            classes.iter().map(|&c| c == OCCUPIED || (c == UNKNOWN && lethal_unknown)).collect();
        // Distances in metres in f64 for the costs (a cell exactly at the robot radius is lethal),
        // stored as f32.
        let metres: Vec<f64> =
            squared_distance_transform(&obstacle, width, height).into_iter().map(|s| s.sqrt() * resolution).collect();
        let distance: Vec<f32> = metres.iter().map(|&d| d as f32).collect();
        let unknown_cost = match config.unknown {
            UnknownPolicy::Cost(c) => c as f32,
            _ => 0.0,
        };
        let small = small_blobs(&classes, width, height, config.small_obstacle_size / resolution);
        // Distance to the nearest small obstacle, less the berth: that is how near it counts.
        let small_metres: Vec<f64> = if config.small_obstacle_berth > 0.0 && small.iter().any(|&b| b) {
            squared_distance_transform(&small, width, height)
                .into_iter()
                .map(|s| s.sqrt() * resolution - config.small_obstacle_berth)
                .collect()
        } else {
            Vec::new()
        };
        let static_cost: Vec<f32> = metres
            .iter()
            .enumerate()
            .zip(&classes)
            .map(|((i, &d), &c)| {
                let d = small_metres.get(i).map_or(d, |&s| d.min(s));
                match config.inflation_cost(d) {
                    None => f32::INFINITY,
                    Some(k) if c == UNKNOWN => k.max(unknown_cost),
                    Some(k) => k,
                }
            })
            .collect();
        let weight = static_cost.iter().map(|&c| if c.is_finite() { config.weight(c) } else { f32::INFINITY }).collect();
        let static_lethal = static_cost.iter().map(|c| u8::from(c.is_infinite())).collect();
        Ok(Self {
            config,
            width,
            height,
            resolution,
            origin,
            classes,
            distance,
            cost: static_cost.clone(),
            static_cost,
            static_lethal,
            weight,
            dynamic: vec![false; n],
            dynamic_cells: Vec::new(),
        })
    }

    /// The parameters.
    pub fn config(&self) -> &NavConfig {
        &self.config
    }
    /// Cells along x.
    pub fn width(&self) -> usize {
        self.width
    }
    /// Cells along y.
    pub fn height(&self) -> usize {
        self.height
    }
    /// Cell side (m).
    pub fn resolution(&self) -> f64 {
        self.resolution
    }
    /// World position of the lower-left corner of cell (0, 0).
    pub fn origin(&self) -> Point2<f64> {
        self.origin
    }
    /// Cell classes, row-major: [`UNKNOWN`], [`FREE`] or [`OCCUPIED`].
    pub fn classes(&self) -> &[i8] {
        &self.classes
    }
    /// Distance (m) from each cell centre to the nearest static obstacle cell centre
    /// (`+inf` when the map has none).
    pub fn distances(&self) -> &[f32] {
        &self.distance
    }
    /// Combined cost of each cell: `[0, 1]` traversable, `+inf` lethal.
    pub fn costs(&self) -> &[f32] {
        &self.cost
    }
    /// Step weight of each cell, `1 + cost_scale · cost`, `+inf` lethal.
    pub fn weights(&self) -> &[f32] {
        &self.weight
    }
    /// Whether each cell is lethal (row-major).
    pub fn lethal_mask(&self) -> Vec<bool> {
        self.cost.iter().map(|c| c.is_infinite()).collect()
    }
    /// Whether each cell of the static layer (the map without dynamic objects) is lethal, 1 or
    /// 0, row-major.
    pub fn static_lethal(&self) -> &[u8] {
        &self.static_lethal
    }
    /// Cells currently stamped by dynamic objects.
    pub fn dynamic_cell_count(&self) -> usize {
        self.dynamic_cells.len()
    }

    /// The cell holding world point `p`, or `None` outside the map (or for a non-finite `p`).
    pub fn world_to_cell(&self, p: Point2<f64>) -> Option<(usize, usize)> {
        let fx = ((p.x - self.origin.x) / self.resolution).floor();
        let fy = ((p.y - self.origin.y) / self.resolution).floor();
        if fx >= 0.0 && fy >= 0.0 && fx < self.width as f64 && fy < self.height as f64 {
            Some((fx as usize, fy as usize))
        } else {
            None
        }
    }

    /// The cell holding `p`, or an error naming `field` if `p` is not finite or off the map.
    pub fn cell_of(&self, field: &str, p: Point2<f64>) -> Result<(usize, usize)> {
        finite(&format!("{field}.x"), p.x)?;
        finite(&format!("{field}.y"), p.y)?;
        self.world_to_cell(p).ok_or_else(|| {
            let (x1, y1) = (
                self.origin.x + self.width as f64 * self.resolution,
                self.origin.y + self.height as f64 * self.resolution,
            );
            let off_x = p.x < self.origin.x || p.x >= x1;
            CoreError::OutOfRange {
                field: format!("{field}.{}", if off_x { "x" } else { "y" }),
                value: if off_x { p.x } else { p.y },
                expected: format!(
                    "a point on the map [{:.3}, {x1:.3}) x [{:.3}, {y1:.3})",
                    self.origin.x, self.origin.y
                ),
            }
        })
    }

    /// World position of the centre of cell (ix, iy).
    pub fn cell_to_world(&self, ix: usize, iy: usize) -> Point2<f64> {
        Point2::new(
            self.origin.x + (ix as f64 + 0.5) * self.resolution,
            self.origin.y + (iy as f64 + 0.5) * self.resolution,
        )
    }

    /// Whether cell (ix, iy) is on the map and lethal.
    pub fn is_lethal_cell(&self, ix: usize, iy: usize) -> bool {
        ix < self.width && iy < self.height && self.cost[iy * self.width + ix].is_infinite()
    }

    /// Whether the robot may stand at `p`: on the map and not lethal. An error if `p` is not
    /// finite; `false` off the map.
    pub fn is_free(&self, p: Point2<f64>) -> Result<bool> {
        finite("point.x", p.x)?;
        finite("point.y", p.y)?;
        Ok(self.world_to_cell(p).is_some_and(|(ix, iy)| !self.is_lethal_cell(ix, iy)))
    }

    /// The index of the first of `points` where the robot may not stand (off the map or
    /// lethal, dynamic objects included), or `None` when it may stand at every one. Errors on
    /// a non-finite point, naming it.
    pub fn first_blocked(&self, points: &[Point2<f64>]) -> Result<Option<usize>> {
        for (i, &p) in points.iter().enumerate() {
            finite(&format!("points[{i}].x"), p.x)?;
            finite(&format!("points[{i}].y"), p.y)?;
            if !self.world_to_cell(p).is_some_and(|(ix, iy)| !self.is_lethal_cell(ix, iy)) {
                return Ok(Some(i));
            }
        }
        Ok(None)
    }

    /// The cheapest path from `start` to `goal` (world points) with `planner`'s buffers, or
    /// `None` when the goal is lethal or cannot be reached (see
    /// [`free_goal_near`](super::goal::free_goal_near) for a blocked goal). The robot may start
    /// on a lethal cell and step off it. Errors when a point is not finite or off the map.
    pub fn plan(&self, planner: &mut AStar, start: Point2<f64>, goal: Point2<f64>) -> Result<Option<Plan>> {
        let s = self.cell_of("start", start)?;
        let g = self.cell_of("goal", goal)?;
        Ok(planner.search(self, s, g)?.map(|p| Plan {
            points: p.cells.iter().map(|&(x, y)| self.cell_to_world(x, y)).collect(),
            cells: p.cells,
            cost: p.cost * self.resolution,
            expanded: p.expanded,
        }))
    }

    /// Removes every dynamic stamp, restoring the static costs.
    pub fn clear_dynamic_objects(&mut self) {
        for &i in &self.dynamic_cells {
            let i = i as usize;
            self.cost[i] = self.static_cost[i];
            self.weight[i] = self.static_weight(i);
            self.dynamic[i] = false;
        }
        self.dynamic_cells.clear();
    }

    /// The step weight of cell `i` in the static layer (the map without dynamic objects);
    /// infinite where that layer is lethal. `i` must be a cell of the map.
    pub(crate) fn static_weight_of(&self, i: usize) -> f64 {
        self.static_weight(i) as f64
    }

    fn static_weight(&self, i: usize) -> f32 {
        let c = self.static_cost[i];
        if c.is_finite() {
            self.config.weight(c)
        } else {
            f32::INFINITY
        }
    }

    /// Replaces the dynamic layer by `objects`, each stamped at its positions after
    /// `0, step_s, 2·step_s, …` up to `horizon_s` seconds at its velocity. A cell is lethal
    /// within `robot_radius` of an object's disc and costs `exp(−decay·(d − robot_radius))` out
    /// to `inflation_radius` from it (`d` from the disc's edge). Everything is checked before
    /// anything changes. Returns the number of cells stamped.
    pub fn set_dynamic_objects(&mut self, objects: &[DynamicFootprint], horizon_s: f64, step_s: f64) -> Result<usize> {
        for (k, o) in objects.iter().enumerate() {
            o.validate(k)?;
        }
        let times = prediction_times(horizon_s, step_s)?;
        self.clear_dynamic_objects();
        let (res, ox, oy) = (self.resolution, self.origin.x, self.origin.y);
        let reach_extra = self.config.inflation_radius;
        for o in objects {
            let reach = o.radius + reach_extra;
            for &t in &times {
                let p = o.position_at(t);
                let span = |lo: f64, hi: f64, n: usize| -> Option<(usize, usize)> {
                    let a = (lo / res - 0.5).floor().max(0.0);
                    let b = (hi / res - 0.5).ceil().min(n as f64 - 1.0);
                    (a <= b).then_some((a as usize, b as usize))
                };
                let (Some((x0, x1)), Some((y0, y1))) =
                    (span(p.x - reach - ox, p.x + reach - ox, self.width), span(p.y - reach - oy, p.y + reach - oy, self.height))
                else {
                    continue;
                };
                for iy in y0..=y1 {
                    let cy = oy + (iy as f64 + 0.5) * res;
                    for ix in x0..=x1 {
                        let cx = ox + (ix as f64 + 0.5) * res;
                        let d = ((cx - p.x).hypot(cy - p.y) - o.radius).max(0.0);
                        if d > reach_extra {
                            continue;
                        }
                        let c = self.config.inflation_cost(d).unwrap_or(f32::INFINITY);
                        let i = iy * self.width + ix;
                        if c > self.cost[i] {
                            self.cost[i] = c;
                            self.weight[i] = if c.is_finite() { self.config.weight(c) } else { f32::INFINITY };
                        }
                        if !self.dynamic[i] {
                            self.dynamic[i] = true;
                            self.dynamic_cells.push(i as u32);
                        }
                    }
                }
            }
        }
        Ok(self.dynamic_cells.len())
    }
}

impl GridCosts for NavMap {
    #[inline]
    fn width(&self) -> usize {
        self.width
    }
    #[inline]
    fn height(&self) -> usize {
        self.height
    }
    #[inline]
    fn blocked(&self, i: usize) -> bool {
        self.weight[i] == f32::INFINITY
    }
    #[inline]
    fn weight(&self, i: usize) -> f64 {
        self.weight[i] as f64
    }
}

/// Occupied cells in 8-connected blobs whose bounding box is at most `max_cells` cells along x
/// and along y (none when `max_cells` < 1).
fn small_blobs(classes: &[i8], width: usize, height: usize, max_cells: f64) -> Vec<bool> {
    let mut small = vec![false; classes.len()];
    if max_cells.is_nan() || max_cells < 1.0 {
        return small;
    }
    let mut seen = vec![false; classes.len()];
    let mut blob = Vec::new();
    let mut stack = Vec::new();
    for start in 0..classes.len() {
        if seen[start] || classes[start] != OCCUPIED {
            continue;
        }
        seen[start] = true;
        stack.push(start);
        blob.clear();
        let (mut x0, mut x1, mut y0, mut y1) = (usize::MAX, 0, usize::MAX, 0);
        while let Some(i) = stack.pop() {
            blob.push(i);
            let (x, y) = (i % width, i / width);
            (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
            for ny in y.saturating_sub(1)..=(y + 1).min(height - 1) {
                for nx in x.saturating_sub(1)..=(x + 1).min(width - 1) {
                    let j = ny * width + nx;
                    if !seen[j] && classes[j] == OCCUPIED {
                        seen[j] = true;
                        stack.push(j);
                    }
                }
            }
        }
        if ((x1 - x0 + 1) as f64) <= max_cells && ((y1 - y0 + 1) as f64) <= max_cells {
            for &i in &blob {
                small[i] = true;
            }
        }
    }
    small
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use nalgebra::Vector2;

    /// A `w × h` map at 0.1 m from rows of text (top row first): `#` occupied, `?` unknown,
    /// anything else free.
    pub(crate) fn map_from(rows: &[&str], config: NavConfig) -> NavMap {
        let h = rows.len();
        let w = rows[0].len();
        let mut v = vec![0i8; w * h];
        for (r, row) in rows.iter().enumerate() {
            for (x, ch) in row.chars().enumerate() {
                let iy = h - 1 - r;
                v[iy * w + x] = match ch {
                    '#' => 100,
                    '?' => -1,
                    _ => 0,
                };
            }
        }
        NavMap::from_classes(&v, w, h, 0.1, Point2::new(0.0, 0.0), config).expect("valid map")
    }

    #[test]
    fn a_padded_map_holds_the_grid_and_the_points_with_unknown_space_around() {
        let c = NavConfig::default();
        // 2 x 2 cells of 0.25 m at the origin: free, occupied / free, free (row 0 first).
        let values = [0, 100, 0, 0];
        let m = NavMap::padded(&values, 2, 2, 0.25, Point2::origin(), &[Point2::new(1.0, -1.0)], 0.5, c).expect("ok");
        assert_eq!((m.width(), m.height()), (8, 10));
        assert_eq!(m.origin(), Point2::new(-0.5, -1.5));
        let class = |ix: usize, iy: usize| m.classes()[iy * m.width() + ix];
        assert_eq!((class(2, 6), class(3, 6), class(2, 7), class(3, 7)), (FREE, OCCUPIED, FREE, FREE));
        assert_eq!(m.classes().iter().filter(|&&v| v == UNKNOWN).count(), 8 * 10 - 4);
        // The same cells of the world as the unpadded map.
        assert_eq!(m.world_to_cell(Point2::new(0.3, 0.1)), Some((3, 6)));
        // Nothing to include and no padding: the values as they are.
        let bare = NavMap::padded(&values, 2, 2, 0.25, Point2::origin(), &[], 0.0, c).expect("ok");
        assert_eq!((bare.width(), bare.height(), bare.classes()), (2, 2, &[0i8, 100, 0, 0][..]));
        assert_eq!(bare.static_lethal().iter().filter(|&&l| l == 1).count(), bare.lethal_mask().iter().filter(|&&l| l).count());
        let far = NavMap::padded(&values, 2, 2, 0.25, Point2::origin(), &[Point2::new(1e9, 0.0)], 0.5, c).expect_err("far");
        assert!(far.to_string().contains("too far from the mapped area"), "{far}");
        for (include, padding, field) in [
            (Point2::new(f64::NAN, 0.0), 0.5, "include[0].x"),
            (Point2::new(0.0, 0.0), -1.0, "padding"),
            (Point2::new(0.0, 0.0), f64::INFINITY, "padding"),
        ] {
            let err = NavMap::padded(&values, 2, 2, 0.25, Point2::origin(), &[include], padding, c).expect_err("bad");
            assert!(err.to_string().contains(field), "{err}");
        }
        assert!(NavMap::padded(&values[..3], 2, 2, 0.25, Point2::origin(), &[], 0.5, c).is_err());
        // The occupied cell is lethal, the unknown ones around it cost but are not.
        let at = |x: f64, y: f64| Point2::new(x, y);
        assert_eq!(m.first_blocked(&[at(-0.4, -1.4), at(0.3, 0.1), at(0.05, 0.05)]), Ok(Some(1)));
        assert_eq!(m.first_blocked(&[at(-0.4, -1.4), at(9.0, 0.0)]), Ok(Some(1)), "off the map");
        assert_eq!(m.first_blocked(&[at(-0.4, -1.4)]), Ok(None));
        assert!(m.first_blocked(&[at(0.0, f64::NAN)]).unwrap_err().to_string().contains("points[0].y"));
    }

    fn small() -> NavConfig {
        NavConfig { robot_radius: 0.1, inflation_radius: 0.35, ..NavConfig::default() }
    }

    #[test]
    fn inflation_is_lethal_inside_the_radius_and_falls_off() {
        let mut v = vec![0i8; 21 * 21];
        v[10 * 21 + 10] = 100;
        let m = NavMap::from_classes(&v, 21, 21, 0.1, Point2::new(-1.05, -1.05), small()).expect("valid");
        let c = |ix: usize| m.costs()[10 * 21 + ix];
        assert!(c(10).is_infinite() && c(11).is_infinite(), "obstacle and 0.1 m: lethal");
        assert!(c(12) > c(13) && c(13) > 0.0, "0.2 m costs more than 0.3 m");
        assert_eq!(c(14), 0.0, "0.4 m: beyond the inflation radius");
        assert!((c(12) - (-0.5f32).exp()).abs() < 1e-6);
        assert!((m.distances()[10 * 21 + 13] - 0.3).abs() < 1e-6);
        assert!(m.is_lethal_cell(10, 11) && !m.is_lethal_cell(10, 13) && !m.is_lethal_cell(99, 0));
        assert_eq!(m.lethal_mask().iter().filter(|&&l| l).count(), 5, "the obstacle and its 4 neighbours");
        assert!(m.is_free(Point2::new(0.5, 0.5)).expect("finite"));
        assert!(!m.is_free(Point2::new(0.0, 0.0)).expect("finite"));
        assert!(!m.is_free(Point2::new(50.0, 0.0)).expect("finite"), "off the map");
        assert!(m.is_free(Point2::new(f64::NAN, 0.0)).is_err());
    }

    #[test]
    fn small_obstacles_get_the_extra_berth_and_walls_do_not() {
        // A wall along the bottom and a 0.2 m blob (a person's legs) above it.
        let rows = [
            "..............................",
            "..............................",
            "..............................",
            "..............................",
            "..............##..............",
            "..............##..............",
            "..............................",
            "..............................",
            "..............................",
            "..............................",
            "##############################",
        ];
        let cfg = NavConfig { robot_radius: 0.3, inflation_radius: 0.8, ..NavConfig::default() };
        let plain = map_from(&rows, cfg);
        let bertha = map_from(&rows, NavConfig { small_obstacle_size: 0.45, small_obstacle_berth: 0.2, ..cfg });
        // 0.4 m above the blob: clear plainly, lethal with the berth (0.4 <= 0.3 + 0.2).
        assert!(!plain.is_lethal_cell(14, 10) && bertha.is_lethal_cell(14, 10));
        // 0.4 m above the wall and far from the blob: the same cost.
        let wall_side = 4 * 30 + 2;
        assert_eq!(plain.costs()[wall_side], bertha.costs()[wall_side]);
        // Costs farther out grow too: the blob counts 0.2 m nearer.
        assert!(bertha.costs()[10 * 30 + 20] > plain.costs()[10 * 30 + 20]);
        // A blob wider than the size is a wall: no berth.
        let wide = map_from(&rows, NavConfig { small_obstacle_size: 0.15, small_obstacle_berth: 0.2, ..cfg });
        assert_eq!(wide.costs(), plain.costs());
    }

    #[test]
    fn unknown_policy_decides_unknown_cells() {
        let rows = ["....???", "....???", "....???"];
        let free = map_from(&rows, NavConfig { unknown: UnknownPolicy::Free, ..small() });
        let lethal = map_from(&rows, NavConfig { unknown: UnknownPolicy::Lethal, ..small() });
        let cost = map_from(&rows, NavConfig { unknown: UnknownPolicy::Cost(0.4), ..small() });
        let i = 7 + 5; // row 1, column 5
        assert_eq!(free.costs()[i], 0.0);
        assert!(lethal.costs()[i].is_infinite());
        assert!(lethal.costs()[7 + 3].is_infinite(), "inflated into known free space");
        assert!((cost.costs()[i] - 0.4).abs() < 1e-6);
        assert_eq!(cost.costs()[7], 0.0);
        // Raw percentages use the thresholds: 50 is unknown, 20 free, 70 occupied.
        let m = NavMap::from_classes(&[50, 20, 70, -1], 4, 1, 0.1, Point2::origin(), small()).expect("valid");
        assert_eq!(m.classes(), &[UNKNOWN, FREE, OCCUPIED, UNKNOWN]);
    }

    #[test]
    fn plans_go_around_a_wall_and_never_through_lethal_cells() {
        let rows = [
            "..........",
            "..........",
            "....#.....",
            "....#.....",
            "....#.....",
            "....#.....",
            "....#.....",
            "..........",
        ];
        let m = map_from(&rows, NavConfig { robot_radius: 0.0, inflation_radius: 0.0, ..NavConfig::default() });
        let mut a = AStar::new();
        let p = m.plan(&mut a, Point2::new(0.15, 0.35), Point2::new(0.85, 0.35)).expect("on map").expect("path");
        assert!(p.cells.iter().all(|&(x, y)| !m.is_lethal_cell(x, y)));
        assert!(p.cost > 0.7 + 1e-9, "detour longer than the straight line: {}", p.cost);
        assert_eq!(p.points.len(), p.cells.len());
        assert_eq!(p.cells[0], (1, 3));
        let err = m.plan(&mut a, Point2::new(f64::NAN, 0.0), Point2::new(0.5, 0.5)).expect_err("NaN");
        assert!(err.to_string().contains("start.x"), "{err}");
        let err = m.plan(&mut a, Point2::new(0.5, 0.5), Point2::new(0.5, 9.0)).expect_err("off");
        assert!(err.to_string().contains("goal.y"), "{err}");
        assert_eq!(m.plan(&mut a, Point2::new(0.15, 0.35), Point2::new(0.45, 0.35)).expect("on map"), None, "goal on the wall");
    }

    #[test]
    fn dynamic_objects_block_a_corridor_and_are_replaced() {
        let rows = [
            "####################",
            "....................",
            "....................",
            "....................",
            "####################",
        ];
        let cfg = NavConfig { robot_radius: 0.05, inflation_radius: 0.1, ..NavConfig::default() };
        let mut m = map_from(&rows, cfg);
        let mut a = AStar::new();
        let (s, g) = (Point2::new(0.05, 0.25), Point2::new(1.95, 0.25));
        assert!(m.plan(&mut a, s, g).expect("on map").is_some());
        let person = DynamicFootprint::new(Point2::new(1.0, 0.25), 0.1, Vector2::zeros());
        let stamped = m.set_dynamic_objects(&[person], 0.0, 0.1).expect("valid");
        assert!(stamped > 0);
        assert!(m.plan(&mut a, s, g).expect("on map").is_none(), "the person fills the corridor");
        // Walking away along +x: its predicted positions are stamped too.
        let walker = DynamicFootprint::new(Point2::new(0.5, 0.25), 0.05, Vector2::new(1.0, 0.0));
        m.set_dynamic_objects(&[walker], 0.5, 0.1).expect("valid");
        assert!(m.is_lethal_cell(10, 2), "predicted at x = 1.0 after 0.5 s");
        assert!(!m.is_lethal_cell(15, 2));
        m.clear_dynamic_objects();
        assert_eq!(m.costs(), &m.static_cost[..]);
        assert_eq!(m.dynamic_cell_count(), 0);
        let bad = DynamicFootprint::new(Point2::new(0.5, 0.25), -1.0, Vector2::zeros());
        let err = m.set_dynamic_objects(&[person, bad], 0.5, 0.1).expect_err("negative radius");
        assert!(err.to_string().contains("objects[1].radius"), "{err}");
        assert_eq!(m.dynamic_cell_count(), 0, "nothing changed");
        let off = DynamicFootprint::new(Point2::new(500.0, 0.25), 0.2, Vector2::zeros());
        assert_eq!(m.set_dynamic_objects(&[off], 1.0, 0.1), Ok(0), "off the map: nothing stamped");
    }

    #[test]
    fn bad_maps_are_errors() {
        let c = NavConfig::default();
        let o = Point2::origin();
        assert!(NavMap::from_classes(&[0; 4], 2, 3, 0.1, o, c).is_err());
        assert!(NavMap::from_classes(&[], 0, 0, 0.1, o, c).is_err());
        let err = NavMap::from_classes(&[0; 4], 2, 2, f64::NAN, o, c).expect_err("NaN");
        assert!(err.to_string().contains("resolution"), "{err}");
        let err = NavMap::from_classes(&[0, 0, 101, 0], 2, 2, 0.1, o, c).expect_err("101");
        assert!(err.to_string().contains("values[2]"), "{err}");
        let err = NavMap::from_classes(&[0; 4], 2, 2, 0.1, Point2::new(f64::INFINITY, 0.0), c).expect_err("inf");
        assert!(err.to_string().contains("origin.x"), "{err}");
        let err = NavMap::from_classes(&[0; 4], 2, 2, 0.1, o, NavConfig { robot_radius: -1.0, ..c }).expect_err("cfg");
        assert!(err.to_string().contains("nav.robot_radius"), "{err}");
        let mut g = OccupancyGrid::with_bounds(Default::default(), Point2::new(-1.0, -1.0), 40, 40).expect("valid");
        g.integrate(crate::Pose2::default(), &[0.8], &[0.0], crate::RangeLimits { min: 0.1, max: 10.0 }, None).expect("ok");
        let m = NavMap::from_grid(&g, NavConfig::default()).expect("valid");
        assert_eq!((m.width(), m.height()), (40, 40));
        assert!(m.is_lethal_cell(35, 20), "the beam's end cell");
    }
}
