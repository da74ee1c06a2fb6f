//! The Rerun adapter: the one observer through which every run (`agent sim`, `agent
//! experiment`, `agent run`, the benchmark) logs what the control loop saw and did.

use super::convert::{frame_viz, plan_viz, tick_viz, RobotView};
use super::{Viz, VizMsg};
use crate::control::LoopObserver;
use legi_core::{DepthFrame, RobotIo};
use legi_kinematics::RobotModel;
use legi_legipulation::motion::TickRecord;
use legi_legipulation::Plan;
use legi_perception::{Detector, FrameReport};
use legi_protocol::{Event, Level, MotionPhase};
use std::sync::{Arc, Mutex};

/// Hands the loop's frames, plans, ticks and events to a [`Viz`] (shared with whoever closes
/// it when the run is over). Only copies on the loop's thread; a full queue drops and counts.
pub struct RerunObserver {
    viz: Arc<Mutex<Viz>>,
    /// Body clearance, m: plans are in base_link and drawn in base_footprint.
    clearance: f64,
    frame_seq: i64,
}

impl RerunObserver {
    /// Logs to `viz` for a robot of `model`.
    pub fn new(viz: Arc<Mutex<Viz>>, model: &RobotModel) -> Self {
        Self { viz, clearance: model.body.clearance, frame_seq: 0 }
    }

    fn send(&self, make: impl FnOnce(&Viz) -> VizMsg) {
        // A poisoned lock means a logging call panicked: nothing more is logged, the robot
        // goes on.
        if let Ok(v) = self.viz.lock() {
            if v.is_on() {
                let msg = make(&v);
                v.send(msg);
            }
        }
    }
}

/// The level's name as the Rerun text log shows it.
fn level_name(level: Level) -> &'static str {
    match level {
        Level::Info => "INFO",
        Level::Warn => "WARN",
        Level::Error => "ERROR",
    }
}

impl<R: RobotIo + RobotView> LoopObserver<R> for RerunObserver {
    fn frame(&mut self, _robot: &R, depth: &DepthFrame, detector: &Detector, report: &FrameReport) {
        self.frame_seq += 1;
        let seq = self.frame_seq;
        self.send(|v| VizMsg::Frame(frame_viz(depth, detector, report, seq, &v.frames, v.frame_buffer())));
    }

    fn plan(&mut self, robot: &R, plan: &Plan, plan_id: &str) {
        let clearance = self.clearance;
        self.send(|_| VizMsg::Plan(Box::new(plan_viz(plan, plan_id, robot.time(), clearance))));
    }

    fn tick(&mut self, robot: &R, _phase: MotionPhase, tick: &TickRecord) {
        self.send(|_| VizMsg::Tick(Box::new(tick_viz(robot, tick))));
    }

    fn event(&mut self, event: &Event) {
        self.send(|_| VizMsg::Event {
            time: event.header.robot_time,
            level: level_name(event.level),
            text: event.text.clone(),
        });
    }
}
