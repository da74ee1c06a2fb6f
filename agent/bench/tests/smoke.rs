//! The benchmark commands run and report what they measured (tiny runs: figures here prove
//! nothing about speed, which `legi-bench` in release measures; this checks the reports).

use std::process::Command;

// cfg(test) marks it test code for clippy (clippy.toml), like the tests that call it.
#[cfg(test)]
fn bench_json(args: &[&str]) -> serde_json::Value {
    let out = Command::new(env!("CARGO_BIN_EXE_legi-bench")).args(args).output().expect("run legi-bench");
    assert!(out.status.success(), "legi-bench {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!("legi-bench {args:?} printed no JSON ({e}): {}", String::from_utf8_lossy(&out.stdout))
    })
}

#[test]
fn bench_plan_reports_every_case_and_the_monitor_tick() {
    let r = bench_json(&["plan", "--runs", "3", "--tick-batches", "2", "--json"]);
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
    // Key point 5 of the paper's box is out of the Bullet proxy leg's reach: timed, and refused.
    assert_eq!(paper["accepted"], false, "{paper}");
    assert_eq!(paper["failed_checks"][0], "contact_reach", "{paper}");
    assert_eq!(paper["samples"], 901);
}

#[test]
fn bench_viz_reports_each_sink_against_logging_off() {
    let r = bench_json(&["viz", "--repeats", "1", "--frames", "2", "--unpaced", "--json"]);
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

#[test]
fn plan_dump_writes_every_case_and_its_recoveries() {
    let dir = std::env::temp_dir().join(format!("legi-bench-plan-dump-{}", std::process::id()));
    let out = Command::new(env!("CARGO_BIN_EXE_legi-bench")).arg("plan-dump").arg(&dir).output().expect("run");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let names: Vec<String> = std::fs::read_dir(&dir)
        .expect("the dump folder")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    // Six cases and the recoveries from every 40th sample of each leg's motion.
    assert_eq!(names.len(), 91, "{names:?}");
    for case in ["push_aside-box", "push_aside-cylinder", "push_aside_free-cylinder", "dual_push-box"] {
        assert!(names.contains(&format!("{case}.json")), "{case} in {names:?}");
    }
    let plan: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("push_aside-box.json")).expect("read")).expect("JSON");
    assert_eq!(plan["accepted"], false, "refused: key point 5 is out of reach");
    std::fs::remove_dir_all(&dir).expect("clean up");
}

#[test]
fn bench_fleet_says_how_to_build_a_missing_agent() {
    let out = Command::new(env!("CARGO_BIN_EXE_legi-bench"))
        .args(["fleet", "--agent", "/nonexistent/agent", "--json"])
        .output()
        .expect("run legi-bench");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/nonexistent/agent") && err.contains("cargo build -p legi-agent"), "{err}");
}

#[test]
fn bench_soak_injects_faults_and_reports_what_it_measured() {
    // A quarter minute, one robot, the router killed once: the report's shape, not its figures.
    // Exit 1 means a spurious timeout was seen (a loaded test machine can starve a check-in);
    // the report is printed either way.
    let out = Command::new(env!("CARGO_BIN_EXE_legi-bench"))
        .args(["soak", "--minutes", "0.25", "--robots", "1", "--fault-every-s", "6", "--outage-s", "1.5"])
        .args(["--sample-every-s", "2", "--json"])
        .output()
        .expect("run legi-bench");
    assert!(matches!(out.status.code(), Some(0 | 1)), "{}", String::from_utf8_lossy(&out.stderr));
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).expect("a JSON report");
    assert!(r["faults"].as_u64().unwrap_or(0) >= 1, "{r}");
    assert!(r["round_trip"]["check_in"]["samples"].as_u64().unwrap_or(0) > 10, "{r}");
    assert!(
        r["loss_to_stop"]["samples"].as_u64().unwrap_or(0) >= 1,
        "the robot settled when its endpoint lost the router: {r}"
    );
    let names: Vec<&str> = r["resources"].as_array().unwrap().iter().filter_map(|p| p["process"].as_str()).collect();
    assert!(names.contains(&"router") && names.contains(&"soak0"), "{r}");
    assert_eq!(out.status.code() == Some(0), r["spurious_timeouts"] == 0, "{r}");
    // Each spurious settle is listed with what the robot said.
    assert_eq!(r["spurious"].as_array().map(Vec::len), r["spurious_timeouts"].as_u64().map(|n| n as usize), "{r}");
}

/// Python rosbags is there, or the test is skipped because LEGI_SKIP_PYTHON says so (a silent
/// skip would hide a broken install on CI).
#[cfg(test)]
fn python_rosbags() -> bool {
    let ok = Command::new("python3")
        .args(["-c", "import rosbags, numpy"])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    if !ok && std::env::var_os("LEGI_SKIP_PYTHON").is_some() {
        eprintln!("SKIPPED: Python rosbags not installed and LEGI_SKIP_PYTHON is set");
        return false;
    }
    assert!(ok, "Python rosbags missing: pip install -r tests/python/requirements.txt (or set LEGI_SKIP_PYTHON=1)");
    true
}

#[test]
fn bench_perception_times_a_ros2_bags_frame_and_detects_what_the_detector_does() {
    if !python_rosbags() {
        return;
    }
    use legi_perception::{Detector, PerceptionConfig};
    let dir = std::env::temp_dir().join(format!("legi-bench-bag-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    // The simulated D435's first frame of Object 2, through a PCD, into a bag rosbags writes.
    let scenario = legi_sim::Scenario::builtin("object2_carpet").expect("scenario");
    let mut robot = legi_sim::SimRobot::new(legi_kinematics::RobotModel::bullet(), scenario, 7).expect("sim");
    let frame = legi_core::RobotIo::depth_frame(&mut robot).expect("frame");
    let pcd = dir.join("frame.pcd");
    std::fs::write(&pcd, legi_perception::formats::pcd::write_binary(&frame.cloud.to_points(), None))
        .expect("write PCD");
    let bag = dir.join("bag");
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/python/ros2_bag.py");
    let st = Command::new("python3").arg(script).arg(&pcd).arg(&bag).arg("2").status().expect("python3");
    assert!(st.success(), "ros2_bag.py");

    let r = bench_json(&["perception", "--runs", "3", "--warmup", "1", "--json", bag.to_str().expect("path")]);
    let r = &r[0];
    println!("{r}");
    assert_eq!(r["pcl_note"], "skipped: the PCL reference reads PCD files, not bags", "{r}");
    assert_eq!(r["deterministic"], true, "{r}");
    assert!(r["total"]["median_ms"].as_f64().is_some_and(|t| t > 0.0 && t.is_finite()), "{r}");
    // What the detector makes of that frame, from the camera pose bags are read with.
    let config = PerceptionConfig::default();
    let pose = legi_agent::cmd::detect::bag_camera_pose(&config);
    let mut det = Detector::new(config).expect("detector");
    let direct = det.detect(&frame.cloud, &pose, &legi_core::ManualClock::default());
    assert!(direct.outcome.is_ok(), "{:?}", direct.outcome);
    // Through JSON text as the bench's figures came (serde_json reads a float back to within an
    // ulp of what it wrote).
    let via_text = |v: serde_json::Value| -> serde_json::Value { serde_json::from_str(&v.to_string()).expect("JSON") };
    let outcome = via_text(serde_json::to_value(&direct.outcome).expect("JSON"));
    assert_eq!(r["frame"]["outcome"], outcome, "the bag's frame is the simulator's");
    assert_eq!(r["frame"]["counts"], via_text(serde_json::to_value(direct.counts).expect("JSON")));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bench_ros2_decodes_detects_and_carries_a_full_frame_over_loopback() {
    let r = bench_json(&["ros2", "--runs", "2", "--frames", "2", "--json"]);
    assert!(r["payload_bytes"].as_u64().is_some_and(|b| b > 4_000_000), "a 640x480 frame: {r}");
    for k in [
        "decode_in_place_ms",
        "detect_in_place_ms",
        "decode_copy_ms",
        "detect_on_copy_ms",
        "loopback_frame_to_detection_ms",
    ] {
        assert!(r[k]["median"].as_f64().is_some_and(|t| t > 0.0 && t.is_finite()), "{k} in {r}");
    }
    assert!(r["loopback_payload_slices"]["median"].as_f64().is_some_and(|n| n >= 1.0), "{r}");
    assert_eq!(r["loopback_frame_to_detection_ms"]["runs"], 2, "every frame came through: {r}");
}
