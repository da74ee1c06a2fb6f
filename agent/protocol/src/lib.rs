//! legi's wire protocol. Every robot publishes under its own prefix `legi/<robot-id>/...`
//! (see [`keys`]); every payload is JSON with a `schema_version`; `schemas/` at the repository
//! root holds the JSON Schema of every message, generated from these types by [`schema`].
//!
//! This crate is pure (no Zenoh, no clock): the agent and the operator CLI share it, and a
//! client written in another language needs only the schemas and the key expressions. It owns
//! the shape of everything it carries ([`wire`]), so it depends on no perception or planning
//! crate: what the agent's libraries compute is converted to these types beside the agent.

#![warn(missing_docs)]

pub mod command;
pub mod keys;
pub mod messages;
pub mod schema;
pub mod wire;

pub use command::{
    Command, CommandReply, CommandRequest, LeaseInfo, Mode, ReplyResult, RequestError, State, Transition, UnknownMode,
};
pub use messages::{
    DetectionMsg, DetectionResult, EffortBatch, EffortSample, Event, EventKind, Header, LegPeak, Level, MotionPhase,
    PlanMsg, PlanSummary, Status,
};

/// The version every message carries. A receiver refuses a message of another version with
/// [`RequestError::UnsupportedSchemaVersion`] rather than guessing what it means.
pub const SCHEMA_VERSION: u32 = 2;

/// Effort at which CSIRO's motors shut themselves down, mA (Dynamixel, as their driver reports).
pub const MOTOR_SHUTDOWN_MA: f64 = 3500.0;
