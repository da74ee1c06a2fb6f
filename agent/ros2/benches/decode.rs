//! Decode time of an ordered 640x480 `PointCloud2` (realsense2_camera's layout: x y z rgb
//! float32, 16 bytes a point) into the perception input, and the perception pipeline on it,
//! both ways legi can take a frame, interleaved in one run; JSON on stdout:
//! - in place (what the ROS 2 robot does): the message checked and kept in its payload,
//!   perception reading the points there;
//! - copied: the points decoded into legi's triples in a reused buffer, perception on those.
//!
//! The frame is the shared synthetic D435 box (`../shared/data/clouds`); without it the
//! benchmark says so and measures nothing.
//!
//!     cargo bench -p legi-ros2 --no-default-features --bench decode

use legi_core::{FrameCloud, SharedBytes};
use legi_perception::{read_path, Detector, PerceptionConfig};
use legi_ros2::cdr::{decode, encode};
use legi_ros2::cloud::{frame_cloud, read_point_cloud2, to_point_cloud2};
use legi_ros2::msg::{Header, PointCloud2};
use std::sync::Arc;
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[(v.len() - 1) / 2]
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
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
    let shared: SharedBytes = Arc::new(payload.clone());
    let Ok(mut detector) = Detector::new(PerceptionConfig::default()) else { return };
    let clock = legi_core::ManualClock::default();
    let runs = 201;
    let [mut place, mut place_det, mut copy, mut copy_det, mut memcpy, mut place_sum, mut copy_sum] =
        std::array::from_fn(|_| Vec::with_capacity(runs));
    let mut pc = legi_core::PointCloud::default();
    let mut copied = vec![0u8; payload.len()];
    for _ in 0..runs {
        // The memory floor of any copy: the payload copied into a reused buffer.
        let t = Instant::now();
        copied.copy_from_slice(&payload);
        memcpy.push(ms(t));
        std::hint::black_box(&copied);
        // In place: checked and kept in the payload (a shared reference, no bytes moved).
        let t = Instant::now();
        let Ok(frame) = frame_cloud(shared.clone()) else { return };
        place.push(ms(t));
        assert!(matches!(frame, FrameCloud::Raw(_)), "realsense's layout is read in place");
        let t = Instant::now();
        let in_place = detector.detect(&frame, &pose, &clock);
        place_det.push(ms(t));
        // Copied into legi's triples, into the reused buffer a stream of frames keeps.
        let t = Instant::now();
        let Ok(msg) = decode::<PointCloud2>(&payload) else { return };
        if read_point_cloud2(&msg, &mut pc).is_err() {
            return;
        }
        copy.push(ms(t));
        let t = Instant::now();
        let on_copy = detector.detect(&pc, &pose, &clock);
        copy_det.push(ms(t));
        assert!(on_copy.outcome.is_ok());
        assert_eq!(in_place.outcome, on_copy.outcome, "the same detection either way");
        place_sum.push(place[place.len() - 1] + place_det[place_det.len() - 1]);
        copy_sum.push(copy[copy.len() - 1] + copy_det[copy_det.len() - 1]);
    }
    let (d, p) = (median(place), median(place_det));
    let (dc, pc_) = (median(copy), median(copy_det));
    let (ts, tc) = (median(place_sum), median(copy_sum));
    println!(
        "{{\"cloud\": \"synthetic_d435_box.pcd {}x{}\", \"payload_bytes\": {}, \"runs\": {runs}, \"decode_in_place_median_ms\": {d:.4}, \"perception_in_place_median_ms\": {p:.4}, \"decode_copy_median_ms\": {dc:.4}, \"perception_on_copy_median_ms\": {pc_:.4}, \"payload_memcpy_median_ms\": {:.4}, \"frame_in_place_median_ms\": {ts:.4}, \"frame_copied_median_ms\": {tc:.4}, \"in_place_over_copied\": {:.3}, \"decode_in_place_over_perception\": {:.5}}}",
        cloud.width,
        cloud.height,
        payload.len(),
        median(memcpy),
        ts / tc,
        d / p
    );
}
