//! legi-perception: the paper's Obstacle Identification (Section 2.1, Figures 3-4) as a pure
//! library. One depth frame and the camera pose in the robot frame (base_footprint, REP-103)
//! go in; the closest movable obstacle, its boxes and key contact points come out, or a typed
//! reason why there is nothing to manipulate.
//!
//! ```text
//! transform + crop -> voxel grid -> constrained RANSAC ground -> Euclidean clusters
//!   -> widening radius search from a point straight ahead -> AABB / grounded OBB -> key points
//! ```
//!
//! No I/O, clock or globals: time is injected ([`legi_core::Clock`]); file readers in
//! [`formats`] parse bytes.

#![warn(missing_docs)]
// `!(x > 0.0)` is how this crate says "not a positive number, NaN included".
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod bbox;
pub mod cluster;
pub mod config;
pub mod detector;
pub mod formats;
pub mod grid;
pub mod ground;
mod simd;
pub mod voxel;

pub use bbox::{Aabb, OrientedBox};
pub use config::{
    ClusterConfig, ConfigError, GroundConfig, KeyPointSpec, ObstacleConfig, Passthrough, PerceptionConfig,
    SearchConfig, SeedPoint,
};
pub use detector::{
    ClusterSummary, Detection, Detector, FrameReport, GroundPlane, NoTarget, SearchInfo, StageCounts, StageTimes,
};
pub use formats::{parse_cloud, read_path, CloudFile, FormatError, NoCameraPose};
pub use ground::Plane;
