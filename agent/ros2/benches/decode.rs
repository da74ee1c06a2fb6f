//! Decode time of an ordered 640x480 `PointCloud2` (realsense2_camera's layout: x y z rgb
//! float32, 16 bytes a point) into the perception input, beside the perception pipeline on the
//! same frame, interleaved in one run; JSON on stdout. The frame is the shared synthetic D435
//! box (`../shared/data/clouds`); without it the benchmark says so and measures nothing.
//!
//!     cargo bench -p legi-ros2 --no-default-features --bench decode

use legi_perception::{read_path, Detector, PerceptionConfig};
use legi_ros2::cdr::{decode, encode};
use legi_ros2::cloud::{from_point_cloud2, read_point_cloud2, to_point_cloud2};
use legi_ros2::msg::{Header, PointCloud2};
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
    let payload = encode(&to_point_cloud2(cloud, Header::default()));
    let Ok(mut detector) = Detector::new(PerceptionConfig::default()) else { return };
    let clock = legi_core::ManualClock::default();
    let runs = 101;
    let (mut fresh, mut dec, mut det, mut copy) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut pc = legi_core::PointCloud::default();
    let mut copied = vec![0u8; payload.len()];
    for _ in 0..runs {
        // The memory floor: the payload copied into a reused buffer, nothing decoded.
        let t = Instant::now();
        copied.copy_from_slice(&payload);
        copy.push(t.elapsed().as_secs_f64() * 1e3);
        std::hint::black_box(&copied);
        // Into a new cloud each time (its memory allocated and faulted in)...
        let t = Instant::now();
        let Ok(msg) = decode::<PointCloud2>(&payload) else { return };
        let Ok(new) = from_point_cloud2(&msg) else { return };
        fresh.push(t.elapsed().as_secs_f64() * 1e3);
        drop(new);
        // ... and into the robot's reused buffer, as its subscriber decodes a stream.
        let t = Instant::now();
        let Ok(msg) = decode::<PointCloud2>(&payload) else { return };
        if read_point_cloud2(&msg, &mut pc).is_err() {
            return;
        }
        dec.push(t.elapsed().as_secs_f64() * 1e3);
        assert_eq!(pc.points.len(), cloud.points.len());
        let t = Instant::now();
        let r = detector.detect(&pc, &pose, &clock);
        det.push(t.elapsed().as_secs_f64() * 1e3);
        assert!(r.outcome.is_ok());
    }
    let (n, d, p, c) = (median(fresh), median(dec), median(det), median(copy));
    println!(
        "{{\"cloud\": \"synthetic_d435_box.pcd {}x{}\", \"payload_bytes\": {}, \"runs\": {runs}, \"decode_new_cloud_median_ms\": {n:.4}, \"decode_median_ms\": {d:.4}, \"payload_memcpy_median_ms\": {c:.4}, \"perception_median_ms\": {p:.4}, \"decode_over_perception\": {:.3}}}",
        cloud.width,
        cloud.height,
        payload.len(),
        d / p
    );
}
