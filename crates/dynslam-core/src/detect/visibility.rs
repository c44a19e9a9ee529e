//! Free-space evidence: what an earlier scan saw at a point. A point where an earlier beam passed
//! through is evidence of motion; a point where an earlier beam ended is not; a point an earlier
//! scan could not see (occluded, out of view) says nothing. This is what tells a person who
//! walked in from a wall seen anew as the sensor moves.

use nalgebra::Point2;

use crate::detect::blind::BlindBeams;
use crate::geometry::{bearing, floor_to_i64, rem_euclid_tau, wrap_angle, Pose2, RangeLimits, BEARING_ERROR};

/// What a scan saw at a point.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Evidence {
    /// The beams around the point went past it: the point was free space.
    Free,
    /// The beams around the point went past it or returned nothing (with `no_return_is_free`):
    /// free, unless the place is a dark or shiny surface that returns only now and then.
    Open,
    /// A beam ended at the point (within the margin): something was there.
    Occupied,
    /// Something nearer hid the point.
    Occluded,
    /// Out of view, too near, or the beams returned nothing usable.
    Unknown,
}

/// Tolerances of a visibility query, from the noise of ranges and poses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Margins {
    /// How far (m) beyond a point a beam must have ended to have passed it.
    pub free: f64,
    /// How near (m) to a point a beam must have ended to have hit it.
    pub occupied: f64,
    /// Half-width (rad) of the bearings around the point whose beams are asked, beyond the
    /// bracketing pair: angular and lateral pose error, and the beam's own width.
    pub angle: f64,
}

/// Largest window index (in beam spacings) a query asks: within 2^52 an index and its neighbours
/// are exact in floating point and far from overflowing.
const WINDOW_LIMIT: f64 = 4.5e15;

/// How far (rad) from a beam or a wrap a bearing from [`bearing`] must lie for its window to be
/// the one libm's atan2 gives, at headings and start angles within a turn: twice the bound of
/// its error, for the roundings after it (see [`RangeImage`]'s `guard` for larger angles).
const BEARING_GUARD: f64 = 2.0 * BEARING_ERROR;

/// Where a query's bearing falls among a scan's beams.
enum Placement {
    /// Out of view, or between beams too close to count.
    Unknown,
    /// Too near a beam or a wrap to tell with the bearing given.
    Near,
    /// The bearing lies `rel` (rad) past the first beam, between beams `nominal` and
    /// `nominal + 1`; the window asks beams `lo..=hi` (unwrapped).
    Window { rel: f64, nominal: i64, lo: i64, hi: i64 },
}

/// What the beams of a query's window said so far.
struct Tally {
    asked: usize,
    passed: usize,
    /// Whether both beams that bracket the point's bearing passed it (or returned nothing).
    bracket_free: bool,
    open: bool,
    occluded: bool,
}

impl Tally {
    /// Counts what a beam whose classified range is `r` (see [`RangeImage`]'s ranges; NaN also
    /// for a beam outside the field of view) says of a point at range `rho`: it passed the point
    /// when it ended beyond `far` (`rho` plus the free margin), hit it when it ended within
    /// `occupied` of it. `bracket`: one of the pair around the bearing. True when it hit the
    /// point, which decides the query.
    fn beam(&mut self, r: f64, rho: f64, far: f64, occupied: f64, bracket: bool) -> bool {
        self.asked += 1;
        if r == f64::INFINITY {
            // No return, taken as free space up to the maximum range.
            self.passed += 1;
            self.open = true;
        } else if r > far {
            self.passed += 1;
        } else if (r - rho).abs() <= occupied {
            return true;
        } else {
            // Nearer than the point hides it; beyond it, but not by enough to be sure the beam
            // passed it, or NaN, says nothing.
            self.occluded |= r < rho;
            self.bracket_free &= !bracket;
        }
        false
    }
}

/// One scan in polar form, for visibility queries.
#[derive(Debug, Clone)]
pub struct RangeImage {
    pose: Pose2,
    /// Per beam what a query needs of it, classified once rather than at every query: the
    /// range of a return within the limits, +∞ for no return taken as free space to the
    /// maximum range, NaN for a beam that says nothing (invalid, or no return not taken as free).
    ranges: Vec<f64>,
    start: f64,
    step: f64,
    limits: RangeLimits,
    /// What every query asks of the beam geometry: `step * n`, whether that is a full turn,
    /// the last beam's bearing `step * (n - 1)` and the bearing beyond which window indices
    /// would not be exact.
    span: f64,
    full_turn: bool,
    last: f64,
    window_limit: f64,
    /// How near (rad) to a beam or a wrap the fast bearing hands over to atan2: its error, and
    /// the roundings of subtracting this scan's heading and start angle (an ulp of each).
    guard: f64,
}

impl RangeImage {
    /// A range image of a scan with uniformly spaced beams `start + i * step` (step > 0).
    /// With `no_return_is_free`, a beam without a return counts as free up to the maximum range
    /// (right for a lidar whose beams die in open space; wrong where dropouts are common).
    pub fn new(pose: Pose2, mut ranges: Vec<f64>, start: f64, step: f64, limits: RangeLimits, no_return_is_free: bool) -> Self {
        for r in &mut ranges {
            *r = if r.is_nan() || *r <= 0.0 || *r <= limits.min {
                f64::NAN
            } else if *r >= limits.max {
                if no_return_is_free {
                    f64::INFINITY
                } else {
                    f64::NAN
                }
            } else {
                *r
            };
        }
        let n = ranges.len();
        let span = step * n as f64;
        let full_turn = span >= std::f64::consts::TAU - 1e-9;
        let last = if n > 0 { step * (n - 1) as f64 } else { 0.0 };
        let guard = BEARING_GUARD + 4.0 * f64::EPSILON * (pose.theta.abs() + start.abs() + std::f64::consts::TAU);
        // Not finite: every query takes atan2.
        let guard = if guard.is_finite() { guard } else { f64::INFINITY };
        Self { pose, ranges, start, step, limits, span, full_turn, last, window_limit: step * WINDOW_LIMIT, guard }
    }

    /// The laser pose of the scan.
    pub fn pose(&self) -> Pose2 {
        self.pose
    }

    /// Number of beams.
    pub fn beams(&self) -> usize {
        self.ranges.len()
    }

    /// The range of beam `k` when it returned from something (within the limits).
    pub fn range(&self, k: usize) -> Option<f64> {
        self.ranges.get(k).copied().filter(|r| r.is_finite())
    }

    /// The angle between beams.
    pub fn step(&self) -> f64 {
        self.step
    }

    /// What this scan saw at `p`: both beams that bracket the point's bearing must agree for
    /// `Free`; `margin` (m) is the range tolerance of `Occupied`.
    pub fn evidence(&self, p: &Point2<f64>, margin: f64) -> Evidence {
        self.evidence_around(p, Margins { free: margin, occupied: margin, angle: 0.0 })
    }

    /// What this scan saw at `p`, allowing for the noise of ranges and poses: any beam within
    /// `margins.angle` (rad) of the bracketing pair that ended within `margins.occupied` of the
    /// point makes `Occupied`; `Free` needs both bracketing beams and at least half of those
    /// within the angle to have passed `margins.free` beyond it (`Open` if a beam that returned
    /// nothing counted). Beams that ended between the two margins, and beams outside the field of
    /// view, are undecided.
    pub fn evidence_around(&self, p: &Point2<f64>, margins: Margins) -> Evidence {
        self.evidence_seen(p, margins, &BlindBeams::new(0.0))
    }

    /// As [`RangeImage::evidence_around`], but the beams that `blind` says have never returned
    /// are not asked: their "no return" says nothing (a sector the robot's own body blocks).
    /// Where they are the bracketing pair, the point is not seen.
    pub fn evidence_seen(&self, p: &Point2<f64>, margins: Margins, blind: &BlindBeams) -> Evidence {
        let (dx, dy) = (p.x - self.pose.x, p.y - self.pose.y);
        let rho = dx.hypot(dy);
        let n = self.ranges.len();
        if n == 0 || !rho.is_finite() || rho <= self.limits.min || rho >= self.limits.max {
            return Evidence::Unknown;
        }
        let half = margins.angle.max(0.0).min(std::f64::consts::PI);
        // The fast bearing decides unless the window's edges lie within its error of a beam or a
        // wrap; there libm's atan2 does, so that every answer is the one atan2 would give.
        let placed = match self.place(bearing(dx, dy), half, self.guard) {
            Placement::Near => self.place(dy.atan2(dx), half, 0.0),
            placed => placed,
        };
        let Placement::Window { rel, nominal, lo, hi } = placed else { return Evidence::Unknown };
        let full_turn = self.full_turn;
        let n_i = n as i64;
        let mut tally = Tally { asked: 0, passed: 0, bracket_free: true, open: false, occluded: false };
        // Outward from the point's bearing, which lies between beams `nominal` and `nominal + 1`:
        // a beam that ended at the point decides at once, and it is most often one of the nearest,
        // while what the other beams add up to does not depend on the order they are asked in.
        // On a full turn window index k is beam k mod n, stepped along rather than divided.
        let first = if !full_turn {
            0
        } else if (0..n_i).contains(&nominal) {
            // As it almost always is: rel lies within [0, step * n].
            nominal as usize
        } else {
            nominal.rem_euclid(n_i) as usize
        };
        let (mut down, mut down_beam) = (nominal, first);
        let (mut up, mut up_beam) = (nominal + 1, if first + 1 == n { 0 } else { first + 1 });
        let beam_of = |k: i64, wrapped: usize| {
            if full_turn {
                Some(wrapped)
            } else if (0..n_i).contains(&k) {
                Some(k as usize)
            } else if k == n_i && rel <= self.last {
                // The upper bracket of the last beam's own bearing: the last beam again.
                Some(n - 1)
            } else {
                None
            }
        };
        let far = rho + margins.free;
        let returned = blind.returned(n);
        if let Some(evidence) = self.all_passed(nominal, first, lo, hi, far, returned) {
            return evidence;
        }
        // Whether window beam `k` (beam `wrapped` on a full turn) ended at the point; a beam
        // that never returned is not asked, and as a bracket it leaves the point unseen.
        let ask = |tally: &mut Tally, k: i64, wrapped: usize, bracket: bool| match beam_of(k, wrapped) {
            Some(b) if returned.is_some_and(|seen| seen.get(b) == Some(&false)) => {
                tally.bracket_free &= !bracket;
                false
            }
            Some(b) => tally.beam(self.ranges[b], rho, far, margins.occupied, bracket),
            None => tally.beam(f64::NAN, rho, far, margins.occupied, bracket),
        };
        while down >= lo || up <= hi {
            if down >= lo {
                if ask(&mut tally, down, down_beam, down == nominal) {
                    return Evidence::Occupied;
                }
                down -= 1;
                down_beam = if down_beam == 0 { n - 1 } else { down_beam - 1 };
            }
            if up <= hi {
                if ask(&mut tally, up, up_beam, up == nominal + 1) {
                    return Evidence::Occupied;
                }
                up += 1;
                up_beam = if up_beam + 1 == n { 0 } else { up_beam + 1 };
            }
        }
        let Tally { asked, passed, bracket_free, open, occluded } = tally;
        // Any beam within the angular error that ended at the point says something may have been
        // there. Free needs the beams at the point's own bearing to have passed it, and most of
        // those around it: an edge just beside the bearing leaves it uncertain, while glass that
        // stops a beam here and there does not.
        if bracket_free && 2 * passed >= asked {
            if open {
                Evidence::Open
            } else {
                Evidence::Free
            }
        } else if occluded {
            Evidence::Occluded
        } else {
            Evidence::Unknown
        }
    }

    /// Where the bearing `direction` (rad, global) falls among the beams, and the window of
    /// half-width `half` (rad) around it. [`Placement::Near`] when some decision the window
    /// rests on (which beams bracket it, where it starts and ends, the wraps of the angle, the
    /// ends of the field of view) lies within `guard` (rad) of going the other way; `guard` = 0
    /// never says so.
    fn place(&self, direction: f64, half: f64, guard: f64) -> Placement {
        let near = |a: f64, b: f64| guard > 0.0 && (a - b).abs() <= guard;
        let local = wrap_angle(direction - self.pose.theta);
        if near(local.abs(), std::f64::consts::PI) {
            return Placement::Near;
        }
        let mut rel = rem_euclid_tau(local - self.start);
        if near(rel, 0.0) || near(rel, std::f64::consts::TAU) {
            return Placement::Near;
        }
        if !self.full_turn {
            if near(rel, self.last) {
                return Placement::Near;
            }
            if rel > self.last {
                // Just before the first beam (rel wrapped near a full turn) is out of view too.
                return Placement::Unknown;
            }
        } else {
            if near(rel, self.span) {
                return Placement::Near;
            }
            rel = rel.min(self.span);
        }
        if near(rel + half, self.window_limit) {
            return Placement::Near;
        }
        if rel + half >= self.window_limit {
            // Beams too close together for their indices to count (under 1e-15 rad apart).
            return Placement::Unknown;
        }
        let edges = [rel / self.step, (rel - half) / self.step, (rel + half) / self.step];
        let floors = edges.map(floor_to_i64);
        if guard > 0.0 {
            // Each edge's distance to the beams either side of it, in beam spacings.
            let tolerance = guard / self.step;
            if edges.iter().zip(&floors).any(|(&e, &f)| e - f as f64 <= tolerance || (f + 1) as f64 - e <= tolerance) {
                return Placement::Near;
            }
        }
        Placement::Window { rel, nominal: floors[0], lo: floors[1], hi: floors[2] + 1 }
    }

    /// Free (or Open) when every beam of window `lo..=hi` (the point's bearing lies between
    /// beams `nominal` and `nominal + 1`, beam `first` the first of them) ended beyond `far` or
    /// returned nothing, as the beam-by-beam tally would find it: most places a query asks
    /// about are free, and one pass over the window's ranges tells it at a fraction of the
    /// cost. None when some beam did not pass, or the window is not plain ranges (it reaches
    /// beyond the field of view, wraps more than once, or holds a blind beam): the tally decides.
    /// On a full turn `first` is beam `nominal` wrapped.
    /// `returned`: per beam whether it has returned, when some are blind.
    fn all_passed(&self, nominal: i64, first: usize, lo: i64, hi: i64, far: f64, returned: Option<&[bool]>) -> Option<Evidence> {
        let n = self.ranges.len();
        let nearest = if self.full_turn { first } else { usize::try_from(nominal).ok().filter(|&k| k < n)? };
        // The nearest beam is most often the one that hit the point: no pass over the window then.
        let r = self.ranges[nearest];
        if r.is_nan() || r <= far {
            return None;
        }
        let (start, len) = if self.full_turn {
            let len = usize::try_from(hi - lo + 1).ok().filter(|&l| l <= n)?;
            // `first` is the window's beam `nominal`; its beam `lo` lies `nominal - lo` before.
            let back = usize::try_from(nominal - lo).ok()?;
            ((first + n - back % n) % n, len)
        } else {
            let start = usize::try_from(lo).ok()?;
            let end = usize::try_from(hi).ok().filter(|&h| h < n)?;
            (start, end - start + 1)
        };
        let (head, tail) = if start + len <= n { (start..start + len, 0..0) } else { (start..n, 0..start + len - n) };
        if let Some(seen) = returned {
            if seen.get(head.clone()).is_none_or(|s| s.contains(&false)) || seen.get(tail.clone()).is_none_or(|s| s.contains(&false)) {
                return None;
            }
        }
        let (passed_head, open_head) = passes(&self.ranges[head], far);
        let (passed_tail, open_tail) = passes(&self.ranges[tail], far);
        (passed_head && passed_tail).then_some(if open_head || open_tail { Evidence::Open } else { Evidence::Free })
    }
}

/// Whether every range of `ranges` lies beyond `far` (a NaN does not), and whether any is +∞.
/// Without short cuts, so that the loop is vectorised.
fn passes(ranges: &[f64], far: f64) -> (bool, bool) {
    ranges.iter().fold((true, false), |(passed, open), &r| (passed & (r > far), open | (r == f64::INFINITY)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const LIMITS: RangeLimits = RangeLimits { min: 0.1, max: 30.0 };

    /// A full-turn scan at 1° where every beam returns from a circle of radius 5, but for a wedge
    /// with an object at 2 m.
    fn image(no_return_is_free: bool) -> RangeImage {
        let step = 1f64.to_radians();
        let ranges = (0..360).map(|i| if (85..=95).contains(&i) { 2.0 } else if i == 200 { 30.0 } else { 5.0 }).collect();
        RangeImage::new(Pose2::new(1.0, 0.0, 0.0), ranges, -std::f64::consts::PI, step, LIMITS, no_return_is_free)
    }

    #[test]
    fn free_occupied_occluded_unknown() {
        let img = image(false);
        // Bearing 0 from (1, 0) is beam 180.
        assert_eq!(img.evidence(&Point2::new(3.0, 0.0), 0.15), Evidence::Free);
        assert_eq!(img.evidence(&Point2::new(6.0, 0.0), 0.15), Evidence::Occupied);
        assert_eq!(img.evidence(&Point2::new(8.0, 0.0), 0.15), Evidence::Occluded);
        // Beam 90 is at bearing -90°: an object at 2 m hides what lies behind.
        assert_eq!(img.evidence(&Point2::new(1.0, -2.0), 0.15), Evidence::Occupied);
        assert_eq!(img.evidence(&Point2::new(1.0, -4.0), 0.15), Evidence::Occluded);
        assert_eq!(img.evidence(&Point2::new(1.0, -1.0), 0.15), Evidence::Free);
        assert_eq!(img.evidence(&Point2::new(1.0, 0.0), 0.15), Evidence::Unknown, "at the sensor");
        assert_eq!(img.evidence(&Point2::new(100.0, 0.0), 0.15), Evidence::Unknown, "beyond max range");
    }

    #[test]
    fn no_return_counts_as_free_only_when_asked() {
        // Beam 200 (bearing 20°) has no return; its neighbours return at 5 m.
        let bearing = 20.5f64.to_radians();
        let p = Point2::new(1.0 + 6.0 * bearing.cos(), 6.0 * bearing.sin());
        assert_eq!(image(false).evidence(&p, 0.15), Evidence::Occluded);
        let p_between = Point2::new(1.0 + 3.0 * bearing.cos(), 3.0 * bearing.sin());
        assert_eq!(image(true).evidence(&p_between, 0.15), Evidence::Open);
    }

    #[test]
    fn rotated_pose_and_partial_field() {
        let step = 1f64.to_radians();
        // 181 beams over ±90° facing +y.
        let img = RangeImage::new(Pose2::new(0.0, 0.0, std::f64::consts::FRAC_PI_2), vec![4.0; 181], -std::f64::consts::FRAC_PI_2, step, LIMITS, false);
        assert_eq!(img.evidence(&Point2::new(0.0, 2.0), 0.1), Evidence::Free);
        assert_eq!(img.evidence(&Point2::new(0.0, 4.05), 0.1), Evidence::Occupied);
        assert_eq!(img.evidence(&Point2::new(0.0, -2.0), 0.1), Evidence::Unknown, "behind the sensor");
    }

    /// A scan facing +x at 0.5° steps where every beam returns from 6 m, but for the beams listed.
    fn scan_with(overrides: &[(usize, f64)]) -> RangeImage {
        let step = 0.5f64.to_radians();
        let mut ranges = vec![6.0; 181];
        for &(k, r) in overrides {
            ranges[k] = r;
        }
        RangeImage::new(Pose2::default(), ranges, -std::f64::consts::FRAC_PI_4, step, RangeLimits { min: 0.1, max: 10.0 }, true)
    }

    #[test]
    fn the_angular_margin_finds_returns_beside_the_bearing() {
        // The point at 3 m on the bearing of beam 90.5; beam 94 (2° off) ended at 3.02 m.
        let p = Point2::new(3.0 * (0.25f64).to_radians().cos(), 3.0 * (0.25f64).to_radians().sin());
        let img = scan_with(&[(94, 3.02)]);
        let tight = Margins { free: 0.15, occupied: 0.15, angle: 0.0 };
        assert_eq!(img.evidence_around(&p, tight), Evidence::Free, "the bracketing pair passed");
        let wide = Margins { angle: 2.5f64.to_radians(), ..tight };
        assert_eq!(img.evidence_around(&p, wide), Evidence::Occupied, "pose error reaches beam 94");
    }

    #[test]
    fn scattered_stops_leave_a_place_free_but_an_edge_at_the_bearing_does_not() {
        let p = Point2::new(3.0 * (0.25f64).to_radians().cos(), 3.0 * (0.25f64).to_radians().sin());
        let m = Margins { free: 0.15, occupied: 0.1, angle: 2.0f64.to_radians() };
        // Glass that stopped two beams of the window at 1 m: still free.
        assert_eq!(scan_with(&[(88, 1.0), (93, 1.0)]).evidence_around(&p, m), Evidence::Free);
        // A foreground edge covering the bracketing beams: hidden.
        assert_eq!(scan_with(&[(90, 1.0), (91, 1.0)]).evidence_around(&p, m), Evidence::Occluded);
        // A return just beyond the point, within the free margin: undecided, not free.
        assert_eq!(scan_with(&[(90, 3.12), (91, 3.12)]).evidence_around(&p, m), Evidence::Unknown);
        // No return on the bearing: open, weaker than free.
        assert_eq!(scan_with(&[(90, 10.0)]).evidence_around(&p, m), Evidence::Open);
    }

    /// The query as it was written before it was made cheaper (every beam of the window in
    /// index order, each classified at the query, floor and rem_euclid from the library): the
    /// oracle the query must agree with everywhere.
    /// `blind`: per beam, whether it is not asked (empty: none is blind).
    #[allow(clippy::too_many_arguments)]
    fn reference(ranges: &[f64], pose: Pose2, start: f64, step: f64, limits: RangeLimits, no_return_is_free: bool, p: &Point2<f64>, margins: Margins, blind: &[bool]) -> Evidence {
        let (dx, dy) = (p.x - pose.x, p.y - pose.y);
        let rho = dx.hypot(dy);
        let n = ranges.len();
        if n == 0 || !rho.is_finite() || rho <= limits.min || rho >= limits.max {
            return Evidence::Unknown;
        }
        let bearing = wrap_angle(dy.atan2(dx) - pose.theta);
        let mut rel = (bearing - start).rem_euclid(std::f64::consts::TAU);
        let span = step * n as f64;
        let full_turn = span >= std::f64::consts::TAU - 1e-9;
        if !full_turn && rel > step * (n - 1) as f64 {
            return Evidence::Unknown;
        }
        if full_turn {
            rel = rel.min(span);
        }
        let half = margins.angle.max(0.0).min(std::f64::consts::PI);
        let nominal = (rel / step).floor() as i64;
        let lo = ((rel - half) / step).floor() as i64;
        let hi = ((rel + half) / step).floor() as i64 + 1;
        let (mut asked, mut passed, mut bracket_free, mut open, mut occluded) = (0usize, 0usize, true, false, false);
        for k in lo..=hi {
            let beam = if full_turn {
                Some(k.rem_euclid(n as i64) as usize)
            } else if (0..n as i64).contains(&k) {
                Some(k as usize)
            } else if k == n as i64 && rel <= step * (n - 1) as f64 {
                Some(n - 1)
            } else {
                None
            };
            let evidence = beam.map_or(Evidence::Unknown, |k| {
                let r = ranges[k];
                if r.is_nan() || r <= 0.0 || r <= limits.min {
                    Evidence::Unknown
                } else if r >= limits.max {
                    if no_return_is_free { Evidence::Open } else { Evidence::Unknown }
                } else if r > rho + margins.free {
                    Evidence::Free
                } else if (r - rho).abs() <= margins.occupied {
                    Evidence::Occupied
                } else if r < rho {
                    Evidence::Occluded
                } else {
                    Evidence::Unknown
                }
            });
            let bracket = k == nominal || k == nominal + 1;
            if beam.is_some_and(|b| blind.get(b) == Some(&true)) {
                bracket_free &= !bracket;
                continue;
            }
            asked += 1;
            match evidence {
                Evidence::Occupied => return Evidence::Occupied,
                Evidence::Free => passed += 1,
                Evidence::Open => {
                    passed += 1;
                    open = true;
                }
                Evidence::Occluded => {
                    occluded = true;
                    bracket_free &= !bracket;
                }
                Evidence::Unknown => bracket_free &= !bracket,
            }
        }
        if bracket_free && 2 * passed >= asked {
            if open { Evidence::Open } else { Evidence::Free }
        } else if occluded {
            Evidence::Occluded
        } else {
            Evidence::Unknown
        }
    }

    /// What the oracle proptests share: a full turn of `n` beams or a partial field at 0.03 rad,
    /// limits 0.1-20 m, and margins whose occupied tolerance is no wider than the free one.
    fn oracle_case(n: usize, full: bool, pose: (f64, f64, f64), margins: (f64, f64, f64)) -> (f64, Pose2, RangeLimits, Margins) {
        let step = if full { std::f64::consts::TAU / n as f64 } else { 0.03 };
        let limits = RangeLimits { min: 0.1, max: 20.0 };
        (step, Pose2::new(pose.0, pose.1, pose.2), limits, Margins { free: margins.0, occupied: margins.1.min(margins.0), angle: margins.2 })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]
        /// Random scans (full turns and partial fields, invalid and missing returns, any
        /// heading) and points near and far: the query says exactly what the oracle says.
        #[test]
        fn the_query_agrees_with_the_plain_one(
            ranges in prop::collection::vec(prop_oneof![
                6 => 0.05f64..12.0,
                1 => Just(f64::NAN),
                1 => Just(0.0),
                1 => Just(30.0),
                1 => Just(f64::INFINITY),
            ], 1..200),
            full in any::<bool>(),
            start in -4.0f64..4.0,
            pose in (-3.0f64..3.0, -3.0f64..3.0, -20.0f64..20.0),
            no_return_is_free in any::<bool>(),
            points in prop::collection::vec((-15.0f64..15.0, -15.0f64..15.0), 1..40),
            margins in (0.0f64..0.5, 0.0f64..0.5, 0.0f64..0.5),
        ) {
            let n = ranges.len();
            let (step, pose, limits, margins) = oracle_case(n, full, pose, margins);
            let image = RangeImage::new(pose, ranges.clone(), start, step, limits, no_return_is_free);
            for (x, y) in points {
                let p = Point2::new(x, y);
                prop_assert_eq!(image.evidence_around(&p, margins), reference(&ranges, pose, start, step, limits, no_return_is_free, &p, margins, &[]));
            }
        }

        /// Points on the bearings where the answer turns (a beam, the window's edges, the ends
        /// of the view, the wraps), give or take less than the fast bearing's error: still
        /// exactly the oracle's answer, which takes libm's atan2.
        #[test]
        fn the_query_agrees_with_the_plain_one_at_beam_boundaries(
            ranges in prop::collection::vec(prop_oneof![
                4 => 0.05f64..12.0,
                1 => Just(f64::NAN),
                2 => Just(f64::INFINITY),
            ], 1..200),
            full in any::<bool>(),
            start in -4.0f64..4.0,
            pose in (-3.0f64..3.0, -3.0f64..3.0, -20.0f64..20.0),
            points in prop::collection::vec((0.2f64..15.0, 0usize..400, 0usize..3, -3e-8f64..3e-8), 1..40),
            margins in (0.0f64..0.5, 0.0f64..0.5, 0.0f64..0.5),
        ) {
            let n = ranges.len();
            let (step, pose, limits, margins) = oracle_case(n, full, pose, margins);
            let image = RangeImage::new(pose, ranges.clone(), start, step, limits, true);
            for (rho, k, edge, wobble) in points {
                let k = (k % (n + 2)) as f64 - 1.0;
                let edge = [0.0, -margins.angle, margins.angle][edge];
                let direction = pose.theta + start + k * step + edge + wobble;
                let p = Point2::new(pose.x + rho * direction.cos(), pose.y + rho * direction.sin());
                prop_assert_eq!(image.evidence_around(&p, margins), reference(&ranges, pose, start, step, limits, true, &p, margins, &[]));
            }
        }

        /// The same at headings of many turns, where subtracting the heading rounds to more than
        /// the fast bearing's error (a heading of 1e9 rad once gave Occupied for Occluded).
        #[test]
        fn the_query_agrees_with_the_plain_one_at_huge_headings(
            theta in prop_oneof![Just(1e9f64), Just(-3.3e8f64), 1e6f64..1e12, -1e12f64..-1e6],
            start in prop_oneof![Just(-1.0f64), -1e9f64..1e9],
            points in prop::collection::vec((0.2f64..15.0, 0usize..722, 0usize..3, -3e-7f64..3e-7), 1..60),
        ) {
            let n = 720;
            let step = std::f64::consts::TAU / n as f64;
            let ranges: Vec<f64> = (0..n).map(|k| [3.0, f64::INFINITY, 1.0][k % 3]).collect();
            let pose = Pose2::new(0.0, 0.0, theta);
            let limits = RangeLimits { min: 0.1, max: 20.0 };
            let margins = Margins { free: 0.1, occupied: 0.05, angle: 0.0 };
            let image = RangeImage::new(pose, ranges.clone(), start, step, limits, true);
            for (rho, k, edge, wobble) in points {
                let edge = [0.0, -0.5 * step, 0.5 * step][edge];
                // The bearing the beam points along, wrapped first so that the point's place is exact.
                let direction = wrap_angle(theta + start) + k as f64 * step + edge + wobble;
                let p = Point2::new(rho * direction.cos(), rho * direction.sin());
                prop_assert_eq!(image.evidence_around(&p, margins), reference(&ranges, pose, start, step, limits, true, &p, margins, &[]));
            }
        }

        /// As above with blind beams among them (never returned in a watch), in runs as a
        /// robot's body makes them.
        #[test]
        fn the_query_with_blind_beams_agrees_with_the_plain_one(
            ranges in prop::collection::vec(prop_oneof![
                6 => 0.05f64..12.0,
                1 => Just(f64::NAN),
                2 => Just(f64::INFINITY),
            ], 1..200),
            blind_runs in prop::collection::vec((0usize..200, 1usize..20), 0..4),
            full in any::<bool>(),
            start in -4.0f64..4.0,
            pose in (-3.0f64..3.0, -3.0f64..3.0, -20.0f64..20.0),
            points in prop::collection::vec((-15.0f64..15.0, -15.0f64..15.0), 1..40),
            margins in (0.0f64..0.5, 0.0f64..0.5, 0.0f64..0.5),
        ) {
            let n = ranges.len();
            let (step, pose, limits, margins) = oracle_case(n, full, pose, margins);
            let mut mask = vec![false; n];
            for (from, len) in blind_runs {
                for b in mask.iter_mut().skip(from % n).take(len) {
                    *b = true;
                }
            }
            let watch: Vec<f64> = mask.iter().map(|&b| if b { f64::NAN } else { 5.0 }).collect();
            let mut blind = BlindBeams::new(1.0);
            blind.observe(&watch, limits, 0.0);
            blind.observe(&watch, limits, 1.0);
            prop_assert_eq!(blind.count(), mask.iter().filter(|&&b| b).count());
            let image = RangeImage::new(pose, ranges.clone(), start, step, limits, true);
            for (x, y) in points {
                let p = Point2::new(x, y);
                prop_assert_eq!(image.evidence_seen(&p, margins, &blind), reference(&ranges, pose, start, step, limits, true, &p, margins, &mask));
            }
        }
    }

    /// The case that showed a fixed guard too narrow at a heading of 1e9 rad (Occupied where
    /// the oracle says Occluded).
    #[test]
    fn a_huge_heading_takes_the_rounding_of_its_subtraction_into_account() {
        let n = 720;
        let ranges: Vec<f64> = (0..n).map(|k| [3.0, f64::INFINITY, 1.0][k % 3]).collect();
        let (pose, start, step) = (Pose2::new(0.0, 0.0, 1e9), -1.0, std::f64::consts::TAU / n as f64);
        let limits = RangeLimits { min: 0.1, max: 20.0 };
        let margins = Margins { free: 0.1, occupied: 0.05, angle: 0.0 };
        let image = RangeImage::new(pose, ranges.clone(), start, step, limits, true);
        let p = Point2::new(2.7467044866704753, -1.206488484364555);
        assert_eq!(image.evidence_around(&p, margins), reference(&ranges, pose, start, step, limits, true, &p, margins, &[]));
    }

    #[test]
    fn beams_that_never_returned_are_not_asked() {
        let p = Point2::new(3.0 * (0.25f64).to_radians().cos(), 3.0 * (0.25f64).to_radians().sin());
        let m = Margins { free: 0.15, occupied: 0.1, angle: 2.0f64.to_radians() };
        // Beams 84-89 and 92-97 read no return, the bracketing pair 90-91 passed the point.
        let no_return: Vec<(usize, f64)> = (84..90).chain(92..98).map(|k| (k, 10.0)).collect();
        let img = scan_with(&no_return);
        let mut blind = BlindBeams::new(1.0);
        assert_eq!(img.evidence_seen(&p, m, &blind), Evidence::Open, "nothing known: no return is open space");
        // Those beams have never returned: not asked, the pair alone says the place was free.
        let mut ranges = vec![6.0; 181];
        for &(k, r) in &no_return {
            ranges[k] = r;
        }
        blind.observe(&ranges, RangeLimits { min: 0.1, max: 10.0 }, 0.0);
        assert_eq!(img.evidence_seen(&p, m, &blind), Evidence::Open, "still watching");
        blind.observe(&ranges, RangeLimits { min: 0.1, max: 10.0 }, 1.0);
        assert_eq!(blind.count(), 12);
        assert_eq!(img.evidence_seen(&p, m, &blind), Evidence::Free);
        // A bracketing beam that never returned leaves the place unseen.
        ranges[90] = 10.0;
        let mut pair = BlindBeams::new(1.0);
        pair.observe(&ranges, RangeLimits { min: 0.1, max: 10.0 }, 0.0);
        pair.observe(&ranges, RangeLimits { min: 0.1, max: 10.0 }, 1.0);
        let img = scan_with(&[(90, 10.0)]);
        assert_eq!(img.evidence_around(&p, m), Evidence::Open);
        assert_eq!(img.evidence_seen(&p, m, &pair), Evidence::Unknown);
    }
}
