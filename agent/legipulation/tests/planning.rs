//! Plans for the paper's objects: sampling, joint limits, continuity, Slerp, checks, effort.

// Test helpers (not `#[test]` functions, so clippy.toml's test allowance misses them) may
// unwrap: a failure there is the test failing.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use legi_core::LegId;
use legi_kinematics::RobotModel;
use legi_legipulation::*;
use nalgebra::{UnitQuaternion, Vector3};

fn planner(model: &RobotModel) -> Planner<'_> {
    Planner::new(model, PlanConfig::default()).unwrap()
}

fn check<'a>(plan: &'a Plan, name: &str, leg: LegId) -> &'a Check {
    plan.checks
        .iter()
        .find(|c| c.name == name && c.leg == Some(leg))
        .unwrap_or_else(|| panic!("no check {name} for {leg}"))
}

#[test]
fn push_aside_for_the_papers_objects_stays_within_joint_limits() {
    let m = RobotModel::bullet();
    let p = planner(&m);
    let b = Behaviour::builtin("push_aside").unwrap();
    for (name, target) in [("box", ObstacleTarget::paper_box()), ("cylinder", ObstacleTarget::paper_cylinder())] {
        let plan = p.plan(&b, Some(&target)).unwrap();
        let leg = &plan.legs[0];
        assert_eq!(leg.leg, LegId::AL);
        let lm = m.leg(LegId::AL);
        for s in &leg.samples {
            assert!(lm.within_limits(&s.joints), "{name} t={} q={:?}", s.time, s.joints);
        }
        assert_eq!(check(&plan, "joint_limits", LegId::AL).status, CheckStatus::Pass);
        // The paper's objects are partly out of the front leg's reach: clamped and reported.
        let clamped = leg.samples.iter().filter(|s| s.clamped).count();
        let reach = check(&plan, "reachability", LegId::AL);
        assert_eq!(reach.failures, clamped);
        println!(
            "{name}: accepted {} | {} samples over {:.2} s, {clamped} clamped | failed: {:?}",
            plan.accepted,
            leg.samples.len(),
            plan.duration,
            plan.failed_checks().map(|c| format!("{} ({})", c.name, c.detail)).collect::<Vec<_>>()
        );
        // Key point 5, as the paper used, converted into base_link.
        let kp = plan.key_point.as_ref().unwrap();
        assert_eq!(kp.number, 5);
        assert!((kp.position_base_link[2] - (kp.position_base_footprint[2] - 0.25)).abs() < 1e-12);
        // Segments: quadratic then cubic (Figure 6b), with the paper's method.
        assert_eq!(leg.segments.iter().map(|s| s.order).collect::<Vec<_>>(), vec![2, 3]);
        assert!(leg.segments[0].desired_points[0].residual < 1e-9);
        assert!(leg.segments[1].desired_points[1].residual < 1e-9);
        println!(
            "{name}: paper cubic residual at its first desired point {:.4} m",
            leg.segments[1].desired_points[0].residual
        );
    }
    // The box plan passes every check but one: clamping is a warning, as in the paper, but
    // the clamped tip stays short of key point 5 where it should push, and that refuses it.
    let plan = p.plan(&b, Some(&ObstacleTarget::paper_box())).unwrap();
    let failed: Vec<&str> = plan.failed_checks().map(|c| c.name.as_str()).collect();
    assert_eq!(failed, ["contact_reach"]);
}

#[test]
fn samples_are_at_the_control_rate_and_the_sequence_is_continuous() {
    let m = RobotModel::bullet();
    let plan =
        planner(&m).plan(&Behaviour::builtin("push_aside").unwrap(), Some(&ObstacleTarget::paper_box())).unwrap();
    let leg = &plan.legs[0];
    let dt = m.time_delta;
    // Starts at the current (stance) tip.
    let stance = m.leg(LegId::AL).stance_tip;
    let first = Vector3::from(leg.samples[0].tip.translation);
    assert!((first - stance).norm() < 1e-9);
    for (i, s) in leg.samples.iter().enumerate() {
        assert!((s.time - i as f64 * dt).abs() < 1e-9);
    }
    // Each segment starts where the last ended, and the desired tip never jumps: its step
    // per tick is bounded by a modest speed.
    for w in leg.segments.windows(2) {
        let end = Vector3::from(*w[0].control_points.last().unwrap());
        let start = Vector3::from(w[1].control_points[0]);
        assert!((end - start).norm() < 1e-12);
        assert!((w[0].start_time + w[0].duration - w[1].start_time).abs() < 1e-9);
    }
    let max_step = leg
        .samples
        .windows(2)
        .map(|w| (Vector3::from(w[1].tip.translation) - Vector3::from(w[0].tip.translation)).norm())
        .fold(0.0, f64::max);
    assert!(max_step < 0.5 * dt, "desired tip moved {max_step} m in one tick");
    // The segment ends land on their end control points.
    for seg in &leg.segments {
        let last = leg.samples.iter().rev().find(|s| leg.segments[s.segment].name == seg.name).unwrap();
        assert!(
            (Vector3::from(last.tip.translation) - Vector3::from(*seg.control_points.last().unwrap())).norm() < 1e-9
        );
    }
    assert_eq!(check(&plan, "continuity", LegId::AL).status, CheckStatus::Pass);
    assert_eq!(check(&plan, "joint_velocity", LegId::AL).status, CheckStatus::Pass);
}

const VELOCITY_JOIN: &str = r#"
name = "velocity_join"
[[legs]]
leg = "BR"
[[legs.segments]]
name = "lift"
curve = "quadratic"
through = "exact"
points = [{ frame = "current" }, { frame = "stance_tip", offset = [0.02, 0.0, 0.05] }, { frame = "stance_tip", offset = [0.04, 0.0, 0.08] }]
duration = 1.0
[[legs.segments]]
name = "on"
curve = "cubic"
through = "exact"
join = "velocity"
points = [{ frame = "current" }, { frame = "current" }, { frame = "stance_tip", offset = [0.06, 0.02, 0.06] }, { frame = "stance_tip", offset = [0.08, 0.0, 0.04] }]
duration = 1.0
"#;

#[test]
fn a_velocity_join_has_no_jump_in_tip_velocity() {
    let m = RobotModel::bullet();
    let b = Behaviour::from_toml_str(VELOCITY_JOIN).unwrap();
    let plan = planner(&m).plan(&b, None).unwrap();
    let s = &plan.legs[0].samples;
    let dt = m.time_delta;
    let join = s.iter().position(|x| x.segment == 1).unwrap() - 1;
    let v = |i: usize| (Vector3::from(s[i + 1].tip.translation) - Vector3::from(s[i].tip.translation)) / dt;
    let (before, after) = (v(join - 1), v(join));
    // One tick of acceleration at most, versus a clear jump without the join.
    assert!((after - before).norm() < 0.01, "{before:?} -> {after:?}");
    // The desired point after the dropped one is still met exactly.
    assert!(plan.legs[0].segments[1].desired_points[1].residual < 1e-9);
    let plain = Behaviour::from_toml_str(&VELOCITY_JOIN.replace("join = \"velocity\"", "")).unwrap();
    let plan = planner(&m).plan(&plain, None).unwrap();
    let s = &plan.legs[0].samples;
    let v = |i: usize| (Vector3::from(s[i + 1].tip.translation) - Vector3::from(s[i].tip.translation)) / dt;
    assert!((v(join) - v(join - 1)).norm() > 0.02);
}

#[test]
fn tip_orientation_is_slerped_to_pointing_down() {
    let m = RobotModel::bullet();
    let leg = m.leg(LegId::BR);
    // Start BR with its tarsus tilted 0.5 rad off vertical.
    let tilted = leg
        .ik(
            &legi_kinematics::TipTarget {
                position: leg.stance_tip + Vector3::new(0.0, 0.0, 0.06),
                orientation: legi_kinematics::OrientationTarget::TipAxis(Vector3::new(
                    0.5f64.sin(),
                    0.0,
                    -0.5f64.cos(),
                )),
            },
            &leg.stance_joints(),
            &legi_kinematics::IkOptions::default(),
        )
        .unwrap();
    assert!(tilted.reachable);
    let mut start = StartJoints::stance(&m);
    start.set(LegId::BR, tilted.q);
    let b = Behaviour::builtin("return_to_stance").unwrap();
    let plan = planner(&m).plan_from(&b, None, &start, &[LegId::BR]).unwrap();
    let s = &plan.legs[0].samples;
    let rot = |i: usize| {
        let [w, x, y, z] = s[i].tip.rotation;
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z))
    };
    let axis = |i: usize| rot(i) * Vector3::x();
    assert!((axis(0) - Vector3::new(0.5f64.sin(), 0.0, -0.5f64.cos())).norm() < 1e-6);
    assert!((axis(s.len() - 1) + Vector3::z()).norm() < 1e-9);
    // Geodesic at constant rate: equal angles per tick (excluding the start sample).
    let steps: Vec<f64> = (1..s.len() - 1).map(|i| rot(i).angle_to(&rot(i + 1))).collect();
    let (lo, hi) = steps.iter().fold((f64::INFINITY, 0.0f64), |(a, b), x| (a.min(*x), b.max(*x)));
    assert!(hi - lo < 1e-9, "{lo} .. {hi}");
    assert!(((steps.len() + 1) as f64 * hi - 0.5).abs() < 1e-6);
}

#[test]
fn dual_push_moves_two_legs_at_once() {
    let m = RobotModel::bullet();
    let plan = planner(&m).plan(&Behaviour::builtin("dual_push").unwrap(), Some(&ObstacleTarget::paper_box())).unwrap();
    assert_eq!(plan.legs.iter().map(|l| l.leg).collect::<Vec<_>>(), vec![LegId::AR, LegId::AL]);
    let (ar, al) = (&plan.legs[0], &plan.legs[1]);
    // Both start at t = 0 and move during the same ticks.
    let moving = |l: &LegPlan, i: usize| l.samples[i].joints != l.samples[i - 1].joints;
    let n = ar.samples.len().min(al.samples.len());
    let both = (1..n).filter(|&i| moving(ar, i) && moving(al, i)).count();
    assert!(both as f64 > 0.9 * (n - 1) as f64);
    for l in &plan.legs {
        for s in &l.samples {
            assert!(m.leg(l.leg).within_limits(&s.joints));
        }
    }
    assert!(plan.accepted, "{:?}", plan.failed_checks().collect::<Vec<_>>());
}

const INTO_THE_BOX: &str = r#"
name = "clumsy"
[[legs]]
leg = "AL"
[[legs.segments]]
name = "straight_through"
curve = "cubic"
through = "none"
points = [{ frame = "current" }, { frame = "stance_tip", offset = [0.0, 0.0, 0.1] }, { frame = "body", offset = [0.40, 0.30, -0.20] }, { frame = "key_point:4", offset = [0.0, -0.05, 0.0] }]
duration = 2.0
[[legs.segments]]
name = "push"
curve = "quadratic"
contact = true
points = [{ frame = "current" }, { frame = "key_point:3", offset = [0.0, 0.0, 0.0] }, { frame = "key_point:3", offset = [0.0, -0.1, 0.0] }]
duration = 1.0
"#;

#[test]
fn touching_the_obstacle_before_the_contact_segment_fails_the_plan() {
    let m = RobotModel::bullet();
    // A box close enough for AL to reach inside it.
    let target = ObstacleTarget::from_box([0.40, 0.30, 0.05], [0.10, 0.10, 0.10], 0.0);
    let b = Behaviour::from_toml_str(INTO_THE_BOX).unwrap();
    let plan = planner(&m).plan(&b, Some(&target)).unwrap();
    let c = check(&plan, "collision_obstacle_before_contact", LegId::AL);
    assert_eq!(c.status, CheckStatus::Fail, "{c:?}");
    assert!(c.first_failure_time.unwrap() < 2.0);
    assert!(!plan.accepted);
    // The same motion with contact intended from the segment's start (no key-point inner
    // point to mark a later contact) passes that check.
    let b =
        Behaviour::from_toml_str(&INTO_THE_BOX.replace("duration = 2.0", "duration = 2.0\ncontact = true")).unwrap();
    let plan = planner(&m).plan(&b, Some(&target)).unwrap();
    assert_eq!(check(&plan, "collision_obstacle_before_contact", LegId::AL).status, CheckStatus::Pass);
}

#[test]
fn reaching_into_the_next_leg_or_below_the_floor_fails() {
    let m = RobotModel::bullet();
    let to_bl = r#"
name = "bump"
[[legs]]
leg = "AL"
[[legs.segments]]
name = "to_the_middle_leg"
curve = "quadratic"
points = [{ frame = "current" }, { frame = "body", offset = [0.15, 0.36, -0.15] }, { frame = "body", offset = [0.02, 0.36, -0.22] }]
duration = 2.0
"#;
    let plan = planner(&m).plan(&Behaviour::from_toml_str(to_bl).unwrap(), None).unwrap();
    assert_eq!(check(&plan, "collision_legs", LegId::AL).status, CheckStatus::Fail);
    let dig = r#"
name = "dig"
[[legs]]
leg = "BR"
[[legs.segments]]
name = "down"
curve = "quadratic"
through = "none"
points = [{ frame = "current" }, { frame = "current" }, { frame = "stance_tip", offset = [0.0, 0.05, -0.05] }]
duration = 1.0
"#;
    let plan = planner(&m).plan(&Behaviour::from_toml_str(dig).unwrap(), None).unwrap();
    let c = check(&plan, "floor", LegId::BR);
    assert_eq!(c.status, CheckStatus::Fail, "{c:?}");
}

#[test]
fn effort_prediction_grows_with_the_obstacle_and_uses_the_motor_model() {
    let m = RobotModel::bullet();
    let b = Behaviour::builtin("push_aside").unwrap();
    let target = ObstacleTarget::paper_box();
    let peak = |mass: f64| {
        let p = Planner::new(&m, PlanConfig { object_mass_kg: mass, ..PlanConfig::default() }).unwrap();
        let plan = p.plan(&b, Some(&target)).unwrap();
        assert!((plan.effort.push_force_n - 0.5 * mass * 9.81).abs() < 1e-9);
        plan.effort.legs[0].peak_effort_ma
    };
    let (none, light, heavy) = (peak(0.0), peak(0.39), peak(1.45));
    println!("peak effort, mA (coxa..tarsus): 0 kg {none:.0?}; 0.39 kg {light:.0?}; 1.45 kg {heavy:.0?}");
    assert!((0..5).all(|i| light[i] >= none[i] - 1e-9 && heavy[i] >= light[i] - 1e-9));
    assert!((0..5).any(|i| heavy[i] > none[i] + 100.0));
    // Gravity alone: the stance torques through kt, at the first sample.
    let leg = m.leg(LegId::AL);
    let tau = leg.static_torques(&leg.stance_joints(), Vector3::zeros(), legi_kinematics::GRAVITY);
    for i in 0..5 {
        assert!(none[i] >= m.motor.effort_ma(tau[i]).abs() - 1e-9);
    }
}

#[test]
fn planning_errors_are_typed() {
    let m = RobotModel::bullet();
    let p = planner(&m);
    let b = Behaviour::builtin("push_aside").unwrap();
    assert!(matches!(p.plan(&b, None), Err(PlanError::NoTarget(_))));
    let nan = ObstacleTarget::from_box([f64::NAN, 0.0, 0.0], [0.1, 0.1, 0.1], 0.0);
    assert!(matches!(p.plan(&b, Some(&nan)), Err(PlanError::BadTarget(_))));
    let flat = ObstacleTarget::from_box([0.4, 0.0, 0.0], [0.1, 0.0, 0.1], 0.0);
    assert!(matches!(p.plan(&b, Some(&flat)), Err(PlanError::BadTarget(_))));
    let mut few = ObstacleTarget::paper_box();
    few.key_points.retain(|k| k.number != 5);
    assert!(matches!(p.plan(&b, Some(&few)), Err(PlanError::UnknownKeyPoint(5))));
    let rts = Behaviour::builtin("return_to_stance").unwrap();
    assert!(matches!(p.plan(&rts, None), Err(PlanError::NoLegsGiven)));
    let mut start = StartJoints::stance(&m);
    start.set(LegId::AL, [f64::NAN; 5]);
    assert!(matches!(
        p.plan_from(&b, Some(&ObstacleTarget::paper_box()), &start, &[]),
        Err(PlanError::BadStart { .. })
    ));
    assert!(matches!(
        Planner::new(&m, PlanConfig { friction_mu: -1.0, ..PlanConfig::default() }),
        Err(PlanError::BadConfig(_))
    ));
    assert!(matches!(PlanConfig::from_toml_str("friction_mu = \"high\""), Err(PlanError::BadConfig(_))));
    assert!(matches!(PlanConfig::from_toml_str("no_such_key = 1"), Err(PlanError::BadConfig(_))));
    assert_eq!(PlanConfig::from_toml_str("object_mass_kg = 1.45").unwrap().object_mass_kg, 1.45);
}

#[test]
fn the_plan_serialises_to_json_and_back() {
    let m = RobotModel::bullet();
    let plan =
        planner(&m).plan(&Behaviour::builtin("push_aside").unwrap(), Some(&ObstacleTarget::paper_box())).unwrap();
    let text = serde_json::to_string(&plan).unwrap();
    let back: Plan = serde_json::from_str(&text).unwrap();
    assert_eq!(back.legs[0].samples.len(), plan.legs[0].samples.len());
    let summary = |p: &Plan| p.checks.iter().map(|c| (c.name.clone(), c.leg, c.status, c.failures)).collect::<Vec<_>>();
    assert_eq!(summary(&back), summary(&plan));
}

#[test]
fn a_timed_plan_is_the_same_plan_and_counts_its_ik_work() {
    let m = RobotModel::bullet();
    let p = planner(&m);
    let b = Behaviour::builtin("push_aside").unwrap();
    let target = ObstacleTarget::paper_box();
    let stance = StartJoints::stance(&m);
    let plan = p.plan(&b, Some(&target)).unwrap();
    let clock = legi_core::ManualClock::new();
    let (timed, profile) = p.plan_timed(&b, Some(&target), &stance, &[], &clock).unwrap();
    assert_eq!(plan, timed);
    // A clock that does not move times nothing.
    assert_eq!(profile.stages_us(), [0.0; 3]);
    assert_eq!(profile.total_us, 0.0);
    // The sweep is retimed, so more solves than samples (the start sample needs none), and
    // the first segment is not solved again.
    let samples = plan.legs[0].samples.len();
    let first = (plan.legs[0].segments[0].duration / plan.time_delta).round() as usize;
    assert!(plan.legs[0].segments[1].retimed);
    assert!(profile.ik_solves > samples - 1, "{profile:?}");
    assert!(profile.ik_solves - profile.ik_retries < 2 * (samples - 1) - first, "{profile:?}");
    assert!(profile.ik_iterations >= profile.ik_solves);
}

#[test]
fn every_sample_reports_where_its_joints_put_the_tip() {
    let m = RobotModel::bullet();
    let p = planner(&m);
    let tol = PlanConfig::default().ik_position_tolerance;
    for (name, target) in [
        ("push_aside", ObstacleTarget::paper_box()),
        ("push_aside", ObstacleTarget::paper_cylinder()),
        ("push_aside_near", ObstacleTarget::paper_box()),
        ("dual_push", ObstacleTarget::paper_box()),
    ] {
        let plan = p.plan(&Behaviour::builtin(name).unwrap(), Some(&target)).unwrap();
        for leg in &plan.legs {
            let lm = m.leg(leg.leg);
            for s in &leg.samples {
                let fk = lm.fk(&s.joints).translation.vector;
                let reached = Vector3::from(s.reached);
                assert!((fk - reached).norm() < 1e-12, "{name} {} t={}: reached is not fk(joints)", leg.leg, s.time);
                let gap = (Vector3::from(s.tip.translation) - reached).norm();
                assert!(
                    (gap - s.position_residual).abs() < 1e-9,
                    "{name} {} t={}: residual {} but gap {gap}",
                    leg.leg,
                    s.time,
                    s.position_residual
                );
                if !s.clamped {
                    assert!(gap <= tol, "{name} {} t={}: reached but {gap} m away", leg.leg, s.time);
                }
            }
        }
    }
}

#[test]
fn object_1_needs_the_tarsus_free_on_this_robot() {
    let m = RobotModel::bullet();
    let p = planner(&m);
    let cylinder = ObstacleTarget::paper_cylinder();
    // With the tarsus normal to the ground, AL cannot reach the cylinder's left face (key
    // point 4) from any of the IK's restarts...
    let kp = cylinder.key_point(4).unwrap().position;
    let at = Vector3::new(kp[0], kp[1], kp[2] - m.body.clearance);
    let opts =
        legi_kinematics::IkOptions { position_tolerance: 1e-4, orientation_tolerance: 1e-3, ..Default::default() };
    let al = m.leg(LegId::AL);
    let down = al.ik(&legi_kinematics::TipTarget::pointing_down(at), &al.stance_joints(), &opts).unwrap();
    assert!(!down.reachable, "{down:?}");
    // ...so push_aside_near clamps, and the clamped poses put the tibia into the body.
    let near = p.plan(&Behaviour::builtin("push_aside_near").unwrap(), Some(&cylinder)).unwrap();
    let body = check(&near, "collision_body", LegId::AL);
    assert_eq!(body.status, CheckStatus::Fail);
    assert!(body.detail.contains("tibia"), "{}", body.detail);
    // With the orientation free the leg reaches round the corner: the tibia stays clear of the
    // body and the tarsus meets the cylinder; only the end of the sweep is out of reach.
    let free = p.plan(&Behaviour::builtin("push_aside_free").unwrap(), Some(&cylinder)).unwrap();
    assert_eq!(check(&free, "collision_body", LegId::AL).status, CheckStatus::Pass);
    assert_eq!(check(&free, "contact_reached", LegId::AL).status, CheckStatus::Pass);
    let failed: Vec<&str> = free.failed_checks().map(|c| c.name.as_str()).collect();
    assert_eq!(failed, ["contact_reach"]);
}

/// `push_aside_near` with its last point named from the corridor: key point 4 moved onto the
/// corridor's right edge, 3 cm beyond it.
fn push_to_the_corridor_edge() -> Behaviour {
    let mut b = Behaviour::builtin("push_aside_near").unwrap();
    b.name = "push_past_the_corridor".into();
    let sweep = b.legs[0].segments.last_mut().unwrap();
    let last = sweep.points.last_mut().unwrap();
    *last = PointSpec { frame: "corridor_right:4".parse().unwrap(), offset: [-0.02, -0.03, 0.0] };
    b.validate().unwrap();
    b
}

#[test]
fn a_behaviour_that_names_the_corridor_ends_past_it() {
    let m = RobotModel::bullet();
    let corridor = Corridor::for_model(&m, Corridor::MARGIN_M);
    let b = push_to_the_corridor_edge();
    // The frame prints and parses back; a bad number is a typed error.
    assert_eq!("corridor_right:4".parse::<PointFrame>().unwrap(), PointFrame::CorridorRight(4));
    assert_eq!(PointFrame::CorridorLeft(2).to_string(), "corridor_left:2");
    assert!("corridor_right:0".parse::<PointFrame>().is_err());
    assert!(b.needs_target());
    let target = ObstacleTarget::from_box([0.42, 0.05, 0.0575], [0.30, 0.224, 0.115], 0.0);
    let plan = planner(&m).plan(&b, Some(&target)).unwrap();
    let sweep = plan.legs[0].segments.last().unwrap();
    let end = sweep.control_points.last().unwrap();
    assert!((end[1] - (-corridor.half_width_m - 0.03)).abs() < 1e-9, "ends at y {}", end[1]);
    let kp4 = target.key_point(4).unwrap().position;
    assert!((end[0] - (kp4[0] - 0.02)).abs() < 1e-9 && (end[2] - (kp4[2] - m.body.clearance)).abs() < 1e-9);
    // With another margin the end follows the corridor, not a constant.
    let wide = Planner::new(&m, PlanConfig { corridor_margin_m: 0.2, ..PlanConfig::default() }).unwrap();
    let plan = wide.plan(&b, Some(&target)).unwrap();
    let end = plan.legs[0].segments.last().unwrap().control_points.last().copied().unwrap();
    assert!((end[1] - (-(0.5 * m.body.width + 0.2) - 0.03)).abs() < 1e-9);
}

#[test]
fn a_push_whose_tip_cannot_reach_the_object_is_refused() {
    let m = RobotModel::bullet();
    let p = planner(&m);
    let b = Behaviour::builtin("push_aside_near").unwrap();
    // Within the front-left leg's reach: the contact segment is met, the check passes.
    let near = ObstacleTarget::from_box([0.42, 0.05, 0.0575], [0.30, 0.224, 0.115], 0.0);
    let plan = p.plan(&b, Some(&near)).unwrap();
    assert_eq!(check(&plan, "contact_reach", LegId::AL).status, CheckStatus::Pass);
    assert!(plan.accepted, "{:?}", plan.failed_checks().map(|c| &c.detail).collect::<Vec<_>>());
    // The far box (near face at x = 0.36 m): the tip stays centimetres short of key point 4.
    let far = ObstacleTarget::from_box([0.51, -0.03, 0.0575], [0.30, 0.224, 0.115], 0.0);
    let plan = p.plan(&b, Some(&far)).unwrap();
    let c = check(&plan, "contact_reach", LegId::AL);
    assert_eq!(c.status, CheckStatus::Fail, "{}", c.detail);
    assert!(c.failures > 0 && c.detail.contains("cannot reach"));
    assert!(!plan.accepted);
    // Elsewhere a clamped sample only warns, as the paper allows.
    assert_eq!(check(&plan, "reachability", LegId::AL).status, CheckStatus::Warn);
}

/// Posing on, the standing motors allowed up to 115 % of the threshold: the Bullet proxy's come
/// within 10 % of it in every reaching pose (`at_the_default_threshold_...` below), and these
/// tests are about the feet, the body and the reach.
fn posing_planner(m: &RobotModel) -> Planner<'_> {
    Planner::new(m, PlanConfig { posing: true, posing_effort_fraction: 1.15, ..PlanConfig::default() }).unwrap()
}

#[test]
fn posing_keeps_every_standing_foot_where_it_was_and_the_margin_positive() {
    let m = RobotModel::bullet();
    let p = posing_planner(&m);
    // The far box (near face at 0.36 m): out of reach from the neutral stance...
    let far = ObstacleTarget::from_box([0.51, -0.03, 0.0575], [0.30, 0.224, 0.115], 0.0);
    let b = Behaviour::builtin("push_aside_clear").unwrap();
    let neutral = planner(&m).plan(&b, Some(&far)).unwrap();
    assert!(!neutral.accepted);
    // ...reached with the body turned toward it.
    let plan = p.plan(&b, Some(&far)).unwrap();
    assert!(plan.accepted, "{:?}", plan.failed_checks().map(|c| &c.detail).collect::<Vec<_>>());
    let posing = plan.posing.as_ref().expect("a posed plan");
    assert!(posing.pose.yaw < 0.0, "turned clockwise, toward the right where AL pushes: {:?}", posing.pose);
    let leg = &plan.legs[0];
    assert_eq!(leg.leg, legi_core::LegId::AL);
    assert_eq!(posing.body.len(), leg.samples.len());
    assert_eq!(posing.body.first().copied(), Some(legi_core::BodyPose::NEUTRAL));
    assert_eq!(posing.body.last().copied(), Some(legi_core::BodyPose::NEUTRAL));
    assert!(posing.body.contains(&posing.pose), "the pose is held while pushing");
    assert_eq!(posing.support.len(), 5);
    // Every standing foot stays where it stood, in the neutral frame, at every sample.
    let mut worst_slip: f64 = 0.0;
    let mut worst_margin = f64::INFINITY;
    for k in 0..posing.body.len() {
        let iso = legi_legipulation::posing::pose_isometry(&posing.body[k]);
        let mut q_all = [[0.0; 5]; 6];
        q_all[legi_core::LegId::AL.index()] = leg.samples[k].joints;
        let mut feet = Vec::new();
        for t in &posing.support {
            let lm = m.leg(t.leg);
            let q = t.joints[k];
            assert!(lm.within_limits(&q), "{} at sample {k}", t.leg);
            q_all[t.leg.index()] = q;
            let foot = iso * nalgebra::Point3::from(lm.fk(&q).translation.vector);
            worst_slip = worst_slip.max((foot.coords - lm.stance_tip).norm());
            feet.push([foot.x, foot.y]);
        }
        let com = legi_kinematics::support::centre_of_mass(&m, &iso, &q_all);
        let hull = legi_kinematics::support::convex_hull(&feet);
        worst_margin = worst_margin.min(legi_kinematics::support::signed_margin(&hull, [com.x, com.y]));
    }
    assert!(worst_slip < 1e-3, "a standing foot moved {worst_slip} m");
    assert!(worst_margin >= 0.03 - 1e-9, "stability margin {worst_margin}");
    assert!((posing.min_margin_m - worst_margin).abs() < 0.01, "{} vs {worst_margin}", posing.min_margin_m);
    // The push ends where the path is clear and the leg ends at its stance.
    let corridor = Corridor::for_model(&m, Corridor::MARGIN_M);
    let end = leg.samples.last().unwrap();
    let stance = m.leg(legi_core::LegId::AL).stance_tip;
    assert!((Vector3::from(end.reached) - stance).norm() < 2e-3, "{:?}", end.reached);
    let sweep_end = plan.legs[0].segments.iter().find(|s| s.name == "sweep").unwrap().control_points.last().copied();
    let iso = legi_legipulation::posing::pose_isometry(&posing.pose);
    let e = iso * nalgebra::Point3::from(sweep_end.unwrap());
    assert!((e.y - (-corridor.half_width_m - 0.03)).abs() < 1e-9, "the sweep ends 3 cm past the corridor: {e:?}");
}

#[test]
fn a_key_point_out_of_reach_even_posed_is_refused_with_the_reason() {
    let m = RobotModel::bullet();
    // A box whose near face is 0.25 m beyond the far box's: no pose in the search (body shifted
    // at most 0.03 m forward) brings a front tip to it.
    let beyond = ObstacleTarget::from_box([0.76, -0.03, 0.0575], [0.30, 0.224, 0.115], 0.0);
    let plan = posing_planner(&m).plan(&Behaviour::builtin("push_aside_clear").unwrap(), Some(&beyond)).unwrap();
    assert!(!plan.accepted && plan.posing.is_none());
    let c = check(&plan, "posing", LegId::AL);
    assert_eq!(c.status, CheckStatus::Fail);
    assert!(c.detail.contains("no body pose") && c.failures > 10, "{}", c.detail);
}

#[test]
fn at_the_default_threshold_no_pose_keeps_the_standing_motors_within_their_headroom() {
    // Measured, not wished: on five feet the Bullet proxy's standing legs predict 2840-3100 mA
    // in the poses that reach the far box, above 90 % of the 3200 mA threshold.
    let m = RobotModel::bullet();
    let p = Planner::new(&m, PlanConfig { posing: true, ..PlanConfig::default() }).unwrap();
    let far = ObstacleTarget::from_box([0.51, -0.03, 0.0575], [0.30, 0.224, 0.115], 0.0);
    let plan = p.plan(&Behaviour::builtin("push_aside_clear").unwrap(), Some(&far)).unwrap();
    assert!(!plan.accepted);
    let c = check(&plan, "posing", LegId::AL);
    assert_eq!(c.status, CheckStatus::Fail);
    assert!(c.detail.contains("load a standing leg's motor over 2880 mA"), "{}", c.detail);
}

fn limits(m: &RobotModel) -> legi_legipulation::stepping::WalkLimits {
    legi_legipulation::stepping::WalkLimits::from_config(m, &PlanConfig::default())
}

/// Each foot's position in the start frame at every sample of a stepped plan.
fn feet_in_start_frame(m: &RobotModel, plan: &Plan) -> Vec<[Vector3<f64>; 6]> {
    let posing = plan.posing.as_ref().unwrap();
    let leg = &plan.legs[0];
    (0..leg.samples.len())
        .map(|k| {
            let iso = legi_legipulation::posing::pose_isometry(&posing.body[k]);
            let mut q = [[0.0; 5]; 6];
            q[leg.leg.index()] = leg.samples[k].joints;
            for t in &posing.support {
                q[t.leg.index()] = t.joints[k];
            }
            std::array::from_fn(|i| {
                let p = m.leg(LegId::ALL[i]).fk(&q[i]).translation.vector;
                (iso * nalgebra::Point3::from(p)).coords
            })
        })
        .collect()
}

#[test]
fn a_gait_moves_the_body_by_the_planned_amount_with_no_slipping_foot() {
    let m = RobotModel::bullet();
    let q0: [[f64; 5]; 6] = std::array::from_fn(|i| m.leg(LegId::ALL[i]).stance_joints());
    let to = legi_core::BodyPose { x: 0.03, y: -0.12, yaw: 0.0 };
    let w = legi_legipulation::stepping::walk(&m, legi_core::BodyPose::NEUTRAL, to, &q0, &limits(&m), &[]).unwrap();
    assert_eq!(w.body.last().copied(), Some(to), "the body ends where planned");
    // 0.124 m in cycles of at most 0.05 m: three cycles, six steps each.
    assert_eq!(w.steps.len(), 18);
    assert!(w.min_margin_m >= 0.03, "{}", w.min_margin_m);
    let dt = m.time_delta;
    for (i, leg) in LegId::ALL.iter().enumerate() {
        let lm = m.leg(*leg);
        let mut placed = lm.stance_tip;
        for (k, q) in w.joints.iter().enumerate() {
            let iso = legi_legipulation::posing::pose_isometry(&w.body[k]);
            let foot = (iso * nalgebra::Point3::from(lm.fk(&q[i]).translation.vector)).coords;
            let t = k as f64 * dt;
            let swinging = w
                .steps
                .iter()
                .find(|s| s.leg == *leg && t > s.start_time + 1e-9 && t < s.start_time + s.duration + 1e-9);
            match swinging {
                Some(s) => {
                    if (t - (s.start_time + s.duration)).abs() < 1e-9 {
                        placed = foot;
                        assert!((foot.x - s.to[0]).abs() < 1e-3 && (foot.y - s.to[1]).abs() < 1e-3);
                    } else {
                        assert!(foot.z > placed.z, "{leg} lifts while it swings");
                    }
                }
                None => {
                    assert!((foot - placed).norm() < 1e-3, "{leg} slipped {} m at {t:.2} s", (foot - placed).norm())
                }
            }
        }
        // Every foot ends at its stance under the moved body.
        let end = legi_legipulation::posing::pose_isometry(&to) * nalgebra::Point3::from(lm.stance_tip);
        assert!((placed - end.coords).norm() < 1e-3, "{leg}");
    }
    // One foot in the air at a time.
    for a in &w.steps {
        for b in &w.steps {
            if a != b {
                assert!(
                    a.start_time + a.duration <= b.start_time + 1e-9
                        || b.start_time + b.duration <= a.start_time + 1e-9
                );
            }
        }
    }
}

#[test]
fn a_foothold_on_the_obstacle_is_moved_off_it_or_the_walk_refused() {
    let m = RobotModel::bullet();
    let q0: [[f64; 5]; 6] = std::array::from_fn(|i| m.leg(LegId::ALL[i]).stance_joints());
    let to = legi_core::BodyPose { x: 0.0, y: -0.05, yaw: 0.0 };
    let ar = m.leg(LegId::AR).stance_tip;
    // A box where AR's foot would be put down after a step to the right: the foot goes down
    // behind or ahead of it instead (the first safe foothold along the body's x), clear of it.
    let small = vec![
        [ar.x - 0.05, ar.y - 0.10],
        [ar.x + 0.05, ar.y - 0.10],
        [ar.x + 0.05, ar.y - 0.03],
        [ar.x - 0.05, ar.y - 0.03],
    ];
    let w = legi_legipulation::stepping::walk(
        &m,
        legi_core::BodyPose::NEUTRAL,
        to,
        &q0,
        &limits(&m),
        std::slice::from_ref(&small),
    )
    .unwrap();
    let step = w.steps.iter().find(|s| s.leg == LegId::AR).unwrap();
    assert!((step.to[0] - ar.x).abs() >= 0.04 - 1e-9 && (step.to[1] - (ar.y - 0.05)).abs() < 1e-9, "{:?}", step.to);
    let hull = legi_kinematics::support::convex_hull(&small);
    assert!(legi_kinematics::support::signed_margin(&hull, step.to) < -0.017);
    // A wall along the right side, from well behind AR to well ahead of it: no foothold along
    // the body's x is free (for the first right leg that steps onto it).
    let wall = vec![
        [ar.x - 0.40, ar.y - 0.10],
        [ar.x + 0.40, ar.y - 0.10],
        [ar.x + 0.40, ar.y - 0.03],
        [ar.x - 0.40, ar.y - 0.03],
    ];
    let e = legi_legipulation::stepping::walk(&m, legi_core::BodyPose::NEUTRAL, to, &q0, &limits(&m), &[wall]);
    assert!(matches!(e, Err(legi_legipulation::stepping::WalkError::Obstacle(LegId::AR | LegId::BR))), "{e:?}");
}

#[test]
fn a_key_point_out_of_reach_gives_a_stepped_plan_that_walks_there_and_back() {
    let m = RobotModel::bullet();
    let p = Planner::new(&m, PlanConfig { stepping: true, ..PlanConfig::default() }).unwrap();
    // The centre-read Table 1 box: push_aside_near's tip falls short from the stance.
    let centre = ObstacleTarget::from_box([0.36, -0.03, 0.0575], [0.30, 0.224, 0.115], 0.0);
    let b = Behaviour::builtin("push_aside_near").unwrap();
    assert!(!planner(&m).plan(&b, Some(&centre)).unwrap().accepted);
    let plan = p.plan(&b, Some(&centre)).unwrap();
    assert!(plan.accepted, "{:?}", plan.failed_checks().map(|c| &c.detail).collect::<Vec<_>>());
    let posing = plan.posing.as_ref().expect("a stepped plan");
    assert!(posing.pose.y < 0.0, "walks right, toward where AL pushes: {:?}", posing.pose);
    assert!(!posing.steps.is_empty());
    assert_eq!(check(&plan, "stepping", LegId::AL).status, CheckStatus::Pass);
    assert_eq!(posing.body.first().copied(), Some(legi_core::BodyPose::NEUTRAL));
    assert_eq!(posing.body.last().copied(), Some(legi_core::BodyPose::NEUTRAL));
    assert!(posing.body.contains(&posing.pose), "the push runs from the stand-off");
    // Every foot back where it stood, the walk's footholds off the box, and contact meant.
    let feet = feet_in_start_frame(&m, &plan);
    for (i, leg) in LegId::ALL.iter().enumerate() {
        let stance = m.leg(*leg).stance_tip;
        assert!((feet[0][i] - stance).norm() < 1e-3 && (feet.last().unwrap()[i] - stance).norm() < 1e-3, "{leg}");
    }
    let fp = legi_legipulation::corridor::footprint(&centre);
    let hull = legi_kinematics::support::convex_hull(&fp);
    for s in &posing.steps {
        assert!(legi_kinematics::support::signed_margin(&hull, s.from) < 0.0);
        assert!(legi_kinematics::support::signed_margin(&hull, s.to) < 0.0);
    }
    assert!(plan.legs[0].contact_time.is_some());
    // The steps travel with the plan (agent plan --json, the fleet's plan topic).
    let back: Plan = serde_json::from_str(&serde_json::to_string(&plan).unwrap()).unwrap();
    assert_eq!(back.posing.unwrap().steps.len(), posing.steps.len());
}

#[test]
fn strokes_are_chained_until_the_obstacle_is_predicted_clear_of_the_path() {
    let m = RobotModel::bullet();
    let centre = ObstacleTarget::from_box([0.36, -0.03, 0.0575], [0.30, 0.224, 0.115], 0.0);
    let b = Behaviour::builtin("push_aside_near").unwrap();
    let one = Planner::new(&m, PlanConfig { stepping: true, ..PlanConfig::default() })
        .unwrap()
        .plan(&b, Some(&centre))
        .unwrap();
    let p = Planner::new(&m, PlanConfig { stepping: true, max_strokes: 4, ..PlanConfig::default() }).unwrap();
    let plan = p.plan(&b, Some(&centre)).unwrap();
    assert!(plan.accepted);
    // One stroke leaves the box in the path (as predicted); the chain leaves it clear.
    let corridor = Corridor::for_model(&m, Corridor::MARGIN_M);
    let after_one = legi_legipulation::strokes::predicted_after(&one, &centre).unwrap();
    assert!(corridor.blocked_by_box(&after_one), "{after_one:?}");
    let c = check(&plan, "strokes", LegId::AL);
    assert!(c.detail.contains("predicted clear of the path"), "{}", c.detail);
    let walks = plan.legs[0].segments.iter().filter(|s| s.name == "walk_to_standoff").count();
    let sweeps = plan.legs[0].segments.iter().filter(|s| s.contact).count();
    assert!(walks >= 2 && walks == sweeps && walks <= 4, "{walks} walks, {sweeps} sweeps");
    // One sample per tick all through, the body and the standing legs with every sample.
    let leg = &plan.legs[0];
    let posing = plan.posing.as_ref().unwrap();
    assert_eq!(posing.body.len(), leg.samples.len());
    assert!(posing.support.iter().all(|t| t.joints.len() == leg.samples.len()));
    assert!(leg.samples.windows(2).all(|w| (w[1].time - w[0].time - plan.time_delta).abs() < 1e-9));
    assert!((plan.duration - leg.samples.last().unwrap().time).abs() < 1e-9);
    assert!(posing.steps.windows(2).all(|w| w[1].start_time >= w[0].start_time + w[0].duration - 1e-9));
    // Each stroke ends with every foot on the floor and the body back where it started.
    let feet = feet_in_start_frame(&m, &plan);
    for (i, l) in LegId::ALL.iter().enumerate() {
        let f = feet.last().unwrap()[i];
        assert!((f.z - m.leg(*l).stance_tip.z).abs() < 1e-3, "{l} on the floor");
    }
    assert_eq!(posing.body.last().copied(), Some(legi_core::BodyPose::NEUTRAL));
}
