//! `legi-bench plan [--json]`: median time to go from an obstacle target to a checked,
//! sampled plan (and of each planning stage: sampling with IK, checks, effort), and of one
//! overload-monitor tick. Build with --release for real figures.

pub mod dump;
mod timing;

use crate::stats::Quantiles;
use anyhow::Context;
use legi_agent::clock::WallClock;
use legi_core::LegId;
use legi_kinematics::RobotModel;
use legi_legipulation::{Behaviour, OverloadMonitor, PlanConfig, Planner};
use legi_perception::{read_path, Detection, Detector, PerceptionConfig};
use serde::Serialize;
use std::hint::black_box;
use std::path::Path;
use std::process::ExitCode;
use std::time::Instant;
use timing::{paper_cases, time_plans, CaseTiming};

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

/// A case as [`time_plans`] measured it (times in µs), against the target.
#[derive(Serialize)]
struct PlanCase {
    #[serde(flatten)]
    timing: CaseTiming,
    /// Median time / the 1 ms target.
    ratio_to_1ms_target: f64,
}

impl From<CaseTiming> for PlanCase {
    fn from(timing: CaseTiming) -> Self {
        Self { ratio_to_1ms_target: timing.total_us.median / 1e3, timing }
    }
}

#[derive(Serialize)]
struct Report {
    build: &'static str,
    plan: Vec<PlanCase>,
    /// One tick of the overload monitor, ns.
    monitor_tick_ns: Quantiles,
    /// The retreat after an abort, planned inside a control tick: from every 25th sample of
    /// push_aside_near on the paper's box.
    retreat: RetreatTiming,
}

/// Planning the recovery (`retreat_to_stance` and `retreat_through_joints`, both joint-timed,
/// so searched over several sampling passes, the quicker kept) from poses along a push, µs,
/// and the durations planned, s.
#[derive(Serialize)]
struct RetreatTiming {
    starts: usize,
    plan_us: Quantiles,
    plan_us_max: f64,
    duration_s: Quantiles,
    duration_s_max: f64,
    /// The same starts planned with the fixed-time `return_to_stance`, side by side.
    fixed_plan_us: Quantiles,
    fixed_duration_s: Quantiles,
}

/// Times `plan_recovery` `runs` times from every 25th sample of push_aside_near's leg.
fn time_retreats(model: &RobotModel, planner: &Planner, runs: usize) -> anyhow::Result<RetreatTiming> {
    use legi_legipulation::{ObstacleTarget, StartJoints};
    let push = planner.plan(&Behaviour::builtin("push_aside_near")?, Some(&ObstacleTarget::paper_box()))?;
    let leg = push.legs.first().ok_or_else(|| anyhow::anyhow!("push_aside_near planned no leg"))?;
    let stance = StartJoints::stance(model);
    let fixed = Behaviour::builtin("return_to_stance")?;
    let (mut times, mut durations, mut fixed_times, mut fixed_durations) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let starts: Vec<[f64; 5]> = leg.samples.iter().step_by(25).map(|s| s.joints).collect();
    for q in &starts {
        let mut from = stance;
        from.set(leg.leg, *q);
        for _ in 0..runs {
            let t0 = Instant::now();
            let plan = planner.plan_recovery(black_box(&[(leg.leg, *q)]), &stance, None, None)?;
            times.push(t0.elapsed().as_secs_f64() * 1e6);
            durations.push(plan.duration);
            let t0 = Instant::now();
            let plan = planner.plan_from(black_box(&fixed), None, &from, &[leg.leg])?;
            fixed_times.push(t0.elapsed().as_secs_f64() * 1e6);
            fixed_durations.push(plan.duration);
        }
    }
    let max = times.iter().copied().fold(0.0, f64::max);
    let longest = durations.iter().copied().fold(0.0, f64::max);
    let none = || anyhow::anyhow!("no retreat timed");
    Ok(RetreatTiming {
        starts: starts.len(),
        plan_us: Quantiles::of(times).ok_or_else(none)?,
        plan_us_max: max,
        duration_s: Quantiles::of(durations).ok_or_else(none)?,
        duration_s_max: longest,
        fixed_plan_us: Quantiles::of(fixed_times).ok_or_else(none)?,
        fixed_duration_s: Quantiles::of(fixed_durations).ok_or_else(none)?,
    })
}

/// The detection in a cloud file, with the agent's default perception config.
fn detect_once(path: &Path) -> anyhow::Result<Detection> {
    let config = PerceptionConfig::default();
    let file = read_path(path).with_context(|| format!("cannot load {}", path.display()))?;
    let pose = file.camera_pose(&config).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let mut detector = Detector::new(config).context("bad perception config")?;
    let frame = detector.detect(&file.cloud, &pose, &WallClock::new());
    frame.outcome.map_err(|why| anyhow::anyhow!("{}: nothing to manipulate: {why}", path.display()))
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let runs = args.runs.max(3);
    let model = RobotModel::bullet();
    let planner = Planner::new(&model, PlanConfig::default())?;
    let clock = WallClock::new();
    let mut plan_cases = Vec::new();
    let detection = match &args.cloud {
        Some(path) => Some((path.display().to_string(), detect_once(path)?)),
        None => None,
    };
    for case in paper_cases() {
        let behaviour = Behaviour::builtin(case.behaviour)?;
        plan_cases.push(time_plans(&planner, &behaviour, case.object, runs, || case.target.clone(), &clock)?.into());
    }

    // The agent's own defaults on the Table 1 box read as its centre (the default scenario): out
    // of reach from the stance, so the planner walks to stand-offs and chains strokes.
    let stepping = Planner::new(&model, PlanConfig { stepping: true, max_strokes: 4, ..PlanConfig::default() })?;
    let centre = legi_legipulation::ObstacleTarget::from_box([0.36, -0.03, 0.0575], [0.30, 0.224, 0.115], 0.0);
    let near = Behaviour::builtin("push_aside_near")?;
    let object = "Table 1 box at its centre reading, stepping and strokes on";
    // Each plan tries stand-offs and walks: far slower than a push from the stance, fewer runs.
    plan_cases.push(time_plans(&stepping, &near, object, runs.min(21), || centre.clone(), &clock)?.into());

    if let Some((path, d)) = &detection {
        let behaviour = Behaviour::builtin("push_aside")?;
        let target = || legi_agent::control::obstacle_target(black_box(d));
        let object = format!("detection in {path}");
        plan_cases.push(time_plans(&planner, &behaviour, &object, runs, target, &clock)?.into());
    }

    let mut monitor = OverloadMonitor::new(model.motor.overload_threshold_ma);
    let efforts =
        [(LegId::AL, [-1200.0, 300.0, 900.0, -400.0, 50.0]), (LegId::AR, [800.0, -250.0, 700.0, -300.0, 20.0])];
    let mut per_tick = Vec::with_capacity(args.tick_batches.max(3));
    for _ in 0..args.tick_batches.max(3) {
        let t0 = Instant::now();
        for _ in 0..1000 {
            black_box(monitor.tick(black_box(&efforts)));
        }
        per_tick.push(t0.elapsed().as_secs_f64() * 1e9 / 1000.0);
    }
    let report = Report {
        build: if cfg!(debug_assertions) { "debug (use --release for real figures)" } else { "release" },
        plan: plan_cases,
        monitor_tick_ns: Quantiles::of(per_tick).ok_or_else(|| anyhow::anyhow!("no monitor ticks timed"))?,
        retreat: time_retreats(&model, &planner, runs.min(5))?,
    };
    if args.json {
        crate::print_json(&report)?;
    } else {
        println!("bench plan ({})", report.build);
        for c in &report.plan {
            let t = &c.timing;
            println!(
                "  {} on {}: median {:.3} ms (p10 {:.3}, p90 {:.3}; {} runs); stages sampling {:.3} / checks {:.3} / effort {:.3} ms; {} samples ({} clamped), {} IK solves ({:.2} iterations each), accepted {}; {:.2}x the 1 ms target",
                t.behaviour,
                t.object,
                t.total_us.median / 1e3,
                t.total_us.p10 / 1e3,
                t.total_us.p90 / 1e3,
                t.total_us.runs,
                t.sampling_us / 1e3,
                t.checks_us / 1e3,
                t.effort_us / 1e3,
                t.samples,
                t.clamped,
                t.ik_solves,
                t.ik_iterations as f64 / t.ik_solves.max(1) as f64,
                t.accepted,
                c.ratio_to_1ms_target
            );
        }
        let m = &report.monitor_tick_ns;
        println!(
            "  overload monitor tick (2 legs): median {:.1} ns (p10 {:.1}, p90 {:.1}; {} batches of 1000)",
            m.median, m.p10, m.p90, m.runs
        );
        let r = &report.retreat;
        println!(
            "  recovery (the quicker of retreat_to_stance and retreat_through_joints) from {} poses along push_aside_near: plan median {:.3} ms (p90 {:.3}, max {:.3}; {} plans), retreat median {:.2} s (p10 {:.2}, p90 {:.2}, max {:.2}); return_to_stance from the same: plan median {:.3} ms (p90 {:.3}), {:.2} s (p10 {:.2}, p90 {:.2})",
            r.starts,
            r.plan_us.median / 1e3,
            r.plan_us.p90 / 1e3,
            r.plan_us_max / 1e3,
            r.plan_us.runs,
            r.duration_s.median,
            r.duration_s.p10,
            r.duration_s.p90,
            r.duration_s_max,
            r.fixed_plan_us.median / 1e3,
            r.fixed_plan_us.p90 / 1e3,
            r.fixed_duration_s.median,
            r.fixed_duration_s.p10,
            r.fixed_duration_s.p90
        );
    }
    Ok(ExitCode::SUCCESS)
}
