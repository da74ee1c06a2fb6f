//! Crate-level plan-generation benchmark: the cases of `agent bench plan` (both time them
//! with `legi_legipulation::time_plans`) without building the agent binary, which pulls in
//! rerun and zenoh. Per case, after one warm-up run: median (p10, p90) of the whole plan and
//! the median of each stage, over RUNS plans. FILTER keeps the cases whose
//! "behaviour object" contains it (e.g. "push_aside paper box" to profile one case).
//!
//! `cargo run --release -p legi-legipulation --example plan_bench -- [RUNS [FILTER]]`

use legi_core::Clock;
use legi_kinematics::RobotModel;
use legi_legipulation::{paper_cases, time_plans, Behaviour, PlanConfig, Planner};
use std::time::Instant;

struct WallClock(Instant);

impl Clock for WallClock {
    fn now(&self) -> f64 {
        self.0.elapsed().as_secs_f64()
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let runs: usize = match args.next() {
        Some(s) => s.parse()?,
        None => 50,
    };
    let filter = args.next().unwrap_or_default();
    let model = RobotModel::bullet();
    let planner = Planner::new(&model, PlanConfig::default())?;
    let clock = WallClock(Instant::now());
    println!(
        "plan_bench ({runs} runs each, {}); times in ms",
        if cfg!(debug_assertions) { "debug" } else { "release" }
    );
    println!(
        "  {:<16} {:<26} {:>7} {:>7} {:>7}  {:>8} {:>7} {:>7}  {:>7} {:>8}  result",
        "behaviour", "object", "median", "p10", "p90", "sampling", "checks", "effort", "samples", "IK it/s"
    );
    for case in paper_cases().into_iter().filter(|c| format!("{} {}", c.behaviour, c.object).contains(&filter)) {
        let behaviour = Behaviour::builtin(case.behaviour)?;
        let t = time_plans(&planner, &behaviour, case.object, runs, || case.target.clone(), &clock)?;
        println!(
            "  {:<16} {:<26} {:>7.3} {:>7.3} {:>7.3}  {:>8.3} {:>7.3} {:>7.3}  {:>7} {:>8.2}  {} ({} clamped; {} IK solves){}",
            t.behaviour,
            t.object,
            t.total_us.median / 1e3,
            t.total_us.p10 / 1e3,
            t.total_us.p90 / 1e3,
            t.sampling_us / 1e3,
            t.checks_us / 1e3,
            t.effort_us / 1e3,
            t.samples,
            t.ik_iterations as f64 / t.ik_solves.max(1) as f64,
            if t.accepted { "accepted" } else { "rejected" },
            t.clamped,
            t.ik_solves,
            if t.failed_checks.is_empty() { String::new() } else { format!(": {}", t.failed_checks.join(", ")) }
        );
    }
    Ok(())
}
