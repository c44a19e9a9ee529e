//! Segment descriptors: the paper's seven eigenvalue features of the 3×3 covariance, and the size
//! measures that the seven lose in 2D.
//!
//! With every z = 0 the covariance has λ3 = 0, so the seven collapse to functions of λ2/λ1 and
//! say nothing of a segment's size: a 5 cm leg and a 5 m wall with the same aspect ratio look
//! alike. [`Descriptor`] therefore keeps the extent, the point count and the unnormalised λ1.

use nalgebra::{Matrix3, Point2, SymmetricEigen};

/// Names of the seven features, in the order of [`eigen_features`].
pub const FEATURE_NAMES: [&str; 7] = [
    "linearity",
    "planarity",
    "scattering",
    "omnivariance",
    "anisotropy",
    "eigenentropy",
    "change_of_curvature",
];

/// An axis-aligned box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    /// Lower corner (xmin, ymin).
    pub min: Point2<f64>,
    /// Upper corner (xmax, ymax).
    pub max: Point2<f64>,
}

impl Aabb {
    /// The bounds of `points`, or `None` if there are none.
    pub fn of(points: impl IntoIterator<Item = Point2<f64>>) -> Option<Self> {
        let mut it = points.into_iter();
        let first = it.next()?;
        let mut b = Aabb { min: first, max: first };
        for p in it {
            b.min.x = b.min.x.min(p.x);
            b.min.y = b.min.y.min(p.y);
            b.max.x = b.max.x.max(p.x);
            b.max.y = b.max.y.max(p.y);
        }
        Some(b)
    }

    /// Centre ((xmin+xmax)/2, (ymin+ymax)/2), the paper's object position.
    pub fn center(&self) -> Point2<f64> {
        Point2::new((self.min.x + self.max.x) / 2.0, (self.min.y + self.max.y) / 2.0)
    }

    /// Whether `p` lies inside or on the box.
    pub fn contains(&self, p: &Point2<f64>) -> bool {
        p.x >= self.min.x && p.x <= self.max.x && p.y >= self.min.y && p.y <= self.max.y
    }

    /// Length of the diagonal.
    pub fn diagonal(&self) -> f64 {
        (self.max - self.min).norm()
    }
}

/// Eigenvalues of the population covariance (divided by n) of `points` lifted to z = 0, sorted
/// λ1 ≥ λ2 ≥ λ3 and clamped at 0 (round-off can make the zero ones slightly negative).
pub fn covariance_eigenvalues(points: &[Point2<f64>]) -> [f64; 3] {
    let n = points.len();
    if n < 2 {
        return [0.0; 3];
    }
    let inv = 1.0 / n as f64;
    let (mx, my) = points.iter().fold((0.0, 0.0), |(x, y), p| (x + p.x * inv, y + p.y * inv));
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in points {
        let (dx, dy) = (p.x - mx, p.y - my);
        sxx += dx * dx * inv;
        sxy += dx * dy * inv;
        syy += dy * dy * inv;
    }
    let cov = Matrix3::new(sxx, sxy, 0.0, sxy, syy, 0.0, 0.0, 0.0, 0.0);
    let eig = SymmetricEigen::new(cov).eigenvalues;
    let mut l = [eig[0], eig[1], eig[2]].map(|v| if v.is_finite() { v.max(0.0) } else { 0.0 });
    l.sort_unstable_by(|a, b| b.total_cmp(a));
    l
}

/// The seven eigenvalue features of the paper from normalised eigenvalues e_i = λ_i / Σλ:
/// linearity (e1−e2)/e1, planarity (e2−e3)/e1, scattering e3/e1, omnivariance (e1 e2 e3)^(1/3),
/// anisotropy (e1−e3)/e1, eigenentropy −Σ e_i ln e_i (0 ln 0 = 0), change of curvature
/// e3/(e1+e2+e3). Segments of fewer than two distinct points have all features 0. Never NaN.
pub fn eigen_features(points: &[Point2<f64>]) -> [f64; 7] {
    features_of_eigenvalues(covariance_eigenvalues(points))
}

/// The seven features from sorted, clamped eigenvalues (see [`eigen_features`]).
fn features_of_eigenvalues(l: [f64; 3]) -> [f64; 7] {
    let sum: f64 = l.iter().sum();
    if sum.is_nan() || sum <= 0.0 {
        return [0.0; 7];
    }
    let e = l.map(|v| v / sum);
    let (e1, e2, e3) = (e[0], e[1], e[2]);
    let entropy = -e.iter().filter(|&&v| v > 0.0).map(|v| v * v.ln()).sum::<f64>();
    [
        (e1 - e2) / e1,
        (e2 - e3) / e1,
        e3 / e1,
        (e1 * e2 * e3).cbrt(),
        (e1 - e3) / e1,
        entropy,
        e3 / (e1 + e2 + e3),
    ]
}

/// Everything the matcher knows of a segment.
#[derive(Debug, Clone, PartialEq)]
pub struct Descriptor {
    /// The seven eigenvalue features.
    pub eigen: [f64; 7],
    /// Largest eigenvalue of the covariance, unnormalised (m²): the segment's spread.
    pub lambda1: f64,
    /// Number of points.
    pub count: usize,
    /// Bounds.
    pub bbox: Aabb,
    /// Mean of the points.
    pub centroid: Point2<f64>,
}

impl Descriptor {
    /// The descriptor of a non-empty segment, or `None` for an empty one.
    pub fn of(points: &[Point2<f64>]) -> Option<Self> {
        let bbox = Aabb::of(points.iter().copied())?;
        let inv = 1.0 / points.len() as f64;
        let centroid = points.iter().fold(Point2::origin(), |c, p| c + p.coords * inv);
        let eigenvalues = covariance_eigenvalues(points);
        Some(Self {
            eigen: features_of_eigenvalues(eigenvalues),
            lambda1: eigenvalues[0],
            count: points.len(),
            bbox,
            centroid,
        })
    }

    /// Euclidean distance between the seven features (the paper's matching metric).
    pub fn feature_distance(&self, other: &Descriptor) -> f64 {
        self.eigen.iter().zip(&other.eigen).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt()
    }

    /// Relative difference in size (0 for equal extents, towards 1 for very different ones).
    pub fn size_difference(&self, other: &Descriptor) -> f64 {
        let (a, b) = (self.bbox.diagonal(), other.bbox.diagonal());
        let big = a.max(b);
        if big > 0.0 {
            (a - b).abs() / big
        } else {
            0.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn line(n: usize) -> Vec<Point2<f64>> {
        (0..n).map(|i| Point2::new(i as f64 * 0.1, 2.0 * i as f64 * 0.1)).collect()
    }

    #[test]
    fn a_line_is_linear() {
        let f = eigen_features(&line(20));
        assert!((f[0] - 1.0).abs() < 1e-9, "linearity {}", f[0]);
        assert!(f[1].abs() < 1e-9 && f[2].abs() < 1e-12 && f[3].abs() < 1e-9);
        assert!((f[4] - 1.0).abs() < 1e-12);
        assert!(f[5].abs() < 1e-9 && f[6].abs() < 1e-12);
    }

    #[test]
    fn a_square_grid_is_planar_in_2d() {
        let pts: Vec<Point2<f64>> =
            (0..25).map(|i| Point2::new((i % 5) as f64, (i / 5) as f64)).collect();
        let f = eigen_features(&pts);
        assert!(f[0].abs() < 1e-9, "e1 = e2 so linearity 0");
        assert!((f[1] - 1.0).abs() < 1e-9, "planarity (e2 - 0)/e1 = 1");
        assert!((f[4] - 1.0).abs() < 1e-12, "anisotropy 1 since e3 = 0");
        assert!((f[5] - 2f64.ln()).abs() < 1e-9, "two equal halves: entropy ln 2");
        assert_eq!(f[3], 0.0);
    }

    #[test]
    fn tiny_and_degenerate_segments_have_no_nan() {
        for pts in [vec![], vec![Point2::new(1.0, 1.0)], vec![Point2::new(1.0, 1.0); 5], line(2)] {
            let f = eigen_features(&pts);
            assert!(f.iter().all(|v| v.is_finite()), "{pts:?} -> {f:?}");
        }
        assert_eq!(eigen_features(&[Point2::new(3.0, 4.0); 4]), [0.0; 7]);
        assert!(Descriptor::of(&[]).is_none());
    }

    #[test]
    fn descriptor_keeps_size() {
        let small = Descriptor::of(&line(5)).expect("non-empty");
        let big: Vec<Point2<f64>> = line(5).iter().map(|p| Point2::from(p.coords * 10.0)).collect();
        let big = Descriptor::of(&big).expect("non-empty");
        assert!(small.feature_distance(&big) < 1e-9, "same shape, same seven features");
        assert!(small.size_difference(&big) > 0.8);
        assert!(big.lambda1 > 50.0 * small.lambda1);
        assert_eq!(big.bbox.center(), Point2::new(2.0, 4.0));
    }

    proptest! {
        #[test]
        fn features_are_finite_and_bounded(xy in prop::collection::vec((-1e3f64..1e3, -1e3f64..1e3), 0..40)) {
            let pts: Vec<Point2<f64>> = xy.iter().map(|&(x, y)| Point2::new(x, y)).collect();
            let f = eigen_features(&pts);
            prop_assert!(f.iter().all(|v| v.is_finite()));
            for (i, v) in f.iter().enumerate() {
                // All but the entropy (≤ ln 3) lie in [0, 1].
                let top = if i == 5 { 3f64.ln() } else { 1.0 };
                prop_assert!(*v >= -1e-9 && *v <= top + 1e-9, "{} = {}", FEATURE_NAMES[i], v);
            }
        }
    }
}
