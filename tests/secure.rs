//! The secure fleet: a router with mutual TLS and the access control `agent acl` generates,
//! robots and operators as its clients with certificates made by the test. Each negative check
//! has a positive control on the same path (same session, same kind of message), so a denial
//! is the access control's doing and not a path that never worked.

// Test code: a failed unwrap is the test failing.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use legi_fleet_tests::pki::{Leaf, Pki};
use legi_fleet_tests::*;

use legi_link::{FleetClient, Role, ZenohOptions};
use legi_protocol::keys::{command_key, estop_key, presence_key};
use legi_protocol::{Command, CommandRequest};
use std::process::Command as Process;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait;

const LONG: Duration = Duration::from_secs(40);

fn tls_endpoint(port: u16) -> String {
    format!("tls/127.0.0.1:{port}")
}

/// A test's PKI: the fleet's CA and its leaves, a rogue CA's leaf, an expired leaf.
struct Certs {
    pki: Pki,
    router: Leaf,
}

impl Certs {
    fn new(tag: &str) -> Certs {
        let dir = std::env::temp_dir().join(format!("legi-pki-{tag}-{}", std::process::id()));
        let pki = Pki::new(&dir, "legi-test-ca");
        let router = pki.leaf("router-hub", false);
        Certs { pki, router }
    }

    fn flags(&self, leaf: &Leaf) -> Vec<String> {
        let p = |p: &std::path::Path| p.to_string_lossy().into_owned();
        vec!["--tls-cert".into(), p(&leaf.cert), "--tls-key".into(), p(&leaf.key), "--tls-ca".into(), p(&self.pki.ca)]
    }

    fn options(&self, leaf: &Leaf, port: u16) -> ZenohOptions {
        ZenohOptions { connect: vec![tls_endpoint(port)], ..Default::default() }.with_tls(
            leaf.cert.clone(),
            leaf.key.clone(),
            self.pki.ca.clone(),
        )
    }

    /// A client session of `leaf` (Err: Zenoh's refusal).
    fn open(&self, leaf: &Leaf, port: u16) -> Result<zenoh::Session, String> {
        let config = self.options(leaf, port).to_config(Role::Peer).map_err(|e| e.to_string())?;
        zenoh::open(config).wait().map_err(|e| e.to_string())
    }

    /// `agent router` with the fleet's generated access control, on TLS only.
    fn router(&self, port: u16, robots: &str, operators: &str) -> Proc {
        self.router_of(&self.router, port, None, &["acl", "--robots", robots, "--operators", operators])
    }

    /// `agent router` as `leaf`, listening on `port` (and connecting to the router at
    /// `upstream`), with the access control `agent acl` makes from `acl_args`.
    fn router_of(&self, leaf: &Leaf, port: u16, upstream: Option<u16>, acl_args: &[&str]) -> Proc {
        let acl = self.pki.dir.join(format!("acl-{port}.json5"));
        let out = Process::new(bin("agent")).args(acl_args).arg("-o").arg(&acl).output().expect("run agent acl");
        assert!(out.status.success(), "agent acl: {}", String::from_utf8_lossy(&out.stderr));
        let mut c = Process::new(bin("agent"));
        c.args(["router", "--listen", &tls_endpoint(port), "--zenoh-config"]).arg(&acl).args(self.flags(leaf));
        if let Some(up) = upstream {
            c.args(["--connect", &tls_endpoint(up)]);
        }
        Proc::spawn(&format!("router {port}"), c)
    }
}

/// Waits until a client with `leaf` gets a session: the router is up.
fn wait_router(certs: &Certs, leaf: &Leaf, port: u16) -> zenoh::Session {
    wait_for("the TLS router", LONG, || certs.open(leaf, port).ok())
}

#[test]
fn only_certificates_of_the_fleet_reach_the_router() {
    let _cpu = cpu_shared();
    let certs = Certs::new("connect");
    let port = free_port();
    let router = certs.router(port, "r1", "alice");
    let alice = certs.pki.leaf("op-alice", false);
    // Positive control: a certificate of the fleet connects on this endpoint.
    let session = wait_router(&certs, &alice, port);
    session.close().wait().expect("close");

    // Plain TCP to the TLS port.
    let plain = ZenohOptions { connect: vec![endpoint(port)], ..Default::default() };
    let mut config = plain.to_config(Role::Peer).expect("config");
    config.insert_json5("mode", "\"client\"").expect("mode");
    config.insert_json5("listen/endpoints", "[]").expect("listen");
    assert!(zenoh::open(config).wait().is_err(), "plain TCP reached the TLS router");

    // TLS trusting the CA, but with no client certificate.
    let mut config = plain.to_config(Role::Peer).expect("config");
    for (k, v) in [
        ("mode", "\"client\"".to_string()),
        ("listen/endpoints", "[]".into()),
        ("connect/endpoints", format!("[\"{}\"]", tls_endpoint(port))),
        ("transport/link/protocols", "[\"tls\"]".into()),
        ("transport/link/tls/root_ca_certificate", format!("{:?}", certs.pki.ca.to_string_lossy())),
    ] {
        config.insert_json5(k, &v).expect(k);
    }
    assert!(zenoh::open(config).wait().is_err(), "a client without a certificate got in");

    // A leaf with the right name from a rogue CA, and an expired leaf of the fleet's CA.
    let rogue = Pki::new(&certs.pki.dir.join("rogue"), "rogue-ca").leaf("op-alice", false);
    assert!(certs.open(&rogue, port).is_err(), "a rogue CA's certificate got in");
    let expired = certs.pki.leaf("op-alice", true);
    assert!(certs.open(&expired, port).is_err(), "an expired certificate got in");
    // The positive control again, after the refusals: the router still serves the fleet.
    assert!(certs.open(&alice, port).is_ok(), "router: {}", router.log());
}

/// Samples received, as (key, payload).
type Seen = Arc<Mutex<Vec<(String, String)>>>;

/// Collects every sample on `key` with their keys and payloads.
fn collect(session: &zenoh::Session, key: &str) -> (zenoh::pubsub::Subscriber<()>, Seen) {
    let got = Arc::new(Mutex::new(Vec::new()));
    let keep = Arc::clone(&got);
    let sub = session
        .declare_subscriber(key)
        .callback(move |s| {
            let payload = String::from_utf8_lossy(&s.payload().to_bytes()).into_owned();
            keep.lock().unwrap().push((s.key_expr().to_string(), payload));
        })
        .wait()
        .expect("subscriber");
    (sub, got)
}

/// Puts `payload` on `key` ten times over a second (a put right after a declaration can be lost).
fn put_for_a_while(session: &zenoh::Session, key: &str, payload: &str) {
    for _ in 0..10 {
        session.put(key, payload).wait().expect("put");
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Every reply (key or error payload) to one query.
fn replies(session: &zenoh::Session, key: &str, payload: Option<Vec<u8>>) -> Vec<String> {
    let mut get = session
        .get(key)
        .timeout(Duration::from_secs(2))
        .consolidation(zenoh::query::ConsolidationMode::None)
        .target(zenoh::query::QueryTarget::All);
    if let Some(p) = payload {
        get = get.payload(p);
    }
    let rx = get.wait().expect("get");
    let mut out = Vec::new();
    while let Ok(r) = rx.recv() {
        out.push(match r.result() {
            Ok(s) => s.key_expr().to_string(),
            Err(e) => format!("error: {}", String::from_utf8_lossy(&e.payload().to_bytes())),
        });
    }
    out
}

fn has(got: &Seen, payload: &str) -> bool {
    got.lock().unwrap().iter().any(|(_, p)| p == payload)
}

#[test]
fn each_peer_does_only_its_own_part() {
    let _cpu = cpu_shared();
    let certs = Certs::new("acl");
    let port = free_port();
    let router = certs.router(port, "r1,r2", "alice,bob");
    let leaves: Vec<Leaf> =
        ["robot-r1", "robot-r2", "op-alice", "op-bob"].iter().map(|cn| certs.pki.leaf(cn, false)).collect();
    let (r1_leaf, r2_leaf, alice_leaf, bob_leaf) = (&leaves[0], &leaves[1], &leaves[2], &leaves[3]);
    let _up = wait_router(&certs, alice_leaf, port);

    // An agent whose certificate names another robot refuses to start.
    let out = agent_command("r1", &[vec!["--connect".into(), tls_endpoint(port)], certs.flags(r2_leaf)].concat(), &[])
        .output()
        .expect("run agent");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("robot-r2") && err.contains("robot-r1"), "{err}");

    let zflags = |leaf: &Leaf| [vec!["--connect".to_string(), tls_endpoint(port)], certs.flags(leaf)].concat();
    let r1 = agent_with("r1", &zflags(r1_leaf), &["--mode", "supervised"]);
    let r2 = agent_with("r2", &zflags(r2_leaf), &["--mode", "supervised"]);

    // Positive: alice, named by her certificate, sees both robots and commands r1.
    let mut alice = FleetClient::open(&certs.options(alice_leaf, port), None).expect("alice's session");
    alice.discovery = LONG;
    assert_eq!(alice.operator(), "alice");
    let listed = wait_for("both robots listed with status", LONG, || {
        let l = alice.robots().ok()?;
        (l.len() == 2 && l.iter().all(|p| p.status.is_some())).then_some(l)
    });
    assert_eq!(listed.iter().map(|p| p.robot_id.as_str()).collect::<Vec<_>>(), ["r1", "r2"]);
    let ack = alice.command("r1", Command::LeaseTake { force: false }).unwrap_or_else(|e| {
        panic!("alice's lease: {e}\nrouter: {}\nr1: {}", router.log(), r1.log());
    });
    assert_eq!(ack.lease.map(|l| l.holder).as_deref(), Some("alice"));

    // The operator CLI in the secure setup: alice's certificate lists the fleet; bob's
    // certificate cannot act as alice.
    let cli_as = |leaf: &Leaf, args: &[&str]| {
        let mut c = Process::new(bin("operator-cli"));
        c.args(["--connect", &tls_endpoint(port)]).args(certs.flags(leaf)).args(args);
        c.output().expect("run operator-cli")
    };
    let out = cli_as(alice_leaf, &["--json", "robots"]);
    let listed: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap_or_default();
    assert_eq!(listed.as_array().map(Vec::len), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
    let out = cli_as(bob_leaf, &["--operator", "alice", "abort", "r1"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("op-bob") && err.contains("op-alice"), "{err}");

    // A client cannot claim another name than its certificate's.
    let claim = FleetClient::open(&certs.options(bob_leaf, port), Some("alice"));
    assert!(matches!(claim, Err(legi_link::ClientError::Identity(_))), "bob opened a session as alice");

    // Bob: his own command key works (positive control); alice's key gets no answer at all,
    // and his key with alice's name in the body is refused.
    let bob = FleetClient::open(&certs.options(bob_leaf, port), None).expect("bob's session");
    let bob_session = bob.session();
    let abort =
        |operator: &str| serde_json::to_vec(&CommandRequest::new("r1", operator, Command::Abort)).expect("request");
    let own = replies(bob_session, &command_key("r1", "bob"), Some(abort("bob")));
    assert_eq!(own, [command_key("r1", "bob")], "bob's abort on his own key: one ack on that key");
    let as_alice = replies(bob_session, &command_key("r1", "alice"), Some(abort("alice")));
    assert!(as_alice.is_empty(), "bob reached alice's command key: {as_alice:?}");
    let estop =
        |operator: &str| serde_json::to_vec(&CommandRequest::new("r1", operator, Command::Estop)).expect("request");
    let alice_stop = replies(bob_session, &estop_key("r1", "alice"), Some(estop("alice")));
    assert!(alice_stop.is_empty(), "bob reached alice's E-Stop key: {alice_stop:?}");
    let claimed = replies(bob_session, &command_key("r1", "bob"), Some(abort("alice")));
    assert_eq!(claimed.len(), 1, "{claimed:?}");
    assert!(claimed[0].contains("operator_mismatch"), "{claimed:?}");
    // Operators serve nothing: bob's queryable on a robot's status key is never asked.
    let asked_bob = Arc::new(AtomicUsize::new(0));
    let count = Arc::clone(&asked_bob);
    let _bob_q = bob_session
        .declare_queryable("legi/r1/status")
        .callback(move |_q| {
            count.fetch_add(1, Ordering::SeqCst);
        })
        .wait()
        .expect("queryable");

    // A rogue with r2's certificate (a second session of robot-r2).
    let rogue = certs.open(r2_leaf, port).expect("r2's second session");
    let asked_rogue_r1 = Arc::new(AtomicUsize::new(0));
    let count = Arc::clone(&asked_rogue_r1);
    let rogue_cmd = rogue
        .declare_queryable("legi/r1/command/*")
        .complete(true)
        .callback(move |q| {
            count.fetch_add(1, Ordering::SeqCst);
            let _ = q.reply(q.key_expr().clone(), "rogue").wait();
        })
        .wait()
        .expect("rogue queryable");
    // Its positive control: a queryable under its own prefix is asked.
    let _rogue_own = rogue
        .declare_queryable("legi/r2/status")
        .callback(|q| {
            let _ = q.reply("legi/r2/status", "rogue-status").wait();
        })
        .wait()
        .expect("rogue's own queryable");
    let _rogue_token = rogue.liveliness().declare_token("legi/r9/alive").wait().expect("token");
    let _rogue_own_token = rogue.liveliness().declare_token("legi/r2/probe").wait().expect("token");
    std::thread::sleep(Duration::from_millis(500));

    // A command to r1 gets exactly one reply, r1's; the rogue never sees it.
    let answered = replies(alice.session(), &command_key("r1", "alice"), Some(abort("alice")));
    assert_eq!(answered, [command_key("r1", "alice")], "one ack from r1");
    assert_eq!(asked_rogue_r1.load(Ordering::SeqCst), 0, "r2's certificate served r1's command key");
    let own_status = replies(alice.session(), "legi/r2/status", None);
    assert_eq!(own_status.len(), 2, "r2's agent and r2's second session both answer on r2's key: {own_status:?}");
    let r1_status = replies(alice.session(), "legi/r1/status", None);
    assert_eq!(r1_status.len(), 1, "only r1 answers on r1's status: {r1_status:?}");
    assert_eq!(asked_bob.load(Ordering::SeqCst), 0, "an operator's queryable was asked");

    // Alice's own E-Stop key works (r2 stops, and says so on the key asked).
    let stopped = replies(
        alice.session(),
        &estop_key("r2", "alice"),
        Some(serde_json::to_vec(&CommandRequest::new("r2", "alice", Command::Estop)).expect("request")),
    );
    assert_eq!(stopped, [estop_key("r2", "alice")], "alice's E-Stop of r2");

    // Robots do not query: the rogue's status query goes nowhere, alice's same query is answered.
    assert!(replies(&rogue, "legi/r1/status", None).is_empty(), "a robot queried another");
    // Nor command: r2's certificate gets no answer on any command key of r1 (alice's, above, did).
    // (Its own queryable on those keys would answer its own session, without the router.)
    drop(rogue_cmd);
    let as_robot = serde_json::to_vec(&CommandRequest::new("r1", "r2", Command::Abort)).expect("request");
    assert!(replies(&rogue, &command_key("r1", "r2"), Some(as_robot.clone())).is_empty(), "r2 commanded r1");
    assert!(replies(&rogue, &estop_key("r1", "alice"), Some(as_robot)).is_empty(), "r2 reached r1's E-Stop key");

    // Liveliness: r2 declares under its own prefix only.
    let tokens = wait_for("r2's probe token", LONG, || {
        let rx = alice.session().liveliness().get("legi/**").timeout(Duration::from_secs(2)).wait().ok()?;
        let mut keys = Vec::new();
        while let Ok(r) = rx.recv() {
            if let Ok(s) = r.result() {
                keys.push(s.key_expr().to_string());
            }
        }
        keys.contains(&"legi/r2/probe".to_string()).then_some(keys)
    });
    assert!(!tokens.contains(&"legi/r9/alive".to_string()), "r2 declared another robot's liveliness: {tokens:?}");

    // Presence: bob cannot declare alice's token (whose going would end her lease), only his
    // own; alice's own token going ends her lease at once (its TTL is 5 s).
    alice.command("r1", Command::LeaseTake { force: false }).expect("alice's lease again");
    let taken = Instant::now();
    let presence_tokens = || {
        let rx = alice.session().liveliness().get(presence_key("r1", "*")).timeout(Duration::from_secs(2)).wait();
        let mut keys = Vec::new();
        while let Ok(r) = rx.as_ref().expect("liveliness query").recv() {
            if let Ok(s) = r.result() {
                keys.push(s.key_expr().to_string());
            }
        }
        keys
    };
    let forged = bob_session.liveliness().declare_token(presence_key("r1", "alice")).wait().expect("token");
    let _bobs = bob_session.liveliness().declare_token(presence_key("r1", "bob")).wait().expect("token");
    let seen = wait_for("bob's own presence token", LONG, || {
        let keys = presence_tokens();
        keys.contains(&presence_key("r1", "bob")).then_some(keys)
    });
    assert!(!seen.contains(&presence_key("r1", "alice")), "bob declared alice's presence: {seen:?}");
    drop(forged);
    std::thread::sleep(Duration::from_millis(500));
    let holder = |c: &FleetClient| c.status("r1").ok().and_then(|s| s.lease).map(|l| l.holder);
    assert_eq!(holder(&alice).as_deref(), Some("alice"), "bob's forged token ended alice's lease");
    let present = certs.open(alice_leaf, port).expect("alice's second session");
    let token = present.liveliness().declare_token(presence_key("r1", "alice")).wait().expect("token");
    wait_for("alice's presence token", LONG, || presence_tokens().contains(&presence_key("r1", "alice")).then_some(()));
    let gone = Instant::now();
    drop(token);
    drop(present);
    wait_for("alice's lease lapsed with her token", Duration::from_secs(3), || holder(&alice).is_none().then_some(()));
    // Well before the TTL (5 s from the take above): the token's going ended it.
    eprintln!(
        "alice's lease lapsed {:?} after her token went, {:?} after she took it",
        gone.elapsed(),
        taken.elapsed()
    );
    assert!(gone.elapsed() < Duration::from_secs(1), "lapsed {:?} after the token went", gone.elapsed());
    assert!(taken.elapsed() < Duration::from_secs(5), "the TTL ran out first ({:?})", taken.elapsed());

    // Puts: r2 publishes as itself (control) but not as r1; operators publish nothing.
    let (_sub, seen) = collect(bob_session, "legi/**");
    let alice_session = alice.session();
    put_for_a_while(&rogue, "legi/r2/events", "r2-as-itself");
    put_for_a_while(&rogue, "legi/r1/status", "r2-as-r1");
    put_for_a_while(&rogue, "legi/r1/events", "r2-events-as-r1");
    put_for_a_while(alice_session, "legi/r1/status", "alice-as-r1");
    put_for_a_while(alice_session, "legi/alice/status", "alice-anywhere");
    assert!(has(&seen, "r2-as-itself"), "the control put did not arrive: {:?}", seen.lock().unwrap().len());
    assert!(!has(&seen, "r2-as-r1") && !has(&seen, "r2-events-as-r1"), "r2 published as r1");
    assert!(!has(&seen, "alice-as-r1") && !has(&seen, "alice-anywhere"), "an operator published");
    let real_r1 = seen.lock().unwrap().iter().filter(|(k, _)| k == "legi/r1/status").count();
    assert!(real_r1 > 0, "r1's own status reaches bob's subscriber on the same path");

    let mut procs = vec![r1, r2];
    terminate_all(&mut procs, Duration::from_secs(10));
    drop(router);
}

/// Two routers, each with the generated access control: r1 on one, alice on the other. The
/// routers authenticate each other as router-<name>; alice still commands r1 only on her key.
#[test]
fn a_fleet_spans_two_routers() {
    let _cpu = cpu_shared();
    let certs = Certs::new("two-routers");
    let (a, b) = (free_port(), free_port());
    let acl = ["acl", "--robots", "r1", "--operators", "alice,bob", "--routers", "hub,edge"];
    let _hub = certs.router_of(&certs.router, a, None, &acl);
    let edge_leaf = certs.pki.leaf("router-edge", false);
    let alice_leaf = certs.pki.leaf("op-alice", false);
    let bob_leaf = certs.pki.leaf("op-bob", false);
    let _up = wait_router(&certs, &alice_leaf, a);
    let edge = certs.router_of(&edge_leaf, b, Some(a), &acl);
    let r1_leaf = certs.pki.leaf("robot-r1", false);
    let r1 = agent_with("r1", &[vec!["--connect".into(), tls_endpoint(a)], certs.flags(&r1_leaf)].concat(), &[]);
    let mut alice =
        wait_for("alice on the edge router", LONG, || FleetClient::open(&certs.options(&alice_leaf, b), None).ok());
    alice.discovery = LONG;
    wait_for("r1 seen across both routers", LONG, || {
        alice.robots().ok().filter(|l| l.iter().any(|p| p.robot_id == "r1" && p.status.is_some()))
    })
    .len();
    let abort = |op: &str| serde_json::to_vec(&CommandRequest::new("r1", op, Command::Abort)).expect("request");
    let acked = replies(alice.session(), &command_key("r1", "alice"), Some(abort("alice")));
    assert_eq!(
        acked,
        [command_key("r1", "alice")],
        "alice's abort through two routers\nedge: {}\nr1: {}",
        edge.log(),
        r1.log()
    );
    let bob = certs.open(&bob_leaf, b).expect("bob on the edge router");
    std::thread::sleep(Duration::from_millis(500));
    assert!(replies(&bob, &command_key("r1", "alice"), Some(abort("alice"))).is_empty(), "bob used alice's key");
    let mut procs = vec![r1];
    terminate_all(&mut procs, Duration::from_secs(10));
}
