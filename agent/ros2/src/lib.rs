//! ROS 2 on Zenoh without a ROS installation: the messages legi exchanges with OpenSHC and a
//! RealSense D435 (CDR, as rmw_zenoh and zenoh-bridge-ros2dds carry them), and their
//! conversion into legi's types (pure), and a robot behind `RobotIo` on them (`robot`, the thin
//! shell with the Zenoh session and the clock).

#![warn(missing_docs)]

pub mod attachment;
pub mod bag;
pub mod cdr;
pub mod cloud;
pub mod config;
pub mod error;
pub mod fuzz;
pub mod joints;
pub mod keys;
pub mod msg;
pub mod remote;
#[cfg(feature = "robot")]
pub mod robot;

pub use error::Ros2Error;
