//! The ground plane: RANSAC over the voxel centroids, constrained to planes whose normal is
//! within a tilt of "up", with PCL's adaptive iteration count, then a least-squares refit on
//! the inliers. Seeded per frame, so one frame always gives one plane.

use crate::config::GroundConfig;
use crate::simd::Level;
use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// A plane `normal · p + offset = 0` in the robot frame, with `normal` a unit vector pointing
/// up (positive z component), so `normal · p + offset` is the height above the plane.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Plane {
    /// Unit normal, pointing up.
    pub normal: [f64; 3],
    /// m.
    pub offset: f64,
}

impl Plane {
    pub fn normal_vector(&self) -> Vector3<f64> {
        Vector3::from(self.normal)
    }

    /// Signed height of `p` above the plane, m.
    #[inline]
    pub fn height(&self, p: &Vector3<f64>) -> f64 {
        self.normal_vector().dot(p) + self.offset
    }

    /// Angle between the normal and the robot's z axis, degrees.
    pub fn tilt_deg(&self) -> f64 {
        self.normal[2].clamp(-1.0, 1.0).acos().to_degrees()
    }
}

/// The fitted plane and how it was found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlaneFit {
    pub plane: Plane,
    pub inliers: usize,
    pub iterations: u32,
}

/// Oriented up, unit length, within the tilt, or `None`.
fn plane_through(a: &[f32; 3], b: &[f32; 3], c: &[f32; 3], min_cos: f64) -> Option<(Vector3<f64>, f64)> {
    let pa = Vector3::new(f64::from(a[0]), f64::from(a[1]), f64::from(a[2]));
    let pb = Vector3::new(f64::from(b[0]), f64::from(b[1]), f64::from(b[2]));
    let pc = Vector3::new(f64::from(c[0]), f64::from(c[1]), f64::from(c[2]));
    let n = (pb - pa).cross(&(pc - pa));
    let len = n.norm();
    if !(len > 1e-12) {
        return None;
    }
    let mut n = n / len;
    if n.z < 0.0 {
        n = -n;
    }
    if n.z < min_cos {
        return None;
    }
    Some((n, -n.dot(&pa)))
}

/// The ground fit with its reusable buffer: the inliers of a refit.
#[derive(Debug, Default)]
pub struct GroundFitter {
    inliers: Vec<u32>,
}

impl GroundFitter {
    pub fn new() -> Self {
        Self::default()
    }

    /// Finds the dominant near-horizontal plane among `points`, or `None` when no plane within
    /// the tilt gathers `min_inliers`.
    pub fn fit(&mut self, points: &[[f32; 3]], cfg: &GroundConfig) -> Option<PlaneFit> {
        self.fit_at(Level::detect(), points, cfg)
    }

    /// [`GroundFitter::fit`] compiled for `level` (see `crate::simd`), which the CPU must run:
    /// the same plane bit for bit at every level.
    fn fit_at(&mut self, level: Level, points: &[[f32; 3]], cfg: &GroundConfig) -> Option<PlaneFit> {
        match level {
            // SAFETY: `Level::detect` found the CPU runs these (callers pass it or a lower level).
            #[cfg(target_arch = "x86_64")]
            Level::Avx512 => unsafe { self.fit_avx512(points, cfg) },
            // SAFETY: as above, for AVX2.
            #[cfg(target_arch = "x86_64")]
            Level::Avx2 => unsafe { self.fit_avx2(points, cfg) },
            _ => self.fit_any(points, cfg),
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn fit_avx2(&mut self, points: &[[f32; 3]], cfg: &GroundConfig) -> Option<PlaneFit> {
        self.fit_any(points, cfg)
    }

    #[cfg(target_arch = "x86_64")]
    // The features `Level::detect` checks for `Level::Avx512`.
    #[target_feature(enable = "avx512f,avx512vl,avx512bw,avx512dq,avx2")]
    fn fit_avx512(&mut self, points: &[[f32; 3]], cfg: &GroundConfig) -> Option<PlaneFit> {
        self.fit_any(points, cfg)
    }

    #[inline(always)]
    fn fit_any(&mut self, points: &[[f32; 3]], cfg: &GroundConfig) -> Option<PlaneFit> {
        let n_pts = points.len();
        if n_pts < 3 || n_pts < cfg.min_inliers as usize {
            return None;
        }
        let min_cos = cfg.max_tilt_deg.to_radians().cos();
        let thr = cfg.distance_threshold;
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.rng_seed);
        let mut best: Option<(Vector3<f64>, f64, usize)> = None;
        // PCL's adaptive count: stop once P(no all-inlier sample so far) < 1 - probability.
        let log_fail = (1.0 - cfg.probability).ln();
        let mut needed = f64::from(cfg.max_iterations);
        let mut iterations = 0u32;
        while iterations < cfg.max_iterations && f64::from(iterations) < needed {
            iterations += 1;
            let i = rng.random_range(0..n_pts);
            let j = rng.random_range(0..n_pts);
            let k = rng.random_range(0..n_pts);
            if i == j || j == k || i == k {
                continue;
            }
            let Some((n, d)) = plane_through(&points[i], &points[j], &points[k], min_cos) else {
                continue;
            };
            let c = count_inliers(points, &n, d, thr, best.map(|b| b.2));
            if best.is_none_or(|b| c > b.2) {
                best = Some((n, d, c));
                let w = c as f64 / n_pts as f64;
                let p_good = w * w * w;
                needed = if p_good >= 1.0 {
                    0.0
                } else {
                    let denom = (1.0 - p_good).ln();
                    if denom < 0.0 {
                        log_fail / denom
                    } else {
                        f64::from(cfg.max_iterations)
                    }
                };
            }
        }
        let (n, d, _) = best?;
        // Refine by least squares on the inliers, as PCL's optimised coefficients do; twice, since
        // the first inlier band comes from a three-point sample and may be slightly off.
        let (mut n, mut d) = (n, d);
        for _ in 0..2 {
            match self.refit(points, &n, d, thr) {
                Some((m, e)) if m.z >= min_cos => (n, d) = (m, e),
                _ => break,
            }
        }
        let c = count_inliers(points, &n, d, thr, None);
        if c < cfg.min_inliers as usize || !spans(points, &n, d, thr, cfg.min_extent) {
            return None;
        }
        Some(PlaneFit { plane: Plane { normal: [n.x, n.y, n.z], offset: d }, inliers: c, iterations })
    }

    /// Least-squares plane through the points within `thr` of (n, d): the eigenvector of the
    /// smallest eigenvalue of their covariance. The first pass tests a chunk of points at a
    /// time in a vectorised loop, then a short serial loop appends the chunk's inliers and adds
    /// them to the sum, without branching (whether a point is an inlier is data-dependent: a
    /// branch on it mispredicted, and so did `Vec::push`'s; a `select` in the serial loop, the
    /// compiler turned back into that branch, so the masks come from memory). The sums are
    /// those of adding the inliers in point order: a point that is not an inlier adds +0.0,
    /// which leaves any sum but -0.0 unchanged, and a sum that starts at +0.0 is never -0.0
    /// (round to nearest gives -0.0 only for -0.0 + -0.0). A second pass over the inliers
    /// accumulates the covariance, as before.
    #[inline(always)]
    fn refit(&mut self, points: &[[f32; 3]], n: &Vector3<f64>, d: f64, thr: f64) -> Option<(Vector3<f64>, f64)> {
        let point = |i: usize| {
            let p = points[i];
            Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]))
        };
        // A slot per point, so the unconditional store below always has one (k <= i); the
        // buffer only grows (no clearing: every slot read is written first).
        if self.inliers.len() < points.len() {
            self.inliers.resize(points.len(), 0);
        }
        let mut k = 0usize;
        let mut sum = [0.0f64; 3];
        let mut keep = [0u64; CHUNK];
        for (c, chunk) in points.chunks(CHUNK).enumerate() {
            let q = columns(chunk);
            for (l, m) in keep.iter_mut().enumerate() {
                // As `n.dot(&q) + d`: nalgebra's dot of three is (a + b) + c.
                let hit = (n.x * q[0][l] + n.y * q[1][l] + n.z * q[2][l] + d).abs() <= thr;
                *m = 0u64.wrapping_sub(u64::from(hit));
            }
            for l in 0..chunk.len() {
                if let Some(slot) = self.inliers.get_mut(k) {
                    *slot = (c * CHUNK + l) as u32;
                }
                k += (keep[l] & 1) as usize;
                for a in 0..3 {
                    sum[a] += f64::from_bits(q[a][l].to_bits() & keep[l]);
                }
            }
        }
        if k < 3 {
            return None;
        }
        let mean = Vector3::from(sum) / k as f64;
        // The six distinct entries of the sum of r r^T (a product is the same either way round).
        let mut c = [0.0f64; 6];
        for &i in &self.inliers[..k] {
            let r = point(i as usize) - mean;
            c[0] += r.x * r.x;
            c[1] += r.x * r.y;
            c[2] += r.x * r.z;
            c[3] += r.y * r.y;
            c[4] += r.y * r.z;
            c[5] += r.z * r.z;
        }
        let cov = Matrix3::new(c[0], c[1], c[2], c[1], c[3], c[4], c[2], c[4], c[5]);
        let eig = SymmetricEigen::new(cov);
        let i = eig.eigenvalues.imin();
        let mut m: Vector3<f64> = eig.eigenvectors.column(i).into_owned();
        let len = m.norm();
        if !(len > 1e-12) || !m.iter().all(|v| v.is_finite()) {
            return None;
        }
        m /= len;
        if m.z < 0.0 {
            m = -m;
        }
        Some((m, -m.dot(&mean)))
    }
}

/// Points per chunk of the ground fit's vectorised loops.
const CHUNK: usize = 64;

/// A chunk of up to [`CHUNK`] points as f64 columns x, y, z (structure of arrays, so the
/// per-point arithmetic vectorises), padded with zeros.
#[inline(always)]
fn columns(chunk: &[[f32; 3]]) -> [[f64; CHUNK]; 3] {
    let mut q = [[0.0f64; CHUNK]; 3];
    for (l, p) in chunk.iter().enumerate().take(CHUNK) {
        for a in 0..3 {
            q[a][l] = f64::from(p[a]);
        }
    }
    q
}

/// Points within `thr` of the plane (n, d), in f32 as the ground mask decides. With `to_beat`,
/// counting stops once the count cannot exceed it, and a value not above it comes back: a
/// RANSAC candidate that cannot beat the best is dropped either way, and most candidates are
/// far worse, so this skips most of their points.
#[inline(always)]
fn count_inliers(points: &[[f32; 3]], n: &Vector3<f64>, d: f64, thr: f64, to_beat: Option<usize>) -> usize {
    const BLOCK: usize = 1024;
    let (nx, ny, nz, d, t) = (n.x as f32, n.y as f32, n.z as f32, d as f32, thr as f32);
    let mut count = 0usize;
    let mut left = points.len();
    for block in points.chunks(BLOCK) {
        let mut c = 0u32;
        for p in block {
            c += u32::from((nx * p[0] + ny * p[1] + nz * p[2] + d).abs() <= t);
        }
        count += c as usize;
        left -= block.len();
        if to_beat.is_some_and(|b| count + left <= b) {
            break;
        }
    }
    count
}

/// True when the inliers extend at least `min_extent` along both in-plane axes: a thin
/// horizontal slice through a wall gathers many inliers but is no floor.
#[inline(always)]
fn spans(points: &[[f32; 3]], n: &Vector3<f64>, d: f64, thr: f64, min_extent: f64) -> bool {
    let mut u = Vector3::x() - n * n.x;
    if u.norm() < 1e-6 {
        u = Vector3::y() - n * n.y;
    }
    let u = u.normalize();
    let v = n.cross(&u);
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in points {
        let q = Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        if (n.dot(&q) + d).abs() <= thr {
            let a = [u.dot(&q), v.dot(&q)];
            for k in 0..2 {
                lo[k] = lo[k].min(a[k]);
                hi[k] = hi[k].max(a[k]);
            }
        }
    }
    (0..2).all(|k| hi[k] - lo[k] >= min_extent)
}

/// [`GroundFitter::fit`] with fresh buffers.
pub fn fit_ground(points: &[[f32; 3]], cfg: &GroundConfig) -> Option<PlaneFit> {
    GroundFitter::new().fit(points, cfg)
}

/// Marks each point as ground (within `thr` of the plane) in `mask`; returns the count.
pub fn mark_inliers(points: &[[f32; 3]], plane: &Plane, thr: f64, mask: &mut Vec<bool>) -> usize {
    let [nx, ny, nz] = plane.normal.map(|v| v as f32);
    let (d, t) = (plane.offset as f32, thr as f32);
    mask.clear();
    mask.extend(points.iter().map(|p| (nx * p[0] + ny * p[1] + nz * p[2] + d).abs() <= t));
    mask.iter().filter(|m| **m).count()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid_plane(tilt_deg: f64, z0: f64) -> Vec<[f32; 3]> {
        let t = tilt_deg.to_radians();
        let mut v = Vec::new();
        for i in 0..40 {
            for j in 0..40 {
                let x = i as f64 * 0.01;
                let y = j as f64 * 0.01 - 0.2;
                v.push([x as f32, y as f32, (z0 + x * t.tan()) as f32]);
            }
        }
        v
    }

    #[test]
    fn finds_a_level_floor_and_ignores_a_wall() {
        let mut pts = grid_plane(0.0, 0.0);
        // A wall with more points than the floor: plain RANSAC would take it.
        for i in 0..60 {
            for j in 0..40 {
                pts.push([0.5, j as f32 * 0.01 - 0.2, i as f32 * 0.01]);
            }
        }
        let fit = fit_ground(&pts, &GroundConfig::default()).unwrap();
        assert!(fit.plane.tilt_deg() < 0.5, "{:?}", fit.plane);
        assert!(fit.plane.offset.abs() < 1e-3);
        assert!(fit.inliers >= 1600);
    }

    #[test]
    fn deterministic_for_a_seed() {
        let pts = grid_plane(5.0, 0.1);
        let a = fit_ground(&pts, &GroundConfig::default()).unwrap();
        let b = fit_ground(&pts, &GroundConfig::default()).unwrap();
        assert_eq!(a, b);
        assert!((a.plane.tilt_deg() - 5.0).abs() < 0.1);
    }

    #[test]
    fn too_steep_or_too_few_points_is_no_plane() {
        let pts = grid_plane(40.0, 0.0);
        assert!(fit_ground(&pts, &GroundConfig::default()).is_none());
        let cfg = GroundConfig { max_tilt_deg: 50.0, ..GroundConfig::default() };
        assert!(fit_ground(&pts, &cfg).is_some());
        assert!(fit_ground(&pts[..2], &cfg).is_none());
    }

    #[test]
    fn every_vector_level_gives_the_baselines_plane() {
        // A noisy tilted floor with clutter above it, so RANSAC, both refits and the extent
        // check all have work; every vector level the CPU runs must give the baseline code's
        // plane to the last bit.
        let frac = |v: f64| v - v.floor();
        let mut pts = grid_plane(7.0, 0.02);
        for p in pts.iter_mut().enumerate() {
            p.1[2] += (frac(p.0 as f64 * 0.618_034) * 0.01 - 0.005) as f32;
        }
        pts.extend((0..400).map(|i| {
            let f = f64::from(i);
            [
                (frac(f * 0.414_214) * 0.4) as f32,
                (frac(f * 0.732_051) * 0.4 - 0.2) as f32,
                (0.05 + frac(f * 0.236_068) * 0.2) as f32,
            ]
        }));
        let cfg = GroundConfig::default();
        let b = GroundFitter::new().fit_at(Level::Baseline, &pts, &cfg).expect("a plane");
        for level in Level::available() {
            let a = GroundFitter::new().fit_at(level, &pts, &cfg).expect("a plane");
            assert_eq!(a.plane.normal.map(f64::to_bits), b.plane.normal.map(f64::to_bits), "{level:?}");
            assert_eq!(a.plane.offset.to_bits(), b.plane.offset.to_bits(), "{level:?}");
            assert_eq!((a.inliers, a.iterations), (b.inliers, b.iterations), "{level:?}");
        }
        assert!((b.plane.tilt_deg() - 7.0).abs() < 0.5, "{:?}", b.plane);
    }

    /// The refit as it was before the chunked pass: inliers pushed one by one, then summed,
    /// then the covariance.
    fn plain_refit(points: &[[f32; 3]], n: &Vector3<f64>, d: f64, thr: f64) -> Option<(Vector3<f64>, f64)> {
        let point = |p: &[f32; 3]| Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        let inl: Vec<Vector3<f64>> = points.iter().map(point).filter(|q| (n.dot(q) + d).abs() <= thr).collect();
        if inl.len() < 3 {
            return None;
        }
        let mut sum = Vector3::zeros();
        inl.iter().for_each(|q| sum += q);
        let mean = sum / inl.len() as f64;
        let mut c = [0.0f64; 6];
        for q in &inl {
            let r = q - mean;
            c[0] += r.x * r.x;
            c[1] += r.x * r.y;
            c[2] += r.x * r.z;
            c[3] += r.y * r.y;
            c[4] += r.y * r.z;
            c[5] += r.z * r.z;
        }
        let eig = SymmetricEigen::new(Matrix3::new(c[0], c[1], c[2], c[1], c[3], c[4], c[2], c[4], c[5]));
        let mut m: Vector3<f64> = eig.eigenvectors.column(eig.eigenvalues.imin()).into_owned();
        m /= m.norm();
        if m.z < 0.0 {
            m = -m;
        }
        Some((m, -m.dot(&mean)))
    }

    #[test]
    fn chunked_refit_gives_the_plain_loops_bits() {
        // A noisy tilted floor (negative coordinates included) with clutter, a point count
        // that is no multiple of the chunk, and planes a little off so some points drop out.
        let frac = |v: f64| v - v.floor();
        let mut pts = grid_plane(7.0, -0.02);
        for (i, p) in pts.iter_mut().enumerate() {
            p[2] += (frac(i as f64 * 0.618_034) * 0.01 - 0.005) as f32;
            p[0] -= 0.1;
        }
        pts.extend((0..413).map(|i| {
            let f = f64::from(i);
            [
                (frac(f * 0.414_214) * 0.4) as f32,
                (frac(f * 0.732_051) * 0.4 - 0.2) as f32,
                (0.05 + frac(f * 0.236_068) * 0.2) as f32,
            ]
        }));
        let tilt = 7f64.to_radians();
        let thr = 0.015;
        for (dn, dd) in [(0.0, 0.0), (0.02, 0.003), (-0.03, -0.004)] {
            let n = Vector3::new(-(tilt + dn).sin(), 0.0, (tilt + dn).cos());
            let d = 0.02 * tilt.cos() + dd;
            for len in [pts.len(), 2, 3, 65, 130] {
                let pts = &pts[..len];
                let got = GroundFitter::new().refit(pts, &n, d, thr);
                let want = plain_refit(pts, &n, d, thr);
                let bits = |r: Option<(Vector3<f64>, f64)>| r.map(|(m, e)| (m.map(f64::to_bits), e.to_bits()));
                assert_eq!(bits(got), bits(want), "len {len} dn {dn}");
            }
        }
    }

    #[test]
    fn counting_stops_only_when_the_best_cannot_be_beaten() {
        // 3,000 points, every third on z = 0: 1,000 inliers of the plane z = 0.
        let pts: Vec<[f32; 3]> =
            (0..3_000).map(|i| [i as f32 * 1e-3, 0.0, if i % 3 == 0 { 0.0 } else { 0.5 }]).collect();
        let (n, d, thr) = (Vector3::z(), 0.0, 0.015);
        assert_eq!(count_inliers(&pts, &n, d, thr, None), 1_000);
        assert_eq!(count_inliers(&pts, &n, d, thr, Some(999)), 1_000, "a count that beats the best is exact");
        for best in [1_000, 2_000, 2_999] {
            assert!(count_inliers(&pts, &n, d, thr, Some(best)) <= best, "best {best}");
        }
    }
}
