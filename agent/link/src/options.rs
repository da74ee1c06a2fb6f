//! Session options from the command line, on top of an optional Zenoh config file.

use std::path::{Path, PathBuf};
use thiserror::Error;

/// What kind of Zenoh node a process is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// An agent or an operator: meets others directly or through routers.
    Peer,
    /// `agent router`: forwards between peers on different machines.
    Router,
}

/// A Zenoh config for a client of the routers it connects to: it listens nowhere and does
/// not scout, so every link it has goes through a router (or a proxy in front of one).
pub const CLIENT_ONLY_JSON5: &str =
    "{ mode: 'client', listen: { endpoints: [] }, scouting: { multicast: { enabled: false } } }";

/// Writes [`CLIENT_ONLY_JSON5`] to `dir`/`name` (making `dir`), for `--zenoh-config` or
/// [`ZenohOptions::zenoh_config`].
pub fn write_client_only_config(dir: &Path, name: &str) -> std::io::Result<PathBuf> {
    std::fs::create_dir_all(dir)?;
    let path = dir.join(name);
    std::fs::write(&path, CLIENT_ONLY_JSON5)?;
    Ok(path)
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
    /// This process's certificate (PEM), signed by the fleet's CA. With --tls-key and --tls-ca
    /// it selects the secure setup: mutual TLS only, robots and operators as clients of a
    /// router (which checks every message against its access control), no plain TCP.
    #[arg(long, value_name = "FILE", requires_all = ["tls_key", "tls_ca"])]
    pub tls_cert: Option<PathBuf>,
    /// The private key (PEM) of --tls-cert.
    #[arg(long, value_name = "FILE", requires_all = ["tls_cert", "tls_ca"])]
    pub tls_key: Option<PathBuf>,
    /// The fleet's CA certificate (PEM): peers whose certificates it did not sign are refused.
    #[arg(long, value_name = "FILE", requires_all = ["tls_cert", "tls_key"])]
    pub tls_ca: Option<PathBuf>,
    /// The largest message the session takes, bytes; `None` is [`MAX_PLAN_MESSAGE_BYTES`] for
    /// a router, [`MAX_MESSAGE_BYTES`] for others. Not a flag: an operator's session (it takes
    /// plans) and one that carries camera frames set their own.
    #[arg(skip)]
    pub max_message_bytes: Option<u64>,
}

/// Whether a session's configuration authenticates its peers.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Security {
    /// Mutual TLS and nothing else: the certificate this process presents.
    MutualTls {
        /// This process's certificate (the one it connects with).
        certificate: PathBuf,
    },
    /// Plain links or TLS without client certificates: anyone who reaches the session may
    /// speak as anyone. For development on one machine.
    Unsecured,
}

impl Security {
    /// Reads it off a finished configuration (flags or a config file): mutual TLS with a
    /// certificate to connect with, and TLS the only link protocol.
    pub fn of(config: &zenoh::Config) -> Security {
        let get = |key: &str| config.get_json(key).unwrap_or_default();
        let only_tls = get("transport/link/protocols").replace(' ', "") == "[\"tls\"]";
        let mtls = get("transport/link/tls/enable_mtls") == "true";
        let cert: Option<String> = serde_json::from_str(&get("transport/link/tls/connect_certificate")).ok().flatten();
        match (only_tls && mtls, cert) {
            (true, Some(c)) => Security::MutualTls { certificate: PathBuf::from(c) },
            _ => Security::Unsecured,
        }
    }

    /// The line a process prints at start in the unsecured setup (None when secured).
    pub fn warning(&self) -> Option<&'static str> {
        match self {
            Security::MutualTls { .. } => None,
            Security::Unsecured => Some(
                "warning: UNSECURED Zenoh (no mutual TLS): anyone who reaches this session can command the \
                 robots in any operator's name; for development only (see the README's Security section)",
            ),
        }
    }
}

/// The largest message a robot's session takes from the network, bytes (Zenoh's default is
/// 1 GiB). A robot is sent commands (a few KB; refused past legi_protocol's `MAX_REQUEST_BYTES`, 16 KiB), E-Stop
/// check-ins and queries: a peer cannot make it buffer more than this for one message.
pub const MAX_MESSAGE_BYTES: u64 = 4 * 1024 * 1024;

/// The largest message a router or an operator takes, bytes: they carry the robots' plans,
/// whose size grows with their length (the walk to a stand-off, the push and the walk back
/// at Table 1's far placement, 22.9 s: 4.4 MB as compact JSON). Sixteen times that; a robot
/// refuses to offer a plan whose message would not fit.
pub const MAX_PLAN_MESSAGE_BYTES: u64 = 64 * 1024 * 1024;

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
    /// The secure setup's flags are incomplete or contradict each other.
    #[error("secure setup: {0}")]
    Secure(String),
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
            ..Default::default()
        }
    }

    /// The same options in the secure setup, with this certificate, key and CA.
    pub fn with_tls(self, cert: PathBuf, key: PathBuf, ca: PathBuf) -> Self {
        Self { tls_cert: Some(cert), tls_key: Some(key), tls_ca: Some(ca), ..self }
    }

    fn tls_files(&self) -> Result<Option<(&PathBuf, &PathBuf, &PathBuf)>, OptionsError> {
        match (&self.tls_cert, &self.tls_key, &self.tls_ca) {
            (Some(c), Some(k), Some(a)) => Ok(Some((c, k, a))),
            (None, None, None) => Ok(None),
            _ => Err(OptionsError::Secure("--tls-cert, --tls-key and --tls-ca go together".into())),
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
        let max = self.max_message_bytes.unwrap_or(if role == Role::Router {
            MAX_PLAN_MESSAGE_BYTES
        } else {
            MAX_MESSAGE_BYTES
        });
        set(&mut config, "transport/link/rx/max_message_size", &max.to_string())?;
        if let Some((cert, key, ca)) = self.tls_files()? {
            self.secure(&mut config, role, cert, key, ca)?;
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

impl ZenohOptions {
    /// Mutual TLS only: a peer presents `cert` and accepts only peers `ca` signed. Robots and
    /// operators are clients (they listen nowhere, so no link bypasses the router's access
    /// control); a router listens where told.
    fn secure(
        &self,
        config: &mut zenoh::Config,
        role: Role,
        cert: &Path,
        key: &Path,
        ca: &Path,
    ) -> Result<(), OptionsError> {
        let plain = self.listen.iter().chain(&self.connect).find(|e| !e.starts_with("tls/"));
        if let Some(e) = plain {
            return Err(OptionsError::Secure(format!("{e} is not a TLS endpoint (tls/HOST:PORT)")));
        }
        match role {
            Role::Peer => {
                if !self.listen.is_empty() {
                    return Err(OptionsError::Secure(
                        "robots and operators connect to a router and listen nowhere: drop --listen".into(),
                    ));
                }
                if self.connect.is_empty() && self.zenoh_config.is_none() {
                    return Err(OptionsError::Secure("connect to a router: --connect tls/HOST:7447".into()));
                }
                set(config, "mode", "\"client\"")?;
                set(config, "listen/endpoints", "[]")?;
            }
            Role::Router => {
                set(config, "transport/link/tls/listen_certificate", &json_path(cert))?;
                set(config, "transport/link/tls/listen_private_key", &json_path(key))?;
            }
        }
        set(config, "scouting/multicast/enabled", "false")?;
        set(config, "transport/link/protocols", "[\"tls\"]")?;
        set(config, "transport/link/tls/enable_mtls", "true")?;
        set(config, "transport/link/tls/root_ca_certificate", &json_path(ca))?;
        set(config, "transport/link/tls/connect_certificate", &json_path(cert))?;
        set(config, "transport/link/tls/connect_private_key", &json_path(key))?;
        Ok(())
    }
}

fn json_path(p: &Path) -> String {
    serde_json::to_string(&p.to_string_lossy()).unwrap_or_else(|_| "\"\"".to_string())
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
    fn the_secure_setup_is_a_tls_client_listening_nowhere() {
        let tls = |o: ZenohOptions| o.with_tls("me.pem".into(), "me.key".into(), "ca.pem".into());
        let o = tls(ZenohOptions { connect: vec!["tls/127.0.0.1:7447".into()], ..Default::default() });
        let c = o.to_config(Role::Peer).unwrap();
        assert_eq!(c.get_json("mode").unwrap(), "\"client\"");
        assert_eq!(c.get_json("listen/endpoints").unwrap().replace(' ', ""), "[]");
        assert_eq!(c.get_json("transport/link/protocols").unwrap().replace(' ', ""), "[\"tls\"]");
        assert_eq!(c.get_json("transport/link/tls/enable_mtls").unwrap(), "true");
        assert_eq!(Security::of(&c), Security::MutualTls { certificate: "me.pem".into() });
        assert!(Security::of(&c).warning().is_none());
        let r = tls(ZenohOptions { listen: vec!["tls/0.0.0.0:7447".into()], ..Default::default() });
        let rc = r.to_config(Role::Router).unwrap();
        assert_eq!(rc.get_json("transport/link/tls/listen_certificate").unwrap(), "\"me.pem\"");
        assert_eq!(rc.get_json("mode").unwrap(), "\"router\"");

        // Every message size is bounded, secured or not.
        let plain = ZenohOptions::default().to_config(Role::Peer).unwrap();
        assert_eq!(plain.get_json("transport/link/rx/max_message_size").unwrap(), MAX_MESSAGE_BYTES.to_string());
        // A router carries plans: its own, larger bound.
        let routing = ZenohOptions::default().to_config(Role::Router).unwrap();
        assert_eq!(routing.get_json("transport/link/rx/max_message_size").unwrap(), MAX_PLAN_MESSAGE_BYTES.to_string());
        assert_eq!(Security::of(&plain), Security::Unsecured);
        assert!(Security::of(&plain).warning().unwrap().contains("UNSECURED"));

        for (bad, role, why) in [
            (tls(ZenohOptions::loopback(None, &[7447])), Role::Peer, "not a TLS endpoint"),
            (
                tls(ZenohOptions { listen: vec!["tls/127.0.0.1:1".into()], ..Default::default() }),
                Role::Peer,
                "listen nowhere",
            ),
            (tls(ZenohOptions::default()), Role::Peer, "connect to a router"),
            (ZenohOptions { tls_cert: Some("me.pem".into()), ..Default::default() }, Role::Peer, "go together"),
        ] {
            let e = bad.to_config(role).unwrap_err().to_string();
            assert!(e.contains(why), "{e}");
        }
    }

    #[test]
    fn a_missing_config_file_says_which() {
        let o = ZenohOptions { zenoh_config: Some("/nonexistent/z.json5".into()), ..Default::default() };
        let e = o.to_config(Role::Peer).unwrap_err().to_string();
        assert!(e.contains("/nonexistent/z.json5"), "{e}");
    }
}
