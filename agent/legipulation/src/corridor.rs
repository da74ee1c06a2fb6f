//! What "the path is clear" means: the corridor the robot walks in is the floor ahead of its
//! body, as wide as the body plus a margin on each side (the paper's Section 3.2). An obstacle
//! whose footprint overlaps it blocks the path. The control loop decides from its own detection
//! whether to push; the simulator's judge asks the same question of the ground truth.

use crate::target::ObstacleTarget;
use legi_kinematics::RobotModel;
use serde::Serialize;

/// The corridor ahead of the robot, in base_footprint (x forward, y left), m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Corridor {
    /// Half its width: half the body's width plus the margin.
    pub half_width_m: f64,
    /// Where it starts along x: the body's front edge (or 0.2 m, if that is nearer).
    pub x_from_m: f64,
    /// Where it ends along x: how far ahead the robot looks.
    pub x_to_m: f64,
}

impl Corridor {
    /// The margin on each side of the body, m: the paper's 0.10 m.
    pub const MARGIN_M: f64 = 0.10;

    /// How far ahead of base_footprint the corridor reaches, m: the camera's working range
    /// on the floor (perception's passthrough box ends there too).
    pub const AHEAD_M: f64 = 1.0;

    /// Body width plus `margin_m` on each side, from the body's front edge to
    /// [`Corridor::AHEAD_M`].
    pub fn for_model(model: &RobotModel, margin_m: f64) -> Self {
        let front = model.body.center_x + 0.5 * model.body.length;
        Self { half_width_m: 0.5 * model.body.width + margin_m, x_from_m: front.min(0.2), x_to_m: Self::AHEAD_M }
    }

    /// Whether a convex footprint polygon (base_footprint x, y, m; any winding) overlaps the
    /// corridor: separating axes. An empty polygon blocks nothing.
    pub fn blocked_by(&self, polygon: &[[f64; 2]]) -> bool {
        overlaps_rect(polygon, [[self.x_from_m, -self.half_width_m], [self.x_to_m, self.half_width_m]])
    }

    /// Whether an obstacle box (its footprint: centre, depth and width, yaw) overlaps the
    /// corridor.
    pub fn blocked_by_box(&self, target: &ObstacleTarget) -> bool {
        self.blocked_by(&footprint(target))
    }

    /// Whether the part of an obstacle box that was seen overlaps the corridor: the box's
    /// footprint against the part of the corridor where points were seen (`seen` = their x-y
    /// minimum and maximum). A box fitted to a strip of an obstacle whose rest is out of view is
    /// turned by its fit and reaches past the points; a corner nobody saw is no reason to push
    /// again.
    pub fn blocked_by_seen(&self, target: &ObstacleTarget, [min, max]: [[f64; 2]; 2]) -> bool {
        let lo = [min[0].max(self.x_from_m), min[1].max(-self.half_width_m)];
        let hi = [max[0].min(self.x_to_m), max[1].min(self.half_width_m)];
        // No point seen inside the corridor (or bounds that are not numbers): nothing to meet.
        if !(lo[0] <= hi[0] && lo[1] <= hi[1]) {
            return false;
        }
        overlaps_rect(&footprint(target), [lo, hi])
    }
}

/// Whether a convex polygon (any winding) overlaps the axis-aligned rectangle `[lo, hi]`:
/// separating axes. An empty polygon overlaps nothing.
fn overlaps_rect(polygon: &[[f64; 2]], [lo, hi]: [[f64; 2]; 2]) -> bool {
    if polygon.is_empty() {
        return false;
    }
    let rect = [lo, [hi[0], lo[1]], hi, [lo[0], hi[1]]];
    !separated(&rect, polygon) && !separated(polygon, &rect)
}

/// The four corners of a box's footprint on the floor, base_footprint x, y, m.
pub fn footprint(target: &ObstacleTarget) -> [[f64; 2]; 4] {
    let (c, s) = (target.yaw.cos(), target.yaw.sin());
    let (hx, hy) = (0.5 * target.extents[0], 0.5 * target.extents[1]);
    [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)]
        .map(|(x, y)| [target.centre[0] + c * x - s * y, target.centre[1] + s * x + c * y])
}

/// True if an edge normal of `a` separates the convex polygons `a` and `b`.
fn separated(a: &[[f64; 2]], b: &[[f64; 2]]) -> bool {
    let n = a.len();
    (0..n).any(|i| {
        let p = a[i];
        let q = a[(i + 1) % n];
        let axis = [-(q[1] - p[1]), q[0] - p[0]];
        let proj = |v: &[f64; 2]| v[0] * axis[0] + v[1] * axis[1];
        let range = |poly: &[[f64; 2]]| {
            poly.iter().map(proj).fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)))
        };
        let ((amin, amax), (bmin, bmax)) = (range(a), range(b));
        amax < bmin || bmax < amin
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(x: f64, y: f64, h: f64) -> Vec<[f64; 2]> {
        vec![[x - h, y - h], [x + h, y - h], [x + h, y + h], [x - h, y + h]]
    }

    #[test]
    fn overlap_by_separating_axes() {
        let c = Corridor { half_width_m: 0.17, x_from_m: 0.2, x_to_m: 1.0 };
        assert!(c.blocked_by(&square(0.5, 0.0, 0.1)));
        assert!(c.blocked_by(&square(0.5, -0.25, 0.1)), "reaches in to y = -0.15");
        assert!(!c.blocked_by(&square(0.5, -0.30, 0.1)), "all beyond y = -0.17");
        assert!(!c.blocked_by(&square(1.3, 0.0, 0.1)), "beyond the look-ahead");
        assert!(!c.blocked_by(&[]));
    }

    #[test]
    fn a_box_is_judged_by_its_yawed_footprint() {
        let model = RobotModel::bullet();
        let c = Corridor::for_model(&model, Corridor::MARGIN_M);
        assert!((c.half_width_m - (0.5 * model.body.width + 0.10)).abs() < 1e-12);
        let edge = c.half_width_m;
        // A 0.2 m square whose near side is 1 cm beyond the corridor's right edge...
        let clear = ObstacleTarget::from_box([0.5, -(edge + 0.11), 0.05], [0.2, 0.2, 0.1], 0.0);
        assert!(!c.blocked_by_box(&clear));
        // ... turned 45 degrees its corner reaches 4 cm further in, across the edge.
        let turned = ObstacleTarget { yaw: std::f64::consts::FRAC_PI_4, ..clear };
        assert!(c.blocked_by_box(&turned));
    }

    #[test]
    fn a_partly_seen_box_is_judged_by_the_points_seen() {
        let c = Corridor { half_width_m: 0.17, x_from_m: 0.2, x_to_m: 1.0 };
        // The traced Object 3 look: a box fitted to the left strip of a pushed box, turned -25
        // degrees; its corner reaches y = -0.156, the points span y -0.351..-0.228.
        let fitted = ObstacleTarget::from_box([0.45, -0.245, 0.06], [0.23, 0.09, 0.12], (-25f64).to_radians());
        assert!(footprint(&fitted).iter().any(|p| p[1] > -0.17), "the fit reaches in");
        assert!(c.blocked_by_box(&fitted));
        let seen = [[0.33, -0.351], [0.57, -0.228]];
        assert!(!c.blocked_by_seen(&fitted, seen), "no point seen in the corridor");
        // Points seen inside the corridor block, fitted box or not.
        assert!(c.blocked_by_seen(&fitted, [[0.33, -0.351], [0.57, -0.16]]));
        let inside = ObstacleTarget::from_box([0.5, 0.0, 0.05], [0.2, 0.2, 0.1], 0.3);
        assert!(c.blocked_by_seen(&inside, [[0.42, -0.08], [0.58, 0.08]]));
        // Seen points apart from the fitted box: nothing of the box was seen there.
        assert!(!c.blocked_by_seen(&inside, [[0.8, 0.5], [0.9, 0.6]]));
    }
}
