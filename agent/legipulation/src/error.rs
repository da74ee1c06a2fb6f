use crate::bezier::CurveError;
use legi_core::LegId;
use legi_kinematics::KinematicsError;
use thiserror::Error;

/// A behaviour file that cannot be used.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum BehaviourError {
    #[error("behaviour file is not valid TOML for the behaviour schema: {0}")]
    Parse(String),
    #[error("behaviour {0:?}: it has no legs")]
    NoLegs(String),
    #[error("behaviour {behaviour:?}: leg {leg} is listed twice")]
    DuplicateLeg { behaviour: String, leg: String },
    #[error("behaviour {behaviour:?}: leg {leg} has no segments")]
    NoSegments { behaviour: String, leg: String },
    #[error("segment {segment:?}: a {kind} curve needs {expected} points, got {got}")]
    PointCount { segment: String, kind: &'static str, expected: usize, got: usize },
    #[error("segment {segment:?}: the first point must be {{ frame = \"current\" }} with no offset, so the segment starts where the leg is")]
    MustStartAtCurrent { segment: String },
    #[error("segment {segment:?}: give exactly one of duration (s) or speed (m/s), finite and > 0")]
    Timing { segment: String },
    #[error("segment {segment:?}: {detail}")]
    BadSegment { segment: String, detail: String },
    #[error("unknown frame {0:?}: frames are stance_tip, body, key_point:N, current, safe")]
    BadFrame(String),
    #[error("unknown leg {0:?}: legs are AR, BR, CR, CL, BL, AL, or \"any\"")]
    BadLeg(String),
    #[error("leg {leg}: a point uses frame \"safe\" but the leg defines no safe pose")]
    NoSafePose { leg: String },
    #[error("no built-in behaviour {0:?}: built-ins are push_aside, push_aside_near, push_aside_free, return_to_stance, dual_push")]
    UnknownBuiltin(String),
    #[error("cannot read behaviour {path}: {reason}")]
    Read { path: String, reason: String },
    #[error("behaviour {path}: {source}")]
    File { path: String, source: Box<BehaviourError> },
}

/// A plan that cannot be made (as opposed to one made and failing its checks).
#[derive(Debug, Error, Clone, PartialEq)]
pub enum PlanError {
    #[error("obstacle target is not usable: {0}")]
    BadTarget(String),
    #[error("behaviour {0:?} refers to the obstacle's key points but no target was given")]
    NoTarget(String),
    #[error("key point {0} is not among the target's key points")]
    UnknownKeyPoint(u32),
    #[error("behaviour leg \"any\" needs the legs to apply it to")]
    NoLegsGiven,
    #[error("bad start joints for leg {leg}: {source}")]
    BadStart { leg: LegId, source: KinematicsError },
    #[error("plan configuration: {0}")]
    BadConfig(String),
    #[error(transparent)]
    Behaviour(#[from] BehaviourError),
    #[error("segment {segment:?}: {source}")]
    Curve { segment: String, source: CurveError },
    #[error("leg {leg}, segment {segment:?}: {source}")]
    Kinematics { leg: LegId, segment: String, source: KinematicsError },
}
