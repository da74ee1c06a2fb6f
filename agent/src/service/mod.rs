//! The long-running agent (`agent run`): the control loop, its configuration, and its Zenoh link.

pub mod config;
pub mod control;
pub mod link;

pub use config::AgentConfig;
pub use control::{ControlLoop, Inbound, LoopObserver, Outbox, Outgoing, Parts};
pub use link::{Link, LinkOutbox};
