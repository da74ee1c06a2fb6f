//! `legi-bench sim [--json]`: how fast the simulator runs, simulated seconds per wall-clock
//! second for one robot doing the scripted Object 2 push, camera included. A benchmark, not a
//! test: it reports what it measured (medians over repeats) and asserts nothing. Build with
//! --release.

use crate::stats::median;
use legi_core::{LegId, LegTipCommand, Pose, RobotIo};
use legi_kinematics::RobotModel;
use legi_sim::{Scenario, SimError, SimRobot};
use serde::Serialize;
use std::process::ExitCode;
use std::time::Instant;

#[derive(clap::Args)]
pub struct Args {
    /// Built-in scenario.
    #[arg(long, default_value = "object2_carpet")]
    pub scenario: String,
    /// Simulated seconds per repeat.
    #[arg(long, default_value_t = 6.0)]
    pub seconds: f64,
    /// Depth frames per simulated second (0 = camera off).
    #[arg(long, default_value_t = 15.0)]
    pub camera_hz: f64,
    /// Keep every n-th pixel (1 = 640x480).
    #[arg(long, default_value_t = 1)]
    pub decimation: u32,
    #[arg(long, default_value_t = 5)]
    pub repeats: usize,
    #[arg(long)]
    pub model: Option<std::path::PathBuf>,
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SimBenchConfig {
    /// Built-in scenario name.
    pub scenario: String,
    /// Simulated time per repeat, s (the scripted push takes 6 s; the leg then holds).
    pub sim_seconds: f64,
    /// Depth frames per simulated second (0 = no camera).
    pub camera_hz: f64,
    /// Camera decimation (1 = full 640x480).
    pub decimation: u32,
    pub repeats: usize,
    pub seed: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SimBenchReport {
    pub config: SimBenchConfig,
    /// Simulated seconds per wall second, median over repeats (> 1 = faster than real time).
    pub median_realtime_factor: f64,
    pub min_realtime_factor: f64,
    pub max_realtime_factor: f64,
    /// Wall time of one control tick (physics substeps, tips, efforts, stability), median, us.
    pub median_tick_us: f64,
    /// Wall time of one tip command (the inverse kinematics), median and max, us.
    pub median_command_us: f64,
    pub max_command_us: f64,
    /// Wall time of one depth frame, median, ms (0 when the camera is off).
    pub median_frame_ms: f64,
    pub ticks_per_repeat: usize,
    pub frames_per_repeat: usize,
    /// Build profile of the measuring binary.
    pub optimised: bool,
}

/// The front-right tip goes round to the box's right side and sweeps it left (the path the
/// tests push with), as positions at fraction `f` of the first 6 s.
fn push_target(start: [f64; 3], t: f64) -> [f64; 3] {
    let path = [start, [0.35, -0.25, -0.10], [0.48, -0.19, -0.10], [0.48, -0.19, -0.21], [0.48, 0.05, -0.21]];
    let seg_time = 1.5;
    let seg = ((t / seg_time) as usize).min(path.len() - 2);
    let f = ((t - seg as f64 * seg_time) / seg_time).clamp(0.0, 1.0);
    std::array::from_fn(|i| path[seg][i] + (path[seg + 1][i] - path[seg][i]) * f)
}

fn bench_sim(model: &RobotModel, config: &SimBenchConfig) -> Result<SimBenchReport, SimError> {
    let mut scenario = Scenario::builtin(&config.scenario)?;
    scenario.camera.decimation = config.decimation.max(1);
    scenario.validate()?;
    let (mut factors, mut ticks_us, mut frames_ms, mut commands_us) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut n_ticks, mut n_frames) = (0, 0);
    for _ in 0..config.repeats.max(1) {
        let mut sim = SimRobot::new(model.clone(), scenario.clone(), config.seed)?;
        let dt = sim.control_period();
        let ticks = (config.sim_seconds / dt).round().max(1.0) as usize;
        let frame_every =
            if config.camera_hz > 0.0 { ((1.0 / config.camera_hz) / dt).round().max(1.0) as usize } else { 0 };
        let start_tip = sim.tip_report(LegId::AR).actual;
        let mut frames = 0;
        let t0 = Instant::now();
        for k in 0..ticks {
            let target = push_target(start_tip, k as f64 * dt);
            let tc = Instant::now();
            sim.command_tips(&[LegTipCommand { leg: LegId::AR, tip: Pose::new(target, [1.0, 0.0, 0.0, 0.0]) }])
                .map_err(|e| SimError::Model(e.to_string()))?;
            commands_us.push(tc.elapsed().as_secs_f64() * 1e6);
            let tt = Instant::now();
            sim.wait_tick().map_err(|e| SimError::Model(e.to_string()))?;
            ticks_us.push(tt.elapsed().as_secs_f64() * 1e6);
            if frame_every > 0 && k % frame_every == 0 {
                let tf = Instant::now();
                let frame = sim.depth_frame().map_err(|e| SimError::Model(e.to_string()))?;
                let ms = tf.elapsed().as_secs_f64() * 1e3;
                std::hint::black_box(frame);
                frames_ms.push(ms);
                frames += 1;
            }
        }
        let wall = t0.elapsed().as_secs_f64();
        factors.push(ticks as f64 * dt / wall.max(1e-12));
        n_ticks = ticks;
        n_frames = frames;
    }
    let min = factors.iter().copied().fold(f64::INFINITY, f64::min);
    let max = factors.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    // No frames (camera off) reads as 0 ms, as the report documents.
    let median_or_zero = |v: &[f64]| median(v).unwrap_or(0.0);
    Ok(SimBenchReport {
        config: config.clone(),
        median_realtime_factor: median_or_zero(&factors),
        min_realtime_factor: min,
        max_realtime_factor: max,
        median_tick_us: median_or_zero(&ticks_us),
        max_command_us: commands_us.iter().copied().fold(0.0, f64::max),
        median_command_us: median_or_zero(&commands_us),
        median_frame_ms: median_or_zero(&frames_ms),
        ticks_per_repeat: n_ticks,
        frames_per_repeat: n_frames,
        optimised: !cfg!(debug_assertions),
    })
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let model = match &args.model {
        None => RobotModel::bullet(),
        Some(p) => RobotModel::load(p)?,
    };
    let config = SimBenchConfig {
        scenario: args.scenario,
        sim_seconds: args.seconds,
        camera_hz: args.camera_hz,
        decimation: args.decimation,
        repeats: args.repeats,
        seed: 1,
    };
    let r = bench_sim(&model, &config)?;
    if args.json {
        crate::print_json(&r)?;
    } else {
        println!(
            "sim {}: {:.2}x real time (median of {}; min {:.2}, max {:.2}){}",
            r.config.scenario,
            r.median_realtime_factor,
            r.config.repeats,
            r.min_realtime_factor,
            r.max_realtime_factor,
            if r.optimised { "" } else { "  [debug build: use --release]" }
        );
        println!(
            "  tick {:.0} us, tip command {:.1} us, depth frame {:.1} ms ({} frames of {} ticks)",
            r.median_tick_us, r.median_command_us, r.median_frame_ms, r.frames_per_repeat, r.ticks_per_repeat
        );
    }
    Ok(ExitCode::SUCCESS)
}
