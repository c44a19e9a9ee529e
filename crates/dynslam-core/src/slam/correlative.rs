//! Correlative scan matching by branch and bound (Olson 2009; Hess et al. 2016).
//!
//! The search tries every pose of a window around a prior, on the grid's cells and on rotation
//! steps fine enough that the farthest point moves by at most one cell, and returns the pose of
//! highest score (the mean likelihood of the scan's points). Trying them all one by one costs
//! `rotations × cells² × points`; branch and bound gets the same answer by scoring blocks of
//! `2^h × 2^h` translations at once against a grid whose cells hold the maximum over such a
//! block: that score bounds every pose in the block from above, and blocks whose bound is below
//! the best complete pose found so far are never opened.
//!
//! The result is only as fine as the grid (half a cell, half a rotation step);
//! [`super::refine`] takes it to sub-cell accuracy.

use nalgebra::{Point2, Rotation2};

use super::field::{LikelihoodField, TILE};
use crate::geometry::Pose2;

/// Largest depth of the precomputed max-grids: blocks of up to 2^7 = 128 cells a side.
pub const MAX_DEPTH: usize = 8;

/// The max-grids of a likelihood field, one per block size 2^h, quantised to a byte.
#[derive(Debug, Clone, PartialEq)]
pub struct SearchGrid {
    origin: Point2<f64>,
    resolution: f64,
    width: usize,
    height: usize,
    /// Cells below index 0 that every level stores, so that blocks reaching off the grid's low
    /// side still find their maximum without a branch per lookup.
    pad: usize,
    stride: usize,
    levels: Vec<Vec<u8>>,
}

impl SearchGrid {
    /// The max-grids of `field` for block sizes 1, 2, 4, ..., 2^(depth-1); `depth` is clamped
    /// to [1, [`MAX_DEPTH`]].
    pub fn new(field: &LikelihoodField, depth: usize) -> Self {
        let depth = depth.clamp(1, MAX_DEPTH);
        let (width, height) = (field.width(), field.height());
        let pad = (1usize << (depth - 1)) - 1;
        let stride = width + pad;
        let rows = height + pad;
        let levels = vec![vec![0u8; stride * rows]; depth];
        let mut grid = Self { origin: field.origin(), resolution: field.resolution(), width, height, pad, stride, levels };
        grid.refresh_regions(field, &[[0, 0, width, height]]);
        grid
    }

    /// Recomputes the grid where `field` changed, given as the tiles
    /// [`LikelihoodField::insert`] returned. The field must have the grid's size (it is the
    /// field the grid was made from, with segments added).
    pub fn refresh(&mut self, field: &LikelihoodField, dirty: &[bool]) {
        let (tw, _) = field.tiles();
        let regions: Vec<[usize; 4]> = dirty
            .iter()
            .enumerate()
            .filter(|(_, d)| **d)
            .map(|(k, _)| {
                let (x0, y0) = ((k % tw) * TILE, (k / tw) * TILE);
                [x0, y0, (x0 + TILE).min(self.width), (y0 + TILE).min(self.height)]
            })
            .collect();
        self.refresh_regions(field, &regions);
    }

    /// Recomputes every level for the field cells of `regions` ([x0, y0, x1, y1), exclusive
    /// ends), one level at a time over all regions: a level's cells read the level below in
    /// neighbouring regions too.
    fn refresh_regions(&mut self, field: &LikelihoodField, regions: &[[usize; 4]]) {
        let (pad, stride) = (self.pad, self.stride);
        let rows = self.height + pad;
        for &[x0, y0, x1, y1] in regions {
            for iy in y0..y1 {
                let row = &mut self.levels[0][(iy + pad) * stride..(iy + pad + 1) * stride];
                for ix in x0..x1 {
                    let v = field.likelihood(ix as isize, iy as isize).clamp(0.0, 1.0);
                    row[ix + pad] = (v * 255.0).round() as u8;
                }
            }
        }
        for h in 1..self.levels.len() {
            let half = 1usize << (h - 1);
            // In padded coordinates, the region of level h is the cells whose block reaches
            // the changed cells: 2^h - 1 more towards the low side than the changed cells.
            let grow = (1usize << h) - 1;
            let (before, after) = self.levels.split_at_mut(h);
            let (prev, next) = (&before[h - 1], &mut after[0]);
            for &[x0, y0, x1, y1] in regions {
                let (lx, ly) = ((x0 + pad).saturating_sub(grow), (y0 + pad).saturating_sub(grow));
                let (hx, hy) = (x1 + pad, y1 + pad);
                // The block of side 2^h at (x, y) is the four blocks of side 2^(h-1) at offsets
                // of 0 and `half`: its maximum is the largest of their four maxima.
                for sy in ly..hy {
                    let r0 = &prev[sy * stride..(sy + 1) * stride];
                    let r1 = if sy + half < rows { &prev[(sy + half) * stride..(sy + half + 1) * stride] } else { &r0[..0] };
                    let out = &mut next[sy * stride..(sy + 1) * stride];
                    for sx in lx..hx {
                        let a = r0[sx].max(r1.get(sx).copied().unwrap_or(0));
                        let b = if sx + half < stride { r0[sx + half].max(r1.get(sx + half).copied().unwrap_or(0)) } else { 0 };
                        out[sx] = a.max(b);
                    }
                }
            }
        }
    }

    /// How many levels (block sizes) the grid holds.
    pub fn depth(&self) -> usize {
        self.levels.len()
    }

    /// The maximum of level `h` over the block whose low corner is cell (ix, iy); 0 off the grid.
    #[inline]
    fn get(&self, h: usize, ix: i32, iy: i32) -> u32 {
        let (sx, sy) = (ix + self.pad as i32, iy + self.pad as i32);
        if sx < 0 || sy < 0 || ix >= self.width as i32 || iy >= self.height as i32 {
            return 0;
        }
        u32::from(self.levels[h][sy as usize * self.stride + sx as usize])
    }
}

/// Where the search looks: ± `linear` metres in x and y and ± `angular` radians around the prior.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SearchWindow {
    /// Half-width of the translation window (m).
    pub linear: f64,
    /// Half-width of the rotation window (rad).
    pub angular: f64,
}

/// How strongly the search prefers poses near its prior, as the factor
/// `exp(-(translation · |Δt|² + rotation · |Δθ|))` applied to the score. Without it a long
/// corridor, where every shift along the corridor scores the same, gives an arbitrary pose.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PriorPenalty {
    /// Weight of the squared translation from the prior (1/m²).
    pub translation: f64,
    /// Weight of the rotation from the prior (1/rad).
    pub rotation: f64,
}

/// The best pose of a search.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CorrelativeMatch {
    /// The pose of the laser.
    pub pose: Pose2,
    /// Mean likelihood of the scan's points at that pose, in [0, 1].
    pub score: f64,
}

#[derive(Debug, Clone, Copy)]
struct Candidate {
    rotation: usize,
    ox: i32,
    oy: i32,
    /// Penalised score (bound above level 0).
    score: f32,
}

/// Rotation step at which a point `max_range` metres away moves by one cell of `resolution`.
pub fn angular_step(resolution: f64, max_range: f64) -> f64 {
    let r = max_range.max(resolution * 2.0);
    (1.0 - resolution * resolution / (2.0 * r * r)).clamp(-1.0, 1.0).acos()
}

/// The pose of highest penalised score in `window` around `prior`, if its penalised score is at
/// least `min_score` — `None` when nothing is, or `points` is empty. The returned score is the
/// raw mean likelihood (at least the penalised one).
///
/// `points` are in the laser frame; `step` is the rotation step (see [`angular_step`]).
pub fn search(
    grid: &SearchGrid,
    points: &[Point2<f64>],
    prior: Pose2,
    window: SearchWindow,
    step: f64,
    min_score: f64,
    penalty: PriorPenalty,
) -> Option<CorrelativeMatch> {
    if points.is_empty() || step.is_nan() || step <= 0.0 || !prior.x.is_finite() || !prior.y.is_finite() || !prior.theta.is_finite() {
        return None;
    }
    let res = grid.resolution;
    let wl = (window.linear / res).ceil().max(0.0) as i32;
    let steps = (window.angular / step).ceil().max(0.0) as i32;
    // Blocks at the top level about as wide as half the window: few top candidates, yet bounds
    // tight enough to prune.
    let mut depth = 1;
    while depth < grid.depth() && (1i32 << (depth - 1)) < wl {
        depth += 1;
    }
    let n = points.len();
    // Every rotation's points, as cells of the grid with the prior's translation applied.
    let angles: Vec<f64> = (-steps..=steps).map(|k| f64::from(k) * step).collect();
    let mut cells: Vec<(i32, i32)> = Vec::with_capacity(angles.len() * n);
    for &da in &angles {
        let rot = Rotation2::new(prior.theta + da);
        for p in points {
            let q = rot * p;
            let cx = ((prior.x + q.x - grid.origin.x) / res).round();
            let cy = ((prior.y + q.y - grid.origin.y) / res).round();
            // Points beyond any sane grid are clamped to a cell off it, which scores 0.
            cells.push((cx.clamp(-1e6, 1e6) as i32, cy.clamp(-1e6, 1e6) as i32));
        }
    }
    let norm = 1.0 / (255.0 * n as f64);
    let factor = |rotation: usize, ox: i32, oy: i32, h: usize| -> f64 {
        if penalty.translation == 0.0 && penalty.rotation == 0.0 {
            return 1.0;
        }
        // The smallest translation of any pose in the block: the bound must hold for all of them.
        let side = (1i32 << h) - 1;
        let near = |a: i32| if a <= 0 && a + side >= 0 { 0.0 } else { f64::from(a.abs().min((a + side).abs())) * res };
        let (dx, dy) = (near(ox), near(oy));
        (-(penalty.translation * (dx * dx + dy * dy) + penalty.rotation * angles[rotation].abs())).exp()
    };
    let score = |rotation: usize, ox: i32, oy: i32, h: usize| -> f32 {
        let mut sum = 0u32;
        for &(cx, cy) in &cells[rotation * n..(rotation + 1) * n] {
            sum += grid.get(h, cx + ox, cy + oy);
        }
        (f64::from(sum) * norm * factor(rotation, ox, oy, h)) as f32
    };
    let top = depth - 1;
    let stride = 1i32 << top;
    let mut candidates = Vec::new();
    for rotation in 0..angles.len() {
        let mut ox = -wl;
        while ox <= wl {
            let mut oy = -wl;
            while oy <= wl {
                candidates.push(Candidate { rotation, ox, oy, score: score(rotation, ox, oy, top) });
                oy += stride;
            }
            ox += stride;
        }
    }
    sort_descending(&mut candidates);
    // Starting the bound at min_score prunes every block that cannot reach it: a failed search
    // (a loop-closure candidate that is not one) ends after the top level.
    let mut best: Option<Candidate> = None;
    let mut best_score = (min_score as f32).max(0.0) - 1e-7;
    branch(&candidates, top, wl, &score, &mut best, &mut best_score);
    let best = best?;
    let da = angles[best.rotation];
    let pose = Pose2::new(prior.x + f64::from(best.ox) * res, prior.y + f64::from(best.oy) * res, prior.theta + da);
    let raw = score(best.rotation, best.ox, best.oy, 0) as f64 / factor(best.rotation, best.ox, best.oy, 0);
    Some(CorrelativeMatch { pose, score: raw })
}

fn sort_descending(c: &mut [Candidate]) {
    c.sort_unstable_by(|a, b| b.score.total_cmp(&a.score));
}

fn branch(
    candidates: &[Candidate],
    h: usize,
    wl: i32,
    score: &dyn Fn(usize, i32, i32, usize) -> f32,
    best: &mut Option<Candidate>,
    best_score: &mut f32,
) {
    for c in candidates {
        if c.score <= *best_score {
            // Sorted: nothing after this one can beat the best either.
            return;
        }
        if h == 0 {
            *best = Some(*c);
            *best_score = c.score;
            return;
        }
        let half = 1i32 << (h - 1);
        let mut children = Vec::with_capacity(4);
        for (dx, dy) in [(0, 0), (half, 0), (0, half), (half, half)] {
            let (ox, oy) = (c.ox + dx, c.oy + dy);
            if ox <= wl && oy <= wl {
                children.push(Candidate { rotation: c.rotation, ox, oy, score: score(c.rotation, ox, oy, h - 1) });
            }
        }
        sort_descending(&mut children);
        branch(&children, h - 1, wl, score, best, best_score);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An L-shaped room corner with a pillar: every pose is determined.
    fn world() -> Vec<Point2<f64>> {
        let mut pts = Vec::new();
        for i in 0..160 {
            let s = -4.0 + 0.05 * i as f64;
            pts.push(Point2::new(s, 3.0));
            pts.push(Point2::new(4.0, s));
            pts.push(Point2::new(s, -3.0 + 0.3 * (s > 1.0) as i32 as f64));
        }
        for k in 0..40 {
            let a = k as f64 * std::f64::consts::TAU / 40.0;
            pts.push(Point2::new(-1.0 + 0.3 * a.cos(), 0.5 + 0.3 * a.sin()));
        }
        pts
    }

    fn seen_from(pose: Pose2) -> Vec<Point2<f64>> {
        let inv = pose.isometry().inverse();
        world().iter().map(|p| inv * p).collect()
    }

    fn exhaustive(field: &SearchGrid, pts: &[Point2<f64>], prior: Pose2, w: SearchWindow, step: f64) -> (f64, Pose2) {
        let wl = (w.linear / field.resolution).ceil() as i32;
        let steps = (w.angular / step).ceil() as i32;
        let mut best = (-1.0, prior);
        for k in -steps..=steps {
            let th = prior.theta + k as f64 * step;
            let rot = Rotation2::new(th);
            for ox in -wl..=wl {
                for oy in -wl..=wl {
                    let mut s = 0u32;
                    for p in pts {
                        let q = rot * p;
                        let cx = ((prior.x + q.x - field.origin.x) / field.resolution).round() as i32;
                        let cy = ((prior.y + q.y - field.origin.y) / field.resolution).round() as i32;
                        s += field.get(0, cx + ox, cy + oy);
                    }
                    let s = s as f64 / (255.0 * pts.len() as f64);
                    if s > best.0 {
                        best = (s, Pose2::new(prior.x + ox as f64 * field.resolution, prior.y + oy as f64 * field.resolution, th));
                    }
                }
            }
        }
        best
    }

    #[test]
    fn finds_the_offset_and_agrees_with_exhaustive_search() {
        let field = LikelihoodField::build(&world().iter().map(|p| (*p, *p)).collect::<Vec<_>>(), 0.05, 0.05, 1.0);
        let grid = SearchGrid::new(&field, 6);
        let truth = Pose2::new(0.23, -0.17, 0.12);
        let pts = seen_from(truth);
        let prior = Pose2::new(0.0, 0.0, 0.0);
        let w = SearchWindow { linear: 0.4, angular: 0.2 };
        let step = angular_step(0.05, 6.0);
        let m = search(&grid, &pts, prior, w, step, 0.1, PriorPenalty::default()).expect("a match");
        assert!((m.pose.x - truth.x).abs() <= 0.026 && (m.pose.y - truth.y).abs() <= 0.026, "{m:?}");
        assert!((m.pose.theta - truth.theta).abs() <= step, "{m:?}");
        let (score, pose) = exhaustive(&grid, &pts, prior, w, step);
        assert!((score - m.score).abs() < 1e-6, "b&b {} vs exhaustive {score} at {pose:?}", m.score);
    }

    #[test]
    fn refreshing_after_inserts_equals_building_anew() {
        let mut segs: Vec<(Point2<f64>, Point2<f64>)> = world().iter().map(|p| (*p, *p + nalgebra::Vector2::new(0.03, 0.01))).collect();
        segs.sort_by(|a, b| a.0.x.total_cmp(&b.0.x));
        let (first, second) = segs.split_at(segs.len() / 2);
        let field = LikelihoodField::build(&segs, 0.05, 0.05, 0.0);
        let full = SearchGrid::new(&field, 5);
        // The same extent, empty, then filled in two inserts.
        let mut blank = field.clone();
        blank.clear();
        let mut grid = SearchGrid::new(&blank, 5);
        for part in [second, first] {
            let dirty = blank.insert(part);
            assert!(dirty.iter().any(|d| *d) && !dirty.iter().all(|d| *d));
            grid.refresh(&blank, &dirty);
        }
        assert!(grid.levels == full.levels);
    }

    #[test]
    fn nothing_above_the_threshold_or_no_points_is_none() {
        let field = LikelihoodField::build(&world().iter().map(|p| (*p, *p)).collect::<Vec<_>>(), 0.05, 0.05, 1.0);
        let grid = SearchGrid::new(&field, 4);
        let far: Vec<Point2<f64>> = (0..10).map(|i| Point2::new(50.0 + i as f64, 50.0)).collect();
        let w = SearchWindow { linear: 0.2, angular: 0.05 };
        assert!(search(&grid, &far, Pose2::default(), w, 0.01, 0.1, PriorPenalty::default()).is_none());
        assert!(search(&grid, &[], Pose2::default(), w, 0.01, 0.0, PriorPenalty::default()).is_none());
        assert!(search(&grid, &world(), Pose2::new(f64::NAN, 0.0, 0.0), w, 0.01, 0.0, PriorPenalty::default()).is_none());
    }
}
