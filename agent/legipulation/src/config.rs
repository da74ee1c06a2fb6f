//! Planner settings, loadable from a TOML file (`agent plan --config`).

use crate::error::PlanError;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// How the planner samples, checks and predicts: the obstacle's expected mass and friction,
/// check margins, the per-sample IK settings, retiming and the effort threshold.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct PlanConfig {
    /// Expected obstacle mass, kg. Default 0.39: the paper's Object 2 (Table 1).
    pub object_mass_kg: f64,
    /// Expected friction coefficient between obstacle and floor. Default 0.5: our guess for
    /// cardboard on carpet (not measured; the paper gives none).
    pub friction_mu: f64,
    /// Clearance below which two shapes count as touching, m.
    pub collision_margin: f64,
    /// Accept samples whose pose is out of reach (clamped), as the paper does; if false
    /// they fail the plan.
    pub allow_clamped: bool,
    /// How far below the floor a reached tip may go before it fails, m.
    pub floor_tolerance: f64,
    /// IK per sample, warm-started from the previous sample.
    pub ik_max_iterations: usize,
    /// A sample within this distance of its desired position is reachable, m.
    pub ik_position_tolerance: f64,
    /// ... and within this angle of its desired tip axis, rad.
    pub ik_orientation_tolerance: f64,
    /// IK keeps iterating until a sample is within this fraction of the two tolerances above
    /// (default 0.1: ten times finer than "reachable" asks; legi-kinematics' own default is
    /// 0.01). Larger is faster near singular poses, where the last digits come slowly.
    pub ik_finish_fraction: f64,
    /// m of position error one rad of orientation error weighs as (trade-off when clamped).
    pub ik_orientation_weight: f64,
    /// Times a segment may be stretched to meet joint velocity limits.
    pub max_retime_passes: usize,
    /// |effort| threshold for the effort check, mA; default the motor model's.
    pub overload_threshold_ma: Option<f64>,
    /// A sample of a contact segment (from intended contact on) that misses its desired tip
    /// position by more than this fails the plan, m: the tip would not press on the obstacle
    /// where the push needs it (clamped samples elsewhere only warn, as the paper allows).
    pub contact_reach_tolerance_m: f64,
    /// Pose the body (shift and turn it over the planted feet) when a single-leg push is
    /// refused from the neutral stance. Off by default: on the Bullet proxy the standing legs'
    /// predicted efforts pass `posing_effort_fraction` of the threshold in every reaching pose.
    pub posing: bool,
    /// Walk (a wave gait, one foot in the air at a time) to a stand-off from which a refused
    /// single-leg push is accepted, push there, and walk back, when posing does not help.
    pub stepping: bool,
    /// Stepped pushes one plan may chain while the obstacle is predicted to stay in the path
    /// (1: one push per plan; see [`crate::strokes`]). Bounds the plan's length: a stroke with
    /// its walks takes 20-35 s.
    pub max_strokes: usize,
    /// Longest step of the gait, m (each foot moves at most this far per cycle).
    pub step_length_m: f64,
    /// Farthest stand-off the robot walks to, m from where it stands: bounds the search (each
    /// stand-off tried costs a plan of the push, about a millisecond, and the nearest that works
    /// is taken); 0.40 m is two thirds of the Bullet proxy's body length.
    pub stepping_max_distance_m: f64,
    /// Smallest stability margin a posed body keeps (centre of mass inside the support polygon
    /// of the standing feet), m.
    pub posing_margin_m: f64,
    /// A posed body's standing legs keep their predicted efforts below this share of the
    /// overload threshold (headroom for the push's reaction on the body and the servos'
    /// dynamics, which the static prediction leaves out).
    pub posing_effort_fraction: f64,
    /// Largest turn of a posed body, rad.
    pub posing_max_yaw_rad: f64,
    /// Largest sideways shift of a posed body, m.
    pub posing_max_shift_m: f64,
    /// The corridor's margin each side of the body, m (where `corridor_right:N` and
    /// `corridor_left:N` points lie); default the paper's 0.10.
    pub corridor_margin_m: f64,
}

impl Default for PlanConfig {
    fn default() -> Self {
        Self {
            object_mass_kg: 0.39,
            friction_mu: 0.5,
            collision_margin: 0.005,
            allow_clamped: true,
            floor_tolerance: 0.01,
            ik_max_iterations: 40,
            ik_position_tolerance: 1e-4,
            ik_orientation_tolerance: 1e-3,
            ik_finish_fraction: 0.1,
            ik_orientation_weight: 0.2,
            max_retime_passes: 2,
            overload_threshold_ma: None,
            contact_reach_tolerance_m: 0.01,
            posing: false,
            stepping: false,
            max_strokes: 1,
            step_length_m: 0.05,
            stepping_max_distance_m: 0.40,
            posing_margin_m: 0.03,
            posing_effort_fraction: 0.9,
            posing_max_yaw_rad: 0.6,
            posing_max_shift_m: 0.08,
            corridor_margin_m: crate::Corridor::MARGIN_M,
        }
    }
}

impl PlanConfig {
    /// Parses and checks a planner config file's text; keys left out take their defaults.
    pub fn from_toml_str(text: &str) -> Result<PlanConfig, PlanError> {
        let c: PlanConfig = toml::from_str(text).map_err(|e| PlanError::BadConfig(e.to_string()))?;
        c.validate()?;
        Ok(c)
    }

    /// Rejects values the planner cannot work with (negative or non-finite masses, margins and
    /// tolerances, zero iterations, a finish fraction outside (0, 1], a threshold that is not > 0).
    pub fn validate(&self) -> Result<(), PlanError> {
        let bad = |what: &str| Err(PlanError::BadConfig(what.to_string()));
        let nonneg = |v: f64| v.is_finite() && v >= 0.0;
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if !nonneg(self.object_mass_kg) {
            return bad("object_mass_kg must be finite and >= 0");
        }
        if !nonneg(self.friction_mu) {
            return bad("friction_mu must be finite and >= 0");
        }
        if !pos(self.contact_reach_tolerance_m) {
            return bad("contact_reach_tolerance_m must be finite and > 0");
        }
        if !(self.posing_effort_fraction.is_finite() && self.posing_effort_fraction > 0.0) {
            return bad("posing_effort_fraction must be finite and > 0");
        }
        if self.max_strokes == 0 {
            return bad("max_strokes must be >= 1");
        }
        if !(self.step_length_m.is_finite() && self.step_length_m > 0.0 && nonneg(self.stepping_max_distance_m)) {
            return bad("step_length_m must be finite and > 0, stepping_max_distance_m finite and >= 0");
        }
        if !nonneg(self.posing_margin_m) || !nonneg(self.posing_max_yaw_rad) || !nonneg(self.posing_max_shift_m) {
            return bad("posing_margin_m, posing_max_yaw_rad and posing_max_shift_m must be finite and >= 0");
        }
        if !nonneg(self.corridor_margin_m) {
            return bad("corridor_margin_m must be finite and >= 0");
        }
        if !nonneg(self.collision_margin) || !nonneg(self.floor_tolerance) {
            return bad("collision_margin and floor_tolerance must be finite and >= 0");
        }
        if self.ik_max_iterations == 0 || !pos(self.ik_position_tolerance) || !pos(self.ik_orientation_tolerance) {
            return bad("ik_max_iterations must be >= 1 and IK tolerances finite and > 0");
        }
        if !(self.ik_finish_fraction.is_finite() && self.ik_finish_fraction > 0.0 && self.ik_finish_fraction <= 1.0) {
            return bad("ik_finish_fraction must be in (0, 1]");
        }
        if !nonneg(self.ik_orientation_weight) {
            return bad("ik_orientation_weight must be finite and >= 0");
        }
        if let Some(t) = self.overload_threshold_ma {
            if !pos(t) {
                return bad("overload_threshold_ma must be finite and > 0");
            }
        }
        Ok(())
    }
}
