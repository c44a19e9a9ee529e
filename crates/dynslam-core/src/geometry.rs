//! Poses and the transform of a scan's beams into the global frame (Eq. 1 of the paper).

use nalgebra::{Isometry2, Point2, Vector2};

use crate::error::{finite, CoreError, Result};

/// A planar pose [x y θ]: position in metres, heading in radians.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Pose2 {
    /// x in metres.
    pub x: f64,
    /// y in metres.
    pub y: f64,
    /// Heading in radians, counter-clockwise from the x axis.
    pub theta: f64,
}

impl Pose2 {
    /// A pose from its three components.
    pub const fn new(x: f64, y: f64, theta: f64) -> Self {
        Self { x, y, theta }
    }

    /// The same pose, or an error naming the first non-finite component.
    pub fn checked(self, name: &str) -> Result<Self> {
        finite(&format!("{name}.x"), self.x)?;
        finite(&format!("{name}.y"), self.y)?;
        finite(&format!("{name}.theta"), self.theta)?;
        Ok(self)
    }

    /// The pose as a nalgebra isometry.
    pub fn isometry(&self) -> Isometry2<f64> {
        Isometry2::new(Vector2::new(self.x, self.y), self.theta)
    }

    /// Position as a point.
    pub fn position(&self) -> Point2<f64> {
        Point2::new(self.x, self.y)
    }

    /// `self ∘ other`: `other` expressed in the frame of `self`, taken to the global frame.
    pub fn compose(&self, other: &Pose2) -> Pose2 {
        let (s, c) = self.theta.sin_cos();
        Pose2 {
            x: self.x + c * other.x - s * other.y,
            y: self.y + s * other.x + c * other.y,
            theta: wrap_angle(self.theta + other.theta),
        }
    }
}

/// Wraps an angle to (-π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut w = rem_euclid_tau(a);
    if w > std::f64::consts::PI {
        w -= two_pi;
    }
    w
}

/// `a.rem_euclid(TAU)`, bit for bit, without the call to `fmod` when |a| < 2π: there `a % 2π` is
/// `a` itself, and most angles the free-space test wraps (a bearing less a heading) lie there.
pub fn rem_euclid_tau(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let r = if a.abs() < two_pi { a } else { a % two_pi };
    if r < 0.0 {
        r + two_pi
    } else {
        r
    }
}

/// Largest error (rad) of [`bearing`] against `y.atan2(x)`.
pub const BEARING_ERROR: f64 = 2e-8;

/// `y.atan2(x)` within [`BEARING_ERROR`] for finite `x`, `y` not both zero (0 for the origin,
/// NaN for non-finite input), at a fraction of libm's cost: the free-space test takes one
/// bearing per point and scan asked, and beams lie milliradians apart, so the last digits of
/// the library's answer decide nothing. The polynomial is Abramowitz & Stegun 4.4.49
/// (|error| <= 2e-8 on [0, 1]), on the octant the arguments are folded into.
pub fn bearing(x: f64, y: f64) -> f64 {
    const C: [f64; 8] = [
        -0.333_331_452_8,
        0.199_935_508_5,
        -0.142_088_994_4,
        0.106_562_639_3,
        -0.075_289_640_0,
        0.042_909_613_8,
        -0.016_165_736_7,
        0.002_866_225_7,
    ];
    let (ax, ay) = (x.abs(), y.abs());
    let (small, large) = if ay > ax { (ax, ay) } else { (ay, ax) };
    if large == 0.0 {
        return 0.0;
    }
    let t = small / large;
    let t2 = t * t;
    let poly = C.iter().rev().fold(0.0, |acc, &c| acc * t2 + c);
    let mut a = t + t * t2 * poly;
    if ay > ax {
        a = std::f64::consts::FRAC_PI_2 - a;
    }
    if x < 0.0 {
        a = std::f64::consts::PI - a;
    }
    if y.is_sign_negative() {
        -a
    } else {
        a
    }
}

/// `v.floor() as i64`, bit for bit for every `v` (saturating, NaN to 0), without the call to
/// `floor` that baseline x86-64 (no SSE4.1) makes of it.
pub fn floor_to_i64(v: f64) -> i64 {
    // The cast truncates towards zero (and saturates); below zero a fractional part makes the
    // truncation one too high. Saturated at i64::MIN it stays there, as the floor's cast does.
    let t = v as i64;
    if (t as f64) > v {
        t.saturating_sub(1)
    } else {
        t
    }
}

/// The interval of ranges a lidar reports as real returns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangeLimits {
    /// Shortest valid range; returns at or below it (and at or below 0) are invalid.
    pub min: f64,
    /// Maximum range; returns at or above it mean "no return".
    pub max: f64,
}

impl RangeLimits {
    /// Whether a single range is a real return.
    pub fn is_valid(&self, r: f64) -> bool {
        r.is_finite() && r > 0.0 && r > self.min && r < self.max
    }
}

/// The valid returns of one scan as points, with the beams they came from.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ScanPoints {
    /// The points, in the frame of the pose they were transformed with.
    pub points: Vec<Point2<f64>>,
    /// For each point, the index of its beam in the scan.
    pub beams: Vec<usize>,
    /// How many beams were dropped as invalid (at/above max range, <= 0, NaN, inf).
    pub invalid: usize,
}

/// Transforms the valid beams of a scan into the global frame with the laser `pose`:
/// x = x' + r cos(θ + φ), y = y' + r sin(θ + φ) (Eq. 1 of the paper).
///
/// Invalid returns are dropped before any geometry and counted in [`ScanPoints::invalid`].
pub fn scan_to_global(
    ranges: &[f64],
    angles: &[f64],
    pose: Pose2,
    limits: RangeLimits,
) -> Result<ScanPoints> {
    if ranges.len() != angles.len() {
        return Err(CoreError::LengthMismatch {
            what: "scan",
            left_name: "ranges",
            left: ranges.len(),
            right_name: "angles",
            right: angles.len(),
        });
    }
    let pose = pose.checked("pose")?;
    if limits.min.is_nan() || limits.max.is_nan() {
        return Err(CoreError::NotFinite { field: "range limits".into(), value: f64::NAN });
    }
    let mut out = ScanPoints {
        points: Vec::with_capacity(ranges.len()),
        beams: Vec::with_capacity(ranges.len()),
        invalid: 0,
    };
    for (beam, (&r, &phi)) in ranges.iter().zip(angles).enumerate() {
        if !limits.is_valid(r) || !phi.is_finite() {
            out.invalid += 1;
            continue;
        }
        let a = pose.theta + phi;
        out.points.push(Point2::new(pose.x + r * a.cos(), pose.y + r * a.sin()));
        out.beams.push(beam);
    }
    Ok(out)
}

/// Beam directions of a scan layout, kept so that scans of the same lidar are transformed with
/// two products a beam instead of a sine and a cosine (cos(θ+φ) = cos θ cos φ − sin θ sin φ).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BeamDirections {
    angles: Vec<f64>,
    cos: Vec<f64>,
    sin: Vec<f64>,
}

impl BeamDirections {
    /// The directions of `angles`, reusing these if the angles are the same.
    pub fn update(&mut self, angles: &[f64]) {
        if self.angles.as_slice() != angles {
            self.angles = angles.to_vec();
            self.cos = angles.iter().map(|a| a.cos()).collect();
            self.sin = angles.iter().map(|a| a.sin()).collect();
        }
    }

    /// [`scan_to_global`] for a scan with these beam angles.
    pub fn to_global(&self, ranges: &[f64], pose: Pose2, limits: RangeLimits) -> Result<ScanPoints> {
        if ranges.len() != self.angles.len() {
            return Err(CoreError::LengthMismatch {
                what: "scan",
                left_name: "ranges",
                left: ranges.len(),
                right_name: "angles",
                right: self.angles.len(),
            });
        }
        let pose = pose.checked("pose")?;
        if limits.min.is_nan() || limits.max.is_nan() {
            return Err(CoreError::NotFinite { field: "range limits".into(), value: f64::NAN });
        }
        let (st, ct) = pose.theta.sin_cos();
        let mut out = ScanPoints { points: Vec::with_capacity(ranges.len()), beams: Vec::with_capacity(ranges.len()), invalid: 0 };
        for (beam, &r) in ranges.iter().enumerate() {
            let (c, s) = (self.cos[beam], self.sin[beam]);
            if !limits.is_valid(r) || !c.is_finite() || !s.is_finite() {
                out.invalid += 1;
                continue;
            }
            out.points.push(Point2::new(pose.x + r * (ct * c - st * s), pose.y + r * (st * c + ct * s)));
            out.beams.push(beam);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIMITS: RangeLimits = RangeLimits { min: 0.0, max: 10.0 };

    proptest::proptest! {
        /// Any direction at any scale (from micrometres to kilometres): within the bound of
        /// libm's atan2.
        #[test]
        fn bearing_agrees_with_atan2(angle in -4.0f64..4.0, exponent in -6.0f64..4.0, squash in 0.0f64..1.0) {
            let r = 10f64.powf(exponent);
            // Directions near the axes and the diagonals too, where the octants meet.
            let a = if squash < 0.1 { (angle / std::f64::consts::FRAC_PI_4).round() * std::f64::consts::FRAC_PI_4 + (squash - 0.05) * 1e-9 } else { angle };
            let (x, y) = (r * a.cos(), r * a.sin());
            proptest::prop_assert!(wrap_angle(bearing(x, y) - y.atan2(x)).abs() <= BEARING_ERROR, "({x}, {y}): {} vs {}", bearing(x, y), y.atan2(x));
        }
    }

    #[test]
    fn bearing_on_the_axes_and_at_the_origin() {
        for (x, y) in [(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0), (-1.0, -0.0), (1.0, -0.0), (2.0, 2.0), (-3.0, -3.0)] {
            assert!((bearing(x, y) - f64::atan2(y, x)).abs() <= BEARING_ERROR, "({x}, {y})");
        }
        assert_eq!(bearing(0.0, 0.0), 0.0);
        assert!(bearing(f64::NAN, 1.0).is_nan());
    }

    #[test]
    fn transform_matches_equation_one() {
        let pose = Pose2::new(1.0, 2.0, std::f64::consts::FRAC_PI_2);
        let out = scan_to_global(&[1.0, 2.0], &[0.0, std::f64::consts::FRAC_PI_2], pose, LIMITS)
            .expect("valid scan");
        assert_eq!(out.beams, vec![0, 1]);
        assert!((out.points[0] - Point2::new(1.0, 3.0)).norm() < 1e-12);
        assert!((out.points[1] - Point2::new(-1.0, 2.0)).norm() < 1e-12);
    }

    #[test]
    fn invalid_returns_are_dropped_and_counted() {
        let ranges = [f64::NAN, 0.0, -1.0, 10.0, 12.0, f64::INFINITY, 5.0];
        let angles = [0.0; 7];
        let out = scan_to_global(&ranges, &angles, Pose2::default(), LIMITS).expect("valid");
        assert_eq!(out.invalid, 6);
        assert_eq!(out.beams, vec![6]);
    }

    #[test]
    fn nan_pose_and_length_mismatch_are_errors() {
        let bad = Pose2::new(0.0, f64::NAN, 0.0);
        let err = scan_to_global(&[1.0], &[0.0], bad, LIMITS).unwrap_err();
        assert!(err.to_string().contains("pose.y"), "{err}");
        let err = scan_to_global(&[1.0, 2.0], &[0.0], Pose2::default(), LIMITS).unwrap_err();
        assert!(matches!(err, CoreError::LengthMismatch { .. }));
    }

    #[test]
    fn cached_directions_match_the_direct_transform() {
        let angles: Vec<f64> = (0..360).map(|i| (i as f64 - 180.0).to_radians()).collect();
        let ranges: Vec<f64> = (0..360).map(|i| if i % 7 == 0 { f64::NAN } else { 1.0 + (i as f64) * 0.02 }).collect();
        let pose = Pose2::new(3.0, -2.0, 2.5);
        let direct = scan_to_global(&ranges, &angles, pose, LIMITS).expect("valid");
        let mut dirs = BeamDirections::default();
        dirs.update(&angles);
        let cached = dirs.to_global(&ranges, pose, LIMITS).expect("valid");
        assert_eq!(direct.beams, cached.beams);
        assert_eq!(direct.invalid, cached.invalid);
        for (a, b) in direct.points.iter().zip(&cached.points) {
            assert!((a - b).norm() < 1e-12);
        }
        assert!(dirs.to_global(&ranges[..10], pose, LIMITS).is_err());
    }

    #[test]
    fn fast_wrap_and_floor_equal_the_library_ones_bit_for_bit() {
        let tau = std::f64::consts::TAU;
        let mut values = vec![0.0, -0.0, tau, -tau, 2.0 * tau, -2.0 * tau, 1e300, -1e300, 9.3e18, -9.3e18, 4.5e15, -4.5e15, 0.5, -0.5, -1.0, 3.0, -7.25];
        values.extend([f64::NAN, f64::INFINITY, f64::NEG_INFINITY, f64::MIN_POSITIVE, -f64::MIN_POSITIVE, i64::MIN as f64, i64::MAX as f64]);
        values.extend([tau.next_up(), tau.next_down(), (-tau).next_up(), (-tau).next_down()]);
        // A deterministic sweep over magnitudes and fractions.
        let mut x = 0.123_456_789f64;
        for i in 0..20_000 {
            x = (x * 3.987_654_321).fract();
            let v = (x - 0.5) * 10f64.powi(i % 22 - 4);
            values.extend([v, v.trunc(), v.trunc().next_up(), v.trunc().next_down()]);
        }
        for v in values {
            assert_eq!(rem_euclid_tau(v).to_bits(), v.rem_euclid(tau).to_bits(), "rem_euclid({v:e})");
            assert_eq!(floor_to_i64(v), v.floor() as i64, "floor({v:e})");
        }
    }

    #[test]
    fn compose_and_wrap() {
        let a = Pose2::new(1.0, 0.0, std::f64::consts::PI);
        let b = a.compose(&Pose2::new(1.0, 0.0, std::f64::consts::PI));
        assert!(b.x.abs() < 1e-12 && b.y.abs() < 1e-12 && b.theta.abs() < 1e-12);
        assert!((wrap_angle(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
    }
}
