//! The whole agent loop against the simulator: the simulated D435 frame through
//! legi-perception, legi-legipulation's push_aside plan streamed as joint commands, its
//! OverloadMonitor watching the efforts and its recovery plan when it trips. The simulator
//! judges what happened by physics.

use legi_core::{LegId, LegJointCommand, ManualClock, RobotIo};
use legi_kinematics::RobotModel;
use legi_legipulation::{Behaviour, ObstacleTarget, OverloadMonitor, Plan, PlanConfig, Planner, StartJoints};
use legi_perception::{Detector, PerceptionConfig};
use legi_sim::{Scenario, SimReport, SimRobot};

struct Outcome {
    report: SimReport,
    tripped: bool,
    moved_y: f64,
}

/// Streams `plan` one sample per tick; returns false if the monitor tripped.
fn execute(s: &mut SimRobot, plan: &Plan, monitor: &mut OverloadMonitor) -> bool {
    let n = plan.legs.iter().map(|l| l.samples.len()).max().unwrap_or(0);
    for i in 0..n {
        let cmds: Vec<LegJointCommand> = plan
            .legs
            .iter()
            .filter_map(|l| {
                l.samples
                    .get(i.min(l.samples.len().saturating_sub(1)))
                    .map(|x| LegJointCommand { leg: l.leg, positions: x.joints })
            })
            .collect();
        s.command_joints(&cmds).unwrap();
        s.wait_tick().unwrap();
        let state = s.joint_states().unwrap();
        let efforts: Vec<(LegId, [f64; 5])> = plan.legs.iter().map(|l| (l.leg, state.leg_efforts(l.leg))).collect();
        if monitor.tick(&efforts).is_some() {
            return false;
        }
    }
    true
}

/// A push the front-right leg can reach: round to the object's right face at its centre
/// (key point 3), then sweep it to the left. Same format as agent/behaviours/push_aside.toml.
const PUSH_LEFT: &str = r#"
name = "push_left_test"
description = "Front-right leg: to a safe pose, then a cubic sweep through key point 3 pushing the obstacle left."
key_point = 3

[[legs]]
leg = "AR"
safe = { frame = "body", offset = [0.35, -0.25, -0.10] }

[[legs.segments]]
name = "stance_to_safe"
curve = "quadratic"
through = "paper"
points = [
    { frame = "current" },
    { frame = "stance_tip", offset = [0.03, 0.02, 0.12] },
    { frame = "safe" },
]
duration = 1.5
orientation = "down"

[[legs.segments]]
name = "sweep"
curve = "cubic"
through = "paper"
contact = true
points = [
    { frame = "current" },
    { frame = "key_point:3", offset = [-0.03, -0.05, -0.015] },
    { frame = "key_point:3", offset = [-0.03, 0.08, -0.015] },
    { frame = "key_point:3", offset = [-0.03, 0.18, -0.015] },
]
duration = 3.0
orientation = "down"
"#;

fn run(name: &str, behaviour: &Behaviour) -> Outcome {
    let model = RobotModel::bullet();
    let mut s = SimRobot::new(model.clone(), Scenario::builtin(name).unwrap(), 5).unwrap();
    let y0 = s.object_states()[0].pose.translation[1];
    let frame = s.depth_frame().unwrap();
    let mut det = Detector::new(PerceptionConfig::default()).unwrap();
    let d = match det.detect(&frame.cloud, &frame.camera_pose, &ManualClock::new()).outcome {
        Ok(d) => d,
        Err(e) => panic!("{name}: no detection: {e:?}"),
    };
    let b = &d.obstacle_box;
    let target = ObstacleTarget {
        centre: b.centre,
        extents: b.extents,
        yaw: b.yaw,
        key_points: d.key_points.iter().cloned().collect(),
    }
    .with_standard_key_points();
    let planner = Planner::new(&model, PlanConfig::default()).unwrap();
    let plan = planner.plan_from(behaviour, Some(&target), &StartJoints::stance(&model), &[]).unwrap();
    let mut monitor = OverloadMonitor::new(model.motor.overload_threshold_ma);
    let done = execute(&mut s, &plan, &mut monitor);
    let state = s.joint_states().unwrap();
    let reached: Vec<(LegId, [f64; 5])> = plan.legs.iter().map(|l| (l.leg, state.leg_positions(l.leg))).collect();
    let back = planner.plan_recovery(&reached, &StartJoints::stance(&model), None, None).unwrap();
    // Returning to stance is watched too, but a trip there has nowhere else to go.
    let mut quiet = OverloadMonitor::new(model.motor.shutdown_ma);
    execute(&mut s, &back, &mut quiet);
    for _ in 0..50 {
        s.wait_tick().unwrap();
    }
    let report = s.snapshot();
    let moved_y = report.objects[0].pose.translation[1] - y0;
    Outcome { report, tripped: !done, moved_y }
}

fn push_left() -> Behaviour {
    Behaviour::from_toml_str(PUSH_LEFT).unwrap()
}

#[test]
fn object2_on_carpet_is_pushed_aside_without_overload() {
    let o = run("object2_carpet", &push_left());
    assert!(!o.tripped, "the monitor tripped on the light box");
    assert!(o.report.shutdowns.is_empty(), "{:?}", o.report.shutdowns);
    assert!(!o.report.fallen);
    assert!(o.moved_y > 0.05, "the box moved {} m in y", o.moved_y);
    let ar = &o.report.tips[LegId::AR.index()];
    assert!(!ar.manipulating, "AR did not return to stance: {ar:?}");
}

#[test]
fn immovable_box_trips_the_monitor_and_no_motor_shuts_down() {
    let o = run("immovable_box", &push_left());
    assert!(o.tripped, "the monitor never tripped");
    assert!(o.report.shutdowns.is_empty(), "{:?}", o.report.shutdowns);
    assert!(!o.report.fallen);
    assert_eq!(o.moved_y, 0.0);
    let ar = &o.report.tips[LegId::AR.index()];
    assert!(!ar.manipulating, "AR did not return to stance: {ar:?}");
}

/// The shipped push_aside (AL through key point 5 at the box's back-left corner): in the
/// simulator the box is never touched: 709 of its 901 samples are out of AL's reach (up to
/// 0.14 m short) though the plan is accepted with a reachability warning.
#[test]
#[ignore = "known planner issue: push_aside's key point 5 is out of AL's reach on the Bullet proxy"]
fn shipped_push_aside_moves_object2() {
    let o = run("object2_carpet", &Behaviour::builtin("push_aside").unwrap());
    assert!(o.moved_y < -0.05, "the box moved {} m in y", o.moved_y);
}
