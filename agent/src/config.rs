//! The agent's configuration: one TOML file with a default for everything
//! (agent/config/agent.toml shows them all); command-line flags override it.

use crate::supervisor::{Mode, SupervisorConfig};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The whole agent config file. A missing key takes its default; an unknown key is an error.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AgentConfig {
    /// One key segment: letters, digits, '-' and '_'.
    pub robot_id: String,
    /// The mode the agent starts in (an operator holding the lease may change it).
    pub mode: Mode,
    /// `[robot]`: the simulated robot.
    pub robot: RobotSection,
    /// `[perception]`: how often and how the robot looks for obstacles.
    pub perception: PerceptionSection,
    /// `[legipulation]`: what the robot does about an obstacle in its path.
    pub legipulation: LegipulationSection,
    /// `[supervisor]`: approval and lease timing.
    pub supervisor: SupervisorConfig,
    /// `[link]`: what goes out over Zenoh, and how fast.
    pub link: LinkSection,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
/// `[robot]`: the simulated robot the agent drives.
pub struct RobotSection {
    /// The simulated robot's scenario: a built-in name or a scenario TOML file.
    pub scenario: String,
    /// Seed of the simulated camera's noise.
    pub seed: u64,
    /// Pace the simulation to the wall clock, as a real robot runs.
    pub realtime: bool,
    /// Keep every n-th camera row and column (1 = the D435's full 640x480). Overrides the
    /// scenario's; a fleet of simulated robots on one small machine needs fewer rays.
    pub camera_decimation: Option<u32>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
/// `[perception]`: the obstacle search's rate and settings.
pub struct PerceptionSection {
    /// Frames per second of robot time while the robot looks for obstacles.
    pub rate_hz: f64,
    /// A perception config TOML (agent/config/perception.toml shows the defaults).
    pub config: Option<PathBuf>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
/// `[legipulation]`: the behaviour, its fallback, the overload threshold and when an obstacle
/// counts as in the path or as moved.
pub struct LegipulationSection {
    /// A built-in behaviour name or a behaviour TOML file.
    pub behaviour: String,
    /// What to do after an overload instead of returning to stance (None: return to stance).
    pub alternative: Option<String>,
    /// Overload threshold, mA (None: the robot model's, 3200).
    pub overload_threshold_ma: Option<f64>,
    /// Pushes (and rejected plans) tried on an obstacle still in the path before the robot
    /// stops trying; the count restarts when the path is clear, on an abort or a mode change.
    pub max_attempts: u32,
    /// Corridor margin each side of the body, m: an obstacle outside it is not in the path.
    pub corridor_margin_m: f64,
    /// Pose the body over the planted feet when the leg cannot reach from the neutral stance
    /// (off by default: on the Bullet proxy the standing legs' motors come within 10 % of the
    /// overload threshold in every reaching pose; see the README).
    pub posing: bool,
    /// Walk to a stand-off from which the push is accepted, push, and walk back, when neither
    /// the neutral stance nor posing lets the leg reach.
    pub stepping: bool,
    /// Stepped pushes one plan may chain while the obstacle is predicted to stay in the path.
    pub max_strokes: usize,
    /// A posed body's standing legs keep their predicted efforts below this share of the
    /// overload threshold.
    pub posing_effort_fraction: f64,
    /// A plan waiting for approval is superseded when the obstacle's box moves more than this, m.
    pub replan_distance_m: f64,
    /// ... or turns more than this, degrees.
    pub replan_yaw_deg: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
/// `[link]`: status rate, telemetry batching and the queue between the loop and Zenoh.
pub struct LinkSection {
    /// Status is published at least this often (and on every transition), s of robot time.
    pub status_period_s: f64,
    /// Control ticks per effort telemetry message.
    pub effort_batch_ticks: usize,
    /// Messages the publisher may hold before telemetry is dropped (and counted).
    pub queue_capacity: usize,
    /// How long a command waits for the control loop, s.
    pub command_timeout_s: f64,
}

impl Default for AgentConfig {
    fn default() -> Self {
        Self {
            robot_id: "weaver-1".into(),
            mode: Mode::Supervised,
            robot: RobotSection::default(),
            perception: PerceptionSection::default(),
            legipulation: LegipulationSection::default(),
            supervisor: SupervisorConfig::default(),
            link: LinkSection::default(),
        }
    }
}

impl Default for RobotSection {
    fn default() -> Self {
        Self { scenario: legi_sim::Scenario::DEFAULT.into(), seed: 1, realtime: true, camera_decimation: None }
    }
}

impl Default for PerceptionSection {
    fn default() -> Self {
        Self { rate_hz: 10.0, config: None }
    }
}

impl Default for LegipulationSection {
    fn default() -> Self {
        Self {
            behaviour: legi_legipulation::Behaviour::DEFAULT.into(),
            alternative: None,
            overload_threshold_ma: None,
            max_attempts: 3,
            corridor_margin_m: legi_legipulation::Corridor::MARGIN_M,
            posing: false,
            stepping: true,
            max_strokes: 4,
            posing_effort_fraction: 0.9,
            replan_distance_m: 0.02,
            replan_yaw_deg: 5.0,
        }
    }
}

impl Default for LinkSection {
    fn default() -> Self {
        Self { status_period_s: 0.5, effort_batch_ticks: 10, queue_capacity: 1024, command_timeout_s: 1.0 }
    }
}

/// Why a config cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file cannot be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file named.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The file is not TOML, or has an unknown key or a value of the wrong type.
    #[error("{path}: {detail}")]
    Parse {
        /// The file named.
        path: PathBuf,
        /// The TOML parser's message, with the line.
        detail: String,
    },
    /// A value breaks its rule (see [`AgentConfig::validate`]).
    #[error("{field} = {value}: {rule}")]
    Invalid {
        /// The key's path in the file, e.g. `perception.rate_hz` (or a group of keys, e.g.
        /// `supervisor timeouts`).
        field: &'static str,
        /// The value found, as text (the whole section when `field` names a group).
        value: String,
        /// What the value must be.
        rule: String,
    },
}

impl AgentConfig {
    /// Reads and parses the TOML file at `path`; keys it leaves out take their defaults. Does
    /// not validate: call [`AgentConfig::validate`] after any command-line overrides.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read { path: path.into(), source })?;
        let c: Self =
            toml::from_str(&text).map_err(|e| ConfigError::Parse { path: path.into(), detail: e.to_string() })?;
        Ok(c)
    }

    /// Checks every rule a file or a flag can break: the robot id is one key segment, rates,
    /// periods and timeouts are > 0, batch and queue sizes >= 1, the overload threshold (when
    /// set) is below the 3500 mA motor shutdown, the tolerances are finite and positive (the
    /// corridor margin may be 0), the camera decimation is in 1..=64. The first broken rule is
    /// the error.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |field, value: String, rule: &str| Err(ConfigError::Invalid { field, value, rule: rule.to_string() });
        if let Err(e) = legi_protocol::keys::validate_robot_id(&self.robot_id) {
            return Err(ConfigError::Invalid { field: "robot_id", value: self.robot_id.clone(), rule: e.to_string() });
        }
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if !pos(self.perception.rate_hz) {
            return bad("perception.rate_hz", self.perception.rate_hz.to_string(), "must be > 0");
        }
        if !pos(self.link.status_period_s) {
            return bad("link.status_period_s", self.link.status_period_s.to_string(), "must be > 0");
        }
        if !pos(self.link.command_timeout_s) {
            return bad("link.command_timeout_s", self.link.command_timeout_s.to_string(), "must be > 0");
        }
        if self.link.effort_batch_ticks == 0 || self.link.queue_capacity == 0 {
            return bad("link.effort_batch_ticks / queue_capacity", "0".into(), "must be >= 1");
        }
        if !pos(self.supervisor.approval_timeout_s) || !pos(self.supervisor.lease_ttl_s) {
            return bad("supervisor timeouts", format!("{:?}", self.supervisor), "must be > 0");
        }
        if let Some(t) = self.legipulation.overload_threshold_ma {
            if !pos(t) || t >= legi_protocol::MOTOR_SHUTDOWN_MA {
                let shutdown = legi_protocol::MOTOR_SHUTDOWN_MA;
                return bad(
                    "legipulation.overload_threshold_ma",
                    t.to_string(),
                    &format!("must be in (0, {shutdown}): the motors shut down at {shutdown} mA"),
                );
            }
        }
        if self.legipulation.max_strokes == 0 {
            return bad("legipulation.max_strokes", "0".into(), "must be >= 1: a plan has at least its one push");
        }
        if self.legipulation.max_attempts == 0 {
            return bad("legipulation.max_attempts", "0".into(), "must be >= 1: with none the robot never pushes");
        }
        let l = &self.legipulation;
        let margin_ok = l.corridor_margin_m.is_finite() && l.corridor_margin_m >= 0.0;
        if !(margin_ok && pos(l.replan_distance_m) && pos(l.replan_yaw_deg)) {
            return bad("legipulation tolerances", format!("{l:?}"), "must be finite and positive");
        }
        if let Some(d) = self.robot.camera_decimation {
            if !(1..=64).contains(&d) {
                return bad("robot.camera_decimation", d.to_string(), "must be in 1..=64");
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_file_states_the_defaults() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/agent.toml");
        let c = AgentConfig::from_file(&path).unwrap();
        assert_eq!(c, AgentConfig::default(), "agent/config/agent.toml must list the defaults as they are");
        c.validate().unwrap();
    }

    #[test]
    fn unknown_keys_and_bad_values_are_refused() {
        assert!(toml::from_str::<AgentConfig>("robot_idd = \"x\"").is_err());
        let c = AgentConfig { robot_id: "a/b".into(), ..Default::default() };
        assert!(c.validate().is_err());
        let mut c = AgentConfig::default();
        c.legipulation.overload_threshold_ma = Some(3600.0);
        assert!(c.validate().unwrap_err().to_string().contains("3500"));
        let mut c = AgentConfig::default();
        c.perception.rate_hz = f64::NAN;
        assert!(c.validate().is_err());
    }
}
