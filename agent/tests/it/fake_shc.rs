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

use legi_core::{LegId, LegJointCommand, LegTipCommand, Pose as CorePose, RobotIo};
use legi_ros2::attachment::{gid_of_token, Attachment};
use legi_ros2::cdr::{decode, encode};
use legi_ros2::cloud::to_point_cloud2;
use legi_ros2::config::RosConfig;
use legi_ros2::joints::joint_state_msg;
use legi_ros2::keys::{Distro, KeyStyle, TopicKey};
use legi_ros2::msg::{Header, Int8, PointCloud2, Pose, RosMessage, Time};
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

#[derive(Debug, Clone, Copy, PartialEq)]
enum LegPhase {
    Walking,
    ToManual(f64),
    Manual,
    ToWalking(f64),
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

fn key<M: RosMessage>(topic: &str) -> String {
    TopicKey::of::<M>(topic, Distro::Jazzy).unwrap().data_key(KeyStyle::RmwZenoh, 0).unwrap()
}

struct Pub {
    p: zenoh::pubsub::Publisher<'static>,
    seq: i64,
    gid: [u8; 16],
}

impl Pub {
    fn new(s: &zenoh::Session, key: String) -> Pub {
        let gid = gid_of_token(&key);
        Pub { p: s.declare_publisher(key).wait().unwrap(), seq: 0, gid }
    }
    fn put(&mut self, payload: Vec<u8>) {
        self.seq += 1;
        let a = Attachment { sequence_number: self.seq, source_timestamp_ns: 0, gid: self.gid };
        let _ = self.p.put(payload).attachment(a.to_bytes().to_vec()).wait();
    }
}

impl FakeShc {
    /// Starts the fake on `robot`, connected to the router at 127.0.0.1:`router_port`.
    pub fn start(robot: SimRobot, router_port: u16, cfg: &RosConfig) -> FakeShc {
        let zc = legi_link::ZenohOptions::loopback(None, &[router_port]).to_config(legi_link::Role::Peer).unwrap();
        let session = zenoh::open(zc).wait().unwrap();
        let (tx, rx) = mpsc::channel::<Msg>();
        let t = &cfg.topics;
        let mut subs = Vec::new();
        let mut int8 = |topic: &str, f: fn(i8) -> Msg| {
            let tx = tx.clone();
            subs.push(
                session
                    .declare_subscriber(key::<Int8>(topic))
                    .callback(move |s| {
                        // rmw_zenoh subscribers drop samples without the attachment.
                        if s.attachment().is_none() {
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
                    .declare_subscriber(key::<Pose>(topic))
                    .callback(move |s| {
                        if s.attachment().is_none() {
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
        let mut joints_pub = Pub::new(&session, key::<legi_ros2::msg::JointState>(&t.joint_states));
        let mut cloud_pub = Pub::new(&session, key::<PointCloud2>(&t.cloud));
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
                for leg in LegId::ALL {
                    let lm = model.leg(leg);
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
                            let _ = robot.command_tips(&[tip(lm.stance_tip + Vector3::z() * LIFT_M * s)]);
                        }
                        LegPhase::Manual => {
                            if let Some(p) = slot.and_then(|s| stored[s]) {
                                let _ = robot.command_tips(&[tip(p)]);
                            }
                        }
                        LegPhase::ToWalking(until) => {
                            let _ = robot.command_joints(&[LegJointCommand { leg, positions: lm.stance_joints() }]);
                            if now >= until {
                                legs[leg.index()] = LegPhase::Walking;
                                log.walking_entries.push(leg);
                            }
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
                if robot.time() >= next_cloud {
                    next_cloud = robot.time() + 1.0 / CLOUD_HZ;
                    if let Ok(f) = robot.depth_frame() {
                        let header =
                            Header { stamp: Time::from_secs(f.time), frame_id: "camera_depth_optical_frame".into() };
                        cloud_pub.put(encode(&to_point_cloud2(&f.cloud, header)));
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
