//! The realistic sensor model (`[lidar] noise = "realistic"`): what a real planar time-of-flight
//! scanner and a wheeled robot's odometry do to a log beyond the ideal model's exact geometry,
//! 1 cm Gaussian noise and exact poses.
//!
//! Sources, cited by name below (the numbers are not quoted from them unless the doc says "data
//! sheet"; where a number is ours, the doc says "engineering choice"):
//!
//! * SICK LD-OEM 1000 data sheet: statistical error about ±25 mm (1 σ), systematic error ±38 mm,
//!   angular resolution 0.125°-1.5°, a beam of finite divergence.
//! * Hokuyo UTM-30LX data sheet: accuracy ±30 mm from 0.1 to 10 m and ±50 mm from 10 to 30 m
//!   (the error grows with range).
//! * Ye & Borenstein 2002, "Characterization of a 2-D laser scanner for mobile robot obstacle
//!   negotiation" (SICK LMS 200): mixed pixels at depth discontinuities, range errors that depend
//!   on the angle of incidence and on the surface.
//! * Kneip et al. 2009, "Characterization of the compact Hokuyo URG-04LX 2D laser range scan
//!   sensor": range errors depend on the surface's colour and material and on incidence.
//! * Okubo et al. 2009, a characterisation of a Hokuyo scanner for mobile robots: noise and
//!   mixed pixels of the same kind on the small Hokuyo scanners.
//! * Pomerleau et al. 2012, "Noise characterization of depth sensors for surface inspections"
//!   (UTM-30LX among them): the noise grows with the angle of incidence.
//! * Foster et al. 2013, "VisAGGE: Visible angle grid for glass environments": glass returns
//!   mostly near normal incidence and otherwise comes and goes.
//! * Borenstein & Feng 1996, "Measurement and correction of systematic odometry errors in mobile
//!   robots" (UMBmark): systematic odometry errors from the wheels' diameters and the wheelbase.
//! * Thrun, Burgard & Fox 2005, "Probabilistic Robotics": the odometry motion model, errors in
//!   proportion to the distance travelled and the rotation.
//!
//! All randomness comes from the simulator's seeded generator, so a realistic run is as
//! reproducible for its seed as an ideal one.

use std::f64::consts::PI;

use nalgebra::Vector2;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::geometry::{wrap_angle, Pose2};

/// The constants of the realistic lidar model. [`Default`] is the model the simulator uses; the
/// fields are public so that a test or study can switch parts of it off.
#[derive(Debug, Clone, PartialEq)]
pub struct RealisticModel {
    // --- 1. Range noise -------------------------------------------------------------------
    /// Range noise σ at zero range and normal incidence (m). Engineering choice: with
    /// `sigma_per_m` it gives 16 mm at 5 m, 20 mm at 10 m and 36 mm at 30 m, the order of the
    /// LD-OEM 1000's 25 mm (1 σ) and of the UTM-30LX's ±30 mm / ±50 mm accuracy classes.
    pub sigma0: f64,
    /// Growth of the noise σ with range (m per m), the growth the UTM-30LX data sheet's two
    /// accuracy classes (and the characterisations above) show. Engineering choice of value.
    pub sigma_per_m: f64,
    /// The noise σ is multiplied by 1 / cos(incidence), the elongation of the spot on the
    /// surface (Ye & Borenstein 2002 and Pomerleau et al. 2012 both measure more noise at
    /// oblique incidence), capped at this factor (3 is reached at 70.5°; engineering choice).
    pub incidence_cap: f64,
    /// Largest noise σ (m), whatever the range and incidence (engineering choice).
    pub sigma_max: f64,
    /// σ of the systematic range offset drawn once per run (m): a calibration error of the
    /// scanner, clamped to `bias_max`. Engineering choice within the data sheet's systematic error.
    pub bias_std: f64,
    /// Bound of the systematic range offset (m): the LD-OEM 1000 data sheet's systematic ±38 mm.
    pub bias_max: f64,
    /// Range walk (m): dark surfaces read long, by `range_walk * (1 - reflectivity)`, as weak
    /// echoes cross a leading-edge detector's threshold late (surface dependence as in Kneip et
    /// al. 2009 and Ye & Borenstein 2002; 2 cm is an engineering choice).
    pub range_walk: f64,

    // --- 2. Beam spot and mixed pixels ------------------------------------------------------
    /// Full-angle beam divergence (rad). Time-of-flight scanners have spots a few milliradians
    /// wide (the LD-OEM 1000's data sheet gives its divergence and spot); 3 mrad is an
    /// engineering choice of that order.
    pub divergence: f64,
    /// Width of the beam at the exit window (m); the spot is `aperture + divergence * range`
    /// wide (engineering choice: 1 cm).
    pub aperture: f64,
    /// Sub-rays cast across the spot (odd, so that one is the beam's axis). Each is weighted by
    /// a Gaussian beam profile whose 1/e² radius is the spot's edge.
    pub sub_rays: usize,
    /// Sub-ray ranges further apart than this (m) are a depth discontinuity inside the spot
    /// (engineering choice: 5 cm, above the range noise).
    pub edge_gap: f64,
    /// A foreground and background closer than this (m) in depth give one merged echo: the
    /// mixed pixel, a range in between weighted by the energy each returns (Ye & Borenstein
    /// 2002's mixed pixels lie between the edge and the background). Engineering choice: 1 m,
    /// the order of a pulse's length.
    pub mix_depth: f64,
    /// Probability that the echoes merge into a mixed pixel even when further apart than
    /// `mix_depth` (the receiver's filtering smears them; engineering choice).
    pub far_mix_prob: f64,
    /// Otherwise the scanner reports the first echo that carries at least this fraction of the
    /// returned energy, else the strongest one (the foreground or the background; engineering
    /// choice).
    pub echo_fraction: f64,

    // --- 3. Angular jitter ------------------------------------------------------------------
    /// σ of each beam's direction about its nominal angle (rad): encoder and timing jitter.
    /// Engineering choice: 0.07°, below the LD-OEM 1000's finest 0.125° step.
    pub angle_jitter: f64,
    /// σ of a whole scan's angular offset (rad): the jitter of the revolution's start pulse
    /// (engineering choice: 0.02°, 5.6 µs at 10 Hz).
    pub scan_jitter: f64,

    // --- 4. Dropouts, reflectivity, incidence, glass -------------------------------------------
    /// Range (as a multiple of `range_max`) at which a white (0.9) target at normal incidence
    /// returns half the time. The return's energy goes as reflectivity × cos(incidence) /
    /// range², so a target of reflectivity ρ reaches `sqrt(ρ / 0.9)` of that range (a 10 %
    /// target a third of it, as data sheets' ranges for 10 % and 90 % targets roughly relate).
    /// Engineering choice: 2.5 (data sheets quote their maximum range with margin).
    pub white_range_factor: f64,
    /// How sharply the return probability falls around that range: p = 1 / (1 + (r / r50)^n)
    /// with n this (engineering choice).
    pub detection_sharpness: f64,
    /// Incidence (rad) from which beams start to drop out: 75° (Ye & Borenstein 2002 and
    /// Pomerleau et al. 2012 find returns unreliable at grazing incidence; engineering value).
    pub grazing_start: f64,
    /// Incidence (rad) at which no beam returns any more: 88° (engineering choice); the dropout
    /// probability grows linearly from `grazing_start`.
    pub grazing_end: f64,
    /// Default reflectivity of people (clothes; engineering choice, dark trousers are ~0.1,
    /// light clothes 0.5-0.8 in the near infrared).
    pub person_reflectivity: f64,
    /// Default reflectivity of carts (painted metal; engineering choice).
    pub cart_reflectivity: f64,
    /// Each scan, each glass segment's chance of returning from the pane itself is scaled by a
    /// factor drawn log-uniformly from this range, so that a pane comes and goes from scan to
    /// scan (reflections, smudges, sunlight; Foster et al. 2013). Engineering choice.
    pub glass_flicker: (f64, f64),
    /// Within this incidence (rad) of the pane's normal, glass returns from the pane with at
    /// least `glass_normal_return`: the specular reflection goes straight back (Foster et al.
    /// 2013). Engineering choice: 5°.
    pub glass_normal: f64,
    /// See `glass_normal` (engineering choice: 0.9).
    pub glass_normal_return: f64,
}

impl Default for RealisticModel {
    fn default() -> Self {
        Self {
            sigma0: 0.012,
            sigma_per_m: 0.0008,
            incidence_cap: 3.0,
            sigma_max: 0.15,
            bias_std: 0.015,
            bias_max: 0.038,
            range_walk: 0.02,
            divergence: 0.003,
            aperture: 0.01,
            sub_rays: 5,
            edge_gap: 0.05,
            mix_depth: 1.0,
            far_mix_prob: 0.3,
            echo_fraction: 0.3,
            angle_jitter: 0.07f64.to_radians(),
            scan_jitter: 0.02f64.to_radians(),
            white_range_factor: 2.5,
            detection_sharpness: 8.0,
            grazing_start: 75f64.to_radians(),
            grazing_end: 88f64.to_radians(),
            person_reflectivity: 0.3,
            cart_reflectivity: 0.5,
            glass_flicker: (0.1, 3.0),
            glass_normal: 5f64.to_radians(),
            glass_normal_return: 0.9,
        }
    }
}

/// A standard normal draw.
pub(crate) fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    StandardNormal.sample(rng)
}

/// The angle of incidence (0..π/2) of a beam of unit direction `dir` on a surface of unit
/// `normal`; 0 for a zero normal (a beam starting inside a solid).
pub fn incidence(dir: Vector2<f64>, normal: Vector2<f64>) -> f64 {
    if normal.norm() == 0.0 {
        return 0.0;
    }
    dir.dot(&normal).abs().min(1.0).acos()
}

impl RealisticModel {
    /// The range noise σ (m) at `range` (m) and `incidence` (rad).
    pub fn range_sigma(&self, range: f64, incidence: f64) -> f64 {
        let stretch = (1.0 / incidence.cos().abs().max(1e-9)).min(self.incidence_cap);
        ((self.sigma0 + self.sigma_per_m * range.max(0.0)) * stretch).min(self.sigma_max)
    }

    /// Probability that a beam on a surface at `range` (m) returns, given the effective
    /// reflectivity `rho` (reflectivity × the spot's fraction on it), `incidence` (rad) and the
    /// lidar's `range_max`; the spec's `dropout` comes on top.
    pub fn return_probability(&self, range: f64, rho: f64, incidence: f64, range_max: f64) -> f64 {
        let energy = rho * incidence.cos().max(0.0);
        if !(energy > 0.0 && range.is_finite()) {
            return 0.0;
        }
        let r50 = self.white_range_factor * range_max * (energy / 0.9).sqrt();
        let p = 1.0 / (1.0 + (range.max(0.0) / r50).powf(self.detection_sharpness));
        let span = (self.grazing_end - self.grazing_start).max(1e-9);
        let grazing = ((incidence - self.grazing_start) / span).clamp(0.0, 1.0);
        (p * (1.0 - grazing)).clamp(0.0, 1.0)
    }

    /// The range walk (m) of a return of effective reflectivity `rho`.
    pub fn walk(&self, rho: f64) -> f64 {
        self.range_walk * (1.0 - rho.clamp(0.0, 1.0))
    }

    /// The sub-rays across the spot: (position across it from -1 to 1, beam-profile weight).
    pub fn spot(&self) -> Vec<(f64, f64)> {
        let n = self.sub_rays.max(1);
        (0..n)
            .map(|j| {
                let u = if n == 1 { 0.0 } else { -1.0 + 2.0 * j as f64 / (n - 1) as f64 };
                (u, (-2.0 * u * u).exp())
            })
            .collect()
    }

    /// A glass pane's (pass, reflect) probabilities for a beam at `incidence` in a scan whose
    /// flicker factor for the pane is `flicker`: the chance of a return from the pane
    /// (1 - pass - reflect) is scaled by `flicker`, and near normal incidence raised to
    /// `glass_normal_return`; pass and reflect share the rest in the spec's proportion.
    pub fn glass(&self, pass: f64, reflect: f64, incidence: f64, flicker: f64) -> (f64, f64) {
        let mut back = ((1.0 - pass - reflect) * flicker).clamp(0.0, 1.0);
        if incidence < self.glass_normal {
            back = back.max(self.glass_normal_return);
        }
        let through = pass + reflect;
        if through <= 0.0 {
            return (0.0, 0.0);
        }
        let rest = 1.0 - back;
        (rest * pass / through, rest * reflect / through)
    }

    /// This scan's flicker factor of one glass segment.
    pub fn draw_flicker(&self, rng: &mut ChaCha8Rng) -> f64 {
        let (lo, hi) = self.glass_flicker;
        let (lo, hi) = (lo.max(1e-6).ln(), hi.max(lo.max(1e-6)).ln());
        (lo + (hi - lo) * rng.random::<f64>()).exp()
    }

    /// The run's systematic range offset (m).
    pub fn draw_bias(&self, rng: &mut ChaCha8Rng) -> f64 {
        (self.bias_std * gauss(rng)).clamp(-self.bias_max, self.bias_max)
    }
}

/// The odometry model of the logged poses: each increment of the true motion between scans is
/// logged with errors in proportion to it, integrated as a random walk (Thrun et al. 2005's
/// odometry model), on top of per-run systematic errors (Borenstein & Feng 1996). The numbers
/// make the typical wheeled robot the brief asks for: a few per cent of the distance travelled
/// and a few degrees per full turn. A stationary sensor does not drift.
#[derive(Debug, Clone, PartialEq)]
pub struct OdometryModel {
    /// σ of the run's scale error of distances (2 %: a wheel radius off by that much, e.g.
    /// tyre wear and load; engineering choice).
    pub scale_std: f64,
    /// σ of the run's scale error of rotations (1 %, 3.6° per full turn: an effective wheelbase
    /// off by that much, UMBmark's type A error; engineering choice).
    pub turn_scale_std: f64,
    /// σ of the run's heading drift per metre driven (rad/m; 0.05°/m: unequal wheel diameters,
    /// UMBmark's type B error, bend a straight run, 2° and 0.7 m sideways over 40 m;
    /// engineering choice).
    pub curvature_std: f64,
    /// Random walk of the distance (m/√m): σ of the distance error after 1 m driven; it grows
    /// with the square root of the distance (engineering choice: 1 cm).
    pub distance_walk: f64,
    /// Random walk of the heading with the distance driven (rad/√m; 0.1° after 1 m, 0.6° after
    /// 40 m: wheel slip, uneven floor; engineering choice).
    pub heading_walk_per_m: f64,
    /// Random walk of the heading with the rotation (rad/√rad; 1° after a full turn:
    /// slip in turns; engineering choice).
    pub heading_walk_per_rad: f64,
}

impl Default for OdometryModel {
    fn default() -> Self {
        Self {
            scale_std: 0.02,
            turn_scale_std: 0.01,
            curvature_std: 0.05f64.to_radians(),
            distance_walk: 0.01,
            heading_walk_per_m: 0.1f64.to_radians(),
            heading_walk_per_rad: 1f64.to_radians() / (2.0 * PI).sqrt(),
        }
    }
}

/// The logged pose of a run: integrates the true poses' increments with odometry errors.
#[derive(Debug, Clone, PartialEq)]
pub struct Odometry {
    model: OdometryModel,
    /// The run's distance scale (1 + error).
    scale: f64,
    /// The run's rotation scale (1 + error).
    turn_scale: f64,
    /// The run's heading drift per metre (rad/m).
    curvature: f64,
    /// The true pose of the last scan, None before the first.
    last_true: Option<Pose2>,
    /// The logged pose of the last scan.
    logged: Pose2,
}

/// `b` in the frame of `a`: a⁻¹ ∘ b.
pub fn between(a: &Pose2, b: &Pose2) -> Pose2 {
    let (s, c) = a.theta.sin_cos();
    let (dx, dy) = (b.x - a.x, b.y - a.y);
    Pose2::new(c * dx + s * dy, -s * dx + c * dy, wrap_angle(b.theta - a.theta))
}

impl Odometry {
    /// Draws the run's systematic errors (each clamped to 3 σ).
    pub fn new(model: OdometryModel, rng: &mut ChaCha8Rng) -> Self {
        let mut draw = |std: f64| std * gauss(rng).clamp(-3.0, 3.0);
        let scale = 1.0 + draw(model.scale_std);
        let turn_scale = 1.0 + draw(model.turn_scale_std);
        let curvature = draw(model.curvature_std);
        Self { model, scale, turn_scale, curvature, last_true: None, logged: Pose2::default() }
    }

    /// The logged pose for a scan at `truth`: the true pose for the first scan, then the last
    /// logged pose composed with the true increment as odometry would measure it.
    pub fn update(&mut self, truth: Pose2, rng: &mut ChaCha8Rng) -> Pose2 {
        let Some(last) = self.last_true.replace(truth) else {
            self.logged = truth;
            return truth;
        };
        let step = between(&last, &truth);
        let d = step.x.hypot(step.y);
        let turn = step.theta;
        if d == 0.0 && turn == 0.0 {
            return self.logged;
        }
        let m = &self.model;
        let along = d * self.scale + m.distance_walk * d.sqrt() * gauss(rng);
        let (ux, uy) = if d > 0.0 { (step.x / d, step.y / d) } else { (0.0, 0.0) };
        let dtheta = turn * self.turn_scale
            + self.curvature * d
            + m.heading_walk_per_m * d.sqrt() * gauss(rng)
            + m.heading_walk_per_rad * turn.abs().sqrt() * gauss(rng);
        self.logged = self.logged.compose(&Pose2::new(along * ux, along * uy, dtheta));
        self.logged
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn noise_grows_with_range_and_incidence_and_is_capped() {
        let m = RealisticModel::default();
        assert!((m.range_sigma(0.0, 0.0) - 0.012).abs() < 1e-12);
        assert!((m.range_sigma(10.0, 0.0) - 0.020).abs() < 1e-12);
        assert!(m.range_sigma(20.0, 0.0) > m.range_sigma(5.0, 0.0));
        assert!((m.range_sigma(5.0, 60f64.to_radians()) - 2.0 * m.range_sigma(5.0, 0.0)).abs() < 1e-9);
        assert!((m.range_sigma(5.0, PI / 2.0) - 3.0 * m.range_sigma(5.0, 0.0)).abs() < 1e-9);
        assert!(m.range_sigma(1e6, 1.5) <= m.sigma_max);
    }

    #[test]
    fn dark_far_and_grazing_returns_drop() {
        let m = RealisticModel::default();
        let p = |r: f64, rho: f64, inc_deg: f64| m.return_probability(r, rho, inc_deg.to_radians(), 30.0);
        assert!(p(5.0, 0.5, 0.0) > 0.999);
        assert!(p(20.0, 0.05, 0.0) < 0.4 && p(20.0, 0.9, 0.0) > 0.99);
        assert!(p(10.0, 0.05, 0.0) > p(20.0, 0.05, 0.0));
        assert!(p(5.0, 0.5, 80.0) < 0.7 && p(5.0, 0.5, 89.0) == 0.0);
        assert_eq!(p(5.0, 0.0, 0.0), 0.0);
        assert_eq!(p(f64::INFINITY, 0.5, 0.0), 0.0);
    }

    #[test]
    fn glass_probabilities_stay_a_distribution() {
        let m = RealisticModel::default();
        for (pass, reflect) in [(0.7, 0.2), (0.0, 0.0), (1.0, 0.0), (0.3, 0.7)] {
            for inc in [0.0, 0.5, 1.4] {
                for flicker in [0.1, 1.0, 3.0] {
                    let (p, r) = m.glass(pass, reflect, inc, flicker);
                    assert!(p >= 0.0 && r >= 0.0 && p + r <= 1.0 + 1e-12, "{p} {r}");
                }
            }
        }
        // Head on, the pane answers.
        let (p, r) = m.glass(0.7, 0.2, 0.0, 1.0);
        assert!((1.0 - p - r) >= 0.9 - 1e-12);
    }

    #[test]
    fn a_stationary_sensor_does_not_drift_and_the_first_pose_is_true() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut odo = Odometry::new(OdometryModel::default(), &mut rng);
        let p = Pose2::new(1.0, -2.0, -0.3);
        for _ in 0..100 {
            assert_eq!(odo.update(p, &mut rng), p);
        }
    }
}
