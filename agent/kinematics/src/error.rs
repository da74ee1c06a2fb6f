use legi_core::LegId;
use thiserror::Error;

/// A robot model file that cannot be used.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ModelError {
    #[error("robot model is not valid TOML for this schema: {0}")]
    Parse(String),
    #[error("robot model schema_version {found} is not supported (expected {expected})")]
    SchemaVersion { found: u32, expected: u32 },
    #[error("robot model: unknown leg {0:?} (legs are AR, BR, CR, CL, BL, AL)")]
    UnknownLeg(String),
    #[error("robot model: leg {0} is missing")]
    MissingLeg(LegId),
    #[error("robot model: {field} must be {rule}, got {value}")]
    BadValue { field: String, rule: &'static str, value: f64 },
    #[error("robot model: leg {leg} joint {joint}: min {min} is not below max {max}")]
    BadJointLimits { leg: LegId, joint: &'static str, min: f64, max: f64 },
    #[error("robot model: leg {leg}: the stance tip {tip:?} is not reachable within the joint limits (residual {residual:.4} m)")]
    StanceUnreachable { leg: LegId, tip: [f64; 3], residual: f64 },
    #[error("cannot read robot model {path}: {reason}")]
    Read { path: String, reason: String },
    #[error("robot model {path}: {source}")]
    File { path: String, source: Box<ModelError> },
}

/// A kinematics request that cannot be answered.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum KinematicsError {
    #[error("target tip position is not finite: {0:?}")]
    NonFiniteTarget([f64; 3]),
    #[error("target tip orientation is not finite or has zero length")]
    BadOrientationTarget,
    #[error("joint angles are not finite: {0:?}")]
    NonFiniteJoints([f64; 5]),
    #[error("IK options are not usable: {0}")]
    BadOptions(&'static str),
    #[error("target {target:?} is out of reach of leg {leg}: nearest reachable tip is {residual:.4} m away")]
    Unreachable { leg: LegId, target: [f64; 3], residual: f64 },
}
