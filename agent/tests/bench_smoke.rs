//! The benchmark commands run and report what they measured (tiny runs: figures here prove
//! nothing about speed, which `agent bench` in release measures; this checks the reports).

use std::process::Command;

fn agent_json(args: &[&str]) -> serde_json::Value {
    let out = Command::new(env!("CARGO_BIN_EXE_agent")).args(args).output().expect("run agent");
    assert!(out.status.success(), "agent {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("agent {args:?} printed no JSON ({e}): {}", String::from_utf8_lossy(&out.stdout)))
}

#[test]
fn bench_plan_reports_every_case_and_the_monitor_tick() {
    let r = agent_json(&["bench", "plan", "--runs", "3", "--tick-batches", "2", "--json"]);
    let cases = r["plan"].as_array().expect("plan cases");
    assert!(cases.len() >= 6, "{r}");
    for c in cases {
        let median = c["total_us"]["median"].as_f64().unwrap_or(f64::NAN);
        assert!(median > 0.0 && median.is_finite(), "{c}");
        assert!(c["samples"].as_u64().unwrap_or(0) > 0 && c["ik_solves"].as_u64().unwrap_or(0) > 0, "{c}");
    }
    let paper = cases
        .iter()
        .find(|c| c["behaviour"] == "push_aside" && c["object"].as_str().is_some_and(|o| o.contains("box")))
        .expect("the paper's case");
    assert_eq!(paper["accepted"], true, "{paper}");
    assert_eq!(paper["samples"], 901);
}

#[test]
fn bench_viz_reports_each_sink_against_logging_off() {
    let r = agent_json(&["bench", "viz", "--repeats", "1", "--frames", "2", "--unpaced", "--json"]);
    let modes = r["modes"].as_array().expect("modes");
    let names: Vec<&str> = modes.iter().filter_map(|m| m["mode"].as_str()).collect();
    assert_eq!(names, ["off", "save", "serve"]);
    assert_eq!(modes[0]["messages_sent"], 0, "off logs nothing");
    let ticks = r["ticks_per_repeat"].as_u64().unwrap_or(0);
    assert!(ticks > 100, "{r}");
    for m in &modes[1..] {
        // Every frame and every tick was handed over, none dropped.
        assert!(m["messages_sent"].as_u64().unwrap_or(0) >= ticks + 2, "{m}");
        assert_eq!(m["messages_dropped"], 0, "{m}");
        for k in [
            "tick_ms_median",
            "tick_cpu_ms_median",
            "tick_handoff_ms_median",
            "frame_ms_median",
            "tick_cost_pct",
            "perception_cost_pct",
        ] {
            assert!(m[k].as_f64().is_some_and(f64::is_finite), "{k} in {m}");
        }
        assert!(m["logging_cpu_ms_per_repeat"].as_f64().is_some_and(|c| c > 0.0), "the logging threads did work: {m}");
    }
}
