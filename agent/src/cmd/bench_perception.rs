//! `agent bench perception [FILE...] [--json] [--runs N] [--warmup W]`: per-stage and total
//! medians of the pipeline on whole frames, single-threaded, and the same frame through the PCL
//! reference (../shared/bench/pcl) when it is built, so the ratio comes from one run.

use super::detect::{camera_pose, emit, perception_config as load_config};
use crate::clock::{ThreadCpuClock, WallClock};
use anyhow::Context;
use legi_core::{Clock, Pose};
use legi_perception::{read_path, Detector, FrameReport, PerceptionConfig, SeedPoint, StageTimes};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};

#[derive(clap::Args)]
pub struct Args {
    /// Cloud files. Default: the five clouds in ../shared/data/clouds.
    pub files: Vec<PathBuf>,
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

fn stat(mut v: Vec<f64>) -> Stat {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        return Stat { median_ms: f64::NAN, p90_ms: f64::NAN, min_ms: f64::NAN };
    }
    let median = if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) };
    // Same p90 rule as the PCL reference: the ceil(0.9 n)-th value.
    let p90 = v[((0.9 * n as f64).ceil() as usize).clamp(1, n) - 1];
    Stat { median_ms: median, p90_ms: p90, min_ms: v[0] }
}

#[derive(Debug, Serialize)]
struct PclResult {
    total: Stat,
    stages_median_ms: serde_json::Value,
    counts: serde_json::Value,
    /// PCL's raw cluster AABB in our robot frame.
    aabb_min: Option<[f64; 3]>,
    aabb_max: Option<[f64; 3]>,
    args: Vec<String>,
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
    /// PCL total median / ours.
    speedup_vs_pcl: Option<f64>,
    /// Largest difference between our raw cluster AABB and PCL's, m.
    aabb_max_diff_m: Option<f64>,
    aabb_agrees_within_1cm: Option<bool>,
}

fn shared_clouds() -> Option<PathBuf> {
    let candidates = [
        std::env::var_os("LEGI_SHARED").map(PathBuf::from),
        Some(PathBuf::from("../shared")),
        Some(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared")),
    ];
    candidates.into_iter().flatten().map(|d| d.join("data/clouds")).find(|d| d.is_dir())
}

fn pcl_binary() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("LEGI_PCL_BENCH") {
        return Some(PathBuf::from(p));
    }
    [
        PathBuf::from("target/pcl-reference/pcl_pipeline_bench"),
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/pcl-reference/pcl_pipeline_bench"),
    ]
    .into_iter()
    .find(|p| p.is_file())
}

/// The config for a file when none is given: the synthetic frames carry the camera's pose in
/// the robot frame as VIEWPOINT (non-zero translation); the PCL test frames do not.
fn auto_config(viewpoint: Option<&Pose>) -> (PerceptionConfig, &'static str) {
    match viewpoint {
        Some(p) if p.translation.iter().any(|v| *v != 0.0) => (PerceptionConfig::default(), "default (VIEWPOINT pose)"),
        _ => (PerceptionConfig::sensor_frame(), "sensor-frame"),
    }
}

/// How the PCL reference sees our robot frame.
enum PclFrame {
    /// It applies the PCD VIEWPOINT (`--robot-frame`), as we do.
    Robot,
    /// It stays in the optical frame; our robot frame is the level camera at the origin.
    Sensor,
}

fn is_level_camera_at_origin(p: &Pose) -> bool {
    let q = Pose::optical_to_body_level().into_inner();
    let dot = p.rotation[0] * q.w + p.rotation[1] * q.i + p.rotation[2] * q.j + p.rotation[3] * q.k;
    p.translation.iter().all(|v| v.abs() < 1e-9) && (dot.abs() - 1.0).abs() < 1e-9
}

fn fmt_pair(lo: f64, hi: f64) -> String {
    format!("{lo},{hi}")
}

/// The PCL reference's command line matching our config, or why there is none.
fn pcl_args(config: &PerceptionConfig, pose: &Pose, from_viewpoint: bool) -> Result<(Vec<String>, PclFrame), String> {
    let mut a: Vec<String> = Vec::new();
    let frame = if from_viewpoint {
        PclFrame::Robot
    } else if is_level_camera_at_origin(pose) {
        PclFrame::Sensor
    } else {
        return Err("the camera pose is neither the file's VIEWPOINT nor the level camera at the origin".into());
    };
    let pt = &config.passthrough;
    match frame {
        PclFrame::Robot => {
            a.push("--robot-frame".into());
            for (flag, lim) in [("--px", pt.x), ("--py", pt.y), ("--pz", pt.z)] {
                if let Some([lo, hi]) = lim {
                    a.extend([flag.to_string(), fmt_pair(lo, hi)]);
                }
            }
            match config.search.seed {
                SeedPoint::Point(p) => a.extend(["--seed".to_string(), format!("{},{},{}", p[0], p[1], p[2])]),
                SeedPoint::OpticalAxisOnPlane => {
                    return Err("PCL's optical-axis seed works only in the sensor frame".into())
                }
            }
        }
        PclFrame::Sensor => {
            // robot (x, y, z) = optical (z, -x, -y)
            if let Some([lo, hi]) = pt.y {
                a.extend(["--px".to_string(), fmt_pair(-hi, -lo)]);
            }
            if let Some([lo, hi]) = pt.z {
                a.extend(["--py".to_string(), fmt_pair(-hi, -lo)]);
            }
            if let Some([lo, hi]) = pt.x {
                a.extend(["--pz".to_string(), fmt_pair(lo, hi)]);
            }
            if let SeedPoint::Point(p) = config.search.seed {
                a.extend(["--seed".to_string(), format!("{},{},{}", -p[1], -p[2], p[0])]);
            }
        }
    }
    let g = &config.ground;
    let c = &config.cluster;
    let s = &config.search;
    for (flag, v) in [
        ("--leaf", config.voxel_leaf.to_string()),
        ("--sac-dist", g.distance_threshold.to_string()),
        ("--sac-iter", g.max_iterations.to_string()),
        ("--tol", c.tolerance.to_string()),
        ("--min-cluster", c.min_points.to_string()),
        ("--max-cluster", c.max_points.to_string()),
        ("--r0", s.initial_radius.to_string()),
        ("--dr", s.radius_step.to_string()),
        ("--rmax", s.max_radius.to_string()),
    ] {
        a.extend([flag.to_string(), v]);
    }
    Ok((a, frame))
}

fn as_v3(v: &serde_json::Value) -> Option<[f64; 3]> {
    let a = v.as_array()?;
    Some([a.first()?.as_f64()?, a.get(1)?.as_f64()?, a.get(2)?.as_f64()?])
}

fn run_pcl(
    bin: &Path,
    file: &Path,
    args: &[String],
    frame: PclFrame,
    runs: usize,
    warmup: usize,
) -> anyhow::Result<PclResult> {
    let out_json = std::env::temp_dir().join(format!("legi-pcl-bench-{}.json", std::process::id()));
    let mut cmd = Command::new(bin);
    cmd.arg(file)
        .args(args)
        .args(["--runs", &runs.to_string(), "--warmup", &warmup.to_string(), "--json"])
        .arg(&out_json);
    cmd.env("OMP_NUM_THREADS", "1");
    let output = cmd.output().with_context(|| format!("cannot run {}", bin.display()))?;
    if !output.status.success() {
        anyhow::bail!("{} failed: {}", bin.display(), String::from_utf8_lossy(&output.stderr));
    }
    let text = std::fs::read_to_string(&out_json).with_context(|| format!("no JSON from {}", bin.display()))?;
    let _ = std::fs::remove_file(&out_json);
    let v: serde_json::Value = serde_json::from_str(&text).context("bad JSON from the PCL reference")?;
    let t = &v["total_ms"];
    let total = Stat {
        median_ms: t["median"].as_f64().unwrap_or(f64::NAN),
        p90_ms: t["p90"].as_f64().unwrap_or(f64::NAN),
        min_ms: t["min"].as_f64().unwrap_or(f64::NAN),
    };
    let mut stages = serde_json::Map::new();
    if let Some(obj) = v["stages_ms"].as_object() {
        for (k, s) in obj {
            stages.insert(k.clone(), s["median"].clone());
        }
    }
    let chosen = v["chosen"].as_i64().unwrap_or(-1);
    let (mut amin, mut amax) = (None, None);
    if chosen >= 0 {
        if let (Some(lo), Some(hi)) = (as_v3(&v["aabb_min"]), as_v3(&v["aabb_max"])) {
            let (lo, hi) = match frame {
                PclFrame::Robot => (lo, hi),
                PclFrame::Sensor => ([lo[2], -hi[0], -hi[1]], [hi[2], -lo[0], -lo[1]]),
            };
            amin = Some(lo);
            amax = Some(hi);
        }
    }
    Ok(PclResult {
        total,
        stages_median_ms: serde_json::Value::Object(stages),
        counts: v["counts"].clone(),
        aabb_min: amin,
        aabb_max: amax,
        args: args.to_vec(),
    })
}

fn bench_file(path: &Path, args: &Args, fixed: Option<&PerceptionConfig>) -> anyhow::Result<FileResult> {
    let file = read_path(path).with_context(|| format!("cannot load {}", path.display()))?;
    let (config, config_name) = match fixed {
        Some(c) => (c.clone(), args.config.as_ref().map(|p| p.display().to_string()).unwrap_or_default()),
        None => {
            let (c, n) = auto_config(file.viewpoint.as_ref());
            (c, n.to_string())
        }
    };
    let pose = camera_pose(&config, &file, path)?;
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
    let Some(bin) = pcl_binary() else {
        result.pcl_note = Some("not built (scripts/build-pcl-reference.sh, or set LEGI_PCL_BENCH)".into());
        return Ok(result);
    };
    match pcl_args(&config, &pose, from_viewpoint) {
        Err(why) => result.pcl_note = Some(format!("skipped: {why}")),
        Ok((a, frame)) => match run_pcl(&bin, path, &a, frame, args.runs.max(1), args.warmup) {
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

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let fixed = match &args.config {
        Some(p) => Some(load_config(Some(p))?),
        None => None,
    };
    let files: Vec<PathBuf> = if args.files.is_empty() {
        let dir = shared_clouds().context("no FILE given and ../shared/data/clouds not found (set LEGI_SHARED)")?;
        let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e == "pcd"))
            .collect();
        v.sort();
        v
    } else {
        args.files.clone()
    };
    let mut results = Vec::new();
    for f in &files {
        let r = bench_file(f, &args, fixed.as_ref())?;
        if !args.json {
            emit(&format!("{}\n", human(&r)))?;
        }
        results.push(r);
    }
    if args.json {
        emit(&format!("{}\n", serde_json::to_string_pretty(&results)?))?;
    }
    Ok(ExitCode::SUCCESS)
}
