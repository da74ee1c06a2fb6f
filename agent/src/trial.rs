//! The paper's judgement of one simulated attempt (Section 3.2): the path is clear when no
//! object's footprint overlaps the corridor, and an overload handled with the leg back at
//! stance is a success too. Judged on the simulator's ground truth, not on what the robot saw.

use crate::control::AttemptOutcome;
use crate::control::{AttemptReport, Look};
use crate::local::{truly_clear, Judgement, SimRun, Traces};
use legi_core::{LegId, RobotIo};
use legi_kinematics::RobotModel;
use legi_legipulation::Corridor;
use serde::Serialize;

/// A leg whose tip ends this close to its stance is back at stance, m.
const STANCE_TOLERANCE_M: f64 = 0.01;

/// One trial as judged. The JSON of `agent sim --json`.
#[derive(Debug, Clone, Serialize)]
pub struct TrialResult {
    /// The scenario's name.
    pub scenario: String,
    /// The floor it stands on.
    pub surface: String,
    /// Seed of the camera noise.
    pub seed: u64,
    /// How the attempt ended (or why none began).
    pub outcome: AttemptOutcome,
    /// Perception found an obstacle in the frame the plan was made from (or the last frame).
    pub detected: bool,
    /// Whether the plan passed its checks; None when no plan was made.
    pub plan_accepted: Option<bool>,
    /// No object's footprint overlaps the corridor at the end (ground truth).
    pub path_clear: bool,
    /// Every manipulating leg ended within 1 cm of its stance.
    pub returned_to_stance: bool,
    /// Largest distance of a manipulating leg's tip from its stance at the end, m.
    pub stance_error_m: f64,
    /// The stability margin went negative.
    pub fallen: bool,
    /// Motors that shut themselves down.
    pub motor_shutdowns: usize,
    /// The paper's verdict at the end (within the attempts allowed).
    pub success: bool,
    /// The paper's verdict on the first attempt alone: the path clear right after it (ground
    /// truth), or its overload handled.
    pub first_attempt_success: bool,
    /// Pushes tried (re-plans after a second look included).
    pub attempts: usize,
    /// After each attempt: the robot's own look at the path beside the ground truth.
    pub judgements: Vec<Judgement>,
    /// Why it failed, when it did.
    pub failure: Option<String>,
    /// Peak |effort| per joint of the manipulating legs while they manipulate, mA.
    pub peak_effort_ma: [f64; 5],
    /// Largest tip tracking error |desired - actual| while manipulating, m.
    pub tip_error_max_m: f64,
    /// Mean tip tracking error while manipulating, m.
    pub tip_error_mean_m: f64,
    /// Largest distance an object's centre moved, m (xy).
    pub object_displacement_m: f64,
    /// Smallest static stability margin over the run, m.
    pub min_stability_margin_m: f64,
    /// Robot clock at the end, s.
    pub sim_time_s: f64,
    /// Control ticks of every attempt's motions (pushes and returns).
    pub mission_ticks: usize,
    /// The per-tick series the figures plot.
    #[serde(skip)]
    pub traces: Traces,
    /// The attempts as the loop reported them.
    #[serde(skip)]
    pub attempt_reports: Vec<AttemptReport>,
    /// The last perception frame the loop looked at.
    #[serde(skip)]
    pub look: Option<Look>,
}

impl TrialResult {
    /// One line for a log: success and why, or failure and why.
    pub fn verdict(&self) -> String {
        match &self.failure {
            None => format!("success: path {}", if self.path_clear { "clear" } else { "blocked, overload handled" }),
            Some(f) => format!("failure: {f}"),
        }
    }
}

/// Judges `run` of `scenario` (on `surface`, camera seed `seed`) with the corridor of `model`
/// and `corridor_margin_m` on each side.
pub fn judge(
    model: &RobotModel,
    run: SimRun,
    scenario: &str,
    surface: &str,
    seed: u64,
    corridor_margin_m: f64,
) -> TrialResult {
    let SimRun { robot, start_objects, outcome, attempts, judgements, look, traces, interrupted: _ } = run;
    let snapshot = robot.snapshot();
    let corridor = Corridor::for_model(model, corridor_margin_m);
    let path_clear = truly_clear(&robot, &corridor);
    let end_objects = robot.object_states();
    let displacement = start_objects
        .iter()
        .zip(&end_objects)
        .map(|(a, b)| {
            let (p, q) = (a.pose.translation, b.pose.translation);
            ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt()
        })
        .fold(0.0, f64::max);

    let plan = attempts.first().map(|a| &a.plan);
    let mut manipulating: Vec<LegId> = attempts.iter().flat_map(|a| a.plan.legs.iter().map(|l| l.leg)).collect();
    manipulating.sort();
    manipulating.dedup();
    let stance_error_m = manipulating
        .iter()
        .map(|leg| {
            let lm = model.leg(*leg);
            let stance = lm.fk(&lm.stance_joints()).translation.vector;
            (lm.fk(&robot.joint_positions(*leg)).translation.vector - stance).norm()
        })
        .fold(0.0, f64::max);
    let returned = stance_error_m < STANCE_TOLERANCE_M;
    // Over the ticks the legs were manipulating, as the paper's figures show them (the
    // standing phase before and after is the stance legs' business).
    let mut peak = [0.0f64; 5];
    for (_, _, e) in &traces.effort {
        for (p, v) in peak.iter_mut().zip(e) {
            *p = p.max(v.abs());
        }
    }
    let errs: Vec<f64> = traces.tip_error.iter().map(|e| e.2).collect();
    let tip_max = errs.iter().copied().fold(0.0, f64::max);
    let tip_mean = if errs.is_empty() { 0.0 } else { errs.iter().sum::<f64>() / errs.len() as f64 };
    let shutdowns = snapshot.shutdowns.len();
    let overloaded = matches!(outcome, AttemptOutcome::OverloadAborted { .. });
    // The paper's overload success is the pushing leg's motors meeting a heavy obstacle; a
    // standing leg overloaded under a posed body is the robot's own failure.
    let standing_overload =
        matches!(&outcome, AttemptOutcome::OverloadAborted { leg, .. } if !manipulating.contains(leg));
    let failure = if shutdowns > 0 {
        Some(format!("{shutdowns} motor(s) shut down"))
    } else if snapshot.fallen {
        Some("the robot tipped over (stability margin < 0)".to_string())
    } else if standing_overload {
        Some("a standing leg's motor passed the overload threshold under the posed body".to_string())
    } else if overloaded && returned {
        None
    } else if overloaded {
        Some("overload detected but the leg did not get back to stance".to_string())
    } else if !path_clear {
        Some(match &outcome {
            AttemptOutcome::NothingToManipulate { reason } => {
                format!("nothing detected ({reason}) and the path is blocked")
            }
            AttemptOutcome::OutsideThePath => {
                "the robot saw the obstacle outside its path, but it blocks it".to_string()
            }
            AttemptOutcome::PlanRejected { failed } => format!("plan rejected: {}", failed.join("; ")),
            AttemptOutcome::NotApproved => "plan not approved".to_string(),
            AttemptOutcome::Stopped { reason } => format!("stopped ({reason}) with the path still blocked"),
            AttemptOutcome::Fault { detail } => format!("robot fault ({detail}) with the path still blocked"),
            _ => "the object still blocks the path".to_string(),
        })
    } else {
        None
    };
    let first_clear = match attempts.first().map(|a| &a.outcome) {
        Some(AttemptOutcome::OverloadAborted { leg, .. }) => returned && manipulating.contains(leg),
        Some(_) => judgements.iter().find(|j| j.after_attempt == 1).map_or(path_clear, |j| j.truly_clear),
        None => path_clear,
    };
    let detected = match (attempts.first(), &look) {
        (Some(a), _) => a.look.outcome.is_ok(),
        (None, Some(l)) => l.report.outcome.is_ok(),
        (None, None) => false,
    };
    TrialResult {
        scenario: scenario.to_string(),
        surface: surface.to_string(),
        seed,
        detected,
        plan_accepted: plan.map(|p| p.accepted),
        outcome,
        path_clear,
        returned_to_stance: returned,
        stance_error_m,
        fallen: snapshot.fallen,
        motor_shutdowns: shutdowns,
        first_attempt_success: failure.is_none() && first_clear,
        success: failure.is_none(),
        failure,
        attempts: attempts.len(),
        judgements,
        peak_effort_ma: peak,
        tip_error_max_m: tip_max,
        tip_error_mean_m: tip_mean,
        object_displacement_m: displacement,
        min_stability_margin_m: snapshot.min_margin_m,
        sim_time_s: robot.time(),
        mission_ticks: attempts.iter().map(AttemptReport::motion_ticks).sum(),
        traces,
        attempt_reports: attempts,
        look,
    }
}
