//! Where the recording goes, and the thread that writes it.

use super::log::{log_msg, VizMsg};
use std::path::PathBuf;
use std::str::FromStr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;

/// One `--rerun` destination.
#[derive(Debug, Clone, PartialEq)]
pub enum SinkSpec {
    /// Write a `.rrd` file: `save` (a timestamped name in recordings/) or `save:PATH`.
    Save(Option<PathBuf>),
    /// Stream to a viewer: `connect:URL` (e.g. rerun+http://HOST:9876/proxy).
    Connect(String),
    /// Let viewers attach to the agent: `serve`, `serve:PORT`, `serve:MEMORY_LIMIT` (e.g.
    /// 256MB) or `serve:PORT,MEMORY_LIMIT`. Default port 9876, limit 256MB: the server keeps at
    /// most that much for late viewers and drops the oldest beyond it.
    Serve { port: u16, memory_limit: String },
}

const DEFAULT_SERVE_LIMIT: &str = "256MB";

fn parse_serve(arg: &str) -> Result<SinkSpec, String> {
    let (a, b) = match arg.split_once(',') {
        Some((a, b)) => (a, Some(b)),
        None => (arg, None),
    };
    let port_of = |x: &str| x.parse::<u16>().ok().filter(|p| *p > 0);
    let (port, limit) = match (port_of(a), b) {
        (Some(p), Some(l)) if !l.is_empty() => (p, l.to_string()),
        (Some(p), None) => (p, DEFAULT_SERVE_LIMIT.to_string()),
        (None, None) if !a.is_empty() && !a.chars().all(|c| c.is_ascii_digit()) => (rerun::DEFAULT_SERVER_PORT, a.to_string()),
        _ => return Err(format!("bad serve sink {arg:?}: use serve, serve:PORT, serve:MEMORY_LIMIT or serve:PORT,MEMORY_LIMIT")),
    };
    rerun::MemoryLimit::parse(&limit).map_err(|e| format!("bad memory limit {limit:?}: {e}"))?;
    Ok(SinkSpec::Serve { port, memory_limit: limit })
}

impl FromStr for SinkSpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (kind, arg) = match s.split_once([':', '=']) {
            Some((k, a)) => (k, Some(a)),
            None => (s, None),
        };
        match (kind, arg) {
            ("save", None) => Ok(SinkSpec::Save(None)),
            ("save", Some(p)) if !p.is_empty() => Ok(SinkSpec::Save(Some(PathBuf::from(p)))),
            ("connect", Some(u)) if !u.is_empty() => Ok(SinkSpec::Connect(u.to_string())),
            ("connect", _) => Ok(SinkSpec::Connect("rerun+http://127.0.0.1:9876/proxy".to_string())),
            ("serve", None) => Ok(SinkSpec::Serve { port: rerun::DEFAULT_SERVER_PORT, memory_limit: DEFAULT_SERVE_LIMIT.into() }),
            ("serve", Some(m)) => parse_serve(m),
            _ => Err(format!(
                "unknown rerun sink {s:?}: use save, save:PATH, connect:URL or serve[:PORT][,MEMORY_LIMIT]"
            )),
        }
    }
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct VizStats {
    pub sent: u64,
    pub dropped: u64,
}

/// The handle the control loop holds. `send` never blocks.
pub struct Viz {
    tx: Option<SyncSender<VizMsg>>,
    sent: Arc<AtomicU64>,
    dropped: Arc<AtomicU64>,
    worker: Option<JoinHandle<()>>,
    /// Files written, for the caller to report.
    pub files: Vec<PathBuf>,
    /// What each camera frame's log holds.
    pub frames: FrameOptions,
}

/// What each camera frame's log holds beyond the perception results.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameOptions {
    /// Log every n-th point of the raw cloud (the full 640x480 cloud is 300k points a frame).
    pub raw_every: usize,
    /// Log the depth image too (16-bit mm, as the D435 streams it).
    pub depth_image: bool,
}

impl Default for FrameOptions {
    fn default() -> Self {
        Self { raw_every: 16, depth_image: false }
    }
}

impl Viz {
    /// No sink: every `send` is a no-op.
    pub fn off() -> Self {
        Self { tx: None, sent: Arc::default(), dropped: Arc::default(), worker: None, files: Vec::new(), frames: FrameOptions::default() }
    }

    /// Opens every sink and starts the logging thread. `default_dir` is where `save` without a
    /// path writes.
    pub fn open(
        specs: &[SinkSpec],
        robot_id: &str,
        default_dir: &std::path::Path,
        default_name: &str,
        queue: usize,
    ) -> anyhow::Result<Self> {
        if specs.is_empty() {
            return Ok(Self::off());
        }
        let rec = rerun::RecordingStreamBuilder::new("legi").buffered()?;
        let mut sinks: Vec<Box<dyn rerun::sink::LogSink>> = Vec::new();
        let mut files = Vec::new();
        for spec in specs {
            match spec {
                SinkSpec::Save(path) => {
                    let path = match path {
                        Some(p) => p.clone(),
                        None => default_dir.join(default_name),
                    };
                    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                        std::fs::create_dir_all(dir)
                            .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", dir.display()))?;
                    }
                    sinks.push(Box::new(rerun::sink::FileSink::new(&path)?));
                    files.push(path);
                }
                SinkSpec::Connect(url) => {
                    sinks.push(Box::new(rerun::sink::GrpcSink::new(url.parse::<rerun::external::re_uri::ProxyUri>()?)));
                }
                SinkSpec::Serve { port, memory_limit } => {
                    let limit = rerun::MemoryLimit::parse(memory_limit)
                        .map_err(|e| anyhow::anyhow!("bad memory limit {memory_limit:?}: {e}"))?;
                    let options = rerun::ServerOptions { memory_limit: limit, ..Default::default() };
                    // All interfaces: a viewer on another machine is the point of serving.
                    let server = rerun::grpc_server::GrpcServerSink::new("0.0.0.0", *port, options)?;
                    sinks.push(Box::new(server));
                }
            }
        }
        rec.set_sinks(sinks);
        super::log::send_blueprint(&rec, robot_id);
        let (tx, rx) = sync_channel::<VizMsg>(queue.max(1));
        let robot = robot_id.to_string();
        let worker = std::thread::Builder::new().name("rerun-log".into()).spawn(move || {
            while let Ok(msg) = rx.recv() {
                log_msg(&rec, &robot, &msg);
            }
            // Flushing on the way out is what makes the file complete.
            // A gRPC sink whose viewer went away would block forever; a file is flushed well
            // within the bound.
            if let Err(e) = rec.flush_with_timeout(std::time::Duration::from_secs(10)) {
                eprintln!("warning: rerun flush failed: {e}");
            }
        })?;
        Ok(Self { tx: Some(tx), sent: Arc::default(), dropped: Arc::default(), worker: Some(worker), files, frames: FrameOptions::default() })
    }

    pub fn is_on(&self) -> bool {
        self.tx.is_some()
    }

    pub fn send(&self, msg: VizMsg) {
        let Some(tx) = &self.tx else { return };
        match tx.try_send(msg) {
            Ok(()) => {
                self.sent.fetch_add(1, Ordering::Relaxed);
            }
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    pub fn stats(&self) -> VizStats {
        VizStats { sent: self.sent.load(Ordering::Relaxed), dropped: self.dropped.load(Ordering::Relaxed) }
    }

    /// Drains the queue, flushes every sink and stops the thread.
    pub fn close(&mut self) -> VizStats {
        self.tx = None;
        if let Some(w) = self.worker.take() {
            let _ = w.join();
        }
        self.stats()
    }
}

impl Drop for Viz {
    fn drop(&mut self) {
        self.close();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sink_specs_parse() {
        assert_eq!("save".parse(), Ok(SinkSpec::Save(None)));
        assert_eq!("save:/tmp/a.rrd".parse(), Ok(SinkSpec::Save(Some(PathBuf::from("/tmp/a.rrd")))));
        assert_eq!("connect=rerun+http://h:9876/proxy".parse(), Ok(SinkSpec::Connect("rerun+http://h:9876/proxy".into())));
        assert_eq!("serve".parse(), Ok(SinkSpec::Serve { port: 9876, memory_limit: "256MB".into() }));
        assert_eq!("serve:9900".parse(), Ok(SinkSpec::Serve { port: 9900, memory_limit: "256MB".into() }));
        assert_eq!("serve:1GB".parse(), Ok(SinkSpec::Serve { port: 9876, memory_limit: "1GB".into() }));
        assert_eq!("serve:9900,64MB".parse(), Ok(SinkSpec::Serve { port: 9900, memory_limit: "64MB".into() }));
        for bad in ["serve:0", "serve:99999", "serve:9900,", "serve:lots", "serve:"] {
            assert!(bad.parse::<SinkSpec>().is_err(), "{bad}");
        }
        assert!("tv".parse::<SinkSpec>().is_err());
        assert!("save:".parse::<SinkSpec>().is_err());
    }
}
