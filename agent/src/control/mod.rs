//! The agent's one control loop: sense -> detect -> plan -> (approve) -> push with the overload
//! monitor -> back to stance, one control tick per [`ControlLoop::step`]. `agent run`, `agent
//! sim`, each trial of `agent experiment` and the Rerun benchmark all run this loop; what differs
//! is only what sits around it (Zenoh, a terminal operator, a judge).
//!
//! It owns the robot and the supervisor. No network and no wall clock inside: commands arrive
//! through a channel and are served between ticks; everything it publishes goes to an
//! [`Outbox`]; time is the robot's, so tests run it on simulated time with a channel for an
//! outbox.
//!
//! - [`telemetry`](self::telemetry): what it publishes, numbered per stream.
//! - [`commands`](self::commands): operators' commands, answered and logged.
//! - [`sensing`](self::sensing): perception frames and what follows from them.
//! - [`plans`](self::plans): the plans made and kept.
//! - [`policy`](self::policy): when to push (the corridor, the attempts allowed).
//! - [`motion`](self::motion): the push, the overload monitor, the return to stance, freezing.
//! - [`attempt`](self::attempt): what one attempt did, for its judges.
//! - [`observer`](self::observer): Rerun, judges and benchmarks watching from the side.

mod attempt;
mod commands;
mod motion;
mod observer;
mod plans;
mod policy;
mod sensing;
mod telemetry;

pub use attempt::{AttemptOutcome, AttemptReport};
pub use commands::Inbound;
pub use observer::LoopObserver;
pub use sensing::{obstacle_target, Look};
pub use telemetry::{ChannelOutbox, Outbox, Outgoing};

use crate::config::AgentConfig;
use crate::supervisor::{Action, Outcome, State, Supervisor};
use attempt::AttemptUnderWay;
use commands::RecentReplies;
use legi_core::{Clock, RobotError, RobotIo};
use legi_kinematics::RobotModel;
use legi_legipulation::{Behaviour, ObstacleTarget, Plan, PlanError, Planner};
use legi_perception::Detector;
use legi_protocol::{EventKind, Level, MotionPhase};
use motion::ActiveMotion;
use observer::Observers;
use plans::PlanStore;
use policy::AttemptPolicy;
use std::sync::mpsc::Receiver;
use telemetry::Telemetry;

/// Why the loop stopped: the robot failed in a way the loop could not make safe by itself (it
/// faulted and froze the legs first whenever it still could), or a plan could not be made.
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    /// The robot boundary failed.
    #[error("robot: {0}")]
    Robot(#[from] RobotError),
    /// A plan (or the return to stance) could not be made.
    #[error("planner: {0}")]
    Plan(#[from] PlanError),
}

/// Everything a loop is made of.
pub struct LoopParts<'m, R: RobotIo> {
    /// The robot it drives.
    pub robot: R,
    /// The robot's name in the status (the simulated scenario, or the driver's name).
    pub robot_name: String,
    /// The robot's kinematic and motor model.
    pub model: &'m RobotModel,
    /// Perception, with its config.
    pub detector: Detector,
    /// What a push does.
    pub behaviour: Behaviour,
    /// What to do after an overload instead of returning to stance.
    pub alternative: Option<Behaviour>,
    /// Everything else: id, mode, rates, thresholds, attempts, timeouts.
    pub config: AgentConfig,
    /// The clock perception times its stages with.
    pub clock: Box<dyn Clock>,
    /// Wall clock in ns since the Unix epoch, for message headers.
    pub wall_ns: Box<dyn Fn() -> u64 + Send>,
    /// Where published messages go.
    pub outbox: Box<dyn Outbox>,
    /// Where operators' commands come from.
    pub inbox: Receiver<Inbound>,
    /// Who watches (Rerun, a judge, a benchmark).
    pub observers: Vec<Box<dyn LoopObserver<R>>>,
}

/// The loop. See the module documentation.
pub struct ControlLoop<'m, R: RobotIo> {
    robot: R,
    robot_name: String,
    model: &'m RobotModel,
    planner: Planner<'m>,
    detector: Detector,
    behaviour: Behaviour,
    alternative: Option<Behaviour>,
    sup: Supervisor,
    /// This run of the agent, as plan ids and the status name it.
    run_id: String,
    /// The last replies by (operator, request id): a request sent again gets its first reply.
    replies: RecentReplies,
    cfg: AgentConfig,
    clock: Box<dyn Clock>,
    inbox: Receiver<Inbound>,
    telemetry: Telemetry,
    observers: Observers<R>,
    /// Overload threshold of the monitor, mA.
    threshold_ma: f64,
    policy: AttemptPolicy,
    plans: PlanStore,
    motion: Option<ActiveMotion>,
    /// The obstacle and plan of the last push, for the return to stance after it.
    last_target: Option<ObstacleTarget>,
    /// The body's pose as the last motion left it (a posed push stopped midway leaves it posed).
    body_pose: legi_core::BodyPose,
    /// The leg the last push moved (the one to bring back from a posed body).
    last_leg: Option<legi_core::LegId>,
    /// The last push walked to a stand-off (its way back is a walk, not a body ramp).
    last_stepped: bool,
    last_plan_id: String,
    attempt: Option<AttemptUnderWay>,
    last_attempt: Option<AttemptReport>,
    attempts_ended: u64,
    last_look: Option<Look>,
    frames_seen: u64,
    overloads: u64,
    next_frame_at: f64,
    next_status_at: f64,
    shutdown_requested: bool,
    finished: bool,
    /// An E-Stop cut switched the motors off (a release switches them back on).
    motors_off: bool,
    /// Ticks paced to the wall clock that ended more than a period late.
    tick_overruns: u64,
}

impl<'m, R: RobotIo> ControlLoop<'m, R> {
    /// A loop at rest (idle, legs where they are), announced with a `started` event.
    pub fn new(p: LoopParts<'m, R>) -> Result<Self, ControlError> {
        let plan_config = legi_legipulation::PlanConfig {
            corridor_margin_m: p.config.legipulation.corridor_margin_m,
            posing: p.config.legipulation.posing,
            stepping: p.config.legipulation.stepping,
            max_strokes: p.config.legipulation.max_strokes,
            posing_effort_fraction: p.config.legipulation.posing_effort_fraction,
            // The planner's effort checks judge against the threshold the monitor watches.
            overload_threshold_ma: p.config.legipulation.overload_threshold_ma,
            ..Default::default()
        };
        let planner = Planner::new(p.model, plan_config)?;
        let threshold_ma = p.config.legipulation.overload_threshold_ma.unwrap_or(p.model.motor.overload_threshold_ma);
        let now = p.robot.time();
        // This run's id: its start in ms since the Unix epoch, in hex. Plan ids name it, so
        // an approval of a plan from before a restart is told so rather than matching anew.
        let run_id = format!("{:x}", (p.wall_ns)() / 1_000_000);
        let mut me = Self {
            sup: Supervisor::new(p.config.supervisor.clone(), p.config.mode, &run_id),
            run_id,
            replies: RecentReplies::default(),
            policy: AttemptPolicy::new(p.model, &p.config.legipulation),
            telemetry: Telemetry::new(p.outbox, p.config.robot_id.clone(), p.wall_ns),
            robot: p.robot,
            robot_name: p.robot_name,
            model: p.model,
            planner,
            detector: p.detector,
            behaviour: p.behaviour,
            alternative: p.alternative,
            cfg: p.config,
            clock: p.clock,
            inbox: p.inbox,
            observers: Observers(p.observers),
            threshold_ma,
            plans: PlanStore::default(),
            motion: None,
            last_target: None,
            body_pose: legi_core::BodyPose::NEUTRAL,
            last_leg: None,
            last_stepped: false,
            last_plan_id: "stance".into(),
            attempt: None,
            last_attempt: None,
            attempts_ended: 0,
            last_look: None,
            frames_seen: 0,
            overloads: 0,
            next_frame_at: now,
            next_status_at: now,
            shutdown_requested: false,
            finished: false,
            motors_off: false,
            tick_overruns: 0,
        };
        let (mode, robot) = (me.sup.mode(), me.robot_name.clone());
        me.event(Level::Info, format!("agent up: {mode} mode, robot {robot}"), EventKind::Started { mode, robot });
        me.publish_status();
        Ok(me)
    }

    /// The robot, to read (its clock, a simulator's world). Commands go through the loop.
    pub fn robot(&self) -> &R {
        &self.robot
    }

    /// The robot back, once the loop is done with it.
    pub fn into_robot(self) -> R {
        self.robot
    }

    /// The state machine: state, mode, lease, pending plan.
    pub fn supervisor(&self) -> &Supervisor {
        &self.sup
    }

    /// The robot's id on the fleet.
    pub fn robot_id(&self) -> &str {
        &self.cfg.robot_id
    }

    /// A plan the loop still keeps (the last 16).
    pub fn plan(&self, plan_id: &str) -> Option<&Plan> {
        self.plans.get(plan_id).map(|p| &p.plan)
    }

    /// A plan's content hash, as its `plans` message gives it (what an approval names).
    pub fn plan_hash(&self, plan_id: &str) -> Option<&str> {
        self.plans.get(plan_id).map(|p| p.msg.plan_hash.as_str())
    }

    /// The last perception frame and what the loop made of it.
    pub fn last_look(&self) -> Option<&Look> {
        self.last_look.as_ref()
    }

    /// An attempt is under way: a plan was made and its motion (or approval) is not over.
    pub fn attempt_under_way(&self) -> bool {
        self.attempt.is_some()
    }

    /// No attempt is left on the obstacle in the path: `legipulation.max_attempts` were made,
    /// or a plan was rejected or a push overloaded a joint (the count restarts when the path is
    /// clear, on an abort or a mode change).
    pub fn attempts_exhausted(&self) -> bool {
        !self.policy.may_try()
    }

    /// The last attempt that ended, and how many have.
    pub fn last_attempt(&self) -> (Option<&AttemptReport>, u64) {
        (self.last_attempt.as_ref(), self.attempts_ended)
    }

    /// Asks the loop to stop at its next safe point: a push is abandoned and the leg returns
    /// to stance first; a plan waiting for approval is dropped; a frozen robot stays frozen.
    pub fn request_shutdown(&mut self) -> Result<(), ControlError> {
        if self.shutdown_requested {
            return Ok(());
        }
        self.shutdown_requested = true;
        let pushing = self.motion.as_ref().is_some_and(|m| m.phase() == MotionPhase::Push);
        let waiting = matches!(self.sup.state(), State::AwaitingApproval | State::Sensing | State::PlanReady);
        if pushing || waiting {
            let now = self.robot.time();
            let out = self.sup.abort("shutdown requested", now);
            if let Err(e) = self.apply(out) {
                self.fault(&e.to_string())?;
            }
        }
        Ok(())
    }

    /// True once a requested shutdown has been carried out (legs at stance, or frozen).
    pub fn finished(&self) -> bool {
        self.finished
    }

    /// One control tick: commands, timers, then either a motion tick or (when looking for
    /// obstacles) perception at its rate; the robot advances exactly one tick.
    pub fn step(&mut self) -> Result<(), ControlError> {
        // E-Stops first, then timers: a lease or an approval that lapsed by now is gone before
        // any other command of this tick is served.
        let waiting = self.serve_estops_first()?;
        let now = self.robot.time();
        let out = self.sup.tick(now);
        self.apply(out)?;
        self.serve(waiting)?;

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

    /// The robot failed: say so, freeze the legs, and end the attempt under way.
    fn fault(&mut self, detail: &str) -> Result<(), ControlError> {
        let now = self.robot.time();
        self.event(Level::Error, format!("fault: {detail}"), EventKind::Fault { detail: detail.to_string() });
        if let Some(a) = self.attempt.as_mut() {
            a.decide(AttemptOutcome::Fault { detail: detail.to_string() });
        }
        let out = self.sup.fault(detail, now);
        self.apply(out)
    }

    /// Publishes the supervisor's transitions, carries out its action, and ends the attempt
    /// under way once the robot is at rest.
    fn apply(&mut self, out: Outcome) -> Result<(), ControlError> {
        let changed = !out.transitions.is_empty();
        // What started the transitions: why a push ends, when the action ends it.
        let why = out.transitions.first().map(|t| t.reason.clone()).unwrap_or_default();
        for t in out.transitions {
            let level = if t.to == State::Fault { Level::Error } else { Level::Info };
            self.event(level, format!("{} -> {}: {}", t.from, t.to, t.reason), EventKind::Transition { transition: t });
        }
        match out.action {
            Some(Action::Execute { plan_id }) => self.start_push(&plan_id)?,
            Some(Action::ReturnToStance) => self.start_recovery(&why)?,
            Some(Action::Freeze) => self.freeze(&why)?,
            Some(Action::CutMotors { reason }) => {
                self.freeze(&reason)?;
                match self.robot.set_motors(false) {
                    Ok(()) => {
                        self.motors_off = true;
                        // Also when the robot was stopped already (settled at stance before the
                        // cut timeout): no transition then says it.
                        self.event(Level::Warn, format!("motors switched off: {reason}"), EventKind::Note);
                    }
                    Err(e) => {
                        // The joints hold where they are; power must be cut at the robot.
                        let text = format!("motors could not be switched off ({e}): the joints hold where they are");
                        self.event(Level::Error, text, EventKind::Note);
                    }
                }
            }
            // Only motors this loop switched off are switched back on.
            Some(Action::RestoreMotors) if std::mem::take(&mut self.motors_off) => self.robot.set_motors(true)?,
            Some(Action::RestoreMotors) => {}
            None => {}
        }
        if changed {
            self.publish_current_plan();
            self.publish_status();
        }
        self.end_attempt_at_rest();
        Ok(())
    }

    /// An attempt is over when nothing moves and the robot is idle, stopped or faulted.
    fn end_attempt_at_rest(&mut self) {
        let at_rest = self.motion.is_none() && matches!(self.sup.state(), State::Idle | State::Stopped | State::Fault);
        if !at_rest {
            return;
        }
        if let Some(a) = self.attempt.take() {
            self.attempts_ended += 1;
            self.observers.attempt(&a.report);
            self.last_attempt = Some(a.report);
        }
    }
}
