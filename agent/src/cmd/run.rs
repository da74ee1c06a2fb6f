//! `agent run`: the long-running on-robot agent. Sense -> detect -> plan -> (approve) ->
//! execute with overload monitoring -> stance, on the simulated robot or on OpenSHC over ROS 2
//! (`--robot ros`), commanded and watched over Zenoh under `legi/<robot-id>/...`.

use crate::clock::WallClock;
use crate::config::AgentConfig;
use crate::control::{ControlLoop, LoopObserver, LoopParts};
use crate::link::Link;
use crate::viz::{RerunObserver, RobotView};
use legi_core::RobotIo;
use legi_kinematics::RobotModel;
use legi_legipulation::Behaviour;
use legi_link::{Role, Security, ZenohOptions};
use legi_perception::{Detector, PerceptionConfig};
use legi_protocol::Mode;
use legi_ros2::config::RosConfig;
use legi_ros2::robot::RosRobot;
use legi_sim::{Scenario, SimRobot};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use zenoh::Wait;

/// `agent run`'s arguments.
#[derive(clap::Args)]
pub struct Args {
    /// This robot's id: one key segment (letters, digits, '-', '_'). Overrides the config's.
    #[arg(long)]
    robot_id: Option<String>,
    /// autonomous or supervised. Overrides the config's mode (default supervised).
    #[arg(long)]
    mode: Option<Mode>,
    /// The agent's TOML config (agent/config/agent.toml lists every default).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Simulated scenario (built-in name or TOML file). Overrides the config's.
    #[arg(long)]
    scenario: Option<String>,
    /// Seed of the simulated camera noise. Overrides the config's.
    #[arg(long)]
    seed: Option<u64>,
    /// Behaviour (built-in name or TOML file). Overrides the config's.
    #[arg(long)]
    behaviour: Option<String>,
    /// Keep every n-th camera row and column (1 = 640x480). Overrides the config's.
    #[arg(long)]
    camera_decimation: Option<u32>,
    /// Perception frames per second. Overrides the config's.
    #[arg(long)]
    perception_hz: Option<f64>,
    /// Run the simulation as fast as it goes instead of at wall-clock pace.
    #[arg(long)]
    no_realtime: bool,
    /// Stop (as on Ctrl-C) after this many seconds of robot time.
    #[arg(long)]
    duration: Option<f64>,
    /// Rerun sinks, repeatable: save, save:PATH, connect:URL, serve[:PORT][,LIMIT]. Off by
    /// default. Entities go under the robot id, so one viewer shows a fleet.
    #[arg(long = "rerun", value_name = "SINK")]
    rerun: Vec<crate::viz::SinkSpec>,
    /// Also log each frame's depth image.
    #[arg(long)]
    rerun_depth: bool,
    /// Log every n-th point of the raw cloud (1 = all of it).
    #[arg(long, default_value_t = 16, value_parser = clap::value_parser!(u64).range(1..=1024))]
    rerun_raw_every: u64,
    /// The robot: sim (the simulator in the config's scenario) or ros (OpenSHC and a D435 over
    /// ROS 2 on Zenoh, see --ros-config).
    #[arg(long, value_enum, default_value_t = RobotKind::Sim)]
    robot: RobotKind,
    /// The ROS 2 side of --robot ros: domain, distro, key style, the rmw_zenoh router, topic
    /// names, joint signs and offsets (agent/config/ros.toml lists every default).
    #[arg(long, value_name = "FILE")]
    ros_config: Option<PathBuf>,
    /// Replay a ROS 2 bag's PointCloud2 messages as the robot's camera, one per look (the camera's
    /// pose is the robot's own); after the last one the robot has no frame.
    #[arg(long, value_name = "BAG")]
    camera_bag: Option<PathBuf>,
    /// The bag's PointCloud2 topic (needed when it has several).
    #[arg(long, value_name = "TOPIC", requires = "camera_bag")]
    camera_topic: Option<String>,
    #[command(flatten)]
    zenoh: ZenohOptions,
}

/// Which robot `agent run` drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RobotKind {
    /// The simulator.
    Sim,
    /// OpenSHC over ROS 2 (rmw_zenoh or zenoh-bridge-ros2dds).
    Ros,
}

/// The agent config: the `--config` file (or the defaults) with the command-line overrides
/// applied, then validated.
pub fn config_from(args: &Args) -> anyhow::Result<AgentConfig> {
    let mut cfg = match &args.config {
        Some(p) => AgentConfig::from_file(p)?,
        None => AgentConfig::default(),
    };
    if let Some(id) = &args.robot_id {
        cfg.robot_id = id.clone();
    }
    if let Some(m) = args.mode {
        cfg.mode = m;
    }
    if let Some(s) = &args.scenario {
        cfg.robot.scenario = s.clone();
    }
    if let Some(s) = args.seed {
        cfg.robot.seed = s;
    }
    if let Some(b) = &args.behaviour {
        cfg.legipulation.behaviour = b.clone();
    }
    if let Some(d) = args.camera_decimation {
        cfg.robot.camera_decimation = Some(d);
    }
    if let Some(r) = args.perception_hz {
        cfg.perception.rate_hz = r;
    }
    if args.no_realtime {
        cfg.robot.realtime = false;
    }
    cfg.validate()?;
    Ok(cfg)
}

/// Builds the simulated robot (the Bullet model in the config's scenario), the detector and the
/// behaviours, opens the Zenoh session and the link under `legi/<robot-id>/`, and runs the control
/// loop until a stop (Ctrl-C, SIGTERM, or `--duration` s of robot time) has been carried out (a
/// push under way returns to stance first); then closes the link and any recording. At wall-clock
/// pace unless `--no-realtime`, serving commands while it waits. Exit status 0 after such a stop; a
/// bad config, scenario or behaviour, a Zenoh session that will not open, or a control loop that
/// stops on an error, is an error (the binary exits 2).
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let mut cfg = config_from(&args)?;
    if let Some(d) = args.duration {
        anyhow::ensure!(d.is_finite() && d > 0.0, "--duration must be a positive number of seconds");
    }
    let model = RobotModel::bullet();
    match args.robot {
        RobotKind::Sim => {
            anyhow::ensure!(args.ros_config.is_none(), "--ros-config is for --robot ros");
            let mut scenario = Scenario::resolve(&cfg.robot.scenario)?;
            if let Some(d) = cfg.robot.camera_decimation {
                scenario.camera.decimation = d;
            }
            let robot_name = format!("sim:{}", scenario.name);
            let robot = SimRobot::new(model.clone(), scenario, cfg.robot.seed)?;
            with_camera(args, cfg, model, robot, robot_name)
        }
        RobotKind::Ros => {
            anyhow::ensure!(args.scenario.is_none(), "--scenario is for --robot sim");
            let ros = match &args.ros_config {
                Some(p) => RosConfig::load(p).map_err(anyhow::Error::msg)?,
                None => RosConfig::default(),
            };
            if cfg.legipulation.stepping || cfg.legipulation.posing {
                eprintln!("agent: OpenSHC walks and poses its body itself: stepping and posing are off");
                cfg.legipulation.stepping = false;
                cfg.legipulation.posing = false;
            }
            // The robot's ticks are OpenSHC's control periods on the wall clock.
            cfg.robot.realtime = false;
            let robot_name = format!("ros:{}", ros.connect.join(","));
            let robot = RosRobot::connect(model.clone(), ros)
                .map_err(|e| anyhow::anyhow!("cannot reach the robot over ROS 2: {e}"))?;
            with_camera(args, cfg, model, robot, robot_name)
        }
    }
}

/// `robot` with its own camera, or the `--camera-bag` replayed in front of it.
fn with_camera<R: RobotIo + RobotView + 'static>(
    args: Args,
    cfg: AgentConfig,
    model: RobotModel,
    robot: R,
    robot_name: String,
) -> anyhow::Result<ExitCode> {
    match &args.camera_bag {
        None => serve(args, cfg, model, robot, robot_name),
        Some(bag) => {
            let clouds = legi_ros2::bag::clouds(bag, args.camera_topic.as_deref())?;
            eprintln!("agent: the camera replays {} clouds of {}", clouds.len(), bag.display());
            let name = format!("{robot_name}, camera {}", bag.display());
            serve(args, cfg, model, legi_ros2::bag::CameraReplay::new(robot, clouds), name)
        }
    }
}

/// The agent on `robot`: detector, behaviours, the fleet link, the loop until a stop.
fn serve<R: RobotIo + RobotView + 'static>(
    args: Args,
    cfg: AgentConfig,
    model: RobotModel,
    robot: R,
    robot_name: String,
) -> anyhow::Result<ExitCode> {
    let perception = PerceptionConfig::load_or_default(cfg.perception.config.as_deref())?;
    let detector = Detector::new(perception)?;
    let behaviour = Behaviour::resolve(&cfg.legipulation.behaviour)?;
    let alternative = cfg.legipulation.alternative.as_deref().map(Behaviour::resolve).transpose()?;

    let zconfig = args.zenoh.to_config(Role::Peer)?;
    match Security::of(&zconfig) {
        // The router's access control keys this robot's rights on its certificate's name: one
        // that names another robot would publish as that robot, or be denied everything.
        Security::MutualTls { certificate } => {
            legi_link::identity::check_robot_certificate(&certificate, &cfg.robot_id)?
        }
        Security::Unsecured => eprintln!("{}", Security::Unsecured.warning().unwrap_or_default()),
    }
    let session = zenoh::open(zconfig).wait().map_err(|e| anyhow::anyhow!("cannot open the Zenoh session: {e}"))?;
    let (link, outbox, inbox) = Link::start(
        session,
        &cfg.robot_id,
        cfg.link.queue_capacity,
        Duration::from_secs_f64(cfg.link.command_timeout_s),
    )?;
    eprintln!("agent {}: {} mode, {robot_name}, publishing under legi/{}/", cfg.robot_id, cfg.mode, cfg.robot_id);

    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = Arc::clone(&stop);
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst))?;
    }
    let realtime = cfg.robot.realtime;
    let mut viz = crate::viz::Viz::open(
        &args.rerun,
        &cfg.robot_id,
        &PathBuf::from("recordings"),
        &format!("run-{}.rrd", cfg.robot_id),
        4096,
        &model,
    )?;
    viz.frames = crate::viz::FrameOptions { raw_every: args.rerun_raw_every as usize, depth_image: args.rerun_depth };
    let viz = Arc::new(Mutex::new(viz));
    let mut observers: Vec<Box<dyn LoopObserver<R>>> = Vec::new();
    if !args.rerun.is_empty() {
        observers.push(Box::new(RerunObserver::new(Arc::clone(&viz), &model)));
    }
    let mut lp = ControlLoop::new(LoopParts {
        robot,
        robot_name,
        model: &model,
        detector,
        behaviour,
        alternative,
        config: cfg,
        clock: Box::new(WallClock::new()),
        wall_ns: Box::new(legi_link::wall_time_ns),
        outbox: Box::new(outbox),
        inbox,
        observers,
    })?;

    let t0 = legi_core::RobotIo::time(lp.robot());
    let mut pacer = crate::pacing::Pacer::new(t0);
    let mut result = Ok(());
    while !lp.finished() {
        let t = legi_core::RobotIo::time(lp.robot());
        let stopping = stop.load(Ordering::SeqCst) || args.duration.is_some_and(|d| t - t0 >= d);
        let stepped = if stopping { lp.request_shutdown() } else { Ok(()) }.and_then(|()| lp.step());
        let served = stepped.and_then(|()| {
            if realtime {
                let (now, period) =
                    (legi_core::RobotIo::time(lp.robot()), legi_core::RobotIo::control_period(lp.robot()));
                pacer.pace(now, period, |due| lp.serve_until(due))
            } else {
                Ok(())
            }
        });
        if let Err(e) = served {
            result = Err(e);
            break;
        }
    }
    drop(lp);
    link.close();
    if let Ok(mut v) = viz.lock() {
        let stats = v.close();
        for f in &v.files {
            eprintln!("recording: {} ({} messages, {} dropped)", f.display(), stats.sent, stats.dropped);
        }
    }
    match result {
        Ok(()) => Ok(ExitCode::SUCCESS),
        Err(e) => Err(anyhow::anyhow!("the control loop stopped: {e}")),
    }
}
