//! Dynamic-object detection and tracking: the paper's Algorithm 1 and its improved default.
//!
//! - [`cluster`], [`features`], [`matching`], [`roi`], [`visibility`]: the stages;
//!   [`blind`]: the beams that have never returned, which [`visibility`] does not ask;
//! - [`detector`] runs them, in the paper's literal mode or the improved default;
//! - [`tracking`] and [`assignment`]: tracks of detected objects over time.

pub mod assignment;
pub mod blind;
pub mod cluster;
pub mod detector;
pub mod features;
pub mod matching;
pub mod roi;
pub mod tracking;
pub mod visibility;
