//! Predicted effort: static torques from gravity on the leg and the push the obstacle's
//! friction needs (mu * m * g against the sweep direction during intended contact), through
//! the motor model. Static only: accelerations and the motors' own friction are left out,
//! so this is a lower bound on what the driver will report.

use crate::config::PlanConfig;
use crate::plan::{Check, CheckStatus, EffortPrediction, LegEffort};
use crate::sampling::LegRun;
use legi_kinematics::{RobotModel, GRAVITY};
use nalgebra::Vector3;

pub(crate) fn predict(model: &RobotModel, config: &PlanConfig, runs: &[LegRun]) -> EffortPrediction {
    let push = config.friction_mu * config.object_mass_kg * -GRAVITY.z;
    let threshold = config.overload_threshold_ma.unwrap_or(model.motor.overload_threshold_ma);
    let legs = runs
        .iter()
        .map(|r| {
            let leg = model.leg(r.plan.leg);
            let mut peak = [0.0f64; 5];
            let mut when = [0.0f64; 5];
            for ((s, dir), frames) in r.plan.samples.iter().zip(&r.push_dir).zip(&r.frames) {
                // The obstacle resists the push: the force on the tip is against the sweep.
                let force = dir.map(|d| -d * push).unwrap_or_else(Vector3::zeros);
                let tau = leg.static_torques_at(frames, force, GRAVITY);
                for i in 0..5 {
                    let e = model.motor.effort_ma(tau[i]).abs();
                    if e > peak[i] {
                        peak[i] = e;
                        when[i] = s.time;
                    }
                }
            }
            LegEffort {
                leg: r.plan.leg,
                peak_effort_ma: peak,
                peak_time: when,
                over_threshold: peak.iter().any(|e| *e > threshold),
            }
        })
        .collect();
    EffortPrediction {
        object_mass_kg: config.object_mass_kg,
        friction_mu: config.friction_mu,
        push_force_n: push,
        threshold_ma: threshold,
        legs,
    }
}

pub(crate) fn check(e: &EffortPrediction) -> Check {
    let over: Vec<String> = e
        .legs
        .iter()
        .filter(|l| l.over_threshold)
        .map(|l| format!("{} peaks at {:.0} mA", l.leg, l.peak_effort_ma.iter().copied().fold(0.0, f64::max)))
        .collect();
    let peak = e.legs.iter().flat_map(|l| l.peak_effort_ma).fold(0.0, f64::max);
    Check {
        name: "predicted_effort".into(),
        leg: None,
        status: if over.is_empty() { CheckStatus::Pass } else { CheckStatus::Warn },
        failures: over.len(),
        first_failure_time: None,
        detail: if over.is_empty() {
            format!(
                "predicted peak {peak:.0} mA below the {:.0} mA threshold (push {:.2} N)",
                e.threshold_ma, e.push_force_n
            )
        } else {
            format!(
                "over the {:.0} mA threshold: {} (the overload monitor will stop the motion)",
                e.threshold_ma,
                over.join(", ")
            )
        },
    }
}
