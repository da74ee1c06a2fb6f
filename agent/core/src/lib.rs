//! Types every part of legi shares: poses, point clouds, leg and joint names, the robot
//! boundary ([`RobotIo`]) and the clock. Nothing here does I/O.
//!
//! Frames follow ROS REP-103: the body frame has x forward, y left, z up, with the floor near
//! z = 0 under the robot's centre. Units are SI; motor effort is in mA, as CSIRO's Dynamixel
//! driver reports it.

#![warn(missing_docs)]

pub mod clock;
pub mod cloud;
pub mod cloud_view;
pub mod frame_cloud;
pub mod key_point;
pub mod legs;
pub mod pose;
pub mod robot;

pub use clock::{Clock, ManualClock};
pub use cloud::{CloudError, PointCloud};
pub use cloud_view::{CloudView, PointLayout, StridedPoints};
pub use frame_cloud::{FrameCloud, RawCloud, SharedBytes};
pub use key_point::KeyPoint;
pub use legs::{JointId, LegId, JOINTS_PER_LEG, LEG_COUNT};
pub use pose::Pose;
pub use robot::{
    BodyPose, DepthFrame, JointState, LegJointCommand, LegTipCommand, MotorStatus, RobotError, RobotIo, RobotState,
};
