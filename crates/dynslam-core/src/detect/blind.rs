//! Beams that have never returned: where a lidar's view is blocked by the robot's own body, a
//! mount or a cover, the scanner reads "no return" in every scan, and a free-space test that took
//! those beams for open space would see every static thing that passes behind the blocked sector
//! (out of its view, then back in view) as having walked into free space.
//!
//! A beam that has returned at least once since the detector started can see; until then its
//! "no return" says nothing about the space it points into, and it is not asked (as if out of the
//! field of view). The test is made when a place is asked about, not when a scan is kept, so
//! the first return of a beam (a person crossing a beam that had only looked into open space)
//! makes its earlier scans' "no return" count as open space again.

use crate::geometry::RangeLimits;

/// Which beams of the scans seen so far have returned at least once.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct BlindBeams {
    /// Per beam index, whether it has returned.
    returned: Vec<bool>,
    /// Beams that have not.
    blind: usize,
}

impl BlindBeams {
    /// Nothing seen yet: no beam is known to be blind.
    pub fn new() -> Self {
        Self::default()
    }

    /// Takes one scan's ranges: every beam that returned within `limits` can see. A scan with
    /// another number of beams than the scans before starts the count over (another sensor, or
    /// another resolution).
    pub fn observe(&mut self, ranges: &[f64], limits: RangeLimits) {
        if ranges.len() != self.returned.len() {
            self.returned = vec![false; ranges.len()];
            self.blind = ranges.len();
        }
        for (seen, &r) in self.returned.iter_mut().zip(ranges) {
            if !*seen && limits.is_valid(r) {
                *seen = true;
                self.blind -= 1;
            }
        }
    }

    /// Whether beam `k` of a scan of `beams` beams has never returned. False for a scan of
    /// another size than those observed: nothing is known of its beams.
    pub fn is_blind(&self, k: usize, beams: usize) -> bool {
        beams == self.returned.len() && self.returned.get(k).is_some_and(|seen| !seen)
    }

    /// How many beams have never returned (of the scans of the size last observed).
    pub fn count(&self) -> usize {
        self.blind
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIMITS: RangeLimits = RangeLimits { min: 0.05, max: 10.0 };

    #[test]
    fn a_beam_is_blind_until_it_returns() {
        let mut blind = BlindBeams::new();
        assert!(!blind.is_blind(0, 4), "nothing observed: nothing known");
        // Beam 0 returns, beam 1 reads the maximum range, beam 2 NaN, beam 3 zero.
        blind.observe(&[2.0, 10.0, f64::NAN, 0.0], LIMITS);
        assert_eq!(blind.count(), 3);
        assert!(!blind.is_blind(0, 4));
        assert!(blind.is_blind(1, 4) && blind.is_blind(2, 4) && blind.is_blind(3, 4));
        // Beam 1 returns once: it can see from then on, whatever it reads after.
        blind.observe(&[f64::INFINITY, 3.0, f64::NAN, 0.01], LIMITS);
        blind.observe(&[f64::INFINITY, 10.0, f64::NAN, 0.0], LIMITS);
        assert_eq!(blind.count(), 2);
        assert!(!blind.is_blind(0, 4) && !blind.is_blind(1, 4), "returned once");
        assert!(blind.is_blind(2, 4) && blind.is_blind(3, 4), "0.01 is below the minimum range");
    }

    #[test]
    fn another_scan_size_starts_over_and_is_not_judged() {
        let mut blind = BlindBeams::new();
        blind.observe(&[10.0, 10.0], LIMITS);
        assert!(blind.is_blind(1, 2));
        assert!(!blind.is_blind(1, 3), "a scan of three beams is not the one observed");
        blind.observe(&[1.0, 10.0, 1.0], LIMITS);
        assert_eq!(blind.count(), 1);
        assert!(blind.is_blind(1, 3) && !blind.is_blind(0, 3) && !blind.is_blind(2, 3));
        assert!(!blind.is_blind(7, 3), "beyond the scan");
    }
}
