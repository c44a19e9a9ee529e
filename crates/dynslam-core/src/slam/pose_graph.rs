//! Pose-graph optimisation over SE(2) with a robust kernel.
//!
//! Nodes are keyframe poses [x y θ]; an edge says "node `to` seen from node `from` is at
//! `measurement`", with an information matrix. The error of an edge is
//! `e = t2v(Z⁻¹ (X_from⁻¹ X_to))`, expressed in the frame of the measurement, and the cost is
//! `Σ ρ(eᵀ Ω e)`, with ρ the identity for trusted edges and the Cauchy kernel
//! `ρ(s) = c² ln(1 + s / c²)` for those marked robust (loop closures). The Cauchy kernel is
//! minimised by iteratively reweighted least squares: each Gauss-Newton step weighs an edge by
//! `ρ'(s) = 1 / (1 + s / c²)`, so a closure that disagrees with everything else by many of its
//! standard deviations ends up with almost no weight, where Huber would still give it a pull
//! proportional to its (wrong) error. Steps are Levenberg-Marquardt damped, node 0 is held fixed.
//!
//! # The sparse solver
//! Each step solves the normal equations `H Δ = -b`, `H` being `3n × 3n` with a 3×3 block for
//! every node and every edge. It is factorised by the sparse Cholesky of [`faer`] 0.24, chosen
//! over the alternatives:
//! - `nalgebra-sparse` 0.11 (`CscCholesky`, the release on our nalgebra 0.34; 0.12 needs 0.35),
//!   Apache-2.0, does no fill-reducing ordering — its own documentation says so and advises
//!   against it for serious use — and a pose graph whose loop closures span the trajectory in
//!   time order fills in: every closure from node j back to node i adds a row to all columns in
//!   between. We would have to write the ordering ourselves.
//! - `faer` 0.24, MIT (compatible with our MIT OR Apache-2.0), orders with AMD and factorises
//!   supernodally; it is maintained, widely used and among the fastest sparse Cholesky codes in
//!   any language. Its cost is a heavier build (about 90 s extra for a clean release build on
//!   two cores); it is built without default features (no rayon threads, no file I/O).
//! - Our own block Cholesky would be a few hundred lines of numerics to test and keep, for no
//!   gain over a maintained library.
//!
//! Measured on the final FR079 graph (1,588 keyframes, 2,925 edges, 4,761 unknowns; a scratch
//! benchmark outside the repository): faer 3.3 ms per factorisation and solve, ordering and
//! symbolic analysis included; nalgebra-sparse 2.7 s, its time order filling the factor to
//! 3.66 million non-zeros (a third of the dense triangle). faer it is; within one
//! [`PoseGraph::optimize`] the symbolic analysis is done once and reused.

use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::sparse::{SparseColMat, Triplet};
use faer::Side;
use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};

use crate::error::{CoreError, Result};
use crate::geometry::{wrap_angle, Pose2};

/// One constraint between two nodes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Edge {
    /// Index of the node the measurement is taken from.
    pub from: usize,
    /// Index of the node measured.
    pub to: usize,
    /// Pose of `to` in the frame of `from`.
    pub measurement: Pose2,
    /// Information (inverse covariance) of the measurement, in the frame of `to`: symmetric
    /// positive semi-definite.
    pub information: Matrix3<f64>,
    /// Whether the robust kernel applies (loop closures, which may be wrong).
    pub robust: bool,
}

/// Parameters of [`PoseGraph::optimize`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OptimizeParams {
    /// Most Gauss-Newton iterations.
    pub iterations: usize,
    /// Width `c` of the Cauchy kernel, in units of the edge's Mahalanobis distance: a robust
    /// edge `c` standard deviations off gets half the weight of one that fits.
    pub kernel_width: f64,
    /// Stop when no node moves by more than this (m and rad).
    pub tolerance: f64,
}

impl Default for OptimizeParams {
    fn default() -> Self {
        Self { iterations: 10, kernel_width: 3.0, tolerance: 1e-4 }
    }
}

/// What an optimisation did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OptimizeReport {
    /// Iterations run.
    pub iterations: usize,
    /// Robust cost before.
    pub initial_cost: f64,
    /// Robust cost after.
    pub final_cost: f64,
}

/// A graph of SE(2) poses and the constraints between them.
#[derive(Debug, Clone, Default)]
pub struct PoseGraph {
    poses: Vec<Pose2>,
    edges: Vec<Edge>,
    /// See [`PoseGraph::revision`].
    revision: u64,
}

/// The edge error, and its Jacobians with respect to the `from` and `to` poses.
fn linearize(from: &Pose2, to: &Pose2, z: &Pose2) -> (Vector3<f64>, Matrix3<f64>, Matrix3<f64>) {
    let (si, ci) = from.theta.sin_cos();
    let (sz, cz) = z.theta.sin_cos();
    let ri_t = Matrix2::new(ci, si, -si, ci);
    let rz_t = Matrix2::new(cz, sz, -sz, cz);
    let dri_t = Matrix2::new(-si, ci, -ci, -si);
    let dt = Vector2::new(to.x - from.x, to.y - from.y);
    let et = rz_t * (ri_t * dt - Vector2::new(z.x, z.y));
    let e = Vector3::new(et.x, et.y, wrap_angle(to.theta - from.theta - z.theta));
    let rr = rz_t * ri_t;
    let dth = rz_t * dri_t * dt;
    let a = Matrix3::new(-rr[(0, 0)], -rr[(0, 1)], dth.x, -rr[(1, 0)], -rr[(1, 1)], dth.y, 0.0, 0.0, -1.0);
    let b = Matrix3::new(rr[(0, 0)], rr[(0, 1)], 0.0, rr[(1, 0)], rr[(1, 1)], 0.0, 0.0, 0.0, 1.0);
    (e, a, b)
}

impl PoseGraph {
    /// An empty graph.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a node at `pose`; returns its index.
    pub fn add_node(&mut self, pose: Pose2) -> Result<usize> {
        self.poses.push(pose.checked("node pose")?);
        Ok(self.poses.len() - 1)
    }

    /// Adds an edge between existing nodes with a finite measurement and a finite, symmetric
    /// information matrix with a non-negative diagonal.
    pub fn add_edge(&mut self, edge: Edge) -> Result<()> {
        for (field, index) in [("edge.from", edge.from), ("edge.to", edge.to)] {
            if index >= self.poses.len() {
                return Err(CoreError::OutOfRange {
                    field: field.into(),
                    value: index as f64,
                    expected: format!("a node index below {}", self.poses.len()),
                });
            }
        }
        if edge.from == edge.to {
            return Err(CoreError::OutOfRange { field: "edge.to".into(), value: edge.to as f64, expected: "a node other than edge.from".into() });
        }
        edge.measurement.checked("edge.measurement")?;
        for (k, v) in edge.information.iter().enumerate() {
            crate::error::finite(&format!("edge.information[{k}]"), *v)?;
        }
        let asym = (edge.information - edge.information.transpose()).abs().max();
        if asym > 1e-9 * edge.information.abs().max().max(1.0) || (0..3).any(|k| edge.information[(k, k)] < 0.0) {
            return Err(CoreError::OutOfRange {
                field: "edge.information".into(),
                value: asym,
                expected: "a symmetric matrix with a non-negative diagonal".into(),
            });
        }
        self.edges.push(edge);
        Ok(())
    }

    /// The node poses.
    pub fn poses(&self) -> &[Pose2] {
        &self.poses
    }

    /// The edges, in the order added.
    pub fn edges(&self) -> &[Edge] {
        &self.edges
    }

    /// A count that changes whenever a node already in the graph moves ([`PoseGraph::set_pose`]
    /// to another pose, an optimisation step that changes any pose); adding nodes or edges
    /// leaves it as it is. What was made from some nodes' poses at one revision (a map of
    /// keyframes) is still exact at the same revision.
    pub fn revision(&self) -> u64 {
        self.revision
    }

    /// Sets the pose of node `index` (for example, to follow a front end between
    /// optimisations). Out-of-range indices and non-finite poses are errors.
    pub fn set_pose(&mut self, index: usize, pose: Pose2) -> Result<()> {
        let pose = pose.checked("node pose")?;
        let n = self.poses.len();
        let slot = self.poses.get_mut(index).ok_or_else(|| CoreError::OutOfRange {
            field: "node index".into(),
            value: index as f64,
            expected: format!("below {n}"),
        })?;
        if *slot != pose {
            *slot = pose;
            self.revision = self.revision.wrapping_add(1);
        }
        Ok(())
    }

    /// The squared Mahalanobis error `eᵀ Ω e` of edge `index` at the current poses.
    pub fn edge_chi2(&self, index: usize) -> Option<f64> {
        let e = self.edges.get(index)?;
        let (err, _, _) = linearize(&self.poses[e.from], &self.poses[e.to], &e.measurement);
        Some((err.transpose() * e.information * err)[0])
    }

    /// The weight the robust kernel gives edge `index` at the current poses (1 for edges
    /// without the kernel).
    pub fn edge_weight(&self, index: usize, kernel_width: f64) -> Option<f64> {
        let e = self.edges.get(index)?;
        let chi2 = self.edge_chi2(index)?;
        Some(if e.robust { cauchy_weight(chi2, kernel_width) } else { 1.0 })
    }

    fn cost(&self, poses: &[Pose2], c: f64) -> f64 {
        self.edges
            .iter()
            .map(|e| {
                let (err, _, _) = linearize(&poses[e.from], &poses[e.to], &e.measurement);
                let s = (err.transpose() * e.information * err)[0];
                if e.robust {
                    c * c * (s / (c * c)).ln_1p()
                } else {
                    s
                }
            })
            .sum()
    }

    /// Optimises every node but node 0 (held fixed); returns what it did.
    ///
    /// A graph of fewer than two nodes or without edges is left as it is. An error is returned
    /// only if the normal equations cannot be factorised even with damping (a node that no
    /// edge constrains is damped to stay where it is, not an error).
    pub fn optimize(&mut self, params: &OptimizeParams) -> Result<OptimizeReport> {
        let c = params.kernel_width.max(1e-6);
        let initial_cost = self.cost(&self.poses, c);
        let mut report = OptimizeReport { iterations: 0, initial_cost, final_cost: initial_cost };
        let n = self.poses.len();
        if n < 2 || self.edges.is_empty() {
            return Ok(report);
        }
        let dim = 3 * (n - 1);
        let mut cost = initial_cost;
        let mut lambda = 1e-6;
        // The pattern of H is the same in every iteration: order and analyse it once.
        let mut symbolic: Option<SymbolicLlt<usize>> = None;
        for _ in 0..params.iterations {
            // Normal equations, lower triangle only (faer reads the side it is told to).
            let mut triplets: Vec<Triplet<usize, usize, f64>> = Vec::with_capacity(self.edges.len() * 27 + dim);
            let mut b = vec![0.0; dim];
            let mut diag = vec![0.0; dim];
            for e in &self.edges {
                let (err, ja, jb) = linearize(&self.poses[e.from], &self.poses[e.to], &e.measurement);
                let omega = if e.robust {
                    let s = (err.transpose() * e.information * err)[0];
                    e.information * cauchy_weight(s, c)
                } else {
                    e.information
                };
                let blocks = [(e.from, ja), (e.to, jb)];
                for &(i, ji) in &blocks {
                    if i == 0 {
                        continue;
                    }
                    let gi = ji.transpose() * omega * err;
                    for r in 0..3 {
                        b[3 * (i - 1) + r] += gi[r];
                    }
                    for &(j, jj) in &blocks {
                        if j == 0 || j > i {
                            continue;
                        }
                        let hij = ji.transpose() * omega * jj;
                        for r in 0..3 {
                            for col in 0..3 {
                                let (row, column) = (3 * (i - 1) + r, 3 * (j - 1) + col);
                                if row >= column {
                                    triplets.push(Triplet::new(row, column, hij[(r, col)]));
                                    if row == column {
                                        diag[row] += hij[(r, col)];
                                    }
                                }
                            }
                        }
                    }
                }
            }
            let mut accepted = false;
            let mut max_step = 0.0f64;
            for _ in 0..8 {
                let mut all = triplets.clone();
                for (k, d) in diag.iter().enumerate() {
                    // Marquardt's scaling plus a floor, so a node no edge reaches stays put.
                    all.push(Triplet::new(k, k, lambda * d + 1e-9));
                }
                let h = SparseColMat::<usize, f64>::try_new_from_triplets(dim, dim, &all).map_err(|e| solver_error(format!("{e:?}")))?;
                let sym = match &symbolic {
                    Some(sym) => sym.clone(),
                    None => {
                        let sym = SymbolicLlt::try_new(h.symbolic(), Side::Lower).map_err(|e| solver_error(format!("{e:?}")))?;
                        symbolic = Some(sym.clone());
                        sym
                    }
                };
                let llt = match Llt::try_new_with_symbolic(sym, h.as_ref(), Side::Lower) {
                    Ok(llt) => llt,
                    Err(_) => {
                        lambda = (lambda * 10.0).max(1e-4);
                        continue;
                    }
                };
                let rhs = faer::Col::<f64>::from_fn(dim, |k| -b[k]);
                let step = llt.solve(&rhs);
                let mut trial = self.poses.clone();
                max_step = 0.0;
                for (i, p) in trial.iter_mut().enumerate().skip(1) {
                    let k = 3 * (i - 1);
                    let (dx, dy, dth) = (step[k], step[k + 1], step[k + 2]);
                    max_step = max_step.max(dx.abs()).max(dy.abs()).max(dth.abs());
                    *p = Pose2::new(p.x + dx, p.y + dy, wrap_angle(p.theta + dth));
                }
                let trial_cost = self.cost(&trial, c);
                if trial_cost.is_finite() && trial_cost <= cost {
                    if trial != self.poses {
                        self.revision = self.revision.wrapping_add(1);
                    }
                    self.poses = trial;
                    cost = trial_cost;
                    lambda = (lambda * 0.1).max(1e-9);
                    accepted = true;
                    break;
                }
                lambda = (lambda * 10.0).max(1e-4);
            }
            report.iterations += 1;
            if !accepted || max_step < params.tolerance {
                break;
            }
        }
        report.final_cost = cost;
        Ok(report)
    }
}

fn cauchy_weight(chi2: f64, c: f64) -> f64 {
    1.0 / (1.0 + chi2 / (c * c))
}

fn solver_error(message: String) -> CoreError {
    CoreError::OutOfRange { field: "pose graph".into(), value: f64::NAN, expected: format!("a system the sparse solver accepts ({message})") }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    fn between(a: &Pose2, b: &Pose2) -> Pose2 {
        let d = a.isometry().inverse() * b.isometry();
        Pose2::new(d.translation.x, d.translation.y, d.rotation.angle())
    }

    fn info(sigma_t: f64, sigma_r: f64) -> Matrix3<f64> {
        Matrix3::from_diagonal(&Vector3::new(1.0 / (sigma_t * sigma_t), 1.0 / (sigma_t * sigma_t), 1.0 / (sigma_r * sigma_r)))
    }

    /// A square loop of 4 × 10 poses, 0.5 m apart.
    fn truth() -> Vec<Pose2> {
        let mut poses = Vec::new();
        let mut p = Pose2::default();
        for side in 0..4 {
            for k in 0..10 {
                poses.push(p);
                let turn = if k == 9 && side < 3 { std::f64::consts::FRAC_PI_2 } else { 0.0 };
                p = p.compose(&Pose2::new(0.5, 0.0, turn));
            }
        }
        poses
    }

    fn noisy_graph(seed: u64) -> (Vec<Pose2>, PoseGraph) {
        let truth = truth();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let nt = Normal::new(0.0, 0.02).expect("valid");
        let nr = Normal::new(0.0, 0.01).expect("valid");
        let mut g = PoseGraph::new();
        let mut est = Pose2::default();
        let mut odometry = Vec::new();
        for w in truth.windows(2) {
            let d = between(&w[0], &w[1]);
            odometry.push(Pose2::new(d.x + nt.sample(&mut rng), d.y + nt.sample(&mut rng), d.theta + nr.sample(&mut rng)));
        }
        g.add_node(est).expect("finite");
        for z in &odometry {
            est = est.compose(z);
            g.add_node(est).expect("finite");
        }
        for (k, z) in odometry.iter().enumerate() {
            g.add_edge(Edge { from: k, to: k + 1, measurement: *z, information: info(0.02, 0.01), robust: false }).expect("valid");
        }
        // Closures: the last poses see the first ones.
        for (i, j) in [(0, 39), (1, 38), (2, 37)] {
            let z = between(&truth[i], &truth[j]);
            g.add_edge(Edge { from: i, to: j, measurement: z, information: info(0.02, 0.01), robust: true }).expect("valid");
        }
        (truth, g)
    }

    fn max_error(truth: &[Pose2], poses: &[Pose2]) -> f64 {
        truth.iter().zip(poses).map(|(a, b)| ((a.x - b.x).powi(2) + (a.y - b.y).powi(2)).sqrt()).fold(0.0, f64::max)
    }

    fn end_error(truth: &[Pose2], poses: &[Pose2]) -> f64 {
        let (a, b) = (truth[truth.len() - 1], poses[poses.len() - 1]);
        ((a.x - b.x).powi(2) + (a.y - b.y).powi(2)).sqrt()
    }

    #[test]
    fn a_noisy_loop_closes() {
        let (truth, mut g) = noisy_graph(3);
        let (before, end_before) = (max_error(&truth, g.poses()), end_error(&truth, g.poses()));
        let report = g.optimize(&OptimizeParams::default()).expect("solves");
        let (after, end_after) = (max_error(&truth, g.poses()), end_error(&truth, g.poses()));
        assert!(report.final_cost < 0.2 * report.initial_cost, "{report:?}");
        assert!(after < before, "before {before}, after {after}");
        // The closures tie the end to the start: the drift there is gone.
        assert!(end_after < 0.05 && end_after < 0.2 * end_before, "end before {end_before}, after {end_after}");
        assert_eq!(g.poses()[0], Pose2::default(), "node 0 is fixed");
    }

    #[test]
    fn the_revision_changes_when_and_only_when_nodes_move() {
        let (_, mut g) = noisy_graph(3);
        let start = g.revision();
        g.add_node(Pose2::new(9.0, 9.0, 0.0)).expect("finite");
        g.add_edge(Edge { from: 39, to: 40, measurement: Pose2::new(1.0, 0.0, 0.0), information: info(0.02, 0.01), robust: false }).expect("valid");
        assert_eq!(g.revision(), start, "new nodes and edges move none");
        assert!(g.set_pose(99, Pose2::default()).is_err());
        assert_eq!(g.revision(), start, "a refused pose moves none");
        g.set_pose(5, g.poses()[5]).expect("in range");
        assert_eq!(g.revision(), start, "a node set where it is does not move");
        g.set_pose(5, Pose2::new(2.0, 0.1, 0.0)).expect("in range");
        let set = g.revision();
        assert_ne!(set, start);
        let before = g.poses().to_vec();
        g.optimize(&OptimizeParams::default()).expect("solves");
        assert!(g.revision() != set && g.poses() != before.as_slice());
        // A graph already at its optimum takes no step, and keeps its revision.
        let mut lonely = PoseGraph::new();
        lonely.add_node(Pose2::default()).expect("finite");
        lonely.add_node(Pose2::new(1.0, 0.0, 0.0)).expect("finite");
        lonely.add_edge(Edge { from: 0, to: 1, measurement: Pose2::new(1.0, 0.0, 0.0), information: info(0.02, 0.01), robust: false }).expect("valid");
        let r = lonely.revision();
        lonely.optimize(&OptimizeParams::default()).expect("solves");
        assert_eq!(lonely.revision(), r, "{:?}", lonely.poses());
    }

    #[test]
    fn exact_measurements_recover_the_truth_from_a_bad_start() {
        let truth = truth();
        let mut g = PoseGraph::new();
        for (k, p) in truth.iter().enumerate() {
            // Start far off, growing along the loop, as drift would.
            let f = k as f64 * 0.02;
            g.add_node(Pose2::new(p.x + f, p.y - f, p.theta + 0.3 * f)).expect("finite");
        }
        g.set_pose(0, truth[0]).expect("in range");
        for k in 0..truth.len() - 1 {
            g.add_edge(Edge { from: k, to: k + 1, measurement: between(&truth[k], &truth[k + 1]), information: info(0.02, 0.01), robust: false }).expect("valid");
        }
        g.add_edge(Edge { from: 0, to: 39, measurement: between(&truth[0], &truth[39]), information: info(0.02, 0.01), robust: true }).expect("valid");
        g.optimize(&OptimizeParams { iterations: 50, tolerance: 1e-9, ..OptimizeParams::default() }).expect("solves");
        assert!(max_error(&truth, g.poses()) < 1e-6, "{}", max_error(&truth, g.poses()));
        assert!(g.edge_chi2(39).expect("edge") < 1e-9);
    }

    #[test]
    fn an_outlier_closure_is_down_weighted() {
        let (truth, mut clean) = noisy_graph(5);
        let (_, mut g) = noisy_graph(5);
        // A false closure: node 20 (far side of the loop) claimed to be next to node 0.
        g.add_edge(Edge { from: 0, to: 20, measurement: Pose2::new(0.3, 0.1, 0.2), information: info(0.02, 0.01), robust: true }).expect("valid");
        let outlier = g.edges().len() - 1;
        let params = OptimizeParams { iterations: 30, ..OptimizeParams::default() };
        clean.optimize(&params).expect("solves");
        g.optimize(&params).expect("solves");
        let w = g.edge_weight(outlier, params.kernel_width).expect("edge");
        assert!(w < 1e-3, "outlier weight {w}");
        let (a, b) = (max_error(&truth, clean.poses()), max_error(&truth, g.poses()));
        assert!(b < a + 0.02, "with the outlier {b}, without {a}");
        // Without the kernel the same closure wrecks the map.
        let (_, mut plain) = noisy_graph(5);
        plain.add_edge(Edge { from: 0, to: 20, measurement: Pose2::new(0.3, 0.1, 0.2), information: info(0.02, 0.01), robust: false }).expect("valid");
        plain.optimize(&params).expect("solves");
        assert!(max_error(&truth, plain.poses()) > 1.0);
    }

    #[test]
    fn bad_edges_are_errors_and_lonely_nodes_stay_put() {
        let mut g = PoseGraph::new();
        g.add_node(Pose2::default()).expect("finite");
        g.add_node(Pose2::new(1.0, 0.0, 0.0)).expect("finite");
        g.add_node(Pose2::new(5.0, 5.0, 1.0)).expect("finite");
        assert!(g.add_node(Pose2::new(f64::NAN, 0.0, 0.0)).is_err());
        let good = Edge { from: 0, to: 1, measurement: Pose2::new(1.1, 0.0, 0.0), information: Matrix3::identity(), robust: false };
        assert!(g.add_edge(Edge { to: 7, ..good }).is_err());
        assert!(g.add_edge(Edge { to: 0, ..good }).is_err());
        assert!(g.add_edge(Edge { measurement: Pose2::new(0.0, f64::INFINITY, 0.0), ..good }).is_err());
        let mut skew = Matrix3::identity();
        skew[(0, 1)] = 1.0;
        assert!(g.add_edge(Edge { information: skew, ..good }).is_err());
        g.add_edge(good).expect("valid");
        g.optimize(&OptimizeParams::default()).expect("solves");
        assert!((g.poses()[1].x - 1.1).abs() < 1e-6);
        assert_eq!(g.poses()[2], Pose2::new(5.0, 5.0, 1.0));
    }
}
