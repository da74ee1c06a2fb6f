//! Test support: a ray-cast D435-like scene generator with known truth, and the shared data
//! folder.
#![allow(dead_code, clippy::neg_cmp_op_on_partial_ord)]

use legi_core::{PointCloud, Pose};
use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;

/// The D435 depth intrinsics the synthetic frames use (87° x 58° on 640x480).
pub const W: u32 = 640;
pub const H: u32 = 480;
pub const FX: f64 = 337.2096;
pub const FY: f64 = 432.9715;
pub const CX: f64 = 319.5;
pub const CY: f64 = 239.5;

/// The synthetic frames' camera: 0.15 m ahead, 0.25 m up, pitched down 40°.
pub fn camera() -> Pose {
    Pose::camera_pitched_down([0.15, 0.0, 0.25], 40f64.to_radians())
}

#[derive(Debug, Clone, Copy)]
pub enum Shape {
    /// Standing on the floor: footprint centre (x, y), size [length (along yawed x), width,
    /// height], yaw about z (rad).
    Box { centre: [f64; 2], size: [f64; 3], yaw: f64 },
    /// Upright on the floor.
    Cylinder { centre: [f64; 2], radius: f64, height: f64 },
    /// The vertical plane x = `x`, infinitely wide and tall.
    Wall { x: f64 },
}

#[derive(Debug, Clone)]
pub struct Scene {
    pub shapes: Vec<Shape>,
    pub floor: bool,
    /// Fraction of pixels set to NaN.
    pub nan_fraction: f64,
    /// Fraction of pixels set to (0, 0, 0), as librealsense does for no depth.
    pub zero_fraction: f64,
    /// D435-like depth noise, sigma = clamp(0.002 + 0.002 z^2, 0.002, 0.005), 1 mm steps.
    pub noise: bool,
    pub seed: u64,
}

impl Scene {
    pub fn new(shapes: Vec<Shape>) -> Self {
        Self { shapes, floor: true, nan_fraction: 0.03, zero_fraction: 0.005, noise: true, seed: 1 }
    }
}

/// Table 1's box (object 2) with its near face at x = 0.36 m, centred at y = -0.03 m.
pub fn table1_box() -> Shape {
    Shape::Box { centre: [0.36 + 0.15, -0.03], size: [0.300, 0.224, 0.115], yaw: 0.0 }
}

/// Table 1's cylinder (object 1) with its near side at x = 0.36 m.
pub fn table1_cylinder() -> Shape {
    Shape::Cylinder { centre: [0.36 + 0.0331, -0.03], radius: 0.0331, height: 0.1152 }
}

fn hit(shape: &Shape, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<f64> {
    match *shape {
        Shape::Box { centre, size, yaw } => {
            // Into the box frame: origin at the footprint centre on the floor, x along the yaw.
            let (s, c) = yaw.sin_cos();
            let rel = Vector3::new(o.x - centre[0], o.y - centre[1], o.z);
            let lo = Vector3::new(c * rel.x + s * rel.y, -s * rel.x + c * rel.y, rel.z);
            let ld = Vector3::new(c * d.x + s * d.y, -s * d.x + c * d.y, d.z);
            let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
            let half = [size[0] / 2.0, size[1] / 2.0];
            let bounds = [(-half[0], half[0]), (-half[1], half[1]), (0.0, size[2])];
            for a in 0..3 {
                let (b0, b1) = bounds[a];
                if ld[a].abs() < 1e-12 {
                    if lo[a] < b0 || lo[a] > b1 {
                        return None;
                    }
                } else {
                    let (mut ta, mut tb) = ((b0 - lo[a]) / ld[a], (b1 - lo[a]) / ld[a]);
                    if ta > tb {
                        std::mem::swap(&mut ta, &mut tb);
                    }
                    t0 = t0.max(ta);
                    t1 = t1.min(tb);
                }
            }
            (t0 <= t1 && t0 > 0.0).then_some(t0)
        }
        Shape::Cylinder { centre, radius, height } => {
            let (px, py) = (o.x - centre[0], o.y - centre[1]);
            let mut best = f64::INFINITY;
            let a = d.x * d.x + d.y * d.y;
            if a > 1e-12 {
                let b = 2.0 * (px * d.x + py * d.y);
                let cc = px * px + py * py - radius * radius;
                let disc = b * b - 4.0 * a * cc;
                if disc >= 0.0 {
                    let t = (-b - disc.sqrt()) / (2.0 * a);
                    let z = o.z + t * d.z;
                    if t > 0.0 && (0.0..=height).contains(&z) {
                        best = t;
                    }
                }
            }
            if d.z.abs() > 1e-12 {
                let t = (height - o.z) / d.z;
                let (x, y) = (px + t * d.x, py + t * d.y);
                if t > 0.0 && x * x + y * y <= radius * radius {
                    best = best.min(t);
                }
            }
            best.is_finite().then_some(best)
        }
        Shape::Wall { x } => {
            if d.x.abs() < 1e-12 {
                return None;
            }
            let t = (x - o.x) / d.x;
            (t > 0.0 && o.z + t * d.z >= 0.0).then_some(t)
        }
    }
}

fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    // Box-Muller; u1 in (0, 1].
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Renders the scene as an organised 640x480 cloud in the camera's optical frame.
pub fn render(scene: &Scene, pose: &Pose) -> PointCloud {
    let iso = pose.to_isometry();
    let o = iso.translation.vector;
    let mut rng = ChaCha8Rng::seed_from_u64(scene.seed);
    let mut pts = Vec::with_capacity((W * H) as usize);
    for v in 0..H {
        for u in 0..W {
            let dc = Vector3::new((f64::from(u) - CX) / FX, (f64::from(v) - CY) / FY, 1.0);
            let d = iso.rotation * dc;
            // With dc.z = 1 the ray parameter is the camera depth.
            let mut t = f64::INFINITY;
            if scene.floor && d.z < -1e-12 {
                t = -o.z / d.z;
            }
            for s in &scene.shapes {
                if let Some(ts) = hit(s, &o, &d) {
                    t = t.min(ts);
                }
            }
            let r: f64 = rng.random();
            let noise = gaussian(&mut rng);
            if r < scene.nan_fraction {
                pts.push([f32::NAN; 3]);
                continue;
            }
            if r < scene.nan_fraction + scene.zero_fraction {
                pts.push([0.0; 3]);
                continue;
            }
            if !(t < 3.0) {
                pts.push([f32::NAN; 3]);
                continue;
            }
            let z = if scene.noise {
                let sigma = (0.002 + 0.002 * t * t).clamp(0.002, 0.005);
                ((t + sigma * noise) * 1000.0).round() / 1000.0
            } else {
                t
            };
            let p = dc * z;
            pts.push([p.x as f32, p.y as f32, p.z as f32]);
        }
    }
    PointCloud { width: W, height: H, points: pts }
}

/// The truth of a box shape as (centre, [depth, width, height], yaw) in the robot frame, with
/// the yaw wrapped into (-45°, 45°] the way the detector reports it.
pub fn box_truth(shape: &Shape) -> ([f64; 3], [f64; 3], f64) {
    match *shape {
        Shape::Box { centre, size, yaw } => {
            use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};
            let (mut y, mut l) = (yaw, [size[0], size[1]]);
            while y > FRAC_PI_4 {
                y -= FRAC_PI_2;
                l = [l[1], l[0]];
            }
            while y <= -FRAC_PI_4 {
                y += FRAC_PI_2;
                l = [l[1], l[0]];
            }
            ([centre[0], centre[1], size[2] / 2.0], [l[0], l[1], size[2]], y)
        }
        Shape::Cylinder { centre, radius, height } => {
            ([centre[0], centre[1], height / 2.0], [2.0 * radius, 2.0 * radius, height], 0.0)
        }
        Shape::Wall { .. } => panic!("a wall has no box"),
    }
}

/// A point of the truth box given as fractions (depth from the front, width from the right,
/// height from the bottom).
pub fn truth_point(shape: &Shape, f: [f64; 3]) -> [f64; 3] {
    let (c, e, yaw) = box_truth(shape);
    let (s, co) = yaw.sin_cos();
    let local = Vector3::new((f[0] - 0.5) * e[0], (f[1] - 0.5) * e[1], (f[2] - 0.5) * e[2]);
    let p = Point3::new(c[0] + co * local.x - s * local.y, c[1] + s * local.x + co * local.y, c[2] + local.z);
    [p.x, p.y, p.z]
}

/// `../shared` beside the repository root, or `None` with a printed reason.
pub fn shared_dir(what: &str) -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared");
    if dir.join("data/clouds").is_dir() {
        Some(dir)
    } else {
        eprintln!("SKIPPED {what}: ../shared/data/clouds is not beside the repository ({})", dir.display());
        None
    }
}
