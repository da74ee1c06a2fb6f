//! Boxes around the chosen cluster: the raw axis-aligned box (what PCL's getMinMax3D gives),
//! and the obstacle box standing on the ground plane, yawed about the plane normal to the
//! footprint's minimum-area rectangle (convex hull + rotating calipers). Obstacles rest on the
//! floor, and the RANSAC threshold strips their bottom centimetres, so the box is grounded.

use crate::config::KeyPointSpec;
use crate::ground::Plane;
use legi_core::KeyPoint;
use legi_core::Pose;
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Axis-aligned box in the robot frame, m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Aabb {
    /// Lowest x, y, z, m.
    pub min: [f64; 3],
    /// Highest x, y, z, m.
    pub max: [f64; 3],
}

impl Aabb {
    /// The smallest box holding every point (robot frame, m), or `None` for no points.
    pub fn of(points: impl IntoIterator<Item = [f32; 3]>) -> Option<Aabb> {
        let mut min = [f64::INFINITY; 3];
        let mut max = [f64::NEG_INFINITY; 3];
        for p in points {
            for a in 0..3 {
                min[a] = min[a].min(f64::from(p[a]));
                max[a] = max[a].max(f64::from(p[a]));
            }
        }
        (min[0] <= max[0]).then_some(Aabb { min, max })
    }

    /// Size along x, y, z, m.
    pub fn extents(&self) -> [f64; 3] {
        [0, 1, 2].map(|a| self.max[a] - self.min[a])
    }

    /// Centre of the box, m.
    pub fn centre(&self) -> [f64; 3] {
        [0, 1, 2].map(|a| 0.5 * (self.max[a] + self.min[a]))
    }
}

/// A box standing on the ground plane, in the robot frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct OrientedBox {
    /// Centre, m.
    pub centre: [f64; 3],
    /// `[depth, width, height]`, m: along the box's forward axis (away from the robot), its
    /// left axis, and the plane normal.
    pub extents: [f64; 3],
    /// Rotation about the plane normal from the robot's forward direction projected onto the
    /// plane, rad, in (-45°, 45°].
    pub yaw: f64,
    /// The box frame (x = depth, y = width, z = the plane normal) in the robot frame, centred.
    pub pose: Pose,
}

/// Orthonormal frame on the plane: `u` = robot x projected onto it, `v` = n × u, `n` up.
pub fn plane_frame(plane: &Plane) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
    let n = plane.normal_vector();
    let mut u = Vector3::x() - n * n.x;
    if u.norm() < 1e-6 {
        // A plane facing forward has no forward direction on it; any in-plane axis will do.
        u = Vector3::y() - n * n.y;
    }
    let u = u.normalize();
    let v = n.cross(&u);
    (u, v, n)
}

/// Reusable footprint buffers.
#[derive(Debug, Default)]
pub struct BoxFitter {
    footprint: Vec<[f64; 2]>,
    heights: Vec<f64>,
    hull: Vec<[f64; 2]>,
    scratch: Vec<f64>,
}

/// The `q` and `1 - q` quantiles of `values` (reordered), by selection.
fn trimmed_range(values: &mut [f64], q: f64) -> (f64, f64) {
    let n = values.len();
    let k = ((n as f64 * q).floor() as usize).min((n - 1) / 2);
    let lo = *values.select_nth_unstable_by(k, f64::total_cmp).1;
    let hi = *values.select_nth_unstable_by(n - 1 - k, f64::total_cmp).1;
    (lo, hi)
}

fn cross(o: &[f64; 2], a: &[f64; 2], b: &[f64; 2]) -> f64 {
    (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
}

/// Andrew's monotone chain; `pts` is sorted in place, the counter-clockwise hull goes to `hull`.
fn convex_hull(pts: &mut [[f64; 2]], hull: &mut Vec<[f64; 2]>) {
    hull.clear();
    pts.sort_unstable_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    if pts.len() < 3 {
        hull.extend_from_slice(pts);
        return;
    }
    for p in pts.iter() {
        while hull.len() >= 2 && cross(&hull[hull.len() - 2], &hull[hull.len() - 1], p) <= 0.0 {
            hull.pop();
        }
        hull.push(*p);
    }
    let lower = hull.len() + 1;
    for p in pts.iter().rev().skip(1) {
        while hull.len() >= lower && cross(&hull[hull.len() - 2], &hull[hull.len() - 1], p) <= 0.0 {
            hull.pop();
        }
        hull.push(*p);
    }
    hull.pop();
}

/// Rectangle `(angle, centre, [len along angle, len across])` enclosing `hull` at `angle`.
fn rect_at(hull: &[[f64; 2]], angle: f64) -> (f64, [f64; 2], [f64; 2]) {
    let (s, c) = angle.sin_cos();
    let (mut a0, mut a1, mut b0, mut b1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for p in hull {
        let a = c * p[0] + s * p[1];
        let b = -s * p[0] + c * p[1];
        a0 = a0.min(a);
        a1 = a1.max(a);
        b0 = b0.min(b);
        b1 = b1.max(b);
    }
    let (am, bm) = (0.5 * (a0 + a1), 0.5 * (b0 + b1));
    (angle, [c * am - s * bm, s * am + c * bm], [a1 - a0, b1 - b0])
}

/// Wraps an edge angle into (-45°, 45°] and swaps the lengths when turned by 90°.
fn normalise_yaw(angle: f64, len: [f64; 2]) -> (f64, [f64; 2]) {
    use std::f64::consts::FRAC_PI_2;
    let k = (angle / FRAC_PI_2).round();
    let mut yaw = angle - k * FRAC_PI_2;
    let mut len = if (k as i64).rem_euclid(2) == 1 { [len[1], len[0]] } else { len };
    if yaw <= -std::f64::consts::FRAC_PI_4 + 1e-12 {
        yaw += FRAC_PI_2;
        len = [len[1], len[0]];
    }
    (yaw, len)
}

impl BoxFitter {
    /// A fitter with empty buffers (they grow on the first fit and are kept).
    pub fn new() -> Self {
        Self::default()
    }

    /// The grounded oriented box of `points` on `plane`. `min_area_gain`: below this relative
    /// area saving over the unrotated rectangle, the yaw stays 0 (round or square footprints).
    /// The yaw comes from the whole footprint's hull; the sides and top are then placed at the
    /// `trim` and `1 - trim` quantiles, because depth noise scatters single points outward.
    pub fn fit(
        &mut self,
        points: impl IntoIterator<Item = [f32; 3]>,
        plane: &Plane,
        min_area_gain: f64,
        trim: f64,
    ) -> Option<OrientedBox> {
        let (u, v, n) = plane_frame(plane);
        self.footprint.clear();
        self.heights.clear();
        for p in points {
            let q = Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            self.footprint.push([u.dot(&q), v.dot(&q)]);
            self.heights.push(plane.height(&q));
        }
        if self.footprint.is_empty()
            || !self.heights.iter().chain(self.footprint.iter().flatten()).all(|v| v.is_finite())
        {
            return None;
        }
        let trim = if trim.is_finite() { trim.clamp(0.0, 0.25) } else { 0.0 };
        let height = trimmed_range(&mut self.heights, trim).1.max(0.0);
        convex_hull(&mut self.footprint, &mut self.hull);
        let level = rect_at(&self.hull, 0.0);
        let mut best = level;
        let m = self.hull.len();
        if m >= 3 {
            for i in 0..m {
                let (a, b) = (self.hull[i], self.hull[(i + 1) % m]);
                let angle = (b[1] - a[1]).atan2(b[0] - a[0]);
                let r = rect_at(&self.hull, angle);
                if r.2[0] * r.2[1] < best.2[0] * best.2[1] {
                    best = r;
                }
            }
        }
        let level_area = level.2[0] * level.2[1];
        if level_area > 0.0 && (level_area - best.2[0] * best.2[1]) / level_area < min_area_gain {
            best = level;
        }
        let (angle, mut c2, mut len) = best;
        if trim > 0.0 {
            let (s, c) = angle.sin_cos();
            self.scratch.clear();
            self.scratch.extend(self.footprint.iter().map(|p| c * p[0] + s * p[1]));
            let (a0, a1) = trimmed_range(&mut self.scratch, trim);
            self.scratch.clear();
            self.scratch.extend(self.footprint.iter().map(|p| -s * p[0] + c * p[1]));
            let (b0, b1) = trimmed_range(&mut self.scratch, trim);
            let (am, bm) = (0.5 * (a0 + a1), 0.5 * (b0 + b1));
            c2 = [c * am - s * bm, s * am + c * bm];
            len = [a1 - a0, b1 - b0];
        }
        let (yaw, len) = normalise_yaw(angle, len);
        // Plane point under the origin of the plane coordinates, then up by half the height.
        let base = -n * plane.offset;
        let centre = base + u * c2[0] + v * c2[1] + n * (0.5 * height);
        let (s, c) = yaw.sin_cos();
        let ex = u * c + v * s;
        let ey = n.cross(&ex);
        let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[
            ex, ey, n,
        ])));
        let pose = Pose::from_isometry(&Isometry3::from_parts(Translation3::from(centre), rot));
        Some(OrientedBox { centre: [centre.x, centre.y, centre.z], extents: [len[0], len[1], height], yaw, pose })
    }
}

impl OrientedBox {
    /// Robot-frame position of a point given as box fractions (0 = front / right / bottom).
    pub fn point_at(&self, depth: f64, width: f64, height: f64) -> [f64; 3] {
        let iso = self.pose.to_isometry();
        let local = Vector3::new(
            (depth - 0.5) * self.extents[0],
            (width - 0.5) * self.extents[1],
            (height - 0.5) * self.extents[2],
        );
        let p = iso * nalgebra::Point3::from(local);
        [p.x, p.y, p.z]
    }

    /// The key contact points named by `specs` (box fractions, see [`KeyPointSpec`]) in the robot
    /// frame, in the order given.
    pub fn key_points(&self, specs: &[KeyPointSpec]) -> Vec<KeyPoint> {
        specs
            .iter()
            .map(|s| KeyPoint {
                number: s.number,
                name: s.name.clone(),
                position: self.point_at(s.depth, s.width, s.height),
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn box_points(centre: [f64; 2], len: [f64; 2], h: f64, yaw: f64) -> Vec<[f32; 3]> {
        let (s, c) = yaw.sin_cos();
        let mut v = Vec::new();
        for i in 0..=30 {
            for j in 0..=22 {
                for k in [0.02, h] {
                    let a = (i as f64 / 30.0 - 0.5) * len[0];
                    let b = (j as f64 / 22.0 - 0.5) * len[1];
                    v.push([(centre[0] + c * a - s * b) as f32, (centre[1] + s * a + c * b) as f32, k as f32]);
                }
            }
        }
        v
    }

    const FLOOR: Plane = Plane { normal: [0.0, 0.0, 1.0], offset: 0.0 };

    #[test]
    fn recovers_yawed_box() {
        for yaw_deg in [-40.0f64, -10.0, 0.0, 5.0, 30.0, 45.0] {
            let yaw = yaw_deg.to_radians();
            let pts = box_points([0.5, -0.03], [0.3, 0.224], 0.115, yaw);
            let b = BoxFitter::new().fit(pts.iter().copied(), &FLOOR, 0.02, 0.0).unwrap();
            assert!((b.yaw - yaw).abs() < 1e-3, "yaw {yaw_deg}: {}", b.yaw.to_degrees());
            assert!((b.extents[0] - 0.3).abs() < 1e-4 && (b.extents[1] - 0.224).abs() < 1e-4, "{:?}", b.extents);
            assert!((b.extents[2] - 0.115).abs() < 1e-6);
            assert!((b.centre[0] - 0.5).abs() < 1e-4 && (b.centre[1] + 0.03).abs() < 1e-4);
            assert!((b.centre[2] - 0.0575).abs() < 1e-6);
        }
    }

    #[test]
    fn yaw_wraps_to_the_half_open_range() {
        // A box turned by 60° is the same as one turned by -30° with sides swapped.
        let pts = box_points([0.5, 0.0], [0.3, 0.2], 0.1, 60f64.to_radians());
        let b = BoxFitter::new().fit(pts.iter().copied(), &FLOOR, 0.02, 0.0).unwrap();
        assert!((b.yaw.to_degrees() + 30.0).abs() < 0.1, "{}", b.yaw.to_degrees());
        assert!((b.extents[0] - 0.2).abs() < 1e-4 && (b.extents[1] - 0.3).abs() < 1e-4);
    }

    #[test]
    fn key_points_follow_the_fractions() {
        let pts = box_points([0.51, -0.03], [0.3, 0.224], 0.115, 0.0);
        let b = BoxFitter::new().fit(pts.iter().copied(), &FLOOR, 0.02, 0.0).unwrap();
        let kp = b.key_points(&KeyPointSpec::paper_defaults());
        let want = [
            [0.36, -0.03, 0.115],
            [0.36, -0.03, 0.0575],
            [0.51, -0.142, 0.0575],
            [0.51, 0.082, 0.0575],
            [0.66, 0.082, 0.0575],
        ];
        for (k, w) in kp.iter().zip(want) {
            for a in 0..3 {
                assert!((k.position[a] - w[a]).abs() < 1e-4, "{} {:?} vs {w:?}", k.name, k.position);
            }
        }
    }

    #[test]
    fn round_footprint_keeps_zero_yaw() {
        let mut pts = Vec::new();
        for i in 0..72 {
            let t = (i as f64 * 5.0).to_radians();
            for r in [0.01, 0.02, 0.033] {
                pts.push([(0.4 + r * t.cos()) as f32, (r * t.sin()) as f32, 0.1]);
            }
        }
        let b = BoxFitter::new().fit(pts.iter().copied(), &FLOOR, 0.02, 0.0).unwrap();
        assert_eq!(b.yaw, 0.0);
        assert!((b.extents[0] - 0.066).abs() < 1e-3);
    }
}
