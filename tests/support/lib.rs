//! Starting and stopping the real binaries for the multi-process tests (and for `legi-bench
//! fleet`, which runs the same processes: the `try_` functions report instead of panicking).
//! Every process talks Zenoh on 127.0.0.1 only, on ports picked free for each test, with
//! multicast scouting off.

// Test support: a failed expect here is the test failing, as clippy.toml allows in tests;
// legi-bench calls only the functions that return errors.
#![allow(clippy::expect_used)]

pub mod pki;

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The workspace's built binaries sit beside the test executable's `deps/` folder.
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let dir = exe.parent().and_then(|d| d.parent()).expect("target dir").to_path_buf();
    let p = dir.join(name);
    assert!(p.exists(), "{} is not built: run the tests with `cargo test --workspace`", p.display());
    p
}

pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A port nobody listens on right now.
pub fn free_port() -> u16 {
    try_free_port().expect("bind an ephemeral port")
}

/// As [`free_port`], for callers that report errors rather than fail (`legi-bench fleet`).
pub fn try_free_port() -> std::io::Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port())
}

/// The CPU the tests of one binary share: a test that runs its processes beside the others
/// takes a shared hold, one whose assertions are about timing (no tick missed) takes it alone,
/// once every other test has let go. Two cores and a dozen tests' agents, routers and
/// simulators: a tick missed then says nothing about the agent.
static CPU: std::sync::RwLock<()> = std::sync::RwLock::new(());

/// Held for a test's length: it runs beside the other tests.
pub fn cpu_shared() -> std::sync::RwLockReadGuard<'static, ()> {
    CPU.read().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Held for a test's length: no other test of the binary runs beside it.
pub fn cpu_alone() -> std::sync::RwLockWriteGuard<'static, ()> {
    CPU.write().unwrap_or_else(std::sync::PoisonError::into_inner)
}

pub fn endpoint(port: u16) -> String {
    format!("tcp/127.0.0.1:{port}")
}

/// A child process whose stderr is kept for the failure message, killed when dropped.
pub struct Proc {
    pub name: String,
    pub child: Child,
    pub stderr: Arc<Mutex<Vec<String>>>,
}

impl Proc {
    pub fn spawn(name: &str, cmd: Command) -> Proc {
        Self::try_spawn(name, cmd).unwrap_or_else(|e| panic!("cannot start {name}: {e}"))
    }

    /// As [`Proc::spawn`], for callers that report errors rather than fail.
    pub fn try_spawn(name: &str, mut cmd: Command) -> std::io::Result<Proc> {
        cmd.stdout(Stdio::null());
        Self::try_spawn_keeping_stdout(name, cmd)
    }

    /// As [`Proc::spawn`], but stdout stays as the command set it (e.g. piped, to read).
    pub fn spawn_keeping_stdout(name: &str, cmd: Command) -> Proc {
        Self::try_spawn_keeping_stdout(name, cmd).unwrap_or_else(|e| panic!("cannot start {name}: {e}"))
    }

    fn try_spawn_keeping_stdout(name: &str, mut cmd: Command) -> std::io::Result<Proc> {
        cmd.stderr(Stdio::piped()).stdin(Stdio::null());
        let mut child = cmd.spawn()?;
        let stderr = Arc::new(Mutex::new(Vec::new()));
        if let Some(err) = child.stderr.take() {
            let keep = Arc::clone(&stderr);
            std::thread::spawn(move || {
                for line in BufReader::new(err).lines().map_while(Result::ok) {
                    if let Ok(mut k) = keep.lock() {
                        k.push(line);
                    }
                }
            });
        }
        Ok(Proc { name: name.to_string(), child, stderr })
    }

    pub fn log(&self) -> String {
        self.stderr.lock().map(|l| l.join("\n")).unwrap_or_default()
    }

    /// Sends `sig`; a child already gone has nothing to receive it.
    pub fn signal(&self, sig: rustix::process::Signal) {
        let _gone = rustix::process::kill_process(rustix::process::Pid::from_child(&self.child), sig);
    }

    /// SIGTERM, then wait up to `limit` for a clean exit.
    pub fn terminate(&mut self, limit: Duration) -> Option<ExitStatus> {
        self.signal(rustix::process::Signal::TERM);
        self.wait_until(Instant::now() + limit)
    }

    /// Its exit status once it has exited, or `None` at `deadline`.
    fn wait_until(&mut self, deadline: Instant) -> Option<ExitStatus> {
        loop {
            if let Ok(Some(s)) = self.child.try_wait() {
                return Some(s);
            }
            if Instant::now() >= deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

/// SIGTERM to every process at once (so they close their sessions side by side), then up to
/// `limit` for all of them to exit; those still running are killed when dropped.
pub fn terminate_all(procs: &mut [Proc], limit: Duration) {
    for p in procs.iter() {
        p.signal(rustix::process::Signal::TERM);
    }
    let deadline = Instant::now() + limit;
    for p in procs.iter_mut() {
        let _exited = p.wait_until(deadline);
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

pub fn router(port: u16) -> Proc {
    let mut c = Command::new(bin("agent"));
    c.args(["router", "--listen", &endpoint(port)]);
    Proc::spawn("router", c)
}

/// A simulated agent meeting the others through the router. Its camera is decimated 4x so
/// that several fit on a small machine next to the test. Its scenario (`--scenario NAME` in
/// `extra`, default object2_carpet) has the object moved to where a front leg reaches it without
/// body posing (see [`scenario_within_reach`]).
pub fn agent(id: &str, router_port: u16, extra: &[&str]) -> Proc {
    let zenoh = ["--connect".to_string(), endpoint(router_port), "--listen".to_string(), endpoint(free_port())];
    agent_with(id, &zenoh, extra)
}

/// As [`agent`], with these Zenoh flags (the secure setup's, say) instead of the loopback ones.
pub fn agent_with(id: &str, zenoh: &[String], extra: &[&str]) -> Proc {
    Proc::spawn(&format!("agent {id}"), agent_command(id, zenoh, extra))
}

/// The command [`agent_with`] runs.
pub fn agent_command(id: &str, zenoh: &[String], extra: &[&str]) -> Command {
    let mut c = Command::new(bin("agent"));
    c.args(["run", "--robot-id", id]).args(zenoh);
    c.args(["--camera-decimation", "4"]);
    let mut scenario = "object2_carpet";
    let mut rest = Vec::new();
    let mut it = extra.iter();
    while let Some(a) = it.next() {
        match (*a, it.clone().next()) {
            ("--scenario", Some(name)) => {
                scenario = name;
                it.next();
            }
            _ => rest.push(*a),
        }
    }
    // A file given as it is; a built-in's object moved within reach.
    if scenario.ends_with(".toml") {
        c.arg("--scenario").arg(scenario);
    } else {
        c.arg("--scenario").arg(scenario_within_reach(scenario, id));
    }
    c.args(rest);
    c
}

/// Built-in scenario `name` (agent/scenarios/NAME.toml) with its object's centre moved to
/// (0.42, 0.05) m, where the front-left leg reaches it with no body posing, written to a file
/// for robot `id`. At the Table 1 placements the push needs posing or stepping and the planner
/// refuses it; these tests are about the fleet around a push.
pub fn scenario_within_reach(name: &str, id: &str) -> PathBuf {
    let text = std::fs::read_to_string(workspace_root().join(format!("agent/scenarios/{name}.toml")))
        .expect("a built-in scenario file");
    let moved: String = text
        .lines()
        .map(|l| if l.starts_with("centre_m = ") { "centre_m = [0.42, 0.05]".to_string() } else { l.to_string() })
        .collect::<Vec<_>>()
        .join("\n");
    let dir = std::env::temp_dir().join(format!("legi-fleet-scenarios-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join(format!("{id}-{name}.toml"));
    std::fs::write(&path, moved).expect("write the scenario");
    path
}

/// The operator CLI connected to the router, as `operator`.
pub fn cli_command(router_port: u16, operator: &str, args: &[&str]) -> Command {
    let mut c = Command::new(bin("operator-cli"));
    c.args(["--connect", &endpoint(router_port), "--operator", operator]);
    c.args(args);
    c
}

pub struct CliResult {
    pub code: i32,
    pub stdout: String,
    pub stderr: String,
}

impl CliResult {
    pub fn json(&self) -> serde_json::Value {
        serde_json::from_str(self.stdout.trim())
            .unwrap_or_else(|e| panic!("CLI stdout is not JSON ({e}): {:?}", self.stdout))
    }
}

pub fn cli(router_port: u16, operator: &str, args: &[&str]) -> CliResult {
    let out: Output = cli_command(router_port, operator, args).stdin(Stdio::null()).output().expect("run operator-cli");
    CliResult {
        code: out.status.code().unwrap_or(-1),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    }
}

/// Polls `f` until it gives Some, or panics with `what` after `limit`.
pub fn wait_for<T>(what: &str, limit: Duration, mut f: impl FnMut() -> Option<T>) -> T {
    let start = Instant::now();
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(start.elapsed() < limit, "timed out after {limit:?} waiting for {what}");
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// `robots --json` as (id -> status JSON).
pub fn robots(router_port: u16) -> Vec<(String, serde_json::Value)> {
    let r = cli(router_port, "test", &["--json", "robots"]);
    if r.code != 0 {
        return Vec::new();
    }
    r.json()
        .as_array()
        .map(|a| a.iter().filter_map(|x| Some((x["robot"].as_str()?.to_string(), x["status"].clone()))).collect())
        .unwrap_or_default()
}

pub fn state_of(router_port: u16, robot: &str) -> Option<String> {
    robots(router_port)
        .into_iter()
        .find(|(id, _)| id == robot)
        .and_then(|(_, s)| s["state"].as_str().map(str::to_owned))
}

/// A TCP proxy on 127.0.0.1 in front of `target` that can be switched to drop every byte in
/// both directions while keeping its connections open: a network that goes silent, as a
/// lost radio link does, without any connection closing.
pub struct Blackhole {
    pub port: u16,
    dropping: Arc<std::sync::atomic::AtomicBool>,
}

impl Blackhole {
    pub fn start(target: u16) -> Blackhole {
        use std::sync::atomic::{AtomicBool, Ordering};
        let listener = std::net::TcpListener::bind("127.0.0.1:0").expect("bind the proxy");
        let port = listener.local_addr().expect("proxy address").port();
        let dropping = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&dropping);
        std::thread::spawn(move || {
            for inbound in listener.incoming().map_while(Result::ok) {
                let Ok(outbound) = std::net::TcpStream::connect(("127.0.0.1", target)) else { continue };
                for (from, to) in [(&inbound, &outbound), (&outbound, &inbound)] {
                    let (Ok(mut from), Ok(mut to)) = (from.try_clone(), to.try_clone()) else { continue };
                    let flag = Arc::clone(&flag);
                    std::thread::spawn(move || {
                        use std::io::{Read, Write};
                        let mut buf = [0u8; 16384];
                        while let Ok(n) = from.read(&mut buf) {
                            if n == 0 {
                                break;
                            }
                            if !flag.load(Ordering::SeqCst) && to.write_all(&buf[..n]).is_err() {
                                break;
                            }
                        }
                        let _ = to.shutdown(std::net::Shutdown::Both);
                    });
                }
            }
        });
        Blackhole { port, dropping }
    }

    /// Drops (true) or forwards (false) every byte from now on.
    pub fn set_dropping(&self, drop: bool) {
        self.dropping.store(drop, std::sync::atomic::Ordering::SeqCst);
    }
}

/// A Zenoh config file making a process a client that listens nowhere (so it cannot be
/// reached around a proxy in front of its router).
pub fn client_only_config() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("legi-fleet-scenarios-{}", std::process::id()));
    legi_link::write_client_only_config(&dir, "client-only.json5").expect("write the client-only config")
}
