//! The built-in scenarios, mirroring the paper's tests and its failure cases. Each is a TOML file
//! in `crates/dynslam-core/scenarios/`, embedded at build time so the tool needs no files.

use crate::error::{CoreError, Result};
use crate::sim::spec::ScenarioSpec;

/// (name, TOML text) of every built-in scenario, the default first.
const BUILT_IN: &[(&str, &str)] = &[
    ("busy-hall", include_str!("../../scenarios/busy-hall.toml")),
    ("stationary-walker", include_str!("../../scenarios/stationary-walker.toml")),
    ("moving-sensor", include_str!("../../scenarios/moving-sensor.toml")),
    ("fast-sampling", include_str!("../../scenarios/fast-sampling.toml")),
    ("wall-walker", include_str!("../../scenarios/wall-walker.toml")),
    ("glass-wall", include_str!("../../scenarios/glass-wall.toml")),
    ("static-scene", include_str!("../../scenarios/static-scene.toml")),
    ("demo-hall", include_str!("../../scenarios/demo-hall.toml")),
    ("open-field-follow", include_str!("../../scenarios/open-field-follow.toml")),
];

/// The scenario `dynslam sim` runs when none is named.
pub const DEFAULT: &str = "busy-hall";

/// Names of the built-in scenarios, the default first.
pub fn names() -> Vec<&'static str> {
    BUILT_IN.iter().map(|(n, _)| *n).collect()
}

/// The built-in scenario called `name`.
pub fn get(name: &str) -> Result<ScenarioSpec> {
    let (_, text) = BUILT_IN.iter().find(|(n, _)| *n == name).ok_or_else(|| CoreError::UnknownScenario {
        name: name.to_string(),
        known: names().join(", "),
    })?;
    ScenarioSpec::from_toml(text, &format!("built-in scenario {name}"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::Simulator;

    #[test]
    fn every_built_in_parses_and_runs() {
        for name in names() {
            let spec = get(name).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(spec.name, name);
            let mut sim = Simulator::new(spec, 0).expect("sim");
            let scan = sim.next_scan().expect("one scan");
            assert_eq!(scan.ranges.len(), sim.angles().len());
        }
        assert!(get("nope").is_err());
    }

    /// Scenario files are easy to get wrong: a path through a shelf or a sensor inside a wall
    /// would make every result built on them meaningless.
    #[test]
    fn nobody_walks_through_walls_and_the_sensor_stays_clear() {
        use crate::sim::raycast::{Obstacle, Surface};
        for (name, seed) in names().into_iter().flat_map(|n| (0..3).map(move |s| (n, s))) {
            let mut sim = Simulator::new(get(name).expect("parses"), seed).expect("sim");
            let dt = sim.interval();
            for k in 0..sim.spec().scans {
                let t = k as f64 * dt;
                let obstacles = sim.obstacles_at(t);
                let (statics, movers): (Vec<&Obstacle>, Vec<&Obstacle>) =
                    obstacles.iter().partition(|o| !matches!(o.surface, Surface::Mover(_)));
                for m in &movers {
                    for s in &statics {
                        let d = m.distance(s);
                        assert!(d > 0.05, "{name} seed {seed}: {:?} touches a static obstacle at t = {t} ({d})", m.surface);
                    }
                }
                let scan = sim.next_scan().expect("scan");
                let nearest = scan.ranges.iter().copied().fold(f64::INFINITY, f64::min);
                assert!(nearest > 0.3, "{name}: sensor {:?} is {nearest} m from something", scan.pose);
            }
        }
    }
}
