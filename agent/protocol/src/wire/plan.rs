//! A checked plan as it travels: what an operator approves and a client may replay. Positions
//! are in base_link (REP-103: the body, x forward, y left, z up), m, unless a field says
//! otherwise; times are s from the plan's start; joint angles rad; efforts mA.

use legi_core::{BodyPose, KeyPoint, LegId, Pose};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// The whole checked plan: per leg its Bezier segments and sampled poses and joints, the
/// checks it passed or failed, and its predicted effort.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Plan {
    /// The behaviour planned, e.g. `push_aside_near`.
    pub behaviour: String,
    /// No check failed (warnings allowed).
    pub accepted: bool,
    /// Control period the samples are spaced by, s.
    pub time_delta: f64,
    /// Time of the last sample of the longest leg, s.
    pub duration: f64,
    /// The obstacle as given, base_footprint.
    pub target: Option<ObstacleTarget>,
    /// The key point the behaviour aims at, if it aims at one.
    pub key_point: Option<KeyPointUsed>,
    /// One per leg that moves.
    pub legs: Vec<LegPlan>,
    /// Every check run, passed or not.
    pub checks: Vec<Check>,
    /// Predicted joint effort while pushing.
    pub effort: EffortPrediction,
    /// How the body is posed over its planted feet for the push; absent when it stays in its
    /// neutral stance.
    #[serde(default)]
    pub posing: Option<Posing>,
}

/// The body posed for a push: the pose held while the leg works, the smallest stability
/// margin kept, and at every sample the body's pose and the standing legs' joints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Posing {
    /// The pose held during contact: shift (m) and turn (rad) from neutral, base_footprint axes.
    pub pose: BodyPose,
    /// Smallest static stability margin over the plan, m.
    pub min_margin_m: f64,
    /// The body's pose at each sample.
    pub body: Vec<BodyPose>,
    /// The standing legs' joints at each sample.
    pub support: Vec<SupportTrack>,
    /// The gait's steps when the plan walks to a stand-off and back; empty when the feet stay
    /// planted.
    #[serde(default)]
    pub steps: Vec<GaitStep>,
}

/// One foot's step of a walk; footholds in base_footprint where the robot stood when the plan
/// began.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct GaitStep {
    /// The leg that steps.
    pub leg: LegId,
    /// When it lifts, s from the plan's start.
    pub start_time: f64,
    /// How long the swing takes, s.
    pub duration: f64,
    /// Where the foot stood, x/y m.
    pub from: [f64; 2],
    /// Where it is put down, x/y m.
    pub to: [f64; 2],
}

/// One standing leg's joints while the body is posed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SupportTrack {
    /// The leg.
    pub leg: LegId,
    /// Joint angles at each sample, rad.
    pub joints: Vec<[f64; 5]>,
}

impl Plan {
    /// The checks that failed (what keeps the plan from being accepted).
    pub fn failed_checks(&self) -> impl Iterator<Item = &Check> {
        self.checks.iter().filter(|c| c.status == CheckStatus::Fail)
    }
}

/// An obstacle as a box on the floor, in base_footprint (origin on the floor under the body
/// centre, REP-103 axes).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ObstacleTarget {
    /// Box centre, m.
    pub centre: [f64; 3],
    /// (depth along its x, width along its y, height along z), m.
    pub extents: [f64; 3],
    /// Rotation of the box about z, rad (0: faces square to the robot). 0 when absent.
    #[serde(default)]
    pub yaw: f64,
    /// Key points, base_footprint; empty when absent.
    #[serde(default)]
    pub key_points: Vec<KeyPoint>,
}

/// The key point a plan aims at, in both frames.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct KeyPointUsed {
    /// 1-based: the paper's numbering (Figure 4) or the user's.
    pub number: u32,
    /// What the point is, e.g. "left centre".
    pub name: String,
    /// base_footprint, m.
    pub position_base_footprint: [f64; 3],
    /// base_link, m.
    pub position_base_link: [f64; 3],
}

/// What one leg does.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct LegPlan {
    /// The leg.
    pub leg: LegId,
    /// Its Bezier segments, in order.
    pub segments: Vec<SegmentPlan>,
    /// One per control tick from t = 0 (the start pose) to the end of the last segment.
    pub samples: Vec<Sample>,
    /// When intended contact with the obstacle begins, s (null: the leg never means to
    /// touch it).
    pub contact_time: Option<f64>,
}

/// One Bezier segment of a leg's tip trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SegmentPlan {
    /// The behaviour's name for it, e.g. `sweep`.
    pub name: String,
    /// Bezier order (control points - 1).
    pub order: usize,
    /// How the inner control points were found from the desired points.
    pub through: ThroughMethod,
    /// How it joins the previous segment.
    pub join: Join,
    /// What the tip's orientation does along it.
    pub orientation: OrientationSpec,
    /// The tip is meant to touch the obstacle along it.
    pub contact: bool,
    /// The Bezier control points actually used, P0..Pn.
    pub control_points: Vec<[f64; 3]>,
    /// The desired points the behaviour asked the curve to pass through (for `none`: the
    /// raw control points, which the curve need not touch).
    pub desired_points: Vec<DesiredPoint>,
    /// s from the plan's start.
    pub start_time: f64,
    /// s.
    pub duration: f64,
    /// The duration was stretched to keep joint speeds within their limits.
    pub retimed: bool,
}

/// A point a segment's curve is asked to pass through.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct DesiredPoint {
    /// base_link, m.
    pub position: [f64; 3],
    /// Curve parameter it is meant to be passed at.
    pub t: f64,
    /// |B(t) - desired|, m.
    pub residual: f64,
}

/// One control tick of one leg.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Sample {
    /// s from the plan's start.
    pub time: f64,
    /// Index into the leg's segments (0 for the start sample).
    pub segment: usize,
    /// The desired tip pose (curve position, Slerp orientation), base_link.
    pub tip: Pose,
    /// Where the joints put the tip, base_link, m.
    pub reached: [f64; 3],
    /// Joint angles coxa..tarsus, rad.
    pub joints: [f64; 5],
    /// |reached - desired|, m.
    pub position_residual: f64,
    /// Angle between the desired and the reached tip orientation (or tip axis), rad; 0 when
    /// the orientation is free.
    pub orientation_residual: f64,
    /// The desired pose was out of reach; the joints are the nearest reachable pose.
    pub clamped: bool,
}

/// How a check came out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum CheckStatus {
    /// Nothing broke the rule.
    Pass,
    /// Allowed, but the operator should know (e.g. clamped samples, predicted overload).
    Warn,
    /// The plan is not accepted.
    Fail,
}

/// One rule the plan was checked against (reach, joint limits and speeds, collisions, effort).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Check {
    /// The rule, e.g. `joint_limits`.
    pub name: String,
    /// The leg it concerns (null: the whole plan).
    pub leg: Option<LegId>,
    /// How it came out.
    pub status: CheckStatus,
    /// Samples that broke the rule.
    pub failures: usize,
    /// When the first did, s.
    pub first_failure_time: Option<f64>,
    /// One line for people.
    pub detail: String,
}

/// The joint effort the plan is predicted to need, from static torques through the motor model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct EffortPrediction {
    /// Assumed mass of the obstacle, kg.
    pub object_mass_kg: f64,
    /// Assumed friction coefficient between obstacle and floor.
    pub friction_mu: f64,
    /// mu * m * g, N, applied against the sweep direction during intended contact.
    pub push_force_n: f64,
    /// The overload monitor's threshold, mA.
    pub threshold_ma: f64,
    /// One per leg that moves.
    pub legs: Vec<LegEffort>,
}

/// One leg's predicted effort.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct LegEffort {
    /// The leg.
    pub leg: LegId,
    /// Peak |effort| per joint (coxa..tarsus), mA, from static torques through the motor
    /// model.
    pub peak_effort_ma: [f64; 5],
    /// When each peak occurs, s.
    pub peak_time: [f64; 5],
    /// Some joint's peak exceeds the threshold.
    pub over_threshold: bool,
}

/// How a segment's inner control points relate to the desired points it lists.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ThroughMethod {
    /// Lu, Tam, Kottege, equations 3 (quadratic) and 4 then 5 (cubic): exact for the
    /// quadratic, approximate for the cubic (equation 5 uses the already-modified P1, so the
    /// curve misses the first desired point).
    Paper,
    /// Solve the Bernstein system so the curve passes through every desired point at its
    /// parameter.
    Exact,
    /// The listed points are the control points themselves.
    None,
}

/// How a segment joins the previous one. Position continuity always holds (each segment
/// starts where the last ended).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Join {
    /// Position only.
    Position,
    /// Also match the velocity: P1 is set from the previous segment's end velocity and the
    /// first listed inner point is dropped; the other inner points are still fitted.
    Velocity,
}

/// What the tip's orientation does along a segment: Slerp from the orientation at the
/// segment's start to the desired one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum OrientationSpec {
    /// Tarsus normal to the ground (pointing down), as the paper keeps it.
    Down,
    /// Keep the orientation the segment starts with.
    Keep,
    /// Position only.
    Free,
}
