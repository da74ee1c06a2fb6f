//! The CLI on its own: usage errors and an empty network give clear messages and the
//! documented exit codes. (The fleet tests in tests/ run it against real agents; this file
//! also makes `cargo test` build the operator-cli binary they start.)

// The helpers below are test code too: a failure to start the CLI is the test failing.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::process::Command;

fn cli(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_operator-cli")).args(args).output().expect("run operator-cli");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

fn lonely_port() -> String {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = l.local_addr().unwrap().port();
    drop(l);
    format!("tcp/127.0.0.1:{port}")
}

#[test]
fn bad_usage_exits_2_with_a_message() {
    let (code, _, err) = cli(&["approve"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("ROBOT"), "{err}");
    let (code, _, err) = cli(&["--connect", "127.0.0.1:7447", "robots"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("expected e.g. tcp/127.0.0.1:7447"), "{err}");
    let (code, _, err) = cli(&["estop", "--release"]);
    assert_ne!(code, 0, "{err}");
    let (code, _, err) = cli(&["mode", "r1", "manual"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("unknown mode \"manual\": use autonomous or supervised"), "{err}");
}

#[test]
fn every_mode_name_parses() {
    // Past the parser, an empty network answers "no such robot" (3), not bad usage (2).
    let ep = lonely_port();
    for mode in ["autonomous", "auto", "supervised"] {
        let (code, _, err) = cli(&["--listen", &ep, "--discovery-ms", "300", "mode", "r1", mode]);
        assert_eq!(code, 3, "{mode}: {err}");
    }
}

#[test]
fn an_empty_network_has_no_robots_and_commands_say_so() {
    // Listen on a port of our own and connect nowhere: nobody else is on this network.
    let ep = lonely_port();
    let (code, out, err) = cli(&["--listen", &ep, "--discovery-ms", "300", "robots"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("no robots alive"), "{out}");
    let (code, _, err) = cli(&["--listen", &ep, "--discovery-ms", "300", "abort", "r1"]);
    assert_eq!(code, 3, "{err}");
    assert!(err.contains("no robot \"r1\" is alive"), "{err}");
    let (code, out, _) = cli(&["--listen", &ep, "--discovery-ms", "300", "--json", "mode", "r1", "auto"]);
    assert_eq!(code, 3);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["code"], "no_such_robot");
}
