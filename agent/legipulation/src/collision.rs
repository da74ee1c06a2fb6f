//! Collision shapes: the body box, legs as capsules (parry3d) around their links, the
//! obstacle box. Distances are exact:
//! - link to link: parry's segment-segment closest points, less the two radii;
//! - link to box: the segment-to-box distance in closed form (f64), less the radius.
//!
//! Link-to-box distances used to come from parry's GJK (`query::distance`, f32). Against
//! the closed form on 20 000 random capsule-box pairs (a test below), GJK never came out
//! more than 0.1 mm short, but it came out long in about 3 % of the pairs within 5 cm, by
//! up to 6.6 mm: it stops when a support point repeats, before the distance has converged.
//! An over-long distance is the unsafe direction (a link 1 mm from the body passed a 5 mm
//! margin), and the closed form is also some twenty times cheaper.

use crate::target::ObstacleTarget;
use legi_core::{LegId, JOINTS_PER_LEG, LEG_COUNT};
use legi_kinematics::{JointFrames, LegModel, RobotModel};
use nalgebra::{Point3, Vector3};
use parry3d::math::{Pose, Vector};
use parry3d::query;
use parry3d::shape::Capsule;

fn v(p: &Vector3<f64>) -> Vector {
    Vector::new(p.x as f32, p.y as f32, p.z as f32)
}

/// An axis-aligned bound, for skipping pairs that are obviously apart.
#[derive(Debug, Clone, Copy)]
struct Bound {
    min: Vector3<f64>,
    max: Vector3<f64>,
}

impl Bound {
    fn of_capsule(a: &Point3<f64>, b: &Point3<f64>, r: f64) -> Self {
        let r = Vector3::repeat(r);
        Bound { min: a.coords.inf(&b.coords) - r, max: a.coords.sup(&b.coords) + r }
    }

    fn empty() -> Self {
        Bound { min: Vector3::repeat(f64::INFINITY), max: Vector3::repeat(f64::NEG_INFINITY) }
    }

    fn union(&self, o: &Bound) -> Bound {
        Bound { min: self.min.inf(&o.min), max: self.max.sup(&o.max) }
    }

    fn overlaps(&self, o: &Bound, margin: f64) -> bool {
        (0..3).all(|i| self.min[i] - margin <= o.max[i] && o.min[i] - margin <= self.max[i])
    }
}

/// One link as a capsule. parry's (f32) capsule is made only when a link-to-link distance
/// needs it: most links are cut by their bounds first.
#[derive(Debug, Clone)]
pub(crate) struct LinkShape {
    bound: Bound,
    a: Vector3<f64>,
    b: Vector3<f64>,
    radius: f64,
}

impl LinkShape {
    fn capsule(&self) -> Capsule {
        Capsule::new(v(&self.a), v(&self.b), self.radius as f32)
    }

    fn new(a: Point3<f64>, b: Point3<f64>, r: f64) -> Self {
        LinkShape { bound: Bound::of_capsule(&a, &b, r), a: a.coords, b: b.coords, radius: r }
    }
}

/// The five links of a leg at some joint angles.
pub(crate) fn leg_shapes(leg: &LegModel, frames: &JointFrames) -> [LinkShape; 5] {
    let seg = frames.link_segments();
    std::array::from_fn(|i| LinkShape::new(seg[i].0, seg[i].1, leg.link_radii[i]))
}

/// The bound of several links together: when it is clear of another leg's, so is every
/// pair of their links.
#[derive(Debug, Clone, Copy)]
pub(crate) struct LinksBound(Bound);

impl LinksBound {
    pub(crate) fn of(links: &[LinkShape]) -> Self {
        LinksBound(links.iter().fold(Bound::empty(), |acc, l| acc.union(&l.bound)))
    }

    pub(crate) fn overlaps(&self, o: &LinksBound, margin: f64) -> bool {
        self.0.overlaps(&o.0, margin)
    }
}

/// A box with its pose (yaw about z), in base_link.
pub(crate) struct BoxShape {
    centre: Vector3<f64>,
    half: Vector3<f64>,
    /// sin and cos of the yaw.
    yaw: (f64, f64),
    bound: Bound,
}

impl BoxShape {
    fn new(centre: Vector3<f64>, half: Vector3<f64>, yaw: f64) -> Self {
        // Bound of the yawed box in the xy plane.
        let (s, c) = yaw.sin_cos();
        let hx = (c * half.x).abs() + (s * half.y).abs();
        let hy = (s * half.x).abs() + (c * half.y).abs();
        let ext = Vector3::new(hx, hy, half.z);
        BoxShape { centre, half, yaw: (s, c), bound: Bound { min: centre - ext, max: centre + ext } }
    }

    /// Body box from the model.
    pub(crate) fn body(model: &RobotModel) -> Self {
        let b = &model.body;
        Self::new(Vector3::new(b.center_x, 0.0, 0.0), Vector3::new(b.length, b.width, b.height) * 0.5, 0.0)
    }

    /// Obstacle box from a target in base_footprint, moved into base_link.
    pub(crate) fn obstacle(target: &ObstacleTarget, clearance: f64) -> Self {
        let c = Vector3::new(target.centre[0], target.centre[1], target.centre[2] - clearance);
        Self::new(c, Vector3::from(target.extents) * 0.5, target.yaw)
    }

    /// Into the box's axes, origin at its centre (rotate by -yaw).
    fn to_local(&self, p: &Vector3<f64>) -> Vector3<f64> {
        let d = p - self.centre;
        let (s, c) = self.yaw;
        Vector3::new(c * d.x + s * d.y, -s * d.x + c * d.y, d.z)
    }

    /// Distance to a link, m, 0 when they overlap.
    fn distance(&self, link: &LinkShape) -> f64 {
        let d = segment_box_distance(&self.to_local(&link.a), &self.to_local(&link.b), &self.half);
        (d - link.radius).max(0.0)
    }

    /// Distance to a link, m (0 when they overlap); `None` when the bounds already show it
    /// is further than `margin`.
    pub(crate) fn near(&self, link: &LinkShape, margin: f64) -> Option<f64> {
        if !self.bound.overlaps(&link.bound, margin) {
            return None;
        }
        Some(self.distance(link))
    }
}

/// Distance between two links, or `None` when their bounds are further apart than `margin`.
pub(crate) fn link_near(a: &LinkShape, b: &LinkShape, margin: f64) -> Option<f64> {
    if !a.bound.overlaps(&b.bound, margin) {
        return None;
    }
    let axes = query::details::distance_segment_segment(&Pose::IDENTITY, &a.capsule().segment, &b.capsule().segment);
    Some((axes as f64 - a.radius - b.radius).max(0.0))
}

/// Where legs at joints `q` (every leg, base_link) meet: the first of `moving` whose links beyond
/// the coxa come within `margin` of another leg's or of the body box, with what it meets
/// (`None` for the body). `None` when all are clear. The coxa links are mounted on the body and
/// meet each other inside it, so they are left out, as in the plan checks.
pub(crate) fn leg_meets(
    model: &RobotModel,
    q: &[[f64; JOINTS_PER_LEG]; LEG_COUNT],
    moving: &[LegId],
    margin: f64,
) -> Option<(LegId, Option<LegId>)> {
    let shapes: [[LinkShape; 5]; LEG_COUNT] = std::array::from_fn(|i| {
        let leg = model.leg(LegId::ALL[i]);
        leg_shapes(leg, leg.chain(&q[i]).frames())
    });
    let bounds: [LinksBound; LEG_COUNT] = std::array::from_fn(|i| LinksBound::of(&shapes[i][1..]));
    let body = BoxShape::body(model);
    for &m in moving {
        let mine = &shapes[m.index()][1..];
        if mine.iter().any(|l| body.near(l, margin).is_some_and(|d| d <= margin)) {
            return Some((m, None));
        }
        for other in LegId::ALL.into_iter().filter(|o| *o != m) {
            if !bounds[m.index()].overlaps(&bounds[other.index()], margin) {
                continue;
            }
            let theirs = &shapes[other.index()][1..];
            if mine.iter().any(|a| theirs.iter().any(|b| link_near(a, b, margin).is_some_and(|d| d <= margin))) {
                return Some((m, Some(other)));
            }
        }
    }
    None
}

/// Exact distance from the segment a-b to the solid box |x_i| <= h_i (all in the box's
/// axes). Along the segment each coordinate is below, inside or above its slab between the
/// points where it crosses a face plane; between those, the squared distance is a quadratic
/// in the segment parameter, minimised in closed form. A non-number gives 0 (touching), so
/// that a check fails safe.
fn segment_box_distance(a: &Vector3<f64>, b: &Vector3<f64>, h: &Vector3<f64>) -> f64 {
    let d = b - a;
    let mut ts = [0.0f64; 8];
    ts[1] = 1.0;
    let mut n = 2;
    for i in 0..3 {
        if d[i] != 0.0 {
            for face in [-h[i], h[i]] {
                let t = (face - a[i]) / d[i];
                if t > 0.0 && t < 1.0 {
                    ts[n] = t;
                    n += 1;
                }
            }
        }
    }
    let ts = &mut ts[..n];
    ts.sort_by(|x, y| x.total_cmp(y));
    let mut best = f64::INFINITY;
    for w in ts.windows(2) {
        let (t0, t1) = (w[0], w[1]);
        let mid = 0.5 * (t0 + t1);
        // Offset from the nearer face plane of each coordinate that is outside its slab.
        let mut c = [0.0f64; 3];
        let mut outside = [false; 3];
        let (mut num, mut den) = (0.0, 0.0);
        for i in 0..3 {
            let p = a[i] + mid * d[i];
            let face = if p > h[i] {
                h[i]
            } else if p < -h[i] {
                -h[i]
            } else {
                continue;
            };
            outside[i] = true;
            c[i] = a[i] - face;
            num += c[i] * d[i];
            den += d[i] * d[i];
        }
        let t = if den > 0.0 { (-num / den).clamp(t0, t1) } else { t0 };
        let f: f64 = (0..3).filter(|&i| outside[i]).map(|i| (c[i] + t * d[i]).powi(2)).sum();
        best = best.min(f);
    }
    if best.is_finite() {
        best.sqrt()
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use parry3d::shape::Cuboid;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn point(rng: &mut ChaCha8Rng, r: f64) -> Point3<f64> {
        Point3::new(rng.random_range(-r..r), rng.random_range(-r..r), rng.random_range(-r..r))
    }

    /// The distance by brute force: the segment finely sampled.
    fn sampled(b: &BoxShape, link: &LinkShape) -> f64 {
        let n = 20_000;
        let d = (0..=n)
            .map(|k| {
                let p = b.to_local(&(link.a + (link.b - link.a) * (k as f64 / n as f64)));
                (p.abs() - b.half).sup(&Vector3::zeros()).norm()
            })
            .fold(f64::INFINITY, f64::min);
        (d - link.radius).max(0.0)
    }

    #[test]
    fn the_closed_form_is_the_distance_and_parrys_gjk_is_long_in_a_few_near_cases() {
        let mut rng = ChaCha8Rng::seed_from_u64(17);
        let (mut near, mut gjk_long, mut gjk_worst_long, mut gjk_worst_short) = (0, 0, 0.0f64, 0.0f64);
        for k in 0..20_000 {
            let centre = point(&mut rng, 0.3).coords;
            let half =
                Vector3::new(rng.random_range(0.01..0.2), rng.random_range(0.01..0.2), rng.random_range(0.01..0.2));
            let yaw = rng.random_range(-3.2..3.2);
            let b = BoxShape::new(centre, half, yaw);
            // Some segments are points; some cross the box; most pass near it.
            let a = point(&mut rng, 0.5);
            let e = if k % 10 == 0 { a } else { point(&mut rng, 0.5) };
            let link = LinkShape::new(a, e, rng.random_range(0.0..0.02));
            let exact = b.distance(&link);
            if k % 50 == 0 {
                let brute = sampled(&b, &link);
                // The samples are at most 1/20000 of a metre-long segment apart.
                assert!(exact <= brute + 1e-12 && brute - exact < 1e-4, "case {k}: {exact} vs sampled {brute}");
            }
            let pose = Pose::new(v(&centre), Vector::new(0.0, 0.0, yaw as f32));
            let gjk = query::distance(&pose, &Cuboid::new(v(&half)), &Pose::IDENTITY, &link.capsule())
                .map(|d| d.distance as f64)
                .unwrap_or(0.0);
            gjk_worst_short = gjk_worst_short.max(exact - gjk);
            if exact < 0.05 {
                near += 1;
                gjk_worst_long = gjk_worst_long.max(gjk - exact);
                if gjk - exact > 1e-4 {
                    gjk_long += 1;
                }
            }
        }
        println!("{near} pairs within 5 cm; parry's GJK longer by > 0.1 mm in {gjk_long}, by up to {gjk_worst_long:.4} m; never shorter by more than {gjk_worst_short:.1e} m");
        // f32 rounding of parry's shapes: a few micrometres.
        assert!(gjk_worst_short < 1e-4);
    }

    #[test]
    fn the_closed_form_of_simple_cases() {
        let h = Vector3::new(1.0, 1.0, 1.0);
        let d = |a: [f64; 3], b: [f64; 3]| segment_box_distance(&Vector3::from(a), &Vector3::from(b), &h);
        assert!((d([2.0, 0.0, 0.0], [3.0, 0.0, 0.0]) - 1.0).abs() < 1e-12);
        // Passing a corner diagonally: nearest at the middle.
        assert!((d([3.0, 1.0, 0.0], [1.0, 3.0, 0.0]) - 2f64.sqrt()).abs() < 1e-12);
        // Through the box.
        assert_eq!(d([-3.0, 0.5, 0.5], [3.0, 0.5, 0.5]), 0.0);
        // A point.
        assert!((d([2.0, 2.0, 2.0], [2.0, 2.0, 2.0]) - 3f64.sqrt()).abs() < 1e-12);
        // Not a number: reported as touching.
        assert_eq!(d([f64::NAN, 0.0, 0.0], [2.0, 0.0, 0.0]), 0.0);
    }

    #[test]
    fn link_to_link_is_the_segment_distance_less_the_radii() {
        let p = |x: f64, y: f64, z: f64| Point3::new(x, y, z);
        let a = LinkShape::new(p(0.0, 0.0, 0.0), p(1.0, 0.0, 0.0), 0.01);
        let b = LinkShape::new(p(0.5, 0.1, -0.5), p(0.5, 0.1, 0.5), 0.02);
        assert!((link_near(&a, &b, 1.0).unwrap() - 0.07).abs() < 1e-6);
        let c = LinkShape::new(p(0.5, 0.02, -0.5), p(0.5, 0.02, 0.5), 0.02);
        assert_eq!(link_near(&a, &c, 1.0), Some(0.0));
        let far = LinkShape::new(p(5.0, 5.0, 5.0), p(6.0, 5.0, 5.0), 0.02);
        assert_eq!(link_near(&a, &far, 0.005), None);
    }

    /// Every leg at stance, then AR's coxa turned step by step each way within its limits:
    /// the first meeting each way, as (angle offset, what AR meets).
    fn ar_turned(model: &RobotModel) -> [Option<(f64, Option<LegId>)>; 2] {
        let mut q: [[f64; JOINTS_PER_LEG]; LEG_COUNT] =
            std::array::from_fn(|i| model.leg(LegId::ALL[i]).stance_joints());
        let lim = model.leg(LegId::AR).limits[0];
        let q0 = q[LegId::AR.index()][0];
        [1.0, -1.0].map(|sign| {
            (1..200).map(|k| sign * k as f64 * 0.01).take_while(|d| lim.contains(q0 + d)).find_map(|d| {
                q[LegId::AR.index()][0] = q0 + d;
                leg_meets(model, &q, &[LegId::AR], 0.005).map(|(_, other)| (d, other))
            })
        })
    }

    #[test]
    fn legs_at_stance_are_clear_and_a_front_leg_turned_back_meets_the_middle_one() {
        let model = RobotModel::bullet();
        let q: [[f64; JOINTS_PER_LEG]; LEG_COUNT] = std::array::from_fn(|i| model.leg(LegId::ALL[i]).stance_joints());
        assert_eq!(leg_meets(&model, &q, &LegId::ALL, 0.005), None);
        let turned = ar_turned(&model);
        println!("AR's coxa turned each way first meets: {turned:?}");
        assert!(turned.iter().flatten().any(|(_, other)| *other == Some(LegId::BR)), "{turned:?}");
        // Nothing is met by a small turn.
        assert!(turned.iter().flatten().all(|(d, _)| d.abs() > 0.05), "{turned:?}");
    }
}
