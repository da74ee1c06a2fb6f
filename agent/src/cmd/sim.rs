//! `agent sim`: the main job. One simulated hexapod senses, detects, plans and pushes the
//! obstacle out of its path, and says whether the path is clear.

use crate::trial::{run_trial, TrialOptions, TrialResult};
use crate::viz::{SinkSpec, Viz};
use legi_kinematics::RobotModel;
use legi_legipulation::{Behaviour, Plan};
use legi_sim::Scenario;
use std::io::{BufRead, IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Mode {
    /// A valid plan executes at once.
    Autonomous,
    /// The plan is shown and waits for approval on the terminal.
    Supervised,
}

#[derive(clap::Args)]
pub struct Args {
    /// A built-in scenario name (object1_carpet, object2_carpet, object2_concrete,
    /// object2_marble, object3_carpet, immovable_box) or a scenario TOML file.
    #[arg(long, default_value = legi_sim::DEFAULT_SCENARIO)]
    scenario: String,
    #[arg(long, value_enum, default_value_t = Mode::Autonomous)]
    mode: Mode,
    /// Seed for the camera noise (the run is reproducible for a seed).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Behaviour: a built-in name (push_aside_near, push_aside, dual_push) or a behaviour TOML
    /// file. The default is the paper's push through key point 4: the paper's key point 5 is
    /// out of the Bullet proxy leg's reach on the Table 1 box (see agent/behaviours/).
    #[arg(long, default_value = DEFAULT_BEHAVIOUR)]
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
    #[arg(long, default_value_t = 0.10)]
    corridor_margin: f64,
    /// Pace the simulation to the wall clock, to watch it live (`--rerun connect:URL`).
    #[arg(long)]
    realtime: bool,
    /// Print the result as JSON.
    #[arg(long)]
    json: bool,
}

pub const DEFAULT_BEHAVIOUR: &str = "push_aside_near";

pub fn load_scenario(name_or_path: &str) -> anyhow::Result<Scenario> {
    let path = Path::new(name_or_path);
    if path.extension().is_some_and(|e| e == "toml") || path.exists() {
        let bytes = std::fs::read(path).map_err(|e| anyhow::anyhow!("cannot read scenario {}: {e}", path.display()))?;
        return Scenario::from_toml_bytes(&bytes).map_err(|e| anyhow::anyhow!("scenario {}: {e}", path.display()));
    }
    Scenario::builtin(name_or_path).map_err(|e| anyhow::anyhow!("{e}"))
}

pub fn load_behaviour(name_or_path: &str) -> anyhow::Result<Behaviour> {
    let path = Path::new(name_or_path);
    if path.extension().is_some_and(|e| e == "toml") || path.exists() {
        let text = std::fs::read_to_string(path)
            .map_err(|e| anyhow::anyhow!("cannot read behaviour {}: {e}", path.display()))?;
        return Behaviour::from_toml_str(&text).map_err(|e| anyhow::anyhow!("behaviour {}: {e}", path.display()));
    }
    Behaviour::builtin(name_or_path).map_err(|e| anyhow::anyhow!("{e}"))
}

/// Asks on the terminal, showing what the operator approves.
fn terminal_approval(plan: &Plan, plan_id: &str) -> bool {
    eprintln!(
        "plan {plan_id}: behaviour {}, {:.2} s, legs {:?}",
        plan.behaviour,
        plan.duration,
        plan.legs.iter().map(|l| l.leg).collect::<Vec<_>>()
    );
    for l in &plan.effort.legs {
        eprintln!(
            "  predicted peak effort {}: {:?} mA{}",
            l.leg,
            l.peak_effort_ma.map(|e| e.round()),
            if l.over_threshold { "  (OVER THE THRESHOLD)" } else { "" }
        );
    }
    if !std::io::stdin().is_terminal() {
        eprintln!("no terminal to ask on: not approved (use --mode autonomous to run unattended)");
        return false;
    }
    eprint!("approve plan {plan_id}? [y/N] ");
    let _ = std::io::stderr().flush();
    let mut line = String::new();
    let ok = std::io::stdin().lock().read_line(&mut line).is_ok();
    ok && matches!(line.trim(), "y" | "Y" | "yes")
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let model = RobotModel::bullet();
    let scenario = load_scenario(&args.scenario)?;
    let behaviour = load_behaviour(&args.behaviour)?;
    let sinks = if args.no_rerun {
        Vec::new()
    } else if args.rerun.is_empty() {
        vec![SinkSpec::Save(None)]
    } else {
        args.rerun.clone()
    };
    let file_name = format!("sim-{}-seed{}.rrd", scenario.name, args.seed);
    let mut viz = Viz::open(&sinks, "robot1", &PathBuf::from("recordings"), &file_name, 4096, &model)?;
    viz.frames = crate::viz::FrameOptions { raw_every: args.rerun_raw_every as usize, depth_image: args.rerun_depth };
    let options = TrialOptions {
        seed: args.seed,
        supervised: args.mode == Mode::Supervised,
        corridor_margin_m: args.corridor_margin,
        behaviour: behaviour.name.clone(),
        realtime: args.realtime,
        ..TrialOptions::default()
    };
    let clock = crate::clock::WallClock::new();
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
    let result =
        run_trial(&model, scenario, &options, &behaviour, &viz, &clock, Arc::clone(&stop), &mut terminal_approval)?;
    let stats = viz.close();
    if args.json {
        println!("{}", serde_json::to_string_pretty(&result)?);
    } else {
        print_human(&result);
        for f in &viz.files {
            println!("recording: {} ({} messages, {} dropped)", f.display(), stats.sent, stats.dropped);
        }
    }
    Ok(if result.success { ExitCode::SUCCESS } else { ExitCode::from(1) })
}

fn print_human(r: &TrialResult) {
    println!("scenario {} on {} (seed {})", r.scenario, r.surface, r.seed);
    if let Some(rep) = &r.report {
        match &rep.frame.outcome {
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
                rep.frame.times_us.total / 1000.0
            ),
            Err(e) => println!("detected: nothing to manipulate ({e})"),
        }
        if let Some(p) = &rep.plan {
            let kp = p.key_point.as_ref().map(|k| format!("key point {} ({})", k.number, k.name)).unwrap_or_default();
            println!(
                "plan {}: {} for {:?}, {:.2} s, {kp}, {}",
                rep.plan_id.as_deref().unwrap_or("-"),
                p.behaviour,
                p.legs.iter().map(|l| l.leg).collect::<Vec<_>>(),
                p.duration,
                if p.accepted { "accepted" } else { "REJECTED" }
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
