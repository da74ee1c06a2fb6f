//! Turning the agent's plain records into Rerun archetypes.

use legi_core::Pose;

/// One camera frame and what perception made of it. Points in base_footprint.
#[derive(Debug, Clone, Default)]
pub struct FrameViz {
    /// Robot clock at capture, s.
    pub time: f64,
    /// The frame's number on the `frame` timeline (the observer counts from 1).
    pub seq: i64,
    /// The camera's optical frame in base_footprint, as the robot reported it with the frame.
    pub camera_pose: Pose,
    /// fx, fy, cx, cy and the image size, when the camera is a known pinhole.
    pub pinhole: Option<([f32; 4], [u32; 2])>,
    /// Every n-th valid raw point, in the camera's optical frame (moved to base_footprint here,
    /// on the logging thread).
    pub raw: Vec<[f32; 3]>,
    /// Voxel-grid centroids, m.
    pub voxels: Vec<[f32; 3]>,
    /// The voxel centroids that are ground-plane inliers, m.
    pub ground: Vec<[f32; 3]>,
    /// Points with their cluster number.
    pub clusters: Vec<(u16, [f32; 3])>,
    /// The obstacle to manipulate, when perception found one.
    pub obstacle: Option<ObstacleViz>,
    /// Why there is nothing to manipulate, when there is not.
    pub no_target: Option<String>,
    /// The depth image, mm (0 = no depth), row-major, with its size; when asked for.
    pub depth_mm: Option<(Vec<u16>, [u32; 2])>,
}

/// The detected obstacle as drawn: the raw cluster's box, the obstacle box and the key
/// points. base_footprint, m.
#[derive(Debug, Clone, Default)]
pub struct ObstacleViz {
    /// The raw cluster box's low corner (smallest x, y, z).
    pub aabb_min: [f64; 3],
    /// Its high corner (largest x, y, z).
    pub aabb_max: [f64; 3],
    /// Centre of the obstacle box (the cluster extended down to the ground plane, yawed to
    /// its footprint).
    pub obb_centre: [f64; 3],
    /// Half its extents: depth (along the box's forward axis), width, height.
    pub obb_half: [f64; 3],
    /// Its yaw, rad: perception's, about the ground plane's normal from the robot's x axis;
    /// drawn as a turn about z.
    pub obb_yaw: f64,
    /// Text on both boxes, e.g. `obstacle (412 voxels)`.
    pub label: String,
    /// The key contact points: "NUMBER NAME" and position.
    pub key_points: Vec<(String, [f64; 3])>,
}

/// One Bezier segment of a leg's plan as drawn, base_footprint, m.
#[derive(Debug, Clone, Default)]
pub struct SegmentViz {
    /// The sampled curve.
    pub points: Vec<[f64; 3]>,
    /// The segment's control points.
    pub control: Vec<[f64; 3]>,
    /// The points the behaviour asked the curve to pass through (for a segment without
    /// through-points, its raw control points).
    pub desired: Vec<[f64; 3]>,
    /// Tip position and the unit direction the tip points along.
    pub orientation: Vec<([f64; 3], [f64; 3])>,
}

/// One plan as drawn: every leg's segments and where its failed checks fail. base_footprint, m.
#[derive(Debug, Clone, Default)]
pub struct PlanViz {
    /// Robot clock when the plan was logged, s.
    pub time: f64,
    /// The plan's id, as the loop published it; labels the segments.
    pub plan_id: String,
    /// Every segment of every leg, leg after leg, each leg's in order.
    pub segments: Vec<SegmentViz>,
    /// Failed checks: name and where along the plan.
    pub failed: Vec<(String, [f64; 3])>,
    /// Where a walking plan puts its feet down, in step order.
    pub footholds: Vec<[f64; 3]>,
}

/// One control tick as the loop hands it over: plain joint angles and tip reports, no geometry.
/// Forward kinematics, the body outline and entity names are made on the logging thread.
#[derive(Debug, Clone, Copy, Default)]
pub struct TickViz {
    /// Robot clock at the tick, s.
    pub time: f64,
    /// Joint angles of every leg (LegId order), coxa..tarsus, rad.
    pub joints: [[f64; 5]; 6],
    /// Per leg (LegId order), while it manipulates: its tips and efforts.
    pub manipulating: [Option<LegTickViz>; 6],
    /// The body's pose from where the robot started (posed or walking).
    pub body: legi_core::BodyPose,
}

/// A manipulating leg's tick: tips in base_link (as the robot reports them), efforts in mA.
#[derive(Debug, Clone, Copy, Default)]
pub struct LegTickViz {
    /// Forward kinematics of the commanded joint angles: where the tip was told to be, m.
    pub tip_commanded: [f64; 3],
    /// Where the tip really is, m.
    pub tip_actual: [f64; 3],
    /// Joint efforts, coxa..tarsus, mA (signed).
    pub efforts: [f64; 5],
}

/// What the logging thread knows of the robot it draws: its model and the body outline (the
/// same every tick: the body is rigid), in base_footprint.
pub(super) struct Scene {
    model: legi_kinematics::RobotModel,
    body: Vec<Vec<[f32; 3]>>,
    /// The body pose last logged as `ROBOT/robot`'s transform.
    logged_body: std::cell::Cell<legi_core::BodyPose>,
}

impl Scene {
    pub(super) fn new(model: legi_kinematics::RobotModel) -> Self {
        let b = &model.body;
        let (x0, x1) = ((b.center_x - 0.5 * b.length) as f32, (b.center_x + 0.5 * b.length) as f32);
        let (y0, y1) = ((-0.5 * b.width) as f32, (0.5 * b.width) as f32);
        let (z0, z1) = ((b.clearance - 0.5 * b.height) as f32, (b.clearance + 0.5 * b.height) as f32);
        let ring = |z: f32| vec![[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z], [x0, y0, z]];
        let mut body = vec![ring(z0), ring(z1)];
        for (x, y) in [(x0, y0), (x1, y0), (x1, y1), (x0, y1)] {
            body.push(vec![[x, y, z0], [x, y, z1]]);
        }
        Self { model, body, logged_body: std::cell::Cell::new(legi_core::BodyPose::NEUTRAL) }
    }
}

/// What the loop hands the logging thread, one message at a time (boxed, so a message is a
/// pointer's size in the queue).
#[derive(Debug, Clone)]
pub enum VizMsg {
    /// A camera frame and what perception made of it; the record goes back for reuse.
    Frame(Box<FrameViz>),
    /// A plan, when it is made (clears the previous plan's entities).
    Plan(Box<PlanViz>),
    /// A control tick; logged in a batch of 25, or sooner once the oldest has waited 0.25 s.
    Tick(Box<TickViz>),
    /// A line for the event log, logged at once.
    Event {
        /// Robot clock, s.
        time: f64,
        /// Rerun's text-log level: "INFO", "WARN" or "ERROR".
        level: &'static str,
        /// The event's text.
        text: String,
    },
}

fn p32(p: &[f64; 3]) -> [f32; 3] {
    [p[0] as f32, p[1] as f32, p[2] as f32]
}

fn warn_on_error(r: rerun::RecordingStreamResult<()>) {
    if let Err(e) = r {
        eprintln!("warning: rerun logging failed: {e}");
    }
}

fn set_time(rec: &rerun::RecordingStream, t: f64) {
    rec.set_duration_secs("robot_time", t);
}

/// Control ticks logged together, as columns (0.25 s at 100 Hz), and the longest a tick waits
/// for its batch.
const TICK_BATCH: usize = 25;
const TICK_LAG: std::time::Duration = std::time::Duration::from_millis(250);

/// The logging thread's side: the stream, what it draws, and the control ticks waiting for
/// their batch.
pub(super) struct Logger {
    rec: rerun::RecordingStream,
    robot: String,
    scene: Scene,
    ticks: Vec<TickViz>,
    /// When the oldest waiting tick arrived.
    oldest: Option<std::time::Instant>,
}

impl Logger {
    /// Sends the layout and what never moves, and starts logging.
    pub(super) fn new(rec: rerun::RecordingStream, robot: String, scene: Scene) -> Self {
        send_blueprint(&rec, &robot);
        warn_on_error(
            rec.log_static(format!("{robot}/robot/body"), &rerun::LineStrips3D::new(scene.body.iter().cloned())),
        );
        Self { rec, robot, scene, ticks: Vec::with_capacity(TICK_BATCH), oldest: None }
    }

    /// Logs one message; a tick waits for its batch. A frame record is handed back for reuse.
    pub(super) fn log(&mut self, msg: VizMsg) -> Option<Box<FrameViz>> {
        let (rec, robot) = (&self.rec, self.robot.as_str());
        match msg {
            VizMsg::Tick(t) => {
                self.ticks.push(*t);
                self.oldest.get_or_insert_with(std::time::Instant::now);
                if self.ticks.len() >= TICK_BATCH {
                    self.flush_ticks();
                }
                None
            }
            VizMsg::Frame(f) => {
                log_frame(rec, robot, &f);
                Some(f)
            }
            VizMsg::Plan(p) => {
                log_plan(rec, robot, &p);
                None
            }
            VizMsg::Event { time, level, text } => {
                set_time(rec, time);
                warn_on_error(
                    rec.log(format!("{robot}/events"), &rerun::TextLog::new(text.as_str()).with_level(level)),
                );
                None
            }
        }
    }

    /// Sends the waiting ticks once the oldest has waited `TICK_LAG`: a robot that stops
    /// ticking still shows its last ticks.
    pub(super) fn flush_stale(&mut self) {
        if self.oldest.is_some_and(|t| t.elapsed() >= TICK_LAG) {
            self.flush_ticks();
        }
    }

    /// Sends what waits and flushes every sink (bounded: a gRPC sink whose viewer went away
    /// would block forever; a file is flushed well within it).
    pub(super) fn finish(mut self) {
        self.flush_ticks();
        if let Err(e) = self.rec.flush_with_timeout(std::time::Duration::from_secs(10)) {
            eprintln!("warning: rerun flush failed: {e}");
        }
    }

    fn flush_ticks(&mut self) {
        log_ticks(&self.rec, &self.robot, &self.scene, &self.ticks);
        self.ticks.clear();
        self.oldest = None;
    }
}

fn log_frame(rec: &rerun::RecordingStream, robot: &str, f: &FrameViz) {
    set_time(rec, f.time);
    rec.set_time_sequence("frame", f.seq);
    let [x, y, z] = f.camera_pose.translation;
    let [w, qx, qy, qz] = f.camera_pose.rotation;
    let tf = rerun::Transform3D::from_translation_rotation(
        [x as f32, y as f32, z as f32],
        rerun::Quaternion::from_xyzw([qx as f32, qy as f32, qz as f32, w as f32]),
    );
    warn_on_error(rec.log(format!("{robot}/camera"), &tf));
    if let Some(([fx, fy, cx, cy], [w, h])) = f.pinhole {
        let pin = rerun::Pinhole::from_focal_length_and_resolution([fx, fy], [w as f32, h as f32])
            .with_principal_point([cx, cy]);
        warn_on_error(rec.log(format!("{robot}/camera"), &pin));
    }
    if let Some((mm, [w, h])) = &f.depth_mm {
        let bytes: Vec<u8> = mm.iter().flat_map(|v| v.to_le_bytes()).collect();
        let img = rerun::DepthImage::from_gray16(bytes, [*w, *h]).with_meter(1000.0);
        warn_on_error(rec.log(format!("{robot}/camera/depth"), &img));
    }
    let pts = |name: &str, p: &[[f32; 3]], rgb: [u8; 3]| {
        let arch = rerun::Points3D::new(p.iter().copied())
            .with_colors([rerun::Color::from_rgb(rgb[0], rgb[1], rgb[2])])
            .with_radii([0.002f32]);
        warn_on_error(rec.log(format!("{robot}/perception/{name}"), &arch));
    };
    let iso = f.camera_pose.to_isometry();
    let raw: Vec<[f32; 3]> = f
        .raw
        .iter()
        .map(|p| {
            let q = iso * nalgebra::Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            [q.x as f32, q.y as f32, q.z as f32]
        })
        .collect();
    pts("raw", &raw, [150, 150, 150]);
    pts("voxels", &f.voxels, [90, 160, 230]);
    pts("ground", &f.ground, [80, 180, 80]);
    let clusters = rerun::Points3D::new(f.clusters.iter().map(|(_, p)| *p))
        .with_class_ids(f.clusters.iter().map(|(c, _)| *c))
        .with_radii([0.004f32]);
    warn_on_error(rec.log(format!("{robot}/perception/clusters"), &clusters));
    match &f.obstacle {
        Some(o) => {
            let c = [
                0.5 * (o.aabb_min[0] + o.aabb_max[0]),
                0.5 * (o.aabb_min[1] + o.aabb_max[1]),
                0.5 * (o.aabb_min[2] + o.aabb_max[2]),
            ];
            let h = [
                0.5 * (o.aabb_max[0] - o.aabb_min[0]),
                0.5 * (o.aabb_max[1] - o.aabb_min[1]),
                0.5 * (o.aabb_max[2] - o.aabb_min[2]),
            ];
            let aabb = rerun::Boxes3D::from_centers_and_half_sizes([p32(&c)], [p32(&h)])
                .with_labels([format!("{} (AABB)", o.label)])
                .with_colors([rerun::Color::from_rgb(255, 200, 0)]);
            warn_on_error(rec.log(format!("{robot}/perception/obstacle/aabb"), &aabb));
            let (s, cz) = ((o.obb_yaw * 0.5).sin() as f32, (o.obb_yaw * 0.5).cos() as f32);
            let obb = rerun::Boxes3D::from_centers_and_half_sizes([p32(&o.obb_centre)], [p32(&o.obb_half)])
                .with_quaternions([rerun::Quaternion::from_xyzw([0.0, 0.0, s, cz])])
                .with_labels([o.label.clone()])
                .with_colors([rerun::Color::from_rgb(255, 80, 0)]);
            warn_on_error(rec.log(format!("{robot}/perception/obstacle/obb"), &obb));
            let kp = rerun::Points3D::new(o.key_points.iter().map(|(_, p)| p32(p)))
                .with_labels(o.key_points.iter().map(|(n, _)| n.clone()))
                .with_colors([rerun::Color::from_rgb(230, 20, 20)])
                .with_radii([0.008f32]);
            warn_on_error(rec.log(format!("{robot}/perception/key_points"), &kp));
        }
        None => {
            // A frame with nothing to manipulate must not leave the last frame's box on screen.
            warn_on_error(rec.log(format!("{robot}/perception/obstacle"), &rerun::Clear::recursive()));
            warn_on_error(rec.log(format!("{robot}/perception/key_points"), &rerun::Clear::flat()));
        }
    }
}

fn log_plan(rec: &rerun::RecordingStream, robot: &str, p: &PlanViz) {
    set_time(rec, p.time);
    warn_on_error(rec.log(format!("{robot}/plan"), &rerun::Clear::recursive()));
    for (k, s) in p.segments.iter().enumerate() {
        let strip = rerun::LineStrips3D::new([s.points.iter().map(p32).collect::<Vec<_>>()])
            .with_labels([format!("{} segment {k}", p.plan_id)]);
        warn_on_error(rec.log(format!("{robot}/plan/segment_{k}"), &strip));
    }
    let control: Vec<[f32; 3]> = p.segments.iter().flat_map(|s| s.control.iter().map(p32)).collect();
    let desired: Vec<[f32; 3]> = p.segments.iter().flat_map(|s| s.desired.iter().map(p32)).collect();
    warn_on_error(rec.log(
        format!("{robot}/plan/control_points"),
        &rerun::Points3D::new(control).with_colors([rerun::Color::from_rgb(200, 0, 200)]).with_radii([0.006f32]),
    ));
    warn_on_error(rec.log(
        format!("{robot}/plan/desired_points"),
        &rerun::Points3D::new(desired).with_colors([rerun::Color::from_rgb(0, 200, 200)]).with_radii([0.006f32]),
    ));
    let arrows: Vec<&([f64; 3], [f64; 3])> = p.segments.iter().flat_map(|s| s.orientation.iter()).collect();
    let arch = rerun::Arrows3D::from_vectors(
        arrows.iter().map(|(_, d)| [d[0] as f32 * 0.03, d[1] as f32 * 0.03, d[2] as f32 * 0.03]),
    )
    .with_origins(arrows.iter().map(|(o, _)| p32(o)));
    warn_on_error(rec.log(format!("{robot}/plan/orientation"), &arch));
    if !p.footholds.is_empty() {
        let feet = rerun::Points3D::new(p.footholds.iter().map(p32))
            .with_colors([rerun::Color::from_rgb(255, 200, 0)])
            .with_radii([0.012f32]);
        warn_on_error(rec.log(format!("{robot}/plan/footholds"), &feet));
    }
    if !p.failed.is_empty() {
        let arch = rerun::Points3D::new(p.failed.iter().map(|(_, q)| p32(q)))
            .with_labels(p.failed.iter().map(|(n, _)| n.clone()))
            .with_colors([rerun::Color::from_rgb(255, 0, 0)])
            .with_radii([0.01f32]);
        warn_on_error(rec.log(format!("{robot}/plan/failed_checks"), &arch));
    }
}

/// Control ticks as columns: one chunk per entity for a whole batch of ticks. Logged one tick
/// at a time, the dozen rows of each tick cost more CPU than the tick itself.
fn log_ticks(rec: &rerun::RecordingStream, robot: &str, scene: &Scene, ticks: &[TickViz]) {
    use legi_core::{JointId, LegId};
    use rerun::TimeColumn;
    if ticks.is_empty() {
        return;
    }
    let times = || TimeColumn::new_duration_secs("robot_time", ticks.iter().map(|t| t.time));
    // The whole robot (body, legs, tips) moves with the body's pose; logged only while it
    // changes (a posed or walking body), one row per such tick.
    for t in ticks {
        if t.body != scene.logged_body.get() {
            set_time(rec, t.time);
            let b = legi_legipulation::posing::pose_isometry(&t.body);
            let q = b.rotation.into_inner();
            let tf = rerun::Transform3D::from_translation_rotation(
                [b.translation.x as f32, b.translation.y as f32, 0.0],
                rerun::Quaternion::from_xyzw([q.i as f32, q.j as f32, q.k as f32, q.w as f32]),
            );
            warn_on_error(rec.log(format!("{robot}/robot"), &tf));
            scene.logged_body.set(t.body);
        }
    }
    let lift = scene.model.body.clearance;
    let up = |v: &[f64; 3]| [v[0] as f32, v[1] as f32, (v[2] + lift) as f32];
    let send =
        |path: String, index: TimeColumn, cols: rerun::SerializationResult<Vec<rerun::SerializedComponentColumn>>| {
            match cols {
                Ok(cols) => warn_on_error(rec.send_columns(path, [index], cols)),
                Err(e) => eprintln!("warning: rerun logging failed: {e}"),
            }
        };

    let legs: Vec<Vec<[f32; 3]>> = ticks
        .iter()
        .flat_map(|t| {
            LegId::ALL.iter().zip(&t.joints).map(|(leg, q)| {
                let frames = scene.model.leg(*leg).link_frames(q);
                frames.iter().map(|f| up(&[f.translation.x, f.translation.y, f.translation.z])).collect::<Vec<_>>()
            })
        })
        .collect();
    let lengths = std::iter::repeat_n(LegId::ALL.len(), ticks.len());
    send(
        format!("{robot}/robot/legs"),
        times(),
        rerun::LineStrips3D::update_fields().with_strips(legs).columns(lengths).map(Iterator::collect),
    );

    // The manipulating legs' tips: as many points in a tick as legs manipulating (none clears).
    let counts: Vec<usize> = ticks.iter().map(|t| t.manipulating.iter().flatten().count()).collect();
    let total: usize = counts.iter().sum();
    for (name, rgb, pick) in [
        ("tip_commanded", [0, 120, 255], (|m: &LegTickViz| m.tip_commanded) as fn(&LegTickViz) -> [f64; 3]),
        ("tip_actual", [255, 120, 0], |m: &LegTickViz| m.tip_actual),
    ] {
        let points = ticks.iter().flat_map(|t| t.manipulating.iter().flatten().map(|m| up(&pick(m))));
        let arch = rerun::Points3D::update_fields()
            .with_positions(points)
            .with_colors(std::iter::repeat_n(rerun::Color::from_rgb(rgb[0], rgb[1], rgb[2]), total))
            .with_radii(std::iter::repeat_n(0.006f32, total));
        send(format!("{robot}/robot/{name}"), times(), arch.columns(counts.iter().copied()).map(Iterator::collect));
    }

    for (i, leg) in LegId::ALL.into_iter().enumerate() {
        let rows: Vec<(f64, &LegTickViz)> =
            ticks.iter().filter_map(|t| t.manipulating[i].as_ref().map(|m| (t.time, m))).collect();
        if rows.is_empty() {
            continue;
        }
        for j in JointId::ALL {
            let index = TimeColumn::new_duration_secs("robot_time", rows.iter().map(|(t, _)| *t));
            let values = rerun::Scalars::new(rows.iter().map(|(_, m)| m.efforts[j.index()]));
            send(format!("{robot}/effort/{leg}/{j}"), index, values.columns_of_unit_batches().map(Iterator::collect));
        }
    }

    let motor = &scene.model.motor;
    for (name, v) in [
        ("threshold", motor.overload_threshold_ma),
        ("-threshold", -motor.overload_threshold_ma),
        ("shutdown", motor.shutdown_ma),
        ("-shutdown", -motor.shutdown_ma),
    ] {
        let values = rerun::Scalars::new(std::iter::repeat_n(v, ticks.len()));
        send(format!("{robot}/effort/limits/{name}"), times(), values.columns_of_unit_batches().map(Iterator::collect));
    }
}

/// The layout a newcomer sees: the 3D scene, the efforts against their limits, the event log.
fn send_blueprint(rec: &rerun::RecordingStream, robot: &str) {
    use rerun::blueprint::{
        Blueprint, ContainerLike, Horizontal, Spatial3DView, TextLogView, TimeSeriesView, Vertical,
    };
    let scene = Spatial3DView::new("scene").with_origin(robot.to_string()).with_contents([
        format!("{robot}/**"),
        format!("- {robot}/effort/**"),
        format!("- {robot}/events"),
    ]);
    let efforts = TimeSeriesView::new("efforts (mA)").with_origin(format!("{robot}/effort"));
    let events = TextLogView::new("events").with_origin(format!("{robot}/events"));
    let right: ContainerLike = Vertical::new([efforts.into(), events.into()]).into();
    let bp = Blueprint::new(Horizontal::new([scene.into(), right]));
    warn_on_error(bp.send(rec, Default::default()));
}
