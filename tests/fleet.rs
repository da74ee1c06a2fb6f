//! A fleet as separate processes: an embedded Zenoh router (`agent router`), three simulated
//! agents (`agent run`) and the operator CLI, all on 127.0.0.1 with ports picked per test.
//! Covers: robots listed, supervised approval with its lease, lease conflict, autonomous run,
//! abort mid-motion reaching only the named robot, E-Stop of the fleet, bad commands, and a
//! killed robot's presence disappearing.

// Test code: a failed unwrap is the test failing.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use legi_fleet_tests::*;
use std::time::Duration;

/// The secure setup (mutual TLS, generated access control), in this binary to save a link.
#[path = "secure.rs"]
mod secure;

const LONG: Duration = Duration::from_secs(40);

fn events_of(lines: &str, robot: &str) -> Vec<serde_json::Value> {
    lines
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|v| v["robot"] == robot && v["topic"] == "events")
        .map(|v| v["message"].clone())
        .collect()
}

#[test]
fn a_fleet_of_three_is_watched_and_commanded_through_a_router() {
    let _cpu = cpu_shared();
    let port = free_port();
    let mut router = router(port);
    let mut r1 = agent("r1", port, &["--mode", "supervised"]);
    let mut r2 = agent("r2", port, &["--mode", "autonomous"]);
    let r3 = agent("r3", port, &["--mode", "supervised", "--scenario", "object3_carpet"]);

    // Everyone is seen, with state and mode.
    let listed = wait_for("three robots listed", LONG, || {
        let l = robots(port);
        (l.len() == 3 && l.iter().all(|(_, s)| s.is_object())).then_some(l)
    });
    let ids: Vec<&str> = listed.iter().map(|(id, _)| id.as_str()).collect();
    assert_eq!(ids, ["r1", "r2", "r3"], "robots: {listed:?}\nrouter: {}\nr1: {}", router.log(), r1.log());
    // Without mutual TLS both say at start that anyone on the network may command the robots.
    assert!(r1.log().contains("UNSECURED") && router.log().contains("UNSECURED"), "{}", r1.log());
    let modes: Vec<&str> = listed.iter().map(|(_, s)| s["mode"].as_str().unwrap_or("")).collect();
    assert_eq!(modes, ["supervised", "autonomous", "supervised"]);

    // A watcher on every robot, in the background, for the audit trail.
    let mut watch = Proc::spawn_keeping_stdout("watch", {
        let mut c = cli_command(port, "watcher", &["--json", "watch", "--topics", "events,plans", "--duration", "120"]);
        c.stdout(std::process::Stdio::piped());
        c
    });
    let watch_out = watch.child.stdout.take().expect("watch stdout");
    let watch_lines = std::sync::Arc::new(std::sync::Mutex::new(String::new()));
    {
        let keep = std::sync::Arc::clone(&watch_lines);
        std::thread::spawn(move || {
            use std::io::BufRead;
            for line in std::io::BufReader::new(watch_out).lines().map_while(Result::ok) {
                if let Ok(mut k) = keep.lock() {
                    k.push_str(&line);
                    k.push('\n');
                }
            }
        });
    }

    // --- autonomous: r2 pushes on its own; abort it mid-motion.
    // The push lasts seconds; if it ends between the status read and the abort, wait for the
    // next one (an autonomous robot tries again).
    let mut aborted = false;
    for _ in 0..3 {
        wait_for("r2 executing", LONG, || (state_of(port, "r2").as_deref() == Some("executing")).then_some(()));
        let abort = cli(port, "bob", &["abort", "r2"]);
        assert_eq!(abort.code, 0, "abort: {} {}", abort.stdout, abort.stderr);
        if abort.stdout.contains("returning_to_stance") {
            aborted = true;
            break;
        }
    }
    assert!(aborted, "never caught r2 mid-push");

    // --- supervised: r1 waits; approval needs the lease.
    wait_for("r1 awaiting approval", LONG, || {
        (state_of(port, "r1").as_deref() == Some("awaiting_approval")).then_some(())
    });
    let no_lease = cli(port, "alice", &["approve", "r1", "--yes"]);
    assert_eq!(no_lease.code, 1, "approve without the lease: {}", no_lease.stderr);
    assert!(no_lease.stderr.contains("lease take"), "the error says what to do: {}", no_lease.stderr);

    let mut hold = Proc::spawn("alice's lease", cli_command(port, "alice", &["lease", "take", "r1", "--hold"]));
    wait_for("alice holds r1's lease", LONG, || {
        let l = robots(port);
        let s = l.iter().find(|(id, _)| id == "r1")?.1.clone();
        (s["lease"]["holder"] == "alice").then_some(())
    });
    let conflict = cli(port, "bob", &["lease", "take", "r1"]);
    assert_eq!(conflict.code, 1);
    assert!(conflict.stderr.contains("held by alice") && conflict.stderr.contains("--force"), "{}", conflict.stderr);
    let bob_approves = cli(port, "bob", &["--json", "approve", "r1", "--yes"]);
    assert_eq!(bob_approves.code, 1);
    assert_eq!(bob_approves.json()["code"], "lease_held_by");

    let shown = cli(port, "alice", &["approve", "r1", "--yes"]);
    assert_eq!(shown.code, 0, "approve: {} {}", shown.stdout, shown.stderr);
    assert!(shown.stdout.contains("predicted peak effort") && shown.stdout.contains("executing"), "{}", shown.stdout);
    wait_for("r1 pushed and back at stance", LONG, || {
        let ev = events_of(&watch_lines.lock().ok()?.clone(), "r1");
        let done = ev.iter().any(|e| e["kind"]["type"] == "motion_ended" && e["kind"]["phase"] == "recovery");
        done.then_some(())
    });
    let r1_events = events_of(&watch_lines.lock().unwrap().clone(), "r1");
    let push = r1_events.iter().find(|e| e["kind"]["type"] == "motion_ended" && e["kind"]["phase"] == "push").unwrap();
    assert_eq!(push["kind"]["outcome"], "completed", "{push}");

    // The abort reached r2 only.
    let lines = watch_lines.lock().unwrap().clone();
    let aborts = |robot: &str| {
        events_of(&lines, robot)
            .iter()
            .filter(|e| e["kind"]["type"] == "command" && e["kind"]["command"]["type"] == "abort")
            .count()
    };
    assert_eq!((aborts("r1"), aborts("r3")), (0, 0), "an abort of r2 reached another robot");
    assert!(aborts("r2") >= 1);
    let r2_events = events_of(&lines, "r2");
    assert!(
        r2_events.iter().any(|e| e["kind"]["type"] == "motion_ended" && e["kind"]["outcome"] == "stopped"),
        "r2: {r2_events:?}"
    );

    // --- bad commands: each a clear error and a meaningful exit code.
    let unknown = cli(port, "bob", &["mode", "r9", "auto"]);
    assert_eq!(unknown.code, 3, "{}", unknown.stderr);
    assert!(
        unknown.stderr.contains("r9") && unknown.stderr.contains("r1"),
        "names the robot and who is alive: {}",
        unknown.stderr
    );
    let stale = cli(port, "alice", &["--json", "approve", "r1", "r1-p999", "--yes"]);
    assert_ne!(stale.code, 0);
    let not_stopped = cli(port, "bob", &["--json", "estop", "--release", "r3"]);
    assert_eq!(not_stopped.code, 1, "{}", not_stopped.stdout);
    let bad_id = cli(port, "bob", &["abort", "r/1"]);
    assert_eq!(bad_id.code, 2, "{}", bad_id.stderr);
    // Raw payloads a CLI would never send, straight on the wire.
    let client = {
        let mut c =
            legi_link::FleetClient::open(&legi_link::ZenohOptions::loopback(None, &[port]), Some("raw")).unwrap();
        c.discovery = Duration::from_secs(5);
        c
    };
    for (payload, code) in [
        (b"{not json".to_vec(), "malformed_request"),
        (
            br#"{"schema_version":99,"robot_id":"r3","operator":"x","command":{"type":"abort"}}"#.to_vec(),
            "unsupported_schema_version",
        ),
        (br#"{"schema_version":2,"robot_id":"r1","operator":"x","command":{"type":"abort"}}"#.to_vec(), "wrong_robot"),
    ] {
        let reply = client.command_raw("r3", payload).unwrap();
        match reply.result {
            legi_protocol::ReplyResult::Error { error, .. } => assert_eq!(error.code(), code),
            other => panic!("expected {code}, got {other:?}"),
        }
    }
    assert_eq!(state_of(port, "r3").as_deref().map(|s| s != "stopped"), Some(true), "bad input changed nothing");

    // --- E-Stop everyone; release needs the lease where one is held.
    let stop = cli(port, "carol", &["--json", "estop"]);
    assert_eq!(stop.code, 0, "{} {}", stop.stdout, stop.stderr);
    for id in ["r1", "r2", "r3"] {
        wait_for(&format!("{id} stopped"), LONG, || (state_of(port, id).as_deref() == Some("stopped")).then_some(()));
    }
    let carol_release = cli(port, "carol", &["estop", "--release", "r1"]);
    assert_eq!(carol_release.code, 1, "r1's lease is alice's: {}", carol_release.stderr);
    assert_eq!(cli(port, "alice", &["estop", "--release", "r1"]).code, 0);
    assert_eq!(cli(port, "carol", &["estop", "--release", "r2", "r3"]).code, 0);

    // --- a robot killed: its presence goes.
    r3.signal(rustix::process::Signal::KILL);
    wait_for("r3 gone from the robot list", LONG, || {
        let l = robots(port);
        (l.len() == 2 && !l.iter().any(|(id, _)| id == "r3")).then_some(())
    });
    let gone = cli(port, "bob", &["abort", "r3"]);
    assert_eq!(gone.code, 3, "{}", gone.stderr);

    // --- shut down cleanly.
    assert!(hold.terminate(Duration::from_secs(10)).is_some_and(|s| s.success()), "lease holder: {}", hold.log());
    for a in [&mut r1, &mut r2] {
        let name = a.name.clone();
        let status = a.terminate(Duration::from_secs(30));
        assert!(status.is_some_and(|s| s.success()), "{name} did not stop cleanly: {}", a.log());
    }
    let _ = watch.terminate(Duration::from_secs(5));
    assert!(router.terminate(Duration::from_secs(10)).is_some_and(|s| s.success()), "router: {}", router.log());
    let lines = watch_lines.lock().unwrap().clone();
    assert!(lines.contains("\"presence\""), "watch reported presence changes");
}

/// Without any router: on one machine peers meet over loopback, one listening, the others
/// connecting to it (Zenoh's gossip tells them about each other).
#[test]
fn peers_on_one_machine_meet_without_a_router() {
    let _cpu = cpu_shared();
    let p1 = free_port();
    let mut a = {
        let mut c = std::process::Command::new(bin("agent"));
        c.args(["run", "--robot-id", "pa", "--listen", &endpoint(p1), "--camera-decimation", "4"]);
        Proc::spawn("agent pa", c)
    };
    let mut b = {
        let mut c = std::process::Command::new(bin("agent"));
        c.args([
            "run",
            "--robot-id",
            "pb",
            "--listen",
            &endpoint(free_port()),
            "--connect",
            &endpoint(p1),
            "--camera-decimation",
            "4",
        ]);
        c.args(["--mode", "autonomous"]);
        Proc::spawn("agent pb", c)
    };
    let listed = wait_for("both peers listed", LONG, || {
        let l = robots(p1);
        (l.len() == 2 && l.iter().all(|(_, s)| s.is_object())).then_some(l)
    });
    assert_eq!(listed.iter().map(|(id, _)| id.as_str()).collect::<Vec<_>>(), ["pa", "pb"]);
    let r = cli(p1, "dee", &["--json", "abort", "--all"]);
    assert_eq!(r.code, 0, "{} {}", r.stdout, r.stderr);
    assert_eq!(r.json().as_array().map(Vec::len), Some(2), "{}", r.stdout);
    for p in [&mut a, &mut b] {
        let name = p.name.clone();
        assert!(p.terminate(Duration::from_secs(30)).is_some_and(|s| s.success()), "{name}: {}", p.log());
    }
}

/// A burst of commands fills the robot's queue: the excess is answered `busy` at once, every
/// request gets exactly one answer, and an E-Stop sent behind the burst takes its own path and
/// is acknowledged within 200 ms, with the robot stopped.
#[test]
fn an_estop_behind_a_burst_of_commands_is_acknowledged_at_once() {
    // Its subject is timing (no tick missed): alone on the CPU.
    let _cpu = cpu_alone();
    use legi_protocol::keys::{command_key, estop_key};
    use legi_protocol::{Command, CommandReply, CommandRequest, ReplyResult};
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::{Arc, Mutex};
    use zenoh::Wait;

    let port = free_port();
    let _router = router(port);
    let r1 = agent("r1", port, &["--mode", "supervised"]);
    wait_for("r1 listed", LONG, || robots(port).iter().any(|(id, s)| id == "r1" && s.is_object()).then_some(()));
    let session = client_session(port);
    // The E-Stop from its own session, as an E-Stop endpoint has: behind the burst on the same
    // link it would wait for the burst's bytes to leave this process first.
    let stopper = client_session(port);
    let request = |c: Command| serde_json::to_vec(&CommandRequest::new("r1", "burst", c)).unwrap();

    // (ticks missed, robot time) from r1's status.
    let overruns = || -> (u64, f64) {
        let listed = robots(port);
        let s = listed.iter().find(|(id, _)| id == "r1").map(|(_, s)| s.clone()).unwrap_or_default();
        let time = s["robot_time"].as_f64().expect("r1's status with robot_time");
        (s["tick_overruns"].as_u64().expect("r1's status with tick_overruns"), time)
    };
    let (overruns_before, time_before) = overruns();
    const BURST: usize = 5000;
    let (answered, busy) = (Arc::new(AtomicUsize::new(0)), Arc::new(AtomicUsize::new(0)));
    let heartbeat = request(Command::Heartbeat);
    for _ in 0..BURST {
        let (answered, busy) = (Arc::clone(&answered), Arc::clone(&busy));
        session
            .get(command_key("r1", "burst"))
            .payload(heartbeat.clone())
            .timeout(Duration::from_secs(30))
            .callback(move |reply| {
                answered.fetch_add(1, Ordering::SeqCst);
                if let Err(e) = reply.result() {
                    if String::from_utf8_lossy(&e.payload().to_bytes()).contains("\"busy\"") {
                        busy.fetch_add(1, Ordering::SeqCst);
                    }
                }
            })
            .wait()
            .unwrap();
    }
    let sent = std::time::Instant::now();
    let stop: Arc<Mutex<Option<(Duration, CommandReply)>>> = Arc::default();
    let keep = Arc::clone(&stop);
    stopper
        .get(estop_key("r1", "burst"))
        .payload(request(Command::Estop))
        .timeout(Duration::from_secs(5))
        .callback(move |reply| {
            let bytes = match reply.result() {
                Ok(s) => s.payload().to_bytes().into_owned(),
                Err(e) => e.payload().to_bytes().into_owned(),
            };
            if let Ok(r) = serde_json::from_slice::<CommandReply>(&bytes) {
                *keep.lock().unwrap() = Some((sent.elapsed(), r));
            }
        })
        .wait()
        .unwrap();
    let (latency, reply) = wait_for("the E-Stop's acknowledgement", LONG, || stop.lock().unwrap().clone());
    assert!(
        matches!(reply.result, ReplyResult::Ack { state: legi_protocol::State::Stopped, .. }),
        "{reply:?}\n{}",
        r1.log()
    );
    assert!(latency < Duration::from_millis(200), "E-Stop acknowledged after {latency:?} behind {BURST} commands");
    let t0 = std::time::Instant::now();
    while answered.load(Ordering::SeqCst) < BURST && t0.elapsed() < LONG {
        std::thread::sleep(Duration::from_millis(500));
    }
    std::thread::sleep(Duration::from_millis(500));
    assert_eq!(
        answered.load(Ordering::SeqCst),
        BURST,
        "exactly one answer per request ({} busy)\n{}",
        busy.load(Ordering::SeqCst),
        r1.log()
    );
    let busy = busy.load(Ordering::SeqCst);
    assert!(busy > 0 && busy < BURST, "{busy} of {BURST} answered busy: the queue took some and refused the rest");
    // The control loop kept its ticks through it all (the status is published every 0.5 s).
    std::thread::sleep(Duration::from_millis(600));
    let (overruns_after, time_after) = overruns();
    // The simulated robot's 10 ms ticks while the burst came in and was answered.
    let ticks = ((time_after - time_before) / 0.01).round() as u64;
    let missed = overruns_after - overruns_before;
    eprintln!("E-Stop acknowledged in {latency:?} behind {BURST} commands ({busy} answered busy; {missed} of {ticks} ticks missed during it, {overruns_before} before)");
    // A loop that served the burst in its ticks would miss most of them. On a shared 2-vCPU
    // VM a tick now and then runs late whatever the load (0-2 of 144-213 in 2026-12-21's runs;
    // raising the loop's thread to nice -10 did not change that): 2 % of the ticks is the bound.
    assert!(ticks > 50, "the window spans {ticks} ticks");
    assert!(missed * 50 <= ticks, "{missed} of {ticks} ticks missed during the burst");
    session.close().wait().unwrap();
    stopper.close().wait().unwrap();
}

/// Events of `robot` as they arrive, with their arrival instants.
type Arrivals = std::sync::Arc<std::sync::Mutex<Vec<(std::time::Instant, serde_json::Value)>>>;

/// A client of the router at `port`: a peer would also link to the agents directly a moment
/// after opening, and queries in flight while the routes change are lost (seen: 700 of 5000).
fn client_session(port: u16) -> zenoh::Session {
    client_session_taking(port, None)
}

/// As [`client_session`], taking messages of at most `max_message_bytes` (default a robot's).
fn client_session_taking(port: u16, max_message_bytes: Option<u64>) -> zenoh::Session {
    use zenoh::Wait;
    let options = legi_link::ZenohOptions { max_message_bytes, ..legi_link::ZenohOptions::loopback(None, &[port]) };
    let mut config = options.to_config(legi_link::Role::Peer).unwrap();
    config.insert_json5("mode", "\"client\"").unwrap();
    config.insert_json5("listen/endpoints", "[]").unwrap();
    zenoh::open(config).wait().unwrap()
}

fn watch_events(session: &zenoh::Session, robot: &str) -> (zenoh::pubsub::Subscriber<()>, Arrivals) {
    use zenoh::Wait;
    let got: Arrivals = Arrivals::default();
    let keep = std::sync::Arc::clone(&got);
    let sub = session
        .declare_subscriber(legi_protocol::keys::Topic::Events.key(robot))
        .callback(move |s| {
            if let Ok(v) = serde_json::from_slice::<serde_json::Value>(&s.payload().to_bytes()) {
                keep.lock().unwrap().push((std::time::Instant::now(), v));
            }
        })
        .wait()
        .unwrap();
    (sub, got)
}

/// The first transition to `to` whose reason contains `why`, with when it arrived.
fn transition(got: &Arrivals, to: &str, why: &str) -> Option<(std::time::Instant, String)> {
    got.lock().unwrap().iter().find_map(|(at, e)| {
        let t = &e["kind"]["transition"];
        let reason = t["reason"].as_str().unwrap_or("");
        (e["kind"]["type"] == "transition" && t["to"] == to && reason.contains(why)).then(|| (*at, reason.to_string()))
    })
}

/// How an E-Stop keeper falls silent.
enum Silence {
    /// SIGSTOP (and SIGCONT to speak again).
    Frozen,
    /// A proxy between it and the router drops every byte (and forwards them again).
    Network,
}

/// An E-Stop keeper holding r1 as a client of the router (through a proxy for
/// [`Silence::Network`]), a push approved and under way; the keeper then falls silent. The
/// robot settles within the keeper's timeout and a tick, cuts its motors past the cut timeout,
/// stays stopped when the keeper speaks again, and moves only when released.
fn keeper_falls_silent_mid_push(how: Silence) {
    let port = free_port();
    let _router = router(port);
    let r1 = agent("r1", port, &["--mode", "supervised"]);
    wait_for("r1 listed", LONG, || robots(port).iter().any(|(id, s)| id == "r1" && s.is_object()).then_some(()));
    let session = client_session(port);
    let (_sub, events) = watch_events(&session, "r1");
    let proxy = matches!(how, Silence::Network).then(|| Blackhole::start(port));
    let via = proxy.as_ref().map_or(port, |p| p.port);
    let keep = ["estop", "keep", "r1", "--endpoint", "k1", "--timeout-ms", "500", "--cut-timeout-ms", "1500"];
    let mut c = cli_command(via, "alice", &[]);
    c.arg("--zenoh-config").arg(client_only_config()).args(keep).args(["--period-ms", "100"]);
    let keeper = Proc::spawn("keeper", c);
    wait_for("the keeper registered", LONG, || {
        events.lock().unwrap().iter().any(|(_, e)| e["kind"]["command"]["type"] == "estop_register").then_some(())
    });
    // Alice holds the lease (her keeper's check-ins keep it alive) and approves the push.
    wait_for("a plan to approve", LONG, || {
        (state_of(port, "r1").as_deref() == Some("awaiting_approval")).then_some(())
    });
    assert_eq!(cli(port, "alice", &["lease", "take", "r1"]).code, 0);
    let approve = cli(port, "alice", &["approve", "r1", "--yes"]);
    assert_eq!(approve.code, 0, "{} {}\n{}", approve.stdout, approve.stderr, r1.log());
    wait_for("the push under way", LONG, || transition(&events, "executing", "").map(|_| ()));
    std::thread::sleep(Duration::from_millis(300));

    let frozen = std::time::Instant::now();
    match &proxy {
        Some(p) => p.set_dropping(true),
        None => keeper.signal(rustix::process::Signal::STOP),
    }
    let (settled_at, why) = wait_for("the robot settling", LONG, || transition(&events, "aborting", "silent"));
    let latency = settled_at.duration_since(frozen);
    // Its last check-in came before the silence: the robot settles at most 0.5 s after it, at
    // a tick's edge (10 ms); the margin is the event's trip here.
    assert!(latency < Duration::from_millis(500 + 10 + 150), "settled {latency:?} after the silence: {why}");
    // Stopped: at stance if the leg got there before the cut timeout, else by the cut.
    wait_for("stopped", LONG, || transition(&events, "stopped", "").map(|_| ()));
    let (cut_at, cut) = wait_for("the motors cut", LONG, || {
        events.lock().unwrap().iter().find_map(|(at, e)| {
            let text = e["text"].as_str().unwrap_or("");
            (text.contains("motors off")).then(|| (*at, text.to_string()))
        })
    });
    assert!(cut_at.duration_since(frozen) < Duration::from_millis(1500 + 10 + 150), "{cut}");
    eprintln!("keeper silent: settled after {latency:?}, motors cut after {:?}", cut_at.duration_since(frozen));

    // The keeper speaks again and checks in: the robot stays stopped until released.
    match &proxy {
        Some(p) => p.set_dropping(false),
        None => keeper.signal(rustix::process::Signal::CONT),
    }
    std::thread::sleep(Duration::from_millis(1000));
    assert_eq!(state_of(port, "r1").as_deref(), Some("stopped"), "{}", r1.log());
    let bob = cli(port, "bob", &["--json", "estop", "--release", "r1"]);
    assert_ne!(bob.code, 0, "bob holds no endpoint (nor the lease): {}", bob.stdout);
    let release = cli(port, "alice", &["--json", "estop", "--release", "r1"]);
    assert_eq!(release.code, 0, "{} {}\n{}", release.stdout, release.stderr, keeper.log());
    wait_for("moving on after the release", LONG, || {
        matches!(
            state_of(port, "r1").as_deref(),
            Some("idle" | "returning_to_stance" | "awaiting_approval" | "sensing")
        )
        .then_some(())
    });
}

#[test]
fn a_frozen_estop_keeper_settles_the_robot_and_only_a_release_resumes_it() {
    let _cpu = cpu_shared();
    keeper_falls_silent_mid_push(Silence::Frozen);
}

#[test]
fn an_estop_keeper_behind_a_silent_network_settles_the_robot_the_same_way() {
    let _cpu = cpu_shared();
    keeper_falls_silent_mid_push(Silence::Network);
}

/// One keeper for three robots, two of them frozen (SIGSTOP: each check-in with them times out
/// after a period): the third's check-ins still come every period, so it never settles.
/// (Checking in with the robots in turn, the two timeouts spaced its check-ins 0.6 s apart,
/// past its 0.5 s timeout.)
#[test]
fn a_keeper_keeps_a_robot_fresh_while_others_of_its_robots_are_frozen() {
    let _cpu = cpu_shared();
    let port = free_port();
    let _router = router(port);
    let ids = ["r1", "r2", "r3"];
    let agents: Vec<Proc> = ids.iter().map(|id| agent(id, port, &["--mode", "supervised"])).collect();
    wait_for("all listed", LONG, || {
        let listed = robots(port);
        ids.iter().all(|r| listed.iter().any(|(id, s)| id == r && s.is_object())).then_some(())
    });
    let session = client_session(port);
    let (_sub, events) = watch_events(&session, "r1");
    let mut c = cli_command(port, "alice", &[]);
    c.arg("--zenoh-config").arg(client_only_config()).args(["estop", "keep"]).args(ids);
    c.args(["--endpoint", "k", "--timeout-ms", "500", "--cut-timeout-ms", "1500", "--period-ms", "300"]);
    let keeper = Proc::spawn("keeper", c);
    wait_for("the keeper registered with r1", LONG, || {
        events.lock().unwrap().iter().any(|(_, e)| e["kind"]["command"]["type"] == "estop_register").then_some(())
    });
    std::thread::sleep(Duration::from_millis(500));
    for a in &agents[1..] {
        a.signal(rustix::process::Signal::STOP);
    }
    std::thread::sleep(Duration::from_secs(3));
    let settled = transition(&events, "aborting", "silent").or_else(|| transition(&events, "stopped", "silent"));
    for a in &agents[1..] {
        a.signal(rustix::process::Signal::CONT);
    }
    assert!(settled.is_none(), "r1 settled while only r2 and r3 were frozen: {settled:?}\n{}", keeper.log());
    assert_ne!(state_of(port, "r1").as_deref(), Some("stopped"), "{}", agents[0].log());
    let mut procs = agents;
    terminate_all(&mut procs, Duration::from_secs(10));
}

/// How the lease holder goes in [`lease_holder_lost_mid_push`].
#[derive(Clone, Copy, PartialEq, Debug)]
enum HolderLoss {
    /// SIGKILL: its session closes and its presence token goes with it.
    Killed,
    /// SIGSTOP: its session stays open (and its token with it) but no heartbeat comes.
    Frozen,
}

/// The operator holding the lease (`lease take --hold`, TTL 2 s, shorter than the push) goes
/// mid supervised push; the leg retreats to stance, timed by its joints. Returns (lapse, back
/// at stance) after the loss, and the abort's reason.
fn lease_holder_lost_mid_push(how: HolderLoss) -> (Duration, Duration, String) {
    let port = free_port();
    let _router = router(port);
    let config = std::env::temp_dir().join(format!("legi-fleet-ttl-{how:?}-{}.toml", std::process::id()));
    std::fs::write(&config, "[supervisor]\nlease_ttl_s = 2.0\n").unwrap();
    let config_arg = config.to_string_lossy().into_owned();
    let r1 = agent("r1", port, &["--mode", "supervised", "--config", &config_arg]);
    wait_for("r1 listed", LONG, || robots(port).iter().any(|(id, s)| id == "r1" && s.is_object()).then_some(()));
    let session = client_session(port);
    let (_sub, events) = watch_events(&session, "r1");
    wait_for("a plan to approve", LONG, || {
        (state_of(port, "r1").as_deref() == Some("awaiting_approval")).then_some(())
    });
    let mut holder = Proc::spawn("holder", cli_command(port, "alice", &["lease", "take", "r1", "--hold"]));
    wait_for("alice holds the lease", LONG, || {
        robots(port).iter().any(|(id, s)| id == "r1" && s["lease"]["holder"] == "alice").then_some(())
    });
    let approve = cli(port, "alice", &["approve", "r1", "--yes"]);
    assert_eq!(approve.code, 0, "{} {}\n{}", approve.stdout, approve.stderr, r1.log());
    wait_for("the push under way", LONG, || transition(&events, "executing", "").map(|_| ()));
    std::thread::sleep(Duration::from_millis(300));
    let lost_holder = std::time::Instant::now();
    match how {
        HolderLoss::Killed => {
            holder.signal(rustix::process::Signal::KILL);
            let _ = holder.child.wait();
        }
        HolderLoss::Frozen => holder.signal(rustix::process::Signal::STOP),
    }
    let transitions = || -> Vec<String> {
        let got = events.lock().unwrap();
        got.iter().filter_map(|(_, e)| e["kind"]["transition"]["reason"].as_str().map(str::to_owned)).collect()
    };
    let lost = (0..100).find_map(|_| {
        std::thread::sleep(Duration::from_millis(20));
        transition(&events, "aborting", "lease holder alice")
    });
    let (lost_at, why) = lost.unwrap_or_else(|| panic!("the lease never lapsed: {:?}", transitions()));
    let (back_at, _) = wait_for("the leg back at stance", LONG, || transition(&events, "idle", "stance"));
    if how == HolderLoss::Frozen {
        holder.signal(rustix::process::Signal::CONT);
        holder.signal(rustix::process::Signal::KILL);
        let _ = holder.child.wait();
    }
    (lost_at.duration_since(lost_holder), back_at.duration_since(lost_holder), why)
}

/// Killed, the holder's presence token goes at once and so does the lease: the leg is back at
/// stance well within TTL + 0.5 s of the kill, wherever the kill falls in the heartbeat period.
#[test]
fn a_killed_lease_holder_mid_push_brings_the_leg_back_to_stance() {
    let _cpu = cpu_shared();
    let (lost, back, why) = lease_holder_lost_mid_push(HolderLoss::Killed);
    eprintln!("lease holder killed: lease lost after {lost:?}, leg at stance after {back:?} ({why})");
    assert!(why.contains("gone"), "the lapse did not come from the presence token: {why}");
    assert!(lost <= Duration::from_millis(500), "the lease outlived its holder by {lost:?}");
    // The retreat is timed by the joints (retreat_to_stance): 0.5-0.8 s from where the first
    // half of a push goes (return_to_stance took 1.5 s).
    let retreat = back.saturating_sub(lost);
    assert!(retreat <= Duration::from_millis(800 + 150), "the leg took {retreat:?} from the lapse back to stance");
    assert!(back <= Duration::from_millis(2000 + 500), "TTL + 0.5 s: {back:?}");
}

/// Frozen (SIGSTOP), the holder's session and token stay: its lease lapses at its TTL after the
/// last heartbeat (sent every second), and the leg goes back.
#[test]
fn a_frozen_lease_holder_loses_the_lease_at_its_ttl() {
    let _cpu = cpu_shared();
    let (lost, back, why) = lease_holder_lost_mid_push(HolderLoss::Frozen);
    eprintln!("lease holder frozen: lease lost after {lost:?}, leg at stance after {back:?} ({why})");
    assert!(why.contains("lost"), "{why}");
    assert!(lost >= Duration::from_millis(1000 - 150) && lost <= Duration::from_millis(2000 + 150), "{lost:?}");
    let retreat = back.saturating_sub(lost);
    assert!(retreat <= Duration::from_millis(800 + 150), "the leg took {retreat:?} from the lapse back to stance");
}

/// At Table 1's far placement the push needs a walk to a stand-off and back: a 23 s plan whose
/// message (4.4 MB) is larger than a robot's session takes. Routers and operators take plans:
/// the operator sees it and approves it, and the robot walks. (With every session at the
/// robot's 4 MiB the plan query's reply vanished and `approve` said the robot did not answer.)
#[test]
fn a_long_stepped_plan_reaches_the_operator_and_is_approved() {
    let _cpu = cpu_shared();
    use zenoh::Wait;
    let port = free_port();
    let _router = router(port);
    let far = workspace_root().join("agent/scenarios/object2_carpet_far.toml");
    let r1 = agent("r1", port, &["--mode", "supervised", "--scenario", &far.to_string_lossy()]);
    wait_for("a plan to approve", LONG, || {
        (state_of(port, "r1").as_deref() == Some("awaiting_approval")).then_some(())
    });
    let _hold = Proc::spawn("alice's lease", cli_command(port, "alice", &["lease", "take", "r1", "--hold"]));
    wait_for("alice holds r1's lease", LONG, || {
        robots(port).iter().any(|(id, s)| id == "r1" && s["lease"]["holder"] == "alice").then_some(())
    });
    // A session taking what an operator's does (as FleetClient opens it) asks for the plan
    // itself, to weigh it.
    let session = client_session_taking(port, Some(legi_link::MAX_PLAN_MESSAGE_BYTES));
    let bytes = wait_for("the plan query's reply", LONG, || {
        let replies = session.get("legi/r1/plan").timeout(Duration::from_secs(5)).wait().ok()?;
        Some(replies.recv().ok()?.into_result().ok()?.payload().len())
    });
    assert!(bytes as u64 > legi_link::MAX_MESSAGE_BYTES, "the plan is {bytes} bytes: not the long plan this is about");
    let approve = cli(port, "alice", &["approve", "r1", "--yes"]);
    assert_eq!(approve.code, 0, "{} {}\n{}", approve.stdout, approve.stderr, r1.log());
    assert!(approve.stdout.contains("executing"), "{}", approve.stdout);
    eprintln!("a {bytes}-byte plan approved");
}

/// The router dies and comes back on the same port: the robots are listed again within 15 s,
/// commands are acknowledged, status sequence numbers continue, and a watcher that missed
/// events while the router was down refills the gap from the robot's history.
#[test]
fn a_restarted_router_finds_the_fleet_again_and_gaps_are_refilled() {
    let _cpu = cpu_shared();
    let port = free_port();
    let mut router_proc = router(port);
    let r1 = agent("r1", port, &["--mode", "supervised"]);
    let status_seq = || robots(port).into_iter().find(|(id, _)| id == "r1").and_then(|(_, s)| s["seq"].as_u64());
    wait_for("a plan to approve", LONG, || {
        (state_of(port, "r1").as_deref() == Some("awaiting_approval")).then_some(())
    });
    let seq_before = status_seq().expect("r1's status");
    let mut watcher = Proc::spawn_keeping_stdout("watch", {
        // A client of the router only: as a peer it would also link to r1 directly and miss nothing.
        let mut c = cli_command(port, "watcher", &[]);
        c.arg("--zenoh-config").arg(client_only_config());
        c.args(["--json", "watch", "r1", "--topics", "events", "--duration", "60"]);
        c.stdout(std::process::Stdio::piped());
        c
    });
    let out = watcher.child.stdout.take().expect("watch stdout");
    let lines = std::sync::Arc::new(std::sync::Mutex::new(Vec::<serde_json::Value>::new()));
    {
        let keep = std::sync::Arc::clone(&lines);
        std::thread::spawn(move || {
            use std::io::BufRead;
            for l in std::io::BufReader::new(out).lines().map_while(Result::ok) {
                if let Ok(v) = serde_json::from_str(&l) {
                    keep.lock().unwrap().push(v);
                }
            }
        });
    }
    // An abort makes events (transitions, a new plan) that the watcher sees: it is connected.
    wait_for("the watcher seeing events", LONG, || {
        assert_eq!(cli(port, "alice", &["abort", "r1"]).code, 0);
        std::thread::sleep(Duration::from_millis(500));
        (!lines.lock().unwrap().is_empty()).then_some(())
    });

    // Down: the abort just before makes the robot re-plan while nobody can see it.
    assert_eq!(cli(port, "alice", &["abort", "r1"]).code, 0);
    router_proc.signal(rustix::process::Signal::KILL);
    let _ = router_proc.child.wait();
    std::thread::sleep(Duration::from_secs(2));
    let restarted = std::time::Instant::now();
    let _router2 = router(port);
    wait_for("r1 listed again", Duration::from_secs(15), || {
        robots(port).iter().any(|(id, s)| id == "r1" && s.is_object()).then_some(())
    });
    eprintln!("r1 listed again {:?} after the router restarted", restarted.elapsed());
    let ack = cli(port, "alice", &["--json", "abort", "r1"]);
    assert_eq!(ack.code, 0, "{} {}\n{}", ack.stdout, ack.stderr, r1.log());
    assert!(status_seq().expect("r1's status") > seq_before, "status sequence numbers continue");

    // The watcher (reconnected by Zenoh) saw a gap and refilled it: its events, live and
    // refilled, have every sequence number from its first to its last.
    let seqs = (0..200).find_map(|_| {
        std::thread::sleep(Duration::from_millis(200));
        let got = lines.lock().unwrap();
        let refilled = got.iter().any(|v| v["refilled"] == true);
        let mut seqs: Vec<u64> = got.iter().filter_map(|v| v["message"]["seq"].as_u64()).collect();
        seqs.sort_unstable();
        seqs.dedup();
        let whole = seqs.windows(2).all(|w| w[1] == w[0] + 1);
        (refilled && whole && seqs.len() > 2).then_some(seqs)
    });
    let seqs = seqs.unwrap_or_else(|| {
        let got: Vec<String> =
            lines.lock().unwrap().iter().map(|v| format!("{} {}", v["message"]["seq"], v["refilled"])).collect();
        panic!("no gap refilled: {got:?}\nwatcher: {}", watcher.log())
    });
    eprintln!("watcher holds events {}..={} with no gap", seqs[0], seqs[seqs.len() - 1]);
    drop(watcher);
}
