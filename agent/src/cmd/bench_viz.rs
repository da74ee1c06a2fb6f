//! `agent bench viz [--json]`: what Rerun logging costs the robot. The same seeded run (the
//! Object 2 push at 100 Hz, and perception frames) with logging off, saving to a file, serving
//! to viewers (no viewer attached), and, with --connect URL, streaming to a viewer. Reports
//! the median control-tick time (sim step + building and queueing the tick's log; ticks paced
//! at the 100 Hz control rate as the agent runs them, or back to back with --unpaced) and the
//! perception frame time (camera + detection + the frame's log, frames back to back: the
//! highest perception rate) per mode, medians over repeats run interleaved, and each mode's
//! cost against off. Build with --release.

use crate::runtime::adapt::{target_from_detection, trajectory_from_plan};
use crate::runtime::run_trajectory;
use crate::trial::{frame_viz, tick_viz};
use crate::viz::{SinkSpec, Viz, VizMsg};
use legi_core::{LegId, ManualClock, RobotIo};
use legi_kinematics::RobotModel;
use legi_legipulation::{Behaviour, PlanConfig, Planner, StartJoints};
use legi_perception::{Detector, PerceptionConfig};
use legi_sim::{Scenario, SimRobot};
use serde::Serialize;
use std::process::ExitCode;
use std::time::Instant;

#[derive(clap::Args)]
pub struct Args {
    #[arg(long, default_value_t = 5)]
    repeats: usize,
    /// Perception frames per repeat.
    #[arg(long, default_value_t = 20)]
    frames: usize,
    /// Also stream to this viewer (e.g. rerun+http://127.0.0.1:9876/proxy, from `rerun`).
    #[arg(long)]
    connect: Option<String>,
    /// Run the control ticks back to back instead of at the 100 Hz control rate (the
    /// logging thread then competes with the loop for every cycle).
    #[arg(long)]
    unpaced: bool,
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Clone, Serialize)]
pub struct ModeResult {
    pub mode: String,
    pub tick_ms_median: f64,
    pub tick_ms_p99: f64,
    pub frame_ms_median: f64,
    pub perception_rate_hz: f64,
    /// Against logging off: (mode - off) / off, %.
    pub tick_cost_pct: f64,
    pub perception_cost_pct: f64,
    pub messages_sent: u64,
    pub messages_dropped: u64,
}

#[derive(Debug, Clone, Serialize)]
pub struct VizBench {
    pub optimised: bool,
    /// Control ticks at the 100 Hz control rate (true) or back to back.
    pub paced: bool,
    pub repeats: usize,
    pub ticks_per_repeat: usize,
    pub frames_per_repeat: usize,
    pub modes: Vec<ModeResult>,
}

struct Run {
    ticks_ms: Vec<f64>,
    frames_ms: Vec<f64>,
    sent: u64,
    dropped: u64,
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn p99(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * 0.99).round() as usize]
}

fn one_run(model: &RobotModel, sinks: &[SinkSpec], frames: usize, paced: bool) -> anyhow::Result<Run> {
    let dir = std::env::temp_dir().join(format!("legi-bench-viz-{}", std::process::id()));
    let mut viz = Viz::open(sinks, "robot1", &dir, "bench.rrd", 4096)?;
    let mut robot = SimRobot::new(model.clone(), Scenario::builtin(legi_sim::DEFAULT_SCENARIO)?, 1)?;
    for _ in 0..50 {
        robot.wait_tick()?;
    }
    let mut detector = Detector::new(PerceptionConfig::default())?;
    let clock = ManualClock::default();
    let mut frames_ms = Vec::new();
    let mut detection = None;
    for k in 0..frames {
        let t = Instant::now();
        let depth = robot.depth_frame()?;
        let frame = detector.detect(&depth.cloud, &depth.camera_pose, &clock);
        if viz.is_on() {
            viz.send(VizMsg::Frame(Box::new(frame_viz(&depth, &detector, &frame, k as i64, &viz.frames))));
        }
        frames_ms.push(t.elapsed().as_secs_f64() * 1e3);
        if detection.is_none() {
            detection = frame.outcome.ok();
        }
    }
    let detection = detection.ok_or_else(|| anyhow::anyhow!("no detection in {frames} frames"))?;
    let planner = Planner::new(model, PlanConfig::default())?;
    let state = robot.joint_states()?;
    let mut start = StartJoints::stance(model);
    for leg in LegId::ALL {
        start.set(leg, state.leg_positions(leg));
    }
    let behaviour = Behaviour::builtin(crate::cmd::sim::DEFAULT_BEHAVIOUR)?;
    let plan = planner.plan_from(&behaviour, Some(&target_from_detection(&detection)), &start, &[])?;
    let trajectory = trajectory_from_plan(&plan);
    let body = crate::trial::body_outline(model);
    let mut ticks_ms = Vec::with_capacity(trajectory.rows.len());
    let period = std::time::Duration::from_secs_f64(trajectory.dt);
    let mut last = Instant::now();
    let mut next = last + period;
    run_trajectory(&mut robot, &trajectory, &mut |_| None, &mut |r: &SimRobot, t| {
        if viz.is_on() {
            viz.send(VizMsg::Tick(Box::new(tick_viz(model, &body, r, t))));
        }
        // The tick's work: the sim step and the hand-off to the logger (not the wait).
        ticks_ms.push(last.elapsed().as_secs_f64() * 1e3);
        if paced {
            if let Some(wait) = next.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
            next += period;
        }
        last = Instant::now();
    })?;
    let stats = viz.close();
    let _ = std::fs::remove_dir_all(&dir);
    Ok(Run { ticks_ms, frames_ms, sent: stats.sent, dropped: stats.dropped })
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(args.repeats > 0 && args.frames > 0, "--repeats and --frames must be at least 1");
    let model = RobotModel::bullet();
    let port = std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port();
    let save = std::env::temp_dir().join(format!("legi-bench-viz-{}.rrd", std::process::id()));
    let mut modes: Vec<(String, Vec<SinkSpec>)> = vec![
        ("off".into(), vec![]),
        ("save".into(), vec![SinkSpec::Save(Some(save.clone()))]),
        ("serve".into(), vec![SinkSpec::Serve { port, memory_limit: "256MB".into() }]),
    ];
    if let Some(url) = &args.connect {
        modes.push(("connect".into(), vec![SinkSpec::Connect(url.clone())]));
    }
    // Interleaved, so a change in the machine's load hits every mode alike.
    // Per mode: tick medians, tick p99s, frame medians (one per repeat), messages sent, dropped.
    type Acc = (Vec<f64>, Vec<f64>, Vec<f64>, u64, u64);
    let mut per_mode: Vec<Acc> = vec![(vec![], vec![], vec![], 0, 0); modes.len()];
    let mut ticks = 0;
    for _ in 0..args.repeats {
        for (i, (_, sinks)) in modes.iter().enumerate() {
            let mut r = one_run(&model, sinks, args.frames, !args.unpaced)?;
            ticks = r.ticks_ms.len();
            let e = &mut per_mode[i];
            e.0.push(median(&mut r.ticks_ms));
            e.1.push(p99(&mut r.ticks_ms));
            e.2.push(median(&mut r.frames_ms));
            e.3 += r.sent;
            e.4 += r.dropped;
        }
    }
    let _ = std::fs::remove_file(&save);
    let mut results: Vec<ModeResult> = Vec::new();
    for ((name, _), (mut t, mut tp, mut f, sent, dropped)) in modes.iter().zip(per_mode) {
        let (tick, frame) = (median(&mut t), median(&mut f));
        results.push(ModeResult {
            mode: name.clone(),
            tick_ms_median: tick,
            tick_ms_p99: median(&mut tp),
            frame_ms_median: frame,
            perception_rate_hz: 1e3 / frame,
            tick_cost_pct: 0.0,
            perception_cost_pct: 0.0,
            messages_sent: sent,
            messages_dropped: dropped,
        });
    }
    let (t0, f0) = (results[0].tick_ms_median, results[0].frame_ms_median);
    for r in &mut results {
        r.tick_cost_pct = 100.0 * (r.tick_ms_median - t0) / t0;
        r.perception_cost_pct = 100.0 * (r.frame_ms_median - f0) / f0;
    }
    let out = VizBench { optimised: !cfg!(debug_assertions), paced: !args.unpaced, repeats: args.repeats, ticks_per_repeat: ticks, frames_per_repeat: args.frames, modes: results };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!("{:<8} {:>10} {:>10} {:>10} {:>9} {:>8} {:>8} {:>8}", "mode", "tick ms", "tick p99", "frame ms", "rate Hz", "tick %", "frame %", "dropped");
        for r in &out.modes {
            println!(
                "{:<8} {:>10.3} {:>10.3} {:>10.2} {:>9.1} {:>+8.1} {:>+8.1} {:>8}",
                r.mode, r.tick_ms_median, r.tick_ms_p99, r.frame_ms_median, r.perception_rate_hz, r.tick_cost_pct, r.perception_cost_pct, r.messages_dropped
            );
        }
        if !out.optimised {
            println!("[debug build: use --release]");
        }
    }
    Ok(ExitCode::SUCCESS)
}
