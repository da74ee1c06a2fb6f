//! `agent bench plan [--json]`: median time to go from an obstacle target to a checked,
//! sampled plan (and of each planning stage: sampling with IK, checks, effort), and of one
//! overload-monitor tick. Build with --release for real figures.

use crate::clock::WallClock;
use legi_core::{Clock, LegId};
use legi_kinematics::RobotModel;
use legi_legipulation::{Behaviour, ObstacleTarget, OverloadMonitor, PlanConfig, PlanProfile, Planner, StartJoints};
use serde::Serialize;
use std::hint::black_box;
use std::process::ExitCode;
use std::time::Instant;

#[derive(clap::Args)]
pub struct Args {
    /// Timed plan generations per case.
    #[arg(long, default_value_t = 30)]
    pub runs: usize,
    /// Monitor ticks timed (in batches of 1000).
    #[arg(long, default_value_t = 200)]
    pub tick_batches: usize,
    /// Also time a plan from this cloud's detection (the detection is made once, untimed;
    /// the adapter to the planner's target is timed with the plan), e.g.
    /// ../shared/data/clouds/synthetic_d435_box.pcd.
    #[arg(long)]
    pub cloud: Option<std::path::PathBuf>,
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct Stats {
    runs: usize,
    median_s: f64,
    p10_s: f64,
    p90_s: f64,
}

fn stats(mut v: Vec<f64>) -> Stats {
    v.sort_by(|a, b| a.total_cmp(b));
    let q = |f: f64| v[((v.len() - 1) as f64 * f).round() as usize];
    Stats { runs: v.len(), median_s: q(0.5), p10_s: q(0.1), p90_s: q(0.9) }
}

/// Median time of each planning stage over the same runs, s (medians of parts need not add
/// up to the median of the whole).
#[derive(Serialize)]
struct StageMedians {
    sampling_s: f64,
    checks_s: f64,
    effort_s: f64,
}

#[derive(Serialize)]
struct PlanCase {
    behaviour: String,
    object: String,
    samples: usize,
    accepted: bool,
    time: Stats,
    stages: StageMedians,
    /// IK solves and iterations per plan (solves exceed samples when a segment is retimed).
    ik_solves: usize,
    ik_iterations: usize,
    /// Median time / the 1 ms target.
    ratio_to_1ms_target: f64,
}

/// Time `runs` plans after one untimed warm-up, whose plan and work counts are reported.
fn time_case(
    planner: &Planner,
    behaviour: &Behaviour,
    runs: usize,
    target: impl Fn() -> ObstacleTarget,
    behaviour_name: &str,
    object: String,
) -> anyhow::Result<PlanCase> {
    let clock = WallClock::new();
    let stance = StartJoints::stance(planner.model());
    let (plan, work) = planner.plan_timed(behaviour, Some(&target()), &stance, &[], &clock)?;
    let mut profiles: Vec<PlanProfile> = Vec::with_capacity(runs);
    for _ in 0..runs {
        // The target is built inside the timed span: for a detection it is the adapter.
        let t0 = clock.now();
        let t = target();
        let (p, mut prof) = planner.plan_timed(black_box(behaviour), black_box(Some(&t)), &stance, &[], &clock)?;
        prof.total_us = (clock.now() - t0) * 1e6;
        profiles.push(prof);
        black_box(p);
    }
    let of = |f: fn(&PlanProfile) -> f64| stats(profiles.iter().map(|p| f(p) * 1e-6).collect());
    let time = of(|p| p.total_us);
    Ok(PlanCase {
        behaviour: behaviour_name.to_string(),
        object,
        samples: plan.legs.iter().map(|l| l.samples.len()).sum(),
        accepted: plan.accepted,
        stages: StageMedians {
            sampling_s: of(|p| p.sampling_us).median_s,
            checks_s: of(|p| p.checks_us).median_s,
            effort_s: of(|p| p.effort_us).median_s,
        },
        ik_solves: work.ik_solves,
        ik_iterations: work.ik_iterations,
        ratio_to_1ms_target: time.median_s / 1e-3,
        time,
    })
}

#[derive(Serialize)]
struct Report {
    build: &'static str,
    plan: Vec<PlanCase>,
    monitor_tick: Stats,
}

fn detect_once(path: &std::path::Path) -> anyhow::Result<legi_perception::Detection> {
    use anyhow::Context;
    let config = super::detect::load_config(None)?;
    let file = legi_perception::read_path(path).with_context(|| format!("cannot load {}", path.display()))?;
    let pose = super::detect::camera_pose(&config, &file, path)?;
    let mut detector = legi_perception::Detector::new(config).context("bad perception config")?;
    let frame = detector.detect(&file.cloud, &pose, &crate::clock::WallClock::new());
    frame.outcome.map_err(|why| anyhow::anyhow!("{}: nothing to manipulate: {why}", path.display()))
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let runs = args.runs.max(3);
    let model = RobotModel::bullet();
    let planner = Planner::new(&model, PlanConfig::default())?;
    let cases = [
        ("push_aside", "paper box (Object 2)", ObstacleTarget::paper_box()),
        ("push_aside", "paper cylinder (Object 1)", ObstacleTarget::paper_cylinder()),
        ("push_aside_near", "paper box (Object 2)", ObstacleTarget::paper_box()),
        ("push_aside_near", "paper cylinder (Object 1)", ObstacleTarget::paper_cylinder()),
        ("push_aside_free", "paper cylinder (Object 1)", ObstacleTarget::paper_cylinder()),
        ("dual_push", "paper box (Object 2)", ObstacleTarget::paper_box()),
    ];
    let mut plan_cases = Vec::new();
    let detection = match &args.cloud {
        Some(path) => Some((path.display().to_string(), detect_once(path)?)),
        None => None,
    };
    for (name, object, target) in cases {
        let behaviour = Behaviour::builtin(name)?;
        plan_cases.push(time_case(&planner, &behaviour, runs, || target.clone(), name, object.to_string())?);
    }

    if let Some((path, d)) = &detection {
        let behaviour = Behaviour::builtin("push_aside")?;
        let target = || super::plan::target_from_detection(black_box(d));
        plan_cases.push(time_case(&planner, &behaviour, runs, target, "push_aside", format!("detection in {path}"))?);
    }

    let mut monitor = OverloadMonitor::new(model.motor.overload_threshold_ma);
    let efforts = [(LegId::AL, [-1200.0, 300.0, 900.0, -400.0, 50.0]), (LegId::AR, [800.0, -250.0, 700.0, -300.0, 20.0])];
    let mut per_tick = Vec::with_capacity(args.tick_batches.max(3));
    for _ in 0..args.tick_batches.max(3) {
        let t0 = Instant::now();
        for _ in 0..1000 {
            black_box(monitor.tick(black_box(&efforts)));
        }
        per_tick.push(t0.elapsed().as_secs_f64() / 1000.0);
    }
    let report = Report {
        build: if cfg!(debug_assertions) { "debug (use --release for real figures)" } else { "release" },
        plan: plan_cases,
        monitor_tick: stats(per_tick),
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!("bench plan ({})", report.build);
        for c in &report.plan {
            println!(
                "  {} on {}: median {:.3} ms (p10 {:.3}, p90 {:.3}; {} runs); stages sampling {:.3} / checks {:.3} / effort {:.3} ms; {} samples, {} IK solves ({:.2} iterations each), accepted {}; {:.2}x the 1 ms target",
                c.behaviour,
                c.object,
                c.time.median_s * 1e3,
                c.time.p10_s * 1e3,
                c.time.p90_s * 1e3,
                c.time.runs,
                c.stages.sampling_s * 1e3,
                c.stages.checks_s * 1e3,
                c.stages.effort_s * 1e3,
                c.samples,
                c.ik_solves,
                c.ik_iterations as f64 / c.ik_solves.max(1) as f64,
                c.accepted,
                c.ratio_to_1ms_target
            );
        }
        let m = &report.monitor_tick;
        println!("  overload monitor tick (2 legs): median {:.1} ns (p10 {:.1}, p90 {:.1}; {} batches of 1000)", m.median_s * 1e9, m.p10_s * 1e9, m.p90_s * 1e9, m.runs);
    }
    Ok(ExitCode::SUCCESS)
}
