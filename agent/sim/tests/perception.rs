//! The simulated camera's frames through the agent's perception pipeline: the detection the
//! pipeline expects for a known scene, and for the scene after a push.

// Test helpers (not `#[test]` functions, so clippy.toml's test allowance misses them) may
// unwrap: a failure there is the test failing.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use legi_core::{LegId, LegTipCommand, ManualClock, Pose, RobotIo};
use legi_kinematics::RobotModel;
use legi_perception::{Detection, Detector, PerceptionConfig};
use legi_sim::{ObjectShape, Scenario, SimRobot};

fn detect(s: &mut SimRobot) -> Detection {
    let frame = s.depth_frame().unwrap();
    let mut det = Detector::new(PerceptionConfig::default()).unwrap();
    let out = det.detect(&frame.cloud, &frame.camera_pose, &ManualClock::new());
    match out.outcome {
        Ok(d) => d,
        Err(e) => panic!("no detection: {e:?}; counts {:?}", out.counts),
    }
}

/// Centre within 1 cm of the physics pose, footprint extents within 1 cm of the object's.
fn assert_box(d: &Detection, centre: [f64; 3], extents: [f64; 3]) {
    let b = &d.obstacle_box;
    for a in 0..3 {
        assert!((b.centre[a] - centre[a]).abs() < 0.01, "centre {:?} vs {centre:?}", b.centre);
        assert!((b.extents[a] - extents[a]).abs() < 0.01, "extents {:?} vs {extents:?}", b.extents);
    }
}

#[test]
fn table1_box_is_detected_where_it_stands() {
    // Table 1's location read as the box's centre: its near 9 cm stand under the body's front
    // (below its underside); the camera still sees the whole box's top and front.
    let mut s = SimRobot::new(RobotModel::bullet(), Scenario::builtin("object2_carpet").unwrap(), 3).unwrap();
    let d = detect(&mut s);
    assert_box(&d, [0.36, -0.03, 0.0575], [0.300, 0.224, 0.115]);
    assert_eq!(d.key_points.len(), 5);
    assert!(d.obstacle_box.yaw.abs().to_degrees() < 3.0);
    // The earlier reading (near face at 0.36 m), kept as the _far variant.
    let mut s = SimRobot::new(RobotModel::bullet(), Scenario::builtin("object2_carpet_far").unwrap(), 3).unwrap();
    let d = detect(&mut s);
    assert_box(&d, [0.51, -0.03, 0.0575], [0.300, 0.224, 0.115]);
    assert_eq!(d.key_points.len(), 5);
    assert!(d.obstacle_box.yaw.abs().to_degrees() < 3.0);
}

#[test]
fn table1_cylinder_is_detected() {
    let mut s = SimRobot::new(RobotModel::bullet(), Scenario::builtin("object1_carpet").unwrap(), 3).unwrap();
    let d = detect(&mut s);
    let b = &d.obstacle_box;
    assert!((b.centre[0] - 0.36).abs() < 0.01 && (b.centre[1] + 0.03).abs() < 0.01, "{b:?}");
    assert!((b.extents[2] - 0.1152).abs() < 0.01, "{b:?}");
}

#[test]
fn yawed_box_from_a_scenario_is_detected_with_its_yaw() {
    let mut sc = Scenario::builtin("object2_carpet").unwrap();
    sc.objects[0].yaw_rad = 15f64.to_radians();
    sc.objects[0].centre_m = [0.53, 0.0];
    let mut s = SimRobot::new(RobotModel::bullet(), sc, 3).unwrap();
    let d = detect(&mut s);
    assert_box(&d, [0.53, 0.0, 0.0575], [0.300, 0.224, 0.115]);
    assert!((d.obstacle_box.yaw.to_degrees() - 15.0).abs() < 3.0, "yaw {}", d.obstacle_box.yaw.to_degrees());
}

#[test]
fn after_a_push_the_camera_sees_the_box_where_physics_put_it() {
    let mut s = SimRobot::new(RobotModel::bullet(), Scenario::builtin("object2_carpet").unwrap(), 3).unwrap();
    let start = s.tip_report(LegId::AR).actual;
    let path = [
        start,
        [0.35, -0.25, -0.10],
        [0.48, -0.19, -0.10],
        [0.48, -0.19, -0.21],
        [0.48, -0.05, -0.21],
        [0.48, -0.05, -0.10],
        [0.35, -0.30, -0.10],
    ];
    for w in path.windows(2) {
        for k in 1..=120 {
            let f = f64::from(k) / 120.0;
            let p = std::array::from_fn(|i| w[0][i] + (w[1][i] - w[0][i]) * f);
            s.command_tips(&[LegTipCommand { leg: LegId::AR, tip: Pose::new(p, [1.0, 0.0, 0.0, 0.0]) }]).unwrap();
            s.wait_tick().unwrap();
        }
    }
    let truth = s.object_states()[0].pose;
    assert!(truth.translation[1] > 0.03, "the box was not pushed: {truth:?}");
    let ObjectShape::Box { length_m, width_m, height_m } = s.scenario().objects[0].shape else { panic!() };
    let d = detect(&mut s);
    let yaw = {
        let q = truth.to_isometry().rotation;
        q.euler_angles().2
    };
    // A box is the same box turned by 90 degrees: compare extents as the detector orders them.
    let (depth, width) =
        if yaw.abs() > std::f64::consts::FRAC_PI_4 { (width_m, length_m) } else { (length_m, width_m) };
    assert_box(&d, truth.translation, [depth, width, height_m]);
}
