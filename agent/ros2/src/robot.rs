//! A robot running OpenSHC, with a D435, behind legi's `RobotIo`, over ROS 2 on its own Zenoh
//! session (rmw_zenoh keys and attachments, or zenoh-bridge-ros2dds's bare keys).
//!
//! - Joints: `/joint_states` as the motors report them (effort in mA); nothing for
//!   `stale_periods` control periods is `Disconnected`, and the manipulating legs are handed
//!   back to OpenSHC's walking stance first (the leg made safe).
//! - Legs: OpenSHC moves a leg only while it is MANUAL, to an absolute tip position in
//!   base_link. A leg commanded away from its stance is selected (primary, then secondary),
//!   toggled MANUAL, and the call returns once OpenSHC has it (its tip lifted and still for
//!   0.1 s, at least `manual_transition_s` after the toggle); from then its commanded joints are streamed as tip positions
//!   (forward kinematics) every tick. No tip pose is sent before the leg is MANUAL: OpenSHC
//!   applies a pose it stored earlier at once. A leg commanded back to its stance and standing
//!   there for 0.2 s is toggled back to WALKING.
//! - Camera: `PointCloud2` (kept in its payload and read there by perception when its x, y, z
//!   are little-endian float32, as realsense2_camera sends them), or a depth image with its
//!   camera_info; the camera's pose from the
//!   model's mount with the body at its neutral pose. A look waits up to `frame_wait_s` for a
//!   frame newer than the last one it returned.
//! - The body: OpenSHC poses and walks its body itself; `command_body` is refused (run the
//!   agent with stepping and posing off). Its pose (`/shc/pose`: OpenSHC's walk-plane pose,
//!   which lifts the body by its clearance, with the manual, IMU, inclination and auto poses on
//!   top) places the camera: a frame's camera pose is the mount's with the body shifted and
//!   turned as it was when the frame came, at the model's clearance (the pose's height is
//!   measured from a walk plane legi does not know). legi's stance and plans are for the body
//!   at its neutral pose, and OpenSHC applies no posing to a MANUAL leg (its tip stays put in
//!   base_link and moves with the body), so no leg is taken while the body is shifted or
//!   turned more than `BODY_MOVED_M` / `BODY_TURNED_RAD` (`InvalidCommand`), and a body that
//!   moves that far (height included) from where it was at the last look while a leg is
//!   MANUAL hands the legs back and fails the motion (`Fault`), each saying by how much.

use crate::attachment::{gid_of_token, Attachment};
use crate::cdr::{decode, encode};
use crate::cloud::{frame_cloud, from_depth_image};
use crate::config::RosConfig;
use crate::joints::robot_state;
use crate::keys::{Distro, EntityKind, KeyStyle, NodeIdentity, Qos, TopicKey};
use crate::msg::{CameraInfo, Image, Int8, JointState, Point, PointCloud2, Pose, Quaternion, RosMessage, Twist};
use crate::remote::{Remote, Slot};
use legi_core::{
    DepthFrame, FrameCloud, LegId, LegJointCommand, LegTipCommand, Pose as CorePose, RobotError, RobotIo, RobotState,
    SharedBytes,
};
use legi_kinematics::RobotModel;
use nalgebra::{Isometry3, Vector3};
use serde::Serialize;
use std::borrow::Cow;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use zenoh::bytes::ZBytes;
use zenoh::Wait;

/// A tip farther than this from its stance is away from it, m.
const AWAY_M: f64 = 0.005;
/// A leg back at its stance this long is handed back to walking, s.
const HOME_S: f64 = 0.2;
/// How far OpenSHC lifts a leg turning MANUAL that legi waits for, m (it raises the tip by its
/// swing height, several centimetres).
const LIFTED_M: f64 = 0.01;
/// A leg turning MANUAL has arrived when its tip stays within this of where it was, m ...
const SETTLED_M: f64 = 0.001;
/// ... for this long, s.
const SETTLED_S: f64 = 0.1;
/// syropod_remote's publishing rate, Hz: the remote interface is repeated at it.
const REMOTE_HZ: f64 = 10.0;
/// A body this far from its neutral pose carries a MANUAL leg's tip off legi's plan, m ...
const BODY_MOVED_M: f64 = 0.005;
/// ... or turned this far, rad (5 mm at a tip half a metre out).
const BODY_TURNED_RAD: f64 = 0.01;
/// The largest message legi's ROS 2 session takes, bytes: camera frames, not the fleet's
/// commands (whose sessions keep `legi_link::MAX_MESSAGE_BYTES`, 4 MiB, less than one
/// 640x480 D435 cloud of x y z rgb: 4.9 MB). A 1280x720 cloud of 32 bytes a point is 29.5 MB.
pub const ROS_MAX_MESSAGE_BYTES: u64 = 64 * 1024 * 1024;
/// Longest wait for a fresh camera frame, s.
const FRAME_WAIT_S: f64 = 0.5;

fn z(e: impl std::fmt::Display) -> RobotError {
    RobotError::Disconnected(format!("zenoh: {e}"))
}

/// What the subscribers last received (written from Zenoh's threads).
#[derive(Default)]
struct Inbox {
    joints: Option<(Instant, RobotState)>,
    /// The latest frame, when it came and the body's pose then.
    cloud: Option<(Instant, FrameCloud, Option<Isometry3<f64>>)>,
    /// OpenSHC's latest body pose (`/shc/pose`), if one came.
    body: Option<Isometry3<f64>>,
    frames: u64,
    camera_info: Option<CameraInfo>,
    /// Samples refused (wrong type, malformed), and why the last one was.
    refused: u64,
    last_refusal: Option<String>,
}

impl Inbox {
    fn refuse(&mut self, why: String) {
        self.refused += 1;
        self.last_refusal = Some(why);
    }
}

/// A publisher of one topic, with rmw_zenoh's attachment when the style wants it.
struct RosPublisher {
    publisher: zenoh::pubsub::Publisher<'static>,
    style: KeyStyle,
    seq: i64,
    gid: [u8; 16],
    _token: Option<zenoh::liveliness::LivelinessToken>,
}

impl RosPublisher {
    fn put<M: RosMessage + Serialize>(&mut self, msg: &M) -> Result<(), RobotError> {
        let put = self.publisher.put(encode(msg));
        let put = if self.style == KeyStyle::RmwZenoh {
            self.seq += 1;
            let ts = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as i64);
            let a = Attachment { sequence_number: self.seq, source_timestamp_ns: ts, gid: self.gid };
            put.attachment(a.to_bytes().to_vec())
        } else {
            put
        };
        put.wait().map_err(z)
    }
}

/// A leg OpenSHC has MANUAL for legi.
#[derive(Debug, Clone, Copy)]
struct Manual {
    leg: LegId,
    /// The tip position streamed, base_link.
    target: Vector3<f64>,
    /// Since when the leg has stood at its stance with its target there, robot time.
    home_since: Option<f64>,
    /// Toggled back to walking at this robot time; the slot frees `manual_transition_s` later.
    leaving_since: Option<f64>,
}

/// The remote interface's six publishers.
struct RemotePubs {
    system_state: RosPublisher,
    robot_state: RosPublisher,
    selection: [RosPublisher; 2],
    leg_state: [RosPublisher; 2],
}

/// OpenSHC and a D435 over ROS 2.
pub struct RosRobot {
    model: RobotModel,
    cfg: RosConfig,
    inbox: Arc<Mutex<Inbox>>,
    remote: Remote,
    remote_pubs: RemotePubs,
    tip_pubs: [RosPublisher; 2],
    manual: [Option<Manual>; 2],
    start: Instant,
    period: f64,
    ticks: u64,
    next_remote_at: f64,
    last_frame: u64,
    /// The body's pose at the last frame returned (what a plan from it assumes), or when the
    /// last leg was taken if no pose had come by the look.
    body_at_look: Option<Isometry3<f64>>,
    _subscribers: Vec<Subscription>,
    _node_token: Option<zenoh::liveliness::LivelinessToken>,
    session: zenoh::Session,
}

fn fault(e: impl std::fmt::Display) -> RobotError {
    RobotError::Fault(e.to_string())
}

/// What a subscription keeps alive: the subscriber and its liveliness token (rmw_zenoh).
type Subscription = (zenoh::pubsub::Subscriber<()>, Option<zenoh::liveliness::LivelinessToken>);

/// legi's node on the session: declares its topics, each with the next entity id and, for
/// rmw_zenoh, its liveliness token.
struct Node<'s> {
    session: &'s zenoh::Session,
    identity: NodeIdentity,
    style: KeyStyle,
    distro: Distro,
    domain: u32,
    entity: u64,
}

impl Node<'_> {
    /// `topic`'s key for `M`, the next entity's token string and, for rmw_zenoh, the token.
    fn entity<M: RosMessage>(
        &mut self,
        kind: EntityKind,
        topic: &str,
        qos: Qos,
    ) -> Result<(TopicKey, String, Option<zenoh::liveliness::LivelinessToken>), RobotError> {
        let key = TopicKey::of::<M>(topic, self.distro).map_err(fault)?;
        self.entity += 1;
        let token_key = self.identity.entity_token(kind, self.entity, &key, qos).map_err(fault)?;
        let token = match self.style {
            KeyStyle::RmwZenoh => Some(self.session.liveliness().declare_token(token_key.clone()).wait().map_err(z)?),
            KeyStyle::Bridge => None,
        };
        Ok((key, token_key, token))
    }

    /// The publisher of `topic` carrying `M`.
    fn publisher<M: RosMessage>(&mut self, topic: &str, qos: Qos) -> Result<RosPublisher, RobotError> {
        let (key, token_key, token) = self.entity::<M>(EntityKind::Publisher, topic, qos)?;
        let ke = key.data_key(self.style, self.domain).map_err(fault)?;
        let publisher = self.session.declare_publisher(ke).wait().map_err(z)?;
        Ok(RosPublisher { publisher, style: self.style, seq: 0, gid: gid_of_token(&token_key), _token: token })
    }

    /// Subscribes to `topic` carrying `M` (a sensor-data QoS token in the graph): every sample
    /// under the topic is checked against the type and hash expected (a mismatch is refused,
    /// naming both), decoded, and handed to `on`.
    fn subscribe<M, F>(&mut self, topic: &str, inbox: &Arc<Mutex<Inbox>>, on: F) -> Result<Subscription, RobotError>
    where
        M: RosMessage,
        F: Fn(&ZBytes, &mut Inbox) -> Result<(), crate::Ros2Error> + Send + Sync + 'static,
    {
        let (key, _, token) = self.entity::<M>(EntityKind::Subscription, topic, Qos::SENSOR_DATA)?;
        let bare = key.data_key(KeyStyle::Bridge, self.domain).map_err(fault)?;
        // rmw_zenoh: any type under the topic, so that a wrong type hash is reported, not unheard.
        let ke = match self.style {
            KeyStyle::RmwZenoh => format!("{}/{bare}/*/*", self.domain),
            KeyStyle::Bridge => bare,
        };
        let domain = self.domain;
        let inbox = Arc::clone(inbox);
        let subscriber = self
            .session
            .declare_subscriber(ke)
            .callback(move |sample| {
                let Ok(mut ib) = inbox.lock() else { return };
                let checked = key.check_received(sample.key_expr().as_str(), domain);
                if let Err(e) = checked.and_then(|()| on(sample.payload(), &mut ib)) {
                    ib.refuse(format!("{}: {e}", key.topic));
                }
            })
            .wait()
            .map_err(z)?;
        Ok((subscriber, token))
    }
}

/// A payload of one slice, kept as it came (`AsRef` needs one contiguous slice).
struct OneSlice(ZBytes);

impl AsRef<[u8]> for OneSlice {
    fn as_ref(&self) -> &[u8] {
        self.0.slices().next().unwrap_or(&[])
    }
}

/// A sample's payload as bytes perception can read after the callback: its one slice kept, or
/// its pieces joined once (a message larger than a batch arrives in fragments, which zenoh
/// hands over as they came).
pub fn shared_payload(payload: &ZBytes) -> SharedBytes {
    match payload.to_bytes() {
        Cow::Owned(joined) => Arc::new(joined),
        Cow::Borrowed(_) => Arc::new(OneSlice(payload.clone())),
    }
}

impl RosRobot {
    /// Opens the session, declares the node, its publishers and subscriptions, and waits (up
    /// to `connect_timeout_s`, repeating the remote interface so OpenSHC comes up to RUNNING)
    /// for the first joint states.
    pub fn connect(model: RobotModel, cfg: RosConfig) -> Result<RosRobot, RobotError> {
        cfg.validate().map_err(RobotError::Fault)?;
        let options = legi_link::ZenohOptions {
            listen: Vec::new(),
            connect: cfg.connect.clone(),
            zenoh_config: cfg.zenoh_config.clone(),
            max_message_bytes: Some(ROS_MAX_MESSAGE_BYTES),
            ..Default::default()
        };
        let zc = options.to_config(legi_link::Role::Peer).map_err(fault)?;
        let session = zenoh::open(zc).wait().map_err(z)?;
        let identity = NodeIdentity {
            domain: cfg.domain_id,
            zid: session.zid().to_string(),
            node_id: 0,
            namespace: cfg.namespace.clone(),
            name: cfg.node_name.clone(),
        };
        let style = cfg.key_style().map_err(RobotError::Fault)?;
        // The ROS graph's liveliness tokens are rmw_zenoh's; behind zenoh-bridge-ros2dds the
        // graph is DDS's, whose entities the bridge announces itself.
        let node_token = match style {
            KeyStyle::RmwZenoh => Some(session.liveliness().declare_token(identity.node_token()).wait().map_err(z)?),
            KeyStyle::Bridge => None,
        };
        let mut node = Node {
            session: &session,
            identity,
            style,
            distro: cfg.distro().map_err(RobotError::Fault)?,
            domain: cfg.domain_id,
            entity: 0,
        };
        let t = cfg.topics.clone();
        let remote_pubs = RemotePubs {
            system_state: node.publisher::<Int8>(&t.system_state, Qos::DEFAULT)?,
            robot_state: node.publisher::<Int8>(&t.robot_state, Qos::DEFAULT)?,
            selection: [
                node.publisher::<Int8>(&t.primary_leg_selection, Qos::DEFAULT)?,
                node.publisher::<Int8>(&t.secondary_leg_selection, Qos::DEFAULT)?,
            ],
            leg_state: [
                node.publisher::<Int8>(&t.primary_leg_state, Qos::DEFAULT)?,
                node.publisher::<Int8>(&t.secondary_leg_state, Qos::DEFAULT)?,
            ],
        };
        let tip_pubs = [
            node.publisher::<Pose>(&t.primary_tip_pose, Qos::DEFAULT)?,
            node.publisher::<Pose>(&t.secondary_tip_pose, Qos::DEFAULT)?,
        ];
        let inbox = Arc::new(Mutex::new(Inbox::default()));
        let mut subscribers = Vec::new();
        let jcfg = cfg.clone();
        subscribers.push(node.subscribe::<JointState, _>(&t.joint_states, &inbox, move |p, ib| {
            let msg: JointState = decode(&p.to_bytes())?;
            let state = robot_state(&msg, &jcfg, 0.0)?;
            ib.joints = Some((Instant::now(), state));
            Ok(())
        })?);
        if t.cloud.is_empty() {
            subscribers.push(node.subscribe::<CameraInfo, _>(&t.camera_info, &inbox, |p, ib| {
                ib.camera_info = Some(decode(&p.to_bytes())?);
                Ok(())
            })?);
            subscribers.push(node.subscribe::<Image, _>(&t.depth_image, &inbox, |p, ib| {
                let bytes = p.to_bytes();
                let img: Image = decode(&bytes)?;
                let Some(info) = &ib.camera_info else {
                    return Err(crate::Ros2Error::Cloud("a depth image before any camera_info".into()));
                };
                let cloud = from_depth_image(&img, info)?.into();
                ib.cloud = Some((Instant::now(), cloud, ib.body));
                ib.frames += 1;
                Ok(())
            })?);
        } else {
            subscribers.push(node.subscribe::<PointCloud2, _>(&t.cloud, &inbox, |p, ib| {
                // Kept in the payload, read there by perception (no copy into triples).
                let cloud = frame_cloud(shared_payload(p))?;
                ib.cloud = Some((Instant::now(), cloud, ib.body));
                ib.frames += 1;
                Ok(())
            })?);
        }
        if !t.body_pose.is_empty() {
            subscribers.push(node.subscribe::<Twist, _>(&t.body_pose, &inbox, |p, ib| {
                let twist: Twist = decode(&p.to_bytes())?;
                let pose = twist.as_body_pose();
                ib.body =
                    Some(pose.ok_or_else(|| crate::Ros2Error::BodyPose(format!("a non-finite value in {twist:?}")))?);
                Ok(())
            })?);
        }
        let period = model.time_delta;
        let mut robot = RosRobot {
            model,
            cfg,
            inbox,
            remote: Remote::default(),
            remote_pubs,
            tip_pubs,
            manual: [None, None],
            start: Instant::now(),
            period,
            ticks: 0,
            next_remote_at: 0.0,
            last_frame: 0,
            body_at_look: None,
            _subscribers: subscribers,
            _node_token: node_token,
            session,
        };
        let timeout = robot.cfg.connect_timeout_s;
        let deadline = Instant::now() + Duration::from_secs_f64(timeout);
        while robot.latest_joints().is_none() {
            if Instant::now() > deadline {
                return Err(RobotError::Disconnected(format!(
                    "no joint states on {} within {timeout} s{}",
                    robot.cfg.topics.joint_states,
                    robot.refusal_note()
                )));
            }
            robot.publish_remote_if_due(true)?;
            std::thread::sleep(Duration::from_secs_f64(period));
        }
        Ok(robot)
    }

    /// The Zenoh session (the same process may share it for the fleet).
    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }

    /// The robot model it drives.
    pub fn model(&self) -> &RobotModel {
        &self.model
    }

    /// The tip position streamed to a manipulated leg, base_link; None for a leg OpenSHC has.
    pub fn tip_target(&self, leg: LegId) -> Option<Vector3<f64>> {
        self.manual.iter().flatten().find(|m| m.leg == leg).map(|m| m.target)
    }

    /// Samples refused so far and why the last one was.
    pub fn refusals(&self) -> (u64, Option<String>) {
        self.inbox.lock().map_or((0, None), |ib| (ib.refused, ib.last_refusal.clone()))
    }

    /// The legs OpenSHC has MANUAL for legi now (leaving ones included).
    pub fn manual_legs(&self) -> Vec<LegId> {
        self.manual.iter().flatten().map(|m| m.leg).collect()
    }

    fn refusal_note(&self) -> String {
        match self.refusals() {
            (0, _) => String::new(),
            (n, why) => format!(" ({n} samples refused; last: {})", why.unwrap_or_default()),
        }
    }

    fn now(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    fn latest_joints(&self) -> Option<(Instant, RobotState)> {
        self.inbox.lock().ok().and_then(|ib| ib.joints.clone())
    }

    /// The latest joint states if they are fresh; stale ones make the legs safe first.
    fn fresh_joints(&mut self) -> Result<RobotState, RobotError> {
        let limit = Duration::from_secs_f64(self.period * self.cfg.stale_periods as f64);
        match self.latest_joints() {
            Some((at, mut s)) if at.elapsed() <= limit => {
                s.time = self.now();
                Ok(s)
            }
            last => {
                let age = last.map_or("never".to_owned(), |(at, _)| format!("{:.3} s ago", at.elapsed().as_secs_f64()));
                let released = self.make_safe();
                Err(RobotError::Disconnected(format!(
                    "no joint states on {} for {} control periods (last {age}){}{}",
                    self.cfg.topics.joint_states,
                    self.cfg.stale_periods,
                    released,
                    self.refusal_note()
                )))
            }
        }
    }

    /// Hands the manipulating legs back to OpenSHC's walking stance (a toggle each, once, one
    /// leg at a time); says which legs are going back.
    fn make_safe(&mut self) -> String {
        let now = self.now();
        let mut legs = Vec::new();
        for slot in Slot::BOTH {
            let busy = self.transition_in_progress(now);
            if let Some(m) = self.manual[slot.index()].as_mut() {
                // OpenSHC ignores a toggle while another leg is changing state: one at a time,
                // the next on a later call.
                if m.leaving_since.is_none() && !busy {
                    m.leaving_since = Some(now);
                    self.remote.toggle(slot);
                }
                // Named while it goes back, also to a caller asking again after the first error.
                legs.push(m.leg.name());
            }
        }
        if legs.is_empty() {
            return String::new();
        }
        let sent = self.publish_remote_if_due(true);
        format!(
            "; {} handed back to OpenSHC's walking stance{}",
            legs.join(" and "),
            if sent.is_ok() { "" } else { " (the request could not be sent)" }
        )
    }

    /// A leg handed back less than `manual_transition_s` ago is still changing state.
    fn transition_in_progress(&self, now: f64) -> bool {
        self.manual.iter().flatten().any(|m| m.leaving_since.is_some_and(|t| now - t < self.cfg.manual_transition_s))
    }

    fn publish_remote_if_due(&mut self, now_anyway: bool) -> Result<(), RobotError> {
        let now = self.now();
        if !now_anyway && now < self.next_remote_at {
            return Ok(());
        }
        self.next_remote_at = now + 1.0 / REMOTE_HZ;
        let m = self.remote.messages();
        let p = &mut self.remote_pubs;
        p.system_state.put(&Int8 { data: m.system_state })?;
        p.robot_state.put(&Int8 { data: m.robot_state })?;
        for i in 0..2 {
            p.selection[i].put(&Int8 { data: m.selection[i] })?;
            p.leg_state[i].put(&Int8 { data: m.leg_state[i] })?;
        }
        Ok(())
    }

    /// OpenSHC's body pose now, if one came.
    fn body_now(&self) -> Option<Isometry3<f64>> {
        self.inbox.lock().ok().and_then(|ib| ib.body)
    }

    /// How far OpenSHC has the body shifted (metres, in the floor's plane) and turned (radians)
    /// from its neutral pose, when farther than legi's plans can bear.
    fn body_posed(&self) -> Option<(f64, f64)> {
        let body = self.body_now()?;
        let (m, r) = (body.translation.vector.xy().norm(), body.rotation.angle());
        (m > BODY_MOVED_M || r > BODY_TURNED_RAD).then_some((m, r))
    }

    /// How far the body moved (metres, height included) and turned (radians) since the last
    /// look, when farther than a plan from it can bear.
    fn body_moved_since_the_look(&self) -> Option<(f64, f64)> {
        let moved = self.body_at_look?.inverse() * self.body_now()?;
        let (m, r) = (moved.translation.vector.norm(), moved.rotation.angle());
        (m > BODY_MOVED_M || r > BODY_TURNED_RAD).then_some((m, r))
    }

    /// One round of the driver's own work: the remote interface when due, the manual legs' tip
    /// positions, legs home handed back, left legs' slots freed.
    fn service(&mut self) -> Result<(), RobotError> {
        // Legs already going back are OpenSHC's again.
        let manipulating = self.manual.iter().flatten().any(|m| m.leaving_since.is_none());
        if let Some((m, r)) = self.body_moved_since_the_look().filter(|_| manipulating) {
            let released = self.make_safe();
            return Err(RobotError::Fault(format!(
                "OpenSHC moved the body {:.1} mm and turned it {:.2} deg since the frame the motion was planned from, with a leg MANUAL (its tip moves with the body){released}",
                m * 1e3,
                r.to_degrees()
            )));
        }
        let state = self.fresh_joints()?;
        let now = self.now();
        let mut toggled = false;
        for slot in Slot::BOTH {
            let busy = self.transition_in_progress(now);
            let Some(m) = self.manual[slot.index()].as_mut() else { continue };
            if let Some(since) = m.leaving_since {
                if now - since >= self.cfg.manual_transition_s {
                    self.manual[slot.index()] = None;
                    self.remote.select(slot, None);
                    toggled = true;
                }
                continue;
            }
            let lm = self.model.leg(m.leg);
            let stance = lm.stance_tip;
            let actual = lm.fk(&state.leg_positions(m.leg)).translation.vector;
            if (m.target - stance).norm() < AWAY_M && (actual - stance).norm() < 2.0 * AWAY_M {
                let since = *m.home_since.get_or_insert(now);
                if now - since >= HOME_S && !busy {
                    m.leaving_since = Some(now);
                    self.remote.toggle(slot);
                    toggled = true;
                    continue;
                }
            } else {
                m.home_since = None;
            }
            let t = m.target;
            let pose = Pose { position: Point { x: t.x, y: t.y, z: t.z }, orientation: Quaternion::default() };
            self.tip_pubs[slot.index()].put(&pose)?;
        }
        self.publish_remote_if_due(toggled)
    }

    fn slot_of(&self, leg: LegId) -> Option<Slot> {
        Slot::BOTH
            .into_iter()
            .find(|s| self.manual[s.index()].is_some_and(|m| m.leg == leg && m.leaving_since.is_none()))
    }

    /// Sleeps `seconds` of robot time serving the legs.
    fn serve_for(&mut self, seconds: f64) -> Result<(), RobotError> {
        let until = self.now() + seconds;
        while self.now() < until {
            std::thread::sleep(Duration::from_secs_f64(self.period.min(until - self.now()).max(0.0)));
            self.service()?;
        }
        Ok(())
    }

    /// Selects `leg`, toggles it MANUAL and waits until OpenSHC has it: at least
    /// `manual_transition_s`, and its tip lifted. Fails after three times that.
    fn enter_manual(&mut self, leg: LegId) -> Result<Slot, RobotError> {
        // A leg being handed back (this one or another: OpenSHC changes one leg at a time)
        // finishes that first.
        while self.manual.iter().flatten().any(|m| m.leg == leg) || self.transition_in_progress(self.now()) {
            self.serve_for(self.period)?;
        }
        if let Some((m, r)) = self.body_posed() {
            return Err(RobotError::InvalidCommand(format!(
                "{leg}: OpenSHC holds the body shifted {:.1} mm and turned {:.2} deg from its neutral pose; legi's stance and plans are for the neutral body (reset OpenSHC's pose first)",
                m * 1e3,
                r.to_degrees()
            )));
        }
        let Some(slot) = Slot::BOTH.into_iter().find(|s| self.manual[s.index()].is_none()) else {
            return Err(RobotError::InvalidCommand(format!(
                "{leg}: OpenSHC manipulates at most two legs at once ({} are)",
                self.manual_legs().iter().map(|l| l.name()).collect::<Vec<_>>().join(", ")
            )));
        };
        self.remote.select(slot, Some(leg));
        self.publish_remote_if_due(true)?;
        // OpenSHC takes the selection from syropod_remote's stream: give it two rounds.
        self.serve_for(2.0 / REMOTE_HZ)?;
        self.remote.toggle(slot);
        self.publish_remote_if_due(true)?;
        let stance_z = self.model.leg(leg).stance_tip.z;
        let t0 = self.now();
        // OpenSHC raises the leg along a timed trajectory and has it MANUAL when that ends: the
        // tip lifted and still for SETTLED_S.
        let mut still_since: Option<(f64, Vector3<f64>)> = None;
        loop {
            let state = self.fresh_joints()?;
            let tip = self.model.leg(leg).fk(&state.leg_positions(leg)).translation.vector;
            let now = self.now();
            let waited = now - t0;
            let still = match still_since {
                Some((since, at)) if (tip - at).norm() < SETTLED_M => now - since >= SETTLED_S,
                _ => {
                    still_since = Some((now, tip));
                    false
                }
            };
            if waited >= self.cfg.manual_transition_s && tip.z > stance_z + LIFTED_M && still {
                self.manual[slot.index()] = Some(Manual { leg, target: tip, home_since: None, leaving_since: None });
                if self.body_at_look.is_none() {
                    self.body_at_look = self.body_now();
                }
                return Ok(slot);
            }
            if waited > 3.0 * self.cfg.manual_transition_s + 1.0 {
                // Undo the toggle: the leg is OpenSHC's again.
                self.remote.toggle(slot);
                self.remote.select(slot, None);
                let _ = self.publish_remote_if_due(true);
                return Err(RobotError::Fault(format!(
                    "OpenSHC did not turn {leg} MANUAL within {waited:.1} s (its tip at z {:.3} m, stance {:.3} m): is it RUNNING?",
                    tip.z, stance_z
                )));
            }
            self.serve_for(self.period)?;
        }
    }

    /// Tip targets for legs, base_link: a leg not manipulated yet stays OpenSHC's unless asked to
    /// move; one that is asked is made MANUAL first (the whole batch checked before).
    fn command_tip_positions(&mut self, targets: &[(LegId, Vector3<f64>)]) -> Result<(), RobotError> {
        if let Some((leg, p)) = targets.iter().find(|(_, p)| !p.iter().all(|v| v.is_finite())) {
            return Err(RobotError::InvalidCommand(format!("{leg}: non-finite tip target {p:?}")));
        }
        // A leg is taken from OpenSHC only when asked to move: away from its stance and from
        // where it stands (holding a walking leg where it is, as a freeze does, leaves it be).
        let state = self.fresh_joints()?;
        let entering: Vec<LegId> = targets
            .iter()
            .filter(|(leg, p)| {
                let lm = self.model.leg(*leg);
                let here = lm.fk(&state.leg_positions(*leg)).translation.vector;
                self.slot_of(*leg).is_none() && (p - lm.stance_tip).norm() >= AWAY_M && (p - here).norm() >= AWAY_M
            })
            .map(|(leg, _)| *leg)
            .collect();
        let busy = self.manual.iter().flatten().filter(|m| !entering.contains(&m.leg)).count();
        if busy + entering.len() > 2 {
            return Err(RobotError::InvalidCommand(format!(
                "OpenSHC manipulates at most two legs at once; asked for {} more with {busy} manual",
                entering.len()
            )));
        }
        for leg in entering {
            self.enter_manual(leg)?;
        }
        for (leg, p) in targets {
            if let Some(slot) = self.slot_of(*leg) {
                if let Some(m) = self.manual[slot.index()].as_mut() {
                    m.target = *p;
                }
            }
        }
        Ok(())
    }
}

impl RobotIo for RosRobot {
    fn control_period(&self) -> f64 {
        self.period
    }

    fn time(&self) -> f64 {
        self.now()
    }

    fn wait_tick(&mut self) -> Result<f64, RobotError> {
        self.ticks += 1;
        let due = self.start + Duration::from_secs_f64(self.ticks as f64 * self.period);
        if let Some(d) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
        self.service()?;
        Ok(self.now())
    }

    fn joint_states(&mut self) -> Result<RobotState, RobotError> {
        self.fresh_joints()
    }

    fn command_joints(&mut self, commands: &[LegJointCommand]) -> Result<(), RobotError> {
        if let Some(c) = commands.iter().find(|c| !c.positions.iter().all(|v| v.is_finite())) {
            return Err(RobotError::InvalidCommand(format!("{}: non-finite joint target {:?}", c.leg, c.positions)));
        }
        let targets: Vec<(LegId, Vector3<f64>)> =
            commands.iter().map(|c| (c.leg, self.model.leg(c.leg).fk(&c.positions).translation.vector)).collect();
        self.command_tip_positions(&targets)
    }

    fn command_tips(&mut self, commands: &[LegTipCommand]) -> Result<(), RobotError> {
        let targets: Vec<(LegId, Vector3<f64>)> =
            commands.iter().map(|c| (c.leg, Vector3::from(c.tip.translation))).collect();
        self.command_tip_positions(&targets)
    }

    fn depth_frame(&mut self) -> Result<DepthFrame, RobotError> {
        let deadline = Instant::now() + Duration::from_secs_f64(FRAME_WAIT_S);
        loop {
            // Taken, not copied: each frame is returned once.
            let fresh = self.inbox.lock().ok().and_then(|mut ib| {
                let n = ib.frames;
                (n > self.last_frame).then(|| ib.cloud.take()).flatten().map(|c| (n, c))
            });
            if let Some((n, (at, cloud, body))) = fresh {
                self.last_frame = n;
                self.body_at_look = body;
                let age = at.elapsed().as_secs_f64();
                // The height is the model's clearance (see the module's notes).
                let mut level = body.unwrap_or_else(Isometry3::identity);
                level.translation.vector.z = 0.0;
                let pose = CorePose::from_isometry(&self.model.camera_in_footprint_posed(&level));
                return Ok(DepthFrame { time: self.now() - age, cloud, camera_pose: pose });
            }
            if Instant::now() > deadline {
                return Err(RobotError::NoFrame(format!(
                    "no new frame on {} within {FRAME_WAIT_S} s{}",
                    if self.cfg.topics.cloud.is_empty() {
                        &self.cfg.topics.depth_image
                    } else {
                        &self.cfg.topics.cloud
                    },
                    self.refusal_note()
                )));
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }
}

impl Drop for RosRobot {
    fn drop(&mut self) {
        // Legs still manipulated go back to OpenSHC's walking stance.
        let _ = self.make_safe();
    }
}
