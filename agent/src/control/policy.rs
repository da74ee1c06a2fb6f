//! When the loop pushes: only an obstacle in the corridor the robot walks in, at most
//! `legipulation.max_attempts` times while it stays there, and a plan waiting for approval is
//! superseded when its obstacle moves.

use super::sensing::obstacle_target;
use crate::config::LegipulationSection;
use legi_kinematics::RobotModel;
use legi_legipulation::{Corridor, ObstacleTarget};
use legi_perception::Detection;

/// The rules, and how many attempts the obstacle in the path has had.
#[derive(Debug, Clone)]
pub(super) struct AttemptPolicy {
    corridor: Corridor,
    max_attempts: u32,
    attempts: u32,
    gave_up_noted: bool,
    replan_distance_m: f64,
    replan_yaw_deg: f64,
}

impl AttemptPolicy {
    pub(super) fn new(model: &RobotModel, cfg: &LegipulationSection) -> Self {
        Self {
            corridor: Corridor::for_model(model, cfg.corridor_margin_m),
            max_attempts: cfg.max_attempts,
            attempts: 0,
            gave_up_noted: false,
            replan_distance_m: cfg.replan_distance_m,
            replan_yaw_deg: cfg.replan_yaw_deg,
        }
    }

    /// The detected obstacle overlaps the corridor where it was seen: its box clipped to its
    /// cluster's points (a box fitted to a partly seen obstacle extrapolates).
    pub(super) fn in_path(&self, d: &Detection) -> bool {
        let seen = [[d.aabb.min[0], d.aabb.min[1]], [d.aabb.max[0], d.aabb.max[1]]];
        self.corridor.blocked_by_seen(&obstacle_target(d), seen)
    }

    /// The obstacle a waiting plan was made for has moved or turned beyond the tolerances.
    pub(super) fn moved(&self, planned_for: &ObstacleTarget, seen: &Detection) -> bool {
        let (a, b) = (planned_for.centre, seen.obstacle_box.centre);
        let dist = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
        dist > self.replan_distance_m
            || (planned_for.yaw - seen.obstacle_box.yaw).abs().to_degrees() > self.replan_yaw_deg
    }

    /// Another attempt is allowed on the obstacle in the path.
    pub(super) fn may_try(&self) -> bool {
        self.attempts < self.max_attempts
    }

    /// True the first time the robot gives up on this obstacle (to say so once).
    pub(super) fn first_give_up(&mut self) -> bool {
        !std::mem::replace(&mut self.gave_up_noted, true)
    }

    /// Attempts made on the obstacle in the path.
    pub(super) fn attempts(&self) -> u32 {
        self.attempts
    }

    pub(super) fn push_started(&mut self) {
        self.attempts += 1;
    }

    /// A plan that fails its checks will fail them again for the same obstacle, and an obstacle
    /// that overloaded a joint will again: no more tries until the path changes.
    pub(super) fn stop_trying(&mut self) {
        self.attempts = self.max_attempts;
    }

    /// The path is clear, or an operator aborted or changed the mode: the count starts again.
    pub(super) fn reset(&mut self) {
        self.attempts = 0;
        self.gave_up_noted = false;
    }
}
