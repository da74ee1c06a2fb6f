//! Why a behaviour file or a plan cannot be used: typed errors with the offending name.

use crate::bezier::CurveError;
use legi_core::LegId;
use legi_kinematics::KinematicsError;
use thiserror::Error;

/// A behaviour file that cannot be used.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum BehaviourError {
    /// Not TOML, or not a behaviour's keys and types; the parser's message.
    #[error("behaviour file is not valid TOML for the behaviour schema: {0}")]
    Parse(String),
    /// The behaviour (named) moves no leg.
    #[error("behaviour {0:?}: it has no legs")]
    NoLegs(String),
    /// A leg appears twice in one behaviour.
    #[error("behaviour {behaviour:?}: leg {leg} is listed twice")]
    DuplicateLeg {
        /// The behaviour's name.
        behaviour: String,
        /// The leg, as the file names it.
        leg: String,
    },
    /// A leg has no segments.
    #[error("behaviour {behaviour:?}: leg {leg} has no segments")]
    NoSegments {
        /// The behaviour's name.
        behaviour: String,
        /// The leg, as the file names it.
        leg: String,
    },
    /// A segment lists the wrong number of points for its curve kind.
    #[error("segment {segment:?}: a {kind} curve needs {expected} points, got {got}")]
    PointCount {
        /// The segment's name.
        segment: String,
        /// The curve kind, e.g. "cubic".
        kind: &'static str,
        /// Points that kind needs (the least, for any order).
        expected: usize,
        /// Points listed.
        got: usize,
    },
    /// A segment's first point is not `{ frame = "current" }` without offset.
    #[error("segment {segment:?}: the first point must be {{ frame = \"current\" }} with no offset, so the segment starts where the leg is")]
    MustStartAtCurrent {
        /// The segment's name.
        segment: String,
    },
    /// A segment gives not exactly one of duration, speed and joint_speed, or one that is not
    /// finite and > 0 (joint_speed at most 1).
    #[error("segment {segment:?}: give exactly one of duration (s), speed (m/s) or joint_speed (fraction of max_vel, at most 1), finite and > 0")]
    Timing {
        /// The segment's name.
        segment: String,
    },
    /// Another rule a segment (or safe pose) breaks; the detail says which.
    #[error("segment {segment:?}: {detail}")]
    BadSegment {
        /// The segment's name (or "LEG safe pose").
        segment: String,
        /// The rule it breaks.
        detail: String,
    },
    /// A frame name that is not one of the known frames.
    #[error("unknown frame {0:?}: frames are stance_tip, body, key_point:N, current, safe")]
    BadFrame(String),
    /// A leg name that is not one of the six legs or "any".
    #[error("unknown leg {0:?}: legs are AR, BR, CR, CL, BL, AL, or \"any\"")]
    BadLeg(String),
    /// A point uses frame `safe` on a leg that defines no safe pose.
    #[error("leg {leg}: a point uses frame \"safe\" but the leg defines no safe pose")]
    NoSafePose {
        /// The leg, as the file names it.
        leg: String,
    },
    /// No built-in behaviour of that name.
    // The list is builtin_names() itself: a copy typed here had drifted from it.
    #[error("no built-in behaviour {0:?}: built-ins are {names}", names = crate::Behaviour::builtin_names().join(", "))]
    UnknownBuiltin(String),
    /// The behaviour file could not be read.
    #[error("cannot read behaviour {path}: {reason}")]
    Read {
        /// The file.
        path: String,
        /// Why not.
        reason: String,
    },
    /// The behaviour file was read but is not a usable behaviour.
    #[error("behaviour {path}: {source}")]
    File {
        /// The file.
        path: String,
        /// What is wrong with it.
        source: Box<BehaviourError>,
    },
}

/// A plan that cannot be made (as opposed to one made and failing its checks).
#[derive(Debug, Error, Clone, PartialEq)]
pub enum PlanError {
    /// The obstacle target has a non-finite number or an extent that is not > 0.
    #[error("obstacle target is not usable: {0}")]
    BadTarget(String),
    /// The behaviour (named) uses key points but no target was given.
    #[error("behaviour {0:?} refers to the obstacle's key points but no target was given")]
    NoTarget(String),
    /// The behaviour's key point number is not among the target's.
    #[error("key point {0} is not among the target's key points")]
    UnknownKeyPoint(u32),
    /// A `leg = "any"` entry, and no legs to apply it to.
    #[error("behaviour leg \"any\" needs the legs to apply it to")]
    NoLegsGiven,
    /// A start joint angle is not finite.
    #[error("bad start joints for leg {leg}: {source}")]
    BadStart {
        /// The leg.
        leg: LegId,
        /// The joints' error.
        source: KinematicsError,
    },
    /// The planner config is not valid TOML or breaks a rule; the text says which.
    #[error("plan configuration: {0}")]
    BadConfig(String),
    /// The behaviour is not usable.
    #[error(transparent)]
    Behaviour(#[from] BehaviourError),
    /// A segment's curve cannot be built.
    #[error("segment {segment:?}: {source}")]
    Curve {
        /// The segment's name.
        segment: String,
        /// Why its curve fails.
        source: CurveError,
    },
    /// IK failed on a sample of a segment (bad input, not an unreachable pose, which is clamped).
    #[error("leg {leg}, segment {segment:?}: {source}")]
    Kinematics {
        /// The leg.
        leg: LegId,
        /// The segment's name.
        segment: String,
        /// The IK's error.
        source: KinematicsError,
    },
}
