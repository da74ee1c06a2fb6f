//! The checks a plan must pass before it is accepted. Each reports how many samples broke
//! it and when the first did.

use crate::collision::{leg_shapes, link_near, BoxShape, LinkShape, LinksBound};
use crate::config::PlanConfig;
use crate::plan::{Check, CheckStatus};
use crate::planner::StartJoints;
use crate::sampling::LegRun;
use crate::target::ObstacleTarget;
use legi_core::{JointId, LegId};
use legi_kinematics::RobotModel;

/// A tarsus tip's radius, standing or pushing (the Bullet proxy's), m.
const FOOT_RADIUS_M: f64 = 0.012;
/// Positions along the push at which the obstacle's footprint is tested against the feet.
const PUSH_STEPS: usize = 10;

struct Tally {
    failures: usize,
    first: Option<f64>,
    worst: f64,
}

impl Tally {
    fn new() -> Self {
        Tally { failures: 0, first: None, worst: f64::INFINITY }
    }

    fn fail(&mut self, time: f64) {
        self.failures += 1;
        if self.first.is_none() {
            self.first = Some(time);
        }
    }

    fn check(self, name: &str, leg: LegId, on_fail: CheckStatus, detail: String) -> Check {
        Check {
            name: name.to_string(),
            leg: Some(leg),
            status: if self.failures == 0 { CheckStatus::Pass } else { on_fail },
            failures: self.failures,
            first_failure_time: self.first,
            detail,
        }
    }
}

/// How far a leg's push carries the obstacle at most, base_footprint x/y: along the push (first to last sample of intended contact) the obstacle moves
/// no farther than the tip goes past the obstacle's face toward it, plus the tip's radius. None
/// when the leg never means to touch it.
pub(crate) fn pushed_by(leg: &crate::plan::LegPlan, t: &ObstacleTarget) -> Option<[f64; 2]> {
    let tc = leg.contact_time?;
    let pushing: Vec<&crate::plan::Sample> = leg
        .samples
        .iter()
        .filter(|s| s.time + 1e-9 >= tc && leg.segments.get(s.segment).is_some_and(|g| g.contact))
        .collect();
    let (a, b) = (pushing.first()?, pushing.last()?);
    let dir = [b.tip.translation[0] - a.tip.translation[0], b.tip.translation[1] - a.tip.translation[1]];
    let len = dir[0].hypot(dir[1]).max(1e-9);
    let u = [dir[0] / len, dir[1] / len];
    let fp = crate::corridor::footprint(t);
    let face = fp.iter().map(|c| c[0] * u[0] + c[1] * u[1]).fold(f64::INFINITY, f64::min);
    let deepest = pushing
        .iter()
        .map(|s| s.tip.translation[0] * u[0] + s.tip.translation[1] * u[1])
        .fold(f64::NEG_INFINITY, f64::max);
    let carried = (deepest + FOOT_RADIUS_M - face).max(0.0);
    Some([carried * u[0], carried * u[1]])
}

pub(crate) fn run(
    model: &RobotModel,
    config: &PlanConfig,
    runs: &[LegRun],
    start: &StartJoints,
    target: Option<&ObstacleTarget>,
    shapes: &mut Vec<Vec<[LinkShape; 5]>>,
) -> Vec<Check> {
    let mut out = Vec::new();
    let margin = config.collision_margin;
    let clearance = model.body.clearance;
    let body = BoxShape::body(model);
    let obstacle = target.map(|t| BoxShape::obstacle(t, clearance));
    let moving: Vec<LegId> = runs.iter().map(|r| r.plan.leg).collect();
    let still: Vec<([LinkShape; 5], LinksBound)> = LegId::ALL
        .iter()
        .filter(|l| !moving.contains(l))
        .map(|&l| {
            let leg = model.leg(l);
            let sh = leg_shapes(leg, leg.chain(&start.get(l)).frames());
            let bound = LinksBound::of(&sh[1..]);
            (sh, bound)
        })
        .collect();
    let ticks = runs.iter().map(|r| r.plan.samples.len()).max().unwrap_or(0);
    // Shapes of every moving leg at every tick (a leg that has finished holds its last pose),
    // in the buffers given.
    shapes.resize_with(runs.len(), Vec::new);
    for (sh, r) in shapes.iter_mut().zip(runs) {
        let leg = model.leg(r.plan.leg);
        sh.clear();
        sh.extend(r.frames.iter().map(|f| leg_shapes(leg, f)));
    }
    let shapes = &shapes[..runs.len()];

    for (li, r) in runs.iter().enumerate() {
        let leg_id = r.plan.leg;
        let leg = model.leg(leg_id);
        let samples = &r.plan.samples;

        let mut reach = Tally::new();
        let mut worst_residual: f64 = 0.0;
        for s in samples {
            if s.clamped {
                reach.fail(s.time);
                worst_residual = worst_residual.max(s.position_residual);
            }
        }
        let n = samples.len();
        let detail = format!(
            "{} of {n} samples out of reach and clamped to the nearest reachable pose (largest position residual {:.4} m)",
            reach.failures, worst_residual
        );
        let on_fail = if config.allow_clamped { CheckStatus::Warn } else { CheckStatus::Fail };
        out.push(reach.check("reachability", leg_id, on_fail, detail));

        // A push whose tip cannot get to the obstacle moves nothing: refused, not warned.
        let mut contact = Tally::new();
        let mut contact_samples = 0;
        let mut worst_contact: f64 = 0.0;
        let in_contact = |s: &crate::plan::Sample| {
            r.plan.contact_time.is_some_and(|t| s.time + 1e-9 >= t)
                && r.plan.segments.get(s.segment).is_some_and(|seg| seg.contact)
        };
        for s in samples.iter().filter(|s| in_contact(s)) {
            contact_samples += 1;
            worst_contact = worst_contact.max(s.position_residual);
            if s.position_residual > config.contact_reach_tolerance_m {
                contact.fail(s.time);
            }
        }
        let detail = format!(
            "{} of {contact_samples} samples of intended contact miss their tip position by more than {:.3} m (largest {:.4} m): the tip cannot reach the obstacle there",
            contact.failures, config.contact_reach_tolerance_m, worst_contact
        );
        out.push(contact.check("contact_reach", leg_id, CheckStatus::Fail, detail));

        let mut limits = Tally::new();
        for s in samples {
            if !leg.within_limits(&s.joints) || s.joints.iter().any(|v| !v.is_finite()) {
                limits.fail(s.time);
            }
        }
        out.push(limits.check(
            "joint_limits",
            leg_id,
            CheckStatus::Fail,
            "every sample's joint angles within the model's limits".into(),
        ));

        let vmax = leg.max_velocity();
        let dt = model.time_delta;
        let mut vel = Tally::new();
        let mut peak: f64 = 0.0;
        for w in samples.windows(2) {
            let ratio = (0..5).map(|i| (w[1].joints[i] - w[0].joints[i]).abs() / (dt * vmax[i])).fold(0.0, f64::max);
            peak = peak.max(ratio);
            if ratio > 1.0 + 1e-6 {
                vel.fail(w[1].time);
            }
        }
        let detail = format!(
            "joint speeds within max_vel: peak {:.0} % of the limit (the IK asked for up to {:.0} %; steps over the limit are scaled down and the tip lags)",
            100.0 * peak,
            100.0 * r.velocity_ratio
        );
        out.push(vel.check("joint_velocity", leg_id, CheckStatus::Fail, detail));

        let mut cont = Tally::new();
        let worst_gap = r.join_gaps.iter().copied().fold(0.0, f64::max);
        for (k, g) in r.join_gaps.iter().enumerate() {
            if *g > 1e-9 {
                let t = r.plan.segments.get(k + 1).map(|s| s.start_time).unwrap_or(0.0);
                cont.fail(t);
            }
        }
        let max_step = samples
            .windows(2)
            .map(|w| {
                let a = w[0].tip.translation;
                let b = w[1].tip.translation;
                ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2) + (b[2] - a[2]).powi(2)).sqrt()
            })
            .fold(0.0, f64::max);
        let detail = format!("segments join without a jump (largest gap {worst_gap:.1e} m); largest desired tip step per tick {max_step:.4} m");
        out.push(cont.check("continuity", leg_id, CheckStatus::Fail, detail));

        // Body: the coxa link is mounted on it, so only the links beyond it are checked.
        let mut body_t = Tally::new();
        let mut body_min = f64::INFINITY;
        let mut body_link = 0;
        for (s, sh) in samples.iter().zip(&shapes[li]) {
            let mut hit = false;
            for (i, link) in sh.iter().enumerate().skip(1) {
                if let Some(d) = body.near(link, margin) {
                    if d < body_min {
                        body_min = d;
                        body_link = i;
                    }
                    hit |= d <= margin;
                }
            }
            if hit {
                body_t.fail(s.time);
            }
        }
        body_t.worst = body_min;
        let mut detail = near_detail("body box", body_t.worst, margin);
        if body_min.is_finite() {
            detail.push_str(&format!(" ({} link)", JointId::ALL[body_link]));
        }
        out.push(body_t.check("collision_body", leg_id, CheckStatus::Fail, detail));

        let mut legs_t = Tally::new();
        let mut legs_min = f64::INFINITY;
        for tick in 0..ticks {
            // Coxa links meet at the body's centre line inside the body box, so legs are
            // compared from the coxat link outwards.
            let mine = &shapes[li][tick.min(shapes[li].len() - 1)][1..];
            let mine_bound = LinksBound::of(mine);
            let mut hit = false;
            let mut test = |other: &[LinkShape; 5], other_bound: &LinksBound| {
                if !mine_bound.overlaps(other_bound, margin) {
                    return;
                }
                for a in mine {
                    for b in &other[1..] {
                        if let Some(d) = link_near(a, b, margin) {
                            legs_min = legs_min.min(d);
                            hit |= d <= margin;
                        }
                    }
                }
            };
            for (sh, bound) in &still {
                test(sh, bound);
            }
            // Other moving legs, each pair once.
            for oj in (li + 1)..runs.len() {
                let other = &shapes[oj][tick.min(shapes[oj].len() - 1)];
                test(other, &LinksBound::of(&other[1..]));
            }
            if hit {
                legs_t.fail(tick as f64 * dt);
            }
        }
        let detail = near_detail("other legs", legs_min, margin);
        out.push(legs_t.check("collision_legs", leg_id, CheckStatus::Fail, detail));

        if let Some(obs) = &obstacle {
            let mut obs_t = Tally::new();
            let mut obs_min = f64::INFINITY;
            let until = r.plan.contact_time.unwrap_or(f64::INFINITY);
            for (s, sh) in samples.iter().zip(&shapes[li]) {
                if s.time >= until {
                    break;
                }
                let mut hit = false;
                for link in &sh[1..] {
                    if let Some(d) = obs.near(link, margin) {
                        obs_min = obs_min.min(d);
                        hit |= d <= margin;
                    }
                }
                if hit {
                    obs_t.fail(s.time);
                }
            }
            let when = match r.plan.contact_time {
                Some(t) => format!("before intended contact at {t:.2} s"),
                None => "at any time (no contact intended)".to_string(),
            };
            let detail = format!("{}, {when}", near_detail("obstacle", obs_min, margin));
            out.push(obs_t.check("collision_obstacle_before_contact", leg_id, CheckStatus::Fail, detail));

            // The other side: a push that never touches the obstacle will not move it, which
            // is what clamping to the workspace can do to a far obstacle.
            if let Some(tc) = r.plan.contact_time {
                // Distances are only computed within 5 cm (the bounds cut the rest) and the
                // search stops at the first touch.
                let mut nearest = f64::INFINITY;
                'search: for (s, sh) in samples.iter().zip(&shapes[li]) {
                    if s.time < tc || !r.plan.segments.get(s.segment).is_some_and(|g| g.contact) {
                        continue;
                    }
                    // The tarsus, which carries the tip, is what is meant to push.
                    if let Some(d) = obs.near(&sh[4], 0.05) {
                        nearest = nearest.min(d);
                        // Touching means touching here, not the avoidance margin.
                        if nearest <= 0.0 {
                            break 'search;
                        }
                    }
                }
                let touches = nearest <= 0.0;
                out.push(Check {
                    name: "contact_reached".into(),
                    leg: Some(leg_id),
                    status: if touches { CheckStatus::Pass } else { CheckStatus::Warn },
                    failures: usize::from(!touches),
                    first_failure_time: None,
                    detail: if touches {
                        "the tarsus reaches the obstacle during intended contact".into()
                    } else if nearest.is_finite() {
                        format!("the tarsus never reaches the obstacle during intended contact (nearest {nearest:.3} m): the push will not move it")
                    } else {
                        "the tarsus never comes within 5 cm of the obstacle during intended contact: the push will not move it".into()
                    },
                });
            }
        }

        // Where the push carries the obstacle: it must not be pushed onto a standing foot (a box
        // pushed straight right from under the body's front meets the front-right leg).
        if let Some((t, d)) = target.and_then(|t| pushed_by(&r.plan, t).map(|d| (t, d))) {
            {
                let fp = crate::corridor::footprint(t);
                let feet: Vec<(LegId, [f64; 2])> = LegId::ALL
                    .iter()
                    .filter(|l| !moving.contains(l))
                    .map(|l| {
                        let p = model.leg(*l).fk(&start.get(*l)).translation.vector;
                        (*l, [p.x, p.y])
                    })
                    .collect();
                let reach = FOOT_RADIUS_M + config.collision_margin;
                let mut hit: Option<(LegId, f64)> = None;
                for k in 0..=PUSH_STEPS {
                    let f = k as f64 / PUSH_STEPS as f64;
                    let moved: Vec<[f64; 2]> = fp.iter().map(|c| [c[0] + f * d[0], c[1] + f * d[1]]).collect();
                    let hull = legi_kinematics::support::convex_hull(&moved);
                    if let Some((leg, _)) =
                        feet.iter().find(|(_, foot)| legi_kinematics::support::signed_margin(&hull, *foot) > -reach)
                    {
                        hit = Some((*leg, f));
                        break;
                    }
                }
                let detail = match hit {
                    Some((leg, f)) => format!(
                        "pushed {:.3} m the obstacle would meet {leg}'s standing foot {:.0} % of the way",
                        d[0].hypot(d[1]),
                        100.0 * f
                    ),
                    None => format!(
                        "pushed up to {:.3} m the obstacle stays {reach:.3} m clear of every standing foot",
                        d[0].hypot(d[1])
                    ),
                };
                out.push(Check {
                    name: "pushed_clear_of_feet".into(),
                    leg: Some(leg_id),
                    status: if hit.is_some() { CheckStatus::Fail } else { CheckStatus::Pass },
                    failures: usize::from(hit.is_some()),
                    first_failure_time: None,
                    detail,
                });
            }
        }

        let mut floor = Tally::new();
        let mut lowest = f64::INFINITY;
        for s in samples {
            let z = s.reached[2] + clearance;
            lowest = lowest.min(z);
            if z < -config.floor_tolerance {
                floor.fail(s.time);
            }
        }
        let detail = format!(
            "reached tip never more than {:.3} m below the floor (lowest {lowest:.4} m)",
            config.floor_tolerance
        );
        out.push(floor.check("floor", leg_id, CheckStatus::Fail, detail));
    }
    out
}

fn near_detail(what: &str, min: f64, margin: f64) -> String {
    if min.is_finite() {
        format!("clearance to {what} at least {margin:.3} m; nearest approach {min:.4} m")
    } else {
        format!("clearance to {what} at least {margin:.3} m; never near")
    }
}
