//! The simulated RealSense D435 depth stream: a pinhole camera whose rays are cast into the
//! scene, with the depth noise and invalid pixels of the synthetic frames in
//! shared/data/clouds (their README gives the model this follows).

use crate::scenario::CameraSettings;
use legi_core::PointCloud;
use nalgebra::{Isometry3, Point3, Vector3};
use rand::{Rng, RngCore};

/// D435 depth stream at 640x480 with its 87 x 58 degree field of view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    /// Image columns, pixels.
    pub width: u32,
    /// Image rows, pixels.
    pub height: u32,
    /// Focal length along u, pixels.
    pub fx: f64,
    /// Focal length along v, pixels.
    pub fy: f64,
    /// Principal point u, pixels.
    pub cx: f64,
    /// Principal point v, pixels.
    pub cy: f64,
}

impl Intrinsics {
    /// The D435 depth stream: 640x480, focal lengths from its 87 x 58 degree field of view,
    /// principal point at the image centre.
    pub fn d435() -> Self {
        Self {
            width: 640,
            height: 480,
            fx: 320.0 / 43.5f64.to_radians().tan(),
            fy: 240.0 / 29f64.to_radians().tan(),
            cx: 319.5,
            cy: 239.5,
        }
    }
}

/// Something rays can be cast into. `dir` is not normalised: the returned parameter `t`
/// gives the hit at `origin + t * dir`, so with a camera ray of optical z = 1 it is the depth.
pub trait RayScene {
    /// The nearest hit along `origin + t * dir` no further than `t = max_t`, as `t`; `None` on a
    /// miss.
    fn cast(&self, origin: &Point3<f64>, dir: &Vector3<f64>, max_t: f64) -> Option<f64>;

    /// World boxes (min, max) that hold everything [`RayScene::cast`] can hit besides what
    /// [`RayScene::cast_background`] covers; `None` = unknown, every ray takes `cast`.
    fn bounds(&self) -> Option<Vec<(Point3<f64>, Point3<f64>)>> {
        None
    }

    /// A ray known to miss every box of [`RayScene::bounds`] (e.g. only the floor).
    fn cast_background(&self, origin: &Point3<f64>, dir: &Vector3<f64>, max_t: f64) -> Option<f64> {
        self.cast(origin, dir, max_t)
    }

    /// A ray that can only hit the background and the things of the boxes in `candidates`
    /// (bit i = box i of [`RayScene::bounds`]).
    fn cast_candidates(&self, origin: &Point3<f64>, dir: &Vector3<f64>, max_t: f64, candidates: u64) -> Option<f64> {
        let _ = candidates;
        self.cast(origin, dir, max_t)
    }
}

/// Depth camera: geometry plus noise settings. Pure: the scene and the RNG are passed in.
#[derive(Debug, Clone)]
pub struct DepthCamera {
    /// The pinhole geometry (before decimation).
    pub intrinsics: Intrinsics,
    /// Noise, invalid pixels, range and decimation, from the scenario.
    pub settings: CameraSettings,
    /// Unit-depth ray per kept pixel, optical frame, row-major.
    rays: Vec<Vector3<f64>>,
    width: u32,
    height: u32,
}

impl DepthCamera {
    /// A camera with its unit-depth ray per kept pixel computed once (every `decimation`-th pixel
    /// in u and v).
    pub fn new(intrinsics: Intrinsics, settings: CameraSettings) -> Self {
        let d = settings.decimation.max(1);
        let width = intrinsics.width.div_ceil(d);
        let height = intrinsics.height.div_ceil(d);
        let mut rays = Vec::with_capacity((width * height) as usize);
        for j in 0..height {
            let v = f64::from(j * d);
            for i in 0..width {
                let u = f64::from(i * d);
                rays.push(Vector3::new((u - intrinsics.cx) / intrinsics.fx, (v - intrinsics.cy) / intrinsics.fy, 1.0));
            }
        }
        Self { intrinsics, settings, rays, width, height }
    }

    /// Output cloud size (after decimation).
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// Depth noise standard deviation at depth `z`, m.
    pub fn sigma(&self, z: f64) -> f64 {
        let s = &self.settings;
        (s.sigma_base_m + s.sigma_quadratic_per_m * z * z).clamp(s.sigma_min_m, s.sigma_max_m)
    }

    /// One organised frame in the optical frame; `camera_in_world` is the optical frame's
    /// pose in the scene's frame.
    pub fn capture(
        &self,
        scene: &impl RayScene,
        camera_in_world: &Isometry3<f64>,
        rng: &mut impl RngCore,
    ) -> PointCloud {
        let s = &self.settings;
        let origin = Point3::from(camera_in_world.translation.vector);
        let rot = camera_in_world.rotation;
        let mut points = Vec::with_capacity(self.rays.len());
        let mut normal = NormalPairs::default();
        // Most pixels see only the floor, and most others one object: each pixel is cast
        // only against the things whose boxes project onto it (with the BVH over a whole
        // scene this was 4 times slower).
        let mask = scene.bounds().filter(|b| b.len() <= 64).map(|b| self.pixel_mask(&b, camera_in_world));
        for (idx, ray) in self.rays.iter().enumerate() {
            let dir = rot * ray;
            let hit = match mask.as_ref().map(|m| m[idx]) {
                None => scene.cast(&origin, &dir, s.max_range_m),
                Some(0) => scene.cast_background(&origin, &dir, s.max_range_m),
                Some(bits) => scene.cast_candidates(&origin, &dir, s.max_range_m, bits),
            };
            let point = match hit {
                Some(z) if z > 0.0 => {
                    let z = if s.noise { self.noisy(z, normal.sample(rng)) } else { z };
                    if z > 0.0 && z <= s.max_range_m {
                        [(ray.x * z) as f32, (ray.y * z) as f32, z as f32]
                    } else {
                        [f32::NAN; 3]
                    }
                }
                _ => [f32::NAN; 3],
            };
            points.push(point);
        }
        if s.noise && (s.nan_fraction > 0.0 || s.zero_fraction > 0.0) {
            for p in &mut points {
                let u: f64 = rng.random();
                if u < s.nan_fraction {
                    *p = [f32::NAN; 3];
                } else if u < s.nan_fraction + s.zero_fraction {
                    *p = [0.0; 3];
                }
            }
        }
        PointCloud { width: self.width, height: self.height, points }
    }

    /// Which boxes can cover each kept pixel (bit i = box i): each box's corners (clipped to
    /// just in front of the camera) projected, bounding rectangle grown by a pixel.
    fn pixel_mask(&self, boxes: &[(Point3<f64>, Point3<f64>)], camera_in_world: &Isometry3<f64>) -> Vec<u64> {
        const NEAR: f64 = 1e-3;
        let k = &self.intrinsics;
        let d = f64::from(self.settings.decimation.max(1));
        let mut mask = vec![0u64; self.rays.len()];
        let inv = camera_in_world.inverse();
        for (bit, (lo, hi)) in boxes.iter().enumerate() {
            let corners: [Point3<f64>; 8] = std::array::from_fn(|c| {
                inv * Point3::new(
                    if c & 1 == 0 { lo.x } else { hi.x },
                    if c & 2 == 0 { lo.y } else { hi.y },
                    if c & 4 == 0 { lo.z } else { hi.z },
                )
            });
            let mut front: Vec<Point3<f64>> = corners.iter().copied().filter(|p| p.z >= NEAR).collect();
            if front.is_empty() {
                continue;
            }
            for a in 0..8usize {
                for bit in [1usize, 2, 4] {
                    let b = a | bit;
                    if b == a {
                        continue;
                    }
                    let (pa, pb) = (corners[a], corners[b]);
                    if (pa.z >= NEAR) != (pb.z >= NEAR) {
                        let t = (NEAR - pa.z) / (pb.z - pa.z);
                        front.push(pa + (pb - pa) * t);
                    }
                }
            }
            let (mut umin, mut umax, mut vmin, mut vmax) =
                (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
            for p in &front {
                let u = k.fx * p.x / p.z + k.cx;
                let v = k.fy * p.y / p.z + k.cy;
                umin = umin.min(u);
                umax = umax.max(u);
                vmin = vmin.min(v);
                vmax = vmax.max(v);
            }
            let (umin, umax, vmin, vmax) =
                if umin.is_finite() && umax.is_finite() && vmin.is_finite() && vmax.is_finite() {
                    (umin, umax, vmin, vmax)
                } else {
                    (f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY)
                };
            let i0 = ((umin - 1.0) / d).ceil().max(0.0);
            let i1 = ((umax + 1.0) / d).floor().min(f64::from(self.width) - 1.0);
            let j0 = ((vmin - 1.0) / d).ceil().max(0.0);
            let j1 = ((vmax + 1.0) / d).floor().min(f64::from(self.height) - 1.0);
            if i0 > i1 || j0 > j1 {
                continue;
            }
            let w = self.width as usize;
            for j in j0 as usize..=j1 as usize {
                mask[j * w + i0 as usize..=j * w + i1 as usize].iter_mut().for_each(|m| *m |= 1 << bit);
            }
        }
        mask
    }

    fn noisy(&self, z: f64, n01: f64) -> f64 {
        let mut z = z + self.sigma(z) * n01;
        if self.settings.quantum_m > 0.0 {
            z = (z / self.settings.quantum_m).round() * self.settings.quantum_m;
        }
        z
    }
}

/// N(0, 1) samples by Box-Muller, using both values of each pair (the transcendentals are
/// most of a noisy frame's cost); rand 0.9 has no normal distribution of its own.
#[derive(Debug, Default)]
pub struct NormalPairs {
    spare: Option<f64>,
}

impl NormalPairs {
    /// One N(0, 1) sample: the spare of the last pair if there is one, else a new pair's first.
    pub fn sample(&mut self, rng: &mut impl RngCore) -> f64 {
        if let Some(v) = self.spare.take() {
            return v;
        }
        let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1]: ln is finite
        let u2: f64 = rng.random();
        let r = (-2.0 * u1.ln()).sqrt();
        let (sin, cos) = (std::f64::consts::TAU * u2).sin_cos();
        self.spare = Some(r * sin);
        r * cos
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use legi_core::Pose;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// The floor z = 0 alone.
    struct Floor;
    impl RayScene for Floor {
        fn cast(&self, o: &Point3<f64>, d: &Vector3<f64>, max_t: f64) -> Option<f64> {
            (d.z < 0.0).then(|| -o.z / d.z).filter(|t| *t <= max_t)
        }
    }

    fn exact() -> CameraSettings {
        CameraSettings { noise: false, ..CameraSettings::default() }
    }

    #[test]
    fn intrinsics_match_the_brief() {
        let k = Intrinsics::d435();
        assert!((k.fx - 337.2096).abs() < 1e-3 && (k.fy - 432.9715).abs() < 1e-3);
    }

    #[test]
    fn floor_points_land_on_the_floor() {
        let cam = DepthCamera::new(Intrinsics::d435(), CameraSettings { decimation: 4, ..exact() });
        let pose = Pose::camera_pitched_down([0.15, 0.0, 0.25], 40f64.to_radians()).to_isometry();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let cloud = cam.capture(&Floor, &pose, &mut rng);
        assert_eq!((cloud.width, cloud.height), (160, 120));
        let mut valid = 0;
        for p in &cloud.points {
            if PointCloud::is_valid_point(p) {
                valid += 1;
                let w = pose * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                assert!(w.z.abs() < 1e-5, "{w:?}");
            }
        }
        // Pitched 40 deg down with a 29 deg half field, even the top row meets the floor
        // (11 deg below the horizon, about 1.3 m ahead) well inside the 3 m range.
        assert_eq!(valid, 160 * 120);
    }

    #[test]
    fn noise_statistics_follow_the_model() {
        let settings = CameraSettings { nan_fraction: 0.03, zero_fraction: 0.005, ..CameraSettings::default() };
        let cam = DepthCamera::new(Intrinsics::d435(), settings);
        // Camera looking straight down from 1 m: every pixel sees the floor at z ~ 1 m.
        let pose = Isometry3::from_parts(
            nalgebra::Translation3::new(0.0, 0.0, 1.0),
            nalgebra::UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
        );
        let exact_cam = DepthCamera::new(Intrinsics::d435(), exact());
        let truth = exact_cam.capture(&Floor, &pose, &mut ChaCha8Rng::seed_from_u64(0));
        let cloud = cam.capture(&Floor, &pose, &mut ChaCha8Rng::seed_from_u64(7));
        let (mut nan, mut zero, mut n, mut sum, mut sum2) = (0usize, 0usize, 0usize, 0.0, 0.0);
        for (p, t) in cloud.points.iter().zip(&truth.points) {
            if p[2].is_nan() {
                nan += 1;
            } else if *p == [0.0; 3] {
                zero += 1;
            } else {
                let e = f64::from(p[2]) - f64::from(t[2]);
                // Quantised to 1 mm.
                assert!((f64::from(p[2]) * 1000.0 - (f64::from(p[2]) * 1000.0).round()).abs() < 1e-3);
                n += 1;
                sum += e;
                sum2 += e * e;
            }
        }
        let total = cloud.len() as f64;
        assert!((nan as f64 / total - 0.03).abs() < 0.003, "nan share {}", nan as f64 / total);
        assert!((zero as f64 / total - 0.005).abs() < 0.001, "zero share {}", zero as f64 / total);
        let mean = sum / n as f64;
        let sd = (sum2 / n as f64 - mean * mean).sqrt();
        // sigma(1 m) = 0.004 m; 1 mm quantisation adds 1/sqrt(12) mm in quadrature.
        let expected = (0.004f64.powi(2) + 0.001f64.powi(2) / 12.0).sqrt();
        assert!(mean.abs() < 2e-4, "mean {mean}");
        assert!((sd - expected).abs() < 2e-4, "sd {sd} vs {expected}");
    }

    #[test]
    fn same_seed_same_frame() {
        let cam = DepthCamera::new(Intrinsics::d435(), CameraSettings { decimation: 8, ..CameraSettings::default() });
        let pose = Pose::camera_pitched_down([0.15, 0.0, 0.25], 40f64.to_radians()).to_isometry();
        let a = cam.capture(&Floor, &pose, &mut ChaCha8Rng::seed_from_u64(3));
        let b = cam.capture(&Floor, &pose, &mut ChaCha8Rng::seed_from_u64(3));
        let c = cam.capture(&Floor, &pose, &mut ChaCha8Rng::seed_from_u64(4));
        let bits = |c: &PointCloud| c.points.iter().flat_map(|p| p.map(f32::to_bits)).collect::<Vec<_>>();
        assert_eq!(bits(&a), bits(&b));
        assert_ne!(bits(&a), bits(&c));
    }
}
