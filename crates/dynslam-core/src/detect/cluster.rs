//! Euclidean clustering: points closer than a tolerance belong to one segment (single linkage,
//! as MATLAB's `pcsegdist`), in O(n log n) with a sorted grid instead of all pairs.

use nalgebra::Point2;

use crate::geometry::floor_to_i64;

/// Limits of a clustering.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClusterParams {
    /// Points at most this far apart (m) are connected.
    pub tolerance: f64,
    /// Smallest segment kept.
    pub min_points: usize,
    /// Largest segment kept.
    pub max_points: usize,
}

/// Segments of `points` as lists of point indices, each list ascending, the segments ordered by
/// their smallest index. Segments outside [min_points, max_points] are dropped.
/// Non-finite points are never connected to anything (and form no segment above one point).
pub fn euclidean(points: &[Point2<f64>], params: ClusterParams) -> Vec<Vec<usize>> {
    let n = points.len();
    let tol = params.tolerance;
    // NaN tolerances fail is_finite too.
    if n == 0 || !tol.is_finite() || tol <= 0.0 {
        return singletons(n, params);
    }
    // Cells of side tol/√2: any two points of one cell are within tol, so a cell is connected
    // as a whole, and two cells need only one close pair to join. Points within tol lie at most
    // two cells apart.
    let side = tol / std::f64::consts::SQRT_2 * (1.0 - 1e-12);
    let cell = |p: &Point2<f64>| (floor_to_i64(p.x / side), floor_to_i64(p.y / side));
    // Beyond ±2^52 cells a coordinate has no fractional part left to floor and casts would
    // saturate, merging distant cells: such points are left unconnected, like non-finite ones.
    let on_grid = |p: &Point2<f64>| (p.x / side).abs() < 4.5e15 && (p.y / side).abs() < 4.5e15;
    // A scan's points come in beam order, and neighbouring returns mostly share a cell: the runs
    // of consecutive points in one cell are sorted rather than the points, a fraction as many.
    // Runs of one cell sort by their first index, so each cell's points stay in index order, as
    // sorting the points by (cell, index) would leave them.
    let mut runs: Vec<(i64, i64, usize, usize)> = Vec::new();
    for (i, p) in points.iter().enumerate() {
        if !on_grid(p) {
            continue;
        }
        let (cx, cy) = cell(p);
        match runs.last_mut() {
            Some((x, y, _, end)) if (*x, *y) == (cx, cy) && *end == i => *end = i + 1,
            _ => runs.push((cx, cy, i, i + 1)),
        }
    }
    runs.sort_unstable();
    // Indices of the points, cell by cell.
    let mut order: Vec<usize> = Vec::with_capacity(n);
    let mut cells: Vec<((i64, i64), usize, usize)> = Vec::new();
    // The bounds of each cell's points: most pairs of cells two apart are too far for any of
    // their points to meet, which the bounds tell without testing every pair.
    let mut bounds: Vec<[f64; 4]> = Vec::new();
    for &(cx, cy, start, end) in &runs {
        let k = order.len();
        order.extend(start..end);
        let first = points[start];
        let b = points[start + 1..end]
            .iter()
            .fold([first.x, first.y, first.x, first.y], |b, p| [b[0].min(p.x), b[1].min(p.y), b[2].max(p.x), b[3].max(p.y)]);
        match (cells.last_mut(), bounds.last_mut()) {
            (Some((key, _, e)), Some(a)) if *key == (cx, cy) => {
                *e = order.len();
                *a = [a[0].min(b[0]), a[1].min(b[1]), a[2].max(b[2]), a[3].max(b[3])];
            }
            _ => {
                cells.push(((cx, cy), k, order.len()));
                bounds.push(b);
            }
        }
    }
    let mut sets = DisjointSets::new(n);
    for &(_, start, end) in &cells {
        sets.gather(order[start], &order[start + 1..end]);
    }
    let tol2 = tol * tol;
    // Neighbour cells by cursors over the sorted cells rather than searches: for columns
    // cx + 1 and cx + 2 the first cell at or above row cy - 2 only moves forward.
    let mut cursors = [0usize; 3];
    for (c, &((cx, cy), start, end)) in cells.iter().enumerate() {
        let here = &order[start..end];
        for dx in 0..3i64 {
            let from = if dx == 0 { c + 1 } else { cursors[dx as usize] };
            let lo = if dx == 0 { (cx, cy + 1) } else { (cx + dx, cy - 2) };
            let mut k = from.max(c + 1);
            while k < cells.len() && cells[k].0 < lo {
                k += 1;
            }
            if dx > 0 {
                cursors[dx as usize] = k;
            }
            while k < cells.len() && cells[k].0 <= (cx + dx, cy + 2) {
                let (_, s, e) = cells[k];
                let (a, b) = (&bounds[c], &bounds[k]);
                k += 1;
                let gap_x = (b[0] - a[2]).max(a[0] - b[2]).max(0.0);
                let gap_y = (b[1] - a[3]).max(a[1] - b[3]).max(0.0);
                if gap_x * gap_x + gap_y * gap_y > tol2 {
                    continue;
                }
                let there = &order[s..e];
                if sets.find(here[0]) == sets.find(there[0]) {
                    continue;
                }
                let close = here.iter().any(|&i| there.iter().any(|&j| (points[i] - points[j]).norm_squared() <= tol2));
                if close {
                    sets.union(here[0], there[0]);
                }
            }
        }
    }
    // Sizes first, so that only the segments kept are allocated (most roots of a scan are
    // lone points below min_points). Walking the points in index order makes each segment's
    // indices ascending and the segments ordered by their smallest index.
    let roots: Vec<usize> = (0..n).map(|i| sets.find(i)).collect();
    let mut size = vec![0usize; n];
    for &r in &roots {
        size[r] += 1;
    }
    let mut slot = vec![usize::MAX; n];
    let mut segments: Vec<Vec<usize>> = Vec::new();
    for (i, &r) in roots.iter().enumerate() {
        if size[r] < params.min_points || size[r] > params.max_points {
            continue;
        }
        if slot[r] == usize::MAX {
            slot[r] = segments.len();
            segments.push(Vec::with_capacity(size[r]));
        }
        segments[slot[r]].push(i);
    }
    segments
}

fn singletons(n: usize, params: ClusterParams) -> Vec<Vec<usize>> {
    if params.min_points <= 1 && params.max_points >= 1 {
        (0..n).map(|i| vec![i]).collect()
    } else {
        Vec::new()
    }
}

/// Union-find with path halving and union by size.
struct DisjointSets {
    parent: Vec<usize>,
    size: Vec<usize>,
}

impl DisjointSets {
    fn new(n: usize) -> Self {
        Self { parent: (0..n).collect(), size: vec![1; n] }
    }

    fn find(&mut self, mut i: usize) -> usize {
        while self.parent[i] != i {
            self.parent[i] = self.parent[self.parent[i]];
            i = self.parent[i];
        }
        i
    }

    /// Joins `rest` to `first`, each still alone in its set: what a union of `first` with each
    /// would leave, without the finds.
    fn gather(&mut self, first: usize, rest: &[usize]) {
        for &i in rest {
            self.parent[i] = first;
        }
        self.size[first] += rest.len();
    }

    fn union(&mut self, a: usize, b: usize) {
        let (mut ra, mut rb) = (self.find(a), self.find(b));
        if ra == rb {
            return;
        }
        if self.size[ra] < self.size[rb] {
            std::mem::swap(&mut ra, &mut rb);
        }
        self.parent[rb] = ra;
        self.size[ra] += self.size[rb];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const P: ClusterParams = ClusterParams { tolerance: 0.3, min_points: 1, max_points: usize::MAX };

    fn pts(xy: &[(f64, f64)]) -> Vec<Point2<f64>> {
        xy.iter().map(|&(x, y)| Point2::new(x, y)).collect()
    }

    #[test]
    fn two_groups_and_a_chain() {
        let p = pts(&[(0.0, 0.0), (5.0, 5.0), (0.2, 0.0), (0.4, 0.1), (5.1, 5.0), (9.0, 9.0)]);
        assert_eq!(euclidean(&p, P), vec![vec![0, 2, 3], vec![1, 4], vec![5]]);
        let two = ClusterParams { min_points: 2, max_points: 2, ..P };
        assert_eq!(euclidean(&p, two), vec![vec![1, 4]]);
    }

    #[test]
    fn tolerance_is_inclusive_and_negative_coordinates_work() {
        // Binary-exact distances: 0.5 apart connects at tolerance 0.5, 0.5000001 does not.
        let half = ClusterParams { tolerance: 0.5, ..P };
        let p = pts(&[(-1.0, -1.0), (-1.5, -1.0), (-2.0000001, -1.0)]);
        assert_eq!(euclidean(&p, half), vec![vec![0, 1], vec![2]]);
    }

    #[test]
    fn far_points_are_never_merged_by_saturated_cells() {
        let p = pts(&[(1e300, 0.0), (2e300, 0.0), (0.0, 0.0), (0.1, 0.0)]);
        assert_eq!(euclidean(&p, P), vec![vec![0], vec![1], vec![2, 3]]);
    }

    #[test]
    fn degenerate_inputs() {
        assert!(euclidean(&[], P).is_empty());
        let p = pts(&[(1.0, 1.0), (1.0, 1.0), (f64::NAN, 0.0)]);
        assert_eq!(euclidean(&p, P), vec![vec![0, 1], vec![2]]);
        let bad = ClusterParams { tolerance: f64::NAN, ..P };
        assert_eq!(euclidean(&p, bad).len(), 3);
    }

    fn brute(points: &[Point2<f64>], tol: f64) -> Vec<Vec<usize>> {
        let n = points.len();
        let mut label: Vec<usize> = (0..n).collect();
        loop {
            let mut changed = false;
            for i in 0..n {
                for j in 0..n {
                    if (points[i] - points[j]).norm() <= tol && label[j] < label[i] {
                        label[i] = label[j];
                        changed = true;
                    }
                }
            }
            if !changed {
                break;
            }
        }
        let mut groups: Vec<Vec<usize>> = Vec::new();
        for l in 0..n {
            let g: Vec<usize> = (0..n).filter(|&i| label[i] == l).collect();
            if !g.is_empty() {
                groups.push(g);
            }
        }
        groups.sort_by_key(|g| g[0]);
        groups
    }

    proptest! {
        #[test]
        fn grid_clustering_equals_all_pairs(
            xy in prop::collection::vec((-3.0f64..3.0, -3.0f64..3.0), 0..60),
            tol in 0.05f64..1.0,
        ) {
            let p: Vec<Point2<f64>> = xy.iter().map(|&(x, y)| Point2::new(x, y)).collect();
            let params = ClusterParams { tolerance: tol, min_points: 1, max_points: usize::MAX };
            prop_assert_eq!(euclidean(&p, params), brute(&p, tol));
        }

        /// Points in scan order (each a short step from the one before, as neighbouring returns
        /// lie), where runs of points share a cell.
        #[test]
        fn grid_clustering_of_walks_equals_all_pairs(
            steps in prop::collection::vec((-0.15f64..0.15, -0.15f64..0.15, 0u8..8), 0..80),
            tol in 0.05f64..1.0,
        ) {
            let mut at = Point2::new(0.0, 0.0);
            let p: Vec<Point2<f64>> = steps
                .iter()
                .map(|&(dx, dy, jump)| {
                    // Now and then a jump, as from a wall to a person in front of it.
                    let scale = if jump == 0 { 10.0 } else { 1.0 };
                    at += nalgebra::Vector2::new(dx * scale, dy * scale);
                    at
                })
                .collect();
            let params = ClusterParams { tolerance: tol, min_points: 1, max_points: usize::MAX };
            prop_assert_eq!(euclidean(&p, params), brute(&p, tol));
        }
    }
}
