//! The runtime shell: it owns time (through the robot's ticks) and drives the pure cores.

pub mod adapt;
pub mod executor;
pub mod mission;

pub use executor::{run_trajectory, ExecOutcome, ExecReport, JointTrajectory, Motion, Step, StopReason, TickRecord};
pub use mission::{Mission, MissionHooks, MissionOutcome, MissionReport, NoHooks, Phase};
