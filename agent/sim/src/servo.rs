//! A Dynamixel in position mode, as the simulator drives it: the joint tracks its goal no
//! faster than its velocity limit, and a motor whose |effort| passes the protective limit
//! shuts down for the rest of the run.
//!
//! Shutdown choice: a shut-down joint HOLDS its last angle (it no longer tracks commands) and
//! reports 0 mA, but its position-loop stiffness drops to [`LIMP_STIFFNESS_FRACTION`] of a
//! driving motor's, so the leg gives way along that joint's direction when pushed (see
//! `robot`'s tip compliance). Letting gravity swing the leg would need leg dynamics the
//! kinematic model does not have.

use legi_core::{JointState, MotorStatus};

/// Position-loop stiffness of one joint, N*m/rad, estimated from the Dynamixel MX-106(2.0)
/// e-manual: Position P Gain default 850, KPP = 850 / 128 = 6.64; the loop's output is goal
/// PWM (885 = 100 %) per position error in pulses (4096 per turn, 651.9 per rad), so full PWM
/// is reached at 885 / 6.64 = 133 pulses = 0.204 rad; at stall, full PWM gives the stall
/// torque 8.4 N*m (12 V). Linear in between: 8.4 / 0.204 = 41 N*m/rad.
pub const JOINT_STIFFNESS_NM_PER_RAD: f64 = 41.0;

/// A limp (shut-down) motor keeps only this share of the position stiffness (gearbox drag).
pub const LIMP_STIFFNESS_FRACTION: f64 = 0.02;

/// One simulated Dynamixel: its joint's state, goal and limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Servo {
    /// Joint angle, rad.
    pub position: f64,
    /// Joint velocity over the last control period, rad/s.
    pub velocity: f64,
    /// Target angle, rad, clamped to `[min, max]`.
    pub goal: f64,
    /// Effort the driver reports, mA (0 when shut down).
    pub effort_ma: f64,
    /// Driving or shut down.
    pub status: MotorStatus,
    /// Lower angle limit, rad.
    pub min: f64,
    /// Upper angle limit, rad.
    pub max: f64,
    /// Velocity limit, rad/s.
    pub max_vel: f64,
}

impl Servo {
    /// A driving servo at rest at `position` (rad), with that as its goal.
    pub fn new(position: f64, min: f64, max: f64, max_vel: f64) -> Self {
        Self { position, velocity: 0.0, goal: position, effort_ma: 0.0, status: MotorStatus::Ok, min, max, max_vel }
    }

    /// Sets the target angle (rad), clamped to the limits; a non-finite goal is ignored.
    pub fn set_goal(&mut self, goal: f64) {
        if goal.is_finite() {
            // A Dynamixel clamps goals to its angle limits.
            self.goal = goal.clamp(self.min, self.max);
        }
    }

    /// Advances one control period.
    pub fn track(&mut self, dt: f64) {
        if self.status != MotorStatus::Ok {
            self.velocity = 0.0;
            return;
        }
        let max_step = self.max_vel * dt;
        let step = (self.goal - self.position).clamp(-max_step, max_step);
        self.position += step;
        self.velocity = if dt > 0.0 { step / dt } else { 0.0 };
    }

    /// Sets the effort from the torque the joint must exert; returns true when this trips
    /// the protective shutdown.
    pub fn load(&mut self, effort_ma: f64, shutdown_ma: f64) -> bool {
        if self.status != MotorStatus::Ok {
            self.effort_ma = 0.0;
            return false;
        }
        if !effort_ma.is_finite() || effort_ma.abs() > shutdown_ma {
            self.status = MotorStatus::Shutdown;
            self.effort_ma = 0.0;
            self.velocity = 0.0;
            return true;
        }
        self.effort_ma = effort_ma;
        false
    }

    /// Position-loop stiffness now, N*m/rad: [`JOINT_STIFFNESS_NM_PER_RAD`] when driving, that
    /// times [`LIMP_STIFFNESS_FRACTION`] when shut down.
    pub fn stiffness(&self) -> f64 {
        match self.status {
            MotorStatus::Ok => JOINT_STIFFNESS_NM_PER_RAD,
            MotorStatus::Shutdown | MotorStatus::TorqueOff => JOINT_STIFFNESS_NM_PER_RAD * LIMP_STIFFNESS_FRACTION,
        }
    }

    /// Torque off (limp, no effort, no tracking) or back on, holding where the joint is. A
    /// shut-down motor stays shut down: only a power cycle brings it back.
    pub fn set_torque(&mut self, on: bool) {
        match (self.status, on) {
            (MotorStatus::Ok, false) => {
                self.status = MotorStatus::TorqueOff;
                self.effort_ma = 0.0;
                self.velocity = 0.0;
            }
            (MotorStatus::TorqueOff, true) => {
                self.status = MotorStatus::Ok;
                self.goal = self.position;
            }
            _ => {}
        }
    }

    /// The joint as the driver reports it.
    pub fn state(&self) -> JointState {
        JointState { position: self.position, velocity: self.velocity, effort_ma: self.effort_ma, status: self.status }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tracks_at_most_max_velocity_and_clamps_goals() {
        let mut s = Servo::new(0.0, -1.0, 1.0, 5.0);
        s.set_goal(2.0);
        s.track(0.01);
        assert!((s.position - 0.05).abs() < 1e-12 && (s.velocity - 5.0).abs() < 1e-9);
        for _ in 0..100 {
            s.track(0.01);
        }
        assert_eq!(s.position, 1.0);
        s.set_goal(f64::NAN);
        assert_eq!(s.goal, 1.0);
    }

    #[test]
    fn torque_off_goes_limp_and_on_holds_where_it_is() {
        let mut s = Servo::new(0.0, -1.0, 1.0, 5.0);
        s.set_goal(0.5);
        s.set_torque(false);
        s.track(0.01);
        assert_eq!((s.position, s.status), (0.0, MotorStatus::TorqueOff), "no tracking");
        assert!(!s.load(9000.0, 3500.0) && s.effort_ma == 0.0, "no effort, no trip");
        assert!(s.stiffness() < JOINT_STIFFNESS_NM_PER_RAD);
        s.set_torque(true);
        s.track(0.01);
        assert_eq!((s.position, s.goal, s.status), (0.0, 0.0, MotorStatus::Ok), "holds where it was");
    }

    #[test]
    fn shutdown_latches_and_goes_limp() {
        let mut s = Servo::new(0.0, -1.0, 1.0, 5.0);
        assert!(!s.load(3400.0, 3500.0));
        assert_eq!(s.effort_ma, 3400.0);
        assert!(s.load(-3600.0, 3500.0));
        assert_eq!(s.status, MotorStatus::Shutdown);
        assert_eq!(s.effort_ma, 0.0);
        s.set_goal(0.5);
        s.track(0.01);
        assert_eq!(s.position, 0.0);
        assert!(!s.load(100.0, 3500.0));
        assert_eq!(s.state().status, MotorStatus::Shutdown);
        assert!(s.stiffness() < JOINT_STIFFNESS_NM_PER_RAD);
    }
}
