//! Kinematics of a hexapod with five joints per leg (CSIRO's Bullet, the public proxy for
//! Weaver): the robot model file, forward kinematics, link frames, the geometric Jacobian,
//! damped-least-squares inverse kinematics within joint limits, static joint torques and the
//! Dynamixel motor model that turns torque into the effort (mA) the driver reports.
//!
//! Pure library: the model is parsed from a string; nothing here reads files or clocks.
//! Everything is in `base_link` (OpenSHC's body frame, REP-103: x forward, y left, z up).

#![warn(missing_docs)]
// Loops over joint numbers index several per-joint arrays at once, as the maths reads.
#![allow(clippy::needless_range_loop)]

mod chain;
mod dh;
mod error;
mod ik;
mod leg;
mod model;
mod motor;
pub mod support;

pub use chain::{Chain, JointFrames};
pub use dh::DhRow;
pub use error::{KinematicsError, ModelError};
pub use ik::{IkOptions, IkOutcome, IkSolution, IkWarm, OrientationTarget, TipTarget};
pub use leg::{JointLimit, LegModel};
pub use model::{BodyModel, RobotModel, BULLET_MODEL_TOML};
pub use motor::MotorModel;

/// Standard gravity in base_link on level ground, m/s^2.
pub const GRAVITY: nalgebra::Vector3<f64> = nalgebra::Vector3::new(0.0, 0.0, -9.81);
