//! Looking: one perception frame, published, shown to the observers, and what the loop makes of
//! it: a plan when the robot is idle and an obstacle is in its path (within the attempts
//! allowed), a new plan when the obstacle a waiting plan was made for has moved, the waiting
//! plan withdrawn when the obstacle has gone.

use super::attempt::AttemptOutcome;
use super::telemetry::{Outgoing, Stream};
use super::{ControlError, ControlLoop};
use crate::supervisor::State;
use legi_core::RobotIo;
use legi_legipulation::ObstacleTarget;
use legi_perception::{Detection, FrameReport};
use legi_protocol::{DetectionMsg, DetectionResult, EventKind, Level};

/// The obstacle box and key points of a detection, as the planner's target (both in
/// base_footprint, same key-point numbering and box axes).
pub fn obstacle_target(d: &Detection) -> ObstacleTarget {
    ObstacleTarget {
        centre: d.obstacle_box.centre,
        extents: d.obstacle_box.extents,
        yaw: d.obstacle_box.yaw,
        key_points: d.key_points.clone(),
    }
    .with_standard_key_points()
}

/// The last frame the loop looked at and what it made of it.
#[derive(Debug, Clone)]
pub struct Look {
    /// Frame number, from 0 at start-up.
    pub frame: u64,
    /// Robot clock when the frame was taken, s.
    pub time: f64,
    /// What perception made of it.
    pub report: FrameReport,
    /// An obstacle was found and where it was seen it overlaps the corridor
    /// (`Corridor::blocked_by_seen`).
    pub in_path: bool,
}

impl Look {
    /// Why there is nothing to push, when the look found nothing in the path.
    pub fn nothing_to_do(&self) -> Option<AttemptOutcome> {
        match (&self.report.outcome, self.in_path) {
            (_, true) => None,
            (Ok(_), false) => Some(AttemptOutcome::OutsideThePath),
            (Err(reason), false) => Some(AttemptOutcome::NothingToManipulate { reason: reason.clone() }),
        }
    }
}

impl<R: RobotIo> ControlLoop<'_, R> {
    /// One perception frame and what follows from it.
    pub(super) fn perceive(&mut self) -> Result<(), ControlError> {
        let depth = self.robot.depth_frame()?;
        let report = self.detector.detect(&depth.cloud, &depth.camera_pose, self.clock.as_ref());
        self.observers.frame(&self.robot, &depth, &self.detector, &report);
        let now = self.robot.time();
        let header = self.telemetry.header(Stream::Detection, now);
        let result = match &report.outcome {
            Ok(d) => DetectionResult::Found { detection: Box::new(crate::wire::detection(d)) },
            Err(r) => DetectionResult::NothingToManipulate { reason: crate::wire::no_target(r) },
        };
        let n = self.frames_seen;
        self.frames_seen += 1;
        self.telemetry.send(Outgoing::Detection(Box::new(DetectionMsg {
            header,
            frame: n,
            result,
            counts: crate::wire::stage_counts(&report.counts),
            times_us: crate::wire::stage_times(&report.times_us),
        })));
        let in_path = report.outcome.as_ref().ok().filter(|d| self.policy.in_path(d)).cloned();
        self.last_look = Some(Look { frame: n, time: depth.time, report: report.clone(), in_path: in_path.is_some() });
        match (self.sup.state(), in_path) {
            (State::Idle, Some(d)) => {
                if !self.policy.may_try() {
                    if self.policy.first_give_up() {
                        let text = format!(
                            "obstacle still in the path after {} attempts: not trying again until the path changes, an abort or a mode change",
                            self.policy.attempts()
                        );
                        self.event(Level::Warn, text, EventKind::Note);
                    }
                    return Ok(());
                }
                let out = self.sup.begin_sensing(now);
                self.apply(out)?;
                self.make_plan(&d, n, &report)
            }
            (State::Idle, None) => {
                self.policy.reset();
                Ok(())
            }
            (State::AwaitingApproval, Some(d)) => {
                let moved = self
                    .sup
                    .pending_plan()
                    .and_then(|id| self.plans.get(id))
                    .is_some_and(|p| self.policy.moved(&p.target, &d));
                if moved {
                    self.make_plan(&d, n, &report)
                } else {
                    Ok(())
                }
            }
            (State::AwaitingApproval, None) => {
                let out = self.sup.withdraw("the obstacle is no longer in the path", now);
                self.apply(out)
            }
            _ => Ok(()),
        }
    }
}
