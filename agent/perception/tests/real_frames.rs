//! The five frames in ../shared/data/clouds against the figures in its README and the PCL
//! reference results in ../shared/bench/README.md ("What the pipeline found"). Skipped, with a
//! message, where ../shared is absent.

mod common;

use legi_core::ManualClock;
use legi_perception::{read_path, Detector, PerceptionConfig};

/// (file, points, finite points, exact (0,0,0) points) from the clouds README.
const FILES: [(&str, usize, usize, usize); 5] = [
    ("synthetic_d435_box.pcd", 307_200, 297_994, 1_536),
    ("synthetic_d435_cylinder.pcd", 307_200, 297_994, 1_536),
    ("table_scene_mug_stereo_textured.pcd", 307_200, 209_280, 0),
    ("milk_cartoon_all_small_clorox.pcd", 307_200, 241_407, 0),
    ("frame_20121214T142255.814212.pcd", 307_200, 271_575, 0),
];

#[test]
fn pcd_reader_matches_the_readme_counts() {
    let Some(shared) = common::shared_dir("pcd_reader_matches_the_readme_counts") else { return };
    for (name, points, finite, zero) in FILES {
        let f = read_path(&shared.join("data/clouds").join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!((f.cloud.width, f.cloud.height), (640, 480), "{name}");
        assert_eq!(f.cloud.len(), points, "{name}");
        let fin = f.cloud.points.iter().filter(|p| p.iter().all(|v| v.is_finite())).count();
        assert_eq!(fin, finite, "{name}");
        let zeros = f.cloud.points.iter().filter(|p| **p == [0.0; 3]).count();
        assert_eq!(zeros, zero, "{name}");
        let synthetic = name.starts_with("synthetic");
        assert_eq!(f.colours.is_some(), !synthetic, "{name}: rgba kept as colour");
        if synthetic {
            let vp = f.viewpoint.expect("synthetic frames carry their camera pose");
            let want = common::camera();
            for a in 0..3 {
                assert!((vp.translation[a] - want.translation[a]).abs() < 1e-6);
            }
        }
    }
}

fn to_robot_aabb(smin: [f64; 3], smax: [f64; 3]) -> ([f64; 3], [f64; 3]) {
    // Sensor-frame config: robot = (z, -x, -y) of the optical frame.
    ([smin[2], -smax[0], -smax[1]], [smax[2], -smin[0], -smin[1]])
}

fn to_robot_plane(n: [f64; 3], d: f64) -> ([f64; 3], f64) {
    let r = [n[2], -n[0], -n[1]];
    if r[2] < 0.0 {
        (r.map(|v| -v), -d)
    } else {
        (r, d)
    }
}

struct Reference {
    file: &'static str,
    sensor_frame: bool,
    plane: [f64; 4],
    inliers: usize,
    chosen_size: usize,
    aabb: ([f64; 3], [f64; 3]),
}

const REFERENCE: [Reference; 5] = [
    Reference {
        file: "synthetic_d435_box.pcd",
        sensor_frame: false,
        plane: [0.00061, 0.00010, 1.0, -0.00048],
        inliers: 5738,
        chosen_size: 1196,
        aabb: ([0.3580, -0.1417, 0.0153], [0.6631, 0.0815, 0.1155]),
    },
    Reference {
        file: "synthetic_d435_cylinder.pcd",
        sensor_frame: false,
        plane: [-0.00007, 0.00001, 1.0, 0.00004],
        inliers: 9243,
        chosen_size: 226,
        aabb: ([0.3581, -0.0619, 0.0151], [0.4309, 0.0031, 0.1161]),
    },
    Reference {
        file: "table_scene_mug_stereo_textured.pcd",
        sensor_frame: true,
        plane: [0.01540, -0.83816, -0.54520, 0.52813],
        inliers: 2417,
        chosen_size: 266,
        aabb: ([0.0079, 0.0087, 0.7147], [0.1377, 0.1163, 0.8027]),
    },
    Reference {
        file: "milk_cartoon_all_small_clorox.pcd",
        sensor_frame: true,
        plane: [0.00570, -0.82199, -0.56947, 0.46399],
        inliers: 12598,
        chosen_size: 694,
        aabb: ([-0.1401, -0.2618, 0.7156], [0.0120, -0.0243, 0.8710]),
    },
    Reference {
        file: "frame_20121214T142255.814212.pcd",
        sensor_frame: true,
        plane: [-0.07090, 0.69215, 0.71827, -0.71448],
        inliers: 14171,
        chosen_size: 866,
        aabb: ([0.0983, -0.1126, 0.8246], [0.3024, 0.1228, 1.0045]),
    },
];

#[test]
fn plane_and_object_match_the_pcl_reference() {
    let Some(shared) = common::shared_dir("plane_and_object_match_the_pcl_reference") else { return };
    let mut failures = Vec::new();
    for r in &REFERENCE {
        let f = read_path(&shared.join("data/clouds").join(r.file)).unwrap();
        let config = if r.sensor_frame { PerceptionConfig::sensor_frame() } else { PerceptionConfig::default() };
        let pose = config.camera_pose.or(f.viewpoint).expect("a camera pose");
        let mut det = Detector::new(config).unwrap();
        let frame = det.detect(&f.cloud, &pose, &ManualClock::new());
        let d = match &frame.outcome {
            Ok(d) => d,
            Err(e) => {
                failures.push(format!("{}: {e:?} {:?}", r.file, frame.counts));
                continue;
            }
        };
        let (n, off) = if r.sensor_frame {
            to_robot_plane([r.plane[0], r.plane[1], r.plane[2]], r.plane[3])
        } else {
            ([r.plane[0], r.plane[1], r.plane[2]], r.plane[3])
        };
        let got = d.ground.plane;
        let dot: f64 = (0..3).map(|a| got.normal[a] * n[a]).sum();
        let angle = dot.clamp(-1.0, 1.0).acos().to_degrees();
        let (amin, amax) = if r.sensor_frame { to_robot_aabb(r.aabb.0, r.aabb.1) } else { r.aabb };
        let inlier_ratio = d.ground.inliers as f64 / r.inliers as f64;
        let size_ratio = d.cluster_points as f64 / r.chosen_size as f64;
        let aabb_err =
            (0..3).map(|a| (d.aabb.min[a] - amin[a]).abs().max((d.aabb.max[a] - amax[a]).abs())).fold(0.0, f64::max);
        println!(
            "{}: plane angle {angle:.2}° offset {:.4} vs {off:.4}; inliers {} vs {} ({inlier_ratio:.3}); chosen {} vs {} ({size_ratio:.3}); AABB max error {aabb_err:.4} m",
            r.file, got.offset, d.ground.inliers, r.inliers, d.cluster_points, r.chosen_size
        );
        if angle > 2.0 || (got.offset - off).abs() > 0.02 {
            failures.push(format!("{}: plane {got:?} vs {n:?} {off}", r.file));
        }
        if !(0.95..1.05).contains(&inlier_ratio) {
            failures.push(format!("{}: {} inliers vs {}", r.file, d.ground.inliers, r.inliers));
        }
        if !(0.95..1.05).contains(&size_ratio) {
            failures.push(format!("{}: chosen cluster {} points vs {}", r.file, d.cluster_points, r.chosen_size));
        }
        if aabb_err > 0.02 {
            failures.push(format!("{}: AABB {:?} vs {amin:?} {amax:?}", r.file, d.aabb));
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}

/// The two synthetic files against the ground truth their README states.
#[test]
fn synthetic_files_match_their_ground_truth() {
    let Some(shared) = common::shared_dir("synthetic_files_match_their_ground_truth") else { return };
    for (name, shape) in
        [("synthetic_d435_box.pcd", common::table1_box()), ("synthetic_d435_cylinder.pcd", common::table1_cylinder())]
    {
        let f = read_path(&shared.join("data/clouds").join(name)).unwrap();
        let mut det = Detector::new(PerceptionConfig::default()).unwrap();
        let frame = det.detect(&f.cloud, &f.viewpoint.unwrap(), &ManualClock::new());
        let d = frame.outcome.as_ref().unwrap_or_else(|e| panic!("{name}: {e:?}"));
        let (c, e, yaw) = common::box_truth(&shape);
        let b = &d.obstacle_box;
        for a in 0..3 {
            assert!((b.centre[a] - c[a]).abs() < 0.01, "{name}: centre {:?} vs {c:?}", b.centre);
            assert!((b.extents[a] - e[a]).abs() < 0.01, "{name}: extents {:?} vs {e:?}", b.extents);
        }
        assert!((b.yaw - yaw).abs().to_degrees() < 3.0, "{name}: yaw {}", b.yaw.to_degrees());
        for (kp, spec) in d.key_points.iter().zip(legi_perception::KeyPointSpec::paper_defaults()) {
            let want = common::truth_point(&shape, [spec.depth, spec.width, spec.height]);
            for a in 0..3 {
                assert!((kp.position[a] - want[a]).abs() < 0.01, "{name}: {} {:?} vs {want:?}", kp.name, kp.position);
            }
        }
    }
}
