//! The streaming SLAM pipeline: scans in, laser poses out.

use std::sync::Arc;

use nalgebra::{Matrix3, Point2, SymmetricEigen, Vector3, U3};

use super::config::SlamConfig;
use super::correlative::{angular_step, PriorPenalty, SearchWindow};
use super::local_map::{between, inverse, LocalMap, MatchParams};
use super::loop_closure;
use super::pose_graph::{Edge, OptimizeParams, PoseGraph};
use super::preprocess::{scan_points, scan_segments, voxel_filter, Segment};
use super::refine::{RefineParams, Refined};
use super::spatial::GridIndex;
use crate::error::{finite, CoreError, Result};
use crate::geometry::{wrap_angle, Pose2, RangeLimits};

/// What [`Slam::update`] made of one scan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScanUpdate {
    /// The laser pose of the scan, as estimated now (later loop closures may still move it;
    /// [`Slam::trajectory`] has the latest estimate of every scan).
    pub pose: Pose2,
    /// The keyframe the scan became, if it became one.
    pub keyframe: Option<usize>,
    /// Whether the scan was matched against the map. An unmatched scan — too few valid
    /// returns, nothing above the match threshold, or the first scan — keeps its predicted pose.
    pub matched: bool,
    /// Mean likelihood of the matched points, in [0, 1] (0 when unmatched).
    pub score: f64,
    /// Loop closures this scan added to the pose graph.
    pub loop_closures: usize,
    /// How far the match can be trusted, and what was done when it could not.
    pub quality: MatchQuality,
}

/// How well one scan's match constrains its pose (see [`SlamConfig::min_constraint`]).
///
/// The figures come from the refinement's Hessian `Σ w JᵀJ` in the scan's laser frame, divided
/// by the number of scan points and with rotation scaled by the points' RMS range, so that each
/// lies in [0, 1]: 1 would be every point fixing that direction on its own.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MatchQuality {
    /// Points matched (after thinning).
    pub points: usize,
    /// Of those, points within 2.5σ of a map surface.
    pub inliers: usize,
    /// Information along the laser's x (forward), y (left) and rotation, each with the other two
    /// free (the inverse of the diagonal of the inverse, every direction given a floor of 1e-4
    /// first): a corridor along x has a small first figure. All 0 when unmatched.
    pub constraint: [f64; 3],
    /// Smallest eigenvalue of that information: the weakest direction of the match, whatever
    /// mix of axes it is (0 when unmatched).
    pub weakest: f64,
    /// RMS range of the points (m), the length that scales rotation.
    pub reach: f64,
    /// The match left a direction under-constrained (an eigenvalue below
    /// [`SlamConfig::min_constraint`], or fewer inliers than [`SlamConfig::min_points`]): along
    /// it the pose is the motion prior's.
    pub under_constrained: bool,
    /// The match moved the laser faster than [`SlamConfig::max_speed`] or
    /// [`SlamConfig::max_turn_rate`] allow: it was rejected for the motion prior.
    pub jump: bool,
    /// A scan after the first that could not be matched at all (too few returns, no map yet,
    /// nothing above [`SlamConfig::min_match_score`]): its pose is the prior.
    pub unmatched: bool,
}

impl MatchQuality {
    /// Whether the pose is (wholly or along some direction) the motion prior's, not the match's.
    pub fn fallback(&self) -> bool {
        self.under_constrained || self.jump || self.unmatched
    }
}

/// Scans whose match could not be trusted, by reason (a scan counts once, under its first
/// reason in this order).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MatchWarnings {
    /// Scans after the first with no match at all.
    pub unmatched: usize,
    /// Matches rejected for moving faster than the limits.
    pub jumps: usize,
    /// Matches that left a direction under-constrained.
    pub under_constrained: usize,
}

impl MatchWarnings {
    /// Scans with any warning.
    pub fn total(&self) -> usize {
        self.unmatched + self.jumps + self.under_constrained
    }

    fn count(&mut self, q: &MatchQuality) {
        if q.unmatched {
            self.unmatched += 1;
        } else if q.jump {
            self.jumps += 1;
        } else if q.under_constrained {
            self.under_constrained += 1;
        }
    }
}

#[derive(Debug, Clone)]
struct Keyframe {
    /// Map points in the laser frame, thinned to half a cell (for display).
    points: Vec<Point2<f64>>,
    /// The surfaces the scan saw, in the laser frame: what maps are made of.
    segments: Vec<Segment>,
    /// The points matching uses, in the laser frame.
    match_points: Vec<Point2<f64>>,
    /// Path length from the start to this keyframe (m).
    travelled: f64,
}

#[derive(Debug, Clone, Copy)]
struct Record {
    stamp: f64,
    /// The keyframe the pose is relative to; `None` before the first keyframe, when
    /// `relative` is the pose itself.
    keyframe: Option<usize>,
    relative: Pose2,
}

/// A 2D SLAM over one laser: scan-to-local-map matching in front, loop closure and pose-graph
/// optimisation behind. See the [module documentation](super) for the method.
#[derive(Debug, Clone)]
pub struct Slam {
    config: SlamConfig,
    graph: PoseGraph,
    keyframes: Vec<Keyframe>,
    records: Vec<Record>,
    local: Option<Submap>,
    /// Loop-closure submaps, most recently used last.
    chains: Vec<Submap>,
    last_pose: Pose2,
    last_stamp: Option<f64>,
    /// Motion of the last scan (in the frame of the one before) and the time it took.
    velocity: Option<(Pose2, f64)>,
    /// The last odometry reading and the scan it came with.
    last_odometry: Option<(Pose2, usize)>,
    travelled: f64,
    loop_closures: usize,
    laser_offset: Pose2,
    warnings: MatchWarnings,
    /// The keyframes' positions, filed for the searches near a pose (reuse, loop closure, the
    /// local map in mapped space); refiled after every optimisation.
    index: GridIndex,
    /// The keyframe new scans are kept relative to: the last one made, or the one reused.
    anchor: Option<usize>,
    /// Scans that took an existing keyframe as their reference instead of becoming one.
    reused: usize,
    /// The keyframes of the maps the last keyframe's loop closures were matched in (taken by
    /// the local map that follows them).
    closed_with: Vec<usize>,
    /// Local maps gathered around places, as built, for the next pass by the same places.
    gathered: MapCache,
}

/// The Hessian of a match in the laser frame of its pose, per scan point (`n` of them) and with
/// rotation scaled by `reach` (see [`MatchQuality`]); the transform from world (x, y, θ) to
/// that frame and scale; and the Hessian's eigen-decomposition. `None` when it is not finite.
fn information_per_point(fit: &Refined, n: usize, reach: f64) -> Option<(Matrix3<f64>, Matrix3<f64>, SymmetricEigen<f64, U3>)> {
    let (s, co) = fit.pose.theta.sin_cos();
    let t = Matrix3::new(co, s, 0.0, -s, co, 0.0, 0.0, 0.0, 1.0 / reach);
    let h = t * fit.hessian * t.transpose() / n.max(1) as f64;
    let h = (h + h.transpose()) * 0.5;
    if !h.iter().all(|v| v.is_finite()) {
        return None;
    }
    let eig = h.symmetric_eigen();
    Some((h, t, eig))
}

/// RMS range of `points` (at least 0.1 m; 1 m for none).
fn rms_reach(points: &[Point2<f64>]) -> f64 {
    if points.is_empty() {
        return 1.0;
    }
    (points.iter().map(|p| p.coords.norm_squared()).sum::<f64>() / points.len() as f64).sqrt().max(0.1)
}

/// A submap follows the pose graph by moving its frame while its keyframes' poses relative to
/// the frame's keyframe change by less than this (m) ...
const FOLLOW_TRANSLATION: f64 = 0.01;
/// ... and this (rad, 0.1°); beyond, it is rebuilt.
const FOLLOW_ROTATION: f64 = 0.0017;
/// Information added to every direction before [`MatchQuality::constraint`] is taken (and taken
/// off after).
const CONSTRAINT_FLOOR: f64 = 1e-4;
/// Loop-closure submaps kept for reuse.
const CHAIN_CACHE: usize = 6;
/// Cell of the keyframe index (m).
const INDEX_CELL: f64 = 1.0;
/// A local map in mapped space is gathered anew once the reused keyframe is this share of
/// [`Slam::local_radius`] from where it was gathered: the map still covers the view there (each
/// keyframe's scan reaches far beyond its own position), and gatherings stay rare (one in about
/// 30 scans at 1 m/s and 10 Hz; past the first pass taken from [`MapCache`], not built).
const RECENTRE: f64 = 0.75;
/// Room (m) on every side of the keyframes' extent a local map keeps for keyframes to come.
const LOCAL_MARGIN: f64 = 5.0;
/// Local maps gathered around places kept for reuse ([`MapCache`]). Going round a loop gathers
/// a map about every 2.8 m ([`RECENTRE`]): 8 on the 25 m loop of `benches/soak.py`, so 12 hold
/// every map of a loop of up to about 30 m, at about 1.3 MB each in the soak's room.
const GATHERED_CACHE: usize = 12;

/// A [`LocalMap`] made of some keyframes, and what it takes to keep it in step with the graph.
#[derive(Debug, Clone)]
struct Submap {
    /// Shared with the [`MapCache`] while neither has changed it (a change copies it first).
    map: Arc<LocalMap>,
    /// The keyframes in it, with their poses in the map's frame (the first one's) when they
    /// were put in.
    members: Vec<(usize, Pose2)>,
    /// For loop-closure submaps: the block of keyframes it covers.
    block: usize,
    /// For a local map of the keyframes around a place (in mapped space): the keyframe it was
    /// gathered around. `None` for a map of the last keyframes made.
    centre: Option<usize>,
}

impl Submap {
    /// The submap of keyframes `members` (at least one) at the graph's `poses`, in the frame of
    /// the first.
    fn build(keyframes: &[Keyframe], poses: &[Pose2], members: &[usize], cfg: &SlamConfig, window: f64, margin: f64, block: usize) -> Option<Self> {
        let frame = poses[*members.first()?];
        let mut segments = Vec::new();
        let mut list = Vec::with_capacity(members.len());
        for &i in members {
            let rel = between(&frame, &poses[i]);
            let iso = rel.isometry();
            segments.extend(keyframes[i].segments.iter().map(|(a, b)| (iso * a, iso * b)));
            list.push((i, rel));
        }
        let map = Arc::new(LocalMap::build(&segments, frame, cfg.resolution, cfg.sigma, window, margin));
        Some(Self { map, members: list, block, centre: None })
    }

    /// Moves the map's frame to where the graph now has its first keyframe, if the others kept
    /// their poses relative to it; returns false (the caller rebuilds) if they did not.
    fn follow(&mut self, poses: &[Pose2]) -> bool {
        let Some(&(first, _)) = self.members.first() else {
            return false;
        };
        let frame = poses[first];
        let kept = self.members.iter().all(|(i, rel)| {
            let d = between(rel, &between(&frame, &poses[*i]));
            (d.x * d.x + d.y * d.y).sqrt() < FOLLOW_TRANSLATION && d.theta.abs() < FOLLOW_ROTATION
        });
        // A map shared with the cache is copied only if its frame really moves.
        if kept && self.map.frame() != frame {
            Arc::make_mut(&mut self.map).set_frame(frame);
        }
        kept
    }

    /// Adds keyframe `k` at `pose` (world); false if the map has no room for it.
    fn insert(&mut self, k: usize, keyframe: &Keyframe, pose: &Pose2) -> bool {
        let rel = between(&self.map.frame(), pose);
        let iso = rel.isometry();
        let segments: Vec<Segment> = keyframe.segments.iter().map(|(a, b)| (iso * a, iso * b)).collect();
        // Checked before the map is taken for a change: a refused keyframe copies nothing.
        if !self.map.field().covers(&segments) || !Arc::make_mut(&mut self.map).insert(&segments) {
            return false;
        }
        self.members.push((k, rel));
        true
    }

    /// Whether the submap holds exactly the keyframes `members` (sorted).
    fn holds(&self, members: &[usize]) -> bool {
        self.members.len() == members.len() && self.members.iter().zip(members).all(|((a, _), b)| a == b)
    }
}

/// Submaps as built, found again by their keyframes: a map of the same keyframes at the same
/// graph revision ([`PoseGraph::revision`]) is the same map, cell for cell. In mapped space the
/// graph stands still, so a robot going round and round builds each map of its round once, and
/// the rebuilds (over ten times a scan's match, 16-24 ms on two quiet cores) leave the tail of the
/// time per scan. Bounded: the least recently used map goes first.
#[derive(Debug, Clone)]
struct MapCache {
    /// The graph revision the maps were made at; at another revision none is valid.
    revision: u64,
    /// Most recently used last.
    maps: Vec<Submap>,
    /// Maps kept at most (0: none).
    capacity: usize,
}

impl MapCache {
    fn new(capacity: usize) -> Self {
        Self { revision: 0, maps: Vec::new(), capacity }
    }

    /// Forgets every map if the graph has moved since they were made.
    fn sync(&mut self, revision: u64) {
        if revision != self.revision {
            self.maps.clear();
            self.revision = revision;
        }
    }

    /// The map of keyframes `members` (sorted) made at graph revision `revision`, if kept.
    fn get(&mut self, members: &[usize], revision: u64) -> Option<Submap> {
        self.sync(revision);
        let at = self.maps.iter().position(|s| s.holds(members))?;
        let sub = self.maps.remove(at);
        self.maps.push(sub.clone());
        Some(sub)
    }

    /// Keeps `sub`, made at graph revision `revision`, in place of the least recently used map
    /// if the cache is full.
    fn put(&mut self, sub: &Submap, revision: u64) {
        self.sync(revision);
        if self.capacity == 0 {
            return;
        }
        if self.maps.len() >= self.capacity {
            self.maps.remove(0);
        }
        self.maps.push(sub.clone());
    }
}

impl Slam {
    /// A pipeline with a validated configuration.
    pub fn new(config: SlamConfig) -> Result<Self> {
        config.validate()?;
        let o = config.laser_offset;
        Ok(Self {
            laser_offset: Pose2::new(o[0], o[1], o[2].to_radians()),
            config,
            graph: PoseGraph::new(),
            keyframes: Vec::new(),
            records: Vec::new(),
            local: None,
            chains: Vec::new(),
            last_pose: Pose2::default(),
            last_stamp: None,
            velocity: None,
            last_odometry: None,
            travelled: 0.0,
            loop_closures: 0,
            warnings: MatchWarnings::default(),
            index: GridIndex::new(INDEX_CELL),
            anchor: None,
            reused: 0,
            closed_with: Vec::new(),
            gathered: MapCache::new(GATHERED_CACHE),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &SlamConfig {
        &self.config
    }

    /// Scans taken so far.
    pub fn scans(&self) -> usize {
        self.records.len()
    }

    /// Keyframes so far.
    pub fn keyframes(&self) -> usize {
        self.keyframes.len()
    }

    /// Loop closures accepted so far.
    pub fn loop_closures(&self) -> usize {
        self.loop_closures
    }

    /// Scans that were due to become keyframes but took an existing keyframe of the map as
    /// their reference instead ([`SlamConfig::reuse_keyframes`]).
    pub fn reused(&self) -> usize {
        self.reused
    }

    /// Scans whose match could not be trusted so far, by reason.
    pub fn warnings(&self) -> MatchWarnings {
        self.warnings
    }

    /// The pose graph (keyframe poses and constraints).
    pub fn graph(&self) -> &PoseGraph {
        &self.graph
    }

    fn record_pose(&self, r: &Record) -> Pose2 {
        match r.keyframe.and_then(|k| self.graph.poses().get(k)) {
            Some(kf) => kf.compose(&r.relative),
            None => r.relative,
        }
    }

    /// Every scan's stamp and laser pose, as estimated now.
    pub fn trajectory(&self) -> Vec<(f64, Pose2)> {
        self.records.iter().map(|r| (r.stamp, self.record_pose(r))).collect()
    }

    /// The keyframes' points in the world frame, at the keyframes' current poses.
    pub fn map_points(&self) -> Vec<Point2<f64>> {
        self.keyframes
            .iter()
            .zip(self.graph.poses())
            .flat_map(|(kf, pose)| {
                let iso = pose.isometry();
                kf.points.iter().map(move |p| iso * p)
            })
            .collect()
    }

    /// Takes one scan: `ranges` and `angles` (laser frame) of its beams, the sensor's range
    /// limits, its stamp in seconds, and the robot's odometry pose if the log has one.
    ///
    /// Errors, which leave the pipeline as it was: no beams, `ranges` and `angles` of different
    /// lengths, a non-finite stamp, odometry or range limit, a stamp earlier than the last one.
    /// Invalid returns (NaN, ≤ 0, ≥ max) are dropped; a scan with fewer than
    /// [`SlamConfig::min_points`] valid returns is not matched and keeps its predicted pose.
    pub fn update(&mut self, ranges: &[f64], angles: &[f64], limits: RangeLimits, stamp: f64, odometry: Option<Pose2>) -> Result<ScanUpdate> {
        if ranges.is_empty() {
            return Err(CoreError::OutOfRange { field: "ranges".into(), value: 0.0, expected: "at least one beam".into() });
        }
        if ranges.len() != angles.len() {
            return Err(CoreError::LengthMismatch { what: "scan", left_name: "ranges", left: ranges.len(), right_name: "angles", right: angles.len() });
        }
        finite("stamp", stamp)?;
        if limits.min.is_nan() || limits.max.is_nan() {
            return Err(CoreError::NotFinite { field: "range limits".into(), value: f64::NAN });
        }
        let odometry = odometry.map(|o| o.checked("odometry")).transpose()?;
        let index = self.records.len();
        if let Some(previous) = self.last_stamp {
            if stamp < previous {
                return Err(CoreError::TimeWentBack { previous, stamp, index });
            }
        }
        let cfg = &self.config;
        let (lo, hi) = (limits.min.max(cfg.min_range), limits.max.min(cfg.max_range));
        let points = scan_points(ranges, angles, lo, hi);
        let match_points = voxel_filter(&points, cfg.match_voxel);
        let dt = self.last_stamp.map_or(0.0, |s| stamp - s);
        let prior = self.predict(odometry, dt);

        let mut matched: Option<Refined> = None;
        if let (Some(sub), true) = (&self.local, match_points.len() >= cfg.min_points) {
            let params = self.front_end_params(&match_points);
            matched = sub.map.match_scan(&match_points, prior, &params);
        }
        let (pose, quality, dropped) = self.judge(prior, matched.as_ref(), &match_points, dt, index);
        let pose = Pose2::new(pose.x, pose.y, wrap_angle(pose.theta));
        // A rejected match gives the scan neither a say in the map's edge nor in the motion.
        if quality.jump || quality.under_constrained && dropped.len() == 3 {
            matched = None;
        }

        // Motion state for the next prediction.
        let delta = between(&self.last_pose, &pose);
        if index > 0 {
            self.travelled += (delta.x * delta.x + delta.y * delta.y).sqrt();
            if dt > 0.0 {
                self.velocity = Some((self.faded(delta, &dropped, quality.reach, dt), dt));
            }
        }
        self.warnings.count(&quality);
        self.last_pose = pose;
        self.last_stamp = Some(stamp);
        if let Some(o) = odometry {
            self.last_odometry = Some((o, index));
        }

        // A keyframe, or one of the map's reused?
        let mut keyframe = None;
        let mut closures = 0;
        if points.len() >= self.config.min_points {
            let due = match self.anchor_pose() {
                None => true,
                Some(anchor) => {
                    let d = between(&anchor, &pose);
                    (d.x * d.x + d.y * d.y).sqrt() >= self.config.keyframe_distance || d.theta.abs() >= self.config.keyframe_angle.to_radians()
                }
            };
            // Only a trusted match says where the scan lies among the map's keyframes.
            let trusted = matched.is_some() && !quality.fallback();
            let reuse = if due && trusted && self.config.reuse_keyframes { self.reusable(&pose) } else { None };
            if let Some(j) = reuse {
                self.anchor = Some(j);
                self.reused += 1;
                self.recentre_local_map(j);
            } else if due {
                let segments = scan_segments(ranges, angles, lo, hi);
                let k = self.add_keyframe(pose, &points, segments, match_points, matched.as_ref())?;
                keyframe = Some(k);
                closures = if self.config.loop_closure { self.close_loops(k) } else { 0 };
                self.loop_closures += closures;
                if closures > 0 {
                    let params = OptimizeParams { iterations: self.config.graph_iterations, kernel_width: self.config.kernel_width, tolerance: 1e-4 };
                    // A failed solve leaves the graph as it was: the front end carries on.
                    let _ = self.graph.optimize(&params);
                    self.refile();
                }
                self.update_local_map(k, closures > 0);
            }
        }
        let relative = match (keyframe, self.anchor_pose()) {
            // A keyframe is its own reference, wherever the optimisation has moved it.
            (Some(_), _) => Pose2::default(),
            (None, Some(kf)) => between(&kf, &pose),
            (None, None) => pose,
        };
        self.records.push(Record { stamp, keyframe: self.anchor, relative });
        if closures > 0 {
            // The optimisation moved the keyframes: the scan moves with its own.
            self.last_pose = self.record_pose(&self.records[index]);
        }
        Ok(ScanUpdate {
            pose: self.last_pose,
            keyframe,
            matched: matched.is_some(),
            score: matched.map_or(0.0, |m| m.score),
            loop_closures: closures,
            quality,
        })
    }

    /// Optimises the pose graph to convergence (up to [`SlamConfig::final_iterations`]);
    /// call it after the last scan for the best [`Slam::trajectory`].
    pub fn finish(&mut self) -> Result<()> {
        if self.loop_closures > 0 {
            let params = OptimizeParams { iterations: self.config.final_iterations, kernel_width: self.config.kernel_width, tolerance: 1e-5 };
            self.graph.optimize(&params)?;
            self.refile();
        }
        if let Some(r) = self.records.last() {
            self.last_pose = self.record_pose(r);
        }
        Ok(())
    }

    /// The current pose of the keyframe new scans are kept relative to.
    fn anchor_pose(&self) -> Option<Pose2> {
        self.anchor.and_then(|a| self.graph.poses().get(a)).copied()
    }

    /// Files the keyframes anew at the graph's poses (after an optimisation moved them).
    fn refile(&mut self) {
        self.index.rebuild(self.graph.poses().iter().map(|p| p.position()));
    }

    /// The keyframe of the local map that a scan at `pose`, due to become a keyframe, can take
    /// as its reference instead: within [`SlamConfig::keyframe_distance`] and
    /// [`SlamConfig::keyframe_angle`] of it (the view a new keyframe would add is already
    /// there), nearest first. Only the local map's keyframes qualify, for the scan was matched
    /// against them: its pose relative to them is measured, not merely estimated.
    fn reusable(&self, pose: &Pose2) -> Option<usize> {
        let sub = self.local.as_ref()?;
        let (kd, ka) = (self.config.keyframe_distance, self.config.keyframe_angle.to_radians());
        let poses = self.graph.poses();
        self.index
            .within(pose.position(), kd)
            .into_iter()
            .filter(|&(j, d)| d < kd && Some(j) != self.anchor && sub.members.iter().any(|(m, _)| *m == j))
            .filter_map(|(j, d)| {
                let turn = wrap_angle(poses.get(j)?.theta - pose.theta).abs();
                (turn < ka).then_some((j, d / kd + turn / ka))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(j, _)| j)
    }

    /// Radius (m) around a place within which a local map in mapped space gathers keyframes:
    /// the path [`SlamConfig::local_keyframes`] would span, on either side.
    fn local_radius(&self) -> f64 {
        let c = &self.config;
        (c.local_keyframes as f64 * c.keyframe_distance * 0.5).max(c.keyframe_distance)
    }

    /// The local map of the keyframes around keyframe `k`: the
    /// [`SlamConfig::local_keyframes`] nearest within [`Slam::local_radius`] (found through the
    /// index, not a pass over all keyframes), among `allowed` (sorted) if given: the keyframes
    /// known to be in step with `k` (a pass near `k` that no match has tied to it may lie off
    /// by its drift, and would blur the map). Taken from [`Slam::gathered`] when the same
    /// keyframes were gathered before at the graph's present revision.
    fn submap_around(&mut self, k: usize, allowed: Option<&[usize]>) -> Option<Submap> {
        let poses = self.graph.poses();
        let mut near = self.index.within(poses.get(k)?.position(), self.local_radius());
        if let Some(allowed) = allowed {
            near.retain(|(i, _)| allowed.binary_search(i).is_ok());
        }
        near.sort_by(|a, b| a.1.total_cmp(&b.1));
        near.truncate(self.config.local_keyframes);
        let mut members: Vec<usize> = near.into_iter().map(|(i, _)| i).collect();
        if !members.contains(&k) {
            members.push(k);
        }
        members.sort_unstable();
        let revision = self.graph.revision();
        let mut sub = match self.gathered.get(&members, revision) {
            Some(sub) => sub,
            None => {
                let sub = Submap::build(&self.keyframes, poses, &members, &self.config, self.config.search_linear, LOCAL_MARGIN, 0)?;
                self.gathered.put(&sub, revision);
                sub
            }
        };
        // The same keyframes may be gathered around another of them.
        sub.centre = Some(k);
        Some(sub)
    }

    /// After keyframe `j` was reused: a local map of the keyframes around a place is gathered
    /// anew around `j` once `j` is [`RECENTRE`] of its radius from where it was gathered. A map of the
    /// last keyframes made, which held `j`, is kept.
    fn recentre_local_map(&mut self, j: usize) {
        let poses = self.graph.poses();
        let Some(centre) = self.local.as_ref().and_then(|s| s.centre) else {
            return;
        };
        let far = match (poses.get(centre), poses.get(j)) {
            (Some(a), Some(b)) => (a.position() - b.position()).norm() > RECENTRE * self.local_radius(),
            _ => true,
        };
        if far {
            // The scans since the last map were localised in mapped space: every pass around
            // `j` is taken.
            if let Some(sub) = self.submap_around(j, None) {
                self.local = Some(sub);
            }
        }
    }

    /// The prior of the next scan: odometry where there is some, else constant velocity.
    fn predict(&self, odometry: Option<Pose2>, dt: f64) -> Pose2 {
        if self.records.is_empty() {
            // The first scan defines the world frame.
            return Pose2::default();
        }
        if let (Some(now), Some((before, at))) = (odometry, self.last_odometry) {
            if let Some(r) = self.records.get(at) {
                let robot = between(&before, &now);
                let off = self.laser_offset;
                let laser = inverse(&off).compose(&robot).compose(&off);
                return self.record_pose(r).compose(&laser);
            }
        }
        match self.velocity {
            Some((delta, span)) if span > 0.0 && dt > 0.0 => {
                // Constant velocity, scaled to this scan's interval (capped: after a long gap the
                // robot has more likely stopped than kept going).
                let s = (dt / span).min(3.0);
                // Never faster than the limits: a prediction beyond them is no better than a
                // jump the matcher made.
                let (c, _) = self.limits(dt);
                let t = (delta.x * delta.x + delta.y * delta.y).sqrt() * s;
                let k = if t > c.0 { s * c.0 / t } else { s };
                let r = (delta.theta * s).clamp(-c.1, c.1);
                self.last_pose.compose(&Pose2::new(delta.x * k, delta.y * k, r))
            }
            _ => self.last_pose,
        }
    }

    /// Most translation (m) and rotation (rad) between scans `dt` apart that the speed limits
    /// allow, without and with the slack for stamp jitter: ((bare), (with slack)).
    fn limits(&self, dt: f64) -> ((f64, f64), (f64, f64)) {
        let c = &self.config;
        let bare = (c.max_speed * dt, c.max_turn_rate.to_radians() * dt);
        (bare, (bare.0 + c.jump_slack_translation, bare.1 + c.jump_slack_rotation.to_radians()))
    }

    /// The pose of a scan from its prior and its match, with the match's quality; also the
    /// directions (unit vectors in the laser frame's (x, y, θ·reach)) along which the pose is
    /// the prior's.
    fn judge(&self, prior: Pose2, fit: Option<&Refined>, points: &[Point2<f64>], dt: f64, index: usize) -> (Pose2, MatchQuality, Vec<Vector3<f64>>) {
        let c = &self.config;
        let all = || vec![Vector3::x(), Vector3::y(), Vector3::z()];
        let reach = rms_reach(points);
        let mut q = MatchQuality { points: points.len(), reach, ..MatchQuality::default() };
        let Some(fit) = fit else {
            q.unmatched = index > 0;
            return (prior, q, all());
        };
        q.inliers = fit.inliers;
        let Some((h, t, eig)) = information_per_point(fit, points.len(), reach) else {
            q.under_constrained = true;
            return (prior, q, all());
        };
        let (s, co) = fit.pose.theta.sin_cos();
        // A floor on every direction keeps a free axis's slight coupling to the others (the
        // field's normals are never exactly square to it) from hiding how well they are fixed.
        if let Some(inv) = (h + Matrix3::identity() * CONSTRAINT_FLOOR).try_inverse() {
            q.constraint = [0, 1, 2].map(|k| if inv[(k, k)] > 0.0 { (1.0 / inv[(k, k)] - CONSTRAINT_FLOOR).clamp(0.0, 1.0) } else { 0.0 });
        }
        q.weakest = eig.eigenvalues.iter().copied().fold(f64::INFINITY, f64::min).max(0.0);
        // The match's correction to the prior, in the same frame and scale.
        let world = Vector3::new(fit.pose.x - prior.x, fit.pose.y - prior.y, wrap_angle(fit.pose.theta - prior.theta));
        let delta = t * world;
        let mut dropped = Vec::new();
        let mut kept = Vector3::zeros();
        for k in 0..3 {
            let v: Vector3<f64> = eig.eigenvectors.column(k).into_owned();
            if c.min_constraint > 0.0 && (fit.inliers < c.min_points || eig.eigenvalues[k] < c.min_constraint) {
                dropped.push(v);
            } else {
                kept += v * v.dot(&delta);
            }
        }
        q.under_constrained = !dropped.is_empty();
        // Back to the world: the inverse of `t`.
        let back = Vector3::new(co * kept.x - s * kept.y, s * kept.x + co * kept.y, kept.z * reach);
        let pose = if dropped.is_empty() { fit.pose } else { Pose2::new(prior.x + back.x, prior.y + back.y, prior.theta + back.z) };
        if index > 0 {
            let step = between(&self.last_pose, &pose);
            let (_, (lin, ang)) = self.limits(dt);
            if (step.x * step.x + step.y * step.y).sqrt() > lin || wrap_angle(step.theta).abs() > ang {
                q.jump = true;
                return (prior, q, all());
            }
        }
        (pose, q, dropped)
    }

    /// The motion `delta` (in the last pose's frame) kept for the next constant-velocity
    /// prediction: along the `dropped` directions, which no match measured, it fades with
    /// [`SlamConfig::fallback_decay`].
    fn faded(&self, delta: Pose2, dropped: &[Vector3<f64>], reach: f64, dt: f64) -> Pose2 {
        if dropped.is_empty() {
            return delta;
        }
        let tau = self.config.fallback_decay;
        let keep = if tau > 0.0 { (-dt / tau).exp() } else { 0.0 };
        // `delta` is in the last scan's frame and `dropped` in this one's: they differ by one
        // scan's turn, which is small next to what fading is for.
        let mut v = Vector3::new(delta.x, delta.y, delta.theta * reach);
        for d in dropped {
            v -= d * (d.dot(&v) * (1.0 - keep));
        }
        Pose2::new(v.x, v.y, v.z / reach)
    }

    fn front_end_params(&self, points: &[Point2<f64>]) -> MatchParams {
        let c = &self.config;
        let reach = points.iter().map(|p| p.coords.norm()).fold(0.0, f64::max).min(c.search_step_range);
        MatchParams {
            window: SearchWindow { linear: c.search_linear, angular: c.search_angular.to_radians() },
            step: angular_step(c.resolution, reach),
            min_score: c.min_match_score,
            penalty: PriorPenalty { translation: c.penalty_translation, rotation: c.penalty_rotation },
            refine: RefineParams { iterations: c.refine_iterations, translation_weight: c.refine_translation_weight, rotation_weight: c.refine_rotation_weight },
        }
    }

    /// Information of a match in the frame of the matched scan: the refinement's covariance
    /// (capped at 1 m and 30° where the scan leaves a direction free) plus the floor of
    /// [`SlamConfig::match_sigma_translation`] / [`SlamConfig::match_sigma_rotation`].
    fn information(&self, fit: Option<&Refined>, theta: f64) -> Matrix3<f64> {
        let c = &self.config;
        let (st, sr) = (c.match_sigma_translation, c.match_sigma_rotation.to_radians());
        let cap = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 1.0 / 30f64.to_radians().powi(2)));
        let world = match fit {
            Some(f) => (f.hessian / f.mean_residual.max(1e-4) + cap).try_inverse().unwrap_or_else(|| cap.try_inverse().unwrap_or_else(Matrix3::identity)),
            // An unmatched keyframe only has its prediction: a loose constraint.
            None => Matrix3::from_diagonal(&Vector3::new(0.1f64.powi(2), 0.1f64.powi(2), 5f64.to_radians().powi(2))),
        };
        let (s, co) = theta.sin_cos();
        // World frame to the scan's frame.
        let rot = Matrix3::new(co, s, 0.0, -s, co, 0.0, 0.0, 0.0, 1.0);
        let cov = rot * world * rot.transpose() + Matrix3::from_diagonal(&Vector3::new(st * st, st * st, sr * sr));
        let info = cov.try_inverse().unwrap_or_else(Matrix3::identity);
        (info + info.transpose()) * 0.5
    }

    fn add_keyframe(&mut self, pose: Pose2, points: &[Point2<f64>], segments: Vec<Segment>, match_points: Vec<Point2<f64>>, fit: Option<&Refined>) -> Result<usize> {
        let k = self.graph.add_node(pose)?;
        // Tied to the keyframe the scans before it were kept relative to: the last one made, or
        // in mapped space the one reused.
        if let Some(from) = self.anchor.filter(|&a| a < k) {
            let z = between(&self.graph.poses()[from], &pose);
            let information = self.information(fit, pose.theta);
            self.graph.add_edge(Edge { from, to: k, measurement: z, information, robust: false })?;
        }
        self.keyframes.push(Keyframe { points: voxel_filter(points, self.config.resolution * 0.5), segments, match_points, travelled: self.travelled });
        self.index.insert(k, pose.position());
        self.anchor = Some(k);
        Ok(k)
    }

    /// Puts the new keyframe `k` into the local map, after an optimisation (`moved`) making
    /// the map follow the graph; rebuilds it from the last keyframes when it cannot follow, is
    /// full, or has no room. With [`SlamConfig::reuse_keyframes`], after a loop closure
    /// (`moved`) the map is gathered around `k` from the passes nearby that matches tied to it
    /// instead: the closure has put the old keyframes in step with the new one, and matching against them is what
    /// lets the next scans reuse them.
    fn update_local_map(&mut self, k: usize, moved: bool) {
        if moved && self.config.reuse_keyframes {
            // In step with `k`: the last keyframes, the map `k` was matched in, and the maps
            // its loop closures were matched in.
            let n = self.config.local_keyframes;
            let mut allowed: Vec<usize> = (k.saturating_sub(n)..=k).collect();
            allowed.extend(self.local.iter().flat_map(|s| s.members.iter().map(|(m, _)| *m)));
            allowed.append(&mut self.closed_with);
            allowed.sort_unstable();
            allowed.dedup();
            if let Some(sub) = self.submap_around(k, Some(&allowed)) {
                self.local = Some(sub);
                return;
            }
        }
        let poses = self.graph.poses();
        let n = self.config.local_keyframes;
        if let Some(sub) = &mut self.local {
            let followed = !moved || sub.follow(poses);
            // Up to half again as many keyframes as asked for before the window slides on.
            if followed && sub.members.len() < n + n.div_ceil(2) && sub.insert(k, &self.keyframes[k], &poses[k]) {
                return;
            }
        }
        let members: Vec<usize> = (self.keyframes.len().saturating_sub(n)..self.keyframes.len()).collect();
        // Room around the first keyframes' extent for the ones to come.
        self.local = Submap::build(&self.keyframes, poses, &members, &self.config, self.config.search_linear, LOCAL_MARGIN, 0);
    }

    /// Tries to close loops from keyframe `k`; returns how many constraints it added. The
    /// candidates come from the keyframe index (the keyframes within
    /// [`SlamConfig::loop_radius`], not a pass over all of them), at most
    /// [`SlamConfig::loop_max_candidates`] matches a keyframe.
    fn close_loops(&mut self, k: usize) -> usize {
        let c = self.config.clone();
        let Some(here) = self.graph.poses().get(k).copied() else {
            return 0;
        };
        let near = self.index.within(here.position(), c.loop_radius);
        let keyframes = &self.keyframes;
        let travelled = |i: usize| keyframes.get(i).map(|kf| kf.travelled);
        let found = loop_closure::candidates(&near, travelled, k, c.loop_min_travel, c.loop_max_candidates);
        let now = self.keyframes[k].travelled;
        let block_size = c.loop_chain.max(1);
        let mut tried_blocks = Vec::new();
        let mut added = 0;
        self.closed_with.clear();
        for cand in found {
            let j = cand.keyframe;
            // Maps of whole blocks of keyframes, so that the next keyframes, whose candidates
            // are j's neighbours, find the same map in the cache.
            let block = j / block_size;
            if tried_blocks.contains(&block) {
                continue;
            }
            tried_blocks.push(block);
            let lo = block.saturating_sub(1) * block_size;
            let hi = ((block + 2) * block_size).min(k);
            let members: Vec<usize> = (lo..hi).filter(|&i| now - self.keyframes[i].travelled >= c.loop_min_travel * 0.5).collect();
            if members.is_empty() {
                continue;
            }
            let poses = self.graph.poses();
            let Some(at) = chain_submap(&mut self.chains, &self.keyframes, &c, block, &members, poses) else {
                continue;
            };
            let sub = &self.chains[at];
            let scan = &self.keyframes[k].match_points;
            let reach = scan.iter().map(|p| p.coords.norm()).fold(0.0, f64::max).min(c.search_step_range);
            let params = MatchParams {
                window: SearchWindow { linear: c.loop_search_linear, angular: c.loop_search_angular.to_radians() },
                step: angular_step(c.resolution, reach),
                min_score: c.loop_min_score,
                // The prior is the drifted estimate the closure is to correct: no pull to it.
                penalty: PriorPenalty::default(),
                refine: RefineParams { iterations: c.refine_iterations, translation_weight: 0.0, rotation_weight: 0.0 },
            };
            let Some(fit) = sub.map.match_scan(scan, here, &params) else {
                continue;
            };
            if fit.score < c.loop_min_score {
                continue;
            }
            // A closure from a scan that leaves a direction free (an open field, a corridor) is
            // as likely wrong as the front end's match would be.
            if c.min_constraint > 0.0 {
                let weakest = information_per_point(&fit, scan.len(), rms_reach(scan)).map_or(0.0, |(_, _, e)| e.eigenvalues.min());
                if fit.inliers < c.min_points || weakest < c.min_constraint {
                    continue;
                }
            }
            // The constraint is to the candidate keyframe nearest the match.
            let at_fit = fit.pose.position();
            let j = members.iter().copied().min_by(|&a, &b| (poses[a].position() - at_fit).norm().total_cmp(&(poses[b].position() - at_fit).norm())).unwrap_or(j);
            let information = self.information(Some(&fit), fit.pose.theta);
            let z = between(&poses[j], &fit.pose);
            // An edge the graph refuses (it cannot happen with finite matches) is dropped, not
            // an error: the scan has been taken in already.
            if self.graph.add_edge(Edge { from: j, to: k, measurement: z, information, robust: true }).is_ok() {
                added += 1;
                self.closed_with.extend_from_slice(&members);
            }
        }
        added
    }
}

/// The loop-closure submap of `members` (keyframe block `block`) in the cache `chains`: from
/// the cache if it is there with the same members and can follow the graph's `poses`, else
/// built and cached. Returns its index in the cache.
fn chain_submap(chains: &mut Vec<Submap>, keyframes: &[Keyframe], cfg: &SlamConfig, block: usize, members: &[usize], poses: &[Pose2]) -> Option<usize> {
    let hit = chains.iter().position(|s| s.block == block && s.holds(members));
    let build = || Submap::build(keyframes, poses, members, cfg, cfg.loop_search_linear, 0.0, block);
    let sub = match hit {
        Some(at) => {
            let mut sub = chains.remove(at);
            if sub.follow(poses) {
                sub
            } else {
                build()?
            }
        }
        None => build()?,
    };
    if chains.len() >= CHAIN_CACHE {
        chains.remove(0);
    }
    chains.push(sub);
    Some(chains.len() - 1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::{scenarios, Simulator};

    fn limits(sim: &Simulator) -> RangeLimits {
        RangeLimits { min: sim.lidar().range_min, max: sim.lidar().range_max }
    }

    /// Runs the pipeline over a scenario; returns (estimated, true) laser poses, the estimate
    /// taken to the truth's frame by the first pose.
    fn run(name: &str, config: SlamConfig, odometry: bool) -> (Vec<Pose2>, Vec<Pose2>) {
        let mut sim = Simulator::new(scenarios::get(name).expect("built in"), 1).expect("sim");
        let mut slam = Slam::new(config).expect("valid");
        let lim = limits(&sim);
        let angles = sim.angles().to_vec();
        let mut truth = Vec::new();
        while let Some(scan) = sim.next_scan() {
            let odom = odometry.then_some(scan.pose);
            slam.update(&scan.ranges, &angles, lim, scan.stamp, odom).expect("valid scan");
            truth.push(scan.pose);
        }
        slam.finish().expect("solves");
        let est: Vec<Pose2> = slam.trajectory().into_iter().map(|(_, p)| truth[0].compose(&p)).collect();
        (est, truth)
    }

    fn ate(est: &[Pose2], truth: &[Pose2]) -> (f64, f64) {
        let t = est.iter().zip(truth).map(|(a, b)| ((a.x - b.x).powi(2) + (a.y - b.y).powi(2)).sqrt()).fold(0.0, f64::max);
        let r = est.iter().zip(truth).map(|(a, b)| wrap_angle(a.theta - b.theta).abs()).fold(0.0, f64::max);
        (t, r)
    }

    #[test]
    fn scan_matcher_recovers_a_known_offset_on_simulated_scans() {
        let mut sim = Simulator::new(scenarios::get("static-scene").expect("built in"), 3).expect("sim");
        let lim = limits(&sim);
        let angles = sim.angles().to_vec();
        let scans: Vec<_> = (0..12).filter_map(|_| sim.next_scan()).collect();
        let cfg = SlamConfig::default();
        // The map: scan 0's surfaces at its true pose; the scan: number 11, 0.66 m further on.
        let (map_scan, scan) = (&scans[0], &scans[11]);
        let segments = scan_segments(&map_scan.ranges, &angles, lim.min, lim.max);
        let map = LocalMap::build(&segments, map_scan.pose, cfg.resolution, cfg.sigma, cfg.search_linear, 0.0);
        let points = voxel_filter(&scan_points(&scan.ranges, &angles, lim.min, lim.max), cfg.match_voxel);
        let slam = Slam::new(cfg).expect("valid");
        let params = slam.front_end_params(&points);
        for (dx, dy, dth) in [(0.2, -0.15, 8f64.to_radians()), (-0.25, 0.1, -12f64.to_radians()), (0.0, 0.0, 0.0)] {
            let prior = scan.pose.compose(&Pose2::new(dx, dy, dth));
            let fit = map.match_scan(&points, prior, &params).expect("a match");
            let err = between(&scan.pose, &fit.pose);
            eprintln!("offset ({dx}, {dy}, {dth:.3}): error {:.2} mm, {:.4} deg", 1e3 * err.x.hypot(err.y), err.theta.to_degrees());
            assert!((err.x * err.x + err.y * err.y).sqrt() < 0.01, "offset ({dx}, {dy}, {dth}): error {err:?}");
            assert!(err.theta.abs() < 0.2f64.to_radians(), "offset ({dx}, {dy}, {dth}): error {err:?}");
        }
    }

    #[test]
    fn static_scene_without_odometry_tracks_the_truth() {
        let (est, truth) = run("static-scene", SlamConfig::default(), false);
        assert_eq!(est.len(), truth.len());
        assert_eq!(est[0], truth[0], "the first scan is the map's origin");
        let (t, r) = ate(&est, &truth);
        eprintln!("static-scene, no odometry: max error {:.2} mm, {:.3} deg", t * 1e3, r.to_degrees());
        assert!(t < 0.05 && r < 1f64.to_radians(), "max error {t} m, {} deg", r.to_degrees());
    }

    #[test]
    fn odometry_is_the_prior_where_there_is_some() {
        // The sensor's true pose as odometry, through a laser offset: with the offset known,
        // the prediction is exact and the matches stay on the truth.
        let cfg = SlamConfig { laser_offset: [0.0; 3], ..SlamConfig::default() };
        let (est, truth) = run("static-scene", cfg, true);
        let (t, r) = ate(&est, &truth);
        assert!(t < 0.05 && r < 1f64.to_radians(), "max error {t} m, {} deg", r.to_degrees());
    }

    #[test]
    fn the_busy_hall_with_walkers_in_the_scans() {
        let (est, truth) = run("busy-hall", SlamConfig::default(), false);
        let (t, r) = ate(&est, &truth);
        eprintln!("busy-hall, no odometry: max error {:.2} mm, {:.3} deg", t * 1e3, r.to_degrees());
        assert!(t < 0.15 && r < 2f64.to_radians(), "max error {t} m, {} deg", r.to_degrees());
    }

    #[test]
    fn bad_input_is_an_error_that_changes_nothing() {
        let mut slam = Slam::new(SlamConfig::default()).expect("valid");
        let lim = RangeLimits { min: 0.1, max: 30.0 };
        let angles: Vec<f64> = (0..90).map(|k| (k as f64 * 4.0).to_radians()).collect();
        let ranges = vec![3.0; 90];
        slam.update(&ranges, &angles, lim, 1.0, None).expect("valid");
        let err = slam.update(&[], &[], lim, 2.0, None).expect_err("no beams");
        assert!(err.to_string().contains("ranges"), "{err}");
        let err = slam.update(&ranges, &angles[..10], lim, 2.0, None).expect_err("length mismatch");
        assert!(matches!(err, CoreError::LengthMismatch { .. }));
        let err = slam.update(&ranges, &angles, lim, f64::NAN, None).expect_err("NaN stamp");
        assert!(err.to_string().contains("stamp"), "{err}");
        let err = slam.update(&ranges, &angles, lim, 2.0, Some(Pose2::new(0.0, f64::NAN, 0.0))).expect_err("NaN odometry");
        assert!(err.to_string().contains("odometry.y"), "{err}");
        let err = slam.update(&ranges, &angles, lim, 0.5, None).expect_err("time went back");
        assert!(matches!(err, CoreError::TimeWentBack { index: 1, .. }), "{err}");
        let bad_limits = RangeLimits { min: f64::NAN, max: 30.0 };
        assert!(slam.update(&ranges, &angles, bad_limits, 2.0, None).is_err());
        assert_eq!(slam.scans(), 1, "no error left a trace");
        // All returns invalid: documented recovery, the predicted pose, not matched.
        let out = slam.update(&[f64::NAN; 90], &angles, lim, 2.0, None).expect("recovers");
        assert!(!out.matched && out.keyframe.is_none());
        assert_eq!(out.pose, Pose2::default());
        // An equal stamp is allowed.
        slam.update(&ranges, &angles, lim, 2.0, None).expect("same stamp");
        assert_eq!(slam.scans(), 3);
    }

    #[test]
    fn first_scan_without_returns_still_starts_at_the_origin() {
        let mut slam = Slam::new(SlamConfig::default()).expect("valid");
        let lim = RangeLimits { min: 0.1, max: 30.0 };
        let angles: Vec<f64> = (0..90).map(|k| (k as f64 * 4.0).to_radians()).collect();
        let out = slam.update(&[100.0; 90], &angles, lim, 0.0, None).expect("recovers");
        assert_eq!((out.pose, out.keyframe, out.matched), (Pose2::default(), None, false));
        let out = slam.update(&[3.0; 90], &angles, lim, 0.1, None).expect("valid");
        assert_eq!(out.keyframe, Some(0));
        assert_eq!(slam.trajectory().len(), 2);
    }

    /// The settings before the match-quality check: every match trusted, no speed limits (and
    /// no keyframe reuse, which came later).
    fn trusting() -> SlamConfig {
        SlamConfig { min_constraint: 0.0, max_speed: 1e4, max_turn_rate: 1e6, fallback_decay: 1e6, reuse_keyframes: false, ..SlamConfig::default() }
    }

    /// (largest step between scans, steps over 0.5 m, warnings) of SLAM without odometry.
    fn open_field(config: SlamConfig) -> (f64, usize, MatchWarnings) {
        let mut sim = Simulator::new(scenarios::get("open-field-follow").expect("built in"), 1).expect("sim");
        let mut slam = Slam::new(config).expect("valid");
        let lim = limits(&sim);
        let angles = sim.angles().to_vec();
        while let Some(scan) = sim.next_scan() {
            slam.update(&scan.ranges, &angles, lim, scan.stamp, None).expect("valid scan");
        }
        slam.finish().expect("solves");
        let traj = slam.trajectory();
        let steps: Vec<f64> = traj.windows(2).map(|w| (w[1].1.position() - w[0].1.position()).norm()).collect();
        assert!(traj.iter().all(|(_, p)| p.x.is_finite() && p.y.is_finite() && p.theta.is_finite()));
        (steps.iter().copied().fold(0.0, f64::max), steps.iter().filter(|&&d| d > 0.5).count(), slam.warnings())
    }

    #[test]
    fn an_open_field_behind_a_walker_is_flagged_and_stays_within_the_limits() {
        // The walker's legs alone make matches that move the sensor by metres between scans.
        let (max_step, fast, warnings) = open_field(trusting());
        eprintln!("trusting every match: largest step {max_step:.2} m, {fast} steps over 0.5 m, {warnings:?}");
        assert!(max_step > 1.0 && fast >= 3, "largest step {max_step} m, {fast} steps over 0.5 m");
        assert_eq!(warnings.under_constrained + warnings.jumps, 0);
        let cfg = SlamConfig::default();
        let (max_step, fast, warnings) = open_field(cfg.clone());
        eprintln!("with the check: largest step {max_step:.2} m, {fast} steps over 0.5 m, {warnings:?}");
        // 10 Hz: a scan may move the laser max_speed / 10 plus the slack.
        assert!(max_step <= cfg.max_speed * 0.1 + cfg.jump_slack_translation + 1e-9, "largest step {max_step} m");
        assert!(warnings.under_constrained > 0 && warnings.total() > 900, "{warnings:?}");
    }

    /// Two parallel walls along world x, and a scan of them seen from `pose` (x from -4 to 4).
    fn corridor() -> (LocalMap, Vec<Point2<f64>>, Pose2) {
        let walls: Vec<Segment> = vec![(Point2::new(-20.0, 1.0), Point2::new(20.0, 1.0)), (Point2::new(-20.0, -1.2), Point2::new(20.0, -1.2))];
        let map = LocalMap::build(&walls, Pose2::default(), 0.05, 0.06, 0.3, 0.0);
        let truth = Pose2::new(0.3, 0.05, 0.0);
        let inv = truth.isometry().inverse();
        let mut points = Vec::new();
        for (a, b) in &walls {
            for i in 0..=80 {
                let x = -4.0 + 0.1 * i as f64 + 0.013 * (i % 3) as f64;
                let y = a.y + (b.y - a.y) * (x - a.x) / (b.x - a.x);
                points.push(inv * Point2::new(truth.x + x, y));
            }
        }
        (map, points, truth)
    }

    #[test]
    fn a_corridor_keeps_the_prior_along_its_axis_and_the_match_across_it() {
        let (map, points, truth) = corridor();
        let mut slam = Slam::new(SlamConfig::default()).expect("valid");
        let prior = Pose2::new(truth.x + 0.2, truth.y - 0.06, 0.02);
        slam.last_pose = prior;
        let fit = map.match_scan(&points, prior, &slam.front_end_params(&points)).expect("a match");
        let (pose, q, dropped) = slam.judge(prior, Some(&fit), &points, 0.1, 1);
        assert!(q.under_constrained && !q.jump && !q.unmatched && q.fallback(), "{q:?}");
        assert_eq!(dropped.len(), 1, "{dropped:?}");
        assert!(q.constraint[0] < 0.01 && q.constraint[1] > 0.1 && q.constraint[2] > 0.01, "{q:?}");
        assert!(q.weakest < 0.01 && q.inliers == points.len(), "{q:?}");
        // Along the corridor the prior, across it and in heading the walls.
        assert!((pose.x - prior.x).abs() < 0.01, "{pose:?}");
        assert!((pose.y - truth.y).abs() < 0.01 && pose.theta.abs() < 0.2f64.to_radians(), "{pose:?}");
        // Without the check the free axis is wherever the refinement left it.
        let trusting = Slam { config: trusting(), ..slam.clone() };
        let (_, q, dropped) = trusting.judge(prior, Some(&fit), &points, 0.1, 1);
        assert!(!q.under_constrained && dropped.is_empty());
    }

    #[test]
    fn a_match_faster_than_the_limits_is_rejected_for_the_prior() {
        let mut slam = Slam::new(SlamConfig::default()).expect("valid");
        slam.last_pose = Pose2::new(1.0, 2.0, 0.5);
        let prior = Pose2::new(1.1, 2.0, 0.5);
        let points: Vec<Point2<f64>> = (0..40).map(|k| Point2::new(2.0 + 0.1 * k as f64, if k % 2 == 0 { 1.0 } else { -1.0 })).collect();
        // A fit that fixes every direction firmly.
        let fit = |pose| Refined { pose, score: 0.9, hessian: Matrix3::identity() * 40.0, mean_residual: 1e-4, inliers: 40 };
        // 0.2 m in 0.1 s is 2 m/s: accepted.
        let (pose, q, dropped) = slam.judge(prior, Some(&fit(Pose2::new(1.2, 2.0, 0.5))), &points, 0.1, 5);
        assert!(!q.fallback() && dropped.is_empty() && (pose.x - 1.2).abs() < 1e-12, "{q:?} {pose:?}");
        // 1 m in 0.1 s is 10 m/s: the prior.
        let (pose, q, dropped) = slam.judge(prior, Some(&fit(Pose2::new(2.0, 2.0, 0.5))), &points, 0.1, 5);
        assert!(q.jump && q.fallback() && dropped.len() == 3 && pose == prior, "{q:?} {pose:?}");
        // 60° in 0.1 s is 600°/s: the prior.
        let (pose, q, _) = slam.judge(prior, Some(&fit(Pose2::new(1.1, 2.0, 0.5 + 60f64.to_radians()))), &points, 0.1, 5);
        assert!(q.jump && pose == prior, "{q:?}");
        // No match at all after the first scan: unmatched, counted once.
        let (pose, q, _) = slam.judge(prior, None, &points, 0.1, 5);
        assert!(q.unmatched && pose == prior);
        let mut w = MatchWarnings::default();
        w.count(&q);
        w.count(&MatchQuality { jump: true, under_constrained: true, ..MatchQuality::default() });
        w.count(&MatchQuality::default());
        assert_eq!((w.unmatched, w.jumps, w.under_constrained, w.total()), (1, 1, 0, 2));
    }

    /// A room with a central block, pillars and shelves (the soak bench's, `benches/soak.py`)
    /// and a 360° lidar driven `laps` times around a 22.5 m stadium-shaped loop around the
    /// block at 1 m/s, 10 Hz.
    fn loop_world(laps: usize) -> (Simulator, usize) {
        let (half, r) = (2.1, 2.25);
        let length = 4.0 * half + 2.0 * std::f64::consts::PI * r;
        let n = (length / 0.5).round() as usize;
        let lap: Vec<[f64; 2]> = (0..n)
            .map(|k| {
                let mut s = k as f64 * length / n as f64;
                let arc = std::f64::consts::PI * r;
                if s < 2.0 * half {
                    return [-half + s, -r];
                }
                s -= 2.0 * half;
                if s < arc {
                    let a = -std::f64::consts::FRAC_PI_2 + s / r;
                    return [half + r * a.cos(), r * a.sin()];
                }
                s -= arc;
                if s < 2.0 * half {
                    return [half - s, r];
                }
                s -= 2.0 * half;
                let a = std::f64::consts::FRAC_PI_2 + s / r;
                [-half + r * a.cos(), r * a.sin()]
            })
            .collect();
        let mut path: Vec<[f64; 2]> = (0..laps).flat_map(|_| lap.iter().copied()).collect();
        path.push(lap[0]);
        let per_lap = (length * 10.0).round() as usize;
        let fmt: Vec<String> = path.iter().map(|p| format!("[{:.4}, {:.4}]", p[0], p[1])).collect();
        let toml = format!(
            "name = \"loop\"\nscans = {}\n[lidar]\nnoise = \"realistic\"\nstep_deg = 1.0\n[sensor]\npath = [{}]\nspeed = 1.0\n\
             [[walls]]\npoints = [[-5.5, -3.75], [5.5, -3.75], [5.5, 3.75], [-5.5, 3.75]]\nclosed = true\n\
             [[boxes]]\ncenter = [0.0, 0.0]\nsize = [5.0, 1.2]\n[[boxes]]\ncenter = [-5.2, 0.5]\nsize = [0.5, 1.6]\n\
             [[circles]]\ncenter = [3.0, 2.9]\nradius = 0.2\n[[circles]]\ncenter = [-2.0, -3.0]\nradius = 0.25\n\
             [[boxes]]\ncenter = [4.6, -3.3]\nsize = [1.2, 0.5]\n",
            laps * per_lap,
            fmt.join(", ")
        );
        let spec = crate::sim::ScenarioSpec::from_toml(&toml, "loop.toml").expect("valid world");
        (Simulator::new(spec, 2).expect("sim"), per_lap)
    }

    /// Keyframes, graph edges and loop closures at the end of each lap, and the largest
    /// position error against the truth over each lap (after the final optimisation).
    fn drive_laps(laps: usize, config: SlamConfig) -> (Vec<(usize, usize, usize)>, Vec<f64>, Slam) {
        drive(laps, Slam::new(config).expect("valid"))
    }

    /// [`drive_laps`] with a pipeline made by the caller.
    fn drive(laps: usize, mut slam: Slam) -> (Vec<(usize, usize, usize)>, Vec<f64>, Slam) {
        let (mut sim, per_lap) = loop_world(laps);
        let lim = limits(&sim);
        let angles = sim.angles().to_vec();
        let (mut counts, mut truth) = (Vec::new(), Vec::new());
        while let Some(scan) = sim.next_scan() {
            slam.update(&scan.ranges, &angles, lim, scan.stamp, None).expect("valid scan");
            truth.push(scan.pose);
            if truth.len() % per_lap == 0 {
                counts.push((slam.keyframes(), slam.graph().edges().len(), slam.loop_closures()));
            }
        }
        slam.finish().expect("solves");
        let est: Vec<Pose2> = slam.trajectory().into_iter().map(|(_, p)| truth[0].compose(&p)).collect();
        let errors = est.chunks(per_lap).zip(truth.chunks(per_lap)).map(|(e, t)| ate(e, t).0).collect();
        (counts, errors, slam)
    }

    #[test]
    fn driving_a_mapped_loop_again_adds_no_keyframes() {
        let (counts, errors, slam) = drive_laps(3, SlamConfig::default());
        eprintln!("reuse: (keyframes, edges, closures) at each lap's end {counts:?}, max error per lap {errors:?} m, {} scans reused a keyframe", slam.reused());
        let first = counts[0].0;
        // The second lap may add the few keyframes before its first closure; from then on the
        // robot is in mapped space.
        assert!(counts[1].0 - first <= first / 5, "{counts:?}");
        assert_eq!(counts[2], counts[1], "the third lap added to the graph: {counts:?}");
        assert!(slam.reused() >= 100, "{}", slam.reused());
        assert!(errors.iter().all(|&e| e < 0.15), "{errors:?}");
        // Without reuse every lap adds about as many keyframes as the first.
        let (counts, errors, _) = drive_laps(3, SlamConfig { reuse_keyframes: false, ..SlamConfig::default() });
        eprintln!("no reuse: {counts:?}, max error per lap {errors:?} m");
        assert!(counts[2].0 - counts[1].0 > first / 2, "{counts:?}");
    }

    #[test]
    fn a_gathered_map_taken_again_is_the_map_built_afresh() {
        let (_, _, mut slam) = drive_laps(2, SlamConfig::default());
        let fresh = |slam: &Slam, sub: &Submap| {
            let members: Vec<usize> = sub.members.iter().map(|(i, _)| *i).collect();
            Submap::build(&slam.keyframes, slam.graph.poses(), &members, &slam.config, slam.config.search_linear, LOCAL_MARGIN, 0).expect("a map")
        };
        let first = slam.submap_around(40, None).expect("a map");
        eprintln!("a gathered map: {} keyframes, {} x {} cells", first.members.len(), first.map.field().width(), first.map.field().height());
        let again = slam.submap_around(40, None).expect("a map");
        assert!(Arc::ptr_eq(&first.map, &again.map), "the second gathering is the cache's");
        assert_eq!(again.members, first.members);
        assert_eq!(again.centre, Some(40));
        let built = fresh(&slam, &again);
        assert!(*again.map == *built.map && again.members == built.members, "the cached map is the one a build makes");
        // Bounded, least recently used out first: after a map around every keyframe the one
        // around 40 is gone, and gathered again it is built anew, the same.
        for k in 0..slam.keyframes() {
            slam.submap_around(k, None).expect("a map");
            assert!(slam.gathered.maps.len() <= GATHERED_CACHE);
        }
        let rebuilt = slam.submap_around(40, None).expect("a map");
        assert!(!Arc::ptr_eq(&first.map, &rebuilt.map) && *rebuilt.map == *first.map);
        // Once the graph moves a node none of the maps is valid.
        let (j, _) = first.members[first.members.len() / 2];
        let p = slam.graph.poses()[j];
        slam.graph.set_pose(j, Pose2::new(p.x + 0.1, p.y, p.theta)).expect("in range");
        let moved = slam.submap_around(40, None).expect("a map");
        assert!(!Arc::ptr_eq(&moved.map, &rebuilt.map) && *moved.map != *first.map);
        assert!(*moved.map == *fresh(&slam, &moved).map && slam.gathered.maps.len() == 1);
        // A change copies the map first, leaving the cache's as it was.
        let mut changed = moved.clone();
        let other = (0..slam.keyframes()).find(|i| moved.members.iter().all(|(m, _)| m != i)).expect("a keyframe not in the map");
        assert!(changed.insert(other, &slam.keyframes[other], &slam.graph.poses()[other]));
        assert!(!Arc::ptr_eq(&changed.map, &moved.map) && Arc::ptr_eq(&slam.gathered.maps[0].map, &moved.map));
        assert!(*slam.gathered.maps[0].map == *fresh(&slam, &moved).map);
    }

    #[test]
    fn the_cache_of_gathered_maps_changes_no_pose() {
        let (counts, errors, cached) = drive_laps(3, SlamConfig::default());
        let mut bare = Slam::new(SlamConfig::default()).expect("valid");
        bare.gathered = MapCache::new(0);
        let (bare_counts, bare_errors, bare) = drive(3, bare);
        assert!(!cached.gathered.maps.is_empty() && bare.gathered.maps.is_empty());
        assert_eq!((counts, errors), (bare_counts, bare_errors));
        assert_eq!(cached.trajectory(), bare.trajectory(), "the same poses, to the bit");
    }

    #[test]
    fn unmeasured_motion_fades_and_predictions_keep_to_the_limits() {
        let cfg = SlamConfig { fallback_decay: 1.0, ..SlamConfig::default() };
        let slam = Slam::new(cfg).expect("valid");
        let delta = Pose2::new(0.1, 0.05, 0.0);
        let along_x = [Vector3::x()];
        let faded = slam.faded(delta, &along_x, 2.0, 1.0);
        assert!((faded.x - 0.1 * (-1f64).exp()).abs() < 1e-12 && (faded.y - 0.05).abs() < 1e-12, "{faded:?}");
        assert_eq!(slam.faded(delta, &[], 2.0, 1.0), delta);
        let stop = Slam::new(SlamConfig { fallback_decay: 0.0, ..SlamConfig::default() }).expect("valid");
        let all = [Vector3::x(), Vector3::y(), Vector3::z()];
        assert_eq!(stop.faded(delta, &all, 2.0, 0.1), Pose2::new(0.0, 0.0, 0.0));
        // A constant velocity of 20 m/s is predicted at the 3 m/s limit.
        let mut slam = Slam::new(SlamConfig::default()).expect("valid");
        slam.records.push(Record { stamp: 0.0, keyframe: None, relative: Pose2::default() });
        slam.velocity = Some((Pose2::new(2.0, 0.0, 3.0), 0.1));
        let p = slam.predict(None, 0.1);
        assert!((p.x - 0.3).abs() < 1e-9 && (p.theta - 18f64.to_radians()).abs() < 1e-9, "{p:?}");
    }
}
