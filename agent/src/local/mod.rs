//! The control loop run on this machine, on a simulated robot, for one attempt: what `agent
//! sim` runs, and each trial of `agent experiment`. The same [`ControlLoop`] as `agent run`;
//! around it only a local operator (approvals are commands through the loop's inbox, as from the
//! fleet) and a stop after the attempt, so that the result can be judged.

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
use legi_legipulation::Behaviour;
use legi_perception::{Detector, PerceptionConfig};
use legi_protocol::{Command, CommandReply, CommandRequest, ReplyResult};
use legi_sim::{ObjectState, Scenario, SimRobot};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, Sender};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The operator's name in the robot's audit log when approvals come from this machine.
pub const LOCAL_OPERATOR: &str = "local";

/// How often a held lease is renewed, robot s (the lease lapses after `lease_ttl_s`, 5 s).
const HEARTBEAT_PERIOD_S: f64 = 1.0;

/// One simulated attempt: the world, the robot's configuration and behaviour.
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
    /// How it ended: the attempt's outcome, or why none began.
    pub outcome: AttemptOutcome,
    /// The attempt, if one began.
    pub attempt: Option<AttemptReport>,
    /// The last perception frame the loop looked at.
    pub look: Option<Look>,
    /// The series the figures plot.
    pub traces: Traces,
    /// Stopped from outside (a signal) rather than by the end of the attempt.
    pub interrupted: bool,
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
        if self.inbox.send(Inbound::Command { request, reply: tx }).is_ok() {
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

/// Runs the loop on a fresh simulated robot until its first attempt is over (or the first look
/// finds nothing in the path, or `stop` is set: then the push is abandoned and the legs return
/// to stance), lets the world settle, and hands back what happened. `realtime` paces the loop to
/// the wall clock.
pub fn run_attempt(
    setup: SimAttempt<'_>,
    mut observers: Vec<Box<dyn LoopObserver<SimRobot>>>,
    operator: &mut dyn LocalOperator,
    stop: &AtomicBool,
) -> anyhow::Result<SimRun> {
    let SimAttempt { model, scenario, seed, config, behaviour, settle_s } = setup;
    let robot_name = format!("sim:{}", scenario.name);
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
    let (wall0, t0) = (Instant::now(), lp.robot().time());
    let mut interrupted = false;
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
                link.send(&robot_id, Command::Approve { plan_id: id });
            } else {
                link.send(&robot_id, Command::Abort);
            }
        }
        if link.lease_held && now - link.last_heartbeat >= HEARTBEAT_PERIOD_S {
            link.send(&robot_id, Command::Heartbeat);
            link.last_heartbeat = now;
        }
        let attempt_over = lp.last_attempt().1 > 0;
        let nothing_in_path = !lp.attempt_under_way()
            && lp.supervisor().state() == State::Idle
            && lp.last_look().is_some_and(|l| l.nothing_to_do().is_some());
        if attempt_over || nothing_in_path || lp.finished() {
            break;
        }
        if realtime {
            lp.serve_until(wall0 + Duration::from_secs_f64((lp.robot().time() - t0).max(0.0)))?;
        }
    }
    // The attempt is over: the loop stops at rest (legs at stance, or frozen).
    lp.request_shutdown()?;
    while !lp.finished() {
        lp.step()?;
        while outbox.try_recv().is_ok() {}
    }
    let attempt = lp.last_attempt().0.cloned();
    let look = lp.last_look().cloned();
    let outcome = match (&attempt, &look) {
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
    Ok(SimRun { robot, start_objects, outcome, attempt, look, traces, interrupted })
}
