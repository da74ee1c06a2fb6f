//! The legipulation agent's shell: the one control loop that drives the pure cores
//! (perception, kinematics, legipulation) against a robot, the supervisor state machine, the
//! Zenoh link, the local runs that `agent sim` and `agent experiment` judge, and the observers
//! (Rerun). The binary `agent` is a thin clap front end over this.

#![warn(missing_docs)]

pub mod clock;
pub mod cmd;
pub mod config;
pub mod control;
pub mod link;
pub mod local;
pub mod output;
pub mod pacing;
pub mod report;
pub mod supervisor;
pub mod trial;
pub mod viz;
pub mod wire;
