//! The Python `eclipse-zenoh` client (tests/python/zenoh_client.py) against a real agent:
//! every message it receives validates against schemas/ with Python's `jsonschema`, and its
//! commands, good and bad, are answered as the protocol says.

use legi_fleet_tests::*;
use std::process::Command;
use std::time::Duration;

fn python_has_client() -> bool {
    Command::new("python3")
        .args(["-c", "import zenoh, jsonschema"])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false)
}

#[test]
fn a_python_zenoh_client_validates_every_message_and_commands_the_robot() {
    if !python_has_client() {
        // A missing client fails the test unless skipping is asked for: a silent skip would
        // hide a broken install on CI.
        if std::env::var_os("LEGI_SKIP_PYTHON").is_some() {
            eprintln!("SKIPPED: Python eclipse-zenoh / jsonschema not installed and LEGI_SKIP_PYTHON is set");
            return;
        }
        panic!("Python eclipse-zenoh / jsonschema missing: pip install -r tests/python/requirements.txt (or set LEGI_SKIP_PYTHON=1)");
    }
    let port = free_port();
    let mut router = router(port);
    let mut agent = agent("py1", port, &["--mode", "supervised"]);
    let root = workspace_root();
    let out = Command::new("python3")
        .arg(root.join("tests/python/zenoh_client.py"))
        .args(["--connect", &endpoint(port), "--robot", "py1", "--schemas"])
        .arg(root.join("schemas"))
        .args(["--seconds", "40"])
        .output()
        .expect("run python3");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "python client failed:\n{stdout}\n{stderr}\nagent: {}", agent.log());
    let summary: serde_json::Value = serde_json::from_str(stdout.trim()).expect("summary JSON");
    for t in ["status", "detections", "plans", "efforts", "events"] {
        assert!(summary["seen"][t].as_u64().unwrap_or(0) > 0, "no {t}: {summary}");
    }
    assert_eq!(summary["invalid"].as_array().map(Vec::len), Some(0), "{summary}");
    let codes: Vec<String> = summary["replies"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["reply"]["result"]["error"]["code"].as_str().unwrap_or("ack").to_string())
        .collect();
    assert_eq!(
        codes,
        ["ack", "malformed_request", "unsupported_schema_version", "unknown_plan", "ack", "ack", "ack"],
        "lease_take, malformed, wrong version, unknown plan, approve, abort, lease_release: {summary}"
    );
    assert!(agent.terminate(Duration::from_secs(20)).is_some_and(|s| s.success()), "{}", agent.log());
    assert!(router.terminate(Duration::from_secs(10)).is_some_and(|s| s.success()));
}
