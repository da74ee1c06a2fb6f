use legi_core::LegId;
use thiserror::Error;

/// A robot model file that cannot be used.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ModelError {
    /// The text is not TOML, or does not match the model file's schema (missing or unknown
    /// key, wrong type); the detail is the parser's. Also carries an IK input error met while
    /// solving the stance at load.
    #[error("robot model is not valid TOML for this schema: {0}")]
    Parse(String),
    /// The file's `schema_version` is not the one this build reads.
    #[error("robot model schema_version {found} is not supported (expected {expected})")]
    SchemaVersion {
        /// `schema_version` in the file.
        found: u32,
        /// The version this build reads.
        expected: u32,
    },
    /// A `[legs.NAME]` table whose name is not one of the six legs.
    #[error("robot model: unknown leg {0:?} (legs are AR, BR, CR, CL, BL, AL)")]
    UnknownLeg(String),
    /// One of the six legs has no `[legs.NAME]` table.
    #[error("robot model: leg {0} is missing")]
    MissingLeg(LegId),
    /// A number breaks its rule (e.g. a mass that is negative, a length that is not > 0).
    #[error("robot model: {field} must be {rule}, got {value}")]
    BadValue {
        /// The key's path in the file, e.g. `legs.AR.joints.femur.max_vel`.
        field: String,
        /// What the value must be, e.g. "finite and > 0".
        rule: &'static str,
        /// The value found (NaN when the offender is a whole DH row with a non-finite entry).
        value: f64,
    },
    /// A joint's lower limit is not below its upper limit.
    #[error("robot model: leg {leg} joint {joint}: min {min} is not below max {max}")]
    BadJointLimits {
        /// The leg.
        leg: LegId,
        /// The joint's name ("coxa" .. "tarsus").
        joint: &'static str,
        /// Lower limit in the file, rad.
        min: f64,
        /// Upper limit in the file, rad.
        max: f64,
    },
    /// The leg cannot put its tip at the stance point, tarsus pointing down, within its
    /// joint limits (solved at load, so a model that loads always has a stance).
    #[error("robot model: leg {leg}: the stance tip {tip:?} is not reachable within the joint limits (residual {residual:.4} m)")]
    StanceUnreachable {
        /// The leg.
        leg: LegId,
        /// The stance tip asked for, base_link, m.
        tip: [f64; 3],
        /// Distance from it to the nearest tip the IK reached, m.
        residual: f64,
    },
    /// The model file could not be read.
    #[error("cannot read robot model {path}: {reason}")]
    Read {
        /// The file.
        path: String,
        /// The OS error.
        reason: String,
    },
    /// The model file was read but is not a valid model.
    #[error("robot model {path}: {source}")]
    File {
        /// The file.
        path: String,
        /// What is wrong with it.
        source: Box<ModelError>,
    },
}

/// A kinematics request that cannot be answered.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum KinematicsError {
    /// The target tip position (base_link, m) has a NaN or infinite coordinate.
    #[error("target tip position is not finite: {0:?}")]
    NonFiniteTarget([f64; 3]),
    /// The target tip axis is not finite or (nearly) zero, so has no direction; or a full
    /// target orientation's quaternion is not finite or not of unit length.
    #[error("target tip orientation is not finite or has zero length")]
    BadOrientationTarget,
    /// The seed joint angles (rad) have a NaN or infinite entry.
    #[error("joint angles are not finite: {0:?}")]
    NonFiniteJoints([f64; 5]),
    /// An [`IkOptions`](crate::IkOptions) field is out of its range; the text says which.
    #[error("IK options are not usable: {0}")]
    BadOptions(&'static str),
    /// The target is out of the leg's reach within its joint limits (only from
    /// [`IkSolution::require_reachable`](crate::IkSolution::require_reachable); the solver
    /// itself returns the nearest pose).
    #[error("target {target:?} is out of reach of leg {leg}: nearest reachable tip is {residual:.4} m away")]
    Unreachable {
        /// The leg asked.
        leg: LegId,
        /// The target tip position, base_link, m.
        target: [f64; 3],
        /// Distance from the target to the nearest tip reached, m.
        residual: f64,
    },
}
