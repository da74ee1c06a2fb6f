//! The loop's records as the logging thread's plain data: a camera frame and what perception
//! made of it, a plan, a control tick. Only copies on the loop's thread; the geometry is done on
//! the logging thread (see `log`).

use super::log::{FrameViz, LegTickViz, ObstacleViz, PlanViz, SegmentViz, TickViz};
use super::FrameOptions;
use legi_core::{BodyPose, DepthFrame, LegId, RobotState};
use legi_legipulation::motion::TickRecord;
use legi_legipulation::Plan;
use legi_perception::{Detector, FrameReport};
use legi_sim::SimRobot;
use nalgebra::Vector3;

/// What Rerun draws of a robot beyond its joints: where its body stands and, for a leg it
/// manipulates, the tip commanded and the tip as measured (base_link).
pub trait RobotView {
    /// The body's pose over where it started.
    fn body_pose(&self) -> BodyPose;
    /// A manipulating leg's commanded and actual tip, base_link, m; None for a standing leg.
    fn manipulated_tip(&self, leg: LegId, state: &RobotState) -> Option<([f64; 3], [f64; 3])>;
}

impl RobotView for SimRobot {
    fn body_pose(&self) -> BodyPose {
        SimRobot::body_pose(self)
    }

    fn manipulated_tip(&self, leg: LegId, _state: &RobotState) -> Option<([f64; 3], [f64; 3])> {
        let tr = self.tip_report(leg);
        tr.manipulating.then_some((tr.desired, tr.actual))
    }
}

impl RobotView for legi_ros2::robot::RosRobot {
    fn body_pose(&self) -> BodyPose {
        // OpenSHC walks and poses its body itself; legi does not command it.
        BodyPose::NEUTRAL
    }

    fn manipulated_tip(&self, leg: LegId, state: &RobotState) -> Option<([f64; 3], [f64; 3])> {
        let target = self.tip_target(leg)?;
        let actual = self.model().leg(leg).fk(&state.leg_positions(leg)).translation.vector;
        Some((target.into(), actual.into()))
    }
}

impl<R: RobotView> RobotView for legi_ros2::bag::CameraReplay<R> {
    fn body_pose(&self) -> BodyPose {
        self.robot.body_pose()
    }

    fn manipulated_tip(&self, leg: LegId, state: &RobotState) -> Option<([f64; 3], [f64; 3])> {
        self.robot.manipulated_tip(leg, state)
    }
}

/// One control tick for Rerun, as the loop hands it over: every leg's joint angles and the
/// manipulating legs' commanded and actual tips and efforts (the logging thread draws them).
pub fn tick_viz<R: RobotView>(robot: &R, tick: &TickRecord) -> TickViz {
    let mut v = TickViz { time: tick.time, body: robot.body_pose(), ..TickViz::default() };
    for (i, leg) in LegId::ALL.into_iter().enumerate() {
        v.joints[i] = tick.state.leg_positions(leg);
        if let Some((tip_commanded, tip_actual)) = robot.manipulated_tip(leg, &tick.state) {
            v.manipulating[i] = Some(LegTickViz { tip_commanded, tip_actual, efforts: tick.state.leg_efforts(leg) });
        }
    }
    v
}

/// An organised cloud in the optical frame back to the z16 image a D435 streams: depth along
/// the optical axis in mm, 0 where there is none.
fn depth_image_mm(cloud: legi_core::CloudView<'_>, out: &mut Vec<u16>) {
    out.clear();
    out.extend(cloud.iter().map(|p| {
        if legi_core::PointCloud::is_valid_point(&p) && p[2] > 0.0 {
            (f64::from(p[2]) * 1000.0).round().clamp(0.0, f64::from(u16::MAX)) as u16
        } else {
            0
        }
    }));
}

/// Fills `buf` (a recycled record from `Viz::frame_buffer`, so a steady stream of frames
/// allocates nothing) with one camera frame and what perception made of it. Only copies: the
/// raw points stay in the optical frame and the logging thread moves them.
pub fn frame_viz(
    depth: &DepthFrame,
    detector: &Detector,
    frame: &FrameReport,
    seq: i64,
    opts: &FrameOptions,
    mut buf: Box<FrameViz>,
) -> Box<FrameViz> {
    let f = &mut *buf;
    f.time = depth.time;
    f.seq = seq;
    f.camera_pose = depth.camera_pose;
    f.raw.clear();
    f.raw
        .extend(depth.cloud.view().iter().step_by(opts.raw_every.max(1)).filter(legi_core::PointCloud::is_valid_point));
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
    let (w, h) = (depth.cloud.width(), depth.cloud.height());
    f.pinhole = (h > 1).then(|| {
        // The simulated D435's intrinsics (87 x 58 degree depth field of view).
        let fx = (f64::from(w) / 2.0 / (43.5f64).to_radians().tan()) as f32;
        let fy = (f64::from(h) / 2.0 / (29.0f64).to_radians().tan()) as f32;
        ([fx, fy, (w as f32 - 1.0) / 2.0, (h as f32 - 1.0) / 2.0], [w, h])
    });
    f.no_target = frame.outcome.as_ref().err().map(|e| e.to_string());
    let mut mm = f.depth_mm.take().map(|(v, _)| v).unwrap_or_default();
    f.depth_mm = (opts.depth_image && h > 1).then(|| {
        depth_image_mm(depth.cloud.view(), &mut mm);
        (mm, [w, h])
    });
    buf
}

/// A plan for Rerun, logged at robot clock `time` (s): each segment's samples, control and
/// desired points and, every 10th sample, the direction the tip points; and each failed check at
/// the tip where it first fails (a check that names no leg, at every leg's). The plan is in
/// base_link; everything is moved to base_footprint by raising it `clearance` (the body
/// clearance, m).
pub fn plan_viz(plan: &Plan, plan_id: &str, time: f64, clearance: f64) -> PlanViz {
    // A posed or walking plan's samples are in the body's frame where it is at that sample;
    // drawn where the robot stood when the plan began.
    let body_at = |k: usize| {
        let pose = plan.posing.as_ref().and_then(|p| p.body.get(k)).copied().unwrap_or_default();
        legi_legipulation::posing::pose_isometry(&pose)
    };
    let place = |iso: &nalgebra::Isometry3<f64>, p: &[f64; 3]| {
        let q = iso * nalgebra::Point3::new(p[0], p[1], p[2]);
        [q.x, q.y, q.z + clearance]
    };
    let mut segments = Vec::new();
    let mut failed = Vec::new();
    for leg in &plan.legs {
        for (k, seg) in leg.segments.iter().enumerate() {
            let samples: Vec<(usize, _)> = leg.samples.iter().enumerate().filter(|(_, s)| s.segment == k).collect();
            let seg_body = body_at(samples.first().map_or(0, |(i, _)| *i));
            segments.push(SegmentViz {
                points: samples.iter().map(|(i, s)| place(&body_at(*i), &s.tip.translation)).collect(),
                control: seg.control_points.iter().map(|p| place(&seg_body, p)).collect(),
                desired: seg.desired_points.iter().map(|d| place(&seg_body, &d.position)).collect(),
                orientation: samples
                    .iter()
                    .step_by(10)
                    .map(|(i, s)| {
                        // The tip frame's x axis is the direction the tarsus points.
                        let iso = body_at(*i);
                        let d = iso.rotation * (s.tip.to_isometry().rotation * Vector3::x());
                        (place(&iso, &s.tip.translation), [d.x, d.y, d.z])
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
                .and_then(|t| leg.samples.iter().enumerate().find(|(_, s)| s.time >= t - 1e-9))
                .map(|(i, s)| place(&body_at(i), &s.tip.translation));
            if let Some(p) = at {
                failed.push((c.name.clone(), p));
            }
        }
    }
    let footholds =
        plan.posing.as_ref().map_or_else(Vec::new, |p| p.steps.iter().map(|s| [s.to[0], s.to[1], 0.0]).collect());
    PlanViz { time, plan_id: plan_id.to_string(), segments, failed, footholds }
}
