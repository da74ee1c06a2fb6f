//! `agent detect FILE [--config FILE] [--json]`: the perception pipeline on one cloud file, or
//! on every PointCloud2 of a ROS 2 bag's topic (`--topic`). Exit status: 0 = an obstacle to
//! manipulate (in at least one frame of a bag), 1 = a reason why there is none, 2 = bad input.

use crate::clock::WallClock;
use crate::output::emit;
use anyhow::Context;
use legi_core::Pose;
use legi_perception::{read_path, CloudFile, Detector, FrameReport, PerceptionConfig};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// `agent detect`'s arguments.
#[derive(clap::Args)]
pub struct Args {
    /// Point cloud: PCD (ascii, binary, binary_compressed) or PLY; or a ROS 2 bag (a rosbag2
    /// directory with MCAP storage, or an .mcap file) of sensor_msgs/PointCloud2.
    pub file: PathBuf,
    /// The bag's PointCloud2 topic (needed when it has several).
    #[arg(long)]
    pub topic: Option<String>,
    /// Perception config (TOML); see agent/config/perception.toml. Default: built-in defaults.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Print the whole frame as JSON.
    #[arg(long)]
    pub json: bool,
}

/// The camera pose ([`CloudFile::camera_pose`]), or what to try when there is none.
pub fn camera_pose(config: &PerceptionConfig, file: &CloudFile, path: &Path) -> anyhow::Result<Pose> {
    file.camera_pose(config).map_err(|e| {
        anyhow::anyhow!(
            "{}: {e} (for a cloud in the sensor's optical frame try --config agent/config/perception-sensor-frame.toml)",
            path.display()
        )
    })
}

#[derive(Serialize)]
struct Report<'a> {
    file: String,
    camera_pose: Pose,
    frame: &'a FrameReport,
}

fn v3(p: &[f64; 3]) -> String {
    format!("({:.4}, {:.4}, {:.4})", p[0], p[1], p[2])
}

fn human(path: &Path, frame: &FrameReport) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let c = &frame.counts;
    let _ = writeln!(s, "{}", path.display());
    let _ = writeln!(
        s,
        "  points {} (invalid {}), in workspace {}, voxels {}, ground {}, above ground {}, clusters {}",
        c.input, c.invalid, c.in_workspace, c.voxels, c.plane_inliers, c.non_plane, c.clusters
    );
    if let Some(g) = &frame.ground {
        let n = g.plane.normal;
        let _ = writeln!(
            s,
            "  ground plane {:.5} x + {:.5} y + {:.5} z + {:.5} = 0 (tilt {:.2}°, {} inliers)",
            n[0], n[1], n[2], g.plane.offset, g.tilt_deg, g.inliers
        );
    }
    for (k, cl) in frame.clusters.iter().enumerate() {
        let _ = writeln!(
            s,
            "  cluster {k}: {} voxels, top {:.3} m{}, AABB {} -> {}",
            cl.points,
            cl.top_height,
            if cl.steppable { " (steppable)" } else { "" },
            v3(&cl.aabb.min),
            v3(&cl.aabb.max)
        );
    }
    match &frame.outcome {
        Ok(d) => {
            let b = &d.obstacle_box;
            let _ = writeln!(
                s,
                "  obstacle: cluster {} ({} voxels), hit at r = {:.2} m from seed {}, nearest {:.3} m",
                d.cluster,
                d.cluster_points,
                d.search.radius,
                v3(&d.search.seed),
                d.search.nearest_distance
            );
            let _ = writeln!(s, "  raw AABB      {} -> {}", v3(&d.aabb.min), v3(&d.aabb.max));
            let _ = writeln!(
                s,
                "  obstacle box  centre {} extents (depth {:.3}, width {:.3}, height {:.3}) m, yaw {:.2}°",
                v3(&b.centre),
                b.extents[0],
                b.extents[1],
                b.extents[2],
                b.yaw.to_degrees()
            );
            for kp in &d.key_points {
                let _ = writeln!(s, "  key point {} {:<18} {}", kp.number, kp.name, v3(&kp.position));
            }
        }
        Err(why) => {
            let _ = writeln!(s, "  nothing to manipulate: {why}");
        }
    }
    let t = &frame.times_us;
    let _ = writeln!(s, "  time {:.3} ms", t.total / 1000.0);
    s
}

/// Runs Obstacle Identification once on the cloud file, with the camera pose from the config
/// or the file's VIEWPOINT, and prints the frame: stage counts, ground plane, clusters and
/// the obstacle box with its key points (the whole report with `--json`). Exit status 0 when
/// there is an obstacle to manipulate, 1 when there is none (the reason is printed); an
/// unreadable file or config, or no camera pose, is an error (the binary exits 2).
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let config = PerceptionConfig::load_or_default(args.config.as_deref())?;
    if is_bag(&args.file) {
        return run_bag(&args, config);
    }
    anyhow::ensure!(args.topic.is_none(), "--topic is for a ROS 2 bag; {} is a cloud file", args.file.display());
    let file = read_path(&args.file).with_context(|| format!("cannot load {}", args.file.display()))?;
    let pose = camera_pose(&config, &file, &args.file)?;
    let mut detector = Detector::new(config).context("bad config")?;
    let frame = detector.detect(&file.cloud, &pose, &WallClock::new());
    if args.json {
        let report = Report { file: args.file.display().to_string(), camera_pose: pose, frame: &frame };
        emit(&format!("{}\n", serde_json::to_string_pretty(&report)?))?;
    } else {
        emit(&human(&args.file, &frame))?;
    }
    Ok(if frame.outcome.is_ok() { ExitCode::SUCCESS } else { ExitCode::from(1) })
}

/// A rosbag2 directory or an MCAP file (by its magic, whatever its name).
pub fn is_bag(path: &Path) -> bool {
    if path.is_dir() {
        return true;
    }
    let mut magic = [0u8; 8];
    std::fs::File::open(path).and_then(|mut f| std::io::Read::read_exact(&mut f, &mut magic)).is_ok()
        && &magic == b"\x89MCAP0\r\n"
}

/// Where the robot's camera is in base_footprint when a bag does not say (the config's
/// `camera_pose` first): the model's mount with the body at its neutral pose.
pub fn bag_camera_pose(config: &PerceptionConfig) -> Pose {
    config
        .camera_pose
        .unwrap_or_else(|| Pose::from_isometry(&legi_kinematics::RobotModel::bullet().camera_in_footprint()))
}

fn run_bag(args: &Args, config: PerceptionConfig) -> anyhow::Result<ExitCode> {
    let clouds = legi_ros2::bag::clouds(&args.file, args.topic.as_deref())?;
    anyhow::ensure!(!clouds.is_empty(), "{}: the topic has no messages", args.file.display());
    let pose = bag_camera_pose(&config);
    let mut detector = Detector::new(config).context("bad config")?;
    let mut found = false;
    let mut reports = Vec::new();
    for (k, c) in clouds.iter().enumerate() {
        let frame = detector.detect(&c.cloud, &pose, &WallClock::new());
        found |= frame.outcome.is_ok();
        let label = format!("{} frame {k} (logged at {} ns)", args.file.display(), c.log_time_ns);
        if args.json {
            reports.push(serde_json::to_value(Report { file: label, camera_pose: pose, frame: &frame })?);
        } else {
            emit(&human(Path::new(&label), &frame))?;
        }
    }
    if args.json {
        emit(&format!("{}\n", serde_json::to_string_pretty(&reports)?))?;
    }
    Ok(if found { ExitCode::SUCCESS } else { ExitCode::from(1) })
}
