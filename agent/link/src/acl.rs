//! The access control a fleet's routers enforce, generated from who is in the fleet (Zenoh's
//! ACL has no templates: one rule per robot and per operator). Default deny. Peers are named by
//! their certificates' common names (see [`crate::identity`]):
//!
//! - robot `<id>` (`robot-<id>`) puts, replies, serves queryables and declares liveliness only
//!   under `legi/<id>/**`, and is sent only queries meant for it;
//! - every operator (`op-<name>`) subscribes and queries status and plans; operator `<name>`
//!   queries only its own command and E-Stop keys of each robot, `legi/<id>/command/<name>` and
//!   `legi/<id>/estop/<name>`; operators never put, reply or serve;
//! - routers (`router-<name>`) forward everything between each other (each filters its own
//!   clients).
//!
//! A message crosses a router twice, in from its sender and out to each receiver: both faces
//! must allow it, so the rules come in ingress and egress pairs.

use legi_protocol::keys::{
    command_key, estop_key, operator_key, presence_key, validate_operator, validate_robot_id, Topic, PREFIX,
};
use serde_json::{json, Value};
use thiserror::Error;

use crate::identity::{OPERATOR_PREFIX, ROBOT_PREFIX, ROUTER_PREFIX};

/// Who is in a fleet: what the access control is generated from.
#[derive(Debug, Clone, Default)]
pub struct Fleet {
    /// Robot ids.
    pub robots: Vec<String>,
    /// Operator names (their certificates say `op-<name>`).
    pub operators: Vec<String>,
    /// Other routers' names (`router-<name>`), for a fleet with several.
    pub routers: Vec<String>,
}

/// Why a fleet cannot be made into an access control.
#[derive(Debug, Error)]
pub enum AclError {
    /// A name cannot be a key segment.
    #[error("{0}")]
    BadName(String),
    /// Someone is listed twice.
    #[error("{0:?} is listed twice")]
    Duplicate(String),
    /// No robot or no operator: the access control would deny everything.
    #[error("a fleet needs at least one robot and one operator (--robots r1,r2 --operators alice,bob)")]
    Empty,
}

fn all_keys() -> String {
    format!("{PREFIX}/**")
}

fn rule(id: String, flow: &str, messages: &[&str], keys: Vec<String>) -> Value {
    json!({ "id": id, "permission": "allow", "flows": [flow], "messages": messages, "key_exprs": keys })
}

/// The `access_control` section of a router's Zenoh configuration for `fleet`.
pub fn access_control(fleet: &Fleet) -> Result<Value, AclError> {
    if fleet.robots.is_empty() || fleet.operators.is_empty() {
        return Err(AclError::Empty);
    }
    check_names(fleet)?;
    let (mut rules, mut subjects, mut policies) = (Vec::new(), Vec::new(), Vec::new());
    let mut grant = |subject: String, names: Vec<String>, new_rules: Vec<Value>| {
        let ids: Vec<Value> = new_rules.iter().map(|r| r["id"].clone()).collect();
        rules.extend(new_rules);
        subjects.push(json!({ "id": subject, "cert_common_names": names }));
        policies.push(json!({ "rules": ids, "subjects": [subject] }));
    };

    for id in &fleet.robots {
        let own = format!("{PREFIX}/{id}/**");
        let cn = format!("{ROBOT_PREFIX}{id}");
        // Fleet-wide status and plan queries (`legi/*/status`) reach every robot under the key asked.
        let asked = vec![own.clone(), Topic::Status.fleet_key(), Topic::Plan.fleet_key(), Topic::History.fleet_key()];
        grant(
            cn.clone(),
            vec![cn.clone()],
            vec![
                rule(
                    format!("{cn}-sends"),
                    "ingress",
                    &["put", "delete", "reply", "declare_queryable", "liveliness_token"],
                    vec![own],
                ),
                rule(format!("{cn}-is-asked"), "egress", &["query"], asked),
                // Who subscribes (the operators' `legi/*/status` and the like): a publisher
                // that learns of no subscriber sends nothing.
                rule(format!("{cn}-learns-subscribers"), "egress", &["declare_subscriber"], vec![all_keys()]),
                // Which of its lease holders are there (their presence tokens).
                rule(
                    format!("{cn}-watches-presence"),
                    "ingress",
                    &["declare_liveliness_subscriber", "liveliness_query"],
                    vec![operator_key(Topic::Presence, id, "*")],
                ),
                rule(
                    format!("{cn}-learns-presence"),
                    "egress",
                    &["liveliness_token"],
                    vec![operator_key(Topic::Presence, id, "*")],
                ),
            ],
        );
    }

    let operator_cns: Vec<String> = fleet.operators.iter().map(|o| format!("{OPERATOR_PREFIX}{o}")).collect();
    grant(
        "operators".into(),
        operator_cns,
        vec![
            rule(
                "operators-watch".into(),
                "ingress",
                &["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
                vec![all_keys()],
            ),
            rule(
                "operators-ask".into(),
                "ingress",
                &["query"],
                vec![Topic::Status.fleet_key(), Topic::Plan.fleet_key()],
            ),
            rule(
                "operators-receive".into(),
                "egress",
                &["put", "delete", "reply", "declare_queryable", "liveliness_token"],
                vec![all_keys()],
            ),
        ],
    );
    for name in &fleet.operators {
        let cn = format!("{OPERATOR_PREFIX}{name}");
        let own_keys = vec![command_key("*", name), estop_key("*", name)];
        grant(
            cn.clone(),
            vec![cn.clone()],
            vec![
                rule(format!("{cn}-commands"), "ingress", &["query"], own_keys),
                // Its own presence only: nobody can keep another operator's lease alive.
                rule(format!("{cn}-presence"), "ingress", &["liveliness_token"], vec![presence_key("*", name)]),
            ],
        );
    }

    if !fleet.routers.is_empty() {
        let cns = fleet.routers.iter().map(|r| format!("{ROUTER_PREFIX}{r}")).collect();
        let every = [
            "put",
            "delete",
            "declare_subscriber",
            "query",
            "declare_queryable",
            "reply",
            "liveliness_token",
            "declare_liveliness_subscriber",
            "liveliness_query",
        ];
        grant(
            "routers".into(),
            cns,
            ["ingress", "egress"].iter().map(|f| rule(format!("routers-{f}"), f, &every, vec![all_keys()])).collect(),
        );
    }

    Ok(json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }))
}

/// A router configuration holding `fleet`'s access control, for `agent router --zenoh-config`
/// beside the TLS flags (JSON, which JSON5 reads).
pub fn router_config(fleet: &Fleet) -> Result<String, AclError> {
    let doc = json!({ "access_control": access_control(fleet)? });
    Ok(serde_json::to_string_pretty(&doc).unwrap_or_default())
}

fn check_names(fleet: &Fleet) -> Result<(), AclError> {
    let bad = |e: &dyn std::fmt::Display| AclError::BadName(e.to_string());
    for id in fleet.robots.iter().chain(&fleet.routers) {
        validate_robot_id(id).map_err(|e| bad(&e))?;
    }
    for o in &fleet.operators {
        validate_operator(o).map_err(|e| bad(&e))?;
    }
    let mut seen = std::collections::BTreeSet::new();
    let tagged = fleet
        .robots
        .iter()
        .map(|r| format!("{ROBOT_PREFIX}{r}"))
        .chain(fleet.operators.iter().map(|o| format!("{OPERATOR_PREFIX}{o}")))
        .chain(fleet.routers.iter().map(|r| format!("{ROUTER_PREFIX}{r}")));
    for cn in tagged {
        if !seen.insert(cn.clone()) {
            return Err(AclError::Duplicate(cn));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fleet() -> Fleet {
        Fleet { robots: vec!["r1".into(), "r2".into()], operators: vec!["alice".into(), "bob".into()], routers: vec![] }
    }

    #[test]
    fn zenoh_takes_the_generated_config() {
        let text = router_config(&fleet()).unwrap();
        let mut c = zenoh::Config::default();
        let doc: Value = serde_json::from_str(&text).unwrap();
        c.insert_json5("access_control", &doc["access_control"].to_string()).unwrap();
        assert_eq!(c.get_json("access_control/enabled").unwrap(), "true");
        assert_eq!(c.get_json("access_control/default_permission").unwrap(), "\"deny\"");
    }

    #[test]
    fn each_operator_commands_only_on_its_own_key() {
        let acl = access_control(&fleet()).unwrap();
        let rules = acl["rules"].as_array().unwrap();
        let alice = rules.iter().find(|r| r["id"] == "op-alice-commands").unwrap();
        assert_eq!(alice["key_exprs"], json!(["legi/*/command/alice", "legi/*/estop/alice"]));
        assert_eq!(alice["flows"], json!(["ingress"]));
        let presence = rules.iter().find(|r| r["id"] == "op-alice-presence").unwrap();
        assert_eq!(presence["key_exprs"], json!(["legi/*/presence/alice"]));
        assert_eq!(presence["messages"], json!(["liveliness_token"]));
        let r2 = rules.iter().find(|r| r["id"] == "robot-r2-sends").unwrap();
        assert_eq!(r2["key_exprs"], json!(["legi/r2/**"]));
        // No operator rule lets one put or reply on the way in.
        for r in rules.iter().filter(|r| r["id"].as_str().unwrap().starts_with("op")) {
            if r["flows"] == json!(["ingress"]) {
                let m = r["messages"].as_array().unwrap();
                assert!(!m.contains(&json!("put")) && !m.contains(&json!("reply")), "{r}");
            }
        }
    }

    #[test]
    fn bad_fleets_are_refused() {
        assert!(matches!(access_control(&Fleet::default()), Err(AclError::Empty)));
        let mut f = fleet();
        f.robots.push("r/3".into());
        assert!(matches!(access_control(&f), Err(AclError::BadName(_))));
        let mut f = fleet();
        f.operators.push("alice".into());
        assert!(matches!(access_control(&f), Err(AclError::Duplicate(n)) if n == "op-alice"));
    }
}
