//! Following plans in the simulator (legi-sim, rapier): a light box is pushed and the plan
//! completes; an immovable one trips the overload monitor before any motor shuts down and
//! the leg returns to stance.

use legi_core::LegId;
use legi_kinematics::RobotModel;
use legi_legipulation::*;
use legi_sim::{Scenario, SimRobot};

fn run(scenario: &str, behaviour: &Behaviour) -> (ExecutionReport, SimRobot) {
    run_on(scenario, behaviour, &ObstacleTarget::paper_box())
}

fn run_on(scenario: &str, behaviour: &Behaviour, target: &ObstacleTarget) -> (ExecutionReport, SimRobot) {
    let model = RobotModel::bullet();
    let mut robot = SimRobot::new(model.clone(), Scenario::builtin(scenario).unwrap(), 7).unwrap();
    let planner = Planner::new(&model, PlanConfig::default()).unwrap();
    let plan = planner.plan(behaviour, Some(target)).unwrap();
    assert!(plan.accepted);
    let mut monitor = OverloadMonitor::new(model.motor.overload_threshold_ma);
    let report = execute(&plan, &planner, &mut robot, &mut monitor, None).unwrap();
    (report, robot)
}

#[test]
fn immovable_box_trips_the_monitor_and_the_leg_returns_to_stance() {
    let (report, robot) = run("immovable_box", &Behaviour::builtin("push_aside_near").unwrap());
    println!(
        "immovable: completed {} after {} ticks, overload {:?}, recovery ticks {}",
        report.completed, report.ticks, report.overload, report.recovery_ticks
    );
    let o = report.overload.expect("the push on an immovable box overloads a joint");
    assert_eq!(o.leg, LegId::AL);
    assert!(o.effort_ma.abs() > 3200.0);
    assert!(!robot.any_shutdown(), "stopped before the 3500 mA protective shutdown");
    let model = RobotModel::bullet();
    let q = report.final_joints[0].1;
    let tip = model.leg(LegId::AL).fk(&q).translation.vector;
    assert!((tip - model.leg(LegId::AL).stance_tip).norm() < 0.01, "back at stance: {tip:?}");
}

#[test]
fn a_light_box_is_pushed_aside_and_the_plan_completes() {
    let (report, robot) = run("object2_carpet", &Behaviour::builtin("push_aside_near").unwrap());
    let y = robot.object_states()[0].pose.translation[1];
    println!(
        "object 2: completed {} after {} ticks, box centre y {y:.3} m (was -0.030)",
        report.completed, report.ticks
    );
    assert!(report.completed && report.overload.is_none());
    assert!(!robot.any_shutdown());
    assert!(y < -0.03 - 0.02, "pushed to the right (-y): {y}");
}

#[test]
fn the_papers_key_point_5_sweep_stops_short_of_the_box_on_this_robot() {
    // Documented limitation: with the Bullet proxy the clamped tip never meets the box.
    let (report, robot) = run("object2_carpet", &Behaviour::builtin("push_aside").unwrap());
    let y = robot.object_states()[0].pose.translation[1];
    println!("push_aside (key point 5): completed {}, box centre y {y:.3} m", report.completed);
    assert!(report.completed);
    assert!((y + 0.03).abs() < 0.01, "{y}");
}

#[test]
fn object_1_is_pushed_aside_with_the_tarsus_free() {
    let (report, robot) =
        run_on("object1_carpet", &Behaviour::builtin("push_aside_free").unwrap(), &ObstacleTarget::paper_cylinder());
    let c = robot.object_states()[0].pose.translation;
    println!("object 1 (push_aside_free): completed {} after {} ticks, cylinder centre ({:.3}, {:.3}, {:.4}) (was 0.393, -0.030, 0.0576)", report.completed, report.ticks, c[0], c[1], c[2]);
    assert!(report.completed && report.overload.is_none());
    assert!(!robot.any_shutdown());
    assert!(c[1] < -0.03 - 0.015, "pushed to the right (-y): {c:?}");
    // Still standing: its centre has not dropped (a fallen 66 x 115 mm cylinder's would).
    assert!((c[2] - 0.0576).abs() < 0.005, "{c:?}");
}

/// Wherever a push is stopped (abort, E-Stop released, lease lost, overload), the return to
/// stance planned from the joints the simulated leg reached must end at stance: the planner
/// once ended such a plan 9 cm short near the straight-knee singularity.
#[test]
fn recovery_from_anywhere_on_the_push_ends_at_stance() {
    use legi_core::{LegJointCommand, RobotIo};
    let model = RobotModel::bullet();
    let planner = Planner::new(&model, PlanConfig::default()).unwrap();
    let plan =
        planner.plan(&Behaviour::builtin("push_aside_near").unwrap(), Some(&ObstacleTarget::paper_box())).unwrap();
    let leg = &plan.legs[0];
    let l = model.leg(leg.leg);
    let stance = l.fk(&l.stance_joints()).translation.vector;
    let mut robot = SimRobot::new(model.clone(), Scenario::builtin("object2_carpet").unwrap(), 1).unwrap();
    for _ in 0..50 {
        robot.wait_tick().unwrap();
    }
    let mut worst = (0usize, 0.0f64);
    for k in 1..leg.samples.len() {
        robot.command_joints(&[LegJointCommand { leg: leg.leg, positions: leg.samples[k].joints }]).unwrap();
        robot.wait_tick().unwrap();
        if k % 10 != 0 {
            continue;
        }
        let s = robot.joint_states().unwrap();
        let mut start = StartJoints::stance(&model);
        for id in LegId::ALL {
            start.set(id, s.leg_positions(id));
        }
        let rec =
            planner.plan_recovery(&[(leg.leg, s.leg_positions(leg.leg))], &start, None, plan.target.as_ref()).unwrap();
        let end = rec.legs[0].samples.last().unwrap().joints;
        let err = (l.fk(&end).translation.vector - stance).norm();
        if err > worst.1 {
            worst = (k, err);
        }
    }
    assert!(worst.1 < 1e-3, "the return planned from tick {} ends {:.4} m from stance", worst.0, worst.1);
}
