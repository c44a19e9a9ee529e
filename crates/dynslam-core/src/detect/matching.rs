//! Segment matching between two scans (SegMatch's idea): each segment of the newer scan takes its
//! nearest neighbour among the older scan's segments in descriptor space.

use crate::detect::features::Descriptor;

/// How two segments are compared.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MatchParams {
    /// Largest distance between the seven features for a match.
    pub feature_threshold: f64,
    /// If set, only segments whose centroids lie this close (m) can match: poses are known, so a
    /// static segment stays in place. `None` is the paper's literal, position-blind matching.
    pub spatial_gate: Option<f64>,
    /// If set, the largest relative difference in extent for a match (the seven features are
    /// blind to size in 2D).
    pub max_size_difference: Option<f64>,
}

/// For each segment of `newer`, the index of its match in `older`, or `None` when it is unmatched.
/// Among candidates the nearest in feature space wins; ties go to the lowest index.
pub fn match_segments(older: &[Descriptor], newer: &[Descriptor], params: MatchParams) -> Vec<Option<usize>> {
    newer
        .iter()
        .map(|b| {
            let mut best: Option<(f64, usize)> = None;
            for (i, a) in older.iter().enumerate() {
                if let Some(gate) = params.spatial_gate {
                    if (a.centroid - b.centroid).norm() > gate {
                        continue;
                    }
                }
                if let Some(limit) = params.max_size_difference {
                    if a.size_difference(b) > limit {
                        continue;
                    }
                }
                let d = a.feature_distance(b);
                if best.is_none_or(|(bd, _)| d < bd) {
                    best = Some((d, i));
                }
            }
            best.filter(|(d, _)| *d <= params.feature_threshold).map(|(_, i)| i)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point2;

    fn seg(x0: f64, y0: f64, dx: f64, dy: f64, n: usize) -> Descriptor {
        let pts: Vec<Point2<f64>> = (0..n).map(|i| Point2::new(x0 + dx * i as f64, y0 + dy * i as f64 + 0.01 * (i % 2) as f64)).collect();
        Descriptor::of(&pts).expect("non-empty")
    }

    const LITERAL: MatchParams = MatchParams { feature_threshold: 0.1, spatial_gate: None, max_size_difference: None };

    #[test]
    fn nearest_in_feature_space_and_threshold() {
        let older = [seg(0.0, 0.0, 0.1, 0.0, 30), seg(5.0, 5.0, 0.02, 0.02, 6)];
        let newer = [seg(9.0, 9.0, 0.1, 0.0, 30), seg(1.0, 1.0, 0.02, 0.03, 6)];
        let m = match_segments(&older, &newer, LITERAL);
        assert_eq!(m[0], Some(0), "a line matches the line, wherever it is");
        assert!(m[1].is_some());
        assert_eq!(match_segments(&[], &newer, LITERAL), vec![None, None]);
    }

    #[test]
    fn spatial_gate_and_size_keep_static_segments_in_place() {
        let older = [seg(0.0, 0.0, 0.1, 0.0, 30)];
        let moved = [seg(3.0, 0.0, 0.1, 0.0, 30)];
        let gated = MatchParams { spatial_gate: Some(0.2), ..LITERAL };
        assert_eq!(match_segments(&older, &moved, LITERAL), vec![Some(0)]);
        assert_eq!(match_segments(&older, &moved, gated), vec![None]);
        let shorter = [seg(0.0, 0.0, 0.1, 0.0, 3)];
        let sized = MatchParams { max_size_difference: Some(0.3), spatial_gate: Some(2.0), ..LITERAL };
        assert_eq!(match_segments(&older, &shorter, sized), vec![None]);
    }
}
