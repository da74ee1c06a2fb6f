//! Following a plan on a robot, tick by tick, with the overload monitor watching: the
//! paper's loop (Section 2.2, "Leg Overload Detection"). The robot is the injected
//! `RobotIo` boundary (simulator or hardware), which also owns time.

use crate::behaviour::Behaviour;
use crate::error::PlanError;
use crate::motion::{run_trajectory, ExecOutcome, JointTrajectory, StopReason};
use crate::overload::{Overload, OverloadMonitor};
use crate::plan::Plan;
use crate::planner::{Planner, StartJoints};
use crate::target::ObstacleTarget;
use legi_core::{LegId, RobotError, RobotIo, RobotState};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum ExecuteError {
    #[error("robot: {0}")]
    Robot(#[from] RobotError),
    #[error("recovery plan: {0}")]
    Recovery(#[from] PlanError),
    #[error("a motor shut down at tick {tick}: the robot must be checked before it moves again")]
    Shutdown { tick: usize },
}

#[derive(Debug, Clone, PartialEq)]
pub struct ExecutionReport {
    /// The plan ran to its last sample.
    pub completed: bool,
    /// Ticks of the plan that were commanded.
    pub ticks: usize,
    /// What stopped it, if anything did.
    pub overload: Option<Overload>,
    /// The return-to-stance (or alternative) plan that ran after an overload.
    pub recovery: Option<Plan>,
    pub recovery_ticks: usize,
    /// Joint angles of the moving legs when it all ended, as the robot reports them.
    pub final_joints: Vec<(LegId, [f64; 5])>,
}

/// Command each sample in turn (through [`run_trajectory`], the workspace's one executor);
/// after every tick read the efforts of the legs in use and
/// feed them to `monitor`. On overload, abandon the plan at that tick, plan the recovery
/// from the joint angles reached (return-to-stance unless `alternative`), and follow it
/// (the monitor is not re-armed: the recovery must run to protect the motors).
pub fn execute(
    plan: &Plan,
    planner: &Planner,
    robot: &mut dyn RobotIo,
    monitor: &mut OverloadMonitor,
    alternative: Option<&Behaviour>,
) -> Result<ExecutionReport, ExecuteError> {
    let push = JointTrajectory::from_plan(plan);
    let legs = push.legs.clone();
    let mut overload = None;
    let report = {
        let mut check = |s: &RobotState| {
            let efforts: Vec<(LegId, [f64; 5])> = legs.iter().map(|&l| (l, s.leg_efforts(l))).collect();
            monitor.tick(&efforts).map(|o| {
                overload = Some(o);
                StopReason::Overload { leg: o.leg, joint: o.joint.index(), effort_ma: o.effort_ma }
            })
        };
        run_trajectory(robot, &push, &mut check, &mut |_, _| {})?
    };
    if let ExecOutcome::Stopped { reason: StopReason::MotorShutdown { .. }, at_tick } = report.outcome {
        return Err(ExecuteError::Shutdown { tick: at_tick + 1 });
    }
    let reached: Vec<(LegId, [f64; 5])> = legs.iter().copied().zip(report.reached.iter().copied()).collect();
    let Some(o) = overload else {
        return Ok(ExecutionReport {
            completed: true,
            ticks: report.ticks,
            overload: None,
            recovery: None,
            recovery_ticks: 0,
            final_joints: reached,
        });
    };

    let state = robot.joint_states()?;
    let mut start = StartJoints::stance(planner.model());
    for l in LegId::ALL {
        start.set(l, state.leg_positions(l));
    }
    let target: Option<&ObstacleTarget> = plan.target.as_ref();
    let recovery = planner.plan_recovery(&reached, &start, alternative, target)?;
    let back = run_trajectory(robot, &JointTrajectory::from_plan(&recovery), &mut |_| None, &mut |_, _| {})?;
    if let ExecOutcome::Stopped { reason: StopReason::MotorShutdown { .. }, at_tick } = back.outcome {
        return Err(ExecuteError::Shutdown { tick: report.ticks + at_tick + 1 });
    }
    let final_joints = legs.iter().copied().zip(back.reached.iter().copied()).collect();
    Ok(ExecutionReport {
        completed: false,
        ticks: report.ticks,
        overload: Some(o),
        recovery: Some(recovery),
        recovery_ticks: back.ticks,
        final_joints,
    })
}
