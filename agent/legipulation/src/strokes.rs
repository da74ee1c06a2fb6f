//! Pushing in strokes: one stroke of the leg moves an obstacle only as far as the leg's
//! workspace allows (about 0.11 m for the Table 1 box on the Bullet proxy, where leaving the
//! corridor takes about 0.25 m). When a stepped push is predicted to leave the obstacle in the
//! path, the planner plans the next stepped push against where the last one is predicted to
//! leave it, up to `max_strokes`, and joins them into one plan: one attempt of the loop, as a
//! person shoves a box aside in several pushes. The prediction is each push's carried distance
//! (the tip's travel past the obstacle's face, an upper bound); the loop's second look checks
//! what really happened and plans again if the obstacle is still there.

use crate::behaviour::Behaviour;
use crate::checks::pushed_by;
use crate::corridor::Corridor;
use crate::error::PlanError;
use crate::plan::{Check, LegEffort, LegPlan, Plan, SegmentPlan};
use crate::planner::{Planner, StartJoints};
use crate::posing::target_seen_from;
use crate::target::ObstacleTarget;
use legi_core::BodyPose;

/// Where a stepped plan's push is predicted to leave `target` (the plan's own obstacle, in the
/// frame the robot stood in when it began); None when the plan does not walk or never pushes.
pub fn predicted_after(plan: &Plan, target: &ObstacleTarget) -> Option<ObstacleTarget> {
    let posing = plan.posing.as_ref().filter(|p| !p.steps.is_empty())?;
    pushed_from(plan.legs.first()?, target, &posing.pose)
}

/// Where `leg`'s push, planned with the body at `pose` (its samples in that body's frame),
/// leaves `target` (given in the frame the robot stood in): moved by the carried distance.
pub(crate) fn pushed_from(leg: &LegPlan, target: &ObstacleTarget, pose: &BodyPose) -> Option<ObstacleTarget> {
    let d = pushed_by(leg, &target_seen_from(target, pose))?;
    let (c, s) = (pose.yaw.cos(), pose.yaw.sin());
    let moved = [target.centre[0] + c * d[0] - s * d[1], target.centre[1] + s * d[0] + c * d[1], target.centre[2]];
    Some(ObstacleTarget::from_box(moved, target.extents, target.yaw).with_standard_key_points())
}

/// Every leg's joints at the plan's last sample.
fn end_joints(plan: &Plan, start: &StartJoints) -> StartJoints {
    let mut end = *start;
    for l in &plan.legs {
        if let Some(s) = l.samples.last() {
            end.set(l.leg, s.joints);
        }
    }
    if let Some(p) = &plan.posing {
        for t in &p.support {
            if let Some(q) = t.joints.last() {
                end.set(t.leg, *q);
            }
        }
    }
    end
}

impl Planner<'_> {
    /// `first` (a stepped plan of `behaviour` against `target` from `start`) followed by more
    /// stepped strokes while the obstacle is predicted to stay in the path, up to the config's
    /// `max_strokes` in all. A stroke that cannot be planned ends the chain: the plan so far is
    /// returned (its checks say how many strokes and why no more).
    pub(crate) fn plan_strokes(
        &self,
        behaviour: &Behaviour,
        target: &ObstacleTarget,
        start: &StartJoints,
        first: Plan,
    ) -> Result<Plan, PlanError> {
        let corridor = Corridor::for_model(self.model(), self.config().corridor_margin_m);
        let mut plan = first;
        let mut at = target.clone();
        let mut from = *start;
        let mut strokes = 1;
        let mut why_stop = String::new();
        while strokes < self.config().max_strokes {
            let Some(next_target) = predicted_after(&plan, &at) else { break };
            if !corridor.blocked_by_box(&next_target) {
                why_stop = format!("predicted clear of the path after {strokes} stroke(s)");
                break;
            }
            from = end_joints(&plan, &from);
            match self.plan_stepped(behaviour, &next_target, &from)? {
                Some(Ok(next)) => {
                    plan = join(plan, next, strokes + 1);
                    strokes += 1;
                    at = next_target;
                }
                Some(Err(refusal)) => {
                    why_stop = format!("no stroke {} ({})", strokes + 1, refusal.detail);
                    break;
                }
                None => break,
            }
        }
        if strokes > 1 || !why_stop.is_empty() {
            let leg = plan.legs.first().map(|l| l.leg);
            plan.checks.push(Check {
                name: "strokes".into(),
                leg,
                status: crate::plan::CheckStatus::Pass,
                failures: 0,
                first_failure_time: None,
                detail: format!("{strokes} stepped stroke(s) in this plan; {why_stop}"),
            });
        }
        Ok(plan)
    }
}

/// `b` run after `a`: one plan, `b`'s times after `a`'s end, its checks labelled as stroke `n`.
fn join(mut a: Plan, b: Plan, n: usize) -> Plan {
    let offset = a.duration;
    if let (Some(la), Some(lb)) = (a.legs.first_mut(), b.legs.first()) {
        let seg0 = la.segments.len();
        la.segments.extend(lb.segments.iter().map(|s| SegmentPlan { start_time: s.start_time + offset, ..s.clone() }));
        // b's first sample is where a ends.
        la.samples.extend(lb.samples.iter().skip(1).map(|s| crate::plan::Sample {
            time: s.time + offset,
            segment: s.segment + seg0,
            ..s.clone()
        }));
        // The last stroke's contact: what the prediction of the next stroke reads.
        la.contact_time = lb.contact_time.map(|t| t + offset).or(la.contact_time);
    }
    // The last stroke's stand-off: with its contact time, what the next prediction reads.
    if let (Some(pa), Some(pb)) = (a.posing.as_mut(), b.posing.as_ref()) {
        pa.body.extend(pb.body.iter().skip(1).copied());
        for (ta, tb) in pa.support.iter_mut().zip(&pb.support) {
            ta.joints.extend(tb.joints.iter().skip(1).copied());
        }
        pa.steps.extend(
            pb.steps.iter().map(|s| crate::stepping::GaitStep { start_time: s.start_time + offset, ..s.clone() }),
        );
        pa.min_margin_m = pa.min_margin_m.min(pb.min_margin_m);
        pa.pose = pb.pose;
    }
    a.checks.extend(b.checks_of_part(&format!("stroke {n}")));
    for eb in &b.effort.legs {
        match a.effort.legs.iter_mut().find(|e| e.leg == eb.leg) {
            Some(ea) => merge_effort(ea, eb, offset),
            None => a.effort.legs.push(eb.clone()),
        }
    }
    a.accepted = a.accepted && b.accepted;
    a.duration = offset + b.duration;
    a
}

/// The larger of two legs' peaks per joint, `b`'s times after `offset`.
fn merge_effort(a: &mut LegEffort, b: &LegEffort, offset: f64) {
    for j in 0..a.peak_effort_ma.len() {
        if b.peak_effort_ma[j] > a.peak_effort_ma[j] {
            a.peak_effort_ma[j] = b.peak_effort_ma[j];
            a.peak_time[j] = b.peak_time[j] + offset;
        }
    }
    a.over_threshold |= b.over_threshold;
}
