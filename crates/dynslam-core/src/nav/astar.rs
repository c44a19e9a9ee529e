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
//! of weight 1, so it is admissible and consistent for weights `>= 1`.
//!
//! The open list is an implicit 4-ary heap (a binary heap with four children per node, in one
//! flat `Vec`) of `u64` keys, each packing a priority above the cell index, `priority << 32 |
//! cell`, so that comparing two entries is one integer comparison. The priority is the bit
//! pattern of `f = g + h` shifted right by 31: for `f >= 0` the patterns order like the numbers,
//! and the shift keeps the exponent and 21 bits of mantissa, rounding `f` *down* by less than
//! 2⁻²¹ of itself. A priority is thus a lower bound `L <= f` of its entry.
//!
//! The rounding keeps the result exact: entries whose `f` differ by less than a key step may
//! pop in either order, so a cell may be expanded at a cost slightly above its final one, and
//! the search reopens: a closed cell whose cost improves is pushed again and expanded again. The
//! search stops not at the goal's first pop but once a popped `L` reaches the goal's cost. Every
//! entry left then has `f >= L >=` that cost, while until the optimal cost is found an optimal
//! path always keeps a cell on the open list with `f <=` the optimal cost (a consistent
//! heuristic); so the goal's cost is optimal, as with exact keys. Dijkstra (`h = 0`) stops once a
//! popped `L` exceeds its bound and skips the cells above it: every cell within the bound is then
//! settled at its final cost. On the bench grids a key step is below 0.01 cells; the search
//! expands 10 and 56 cells more than with exact keys (of 155 088 and 461 187,
//! `benches/README.md`).
//!
//! An entry whose priority equals that of the last entry popped, the least one left, skips the
//! heap: it goes on a stack that is emptied, last in first out, before the heap is popped again.
//! A step straight or diagonally towards the goal on open ground keeps `f`, so most such entries
//! never enter the heap, and last in, first out favours the cells farther along the path (as a
//! tie-break on larger g would). An entry whose priority comes out below (by rounding) moves the
//! stack into the heap first, so every pop is a least priority of the open list.
//!
//! A cell pushed again at a lower cost leaves its older entry behind; that entry pops later and
//! finds the cell closed. On the 1000 × 1000 cluttered bench grid (`benches/README.md`) a query
//! took 28 ms with a `std::collections::BinaryHeap` of (f, g, cell) entries, 9.3 ms with the
//! radix heap this planner used before, 10.4 ms with a 2-ary heap of these keys and 8.5 ms with
//! the 4-ary one (17.8 ms against 20.0 ms on the maze): four children per node halve the levels
//! a pop walks down, and the four are compared without branches.
//!
//! # Memory
//! [`AStar`] keeps, per cell, its cost (`f64`) and a one-byte stamp, plus the open list, between
//! queries. A cost is valid only if the cell's stamp belongs to the current query (open, closed
//! or reopened), so a query touches only the cells it reaches instead of clearing 10⁶ of them;
//! the stamps are cleared once every 83 queries. No parent is stored: the path is traced back
//! from the goal through the neighbour whose cost plus the step equals the cell's own (the very
//! sum the search computed), which keeps the per-cell record at 9 bytes, the hot stamps in 1 MB
//! for a 10⁶-cell grid.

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

/// Children per node of the open list's heap (the comparison tree of `heap_pop` is written for 4).
const ARITY: usize = 4;
const _: () = assert!(ARITY == 4);

/// The open list's key of an entry: the priority, `f`'s bit pattern shifted right by 31 (a lower
/// bound of `f >= 0`, less than 2⁻²¹ of it below), above the cell index.
#[inline]
fn key(f: f64, cell: usize) -> u64 {
    ((f.to_bits() >> 31) << 32) | cell as u64
}

/// The least key whose priority, as a number, is at least `x >= 0`: popping a key at or above
/// it means every entry left has `f >= x`.
#[inline]
fn key_at_least(x: f64) -> u64 {
    let bits = x.to_bits();
    let p = bits >> 31;
    (p + u64::from(p << 31 != bits)) << 32
}

/// The least key whose priority, as a number, is above `x >= 0` (`u64::MAX` for `+inf`).
fn key_above(x: f64) -> u64 {
    if x == f64::INFINITY {
        u64::MAX
    } else {
        ((x.to_bits() >> 31) + 1) << 32
    }
}

/// The open list: an implicit 4-ary min-heap of keys ([`key`]), and a stack of the entries
/// whose priority is that of the last pop (see the [module documentation](self)).
///
/// Invariant: every stacked entry has priority `prio`, and no heap entry has less; so a pop,
/// from the stack first, always returns a least priority of the list.
#[derive(Debug, Clone, Default)]
struct OpenList {
    heap: Vec<u64>,
    stack: Vec<u64>,
    prio: u64,
}

impl OpenList {
    fn clear(&mut self) {
        self.heap.clear();
        self.stack.clear();
        self.prio = 0;
    }

    #[inline(always)]
    fn push(&mut self, key: u64) {
        let p = key >> 32;
        if p == self.prio {
            self.stack.push(key);
        } else if p > self.prio {
            Self::heap_push(&mut self.heap, key);
        } else {
            self.push_below(key);
        }
    }

    /// A key below the last pop, by a rounding of f: the stack goes into the heap, and the
    /// key alone onto the stack.
    #[cold]
    #[inline(never)]
    fn push_below(&mut self, key: u64) {
        for &e in &self.stack {
            Self::heap_push(&mut self.heap, e);
        }
        self.stack.clear();
        self.prio = key >> 32;
        self.stack.push(key);
    }

    #[inline(always)]
    fn pop(&mut self) -> Option<u64> {
        if let Some(k) = self.stack.pop() {
            return Some(k);
        }
        let k = Self::heap_pop(&mut self.heap)?;
        self.prio = k >> 32;
        Some(k)
    }

    /// Appends `key` and moves it up past the parents above it.
    #[inline]
    fn heap_push(heap: &mut Vec<u64>, key: u64) {
        let mut pos = heap.len();
        heap.push(key);
        while pos > 0 {
            let parent = (pos - 1) / ARITY;
            let p = heap[parent];
            if p <= key {
                break;
            }
            heap[pos] = p;
            pos = parent;
        }
        heap[pos] = key;
    }

    /// Takes the root; the hole it leaves moves down to a leaf along the least children (one
    /// branch-free comparison tree per level), then the last entry fills it and moves up, which
    /// for A*'s keys (the last entry is a large one) is rarely more than a level.
    #[inline]
    fn heap_pop(heap: &mut Vec<u64>) -> Option<u64> {
        let last = heap.pop()?;
        let Some(&top) = heap.first() else {
            return Some(last);
        };
        let n = heap.len();
        let mut pos = 0;
        loop {
            let first = ARITY * pos + 1;
            if let Some(c) = heap.get(first..first + ARITY) {
                let (ab, iab) = if c[1] < c[0] { (c[1], 1) } else { (c[0], 0) };
                let (cd, icd) = if c[3] < c[2] { (c[3], 3) } else { (c[2], 2) };
                let (m, im) = if cd < ab { (cd, icd) } else { (ab, iab) };
                heap[pos] = m;
                pos = first + im;
            } else {
                if first < n {
                    let mut best = first;
                    for c in first + 1..n {
                        if heap[c] < heap[best] {
                            best = c;
                        }
                    }
                    heap[pos] = heap[best];
                    pos = best;
                }
                break;
            }
        }
        while pos > 0 {
            let parent = (pos - 1) / ARITY;
            let p = heap[parent];
            if p <= last {
                break;
            }
            heap[pos] = p;
            pos = parent;
        }
        heap[pos] = last;
        Some(top)
    }
}

const NO_GOAL: usize = usize::MAX;

/// A reusable A* / Dijkstra planner holding scratch buffers sized to the last grid it searched;
/// see the [module documentation](self).
#[derive(Debug, Clone, Default)]
pub struct AStar {
    g: Vec<f64>,
    stamp: Vec<u8>,
    heap: OpenList,
    width: usize,
    height: usize,
    start: usize,
    /// Stamp of cells reached in the current query; `open + 1` marks them closed, `open + 2`
    /// reopened (closed once, then reached at a lower cost).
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

    /// Cells expanded by the last query (each counted once, also if it was reopened).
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
        if self.open > u8::MAX - 6 {
            self.stamp.fill(0);
            self.open = 0;
        }
        self.open += 3;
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
    /// expanded, whose cost is final when their `g + h` is below the goal's cost, and for the few
    /// expanded at the goal's cost may lie up to 2⁻²¹ of it above final, see the
    /// [module documentation](self)). `None` outside the grid or for cells not settled.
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
        let reached = |j: usize| self.stamp[j].wrapping_sub(open) < 3;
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
        // Fewer than 2^32 - 1 cells (check_grid): indices fit a u32, and so does the width.
        let w32 = w as u32;
        let (gx, gy) = if HEUR { ((goal % w) as f64, (goal / w) as f64) } else { (0.0, 0.0) };
        let open = self.open;
        let closed = open + 1;
        let reopened = open + 2;
        self.start = start;
        let gs = &mut self.g[..];
        let stamps = &mut self.stamp[..];
        // Moved out for the loop (and back after it), so that its fields can live in registers.
        let mut list = std::mem::take(&mut self.heap);
        gs[start] = 0.0;
        stamps[start] = open;
        list.push(key(0.0, start)); // the only entry: any priority pops it first
        let mut expanded = 0usize;
        let mut found = false;
        // Popping a key at or above `stop` ends the search: for A* once the goal is settled (its
        // cost), for Dijkstra past `max_cost`.
        let mut stop = if HEUR { u64::MAX } else { key_above(max_cost) };

        // octile(|x - gx|, |y - gy|) on coordinates held as f64: the same operations, fewer
        // conversions.
        let heuristic = |x: f64, y: f64| -> f64 {
            if HEUR {
                let (dx, dy) = ((x - gx).abs(), (y - gy).abs());
                dx.max(dy) + (SQRT2 - 1.0) * dx.min(dy)
            } else {
                0.0
            }
        };

        while let Some(k) = list.pop() {
            if k >= stop {
                break;
            }
            let i = k as u32 as usize;
            let s = stamps[i];
            if s == closed {
                continue; // a stale entry: the cell was expanded at a lower cost
            }
            let g = gs[i];
            if !HEUR && g > max_cost {
                continue; // its priority (rounded down) is within the bound, its cost is not
            }
            stamps[i] = closed;
            expanded += usize::from(s != reopened);
            if HEUR && i == goal {
                // Entries below the goal's cost may still improve it (within a key step).
                found = true;
                stop = key_at_least(g);
                continue;
            }
            let y = (i as u32 / w32) as usize;
            let x = i - y * w;
            let (xf, yf) = (x as f64, y as f64);
            let l = x > 0 && !costs.blocked(i - 1);
            let r = x + 1 < w && !costs.blocked(i + 1);
            let d = y > 0 && !costs.blocked(i - w);
            let u = y + 1 < h && !costs.blocked(i + w);

            // Reached before (open, closed or reopened) and no cheaper this way: nothing to do;
            // else the cell takes the cost, is (re)opened and pushed.
            macro_rules! relax {
                ($j:expr, $x:expr, $y:expr, $len:expr) => {{
                    let j: usize = $j;
                    let sj = stamps[j];
                    let cand = g + $len * costs.weight(j);
                    if sj.wrapping_sub(open) >= 3 || cand < gs[j] {
                        gs[j] = cand;
                        stamps[j] = if sj == closed { reopened } else { open };
                        list.push(key(cand + heuristic($x, $y), j));
                    }
                }};
            }

            if l {
                relax!(i - 1, xf - 1.0, yf, 1.0);
            }
            if r {
                relax!(i + 1, xf + 1.0, yf, 1.0);
            }
            if d {
                relax!(i - w, xf, yf - 1.0, 1.0);
                if l && !costs.blocked(i - w - 1) {
                    relax!(i - w - 1, xf - 1.0, yf - 1.0, SQRT2);
                }
                if r && !costs.blocked(i - w + 1) {
                    relax!(i - w + 1, xf + 1.0, yf - 1.0, SQRT2);
                }
            }
            if u {
                relax!(i + w, xf, yf + 1.0, 1.0);
                if l && !costs.blocked(i + w - 1) {
                    relax!(i + w - 1, xf - 1.0, yf + 1.0, SQRT2);
                }
                if r && !costs.blocked(i + w + 1) {
                    relax!(i + w + 1, xf + 1.0, yf + 1.0, SQRT2);
                }
            }
        }
        self.heap = list;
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
        let d = reference_all(w, h, weights, s)[t.1 * w + t.0];
        d.is_finite().then_some(d)
    }

    /// [`reference`]'s costs of every cell (`+inf` where unreachable).
    fn reference_all(w: usize, h: usize, weights: &[f32], s: (usize, usize)) -> Vec<f64> {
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
        dist
    }

    /// `n` random weights: blocked with probability `density`, else 1 (`mode` 0), 1 to 11 in
    /// steps of 0.01 (1), or 1 plus 0 to 3 f32 ulps (2): near ties everywhere, paths whose
    /// costs differ by less than a key step, so the search pops out of order and reopens cells.
    fn weights(n: usize, density: f64, mode: u8, next: &mut impl FnMut() -> u64) -> Vec<f32> {
        (0..n)
            .map(|_| {
                let r = next();
                if (r % 10_000) as f64 / 10_000.0 < density {
                    f32::INFINITY
                } else if mode == 1 {
                    1.0 + ((r >> 20) % 1000) as f32 / 100.0
                } else if mode == 2 {
                    1.0 + ((r >> 20) % 4) as f32 * f32::EPSILON
                } else {
                    1.0
                }
            })
            .collect()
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
            mode in 0u8..3,
            ends in (any::<u16>(), any::<u16>(), any::<u16>(), any::<u16>()),
        ) {
            let mut s = seed | 1;
            let mut next = || { s ^= s << 13; s ^= s >> 7; s ^= s << 17; s };
            let weights = weights(w * h, density, mode, &mut next);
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

        /// A bounded Dijkstra settles exactly the cells within the bound, at their final cost,
        /// also when the bound falls between two costs closer than a key step.
        #[test]
        fn bounded_dijkstra_settles_the_cells_within_the_bound(
            w in 1usize..24,
            h in 1usize..24,
            seed in any::<u64>(),
            density in 0.0f64..0.4,
            mode in 0u8..3,
            start in (any::<u16>(), any::<u16>()),
            pick in any::<u16>(),
            nudge in -2i64..=2,
        ) {
            let mut s = seed | 1;
            let mut next = || { s ^= s << 13; s ^= s >> 7; s ^= s << 17; s };
            let weights = weights(w * h, density, mode, &mut next);
            let st = (start.0 as usize % w, start.1 as usize % h);
            let exact = reference_all(w, h, &weights, st);
            // The bound: one of the reachable costs, moved by a few ulps either way.
            let reachable: Vec<f64> = exact.iter().copied().filter(|d| d.is_finite()).collect();
            let c = reachable[pick as usize % reachable.len()];
            let bound = f64::from_bits((c.to_bits() as i64 + nudge).max(0) as u64);
            let grid = WeightGrid::new(w, h, &weights).expect("valid weights");
            let mut planner = AStar::new();
            let reached = planner.dijkstra(&grid, st, bound).expect("in grid");
            let mut within = 0;
            for (i, &d) in exact.iter().enumerate() {
                let ours = planner.cost_to((i % w, i / w));
                // Costs that differ from the bound by rounding only may fall either side.
                if (d - bound).abs() <= 1e-9 * d.max(1.0) {
                    within += usize::from(ours.is_some());
                    continue;
                }
                if d <= bound {
                    within += 1;
                    let ours = ours.expect("settled");
                    prop_assert!((ours - d).abs() <= 1e-9 * d.max(1.0), "cell {} cost {} vs {}", i, ours, d);
                } else {
                    prop_assert_eq!(ours, None, "cell {} beyond the bound", i);
                }
            }
            prop_assert_eq!(reached, within);
        }
    }
}
