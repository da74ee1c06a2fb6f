//! Stepping: when the leg cannot reach from its stance and posing does not help, the robot
//! walks to a stand-off from which the push is accepted, pushes, brings the leg back to stance
//! and walks back to where it stood. Planned as one motion:
//!
//! 1. a wave gait to the stand-off: cycle after cycle, each foot in turn (rear to front, right
//!    side then left, one foot in the air at a time) steps to its stance under the next body
//!    pose, then the body shifts over the six planted feet;
//! 2. the behaviour planned from the stand-off with every leg in stance (the obstacle seen from
//!    there; the corridor stays the robot's path from where it started);
//! 3. the leg back to stance; 4. the gait back.
//!
//! Every sample of a walk is checked: each foot reached with the tip down within the joint
//! limits, planted feet where they were placed, the centre of mass at least `posing_margin_m`
//! inside the support polygon of the feet on the floor, every leg's links clear of the other
//! legs' and of the body, footholds and swinging feet clear of the obstacle's footprint (before the push; its swept footprint after it). The stand-off is the
//! nearest on a grid toward the push's side from which the push passes every check: the leg's
//! workspace, as the checks measure it, decides how far the robot walks.

use crate::behaviour::{Behaviour, LegSelector};
use crate::collision::leg_meets;
use crate::error::PlanError;
use crate::plan::{Check, CheckStatus, KeyPointUsed, LegPlan, Plan, Sample, SegmentPlan};
use crate::planner::{Planner, StartJoints};
use crate::posing::{
    ease, margin, pose_isometry, standing_effort_by_leg, target_seen_from, Builder, Posing, SupportTrack,
};
use crate::target::ObstacleTarget;
use legi_core::{BodyPose, LegId, Pose, JOINTS_PER_LEG, LEG_COUNT};
use legi_kinematics::support::{convex_hull, signed_margin};
use legi_kinematics::{IkOptions, RobotModel, TipTarget};
use nalgebra::{Point3, Vector3};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

const N: usize = JOINTS_PER_LEG;
/// How high a swinging foot lifts, m.
const SWING_HEIGHT_M: f64 = 0.04;
/// How long one foot's swing takes, s.
const SWING_S: f64 = 0.5;
/// How long the body's shift over six feet takes each cycle, s.
const SHIFT_S: f64 = 0.6;
/// A tarsus tip's radius, m (as the checks').
const FOOT_RADIUS_M: f64 = 0.012;
/// A planted foot may drift this far from where it was placed (IK tolerance), m.
const PLANTED_TOLERANCE_M: f64 = 1e-3;
/// Where a foot may be put instead of its stance when that is not safe, m along the body's x,
/// in the order tried.
const FOOTHOLD_SHIFTS_M: [f64; 7] = [0.0, -0.04, -0.08, -0.12, -0.16, 0.04, 0.08];
/// The wave gait's order: rear to front on the right, then on the left.
const WAVE: [LegId; LEG_COUNT] = [LegId::CR, LegId::BR, LegId::AR, LegId::CL, LegId::BL, LegId::AL];

/// One foot's step of a walk: lifted at `start_time`, put down `duration` later. Footholds in
/// base_footprint where the robot stood when the plan began, m.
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

/// A walk sampled at the control rate: the body's pose and every leg's joints at each sample
/// (the first is where it starts), the steps, and the smallest stability margin.
#[derive(Debug, Clone)]
pub struct Walk {
    /// The body's pose at each sample.
    pub body: Vec<BodyPose>,
    /// Every leg's joints at each sample, rad.
    pub joints: Vec<[[f64; N]; LEG_COUNT]>,
    /// The steps, times from the walk's first sample.
    pub steps: Vec<GaitStep>,
    /// Smallest stability margin over the walk, m.
    pub min_margin_m: f64,
}

/// Why a walk cannot be planned, for the refusal's detail.
#[derive(Debug, Clone, PartialEq)]
pub enum WalkError {
    /// A foot cannot be reached with the tip down within the joint limits.
    Unreachable(LegId),
    /// The centre of mass would come closer than the margin to the support polygon's edge.
    Unstable(LegId, f64),
    /// A foothold or a swinging foot would meet the obstacle.
    Obstacle(LegId),
    /// A standing leg's motor (first) would pass the effort limit, mA, while a leg (second)
    /// is lifted or the body shifts.
    Loaded(LegId, f64, LegId),
    /// A leg's links would come within the clearance of another leg's (or, `None`, of the body).
    Collision(LegId, Option<LegId>),
}

impl std::fmt::Display for WalkError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            WalkError::Unreachable(l) => write!(f, "{l}'s foot out of reach"),
            WalkError::Unstable(l, m) => write!(f, "stability margin {m:.3} m while {l} steps"),
            WalkError::Obstacle(l) => write!(f, "{l}'s foot would meet the obstacle"),
            WalkError::Loaded(l, e, w) => write!(f, "{l}'s motor at {e:.0} mA while {w} steps"),
            WalkError::Collision(l, Some(o)) => write!(f, "{l}'s links would meet {o}'s"),
            WalkError::Collision(l, None) => write!(f, "{l}'s links would meet the body"),
        }
    }
}

/// What a walk keeps to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WalkLimits {
    /// Longest move of the body per cycle, m (a foot moves as far).
    pub step_m: f64,
    /// Smallest stability margin, m.
    pub margin_m: f64,
    /// Clearance of feet from the obstacles' footprints, beyond the tip's radius, m.
    pub clearance_m: f64,
    /// Largest predicted |effort| of a standing leg's motor, mA.
    pub effort_ma: f64,
}

impl WalkLimits {
    /// The limits a planner's config sets: its step length, posing margin and collision margin,
    /// and the overload threshold (the monitor would stop a walk past it).
    pub fn from_config(model: &RobotModel, cfg: &crate::config::PlanConfig) -> Self {
        WalkLimits {
            step_m: cfg.step_length_m,
            margin_m: cfg.posing_margin_m,
            clearance_m: cfg.collision_margin,
            effort_ma: cfg.overload_threshold_ma.unwrap_or(model.motor.overload_threshold_ma),
        }
    }
}

/// A statically stable wave gait for `model` from body pose `from` to `to` (neutral
/// base_link; yaw kept), starting with the legs at `q0` and their feet on the floor. Each cycle
/// moves the body at most `limits.step_m`: the trailing side's feet step first (toward the
/// body), the body shifts over six feet, then the leading side's feet step out to their stance,
/// so no foot is ever farther out than its stance (on the Bullet proxy a front leg's femur
/// passes the overload threshold with its foot 3 cm out while the other front leg is lifted).
/// Feet keep the tip's radius plus `limits.clearance_m` clear of every polygon in `avoid`
/// (base_footprint x/y).
pub fn walk(
    model: &RobotModel,
    from: BodyPose,
    to: BodyPose,
    q0: &[[f64; N]; LEG_COUNT],
    limits: &WalkLimits,
    avoid: &[Vec<[f64; 2]>],
) -> Result<Walk, WalkError> {
    let dt = model.time_delta;
    let ik = IkOptions { max_iterations: 60, ..IkOptions::default() };
    let from_iso = pose_isometry(&from);
    let feet: [Vector3<f64>; LEG_COUNT] = std::array::from_fn(|i| {
        (from_iso * Point3::from(model.leg(LegId::ALL[i]).fk(&q0[i]).translation.vector)).coords
    });
    let hulls: Vec<Vec<[f64; 2]>> = avoid.iter().map(|p| convex_hull(p)).collect();
    let mut g = Gait {
        model,
        ik,
        limits: *limits,
        hulls,
        feet,
        q: *q0,
        out: Walk { body: vec![from], joints: vec![*q0], steps: Vec::new(), min_margin_m: f64::INFINITY },
    };
    let d = [to.x - from.x, to.y - from.y];
    let cycles = (d[0].hypot(d[1]) / limits.step_m).ceil().max(1.0) as usize;
    // Walking right, the left legs trail; walking straight, the left side goes first.
    let left_trails = d[1] <= 0.0;
    let (trailing, leading): (Vec<LegId>, Vec<LegId>) =
        WAVE.iter().partition(|l| l.name().ends_with('L') == left_trails);
    let swing_ticks = (SWING_S / dt).ceil() as usize;
    let shift_ticks = (SHIFT_S / dt).ceil() as usize;
    for c in 1..=cycles {
        let prev = from.lerp(&to, (c - 1) as f64 / cycles as f64);
        let next = from.lerp(&to, c as f64 / cycles as f64);
        for leg in &trailing {
            g.step(*leg, &prev, &next, swing_ticks)?;
        }
        g.shift(&prev, &next, shift_ticks)?;
        for leg in &leading {
            g.step(*leg, &next, &next, swing_ticks)?;
        }
    }
    Ok(g.out)
}

/// How a swinging foot goes from where it lifts to where it is put down.
#[derive(Debug, Clone, Copy, PartialEq)]
enum SwingPath {
    /// Straight there.
    Direct,
    /// Along the body's x first, then sideways (around an obstacle's corner).
    AlongFirst,
    /// Sideways first, then along the body's x.
    SidewaysFirst,
}

impl SwingPath {
    const ALL: [SwingPath; 3] = [SwingPath::Direct, SwingPath::AlongFirst, SwingPath::SidewaysFirst];

    /// Where the foot is (before the lift's height) a share `s` of the way, eased.
    fn at(self, lift: Vector3<f64>, put: Vector3<f64>, axis: &Vector3<f64>, s: f64) -> Vector3<f64> {
        let d = put - lift;
        let along = axis * d.dot(axis);
        let sideways = d - along;
        let (first, second) = match self {
            SwingPath::Direct => return lift + d * ease(s),
            SwingPath::AlongFirst => (along, sideways),
            SwingPath::SidewaysFirst => (sideways, along),
        };
        lift + first * ease(2.0 * s) + second * ease(2.0 * s - 1.0)
    }
}

/// A walk being sampled.
struct Gait<'m> {
    model: &'m RobotModel,
    ik: IkOptions,
    limits: WalkLimits,
    hulls: Vec<Vec<[f64; 2]>>,
    /// Where each foot stands, neutral base_link.
    feet: [Vector3<f64>; LEG_COUNT],
    q: [[f64; N]; LEG_COUNT],
    out: Walk,
}

impl Gait<'_> {
    fn clear_of_obstacle(&self, p: &Vector3<f64>) -> bool {
        let keep_off = FOOT_RADIUS_M + self.limits.clearance_m;
        self.hulls.iter().all(|h| signed_margin(h, [p.x, p.y]) < -keep_off)
    }

    fn solve(&self, leg: LegId, body: &BodyPose, p: &Vector3<f64>) -> Result<[f64; N], WalkError> {
        let lm = self.model.leg(leg);
        let local = pose_isometry(body).inverse() * Point3::from(*p);
        let seed = self.q[leg.index()];
        let sol =
            lm.ik(&TipTarget::pointing_down(local.coords), &seed, &self.ik).map_err(|_| WalkError::Unreachable(leg))?;
        if sol.position_residual < PLANTED_TOLERANCE_M && sol.orientation_residual < 1e-2 && lm.within_limits(&sol.q) {
            Ok(sol.q)
        } else {
            Err(WalkError::Unreachable(leg))
        }
    }

    /// Stability, the standing motors and the legs' clearance at one sample, then the sample
    /// kept. Only the lifted leg moves relative to the body while a foot swings; every leg does
    /// while the body shifts or a foot is put down.
    fn keep(&mut self, body: BodyPose, lifted: Option<LegId>) -> Result<(), WalkError> {
        let support: Vec<(LegId, Vector3<f64>)> =
            LegId::ALL.iter().filter(|l| Some(**l) != lifted).map(|l| (*l, self.feet[l.index()])).collect();
        let m = margin(self.model, &body, &self.q, &support);
        self.out.min_margin_m = self.out.min_margin_m.min(m);
        let who = lifted.unwrap_or(LegId::AL);
        if m < self.limits.margin_m {
            return Err(WalkError::Unstable(who, m));
        }
        if let Some((leg, e)) = standing_effort_by_leg(self.model, &body, &self.q, &support)
            .into_iter()
            .find(|(_, e)| *e > self.limits.effort_ma)
        {
            return Err(WalkError::Loaded(leg, e, who));
        }
        let one;
        let moving: &[LegId] = match lifted {
            Some(l) => {
                one = [l];
                &one
            }
            None => &LegId::ALL,
        };
        if let Some((leg, other)) = leg_meets(self.model, &self.q, moving, self.limits.clearance_m) {
            return Err(WalkError::Collision(leg, other));
        }
        self.out.body.push(body);
        self.out.joints.push(self.q);
        Ok(())
    }

    /// One foot from where it stands to its stance under `target_body`, the body at `body`; when
    /// that foothold (or the swing to it) is not safe, the nearest safe one along the body's x
    /// (behind first: a box pushed aside from under the body's front sits where a front foot
    /// stands). The foot stays there until its next step.
    fn step(&mut self, leg: LegId, body: &BodyPose, target_body: &BodyPose, ticks: usize) -> Result<(), WalkError> {
        let nominal = (pose_isometry(target_body) * Point3::from(self.model.leg(leg).stance_tip)).coords;
        let axis = pose_isometry(target_body) * Vector3::x();
        let mut first_error = None;
        for (dx, path) in FOOTHOLD_SHIFTS_M.iter().flat_map(|dx| SwingPath::ALL.map(|p| (*dx, p))) {
            let put = nominal + axis * dx;
            let (q, feet, n, steps) = (self.q, self.feet, self.out.body.len(), self.out.steps.len());
            match self.swing(leg, body, put, path, &axis, ticks) {
                Ok(()) => return Ok(()),
                Err(e) => {
                    // Back to before this try.
                    self.q = q;
                    self.feet = feet;
                    self.out.body.truncate(n);
                    self.out.joints.truncate(n);
                    self.out.steps.truncate(steps);
                    first_error.get_or_insert(e);
                }
            }
        }
        Err(first_error.unwrap_or(WalkError::Unreachable(leg)))
    }

    /// One foot's swing to `put`, the body at `body`.
    #[allow(clippy::too_many_arguments)]
    fn swing(
        &mut self,
        leg: LegId,
        body: &BodyPose,
        put: Vector3<f64>,
        path: SwingPath,
        axis: &Vector3<f64>,
        ticks: usize,
    ) -> Result<(), WalkError> {
        let i = leg.index();
        let lift = self.feet[i];
        if (put - lift).norm() < 1e-6 {
            return Ok(());
        }
        if !self.clear_of_obstacle(&put) {
            return Err(WalkError::Obstacle(leg));
        }
        let t_lift = (self.out.body.len() - 1) as f64 * self.model.time_delta;
        for k in 1..=ticks {
            let s = k as f64 / ticks as f64;
            let mut p = path.at(lift, put, axis, s);
            p.z += SWING_HEIGHT_M * (std::f64::consts::PI * s).sin();
            if !self.clear_of_obstacle(&p) {
                return Err(WalkError::Obstacle(leg));
            }
            self.q[i] = self.solve(leg, body, &p)?;
            // The last sample puts the foot down: it stands again.
            self.keep(*body, (k < ticks).then_some(leg))?;
        }
        self.feet[i] = put;
        self.out.steps.push(GaitStep {
            leg,
            start_time: t_lift,
            duration: ticks as f64 * self.model.time_delta,
            from: [lift.x, lift.y],
            to: [put.x, put.y],
        });
        Ok(())
    }

    /// The body from `a` to `b` over six planted feet.
    fn shift(&mut self, a: &BodyPose, b: &BodyPose, ticks: usize) -> Result<(), WalkError> {
        for k in 1..=ticks {
            let p = a.lerp(b, ease(k as f64 / ticks as f64));
            for leg in LegId::ALL {
                self.q[leg.index()] = self.solve(leg, &p, &self.feet[leg.index()])?;
            }
            self.keep(p, None)?;
        }
        Ok(())
    }
}

/// Stand-offs toward the side the leg pushes to, nearest first (where the robot stands is not
/// one of them).
fn standoffs(leg: LegId, max_m: f64) -> Vec<BodyPose> {
    // A left leg pushes to the right: the robot walks right (and forward or back) to follow
    // the obstacle; a right leg the mirror image.
    let side = if leg.name().ends_with('L') { -1.0 } else { 1.0 };
    let mut out = Vec::new();
    let n = (max_m / 0.02).ceil() as i32;
    for iy in 0..=n {
        for x in [0.0, 0.05, 0.10, -0.05] {
            let pose = BodyPose { x, y: side * 0.02 * f64::from(iy), yaw: 0.0 };
            if pose != BodyPose::NEUTRAL && pose.x.hypot(pose.y) <= max_m + 1e-9 {
                out.push(pose);
            }
        }
    }
    out.sort_by(|a, b| a.x.hypot(a.y).total_cmp(&b.x.hypot(b.y)));
    out
}

/// Leg `leg`'s samples of a walk: the tip where its joints put it.
fn walk_samples(model: &RobotModel, leg: LegId, w: &Walk) -> Vec<Sample> {
    let lm = model.leg(leg);
    w.joints
        .iter()
        .enumerate()
        .map(|(k, q)| {
            let fk = lm.fk(&q[leg.index()]);
            let t = fk.translation.vector;
            Sample {
                time: k as f64 * model.time_delta,
                segment: 0,
                tip: Pose::from_isometry(&fk),
                reached: [t.x, t.y, t.z],
                joints: q[leg.index()],
                position_residual: 0.0,
                orientation_residual: 0.0,
                clamped: false,
            }
        })
        .collect()
}

impl Builder {
    /// Appends a walk: the moving leg steps with the others, the body follows the gait.
    fn walk(&mut self, name: &str, model: &RobotModel, leg: LegId, w: &Walk) -> Vec<GaitStep> {
        let skip = usize::from(!self.samples.is_empty());
        let t0 = self.samples.last().map_or(0.0, |s| s.time + self.dt) - skip as f64 * self.dt;
        let seg = self.segments.len();
        let samples = walk_samples(model, leg, w);
        self.segments.push(SegmentPlan {
            name: name.into(),
            order: 0,
            through: crate::bezier::ThroughMethod::Exact,
            join: crate::behaviour::Join::Position,
            orientation: crate::behaviour::OrientationSpec::Down,
            contact: false,
            control_points: samples.iter().map(|s| s.reached).take(1).collect(),
            desired_points: Vec::new(),
            // From where the previous phase ended (or 0) to the walk's last sample.
            start_time: t0,
            duration: w.body.len().saturating_sub(1) as f64 * self.dt,
            retimed: false,
        });
        let standing: Vec<LegId> = LegId::ALL.iter().copied().filter(|l| *l != leg).collect();
        for (k, s) in samples.into_iter().enumerate().skip(skip) {
            self.samples.push(Sample { time: t0 + s.time, segment: seg, ..s });
            self.body.push(w.body[k]);
            for (track, l) in self.support.iter_mut().zip(&standing) {
                track.push(w.joints[k][l.index()]);
            }
        }
        w.steps.iter().map(|st| GaitStep { start_time: t0 + st.start_time, ..st.clone() }).collect()
    }
}

impl Planner<'_> {
    /// The stepped version of a refused single-leg push, or None when stepping does not apply
    /// (another shape of behaviour, a foot off the floor). `Err` only for bad input.
    pub(crate) fn plan_stepped(
        &self,
        behaviour: &Behaviour,
        target: &ObstacleTarget,
        start: &StartJoints,
    ) -> Result<Option<Result<Plan, Check>>, PlanError> {
        let cfg = self.config();
        let model = self.model();
        let [lb] = behaviour.legs.as_slice() else { return Ok(None) };
        let LegSelector::Leg(leg) = lb.leg else { return Ok(None) };
        let stance = StartJoints::stance(model);
        // The walk starts from where the feet stand (a foot an earlier walk put off its stance
        // included); every one must be on the floor.
        let on_floor = LegId::ALL.iter().all(|l| {
            let lm = model.leg(*l);
            (lm.fk(&start.get(*l)).translation.vector.z - lm.stance_tip.z).abs() < 5e-3
        });
        if !on_floor {
            return Ok(None);
        }
        let q_start: [[f64; N]; LEG_COUNT] = std::array::from_fn(|i| start.get(LegId::ALL[i]));
        let q_stance: [[f64; N]; LEG_COUNT] = std::array::from_fn(|i| stance.get(LegId::ALL[i]));
        let before = vec![crate::corridor::footprint(target).to_vec()];
        let limits = WalkLimits::from_config(model, cfg);
        let (mut tried, mut refused, mut no_walk) = (0usize, 0usize, 0usize);
        let mut last_walk_error = None;
        for pose in standoffs(leg, cfg.stepping_max_distance_m) {
            tried += 1;
            let seen = target_seen_from(target, &pose);
            let push = self.plan_neutral(behaviour, Some(&seen), &stance, &pose)?;
            if !push.accepted {
                refused += 1;
                continue;
            }
            let there = match walk(model, BodyPose::NEUTRAL, pose, &q_start, &limits, &before) {
                Ok(w) => w,
                Err(e) => {
                    no_walk += 1;
                    last_walk_error = Some(e);
                    continue;
                }
            };
            // Where the walk left the feet (one may stand off its stance): the push from there.
            let Some(q_there) = there.joints.last().copied() else { continue };
            let mut at_standoff = stance;
            for l in LegId::ALL {
                at_standoff.set(l, q_there[l.index()]);
            }
            let push = if at_standoff == stance {
                push
            } else {
                let p = self.plan_neutral(behaviour, Some(&seen), &at_standoff, &pose)?;
                if !p.accepted {
                    refused += 1;
                    continue;
                }
                p
            };
            let Some(lp) = push.leg(leg) else { continue };
            let Some(q_end) = lp.samples.last().map(|s| s.joints) else { continue };
            let mut at_end = at_standoff;
            at_end.set(leg, q_end);
            let back = self.plan_from(&Behaviour::builtin("return_to_stance")?, None, &at_end, &[leg])?;
            if !back.accepted {
                refused += 1;
                continue;
            }
            let mut q_home = q_there;
            q_home[leg.index()] =
                back.leg(leg).and_then(|l| l.samples.last()).map_or(q_stance[leg.index()], |s| s.joints);
            // Walking back, the obstacle is somewhere along its push: the feet keep off the
            // whole swept footprint, where it stood and where the push leaves it.
            let mut swept = before[0].clone();
            if let Some(moved) = crate::strokes::pushed_from(lp, target, &pose) {
                swept.extend(crate::corridor::footprint(&moved));
            }
            let home = match walk(model, pose, BodyPose::NEUTRAL, &q_home, &limits, &[swept]) {
                Ok(w) => w,
                Err(e) => {
                    no_walk += 1;
                    last_walk_error = Some(e);
                    continue;
                }
            };
            return Ok(Some(Ok(compose(model, behaviour, target, leg, [&there, &home], [&push, &back], pose))));
        }
        Ok(Some(Err(Check {
            name: "stepping".into(),
            leg: Some(leg),
            status: CheckStatus::Fail,
            failures: tried,
            first_failure_time: None,
            detail: format!(
                "no stand-off within {:.2} m lets the push pass its checks: of {tried} tried, the push is refused from {refused}, the walk to or from {no_walk} is not safe{}",
                cfg.stepping_max_distance_m,
                last_walk_error.map(|e| format!(" (last: {e})")).unwrap_or_default()
            ),
        })))
    }
}

/// The stepped plan: walk there, push, leg back to stance, walk back.
fn compose(
    model: &RobotModel,
    behaviour: &Behaviour,
    target: &ObstacleTarget,
    leg: LegId,
    [there, home]: [&Walk; 2],
    [push, back]: [&Plan; 2],
    pose: BodyPose,
) -> Plan {
    let dt = model.time_delta;
    let standing: Vec<LegId> = LegId::ALL.iter().copied().filter(|l| *l != leg).collect();
    let at_standoff = there
        .joints
        .last()
        .copied()
        .unwrap_or_else(|| std::array::from_fn(|i| model.leg(LegId::ALL[i]).stance_joints()));
    let stance_support: Vec<[f64; N]> = standing.iter().map(|l| at_standoff[l.index()]).collect();
    let mut b = Builder::new(dt, standing.len());
    let (Some(lp), Some(lb)) = (push.leg(leg), back.leg(leg)) else { return push.clone() };
    let mut steps = b.walk("walk_to_standoff", model, leg, there);
    b.phase(lp, pose, &stance_support);
    b.phase(lb, pose, &stance_support);
    steps.extend(b.walk("walk_back", model, leg, home));
    let mut checks: Vec<Check> = Vec::new();
    for (phase, p) in [("from the stand-off", push), ("return", back)] {
        checks.extend(p.checks_of_part(phase));
    }
    let min_margin = there.min_margin_m.min(home.min_margin_m);
    checks.push(Check {
        name: "stepping".into(),
        leg: Some(leg),
        status: CheckStatus::Pass,
        failures: 0,
        first_failure_time: None,
        detail: format!(
            "walks {:.2} m to a stand-off at ({:.3} m, {:.3} m) and back in {} steps, feet clear of the obstacle, stability margin at least {min_margin:.3} m",
            pose.x.hypot(pose.y),
            pose.x,
            pose.y,
            steps.len()
        ),
    });
    // The key point as the push used it (seen from the stand-off), put back in the start frame.
    let iso = pose_isometry(&pose);
    let key_point = push.key_point.clone().map(|k| {
        let f = iso * Point3::from(k.position_base_footprint);
        let l = iso * Point3::from(k.position_base_link);
        KeyPointUsed { position_base_footprint: [f.x, f.y, f.z], position_base_link: [l.x, l.y, l.z], ..k }
    });
    let support = standing.iter().zip(b.support).map(|(l, joints)| SupportTrack { leg: *l, joints }).collect();
    Plan {
        behaviour: behaviour.name.clone(),
        accepted: true,
        time_delta: dt,
        duration: b.samples.last().map_or(0.0, |s| s.time),
        target: Some(target.clone()),
        key_point,
        legs: vec![LegPlan { leg, segments: b.segments, samples: b.samples, contact_time: b.contact_time }],
        checks,
        effort: push.effort.clone(),
        posing: Some(Posing { pose, min_margin_m: min_margin, body: b.body, support, steps }),
    }
}

impl Planner<'_> {
    /// The way back from a stand-off, wherever a stepped push stopped: the legs off the floor
    /// back to stance under the body where it stands, then the gait back to where the robot
    /// started, feet clear of `target`'s footprint when one is given. Always returned for the
    /// loop to run (like a return to stance); a walk that cannot be planned safely leaves the
    /// legs in stance at the stand-off.
    pub fn plan_walk_back(
        &self,
        start: &StartJoints,
        pose: BodyPose,
        target: Option<&ObstacleTarget>,
    ) -> Result<Plan, PlanError> {
        let model = self.model();
        let cfg = self.config();
        let floor = model.leg(LegId::AL).stance_tip.z;
        let lifted: Vec<LegId> = LegId::ALL
            .iter()
            .copied()
            .filter(|l| model.leg(*l).fk(&start.get(*l)).translation.vector.z > floor + 0.01)
            .collect();
        // The recovery's quicker way back: from a leg stretched along a push the fixed
        // return_to_stance is stretched to seconds.
        let first = if lifted.is_empty() {
            None
        } else {
            let reached: Vec<(LegId, [f64; N])> = lifted.iter().map(|l| (*l, start.get(*l))).collect();
            Some(self.plan_recovery(&reached, start, None, None)?)
        };
        let mut q: [[f64; N]; LEG_COUNT] = std::array::from_fn(|i| start.get(LegId::ALL[i]));
        if let Some(p) = &first {
            for l in &p.legs {
                if let Some(s) = l.samples.last() {
                    q[l.leg.index()] = s.joints;
                }
            }
        }
        let avoid: Vec<Vec<[f64; 2]>> = target.map(|t| crate::corridor::footprint(t).to_vec()).into_iter().collect();
        let leg = lifted.first().copied().unwrap_or(LegId::AL);
        let home = walk(model, pose, BodyPose::NEUTRAL, &q, &WalkLimits::from_config(model, cfg), &avoid);
        let standing: Vec<LegId> = LegId::ALL.iter().copied().filter(|l| *l != leg).collect();
        let mut b = Builder::new(model.time_delta, standing.len());
        let mut checks = Vec::new();
        // The legs off the floor back to stance first (in practice one: the gait lifts one
        // foot at a time and the push is the only other), the others holding.
        let hold = Walk { body: vec![pose], joints: vec![q], steps: Vec::new(), min_margin_m: f64::INFINITY };
        let back_rows = first.as_ref().map(|p| {
            let n = p.legs.iter().map(|l| l.samples.len()).max().unwrap_or(0);
            let mut qk: [[f64; N]; LEG_COUNT] = std::array::from_fn(|i| start.get(LegId::ALL[i]));
            Walk {
                body: vec![pose; n],
                joints: (0..n)
                    .map(|k| {
                        for l in &p.legs {
                            if let Some(s) = l.samples.get(k).or_else(|| l.samples.last()) {
                                qk[l.leg.index()] = s.joints;
                            }
                        }
                        qk
                    })
                    .collect(),
                steps: Vec::new(),
                min_margin_m: f64::INFINITY,
            }
        });
        b.walk("return_to_stance", model, leg, back_rows.as_ref().unwrap_or(&hold));
        checks.extend(first.iter().flat_map(|p| p.checks.iter().cloned()));
        let (steps, min_margin) = match &home {
            Ok(w) => (b.walk("walk_back", model, leg, w), w.min_margin_m),
            Err(e) => {
                checks.push(Check {
                    name: "stepping".into(),
                    leg: Some(leg),
                    status: CheckStatus::Fail,
                    failures: 1,
                    first_failure_time: None,
                    detail: format!(
                        "no safe walk back from ({:.3} m, {:.3} m): {e}; the legs stay in stance there",
                        pose.x, pose.y
                    ),
                });
                (Vec::new(), f64::NAN)
            }
        };
        let support = standing.iter().zip(b.support).map(|(l, joints)| SupportTrack { leg: *l, joints }).collect();
        Ok(Plan {
            behaviour: "walk_back".into(),
            accepted: checks.iter().all(|c| c.status != CheckStatus::Fail),
            time_delta: model.time_delta,
            duration: b.samples.last().map_or(0.0, |s| s.time),
            target: None,
            key_point: None,
            legs: vec![LegPlan { leg, segments: b.segments, samples: b.samples, contact_time: None }],
            checks,
            effort: match first {
                Some(p) => p.effort,
                None => self.plan_from(&Behaviour::builtin("return_to_stance")?, None, start, &[leg])?.effort,
            },
            posing: Some(Posing { pose, min_margin_m: min_margin, body: b.body, support, steps }),
        })
    }
}
