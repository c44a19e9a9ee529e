//! A free goal near a blocked one: when an object (or the inflation of a wall) stands on the
//! goal, the nearest cell around it where the robot may stand.
//!
//! Cells are tried in rings of growing Euclidean distance from the goal's cell (ties in a fixed
//! order, so the answer is deterministic), out to a maximum radius. [`free_goal_near`] takes the
//! first non-lethal cell; [`reachable_goal_near`] the first the robot can also reach, after one
//! Dijkstra from the robot over the map.

use nalgebra::Point2;

use crate::error::Result;
use crate::nav::astar::AStar;
use crate::nav::config::finite_at_least;
use crate::nav::navmap::NavMap;

/// Cell offsets within `radius` cells, sorted by distance (then by dy, dx).
fn rings(radius: i64) -> Vec<(i64, i64)> {
    let r2 = radius * radius;
    let mut out: Vec<(i64, i64)> = (-radius..=radius)
        .flat_map(|dy| (-radius..=radius).map(move |dx| (dx, dy)))
        .filter(|&(dx, dy)| dx * dx + dy * dy <= r2)
        .collect();
    out.sort_by_key(|&(dx, dy)| (dx * dx + dy * dy, dy, dx));
    out
}

fn search(
    map: &NavMap,
    goal: Point2<f64>,
    max_radius: f64,
    mut accept: impl FnMut(usize, usize) -> bool,
) -> Result<Option<Point2<f64>>> {
    finite_at_least("max_radius", max_radius, 0.0, "a radius >= 0 m")?;
    let (gx, gy) = map.cell_of("goal", goal)?;
    if accept(gx, gy) {
        return Ok(Some(goal));
    }
    // No need to look farther than the map reaches.
    let diag = (map.width() as f64).hypot(map.height() as f64);
    let radius = (max_radius / map.resolution()).min(diag).floor() as i64;
    for (dx, dy) in rings(radius) {
        let (x, y) = (gx as i64 + dx, gy as i64 + dy);
        if x < 0 || y < 0 || x >= map.width() as i64 || y >= map.height() as i64 {
            continue;
        }
        if accept(x as usize, y as usize) {
            return Ok(Some(map.cell_to_world(x as usize, y as usize)));
        }
    }
    Ok(None)
}

/// `goal` itself if the robot may stand there, else the centre of the nearest non-lethal cell
/// within `max_radius` (m) of it, or `None`. Errors when `goal` is not finite or off the map, or
/// `max_radius` is negative or not finite.
pub fn free_goal_near(map: &NavMap, goal: Point2<f64>, max_radius: f64) -> Result<Option<Point2<f64>>> {
    search(map, goal, max_radius, |x, y| !map.is_lethal_cell(x, y))
}

/// As [`free_goal_near`], but the cell must also be reachable from `from` (one Dijkstra over
/// the map with `planner`).
pub fn reachable_goal_near(
    map: &NavMap,
    planner: &mut AStar,
    from: Point2<f64>,
    goal: Point2<f64>,
    max_radius: f64,
) -> Result<Option<Point2<f64>>> {
    let start = map.cell_of("from", from)?;
    finite_at_least("max_radius", max_radius, 0.0, "a radius >= 0 m")?;
    map.cell_of("goal", goal)?;
    planner.dijkstra(map, start, f64::INFINITY)?;
    search(map, goal, max_radius, |x, y| !map.is_lethal_cell(x, y) && planner.cost_to((x, y)).is_some())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nav::config::NavConfig;
    use crate::nav::dynamic::DynamicFootprint;
    use crate::nav::navmap::tests::map_from;
    use nalgebra::Vector2;

    #[test]
    fn a_person_on_the_goal_moves_it_to_the_nearest_free_cell() {
        let rows = ["....................", "....................", "....................", "...................."];
        let cfg = NavConfig { robot_radius: 0.1, inflation_radius: 0.2, ..NavConfig::default() };
        let mut m = map_from(&rows, cfg);
        let goal = Point2::new(1.05, 0.15);
        assert_eq!(free_goal_near(&m, goal, 1.0), Ok(Some(goal)), "free: kept as is");
        m.set_dynamic_objects(&[DynamicFootprint::new(goal, 0.1, Vector2::zeros())], 0.0, 0.1).expect("valid");
        let g = free_goal_near(&m, goal, 1.0).expect("ok").expect("found");
        assert!(m.is_free(g).expect("finite"));
        let d = (g - goal).norm();
        assert!(d > 0.2 - 1e-9 && d < 0.31, "nearest free cell, {d} m away");
        assert_eq!(free_goal_near(&m, goal, 0.1), Ok(None), "none within 0.1 m");
        let mut a = AStar::new();
        let r = reachable_goal_near(&m, &mut a, Point2::new(0.05, 0.05), goal, 1.0).expect("ok").expect("found");
        assert!(m.is_free(r).expect("finite"));
        for (res, field) in [(free_goal_near(&m, goal, f64::NAN), "max_radius"), (free_goal_near(&m, Point2::new(9.0, 0.0), 1.0), "goal.x"), (free_goal_near(&m, goal, -1.0), "max_radius")] {
            let err = res.expect_err("invalid");
            assert!(err.to_string().contains(field), "{err}");
        }
    }

    #[test]
    fn unreachable_free_cells_are_skipped() {
        // The goal's room is walled off; the free cells beside the goal inside it are not
        // reachable from the robot on the left.
        let rows = ["....#....", "....#....", "....#...."];
        let cfg = NavConfig { robot_radius: 0.0, inflation_radius: 0.0, ..NavConfig::default() };
        let m = map_from(&rows, cfg);
        let mut a = AStar::new();
        let wall = Point2::new(0.45, 0.15);
        let near = free_goal_near(&m, wall, 1.0).expect("ok").expect("found");
        let reach = reachable_goal_near(&m, &mut a, Point2::new(0.05, 0.15), Point2::new(0.75, 0.15), 1.0).expect("ok");
        assert!(m.is_free(near).expect("finite"));
        let r = reach.expect("found on the robot's side");
        assert!(r.x < 0.45, "{r:?}");
    }
}
