//! Watching the loop from the side: Rerun, a trial's judge, a benchmark. An observer sees every
//! frame, plan, control tick, event and finished attempt; it cannot change what the loop does,
//! and removing it leaves the robot running exactly the same.

use super::attempt::AttemptReport;
use legi_core::DepthFrame;
use legi_legipulation::motion::TickRecord;
use legi_legipulation::Plan;
use legi_perception::{Detector, FrameReport};
use legi_protocol::{Event, MotionPhase};

/// What an observer is shown. Every method has a do-nothing default; none may block the loop.
pub trait LoopObserver<R>: Send {
    /// A camera frame and what perception made of it (the detector still holds the frame's
    /// intermediate results: voxels, ground, clusters).
    fn frame(&mut self, _robot: &R, _depth: &DepthFrame, _detector: &Detector, _report: &FrameReport) {}
    /// A plan was made (accepted or not).
    fn plan(&mut self, _robot: &R, _plan: &Plan, _plan_id: &str) {}
    /// One control tick of a motion, after the robot reported its state.
    fn tick(&mut self, _robot: &R, _phase: MotionPhase, _tick: &TickRecord) {}
    /// An event of the audit log, as published.
    fn event(&mut self, _event: &Event) {}
    /// An attempt on an obstacle ended (see [`AttemptReport`]).
    fn attempt(&mut self, _report: &AttemptReport) {}
}

/// The loop's observers, each shown everything in turn.
pub(super) struct Observers<R>(pub(super) Vec<Box<dyn LoopObserver<R>>>);

impl<R> Observers<R> {
    pub(super) fn frame(&mut self, robot: &R, depth: &DepthFrame, detector: &Detector, report: &FrameReport) {
        for o in &mut self.0 {
            o.frame(robot, depth, detector, report);
        }
    }

    pub(super) fn plan(&mut self, robot: &R, plan: &Plan, plan_id: &str) {
        for o in &mut self.0 {
            o.plan(robot, plan, plan_id);
        }
    }

    pub(super) fn tick(&mut self, robot: &R, phase: MotionPhase, tick: &TickRecord) {
        for o in &mut self.0 {
            o.tick(robot, phase, tick);
        }
    }

    pub(super) fn event(&mut self, event: &Event) {
        for o in &mut self.0 {
            o.event(event);
        }
    }

    pub(super) fn attempt(&mut self, report: &AttemptReport) {
        for o in &mut self.0 {
            o.attempt(report);
        }
    }
}
