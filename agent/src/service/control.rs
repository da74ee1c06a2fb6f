//! The agent's control loop: one control tick per [`ControlLoop::step`]. It owns the robot
//! and the supervisor; commands arrive through a channel and are answered at the next tick;
//! everything it publishes goes to an [`Outbox`]. No Zenoh here, so it runs in tests on
//! simulated time with a channel for an outbox.

use super::config::AgentConfig;
use crate::runtime::adapt::{target_from_detection, trajectory_from_plan};
use crate::runtime::{ExecOutcome, Motion, Step, StopReason, TickRecord};
use crate::supervisor::{Action, Outcome, State, Supervisor};
use crate::trial::Corridor;
use legi_core::{Clock, JointId, LegId, LegJointCommand, RobotError, RobotIo};
use legi_kinematics::RobotModel;
use legi_legipulation::{Behaviour, ObstacleTarget, OverloadMonitor, Plan, PlanError, Planner, StartJoints};
use legi_perception::{Detection, Detector};
use legi_protocol::{
    Command, CommandReply, CommandRequest, DetectionMsg, DetectionResult, EffortBatch, EffortSample, Event, EventKind,
    Header, LeaseInfo, Level, MotionPhase, PlanMsg, ReplyResult, RequestError, Status, SCHEMA_VERSION,
};
use std::collections::VecDeque;
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender, TryRecvError};

/// What the loop publishes. The link turns each into a Zenoh put.
#[derive(Debug, Clone)]
pub enum Outgoing {
    Status(Box<Status>),
    Detection(Box<DetectionMsg>),
    Plan(Box<PlanMsg>),
    /// The plan the `plan` queryable answers with from now on (None: no plan).
    CurrentPlan(Option<Box<PlanMsg>>),
    Efforts(Box<EffortBatch>),
    Event(Box<Event>),
}

/// Where published messages go. `send` must not block the loop for long.
pub trait Outbox: Send {
    fn send(&mut self, msg: Outgoing);
    /// Messages dropped so far because the link could not keep up.
    fn dropped(&self) -> u64 {
        0
    }
}

impl Outbox for Sender<Outgoing> {
    fn send(&mut self, msg: Outgoing) {
        let _ = Sender::send(self, msg);
    }
}

/// What reaches the loop from operators.
#[derive(Debug)]
pub enum Inbound {
    /// A well-formed request for this robot; the reply goes back on `reply`.
    Command { request: CommandRequest, reply: Sender<CommandReply> },
    /// A request the link refused before it reached the loop: logged as an event.
    Refused { request_id: Option<String>, error: RequestError },
}

/// Watches the loop from the side (Rerun): sees every frame, plan, tick and event. Default
/// methods do nothing; an observer must not block.
pub trait LoopObserver<R>: Send {
    fn frame(
        &mut self,
        _robot: &R,
        _depth: &legi_core::DepthFrame,
        _detector: &Detector,
        _frame: &legi_perception::FrameReport,
    ) {
    }
    fn plan(&mut self, _robot: &R, _plan: &Plan, _plan_id: &str) {}
    fn tick(&mut self, _robot: &R, _tick: &TickRecord) {}
    fn event(&mut self, _event: &Event) {}
}

#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    #[error("robot: {0}")]
    Robot(#[from] RobotError),
    #[error("planner: {0}")]
    Plan(#[from] PlanError),
}

struct PlanRecord {
    id: String,
    plan: Plan,
    target: ObstacleTarget,
    msg: PlanMsg,
}

struct ActiveMotion {
    plan_id: String,
    phase: MotionPhase,
    motion: Motion,
    monitor: Option<OverloadMonitor>,
    target: Option<ObstacleTarget>,
    samples: Vec<EffortSample>,
}

/// Message counters per topic, so receivers can see loss.
#[derive(Default)]
struct Seqs {
    status: u64,
    detection: u64,
    plan: u64,
    efforts: u64,
    event: u64,
}

const PLANS_KEPT: usize = 16;

pub struct ControlLoop<'m, R: RobotIo> {
    pub robot: R,
    robot_name: String,
    model: &'m RobotModel,
    planner: Planner<'m>,
    detector: Detector,
    behaviour: Behaviour,
    alternative: Option<Behaviour>,
    sup: Supervisor,
    cfg: AgentConfig,
    clock: Box<dyn Clock>,
    wall_ns: Box<dyn Fn() -> u64 + Send>,
    out: Box<dyn Outbox>,
    inbox: Receiver<Inbound>,
    observer: Option<Box<dyn LoopObserver<R>>>,
    threshold_ma: f64,
    corridor: Corridor,
    motion: Option<ActiveMotion>,
    /// The obstacle and plan of the last push, for the return to stance after it.
    last_target: Option<ObstacleTarget>,
    last_plan_id: String,
    plans: VecDeque<PlanRecord>,
    seq: Seqs,
    frame: u64,
    plan_count: u64,
    overloads: u64,
    next_frame_at: f64,
    next_status_at: f64,
    attempts: u32,
    gave_up_noted: bool,
    /// The loop stops at the next safe point (after a push returned to stance).
    pub shutdown_requested: bool,
    finished: bool,
}

pub struct Parts<'m, R: RobotIo> {
    pub robot: R,
    pub robot_name: String,
    pub model: &'m RobotModel,
    pub detector: Detector,
    pub behaviour: Behaviour,
    pub alternative: Option<Behaviour>,
    pub config: AgentConfig,
    pub clock: Box<dyn Clock>,
    pub wall_ns: Box<dyn Fn() -> u64 + Send>,
    pub outbox: Box<dyn Outbox>,
    pub inbox: Receiver<Inbound>,
    pub observer: Option<Box<dyn LoopObserver<R>>>,
}

impl<'m, R: RobotIo> ControlLoop<'m, R> {
    pub fn new(p: Parts<'m, R>) -> Result<Self, ControlError> {
        let planner = Planner::new(p.model, legi_legipulation::PlanConfig::default())?;
        let threshold_ma = p.config.legipulation.overload_threshold_ma.unwrap_or(p.model.motor.overload_threshold_ma);
        let corridor = Corridor::for_model(p.model, p.config.legipulation.corridor_margin_m, 1.0);
        let now = p.robot.time();
        let mut me = Self {
            sup: Supervisor::new(p.config.supervisor.clone(), p.config.mode),
            robot: p.robot,
            robot_name: p.robot_name,
            model: p.model,
            planner,
            detector: p.detector,
            behaviour: p.behaviour,
            alternative: p.alternative,
            cfg: p.config,
            clock: p.clock,
            wall_ns: p.wall_ns,
            out: p.outbox,
            inbox: p.inbox,
            observer: p.observer,
            threshold_ma,
            corridor,
            motion: None,
            last_target: None,
            last_plan_id: "stance".into(),
            plans: VecDeque::new(),
            seq: Seqs::default(),
            frame: 0,
            plan_count: 0,
            overloads: 0,
            next_frame_at: now,
            next_status_at: now,
            attempts: 0,
            gave_up_noted: false,
            shutdown_requested: false,
            finished: false,
        };
        let (mode, robot) = (me.sup.mode(), me.robot_name.clone());
        me.event(Level::Info, format!("agent up: {mode} mode, robot {robot}"), EventKind::Started { mode, robot });
        me.publish_status();
        Ok(me)
    }

    pub fn supervisor(&self) -> &Supervisor {
        &self.sup
    }

    pub fn robot_id(&self) -> &str {
        &self.cfg.robot_id
    }

    /// Asks the loop to stop at its next safe point: a push is abandoned and the leg returns
    /// to stance first; a frozen robot stays frozen.
    pub fn request_shutdown(&mut self) {
        if self.shutdown_requested {
            return;
        }
        self.shutdown_requested = true;
        let now = self.robot.time();
        if self.motion.as_ref().is_some_and(|m| m.phase == MotionPhase::Push) {
            if let Ok(out) = self.sup.command("agent", &Command::Abort, now) {
                if let Err(e) = self.apply(out) {
                    let _ = self.fault(&e.to_string());
                }
            }
        } else if matches!(self.sup.state(), State::AwaitingApproval | State::Sensing | State::PlanReady) {
            if let Ok(out) = self.sup.command("agent", &Command::Abort, now) {
                let _ = self.apply(out);
            }
        }
    }

    /// True once a requested shutdown has been carried out (legs at stance, or frozen).
    pub fn finished(&self) -> bool {
        self.finished
    }

    fn header(&mut self, which: fn(&mut Seqs) -> &mut u64) -> Header {
        let seq = which(&mut self.seq);
        let h = Header::new(&self.cfg.robot_id, *seq, self.robot.time(), (self.wall_ns)());
        *seq += 1;
        h
    }

    fn event(&mut self, level: Level, text: String, kind: EventKind) {
        let header = self.header(|s| &mut s.event);
        let e = Event { header, level, text, kind };
        if let Some(o) = self.observer.as_mut() {
            o.event(&e);
        }
        self.out.send(Outgoing::Event(Box::new(e)));
    }

    fn status(&mut self) -> Status {
        let now = self.robot.time();
        let header = self.header(|s| &mut s.status);
        Status {
            header,
            state: self.sup.state(),
            mode: self.sup.mode(),
            lease: self
                .sup
                .lease()
                .map(|l| LeaseInfo { holder: l.holder.clone(), expires_in_s: (l.expires_at - now).max(0.0) }),
            pending_plan: self.sup.pending_plan().map(str::to_owned),
            executing_plan: self.sup.executing_plan().map(str::to_owned),
            robot: self.robot_name.clone(),
            heartbeat_period_s: self.cfg.link.status_period_s,
            detections: self.frame,
            plans: self.plan_count,
            overloads: self.overloads,
            dropped_messages: self.out.dropped(),
        }
    }

    fn publish_status(&mut self) {
        let s = self.status();
        self.next_status_at = self.robot.time() + self.cfg.link.status_period_s;
        self.out.send(Outgoing::Status(Box::new(s)));
    }

    /// One control tick: commands, timers, then either a motion tick or (when looking for
    /// obstacles) perception at its rate; the robot advances exactly one tick.
    pub fn step(&mut self) -> Result<(), ControlError> {
        self.drain_inbox();
        let now = self.robot.time();
        let out = self.sup.tick(now);
        self.apply(out)?;

        if self.motion.is_some() {
            if let Err(e) = self.motion_tick() {
                self.fault(&e.to_string())?;
            }
        } else {
            if self.shutdown_requested && !self.finished {
                self.finish("shutdown requested");
            }
            let looking = matches!(self.sup.state(), State::Idle | State::AwaitingApproval);
            if looking && !self.shutdown_requested && now + 1e-9 >= self.next_frame_at {
                self.next_frame_at = now + 1.0 / self.cfg.perception.rate_hz;
                if let Err(e) = self.perceive() {
                    self.fault(&e.to_string())?;
                }
            }
            self.robot.wait_tick()?;
        }
        if self.robot.time() + 1e-9 >= self.next_status_at {
            self.publish_status();
        }
        Ok(())
    }

    fn finish(&mut self, reason: &str) {
        self.finished = true;
        self.event(
            Level::Info,
            format!("agent stopping: {reason}"),
            EventKind::Stopping { reason: reason.to_string() },
        );
        self.publish_status();
    }

    fn fault(&mut self, detail: &str) -> Result<(), ControlError> {
        let now = self.robot.time();
        self.event(Level::Error, format!("fault: {detail}"), EventKind::Fault { detail: detail.to_string() });
        let out = self.sup.fault(detail, now);
        self.apply(out)
    }

    fn drain_inbox(&mut self) {
        loop {
            match self.inbox.try_recv() {
                Ok(msg) => self.dispatch(msg),
                Err(TryRecvError::Empty) | Err(TryRecvError::Disconnected) => return,
            }
        }
    }

    /// Serves commands as they arrive until `deadline`: the wait between two ticks when paced
    /// to the wall clock, so a command is handled when it comes, not at the next tick.
    pub fn serve_until(&mut self, deadline: std::time::Instant) {
        loop {
            let Some(wait) = deadline.checked_duration_since(std::time::Instant::now()) else { return };
            match self.inbox.recv_timeout(wait) {
                Ok(msg) => self.dispatch(msg),
                Err(RecvTimeoutError::Timeout) => return,
                Err(RecvTimeoutError::Disconnected) => {
                    std::thread::sleep(wait);
                    return;
                }
            }
        }
    }

    fn dispatch(&mut self, msg: Inbound) {
        match msg {
            Inbound::Command { request, reply } => {
                let r = self.handle(&request);
                let _ = reply.send(r);
            }
            Inbound::Refused { request_id, error } => {
                let text = format!("refused a request: {error}");
                self.event(Level::Warn, text, EventKind::Refused { operator: None, request_id, command: None, error });
            }
        }
    }

    /// Applies one operator command. Whatever happens, the reply says it and the event log
    /// records it.
    pub fn handle(&mut self, req: &CommandRequest) -> CommandReply {
        let now = self.robot.time();
        let result = self.sup.command(&req.operator, &req.command, now);
        let reply = match result {
            Ok(outcome) => {
                if matches!(req.command, Command::Abort | Command::SetMode { .. }) {
                    self.attempts = 0;
                    self.gave_up_noted = false;
                }
                // Any accepted command from the lease holder keeps the lease alive.
                if self.sup.lease().is_some_and(|l| l.holder == req.operator) && req.command != Command::Heartbeat {
                    let _ = self.sup.command(&req.operator, &Command::Heartbeat, now);
                }
                let level = if matches!(req.command, Command::Estop) { Level::Warn } else { Level::Info };
                if req.command != Command::Heartbeat {
                    self.event(
                        level,
                        format!("{} by {}", req.command.name(), req.operator),
                        EventKind::Command {
                            operator: req.operator.clone(),
                            request_id: req.request_id.clone(),
                            command: req.command.clone(),
                        },
                    );
                }
                let mut applied = self.apply(outcome);
                if applied.is_ok() && req.command == Command::ReleaseEstop {
                    // Frozen mid-motion, the legs walk back before anything else happens.
                    match self.legs_away_from_stance() {
                        Ok(away) if !away.is_empty() => {
                            let out = self.sup.recover("legs away from stance after the stop", now);
                            applied = self.apply(out);
                        }
                        Ok(_) => {}
                        Err(e) => applied = Err(e),
                    }
                }
                let message = match &applied {
                    Ok(()) => format!("{} done", req.command.name()),
                    Err(e) => format!("{} accepted, but the robot faulted: {e}", req.command.name()),
                };
                if let Err(e) = applied {
                    let _ = self.fault(&e.to_string());
                }
                let s = self.status();
                CommandReply {
                    schema_version: SCHEMA_VERSION,
                    robot_id: self.cfg.robot_id.clone(),
                    request_id: req.request_id.clone(),
                    result: ReplyResult::Ack { state: s.state, mode: s.mode, lease: s.lease, message },
                }
            }
            Err(error) => {
                self.event(
                    Level::Warn,
                    format!("refused {} from {}: {error}", req.command.name(), req.operator),
                    EventKind::Refused {
                        operator: Some(req.operator.clone()),
                        request_id: req.request_id.clone(),
                        command: Some(req.command.clone()),
                        error: error.clone(),
                    },
                );
                CommandReply::error(&self.cfg.robot_id, req.request_id.clone(), error)
            }
        };
        self.publish_status();
        reply
    }

    /// Publishes the transitions and carries out the action.
    fn apply(&mut self, out: Outcome) -> Result<(), ControlError> {
        let changed = !out.transitions.is_empty();
        for t in out.transitions {
            let level = if t.to == State::Fault { Level::Error } else { Level::Info };
            self.event(level, format!("{} -> {}: {}", t.from, t.to, t.reason), EventKind::Transition { transition: t });
        }
        match out.action {
            Some(Action::Execute { plan_id }) => self.start_push(&plan_id)?,
            Some(Action::ReturnToStance) => self.start_recovery()?,
            Some(Action::Freeze) => self.freeze()?,
            None => {}
        }
        if changed {
            self.publish_current_plan();
            self.publish_status();
        }
        Ok(())
    }

    fn publish_current_plan(&mut self) {
        let id = self.sup.pending_plan().or(self.sup.executing_plan()).map(str::to_owned);
        let expires = self.sup.pending_expires_at();
        let msg = id.and_then(|id| self.plans.iter().find(|p| p.id == id)).map(|p| {
            let mut m = p.msg.clone();
            m.awaiting_approval = self.sup.pending_plan() == Some(p.id.as_str());
            m.expires_at = if m.awaiting_approval { expires } else { None };
            Box::new(m)
        });
        self.out.send(Outgoing::CurrentPlan(msg));
    }

    fn start_push(&mut self, plan_id: &str) -> Result<(), ControlError> {
        let Some(rec) = self.plans.iter().find(|p| p.id == plan_id) else {
            return Err(ControlError::Robot(RobotError::InvalidCommand(format!("plan {plan_id} is not kept"))));
        };
        let traj = trajectory_from_plan(&rec.plan);
        let target = rec.target.clone();
        let motion = Motion::start(&mut self.robot, traj)?;
        self.last_target = Some(target.clone());
        self.last_plan_id = plan_id.to_string();
        self.attempts += 1;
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

    /// Back to stance from wherever the legs are (or the alternative behaviour after an overload).
    fn start_recovery(&mut self) -> Result<(), ControlError> {
        let (plan_id, target, legs, after_overload) = match self.motion.take() {
            Some(mut m) => {
                if m.phase == MotionPhase::Recovery {
                    self.motion = Some(m);
                    return Ok(());
                }
                self.flush_efforts(&mut m);
                let tripped = m.monitor.as_ref().and_then(|mo| mo.tripped()).is_some();
                let report = m.motion.stop(StopReason::Requested("returning to stance".into()));
                let outcome = if tripped { "overload" } else { "stopped" };
                self.motion_ended(&m.plan_id, MotionPhase::Push, outcome);
                let legs: Vec<(LegId, [f64; 5])> = m.motion.legs().iter().copied().zip(report.reached).collect();
                (m.plan_id, m.target, legs, tripped)
            }
            None => {
                // After a push, or an E-Stop: every leg away from stance goes back.
                let legs = self.legs_away_from_stance()?;
                (self.last_plan_id.clone(), self.last_target.clone(), legs, false)
            }
        };
        let s = self.robot.joint_states()?;
        let mut start = StartJoints::stance(self.model);
        for leg in LegId::ALL {
            start.set(leg, s.leg_positions(leg));
        }
        if legs.is_empty() {
            let now = self.robot.time();
            let out = self.sup.stance_reached(now);
            return self.apply(out);
        }
        let alternative = if after_overload { self.alternative.as_ref() } else { None };
        let plan = self.planner.plan_recovery(&legs, &start, alternative, target.as_ref())?;
        let motion = Motion::start(&mut self.robot, trajectory_from_plan(&plan))?;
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

    fn legs_away_from_stance(&mut self) -> Result<Vec<(LegId, [f64; 5])>, ControlError> {
        let s = self.robot.joint_states()?;
        Ok(LegId::ALL
            .iter()
            .map(|l| (*l, s.leg_positions(*l)))
            .filter(|(l, q)| {
                let leg = self.model.leg(*l);
                (leg.fk(q).translation.vector - leg.fk(&leg.stance_joints()).translation.vector).norm() > 0.005
            })
            .collect())
    }

    /// Every joint holds where it is.
    fn freeze(&mut self) -> Result<(), ControlError> {
        if let Some(mut m) = self.motion.take() {
            self.flush_efforts(&mut m);
            self.motion_ended(&m.plan_id, m.phase, "frozen");
        }
        let s = self.robot.joint_states()?;
        let hold: Vec<LegJointCommand> =
            LegId::ALL.iter().map(|l| LegJointCommand { leg: *l, positions: s.leg_positions(*l) }).collect();
        self.robot.command_joints(&hold)?;
        Ok(())
    }

    fn motion_ended(&mut self, plan_id: &str, phase: MotionPhase, outcome: &str) {
        let level = if outcome == "completed" { Level::Info } else { Level::Warn };
        self.event(
            level,
            format!("{phase:?} of {plan_id} ended: {outcome}").to_lowercase(),
            EventKind::MotionEnded { plan_id: plan_id.to_string(), phase, outcome: outcome.to_string() },
        );
    }

    fn flush_efforts(&mut self, m: &mut ActiveMotion) {
        if m.samples.is_empty() {
            return;
        }
        let header = self.header(|s| &mut s.efforts);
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
        self.out.send(Outgoing::Efforts(Box::new(batch)));
    }

    fn motion_tick(&mut self) -> Result<(), ControlError> {
        let Some(mut m) = self.motion.take() else { return Ok(()) };
        let (step, record) = {
            let monitor = &mut m.monitor;
            let legs = m.motion.legs().to_vec();
            let mut check = |s: &legi_core::RobotState| {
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
        if let Some(r) = &record {
            self.record_tick(&mut m, r);
        }
        match step {
            Step::Running => {
                self.motion = Some(m);
                Ok(())
            }
            Step::Finished(report) => {
                self.flush_efforts(&mut m);
                let now = self.robot.time();
                match (&report.outcome, m.phase) {
                    (ExecOutcome::Stopped { reason: StopReason::MotorShutdown { leg, joint }, .. }, phase) => {
                        let (leg, joint) = (*leg, JointId::ALL[*joint]);
                        self.motion_ended(&m.plan_id, phase, "motor shutdown");
                        self.event(
                            Level::Error,
                            format!("motor shutdown: {leg} {joint}"),
                            EventKind::MotorShutdown { leg, joint },
                        );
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
                        // start_recovery reads the tripped monitor from the motion.
                        self.motion = Some(m);
                        let detail = format!("{leg} {joint} at {effort_ma:.0} mA");
                        let out = self.sup.overload(&detail, now);
                        self.apply(out)
                    }
                    (ExecOutcome::Stopped { reason, .. }, phase) => {
                        self.motion_ended(&m.plan_id, phase, &format!("{reason:?}"));
                        Ok(())
                    }
                    (ExecOutcome::Completed, MotionPhase::Push) => {
                        self.motion_ended(&m.plan_id, MotionPhase::Push, "completed");
                        let out = self.sup.motion_finished(now);
                        self.apply(out)
                    }
                    (ExecOutcome::Completed, MotionPhase::Recovery) => {
                        self.motion_ended(&m.plan_id, MotionPhase::Recovery, "completed");
                        let out = self.sup.stance_reached(now);
                        // A fresh look after the motion, not a frame from before it.
                        self.next_frame_at = now;
                        self.apply(out)
                    }
                }
            }
        }
    }

    fn motion_started(&mut self, plan_id: &str, phase: MotionPhase) {
        self.event(
            Level::Info,
            format!("{} of {plan_id}: first joint command", format!("{phase:?}").to_lowercase()),
            EventKind::MotionStarted { plan_id: plan_id.to_string(), phase },
        );
    }

    fn record_tick(&mut self, m: &mut ActiveMotion, r: &TickRecord) {
        if let Some(o) = self.observer.as_mut() {
            o.tick(&self.robot, r);
        }
        let legs = m.motion.legs().to_vec();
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

    /// One perception frame; in idle it may lead to a plan, while a plan waits for approval
    /// it may supersede or withdraw it.
    fn perceive(&mut self) -> Result<(), ControlError> {
        let depth = self.robot.depth_frame()?;
        let frame = self.detector.detect(&depth.cloud, &depth.camera_pose, self.clock.as_ref());
        if let Some(o) = self.observer.as_mut() {
            o.frame(&self.robot, &depth, &self.detector, &frame);
        }
        let header = self.header(|s| &mut s.detection);
        let result = match &frame.outcome {
            Ok(d) => DetectionResult::Found { detection: Box::new(crate::wire::detection(d)) },
            Err(r) => DetectionResult::NothingToManipulate { reason: crate::wire::no_target(r) },
        };
        let n = self.frame;
        self.frame += 1;
        self.out.send(Outgoing::Detection(Box::new(DetectionMsg {
            header,
            frame: n,
            result,
            counts: crate::wire::stage_counts(&frame.counts),
            times_us: crate::wire::stage_times(&frame.times_us),
        })));
        let now = self.robot.time();
        let in_path = frame.outcome.as_ref().ok().filter(|d| self.in_path(d)).cloned();
        match (self.sup.state(), in_path) {
            (State::Idle, Some(d)) => {
                if self.attempts >= self.cfg.legipulation.max_attempts {
                    if !self.gave_up_noted {
                        self.gave_up_noted = true;
                        let text = format!(
                            "obstacle still in the path after {} attempts: not trying again until the path changes, an abort or a mode change",
                            self.attempts
                        );
                        self.event(Level::Warn, text, EventKind::Note);
                    }
                    return Ok(());
                }
                let out = self.sup.begin_sensing(now);
                self.apply(out)?;
                self.make_plan(&d, n)
            }
            (State::Idle, None) => {
                self.attempts = 0;
                self.gave_up_noted = false;
                Ok(())
            }
            (State::AwaitingApproval, Some(d)) => {
                let moved =
                    self.sup.pending_plan().and_then(|id| self.plans.iter().find(|p| p.id == id)).is_some_and(|p| {
                        let (a, b) = (p.target.centre, d.obstacle_box.centre);
                        let dist = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
                        dist > self.cfg.legipulation.replan_distance_m
                            || (p.target.yaw - d.obstacle_box.yaw).abs().to_degrees()
                                > self.cfg.legipulation.replan_yaw_deg
                    });
                if moved {
                    self.make_plan(&d, n)
                } else {
                    Ok(())
                }
            }
            (State::AwaitingApproval, None) => {
                let out = self.sup.withdraw("the obstacle is no longer in the path", now);
                self.apply(out)
            }
            _ => Ok(()),
        }
    }

    fn in_path(&self, d: &Detection) -> bool {
        let b = &d.obstacle_box;
        let (c, s) = (b.yaw.cos(), b.yaw.sin());
        let (hx, hy) = (0.5 * b.extents[0], 0.5 * b.extents[1]);
        let polygon = [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)]
            .iter()
            .map(|(x, y)| [b.centre[0] + c * x - s * y, b.centre[1] + s * x + c * y])
            .collect();
        self.corridor.blocked_by(&legi_sim::Footprint { name: String::new(), polygon, top_m: b.extents[2] })
    }

    fn make_plan(&mut self, d: &Detection, frame: u64) -> Result<(), ControlError> {
        let now = self.robot.time();
        let target = target_from_detection(d);
        let s = self.robot.joint_states()?;
        let mut start = StartJoints::stance(self.model);
        for leg in LegId::ALL {
            start.set(leg, s.leg_positions(leg));
        }
        let plan = self.planner.plan_from(&self.behaviour, Some(&target), &start, &[])?;
        self.plan_count += 1;
        let id = format!("{}-p{}", self.cfg.robot_id, self.plan_count);
        let header = self.header(|s| &mut s.plan);
        let msg = PlanMsg {
            header,
            plan_id: id.clone(),
            frame,
            awaiting_approval: false,
            expires_at: None,
            summary: crate::wire::plan_summary(&plan),
            plan: crate::wire::plan(&plan),
        };
        let accepted = plan.accepted;
        let mut published = msg.clone();
        if accepted && self.sup.mode() == legi_protocol::Mode::Supervised {
            published.awaiting_approval = true;
            published.expires_at = Some(now + self.cfg.supervisor.approval_timeout_s);
        }
        if let Some(o) = self.observer.as_mut() {
            o.plan(&self.robot, &plan, &id);
        }
        self.out.send(Outgoing::Plan(Box::new(published)));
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
        self.plans.push_back(PlanRecord { id: id.clone(), plan, target, msg });
        while self.plans.len() > PLANS_KEPT {
            self.plans.pop_front();
        }
        let out = if accepted {
            self.sup.plan_ready(&id, now)
        } else {
            self.attempts = self.cfg.legipulation.max_attempts;
            self.sup.nothing_to_do(&format!("plan {id} failed its checks"), now)
        };
        self.apply(out)
    }
}
