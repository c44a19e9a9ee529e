//! The smooth map scans are matched against: the squared distance to the nearest map point, on a
//! regular grid.
//!
//! Each cell holds `d²`, the squared distance from the cell's centre to the nearest map surface
//! segment ([`super::preprocess::scan_segments`]; exact, not to the nearest occupied cell: the
//! field is then free of the half-cell quantisation a rasterised occupancy grid would have),
//! capped at `(4σ)²`. Between cell centres it is interpolated with Catmull-Rom bicubic splines.
//! Those reproduce quadratics exactly, and near a straight wall or an isolated point `d²` *is* a
//! quadratic, so the
//! interpolated distance has no bias from where the surface falls within its cells —
//! interpolating a peaked likelihood `exp(-d²/2σ²)` instead shifts every surface towards the
//! nearest cell centre by millimetres. The likelihood `exp(-d²/2σ²)` is what the correlative
//! search scores ([`LikelihoodField::likelihood`]); the refinement minimises the distances.

use nalgebra::{Point2, Vector2};

use super::preprocess::Segment;

/// Side, in cells, of the tiles [`LikelihoodField::insert`] reports changes in.
pub const TILE: usize = 16;

/// A capped squared-distance field on a grid, with the likelihood derived from it.
#[derive(Debug, Clone, PartialEq)]
pub struct LikelihoodField {
    /// World position of the centre of cell (0, 0).
    origin: Point2<f64>,
    resolution: f64,
    width: usize,
    height: usize,
    sigma: f64,
    cap: f64,
    d2: Vec<f32>,
}

impl LikelihoodField {
    /// The field of `segments` (world frame) at `resolution` metres per cell with kernel width
    /// `sigma`.
    ///
    /// Distances are exact up to `4σ` and capped there. The grid covers the points' bounding
    /// box plus `margin` and `4σ` on every side; an empty point set gives a small field at the
    /// cap everywhere. `resolution` and `sigma` must be positive (the caller validates its
    /// configuration).
    pub fn build(segments: &[Segment], resolution: f64, sigma: f64, margin: f64) -> Self {
        // Capped at 4σ so that interpolation is exact out to the 2.5σ the refinement uses:
        // cells within two of the cap see it in their spline.
        let cutoff = 4.0 * sigma;
        let cap = cutoff * cutoff;
        let (mut lo, mut hi) = (Point2::new(f64::INFINITY, f64::INFINITY), Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY));
        for p in segments.iter().flat_map(|(a, b)| [a, b]) {
            lo = Point2::new(lo.x.min(p.x), lo.y.min(p.y));
            hi = Point2::new(hi.x.max(p.x), hi.y.max(p.y));
        }
        if !(lo.x.is_finite() && hi.x.is_finite() && lo.y.is_finite() && hi.y.is_finite()) {
            return Self { origin: Point2::origin(), resolution, width: 4, height: 4, sigma, cap, d2: vec![cap as f32; 16] };
        }
        let pad = margin + cutoff + 3.0 * resolution;
        let origin = Point2::new(lo.x - pad, lo.y - pad);
        let width = ((hi.x - lo.x + 2.0 * pad) / resolution).ceil() as usize + 1;
        let height = ((hi.y - lo.y + 2.0 * pad) / resolution).ceil() as usize + 1;
        let mut field = Self { origin, resolution, width, height, sigma, cap, d2: vec![cap as f32; width * height] };
        field.insert(segments);
        field
    }

    /// Whether every segment lies far enough inside the grid that [`LikelihoodField::insert`]
    /// would record its whole reach.
    pub fn covers(&self, segments: &[Segment]) -> bool {
        let reach = self.cap.sqrt() + 2.0 * self.resolution;
        let (x0, y0) = (self.origin.x + reach, self.origin.y + reach);
        let (x1, y1) = (self.origin.x + (self.width - 1) as f64 * self.resolution - reach, self.origin.y + (self.height - 1) as f64 * self.resolution - reach);
        segments.iter().flat_map(|(a, b)| [a, b]).all(|p| p.x >= x0 && p.x <= x1 && p.y >= y0 && p.y <= y1)
    }

    /// Adds `segments` (world frame) to the field; returns the tiles of [`TILE`] × [`TILE`]
    /// cells whose values may have changed, as a row-major flag per tile
    /// ([`LikelihoodField::tiles`] a side). Parts of segments off the grid are clipped.
    pub fn insert(&mut self, segments: &[Segment]) -> Vec<bool> {
        let (tw, th) = self.tiles();
        let mut dirty = vec![false; tw * th];
        let res = self.resolution;
        let reach = self.cap.sqrt() + res;
        let (w, h) = (self.width as isize, self.height as isize);
        let cell = |v: f64, o: f64, n: isize| (((v - o) / res).floor() as isize).clamp(0, n - 1);
        for (a, b) in segments {
            if !(a.x.is_finite() && a.y.is_finite() && b.x.is_finite() && b.y.is_finite()) {
                continue;
            }
            let ab = b - a;
            let len2 = ab.norm_squared();
            let inv_len2 = if len2 > 0.0 { 1.0 / len2 } else { 0.0 };
            let (x0, x1) = (cell(a.x.min(b.x) - reach, self.origin.x, w), cell(a.x.max(b.x) + reach, self.origin.x, w) + 1);
            let (y0, y1) = (cell(a.y.min(b.y) - reach, self.origin.y, h), cell(a.y.max(b.y) + reach, self.origin.y, h) + 1);
            let (x1, y1) = (x1.min(w - 1), y1.min(h - 1));
            // Cell centres relative to a, so that the loop is a few multiply-adds per cell.
            let ox = self.origin.x - a.x;
            for iy in y0..=y1 {
                let ry = self.origin.y + iy as f64 * res - a.y;
                let row = &mut self.d2[iy as usize * self.width..(iy as usize + 1) * self.width];
                for ix in x0..=x1 {
                    let rx = ox + ix as f64 * res;
                    let t = ((rx * ab.x + ry * ab.y) * inv_len2).clamp(0.0, 1.0);
                    let (dx, dy) = (rx - ab.x * t, ry - ab.y * t);
                    let dd = (dx * dx + dy * dy) as f32;
                    let slot = &mut row[ix as usize];
                    if dd < *slot {
                        *slot = dd;
                    }
                }
            }
            if x1 >= x0 && y1 >= y0 {
                for ty in (y0 as usize / TILE)..=(y1 as usize / TILE) {
                    for tx in (x0 as usize / TILE)..=(x1 as usize / TILE) {
                        dirty[ty * tw + tx] = true;
                    }
                }
            }
        }
        dirty
    }

    /// Sets every cell to the cap: a field of the same extent with nothing in it.
    pub fn clear(&mut self) {
        let cap = self.cap as f32;
        self.d2.iter_mut().for_each(|v| *v = cap);
    }

    /// Tiles of [`TILE`] cells along x and y.
    pub fn tiles(&self) -> (usize, usize) {
        (self.width.div_ceil(TILE), self.height.div_ceil(TILE))
    }

    /// Metres per cell.
    pub fn resolution(&self) -> f64 {
        self.resolution
    }

    /// Cells along x.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Cells along y.
    pub fn height(&self) -> usize {
        self.height
    }

    /// World position of the centre of cell (0, 0).
    pub fn origin(&self) -> Point2<f64> {
        self.origin
    }

    /// The distance (4σ) at which the field is capped, squared.
    pub fn cap(&self) -> f64 {
        self.cap
    }

    /// The likelihood `exp(-d²/2σ²)` of cell (ix, iy); 0 outside the grid and at the cap.
    #[inline]
    pub fn likelihood(&self, ix: isize, iy: isize) -> f32 {
        if ix < 0 || iy < 0 || ix >= self.width as isize || iy >= self.height as isize {
            return 0.0;
        }
        let d2 = self.d2[iy as usize * self.width + ix as usize];
        // Compared in f32, the type the cap was stored in.
        if d2 >= self.cap as f32 {
            0.0
        } else {
            (-f64::from(d2) / (2.0 * self.sigma * self.sigma)).exp() as f32
        }
    }

    /// The likelihood `exp(-d²/2σ²)` at an interpolated squared distance.
    #[inline]
    pub fn likelihood_of(&self, d2: f64) -> f64 {
        if d2 >= self.cap {
            0.0
        } else {
            (-d2.max(0.0) / (2.0 * self.sigma * self.sigma)).exp()
        }
    }

    /// The bicubic (Catmull-Rom) interpolated squared distance at `p` and its gradient in
    /// world units; `None` off the grid (or for a NaN point), where the map says nothing.
    pub fn squared_distance(&self, p: Point2<f64>) -> Option<(f64, Vector2<f64>)> {
        let fx = (p.x - self.origin.x) / self.resolution;
        let fy = (p.y - self.origin.y) / self.resolution;
        if !(fx > 1.0 && fy > 1.0 && fx < self.width as f64 - 3.0 && fy < self.height as f64 - 3.0) {
            return None;
        }
        let (ix, iy) = (fx.floor() as isize, fy.floor() as isize);
        let (tx, ty) = (fx - ix as f64, fy - iy as f64);
        let (wx, dwx) = catmull_rom(tx);
        let (wy, dwy) = catmull_rom(ty);
        let (mut v, mut gx, mut gy) = (0.0, 0.0, 0.0);
        for (j, (&wyj, &dwyj)) in wy.iter().zip(&dwy).enumerate() {
            let base = (iy - 1 + j as isize) as usize * self.width + (ix - 1) as usize;
            let row = &self.d2[base..base + 4];
            let (mut r, mut dr) = (0.0, 0.0);
            for i in 0..4 {
                let c = f64::from(row[i]);
                r += wx[i] * c;
                dr += dwx[i] * c;
            }
            v += wyj * r;
            gx += wyj * dr;
            gy += dwyj * r;
        }
        Some((v, Vector2::new(gx, gy) / self.resolution))
    }
}

/// Catmull-Rom weights of the four samples around `t` ∈ [0, 1) and their derivatives in `t`.
#[inline]
fn catmull_rom(t: f64) -> ([f64; 4], [f64; 4]) {
    let t2 = t * t;
    let t3 = t2 * t;
    (
        [
            0.5 * (-t3 + 2.0 * t2 - t),
            0.5 * (3.0 * t3 - 5.0 * t2 + 2.0),
            0.5 * (-3.0 * t3 + 4.0 * t2 + t),
            0.5 * (t3 - t2),
        ],
        [
            0.5 * (-3.0 * t2 + 4.0 * t - 1.0),
            0.5 * (9.0 * t2 - 10.0 * t),
            0.5 * (-9.0 * t2 + 8.0 * t + 1.0),
            0.5 * (3.0 * t2 - 2.0 * t),
        ],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wall() -> Vec<Segment> {
        (0..40).map(|i| (Point2::new(-5.0 + 0.25 * i as f64, 1.0137), Point2::new(-4.75 + 0.25 * i as f64, 1.0137))).collect()
    }

    #[test]
    fn distance_between_cells_is_exact_near_a_wall() {
        let f = LikelihoodField::build(&wall(), 0.05, 0.1, 1.0);
        for k in 0..25 {
            let d = -0.12 + 0.01 * k as f64;
            let (d2, g) = f.squared_distance(Point2::new(-2.0 + 0.0031 * k as f64, 1.0137 + d)).expect("on the grid");
            assert!((d2 - d * d).abs() < 1e-6, "d = {d}: {d2} vs {}", d * d);
            assert!((g.y - 2.0 * d).abs() < 1e-4 && g.x.abs() < 1e-4, "d = {d}: gradient {g}");
        }
        assert!(f.likelihood_of(0.0) == 1.0 && f.likelihood_of(1.0) == 0.0);
        let (cx, cy) = (((-2.0 - f.origin().x) / 0.05).round() as isize, ((1.0137 - f.origin().y) / 0.05).round() as isize);
        assert!(f.likelihood(cx, cy) > 0.9);
        assert_eq!(f.likelihood(cx, cy + 20), 0.0);
    }

    #[test]
    fn off_the_grid_is_none() {
        let f = LikelihoodField::build(&wall(), 0.05, 0.1, 1.0);
        assert!(f.squared_distance(Point2::new(100.0, 0.0)).is_none());
        assert!(f.squared_distance(Point2::new(f64::NAN, 0.0)).is_none());
        assert_eq!(f.likelihood(-1, 0), 0.0);
        let empty = LikelihoodField::build(&[], 0.05, 0.1, 1.0);
        assert_eq!(empty.likelihood(1, 1), 0.0);
    }
}
