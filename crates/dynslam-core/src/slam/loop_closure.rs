//! Which old keyframes a new one may close a loop with.
//!
//! A candidate is an old keyframe near the new one's estimated position with enough path in
//! between that the front end's local map no longer holds it: closing with a keyframe the local
//! map already contains would only repeat the front end's own constraint. Consecutive nearby
//! keyframes (one pass through the place) form one run, and each run gives one candidate, its
//! nearest keyframe: the run's keyframes around it make the map the new scan is matched against
//! ([`super::Slam`] does the match, with a wider window and a higher threshold than the front
//! end, and adds the result to the pose graph under a robust kernel).

/// A keyframe to try a loop closure with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    /// Index of the keyframe.
    pub keyframe: usize,
    /// Its distance from the new keyframe (m).
    pub distance: f64,
}

/// The candidates of keyframe `current`, nearest first, at most `max` of them.
///
/// `nearby` holds the keyframes within the search radius of `current` with their distances,
/// in increasing order of index (what [`super::spatial::GridIndex::within`] gives), and
/// `travelled(i)` is keyframe `i`'s path length from the start; a nearby keyframe is eligible if
/// at least `min_travel` of path lies between it and `current`. Eligible keyframes with
/// consecutive indices (gaps of up to two allowed) are one pass and give one candidate. The
/// work is linear in `nearby`, whatever the number of keyframes.
pub fn candidates(nearby: &[(usize, f64)], travelled: impl Fn(usize) -> Option<f64>, current: usize, min_travel: f64, max: usize) -> Vec<Candidate> {
    let Some(now) = travelled(current) else {
        return Vec::new();
    };
    let mut runs: Vec<Candidate> = Vec::new();
    let mut last_eligible: Option<usize> = None;
    for &(j, d) in nearby {
        let Some(then) = travelled(j) else {
            continue;
        };
        if j >= current || now - then < min_travel || d.is_nan() {
            continue;
        }
        let same_run = last_eligible.is_some_and(|k| j <= k + 3);
        if same_run {
            if let Some(run) = runs.last_mut() {
                if d < run.distance {
                    *run = Candidate { keyframe: j, distance: d };
                }
            }
        } else {
            runs.push(Candidate { keyframe: j, distance: d });
        }
        last_eligible = Some(j);
    }
    runs.sort_by(|a, b| a.distance.total_cmp(&b.distance));
    runs.truncate(max);
    runs
}

#[cfg(test)]
mod tests {
    use super::super::spatial::GridIndex;
    use super::*;
    use nalgebra::Point2;

    fn nearby(pos: &[Point2<f64>], current: usize, radius: f64) -> Vec<(usize, f64)> {
        let mut index = GridIndex::new(1.0);
        index.rebuild(pos.iter().copied());
        index.within(pos[current], radius)
    }

    #[test]
    fn one_candidate_per_pass_nearest_first() {
        // Out along x and back: the second pass is near the first.
        let mut pos = Vec::new();
        for i in 0..20 {
            pos.push(Point2::new(i as f64, 0.0));
        }
        for i in (0..20).rev() {
            pos.push(Point2::new(i as f64 + 0.3, 0.5));
        }
        let travelled: Vec<f64> = (0..40).map(|i| i as f64).collect();
        // Keyframe 35 is at x = 4.3: the first pass around x = 4, the second pass too recent.
        let near = nearby(&pos, 35, 2.0);
        let c = candidates(&near, |i| travelled.get(i).copied(), 35, 10.0, 5);
        assert_eq!(c.len(), 1, "{c:?}");
        assert_eq!(c[0].keyframe, 4);
        assert!(candidates(&near, |i| travelled.get(i).copied(), 35, 100.0, 5).is_empty());
        assert!(candidates(&near, |i| travelled.get(i).copied(), 99, 10.0, 5).is_empty());
        assert!(candidates(&near, |i| travelled.get(i).copied(), 35, 10.0, 0).is_empty());
    }

    #[test]
    fn candidates_stay_within_the_budget_however_many_passes() {
        // 200 passes along the same 40 m line, keyframes 0.25 m apart.
        let (passes, per) = (200, 160);
        let pos: Vec<Point2<f64>> = (0..passes * per).map(|i| Point2::new((i % per) as f64 * 0.25, 0.01 * (i / per) as f64)).collect();
        let travelled: Vec<f64> = (0..pos.len()).map(|i| i as f64 * 0.25).collect();
        let current = pos.len() - per / 2;
        let near = nearby(&pos, current, 5.0);
        assert!(near.len() < pos.len() / 2, "the index visits only the place");
        for budget in [1, 2, 5] {
            let c = candidates(&near, |i| travelled.get(i).copied(), current, 10.0, budget);
            assert_eq!(c.len(), budget, "{c:?}");
            assert!(c.windows(2).all(|w| w[0].distance <= w[1].distance));
        }
    }
}
