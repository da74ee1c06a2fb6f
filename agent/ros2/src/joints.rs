//! `sensor_msgs/JointState` to and from legi's `RobotState`, by OpenSHC's joint names
//! (`{LEG}_{joint}_joint`) and each joint's configured sign and offset. Effort is the
//! Dynamixel's present current in mA, as CSIRO's dynamixel_interface publishes it.

use crate::config::{joint_name, RosConfig};
use crate::error::Ros2Error;
use crate::msg::{Header, JointState, Time};
use legi_core::{JointId, JointState as Joint, LegId, MotorStatus, RobotState, JOINTS_PER_LEG, LEG_COUNT};
use std::collections::HashMap;

/// The 30 joints a message reports; every one must be there with a finite position.
/// Velocity and effort may be left empty (ROS allows it): they read as 0.
pub fn robot_state(msg: &JointState, cfg: &RosConfig, time: f64) -> Result<RobotState, Ros2Error> {
    let at: HashMap<&str, usize> = msg.name.iter().enumerate().map(|(i, n)| (n.as_str(), i)).collect();
    let arr = |v: &[f64], what: &str| -> Result<(), Ros2Error> {
        if v.is_empty() || v.len() == msg.name.len() {
            Ok(())
        } else {
            Err(Ros2Error::Joints(format!("{} names but {} {what} values", msg.name.len(), v.len())))
        }
    };
    arr(&msg.velocity, "velocity")?;
    arr(&msg.effort, "effort")?;
    if msg.position.len() != msg.name.len() {
        return Err(Ros2Error::Joints(format!("{} names but {} positions", msg.name.len(), msg.position.len())));
    }
    let mut joints = [[Joint::default(); JOINTS_PER_LEG]; LEG_COUNT];
    let mut missing = Vec::new();
    for leg in LegId::ALL {
        for joint in JointId::ALL {
            let name = joint_name(leg, joint);
            let Some(&i) = at.get(name.as_str()) else {
                missing.push(name);
                continue;
            };
            let m = cfg.mapping(leg, joint);
            let (p, v, e) = (
                msg.position[i],
                msg.velocity.get(i).copied().unwrap_or(0.0),
                msg.effort.get(i).copied().unwrap_or(0.0),
            );
            if !(p.is_finite() && v.is_finite() && e.is_finite()) {
                return Err(Ros2Error::Joints(format!(
                    "{name}: position {p}, velocity {v}, effort {e} not all finite"
                )));
            }
            joints[leg.index()][joint.index()] = Joint {
                position: m.sign * p + m.offset,
                velocity: m.sign * v,
                effort_ma: m.sign * e,
                status: MotorStatus::Ok,
            };
        }
    }
    if !missing.is_empty() {
        return Err(Ros2Error::Joints(format!(
            "no {} in the joint states (of {} names)",
            missing.join(", "),
            msg.name.len()
        )));
    }
    Ok(RobotState { time, joints })
}

/// The message a driver publishing `state` would send (the inverse mapping), stamped `stamp`.
pub fn joint_state_msg(state: &RobotState, cfg: &RosConfig, stamp: f64) -> JointState {
    let mut msg =
        JointState { header: Header { stamp: Time::from_secs(stamp), frame_id: String::new() }, ..Default::default() };
    for leg in LegId::ALL {
        for joint in JointId::ALL {
            let m = cfg.mapping(leg, joint);
            let j = state.joints[leg.index()][joint.index()];
            msg.name.push(joint_name(leg, joint));
            msg.position.push((j.position - m.offset) * m.sign);
            msg.velocity.push(j.velocity * m.sign);
            msg.effort.push(j.effort_ma * m.sign);
        }
    }
    msg
}
