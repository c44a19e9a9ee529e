//! Deterministic benchmark and test grids: open, cluttered and maze, generated from a seed.
//!
//! The criterion bench (`benches/astar.rs`) and the Python bench (`benches/bench_astar.py`,
//! through the binding's `bench_grid`) both take their grids from here, so both time the very
//! same cells. A grid is row-major `u8`, `1` blocked and `0` free, `size × size` cells, and the
//! query of every kind, [`corner_query`], runs corner to corner: from (1, 1) to
//! (size − 2, size − 2), both kept free.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::{CoreError, Result};

/// Smallest side a generated grid may have.
pub const MIN_SIZE: usize = 16;
/// Largest side a generated grid may have.
pub const MAX_SIZE: usize = 8192;
/// Fraction of cells the cluttered grid covers with obstacles.
pub const CLUTTER_DENSITY: f64 = 0.25;
/// Largest side (cells) of a cluttered grid's rectangles; the smallest is 2.
pub const CLUTTER_MAX_SIDE: usize = 12;
/// Width (cells) of a maze corridor.
pub const MAZE_CORRIDOR: usize = 8;
/// Thickness (cells) of a maze wall.
pub const MAZE_WALL: usize = 2;

/// The kinds of generated grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GridKind {
    /// No obstacle at all.
    Open,
    /// Random axis-aligned rectangles, sides 2 to [`CLUTTER_MAX_SIDE`] cells, placed uniformly
    /// until they cover [`CLUTTER_DENSITY`] of the grid.
    Cluttered,
    /// A perfect maze (one path between any two places; depth-first "recursive backtracker")
    /// of corridors [`MAZE_CORRIDOR`] cells wide between walls [`MAZE_WALL`] cells thick.
    Maze,
}

impl GridKind {
    /// Every kind, in bench order.
    pub const ALL: [GridKind; 3] = [GridKind::Open, GridKind::Cluttered, GridKind::Maze];

    /// The kind's name: `open`, `cluttered` or `maze`.
    pub fn name(self) -> &'static str {
        match self {
            GridKind::Open => "open",
            GridKind::Cluttered => "cluttered",
            GridKind::Maze => "maze",
        }
    }

    /// The kind of a name, or a [`CoreError::Config`] listing the names.
    pub fn parse(name: &str) -> Result<Self> {
        Self::ALL.into_iter().find(|k| k.name() == name).ok_or_else(|| CoreError::Config {
            source_name: "grid kind".into(),
            message: format!("unknown grid kind {name:?}; known: open, cluttered, maze"),
        })
    }
}

/// The query of a `size` grid: from (1, 1) to (size − 2, size − 2).
pub fn corner_query(size: usize) -> ((usize, usize), (usize, usize)) {
    ((1, 1), (size.saturating_sub(2), size.saturating_sub(2)))
}

/// A `size × size` grid of `kind` (row-major, 1 blocked), the same for the same `seed` on every
/// machine (ChaCha8). The two cells of [`corner_query`] and the cells around them are free.
pub fn generate(kind: GridKind, size: usize, seed: u64) -> Result<Vec<u8>> {
    if !(MIN_SIZE..=MAX_SIZE).contains(&size) {
        return Err(CoreError::OutOfRange {
            field: "size".into(),
            value: size as f64,
            expected: format!("a side in {MIN_SIZE}..={MAX_SIZE} cells"),
        });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut g = match kind {
        GridKind::Open => vec![0u8; size * size],
        GridKind::Cluttered => cluttered(size, &mut rng),
        GridKind::Maze => maze(size, &mut rng),
    };
    let (s, t) = corner_query(size);
    for (cx, cy) in [s, t] {
        for y in cy.saturating_sub(1)..=(cy + 1).min(size - 1) {
            for x in cx.saturating_sub(1)..=(cx + 1).min(size - 1) {
                g[y * size + x] = 0;
            }
        }
    }
    Ok(g)
}

fn cluttered(size: usize, rng: &mut ChaCha8Rng) -> Vec<u8> {
    let mut g = vec![0u8; size * size];
    let target = (CLUTTER_DENSITY * (size * size) as f64) as usize;
    let mut covered = 0usize;
    while covered < target {
        let w = rng.random_range(2..=CLUTTER_MAX_SIDE);
        let h = rng.random_range(2..=CLUTTER_MAX_SIDE);
        let x0 = rng.random_range(0..size);
        let y0 = rng.random_range(0..size);
        for y in y0..(y0 + h).min(size) {
            for c in &mut g[y * size + x0..y * size + (x0 + w).min(size)] {
                covered += usize::from(*c == 0);
                *c = 1;
            }
        }
    }
    g
}

fn maze(size: usize, rng: &mut ChaCha8Rng) -> Vec<u8> {
    let mut g = vec![1u8; size * size];
    let period = MAZE_CORRIDOR + MAZE_WALL;
    // Room (cx, cy) is the square [1 + cx·period, 1 + cx·period + corridor)², clipped.
    let rooms = ((size - 1) / period).max(1);
    let mut open = |x0: usize, y0: usize, x1: usize, y1: usize| {
        for y in y0..y1.min(size - 1) {
            for x in x0..x1.min(size - 1) {
                g[y * size + x] = 0;
            }
        }
    };
    let corner = |c: usize| 1 + c * period;
    for cy in 0..rooms {
        for cx in 0..rooms {
            open(corner(cx), corner(cy), corner(cx) + MAZE_CORRIDOR, corner(cy) + MAZE_CORRIDOR);
        }
    }
    // The last room reaches the far border so that the corner query's goal lies inside it.
    let last = corner(rooms - 1);
    open(last, last, size - 1, size - 1);
    let mut seen = vec![false; rooms * rooms];
    let mut stack = vec![(0usize, 0usize)];
    seen[0] = true;
    while let Some(&(cx, cy)) = stack.last() {
        let mut next = [(0usize, 0usize); 4];
        let mut n = 0;
        for (dx, dy) in [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)] {
            let (nx, ny) = (cx as i64 + dx, cy as i64 + dy);
            if nx >= 0 && ny >= 0 && (nx as usize) < rooms && (ny as usize) < rooms && !seen[ny as usize * rooms + nx as usize] {
                next[n] = (nx as usize, ny as usize);
                n += 1;
            }
        }
        if n == 0 {
            stack.pop();
            continue;
        }
        let (nx, ny) = next[rng.random_range(0..n)];
        seen[ny * rooms + nx] = true;
        // Knock down the wall between the two rooms.
        let (x0, y0) = (corner(cx.min(nx)), corner(cy.min(ny)));
        if nx != cx {
            open(x0 + MAZE_CORRIDOR, y0, x0 + period, y0 + MAZE_CORRIDOR);
        } else {
            open(x0, y0 + MAZE_CORRIDOR, x0 + MAZE_CORRIDOR, y0 + period);
        }
        stack.push((nx, ny));
    }
    g
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nav::astar::{AStar, BinaryGrid};

    #[test]
    fn grids_are_deterministic_and_solvable() {
        // Open and maze grids always connect their corners; a cluttered one need not (its
        // rectangles may wall a corner in), but the bench's does.
        let solvable = |kind: GridKind, size: usize, seed: u64| {
            let cells = generate(kind, size, seed).expect("valid");
            let (s, t) = corner_query(size);
            let grid = BinaryGrid::new(size, size, &cells).expect("sizes agree");
            AStar::new().search(&grid, s, t).expect("in grid").is_some()
        };
        assert!(solvable(GridKind::Cluttered, 1000, 1), "the bench grid");
        for kind in [GridKind::Open, GridKind::Maze] {
            for size in [16, 64, 201] {
                let a = generate(kind, size, 7).expect("valid");
                assert_eq!(a, generate(kind, size, 7).expect("valid"), "{kind:?} deterministic");
                assert_eq!(a.len(), size * size);
                assert!(solvable(kind, size, 7), "{kind:?} {size}: corner query solvable");
            }
        }
        let c = generate(GridKind::Cluttered, 200, 1).expect("valid");
        let frac = c.iter().filter(|&&v| v == 1).count() as f64 / c.len() as f64;
        assert!((0.24..0.27).contains(&frac), "density {frac}");
        assert_ne!(c, generate(GridKind::Cluttered, 200, 2).expect("valid"));
        assert!(generate(GridKind::Maze, 15, 0).is_err());
        assert_eq!(GridKind::parse("maze"), Ok(GridKind::Maze));
        assert!(GridKind::parse("spiral").is_err());
    }
}
