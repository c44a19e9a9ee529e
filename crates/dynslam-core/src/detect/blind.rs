//! Beams that have never returned: where a lidar's view is blocked by the robot's own body, a
//! mount or a cover, the scanner reads "no return" in every scan, and a free-space test that took
//! those beams for open space would see every static thing that passes behind the blocked sector
//! (out of its view, then back in view) as having walked into free space.
//!
//! A beam into open space returns nothing too, so a beam is taken for blind only after a
//! watch: one that has returned in none of the scans of the first `after` seconds (and none
//! since) is not asked (as if out of the field of view); one that has returned once can see.
//! The test is made when a place is asked about, not when a scan is kept, so the first return
//! of a beam (a person crossing a beam that had only looked into open space) makes its earlier
//! scans' "no return" count as open space again. On an open field a narrow lidar's edge beams
//! may not return for longer than the watch: they lose their open-space evidence until they do.

use crate::geometry::RangeLimits;

/// Which beams of the scans seen so far have returned at least once.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BlindBeams {
    /// Seconds of scans after which a beam that has never returned is blind; 0: never.
    after: f64,
    /// Stamps of the first and the last scan observed (of the current size).
    watched: Option<(f64, f64)>,
    /// Per beam index, whether it has returned.
    returned: Vec<bool>,
    /// Beams that have not.
    never: usize,
}

impl BlindBeams {
    /// Nothing seen yet: no beam is known to be blind. A beam that has not returned in `after`
    /// seconds of scans is; `after` = 0 (or not finite) takes no beam for blind.
    pub fn new(after: f64) -> Self {
        Self { after: if after.is_finite() { after.max(0.0) } else { 0.0 }, ..Self::default() }
    }

    /// Takes one scan's ranges, taken at `stamp` (s, non-decreasing): every beam that returned
    /// within `limits` can see. A scan with another number of beams than the scans before
    /// starts the watch over (another sensor, or another resolution).
    pub fn observe(&mut self, ranges: &[f64], limits: RangeLimits, stamp: f64) {
        if ranges.len() != self.returned.len() || self.watched.is_none() {
            self.returned = vec![false; ranges.len()];
            self.never = ranges.len();
            self.watched = Some((stamp, stamp));
        }
        if let Some((first, _)) = self.watched {
            self.watched = Some((first, stamp));
        }
        for (seen, &r) in self.returned.iter_mut().zip(ranges) {
            if !*seen && limits.is_valid(r) {
                *seen = true;
                self.never -= 1;
            }
        }
    }

    /// Whether the watch is over: `after` seconds of scans observed.
    fn watched_enough(&self) -> bool {
        self.after > 0.0 && self.watched.is_some_and(|(first, last)| last - first >= self.after)
    }

    /// Whether beam `k` of a scan of `beams` beams is blind: it has not returned in the watch
    /// nor since. False for a scan of another size than those observed: nothing is known of
    /// its beams.
    pub fn is_blind(&self, k: usize, beams: usize) -> bool {
        self.returned(beams).is_some_and(|seen| seen.get(k) == Some(&false))
    }

    /// Per beam of a scan of `beams` beams, whether it has returned, when some of them are
    /// blind; None when none is (the common case, asked once per query rather than per beam).
    pub fn returned(&self, beams: usize) -> Option<&[bool]> {
        (self.count() > 0 && beams == self.returned.len()).then_some(self.returned.as_slice())
    }

    /// How many beams are blind now (of the scans of the size last observed).
    pub fn count(&self) -> usize {
        if self.watched_enough() {
            self.never
        } else {
            0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIMITS: RangeLimits = RangeLimits { min: 0.05, max: 10.0 };

    #[test]
    fn a_beam_is_blind_after_the_watch_until_it_returns() {
        let mut blind = BlindBeams::new(2.0);
        assert!(!blind.is_blind(0, 4), "nothing observed: nothing known");
        // Beam 0 returns, beam 1 reads the maximum range, beam 2 NaN, beam 3 zero.
        blind.observe(&[2.0, 10.0, f64::NAN, 0.0], LIMITS, 0.0);
        blind.observe(&[2.0, 10.0, f64::NAN, 0.0], LIMITS, 1.9);
        assert_eq!(blind.count(), 0, "still watching: a beam into open space returns nothing too");
        assert!(!blind.is_blind(1, 4));
        blind.observe(&[2.0, 10.0, f64::NAN, 0.0], LIMITS, 2.0);
        assert_eq!(blind.count(), 3);
        assert!(!blind.is_blind(0, 4));
        assert!(blind.is_blind(1, 4) && blind.is_blind(2, 4) && blind.is_blind(3, 4));
        // Beam 1 returns once: it can see from then on, whatever it reads after.
        blind.observe(&[f64::INFINITY, 3.0, f64::NAN, 0.01], LIMITS, 2.1);
        blind.observe(&[f64::INFINITY, 10.0, f64::NAN, 0.0], LIMITS, 2.2);
        assert_eq!(blind.count(), 2);
        assert!(!blind.is_blind(0, 4) && !blind.is_blind(1, 4), "returned once");
        assert!(blind.is_blind(2, 4) && blind.is_blind(3, 4), "0.01 is below the minimum range");
    }

    #[test]
    fn another_scan_size_starts_the_watch_over_and_is_not_judged() {
        let mut blind = BlindBeams::new(1.0);
        blind.observe(&[10.0, 10.0], LIMITS, 0.0);
        blind.observe(&[10.0, 10.0], LIMITS, 1.0);
        assert!(blind.is_blind(1, 2));
        assert!(!blind.is_blind(1, 3), "a scan of three beams is not the one observed");
        blind.observe(&[1.0, 10.0, 1.0], LIMITS, 1.5);
        assert_eq!(blind.count(), 0, "a new watch");
        blind.observe(&[1.0, 10.0, 1.0], LIMITS, 2.5);
        assert_eq!(blind.count(), 1);
        assert!(blind.is_blind(1, 3) && !blind.is_blind(0, 3) && !blind.is_blind(2, 3));
        assert!(!blind.is_blind(7, 3), "beyond the scan");
    }

    #[test]
    fn no_watch_takes_no_beam_for_blind() {
        for after in [0.0, f64::NAN, -1.0] {
            let mut blind = BlindBeams::new(after);
            blind.observe(&[10.0], LIMITS, 0.0);
            blind.observe(&[10.0], LIMITS, 100.0);
            assert!(!blind.is_blind(0, 1) && blind.count() == 0, "after = {after}");
        }
    }
}
