//! Flood fill: the cells of a mask 4-connected to a seed cell (the free space a robot can
//! reach from where it stands, for scoring coverage).

use std::collections::VecDeque;

use crate::error::{CoreError, Result};

/// Which cells of `open` (row-major, `width` × `height`, row 0 at the bottom) are 4-connected
/// to `seed` (ix, iy) through open cells; none when the seed itself is closed. Errors when the
/// mask's length is not `width * height` or the seed is off the grid.
pub fn flood_fill(open: &[bool], width: usize, height: usize, seed: (usize, usize)) -> Result<Vec<bool>> {
    if open.len() != width.saturating_mul(height) {
        return Err(CoreError::LengthMismatch {
            what: "flood fill",
            left_name: "mask",
            left: open.len(),
            right_name: "width * height",
            right: width.saturating_mul(height),
        });
    }
    let (sx, sy) = seed;
    for (field, v, n) in [("seed.ix", sx, width), ("seed.iy", sy, height)] {
        if v >= n {
            return Err(CoreError::OutOfRange {
                field: field.into(),
                value: v as f64,
                expected: format!("a cell index below {n}"),
            });
        }
    }
    let mut reached = vec![false; open.len()];
    let start = sy * width + sx;
    if !open[start] {
        return Ok(reached);
    }
    reached[start] = true;
    let mut queue = VecDeque::from([start]);
    while let Some(i) = queue.pop_front() {
        let (x, y) = (i % width, i / width);
        let neighbours = [
            (x + 1 < width).then(|| i + 1),
            (x > 0).then(|| i - 1),
            (y + 1 < height).then(|| i + width),
            (y > 0).then(|| i - width),
        ];
        for j in neighbours.into_iter().flatten() {
            if open[j] && !reached[j] {
                reached[j] = true;
                queue.push_back(j);
            }
        }
    }
    Ok(reached)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A mask from rows of text, top row first: `.` open, anything else closed.
    fn mask(rows: &[&str]) -> (Vec<bool>, usize, usize) {
        let (w, h) = (rows[0].len(), rows.len());
        let cells = rows.iter().rev().flat_map(|r| r.chars().map(|c| c == '.')).collect();
        (cells, w, h)
    }

    #[test]
    fn fills_what_is_four_connected_to_the_seed() {
        let (open, w, h) = mask(&[
            "..#..", //
            "..#..", //
            "###.#", //
            "...#.", //
        ]);
        let got = flood_fill(&open, w, h, (0, 0)).expect("ok");
        // The bottom-left run only: a diagonal step does not connect.
        let want: Vec<bool> = (0..w * h).map(|i| i < 3).collect();
        assert_eq!(got, want);
        let top_right = flood_fill(&open, w, h, (4, 3)).expect("ok");
        assert_eq!(top_right.iter().filter(|&&r| r).count(), 5, "the right room and its passage down");
        assert!(top_right[w + 3] && !top_right[4]);
        assert!(flood_fill(&open, w, h, (2, 3)).expect("ok").iter().all(|&r| !r), "a closed seed reaches nothing");
    }

    #[test]
    fn bad_input_is_named() {
        let (open, w, h) = mask(&["..", ".."]);
        assert!(flood_fill(&open, w, h, (2, 0)).unwrap_err().to_string().contains("seed.ix"));
        assert!(flood_fill(&open, w, h, (0, 5)).unwrap_err().to_string().contains("seed.iy"));
        assert!(flood_fill(&open[..3], w, h, (0, 0)).unwrap_err().to_string().contains("mask"));
    }
}
