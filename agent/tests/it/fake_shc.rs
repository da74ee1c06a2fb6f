//! A fake OpenSHC for the ROS 2 robot's tests: the simulator's robot behind OpenSHC's ROS 2
//! interface on a loopback Zenoh network (rmw_zenoh keys and attachments). It publishes
//! `/joint_states` at the control rate and the camera's clouds, and follows OpenSHC's state
//! machine as its `state_controller.cpp` reads: nothing moves until the system is OPERATIONAL;
//! the robot state steps once per message toward the one asked for, each step taking a while,
//! and asking below PACKED shuts it down; a leg selection counts only while RUNNING; a change
//! of the leg-state value toggles the selected leg WALKING <-> MANUAL (the tip lifted on the
//! way in); a MANUAL leg's tip goes to the last tip pose received, absolute in base_link, and a
//! pose received before the leg turned MANUAL is applied at once when it does (the pitfall a
//! client must avoid).
//!
//! It speaks what the `RosConfig` it is given says (rmw_zenoh keys with their attachments, or
//! zenoh-bridge-ros2dds's bare keys without; Jazzy's hashed or Humble's unhashed types; a
//! PointCloud2, or a 16UC1 depth image with its camera_info), and can pose its body (shifted
//! and turned over planted feet) as OpenSHC does, publishing the pose on `/shc/pose`.

use legi_core::{BodyPose, LegId, LegTipCommand, Pose as CorePose, RobotIo};
use legi_ros2::attachment::{gid_of_token, Attachment};
use legi_ros2::cdr::{decode, encode};
use legi_ros2::cloud::to_point_cloud2;
use legi_ros2::config::RosConfig;
use legi_ros2::joints::joint_state_msg;
use legi_ros2::keys::{Distro, KeyStyle, TopicKey};
use legi_ros2::msg::{
    Bytes, CameraInfo, Header, Image, Int8, PointCloud2, Pose, RegionOfInterest, RosMessage, Time, Twist,
    Vector3 as RosVector3,
};
use legi_ros2::remote::leg_of_index;
use legi_sim::SimRobot;
use nalgebra::Vector3;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// How long each robot-state step and each leg toggle takes, s.
pub const TRANSITION_S: f64 = 0.3;
/// How high a leg turning MANUAL is lifted, m (OpenSHC raises it by its swing height).
const LIFT_M: f64 = 0.05;
/// Clouds per second.
const CLOUD_HZ: f64 = 5.0;
/// How long the body takes to reach the pose it is given, s.
pub const POSING_S: f64 = 1.0;

#[derive(Debug, Clone, Copy, PartialEq)]
enum LegPhase {
    Walking,
    ToManual(f64),
    Manual,
    ToWalking(f64),
}

/// How the fake poses its body (shifted and turned over its planted feet, as OpenSHC's posing
/// does), reaching the pose over [`POSING_S`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Posing {
    /// At its neutral pose throughout.
    Neutral,
    /// Posed from the start.
    Held(BodyPose),
    /// Posed once a leg has turned MANUAL (someone moving the body during a push).
    WhenManual(BodyPose),
}

/// What the fake saw and did, for the tests to check.
#[derive(Debug, Clone, Default)]
pub struct ShcLog {
    /// Robot state now (-1 unknown, 0 packed .. 2 running).
    pub robot_state: i8,
    /// Whether it shut down (asked below PACKED).
    pub shut_down: bool,
    /// Tip poses received while their slot's leg was not MANUAL.
    pub poses_before_manual: u64,
    /// Stored poses applied at once on turning MANUAL.
    pub stored_poses_applied: u64,
    /// Legs that turned MANUAL, in order.
    pub manual_entries: Vec<LegId>,
    /// Legs handed back to walking, in order.
    pub walking_entries: Vec<LegId>,
    /// Tip poses received in all.
    pub poses: u64,
}

enum Msg {
    System(i8),
    Robot(i8),
    Selection(usize, i8),
    LegState(usize, i8),
    Tip(usize, Vector3<f64>),
}

/// The fake, running on its own thread until dropped.
pub struct FakeShc {
    stop: Arc<AtomicBool>,
    /// While set, no joint states are published (a stalled driver).
    pub stall: Arc<AtomicBool>,
    log: Arc<Mutex<ShcLog>>,
    thread: Option<std::thread::JoinHandle<SimRobot>>,
    _session: zenoh::Session,
}

/// The wire the fake speaks: the key style and distro of the config it was started with.
#[derive(Clone, Copy)]
struct Wire {
    style: KeyStyle,
    distro: Distro,
    domain: u32,
}

impl Wire {
    fn key<M: RosMessage>(&self, topic: &str) -> String {
        TopicKey::of::<M>(topic, self.distro).unwrap().data_key(self.style, self.domain).unwrap()
    }

    /// Whether a received sample counts: rmw_zenoh subscribers drop samples without the
    /// attachment; the bridge sends none.
    fn accepts(&self, s: &zenoh::sample::Sample) -> bool {
        self.style == KeyStyle::Bridge || s.attachment().is_some()
    }
}

struct Pub {
    p: zenoh::pubsub::Publisher<'static>,
    seq: i64,
    gid: [u8; 16],
    attach: bool,
}

impl Pub {
    fn new<M: RosMessage>(s: &zenoh::Session, wire: Wire, topic: &str) -> Pub {
        let key = wire.key::<M>(topic);
        let gid = gid_of_token(&key);
        Pub { p: s.declare_publisher(key).wait().unwrap(), seq: 0, gid, attach: wire.style == KeyStyle::RmwZenoh }
    }
    fn put(&mut self, payload: Vec<u8>) {
        self.seq += 1;
        let put = self.p.put(payload);
        let _ = if self.attach {
            let a = Attachment { sequence_number: self.seq, source_timestamp_ns: 0, gid: self.gid };
            put.attachment(a.to_bytes().to_vec()).wait()
        } else {
            put.wait()
        };
    }
}

/// A frame as realsense2_camera's depth stream sends it: a 16UC1 image (mm, 0 = no depth) with
/// the camera_info of the simulated D435 at the scenario's decimation.
fn depth_image(cloud: &legi_core::PointCloud, decimation: u32, header: Header) -> (Image<'static>, CameraInfo) {
    let k = legi_sim::Intrinsics::d435();
    let d = f64::from(decimation.max(1));
    // Pixel i of a decimated row is pixel d*i of the full one.
    let (fx, fy, cx, cy) = (k.fx / d, k.fy / d, k.cx / d, k.cy / d);
    let data: Vec<u8> = cloud
        .points
        .iter()
        .flat_map(|p| {
            let mm =
                if p[2].is_finite() && p[2] > 0.0 { (f64::from(p[2]) * 1e3).round().min(65535.0) as u16 } else { 0 };
            mm.to_le_bytes()
        })
        .collect();
    let (w, h) = (cloud.width, cloud.height);
    let image = Image {
        header: header.clone(),
        height: h,
        width: w,
        encoding: "16UC1".into(),
        is_bigendian: 0,
        step: 2 * w,
        data: Bytes(std::borrow::Cow::Owned(data)),
    };
    let info = CameraInfo {
        header,
        height: h,
        width: w,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        binning_x: 0,
        binning_y: 0,
        roi: RegionOfInterest::default(),
    };
    (image, info)
}

impl FakeShc {
    /// Starts the fake on `robot`, connected to the router at 127.0.0.1:`router_port`.
    pub fn start(robot: SimRobot, router_port: u16, cfg: &RosConfig) -> FakeShc {
        Self::start_posed(robot, router_port, cfg, Posing::Neutral)
    }

    /// As [`FakeShc::start`], the body posed as `posing` says, its pose published on the
    /// config's `body_pose` topic (OpenSHC's `/shc/pose`).
    pub fn start_posed(robot: SimRobot, router_port: u16, cfg: &RosConfig, posing: Posing) -> FakeShc {
        let wire = Wire { style: cfg.key_style().unwrap(), distro: cfg.distro().unwrap(), domain: cfg.domain_id };
        let decimation = robot.scenario().camera.decimation;
        let zc = legi_link::ZenohOptions::loopback(None, &[router_port]).to_config(legi_link::Role::Peer).unwrap();
        let session = zenoh::open(zc).wait().unwrap();
        let (tx, rx) = mpsc::channel::<Msg>();
        let t = &cfg.topics;
        let mut subs = Vec::new();
        let mut int8 = |topic: &str, f: fn(i8) -> Msg| {
            let tx = tx.clone();
            subs.push(
                session
                    .declare_subscriber(wire.key::<Int8>(topic))
                    .callback(move |s| {
                        if !wire.accepts(&s) {
                            return;
                        }
                        if let Ok(m) = decode::<Int8>(&s.payload().to_bytes()) {
                            let _ = tx.send(f(m.data));
                        }
                    })
                    .wait()
                    .unwrap(),
            );
        };
        int8(&t.system_state, Msg::System);
        int8(&t.robot_state, Msg::Robot);
        int8(&t.primary_leg_selection, |v| Msg::Selection(0, v));
        int8(&t.secondary_leg_selection, |v| Msg::Selection(1, v));
        int8(&t.primary_leg_state, |v| Msg::LegState(0, v));
        int8(&t.secondary_leg_state, |v| Msg::LegState(1, v));
        for (slot, topic) in [(0usize, &t.primary_tip_pose), (1, &t.secondary_tip_pose)] {
            let tx = tx.clone();
            subs.push(
                session
                    .declare_subscriber(wire.key::<Pose>(topic))
                    .callback(move |s| {
                        if !wire.accepts(&s) {
                            return;
                        }
                        if let Ok(p) = decode::<Pose>(&s.payload().to_bytes()) {
                            let _ = tx.send(Msg::Tip(slot, Vector3::new(p.position.x, p.position.y, p.position.z)));
                        }
                    })
                    .wait()
                    .unwrap(),
            );
        }
        let mut joints_pub = Pub::new::<legi_ros2::msg::JointState>(&session, wire, &t.joint_states);
        let depth = t.cloud.is_empty();
        let mut cloud_pub = (!depth).then(|| Pub::new::<PointCloud2>(&session, wire, &t.cloud));
        let mut image_pub = depth.then(|| Pub::new::<Image>(&session, wire, &t.depth_image));
        let mut info_pub = depth.then(|| Pub::new::<CameraInfo>(&session, wire, &t.camera_info));
        let mut pose_pub = (!t.body_pose.is_empty()).then(|| Pub::new::<Twist>(&session, wire, &t.body_pose));
        let stop = Arc::new(AtomicBool::new(false));
        let stall = Arc::new(AtomicBool::new(false));
        let log = Arc::new(Mutex::new(ShcLog { robot_state: -1, ..Default::default() }));
        let (stop2, stall2, log2, cfg2) = (Arc::clone(&stop), Arc::clone(&stall), Arc::clone(&log), cfg.clone());
        let thread = std::thread::spawn(move || {
            let _subs = subs;
            let mut robot = robot;
            let model = robot.model().clone();
            let period = robot.control_period();
            let start = Instant::now();
            let (mut system, mut state, mut stepping_until) = (0i8, -1i8, None::<(f64, i8)>);
            let mut selection: [Option<LegId>; 2] = [None, None];
            let mut last_toggle = [0i8; 2];
            let mut stored: [Option<Vector3<f64>>; 2] = [None, None];
            let mut legs = [LegPhase::Walking; 6];
            let mut next_cloud = 0.0;
            let mut posing_since: Option<f64> = None;
            let mut tick = 0u64;
            while !stop2.load(Ordering::SeqCst) {
                let now = robot.time();
                let mut log = log2.lock().unwrap();
                if log.shut_down {
                    drop(log);
                    std::thread::sleep(Duration::from_millis(5));
                    continue;
                }
                let slot_of = |sel: &[Option<LegId>; 2], leg: LegId| sel.iter().position(|s| *s == Some(leg));
                while let Ok(m) = rx.try_recv() {
                    match m {
                        Msg::System(v) => system = v,
                        Msg::Robot(v) if system == 1 && stepping_until.is_none() && v != state => {
                            if v < 0 && state == 0 {
                                log.shut_down = true;
                            } else if state == -1 {
                                stepping_until = Some((now + TRANSITION_S, 0));
                            } else if v > state {
                                stepping_until = Some((now + TRANSITION_S, state + 1));
                            }
                        }
                        Msg::Robot(_) => {}
                        Msg::Selection(slot, v) if state == 2 => selection[slot] = leg_of_index(v),
                        Msg::Selection(..) => {}
                        Msg::LegState(slot, v) if state == 2 && v != last_toggle[slot] => {
                            let busy = legs.iter().any(|p| matches!(p, LegPhase::ToManual(_) | LegPhase::ToWalking(_)));
                            if let (false, Some(leg)) = (busy, selection[slot]) {
                                last_toggle[slot] = v;
                                let p = &mut legs[leg.index()];
                                *p = match *p {
                                    LegPhase::Walking => LegPhase::ToManual(now + TRANSITION_S),
                                    LegPhase::Manual => LegPhase::ToWalking(now + TRANSITION_S),
                                    other => other,
                                };
                            }
                        }
                        Msg::LegState(..) => {}
                        Msg::Tip(slot, p) => {
                            log.poses += 1;
                            if selection[slot].is_none_or(|l| legs[l.index()] != LegPhase::Manual) {
                                log.poses_before_manual += 1;
                            }
                            stored[slot] = Some(p);
                        }
                    }
                }
                if let Some((until, next)) = stepping_until {
                    if now >= until {
                        state = next;
                        stepping_until = None;
                    }
                }
                log.robot_state = state;
                // The body posed over planted feet: a walking foot's stance, fixed on the
                // floor, seen from the posed base_link.
                let body = match posing {
                    Posing::Neutral => BodyPose::NEUTRAL,
                    Posing::Held(b) | Posing::WhenManual(b) => b,
                };
                let since = match posing {
                    Posing::WhenManual(_) => {
                        if posing_since.is_none() && !log.manual_entries.is_empty() {
                            posing_since = Some(now);
                        }
                        posing_since
                    }
                    _ => Some(0.0),
                };
                let ramp = since.map_or(0.0, |t0| ((now - t0) / POSING_S).clamp(0.0, 1.0));
                let posed = BodyPose::NEUTRAL.lerp(&body, ramp);
                let _ = robot.command_body(posed);
                let in_body = legi_legipulation::posing::pose_isometry(&posed).inverse();
                for leg in LegId::ALL {
                    let lm = model.leg(leg);
                    let stance = in_body * lm.stance_tip;
                    let tip =
                        |p: Vector3<f64>| LegTipCommand { leg, tip: CorePose::new(p.into(), [1.0, 0.0, 0.0, 0.0]) };
                    let slot = slot_of(&selection, leg);
                    match legs[leg.index()] {
                        LegPhase::ToManual(until) if now >= until => {
                            legs[leg.index()] = LegPhase::Manual;
                            log.manual_entries.push(leg);
                            if let Some(p) = slot.and_then(|s| stored[s]) {
                                log.stored_poses_applied += 1;
                                let _ = robot.command_tips(&[tip(p)]);
                            }
                        }
                        LegPhase::ToManual(until) => {
                            // Raised along a timed trajectory; MANUAL when it ends.
                            let s = (1.0 - (until - now) / TRANSITION_S).clamp(0.0, 1.0);
                            let _ = robot.command_tips(&[tip(stance + Vector3::z() * LIFT_M * s)]);
                        }
                        LegPhase::Manual => {
                            if let Some(p) = slot.and_then(|s| stored[s]) {
                                let _ = robot.command_tips(&[tip(p)]);
                            }
                        }
                        LegPhase::ToWalking(until) => {
                            let _ = robot.command_tips(&[tip(stance)]);
                            if now >= until {
                                legs[leg.index()] = LegPhase::Walking;
                                log.walking_entries.push(leg);
                            }
                        }
                        LegPhase::Walking if posed != BodyPose::NEUTRAL => {
                            let _ = robot.command_tips(&[tip(stance)]);
                        }
                        LegPhase::Walking => {}
                    }
                }
                drop(log);
                let _ = robot.wait_tick();
                tick += 1;
                if !stall2.load(Ordering::SeqCst) {
                    if let Ok(s) = robot.joint_states() {
                        joints_pub.put(encode(&joint_state_msg(&s, &cfg2, s.time)));
                    }
                }
                if let Some(p) = pose_pub.as_mut() {
                    // As OpenSHC's publishPose: its walk-plane pose lifts the body by its clearance.
                    let v = |x, y, z| RosVector3 { x, y, z };
                    let linear = v(posed.x, posed.y, model.body.clearance);
                    p.put(encode(&Twist { linear, angular: v(0.0, 0.0, posed.yaw) }));
                }
                if robot.time() >= next_cloud {
                    next_cloud = robot.time() + 1.0 / CLOUD_HZ;
                    if let Ok(f) = robot.depth_frame() {
                        let header =
                            Header { stamp: Time::from_secs(f.time), frame_id: "camera_depth_optical_frame".into() };
                        if let Some(p) = cloud_pub.as_mut() {
                            p.put(encode(&to_point_cloud2(&f.cloud.to_points(), header)));
                        } else if let (Some(ip), Some(cp)) = (image_pub.as_mut(), info_pub.as_mut()) {
                            let (image, info) = depth_image(&f.cloud.to_points(), decimation, header);
                            cp.put(encode(&info));
                            ip.put(encode(&image));
                        }
                    }
                }
                // At the control rate, as the real robot runs.
                let due = start + Duration::from_secs_f64(tick as f64 * period);
                if let Some(d) = due.checked_duration_since(Instant::now()) {
                    std::thread::sleep(d);
                }
            }
            robot
        });
        FakeShc { stop, stall, log, thread: Some(thread), _session: session }
    }

    /// What it saw so far.
    pub fn log(&self) -> ShcLog {
        self.log.lock().unwrap().clone()
    }

    /// Stops it and gives the simulated robot back.
    pub fn finish(mut self) -> SimRobot {
        self.stop.store(true, Ordering::SeqCst);
        self.thread.take().unwrap().join().unwrap()
    }
}

impl Drop for FakeShc {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
    }
}
