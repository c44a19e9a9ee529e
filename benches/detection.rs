//! Cycle-time budgets of dynamic-object detection: the whole cycle and each stage, on simulated
//! scans of the busy hall at 720, 1440 and 2880 beams over 360°.
//!
//!     cargo bench -p dynslam-benches --bench detection
//!
//! Budget: a whole default-mode cycle at 1440 points within 0.5 ms on the 2-core CI machine.
//! `benches/bench_detection.py` times the same scans through the Python binding beside the
//! NumPy + SciPy peer; `benches/README.md` records the figures.
//!
//! The timed scan B is scan [`LAST`] of the busy hall (seed 1); C and A are the two scans before
//! it. Each detector is warmed on every scan before B, so that the default mode's history is as
//! full as in steady state (it keeps `flicker_window` = 5 s of scans, 50 at 10 Hz).

use criterion::{criterion_group, criterion_main, BatchSize, BenchmarkId, Criterion};
use dynslam_core::detect::cluster::{euclidean, ClusterParams};
use dynslam_core::detect::detector::{Detector, DetectorConfig, Mode, ScanInput};
use dynslam_core::detect::features::Descriptor;
use dynslam_core::geometry::{scan_to_global, RangeLimits};
use dynslam_core::detect::matching::{match_segments, MatchParams};
use dynslam_core::detect::roi::BoxIndex;
use dynslam_core::sim::{scenarios, SimScan, Simulator};
use dynslam_core::detect::visibility::{Evidence, RangeImage};
use std::hint::black_box;
use std::time::Duration;

/// Index of the timed scan B: past the first 20 scans (people in view) and 5.5 s of history.
const LAST: usize = 75;

/// Scans 0..=LAST of the busy hall with `beams` beams over 360°.
fn scans(beams: usize) -> (Vec<SimScan>, Vec<f64>, RangeLimits) {
    let mut spec = scenarios::get("busy-hall").expect("built-in scenario");
    spec.lidar.step_deg = 360.0 / beams as f64;
    let mut sim = Simulator::new(spec, 1).expect("valid scenario");
    let out: Vec<SimScan> = (0..=LAST).map(|_| sim.next_scan().expect("scenario long enough")).collect();
    assert_eq!(sim.angles().len(), beams, "beam count");
    assert!(out.iter().all(|s| s.ranges.len() == beams), "every scan has {beams} ranges");
    let limits = RangeLimits { min: sim.lidar().range_min, max: sim.lidar().range_max };
    (out, sim.angles().to_vec(), limits)
}

fn input<'a>(s: &'a SimScan, angles: &'a [f64], limits: RangeLimits) -> ScanInput<'a> {
    ScanInput { index: s.index, stamp: s.stamp, ranges: &s.ranges, angles, limits }
}

/// A detector that has seen all scans but the last, so that the timed call is a full cycle in
/// steady state.
fn warmed(mode: Mode, lag: f64, scans: &[SimScan], angles: &[f64], limits: RangeLimits) -> Detector {
    // The simulator's scans are 0.1 s apart: compare over the last 0.5 s of them.
    let config = DetectorConfig { mode, lag, comparison_ages: vec![0.1, 0.2, 0.3, 0.5], ..DetectorConfig::default() };
    let mut d = Detector::new(config).expect("valid config");
    for s in &scans[..scans.len() - 1] {
        d.update(&input(s, angles, limits), s.pose).expect("valid scan");
    }
    d
}

fn cycle(c: &mut Criterion) {
    let mut group = c.benchmark_group("cycle");
    for beams in [720, 1440, 2880] {
        let (scans, angles, limits) = scans(beams);
        let last = &scans[scans.len() - 1];
        let valid = scan_to_global(&last.ranges, &angles, last.pose, limits).expect("valid").points.len();
        eprintln!("busy hall, {beams} beams: scan B (index {}) has {valid} valid points", last.index);
        // "default" is a recorded log's cycle (with the fixed lag, which also decides the objects
        // of the scan `lag` seconds back); "live" is the closed loop's and `dynslam live`'s (lag 0).
        let lag = DetectorConfig::default().lag;
        for (name, mode, lag) in [("default", Mode::Default, lag), ("live", Mode::Default, 0.0), ("literal", Mode::Literal, lag)] {
            let base = warmed(mode, lag, &scans, &angles, limits);
            group.bench_with_input(BenchmarkId::new(name, beams), &beams, |b, _| {
                b.iter_batched(
                    || base.clone(),
                    // The detector is handed back so that its drop falls outside the timing.
                    |mut d| {
                        let objects = d.update(&input(last, &angles, limits), last.pose).expect("valid");
                        (black_box(objects), d)
                    },
                    BatchSize::SmallInput,
                )
            });
        }
    }
    group.finish();
}

/// Each stage of a cycle on its own, on the same scans: C, A, B = the last three.
///
/// - transform: B's ranges to global points (both modes);
/// - cluster: Euclidean clustering of B (both modes);
/// - features: the descriptors (seven features, box) of B's segments (both modes);
/// - matching: B's segments against A's in feature space, no gate (literal);
/// - box_test: index C's points (as every literal cycle does) and test each B segment's box
///   (literal; all of B's segments, an upper bound of the unmatched ones);
/// - visibility: the free-space test of every B point against the range images of the
///   comparison scans at ages 0.1, 0.2, 0.3 and 0.5 s, oldest first (default).
fn stages(c: &mut Criterion) {
    let mut group = c.benchmark_group("stage");
    for beams in [720, 1440, 2880] {
        let (scans, angles, limits) = scans(beams);
        let pts: Vec<_> = scans
            .iter()
            .map(|s| scan_to_global(&s.ranges, &angles, s.pose, limits).expect("valid").points)
            .collect();
        let n = pts.len();
        let (cp, a, b) = (&pts[n - 3], &pts[n - 2], &pts[n - 1]);
        let last = &scans[n - 1];
        let params = ClusterParams { tolerance: 0.3, min_points: 3, max_points: 5000 };
        group.bench_with_input(BenchmarkId::new("transform", beams), &beams, |bn, _| {
            bn.iter(|| black_box(scan_to_global(&last.ranges, &angles, last.pose, limits).expect("valid")))
        });
        group.bench_with_input(BenchmarkId::new("cluster", beams), &beams, |bn, _| {
            bn.iter(|| black_box(euclidean(b, params)))
        });
        let describe = |p: &[nalgebra::Point2<f64>]| -> Vec<Descriptor> {
            euclidean(p, params)
                .into_iter()
                .filter_map(|idx| Descriptor::of(&idx.iter().map(|&i| p[i]).collect::<Vec<_>>()))
                .collect()
        };
        let segs_b = euclidean(b, params);
        group.bench_with_input(BenchmarkId::new("features", beams), &beams, |bn, _| {
            bn.iter(|| {
                black_box(
                    segs_b
                        .iter()
                        .filter_map(|idx| Descriptor::of(&idx.iter().map(|&i| b[i]).collect::<Vec<_>>()))
                        .collect::<Vec<_>>(),
                )
            })
        });
        let (da, db) = (describe(a), describe(b));
        let literal = MatchParams { feature_threshold: 0.1, spatial_gate: None, max_size_difference: None };
        group.bench_with_input(BenchmarkId::new("matching", beams), &beams, |bn, _| {
            bn.iter(|| black_box(match_segments(&da, &db, literal)))
        });
        group.bench_with_input(BenchmarkId::new("box_test", beams), &beams, |bn, _| {
            bn.iter(|| {
                let c_index = BoxIndex::new(black_box(cp));
                black_box(db.iter().filter(|d| c_index.any_in(&d.bbox)).count())
            })
        });
        // Scans are 0.1 s apart: ages 0.1, 0.2, 0.3, 0.5 s are scans B-1, B-2, B-3, B-5.
        let images: Vec<RangeImage> = [5, 3, 2, 1]
            .iter()
            .map(|&k| {
                let s = &scans[n - 1 - k];
                RangeImage::new(s.pose, s.ranges.clone(), angles[0], angles[1] - angles[0], limits, true)
            })
            .collect();
        group.bench_with_input(BenchmarkId::new("visibility", beams), &beams, |bn, _| {
            bn.iter(|| {
                black_box(
                    b.iter()
                        .filter(|p| {
                            let mut seen_free = false;
                            for image in &images {
                                match image.evidence(p, 0.15) {
                                    Evidence::Free => seen_free = true,
                                    Evidence::Occupied if !seen_free => return false,
                                    _ => {}
                                }
                            }
                            seen_free
                        })
                        .count(),
                )
            })
        });
    }
    group.finish();
}

/// Modest sampling so that the whole bench (24 benchmarks) takes under two minutes.
fn config() -> Criterion {
    Criterion::default().sample_size(50).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(2))
}

criterion_group! {
    name = benches;
    config = config();
    targets = cycle, stages
}
criterion_main!(benches);
