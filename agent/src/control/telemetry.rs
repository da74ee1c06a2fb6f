//! What the loop tells the world: status, detections, plans, efforts and events, each stream
//! numbered from 0 so a receiver sees loss, handed to an [`Outbox`] that must not block the
//! loop. The Zenoh link is one outbox; a channel is another (tests, a local run).

use super::ControlLoop;
use legi_core::RobotIo;
use legi_protocol::{DetectionMsg, EffortBatch, Event, EventKind, Header, LeaseInfo, Level, PlanMsg, Status};
use std::sync::mpsc::Sender;

/// What the loop publishes. The link turns each into a Zenoh put.
#[derive(Debug, Clone)]
pub enum Outgoing {
    /// `legi/<id>/status`, also what the status queryable answers from now on.
    Status(Box<Status>),
    /// `legi/<id>/detections`: one perception frame.
    Detection(Box<DetectionMsg>),
    /// `legi/<id>/plans`: a plan was made.
    Plan(Box<PlanMsg>),
    /// The plan the `plan` queryable answers with from now on (None: no plan).
    CurrentPlan(Option<Box<PlanMsg>>),
    /// `legi/<id>/efforts`: a batch of control ticks' efforts.
    Efforts(Box<EffortBatch>),
    /// `legi/<id>/events`: the audit log.
    Event(Box<Event>),
}

/// Where published messages go. `send` must not block the loop for long.
pub trait Outbox: Send {
    /// Hands one message over; the outbox decides what to do when it cannot keep up.
    fn send(&mut self, msg: Outgoing);
    /// Messages dropped so far because the receiver could not keep up (or is gone).
    fn dropped(&self) -> u64 {
        0
    }
}

/// An outbox that is an unbounded channel: what tests and a local run read back. A message
/// whose receiver has gone is counted as dropped.
pub struct ChannelOutbox {
    tx: Sender<Outgoing>,
    dropped: u64,
}

impl ChannelOutbox {
    /// An outbox sending into `tx`.
    pub fn new(tx: Sender<Outgoing>) -> Self {
        Self { tx, dropped: 0 }
    }
}

impl Outbox for ChannelOutbox {
    fn send(&mut self, msg: Outgoing) {
        if self.tx.send(msg).is_err() {
            self.dropped += 1;
        }
    }

    fn dropped(&self) -> u64 {
        self.dropped
    }
}

/// The published streams, each with its own sequence numbers.
#[derive(Debug, Clone, Copy)]
pub(super) enum Stream {
    Status,
    Detection,
    Plan,
    Efforts,
    Event,
}

/// The next sequence number of every stream.
#[derive(Debug, Default)]
struct StreamCounters {
    status: u64,
    detection: u64,
    plan: u64,
    efforts: u64,
    event: u64,
}

impl StreamCounters {
    fn next(&mut self, stream: Stream) -> u64 {
        let c = match stream {
            Stream::Status => &mut self.status,
            Stream::Detection => &mut self.detection,
            Stream::Plan => &mut self.plan,
            Stream::Efforts => &mut self.efforts,
            Stream::Event => &mut self.event,
        };
        let seq = *c;
        *c += 1;
        seq
    }
}

/// The outbox with what every message's header needs: the robot's id, the streams' counters
/// and the wall clock (the link restamps it at the put).
pub(super) struct Telemetry {
    out: Box<dyn Outbox>,
    counters: StreamCounters,
    robot_id: String,
    wall_ns: Box<dyn Fn() -> u64 + Send>,
}

impl Telemetry {
    pub(super) fn new(out: Box<dyn Outbox>, robot_id: String, wall_ns: Box<dyn Fn() -> u64 + Send>) -> Self {
        Self { out, counters: StreamCounters::default(), robot_id, wall_ns }
    }

    /// The header of the next message on `stream`, stamped with the robot's time.
    pub(super) fn header(&mut self, stream: Stream, robot_time: f64) -> Header {
        Header::new(&self.robot_id, self.counters.next(stream), robot_time, (self.wall_ns)())
    }

    pub(super) fn send(&mut self, msg: Outgoing) {
        self.out.send(msg);
    }

    pub(super) fn dropped(&self) -> u64 {
        self.out.dropped()
    }
}

impl<R: RobotIo> ControlLoop<'_, R> {
    /// Publishes an event and shows it to the observers.
    pub(super) fn event(&mut self, level: Level, text: String, kind: EventKind) {
        let header = self.telemetry.header(Stream::Event, self.robot.time());
        let e = Event { header, level, text, kind };
        self.observers.event(&e);
        self.telemetry.send(Outgoing::Event(Box::new(e)));
    }

    /// The status as it is now.
    pub(super) fn status(&mut self) -> Status {
        let now = self.robot.time();
        let header = self.telemetry.header(Stream::Status, now);
        Status {
            header,
            state: self.sup.state(),
            mode: self.sup.mode(),
            run_id: self.run_id.clone(),
            lease: self.sup.lease().map(|l| LeaseInfo {
                holder: l.holder.clone(),
                epoch: l.epoch,
                expires_in_s: (l.expires_at - now).max(0.0),
            }),
            pending_plan: self.sup.pending_plan().map(str::to_owned),
            executing_plan: self.sup.executing_plan().map(str::to_owned),
            robot: self.robot_name.clone(),
            heartbeat_period_s: self.cfg.link.status_period_s,
            detections: self.frames_seen,
            plans: self.plans.made(),
            overloads: self.overloads,
            dropped_messages: self.telemetry.dropped(),
            tick_overruns: self.tick_overruns,
        }
    }

    /// Publishes the status and restarts its period.
    pub(super) fn publish_status(&mut self) {
        let s = self.status();
        self.next_status_at = self.robot.time() + self.cfg.link.status_period_s;
        self.telemetry.send(Outgoing::Status(Box::new(s)));
    }

    /// Tells the link which plan the `plan` queryable answers with: the one waiting for
    /// approval or executing, if any.
    pub(super) fn publish_current_plan(&mut self) {
        let id = self.sup.pending_plan().or(self.sup.executing_plan()).map(str::to_owned);
        let expires = self.sup.pending_expires_at();
        let pending = self.sup.pending_plan().map(str::to_owned);
        let msg = id.and_then(|id| self.plans.get(&id)).map(|p| {
            let mut m = p.msg.clone();
            m.awaiting_approval = pending.as_deref() == Some(p.id.as_str());
            m.expires_at = if m.awaiting_approval { expires } else { None };
            Box::new(m)
        });
        self.telemetry.send(Outgoing::CurrentPlan(msg));
    }
}
