use clap::Subcommand;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    which: Which,
}

#[derive(Subcommand)]
enum Which {
    /// Perception pipeline: per-stage medians on 640x480 frames, against PCL when built.
    Perception(super::bench_perception::Args),
    /// Plan generation and one overload-monitor tick.
    Plan(super::bench_plan::Args),
    /// Simulator speed: simulated seconds per wall second, camera included.
    Sim(super::bench_sim::Args),
    /// The fleet link on loopback: detection and approval latency, robots carried.
    Fleet(super::bench_fleet::Args),
    /// What Rerun logging costs: tick time and perception rate, off / save / serve / connect.
    Viz(super::bench_viz::Args),
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    match args.which {
        Which::Perception(a) => super::bench_perception::run(a),
        Which::Plan(a) => super::bench_plan::run(a),
        Which::Sim(a) => super::bench_sim::run(a),
        Which::Fleet(a) => super::bench_fleet::run(a),
        Which::Viz(a) => super::bench_viz::run(a),
    }
}
