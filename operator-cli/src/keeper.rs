//! `operator-cli estop keep`: an E-Stop endpoint that holds robots. It registers with each robot
//! and answers each robot's challenge every period from a thread of its own, at raised
//! priority. It checks in only while its own UI loop is alive: if that loop stalls (or the whole
//! process is stopped, or its traffic is lost) the check-ins stop and the robots settle, then
//! cut. Lines on stdin: `s` stops every robot, `r` releases them, `q` withdraws and exits.

use legi_link::{ClientError, FleetClient};
use legi_protocol::{Command, RequestError};
use std::collections::BTreeMap;
use std::io::BufRead;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

/// `operator-cli estop keep`'s arguments.
#[derive(clap::Args)]
pub struct KeepArgs {
    /// Robots to hold.
    #[arg(required = true)]
    robots: Vec<String>,
    /// This endpoint's name (one per keeper; default keeper-<pid>).
    #[arg(long)]
    endpoint: Option<String>,
    /// Silence after which a robot settles (abandons its motion, leg to stance, holds), ms.
    #[arg(long, default_value_t = 1000)]
    timeout_ms: u64,
    /// Silence after which a robot cuts (freezes, motors off), ms.
    #[arg(long, default_value_t = 3000)]
    cut_timeout_ms: u64,
    /// How often to check in, ms (default a quarter of the timeout).
    #[arg(long)]
    period_ms: Option<u64>,
    /// Withdraw and exit after this long, s (default: until `q`, Ctrl-C or SIGTERM).
    #[arg(long)]
    duration_s: Option<f64>,
}

/// The check-in thread's priority (nice): above every ordinary process, so a busy machine
/// delays check-ins less. Needs CAP_SYS_NICE; without it the keeper says so and runs as is.
const CHECK_IN_NICE: i32 = -10;

/// The UI loop counts as stalled when it has not turned for this many check-in periods.
const UI_STALL_PERIODS: u32 = 3;

/// Registers with every robot, then checks in until told to stop. Exit 0 after a clean
/// withdrawal; 1 if a robot refused the registration; 3 if one is not there.
pub fn keep(client: &FleetClient, a: KeepArgs) -> ExitCode {
    let endpoint = a.endpoint.clone().unwrap_or_else(|| format!("keeper-{}", std::process::id()));
    let period = Duration::from_millis(a.period_ms.unwrap_or(a.timeout_ms / 4).max(10));
    let register = Command::EstopRegister {
        endpoint: endpoint.clone(),
        timeout_s: a.timeout_ms as f64 / 1e3,
        cut_timeout_s: a.cut_timeout_ms as f64 / 1e3,
    };
    let mut challenges = BTreeMap::new();
    for r in &a.robots {
        match client.command(r, register.clone()).map(|ack| ack.challenge) {
            Ok(Some(c)) => {
                challenges.insert(r.clone(), c);
            }
            Ok(None) => {
                eprintln!("error: {r} acknowledged the registration without a challenge");
                return ExitCode::from(1);
            }
            Err(e) => {
                eprintln!("error: registering with {r}: {e}");
                return ExitCode::from(crate::commands::code_for(&e));
            }
        }
    }
    eprintln!(
        "keeping {} as endpoint {endpoint} (check-in every {} ms; settle after {} ms, cut after {} ms). s: stop, r: release, q: quit",
        a.robots.join(", "),
        period.as_millis(),
        a.timeout_ms,
        a.cut_timeout_ms
    );

    let start = Instant::now();
    let ui_turned_ms = AtomicU64::new(0);
    let done = Arc::new(AtomicBool::new(false));
    {
        let done = Arc::clone(&done);
        if let Err(e) = ctrlc::set_handler(move || done.store(true, Ordering::SeqCst)) {
            eprintln!("warning: no Ctrl-C handler ({e}): quit with q");
        }
    }
    let ui = UiBeat { start, turned_ms: &ui_turned_ms };
    std::thread::scope(|scope| {
        // A thread per robot: one slow to answer does not delay the check-ins of the others
        // (in turn, each waiting up to a period, a few slow robots starved the rest).
        for (robot, challenge) in challenges {
            let (endpoint, register, done) = (&endpoint, &register, &done);
            scope.spawn(move || check_in_loop(client, endpoint, &robot, challenge, register, period, ui, done));
        }
        ui_loop(client, &a, period, start, &ui_turned_ms, &done);
    });
    for r in &a.robots {
        if let Err(e) = client.command(r, Command::EstopDeregister { endpoint: endpoint.clone() }) {
            eprintln!("warning: withdrawing from {r}: {e}");
        }
    }
    ExitCode::SUCCESS
}

/// When the UI loop last turned (ms after `start`): what the check-in thread watches.
#[derive(Clone, Copy)]
struct UiBeat<'a> {
    start: Instant,
    turned_ms: &'a AtomicU64,
}

/// Answers `robot`'s challenge once a period while the UI loop is alive.
#[allow(clippy::too_many_arguments)] // one robot's check-in loop: what it answers, with what, how often, while what
fn check_in_loop(
    client: &FleetClient,
    endpoint: &str,
    robot: &str,
    mut challenge: u64,
    register: &Command,
    period: Duration,
    ui: UiBeat<'_>,
    done: &AtomicBool,
) {
    let UiBeat { start, turned_ms: ui_turned_ms } = ui;
    if let Err(e) = rustix::process::setpriority_process(Some(rustix::thread::gettid()), CHECK_IN_NICE) {
        eprintln!("warning: check-ins run at normal priority (raising it needs CAP_SYS_NICE: {e})");
    }
    let stall = period * UI_STALL_PERIODS;
    let mut next = Instant::now();
    let mut stalled = false;
    while !done.load(Ordering::SeqCst) {
        let ui_age = start.elapsed().saturating_sub(Duration::from_millis(ui_turned_ms.load(Ordering::SeqCst)));
        if ui_age > stall {
            if !stalled {
                eprintln!(
                    "the UI loop stalled for {} ms: no more check-ins with {robot} (it will settle)",
                    ui_age.as_millis()
                );
            }
            stalled = true;
        } else {
            stalled = false;
            let answer = Command::EstopCheckIn { endpoint: endpoint.to_string(), challenge };
            match client.command_within(robot, answer, period) {
                Ok(ack) => {
                    if let Some(c) = ack.challenge {
                        challenge = c;
                    }
                }
                // A lost check-in: the same challenge again next period.
                Err(ClientError::Timeout { .. }) => {}
                // A check-in counted whose reply was lost moved the challenge on (or the
                // robot restarted): register again for a fresh one.
                Err(ClientError::Refused {
                    error: RequestError::StaleCheckIn { .. } | RequestError::UnknownEndpoint { .. },
                    ..
                }) => match client.command_within(robot, register.clone(), period).map(|a| a.challenge) {
                    Ok(Some(c)) => challenge = c,
                    Ok(None) => eprintln!("{robot} acknowledged the registration without a challenge"),
                    Err(e) => eprintln!("registering again with {robot}: {e}"),
                },
                Err(e) => eprintln!("check-in with {robot}: {e}"),
            }
        }
        next += period;
        match next.checked_duration_since(Instant::now()) {
            Some(wait) => std::thread::sleep(wait),
            None => next = Instant::now(),
        }
    }
}

/// Turns every half period (that is what the check-in thread watches) and acts on stdin.
fn ui_loop(
    client: &FleetClient,
    a: &KeepArgs,
    period: Duration,
    start: Instant,
    ui_turned_ms: &AtomicU64,
    done: &AtomicBool,
) {
    let (tx, lines) = mpsc::channel::<String>();
    // Stdin blocks; a reader thread of its own keeps the UI loop turning. It ends with stdin.
    std::thread::spawn(move || {
        for line in std::io::stdin().lock().lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                return;
            }
        }
    });
    let until = a.duration_s.map(|d| start + Duration::from_secs_f64(d.max(0.0)));
    while !done.load(Ordering::SeqCst) && until.is_none_or(|u| Instant::now() < u) {
        ui_turned_ms.store(start.elapsed().as_millis() as u64, Ordering::SeqCst);
        let command = match lines.recv_timeout(period / 2) {
            Ok(l) if l.trim() == "s" => Some(Command::Estop),
            Ok(l) if l.trim() == "r" => Some(Command::ReleaseEstop),
            Ok(l) if l.trim() == "q" => break,
            Ok(l) => {
                eprintln!("unknown input {:?}: s stops, r releases, q quits", l.trim());
                None
            }
            // No input, or none can come any more (stdin closed): keep turning.
            Err(_) => None,
        };
        if let Some(c) = command {
            for r in &a.robots {
                match client.command(r, c.clone()) {
                    Ok(ack) => eprintln!("{r}: {} (now {})", ack.message, ack.state),
                    Err(e) => eprintln!("{r}: {e}"),
                }
            }
        }
    }
    done.store(true, Ordering::SeqCst);
}
