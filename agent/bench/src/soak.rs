//! `legi-bench soak [--minutes 10] [--robots 5] [--json]`: a fleet left running with faults
//! injected on a timer, as real processes on loopback. A router (`agent router`, killed and
//! restarted every `--fault-every-s` for `--outage-s`), `--robots` simulated agents, one
//! operator (the CLI's client library) and an E-Stop endpoint per robot checking in every
//! 100 ms (timeout 1 s, cut 3 s). Reports:
//! - command round trips p50/p99/max per kind (status query, abort, check-in);
//! - check-in jitter (interval minus period) and spurious timeouts (a robot settling while its
//!   endpoint was reachable: must be zero);
//! - loss-to-stop: from a router's death to each robot settling; reconnect: from its restart to
//!   each endpoint's first counted check-in;
//! - tick overruns (the robots' own counters), event sequence gaps and whether each was
//!   refilled from the robot's history;
//! - RSS, threads and open files of every process over time, with their slope per minute.

use crate::fleet::Latency;
use anyhow::Context;
use legi_fleet_tests::{terminate_all, try_free_port, Proc};
use legi_link::{ClientError, FleetClient, ZenohOptions};
use legi_protocol::keys::Topic;
use legi_protocol::{Command, Event};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait;

#[derive(clap::Args)]
pub struct Args {
    /// How long to run, minutes.
    #[arg(long, default_value_t = 10.0)]
    minutes: f64,
    /// Simulated robots.
    #[arg(long, default_value_t = 5)]
    robots: usize,
    /// The router is killed this often, s.
    #[arg(long, default_value_t = 60.0)]
    fault_every_s: f64,
    /// And restarted after this long, s (longer than the endpoints' 1 s timeout: the robots settle).
    #[arg(long, default_value_t = 2.0)]
    outage_s: f64,
    /// Resources are sampled this often, s.
    #[arg(long, default_value_t = 5.0)]
    sample_every_s: f64,
    /// The `agent` binary. Default: the one beside this executable.
    #[arg(long)]
    agent: Option<PathBuf>,
    #[arg(long)]
    json: bool,
}

const CHECK_IN_PERIOD: Duration = Duration::from_millis(100);
const ENDPOINT_TIMEOUT_S: f64 = 1.0;
const ENDPOINT_CUT_S: f64 = 3.0;

#[derive(Debug, Clone, Serialize)]
pub struct Resources {
    pub process: String,
    pub samples: usize,
    pub rss_kib_first: u64,
    pub rss_kib_last: u64,
    pub rss_kib_per_min: f64,
    /// The same over the second half of the run (past warm-up and the allocator's growth).
    pub rss_kib_per_min_second_half: f64,
    pub threads_last: u64,
    pub threads_per_min: f64,
    pub fds_last: u64,
    pub fds_per_min: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct SoakReport {
    pub minutes: f64,
    pub robots: usize,
    pub faults: usize,
    pub round_trip: BTreeMap<String, Option<Latency>>,
    pub command_errors: BTreeMap<String, u64>,
    pub check_in_jitter: Option<Latency>,
    pub spurious_timeouts: u64,
    /// Each spurious settle: which robot, when, what it said.
    pub spurious: Vec<SpuriousSettle>,
    pub loss_to_stop: Option<Latency>,
    pub reconnect: Option<Latency>,
    pub tick_overruns: BTreeMap<String, u64>,
    pub event_gaps: u64,
    pub event_gaps_refilled: u64,
    pub resources: Vec<Resources>,
}

/// A settle no router death explains.
#[derive(Debug, Clone, Serialize)]
pub struct SpuriousSettle {
    pub robot: String,
    /// Seconds into the run (the robot's wall clock when it published the settle).
    pub at_s: f64,
    /// Seconds since the router last came back (None: before the first death).
    pub after_restart_s: Option<f64>,
    /// The robot's event text (which endpoint, silent for how long).
    pub text: String,
}

/// What the probes record, shared between their threads.
#[derive(Default)]
struct Record {
    round_trip_ms: BTreeMap<String, Vec<f64>>,
    errors: BTreeMap<String, u64>,
    jitter_ms: Vec<f64>,
    /// Per robot: when its endpoint last had a check-in counted.
    last_check_in: BTreeMap<String, Instant>,
    /// Router deaths (wall clock, ns) and restarts (monotonic, and wall clock ns).
    killed: Vec<u64>,
    restarted: Vec<(Instant, u64)>,
    /// (robot, event seq, wall clock ns when the robot published it) of each settle, from the
    /// live events and the ones refilled from history (a settle while the router is down
    /// reaches nobody live).
    settled: Vec<(String, u64, u64, String)>,
    /// (robot, when) of each endpoint's first counted check-in after a restart.
    reconnected: Vec<(String, Instant)>,
    gaps: u64,
    refilled: u64,
}

type Shared = Arc<Mutex<Record>>;

fn rec(shared: &Shared) -> std::sync::MutexGuard<'_, Record> {
    shared.lock().unwrap_or_else(|p| p.into_inner())
}

/// Keeps a settle event (once: live and refilled copies are the same seq).
fn note_settle(shared: &Shared, e: &Event) {
    let is_settle = e.text.contains("silent") && e.text.contains("settling");
    let mut r = rec(shared);
    let seen = r.settled.iter().any(|(id, seq, ..)| *id == e.header.robot_id && *seq == e.header.seq);
    if is_settle && !seen {
        r.settled.push((e.header.robot_id.clone(), e.header.seq, e.header.wall_time_ns, e.text.clone()));
    }
}

fn router_proc(agent: &std::path::Path, port: u16) -> anyhow::Result<Proc> {
    let mut c = std::process::Command::new(agent);
    c.args(["router", "--listen", &format!("tcp/127.0.0.1:{port}")]);
    Proc::try_spawn("router", c).context("cannot start the router")
}

/// Reads VmRSS (KiB), threads and open files of `pid` from /proc.
fn sample(pid: u32) -> Option<(u64, u64, u64)> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let field = |name: &str| {
        status.lines().find(|l| l.starts_with(name)).and_then(|l| l.split_whitespace().nth(1)?.parse::<u64>().ok())
    };
    let fds = std::fs::read_dir(format!("/proc/{pid}/fd")).ok()?.count() as u64;
    Some((field("VmRSS:")?, field("Threads:")?, fds))
}

/// Least-squares slope of `ys` over `ts` (minutes), per minute.
fn slope(ts: &[f64], ys: &[f64]) -> f64 {
    let n = ts.len() as f64;
    if ts.len() < 2 {
        return 0.0;
    }
    let (mt, my) = (ts.iter().sum::<f64>() / n, ys.iter().sum::<f64>() / n);
    let num: f64 = ts.iter().zip(ys).map(|(t, y)| (t - mt) * (y - my)).sum();
    let den: f64 = ts.iter().map(|t| (t - mt).powi(2)).sum();
    if den > 0.0 {
        num / den
    } else {
        0.0
    }
}

/// One robot's E-Stop endpoint: registers, checks in every period, re-registers after its
/// robot forgot it (never, unless the robot restarted) and releases the robot once it is fresh
/// again after a settle.
fn endpoint(client: &FleetClient, robot: &str, shared: &Shared, stop: &AtomicBool) {
    let register = Command::EstopRegister {
        endpoint: format!("soak-{robot}"),
        timeout_s: ENDPOINT_TIMEOUT_S,
        cut_timeout_s: ENDPOINT_CUT_S,
    };
    let mut challenge: Option<u64> = None;
    let mut last_ok: Option<Instant> = None;
    let mut stopped_seen = false;
    let mut restarts_seen = 0;
    let mut next = Instant::now();
    while !stop.load(Ordering::SeqCst) {
        let t = Instant::now();
        let command = match challenge {
            None => register.clone(),
            Some(c) => Command::EstopCheckIn { endpoint: format!("soak-{robot}"), challenge: c },
        };
        let answer = client.command_within(robot, command, CHECK_IN_PERIOD * 5);
        let ms = t.elapsed().as_secs_f64() * 1e3;
        match answer {
            Ok(ack) => {
                let now = Instant::now();
                let mut r = rec(shared);
                r.round_trip_ms.entry("check_in".into()).or_default().push(ms);
                if let Some(prev) = last_ok {
                    let gap = now.duration_since(prev);
                    if gap < CHECK_IN_PERIOD * 3 {
                        r.jitter_ms.push(gap.as_secs_f64() * 1e3 - CHECK_IN_PERIOD.as_secs_f64() * 1e3);
                    }
                }
                // The first counted check-in after each router restart is this endpoint's reconnection.
                if r.restarted.len() > restarts_seen {
                    restarts_seen = r.restarted.len();
                    r.reconnected.push((robot.to_string(), now));
                }
                r.last_check_in.insert(robot.to_string(), now);
                drop(r);
                last_ok = Some(now);
                challenge = ack.challenge.or(challenge);
                if ack.state == legi_protocol::State::Stopped {
                    stopped_seen = true;
                }
            }
            Err(ClientError::Refused { error, .. }) => {
                *rec(shared).errors.entry(format!("check_in: {}", error.code())).or_default() += 1;
                // The robot forgot the endpoint or the challenge moved on: start again.
                challenge = None;
            }
            Err(_) => *rec(shared).errors.entry("check_in: no answer".into()).or_default() += 1,
        }
        if stopped_seen && last_ok.is_some_and(|t| t.elapsed() < CHECK_IN_PERIOD * 2) {
            // Fresh again after a settle: release, as the endpoint that holds it.
            if client.command_within(robot, Command::ReleaseEstop, Duration::from_secs(1)).is_ok() {
                stopped_seen = false;
            }
        }
        next += CHECK_IN_PERIOD;
        match next.checked_duration_since(Instant::now()) {
            Some(w) => std::thread::sleep(w),
            None => next = Instant::now(),
        }
    }
}

/// The operator's traffic: a status query and an abort to each robot in turn, every second.
fn operator(client: &FleetClient, robots: &[String], shared: &Shared, stop: &AtomicBool) {
    while !stop.load(Ordering::SeqCst) {
        for r in robots {
            for (kind, command) in [("status", None), ("abort", Some(Command::Abort))] {
                let t = Instant::now();
                let ok = match command {
                    None => client.status(r).map(|_| ()),
                    Some(c) => client.command_within(r, c, Duration::from_secs(2)).map(|_| ()),
                };
                let ms = t.elapsed().as_secs_f64() * 1e3;
                let mut rr = rec(shared);
                match ok {
                    Ok(()) => rr.round_trip_ms.entry(kind.into()).or_default().push(ms),
                    Err(_) => *rr.errors.entry(format!("{kind}: failed")).or_default() += 1,
                }
            }
        }
        std::thread::sleep(Duration::from_secs(1));
    }
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(args.minutes > 0.0 && args.robots > 0, "--minutes and --robots must be positive");
    anyhow::ensure!(args.outage_s > ENDPOINT_TIMEOUT_S, "--outage-s must pass the endpoints' timeout");
    let agent = crate::fleet::agent_binary(args.agent.as_deref())?;
    let port = try_free_port()?;
    let mut router = router_proc(&agent, port)?;
    let ids: Vec<String> = (0..args.robots).map(|i| format!("soak{i}")).collect();
    let mut agents = Vec::new();
    for id in &ids {
        let mut cmd = std::process::Command::new(&agent);
        cmd.args(["run", "--robot-id", id, "--mode", "supervised", "--connect", &format!("tcp/127.0.0.1:{port}")])
            .args(["--camera-decimation", "4", "--perception-hz", "5"]);
        agents.push(Proc::try_spawn(id, cmd).with_context(|| format!("cannot start {}", agent.display()))?);
    }
    // A client of the router only, so a router's death is a loss of every link.
    let mut options = ZenohOptions::loopback(None, &[port]);
    let file =
        legi_link::write_client_only_config(&std::env::temp_dir(), &format!("legi-soak-{}.json5", std::process::id()))?;
    options.zenoh_config = Some(file);
    // The router process may not listen yet: a client fails at once when it finds none.
    let opened = Instant::now();
    let mut client = loop {
        match FleetClient::open(&options, Some("soak")) {
            Ok(c) => break c,
            Err(e) if opened.elapsed() > Duration::from_secs(20) => return Err(e.into()),
            Err(_) => std::thread::sleep(Duration::from_millis(200)),
        }
    };
    client.discovery = Duration::from_secs(30);
    for id in &ids {
        client.find(id)?;
    }

    let shared: Shared = Arc::default();
    let stop = AtomicBool::new(false);
    // Events of every robot: settles, and sequence gaps refilled from history.
    let last_seq: Arc<Mutex<BTreeMap<String, u64>>> = Arc::default();
    let (gap_tx, gaps) = std::sync::mpsc::channel::<(String, u64, u64)>();
    let sink = Arc::clone(&shared);
    let seqs = Arc::clone(&last_seq);
    let _events = client
        .session()
        .declare_subscriber(Topic::Events.fleet_key())
        .callback(move |s| {
            let Ok(e) = serde_json::from_slice::<Event>(&s.payload().to_bytes()) else { return };
            let robot = e.header.robot_id.clone();
            note_settle(&sink, &e);
            let mut last = seqs.lock().unwrap_or_else(|p| p.into_inner());
            if let Some(prev) = last.insert(robot.clone(), e.header.seq) {
                if e.header.seq > prev + 1 {
                    let _ = gap_tx.send((robot, prev + 1, e.header.seq));
                }
            }
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("subscribe: {e}"))?;

    let started = Instant::now();
    let started_ns = legi_link::wall_time_ns();
    let end = started + Duration::from_secs_f64(args.minutes * 60.0);
    let mut resources: BTreeMap<String, Vec<(f64, u64, u64, u64)>> = BTreeMap::new();
    let mut faults = 0;
    std::thread::scope(|scope| -> anyhow::Result<()> {
        for id in &ids {
            let (client, shared, stop) = (&client, &shared, &stop);
            scope.spawn(move || endpoint(client, id, shared, stop));
        }
        scope.spawn(|| operator(&client, &ids, &shared, &stop));
        let (mut next_fault, mut next_sample) = (started + Duration::from_secs_f64(args.fault_every_s), started);
        while Instant::now() < end {
            while let Ok((robot, from, to)) = gaps.try_recv() {
                let got: Vec<Event> = client
                    .history(&robot, from)
                    .map(|ev| ev.into_iter().filter(|e| e.header.seq < to).collect())
                    .unwrap_or_default();
                for e in &got {
                    note_settle(&shared, e);
                }
                let mut r = rec(&shared);
                r.gaps += 1;
                if got.len() as u64 == to - from {
                    r.refilled += 1;
                }
            }
            if Instant::now() >= next_sample {
                next_sample += Duration::from_secs_f64(args.sample_every_s);
                let minutes = started.elapsed().as_secs_f64() / 60.0;
                for p in agents.iter().chain(std::iter::once(&router)) {
                    if let Some((rss, threads, fds)) = sample(p.child.id()) {
                        resources.entry(p.name.clone()).or_default().push((minutes, rss, threads, fds));
                    }
                }
            }
            if Instant::now() >= next_fault {
                next_fault += Duration::from_secs_f64(args.fault_every_s);
                faults += 1;
                router.signal(rustix::process::Signal::KILL);
                let _ = router.child.wait();
                rec(&shared).killed.push(legi_link::wall_time_ns());
                std::thread::sleep(Duration::from_secs_f64(args.outage_s));
                router = router_proc(&agent, port)?;
                let mut r = rec(&shared);
                r.restarted.push((Instant::now(), legi_link::wall_time_ns()));
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        stop.store(true, Ordering::SeqCst);
        Ok(())
    })?;

    let mut tick_overruns = BTreeMap::new();
    for id in &ids {
        if let Ok(s) = client.status(id) {
            tick_overruns.insert(id.clone(), s.tick_overruns);
        }
    }
    let r = rec(&shared);
    // A settle counts as spurious unless a router death came within the outage and the
    // endpoint's timeout (plus two check-in periods) before it.
    let window_ns = ((args.outage_s + ENDPOINT_TIMEOUT_S) * 1e9) as u64 + 2 * CHECK_IN_PERIOD.as_nanos() as u64;
    let mut loss_to_stop = Vec::new();
    let mut spurious = Vec::new();
    for (robot, _, at, text) in &r.settled {
        match r.killed.iter().rev().find(|k| **k <= *at) {
            Some(k) if at - k <= window_ns => loss_to_stop.push((at - k) as f64 / 1e6),
            _ => spurious.push(SpuriousSettle {
                robot: robot.clone(),
                at_s: at.saturating_sub(started_ns) as f64 / 1e9,
                after_restart_s: r
                    .restarted
                    .iter()
                    .rev()
                    .map(|(_, ns)| *ns)
                    .find(|s| *s <= *at)
                    .map(|s| (at - s) as f64 / 1e9),
                text: text.clone(),
            }),
        }
    }
    let reconnect: Vec<f64> = r
        .reconnected
        .iter()
        .filter_map(|(_, at)| {
            r.restarted
                .iter()
                .rev()
                .map(|(s, _)| *s)
                .find(|s| *s <= *at)
                .map(|s| at.duration_since(s).as_secs_f64() * 1e3)
        })
        .collect();
    let report = SoakReport {
        minutes: args.minutes,
        robots: args.robots,
        faults,
        round_trip: r.round_trip_ms.iter().map(|(k, v)| (k.clone(), Latency::of(v.clone()))).collect(),
        command_errors: r.errors.clone(),
        check_in_jitter: Latency::of(r.jitter_ms.clone()),
        spurious_timeouts: spurious.len() as u64,
        spurious,
        loss_to_stop: Latency::of(loss_to_stop),
        reconnect: Latency::of(reconnect),
        tick_overruns,
        event_gaps: r.gaps,
        event_gaps_refilled: r.refilled,
        resources: resources
            .iter()
            .map(|(name, s)| {
                let ts: Vec<f64> = s.iter().map(|x| x.0).collect();
                let col = |f: fn(&(f64, u64, u64, u64)) -> u64| s.iter().map(|x| f(x) as f64).collect::<Vec<_>>();
                Resources {
                    process: name.clone(),
                    samples: s.len(),
                    rss_kib_first: s.first().map_or(0, |x| x.1),
                    rss_kib_last: s.last().map_or(0, |x| x.1),
                    rss_kib_per_min: slope(&ts, &col(|x| x.1)),
                    rss_kib_per_min_second_half: {
                        let half = ts.len() / 2;
                        slope(&ts[half..], &col(|x| x.1)[half..])
                    },
                    threads_last: s.last().map_or(0, |x| x.2),
                    threads_per_min: slope(&ts, &col(|x| x.2)),
                    fds_last: s.last().map_or(0, |x| x.3),
                    fds_per_min: slope(&ts, &col(|x| x.3)),
                }
            })
            .collect(),
    };
    drop(r);
    terminate_all(&mut agents, Duration::from_secs(20));
    drop(router);
    if args.json {
        crate::print_json(&report)?;
    } else {
        println!("{}", serde_json::to_string_pretty(&report)?);
    }
    Ok(if report.spurious_timeouts == 0 { ExitCode::SUCCESS } else { ExitCode::from(1) })
}
