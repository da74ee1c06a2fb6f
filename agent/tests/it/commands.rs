//! `agent experiment` and `agent sim` as a user runs them: the paper's table and figures are
//! written, the overload path handles an immovable obstacle without a motor shutdown, and a
//! supervised run without an operator moves nothing.

use std::process::{Command, Stdio};

fn agent() -> Command {
    Command::new(env!("CARGO_BIN_EXE_agent"))
}

#[test]
fn experiment_writes_table_and_figures_and_handles_an_immovable_box() {
    let out_dir = std::env::temp_dir().join(format!("legi-exp-{}", std::process::id()));
    let box_file = crate::scenario_within_reach("object2_carpet", [0.42, 0.05]);
    let fixed_file = crate::scenario_within_reach("immovable_box", [0.42, 0.05]);
    let out = agent()
        .args(["experiment", "--trials", "2", "--json", "--out"])
        .arg(&out_dir)
        .arg("--scenarios")
        .arg(format!("{},{}", box_file.display(), fixed_file.display()))
        .output()
        .expect("run agent experiment");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let rows: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON summary");
    let rows = rows.as_array().expect("one row per scenario");
    assert_eq!(rows.len(), 2);
    let immovable = &rows[1];
    assert_eq!(immovable["scenario"], "immovable_box");
    assert_eq!(immovable["trials"], 2);
    assert_eq!(immovable["overload_aborts"], 2, "the monitor abandons every push: {immovable}");
    assert_eq!(immovable["motor_shutdowns"], 0, "and no motor shuts down: {immovable}");
    assert_eq!(
        immovable["within_attempts"]["k"], 2,
        "an overload handled with the leg back at stance counts as success"
    );
    assert_eq!(immovable["first_attempt"]["k"], 2, "on the first attempt: {immovable}");
    assert_eq!(immovable["attempts_mean"], 1.0, "an overload ends the attempts: {immovable}");
    let moved = &rows[0];
    let looks = moved["judgements"].as_u64().unwrap_or(0);
    assert!(looks >= 2, "a second look after each push: {moved}");
    assert_eq!(moved["judgement_agreed"], looks, "the robot's look matches the ground truth: {moved}");
    assert!(moved["within_attempts"]["high"].as_f64().unwrap_or(0.0) > 0.0, "a Wilson interval: {moved}");
    let peak_coxat = immovable["peak_effort_ma"][1].as_f64().unwrap_or(0.0);
    assert!(peak_coxat > 3200.0 && peak_coxat < 3500.0, "stopped between threshold and shutdown: {peak_coxat}");

    let table = std::fs::read_to_string(out_dir.join("table.md")).expect("table.md");
    assert!(table.contains("| object2_carpet | carpet | 2 |") && table.contains("| immovable_box |"), "{table}");
    let csv = std::fs::read_to_string(out_dir.join("table.csv")).expect("table.csv");
    assert_eq!(csv.lines().count(), 3, "header + 2 scenarios: {csv}");
    let trials = std::fs::read_to_string(out_dir.join("trials.csv")).expect("trials.csv");
    assert_eq!(trials.lines().count(), 5, "header + 4 trials: {trials}");
    for fig in ["figure9_effort.png", "figure12_tip_error.png"] {
        let bytes = std::fs::read(out_dir.join(fig)).unwrap_or_default();
        assert!(bytes.starts_with(b"\x89PNG") && bytes.len() > 10_000, "{fig}: {} bytes", bytes.len());
    }

    // Seeded: the same command one trial at a time gives the same results, bit for bit.
    let again = out_dir.join("again");
    let out = agent()
        .args(["experiment", "--trials", "2", "--jobs", "1", "--json", "--out"])
        .arg(&again)
        .arg("--scenarios")
        .arg(format!("{},{}", box_file.display(), fixed_file.display()))
        .output()
        .expect("run agent experiment again");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for f in ["table.csv", "trials.csv", "table.md"] {
        let a = std::fs::read(out_dir.join(f)).expect("first");
        let b = std::fs::read(again.join(f)).expect("second");
        assert!(a == b, "{f} differs between --jobs 1 and all cores");
    }
    std::fs::remove_dir_all(&out_dir).ok();
}

#[test]
fn supervised_run_without_an_operator_moves_nothing() {
    let out = agent()
        .args(["sim", "--mode", "supervised", "--no-rerun", "--json"])
        .arg("--scenario")
        .arg(crate::scenario_within_reach("object2_carpet", [0.42, 0.05]))
        .stdin(Stdio::null())
        .output()
        .expect("run agent sim");
    let r: serde_json::Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("no JSON ({e}): {}", String::from_utf8_lossy(&out.stderr)));
    assert_eq!(r["outcome"]["outcome"], "not_approved", "{r}");
    assert!(r["object_displacement_m"].as_f64().unwrap_or(1.0) < 1e-3, "nothing pushed: {r}");
    assert_eq!(r["mission_ticks"], 0);
    assert!(!out.status.success(), "the path is still blocked, so the run is not a success");
}

#[test]
fn the_main_job_clears_the_path_at_the_first_attempt() {
    // The README's first command, its default scenario and seed: the centre-read Table 1 box,
    // out of reach from the stance; the robot walks to stand-offs and pushes it in strokes.
    let out = agent().args(["sim", "--no-rerun", "--json"]).output().expect("run agent sim");
    let r: serde_json::Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("no JSON ({e}): {}", String::from_utf8_lossy(&out.stderr)));
    assert!(out.status.success(), "{r}");
    assert_eq!(r["scenario"], "object2_carpet");
    assert_eq!(r["path_clear"], true, "{r}");
    assert_eq!(r["first_attempt_success"], true, "{r}");
    assert_eq!(r["motor_shutdowns"], 0);
    assert_eq!(r["fallen"], false);
    assert_eq!(
        r["judgements"][0]["robot_says_clear"], r["judgements"][0]["truly_clear"],
        "the second look agrees: {r}"
    );
    assert!(r["tip_error_max_m"].as_f64().unwrap_or(1.0) < 0.02, "{r}");
}

#[test]
fn the_second_look_judges_a_partly_seen_box_by_the_points_seen() {
    // Object 3 alone, seed 1: in trial 6 the push leaves the box 6-7 cm beyond the corridor's
    // edge with most of it out of the camera's view, and the box fitted to the strip seen is
    // turned ~25 deg, its corner inside the corridor. Judged on that corner the robot pushed a
    // second time (3.3 cm of tip error under the heavy box); judged on the points seen it stops
    // after one push, the path clear.
    let out_dir = std::env::temp_dir().join(format!("legi-o3-{}", std::process::id()));
    let out = agent()
        .args(["experiment", "--scenarios", "object3_carpet", "--trials", "6", "--json", "--out"])
        .arg(&out_dir)
        .output()
        .expect("run agent experiment");
    std::fs::remove_dir_all(&out_dir).ok();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let rows: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON summary");
    let row = &rows[0];
    assert_eq!(row["attempts_mean"], 1.0, "one push each: {row}");
    assert_eq!(row["judgements"], 6, "{row}");
    assert_eq!(row["judgement_agreed"], 6, "the robot's look matches the ground truth: {row}");
    assert_eq!(row["first_attempt"]["k"], 6, "{row}");
    assert!(row["tip_error_max_m"].as_f64().unwrap_or(1.0) < 0.02, "{row}");
}

#[test]
fn bad_scenario_file_is_a_clear_error() {
    let path = std::env::temp_dir().join(format!("legi-bad-{}.toml", std::process::id()));
    std::fs::write(&path, "name = \"x\"\nsurface = \"lava\"\n").expect("write");
    let out = agent().args(["sim", "--no-rerun", "--scenario"]).arg(&path).output().expect("run agent sim");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("scenario") && err.contains(&path.display().to_string()), "{err}");
    std::fs::remove_file(&path).ok();
}
