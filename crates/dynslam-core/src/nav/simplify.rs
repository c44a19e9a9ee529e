//! Douglas-Peucker simplification of a polyline: the fewest of its points that keep every
//! other point within a tolerance, for sending a path over a link that carries a few
//! waypoints a frame.

use nalgebra::Point2;

use crate::error::Result;
use crate::nav::config::finite_at_least;
use crate::nav::path::{check_points, nearest_on_segment};

/// The points of `points` that Douglas-Peucker keeps at `tolerance` (m, finite, `>= 0`): the
/// first and the last, and recursively the point farthest from the chord between two kept
/// ones while it is more than `tolerance` from that chord. The distance is to the chord
/// itself, not to its line, so that every dropped point lies within `tolerance` of the
/// simplified path, also where the path doubles back. Paths of at most two points come back
/// as they are. Errors on a non-finite point or tolerance, naming it.
pub fn simplify(points: &[Point2<f64>], tolerance: f64) -> Result<Vec<Point2<f64>>> {
    finite_at_least("tolerance", tolerance, 0.0, "a distance >= 0 m")?;
    check_points("points", points)?;
    let n = points.len();
    if n <= 2 {
        return Ok(points.to_vec());
    }
    let mut keep = vec![false; n];
    keep[0] = true;
    keep[n - 1] = true;
    // An explicit stack: a path of a million points must not overflow the call stack.
    let mut stack = vec![(0, n - 1)];
    while let Some((i, j)) = stack.pop() {
        if j <= i + 1 {
            continue;
        }
        let (a, b) = (points[i], points[j]);
        let mut far = (i + 1, -1.0);
        for (k, &p) in points.iter().enumerate().take(j).skip(i + 1) {
            let d = nearest_on_segment(p, a, b).1;
            // The first of equally far points, as a scan from `i` finds it.
            if d > far.1 {
                far = (k, d);
            }
        }
        if far.1 > tolerance {
            keep[far.0] = true;
            stack.push((i, far.0));
            stack.push((far.0, j));
        }
    }
    Ok(points.iter().zip(&keep).filter(|(_, &k)| k).map(|(p, _)| *p).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn pts(xy: &[(f64, f64)]) -> Vec<Point2<f64>> {
        xy.iter().map(|&(x, y)| Point2::new(x, y)).collect()
    }

    #[test]
    fn keeps_the_corners_and_drops_the_points_along_straight_stretches() {
        let path = pts(&[(0.0, 0.0), (1.0, 0.01), (2.0, 0.0), (2.0, 1.0), (2.02, 2.0), (2.0, 3.0)]);
        assert_eq!(simplify(&path, 0.05).expect("ok"), pts(&[(0.0, 0.0), (2.0, 0.0), (2.0, 3.0)]));
        // A tolerance below the wiggles keeps them.
        assert_eq!(simplify(&path, 0.001).expect("ok"), path);
        // A closed loop (a chord of no length) measures from its first point.
        let ring = pts(&[(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 0.0)]);
        assert_eq!(simplify(&ring, 0.8).expect("ok"), pts(&[(0.0, 0.0), (1.0, 1.0), (0.0, 0.0)]));
        // Out and back along one line: the far end is kept, though it lies on the chord's line.
        let back = pts(&[(0.0, 0.0), (5.0, 0.0), (1.0, 0.0)]);
        assert_eq!(simplify(&back, 0.1).expect("ok"), back);
        for short in [pts(&[]), pts(&[(1.0, 2.0)]), pts(&[(1.0, 2.0), (3.0, 4.0)])] {
            assert_eq!(simplify(&short, 0.05).expect("ok"), short);
        }
    }

    #[test]
    fn bad_input_is_named() {
        let path = pts(&[(0.0, 0.0), (1.0, f64::NAN), (2.0, 0.0)]);
        assert!(simplify(&path, 0.1).unwrap_err().to_string().contains("points[1].y"));
        for t in [-0.1, f64::NAN, f64::INFINITY] {
            assert!(simplify(&pts(&[(0.0, 0.0)]), t).unwrap_err().to_string().contains("tolerance"));
        }
    }

    proptest! {
        /// The ends are kept, the kept points are a subsequence of the original, and every
        /// original point lies within the tolerance of the simplified polyline.
        #[test]
        fn ends_kept_and_every_point_within_tolerance(
            xy in prop::collection::vec((-10.0f64..10.0, -10.0f64..10.0), 0..60),
            tolerance in 0.0f64..2.0,
        ) {
            let path = pts(&xy);
            let out = simplify(&path, tolerance).expect("finite input");
            prop_assert!(out.len() <= path.len());
            if let (Some(first), Some(last)) = (path.first(), path.last()) {
                prop_assert_eq!(out.first(), Some(first));
                prop_assert_eq!(out.last(), Some(last));
            }
            let mut rest = path.iter();
            for p in &out {
                prop_assert!(rest.any(|q| q == p), "kept points are original points, in order");
            }
            if out.len() >= 2 {
                for p in &path {
                    let d = out.windows(2).map(|s| nearest_on_segment(*p, s[0], s[1]).1).fold(f64::INFINITY, f64::min);
                    prop_assert!(d <= tolerance + 1e-9, "{p} is {d} m from the simplified path");
                }
            }
        }
    }
}
