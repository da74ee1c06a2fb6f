//! Plan-generation timing, shared by `agent bench plan` and this crate's `plan_bench`
//! example so that the cases and the statistics are defined once. Time comes from the
//! injected clock (the library reads none).

use crate::behaviour::Behaviour;
use crate::error::PlanError;
use crate::planner::{Planner, StartJoints};
use crate::profile::PlanProfile;
use crate::target::ObstacleTarget;
use legi_core::Clock;
use serde::Serialize;
use std::hint::black_box;

/// A behaviour planned against an obstacle, every leg starting in stance.
#[derive(Debug, Clone)]
pub struct BenchCase {
    pub behaviour: &'static str,
    pub object: &'static str,
    pub target: ObstacleTarget,
}

/// The paper's objects with the built-in behaviours meant for them.
pub fn paper_cases() -> Vec<BenchCase> {
    let case = |behaviour, object, target| BenchCase { behaviour, object, target };
    let (bx, cyl) = ("paper box (Object 2)", "paper cylinder (Object 1)");
    vec![
        case("push_aside", bx, ObstacleTarget::paper_box()),
        case("push_aside", cyl, ObstacleTarget::paper_cylinder()),
        case("push_aside_near", bx, ObstacleTarget::paper_box()),
        case("push_aside_near", cyl, ObstacleTarget::paper_cylinder()),
        case("push_aside_free", cyl, ObstacleTarget::paper_cylinder()),
        case("dual_push", bx, ObstacleTarget::paper_box()),
    ]
}

/// Order statistics of some measurements (nearest rank).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Quantiles {
    pub runs: usize,
    pub median: f64,
    pub p10: f64,
    pub p90: f64,
}

impl Quantiles {
    /// `None` for no measurements.
    pub fn of(mut v: Vec<f64>) -> Option<Self> {
        if v.is_empty() {
            return None;
        }
        v.sort_by(|a, b| a.total_cmp(b));
        let q = |f: f64| v[((v.len() - 1) as f64 * f).round() as usize];
        Some(Self { runs: v.len(), median: q(0.5), p10: q(0.1), p90: q(0.9) })
    }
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
) -> Result<CaseTiming, PlanError> {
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
    let of = |f: fn(&PlanProfile) -> f64| Quantiles::of(profiles.iter().map(f).collect());
    let (Some(total_us), Some(sampling), Some(checks), Some(effort)) =
        (of(|p| p.total_us), of(|p| p.sampling_us), of(|p| p.checks_us), of(|p| p.effort_us))
    else {
        unreachable!("at least one run");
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
        sampling_us: sampling.median,
        checks_us: checks.median,
        effort_us: effort.median,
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
    fn quantiles_are_nearest_rank() {
        let q = Quantiles::of((1..=11).rev().map(f64::from).collect()).unwrap();
        assert_eq!((q.runs, q.median, q.p10, q.p90), (11, 6.0, 2.0, 10.0));
        assert!(Quantiles::of(Vec::new()).is_none());
    }

    #[test]
    fn a_case_is_timed_by_the_injected_clock() {
        let model = RobotModel::bullet();
        let planner = Planner::new(&model, crate::PlanConfig::default()).unwrap();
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
        assert_eq!((t.samples, t.accepted), (401, true));
        assert!(t.ik_solves >= t.samples - 1 && t.clamped > 0);
    }
}
