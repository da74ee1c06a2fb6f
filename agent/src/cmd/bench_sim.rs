//! `agent bench sim [--json]`: simulated seconds per wall second for one robot doing the
//! scripted Object 2 push, camera included (legi_sim::bench_sim). Build with --release.

use legi_sim::{bench_sim, SimBenchConfig};
use std::process::ExitCode;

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

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let model = super::plan::load_model(args.model.as_deref())?;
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
        println!("{}", serde_json::to_string_pretty(&r)?);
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
