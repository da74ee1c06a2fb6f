//! The executor lives in legi-legipulation (one for the workspace); the runtime re-exports it.

pub use legi_legipulation::motion::{
    run_trajectory, ExecOutcome, ExecReport, JointTrajectory, Motion, Step, StopReason, TickRecord,
};
