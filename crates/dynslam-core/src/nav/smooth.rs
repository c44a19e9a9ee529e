//! Path smoothing for a holonomic robot: line-of-sight shortcuts over the navigation map, then
//! resampling at a fixed spacing.
//!
//! A holonomic base can follow a polyline as it is, so smoothing here only removes the grid's
//! staircase: from each kept point the path jumps to the farthest later point it can see, as
//! long as the straight segment crosses no lethal cell (an exact cell walk, both cells counted
//! where it passes through a corner) and costs at most `1 + tolerance` times the stretch of path
//! it replaces (both costs measured the same way, length × weight of each cell crossed). The
//! start cell is exempt from the lethal test, as in planning: a robot that stands inside an
//! inflated zone may leave it.

use nalgebra::Point2;

use crate::error::{finite, CoreError, Result};
use crate::nav::astar::GridCosts;
use crate::nav::config::finite_at_least;
use crate::nav::navmap::NavMap;

/// Largest number of points [`resample`] returns.
pub const MAX_RESAMPLED: usize = 10_000_000;

/// The cost (m, weighted) of the straight segment `a`–`b`: Σ length in cell × weight of cell,
/// or `None` when it crosses a lethal cell other than `a`'s. Both points must be on the map.
pub fn segment_cost(map: &NavMap, a: Point2<f64>, b: Point2<f64>) -> Result<Option<f64>> {
    map.cell_of("a", a)?;
    map.cell_of("b", b)?;
    Ok(walk(map, a, b))
}

fn walk(map: &NavMap, a: Point2<f64>, b: Point2<f64>) -> Option<f64> {
    let res = map.resolution();
    let o = map.origin();
    let (w, h) = (map.width() as i64, map.height() as i64);
    let (ax, ay) = ((a.x - o.x) / res, (a.y - o.y) / res);
    let (bx, by) = ((b.x - o.x) / res, (b.y - o.y) / res);
    let (mut ix, mut iy) = (ax.floor() as i64, ay.floor() as i64);
    let (ex, ey) = (bx.floor() as i64, by.floor() as i64);
    let (dx, dy) = (bx - ax, by - ay);
    let len = (b - a).norm();
    let (sx, sy) = (if dx > 0.0 { 1 } else { -1 }, if dy > 0.0 { 1 } else { -1 });
    let inv = |d: f64| if d != 0.0 { 1.0 / d.abs() } else { f64::INFINITY };
    let (tdx, tdy) = (inv(dx), inv(dy));
    let mut tx = if dx > 0.0 { (ix as f64 + 1.0 - ax) * tdx } else if dx < 0.0 { (ax - ix as f64) * tdx } else { f64::INFINITY };
    let mut ty = if dy > 0.0 { (iy as f64 + 1.0 - ay) * tdy } else if dy < 0.0 { (ay - iy as f64) * tdy } else { f64::INFINITY };
    let lethal = |x: i64, y: i64| x < 0 || y < 0 || x >= w || y >= h || map.blocked((y * w + x) as usize);
    let weight = |x: i64, y: i64| map.weight((y * w + x) as usize);
    let mut t = 0.0;
    let mut cost = 0.0;
    let mut first = true;
    let max_steps = (ex - ix).abs() + (ey - iy).abs() + 2;
    for _ in 0..=max_steps {
        if !first && lethal(ix, iy) {
            return None;
        }
        let tn = tx.min(ty).min(1.0);
        if !lethal(ix, iy) {
            cost += (tn - t) * len * weight(ix, iy);
        }
        first = false;
        if tn >= 1.0 || (ix == ex && iy == ey) {
            if !(ix == ex && iy == ey) {
                // Rounding left the walk one cell short; the end cell decides.
                if lethal(ex, ey) {
                    return None;
                }
            }
            return Some(cost);
        }
        t = tn;
        if (tx - ty).abs() <= 1e-12 {
            // Through a corner: both side cells must be clear (no squeezing between them).
            if lethal(ix + sx, iy) || lethal(ix, iy + sy) {
                return None;
            }
            ix += sx;
            iy += sy;
            tx += tdx;
            ty += tdy;
        } else if tx < ty {
            ix += sx;
            tx += tdx;
        } else {
            iy += sy;
            ty += tdy;
        }
    }
    Some(cost)
}

/// The cost of a polyline as [`segment_cost`] measures it, or `None` if a segment crosses a
/// lethal cell other than the first point's.
pub fn polyline_cost(map: &NavMap, path: &[Point2<f64>]) -> Result<Option<f64>> {
    check(map, path)?;
    let mut total = 0.0;
    for pair in path.windows(2) {
        match walk(map, pair[0], pair[1]) {
            Some(c) => total += c,
            None => return Ok(None),
        }
    }
    Ok(Some(total))
}

fn check(map: &NavMap, path: &[Point2<f64>]) -> Result<()> {
    for (i, &p) in path.iter().enumerate() {
        map.cell_of(&format!("path[{i}]"), p)?;
    }
    Ok(())
}

/// The path with line-of-sight shortcuts (see the [module documentation](self)); `tolerance`
/// (`>= 0`) is the relative extra cost a shortcut may add. The first and last points are kept.
/// Errors when a point is not finite or off the map.
pub fn shortcut(map: &NavMap, path: &[Point2<f64>], tolerance: f64) -> Result<Vec<Point2<f64>>> {
    finite_at_least("tolerance", tolerance, 0.0, ">= 0")?;
    check(map, path)?;
    let n = path.len();
    if n <= 2 {
        return Ok(path.to_vec());
    }
    // Cumulative cost of the original path; a segment through a lethal cell keeps its points.
    let mut cum = vec![0.0; n];
    for i in 1..n {
        cum[i] = cum[i - 1] + walk(map, path[i - 1], path[i]).unwrap_or(f64::INFINITY);
    }
    let mut out = vec![path[0]];
    let mut i = 0;
    while i < n - 1 {
        let mut best = i + 1;
        for j in i + 2..n {
            let along = cum[j] - cum[i];
            match walk(map, path[i], path[j]) {
                Some(c) if c <= (1.0 + tolerance) * along + 1e-9 => best = j,
                _ => break,
            }
        }
        out.push(path[best]);
        i = best;
    }
    Ok(out)
}

/// Points every `spacing` metres (finite, `> 0`) along the polyline, first and last included.
pub fn resample(path: &[Point2<f64>], spacing: f64) -> Result<Vec<Point2<f64>>> {
    finite("spacing", spacing)?;
    if spacing <= 0.0 {
        return Err(CoreError::OutOfRange { field: "spacing".into(), value: spacing, expected: "> 0 m".into() });
    }
    for (i, p) in path.iter().enumerate() {
        finite(&format!("path[{i}].x"), p.x)?;
        finite(&format!("path[{i}].y"), p.y)?;
    }
    if path.len() < 2 {
        return Ok(path.to_vec());
    }
    let total: f64 = path.windows(2).map(|p| (p[1] - p[0]).norm()).sum();
    if total / spacing > MAX_RESAMPLED as f64 {
        return Err(CoreError::OutOfRange {
            field: "spacing".into(),
            value: spacing,
            expected: format!("at most {MAX_RESAMPLED} points over the path's {total:.3} m"),
        });
    }
    let mut out = vec![path[0]];
    let mut next = spacing;
    let mut walked = 0.0;
    for seg in path.windows(2) {
        let l = (seg[1] - seg[0]).norm();
        while next < walked + l - 1e-9 * spacing {
            out.push(seg[0] + (seg[1] - seg[0]) * ((next - walked) / l));
            next += spacing;
        }
        walked += l;
    }
    out.push(path[path.len() - 1]);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nav::astar::AStar;
    use crate::nav::config::NavConfig;
    use crate::nav::navmap::tests::map_from;

    fn bare() -> NavConfig {
        NavConfig { robot_radius: 0.0, inflation_radius: 0.0, ..NavConfig::default() }
    }

    #[test]
    fn shortcuts_straighten_the_staircase_without_crossing_obstacles() {
        let rows = [
            "....................",
            "....................",
            "........#...........",
            "........#...........",
            "........#...........",
            "....................",
        ];
        let m = map_from(&rows, bare());
        let mut a = AStar::new();
        let p = m.plan(&mut a, Point2::new(0.05, 0.05), Point2::new(1.95, 0.55)).expect("ok").expect("path");
        let s = shortcut(&m, &p.points, 0.0).expect("ok");
        assert!(s.len() < p.points.len() && s.len() >= 3, "{} -> {}", p.points.len(), s.len());
        assert_eq!((s[0], s[s.len() - 1]), (p.points[0], p.points[p.points.len() - 1]));
        let before = polyline_cost(&m, &p.points).expect("ok").expect("clear");
        let after = polyline_cost(&m, &s).expect("ok").expect("never through the wall");
        assert!(after <= before + 1e-9, "{after} vs {before}");
        // A straight line through the wall is refused; one through a corner between two blocked
        // cells too.
        assert_eq!(segment_cost(&m, Point2::new(0.55, 0.35), Point2::new(1.25, 0.35)).expect("ok"), None);
        let diag = map_from(&["..#.", ".#..", "....", "...."], bare());
        assert_eq!(segment_cost(&diag, Point2::new(0.05, 0.05), Point2::new(0.35, 0.35)).expect("ok"), None);
        let clear = segment_cost(&m, Point2::new(0.05, 0.05), Point2::new(0.05, 0.55)).expect("ok").expect("clear");
        assert!((clear - 0.5).abs() < 1e-9, "{clear}");
    }

    #[test]
    fn resampling_keeps_the_ends_and_the_spacing() {
        let path = [Point2::new(0.0, 0.0), Point2::new(1.0, 0.0), Point2::new(1.0, 0.55)];
        let r = resample(&path, 0.25).expect("ok");
        assert_eq!(r.len(), 8);
        assert_eq!(r[r.len() - 1], path[2]);
        assert!((r[4] - Point2::new(1.0, 0.0)).norm() < 1e-12);
        for p in r.windows(2).take(6) {
            assert!(((p[1] - p[0]).norm() - 0.25).abs() < 1e-9);
        }
        assert!(resample(&path, 0.0).is_err());
        assert!(resample(&path, 1e-12).is_err());
        assert!(resample(&[Point2::new(f64::NAN, 0.0)], 1.0).is_err());
        let m = map_from(&["...."], bare());
        assert!(shortcut(&m, &[Point2::new(0.05, 0.05), Point2::new(9.0, 0.05)], 0.1).is_err(), "off the map");
        assert!(shortcut(&m, &[Point2::new(0.05, 0.05)], -1.0).is_err());
    }
}
