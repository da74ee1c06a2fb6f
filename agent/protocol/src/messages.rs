//! What a robot publishes.

use crate::command::{Command, LeaseInfo, Mode, RequestError, State, Transition};
use crate::SCHEMA_VERSION;
use legi_core::{JointId, LegId};
use legi_legipulation::{KeyPointUsed, Plan};
use legi_perception::{Detection, NoTarget, StageCounts, StageTimes};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Opens every published message.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Header {
    pub schema_version: u32,
    pub robot_id: String,
    /// Counts this robot's messages of one topic, from 0 at start-up; a gap means loss.
    pub seq: u64,
    /// The robot's own clock, s.
    pub robot_time: f64,
    /// Wall clock when published, ns since the Unix epoch (for latency on one machine).
    pub wall_time_ns: u64,
}

impl Header {
    pub fn new(robot_id: &str, seq: u64, robot_time: f64, wall_time_ns: u64) -> Self {
        Self { schema_version: SCHEMA_VERSION, robot_id: robot_id.to_string(), seq, robot_time, wall_time_ns }
    }
}

/// `legi/<id>/status`: who the robot is and what it is doing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Status {
    #[serde(flatten)]
    pub header: Header,
    pub state: State,
    pub mode: Mode,
    pub lease: Option<LeaseInfo>,
    /// The plan waiting for approval, if any.
    pub pending_plan: Option<String>,
    pub executing_plan: Option<String>,
    /// The simulated scenario, or the robot driver's name.
    pub robot: String,
    /// Status is published at least this often, s.
    pub heartbeat_period_s: f64,
    pub detections: u64,
    pub plans: u64,
    pub overloads: u64,
    /// Telemetry messages dropped because the link could not keep up.
    pub dropped_messages: u64,
}

/// `legi/<id>/detections`: one perception frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct DetectionMsg {
    #[serde(flatten)]
    pub header: Header,
    /// Frame number, from 0 at start-up.
    pub frame: u64,
    pub result: DetectionResult,
    pub counts: StageCounts,
    /// Time per stage, µs.
    pub times_us: StageTimes,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum DetectionResult {
    Found { detection: Box<Detection> },
    NothingToManipulate { reason: NoTarget },
}

/// What an operator needs to decide on a plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct PlanSummary {
    pub behaviour: String,
    pub accepted: bool,
    pub legs: Vec<LegId>,
    pub key_point: Option<KeyPointUsed>,
    pub duration_s: f64,
    /// Predicted peak |effort| per leg and joint (coxa..tarsus), mA.
    pub predicted_peak_effort_ma: Vec<LegPeak>,
    pub overload_threshold_ma: f64,
    pub failed_checks: Vec<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct LegPeak {
    pub leg: LegId,
    pub joints_ma: [f64; 5],
}

impl PlanSummary {
    pub fn of(plan: &Plan) -> Self {
        Self {
            behaviour: plan.behaviour.clone(),
            accepted: plan.accepted,
            legs: plan.legs.iter().map(|l| l.leg).collect(),
            key_point: plan.key_point.clone(),
            duration_s: plan.duration,
            predicted_peak_effort_ma: plan
                .effort
                .legs
                .iter()
                .map(|l| LegPeak { leg: l.leg, joints_ma: l.peak_effort_ma })
                .collect(),
            overload_threshold_ma: plan.effort.threshold_ma,
            failed_checks: plan.failed_checks().map(|c| format!("{}: {}", c.name, c.detail)).collect(),
        }
    }

    /// The highest predicted effort over every leg and joint, mA.
    pub fn peak_ma(&self) -> f64 {
        self.predicted_peak_effort_ma.iter().flat_map(|l| l.joints_ma).fold(0.0, f64::max)
    }
}

/// `legi/<id>/plans` (every plan made) and the `legi/<id>/plan` queryable (the current one).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct PlanMsg {
    #[serde(flatten)]
    pub header: Header,
    pub plan_id: String,
    /// The detection frame it was planned from.
    pub frame: u64,
    /// Awaiting an operator's approval (supervised mode) until `expires_at` (robot clock, s).
    pub awaiting_approval: bool,
    pub expires_at: Option<f64>,
    pub summary: PlanSummary,
    /// The whole checked plan: segments, control and desired points, sampled poses and joints.
    pub plan: Plan,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum MotionPhase {
    /// The planned push.
    Push,
    /// Back to stance (after the push, an abort or an overload).
    Recovery,
}

/// One control tick of the legs in use.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct EffortSample {
    pub tick: u64,
    pub robot_time: f64,
    /// Per leg in use (the batch's `legs`), coxa..tarsus, mA.
    pub effort_ma: Vec<[f64; 5]>,
    /// Measured joint angles, rad.
    pub position_rad: Vec<[f64; 5]>,
    /// Commanded joint angles, rad.
    pub commanded_rad: Vec<[f64; 5]>,
}

/// `legi/<id>/efforts`: joint effort telemetry at control rate, several ticks per message.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct EffortBatch {
    #[serde(flatten)]
    pub header: Header,
    pub plan_id: String,
    pub phase: MotionPhase,
    pub legs: Vec<LegId>,
    pub threshold_ma: f64,
    pub shutdown_ma: f64,
    pub control_period_s: f64,
    pub samples: Vec<EffortSample>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Level {
    Info,
    Warn,
    Error,
}

/// `legi/<id>/events`: the audit log. Every command (accepted or not), approval, abort,
/// overload, fault and state transition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Event {
    #[serde(flatten)]
    pub header: Header,
    pub level: Level,
    /// One line for people.
    pub text: String,
    pub kind: EventKind,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum EventKind {
    /// The agent came up.
    Started {
        mode: Mode,
        robot: String,
    },
    /// The agent is shutting down.
    Stopping {
        reason: String,
    },
    Transition {
        transition: Transition,
    },
    /// A command the robot accepted.
    Command {
        operator: String,
        request_id: Option<String>,
        command: Command,
    },
    /// A request the robot refused (bad payload, no lease, stale plan...). Nothing changed.
    Refused {
        operator: Option<String>,
        request_id: Option<String>,
        command: Option<Command>,
        error: RequestError,
    },
    PlanMade {
        plan_id: String,
        accepted: bool,
        behaviour: String,
    },
    /// The first joint position of a plan was commanded.
    MotionStarted {
        plan_id: String,
        phase: MotionPhase,
    },
    MotionEnded {
        plan_id: String,
        phase: MotionPhase,
        outcome: String,
    },
    Overload {
        leg: LegId,
        joint: JointId,
        effort_ma: f64,
        threshold_ma: f64,
    },
    MotorShutdown {
        leg: LegId,
        joint: JointId,
    },
    Fault {
        detail: String,
    },
    /// Something worth telling that fits no other kind.
    Note,
}
