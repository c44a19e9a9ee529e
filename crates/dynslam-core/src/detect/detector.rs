//! Dynamic-object detection: the paper's Algorithm 1 ([`Mode::Literal`]) and the improved
//! default ([`Mode::Default`]), one scan at a time.
//!
//! Literal: of three consecutive scans C, A, B, cluster A and B, match B's segments to A's by
//! their seven eigenvalue features, and report each unmatched B segment whose box holds no point
//! of C.
//!
//! Default, where the literal method fails:
//! - comparison scans are chosen by elapsed time, not index, so slow movers and fast sampling
//!   still show motion;
//! - the box test becomes a visibility test: a point is evidence of motion only where an earlier
//!   scan's beams passed through (free space), not merely where it had no point. Walls and wall
//!   ends seen anew as the sensor moves were occluded or out of view before and are not reported;
//! - only points with that evidence are clustered into objects, so a person next to a wall is cut
//!   out of the wall's segment, and the cluster tolerance joins a person's two legs;
//! - a place seen occupied before it was seen free (glass, flicker) is not motion, and ghosts
//!   mirrored behind glass lie where no beam ever reached;
//! - what remains is matched to the previous segments in place (the paper's matching with a
//!   spatial gate): a segment that stayed put with the same shape is static.

use std::collections::VecDeque;

use nalgebra::{Point2, Vector2};
use serde::{Deserialize, Serialize};

use crate::detect::blind::BlindBeams;
use crate::detect::cluster::{self, ClusterParams};
use crate::error::{finite, CoreError, Result};
use crate::detect::features::{Aabb, Descriptor};
use crate::geometry::{BeamDirections, Pose2, RangeLimits};
use crate::detect::matching::{match_segments, MatchParams};
use crate::detect::roi::BoxIndex;
use crate::detect::tracking::{Tracker, TrackerConfig};
use crate::detect::visibility::{Evidence, Margins, RangeImage};

/// Which method runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// The improved method.
    #[default]
    Default,
    /// Exactly the paper's steps.
    Literal,
}

/// Parameters of the detector, with documented defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DetectorConfig {
    /// Literal or default method.
    pub mode: Mode,
    /// Euclidean clustering tolerance of scan segments (m). Default 0.3.
    pub cluster_tolerance: f64,
    /// Fewest points of a segment. Default 3.
    pub min_points: usize,
    /// Most points of a segment. Default 5000.
    pub max_points: usize,
    /// Largest seven-feature distance of matching segments. Default 0.1.
    pub feature_threshold: f64,
    /// Default mode: clustering tolerance of moving points into objects (m); joins a person's
    /// legs. Default 0.5.
    pub object_tolerance: f64,
    /// Default mode: fewest points of an object. Default 3.
    pub min_object_points: usize,
    /// Default mode: largest box diagonal of an object (m); longer things are structure. Default 2.5.
    pub max_object_extent: f64,
    /// Default mode: range tolerance (m) when an earlier beam ended at a point. Default 0.15.
    pub free_margin: f64,
    /// Default mode: target ages (s) of the comparison scans. Default [0.3, 0.6, 1.0, 1.6].
    pub comparison_ages: Vec<f64>,
    /// Default mode: oldest comparison scan (s). Default 2.5.
    pub max_comparison_age: f64,
    /// Default mode: whether a beam with no return saw free space up to the maximum range.
    /// Default true (beams die in open space); set false for lidars with many dropouts.
    pub no_return_is_free: bool,
    /// Default mode: a candidate object that matches a segment of the newest comparison scan
    /// within this distance (m) and by features stayed put, and is static. Default 0.05.
    pub match_gate: f64,
    /// Default mode: fewest consecutive beams a moving point's run must span. Returns that
    /// flicker beam by beam (glass, dust) rarely fill neighbouring beams; a leg always does.
    /// Default 2.
    pub min_run: usize,
    /// Default mode: smallest share of the beams across an object's angular span that must
    /// return from it (see `beam_fill`). Default 0.25.
    pub min_fill: f64,
    /// Default mode: how far back (s) a place seen occupied before it was seen free marks it
    /// as flickering rather than moving. Default 5.
    pub flicker_window: f64,
    /// Default mode: range tolerance (m) of "seen occupied" in the flicker test; tight, so that
    /// a wall just behind a person is not taken for the person. Default 0.06.
    pub flicker_margin: f64,
    /// Default mode: separate earlier runs of "seen occupied" that make a place flicker.
    /// Default 2.
    pub flicker_blocks: usize,
    /// Default mode: fewest kept scans that must have seen a moving point's place free.
    /// Default 2.
    pub min_free_scans: usize,
    /// Default mode: largest share of the kept scans that saw a moving point's place that may
    /// have seen it occupied (see `Detector::reached`). A walker occupies a place for a few
    /// scans of the five seconds kept; a wall, however noisy, for most of them. Default 0.3.
    pub static_share: f64,
    /// Default mode: seconds after which a walker has left the place it held (a 0.4 m body at
    /// 0.4 m/s, the slowest walk this detector is for). A place that only beams without a return
    /// showed free must not have returned in the kept scans older than this. Default 1.0.
    pub self_clearance: f64,
    /// Default mode: standard deviation (m) of a range at zero range. Default 0.02 (the
    /// LD-OEM 1000 data sheet gives ±25 mm statistical error; Hokuyo UTM-30LX characterisations
    /// (Okubo et al. 2009, Pomerleau et al. 2012) 10-30 mm).
    pub range_noise: f64,
    /// Default mode: growth (m per m of range) of that standard deviation: beam spot, incidence
    /// and mixed returns grow with range. Default 0.01 (1 % of range, the accuracy Hokuyo and
    /// SICK indoor lidars quote beyond 10 m).
    pub range_noise_per_m: f64,
    /// Default mode: standard deviation (m) of the position error between a scan and the
    /// comparison scans (odometry or scan matching over a second or two). Default 0.03.
    pub pose_noise_xy: f64,
    /// Default mode: standard deviation (rad) of the heading error between them, and of the
    /// skew of a scan taken while the robot turns. Default 0.01 (0.6°).
    pub pose_noise_theta: f64,
    /// Default mode: standard deviations a return must lie beyond a point for its beam to have
    /// passed it, and within for it to have hit it (the free-space test's margins). Default 3.
    pub noise_sigmas: f64,
    /// Default mode: an object is reported once its track is confirmed and has travelled this
    /// far (m) from where it began, and from then on for the track's life: noise and pose error
    /// make wall fragments flicker in place, people walk away. 0 reports every object. Default 0:
    /// on the moving-robot bag people are seen in under half the scans, their tracks break up,
    /// and 0.3 m cut recall from 0.44 to 0.05 (static objects from 15 to 5 per 100 scans).
    pub min_travel: f64,
    /// Default mode: seconds of later scans that decide each object before it is reported
    /// (fixed-lag smoothing, for recorded logs). An object whose place the scans within `lag`
    /// after it keep hitting for half the lag or more is something that stays (a surface come
    /// into view, a door shut, a person standing): a walker at 0.2 m/s or more has left its
    /// place within half the lag (0.3 m of body), and the people who stand and chat in the
    /// moving-robot bag move at 0.06-0.1 m/s. Objects are then reported `lag` seconds late, with
    /// the index and stamp of their own scan; [`Detector::finish`] reports the last ones. 0
    /// decides at once, as a robot acting on what it sees must (the closed loop and `live` set
    /// 0). Default 3: on the real logs it cut objects on static structure from 18.6 to 1.7 per
    /// 100 scans (moving-robot bag) and from 3.9 to 1.9 (FR079), recall on moving people 0.77 to
    /// 0.76.
    pub lag: f64,
    /// Default mode: a track that walks on (confirmed, its speed known and at least
    /// `continue_speed`, travelled farther than the gate) keeps its object in a scan where the free-space test missed it: the
    /// scan's segment nearest its predicted position, within `continue_gate` (m), becomes its
    /// object if no larger than `continue_extent`, not continuing a surface, and not a place
    /// the scans before it saw occupied (`Detector::held_before`) or the lag's after it held. A walker's
    /// place is not seen free in every scan (beams that return nothing, a leg hidden behind the
    /// other); the track knows where it went. 0 turns it off (the closed loop and `live` do: the
    /// planner coasts confirmed tracks on their predictions anyway). Default 0.4 m: the body of
    /// a person, against the 0.08 m jitter of a centre.
    pub continue_gate: f64,
    /// Default mode: slowest track (m/s) whose object is kept by `continue_gate`. Default 0.3:
    /// the slow walk the self-clearance and the lag are set for; people who stand and chat go
    /// at 0.06-0.1 m/s, and a wall fragment's track jitters in place.
    pub continue_speed: f64,
    /// Default mode: largest box diagonal (m) of a segment kept by `continue_gate`. Default 1.0:
    /// a person, legs apart; a wall beside the walker is longer.
    pub continue_extent: f64,
    /// Default mode: largest share of a scan's returns that the scan before it may have seen
    /// through (its beams passed them by the free-space margin) before the two are taken to
    /// disagree on the pose rather than on what moved. Movers are a minority of a view: on the
    /// real logs with sound poses the share stays under 0.27 (people crowding a stationary
    /// sensor), while a scan matcher's wrong match puts half a scan or more in seen-through
    /// space. A scan past it is a pose break: it reports nothing, and the history and tracks
    /// before it are dropped, since nothing can be compared across it
    /// ([`Detector::pose_breaks`] counts them). 1 turns the check off. Default 0.4.
    pub max_see_through: f64,
    /// Default mode: seconds of scans after which a beam that has returned in none of them is
    /// blind (a sector the robot's own body, a mount or a cover blocks reads "no return" in every
    /// scan): the free-space test does not ask it until it returns ([`crate::detect::blind`]).
    /// A beam into open space returns nothing too, hence the watch. 0 turns it off. Default 30:
    /// on the moving-robot bag 135 of 768 beams never return (two sectors the wheelchair
    /// blocks), and the static clutter passing behind one came out of it as movers; a beam of
    /// the stationary bag's that looks into open space returned within 23 s in 9 of 10.
    pub blind_after: f64,
    /// Tracking of the detected objects.
    pub tracking: TrackerConfig,
}

impl Default for DetectorConfig {
    fn default() -> Self {
        Self {
            mode: Mode::Default,
            cluster_tolerance: 0.3,
            min_points: 3,
            max_points: 5000,
            feature_threshold: 0.1,
            object_tolerance: 0.5,
            min_object_points: 3,
            max_object_extent: 2.5,
            free_margin: 0.15,
            comparison_ages: vec![0.3, 0.6, 1.0, 1.6],
            max_comparison_age: 2.5,
            no_return_is_free: true,
            match_gate: 0.05,
            min_run: 2,
            min_fill: 0.25,
            flicker_window: 5.0,
            flicker_margin: 0.06,
            flicker_blocks: 2,
            min_free_scans: 2,
            static_share: 0.3,
            self_clearance: 1.0,
            range_noise: 0.02,
            range_noise_per_m: 0.01,
            pose_noise_xy: 0.03,
            pose_noise_theta: 0.01,
            noise_sigmas: 3.0,
            min_travel: 0.0,
            lag: 3.0,
            continue_gate: 0.4,
            continue_speed: 0.3,
            continue_extent: 1.0,
            max_see_through: 0.4,
            blind_after: 30.0,
            tracking: TrackerConfig::default(),
        }
    }
}

impl DetectorConfig {
    /// Parses a JSON object of parameters (unknown keys are errors); `source` names it.
    pub fn from_json(text: &str, source: &str) -> Result<Self> {
        let cfg: Self = serde_json::from_str(text).map_err(|e| CoreError::Config {
            source_name: source.to_string(),
            message: e.to_string(),
        })?;
        cfg.validate().map_err(|e| CoreError::Config { source_name: source.to_string(), message: e.to_string() })?;
        Ok(cfg)
    }

    /// The configuration as JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<()> {
        let positive = |field: &str, v: f64, hi: f64| -> Result<()> {
            finite(field, v)?;
            if v <= 0.0 || v > hi {
                return Err(CoreError::OutOfRange { field: field.into(), value: v, expected: format!("in (0, {hi}]") });
            }
            Ok(())
        };
        positive("cluster_tolerance", self.cluster_tolerance, 10.0)?;
        positive("object_tolerance", self.object_tolerance, 10.0)?;
        positive("max_object_extent", self.max_object_extent, 100.0)?;
        positive("free_margin", self.free_margin, 5.0)?;
        positive("max_comparison_age", self.max_comparison_age, 600.0)?;
        positive("match_gate", self.match_gate, 10.0)?;
        positive("flicker_window", self.flicker_window, 600.0)?;
        positive("flicker_margin", self.flicker_margin, 5.0)?;
        for (field, v) in [
            ("range_noise", self.range_noise),
            ("range_noise_per_m", self.range_noise_per_m),
            ("pose_noise_xy", self.pose_noise_xy),
            ("pose_noise_theta", self.pose_noise_theta),
            ("noise_sigmas", self.noise_sigmas),
        ] {
            finite(field, v)?;
            if !(0.0..=10.0).contains(&v) {
                return Err(CoreError::OutOfRange { field: field.into(), value: v, expected: "in [0, 10]".into() });
            }
        }
        finite("min_travel", self.min_travel)?;
        if !(0.0..=100.0).contains(&self.min_travel) {
            return Err(CoreError::OutOfRange { field: "min_travel".into(), value: self.min_travel, expected: "in [0, 100]".into() });
        }
        positive("self_clearance", self.self_clearance, 600.0)?;
        for (field, value) in [("continue_gate", self.continue_gate), ("continue_speed", self.continue_speed), ("continue_extent", self.continue_extent)] {
            finite(field, value)?;
            if !(0.0..=100.0).contains(&value) {
                return Err(CoreError::OutOfRange { field: field.into(), value, expected: "in [0, 100]".into() });
            }
        }
        finite("lag", self.lag)?;
        if !(0.0..=60.0).contains(&self.lag) {
            return Err(CoreError::OutOfRange { field: "lag".into(), value: self.lag, expected: "in [0, 60] s".into() });
        }
        finite("static_share", self.static_share)?;
        if !(0.0..=1.0).contains(&self.static_share) {
            return Err(CoreError::OutOfRange { field: "static_share".into(), value: self.static_share, expected: "in [0, 1]".into() });
        }
        finite("max_see_through", self.max_see_through)?;
        if !(finite("blind_after", self.blind_after)? >= 0.0) {
            return Err(CoreError::OutOfRange { field: "blind_after".into(), value: self.blind_after, expected: ">= 0".into() });
        }
        if !(0.0..=1.0).contains(&self.max_see_through) || self.max_see_through == 0.0 {
            return Err(CoreError::OutOfRange { field: "max_see_through".into(), value: self.max_see_through, expected: "in (0, 1]".into() });
        }
        finite("min_fill", self.min_fill)?;
        if !(0.0..=1.0).contains(&self.min_fill) {
            return Err(CoreError::OutOfRange { field: "min_fill".into(), value: self.min_fill, expected: "in [0, 1]".into() });
        }
        if self.flicker_blocks == 0 {
            return Err(CoreError::OutOfRange { field: "flicker_blocks".into(), value: 0.0, expected: ">= 1".into() });
        }
        if self.min_run == 0 {
            return Err(CoreError::OutOfRange { field: "min_run".into(), value: 0.0, expected: ">= 1".into() });
        }
        finite("feature_threshold", self.feature_threshold)?;
        if self.feature_threshold < 0.0 {
            return Err(CoreError::OutOfRange { field: "feature_threshold".into(), value: self.feature_threshold, expected: ">= 0".into() });
        }
        if self.min_points == 0 || self.min_points > self.max_points {
            return Err(CoreError::OutOfRange {
                field: "min_points".into(),
                value: self.min_points as f64,
                expected: format!("in [1, max_points = {}]", self.max_points),
            });
        }
        if self.min_object_points == 0 {
            return Err(CoreError::OutOfRange { field: "min_object_points".into(), value: 0.0, expected: ">= 1".into() });
        }
        if self.comparison_ages.is_empty() {
            return Err(CoreError::OutOfRange { field: "comparison_ages".into(), value: 0.0, expected: "at least one age".into() });
        }
        for (i, &a) in self.comparison_ages.iter().enumerate() {
            positive(&format!("comparison_ages[{i}]"), a, self.max_comparison_age)?;
        }
        self.tracking.validate()
    }
}

/// One scan handed to the detector.
#[derive(Debug, Clone, Copy)]
pub struct ScanInput<'a> {
    /// Index of the scan in its log.
    pub index: usize,
    /// Time in seconds.
    pub stamp: f64,
    /// Range of each beam as recorded.
    pub ranges: &'a [f64],
    /// Beam angles in the laser frame, uniformly spaced.
    pub angles: &'a [f64],
    /// Valid range interval.
    pub limits: RangeLimits,
}

/// A detected dynamic object.
#[derive(Debug, Clone, PartialEq)]
pub struct DynamicObject {
    /// Index of the scan whose points make up the object.
    pub scan_index: usize,
    /// Its stamp.
    pub stamp: f64,
    /// The object's points in the global frame.
    pub points: Vec<Point2<f64>>,
    /// Indices into its scan's ranges of the beams whose returns lie in `bbox`, and (default
    /// mode, objects of the free-space test) those of the scan's segments of at most
    /// `max_object_extent` that reach into it: the returns a map must not mark occupied (the
    /// object's own and the rest of its body). A continued track's object is a whole segment.
    pub beams: Vec<usize>,
    /// Their x/y bounds.
    pub bbox: Aabb,
    /// ((xmin+xmax)/2, (ymin+ymax)/2).
    pub center: Point2<f64>,
    /// The track it belongs to.
    pub track: Option<u64>,
    /// Whether that track is confirmed.
    pub confirmed: bool,
    /// The track's velocity (m/s), once it is known ([`crate::detect::tracking::Track::velocity_known`]).
    pub velocity: Option<Vector2<f64>>,
}

/// A scan kept for comparison.
#[derive(Debug, Clone)]
struct Frame {
    stamp: f64,
    points: Vec<Point2<f64>>,
    /// Beam index of each point.
    beams: Vec<usize>,
    segments: Vec<Descriptor>,
    /// Indices into `points` of each segment, as `segments`.
    members: Vec<Vec<usize>>,
    image: RangeImage,
}

impl Frame {
    /// The beams whose returns lie in `bbox`, in beam order.
    fn beams_in(&self, bbox: &Aabb) -> Vec<usize> {
        self.points.iter().zip(&self.beams).filter(|(p, _)| bbox.contains(p)).map(|(_, &beam)| beam).collect()
    }

    /// As [`Frame::beams_in`], with the beams of every segment of the scan that has a return in
    /// `bbox` and spans at most `max_extent` (m, its box's diagonal): the rest of the body. A
    /// body moving along its own outline (a cart's side as it drives past) shows free space
    /// only at its ends, and a map that kept the rest would grow a wall along its way. A
    /// longer segment is a wall the object stands by, and stays.
    fn body_beams(&self, bbox: &Aabb, max_extent: f64) -> Vec<usize> {
        let mut beams = self.beams_in(bbox);
        for (members, d) in self.members.iter().zip(&self.segments) {
            if d.bbox.diagonal() <= max_extent && members.iter().any(|&k| bbox.contains(&self.points[k])) {
                beams.extend(members.iter().map(|&k| self.beams[k]));
            }
        }
        beams.sort_unstable();
        beams.dedup();
        beams
    }
}

/// An object found in a scan: its box and points, before beams and tracking.
type Found = (Aabb, Vec<Point2<f64>>);

/// A candidate object of a scan waiting to be decided and tracked.
#[derive(Debug, Clone)]
struct Candidate {
    bbox: Aabb,
    points: Vec<Point2<f64>>,
    beams: Vec<usize>,
}

/// The candidate objects of a scan waiting for the scans after it (see [`DetectorConfig::lag`]).
#[derive(Debug, Clone)]
struct Pending {
    index: usize,
    stamp: f64,
    found: Vec<Candidate>,
}

/// Depth (m) of a body behind its near face: a return this much short of a point, along the
/// point's beam, still holds the point's place (the lag's test of what stays).
const HELD_DEPTH: f64 = 0.3;

/// Most returns of a scan that [`Detector::pose_breaks`]'s test asks the scan before about.
const SEE_THROUGH_SAMPLES: usize = 256;

/// The streaming detector: call [`Detector::update`] with each scan in order.
#[derive(Debug, Clone)]
pub struct Detector {
    config: DetectorConfig,
    history: VecDeque<Frame>,
    tracker: Tracker,
    last_stamp: Option<f64>,
    directions: BeamDirections,
    moving_beams: Vec<usize>,
    pending: VecDeque<Pending>,
    pose_breaks: usize,
    /// The beams that have never returned: the free-space test does not ask them.
    blind: BlindBeams,
}

impl Detector {
    /// A detector with a validated configuration.
    pub fn new(config: DetectorConfig) -> Result<Self> {
        config.validate()?;
        let tracker = Tracker::new(config.tracking.clone())?;
        let blind = BlindBeams::new(config.blind_after);
        Ok(Self { config, history: VecDeque::new(), tracker, last_stamp: None, directions: BeamDirections::default(), moving_beams: Vec::new(), pending: VecDeque::new(), pose_breaks: 0, blind })
    }

    /// The configuration.
    pub fn config(&self) -> &DetectorConfig {
        &self.config
    }

    /// Beams of the last scan whose returns lie where earlier scans' returns from beyond showed
    /// free space: the evidence of motion before any clustering (default mode; empty in literal
    /// mode). A map should not mark these occupied even when they were too sparse to make an
    /// object. Returns that only beams without a return showed free are left out (they count
    /// only as part of an object).
    pub fn moving_beams(&self) -> &[usize] {
        &self.moving_beams
    }

    /// The tracker (tracks, predictions).
    pub fn tracker(&self) -> &Tracker {
        &self.tracker
    }

    /// How many scans so far disagreed with the scan before them on the pose (see
    /// [`DetectorConfig::max_see_through`]).
    pub fn pose_breaks(&self) -> usize {
        self.pose_breaks
    }

    /// How many beams are blind now: they have returned in none of the scans so far, which
    /// span [`DetectorConfig::blind_after`] or more (default mode: the free-space test does not
    /// ask them; see [`crate::detect::blind`]). On the moving-robot bag 135 of 768: two sectors
    /// the wheelchair's body blocks, read as "no return" in every scan.
    pub fn blind_beams(&self) -> usize {
        self.blind.count()
    }

    /// Detects the dynamic objects of `scan` taken from laser `pose`. Scans must come in time
    /// order. A scan without a valid return yields no object and is not kept for comparison.
    /// With [`DetectorConfig::lag`] the objects returned are those of the scans `lag` seconds
    /// back (each carries its own scan's index and stamp).
    pub fn update(&mut self, scan: &ScanInput<'_>, pose: Pose2) -> Result<Vec<DynamicObject>> {
        let stamp = finite("stamp", scan.stamp)?;
        // What the tracker would refuse is refused now: with a lag it sees the scan only later.
        crate::detect::tracking::range("stamp", stamp, -crate::detect::tracking::MAX_STAMP, crate::detect::tracking::MAX_STAMP)?;
        if let Some(last) = self.last_stamp {
            if stamp < last {
                return Err(CoreError::TimeWentBack { previous: last, stamp, index: scan.index });
            }
        }
        let (start, step) = uniform_angles(scan.angles)?;
        self.directions.update(scan.angles);
        let sp = self.directions.to_global(scan.ranges, pose, scan.limits)?;
        // Before any query: a beam's first return makes its earlier "no return" open space.
        self.blind.observe(scan.ranges, scan.limits, stamp);
        if sp.points.is_empty() {
            // Still advance the tracker so that tracks age.
            self.last_stamp = Some(stamp);
            self.moving_beams.clear();
            return self.decided(Pending { index: scan.index, stamp, found: Vec::new() });
        }
        let segments = self.segments(&sp.points);
        let image = RangeImage::new(pose, scan.ranges.to_vec(), start, step, scan.limits, self.config.no_return_is_free);
        let frame = Frame {
            stamp,
            points: sp.points,
            beams: sp.beams,
            segments: segments.iter().map(|(_, d)| d.clone()).collect(),
            members: segments.into_iter().map(|(idx, _)| idx).collect(),
            image,
        };
        if self.config.mode == Mode::Default && self.breaks_pose(&frame) {
            self.pose_breaks += 1;
            // The objects waiting for later scans are decided by the scans before the break.
            let out = self.release(f64::INFINITY)?;
            self.history.clear();
            self.tracker.forget_tracks();
            self.remember(frame);
            self.last_stamp = Some(stamp);
            self.moving_beams.clear();
            return Ok(out);
        }
        let (found, moving_beams) = match self.config.mode {
            Mode::Literal => (self.literal(&frame), Vec::new()),
            Mode::Default => self.improved(&frame),
        };
        let found = found
            .into_iter()
            .map(|(bbox, points)| {
                let beams = match self.config.mode {
                    Mode::Literal => frame.beams_in(&bbox),
                    Mode::Default => frame.body_beams(&bbox, self.config.max_object_extent),
                };
                Candidate { beams, bbox, points }
            })
            .collect();
        // Kept before the queue is released: the newest scan is among those that decide.
        self.remember(frame);
        self.last_stamp = Some(stamp);
        self.moving_beams = moving_beams;
        self.decided(Pending { index: scan.index, stamp, found })
    }

    /// The objects still waiting for later scans (see [`DetectorConfig::lag`]), decided with
    /// the scans there are; call it after the last scan. Empty when `lag` is 0.
    pub fn finish(&mut self) -> Result<Vec<DynamicObject>> {
        self.release(f64::INFINITY)
    }

    /// Queues a scan's candidates and reports those whose lag has run out (all at once when
    /// `lag` is 0, or in literal mode).
    fn decided(&mut self, pending: Pending) -> Result<Vec<DynamicObject>> {
        let now = pending.stamp;
        if self.config.mode == Mode::Literal || self.config.lag <= 0.0 {
            return self.report(pending);
        }
        self.pending.push_back(pending);
        self.release(now - self.config.lag)
    }

    /// Reports the queued scans up to `until` (s), without the objects whose place stayed.
    fn release(&mut self, until: f64) -> Result<Vec<DynamicObject>> {
        let mut out = Vec::new();
        while self.pending.front().is_some_and(|p| p.stamp <= until) {
            let Some(mut p) = self.pending.pop_front() else { break };
            let found = std::mem::take(&mut p.found);
            p.found = found.into_iter().filter(|c| !self.stayed(&c.points, p.stamp)).collect();
            out.extend(self.report(p)?);
        }
        Ok(out)
    }

    /// Whether the scans within `lag` after `stamp` kept hitting the place of `points` (half or
    /// more of those they saw occupied) for at least half the lag. A walker holds a place while
    /// its body covers it (0.3 m at 0.2 m/s: 1.5 s, half the default lag); a surface holds it
    /// for good. Near the end of a log, with less than that left, the object is reported.
    fn stayed(&self, points: &[Point2<f64>], stamp: f64) -> bool {
        let (mut held, mut previous) = (0.0f64, stamp);
        for f in self.history.iter().filter(|f| f.stamp > stamp && f.stamp <= stamp + self.config.lag) {
            // Each scan stands for the time since the one before it.
            let period = f.stamp - std::mem::replace(&mut previous, f.stamp);
            if self.holds(f, points) == Some(true) {
                held += period;
                // Periods are never negative, so the sum only grows: decided.
                if 2.0 * held >= self.config.lag {
                    return true;
                }
            }
        }
        2.0 * held >= self.config.lag
    }

    /// Whether scan `f` saw the place of `points` held: half or more of the points it saw
    /// (free or occupied) occupied, within the margins of the flicker test (a wall just behind a
    /// walker is not the walker), or hidden by a return at most [`HELD_DEPTH`] short of them
    /// (the near face of what stands there: a body or a piece of furniture is seen by other
    /// parts of it as the view moves). None when it saw none of them.
    fn holds(&self, f: &Frame, points: &[Point2<f64>]) -> Option<bool> {
        let origin = f.image.pose().position();
        let (mut seen, mut occupied) = (0usize, 0usize);
        for (k, p) in points.iter().enumerate() {
            let margins = self.margins((p - origin).norm(), 0.5 * self.config.noise_sigmas, self.config.flicker_margin);
            match f.image.evidence_seen(p, margins, &self.blind) {
                Evidence::Occupied => {
                    seen += 1;
                    occupied += 1;
                }
                Evidence::Free | Evidence::Open => seen += 1,
                Evidence::Occluded => {
                    // The near face of what stands there: a return within HELD_DEPTH short of
                    // the point along its beam.
                    let rho = (p - origin).norm();
                    if rho > HELD_DEPTH {
                        let half = 0.5 * HELD_DEPTH;
                        let nearer = origin + (p - origin) * ((rho - half) / rho);
                        let face = Margins { free: margins.free.max(half), occupied: half, angle: margins.angle };
                        if f.image.evidence_seen(&nearer, face, &self.blind) == Evidence::Occupied {
                            seen += 1;
                            occupied += 1;
                        }
                    }
                }
                _ => {}
            }
            // Decided once the points left cannot tip the half either way: all of them seen
            // free, or all seen occupied.
            let left = points.len() - k - 1;
            if occupied > 0 && 2 * occupied >= seen + left {
                return Some(true);
            }
            if 2 * (occupied + left) < seen {
                return Some(false);
            }
        }
        (seen > 0).then_some(2 * occupied >= seen)
    }

    /// The segments of the scan at `p.stamp` that continue walking tracks (see
    /// [`DetectorConfig::continue_gate`]), apart from the objects found in it.
    fn continued(&self, p: &Pending) -> Vec<Candidate> {
        let c = &self.config;
        if c.mode != Mode::Default || c.continue_gate <= 0.0 {
            return Vec::new();
        }
        let Some(frame) = self.history.iter().rev().find(|f| f.stamp == p.stamp) else { return Vec::new() };
        let horizon = self.tracker.last_stamp().map_or(0.0, |t| p.stamp - t);
        let overlaps = |a: &Aabb, b: &Aabb| a.min.x <= b.max.x && b.min.x <= a.max.x && a.min.y <= b.max.y && b.min.y <= a.max.y;
        let mut free: Vec<usize> = (0..frame.segments.len())
            .filter(|&k| {
                let (idx, d) = (&frame.members[k], &frame.segments[k]);
                idx.len() >= c.min_object_points
                    && d.bbox.diagonal() <= c.continue_extent
                    && !p.found.iter().any(|f| overlaps(&f.bbox, &d.bbox))
                    && !continues_surface(frame, idx.iter().copied())
            })
            .collect();
        let mut out = Vec::new();
        // A track that has not travelled beyond the gate may be a fragment jittering within it.
        let walking = |t: &&crate::detect::tracking::Track| t.velocity_known() && t.speed() >= c.continue_speed && t.travel() > c.continue_gate;
        for t in self.tracker.tracks().iter().filter(walking) {
            let predicted = t.predicted_position(horizon);
            // Tracks the scan's own objects will update need nothing more.
            if p.found.iter().any(|f| (f.bbox.center() - predicted).norm() <= c.continue_gate) {
                continue;
            }
            let nearest = free
                .iter()
                .enumerate()
                .map(|(j, &k)| (j, (frame.segments[k].bbox.center() - predicted).norm()))
                .filter(|&(_, d)| d <= c.continue_gate)
                .min_by(|a, b| a.1.total_cmp(&b.1));
            if let Some((j, _)) = nearest {
                let k = free.swap_remove(j);
                let bbox = frame.segments[k].bbox;
                out.push(Candidate { bbox, points: frame.members[k].iter().map(|&i| frame.points[i]).collect(), beams: frame.beams_in(&bbox) });
            }
        }
        out
    }

    /// Whether the kept scans older than `self_clearance` before `stamp` saw the place of
    /// `points` occupied (half or more of the points they saw, within the flicker margins) in
    /// more than `static_share` of those that saw it: structure, such as the wall a track slides
    /// along, not the place a walker came to (its own earlier steps are younger).
    fn held_before(&self, points: &[Point2<f64>], stamp: f64) -> bool {
        let (mut held, mut saw) = (0usize, 0usize);
        for f in self.history.iter().filter(|f| f.stamp <= stamp - self.config.self_clearance) {
            if let Some(holds) = self.holds(f, points) {
                saw += 1;
                held += usize::from(holds);
            }
        }
        held as f64 > self.config.static_share * saw as f64
    }

    /// Tracks a decided scan's objects and reports them.
    fn report(&mut self, mut p: Pending) -> Result<Vec<DynamicObject>> {
        // With a lag, it judges these as it judged the scan's own objects.
        let lagged = self.config.lag > 0.0;
        let kept: Vec<Candidate> = self
            .continued(&p)
            .into_iter()
            .filter(|c| !(lagged && self.stayed(&c.points, p.stamp)) && !self.held_before(&c.points, p.stamp))
            .collect();
        p.found.extend(kept);
        let centers: Vec<Point2<f64>> = p.found.iter().map(|c| c.bbox.center()).collect();
        // The tracker is the last step that can refuse the scan; nothing changed before it.
        let ids = self.tracker.update(p.stamp, &centers)?;
        let travelled = |t: &crate::detect::tracking::Track| {
            self.config.mode == Mode::Literal || self.config.min_travel <= 0.0 || (t.confirmed() && t.travel() >= self.config.min_travel)
        };
        Ok(p.found
            .into_iter()
            .zip(ids)
            .filter(|(_, id)| self.tracker.tracks().iter().find(|t| t.id() == *id).is_some_and(travelled))
            .map(|(Candidate { bbox, points, beams }, id)| {
                let track = self.tracker.tracks().iter().find(|t| t.id() == id);
                DynamicObject {
                    scan_index: p.index,
                    stamp: p.stamp,
                    center: bbox.center(),
                    bbox,
                    points,
                    beams,
                    track: Some(id.0),
                    confirmed: track.is_some_and(|t| t.confirmed()),
                    velocity: track.filter(|t| t.velocity_known()).map(|t| t.velocity()),
                }
            })
            .collect())
    }

    /// Segments of a scan with their descriptors.
    fn segments(&self, points: &[Point2<f64>]) -> Vec<(Vec<usize>, Descriptor)> {
        let params = ClusterParams {
            tolerance: self.config.cluster_tolerance,
            min_points: self.config.min_points,
            max_points: self.config.max_points,
        };
        cluster::euclidean(points, params)
            .into_iter()
            .filter_map(|idx| {
                let pts: Vec<Point2<f64>> = idx.iter().map(|&i| points[i]).collect();
                Descriptor::of(&pts).map(|d| (idx, d))
            })
            .collect()
    }

    /// Whether more than [`DetectorConfig::max_see_through`] of the returns of `b` that the
    /// scan before it saw (free or occupied) lie where that scan's beams passed beyond them.
    fn breaks_pose(&self, b: &Frame) -> bool {
        if self.config.max_see_through >= 1.0 {
            return false;
        }
        let Some(a) = self.history.back() else { return false };
        let origin = a.image.pose().position();
        let (mut seen, mut through) = (0usize, 0usize);
        // A share, not a per-point decision: a few hundred returns spread over the scan measure
        // it to a few per cent, at a fraction of the cost of asking every return.
        let stride = b.points.len().div_ceil(SEE_THROUGH_SAMPLES).max(1);
        for p in b.points.iter().step_by(stride) {
            match a.image.evidence_seen(p, self.margins((p - origin).norm(), 0.5 * self.config.noise_sigmas, self.config.flicker_margin), &self.blind) {
                Evidence::Free => {
                    seen += 1;
                    through += 1;
                }
                Evidence::Occupied => seen += 1,
                _ => {}
            }
        }
        through as f64 > self.config.max_see_through * seen as f64
    }

    fn remember(&mut self, frame: Frame) {
        let keep = match self.config.mode {
            Mode::Literal => 2,
            Mode::Default => usize::MAX,
        };
        // The lag's scans decide the oldest pending objects, so they are kept as long.
        let oldest = frame.stamp - self.config.max_comparison_age.max(self.config.flicker_window).max(self.config.lag);
        self.history.push_back(frame);
        while self.history.len() > keep || self.history.front().is_some_and(|f| f.stamp < oldest && self.history.len() > 1) {
            self.history.pop_front();
        }
    }

    /// Margins of the free-space test at range `rho` (m) from the noise model: a beam passed a
    /// point when it ended `noise_sigmas` standard deviations beyond it (at least
    /// `free_margin`); it hit the point when it ended within `occupied_sigmas` of them (at least
    /// `occupied_floor`); and the bearings asked reach as far round as the pose's heading and
    /// lateral error move the point.
    fn margins(&self, rho: f64, occupied_sigmas: f64, occupied_floor: f64) -> Margins {
        let c = &self.config;
        let range_std = (c.range_noise.powi(2) + (c.range_noise_per_m * rho).powi(2) + c.pose_noise_xy.powi(2)).sqrt();
        let angle_std = (c.pose_noise_theta.powi(2) + (c.pose_noise_xy / rho.max(0.1)).powi(2)).sqrt();
        let free = (c.noise_sigmas * range_std).max(c.free_margin);
        let occupied = (occupied_sigmas * range_std).max(occupied_floor).min(free);
        Margins { free, occupied, angle: c.noise_sigmas * angle_std }
    }

    /// Whether the history says the place `p` was reached by a mover: newest first, at least
    /// `min_free_scans` scans saw it free; after the first of them it was seen occupied in
    /// fewer than `flicker_blocks` separate runs of scans (more runs mean a place that comes and
    /// goes: glass, flicker; one earlier run is another person who walked the same line); and
    /// of the kept scans older than the newest comparison age that saw it, at most
    /// `static_share` saw it occupied (a wall that noise or a pose error shows free now and then).
    /// Returns None when it was not, else whether beams that returned from beyond the place
    /// (not only beams that returned nothing) showed it free in `min_free_scans` scans.
    fn reached(&self, p: &Point2<f64>, now: f64, rho: f64) -> Option<bool> {
        // Tighter than the free margin, so that a wall just behind a person is not the person.
        let margins = self.margins(rho, 0.5 * self.config.noise_sigmas, self.config.flicker_margin);
        let recent = 0.5 * self.config.comparison_ages.iter().copied().fold(f64::INFINITY, f64::min);
        // Where a walker's own earlier steps no longer lie.
        let long_ago = self.config.self_clearance;
        let mut occupied_long_ago = 0usize;
        let mut free = 0usize;
        let mut open = 0usize;
        let mut occupied = 0usize;
        let mut in_block = false;
        let mut blocks = 0;
        for f in self.history.iter().rev() {
            let older = now - f.stamp >= recent;
            match f.image.evidence_seen(p, margins, &self.blind) {
                Evidence::Free => {
                    free += 1;
                    in_block = false;
                }
                Evidence::Open => {
                    open += 1;
                    in_block = false;
                }
                Evidence::Occupied => {
                    if older {
                        occupied += 1;
                    }
                    if now - f.stamp >= long_ago {
                        occupied_long_ago += 1;
                    }
                    if free + open > 0 && !in_block {
                        in_block = true;
                        blocks += 1;
                        if blocks >= self.config.flicker_blocks {
                            return None;
                        }
                    }
                }
                _ => {}
            }
        }
        let seen_free = free + open;
        if seen_free < self.config.min_free_scans {
            return None;
        }
        let passed = free >= self.config.min_free_scans;
        // Only beams that returned nothing showed the place free: it must not have returned in
        // the kept scans older than every comparison (a walker's own earlier steps are younger),
        // or it is a surface that returns now and then (dark, shiny, glass, grazed).
        if !passed && occupied_long_ago > 0 {
            return None;
        }
        ((occupied as f64) <= self.config.static_share * (seen_free + occupied) as f64).then_some(passed)
    }

    /// The paper's Algorithm 1 with C, A = the two scans before B.
    fn literal(&self, b: &Frame) -> Vec<Found> {
        let n = self.history.len();
        if n < 2 {
            return Vec::new();
        }
        let (c, a) = (&self.history[n - 2], &self.history[n - 1]);
        let params = MatchParams { feature_threshold: self.config.feature_threshold, spatial_gate: None, max_size_difference: None };
        let matches = match_segments(&a.segments, &b.segments, params);
        let c_index = BoxIndex::new(&c.points);
        b.members
            .iter()
            .zip(&b.segments)
            .zip(matches)
            .filter(|(_, m)| m.is_none())
            .filter(|((_, d), _)| !c_index.any_in(&d.bbox))
            .map(|((idx, d), _)| (d.bbox, idx.iter().map(|&i| b.points[i]).collect()))
            .collect()
    }

    /// Comparison scans, oldest first: for each target age, the kept scan nearest to it.
    fn comparisons(&self, now: f64) -> Vec<&Frame> {
        let mut picked: Vec<usize> = Vec::new();
        for &target in &self.config.comparison_ages {
            let best = self
                .history
                .iter()
                .enumerate()
                .filter(|(_, f)| {
                    let age = now - f.stamp;
                    age >= 0.5 * target && age <= self.config.max_comparison_age
                })
                .min_by(|(_, f), (_, g)| ((now - f.stamp) - target).abs().total_cmp(&((now - g.stamp) - target).abs()));
            if let Some((i, _)) = best {
                if !picked.contains(&i) {
                    picked.push(i);
                }
            }
        }
        picked.sort_unstable();
        picked.into_iter().map(|i| &self.history[i]).collect()
    }

    /// The improved method (see the module docs).
    fn improved(&self, b: &Frame) -> (Vec<Found>, Vec<usize>) {
        let comparisons = self.comparisons(b.stamp);
        if comparisons.is_empty() {
            return (Vec::new(), Vec::new());
        }
        let origin = b.image.pose().position();
        // Per point: None (no evidence of motion), Some(true) (beams that returned from beyond
        // it passed it), Some(false) (only beams that returned nothing did).
        let strength: Vec<Option<bool>> = b
            .points
            .iter()
            .map(|p| {
                let rho = (p - origin).norm();
                let margins = self.margins(rho, self.config.noise_sigmas, self.config.free_margin);
                // Oldest first: motion is free space that became occupied, never the reverse.
                let (mut seen_free, mut seen_passed) = (false, false);
                for c in &comparisons {
                    match c.image.evidence_seen(p, margins, &self.blind) {
                        Evidence::Free => (seen_free, seen_passed) = (true, true),
                        Evidence::Open => seen_free = true,
                        Evidence::Occupied if !seen_free => return None,
                        _ => {}
                    }
                }
                if !seen_free {
                    return None;
                }
                self.reached(p, b.stamp, rho).map(|passed| passed && seen_passed)
            })
            .collect();
        let evidence: Vec<bool> = strength.iter().map(Option::is_some).collect();
        // Only returns that beams from beyond showed in free space: the weaker evidence of beams
        // that returned nothing leaves a map's walls alone unless the return makes an object.
        let moving_beams: Vec<usize> = strength.iter().zip(&b.beams).filter(|(&e, _)| e == Some(true)).map(|(_, &beam)| beam).collect();
        let moving_idx = self.in_runs(b, &evidence);
        let moving: Vec<Point2<f64>> = moving_idx.iter().map(|&k| b.points[k]).collect();
        let beams = b.image.beams();
        let params = ClusterParams { tolerance: self.config.object_tolerance, min_points: self.config.min_object_points, max_points: self.config.max_points };
        let newest = comparisons[comparisons.len() - 1];
        let gate = MatchParams {
            feature_threshold: self.config.feature_threshold,
            spatial_gate: Some(self.config.match_gate),
            max_size_difference: Some(0.3),
        };
        let objects = cluster::euclidean(&moving, params)
            .into_iter()
            .filter_map(|idx| {
                let pts: Vec<Point2<f64>> = idx.iter().map(|&i| moving[i]).collect();
                let d = Descriptor::of(&pts)?;
                if d.bbox.diagonal() > self.config.max_object_extent {
                    return None;
                }
                let fill = beam_fill(idx.iter().map(|&i| b.beams[moving_idx[i]]), beams);
                if fill < self.config.min_fill {
                    return None;
                }
                let weak = idx.iter().all(|&i| strength[moving_idx[i]] == Some(false));
                if weak && continues_surface(b, idx.iter().map(|&i| moving_idx[i])) {
                    // A surface that grew where beams used to return nothing: a wall end seen
                    // anew at a less grazing angle, a dark surface in better light. A person
                    // against open space stands apart from everything beside it.
                    return None;
                }
                let stayed = match_segments(&newest.segments, std::slice::from_ref(&d), gate)[0].is_some();
                (!stayed).then_some((d.bbox, pts))
            })
            .collect();
        (objects, moving_beams)
    }
}

impl Detector {
    /// The flagged points of `b` that lie in runs of at least `min_run` neighbouring beams,
    /// each near the last (a gap of 0.2 m plus three beam spacings at that range).
    fn in_runs(&self, b: &Frame, flagged: &[bool]) -> Vec<usize> {
        let step = b.image.step();
        let mut out = Vec::new();
        let mut run: Vec<usize> = Vec::new();
        let flush = |run: &mut Vec<usize>, out: &mut Vec<usize>| {
            if run.len() >= self.config.min_run {
                out.extend_from_slice(run);
            }
            run.clear();
        };
        for (k, &moving) in flagged.iter().enumerate() {
            if !moving {
                flush(&mut run, &mut out);
                continue;
            }
            if let Some(&last) = run.last() {
                let range = (b.points[k] - b.image.pose().position()).norm();
                let gap = 0.2 + 3.0 * range * step;
                let adjacent = b.beams[k] == b.beams[last] + 1;
                if !adjacent || (b.points[k] - b.points[last]).norm() > gap {
                    flush(&mut run, &mut out);
                }
            }
            run.push(k);
        }
        flush(&mut run, &mut out);
        out
    }
}

/// Share of the beams across an object's angular span that returned from it. A person's legs fill
/// most of their span; returns scattered over a pane of glass fill little of theirs.
fn beam_fill(object_beams: impl Iterator<Item = usize>, total: usize) -> f64 {
    let mut beams: Vec<usize> = object_beams.collect();
    if beams.is_empty() || total == 0 {
        return 0.0;
    }
    beams.sort_unstable();
    beams.dedup();
    // The span is the circle less its largest gap, so that an object across the seam between
    // the last and the first beam of a full turn is measured right.
    let mut largest_gap = total - beams[beams.len() - 1] + beams[0];
    for w in beams.windows(2) {
        largest_gap = largest_gap.max(w[1] - w[0]);
    }
    let span = total - largest_gap + 1;
    beams.len() as f64 / span.max(beams.len()) as f64
}

/// Whether the points `members` of scan `b` (indices into its points) continue a surface: the
/// beam just before their first beam or just after their last returned from within the gap that
/// joins neighbouring returns of one surface (0.2 m plus three beam spacings at that range).
fn continues_surface(b: &Frame, members: impl Iterator<Item = usize>) -> bool {
    let mut beams: Vec<(usize, f64)> = members.map(|k| (b.beams[k], (b.points[k] - b.image.pose().position()).norm())).collect();
    if beams.is_empty() {
        return false;
    }
    beams.sort_unstable_by_key(|&(beam, _)| beam);
    let step = b.image.step();
    let n = b.image.beams();
    let joined = |end: (usize, f64), beside: Option<usize>| {
        beside.and_then(|k| b.image.range(k)).is_some_and(|r| (r - end.1).abs() <= 0.2 + 3.0 * end.1 * step)
    };
    let first = beams[0];
    let last = beams[beams.len() - 1];
    joined(first, first.0.checked_sub(1)) || joined(last, (last.0 + 1 < n).then_some(last.0 + 1))
}

/// Start and step of uniformly spaced beam angles.
fn uniform_angles(angles: &[f64]) -> Result<(f64, f64)> {
    let n = angles.len();
    if n == 0 {
        return Ok((0.0, 1.0));
    }
    let start = finite("angles[0]", angles[0])?;
    if n == 1 {
        return Ok((start, 1.0));
    }
    let step = (angles[n - 1] - start) / (n - 1) as f64;
    if !step.is_finite() || step <= 0.0 {
        return Err(CoreError::OutOfRange { field: "angles".into(), value: step, expected: "increasing beam angles".into() });
    }
    for (i, &a) in angles.iter().enumerate() {
        if (a - (start + step * i as f64)).abs() > 1e-6 + 1e-3 * step {
            return Err(CoreError::OutOfRange { field: format!("angles[{i}]"), value: a, expected: format!("uniform spacing {step} from {start}") });
        }
    }
    Ok((start, step))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::{scenarios, Simulator};
    use proptest::prelude::*;

    const LIMITS: RangeLimits = RangeLimits { min: 0.05, max: 30.0 };

    /// Runs a built-in scenario through a detector; returns per scan the objects and the truth.
    fn run(name: &str, seed: u64, mode: Mode) -> Vec<(Vec<DynamicObject>, crate::sim::SimScan)> {
        let mut sim = Simulator::new(scenarios::get(name).expect("built-in"), seed).expect("sim");
        let angles = sim.angles().to_vec();
        let limits = RangeLimits { min: sim.lidar().range_min, max: sim.lidar().range_max };
        let mut detector = Detector::new(DetectorConfig { mode, ..DetectorConfig::default() }).expect("config");
        let (mut scans, mut objects) = (Vec::new(), Vec::new());
        while let Some(scan) = sim.next_scan() {
            let input = ScanInput { index: scan.index, stamp: scan.stamp, ranges: &scan.ranges, angles: &angles, limits };
            objects.extend(detector.update(&input, scan.pose).expect("valid scan"));
            scans.push(scan);
        }
        objects.extend(detector.finish().expect("finish"));
        // With a lag, objects come after their scan: pair them by the scan they were seen in.
        scans
            .into_iter()
            .map(|scan| (objects.iter().filter(|o| o.scan_index == scan.index).cloned().collect(), scan))
            .collect()
    }

    /// Share of the sightings of moving, well-seen movers (from scan 2) that have an object
    /// within 0.5 m, and the number of objects far from every mover.
    fn recall_and_false(results: &[(Vec<DynamicObject>, crate::sim::SimScan)]) -> (f64, usize) {
        let (mut seen, mut found, mut false_objects) = (0, 0, 0);
        for (objects, scan) in results.iter().skip(2) {
            for m in scan.movers.iter().filter(|m| m.velocity.norm() > 0.2 && m.hits >= 5) {
                seen += 1;
                let c = m.hit_centroid.expect("hits");
                if objects.iter().any(|o| (o.center - c).norm() < 0.5) {
                    found += 1;
                }
            }
            false_objects += objects
                .iter()
                .filter(|o| !scan.movers.iter().any(|m| (o.center - m.pose.position()).norm() < 0.6))
                .count();
        }
        (found as f64 / seen.max(1) as f64, false_objects)
    }

    #[test]
    fn a_person_walking_by_a_wall_is_cut_out_of_it() {
        let (recall, false_objects) = recall_and_false(&run("wall-walker", 1, Mode::Default));
        assert!(recall > 0.9, "recall {recall}");
        assert_eq!(false_objects, 0);
        // The paper's method merges the person into the wall's segment.
        let (literal, _) = recall_and_false(&run("wall-walker", 1, Mode::Literal));
        assert!(literal < 0.5, "literal recall {literal}");
    }

    /// A cart's long side driving along itself past a still sensor, a wall far behind it: the
    /// free-space test sees motion only at its leading end (the rest of the side covers places
    /// the side covered a scan before), but the object's beams are the whole side's, so that a
    /// map does not grow a wall along the cart's way.
    #[test]
    fn a_body_moving_along_its_own_outline_gives_all_its_beams() {
        let n = 720;
        let angles: Vec<f64> = (0..n).map(|i| i as f64 * std::f64::consts::TAU / n as f64).collect();
        let mut detector = Detector::new(DetectorConfig { lag: 0.0, ..DetectorConfig::default() }).expect("config");
        let (mut side_beams, mut object_beams, mut leading_only) = (0usize, 0usize, 0usize);
        for k in 0..40 {
            // 1.2 m of side at y = 2.5 driving +x at 0.5 m/s, scans 0.1 s apart; a wall at y = 6.
            let x0 = -1.5 + 0.05 * k as f64;
            let (mut ranges, mut on_side) = (vec![f64::INFINITY; n], Vec::new());
            for (i, &a) in angles.iter().enumerate() {
                if a.sin() <= 0.05 {
                    continue;
                }
                let x_side = 2.5 / a.tan();
                if (x0..=x0 + 1.2).contains(&x_side) {
                    ranges[i] = 2.5 / a.sin();
                    on_side.push(i);
                } else {
                    ranges[i] = 6.0 / a.sin();
                }
            }
            let input = ScanInput { index: k, stamp: 0.1 * k as f64, ranges: &ranges, angles: &angles, limits: LIMITS };
            let objects = detector.update(&input, Pose2::default()).expect("valid scan");
            if k >= 10 {
                let on_cart: Vec<&DynamicObject> = objects.iter().filter(|o| (o.center.y - 2.5).abs() < 0.3).collect();
                assert!(!on_cart.is_empty(), "scan {k}: the cart is found");
                side_beams += on_side.len();
                object_beams += on_side.iter().filter(|b| on_cart.iter().any(|o| o.beams.contains(b))).count();
                leading_only += on_cart.iter().map(|o| o.points.len()).sum::<usize>();
            }
        }
        assert!(leading_only < side_beams / 2, "the free-space test sees the leading end: {leading_only} of {side_beams}");
        assert!(object_beams as f64 >= 0.95 * side_beams as f64, "{object_beams} of the side's {side_beams} beams");
    }

    #[test]
    fn a_moving_sensor_does_not_report_walls_seen_anew() {
        let results = run("static-scene", 2, Mode::Default);
        let objects: usize = results.iter().map(|(o, _)| o.len()).sum();
        assert_eq!(objects, 0, "no movers, no objects");
    }

    /// Objects and pose breaks of `name` (seed 2) when the poses of scans 40 to 43 are off by
    /// `jump`: a few wrong scan matches, after which the matcher finds its way back.
    fn with_pose_jump(name: &str, jump: Pose2, max_see_through: f64) -> (usize, usize) {
        let mut sim = Simulator::new(scenarios::get(name).expect("built-in"), 2).expect("sim");
        let angles = sim.angles().to_vec();
        let limits = RangeLimits { min: sim.lidar().range_min, max: sim.lidar().range_max };
        let config = DetectorConfig { max_see_through, ..DetectorConfig::default() };
        let mut detector = Detector::new(config).expect("config");
        let mut objects = 0;
        while let Some(scan) = sim.next_scan() {
            let pose = if (40..44).contains(&scan.index) { jump.compose(&scan.pose) } else { scan.pose };
            let input = ScanInput { index: scan.index, stamp: scan.stamp, ranges: &scan.ranges, angles: &angles, limits };
            objects += detector.update(&input, pose).expect("valid scan").len();
        }
        objects += detector.finish().expect("finish").len();
        (objects, detector.pose_breaks())
    }

    #[test]
    fn a_pose_jump_is_a_break_not_a_burst_of_objects() {
        let jump = Pose2::new(0.5, -0.3, 0.2);
        let (objects_off, breaks_off) = with_pose_jump("static-scene", jump, 1.0);
        assert_eq!(breaks_off, 0);
        assert!(objects_off > 0, "without the check the jump shows walls as movers");
        let (objects, breaks) = with_pose_jump("static-scene", jump, DetectorConfig::default().max_see_through);
        // Into the wrong poses and out of them again.
        assert_eq!((objects, breaks), (0, 2), "breaks, nothing reported");
        // Sound poses, people walking: no break, the same objects as without the check.
        let (objects, breaks) = with_pose_jump("busy-hall", Pose2::new(0.0, 0.0, 0.0), DetectorConfig::default().max_see_through);
        assert_eq!(breaks, 0);
        assert_eq!(objects, with_pose_jump("busy-hall", Pose2::new(0.0, 0.0, 0.0), 1.0).0);
    }

    /// Objects, blind beams and blocked beams of `static-scene` (seed 2, 10 s; no lag, as the
    /// closed loop runs) when the beams at bearings 30-150° read "no return" in every scan (a
    /// sector the robot's own body blocks), with a watch of `blind_after` s. The shelves beside
    /// the path stay hidden behind the sector for longer than the history kept.
    fn with_blocked_sector(blind_after: f64) -> (usize, usize, usize) {
        let mut sim = Simulator::new(scenarios::get("static-scene").expect("built-in"), 2).expect("sim");
        let angles = sim.angles().to_vec();
        let limits = RangeLimits { min: sim.lidar().range_min, max: sim.lidar().range_max };
        let blocked: Vec<usize> = (0..angles.len()).filter(|&k| (30f64.to_radians()..150f64.to_radians()).contains(&angles[k])).collect();
        let mut detector = Detector::new(DetectorConfig { lag: 0.0, blind_after, ..DetectorConfig::default() }).expect("config");
        let mut objects = 0;
        while let Some(mut scan) = sim.next_scan() {
            for &k in &blocked {
                scan.ranges[k] = limits.max;
            }
            let input = ScanInput { index: scan.index, stamp: scan.stamp, ranges: &scan.ranges, angles: &angles, limits };
            objects += detector.update(&input, scan.pose).expect("valid scan").len();
        }
        objects += detector.finish().expect("finish").len();
        (objects, detector.blind_beams(), blocked.len())
    }

    #[test]
    fn a_sector_that_never_returns_is_not_open_space() {
        let (objects, blind, blocked) = with_blocked_sector(1.0);
        assert!((239..=241).contains(&blocked), "the 120° sector at 0.5°: {blocked}");
        assert_eq!(blind, blocked);
        assert_eq!(objects, 0, "what passes behind the blocked sector did not walk into free space");
        // Taken for open space, the sector shows the static things that come out from behind it
        // as movers.
        let (objects, blind, _) = with_blocked_sector(0.0);
        assert_eq!(blind, 0);
        assert!(objects > 0, "{objects} objects");
    }

    #[test]
    fn slow_walkers_at_fast_sampling_are_found() {
        let (recall, false_objects) = recall_and_false(&run("fast-sampling", 3, Mode::Default));
        assert!(recall > 0.9, "recall {recall}");
        assert_eq!(false_objects, 0);
    }

    #[test]
    fn glass_does_not_become_objects() {
        let results = run("glass-wall", 4, Mode::Default);
        let (recall, false_objects) = recall_and_false(&results);
        assert!(recall > 0.85, "recall {recall}");
        assert!(false_objects * 100 <= 5 * results.len(), "{false_objects} false objects in {} scans", results.len());
    }

    #[test]
    fn two_legs_are_one_object_with_a_track_and_speed() {
        let results = run("stationary-walker", 0, Mode::Default);
        let mut errors = Vec::new();
        let mut tracks = Vec::new();
        for (objects, scan) in &results[4..] {
            let m = &scan.movers[0];
            let near: Vec<&DynamicObject> = objects.iter().filter(|o| (o.center - m.pose.position()).norm() < 0.6).collect();
            assert!(near.len() <= 1, "scan {}: the walker split into {} objects", scan.index, near.len());
            if let Some(o) = near.first() {
                tracks.push(o.track);
                if let Some(v) = o.velocity {
                    errors.push((v.norm() - m.velocity.norm()).abs() / m.velocity.norm());
                }
            }
        }
        tracks.dedup();
        assert_eq!(tracks.len(), 1, "one track for the walker: {tracks:?}");
        assert!(errors.len() >= 5, "{} scans with a confirmed track", errors.len());
        // The first estimates follow the walker through the door; the settled ones are close.
        let settled = &errors[errors.len() - 5..];
        assert!(settled.iter().all(|&e| e < 0.1), "{errors:?}");
    }

    #[test]
    fn literal_mode_follows_the_paper_on_a_blob_and_a_wall() {
        let mut d = Detector::new(DetectorConfig { mode: Mode::Literal, ..DetectorConfig::default() }).expect("config");
        // A wall 3 m ahead (beams over ±20°) and a blob 1.5 m ahead that moves and changes
        // shape between scans (a blob of the same shape would match by its features).
        let angles: Vec<f64> = (0..=40).map(|i| (i as f64 - 20.0).to_radians()).collect();
        let mut found = Vec::new();
        for (k, (blob, half, bulge)) in [(10i64, 1i64, 0.01), (20, 2, 0.05), (30, 3, 0.03)].into_iter().enumerate() {
            let ranges: Vec<f64> = (0..=40i64)
                .map(|i| {
                    let off = (i - blob).abs();
                    if off <= half { 1.5 + bulge * (off * off) as f64 } else { 3.0 / angles[i as usize].cos() }
                })
                .collect();
            let input = ScanInput { index: k, stamp: k as f64, ranges: &ranges, angles: &angles, limits: LIMITS };
            found = d.update(&input, Pose2::default()).expect("valid");
        }
        let bearing = 10f64.to_radians();
        let blob = Point2::new(1.5 * bearing.cos(), 1.5 * bearing.sin());
        let (near, rest): (Vec<&DynamicObject>, Vec<&DynamicObject>) =
            found.iter().partition(|o| (o.center - blob).norm() < 0.4);
        assert_eq!(near.len(), 1, "{found:?}");
        assert_eq!(near[0].points.len(), 7);
        // The rest are pieces of the wall whose zero-width boxes miss C's points by round-off:
        // the paper's "walls reported as objects".
        assert!(rest.iter().all(|o| (o.center.x - 3.0).abs() < 1e-6), "{rest:?}");
    }

    #[test]
    fn bad_input_is_an_error_and_degenerate_input_is_empty() {
        let mut d = Detector::new(DetectorConfig::default()).expect("config");
        let angles = [0.0, 0.01, 0.02];
        let ok = ScanInput { index: 0, stamp: 1.0, ranges: &[1.0, 1.0, 1.0], angles: &angles, limits: LIMITS };
        let err = d.update(&ok, Pose2::new(f64::NAN, 0.0, 0.0)).expect_err("NaN pose");
        assert!(err.to_string().contains("pose.x"), "{err}");
        assert!(d.update(&ok, Pose2::default()).expect("valid").is_empty());
        let back = ScanInput { stamp: 0.5, index: 1, ..ok };
        assert!(matches!(d.update(&back, Pose2::default()), Err(CoreError::TimeWentBack { .. })));
        let nan_stamp = ScanInput { stamp: f64::NAN, ..ok };
        assert!(d.update(&nan_stamp, Pose2::default()).is_err());
        let invalid = ScanInput { stamp: 2.0, ranges: &[f64::NAN, 0.0, 31.0], ..ok };
        assert!(d.update(&invalid, Pose2::default()).expect("valid").is_empty());
        let empty = ScanInput { stamp: 3.0, ranges: &[], angles: &[], ..ok };
        assert!(d.update(&empty, Pose2::default()).expect("valid").is_empty());
        let uneven = ScanInput { stamp: 4.0, angles: &[0.0, 0.01, 0.5], ..ok };
        assert!(d.update(&uneven, Pose2::default()).is_err());
        let mismatch = ScanInput { stamp: 5.0, ranges: &[1.0], ..ok };
        assert!(matches!(d.update(&mismatch, Pose2::default()), Err(CoreError::LengthMismatch { .. })));
        let huge = ScanInput { stamp: 2e10, index: 9, ..ok };
        assert!(d.update(&huge, Pose2::default()).is_err());
        let later = ScanInput { stamp: 10.0, index: 10, ..ok };
        assert!(d.update(&later, Pose2::default()).is_ok(), "a refused scan must not move the clock");
        let bad = DetectorConfig { free_margin: -1.0, ..DetectorConfig::default() };
        assert!(Detector::new(bad).expect_err("negative margin").to_string().contains("free_margin"));
        let json = DetectorConfig::from_json(r#"{"bogus": 1}"#, "cfg.json").expect_err("unknown key");
        assert!(json.to_string().contains("cfg.json") && json.to_string().contains("bogus"));
        let range = DetectorConfig::from_json(r#"{"free_margin": -1}"#, "cfg.json").expect_err("negative");
        assert!(range.to_string().contains("cfg.json") && range.to_string().contains("free_margin"));
    }

    /// A half-turn scan every 0.1 s for 8 s from the origin: a wall 4 m round; from 1.5 s a
    /// surface 2 m off at bearings -50..-30 deg that stays (a door shut, a pallet set down); a
    /// walker 2 m off crossing bearings 5..90 deg at 0.35 m/s. Returns the objects, pooled.
    fn appearing_surface_and_walker(lag: f64) -> Vec<DynamicObject> {
        let angles: Vec<f64> = (0..=180).map(|i| (i as f64 - 90.0).to_radians()).collect();
        let config = DetectorConfig { lag, ..DetectorConfig::default() };
        let surface = |i: usize, stamp: f64| (stamp >= 1.5).then(|| 1.5 / angles[i].cos());
        let (per_scan, rest) = walker_beside_surface(config, surface);
        let mut objects = Vec::new();
        for (stamp, found) in per_scan {
            assert!(found.iter().all(|o| o.stamp <= stamp - lag + 1e-9), "objects come {lag} s after their scan");
            objects.extend(found);
        }
        assert!(rest.iter().all(|o| o.stamp > 7.9 - lag - 1e-9), "finish gives only the undecided scans");
        objects.extend(rest);
        objects
    }

    /// The scenes of the lag's tests: a stationary half-turn scan (181 beams, walls 4 m round)
    /// every 0.1 s for 8 s, a walker 2 m off crossing bearings 5..90° at 0.35 m/s, and beams
    /// 40..=60 returning from `surface(beam, stamp)` where it gives a range. Each scan's stamp
    /// with the objects its update gave, and those of `finish`.
    fn walker_beside_surface(config: DetectorConfig, surface: impl Fn(usize, f64) -> Option<f64>) -> (Vec<(f64, Vec<DynamicObject>)>, Vec<DynamicObject>) {
        let angles: Vec<f64> = (0..=180).map(|i| (i as f64 - 90.0).to_radians()).collect();
        let mut d = Detector::new(config).expect("config");
        let mut per_scan = Vec::new();
        for k in 0..80usize {
            let stamp = 0.1 * k as f64;
            let walker = 95 + k as i64;
            let ranges: Vec<f64> = (0..=180i64)
                .map(|i| {
                    if (i - walker).abs() <= 5 {
                        2.0 + 0.002 * ((i - walker) * (i - walker)) as f64
                    } else if (40..=60).contains(&i) {
                        surface(i as usize, stamp).unwrap_or(4.0)
                    } else {
                        4.0
                    }
                })
                .collect();
            let input = ScanInput { index: k, stamp, ranges: &ranges, angles: &angles, limits: LIMITS };
            per_scan.push((stamp, d.update(&input, Pose2::default()).expect("valid")));
        }
        (per_scan, d.finish().expect("finish"))
    }

    #[test]
    fn a_lag_drops_a_surface_that_stays_and_keeps_the_walker() {
        let on_surface = |o: &&DynamicObject| o.center.y < -0.5;
        let near_walker = |o: &&DynamicObject| o.center.y > 0.0;
        let at_once = appearing_surface_and_walker(0.0);
        let lagged = appearing_surface_and_walker(3.0);
        assert!(at_once.iter().any(|o| on_surface(&o)), "without a lag the new surface is an object: {at_once:?}");
        assert_eq!(lagged.iter().filter(on_surface).count(), 0, "{lagged:?}");
        let walker = |objects: &[DynamicObject]| objects.iter().filter(near_walker).map(|o| o.scan_index).collect::<std::collections::BTreeSet<_>>();
        let (seen_at_once, seen_lagged) = (walker(&at_once), walker(&lagged));
        assert!(seen_at_once.len() >= 60, "{seen_at_once:?}");
        assert_eq!(seen_lagged, seen_at_once, "the walker is kept in every scan, to the last ones");
        // Its beams are the walker's own returns of its scan (the walker covers 95 + k +- 5).
        for o in lagged.iter().filter(near_walker) {
            let walker = 95 + o.scan_index;
            assert!(!o.beams.is_empty() && o.beams.iter().all(|&b| b + 5 >= walker && b <= walker + 5), "{o:?}");
        }
        // The lag only filters: every lagged object is one of the undelayed run's, same scan, same box.
        for o in &lagged {
            assert!(at_once.iter().any(|a| a.scan_index == o.scan_index && (a.center - o.center).norm() < 1e-12), "{o:?}");
        }
    }

    /// A stationary sensor (180 beams over 180°, walls 4 m off) while a surface 1.8 m off at
    /// bearings -50..-30° comes into view at 1.5 s and, from 1.7 s on, returns from `depth` (m)
    /// short of where it was first seen (the near face of a body seen first by its far edge); a
    /// walker 2 m off crosses bearings 5..90° at 0.35 m/s. Lag 3 s; the objects, pooled.
    fn surface_with_near_face(depth: f64) -> Vec<DynamicObject> {
        let surface = |_: usize, stamp: f64| (stamp >= 1.5).then(|| 1.8 - if stamp >= 1.7 { depth } else { 0.0 });
        let (per_scan, rest) = walker_beside_surface(DetectorConfig::default(), surface);
        per_scan.into_iter().flat_map(|(_, found)| found).chain(rest).collect()
    }

    #[test]
    fn a_place_behind_a_near_face_that_stays_is_held() {
        let on_surface = |o: &&DynamicObject| o.center.y < -0.5;
        let walker = |objects: &[DynamicObject]| objects.iter().filter(|o| o.center.y > 0.0).count();
        // Returns 0.2 m short of the points the surface was first seen by: its place is held.
        let held = surface_with_near_face(0.2);
        assert_eq!(held.iter().filter(on_surface).count(), 0, "{held:?}");
        // 0.6 m short is something else in front: the first points' place is not known to stay.
        let apart = surface_with_near_face(0.6);
        assert!(apart.iter().any(|o| on_surface(&o)), "{apart:?}");
        // The walker is kept either way.
        assert!(walker(&held) >= 60 && walker(&held) == walker(&apart), "{} {}", walker(&held), walker(&apart));
    }

    /// A walker crossing from where a wall returns behind it into where nothing does: with
    /// `no_return_is_free` off the free-space test has no evidence there, the track still knows
    /// where the walker went.
    fn walker_into_the_dark(continue_gate: f64, lag: f64) -> Vec<DynamicObject> {
        let angles: Vec<f64> = (0..=180).map(|i| (i as f64 - 90.0).to_radians()).collect();
        let config = DetectorConfig { continue_gate, lag, no_return_is_free: false, ..DetectorConfig::default() };
        let mut d = Detector::new(config).expect("config");
        let mut objects = Vec::new();
        for k in 0..60usize {
            let at = 10.0 + 2.5 * k as f64;
            let ranges: Vec<f64> = (0..=180)
                .map(|i| {
                    let off = i as f64 - at;
                    if off.abs() <= 5.0 {
                        2.0 + 0.002 * off * off
                    } else if i < 100 {
                        4.0
                    } else {
                        f64::INFINITY
                    }
                })
                .collect();
            let input = ScanInput { index: k, stamp: 0.1 * k as f64, ranges: &ranges, angles: &angles, limits: LIMITS };
            objects.extend(d.update(&input, Pose2::default()).expect("valid"));
        }
        objects.extend(d.finish().expect("finish"));
        objects
    }

    #[test]
    fn a_walking_track_keeps_its_object_where_the_free_space_test_has_no_evidence() {
        // Scans 38.. have the walker (beams at 10 + 2.5 k +- 5, 0.87 m/s) wholly where nothing
        // returns behind.
        let in_the_dark = |objects: &[DynamicObject]| objects.iter().filter(|o| o.scan_index >= 38).map(|o| o.scan_index).collect::<std::collections::BTreeSet<_>>();
        for lag in [0.0, 3.0] {
            let without = walker_into_the_dark(0.0, lag);
            assert!(without.iter().filter(|o| o.scan_index < 32).count() >= 20, "seen while the wall is behind it: {without:?}");
            assert!(in_the_dark(&without).is_empty(), "no evidence without the track: {without:?}");
            let with = walker_into_the_dark(DetectorConfig::default().continue_gate, lag);
            let kept = in_the_dark(&with);
            assert!(kept.len() >= 18, "lag {lag}: kept in {kept:?} of scans 38-59");
            for o in with.iter().filter(|o| o.scan_index >= 38) {
                let bearing = (10.0 + 2.5 * o.scan_index as f64 - 90.0).to_radians();
                assert!((o.center - Point2::new(2.0 * bearing.cos(), 2.0 * bearing.sin())).norm() < 0.2, "{o:?}");
                assert!(o.track.is_some() && o.velocity.is_some(), "continued on its track: {o:?}");
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// Random scans, with invalid returns and duplicate points, never panic and never give
        /// a non-finite number.
        #[test]
        fn random_scans_give_finite_objects(
            scans in prop::collection::vec(prop::collection::vec(prop_oneof![
                3 => 0.2f64..8.0,
                1 => Just(f64::NAN),
                1 => Just(0.0),
                1 => Just(40.0),
                1 => Just(2.0),
            ], 90), 1..8),
            literal in any::<bool>(),
        ) {
            let mode = if literal { Mode::Literal } else { Mode::Default };
            let mut d = Detector::new(DetectorConfig { mode, ..DetectorConfig::default() }).expect("config");
            let angles: Vec<f64> = (0..90).map(|i| (i as f64 * 4.0 - 180.0).to_radians()).collect();
            for (k, ranges) in scans.iter().enumerate() {
                let input = ScanInput { index: k, stamp: 0.1 * k as f64, ranges, angles: &angles, limits: LIMITS };
                let mut objects = d.update(&input, Pose2::new(0.01 * k as f64, 0.0, 0.0)).expect("valid input");
                if k + 1 == scans.len() {
                    objects.extend(d.finish().expect("finish"));
                }
                for o in objects {
                    // Its own points lie in its box, so their beams are among its beams.
                    prop_assert!(o.beams.len() >= o.points.len(), "{:?}", o);
                    prop_assert!(o.beams.windows(2).all(|w| w[0] < w[1]) && o.beams.iter().all(|&b| b < ranges.len()));
                    prop_assert!(o.center.x.is_finite() && o.center.y.is_finite());
                    prop_assert!(o.points.iter().all(|p| p.x.is_finite() && p.y.is_finite()));
                    prop_assert!(o.velocity.is_none_or(|v| v.x.is_finite() && v.y.is_finite()));
                }
            }
        }
    }
}
