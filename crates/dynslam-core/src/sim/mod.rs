//! The simulator: worlds with walls, obstacles and glass, moving people and carts, and a lidar
//! whose every beam carries ground truth.
//!
//! A scenario is a text description ([`spec::ScenarioSpec`], TOML or JSON); [`Simulator`] turns
//! it into scans. The built-in scenarios of [`scenarios`] mirror the tests and failure cases of
//! the paper.

pub mod lidar;
pub mod mover;
pub mod path;
pub mod raycast;
pub mod realistic;
pub mod scenarios;
pub mod simulator;
pub mod spec;

pub use lidar::Lidar;
pub use simulator::{MoverState, SimScan, Simulator, LABEL_NO_RETURN, LABEL_SPURIOUS, LABEL_STATIC};
pub use realistic::{OdometryModel, RealisticModel};
pub use spec::{NoiseModel, ScenarioSpec};
