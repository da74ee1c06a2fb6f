//! `legi-bench perception [FILE...] [--json] [--runs N] [--warmup W]`: per-stage and total
//! medians of the pipeline on whole frames, single-threaded, and the same frame through the PCL
//! reference (../shared/bench/pcl) when it is built, so the ratio comes from one run.

pub mod dump;
mod pcl;

use crate::stats::Sorted;
use anyhow::Context;
use legi_agent::clock::{ThreadCpuClock, WallClock};
use legi_agent::output::emit;
use legi_core::{Clock, Pose};
use legi_perception::{read_path, Detector, FrameReport, PerceptionConfig, StageTimes};
use pcl::PclResult;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct Args {
    /// Cloud files (PCD, PLY) or ROS 2 bags (rosbag2 MCAP or .mcap: the topic's first
    /// PointCloud2). Default: the five clouds in ../shared/data/clouds.
    pub files: Vec<PathBuf>,
    /// A bag's PointCloud2 topic (needed when it has several).
    #[arg(long)]
    pub topic: Option<String>,
    /// Config for every file. Default: agent defaults for files whose VIEWPOINT places the
    /// camera (the synthetic frames), the sensor-frame config for the others.
    #[arg(long)]
    pub config: Option<PathBuf>,
    #[arg(long, default_value_t = 200)]
    pub runs: usize,
    #[arg(long, default_value_t = 10)]
    pub warmup: usize,
    /// Time base: `wall` (monotonic clock, what the PCL reference uses) or `cpu` (this
    /// thread's CPU time, which leaves out time the scheduler gave to other processes).
    #[arg(long, value_enum, default_value_t = TimeBase::Wall)]
    pub clock: TimeBase,
    /// Skip the PCL reference even when it is built.
    #[arg(long)]
    pub no_pcl: bool,
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TimeBase {
    Wall,
    Cpu,
}

#[derive(Debug, Clone, Copy, Serialize)]
struct Stat {
    median_ms: f64,
    p90_ms: f64,
    min_ms: f64,
}

/// Median and p90 by the one rule ([`crate::stats`]; PCL's p90 is the same rule, its median
/// of an even count is not: see there); NaN for no runs.
fn stat(v: Vec<f64>) -> Stat {
    let s = Sorted::new(v);
    let or_nan = |x: Option<f64>| x.unwrap_or(f64::NAN);
    Stat { median_ms: or_nan(s.median()), p90_ms: or_nan(s.quantile(0.9)), min_ms: or_nan(s.min()) }
}

#[derive(Debug, Serialize)]
struct FileResult {
    file: String,
    clock: TimeBase,
    config: String,
    runs: usize,
    warmup: usize,
    stages: Vec<(String, Stat)>,
    total: Stat,
    /// One plain pass over the cloud (calibration), same clock.
    one_pass: Stat,
    /// The last run's frame (outcome, counts).
    frame: FrameReport,
    /// Identical outcome in every timed run.
    deterministic: bool,
    pcl: Option<PclResult>,
    pcl_note: Option<String>,
    /// PCL total median / ours (each median as its own program takes it: see [`crate::stats`]).
    speedup_vs_pcl: Option<f64>,
    /// Largest difference between our raw cluster AABB and PCL's, m.
    aabb_max_diff_m: Option<f64>,
    aabb_agrees_within_1cm: Option<bool>,
}

fn shared_clouds() -> Option<PathBuf> {
    let candidates = [
        std::env::var_os("LEGI_SHARED").map(PathBuf::from),
        Some(PathBuf::from("../shared")),
        Some(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared")),
    ];
    candidates.into_iter().flatten().map(|d| d.join("data/clouds")).find(|d| d.is_dir())
}

/// The config for a file when none is given: the synthetic frames carry the camera's pose in
/// the robot frame as VIEWPOINT (non-zero translation); the PCL test frames do not.
fn auto_config(viewpoint: Option<&Pose>) -> (PerceptionConfig, &'static str) {
    match viewpoint {
        Some(p) if p.translation.iter().any(|v| *v != 0.0) => (PerceptionConfig::default(), "default (VIEWPOINT pose)"),
        _ => (PerceptionConfig::sensor_frame(), "sensor-frame"),
    }
}

fn bench_file(path: &Path, args: &Args, fixed: Option<&PerceptionConfig>) -> anyhow::Result<FileResult> {
    let bag = legi_agent::cmd::detect::is_bag(path);
    let file = if bag {
        let first = legi_ros2::bag::clouds(path, args.topic.as_deref())?.into_iter().next();
        let first = first.with_context(|| format!("{}: the topic has no frames", path.display()))?;
        legi_perception::CloudFile { cloud: first.cloud, colours: None, viewpoint: None }
    } else {
        read_path(path).with_context(|| format!("cannot load {}", path.display()))?
    };
    let (config, config_name) = match fixed {
        Some(c) => (c.clone(), args.config.as_ref().map(|p| p.display().to_string()).unwrap_or_default()),
        None if bag => (PerceptionConfig::default(), "default (the robot's camera mount)".to_string()),
        None => {
            let (c, n) = auto_config(file.viewpoint.as_ref());
            (c, n.to_string())
        }
    };
    let pose = if bag {
        legi_agent::cmd::detect::bag_camera_pose(&config)
    } else {
        file.camera_pose(&config).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?
    };
    let from_viewpoint = config.camera_pose.is_none();
    let mut det = Detector::new(config.clone()).context("bad config")?;
    let wall = WallClock::new();
    let clock: &dyn Clock = match args.clock {
        TimeBase::Wall => &wall,
        TimeBase::Cpu => &ThreadCpuClock,
    };
    for _ in 0..args.warmup {
        let _ = det.detect(&file.cloud, &pose, clock);
    }
    let mut per_stage: Vec<Vec<f64>> = vec![Vec::with_capacity(args.runs); StageTimes::NAMES.len()];
    let mut totals = Vec::with_capacity(args.runs);
    let mut last: Option<FrameReport> = None;
    let mut deterministic = true;
    for _ in 0..args.runs.max(1) {
        let f = det.detect(&file.cloud, &pose, clock);
        for (k, t) in f.times_us.stages().iter().enumerate() {
            per_stage[k].push(t / 1000.0);
        }
        totals.push(f.times_us.total / 1000.0);
        if let Some(prev) = &last {
            deterministic &= prev.outcome == f.outcome && prev.counts == f.counts;
        }
        last = Some(f);
    }
    let frame = last.context("no run")?;
    // Calibration: one plain read of the cloud (a float sum), timed the same way. Its ratio to
    // ../shared/bench's "physical floor" shows how loaded the machine was.
    let mut floor = Vec::with_capacity(args.runs.max(1));
    for _ in 0..args.runs.max(1) {
        let t0 = clock.now();
        let mut acc = [0.0f32; 3];
        for p in std::hint::black_box(&file.cloud.points) {
            for k in 0..3 {
                acc[k] += if p[k].is_finite() { p[k] } else { 0.0 };
            }
        }
        std::hint::black_box(acc);
        floor.push((clock.now() - t0) * 1000.0);
    }
    let one_pass = stat(floor);
    let stages = StageTimes::NAMES.iter().zip(per_stage).map(|(n, v)| (n.to_string(), stat(v))).collect();
    let total = stat(totals);

    let mut result = FileResult {
        file: path.display().to_string(),
        clock: args.clock,
        config: config_name,
        runs: args.runs.max(1),
        warmup: args.warmup,
        stages,
        total,
        one_pass,
        frame,
        deterministic,
        pcl: None,
        pcl_note: None,
        speedup_vs_pcl: None,
        aabb_max_diff_m: None,
        aabb_agrees_within_1cm: None,
    };
    if args.no_pcl {
        result.pcl_note = Some("skipped (--no-pcl)".into());
        return Ok(result);
    }
    if bag {
        result.pcl_note = Some("skipped: the PCL reference reads PCD files, not bags".into());
        return Ok(result);
    }
    let Some(bin) = pcl::binary() else {
        result.pcl_note = Some("not built (scripts/build-pcl-reference.sh, or set LEGI_PCL_BENCH)".into());
        return Ok(result);
    };
    match pcl::args(&config, &pose, from_viewpoint) {
        Err(why) => result.pcl_note = Some(format!("skipped: {why}")),
        Ok((a, frame)) => match pcl::run(&bin, path, &a, frame, args.runs.max(1), args.warmup) {
            Err(e) => result.pcl_note = Some(format!("failed: {e:#}")),
            Ok(p) => {
                result.speedup_vs_pcl = Some(p.total.median_ms / result.total.median_ms);
                if let (Ok(d), Some(lo), Some(hi)) = (&result.frame.outcome, p.aabb_min, p.aabb_max) {
                    let diff = (0..3)
                        .map(|k| (d.aabb.min[k] - lo[k]).abs().max((d.aabb.max[k] - hi[k]).abs()))
                        .fold(0.0, f64::max);
                    result.aabb_max_diff_m = Some(diff);
                    result.aabb_agrees_within_1cm = Some(diff <= 0.01);
                }
                result.pcl = Some(p);
            }
        },
    }
    Ok(result)
}

fn human(r: &FileResult) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{}  [config: {}; {} runs after {} warm-up; {:?} clock]",
        r.file, r.config, r.runs, r.warmup, r.clock
    );
    let _ = writeln!(s, "  {:<20} {:>10} {:>10}", "stage", "median ms", "p90 ms");
    for (n, st) in &r.stages {
        let _ = writeln!(s, "  {:<20} {:>10.4} {:>10.4}", n, st.median_ms, st.p90_ms);
    }
    let _ = writeln!(
        s,
        "  {:<20} {:>10.4} {:>10.4}   ({:.0} Hz at the median)",
        "TOTAL",
        r.total.median_ms,
        r.total.p90_ms,
        1000.0 / r.total.median_ms
    );
    let _ = writeln!(
        s,
        "  {:<20} {:>10.4} {:>10.4}   (one plain read of the cloud, for calibration)",
        "one_pass", r.one_pass.median_ms, r.one_pass.p90_ms
    );
    let c = &r.frame.counts;
    let outcome = match &r.frame.outcome {
        Ok(d) => format!(
            "obstacle: {} voxels, raw AABB ({:.4} {:.4} {:.4}) -> ({:.4} {:.4} {:.4})",
            d.cluster_points, d.aabb.min[0], d.aabb.min[1], d.aabb.min[2], d.aabb.max[0], d.aabb.max[1], d.aabb.max[2]
        ),
        Err(e) => format!("no target: {e}"),
    };
    let _ = writeln!(
        s,
        "  counts: in {} invalid {} workspace {} voxels {} ground {} above {} clusters {}; {}{}",
        c.input,
        c.invalid,
        c.in_workspace,
        c.voxels,
        c.plane_inliers,
        c.non_plane,
        c.clusters,
        outcome,
        if r.deterministic { "" } else { " (OUTCOME VARIED BETWEEN RUNS)" }
    );
    match &r.pcl {
        Some(p) => {
            let _ = writeln!(
                s,
                "  PCL reference: TOTAL median {:.3} ms (p90 {:.3}); ratio PCL/ours {:.1}x; AABB max diff {}",
                p.total.median_ms,
                p.total.p90_ms,
                r.speedup_vs_pcl.unwrap_or(f64::NAN),
                match (r.aabb_max_diff_m, r.aabb_agrees_within_1cm) {
                    (Some(d), Some(ok)) =>
                        format!("{:.4} m ({})", d, if ok { "agrees within 1 cm" } else { "DISAGREES" }),
                    _ => "n/a".into(),
                }
            );
            let _ = writeln!(s, "  PCL counts: {}", p.counts);
        }
        None => {
            let _ = writeln!(s, "  PCL reference: {}", r.pcl_note.as_deref().unwrap_or("n/a"));
        }
    }
    s
}

/// The files given, or the shared clouds (sorted) when none is.
fn cloud_files(given: &[PathBuf]) -> anyhow::Result<Vec<PathBuf>> {
    if !given.is_empty() {
        return Ok(given.to_vec());
    }
    let dir = shared_clouds().context("no FILE given and ../shared/data/clouds not found (set LEGI_SHARED)")?;
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .with_context(|| format!("cannot list {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "pcd"))
        .collect();
    files.sort();
    Ok(files)
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let fixed = args.config.as_deref().map(PerceptionConfig::load).transpose()?;
    let mut results = Vec::new();
    for f in &cloud_files(&args.files)? {
        let r = bench_file(f, &args, fixed.as_ref())?;
        if !args.json {
            emit(&format!("{}\n", human(&r)))?;
        }
        results.push(r);
    }
    if args.json {
        crate::print_json(&results)?;
    }
    Ok(ExitCode::SUCCESS)
}
