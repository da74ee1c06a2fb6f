//! One legipulation attempt, end to end: sense -> detect -> plan -> (approve) -> push with
//! overload monitoring -> back to stance. The robot is anything behind [`RobotIo`].

use super::adapt::{target_from_detection, trajectory_from_plan};
use super::executor::{run_trajectory, ExecOutcome, ExecReport, StopReason, TickRecord};
use legi_core::{Clock, DepthFrame, JointId, LegId, RobotError, RobotIo};
use legi_kinematics::RobotModel;
use legi_legipulation::{Behaviour, Overload, OverloadMonitor, Plan, PlanError, Planner, StartJoints};
use legi_perception::{Detector, FrameReport, NoTarget};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use thiserror::Error;

/// Which motion a tick belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    Push,
    Recovery,
}

/// Callbacks through which the shell watches a mission (Rerun, Zenoh, a report) and, in
/// supervised mode, approves the plan. All have do-nothing defaults.
pub trait MissionHooks<R: ?Sized> {
    fn frame(&mut self, _robot: &R, _depth: &DepthFrame, _detector: &Detector, _frame: &FrameReport) {}
    fn plan(&mut self, _robot: &R, _plan: &Plan, _plan_id: &str) {}
    /// Supervised mode asks here; autonomous mode never calls it.
    fn approve(&mut self, _plan: &Plan, _plan_id: &str) -> bool {
        true
    }
    fn tick(&mut self, _robot: &R, _phase: Phase, _tick: &TickRecord) {}
    fn event(&mut self, _time: f64, _level: &'static str, _text: &str) {}
}

pub struct NoHooks;
impl<R: ?Sized> MissionHooks<R> for NoHooks {}

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(tag = "outcome", rename_all = "snake_case")]
pub enum MissionOutcome {
    /// Perception found nothing a leg should touch.
    NothingToManipulate { reason: NoTarget },
    /// The plan failed its checks; nothing moved.
    PlanRejected { failed: Vec<String> },
    /// Supervised mode: the operator did not approve; nothing moved.
    NotApproved,
    /// The push ran to its end and the leg went back to stance.
    Completed,
    /// An effort passed the threshold: the push was abandoned and the leg returned to stance.
    OverloadAborted { leg: LegId, joint: JointId, effort_ma: f64 },
    /// A motor shut itself down (the monitor was too late).
    MotorShutdown { leg: LegId, joint: JointId, phase: Phase },
    /// Stopped from outside (a signal, an operator's abort): the push was abandoned and the
    /// leg returned to stance.
    Stopped { reason: String },
}

#[derive(Debug, Error)]
pub enum MissionError {
    #[error("robot: {0}")]
    Robot(#[from] RobotError),
    #[error("planner: {0}")]
    Plan(#[from] PlanError),
}

#[derive(Debug, Clone)]
pub struct MissionReport {
    pub frame: FrameReport,
    pub plan_id: Option<String>,
    pub plan: Option<Plan>,
    pub push: Option<ExecReport>,
    pub recovery_plan: Option<Plan>,
    pub recovery: Option<ExecReport>,
    pub outcome: MissionOutcome,
}

pub struct Mission<'m> {
    pub planner: Planner<'m>,
    pub detector: Detector,
    pub behaviour: Behaviour,
    /// What to do after an overload instead of returning to stance.
    pub alternative: Option<Behaviour>,
    pub supervised: bool,
    pub overload_threshold_ma: f64,
    /// Set from outside (e.g. a Ctrl-C handler) to abandon the push at the next tick.
    pub stop: Arc<AtomicBool>,
}

impl<'m> Mission<'m> {
    pub fn model(&self) -> &RobotModel {
        self.planner.model()
    }

    pub fn run<R: RobotIo + ?Sized>(
        &mut self,
        robot: &mut R,
        clock: &dyn Clock,
        plan_id: &str,
        hooks: &mut dyn MissionHooks<R>,
    ) -> Result<MissionReport, MissionError> {
        let depth = robot.depth_frame()?;
        let frame = self.detector.detect(&depth.cloud, &depth.camera_pose, clock);
        hooks.frame(robot, &depth, &self.detector, &frame);
        let detection = match frame.outcome.clone() {
            Ok(d) => d,
            Err(reason) => {
                hooks.event(robot.time(), "INFO", &format!("nothing to manipulate: {reason}"));
                return Ok(report(frame, MissionOutcome::NothingToManipulate { reason }));
            }
        };
        let target = target_from_detection(&detection);
        let state = robot.joint_states()?;
        let mut start = StartJoints::stance(self.model());
        for leg in LegId::ALL {
            start.set(leg, state.leg_positions(leg));
        }
        let plan = self.planner.plan_from(&self.behaviour, Some(&target), &start, &[])?;
        hooks.plan(robot, &plan, plan_id);
        if !plan.accepted {
            let failed: Vec<String> = plan.failed_checks().map(|c| format!("{}: {}", c.name, c.detail)).collect();
            hooks.event(robot.time(), "WARN", &format!("plan {plan_id} rejected: {}", failed.join("; ")));
            let mut r = report(frame, MissionOutcome::PlanRejected { failed });
            r.plan = Some(plan);
            r.plan_id = Some(plan_id.to_string());
            return Ok(r);
        }
        if self.supervised && !hooks.approve(&plan, plan_id) {
            hooks.event(robot.time(), "INFO", &format!("plan {plan_id} not approved"));
            let mut r = report(frame, MissionOutcome::NotApproved);
            r.plan = Some(plan);
            r.plan_id = Some(plan_id.to_string());
            return Ok(r);
        }
        hooks.event(robot.time(), "INFO", &format!("executing plan {plan_id} ({})", plan.behaviour));

        let trajectory = trajectory_from_plan(&plan);
        let legs = trajectory.legs.clone();
        let mut monitor = OverloadMonitor::new(self.overload_threshold_ma);
        let mut tripped: Option<Overload> = None;
        let push = {
            let stop = Arc::clone(&self.stop);
            let mut check = |s: &legi_core::RobotState| {
                if stop.load(Ordering::SeqCst) {
                    return Some(StopReason::Requested("stop requested".to_string()));
                }
                let efforts: Vec<(LegId, [f64; 5])> = legs.iter().map(|l| (*l, s.leg_efforts(*l))).collect();
                monitor.tick(&efforts).map(|o| {
                    tripped = Some(o);
                    StopReason::Overload { leg: o.leg, joint: o.joint.index(), effort_ma: o.effort_ma }
                })
            };
            let mut observe = |r: &R, t: &TickRecord| hooks.tick(r, Phase::Push, t);
            run_trajectory(robot, &trajectory, &mut check, &mut observe)?
        };

        let mut outcome = match &push.outcome {
            ExecOutcome::Completed => MissionOutcome::Completed,
            ExecOutcome::Stopped { reason: StopReason::Overload { leg, joint, effort_ma }, .. } => {
                hooks.event(
                    robot.time(),
                    "WARN",
                    &format!("overload: {leg} {} at {effort_ma:.0} mA; abandoning the push", JointId::ALL[*joint]),
                );
                MissionOutcome::OverloadAborted { leg: *leg, joint: JointId::ALL[*joint], effort_ma: *effort_ma }
            }
            ExecOutcome::Stopped { reason: StopReason::MotorShutdown { leg, joint }, .. } => {
                hooks.event(robot.time(), "ERROR", &format!("motor shutdown: {leg} {}", JointId::ALL[*joint]));
                MissionOutcome::MotorShutdown { leg: *leg, joint: JointId::ALL[*joint], phase: Phase::Push }
            }
            ExecOutcome::Stopped { reason: StopReason::Requested(why), .. } => {
                hooks.event(robot.time(), "WARN", &format!("stopped: {why}; returning to stance"));
                MissionOutcome::Stopped { reason: why.clone() }
            }
        };

        // Back to stance from wherever the legs got to (an alternative behaviour after an
        // overload, if one is configured).
        let reached: Vec<(LegId, [f64; 5])> =
            trajectory.legs.iter().copied().zip(push.reached.iter().copied()).collect();
        let state = robot.joint_states()?;
        let mut start = StartJoints::stance(self.model());
        for leg in LegId::ALL {
            start.set(leg, state.leg_positions(leg));
        }
        let alternative = if tripped.is_some() { self.alternative.as_ref() } else { None };
        let recovery_plan = self.planner.plan_recovery(&reached, &start, alternative, Some(&target))?;
        let recovery_traj = trajectory_from_plan(&recovery_plan);
        let recovery = {
            let mut observe = |r: &R, t: &TickRecord| hooks.tick(r, Phase::Recovery, t);
            run_trajectory(robot, &recovery_traj, &mut |_| None, &mut observe)?
        };
        if let ExecOutcome::Stopped { reason: StopReason::MotorShutdown { leg, joint }, .. } = &recovery.outcome {
            if !matches!(outcome, MissionOutcome::MotorShutdown { .. }) {
                outcome =
                    MissionOutcome::MotorShutdown { leg: *leg, joint: JointId::ALL[*joint], phase: Phase::Recovery };
            }
        }
        hooks.event(robot.time(), "INFO", "legs back at stance");
        Ok(MissionReport {
            frame,
            plan_id: Some(plan_id.to_string()),
            plan: Some(plan),
            push: Some(push),
            recovery_plan: Some(recovery_plan),
            recovery: Some(recovery),
            outcome,
        })
    }
}

fn report(frame: FrameReport, outcome: MissionOutcome) -> MissionReport {
    MissionReport { frame, plan_id: None, plan: None, push: None, recovery_plan: None, recovery: None, outcome }
}
