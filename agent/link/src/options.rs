//! Session options from the command line, on top of an optional Zenoh config file.

use std::path::PathBuf;
use thiserror::Error;

/// What kind of Zenoh node a process is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// An agent or an operator: meets others directly or through routers.
    Peer,
    /// `agent router`: forwards between peers on different machines.
    Router,
}

/// The same Zenoh flags for `agent run`, `agent router` and `operator-cli`.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ZenohOptions {
    /// Zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable).
    #[arg(long = "listen", value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Zenoh endpoint to connect to, e.g. a router's tcp/10.0.0.5:7447 (repeatable).
    #[arg(long = "connect", value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// A Zenoh configuration file (JSON5), passed through as is: routers, TLS, access
    /// control. --listen and --connect add to it.
    #[arg(long = "zenoh-config", value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
    /// Find peers by UDP multicast on the local network. Off unless asked for (or set in the
    /// config file): robots meet through explicit endpoints or routers.
    #[arg(long)]
    pub multicast_scouting: bool,
}

/// Why the options do not make a Zenoh configuration.
#[derive(Debug, Error)]
pub enum OptionsError {
    /// The `--zenoh-config` file is missing or not a Zenoh config.
    #[error("cannot use Zenoh config {path}: {detail}")]
    ConfigFile {
        /// The file given.
        path: PathBuf,
        /// Zenoh's message.
        detail: String,
    },
    /// An endpoint is not `proto/address[:port]`.
    #[error("bad Zenoh endpoint {endpoint:?}: {detail} (expected e.g. tcp/127.0.0.1:7447)")]
    Endpoint {
        /// The endpoint given.
        endpoint: String,
        /// What is missing.
        detail: String,
    },
    /// Zenoh refused a setting (an endpoint it cannot parse, for instance).
    #[error("cannot set Zenoh option {key}: {detail}")]
    Option {
        /// The config key.
        key: String,
        /// Zenoh's message.
        detail: String,
    },
}

impl ZenohOptions {
    /// Options for a process on this machine only (tests, benchmarks): listen on
    /// 127.0.0.1:`listen` (none if None), connect to 127.0.0.1 at each of `connect`.
    pub fn loopback(listen: Option<u16>, connect: &[u16]) -> Self {
        Self {
            listen: listen.map(|p| format!("tcp/127.0.0.1:{p}")).into_iter().collect(),
            connect: connect.iter().map(|p| format!("tcp/127.0.0.1:{p}")).collect(),
            zenoh_config: None,
            multicast_scouting: false,
        }
    }

    /// The session configuration. Without a config file: the given mode, multicast scouting
    /// off (unless asked), and a peer listens on loopback only (an ephemeral port) unless told
    /// where: nothing is reachable from another machine that the user did not open. (A peer
    /// with no listener at all does not see the others through a router in zenoh 1.10.)
    pub fn to_config(&self, role: Role) -> Result<zenoh::Config, OptionsError> {
        let mut config = match &self.zenoh_config {
            Some(path) => zenoh::Config::from_file(path)
                .map_err(|e| OptionsError::ConfigFile { path: path.clone(), detail: e.to_string() })?,
            None => {
                let mut c = zenoh::Config::default();
                set(&mut c, "mode", if role == Role::Router { "\"router\"" } else { "\"peer\"" })?;
                set(&mut c, "scouting/multicast/enabled", if self.multicast_scouting { "true" } else { "false" })?;
                if !self.multicast_scouting {
                    // Nothing to wait for: without this a session takes 0.5 s to open.
                    set(&mut c, "scouting/delay", "0")?;
                }
                let default_listen = if role == Role::Router { "[]" } else { "[\"tcp/127.0.0.1:0\"]" };
                set(&mut c, "listen/endpoints", default_listen)?;
                c
            }
        };
        if self.zenoh_config.is_some() {
            if role == Role::Router {
                set(&mut config, "mode", "\"router\"")?;
            }
            if self.multicast_scouting {
                set(&mut config, "scouting/multicast/enabled", "true")?;
            }
        }
        for e in self.listen.iter().chain(&self.connect) {
            check_endpoint(e)?;
        }
        if !self.listen.is_empty() {
            set(&mut config, "listen/endpoints", &json_list(&self.listen))?;
        }
        if !self.connect.is_empty() {
            set(&mut config, "connect/endpoints", &json_list(&self.connect))?;
        }
        Ok(config)
    }
}

fn set(c: &mut zenoh::Config, key: &str, value: &str) -> Result<(), OptionsError> {
    c.insert_json5(key, value).map_err(|e| OptionsError::Option { key: key.to_string(), detail: e.to_string() })
}

fn json_list(items: &[String]) -> String {
    serde_json::to_string(items).unwrap_or_else(|_| "[]".to_string())
}

/// Catches the common slips before Zenoh gives a less direct message.
fn check_endpoint(e: &str) -> Result<(), OptionsError> {
    let bad = |detail: &str| Err(OptionsError::Endpoint { endpoint: e.to_string(), detail: detail.to_string() });
    let Some((proto, addr)) = e.split_once('/') else { return bad("no protocol") };
    if proto.is_empty() {
        return bad("no protocol");
    }
    if addr.is_empty() {
        return bad("no address");
    }
    if matches!(proto, "tcp" | "udp" | "tls") && !addr.contains(':') {
        return bad("no port");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_open_nothing_unasked() {
        let c = ZenohOptions::default().to_config(Role::Peer).unwrap();
        assert_eq!(c.get_json("mode").unwrap(), "\"peer\"");
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
        assert_eq!(c.get_json("listen/endpoints").unwrap().replace(' ', ""), "[\"tcp/127.0.0.1:0\"]");
        let r = ZenohOptions::default().to_config(Role::Router).unwrap();
        assert_eq!(r.get_json("mode").unwrap(), "\"router\"");
        assert_eq!(r.get_json("listen/endpoints").unwrap().replace(' ', ""), "[]", "a router listens only where told");
        let m = ZenohOptions { multicast_scouting: true, ..Default::default() }.to_config(Role::Peer).unwrap();
        assert_eq!(m.get_json("scouting/multicast/enabled").unwrap(), "true");
    }

    #[test]
    fn endpoints_are_checked() {
        for bad in ["127.0.0.1:7447", "tcp/", "tcp/127.0.0.1", "/x"] {
            let o = ZenohOptions { connect: vec![bad.into()], ..Default::default() };
            assert!(o.to_config(Role::Peer).is_err(), "{bad}");
        }
        let o = ZenohOptions::loopback(Some(7001), &[7002]);
        assert!(o.to_config(Role::Router).is_ok());
    }

    #[test]
    fn a_zenoh_config_file_passes_through_and_flags_add_to_it() {
        let path = std::env::temp_dir().join(format!("legi-zenoh-{}.json5", std::process::id()));
        std::fs::write(
            &path,
            "{ mode: 'client', connect: { endpoints: ['tcp/127.0.0.1:7999'] },\n  // a comment, as JSON5 allows\n  scouting: { multicast: { enabled: false } } }",
        )
        .unwrap();
        let o = ZenohOptions {
            zenoh_config: Some(path.clone()),
            listen: vec!["tcp/127.0.0.1:7998".into()],
            ..Default::default()
        };
        let c = o.to_config(Role::Peer).unwrap();
        assert_eq!(c.get_json("mode").unwrap(), "\"client\"", "the file's mode is kept");
        assert!(c.get_json("connect/endpoints").unwrap().contains("7999"));
        assert!(c.get_json("listen/endpoints").unwrap().contains("7998"), "--listen adds to the file");
        // A router is a router whatever the file says.
        assert_eq!(o.to_config(Role::Router).unwrap().get_json("mode").unwrap(), "\"router\"");
        std::fs::write(&path, "{ mode: ").unwrap();
        assert!(matches!(o.to_config(Role::Peer), Err(OptionsError::ConfigFile { .. })));
        let _ = std::fs::remove_file(&path);
    }

    #[test]
    fn a_missing_config_file_says_which() {
        let o = ZenohOptions { zenoh_config: Some("/nonexistent/z.json5".into()), ..Default::default() };
        let e = o.to_config(Role::Peer).unwrap_err().to_string();
        assert!(e.contains("/nonexistent/z.json5"), "{e}");
    }
}
