//! Legipulation: plan a leg-tip motion that pushes an obstacle out of the robot's path,
//! check it, predict its effort, and watch for overload while it runs (Lu, Tam, Kottege,
//! Section 2.2). Pure library: planning, checks and the monitor are functions of their inputs,
//! with no clock; the only I/O is [`Behaviour::resolve`] reading a behaviour file a user names.
//!
//! - [`bezier`]: curves of any order, the paper's modified control points and an exact fit.
//! - [`behaviour`]: behaviours as data (TOML), control points relative to frames.
//! - [`Planner`]: behaviour + [`ObstacleTarget`] -> sampled, IK-solved, checked [`Plan`].
//! - [`OverloadMonitor`] and [`Planner::plan_recovery`]: stop and return to stance;
//!   [`motion::Motion`] follows a plan on a `RobotIo` one control tick at a time (the agent's
//!   control loop steps it).
//! - [`posing`] and [`stepping`]: the body leans over its planted feet, or the robot walks,
//!   when the leg cannot reach from its stance.
//! - [`Corridor`]: what "the path is clear" means for a robot model.
//!
//! Frames: targets come in base_footprint; the plan is in base_link
//! (= base_footprint + (0, 0, body_clearance) on flat ground).

#![warn(missing_docs)]
// Loops over joint numbers index several per-joint arrays at once, as the maths reads.
#![allow(clippy::needless_range_loop)]

pub mod behaviour;
pub mod bezier;
mod checks;
mod collision;
pub mod config;
pub mod corridor;
mod effort;
pub mod error;
pub mod motion;
pub mod overload;
pub mod plan;
mod planner;
pub mod posing;
mod profile;
mod retime;
mod sampling;
pub mod stepping;
pub mod strokes;
pub mod target;

pub use behaviour::{
    Behaviour, CurveKind, Join, LegBehaviour, LegSelector, OrientationSpec, PathKind, PointFrame, PointSpec,
    SegmentSpec,
};
pub use bezier::{bernstein, Bezier, CurveError, ThroughMethod};
pub use config::PlanConfig;
pub use corridor::Corridor;
pub use error::{BehaviourError, PlanError};
pub use overload::{Overload, OverloadMonitor, DEFAULT_THRESHOLD_MA};
pub use plan::{
    Check, CheckStatus, DesiredPoint, EffortPrediction, KeyPointUsed, LegEffort, LegPlan, Plan, Sample, SegmentPlan,
};
pub use planner::{Planner, StartJoints};
pub use posing::{Posing, SupportTrack};
pub use profile::PlanProfile;
pub use target::{ObstacleTarget, STANDARD_KEY_POINTS};
