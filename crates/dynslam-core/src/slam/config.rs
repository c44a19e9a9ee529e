//! Parameters of the SLAM pipeline, with documented defaults (tuned on FR079, a 1° lidar at
//! 4 Hz in an office building; see `benches/slam_speed.py`).

use serde::{Deserialize, Serialize};

use crate::error::{finite, CoreError, Result};

/// Parameters of [`super::Slam`]. Angles are in degrees.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SlamConfig {
    /// Returns at or below this range are dropped (m). Default 0.1.
    pub min_range: f64,
    /// Returns at or beyond this range are dropped, whatever the sensor's maximum (m): far
    /// returns are sparse and grazing. Default 30.
    pub max_range: f64,
    /// Fewest valid returns a scan needs to be matched; one with fewer keeps the predicted pose.
    /// Default 20.
    pub min_points: usize,
    /// Voxel size the scan is thinned to before matching (m). Default 0.05.
    pub match_voxel: f64,
    /// Cell size of the maps (m). Default 0.05.
    pub resolution: f64,
    /// Kernel width of the likelihood field (m). Default 0.06.
    pub sigma: f64,
    /// Keyframes in the local map the front end matches against. Default 30.
    pub local_keyframes: usize,
    /// Translation window of the front end's correlative search (± m). Default 0.3.
    pub search_linear: f64,
    /// Rotation window of the front end's correlative search (± degrees). Default 15.
    pub search_angular: f64,
    /// Range at which the search's rotation step moves a point by one cell (m); farther points
    /// move more, which the refinement absorbs. Default 10.
    pub search_step_range: f64,
    /// Least correlative score of a front-end match; below it the scan keeps its predicted
    /// pose. Default 0.15.
    pub min_match_score: f64,
    /// Weight of the squared distance to the predicted pose in the search (1/m²). Default 2.
    pub penalty_translation: f64,
    /// Weight of the rotation from the predicted pose in the search (1/rad). Default 0.5.
    pub penalty_rotation: f64,
    /// Most refinement iterations. Default 20.
    pub refine_iterations: usize,
    /// Pull of the refinement to the correlative search's translation (1/m², against the
    /// points' mean squared distance to the map): it holds only where the scan leaves a
    /// direction free. Default 0.005.
    pub refine_translation_weight: f64,
    /// Pull of the refinement to the correlative search's rotation (1/rad², likewise).
    /// Default 0.005.
    pub refine_rotation_weight: f64,
    /// A scan becomes a keyframe once it is this far from the last keyframe (m). Default 0.25.
    pub keyframe_distance: f64,
    /// ... or turned this much from it (degrees). Default 10.
    pub keyframe_angle: f64,
    /// In mapped space, reuse keyframes instead of adding new ones: a scan due to become a
    /// keyframe whose trusted match was made against a local map holding a keyframe within
    /// [`SlamConfig::keyframe_distance`] and [`SlamConfig::keyframe_angle`] of it takes that
    /// keyframe as its reference instead, so that driving through mapped space adds no
    /// keyframes, graph nodes or loop closures. Off: every due scan becomes a keyframe (the
    /// behaviour before). Default true.
    pub reuse_keyframes: bool,
    /// The laser's pose in the robot (odometry) frame [x, y, θ in degrees]. Default 0.
    pub laser_offset: [f64; 3],
    /// Whether loop closure runs. Default true.
    pub loop_closure: bool,
    /// Keyframes within this distance of a new keyframe are loop candidates (m). Default 5.
    pub loop_radius: f64,
    /// ... if at least this much path lies between them (m). Default 10.
    pub loop_min_travel: f64,
    /// Keyframes on each side of a candidate that make up its map. Default 10.
    pub loop_chain: usize,
    /// Most candidates tried per keyframe, nearest first. Default 2.
    pub loop_max_candidates: usize,
    /// Translation window of the loop search (± m). Default 1.5.
    pub loop_search_linear: f64,
    /// Rotation window of the loop search (± degrees). Default 20.
    pub loop_search_angular: f64,
    /// Least score of a loop closure, both in the search and after refinement. Default 0.55.
    pub loop_min_score: f64,
    /// Standard deviation floor of a match's translation (m): the refinement's own estimate is
    /// far too confident, for neighbouring points' errors are not independent. Default 0.02.
    pub match_sigma_translation: f64,
    /// Standard deviation floor of a match's rotation (degrees). Default 0.5.
    pub match_sigma_rotation: f64,
    /// Width of the Cauchy kernel on loop closures (standard deviations). Default 3.
    pub kernel_width: f64,
    /// Gauss-Newton iterations of the pose graph after a loop closure. Default 3.
    pub graph_iterations: usize,
    /// Gauss-Newton iterations of the final optimisation ([`super::Slam::finish`]). Default 20.
    pub final_iterations: usize,
    /// Least information a match must carry along a direction of the pose to be trusted along
    /// it: the eigenvalues of the refinement's Hessian per scan point, rotation scaled by the
    /// points' RMS range so that all three are unitless in [0, 1] (a point whose surface faces
    /// a direction adds up to 1/n). Along weaker directions (the axis of a corridor; in an open
    /// field, the turn-and-slide of a scan that only sees one person) the pose keeps the motion
    /// prior's and the scan counts as under-constrained. 0 trusts every match. Default 0.01.
    pub min_constraint: f64,
    /// Fastest plausible motion of the laser (m/s): a match that moves it faster from the last
    /// scan (plus [`SlamConfig::jump_slack_translation`]) is rejected for the motion prior, and
    /// constant-velocity predictions are capped to it. Default 3.
    pub max_speed: f64,
    /// Fastest plausible turn (degrees/s), likewise (plus
    /// [`SlamConfig::jump_slack_rotation`]). Default 180.
    pub max_turn_rate: f64,
    /// Allowance on the speed limit for stamp jitter (m per scan). Default 0.1.
    pub jump_slack_translation: f64,
    /// Allowance on the turn-rate limit for stamp jitter (degrees per scan). Default 5.
    pub jump_slack_rotation: f64,
    /// Time constant (s) with which a constant-velocity prediction fades along the directions
    /// the matches do not constrain: with no odometry the motion there is unknown, and
    /// extrapolating it forever lets the path run away. 0 stops at once. Default 2.
    pub fallback_decay: f64,
}

impl Default for SlamConfig {
    fn default() -> Self {
        Self {
            min_range: 0.1,
            max_range: 30.0,
            min_points: 20,
            match_voxel: 0.05,
            resolution: 0.05,
            sigma: 0.06,
            local_keyframes: 30,
            search_linear: 0.3,
            search_angular: 15.0,
            search_step_range: 10.0,
            min_match_score: 0.15,
            penalty_translation: 2.0,
            penalty_rotation: 0.5,
            refine_iterations: 20,
            refine_translation_weight: 0.005,
            refine_rotation_weight: 0.005,
            keyframe_distance: 0.25,
            keyframe_angle: 10.0,
            reuse_keyframes: true,
            laser_offset: [0.0; 3],
            loop_closure: true,
            loop_radius: 5.0,
            loop_min_travel: 10.0,
            loop_chain: 10,
            loop_max_candidates: 2,
            loop_search_linear: 1.5,
            loop_search_angular: 20.0,
            loop_min_score: 0.55,
            match_sigma_translation: 0.02,
            match_sigma_rotation: 0.5,
            kernel_width: 3.0,
            graph_iterations: 3,
            final_iterations: 20,
            min_constraint: 0.01,
            max_speed: 3.0,
            max_turn_rate: 180.0,
            jump_slack_translation: 0.1,
            jump_slack_rotation: 5.0,
            fallback_decay: 2.0,
        }
    }
}

impl SlamConfig {
    /// A configuration from a JSON object (missing keys take their defaults); `source` names
    /// it in errors.
    pub fn from_json(text: &str, source: &str) -> Result<Self> {
        let cfg: Self = serde_json::from_str(text).map_err(|e| CoreError::Config { source_name: source.to_string(), message: e.to_string() })?;
        cfg.validate().map_err(|e| CoreError::Config { source_name: source.to_string(), message: e.to_string() })?;
        Ok(cfg)
    }

    /// The configuration as JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<()> {
        let within = |field: &str, v: f64, lo: f64, hi: f64, open_low: bool| -> Result<()> {
            finite(field, v)?;
            let low_ok = if open_low { v > lo } else { v >= lo };
            if !low_ok || v > hi {
                let bracket = if open_low { "(" } else { "[" };
                return Err(CoreError::OutOfRange { field: field.into(), value: v, expected: format!("in {bracket}{lo}, {hi}]") });
            }
            Ok(())
        };
        within("min_range", self.min_range, 0.0, 1e3, false)?;
        within("max_range", self.max_range, self.min_range, 1e4, true)?;
        within("match_voxel", self.match_voxel, 0.0, 10.0, false)?;
        within("resolution", self.resolution, 0.005, 1.0, false)?;
        within("sigma", self.sigma, 0.0, 2.0, true)?;
        within("search_linear", self.search_linear, 0.0, 5.0, false)?;
        within("search_angular", self.search_angular, 0.0, 180.0, false)?;
        within("search_step_range", self.search_step_range, 0.0, 1e3, true)?;
        within("min_match_score", self.min_match_score, 0.0, 1.0, false)?;
        within("penalty_translation", self.penalty_translation, 0.0, 1e6, false)?;
        within("penalty_rotation", self.penalty_rotation, 0.0, 1e6, false)?;
        within("refine_translation_weight", self.refine_translation_weight, 0.0, 1e6, false)?;
        within("refine_rotation_weight", self.refine_rotation_weight, 0.0, 1e6, false)?;
        within("keyframe_distance", self.keyframe_distance, 0.0, 100.0, true)?;
        within("keyframe_angle", self.keyframe_angle, 0.0, 360.0, true)?;
        for (k, v) in self.laser_offset.iter().enumerate() {
            finite(&format!("laser_offset[{k}]"), *v)?;
        }
        within("loop_radius", self.loop_radius, 0.0, 1e3, false)?;
        within("loop_min_travel", self.loop_min_travel, 0.0, 1e6, false)?;
        within("loop_search_linear", self.loop_search_linear, 0.0, 20.0, false)?;
        within("loop_search_angular", self.loop_search_angular, 0.0, 180.0, false)?;
        within("loop_min_score", self.loop_min_score, 0.0, 1.0, false)?;
        within("match_sigma_translation", self.match_sigma_translation, 0.0, 10.0, true)?;
        within("match_sigma_rotation", self.match_sigma_rotation, 0.0, 90.0, true)?;
        within("kernel_width", self.kernel_width, 0.0, 1e6, true)?;
        within("min_constraint", self.min_constraint, 0.0, 1.0, false)?;
        within("max_speed", self.max_speed, 0.0, 1e4, true)?;
        within("max_turn_rate", self.max_turn_rate, 0.0, 1e6, true)?;
        within("jump_slack_translation", self.jump_slack_translation, 0.0, 1e3, false)?;
        within("jump_slack_rotation", self.jump_slack_rotation, 0.0, 360.0, false)?;
        within("fallback_decay", self.fallback_decay, 0.0, 1e6, false)?;
        // A scan's map spans twice its range: keep that to a grid a few hundred MB can hold.
        if self.max_range / self.resolution > 4000.0 {
            return Err(CoreError::OutOfRange {
                field: "max_range".into(),
                value: self.max_range,
                expected: format!("at most 4000 cells of resolution ({} m)", 4000.0 * self.resolution),
            });
        }
        if self.local_keyframes == 0 {
            return Err(CoreError::OutOfRange { field: "local_keyframes".into(), value: 0.0, expected: ">= 1".into() });
        }
        if self.min_points == 0 {
            return Err(CoreError::OutOfRange { field: "min_points".into(), value: 0.0, expected: ">= 1".into() });
        }
        if self.refine_iterations == 0 {
            return Err(CoreError::OutOfRange { field: "refine_iterations".into(), value: 0.0, expected: ">= 1".into() });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_round_trip() {
        let cfg = SlamConfig::default();
        cfg.validate().expect("valid");
        assert_eq!(SlamConfig::from_json(&cfg.to_json(), "json").expect("valid"), cfg);
    }

    #[test]
    fn bad_fields_are_named() {
        let err = SlamConfig::from_json(r#"{"sigma": -1}"#, "cfg").expect_err("negative");
        assert!(err.to_string().contains("sigma"), "{err}");
        let err = SlamConfig::from_json(r#"{"bogus": 1}"#, "cfg.json").expect_err("unknown key");
        assert!(err.to_string().contains("cfg.json") && err.to_string().contains("bogus"));
        let err = SlamConfig::from_json(r#"{"max_range": 0.05}"#, "cfg").expect_err("below min_range");
        assert!(err.to_string().contains("max_range"), "{err}");
        for (key, bad) in [("min_constraint", "1.5"), ("max_speed", "0"), ("max_turn_rate", "-1"), ("jump_slack_translation", "-0.1"), ("fallback_decay", "-1")] {
            let err = SlamConfig::from_json(&format!(r#"{{"{key}": {bad}}}"#), "cfg").expect_err(key);
            assert!(err.to_string().contains(key), "{err}");
        }
    }
}
