//! `agent`: the on-robot legipulation agent and its tools.

use clap::{Parser, Subcommand};
use std::process::ExitCode;

use legi_agent::cmd;

#[derive(Parser)]
#[command(name = "agent", version, about = "legi: clear movable obstacles with a hexapod's legs")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Find the obstacle straight ahead in one point-cloud file (PCD or PLY).
    Detect(cmd::detect::Args),
    /// Detect on a cloud file and print the checked legipulation plan.
    Plan(cmd::plan::Args),
    /// The main job: a simulated hexapod clears the obstacle from its path, recording to recordings/.
    Sim(cmd::sim::Args),
    /// The paper's experiments (Section 3) in simulation: a table and figures.
    Experiment(cmd::experiment::Args),
    /// The long-running agent: legipulation commanded and watched over Zenoh.
    Run(Box<cmd::run::Args>),
    /// An embedded Zenoh router, for robots and operators on different machines.
    Router(cmd::router::Args),
    /// Write or check the JSON Schemas in schemas/.
    Schemas(cmd::schemas::Args),
    /// The access control of a fleet's routers (default deny), for `agent router --zenoh-config`.
    Acl(cmd::acl::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Detect(args) => cmd::detect::run(args),
        Command::Plan(args) => cmd::plan::run(args),
        Command::Sim(args) => cmd::sim::run(args),
        Command::Experiment(args) => cmd::experiment::run(args),
        Command::Run(args) => cmd::run::run(*args),
        Command::Router(args) => cmd::router::run(args),
        Command::Schemas(args) => cmd::schemas::run(args),
        Command::Acl(args) => cmd::acl::run(args),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
