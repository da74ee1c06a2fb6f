//! One attempt on an obstacle: from the plan made for it to the legs back at stance (or the
//! robot stopped). The loop keeps the attempt under way and reports it to the observers when it
//! ends; `agent sim` and each trial of `agent experiment` judge it.

use legi_core::{JointId, LegId};
use legi_legipulation::motion::ExecReport;
use legi_legipulation::Plan;
use legi_perception::{FrameReport, NoTarget};
use legi_protocol::MotionPhase;
use serde::Serialize;

/// How an attempt ended (or, for the first two, why none began).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "outcome", rename_all = "snake_case")]
pub enum AttemptOutcome {
    /// Perception found nothing a leg should touch.
    NothingToManipulate {
        /// Why not.
        reason: NoTarget,
    },
    /// Perception found an obstacle, but outside the corridor the robot walks in: nothing to do.
    OutsideThePath,
    /// The plan failed its checks; nothing moved.
    PlanRejected {
        /// The failed checks, "name: detail".
        failed: Vec<String>,
    },
    /// Supervised mode: the plan was not approved (declined, expired, withdrawn, or the mode
    /// changed); nothing moved.
    NotApproved,
    /// The push ran to its end and the legs went back to stance.
    Completed,
    /// An effort passed the threshold: the push was abandoned and the leg returned to stance.
    OverloadAborted {
        /// The leg whose joint passed the threshold.
        leg: LegId,
        /// That joint.
        joint: JointId,
        /// Its effort at the tick it was seen, mA.
        effort_ma: f64,
    },
    /// A motor shut itself down (the monitor was too late); the robot froze.
    MotorShutdown {
        /// The leg of the motor.
        leg: LegId,
        /// The joint of the motor.
        joint: JointId,
        /// During the push or the return to stance.
        phase: MotionPhase,
    },
    /// Stopped from outside (an abort, a lost lease, a shutdown, an E-Stop): the push was
    /// abandoned and, unless an E-Stop froze it, the leg returned to stance.
    Stopped {
        /// Who or what stopped it.
        reason: String,
    },
    /// The robot failed (a robot error); the loop froze the legs.
    Fault {
        /// What failed.
        detail: String,
    },
}

/// What one attempt did, as the loop saw it.
#[derive(Debug, Clone)]
pub struct AttemptReport {
    /// The plan the attempt ran (the last one, when a waiting plan was superseded).
    pub plan_id: String,
    /// The perception frame the plan was made from: its number and what perception made of it.
    pub frame: u64,
    /// What perception made of that frame.
    pub look: FrameReport,
    /// The plan, as checked.
    pub plan: Plan,
    /// How it ended.
    pub outcome: AttemptOutcome,
    /// The push as far as it ran, if it started.
    pub push: Option<ExecReport>,
    /// The return to stance after it, if one ran to its end or was cut short by a motor.
    pub recovery: Option<ExecReport>,
}

impl AttemptReport {
    /// Control ticks the attempt's motions took (push and return).
    pub fn motion_ticks(&self) -> usize {
        self.push.as_ref().map_or(0, |p| p.ticks) + self.recovery.as_ref().map_or(0, |r| r.ticks)
    }
}

/// The attempt under way: its report, filled in as it goes.
#[derive(Debug, Clone)]
pub(super) struct AttemptUnderWay {
    pub(super) report: AttemptReport,
    /// Set once the outcome is known (at the push's end); the report goes out when the legs
    /// are back or the robot stopped.
    pub(super) decided: bool,
}

impl AttemptUnderWay {
    pub(super) fn new(plan_id: String, frame: u64, look: FrameReport, plan: Plan) -> Self {
        Self {
            report: AttemptReport {
                plan_id,
                frame,
                look,
                plan,
                outcome: AttemptOutcome::NotApproved,
                push: None,
                recovery: None,
            },
            decided: false,
        }
    }

    /// How the attempt ends, the first time it is known (the push's end, a stop or a fault).
    pub(super) fn decide(&mut self, outcome: AttemptOutcome) {
        if !self.decided {
            self.report.outcome = outcome;
            self.decided = true;
        }
    }

    /// A motor shut down while the leg returned to stance: that is how the attempt ended,
    /// whatever ended the push (unless a motor had already shut down during it).
    pub(super) fn motor_shutdown_on_return(&mut self, leg: LegId, joint: JointId) {
        if !matches!(self.report.outcome, AttemptOutcome::MotorShutdown { .. }) {
            self.report.outcome = AttemptOutcome::MotorShutdown { leg, joint, phase: MotionPhase::Recovery };
        }
        self.decided = true;
    }
}
