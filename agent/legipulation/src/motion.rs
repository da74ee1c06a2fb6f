//! Follows a sampled joint trajectory on a robot, one control tick at a time, and lets a
//! monitor stop it at the tick it sees trouble. The one executor of the workspace: the
//! agent's control loop steps a [`Motion`] between other work; [`run_trajectory`] runs one
//! to its end.

use legi_core::{BodyPose, LegId, LegJointCommand, RobotError, RobotIo, RobotState, JOINTS_PER_LEG};

/// Joint angles for the legs in use, one row per control tick.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct JointTrajectory {
    /// Control period the rows are sampled at, s.
    pub dt: f64,
    /// The legs it moves, in the order of each row's entries.
    pub legs: Vec<LegId>,
    /// `rows[k][i]` = angles of `legs[i]` at tick k.
    pub rows: Vec<Vec<[f64; JOINTS_PER_LEG]>>,
    /// The body's pose at each row, when the motion poses it (empty: the body is not
    /// commanded).
    pub body: Vec<BodyPose>,
}

impl JointTrajectory {
    /// Time to follow every row, s: rows times `dt`.
    pub fn duration(&self) -> f64 {
        self.rows.len() as f64 * self.dt
    }

    /// One row per control tick; a leg whose samples end early holds its last pose. The
    /// first sample is the start pose the legs already hold, so it is skipped. A posed plan
    /// also moves the standing legs (after the moving ones in each row) and the body.
    pub fn from_plan(plan: &crate::Plan) -> Self {
        let len = plan.legs.iter().map(|l| l.samples.len()).max().unwrap_or(0);
        let support = plan.posing.as_ref().map_or(&[][..], |p| p.support.as_slice());
        let rows = (1..len)
            .map(|k| {
                plan.legs
                    .iter()
                    .filter_map(|l| l.samples.get(k).or_else(|| l.samples.last()).map(|s| s.joints))
                    .chain(support.iter().filter_map(|t| t.joints.get(k).or_else(|| t.joints.last()).copied()))
                    .collect()
            })
            .collect();
        let body = plan.posing.as_ref().map_or_else(Vec::new, |p| {
            (1..len).map(|k| p.body.get(k).or_else(|| p.body.last()).copied().unwrap_or_default()).collect()
        });
        let legs = plan.legs.iter().map(|l| l.leg).chain(support.iter().map(|t| t.leg)).collect();
        Self { dt: plan.time_delta, legs, rows, body }
    }
}

/// Why a motion stopped before its end.
#[derive(Debug, Clone, PartialEq)]
pub enum StopReason {
    /// The overload monitor saw a joint over its threshold.
    Overload {
        /// The leg.
        leg: LegId,
        /// Joint index, 0 = coxa .. 4 = tarsus.
        joint: usize,
        /// The effort that tripped the monitor, mA.
        effort_ma: f64,
    },
    /// Someone asked to stop (operator abort, lease loss, E-Stop).
    Requested(String),
    /// A motor shut itself down.
    MotorShutdown {
        /// The leg.
        leg: LegId,
        /// Joint index, 0 = coxa .. 4 = tarsus.
        joint: usize,
    },
}

/// How a motion ended.
#[derive(Debug, Clone, PartialEq)]
pub enum ExecOutcome {
    /// Every row was followed.
    Completed,
    /// Stopped before the end.
    Stopped {
        /// Why.
        reason: StopReason,
        /// The 0-based tick it stopped at (the last tick run).
        at_tick: usize,
    },
}

/// What the loop saw at one tick, for telemetry and plots.
#[derive(Debug, Clone, PartialEq)]
pub struct TickRecord {
    /// 0-based tick of the motion.
    pub tick: usize,
    /// Robot clock after the tick, s.
    pub time: f64,
    /// Joint targets commanded this tick, rad, per leg in use.
    pub commanded: Vec<[f64; JOINTS_PER_LEG]>,
    /// The robot's joints as read after the tick.
    pub state: RobotState,
}

/// What a finished motion did.
#[derive(Debug, Clone, PartialEq)]
pub struct ExecReport {
    /// Completed, or why and when it stopped.
    pub outcome: ExecOutcome,
    /// Ticks run.
    pub ticks: usize,
    /// Peak |effort| per leg in use and joint over the motion, mA.
    pub peak_effort_ma: Vec<[f64; JOINTS_PER_LEG]>,
    /// The joint angles reached when the motion ended, per leg in use.
    pub reached: Vec<[f64; JOINTS_PER_LEG]>,
}

/// A trajectory being followed, one tick per [`Motion::step`]: the agent's control loop steps
/// it between other work (commands, telemetry); [`run_trajectory`] runs it to the end.
#[derive(Debug, Clone)]
pub struct Motion {
    trajectory: JointTrajectory,
    next: usize,
    peak: Vec<[f64; JOINTS_PER_LEG]>,
    reached: Vec<[f64; JOINTS_PER_LEG]>,
}

/// What one step did.
#[derive(Debug, Clone, PartialEq)]
pub enum Step {
    /// One more tick ran; there are more.
    Running,
    /// The motion ended at this step (completed, or stopped by the check or a motor).
    Finished(ExecReport),
}

impl Motion {
    /// A motion at its first row, with the legs' present angles as "reached". Refuses a
    /// trajectory whose rows do not each hold one entry per leg.
    pub fn start<R: RobotIo + ?Sized>(robot: &mut R, trajectory: JointTrajectory) -> Result<Self, RobotError> {
        let n = trajectory.legs.len();
        if let Some((k, row)) = trajectory.rows.iter().enumerate().find(|(_, r)| r.len() != n) {
            return Err(RobotError::InvalidCommand(format!("trajectory row {k} has {} legs, expected {n}", row.len())));
        }
        let s = robot.joint_states()?;
        let reached = trajectory.legs.iter().map(|l| s.leg_positions(*l)).collect();
        Ok(Self { peak: vec![[0.0; JOINTS_PER_LEG]; n], reached, trajectory, next: 0 })
    }

    /// The legs it moves.
    pub fn legs(&self) -> &[LegId] {
        &self.trajectory.legs
    }

    /// Ticks done so far.
    pub fn ticks(&self) -> usize {
        self.next
    }

    /// The body's pose as this motion last commanded it; None if it does not pose the body
    /// (or has not started).
    pub fn body(&self) -> Option<BodyPose> {
        self.next.checked_sub(1).and_then(|k| self.trajectory.body.get(k)).copied()
    }

    fn report(&self, outcome: ExecOutcome) -> ExecReport {
        ExecReport { outcome, ticks: self.next, peak_effort_ma: self.peak.clone(), reached: self.reached.clone() }
    }

    /// Commands the first row at once, without waiting for the tick: an approved motion
    /// starts when it is approved, not at the next tick boundary. The first step commands
    /// the same row again and waits the tick.
    pub fn prime<R: RobotIo + ?Sized>(&self, robot: &mut R) -> Result<bool, RobotError> {
        let Some(row) = self.trajectory.rows.first() else { return Ok(false) };
        if let Some(b) = self.trajectory.body.first() {
            robot.command_body(*b)?;
        }
        let commands: Vec<LegJointCommand> =
            self.trajectory.legs.iter().zip(row).map(|(leg, q)| LegJointCommand { leg: *leg, positions: *q }).collect();
        robot.command_joints(&commands)?;
        Ok(true)
    }

    /// Ends the motion between ticks (an abort, an E-Stop): the legs stay where they are.
    pub fn stop(&self, reason: StopReason) -> ExecReport {
        self.report(ExecOutcome::Stopped { reason, at_tick: self.next.saturating_sub(1) })
    }

    /// Commands the next row, waits one tick, reads the state; `check` may stop the motion.
    pub fn step<R: RobotIo + ?Sized>(
        &mut self,
        robot: &mut R,
        check: &mut dyn FnMut(&RobotState) -> Option<StopReason>,
    ) -> Result<(Step, Option<TickRecord>), RobotError> {
        let k = self.next;
        let Some(row) = self.trajectory.rows.get(k) else {
            return Ok((Step::Finished(self.report(ExecOutcome::Completed)), None));
        };
        if let Some(b) = self.trajectory.body.get(k) {
            robot.command_body(*b)?;
        }
        let commands: Vec<LegJointCommand> =
            self.trajectory.legs.iter().zip(row).map(|(leg, q)| LegJointCommand { leg: *leg, positions: *q }).collect();
        robot.command_joints(&commands)?;
        let time = robot.wait_tick()?;
        let state = robot.joint_states()?;
        for (i, leg) in self.trajectory.legs.iter().enumerate() {
            let e = state.leg_efforts(*leg);
            for j in 0..JOINTS_PER_LEG {
                self.peak[i][j] = self.peak[i][j].max(e[j].abs());
            }
            self.reached[i] = state.leg_positions(*leg);
        }
        self.next = k + 1;
        let record = TickRecord { tick: k, time, commanded: row.clone(), state };
        let shutdown = self.trajectory.legs.iter().find_map(|leg| {
            record.state.leg(*leg).iter().position(|j| j.status == legi_core::MotorStatus::Shutdown).map(|j| (*leg, j))
        });
        let stopped = match shutdown {
            Some((leg, joint)) => Some(StopReason::MotorShutdown { leg, joint }),
            None => check(&record.state),
        };
        let step = match stopped {
            Some(reason) => Step::Finished(self.report(ExecOutcome::Stopped { reason, at_tick: k })),
            None if self.next == self.trajectory.rows.len() => Step::Finished(self.report(ExecOutcome::Completed)),
            None => Step::Running,
        };
        Ok((step, Some(record)))
    }
}

/// Runs `trajectory` on `robot`. After every tick `check` sees the state and may stop the
/// motion (the overload monitor, an abort flag); `observe` sees every tick. A robot error ends
/// the run with that error: the caller decides how to make the robot safe.
pub fn run_trajectory<R: RobotIo + ?Sized>(
    robot: &mut R,
    trajectory: &JointTrajectory,
    check: &mut dyn FnMut(&RobotState) -> Option<StopReason>,
    observe: &mut dyn FnMut(&R, &TickRecord),
) -> Result<ExecReport, RobotError> {
    let mut motion = Motion::start(robot, trajectory.clone())?;
    loop {
        let (step, record) = motion.step(robot, check)?;
        if let Some(r) = &record {
            observe(robot, r);
        }
        if let Step::Finished(report) = step {
            return Ok(report);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use legi_core::{DepthFrame, JointState, LegTipCommand, MotorStatus};

    /// A robot whose joints reach their command in one tick and whose effort is proportional
    /// to the commanded coxat angle: enough to test the loop's bookkeeping, not physics.
    struct Ideal {
        t: f64,
        state: RobotState,
        ma_per_rad: f64,
    }

    impl RobotIo for Ideal {
        fn control_period(&self) -> f64 {
            0.01
        }
        fn time(&self) -> f64 {
            self.t
        }
        fn wait_tick(&mut self) -> Result<f64, RobotError> {
            self.t += 0.01;
            self.state.time = self.t;
            Ok(self.t)
        }
        fn joint_states(&mut self) -> Result<RobotState, RobotError> {
            Ok(self.state.clone())
        }
        fn command_joints(&mut self, commands: &[LegJointCommand]) -> Result<(), RobotError> {
            for c in commands {
                for (j, q) in c.positions.iter().enumerate() {
                    let effort = if j == 1 { q * self.ma_per_rad } else { 0.0 };
                    self.state.joints[c.leg.index()][j] =
                        JointState { position: *q, velocity: 0.0, effort_ma: effort, status: MotorStatus::Ok };
                }
            }
            Ok(())
        }
        fn command_tips(&mut self, _: &[LegTipCommand]) -> Result<(), RobotError> {
            Err(RobotError::InvalidCommand("not supported".into()))
        }
        fn depth_frame(&mut self) -> Result<DepthFrame, RobotError> {
            Err(RobotError::NoFrame("no camera".into()))
        }
    }

    fn ramp(n: usize) -> JointTrajectory {
        JointTrajectory {
            dt: 0.01,
            legs: vec![LegId::AR],
            rows: (0..n).map(|k| vec![[0.0, k as f64 * 0.01, 0.0, 0.0, 0.0]]).collect(),
            body: Vec::new(),
        }
    }

    #[test]
    fn completes_and_reports_peaks() {
        let mut r = Ideal { t: 0.0, state: RobotState::default(), ma_per_rad: 1000.0 };
        let mut seen = 0;
        let rep = run_trajectory(&mut r, &ramp(100), &mut |_| None, &mut |_, _| seen += 1).ok();
        let rep = rep.as_ref();
        assert_eq!(rep.map(|r| &r.outcome), Some(&ExecOutcome::Completed));
        assert_eq!(seen, 100);
        let peak = rep.map(|r| r.peak_effort_ma[0][1]).unwrap_or(0.0);
        assert!((peak - 990.0).abs() < 1e-9, "{peak}");
    }

    #[test]
    fn stops_at_the_first_tick_the_check_fires() {
        let mut r = Ideal { t: 0.0, state: RobotState::default(), ma_per_rad: 1000.0 };
        let mut check = |s: &RobotState| {
            let e = s.leg_efforts(LegId::AR)[1];
            (e.abs() > 500.0).then_some(StopReason::Overload { leg: LegId::AR, joint: 1, effort_ma: e })
        };
        let rep = run_trajectory(&mut r, &ramp(100), &mut check, &mut |_, _| {}).ok();
        match rep.map(|r| r.outcome) {
            Some(ExecOutcome::Stopped { at_tick, reason: StopReason::Overload { effort_ma, .. } }) => {
                assert_eq!(at_tick, 51, "first tick over 500 mA is k = 51 (510 mA)");
                assert!(effort_ma > 500.0);
            }
            other => panic!("expected an overload stop, got {other:?}"),
        }
    }

    #[test]
    fn malformed_trajectory_is_an_error_not_a_panic() {
        let mut r = Ideal { t: 0.0, state: RobotState::default(), ma_per_rad: 1.0 };
        let mut t = ramp(3);
        t.rows[1].push([0.0; 5]);
        assert!(matches!(
            run_trajectory(&mut r, &t, &mut |_| None, &mut |_, _| {}),
            Err(RobotError::InvalidCommand(_))
        ));
    }
}
