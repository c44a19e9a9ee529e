//! A grid hash of keyframe positions: the keyframes near a point without a pass over all of
//! them.
//!
//! Keyframes are filed under the square cell of side [`GridIndex::cell`] their position falls
//! in; a query for a disc visits only the cells the disc overlaps (or, when those would be more
//! than the cells in use, the cells in use). Positions are those given at insertion: after the
//! pose graph moves its nodes the owner calls [`GridIndex::rebuild`].

use std::collections::HashMap;

use nalgebra::Point2;

/// The entries of one cell: ids and the positions they were filed at.
type Cell = Vec<(usize, Point2<f64>)>;

/// Keyframe indices filed by position in square cells.
#[derive(Debug, Clone)]
pub struct GridIndex {
    cell: f64,
    cells: HashMap<(i64, i64), Cell>,
    len: usize,
}

impl GridIndex {
    /// An empty index with cells of `cell` metres (a non-finite or non-positive size is taken
    /// as 1 m).
    pub fn new(cell: f64) -> Self {
        let cell = if cell.is_finite() && cell > 0.0 { cell } else { 1.0 };
        Self { cell, cells: HashMap::new(), len: 0 }
    }

    /// Side of a cell (m).
    pub fn cell(&self) -> f64 {
        self.cell
    }

    /// Entries filed.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether nothing is filed.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    fn key(&self, p: Point2<f64>) -> Option<(i64, i64)> {
        let (x, y) = ((p.x / self.cell).floor(), (p.y / self.cell).floor());
        // Beyond ±2⁶² cells a position is meaningless; such an entry is not filed.
        let lim = 4.6e18;
        (x.is_finite() && y.is_finite() && x.abs() < lim && y.abs() < lim).then_some((x as i64, y as i64))
    }

    /// Files `id` at `p`; a non-finite position is not filed.
    pub fn insert(&mut self, id: usize, p: Point2<f64>) {
        if let Some(k) = self.key(p) {
            self.cells.entry(k).or_default().push((id, p));
            self.len += 1;
        }
    }

    /// Replaces the contents with `points`, entry `i` filed as id `i`.
    pub fn rebuild(&mut self, points: impl IntoIterator<Item = Point2<f64>>) {
        self.cells.clear();
        self.len = 0;
        for (i, p) in points.into_iter().enumerate() {
            self.insert(i, p);
        }
    }

    /// The ids within `radius` of `centre` (distance at most `radius`) with their distances, in
    /// increasing order of id.
    pub fn within(&self, centre: Point2<f64>, radius: f64) -> Vec<(usize, f64)> {
        let mut out = Vec::new();
        if radius.is_nan() || radius < 0.0 || self.cells.is_empty() {
            return out;
        }
        let mut take = |entries: &Cell| {
            for &(id, p) in entries {
                let d = (p - centre).norm();
                if d <= radius {
                    out.push((id, d));
                }
            }
        };
        let span = (radius / self.cell).ceil() + 1.0;
        let (Some(lo), Some(hi)) = (self.key(centre - nalgebra::Vector2::new(radius, radius)), self.key(centre + nalgebra::Vector2::new(radius, radius))) else {
            return out;
        };
        if !span.is_finite() || (span * 2.0 + 1.0).powi(2) > self.cells.len() as f64 {
            self.cells.values().for_each(&mut take);
        } else {
            for cx in lo.0..=hi.0 {
                for cy in lo.1..=hi.1 {
                    if let Some(entries) = self.cells.get(&(cx, cy)) {
                        take(entries);
                    }
                }
            }
        }
        out.sort_by_key(|&(id, _)| id);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn queries_agree_with_a_pass_over_all() {
        let points: Vec<Point2<f64>> = (0..500).map(|i| Point2::new(((i * 37) % 101) as f64 * 0.13 - 6.0, ((i * 53) % 97) as f64 * 0.11 - 5.0)).collect();
        let mut index = GridIndex::new(1.0);
        index.rebuild(points.iter().copied());
        assert_eq!(index.len(), 500);
        for (c, r) in [(Point2::new(0.0, 0.0), 0.25), (Point2::new(2.3, -1.7), 1.5), (Point2::new(-6.0, 5.0), 3.0), (Point2::new(0.5, 0.5), 100.0), (Point2::new(50.0, 0.0), 1.0)] {
            let got = index.within(c, r);
            let want: Vec<(usize, f64)> = points.iter().enumerate().map(|(i, p)| (i, (p - c).norm())).filter(|&(_, d)| d <= r).collect();
            assert_eq!(got, want, "centre {c:?}, radius {r}");
        }
        assert!(index.within(Point2::new(0.0, 0.0), f64::NAN).is_empty());
        assert!(index.within(Point2::new(f64::NAN, 0.0), 1.0).is_empty());
        index.insert(9, Point2::new(f64::INFINITY, 0.0));
        assert_eq!(index.len(), 500, "a non-finite position is not filed");
        assert_eq!(GridIndex::new(-1.0).cell(), 1.0);
    }
}
