//! Commands from operators, the robot's answers, and the states and modes they talk about.

use crate::SCHEMA_VERSION;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::fmt;
use thiserror::Error;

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

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum State {
    Idle,
    Sensing,
    PlanReady,
    AwaitingApproval,
    Executing,
    Aborting,
    ReturningToStance,
    /// Emergency-stopped: legs hold still, nothing moves until the stop is released.
    Stopped,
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

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Transition {
    pub from: State,
    pub to: State,
    pub reason: String,
    /// Robot clock, s.
    pub at: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct LeaseInfo {
    pub holder: String,
    /// Time left before the lease lapses without a heartbeat, s.
    pub expires_in_s: f64,
}

/// What an operator asks of one robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum Command {
    /// Execute this exact plan (supervised mode). Needs the lease.
    Approve {
        plan_id: String,
    },
    /// Abandon whatever is going on; a moving leg returns to stance. Anyone, any state.
    Abort,
    /// Emergency stop: every joint holds where it is. Anyone, any state.
    Estop,
    /// Leave the emergency stop. Needs the lease if someone holds it.
    ReleaseEstop,
    /// Needs the lease.
    SetMode {
        mode: Mode,
    },
    /// Take the lease; `force` takes it over from its holder.
    LeaseTake {
        #[serde(default)]
        force: bool,
    },
    LeaseRelease,
    /// Keeps the caller's lease alive.
    Heartbeat,
}

impl Command {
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
        }
    }
}

/// The payload of a query on `legi/<robot-id>/command`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CommandRequest {
    pub schema_version: u32,
    /// The robot this is meant for; must match the key it was sent on.
    pub robot_id: String,
    /// Who asks: the lease and the audit log name them.
    pub operator: String,
    /// Chosen by the sender, echoed in the reply and the event log.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub request_id: Option<String>,
    pub command: Command,
}

impl CommandRequest {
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
    MalformedRequest { detail: String },
    #[error("schema version {got:?} is not supported (this robot speaks {supported})")]
    UnsupportedSchemaVersion { got: Option<u64>, supported: u32 },
    #[error("the request names robot {addressed:?} but reached {this_robot:?}")]
    WrongRobot { addressed: String, this_robot: String },
    #[error("an operator name is required (1 to 64 printable characters)")]
    MissingOperator,
    #[error("the agent did not answer in time: {detail}")]
    AgentUnavailable { detail: String },
    #[error("no plan is awaiting approval or executing")]
    NoPlan,
    #[error("this needs the robot's lease and nobody holds it: take it first (operator-cli lease take ROBOT)")]
    LeaseRequired,
    #[error(
        "the lease is held by {holder}: ask them, or take it over explicitly (operator-cli lease take ROBOT --force)"
    )]
    LeaseHeldBy { holder: String },
    #[error("no plan {plan_id} is known to this robot")]
    UnknownPlan { plan_id: String },
    #[error("plan {plan_id} can no longer be approved: {reason}")]
    StalePlan { plan_id: String, reason: String },
    #[error("nothing is waiting for approval (the robot is {state})")]
    NothingToApprove { state: State },
    #[error("the robot is emergency-stopped: release the stop first (operator-cli estop --release ROBOT)")]
    EStopped,
    #[error("the robot is not emergency-stopped")]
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
    pub schema_version: u32,
    pub robot_id: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub request_id: Option<String>,
    pub result: ReplyResult,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum ReplyResult {
    /// Done; the robot's state after it.
    Ack { state: State, mode: Mode, lease: Option<LeaseInfo>, message: String },
    /// Refused; nothing changed.
    Error { error: RequestError, message: String },
}

impl CommandReply {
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

/// Parses a request for robot `this_robot`, checking the version before the shape so that a
/// newer client is told about the version, not about a field it added.
pub fn parse_request(bytes: &[u8], this_robot: &str) -> Result<CommandRequest, (Option<String>, RequestError)> {
    let value: serde_json::Value = serde_json::from_slice(bytes)
        .map_err(|e| (None, RequestError::MalformedRequest { detail: format!("not JSON: {e}") }))?;
    let request_id = value.get("request_id").and_then(|v| v.as_str()).map(str::to_owned);
    let version = value.get("schema_version").and_then(|v| v.as_u64());
    if version != Some(u64::from(SCHEMA_VERSION)) {
        return Err((request_id, RequestError::UnsupportedSchemaVersion { got: version, supported: SCHEMA_VERSION }));
    }
    let req: CommandRequest = serde_json::from_value(value)
        .map_err(|e| (request_id.clone(), RequestError::MalformedRequest { detail: e.to_string() }))?;
    if req.robot_id != this_robot {
        return Err((
            request_id,
            RequestError::WrongRobot { addressed: req.robot_id, this_robot: this_robot.to_string() },
        ));
    }
    let op = req.operator.trim();
    if op.is_empty() || op.chars().count() > 64 || op.chars().any(char::is_control) {
        return Err((request_id, RequestError::MissingOperator));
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
        let req = CommandRequest::new("r1", "alice", Command::Approve { plan_id: "r1-3".into() });
        let bytes = serde_json::to_vec(&req).unwrap();
        assert_eq!(parse_request(&bytes, "r1").unwrap(), req);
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
                    serde_json::json!({"schema_version": 2, "robot_id": "r1", "operator": "a", "command": {"type": "abort"}}),
                ),
                "unsupported_schema_version",
            ),
            (
                json(
                    serde_json::json!({"schema_version": 1, "robot_id": "r1", "operator": "a", "command": {"type": "fly"}}),
                ),
                "malformed_request",
            ),
            (
                json(
                    serde_json::json!({"schema_version": 1, "robot_id": "r1", "operator": "a", "command": {"type": "abort"}, "extra": 1}),
                ),
                "malformed_request",
            ),
            (
                json(
                    serde_json::json!({"schema_version": 1, "robot_id": "r2", "operator": "a", "command": {"type": "abort"}}),
                ),
                "wrong_robot",
            ),
            (
                json(
                    serde_json::json!({"schema_version": 1, "robot_id": "r1", "operator": " ", "command": {"type": "abort"}}),
                ),
                "missing_operator",
            ),
        ];
        for (bytes, code) in cases {
            let (_, err) = parse_request(&bytes, "r1").unwrap_err();
            assert_eq!(err.code(), code, "{}", String::from_utf8_lossy(&bytes));
        }
    }

    #[test]
    fn request_id_is_kept_for_the_error_reply() {
        let bytes = json(serde_json::json!({"schema_version": 9, "request_id": "q7"}));
        let (id, _) = parse_request(&bytes, "r1").unwrap_err();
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
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..256)) {
            let _ = parse_request(&bytes, "r1");
        }

        #[test]
        fn arbitrary_json_never_panics(s in "\\{\"schema_version\":1,\"robot_id\":\"r1\",\"operator\":\".{0,10}\",\"command\":\\{\"type\":\"[a-z_]{0,14}\"(,\"[a-z_]{1,8}\":[0-9a-z\"]{1,6})?\\}\\}") {
            let _ = parse_request(s.as_bytes(), "r1");
        }
    }
}
