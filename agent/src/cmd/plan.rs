//! `agent plan [FILE] [--target FILE] [--behaviour NAME|FILE] [--config FILE] [--json]`:
//! find the obstacle in a cloud FILE (the perception pipeline, as `agent detect`) or take it
//! from `--target`, plan a behaviour against it and print the checked plan.
//! Exit status: 0 = plan accepted, 1 = plan made but a check failed, or no obstacle found,
//! 2 = bad input.

use anyhow::Context;
use legi_core::LegId;
use legi_kinematics::RobotModel;
use legi_legipulation::{Behaviour, CheckStatus, ObstacleTarget, Plan, PlanConfig, Planner, StartJoints};
use legi_perception::{read_path, Detector, PerceptionConfig};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// `agent plan`'s arguments.
#[derive(clap::Args)]
pub struct Args {
    /// Point cloud (PCD or PLY) to detect the obstacle in. Its frame must be base_footprint
    /// (the camera pose from the file's VIEWPOINT or the perception config's camera_pose).
    pub file: Option<PathBuf>,
    /// Perception config (TOML) for detecting in FILE; default built-in.
    #[arg(long)]
    pub perception_config: Option<PathBuf>,
    /// Obstacle target file (JSON or TOML): centre, extents (depth, width, height), yaw,
    /// optional key_points; base_footprint, m.
    #[arg(long)]
    pub target: Option<PathBuf>,
    /// A built-in behaviour (push_aside, push_aside_near, return_to_stance, dual_push) or a
    /// behaviour TOML file.
    #[arg(long, default_value = "push_aside")]
    pub behaviour: String,
    /// Planner config (TOML): object_mass_kg, friction_mu, collision_margin, allow_clamped, ...
    /// (see legi_legipulation::PlanConfig)
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Robot model (TOML); default the built-in Bullet model.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Legs a behaviour with `leg = "any"` applies to, e.g. --legs AL,AR.
    #[arg(long, value_delimiter = ',')]
    pub legs: Vec<LegId>,
    /// Print every n-th sample in the text output (the JSON has them all).
    #[arg(long, default_value_t = 10)]
    pub every: usize,
    /// Print the whole plan as JSON.
    #[arg(long)]
    pub json: bool,
    /// When the leg cannot reach from the stance, pose the body over the planted feet
    /// (the planner config's `posing`).
    #[arg(long)]
    pub posing: bool,
    /// When the leg cannot reach from the stance (and posing does not help), walk to a
    /// stand-off, push from there and walk back (the planner config's `stepping`; the agent's
    /// own default).
    #[arg(long)]
    pub stepping: bool,
}

fn read(path: &Path, what: &str) -> anyhow::Result<String> {
    std::fs::read_to_string(path).with_context(|| format!("cannot read {what} {}", path.display()))
}

/// The obstacle target in the file at `path` (base_footprint, m): JSON when the name ends in
/// `.json` or the text starts with `{`, else TOML. Validated; a target without key points gets
/// the paper's five on its box.
pub fn load_target(path: &Path) -> anyhow::Result<ObstacleTarget> {
    let text = read(path, "target")?;
    let is_json =
        path.extension().is_some_and(|e| e.eq_ignore_ascii_case("json")) || text.trim_start().starts_with('{');
    let target: ObstacleTarget = if is_json {
        serde_json::from_str(&text).with_context(|| format!("bad target JSON {}", path.display()))?
    } else {
        toml::from_str(&text).with_context(|| format!("bad target TOML {}", path.display()))?
    };
    target.validate().with_context(|| format!("bad target {}", path.display()))?;
    Ok(target.with_standard_key_points())
}

/// The robot model in the TOML file at `path`, or the built-in Bullet model.
pub fn load_model(path: Option<&Path>) -> anyhow::Result<RobotModel> {
    Ok(match path {
        None => RobotModel::bullet(),
        Some(p) => RobotModel::load(p)?,
    })
}

/// The planner config in the TOML file at `path`, or the defaults.
pub fn load_plan_config(path: Option<&Path>) -> anyhow::Result<PlanConfig> {
    match path {
        None => Ok(PlanConfig::default()),
        Some(p) => PlanConfig::from_toml_str(&read(p, "plan config")?)
            .with_context(|| format!("bad plan config {}", p.display())),
    }
}

fn detect(path: &Path, config: Option<&Path>) -> anyhow::Result<Option<ObstacleTarget>> {
    let config = PerceptionConfig::load_or_default(config)?;
    let file = read_path(path).with_context(|| format!("cannot load {}", path.display()))?;
    let pose = super::detect::camera_pose(&config, &file, path)?;
    let mut detector = Detector::new(config).context("bad perception config")?;
    let frame = detector.detect(&file.cloud, &pose, &crate::clock::WallClock::new());
    match &frame.outcome {
        Ok(d) => {
            let t = crate::control::obstacle_target(d);
            t.validate().with_context(|| format!("{}: the detection is not a usable target", path.display()))?;
            Ok(Some(t))
        }
        Err(why) => {
            eprintln!("{}: nothing to manipulate: {why}", path.display());
            Ok(None)
        }
    }
}

/// Takes the obstacle from `--target` (the cloud file is then not read), or detects it in the
/// cloud file, or plans without one (for a behaviour that needs none); plans the behaviour from
/// the stance and prints the plan: segments, samples, checks and predicted peak efforts (the
/// whole plan with `--json`). Exit status 0 when every check passes, 1 when a check fails or the
/// cloud shows nothing to manipulate; a file that cannot be read or used, or a behaviour that
/// cannot be planned, is an error (the binary exits 2).
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let target = match (&args.target, &args.file) {
        (Some(t), file) => {
            if file.is_some() {
                eprintln!("note: using --target; the cloud file is not read");
            }
            Some(load_target(t)?)
        }
        (None, Some(f)) => match detect(f, args.perception_config.as_deref())? {
            Some(t) => Some(t),
            None => return Ok(ExitCode::from(1)),
        },
        (None, None) => None,
    };
    let model = load_model(args.model.as_deref())?;
    let mut config = load_plan_config(args.config.as_deref())?;
    config.posing |= args.posing;
    config.stepping |= args.stepping;
    let behaviour = Behaviour::resolve(&args.behaviour)?;
    let planner = Planner::new(&model, config)?;
    let plan = planner
        .plan_from(&behaviour, target.as_ref(), &StartJoints::stance(&model), &args.legs)
        .with_context(|| format!("cannot plan {:?}", behaviour.name))?;

    if args.json {
        println!("{}", serde_json::to_string_pretty(&plan)?);
    } else {
        print_human(&plan, args.every.max(1));
    }
    Ok(if plan.accepted { ExitCode::SUCCESS } else { ExitCode::from(1) })
}

fn v3(p: &[f64; 3]) -> String {
    format!("({:.3}, {:.3}, {:.3})", p[0], p[1], p[2])
}

fn print_human(plan: &Plan, every: usize) {
    println!(
        "plan {:?}: {} | {:.2} s at {:.0} Hz",
        plan.behaviour,
        if plan.accepted { "ACCEPTED" } else { "REJECTED" },
        plan.duration,
        1.0 / plan.time_delta
    );
    if let Some(t) = &plan.target {
        println!(
            "  obstacle (base_footprint): centre {} extents {} yaw {:.3} rad",
            v3(&t.centre),
            v3(&t.extents),
            t.yaw
        );
    }
    if let Some(k) = &plan.key_point {
        println!(
            "  key point {} ({}): base_footprint {} = base_link {}",
            k.number,
            k.name,
            v3(&k.position_base_footprint),
            v3(&k.position_base_link)
        );
    }
    if let Some(p) = &plan.posing {
        let (x, y, yaw) = (p.pose.x, p.pose.y, p.pose.yaw.to_degrees());
        if p.steps.is_empty() {
            println!("  body posed by ({x:.3} m, {y:.3} m, {yaw:.1} deg) over its planted feet; stability margin at least {:.3} m", p.min_margin_m);
        } else {
            println!(
                "  walks to a stand-off at ({x:.3} m, {y:.3} m) and back in {} steps; stability margin at least {:.3} m",
                p.steps.len(),
                p.min_margin_m
            );
            for s in &p.steps {
                println!(
                    "    step {} {:.2}-{:.2} s: ({:.3}, {:.3}) -> ({:.3}, {:.3}) (base_footprint at the start)",
                    s.leg,
                    s.start_time,
                    s.start_time + s.duration,
                    s.from[0],
                    s.from[1],
                    s.to[0],
                    s.to[1]
                );
            }
        }
        println!("  the leg's samples below are in the body's frame where the body is at each sample");
    }
    println!("  positions below in base_link, m; joints coxa, coxat, femur, tibia, tarsus, rad");
    for leg in &plan.legs {
        println!(
            "leg {}{}",
            leg.leg,
            leg.contact_time.map(|t| format!(" (contact intended from {t:.2} s)")).unwrap_or_default()
        );
        for s in &leg.segments {
            println!(
                "  segment {:?}: order {} ({:?} through-points, {:?} join), {:.2}-{:.2} s{}{}",
                s.name,
                s.order,
                s.through,
                s.join,
                s.start_time,
                s.start_time + s.duration,
                if s.contact { ", contact" } else { "" },
                if s.retimed { ", stretched for joint speed limits" } else { "" }
            );
            let cps: Vec<String> = s.control_points.iter().map(v3).collect();
            println!("    control points {}", cps.join(" "));
            for d in &s.desired_points {
                println!("    desired {} at t = {:.3}: residual {:.2e} m", v3(&d.position), d.t, d.residual);
            }
        }
        println!(
            "  {:>6} {:>3} {:>23} {:>23} {:>9} {:>42}",
            "t (s)", "seg", "desired tip", "reached tip", "resid m", "joints"
        );
        let n = leg.samples.len();
        for (i, s) in leg.samples.iter().enumerate() {
            if i % every != 0 && i + 1 != n {
                continue;
            }
            let q: Vec<String> = s.joints.iter().map(|v| format!("{v:7.3}")).collect();
            println!(
                "  {:6.2} {:>3} {:>23} {:>23} {:9.4} {}{}",
                s.time,
                s.segment,
                v3(&s.tip.translation),
                v3(&s.reached),
                s.position_residual,
                q.join(" "),
                if s.clamped { " clamped" } else { "" }
            );
        }
    }
    println!("checks");
    for c in &plan.checks {
        let status = match c.status {
            CheckStatus::Pass => "pass",
            CheckStatus::Warn => "WARN",
            CheckStatus::Fail => "FAIL",
        };
        let leg = c.leg.map(|l| format!(" {l}")).unwrap_or_default();
        let first = c.first_failure_time.map(|t| format!(", first at {t:.2} s")).unwrap_or_default();
        println!("  {status} {}{leg}: {}{}", c.name, c.detail, first);
    }
    let e = &plan.effort;
    println!(
        "predicted peak |effort| (static torques, push mu {} x m {} kg x g = {:.2} N; threshold {:.0} mA)",
        e.friction_mu, e.object_mass_kg, e.push_force_n, e.threshold_ma
    );
    for l in &e.legs {
        let parts: Vec<String> = legi_core::JointId::ALL
            .iter()
            .zip(l.peak_effort_ma.iter().zip(l.peak_time.iter()))
            .map(|(j, (e, t))| format!("{j} {e:.0} mA @ {t:.2} s"))
            .collect();
        println!("  {}: {}{}", l.leg, parts.join(", "), if l.over_threshold { "  OVER THRESHOLD" } else { "" });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shared_cloud(name: &str) -> Option<PathBuf> {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/clouds").join(name);
        if p.exists() {
            Some(p)
        } else {
            println!("skipping: {} not found (../shared is not part of a clone)", p.display());
            None
        }
    }

    /// Perception's key points and box axes must mean what the planner thinks they mean.
    #[test]
    fn detection_adapter_agrees_with_the_planners_key_point_convention() {
        let Some(path) = shared_cloud("synthetic_d435_box.pcd") else { return };
        let target = detect(&path, None).unwrap().expect("the synthetic box is detected");
        // Ground truth (clouds README): x 0.36..0.66, y -0.142..0.082, z 0..0.115.
        assert!(
            (target.centre[0] - 0.51).abs() < 0.02 && (target.centre[1] + 0.03).abs() < 0.02,
            "{:?}",
            target.centre
        );
        let derived = ObstacleTarget::from_box(target.centre, target.extents, target.yaw);
        for k in &derived.key_points {
            let got = target.key_point(k.number).expect("perception reports all five key points");
            let d: f64 = (0..3).map(|i| (got.position[i] - k.position[i]).powi(2)).sum::<f64>().sqrt();
            // Perception's box stands on the fitted (slightly tilted) floor plane, ours on z:
            // the same convention agrees to well under a millimetre; a different one would be
            // off by half a box.
            assert!(
                d < 1e-3,
                "key point {}: perception {:?} vs box fractions {:?}",
                k.number,
                got.position,
                k.position
            );
        }
        let model = RobotModel::bullet();
        let plan = Planner::new(&model, PlanConfig::default())
            .unwrap()
            .plan(&Behaviour::builtin("push_aside").unwrap(), Some(&target))
            .unwrap();
        assert!(plan.legs[0].samples.iter().all(|s| model.leg(LegId::AL).within_limits(&s.joints)));
    }

    #[test]
    fn target_files_load_from_json_and_toml_and_bad_ones_fail() {
        let dir = std::env::temp_dir().join(format!("legi-plan-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let json = dir.join("t.json");
        std::fs::write(&json, r#"{"centre": [0.51, -0.03, 0.0575], "extents": [0.3, 0.224, 0.115]}"#).unwrap();
        let t = load_target(&json).unwrap();
        assert_eq!(t.key_points.len(), 5);
        let toml_path = dir.join("t.toml");
        std::fs::write(&toml_path, "centre = [0.51, -0.03, 0.0575]\nextents = [0.3, 0.224, 0.115]\nyaw = 0.1\n")
            .unwrap();
        assert_eq!(load_target(&toml_path).unwrap().yaw, 0.1);
        std::fs::write(&toml_path, "centre = [0.51, -0.03]\n").unwrap();
        assert!(load_target(&toml_path).is_err());
        std::fs::write(&json, r#"{"centre": [0.5, 0.0, 0.05], "extents": [0.3, -1.0, 0.1]}"#).unwrap();
        assert!(load_target(&json).is_err());
        assert!(Behaviour::resolve("no_such_behaviour").is_err());
        assert!(Behaviour::resolve("push_aside").is_ok());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
