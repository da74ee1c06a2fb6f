//! `legi-bench plan-dump DIR`: writes the plans of the benchmark cases, and recoveries
//! planned from poses along each, as JSON (one file each) into DIR, so that a change meant to
//! be only faster can be checked by diffing the plans it makes against those made before it.

use super::timing::paper_cases;
use anyhow::Context;
use legi_kinematics::RobotModel;
use legi_legipulation::{Behaviour, PlanConfig, Planner, StartJoints};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct Args {
    /// Folder to write the plans into (created if missing).
    pub dir: PathBuf,
}

fn write_json(path: &Path, value: &impl serde::Serialize) -> anyhow::Result<()> {
    std::fs::write(path, serde_json::to_string_pretty(value)?)
        .with_context(|| format!("cannot write {}", path.display()))
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let dir = &args.dir;
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let model = RobotModel::bullet();
    let planner = Planner::new(&model, PlanConfig::default())?;
    let stance = StartJoints::stance(&model);
    let mut written = 0;
    for case in paper_cases() {
        let (name, object, target) = (case.behaviour, case.object_key, &case.target);
        let plan = planner.plan(&Behaviour::builtin(name)?, Some(target))?;
        write_json(&dir.join(format!("{name}-{object}.json")), &plan)?;
        written += 1;
        // Recoveries (return to stance) from every 40th tick of each leg's motion: they
        // start at clamped and singular poses, where the sampler's retries and retiming act.
        for leg in &plan.legs {
            for (i, s) in leg.samples.iter().enumerate().step_by(40) {
                let rec = planner.plan_recovery(&[(leg.leg, s.joints)], &stance, None, Some(target))?;
                write_json(&dir.join(format!("{name}-{object}-recovery-{}-{i:04}.json", leg.leg)), &rec)?;
                written += 1;
            }
        }
    }
    println!("{written} plans written to {}", dir.display());
    Ok(ExitCode::SUCCESS)
}
