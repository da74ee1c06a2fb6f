//! The simulated robot through legi_core::RobotIo: pushes move objects by physics, efforts
//! follow from forces, motors shut down, stability is judged, runs are reproducible.

// Test helpers (not `#[test]` functions, so clippy.toml's test allowance misses them) may
// unwrap: a failure there is the test failing.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use legi_core::{LegId, LegJointCommand, LegTipCommand, MotorStatus, PointCloud, Pose, RobotError, RobotIo};
use legi_kinematics::RobotModel;
use legi_legipulation::OverloadMonitor;
use legi_sim::{Scenario, SimRobot};
use nalgebra::Point3;

fn sim(name: &str) -> SimRobot {
    SimRobot::new(RobotModel::bullet(), Scenario::builtin(name).unwrap(), 7).unwrap()
}

fn tip(p: [f64; 3]) -> Pose {
    Pose::new(p, [1.0, 0.0, 0.0, 0.0])
}

/// Largest |effort| over the AR leg's joints now, mA.
fn ar_effort(s: &mut SimRobot) -> f64 {
    s.joint_states().unwrap().leg_efforts(LegId::AR).iter().fold(0.0, |m, e| m.max(e.abs()))
}

/// The front-right leg goes up and round to the object's right side at depth `x` (base_link),
/// 4 cm above the floor, then sweeps left through where the object is. Returns the peak AR
/// effort during the sweep. `monitor`: the agent's overload monitor, fed the AR efforts each
/// tick; when it trips the sweep is abandoned (the last command is held).
fn sweep_at(s: &mut SimRobot, x: f64, mut monitor: Option<&mut OverloadMonitor>) -> (f64, bool) {
    let start = s.tip_report(LegId::AR).actual;
    let path = [start, [0.35, -0.25, -0.10], [x, -0.19, -0.10], [x, -0.19, -0.21], [x, 0.05, -0.21]];
    let mut peak = 0.0;
    for (seg, w) in path.windows(2).enumerate() {
        for k in 1..=150 {
            let f = f64::from(k) / 150.0;
            let p = std::array::from_fn(|i| w[0][i] + (w[1][i] - w[0][i]) * f);
            s.command_tips(&[LegTipCommand { leg: LegId::AR, tip: tip(p) }]).unwrap();
            s.wait_tick().unwrap();
            let e = ar_effort(s);
            if seg == 3 {
                peak = f64::max(peak, e);
            }
            if let Some(m) = monitor.as_deref_mut() {
                let efforts = s.joint_states().unwrap().leg_efforts(LegId::AR);
                if m.tick(&[(LegId::AR, efforts)]).is_some() {
                    return (peak, true);
                }
            }
        }
    }
    (peak, false)
}

/// The sweep through the box's centre depth (x = 0.51 less the tip's lean).
fn sweep(s: &mut SimRobot, monitor: Option<&mut OverloadMonitor>) -> (f64, bool) {
    sweep_at(s, 0.48, monitor)
}

fn box_y(s: &SimRobot) -> f64 {
    s.object_states()[0].pose.translation[1]
}

#[test]
fn box_moves_when_pushed_and_not_when_untouched() {
    let mut idle = sim("object2_carpet");
    for _ in 0..600 {
        idle.wait_tick().unwrap();
    }
    assert!((box_y(&idle) + 0.03).abs() < 1e-3, "untouched box drifted to y = {}", box_y(&idle));

    let mut s = sim("object2_carpet");
    let (_, stopped) = sweep(&mut s, None);
    assert!(!stopped);
    // The sweep ends at y = 0.05 with the tip's right side; the box's right face started
    // at -0.142, so it was carried at least 0.1 m to the left.
    assert!(box_y(&s) > -0.03 + 0.10, "box only got to y = {}", box_y(&s));
    assert!(s.contact_log().iter().any(|c| c.part == "tip" && c.object == "box"));
    assert!(!s.any_shutdown());
    assert!(!s.snapshot().fallen);
    // While sliding, the push the tip reads is the box's Coulomb friction 0.55 * 0.39 * g.
    let f = s.tip_report(LegId::AR).force;
    let friction = 0.55 * 0.39 * 9.81;
    assert!((f[1].abs() - friction).abs() < 0.3 * friction, "tip force {f:?} vs friction {friction}");
    // Paper Fig. 12: tracking error under 0.02 m while pushing a light box.
    assert!(s.tip_report(LegId::AR).tracking_error_m < 0.02);
}

#[test]
fn light_cylinder_moves_when_pushed() {
    let mut s = sim("object1_carpet");
    let before = s.object_states()[0].pose.translation;
    // Through the cylinder's axis depth, 0.3931 m.
    sweep_at(&mut s, 0.393, None);
    let after = s.object_states()[0].pose.translation;
    let moved = ((after[0] - before[0]).powi(2) + (after[1] - before[1]).powi(2)).sqrt();
    assert!(moved > 0.05, "cylinder moved {moved} m: {before:?} -> {after:?}");
    assert!(!s.any_shutdown());
}

#[test]
fn heavier_box_needs_more_effort() {
    let mut light = sim("object2_carpet");
    let mut heavy = sim("object3_carpet");
    let (peak_light, _) = sweep(&mut light, None);
    let (peak_heavy, _) = sweep(&mut heavy, None);
    assert!(peak_heavy > peak_light * 1.3, "heavy {peak_heavy} mA vs light {peak_light} mA");
}

#[test]
fn overload_monitor_fires_on_an_immovable_box_before_any_motor_shuts_down() {
    // legi-legipulation's OverloadMonitor at the paper's 3200 mA: abandon and return to stance.
    let mut s = sim("immovable_box");
    let threshold = s.model().motor.overload_threshold_ma;
    let mut monitor = OverloadMonitor::new(threshold);
    let (_, stopped) = sweep(&mut s, Some(&mut monitor));
    assert!(stopped, "the effort never reached {threshold} mA");
    let trip = monitor.tripped().unwrap();
    assert_eq!(trip.leg, LegId::AR);
    assert!(trip.effort_ma.abs() > threshold && trip.effort_ma.abs() < s.model().motor.shutdown_ma, "{trip:?}");
    assert!(!s.any_shutdown(), "{:?}", s.shutdowns());
    let stance = s.model().leg(LegId::AR).stance_joints();
    let here = s.tip_report(LegId::AR).actual;
    let back = [here[0], here[1] + -0.05, here[2]];
    s.command_tips(&[LegTipCommand { leg: LegId::AR, tip: tip(back) }]).unwrap();
    for _ in 0..30 {
        s.wait_tick().unwrap();
    }
    s.command_joints(&[LegJointCommand { leg: LegId::AR, positions: stance }]).unwrap();
    for _ in 0..200 {
        s.wait_tick().unwrap();
    }
    assert!(!s.any_shutdown(), "{:?}", s.shutdowns());
    // The fixed box did not move.
    assert!((box_y(&s) + 0.03).abs() < 1e-9);
}

#[test]
fn without_the_check_a_motor_shuts_down_and_stays_off() {
    let mut s = sim("immovable_box");
    sweep(&mut s, None);
    let shut = s.shutdowns().to_vec();
    assert!(!shut.is_empty());
    let first = &shut[0];
    assert_eq!(first.leg, LegId::AR);
    assert!(first.effort_ma.abs() > s.model().motor.shutdown_ma);
    let j = first.joint.index();
    let state = s.joint_states().unwrap();
    let held = state.joints[0][j];
    assert_eq!(held.status, MotorStatus::Shutdown);
    assert_eq!(held.effort_ma, 0.0);
    // It no longer tracks: commanded to stance, the shut-down joint stays where it was.
    let stance = s.model().leg(LegId::AR).stance_joints();
    s.command_joints(&[LegJointCommand { leg: LegId::AR, positions: stance }]).unwrap();
    for _ in 0..100 {
        s.wait_tick().unwrap();
    }
    let later = s.joint_states().unwrap().joints[0][j];
    assert_eq!(later.status, MotorStatus::Shutdown);
    assert_eq!(later.position, held.position);
}

#[test]
fn standing_is_stable_and_lifting_one_side_falls_over() {
    let mut s = sim("object2_carpet");
    s.wait_tick().unwrap();
    let m = s.stability().margin_m;
    assert!(m > 0.1, "standing margin {m}");
    assert_eq!(s.stability().support_polygon.len(), 4);
    for leg in [LegId::AR, LegId::BR, LegId::CR] {
        let mut p = s.tip_report(leg).actual;
        p[2] += 0.08;
        s.command_tips(&[LegTipCommand { leg, tip: tip(p) }]).unwrap();
    }
    for _ in 0..50 {
        s.wait_tick().unwrap();
    }
    let r = s.snapshot();
    assert!(r.stability.margin_m < 0.0, "{:?}", r.stability);
    assert!(r.fallen);
}

#[test]
fn seeded_run_is_reproducible_bit_for_bit() {
    let run = |seed: u64| {
        let mut s = SimRobot::new(RobotModel::bullet(), Scenario::builtin("object1_carpet").unwrap(), seed).unwrap();
        let (peak, _) = sweep(&mut s, None);
        let frame = s.depth_frame().unwrap();
        let bits: Vec<u32> = frame.cloud.view().iter().flat_map(|p| p.map(f32::to_bits)).collect();
        (serde_json::to_string(&s.snapshot()).unwrap(), peak.to_bits(), bits)
    };
    let a = run(11);
    let b = run(11);
    assert!(a == b, "same seed, different run");
    let c = run(12);
    assert_eq!(
        a.0.replace("\"seed\":11", ""),
        c.0.replace("\"seed\":12", ""),
        "physics must not depend on the camera seed"
    );
    assert_ne!(a.2, c.2, "a different seed must give different camera noise");
}

#[test]
fn camera_sees_the_known_scene_and_the_leg_when_in_view() {
    // The box with its near face at x = 0.36 m, as the synthetic frames have it.
    let mut scenario = Scenario::builtin("object2_carpet_far").unwrap();
    scenario.camera.noise = false;
    scenario.camera.decimation = 2;
    let mut s = SimRobot::new(RobotModel::bullet(), scenario, 1).unwrap();
    let frame = s.depth_frame().unwrap();
    assert_eq!((frame.cloud.width(), frame.cloud.height()), (320, 240));
    // The mount (0.15, 0, 0) pitched 40 deg in base_link, base_link 0.25 m up: the
    // synthetic frames' VIEWPOINT, in base_footprint.
    let expected = Pose::camera_pitched_down([0.15, 0.0, 0.25], 40f64.to_radians());
    for i in 0..3 {
        assert!((frame.camera_pose.translation[i] - expected.translation[i]).abs() < 1e-9);
    }
    let pose = frame.camera_pose.to_isometry();
    let world: Vec<Point3<f64>> = frame
        .cloud
        .view()
        .iter()
        .filter(PointCloud::is_valid_point)
        .map(|p| pose * Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])))
        .collect();
    let on_box = |w: &Point3<f64>| {
        let in_y = (-0.1421..=0.0821).contains(&w.y);
        ((w.x - 0.36).abs() < 1e-4 && in_y && w.z <= 0.1151)
            || ((w.z - 0.115).abs() < 1e-4 && in_y && (0.36..=0.66).contains(&w.x))
    };
    let floor = world.iter().filter(|w| w.z.abs() < 1e-4).count();
    let boxed = world.iter().filter(|w| on_box(w)).count();
    assert_eq!(floor + boxed, world.len(), "points on neither floor nor box (the stance legs are out of view)");
    assert!(boxed > 15_000, "{boxed}");

    // Lift the front-right tip into view, in front of the box: the camera sees it there.
    let target = [0.30, -0.12, -0.12];
    s.command_tips(&[LegTipCommand { leg: LegId::AR, tip: tip(target) }]).unwrap();
    for _ in 0..150 {
        s.wait_tick().unwrap();
    }
    let actual = s.tip_report(LegId::AR).actual;
    let tip_world = Point3::new(actual[0], actual[1], actual[2] + 0.25);
    let frame = s.depth_frame().unwrap();
    let pose = frame.camera_pose.to_isometry();
    let near_tip = frame
        .cloud
        .view()
        .iter()
        .filter(PointCloud::is_valid_point)
        .map(|p| pose * Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])))
        .filter(|w| (w - tip_world).norm() < 0.03)
        .count();
    assert!(near_tip > 20, "the camera sees {near_tip} points at the lifted tip {tip_world:?}");
}

#[test]
fn bad_commands_are_refused_not_panicked() {
    let mut s = sim("object2_carpet");
    let e = s.command_tips(&[LegTipCommand { leg: LegId::AR, tip: tip([f64::NAN, 0.0, 0.0]) }]).unwrap_err();
    assert!(matches!(e, RobotError::InvalidCommand(_)), "{e}");
    let e = s.command_joints(&[LegJointCommand { leg: LegId::AL, positions: [0.0, f64::INFINITY, 0.0, 0.0, 0.0] }]);
    assert!(matches!(e, Err(RobotError::InvalidCommand(_))));
    // Unreachable: followed as far as the leg reaches, no error.
    s.command_tips(&[LegTipCommand { leg: LegId::AR, tip: tip([3.0, -3.0, 0.0]) }]).unwrap();
    for _ in 0..100 {
        s.wait_tick().unwrap();
    }
    assert!(s.tip_report(LegId::AR).actual.iter().all(|v| v.is_finite()));
}

#[test]
fn obstacle_footprint_follows_the_box() {
    let mut s = sim("object2_carpet_far");
    let fp = &s.obstacle_footprints()[0];
    let (xs, ys): (Vec<f64>, Vec<f64>) = fp.polygon.iter().map(|p| (p[0], p[1])).unzip();
    let min = |v: &[f64]| v.iter().copied().fold(f64::INFINITY, f64::min);
    let max = |v: &[f64]| v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    assert!((min(&xs) - 0.36).abs() < 2e-3 && (max(&xs) - 0.66).abs() < 2e-3);
    assert!((min(&ys) + 0.142).abs() < 2e-3 && (max(&ys) - 0.082).abs() < 2e-3);
    assert!((fp.top_m - 0.115).abs() < 2e-3);
    sweep(&mut s, None);
    let fp = &s.obstacle_footprints()[0];
    assert!(fp.polygon.iter().map(|p| p[1]).fold(f64::INFINITY, f64::min) > -0.142 + 0.1);
}

#[test]
fn push_force_follows_the_surface_friction() {
    // Sliding the same box, the tip reads more force on carpet than concrete than marble.
    let force = |name: &str| {
        let mut s = sim(name);
        sweep(&mut s, None);
        assert!(box_y(&s) > 0.05, "{name}: box at y = {}", box_y(&s));
        s.tip_report(LegId::AR).force[1].abs()
    };
    let (carpet, concrete, marble) = (force("object2_carpet"), force("object2_concrete"), force("object2_marble"));
    assert!(carpet > concrete && concrete > marble, "carpet {carpet} N, concrete {concrete} N, marble {marble} N");
    // Each near mu * m * g (0.55, 0.45, 0.30 for cardboard; legi_sim::surface).
    for (f, mu) in [(carpet, 0.55), (concrete, 0.45), (marble, 0.30)] {
        let expected = mu * 0.39 * 9.81;
        assert!((f - expected).abs() < 0.3 * expected, "{f} N vs {expected} N");
    }
}

proptest::proptest! {
    // Seeded: the same cases on every run, so a failure reproduces.
    #![proptest_config(proptest::prelude::ProptestConfig { rng_seed: proptest::test_runner::RngSeed::Fixed(1), ..proptest::prelude::ProptestConfig::with_cases(24) })]
    /// Arbitrary joint or tip targets (any float) are refused or followed, never a panic,
    /// and the reported state stays finite.
    #[test]
    fn arbitrary_commands_never_panic(
        q in proptest::array::uniform5(proptest::num::f64::ANY),
        p in proptest::array::uniform3(proptest::num::f64::ANY),
        leg in 0usize..6,
    ) {
        let leg = LegId::from_index(leg).unwrap();
        let mut s = sim("object1_carpet");
        let _ = s.command_joints(&[LegJointCommand { leg, positions: q }]);
        for _ in 0..3 {
            s.wait_tick().unwrap();
        }
        let _ = s.command_tips(&[LegTipCommand { leg, tip: tip(p) }]);
        for _ in 0..3 {
            s.wait_tick().unwrap();
        }
        let st = s.joint_states().unwrap();
        proptest::prop_assert!(st.joints.iter().flatten().all(|j| j.position.is_finite() && j.effort_ma.is_finite()));
    }
}
