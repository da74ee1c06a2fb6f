//! Zenoh plumbing shared by the agent and the operator CLI: how a session is configured from
//! the command line ([`ZenohOptions`], with the secure setup's mutual TLS), who a certificate
//! says a process is ([`identity`]), the access control a fleet's routers enforce ([`acl`]),
//! and how an operator talks to robots ([`FleetClient`]). TLS and access control are Zenoh's
//! own; this crate only configures them.

#![warn(missing_docs)]

pub mod acl;
mod client;
pub mod identity;
mod options;

pub use client::{default_operator_name, Ack, ClientError, FleetClient, RobotPresence};
pub use options::{
    write_client_only_config, OptionsError, Role, Security, ZenohOptions, CLIENT_ONLY_JSON5, MAX_MESSAGE_BYTES,
    MAX_PLAN_MESSAGE_BYTES,
};

/// Wall clock, ns since the Unix epoch: stamps messages so latency can be measured on one machine.
pub fn wall_time_ns() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos() as u64).unwrap_or(0)
}
