//! Commands from operators, the robot's answers, and the states and modes they talk about.

use crate::SCHEMA_VERSION;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::fmt;
use thiserror::Error;

/// Whether a robot executes a valid plan on its own or waits for an operator. On the wire
/// `"autonomous"` or `"supervised"`; on a command line `auto` is accepted too (`FromStr`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// A valid plan executes at once.
    Autonomous,
    /// A plan waits for an operator's approval of that exact plan.
    Supervised,
}

impl fmt::Display for Mode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Mode::Autonomous => "autonomous",
            Mode::Supervised => "supervised",
        })
    }
}

/// A mode name that is not one.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("unknown mode {0:?}: use autonomous or supervised")]
pub struct UnknownMode(pub String);

impl std::str::FromStr for Mode {
    type Err = UnknownMode;

    /// `autonomous` (or its short form `auto`) or `supervised`, as typed on a command line.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "autonomous" | "auto" => Ok(Mode::Autonomous),
            "supervised" => Ok(Mode::Supervised),
            other => Err(UnknownMode(other.to_string())),
        }
    }
}

/// Where a robot's supervisor is: sense -> plan -> (approval) -> execute -> stance. Every
/// change is published as a `transition` event.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum State {
    /// Looking, with nothing to do.
    Idle,
    /// An obstacle is in the path: planning a motion for it.
    Sensing,
    /// A checked plan exists; the mode decides what happens next.
    PlanReady,
    /// Supervised mode: the plan waits for an operator's approval until it expires.
    AwaitingApproval,
    /// The legs follow the plan, with the overload monitor on.
    Executing,
    /// The motion is being abandoned (abort, overload, lost lease); the legs then return to stance.
    Aborting,
    /// The legs go back to stance (after a motion or an abort).
    ReturningToStance,
    /// Emergency-stopped: legs hold still, nothing moves until the stop is released.
    Stopped,
    /// The robot or its driver failed: the joints hold where they are; the transition says why.
    Fault,
}

impl fmt::Display for State {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            State::Idle => "idle",
            State::Sensing => "sensing",
            State::PlanReady => "plan_ready",
            State::AwaitingApproval => "awaiting_approval",
            State::Executing => "executing",
            State::Aborting => "aborting",
            State::ReturningToStance => "returning_to_stance",
            State::Stopped => "stopped",
            State::Fault => "fault",
        })
    }
}

/// One change of the supervisor's state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Transition {
    /// The state left.
    pub from: State,
    /// The state entered.
    pub to: State,
    /// Why, for people (e.g. "plan r1-p3 approved by alice").
    pub reason: String,
    /// Robot clock, s.
    pub at: f64,
}

/// Who holds a robot's lease: the one operator who may approve plans and change its mode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct LeaseInfo {
    /// The holder's operator name.
    pub holder: String,
    /// Counts the lease's changes of hands since the agent started: an approval names the
    /// epoch it was sent under, and one from an earlier holding is refused (`stale_lease`).
    pub epoch: u64,
    /// Time left before the lease lapses without a heartbeat, s.
    pub expires_in_s: f64,
}

/// What an operator asks of one robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum Command {
    /// Execute this exact plan (supervised mode). Needs the lease, and names what the operator
    /// saw: the plan's id and content hash, and the lease epoch it is sent under.
    Approve {
        /// The plan's id, as its `plans` message gives it.
        plan_id: String,
        /// The plan's `plan_hash`, as its `plans` message gives it.
        plan_hash: String,
        /// The lease's `epoch` when the approval was sent (status or the lease_take reply).
        lease_epoch: u64,
    },
    /// Abandon whatever is going on; a moving leg returns to stance. Anyone, any state.
    Abort,
    /// Emergency stop: every joint holds where it is. Anyone, any state.
    Estop,
    /// Leave the emergency stop. Needs the lease if someone holds it; while E-Stop endpoints
    /// are registered, every one must be fresh and the sender must hold one of them.
    ReleaseEstop,
    /// Registers (or renews) an E-Stop endpoint of the sender's, on the E-Stop key: from now on
    /// it must answer each challenge within `timeout_s` or the robot settles (abandons its
    /// motion, returns the leg to stance and holds), and within `cut_timeout_s` or the robot
    /// cuts (freezes and switches its motors off). The reply carries the first challenge.
    EstopRegister {
        /// The endpoint's name, one per keeper (1 to 64 letters, digits, '.', '-', '_').
        endpoint: String,
        /// Silence after which the robot settles, s.
        timeout_s: f64,
        /// Silence after which the robot cuts its motors, s (more than `timeout_s`).
        cut_timeout_s: f64,
    },
    /// An endpoint's check-in, answering the last challenge the robot gave it (a replayed or
    /// late check-in names an older one and does not count). The reply carries the next.
    EstopCheckIn {
        /// The endpoint's name.
        endpoint: String,
        /// The challenge being answered.
        challenge: u64,
    },
    /// Withdraws an endpoint of the sender's: the robot no longer waits for its check-ins.
    EstopDeregister {
        /// The endpoint's name.
        endpoint: String,
    },
    /// Needs the lease.
    SetMode {
        /// The mode to switch to.
        mode: Mode,
    },
    /// Take the lease; `force` takes it over from its holder.
    LeaseTake {
        /// Take it from another holder (false when absent).
        #[serde(default)]
        force: bool,
    },
    /// Give the lease up (the holder only).
    LeaseRelease,
    /// Keeps the caller's lease alive.
    Heartbeat,
}

impl Command {
    /// The `type` string, as on the wire.
    pub fn name(&self) -> &'static str {
        match self {
            Command::Approve { .. } => "approve",
            Command::Abort => "abort",
            Command::Estop => "estop",
            Command::ReleaseEstop => "release_estop",
            Command::SetMode { .. } => "set_mode",
            Command::LeaseTake { .. } => "lease_take",
            Command::LeaseRelease => "lease_release",
            Command::Heartbeat => "heartbeat",
            Command::EstopRegister { .. } => "estop_register",
            Command::EstopCheckIn { .. } => "estop_check_in",
            Command::EstopDeregister { .. } => "estop_deregister",
        }
    }

    /// Whether it belongs on the E-Stop key (`legi/<id>/estop/<operator>`) rather than the
    /// command key: the stop itself and the endpoints' check-ins.
    pub fn is_estop_path(&self) -> bool {
        matches!(
            self,
            Command::Estop
                | Command::EstopRegister { .. }
                | Command::EstopCheckIn { .. }
                | Command::EstopDeregister { .. }
        )
    }
}

/// The payload of a query on `legi/<robot-id>/command`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CommandRequest {
    /// The protocol version (`SCHEMA_VERSION`, now 2); another is refused before anything else is read.
    pub schema_version: u32,
    /// The robot this is meant for; must match the key it was sent on.
    pub robot_id: String,
    /// Who asks: the lease and the audit log name them.
    pub operator: String,
    /// Chosen by the sender, echoed in the reply and the event log.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub request_id: Option<String>,
    /// What to do.
    pub command: Command,
}

impl CommandRequest {
    /// A request of this protocol's version, with no `request_id`.
    pub fn new(robot_id: &str, operator: &str, command: Command) -> Self {
        Self {
            schema_version: SCHEMA_VERSION,
            robot_id: robot_id.to_string(),
            operator: operator.to_string(),
            request_id: None,
            command,
        }
    }
}

/// Every way a request can fail, on the wire. `code` names the case. The supervisor's
/// refusals (lease, plan, stop) are among them: refusing changes nothing.
#[derive(Debug, Clone, PartialEq, Error, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "code", rename_all = "snake_case")]
pub enum RequestError {
    #[error("the payload is not a valid request: {detail}")]
    /// Not JSON, or not a request's shape.
    MalformedRequest {
        /// What the parser said.
        detail: String,
    },
    #[error("schema version {got:?} is not supported (this robot speaks {supported})")]
    /// The request's `schema_version` is missing or not this protocol's.
    UnsupportedSchemaVersion {
        /// The version sent (null: none was).
        got: Option<u64>,
        /// The version this robot speaks.
        supported: u32,
    },
    #[error("the request names robot {addressed:?} but reached {this_robot:?}")]
    /// The body names another robot than the key it was sent on.
    WrongRobot {
        /// The robot the body names.
        addressed: String,
        /// The robot that received it.
        this_robot: String,
    },
    #[error("the request is {size} bytes; a robot reads at most {limit}")]
    /// Larger than [`MAX_REQUEST_BYTES`]: refused unread.
    PayloadTooLarge {
        /// The payload's size, bytes.
        size: usize,
        /// The limit, bytes.
        limit: usize,
    },
    #[error("{detail}")]
    /// No usable operator name: the lease, the audit log and the command key need one.
    BadOperator {
        /// What is wrong with it.
        detail: String,
    },
    #[error(
        "the request names operator {payload:?} but came on {key:?}'s command key: an operator commands only in their own name"
    )]
    /// The body names another operator than the key it was sent on (the key is what the
    /// router's access control checked).
    OperatorMismatch {
        /// The operator of the key (`legi/<id>/command/<operator>`).
        key: String,
        /// The operator the body names.
        payload: String,
    },
    #[error("the agent did not answer in time: {detail}")]
    /// The agent cannot answer: starting up, or its control loop stopped or too slow.
    AgentUnavailable {
        /// Which of these.
        detail: String,
    },
    #[error("the robot has {queued} requests waiting already: try again shortly")]
    /// The robot's command queue is full; nothing was done. (E-Stops have their own path.)
    Busy {
        /// Requests waiting.
        queued: usize,
    },
    #[error("no plan is awaiting approval or executing")]
    /// The plan queryable has nothing to show.
    NoPlan,
    #[error("this needs the robot's lease and nobody holds it: take it first (operator-cli lease take ROBOT)")]
    /// The command needs the lease and nobody holds it.
    LeaseRequired,
    #[error(
        "the lease is held by {holder}: ask them, or take it over explicitly (operator-cli lease take ROBOT --force)"
    )]
    /// Another operator holds the lease.
    LeaseHeldBy {
        /// Their operator name.
        holder: String,
    },
    #[error("no plan {plan_id} is known to this robot")]
    /// The robot never made (or has forgotten) that plan.
    UnknownPlan {
        /// The id asked for.
        plan_id: String,
    },
    #[error("plan {plan_id} can no longer be approved: {reason}")]
    /// The plan was known but can no longer be approved.
    StalePlan {
        /// The id asked for.
        plan_id: String,
        /// Expired, superseded by a newer plan, withdrawn, or the mode changed.
        reason: String,
    },
    #[error(
        "plan {plan_id} was made before the agent last restarted (this run is {run}): approve the plan it shows now"
    )]
    /// The plan id is from an earlier run of the agent (ids name the run they were made in).
    PlanFromEarlierRun {
        /// The id asked for.
        plan_id: String,
        /// This run's id.
        run: String,
    },
    #[error("plan {plan_id} is not the plan you saw (its content hash differs): look at it again")]
    /// The approval's `plan_hash` is not the plan's.
    PlanHashMismatch {
        /// The id asked for.
        plan_id: String,
    },
    #[error("the approval was sent under lease epoch {given}, but the lease is now at epoch {current}: take the lease and look again")]
    /// The approval names a lease epoch other than the current one (the lease changed hands since).
    StaleLease {
        /// The epoch the approval names.
        given: u64,
        /// The lease's epoch now.
        current: u64,
    },
    #[error("request id {request_id:?} was used already by this operator for another command")]
    /// The operator reused a request id for a different request. (The same request again is
    /// answered with its first reply, not executed twice.)
    DuplicateRequestId {
        /// The id.
        request_id: String,
    },
    #[error("E-Stop endpoint {endpoint:?} is not registered by this operator")]
    /// A check-in or withdrawal for an endpoint the sender never registered (or has withdrawn).
    UnknownEndpoint {
        /// The endpoint named.
        endpoint: String,
    },
    #[error("check-in of {endpoint:?} answers an old challenge: a replayed or late check-in does not count")]
    /// The check-in's challenge is not the one the robot gave the endpoint last.
    StaleCheckIn {
        /// The endpoint named.
        endpoint: String,
    },
    #[error("E-Stop endpoint timeouts are bad: {detail}")]
    /// Timeouts that are not positive, a cut timeout not past the settle timeout, or longer
    /// than the robot allows.
    BadEstopTimeouts {
        /// What is wrong.
        detail: String,
    },
    #[error(
        "E-Stop endpoints {endpoints:?} are not fresh (or too few are registered): nothing moves until they check in"
    )]
    /// Motion or a release while an endpoint is silent, or fewer are registered than the robot requires.
    EndpointsNotFresh {
        /// The silent ones (empty: too few registered).
        endpoints: Vec<String>,
    },
    #[error("only an operator holding a registered E-Stop endpoint may release the stop")]
    /// A release from an operator with no endpoint, while endpoints are registered.
    NotAnEndpoint,
    #[error("nothing is waiting for approval (the robot is {state})")]
    /// No plan is waiting for approval.
    NothingToApprove {
        /// The state the robot is in instead.
        state: State,
    },
    #[error("the robot is emergency-stopped: release the stop first (operator-cli estop --release ROBOT)")]
    /// An approval while the robot is emergency-stopped.
    EStopped,
    #[error("the robot is not emergency-stopped")]
    /// A release of the stop, but the robot is not stopped.
    NotStopped,
}

impl RequestError {
    /// The `code` string, as on the wire.
    pub fn code(&self) -> String {
        serde_json::to_value(self)
            .ok()
            .and_then(|v| v.get("code").and_then(|c| c.as_str()).map(str::to_owned))
            .unwrap_or_else(|| "unknown".to_string())
    }
}

/// The answer to every request: an acknowledgement or a typed error.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct CommandReply {
    /// The protocol version (`SCHEMA_VERSION`, now 2).
    pub schema_version: u32,
    /// The robot answering.
    pub robot_id: String,
    /// The request's `request_id`, echoed (absent when the request had none or could not be read).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub request_id: Option<String>,
    /// Acknowledged or refused.
    pub result: ReplyResult,
}

/// What became of a request; `status` names the case.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum ReplyResult {
    /// Done; the robot's state after it.
    Ack {
        /// State after the command.
        state: State,
        /// Mode after the command.
        mode: Mode,
        /// Lease after the command (null: nobody holds it).
        lease: Option<LeaseInfo>,
        /// What was done, for people.
        message: String,
        /// The next challenge for an E-Stop endpoint (the reply to its registration or check-in).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        challenge: Option<u64>,
    },
    /// Refused; nothing changed.
    Error {
        /// Why, typed (its `code` names the case).
        error: RequestError,
        /// The error as a sentence that says what to do.
        message: String,
    },
}

impl CommandReply {
    /// A refusal from `robot_id`, its message the error's own sentence.
    pub fn error(robot_id: &str, request_id: Option<String>, error: RequestError) -> Self {
        let message = error.to_string();
        Self {
            schema_version: SCHEMA_VERSION,
            robot_id: robot_id.to_string(),
            request_id,
            result: ReplyResult::Error { error, message },
        }
    }
}

/// The largest request a robot reads, bytes: a request is a few hundred bytes; anything near
/// this is not one, and is refused before it is parsed.
pub const MAX_REQUEST_BYTES: usize = 16 * 1024;

/// The longest string a request may carry in `request_id` or `plan_id`, characters.
pub const MAX_FIELD_CHARS: usize = 128;

fn plan_id(c: &Command) -> Option<&str> {
    match c {
        Command::Approve { plan_id, .. } => Some(plan_id),
        Command::EstopRegister { endpoint, .. }
        | Command::EstopCheckIn { endpoint, .. }
        | Command::EstopDeregister { endpoint } => Some(endpoint),
        _ => None,
    }
}

/// Parses a request that reached robot `this_robot` on `key_operator`'s command key, checking
/// the version before the shape so that a newer client is told about the version, not about a
/// field it added.
pub fn parse_request(
    bytes: &[u8],
    this_robot: &str,
    key_operator: &str,
) -> Result<CommandRequest, (Option<String>, RequestError)> {
    if bytes.len() > MAX_REQUEST_BYTES {
        return Err((None, RequestError::PayloadTooLarge { size: bytes.len(), limit: MAX_REQUEST_BYTES }));
    }
    let value: serde_json::Value = serde_json::from_slice(bytes)
        .map_err(|e| (None, RequestError::MalformedRequest { detail: format!("not JSON: {e}") }))?;
    let request_id = value
        .get("request_id")
        .and_then(|v| v.as_str())
        .filter(|id| id.chars().count() <= MAX_FIELD_CHARS)
        .map(str::to_owned);
    let version = value.get("schema_version").and_then(|v| v.as_u64());
    if version != Some(u64::from(SCHEMA_VERSION)) {
        return Err((request_id, RequestError::UnsupportedSchemaVersion { got: version, supported: SCHEMA_VERSION }));
    }
    let req: CommandRequest = serde_json::from_value(value)
        .map_err(|e| (request_id.clone(), RequestError::MalformedRequest { detail: e.to_string() }))?;
    let long = [("request_id", req.request_id.as_deref()), ("plan_id or endpoint", plan_id(&req.command))]
        .into_iter()
        .find(|(_, v)| v.is_some_and(|v| v.chars().count() > MAX_FIELD_CHARS));
    if let Some((field, _)) = long {
        let detail = format!("{field} is longer than {MAX_FIELD_CHARS} characters");
        return Err((request_id, RequestError::MalformedRequest { detail }));
    }
    if req.robot_id != this_robot {
        return Err((
            request_id,
            RequestError::WrongRobot { addressed: req.robot_id, this_robot: this_robot.to_string() },
        ));
    }
    if let Err(e) = crate::keys::validate_operator(&req.operator) {
        return Err((request_id, RequestError::BadOperator { detail: e.to_string() }));
    }
    if req.operator != key_operator {
        return Err((request_id, RequestError::OperatorMismatch { key: key_operator.into(), payload: req.operator }));
    }
    Ok(req)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn json(v: serde_json::Value) -> Vec<u8> {
        serde_json::to_vec(&v).unwrap()
    }

    #[test]
    fn a_good_request_parses() {
        let req = CommandRequest::new(
            "r1",
            "alice",
            Command::Approve { plan_id: "r1-3".into(), plan_hash: "ab".into(), lease_epoch: 1 },
        );
        let bytes = serde_json::to_vec(&req).unwrap();
        assert_eq!(parse_request(&bytes, "r1", "alice").unwrap(), req);
        let wire: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
        assert_eq!(wire["command"]["type"], "approve");
    }

    #[test]
    fn bad_requests_get_typed_errors() {
        let cases: Vec<(Vec<u8>, &str)> = vec![
            (b"{not json".to_vec(), "malformed_request"),
            (b"".to_vec(), "malformed_request"),
            (
                json(serde_json::json!({"robot_id": "r1", "operator": "a", "command": {"type": "abort"}})),
                "unsupported_schema_version",
            ),
            (
                json(
                    serde_json::json!({"schema_version": 1, "robot_id": "r1", "operator": "a", "command": {"type": "abort"}}),
                ),
                "unsupported_schema_version",
            ),
            (
                json(
                    serde_json::json!({"schema_version": 2, "robot_id": "r1", "operator": "a", "command": {"type": "fly"}}),
                ),
                "malformed_request",
            ),
            (
                json(
                    serde_json::json!({"schema_version": 2, "robot_id": "r1", "operator": "a", "command": {"type": "abort"}, "extra": 1}),
                ),
                "malformed_request",
            ),
            (
                json(
                    serde_json::json!({"schema_version": 2, "robot_id": "r2", "operator": "a", "command": {"type": "abort"}}),
                ),
                "wrong_robot",
            ),
            (
                json(
                    serde_json::json!({"schema_version": 2, "robot_id": "r1", "operator": " ", "command": {"type": "abort"}}),
                ),
                "bad_operator",
            ),
            (
                json(
                    serde_json::json!({"schema_version": 2, "robot_id": "r1", "operator": "b", "command": {"type": "abort"}}),
                ),
                "operator_mismatch",
            ),
        ];
        for (bytes, code) in cases {
            let (_, err) = parse_request(&bytes, "r1", "a").unwrap_err();
            assert_eq!(err.code(), code, "{}", String::from_utf8_lossy(&bytes));
        }
    }

    #[test]
    fn oversized_payloads_and_fields_are_refused() {
        let big = vec![b' '; MAX_REQUEST_BYTES + 1];
        assert_eq!(parse_request(&big, "r1", "a").unwrap_err().1.code(), "payload_too_large");
        let long = "x".repeat(MAX_FIELD_CHARS + 1);
        for req in [
            serde_json::json!({"schema_version": 2, "robot_id": "r1", "operator": "a", "request_id": long, "command": {"type": "abort"}}),
            serde_json::json!({"schema_version": 2, "robot_id": "r1", "operator": "a", "command": {"type": "approve", "plan_id": long, "plan_hash": "x", "lease_epoch": 1}}),
        ] {
            let (id, err) = parse_request(&json(req), "r1", "a").unwrap_err();
            assert_eq!(err.code(), "malformed_request");
            assert_eq!(id, None, "an over-long request id is not echoed");
        }
    }

    #[test]
    fn request_id_is_kept_for_the_error_reply() {
        let bytes = json(serde_json::json!({"schema_version": 9, "request_id": "q7"}));
        let (id, _) = parse_request(&bytes, "r1", "a").unwrap_err();
        assert_eq!(id.as_deref(), Some("q7"));
    }

    #[test]
    fn command_errors_keep_their_code_on_the_wire() {
        let e = RequestError::LeaseHeldBy { holder: "bob".into() };
        let v = serde_json::to_value(&e).unwrap();
        assert_eq!(v["code"], "lease_held_by");
        assert_eq!(v["holder"], "bob");
    }

    proptest! {
        // Seeded: the same cases on every run, so a failure reproduces.
        #![proptest_config(proptest::test_runner::Config { rng_seed: proptest::test_runner::RngSeed::Fixed(1), ..Default::default() })]
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..256)) {
            let _ = parse_request(&bytes, "r1", "a");
        }

        #[test]
        fn arbitrary_json_never_panics(s in "\\{\"schema_version\":2,\"robot_id\":\"r1\",\"operator\":\".{0,10}\",\"command\":\\{\"type\":\"[a-z_]{0,14}\"(,\"[a-z_]{1,8}\":[0-9a-z\"]{1,6})?\\}\\}") {
            let _ = parse_request(s.as_bytes(), "r1", "a");
        }
    }
}
