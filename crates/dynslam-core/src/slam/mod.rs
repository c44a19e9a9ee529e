//! 2D SLAM for one planar laser: a scan-matching front end and a pose-graph back end.
//!
//! # Front end
//! Each scan is matched against a local map made of the last keyframes' surfaces:
//! 1. **Prior.** The robot's odometry, where the log has it (taken to the laser through
//!    [`SlamConfig::laser_offset`]); otherwise constant velocity, the last scan's motion scaled
//!    to this scan's interval.
//! 2. **Map.** Each keyframe's returns are joined into surface segments between neighbouring
//!    beams ([`preprocess::scan_segments`]); the map holds, per 0.05 m cell, the squared distance
//!    to the nearest segment ([`field`]), exact and interpolated bicubically without bias, and
//!    the likelihood `exp(-d²/2σ²)` derived from it.
//! 3. **Correlative search** ([`correlative`]): branch and bound over a window of ±0.3 m and
//!    ±15° around the prior, scoring the scan points' mean likelihood, with max-grids of blocks
//!    of 2, 4, 8, ... cells as the bounds and a mild penalty for distance from the prior (a
//!    corridor, where every shift along it scores alike, keeps the prior's position along it).
//!    Exhaustive in result, far cheaper than exhaustive search.
//! 4. **Refinement** ([`refine`]): Gauss-Newton (Levenberg-Marquardt damped) from the search's
//!    pose on the distance field, i.e. point-to-line ICP with a Cauchy kernel, to sub-cell
//!    accuracy; its Hessian gives the match's information matrix.
//!
//! 5. **Trust** ([`MatchQuality`]): the refinement's Hessian, per scan point and with rotation
//!    scaled by the points' RMS range, says how firmly the match fixes each direction of the
//!    pose. Along a direction whose eigenvalue is below [`SlamConfig::min_constraint`] (the axis
//!    of a corridor; in an open field where a scan holds little but a walker's legs, the turn
//!    and slide that move a small cluster alike) the pose keeps the prior's value, and the
//!    prior's constant velocity fades there ([`SlamConfig::fallback_decay`]). A match that would
//!    move the laser faster than [`SlamConfig::max_speed`] or [`SlamConfig::max_turn_rate`] is
//!    rejected for the prior, which is itself capped to those limits. Such scans are counted by
//!    reason ([`Slam::warnings`]); loop closures are held to the same test.
//!
//! A scan becomes a keyframe when it is [`SlamConfig::keyframe_distance`] from the keyframe it
//! would be kept relative to (the last one, or one reused: see below) or
//! has turned [`SlamConfig::keyframe_angle`]. Other scans are stored as poses relative to their
//! keyframe, so that they move with it when the back end moves it. The local map takes each new
//! keyframe in place (only the cells near its segments and their max-grid blocks are
//! recomputed) until it holds 1.5 × [`SlamConfig::local_keyframes`], then is rebuilt from the
//! last [`SlamConfig::local_keyframes`]. Maps live in a frame of their own: when an
//! optimisation moves their keyframes rigidly together, the frame follows and nothing is
//! rebuilt.
//!
//! # Mapped space
//! With [`SlamConfig::reuse_keyframes`] (the default) a robot that stays in mapped space adds
//! nothing to the map: a scan due to become a keyframe whose trusted match was made against a
//! local map holding a keyframe within [`SlamConfig::keyframe_distance`] and
//! [`SlamConfig::keyframe_angle`] of it takes that keyframe as its reference instead, and the
//! scans after it are kept relative to it. After a loop closure the local map is gathered
//! around the new keyframe from the keyframes nearby that matches tied to it (its own pass and
//! the closures' maps); as the robot moves on through mapped space, around the reused
//! keyframe from every pass within [`SlamConfig::local_keyframes`] × keyframe distance / 2,
//! once it is three quarters of that from where the map was gathered. A map gathered from the
//! same keyframes while the graph has not moved since ([`PoseGraph::revision`]) is the same map,
//! so the last few gathered are kept and taken again: a robot going round a mapped loop builds
//! each of its maps once, not on every pass. The keyframes near a
//! pose are found through a grid hash of their positions ([`spatial`]), for reuse, these maps
//! and loop-closure candidates alike; a keyframe made after a reused one is tied to it in the
//! graph. On a 25 m loop driven for an hour (`benches/soak.py`) the keyframes, graph and loop
//! closures stop growing after the first lap.
//!
//! # Back end
//! Keyframes are the nodes of an SE(2) pose graph ([`pose_graph`]); each is tied to the one
//! before by its front-end match, with the match's information matrix (so that a corridor's
//! free axis is a weak constraint). For every new keyframe, [`loop_closure`] picks old
//! keyframes nearby with enough path in between; the new keyframe's scan is matched against
//! the map of the candidate's block of keyframes (cached, so that the keyframes after it,
//! passing the same place, reuse it) with a wider window (±1.5 m, ±20°) and a higher score
//! threshold, and each accepted match adds an edge under a Cauchy kernel. After a closure the
//! graph is optimised (Levenberg-Marquardt, sparse Cholesky of `faer` with AMD ordering; the
//! choice is argued in [`pose_graph`]); [`Slam::finish`] optimises to convergence at the end.
//!
//! # Figures
//! FR079 (4,791 scans, no odometry; `benches/slam_speed.py`), mean ± std over 1,065
//! ground-truth relations: translational 0.044 ± 0.034 m, rotational 0.42 ± 0.44° with loop
//! closure, in 19 s (55× real time on two cores); the front end alone 0.09 ± 0.16 m in 5 s.
//! Published: scan matching 0.258 m, GMapping 0.061 m, Cartographer 0.045 m.
//!
//! # Input that cannot be used
//! Errors, leaving the pipeline untouched: a scan with no beams, ranges and angles of different
//! lengths, a non-finite stamp, odometry or range limit, a stamp earlier than the previous one.
//! Recovered, and documented on [`ScanUpdate::matched`]: a scan with too few valid returns, or
//! whose match scores below threshold, keeps its predicted pose, and never becomes a keyframe
//! if it has too few returns; an under-constrained or too fast match gives way to the prior
//! (wholly or along its weak directions) and is counted in [`MatchWarnings`]. On FR079 no scan
//! is flagged; on the simulated `open-field-follow` (86°, 5.6 m, a walker ahead) 999 of 1000.

pub mod config;
pub mod correlative;
pub mod field;
pub mod local_map;
pub mod loop_closure;
pub mod pipeline;
pub mod pose_graph;
pub mod preprocess;
pub mod refine;
pub mod spatial;

pub use config::SlamConfig;
pub use pipeline::{MatchQuality, MatchWarnings, ScanUpdate, Slam};
pub use pose_graph::{Edge, OptimizeParams, PoseGraph};
