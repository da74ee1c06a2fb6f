//! From what perception and the planner compute to what the protocol carries
//! (`legi_protocol::wire`). The protocol owns its shapes so that operators and clients do not
//! build the perception and planning crates; the conversions live here, beside the agent that
//! has both sides, and not in the pure libraries, which know nothing of a wire.
//!
//! Every struct is taken apart field by field (no `..`), so a field added to a domain type
//! does not compile here until someone decides whether it goes on the wire, and changes the
//! wire type and its schema with it. The tests check that the JSON of real detections and
//! plans is exactly what the domain types serialise to.

use legi_legipulation as lp;
use legi_perception as pc;
use legi_protocol::wire;
use legi_protocol::{LegPeak, PlanSummary};

/// A detection as the `detections` topic carries it.
pub fn detection(d: &pc::Detection) -> wire::Detection {
    let pc::Detection { ground, cluster, cluster_points, search, aabb: raw, obstacle_box, grounded_aabb, key_points } =
        d;
    wire::Detection {
        ground: ground_plane(ground),
        cluster: *cluster,
        cluster_points: *cluster_points,
        search: search_info(search),
        aabb: aabb(raw),
        obstacle_box: oriented_box(obstacle_box),
        grounded_aabb: aabb(grounded_aabb),
        key_points: key_points.clone(),
    }
}

/// Why a frame has nothing to manipulate, as the `detections` topic carries it.
pub fn no_target(r: &pc::NoTarget) -> wire::NoTarget {
    match r {
        pc::NoTarget::InvalidCameraPose => wire::NoTarget::InvalidCameraPose,
        pc::NoTarget::NoValidPoints => wire::NoTarget::NoValidPoints,
        pc::NoTarget::NothingInWorkspace { valid } => wire::NoTarget::NothingInWorkspace { valid: *valid },
        pc::NoTarget::NoPlane { voxels } => wire::NoTarget::NoPlane { voxels: *voxels },
        pc::NoTarget::NoObstacle => wire::NoTarget::NoObstacle,
        pc::NoTarget::OnlySteppableClutter { clusters, tallest } => {
            wire::NoTarget::OnlySteppableClutter { clusters: *clusters, tallest: *tallest }
        }
        pc::NoTarget::OutOfReach { max_radius } => wire::NoTarget::OutOfReach { max_radius: *max_radius },
        pc::NoTarget::ObstacleTooLarge { extents, points, obstacle_box } => wire::NoTarget::ObstacleTooLarge {
            extents: *extents,
            points: *points,
            obstacle_box: oriented_box(obstacle_box),
        },
    }
}

/// Point counts after each perception stage.
pub fn stage_counts(c: &pc::StageCounts) -> wire::StageCounts {
    let pc::StageCounts { input, invalid, in_workspace, voxels, plane_inliers, non_plane, clusters } = *c;
    wire::StageCounts { input, invalid, in_workspace, voxels, plane_inliers, non_plane, clusters }
}

/// Time per perception stage, µs.
pub fn stage_times(t: &pc::StageTimes) -> wire::StageTimes {
    let pc::StageTimes {
        transform_crop,
        voxel_grid,
        ground_plane,
        extract_nonplane,
        euclidean_cluster,
        radius_search,
        boxes,
        key_points,
        total,
    } = *t;
    wire::StageTimes {
        transform_crop,
        voxel_grid,
        ground_plane,
        extract_nonplane,
        euclidean_cluster,
        radius_search,
        boxes,
        key_points,
        total,
    }
}

fn plane(p: &pc::Plane) -> wire::Plane {
    let pc::Plane { normal, offset } = *p;
    wire::Plane { normal, offset }
}

fn ground_plane(g: &pc::GroundPlane) -> wire::GroundPlane {
    let pc::GroundPlane { plane: p, inliers, iterations, tilt_deg } = g;
    wire::GroundPlane { plane: plane(p), inliers: *inliers, iterations: *iterations, tilt_deg: *tilt_deg }
}

fn search_info(s: &pc::SearchInfo) -> wire::SearchInfo {
    let pc::SearchInfo { seed, radius, nearest_distance, queries } = *s;
    wire::SearchInfo { seed, radius, nearest_distance, queries }
}

fn aabb(b: &pc::Aabb) -> wire::Aabb {
    let pc::Aabb { min, max } = *b;
    wire::Aabb { min, max }
}

fn oriented_box(b: &pc::OrientedBox) -> wire::OrientedBox {
    let pc::OrientedBox { centre, extents, yaw, pose } = *b;
    wire::OrientedBox { centre, extents, yaw, pose }
}

/// The whole checked plan, as the `plans` topic carries it.
pub fn plan(p: &lp::Plan) -> wire::Plan {
    let lp::Plan { behaviour, accepted, time_delta, duration, target, key_point, legs, checks, effort, posing } = p;
    wire::Plan {
        behaviour: behaviour.clone(),
        accepted: *accepted,
        time_delta: *time_delta,
        duration: *duration,
        target: target.as_ref().map(obstacle_target),
        key_point: key_point.as_ref().map(key_point_used),
        legs: legs.iter().map(leg_plan).collect(),
        checks: checks.iter().map(check).collect(),
        effort: effort_prediction(effort),
        posing: posing.as_ref().map(posing_wire),
    }
}

fn posing_wire(p: &lp::Posing) -> wire::Posing {
    let lp::Posing { pose, min_margin_m, body, support, steps } = p;
    wire::Posing {
        pose: *pose,
        min_margin_m: *min_margin_m,
        body: body.clone(),
        support: support
            .iter()
            .map(|t| {
                let lp::SupportTrack { leg, joints } = t;
                wire::SupportTrack { leg: *leg, joints: joints.clone() }
            })
            .collect(),
        steps: steps
            .iter()
            .map(|s| {
                let lp::stepping::GaitStep { leg, start_time, duration, from, to } = s;
                wire::GaitStep { leg: *leg, start_time: *start_time, duration: *duration, from: *from, to: *to }
            })
            .collect(),
    }
}

/// What an operator needs to decide on a plan: behaviour, legs, key point, duration,
/// predicted peak effort per leg and joint against the threshold, and the failed checks as
/// `name: detail`.
pub fn plan_summary(p: &lp::Plan) -> PlanSummary {
    PlanSummary {
        behaviour: p.behaviour.clone(),
        accepted: p.accepted,
        legs: p.legs.iter().map(|l| l.leg).collect(),
        key_point: p.key_point.as_ref().map(key_point_used),
        duration_s: p.duration,
        predicted_peak_effort_ma: p
            .effort
            .legs
            .iter()
            .map(|l| LegPeak { leg: l.leg, joints_ma: l.peak_effort_ma })
            .collect(),
        overload_threshold_ma: p.effort.threshold_ma,
        failed_checks: p.failed_checks().map(|c| format!("{}: {}", c.name, c.detail)).collect(),
    }
}

fn obstacle_target(t: &lp::ObstacleTarget) -> wire::ObstacleTarget {
    let lp::ObstacleTarget { centre, extents, yaw, key_points } = t;
    wire::ObstacleTarget { centre: *centre, extents: *extents, yaw: *yaw, key_points: key_points.clone() }
}

fn key_point_used(k: &lp::KeyPointUsed) -> wire::KeyPointUsed {
    let lp::KeyPointUsed { number, name, position_base_footprint, position_base_link } = k;
    wire::KeyPointUsed {
        number: *number,
        name: name.clone(),
        position_base_footprint: *position_base_footprint,
        position_base_link: *position_base_link,
    }
}

fn leg_plan(l: &lp::LegPlan) -> wire::LegPlan {
    let lp::LegPlan { leg, segments, samples, contact_time } = l;
    wire::LegPlan {
        leg: *leg,
        segments: segments.iter().map(segment_plan).collect(),
        samples: samples.iter().map(sample).collect(),
        contact_time: *contact_time,
    }
}

fn segment_plan(s: &lp::SegmentPlan) -> wire::SegmentPlan {
    let lp::SegmentPlan {
        name,
        order,
        through,
        join,
        orientation,
        contact,
        control_points,
        desired_points,
        start_time,
        duration,
        retimed,
    } = s;
    wire::SegmentPlan {
        name: name.clone(),
        order: *order,
        through: through_method(*through),
        join: join_of(*join),
        orientation: orientation_spec(*orientation),
        contact: *contact,
        control_points: control_points.clone(),
        desired_points: desired_points.iter().map(desired_point).collect(),
        start_time: *start_time,
        duration: *duration,
        retimed: *retimed,
    }
}

fn desired_point(d: &lp::DesiredPoint) -> wire::DesiredPoint {
    let lp::DesiredPoint { position, t, residual } = *d;
    wire::DesiredPoint { position, t, residual }
}

fn sample(s: &lp::Sample) -> wire::Sample {
    let lp::Sample { time, segment, tip, reached, joints, position_residual, orientation_residual, clamped } = *s;
    wire::Sample { time, segment, tip, reached, joints, position_residual, orientation_residual, clamped }
}

fn check(c: &lp::Check) -> wire::Check {
    let lp::Check { name, leg, status, failures, first_failure_time, detail } = c;
    wire::Check {
        name: name.clone(),
        leg: *leg,
        status: check_status(*status),
        failures: *failures,
        first_failure_time: *first_failure_time,
        detail: detail.clone(),
    }
}

fn check_status(s: lp::CheckStatus) -> wire::CheckStatus {
    match s {
        lp::CheckStatus::Pass => wire::CheckStatus::Pass,
        lp::CheckStatus::Warn => wire::CheckStatus::Warn,
        lp::CheckStatus::Fail => wire::CheckStatus::Fail,
    }
}

fn effort_prediction(e: &lp::EffortPrediction) -> wire::EffortPrediction {
    let lp::EffortPrediction { object_mass_kg, friction_mu, push_force_n, threshold_ma, legs } = e;
    wire::EffortPrediction {
        object_mass_kg: *object_mass_kg,
        friction_mu: *friction_mu,
        push_force_n: *push_force_n,
        threshold_ma: *threshold_ma,
        legs: legs.iter().map(leg_effort).collect(),
    }
}

fn leg_effort(l: &lp::LegEffort) -> wire::LegEffort {
    let lp::LegEffort { leg, peak_effort_ma, peak_time, over_threshold } = *l;
    wire::LegEffort { leg, peak_effort_ma, peak_time, over_threshold }
}

fn through_method(t: lp::ThroughMethod) -> wire::ThroughMethod {
    match t {
        lp::ThroughMethod::Paper => wire::ThroughMethod::Paper,
        lp::ThroughMethod::Exact => wire::ThroughMethod::Exact,
        lp::ThroughMethod::None => wire::ThroughMethod::None,
    }
}

fn join_of(j: lp::Join) -> wire::Join {
    match j {
        lp::Join::Position => wire::Join::Position,
        lp::Join::Velocity => wire::Join::Velocity,
    }
}

fn orientation_spec(o: lp::OrientationSpec) -> wire::OrientationSpec {
    match o {
        lp::OrientationSpec::Down => wire::OrientationSpec::Down,
        lp::OrientationSpec::Keep => wire::OrientationSpec::Keep,
        lp::OrientationSpec::Free => wire::OrientationSpec::Free,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use legi_core::{ManualClock, Pose, RobotIo};
    use legi_kinematics::RobotModel;
    use legi_legipulation::{Behaviour, ObstacleTarget, PlanConfig, Planner};
    use legi_perception::{Detector, PerceptionConfig};
    use legi_sim::{Scenario, SimRobot};
    use serde_json::{to_value, Value};

    /// The wire JSON must be the domain JSON exactly; on a mismatch, say where.
    fn assert_same_json(domain: &Value, wire: &Value, path: &str) {
        match (domain, wire) {
            (Value::Object(a), Value::Object(b)) => {
                let (ka, kb): (Vec<_>, Vec<_>) = (a.keys().collect(), b.keys().collect());
                assert_eq!(ka, kb, "fields differ at {path}");
                for (k, v) in a {
                    assert_same_json(v, &b[k], &format!("{path}.{k}"));
                }
            }
            (Value::Array(a), Value::Array(b)) => {
                assert_eq!(a.len(), b.len(), "lengths differ at {path}");
                for (i, (x, y)) in a.iter().zip(b).enumerate() {
                    assert_same_json(x, y, &format!("{path}[{i}]"));
                }
            }
            _ => assert_eq!(domain, wire, "values differ at {path}"),
        }
    }

    fn a_plan() -> lp::Plan {
        let model = RobotModel::bullet();
        let planner = Planner::new(&model, PlanConfig::default()).unwrap();
        let behaviour = Behaviour::builtin("push_aside_near").unwrap();
        planner.plan(&behaviour, Some(&ObstacleTarget::paper_box())).unwrap()
    }

    #[test]
    fn a_real_plan_has_the_same_json_on_the_wire() {
        let p = a_plan();
        // A plan with every part filled in, so nothing compares empty with empty.
        assert!(p.target.is_some() && p.key_point.is_some());
        assert!(!p.checks.is_empty() && !p.effort.legs.is_empty());
        let leg = &p.legs[0];
        assert!(!leg.segments.is_empty() && leg.samples.len() > 10);
        assert!(leg.segments.iter().any(|s| !s.desired_points.is_empty()));

        let (domain, wire) = (to_value(&p).unwrap(), to_value(plan(&p)).unwrap());
        assert_same_json(&domain, &wire, "plan");
        assert_eq!(domain, wire);
        // And what a client reads back is what was sent.
        let back: wire::Plan = serde_json::from_value(domain).unwrap();
        assert_eq!(back, plan(&p));
    }

    #[test]
    fn every_enum_value_of_a_plan_serialises_as_before() {
        for t in [lp::ThroughMethod::Paper, lp::ThroughMethod::Exact, lp::ThroughMethod::None] {
            assert_eq!(to_value(t).unwrap(), to_value(through_method(t)).unwrap());
        }
        for j in [lp::Join::Position, lp::Join::Velocity] {
            assert_eq!(to_value(j).unwrap(), to_value(join_of(j)).unwrap());
        }
        for o in [lp::OrientationSpec::Down, lp::OrientationSpec::Keep, lp::OrientationSpec::Free] {
            assert_eq!(to_value(o).unwrap(), to_value(orientation_spec(o)).unwrap());
        }
        for s in [lp::CheckStatus::Pass, lp::CheckStatus::Warn, lp::CheckStatus::Fail] {
            assert_eq!(to_value(s).unwrap(), to_value(check_status(s)).unwrap());
        }
    }

    #[test]
    fn a_target_without_yaw_or_key_points_still_reads() {
        // ObstacleTarget's yaw and key points may be left out, on the wire as in the domain.
        let json = serde_json::json!({"centre": [0.5, 0.0, 0.05], "extents": [0.3, 0.2, 0.1]});
        let domain: lp::ObstacleTarget = serde_json::from_value(json.clone()).unwrap();
        let on_wire: wire::ObstacleTarget = serde_json::from_value(json).unwrap();
        assert_eq!(obstacle_target(&domain), on_wire);
        assert_eq!(on_wire.yaw, 0.0);
        assert!(on_wire.key_points.is_empty());
    }

    #[test]
    fn the_summary_says_what_the_plan_says() {
        let p = a_plan();
        let s = plan_summary(&p);
        assert_eq!(s.behaviour, "push_aside_near");
        assert_eq!(s.accepted, p.accepted);
        assert_eq!(s.legs, p.legs.iter().map(|l| l.leg).collect::<Vec<_>>());
        assert_eq!(to_value(&s.key_point).unwrap(), to_value(&p.key_point).unwrap());
        assert_eq!(s.duration_s, p.duration);
        assert_eq!(s.overload_threshold_ma, p.effort.threshold_ma);
        let peak = p.effort.legs.iter().flat_map(|l| l.peak_effort_ma).fold(0.0, f64::max);
        assert!(peak > 0.0);
        assert_eq!(s.peak_ma(), peak);
        assert_eq!(s.failed_checks.len(), p.failed_checks().count());
    }

    #[test]
    fn failed_checks_read_name_then_detail() {
        let mut p = a_plan();
        p.checks.push(lp::Check {
            name: "floor".into(),
            leg: None,
            status: lp::CheckStatus::Fail,
            failures: 3,
            first_failure_time: Some(0.5),
            detail: "the tip goes 2 cm into the floor".into(),
        });
        let s = plan_summary(&p);
        assert_eq!(s.failed_checks.last().map(String::as_str), Some("floor: the tip goes 2 cm into the floor"));
    }

    #[test]
    fn a_real_detection_has_the_same_json_on_the_wire() {
        let mut sc = Scenario::builtin("object2_carpet").unwrap();
        // Half the D435's rows and columns: the box is still hundreds of voxels, 4x faster.
        sc.camera.decimation = 2;
        let mut robot = SimRobot::new(RobotModel::bullet(), sc, 1).unwrap();
        let frame = robot.depth_frame().unwrap();
        let mut detector = Detector::new(PerceptionConfig::default()).unwrap();
        let report = detector.detect(&frame.cloud, &frame.camera_pose, &ManualClock::new());
        let d = match &report.outcome {
            Ok(d) => d,
            Err(e) => panic!("the box of object2_carpet is not detected: {e}"),
        };
        assert_eq!(d.key_points.len(), 5);
        assert!(report.counts.clusters > 0 && report.counts.plane_inliers > 0);

        let (domain, wire) = (to_value(d).unwrap(), to_value(detection(d)).unwrap());
        assert_same_json(&domain, &wire, "detection");
        assert_eq!(domain, wire);
        let back: wire::Detection = serde_json::from_value(domain).unwrap();
        assert_eq!(back, detection(d));

        assert_eq!(to_value(report.counts).unwrap(), to_value(stage_counts(&report.counts)).unwrap());
        assert_eq!(to_value(report.times_us).unwrap(), to_value(stage_times(&report.times_us)).unwrap());
    }

    #[test]
    fn stage_times_keep_every_field_and_value() {
        // The manual clock above gives all zeros; these are distinct, so a swap shows.
        let t = pc::StageTimes {
            transform_crop: 1.0,
            voxel_grid: 2.0,
            ground_plane: 3.0,
            extract_nonplane: 4.0,
            euclidean_cluster: 5.0,
            radius_search: 6.0,
            boxes: 7.0,
            key_points: 8.0,
            total: 36.0,
        };
        assert_eq!(to_value(t).unwrap(), to_value(stage_times(&t)).unwrap());
        let c = pc::StageCounts {
            input: 1,
            invalid: 2,
            in_workspace: 3,
            voxels: 4,
            plane_inliers: 5,
            non_plane: 6,
            clusters: 7,
        };
        assert_eq!(to_value(c).unwrap(), to_value(stage_counts(&c)).unwrap());
    }

    #[test]
    fn every_no_target_case_has_the_same_json_and_text() {
        let obstacle_box = pc::OrientedBox {
            centre: [0.8, 0.1, 0.3],
            extents: [0.9, 1.2, 0.6],
            yaw: 0.2,
            pose: Pose::new([0.8, 0.1, 0.3], [0.995, 0.0, 0.0, 0.0998]),
        };
        let cases = [
            pc::NoTarget::InvalidCameraPose,
            pc::NoTarget::NoValidPoints,
            pc::NoTarget::NothingInWorkspace { valid: 1234 },
            pc::NoTarget::NoPlane { voxels: 56 },
            pc::NoTarget::NoObstacle,
            pc::NoTarget::OnlySteppableClutter { clusters: 3, tallest: 0.021 },
            pc::NoTarget::OutOfReach { max_radius: 0.4 },
            pc::NoTarget::ObstacleTooLarge { extents: [0.9, 1.2, 0.6], points: 9000, obstacle_box },
        ];
        for r in &cases {
            let w = no_target(r);
            assert_eq!(to_value(r).unwrap(), to_value(&w).unwrap(), "{r:?}");
            // The operator CLI prints the reason's text: it must not change either.
            assert_eq!(r.to_string(), w.to_string(), "{r:?}");
            let back: wire::NoTarget = serde_json::from_value(to_value(r).unwrap()).unwrap();
            assert_eq!(back, w);
        }
        let too_large = to_value(no_target(&cases[7])).unwrap();
        assert_eq!(too_large["reason"], "obstacle_too_large");
        assert_eq!(too_large["obstacle_box"]["extents"], serde_json::json!([0.9, 1.2, 0.6]));
    }
}
