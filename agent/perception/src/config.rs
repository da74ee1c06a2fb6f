//! Every tunable of the pipeline in one serde struct. Defaults are the PCL reference's
//! parameters (../shared/bench/pcl/README.md), which follow the paper where it gives values.

use legi_core::Pose;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Largest coordinate magnitude (m, robot frame) the pipeline accepts; anything further away
/// is no workspace of a leg and would only overflow the voxel indices.
pub const MAX_COORDINATE: f32 = 1000.0;

/// The pipeline's parameters. Lengths in m, angles in degrees (easier to write in TOML).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct PerceptionConfig {
    /// Camera optical frame in the robot frame (base_footprint). `None`: the caller supplies it
    /// (the `detect` command then takes the PCD `VIEWPOINT`).
    pub camera_pose: Option<Pose>,
    /// Voxel edge, m (paper: 0.01). Cells are aligned to multiples of it, as PCL's VoxelGrid.
    pub voxel_leaf: f64,
    /// The front legs' workspace in the robot frame; an axis left out is not limited.
    pub passthrough: Passthrough,
    /// Ground plane search.
    pub ground: GroundConfig,
    /// Euclidean cluster extraction.
    pub cluster: ClusterConfig,
    /// Which clusters a leg should touch.
    pub obstacle: ObstacleConfig,
    /// The widening radius search for the closest obstacle.
    pub search: SearchConfig,
    /// Key contact points on the grounded oriented box (paper Figure 4), in order.
    pub key_points: Vec<KeyPointSpec>,
}

/// Inclusive limits `[low, high]` per robot-frame axis, m. Without a `[passthrough]` table
/// all three defaults apply; within one, an axis left out is not limited.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Passthrough {
    /// Forward, m. Default 0.2..0.9.
    pub x: Option<[f64; 2]>,
    /// Left, m. Default -0.4..0.4.
    pub y: Option<[f64; 2]>,
    /// Up, m. Default -0.05..0.4.
    pub z: Option<[f64; 2]>,
}

/// The RANSAC search for the ground plane among the voxel centroids: a plane tilted at most
/// `max_tilt_deg` from level, with enough inliers spread wide enough.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct GroundConfig {
    /// A point within this distance of the plane is ground, m. Default 0.015.
    pub distance_threshold: f64,
    /// RANSAC iteration cap. Default 1000.
    pub max_iterations: u32,
    /// Wanted probability of drawing one all-inlier sample (PCL's adaptive stop). Default 0.99.
    pub probability: f64,
    /// Largest angle between the plane normal and the robot's z axis, degrees. Default 20.
    pub max_tilt_deg: f64,
    /// Fewest inliers a plane needs to count as the ground. Default 100.
    pub min_inliers: u32,
    /// The inliers must extend at least this far along both in-plane axes, m: a slice
    /// through a wall is no floor. Default 0.1.
    pub min_extent: f64,
    /// RNG seed, so that a frame always gives the same plane. Default 0.
    pub rng_seed: u64,
}

/// Euclidean cluster extraction of the points above the ground (PCL's
/// EuclideanClusterExtraction parameters).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct ClusterConfig {
    /// Points closer than this belong to one cluster, m. Default 0.02.
    pub tolerance: f64,
    /// Smaller clusters are noise and dropped (PCL's min cluster size), points. Default 50.
    pub min_points: u32,
    /// Larger clusters are too large to move (PCL's max cluster size), points. Default 10^7.
    pub max_points: u32,
}

/// Which clusters are obstacles a leg should move, and how their box is fitted.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct ObstacleConfig {
    /// A cluster whose top is at most this high above the ground can be stepped over and is
    /// not manipulated, m. Default 0.04.
    pub steppable_height: f64,
    /// Longest footprint side of a movable obstacle, m. Default 0.5.
    pub max_length: f64,
    /// Tallest movable obstacle, m. Default 0.3.
    pub max_height: f64,
    /// Below this footprint-area gain, yaw is reported as 0 (a round or square footprint has
    /// no meaningful yaw), fraction. Default 0.05 (a 0.300 x 0.224 box turned by
    /// 1.4° saves 5 %).
    pub yaw_min_area_gain: f64,
    /// The obstacle box's sides and top sit at this quantile of the cluster's points, not at
    /// the extreme point, since depth noise scatters single points outward, fraction. Default
    /// 0.01. The raw AABB is never trimmed.
    pub box_trim_fraction: f64,
}

/// Where the widening search starts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum SeedPoint {
    /// A fixed point in the robot frame, m ("straight ahead on the centre line").
    Point([f64; 3]),
    /// Where the camera's optical axis meets the fitted ground plane.
    OpticalAxisOnPlane,
}

/// The widening radius search from a seed point for the closest obstacle (the paper's octree
/// search): radii `initial_radius`, `initial_radius + radius_step`, ... up to `max_radius`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct SearchConfig {
    /// Default: the point (0.25, 0, 0), the nearest floor the synthetic camera sees.
    pub seed: SeedPoint,
    /// First radius, m. Default 0.02.
    pub initial_radius: f64,
    /// Radius increment per step, m. Default 0.02.
    pub radius_step: f64,
    /// Give up beyond this radius, m. Default 2.0.
    pub max_radius: f64,
}

/// A key point as fractions of the grounded oriented box, in the box's own yawed frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct KeyPointSpec {
    /// The paper's number (Figure 4) or the user's.
    pub number: u32,
    /// What the point is, e.g. "front_centre"; copied into the [`KeyPoint`](legi_core::KeyPoint).
    pub name: String,
    /// Depth from the front face (0, facing the robot) to the back face (1).
    pub depth: f64,
    /// Width from the right face (0, -y) to the left face (1).
    pub width: f64,
    /// Height from the bottom (0, on the ground) to the top (1).
    pub height: f64,
}

impl KeyPointSpec {
    /// A key point `number` called `name` at the box fractions `depth`, `width`, `height` (each in
    /// [0, 1], checked by [`PerceptionConfig::validate`]).
    pub fn new(number: u32, name: &str, depth: f64, width: f64, height: f64) -> Self {
        Self { number, name: name.to_string(), depth, width, height }
    }

    /// The paper's five points (Figure 4).
    pub fn paper_defaults() -> Vec<KeyPointSpec> {
        vec![
            KeyPointSpec::new(1, "front_top_centre", 0.0, 0.5, 1.0),
            KeyPointSpec::new(2, "front_centre", 0.0, 0.5, 0.5),
            KeyPointSpec::new(3, "right_centre", 0.5, 0.0, 0.5),
            KeyPointSpec::new(4, "left_centre", 0.5, 1.0, 0.5),
            KeyPointSpec::new(5, "left_back_centre", 1.0, 1.0, 0.5),
        ]
    }
}

impl Default for Passthrough {
    fn default() -> Self {
        Self { x: Some([0.2, 0.9]), y: Some([-0.4, 0.4]), z: Some([-0.05, 0.4]) }
    }
}

impl Default for GroundConfig {
    fn default() -> Self {
        Self {
            distance_threshold: 0.015,
            max_iterations: 1000,
            probability: 0.99,
            max_tilt_deg: 20.0,
            min_inliers: 100,
            min_extent: 0.1,
            rng_seed: 0,
        }
    }
}

impl Default for ClusterConfig {
    fn default() -> Self {
        Self { tolerance: 0.02, min_points: 50, max_points: 10_000_000 }
    }
}

impl Default for ObstacleConfig {
    fn default() -> Self {
        Self {
            steppable_height: 0.04,
            max_length: 0.5,
            max_height: 0.3,
            yaw_min_area_gain: 0.05,
            box_trim_fraction: 0.01,
        }
    }
}

impl Default for SearchConfig {
    fn default() -> Self {
        Self { seed: SeedPoint::Point([0.25, 0.0, 0.0]), initial_radius: 0.02, radius_step: 0.02, max_radius: 2.0 }
    }
}

impl Default for PerceptionConfig {
    fn default() -> Self {
        Self {
            camera_pose: None,
            voxel_leaf: 0.01,
            passthrough: Passthrough::default(),
            ground: GroundConfig::default(),
            cluster: ClusterConfig::default(),
            obstacle: ObstacleConfig::default(),
            search: SearchConfig::default(),
            key_points: KeyPointSpec::paper_defaults(),
        }
    }
}

/// A configuration value [`PerceptionConfig::validate`] rejects (and so [`Detector::new`](crate::Detector::new)).
#[derive(Debug, Clone, Error, PartialEq)]
pub enum ConfigError {
    /// A number outside its allowed range (or not finite).
    #[error("{field} = {value} is out of range: {why}")]
    OutOfRange {
        /// The key's path, e.g. `ground.max_tilt_deg`.
        field: &'static str,
        /// The value given (an integer setting converted to f64).
        value: f64,
        /// The rule it breaks, e.g. "must be in [0, 89] degrees".
        why: &'static str,
    },
    /// A passthrough axis whose limits are not finite, not ordered or beyond [`MAX_COORDINATE`].
    #[error("passthrough {axis} limits [{low}, {high}] must be finite, low <= high, within ±{MAX_COORDINATE} m")]
    BadLimits {
        /// `'x'`, `'y'` or `'z'`.
        axis: char,
        /// The lower limit given, m.
        low: f64,
        /// The upper limit given, m.
        high: f64,
    },
    /// `camera_pose` has a non-finite number or a zero quaternion.
    #[error("camera_pose must be finite with a non-zero quaternion")]
    BadCameraPose,
    /// A key point with a fraction that is not finite or not within [0, 1].
    #[error("key point {name:?}: fractions must be finite and within [0, 1]")]
    BadKeyPoint {
        /// The key point's name.
        name: String,
    },
    /// `cluster.min_points` exceeds `cluster.max_points`.
    #[error("cluster min_points {min} exceeds max_points {max}")]
    ClusterSizes {
        /// `cluster.min_points`.
        min: u32,
        /// `cluster.max_points`.
        max: u32,
    },
    /// The text is not TOML for a perception config.
    #[error("not a perception config: {0}")]
    Parse(String),
    /// The file could not be read.
    #[error("cannot read perception config {path}: {reason}")]
    Read {
        /// The file.
        path: String,
        /// What the OS said.
        reason: String,
    },
    /// The file was read but its config is not usable.
    #[error("perception config {path}: {source}")]
    File {
        /// The file.
        path: String,
        /// What is wrong with it.
        source: Box<ConfigError>,
    },
}

fn check(field: &'static str, value: f64, ok: bool, why: &'static str) -> Result<(), ConfigError> {
    if ok && value.is_finite() {
        Ok(())
    } else {
        Err(ConfigError::OutOfRange { field, value, why })
    }
}

impl PerceptionConfig {
    /// Parses and validates a config file's text (agent/config/perception.toml lists every
    /// field with its default; a missing field takes it).
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let config: Self = toml::from_str(text).map_err(|e| ConfigError::Parse(e.to_string()))?;
        config.validate()?;
        Ok(config)
    }

    /// Reads, parses and validates the config file at `path`.
    pub fn load(path: &std::path::Path) -> Result<Self, ConfigError> {
        let file = |source| ConfigError::File { path: path.display().to_string(), source: Box::new(source) };
        let text = std::fs::read_to_string(path)
            .map_err(|e| ConfigError::Read { path: path.display().to_string(), reason: e.to_string() })?;
        Self::from_toml_str(&text).map_err(file)
    }

    /// The config file at `path` ([`load`](Self::load)), or the defaults when none is given.
    pub fn load_or_default(path: Option<&std::path::Path>) -> Result<Self, ConfigError> {
        path.map_or_else(|| Ok(Self::default()), Self::load)
    }

    /// Rejects values the pipeline cannot run with, so `detect` never meets them.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let c = self;
        check("voxel_leaf", c.voxel_leaf, (0.001..=1.0).contains(&c.voxel_leaf), "must be in [0.001, 1] m")?;
        for (axis, lim) in [('x', c.passthrough.x), ('y', c.passthrough.y), ('z', c.passthrough.z)] {
            if let Some([low, high]) = lim {
                let m = f64::from(MAX_COORDINATE);
                if !(low.is_finite() && high.is_finite() && low <= high && low >= -m && high <= m) {
                    return Err(ConfigError::BadLimits { axis, low, high });
                }
            }
        }
        let g = &c.ground;
        check(
            "ground.distance_threshold",
            g.distance_threshold,
            g.distance_threshold > 0.0 && g.distance_threshold <= 1.0,
            "must be in (0, 1] m",
        )?;
        check("ground.max_iterations", f64::from(g.max_iterations), g.max_iterations >= 1, "must be at least 1")?;
        check("ground.probability", g.probability, g.probability > 0.0 && g.probability < 1.0, "must be in (0, 1)")?;
        check(
            "ground.max_tilt_deg",
            g.max_tilt_deg,
            (0.0..=89.0).contains(&g.max_tilt_deg),
            "must be in [0, 89] degrees",
        )?;
        check("ground.min_extent", g.min_extent, (0.0..=100.0).contains(&g.min_extent), "must be in [0, 100] m")?;
        check("ground.min_inliers", f64::from(g.min_inliers), g.min_inliers >= 3, "must be at least 3")?;
        let k = &c.cluster;
        check(
            "cluster.tolerance",
            k.tolerance,
            k.tolerance >= c.voxel_leaf * 0.5 && k.tolerance <= 1.0,
            "must be in [voxel_leaf / 2, 1] m",
        )?;
        check("cluster.min_points", f64::from(k.min_points), k.min_points >= 1, "must be at least 1")?;
        if k.min_points > k.max_points {
            return Err(ConfigError::ClusterSizes { min: k.min_points, max: k.max_points });
        }
        let o = &c.obstacle;
        check("obstacle.steppable_height", o.steppable_height, o.steppable_height >= 0.0, "must be >= 0 m")?;
        check("obstacle.max_length", o.max_length, o.max_length > 0.0, "must be > 0 m")?;
        check("obstacle.max_height", o.max_height, o.max_height > o.steppable_height, "must exceed steppable_height")?;
        check(
            "obstacle.box_trim_fraction",
            o.box_trim_fraction,
            (0.0..=0.2).contains(&o.box_trim_fraction),
            "must be in [0, 0.2]",
        )?;
        check(
            "obstacle.yaw_min_area_gain",
            o.yaw_min_area_gain,
            (0.0..1.0).contains(&o.yaw_min_area_gain),
            "must be in [0, 1)",
        )?;
        let s = &c.search;
        if let SeedPoint::Point(p) = s.seed {
            for v in p {
                check(
                    "search.seed",
                    v,
                    v.abs() <= f64::from(MAX_COORDINATE),
                    "must be finite and within the robot's surroundings",
                )?;
            }
        }
        check("search.initial_radius", s.initial_radius, s.initial_radius > 0.0, "must be > 0 m")?;
        check("search.radius_step", s.radius_step, s.radius_step > 0.0, "must be > 0 m")?;
        check(
            "search.max_radius",
            s.max_radius,
            s.max_radius >= s.initial_radius && s.max_radius <= 100.0,
            "must be in [initial_radius, 100] m",
        )?;
        // Bound the number of search steps so a tiny step cannot make a frame take forever.
        let steps = (s.max_radius - s.initial_radius) / s.radius_step;
        check("search.radius_step", s.radius_step, steps <= 10_000.0, "gives more than 10,000 search steps")?;
        if let Some(p) = &c.camera_pose {
            if !p.is_valid() {
                return Err(ConfigError::BadCameraPose);
            }
        }
        for kp in &c.key_points {
            let ok = [kp.depth, kp.width, kp.height].iter().all(|f| f.is_finite() && (0.0..=1.0).contains(f));
            if !ok {
                return Err(ConfigError::BadKeyPoint { name: kp.name.clone() });
            }
        }
        Ok(())
    }

    /// The configuration for the real PCL test frames, which are in the sensor's optical frame
    /// with no usable pose: the robot frame is the level camera at the origin (x = depth).
    pub fn sensor_frame() -> Self {
        let rot = Pose::optical_to_body_level().into_inner();
        Self {
            camera_pose: Some(Pose::new([0.0; 3], [rot.w, rot.i, rot.j, rot.k])),
            // Lateral limits wider than any 1.5 m deep view: they cut nothing, but with every
            // axis limited the crop and the voxel grid share one pass.
            passthrough: Passthrough { x: Some([0.0, 1.5]), y: Some([-2.0, 2.0]), z: Some([-2.0, 2.0]) },
            ground: GroundConfig { max_tilt_deg: 50.0, ..GroundConfig::default() },
            search: SearchConfig { seed: SeedPoint::OpticalAxisOnPlane, ..SearchConfig::default() },
            ..Self::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_match_the_pcl_reference() {
        let c = PerceptionConfig::default();
        c.validate().unwrap();
        assert_eq!(c.voxel_leaf, 0.01);
        assert_eq!(c.passthrough.x, Some([0.2, 0.9]));
        assert_eq!(c.ground.distance_threshold, 0.015);
        assert_eq!(c.cluster.min_points, 50);
        assert_eq!(c.key_points.len(), 5);
        PerceptionConfig::sensor_frame().validate().unwrap();
    }

    #[test]
    fn bad_values_are_typed_errors() {
        let c = PerceptionConfig { voxel_leaf: f64::NAN, ..PerceptionConfig::default() };
        assert!(matches!(c.validate(), Err(ConfigError::OutOfRange { field: "voxel_leaf", .. })));
        let mut c = PerceptionConfig::default();
        c.passthrough.y = Some([0.5, -0.5]);
        assert!(matches!(c.validate(), Err(ConfigError::BadLimits { axis: 'y', .. })));
        let mut c = PerceptionConfig::default();
        c.key_points.push(KeyPointSpec::new(6, "odd", 1.5, 0.0, 0.0));
        assert!(matches!(c.validate(), Err(ConfigError::BadKeyPoint { .. })));
        let mut c = PerceptionConfig::default();
        c.search.radius_step = 1e-9;
        assert!(c.validate().is_err());
        let mut c = PerceptionConfig::default();
        c.cluster.min_points = 10;
        c.cluster.max_points = 5;
        assert!(matches!(c.validate(), Err(ConfigError::ClusterSizes { .. })));
    }
}

#[cfg(test)]
mod file_tests {
    use super::*;

    fn same(a: &PerceptionConfig, b: &PerceptionConfig) {
        let (mut a, mut b) = (a.clone(), b.clone());
        let (pa, pb) = (a.camera_pose.take(), b.camera_pose.take());
        assert_eq!(a, b);
        match (pa, pb) {
            (None, None) => {}
            (Some(p), Some(q)) => {
                let dot: f64 = p.rotation.iter().zip(q.rotation.iter()).map(|(x, y)| x * y).sum();
                assert!((dot.abs() - 1.0).abs() < 1e-9 && p.translation == q.translation, "{p:?} vs {q:?}");
            }
            other => panic!("camera poses differ: {other:?}"),
        }
    }

    #[test]
    fn shipped_config_files_are_the_documented_defaults() {
        let file: PerceptionConfig = toml::from_str(include_str!("../../config/perception.toml")).unwrap();
        same(&file, &PerceptionConfig::default());
        let file: PerceptionConfig = toml::from_str(include_str!("../../config/perception-sensor-frame.toml")).unwrap();
        same(&file, &PerceptionConfig::sensor_frame());
        // An empty file is the defaults; unknown keys are errors, not silently ignored.
        let empty: PerceptionConfig = toml::from_str("").unwrap();
        same(&empty, &PerceptionConfig::default());
        assert!(toml::from_str::<PerceptionConfig>("voxel_lef = 0.02").is_err());
    }

    #[test]
    fn load_or_default_reads_the_file_given_and_the_defaults_without_one() {
        same(&PerceptionConfig::load_or_default(None).unwrap(), &PerceptionConfig::default());
        let shipped = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/perception-sensor-frame.toml");
        same(&PerceptionConfig::load_or_default(Some(&shipped)).unwrap(), &PerceptionConfig::sensor_frame());
        let missing = std::path::Path::new("no/such/perception.toml");
        assert!(matches!(PerceptionConfig::load_or_default(Some(missing)), Err(ConfigError::Read { .. })));
    }
}
