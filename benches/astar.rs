//! Grid A*: dynslam's `nav::astar::AStar` against the `pathfinding` crate's `astar`, on the same
//! 1000 × 1000 grids and the same corner-to-corner queries; plus the navigation map's build
//! (distance transform and costs), a plan on it, and a frontier search.
//!
//!     cargo bench -p dynslam-benches --bench astar
//!
//! Budget: 20 ms median per query on the cluttered grid, and at least 3 times faster than
//! `pathfinding` on it. `benches/bench_astar.py` times the same grids through the Python
//! binding beside a plain-Python heapq A*; `benches/README.md` records the figures.
//!
//! Grids: `nav::testgrid::generate(kind, 1000, SEED)` for kind open, cluttered, maze; query
//! (1, 1) → (998, 998). Cost model on both sides: 8-connected binary grid, orthogonal step 1,
//! diagonal √2, no corner cutting, octile heuristic. `pathfinding` needs `Ord` costs, so it
//! gets them as integers scaled by [`SCALE`] (diagonal `round(√2·SCALE)`), with the octile
//! heuristic in the same integers; before timing, the bench checks that both costs agree within
//! the rounding of that scale.
//!
//! Navigation map (`navmap/*`), default [`NavConfig`] (robot radius 0.3 m, inflation 0.8 m):
//! `build/{cluttered,maze}` is `NavMap::from_classes` of the grid as ROS values at 5 cm;
//! `plan/maze` a plan across the maze at 10 cm (corridors 0.8 m) from (0.5, 0.5) m to
//! (99.45, 99.45) m; `frontier/maze` one `next_frontier_goal` from (0.5, 0.5) m with that maze
//! unknown from x = 60 m on (frontier cells, groups, one Dijkstra over the known space, scores).

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use dynslam_core::nav::astar::{AStar, BinaryGrid};
use dynslam_core::nav::frontier::{next_frontier_goal, FrontierConfig};
use dynslam_core::nav::testgrid::{corner_query, generate, GridKind};
use dynslam_core::nav::{NavConfig, NavMap};
use nalgebra::Point2;
use pathfinding::prelude::astar;
use std::hint::black_box;
use std::time::Duration;

/// Side of the benchmark grids.
const SIZE: usize = 1000;
/// Seed of the benchmark grids (the Python bench uses the same).
const SEED: u64 = 1;
/// Integer scale of the costs given to `pathfinding`.
const SCALE: u64 = 1 << 20;
/// Cell side (m) of the navigation-map builds: 1000 cells are 50 m.
const RESOLUTION: f64 = 0.05;
/// Cell side (m) of the maze for planning and frontiers on a navigation map: 1000 cells are
/// 100 m, corridors 0.8 m.
const MAZE_RESOLUTION: f64 = 0.1;
/// Column from which the frontier bench's map is unknown.
const UNKNOWN_FROM: usize = 600;

thread_local! {
    /// Nodes `pathfinding` expanded (asked for successors) in the last check.
    static EXPANDED: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

/// `pathfinding`'s A* on the same grid, with integer costs; returns the path and its cost
/// divided back by [`SCALE`].
fn crate_astar(cells: &[u8], size: usize, start: (usize, usize), goal: (usize, usize)) -> Option<(Vec<(u16, u16)>, f64)> {
    let diag = (std::f64::consts::SQRT_2 * SCALE as f64).round() as u64;
    let free = |x: i32, y: i32| -> bool {
        x >= 0 && y >= 0 && (x as usize) < size && (y as usize) < size && cells[y as usize * size + x as usize] == 0
    };
    let (gx, gy) = (goal.0 as i32, goal.1 as i32);
    let result = astar(
        &(start.0 as u16, start.1 as u16),
        |&(x, y)| {
            EXPANDED.with(|e| e.set(e.get() + 1));
            let (x, y) = (x as i32, y as i32);
            let mut out: Vec<((u16, u16), u64)> = Vec::with_capacity(8);
            let (l, r, d, u) = (free(x - 1, y), free(x + 1, y), free(x, y - 1), free(x, y + 1));
            let mut push = |nx: i32, ny: i32, c: u64| out.push(((nx as u16, ny as u16), c));
            if l {
                push(x - 1, y, SCALE);
            }
            if r {
                push(x + 1, y, SCALE);
            }
            if d {
                push(x, y - 1, SCALE);
                if l && free(x - 1, y - 1) {
                    push(x - 1, y - 1, diag);
                }
                if r && free(x + 1, y - 1) {
                    push(x + 1, y - 1, diag);
                }
            }
            if u {
                push(x, y + 1, SCALE);
                if l && free(x - 1, y + 1) {
                    push(x - 1, y + 1, diag);
                }
                if r && free(x + 1, y + 1) {
                    push(x + 1, y + 1, diag);
                }
            }
            out
        },
        |&(x, y)| {
            let dx = (x as i32 - gx).unsigned_abs() as u64;
            let dy = (y as i32 - gy).unsigned_abs() as u64;
            let (lo, hi) = (dx.min(dy), dx.max(dy));
            (hi - lo) * SCALE + lo * diag
        },
        |&p| p == (gx as u16, gy as u16),
    );
    result.map(|(path, cost)| (path, cost as f64 / SCALE as f64))
}

fn grids() -> Vec<(GridKind, Vec<u8>)> {
    GridKind::ALL.into_iter().map(|k| (k, generate(k, SIZE, SEED).expect("valid size"))).collect()
}

fn queries(c: &mut Criterion) {
    let (start, goal) = corner_query(SIZE);
    let mut group = c.benchmark_group("astar");
    group.sample_size(10).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(4));
    for (kind, cells) in grids() {
        let grid = BinaryGrid::new(SIZE, SIZE, &cells).expect("sizes agree");
        let mut planner = AStar::with_size(SIZE, SIZE);
        let ours = planner.search(&grid, start, goal).expect("in grid").expect("solvable");
        EXPANDED.with(|e| e.set(0));
        let (theirs, their_cost) = crate_astar(&cells, SIZE, start, goal).expect("solvable");
        // Rounding of the integer diagonal: at most 0.5/SCALE per step.
        let tol = 1e-9 + 0.5 * theirs.len() as f64 / SCALE as f64;
        assert!(
            (ours.cost - their_cost).abs() <= tol,
            "{}: dynslam cost {} vs pathfinding {}",
            kind.name(),
            ours.cost,
            their_cost
        );
        eprintln!(
            "{}: cost {:.6} (pathfinding {:.6}), {} cells in path, {} expanded (pathfinding {}), {:.1} % blocked",
            kind.name(),
            ours.cost,
            their_cost,
            ours.cells.len(),
            ours.expanded,
            EXPANDED.with(|e| e.get()),
            100.0 * cells.iter().filter(|&&c| c != 0).count() as f64 / cells.len() as f64
        );
        group.bench_with_input(BenchmarkId::new("dynslam", kind.name()), &kind, |b, _| {
            b.iter(|| black_box(planner.search(&grid, start, goal).expect("in grid")))
        });
        group.bench_with_input(BenchmarkId::new("pathfinding", kind.name()), &kind, |b, _| {
            b.iter(|| black_box(crate_astar(&cells, SIZE, start, goal)))
        });
    }
    group.finish();
}

/// A bench grid as ROS values (0 free, 100 occupied), optionally unknown from column
/// [`UNKNOWN_FROM`] on.
fn ros_values(kind: GridKind, with_unknown: bool) -> Vec<i8> {
    let cells = generate(kind, SIZE, SEED).expect("valid size");
    cells
        .iter()
        .enumerate()
        .map(|(i, &c)| if with_unknown && i % SIZE >= UNKNOWN_FROM { -1 } else if c != 0 { 100 } else { 0 })
        .collect()
}

fn navmap(c: &mut Criterion) {
    let mut group = c.benchmark_group("navmap");
    group.sample_size(10).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(4));
    // The whole build: classes, distance transform, inflation costs and weights.
    for kind in [GridKind::Cluttered, GridKind::Maze] {
        let values = ros_values(kind, false);
        group.bench_function(BenchmarkId::new("build", kind.name()), |b| {
            b.iter(|| {
                black_box(NavMap::from_classes(&values, SIZE, SIZE, RESOLUTION, Point2::origin(), NavConfig::default()).expect("valid"))
            })
        });
    }
    // A plan across the maze at 10 cm (corridors 0.8 m wide, walls 0.2 m) on the inflated,
    // weighted map: robot radius 0.3 m, inflation 0.8 m.
    let maze = NavMap::from_classes(&ros_values(GridKind::Maze, false), SIZE, SIZE, MAZE_RESOLUTION, Point2::origin(), NavConfig::default())
        .expect("valid");
    let mut planner = AStar::with_size(SIZE, SIZE);
    let (s, t) = (Point2::new(0.5, 0.5), Point2::new(99.45, 99.45));
    let plan = maze.plan(&mut planner, s, t).expect("on the map").expect("the maze stays connected once inflated");
    eprintln!("navmap plan across the maze: cost {:.3} m, {} cells, {} expanded", plan.cost, plan.cells.len(), plan.expanded);
    group.bench_function("plan/maze", |b| b.iter(|| black_box(maze.plan(&mut planner, s, t).expect("on the map"))));
    // Frontier search: the same maze unknown from x = 60 m on; robot at (0.5, 0.5) m.
    let explore = NavMap::from_classes(&ros_values(GridKind::Maze, true), SIZE, SIZE, MAZE_RESOLUTION, Point2::origin(), NavConfig::default())
        .expect("valid");
    let config = FrontierConfig::default();
    let goal = next_frontier_goal(&explore, &mut planner, s, &config).expect("on the map").expect("a frontier is reachable");
    eprintln!(
        "frontier: {} groups, {} candidates, target ({:.2}, {:.2}) m, gain {:.2} m2, travel {:.2} m",
        goal.groups, goal.candidates, goal.target.x, goal.target.y, goal.gain, goal.travel_cost
    );
    group.bench_function("frontier/maze", |b| {
        b.iter(|| black_box(next_frontier_goal(&explore, &mut planner, s, &config).expect("on the map")))
    });
    group.finish();
}

criterion_group!(benches, queries, navmap);
criterion_main!(benches);
