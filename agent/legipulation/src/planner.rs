//! From a behaviour and an obstacle to a sampled, checked plan: resolve the control points
//! in their frames, build each segment's curve, time it (stretched to the joint velocity
//! limits), sample it at the control rate with Slerp for the tip orientation, solve IK per
//! sample (warm-started), then run the checks and predict the effort.

use crate::behaviour::{Behaviour, LegBehaviour, LegSelector};
use crate::checks;
use crate::collision::LinkShape;
use crate::config::PlanConfig;
use crate::effort;
use crate::error::PlanError;
use crate::plan::{KeyPointUsed, LegPlan, Plan};
use crate::profile::{PlanProfile, Still, Stopwatch};
use crate::retime::{Retimer, JOINT_SPEED_EXTRA_PASSES};
use crate::sampling::{Ctx, LegRun, LegSampler};
use crate::target::ObstacleTarget;
use legi_core::{BodyPose, Clock, LegId, RobotState, LEG_COUNT};
use legi_kinematics::{IkOptions, JointFrames, RobotModel};
use nalgebra::Rotation3;
use std::sync::Mutex;

/// Joint angles of all six legs when a plan starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StartJoints {
    q: [[f64; 5]; LEG_COUNT],
}

impl StartJoints {
    /// Every leg in stance.
    pub fn stance(model: &RobotModel) -> Self {
        Self { q: LegId::ALL.map(|l| model.leg(l).stance_joints()) }
    }

    /// Every leg where the robot measured it.
    pub fn measured(state: &RobotState) -> Self {
        Self { q: LegId::ALL.map(|l| state.leg_positions(l)) }
    }

    /// Sets leg `leg`'s joint angles, rad.
    pub fn set(&mut self, leg: LegId, q: [f64; 5]) {
        self.q[leg.index()] = q;
    }

    /// Leg `leg`'s joint angles, rad.
    pub fn get(&self, leg: LegId) -> [f64; 5] {
        self.q[leg.index()]
    }
}

/// Makes checked plans for one robot model and config: sampled, IK-solved, checked and with
/// predicted effort. Keeps scratch buffers from plan to plan.
pub struct Planner<'m> {
    model: &'m RobotModel,
    config: PlanConfig,
    ik: IkOptions,
    scratch: Mutex<Scratch>,
}

/// Buffers a plan needs only while it is made (joint frames per sample, link shapes per
/// sample), kept from one plan to the next: allocated afresh, their sizes pushed glibc into
/// returning the heap to the system after each plan and faulting it back in during the next
/// (up to 290 page faults a plan, 0.1 ms). Planning from several threads at once still works:
/// a plan that finds them in use allocates its own.
#[derive(Default)]
pub(crate) struct Scratch {
    pub frames: Vec<Vec<JointFrames>>,
    pub shapes: Vec<Vec<[LinkShape; 5]>>,
}

impl<'m> Planner<'m> {
    /// A planner for `model`, with `config` checked first; per-sample IK is warm-started with no
    /// restarts (one branch, smooth joint paths).
    pub fn new(model: &'m RobotModel, config: PlanConfig) -> Result<Self, PlanError> {
        config.validate()?;
        let ik = IkOptions {
            max_iterations: config.ik_max_iterations,
            orientation_weight: config.ik_orientation_weight,
            position_tolerance: config.ik_position_tolerance,
            orientation_tolerance: config.ik_orientation_tolerance,
            finish_fraction: config.ik_finish_fraction,
            // Warm starts from the previous sample stay on one branch; restarts would make
            // clamped samples slow and could jump between branches.
            restarts: false,
            min_damping: 0.01,
            stall_fraction: 1e-3,
            ..IkOptions::default()
        };
        Ok(Self { model, config, ik, scratch: Mutex::new(Scratch::default()) })
    }

    /// The robot model it plans for.
    pub fn model(&self) -> &RobotModel {
        self.model
    }

    /// The config it plans with.
    pub fn config(&self) -> &PlanConfig {
        &self.config
    }

    #[cfg(test)]
    pub(crate) fn ik_options(&self) -> &IkOptions {
        &self.ik
    }

    /// Plan a behaviour with every leg starting in stance. Legs given as "any" need
    /// [`Planner::plan_from`].
    pub fn plan(&self, behaviour: &Behaviour, target: Option<&ObstacleTarget>) -> Result<Plan, PlanError> {
        self.plan_from(behaviour, target, &StartJoints::stance(self.model), &[])
    }

    /// Plan from given joint angles; `any_legs` are the legs a `leg = "any"` entry applies to.
    pub fn plan_from(
        &self,
        behaviour: &Behaviour,
        target: Option<&ObstacleTarget>,
        start: &StartJoints,
        any_legs: &[LegId],
    ) -> Result<Plan, PlanError> {
        self.plan_timed(behaviour, target, start, any_legs, &Still).map(|(plan, _)| plan)
    }

    /// As [`Planner::plan_from`], and where the time went by `clock` (for benchmarks). A
    /// single-leg push refused from the neutral stance is planned again with the body posed
    /// toward the work (see [`crate::posing`]), then with the robot walking to a stand-off (see
    /// [`crate::stepping`]), as the config allows; when neither helps, the refused plan says so
    /// in failed `posing` and `stepping` checks.
    pub fn plan_timed(
        &self,
        behaviour: &Behaviour,
        target: Option<&ObstacleTarget>,
        start: &StartJoints,
        any_legs: &[LegId],
        clock: &dyn Clock,
    ) -> Result<(Plan, PlanProfile), PlanError> {
        let (mut plan, profile) = self.plan_core(behaviour, target, start, any_legs, clock, &BodyPose::NEUTRAL)?;
        if plan.accepted || !(self.config.posing || self.config.stepping) {
            return Ok((plan, profile));
        }
        let Some(t) = plan.target.clone() else { return Ok((plan, profile)) };
        if self.config.posing {
            match self.plan_posed(behaviour, &t, start)? {
                Some(Ok(posed)) => return Ok((posed, profile)),
                Some(Err(refusal)) => plan.checks.push(refusal),
                None => {}
            }
        }
        if self.config.stepping {
            match self.plan_stepped(behaviour, &t, start)? {
                Some(Ok(stepped)) => return Ok((self.plan_strokes(behaviour, &t, start, stepped)?, profile)),
                Some(Err(refusal)) => plan.checks.push(refusal),
                None => {}
            }
        }
        Ok((plan, profile))
    }

    /// One behaviour planned as it is, in the body frame posed by `pose` (the target already
    /// seen from that body; `pose` places the corridor), without trying to pose.
    pub(crate) fn plan_neutral(
        &self,
        behaviour: &Behaviour,
        target: Option<&ObstacleTarget>,
        start: &StartJoints,
        pose: &BodyPose,
    ) -> Result<Plan, PlanError> {
        self.plan_core(behaviour, target, start, &[], &Still, pose).map(|(p, _)| p)
    }

    fn plan_core(
        &self,
        behaviour: &Behaviour,
        target: Option<&ObstacleTarget>,
        start: &StartJoints,
        any_legs: &[LegId],
        clock: &dyn Clock,
        pose: &BodyPose,
    ) -> Result<(Plan, PlanProfile), PlanError> {
        let mut watch = Stopwatch::new(clock);
        behaviour.validate()?;
        let target = match target {
            Some(t) => {
                t.validate()?;
                Some(t.clone().with_standard_key_points())
            }
            None => None,
        };
        if behaviour.needs_target() && target.is_none() {
            return Err(PlanError::NoTarget(behaviour.name.clone()));
        }
        for leg in LegId::ALL {
            let q = start.get(leg);
            if q.iter().any(|v| !v.is_finite()) {
                return Err(PlanError::BadStart { leg, source: legi_kinematics::KinematicsError::NonFiniteJoints(q) });
            }
        }
        let clearance = self.model.body.clearance;
        let ctx = Ctx {
            target: target.as_ref(),
            behaviour: &behaviour.name,
            rotation: target.as_ref().map(|t| t.rotation()).unwrap_or_else(Rotation3::identity),
            clearance,
            corridor_half_width: crate::Corridor::for_model(self.model, self.config.corridor_margin_m).half_width_m,
            pose: crate::posing::pose_isometry(pose),
        };

        // Which legs move, each with its behaviour entry.
        let mut moving: Vec<(LegId, &LegBehaviour)> = Vec::new();
        for lb in &behaviour.legs {
            match lb.leg {
                LegSelector::Leg(id) => moving.push((id, lb)),
                LegSelector::Any => {
                    if any_legs.is_empty() {
                        return Err(PlanError::NoLegsGiven);
                    }
                    moving.extend(any_legs.iter().map(|l| (*l, lb)));
                }
            }
        }
        moving.sort_by_key(|(l, _)| *l);
        moving.dedup_by_key(|(l, _)| *l);

        let mut scratch = self.scratch.try_lock().map(|mut s| std::mem::take(&mut *s)).unwrap_or_default();
        let mut runs = Vec::with_capacity(moving.len());
        for (leg, lb) in &moving {
            let frames = scratch.frames.pop().unwrap_or_default();
            runs.push(self.plan_leg(lb, *leg, start.get(*leg), &ctx, frames)?);
        }

        let sampling_us = watch.lap();
        let ik_solves = runs.iter().map(|r| r.ik_solves).sum();
        let ik_retries = runs.iter().map(|r| r.ik_retries).sum();
        let ik_iterations = runs.iter().map(|r| r.ik_iterations).sum();

        let checks = checks::run(self.model, &self.config, &runs, start, target.as_ref(), &mut scratch.shapes);
        let checks_us = watch.lap();
        let effort = effort::predict(self.model, &self.config, &runs);
        let checks = checks.into_iter().chain(std::iter::once(effort::check(&effort))).collect::<Vec<_>>();
        let effort_us = watch.lap();
        let accepted = checks.iter().all(|c| c.status != crate::plan::CheckStatus::Fail);

        let key_point = match (behaviour.key_point, target.as_ref()) {
            (Some(n), Some(t)) => {
                let k = t.key_point(n).ok_or(PlanError::UnknownKeyPoint(n))?;
                Some(KeyPointUsed {
                    number: n,
                    name: k.name.clone(),
                    position_base_footprint: k.position,
                    position_base_link: [k.position[0], k.position[1], k.position[2] - clearance],
                })
            }
            _ => None,
        };
        let legs: Vec<LegPlan> = runs
            .into_iter()
            .map(|r| {
                scratch.frames.push(r.frames);
                r.plan
            })
            .collect();
        if let Ok(mut s) = self.scratch.try_lock() {
            *s = scratch;
        }
        let duration = legs.iter().filter_map(|l| l.samples.last().map(|s| s.time)).fold(0.0, f64::max);
        let plan = Plan {
            behaviour: behaviour.name.clone(),
            accepted,
            time_delta: self.model.time_delta,
            duration,
            target,
            key_point,
            legs,
            checks,
            effort,
            posing: None,
        };
        watch.lap();
        let profile = PlanProfile {
            sampling_us,
            checks_us,
            effort_us,
            total_us: watch.total(),
            ik_solves,
            ik_retries,
            ik_iterations,
        };
        Ok((plan, profile))
    }

    /// Plan what to do after an overload or an abort for the legs in `reached`, from the joint
    /// angles they reached (other legs as in `start`): `alternative` if given, else the quicker
    /// of `retreat_to_stance` (the tip's way back) and `retreat_through_joints` (the joints'),
    /// of those that pass the checks. Neither is quicker everywhere: near stance the tip's way
    /// is; from a leg stretched straight the joints' takes a third of the time.
    pub fn plan_recovery(
        &self,
        reached: &[(LegId, [f64; 5])],
        start: &StartJoints,
        alternative: Option<&Behaviour>,
        target: Option<&ObstacleTarget>,
    ) -> Result<Plan, PlanError> {
        let mut s = *start;
        for (leg, q) in reached {
            s.set(*leg, *q);
        }
        let legs: Vec<LegId> = reached.iter().map(|(l, _)| *l).collect();
        match alternative {
            Some(b) => self.plan_from(b, target, &s, &legs),
            None => {
                let tip_way = self.plan_from(&Behaviour::builtin("retreat_to_stance")?, None, &s, &legs);
                let joint_way = self.plan_from(&Behaviour::builtin("retreat_through_joints")?, None, &s, &legs);
                // One that could be planned, passing the checks, then the quicker.
                let rank = |p: &Plan| (!p.accepted, p.duration);
                match (tip_way, joint_way) {
                    (Ok(t), Ok(j)) => Ok(if rank(&j) < rank(&t) { j } else { t }),
                    (Ok(p), Err(_)) | (Err(_), Ok(p)) => Ok(p),
                    (Err(e), Err(_)) => Err(e),
                }
            }
        }
    }

    fn plan_leg(
        &self,
        lb: &LegBehaviour,
        leg: LegId,
        q0: [f64; 5],
        ctx: &Ctx,
        frames: Vec<JointFrames>,
    ) -> Result<LegRun, PlanError> {
        let mut sampler = LegSampler::new(self.model.leg(leg), lb, ctx, &self.ik, self.model.time_delta, q0, frames)?;
        let mut stretch = vec![1.0; lb.segments.len()];
        let joint_timed = lb.segments.iter().any(|s| s.joint_speed.is_some());
        let passes = self.config.max_retime_passes + if joint_timed { JOINT_SPEED_EXTRA_PASSES } else { 0 };
        let mut retimer = Retimer::new(lb.segments.len());
        // A pass is provisional when a retiming pass follows it.
        sampler.sample_from(0, &stretch, passes > 0)?;
        // Sampling is deterministic: segments from the first whose duration changed are
        // sampled again, and none when no duration changed.
        for pass in 0..passes {
            let ratios = sampler.p90_ratios();
            match restretch(&mut stretch, ratios, |k, s, r| retimer.next(k, &lb.segments[k], s, r)) {
                Some(first) => sampler.sample_from(first, &stretch, pass + 1 < passes)?,
                None => break,
            }
        }
        if joint_timed && self.config.max_retime_passes > 0 {
            // The passes ran out on a duration that was too fast: the shortest that fitted.
            let ratios = sampler.p90_ratios();
            if let Some(first) = restretch(&mut stretch, ratios, |k, s, r| retimer.settled(k, &lb.segments[k], s, r)) {
                sampler.sample_from(first, &stretch, false)?;
            }
        }
        Ok(sampler.finish())
    }
}

/// Sets every segment's stretch to `step(segment, stretch, its p90 speed ratio)`; the first
/// segment whose stretch changed.
fn restretch(stretch: &mut [f64], ratios: &[f64], mut step: impl FnMut(usize, f64, f64) -> f64) -> Option<usize> {
    let mut first = None;
    for (k, (s, &ratio)) in stretch.iter_mut().zip(ratios).enumerate() {
        let new = step(k, *s, ratio);
        if new != *s && first.is_none() {
            first = Some(k);
        }
        *s = new;
    }
    first
}
