//! What the planner is told about the obstacle. Its own type, so that legipulation does not
//! depend on the perception crate: an adapter fills it from a detection.

use legi_core::KeyPoint;
use nalgebra::{Rotation3, Vector3};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::error::PlanError;

/// An obstacle as a box on the floor, in base_footprint (origin on the floor under the body
/// centre, REP-103 axes).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ObstacleTarget {
    /// Box centre, m.
    pub centre: [f64; 3],
    /// (depth along its x, width along its y, height along z), m.
    pub extents: [f64; 3],
    /// Rotation of the box about z, rad (0: faces square to the robot).
    #[serde(default)]
    pub yaw: f64,
    /// Key points; if empty, the standard five are derived from the box.
    #[serde(default)]
    pub key_points: Vec<KeyPoint>,
}

/// Perception's key points as fractions (depth from the front face, width from the right
/// face to the left face, height from the bottom).
pub const STANDARD_KEY_POINTS: [(u32, &str, [f64; 3]); 5] = [
    (1, "front top centre", [0.0, 0.5, 1.0]),
    (2, "front centre", [0.0, 0.5, 0.5]),
    (3, "right centre", [0.5, 0.0, 0.5]),
    (4, "left centre", [0.5, 1.0, 0.5]),
    (5, "left back centre", [1.0, 1.0, 0.5]),
];

impl ObstacleTarget {
    /// A box with the standard five key points.
    pub fn from_box(centre: [f64; 3], extents: [f64; 3], yaw: f64) -> Self {
        let mut t = Self { centre, extents, yaw, key_points: Vec::new() };
        t.key_points = STANDARD_KEY_POINTS
            .iter()
            .map(|(n, name, f)| KeyPoint { number: *n, name: (*name).to_string(), position: t.box_point(*f) })
            .collect();
        t
    }

    /// The paper's Object 2 (and 3): 300 x 224 x 115 mm, near face at x = 0.36 m, centred
    /// at y = -0.03 m (Table 1; the synthetic box frame's ground truth).
    pub fn paper_box() -> Self {
        Self::from_box([0.36 + 0.15, -0.03, 0.0575], [0.300, 0.224, 0.115], 0.0)
    }

    /// The paper's Object 1: a cylinder 66.2 mm across and 115.2 mm tall, near side at
    /// x = 0.36 m, y = -0.03 m, as its bounding box.
    pub fn paper_cylinder() -> Self {
        Self::from_box([0.36 + 0.0331, -0.03, 0.0576], [0.0662, 0.0662, 0.1152], 0.0)
    }

    /// A point of the box from fractions (depth from the front face, width from the right
    /// face, height from the bottom), base_footprint.
    pub fn box_point(&self, f: [f64; 3]) -> [f64; 3] {
        let local = Vector3::new(
            (f[0] - 0.5) * self.extents[0],
            (f[1] - 0.5) * self.extents[1],
            (f[2] - 0.5) * self.extents[2],
        );
        let p = Vector3::from(self.centre) + self.rotation() * local;
        [p.x, p.y, p.z]
    }

    /// Rotation of the box frame in base_footprint.
    pub fn rotation(&self) -> Rotation3<f64> {
        Rotation3::from_axis_angle(&Vector3::z_axis(), self.yaw)
    }

    /// Key point `number`, if the target has it.
    pub fn key_point(&self, number: u32) -> Option<&KeyPoint> {
        self.key_points.iter().find(|k| k.number == number)
    }

    /// Rejects a target with a non-finite number or an extent that is not > 0.
    pub fn validate(&self) -> Result<(), PlanError> {
        let finite =
            self.centre.iter().chain(self.extents.iter()).chain(std::iter::once(&self.yaw)).all(|v| v.is_finite())
                && self.key_points.iter().all(|k| k.position.iter().all(|v| v.is_finite()));
        if !finite {
            return Err(PlanError::BadTarget("a number is not finite".into()));
        }
        if self.extents.iter().any(|e| *e <= 0.0) {
            return Err(PlanError::BadTarget(format!("extents must be > 0, got {:?}", self.extents)));
        }
        Ok(())
    }

    /// Fill in the standard key points if the target came without any.
    pub fn with_standard_key_points(mut self) -> Self {
        if self.key_points.is_empty() {
            let t = Self::from_box(self.centre, self.extents, self.yaw);
            self.key_points = t.key_points;
        }
        self
    }
}
