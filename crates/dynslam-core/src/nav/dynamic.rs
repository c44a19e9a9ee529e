//! Dynamic objects for the navigation map: their footprints, and a layer that remembers when
//! each was last seen so that objects not seen again expire.

use nalgebra::{Point2, Vector2};

use crate::error::{finite, Result};
use crate::nav::config::{finite_at_least, out_of_range};
use crate::detect::tracking::Track;

/// A moving object as the navigation map sees it: a disc with a constant velocity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DynamicFootprint {
    /// Centre (m, world frame) now.
    pub center: Point2<f64>,
    /// Radius (m) of the object's footprint.
    pub radius: f64,
    /// Velocity (m/s) from the tracker; zero for an object standing still.
    pub velocity: Vector2<f64>,
}

impl DynamicFootprint {
    /// A footprint of `radius` at `center`, moving at `velocity`.
    pub fn new(center: Point2<f64>, radius: f64, velocity: Vector2<f64>) -> Self {
        Self { center, radius, velocity }
    }

    /// The footprint of a track of the tracker: its position and velocity, with `radius`.
    pub fn from_track(track: &Track, radius: f64) -> Self {
        Self { center: track.predicted_position(0.0), radius, velocity: track.velocity() }
    }

    /// The centre `t` seconds from now at constant velocity.
    pub fn position_at(&self, t: f64) -> Point2<f64> {
        self.center + self.velocity * t
    }

    /// An error naming `objects[index].…` if a field is not finite or the radius is negative.
    pub fn validate(&self, index: usize) -> Result<()> {
        finite(&format!("objects[{index}].center.x"), self.center.x)?;
        finite(&format!("objects[{index}].center.y"), self.center.y)?;
        finite(&format!("objects[{index}].velocity.x"), self.velocity.x)?;
        finite(&format!("objects[{index}].velocity.y"), self.velocity.y)?;
        finite_at_least(&format!("objects[{index}].radius"), self.radius, 0.0, "a radius >= 0 m")?;
        Ok(())
    }
}

/// Largest number of predicted positions per object ([`prediction_times`]).
pub const MAX_PREDICTION_STEPS: usize = 1000;

/// The times `0, step, 2·step, …` up to `horizon` (both in s) at which an object's predicted
/// footprint is stamped; an error if either is not finite, `horizon < 0`, `step <= 0`, or there
/// would be more than [`MAX_PREDICTION_STEPS`] of them.
pub fn prediction_times(horizon_s: f64, step_s: f64) -> Result<Vec<f64>> {
    finite_at_least("horizon_s", horizon_s, 0.0, "a horizon >= 0 s")?;
    finite("step_s", step_s)?;
    if step_s <= 0.0 {
        return Err(out_of_range("step_s", step_s, "a step > 0 s"));
    }
    let steps = (horizon_s / step_s + 1e-9).floor();
    if steps >= MAX_PREDICTION_STEPS as f64 {
        return Err(out_of_range("step_s", step_s, &format!("at most {MAX_PREDICTION_STEPS} steps over the horizon")));
    }
    Ok((0..=steps as usize).map(|k| k as f64 * step_s).collect())
}

#[derive(Debug, Clone, PartialEq)]
struct Seen {
    id: u64,
    footprint: DynamicFootprint,
    stamp: f64,
}

/// The dynamic objects currently believed in, each with the stamp it was last seen at; an
/// object not seen for more than `expire_s` seconds is dropped.
#[derive(Debug, Clone, PartialEq)]
pub struct DynamicLayer {
    expire_s: f64,
    objects: Vec<Seen>,
}

impl DynamicLayer {
    /// An empty layer whose objects expire `expire_s` (finite, `>= 0`) seconds after they were
    /// last seen.
    pub fn new(expire_s: f64) -> Result<Self> {
        finite_at_least("expire_s", expire_s, 0.0, "a time >= 0 s")?;
        Ok(Self { expire_s, objects: Vec::new() })
    }

    /// Records that object `id` (e.g. a [`TrackId`](crate::detect::tracking::TrackId)'s number) was seen
    /// at `stamp` with `footprint`, replacing what was known of it.
    pub fn observe(&mut self, id: u64, stamp: f64, footprint: DynamicFootprint) -> Result<()> {
        finite("stamp", stamp)?;
        footprint.validate(self.objects.len())?;
        match self.objects.iter_mut().find(|o| o.id == id) {
            Some(o) => *o = Seen { id, footprint, stamp },
            None => self.objects.push(Seen { id, footprint, stamp }),
        }
        Ok(())
    }

    /// Drops the objects last seen more than `expire_s` before `now`; returns how many.
    pub fn expire(&mut self, now: f64) -> Result<usize> {
        finite("now", now)?;
        let before = self.objects.len();
        let limit = self.expire_s;
        self.objects.retain(|o| now - o.stamp <= limit);
        Ok(before - self.objects.len())
    }

    /// The footprints of the live objects at `now` (those not expired), each moved on at its
    /// velocity from when it was last seen.
    pub fn footprints(&self, now: f64) -> Result<Vec<DynamicFootprint>> {
        finite("now", now)?;
        Ok(self
            .objects
            .iter()
            .filter(|o| now - o.stamp <= self.expire_s)
            .map(|o| {
                let dt = (now - o.stamp).max(0.0);
                DynamicFootprint { center: o.footprint.position_at(dt), ..o.footprint }
            })
            .collect())
    }

    /// Number of objects held (expired ones included until [`expire`](Self::expire)).
    pub fn len(&self) -> usize {
        self.objects.len()
    }

    /// Whether no object is held.
    pub fn is_empty(&self) -> bool {
        self.objects.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn objects_not_seen_again_expire_and_others_move_on() {
        let mut layer = DynamicLayer::new(1.0).expect("valid");
        let a = DynamicFootprint::new(Point2::new(0.0, 0.0), 0.3, Vector2::new(1.0, 0.0));
        let b = DynamicFootprint::new(Point2::new(5.0, 0.0), 0.3, Vector2::zeros());
        layer.observe(1, 0.0, a).expect("valid");
        layer.observe(2, 0.0, b).expect("valid");
        layer.observe(2, 1.5, b).expect("valid");
        let now = layer.footprints(0.5).expect("finite");
        assert_eq!(now.len(), 2);
        assert!((now[0].center.x - 0.5).abs() < 1e-12, "moved on at its velocity");
        assert_eq!(layer.footprints(1.6).expect("finite").len(), 1, "object 1 too old");
        assert_eq!(layer.expire(1.6), Ok(1));
        assert_eq!(layer.len(), 1);
        assert!(layer.expire(f64::NAN).is_err());
        assert!(DynamicLayer::new(-1.0).is_err());
        let bad = DynamicFootprint::new(Point2::new(f64::NAN, 0.0), 0.3, Vector2::zeros());
        let err = layer.observe(3, 2.0, bad).expect_err("NaN centre");
        assert!(err.to_string().contains("center.x"), "{err}");
    }

    #[test]
    fn prediction_times_are_checked() {
        assert_eq!(prediction_times(1.0, 0.5), Ok(vec![0.0, 0.5, 1.0]));
        assert_eq!(prediction_times(0.0, 0.5), Ok(vec![0.0]));
        assert_eq!(prediction_times(0.3, 0.1).map(|t| t.len()), Ok(4));
        for (h, s, field) in [(f64::NAN, 0.1, "horizon_s"), (-1.0, 0.1, "horizon_s"), (1.0, 0.0, "step_s"), (1.0, f64::INFINITY, "step_s"), (1e6, 1e-3, "step_s")] {
            let err = prediction_times(h, s).expect_err("invalid");
            assert!(err.to_string().contains(field), "{err}");
        }
    }
}
