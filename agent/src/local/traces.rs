//! The per-tick series a trial is judged and plotted by (the paper's Figures 9 and 12): the
//! efforts and the tip tracking error of the legs while they manipulate.

use crate::control::LoopObserver;
use legi_core::LegId;
use legi_legipulation::motion::TickRecord;
use legi_protocol::MotionPhase;
use legi_sim::SimRobot;
use serde::Serialize;
use std::sync::{Arc, Mutex};

/// Per-tick series of the manipulating legs (those the simulator counts out of the support
/// polygon: commanded away from stance and not back yet).
#[derive(Debug, Clone, Default, Serialize)]
pub struct Traces {
    /// (time s, leg, efforts coxa..tarsus mA).
    pub effort: Vec<(f64, LegId, [f64; 5])>,
    /// (time s, leg, |desired - actual| tip, m).
    pub tip_error: Vec<(f64, LegId, f64)>,
}

/// Records [`Traces`] from the control ticks, into a buffer the caller keeps.
pub struct TraceRecorder(pub Arc<Mutex<Traces>>);

impl LoopObserver<SimRobot> for TraceRecorder {
    fn tick(&mut self, robot: &SimRobot, _phase: MotionPhase, tick: &TickRecord) {
        let Ok(mut traces) = self.0.lock() else { return };
        for leg in LegId::ALL {
            let tr = robot.tip_report(leg);
            if tr.manipulating {
                traces.effort.push((tick.time, leg, tick.state.leg_efforts(leg)));
                traces.tip_error.push((tick.time, leg, tr.tracking_error_m));
            }
        }
    }
}
