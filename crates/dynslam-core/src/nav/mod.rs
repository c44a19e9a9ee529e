//! Navigation among moving people: the cost map, grid A*, goals, smoothing, path checks and
//! frontier exploration.
//!
//! # Pipeline
//! 1. [`NavMap`] turns an [`OccupancyGrid`](crate::grid::OccupancyGrid) (or raw ROS occupancy
//!    values) into costs: an exact Euclidean distance transform of the obstacles
//!    ([`distance`]), lethal within the robot radius, a cost falling off exponentially out to the
//!    inflation radius, and unknown space free, lethal or at a given cost ([`NavConfig`]).
//! 2. Dynamic objects ([`DynamicFootprint`]: centre, radius, velocity from the tracker) are
//!    stamped with their predicted positions over a short horizon
//!    ([`NavMap::set_dynamic_objects`]); a [`DynamicLayer`] forgets objects not seen again.
//! 3. [`AStar`] plans on the map: 8-connected, octile heuristic, no corner cutting, optimal cost,
//!    scratch buffers reused across queries ([`astar`]).
//! 4. When an object stands on the goal, [`free_goal_near`] picks the nearest free cell around
//!    it ([`goal`]). [`shortcut`] and [`resample`] smooth the path for a holonomic robot
//!    ([`smooth`]).
//! 5. While following it, [`distance_to_path`] and [`first_conflict`] tell how close objects
//!    come to the path still ahead (the 0.5 m rule) ([`path`]); [`path_ahead`],
//!    [`distances_to_polyline`] and [`simplify`] turn it into the few waypoints a radio link
//!    carries ([`simplify`](mod@simplify)), and [`choose_velocity`] is the last check against
//!    the movers ([`avoid`]).
//! 6. For active SLAM, [`next_frontier_goal`] picks the next frontier by expected new area
//!    against travel cost, and returns `None` when none reachable is left ([`frontier`]).
//!
//! [`flood_fill`] finds the cells a robot can reach ([`flood`]); [`testgrid`] generates the
//! deterministic grids of the benchmarks.

pub mod astar;
pub mod avoid;
pub mod config;
pub mod distance;
pub mod dynamic;
pub mod flood;
pub mod flow;
pub mod frontier;
pub mod goal;
pub mod navmap;
pub mod path;
pub mod simplify;
pub mod smooth;
pub mod testgrid;

pub use astar::{AStar, BinaryGrid, GridCosts, GridPath, WeightGrid};
pub use avoid::{choose_velocity, AvoidConfig, Choice, LethalCells, MovingObstacle};
pub use config::{NavConfig, UnknownPolicy};
pub use dynamic::{DynamicFootprint, DynamicLayer};
pub use flood::flood_fill;
pub use flow::FlowMap;
pub use frontier::{
    frontier_groups, next_frontier_goal, next_frontier_goal_excluding, FrontierConfig, FrontierGoal, FrontierGroup,
};
pub use goal::{free_goal_near, reachable_goal_near};
pub use navmap::{NavMap, Plan, MAX_PADDED_CELLS};
pub use path::{distance_to_path, distances_to_polyline, first_conflict, path_ahead, Conflict, PathProximity};
pub use simplify::simplify;
pub use smooth::{resample, shortcut};
