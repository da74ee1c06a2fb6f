//! `agent experiment`: the paper's Section 3 scenarios, N trials each with small random
//! perturbations of the object's pose, end to end in simulation, on every core; a table like the
//! paper's (success rates with their Wilson 95 % intervals), as CSV and Markdown, and figures
//! like its Figures 9 and 12.

use crate::config::AgentConfig;
use crate::control::AttemptOutcome;
use crate::local::{run_attempts, Nobody, SimAttempt};
use crate::report::plot::{draw_png, LinePlot, RefLine, Series};
use crate::trial::{judge, TrialResult};
use legi_core::{JointId, LegId};
use legi_kinematics::RobotModel;
use legi_legipulation::{Behaviour, Corridor};
use legi_protocol::Mode;
use legi_sim::Scenario;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// The paper's scenarios (Table 1): Objects 1-3 on carpet, Object 2 also on concrete and marble.
pub const PAPER_SCENARIOS: [&str; 5] =
    ["object1_carpet", "object2_carpet", "object2_concrete", "object2_marble", "object3_carpet"];

/// What `agent experiment` runs by default: the paper's scenarios (Table 1 read as object
/// centres), the immovable box, and Objects 1 and 2 where their near side is at Table 1's
/// location (the `_far` variants).
pub const DEFAULT_SCENARIOS: [&str; 10] = [
    "object1_carpet",
    "object2_carpet",
    "object2_concrete",
    "object2_marble",
    "object3_carpet",
    "immovable_box",
    "object1_carpet_far",
    "object2_carpet_far",
    "object2_concrete_far",
    "object2_marble_far",
];

/// z of a two-sided 95 % interval.
const Z_95: f64 = 1.959_963_984_540_054;

/// The Wilson score interval of `k` successes in `n` trials at 95 %: (low, high), both in
/// [0, 1]; (0, 1) when there are no trials.
pub fn wilson_95(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (n, p, z2) = (n as f64, k as f64 / n as f64, Z_95 * Z_95);
    let denom = 1.0 + z2 / n;
    let centre = (p + z2 / (2.0 * n)) / denom;
    let half = Z_95 * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt() / denom;
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// A count of successes out of trials, with its Wilson 95 % interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Rate {
    /// Successes.
    pub k: usize,
    /// Trials.
    pub n: usize,
    /// Lower end of the Wilson 95 % interval of k / n.
    pub low: f64,
    /// Upper end.
    pub high: f64,
}

impl Rate {
    fn of(k: usize, n: usize) -> Self {
        let (low, high) = wilson_95(k, n);
        Self { k, n, low, high }
    }
}

impl std::fmt::Display for Rate {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{} [{:.2}, {:.2}]", self.k, self.n, self.low, self.high)
    }
}

/// `agent experiment`'s arguments.
#[derive(clap::Args)]
pub struct Args {
    /// Trials per scenario.
    #[arg(long, default_value_t = 20)]
    trials: usize,
    /// Seed of the perturbations and the camera noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Where the table, the per-trial CSV and the figures go.
    #[arg(long, default_value = "experiment-results")]
    out: PathBuf,
    /// Scenarios to run (default: the paper's five, the immovable box and Objects 1 and 2's far
    /// variants).
    #[arg(long, value_delimiter = ',')]
    scenarios: Vec<String>,
    /// Largest perturbation of the object's position, m (uniform in +-).
    #[arg(long, default_value_t = 0.01)]
    jitter_m: f64,
    /// Largest perturbation of the object's yaw, degrees (uniform in +-).
    #[arg(long, default_value_t = 3.0)]
    jitter_deg: f64,
    /// Behaviour: a built-in name or a behaviour TOML file.
    #[arg(long, default_value = Behaviour::DEFAULT)]
    behaviour: String,
    #[command(flatten)]
    reach: super::reach::ReachArgs,
    /// Trials run at once (default: one per core).
    #[arg(long)]
    jobs: Option<usize>,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

/// One scenario's row of the table: its trials counted and their extremes. The JSON of
/// `agent experiment --json` is a list of these.
#[derive(Debug, Clone, Serialize)]
pub struct ScenarioSummary {
    /// The scenario's name (from its file, for one given as a path).
    pub scenario: String,
    /// The floor, e.g. "carpet" (from the first trial).
    pub surface: String,
    /// Trials run.
    pub trials: usize,
    /// Trials the paper's verdict calls a success on the first attempt (its criterion).
    pub first_attempt: Rate,
    /// Trials that ended a success within the attempts allowed (a second look and re-plan).
    pub within_attempts: Rate,
    /// Pushes per trial, mean.
    pub attempts_mean: f64,
    /// Second looks whose verdict (path clear or not) matched the ground truth, of all second
    /// looks.
    pub judgement_agreed: usize,
    /// Second looks taken.
    pub judgements: usize,
    /// Trials whose push the overload monitor abandoned.
    pub overload_aborts: usize,
    /// Motors that shut themselves down, summed over the trials (not a count of trials).
    pub motor_shutdowns: usize,
    /// Trials in which the stability margin went negative.
    pub falls: usize,
    /// Trials that ended with no object's footprint in the corridor.
    pub path_cleared: usize,
    /// Largest |effort| per joint over every trial, mA (coxa, coxat, femur, tibia, tarsus).
    pub peak_effort_ma: [f64; 5],
    /// Largest tip tracking error |desired - actual| in any trial, m.
    pub tip_error_max_m: f64,
    /// Mean over the trials of each trial's mean tip tracking error, m.
    pub tip_error_mean_m: f64,
}

fn perturbed(mut s: Scenario, rng: &mut ChaCha8Rng, jitter_m: f64, jitter_rad: f64) -> Scenario {
    for o in s.objects.iter_mut().filter(|o| !o.fixed) {
        o.centre_m[0] += rng.random_range(-1.0..=1.0) * jitter_m;
        o.centre_m[1] += rng.random_range(-1.0..=1.0) * jitter_m;
        o.yaw_rad += rng.random_range(-1.0..=1.0) * jitter_rad;
    }
    s
}

fn summarise(name: &str, trials: &[TrialResult]) -> ScenarioSummary {
    let mut peak = [0.0f64; 5];
    for t in trials {
        for (p, e) in peak.iter_mut().zip(t.peak_effort_ma) {
            *p = p.max(e);
        }
    }
    let n = trials.len().max(1) as f64;
    ScenarioSummary {
        scenario: name.to_string(),
        surface: trials.first().map(|t| t.surface.clone()).unwrap_or_default(),
        trials: trials.len(),
        first_attempt: Rate::of(trials.iter().filter(|t| t.first_attempt_success).count(), trials.len()),
        within_attempts: Rate::of(trials.iter().filter(|t| t.success).count(), trials.len()),
        attempts_mean: trials.iter().map(|t| t.attempts as f64).sum::<f64>() / n,
        judgement_agreed: trials
            .iter()
            .flat_map(|t| &t.judgements)
            .filter(|j| j.robot_says_clear == j.truly_clear)
            .count(),
        judgements: trials.iter().map(|t| t.judgements.len()).sum(),
        overload_aborts: trials.iter().filter(|t| matches!(t.outcome, AttemptOutcome::OverloadAborted { .. })).count(),
        motor_shutdowns: trials.iter().map(|t| t.motor_shutdowns).sum(),
        falls: trials.iter().filter(|t| t.fallen).count(),
        path_cleared: trials.iter().filter(|t| t.path_clear).count(),
        peak_effort_ma: peak,
        tip_error_max_m: trials.iter().map(|t| t.tip_error_max_m).fold(0.0, f64::max),
        tip_error_mean_m: trials.iter().map(|t| t.tip_error_mean_m).sum::<f64>() / n,
    }
}

fn markdown(rows: &[ScenarioSummary], args: &Args, max_attempts: u32) -> String {
    let mut s = String::new();
    s += &format!(
        "Simulated trials of `{}` ({} per scenario, seed {}, object pose jitter +-{} m / +-{} deg, up to {} attempts). Success rates with their Wilson 95 % intervals.\n\n",
        args.behaviour, args.trials, args.seed, args.jitter_m, args.jitter_deg, max_attempts
    );
    s += "| scenario | surface | trials | success, first attempt | success, within attempts | attempts (mean) | second look agreed | overload aborts | motor shutdowns | falls | path cleared | peak effort coxa / coxat / femur / tibia / tarsus (mA) | tip error max (m) | tip error mean (m) |\n";
    s += "|---|---|---:|---|---|---:|---:|---:|---:|---:|---:|---|---:|---:|\n";
    for r in rows {
        let e = r.peak_effort_ma.map(|v| format!("{v:.0}")).join(" / ");
        s += &format!(
            "| {} | {} | {} | {} | {} | {:.2} | {}/{} | {} | {} | {} | {} | {} | {:.4} | {:.4} |\n",
            r.scenario,
            r.surface,
            r.trials,
            r.first_attempt,
            r.within_attempts,
            r.attempts_mean,
            r.judgement_agreed,
            r.judgements,
            r.overload_aborts,
            r.motor_shutdowns,
            r.falls,
            r.path_cleared,
            e,
            r.tip_error_max_m,
            r.tip_error_mean_m
        );
    }
    s
}

fn csv_summary(rows: &[ScenarioSummary]) -> String {
    let mut s = String::from("scenario,surface,trials,first_attempt_successes,first_attempt_low,first_attempt_high,successes,successes_low,successes_high,attempts_mean,judgement_agreed,judgements,overload_aborts,motor_shutdowns,falls,path_cleared,peak_coxa_ma,peak_coxat_ma,peak_femur_ma,peak_tibia_ma,peak_tarsus_ma,tip_error_max_m,tip_error_mean_m\n");
    for r in rows {
        let e = r.peak_effort_ma.map(|v| format!("{v:.1}")).join(",");
        let (f, w) = (r.first_attempt, r.within_attempts);
        s += &format!(
            "{},{},{},{},{:.4},{:.4},{},{:.4},{:.4},{:.3},{},{},{},{},{},{},{},{:.5},{:.5}\n",
            r.scenario,
            r.surface,
            r.trials,
            f.k,
            f.low,
            f.high,
            w.k,
            w.low,
            w.high,
            r.attempts_mean,
            r.judgement_agreed,
            r.judgements,
            r.overload_aborts,
            r.motor_shutdowns,
            r.falls,
            r.path_cleared,
            e,
            r.tip_error_max_m,
            r.tip_error_mean_m
        );
    }
    s
}

fn csv_trials(all: &[(String, Vec<TrialResult>)]) -> String {
    let mut s = String::from("scenario,trial,seed,success,first_attempt_success,attempts,outcome,detected,plan_accepted,path_clear,returned_to_stance,fallen,motor_shutdowns,object_displacement_m,peak_coxa_ma,peak_coxat_ma,peak_femur_ma,peak_tibia_ma,peak_tarsus_ma,tip_error_max_m,tip_error_mean_m,failure\n");
    for (name, trials) in all {
        for (i, t) in trials.iter().enumerate() {
            let outcome = serde_json::to_value(&t.outcome)
                .ok()
                .and_then(|v| v.get("outcome").and_then(|o| o.as_str().map(str::to_owned)))
                .unwrap_or_default();
            let e = t.peak_effort_ma.map(|v| format!("{v:.1}")).join(",");
            let failure = t.failure.clone().unwrap_or_default().replace('"', "'");
            s += &format!(
                "{name},{},{},{},{},{},{outcome},{},{},{},{},{},{},{:.4},{e},{:.5},{:.5},\"{failure}\"\n",
                i + 1,
                t.seed,
                t.success,
                t.first_attempt_success,
                t.attempts,
                t.detected,
                t.plan_accepted.map(|b| b.to_string()).unwrap_or_default(),
                t.path_clear,
                t.returned_to_stance,
                t.fallen,
                t.motor_shutdowns,
                t.object_displacement_m,
                t.tip_error_max_m,
                t.tip_error_mean_m
            );
        }
    }
    s
}

/// The joint with the largest peak in a trial (the paper plots the coxa's for Objects 2 and 3).
fn effort_series(t: &TrialResult, joint: usize, label: &str) -> Option<Series> {
    let leg: LegId = t.traces.effort.first()?.1;
    let points = t.traces.effort.iter().filter(|e| e.1 == leg).map(|e| (e.0, e.2[joint])).collect();
    Some(Series { label: format!("{label} {leg} {}", JointId::ALL[joint]), points })
}

fn figures(out: &Path, all: &[(String, Vec<TrialResult>)], model: &RobotModel) -> anyhow::Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    let first = |name: &str| all.iter().find(|(n, _)| n == name).and_then(|(_, t)| t.first());
    // Figure 9: the effort of the joint that works hardest, Objects 2 and 3 on carpet.
    let mut joint = 0;
    let mut best = 0.0;
    for name in ["object2_carpet", "object3_carpet"] {
        if let Some(t) = first(name) {
            for j in 0..5 {
                if t.peak_effort_ma[j] > best {
                    best = t.peak_effort_ma[j];
                    joint = j;
                }
            }
        }
    }
    let series: Vec<Series> = [("object2_carpet", "Object 2"), ("object3_carpet", "Object 3")]
        .iter()
        .filter_map(|(n, l)| first(n).and_then(|t| effort_series(t, joint, l)))
        .collect();
    if !series.is_empty() {
        let thr = model.motor.overload_threshold_ma;
        let lines = [
            RefLine { label: format!("threshold +-{thr:.0} mA"), y: thr },
            RefLine { label: format!("-{thr:.0} mA"), y: -thr },
        ];
        let path = out.join("figure9_effort.png");
        draw_png(
            &path,
            &LinePlot {
                title: "Joint effort while pushing (first trial)",
                x_label: "time (s)",
                y_label: "effort (mA)",
                series: &series,
                ref_lines: &lines,
            },
        )?;
        written.push(path);
    }
    // Figure 12: tip tracking error, Objects 1 and 2.
    let series: Vec<Series> = [("object1_carpet", "Object 1"), ("object2_carpet", "Object 2")]
        .iter()
        .filter_map(|(n, l)| {
            first(n).map(|t| Series {
                label: (*l).to_string(),
                points: t.traces.tip_error.iter().map(|e| (e.0, e.2)).collect(),
            })
        })
        .filter(|s| !s.points.is_empty())
        .collect();
    if !series.is_empty() {
        let path = out.join("figure12_tip_error.png");
        draw_png(
            &path,
            &LinePlot {
                title: "Tip tracking error |desired - actual| (first trial)",
                x_label: "time (s)",
                y_label: "error (m)",
                series: &series,
                ref_lines: &[],
            },
        )?;
        written.push(path);
    }
    Ok(written)
}

/// One trial to run: which scenario (index into the names), its perturbed world and its seed.
struct TrialJob {
    scenario: usize,
    world: Scenario,
    seed: u64,
}

/// Runs `--trials` autonomous runs per scenario (each movable object's x, y and yaw jittered
/// uniformly within the `--jitter-*` bounds, trial `i` with camera seed `--seed + i`, as fast as
/// the simulator goes, `--jobs` at once), judges each as `agent sim` does, and writes `table.md`,
/// `table.csv`, `trials.csv` and the figures (`figure9_effort.png`, `figure12_tip_error.png`,
/// when their scenarios ran) into `--out`; prints the Markdown table (the rows as JSON with
/// `--json`). The perturbations are drawn in order before any trial runs, so the results do not
/// depend on how many run at once. Exit status 0 whatever the trials' outcomes (they are the
/// results); `--trials 0`, `--jobs 0`, a bad jitter, scenario or behaviour, or a file that cannot
/// be written is an error (the binary exits 2).
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    if args.trials == 0 {
        anyhow::bail!("--trials must be at least 1");
    }
    if args.jobs == Some(0) {
        anyhow::bail!("--jobs must be at least 1");
    }
    if !(args.jitter_m.is_finite() && args.jitter_m >= 0.0 && args.jitter_deg.is_finite() && args.jitter_deg >= 0.0) {
        anyhow::bail!("--jitter-m and --jitter-deg must be finite and not negative");
    }
    let model = RobotModel::bullet();
    let behaviour = Behaviour::resolve(&args.behaviour)?;
    let names: Vec<String> = if args.scenarios.is_empty() {
        DEFAULT_SCENARIOS.iter().map(|s| s.to_string()).collect()
    } else {
        args.scenarios.clone()
    };
    // Every trial is the loop `agent run` runs, autonomous, as fast as it goes.
    let mut config =
        AgentConfig { robot_id: super::sim::SIM_ROBOT_ID.into(), mode: Mode::Autonomous, ..AgentConfig::default() };
    config.robot.realtime = false;
    config.legipulation.behaviour = args.behaviour.clone();
    args.reach.apply(&mut config.legipulation);
    config.validate()?;
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let mut bases = Vec::new();
    let mut jobs = Vec::new();
    for (k, name) in names.iter().enumerate() {
        let base = Scenario::resolve(name)?;
        for i in 0..args.trials {
            let world = perturbed(base.clone(), &mut rng, args.jitter_m, args.jitter_deg.to_radians());
            jobs.push(TrialJob { scenario: k, world, seed: args.seed.wrapping_add(i as u64) });
        }
        bases.push(base);
    }
    let workers = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get))
        .min(jobs.len());
    let bar = indicatif::ProgressBar::new(jobs.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} trials, ETA {eta} {msg}")
            .map_err(|e| anyhow::anyhow!("progress bar: {e}"))?
            .progress_chars("=> "),
    );
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results: Vec<std::sync::Mutex<Option<anyhow::Result<TrialResult>>>> =
        jobs.iter().map(|_| std::sync::Mutex::new(None)).collect();
    let never = std::sync::atomic::AtomicBool::new(false);
    std::thread::scope(|scope| {
        for _ in 0..workers {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                let Some(job) = jobs.get(i) else { break };
                let base = &bases[job.scenario];
                let mut config = config.clone();
                config.robot.scenario = names[job.scenario].clone();
                config.robot.seed = job.seed;
                let setup = SimAttempt {
                    model: &model,
                    scenario: job.world.clone(),
                    seed: job.seed,
                    config,
                    behaviour: behaviour.clone(),
                    settle_s: super::sim::SETTLE_S,
                };
                let surface = format!("{:?}", base.surface).to_lowercase();
                let result = run_attempts(setup, Vec::new(), &mut Nobody, &never)
                    .map(|run| judge(&model, run, &base.name, &surface, job.seed, Corridor::MARGIN_M));
                if let Ok(t) = &result {
                    bar.println(format!(
                        "{} trial {}: {}{}",
                        names[job.scenario],
                        job.seed.wrapping_sub(args.seed) + 1,
                        if t.success { "success" } else { "failure" },
                        t.failure.as_ref().map(|f| format!(" ({f})")).unwrap_or_default()
                    ));
                }
                if let Ok(mut slot) = results[i].lock() {
                    *slot = Some(result);
                }
                bar.inc(1);
            });
        }
    });
    bar.finish_and_clear();
    let mut all: Vec<(String, Vec<TrialResult>)> = bases.iter().map(|b| (b.name.clone(), Vec::new())).collect();
    for (job, slot) in jobs.iter().zip(results) {
        let result = slot
            .into_inner()
            .map_err(|_| anyhow::anyhow!("a trial's worker panicked"))?
            .ok_or_else(|| anyhow::anyhow!("a trial did not run"))??;
        all[job.scenario].1.push(result);
    }
    let rows: Vec<ScenarioSummary> = all.iter().map(|(n, t)| summarise(n, t)).collect();
    std::fs::create_dir_all(&args.out).map_err(|e| anyhow::anyhow!("cannot create {}: {e}", args.out.display()))?;
    let md = markdown(&rows, &args, config.legipulation.max_attempts);
    let write = |name: &str, text: &str| -> anyhow::Result<()> {
        let p = args.out.join(name);
        std::fs::write(&p, text).map_err(|e| anyhow::anyhow!("cannot write {}: {e}", p.display()))
    };
    write("table.md", &md)?;
    write("table.csv", &csv_summary(&rows))?;
    write("trials.csv", &csv_trials(&all))?;
    let figs = figures(&args.out, &all, &model)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
    } else {
        print!("{md}");
        println!(
            "\nwritten: {}/table.md, table.csv, trials.csv{}",
            args.out.display(),
            figs.iter()
                .map(|p| format!(", {}", p.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default()))
                .collect::<String>()
        );
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_interval_matches_the_published_values() {
        // 18 of 20: [0.699, 0.972] (Wilson 1927; e.g. Newcombe 1998, Table I's method 3).
        let (lo, hi) = wilson_95(18, 20);
        assert!((lo - 0.6990).abs() < 5e-4 && (hi - 0.9721).abs() < 5e-4, "{lo} {hi}");
        // None and all of 20: the interval still has width, inside [0, 1].
        let (lo, hi) = wilson_95(0, 20);
        assert!(lo == 0.0 && (hi - 0.1611).abs() < 5e-4, "{lo} {hi}");
        let (lo, hi) = wilson_95(20, 20);
        assert!((lo - 0.8389).abs() < 5e-4 && hi == 1.0, "{lo} {hi}");
        assert_eq!(wilson_95(0, 0), (0.0, 1.0));
        assert_eq!(Rate::of(18, 20).to_string(), "18/20 [0.70, 0.97]");
    }
}
