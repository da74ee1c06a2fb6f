//! Micro-benchmarks: one plan per paper case (target to checked, sampled plan, every leg in
//! stance) and one overload-monitor tick, without building the agent. The cases are those of
//! `legi-bench plan` (agent/bench/src/plan/timing.rs, which also reports each stage and the IK
//! work; a library's bench cannot depend on that binary, hence the list again here).
//!
//! `cargo bench -p legi-legipulation --bench plan [-- FILTER]`, e.g. `-- "push_aside/paper box"`.

use criterion::{criterion_group, criterion_main, Criterion};
use legi_core::LegId;
use legi_kinematics::RobotModel;
use legi_legipulation::{Behaviour, ObstacleTarget, OverloadMonitor, PlanConfig, Planner};
use std::hint::black_box;

fn paper_cases() -> [(&'static str, &'static str, ObstacleTarget); 6] {
    let (bx, cyl) = ("paper box", "paper cylinder");
    [
        ("push_aside", bx, ObstacleTarget::paper_box()),
        ("push_aside", cyl, ObstacleTarget::paper_cylinder()),
        ("push_aside_near", bx, ObstacleTarget::paper_box()),
        ("push_aside_near", cyl, ObstacleTarget::paper_cylinder()),
        ("push_aside_free", cyl, ObstacleTarget::paper_cylinder()),
        ("dual_push", bx, ObstacleTarget::paper_box()),
    ]
}

fn plan_generation(c: &mut Criterion) {
    let model = RobotModel::bullet();
    let planner = match Planner::new(&model, PlanConfig::default()) {
        Ok(p) => p,
        Err(e) => return eprintln!("no planner: {e}"),
    };
    let mut group = c.benchmark_group("plan");
    for (name, object, target) in paper_cases() {
        let behaviour = match Behaviour::builtin(name) {
            Ok(b) => b,
            Err(e) => {
                eprintln!("skipped {name}: {e}");
                continue;
            }
        };
        group.bench_function(format!("{name}/{object}"), |b| {
            b.iter(|| planner.plan(black_box(&behaviour), black_box(Some(&target))))
        });
    }
    group.finish();
}

fn monitor_tick(c: &mut Criterion) {
    let mut monitor = OverloadMonitor::new(RobotModel::bullet().motor.overload_threshold_ma);
    // Two legs pushing, below the threshold: the tick a push runs every 10 ms.
    let efforts =
        [(LegId::AL, [-1200.0, 300.0, 900.0, -400.0, 50.0]), (LegId::AR, [800.0, -250.0, 700.0, -300.0, 20.0])];
    c.bench_function("overload_monitor_tick/2 legs", |b| b.iter(|| monitor.tick(black_box(&efforts))));
}

criterion_group!(benches, plan_generation, monitor_tick);
criterion_main!(benches);
