//! What a robot publishes.

use crate::command::{Command, LeaseInfo, Mode, RequestError, State, Transition};
use crate::wire::{Detection, KeyPointUsed, NoTarget, Plan, StageCounts, StageTimes};
use crate::SCHEMA_VERSION;
use legi_core::{JointId, LegId};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Opens every published message.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Header {
    /// The protocol version (`SCHEMA_VERSION`, now 2); a receiver refuses another.
    pub schema_version: u32,
    /// The publishing robot (the key's `<id>` segment).
    pub robot_id: String,
    /// Counts this robot's messages of one topic, from 0 at start-up; a gap means loss.
    pub seq: u64,
    /// The robot's own clock, s.
    pub robot_time: f64,
    /// Wall clock when published, ns since the Unix epoch (for latency on one machine).
    pub wall_time_ns: u64,
}

impl Header {
    /// A header of this protocol's version.
    pub fn new(robot_id: &str, seq: u64, robot_time: f64, wall_time_ns: u64) -> Self {
        Self { schema_version: SCHEMA_VERSION, robot_id: robot_id.to_string(), seq, robot_time, wall_time_ns }
    }
}

/// `legi/<id>/status`: who the robot is and what it is doing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Status {
    /// The common header, flattened into the message.
    #[serde(flatten)]
    pub header: Header,
    /// Where the supervisor is.
    pub state: State,
    /// Autonomous or supervised.
    pub mode: Mode,
    /// This run of the agent (its start, ms since the Unix epoch, in hex): changes at every
    /// restart, and every plan id names it.
    pub run_id: String,
    /// Who holds the lease (null: nobody).
    pub lease: Option<LeaseInfo>,
    /// The plan waiting for approval, if any.
    pub pending_plan: Option<String>,
    /// The plan executing, if any.
    pub executing_plan: Option<String>,
    /// The simulated scenario, or the robot driver's name.
    pub robot: String,
    /// Status is published at least this often, s.
    pub heartbeat_period_s: f64,
    /// Detection frames published since start-up.
    pub detections: u64,
    /// Plans made since start-up.
    pub plans: u64,
    /// Overloads the monitor caught since start-up.
    pub overloads: u64,
    /// Telemetry messages dropped because the link could not keep up.
    pub dropped_messages: u64,
    /// Control ticks paced to the wall clock that ended more than a control period late (a
    /// missed tick), since start-up.
    pub tick_overruns: u64,
}

/// `legi/<id>/detections`: one perception frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct DetectionMsg {
    /// The common header, flattened into the message.
    #[serde(flatten)]
    pub header: Header,
    /// Frame number, from 0 at start-up.
    pub frame: u64,
    /// The obstacle found, or why there is none.
    pub result: DetectionResult,
    /// Points left after each stage.
    pub counts: StageCounts,
    /// Time per stage, µs.
    pub times_us: StageTimes,
}

/// What a frame found; `status` names the case.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum DetectionResult {
    /// An obstacle a leg could move.
    Found {
        /// The obstacle (boxed: it is much larger than the other case).
        detection: Box<Detection>,
    },
    /// Nothing a leg should touch.
    NothingToManipulate {
        /// Why.
        reason: NoTarget,
    },
}

/// What an operator needs to decide on a plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct PlanSummary {
    /// The behaviour planned, e.g. `push_aside_near`.
    pub behaviour: String,
    /// No check failed: the plan may execute.
    pub accepted: bool,
    /// The legs that move.
    pub legs: Vec<LegId>,
    /// The key point aimed at, if any.
    pub key_point: Option<KeyPointUsed>,
    /// How long the motion takes, s.
    pub duration_s: f64,
    /// Predicted peak |effort| per leg and joint (coxa..tarsus), mA.
    pub predicted_peak_effort_ma: Vec<LegPeak>,
    /// The overload monitor aborts the motion above this, mA.
    pub overload_threshold_ma: f64,
    /// Each failed check as `name: detail`.
    pub failed_checks: Vec<String>,
}

/// One leg's predicted peak effort.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct LegPeak {
    /// The leg.
    pub leg: LegId,
    /// Peak |effort| per joint, coxa..tarsus, mA.
    pub joints_ma: [f64; 5],
}

impl PlanSummary {
    /// The highest predicted effort over every leg and joint, mA.
    pub fn peak_ma(&self) -> f64 {
        self.predicted_peak_effort_ma.iter().flat_map(|l| l.joints_ma).fold(0.0, f64::max)
    }
}

/// `legi/<id>/plans` (every plan made) and the `legi/<id>/plan` queryable (the current one).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct PlanMsg {
    /// The common header, flattened into the message.
    #[serde(flatten)]
    pub header: Header,
    /// `<robot-id>-<run>-p<n>`: what an approval names. `<run>` names the agent's run (its
    /// start, ms since the Unix epoch, in hex), so an id never repeats across restarts.
    pub plan_id: String,
    /// SHA-256 of the plan's content (the `plan` field as the robot serializes it: compact JSON,
    /// fields in the schema's order), in hex: an approval echoes it, so what executes is what the
    /// operator saw. Opaque to clients (a JSON library that reorders keys gets another hash).
    pub plan_hash: String,
    /// The detection frame it was planned from.
    pub frame: u64,
    /// Awaiting an operator's approval (supervised mode) until `expires_at` (robot clock, s).
    pub awaiting_approval: bool,
    /// Robot clock, s; set while the plan awaits approval.
    pub expires_at: Option<f64>,
    /// What an operator needs to decide.
    pub summary: PlanSummary,
    /// The whole checked plan: segments, control and desired points, sampled poses and joints.
    pub plan: Plan,
}

/// Which motion the legs are in.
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
    /// The motion's control tick (its row in the sampled trajectory), from 0.
    pub tick: u64,
    /// Robot clock, s.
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
    /// The common header, flattened into the message.
    #[serde(flatten)]
    pub header: Header,
    /// The plan moving the legs.
    pub plan_id: String,
    /// The push or the return to stance.
    pub phase: MotionPhase,
    /// The legs in use, in the order of each sample's per-leg arrays.
    pub legs: Vec<LegId>,
    /// The overload monitor's threshold, mA.
    pub threshold_ma: f64,
    /// Where the motors shut themselves down, mA.
    pub shutdown_ma: f64,
    /// Time between ticks, s.
    pub control_period_s: f64,
    /// The ticks, oldest first.
    pub samples: Vec<EffortSample>,
}

/// How much an event matters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Level {
    /// The normal course of things.
    Info,
    /// Worth a look: a refusal, an overload, a robot that gave up.
    Warn,
    /// Something failed: a fault, a motor shutdown.
    Error,
}

/// `legi/<id>/events`: the audit log. Every command (accepted or not), approval, abort,
/// overload, fault and state transition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Event {
    /// The common header, flattened into the message.
    #[serde(flatten)]
    pub header: Header,
    /// How much it matters.
    pub level: Level,
    /// One line for people.
    pub text: String,
    /// What happened, typed.
    pub kind: EventKind,
}

/// What an event records; `type` names the case.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum EventKind {
    /// The agent came up.
    Started {
        /// The mode it starts in.
        mode: Mode,
        /// The simulated scenario, or the robot driver's name.
        robot: String,
    },
    /// The agent is shutting down.
    Stopping {
        /// Why, for people (a signal, the end of a run...).
        reason: String,
    },
    /// The supervisor changed state.
    Transition {
        /// From, to, why and when.
        transition: Transition,
    },
    /// A command the robot accepted.
    Command {
        /// Who sent it.
        operator: String,
        /// The request's id, if it had one.
        request_id: Option<String>,
        /// The command.
        command: Command,
    },
    /// A request the robot refused (bad payload, no lease, stale plan...). Nothing changed.
    Refused {
        /// Who sent it, if the request could be read that far.
        operator: Option<String>,
        /// The request's id, if it had one.
        request_id: Option<String>,
        /// The command, if the request could be read that far.
        command: Option<Command>,
        /// Why it was refused.
        error: RequestError,
    },
    /// A plan was made (the `plans` topic carries it whole).
    PlanMade {
        /// Its id.
        plan_id: String,
        /// It passed its checks.
        accepted: bool,
        /// The behaviour planned.
        behaviour: String,
    },
    /// The first joint position of a plan was commanded.
    MotionStarted {
        /// The plan moving the legs.
        plan_id: String,
        /// The push or the return to stance.
        phase: MotionPhase,
    },
    /// A motion stopped, as planned or not.
    MotionEnded {
        /// The plan that moved the legs.
        plan_id: String,
        /// The push or the return to stance.
        phase: MotionPhase,
        /// How it ended: `completed`, `overload`, `stopped`, `motor shutdown`, `frozen`, ...
        outcome: String,
    },
    /// A joint's effort passed the overload threshold: the motion is abandoned.
    Overload {
        /// The leg.
        leg: LegId,
        /// The joint.
        joint: JointId,
        /// The effort measured, mA.
        effort_ma: f64,
        /// The threshold it passed, mA.
        threshold_ma: f64,
    },
    /// A motor shut itself down (its effort reached the shutdown level).
    MotorShutdown {
        /// The leg.
        leg: LegId,
        /// The joint.
        joint: JointId,
    },
    /// The robot or the agent failed; the state goes to fault.
    Fault {
        /// What failed.
        detail: String,
    },
    /// Something worth telling that fits no other kind.
    Note,
}
