//! The main job end to end, as a user runs it: `agent sim` writes a Rerun recording, and the
//! official Python reader (rerun-sdk, a reader no one here wrote) finds every documented
//! entity with the counts and time ranges the run reported.

use crate::free_port;
use std::path::PathBuf;
use std::process::Command;

fn python() -> String {
    std::env::var("LEGI_PYTHON").unwrap_or_else(|_| "python3".to_string())
}

fn python_has_rerun() -> bool {
    Command::new(python())
        .args(["-c", "import rerun, rerun.experimental"])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false)
}

/// False (after saying so) only when the reader is missing and LEGI_SKIP_PYTHON is set; a
/// missing reader otherwise fails the test with what to install.
fn rerun_reader_available() -> bool {
    if python_has_rerun() {
        return true;
    }
    if std::env::var_os("LEGI_SKIP_PYTHON").is_some() {
        eprintln!("SKIPPED: Python rerun-sdk not installed and LEGI_SKIP_PYTHON is set");
        return false;
    }
    panic!("Python rerun-sdk is missing: pip install -r tests/python/requirements.txt (or set LEGI_SKIP_PYTHON=1)");
}

fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

#[test]
fn sim_recording_has_every_documented_entity() {
    if !rerun_reader_available() {
        return;
    }
    let dir = std::env::temp_dir().join(format!("legi-rec-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let rrd = dir.join("run.rrd");
    let out = Command::new(env!("CARGO_BIN_EXE_agent"))
        .args(["sim", "--json", "--rerun"])
        .arg(format!("save:{}", rrd.display()))
        .arg("--scenario")
        .arg(crate::scenario_within_reach("object2_carpet", [0.42, 0.05]))
        .output()
        .expect("run agent sim");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let result: serde_json::Value = serde_json::from_str(&stdout).unwrap_or_else(|e| {
        panic!("agent sim --json printed no JSON ({e}): {stdout}\n{}", String::from_utf8_lossy(&out.stderr))
    });
    assert!(result["detected"].as_bool().unwrap_or(false), "the simulated camera's frame has the box: {result}");
    let ticks = result["mission_ticks"].as_u64().expect("mission_ticks") as i64;
    let sim_time = result["sim_time_s"].as_f64().expect("sim_time_s");
    assert!(ticks > 100, "a push and a return take seconds at 100 Hz: {ticks}");

    let summary = Command::new(python())
        .arg(workspace_root().join("tests/python/rrd_summary.py"))
        .arg(&rrd)
        .output()
        .expect("run python");
    assert!(
        summary.status.success(),
        "rerun-sdk could not read the file: {}",
        String::from_utf8_lossy(&summary.stderr)
    );
    let s: serde_json::Value = serde_json::from_slice(&summary.stdout).expect("summary JSON");
    assert_eq!(s["recordings"], 1);
    assert_eq!(s["blueprints"], 1, "the layout is sent with the recording");
    let entities = &s["entities"];
    let rows = |path: &str| -> i64 {
        entities
            .get(path)
            .and_then(|e| e["rows"].as_i64())
            .unwrap_or_else(|| panic!("entity {path} missing; have {entities}"))
    };
    // Once per camera frame (one frame per mission).
    for e in [
        "camera",
        "perception/raw",
        "perception/voxels",
        "perception/ground",
        "perception/clusters",
        "perception/obstacle/aabb",
        "perception/obstacle/obb",
        "perception/key_points",
    ] {
        assert!(rows(&format!("/robot1/{e}")) >= 1, "{e}");
    }
    // Once per plan (one per attempt: the second look re-plans): the push-aside's two segments
    // and their points.
    let plans = result["attempts"].as_u64().unwrap_or(0);
    assert!(plans >= 1, "{result}");
    for e in ["plan/segment_0", "plan/segment_1", "plan/control_points", "plan/desired_points", "plan/orientation"] {
        assert_eq!(rows(&format!("/robot1/{e}")) as u64, plans, "{e}");
    }
    // Once per control tick.
    for e in
        ["robot/legs", "robot/tip_commanded", "robot/tip_actual", "effort/limits/threshold", "effort/limits/-shutdown"]
    {
        assert_eq!(rows(&format!("/robot1/{e}")), ticks, "{e}");
    }
    // The body is rigid in base_footprint: logged once, static (on no timeline).
    assert_eq!(rows("/robot1/robot/body"), 1);
    assert!(entities["/robot1/robot/body"]["t_min"].is_null(), "static: {}", entities["/robot1/robot/body"]);
    // The manipulating leg's joints, for the ticks it was off the floor: at least a push's
    // approach and sweep (4 s at 100 Hz), not the ticks it stood (a walk lifts it briefly).
    for j in ["coxa", "coxat", "femur", "tibia", "tarsus"] {
        let n = rows(&format!("/robot1/effort/AL/{j}"));
        assert!(n >= 400 && n < ticks, "effort/AL/{j}: {n} of {ticks}");
    }
    assert!(rows("/robot1/events") >= 3, "executing, back at stance, verdict");
    // Geometry in base_footprint (x forward, z up, floor at 0), whichever thread computed it.
    let range = |path: &str| -> ([f64; 3], [f64; 3]) {
        let e = &entities[path];
        let v = |k: &str| -> [f64; 3] {
            let a = e[k].as_array().unwrap_or_else(|| panic!("{path} has no {k}: {e}"));
            [0, 1, 2].map(|i| a[i].as_f64().unwrap_or(f64::NAN))
        };
        (v("xyz_min"), v("xyz_max"))
    };
    let (lo, hi) = range("/robot1/perception/raw");
    assert!(
        lo[0] > 0.1 && lo[2] > -0.05 && hi[2] < 0.5,
        "raw cloud ahead of the robot, floor to box top: {lo:?}..{hi:?}"
    );
    let (lo, hi) = range("/robot1/robot/legs");
    assert!(lo[2].abs() < 0.01 && hi[2] < 0.5, "legs from the floor (standing tips) up: {lo:?}..{hi:?}");
    let (lo, hi) = range("/robot1/robot/body");
    assert!(lo[2] > 0.15 && hi[2] < 0.35, "body box around the 0.25 m clearance: {lo:?}..{hi:?}");
    let (lo, _) = range("/robot1/robot/tip_actual");
    assert!(lo[2] > -0.01, "the manipulating tip never below the floor: {lo:?}");
    // Time ranges on the robot's own clock.
    let legs = &entities["/robot1/robot/legs"];
    let (t0, t1) = (legs["t_min"].as_f64().unwrap_or(-1.0), legs["t_max"].as_f64().unwrap_or(-1.0));
    assert!(t0 > 0.0 && t1 > t0 && t1 <= sim_time + 1e-6, "ticks span ({t0}, {t1}) within {sim_time} s");
    assert!(((t1 - t0) - (ticks - 1) as f64 * 0.01).abs() < 0.02, "one tick per 10 ms: {t0}..{t1} for {ticks}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn sigterm_mid_push_returns_to_stance_and_leaves_a_complete_recording() {
    if !rerun_reader_available() {
        return;
    }
    let dir = std::env::temp_dir().join(format!("legi-sig-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let rrd = dir.join("run.rrd");
    // Paced to the wall clock, the push is under way about 2 s in.
    let child = Command::new(env!("CARGO_BIN_EXE_agent"))
        .args(["sim", "--realtime", "--json", "--rerun"])
        .arg(format!("save:{}", rrd.display()))
        .arg("--scenario")
        .arg(crate::scenario_within_reach("object2_carpet", [0.42, 0.05]))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start agent sim");
    std::thread::sleep(std::time::Duration::from_millis(2500));
    let killed = Command::new("kill").args(["-TERM", &child.id().to_string()]).status().expect("kill");
    assert!(killed.success());
    let out = child.wait_with_output().expect("agent sim ends");
    let r: serde_json::Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("no JSON after SIGTERM ({e}): {}", String::from_utf8_lossy(&out.stderr)));
    assert_eq!(r["outcome"]["outcome"], "stopped", "{r}");
    assert_eq!(r["returned_to_stance"], true, "{r}");
    let ticks = r["mission_ticks"].as_i64().expect("mission_ticks");
    let summary = Command::new(python())
        .arg(workspace_root().join("tests/python/rrd_summary.py"))
        .arg(&rrd)
        .output()
        .expect("run python");
    assert!(summary.status.success(), "unreadable after SIGTERM: {}", String::from_utf8_lossy(&summary.stderr));
    let s: serde_json::Value = serde_json::from_slice(&summary.stdout).expect("summary JSON");
    assert_eq!(
        s["entities"]["/robot1/robot/legs"]["rows"].as_i64(),
        Some(ticks),
        "every tick up to the end is in the file"
    );
    assert!(s["entities"]["/robot1/events"]["rows"].as_i64().unwrap_or(0) >= 3, "stop and verdict logged");
    std::fs::remove_dir_all(&dir).ok();
}

/// The Rerun CLI that ships with the Python rerun-sdk, receiving a gRPC stream into a file.
/// In a process group of its own: `python -m rerun` runs the real binary as a child and does
/// not pass signals on, and a test run from a background shell inherits SIGINT as ignored, so
/// it is stopped by `stop_rerun_cli`, not by a signal it may never act on.
fn rerun_cli(args: &[String]) -> std::process::Child {
    use std::os::unix::process::CommandExt;
    Command::new(python())
        .args(["-m", "rerun"])
        .args(args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .process_group(0)
        .spawn()
        .expect("start python -m rerun")
}

/// Ends a `rerun_cli` (the wrapper and the binary it started).
fn stop_rerun_cli(child: &mut std::process::Child) {
    // The group's leader is our child; a group already gone has nothing to receive it.
    let _gone =
        rustix::process::kill_process_group(rustix::process::Pid::from_child(child), rustix::process::Signal::KILL);
    let _ = child.wait();
}

/// The file's summary once `path` has `want` rows (the receiving CLI writes as data arrives),
/// or whatever it has after `secs`.
fn summary_when(rrd: &std::path::Path, path: &str, want: i64, secs: u64) -> serde_json::Value {
    let start = std::time::Instant::now();
    loop {
        let out = Command::new(python()).arg(workspace_root().join("tests/python/rrd_summary.py")).arg(rrd).output();
        if let Some(s) = out
            .ok()
            .filter(|o| o.status.success())
            .and_then(|o| serde_json::from_slice::<serde_json::Value>(&o.stdout).ok())
        {
            if rows(&s, path) >= want || start.elapsed().as_secs() >= secs {
                return s;
            }
        } else if start.elapsed().as_secs() >= secs {
            return summary_of(rrd);
        }
        std::thread::sleep(std::time::Duration::from_millis(200));
    }
}

fn summary_of(rrd: &std::path::Path) -> serde_json::Value {
    let summary = Command::new(python())
        .arg(workspace_root().join("tests/python/rrd_summary.py"))
        .arg(rrd)
        .output()
        .expect("run python");
    assert!(
        summary.status.success(),
        "rerun-sdk could not read {}: {}",
        rrd.display(),
        String::from_utf8_lossy(&summary.stderr)
    );
    serde_json::from_slice(&summary.stdout).expect("summary JSON")
}

fn rows(s: &serde_json::Value, path: &str) -> i64 {
    s["entities"].get(path).and_then(|e| e["rows"].as_i64()).unwrap_or(0)
}

fn wait_listening(port: u16) {
    let start = std::time::Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(start.elapsed().as_secs() < 60, "nothing listens on {port}");
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
}

#[test]
fn connect_sink_streams_the_run_to_a_viewer_with_the_depth_image() {
    if !rerun_reader_available() {
        return;
    }
    let dir = std::env::temp_dir().join(format!("legi-connect-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let rrd = dir.join("received.rrd");
    let port = free_port();
    // A Rerun server on loopback standing in for a remote viewer, saving what it receives.
    let mut server = rerun_cli(&[
        "--bind".into(),
        "127.0.0.1".into(),
        "--port".into(),
        port.to_string(),
        "--save".into(),
        rrd.display().to_string(),
    ]);
    wait_listening(port);
    let out = Command::new(env!("CARGO_BIN_EXE_agent"))
        // One push from the stance and a refused second look (stepping off): the stream is the
        // subject, and a minute of walking would only lengthen it.
        .args(["sim", "--json", "--no-stepping", "--rerun-depth", "--rerun"])
        .arg(format!("connect:rerun+http://127.0.0.1:{port}/proxy"))
        .arg("--scenario")
        .arg(crate::scenario_within_reach("object2_carpet", [0.42, 0.05]))
        .output()
        .expect("run agent sim");
    let result: serde_json::Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("no JSON ({e}): {}", String::from_utf8_lossy(&out.stderr)));
    let ticks = result["mission_ticks"].as_i64().expect("mission_ticks");
    let s = summary_when(&rrd, "/robot1/robot/legs", ticks, 30);
    stop_rerun_cli(&mut server);
    assert_eq!(rows(&s, "/robot1/robot/legs"), ticks, "every tick streamed: {s}");
    assert!(rows(&s, "/robot1/camera/depth") >= 1, "the depth image was asked for: {s}");
    assert!(rows(&s, "/robot1/perception/key_points") >= 1);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn serve_sink_lets_a_viewer_attach_while_the_robot_runs() {
    if !rerun_reader_available() {
        return;
    }
    let dir = std::env::temp_dir().join(format!("legi-serve-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let rrd = dir.join("attached.rrd");
    let port = free_port();
    let agent = Command::new(env!("CARGO_BIN_EXE_agent"))
        // Paced to the wall clock: stepping off keeps the run to one push from the stance.
        .args(["sim", "--json", "--realtime", "--no-stepping", "--rerun"])
        .arg(format!("serve:{port},64MB"))
        .arg("--scenario")
        .arg(crate::scenario_within_reach("object2_carpet", [0.42, 0.05]))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start agent sim");
    wait_listening(port);
    // A viewer attaching to the robot; it saves and stops when the robot's stream ends. Its
    // own server goes on a free loopback port, out of everyone's way.
    let mut viewer = rerun_cli(&[
        format!("rerun+http://127.0.0.1:{port}/proxy"),
        "--save".into(),
        rrd.display().to_string(),
        "--bind".into(),
        "127.0.0.1".into(),
        "--port".into(),
        free_port().to_string(),
    ]);
    let out = agent.wait_with_output().expect("agent sim");
    let result: serde_json::Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("no JSON ({e}): {}", String::from_utf8_lossy(&out.stderr)));
    let ticks = result["mission_ticks"].as_i64().expect("mission_ticks");
    let s = summary_when(&rrd, "/robot1/robot/legs", ticks, 30);
    stop_rerun_cli(&mut viewer);
    assert_eq!(rows(&s, "/robot1/robot/legs"), ticks, "the late viewer got every tick from the server's buffer: {s}");
    assert!(rows(&s, "/robot1/camera") >= 1);
    assert_eq!(rows(&s, "/robot1/camera/depth"), 0, "no depth image unless asked for");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn agent_run_records_under_its_robot_id() {
    if !rerun_reader_available() {
        return;
    }
    let dir = std::env::temp_dir().join(format!("legi-run-rec-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let rrd = dir.join("run.rrd");
    // Alone on loopback (no router, nobody to meet), as fast as the simulation goes, for 8 s of
    // robot time: long enough for an autonomous push and the return to stance.
    let out = Command::new(env!("CARGO_BIN_EXE_agent"))
        .args(["run", "--robot-id", "rec-7", "--mode", "autonomous", "--no-realtime", "--duration", "8"])
        .arg("--scenario")
        .arg(crate::scenario_within_reach("object2_carpet", [0.42, 0.05]))
        .args(["--camera-decimation", "2", "--rerun"])
        .arg(format!("save:{}", rrd.display()))
        .output()
        .expect("run agent run");
    assert!(out.status.success(), "agent run failed: {}", String::from_utf8_lossy(&out.stderr));
    let s = summary_of(&rrd);
    for e in ["camera", "perception/voxels", "perception/key_points", "plan/segment_0", "robot/legs", "events"] {
        assert!(rows(&s, &format!("/rec-7/{e}")) >= 1, "/rec-7/{e} missing: {s}");
    }
    assert!(rows(&s, "/rec-7/robot/legs") > 100, "a push's ticks: {s}");
    assert_eq!(rows(&s, "/robot1/robot/legs"), 0, "nothing under another robot's id");
    let _ = std::fs::remove_dir_all(&dir);
}

fn texts(s: &serde_json::Value, path: &str) -> Vec<String> {
    s["entities"][path]["texts"]
        .as_array()
        .map(|a| a.iter().filter_map(|t| t.as_str().map(str::to_string)).collect())
        .unwrap_or_default()
}

#[test]
fn a_rejected_plan_and_an_overload_are_shown_where_and_when_they_happened() {
    if !rerun_reader_available() {
        return;
    }
    let dir = std::env::temp_dir().join(format!("legi-rec-fail-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let sim = |scenario: &str, rrd: &std::path::Path, extra: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_agent"))
            .args(["sim", "--scenario", scenario, "--rerun"])
            .arg(format!("save:{}", rrd.display()))
            .args(extra)
            .output()
            .expect("run agent sim");
        assert!(out.status.code().is_some_and(|c| c <= 1), "{scenario}: {}", String::from_utf8_lossy(&out.stderr));
        summary_of(rrd)
    };

    // Object 1 from the stance (stepping off): the plan fails its reach and body-collision
    // checks; the recording marks where.
    let s = sim("object1_carpet", &dir.join("o1.rrd"), &["--no-stepping"]);
    assert_eq!(rows(&s, "/robot1/plan/failed_checks"), 1, "{s}");
    assert_eq!(texts(&s, "/robot1/plan/failed_checks"), ["contact_reach", "collision_body"]);
    let at = &s["entities"]["/robot1/plan/failed_checks"]["xyz_min"];
    let x = at[0].as_f64().unwrap_or(f64::NAN);
    assert!((0.2..0.6).contains(&x), "the failure is marked on the leg's path ahead of the body: {at}");
    assert!(texts(&s, "/robot1/events").iter().any(|t| t.contains("rejected: contact_reach")), "{s}");
    let t_fail = s["entities"]["/robot1/plan/failed_checks"]["t_min"].as_f64();
    assert!(
        t_fail.is_some() && t_fail == s["entities"]["/robot1/events"]["t_min"].as_f64(),
        "marked when the plan was refused: {s}"
    );
    assert_eq!(rows(&s, "/robot1/robot/legs"), 0, "a rejected plan never moves a leg");

    // The immovable box: the push overloads AL, the monitor abandons it, and the effort series
    // shows the crossing against the threshold line.
    let fixed = crate::scenario_within_reach("immovable_box", [0.42, 0.05]);
    let s = sim(&fixed.display().to_string(), &dir.join("imm.rrd"), &[]);
    let ev = texts(&s, "/robot1/events");
    assert!(ev.iter().any(|t| t.starts_with("overload: AL")), "{ev:?}");
    assert!(ev.iter().any(|t| t.contains("back at stance")), "{ev:?}");
    let peak = ["coxa", "coxat", "femur", "tibia", "tarsus"]
        .iter()
        .map(|j| {
            let e = &s["entities"][format!("/robot1/effort/AL/{j}")];
            e["scalar_min"].as_f64().unwrap_or(0.0).abs().max(e["scalar_max"].as_f64().unwrap_or(0.0).abs())
        })
        .fold(0.0, f64::max);
    assert!((3200.0..3500.0).contains(&peak), "peak |effort| {peak} mA: over the threshold, under shutdown");
    assert_eq!(s["entities"]["/robot1/effort/limits/threshold"]["scalar_max"].as_f64(), Some(3200.0));
    assert_eq!(s["entities"]["/robot1/effort/limits/-shutdown"]["scalar_min"].as_f64(), Some(-3500.0));

    // The main job: the robot walks to stand-offs to the right; the recording has the
    // footholds of every walking plan and the robot's transform while its body moves.
    let s = sim("object2_carpet", &dir.join("walk.rrd"), &[]);
    assert!(rows(&s, "/robot1/plan/footholds") >= 1, "{s}");
    let lo = s["entities"]["/robot1/plan/footholds"]["xyz_min"][1].as_f64().unwrap_or(0.0);
    assert!(lo < -0.38, "the right feet step out to the right: lowest y {lo}");
    assert!(rows(&s, "/robot1/robot") > 100, "the body's pose while it walks: {s}");
    std::fs::remove_dir_all(&dir).ok();
}
