//! `legi-bench viz [--json]`: what Rerun logging costs the robot. The control loop every run uses
//! (supervised, Object 2 on carpet, seeded) with logging off, saving to a file, serving to
//! viewers (no viewer attached), and, with --connect URL, streaming to a viewer. Reports the
//! median control-tick time of the approved push and the return to stance (the loop's step:
//! sim step, overload monitor, telemetry and the tick's log record; paced at the 100 Hz control
//! rate as the agent runs them, or back to back with --unpaced) and the perception frame time
//! (the loop's step while a plan waits, perceiving every tick: camera, detection, the frame's
//! log and the sim step; the highest perception rate) per mode, medians over repeats run
//! interleaved, and each mode's cost against off (paired within each repeat). Both as wall time
//! and as the loop thread's CPU time, and the part of each spent building and queueing the log
//! record (the hand-off). Build with --release.

use crate::stats::Sorted;
use legi_agent::clock::ThreadCpuClock;
use legi_agent::config::AgentConfig;
use legi_agent::control::{ChannelOutbox, ControlLoop, Inbound, LoopObserver, LoopParts};
use legi_agent::viz::{RerunObserver, SinkSpec, Viz};
use legi_core::{Clock, DepthFrame, ManualClock, RobotIo};
use legi_fleet_tests::try_free_port;
use legi_kinematics::RobotModel;
use legi_legipulation::motion::TickRecord;
use legi_legipulation::{Behaviour, Plan};
use legi_perception::{Detector, FrameReport, PerceptionConfig};
use legi_protocol::{Command, CommandRequest, Event, Mode, MotionPhase};
use legi_sim::{Scenario, SimRobot};
use serde::Serialize;
use std::process::ExitCode;
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::Instant;

#[derive(clap::Args)]
pub struct Args {
    #[arg(long, default_value_t = 5)]
    repeats: usize,
    /// Perception frames per repeat.
    #[arg(long, default_value_t = 20)]
    frames: usize,
    /// Also stream to this viewer (e.g. rerun+http://127.0.0.1:9876/proxy, from `rerun`).
    #[arg(long)]
    connect: Option<String>,
    /// Run the control ticks back to back instead of at the 100 Hz control rate (the
    /// logging thread then competes with the loop for every cycle).
    #[arg(long)]
    unpaced: bool,
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Clone, Serialize)]
pub struct ModeResult {
    pub mode: String,
    /// Wall time of a tick's work (sim step, log record, queueing; not the wait for the next tick).
    pub tick_ms_median: f64,
    pub tick_ms_p99: f64,
    /// The loop thread's CPU time for the same work: what the tick cost the loop itself,
    /// without the time other threads held its core.
    pub tick_cpu_ms_median: f64,
    /// Of the tick, building the log record and queueing it (wall).
    pub tick_handoff_ms_median: f64,
    pub frame_ms_median: f64,
    pub frame_cpu_ms_median: f64,
    pub frame_handoff_ms_median: f64,
    pub perception_rate_hz: f64,
    /// Against logging off, %: the median over repeats of (mode / off - 1) within each repeat.
    pub tick_cost_pct: f64,
    pub tick_cpu_cost_pct: f64,
    /// The 25th and 75th percentiles of the per-repeat tick cost, %: how much the machine moved it.
    pub tick_cost_pct_iqr: [f64; 2],
    pub perception_cost_pct: f64,
    pub perception_cost_pct_iqr: [f64; 2],
    pub frame_cpu_cost_pct: f64,
    /// CPU time of every thread but the loop's over one repeat, less the same with logging off:
    /// what the logging threads (and rerun's) cost the machine, ms.
    pub logging_cpu_ms_per_repeat: f64,
    pub messages_sent: u64,
    pub messages_dropped: u64,
}

#[derive(Debug, Clone, Serialize)]
pub struct VizBench {
    pub optimised: bool,
    /// Control ticks at the 100 Hz control rate (true) or back to back.
    pub paced: bool,
    pub repeats: usize,
    pub ticks_per_repeat: usize,
    pub frames_per_repeat: usize,
    pub modes: Vec<ModeResult>,
}

struct Run {
    ticks_ms: Vec<f64>,
    frames_ms: Vec<f64>,
    /// The part of each tick and frame spent building the log record and queueing it.
    tick_handoff_ms: Vec<f64>,
    frame_handoff_ms: Vec<f64>,
    /// The loop thread's CPU time per tick and per frame.
    ticks_cpu_ms: Vec<f64>,
    frames_cpu_ms: Vec<f64>,
    other_threads_cpu_ms: f64,
    sent: u64,
    dropped: u64,
}

/// CPU time of the whole process (all threads), s.
fn process_cpu_s() -> f64 {
    let ts = rustix::time::clock_gettime(rustix::time::ClockId::ProcessCPUTime);
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// The nearest-rank quantile ([`crate::stats`]), NaN for no values.
fn quantile(v: &[f64], q: f64) -> f64 {
    Sorted::new(v.to_vec()).quantile(q).unwrap_or(f64::NAN)
}

fn median(v: &[f64]) -> f64 {
    quantile(v, 0.5)
}

/// The hand-off to Rerun, timed: what building and queueing each frame's and tick's log
/// record cost the loop's thread.
struct TimedHandoff {
    inner: RerunObserver,
    frame_ms: Arc<Mutex<Vec<f64>>>,
    tick_ms: Arc<Mutex<Vec<f64>>>,
}

impl LoopObserver<SimRobot> for TimedHandoff {
    fn frame(&mut self, robot: &SimRobot, depth: &DepthFrame, detector: &Detector, report: &FrameReport) {
        let t = Instant::now();
        self.inner.frame(robot, depth, detector, report);
        if let Ok(mut v) = self.frame_ms.lock() {
            v.push(t.elapsed().as_secs_f64() * 1e3);
        }
    }

    fn plan(&mut self, robot: &SimRobot, plan: &Plan, plan_id: &str) {
        self.inner.plan(robot, plan, plan_id);
    }

    fn tick(&mut self, robot: &SimRobot, phase: MotionPhase, tick: &TickRecord) {
        let t = Instant::now();
        self.inner.tick(robot, phase, tick);
        if let Ok(mut v) = self.tick_ms.lock() {
            v.push(t.elapsed().as_secs_f64() * 1e3);
        }
    }

    fn event(&mut self, event: &Event) {
        LoopObserver::<SimRobot>::event(&mut self.inner, event);
    }
}

/// One repeat: the control loop (supervised, perceiving every tick) takes `frames` perception
/// frames while its plan waits, then the plan is approved and the push and the return to stance
/// run, each control tick timed.
fn one_run(model: &RobotModel, sinks: &[SinkSpec], frames: usize, paced: bool) -> anyhow::Result<Run> {
    let dir = std::env::temp_dir().join(format!("legi-bench-viz-{}", std::process::id()));
    let (process0, thread0) = (process_cpu_s(), ThreadCpuClock.now());
    let viz = Arc::new(Mutex::new(Viz::open(sinks, "robot1", &dir, "bench.rrd", 4096, model)?));
    // The default box moved to where the front-left leg reaches it without body posing, so that
    // a push runs and its ticks are logged (at the Table 1 placement the plan is refused).
    let mut scenario = Scenario::builtin(Scenario::DEFAULT)?;
    if let Some(o) = scenario.objects.first_mut() {
        o.centre_m = [0.42, 0.05];
    }
    let mut robot = SimRobot::new(model.clone(), scenario, 1)?;
    for _ in 0..50 {
        robot.wait_tick()?;
    }
    let (frame_handoff, tick_handoff) = (Arc::new(Mutex::new(Vec::new())), Arc::new(Mutex::new(Vec::new())));
    let mut observers: Vec<Box<dyn LoopObserver<SimRobot>>> = Vec::new();
    if !sinks.is_empty() {
        observers.push(Box::new(TimedHandoff {
            inner: RerunObserver::new(Arc::clone(&viz), model),
            frame_ms: Arc::clone(&frame_handoff),
            tick_ms: Arc::clone(&tick_handoff),
        }));
    }
    let mut config = AgentConfig { robot_id: "robot1".into(), mode: Mode::Supervised, ..AgentConfig::default() };
    config.robot.realtime = false;
    // A frame every control tick while the plan waits: frames back to back.
    config.perception.rate_hz = 1.0 / robot.control_period();
    config.supervisor.lease_ttl_s = 3600.0;
    let (inbox_tx, inbox) = mpsc::channel();
    let (outbox_tx, outbox) = mpsc::channel();
    let mut lp = ControlLoop::new(LoopParts {
        robot,
        robot_name: "sim:bench".into(),
        model,
        detector: Detector::new(PerceptionConfig::default())?,
        behaviour: Behaviour::builtin(Behaviour::DEFAULT)?,
        alternative: None,
        config,
        clock: Box::new(ManualClock::default()),
        wall_ns: Box::new(|| 0),
        outbox: Box::new(ChannelOutbox::new(outbox_tx)),
        inbox,
        observers,
    })?;
    let cpu = ThreadCpuClock;
    let (mut frames_ms, mut frames_cpu_ms) = (Vec::new(), Vec::new());
    for _ in 0..frames {
        let (t, c) = (Instant::now(), cpu.now());
        lp.step()?;
        frames_ms.push(t.elapsed().as_secs_f64() * 1e3);
        frames_cpu_ms.push((cpu.now() - c) * 1e3);
        while outbox.try_recv().is_ok() {}
    }
    let plan_id = lp
        .supervisor()
        .pending_plan()
        .map(str::to_owned)
        .ok_or_else(|| anyhow::anyhow!("no plan waiting after {frames} frames"))?;
    let send = |command: Command| {
        let (tx, _reply) = mpsc::channel();
        inbox_tx
            .send(Inbound::command(CommandRequest::new("robot1", "bench", command), tx))
            .map_err(|_| anyhow::anyhow!("the loop's inbox is closed"))
    };
    send(Command::LeaseTake { force: false })?;
    lp.step()?;
    let lease_epoch = lp.supervisor().lease().map_or(0, |l| l.epoch);
    let plan_hash = lp.plan_hash(&plan_id).unwrap_or_default().to_string();
    send(Command::Approve { plan_id, plan_hash, lease_epoch })?;
    let (mut ticks_ms, mut ticks_cpu_ms) = (Vec::new(), Vec::new());
    let period = std::time::Duration::from_secs_f64(lp.robot().control_period());
    let mut next = Instant::now() + period;
    let ended = lp.last_attempt().1;
    while lp.last_attempt().1 == ended {
        let (t, c) = (Instant::now(), cpu.now());
        lp.step()?;
        // The tick's work: the loop's step and the hand-off to the logger (not the wait).
        ticks_ms.push(t.elapsed().as_secs_f64() * 1e3);
        ticks_cpu_ms.push((cpu.now() - c) * 1e3);
        while outbox.try_recv().is_ok() {}
        if paced {
            if let Some(wait) = next.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
            next += period;
        }
    }
    drop(lp);
    let stats = viz.lock().map(|mut v| v.close()).map_err(|_| anyhow::anyhow!("the logger panicked"))?;
    // Everything but this thread, from opening the sinks to the last flush: the logging's own
    // CPU demand on the machine, whatever the load.
    let other_threads_cpu_ms = ((process_cpu_s() - process0) - (ThreadCpuClock.now() - thread0)) * 1e3;
    if dir.exists() {
        std::fs::remove_dir_all(&dir)?;
    }
    let take = |v: &Arc<Mutex<Vec<f64>>>| v.lock().map(|v| v.clone()).unwrap_or_default();
    Ok(Run {
        ticks_ms,
        frames_ms,
        tick_handoff_ms: take(&tick_handoff),
        frame_handoff_ms: take(&frame_handoff),
        ticks_cpu_ms,
        frames_cpu_ms,
        other_threads_cpu_ms,
        sent: stats.sent,
        dropped: stats.dropped,
    })
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(args.repeats > 0 && args.frames > 0, "--repeats and --frames must be at least 1");
    let model = RobotModel::bullet();
    let port = try_free_port()?;
    let save = std::env::temp_dir().join(format!("legi-bench-viz-{}.rrd", std::process::id()));
    let mut modes: Vec<(String, Vec<SinkSpec>)> = vec![
        ("off".into(), vec![]),
        ("save".into(), vec![SinkSpec::Save(Some(save.clone()))]),
        ("serve".into(), vec![SinkSpec::Serve { port, memory_limit: "256MB".into() }]),
    ];
    if let Some(url) = &args.connect {
        modes.push(("connect".into(), vec![SinkSpec::Connect(url.clone())]));
    }
    // Interleaved, so a change in the machine's load hits every mode alike. One median per
    // repeat for each figure, then the median over repeats.
    #[derive(Clone, Default)]
    struct Acc {
        tick: Vec<f64>,
        tick_p99: Vec<f64>,
        tick_cpu: Vec<f64>,
        tick_handoff: Vec<f64>,
        frame: Vec<f64>,
        frame_cpu: Vec<f64>,
        frame_handoff: Vec<f64>,
        other_cpu: Vec<f64>,
        sent: u64,
        dropped: u64,
    }
    let mut per_mode: Vec<Acc> = vec![Acc::default(); modes.len()];
    let mut ticks = 0;
    for _ in 0..args.repeats {
        for (i, (_, sinks)) in modes.iter().enumerate() {
            let r = one_run(&model, sinks, args.frames, !args.unpaced)?;
            ticks = r.ticks_ms.len();
            let e = &mut per_mode[i];
            e.tick.push(median(&r.ticks_ms));
            e.tick_p99.push(quantile(&r.ticks_ms, 0.99));
            e.tick_cpu.push(median(&r.ticks_cpu_ms));
            e.tick_handoff.push(median(&r.tick_handoff_ms));
            e.frame.push(median(&r.frames_ms));
            e.frame_cpu.push(median(&r.frames_cpu_ms));
            e.frame_handoff.push(median(&r.frame_handoff_ms));
            e.other_cpu.push(r.other_threads_cpu_ms);
            e.sent += r.sent;
            e.dropped += r.dropped;
        }
    }
    let _ = std::fs::remove_file(&save);
    // Cost: within each repeat, the mode against the off run next to it; the median of those
    // paired ratios, so load that changes between repeats cancels.
    let costs =
        |x: &[f64], base: &[f64]| -> Vec<f64> { x.iter().zip(base).map(|(a, b)| 100.0 * (a / b - 1.0)).collect() };
    let paired = |x: &[f64], base: &[f64]| median(&costs(x, base));
    let iqr = |x: &[f64], base: &[f64]| {
        let c = costs(x, base);
        [quantile(&c, 0.25), quantile(&c, 0.75)]
    };
    let off = per_mode[0].clone();
    let mut results: Vec<ModeResult> = Vec::new();
    for ((name, _), a) in modes.iter().zip(&per_mode) {
        let frame = median(&a.frame);
        results.push(ModeResult {
            mode: name.clone(),
            tick_ms_median: median(&a.tick),
            tick_ms_p99: median(&a.tick_p99),
            tick_cpu_ms_median: median(&a.tick_cpu),
            tick_handoff_ms_median: median(&a.tick_handoff),
            frame_ms_median: frame,
            frame_cpu_ms_median: median(&a.frame_cpu),
            frame_handoff_ms_median: median(&a.frame_handoff),
            perception_rate_hz: 1e3 / frame,
            tick_cost_pct: paired(&a.tick, &off.tick),
            tick_cpu_cost_pct: paired(&a.tick_cpu, &off.tick_cpu),
            tick_cost_pct_iqr: iqr(&a.tick, &off.tick),
            perception_cost_pct_iqr: iqr(&a.frame, &off.frame),
            perception_cost_pct: paired(&a.frame, &off.frame),
            frame_cpu_cost_pct: paired(&a.frame_cpu, &off.frame_cpu),
            logging_cpu_ms_per_repeat: median(&a.other_cpu) - median(&off.other_cpu),
            messages_sent: a.sent,
            messages_dropped: a.dropped,
        });
    }
    let out = VizBench {
        optimised: !cfg!(debug_assertions),
        paced: !args.unpaced,
        repeats: args.repeats,
        ticks_per_repeat: ticks,
        frames_per_repeat: args.frames,
        modes: results,
    };
    if args.json {
        crate::print_json(&out)?;
    } else {
        println!(
            "{:<8} {:>9} {:>8} {:>9} {:>8} {:>9} {:>8} {:>9} {:>8} {:>8} {:>8}",
            "mode",
            "tick ms",
            "tick %",
            "tick cpu",
            "cpu %",
            "handoff",
            "frame ms",
            "frame %",
            "frm cpu",
            "cpu %",
            "dropped"
        );
        for r in &out.modes {
            println!(
                "{:<8} {:>9.3} {:>+8.1} {:>9.3} {:>+8.1} {:>9.4} {:>8.2} {:>+9.1} {:>8.2} {:>+8.1} {:>8}",
                r.mode,
                r.tick_ms_median,
                r.tick_cost_pct,
                r.tick_cpu_ms_median,
                r.tick_cpu_cost_pct,
                r.tick_handoff_ms_median,
                r.frame_ms_median,
                r.perception_cost_pct,
                r.frame_cpu_ms_median,
                r.frame_cpu_cost_pct,
                r.messages_dropped
            );
        }
        if !out.optimised {
            println!("[debug build: use --release]");
        }
    }
    Ok(ExitCode::SUCCESS)
}
