//! The checked plan: what `agent plan` prints and what an operator approves. Positions are
//! in base_link unless a field says otherwise.

use crate::behaviour::{Join, OrientationSpec};
use crate::bezier::ThroughMethod;
use crate::target::ObstacleTarget;
use legi_core::{LegId, Pose};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// A checked plan: per leg the segments and the joint samples at the control rate, every
/// check's verdict and the predicted effort. Positions base_link unless named otherwise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Plan {
    /// The behaviour's name.
    pub behaviour: String,
    /// No check failed (warnings allowed).
    pub accepted: bool,
    /// Control period the samples are spaced by, s.
    pub time_delta: f64,
    /// Time of the last sample of the longest leg, s.
    pub duration: f64,
    /// The obstacle as given, base_footprint.
    pub target: Option<ObstacleTarget>,
    /// The key point the behaviour is built around, when it names one and a target was given.
    pub key_point: Option<KeyPointUsed>,
    /// One per moving leg, in leg order.
    pub legs: Vec<LegPlan>,
    /// Every check's verdict, the effort prediction's last.
    pub checks: Vec<Check>,
    /// Predicted peak efforts.
    pub effort: EffortPrediction,
    /// How the body is posed for the push (None: it stays in its neutral stance).
    #[serde(default)]
    pub posing: Option<crate::posing::Posing>,
}

/// The key point a plan is built around, in both frames.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct KeyPointUsed {
    /// Its number (the paper's, Figure 4).
    pub number: u32,
    /// Its name, e.g. "left back centre".
    pub name: String,
    /// Position, base_footprint, m.
    pub position_base_footprint: [f64; 3],
    /// Position, base_link, m (base_footprint less the body clearance in z).
    pub position_base_link: [f64; 3],
}

/// One leg's part of a plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct LegPlan {
    /// The leg.
    pub leg: LegId,
    /// Its segments in order.
    pub segments: Vec<SegmentPlan>,
    /// One per control tick from t = 0 (the start pose) to the end of the last segment.
    pub samples: Vec<Sample>,
    /// When intended contact with the obstacle begins, s (None: the leg never means to
    /// touch it).
    pub contact_time: Option<f64>,
}

/// One segment as planned: the curve built from the behaviour's points and its timing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SegmentPlan {
    /// The segment's name in the behaviour.
    pub name: String,
    /// The Bezier curve's order.
    pub order: usize,
    /// How the behaviour's inner points became control points.
    pub through: ThroughMethod,
    /// How it joins the previous segment.
    pub join: Join,
    /// What the tip's orientation does along it.
    pub orientation: OrientationSpec,
    /// Contact with the obstacle is intended on it.
    pub contact: bool,
    /// The Bezier control points actually used, P0..Pn.
    pub control_points: Vec<[f64; 3]>,
    /// The desired points the behaviour asked the curve to pass through (for `none`: the
    /// raw control points, which the curve need not touch).
    pub desired_points: Vec<DesiredPoint>,
    /// When it starts, s from the plan's start.
    pub start_time: f64,
    /// How long it takes, s (after any retiming).
    pub duration: f64,
    /// The duration was stretched to keep joint speeds within their limits.
    pub retimed: bool,
}

/// A point the behaviour asked a segment's curve to pass through, and how near it does.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct DesiredPoint {
    /// The point, base_link, m.
    pub position: [f64; 3],
    /// Curve parameter it is meant to be passed at.
    pub t: f64,
    /// |B(t) - desired|, m.
    pub residual: f64,
}

/// The leg at one control tick of the plan: the desired tip pose and the joints that reach it
/// (or the nearest they can).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Sample {
    /// s from the plan's start.
    pub time: f64,
    /// Index into the leg's segments (0 for the start sample).
    pub segment: usize,
    /// The desired tip pose (curve position, Slerp orientation).
    pub tip: Pose,
    /// Where the joints put the tip.
    pub reached: [f64; 3],
    /// Joint angles, coxa..tarsus, rad.
    pub joints: [f64; 5],
    /// |desired - reached| tip position, m.
    pub position_residual: f64,
    /// Angle between the desired and reached tip orientation (or tarsus axis), rad; 0 when free.
    pub orientation_residual: f64,
    /// The desired pose was out of reach; the joints are the nearest reachable pose.
    pub clamped: bool,
}

/// A check's verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum CheckStatus {
    /// The rule holds.
    Pass,
    /// Allowed, but the operator should know (e.g. clamped samples, predicted overload).
    Warn,
    /// The plan is not accepted.
    Fail,
}

/// One check of a plan (reachability, joint velocity, continuity, collisions, floor, contact,
/// predicted effort) and its verdict.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Check {
    /// The check, e.g. "collision_body" or "predicted_effort".
    pub name: String,
    /// The leg it is about; `None` for the whole plan.
    pub leg: Option<LegId>,
    /// Pass, warn or fail.
    pub status: CheckStatus,
    /// Samples that broke the rule.
    pub failures: usize,
    /// When the first failing sample is, s (`None` if none or not per sample).
    pub first_failure_time: Option<f64>,
    /// What was found, for people.
    pub detail: String,
}

/// Predicted efforts of the plan: static torques from gravity and the push through the motor
/// model, a lower bound on what the driver will show.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct EffortPrediction {
    /// The obstacle's mass it assumes, kg.
    pub object_mass_kg: f64,
    /// The obstacle-floor friction coefficient it assumes.
    pub friction_mu: f64,
    /// mu * m * g, N, applied against the sweep direction during intended contact.
    pub push_force_n: f64,
    /// The overload threshold it compares against, mA.
    pub threshold_ma: f64,
    /// One per moving leg.
    pub legs: Vec<LegEffort>,
}

/// One leg's predicted peak efforts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct LegEffort {
    /// The leg.
    pub leg: LegId,
    /// Peak |effort| per joint (coxa..tarsus), mA, from static torques through the motor
    /// model.
    pub peak_effort_ma: [f64; 5],
    /// When each peak occurs, s.
    pub peak_time: [f64; 5],
    /// Some joint's peak exceeds the threshold (the monitor would stop the motion).
    pub over_threshold: bool,
}

impl Plan {
    /// The plan of leg `leg`, if it moves.
    pub fn leg(&self, leg: LegId) -> Option<&LegPlan> {
        self.legs.iter().find(|l| l.leg == leg)
    }

    /// The checks that failed (the plan is accepted when there are none).
    pub fn failed_checks(&self) -> impl Iterator<Item = &Check> {
        self.checks.iter().filter(|c| c.status == CheckStatus::Fail)
    }

    /// Its checks with `part: ` before each detail, for a plan made of several (a posed or
    /// stepped plan's phases, a chain's strokes).
    pub(crate) fn checks_of_part<'a>(&'a self, part: &'a str) -> impl Iterator<Item = Check> + 'a {
        self.checks.iter().map(move |c| Check { detail: format!("{part}: {}", c.detail), ..c.clone() })
    }
}
