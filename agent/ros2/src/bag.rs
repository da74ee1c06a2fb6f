//! ROS 2 bags (rosbag2's MCAP storage, or a bare `.mcap`): the `sensor_msgs/PointCloud2`
//! messages of a topic as clouds, and a camera that replays them in front of any robot.

use crate::cdr::decode;
use crate::cloud::from_point_cloud2;
use crate::error::Ros2Error;
use crate::msg::{PointCloud2, RosMessage};
use legi_core::{DepthFrame, LegJointCommand, LegTipCommand, PointCloud, RobotError, RobotIo, RobotState};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn bad(detail: String) -> Ros2Error {
    Ros2Error::Bag(detail)
}

/// One cloud of a bag.
#[derive(Debug, Clone, PartialEq)]
pub struct BagCloud {
    /// When the recorder logged it, ns.
    pub log_time_ns: u64,
    /// Its points, in the camera's optical frame.
    pub cloud: PointCloud,
}

/// A topic in a bag: its type and how many messages it has.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BagTopic {
    /// The topic name.
    pub topic: String,
    /// The schema's name (`sensor_msgs/msg/PointCloud2`), empty when none.
    pub type_name: String,
    /// Messages on it.
    pub messages: usize,
}

/// The `.mcap` files of a bag: the file itself, or a rosbag2 directory's, in name order.
pub fn mcap_files(path: &Path) -> Result<Vec<PathBuf>, Ros2Error> {
    if !path.is_dir() {
        return Ok(vec![path.to_path_buf()]);
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(path)
        .map_err(|e| bad(format!("cannot list {}: {e}", path.display())))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(bad(format!("{} holds no .mcap file (only MCAP storage is read)", path.display())));
    }
    Ok(files)
}

fn read(path: &Path) -> Result<Vec<u8>, Ros2Error> {
    std::fs::read(path).map_err(|e| bad(format!("cannot read {}: {e}", path.display())))
}

fn messages<'a>(bytes: &'a [u8], path: &Path) -> Result<mcap::MessageStream<'a>, Ros2Error> {
    mcap::MessageStream::new(bytes).map_err(|e| bad(format!("{}: not an MCAP file: {e}", path.display())))
}

/// Every topic of a bag, with its type and message count.
pub fn topics(path: &Path) -> Result<Vec<BagTopic>, Ros2Error> {
    let mut seen: BTreeMap<String, BagTopic> = BTreeMap::new();
    for file in mcap_files(path)? {
        let bytes = read(&file)?;
        for m in messages(&bytes, &file)? {
            let m = m.map_err(|e| bad(format!("{}: {e}", file.display())))?;
            let t = seen.entry(m.channel.topic.clone()).or_insert_with(|| BagTopic {
                topic: m.channel.topic.clone(),
                type_name: m.channel.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default(),
                messages: 0,
            });
            t.messages += 1;
        }
    }
    Ok(seen.into_values().collect())
}

/// The clouds on `topic` (any PointCloud2 topic when None, if the bag has exactly one), in
/// log order. A topic of another type, a message that does not decode, or no such topic is an
/// error naming what the bag has.
pub fn clouds(path: &Path, topic: Option<&str>) -> Result<Vec<BagCloud>, Ros2Error> {
    let all = topics(path)?;
    let listed = || all.iter().map(|t| format!("{} ({})", t.topic, t.type_name)).collect::<Vec<_>>().join(", ");
    let topic = match topic {
        Some(t) => {
            let Some(found) = all.iter().find(|x| x.topic == t) else {
                return Err(bad(format!("{}: no topic {t}; it has {}", path.display(), listed())));
            };
            if found.type_name != PointCloud2::TYPE_NAME {
                return Err(Ros2Error::TypeMismatch {
                    expected: format!("{} on {t}", PointCloud2::TYPE_NAME),
                    got: found.type_name.clone(),
                });
            }
            t.to_owned()
        }
        None => {
            let pc: Vec<&BagTopic> = all.iter().filter(|x| x.type_name == PointCloud2::TYPE_NAME).collect();
            match pc.as_slice() {
                [one] => one.topic.clone(),
                _ => {
                    return Err(bad(format!(
                        "{}: {} PointCloud2 topics; name one with --topic (it has {})",
                        path.display(),
                        pc.len(),
                        listed()
                    )))
                }
            }
        }
    };
    let mut out = Vec::new();
    for file in mcap_files(path)? {
        let bytes = read(&file)?;
        for m in messages(&bytes, &file)? {
            let m = m.map_err(|e| bad(format!("{}: {e}", file.display())))?;
            if m.channel.topic != topic {
                continue;
            }
            if m.channel.message_encoding != "cdr" {
                return Err(bad(format!("{topic}: message encoding '{}', not cdr", m.channel.message_encoding)));
            }
            let msg: PointCloud2 = decode(&m.data)?;
            out.push(BagCloud { log_time_ns: m.log_time, cloud: from_point_cloud2(&msg)? });
        }
    }
    out.sort_by_key(|c| c.log_time_ns);
    Ok(out)
}

/// A robot whose camera is a bag: every look takes the bag's next cloud (with the camera's
/// pose as the robot's own camera reports it), the rest is the robot's. After the last cloud
/// there is no frame.
pub struct CameraReplay<R> {
    /// The robot underneath.
    pub robot: R,
    clouds: std::vec::IntoIter<BagCloud>,
    /// Clouds handed out so far.
    pub replayed: usize,
}

impl<R: RobotIo> CameraReplay<R> {
    /// `robot` with `clouds` as its camera.
    pub fn new(robot: R, clouds: Vec<BagCloud>) -> Self {
        CameraReplay { robot, clouds: clouds.into_iter(), replayed: 0 }
    }
}

impl<R: RobotIo> RobotIo for CameraReplay<R> {
    fn control_period(&self) -> f64 {
        self.robot.control_period()
    }
    fn time(&self) -> f64 {
        self.robot.time()
    }
    fn wait_tick(&mut self) -> Result<f64, RobotError> {
        self.robot.wait_tick()
    }
    fn joint_states(&mut self) -> Result<RobotState, RobotError> {
        self.robot.joint_states()
    }
    fn command_joints(&mut self, commands: &[LegJointCommand]) -> Result<(), RobotError> {
        self.robot.command_joints(commands)
    }
    fn command_tips(&mut self, commands: &[LegTipCommand]) -> Result<(), RobotError> {
        self.robot.command_tips(commands)
    }
    fn command_body(&mut self, pose: legi_core::BodyPose) -> Result<(), RobotError> {
        self.robot.command_body(pose)
    }
    fn depth_frame(&mut self) -> Result<DepthFrame, RobotError> {
        let Some(next) = self.clouds.next() else {
            return Err(RobotError::NoFrame(format!("the bag's {} clouds are all replayed", self.replayed)));
        };
        // The robot's own frame gives where its camera is now; its points are replaced.
        let own = self.robot.depth_frame()?;
        self.replayed += 1;
        Ok(DepthFrame { time: own.time, cloud: next.cloud.into(), camera_pose: own.camera_pose })
    }
}
