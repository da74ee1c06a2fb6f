//! `legi-bench fleet [--json] [--agent PATH]`: the fleet link on loopback, measured end to end
//! with real processes. An embedded router, N simulated agents (`agent run`, supervised, paced
//! to the wall clock; the workspace's `agent` binary beside this one, built in the same profile)
//! and an observer using the operator CLI's client library:
//! - detection latency: from an agent publishing a detection (its header's wall clock) to the
//!   observer's callback, p50/p99 over every detection of every robot;
//! - how many robots one machine carries at the perception rate: per fleet size, every
//!   robot's achieved detection rate over the window;
//! - approval latency (one robot): from sending an approval to the agent's first joint command
//!   of that plan (its `motion_started` event's wall clock), p50/p99.

use crate::stats::Sorted;
use anyhow::Context;
use legi_fleet_tests::{terminate_all, try_free_port, Proc};
use legi_link::{wall_time_ns, FleetClient, Role, ZenohOptions};
use legi_protocol::keys::Topic;
use legi_protocol::{Command, Event, EventKind, State};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait;

#[derive(clap::Args)]
pub struct Args {
    /// Fleet sizes to try, in order.
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,6,8,10,12")]
    robots: Vec<usize>,
    /// Measuring window per fleet size, s.
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Settling time after every robot is seen, before the window, s.
    #[arg(long, default_value_t = 3.0)]
    warmup: f64,
    /// Camera decimation of the simulated robots (1 = 640x480).
    #[arg(long, default_value_t = 4)]
    camera_decimation: u32,
    /// Perception rate asked of every robot, Hz.
    #[arg(long, default_value_t = 10.0)]
    perception_hz: f64,
    /// A robot carries the rate when it achieves at least this fraction of it.
    #[arg(long, default_value_t = 0.95)]
    rate_fraction: f64,
    /// Approvals to time (0 = skip).
    #[arg(long, default_value_t = 20)]
    approvals: usize,
    /// The `agent` binary to run. Default: the one beside this executable.
    #[arg(long)]
    agent: Option<PathBuf>,
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Clone, Serialize)]
pub struct Latency {
    pub samples: usize,
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
}

impl Latency {
    /// `None` for no samples.
    pub(crate) fn of(ms: Vec<f64>) -> Option<Self> {
        let s = Sorted::new(ms);
        Some(Self { samples: s.len(), p50_ms: s.median()?, p99_ms: s.quantile(0.99)?, max_ms: s.max()? })
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct FleetLevel {
    pub robots: usize,
    pub window_s: f64,
    /// Achieved detections per second, per robot.
    pub rates_hz: BTreeMap<String, f64>,
    pub min_rate_hz: f64,
    pub carried: bool,
    pub detection_latency: Option<Latency>,
    /// 1-, 5- and 15-minute load averages at the end of the window.
    pub load_average: Option<[f64; 3]>,
}

#[derive(Debug, Clone, Serialize)]
pub struct FleetBench {
    pub optimised: bool,
    pub cores: usize,
    pub perception_hz: f64,
    pub camera: String,
    pub levels: Vec<FleetLevel>,
    /// Largest fleet size tried at which every robot held the rate.
    pub robots_carried: usize,
    pub approval_to_first_command: Option<Latency>,
    /// Operator's approve request to its acknowledgement.
    pub approval_round_trip: Option<Latency>,
}

/// The agent processes of one fleet size, stopped together when dropped.
struct Agents(Vec<Proc>);

impl Drop for Agents {
    fn drop(&mut self) {
        // SIGTERM lets each close its session; one still running after 20 s is killed.
        terminate_all(&mut self.0, Duration::from_secs(20));
    }
}

/// `--agent`, else the workspace's `agent` beside this executable (one target folder holds
/// both, per profile), or how to build it.
pub(crate) fn agent_binary(given: Option<&Path>) -> anyhow::Result<PathBuf> {
    let path = match given {
        Some(p) => p.to_path_buf(),
        None => {
            let exe = std::env::current_exe().context("cannot find this executable's folder")?;
            exe.with_file_name(format!("agent{}", std::env::consts::EXE_SUFFIX))
        }
    };
    anyhow::ensure!(
        path.is_file(),
        "no agent binary at {}: build it in the same profile as legi-bench (`cargo build -p legi-agent`, \
         with --release for release figures) or pass --agent PATH",
        path.display()
    );
    Ok(path)
}

fn spawn_agents(agent: &Path, ids: &[String], router: u16, args: &Args) -> anyhow::Result<Agents> {
    let mut agents = Agents(Vec::new());
    for id in ids {
        let mut cmd = std::process::Command::new(agent);
        cmd.args(["run", "--robot-id", id, "--mode", "supervised"])
            .args(["--connect", &format!("tcp/127.0.0.1:{router}")])
            .args(["--camera-decimation", &args.camera_decimation.to_string()])
            .args(["--perception-hz", &args.perception_hz.to_string()]);
        let proc = Proc::try_spawn(id, cmd).with_context(|| format!("cannot start {}", agent.display()))?;
        agents.0.push(proc);
    }
    Ok(agents)
}

fn load_average() -> Option<[f64; 3]> {
    let s = std::fs::read_to_string("/proc/loadavg").ok()?;
    let v: Vec<f64> = s.split_whitespace().take(3).filter_map(|x| x.parse().ok()).collect();
    (v.len() == 3).then(|| [v[0], v[1], v[2]])
}

#[derive(serde::Deserialize)]
struct Stamp {
    robot_id: String,
    wall_time_ns: u64,
}

type Arrivals = Arc<Mutex<Vec<(String, Instant, f64)>>>;

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(args.seconds > 0.0 && args.perception_hz > 0.0, "--seconds and --perception-hz must be positive");
    let agent = agent_binary(args.agent.as_deref())?;
    let port = try_free_port()?;
    let router = zenoh::open(ZenohOptions::loopback(Some(port), &[]).to_config(Role::Router)?)
        .wait()
        .map_err(|e| anyhow::anyhow!("router: {e}"))?;
    let mut observer = FleetClient::open(&ZenohOptions::loopback(None, &[port]), Some("bench"))?;
    observer.discovery = Duration::from_secs(10);

    // Every detection: who, when it arrived, how late (ms) by the sender's own clock stamp.
    let arrivals: Arrivals = Arc::new(Mutex::new(Vec::new()));
    let sink = Arc::clone(&arrivals);
    let _detections = observer
        .session()
        .declare_subscriber(Topic::Detections.fleet_key())
        .callback(move |s| {
            let now = wall_time_ns();
            let at = Instant::now();
            if let Ok(h) = serde_json::from_slice::<Stamp>(&s.payload().to_bytes()) {
                let late_ms = (now as f64 - h.wall_time_ns as f64) / 1e6;
                if let Ok(mut a) = sink.lock() {
                    a.push((h.robot_id, at, late_ms));
                }
            }
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("subscribe: {e}"))?;

    let mut levels = Vec::new();
    for &n in &args.robots {
        let ids: Vec<String> = (0..n).map(|i| format!("bench{n}-{i}")).collect();
        let agents = spawn_agents(&agent, &ids, port, &args)?;
        let start = Instant::now();
        loop {
            let alive = observer.alive_now()?;
            let seen: std::collections::BTreeSet<String> =
                arrivals.lock().map(|a| a.iter().map(|x| x.0.clone()).collect()).unwrap_or_default();
            if ids.iter().all(|id| alive.contains(id) && seen.contains(id)) {
                break;
            }
            if start.elapsed() > Duration::from_secs(60) {
                let logs: Vec<String> = agents.0.iter().map(|p| format!("{}:\n{}", p.name, p.log())).collect();
                anyhow::bail!("{n} agents did not all come up within 60 s; their stderr:\n{}", logs.join("\n"));
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        std::thread::sleep(Duration::from_secs_f64(args.warmup));
        let from = Instant::now();
        std::thread::sleep(Duration::from_secs_f64(args.seconds));
        let to = Instant::now();
        let window = (to - from).as_secs_f64();
        let load = load_average();
        let (rates, lat) = {
            let a = arrivals.lock().map_err(|_| anyhow::anyhow!("lock"))?;
            let mut rates: BTreeMap<String, f64> = ids.iter().map(|i| (i.clone(), 0.0)).collect();
            let mut lat = Vec::new();
            for (id, _, ms) in a.iter().filter(|x| x.1 >= from && x.1 < to) {
                if let Some(r) = rates.get_mut(id) {
                    *r += 1.0 / window;
                    lat.push(*ms);
                }
            }
            (rates, lat)
        };
        drop(agents);
        let min_rate = rates.values().copied().fold(f64::INFINITY, f64::min);
        let level = FleetLevel {
            robots: n,
            window_s: window,
            carried: min_rate >= args.rate_fraction * args.perception_hz,
            min_rate_hz: min_rate,
            rates_hz: rates,
            detection_latency: Latency::of(lat),
            load_average: load,
        };
        if !args.json {
            eprintln!(
                "{n:>3} robots: min rate {:.2} Hz ({}), detection latency p50 {:.2} ms p99 {:.2} ms, load {:?}",
                level.min_rate_hz,
                if level.carried { "carried" } else { "NOT carried" },
                level.detection_latency.as_ref().map_or(f64::NAN, |l| l.p50_ms),
                level.detection_latency.as_ref().map_or(f64::NAN, |l| l.p99_ms),
                level.load_average
            );
        }
        levels.push(level);
        if let Ok(mut a) = arrivals.lock() {
            a.clear();
        }
    }

    let (approval, round_trip) =
        if args.approvals > 0 { approvals(&observer, &agent, port, &args)? } else { (None, None) };
    let carried = levels.iter().filter(|l| l.carried).map(|l| l.robots).max().unwrap_or(0);
    let result = FleetBench {
        optimised: !cfg!(debug_assertions),
        cores: std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
        perception_hz: args.perception_hz,
        camera: format!(
            "{}x{} (decimation {})",
            640 / args.camera_decimation.max(1),
            480 / args.camera_decimation.max(1),
            args.camera_decimation
        ),
        levels,
        robots_carried: carried,
        approval_to_first_command: approval,
        approval_round_trip: round_trip,
    };
    let _ = observer.session().close().wait();
    let _ = router.close().wait();
    if args.json {
        crate::print_json(&result)?;
    } else {
        println!(
            "robots carried at {} Hz: {} (of sizes {:?}){}",
            result.perception_hz,
            result.robots_carried,
            args.robots,
            if result.optimised { "" } else { "  [debug build: use --release]" }
        );
        if let Some(l) = &result.approval_to_first_command {
            println!(
                "approval -> first joint command: p50 {:.2} ms, p99 {:.2} ms ({} approvals)",
                l.p50_ms, l.p99_ms, l.samples
            );
        }
        if let Some(l) = &result.approval_round_trip {
            println!("approval request -> acknowledgement: p50 {:.2} ms, p99 {:.2} ms", l.p50_ms, l.p99_ms);
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// One supervised robot: approve its plan, time the first joint command, abort, repeat.
fn approvals(
    observer: &FleetClient,
    agent: &Path,
    port: u16,
    args: &Args,
) -> anyhow::Result<(Option<Latency>, Option<Latency>)> {
    let id = "bench-approve".to_string();
    let _agent = spawn_agents(agent, std::slice::from_ref(&id), port, args)?;
    let started: Arc<Mutex<BTreeMap<String, u64>>> = Arc::new(Mutex::new(BTreeMap::new()));
    let sink = Arc::clone(&started);
    let _events = observer
        .session()
        .declare_subscriber(Topic::Events.key(&id))
        .callback(move |s| {
            if let Ok(e) = serde_json::from_slice::<Event>(&s.payload().to_bytes()) {
                if let EventKind::MotionStarted { plan_id, phase: legi_protocol::MotionPhase::Push } = e.kind {
                    if let Ok(mut m) = sink.lock() {
                        m.insert(plan_id, e.header.wall_time_ns);
                    }
                }
            }
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("subscribe: {e}"))?;
    observer.find(&id)?;
    let lease = observer.command(&id, Command::LeaseTake { force: false })?.lease;
    let lease_epoch = lease.map_or(0, |l| l.epoch);
    let mut to_command = Vec::new();
    let mut round_trip = Vec::new();
    let mut approved = std::collections::BTreeSet::new();
    while to_command.len() < args.approvals {
        let deadline = Instant::now() + Duration::from_secs(30);
        let plan_id = loop {
            let s = observer.status(&id)?;
            // A status read just after the last abort can still show the plan approved then.
            if s.state == State::AwaitingApproval {
                if let Some(p) = s.pending_plan.filter(|p| !approved.contains(p)) {
                    break p;
                }
            }
            observer.command(&id, Command::Heartbeat)?;
            anyhow::ensure!(Instant::now() < deadline, "no plan to approve within 30 s (state {})", s.state);
            std::thread::sleep(Duration::from_millis(50));
        };
        // What the operator looks at before approving: the plan and its content hash.
        let plan_hash = match observer.plan(&id) {
            Ok(p) if p.plan_id == plan_id => p.plan_hash,
            _ => continue,
        };
        let sent = wall_time_ns();
        let t = Instant::now();
        approved.insert(plan_id.clone());
        match observer.command(&id, Command::Approve { plan_id: plan_id.clone(), plan_hash, lease_epoch }) {
            Ok(_) => {}
            // Expired or superseded between the status read and the approval: try the next.
            Err(legi_link::ClientError::Refused { .. }) => continue,
            Err(e) => return Err(e.into()),
        }
        round_trip.push(t.elapsed().as_secs_f64() * 1e3);
        let deadline = Instant::now() + Duration::from_secs(5);
        let first = loop {
            if let Some(ns) = started.lock().ok().and_then(|m| m.get(&plan_id).copied()) {
                break ns;
            }
            anyhow::ensure!(Instant::now() < deadline, "no first joint command for {plan_id}");
            std::thread::sleep(Duration::from_millis(5));
        };
        to_command.push((first as f64 - sent as f64) / 1e6);
        observer.command(&id, Command::Abort)?;
    }
    Ok((Latency::of(to_command), Latency::of(round_trip)))
}
