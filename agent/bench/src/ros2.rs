//! The ROS 2 camera path: an ordered 640x480 `PointCloud2` (as realsense2_camera publishes
//! it: x y z rgb float32, 16 bytes a point) into the perception input, both ways legi can take
//! it (kept in its payload and read there, as the ROS 2 robot does; or decoded into legi's
//! triples), measured side by side with perception on it; and frame-in to detection-out on
//! loopback Zenoh (a put on one session, the other doing the robot's work in its subscriber).

use crate::stats::Quantiles;
use legi_core::RobotIo;
use legi_link::{Role, ZenohOptions};
use legi_perception::{Detector, PerceptionConfig};
use legi_ros2::cdr::{decode, encode};
use legi_ros2::cloud::{frame_cloud, from_point_cloud2, to_point_cloud2};
use legi_ros2::msg::{Header, PointCloud2};
use legi_ros2::robot::shared_payload;
use serde::Serialize;
use std::process::ExitCode;
use std::sync::mpsc;
use std::time::{Duration, Instant};
use zenoh::Wait;

#[derive(clap::Args)]
pub struct Args {
    /// Decode and detect runs, interleaved.
    #[arg(long, default_value_t = 50)]
    pub runs: usize,
    /// Frames sent over loopback Zenoh.
    #[arg(long, default_value_t = 30)]
    pub frames: usize,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct Report {
    cloud: String,
    payload_bytes: usize,
    /// Checked and kept in the payload (the ROS 2 robot's way).
    decode_in_place_ms: Quantiles,
    detect_in_place_ms: Quantiles,
    /// Decoded into legi's triples.
    decode_copy_ms: Quantiles,
    detect_on_copy_ms: Quantiles,
    /// Median in-place decode over median in-place detect, measured in the same run.
    decode_over_detect: f64,
    /// The robot's way: the payload shared (joined first when it came in pieces), read in place.
    loopback_frame_to_detection_ms: Quantiles,
    /// Pieces the loopback samples' payloads came in (zenoh hands a fragmented message over as
    /// its fragments; the robot then joins them once).
    loopback_payload_slices: Quantiles,
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(args.runs > 0 && args.frames > 0, "--runs and --frames must be at least 1");
    // The simulated D435 at full resolution, on the Table 1 box.
    let model = legi_kinematics::RobotModel::bullet();
    let mut scenario = legi_sim::Scenario::builtin("object2_carpet")?;
    scenario.camera.decimation = 1;
    let frame = legi_sim::SimRobot::new(model, scenario, 1)?.depth_frame()?;
    let payload = encode(&to_point_cloud2(&frame.cloud.to_points(), Header::default()));
    let mut detector = Detector::new(PerceptionConfig::default())?;
    let clock = legi_agent::clock::WallClock::new();
    let shared: legi_core::SharedBytes = std::sync::Arc::new(payload.clone());
    let [mut dec, mut det, mut dec_copy, mut det_copy] = std::array::from_fn(|_| Vec::new());
    for _ in 0..args.runs {
        let t = Instant::now();
        let cloud = frame_cloud(shared.clone())?;
        dec.push(ms(t.elapsed()));
        let t = Instant::now();
        let r = detector.detect(&cloud, &frame.camera_pose, &clock);
        det.push(ms(t.elapsed()));
        anyhow::ensure!(r.outcome.is_ok(), "the frame has no obstacle: {:?}", r.outcome.err());
        let t = Instant::now();
        let copied = from_point_cloud2(&decode::<PointCloud2>(&payload)?)?;
        dec_copy.push(ms(t.elapsed()));
        let t = Instant::now();
        let c = detector.detect(&copied, &frame.camera_pose, &clock);
        det_copy.push(ms(t.elapsed()));
        anyhow::ensure!(c.outcome == r.outcome, "in place and copied detect differently");
    }
    let q = |v: Vec<f64>| Quantiles::of(v).ok_or_else(|| anyhow::anyhow!("no runs"));
    let (decode_in_place_ms, detect_in_place_ms) = (q(dec)?, q(det)?);
    let (decode_copy_ms, detect_on_copy_ms) = (q(dec_copy)?, q(det_copy)?);

    // Loopback: one session listens, the other connects and does the robot's work per sample.
    let port = legi_fleet_tests::try_free_port()?;
    // Sessions that take a camera frame, as the ROS 2 robot's does.
    let camera =
        |o: ZenohOptions| ZenohOptions { max_message_bytes: Some(legi_ros2::robot::ROS_MAX_MESSAGE_BYTES), ..o };
    let a = zenoh::open(camera(ZenohOptions::loopback(Some(port), &[])).to_config(Role::Peer)?)
        .wait()
        .map_err(anyhow::Error::msg)?;
    let b = zenoh::open(camera(ZenohOptions::loopback(None, &[port])).to_config(Role::Peer)?)
        .wait()
        .map_err(anyhow::Error::msg)?;
    let (tx, rx) = mpsc::channel::<(Instant, usize)>();
    let pose = frame.camera_pose;
    let sub_detector = std::sync::Mutex::new(Detector::new(PerceptionConfig::default())?);
    let key = "0/camera/camera/depth/color/points/sensor_msgs::msg::dds_::PointCloud2_/bench";
    let _sub = b
        .declare_subscriber(key)
        .callback(move |s| {
            let slices = s.payload().slices().count();
            let Ok(cloud) = frame_cloud(shared_payload(s.payload())) else { return };
            let Ok(mut d) = sub_detector.lock() else { return };
            let _ = d.detect(&cloud, &pose, &legi_core::ManualClock::default());
            let _ = tx.send((Instant::now(), slices));
        })
        .wait()
        .map_err(anyhow::Error::msg)?;
    let publisher = a.declare_publisher(key).wait().map_err(anyhow::Error::msg)?;
    // A put right after the declarations can be lost: let the routes settle.
    std::thread::sleep(Duration::from_millis(500));
    let (mut e2e, mut pieces) = (Vec::new(), Vec::new());
    for _ in 0..args.frames {
        let t = Instant::now();
        publisher.put(payload.clone()).wait().map_err(anyhow::Error::msg)?;
        if let Ok((done, slices)) = rx.recv_timeout(Duration::from_secs(5)) {
            e2e.push(ms(done - t));
            pieces.push(slices as f64);
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let loopback = Quantiles::of(e2e).ok_or_else(|| anyhow::anyhow!("no frame came through loopback"))?;
    let report = Report {
        cloud: format!("simulated D435 {}x{}, object2_carpet", frame.cloud.width(), frame.cloud.height()),
        payload_bytes: payload.len(),
        decode_over_detect: decode_in_place_ms.median / detect_in_place_ms.median,
        decode_in_place_ms,
        detect_in_place_ms,
        decode_copy_ms,
        detect_on_copy_ms,
        loopback_frame_to_detection_ms: loopback,
        loopback_payload_slices: q(pieces)?,
    };
    if args.json {
        crate::print_json(&report)?;
    } else {
        println!(
            "{}: {} bytes; in place: decode median {:.4} ms, detect median {:.3} ms (decode/detect {:.4}); copied: decode {:.3} ms, detect {:.3} ms; loopback frame -> detection median {:.2} ms ({} frames)",
            report.cloud,
            report.payload_bytes,
            report.decode_in_place_ms.median,
            report.detect_in_place_ms.median,
            report.decode_over_detect,
            report.decode_copy_ms.median,
            report.detect_on_copy_ms.median,
            report.loopback_frame_to_detection_ms.median,
            report.loopback_frame_to_detection_ms.runs
        );
    }
    Ok(ExitCode::SUCCESS)
}
