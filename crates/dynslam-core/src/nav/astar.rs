//! Grid A* and Dijkstra: 8-connected, octile heuristic, no corner cutting, optimal costs.
//!
//! # Moves and costs
//! From a cell the planner steps to its 8 neighbours: orthogonal steps have length 1,
//! diagonal ones √2 (in cells). Entering cell `j` costs `length · weight(j)`, with weights
//! `>= 1` ([`GridCosts`]); the start cell's own weight is never paid, so a robot that stands on a
//! blocked cell can still step off it. A diagonal step is allowed only when both orthogonal
//! cells beside it are traversable: a path never cuts the corner of a blocked cell, nor squeezes
//! between two blocked cells that touch at a corner.
//!
//! # Search
//! The octile distance `max(dx, dy) + (√2 − 1)·min(dx, dy)` is the exact cost on an empty grid
//! of weight 1, so it is admissible and consistent for weights `>= 1`: the first time a cell is
//! taken off the open list its cost is final and it is never expanded again, and the f-values
//! taken off come in non-decreasing order. The open list exploits that order: it is a radix
//! heap over the bit patterns of the `f64` keys (exact, O(1) push), not a binary heap. On the
//! 1000 × 1000 cluttered bench grid a `std::collections::BinaryHeap` of (f, g, cell) entries took
//! 28 ms a query, the radix heap 8 to 9.5 ms, both with the same expansions (`benches/README.md`).
//! Stale entries need no check: a cell's latest entry has its smallest key and pops first.
//!
//! # Memory
//! [`AStar`] keeps, per cell, its cost (`f64`) and a one-byte stamp, plus the open list, between
//! queries. A cost is valid only if the cell's stamp belongs to the current query, so a query
//! touches only the cells it reaches instead of clearing 10⁶ of them; the stamps are cleared once
//! every 126 queries. No parent is stored: the path is traced back from the goal through the
//! neighbour whose cost plus the step equals the cell's own (the very sum the search computed),
//! which keeps the per-cell record at 9 bytes, the hot stamps in 1 MB for a 10⁶-cell grid.

use crate::error::{CoreError, Result};

/// √2, the length of a diagonal step.
pub const SQRT2: f64 = std::f64::consts::SQRT_2;

/// The octile distance between two cells: the cost of the shortest 8-connected path on an
/// empty grid of weight 1.
pub fn octile(dx: usize, dy: usize) -> f64 {
    let (lo, hi) = if dx < dy { (dx, dy) } else { (dy, dx) };
    hi as f64 + (SQRT2 - 1.0) * lo as f64
}

/// A grid the planner can search: its size, and the weight of entering each cell.
pub trait GridCosts {
    /// Cells along x.
    fn width(&self) -> usize;
    /// Cells along y.
    fn height(&self) -> usize;
    /// Whether cell `i` (row-major, `iy * width + ix`) can never be entered.
    fn blocked(&self, i: usize) -> bool;
    /// The weight (`>= 1`, finite) of entering traversable cell `i`: a step of length `ℓ` into
    /// it costs `ℓ · weight`. Only called on cells that are not [`blocked`](Self::blocked).
    fn weight(&self, i: usize) -> f64;
}

fn check_dims(width: usize, height: usize, len: usize, what: &'static str) -> Result<()> {
    if width == 0 || height == 0 {
        return Err(CoreError::OutOfRange {
            field: format!("{what}.width"),
            value: width.min(height) as f64,
            expected: "a grid of at least 1 x 1 cells".into(),
        });
    }
    let cells = width.saturating_mul(height);
    if cells >= u32::MAX as usize {
        return Err(CoreError::OutOfRange {
            field: format!("{what}.size"),
            value: cells as f64,
            expected: "fewer than 2^32 - 1 cells".into(),
        });
    }
    if cells != len {
        return Err(CoreError::LengthMismatch {
            what,
            left_name: "width * height",
            left: cells,
            right_name: "cells",
            right: len,
        });
    }
    Ok(())
}

/// A binary grid: cell `i` is blocked when `cells[i] != 0`, else it has weight 1.
#[derive(Debug, Clone, Copy)]
pub struct BinaryGrid<'a> {
    width: usize,
    height: usize,
    cells: &'a [u8],
}

impl<'a> BinaryGrid<'a> {
    /// A `width × height` view of row-major `cells`; an error if the sizes do not agree.
    pub fn new(width: usize, height: usize, cells: &'a [u8]) -> Result<Self> {
        check_dims(width, height, cells.len(), "binary grid")?;
        Ok(Self { width, height, cells })
    }
}

impl GridCosts for BinaryGrid<'_> {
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
        self.cells[i] != 0
    }
    #[inline]
    fn weight(&self, _i: usize) -> f64 {
        1.0
    }
}

/// A weighted grid: cell `i` has weight `weights[i]` (`>= 1`), or is blocked when it is `+inf`.
#[derive(Debug, Clone, Copy)]
pub struct WeightGrid<'a> {
    width: usize,
    height: usize,
    weights: &'a [f32],
}

impl<'a> WeightGrid<'a> {
    /// A `width × height` view of row-major `weights`; an error if the sizes do not agree or a
    /// weight is NaN or below 1.
    pub fn new(width: usize, height: usize, weights: &'a [f32]) -> Result<Self> {
        check_dims(width, height, weights.len(), "weight grid")?;
        if let Some((i, &w)) = weights.iter().enumerate().find(|(_, w)| w.is_nan() || **w < 1.0) {
            return Err(CoreError::OutOfRange {
                field: format!("weights[{i}]"),
                value: w.into(),
                expected: "a weight >= 1, or +inf for a blocked cell".into(),
            });
        }
        Ok(Self { width, height, weights })
    }

}

impl GridCosts for WeightGrid<'_> {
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
        self.weights[i] == f32::INFINITY
    }
    #[inline]
    fn weight(&self, i: usize) -> f64 {
        self.weights[i] as f64
    }
}

/// A path found by [`AStar::search`].
#[derive(Debug, Clone, PartialEq)]
pub struct GridPath {
    /// Cells (ix, iy) from start to goal, both included.
    pub cells: Vec<(usize, usize)>,
    /// Its cost, in cells (a step of length ℓ into a cell of weight w costs ℓ·w).
    pub cost: f64,
    /// Cells expanded by the search.
    pub expanded: usize,
}

/// The open list: a radix heap (Ahuja, Mehlhorn, Orlin & Tarjan, 1990) over the bit patterns
/// of non-negative `f64` keys, whose integer order is the order of the numbers.
///
/// A radix heap needs monotone keys: no key pushed is below the last one popped. A* with a
/// consistent heuristic pops f-values in non-decreasing order, and Dijkstra g-values; keys that
/// rounding puts an ulp below the last pop are raised to it (a change of ~1e-16 relative). A
/// push is O(1) and a pop amortised O(log of the key range); entries of equal key leave last in,
/// first out, which favours the cells pushed last — the ones farther along the path.
#[derive(Debug, Clone)]
struct RadixHeap {
    buckets: Vec<Vec<(u64, u32)>>,
    /// Bit `b − 1` is set when bucket `b` (1..=64) holds entries.
    nonempty: u64,
    last: u64,
    len: usize,
}

impl Default for RadixHeap {
    fn default() -> Self {
        Self { buckets: vec![Vec::new(); 65], nonempty: 0, last: 0, len: 0 }
    }
}

impl RadixHeap {
    #[inline]
    fn bucket(x: u64) -> usize {
        (64 - x.leading_zeros()) as usize
    }

    fn clear(&mut self) {
        self.buckets.iter_mut().for_each(Vec::clear);
        self.nonempty = 0;
        self.last = 0;
        self.len = 0;
    }

    #[inline]
    fn put(&mut self, key: u64, cell: u32) {
        let b = Self::bucket(key ^ self.last);
        self.buckets[b].push((key, cell));
        if b > 0 {
            self.nonempty |= 1 << (b - 1);
        }
    }

    #[inline]
    fn push(&mut self, key: u64, cell: u32) {
        self.put(key.max(self.last), cell);
        self.len += 1;
    }

    #[inline]
    fn pop(&mut self) -> Option<(u64, u32)> {
        if self.buckets[0].is_empty() {
            if self.nonempty == 0 {
                return None;
            }
            let b = self.nonempty.trailing_zeros() as usize + 1;
            self.nonempty &= !(1 << (b - 1));
            let mut items = std::mem::take(&mut self.buckets[b]);
            self.last = items.iter().map(|e| e.0).min().unwrap_or(self.last);
            for (key, cell) in items.drain(..) {
                // Every key of bucket b shares its bits above bit b-1 with the new minimum, so
                // it lands in a lower bucket and `items` is not pushed into.
                self.put(key, cell);
            }
            self.buckets[b] = items;
        }
        self.len -= 1;
        self.buckets[0].pop()
    }
}

const NO_GOAL: usize = usize::MAX;

/// A reusable A* / Dijkstra planner holding scratch buffers sized to the last grid it searched;
/// see the [module documentation](self).
#[derive(Debug, Clone, Default)]
pub struct AStar {
    g: Vec<f64>,
    stamp: Vec<u8>,
    heap: RadixHeap,
    width: usize,
    height: usize,
    start: usize,
    /// Stamp of cells reached in the current query; `open + 1` marks them closed.
    open: u8,
    expanded: usize,
}

impl AStar {
    /// A planner with no buffers yet; they are sized on the first query.
    pub fn new() -> Self {
        Self::default()
    }

    /// A planner with buffers for a `width × height` grid.
    pub fn with_size(width: usize, height: usize) -> Self {
        let mut a = Self::new();
        a.prepare(width, height);
        a
    }

    /// Cells expanded by the last query.
    pub fn expanded(&self) -> usize {
        self.expanded
    }

    fn prepare(&mut self, width: usize, height: usize) {
        let n = width * height;
        if self.g.len() != n {
            self.g = vec![0.0; n];
            self.stamp = vec![0; n];
            self.open = 0;
        }
        self.width = width;
        self.height = height;
        if self.open >= u8::MAX - 3 {
            self.stamp.fill(0);
            self.open = 0;
        }
        self.open += 2;
        self.heap.clear();
        self.expanded = 0;
    }

    fn cell_index<C: GridCosts>(costs: &C, field: &str, cell: (usize, usize)) -> Result<usize> {
        let (w, h) = (costs.width(), costs.height());
        if cell.0 >= w {
            return Err(CoreError::OutOfRange {
                field: format!("{field}.ix"),
                value: cell.0 as f64,
                expected: format!("a column in 0..{w}"),
            });
        }
        if cell.1 >= h {
            return Err(CoreError::OutOfRange {
                field: format!("{field}.iy"),
                value: cell.1 as f64,
                expected: format!("a row in 0..{h}"),
            });
        }
        Ok(cell.1 * w + cell.0)
    }

    fn check_grid<C: GridCosts>(costs: &C) -> Result<()> {
        let (w, h) = (costs.width(), costs.height());
        let n = w.saturating_mul(h);
        if w == 0 || h == 0 || n >= u32::MAX as usize {
            return Err(CoreError::OutOfRange {
                field: "grid.size".into(),
                value: n as f64,
                expected: "between 1 and 2^32 - 2 cells".into(),
            });
        }
        Ok(())
    }

    /// The cheapest path from `start` to `goal` (cells `(ix, iy)`), or `None` when the goal is
    /// blocked or cannot be reached. Errors when a cell lies outside the grid.
    pub fn search<C: GridCosts>(
        &mut self,
        costs: &C,
        start: (usize, usize),
        goal: (usize, usize),
    ) -> Result<Option<GridPath>> {
        Self::check_grid(costs)?;
        let s = Self::cell_index(costs, "start", start)?;
        let g = Self::cell_index(costs, "goal", goal)?;
        self.prepare(costs.width(), costs.height());
        if costs.blocked(g) && s != g {
            return Ok(None);
        }
        if !self.run::<C, true>(costs, s, g, f64::INFINITY) {
            return Ok(None);
        }
        let cells = self.trace(costs, g);
        Ok(Some(GridPath { cells, cost: self.g[g], expanded: self.expanded }))
    }

    /// Dijkstra from `start` over every cell whose cost is at most `max_cost` (`f64::INFINITY`
    /// for all); afterwards [`cost_to`](Self::cost_to) and [`path_to`](Self::path_to) answer for
    /// every cell reached. Returns the number of cells reached.
    pub fn dijkstra<C: GridCosts>(&mut self, costs: &C, start: (usize, usize), max_cost: f64) -> Result<usize> {
        Self::check_grid(costs)?;
        if max_cost.is_nan() || max_cost < 0.0 {
            return Err(CoreError::OutOfRange {
                field: "max_cost".into(),
                value: max_cost,
                expected: ">= 0 (inf allowed)".into(),
            });
        }
        let s = Self::cell_index(costs, "start", start)?;
        self.prepare(costs.width(), costs.height());
        self.run::<C, false>(costs, s, NO_GOAL, max_cost);
        Ok(self.expanded)
    }

    /// The final cost of `cell` in the last query, if that query settled it (every cell of a
    /// [`dijkstra`](Self::dijkstra) within its bound; for [`search`](Self::search), the cells it
    /// expanded). `None` outside the grid or for cells not settled.
    pub fn cost_to(&self, cell: (usize, usize)) -> Option<f64> {
        if cell.0 >= self.width || cell.1 >= self.height {
            return None;
        }
        let i = cell.1 * self.width + cell.0;
        (*self.stamp.get(i)? == self.open + 1).then(|| self.g[i])
    }

    /// The cheapest path from the last query's start to `cell`, if [`cost_to`](Self::cost_to)
    /// knows it; `costs` must be the grid of that query.
    pub fn path_to<C: GridCosts>(&self, costs: &C, cell: (usize, usize)) -> Option<Vec<(usize, usize)>> {
        self.cost_to(cell)?;
        if costs.width() != self.width || costs.height() != self.height {
            return None;
        }
        Some(self.trace(costs, cell.1 * self.width + cell.0))
    }

    /// The path from the start to `goal`, traced back through, at each cell, the reached
    /// neighbour `p` (by an allowed move) minimising `g[p] + step · weight(cell)`: the cell's
    /// own cost for the neighbour it was reached from, so the traced path costs `g[goal]`.
    fn trace<C: GridCosts>(&self, costs: &C, goal: usize) -> Vec<(usize, usize)> {
        let (w, h) = (self.width, self.height);
        let open = self.open;
        let reached = |j: usize| self.stamp[j] == open || self.stamp[j] == open + 1;
        let free = |x: i64, y: i64| x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h && !costs.blocked(y as usize * w + x as usize);
        let mut out = vec![(goal % w, goal / w)];
        let mut i = goal;
        while i != self.start && out.len() <= self.g.len() {
            let (x, y) = ((i % w) as i64, (i / w) as i64);
            let wi = costs.weight(i);
            let mut best: Option<(f64, usize)> = None;
            for (dx, dy) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1), (-1, -1), (1, -1), (-1, 1), (1, 1)] {
                let (px, py) = (x + dx, y + dy);
                // The move p -> i must be allowed: p on the grid (the start may be blocked), and
                // for a diagonal both side cells free.
                if px < 0 || py < 0 || px as usize >= w || py as usize >= h {
                    continue;
                }
                let j = py as usize * w + px as usize;
                if !reached(j) || (j != self.start && costs.blocked(j)) {
                    continue;
                }
                let diagonal = dx != 0 && dy != 0;
                if diagonal && !(free(px, y) && free(x, py)) {
                    continue;
                }
                let via = self.g[j] + if diagonal { SQRT2 } else { 1.0 } * wi;
                if via == self.g[i] {
                    best = Some((via, j)); // the very sum the search made: the parent
                    break;
                }
                if via < self.g[i] + 1e-9 * self.g[i].max(1.0) && best.is_none_or(|(b, _)| via < b) {
                    best = Some((via, j));
                }
            }
            let Some((_, j)) = best else {
                break; // cannot happen: the cell was reached from one of its neighbours
            };
            out.push((j % w, j / w));
            i = j;
        }
        out.reverse();
        out
    }

    /// The search loop; `HEUR` selects A* (octile towards `goal`) or Dijkstra (no heuristic,
    /// stopping past `max_cost`). Returns whether `goal` was settled.
    fn run<C: GridCosts, const HEUR: bool>(&mut self, costs: &C, start: usize, goal: usize, max_cost: f64) -> bool {
        let (w, h) = (costs.width(), costs.height());
        let (gx, gy) = if HEUR { (goal % w, goal / w) } else { (0, 0) };
        let open = self.open;
        let closed = open + 1;
        self.start = start;
        let gs = &mut self.g[..];
        let stamps = &mut self.stamp[..];
        let heap = &mut self.heap;
        gs[start] = 0.0;
        stamps[start] = open;
        heap.push(0, start as u32);
        let mut expanded = 0usize;
        let mut found = false;

        let heuristic = |x: usize, y: usize| -> f64 {
            if HEUR {
                octile(x.abs_diff(gx), y.abs_diff(gy))
            } else {
                0.0
            }
        };

        // Keys pop in order, and a cell's latest entry has its smallest key: the first pop of a
        // cell settles it at its current cost, and later (stale) entries find it closed.
        while let Some((_, cell)) = heap.pop() {
            let i = cell as usize;
            if stamps[i] == closed {
                continue;
            }
            let g = gs[i];
            if !HEUR && g > max_cost {
                break;
            }
            stamps[i] = closed;
            expanded += 1;
            if i == goal {
                found = true;
                break;
            }
            let (x, y) = (i % w, i / w);
            let l = x > 0 && !costs.blocked(i - 1);
            let r = x + 1 < w && !costs.blocked(i + 1);
            let d = y > 0 && !costs.blocked(i - w);
            let u = y + 1 < h && !costs.blocked(i + w);

            macro_rules! relax {
                ($j:expr, $x:expr, $y:expr, $len:expr) => {{
                    let j: usize = $j;
                    let sj = stamps[j];
                    if sj != closed {
                        let cand = g + $len * costs.weight(j);
                        if sj != open || cand < gs[j] {
                            gs[j] = cand;
                            stamps[j] = open;
                            let f = cand + heuristic($x, $y);
                            heap.push(f.to_bits(), j as u32);
                        }
                    }
                }};
            }

            if l {
                relax!(i - 1, x - 1, y, 1.0);
            }
            if r {
                relax!(i + 1, x + 1, y, 1.0);
            }
            if d {
                relax!(i - w, x, y - 1, 1.0);
                if l && !costs.blocked(i - w - 1) {
                    relax!(i - w - 1, x - 1, y - 1, SQRT2);
                }
                if r && !costs.blocked(i - w + 1) {
                    relax!(i - w + 1, x + 1, y - 1, SQRT2);
                }
            }
            if u {
                relax!(i + w, x, y + 1, 1.0);
                if l && !costs.blocked(i + w - 1) {
                    relax!(i + w - 1, x - 1, y + 1, SQRT2);
                }
                if r && !costs.blocked(i + w + 1) {
                    relax!(i + w + 1, x + 1, y + 1, SQRT2);
                }
            }
        }
        self.expanded = expanded;
        found
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A plain Dijkstra written independently of [`AStar`]: an O(n²) scan for the cheapest open
    /// cell, the same moves and costs.
    fn reference(w: usize, h: usize, weights: &[f32], s: (usize, usize), t: (usize, usize)) -> Option<f64> {
        let blocked = |x: i64, y: i64| x < 0 || y < 0 || x >= w as i64 || y >= h as i64 || weights[y as usize * w + x as usize].is_infinite();
        let mut dist = vec![f64::INFINITY; w * h];
        let mut done = vec![false; w * h];
        dist[s.1 * w + s.0] = 0.0;
        let cheapest_open = |dist: &[f64], done: &[bool]| {
            (0..w * h).filter(|&i| !done[i] && dist[i].is_finite()).min_by(|&a, &b| dist[a].total_cmp(&dist[b]))
        };
        while let Some(i) = cheapest_open(&dist, &done) {
            done[i] = true;
            let (x, y) = ((i % w) as i64, (i / w) as i64);
            for dy in -1i64..=1 {
                for dx in -1i64..=1 {
                    if (dx, dy) == (0, 0) || blocked(x + dx, y + dy) {
                        continue;
                    }
                    if dx != 0 && dy != 0 && (blocked(x + dx, y) || blocked(x, y + dy)) {
                        continue;
                    }
                    let j = (y + dy) as usize * w + (x + dx) as usize;
                    let len = if dx != 0 && dy != 0 { SQRT2 } else { 1.0 };
                    let c = dist[i] + len * weights[j] as f64;
                    if c < dist[j] {
                        dist[j] = c;
                    }
                }
            }
        }
        let d = dist[t.1 * w + t.0];
        d.is_finite().then_some(d)
    }

    fn path_cost(weights: &[f32], w: usize, cells: &[(usize, usize)]) -> f64 {
        cells
            .windows(2)
            .map(|p| {
                let diag = p[0].0 != p[1].0 && p[0].1 != p[1].1;
                (if diag { SQRT2 } else { 1.0 }) * weights[p[1].1 * w + p[1].0] as f64
            })
            .sum()
    }

    #[test]
    fn never_cuts_a_corner() {
        // . G
        // S #      the diagonal S -> G would graze the blocked cell's corner.
        let cells = [0u8, 1, 0, 0];
        let g = BinaryGrid::new(2, 2, &cells).expect("sizes agree");
        let p = AStar::new().search(&g, (0, 0), (1, 1)).expect("in grid").expect("path");
        assert_eq!(p.cells, vec![(0, 0), (0, 1), (1, 1)]);
        assert!((p.cost - 2.0).abs() < 1e-12);
        // Two blocked cells touching at a corner: no squeezing between them.
        let cells = [0u8, 1, 1, 0];
        let g = BinaryGrid::new(2, 2, &cells).expect("sizes agree");
        assert_eq!(AStar::new().search(&g, (0, 0), (1, 1)).expect("in grid"), None);
    }

    #[test]
    fn no_step_of_a_path_passes_a_blocked_corner_on_random_grids() {
        let mut s = 12345u64;
        let mut planner = AStar::new();
        for _ in 0..50 {
            let (w, h) = (30, 20);
            let cells: Vec<u8> = (0..w * h)
                .map(|_| {
                    s ^= s << 13;
                    s ^= s >> 7;
                    s ^= s << 17;
                    u8::from(s % 100 < 30)
                })
                .collect();
            let mut cells = cells;
            cells[0] = 0;
            cells[w * h - 1] = 0;
            let g = BinaryGrid::new(w, h, &cells).expect("sizes agree");
            if let Some(p) = planner.search(&g, (0, 0), (w - 1, h - 1)).expect("in grid") {
                for step in p.cells.windows(2) {
                    let ((x0, y0), (x1, y1)) = (step[0], step[1]);
                    assert!(x0.abs_diff(x1) <= 1 && y0.abs_diff(y1) <= 1);
                    assert_eq!(cells[y1 * w + x1], 0);
                    if x0 != x1 && y0 != y1 {
                        assert_eq!(cells[y0 * w + x1], 0, "corner cut at {step:?}");
                        assert_eq!(cells[y1 * w + x0], 0, "corner cut at {step:?}");
                    }
                }
            }
        }
    }

    #[test]
    fn bad_inputs_are_errors() {
        let cells = [0u8; 6];
        let g = BinaryGrid::new(3, 2, &cells).expect("sizes agree");
        let mut a = AStar::new();
        let err = a.search(&g, (3, 0), (0, 0)).expect_err("off the grid");
        assert!(err.to_string().contains("start.ix"), "{err}");
        let err = a.search(&g, (0, 0), (0, 2)).expect_err("off the grid");
        assert!(err.to_string().contains("goal.iy"), "{err}");
        assert!(BinaryGrid::new(4, 2, &cells).is_err());
        assert!(BinaryGrid::new(0, 0, &[]).is_err());
        let err = WeightGrid::new(2, 1, &[1.0, f32::NAN]).expect_err("NaN weight");
        assert!(err.to_string().contains("weights[1]"), "{err}");
        assert!(WeightGrid::new(2, 1, &[1.0, 0.5]).is_err());
        assert!(WeightGrid::new(2, 1, &[1.0, f32::INFINITY]).is_ok());
        assert!(a.dijkstra(&g, (0, 0), f64::NAN).is_err());
        assert_eq!(a.cost_to((99, 0)), None);
    }

    #[test]
    fn start_equals_goal_and_blocked_cells() {
        let cells = [1u8, 0, 0, 1];
        let g = BinaryGrid::new(2, 2, &cells).expect("sizes agree");
        let mut a = AStar::new();
        let p = a.search(&g, (1, 0), (1, 0)).expect("in grid").expect("trivial");
        assert_eq!((p.cells, p.cost), (vec![(1, 0)], 0.0));
        assert_eq!(a.search(&g, (1, 0), (0, 0)).expect("in grid"), None, "blocked goal");
        // A robot standing on a blocked cell may step off it.
        let p = a.search(&g, (0, 0), (1, 0)).expect("in grid").expect("step off");
        assert!((p.cost - 1.0).abs() < 1e-12);
        // Dijkstra with a bound settles only what is within it.
        let open = [0u8; 100];
        let g = BinaryGrid::new(10, 10, &open).expect("sizes agree");
        a.dijkstra(&g, (0, 0), 3.0).expect("valid");
        assert_eq!(a.cost_to((3, 0)), Some(3.0));
        assert_eq!(a.cost_to((5, 0)), None);
        assert_eq!(a.path_to(&g, (2, 2)).map(|p| p.len()), Some(3));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200))]
        #[test]
        fn astar_cost_equals_dijkstra(
            w in 1usize..28,
            h in 1usize..28,
            seed in any::<u64>(),
            density in 0.0f64..0.45,
            weighted in any::<bool>(),
            ends in (any::<u16>(), any::<u16>(), any::<u16>(), any::<u16>()),
        ) {
            let mut s = seed | 1;
            let mut next = || { s ^= s << 13; s ^= s >> 7; s ^= s << 17; s };
            let weights: Vec<f32> = (0..w * h).map(|_| {
                let r = next();
                if (r % 10_000) as f64 / 10_000.0 < density { f32::INFINITY }
                else if weighted { 1.0 + ((r >> 20) % 1000) as f32 / 100.0 } else { 1.0 }
            }).collect();
            let st = (ends.0 as usize % w, ends.1 as usize % h);
            let gl = (ends.2 as usize % w, ends.3 as usize % h);
            let grid = WeightGrid::new(w, h, &weights).expect("valid weights");
            let mut planner = AStar::new();
            let ours = planner.search(&grid, st, gl).expect("in grid");
            let expected = if weights[gl.1 * w + gl.0].is_infinite() && st != gl { None } else { reference(w, h, &weights, st, gl) };
            match (ours, expected) {
                (None, None) => {}
                (Some(p), Some(c)) => {
                    prop_assert!((p.cost - c).abs() <= 1e-9 * c.max(1.0), "A* {} vs Dijkstra {}", p.cost, c);
                    prop_assert!((path_cost(&weights, w, &p.cells) - p.cost).abs() <= 1e-9 * c.max(1.0));
                    prop_assert_eq!(p.cells[0], st);
                    prop_assert_eq!(p.cells[p.cells.len() - 1], gl);
                    // Our own Dijkstra agrees too.
                    planner.dijkstra(&grid, st, f64::INFINITY).expect("in grid");
                    let d = planner.cost_to(gl).expect("reached");
                    prop_assert!((d - c).abs() <= 1e-9 * c.max(1.0));
                }
                (a, b) => prop_assert!(false, "A* {:?} vs Dijkstra {:?}", a.map(|p| p.cost), b),
            }
        }
    }
}
