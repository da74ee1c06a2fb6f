//! Where planning time goes, for benchmarks: per-stage times from an injected clock (the
//! library reads none) and the IK work behind them.

use legi_core::Clock;
use serde::Serialize;

/// Time per planning stage, µs (all zero on a clock that does not move), and the work done.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct PlanProfile {
    /// Control points, curves, timing and IK of every sample, over every retiming pass.
    pub sampling_us: f64,
    /// Collision shapes and every check but the effort one.
    pub checks_us: f64,
    /// Static torques per sample and the effort check.
    pub effort_us: f64,
    /// The whole plan, µs.
    pub total_us: f64,
    /// IK solves over every pass (more than the plan's samples when a segment was retimed).
    pub ik_solves: usize,
    /// Second solves from the stance pose, for samples the first solve missed (included in
    /// `ik_solves`).
    pub ik_retries: usize,
    /// IK iterations over every solve.
    pub ik_iterations: usize,
}

impl PlanProfile {
    /// The stages' names, in the order of [`PlanProfile::stages_us`].
    pub const STAGES: [&'static str; 3] = ["sampling", "checks", "effort"];

    /// The stage times, µs, in the order of [`PlanProfile::STAGES`].
    pub fn stages_us(&self) -> [f64; 3] {
        [self.sampling_us, self.checks_us, self.effort_us]
    }
}

pub(crate) struct Stopwatch<'a> {
    clock: &'a dyn Clock,
    start: f64,
    last: f64,
}

impl<'a> Stopwatch<'a> {
    pub fn new(clock: &'a dyn Clock) -> Self {
        let t = clock.now();
        Self { clock, start: t, last: t }
    }

    /// µs since the previous lap.
    pub fn lap(&mut self) -> f64 {
        let t = self.clock.now();
        let d = (t - self.last) * 1e6;
        self.last = t;
        if d.is_finite() {
            d.max(0.0)
        } else {
            0.0
        }
    }

    /// µs since the start, up to the last lap.
    pub fn total(&self) -> f64 {
        let d = (self.last - self.start) * 1e6;
        if d.is_finite() {
            d.max(0.0)
        } else {
            0.0
        }
    }
}

/// A clock that never moves, for plans nobody times.
pub(crate) struct Still;

impl Clock for Still {
    fn now(&self) -> f64 {
        0.0
    }
}
