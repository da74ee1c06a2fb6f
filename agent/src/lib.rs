//! The legipulation agent's shell: the commands, the runtime that drives the pure cores
//! (perception, kinematics, legipulation) against a robot, the supervisor state machine, and
//! the observers (Rerun). The binary `agent` is a thin clap front end over this.

pub mod clock;
pub mod cmd;
pub mod report;
pub mod runtime;
pub mod service;
pub mod supervisor;
pub mod trial;
pub mod viz;
pub mod wire;
