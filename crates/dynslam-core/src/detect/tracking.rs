//! Multi-object tracking of detected dynamic objects.
//!
//! Each scan the detector hands [`Tracker::update`] the centres of the dynamic objects it saw,
//! in the global frame, with the scan's stamp. The tracker keeps one constant-velocity Kalman
//! filter per object, pairs measurements with tracks by the optimal assignment of
//! [`crate::detect::assignment`], starts a tentative track for every measurement left over, confirms a
//! track once it has been seen often enough and deletes tracks that have not been seen for a
//! while. The planner reads confirmed tracks' predicted paths from [`Tracker::predictions`].
//!
//! # Model
//! State [x y vx vy] in metres and m/s, constant velocity driven by a random acceleration with
//! standard deviation [`TrackerConfig::accel_std`] on each axis, held constant over pieces of
//! [`ACCEL_HOLD_S`] = 0.2 s and independent from piece to piece. Up to 0.2 s between scans that
//! is the usual discrete white-noise-acceleration model (one acceleration per interval). Holding
//! one acceleration over a whole longer interval instead would let the velocity change by
//! `accel_std` · dt per scan, 1.8 m/s at 1.2 s: the filter would then trust the last two
//! positions alone, and in simulation the speed of a walker at 1 m/s came out with 0.21 m/s RMS
//! error at 1.2 s between scans (0.08 with the pieces). Pieces of 0.1 s smooth still more but
//! lose carts turning at 4.7 m/s².
//!
//! # Association
//! A track and a measurement may pair only if the squared Mahalanobis distance d² of the
//! innovation is within [`TrackerConfig::gate`] and its length within the hard cap
//! max([`TrackerConfig::max_gate_distance`], [`TrackerConfig::max_speed`] · dt), dt being the
//! time since the previous scan. The cost of a pair is d² + ln det S, the negative
//! log-likelihood up to a constant: with d² alone a track whose covariance has grown while
//! coasting would look close to everything and take measurements from well-localised tracks.
//!
//! A second, manoeuvre pass follows. A confirmed track that had a hit in the previous scan but
//! found nothing in its gate may take a measurement nobody took if it lies within a gate twice
//! as wide in Mahalanobis distance (and within the cap); its covariance is scaled up by
//! d² / gate first so that the filter follows the manoeuvre. Without this pass one missed gate
//! in a sharp turn or stop starts a tentative track on the object, whose wide velocity prior
//! then explains the object better than the old track does, and the object changes id (in
//! simulation: 4-40% of 90° turns at 2.4-4.7 m/s², with the pass none).
//!
//! # Life of a track
//! A track is born tentative from one measurement, with that measurement's position, zero
//! velocity and velocity standard deviation [`TrackerConfig::initial_velocity_std`]. It counts
//! one scan for every call of [`Tracker::update`], starting with 1 for the scan of its birth,
//! and one hit for every measurement it takes, its first included. It is confirmed as soon as it
//! has [`TrackerConfig::confirm_hits`] hits, which must happen within its first
//! [`TrackerConfig::confirm_window`] scans: a tentative track that can no longer make it (too
//! few scans left), or that has gone without a hit for longer than
//! [`TrackerConfig::tentative_max_coast`], is deleted. A confirmed track stays confirmed and is
//! deleted once it has gone without a hit for longer than [`TrackerConfig::max_coast`]. Ids are
//! never reused.

use std::fmt;

use nalgebra::{Cholesky, Matrix2, Matrix4, Matrix4x2, Point2, Vector2, Vector4, U2};
use serde::{Deserialize, Serialize};

use crate::detect::assignment::assign;
use crate::error::{finite, CoreError, Result};

/// Largest |coordinate| of a centre, in metres. No map is that large, and the bound (with
/// [`MAX_STAMP`] and the bounds of [`TrackerConfig::validate`]) keeps every product in the
/// filter finite, so no input can make a state NaN.
const MAX_COORD: f64 = 1e6;
/// Largest |stamp| in seconds; Unix time stays below it until the year 2286.
pub(crate) const MAX_STAMP: f64 = 1e10;
/// Most points one predicted path may have, so that a tiny step cannot exhaust memory.
const MAX_PREDICTION_STEPS: usize = 10_000;
/// How much wider the manoeuvre pass's gate on d² is than [`TrackerConfig::gate`]: 4 doubles
/// the Mahalanobis distance (6σ instead of 3σ at the default gate).
const MANOEUVRE_GATE_FACTOR: f64 = 4.0;
/// Longest time in seconds over which the model holds one acceleration; see the module docs.
pub const ACCEL_HOLD_S: f64 = 0.2;
/// m/s to km/h.
const KMH_PER_MS: f64 = 3.6;

/// The id of a track: unique within one [`Tracker`], starting at 1, never reused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct TrackId(pub u64);

impl fmt::Display for TrackId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0)
    }
}

/// Settings of the [`Tracker`]. Every field has a default, so a config file need only name the
/// fields it changes; unknown fields are an error.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackerConfig {
    /// Standard deviation of a detected centre on each axis, in metres. Default 0.08: lidar
    /// noise is about 1 cm, but a centre also jitters a few cm with a walker's gait and shifts
    /// as the visible side of an object changes.
    pub measurement_std: f64,
    /// Standard deviation of the acceleration on each axis, in m/s², held over each scan
    /// interval or [`ACCEL_HOLD_S`], whichever is shorter. Default 1.5. Lower values smooth the
    /// speed (at 10 Hz with 5 cm noise, 1.0 gives 5.4% RMS speed error for a 1.2 m/s walker
    /// against 6.9% for 1.5) and halve id switches where paths cross at 30-45°, but the gate of
    /// a hidden track then grows too slowly: a walker turning at 60°/s while hidden for 0.5 s
    /// comes back under a new id half the time with 1.0, never with 1.5.
    pub accel_std: f64,
    /// Gate on the squared Mahalanobis distance of the innovation (chi-square, 2 degrees of
    /// freedom). Default 9.21, which keeps 99% of true measurements.
    pub gate: f64,
    /// Hard cap in metres on the distance between a measurement and a track's predicted
    /// position, whatever the covariance says, at high scan rates. Default 1.5: a coasting
    /// track's covariance grows quickly, and this stops it from reaching across a room.
    pub max_gate_distance: f64,
    /// Fastest object to expect, in m/s; it widens the hard cap to `max_speed` · dt when scans
    /// are further apart than `max_gate_distance / max_speed` (0.43 s by default). Default 3.5
    /// (carts go up to 3 m/s). A new track has no velocity yet, so its second hit is as far
    /// from its prediction as the object moved: with a fixed 1.5 m cap, at 1.2 s between scans
    /// nothing faster than 1.25 m/s could ever be tracked.
    pub max_speed: f64,
    /// Hits that confirm a track. Default 3: sporadic false detections do not repeat at the
    /// same place three times, real objects do.
    pub confirm_hits: u32,
    /// Scans, counted from and including the scan of its birth, within which a track must reach
    /// `confirm_hits` hits or be deleted. At least `confirm_hits`. Default 4: one missed
    /// detection is forgiven while a track is young.
    pub confirm_window: u32,
    /// Seconds a confirmed track may go without a hit before it is deleted. Default 0.8, which
    /// rides out the usual occlusion of a walker behind another (0.5 s) at 10 Hz. At slow scan
    /// rates raise it above the scan interval, or every missed detection deletes the track.
    pub max_coast: f64,
    /// Seconds an unconfirmed track may go without a hit before it is deleted. Default 0.3. At
    /// 10 Hz that is three scans, so the window decides (`confirm_window` forgives one miss); at
    /// 0.3 s or more between scans a tentative track may not miss at all: with no velocity
    /// estimate yet its gate is wide, and after one miss it would collect clutter.
    pub tentative_max_coast: f64,
    /// Standard deviation of a new track's velocity on each axis, in m/s. Default 1.5: people
    /// walk at up to 1.8 m/s, carts reach 3 m/s.
    pub initial_velocity_std: f64,
    /// Seconds of hits, from a track's birth to its latest hit, before its velocity is reported
    /// ([`Track::velocity_known`]). Default 0.6: the time the filter takes to settle at 10 Hz
    /// with the default noise. A track is confirmed after 0.2 s, when its velocity rests on three
    /// centres that jitter by 8 cm; the filter's standard deviation on each axis is then
    /// 0.48 m/s, 0.28 after 0.4 s and 0.25 (its steady state, within 2 %) after 0.6 s. In
    /// simulation, reporting from confirmation on, the mean speed of walkers' short tracks came
    /// out up to 28 % off; after 0.4 s up to 24 %.
    pub velocity_settle: f64,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            measurement_std: 0.08,
            accel_std: 1.5,
            gate: 9.21,
            max_gate_distance: 1.5,
            max_speed: 3.5,
            confirm_hits: 3,
            confirm_window: 4,
            max_coast: 0.8,
            tentative_max_coast: 0.3,
            initial_velocity_std: 1.5,
            velocity_settle: 0.6,
        }
    }
}

impl TrackerConfig {
    /// Checks every field; the error names the first bad one.
    ///
    /// The upper bounds are far beyond any sensible value; they exist so that no accepted
    /// config can overflow the filter.
    pub fn validate(&self) -> Result<()> {
        range("measurement_std", self.measurement_std, 1e-4, 10.0)?;
        range("accel_std", self.accel_std, 0.0, 100.0)?;
        range("gate", self.gate, 1e-3, 1e4)?;
        range("max_gate_distance", self.max_gate_distance, 1e-3, 1e3)?;
        range("max_speed", self.max_speed, 1e-3, 1e3)?;
        range("confirm_hits", f64::from(self.confirm_hits), 1.0, 1000.0)?;
        range(
            "confirm_window",
            f64::from(self.confirm_window),
            f64::from(self.confirm_hits),
            1000.0,
        )?;
        range("max_coast", self.max_coast, 0.0, 1e6)?;
        range("tentative_max_coast", self.tentative_max_coast, 0.0, 1e6)?;
        range("initial_velocity_std", self.initial_velocity_std, 1e-3, 1e3)?;
        range("velocity_settle", self.velocity_settle, 0.0, 1e6)?;
        Ok(())
    }
}

/// `value` if it is finite and within [lo, hi], else an error naming `field`.
pub(crate) fn range(field: &str, value: f64, lo: f64, hi: f64) -> Result<f64> {
    finite(field, value)?;
    if (lo..=hi).contains(&value) {
        Ok(value)
    } else {
        Err(CoreError::OutOfRange {
            field: field.to_string(),
            value,
            expected: format!("between {lo} and {hi}"),
        })
    }
}

/// One tracked object: a constant-velocity Kalman filter and its bookkeeping.
///
/// Its state is at the stamp of the tracker's latest scan: predicted to it if the track had no
/// hit in that scan.
#[derive(Debug, Clone)]
pub struct Track {
    id: TrackId,
    /// [x y vx vy].
    x: Vector4<f64>,
    /// Covariance of `x`.
    p: Matrix4<f64>,
    hits: u32,
    /// Scans this track has been through, its birth scan included.
    scans: u32,
    confirmed: bool,
    velocity_known: bool,
    birth: f64,
    last_update: f64,
    /// The first measurement.
    start: Point2<f64>,
    /// Farthest a measurement has been from `start` (m).
    travel: f64,
}

impl Track {
    /// The track's id.
    pub fn id(&self) -> TrackId {
        self.id
    }

    /// Whether the track has been confirmed (see the module docs); tentative otherwise.
    pub fn confirmed(&self) -> bool {
        self.confirmed
    }

    /// Whether the velocity is settled enough to report: the track is confirmed and its hits
    /// span [`TrackerConfig::velocity_settle`] seconds. It stays so for the track's life.
    pub fn velocity_known(&self) -> bool {
        self.velocity_known
    }

    /// Estimated position in metres, global frame.
    pub fn position(&self) -> Point2<f64> {
        Point2::new(self.x[0], self.x[1])
    }

    /// Estimated velocity in m/s, global frame.
    pub fn velocity(&self) -> Vector2<f64> {
        Vector2::new(self.x[2], self.x[3])
    }

    /// Estimated speed in m/s.
    pub fn speed(&self) -> f64 {
        self.velocity().norm()
    }

    /// Estimated speed in km/h.
    pub fn speed_kmh(&self) -> f64 {
        self.speed() * KMH_PER_MS
    }

    /// Measurements this track has taken, the one it was born from included.
    pub fn hits(&self) -> u32 {
        self.hits
    }

    /// Farthest (m) a measurement of this track has been from its first one: what a walker
    /// covers and a wall fragment that jitters in place does not.
    pub fn travel(&self) -> f64 {
        self.travel
    }

    /// Stamp of the scan that started the track, in seconds.
    pub fn birth(&self) -> f64 {
        self.birth
    }

    /// Stamp of the track's latest hit, in seconds.
    pub fn last_update(&self) -> f64 {
        self.last_update
    }

    /// Covariance of the state [x y vx vy], in metres and m/s.
    pub fn covariance(&self) -> &Matrix4<f64> {
        &self.p
    }

    /// Position `horizon_s` seconds after the tracker's latest scan at constant velocity.
    /// A non-finite horizon gives a non-finite point.
    pub fn predicted_position(&self, horizon_s: f64) -> Point2<f64> {
        self.position() + self.velocity() * horizon_s
    }

    fn new(id: TrackId, z: Point2<f64>, stamp: f64, config: &TrackerConfig) -> Self {
        let r = config.measurement_std.powi(2);
        let v = config.initial_velocity_std.powi(2);
        Self {
            id,
            x: Vector4::new(z.x, z.y, 0.0, 0.0),
            p: Matrix4::from_diagonal(&Vector4::new(r, r, v, v)),
            hits: 1,
            scans: 1,
            confirmed: config.confirm_hits <= 1,
            velocity_known: config.confirm_hits <= 1 && config.velocity_settle <= 0.0,
            birth: stamp,
            last_update: stamp,
            start: z,
            travel: 0.0,
        }
    }

    /// Moves the state `dt >= 0` seconds on.
    fn predict(&mut self, dt: f64, accel_std: f64) {
        if dt <= 0.0 {
            return;
        }
        let mut f = Matrix4::identity();
        f[(0, 2)] = dt;
        f[(1, 3)] = dt;
        // n pieces of length h = dt / n, each with its own acceleration a_k, add Σ a_k h to the
        // velocity and Σ a_k h² (n - k - 1/2) to the position, whence per axis, with
        // q = accel_std² h: Q_vv = q dt, Q_pv = q dt²/2, Q_pp = q (dt³/3 - dt h²/12). With
        // n = 1 that is the discrete white-noise-acceleration Q, (h⁴/4, h³/2, h²) accel_std².
        // The formula is used with h = min(dt, ACCEL_HOLD_S) for any dt, not only whole n: Q
        // stays positive semi-definite (det = q² dt² (dt² - h²) / 12 >= 0) and varies smoothly.
        let h = dt.min(ACCEL_HOLD_S);
        let q = accel_std * accel_std * h;
        let (pp, pv, vv) = (q * (dt.powi(3) / 3.0 - dt * h * h / 12.0), q * dt * dt / 2.0, q * dt);
        #[rustfmt::skip]
        let q = Matrix4::new(
            pp, 0.0, pv, 0.0,
            0.0, pp, 0.0, pv,
            pv, 0.0, vv, 0.0,
            0.0, pv, 0.0, vv,
        );
        self.x = f * self.x;
        self.p = symmetric(f * self.p * f.transpose() + q);
    }

    /// Innovation of `z` and its covariance.
    fn innovation(&self, z: &Point2<f64>, r: f64) -> (Vector2<f64>, Matrix2<f64>) {
        let nu = z.coords - self.x.fixed_rows::<2>(0);
        let s = self.p.fixed_view::<2, 2>(0, 0) + Matrix2::from_diagonal_element(r);
        (nu, s)
    }

    /// The cost d² + ln det S of pairing with `z` and d², or `None` if `z` is outside the
    /// gate `gate` on d² or further than `cap` metres from the predicted position.
    fn gated_cost(&self, z: &Point2<f64>, r: f64, gate: f64, cap: f64) -> Option<(f64, f64)> {
        let (nu, s) = self.innovation(z, r);
        if nu.norm() > cap {
            return None;
        }
        let chol = Cholesky::<f64, U2>::new(s)?;
        let d2 = nu.dot(&chol.solve(&nu));
        let cost = d2 + chol.ln_determinant();
        // NaN fails both comparisons, so a degenerate value can never reach the assignment.
        (d2 <= gate && cost.is_finite()).then_some((cost, d2))
    }

    /// Takes measurement `z` at `stamp`, the state having been predicted to `stamp`.
    /// `inflate` > 1 scales the covariance up first, for a measurement taken in the manoeuvre
    /// pass.
    fn correct(&mut self, z: &Point2<f64>, stamp: f64, inflate: f64, config: &TrackerConfig) {
        let r = config.measurement_std.powi(2);
        if inflate > 1.0 {
            self.p *= inflate;
        }
        // A track with one hit still has the velocity it was born with (zero), so its position
        // is the first measurement and `stamp - last_update` the time between the two.
        let dt = stamp - self.last_update;
        let two_point_var = 2.0 * r / (dt * dt);
        if self.hits == 1 && dt > 0.0 && two_point_var < config.initial_velocity_std.powi(2) {
            // Two-point start: velocity from the two positions, unbiased and with the exact
            // covariance of a difference of two measurements. A Kalman update from the zero-
            // velocity prior would shrink the first speed towards zero, for a 1.2 m/s walker at
            // 10 Hz by a quarter (in simulation). The prior is kept only when it knows more than
            // the two points (dt under 0.075 s with the defaults).
            let v = (z.coords - self.x.fixed_rows::<2>(0)) / dt;
            self.x = Vector4::new(z.x, z.y, v.x, v.y);
            let c = r / dt;
            #[rustfmt::skip]
            let p = Matrix4::new(
                r, 0.0, c, 0.0,
                0.0, r, 0.0, c,
                c, 0.0, two_point_var, 0.0,
                0.0, c, 0.0, two_point_var,
            );
            self.p = p;
        } else {
            self.kalman_update(z, r);
        }
        self.hits = self.hits.saturating_add(1);
        self.last_update = stamp;
        self.travel = self.travel.max((z - self.start).norm());
        if self.hits >= config.confirm_hits {
            self.confirmed = true;
        }
        if self.confirmed && self.last_update - self.birth >= config.velocity_settle {
            self.velocity_known = true;
        }
    }

    fn kalman_update(&mut self, z: &Point2<f64>, r: f64) {
        let (nu, s) = self.innovation(z, r);
        // S = P_pos + r with r > 0 is positive definite; should rounding ever make it fail the
        // factorisation, the measurement is dropped rather than letting NaN into the state.
        let Some(chol) = Cholesky::<f64, U2>::new(s) else {
            return;
        };
        let ph: Matrix4x2<f64> = self.p.fixed_columns::<2>(0).into_owned();
        // K = P Hᵀ S⁻¹, computed as (S⁻¹ H P)ᵀ since S is symmetric.
        let k: Matrix4x2<f64> = chol.solve(&ph.transpose()).transpose();
        self.x += k * nu;
        // Joseph form: stays symmetric positive semi-definite despite rounding.
        let mut kh = Matrix4::zeros();
        kh.fixed_columns_mut::<2>(0).copy_from(&k);
        let i_kh = Matrix4::identity() - kh;
        self.p = symmetric(i_kh * self.p * i_kh.transpose() + k * k.transpose() * r);
    }

    /// Whether the track survives a scan at `stamp`, after that scan's hits.
    fn survives(&self, stamp: f64, config: &TrackerConfig) -> bool {
        let coast = stamp - self.last_update;
        if self.confirmed {
            return coast <= config.max_coast;
        }
        let scans_left = config.confirm_window.saturating_sub(self.scans);
        coast <= config.tentative_max_coast
            && self.hits.saturating_add(scans_left) >= config.confirm_hits
    }
}

/// (m + mᵀ) / 2: removes the asymmetry rounding leaves in a covariance.
fn symmetric(m: Matrix4<f64>) -> Matrix4<f64> {
    (m + m.transpose()) * 0.5
}

/// Tracks the dynamic objects of a sequence of scans.
#[derive(Debug, Clone)]
pub struct Tracker {
    config: TrackerConfig,
    tracks: Vec<Track>,
    next_id: u64,
    last_stamp: Option<f64>,
}

impl Tracker {
    /// A tracker with no tracks, or an error naming the bad field of `config`.
    pub fn new(config: TrackerConfig) -> Result<Self> {
        config.validate()?;
        Ok(Self { config, tracks: Vec::new(), next_id: 1, last_stamp: None })
    }

    /// The settings in use.
    pub fn config(&self) -> &TrackerConfig {
        &self.config
    }

    /// The live tracks, tentative and confirmed, in order of birth. Deleted tracks are gone.
    pub fn tracks(&self) -> &[Track] {
        &self.tracks
    }

    /// Drops every live track; ids go on counting, so a later track never reuses one.
    pub fn forget_tracks(&mut self) {
        self.tracks.clear();
    }

    /// Stamp of the latest scan, if any: the time the tracks' states are at.
    pub fn last_stamp(&self) -> Option<f64> {
        self.last_stamp
    }

    /// Takes one scan's detected centres (global frame, metres) at `stamp` (seconds) and returns,
    /// for each centre, the id of the track it updated or started.
    ///
    /// # Errors
    /// [`CoreError::NotFinite`] for a non-finite stamp or centre (naming `centers[i].x` or
    /// `.y`); [`CoreError::OutOfRange`] for a stamp earlier than the previous scan's (naming
    /// both), a |stamp| above 1e10 s or a |coordinate| above 1e6 m. On error nothing changes.
    pub fn update(&mut self, stamp: f64, centers: &[Point2<f64>]) -> Result<Vec<TrackId>> {
        range("stamp", stamp, -MAX_STAMP, MAX_STAMP)?;
        if let Some(prev) = self.last_stamp {
            if stamp < prev {
                return Err(CoreError::OutOfRange {
                    field: "stamp".into(),
                    value: stamp,
                    expected: format!("at or after the previous stamp {prev}"),
                });
            }
        }
        for (i, c) in centers.iter().enumerate() {
            range(&format!("centers[{i}].x"), c.x, -MAX_COORD, MAX_COORD)?;
            range(&format!("centers[{i}].y"), c.y, -MAX_COORD, MAX_COORD)?;
        }

        let dt = self.last_stamp.map_or(0.0, |prev| stamp - prev);
        for t in &mut self.tracks {
            t.predict(dt, self.config.accel_std);
            t.scans = t.scans.saturating_add(1);
        }

        let cfg = &self.config;
        let cap = cfg.max_gate_distance.max(cfg.max_speed * dt);
        // For each track, the measurement it takes and the covariance inflation to apply.
        let mut hit: Vec<Option<(usize, f64)>> = vec![None; self.tracks.len()];

        let all_tracks: Vec<usize> = (0..self.tracks.len()).collect();
        let all_centers: Vec<usize> = (0..centers.len()).collect();
        for (i, j, _) in self.pair(&all_tracks, centers, &all_centers, cfg.gate, cap)? {
            hit[i] = Some((j, 1.0));
        }

        // Manoeuvre pass. A confirmed track seen in the previous scan that found nothing in its
        // gate, while a measurement is left over close by, is most likely turning or braking
        // harder than the model allows; left alone, the measurement would start a tentative
        // track whose wide velocity prior explains the object better from then on, and the
        // object would change id. So such pairs get a second chance in a gate twice as wide
        // (in Mahalanobis distance), with the covariance scaled up by d² / gate so that the
        // filter follows the manoeuvre. Tracks that have been coasting are left out: their
        // object may be hidden, and a newcomer nearby must not be taken for it.
        let taken: Vec<bool> = {
            let mut taken = vec![false; centers.len()];
            hit.iter().flatten().for_each(|&(j, _)| taken[j] = true);
            taken
        };
        let manoeuvring: Vec<usize> = (0..self.tracks.len())
            .filter(|&i| {
                let t = &self.tracks[i];
                hit[i].is_none() && t.confirmed && Some(t.last_update) == self.last_stamp
            })
            .collect();
        let left: Vec<usize> = (0..centers.len()).filter(|&j| !taken[j]).collect();
        let wide = MANOEUVRE_GATE_FACTOR * cfg.gate;
        for (i, j, d2) in self.pair(&manoeuvring, centers, &left, wide, cap)? {
            hit[i] = Some((j, (d2 / cfg.gate).max(1.0)));
        }

        let mut ids: Vec<Option<TrackId>> = vec![None; centers.len()];
        for (t, h) in self.tracks.iter_mut().zip(hit) {
            if let Some((j, inflate)) = h {
                t.correct(&centers[j], stamp, inflate, &self.config);
                ids[j] = Some(t.id);
            }
        }
        let config = &self.config;
        self.tracks.retain(|t| t.survives(stamp, config));

        let mut out = Vec::with_capacity(centers.len());
        for (z, id) in centers.iter().zip(ids) {
            let id = match id {
                Some(id) => id,
                None => {
                    let id = TrackId(self.next_id);
                    self.next_id += 1;
                    self.tracks.push(Track::new(id, *z, stamp, &self.config));
                    id
                }
            };
            out.push(id);
        }
        self.last_stamp = Some(stamp);
        Ok(out)
    }

    /// Optimal pairs (track index, centre index, d²) among the tracks `rows` and the centres
    /// `cols` within the given gate and cap.
    fn pair(
        &self,
        rows: &[usize],
        centers: &[Point2<f64>],
        cols: &[usize],
        gate: f64,
        cap: f64,
    ) -> Result<Vec<(usize, usize, f64)>> {
        let r = self.config.measurement_std.powi(2);
        let m = cols.len();
        let mut cost = vec![f64::INFINITY; rows.len() * m];
        let mut d2 = vec![0.0; rows.len() * m];
        for (a, &i) in rows.iter().enumerate() {
            for (b, &j) in cols.iter().enumerate() {
                if let Some((c, d)) = self.tracks[i].gated_cost(&centers[j], r, gate, cap) {
                    cost[a * m + b] = c;
                    d2[a * m + b] = d;
                }
            }
        }
        let pairs = assign(&cost, rows.len(), m)?;
        Ok(pairs
            .into_iter()
            .enumerate()
            .filter_map(|(a, b)| b.map(|b| (rows[a], cols[b], d2[a * m + b])))
            .collect())
    }

    /// Where track `id` will be `horizon_s` seconds after the latest scan, at constant
    /// velocity; `None` if there is no such live track. A non-finite horizon gives a
    /// non-finite point.
    pub fn predict_track(&self, id: TrackId, horizon_s: f64) -> Option<Point2<f64>> {
        self.tracks.iter().find(|t| t.id == id).map(|t| t.predicted_position(horizon_s))
    }

    /// For the planner: each confirmed track's predicted positions at `step_s`, 2·`step_s`, …
    /// seconds after the latest scan, up to and including `horizon_s`.
    ///
    /// # Errors
    /// [`CoreError::OutOfRange`] naming `horizon_s` unless it is finite and >= 0, or `step_s`
    /// unless it is finite, > 0 and gives at most 10 000 points.
    pub fn predictions(
        &self,
        horizon_s: f64,
        step_s: f64,
    ) -> Result<Vec<(TrackId, Vec<Point2<f64>>)>> {
        finite("horizon_s", horizon_s)?;
        if horizon_s < 0.0 {
            return Err(CoreError::OutOfRange {
                field: "horizon_s".into(),
                value: horizon_s,
                expected: ">= 0".into(),
            });
        }
        finite("step_s", step_s)?;
        // A relative slack so that 2.0 / 0.1 counts 20 steps despite rounding.
        let steps = (horizon_s / step_s * (1.0 + 1e-9)).floor();
        if step_s <= 0.0 || steps > MAX_PREDICTION_STEPS as f64 {
            return Err(CoreError::OutOfRange {
                field: "step_s".into(),
                value: step_s,
                expected: format!(
                    "> 0 and at least horizon_s / {MAX_PREDICTION_STEPS} = {}",
                    horizon_s / MAX_PREDICTION_STEPS as f64
                ),
            });
        }
        // `steps` is a whole number in [0, MAX_PREDICTION_STEPS], so the cast is exact.
        let steps = steps as usize;
        Ok(self
            .tracks
            .iter()
            .filter(|t| t.confirmed)
            .map(|t| {
                let path = (1..=steps).map(|k| t.predicted_position(k as f64 * step_s)).collect();
                (t.id, path)
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    /// A target's true position at time t.
    type Path = dyn Fn(f64) -> Point2<f64>;

    fn tracker() -> Tracker {
        Tracker::new(TrackerConfig::default()).unwrap()
    }

    struct Noise {
        rng: ChaCha8Rng,
        normal: Normal<f64>,
    }

    impl Noise {
        fn new(seed: u64, std: f64) -> Self {
            Self { rng: ChaCha8Rng::seed_from_u64(seed), normal: Normal::new(0.0, std).unwrap() }
        }
        fn add(&mut self, p: Point2<f64>) -> Point2<f64> {
            p + Vector2::new(self.normal.sample(&mut self.rng), self.normal.sample(&mut self.rng))
        }
    }

    fn straight(speed: f64, heading: f64) -> impl Fn(f64) -> Point2<f64> {
        move |t| Point2::new(1.0, -2.0) + Vector2::new(heading.cos(), heading.sin()) * speed * t
    }

    /// A circle walked at `speed` turning at `rate` rad/s, with the sideways sway of a gait
    /// (`sway` metres at 2 Hz, one step per leg).
    fn curve(speed: f64, rate: f64, sway: f64) -> impl Fn(f64) -> Point2<f64> {
        move |t| {
            let a = rate * t;
            let r = speed / rate;
            let centre = Point2::new(r * a.sin(), r * (1.0 - a.cos()));
            let normal = Vector2::new(-a.sin(), a.cos());
            centre + normal * sway * (2.0 * std::f64::consts::TAU * t).sin()
        }
    }

    /// Tracks one target seen every scan; returns the ids it got and the speed after each scan.
    fn follow(
        path: &Path,
        dt: f64,
        scans: usize,
        noise: f64,
        seed: u64,
    ) -> (Vec<TrackId>, Vec<f64>) {
        let mut tr = tracker();
        let mut noise = Noise::new(seed, noise);
        let mut ids = Vec::new();
        let mut speeds = Vec::new();
        for k in 0..scans {
            let t = k as f64 * dt;
            let got = tr.update(t, &[noise.add(path(t))]).unwrap();
            assert_eq!(got.len(), 1);
            ids.push(got[0]);
            let track = tr.tracks().iter().find(|x| x.id() == got[0]).unwrap();
            speeds.push(track.speed());
        }
        (ids, speeds)
    }

    fn mean(v: &[f64]) -> f64 {
        v.iter().sum::<f64>() / v.len() as f64
    }

    fn rms(v: &[f64]) -> f64 {
        (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
    }

    #[test]
    fn config_defaults_serde_and_validation() {
        let d = TrackerConfig::default();
        d.validate().unwrap();
        assert_eq!(serde_json::from_str::<TrackerConfig>("{}").unwrap(), d);
        let c: TrackerConfig = serde_json::from_str(r#"{"gate": 5.99, "max_coast": 2.5}"#).unwrap();
        assert_eq!((c.gate, c.max_coast, c.confirm_hits), (5.99, 2.5, 3));
        let round: TrackerConfig =
            serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
        assert_eq!(round, c);
        let err = serde_json::from_str::<TrackerConfig>(r#"{"gait": 5.0}"#).unwrap_err();
        assert!(err.to_string().contains("gait"), "{err}");

        let bad = |f: fn(&mut TrackerConfig), field: &str| {
            let mut c = TrackerConfig::default();
            f(&mut c);
            let err = Tracker::new(c).unwrap_err();
            assert!(err.to_string().starts_with(field), "{field}: {err}");
        };
        bad(|c| c.measurement_std = 0.0, "measurement_std");
        bad(|c| c.accel_std = -1.0, "accel_std");
        bad(|c| c.gate = f64::NAN, "gate");
        bad(|c| c.max_gate_distance = f64::INFINITY, "max_gate_distance");
        bad(|c| c.max_speed = 0.0, "max_speed");
        bad(|c| c.confirm_hits = 0, "confirm_hits");
        bad(|c| c.confirm_window = 2, "confirm_window");
        bad(|c| c.max_coast = -0.1, "max_coast");
        bad(|c| c.tentative_max_coast = f64::NAN, "tentative_max_coast");
        bad(|c| c.initial_velocity_std = 0.0, "initial_velocity_std");
    }

    #[test]
    fn straight_walker_confirms_and_speed_converges() {
        let path = straight(1.2, 0.7);
        let mut tr = tracker();
        let mut noise = Noise::new(7, 0.05);
        for k in 0..3 {
            let ids = tr.update(k as f64 * 0.1, &[noise.add(path(k as f64 * 0.1))]).unwrap();
            assert_eq!(ids, vec![TrackId(1)]);
            assert_eq!(tr.tracks().len(), 1);
            // Confirmed on the third hit, not before.
            assert_eq!(tr.tracks()[0].confirmed(), k == 2, "scan {k}");
            assert_eq!(tr.tracks()[0].hits(), k + 1);
        }

        // With 5 cm noise at 10 Hz even the least-squares slope of 10 points has a standard
        // deviation of 4.6% of 1.2 m/s, so "within 5% at scan 10" holds for about half of all
        // runs whatever the filter. What is checked: no bias, a per-scan spread close to that
        // bound, and every run's speed within 5% once averaged over scans 10 to 30.
        let mut at_ten = Vec::new();
        for seed in 0..100 {
            let (ids, speeds) = follow(&path, 0.1, 30, 0.05, seed);
            assert!(ids.iter().all(|&i| i == TrackId(1)), "seed {seed}: id changed");
            at_ten.push(speeds[9] / 1.2 - 1.0);
            let avg = mean(&speeds[9..]);
            assert!((avg / 1.2 - 1.0).abs() < 0.05, "seed {seed}: mean speed {avg}");
        }
        assert!(mean(&at_ten).abs() < 0.01, "bias {}", mean(&at_ten));
        assert!(rms(&at_ten) < 0.08, "rms {}", rms(&at_ten));
    }

    #[test]
    fn curving_walker_keeps_id_and_speed() {
        // 1 m/s turning at 30°/s, with 3 cm of gait sway on top of the 5 cm noise.
        let path = curve(1.0, 30f64.to_radians(), 0.03);
        let mut errors = Vec::new();
        for seed in 0..50 {
            let (ids, speeds) = follow(&path, 0.1, 50, 0.05, seed);
            assert!(ids.iter().all(|&i| i == TrackId(1)), "seed {seed}: id changed");
            let avg = mean(&speeds[9..]);
            assert!((avg - 1.0).abs() < 0.1, "seed {seed}: mean speed {avg}");
            errors.extend(speeds[9..].iter().map(|s| s - 1.0));
        }
        assert!(rms(&errors) < 0.12, "rms {}", rms(&errors));
    }

    #[test]
    fn paper_rate_walker_and_cart_are_tracked() {
        // 1.2 s between scans. The cart moves 3.6 m before its second hit, beyond
        // max_gate_distance: the cap of max_speed * dt lets it through.
        for (speed, heading) in [(1.0, 0.3), (3.0, -2.0)] {
            let path = straight(speed, heading);
            for seed in 0..50 {
                let (ids, speeds) = follow(&path, 1.2, 30, 0.05, seed);
                assert!(ids.iter().all(|&i| i == TrackId(1)), "{speed} m/s seed {seed}");
                let avg = mean(&speeds[4..]);
                assert!((avg / speed - 1.0).abs() < 0.1, "{speed} m/s seed {seed}: {avg}");
            }
        }
        let (_, speeds) = follow(&straight(1.0, 0.3), 1.2, 3, 0.05, 1);
        // The two-point start gives the speed from the second scan on.
        assert!((speeds[1] - 1.0).abs() < 0.15, "second-scan speed {}", speeds[1]);
    }

    /// Walks at `speed` along +x until t = 3 s, then over `span` seconds either turns 90° left
    /// on a circle or brakes evenly to a stop.
    fn manoeuvre(speed: f64, span: f64, stop: bool) -> impl Fn(f64) -> Point2<f64> {
        move |t| {
            let u = t - 3.0;
            if u < 0.0 {
                return Point2::new(speed * u, 0.0);
            }
            if stop {
                let u = u.min(span);
                return Point2::new(speed * u - 0.5 * speed / span * u * u, 0.0);
            }
            let r = speed * span / std::f64::consts::FRAC_PI_2;
            if u < span {
                let a = speed * u / r;
                return Point2::new(r * a.sin(), r * (1.0 - a.cos()));
            }
            Point2::new(r, r + speed * (u - span))
        }
    }

    #[test]
    fn sharp_manoeuvres_keep_their_ids() {
        // (scan interval, speed, span, stop): a walker turning a corner in 0.5 s (4.7 m/s²), a
        // walker stopping dead in 0.3 s (6 m/s²), a cart braking from 3 m/s in 1 s, at 0.5 s a
        // cart turning in 1 s, and at the paper's 1.2 s a walker at 1.8 m/s turning in 0.5 s, a
        // cart turning in 2 s (2.4 m/s²) and one stopping in 0.5 s. (A cart turning in 1 s at
        // 1.2 s between scans, 4.7 m/s², is lost in about 2% of runs.)
        let cases = [
            (0.1, 1.5, 0.5, false),
            (0.1, 1.8, 0.3, true),
            (0.1, 3.0, 1.0, true),
            (0.5, 3.0, 1.0, false),
            (1.2, 1.8, 0.5, false),
            (1.2, 3.0, 2.0, false),
            (1.2, 3.0, 0.5, true),
        ];
        for (dt, speed, span, stop) in cases {
            let path = manoeuvre(speed, span, stop);
            for seed in 0..40 {
                let (ids, _) = follow(&path, dt, (8.0 / dt) as usize, 0.05, seed);
                assert!(
                    ids.iter().all(|&i| i == TrackId(1)),
                    "dt {dt} speed {speed} span {span} stop {stop} seed {seed}: {ids:?}"
                );
            }
        }
    }

    #[test]
    fn newcomer_next_to_a_hidden_track_gets_its_own_id() {
        // The manoeuvre pass is for tracks seen in the previous scan only: a person stepping out
        // 0.8 m from where a hidden walker should be is not taken for the walker.
        let path = straight(1.2, 0.0);
        let mut tr = tracker();
        let mut noise = Noise::new(5, 0.05);
        for k in 0..20 {
            let t = k as f64 * 0.1;
            assert_eq!(tr.update(t, &[noise.add(path(t))]).unwrap(), vec![TrackId(1)]);
        }
        tr.update(2.0, &[]).unwrap();
        tr.update(2.1, &[]).unwrap();
        let ids = tr.update(2.2, &[path(2.2) + Vector2::new(0.0, 0.8)]).unwrap();
        assert_eq!(ids, vec![TrackId(2)]);
        let walker = tr.tracks().iter().find(|t| t.id() == TrackId(1)).unwrap();
        assert_eq!(walker.hits(), 20);
        // The walker comes back on its path and is recognised.
        let ids =
            tr.update(2.3, &[noise.add(path(2.3)), path(2.3) + Vector2::new(0.0, 0.8)]).unwrap();
        assert_eq!(ids, vec![TrackId(1), TrackId(2)]);
    }

    /// Two walkers at 1.2 m/s whose straight paths cross at `angle_deg` at t = 2 s; returns
    /// whether each scan's ids matched the first scan's wherever the walkers were at least
    /// `clear` metres apart.
    fn cross(angle_deg: f64, seed: u64, clear: f64) -> bool {
        let half = angle_deg.to_radians() / 2.0;
        let a =
            move |t: f64| Point2::origin() + Vector2::new(half.cos(), half.sin()) * 1.2 * (t - 2.0);
        let b = move |t: f64| {
            Point2::origin() + Vector2::new(half.cos(), -half.sin()) * 1.2 * (t - 2.0)
        };
        let mut tr = tracker();
        let mut noise = Noise::new(seed, 0.05);
        let mut first = None;
        let mut kept = true;
        for k in 0..40 {
            let t = k as f64 * 0.1;
            let ids = tr.update(t, &[noise.add(a(t)), noise.add(b(t))]).unwrap();
            let first = *first.get_or_insert((ids[0], ids[1]));
            if (a(t) - b(t)).norm() >= clear {
                kept &= (ids[0], ids[1]) == first;
            }
        }
        assert_eq!(tr.tracks().len(), 2, "{angle_deg}° seed {seed}");
        kept
    }

    #[test]
    fn crossing_targets_keep_their_ids() {
        // 0.3 m is 4 sigma of the difference of two measurements: closer than that, which
        // track takes which measurement is a coin toss, not an id switch. Outside it the ids
        // must hold, before the crossing and after.
        for seed in 0..50 {
            assert!(cross(90.0, seed, 0.3), "90° seed {seed}");
        }
        // At 45° the walkers' predictions part by only 0.09 m a scan, and a wrong pairing near
        // the crossing can bend both velocities far enough to swap the tracks for good: 6 of
        // these 100 runs do (10 with greedy nearest-first pairing). A guard against collapse.
        let switched = (0..100).filter(|&seed| !cross(45.0, seed, 0.3)).count();
        assert!(switched <= 10, "{switched} of 100 runs switched at 45°");
    }

    #[test]
    fn pairs_by_optimal_assignment_not_nearest_first() {
        // Two standing people 0.3 m apart, then both step left: A to -0.2, B to 0.1. The pair
        // closest of all is A with 0.1, but taking it leaves B nothing within its gate; the
        // optimal assignment pairs both.
        let mut tr = tracker();
        for k in 0..10 {
            let ids =
                tr.update(k as f64 * 0.1, &[Point2::new(0.0, 0.0), Point2::new(0.3, 0.0)]).unwrap();
            assert_eq!(ids, vec![TrackId(1), TrackId(2)]);
        }
        let ids = tr.update(1.0, &[Point2::new(0.1, 0.0), Point2::new(-0.2, 0.0)]).unwrap();
        assert_eq!(ids, vec![TrackId(2), TrackId(1)]);
    }

    #[test]
    fn sporadic_false_detection_is_never_confirmed() {
        let path = straight(1.2, 0.0);
        let mut tr = tracker();
        let mut noise = Noise::new(3, 0.05);
        let mut ghost = None;
        for k in 0..30 {
            let t = k as f64 * 0.1;
            let mut centers = vec![noise.add(path(t))];
            if k == 15 {
                centers.push(Point2::new(6.0, 4.0));
            }
            let ids = tr.update(t, &centers).unwrap();
            assert_eq!(ids[0], TrackId(1));
            if k == 15 {
                assert_eq!(ids[1], TrackId(2), "the false detection starts a track");
                ghost = Some(ids[1]);
            }
            if let Some(g) = ghost {
                if let Some(track) = tr.tracks().iter().find(|x| x.id() == g) {
                    assert!(!track.confirmed(), "scan {k}");
                    assert!(k <= 17, "still there at scan {k}");
                }
            }
        }
        assert_eq!(tr.tracks().len(), 1);
        assert_eq!(tr.tracks()[0].id(), TrackId(1));
    }

    #[test]
    fn occluded_target_keeps_its_id_then_coasts_out() {
        let path = straight(1.2, 2.0);
        for seed in 0..30 {
            let mut tr = tracker();
            let mut noise = Noise::new(seed, 0.05);
            for k in 0..40 {
                let t = k as f64 * 0.1;
                // Hidden for 0.5 s (scans 20 to 24), then gone for good after scan 30.
                let seen = !(20..25).contains(&k) && k <= 30;
                let centers = if seen { vec![noise.add(path(t))] } else { vec![] };
                let ids = tr.update(t, &centers).unwrap();
                if seen {
                    assert_eq!(ids, vec![TrackId(1)], "seed {seed} scan {k}");
                }
                // Deleted once more than max_coast = 0.8 s have passed since scan 30 (scan 38
                // is the boundary itself, where rounding of the stamps decides).
                if k != 38 {
                    let alive = k < 38;
                    assert_eq!(tr.tracks().len(), usize::from(alive), "seed {seed} scan {k}");
                }
                if (20..25).contains(&k) {
                    let err = (tr.tracks()[0].position() - path(t)).norm();
                    assert!(err < 0.3, "seed {seed} scan {k}: coasting {err} m off");
                }
            }
        }
    }

    #[test]
    fn bad_input_is_an_error_and_changes_nothing() {
        let mut tr = tracker();
        tr.update(2.0, &[Point2::new(1.0, 1.0)]).unwrap();
        let err = tr.update(1.5, &[]).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("1.5") && msg.contains('2'), "{msg}");
        let err = tr.update(2.1, &[Point2::new(0.0, 0.0), Point2::new(1.0, f64::NAN)]).unwrap_err();
        assert!(err.to_string().contains("centers[1].y"), "{err}");
        let err = tr.update(f64::INFINITY, &[]).unwrap_err();
        assert!(err.to_string().contains("stamp"), "{err}");
        let err = tr.update(2.1, &[Point2::new(-2e6, 0.0)]).unwrap_err();
        assert!(err.to_string().contains("centers[0].x"), "{err}");
        assert_eq!(tr.tracks().len(), 1);
        assert_eq!(tr.tracks()[0].hits(), 1);
        // The failed calls did not move the clock: 2.0 is still accepted.
        assert_eq!(tr.update(2.0, &[Point2::new(1.0, 1.0)]).unwrap(), vec![TrackId(1)]);
    }

    #[test]
    fn repeated_stamp_is_a_plain_update() {
        let mut tr = tracker();
        tr.update(1.0, &[Point2::new(0.0, 0.0)]).unwrap();
        let ids = tr.update(1.0, &[Point2::new(0.05, 0.0)]).unwrap();
        assert_eq!(ids, vec![TrackId(1)]);
        let t = &tr.tracks()[0];
        assert_eq!(t.hits(), 2);
        assert!((t.position().x - 0.025).abs() < 0.01, "{}", t.position());
        // No time has passed, so no velocity can be inferred.
        assert!(t.velocity().norm() < 1e-12);
        assert!(t.covariance().iter().all(|v| v.is_finite()));
    }

    #[test]
    fn predictions_cover_confirmed_tracks_only() {
        let path = straight(1.0, 0.0);
        let mut tr = tracker();
        let mut noise = Noise::new(11, 0.05);
        for k in 0..20 {
            let t = k as f64 * 0.1;
            let mut centers = vec![noise.add(path(t))];
            if k == 19 {
                centers.push(Point2::new(-5.0, 5.0));
            }
            tr.update(t, &centers).unwrap();
        }
        assert_eq!(tr.tracks().len(), 2);
        let preds = tr.predictions(2.0, 0.5).unwrap();
        assert_eq!(preds.len(), 1);
        let (id, pts) = &preds[0];
        assert_eq!(*id, TrackId(1));
        assert_eq!(pts.len(), 4);
        let track = &tr.tracks()[0];
        for (k, p) in pts.iter().enumerate() {
            let h = (k + 1) as f64 * 0.5;
            assert!((p - track.predicted_position(h)).norm() < 1e-12);
            assert!((p - path(1.9 + h)).norm() < 0.1 + 0.1 * h, "{h} s ahead: {p}");
        }
        assert_eq!(tr.predictions(2.0, 0.1).unwrap()[0].1.len(), 20);
        assert!(tr.predictions(0.0, 0.1).unwrap()[0].1.is_empty());
        assert_eq!(tr.predict_track(TrackId(1), 0.5), Some(pts[0]));
        assert_eq!(tr.predict_track(TrackId(99), 0.5), None);
        for (h, s, field) in [
            (2.0, 0.0, "step_s"),
            (2.0, f64::NAN, "step_s"),
            (1e9, 1e-3, "step_s"),
            (-1.0, 0.1, "horizon_s"),
        ] {
            let err = tr.predictions(h, s).unwrap_err();
            assert!(err.to_string().starts_with(field), "{err}");
        }
    }

    #[test]
    fn speed_in_kmh() {
        let (_, speeds) = follow(&straight(1.0, 0.0), 0.1, 30, 0.0, 0);
        assert!((speeds[29] - 1.0).abs() < 1e-6);
        let mut tr = tracker();
        for k in 0..3 {
            tr.update(k as f64, &[Point2::new(k as f64 * 2.0, 0.0)]).unwrap();
        }
        assert!((tr.tracks()[0].speed_kmh() - 7.2).abs() < 1e-6);
    }

    fn scans() -> impl Strategy<Value = Vec<(f64, Vec<(f64, f64)>)>> {
        let scan = (
            prop_oneof![Just(0.0), 0.0..0.01, 0.05..1.5, Just(5.0)],
            proptest::collection::vec((-20.0..20.0, -20.0..20.0), 0..=8),
        );
        proptest::collection::vec(scan, 1..40)
    }

    proptest! {
        #[test]
        fn any_sequence_keeps_the_tracker_sane(seq in scans()) {
            let mut tr = tracker();
            let mut stamp = 1.0e9;
            let mut issued = 0_u64;
            for (gap, points) in seq {
                stamp += gap;
                let centers: Vec<Point2<f64>> =
                    points.iter().map(|&(x, y)| Point2::new(x, y)).collect();
                let ids = tr.update(stamp, &centers).unwrap();
                prop_assert_eq!(ids.len(), centers.len());
                let mut seen = ids.clone();
                seen.sort();
                seen.dedup();
                prop_assert_eq!(seen.len(), ids.len(), "one track took two measurements");
                for id in &ids {
                    prop_assert!(tr.tracks().iter().any(|t| t.id() == *id), "{} not live", id);
                    prop_assert!(id.0 >= 1 && id.0 <= issued + centers.len() as u64);
                }
                issued = issued.max(ids.iter().map(|i| i.0).max().unwrap_or(0));
                for t in tr.tracks() {
                    prop_assert!(t.position().coords.iter().all(|v| v.is_finite()));
                    prop_assert!(t.velocity().iter().all(|v| v.is_finite()));
                    prop_assert!(t.covariance().iter().all(|v| v.is_finite()));
                    prop_assert!(t.covariance()[(0, 0)] > 0.0 && t.covariance()[(3, 3)] > 0.0);
                    prop_assert!(t.last_update() <= stamp && t.birth() <= t.last_update());
                }
            }
            let ids: Vec<u64> = tr.tracks().iter().map(|t| t.id().0).collect();
            prop_assert!(ids.windows(2).all(|w| w[0] < w[1]), "ids reused or out of order");
        }
    }
}
