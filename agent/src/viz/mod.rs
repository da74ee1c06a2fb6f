//! Rerun: what a robot saw and did, live or in a `.rrd` file. Only observes: with no sink the
//! agent runs exactly the same.
//!
//! Logging happens on threads of their own behind a bounded queue: the control loop hands over
//! plain data (joint angles, tip reports, copies of perception's results) and never waits or
//! makes a system call for it; the logging thread drains the queue on its own timer, computes
//! the geometry (forward kinematics, the raw cloud in the robot frame) and runs, with rerun's
//! threads, at the lowest CPU priority. What does not fit in the queue is dropped and counted.
//!
//! Entity paths (all under the robot's id, so one viewer can show a fleet; positions in the
//! robot's base_footprint frame: x forward, y left, z up, floor at z = 0):
//!
//! | path | archetype | when |
//! |---|---|---|
//! | `ROBOT/camera` | Transform3D + Pinhole | per frame |
//! | `ROBOT/camera/depth` | DepthImage (16-bit mm, meter = 1000), with `--rerun-depth` | per frame |
//! | `ROBOT/perception/raw` | Points3D (every n-th raw point, `--rerun-raw-every`, default 16) | per frame |
//! | `ROBOT/perception/voxels` | Points3D | per frame |
//! | `ROBOT/perception/ground` | Points3D (ground-plane inliers) | per frame |
//! | `ROBOT/perception/clusters` | Points3D, class id = cluster | per frame |
//! | `ROBOT/perception/obstacle/aabb`, `.../obb` | Boxes3D with label | per frame with a detection |
//! | `ROBOT/perception/key_points` | Points3D with names | per frame with a detection |
//! | `ROBOT/plan/segment_K` | LineStrips3D | per plan |
//! | `ROBOT/plan/control_points`, `.../desired_points` | Points3D | per plan |
//! | `ROBOT/plan/orientation` | Arrows3D (tip direction along the plan) | per plan |
//! | `ROBOT/plan/failed_checks` | Points3D labelled with the check | per plan |
//! | `ROBOT/plan/footholds` | Points3D, where a walking plan puts its feet down | per plan that walks |
//! | `ROBOT/robot` | Transform3D, the body's pose from where it started | per tick while it changes |
//! | `ROBOT/robot/body` | LineStrips3D, the body box's edges | once, static |
//! | `ROBOT/robot/legs` | LineStrips3D from forward kinematics | per tick |
//! | `ROBOT/robot/tip_commanded`, `.../tip_actual` | Points3D | per tick |
//! | `ROBOT/effort/LEG/JOINT` | Scalars, mA | per tick |
//! | `ROBOT/effort/limits/{threshold,-threshold,shutdown,-shutdown}` | Scalars | per tick |
//! | `ROBOT/events` | TextLog | per event |
//!
//! Timelines: `robot_time` (the robot's own clock, s) and `frame` (camera frame sequence, on
//! the per-frame entities). Ticks are sent in batches of 25 as columns (one chunk per entity),
//! so a viewer sees them up to 0.25 s late (events at once).

mod convert;
mod log;
mod observer;
mod sink;

pub use convert::{frame_viz, plan_viz, tick_viz, RobotView};
pub use log::{FrameViz, LegTickViz, ObstacleViz, PlanViz, SegmentViz, TickViz, VizMsg};
pub use observer::RerunObserver;
pub use sink::{log_thread_nice, FrameOptions, SinkSpec, Viz, VizStats, LOG_THREAD_NICE};
