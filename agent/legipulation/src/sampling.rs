//! One leg's segments sampled at the control rate: control points resolved in their frames,
//! the curve, its timing, Slerp for the tip orientation, IK per tick (warm-started from the
//! previous tick) and the per-tick joint-speed limit.
//!
//! The sampler remembers where it stood at the start of every segment, so that retiming a
//! segment resamples from that segment on: the segments before it do not depend on its
//! duration and are kept as they are.

use crate::behaviour::{Join, LegBehaviour, OrientationSpec, PathKind, PointFrame, PointSpec, SegmentSpec};
use crate::bezier::Bezier;
use crate::error::PlanError;
use crate::plan::{DesiredPoint, LegPlan, Sample, SegmentPlan};
use crate::target::ObstacleTarget;
use legi_core::Pose;
use legi_kinematics::{IkOptions, IkWarm, JointFrames, LegModel, OrientationTarget, TipTarget};
use nalgebra::{Isometry3, Rotation3, UnitQuaternion, Vector3};

/// A segment is stretched at most this much for joint velocity limits; beyond, the per-tick
/// step limit makes the tip lag instead (reported as clamped samples).
pub(crate) const MAX_STRETCH: f64 = 3.0;

/// The stretch retiming gives a segment sampled at `stretch` whose 90th-percentile joint-speed
/// ratio is `ratio`. Capped: a ratio that does not fall with time is a jump (e.g. a clamped
/// pose changing branch) that the velocity check must report.
pub(crate) fn next_stretch(stretch: f64, ratio: f64) -> f64 {
    if ratio > 1.0 + 1e-9 {
        (stretch * ratio * 1.05).min(MAX_STRETCH)
    } else {
        stretch
    }
}

/// A `joint_speed` segment's first guess: this mean tip speed, m/s. Slow on purpose: the
/// joint speeds it asks for stay under the limits, where they scale with 1 / duration.
const JOINT_SPEED_GUESS_MPS: f64 = 0.1;

/// What control points are resolved against.
pub(crate) struct Ctx<'a> {
    pub target: Option<&'a ObstacleTarget>,
    pub behaviour: &'a str,
    pub rotation: Rotation3<f64>,
    pub clearance: f64,
    /// Half the corridor's width, m: where `corridor_right:N` / `corridor_left:N` put y.
    pub corridor_half_width: f64,
    /// The body frame the plan is made in, in the neutral one (identity unless posed): the
    /// corridor stays where the robot's path is.
    pub pose: Isometry3<f64>,
}

impl Ctx<'_> {
    fn key_point(&self, n: u32) -> Result<Vector3<f64>, PlanError> {
        let t = self.target.ok_or_else(|| PlanError::NoTarget(self.behaviour.to_string()))?;
        let k = t.key_point(n).ok_or(PlanError::UnknownKeyPoint(n))?;
        Ok(Vector3::new(k.position[0], k.position[1], k.position[2] - self.clearance))
    }

    /// Key point `n` moved sideways onto the corridor's edge (`side` -1 right, +1 left) in the
    /// neutral frame, `off` added there, and brought into the plan's body frame.
    fn on_corridor_edge(&self, n: u32, side: f64, off: Vector3<f64>) -> Result<Vector3<f64>, PlanError> {
        let k = self.pose * nalgebra::Point3::from(self.key_point(n)?);
        let edge = nalgebra::Point3::new(k.x, side * self.corridor_half_width, k.z) + off;
        Ok((self.pose.inverse() * edge).coords)
    }

    fn resolve(
        &self,
        p: &PointSpec,
        leg: &LegModel,
        current: Vector3<f64>,
        safe: Option<Vector3<f64>>,
    ) -> Result<Vector3<f64>, PlanError> {
        let off = Vector3::from(p.offset);
        Ok(match p.frame {
            PointFrame::Current => current + off,
            PointFrame::StanceTip => leg.stance_tip + off,
            PointFrame::Body => off,
            PointFrame::KeyPoint(n) => self.key_point(n)? + self.rotation * off,
            PointFrame::CorridorRight(n) => self.on_corridor_edge(n, -1.0, off)?,
            PointFrame::CorridorLeft(n) => self.on_corridor_edge(n, 1.0, off)?,
            PointFrame::Safe => {
                let s = safe.ok_or_else(|| crate::error::BehaviourError::NoSafePose { leg: leg.id.to_string() })?;
                s + off
            }
        })
    }
}

/// One leg's sampled run, with what the checks and the effort model need besides the plan.
pub(crate) struct LegRun {
    pub plan: LegPlan,
    /// Per sample: the sweep direction (unit, horizontal) while contact is intended.
    pub push_dir: Vec<Option<Vector3<f64>>>,
    /// Per sample: the leg's joint frames at its joints (from the chain the IK ended at), for
    /// the link shapes and the static torques.
    pub frames: Vec<JointFrames>,
    /// Largest |dq|/(dt * max_vel) the IK asked for over the run (before the per-tick limit).
    pub velocity_ratio: f64,
    /// Position gap at each segment join, m (0 by construction; checked anyway).
    pub join_gaps: Vec<f64>,
    /// IK solves and their iterations, over every sampling pass.
    pub ik_solves: usize,
    pub ik_retries: usize,
    pub ik_iterations: usize,
}

fn with_first<T>(first: T, capacity: usize) -> Vec<T> {
    let mut v = Vec::with_capacity(capacity);
    v.push(first);
    v
}

/// The sampling state at the start of a segment.
#[derive(Clone)]
struct Cursor {
    q: [f64; 5],
    start: Vector3<f64>,
    rot_start: UnitQuaternion<f64>,
    ticks_total: u64,
    /// The previous segment's curve and duration (for a velocity join).
    prev: Option<(Bezier, f64)>,
    contact_time: Option<f64>,
    samples: usize,
}

pub(crate) struct LegSampler<'a> {
    leg: &'a LegModel,
    lb: &'a LegBehaviour,
    ctx: &'a Ctx<'a>,
    ik: &'a IkOptions,
    dt: f64,
    safe: Option<Vector3<f64>>,
    samples: Vec<Sample>,
    push_dir: Vec<Option<Vector3<f64>>>,
    frames: Vec<JointFrames>,
    /// The IK's states; its chain is at the last sample's joints (the next solve's start).
    warm: IkWarm,
    segments: Vec<SegmentPlan>,
    join_gaps: Vec<f64>,
    /// Per segment: 90th-percentile and peak joint-speed ratio.
    p90: Vec<f64>,
    peak: Vec<f64>,
    /// `cursors[k]`: the state at the start of segment k (one more once all are sampled).
    cursors: Vec<Cursor>,
    /// Scratch for the per-tick speed ratios of one segment.
    step_ratios: Vec<f64>,
    ik_solves: usize,
    ik_retries: usize,
    ik_iterations: usize,
}

impl<'a> LegSampler<'a> {
    /// `frames`: a buffer to keep the joint frames in (emptied first).
    pub fn new(
        leg: &'a LegModel,
        lb: &'a LegBehaviour,
        ctx: &'a Ctx<'a>,
        ik: &'a IkOptions,
        dt: f64,
        q0: [f64; 5],
        mut frames: Vec<JointFrames>,
    ) -> Result<Self, PlanError> {
        let warm = IkWarm::new(leg, &q0);
        let chain0 = warm.chain();
        let tip0 = chain0.tip_pose();
        let safe = match &lb.safe {
            Some(p) => Some(ctx.resolve(p, leg, tip0.translation.vector, None)?),
            None => None,
        };
        let first = Sample {
            time: 0.0,
            segment: 0,
            tip: Pose::from_isometry(&tip0),
            reached: tip0.translation.vector.into(),
            joints: q0,
            position_residual: 0.0,
            orientation_residual: 0.0,
            clamped: false,
        };
        let n = lb.segments.len();
        // Room for every segment of known duration at the largest stretch: growing these
        // vectors later copies their whole blocks.
        let room = 1 + lb
            .segments
            .iter()
            .filter_map(|s| s.duration)
            .map(|d| (d * MAX_STRETCH / dt).ceil())
            .filter(|v| v.is_finite() && *v >= 0.0)
            .map(|v| (v as usize).min(1 << 20))
            .sum::<usize>();
        let cursor = Cursor {
            q: q0,
            start: tip0.translation.vector,
            rot_start: tip0.rotation,
            ticks_total: 0,
            prev: None,
            contact_time: None,
            samples: 1,
        };
        Ok(Self {
            leg,
            lb,
            ctx,
            ik,
            dt,
            safe,
            samples: with_first(first, room),
            push_dir: with_first(None, room),
            frames: {
                frames.clear();
                frames.reserve(room);
                frames.push(*chain0.frames());
                frames
            },
            warm,
            segments: Vec::with_capacity(n),
            join_gaps: Vec::with_capacity(n),
            p90: Vec::with_capacity(n),
            peak: Vec::with_capacity(n),
            cursors: vec![cursor],
            step_ratios: Vec::new(),
            ik_solves: 0,
            ik_retries: 0,
            ik_iterations: 0,
        })
    }

    /// Each sampled segment's 90th-percentile joint-speed ratio.
    pub fn p90_ratios(&self) -> &[f64] {
        &self.p90
    }

    /// (Re)sample segments `from..` with these duration stretches; earlier ones are kept.
    /// `provisional`: the planner will retime after this pass, so the last segment may stop
    /// as soon as its stretch is certain to reach [`MAX_STRETCH`] (it is then resampled at
    /// that stretch whatever its remaining samples would have been).
    pub fn sample_from(&mut self, from: usize, stretch: &[f64], provisional: bool) -> Result<(), PlanError> {
        let from = from.min(self.segments.len());
        let cursor = self.cursors[from].clone();
        self.truncate_to(from, &cursor);
        self.cursors.truncate(from + 1);
        let mut cursor = cursor;
        let last = self.lb.segments.len().saturating_sub(1);
        for k in from..self.lb.segments.len() {
            let st = stretch.get(k).copied().unwrap_or(1.0);
            // Only the last segment: the ones after a segment cut short would go unsampled, and
            // their own stretches are decided on this pass.
            let may_stop = provisional && k == last && st < MAX_STRETCH;
            let (next, stopped) = self.sample_segment(k, cursor.clone(), st, false, may_stop)?;
            cursor = if !stopped && self.ends_short_of_a_reachable_end(k)? {
                // Seeded only from the last pose the solver got stuck on a branch that never
                // gets there: sample this segment again, retrying missed samples from stance.
                // Only then, because the retries cost as much as the first solves.
                self.truncate_to(k, &cursor);
                self.sample_segment(k, cursor, st, true, false)?.0
            } else {
                next
            };
            self.cursors.push(cursor.clone());
        }
        Ok(())
    }

    /// Drops what sampling segments `k..` (the first started at `c`) added.
    fn truncate_to(&mut self, k: usize, c: &Cursor) {
        self.samples.truncate(c.samples);
        self.push_dir.truncate(c.samples);
        self.frames.truncate(c.samples);
        self.segments.truncate(k);
        self.join_gaps.truncate(k.saturating_sub(1));
        self.p90.truncate(k);
        self.peak.truncate(k);
    }

    /// The last sample of segment `k` misses its target, and the target can be reached from
    /// the stance pose.
    fn ends_short_of_a_reachable_end(&mut self, k: usize) -> Result<bool, PlanError> {
        let Some(tip) = self.samples.last().filter(|s| s.segment == k && s.clamped).map(|s| s.tip) else {
            return Ok(false);
        };
        self.reachable_from_stance(k, &tip)
    }

    /// The desired tip pose `tip` of segment `k` can be reached from the stance pose.
    fn reachable_from_stance(&mut self, k: usize, tip: &Pose) -> Result<bool, PlanError> {
        let seg = &self.lb.segments[k];
        let iso = tip.to_isometry();
        let p = iso.translation.vector;
        let target = match seg.orientation {
            OrientationSpec::Free => TipTarget::position(p),
            _ => TipTarget { position: p, orientation: OrientationTarget::TipAxis(iso.rotation * Vector3::x()) },
        };
        let sol = self.leg.ik(&target, &self.leg.stance_joints(), self.ik).map_err(|source| PlanError::Kinematics {
            leg: self.leg.id,
            segment: seg.name.clone(),
            source,
        })?;
        self.ik_solves += 1;
        self.ik_retries += 1;
        Ok(!sol.clamped
            && sol.position_residual <= self.ik.position_tolerance
            && sol.orientation_residual <= self.ik.orientation_tolerance)
    }

    pub fn finish(self) -> LegRun {
        let contact_time = self.cursors.last().and_then(|c| c.contact_time);
        LegRun {
            plan: LegPlan { leg: self.leg.id, segments: self.segments, samples: self.samples, contact_time },
            push_dir: self.push_dir,
            frames: self.frames,
            velocity_ratio: self.peak.iter().copied().fold(0.0, f64::max),
            join_gaps: self.join_gaps,
            ik_solves: self.ik_solves,
            ik_retries: self.ik_retries,
            ik_iterations: self.ik_iterations,
        }
    }

    /// Samples segment `k` from `c`. With `may_stop`, stops once enough ticks ask for joint
    /// speeds that make retiming stretch the segment to [`MAX_STRETCH`] (its recorded
    /// 90th percentile is then a lower bound that still does); the flag says it stopped.
    fn sample_segment(
        &mut self,
        k: usize,
        c: Cursor,
        stretch: f64,
        retry_from_stance: bool,
        may_stop: bool,
    ) -> Result<(Cursor, bool), PlanError> {
        let seg: &SegmentSpec = &self.lb.segments[k];
        if seg.path == PathKind::Joints {
            return Ok((self.sample_joint_path(k, c, stretch)?, false));
        }
        let (leg, dt) = (self.leg, self.dt);
        let vmax = leg.max_velocity();
        let seg_err = |source| PlanError::Curve { segment: seg.name.clone(), source };
        let pts =
            seg.points.iter().map(|p| self.ctx.resolve(p, leg, c.start, self.safe)).collect::<Result<Vec<_>, _>>()?;
        let order = pts.len() - 1;
        let end = pts[order];
        let params: Vec<f64> = match &seg.params {
            Some(p) => p.clone(),
            None => (1..order).map(|i| i as f64 / order as f64).collect(),
        };
        let desired: Vec<(Vector3<f64>, f64)> = pts[1..order].iter().copied().zip(params.iter().copied()).collect();
        let plain = Bezier::through(seg.through, c.start, &desired, end).map_err(seg_err)?;

        let base = match (seg.duration, seg.speed) {
            (Some(d), _) => d,
            (None, Some(v)) => plain.arc_length(64) / v,
            // joint_speed (validated: exactly one of the three): retiming finds the duration.
            (None, None) => plain.arc_length(64) / JOINT_SPEED_GUESS_MPS,
        };
        let ticks = ((base * stretch / dt) - 1e-9).ceil().max(1.0) as u64;
        let duration = ticks as f64 * dt;
        let time = c.ticks_total as f64 * dt;

        let curve = match (&c.prev, seg.join) {
            (Some((pc, pd)), Join::Velocity) if order >= 2 => {
                let v_end = pc.velocity(1.0) / *pd;
                let p1 = c.start + v_end * duration / order as f64;
                let rest = if desired.is_empty() { &desired[..] } else { &desired[1..] };
                Bezier::through_with_p1(seg.through, c.start, p1, rest, end).map_err(seg_err)?
            }
            _ => plain,
        };
        if let Some((pc, _)) = &c.prev {
            self.join_gaps.push((pc.end() - curve.start()).norm());
        }

        let rot_end = match seg.orientation {
            OrientationSpec::Down => {
                let a = c.rot_start * Vector3::x();
                let turn = UnitQuaternion::rotation_between(&a, &-Vector3::z()).unwrap_or_else(|| {
                    // Pointing straight up: turn half a revolution about any level axis.
                    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
                });
                turn * c.rot_start
            }
            OrientationSpec::Keep | OrientationSpec::Free => c.rot_start,
        };
        // Slerp as the geodesic from the start orientation: rotate by a growing part of
        // the difference (no ambiguity at half a turn, unlike a quaternion slerp).
        let r0 = c.rot_start;
        let delta_axis = (rot_end * r0.inverse()).axis_angle();
        let slerp = |t: f64| match delta_axis {
            Some((axis, angle)) => UnitQuaternion::from_axis_angle(&axis, angle * t) * r0,
            None => r0,
        };

        let seg_contact = if seg.contact {
            let first_kp = seg.points[1..order].iter().position(|p| matches!(p.frame, PointFrame::KeyPoint(_)));
            Some(time + first_kp.map(|i| params[i] * duration).unwrap_or(0.0))
        } else {
            None
        };

        let mut step_ratios = self.begin_segment(base, ticks);
        let deriv = curve.derivative();
        let mut q = c.q;
        // The chain at `q`: the last sample's, unless this resamples from an earlier cursor.
        if self.warm.chain().joints() != q {
            // Resampling from an earlier cursor.
            self.warm.set(leg, &q);
        }
        // The joints one sample before `q`, while the two samples up to `q` were reached.
        let mut q_before: Option<[f64; 5]> = None;
        let mut clamped_before = true;
        let mut rot_last = c.rot_start;
        // For `may_stop`: the 90th percentile is ratio number `p90_rank` in ascending order,
        // so once `ticks - p90_rank` ratios would each stretch the segment to the cap, the
        // percentile does too (the stretch rule is monotonic in the ratio).
        let p90_rank = (ticks as usize * 9) / 10;
        let mut capping = 0usize;
        let mut least_capping = f64::INFINITY;
        let mut may_stop = may_stop;
        let mut stopped = false;
        for j in 1..=ticks {
            let t = j as f64 / ticks as f64;
            let p = curve.eval(t);
            let r = slerp(t);
            let target = match seg.orientation {
                OrientationSpec::Free => TipTarget::position(p),
                _ => TipTarget { position: p, orientation: OrientationTarget::TipAxis(r * Vector3::x()) },
            };
            // Seed: the previous sample's joints, moved on by the last step while the samples
            // before were reached (the joints follow the curve smoothly, so the seed starts an
            // order closer). Not after a clamped sample: there the step is along the edge of
            // the workspace, and extrapolating it could carry the seed onto another branch.
            let ik_err = |source| PlanError::Kinematics { leg: leg.id, segment: seg.name.clone(), source };
            let extrapolated: Option<[f64; 5]> = q_before.map(|qb| std::array::from_fn(|i| q[i] + (q[i] - qb[i])));
            // Otherwise from the previous sample's own chain, kept in `warm`.
            let mut sol = leg.ik_warm(&target, extrapolated.as_ref(), &mut self.warm, self.ik).map_err(ik_err)?;
            self.ik_solves += 1;
            self.ik_iterations += sol.iterations;
            let missed = |s: &legi_kinematics::IkOutcome| {
                s.clamped
                    || s.position_residual > self.ik.position_tolerance
                    || s.orientation_residual > self.ik.orientation_tolerance
            };
            if retry_from_stance && missed(&sol) {
                // Near the straight-knee singularity a solver seeded from the last pose can
                // stay on a branch that never reaches the target (a return to stance once ended
                // 9 cm short). The stance pose is on the branch the leg works in: try from there
                // and keep the closer result (a branch change then shows as a fast step, which
                // retiming slows down).
                let alt = leg.ik(&target, &leg.stance_joints(), self.ik).map_err(ik_err)?;
                self.ik_solves += 1;
                self.ik_retries += 1;
                self.ik_iterations += alt.iterations;
                let alt_out = alt.outcome();
                if !missed(&alt_out) || alt.position_residual + 1e-9 < sol.position_residual {
                    sol = alt_out;
                    self.warm.set(leg, &alt.q);
                }
            }
            // Joint speed this step asks for, as a fraction of the limits. Above 1 the
            // step is scaled down as a whole (the tip lags along the same joint-space
            // direction) and the segment gets stretched on the next pass.
            let step = (0..5).map(|i| (sol.q[i] - q[i]).abs() / (dt * vmax[i])).fold(0.0, f64::max);
            step_ratios.push(step);
            if may_stop && next_stretch(stretch, step) >= MAX_STRETCH {
                capping += 1;
                least_capping = least_capping.min(step);
                if capping >= ticks as usize - p90_rank {
                    // Cut short only where the full pass would not have been sampled again
                    // with retries from stance, i.e. where its end target is out of reach from
                    // there (the test `ends_short_of_a_reachable_end` makes).
                    let end = Pose::from_isometry(&Isometry3::from_parts(curve.eval(1.0).into(), slerp(1.0)));
                    if self.reachable_from_stance(k, &end)? {
                        may_stop = false;
                    } else {
                        stopped = true;
                        break;
                    }
                }
            }
            let scale = if step > 1.0 { 1.0 / step } else { 1.0 };
            let limited = scale < 1.0;
            if limited {
                self.warm.set(leg, &std::array::from_fn(|i| leg.limits[i].clamp(q[i] + (sol.q[i] - q[i]) * scale)));
            }
            // The chain at the joints this sample ends at.
            let chain = self.warm.chain();
            let (q_next, reached) = (if limited { chain.joints() } else { sol.q }, chain.tip_pose());
            let (position_residual, orientation_residual) = if limited {
                ((p - reached.translation.vector).norm(), target.orientation.residual(&reached.rotation))
            } else {
                (sol.position_residual, sol.orientation_residual)
            };
            let clamped = sol.clamped
                || position_residual > self.ik.position_tolerance
                || orientation_residual > self.ik.orientation_tolerance;
            q_before = if clamped || clamped_before { None } else { Some(q) };
            clamped_before = clamped;
            q = q_next;
            let sample_time = (c.ticks_total + j) as f64 * dt;
            let rot = if seg.orientation == OrientationSpec::Free { reached.rotation } else { r };
            self.samples.push(Sample {
                time: sample_time,
                segment: k,
                tip: Pose::from_isometry(&Isometry3::from_parts(p.into(), rot)),
                reached: reached.translation.vector.into(),
                joints: q_next,
                position_residual,
                orientation_residual,
                clamped,
            });
            let dir = match seg_contact {
                Some(tc) if sample_time >= tc - 1e-12 => {
                    let v = deriv.eval(t);
                    let h = Vector3::new(v.x, v.y, 0.0);
                    (h.norm() > 1e-12).then(|| h.normalize())
                }
                _ => None,
            };
            self.push_dir.push(dir);
            self.frames.push(*self.warm.chain().frames());
            rot_last = reached.rotation;
        }
        self.end_segment(step_ratios, stopped.then_some(least_capping));

        let residuals = curve.residuals(&desired);
        self.segments.push(SegmentPlan {
            name: seg.name.clone(),
            order: curve.order(),
            through: seg.through,
            join: seg.join,
            orientation: seg.orientation,
            contact: seg.contact,
            control_points: curve.points().iter().map(|p| [p.x, p.y, p.z]).collect(),
            desired_points: desired
                .iter()
                .zip(residuals)
                .map(|((p, t), r)| DesiredPoint { position: [p.x, p.y, p.z], t: *t, residual: r })
                .collect(),
            start_time: time,
            duration,
            retimed: stretch > 1.0,
        });
        let ticks_total = c.ticks_total + ticks;
        let cursor = Cursor {
            q,
            start: curve.end(),
            rot_start: rot_last,
            ticks_total,
            prev: Some((curve, duration)),
            contact_time: c.contact_time.or(seg_contact),
            samples: self.samples.len(),
        };
        Ok((cursor, stopped))
    }
}

impl LegSampler<'_> {
    /// Before sampling a segment of `ticks` (base duration `base`, s): room for it at the
    /// largest stretch, so that resampling it stretched does not move what is already sampled
    /// (these vectors are most of a plan's memory), and the emptied scratch for its per-tick
    /// joint-speed ratios.
    fn begin_segment(&mut self, base: f64, ticks: u64) -> Vec<f64> {
        let room = ((base * MAX_STRETCH / self.dt).ceil().max(ticks as f64) as usize).saturating_add(1);
        self.samples.reserve(room);
        self.push_dir.reserve(room);
        self.frames.reserve(room);
        let mut step_ratios = std::mem::take(&mut self.step_ratios);
        step_ratios.clear();
        step_ratios
    }

    /// After sampling a segment: its 90th-percentile joint-speed ratio (or `p90`, given when
    /// it was cut short) and its peak; the scratch kept for the next.
    fn end_segment(&mut self, mut step_ratios: Vec<f64>, p90: Option<f64>) {
        // Stretch for sustained overspeed, not for a few ticks where the joints jump (a limit
        // engaging, a branch change): those the per-tick limit absorbs, and no duration would
        // remove them. So the 90th percentile decides, not the peak.
        step_ratios.sort_by(|a, b| a.total_cmp(b));
        let p90 = p90.unwrap_or_else(|| step_ratios.get((step_ratios.len() * 9) / 10).copied().unwrap_or(0.0));
        self.p90.push(p90);
        self.peak.push(step_ratios.last().copied().unwrap_or(0.0));
        self.step_ratios = step_ratios;
    }
}

/// The smooth profile of a joints path, 3s^2 - 2s^3: at rest at both ends, its speed peaks at
/// [`JOINT_PROFILE_PEAK`] times the mean halfway.
fn joint_profile(s: f64) -> f64 {
    s * s * (3.0 - 2.0 * s)
}

/// The profile's peak slope, which a `joint_speed` joints path is timed by.
const JOINT_PROFILE_PEAK: f64 = 1.5;

impl LegSampler<'_> {
    /// Samples segment `k`, a joints path, from `c`: every joint from `c.q` to the IK solution
    /// of the end point that is quickest to get to, on [`joint_profile`]. A step over the
    /// joints' speed limit is scaled down as on a tip path (the leg lags its path, and the
    /// retiming stretches the segment).
    fn sample_joint_path(&mut self, k: usize, c: Cursor, stretch: f64) -> Result<Cursor, PlanError> {
        let seg: &SegmentSpec = &self.lb.segments[k];
        let (leg, dt) = (self.leg, self.dt);
        let vmax = leg.max_velocity();
        let end = self.ctx.resolve(&seg.points[1], leg, c.start, self.safe)?;
        let target = match seg.orientation {
            OrientationSpec::Free => TipTarget::position(end),
            OrientationSpec::Down => {
                TipTarget { position: end, orientation: OrientationTarget::TipAxis(-Vector3::z()) }
            }
            OrientationSpec::Keep => {
                TipTarget { position: end, orientation: OrientationTarget::TipAxis(c.rot_start * Vector3::x()) }
            }
        };
        // From where the joints are (the nearest solution) and from stance (the branch the
        // leg works in): of the solutions that reach, the one the joints get to soonest.
        let ik_err = |source| PlanError::Kinematics { leg: leg.id, segment: seg.name.clone(), source };
        let seconds = |q: &[f64; 5]| (0..5).map(|i| (q[i] - c.q[i]).abs() / vmax[i]).fold(0.0, f64::max);
        let mut solve = |seed: &[f64; 5]| -> Result<legi_kinematics::IkOutcome, PlanError> {
            let sol = leg.ik(&target, seed, self.ik).map_err(ik_err)?.outcome();
            self.ik_solves += 1;
            self.ik_iterations += sol.iterations;
            Ok(sol)
        };
        let near = solve(&c.q)?;
        let from_stance = solve(&leg.stance_joints())?;
        let better = match (from_stance.reachable, near.reachable) {
            (true, true) => seconds(&from_stance.q) < seconds(&near.q),
            (a, b) if a != b => a,
            _ => from_stance.position_residual < near.position_residual,
        };
        let goal = if better { from_stance } else { near };
        let dq: [f64; 5] = std::array::from_fn(|i| goal.q[i] - c.q[i]);
        let start_tip = leg.chain(&c.q).tip_pose().translation.vector;
        let base = match (seg.duration, seg.speed, seg.joint_speed) {
            (Some(d), _, _) => d,
            (None, Some(v), _) => (end - start_tip).norm() / v,
            // The profile's peak speed is the fraction asked of the slowest joint's limit.
            (None, None, f) => JOINT_PROFILE_PEAK * seconds(&goal.q) / f.unwrap_or(1.0),
        };
        let ticks = ((base * stretch / dt) - 1e-9).ceil().max(1.0) as u64;
        let duration = ticks as f64 * dt;
        let time = c.ticks_total as f64 * dt;

        let mut step_ratios = self.begin_segment(base, ticks);
        let mut q = c.q;
        let mut rot_last = c.rot_start;
        for j in 1..=ticks {
            let h = joint_profile(j as f64 / ticks as f64);
            let on_path: [f64; 5] = std::array::from_fn(|i| c.q[i] + dq[i] * h);
            let step = (0..5).map(|i| (on_path[i] - q[i]).abs() / (dt * vmax[i])).fold(0.0, f64::max);
            step_ratios.push(step);
            let limited = step > 1.0;
            let q_next: [f64; 5] =
                if limited { std::array::from_fn(|i| q[i] + (on_path[i] - q[i]) / step) } else { on_path };
            self.warm.set(leg, &q_next);
            let reached = self.warm.chain().tip_pose();
            // What the sample asks for: the path's own tip (its end: the end point), and how
            // far the joints are from giving it.
            let last = j == ticks;
            let desired = if limited { leg.chain(&on_path).tip_pose() } else { reached };
            let position = if last { end } else { desired.translation.vector };
            let position_residual = (position - reached.translation.vector).norm();
            let orientation_residual = if last {
                target.orientation.residual(&reached.rotation)
            } else {
                desired.rotation.angle_to(&reached.rotation)
            };
            let clamped =
                position_residual > self.ik.position_tolerance || orientation_residual > self.ik.orientation_tolerance;
            q = q_next;
            self.samples.push(Sample {
                time: (c.ticks_total + j) as f64 * dt,
                segment: k,
                tip: Pose::from_isometry(&Isometry3::from_parts(position.into(), desired.rotation)),
                reached: reached.translation.vector.into(),
                joints: q_next,
                position_residual,
                orientation_residual,
                clamped,
            });
            self.push_dir.push(None);
            self.frames.push(*self.warm.chain().frames());
            rot_last = reached.rotation;
        }
        self.end_segment(step_ratios, None);

        // As a straight line for the plan's record and the join check (a tip path after this
        // one starts from its end point; none may join it by velocity).
        let line =
            Bezier::new(vec![c.start, end]).map_err(|source| PlanError::Curve { segment: seg.name.clone(), source })?;
        if let Some((pc, _)) = &c.prev {
            self.join_gaps.push((pc.end() - line.start()).norm());
        }
        self.segments.push(SegmentPlan {
            name: seg.name.clone(),
            order: 0,
            through: seg.through,
            join: Join::Position,
            orientation: seg.orientation,
            contact: false,
            control_points: vec![[c.start.x, c.start.y, c.start.z], [end.x, end.y, end.z]],
            desired_points: Vec::new(),
            start_time: time,
            duration,
            retimed: stretch > 1.0,
        });
        Ok(Cursor {
            q,
            start: end,
            rot_start: rot_last,
            ticks_total: c.ticks_total + ticks,
            prev: Some((line, duration)),
            contact_time: c.contact_time,
            samples: self.samples.len(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Behaviour, PlanConfig, Planner};
    use legi_kinematics::RobotModel;

    /// A provisional pass may cut the last segment short only where the full pass would
    /// have given it the same stretch: both then resample it identically.
    #[test]
    fn a_segment_cut_short_is_retimed_as_its_full_pass_would_be() {
        let model = RobotModel::bullet();
        let planner = Planner::new(&model, PlanConfig::default()).unwrap();
        let mut cut_somewhere = false;
        for (name, target) in [
            ("push_aside", ObstacleTarget::paper_box()),
            ("push_aside_near", ObstacleTarget::paper_box()),
            ("push_aside", ObstacleTarget::paper_cylinder()),
            ("dual_push", ObstacleTarget::paper_box()),
        ] {
            let behaviour = Behaviour::builtin(name).unwrap();
            let target = target.with_standard_key_points();
            let ctx = Ctx {
                target: Some(&target),
                behaviour: name,
                rotation: target.rotation(),
                clearance: model.body.clearance,
                corridor_half_width: crate::Corridor::for_model(&model, crate::Corridor::MARGIN_M).half_width_m,
                pose: Isometry3::identity(),
            };
            for lb in &behaviour.legs {
                let crate::LegSelector::Leg(id) = lb.leg else { continue };
                let leg = model.leg(id);
                let stretch = vec![1.0; lb.segments.len()];
                let sampler = |provisional| {
                    let mut s = LegSampler::new(
                        leg,
                        lb,
                        &ctx,
                        planner.ik_options(),
                        model.time_delta,
                        leg.stance_joints(),
                        Vec::new(),
                    )
                    .unwrap();
                    s.sample_from(0, &stretch, provisional).unwrap();
                    s
                };
                let (full, short) = (sampler(false), sampler(true));
                let retimed = |s: &LegSampler| s.p90_ratios().iter().map(|&r| next_stretch(1.0, r)).collect::<Vec<_>>();
                assert_eq!(retimed(&full), retimed(&short), "{name} {id}");
                assert!(short.ik_solves <= full.ik_solves);
                if short.samples.len() < full.samples.len() {
                    cut_somewhere = true;
                    assert_eq!(retimed(&short).last(), Some(&MAX_STRETCH), "only a segment bound for the cap is cut");
                }
            }
        }
        assert!(cut_somewhere, "the paper's push_aside on the box is cut short (its sweep is stretched 3x)");
    }
}
