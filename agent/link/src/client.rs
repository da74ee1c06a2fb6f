//! An operator's side of the protocol: who is alive, what they are doing, and commands that
//! always come back with an acknowledgement, a typed refusal, or a clear reason why not.

use crate::identity::{self, IdentityError};
use crate::options::{OptionsError, Role, Security, ZenohOptions};
use legi_protocol::keys::{
    command_key, estop_key, parse_key, validate_operator, validate_robot_id, OperatorNameError, RobotIdError, Topic,
};
use legi_protocol::{
    Command, CommandReply, CommandRequest, Event, LeaseInfo, Mode, PlanMsg, ReplyResult, RequestError, State, Status,
};
use std::collections::{BTreeMap, BTreeSet};
use std::time::{Duration, Instant};
use thiserror::Error;
use zenoh::Wait;

/// Why an operator's request did not come back acknowledged. Each case says what to check.
#[derive(Debug, Error)]
pub enum ClientError {
    /// The session options (endpoints, config file) are unusable.
    #[error(transparent)]
    Options(#[from] OptionsError),
    /// The robot id cannot be a key segment.
    #[error(transparent)]
    RobotId(#[from] RobotIdError),
    /// The operator name cannot be a key segment.
    #[error(transparent)]
    Operator(#[from] OperatorNameError),
    /// The certificate does not say who this operator is, or says someone else.
    #[error(transparent)]
    Identity(#[from] IdentityError),
    /// Zenoh would not open a session (Zenoh's message).
    #[error("cannot open a Zenoh session: {0} (check --connect/--listen, and that the router is up)")]
    Open(String),
    /// A Zenoh call failed on an open session (Zenoh's message).
    #[error("Zenoh: {0}")]
    Zenoh(String),
    /// Nobody with that id has a liveliness token.
    #[error("no robot {robot:?} is alive on this network ({})", alive_list(.alive))]
    NoSuchRobot {
        /// The id asked for.
        robot: String,
        /// The robots that are alive.
        alive: Vec<String>,
    },
    /// The robot is alive but its queryable did not answer in time.
    #[error("robot {robot} is alive but did not answer within {timeout_ms} ms")]
    Timeout {
        /// The robot asked.
        robot: String,
        /// How long the client waited, ms.
        timeout_ms: u128,
    },
    /// The robot answered with a typed refusal; nothing changed on it.
    #[error("robot {robot} refused: {message}")]
    Refused {
        /// The robot that refused.
        robot: String,
        /// Why, as on the wire.
        error: RequestError,
        /// The robot's sentence for it.
        message: String,
    },
    /// The reply was not a message of this protocol.
    #[error("robot {robot} sent a reply this client cannot read: {detail}")]
    BadReply {
        /// The robot that replied.
        robot: String,
        /// The parser's message, or the reply itself.
        detail: String,
    },
}

/// Who an operator is without a certificate: $LEGI_OPERATOR, else `<user>-<host>` with every
/// character a key segment cannot hold replaced by '_'.
pub fn default_operator_name() -> String {
    if let Ok(o) = std::env::var("LEGI_OPERATOR") {
        if !o.trim().is_empty() {
            return o.trim().to_string();
        }
    }
    let user = std::env::var("USER").unwrap_or_else(|_| "operator".into());
    let host = std::fs::read_to_string("/etc/hostname").map(|h| h.trim().to_string()).unwrap_or_default();
    let name = if host.is_empty() { user } else { format!("{user}-{host}") };
    let keep = |c: char| if c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.') { c } else { '_' };
    name.chars().map(keep).take(64).collect::<String>().trim_start_matches('.').to_string()
}

fn alive_list(alive: &[String]) -> String {
    if alive.is_empty() {
        "none is: is the agent running and connected to the same router?".to_string()
    } else {
        format!("alive: {}", alive.join(", "))
    }
}

/// What a command's acknowledgement says.
#[derive(Debug, Clone, PartialEq)]
pub struct Ack {
    /// The robot's state after the command.
    pub state: State,
    /// Its mode after the command.
    pub mode: Mode,
    /// Who holds its lease after the command (None: nobody).
    pub lease: Option<LeaseInfo>,
    /// What was done, for people.
    pub message: String,
    /// The next challenge, when this answered an E-Stop endpoint's registration or check-in.
    pub challenge: Option<u64>,
}

/// A robot seen on the network: present by its liveliness token, with its last status.
#[derive(Debug, Clone)]
pub struct RobotPresence {
    /// The robot's id.
    pub robot_id: String,
    /// Its status (None: alive, but it has not answered the status query yet).
    pub status: Option<Status>,
}

/// An operator's Zenoh session with the fleet: who is alive, their status and plans, and
/// commands sent in the operator's name.
pub struct FleetClient {
    session: zenoh::Session,
    operator: String,
    /// How long to wait for an answer.
    pub timeout: Duration,
    /// How long a fresh session may take to learn who is on the network.
    pub discovery: Duration,
    /// Requests sent, to make request ids unique.
    sent: std::sync::atomic::AtomicU64,
}

/// Pause before asking again for statuses a fleet query did not bring.
const STATUS_RETRY: Duration = Duration::from_millis(100);

fn z<E: std::fmt::Display>(e: E) -> ClientError {
    ClientError::Zenoh(e.to_string())
}

impl FleetClient {
    /// Opens a session with these options; commands go out in the operator's name. In the
    /// secure setup that is the name in the certificate (`op-<name>`), and a `requested` name
    /// that differs is refused; otherwise it is `requested`, or [`default_operator_name`].
    pub fn open(options: &ZenohOptions, requested: Option<&str>) -> Result<Self, ClientError> {
        // An operator takes the robots' plans, which can be longer than a robot's limit.
        let options = ZenohOptions {
            max_message_bytes: Some(options.max_message_bytes.unwrap_or(crate::options::MAX_PLAN_MESSAGE_BYTES)),
            ..options.clone()
        };
        let config = options.to_config(Role::Peer)?;
        let operator = match Security::of(&config) {
            Security::MutualTls { certificate } => {
                let named = identity::operator_of_certificate(&certificate)?;
                if let Some(r) = requested.filter(|r| *r != named) {
                    return Err(IdentityError::Mismatch {
                        path: certificate,
                        expected: format!("{}{r}", identity::OPERATOR_PREFIX),
                        found: format!("{}{named}", identity::OPERATOR_PREFIX),
                    }
                    .into());
                }
                named
            }
            Security::Unsecured => requested.map_or_else(default_operator_name, str::to_owned),
        };
        validate_operator(&operator)?;
        let session = zenoh::open(config).wait().map_err(|e| ClientError::Open(e.to_string()))?;
        let client = Self {
            session,
            operator,
            timeout: Duration::from_secs(3),
            discovery: Duration::from_millis(1500),
            sent: std::sync::atomic::AtomicU64::new(0),
        };
        client.wait_linked();
        Ok(client)
    }

    /// Waits, up to the default discovery limit, until the session is linked to a router or a peer. A
    /// peer's session opens before its links are up (a busy machine can take longer than the
    /// discovery limit to link and learn the tokens): a question asked before then finds
    /// nobody, and "no robot is alive" would be said too soon.
    fn wait_linked(&self) {
        let start = Instant::now();
        while start.elapsed() < self.discovery {
            let info = self.session.info();
            if info.routers_zid().wait().next().is_some() || info.peers_zid().wait().next().is_some() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// The Zenoh session, for subscriptions (`watch`) the client does not wrap.
    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }

    /// Whom commands name as their sender.
    pub fn operator(&self) -> &str {
        &self.operator
    }

    /// Robot ids with a liveliness token right now.
    pub fn alive_now(&self) -> Result<BTreeSet<String>, ClientError> {
        let replies =
            self.session.liveliness().get(Topic::Alive.fleet_key()).timeout(self.timeout).wait().map_err(z)?;
        let mut ids = BTreeSet::new();
        while let Ok(reply) = replies.recv() {
            if let Ok(sample) = reply.result() {
                if let Some((id, Topic::Alive)) = parse_key(sample.key_expr().as_str()) {
                    ids.insert(id.to_string());
                }
            }
        }
        Ok(ids)
    }

    /// How long a fresh session looks for robots when it has seen `alive`: the discovery limit,
    /// or twice that while it has seen nobody at all (a fresh session on a busy machine can
    /// take longer than the limit to learn the first tokens, and "nobody is alive" said too
    /// soon sends the operator looking for a fault that is not there).
    fn discovery_for(&self, alive: &BTreeSet<String>) -> Duration {
        if alive.is_empty() {
            2 * self.discovery
        } else {
            self.discovery
        }
    }

    /// Robot ids alive, polling while a fresh session is still learning the network: stops
    /// when two polls in a row agree (after at least one has found someone), or at the
    /// discovery limit ([`FleetClient::discovery_for`]).
    pub fn alive(&self) -> Result<BTreeSet<String>, ClientError> {
        let start = Instant::now();
        let mut last = self.alive_now()?;
        loop {
            if start.elapsed() >= self.discovery_for(&last) {
                return Ok(last);
            }
            std::thread::sleep(Duration::from_millis(150));
            let now = self.alive_now()?;
            if now == last && !now.is_empty() {
                return Ok(now);
            }
            last = now;
        }
    }

    /// Waits (up to the discovery limit, [`FleetClient::discovery_for`]) until `robot` is alive.
    pub fn find(&self, robot: &str) -> Result<(), ClientError> {
        validate_robot_id(robot)?;
        let start = Instant::now();
        loop {
            let alive = self.alive_now()?;
            if alive.contains(robot) {
                return Ok(());
            }
            if start.elapsed() >= self.discovery_for(&alive) {
                return Err(ClientError::NoSuchRobot { robot: robot.to_string(), alive: alive.into_iter().collect() });
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// Every live robot with its status. A fresh session can learn a robot's liveliness token
    /// before the route to its status queryable (after a router restart the robots re-declare
    /// both): a robot alive but missing from the answer is asked again, up to the timeout.
    pub fn robots(&self) -> Result<Vec<RobotPresence>, ClientError> {
        let alive = self.alive()?;
        let start = Instant::now();
        let mut statuses: BTreeMap<String, Status> = BTreeMap::new();
        loop {
            let replies = self
                .session
                .get(Topic::Status.fleet_key())
                .timeout(self.timeout.saturating_sub(start.elapsed()))
                .wait()
                .map_err(z)?;
            while let Ok(reply) = replies.recv() {
                if let Ok(sample) = reply.result() {
                    if let Ok(s) = serde_json::from_slice::<Status>(&sample.payload().to_bytes()) {
                        statuses.insert(s.header.robot_id.clone(), s);
                    }
                }
            }
            let all_answered = alive.iter().all(|id| statuses.contains_key(id));
            if all_answered || start.elapsed() + STATUS_RETRY >= self.timeout {
                break;
            }
            std::thread::sleep(STATUS_RETRY);
        }
        Ok(alive.into_iter().map(|id| RobotPresence { status: statuses.remove(&id), robot_id: id }).collect())
    }

    /// One robot's status, answered by the robot itself.
    pub fn status(&self, robot: &str) -> Result<Status, ClientError> {
        self.find(robot)?;
        let bytes = self.query(robot, &Topic::Status.key(robot), None)?;
        serde_json::from_slice(&bytes)
            .map_err(|e| ClientError::BadReply { robot: robot.to_string(), detail: e.to_string() })
    }

    /// The plan awaiting approval or executing on `robot`.
    pub fn plan(&self, robot: &str) -> Result<PlanMsg, ClientError> {
        self.find(robot)?;
        let bytes = self.query(robot, &Topic::Plan.key(robot), None)?;
        serde_json::from_slice(&bytes)
            .map_err(|e| ClientError::BadReply { robot: robot.to_string(), detail: e.to_string() })
    }

    /// `robot`'s kept events from sequence number `since` on, oldest first (the robot keeps its
    /// last `EVENT_HISTORY`): what refills a gap after a reconnection.
    pub fn history(&self, robot: &str, since: u64) -> Result<Vec<Event>, ClientError> {
        validate_robot_id(robot)?;
        let key = format!("{}?since={since}", Topic::History.key(robot));
        // Every reply is on the history key: Zenoh's default consolidation would keep one.
        let replies = self
            .session
            .get(key)
            .consolidation(zenoh::query::ConsolidationMode::None)
            .timeout(self.timeout)
            .wait()
            .map_err(z)?;
        let mut events = Vec::new();
        while let Ok(reply) = replies.recv() {
            match reply.result() {
                Ok(sample) => match serde_json::from_slice::<Event>(&sample.payload().to_bytes()) {
                    Ok(e) => events.push(e),
                    Err(e) => return Err(ClientError::BadReply { robot: robot.into(), detail: e.to_string() }),
                },
                Err(e) => {
                    let detail = String::from_utf8_lossy(&e.payload().to_bytes()).into_owned();
                    return Err(ClientError::BadReply { robot: robot.into(), detail });
                }
            }
        }
        events.sort_by_key(|e| e.header.seq);
        Ok(events)
    }

    /// Sends a command and returns the robot's acknowledgement or its typed refusal.
    pub fn command(&self, robot: &str, command: Command) -> Result<Ack, ClientError> {
        self.find(robot)?;
        self.command_within(robot, command, self.timeout)
    }

    /// As [`FleetClient::command`] for a robot known to be alive, waiting at most `timeout`:
    /// for traffic that repeats quickly (an E-Stop endpoint's check-ins).
    pub fn command_within(&self, robot: &str, command: Command, timeout: Duration) -> Result<Ack, ClientError> {
        let mut req = CommandRequest::new(robot, &self.operator, command.clone());
        let n = self.sent.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        req.request_id = Some(format!("{}-{}-{n}", self.operator, crate::wall_time_ns()));
        let payload = serde_json::to_vec(&req).map_err(|e| ClientError::Zenoh(e.to_string()))?;
        // E-Stops have their own key and path on the robot, never queued behind commands.
        let key =
            if command.is_estop_path() { estop_key(robot, &self.operator) } else { command_key(robot, &self.operator) };
        let bytes = self.query_within(robot, &key, Some(payload), timeout)?;
        let reply: CommandReply = serde_json::from_slice(&bytes)
            .map_err(|e| ClientError::BadReply { robot: robot.to_string(), detail: e.to_string() })?;
        match reply.result {
            ReplyResult::Ack { state, mode, lease, message, challenge } => {
                Ok(Ack { state, mode, lease, message, challenge })
            }
            ReplyResult::Error { error, message } => {
                Err(ClientError::Refused { robot: robot.to_string(), error, message })
            }
        }
    }

    /// Sends raw bytes as a command (for tests of the robot's handling of bad input); the
    /// reply, acknowledgement or error, as the robot sent it.
    pub fn command_raw(&self, robot: &str, payload: Vec<u8>) -> Result<CommandReply, ClientError> {
        self.find(robot)?;
        match self.query(robot, &command_key(robot, &self.operator), Some(payload)) {
            Ok(bytes) => serde_json::from_slice(&bytes)
                .map_err(|e| ClientError::BadReply { robot: robot.to_string(), detail: e.to_string() }),
            Err(ClientError::Refused { error, .. }) => Ok(CommandReply::error(robot, None, error)),
            Err(e) => Err(e),
        }
    }

    /// One query to one robot's queryable; an error reply is decoded into its typed error.
    fn query(&self, robot: &str, key: &str, payload: Option<Vec<u8>>) -> Result<Vec<u8>, ClientError> {
        self.query_within(robot, key, payload, self.timeout)
    }

    fn query_within(
        &self,
        robot: &str,
        key: &str,
        payload: Option<Vec<u8>>,
        timeout: Duration,
    ) -> Result<Vec<u8>, ClientError> {
        let mut get = self.session.get(key).timeout(timeout);
        if let Some(p) = payload {
            get = get.payload(p);
        }
        let replies = get.wait().map_err(z)?;
        let started = Instant::now();
        match replies.recv() {
            Ok(reply) => match reply.into_result() {
                Ok(sample) => Ok(sample.payload().to_bytes().into_owned()),
                Err(err) => {
                    let bytes = err.payload().to_bytes();
                    match serde_json::from_slice::<CommandReply>(&bytes) {
                        Ok(CommandReply { result: ReplyResult::Error { error, message }, .. }) => {
                            Err(ClientError::Refused { robot: robot.to_string(), error, message })
                        }
                        _ => Err(ClientError::BadReply {
                            robot: robot.to_string(),
                            detail: String::from_utf8_lossy(&bytes).into_owned(),
                        }),
                    }
                }
            },
            Err(_) => {
                if started.elapsed() + Duration::from_millis(50) < timeout {
                    // The query ended at once with no reply: nobody serves that key.
                    let alive = self.alive_now()?;
                    if !alive.contains(robot) {
                        return Err(ClientError::NoSuchRobot {
                            robot: robot.to_string(),
                            alive: alive.into_iter().collect(),
                        });
                    }
                }
                Err(ClientError::Timeout { robot: robot.to_string(), timeout_ms: timeout.as_millis() })
            }
        }
    }
}
