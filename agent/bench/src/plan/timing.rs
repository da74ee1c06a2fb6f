//! Plan-generation timing: the cases `legi-bench plan` times (and `plan-dump` writes) and the
//! timing loop. Time comes from the injected clock, through the planner's own stage profile
//! ([`Planner::plan_timed`]).

use crate::stats::{Quantiles, Sorted};
use legi_core::Clock;
use legi_legipulation::{Behaviour, ObstacleTarget, PlanError, PlanProfile, Planner, StartJoints};
use serde::Serialize;
use std::hint::black_box;

/// A behaviour planned against an obstacle, every leg starting in stance.
#[derive(Debug, Clone)]
pub struct BenchCase {
    pub behaviour: &'static str,
    pub object: &'static str,
    /// The object in a file name (`plan-dump`'s `push_aside-box.json`).
    pub object_key: &'static str,
    pub target: ObstacleTarget,
}

/// The paper's objects with the built-in behaviours meant for them.
pub fn paper_cases() -> Vec<BenchCase> {
    let on_box = |behaviour| BenchCase {
        behaviour,
        object: "paper box (Object 2)",
        object_key: "box",
        target: ObstacleTarget::paper_box(),
    };
    let on_cylinder = |behaviour| BenchCase {
        behaviour,
        object: "paper cylinder (Object 1)",
        object_key: "cylinder",
        target: ObstacleTarget::paper_cylinder(),
    };
    vec![
        on_box("push_aside"),
        on_cylinder("push_aside"),
        on_box("push_aside_near"),
        on_cylinder("push_aside_near"),
        on_cylinder("push_aside_free"),
        on_box("dual_push"),
    ]
}

/// One case timed: the whole plan's time and each stage's median (medians of parts need not
/// add up to the median of the whole), with what the plan came out as.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CaseTiming {
    pub behaviour: String,
    pub object: String,
    /// Samples over all legs, and how many of them are clamped.
    pub samples: usize,
    pub clamped: usize,
    pub accepted: bool,
    pub failed_checks: Vec<String>,
    /// IK solves and iterations per plan (solves exceed samples when a segment is retimed).
    pub ik_solves: usize,
    pub ik_iterations: usize,
    /// Target to checked, sampled plan, µs.
    pub total_us: Quantiles,
    pub sampling_us: f64,
    pub checks_us: f64,
    pub effort_us: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum TimingError {
    #[error(transparent)]
    Plan(#[from] PlanError),
    /// Cannot happen (at least one plan is timed); a type rather than a panic.
    #[error("no plan was timed")]
    NoRuns,
}

/// Time `runs` (at least one) plans of `behaviour` after one untimed warm-up, whose plan and
/// work counts are reported. `target` is called inside the timed span, so that converting a
/// detection counts as part of the plan.
pub fn time_plans(
    planner: &Planner,
    behaviour: &Behaviour,
    object: &str,
    runs: usize,
    target: impl Fn() -> ObstacleTarget,
    clock: &dyn Clock,
) -> Result<CaseTiming, TimingError> {
    let stance = StartJoints::stance(planner.model());
    let (plan, work) = planner.plan_timed(behaviour, Some(&target()), &stance, &[], clock)?;
    let mut profiles: Vec<PlanProfile> = Vec::with_capacity(runs.max(1));
    for _ in 0..runs.max(1) {
        let t0 = clock.now();
        let t = target();
        let (p, mut prof) = planner.plan_timed(black_box(behaviour), black_box(Some(&t)), &stance, &[], clock)?;
        let total = (clock.now() - t0) * 1e6;
        prof.total_us = if total.is_finite() { total.max(0.0) } else { 0.0 };
        profiles.push(prof);
        black_box(p);
    }
    let total_us = Quantiles::of(profiles.iter().map(|p| p.total_us).collect()).ok_or(TimingError::NoRuns)?;
    let median = |f: fn(&PlanProfile) -> f64| Sorted::new(profiles.iter().map(f).collect()).median();
    let (Some(sampling), Some(checks), Some(effort)) =
        (median(|p| p.sampling_us), median(|p| p.checks_us), median(|p| p.effort_us))
    else {
        return Err(TimingError::NoRuns);
    };
    let samples = plan.legs.iter().map(|l| l.samples.len()).sum();
    let clamped = plan.legs.iter().flat_map(|l| &l.samples).filter(|s| s.clamped).count();
    Ok(CaseTiming {
        behaviour: behaviour.name.clone(),
        object: object.to_string(),
        samples,
        clamped,
        accepted: plan.accepted,
        failed_checks: plan.failed_checks().map(|c| c.name.clone()).collect(),
        ik_solves: work.ik_solves,
        ik_iterations: work.ik_iterations,
        total_us,
        sampling_us: sampling,
        checks_us: checks,
        effort_us: effort,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use legi_kinematics::RobotModel;
    use std::sync::atomic::{AtomicU64, Ordering};

    /// Moves 1 µs every time it is read.
    struct Ticking(AtomicU64);

    impl Clock for Ticking {
        fn now(&self) -> f64 {
            self.0.fetch_add(1, Ordering::Relaxed) as f64 * 1e-6
        }
    }

    #[test]
    fn a_case_is_timed_by_the_injected_clock() {
        let model = RobotModel::bullet();
        let planner = Planner::new(&model, legi_legipulation::PlanConfig::default()).unwrap();
        let case = &paper_cases()[2];
        let b = Behaviour::builtin(case.behaviour).unwrap();
        let clock = Ticking(AtomicU64::new(0));
        let t = time_plans(&planner, &b, case.object, 3, || case.target.clone(), &clock).unwrap();
        assert_eq!(t.total_us.runs, 3);
        // Per plan the clock is read at the start of the span, by the stopwatch's start and
        // four laps, then at the end: six 1 µs steps, one for each stage.
        assert!((t.total_us.median - 6.0).abs() < 1e-6, "{t:?}");
        assert!(
            (t.sampling_us - 1.0).abs() < 1e-6 && (t.checks_us - 1.0).abs() < 1e-6 && (t.effort_us - 1.0).abs() < 1e-6
        );
        // The paper's box (near face at 0.36 m) is out of reach of the contact segment: refused.
        assert_eq!((t.samples, t.accepted), (401, false));
        assert!(t.ik_solves >= t.samples - 1 && t.clamped > 0);
    }
}
