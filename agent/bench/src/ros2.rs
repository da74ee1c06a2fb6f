//! The ROS 2 camera path: decoding an ordered 640x480 `PointCloud2` (as realsense2_camera
//! publishes it: x y z rgb float32, 16 bytes a point) into the perception input, measured
//! side by side with perception on the same frame; and frame-in to detection-out on loopback
//! Zenoh (a put on one session, the other decoding and detecting in its subscriber).

use crate::stats::Quantiles;
use legi_core::RobotIo;
use legi_link::{Role, ZenohOptions};
use legi_perception::{Detector, PerceptionConfig};
use legi_ros2::cdr::{decode, encode};
use legi_ros2::cloud::{from_point_cloud2, to_point_cloud2};
use legi_ros2::msg::{Header, PointCloud2};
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
    decode_ms: Quantiles,
    detect_ms: Quantiles,
    /// Median decode over median detect, measured in the same run.
    decode_over_detect: f64,
    loopback_frame_to_detection_ms: Quantiles,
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
    let payload = encode(&to_point_cloud2(&frame.cloud, Header::default()));
    let mut detector = Detector::new(PerceptionConfig::default())?;
    let clock = legi_agent::clock::WallClock::new();
    let (mut dec, mut det) = (Vec::new(), Vec::new());
    for _ in 0..args.runs {
        let t = Instant::now();
        let cloud = from_point_cloud2(&decode::<PointCloud2>(&payload)?)?;
        dec.push(ms(t.elapsed()));
        let t = Instant::now();
        let r = detector.detect(&cloud, &frame.camera_pose, &clock);
        det.push(ms(t.elapsed()));
        anyhow::ensure!(r.outcome.is_ok(), "the frame has no obstacle: {:?}", r.outcome.err());
    }
    let decode_ms = Quantiles::of(dec).ok_or_else(|| anyhow::anyhow!("no runs"))?;
    let detect_ms = Quantiles::of(det).ok_or_else(|| anyhow::anyhow!("no runs"))?;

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
    let (tx, rx) = mpsc::channel::<Instant>();
    let pose = frame.camera_pose;
    let sub_detector = std::sync::Mutex::new(Detector::new(PerceptionConfig::default())?);
    let key = "0/camera/camera/depth/color/points/sensor_msgs::msg::dds_::PointCloud2_/bench";
    let _sub = b
        .declare_subscriber(key)
        .callback(move |s| {
            let bytes = s.payload().to_bytes();
            let Ok(msg) = decode::<PointCloud2>(&bytes) else { return };
            let Ok(cloud) = from_point_cloud2(&msg) else { return };
            let Ok(mut d) = sub_detector.lock() else { return };
            let _ = d.detect(&cloud, &pose, &legi_core::ManualClock::default());
            let _ = tx.send(Instant::now());
        })
        .wait()
        .map_err(anyhow::Error::msg)?;
    let publisher = a.declare_publisher(key).wait().map_err(anyhow::Error::msg)?;
    // A put right after the declarations can be lost: let the routes settle.
    std::thread::sleep(Duration::from_millis(500));
    let mut e2e = Vec::new();
    for _ in 0..args.frames {
        let t = Instant::now();
        publisher.put(payload.clone()).wait().map_err(anyhow::Error::msg)?;
        if let Ok(done) = rx.recv_timeout(Duration::from_secs(5)) {
            e2e.push(ms(done - t));
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let loopback = Quantiles::of(e2e).ok_or_else(|| anyhow::anyhow!("no frame came through loopback"))?;
    let report = Report {
        cloud: format!("simulated D435 {}x{}, object2_carpet", frame.cloud.width, frame.cloud.height),
        payload_bytes: payload.len(),
        decode_over_detect: decode_ms.median / detect_ms.median,
        decode_ms,
        detect_ms,
        loopback_frame_to_detection_ms: loopback,
    };
    if args.json {
        crate::print_json(&report)?;
    } else {
        println!(
            "{}: {} bytes; decode median {:.3} ms, detect median {:.3} ms (decode/detect {:.2}); loopback frame -> detection median {:.2} ms ({} frames)",
            report.cloud,
            report.payload_bytes,
            report.decode_ms.median,
            report.detect_ms.median,
            report.decode_over_detect,
            report.loopback_frame_to_detection_ms.median,
            report.loopback_frame_to_detection_ms.runs
        );
    }
    Ok(ExitCode::SUCCESS)
}
