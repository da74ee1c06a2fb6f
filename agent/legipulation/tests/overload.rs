//! Overload: the monitor trips on the first tick over the threshold, and the recovery plan
//! returns the leg to stance from where it was.

use legi_core::{JointId, LegId};
use legi_kinematics::RobotModel;
use legi_legipulation::*;
use nalgebra::Vector3;

#[test]
fn monitor_trips_on_the_first_tick_over_the_threshold_and_latches() {
    let mut m = OverloadMonitor::new(-3200.0);
    assert_eq!(m.threshold_ma(), 3200.0);
    let ramp: Vec<f64> = (0..50).map(|i| -100.0 * i as f64).collect();
    let mut tripped = None;
    for (i, e) in ramp.iter().enumerate() {
        let efforts = [(LegId::BR, [0.0; 5]), (LegId::AL, [*e, 10.0, 0.0, 0.0, 0.0])];
        if let Some(o) = m.tick(&efforts) {
            assert!(tripped.is_none(), "trips once");
            tripped = Some((i, o));
        }
    }
    let (i, o) = tripped.unwrap();
    // -3200 is not over; -3300 (tick 34) is the first beyond it.
    assert_eq!(i, 33);
    assert_eq!(o, Overload { leg: LegId::AL, joint: JointId::Coxa, effort_ma: -3300.0, tick: 34 });
    assert_eq!(m.tripped(), Some(o));
    m.reset();
    assert_eq!(m.tripped(), None);
    assert_eq!(m.tick(&[(LegId::AL, [0.0, 0.0, 3200.0, 0.0, 0.0])]), None);
    assert!(m.tick(&[(LegId::AL, [0.0, 0.0, 0.0, 3200.5, 0.0])]).is_some());
}

#[test]
fn a_non_number_trips_the_monitor() {
    let mut m = OverloadMonitor::new(DEFAULT_THRESHOLD_MA);
    let o = m.tick(&[(LegId::AR, [0.0, f64::NAN, 0.0, 0.0, 0.0])]).unwrap();
    assert_eq!(o.joint, JointId::Coxat);
    assert!(o.effort_ma.is_nan());
    let mut bad = OverloadMonitor::new(f64::NAN);
    assert!(bad.tick(&[(LegId::AR, [1.0, 0.0, 0.0, 0.0, 0.0])]).is_some());
}

#[test]
fn overload_during_push_aside_returns_the_leg_to_stance() {
    let model = RobotModel::bullet();
    let planner = Planner::new(&model, PlanConfig::default()).unwrap();
    let plan = planner.plan(&Behaviour::builtin("push_aside").unwrap(), Some(&ObstacleTarget::paper_box())).unwrap();
    let leg = &plan.legs[0];
    // A heavy obstacle: the efforts the driver reports climb once contact starts.
    let contact = leg.contact_time.unwrap();
    let mut monitor = OverloadMonitor::new(model.motor.overload_threshold_ma);
    let mut stop = None;
    for (i, s) in leg.samples.iter().enumerate() {
        let coxa = if s.time < contact { -500.0 } else { -500.0 - 20_000.0 * (s.time - contact) };
        if let Some(o) = monitor.tick(&[(LegId::AL, [coxa, 100.0, 200.0, 0.0, 0.0])]) {
            stop = Some((i, o));
            break;
        }
    }
    let (i, o) = stop.unwrap();
    let expected =
        leg.samples.iter().position(|s| s.time >= contact && -500.0 - 20_000.0 * (s.time - contact) < -3200.0).unwrap();
    assert_eq!(i, expected, "the first tick over the threshold stops the motion");
    assert_eq!(o.tick as usize, i + 1);

    let reached = leg.samples[i].joints;
    let recovery = planner.plan_recovery(&[(LegId::AL, reached)], &StartJoints::stance(&model), None, None).unwrap();
    assert!(
        ["retreat_to_stance", "retreat_through_joints"].contains(&recovery.behaviour.as_str()),
        "{}",
        recovery.behaviour
    );
    let r = &recovery.legs[0];
    assert_eq!(r.samples[0].joints, reached, "starts from the pose reached");
    let end = Vector3::from(r.samples.last().unwrap().reached);
    assert!((end - model.leg(LegId::AL).stance_tip).norm() < 1e-4, "ends at stance: {end:?}");
    assert!(recovery.accepted, "{:?}", recovery.failed_checks().collect::<Vec<_>>());
}

#[test]
fn an_alternative_behaviour_can_replace_return_to_stance() {
    let model = RobotModel::bullet();
    let planner = Planner::new(&model, PlanConfig::default()).unwrap();
    let alt = Behaviour::builtin("dual_push").unwrap();
    let q = model.leg(LegId::AL).stance_joints();
    let plan = planner
        .plan_recovery(&[(LegId::AL, q)], &StartJoints::stance(&model), Some(&alt), Some(&ObstacleTarget::paper_box()))
        .unwrap();
    assert_eq!(plan.behaviour, "dual_push");
}
