//! One perception frame as it travels: the obstacle found (ground plane, search, boxes, key
//! points), or why there is none, and the per-stage point counts and times. Every position is
//! in the robot frame, base_footprint (REP-103: origin on the floor under the body centre, x
//! forward, y left, z up), in m.

use legi_core::{KeyPoint, Pose};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// A plane `normal · p + offset = 0` in base_footprint, with `normal` a unit vector pointing
/// up (positive z component), so `normal · p + offset` is a point's height above it, m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Plane {
    /// Unit normal, pointing up.
    pub normal: [f64; 3],
    /// m.
    pub offset: f64,
}

/// The ground plane found in a frame (RANSAC over the voxel centroids, then a least-squares
/// refit on the inliers).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct GroundPlane {
    /// The fitted plane, base_footprint.
    pub plane: Plane,
    /// Voxels within the RANSAC distance of the plane.
    pub inliers: usize,
    /// RANSAC iterations run.
    pub iterations: u32,
    /// Normal's angle to the robot's z axis, degrees.
    pub tilt_deg: f64,
}

/// How the widening radius search from a point ahead of the robot went.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SearchInfo {
    /// Start point in the robot frame, m.
    pub seed: [f64; 3],
    /// Radius at which an obstacle was hit, m.
    pub radius: f64,
    /// Distance from the seed to the nearest obstacle point, m.
    pub nearest_distance: f64,
    /// Radius queries made before one hit.
    pub queries: u32,
}

/// Axis-aligned box in the robot frame, m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Aabb {
    /// Smallest x, y, z, m.
    pub min: [f64; 3],
    /// Largest x, y, z, m.
    pub max: [f64; 3],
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

/// The obstacle a leg should touch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Detection {
    /// The ground plane the obstacle stands on.
    pub ground: GroundPlane,
    /// Index of the chosen cluster among the frame's clusters (the agent's own report lists
    /// them; the wire carries only the chosen one).
    pub cluster: usize,
    /// Voxels in the chosen cluster.
    pub cluster_points: usize,
    /// How the obstacle was found.
    pub search: SearchInfo,
    /// Raw cluster box (PCL's getMinMax3D), robot frame.
    pub aabb: Aabb,
    /// The obstacle box, extended down to the ground plane and yawed to the footprint.
    pub obstacle_box: OrientedBox,
    /// Axis-aligned box of `obstacle_box` in the robot frame.
    pub grounded_aabb: Aabb,
    /// The named contact points on `obstacle_box` (the paper's 1-5 by default), base_footprint.
    pub key_points: Vec<KeyPoint>,
}

/// Why there is nothing for a leg to manipulate in this frame. On the wire: an object whose
/// `reason` names the case, with the case's fields beside it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema, thiserror::Error)]
#[serde(tag = "reason", rename_all = "snake_case")]
pub enum NoTarget {
    /// The camera pose has NaN/inf or a zero quaternion.
    #[error("the camera pose is not a valid transform")]
    InvalidCameraPose,
    /// No valid point at all (empty cloud, or every point NaN, inf or (0, 0, 0)).
    #[error("the cloud has no valid points")]
    NoValidPoints,
    /// Valid points, but none inside the front legs' workspace.
    #[error("nothing in the workspace ({valid} valid points, none inside the passthrough box)")]
    NothingInWorkspace {
        /// Valid points in the frame.
        valid: usize,
    },
    /// No near-horizontal plane with enough inliers.
    #[error("no ground plane within the allowed tilt among {voxels} voxels")]
    NoPlane {
        /// Voxels the plane was searched among.
        voxels: usize,
    },
    /// The ground is clear: nothing stands on it (or only noise below the minimum cluster size).
    #[error("no obstacle on the ground")]
    NoObstacle,
    /// Every cluster is low enough to step over.
    #[error("only steppable clutter: {clusters} clusters, the tallest {tallest:.3} m")]
    OnlySteppableClutter {
        /// Clusters found, all steppable.
        clusters: usize,
        /// Height of the tallest above the ground plane, m.
        tallest: f64,
    },
    /// Obstacles exist but none is within the search's maximum radius of the seed.
    #[error("no obstacle within {max_radius} m of the search seed")]
    OutOfReach {
        /// The search's largest radius, m.
        max_radius: f64,
    },
    /// The closest obstacle is too large (or has too many points) to move with a leg.
    #[error("the closest obstacle is too large to move: {extents:?} m, {points} points")]
    ObstacleTooLarge {
        /// `[depth, width, height]` of its box, m.
        extents: [f64; 3],
        /// Voxels in its cluster.
        points: usize,
        /// Its box, robot frame.
        obstacle_box: OrientedBox,
    },
}

/// Point counts after each stage of the pipeline.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct StageCounts {
    /// Points in the camera's cloud.
    pub input: usize,
    /// NaN, inf, exactly (0, 0, 0), or beyond 1 km.
    pub invalid: usize,
    /// Valid points inside the passthrough box.
    pub in_workspace: usize,
    /// Voxel centroids after the voxel grid.
    pub voxels: usize,
    /// Voxels on the ground plane.
    pub plane_inliers: usize,
    /// Voxels off the ground plane (what clustering sees).
    pub non_plane: usize,
    /// Clusters of at least `min_points`.
    pub clusters: usize,
}

/// Time per stage, µs, from the agent's clock (all zero on a manual clock).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct StageTimes {
    /// Drop invalid points, transform to the robot frame and crop, in one pass. When every
    /// passthrough axis is limited this pass also accumulates the voxels (no cropped copy).
    pub transform_crop: f64,
    /// Voxel centroids (fused case: only writing them out; else the whole voxel grid).
    pub voxel_grid: f64,
    /// RANSAC and the refit.
    pub ground_plane: f64,
    /// Splitting the voxels into ground and the rest.
    pub extract_nonplane: f64,
    /// Euclidean clustering.
    pub euclidean_cluster: f64,
    /// The widening search for the closest obstacle.
    pub radius_search: f64,
    /// The raw and grounded boxes.
    pub boxes: f64,
    /// The key points on the box.
    pub key_points: f64,
    /// The whole frame.
    pub total: f64,
}
