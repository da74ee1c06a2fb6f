//! The shapes of what a detection and a plan carry on the wire.
//!
//! These mirror the perception and planning crates' own types field for field, with the same
//! serde representation, so the JSON a client reads is what it was when the messages embedded
//! the domain types. They live here, and not as re-exports, so that the protocol (and so the
//! operator CLI and any client built on it) does not depend on perception or the planner and
//! their geometry libraries; and so that a change in a domain type cannot change the protocol
//! without someone changing this module and its schema on purpose. The agent converts
//! (`legi_agent::wire`); a test there checks the JSON of real detections and plans is
//! unchanged.
//!
//! Frames follow REP-103 (x forward, y left, z up): `base_footprint` has its origin on the
//! floor under the body centre, `base_link` is the body. Lengths are m, angles rad unless a
//! field says degrees, times s, efforts mA.

pub mod detection;
pub mod plan;

pub use detection::{Aabb, Detection, GroundPlane, NoTarget, OrientedBox, Plane, SearchInfo, StageCounts, StageTimes};
pub use plan::{
    Check, CheckStatus, DesiredPoint, EffortPrediction, GaitStep, Join, KeyPointUsed, LegEffort, LegPlan,
    ObstacleTarget, OrientationSpec, Plan, Posing, Sample, SegmentPlan, SupportTrack, ThroughMethod,
};

#[cfg(test)]
mod tests {
    //! The JSON these types make, written out: what a client in another language reads. (The
    //! agent's tests check that it equals what the domain types serialise to.)

    use super::*;
    use crate::DetectionResult;
    use legi_core::Pose;
    use serde_json::json;

    #[test]
    fn why_nothing_was_found_reads_as_a_tagged_object() {
        let r = DetectionResult::NothingToManipulate { reason: NoTarget::NoObstacle };
        assert_eq!(
            serde_json::to_value(&r).unwrap(),
            json!({"status": "nothing_to_manipulate", "reason": {"reason": "no_obstacle"}})
        );
        let b = OrientedBox { centre: [0.8, 0.0, 0.3], extents: [0.9, 1.2, 0.6], yaw: 0.0, pose: Pose::IDENTITY };
        let big = NoTarget::ObstacleTooLarge { extents: b.extents, points: 9000, obstacle_box: b };
        assert_eq!(
            serde_json::to_value(&big).unwrap(),
            json!({
                "reason": "obstacle_too_large",
                "extents": [0.9, 1.2, 0.6],
                "points": 9000,
                "obstacle_box": {
                    "centre": [0.8, 0.0, 0.3],
                    "extents": [0.9, 1.2, 0.6],
                    "yaw": 0.0,
                    "pose": {"translation": [0.0, 0.0, 0.0], "rotation": [1.0, 0.0, 0.0, 0.0]}
                }
            })
        );
        assert_eq!(big.to_string(), "the closest obstacle is too large to move: [0.9, 1.2, 0.6] m, 9000 points");
    }

    #[test]
    fn plan_enums_are_snake_case_strings() {
        assert_eq!(serde_json::to_value(ThroughMethod::None).unwrap(), json!("none"));
        assert_eq!(serde_json::to_value(ThroughMethod::Paper).unwrap(), json!("paper"));
        assert_eq!(serde_json::to_value(Join::Velocity).unwrap(), json!("velocity"));
        assert_eq!(serde_json::to_value(OrientationSpec::Free).unwrap(), json!("free"));
        assert_eq!(serde_json::to_value(CheckStatus::Warn).unwrap(), json!("warn"));
    }

    #[test]
    fn a_target_may_leave_out_its_yaw_and_key_points() {
        let t: ObstacleTarget =
            serde_json::from_value(json!({"centre": [0.5, 0.0, 0.05], "extents": [0.3, 0.2, 0.1]})).unwrap();
        assert_eq!(t.yaw, 0.0);
        assert!(t.key_points.is_empty());
    }
}
