//! What can be wrong with a ROS 2 message from outside.

use thiserror::Error;

/// Why a ROS 2 message could not be read or used. Every variant names what was expected.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum Ros2Error {
    /// Fewer bytes than the 4-byte CDR encapsulation header.
    #[error("CDR payload of {0} bytes has no encapsulation header (4 bytes)")]
    NoHeader(usize),
    /// An encapsulation other than plain CDR (big or little endian), e.g. XCDR2.
    #[error("CDR encapsulation {0:02x}{1:02x} is not plain CDR (0000 big endian or 0001 little endian)")]
    Encapsulation(u8, u8),
    /// The body does not decode as the message type (truncated, a bad length or string).
    #[error("{type_name}: {detail}")]
    Cdr {
        /// The ROS 2 type expected, e.g. `sensor_msgs/msg/JointState`.
        type_name: &'static str,
        /// What the decoder found.
        detail: String,
    },
    /// A sample announced another type than the one expected (rmw_zenoh key or bag schema).
    #[error("type mismatch: expected {expected}, got {got}")]
    TypeMismatch {
        /// Type name and hash expected.
        expected: String,
        /// Type name and hash found.
        got: String,
    },
    /// A topic or type name that cannot be keyed.
    #[error("{0}")]
    Key(String),
    /// An rmw_zenoh attachment of the wrong shape.
    #[error("rmw_zenoh attachment: {0}")]
    Attachment(String),
    /// Joint states that do not give all 30 joints.
    #[error("joint states: {0}")]
    Joints(String),
    /// A body pose (`/shc/pose`) that is not one.
    #[error("body pose: {0}")]
    BodyPose(String),
    /// A bag that cannot be read, or has no such topic.
    #[error("bag: {0}")]
    Bag(String),
    /// A cloud or image that cannot be made into points.
    #[error("{0}")]
    Cloud(String),
}
