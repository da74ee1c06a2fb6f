//! `agent run --robot ros --ros-config FILE`: where the robot's ROS 2 side is (domain, distro,
//! key style, the rmw_zenoh router), its topic names, and how its joints map onto the model's
//! (`agent/config/ros.toml` lists every default).

use crate::keys::{Distro, KeyStyle};
use legi_core::{JointId, LegId};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Topic names, fully qualified.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Topics {
    /// `sensor_msgs/JointState` from the motor driver (effort in mA).
    pub joint_states: String,
    /// `sensor_msgs/PointCloud2` from realsense2_camera; empty to use the depth image instead.
    pub cloud: String,
    /// `sensor_msgs/Image` (16UC1) used when `cloud` is empty.
    pub depth_image: String,
    /// `sensor_msgs/CameraInfo` of the depth image.
    pub camera_info: String,
    /// OpenSHC's body pose (`geometry_msgs/Twist`: offset from the neutral pose and roll, pitch,
    /// yaw); empty to take the body as always at its neutral pose.
    pub body_pose: String,
    /// OpenSHC's primary manipulated tip pose (`geometry_msgs/Pose`, base_link).
    pub primary_tip_pose: String,
    /// OpenSHC's secondary manipulated tip pose.
    pub secondary_tip_pose: String,
    /// `std_msgs/Int8`: 0 suspended, 1 operational.
    pub system_state: String,
    /// `std_msgs/Int8`: the robot state asked for.
    pub robot_state: String,
    /// `std_msgs/Int8`: the primary leg (0..5 = AR, BR, CR, CL, BL, AL; -1 none).
    pub primary_leg_selection: String,
    /// `std_msgs/Int8`: 0 walking, 1 manual.
    pub primary_leg_state: String,
    /// As `primary_leg_selection`, for the secondary leg.
    pub secondary_leg_selection: String,
    /// As `primary_leg_state`, for the secondary leg.
    pub secondary_leg_state: String,
}

impl Default for Topics {
    fn default() -> Self {
        let s = |t: &str| t.to_owned();
        Topics {
            joint_states: s("/joint_states"),
            cloud: s("/camera/camera/depth/color/points"),
            depth_image: s("/camera/camera/depth/image_rect_raw"),
            camera_info: s("/camera/camera/depth/camera_info"),
            body_pose: s("/shc/pose"),
            primary_tip_pose: s("/syropod_manipulation/primary_tip_pose"),
            secondary_tip_pose: s("/syropod_manipulation/secondary_tip_pose"),
            system_state: s("/syropod_remote/system_state"),
            robot_state: s("/syropod_remote/robot_state"),
            primary_leg_selection: s("/syropod_remote/primary_leg_selection"),
            primary_leg_state: s("/syropod_remote/primary_leg_state"),
            secondary_leg_selection: s("/syropod_remote/secondary_leg_selection"),
            secondary_leg_state: s("/syropod_remote/secondary_leg_state"),
        }
    }
}

/// How one joint's reading maps onto the model's angle: `model = sign * ros + offset`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointMapping {
    /// +1 or -1.
    #[serde(default = "one")]
    pub sign: f64,
    /// rad.
    #[serde(default)]
    pub offset: f64,
}

fn one() -> f64 {
    1.0
}

impl Default for JointMapping {
    fn default() -> Self {
        JointMapping { sign: 1.0, offset: 0.0 }
    }
}

/// The whole ROS side.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RosConfig {
    /// ROS_DOMAIN_ID.
    pub domain_id: u32,
    /// "jazzy" (type hashes in keys) or "humble".
    pub distro: String,
    /// "rmw_zenoh" or "bridge" (zenoh-bridge-ros2dds: bare topic keys, no attachments).
    pub key_style: String,
    /// Zenoh endpoints to connect to: the rmw_zenoh router (`rmw_zenohd`, tcp/...:7447).
    pub connect: Vec<String>,
    /// A Zenoh config file (JSON5) for the ROS session instead of the defaults.
    pub zenoh_config: Option<PathBuf>,
    /// This node's name and namespace in the ROS graph.
    pub node_name: String,
    /// Namespace, "/" for none.
    pub namespace: String,
    /// No joint state for this many control periods: the robot is disconnected.
    pub stale_periods: u32,
    /// Longest wait for the first joint states when connecting, s.
    pub connect_timeout_s: f64,
    /// How long OpenSHC takes to turn a leg MANUAL after it is asked, s: no tip pose is sent
    /// before (OpenSHC applies a tip pose it received earlier at once).
    pub manual_transition_s: f64,
    /// Topic names.
    pub topics: Topics,
    /// Per joint (`AR_coxa_joint`, ...), sign and offset from ROS to the model.
    pub joints: BTreeMap<String, JointMapping>,
}

impl Default for RosConfig {
    fn default() -> Self {
        RosConfig {
            domain_id: 0,
            distro: "jazzy".into(),
            key_style: "rmw_zenoh".into(),
            connect: vec!["tcp/127.0.0.1:7447".into()],
            zenoh_config: None,
            node_name: "legi".into(),
            namespace: "/".into(),
            stale_periods: 5,
            connect_timeout_s: 10.0,
            manual_transition_s: 1.0,
            topics: Topics::default(),
            joints: BTreeMap::new(),
        }
    }
}

/// The name OpenSHC's configs give a joint: `{LEG}_{joint}_joint`.
pub fn joint_name(leg: LegId, joint: JointId) -> String {
    format!("{}_{}_joint", leg.name(), joint.name())
}

impl RosConfig {
    /// A config file, checked.
    pub fn load(path: &Path) -> Result<RosConfig, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
        let c: RosConfig = toml::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
        c.validate().map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(c)
    }

    /// Every value usable: a known distro and key style, topics that key, joints that exist.
    pub fn validate(&self) -> Result<(), String> {
        self.distro()?;
        self.key_style()?;
        if self.stale_periods == 0 {
            return Err("stale_periods must be at least 1".into());
        }
        if !(self.connect_timeout_s.is_finite() && self.connect_timeout_s > 0.0) {
            return Err("connect_timeout_s must be a finite number of seconds > 0".into());
        }
        if !(self.manual_transition_s.is_finite() && self.manual_transition_s >= 0.0) {
            return Err("manual_transition_s must be a finite number of seconds >= 0".into());
        }
        if self.node_name.is_empty() || !self.node_name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return Err(format!("node_name '{}' is not a ROS node name", self.node_name));
        }
        for (name, m) in &self.joints {
            let known = LegId::ALL.iter().any(|l| JointId::ALL.iter().any(|j| joint_name(*l, *j) == *name));
            if !known {
                return Err(format!("[joints] '{name}' is not a joint of the model (e.g. AR_coxa_joint)"));
            }
            if !(m.sign == 1.0 || m.sign == -1.0) || !m.offset.is_finite() {
                return Err(format!("[joints] {name}: sign must be 1 or -1 and offset finite"));
            }
        }
        Ok(())
    }

    /// The distro.
    pub fn distro(&self) -> Result<Distro, String> {
        self.distro.parse()
    }

    /// The key style.
    pub fn key_style(&self) -> Result<KeyStyle, String> {
        match self.key_style.as_str() {
            "rmw_zenoh" => Ok(KeyStyle::RmwZenoh),
            "bridge" => Ok(KeyStyle::Bridge),
            o => Err(format!("key_style '{o}' is neither rmw_zenoh nor bridge")),
        }
    }

    /// The mapping of one joint (identity unless configured).
    pub fn mapping(&self, leg: LegId, joint: JointId) -> JointMapping {
        self.joints.get(&joint_name(leg, joint)).copied().unwrap_or_default()
    }
}
