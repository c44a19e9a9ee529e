//! The ray caster: the nearest surface along a beam, found with parry2d's ray queries.

use nalgebra::{Isometry2, Point2, Vector2};
use parry2d_f64::query::{Ray, RayCast, RayIntersection};
use parry2d_f64::shape::{Ball, Cuboid, Segment};

/// A shape in its own frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    /// A segment between two points (walls and glass are chains of these).
    Segment(Point2<f64>, Point2<f64>),
    /// A disc of the given radius.
    Ball(f64),
    /// A rectangle with the given half extents.
    Cuboid(Vector2<f64>),
}

impl Shape {
    fn to_parry(self) -> Box<dyn parry2d_f64::shape::Shape> {
        match self {
            Shape::Segment(a, b) => Box::new(Segment::new(a, b)),
            Shape::Ball(r) => Box::new(Ball::new(r)),
            Shape::Cuboid(h) => Box::new(Cuboid::new(h)),
        }
    }
}

/// What a beam that ends on a surface reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Surface {
    /// Walls and static obstacles.
    Static,
    /// A glass pane with its pass and reflect probabilities.
    Glass {
        /// Probability that a beam passes through.
        pass: f64,
        /// Probability that a beam is mirrored.
        reflect: f64,
    },
    /// Mover number k.
    Mover(usize),
}

/// A placed shape with the surface it stands for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obstacle {
    /// Where the shape is.
    pub placement: Isometry2<f64>,
    /// Its geometry.
    pub shape: Shape,
    /// What a hit on it means.
    pub surface: Surface,
    /// Diffuse reflectance 0..1 at the lidar's wavelength (used by the realistic noise model).
    pub reflectivity: f64,
}

/// Reflectance of a surface the world file gives none for: painted walls and shelves, about
/// mid-grey (an engineering choice; painted surfaces range from ~0.1 to ~0.9 in the near infrared).
pub const DEFAULT_REFLECTIVITY: f64 = 0.5;

/// The nearest hit of a ray.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Distance from the ray's origin (the direction is a unit vector).
    pub range: f64,
    /// Index of the obstacle that was hit.
    pub obstacle: usize,
}

/// The nearest hit of a ray with the surface normal there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormalHit {
    /// Distance from the ray's origin (the direction is a unit vector).
    pub range: f64,
    /// Index of the obstacle that was hit.
    pub obstacle: usize,
    /// Unit normal of the surface at the hit (zero when the origin is inside a solid shape).
    pub normal: Vector2<f64>,
}

impl Obstacle {
    /// A shape at `placement` standing for `surface`, of the default reflectivity.
    pub fn new(placement: Isometry2<f64>, shape: Shape, surface: Surface) -> Self {
        Self { placement, shape, surface, reflectivity: DEFAULT_REFLECTIVITY }
    }

    /// The same obstacle with another reflectivity.
    pub fn with_reflectivity(self, reflectivity: f64) -> Self {
        Self { reflectivity, ..self }
    }

    /// The hit of the ray on this obstacle within `max_range`, with the normal there.
    pub fn cast_with_normal(&self, ray: &Ray, max_range: f64) -> Option<RayIntersection> {
        match self.shape {
            Shape::Segment(a, b) => Segment::new(a, b).cast_ray_and_get_normal(&self.placement, ray, max_range, true),
            Shape::Ball(r) => Ball::new(r).cast_ray_and_get_normal(&self.placement, ray, max_range, true),
            Shape::Cuboid(h) => Cuboid::new(h).cast_ray_and_get_normal(&self.placement, ray, max_range, true),
        }
    }

    /// Distance along the ray to this obstacle, if it is hit within `max_range`.
    /// Solid shapes report 0 when the origin is inside them.
    pub fn cast(&self, ray: &Ray, max_range: f64) -> Option<f64> {
        match self.shape {
            Shape::Segment(a, b) => {
                Segment::new(a, b).cast_ray(&self.placement, ray, max_range, true)
            }
            Shape::Ball(r) => Ball::new(r).cast_ray(&self.placement, ray, max_range, true),
            Shape::Cuboid(h) => Cuboid::new(h).cast_ray(&self.placement, ray, max_range, true),
        }
    }

    /// Distance between this obstacle's surface and another's (0 when they overlap).
    pub fn distance(&self, other: &Obstacle) -> f64 {
        let (a, b) = (self.shape.to_parry(), other.shape.to_parry());
        // Every pair of these three shapes is supported; an unsupported pair would count as touching.
        parry2d_f64::query::distance(&self.placement, a.as_ref(), &other.placement, b.as_ref())
            .unwrap_or(0.0)
    }

    /// The obstacle's axis-aligned bounding box.
    pub fn aabb(&self) -> parry2d_f64::bounding_volume::Aabb {
        self.shape.to_parry().compute_aabb(&self.placement)
    }

    /// Distance from `point` to this obstacle (0 inside a solid shape).
    pub fn distance_to_point(&self, point: Point2<f64>) -> f64 {
        use parry2d_f64::query::PointQuery;
        match self.shape {
            Shape::Segment(a, b) => Segment::new(a, b).distance_to_point(&self.placement, &point, true),
            Shape::Ball(r) => Ball::new(r).distance_to_point(&self.placement, &point, true),
            Shape::Cuboid(h) => Cuboid::new(h).distance_to_point(&self.placement, &point, true),
        }
    }

    /// The unit normal of a segment obstacle (for mirroring beams off glass).
    pub fn segment_normal(&self) -> Option<Vector2<f64>> {
        match self.shape {
            Shape::Segment(a, b) => {
                let d = self.placement * b - self.placement * a;
                let n = Vector2::new(-d.y, d.x);
                (n.norm() > 0.0).then(|| n / n.norm())
            }
            _ => None,
        }
    }
}

/// The nearest obstacle along the ray from `origin` in unit direction `dir` within `max_range`,
/// leaving out the obstacle `skip` (the pane a beam has just passed through or bounced off).
pub fn nearest_hit(
    obstacles: &[Obstacle],
    origin: Point2<f64>,
    dir: Vector2<f64>,
    max_range: f64,
    skip: Option<usize>,
) -> Option<Hit> {
    let ray = Ray::new(origin, dir);
    let mut best: Option<Hit> = None;
    let mut limit = max_range;
    for (i, o) in obstacles.iter().enumerate() {
        if Some(i) == skip {
            continue;
        }
        if let Some(range) = o.cast(&ray, limit) {
            if best.is_none_or(|b| range < b.range) {
                best = Some(Hit { range, obstacle: i });
                limit = range;
            }
        }
    }
    best
}

/// Like [`nearest_hit`], with the surface normal at the hit (for the angle of incidence).
pub fn nearest_hit_with_normal(
    obstacles: &[Obstacle],
    origin: Point2<f64>,
    dir: Vector2<f64>,
    max_range: f64,
    skip: Option<usize>,
) -> Option<NormalHit> {
    let ray = Ray::new(origin, dir);
    let mut best: Option<NormalHit> = None;
    let mut limit = max_range;
    for (i, o) in obstacles.iter().enumerate() {
        if Some(i) == skip {
            continue;
        }
        if let Some(hit) = o.cast_with_normal(&ray, limit) {
            if best.is_none_or(|b| hit.time_of_impact < b.range) {
                let n = hit.normal;
                let normal = if n.norm() > 0.0 && n.iter().all(|v| v.is_finite()) { n / n.norm() } else { Vector2::zeros() };
                best = Some(NormalHit { range: hit.time_of_impact, obstacle: i, normal });
                limit = hit.time_of_impact;
            }
        }
    }
    best
}

/// The segments of a polyline as static or glass obstacles.
pub fn polyline(points: &[[f64; 2]], closed: bool, surface: Surface) -> Vec<Obstacle> {
    let pts: Vec<Point2<f64>> = points.iter().map(|p| Point2::new(p[0], p[1])).collect();
    let mut out: Vec<Obstacle> = pts
        .windows(2)
        .map(|w| Obstacle::new(Isometry2::identity(), Shape::Segment(w[0], w[1]), surface))
        .collect();
    if closed && pts.len() > 2 {
        if let (Some(&first), Some(&last)) = (pts.first(), pts.last()) {
            out.push(Obstacle::new(Isometry2::identity(), Shape::Segment(last, first), surface));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn wall(a: [f64; 2], b: [f64; 2]) -> Obstacle {
        polyline(&[a, b], false, Surface::Static)[0]
    }

    fn range(obstacles: &[Obstacle], origin: [f64; 2], angle_deg: f64) -> Option<f64> {
        let a = angle_deg.to_radians();
        nearest_hit(obstacles, Point2::new(origin[0], origin[1]), Vector2::new(a.cos(), a.sin()), 100.0, None)
            .map(|h| h.range)
    }

    #[test]
    fn hand_computed_ranges() {
        let w = [wall([2.0, -5.0], [2.0, 5.0])];
        assert!((range(&w, [0.0, 0.0], 0.0).unwrap() - 2.0).abs() < 1e-12);
        assert!((range(&w, [0.0, 0.0], 45.0).unwrap() - 2.0 * 2f64.sqrt()).abs() < 1e-12);
        assert!((range(&w, [0.0, 0.0], 60.0).unwrap() - 4.0).abs() < 1e-12);
        assert_eq!(range(&w, [0.0, 0.0], 90.0), None);
        assert_eq!(range(&w, [0.0, 0.0], 180.0), None);

        let ball = [Obstacle::new(Isometry2::translation(3.0, 0.0), Shape::Ball(0.5), Surface::Mover(0))];
        assert!((range(&ball, [0.0, 0.0], 0.0).unwrap() - 2.5).abs() < 1e-12);
        // Tangent-ish beam: sin(a) = 0.5/3 just grazes the circle.
        let graze = (0.5f64 / 3.0).asin().to_degrees();
        assert!(range(&ball, [0.0, 0.0], graze - 0.01).is_some());
        assert_eq!(range(&ball, [0.0, 0.0], graze + 0.5), None);

        // A box of half extents (1, 0.5) rotated by 90° at (0, 4): its near face is at y = 3.
        let boxed = [Obstacle::new(
            Isometry2::new(Vector2::new(0.0, 4.0), std::f64::consts::FRAC_PI_2),
            Shape::Cuboid(Vector2::new(1.0, 0.5)),
            Surface::Static,
        )];
        assert!((range(&boxed, [0.0, 0.0], 90.0).unwrap() - 3.0).abs() < 1e-12);
    }

    #[test]
    fn nearest_of_several_and_skip() {
        let w = [wall([2.0, -5.0], [2.0, 5.0]), wall([1.0, -5.0], [1.0, 5.0])];
        let hit = nearest_hit(&w, Point2::origin(), Vector2::x(), 100.0, None).unwrap();
        assert_eq!((hit.obstacle, hit.range), (1, 1.0));
        let hit = nearest_hit(&w, Point2::origin(), Vector2::x(), 100.0, Some(1)).unwrap();
        assert_eq!((hit.obstacle, hit.range), (0, 2.0));
        assert!(nearest_hit(&w, Point2::origin(), Vector2::x(), 0.5, None).is_none());
    }

    #[test]
    fn normal_hits_agree_with_plain_hits_and_give_the_incidence() {
        let w = [wall([2.0, -5.0], [2.0, 5.0])];
        let a = 60f64.to_radians();
        let dir = Vector2::new(a.cos(), a.sin());
        let plain = nearest_hit(&w, Point2::origin(), dir, 100.0, None).expect("hit");
        let hit = nearest_hit_with_normal(&w, Point2::origin(), dir, 100.0, None).expect("hit");
        assert!((hit.range - plain.range).abs() < 1e-12 && hit.obstacle == plain.obstacle);
        let incidence = dir.dot(&hit.normal).abs().acos().to_degrees();
        assert!((incidence - 60.0).abs() < 1e-9, "{incidence}");
        assert!(nearest_hit_with_normal(&w, Point2::origin(), -dir, 100.0, None).is_none());
    }

    fn star_polygon() -> impl Strategy<Value = Vec<[f64; 2]>> {
        // A star-shaped polygon around the origin: radii at increasing angles.
        (3usize..24).prop_flat_map(|n| {
            prop::collection::vec(0.5f64..20.0, n).prop_map(move |radii| {
                radii
                    .iter()
                    .enumerate()
                    .map(|(i, r)| {
                        let a = std::f64::consts::TAU * i as f64 / radii.len() as f64;
                        [r * a.cos(), r * a.sin()]
                    })
                    .collect()
            })
        })
    }

    proptest! {
        /// A ray from inside a closed wall always meets it, and never further than the wall's
        /// farthest corner: no ray slips through a joint between segments.
        #[test]
        fn ray_never_passes_through_a_closed_wall(
            poly in star_polygon(),
            angle in 0.0f64..std::f64::consts::TAU,
            shrink in 0.0f64..0.45,
        ) {
            let walls = polyline(&poly, true, Surface::Static);
            // Any point of the kernel near the origin: a fraction of the smallest radius.
            let r_min = poly.iter().map(|p| (p[0] * p[0] + p[1] * p[1]).sqrt()).fold(f64::INFINITY, f64::min);
            let origin = Point2::new(shrink * r_min * angle.sin(), -shrink * r_min * angle.cos());
            let dir = Vector2::new(angle.cos(), angle.sin());
            let hit = nearest_hit(&walls, origin, dir, 1e3, None);
            prop_assert!(hit.is_some(), "ray escaped the closed wall");
            let farthest = poly.iter().map(|p| (Point2::new(p[0], p[1]) - origin).norm()).fold(0.0, f64::max);
            prop_assert!(hit.map_or(f64::INFINITY, |h| h.range) <= farthest + 1e-9);
        }
    }
}
