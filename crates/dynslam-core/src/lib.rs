//! dynslam-core: the pure-Rust core of dynslam.
//!
//! Everything that loops over points, beams or cells lives here; the Python package only moves
//! data in and out. The crate has no Python dependency and is tested with `cargo test`.
//!
//! # One vector type
//! The core does all its geometry with [`nalgebra`] 0.34 in `f64`. Ray casting uses `parry2d-f64`
//! 0.25, the last parry release built on nalgebra (0.26 and newer moved to glam types). Taking
//! that release means the simulator hands parry the very points and isometries the rest of the
//! core uses, with no conversion layer and no second vector type to keep in step. Should a later
//! parry be needed, the conversion belongs in [`sim::raycast`] alone.
//!
//! # Modules
//! - [`geometry`]: poses and the scan-to-global transform (Eq. 1 of the paper).
//! - [`grid`]: the occupancy grid map: log-odds cells, beam ray casting, growing or fixed bounds.
//! - [`slam`]: 2D SLAM: correlative + Gauss-Newton scan matching, loop closure, SE(2) pose graph.
//! - [`sim`]: worlds, movers, the lidar model and the ray caster of the simulator.
//! - [`detect`]: dynamic-object detection (clustering, eigen-features, segment matching, the
//!   free-space test; the paper's literal mode or the improved default) and tracking.
//! - [`nav`]: navigation: inflated cost map with dynamic objects, grid A*, free goals, smoothing,
//!   path conflicts, frontier exploration, and the velocity check against predicted movers.
//! - [`error`]: the one error enum every fallible function returns.

#![warn(missing_docs)]

pub mod detect;
pub mod error;
pub mod geometry;
pub mod grid;
pub mod nav;
pub mod sim;
pub mod slam;

pub use error::{CoreError, Result};
pub use geometry::{Pose2, RangeLimits, ScanPoints};
