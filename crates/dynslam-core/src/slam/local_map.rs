//! A map made of some keyframes' surfaces, ready for matching: the likelihood field and its
//! branch-and-bound max-grids, and the two-stage match (correlative search, then refinement).

use nalgebra::{Matrix3, Point2};

use super::correlative::{self, PriorPenalty, SearchGrid, SearchWindow};
use super::field::LikelihoodField;
use super::preprocess::Segment;
use super::refine::{self, RefineParams, Refined};
use crate::geometry::Pose2;

/// A likelihood field with the max-grids of its correlative search, in a frame of its own.
///
/// The map's cells are laid out in its frame, whose world pose is [`LocalMap::frame`]: when
/// the pose graph moves the keyframes the map was made of rigidly together, moving the frame
/// is all it takes to follow them, with no rebuild.
#[derive(Debug, Clone, PartialEq)]
pub struct LocalMap {
    field: LikelihoodField,
    grid: SearchGrid,
    sigma: f64,
    frame: Pose2,
}

/// How a scan is matched against a [`LocalMap`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MatchParams {
    /// The correlative search window around the prior.
    pub window: SearchWindow,
    /// Rotation step of the search (rad).
    pub step: f64,
    /// Least correlative score (mean likelihood, penalised) of an accepted match.
    pub min_score: f64,
    /// Preference for poses near the prior in the search.
    pub penalty: PriorPenalty,
    /// The refinement.
    pub refine: RefineParams,
}

impl LocalMap {
    /// The map of `segments` (in the map's frame, whose world pose is `frame`) at `resolution`
    /// with kernel width `sigma`, with max-grids for search windows of up to `window` metres
    /// and `margin` metres of room on every side for later [`LocalMap::insert`]s.
    pub fn build(segments: &[Segment], frame: Pose2, resolution: f64, sigma: f64, window: f64, margin: f64) -> Self {
        let field = LikelihoodField::build(segments, resolution, sigma, margin);
        // Enough levels that the top one's blocks are about half the window wide.
        let cells = (window / resolution).ceil().max(1.0) as usize;
        let depth = (usize::BITS - cells.leading_zeros()) as usize + 1;
        let grid = SearchGrid::new(&field, depth);
        Self { field, grid, sigma, frame }
    }

    /// The likelihood field.
    pub fn field(&self) -> &LikelihoodField {
        &self.field
    }

    /// World pose of the map's frame.
    pub fn frame(&self) -> Pose2 {
        self.frame
    }

    /// Moves the map's frame (and with it the whole map) to `frame`.
    pub fn set_frame(&mut self, frame: Pose2) {
        self.frame = frame;
    }

    /// Adds `segments` (map frame) if the grid has room for all of them; returns whether it
    /// did (nothing is added otherwise).
    pub fn insert(&mut self, segments: &[Segment]) -> bool {
        if !self.field.covers(segments) {
            return false;
        }
        let dirty = self.field.insert(segments);
        self.grid.refresh(&self.field, &dirty);
        true
    }

    /// Matches `points` (laser frame) around `prior` (world): the correlative search, then the
    /// refinement from its result. `None` when the search finds nothing above its threshold.
    /// The result is in the world frame, its Hessian too.
    pub fn match_scan(&self, points: &[Point2<f64>], prior: Pose2, params: &MatchParams) -> Option<Refined> {
        let to_map = inverse(&self.frame);
        let local_prior = to_map.compose(&prior);
        let coarse = correlative::search(&self.grid, points, local_prior, params.window, params.step, params.min_score, params.penalty)?;
        // The refinement is pulled to the search's pose, not the prior: where the scan fixes a
        // direction the search is within a cell of the truth there, and where it does not (along
        // a corridor) the search's penalty has kept it at the prior.
        let mut fit = refine::refine(&self.field, points, coarse.pose, coarse.pose, self.sigma, &params.refine);
        fit.pose = self.frame.compose(&fit.pose);
        // A world perturbation (δt, δθ) is (R_fᵀ δt, δθ) in the map: H_world = Bᵀ H_map B.
        let (s, c) = self.frame.theta.sin_cos();
        let b = Matrix3::new(c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0);
        fit.hessian = b.transpose() * fit.hessian * b;
        Some(fit)
    }
}

/// The inverse of a pose.
pub fn inverse(p: &Pose2) -> Pose2 {
    let (s, c) = p.theta.sin_cos();
    Pose2::new(-(c * p.x + s * p.y), s * p.x - c * p.y, -p.theta)
}

/// `a⁻¹ ∘ b`: `b` in the frame of `a`.
pub fn between(a: &Pose2, b: &Pose2) -> Pose2 {
    inverse(a).compose(b)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_moved_frame_moves_the_match() {
        // A room's walls, seen from a pose; the map built in a frame rotated and shifted.
        let corners = [(-4.0, -3.0), (4.0, -3.0), (4.0, 1.0), (2.0, 1.0), (2.0, 3.0), (-4.0, 3.0)];
        let world: Vec<Segment> = (0..corners.len())
            .map(|k| {
                let (a, b) = (corners[k], corners[(k + 1) % corners.len()]);
                (Point2::new(a.0, a.1), Point2::new(b.0, b.1))
            })
            .collect();
        let frame = Pose2::new(1.0, -2.0, 0.7);
        let to_frame = inverse(&frame).isometry();
        let in_frame: Vec<Segment> = world.iter().map(|(a, b)| (to_frame * a, to_frame * b)).collect();
        let map = LocalMap::build(&in_frame, frame, 0.05, 0.05, 0.3, 1.0);
        let truth = Pose2::new(0.3, 0.2, 0.1);
        let inv = truth.isometry().inverse();
        let mut pts = Vec::new();
        for (a, b) in &world {
            for i in 0..60 {
                pts.push(inv * (a + (b - a) * (i as f64 + 0.5) / 60.0));
            }
        }
        let params = MatchParams {
            window: SearchWindow { linear: 0.3, angular: 0.2 },
            step: correlative::angular_step(0.05, 6.0),
            min_score: 0.1,
            penalty: PriorPenalty::default(),
            refine: RefineParams { iterations: 30, translation_weight: 0.0, rotation_weight: 0.0 },
        };
        let fit = map.match_scan(&pts, Pose2::new(0.2, 0.1, 0.0), &params).expect("a match");
        assert!((fit.pose.x - truth.x).abs() < 1e-3 && (fit.pose.y - truth.y).abs() < 1e-3, "{fit:?}");
        assert!((fit.pose.theta - truth.theta).abs() < 1e-3, "{fit:?}");
        assert!(between(&Pose2::new(1.0, 2.0, 0.5), &Pose2::new(1.0, 2.0, 0.5)).x.abs() < 1e-12);
    }
}
