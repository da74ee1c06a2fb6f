//! The logging threads (ours and the ones rerun starts) run below the control loop's priority.
//! Alone in its own test binary: it counts the threads the process gains while a logger opens,
//! which another test running alongside would disturb.
#![cfg(target_os = "linux")]

use legi_agent::viz::{log_thread_nice, SinkSpec, Viz, VizMsg};

fn thread_nice() -> i32 {
    rustix::process::getpriority_process(Some(rustix::thread::gettid())).unwrap_or(i32::MIN)
}

/// (name, nice) of every thread of this process, from /proc.
fn threads() -> Vec<(String, i32)> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir("/proc/self/task").into_iter().flatten().flatten() {
        let (Ok(comm), Ok(stat)) =
            (std::fs::read_to_string(entry.path().join("comm")), std::fs::read_to_string(entry.path().join("stat")))
        else {
            continue;
        };
        // Fields after the ")" that closes the name; nice is field 19 of stat(5).
        let Some((_, rest)) = stat.rsplit_once(')') else { continue };
        if let Some(nice) = rest.split_whitespace().nth(16).and_then(|f| f.parse().ok()) {
            out.push((comm.trim().to_string(), nice));
        }
    }
    out
}

#[test]
fn logging_threads_run_below_the_loops_priority() {
    let dir = std::env::temp_dir().join(format!("legi-viz-nice-{}", std::process::id()));
    let model = legi_kinematics::RobotModel::bullet();
    let before = threads().len();
    let caller_before = thread_nice();
    let mut viz = Viz::open(&[SinkSpec::Save(None)], "r1", &dir, "nice.rrd", 16, &model).expect("open");
    viz.send(VizMsg::Event { time: 0.0, level: "INFO", text: "hello".into() });
    let during = threads();
    let caller_nice = thread_nice();
    viz.close();
    let _ = std::fs::remove_dir_all(&dir);
    assert!(during.iter().any(|(n, _)| n == "rerun-log"), "no rerun-log thread in {during:?}");
    assert!(during.len() >= before + 2, "rerun started no thread of its own? {during:?}");
    let low: Vec<_> = during.iter().filter(|(_, n)| *n == log_thread_nice()).collect();
    eprintln!("threads at the logging priority: {low:?}");
    assert_eq!(caller_nice, caller_before, "the caller's priority must not change");
    if caller_before < log_thread_nice() {
        assert_eq!(low.len(), during.len() - before, "every new thread, and only those, runs low: {during:?}");
    } else {
        eprintln!("the test runs at nice {caller_before} already: only checking the new threads are not above it");
        assert!(low.len() >= during.len() - before);
    }
}
