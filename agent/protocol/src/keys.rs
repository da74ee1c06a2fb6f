//! Key expressions. One prefix per robot, so a subscriber picks one robot (`legi/r1/**`) or the
//! whole fleet (`legi/*/status`) with Zenoh's own wildcards.

use thiserror::Error;

/// The first segment of every key: `legi/<robot-id>/<topic>`.
pub const PREFIX: &str = "legi";

/// How many of its latest events a robot keeps for [`Topic::History`].
pub const EVENT_HISTORY: usize = 1024;

/// What a robot publishes or serves, and the last key segment it lives under.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Topic {
    /// [`crate::Status`], published periodically and on every transition; also a queryable.
    Status,
    /// [`crate::DetectionMsg`] at perception rate.
    Detections,
    /// [`crate::PlanMsg`] for every plan made.
    Plans,
    /// Queryable answering the plan now awaiting approval or executing, as a [`crate::PlanMsg`].
    Plan,
    /// [`crate::EffortBatch`] at control rate, batched.
    Efforts,
    /// [`crate::Event`]: the audit log.
    Events,
    /// Queryable answering the recent events (the last [`EVENT_HISTORY`]) from a sequence
    /// number on (`legi/<id>/history?since=<seq>`), one reply per event: what an operator that
    /// was away or reconnected refills a gap with.
    History,
    /// Queryables taking a [`crate::CommandRequest`], answering a [`crate::CommandReply`]: one key
    /// per operator, `legi/<id>/command/<operator>` ([`command_key`]), so that a router's access
    /// control can say who may command whom.
    Command,
    /// Queryables taking only E-Stops, one key per operator (`legi/<id>/estop/<operator>`,
    /// [`estop_key`]): their own path into the control loop, never queued behind commands.
    Estop,
    /// Liveliness tokens, one per operator (`legi/<id>/presence/<operator>`, [`presence_key`]):
    /// declared by an operator's process while it holds the robot's lease (`operator-cli lease
    /// --hold`). The lease lapses when its holder's token goes (the process died or lost its
    /// session), not a TTL later.
    Presence,
    /// Liveliness token: present while the agent runs.
    Alive,
}

impl Topic {
    /// Every topic, in the order the protocol's README lists them.
    pub const ALL: [Topic; 11] = [
        Topic::Status,
        Topic::Detections,
        Topic::Plans,
        Topic::Plan,
        Topic::Efforts,
        Topic::Events,
        Topic::History,
        Topic::Command,
        Topic::Estop,
        Topic::Presence,
        Topic::Alive,
    ];

    /// Whether the topic has one key per operator under the robot's (`legi/<id>/<topic>/<operator>`).
    pub fn per_operator(self) -> bool {
        matches!(self, Topic::Command | Topic::Estop | Topic::Presence)
    }

    /// The key's last segment, e.g. `status`.
    pub fn segment(self) -> &'static str {
        match self {
            Topic::Status => "status",
            Topic::Detections => "detections",
            Topic::Plans => "plans",
            Topic::Plan => "plan",
            Topic::Efforts => "efforts",
            Topic::Events => "events",
            Topic::History => "history",
            Topic::Command => "command",
            Topic::Estop => "estop",
            Topic::Presence => "presence",
            Topic::Alive => "alive",
        }
    }

    /// The key of this topic for one robot (for [`Topic::Command`], the parent of every
    /// operator's key). The id must have passed [`validate_robot_id`].
    pub fn key(self, robot_id: &str) -> String {
        format!("{PREFIX}/{robot_id}/{}", self.segment())
    }

    /// The key of this topic for every robot (for [`Topic::Command`], every operator's key of
    /// every robot).
    pub fn fleet_key(self) -> String {
        if self.per_operator() {
            operator_key(self, "*", "*")
        } else {
            format!("{PREFIX}/*/{}", self.segment())
        }
    }
}

/// The key of a per-operator topic ([`Topic::per_operator`]) of `robot_id` for `operator`:
/// `legi/<robot>/<topic>/<operator>`. Both must have passed [`validate_robot_id`] and
/// [`validate_operator`] (or be `*`, for a pattern).
pub fn operator_key(topic: Topic, robot_id: &str, operator: &str) -> String {
    format!("{}/{operator}", topic.key(robot_id))
}

/// The key on which `operator` commands `robot_id`: `legi/<robot>/command/<operator>`.
pub fn command_key(robot_id: &str, operator: &str) -> String {
    operator_key(Topic::Command, robot_id, operator)
}

/// The key on which `operator` E-Stops `robot_id`: `legi/<robot>/estop/<operator>`.
pub fn estop_key(robot_id: &str, operator: &str) -> String {
    operator_key(Topic::Estop, robot_id, operator)
}

/// The liveliness token by which `operator` says it is there for `robot_id` while it holds the
/// lease: `legi/<robot>/presence/<operator>`.
pub fn presence_key(robot_id: &str, operator: &str) -> String {
    operator_key(Topic::Presence, robot_id, operator)
}

/// Every operator's command key of one robot, `legi/<robot>/command/*`: what its command
/// queryable serves.
pub fn command_keys(robot_id: &str) -> String {
    command_key(robot_id, "*")
}

/// The robot, topic and operator of a per-operator key such as `legi/r1/command/alice`; None
/// for any other key (wildcards included).
pub fn parse_operator_key(key: &str) -> Option<(&str, Topic, &str)> {
    let mut parts = key.split('/');
    let (prefix, id, segment, operator) = (parts.next()?, parts.next()?, parts.next()?, parts.next()?);
    if prefix != PREFIX
        || parts.next().is_some()
        || validate_robot_id(id).is_err()
        || validate_operator(operator).is_err()
    {
        return None;
    }
    let topic = Topic::ALL.into_iter().find(|t| t.per_operator() && t.segment() == segment)?;
    Some((id, topic, operator))
}

/// Why a string cannot be an operator name.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error(
    "operator name {0:?} must be 1 to 64 letters, digits, '.', '-' or '_' (it becomes one segment of a Zenoh key; \
     in the secure setup it is the name in the operator's certificate, op-<name>)"
)]
pub struct OperatorNameError(pub String);

/// An operator name is one key segment, like a robot id, and may also hold '.'.
pub fn validate_operator(name: &str) -> Result<(), OperatorNameError> {
    let ok = |c: char| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.');
    if name.is_empty() || name.chars().count() > 64 || !name.chars().all(ok) || name.starts_with('.') {
        return Err(OperatorNameError(name.to_string()));
    }
    Ok(())
}

/// Why a string cannot be a robot id.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum RobotIdError {
    /// Nothing given.
    #[error("a robot id cannot be empty")]
    Empty,
    /// Over 64 characters (the id as given).
    #[error("robot id {0:?} is longer than 64 characters")]
    TooLong(String),
    /// A character Zenoh keys cannot hold in one segment (the id as given).
    #[error("robot id {0:?} may hold only letters, digits, '-' and '_' (it becomes one segment of a Zenoh key)")]
    BadCharacter(String),
}

/// A robot id is one key segment: no '/', no wildcards, nothing Zenoh reserves.
pub fn validate_robot_id(id: &str) -> Result<(), RobotIdError> {
    if id.is_empty() {
        return Err(RobotIdError::Empty);
    }
    if id.chars().count() > 64 {
        return Err(RobotIdError::TooLong(id.to_string()));
    }
    if !id.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_') {
        return Err(RobotIdError::BadCharacter(id.to_string()));
    }
    Ok(())
}

/// The robot id and topic of a key such as `legi/r1/status`; None for keys outside the protocol.
pub fn parse_key(key: &str) -> Option<(&str, Topic)> {
    let mut parts = key.split('/');
    let (prefix, id, segment) = (parts.next()?, parts.next()?, parts.next()?);
    if prefix != PREFIX || parts.next().is_some() || validate_robot_id(id).is_err() {
        return None;
    }
    let topic = Topic::ALL.into_iter().find(|t| t.segment() == segment)?;
    Some((id, topic))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn keys_round_trip() {
        for t in Topic::ALL {
            let k = t.key("weaver-2");
            assert_eq!(parse_key(&k), Some(("weaver-2", t)));
        }
        assert_eq!(Topic::Status.fleet_key(), "legi/*/status");
    }

    #[test]
    fn ids_that_would_break_keys_are_refused() {
        for bad in ["", "a/b", "*", "r$1", "r 1", "**", "r?"] {
            assert!(validate_robot_id(bad).is_err(), "{bad:?}");
        }
        assert!(validate_robot_id(&"x".repeat(65)).is_err());
        assert!(validate_robot_id("weaver_01-A").is_ok());
    }

    #[test]
    fn command_keys_name_the_operator() {
        assert_eq!(command_key("r1", "alice"), "legi/r1/command/alice");
        assert_eq!(command_keys("r1"), "legi/r1/command/*");
        assert_eq!(parse_operator_key("legi/r1/command/alice.b"), Some(("r1", Topic::Command, "alice.b")));
        assert_eq!(parse_operator_key(&estop_key("r1", "bob")), Some(("r1", Topic::Estop, "bob")));
        assert_eq!(Topic::Estop.fleet_key(), "legi/*/estop/*");
        assert_eq!(parse_operator_key(&presence_key("r1", "ann")), Some(("r1", Topic::Presence, "ann")));
        for k in
            ["legi/r1/command", "legi/r1/command/*", "legi/r1/command/a/b", "legi/r1/status/alice", "x/r1/command/a"]
        {
            assert_eq!(parse_operator_key(k), None, "{k}");
        }
        for bad in ["", "a b", "a/b", "*", "a@b", ".hidden", &"x".repeat(65)] {
            assert!(validate_operator(bad).is_err(), "{bad:?}");
        }
        assert!(validate_operator("alice_2.ops-team").is_ok());
    }

    #[test]
    fn foreign_keys_are_not_ours() {
        for k in ["legi/r1", "legi/r1/status/x", "other/r1/status", "legi/r1/unknown", "legi/*/status"] {
            assert_eq!(parse_key(k), None, "{k}");
        }
    }

    proptest! {
        // Seeded: the same cases on every run, so a failure reproduces.
        #![proptest_config(proptest::test_runner::Config { rng_seed: proptest::test_runner::RngSeed::Fixed(1), ..Default::default() })]
        #[test]
        fn parse_key_never_panics(s in ".{0,80}") {
            let _ = parse_key(&s);
            let _ = validate_robot_id(&s);
            let _ = parse_operator_key(&s);
            let _ = validate_operator(&s);
        }
    }
}
