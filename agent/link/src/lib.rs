//! Zenoh plumbing shared by the agent and the operator CLI: how a session is configured from
//! the command line ([`ZenohOptions`]) and how an operator talks to robots ([`FleetClient`]).
//! Routers, TLS and access control stay Zenoh's own, through `--zenoh-config`.

#![warn(missing_docs)]

mod client;
mod options;

pub use client::{Ack, ClientError, FleetClient, RobotPresence};
pub use options::{OptionsError, Role, ZenohOptions};

/// Wall clock, ns since the Unix epoch: stamps messages so latency can be measured on one machine.
pub fn wall_time_ns() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos() as u64).unwrap_or(0)
}
