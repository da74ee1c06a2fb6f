//! legi-sim: the simulated hexapod the agent runs against when there is no Weaver.
//!
//! A rapier3d world (floor with a named surface, the paper's objects as dynamic bodies),
//! a kinematic robot whose leg links follow the servoed joint angles and whose tips are
//! light dynamic balls held by a compliant spring (so pushes read true forces), Dynamixel
//! efforts from the torques the joints must exert, protective shutdown, a ray-cast D435 and
//! the static stability margin. [`SimRobot`] implements [`legi_core::RobotIo`].

#![warn(missing_docs)]

pub mod camera;
pub mod robot;
pub mod scenario;
pub mod servo;
pub mod stability;
pub mod surface;
pub mod world;

pub use camera::{DepthCamera, Intrinsics, RayScene};
pub use robot::{ContactEvent, ShutdownEvent, SimError, SimReport, SimRobot, TipReport, WorldHand};
pub use scenario::{CameraSettings, ObjectShape, ObjectSpec, PhysicsSettings, Scenario, ScenarioError, BUILTIN};
pub use stability::{convex_hull, signed_margin, StabilityReport};
pub use surface::{Material, Surface};
pub use world::{Footprint, ObjectState, World};
