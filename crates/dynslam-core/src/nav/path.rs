//! Geometry of a path being followed: the distance from a point to the part of the path still
//! ahead, the first place where the path comes too close to an object (the 0.5 m rule), the
//! part of a path still ahead of the robot, and how far points lie from a polyline (whether
//! two paths are the same path).
//!
//! Both queries walk the segments from a progress index onwards, O(segments · points), and skip
//! a segment at once when its bounding box is farther than the clearance from every point's;
//! a 1000-segment path against a dozen objects takes microseconds.

use nalgebra::Point2;

use crate::error::{finite, CoreError, Result};
use crate::nav::config::finite_at_least;

/// The point of segment `a`–`b` nearest to `p`, and its distance from `p`.
pub fn nearest_on_segment(p: Point2<f64>, a: Point2<f64>, b: Point2<f64>) -> (Point2<f64>, f64) {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let t = if len2 > 0.0 { ((p - a).dot(&ab) / len2).clamp(0.0, 1.0) } else { 0.0 };
    let q = a + ab * t;
    (q, (p - q).norm())
}

/// Where a point is closest to the path ahead ([`distance_to_path`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathProximity {
    /// Distance (m) from the point to the path ahead.
    pub distance: f64,
    /// Index `i` of the segment `path[i]`–`path[i + 1]` holding the nearest point (the last
    /// index for a path ahead of one point).
    pub segment: usize,
    /// The nearest point of the path.
    pub point: Point2<f64>,
}

/// Where the path ahead first passes too close to an object ([`first_conflict`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Conflict {
    /// Index of the object (into `centers`).
    pub object: usize,
    /// Index `i` of the first segment `path[i]`–`path[i + 1]` within the clearance of an
    /// object.
    pub path_index: usize,
    /// Distance (m) from the object's centre to that segment.
    pub distance: f64,
}

pub(crate) fn check_points(name: &str, points: &[Point2<f64>]) -> Result<()> {
    for (i, p) in points.iter().enumerate() {
        finite(&format!("{name}[{i}].x"), p.x)?;
        finite(&format!("{name}[{i}].y"), p.y)?;
    }
    Ok(())
}

fn check_progress(path: &[Point2<f64>], from_index: usize) -> Result<()> {
    if from_index >= path.len() {
        return Err(CoreError::OutOfRange {
            field: "from_index".into(),
            value: from_index as f64,
            expected: format!("an index into the path of {} points", path.len()),
        });
    }
    Ok(())
}

/// The segments from `from_index` on: `(i, a, b)`, or the lone point `(i, p, p)`.
fn segments(path: &[Point2<f64>], from_index: usize) -> impl Iterator<Item = (usize, Point2<f64>, Point2<f64>)> + '_ {
    let last = path.len() - 1;
    let lone = (from_index == last).then(|| (last, path[last], path[last]));
    (from_index..last).map(move |i| (i, path[i], path[i + 1])).chain(lone)
}

/// The distance from `p` to the path still ahead, `path[from_index..]`, or `None` for an empty
/// path. Errors on a non-finite point or a `from_index` past the end.
pub fn distance_to_path(path: &[Point2<f64>], from_index: usize, p: Point2<f64>) -> Result<Option<PathProximity>> {
    finite("point.x", p.x)?;
    finite("point.y", p.y)?;
    if path.is_empty() {
        return Ok(None);
    }
    check_progress(path, from_index)?;
    check_points("path", &path[from_index..])?;
    let mut best: Option<PathProximity> = None;
    for (i, a, b) in segments(path, from_index) {
        let (q, d) = nearest_on_segment(p, a, b);
        if best.is_none_or(|bst| d < bst.distance) {
            best = Some(PathProximity { distance: d, segment: i, point: q });
        }
    }
    Ok(best)
}

/// The first segment of the path ahead (`path[from_index..]`) that passes within `clearance`
/// (m) of one of `centers`, with the nearest such object; `None` if the path ahead is clear or
/// empty. Errors on non-finite points, a negative clearance, or a `from_index` past the end.
pub fn first_conflict(
    path: &[Point2<f64>],
    from_index: usize,
    centers: &[Point2<f64>],
    clearance: f64,
) -> Result<Option<Conflict>> {
    finite_at_least("clearance", clearance, 0.0, "a distance >= 0 m")?;
    check_points("centers", centers)?;
    if path.is_empty() || centers.is_empty() {
        if !path.is_empty() {
            check_progress(path, from_index)?;
        }
        return Ok(None);
    }
    check_progress(path, from_index)?;
    check_points("path", &path[from_index..])?;
    let (mut lo, mut hi) = (centers[0], centers[0]);
    for c in centers {
        lo = lo.inf(c);
        hi = hi.sup(c);
    }
    for (i, a, b) in segments(path, from_index) {
        let (slo, shi) = (a.inf(&b), a.sup(&b));
        if slo.x > hi.x + clearance || slo.y > hi.y + clearance || shi.x < lo.x - clearance || shi.y < lo.y - clearance {
            continue;
        }
        let mut hit: Option<Conflict> = None;
        for (k, &c) in centers.iter().enumerate() {
            let (_, d) = nearest_on_segment(c, a, b);
            if d <= clearance && hit.is_none_or(|h| d < h.distance) {
                hit = Some(Conflict { object: k, path_index: i, distance: d });
            }
        }
        if hit.is_some() {
            return Ok(hit);
        }
    }
    Ok(None)
}

/// The distance from each of `points` to the polyline `line` (its segments, or its one point).
/// Errors on a non-finite point, or an empty `line` with points to measure.
pub fn distances_to_polyline(points: &[Point2<f64>], line: &[Point2<f64>]) -> Result<Vec<f64>> {
    check_points("points", points)?;
    check_points("line", line)?;
    if line.is_empty() && !points.is_empty() {
        return Err(CoreError::OutOfRange {
            field: "line".into(),
            value: 0.0,
            expected: "a polyline of at least one point".into(),
        });
    }
    Ok(points
        .iter()
        .map(|&p| segments(line, 0).map(|(_, a, b)| nearest_on_segment(p, a, b).1).fold(f64::INFINITY, f64::min))
        .collect())
}

/// The part of `path` ahead of the robot at `here`: the points after the segment nearest to
/// it (the first of equally near ones), less those within `skip` m of it, of which the last is
/// kept if all are. A path of one point is its own rest; an empty path has none. Errors on a
/// non-finite point or a negative `skip`.
pub fn path_ahead(path: &[Point2<f64>], here: Point2<f64>, skip: f64) -> Result<Vec<Point2<f64>>> {
    finite_at_least("skip", skip, 0.0, "a distance >= 0 m")?;
    let Some(near) = distance_to_path(path, 0, here)? else {
        return Ok(Vec::new());
    };
    if path.len() == 1 {
        return Ok(path.to_vec());
    }
    let rest = &path[near.segment + 1..];
    // Points within `skip` are where the robot already is: sending them makes it turn back.
    Ok(match rest.iter().position(|p| (p - here).norm() > skip) {
        Some(first) => rest[first..].to_vec(),
        None => rest[rest.len() - 1..].to_vec(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line() -> Vec<Point2<f64>> {
        (0..=10).map(|i| Point2::new(i as f64, 0.0)).collect()
    }

    #[test]
    fn distance_to_the_path_ahead() {
        let path = line();
        let d = distance_to_path(&path, 0, Point2::new(3.5, 2.0)).expect("ok").expect("non-empty");
        assert!((d.distance - 2.0).abs() < 1e-12 && d.segment == 3);
        // Behind the robot: only what is ahead counts.
        let d = distance_to_path(&path, 5, Point2::new(2.0, 0.0)).expect("ok").expect("non-empty");
        assert!((d.distance - 3.0).abs() < 1e-12 && d.segment == 5);
        let d = distance_to_path(&path, 10, Point2::new(10.0, 1.0)).expect("ok").expect("non-empty");
        assert!((d.distance - 1.0).abs() < 1e-12 && d.segment == 10);
        assert_eq!(distance_to_path(&[], 0, Point2::origin()), Ok(None));
        assert!(distance_to_path(&path, 11, Point2::origin()).is_err());
        assert!(distance_to_path(&path, 0, Point2::new(f64::NAN, 0.0)).is_err());
    }

    #[test]
    fn first_conflict_with_the_half_metre_rule() {
        let path = line();
        let people = [Point2::new(7.0, 0.45), Point2::new(4.2, 0.6), Point2::new(2.0, -0.3)];
        let c = first_conflict(&path, 3, &people, 0.5).expect("ok").expect("conflict");
        assert_eq!((c.object, c.path_index), (0, 6), "the person at 0.6 m is clear, the one behind ignored");
        assert!((c.distance - 0.45).abs() < 1e-12);
        let c = first_conflict(&path, 0, &people, 0.5).expect("ok").expect("conflict");
        assert_eq!((c.object, c.path_index), (2, 1));
        assert_eq!(first_conflict(&path, 8, &people, 0.5), Ok(None));
        assert_eq!(first_conflict(&path, 0, &[], 0.5), Ok(None));
        assert_eq!(first_conflict(&[], 0, &people, 0.5), Ok(None));
        for (r, field) in [(first_conflict(&path, 0, &people, -0.5), "clearance"), (first_conflict(&path, 0, &people, f64::NAN), "clearance"), (first_conflict(&path, 40, &people, 0.5), "from_index"), (first_conflict(&path, 0, &[Point2::new(0.0, f64::INFINITY)], 0.5), "centers[0].y")] {
            let err = r.expect_err("invalid");
            assert!(err.to_string().contains(field), "{err}");
        }
        let mut bad = path.clone();
        bad[4].x = f64::NAN;
        assert!(first_conflict(&bad, 0, &people, 0.5).unwrap_err().to_string().contains("path[4].x"));
    }

    #[test]
    fn distances_to_a_polyline() {
        let l = [Point2::new(0.0, 0.0), Point2::new(2.0, 0.0), Point2::new(2.0, 2.0)];
        let p = [Point2::new(1.0, 0.5), Point2::new(3.0, 1.0), Point2::new(-1.0, 0.0), Point2::new(2.0, 2.0)];
        let d = distances_to_polyline(&p, &l).expect("ok");
        for (got, want) in d.iter().zip([0.5, 1.0, 1.0, 0.0]) {
            assert!((got - want).abs() < 1e-12, "{d:?}");
        }
        let d = distances_to_polyline(&p[..1], &l[..1]).expect("ok");
        assert!((d[0] - 1.25f64.sqrt()).abs() < 1e-12, "one point is a polyline too");
        assert_eq!(distances_to_polyline(&[], &[]), Ok(Vec::new()));
        assert!(distances_to_polyline(&p, &[]).unwrap_err().to_string().contains("line"));
        let bad = [Point2::new(0.0, f64::NAN)];
        assert!(distances_to_polyline(&bad, &l).unwrap_err().to_string().contains("points[0].y"));
        assert!(distances_to_polyline(&p, &bad).unwrap_err().to_string().contains("line[0].y"));
    }

    #[test]
    fn the_path_ahead_of_the_robot() {
        let path = line();
        let ahead = path_ahead(&path, Point2::new(3.4, 0.3), 0.0).expect("ok");
        assert_eq!(ahead, path[4..].to_vec(), "after the segment 3-4 the robot is on");
        // The points within skip are dropped, but never the last.
        let ahead = path_ahead(&path, Point2::new(3.9, 0.0), 0.25).expect("ok");
        assert_eq!(ahead, path[5..].to_vec());
        assert_eq!(path_ahead(&path, Point2::new(9.9, 0.0), 5.0).expect("ok"), vec![path[10]]);
        assert_eq!(path_ahead(&path[..1], Point2::new(5.0, 5.0), 0.0).expect("ok"), vec![path[0]]);
        assert_eq!(path_ahead(&[], Point2::new(5.0, 5.0), 0.0), Ok(Vec::new()));
        // Equally near two segments (a corner): the first.
        let corner = [Point2::new(0.0, 0.0), Point2::new(1.0, 0.0), Point2::new(1.0, 1.0)];
        assert_eq!(path_ahead(&corner, Point2::new(1.5, -0.5), 0.0).expect("ok"), corner[1..].to_vec());
        assert!(path_ahead(&path, Point2::new(0.0, 0.0), -1.0).unwrap_err().to_string().contains("skip"));
        assert!(path_ahead(&path, Point2::new(f64::NAN, 0.0), 0.0).is_err());
    }
}
