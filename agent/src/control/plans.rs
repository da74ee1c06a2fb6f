//! The plans the loop made: numbered per robot, the last few kept (an approval names one by its
//! id), each with the detection it was made from.

use super::attempt::{AttemptOutcome, AttemptUnderWay};
use super::sensing::obstacle_target;
use super::telemetry::{Outgoing, Stream};
use super::{ControlError, ControlLoop};
use legi_core::RobotIo;
use legi_legipulation::{ObstacleTarget, Plan, StartJoints};
use legi_perception::{Detection, FrameReport};
use legi_protocol::{EventKind, Level, Mode, PlanMsg};
use std::collections::VecDeque;

/// One plan and where it came from.
pub(super) struct PlanRecord {
    pub(super) id: String,
    /// The perception frame it was made from, and what perception made of it.
    pub(super) frame: u64,
    pub(super) look: FrameReport,
    pub(super) plan: Plan,
    /// The obstacle it was made for (base_footprint).
    pub(super) target: ObstacleTarget,
    /// As published on `plans`.
    pub(super) msg: PlanMsg,
}

/// The last [`PlanStore::KEPT`] plans, oldest first, and how many were made.
#[derive(Default)]
pub(super) struct PlanStore {
    kept: VecDeque<PlanRecord>,
    made: u64,
}

impl PlanStore {
    /// Plans kept for approval and the return to stance: more than a plan can be superseded
    /// while an operator looks at it.
    const KEPT: usize = 16;

    /// Plans made since start-up.
    pub(super) fn made(&self) -> u64 {
        self.made
    }

    /// The id the next plan gets: `<robot-id>-<run>-p<n>`, n from 1.
    pub(super) fn next_id(&mut self, robot_id: &str, run_id: &str) -> String {
        self.made += 1;
        format!("{robot_id}-{run_id}-p{}", self.made)
    }

    pub(super) fn keep(&mut self, record: PlanRecord) {
        self.kept.push_back(record);
        while self.kept.len() > Self::KEPT {
            self.kept.pop_front();
        }
    }

    pub(super) fn get(&self, id: &str) -> Option<&PlanRecord> {
        self.kept.iter().find(|p| p.id == id)
    }
}

/// SHA-256 of the plan as published (`json`: its compact JSON), in hex: what an approval names.
pub(crate) fn plan_hash(json: &[u8]) -> String {
    use sha2::Digest;
    let digest = sha2::Sha256::digest(json);
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

/// Room in a plan's message for what travels beside the plan (header, ids, summary).
const PLAN_ENVELOPE_BYTES: usize = 1024 * 1024;

/// Fails `plan` (true) when its message would be larger than routers and operators take
/// (`legi_link::MAX_PLAN_MESSAGE_BYTES`): nobody could see or approve it, and the plan query's
/// reply would vanish on the way. `size`: its wire form's JSON, bytes.
fn refuse_too_large(plan: &mut legi_legipulation::Plan, size: usize) -> bool {
    let limit = usize::try_from(legi_link::MAX_PLAN_MESSAGE_BYTES).unwrap_or(usize::MAX);
    if size.saturating_add(PLAN_ENVELOPE_BYTES) <= limit {
        return false;
    }
    plan.accepted = false;
    plan.checks.push(legi_legipulation::Check {
        name: "message_size".into(),
        leg: None,
        status: legi_legipulation::CheckStatus::Fail,
        failures: 1,
        first_failure_time: None,
        detail: format!(
            "the plan is {size} bytes as JSON: with its message around it, more than the {limit} bytes routers and operators take"
        ),
    });
    true
}

impl<R: RobotIo> ControlLoop<'_, R> {
    /// Plans the push on `d` (from `frame`) from where the legs are, publishes it and tells the
    /// supervisor. A rejected plan ends the attempt it began.
    pub(super) fn make_plan(&mut self, d: &Detection, frame: u64, look: &FrameReport) -> Result<(), ControlError> {
        let now = self.robot.time();
        let target = obstacle_target(d);
        let start = StartJoints::measured(&self.robot.joint_states()?);
        let mut plan = self.planner.plan_from(&self.behaviour, Some(&target), &start, &[])?;
        // The wire form's JSON is weighed and hashed once (it can be megabytes).
        let as_json = |p: &legi_legipulation::Plan| {
            let wire = crate::wire::plan(p);
            let json = serde_json::to_vec(&wire);
            (wire, json)
        };
        let (mut wire_plan, mut json) = as_json(&plan);
        if refuse_too_large(&mut plan, json.as_ref().map_or(usize::MAX, Vec::len)) {
            (wire_plan, json) = as_json(&plan);
        }
        let id = self.plans.next_id(&self.cfg.robot_id, &self.run_id);
        let header = self.telemetry.header(Stream::Plan, now);
        let msg = PlanMsg {
            header,
            plan_id: id.clone(),
            frame,
            awaiting_approval: false,
            expires_at: None,
            summary: crate::wire::plan_summary(&plan),
            plan_hash: String::new(),
            plan: wire_plan,
        };
        let msg = PlanMsg { plan_hash: plan_hash(&json.unwrap_or_default()), ..msg };
        let accepted = plan.accepted;
        let mut published = msg.clone();
        if accepted && self.sup.mode() == Mode::Supervised {
            published.awaiting_approval = true;
            published.expires_at = Some(now + self.cfg.supervisor.approval_timeout_s);
        }
        self.observers.plan(&self.robot, &plan, &id);
        self.telemetry.send(Outgoing::Plan(Box::new(published)));
        let text = if accepted {
            format!(
                "plan {id} made ({}, {:.2} s, predicted peak {:.0} mA)",
                plan.behaviour,
                plan.duration,
                msg.summary.peak_ma()
            )
        } else {
            format!("plan {id} rejected: {}", msg.summary.failed_checks.join("; "))
        };
        self.event(
            if accepted { Level::Info } else { Level::Warn },
            text,
            EventKind::PlanMade { plan_id: id.clone(), accepted, behaviour: plan.behaviour.clone() },
        );
        let failed = msg.summary.failed_checks.clone();
        let fresh = self.attempt.is_none();
        if accepted || fresh {
            // A plan superseding one that waits for approval carries the same attempt on.
            self.attempt = Some(AttemptUnderWay::new(id.clone(), frame, look.clone(), plan.clone()));
        }
        let hash = msg.plan_hash.clone();
        self.plans.keep(PlanRecord { id: id.clone(), frame, look: look.clone(), plan, target, msg });
        if accepted {
            let out = self.sup.plan_ready(&id, &hash, now);
            self.apply(out)
        } else {
            self.policy.stop_trying();
            if let Some(a) = self.attempt.as_mut().filter(|_| fresh) {
                a.decide(AttemptOutcome::PlanRejected { failed });
            }
            let out = self.sup.nothing_to_do(&format!("plan {id} failed its checks"), now);
            self.apply(out)
        }
    }
}
