//! Overload detection (Section 2.2): watch the efforts of the legs in use each control tick
//! and say when to abandon the motion. The recovery plan comes from
//! [`crate::Planner::plan_recovery`].

use legi_core::{JointId, LegId};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// The paper's threshold: motors shut down at +-3500, so stop at +-3200.
pub const DEFAULT_THRESHOLD_MA: f64 = 3200.0;

/// The first effort over the threshold: where, how much and when.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Overload {
    /// The leg whose motor tripped.
    pub leg: LegId,
    /// The joint whose motor tripped.
    pub joint: JointId,
    /// The effort that tripped it, mA (NaN if the driver reported a non-number).
    pub effort_ma: f64,
    /// 1-based count of ticks seen when it tripped.
    pub tick: u64,
}

/// Watches every tick's efforts of the legs in use and trips, once, when one passes the
/// threshold (the paper's overload detection); the caller then abandons the motion.
#[derive(Debug, Clone, PartialEq)]
pub struct OverloadMonitor {
    threshold_ma: f64,
    ticks: u64,
    tripped: Option<Overload>,
}

impl OverloadMonitor {
    /// A monitor that trips when any |effort| exceeds |threshold_ma|. A threshold that is not
    /// a finite number trips on any effort at all: fail safe rather than never.
    pub fn new(threshold_ma: f64) -> Self {
        let t = if threshold_ma.is_finite() { threshold_ma.abs() } else { 0.0 };
        Self { threshold_ma: t, ticks: 0, tripped: None }
    }

    /// The |effort| it trips above, mA (0 when it was given a non-finite threshold).
    pub fn threshold_ma(&self) -> f64 {
        self.threshold_ma
    }

    /// Feed one control tick's efforts (mA, as the driver reports them) of the legs in use.
    /// Returns the overload on the first tick where one exceeds the threshold; after that the
    /// monitor stays tripped (see [`OverloadMonitor::tripped`]) and returns `None` until
    /// [`OverloadMonitor::reset`]. A non-finite effort counts as an overload.
    pub fn tick(&mut self, efforts: &[(LegId, [f64; 5])]) -> Option<Overload> {
        self.ticks += 1;
        if self.tripped.is_some() {
            return None;
        }
        for (leg, e) in efforts {
            for (i, &v) in e.iter().enumerate() {
                if v.is_nan() || v.abs() > self.threshold_ma {
                    let o = Overload { leg: *leg, joint: JointId::ALL[i], effort_ma: v, tick: self.ticks };
                    self.tripped = Some(o);
                    return Some(o);
                }
            }
        }
        None
    }

    /// The overload it tripped on, if it has.
    pub fn tripped(&self) -> Option<Overload> {
        self.tripped
    }

    /// Ticks fed since it was made or reset.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// Untrips it and restarts the tick count, for the next motion.
    pub fn reset(&mut self) {
        self.tripped = None;
        self.ticks = 0;
    }
}
