//! Criterion benchmarks of `dynslam-core`, run with `cargo bench -p dynslam-benches`: the
//! detection cycle (`detection.rs`) and grid A* (`astar.rs`). This library is empty; cargo
//! needs one target besides the benches.
