//! One simulated trial: a fresh world, one mission, and the paper's judgement of it
//! (Section 3.2). Shared by `agent sim` and `agent experiment`.

use crate::runtime::{Mission, MissionHooks, MissionOutcome, MissionReport, Phase, TickRecord};
use crate::viz::{FrameViz, LegTickViz, ObstacleViz, PlanViz, SegmentViz, TickViz, Viz, VizMsg};
use legi_core::{Clock, DepthFrame, LegId, RobotIo};
use legi_kinematics::RobotModel;
use legi_legipulation::{Behaviour, Plan, PlanConfig, Planner};
use legi_perception::{Detector, FrameReport, PerceptionConfig};
use legi_sim::{Footprint, Scenario, SimRobot};
use nalgebra::Vector3;
use serde::Serialize;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// The corridor the robot walks in: ahead of it, as wide as the body plus a margin on each
/// side. An obstacle whose footprint still overlaps it blocks the path.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Corridor {
    pub half_width_m: f64,
    pub x_from_m: f64,
    pub x_to_m: f64,
}

impl Corridor {
    /// Body width plus `margin` on each side, from the body's front edge to `ahead` m.
    pub fn for_model(model: &RobotModel, margin: f64, ahead: f64) -> Self {
        let front = model.body.center_x + 0.5 * model.body.length;
        Self { half_width_m: 0.5 * model.body.width + margin, x_from_m: front.min(0.2), x_to_m: ahead }
    }

    /// Whether a footprint polygon overlaps the corridor rectangle (separating axes).
    pub fn blocked_by(&self, fp: &Footprint) -> bool {
        if fp.polygon.is_empty() {
            return false;
        }
        let rect = [
            [self.x_from_m, -self.half_width_m],
            [self.x_to_m, -self.half_width_m],
            [self.x_to_m, self.half_width_m],
            [self.x_from_m, self.half_width_m],
        ];
        !separated(&rect, &fp.polygon) && !separated(&fp.polygon, &rect)
    }
}

/// True if an edge normal of `a` separates the convex polygons `a` and `b`.
fn separated(a: &[[f64; 2]], b: &[[f64; 2]]) -> bool {
    let n = a.len();
    (0..n).any(|i| {
        let p = a[i];
        let q = a[(i + 1) % n];
        let axis = [-(q[1] - p[1]), q[0] - p[0]];
        let proj = |v: &[f64; 2]| v[0] * axis[0] + v[1] * axis[1];
        let (amin, amax) =
            a.iter().map(proj).fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
        let (bmin, bmax) =
            b.iter().map(proj).fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
        amax < bmin || bmax < amin
    })
}

#[derive(Debug, Clone, Serialize)]
pub struct TrialOptions {
    pub seed: u64,
    pub supervised: bool,
    /// Corridor margin on each side of the body, m.
    pub corridor_margin_m: f64,
    /// Seconds of standing still before sensing, and after the motion before judging.
    pub settle_s: f64,
    pub behaviour: String,
    /// Pace the simulation to the wall clock (to watch it live).
    pub realtime: bool,
}

impl Default for TrialOptions {
    fn default() -> Self {
        Self {
            seed: 1,
            supervised: false,
            corridor_margin_m: 0.10,
            settle_s: 0.5,
            behaviour: crate::cmd::sim::DEFAULT_BEHAVIOUR.into(),
            realtime: false,
        }
    }
}

/// Per-tick series for the figures.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Traces {
    /// (time s, leg, efforts coxa..tarsus mA) of the manipulating legs.
    pub effort: Vec<(f64, LegId, [f64; 5])>,
    /// (time s, leg, |desired - actual| tip, m).
    pub tip_error: Vec<(f64, LegId, f64)>,
}

#[derive(Debug, Clone, Serialize)]
pub struct TrialResult {
    pub scenario: String,
    pub surface: String,
    pub seed: u64,
    pub outcome: MissionOutcome,
    pub detected: bool,
    pub plan_accepted: Option<bool>,
    pub path_clear: bool,
    pub returned_to_stance: bool,
    /// Largest distance of a manipulating leg's tip from its stance at the end, m.
    pub stance_error_m: f64,
    pub fallen: bool,
    pub motor_shutdowns: usize,
    pub success: bool,
    /// Why it failed, when it did.
    pub failure: Option<String>,
    /// Peak |effort| per joint of the manipulating legs while they manipulate, mA.
    pub peak_effort_ma: [f64; 5],
    pub tip_error_max_m: f64,
    pub tip_error_mean_m: f64,
    /// Object centre moved, m (xy).
    pub object_displacement_m: f64,
    pub min_stability_margin_m: f64,
    pub sim_time_s: f64,
    /// Control ticks of the mission's motions (push and return), as logged per tick.
    pub mission_ticks: usize,
    #[serde(skip)]
    pub traces: Traces,
    #[serde(skip)]
    pub report: Option<MissionReport>,
}

struct Hooks<'a> {
    /// (wall clock at the first tick, robot time then) when pacing to real time.
    pace: Option<Option<(std::time::Instant, f64)>>,
    viz: &'a Viz,
    model: &'a RobotModel,
    traces: Traces,
    frame_seq: i64,
    approve: &'a mut dyn FnMut(&Plan, &str) -> bool,
}

impl MissionHooks<SimRobot> for Hooks<'_> {
    fn frame(&mut self, _robot: &SimRobot, depth: &DepthFrame, detector: &Detector, frame: &FrameReport) {
        if !self.viz.is_on() {
            return;
        }
        self.frame_seq += 1;
        self.viz.send(VizMsg::Frame(frame_viz(
            depth,
            detector,
            frame,
            self.frame_seq,
            &self.viz.frames,
            self.viz.frame_buffer(),
        )));
    }

    fn plan(&mut self, robot: &SimRobot, plan: &Plan, plan_id: &str) {
        if self.viz.is_on() {
            self.viz.send(VizMsg::Plan(Box::new(plan_viz(plan, plan_id, robot.time(), self.model.body.clearance))));
        }
    }

    fn approve(&mut self, plan: &Plan, plan_id: &str) -> bool {
        (self.approve)(plan, plan_id)
    }

    fn tick(&mut self, robot: &SimRobot, _phase: Phase, tick: &TickRecord) {
        if let Some(origin) = &mut self.pace {
            let (wall0, t0) = *origin.get_or_insert((std::time::Instant::now(), tick.time));
            let due = std::time::Duration::from_secs_f64((tick.time - t0).max(0.0));
            if let Some(wait) = due.checked_sub(wall0.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        for leg in LegId::ALL {
            let tr = robot.tip_report(leg);
            if tr.manipulating {
                self.traces.effort.push((tick.time, leg, tick.state.leg_efforts(leg)));
                self.traces.tip_error.push((tick.time, leg, tr.tracking_error_m));
            }
        }
        if self.viz.is_on() {
            self.viz.send(VizMsg::Tick(Box::new(tick_viz(robot, tick))));
        }
    }

    fn event(&mut self, time: f64, level: &'static str, text: &str) {
        self.viz.send(VizMsg::Event { time, level, text: text.to_string() });
    }
}

/// One control tick for Rerun, as the loop hands it over: every leg's joint angles and the
/// manipulating legs' commanded and actual tips and efforts (the logging thread draws them).
pub(crate) fn tick_viz(robot: &SimRobot, tick: &TickRecord) -> TickViz {
    let mut v = TickViz { time: tick.time, ..TickViz::default() };
    for (i, leg) in LegId::ALL.into_iter().enumerate() {
        v.joints[i] = tick.state.leg_positions(leg);
        let tr = robot.tip_report(leg);
        if tr.manipulating {
            v.manipulating[i] = Some(LegTickViz {
                tip_commanded: tr.desired,
                tip_actual: tr.actual,
                efforts: tick.state.leg_efforts(leg),
            });
        }
    }
    v
}

/// An organised cloud in the optical frame back to the z16 image a D435 streams: depth along
/// the optical axis in mm, 0 where there is none.
fn depth_image_mm(cloud: &legi_core::PointCloud, out: &mut Vec<u16>) {
    out.clear();
    out.extend(cloud.points.iter().map(|p| {
        if legi_core::PointCloud::is_valid_point(p) && p[2] > 0.0 {
            (f64::from(p[2]) * 1000.0).round().clamp(0.0, f64::from(u16::MAX)) as u16
        } else {
            0
        }
    }));
}

/// Fills `buf` (a recycled record from `Viz::frame_buffer`, so a steady stream of frames
/// allocates nothing) with one camera frame and what perception made of it. Only copies: the
/// raw points stay in the optical frame and the logging thread moves them.
pub(crate) fn frame_viz(
    depth: &DepthFrame,
    detector: &Detector,
    frame: &FrameReport,
    seq: i64,
    opts: &crate::viz::FrameOptions,
    mut buf: Box<FrameViz>,
) -> Box<FrameViz> {
    let f = &mut *buf;
    f.time = depth.time;
    f.seq = seq;
    f.camera_pose = depth.camera_pose;
    f.raw.clear();
    f.raw.extend(
        depth.cloud.points.iter().step_by(opts.raw_every.max(1)).filter(|p| legi_core::PointCloud::is_valid_point(p)),
    );
    f.voxels.clear();
    f.voxels.extend_from_slice(detector.voxel_centroids());
    f.ground.clear();
    f.ground
        .extend(detector.voxel_centroids().iter().zip(detector.ground_mask()).filter(|(_, g)| **g).map(|(p, _)| *p));
    f.clusters.clear();
    f.clusters.extend(
        detector
            .cluster_labels()
            .iter()
            .zip(detector.non_plane_points())
            .filter(|(l, _)| **l >= 0)
            .map(|(l, p)| (u16::try_from(*l).unwrap_or(u16::MAX), *p)),
    );
    f.obstacle = frame.outcome.as_ref().ok().map(|d| ObstacleViz {
        aabb_min: d.aabb.min,
        aabb_max: d.aabb.max,
        obb_centre: d.obstacle_box.centre,
        obb_half: d.obstacle_box.extents.map(|e| 0.5 * e),
        obb_yaw: d.obstacle_box.yaw,
        label: format!("obstacle ({} voxels)", d.cluster_points),
        key_points: d.key_points.iter().map(|k| (format!("{} {}", k.number, k.name), k.position)).collect(),
    });
    let (w, h) = (depth.cloud.width, depth.cloud.height);
    f.pinhole = (h > 1).then(|| {
        // The simulated D435's intrinsics (87 x 58 degree depth field of view).
        let fx = (f64::from(w) / 2.0 / (43.5f64).to_radians().tan()) as f32;
        let fy = (f64::from(h) / 2.0 / (29.0f64).to_radians().tan()) as f32;
        ([fx, fy, (w as f32 - 1.0) / 2.0, (h as f32 - 1.0) / 2.0], [w, h])
    });
    f.no_target = frame.outcome.as_ref().err().map(|e| e.to_string());
    let mut mm = f.depth_mm.take().map(|(v, _)| v).unwrap_or_default();
    f.depth_mm = (opts.depth_image && h > 1).then(|| {
        depth_image_mm(&depth.cloud, &mut mm);
        (mm, [w, h])
    });
    buf
}

pub(crate) fn plan_viz(plan: &Plan, plan_id: &str, time: f64, clearance: f64) -> PlanViz {
    let up = |p: &[f64; 3]| [p[0], p[1], p[2] + clearance];
    let mut segments = Vec::new();
    let mut failed = Vec::new();
    for leg in &plan.legs {
        for (k, seg) in leg.segments.iter().enumerate() {
            let samples: Vec<_> = leg.samples.iter().filter(|s| s.segment == k).collect();
            segments.push(SegmentViz {
                points: samples.iter().map(|s| up(&s.tip.translation)).collect(),
                control: seg.control_points.iter().map(up).collect(),
                desired: seg.desired_points.iter().map(|d| up(&d.position)).collect(),
                orientation: samples
                    .iter()
                    .step_by(10)
                    .map(|s| {
                        // The tip frame's x axis is the direction the tarsus points.
                        let d = s.tip.to_isometry().rotation * Vector3::x();
                        (up(&s.tip.translation), [d.x, d.y, d.z])
                    })
                    .collect(),
            });
        }
        for c in plan.checks.iter().filter(|c| c.status == legi_legipulation::CheckStatus::Fail) {
            if c.leg.is_some() && c.leg != Some(leg.leg) {
                continue;
            }
            let at = c
                .first_failure_time
                .and_then(|t| leg.samples.iter().find(|s| s.time >= t - 1e-9))
                .map(|s| up(&s.tip.translation));
            if let Some(p) = at {
                failed.push((c.name.clone(), p));
            }
        }
    }
    PlanViz { time, plan_id: plan_id.to_string(), segments, failed }
}

/// Stand still for `seconds`, holding every leg where it is.
fn settle(robot: &mut SimRobot, seconds: f64) -> Result<(), legi_core::RobotError> {
    let ticks = (seconds / robot.control_period()).ceil() as usize;
    for _ in 0..ticks {
        robot.wait_tick()?;
    }
    Ok(())
}

/// Runs one trial of `scenario` and judges it.
#[allow(clippy::too_many_arguments)] // each is one independent input of the trial; a struct would only rename them
pub fn run_trial(
    model: &RobotModel,
    scenario: Scenario,
    options: &TrialOptions,
    behaviour: &Behaviour,
    viz: &Viz,
    clock: &dyn Clock,
    stop: Arc<AtomicBool>,
    approve: &mut dyn FnMut(&Plan, &str) -> bool,
) -> anyhow::Result<TrialResult> {
    let name = scenario.name.clone();
    let surface = format!("{:?}", scenario.surface).to_lowercase();
    let mut robot = SimRobot::new(model.clone(), scenario, options.seed)?;
    settle(&mut robot, options.settle_s)?;
    let start_objects = robot.object_states();

    let mut mission = Mission {
        planner: Planner::new(model, PlanConfig::default())?,
        detector: Detector::new(PerceptionConfig::default())?,
        behaviour: behaviour.clone(),
        alternative: None,
        supervised: options.supervised,
        overload_threshold_ma: model.motor.overload_threshold_ma,
        stop: Arc::clone(&stop),
    };
    let pace = options.realtime.then_some(None);
    let mut hooks = Hooks { pace, viz, model, traces: Traces::default(), frame_seq: 0, approve };
    let plan_id = format!("{name}-s{}-p1", options.seed);
    let report = mission.run(&mut robot, clock, &plan_id, &mut hooks)?;
    if !stop.load(Ordering::SeqCst) {
        settle(&mut robot, options.settle_s)?;
    }

    let snapshot = robot.snapshot();
    let corridor = Corridor::for_model(model, options.corridor_margin_m, 1.0);
    let footprints = robot.obstacle_footprints();
    let path_clear = !footprints.iter().any(|f| corridor.blocked_by(f));
    let end_objects = robot.object_states();
    let displacement = start_objects
        .iter()
        .zip(&end_objects)
        .map(|(a, b)| {
            let (p, q) = (a.pose.translation, b.pose.translation);
            ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt()
        })
        .fold(0.0, f64::max);

    let manip: Vec<LegId> = report.plan.as_ref().map(|p| p.legs.iter().map(|l| l.leg).collect()).unwrap_or_default();
    let stance_error_m = manip
        .iter()
        .map(|leg| {
            let q = robot.joint_states().map(|s| s.leg_positions(*leg)).unwrap_or([f64::NAN; 5]);
            let stance = model.leg(*leg).fk(&model.leg(*leg).stance_joints()).translation.vector;
            (model.leg(*leg).fk(&q).translation.vector - stance).norm()
        })
        .fold(0.0, f64::max);
    let returned = stance_error_m < 0.01;
    // Over the ticks the legs were manipulating, as the paper's figures show them (the
    // standing phase before and after is the stance legs' business).
    let mut peak = [0.0f64; 5];
    for (_, _, e) in &hooks.traces.effort {
        for j in 0..5 {
            peak[j] = peak[j].max(e[j].abs());
        }
    }
    let errs: Vec<f64> = hooks.traces.tip_error.iter().map(|e| e.2).collect();
    let tip_max = errs.iter().copied().fold(0.0, f64::max);
    let tip_mean = if errs.is_empty() { 0.0 } else { errs.iter().sum::<f64>() / errs.len() as f64 };
    let shutdowns = snapshot.shutdowns.len();
    let overloaded = matches!(report.outcome, MissionOutcome::OverloadAborted { .. });
    let failure = if shutdowns > 0 {
        Some(format!("{shutdowns} motor(s) shut down"))
    } else if snapshot.fallen {
        Some("the robot tipped over (stability margin < 0)".to_string())
    } else if overloaded && returned {
        None
    } else if overloaded {
        Some("overload detected but the leg did not get back to stance".to_string())
    } else if !path_clear {
        Some(match &report.outcome {
            MissionOutcome::NothingToManipulate { reason } => {
                format!("nothing detected ({reason}) and the path is blocked")
            }
            MissionOutcome::PlanRejected { failed } => format!("plan rejected: {}", failed.join("; ")),
            MissionOutcome::NotApproved => "plan not approved".to_string(),
            MissionOutcome::Stopped { reason } => format!("stopped ({reason}) with the path still blocked"),
            _ => "the object still blocks the path".to_string(),
        })
    } else {
        None
    };
    let mission_ticks = report.push.as_ref().map_or(0, |e| e.ticks) + report.recovery.as_ref().map_or(0, |e| e.ticks);
    let verdict = match &failure {
        None => format!("success: path {}", if path_clear { "clear" } else { "blocked, overload handled" }),
        Some(f) => format!("failure: {f}"),
    };
    viz.send(VizMsg::Event {
        time: robot.time(),
        level: if failure.is_none() { "INFO" } else { "WARN" },
        text: verdict,
    });
    Ok(TrialResult {
        scenario: name,
        surface,
        seed: options.seed,
        detected: report.frame.outcome.is_ok(),
        plan_accepted: report.plan.as_ref().map(|p| p.accepted),
        outcome: report.outcome.clone(),
        path_clear,
        returned_to_stance: returned,
        stance_error_m,
        fallen: snapshot.fallen,
        motor_shutdowns: shutdowns,
        success: failure.is_none(),
        failure,
        peak_effort_ma: peak,
        tip_error_max_m: tip_max,
        tip_error_mean_m: tip_mean,
        object_displacement_m: displacement,
        min_stability_margin_m: snapshot.min_margin_m,
        sim_time_s: robot.time(),
        mission_ticks,
        traces: hooks.traces,
        report: Some(report),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fp(poly: Vec<[f64; 2]>) -> Footprint {
        Footprint { name: "o".into(), polygon: poly, top_m: 0.1 }
    }

    #[test]
    fn corridor_overlap() {
        let c = Corridor { half_width_m: 0.17, x_from_m: 0.2, x_to_m: 1.0 };
        let square = |x: f64, y: f64, h: f64| fp(vec![[x - h, y - h], [x + h, y - h], [x + h, y + h], [x - h, y + h]]);
        assert!(c.blocked_by(&square(0.5, 0.0, 0.1)));
        assert!(c.blocked_by(&square(0.5, -0.25, 0.1)), "reaches in to y = -0.15");
        assert!(!c.blocked_by(&square(0.5, -0.30, 0.1)), "all beyond y = -0.17");
        assert!(!c.blocked_by(&square(1.3, 0.0, 0.1)), "beyond the look-ahead");
        assert!(!c.blocked_by(&fp(vec![])));
    }
}
