//! Frontiers for active SLAM: known free cells next to unknown ones, grouped, and the next goal
//! chosen by expected new area against travel cost.
//!
//! # Frontier cells and groups
//! A frontier cell is a [`FREE`] cell with an [`UNKNOWN`] 4-neighbour; frontier cells that are
//! 8-neighbours form a group. A group's target is its cell nearest to its centroid.
//!
//! # The next goal
//! One Dijkstra from the robot over the navigation map, through **known** space only (unknown
//! cells are not entered, whatever the map's unknown policy: the robot drives to a frontier over
//! what it has seen). Each group of at least `min_size` cells with a reachable cell is scored
//! `gain − travel_weight · travel_cost`, where the target is the group's reachable cell nearest
//! its centroid, `travel_cost` its cost from the robot (m, weighted) and `gain` the area (m²) of
//! unknown cells within `sensor_range` of the target (or, with `sensor_range = 0`, the group's
//! area, size × cell²). The best score wins; when no group qualifies, exploration is over.
//!
//! With [`FrontierConfig::static_only`] the search ignores the dynamic layer (people and
//! vehicles and their predicted motion): whether a frontier is left *at all*, as against
//! reachable now. A walker in the only doorway shuts it for as long as their footprint and
//! prediction cover it (a person at 0.8 m/s with a 2 s prediction: several seconds); that is
//! a reason to wait, not the end of exploration.
//!
//! Under [`UnknownPolicy::Lethal`](super::config::UnknownPolicy::Lethal) unknown space is
//! inflated, so every frontier cell lies in lethal space and none is reachable: explore with
//! `Free` or `Cost`.

use nalgebra::Point2;

use crate::error::{CoreError, Result};
use crate::nav::astar::{AStar, GridCosts};
use crate::nav::config::{finite_at_least, out_of_range};
use crate::nav::navmap::{NavMap, FREE, UNKNOWN};

/// Parameters of [`next_frontier_goal`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrontierConfig {
    /// Groups smaller than this many cells are ignored (default 5).
    pub min_size: usize,
    /// Weight (m² of gain per m of travel) of the travel cost (default 1).
    pub travel_weight: f64,
    /// Radius (m) around a target in which unknown cells count as gain (default 3 m);
    /// 0 counts the group's own area instead.
    pub sensor_range: f64,
    /// Search the static map only: cells blocked by dynamic objects alone count as open
    /// (default false; see the [module documentation](self)).
    pub static_only: bool,
}

impl Default for FrontierConfig {
    fn default() -> Self {
        Self { min_size: 5, travel_weight: 1.0, sensor_range: 3.0, static_only: false }
    }
}

impl FrontierConfig {
    /// The configuration, or an error naming the first bad field.
    pub fn validate(&self) -> Result<()> {
        if self.min_size == 0 {
            return Err(out_of_range("frontier.min_size", 0.0, "at least 1 cell"));
        }
        finite_at_least("frontier.travel_weight", self.travel_weight, 0.0, ">= 0")?;
        finite_at_least("frontier.sensor_range", self.sensor_range, 0.0, "a range >= 0 m")?;
        if self.sensor_range > 1e4 {
            return Err(out_of_range("frontier.sensor_range", self.sensor_range, "at most 10 km"));
        }
        Ok(())
    }
}

/// A group of 8-connected frontier cells.
#[derive(Debug, Clone, PartialEq)]
pub struct FrontierGroup {
    /// Its cells (ix, iy).
    pub cells: Vec<(usize, usize)>,
    /// The mean of its cell centres (world).
    pub centroid: Point2<f64>,
    /// Its cell nearest to the centroid.
    pub target: (usize, usize),
}

impl FrontierGroup {
    /// Number of cells.
    pub fn size(&self) -> usize {
        self.cells.len()
    }
}

/// The goal chosen by [`next_frontier_goal`].
#[derive(Debug, Clone, PartialEq)]
pub struct FrontierGoal {
    /// Where to go (world): the centre of `cell`.
    pub target: Point2<f64>,
    /// The target cell: the group's reachable cell nearest its centroid.
    pub cell: (usize, usize),
    /// `gain − travel_weight · travel_cost`.
    pub score: f64,
    /// Expected new area (m²).
    pub gain: f64,
    /// Cost of travel from the robot (m, weighted).
    pub travel_cost: f64,
    /// Index of the chosen group in [`frontier_groups`]' order.
    pub group: usize,
    /// Number of frontier groups (of any size).
    pub groups: usize,
    /// Groups of at least `min_size` cells with a reachable cell.
    pub candidates: usize,
}

/// Whether cell `i` is a frontier cell.
fn is_frontier(map: &NavMap, i: usize) -> bool {
    let (w, h) = (map.width(), map.height());
    let c = map.classes();
    if c[i] != FREE {
        return false;
    }
    let (x, y) = (i % w, i / w);
    (x > 0 && c[i - 1] == UNKNOWN)
        || (x + 1 < w && c[i + 1] == UNKNOWN)
        || (y > 0 && c[i - w] == UNKNOWN)
        || (y + 1 < h && c[i + w] == UNKNOWN)
}

/// The frontier groups of `map`, in order of their first cell (row-major).
pub fn frontier_groups(map: &NavMap) -> Vec<FrontierGroup> {
    let (w, h) = (map.width(), map.height());
    let n = w * h;
    let frontier: Vec<bool> = (0..n).map(|i| is_frontier(map, i)).collect();
    let mut seen = vec![false; n];
    let mut groups = Vec::new();
    let mut stack = Vec::new();
    for start in 0..n {
        if !frontier[start] || seen[start] {
            continue;
        }
        seen[start] = true;
        stack.push(start);
        let mut cells = Vec::new();
        while let Some(i) = stack.pop() {
            let (x, y) = (i % w, i / w);
            cells.push((x, y));
            for ny in y.saturating_sub(1)..=(y + 1).min(h - 1) {
                for nx in x.saturating_sub(1)..=(x + 1).min(w - 1) {
                    let j = ny * w + nx;
                    if frontier[j] && !seen[j] {
                        seen[j] = true;
                        stack.push(j);
                    }
                }
            }
        }
        cells.sort_by_key(|&(x, y)| (y, x));
        let k = cells.len() as f64;
        let sum = cells.iter().fold(nalgebra::Vector2::zeros(), |s, &(x, y)| s + map.cell_to_world(x, y).coords);
        let centroid = Point2::from(sum / k);
        let target = nearest(map, &cells, centroid, |_| true).unwrap_or(cells[0]);
        groups.push(FrontierGroup { cells, centroid, target });
    }
    groups
}

fn nearest(map: &NavMap, cells: &[(usize, usize)], p: Point2<f64>, ok: impl Fn((usize, usize)) -> bool) -> Option<(usize, usize)> {
    cells
        .iter()
        .copied()
        .filter(|&c| ok(c))
        .min_by(|&a, &b| {
            let da = (map.cell_to_world(a.0, a.1) - p).norm_squared();
            let db = (map.cell_to_world(b.0, b.1) - p).norm_squared();
            da.total_cmp(&db)
        })
}

/// The map seen through known space only: unknown cells are blocked, and with `static_only`
/// the dynamic layer is left out (static lethal cells blocked, static weights).
struct KnownSpace<'a> {
    map: &'a NavMap,
    static_only: bool,
}

impl GridCosts for KnownSpace<'_> {
    #[inline]
    fn width(&self) -> usize {
        self.map.width()
    }
    #[inline]
    fn height(&self) -> usize {
        self.map.height()
    }
    #[inline]
    fn blocked(&self, i: usize) -> bool {
        let lethal = if self.static_only { self.map.static_lethal()[i] != 0 } else { self.map.blocked(i) };
        lethal || self.map.classes()[i] == UNKNOWN
    }
    #[inline]
    fn weight(&self, i: usize) -> f64 {
        if self.static_only {
            self.map.static_weight_of(i)
        } else {
            self.map.weight(i)
        }
    }
}

fn unknown_within(map: &NavMap, cell: (usize, usize), range: f64) -> usize {
    let r = (range / map.resolution()).floor() as i64;
    let (w, h) = (map.width() as i64, map.height() as i64);
    let c = map.classes();
    let mut count = 0;
    for dy in -r..=r {
        let y = cell.1 as i64 + dy;
        if y < 0 || y >= h {
            continue;
        }
        let half = ((r * r - dy * dy) as f64).sqrt().floor() as i64;
        let (x0, x1) = ((cell.0 as i64 - half).max(0), (cell.0 as i64 + half).min(w - 1));
        for x in x0..=x1 {
            count += usize::from(c[(y * w + x) as usize] == UNKNOWN);
        }
    }
    count
}

/// The next exploration goal from `robot` (see the [module documentation](self)), or `None`
/// when no reachable frontier group of at least `config.min_size` cells is left. Errors when
/// `robot` is not finite or off the map, or the config is invalid.
pub fn next_frontier_goal(
    map: &NavMap,
    planner: &mut AStar,
    robot: Point2<f64>,
    config: &FrontierConfig,
) -> Result<Option<FrontierGoal>> {
    next_frontier_goal_excluding(map, planner, robot, config, &[])
}

/// [`next_frontier_goal`], leaving out every group whose target lies within one of the
/// `exclude` discs (centre, radius in m): goals the caller found it could not plan to.
pub fn next_frontier_goal_excluding(
    map: &NavMap,
    planner: &mut AStar,
    robot: Point2<f64>,
    config: &FrontierConfig,
    exclude: &[(Point2<f64>, f64)],
) -> Result<Option<FrontierGoal>> {
    config.validate()?;
    for (i, (c, r)) in exclude.iter().enumerate() {
        for (name, v) in [("x", c.x), ("y", c.y), ("radius", *r)] {
            crate::error::finite(&format!("exclude[{i}].{name}"), v)?;
        }
    }
    let start = map.cell_of("robot", robot)?;
    let groups = frontier_groups(map);
    if groups.is_empty() {
        return Ok(None);
    }
    planner.dijkstra(&KnownSpace { map, static_only: config.static_only }, start, f64::INFINITY)?;
    let area = map.resolution() * map.resolution();
    let mut best: Option<FrontierGoal> = None;
    let mut candidates = 0;
    for (k, g) in groups.iter().enumerate() {
        if g.size() < config.min_size {
            continue;
        }
        let Some(cell) = nearest(map, &g.cells, g.centroid, |c| planner.cost_to(c).is_some()) else {
            continue;
        };
        let target = map.cell_to_world(cell.0, cell.1);
        if exclude.iter().any(|(c, r)| (target - c).norm() <= *r) {
            continue;
        }
        candidates += 1;
        let travel = planner.cost_to(cell).ok_or_else(|| CoreError::Config {
            source_name: "frontier".into(),
            message: "a reached cell lost its cost".into(),
        })? * map.resolution();
        let gain = if config.sensor_range > 0.0 {
            unknown_within(map, cell, config.sensor_range) as f64 * area
        } else {
            g.size() as f64 * area
        };
        let score = gain - config.travel_weight * travel;
        if best.as_ref().is_none_or(|b| score > b.score) {
            best = Some(FrontierGoal {
                target,
                cell,
                score,
                gain,
                travel_cost: travel,
                group: k,
                groups: 0,
                candidates: 0,
            });
        }
    }
    Ok(best.map(|b| FrontierGoal { groups: groups.len(), candidates, ..b }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nav::config::{NavConfig, UnknownPolicy};
    use crate::nav::dynamic::DynamicFootprint;
    use crate::nav::navmap::tests::map_from;
    use nalgebra::Vector2;

    fn cfg() -> NavConfig {
        NavConfig { robot_radius: 0.0, inflation_radius: 0.0, unknown: UnknownPolicy::Cost(0.5), ..NavConfig::default() }
    }

    #[test]
    fn frontiers_are_grouped_and_the_best_trade_off_wins() {
        // A corridor with a big unknown area far right and a small one near the robot (left).
        let rows = [
            "??..................??????????",
            "??..................??????????",
            "....................??????????",
            "....................??????????",
            "....................??????????",
        ];
        let m = map_from(&rows, cfg());
        let groups = frontier_groups(&m);
        assert_eq!(groups.len(), 2, "{groups:?}");
        let sizes: Vec<usize> = groups.iter().map(FrontierGroup::size).collect();
        assert!(sizes.contains(&5) && sizes.contains(&4), "{sizes:?}");
        let mut a = AStar::new();
        let robot = Point2::new(0.25, 0.05);
        let fc = FrontierConfig { min_size: 3, travel_weight: 0.1, sensor_range: 1.0, static_only: false };
        let g = next_frontier_goal(&m, &mut a, robot, &fc).expect("ok").expect("goal");
        assert!(g.target.x > 1.5, "the big unknown area is worth the trip: {g:?}");
        assert_eq!((g.groups, g.candidates), (2, 2));
        let near = next_frontier_goal(&m, &mut a, robot, &FrontierConfig { travel_weight: 10.0, ..fc }).expect("ok").expect("goal");
        assert!(near.target.x < 0.5, "travel expensive: the near one: {near:?}");
        assert!(near.score < g.score);
        // Leaving out the far group's target leaves the near one.
        let excluded =
            next_frontier_goal_excluding(&m, &mut a, robot, &fc, &[(g.target, 0.2)]).expect("ok").expect("goal");
        assert!(excluded.target.x < 0.5, "{excluded:?}");
        assert!(next_frontier_goal_excluding(&m, &mut a, robot, &fc, &[(g.target, f64::NAN)]).is_err());
        let big_only = next_frontier_goal(&m, &mut a, robot, &FrontierConfig { min_size: 5, ..fc }).expect("ok").expect("goal");
        assert!(big_only.target.x > 1.5);
        assert_eq!(next_frontier_goal(&m, &mut a, robot, &FrontierConfig { min_size: 6, ..fc }), Ok(None));
    }

    #[test]
    fn exploration_ends_when_no_frontier_is_reachable() {
        // The only frontier is behind a wall, in a closed room.
        let rows = ["......#...?", "......#...?", "......#...?"];
        let m = map_from(&rows, cfg());
        let mut a = AStar::new();
        let fc = FrontierConfig { min_size: 1, ..FrontierConfig::default() };
        assert_eq!(frontier_groups(&m).len(), 1);
        assert_eq!(next_frontier_goal(&m, &mut a, Point2::new(0.05, 0.05), &fc), Ok(None));
        let g = next_frontier_goal(&m, &mut a, Point2::new(0.75, 0.05), &fc).expect("ok").expect("inside the room");
        assert_eq!(g.cell.0, 9);
        let done = map_from(&["....", "...."], cfg());
        assert_eq!(next_frontier_goal(&done, &mut a, Point2::new(0.05, 0.05), &fc), Ok(None), "all known");
        let err = next_frontier_goal(&m, &mut a, Point2::new(f64::NAN, 0.0), &fc).expect_err("NaN");
        assert!(err.to_string().contains("robot.x"), "{err}");
        let err = next_frontier_goal(&m, &mut a, Point2::new(0.05, 0.05), &FrontierConfig { min_size: 0, ..fc }).expect_err("bad");
        assert!(err.to_string().contains("frontier.min_size"), "{err}");
    }

    #[test]
    fn a_walker_in_the_only_door_hides_the_frontier_now_but_not_in_the_static_map() {
        // A room (left) whose only door (the gap in the wall, column 6) leads to unknown space;
        // a walker stands in the door.
        let rows = ["......#...?", "..........?", "......#...?"];
        let mut m = map_from(&rows, cfg());
        let mut a = AStar::new();
        let robot = Point2::new(0.05, 0.15);
        let fc = FrontierConfig { min_size: 1, ..FrontierConfig::default() };
        assert!(next_frontier_goal(&m, &mut a, robot, &fc).expect("ok").is_some(), "the door is open");
        let walker = DynamicFootprint::new(Point2::new(0.65, 0.15), 0.05, Vector2::zeros());
        assert!(m.set_dynamic_objects(&[walker], 0.0, 0.1).expect("valid") > 0);
        assert_eq!(next_frontier_goal(&m, &mut a, robot, &fc), Ok(None), "the walker shuts the door");
        let any = FrontierConfig { static_only: true, ..fc };
        let g = next_frontier_goal(&m, &mut a, robot, &any).expect("ok").expect("a frontier is left behind the walker");
        assert_eq!(g.cell.0, 9);
        // A wall (static) in the door still ends exploration, static_only or not.
        let shut = map_from(&["......#...?", "......#...?", "......#...?"], cfg());
        assert_eq!(next_frontier_goal(&shut, &mut a, robot, &any), Ok(None));
    }
}
