//! Ray-cast D435 scenes with known truth through the whole pipeline.

// Test helpers (not `#[test]` functions, so clippy.toml's test allowance misses them) may
// unwrap: a failure there is the test failing.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::*;
use legi_core::ManualClock;
use legi_perception::{Detection, Detector, FrameReport, KeyPointSpec, NoTarget, PerceptionConfig};

fn run(scene: &Scene) -> (FrameReport, Detector) {
    let cloud = render(scene, &camera());
    let mut det = Detector::new(PerceptionConfig::default()).expect("default config is valid");
    let frame = det.detect(&cloud, &camera(), &ManualClock::new());
    (frame, det)
}

fn detection(frame: &FrameReport) -> &Detection {
    match &frame.outcome {
        Ok(d) => d,
        Err(e) => panic!("expected a detection, got {e:?}; counts {:?}", frame.counts),
    }
}

/// Centre and extents within 1 cm, yaw within 3° (unless round), key points within 1 cm.
fn assert_matches_truth(d: &Detection, shape: &Shape, check_yaw: bool) {
    let (c, e, yaw) = box_truth(shape);
    let b = &d.obstacle_box;
    for a in 0..3 {
        assert!((b.centre[a] - c[a]).abs() < 0.01, "centre {:?} vs truth {c:?}", b.centre);
        assert!((b.extents[a] - e[a]).abs() < 0.01, "extents {:?} vs truth {e:?}", b.extents);
    }
    if check_yaw {
        assert!((b.yaw - yaw).abs().to_degrees() < 3.0, "yaw {} vs truth {}", b.yaw.to_degrees(), yaw.to_degrees());
    }
    for (kp, spec) in d.key_points.iter().zip(KeyPointSpec::paper_defaults()) {
        let want = truth_point(shape, [spec.depth, spec.width, spec.height]);
        for a in 0..3 {
            assert!(
                (kp.position[a] - want[a]).abs() < 0.01,
                "key point {} {:?} vs truth {want:?}",
                kp.name,
                kp.position
            );
        }
    }
    assert!(d.ground.tilt_deg < 1.0 && d.ground.plane.offset.abs() < 0.005, "{:?}", d.ground);
}

#[test]
fn table1_box_at_the_papers_position() {
    let shape = table1_box();
    let (frame, _) = run(&Scene::new(vec![shape]));
    let d = detection(&frame);
    assert_matches_truth(d, &shape, true);
    assert_eq!(d.key_points.len(), 5);
    assert_eq!(d.key_points[4].name, "left_back_centre");
    // The raw AABB starts above the RANSAC threshold; the grounded box reaches the floor.
    assert!(d.aabb.min[2] > 0.01 && d.grounded_aabb.min[2].abs() < 0.005, "{:?} {:?}", d.aabb, d.grounded_aabb);
    assert!(frame.counts.invalid > 0 && frame.counts.invalid < frame.counts.input / 10);
}

#[test]
fn table1_cylinder_scene() {
    let shape = table1_cylinder();
    let (frame, _) = run(&Scene::new(vec![shape]));
    let d = detection(&frame);
    // A round footprint has no yaw; the detector reports 0 and the truth box is unrotated.
    assert_matches_truth(d, &shape, true);
}

#[test]
fn boxes_at_other_positions_and_yaws() {
    let shapes = [
        Shape::Box { centre: [0.52, 0.05], size: [0.300, 0.224, 0.115], yaw: 15f64.to_radians() },
        Shape::Box { centre: [0.55, -0.05], size: [0.300, 0.224, 0.115], yaw: -25f64.to_radians() },
        Shape::Box { centre: [0.45, 0.10], size: [0.20, 0.15, 0.10], yaw: 40f64.to_radians() },
        Shape::Box { centre: [0.50, -0.10], size: [0.15, 0.25, 0.14], yaw: -5f64.to_radians() },
    ];
    for shape in shapes {
        let (frame, _) = run(&Scene::new(vec![shape]));
        assert_matches_truth(detection(&frame), &shape, true);
    }
}

#[test]
fn two_obstacles_the_nearer_is_chosen() {
    let near = table1_box();
    let far = Shape::Cylinder { centre: [0.80, 0.15], radius: 0.04, height: 0.15 };
    let (frame, det) = run(&Scene::new(vec![near, far]));
    let d = detection(&frame);
    assert_eq!(frame.clusters.len(), 2);
    assert_matches_truth(d, &near, true);
    assert_eq!(det.chosen_cluster(), Some(d.cluster));

    // And the other way round: a cylinder close to the seed, a box behind it.
    let near = Shape::Cylinder { centre: [0.36, 0.12], radius: 0.0331, height: 0.1152 };
    let far = Shape::Box { centre: [0.70, -0.10], size: [0.2, 0.2, 0.12], yaw: 0.0 };
    let (frame, _) = run(&Scene::new(vec![near, far]));
    assert_eq!(frame.clusters.len(), 2);
    assert_matches_truth(detection(&frame), &near, true);
}

#[test]
fn empty_floor_is_no_obstacle() {
    let (frame, _) = run(&Scene::new(vec![]));
    assert_eq!(frame.outcome, Err(NoTarget::NoObstacle));
    assert!(frame.ground.is_some());
    assert_eq!(frame.counts.non_plane, 0, "{:?}", frame.counts);
}

#[test]
fn wall_filling_the_view_is_too_large() {
    let (frame, _) = run(&Scene::new(vec![Shape::Wall { x: 0.45 }]));
    assert!(matches!(frame.outcome, Err(NoTarget::ObstacleTooLarge { .. })), "{:?}", frame.outcome);
    // Right in front of the lens the floor is hidden: no ground plane at all.
    let (frame, _) = run(&Scene::new(vec![Shape::Wall { x: 0.22 }]));
    assert!(matches!(frame.outcome, Err(NoTarget::NoPlane { .. })), "{:?}", frame.outcome);
}

#[test]
fn thirty_percent_invalid_pixels() {
    let shape = table1_box();
    let mut scene = Scene::new(vec![shape]);
    scene.nan_fraction = 0.2;
    scene.zero_fraction = 0.1;
    let (frame, _) = run(&scene);
    let frac = frame.counts.invalid as f64 / frame.counts.input as f64;
    assert!((0.28..0.33).contains(&frac), "invalid fraction {frac}");
    assert_matches_truth(detection(&frame), &shape, true);
}

#[test]
fn low_clutter_is_stepped_over() {
    let flat = Shape::Box { centre: [0.40, 0.0], size: [0.15, 0.15, 0.03], yaw: 0.3 };
    let (frame, _) = run(&Scene::new(vec![flat]));
    assert!(matches!(frame.outcome, Err(NoTarget::OnlySteppableClutter { clusters: 1, .. })), "{:?}", frame.outcome);

    // Clutter nearer the seed than the obstacle does not hide it.
    let flat = Shape::Box { centre: [0.33, 0.15], size: [0.08, 0.08, 0.03], yaw: 0.0 };
    let obstacle = Shape::Box { centre: [0.62, -0.05], size: [0.2, 0.15, 0.12], yaw: 0.2 };
    let (frame, _) = run(&Scene::new(vec![flat, obstacle]));
    assert_eq!(frame.clusters.iter().filter(|c| c.steppable).count(), 1);
    assert_matches_truth(detection(&frame), &obstacle, true);
}

#[test]
fn noise_free_scene_is_tighter() {
    let shape = table1_box();
    let mut scene = Scene::new(vec![shape]);
    scene.noise = false;
    let (frame, _) = run(&scene);
    let d = detection(&frame);
    let (c, e, _) = box_truth(&shape);
    for a in 0..2 {
        assert!((d.obstacle_box.centre[a] - c[a]).abs() < 0.006, "{:?}", d.obstacle_box);
        assert!((d.obstacle_box.extents[a] - e[a]).abs() < 0.012);
    }
}

#[test]
fn same_frame_same_result_and_intermediates_exposed() {
    let cloud = render(&Scene::new(vec![table1_box()]), &camera());
    let mut det = Detector::new(PerceptionConfig::default()).unwrap();
    let clock = ManualClock::new();
    let a = det.detect(&cloud, &camera(), &clock);
    // A different frame in between must not leak into the next result.
    let other = render(&Scene::new(vec![table1_cylinder()]), &camera());
    let _ = det.detect(&other, &camera(), &clock);
    let b = det.detect(&cloud, &camera(), &clock);
    assert_eq!(a, b);
    assert_eq!(det.voxel_centroids().len(), a.counts.voxels);
    assert_eq!(det.ground_mask().iter().filter(|g| **g).count(), a.counts.plane_inliers);
    assert_eq!(det.non_plane_points().len(), a.counts.non_plane);
    assert_eq!(det.cluster_labels().len(), a.counts.non_plane);
    let d = detection(&a);
    assert_eq!(det.cluster_members(d.cluster).len(), d.cluster_points);
    assert_eq!(det.search_seed(), Some([0.25, 0.0, 0.0]));
    assert_eq!(det.search_radius(), Some(d.search.radius));
}

/// PCL's order (voxel grid over the whole cloud, then crop) against ours (crop, then voxel):
/// the counts agree closely and every centroid of ours has one of PCL's within a voxel.
#[test]
fn crop_then_voxel_matches_voxel_then_crop_within_a_voxel() {
    use std::collections::HashMap;
    let cloud = render(&Scene::new(vec![table1_box()]), &camera());
    let iso = camera().to_isometry();
    for unlimited_y in [false, true] {
        let mut config = PerceptionConfig::default();
        if unlimited_y {
            // Not every axis limited: the two-pass path instead of the fused one.
            config.passthrough.y = None;
        }
        let leaf = config.voxel_leaf;
        let mut cells: HashMap<[i64; 3], ([f64; 3], f64)> = HashMap::new();
        for p in &cloud.points {
            if !legi_core::PointCloud::is_valid_point(p) {
                continue;
            }
            let q = iso * nalgebra::Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            let key = [q.x, q.y, q.z].map(|v| (v / leaf).floor() as i64);
            let e = cells.entry(key).or_insert(([0.0; 3], 0.0));
            e.0[0] += q.x;
            e.0[1] += q.y;
            e.0[2] += q.z;
            e.1 += 1.0;
        }
        let pt = config.passthrough;
        let within = |v: f64, l: Option<[f64; 2]>| l.is_none_or(|[a, b]| v >= a && v <= b);
        let reference: Vec<[f64; 3]> = cells
            .values()
            .map(|(s, n)| [s[0] / n, s[1] / n, s[2] / n])
            .filter(|c| within(c[0], pt.x) && within(c[1], pt.y) && within(c[2], pt.z))
            .collect();
        let mut index: HashMap<[i64; 3], Vec<[f64; 3]>> = HashMap::new();
        for c in &reference {
            index.entry(c.map(|v| (v / leaf).floor() as i64)).or_default().push(*c);
        }
        let mut det = Detector::new(config).unwrap();
        let _ = det.detect(&cloud, &camera(), &ManualClock::new());
        let ours = det.voxel_centroids();
        let ratio = ours.len() as f64 / reference.len() as f64;
        assert!((0.98..1.02).contains(&ratio), "{} voxels vs {} (voxel, then crop)", ours.len(), reference.len());
        let mut far = 0;
        for c in ours {
            let c = c.map(f64::from);
            let k = c.map(|v| (v / leaf).floor() as i64);
            let mut best = f64::INFINITY;
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        for r in index.get(&[k[0] + dx, k[1] + dy, k[2] + dz]).into_iter().flatten() {
                            best = best
                                .min(((c[0] - r[0]).powi(2) + (c[1] - r[1]).powi(2) + (c[2] - r[2]).powi(2)).sqrt());
                        }
                    }
                }
            }
            if best > leaf * 3f64.sqrt() {
                far += 1;
            }
        }
        assert_eq!(far, 0, "centroids with no voxel-then-crop centroid within a voxel (unlimited_y = {unlimited_y})");
    }
}

/// `points` as a driver's records: x, y, z little-endian float32 at `offsets` of every
/// `stride` bytes, the other bytes filled.
fn records(points: &[[f32; 3]], layout: legi_core::PointLayout) -> Vec<u8> {
    let mut bytes = vec![0x5A; points.len() * layout.stride];
    for (r, p) in bytes.chunks_exact_mut(layout.stride).zip(points) {
        for (o, v) in layout.offsets.iter().zip(p) {
            r[*o..*o + 4].copy_from_slice(&v.to_le_bytes());
        }
    }
    bytes
}

#[test]
fn a_drivers_records_read_in_place_detect_what_the_packed_points_do() {
    use legi_core::{CloudView, PointLayout, StridedPoints};
    let cloud = render(&Scene::new(vec![table1_box()]), &camera());
    // The default config crops and voxelises in one pass; the sensor-frame one (unbounded
    // axes) crops into a copy first: both ways read the records.
    for config in [PerceptionConfig::default(), PerceptionConfig::sensor_frame()] {
        let mut det = Detector::new(config).unwrap();
        let packed = det.detect(&cloud, &camera(), &ManualClock::new());
        assert!(packed.outcome.is_ok() || packed.counts.in_workspace > 0, "{:?}", packed.counts);
        for layout in [PointLayout::XYZ_RGB, PointLayout { stride: 20, offsets: [12, 0, 4] }] {
            let bytes = records(&cloud.points, layout);
            let view = CloudView::Strided(StridedPoints::new(&bytes, layout, cloud.points.len()).unwrap());
            let strided = det.detect(view, &camera(), &ManualClock::new());
            assert_eq!(strided.outcome, packed.outcome, "{layout:?}");
            assert_eq!(strided.counts, packed.counts, "{layout:?}");
            assert_eq!(strided.clusters, packed.clusters, "{layout:?}");
        }
    }
}
