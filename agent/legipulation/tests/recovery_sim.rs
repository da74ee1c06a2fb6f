//! The return to stance, planned from wherever the simulated leg got to on a push (an abort,
//! an E-Stop released, a lost lease, an overload), ends at stance.

use legi_core::LegId;
use legi_kinematics::RobotModel;
use legi_legipulation::*;
use legi_sim::{Scenario, SimRobot};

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
