//! Optimal assignment of rows to columns of a cost matrix (the Hungarian method).
//!
//! The tracker pairs tracks (rows) with measurements (columns). Entries that are `f64::INFINITY`
//! are gated out: such a pair is never chosen. Among all assignments that use only allowed pairs,
//! [`assign`] returns one with the most pairs and, among those, the least total cost.
//!
//! # Method
//! The shortest-augmenting-path form of Kuhn-Munkres with row and column potentials (the form
//! Jonker and Volgenant made popular), O(n² m) for n ≤ m. It needs every entry finite, so
//! forbidden entries are replaced by one large finite cost and the pairs that land on it are
//! dropped afterwards. The costs are first divided by their largest magnitude, so that cost lies
//! in [-1, 1] and a big cost of 2n + 1 outweighs any difference in the finite part (n pairs of
//! at most 1 each against n of at least -1): one forbidden pair fewer always wins. Scaling also
//! keeps the sums far from overflow whatever the magnitude of the input. Costs that differ by
//! less than about 1e-15 of the largest magnitude are ties.

use crate::error::{CoreError, Result};

/// For each of `rows` rows, the column it is assigned to, or `None`.
///
/// `cost` is the `rows` x `cols` matrix in row-major order. Entries equal to `f64::INFINITY` are
/// forbidden pairs. Negative costs are allowed. The result maximises the number of assigned rows
/// first and then minimises the sum of their costs; no column is used twice.
///
/// # Errors
/// [`CoreError::LengthMismatch`] if `cost.len() != rows * cols` (or that product overflows), and
/// [`CoreError::NotFinite`] naming `cost[r][c]` for a NaN or `-inf` entry.
pub fn assign(cost: &[f64], rows: usize, cols: usize) -> Result<Vec<Option<usize>>> {
    let expected = rows.checked_mul(cols);
    if expected != Some(cost.len()) {
        return Err(CoreError::LengthMismatch {
            what: "assignment cost matrix",
            left_name: "cost",
            left: cost.len(),
            right_name: "rows * cols",
            right: expected.unwrap_or(usize::MAX),
        });
    }
    for (k, &c) in cost.iter().enumerate() {
        if c.is_nan() || c == f64::NEG_INFINITY {
            return Err(CoreError::NotFinite {
                field: format!("cost[{}][{}]", k / cols, k % cols),
                value: c,
            });
        }
    }
    if rows == 0 || cols == 0 {
        return Ok(vec![None; rows]);
    }

    let largest = cost.iter().filter(|c| c.is_finite()).fold(0.0_f64, |m, c| m.max(c.abs()));
    let scale = if largest > 0.0 { largest } else { 1.0 };
    // The solver wants at least as many columns as rows; a tall matrix is solved transposed.
    let transposed = rows > cols;
    let (n, m) = if transposed { (cols, rows) } else { (rows, cols) };
    let big = 2.0 * n as f64 + 1.0;
    let entry = |i: usize, j: usize| {
        let c = if transposed { cost[j * cols + i] } else { cost[i * cols + j] };
        if c.is_finite() {
            c / scale
        } else {
            big
        }
    };

    let col_of_row = hungarian(n, m, entry);

    let allowed = |i: usize, j: usize| {
        let c = if transposed { cost[j * cols + i] } else { cost[i * cols + j] };
        c.is_finite()
    };
    let mut out = vec![None; rows];
    for (i, &j) in col_of_row.iter().enumerate() {
        if !allowed(i, j) {
            continue;
        }
        if transposed {
            out[j] = Some(i);
        } else {
            out[i] = Some(j);
        }
    }
    Ok(out)
}

/// Minimum-cost assignment of every one of `n` rows to a distinct one of `m >= n` columns, with
/// all costs finite; returns the column of each row.
fn hungarian(n: usize, m: usize, a: impl Fn(usize, usize) -> f64) -> Vec<usize> {
    // Index 0 is a virtual column/row that roots each augmenting search; real ones are 1-based.
    let mut u = vec![0.0_f64; n + 1];
    let mut v = vec![0.0_f64; m + 1];
    // row_of[j]: the row holding column j (0 = free).
    let mut row_of = vec![0_usize; m + 1];
    let mut way = vec![0_usize; m + 1];
    let mut minv = vec![0.0_f64; m + 1];
    let mut used = vec![false; m + 1];
    for i in 1..=n {
        row_of[0] = i;
        let mut j0 = 0;
        minv.fill(f64::INFINITY);
        used.fill(false);
        // Grow a tree of tight edges from row i until it reaches a free column. Each pass marks
        // one more column used; fewer than n <= m are used before, so a free one is always left,
        // and with finite costs its reduced cost is finite: delta is finite and j1 is real.
        loop {
            used[j0] = true;
            let i0 = row_of[j0];
            let mut delta = f64::INFINITY;
            let mut j1 = 0;
            for j in 1..=m {
                if used[j] {
                    continue;
                }
                let reduced = a(i0 - 1, j - 1) - u[i0] - v[j];
                if reduced < minv[j] {
                    minv[j] = reduced;
                    way[j] = j0;
                }
                if minv[j] < delta {
                    delta = minv[j];
                    j1 = j;
                }
            }
            for j in 0..=m {
                if used[j] {
                    u[row_of[j]] += delta;
                    v[j] -= delta;
                } else {
                    minv[j] -= delta;
                }
            }
            j0 = j1;
            if row_of[j0] == 0 {
                break;
            }
        }
        // Flip the augmenting path back to the root.
        while j0 != 0 {
            let j1 = way[j0];
            row_of[j0] = row_of[j1];
            j0 = j1;
        }
    }
    let mut col_of_row = vec![0_usize; n];
    for j in 1..=m {
        if row_of[j] != 0 {
            col_of_row[row_of[j] - 1] = j - 1;
        }
    }
    col_of_row
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const INF: f64 = f64::INFINITY;

    /// (number of assigned rows, total cost) of an assignment.
    fn score(cost: &[f64], cols: usize, a: &[Option<usize>]) -> (usize, f64) {
        let mut n = 0;
        let mut total = 0.0;
        for (i, j) in a.iter().enumerate() {
            if let Some(j) = j {
                let c = cost[i * cols + j];
                assert!(c.is_finite(), "forbidden pair ({i}, {j}) chosen");
                n += 1;
                total += c;
            }
        }
        (n, total)
    }

    fn is_injective(a: &[Option<usize>]) -> bool {
        let mut seen: Vec<usize> = a.iter().flatten().copied().collect();
        let len = seen.len();
        seen.sort_unstable();
        seen.dedup();
        seen.len() == len
    }

    /// Best (most pairs, then least cost) over every partial assignment, by counting through
    /// every map from rows to {none, column 0, ..} in base `cols + 1`.
    fn brute_force(cost: &[f64], rows: usize, cols: usize) -> (usize, f64) {
        let base = cols + 1;
        let mut best = (0, 0.0);
        for code in 0..base.pow(rows as u32) {
            let mut rest = code;
            let a: Vec<Option<usize>> = (0..rows)
                .map(|_| {
                    let digit = rest % base;
                    rest /= base;
                    digit.checked_sub(1)
                })
                .collect();
            let feasible =
                a.iter().enumerate().all(|(i, j)| j.is_none_or(|j| cost[i * cols + j].is_finite()));
            if !feasible || !is_injective(&a) {
                continue;
            }
            let (n, total) = score(cost, cols, &a);
            if n > best.0 || (n == best.0 && total < best.1) {
                best = (n, total);
            }
        }
        best
    }

    #[test]
    fn optimum_beats_greedy_nearest_first() {
        // Greedy takes the cheapest pair (0,0) first and is left with (1,1): 1 + 100.
        let cost = [1.0, 2.0, 2.0, 100.0];
        let a = assign(&cost, 2, 2).unwrap();
        assert_eq!(a, vec![Some(1), Some(0)]);
        assert_eq!(score(&cost, 2, &a), (2, 4.0));
    }

    #[test]
    fn more_pairs_win_over_lower_cost() {
        // Row 1 can only take column 0; giving row 0 its cheaper column 0 would strand row 1.
        let cost = [1.0, 5.0, 1.0, INF];
        let a = assign(&cost, 2, 2).unwrap();
        assert_eq!(a, vec![Some(1), Some(0)]);
    }

    #[test]
    fn forbidden_pairs_are_never_chosen() {
        let cost = [1.0, INF, 2.0, INF, INF, INF];
        let a = assign(&cost, 3, 2).unwrap();
        assert_eq!(a, vec![Some(0), None, None]);
        let all_forbidden = [INF; 6];
        assert_eq!(assign(&all_forbidden, 2, 3).unwrap(), vec![None, None]);
    }

    #[test]
    fn rectangular_both_ways() {
        let wide = [3.0, 1.0, 2.0, 1.0, 3.0, 3.0];
        assert_eq!(assign(&wide, 2, 3).unwrap(), vec![Some(1), Some(0)]);
        // The transpose of `wide`: each column finds its row.
        let tall = [3.0, 1.0, 1.0, 3.0, 2.0, 3.0];
        assert_eq!(assign(&tall, 3, 2).unwrap(), vec![Some(1), Some(0), None]);
    }

    #[test]
    fn empty_and_huge_costs() {
        assert_eq!(assign(&[], 0, 4).unwrap(), Vec::<Option<usize>>::new());
        assert_eq!(assign(&[], 3, 0).unwrap(), vec![None, None, None]);
        let cost = [1e300, 2e300, 2e300, 1e308];
        assert_eq!(assign(&cost, 2, 2).unwrap(), vec![Some(1), Some(0)]);
        let tiny = [1e-300, 2e-300, 2e-300, 1e-290];
        assert_eq!(assign(&tiny, 2, 2).unwrap(), vec![Some(1), Some(0)]);
    }

    #[test]
    fn bad_input_is_an_error() {
        let err = assign(&[0.0, f64::NAN, 1.0, 2.0], 2, 2).unwrap_err();
        assert!(err.to_string().contains("cost[0][1]"), "{err}");
        let err = assign(&[0.0, 1.0, f64::NEG_INFINITY], 1, 3).unwrap_err();
        assert!(err.to_string().contains("cost[0][2]"), "{err}");
        let err = assign(&[0.0; 5], 2, 3).unwrap_err();
        assert!(matches!(err, CoreError::LengthMismatch { left: 5, right: 6, .. }), "{err}");
        let err = assign(&[], usize::MAX, 2).unwrap_err();
        assert!(matches!(err, CoreError::LengthMismatch { .. }), "{err}");
    }

    fn matrix() -> impl Strategy<Value = (usize, usize, Vec<f64>)> {
        (0_usize..=6, 0_usize..=6).prop_flat_map(|(r, c)| {
            let entry = prop_oneof![
                3 => -20.0_f64..20.0,
                1 => Just(INF),
                // Repeated values make ties, where a careless solver goes wrong.
                1 => Just(1.0),
            ];
            (Just(r), Just(c), proptest::collection::vec(entry, r * c))
        })
    }

    proptest! {
        #[test]
        fn matches_brute_force((rows, cols, cost) in matrix()) {
            let a = assign(&cost, rows, cols).unwrap();
            prop_assert_eq!(a.len(), rows);
            prop_assert!(is_injective(&a));
            prop_assert!(a.iter().flatten().all(|&j| j < cols));
            let (n, total) = score(&cost, cols, &a);
            let (best_n, best_total) = brute_force(&cost, rows, cols);
            prop_assert_eq!(n, best_n);
            prop_assert!((total - best_total).abs() < 1e-9, "{} vs {}", total, best_total);
        }
    }
}
