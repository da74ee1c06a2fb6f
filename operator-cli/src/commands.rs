//! One function per subcommand.

use crate::{render, Cli, Cmd};
use legi_link::{Ack, ClientError, FleetClient};
use legi_protocol::keys::{parse_key, Topic};
use legi_protocol::{Command, Mode};
use std::collections::BTreeMap;
use std::io::{BufRead, IsTerminal, Write};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use zenoh::Wait;

#[derive(clap::Args)]
pub struct WatchArgs {
    /// Robots to watch (default: every robot).
    robots: Vec<String>,
    /// Only these topics (status, detections, plans, efforts, events), comma-separated.
    #[arg(long, value_delimiter = ',')]
    topics: Vec<String>,
    /// Stop after this many messages.
    #[arg(long)]
    count: Option<usize>,
    /// Stop after this many seconds.
    #[arg(long)]
    duration: Option<f64>,
}

#[derive(clap::Args)]
pub struct ApproveArgs {
    robot: String,
    /// The plan id to approve (default: the one the robot is waiting with). Naming it makes
    /// sure you approve what you looked at.
    plan: Option<String>,
    /// Do not ask.
    #[arg(long, short)]
    yes: bool,
}

#[derive(clap::Args)]
pub struct AbortArgs {
    /// The robot to abort.
    #[arg(required_unless_present = "all")]
    robot: Option<String>,
    /// Abort every robot alive.
    #[arg(long, conflicts_with = "robot")]
    all: bool,
}

#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct EstopArgs {
    /// Robots to stop (default: every robot alive).
    robots: Vec<String>,
    /// Release the stop instead (name the robots).
    #[arg(long)]
    release: bool,
    #[command(subcommand)]
    keep: Option<EstopCmd>,
}

#[derive(clap::Subcommand)]
pub enum EstopCmd {
    /// Hold robots as an E-Stop endpoint: they settle, then cut their motors, if this stops
    /// checking in.
    Keep(crate::keeper::KeepArgs),
}

#[derive(clap::Args)]
pub struct ModeArgs {
    robot: String,
    /// autonomous (auto for short) or supervised.
    // The protocol's own Mode parses it (FromStr), so the CLI, the agent and the wire agree
    // on the names.
    #[arg(value_name = "autonomous|supervised")]
    mode: Mode,
}

#[derive(clap::Args)]
pub struct LeaseArgs {
    #[arg(value_enum)]
    action: LeaseAction,
    robot: String,
    /// Take the lease over from its current holder.
    #[arg(long)]
    force: bool,
    /// Keep the lease alive with heartbeats until Ctrl-C, then release it.
    #[arg(long)]
    hold: bool,
}

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum LeaseAction {
    Take,
    Release,
}

const REFUSED: u8 = 1;
const USAGE: u8 = 2;
const NOT_FOUND: u8 = 3;
const DECLINED: u8 = 4;
const SESSION: u8 = 5;

pub fn code_for(e: &ClientError) -> u8 {
    match e {
        ClientError::Refused { .. } => REFUSED,
        ClientError::NoSuchRobot { .. } | ClientError::Timeout { .. } | ClientError::BadReply { .. } => NOT_FOUND,
        ClientError::RobotId(_) | ClientError::Options(_) | ClientError::Operator(_) | ClientError::Identity(_) => {
            USAGE
        }
        ClientError::Open(_) | ClientError::Zenoh(_) => SESSION,
    }
}

fn exit_for(e: &ClientError) -> ExitCode {
    ExitCode::from(code_for(e))
}

fn fail(json: bool, e: &ClientError) -> ExitCode {
    if json {
        let code = match e {
            ClientError::Refused { error, .. } => error.code(),
            ClientError::NoSuchRobot { .. } => "no_such_robot".into(),
            ClientError::Timeout { .. } => "timeout".into(),
            _ => "error".into(),
        };
        println!("{}", serde_json::json!({"ok": false, "code": code, "error": e.to_string()}));
    } else {
        eprintln!("error: {e}");
    }
    exit_for(e)
}

pub fn run(cli: Cli) -> ExitCode {
    let mut client = match FleetClient::open(&cli.zenoh, cli.operator.as_deref()) {
        Ok(c) => c,
        Err(e) => return fail(cli.json, &e),
    };
    client.timeout = Duration::from_millis(cli.timeout_ms);
    client.discovery = Duration::from_millis(cli.discovery_ms);
    let json = cli.json;
    let code = match cli.command {
        Cmd::Robots => robots(&client, json),
        Cmd::Watch(a) => watch(&client, json, a),
        Cmd::Approve(a) => approve(&client, json, a),
        Cmd::Abort(a) => {
            let targets = if a.all { None } else { a.robot.map(|r| vec![r]) };
            fleet_command(&client, json, targets, Command::Abort)
        }
        Cmd::Estop(EstopArgs { keep: Some(EstopCmd::Keep(k)), .. }) => crate::keeper::keep(&client, k),
        Cmd::Estop(a) => {
            if a.release {
                if a.robots.is_empty() {
                    eprintln!("error: name the robots whose stop to release: operator-cli estop --release ROBOT");
                    ExitCode::from(2)
                } else {
                    fleet_command(&client, json, Some(a.robots), Command::ReleaseEstop)
                }
            } else {
                let targets = if a.robots.is_empty() { None } else { Some(a.robots) };
                fleet_command(&client, json, targets, Command::Estop)
            }
        }
        Cmd::Mode(a) => one(&client, json, &a.robot, Command::SetMode { mode: a.mode }),
        Cmd::Lease(a) => lease(&client, json, a),
    };
    let _ = client.session().close().wait();
    code
}

fn ack_json(robot: &str, ack: &Ack) -> serde_json::Value {
    serde_json::json!({"ok": true, "robot": robot, "state": ack.state, "mode": ack.mode, "lease": ack.lease, "message": ack.message})
}

fn one(client: &FleetClient, json: bool, robot: &str, command: Command) -> ExitCode {
    match client.command(robot, command) {
        Ok(ack) => {
            if json {
                println!("{}", ack_json(robot, &ack));
            } else {
                println!("{robot}: {} (now {} {})", ack.message, ack.state, ack.mode);
            }
            ExitCode::SUCCESS
        }
        Err(e) => fail(json, &e),
    }
}

/// Sends a command to the named robots, or to every robot alive. Every robot is tried even
/// if one fails; the exit code is the worst.
fn fleet_command(client: &FleetClient, json: bool, targets: Option<Vec<String>>, command: Command) -> ExitCode {
    let robots: Vec<String> = match targets {
        Some(t) => t,
        None => match client.alive() {
            Ok(a) if a.is_empty() => {
                let e = ClientError::NoSuchRobot { robot: "*".into(), alive: vec![] };
                return fail(json, &e);
            }
            Ok(a) => a.into_iter().collect(),
            Err(e) => return fail(json, &e),
        },
    };
    // Every robot at once: one that does not answer must not delay the others' stop.
    let answers: Vec<_> = std::thread::scope(|scope| {
        let asks: Vec<_> = robots.iter().map(|r| scope.spawn(|| client.command(r, command.clone()))).collect();
        asks.into_iter()
            .map(|h| h.join().unwrap_or_else(|_| Err(ClientError::Zenoh("the command thread panicked".into()))))
            .collect()
    });
    let mut worst = 0u8;
    let mut results = Vec::new();
    for (r, answer) in robots.iter().zip(answers) {
        match answer {
            Ok(ack) => {
                if json {
                    results.push(ack_json(r, &ack));
                } else {
                    println!("{r}: {} (now {} {})", ack.message, ack.state, ack.mode);
                }
            }
            Err(e) => {
                // The most serious failure decides the exit code.
                let rank = |c: u8| match c {
                    REFUSED => 1,
                    NOT_FOUND => 2,
                    USAGE => 3,
                    _ => 4,
                };
                let code = code_for(&e);
                if worst == 0 || rank(code) > rank(worst) {
                    worst = code;
                }
                if json {
                    results.push(serde_json::json!({"ok": false, "robot": r, "error": e.to_string()}));
                } else {
                    eprintln!("error: {e}");
                }
            }
        }
    }
    if json {
        println!("{}", serde_json::Value::Array(results));
    }
    ExitCode::from(worst)
}

fn robots(client: &FleetClient, json: bool) -> ExitCode {
    let list = match client.robots() {
        Ok(l) => l,
        Err(e) => return fail(json, &e),
    };
    if json {
        let v: Vec<serde_json::Value> =
            list.iter().map(|r| serde_json::json!({"robot": r.robot_id, "status": r.status})).collect();
        println!("{}", serde_json::Value::Array(v));
        return ExitCode::SUCCESS;
    }
    if list.is_empty() {
        println!("no robots alive (is an agent running, and connected to the same router as this CLI?)");
        return ExitCode::SUCCESS;
    }
    println!("{:<16} {:<20} {:<11} {:<24} PLAN", "ROBOT", "STATE", "MODE", "LEASE");
    for r in &list {
        match &r.status {
            Some(s) => println!(
                "{:<16} {:<20} {:<11} {:<24} {}",
                r.robot_id,
                s.state.to_string(),
                s.mode.to_string(),
                render::lease(s),
                s.pending_plan.as_deref().or(s.executing_plan.as_deref()).unwrap_or("-")
            ),
            None => println!("{:<16} (alive, no status yet)", r.robot_id),
        }
    }
    ExitCode::SUCCESS
}

fn approve(client: &FleetClient, json: bool, a: ApproveArgs) -> ExitCode {
    let plan = match client.plan(&a.robot) {
        Ok(p) => p,
        Err(e) => return fail(json, &e),
    };
    if let Some(want) = &a.plan {
        if want != &plan.plan_id {
            // Still sent: the robot says whether that plan is stale, superseded or unknown.
            eprintln!("note: {} is waiting with plan {}, not {want}", a.robot, plan.plan_id);
        }
    }
    let plan_id = a.plan.clone().unwrap_or_else(|| plan.plan_id.clone());
    // The approval names the lease epoch held when the plan was shown: if the lease changes
    // hands while the prompt waits, the robot refuses it (stale_lease).
    let lease_epoch = match client.status(&a.robot) {
        Ok(s) => s.lease.filter(|l| l.holder == client.operator()).map_or(0, |l| l.epoch),
        Err(e) => return fail(json, &e),
    };
    if !json {
        print!("{}", render::plan_block(&plan));
    }
    if !plan.awaiting_approval && a.plan.is_none() {
        let e = ClientError::Refused {
            robot: a.robot.clone(),
            error: legi_protocol::RequestError::NothingToApprove { state: legi_protocol::State::Executing },
            message: format!("plan {} is not waiting for approval (it is executing)", plan.plan_id),
        };
        return fail(json, &e);
    }
    if !a.yes {
        if !std::io::stdin().is_terminal() {
            eprintln!("error: not a terminal to ask on: pass --yes to approve without asking");
            return ExitCode::from(2);
        }
        eprint!("approve plan {plan_id} on {}? [y/N] ", a.robot);
        let _ = std::io::stderr().flush();
        let mut line = String::new();
        let _ = std::io::stdin().lock().read_line(&mut line);
        if !matches!(line.trim(), "y" | "Y" | "yes") {
            eprintln!("not approved");
            return ExitCode::from(DECLINED);
        }
    }
    one(client, json, &a.robot, Command::Approve { plan_id, plan_hash: plan.plan_hash.clone(), lease_epoch })
}

fn lease(client: &FleetClient, json: bool, a: LeaseArgs) -> ExitCode {
    match a.action {
        LeaseAction::Release => one(client, json, &a.robot, Command::LeaseRelease),
        LeaseAction::Take => {
            let code = one(client, json, &a.robot, Command::LeaseTake { force: a.force });
            if code != ExitCode::SUCCESS || !a.hold {
                if code == ExitCode::SUCCESS && !json {
                    println!("the lease lapses without a heartbeat: keep it with `lease take {} --hold`", a.robot);
                }
                return code;
            }
            let stop = Arc::new(AtomicBool::new(false));
            let s = Arc::clone(&stop);
            if let Err(e) = ctrlc::set_handler(move || s.store(true, Ordering::SeqCst)) {
                eprintln!("error: cannot catch Ctrl-C: {e}");
                return ExitCode::from(SESSION);
            }
            // Present while this process holds the lease: if it dies (its session closes), the
            // robot learns it from the token and the lease lapses at once, not a TTL later.
            let presence = legi_protocol::keys::presence_key(&a.robot, client.operator());
            let _present = match client.session().liveliness().declare_token(presence.clone()).wait() {
                Ok(t) => Some(t),
                Err(e) => {
                    eprintln!("warning: no presence token on {presence} ({e}): the lease lapses only at its TTL if this process dies");
                    None
                }
            };
            if !json {
                println!("holding the lease of {} until Ctrl-C", a.robot);
            }
            // The lease is alive until its TTL after the last heartbeat the robot acknowledged:
            // a heartbeat lost on the way (a timeout, a router restarting) is retried until
            // then; a refusal (taken over, released) ends the hold at once.
            let (mut last, mut last_ok, mut ttl) = (Instant::now(), Instant::now(), Duration::from_secs(1));
            while !stop.load(Ordering::SeqCst) {
                std::thread::sleep(Duration::from_millis(50));
                if last.elapsed() < Duration::from_millis(1000) {
                    continue;
                }
                last = Instant::now();
                match client.command(&a.robot, Command::Heartbeat) {
                    Ok(ack) => {
                        last_ok = Instant::now();
                        if let Some(l) = ack.lease {
                            ttl = Duration::from_secs_f64(l.expires_in_s.max(0.0));
                        }
                    }
                    Err(e @ ClientError::Refused { .. }) => return fail(json, &e),
                    Err(e) if last_ok.elapsed() >= ttl => return fail(json, &e),
                    Err(e) => eprintln!("warning: heartbeat lost ({e}); retrying until the lease's TTL"),
                }
            }
            one(client, json, &a.robot, Command::LeaseRelease)
        }
    }
}

/// Prints `robot`'s events `from..to` (exclusive) from its history, marked as refilled, and
/// says which of them it no longer has.
fn refill(client: &FleetClient, json: bool, robot: &str, from: u64, to: u64) {
    let got = match client.history(robot, from) {
        Ok(events) => events.into_iter().filter(|e| e.header.seq < to).collect::<Vec<_>>(),
        Err(e) => {
            eprintln!("[{robot}] events {from}..{} missed, and the history did not answer: {e}", to - 1);
            return;
        }
    };
    let missing = (to - from) as usize - got.len();
    for e in &got {
        if json {
            println!("{}", serde_json::json!({"robot": robot, "topic": "events", "message": e, "refilled": true}));
        } else if let Ok(bytes) = serde_json::to_vec(e) {
            println!("{} (refilled)", render::line(Topic::Events, robot, &bytes));
        }
    }
    if missing > 0 {
        eprintln!("[{robot}] {missing} of events {from}..{} are gone from the robot's history too", to - 1);
    }
}

fn watch(client: &FleetClient, json: bool, a: WatchArgs) -> ExitCode {
    let topics: Vec<Topic> = if a.topics.is_empty() {
        vec![Topic::Status, Topic::Detections, Topic::Plans, Topic::Efforts, Topic::Events]
    } else {
        let mut t = Vec::new();
        for name in &a.topics {
            match [Topic::Status, Topic::Detections, Topic::Plans, Topic::Efforts, Topic::Events]
                .into_iter()
                .find(|x| x.segment() == name)
            {
                Some(x) => t.push(x),
                None => {
                    eprintln!("error: unknown topic {name:?}: use status, detections, plans, efforts or events");
                    return ExitCode::from(2);
                }
            }
        }
        t
    };
    for r in &a.robots {
        if let Err(e) = legi_protocol::keys::validate_robot_id(r) {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    }
    let keys: Vec<String> = if a.robots.is_empty() {
        vec!["legi/*/*".into()]
    } else {
        a.robots.iter().map(|r| format!("legi/{r}/*")).collect()
    };
    let (tx, rx) = std::sync::mpsc::channel::<(String, Vec<u8>, bool)>();
    let mut subs = Vec::new();
    for k in &keys {
        let tx = tx.clone();
        match client
            .session()
            .declare_subscriber(k.as_str())
            .callback(move |s| {
                let _ = tx.send((s.key_expr().as_str().to_string(), s.payload().to_bytes().into_owned(), false));
            })
            .wait()
        {
            Ok(s) => subs.push(s),
            Err(e) => return fail(json, &ClientError::Zenoh(e.to_string())),
        }
    }
    let alive_key = if a.robots.len() == 1 { Topic::Alive.key(&a.robots[0]) } else { Topic::Alive.fleet_key() };
    let live_tx = tx.clone();
    let _presence = client
        .session()
        .liveliness()
        .declare_subscriber(alive_key)
        .history(true)
        .callback(move |s| {
            let gone = s.kind() == zenoh::sample::SampleKind::Delete;
            let _ = live_tx.send((s.key_expr().as_str().to_string(), Vec::new(), !gone));
        })
        .wait();
    drop(tx);
    let stop = Arc::new(AtomicBool::new(false));
    let s = Arc::clone(&stop);
    let _ = ctrlc::set_handler(move || s.store(true, Ordering::SeqCst));
    let start = Instant::now();
    let mut seen = 0usize;
    let mut last_event: BTreeMap<String, u64> = BTreeMap::new();
    while !stop.load(Ordering::SeqCst) {
        if a.duration.is_some_and(|d| start.elapsed().as_secs_f64() >= d) || a.count.is_some_and(|c| seen >= c) {
            break;
        }
        let Ok((key, bytes, joined)) = rx.recv_timeout(Duration::from_millis(100)) else { continue };
        let Some((robot, topic)) = parse_key(&key) else { continue };
        if topic == Topic::Alive {
            if !a.robots.is_empty() && !a.robots.iter().any(|r| r == robot) {
                continue;
            }
            let what = if joined { "joined" } else { "left" };
            if json {
                println!("{}", serde_json::json!({"robot": robot, "topic": "presence", "message": what}));
            } else {
                println!("[{robot}] presence: {what}");
            }
            continue;
        }
        if !topics.contains(&topic) {
            continue;
        }
        if topic == Topic::Events {
            // A gap in an event sequence (this watcher was away, or its link was): refill it
            // from the robot's history before the event that shows it.
            let seq = serde_json::from_slice::<serde_json::Value>(&bytes).ok().and_then(|v| v["seq"].as_u64());
            if let Some(seq) = seq {
                if let Some(last) = last_event.insert(robot.to_string(), seq) {
                    if seq > last + 1 {
                        refill(client, json, robot, last + 1, seq);
                    }
                }
            }
        }
        seen += 1;
        if json {
            let msg: serde_json::Value = serde_json::from_slice(&bytes).unwrap_or(serde_json::Value::Null);
            println!("{}", serde_json::json!({"robot": robot, "topic": topic.segment(), "message": msg}));
        } else {
            println!("{}", render::line(topic, robot, &bytes));
        }
        let _ = std::io::stdout().flush();
    }
    ExitCode::SUCCESS
}
