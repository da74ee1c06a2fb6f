//! The retreat to stance, planned from wherever the simulated leg got to on a push (an abort,
//! an E-Stop released, a lost lease, an overload), ends at stance, timed by the joints.

use legi_core::LegId;
use legi_kinematics::RobotModel;
use legi_legipulation::*;
use legi_sim::{Scenario, SimRobot};
use nalgebra::Vector3;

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
    let mut retreats = Vec::new();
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
        let from = (l.fk(&s.leg_positions(leg.leg)).translation.vector - stance).norm();
        retreats.push((from, rec.duration, p90_joint_speed(&model, &rec.legs[0])));
        let err = (l.fk(&end).translation.vector - stance).norm();
        if err > worst.1 {
            worst = (k, err);
        }
    }
    assert!(worst.1 < 1e-3, "the return planned from tick {} ends {:.4} m from stance", worst.0, worst.1);
    // Timed by the joints (half of max_vel sustained): never faster than that, quick from
    // where the first half of the push goes, and within 1.6 s from anywhere: late in the push
    // the leg is stretched straight, where the tip's Cartesian way back (retreat_to_stance
    // alone) took 3.5-5.2 s and the joints' way (retreat_through_joints) takes ~1.4 s. A
    // killed lease holder's leg must be at stance within TTL + 0.5 s (2.5 s in the fleet tests).
    for &(from, duration, ratio) in &retreats {
        assert!(ratio <= 0.5 * 1.05 + 1e-9, "from {from:.3} m: {duration:.2} s at {ratio:.3} of max_vel");
        if from < 0.2 {
            assert!(duration < 1.0, "from {from:.3} m the retreat takes {duration:.2} s");
        }
        assert!(duration < 1.6, "from {from:.3} m the retreat takes {duration:.2} s");
    }
}

/// The 90th-percentile of the fastest joint's |dq| / (dt max_vel) over a leg plan's ticks.
fn p90_joint_speed(model: &RobotModel, leg: &LegPlan) -> f64 {
    let vmax = model.leg(leg.leg).max_velocity();
    let mut ratios: Vec<f64> = leg
        .samples
        .windows(2)
        .map(|w| {
            let dt = w[1].time - w[0].time;
            (0..5).map(|i| (w[1].joints[i] - w[0].joints[i]).abs() / (dt * vmax[i])).fold(0.0, f64::max)
        })
        .collect();
    ratios.sort_by(|a, b| a.total_cmp(b));
    ratios[(ratios.len() * 9) / 10]
}

/// The retreat after an abort is timed by the joints: from near stance it is short, from
/// the far end of a push longer, and either way the sustained joint speed is the fraction
/// `retreat_to_stance.toml` asks for (half of max_vel), not a fixed duration.
#[test]
fn the_retreat_takes_as_long_as_the_joints_need() {
    let model = RobotModel::bullet();
    let planner = Planner::new(&model, PlanConfig::default()).unwrap();
    let push =
        planner.plan(&Behaviour::builtin("push_aside_near").unwrap(), Some(&ObstacleTarget::paper_box())).unwrap();
    let leg = &push.legs[0];
    let stance = model.leg(leg.leg).stance_tip;
    let far = leg
        .samples
        .iter()
        .max_by(|a, b| {
            (Vector3::from(a.reached) - stance).norm().total_cmp(&(Vector3::from(b.reached) - stance).norm())
        })
        .unwrap();
    let near = leg.samples.iter().find(|s| (Vector3::from(s.reached) - stance).norm() > 0.05).unwrap();
    let retreat = |q: [f64; 5]| {
        let p = planner.plan_recovery(&[(leg.leg, q)], &StartJoints::stance(&model), None, None).unwrap();
        assert!(p.accepted, "{:?}", p.failed_checks().collect::<Vec<_>>());
        let end = Vector3::from(p.legs[0].samples.last().unwrap().reached);
        assert!((end - stance).norm() < 1e-3, "ends at stance: {end:?}");
        (p.duration, p90_joint_speed(&model, &p.legs[0]))
    };
    let (short, short_speed) = retreat(near.joints);
    let (long, long_speed) = retreat(far.joints);
    println!(
        "retreat from 5 cm: {short:.2} s at {short_speed:.3}; from the push's far end: {long:.2} s at {long_speed:.3}"
    );
    assert!(short < long, "a short way back is quicker: {short} s vs {long} s");
    for ratio in [short_speed, long_speed] {
        assert!((ratio - 0.5).abs() < 0.03, "sustained joint speed {ratio:.3} of max_vel, asked 0.5");
    }
    // The way back as a behaviour's end walks it, at its fixed 1.5 s, is slower.
    let slow = planner
        .plan_from(
            &Behaviour::builtin("return_to_stance").unwrap(),
            None,
            &start_at(&model, leg.leg, far.joints),
            &[leg.leg],
        )
        .unwrap();
    assert!(long < slow.duration, "{long} s vs return_to_stance's {} s", slow.duration);
}

fn start_at(model: &RobotModel, leg: LegId, q: [f64; 5]) -> StartJoints {
    let mut s = StartJoints::stance(model);
    s.set(leg, q);
    s
}

/// The joints' way back from the far end of a push: its middle segment moves every joint
/// along one straight line in joint space, from rest to rest, at the joint speed asked, and
/// the whole retreat ends at stance, checked like any plan.
#[test]
fn the_joints_way_back_is_a_straight_line_in_joint_space() {
    let model = RobotModel::bullet();
    let planner = Planner::new(&model, PlanConfig::default()).unwrap();
    let push =
        planner.plan(&Behaviour::builtin("push_aside_near").unwrap(), Some(&ObstacleTarget::paper_box())).unwrap();
    let leg = &push.legs[0];
    let far = leg.samples[leg.samples.len() * 3 / 4].joints;
    let back = planner
        .plan_from(
            &Behaviour::builtin("retreat_through_joints").unwrap(),
            None,
            &start_at(&model, leg.leg, far),
            &[leg.leg],
        )
        .unwrap();
    assert!(back.accepted, "{:?}", back.failed_checks().collect::<Vec<_>>());
    let l = &back.legs[0];
    let end = Vector3::from(l.samples.last().unwrap().reached);
    assert!((end - model.leg(leg.leg).stance_tip).norm() < 1e-3, "ends at stance: {end:?}");
    let k = l.segments.iter().position(|s| s.name == "over_stance").unwrap();
    assert_eq!(l.segments[k].order, 0, "not a Bezier curve");
    let mid: Vec<[f64; 5]> = l.samples.iter().filter(|s| s.segment == k).map(|s| s.joints).collect();
    let q0 = l.samples.iter().rfind(|s| s.segment == k - 1).unwrap().joints;
    let q1 = *mid.last().unwrap();
    let dq: Vec<f64> = (0..5).map(|i| q1[i] - q0[i]).collect();
    let span = dq.iter().map(|d| d * d).sum::<f64>().sqrt();
    assert!(span > 0.5, "the far end of a push is a long way back in joint space: {span:.3} rad");
    for q in &mid {
        // Off the line from q0 to q1 by nothing but rounding.
        let v: Vec<f64> = (0..5).map(|i| q[i] - q0[i]).collect();
        let along = v.iter().zip(&dq).map(|(a, b)| a * b).sum::<f64>() / (span * span);
        let off = v.iter().zip(&dq).map(|(a, b)| (a - along * b).powi(2)).sum::<f64>().sqrt();
        assert!(off < 1e-9, "{off} rad off the line");
    }
    // At rest at both ends: the first and last steps are a small part of the largest.
    let steps: Vec<f64> = std::iter::once(q0)
        .chain(mid.iter().copied())
        .collect::<Vec<_>>()
        .windows(2)
        .map(|w| (0..5).map(|i| (w[1][i] - w[0][i]).abs()).fold(0.0, f64::max))
        .collect();
    let peak = steps.iter().copied().fold(0.0, f64::max);
    assert!(steps[0] < 0.05 * peak && steps[steps.len() - 1] < 0.05 * peak, "{steps:?}");
    let ratio = p90_joint_speed(
        &model,
        &LegPlan { samples: l.samples.iter().filter(|s| s.segment == k).cloned().collect(), ..l.clone() },
    );
    assert!((ratio - 0.5).abs() < 0.03, "sustained joint speed {ratio:.3} of max_vel, asked 0.5");
}
