//! Operators' commands: they arrive through a channel (from the Zenoh link, a terminal, a test),
//! are applied between ticks, and every one is answered and logged, accepted or not. E-Stops
//! waiting at a tick's start are served before anything else; a command whose sender has
//! already given up on it (its deadline passed in the queue) is logged and never executed.

use super::{ControlError, ControlLoop};
use legi_core::RobotIo;
use legi_protocol::{
    Command, CommandReply, CommandRequest, EventKind, Level, ReplyResult, RequestError, SCHEMA_VERSION,
};
use std::collections::VecDeque;
use std::sync::mpsc::{RecvTimeoutError, Sender};
use std::time::Instant;

/// What reaches the loop from operators.
#[derive(Debug)]
pub enum Inbound {
    /// A well-formed request for this robot; the reply goes back on `reply`.
    Command {
        /// The request as parsed.
        request: CommandRequest,
        /// Where the reply goes.
        reply: Sender<CommandReply>,
        /// Past this instant the sender has answered for the loop (agent_unavailable): the
        /// command is then never executed. None: the sender waits as long as it takes.
        deadline: Option<Instant>,
    },
    /// An operator's presence token for this robot went: its process is gone.
    OperatorGone {
        /// The operator named by the token's key.
        operator: String,
    },
    /// A request the link refused before it reached the loop: logged as an event.
    Refused {
        /// The request's id, when it could be read.
        request_id: Option<String>,
        /// Why it was refused.
        error: RequestError,
    },
}

/// The replies to the last [`RecentReplies::KEPT`] requests that carried a `request_id`, by
/// operator and id: the same request sent again (a retry after a lost reply) gets its first
/// reply and is not executed twice; the id reused for another request is refused.
#[derive(Default)]
pub(crate) struct RecentReplies(VecDeque<(String, String, Command, CommandReply)>);

impl RecentReplies {
    const KEPT: usize = 256;

    fn find(&self, operator: &str, request_id: &str) -> Option<&(String, String, Command, CommandReply)> {
        self.0.iter().find(|(o, id, _, _)| o == operator && id == request_id)
    }

    fn keep(&mut self, req: &CommandRequest, reply: &CommandReply) {
        if let Some(id) = &req.request_id {
            self.0.push_back((req.operator.clone(), id.clone(), req.command.clone(), reply.clone()));
            while self.0.len() > Self::KEPT {
                self.0.pop_front();
            }
        }
    }
}

impl Inbound {
    /// A command whose sender waits for the reply however long it takes.
    pub fn command(request: CommandRequest, reply: Sender<CommandReply>) -> Self {
        Inbound::Command { request, reply, deadline: None }
    }

    fn is_estop(&self) -> bool {
        matches!(self, Inbound::Command { request, .. } if request.command == Command::Estop)
    }
}

impl<R: RobotIo> ControlLoop<'_, R> {
    /// Takes everything waiting and serves the E-Stops among it at once; the rest is returned,
    /// in arrival order, for after the timers.
    pub(super) fn serve_estops_first(&mut self) -> Result<Vec<Inbound>, ControlError> {
        let mut waiting = Vec::new();
        while let Ok(msg) = self.inbox.try_recv() {
            waiting.push(msg);
        }
        let (estops, rest): (Vec<_>, Vec<_>) = waiting.into_iter().partition(Inbound::is_estop);
        for msg in estops {
            self.dispatch(msg)?;
        }
        Ok(rest)
    }

    /// Serves these, in order.
    pub(super) fn serve(&mut self, waiting: Vec<Inbound>) -> Result<(), ControlError> {
        for msg in waiting {
            self.dispatch(msg)?;
        }
        Ok(())
    }

    /// Serves commands as they arrive until `deadline`: the wait between two ticks when paced
    /// to the wall clock, so a command is handled when it comes, not at the next tick.
    pub fn serve_until(&mut self, deadline: std::time::Instant) -> Result<(), ControlError> {
        // Reaching the end of a tick more than a whole period after it was due is a missed tick.
        let late = std::time::Instant::now().saturating_duration_since(deadline);
        if late.as_secs_f64() > self.robot.control_period() {
            self.tick_overruns += 1;
        }
        loop {
            let Some(wait) = deadline.checked_duration_since(std::time::Instant::now()) else { return Ok(()) };
            match self.inbox.recv_timeout(wait) {
                Ok(msg) => self.dispatch(msg)?,
                Err(RecvTimeoutError::Timeout) => return Ok(()),
                Err(RecvTimeoutError::Disconnected) => {
                    // Nobody can send commands any more; the robot still keeps time.
                    std::thread::sleep(wait);
                    return Ok(());
                }
            }
        }
    }

    fn dispatch(&mut self, msg: Inbound) -> Result<(), ControlError> {
        match msg {
            Inbound::Command { request, deadline: Some(d), .. } if Instant::now() > d => {
                // Its sender answered agent_unavailable long ago: carrying it out now would
                // surprise whoever sent it.
                let error = RequestError::AgentUnavailable {
                    detail: "the request waited in the queue past its timeout and was not executed".into(),
                };
                let text = format!("did not execute {} from {}: {error}", request.command.name(), request.operator);
                let kind = EventKind::Refused {
                    operator: Some(request.operator.clone()),
                    request_id: request.request_id.clone(),
                    command: Some(request.command.clone()),
                    error,
                };
                self.event(Level::Warn, text, kind);
            }
            Inbound::Command { request, reply, .. } => {
                let r = self.handle(&request)?;
                if reply.send(r).is_err() {
                    // The sender stopped waiting (its timeout passed and it answered
                    // agent_unavailable itself); the event log has what was done.
                    let text = format!("the reply to {} came after its sender gave up", request.command.name());
                    self.event(Level::Warn, text, EventKind::Note);
                }
            }
            Inbound::Refused { request_id, error } => {
                let text = format!("refused a request: {error}");
                self.event(Level::Warn, text, EventKind::Refused { operator: None, request_id, command: None, error });
            }
            Inbound::OperatorGone { operator } => {
                if let Some(out) = self.sup.operator_gone(&operator, self.robot.time()) {
                    let text = format!("lease holder {operator} gone (its presence token went): the lease lapsed");
                    self.event(Level::Warn, text, EventKind::Note);
                    self.apply(out)?;
                }
            }
        }
        Ok(())
    }

    /// Applies one operator command. Whatever happens, the reply says it and the event log
    /// records it. An error is the robot failing while carrying the command out (the loop has
    /// then faulted and frozen the legs).
    pub fn handle(&mut self, req: &CommandRequest) -> Result<CommandReply, ControlError> {
        if let Some(id) = &req.request_id {
            if let Some((_, _, command, first)) = self.replies.find(&req.operator, id) {
                if *command == req.command {
                    return Ok(first.clone());
                }
                let error = RequestError::DuplicateRequestId { request_id: id.clone() };
                return Ok(self.refuse(req, error));
            }
        }
        let reply = self.execute(req)?;
        self.replies.keep(req, &reply);
        Ok(reply)
    }

    /// Logs a refusal of `req` and makes its reply.
    fn refuse(&mut self, req: &CommandRequest, error: RequestError) -> CommandReply {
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

    fn execute(&mut self, req: &CommandRequest) -> Result<CommandReply, ControlError> {
        let now = self.robot.time();
        let reply = match self.sup.command(&req.operator, &req.command, now) {
            Ok(outcome) => {
                if matches!(req.command, Command::Abort | Command::SetMode { .. }) {
                    self.policy.reset();
                }
                // Any accepted command from the lease holder keeps the lease alive.
                self.sup.touch_lease(&req.operator, now);
                let level = if matches!(req.command, Command::Estop) { Level::Warn } else { Level::Info };
                let challenge = outcome.challenge;
                // Heartbeats and check-ins come several times a second: the audit log has the
                // lease and the endpoints' registrations, and every refusal.
                let routine = matches!(req.command, Command::Heartbeat | Command::EstopCheckIn { .. });
                if !routine {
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
                    applied = match self.legs_away_from_stance() {
                        Ok(away) if !away.is_empty() => {
                            let out = self.sup.recover("legs away from stance after the stop", now);
                            self.apply(out)
                        }
                        Ok(_) => Ok(()),
                        Err(e) => Err(e),
                    };
                }
                let message = match applied {
                    Ok(()) => format!("{} done", req.command.name()),
                    Err(e) => {
                        self.fault(&e.to_string())?;
                        format!("{} accepted, but the robot faulted: {e}", req.command.name())
                    }
                };
                let s = self.status();
                CommandReply {
                    schema_version: SCHEMA_VERSION,
                    robot_id: self.cfg.robot_id.clone(),
                    request_id: req.request_id.clone(),
                    result: ReplyResult::Ack { state: s.state, mode: s.mode, lease: s.lease, message, challenge },
                }
            }
            Err(error) => self.refuse(req, error),
        };
        if !matches!(req.command, Command::EstopCheckIn { .. }) {
            self.publish_status();
        }
        Ok(reply)
    }
}
