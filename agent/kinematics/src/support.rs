//! Static stability geometry, shared by the planner (a posed body must keep its centre of mass
//! over the feet it stands on) and the simulator (which judges falls): the support polygon of
//! the standing tips, the signed margin of the centre of mass in it, and the robot's centre of
//! mass for a body pose and joint angles.

use crate::RobotModel;
use legi_core::{JOINTS_PER_LEG, LEG_COUNT};
use nalgebra::{Isometry3, Matrix3, Point3, Vector3};

/// Convex hull of points in the plane, counter-clockwise, without collinear points
/// (Andrew's monotone chain). Non-finite points are dropped.
pub fn convex_hull(points: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut pts: Vec<[f64; 2]> = points.iter().copied().filter(|p| p[0].is_finite() && p[1].is_finite()).collect();
    pts.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
    let mut hull: Vec<[f64; 2]> = Vec::with_capacity(pts.len() * 2);
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &[f64; 2]>> =
            if pass == 0 { Box::new(pts.iter()) } else { Box::new(pts.iter().rev()) };
        for &p in iter {
            while hull.len() >= start + 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0 {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

/// Signed distance from `p` to the boundary of the convex polygon `hull` (CCW, as
/// [`convex_hull`] returns): positive inside, negative outside. A hull of fewer than three
/// points has no inside: the result is minus the distance to it (or -inf when empty).
pub fn signed_margin(hull: &[[f64; 2]], p: [f64; 2]) -> f64 {
    if hull.is_empty() || !p[0].is_finite() || !p[1].is_finite() {
        return f64::NEG_INFINITY;
    }
    let n = hull.len();
    let mut min_dist = f64::INFINITY;
    let mut inside = n >= 3;
    for i in 0..n {
        let a = hull[i];
        let b = hull[(i + 1) % n];
        let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
        let (px, py) = (p[0] - a[0], p[1] - a[1]);
        let len2 = ex * ex + ey * ey;
        let t = if len2 > 0.0 { ((px * ex + py * ey) / len2).clamp(0.0, 1.0) } else { 0.0 };
        let (dx, dy) = (px - t * ex, py - t * ey);
        min_dist = min_dist.min((dx * dx + dy * dy).sqrt());
        if ex * py - ey * px < 0.0 {
            inside = false;
        }
    }
    if inside {
        min_dist
    } else {
        -min_dist
    }
}

/// The robot's centre of mass, in the frame `base` is given in (base = base_link's pose there),
/// for joint angles `q` (`[leg][joint]`, [`legi_core::LegId::ALL`] order): body box, leg mounts
/// and every link.
pub fn centre_of_mass(
    model: &RobotModel,
    base: &Isometry3<f64>,
    q: &[[f64; JOINTS_PER_LEG]; LEG_COUNT],
) -> Vector3<f64> {
    let b = &model.body;
    let mut mass = b.mass;
    let mut moment = (base * Point3::new(b.center_x, 0.0, 0.0)).coords * b.mass;
    for (lm, q) in model.legs().iter().zip(q) {
        let frames = lm.link_frames(q);
        mass += b.mount_mass;
        moment += (base * Point3::from(frames[0].translation.vector)).coords * b.mount_mass;
        for (c, m) in lm.link_centres(q).iter().zip(lm.link_masses) {
            mass += m;
            moment += (base * c).coords * m;
        }
    }
    moment / mass.max(1e-9)
}

/// Least-norm vertical forces at `tips` summing to `weight` with zero moment about `com`;
/// negative shares (CoM outside the polygon) are clipped and the rest rescaled.
pub fn support_forces(tips: &[[f64; 2]], com: [f64; 2], weight: f64) -> Vec<f64> {
    let n = tips.len();
    if n == 0 {
        return Vec::new();
    }
    let equal = vec![weight / n as f64; n];
    if n < 3 {
        return equal;
    }
    // A (3 x n): rows 1, x - cx, y - cy; f = A^T (A A^T)^-1 [W, 0, 0].
    let mut aat = Matrix3::zeros();
    for t in tips {
        let col = Vector3::new(1.0, t[0] - com[0], t[1] - com[1]);
        aat += col * col.transpose();
    }
    let Some(inv) = aat.try_inverse() else { return equal };
    let lambda = inv * Vector3::new(weight, 0.0, 0.0);
    let mut f: Vec<f64> =
        tips.iter().map(|t| lambda.dot(&Vector3::new(1.0, t[0] - com[0], t[1] - com[1])).max(0.0)).collect();
    let sum: f64 = f.iter().sum();
    if sum <= 0.0 {
        return equal;
    }
    for v in &mut f {
        *v *= weight / sum;
    }
    f
}
