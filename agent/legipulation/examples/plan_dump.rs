//! Writes the plans of the benchmark cases, and recoveries planned from poses along the
//! paper's push, as JSON (one file each) into a directory, so that a change meant to be only
//! faster can be checked by diffing the plans it makes against those made before it.
//!
//! `cargo run --release -p legi-legipulation --example plan_dump -- DIR`

use legi_kinematics::RobotModel;
use legi_legipulation::{Behaviour, ObstacleTarget, PlanConfig, Planner, StartJoints};
use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = PathBuf::from(std::env::args().nth(1).ok_or("usage: plan_dump DIR")?);
    std::fs::create_dir_all(&dir)?;
    let model = RobotModel::bullet();
    let planner = Planner::new(&model, PlanConfig::default())?;
    let stance = StartJoints::stance(&model);
    let cases = [
        ("push_aside", "box", ObstacleTarget::paper_box()),
        ("push_aside", "cylinder", ObstacleTarget::paper_cylinder()),
        ("push_aside_near", "box", ObstacleTarget::paper_box()),
        ("push_aside_near", "cylinder", ObstacleTarget::paper_cylinder()),
        ("push_aside_free", "cylinder", ObstacleTarget::paper_cylinder()),
        ("dual_push", "box", ObstacleTarget::paper_box()),
    ];
    let mut written = 0;
    for (name, object, target) in &cases {
        let plan = planner.plan(&Behaviour::builtin(name)?, Some(target))?;
        std::fs::write(dir.join(format!("{name}-{object}.json")), serde_json::to_string_pretty(&plan)?)?;
        written += 1;
        // Recoveries (return to stance) from every 40th tick of each leg's motion: they
        // start at clamped and singular poses, where the sampler's retries and retiming act.
        for leg in &plan.legs {
            for (i, s) in leg.samples.iter().enumerate().step_by(40) {
                let rec = planner.plan_recovery(&[(leg.leg, s.joints)], &stance, None, Some(target))?;
                let file = format!("{name}-{object}-recovery-{}-{i:04}.json", leg.leg);
                std::fs::write(dir.join(file), serde_json::to_string_pretty(&rec)?)?;
                written += 1;
            }
        }
    }
    println!("{written} plans written to {}", dir.display());
    Ok(())
}
