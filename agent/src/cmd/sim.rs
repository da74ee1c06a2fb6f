//! `agent sim`: the main job. One simulated hexapod senses, detects, plans and pushes the
//! obstacle out of its path, and says whether the path is clear.

use crate::config::AgentConfig;
use crate::local::{run_attempts, SimAttempt, TerminalOperator};
use crate::trial::{judge, TrialResult};
use crate::viz::{RerunObserver, SinkSpec, Viz, VizMsg};
use legi_kinematics::RobotModel;
use legi_legipulation::{Behaviour, Corridor};
use legi_protocol::Mode;
use legi_sim::Scenario;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

/// `agent sim`'s arguments.
#[derive(clap::Args)]
pub struct Args {
    /// A built-in scenario name (object1_carpet, object2_carpet, object2_concrete,
    /// object2_marble, object3_carpet, immovable_box) or a scenario TOML file.
    #[arg(long, default_value = Scenario::DEFAULT)]
    scenario: String,
    /// autonomous: a valid plan executes at once; supervised: the plan waits for approval on
    /// the terminal.
    #[arg(long, default_value_t = Mode::Autonomous)]
    mode: Mode,
    /// Seed for the camera noise (the run is reproducible for a seed).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Behaviour: a built-in name (push_aside_near, push_aside, push_aside_free, dual_push) or
    /// a behaviour TOML file. The default is the paper's push through key point 4: the paper's
    /// key point 5 is out of the Bullet proxy leg's reach on the Table 1 box (see
    /// agent/behaviours/).
    #[arg(long, default_value = Behaviour::DEFAULT)]
    behaviour: String,
    /// Where the Rerun recording goes, repeatable: save, save:PATH, connect:URL, serve[:LIMIT].
    /// Default: save into recordings/.
    #[arg(long = "rerun", value_name = "SINK")]
    rerun: Vec<SinkSpec>,
    /// No recording at all.
    #[arg(long, conflicts_with = "rerun")]
    no_rerun: bool,
    /// Also log each frame's depth image (16-bit mm, as the D435 streams it) under ROBOT/camera/depth.
    #[arg(long, conflicts_with = "no_rerun")]
    rerun_depth: bool,
    /// Log every n-th point of the raw cloud (1 = all of it).
    #[arg(long, default_value_t = 16, value_parser = clap::value_parser!(u64).range(1..=1024))]
    rerun_raw_every: u64,
    /// Corridor margin on each side of the body, m.
    #[arg(long, default_value_t = Corridor::MARGIN_M)]
    corridor_margin: f64,
    #[command(flatten)]
    reach: super::reach::ReachArgs,
    /// Pace the simulation to the wall clock, to watch it live (`--rerun connect:URL`).
    #[arg(long)]
    realtime: bool,
    /// Print the result as JSON.
    #[arg(long)]
    json: bool,
}

/// Standing still before the loop starts and after the attempt before judging, s.
pub const SETTLE_S: f64 = 0.5;

/// The robot's id in `agent sim`'s recordings and plan ids.
pub const SIM_ROBOT_ID: &str = "robot1";

/// Runs one attempt on the simulated Bullet hexapod in the scenario (settle, look, plan, push
/// with the overload monitor, return to stance, settle), judges it as the paper's Section 3.2
/// does and prints the verdict (the whole result with `--json`), recording to
/// `recordings/sim-<scenario>-seed<N>.rrd` unless told otherwise. A first Ctrl-C or SIGTERM
/// abandons the push and still judges and closes the recording; a second exits at once with
/// status 130. Exit status 0 when the run succeeded (the path is clear, or an overload was
/// handled with the leg back at stance; no motor shut down and the robot did not tip over), 1
/// when it did not; a bad scenario, behaviour, flag or sink is an error (the binary exits 2).
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let model = RobotModel::bullet();
    let scenario = Scenario::resolve(&args.scenario)?;
    let behaviour = Behaviour::resolve(&args.behaviour)?;
    let mut config = AgentConfig { robot_id: SIM_ROBOT_ID.into(), mode: args.mode, ..AgentConfig::default() };
    config.robot.scenario = args.scenario.clone();
    config.robot.seed = args.seed;
    config.robot.realtime = args.realtime;
    config.legipulation.behaviour = args.behaviour.clone();
    config.legipulation.corridor_margin_m = args.corridor_margin;
    args.reach.apply(&mut config.legipulation);
    config.validate()?;
    let sinks = if args.no_rerun {
        Vec::new()
    } else if args.rerun.is_empty() {
        vec![SinkSpec::Save(None)]
    } else {
        args.rerun.clone()
    };
    let file_name = format!("sim-{}-seed{}.rrd", scenario.name, args.seed);
    let mut viz = Viz::open(&sinks, SIM_ROBOT_ID, &PathBuf::from("recordings"), &file_name, 4096, &model)?;
    viz.frames = crate::viz::FrameOptions { raw_every: args.rerun_raw_every as usize, depth_image: args.rerun_depth };
    let viz = Arc::new(Mutex::new(viz));
    // Ctrl-C or SIGTERM abandons the push, returns the leg to stance and closes the recording
    // properly; a second signal exits at once.
    let stop = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&stop);
    ctrlc::set_handler(move || {
        if flag.swap(true, Ordering::SeqCst) {
            std::process::exit(130);
        }
        eprintln!("stopping: returning the leg to stance and closing the recording (again to quit at once)");
    })
    .map_err(|e| anyhow::anyhow!("cannot install the signal handler: {e}"))?;
    let (name, surface) = (scenario.name.clone(), format!("{:?}", scenario.surface).to_lowercase());
    let setup = SimAttempt { model: &model, scenario, seed: args.seed, config, behaviour, settle_s: SETTLE_S };
    let observers: Vec<Box<dyn crate::control::LoopObserver<legi_sim::SimRobot>>> =
        vec![Box::new(RerunObserver::new(Arc::clone(&viz), &model))];
    let run = run_attempts(setup, observers, &mut TerminalOperator, &stop)?;
    let result = judge(&model, run, &name, &surface, args.seed, args.corridor_margin);
    // The loop is gone with its observers: the recording is the command's alone to close.
    let (stats, files) = match viz.lock() {
        Ok(mut v) => {
            let level = if result.success { "INFO" } else { "WARN" };
            v.send(VizMsg::Event { time: result.sim_time_s, level, text: result.verdict() });
            (v.close(), v.files.clone())
        }
        Err(_) => anyhow::bail!("the recording's logger panicked"),
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&result)?);
    } else {
        print_human(&result);
        for f in &files {
            println!("recording: {} ({} messages, {} dropped)", f.display(), stats.sent, stats.dropped);
        }
    }
    Ok(if result.success { ExitCode::SUCCESS } else { ExitCode::from(1) })
}

fn print_human(r: &TrialResult) {
    println!("scenario {} on {} (seed {})", r.scenario, r.surface, r.seed);
    let frame = r.attempt_reports.first().map(|a| &a.look).or(r.look.as_ref().map(|l| &l.report));
    if let Some(frame) = frame {
        match &frame.outcome {
            Ok(d) => println!(
                "detected: box centre ({:.3}, {:.3}, {:.3}) m, extents {:.3} x {:.3} x {:.3} m, yaw {:.1} deg, {} voxels; perception {:.2} ms",
                d.obstacle_box.centre[0],
                d.obstacle_box.centre[1],
                d.obstacle_box.centre[2],
                d.obstacle_box.extents[0],
                d.obstacle_box.extents[1],
                d.obstacle_box.extents[2],
                d.obstacle_box.yaw.to_degrees(),
                d.cluster_points,
                frame.times_us.total / 1000.0
            ),
            Err(e) => println!("detected: nothing to manipulate ({e})"),
        }
    }
    for (i, a) in r.attempt_reports.iter().enumerate() {
        let p = &a.plan;
        let kp = p.key_point.as_ref().map(|k| format!("key point {} ({})", k.number, k.name)).unwrap_or_default();
        println!(
            "attempt {}: plan {}: {} for {:?}, {:.2} s, {kp}, {}; {}",
            i + 1,
            a.plan_id,
            p.behaviour,
            p.legs.iter().map(|l| l.leg).collect::<Vec<_>>(),
            p.duration,
            if p.accepted { "accepted" } else { "REJECTED" },
            serde_json::to_string(&a.outcome).unwrap_or_default()
        );
        if let Some(j) = r.judgements.iter().find(|j| j.after_attempt == i + 1) {
            println!(
                "  second look: the robot sees the path {}; ground truth: {}",
                if j.robot_says_clear { "clear" } else { "blocked" },
                if j.truly_clear { "clear" } else { "blocked" }
            );
        }
    }
    println!("outcome: {}", serde_json::to_string(&r.outcome).unwrap_or_default());
    println!(
        "peak effort (coxa, coxat, femur, tibia, tarsus): {:?} mA; tip tracking error max {:.4} m, mean {:.4} m",
        r.peak_effort_ma.map(|e| e.round()),
        r.tip_error_max_m,
        r.tip_error_mean_m
    );
    println!(
        "object moved {:.3} m; path {}; min stability margin {:.3} m; motor shutdowns {}; {:.2} s simulated",
        r.object_displacement_m,
        if r.path_clear { "clear" } else { "BLOCKED" },
        r.min_stability_margin_m,
        r.motor_shutdowns,
        r.sim_time_s
    );
    match &r.failure {
        None => println!("result: SUCCESS"),
        Some(f) => println!("result: FAILURE: {f}"),
    }
}
