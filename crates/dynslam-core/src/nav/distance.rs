//! Exact Euclidean distance transform of a binary grid (Felzenszwalb & Huttenlocher, 2012:
//! *Distance Transforms of Sampled Functions*): one pass of the 1-D lower envelope of parabolas
//! down each column, then one along each row; O(width · height).

/// Squared distances at or above this are "no obstacle" inside the transform.
const FAR: f64 = 1e30;

/// The 1-D squared distance transform of `f` into `d`; `v` and `z` are scratch of length
/// `f.len()` and `f.len() + 1`.
fn transform_1d(f: &[f64], d: &mut [f64], v: &mut [usize], z: &mut [f64]) {
    let n = f.len();
    if n == 0 {
        return;
    }
    let mut k = 0usize;
    v[0] = 0;
    z[0] = f64::NEG_INFINITY;
    z[1] = f64::INFINITY;
    for q in 1..n {
        let fq = f[q] + (q * q) as f64;
        let parabola = |p: usize| (fq - (f[p] + (p * p) as f64)) / (2.0 * (q - p) as f64);
        // `s` is finite (FAR is finite and q > v[k]) so it always exceeds z[0] = -inf: the loop
        // never pops the first parabola.
        let mut s = parabola(v[k]);
        while k > 0 && s <= z[k] {
            k -= 1;
            s = parabola(v[k]);
        }
        k += 1;
        v[k] = q;
        z[k] = s;
        z[k + 1] = f64::INFINITY;
    }
    k = 0;
    for (q, out) in d.iter_mut().enumerate() {
        while z[k + 1] < q as f64 {
            k += 1;
        }
        let p = v[k];
        let dq = q as f64 - p as f64;
        *out = dq * dq + f[p];
    }
}

/// Euclidean distance (in cells, centre to centre) from every cell of a `width × height`
/// row-major grid to the nearest cell where `obstacle` is true; `f32::INFINITY` everywhere
/// when there is none. `obstacle.len()` must be `width * height` (the caller checks).
pub fn distance_transform(obstacle: &[bool], width: usize, height: usize) -> Vec<f32> {
    squared_distance_transform(obstacle, width, height)
        .into_iter()
        .map(|s| if s.is_finite() { s.sqrt() as f32 } else { f32::INFINITY })
        .collect()
}

/// The squared distances of [`distance_transform`] (exact integers), `f64::INFINITY` where no
/// obstacle exists.
pub fn squared_distance_transform(obstacle: &[bool], width: usize, height: usize) -> Vec<f64> {
    let n = width * height;
    debug_assert_eq!(obstacle.len(), n);
    let mut grid: Vec<f64> = obstacle.iter().map(|&o| if o { 0.0 } else { FAR }).collect();
    let len = width.max(height);
    let (mut f, mut d) = (vec![0.0; len], vec![0.0; len]);
    let (mut v, mut z) = (vec![0usize; len], vec![0.0; len + 1]);
    // Columns.
    for x in 0..width {
        for y in 0..height {
            f[y] = grid[y * width + x];
        }
        transform_1d(&f[..height], &mut d[..height], &mut v, &mut z);
        for y in 0..height {
            grid[y * width + x] = d[y];
        }
    }
    // Rows.
    for y in 0..height {
        let row = &mut grid[y * width..(y + 1) * width];
        f[..width].copy_from_slice(row);
        transform_1d(&f[..width], &mut d[..width], &mut v, &mut z);
        row.copy_from_slice(&d[..width]);
    }
    grid.iter_mut().filter(|s| **s >= FAR * 0.5).for_each(|s| *s = f64::INFINITY);
    grid
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn brute(obstacle: &[bool], w: usize, h: usize) -> Vec<f32> {
        (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64, (i / w) as f64);
                let mut best = f64::INFINITY;
                for (j, &o) in obstacle.iter().enumerate() {
                    if o {
                        let (ox, oy) = ((j % w) as f64, (j / w) as f64);
                        best = best.min(((x - ox).powi(2) + (y - oy).powi(2)).sqrt());
                    }
                }
                best as f32
            })
            .collect()
    }

    #[test]
    fn single_obstacle_and_empty_grid() {
        let mut o = vec![false; 5 * 4];
        assert!(distance_transform(&o, 5, 4).iter().all(|d| d.is_infinite()));
        o[4 + 2 * 5] = true;
        let d = distance_transform(&o, 5, 4);
        assert_eq!(d[4 + 2 * 5], 0.0);
        assert!((d[0] - (16.0f32 + 4.0).sqrt()).abs() < 1e-6);
        assert!(distance_transform(&[], 0, 0).is_empty());
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn matches_brute_force(w in 1usize..24, h in 1usize..24, seed in any::<u64>(), density in 0.0f64..0.3) {
            let mut s = seed | 1;
            let o: Vec<bool> = (0..w * h).map(|_| {
                s ^= s << 13; s ^= s >> 7; s ^= s << 17;
                (s % 1000) as f64 / 1000.0 < density
            }).collect();
            let fast = distance_transform(&o, w, h);
            let slow = brute(&o, w, h);
            for (a, b) in fast.iter().zip(&slow) {
                prop_assert!((a == b) || (a - b).abs() < 1e-4, "{} vs {}", a, b);
            }
        }
    }
}
