//! Crate-level plan-generation benchmark: the cases of `agent bench plan` without building
//! the agent binary (which pulls in rerun and zenoh). Per case, after one warm-up run:
//! median (p10, p90) of the whole plan and median of each stage, over RUNS plans.
//!
//! `cargo run --release -p legi-legipulation --example plan_bench -- [RUNS]`

use legi_core::Clock;
use legi_kinematics::RobotModel;
use legi_legipulation::{Behaviour, ObstacleTarget, PlanConfig, PlanProfile, Planner, StartJoints};
use std::hint::black_box;
use std::time::Instant;

struct WallClock(Instant);

impl Clock for WallClock {
    fn now(&self) -> f64 {
        self.0.elapsed().as_secs_f64()
    }
}

/// (median, p10, p90)
fn quantiles(mut v: Vec<f64>) -> (f64, f64, f64) {
    v.sort_by(|a, b| a.total_cmp(b));
    let q = |f: f64| v[((v.len() - 1) as f64 * f).round() as usize];
    (q(0.5), q(0.1), q(0.9))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let runs: usize = match std::env::args().nth(1) {
        Some(s) => s.parse()?,
        None => 50,
    };
    let runs = runs.max(3);
    let model = RobotModel::bullet();
    let planner = Planner::new(&model, PlanConfig::default())?;
    let stance = StartJoints::stance(&model);
    let clock = WallClock(Instant::now());
    let cases = [
        ("push_aside", "box (Object 2)", ObstacleTarget::paper_box()),
        ("push_aside", "cylinder (Object 1)", ObstacleTarget::paper_cylinder()),
        ("push_aside_near", "box (Object 2)", ObstacleTarget::paper_box()),
        ("push_aside_near", "cylinder (Object 1)", ObstacleTarget::paper_cylinder()),
        ("push_aside_free", "cylinder (Object 1)", ObstacleTarget::paper_cylinder()),
        ("dual_push", "box (Object 2)", ObstacleTarget::paper_box()),
    ];
    println!("plan_bench ({runs} runs each, {}); times in ms", if cfg!(debug_assertions) { "debug" } else { "release" });
    println!(
        "  {:<16} {:<20} {:>7} {:>7} {:>7}  {:>8} {:>7} {:>7}  {:>7} {:>8}  result",
        "behaviour", "object", "median", "p10", "p90", "sampling", "checks", "effort", "samples", "IK it/s"
    );
    for (name, object, target) in cases {
        let behaviour = Behaviour::builtin(name)?;
        let (plan, profile) = planner.plan_timed(&behaviour, Some(&target), &stance, &[], &clock)?;
        let mut profiles: Vec<PlanProfile> = Vec::with_capacity(runs);
        for _ in 0..runs {
            let (p, prof) = planner.plan_timed(black_box(&behaviour), black_box(Some(&target)), &stance, &[], &clock)?;
            profiles.push(prof);
            black_box(p);
        }
        let (m, p10, p90) = quantiles(profiles.iter().map(|p| p.total_us).collect());
        let stage = |i: usize| quantiles(profiles.iter().map(|p| p.stages_us()[i]).collect()).0;
        let samples: usize = plan.legs.iter().map(|l| l.samples.len()).sum();
        let clamped: usize = plan.legs.iter().flat_map(|l| &l.samples).filter(|s| s.clamped).count();
        let failed: Vec<String> = plan.failed_checks().map(|c| c.name.clone()).collect();
        println!(
            "  {name:<16} {object:<20} {:>7.3} {:>7.3} {:>7.3}  {:>8.3} {:>7.3} {:>7.3}  {:>7} {:>8.2}  {} ({clamped} clamped; {} IK solves){}",
            m / 1e3,
            p10 / 1e3,
            p90 / 1e3,
            stage(0) / 1e3,
            stage(1) / 1e3,
            stage(2) / 1e3,
            samples,
            profile.ik_iterations as f64 / profile.ik_solves.max(1) as f64,
            if plan.accepted { "accepted" } else { "rejected" },
            profile.ik_solves,
            if failed.is_empty() { String::new() } else { format!(": {}", failed.join(", ")) }
        );
    }
    Ok(())
}
