//! The camera against the analytic depth of a known scene: floor and the box's faces.

use legi_core::{PointCloud, Pose};
use legi_sim::{CameraSettings, DepthCamera, Intrinsics, Scenario, World};
use nalgebra::Point3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn camera_in_world() -> nalgebra::Isometry3<f64> {
    // The synthetic frames' pose: 0.15 m ahead of the centre, 0.25 m up, pitched 40 deg down.
    Pose::camera_pitched_down([0.15, 0.0, 0.25], 40f64.to_radians()).to_isometry()
}

#[test]
fn exact_frame_sees_floor_and_box_faces_where_they_are() {
    // Near face at x = 0.36 m, as in the synthetic frames of shared/data/clouds.
    let scenario = Scenario::builtin("object2_carpet_far").unwrap();
    let mut world = World::new(&scenario, 0.002);
    world.refresh();
    let cam = DepthCamera::new(Intrinsics::d435(), CameraSettings { noise: false, ..scenario.camera });
    let pose = camera_in_world();
    let cloud = cam.capture(&world.ray_scene(), &pose, &mut ChaCha8Rng::seed_from_u64(1));
    assert_eq!((cloud.width, cloud.height), (640, 480));
    let (mut floor, mut front, mut top) = (0usize, 0usize, 0usize);
    for p in cloud.points.iter().filter(|p| PointCloud::is_valid_point(p)) {
        let w = pose * Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        let in_y = (-0.142 - 1e-4..=0.082 + 1e-4).contains(&w.y);
        if w.z.abs() < 1e-4 {
            floor += 1;
        } else if (w.x - 0.36).abs() < 1e-4 && in_y && (0.0..=0.1151).contains(&w.z) {
            front += 1;
        } else if (w.z - 0.115).abs() < 1e-4 && in_y && (0.36..=0.66).contains(&w.x) {
            top += 1;
        } else {
            panic!("point {w:?} is on neither the floor nor the box's front or top face");
        }
    }
    // shared/data/clouds/README.md: 67,239 box and 229,219 floor pixels in the synthetic
    // frame, after 3.5 % of pixels were made invalid at random; ours has no invalid pixels.
    let keep = 1.0 - (9_206.0 + 1_536.0) / 307_200.0;
    let expect_box = 67_239.0 / keep;
    let expect_floor = 229_219.0 / keep;
    let seen_box = (front + top) as f64;
    assert!((seen_box / expect_box - 1.0).abs() < 0.01, "box pixels {seen_box} vs {expect_box}");
    assert!((floor as f64 / expect_floor - 1.0).abs() < 0.01, "floor pixels {floor} vs {expect_floor}");
    assert!(front > 0 && top > 0);
}

#[test]
fn noisy_frame_keeps_the_synthetic_frames_invalid_share() {
    // The cylinder's near side at x = 0.36 m, as in the synthetic frame it is compared with.
    let scenario = Scenario::builtin("object1_carpet_far").unwrap();
    let mut world = World::new(&scenario, 0.002);
    world.refresh();
    let cam = DepthCamera::new(Intrinsics::d435(), scenario.camera);
    let cloud = cam.capture(&world.ray_scene(), &camera_in_world(), &mut ChaCha8Rng::seed_from_u64(1));
    let nan = cloud.points.iter().filter(|p| p[2].is_nan()).count() as f64 / cloud.len() as f64;
    let zero = cloud.points.iter().filter(|p| **p == [0.0; 3]).count() as f64 / cloud.len() as f64;
    assert!((nan - 0.03).abs() < 0.002, "{nan}");
    assert!((zero - 0.005).abs() < 0.001, "{zero}");
    // The cylinder is seen: points whose world position is within its radius of its axis.
    let pose = camera_in_world();
    let on_cyl = cloud
        .points
        .iter()
        .filter(|p| PointCloud::is_valid_point(p))
        .map(|p| pose * Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])))
        .filter(|w| w.z > 0.01 && ((w.x - 0.3931).powi(2) + (w.y + 0.03).powi(2)).sqrt() < 0.0331 + 0.01)
        .count();
    // README: 12,229 cylinder pixels in the synthetic frame (same invalid share).
    assert!((on_cyl as f64 / 12_229.0 - 1.0).abs() < 0.05, "{on_cyl}");
}

#[test]
fn untouched_box_stays_put() {
    let scenario = Scenario::builtin("object2_marble").unwrap();
    let mut world = World::new(&scenario, 0.002);
    let before = world.object_states()[0].pose;
    for _ in 0..1000 {
        world.step();
    }
    let after = world.object_states()[0].pose;
    for i in 0..2 {
        assert!((after.translation[i] - before.translation[i]).abs() < 1e-3, "{before:?} -> {after:?}");
    }
    // It settles on the floor at half its height.
    assert!((after.translation[2] - 0.0575).abs() < 2e-3, "{after:?}");
}

proptest::proptest! {
    // Seeded: the same cases on every run, so a failure reproduces.
    #![proptest_config(proptest::prelude::ProptestConfig { rng_seed: proptest::test_runner::RngSeed::Fixed(1), ..proptest::prelude::ProptestConfig::with_cases(48) })]
    /// Any camera pose, finite or not, gives a frame of the right size and never panics.
    #[test]
    fn any_camera_pose_never_panics(
        t in proptest::array::uniform3(proptest::num::f64::ANY),
        q in proptest::array::uniform4(-1.0f64..1.0),
        nan in proptest::bool::ANY,
    ) {
        let scenario = Scenario::builtin("object2_carpet").unwrap();
        let mut world = World::new(&scenario, 0.002);
        world.refresh();
        let cam = DepthCamera::new(Intrinsics::d435(), CameraSettings { decimation: 16, ..scenario.camera });
        let mut pose = Pose::new(t, q).to_isometry();
        if nan {
            pose.translation.vector.x = f64::NAN;
        }
        let cloud = cam.capture(&world.ray_scene(), &pose, &mut ChaCha8Rng::seed_from_u64(1));
        proptest::prop_assert_eq!(cloud.len(), 40 * 30);
    }
}
