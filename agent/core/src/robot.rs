//! The one boundary through which the agent sees and moves a robot. The simulator implements
//! it; a hardware driver (e.g. over CSIRO's `dynamixel_interface` and OpenSHC) can implement
//! it later without the algorithms noticing.

use crate::frame_cloud::FrameCloud;
use crate::legs::{LegId, JOINTS_PER_LEG, LEG_COUNT};
use crate::pose::Pose;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// One joint as the motor driver reports it.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct JointState {
    /// rad, in the model's joint convention (DH zero).
    pub position: f64,
    /// rad/s.
    pub velocity: f64,
    /// Dynamixel effort in mA (present current), signed by direction.
    pub effort_ma: f64,
    /// Driving, or shut down after passing its protective limit.
    pub status: MotorStatus,
}

/// Whether a motor is driving. A motor that passed its protective limit shuts down, goes
/// limp and stays off until power-cycled, as Dynamixels do.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum MotorStatus {
    /// Driving: follows its position target.
    #[default]
    Ok,
    /// Passed its protective limit: no longer follows targets until power-cycled.
    Shutdown,
    /// Switched off on purpose (an E-Stop cut): limp, follows no target and reports no
    /// effort until switched on again ([`RobotIo::set_motors`]).
    TorqueOff,
}

/// All 30 joints at one instant, indexed `[leg.index()][joint.index()]`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RobotState {
    /// Robot clock, s.
    pub time: f64,
    /// Every joint, `[leg.index()][joint.index()]`.
    pub joints: [[JointState; JOINTS_PER_LEG]; LEG_COUNT],
}

impl RobotState {
    /// The five joints of `leg`, body to tip.
    pub fn leg(&self, leg: LegId) -> &[JointState; JOINTS_PER_LEG] {
        &self.joints[leg.index()]
    }

    /// Joint angles of `leg`, body to tip, rad.
    pub fn leg_positions(&self, leg: LegId) -> [f64; JOINTS_PER_LEG] {
        self.joints[leg.index()].map(|j| j.position)
    }

    /// Signed efforts of `leg`'s motors, body to tip, mA.
    pub fn leg_efforts(&self, leg: LegId) -> [f64; JOINTS_PER_LEG] {
        self.joints[leg.index()].map(|j| j.effort_ma)
    }

    /// True when any of the 30 motors has shut down.
    pub fn any_shutdown(&self) -> bool {
        self.joints.iter().flatten().any(|j| j.status == MotorStatus::Shutdown)
    }
}

/// Joint position targets for one leg, rad.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegJointCommand {
    /// The leg to move.
    pub leg: LegId,
    /// Target angle of each joint, body to tip, rad (DH zero).
    pub positions: [f64; JOINTS_PER_LEG],
}

/// A tip pose target for one leg in the body frame; the implementation solves the inverse
/// kinematics (as OpenSHC does for a leg in MANUAL mode).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegTipCommand {
    /// The leg to move.
    pub leg: LegId,
    /// Target tip pose in base_link (the body frame), m. An implementation may use only the
    /// position, as OpenSHC's MANUAL mode and the simulator do (tarsus pointing down).
    pub tip: Pose,
}

/// Where the body stands over its feet: base_link's shift and turn from its neutral pose (centred
/// over base_footprint at the stance clearance), in base_footprint axes, m and rad. A hexapod
/// poses its body this way with its feet planted to reach further (OpenSHC's body posing).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct BodyPose {
    /// Forward shift, m.
    pub x: f64,
    /// Leftward shift, m.
    pub y: f64,
    /// Turn about z, rad (counter-clockwise seen from above).
    pub yaw: f64,
}

impl BodyPose {
    /// The neutral pose: no shift, no turn.
    pub const NEUTRAL: BodyPose = BodyPose { x: 0.0, y: 0.0, yaw: 0.0 };

    /// All three components finite.
    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.yaw.is_finite()
    }

    /// `self` at `s` = 0, `to` at `s` = 1, componentwise.
    pub fn lerp(&self, to: &BodyPose, s: f64) -> BodyPose {
        BodyPose {
            x: self.x + (to.x - self.x) * s,
            y: self.y + (to.y - self.y) * s,
            yaw: self.yaw + (to.yaw - self.yaw) * s,
        }
    }
}

/// One depth frame with where the camera was when it was taken.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthFrame {
    /// Robot clock at capture, s.
    pub time: f64,
    /// Points in the camera's optical frame (x right, y down, z forward).
    pub cloud: FrameCloud,
    /// The optical frame's pose in base_footprint: the body's axes (REP-103) with the origin
    /// on the floor under the body centre, the "robot frame" perception works in.
    pub camera_pose: Pose,
}

/// Why the robot could not do what the agent asked. Each carries a human-readable detail.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum RobotError {
    /// The agent cannot reach the robot (or its driver) any more.
    #[error("robot connection lost: {0}")]
    Disconnected(String),
    /// The robot refused a command it cannot carry out (a non-finite target, a tip pose it
    /// cannot solve); a refused batch changes nothing.
    #[error("command refused: {0}")]
    InvalidCommand(String),
    /// The camera had no frame to give.
    #[error("no depth frame available: {0}")]
    NoFrame(String),
    /// The robot reported a fault of its own, e.g. a driver error.
    #[error("robot fault: {0}")]
    Fault(String),
}

/// What the agent needs of a robot. Time belongs to the robot: [`RobotIo::wait_tick`] blocks
/// on hardware until the next control period and steps the physics in simulation, so the
/// same control loop runs in both.
pub trait RobotIo: Send {
    /// Control period, s (OpenSHC's `time_delta`).
    fn control_period(&self) -> f64;
    /// The robot's clock, s.
    fn time(&self) -> f64;
    /// Let one control period pass; returns the new robot time.
    fn wait_tick(&mut self) -> Result<f64, RobotError>;
    /// All 30 joints as the motors report them now.
    fn joint_states(&mut self) -> Result<RobotState, RobotError>;
    /// Sets joint position targets for the legs named; the motors move towards them over the
    /// following ticks. Legs not named keep their targets.
    fn command_joints(&mut self, commands: &[LegJointCommand]) -> Result<(), RobotError>;
    /// Sets tip pose targets for the legs named; the robot solves the joints. Legs not named keep
    /// their targets.
    fn command_tips(&mut self, commands: &[LegTipCommand]) -> Result<(), RobotError>;
    /// The latest depth frame with the camera's pose in base_footprint.
    fn depth_frame(&mut self) -> Result<DepthFrame, RobotError>;
    /// Sets the body's pose over its feet (from the next tick); legs keep their joint targets,
    /// so the agent commands the standing legs' joints with it to keep their feet planted. A
    /// robot that cannot pose its body refuses (the default).
    fn command_body(&mut self, pose: BodyPose) -> Result<(), RobotError> {
        Err(RobotError::InvalidCommand(format!("this robot cannot pose its body (asked for {pose:?})")))
    }
    /// Switches every motor's torque off (`false`: limp, as an E-Stop cut needs) or back on
    /// (`true`: each joint holds where it is). A robot that cannot refuses (the default): the
    /// agent then holds the joints frozen and says so.
    fn set_motors(&mut self, on: bool) -> Result<(), RobotError> {
        Err(RobotError::InvalidCommand(format!(
            "this robot cannot switch its motors {} from the agent",
            if on { "on" } else { "off" }
        )))
    }
}
