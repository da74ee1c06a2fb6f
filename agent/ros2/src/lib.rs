//! ROS 2 on Zenoh without a ROS installation: the messages legi exchanges with OpenSHC and a
//! RealSense D435 (CDR, as rmw_zenoh and zenoh-bridge-ros2dds carry them), and their
//! conversion into legi's types. Pure: no I/O here; the Zenoh session lives in the robot
//! driver that uses it.

#![warn(missing_docs)]

pub mod attachment;
pub mod cdr;
pub mod cloud;
pub mod error;
pub mod keys;
pub mod msg;

pub use error::Ros2Error;
