//! The Zenoh side of the agent: publishers, the command/status/plan queryables and the
//! liveliness token of one robot. The control loop never waits on the network: it hands
//! messages to a publisher thread through a bounded queue (telemetry that does not fit is
//! dropped and counted; status, plans and events wait for room, so the audit log loses nothing).

use crate::control::{Inbound, Outbox, Outgoing};
use legi_protocol::command::parse_request;
use legi_protocol::keys::{command_keys, operator_key, parse_operator_key, Topic, EVENT_HISTORY};
use legi_protocol::{Command, CommandReply, CommandRequest, RequestError};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, Sender, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use zenoh::query::Query;
use zenoh::Wait;

/// Why the link could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// Declaring a publisher, queryable or liveliness token, or starting one of the link's
    /// threads, failed; the detail is Zenoh's (or the OS's).
    #[error("Zenoh: {0}")]
    Zenoh(String),
}

fn z<E: std::fmt::Display>(e: E) -> LinkError {
    LinkError::Zenoh(e.to_string())
}

/// What the status and plan queryables answer with, kept current by the publisher thread.
#[derive(Default)]
struct Latest {
    status: Option<Vec<u8>>,
    plan: Option<Vec<u8>>,
    /// The last [`EVENT_HISTORY`] events as published: (seq, JSON).
    events: std::collections::VecDeque<(u64, Vec<u8>)>,
}

/// The control loop's end of the bounded queue to the publisher thread. Never blocks on
/// telemetry (detections, efforts): when the queue is full it is dropped and counted. Status,
/// plans and events wait for room; they are counted as dropped only once the publisher thread
/// has ended.
pub struct LinkOutbox {
    tx: SyncSender<Outgoing>,
    dropped: Arc<AtomicU64>,
}

impl Outbox for LinkOutbox {
    fn send(&mut self, msg: Outgoing) {
        match msg {
            Outgoing::Detection(_) | Outgoing::Efforts(_) => {
                if let Err(TrySendError::Full(_)) = self.tx.try_send(msg) {
                    self.dropped.fetch_add(1, Ordering::Relaxed);
                }
            }
            other => {
                // Status, plans and events wait for room (the audit log loses nothing); only a
                // publisher thread that has ended refuses them, and then nothing is published.
                if self.tx.send(other).is_err() {
                    self.dropped.fetch_add(1, Ordering::Relaxed);
                }
            }
        }
    }

    fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

/// One robot's presence on Zenoh: the session, the publisher and command threads, the status
/// and plan queryables and the liveliness token. Made by [`Link::start`]; [`Link::close`]
/// takes it down.
pub struct Link {
    session: zenoh::Session,
    publisher: Option<JoinHandle<()>>,
    workers: Vec<JoinHandle<()>>,
    _token: zenoh::liveliness::LivelinessToken,
    _queryables: [zenoh::query::Queryable<()>; 5],
    _presence: zenoh::pubsub::Subscriber<()>,
}

fn reply_bytes(r: &CommandReply) -> Vec<u8> {
    serde_json::to_vec(r).unwrap_or_default()
}

impl Link {
    /// Declares everything for `robot_id` on `session`. Returns the link, the outbox the
    /// control loop publishes through, and the inbox its commands arrive on.
    pub fn start(
        session: zenoh::Session,
        robot_id: &str,
        queue_capacity: usize,
        command_timeout: Duration,
    ) -> Result<(Self, LinkOutbox, Receiver<Inbound>), LinkError> {
        let latest = Arc::new(Mutex::new(Latest::default()));
        let (out_tx, out_rx) = mpsc::sync_channel::<Outgoing>(queue_capacity);
        let (in_tx, in_rx) = mpsc::channel::<Inbound>();

        let reliable = |topic: Topic| {
            session
                .declare_publisher(topic.key(robot_id))
                .congestion_control(zenoh::qos::CongestionControl::Block)
                .wait()
                .map_err(z)
        };
        let status_pub = reliable(Topic::Status)?;
        let plans_pub = reliable(Topic::Plans)?;
        let events_pub = reliable(Topic::Events)?;
        let detections_pub = session.declare_publisher(Topic::Detections.key(robot_id)).wait().map_err(z)?;
        let efforts_pub = session.declare_publisher(Topic::Efforts.key(robot_id)).wait().map_err(z)?;

        let latest_pub = Arc::clone(&latest);
        let publisher = std::thread::Builder::new()
            .name("zenoh-publish".into())
            .spawn(move || {
                for mut msg in out_rx {
                    // The header says when the message was published: stamp it here, after the
                    // queue, right before the put.
                    let now = legi_link::wall_time_ns();
                    match &mut msg {
                        Outgoing::Status(m) => m.header.wall_time_ns = now,
                        Outgoing::Detection(m) => m.header.wall_time_ns = now,
                        Outgoing::Plan(m) => m.header.wall_time_ns = now,
                        Outgoing::Efforts(m) => m.header.wall_time_ns = now,
                        Outgoing::Event(m) => m.header.wall_time_ns = now,
                        Outgoing::CurrentPlan(_) => {}
                    }
                    let (publisher, bytes) = match &msg {
                        Outgoing::Status(s) => {
                            let b = serde_json::to_vec(s).unwrap_or_default();
                            if let Ok(mut l) = latest_pub.lock() {
                                l.status = Some(b.clone());
                            }
                            (&status_pub, b)
                        }
                        Outgoing::CurrentPlan(p) => {
                            if let Ok(mut l) = latest_pub.lock() {
                                l.plan = p.as_ref().and_then(|p| serde_json::to_vec(p).ok());
                            }
                            continue;
                        }
                        Outgoing::Detection(d) => (&detections_pub, serde_json::to_vec(d).unwrap_or_default()),
                        Outgoing::Plan(p) => (&plans_pub, serde_json::to_vec(p).unwrap_or_default()),
                        Outgoing::Efforts(e) => (&efforts_pub, serde_json::to_vec(e).unwrap_or_default()),
                        Outgoing::Event(e) => {
                            let b = serde_json::to_vec(e).unwrap_or_default();
                            if let Ok(mut l) = latest_pub.lock() {
                                l.events.push_back((e.header.seq, b.clone()));
                                while l.events.len() > EVENT_HISTORY {
                                    l.events.pop_front();
                                }
                            }
                            (&events_pub, b)
                        }
                    };
                    if let Err(e) = publisher.put(bytes).wait() {
                        eprintln!("warning: publishing on {} failed: {e}", publisher.key_expr());
                    }
                }
            })
            .map_err(z)?;

        let status_q = serve_latest(
            &session,
            robot_id,
            Topic::Status,
            &latest,
            |l| l.status.clone(),
            || RequestError::AgentUnavailable { detail: "starting up".into() },
        )?;
        let plan_q =
            serve_latest(&session, robot_id, Topic::Plan, &latest, |l| l.plan.clone(), || RequestError::NoPlan)?;
        let history_q = serve_history(&session, robot_id, &latest)?;

        let (commands, command_q) = serve_commands(&session, robot_id, in_tx.clone(), command_timeout)?;
        let presence = watch_presence(&session, robot_id, in_tx.clone())?;
        let (estops, estop_q) = serve_estops(&session, robot_id, in_tx, command_timeout)?;

        let token = session.liveliness().declare_token(Topic::Alive.key(robot_id)).wait().map_err(z)?;
        let dropped = Arc::new(AtomicU64::new(0));
        Ok((
            Self {
                session,
                publisher: Some(publisher),
                workers: vec![commands, estops],
                _token: token,
                _queryables: [status_q, plan_q, history_q, command_q, estop_q],
                _presence: presence,
            },
            LinkOutbox { tx: out_tx, dropped },
            in_rx,
        ))
    }

    /// Waits until everything handed to the outbox is published (the outbox must be dropped
    /// first), then closes the session: the liveliness token goes with it.
    pub fn close(mut self) {
        if let Some(h) = self.publisher.take() {
            if h.join().is_err() {
                eprintln!("warning: the Zenoh publisher thread panicked; some messages may not have gone out");
            }
        }
        if let Err(e) = self.session.close().wait() {
            eprintln!("warning: closing the Zenoh session: {e}");
        }
        // The queryables went with the session: their queues close and the workers end.
        drop(self._queryables);
        for h in self.workers {
            if h.join().is_err() {
                eprintln!("warning: a Zenoh command thread panicked");
            }
        }
    }
}

/// Tells the control loop when an operator's presence token for this robot goes
/// (`legi/<id>/presence/<operator>`): its process died or lost its session, so a lease it held
/// lapses at once instead of a TTL later.
fn watch_presence(
    session: &zenoh::Session,
    robot_id: &str,
    inbox: Sender<Inbound>,
) -> Result<zenoh::pubsub::Subscriber<()>, LinkError> {
    let id = robot_id.to_string();
    session
        .liveliness()
        .declare_subscriber(operator_key(Topic::Presence, robot_id, "*"))
        .callback(move |sample| {
            if sample.kind() != zenoh::sample::SampleKind::Delete {
                return;
            }
            if let Some((robot, Topic::Presence, operator)) = parse_operator_key(sample.key_expr().as_str()) {
                if robot == id {
                    let _ = inbox.send(Inbound::OperatorGone { operator: operator.to_string() });
                }
            }
        })
        .wait()
        .map_err(z)
}

/// A queryable on `topic` answering with what `pick` finds in `latest`, or with the error
/// `missing` makes when there is nothing yet.
fn serve_latest(
    session: &zenoh::Session,
    robot_id: &str,
    topic: Topic,
    latest: &Arc<Mutex<Latest>>,
    pick: fn(&Latest) -> Option<Vec<u8>>,
    missing: fn() -> RequestError,
) -> Result<zenoh::query::Queryable<()>, LinkError> {
    let (id, key, latest) = (robot_id.to_string(), topic.key(robot_id), Arc::clone(latest));
    session
        .declare_queryable(topic.key(robot_id))
        .callback(move |query| {
            let bytes = latest.lock().ok().and_then(|l| pick(&l));
            let sent = match bytes {
                Some(b) => query.reply(key.as_str(), b).wait(),
                None => query.reply_err(reply_bytes(&CommandReply::error(&id, None, missing()))).wait(),
            };
            if let Err(e) = sent {
                eprintln!("warning: answering a query on {key} failed: {e}");
            }
        })
        .wait()
        .map_err(z)
}

/// The history queryable: every kept event with `seq >= since` (the query's `since`
/// parameter, default 0), oldest first, one reply each; a `since` that is not a number is an
/// error reply.
fn serve_history(
    session: &zenoh::Session,
    robot_id: &str,
    latest: &Arc<Mutex<Latest>>,
) -> Result<zenoh::query::Queryable<()>, LinkError> {
    let (id, key, latest) = (robot_id.to_string(), Topic::History.key(robot_id), Arc::clone(latest));
    session
        .declare_queryable(Topic::History.key(robot_id))
        .callback(move |query| {
            let since = match query.parameters().get("since").map(str::parse::<u64>) {
                None => 0,
                Some(Ok(n)) => n,
                Some(Err(e)) => {
                    let detail = format!("since must be an event sequence number: {e}");
                    let error = RequestError::MalformedRequest { detail };
                    return answer(&query, &CommandReply::error(&id, None, error));
                }
            };
            // Copied out so the lock is not held while replying.
            let kept: Vec<Vec<u8>> = latest
                .lock()
                .map(|l| l.events.iter().filter(|(seq, _)| *seq >= since).map(|(_, b)| b.clone()).collect())
                .unwrap_or_default();
            for bytes in kept {
                // Each an event as it was published.
                if let Err(e) = query.reply(key.as_str(), bytes).wait() {
                    eprintln!("warning: answering a history query failed: {e}");
                    return;
                }
            }
        })
        .wait()
        .map_err(z)
}

/// A queryable and the worker thread that answers its queries.
type Serving = (JoinHandle<()>, zenoh::query::Queryable<()>);

/// Requests a robot holds while the control loop serves one: a burst beyond this is answered
/// `busy` at once, so Zenoh's receive thread never waits on the robot.
pub const COMMAND_QUEUE: usize = 64;

/// The request on a query to one of `topic`'s per-operator keys, checked against the key's
/// operator (the one the router's access control let through); Err: the reply to send.
fn read_request(query: &Query, robot_id: &str, topic: Topic) -> Result<CommandRequest, Box<CommandReply>> {
    let payload = query.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
    let parsed = match parse_operator_key(query.key_expr().as_str()) {
        Some((_, t, operator)) if t == topic => parse_request(&payload, robot_id, operator),
        _ => Err((
            None,
            RequestError::BadOperator {
                detail: format!(
                    "this goes to one operator's key, {}, not to {}",
                    operator_key(topic, robot_id, "<operator>"),
                    query.key_expr()
                ),
            },
        )),
    };
    parsed.map_err(|(request_id, error)| Box::new(CommandReply::error(robot_id, request_id, error)))
}

/// Sends `reply` to `query`: an ack on the key asked (the only one the asker may read a
/// reply on), an error as an error reply.
fn answer(query: &Query, reply: &CommandReply) {
    let bytes = reply_bytes(reply);
    let sent = match reply.result {
        legi_protocol::ReplyResult::Ack { .. } => query.reply(query.key_expr().clone(), bytes).wait(),
        legi_protocol::ReplyResult::Error { .. } => query.reply_err(bytes).wait(),
    };
    if let Err(e) = sent {
        eprintln!("warning: replying on {} failed: {e}", query.key_expr());
    }
}

/// The `agent_unavailable` reply: the request was not carried out, for the reason given.
fn unavailable(robot_id: &str, request_id: Option<String>, detail: impl Into<String>) -> CommandReply {
    CommandReply::error(robot_id, request_id, RequestError::AgentUnavailable { detail: detail.into() })
}

/// A named thread that runs `handle` on each item `work` receives, until its senders are gone.
fn spawn_worker<T: Send + 'static>(
    name: &str,
    work: Receiver<T>,
    mut handle: impl FnMut(T) + Send + 'static,
) -> Result<std::thread::JoinHandle<()>, LinkError> {
    std::thread::Builder::new().name(name.into()).spawn(move || work.into_iter().for_each(&mut handle)).map_err(z)
}

/// Hands `request` to the control loop and waits for its reply until `timeout` has passed
/// (then the loop will not execute it either).
fn ask_loop(inbox: &Sender<Inbound>, robot_id: &str, request: CommandRequest, timeout: Duration) -> CommandReply {
    let request_id = request.request_id.clone();
    let (tx, rx) = mpsc::channel();
    let deadline = Some(Instant::now() + timeout);
    if inbox.send(Inbound::Command { request, reply: tx, deadline }).is_err() {
        return unavailable(robot_id, request_id, "the control loop has stopped");
    }
    rx.recv_timeout(timeout).unwrap_or_else(|_| {
        let detail = format!("no answer from the control loop within {} ms (not executed)", timeout.as_millis());
        unavailable(robot_id, request_id, detail)
    })
}

/// The command queryable, complete on `legi/<id>/command/*` (so a router sends each command
/// here only, never also to another queryable matching the key), and its worker thread. The
/// queryable's callback only queues; a full queue answers `busy`. The worker parses each
/// request, hands a good one to the loop and sends back its reply.
fn serve_commands(
    session: &zenoh::Session,
    robot_id: &str,
    inbox: Sender<Inbound>,
    timeout: Duration,
) -> Result<Serving, LinkError> {
    let (work_tx, work_rx) = mpsc::sync_channel::<Query>(COMMAND_QUEUE);
    let id = robot_id.to_string();
    let queryable = session
        .declare_queryable(command_keys(robot_id))
        .complete(true)
        .callback(move |query| match work_tx.try_send(query) {
            Ok(()) => {}
            Err(TrySendError::Full(q)) => {
                answer(&q, &CommandReply::error(&id, None, RequestError::Busy { queued: COMMAND_QUEUE }))
            }
            Err(TrySendError::Disconnected(q)) => answer(&q, &unavailable(&id, None, "the agent is shutting down")),
        })
        .wait()
        .map_err(z)?;
    let id = robot_id.to_string();
    let worker = spawn_worker("zenoh-commands", work_rx, move |query| {
        let reply = match read_request(&query, &id, Topic::Command) {
            // The stop itself is taken on either key; the endpoints' traffic has its own.
            Ok(r) if r.command.is_estop_path() && r.command != Command::Estop => {
                let detail = format!("{} goes to the E-Stop key, not the command key", r.command.name());
                CommandReply::error(&id, r.request_id, RequestError::MalformedRequest { detail })
            }
            Ok(request) => ask_loop(&inbox, &id, request, timeout),
            Err(refusal) => {
                refused(&inbox, &refusal);
                *refusal
            }
        };
        answer(&query, &reply);
    })?;
    Ok((worker, queryable))
}

/// Logs a request the link refused (a loop that has stopped logs nothing more; the requester
/// still gets its answer).
fn refused(inbox: &Sender<Inbound>, reply: &CommandReply) {
    if let legi_protocol::ReplyResult::Error { error, .. } = &reply.result {
        let msg = Inbound::Refused { request_id: reply.request_id.clone(), error: error.clone() };
        if inbox.send(msg).is_err() {
            eprintln!("warning: a refused request could not be logged: the control loop has stopped");
        }
    }
}

/// The E-Stop queryable, complete on `legi/<id>/estop/*`: its callback parses the request and
/// hands it to the control loop at once (an unbounded send, which never blocks; the loop serves
/// E-Stops first at every tick), then queues the query for a worker that sends the loop's
/// acknowledgement back. Nothing here waits behind the command queue.
fn serve_estops(
    session: &zenoh::Session,
    robot_id: &str,
    inbox: Sender<Inbound>,
    timeout: Duration,
) -> Result<Serving, LinkError> {
    let (work_tx, work_rx) = mpsc::sync_channel::<(Query, Receiver<CommandReply>)>(COMMAND_QUEUE);
    let id = robot_id.to_string();
    let queryable = session
        .declare_queryable(operator_key(Topic::Estop, robot_id, "*"))
        .complete(true)
        .callback(move |query| {
            let request = match read_request(&query, &id, Topic::Estop) {
                Ok(r) if r.command.is_estop_path() => r,
                Ok(r) => {
                    let detail = format!("{} goes to the command key, not an E-Stop key", r.command.name());
                    let error = RequestError::MalformedRequest { detail };
                    return answer(&query, &CommandReply::error(&id, r.request_id, error));
                }
                Err(refusal) => return answer(&query, &refusal),
            };
            // No deadline: a stop is carried out however late it reaches the loop.
            let (tx, rx) = mpsc::channel();
            if inbox.send(Inbound::command(request, tx)).is_err() {
                return answer(&query, &unavailable(&id, None, "the control loop has stopped"));
            }
            if let Err(TrySendError::Full((q, _)) | TrySendError::Disconnected((q, _))) = work_tx.try_send((query, rx))
            {
                // The stop is with the loop already; only its acknowledgement cannot wait here.
                let detail = "E-Stop handed to the control loop; too many waiting to confirm each";
                answer(&q, &unavailable(&id, None, detail));
            }
        })
        .wait()
        .map_err(z)?;
    let id = robot_id.to_string();
    let worker = spawn_worker("zenoh-estops", work_rx, move |(query, rx): (Query, Receiver<CommandReply>)| {
        let reply = rx.recv_timeout(timeout).unwrap_or_else(|_| {
            let detail = format!("the control loop did not confirm the stop within {} ms", timeout.as_millis());
            unavailable(&id, None, detail)
        });
        answer(&query, &reply);
    })?;
    Ok((worker, queryable))
}
