//! The region of interest of an unmatched segment (its x/y bounds) and the point-in-box test
//! against another scan.

use nalgebra::Point2;

use crate::detect::features::Aabb;

/// Points of one scan sorted by x, for box queries in O(log n + k).
#[derive(Debug, Clone, Default)]
pub struct BoxIndex {
    sorted: Vec<Point2<f64>>,
}

impl BoxIndex {
    /// An index over `points`; non-finite points are left out.
    pub fn new(points: &[Point2<f64>]) -> Self {
        let mut sorted: Vec<Point2<f64>> = points.iter().copied().filter(|p| p.x.is_finite() && p.y.is_finite()).collect();
        sorted.sort_unstable_by(|a, b| a.x.total_cmp(&b.x));
        Self { sorted }
    }

    /// Whether any point lies inside or on `bbox`.
    pub fn any_in(&self, bbox: &Aabb) -> bool {
        let start = self.sorted.partition_point(|p| p.x < bbox.min.x);
        self.sorted[start..].iter().take_while(|p| p.x <= bbox.max.x).any(|p| p.y >= bbox.min.y && p.y <= bbox.max.y)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_test_is_inclusive_and_exact() {
        let idx = BoxIndex::new(&[Point2::new(0.0, 0.0), Point2::new(2.0, 5.0), Point2::new(f64::NAN, 1.0)]);
        let b = |x0, y0, x1, y1| Aabb { min: Point2::new(x0, y0), max: Point2::new(x1, y1) };
        assert!(idx.any_in(&b(-1.0, -1.0, 1.0, 1.0)));
        assert!(idx.any_in(&b(2.0, 5.0, 3.0, 6.0)), "corner on the boundary counts");
        assert!(!idx.any_in(&b(1.0, 0.0, 3.0, 4.9)), "x in range but y outside");
        assert!(!idx.any_in(&b(10.0, 10.0, 11.0, 11.0)));
        assert!(!BoxIndex::new(&[]).any_in(&b(0.0, 0.0, 1.0, 1.0)));
    }
}
