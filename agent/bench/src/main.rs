//! `legi-bench`: the benchmarks, outside the robot's binary. Each subcommand reports what it
//! measured (medians by the one rule of [`stats`]; `--json` for the whole report). Build with
//! `--release` for real figures.

use clap::{Parser, Subcommand};
use std::process::ExitCode;

mod fleet;
mod perception;
mod plan;
mod ros2;
mod sim;
mod soak;
mod stats;
mod viz;

#[derive(Parser)]
#[command(name = "legi-bench", version, about = "legi's benchmarks: per-stage medians (JSON with --json)")]
struct Cli {
    #[command(subcommand)]
    which: Which,
}

#[derive(Subcommand)]
enum Which {
    /// Perception pipeline: per-stage medians on 640x480 frames, against PCL when built.
    Perception(perception::Args),
    /// Write each cloud's detection and a hash of the intermediates, to diff before and after a change.
    PerceptionDump(perception::dump::Args),
    /// Plan generation and one overload-monitor tick.
    Plan(plan::Args),
    /// Write the benchmark cases' plans and recoveries as JSON, to diff before and after a change.
    PlanDump(plan::dump::Args),
    /// ROS 2 camera path: PointCloud2 decode beside perception, and frame-in to detection-out on loopback.
    Ros2(ros2::Args),
    /// Simulator speed: simulated seconds per wall second, camera included.
    Sim(sim::Args),
    /// The fleet link on loopback: detection and approval latency, robots carried.
    Fleet(fleet::Args),
    /// What Rerun logging costs: tick time and perception rate, off / save / serve / connect.
    Viz(viz::Args),
    /// A fleet left running with the router killed on a timer: round trips, E-Stop check-ins,
    /// loss-to-stop, reconnects, event gaps refilled, resources over time.
    Soak(soak::Args),
}

/// A report as pretty JSON on stdout; a closed pipe (`| head`) ends it quietly.
fn print_json(report: &impl serde::Serialize) -> anyhow::Result<()> {
    legi_agent::output::emit(&format!("{}\n", serde_json::to_string_pretty(report)?))?;
    Ok(())
}

fn main() -> ExitCode {
    let result = match Cli::parse().which {
        Which::Perception(a) => perception::run(a),
        Which::PerceptionDump(a) => perception::dump::run(a),
        Which::Plan(a) => plan::run(a),
        Which::PlanDump(a) => plan::dump::run(a),
        Which::Ros2(a) => ros2::run(a),
        Which::Sim(a) => sim::run(a),
        Which::Fleet(a) => fleet::run(a),
        Which::Viz(a) => viz::run(a),
        Which::Soak(a) => soak::run(a),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
