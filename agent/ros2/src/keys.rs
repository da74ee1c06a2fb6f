//! Where ROS 2 data sits in Zenoh's key space, as rmw_zenoh (Jazzy) and zenoh-bridge-ros2dds
//! put it, and the liveliness tokens that make legi's node and topics visible in the ROS graph
//! (`ros2 node list`, `ros2 topic list`). From rmw_zenoh's `liveliness_utils.cpp` and
//! `docs/design.md`:
//!
//! - data: `<domain>/<topic, leading and trailing '/' stripped>/<pkg>::msg::dds_::<Name>_/<hash>`,
//!   the hash `RIHS01_<64 hex>` (Jazzy) or `TypeHashNotSupported` (Humble);
//! - tokens: `@ros2_lv/<domain>/<zid>/<node id>/<entity id>/<NN|MP|MS>/<enclave>/<namespace>/<node>`
//!   and, for a topic, `/<topic>/<type>/<hash>/<qos>`, every '/' inside a name written '%'.
//!
//! zenoh-bridge-ros2dds keys a topic by its bare name (leading '/' stripped).

use crate::error::Ros2Error;

/// rmw_zenoh's type hash for a distro without type hashes (Humble).
pub const NO_TYPE_HASH: &str = "TypeHashNotSupported";

/// Which ROS 2 the other side runs: whether keys carry type hashes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Distro {
    /// Jazzy and later: RIHS01 type hashes.
    #[default]
    Jazzy,
    /// Humble: `TypeHashNotSupported`.
    Humble,
}

impl std::str::FromStr for Distro {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "jazzy" | "kilted" | "rolling" => Ok(Distro::Jazzy),
            "humble" => Ok(Distro::Humble),
            other => Err(format!("unknown ROS 2 distro '{other}' (jazzy, kilted, rolling or humble)")),
        }
    }
}

/// How a topic's samples are keyed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum KeyStyle {
    /// rmw_zenoh: domain, topic, type and hash; every sample has an attachment.
    #[default]
    RmwZenoh,
    /// zenoh-bridge-ros2dds: the bare topic name, no attachment.
    Bridge,
}

/// `geometry_msgs/msg/Pose` as DDS names it: `geometry_msgs::msg::dds_::Pose_`.
pub fn dds_type_name(type_name: &str) -> Result<String, Ros2Error> {
    let parts: Vec<&str> = type_name.split('/').collect();
    match parts.as_slice() {
        [pkg, kind, name] if !pkg.is_empty() && !kind.is_empty() && !name.is_empty() => {
            Ok(format!("{pkg}::{kind}::dds_::{name}_"))
        }
        _ => Err(Ros2Error::Key(format!("'{type_name}' is not a ROS 2 type name (package/msg/Name)"))),
    }
}

/// A fully qualified topic name (`/a/b`), checked: it starts with '/', has no empty part and
/// no character a Zenoh key or a ROS name cannot hold.
fn checked_topic(topic: &str) -> Result<&str, Ros2Error> {
    let bare = topic.trim_matches('/');
    let ok = topic.starts_with('/')
        && !bare.is_empty()
        && bare
            .split('/')
            .all(|p| !p.is_empty() && p.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '~'));
    if ok {
        Ok(bare)
    } else {
        Err(Ros2Error::Key(format!(
            "'{topic}' is not a fully qualified ROS 2 topic name (/name/of/topic: letters, digits, '_')"
        )))
    }
}

/// One topic of one type, as keyed on the wire.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicKey {
    /// The topic, fully qualified (`/joint_states`).
    pub topic: String,
    /// `package/msg/Name`.
    pub type_name: String,
    /// The type hash the key carries (`RIHS01_...` or [`NO_TYPE_HASH`]).
    pub type_hash: String,
}

impl TopicKey {
    /// The key of `topic` carrying `M`, for `distro`.
    pub fn of<M: crate::msg::RosMessage>(topic: &str, distro: Distro) -> Result<TopicKey, Ros2Error> {
        checked_topic(topic)?;
        let type_hash = match distro {
            Distro::Jazzy => M::TYPE_HASH,
            Distro::Humble => NO_TYPE_HASH,
        };
        Ok(TopicKey { topic: topic.to_owned(), type_name: M::TYPE_NAME.to_owned(), type_hash: type_hash.to_owned() })
    }

    /// The data key expression in `style` (rmw_zenoh's needs the domain).
    pub fn data_key(&self, style: KeyStyle, domain: u32) -> Result<String, Ros2Error> {
        let bare = checked_topic(&self.topic)?;
        Ok(match style {
            KeyStyle::RmwZenoh => format!("{domain}/{bare}/{}/{}", dds_type_name(&self.type_name)?, self.type_hash),
            KeyStyle::Bridge => bare.to_owned(),
        })
    }

    /// Checks a sample's rmw_zenoh key against this topic: the same topic with another type or
    /// type hash is a typed mismatch naming both (a publisher built from other message files).
    pub fn check_received(&self, key: &str, domain: u32) -> Result<(), Ros2Error> {
        let expected = self.data_key(KeyStyle::RmwZenoh, domain)?;
        if key == expected || Some(key) == checked_topic(&self.topic).ok() {
            return Ok(());
        }
        let mut parts = key.rsplitn(3, '/');
        let (hash, ty) = (parts.next().unwrap_or(""), parts.next().unwrap_or(""));
        Err(Ros2Error::TypeMismatch {
            expected: format!("{} ({})", dds_type_name(&self.type_name)?, self.type_hash),
            got: format!("{ty} ({hash}) on {key}"),
        })
    }
}

/// The QoS of a topic's entity, as its liveliness token states it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Reliable (else best effort).
    pub reliable: bool,
    /// Transient local (else volatile).
    pub transient_local: bool,
    /// Keep-last depth.
    pub depth: u32,
}

impl Qos {
    /// `rclcpp::QoS(10)`: reliable, volatile, keep last 10.
    pub const DEFAULT: Qos = Qos { reliable: true, transient_local: false, depth: 10 };
    /// `rclcpp::SensorDataQoS()`: best effort, volatile, keep last 5.
    pub const SENSOR_DATA: Qos = Qos { reliable: false, transient_local: false, depth: 5 };

    /// rmw_zenoh's `qos_to_keyexpr`: each field written only where it differs from its defaults
    /// (reliable, volatile, keep last, depth 42, automatic liveliness, infinite durations):
    /// `reliability:durability:history,depth:deadline:lifespan:liveliness,lease`.
    pub fn keyexpr(&self) -> String {
        let rel = if self.reliable { "" } else { "2" };
        let dur = if self.transient_local { "1" } else { "" };
        let depth = if self.depth == 42 { String::new() } else { self.depth.to_string() };
        format!("{rel}:{dur}:,{depth}:,:,:,,")
    }
}

/// An entity's kind in a liveliness token.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EntityKind {
    /// A publisher (`MP`).
    Publisher,
    /// A subscription (`MS`).
    Subscription,
}

/// The node legi's topics belong to, on one Zenoh session.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeIdentity {
    /// ROS domain id.
    pub domain: u32,
    /// The Zenoh session's id, as zenoh prints it.
    pub zid: String,
    /// The node's id in its session.
    pub node_id: u64,
    /// Namespace (`/` for none).
    pub namespace: String,
    /// Node name.
    pub name: String,
}

/// '/' written '%', as rmw_zenoh mangles names inside tokens.
fn mangle(s: &str) -> String {
    s.replace('/', "%")
}

impl NodeIdentity {
    fn prefix(&self, entity_id: u64, kind: &str) -> String {
        // The enclave is the default one, "/".
        format!(
            "@ros2_lv/{}/{}/{}/{entity_id}/{kind}/%/{}/{}",
            self.domain,
            self.zid,
            self.node_id,
            mangle(&self.namespace),
            self.name
        )
    }

    /// The node's own token (`NN`; its entity id is its node id).
    pub fn node_token(&self) -> String {
        self.prefix(self.node_id, "NN")
    }

    /// A publisher's or subscription's token.
    pub fn entity_token(
        &self,
        kind: EntityKind,
        entity_id: u64,
        topic: &TopicKey,
        qos: Qos,
    ) -> Result<String, Ros2Error> {
        checked_topic(&topic.topic)?;
        let k = match kind {
            EntityKind::Publisher => "MP",
            EntityKind::Subscription => "MS",
        };
        Ok(format!(
            "{}/{}/{}/{}/{}",
            self.prefix(entity_id, k),
            mangle(&topic.topic),
            dds_type_name(&topic.type_name)?,
            topic.type_hash,
            qos.keyexpr()
        ))
    }
}
