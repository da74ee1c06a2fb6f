//! Pacing a simulated robot's ticks to the wall clock, never faster than it.

use std::time::{Duration, Instant};

/// When each tick of a simulated robot is due on the wall clock. Its clock runs at the wall
/// clock's rate while the machine keeps up; a tick that ends more than one control period
/// late moves the anchor to now, so the robot's clock falls behind the wall clock instead of
/// racing to catch up. Catching up ran the simulation several times faster than real time for
/// a while, and every timeout measured on the robot's clock (E-Stop endpoints, leases) shrank
/// as much on the wall clock: the soak saw robots settle while their endpoints checked in on
/// time.
#[derive(Debug, Clone, Copy)]
pub struct Pacer {
    wall: Instant,
    robot: f64,
}

impl Pacer {
    /// Anchored now, at robot time `robot_now`, s.
    pub fn new(robot_now: f64) -> Self {
        Self { wall: Instant::now(), robot: robot_now }
    }

    /// When the tick that brought the robot to `robot_now` is due.
    pub fn due(&self, robot_now: f64) -> Instant {
        self.wall + Duration::from_secs_f64((robot_now - self.robot).max(0.0))
    }

    /// Paces the tick that brought the robot to `robot_now`: `serve` waits (serving what comes)
    /// until the tick is due, then [`Pacer::settle`] with the control `period`, s.
    pub fn pace<E>(
        &mut self,
        robot_now: f64,
        period: f64,
        serve: impl FnOnce(Instant) -> Result<(), E>,
    ) -> Result<(), E> {
        let due = self.due(robot_now);
        let served = serve(due);
        self.settle(due, robot_now, period);
        served
    }

    /// After the wait for the tick due at `due`: more than `period` late, the anchor moves to
    /// now (the lost time is not made up).
    pub fn settle(&mut self, due: Instant, robot_now: f64, period: f64) {
        let now = Instant::now();
        if now.saturating_duration_since(due).as_secs_f64() > period {
            *self = Self { wall: now, robot: robot_now };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_late_tick_moves_the_anchor_and_a_timely_one_does_not() {
        let mut p = Pacer::new(0.0);
        let due = p.due(0.01);
        assert!(due > p.wall && due - p.wall == Duration::from_millis(10));
        // On time (not yet due): unchanged.
        let before = p;
        p.settle(due, 0.01, 0.01);
        assert_eq!((p.wall, p.robot), (before.wall, before.robot));
        // Half a second late at robot time 0.02: the next tick is due a period after now, not
        // in the past.
        let late = Instant::now() - Duration::from_millis(500);
        p.settle(late, 0.02, 0.01);
        assert_eq!(p.robot, 0.02);
        let next = p.due(0.03);
        assert!(next > Instant::now(), "the next tick is due in the future");
        assert!((next - p.wall).abs_diff(Duration::from_millis(10)) < Duration::from_micros(1));
    }
}
