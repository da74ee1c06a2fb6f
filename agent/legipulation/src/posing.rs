//! Body posing: when the leg's contact segment cannot reach the obstacle from the neutral
//! stance, the body shifts and turns toward the work over its five planted feet (as OpenSHC
//! poses its body), the leg pushes from there, and the body comes back. Planned as one motion:
//!
//! 1. the behaviour's segments up to its safe pose (body frame), body neutral;
//! 2. the body ramps to the pose; the leg holds its joints (its safe pose moves with the body),
//!    the standing legs' joints follow from their planted feet;
//! 3. the contact segments, planned in the posed body frame, and a retreat to the safe pose;
//! 4. the body ramps back; 5. the leg returns to stance.
//!
//! A pose is chosen from a grid, smallest first: every standing foot reachable with the tip
//! down and within the joint limits at every ramp sample, the centre of mass at least
//! `posing_margin_m` inside the support polygon of the five feet, every standing leg's
//! predicted effort below `posing_effort_fraction` of the overload threshold, and the contact
//! segments' plan passing every check. None found: the neutral plan is refused with a `posing` check
//! saying so.

use crate::behaviour::{Behaviour, LegBehaviour, LegSelector, PointFrame};
use crate::collision::leg_meets;
use crate::error::PlanError;
use crate::plan::{Check, CheckStatus, LegPlan, Plan, Sample, SegmentPlan};
use crate::planner::{Planner, StartJoints};
use crate::target::ObstacleTarget;
use legi_core::{BodyPose, LegId, JOINTS_PER_LEG, LEG_COUNT};
use legi_kinematics::support::{centre_of_mass, convex_hull, signed_margin, support_forces};
use legi_kinematics::{IkOptions, RobotModel, TipTarget};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

const N: usize = JOINTS_PER_LEG;

/// One sample of a body ramp: the body's pose and the standing legs' joints there.
type RampSample = (BodyPose, Vec<(LegId, [f64; N])>);

/// How a plan poses the body: the pose held while the leg works, the body's pose and the
/// standing legs' joints at every sample of the plan, and the stability margin it keeps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Posing {
    /// The pose held during the contact segments.
    pub pose: BodyPose,
    /// Smallest static stability margin over the plan, m (centre of mass inside the support
    /// polygon of the standing feet).
    pub min_margin_m: f64,
    /// The body's pose at each sample (the moving leg's sample times).
    pub body: Vec<BodyPose>,
    /// The standing legs' joints at each sample, keeping their feet where they stand (or
    /// stepping, when the plan walks).
    pub support: Vec<SupportTrack>,
    /// The gait's steps when the plan walks to a stand-off and back (empty: the feet stay
    /// planted and the body only leans).
    #[serde(default)]
    pub steps: Vec<crate::stepping::GaitStep>,
}

/// One standing leg's joints while the body is posed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SupportTrack {
    /// The leg.
    pub leg: LegId,
    /// Joint angles at each sample, rad.
    pub joints: Vec<[f64; N]>,
}

/// base_link posed by `pose`, in the neutral base_link frame (same height).
pub fn pose_isometry(pose: &BodyPose) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(pose.x, pose.y, 0.0), UnitQuaternion::from_euler_angles(0.0, 0.0, pose.yaw))
}

/// An obstacle in base_footprint as seen from a body posed by `pose` (its footprint frame moved
/// with the body).
pub fn target_seen_from(target: &ObstacleTarget, pose: &BodyPose) -> ObstacleTarget {
    let inv = pose_isometry(pose).inverse();
    let tf = |p: [f64; 3]| {
        let q = inv * Point3::new(p[0], p[1], p[2]);
        [q.x, q.y, q.z]
    };
    let mut t = target.clone();
    t.centre = tf(target.centre);
    t.yaw = target.yaw - pose.yaw;
    for k in &mut t.key_points {
        k.position = tf(k.position);
    }
    t
}

/// The behaviour split for posing: the segments up to the safe pose, and from the first contact
/// segment on. None when the behaviour does not have that shape (one leg, a contact segment
/// after a segment that ends at the body-frame safe pose).
fn split(behaviour: &Behaviour) -> Option<(LegId, Behaviour, Behaviour)> {
    let [lb] = behaviour.legs.as_slice() else { return None };
    let LegSelector::Leg(leg) = lb.leg else { return None };
    let k = lb.segments.iter().position(|s| s.contact)?;
    let before = lb.segments.get(k.checked_sub(1)?)?;
    if before.points.last().map(|p| p.frame) != Some(PointFrame::Safe) {
        return None;
    }
    let part = |segments: Vec<crate::behaviour::SegmentSpec>, suffix: &str| Behaviour {
        name: format!("{} ({suffix})", behaviour.name),
        description: behaviour.description.clone(),
        key_point: behaviour.key_point,
        legs: vec![LegBehaviour { leg: lb.leg, safe: lb.safe, segments }],
    };
    let mut work = lb.segments[k..].to_vec();
    work.push(retreat_to_safe());
    Some((leg, part(lb.segments[..k].to_vec(), "approach"), part(work, "posed work")))
}

/// Back to the safe pose (body frame) before the body turns back: up off the obstacle first.
fn retreat_to_safe() -> crate::behaviour::SegmentSpec {
    crate::behaviour::SegmentSpec {
        name: "retreat_to_safe".into(),
        curve: crate::behaviour::CurveKind::Quadratic,
        through: crate::bezier::ThroughMethod::Paper,
        points: vec![
            crate::behaviour::PointSpec { frame: PointFrame::Current, offset: [0.0; 3] },
            crate::behaviour::PointSpec { frame: PointFrame::Current, offset: [0.0, 0.0, 0.08] },
            crate::behaviour::PointSpec { frame: PointFrame::Safe, offset: [0.0; 3] },
        ],
        params: None,
        duration: Some(1.5),
        speed: None,
        joint_speed: None,
        orientation: crate::behaviour::OrientationSpec::Down,
        join: crate::behaviour::Join::Position,
        path: crate::behaviour::PathKind::Tip,
        contact: false,
    }
}

/// Candidate poses toward the side the leg works on, smallest first (neutral excluded).
fn candidates(leg: LegId, max_yaw: f64, max_shift: f64) -> Vec<BodyPose> {
    // A left leg pushing to the right reaches further with the body turned clockwise and
    // shifted right; a right leg the mirror image.
    let side = if leg.name().ends_with('L') { -1.0 } else { 1.0 };
    let mut out = Vec::new();
    for iy in 0..=4 {
        for ix in -2..=1 {
            for iw in 0..=6 {
                let pose = BodyPose {
                    x: 0.03 * f64::from(ix),
                    y: side * max_shift * f64::from(iy) / 4.0,
                    yaw: side * max_yaw * f64::from(iw) / 6.0,
                };
                if pose != BodyPose::NEUTRAL {
                    out.push(pose);
                }
            }
        }
    }
    let size = |p: &BodyPose| p.yaw.abs() / max_yaw.max(1e-9) + p.y.abs() / max_shift.max(1e-9) + p.x.abs() / 0.03;
    out.sort_by(|a, b| size(a).total_cmp(&size(b)));
    out
}

/// The standing legs' joints holding their feet (`feet`, neutral base_link) with the body at
/// `pose`, seeded from `seed`; None if a foot is out of reach or a joint off its limits.
fn support_joints(
    model: &RobotModel,
    pose: &BodyPose,
    feet: &[(LegId, Vector3<f64>)],
    seed: &StartJoints,
    ik: &IkOptions,
) -> Option<Vec<(LegId, [f64; N])>> {
    let inv = pose_isometry(pose).inverse();
    feet.iter()
        .map(|(leg, foot)| {
            let lm = model.leg(*leg);
            let target = TipTarget::pointing_down((inv * Point3::from(*foot)).coords);
            let sol = lm.ik(&target, &seed.get(*leg), ik).ok()?;
            (sol.position_residual < 1e-4 && sol.orientation_residual < 1e-3 && lm.within_limits(&sol.q))
                .then_some((*leg, sol.q))
        })
        .collect()
}

/// Stability margin with the body at `pose`, every leg at `q`, standing on `feet` (neutral
/// base_link): the centre of mass's distance inside their support polygon, m.
pub(crate) fn margin(
    model: &RobotModel,
    pose: &BodyPose,
    q: &[[f64; N]; LEG_COUNT],
    feet: &[(LegId, Vector3<f64>)],
) -> f64 {
    let com = centre_of_mass(model, &pose_isometry(pose), q);
    let hull = convex_hull(&feet.iter().map(|(_, f)| [f.x, f.y]).collect::<Vec<_>>());
    signed_margin(&hull, [com.x, com.y])
}

/// The largest |effort| a standing leg's motor predicts with the body at `pose` and every leg
/// at `q`, mA: the weight shared by the feet (least-norm forces balancing the centre of mass,
/// as the simulator shares it) through each leg's static torques and the motor model.
fn standing_effort(
    model: &RobotModel,
    pose: &BodyPose,
    q: &[[f64; N]; LEG_COUNT],
    feet: &[(LegId, Vector3<f64>)],
) -> f64 {
    standing_effort_by_leg(model, pose, q, feet).into_iter().map(|(_, e)| e).fold(0.0, f64::max)
}

/// Each standing leg's largest |effort| over its joints, mA: the weight shared by the feet
/// (least-norm forces balancing the centre of mass, as the simulator shares it) through each
/// leg's static torques and the motor model.
pub(crate) fn standing_effort_by_leg(
    model: &RobotModel,
    pose: &BodyPose,
    q: &[[f64; N]; LEG_COUNT],
    feet: &[(LegId, Vector3<f64>)],
) -> Vec<(LegId, f64)> {
    let com = centre_of_mass(model, &pose_isometry(pose), q);
    let tips: Vec<[f64; 2]> = feet.iter().map(|(_, f)| [f.x, f.y]).collect();
    let weight = model.total_mass() * -legi_kinematics::GRAVITY.z;
    let forces = support_forces(&tips, [com.x, com.y], weight);
    feet.iter()
        .zip(forces)
        .map(|((leg, _), f)| {
            let tau =
                model.leg(*leg).static_torques(&q[leg.index()], Vector3::new(0.0, 0.0, f), legi_kinematics::GRAVITY);
            (*leg, tau.map(|t| model.motor.effort_ma(t).abs()).into_iter().fold(0.0, f64::max))
        })
        .collect()
}

/// Smoothstep: 0 at 0, 1 at 1, no speed at either end.
pub(crate) fn ease(s: f64) -> f64 {
    let s = s.clamp(0.0, 1.0);
    s * s * (3.0 - 2.0 * s)
}

impl Planner<'_> {
    /// The posed version of a refused single-leg push, or None when posing does not apply
    /// (another shape of behaviour, a refused approach). `Err` only for bad input.
    pub(crate) fn plan_posed(
        &self,
        behaviour: &Behaviour,
        target: &ObstacleTarget,
        start: &StartJoints,
    ) -> Result<Option<Result<Plan, Check>>, PlanError> {
        let cfg = self.config();
        let model = self.model();
        let Some((leg, approach, work)) = split(behaviour) else { return Ok(None) };
        let first = self.plan_neutral(&approach, Some(target), start, &BodyPose::NEUTRAL)?;
        if !first.accepted {
            return Ok(None);
        }
        let Some(q_safe) = first.leg(leg).and_then(|l| l.samples.last()).map(|s| s.joints) else { return Ok(None) };
        let feet: Vec<(LegId, Vector3<f64>)> = LegId::ALL
            .iter()
            .filter(|l| **l != leg)
            .map(|l| (*l, model.leg(*l).fk(&start.get(*l)).translation.vector))
            .collect();
        let ik = IkOptions { max_iterations: 60, ..IkOptions::default() };
        let dt = model.time_delta;
        let mut tried = 0usize;
        let mut unstable = 0usize;
        let mut unreachable = 0usize;
        let all_joints = |sj: &[(LegId, [f64; N])]| {
            let mut q_all: [[f64; N]; LEG_COUNT] = std::array::from_fn(|i| start.get(LegId::ALL[i]));
            q_all[leg.index()] = q_safe;
            for (l, q) in sj {
                q_all[l.index()] = *q;
            }
            q_all
        };
        let q_at = |p: &BodyPose, sj: &[(LegId, [f64; N])]| margin(model, p, &all_joints(sj), &feet);
        let effort_at = |p: &BodyPose, sj: &[(LegId, [f64; N])]| standing_effort(model, p, &all_joints(sj), &feet);
        // The standing legs carry the body on five feet; their motors keep headroom below the
        // overload threshold for the push's reaction and the servos' dynamics.
        let threshold = cfg.overload_threshold_ma.unwrap_or(model.motor.overload_threshold_ma);
        let effort_limit = cfg.posing_effort_fraction * threshold;
        let mut loaded = 0usize;
        let mut collide = 0usize;
        for pose in candidates(leg, cfg.posing_max_yaw_rad, cfg.posing_max_shift_m) {
            tried += 1;
            // Cheap tests at the held pose first: the feet, the margin, then the push itself.
            let Some(held) = support_joints(model, &pose, &feet, start, &ik) else {
                unreachable += 1;
                continue;
            };
            if q_at(&pose, &held) < cfg.posing_margin_m {
                unstable += 1;
                continue;
            }
            if effort_at(&pose, &held) > effort_limit {
                loaded += 1;
                continue;
            }
            // The push from the held pose first (a millisecond); only then the ramp to it.
            let seen = target_seen_from(target, &pose);
            let mut held_start = *start;
            for (l, q) in &held {
                held_start.set(*l, *q);
            }
            held_start.set(leg, q_safe);
            let mut work_plan = self.plan_neutral(&work, Some(&seen), &held_start, &pose)?;
            if !work_plan.accepted {
                continue;
            }
            // The ramp, every sample: feet reached and the margin kept all the way.
            let ramp_s = (pose.yaw.abs() / 0.25).max(pose.x.hypot(pose.y) / 0.05).max(0.5);
            let ticks = (ramp_s / dt).ceil() as usize;
            let mut ramp: Vec<RampSample> = Vec::with_capacity(ticks);
            let mut seed = *start;
            let mut worst = f64::INFINITY;
            let mut met = false;
            for j in 1..=ticks {
                let p = BodyPose::NEUTRAL.lerp(&pose, ease(j as f64 / ticks as f64));
                let Some(sj) = support_joints(model, &p, &feet, &seed, &ik) else { break };
                // Every leg's joints once per sample, for the margin, the efforts and the links.
                let q = all_joints(&sj);
                let m = margin(model, &p, &q, &feet);
                worst = worst.min(m);
                if m < cfg.posing_margin_m || standing_effort(model, &p, &q, &feet) > effort_limit {
                    break;
                }
                // The standing legs move under the body: their links keep clear of each other's.
                if leg_meets(model, &q, &LegId::ALL, cfg.collision_margin).is_some() {
                    met = true;
                    break;
                }
                for (l, q) in &sj {
                    seed.set(*l, *q);
                }
                ramp.push((p, sj));
            }
            if met {
                collide += 1;
                continue;
            }
            if ramp.len() < ticks {
                unstable += 1;
                continue;
            }
            // The push starts where the ramp ends (the same feet, maybe other joint branches).
            let mut posed_start = seed;
            posed_start.set(leg, q_safe);
            if posed_start != held_start {
                work_plan = self.plan_neutral(&work, Some(&seen), &posed_start, &pose)?;
                if !work_plan.accepted {
                    continue;
                }
            }
            let mut at_safe = *start;
            at_safe.set(leg, q_safe);
            let back = self.plan_from(&Behaviour::builtin("return_to_stance")?, None, &at_safe, &[leg])?;
            if !back.accepted {
                continue;
            }
            let plan = compose(model, behaviour, target, leg, start, [&first, &work_plan, &back], &ramp, pose, worst);
            return Ok(Some(Ok(plan)));
        }
        Ok(Some(Err(Check {
            name: "posing".into(),
            leg: Some(leg),
            status: CheckStatus::Fail,
            failures: tried,
            first_failure_time: None,
            detail: format!(
                "no body pose within +-{:.0} deg and {:.2} m lets the tip reach: of {tried} poses, {unreachable} lose a foot, {unstable} leave less than {:.3} m of stability margin, {loaded} load a standing leg's motor over {effort_limit:.0} mA, {collide} bring two legs' links together on the way, the rest fail the push's own checks",
                cfg.posing_max_yaw_rad.to_degrees(),
                cfg.posing_max_shift_m,
                cfg.posing_margin_m
            ),
        })))
    }
}

impl Planner<'_> {
    /// The way back from a posed body, wherever a push stopped: `leg` retreats to its safe
    /// pose (from `behaviour`), the body ramps back to neutral with the standing legs keeping
    /// their feet, and the leg returns to stance. Always returned for the loop to run (like a
    /// return to stance); a standing foot the ramp cannot keep holds its last joints.
    pub fn plan_unpose(
        &self,
        behaviour: &Behaviour,
        leg: LegId,
        start: &StartJoints,
        pose: BodyPose,
    ) -> Result<Plan, PlanError> {
        let model = self.model();
        let dt = model.time_delta;
        let safe = behaviour.legs.iter().find(|l| l.leg == LegSelector::Leg(leg)).and_then(|l| l.safe);
        let back_to_stance = Behaviour::builtin("return_to_stance")?;
        let Some(safe) = safe else {
            // No safe pose to hold while the body turns back: straight to stance in the posed
            // frame, then the ramp.
            return self.plan_from(&back_to_stance, None, start, &[leg]);
        };
        let retreat = Behaviour {
            name: "retreat_to_safe".into(),
            description: String::new(),
            key_point: None,
            legs: vec![LegBehaviour {
                leg: LegSelector::Leg(leg),
                safe: Some(safe),
                segments: vec![retreat_to_safe()],
            }],
        };
        let first = self.plan_neutral(&retreat, None, start, &pose)?;
        let q_safe = first.leg(leg).and_then(|l| l.samples.last()).map_or(start.get(leg), |s| s.joints);
        let iso = pose_isometry(&pose);
        let standing: Vec<LegId> = LegId::ALL.iter().copied().filter(|l| *l != leg).collect();
        let feet: Vec<(LegId, Vector3<f64>)> = standing
            .iter()
            .map(|l| (*l, (iso * Point3::from(model.leg(*l).fk(&start.get(*l)).translation.vector)).coords))
            .collect();
        let ik = IkOptions { max_iterations: 60, ..IkOptions::default() };
        let ramp_s = (pose.yaw.abs() / 0.25).max(pose.x.hypot(pose.y) / 0.05).max(0.5);
        let ticks = (ramp_s / dt).ceil() as usize;
        let mut seed = *start;
        let mut ramp: Vec<(BodyPose, Vec<[f64; N]>)> = Vec::with_capacity(ticks);
        let mut worst = f64::INFINITY;
        for j in 1..=ticks {
            let p = pose.lerp(&BodyPose::NEUTRAL, ease(j as f64 / ticks as f64));
            let inv = pose_isometry(&p).inverse();
            let mut qs = Vec::with_capacity(feet.len());
            for (l, foot) in &feet {
                let lm = model.leg(*l);
                let target = TipTarget::pointing_down((inv * Point3::from(*foot)).coords);
                let q = lm.ik(&target, &seed.get(*l), &ik).map_or(seed.get(*l), |sol| sol.q);
                seed.set(*l, q);
                qs.push(q);
            }
            let mut q_all: [[f64; N]; LEG_COUNT] = std::array::from_fn(|i| seed.get(LegId::ALL[i]));
            q_all[leg.index()] = q_safe;
            worst = worst.min(margin(model, &p, &q_all, &feet));
            ramp.push((p, qs));
        }
        let mut at_safe = seed;
        at_safe.set(leg, q_safe);
        let back = self.plan_from(&back_to_stance, None, &at_safe, &[leg])?;
        let posed_support: Vec<[f64; N]> = standing.iter().map(|l| start.get(*l)).collect();
        let neutral_support: Vec<[f64; N]> = standing.iter().map(|l| seed.get(*l)).collect();
        let mut b = Builder::new(dt, standing.len());
        let (Some(l1), Some(l3)) = (first.leg(leg), back.leg(leg)) else { return Ok(first) };
        b.phase(l1, pose, &posed_support);
        b.ramp("unpose_body", &ramp);
        b.phase(l3, BodyPose::NEUTRAL, &neutral_support);
        let mut checks: Vec<Check> = first.checks.clone();
        checks.extend(back.checks.iter().cloned());
        let support = standing.iter().zip(b.support).map(|(l, joints)| SupportTrack { leg: *l, joints }).collect();
        Ok(Plan {
            behaviour: format!("{} from a posed body", back.behaviour),
            accepted: checks.iter().all(|c| c.status != CheckStatus::Fail),
            time_delta: dt,
            duration: b.samples.last().map_or(0.0, |s| s.time),
            target: None,
            key_point: None,
            legs: vec![LegPlan { leg, segments: b.segments, samples: b.samples, contact_time: None }],
            checks,
            effort: back.effort.clone(),
            posing: Some(Posing { pose, min_margin_m: worst, body: b.body, support, steps: Vec::new() }),
        })
    }
}

/// A plan being put together phase after phase, one sample per control tick.
pub(crate) struct Builder {
    pub(crate) dt: f64,
    pub(crate) samples: Vec<Sample>,
    pub(crate) segments: Vec<SegmentPlan>,
    pub(crate) body: Vec<BodyPose>,
    /// The standing legs' joints, one track per leg other than the moving one, in leg order.
    pub(crate) support: Vec<Vec<[f64; N]>>,
    pub(crate) contact_time: Option<f64>,
}

impl Builder {
    /// An empty plan at control period `dt` with `standing` other legs.
    pub(crate) fn new(dt: f64, standing: usize) -> Self {
        Builder {
            dt,
            samples: Vec::new(),
            segments: Vec::new(),
            body: Vec::new(),
            support: vec![Vec::new(); standing],
            contact_time: None,
        }
    }

    /// Appends a phase planned on its own: its samples after its first (the previous phase's
    /// end), unless it is the first phase, with the body and the standing legs held.
    pub(crate) fn phase(&mut self, lp: &LegPlan, body_at: BodyPose, support_q: &[[f64; N]]) {
        let skip = usize::from(!self.samples.is_empty());
        let t0 = self.samples.last().map_or(0.0, |s| s.time + self.dt);
        let base_t = lp.samples.get(skip).map_or(0.0, |s| s.time);
        let seg0 = self.segments.len();
        if let (None, Some(t)) = (self.contact_time, lp.contact_time) {
            self.contact_time = Some(t0 + t - base_t);
        }
        for s in lp.samples.iter().skip(skip) {
            self.samples.push(Sample { time: t0 + s.time - base_t, segment: seg0 + s.segment, ..s.clone() });
            self.body.push(body_at);
            for (track, q) in self.support.iter_mut().zip(support_q) {
                track.push(*q);
            }
        }
        for seg in &lp.segments {
            self.segments.push(SegmentPlan { start_time: t0 + (seg.start_time - base_t).max(0.0), ..seg.clone() });
        }
    }

    /// Appends a body ramp: the leg holds its last sample, the body and standing legs move.
    pub(crate) fn ramp(&mut self, name: &str, poses: &[(BodyPose, Vec<[f64; N]>)]) {
        let Some(hold) = self.samples.last().cloned() else { return };
        let t0 = hold.time + self.dt;
        self.segments.push(SegmentPlan {
            name: name.into(),
            order: 0,
            through: crate::bezier::ThroughMethod::Exact,
            join: crate::behaviour::Join::Position,
            orientation: crate::behaviour::OrientationSpec::Keep,
            contact: false,
            control_points: vec![hold.reached],
            desired_points: Vec::new(),
            start_time: t0,
            duration: poses.len() as f64 * self.dt,
            retimed: false,
        });
        let seg = self.segments.len() - 1;
        for (i, (p, qs)) in poses.iter().enumerate() {
            self.samples.push(Sample { time: t0 + i as f64 * self.dt, segment: seg, ..hold.clone() });
            self.body.push(*p);
            for (track, q) in self.support.iter_mut().zip(qs) {
                track.push(*q);
            }
        }
    }
}

/// The composite plan: approach, ramp in, posed work, ramp out, return to stance.
#[allow(clippy::too_many_arguments)]
fn compose(
    model: &RobotModel,
    behaviour: &Behaviour,
    target: &ObstacleTarget,
    leg: LegId,
    start: &StartJoints,
    [first, work, back]: [&Plan; 3],
    ramp: &[RampSample],
    pose: BodyPose,
    min_margin: f64,
) -> Plan {
    let dt = model.time_delta;
    let standing: Vec<LegId> = LegId::ALL.iter().copied().filter(|l| *l != leg).collect();
    let stance_support: Vec<[f64; N]> = standing.iter().map(|l| start.get(*l)).collect();
    let ramp_in: Vec<(BodyPose, Vec<[f64; N]>)> =
        ramp.iter().map(|(p, sj)| (*p, sj.iter().map(|(_, q)| *q).collect())).collect();
    let posed_support = ramp_in.last().map(|(_, q)| q.clone()).unwrap_or_else(|| stance_support.clone());
    let mut ramp_out: Vec<(BodyPose, Vec<[f64; N]>)> = ramp_in.iter().rev().skip(1).cloned().collect();
    ramp_out.push((BodyPose::NEUTRAL, stance_support.clone()));
    let mut b = Builder::new(dt, standing.len());
    let (Some(l1), Some(l3), Some(l5)) = (first.leg(leg), work.leg(leg), back.leg(leg)) else { return first.clone() };
    b.phase(l1, BodyPose::NEUTRAL, &stance_support);
    b.ramp("pose_body", &ramp_in);
    // The posed phase's tips are in the posed body frame, as its joints are.
    b.phase(l3, pose, &posed_support);
    b.ramp("unpose_body", &ramp_out);
    b.phase(l5, BodyPose::NEUTRAL, &stance_support);
    let mut checks: Vec<Check> = Vec::new();
    for (phase, p) in [("approach", first), ("posed work", work), ("return", back)] {
        checks.extend(p.checks_of_part(phase));
    }
    checks.push(Check {
        name: "posing".into(),
        leg: Some(leg),
        status: CheckStatus::Pass,
        failures: 0,
        first_failure_time: None,
        detail: format!(
            "body posed by ({:.3} m, {:.3} m, {:.1} deg) over {} planted feet, every foot reached with the tip down, stability margin at least {min_margin:.3} m",
            pose.x,
            pose.y,
            pose.yaw.to_degrees(),
            standing.len()
        ),
    });
    let support = standing.iter().zip(b.support).map(|(l, joints)| SupportTrack { leg: *l, joints }).collect();
    Plan {
        behaviour: behaviour.name.clone(),
        accepted: true,
        time_delta: dt,
        duration: b.samples.last().map_or(0.0, |s| s.time),
        target: Some(target.clone()),
        key_point: first.key_point.clone().or(work.key_point.clone()),
        legs: vec![LegPlan { leg, segments: b.segments, samples: b.samples, contact_time: b.contact_time }],
        checks,
        effort: work.effort.clone(),
        posing: Some(Posing { pose, min_margin_m: min_margin, body: b.body, support, steps: Vec::new() }),
    }
}
