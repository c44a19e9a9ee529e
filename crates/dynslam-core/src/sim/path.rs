//! Smooth paths through waypoints, walked by arc length.

use nalgebra::{Point2, Vector2};

/// A Catmull-Rom curve through waypoints, sampled densely and walked by arc length, so that
/// movers turn smoothly instead of at corners.
#[derive(Debug, Clone, PartialEq)]
pub struct SmoothPath {
    points: Vec<Point2<f64>>,
    /// Cumulative arc length at each sample.
    lengths: Vec<f64>,
    /// Unit tangent at each sample. [`SmoothPath::at`] blends the two around `s`, so that the
    /// tangent (and a mover's sideways weave built on it) is continuous: with the tangent of the
    /// polyline segment instead, a 0.3 m weave jumped by millimetres at every sample, and the
    /// velocity of ground truth, a central difference over 2 ms, showed spikes of 9 m/s.
    tangents: Vec<Vector2<f64>>,
}

/// Samples per waypoint interval; enough that the polyline is within millimetres of the curve.
const SAMPLES: usize = 24;

impl SmoothPath {
    /// The curve through `waypoints` (at least one). Consecutive duplicates are merged.
    pub fn new(waypoints: &[[f64; 2]]) -> Self {
        Self::build(waypoints, false)
    }

    /// The closed curve through `waypoints` and back to the first, smooth where it closes too;
    /// arc length 0 and [`SmoothPath::length`] are both the first waypoint.
    pub fn closed(waypoints: &[[f64; 2]]) -> Self {
        Self::build(waypoints, true)
    }

    fn build(waypoints: &[[f64; 2]], closed: bool) -> Self {
        let mut way: Vec<Point2<f64>> = Vec::with_capacity(waypoints.len());
        for w in waypoints {
            let p = Point2::new(w[0], w[1]);
            if way.last().is_none_or(|q| (p - q).norm() > 1e-9) {
                way.push(p);
            }
        }
        if way.is_empty() {
            way.push(Point2::origin());
        }
        let closed = closed && way.len() >= 3;
        if closed && (way[way.len() - 1] - way[0]).norm() <= 1e-9 {
            way.pop();
        }
        let n = way.len();
        let intervals = if closed { n } else { n - 1 };
        let at = |i: isize| -> Point2<f64> {
            if closed {
                way[i.rem_euclid(n as isize) as usize]
            } else {
                way[i.clamp(0, n as isize - 1) as usize]
            }
        };
        // Uniform knots for hand-placed waypoints, which keep the turns scenario files were
        // drawn with; centripetal ones for the generated loops, whose short U-turn legs meet
        // long straight walks, where uniform knots make loops.
        let alpha = if closed { 0.5 } else { 0.0 };
        let mut points = vec![way[0]];
        for i in 0..intervals as isize {
            let (p0, p1, p2, p3) = (at(i - 1), at(i), at(i + 1), at(i + 2));
            for k in 1..=SAMPLES {
                let t = k as f64 / SAMPLES as f64;
                points.push(catmull_rom(p0, p1, p2, p3, t, alpha));
            }
        }
        let mut lengths = Vec::with_capacity(points.len());
        let mut total = 0.0;
        for (i, p) in points.iter().enumerate() {
            if i > 0 {
                total += (p - points[i - 1]).norm();
            }
            lengths.push(total);
        }
        let m = points.len();
        let direction = |a: Point2<f64>, b: Point2<f64>| {
            let d = b - a;
            if d.norm() > 0.0 { d / d.norm() } else { Vector2::x() }
        };
        let tangents = (0..m)
            .map(|i| {
                if m == 1 {
                    Vector2::x()
                } else if closed && (i == 0 || i == m - 1) {
                    // A closed curve's first and last samples are the same point.
                    direction(points[m - 2], points[1])
                } else {
                    direction(points[i.saturating_sub(1)], points[(i + 1).min(m - 1)])
                }
            })
            .collect();
        Self { points, lengths, tangents }
    }

    /// Total arc length in metres.
    pub fn length(&self) -> f64 {
        self.lengths.last().copied().unwrap_or(0.0)
    }

    /// The point and unit tangent at arc length `s`, clamped to the path.
    pub fn at(&self, s: f64) -> (Point2<f64>, Vector2<f64>) {
        let n = self.points.len();
        if n < 2 {
            return (self.points[0], Vector2::x());
        }
        let s = s.clamp(0.0, self.length());
        // First sample whose cumulative length reaches s.
        let hi = self.lengths.partition_point(|&l| l < s).clamp(1, n - 1);
        let lo = hi - 1;
        let seg = self.points[hi] - self.points[lo];
        let seg_len = self.lengths[hi] - self.lengths[lo];
        let t = if seg_len > 0.0 { (s - self.lengths[lo]) / seg_len } else { 0.0 };
        let blend = self.tangents[lo] * (1.0 - t) + self.tangents[hi] * t;
        let tangent = if blend.norm() > 1e-12 {
            blend / blend.norm()
        } else if seg.norm() > 0.0 {
            seg / seg.norm()
        } else {
            Vector2::x()
        };
        (self.points[lo] + seg * t, tangent)
    }
}

/// The Catmull-Rom curve between `p1` and `p2` at `t` in [0, 1], by Barry and Goldman's pyramid
/// with knots spaced by the chord lengths to the power `alpha`: 0 is the uniform curve, 0.5 the
/// centripetal one, which makes no loops or cusps where a short leg meets a long one.
fn catmull_rom(
    p0: Point2<f64>,
    p1: Point2<f64>,
    p2: Point2<f64>,
    p3: Point2<f64>,
    t: f64,
    alpha: f64,
) -> Point2<f64> {
    // The floor keeps coincident points (an open path's ends) from dividing by zero.
    let knot = |a: Point2<f64>, b: Point2<f64>| (b - a).norm().powf(alpha).max(1e-6);
    let t0 = 0.0;
    let t1 = t0 + knot(p0, p1);
    let t2 = t1 + knot(p1, p2);
    let t3 = t2 + knot(p2, p3);
    let u = t1 + (t2 - t1) * t;
    let lerp = |a: Point2<f64>, b: Point2<f64>, ta: f64, tb: f64| a + (b - a) * ((u - ta) / (tb - ta));
    let a1 = lerp(p0, p1, t0, t1);
    let a2 = lerp(p1, p2, t1, t2);
    let a3 = lerp(p2, p3, t2, t3);
    let b1 = lerp(a1, a2, t0, t2);
    let b2 = lerp(a2, a3, t1, t3);
    lerp(b1, b2, t1, t2)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_path_is_walked_by_arc_length() {
        let path = SmoothPath::new(&[[0.0, 0.0], [4.0, 0.0]]);
        assert!((path.length() - 4.0).abs() < 1e-9);
        let (p, t) = path.at(1.5);
        assert!((p - Point2::new(1.5, 0.0)).norm() < 1e-9);
        assert!((t - Vector2::x()).norm() < 1e-9);
        assert_eq!(path.at(10.0).0, Point2::new(4.0, 0.0));
    }

    #[test]
    fn curve_passes_through_waypoints() {
        let way = [[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]];
        let path = SmoothPath::new(&way);
        let min_dist = (0..=1000)
            .map(|k| (path.at(path.length() * k as f64 / 1000.0).0 - Point2::new(2.0, 0.0)).norm())
            .fold(f64::INFINITY, f64::min);
        assert!(min_dist < 0.01, "{min_dist}");
        // Through the corner, so at least the polyline's 4 m, and not much more.
        assert!(path.length() >= 4.0 && path.length() < 4.6, "{}", path.length());
    }

    #[test]
    fn tangent_is_continuous_along_a_curve() {
        let path = SmoothPath::new(&[[0.0, 0.0], [3.0, 1.0], [4.0, 4.0]]);
        let steps = 20_000;
        let ds = path.length() / steps as f64;
        let mut previous = path.at(0.0).1;
        for k in 1..=steps {
            let tangent = path.at(k as f64 * ds).1;
            // The curve turns about 80 degrees over 7 m: no step of 0.35 mm turns 0.01 rad.
            assert!((tangent - previous).norm() < 0.01, "jump at s = {}", k as f64 * ds);
            previous = tangent;
        }
    }

    #[test]
    fn closed_curve_is_smooth_where_it_closes() {
        let path = SmoothPath::closed(&[[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]]);
        assert!((path.at(0.0).0 - path.at(path.length()).0).norm() < 1e-9);
        let (a, b) = (path.at(1e-6).1, path.at(path.length() - 1e-6).1);
        assert!((a - b).norm() < 1e-3, "{a} {b}");
    }

    #[test]
    fn single_waypoint_is_a_point() {
        let path = SmoothPath::new(&[[1.0, 2.0]]);
        assert_eq!(path.length(), 0.0);
        assert_eq!(path.at(3.0).0, Point2::new(1.0, 2.0));
    }
}
