//! `operator-cli`: list, watch and command a fleet of legi robots over Zenoh.
//!
//! Exit codes: 0 done; 1 the robot refused (the message says why and what to do); 2 bad usage;
//! 3 no such robot, or it did not answer; 4 declined at the prompt; 5 Zenoh session failure.

mod commands;
mod keeper;
mod render;

use clap::{Parser, Subcommand};
use legi_link::ZenohOptions;
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "operator-cli", version, about = "Watch and command legi robots over Zenoh")]
pub struct Cli {
    /// Who you are: the lease, the robots' audit logs and your command keys name you. With
    /// --tls-cert it is the name in the certificate (op-<name>); otherwise default
    /// $LEGI_OPERATOR, else <user>-<host>.
    #[arg(long, global = true)]
    operator: Option<String>,
    /// Machine-readable output (one JSON document, or one per line for watch).
    #[arg(long, global = true)]
    json: bool,
    /// How long to wait for a robot's answer, ms.
    #[arg(long, global = true, default_value_t = 3000)]
    timeout_ms: u64,
    /// How long a fresh session may take to discover robots, ms (twice that while it has found none).
    #[arg(long, global = true, default_value_t = 1500)]
    discovery_ms: u64,
    #[command(flatten)]
    zenoh: ZenohOptions,
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
pub enum Cmd {
    /// Robots alive on the network, with their state, mode and lease.
    Robots,
    /// A live view of status, detections, plans, efforts and events (all robots by default).
    Watch(commands::WatchArgs),
    /// Approve the plan a supervised robot waits with (shows it first and asks).
    Approve(commands::ApproveArgs),
    /// Abandon the motion of one robot (or all); a moving leg returns to stance.
    Abort(commands::AbortArgs),
    /// Emergency stop: joints hold where they are. All robots unless some are named.
    Estop(commands::EstopArgs),
    /// Switch a robot between autonomous and supervised (needs its lease).
    Mode(commands::ModeArgs),
    /// Take or release a robot's lease.
    Lease(commands::LeaseArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    commands::run(cli)
}
