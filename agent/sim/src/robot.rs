//! The simulated hexapod behind [`legi_core::RobotIo`].
//!
//! The body is kinematic at (0, 0, clearance) above the world origin, axes aligned with the
//! world, so base_footprint = world, until the agent poses it ([`RobotIo::command_body`]: a shift
//! and turn over the planted feet, which the standing legs' joint commands follow). A leg stands
//! while it is commanded onto the floor and its tip is on it. Every leg's links are kinematic capsules that follow the
//! servoed joint angles; every tip is a light dynamic ball held to the tip of the servoed
//! angles (its "anchor") by a spring this module integrates. The spring's stiffness is the
//! servos' position-loop compliance seen at the tip, K = (J_v diag(1/k_q) J_v^T)^-1, so the
//! ball's lag behind the anchor is the leg's real deflection and the spring force is the push
//! force (rapier under-reads forces at kinematic bodies). Joint efforts are the motor model of
//! the static torques: gravity on the leg's links and the tip force through J^T.
//! Only the tip transmits force: links are sensors whose overlaps with objects are logged
//! (see `World::add_link` for why).

use crate::camera::{DepthCamera, Intrinsics};
use crate::scenario::Scenario;
use crate::servo::Servo;
use crate::stability::{convex_hull, signed_margin, StabilityReport};
use crate::world::{Footprint, ObjectState, World};
use legi_core::{
    BodyPose, DepthFrame, JointId, LegId, LegJointCommand, LegTipCommand, MotorStatus, Pose, RobotError, RobotIo,
    RobotState, JOINTS_PER_LEG, LEG_COUNT,
};
use legi_kinematics::support::support_forces;
use legi_kinematics::{IkOptions, RobotModel, TipTarget};
use nalgebra::{Isometry3, Matrix3, Point3, SymmetricEigen, Translation3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::{ColliderHandle, RigidBodyHandle};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::sync::{Arc, Mutex};
use thiserror::Error;

const N: usize = JOINTS_PER_LEG;

/// Tip ball: radius of a Bullet-sized foot (tarsus radius 0.01 m in its xacro, plus a cap).
pub const TIP_RADIUS_M: f64 = 0.012;
/// Tip ball mass: light against every object, heavy enough for a stable explicit spring.
pub const TIP_MASS_KG: f64 = 0.05;
/// A tip command is met "pointing down" if within this of the position, m.
const IK_POSITION_SLACK_M: f64 = 1e-3;
/// A leg stands when its commanded tip is no higher than this above the floor and its actual
/// tip no higher than this either, m.
const STANDING_TOLERANCE_M: f64 = 0.005;
/// Largest body shift from where the robot started the simulator accepts, m (a walk to a
/// stand-off and back; the camera's scene is modelled around the start), and turn, rad.
const MAX_BODY_SHIFT_M: f64 = 1.0;
const MAX_BODY_YAW_RAD: f64 = 0.8;

/// Why a [`SimRobot`] cannot be built.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum SimError {
    /// The scenario fails its checks.
    #[error(transparent)]
    Scenario(#[from] crate::scenario::ScenarioError),
    /// The robot model cannot be simulated (e.g. a control period that is not > 0).
    #[error("robot model: {0}")]
    Model(String),
}

/// A motor that passed its protective limit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ShutdownEvent {
    /// Robot clock at the tick it tripped, s.
    pub time: f64,
    /// The leg of the motor.
    pub leg: LegId,
    /// The joint the motor drives.
    pub joint: JointId,
    /// The effort that tripped it, mA.
    pub effort_ma: f64,
}

/// A leg touching an object (not the floor) during one control period.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ContactEvent {
    /// Robot clock at the end of the control period, s.
    pub time: f64,
    /// The leg touching.
    pub leg: LegId,
    /// "tip", or the name of the joint that moves the link (a link overlapping an object:
    /// links do not push, see `world::World::add_link`; force 0, point = the tip anchor).
    pub part: String,
    /// The object's name in the scenario.
    pub object: String,
    /// Force on the object from the leg, N, base_footprint (mean over the period).
    pub force: [f64; 3],
    /// Contact point, base_footprint, m.
    pub point: [f64; 3],
}

/// One tip as the experiments judge it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct TipReport {
    /// The leg.
    pub leg: LegId,
    /// FK of the commanded (goal) joint angles: where the leg was told to be, base_link.
    pub desired: [f64; 3],
    /// FK of the servoed joint angles (the spring's anchor), base_link.
    pub servo: [f64; 3],
    /// Where the compliant tip really is, base_link.
    pub actual: [f64; 3],
    /// |desired - actual|, m (the paper's Figure 12 measure).
    pub tracking_error_m: f64,
    /// Force the environment applies to the tip, N, base_link (mean over the period).
    pub force: [f64; 3],
    /// Not in the support polygon (commanded and not back at its stance).
    pub manipulating: bool,
}

/// What the experiments inspect after (or during) a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SimReport {
    /// Robot clock, s.
    pub time: f64,
    /// The scenario's name.
    pub scenario: String,
    /// Seed of the camera noise.
    pub seed: u64,
    /// Every object's pose and velocity, base_footprint.
    pub objects: Vec<ObjectState>,
    /// One per leg, in [`LegId::ALL`] order.
    pub tips: Vec<TipReport>,
    /// Centre of mass, support polygon and margin now.
    pub stability: StabilityReport,
    /// Smallest stability margin so far, m.
    pub min_margin_m: f64,
    /// The margin went negative at some tick: the robot fell over.
    pub fallen: bool,
    /// Every motor that has shut down since the start, in order.
    pub shutdowns: Vec<ShutdownEvent>,
    /// Largest |effort| each joint has reported, mA, `[leg][joint]`.
    pub peak_effort_ma: [[f64; N]; LEG_COUNT],
    /// Contacts of the last control period.
    pub contacts: Vec<ContactEvent>,
    /// The body's pose over its feet now.
    pub body: BodyPose,
}

struct SimLeg {
    servos: [Servo; N],
    links: [(RigidBodyHandle, ColliderHandle); N],
    tip: (RigidBodyHandle, ColliderHandle),
    /// Spring anchor (ball centre the servos hold), world.
    anchor: Point3<f64>,
    manipulating: bool,
    force: Vector3<f64>,
}

/// One simulated hexapod in its rapier world: servos, compliant tips, camera and the records
/// the experiments judge a run by. Implements [`RobotIo`]; each
/// [`wait_tick`](RobotIo::wait_tick) is one control period of simulated time.
pub struct SimRobot {
    model: RobotModel,
    scenario: Scenario,
    seed: u64,
    world: World,
    legs: Vec<SimLeg>,
    camera: DepthCamera,
    rng: ChaCha8Rng,
    /// base_link in the world now (follows `body_pose` at each tick).
    base: Isometry3<f64>,
    body_pose: BodyPose,
    body_box: RigidBodyHandle,
    time: f64,
    stability: StabilityReport,
    min_margin: f64,
    shutdowns: Vec<ShutdownEvent>,
    peak: [[f64; N]; LEG_COUNT],
    contacts: Vec<ContactEvent>,
    contact_log: Vec<ContactEvent>,
    ik_options: IkOptions,
    hand: WorldHand,
}

/// A hand in the simulated world: moves objects without the robot touching them (a person, a
/// test's disturbance) while the control loop owns the robot. A move takes effect at the
/// robot's next control tick.
#[derive(Debug, Clone, Default)]
pub struct WorldHand(Arc<Mutex<Vec<ObjectMove>>>);

/// A movable object's index (in the scenario's order) and how far to move it, m.
type ObjectMove = (usize, [f64; 3]);

impl WorldHand {
    /// Moves movable object `index` (in the scenario's order) by `delta`, m, at the next tick;
    /// an index with no movable object is ignored then.
    pub fn displace_object(&self, index: usize, delta: [f64; 3]) {
        if let Ok(mut moves) = self.0.lock() {
            moves.push((index, delta));
        }
    }

    fn take(&self) -> Vec<ObjectMove> {
        self.0.lock().map(|mut m| std::mem::take(&mut *m)).unwrap_or_default()
    }
}

impl SimRobot {
    /// A robot standing at its stance in the scenario's world; `seed` drives the camera noise.
    pub fn new(model: RobotModel, scenario: Scenario, seed: u64) -> Result<Self, SimError> {
        scenario.validate()?;
        if !(model.time_delta.is_finite() && model.time_delta > 0.0) {
            return Err(SimError::Model(format!("time_delta {} must be > 0", model.time_delta)));
        }
        let dt = model.time_delta / f64::from(scenario.physics.substeps);
        let mut world = World::new(&scenario, dt);
        let base = Isometry3::translation(0.0, 0.0, model.body.clearance);
        let b = &model.body;
        let body_box = world.add_body_box(
            Vector3::new(b.length / 2.0, b.width / 2.0, b.height / 2.0),
            &(base * Translation3::new(b.center_x, 0.0, 0.0)),
        );
        let mut legs = Vec::with_capacity(LEG_COUNT);
        for id in LegId::ALL {
            let lm = model.leg(id);
            let q = lm.stance_joints();
            let servos: [Servo; N] = std::array::from_fn(|i| {
                let l = &lm.limits[i];
                Servo::new(q[i], l.min, l.max, l.max_vel)
            });
            let segs = lm.link_segments(&q);
            let links: [(RigidBodyHandle, ColliderHandle); N] = std::array::from_fn(|i| {
                let (a, c) = segment_for_link(&segs, i);
                world.add_link((c - a).norm() / 2.0, lm.link_radii[i])
            });
            let anchor = tip_anchor(&base, &lm.fk(&q));
            let tip = world.add_tip(&anchor, TIP_RADIUS_M, TIP_MASS_KG);
            let leg = SimLeg { servos, links, tip, anchor, manipulating: false, force: Vector3::zeros() };
            for (i, (body, _)) in leg.links.iter().enumerate() {
                let (a, c) = segment_for_link(&segs, i);
                world.place_link(*body, &(base * a), &(base * c), true);
            }
            legs.push(leg);
        }
        world.refresh();
        let camera = DepthCamera::new(Intrinsics::d435(), scenario.camera);
        let mut robot = Self {
            // Streamed targets move a little per tick: start from the last goal, no restarts,
            // a bounded effort (a tick is 10 ms of robot time).
            ik_options: IkOptions { max_iterations: 40, restarts: false, ..IkOptions::default() },
            hand: WorldHand::default(),
            model,
            seed,
            world,
            legs,
            camera,
            rng: ChaCha8Rng::seed_from_u64(seed),
            base,
            body_pose: BodyPose::NEUTRAL,
            body_box,
            time: 0.0,
            stability: StabilityReport { com: [0.0; 3], support_polygon: Vec::new(), margin_m: 0.0 },
            min_margin: f64::INFINITY,
            shutdowns: Vec::new(),
            peak: [[0.0; N]; LEG_COUNT],
            contacts: Vec::new(),
            contact_log: Vec::new(),
            scenario,
        };
        robot.update_loads();
        Ok(robot)
    }

    /// The robot model it simulates.
    pub fn model(&self) -> &RobotModel {
        &self.model
    }

    /// The physics world, for inspection.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The scenario it was built from.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// Everything the experiments judge a run by, at this instant.
    pub fn snapshot(&self) -> SimReport {
        SimReport {
            time: self.time,
            scenario: self.scenario.name.clone(),
            seed: self.seed,
            objects: self.world.object_states(),
            tips: LegId::ALL.iter().map(|&id| self.tip_report(id)).collect(),
            stability: self.stability.clone(),
            min_margin_m: self.min_margin,
            fallen: self.min_margin < 0.0,
            shutdowns: self.shutdowns.clone(),
            peak_effort_ma: self.peak,
            contacts: self.contacts.clone(),
            body: self.body_pose,
        }
    }

    /// Every leg-object contact since the start.
    pub fn contact_log(&self) -> &[ContactEvent] {
        &self.contact_log
    }

    /// The body's pose from where the robot started (a posed or walking body), cheaper than a
    /// snapshot.
    pub fn body_pose(&self) -> BodyPose {
        self.body_pose
    }

    /// Static stability at the last tick: centre of mass, support polygon of the standing tips,
    /// margin.
    pub fn stability(&self) -> &StabilityReport {
        &self.stability
    }

    /// Every object's pose and velocity now, base_footprint.
    pub fn object_states(&self) -> Vec<ObjectState> {
        self.world.object_states()
    }

    /// Objects' outlines on the floor, for judging whether the path is clear.
    pub fn obstacle_footprints(&self) -> Vec<Footprint> {
        self.world.footprints()
    }

    /// Leg `id`'s tip now: desired, servoed and actual positions, tracking error and force.
    pub fn tip_report(&self, id: LegId) -> TipReport {
        let leg = &self.legs[id.index()];
        let lm = self.model.leg(id);
        let goal: [f64; N] = leg.servos.map(|s| s.goal);
        let q: [f64; N] = leg.servos.map(|s| s.position);
        let desired = lm.fk(&goal).translation.vector;
        let servo = lm.fk(&q).translation.vector;
        let actual = self.actual_tip_base(id);
        TipReport {
            leg: id,
            desired: desired.into(),
            servo: servo.into(),
            actual: actual.into(),
            tracking_error_m: (desired - actual).norm(),
            force: (self.base.rotation.inverse() * leg.force).into(),
            manipulating: leg.manipulating,
        }
    }

    /// The ball's contact point (its centre less the foot offset) in base_link.
    fn actual_tip_base(&self, id: LegId) -> Vector3<f64> {
        let leg = &self.legs[id.index()];
        let centre = self.world.body_position(leg.tip.0).map(|(p, _)| p).unwrap_or(leg.anchor);
        (self.base.inverse() * (centre - Vector3::z() * TIP_RADIUS_M)).coords
    }

    /// Tip stiffness of a leg (N/m, world axes) from its joints' stiffness, capped so that the
    /// explicit spring stays stable at the physics step.
    fn tip_stiffness(&self, id: LegId) -> Matrix3<f64> {
        let leg = &self.legs[id.index()];
        let q: [f64; N] = leg.servos.map(|s| s.position);
        let j = self.model.leg(id).jacobian(&q);
        let jv = j.fixed_view::<3, N>(0, 0);
        let mut c = Matrix3::zeros();
        for (i, s) in leg.servos.iter().enumerate() {
            let col = jv.column(i);
            c += col * col.transpose() / s.stiffness();
        }
        let k_max = self.k_max();
        let eig = SymmetricEigen::new(c);
        let inv = eig.eigenvalues.map(|l| 1.0 / l.max(1.0 / k_max));
        let k_base = eig.eigenvectors * Matrix3::from_diagonal(&inv) * eig.eigenvectors.transpose();
        let r = self.base.rotation.to_rotation_matrix();
        r.matrix() * k_base * r.matrix().transpose()
    }

    /// Stiffest spring the explicit integration tolerates with margin (omega * dt <= 0.5).
    fn k_max(&self) -> f64 {
        let dt = self.world.dt;
        TIP_MASS_KG * (0.5 / dt).powi(2)
    }

    fn command_leg_joints(&mut self, leg: LegId, q: &[f64; N]) -> Result<(), RobotError> {
        if q.iter().any(|v| !v.is_finite()) {
            return Err(RobotError::InvalidCommand(format!("{leg}: non-finite joint target {q:?}")));
        }
        let l = &mut self.legs[leg.index()];
        for (s, &g) in l.servos.iter_mut().zip(q) {
            s.set_goal(g);
        }
        // A leg commanded off the floor leaves the support polygon at once.
        let goal = self.base * Point3::from(self.model.leg(leg).fk(q).translation.vector);
        if goal.z > STANDING_TOLERANCE_M {
            l.manipulating = true;
        }
        Ok(())
    }

    /// One control period: servos track, the world steps with the tips' springs, then the
    /// loads, efforts, shutdowns and stability follow.
    fn tick(&mut self) {
        for (index, delta) in self.hand.take() {
            self.world.displace_object(index, &Vector3::from(delta));
        }
        let period = self.model.time_delta;
        let substeps = self.scenario.physics.substeps;
        // The body moves to its commanded pose over this period (kinematic, like the links).
        let p = self.body_pose;
        self.base = Isometry3::from_parts(
            Translation3::new(p.x, p.y, self.model.body.clearance),
            nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, p.yaw),
        );
        let box_pose = self.base * Translation3::new(self.model.body.center_x, 0.0, 0.0);
        self.world.move_kinematic(self.body_box, &box_pose);
        let mut targets = Vec::with_capacity(LEG_COUNT);
        for id in LegId::ALL {
            let stiffness = self.tip_stiffness(id);
            let leg = &mut self.legs[id.index()];
            for s in &mut leg.servos {
                s.track(period);
            }
            let q: [f64; N] = leg.servos.map(|s| s.position);
            let lm = self.model.leg(id);
            let segs = lm.link_segments(&q);
            for (i, (body, _)) in leg.links.iter().enumerate() {
                let (a, c) = segment_for_link(&segs, i);
                self.world.place_link(*body, &(self.base * a), &(self.base * c), false);
            }
            let next = tip_anchor(&self.base, &lm.fk(&q));
            targets.push((leg.anchor, next, stiffness));
        }
        let mut spring_sum = [Vector3::zeros(); LEG_COUNT];
        let mut tip_contacts: Vec<Vec<crate::world::RawContact>> = vec![Vec::new(); LEG_COUNT];
        let mut overlaps: Vec<Vec<(usize, String)>> = vec![Vec::new(); LEG_COUNT];
        for step in 1..=substeps {
            let frac = f64::from(step) / f64::from(substeps);
            for (i, (from, to, k)) in targets.iter().enumerate() {
                let anchor = from + (to - from) * frac;
                let anchor_vel = (to - from) / period;
                let leg = &self.legs[i];
                let Some((p, v)) = self.world.body_position(leg.tip.0) else { continue };
                let c = damping(k, TIP_MASS_KG);
                let f = k * (anchor - p) + c * (anchor_vel - v);
                spring_sum[i] += f;
                self.world.set_body_force(leg.tip.0, &f);
            }
            self.world.step();
            for (i, leg) in self.legs.iter().enumerate() {
                tip_contacts[i].extend(self.world.contacts_of(leg.tip.1));
                if step == substeps {
                    for (j, (_, col)) in leg.links.iter().enumerate() {
                        for name in self.world.overlaps_of(*col) {
                            overlaps[i].push((j, name));
                        }
                    }
                }
            }
        }
        self.time += period;
        self.contacts.clear();
        let n = f64::from(substeps);
        for (i, id) in LegId::ALL.into_iter().enumerate() {
            let (_, to, _) = targets[i];
            self.legs[i].anchor = to;
            // The spring pulls the ball towards the anchor; the ball pushes the leg back.
            self.legs[i].force = -spring_sum[i] / n;
            for c in &tip_contacts[i] {
                self.log_contact(id, "tip", c, n);
            }
            for (j, name) in &overlaps[i] {
                let e = ContactEvent {
                    time: self.time,
                    leg: id,
                    part: JointId::ALL[*j].name().to_string(),
                    object: name.clone(),
                    force: [0.0; 3],
                    point: self.legs[i].anchor.coords.into(),
                };
                self.contacts.push(e.clone());
                self.contact_log.push(e);
            }
        }
        self.update_loads();
    }

    fn log_contact(&mut self, leg: LegId, part: &str, c: &crate::world::RawContact, n: f64) {
        let Some(object) = self.world.object_name(c.other) else { return };
        if object == "floor" {
            return;
        }
        let e = ContactEvent {
            time: self.time,
            leg,
            part: part.to_string(),
            object: object.to_string(),
            force: (-c.force / n).into(),
            point: c.point.coords.into(),
        };
        self.contacts.push(e.clone());
        self.contact_log.push(e);
    }

    /// Standing legs, CoM, support forces, efforts, shutdowns and the stability margin.
    fn update_loads(&mut self) {
        let g = self.scenario.physics.gravity;
        let gravity = Vector3::new(0.0, 0.0, -g);
        // A leg stands while it is commanded onto the floor and its tip is on it.
        for id in LegId::ALL {
            let tip = self.base * Point3::from(self.actual_tip_base(id));
            let lm = self.model.leg(id);
            let leg = &mut self.legs[id.index()];
            let goal_q: [f64; N] = leg.servos.map(|s| s.goal);
            let goal = self.base * Point3::from(lm.fk(&goal_q).translation.vector);
            leg.manipulating = !(goal.z <= STANDING_TOLERANCE_M && tip.z <= STANDING_TOLERANCE_M);
        }
        // Centre of mass in world.
        let q_all: [[f64; N]; LEG_COUNT] = std::array::from_fn(|i| self.legs[i].servos.map(|s| s.position));
        let com = legi_kinematics::support::centre_of_mass(&self.model, &self.base, &q_all);
        let mass = self.model.total_mass();
        let standing: Vec<LegId> = LegId::ALL.into_iter().filter(|id| !self.legs[id.index()].manipulating).collect();
        let tips: Vec<[f64; 2]> = standing
            .iter()
            .map(|&id| {
                let p = self.base * Point3::from(self.actual_tip_base(id));
                [p.x, p.y]
            })
            .collect();
        let hull = convex_hull(&tips);
        let margin = signed_margin(&hull, [com.x, com.y]);
        self.min_margin = self.min_margin.min(margin);
        self.stability = StabilityReport { com: com.into(), support_polygon: hull, margin_m: margin };
        // Vertical support: what the manipulating tips do not carry, shared by the standing
        // tips with least norm such that forces and moments about the CoM balance.
        let manip_up: f64 = LegId::ALL
            .iter()
            .filter(|id| self.legs[id.index()].manipulating)
            .map(|id| -self.legs[id.index()].force.z)
            .sum();
        let support = support_forces(&tips, [com.x, com.y], (mass * g - manip_up).max(0.0));
        let shutdown_ma = self.model.motor.shutdown_ma;
        for id in LegId::ALL {
            let lm = self.model.leg(id);
            let i = id.index();
            let q: [f64; N] = self.legs[i].servos.map(|s| s.position);
            let mut tip_force = self.legs[i].force;
            if let Some(k) = standing.iter().position(|s| *s == id) {
                tip_force.z += support[k];
            }
            // The static torques want base_link axes.
            let tip_force = self.base.rotation.inverse() * tip_force;
            let tau = lm.static_torques(&q, tip_force, gravity);
            for (j, torque) in tau.iter().enumerate() {
                let effort = self.model.motor.effort_ma(*torque);
                let servo = &mut self.legs[i].servos[j];
                // An off motor draws no current: its torque demand is not an effort.
                if servo.status == MotorStatus::Ok {
                    self.peak[i][j] =
                        self.peak[i][j].max(if effort.is_finite() { effort.abs() } else { f64::INFINITY });
                }
                if servo.load(effort, shutdown_ma) {
                    self.shutdowns.push(ShutdownEvent {
                        time: self.time,
                        leg: id,
                        joint: JointId::ALL[j],
                        effort_ma: effort,
                    });
                }
            }
        }
    }
}

/// Ends of link `i`'s capsule: the DH segment, the tarsus stopped short of the tip ball.
fn segment_for_link(segs: &[(Point3<f64>, Point3<f64>); N], i: usize) -> (Point3<f64>, Point3<f64>) {
    let (a, b) = segs[i];
    if i == N - 1 {
        let d = b - a;
        let len = d.norm();
        if len > 3.0 * TIP_RADIUS_M {
            return (a, b - d * (2.0 * TIP_RADIUS_M / len));
        }
    }
    (a, b)
}

/// Ball centre for a tip frame: the foot's contact point is the FK tip, the ball sits on it.
fn tip_anchor(base: &Isometry3<f64>, tip_in_base: &Isometry3<f64>) -> Point3<f64> {
    base * Point3::from(tip_in_base.translation.vector) + Vector3::z() * TIP_RADIUS_M
}

/// Critical damping for each principal direction of `k` on mass `m`.
fn damping(k: &Matrix3<f64>, m: f64) -> Matrix3<f64> {
    let eig = SymmetricEigen::new(*k);
    let c = eig.eigenvalues.map(|l| 2.0 * (l.max(0.0) * m).sqrt());
    eig.eigenvectors * Matrix3::from_diagonal(&c) * eig.eigenvectors.transpose()
}

impl RobotIo for SimRobot {
    fn control_period(&self) -> f64 {
        self.model.time_delta
    }

    fn time(&self) -> f64 {
        self.time
    }

    fn wait_tick(&mut self) -> Result<f64, RobotError> {
        self.tick();
        Ok(self.time)
    }

    fn joint_states(&mut self) -> Result<RobotState, RobotError> {
        let mut s = RobotState { time: self.time, ..RobotState::default() };
        for (i, leg) in self.legs.iter().enumerate() {
            s.joints[i] = leg.servos.map(|sv| sv.state());
        }
        Ok(s)
    }

    fn command_joints(&mut self, commands: &[LegJointCommand]) -> Result<(), RobotError> {
        // Check all before applying any: a refused batch changes nothing.
        if let Some(c) = commands.iter().find(|c| c.positions.iter().any(|v| !v.is_finite())) {
            return Err(RobotError::InvalidCommand(format!("{}: non-finite joint target {:?}", c.leg, c.positions)));
        }
        for c in commands {
            self.command_leg_joints(c.leg, &c.positions)?;
        }
        Ok(())
    }

    /// Solves the IK from the servos' goals for the commanded position with the tarsus
    /// pointing straight down, the paper's "leg tip normal to the ground" (the pose's
    /// rotation is not used, as OpenSHC ignores it in MANUAL mode). An unreachable target is
    /// followed as far as the leg reaches, as the paper does; a non-finite one is refused.
    fn command_tips(&mut self, commands: &[LegTipCommand]) -> Result<(), RobotError> {
        let mut solved = Vec::with_capacity(commands.len());
        for c in commands {
            if !c.tip.is_valid() {
                return Err(RobotError::InvalidCommand(format!("{}: invalid tip pose {:?}", c.leg, c.tip)));
            }
            let seed: [f64; N] = self.legs[c.leg.index()].servos.map(|s| s.goal);
            let p = c.tip.translation_vector();
            let lm = self.model.leg(c.leg);
            let err = |e: legi_kinematics::KinematicsError| RobotError::InvalidCommand(format!("{}: {e}", c.leg));
            let mut sol = lm.ik(&TipTarget::pointing_down(p), &seed, &self.ik_options).map_err(err)?;
            // Where the tip cannot also point down, follow the position (the paper keeps to
            // the trajectory rather than the tip pose).
            if sol.position_residual > IK_POSITION_SLACK_M {
                let free = lm.ik(&TipTarget::position(p), &seed, &self.ik_options).map_err(err)?;
                if free.position_residual < sol.position_residual {
                    sol = free;
                }
            }
            solved.push((c.leg, sol.q));
        }
        for (leg, q) in solved {
            self.command_leg_joints(leg, &q)?;
        }
        Ok(())
    }

    fn command_body(&mut self, pose: BodyPose) -> Result<(), RobotError> {
        let within = pose.is_finite()
            && pose.x.abs() <= MAX_BODY_SHIFT_M
            && pose.y.abs() <= MAX_BODY_SHIFT_M
            && pose.yaw.abs() <= MAX_BODY_YAW_RAD;
        if !within {
            return Err(RobotError::InvalidCommand(format!(
                "body pose {pose:?} is not finite or beyond +-{MAX_BODY_SHIFT_M} m / +-{MAX_BODY_YAW_RAD} rad"
            )));
        }
        self.body_pose = pose;
        Ok(())
    }

    fn set_motors(&mut self, on: bool) -> Result<(), RobotError> {
        // As a Dynamixel's torque enable: off, the joint goes limp where it is; on, it holds
        // there. A motor that shut itself down stays down.
        for servo in self.legs.iter_mut().flat_map(|l| l.servos.iter_mut()) {
            servo.set_torque(on);
        }
        Ok(())
    }

    fn depth_frame(&mut self) -> Result<DepthFrame, RobotError> {
        let pose = self.base * self.model.camera_mount.to_isometry();
        let cloud = self.camera.capture(&self.world.ray_scene(), &pose, &mut self.rng);
        Ok(DepthFrame { time: self.time, cloud: cloud.into(), camera_pose: Pose::from_isometry(&pose) })
    }
}

impl SimRobot {
    /// A hand that can move objects while someone else owns the robot.
    pub fn hand(&self) -> WorldHand {
        self.hand.clone()
    }

    /// One leg's joint angles as the servos hold them, rad (what `joint_states` reports,
    /// without needing the robot mutably).
    pub fn joint_positions(&self, leg: LegId) -> [f64; N] {
        self.legs[leg.index()].servos.map(|s| s.position)
    }

    /// Motors that are off.
    pub fn shutdowns(&self) -> &[ShutdownEvent] {
        &self.shutdowns
    }

    /// True when any motor has shut down.
    pub fn any_shutdown(&self) -> bool {
        self.legs.iter().any(|l| l.servos.iter().any(|s| s.status == MotorStatus::Shutdown))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn support_forces_balance() {
        let tips = [[0.3, -0.35], [-0.02, -0.35], [-0.35, -0.35], [-0.35, 0.35], [-0.02, 0.35], [0.3, 0.35]];
        let f = support_forces(&tips, [0.0, 0.0], 100.0);
        let sum: f64 = f.iter().sum();
        let mx: f64 = f.iter().zip(&tips).map(|(f, t)| f * t[0]).sum();
        let my: f64 = f.iter().zip(&tips).map(|(f, t)| f * t[1]).sum();
        assert!((sum - 100.0).abs() < 1e-9 && mx.abs() < 1e-9 && my.abs() < 1e-9, "{f:?}");
        assert!(f.iter().all(|v| *v > 0.0));
        assert!(support_forces(&[], [0.0, 0.0], 1.0).is_empty());
    }
}
