//! Joins the cores: perception's detection becomes the planner's target, a plan becomes the
//! joint trajectory the executor follows.

use super::executor::JointTrajectory;
use legi_legipulation::{ObstacleTarget, Plan};
use legi_perception::Detection;

/// The obstacle box and key points of a detection, both in base_footprint.
pub fn target_from_detection(d: &Detection) -> ObstacleTarget {
    ObstacleTarget {
        centre: d.obstacle_box.centre,
        extents: d.obstacle_box.extents,
        yaw: d.obstacle_box.yaw,
        key_points: d.key_points.clone(),
    }
    .with_standard_key_points()
}

/// The plan's samples as the executor's rows (see [`JointTrajectory::from_plan`]).
pub fn trajectory_from_plan(plan: &Plan) -> JointTrajectory {
    JointTrajectory::from_plan(plan)
}
