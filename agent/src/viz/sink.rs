//! Where the recording goes, and the thread that writes it.

use super::log::{FrameViz, Logger, Scene, VizMsg};
use std::path::PathBuf;
use std::str::FromStr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TryRecvError, TrySendError};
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
    Serve {
        /// TCP port the gRPC server listens on, on every interface.
        port: u16,
        /// How much the server keeps for viewers that attach later, as rerun parses it
        /// (e.g. "256MB").
        memory_limit: String,
    },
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
        (None, None) if !a.is_empty() && !a.chars().all(|c| c.is_ascii_digit()) => {
            (rerun::DEFAULT_SERVER_PORT, a.to_string())
        }
        _ => {
            return Err(format!(
                "bad serve sink {arg:?}: use serve, serve:PORT, serve:MEMORY_LIMIT or serve:PORT,MEMORY_LIMIT"
            ))
        }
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
            ("serve", None) => {
                Ok(SinkSpec::Serve { port: rerun::DEFAULT_SERVER_PORT, memory_limit: DEFAULT_SERVE_LIMIT.into() })
            }
            ("serve", Some(m)) => parse_serve(m),
            _ => Err(format!(
                "unknown rerun sink {s:?}: use save, save:PATH, connect:URL or serve[:PORT][,MEMORY_LIMIT]"
            )),
        }
    }
}

/// Messages the loop handed to [`Viz::send`] since the sinks opened.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct VizStats {
    /// Queued for the logging thread.
    pub sent: u64,
    /// Not queued: the queue was full, or the logging thread had ended.
    pub dropped: u64,
}

/// The handle the control loop holds. `send` never blocks.
pub struct Viz {
    tx: Option<SyncSender<VizMsg>>,
    /// Frame records the logging thread is done with, to be filled again.
    spare_frames: Option<Receiver<Box<FrameViz>>>,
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
        Self {
            tx: None,
            spare_frames: None,
            sent: Arc::default(),
            dropped: Arc::default(),
            worker: None,
            files: Vec::new(),
            frames: FrameOptions::default(),
        }
    }

    /// Opens every sink and starts the logging thread. `default_dir` is where `save` without a
    /// path writes.
    pub fn open(
        specs: &[SinkSpec],
        robot_id: &str,
        default_dir: &std::path::Path,
        default_name: &str,
        queue: usize,
        model: &legi_kinematics::RobotModel,
    ) -> anyhow::Result<Self> {
        if specs.is_empty() {
            return Ok(Self::off());
        }
        // Paths and directories are checked here so a bad one fails the command at once.
        let mut files = Vec::new();
        let mut specs = specs.to_vec();
        for spec in &mut specs {
            if let SinkSpec::Save(path) = spec {
                let p = path.clone().unwrap_or_else(|| default_dir.join(default_name));
                if let Some(dir) = p.parent().filter(|d| !d.as_os_str().is_empty()) {
                    std::fs::create_dir_all(dir)
                        .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", dir.display()))?;
                }
                files.push(p.clone());
                *path = Some(p);
            }
        }
        let (tx, rx) = sync_channel::<VizMsg>(queue.max(1));
        let (ready_tx, ready_rx) = sync_channel::<anyhow::Result<()>>(1);
        let (spare_tx, spare_rx) = sync_channel::<Box<FrameViz>>(SPARE_FRAMES);
        let robot = robot_id.to_string();
        let scene = Scene::new(model.clone());
        let worker = std::thread::Builder::new().name("rerun-log".into()).spawn(move || {
            // Before the stream exists: rerun's batcher and sink threads are started by it and
            // inherit this thread's priority, so none of the logging outbids the control loop
            // for a core.
            lower_thread_priority();
            let rec = match open_stream(&specs) {
                // `open` waits for this answer before it returns, so its receiver is there.
                Ok(rec) => match ready_tx.send(Ok(())) {
                    Ok(()) => rec,
                    Err(_) => return,
                },
                Err(e) => {
                    if ready_tx.send(Err(e)).is_err() {
                        eprintln!("warning: a rerun sink failed to open and nobody waited to hear it");
                    }
                    return;
                }
            };
            let mut logger = Logger::new(rec, robot, scene);
            // Polled, not woken per message: a send then never has a sleeping thread to wake,
            // so queueing costs the control loop no system call.
            'drain: loop {
                loop {
                    match rx.try_recv() {
                        Ok(msg) => {
                            if let Some(f) = logger.log(msg) {
                                // Handing a frame record back keeps the loop's buffers out of
                                // this thread's allocator. With enough spares already, or the
                                // loop gone, it is freed here: both are fine.
                                match spare_tx.try_send(f) {
                                    Ok(()) | Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {}
                                }
                            }
                        }
                        Err(TryRecvError::Empty) => break,
                        Err(TryRecvError::Disconnected) => break 'drain,
                    }
                }
                logger.flush_stale();
                std::thread::sleep(DRAIN_PERIOD);
            }
            // Flushing on the way out is what makes the file complete.
            logger.finish();
        })?;
        match ready_rx.recv() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                if worker.join().is_err() {
                    eprintln!("warning: the rerun logging thread panicked");
                }
                return Err(e);
            }
            Err(_) => anyhow::bail!("the rerun logging thread ended before opening its sinks"),
        }
        Ok(Self {
            tx: Some(tx),
            spare_frames: Some(spare_rx),
            sent: Arc::default(),
            dropped: Arc::default(),
            worker: Some(worker),
            files,
            frames: FrameOptions::default(),
        })
    }

    /// Whether there is a sink to log to (false after [`Viz::off`] and [`Viz::close`]), so a
    /// caller can skip making messages nobody logs.
    pub fn is_on(&self) -> bool {
        self.tx.is_some()
    }

    /// Queues `msg` for the logging thread without waiting: a full queue drops it and counts
    /// it. Without a sink nothing is queued or counted.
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

    /// An empty frame record to fill, recycled from an earlier frame when there is one.
    pub fn frame_buffer(&self) -> Box<FrameViz> {
        self.spare_frames.as_ref().and_then(|r| r.try_recv().ok()).unwrap_or_default()
    }

    /// Messages queued and dropped so far.
    pub fn stats(&self) -> VizStats {
        VizStats { sent: self.sent.load(Ordering::Relaxed), dropped: self.dropped.load(Ordering::Relaxed) }
    }

    /// Drains the queue, flushes every sink and stops the thread.
    pub fn close(&mut self) -> VizStats {
        self.tx = None;
        if let Some(w) = self.worker.take() {
            if w.join().is_err() {
                eprintln!("warning: the rerun logging thread panicked; the recording may be incomplete");
            }
        }
        self.stats()
    }
}

impl Drop for Viz {
    fn drop(&mut self) {
        self.close();
    }
}

/// The recording stream with every sink attached; `Save` paths are resolved by the caller.
fn open_stream(specs: &[SinkSpec]) -> anyhow::Result<rerun::RecordingStream> {
    let rec = rerun::RecordingStreamBuilder::new("legi").buffered()?;
    let mut sinks: Vec<Box<dyn rerun::sink::LogSink>> = Vec::new();
    for spec in specs {
        match spec {
            SinkSpec::Save(path) => {
                let path = path.clone().ok_or_else(|| anyhow::anyhow!("save sink without a path"))?;
                sinks.push(Box::new(rerun::sink::FileSink::new(&path)?));
            }
            SinkSpec::Connect(url) => {
                sinks.push(Box::new(rerun::sink::GrpcSink::new(url.parse::<rerun::external::re_uri::ProxyUri>()?)));
            }
            SinkSpec::Serve { port, memory_limit } => {
                let limit = rerun::MemoryLimit::parse(memory_limit)
                    .map_err(|e| anyhow::anyhow!("bad memory limit {memory_limit:?}: {e}"))?;
                let options = rerun::ServerOptions { memory_limit: limit, ..Default::default() };
                // rerun binds on a thread of its own and only logs a failure there: try the
                // port first, so a port in use fails the command instead of serving nothing.
                std::net::TcpListener::bind(("0.0.0.0", *port))
                    .map_err(|e| anyhow::anyhow!("cannot serve rerun on port {port}: {e}"))?;
                // All interfaces: a viewer on another machine is the point of serving.
                let server = rerun::grpc_server::GrpcServerSink::new("0.0.0.0", *port, options)?;
                sinks.push(Box::new(server));
            }
        }
    }
    rec.set_sinks(sinks);
    Ok(rec)
}

/// How often the logging thread takes what the loop queued: a tenth of a 10 Hz frame period,
/// one control tick at 100 Hz (ticks then wait for their batch, see `Logger`).
const DRAIN_PERIOD: std::time::Duration = std::time::Duration::from_millis(10);

/// Frame records kept for reuse (a few: frames come at 10 Hz and are logged within a drain).
const SPARE_FRAMES: usize = 4;

/// Nice value of the logging threads. The loop runs at the default 0; at 19 the scheduler gives
/// a thread ~1.5 % of a core it contends for, so logging runs on what the loop leaves idle and,
/// when it falls behind, its bounded queue drops (and counts) instead of the loop slowing down.
pub const LOG_THREAD_NICE: i32 = 19;

/// `LOG_THREAD_NICE`, or `LEGI_RERUN_NICE` when set (e.g. 0, to measure what the priority buys).
pub fn log_thread_nice() -> i32 {
    std::env::var("LEGI_RERUN_NICE").ok().and_then(|v| v.trim().parse().ok()).unwrap_or(LOG_THREAD_NICE)
}

/// Lowers the calling thread's scheduling priority (Linux keeps the nice value per thread and
/// new threads inherit it). Failure is harmless and only reported.
fn lower_thread_priority() {
    #[cfg(target_os = "linux")]
    {
        let nice = log_thread_nice();
        // PRIO_PROCESS with a thread id sets that one thread's nice value on Linux.
        if let Err(e) = rustix::process::setpriority_process(Some(rustix::thread::gettid()), nice) {
            eprintln!("warning: could not lower the rerun logging thread's priority: {e}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sink_specs_parse() {
        assert_eq!("save".parse(), Ok(SinkSpec::Save(None)));
        assert_eq!("save:/tmp/a.rrd".parse(), Ok(SinkSpec::Save(Some(PathBuf::from("/tmp/a.rrd")))));
        assert_eq!(
            "connect=rerun+http://h:9876/proxy".parse(),
            Ok(SinkSpec::Connect("rerun+http://h:9876/proxy".into()))
        );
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

#[cfg(test)]
mod open_tests {
    use super::*;

    #[test]
    fn a_sink_that_cannot_open_fails_the_open_and_stops_the_thread() {
        let model = legi_kinematics::RobotModel::bullet();
        // The serve sink is opened on the logging thread; its error must still reach the caller.
        let taken = std::net::TcpListener::bind("0.0.0.0:0").expect("bind");
        let port = taken.local_addr().expect("addr").port();
        let spec = SinkSpec::Serve { port, memory_limit: "16MB".into() };
        let dir = std::env::temp_dir();
        match Viz::open(&[spec], "r1", &dir, "x.rrd", 4, &model) {
            Ok(_) => panic!("serving on a port in use must fail"),
            Err(e) => assert!(e.to_string().contains(&format!("cannot serve rerun on port {port}")), "{e}"),
        }
        // A file where a directory should be: caught before any thread starts.
        let file = dir.join(format!("legi-viz-not-a-dir-{}", std::process::id()));
        std::fs::write(&file, b"x").expect("write");
        let bad = SinkSpec::Save(Some(file.join("run.rrd")));
        let err = Viz::open(&[bad], "r1", &dir, "x.rrd", 4, &model).err().map(|e| e.to_string()).unwrap_or_default();
        let _ = std::fs::remove_file(&file);
        assert!(err.contains("cannot create"), "{err}");
    }
}
