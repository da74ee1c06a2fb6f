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
    let out = agent()
        .args(["experiment", "--trials", "2", "--scenarios", "object2_carpet,immovable_box", "--json", "--out"])
        .arg(&out_dir)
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
    assert_eq!(immovable["successes"], 2, "an overload handled with the leg back at stance counts as success");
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
    std::fs::remove_dir_all(&out_dir).ok();
}

#[test]
fn supervised_run_without_an_operator_moves_nothing() {
    let out = agent()
        .args(["sim", "--mode", "supervised", "--no-rerun", "--json"])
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
fn bad_scenario_file_is_a_clear_error() {
    let path = std::env::temp_dir().join(format!("legi-bad-{}.toml", std::process::id()));
    std::fs::write(&path, "name = \"x\"\nsurface = \"lava\"\n").expect("write");
    let out = agent().args(["sim", "--no-rerun", "--scenario"]).arg(&path).output().expect("run agent sim");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("scenario") && err.contains(&path.display().to_string()), "{err}");
    std::fs::remove_file(&path).ok();
}
