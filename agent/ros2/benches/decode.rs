//! Decode time of an ordered 640x480 `PointCloud2` (realsense2_camera's layout: x y z rgb
//! float32, 16 bytes a point) into the perception input, beside the perception pipeline on the
//! same frame, interleaved in one run; JSON on stdout. The frame is the shared synthetic D435
//! box (`../shared/data/clouds`); without it the benchmark says so and measures nothing.
//!
//!     cargo bench -p legi-ros2 --no-default-features --bench decode

use legi_perception::{read_path, Detector, PerceptionConfig};
use legi_ros2::cdr::{decode, encode};
use legi_ros2::cloud::from_point_cloud2;
use legi_ros2::msg::{Bytes, Header, PointCloud2, PointField};
use std::borrow::Cow;
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[(v.len() - 1) / 2]
}

fn main() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/clouds/synthetic_d435_box.pcd");
    let Ok(file) = read_path(&path) else {
        println!("{{\"skipped\": \"{} not found\"}}", path.display());
        return;
    };
    let Some(pose) = file.viewpoint else {
        println!("{{\"skipped\": \"no VIEWPOINT in {}\"}}", path.display());
        return;
    };
    let cloud = &file.cloud;
    let mut data = Vec::with_capacity(cloud.points.len() * 16);
    for p in &cloud.points {
        for v in p {
            data.extend_from_slice(&v.to_le_bytes());
        }
        data.extend_from_slice(&0x0080_8080u32.to_le_bytes());
    }
    let fields = ["x", "y", "z", "rgb"]
        .iter()
        .enumerate()
        .map(|(i, n)| PointField { name: (*n).into(), offset: 4 * i as u32, datatype: PointField::FLOAT32, count: 1 })
        .collect();
    let payload = encode(&PointCloud2 {
        header: Header::default(),
        height: cloud.height,
        width: cloud.width,
        fields,
        is_bigendian: false,
        point_step: 16,
        row_step: 16 * cloud.width,
        data: Bytes(Cow::Owned(data)),
        is_dense: false,
    });
    let Ok(mut detector) = Detector::new(PerceptionConfig::default()) else { return };
    let clock = legi_core::ManualClock::default();
    let runs = 101;
    let (mut dec, mut det) = (Vec::new(), Vec::new());
    for _ in 0..runs {
        let t = Instant::now();
        let Ok(msg) = decode::<PointCloud2>(&payload) else { return };
        let Ok(pc) = from_point_cloud2(&msg) else { return };
        dec.push(t.elapsed().as_secs_f64() * 1e3);
        assert_eq!(pc.points.len(), cloud.points.len());
        let t = Instant::now();
        let r = detector.detect(&pc, &pose, &clock);
        det.push(t.elapsed().as_secs_f64() * 1e3);
        assert!(r.outcome.is_ok());
    }
    let (d, p) = (median(dec), median(det));
    println!(
        "{{\"cloud\": \"synthetic_d435_box.pcd {}x{}\", \"payload_bytes\": {}, \"runs\": {runs}, \"decode_median_ms\": {d:.4}, \"perception_median_ms\": {p:.4}, \"decode_over_perception\": {:.3}}}",
        cloud.width,
        cloud.height,
        payload.len(),
        d / p
    );
}
