//! Moving the legs: the approved push with the overload monitor on the legs in use, the return
//! to stance after it (or the alternative behaviour after an overload), a freeze on an E-Stop
//! or a fault. One control tick per [`ControlLoop::step`]; every tick's efforts are published
//! in batches.

use super::attempt::AttemptOutcome;
use super::telemetry::{Outgoing, Stream};
use super::{ControlError, ControlLoop};
use legi_core::{JointId, LegId, LegJointCommand, RobotError, RobotIo, RobotState};
use legi_legipulation::motion::{ExecOutcome, JointTrajectory, Motion, Step, StopReason, TickRecord};
use legi_legipulation::{ObstacleTarget, OverloadMonitor, StartJoints};
use legi_protocol::{EffortBatch, EffortSample, EventKind, Level, MotionPhase};

/// A tip further than this from its stance is away from stance, m.
const AWAY_FROM_STANCE_M: f64 = 0.005;

/// The motion under way.
pub(super) struct ActiveMotion {
    plan_id: String,
    phase: MotionPhase,
    motion: Motion,
    /// Watching the push; the return to stance is not watched (it must run to protect the
    /// motors).
    monitor: Option<OverloadMonitor>,
    target: Option<ObstacleTarget>,
    /// Ticks not yet published.
    samples: Vec<EffortSample>,
}

impl ActiveMotion {
    pub(super) fn phase(&self) -> MotionPhase {
        self.phase
    }
}

impl<R: RobotIo> ControlLoop<'_, R> {
    /// Starts the push of a kept plan: its first joint command goes out at once.
    pub(super) fn start_push(&mut self, plan_id: &str) -> Result<(), ControlError> {
        let Some(rec) = self.plans.get(plan_id) else {
            return Err(ControlError::Robot(RobotError::InvalidCommand(format!("plan {plan_id} is not kept"))));
        };
        let trajectory = JointTrajectory::from_plan(&rec.plan);
        let target = rec.target.clone();
        self.last_leg = rec.plan.legs.first().map(|l| l.leg);
        self.last_stepped = rec.plan.posing.as_ref().is_some_and(|p| !p.steps.is_empty());
        let motion = Motion::start(&mut self.robot, trajectory)?;
        self.last_target = Some(target.clone());
        self.last_plan_id = plan_id.to_string();
        self.policy.push_started();
        if let Some(a) = self.attempt.as_mut() {
            // The plan approved may be a newer one than the attempt began with.
            a.report.plan_id = plan_id.to_string();
            a.report.plan = rec.plan.clone();
            a.report.frame = rec.frame;
            a.report.look = rec.look.clone();
        }
        if motion.prime(&mut self.robot)? {
            self.motion_started(plan_id, MotionPhase::Push);
        }
        self.motion = Some(ActiveMotion {
            plan_id: plan_id.to_string(),
            phase: MotionPhase::Push,
            motion,
            monitor: Some(OverloadMonitor::new(self.threshold_ma)),
            target: Some(target),
            samples: Vec::new(),
        });
        Ok(())
    }

    /// Back to stance from wherever the legs are (or the alternative behaviour after an
    /// overload). `why` is what stopped a push still under way.
    pub(super) fn start_recovery(&mut self, why: &str) -> Result<(), ControlError> {
        let (plan_id, target, legs, after_overload) = match self.motion.take() {
            Some(m) if m.phase == MotionPhase::Recovery => {
                self.motion = Some(m);
                return Ok(());
            }
            Some(mut m) => {
                self.flush_efforts(&mut m);
                let tripped = m.monitor.as_ref().and_then(|mo| mo.tripped()).is_some();
                let report = m.motion.stop(StopReason::Requested(why.to_string()));
                self.motion_ended(&m.plan_id, MotionPhase::Push, if tripped { "overload" } else { "stopped" });
                if let Some(a) = self.attempt.as_mut() {
                    a.decide(AttemptOutcome::Stopped { reason: why.to_string() });
                    if a.report.push.is_none() {
                        a.report.push = Some(report.clone());
                    }
                }
                let legs: Vec<(LegId, [f64; 5])> = m.motion.legs().iter().copied().zip(report.reached).collect();
                (m.plan_id, m.target, legs, tripped)
            }
            None => {
                // After a push, or an E-Stop: every leg away from stance goes back.
                let legs = self.legs_away_from_stance()?;
                (self.last_plan_id.clone(), self.last_target.clone(), legs, false)
            }
        };
        let start = StartJoints::measured(&self.robot.joint_states()?);
        if self.body_pose != legi_core::BodyPose::NEUTRAL && self.last_stepped {
            // A stepped push stopped at or near its stand-off: the legs off the floor back to
            // stance there, then the walk back to where the robot stood.
            let plan = self.planner.plan_walk_back(&start, self.body_pose, target.as_ref())?;
            return self.start_recovery_motion(plan_id, target, &plan);
        }
        if self.body_pose != legi_core::BodyPose::NEUTRAL {
            // A posed push stopped midway: its leg back to its safe pose, the body back over
            // the planted feet, then the leg to stance (the standing legs never lift).
            if let Some(leg) = self.last_leg {
                let plan = self.planner.plan_unpose(&self.behaviour, leg, &start, self.body_pose)?;
                return self.start_recovery_motion(plan_id, target, &plan);
            }
        }
        if legs.is_empty() {
            let now = self.robot.time();
            let out = self.sup.stance_reached(now);
            return self.apply(out);
        }
        let alternative = if after_overload { self.alternative.as_ref() } else { None };
        let plan = self.planner.plan_recovery(&legs, &start, alternative, target.as_ref())?;
        self.start_recovery_motion(plan_id, target, &plan)
    }

    fn start_recovery_motion(
        &mut self,
        plan_id: String,
        target: Option<ObstacleTarget>,
        plan: &legi_legipulation::Plan,
    ) -> Result<(), ControlError> {
        let motion = Motion::start(&mut self.robot, JointTrajectory::from_plan(plan))?;
        if motion.prime(&mut self.robot)? {
            self.motion_started(&plan_id, MotionPhase::Recovery);
        }
        self.motion = Some(ActiveMotion {
            plan_id,
            phase: MotionPhase::Recovery,
            motion,
            monitor: None,
            target,
            samples: Vec::new(),
        });
        Ok(())
    }

    /// Legs whose tip is away from its stance, with their joint angles.
    pub(super) fn legs_away_from_stance(&mut self) -> Result<Vec<(LegId, [f64; 5])>, ControlError> {
        let s = self.robot.joint_states()?;
        let stepped = self.last_stepped;
        Ok(LegId::ALL
            .iter()
            .map(|l| (*l, s.leg_positions(*l)))
            .filter(|(l, q)| {
                let leg = self.model.leg(*l);
                let tip = leg.fk(q).translation.vector;
                let stance = leg.fk(&leg.stance_joints()).translation.vector;
                // A foot a walk put down off its stance (its stance taken by the pushed
                // obstacle) stays where it stands: a return to stance would step onto it.
                let placed_by_walk = stepped && (tip.z - stance.z).abs() < AWAY_FROM_STANCE_M;
                (tip - stance).norm() > AWAY_FROM_STANCE_M && !placed_by_walk
            })
            .collect())
    }

    /// Every joint holds where it is; a motion under way ends there.
    pub(super) fn freeze(&mut self, why: &str) -> Result<(), ControlError> {
        if let Some(mut m) = self.motion.take() {
            self.flush_efforts(&mut m);
            self.motion_ended(&m.plan_id, m.phase, "frozen");
            let report = m.motion.stop(StopReason::Requested(why.to_string()));
            if let Some(a) = self.attempt.as_mut() {
                a.decide(AttemptOutcome::Stopped { reason: why.to_string() });
                match m.phase {
                    MotionPhase::Push => a.report.push = Some(report),
                    MotionPhase::Recovery => a.report.recovery = Some(report),
                }
            }
        }
        let s = self.robot.joint_states()?;
        let hold: Vec<LegJointCommand> =
            LegId::ALL.iter().map(|l| LegJointCommand { leg: *l, positions: s.leg_positions(*l) }).collect();
        self.robot.command_joints(&hold)?;
        Ok(())
    }

    fn motion_started(&mut self, plan_id: &str, phase: MotionPhase) {
        self.event(
            Level::Info,
            format!("{} of {plan_id}: first joint command", format!("{phase:?}").to_lowercase()),
            EventKind::MotionStarted { plan_id: plan_id.to_string(), phase },
        );
    }

    fn motion_ended(&mut self, plan_id: &str, phase: MotionPhase, outcome: &str) {
        let level = if outcome == "completed" { Level::Info } else { Level::Warn };
        self.event(
            level,
            format!("{phase:?} of {plan_id} ended: {outcome}").to_lowercase(),
            EventKind::MotionEnded { plan_id: plan_id.to_string(), phase, outcome: outcome.to_string() },
        );
    }

    /// Publishes the ticks not yet published.
    fn flush_efforts(&mut self, m: &mut ActiveMotion) {
        if m.samples.is_empty() {
            return;
        }
        let header = self.telemetry.header(Stream::Efforts, self.robot.time());
        let batch = EffortBatch {
            header,
            plan_id: m.plan_id.clone(),
            phase: m.phase,
            legs: m.motion.legs().to_vec(),
            threshold_ma: self.threshold_ma,
            shutdown_ma: self.model.motor.shutdown_ma,
            control_period_s: self.robot.control_period(),
            samples: std::mem::take(&mut m.samples),
        };
        self.telemetry.send(Outgoing::Efforts(Box::new(batch)));
    }

    /// One tick of the motion under way, and what its end means.
    pub(super) fn motion_tick(&mut self) -> Result<(), ControlError> {
        let Some(mut m) = self.motion.take() else { return Ok(()) };
        let (step, record) = {
            let monitor = &mut m.monitor;
            let legs = m.motion.legs().to_vec();
            let mut check = |s: &RobotState| {
                let mon = monitor.as_mut()?;
                let efforts: Vec<(LegId, [f64; 5])> = legs.iter().map(|l| (*l, s.leg_efforts(*l))).collect();
                mon.tick(&efforts).map(|o| StopReason::Overload {
                    leg: o.leg,
                    joint: o.joint.index(),
                    effort_ma: o.effort_ma,
                })
            };
            m.motion.step(&mut self.robot, &mut check)?
        };
        if let Some(b) = m.motion.body() {
            self.body_pose = b;
        }
        if let Some(r) = &record {
            self.record_tick(&mut m, r);
        }
        let Step::Finished(report) = step else {
            self.motion = Some(m);
            return Ok(());
        };
        self.flush_efforts(&mut m);
        let now = self.robot.time();
        if let Some(a) = self.attempt.as_mut() {
            match m.phase {
                MotionPhase::Push => a.report.push = Some(report.clone()),
                MotionPhase::Recovery => a.report.recovery = Some(report.clone()),
            }
        }
        match (&report.outcome, m.phase) {
            (ExecOutcome::Stopped { reason: StopReason::MotorShutdown { leg, joint }, .. }, phase) => {
                let (leg, joint) = (*leg, JointId::ALL[*joint]);
                self.motion_ended(&m.plan_id, phase, "motor shutdown");
                self.event(
                    Level::Error,
                    format!("motor shutdown: {leg} {joint}"),
                    EventKind::MotorShutdown { leg, joint },
                );
                if let Some(a) = self.attempt.as_mut() {
                    match phase {
                        MotionPhase::Push => a.decide(AttemptOutcome::MotorShutdown { leg, joint, phase }),
                        MotionPhase::Recovery => a.motor_shutdown_on_return(leg, joint),
                    }
                }
                let out = self.sup.fault(&format!("motor {leg} {joint} shut down"), now);
                self.apply(out)
            }
            (ExecOutcome::Stopped { reason: StopReason::Overload { leg, joint, effort_ma }, .. }, _) => {
                let (leg, joint, effort_ma) = (*leg, JointId::ALL[*joint], *effort_ma);
                self.overloads += 1;
                self.event(
                    Level::Warn,
                    format!(
                        "overload: {leg} {joint} at {effort_ma:.0} mA (threshold {:.0}); abandoning the push",
                        self.threshold_ma
                    ),
                    EventKind::Overload { leg, joint, effort_ma, threshold_ma: self.threshold_ma },
                );
                if let Some(a) = self.attempt.as_mut() {
                    a.decide(AttemptOutcome::OverloadAborted { leg, joint, effort_ma });
                }
                // Pushing again would load the same joint again (a heavy or fixed obstacle).
                self.policy.stop_trying();
                // start_recovery reads the tripped monitor from the motion.
                self.motion = Some(m);
                let out = self.sup.overload(&format!("{leg} {joint} at {effort_ma:.0} mA"), now);
                self.apply(out)
            }
            (ExecOutcome::Stopped { reason, .. }, phase) => {
                self.motion_ended(&m.plan_id, phase, &format!("{reason:?}"));
                Ok(())
            }
            (ExecOutcome::Completed, MotionPhase::Push) => {
                self.motion_ended(&m.plan_id, MotionPhase::Push, "completed");
                if let Some(a) = self.attempt.as_mut() {
                    a.decide(AttemptOutcome::Completed);
                }
                let out = self.sup.motion_finished(now);
                self.apply(out)
            }
            (ExecOutcome::Completed, MotionPhase::Recovery) => {
                self.motion_ended(&m.plan_id, MotionPhase::Recovery, "completed");
                // A fresh look after the motion, not a frame from before it.
                self.next_frame_at = now;
                let out = self.sup.stance_reached(now);
                self.apply(out)
            }
        }
    }

    fn record_tick(&mut self, m: &mut ActiveMotion, r: &TickRecord) {
        self.observers.tick(&self.robot, m.phase, r);
        let legs = m.motion.legs();
        m.samples.push(EffortSample {
            tick: r.tick as u64,
            robot_time: r.time,
            effort_ma: legs.iter().map(|l| r.state.leg_efforts(*l)).collect(),
            position_rad: legs.iter().map(|l| r.state.leg_positions(*l)).collect(),
            commanded_rad: r.commanded.clone(),
        });
        if m.samples.len() >= self.cfg.link.effort_batch_ticks {
            self.flush_efforts(m);
        }
    }
}
