//! Operators' commands: they arrive through a channel (from the Zenoh link, a terminal, a test),
//! are applied between ticks, and every one is answered and logged, accepted or not.

use super::{ControlError, ControlLoop};
use legi_core::RobotIo;
use legi_protocol::{
    Command, CommandReply, CommandRequest, EventKind, Level, ReplyResult, RequestError, SCHEMA_VERSION,
};
use std::sync::mpsc::{RecvTimeoutError, Sender, TryRecvError};

/// What reaches the loop from operators.
#[derive(Debug)]
pub enum Inbound {
    /// A well-formed request for this robot; the reply goes back on `reply`.
    Command {
        /// The request as parsed.
        request: CommandRequest,
        /// Where the reply goes.
        reply: Sender<CommandReply>,
    },
    /// A request the link refused before it reached the loop: logged as an event.
    Refused {
        /// The request's id, when it could be read.
        request_id: Option<String>,
        /// Why it was refused.
        error: RequestError,
    },
}

impl<R: RobotIo> ControlLoop<'_, R> {
    /// Serves every command already waiting.
    pub(super) fn drain_inbox(&mut self) -> Result<(), ControlError> {
        loop {
            match self.inbox.try_recv() {
                Ok(msg) => self.dispatch(msg)?,
                Err(TryRecvError::Empty) | Err(TryRecvError::Disconnected) => return Ok(()),
            }
        }
    }

    /// Serves commands as they arrive until `deadline`: the wait between two ticks when paced
    /// to the wall clock, so a command is handled when it comes, not at the next tick.
    pub fn serve_until(&mut self, deadline: std::time::Instant) -> Result<(), ControlError> {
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
            Inbound::Command { request, reply } => {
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
        }
        Ok(())
    }

    /// Applies one operator command. Whatever happens, the reply says it and the event log
    /// records it. An error is the robot failing while carrying the command out (the loop has
    /// then faulted and frozen the legs).
    pub fn handle(&mut self, req: &CommandRequest) -> Result<CommandReply, ControlError> {
        let now = self.robot.time();
        let reply = match self.sup.command(&req.operator, &req.command, now) {
            Ok(outcome) => {
                if matches!(req.command, Command::Abort | Command::SetMode { .. }) {
                    self.policy.reset();
                }
                // Any accepted command from the lease holder keeps the lease alive.
                self.sup.touch_lease(&req.operator, now);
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
        Ok(reply)
    }
}
