//! The control loop run on this machine, on a simulated robot, until it is done with the
//! obstacle: what `agent sim` runs, and each trial of `agent experiment`. The same
//! [`ControlLoop`] as `agent run`; around it only a local operator (approvals are commands through
//! the loop's inbox, as from the fleet) and a stop once the robot's own second look finds the path
//! clear or it has no attempt left, so that the result can be judged.

mod operator;
mod traces;

pub use operator::{LocalOperator, Nobody, TerminalOperator};
pub use traces::{TraceRecorder, Traces};

use crate::clock::WallClock;
use crate::config::AgentConfig;
use crate::control::{
    AttemptOutcome, AttemptReport, ChannelOutbox, ControlLoop, Inbound, Look, LoopObserver, LoopParts,
};
use crate::supervisor::State;
use legi_core::RobotIo;
use legi_kinematics::RobotModel;
use legi_legipulation::{Behaviour, Corridor};
use legi_perception::{Detector, PerceptionConfig};
use legi_protocol::{Command, CommandReply, CommandRequest, ReplyResult};
use legi_sim::{ObjectState, Scenario, SimRobot};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, Sender};
use std::sync::{Arc, Mutex};

/// The operator's name in the robot's audit log when approvals come from this machine.
pub const LOCAL_OPERATOR: &str = "local";

/// How often a held lease is renewed, robot s (the lease lapses after `lease_ttl_s`, 5 s).
const HEARTBEAT_PERIOD_S: f64 = 1.0;

/// One simulated run: the world, the robot's configuration and behaviour.
pub struct SimAttempt<'a> {
    /// The robot.
    pub model: &'a RobotModel,
    /// The world (already perturbed, for an experiment's trial).
    pub scenario: Scenario,
    /// Seed of the simulated camera's noise.
    pub seed: u64,
    /// The loop's configuration: mode, robot id, corridor margin, rates, thresholds.
    pub config: AgentConfig,
    /// What a push does.
    pub behaviour: Behaviour,
    /// Standing still before the loop starts, and after the attempt before judging, s.
    pub settle_s: f64,
}

/// What a simulated attempt left: the robot as it ended (to be judged) and what the loop saw.
pub struct SimRun {
    /// The robot after the attempt and the settling time.
    pub robot: SimRobot,
    /// The objects where they stood when the loop started.
    pub start_objects: Vec<ObjectState>,
    /// How it ended: the last attempt's outcome, or why none began.
    pub outcome: AttemptOutcome,
    /// Every attempt, in order (re-plans after a second look included).
    pub attempts: Vec<AttemptReport>,
    /// After each attempt, what the robot's next look made of the path and what was true.
    pub judgements: Vec<Judgement>,
    /// The last perception frame the loop looked at.
    pub look: Option<Look>,
    /// The series the figures plot.
    pub traces: Traces,
    /// Stopped from outside (a signal) rather than by the end of the attempt.
    pub interrupted: bool,
}

/// The robot's own judgement of the path after an attempt, beside the simulator's ground truth
/// at the same moment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct Judgement {
    /// The attempt it follows, from 1.
    pub after_attempt: usize,
    /// The robot's look found no obstacle in its corridor.
    pub robot_says_clear: bool,
    /// No object's footprint overlaps the corridor (ground truth).
    pub truly_clear: bool,
}

impl SimRun {
    /// The last attempt, if one began.
    pub fn last_attempt(&self) -> Option<&AttemptReport> {
        self.attempts.last()
    }
}

/// The path is clear on the simulator's ground truth: no object's footprint in the corridor.
pub fn truly_clear(robot: &SimRobot, corridor: &Corridor) -> bool {
    !robot.obstacle_footprints().iter().any(|f| corridor.blocked_by(&f.polygon))
}

/// Stands the robot still for `seconds`, every leg holding its command.
fn settle(robot: &mut SimRobot, seconds: f64) -> Result<(), legi_core::RobotError> {
    let ticks = (seconds / robot.control_period()).ceil() as usize;
    for _ in 0..ticks {
        robot.wait_tick()?;
    }
    Ok(())
}

/// The local operator's side of the loop's inbox: its commands and their replies.
struct LocalLink {
    inbox: Sender<Inbound>,
    replies: Vec<(String, Receiver<CommandReply>)>,
    lease_held: bool,
    last_heartbeat: f64,
}

impl LocalLink {
    fn send(&mut self, robot_id: &str, command: Command) {
        let (tx, rx) = mpsc::channel();
        let name = command.name().to_string();
        let request = CommandRequest::new(robot_id, LOCAL_OPERATOR, command);
        // The loop holds the receiver for as long as this runs.
        if self.inbox.send(Inbound::command(request, tx)).is_ok() {
            self.replies.push((name, rx));
        }
    }

    /// Says so when the loop refused one of the operator's commands.
    fn read_replies(&mut self) {
        self.replies.retain(|(name, rx)| match rx.try_recv() {
            Ok(CommandReply { result: ReplyResult::Error { message, .. }, .. }) => {
                eprintln!("{name} refused: {message}");
                false
            }
            Ok(_) => false,
            Err(mpsc::TryRecvError::Empty) => true,
            Err(mpsc::TryRecvError::Disconnected) => false,
        });
    }
}

/// Runs the loop on a fresh simulated robot until it is done with the obstacle: a look finds
/// nothing in the path (at the start, or the second look after a push), the robot has no attempt
/// left (`legipulation.max_attempts`, a rejected plan, an overload), an attempt ends any other way
/// than completed (declined, stopped, a fault), or `stop` is set (then the push is abandoned and
/// the legs return to stance). Lets the world settle and hands back what happened. `realtime`
/// paces the loop to the wall clock.
pub fn run_attempts(
    setup: SimAttempt<'_>,
    mut observers: Vec<Box<dyn LoopObserver<SimRobot>>>,
    operator: &mut dyn LocalOperator,
    stop: &AtomicBool,
) -> anyhow::Result<SimRun> {
    let SimAttempt { model, scenario, seed, config, behaviour, settle_s } = setup;
    let robot_name = format!("sim:{}", scenario.name);
    let corridor = Corridor::for_model(model, config.legipulation.corridor_margin_m);
    let mut robot = SimRobot::new(model.clone(), scenario, seed)?;
    settle(&mut robot, settle_s)?;
    let start_objects = robot.object_states();
    let perception = PerceptionConfig::load_or_default(config.perception.config.as_deref())?;
    let traces = Arc::new(Mutex::new(Traces::default()));
    observers.push(Box::new(TraceRecorder(Arc::clone(&traces))));
    let (inbox_tx, inbox) = mpsc::channel();
    let (outbox_tx, outbox) = mpsc::channel();
    let realtime = config.robot.realtime;
    let robot_id = config.robot_id.clone();
    let mut lp = ControlLoop::new(LoopParts {
        robot,
        robot_name,
        model,
        detector: Detector::new(perception)?,
        behaviour,
        alternative: None,
        config,
        clock: Box::new(WallClock::new()),
        wall_ns: Box::new(legi_link::wall_time_ns),
        outbox: Box::new(ChannelOutbox::new(outbox_tx)),
        inbox,
        observers,
    })?;
    let mut link = LocalLink { inbox: inbox_tx, replies: Vec::new(), lease_held: false, last_heartbeat: 0.0 };
    let mut asked: Option<String> = None;
    let mut to_approve: Option<String> = None;
    let mut pacer = crate::pacing::Pacer::new(lp.robot().time());
    let mut interrupted = false;
    let mut attempts: Vec<AttemptReport> = Vec::new();
    let mut judgements = Vec::new();
    // The look frame number at the end of the last attempt: the next look is the second one.
    let mut look_at_end: Option<u64> = None;
    // A push that ran, waiting for the look after it: (its attempt number, the frame then).
    let mut pending_judgement: Option<(usize, u64)> = None;
    loop {
        if stop.load(Ordering::SeqCst) {
            interrupted = true;
            lp.request_shutdown()?;
        }
        lp.step()?;
        // Nobody here reads the fleet's messages; the observers have seen what matters.
        while outbox.try_recv().is_ok() {}
        link.read_replies();
        let now = lp.robot().time();
        let pending = lp.supervisor().pending_plan().map(str::to_owned);
        if let Some(id) = pending.filter(|id| asked.as_ref() != Some(id)) {
            asked = Some(id.clone());
            let yes = lp.plan(&id).is_some_and(|plan| operator.approve(plan, &id));
            if yes {
                if !link.lease_held {
                    link.send(&robot_id, Command::LeaseTake { force: false });
                    link.lease_held = true;
                    link.last_heartbeat = now;
                }
                to_approve = Some(id);
            } else {
                link.send(&robot_id, Command::Abort);
            }
        }
        // The approval names the lease epoch it is sent under: sent once the lease is held.
        let held = lp.supervisor().lease().filter(|l| l.holder == LOCAL_OPERATOR).map(|l| l.epoch);
        if let (Some(lease_epoch), Some(id)) = (held, to_approve.take_if(|_| held.is_some())) {
            let plan_hash = lp.plan_hash(&id).unwrap_or_default().to_string();
            link.send(&robot_id, Command::Approve { plan_id: id, plan_hash, lease_epoch });
        }
        if link.lease_held && now - link.last_heartbeat >= HEARTBEAT_PERIOD_S {
            link.send(&robot_id, Command::Heartbeat);
            link.last_heartbeat = now;
        }
        // The first look after a push is the robot's judgement of it; it is taken before the
        // attempt that look may begin is counted, as that attempt can end in the same tick.
        if let (Some((after, end)), Some(l)) = (pending_judgement, lp.last_look()) {
            if l.frame > end {
                judgements.push(Judgement {
                    after_attempt: after,
                    robot_says_clear: !l.in_path,
                    truly_clear: truly_clear(lp.robot(), &corridor),
                });
                pending_judgement = None;
            }
        }
        if let (Some(a), n) = lp.last_attempt() {
            if n as usize > attempts.len() {
                attempts.push(a.clone());
                let frame = lp.last_look().map_or(0, |l| l.frame);
                look_at_end = Some(frame);
                if a.push.is_some() {
                    pending_judgement = Some((attempts.len(), frame));
                }
            }
        }
        let last_outcome = attempts.last().map(|a| &a.outcome);
        // An attempt declined, stopped or faulted: nothing more will happen without someone.
        let ended_otherwise = last_outcome
            .is_some_and(|o| !matches!(o, AttemptOutcome::Completed | AttemptOutcome::OverloadAborted { .. }));
        let fresh = lp.last_look().filter(|l| look_at_end.is_none_or(|f| l.frame > f));
        let idle = !lp.attempt_under_way() && lp.supervisor().state() == State::Idle;
        let done = fresh.is_some_and(|l| idle && (!l.in_path || lp.attempts_exhausted()));
        if done || ended_otherwise || lp.finished() {
            break;
        }
        if realtime {
            let (now, period) = (lp.robot().time(), lp.robot().control_period());
            pacer.pace(now, period, |due| lp.serve_until(due))?;
        }
    }
    // The attempt is over: the loop stops at rest (legs at stance, or frozen).
    lp.request_shutdown()?;
    while !lp.finished() {
        lp.step()?;
        while outbox.try_recv().is_ok() {}
    }
    if let (Some(a), n) = lp.last_attempt() {
        if n as usize > attempts.len() {
            attempts.push(a.clone());
        }
    }
    let look = lp.last_look().cloned();
    let outcome = match (attempts.last(), &look) {
        (Some(a), _) => a.outcome.clone(),
        (None, Some(l)) => {
            l.nothing_to_do().unwrap_or(AttemptOutcome::Stopped { reason: "stopped before a plan".into() })
        }
        (None, None) => AttemptOutcome::Stopped { reason: "stopped before the first look".into() },
    };
    drop(link);
    let mut robot = lp.into_robot();
    if !interrupted {
        settle(&mut robot, settle_s)?;
    }
    let traces = traces.lock().map(|t| t.clone()).unwrap_or_default();
    Ok(SimRun { robot, start_objects, outcome, attempts, judgements, look, traces, interrupted })
}
