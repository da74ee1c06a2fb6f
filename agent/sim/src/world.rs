//! The rapier world: floor, the scenario's objects, and the robot's colliders (body, leg
//! links as kinematic capsules, tips as light dynamic balls). Owns every rapier detail so
//! the rest of the crate speaks nalgebra f64 in base_footprint (= world).

use crate::camera::RayScene;
use crate::scenario::{ObjectShape, ObjectSpec, Scenario};
use crate::surface::TIP_FRICTION;
use legi_core::Pose;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rapier3d::math::{Pose as RPose, Rotation as RRot, Vector as RVec};
use rapier3d::prelude::*;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

// Collision groups: the tip balls must not touch their own (kinematic) leg links, and
// kinematic/fixed pairs never interact in rapier anyway.
const G_FLOOR: Group = Group::GROUP_1;
const G_OBJECT: Group = Group::GROUP_2;
const G_LINK: Group = Group::GROUP_3;
const G_TIP: Group = Group::GROUP_4;
const G_BODY: Group = Group::GROUP_5;

/// Friction given to the floor: large, so that with the Min rule the pair's coefficient is
/// the object's own (its documented coefficient on this surface).
const FLOOR_FRICTION: f32 = 1000.0;

/// Contact stiffness as a natural frequency, Hz.
const CONTACT_HZ: f32 = 100.0;

pub(crate) fn rv(v: &Vector3<f64>) -> RVec {
    RVec::new(v.x as f32, v.y as f32, v.z as f32)
}

pub(crate) fn nv(v: RVec) -> Vector3<f64> {
    Vector3::new(f64::from(v.x), f64::from(v.y), f64::from(v.z))
}

pub(crate) fn rpose(iso: &Isometry3<f64>) -> RPose {
    let q = iso.rotation.into_inner();
    let rot = RRot::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32).normalize();
    RPose::from_parts(rv(&iso.translation.vector), rot)
}

pub(crate) fn npose(p: &RPose) -> Isometry3<f64> {
    let r = p.rotation;
    let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        f64::from(r.w),
        f64::from(r.x),
        f64::from(r.y),
        f64::from(r.z),
    ));
    Isometry3::from_parts(Translation3::from(nv(p.translation)), q)
}

/// One object as the world holds it.
#[derive(Debug, Clone)]
pub struct WorldObject {
    /// What the scenario says of it.
    pub spec: ObjectSpec,
    /// Its rapier rigid body (dynamic, or fixed for an immovable object).
    pub body: RigidBodyHandle,
    /// Its rapier collider.
    pub collider: ColliderHandle,
}

/// An object's outline on the floor (convex, CCW), for judging whether the path is clear.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Footprint {
    /// The object's name.
    pub name: String,
    /// xy in base_footprint, m.
    pub polygon: Vec<[f64; 2]>,
    /// Highest point of the object above the floor, m.
    pub top_m: f64,
}

/// Where an object is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ObjectState {
    /// The object's name.
    pub name: String,
    /// Body pose in base_footprint (centre of the object).
    pub pose: Pose,
    /// Linear velocity, m/s.
    pub velocity: [f64; 3],
    /// It cannot move (the scenario's immovable obstacle).
    pub fixed: bool,
}

/// A contact of a robot collider with something, from the solver's last step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RawContact {
    /// The other collider.
    pub other: ColliderHandle,
    /// World point on the robot collider, m.
    pub point: Point3<f64>,
    /// Force on the robot collider (normal only), N.
    pub force: Vector3<f64>,
}

/// The rapier physics world of one scenario: floor, objects and the robot's colliders, with
/// the physics step.
pub struct World {
    pub(crate) pw: PhysicsWorld,
    pub(crate) floor: ColliderHandle,
    pub(crate) objects: Vec<WorldObject>,
    /// Physics step, s.
    pub dt: f64,
}

impl World {
    /// The floor and the scenario's objects, stepping `dt` s; the robot's colliders are added
    /// after.
    pub fn new(scenario: &Scenario, dt: f64) -> Self {
        let mut pw = PhysicsWorld::new();
        pw.gravity = RVec::new(0.0, 0.0, -(scenario.physics.gravity as f32));
        let ip = &mut pw.integration_parameters;
        ip.dt = dt as f32;
        // rapier's default contacts (30 Hz, damping ratio 10) are tuned for stable piles and
        // let a light tip pressed by a stiff leg sink centimetres into what it pushes; our
        // scene has no piles, so contacts are made stiff and critically damped, and the
        // allowed penetration slop goes from 5 mm to 1 mm.
        ip.contact_softness = SpringCoefficients::new(CONTACT_HZ, 1.0);
        ip.static_contact_softness = SpringCoefficients::new(2.0 * CONTACT_HZ, 1.0);
        ip.normalized_allowed_linear_error = 0.001;
        ip.num_solver_iterations = 8;
        let ground = pw.insert_body(RigidBodyBuilder::fixed());
        let floor = pw.insert_collider(
            ColliderBuilder::cuboid(20.0, 20.0, 0.5)
                .translation(RVec::new(0.0, 0.0, -0.5))
                .friction(FLOOR_FRICTION)
                .friction_combine_rule(CoefficientCombineRule::Min)
                .collision_groups(InteractionGroups::new(G_FLOOR, G_OBJECT | G_TIP, InteractionTestMode::And)),
            Some(ground),
        );
        let mut world = Self { pw, floor, objects: Vec::new(), dt };
        for spec in &scenario.objects {
            world.add_object(spec, scenario.surface.friction_with(spec.material));
        }
        world
    }

    fn add_object(&mut self, spec: &ObjectSpec, friction: f64) {
        let h = spec.shape.height();
        let pose = Isometry3::from_parts(
            Translation3::new(spec.centre_m[0], spec.centre_m[1], h / 2.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), spec.yaw_rad),
        );
        let body = if spec.fixed { RigidBodyBuilder::fixed() } else { RigidBodyBuilder::dynamic() };
        let body = self.pw.insert_body(body.pose(rpose(&pose)).can_sleep(false));
        let builder = match spec.shape {
            ObjectShape::Box { length_m, width_m, height_m } => {
                ColliderBuilder::cuboid((length_m / 2.0) as f32, (width_m / 2.0) as f32, (height_m / 2.0) as f32)
            }
            // rapier's cylinder stands along y; turn it upright (z).
            ObjectShape::Cylinder { diameter_m, height_m } => ColliderBuilder::cylinder(
                (height_m / 2.0) as f32,
                (diameter_m / 2.0) as f32,
            )
            .rotation(RVec::new(std::f32::consts::FRAC_PI_2, 0.0, 0.0)),
        };
        let collider = self.pw.insert_collider(
            builder
                .mass(spec.mass_kg as f32)
                .friction(friction as f32)
                .friction_combine_rule(CoefficientCombineRule::Min)
                .restitution(0.0)
                .collision_groups(InteractionGroups::new(G_OBJECT, Group::ALL, InteractionTestMode::And)),
            Some(body),
        );
        self.objects.push(WorldObject { spec: spec.clone(), body, collider });
    }

    /// The robot's body box (kinematic, seen by nothing: the camera looks out of a window).
    pub fn add_body_box(&mut self, half_extents: Vector3<f64>, pose: &Isometry3<f64>) -> RigidBodyHandle {
        let body = self.pw.insert_body(RigidBodyBuilder::kinematic_position_based().pose(rpose(pose)));
        self.pw.insert_collider(
            ColliderBuilder::cuboid(half_extents.x as f32, half_extents.y as f32, half_extents.z as f32)
                .friction(TIP_FRICTION as f32)
                .friction_combine_rule(CoefficientCombineRule::Min)
                .collision_groups(InteractionGroups::new(G_BODY, G_OBJECT, InteractionTestMode::And)),
            Some(body),
        );
        body
    }

    /// Moves a kinematic body (the robot's body box) to `pose` over the next step.
    pub fn move_kinematic(&mut self, body: RigidBodyHandle, pose: &Isometry3<f64>) {
        if let Some(rb) = self.pw.bodies.get_mut(body) {
            rb.set_next_kinematic_position(rpose(pose));
        }
    }

    /// A leg link: a kinematic capsule along the local z axis of its body, of `half_length`.
    ///
    /// Links are SENSORS: the camera sees them and their overlaps with objects are reported,
    /// but only the tip pushes. A kinematic link pushing a dynamic body moves it rigidly in
    /// one step, and the impulse that takes is an impact no compliant servo leg exerts (in
    /// trials it tripped motors on first touch); so only the tip transmits force, and an
    /// experiment treats a link overlapping an object as a failed motion.
    pub fn add_link(&mut self, half_length: f64, radius: f64) -> (RigidBodyHandle, ColliderHandle) {
        let body = self.pw.insert_body(RigidBodyBuilder::kinematic_position_based());
        let collider = self.pw.insert_collider(
            ColliderBuilder::capsule_z(half_length.max(1e-4) as f32, radius as f32)
                .sensor(true)
                .active_collision_types(ActiveCollisionTypes::all())
                .collision_groups(InteractionGroups::new(G_LINK, G_OBJECT, InteractionTestMode::And)),
            Some(body),
        );
        (body, collider)
    }

    /// Objects (by name) a sensor collider overlaps now.
    pub fn overlaps_of(&self, collider: ColliderHandle) -> Vec<String> {
        self.pw
            .narrow_phase
            .intersection_pairs_with(collider)
            .filter(|(_, _, hit)| *hit)
            .filter_map(|(a, b, _)| {
                let other = if a == collider { b } else { a };
                self.object_name(other).filter(|n| *n != "floor").map(str::to_string)
            })
            .collect()
    }

    /// Moves a link capsule so that it spans `a` to `b` by the end of the next step.
    pub fn place_link(&mut self, body: RigidBodyHandle, a: &Point3<f64>, b: &Point3<f64>, teleport: bool) {
        let mid = nalgebra::center(a, b);
        let axis = b - a;
        let rot = UnitQuaternion::rotation_between(&Vector3::z(), &axis)
            .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI));
        let pose = rpose(&Isometry3::from_parts(Translation3::from(mid.coords), rot));
        if let Some(rb) = self.pw.bodies.get_mut(body) {
            if teleport {
                rb.set_position(pose, true);
            }
            rb.set_next_kinematic_position(pose);
        }
    }

    /// A leg's tip: a light dynamic ball, not pulled by gravity (its weight is in the leg's
    /// gravity torques), held by the spring the robot integrates.
    pub fn add_tip(&mut self, centre: &Point3<f64>, radius: f64, mass: f64) -> (RigidBodyHandle, ColliderHandle) {
        let body = self.pw.insert_body(
            RigidBodyBuilder::dynamic()
                .translation(rv(&centre.coords))
                .gravity_scale(0.0)
                .can_sleep(false)
                .ccd_enabled(true),
        );
        let collider = self.pw.insert_collider(
            ColliderBuilder::ball(radius as f32)
                .mass(mass as f32)
                .friction(TIP_FRICTION as f32)
                .friction_combine_rule(CoefficientCombineRule::Min)
                .restitution(0.0)
                .collision_groups(InteractionGroups::new(G_TIP, G_FLOOR | G_OBJECT, InteractionTestMode::And)),
            Some(body),
        );
        (body, collider)
    }

    /// Position (m) and linear velocity (m/s) of body `h` in the world, or `None` for no such
    /// body.
    pub fn body_position(&self, h: RigidBodyHandle) -> Option<(Point3<f64>, Vector3<f64>)> {
        self.pw.bodies.get(h).map(|b| (Point3::from(nv(b.translation())), nv(b.linvel())))
    }

    /// Replaces the force (N, world) applied to body `h`; it stays until replaced. No such body:
    /// nothing.
    pub fn set_body_force(&mut self, h: RigidBodyHandle, f: &Vector3<f64>) {
        if let Some(b) = self.pw.bodies.get_mut(h) {
            b.reset_forces(false);
            b.add_force(rv(f), true);
        }
    }

    /// Puts body `h` at `p` (m, world) at rest; no such body: nothing.
    pub fn teleport_body(&mut self, h: RigidBodyHandle, p: &Point3<f64>) {
        if let Some(b) = self.pw.bodies.get_mut(h) {
            b.set_translation(rv(&p.coords), true);
            b.set_linvel(RVec::ZERO, true);
        }
    }

    /// One physics step of `dt`.
    pub fn step(&mut self) {
        self.pw.step();
    }

    /// Builds the broad phase so that ray casts see the scene before the first real step.
    /// This is one ordinary physics step (objects settle for one step before t = 0): running
    /// rapier's collision pipeline alone leaves dynamic bodies out of later steps.
    pub fn refresh(&mut self) {
        self.pw.step();
    }

    /// Contacts of `collider` from the last step, force on `collider`.
    pub fn contacts_of(&self, collider: ColliderHandle) -> Vec<RawContact> {
        let mut out = Vec::new();
        let dt = self.dt.max(1e-9);
        for pair in self.pw.narrow_phase.contact_pairs_with(collider) {
            let (ours_is_1, other) =
                if pair.collider1 == collider { (true, pair.collider2) } else { (false, pair.collider1) };
            for m in pair.solver_manifolds() {
                let impulse: f64 = m.points.iter().map(|pt| f64::from(pt.data.impulse)).sum();
                if impulse <= 0.0 {
                    continue;
                }
                // The normal points from collider 1 to 2 and the impulse pushes 2 along it.
                let n = nv(m.data.normal);
                let force = if ours_is_1 { -n * impulse / dt } else { n * impulse / dt };
                let Some(c) = m.points.first() else { continue };
                let (local, co) = if ours_is_1 { (c.local_p1, pair.collider1) } else { (c.local_p2, pair.collider2) };
                let point = self
                    .pw
                    .colliders
                    .get(co)
                    .map(|co| npose(co.position()) * Point3::from(nv(local)))
                    .unwrap_or_else(Point3::origin);
                out.push(RawContact { other, point, force });
            }
        }
        out
    }

    /// Contacts on object `i` from the last step: (the other collider, force on the object, point).
    pub fn object_contacts(&self, i: usize) -> Vec<(String, Vector3<f64>, Point3<f64>)> {
        let Some(o) = self.objects.get(i) else { return Vec::new() };
        self.contacts_of(o.collider)
            .into_iter()
            .map(|c| {
                (
                    self.object_name(c.other).map(str::to_string).unwrap_or_else(|| format!("{:?}", c.other)),
                    c.force,
                    c.point,
                )
            })
            .collect()
    }

    /// The name of the object `collider` belongs to ("floor" for the floor), or `None` for the
    /// robot's colliders.
    pub fn object_name(&self, collider: ColliderHandle) -> Option<&str> {
        if collider == self.floor {
            return Some("floor");
        }
        self.objects.iter().find(|o| o.collider == collider).map(|o| o.spec.name.as_str())
    }

    /// Slides object `index` by `delta` (m, base_footprint), as a hand moving it would; false
    /// if there is no such object or it is fixed.
    pub fn displace_object(&mut self, index: usize, delta: &Vector3<f64>) -> bool {
        let Some(o) = self.objects.get(index) else { return false };
        if o.spec.fixed {
            return false;
        }
        let Some(b) = self.pw.bodies.get_mut(o.body) else { return false };
        let p = nv(b.translation()) + delta;
        b.set_translation(rv(&p), true);
        b.set_linvel(RVec::ZERO, true);
        true
    }

    /// Every object's pose and velocity now, base_footprint, in scenario order.
    pub fn object_states(&self) -> Vec<ObjectState> {
        self.objects
            .iter()
            .filter_map(|o| {
                let b = self.pw.bodies.get(o.body)?;
                Some(ObjectState {
                    name: o.spec.name.clone(),
                    pose: Pose::from_isometry(&npose(b.position())),
                    velocity: nv(b.linvel()).into(),
                    fixed: o.spec.fixed,
                })
            })
            .collect()
    }

    /// Every object's outline on the floor now (the convex hull of its corners, a cylinder's as
    /// 24 points round each end), with its top height.
    pub fn footprints(&self) -> Vec<Footprint> {
        self.objects
            .iter()
            .filter_map(|o| {
                let b = self.pw.bodies.get(o.body)?;
                let iso = npose(b.position());
                let corners: Vec<Point3<f64>> = match o.spec.shape {
                    ObjectShape::Box { length_m, width_m, height_m } => {
                        let (x, y, z) = (length_m / 2.0, width_m / 2.0, height_m / 2.0);
                        let mut c = Vec::with_capacity(8);
                        for sx in [-x, x] {
                            for sy in [-y, y] {
                                for sz in [-z, z] {
                                    c.push(Point3::new(sx, sy, sz));
                                }
                            }
                        }
                        c
                    }
                    ObjectShape::Cylinder { diameter_m, height_m } => {
                        let (r, z) = (diameter_m / 2.0, height_m / 2.0);
                        (0..24)
                            .flat_map(|i| {
                                let a = f64::from(i) * std::f64::consts::TAU / 24.0;
                                [Point3::new(r * a.cos(), r * a.sin(), -z), Point3::new(r * a.cos(), r * a.sin(), z)]
                            })
                            .collect()
                    }
                };
                let world: Vec<Point3<f64>> = corners.iter().map(|p| iso * p).collect();
                let top_m = world.iter().map(|p| p.z).fold(f64::NEG_INFINITY, f64::max);
                let xy: Vec<[f64; 2]> = world.iter().map(|p| [p.x, p.y]).collect();
                Some(Footprint { name: o.spec.name.clone(), polygon: crate::stability::convex_hull(&xy), top_m })
            })
            .collect()
    }

    /// Ray-casting view of the scene for the camera: the floor analytically (most rays end
    /// there), everything else but the body through rapier's BVH.
    pub fn ray_scene(&self) -> WorldRays<'_> {
        let seen = G_OBJECT | G_LINK | G_TIP;
        let visible = self
            .pw
            .colliders
            .iter()
            .filter(|(_, c)| c.collision_groups().memberships.intersects(seen))
            .map(|(h, _)| h)
            .collect();
        WorldRays { world: self, visible }
    }
}

/// The scene as the camera sees it ([`RayScene`]): the floor analytically, the objects, links
/// and tips through rapier's ray casts; the body is not seen.
pub struct WorldRays<'a> {
    world: &'a World,
    /// What the camera can see (everything but the floor and the body), in [`RayScene::bounds`] order.
    visible: Vec<ColliderHandle>,
}

fn floor_t(origin: &Point3<f64>, dir: &Vector3<f64>) -> f64 {
    if dir.z < 0.0 && origin.z > 0.0 {
        -origin.z / dir.z
    } else {
        f64::INFINITY
    }
}

impl RayScene for WorldRays<'_> {
    fn bounds(&self) -> Option<Vec<(Point3<f64>, Point3<f64>)>> {
        let mut out = Vec::with_capacity(self.visible.len());
        for h in &self.visible {
            let a = self.world.pw.colliders.get(*h)?.compute_aabb();
            out.push((Point3::from(nv(a.mins)), Point3::from(nv(a.maxs))));
        }
        Some(out)
    }

    fn cast_candidates(&self, origin: &Point3<f64>, dir: &Vector3<f64>, max_t: f64, candidates: u64) -> Option<f64> {
        let floor_t = floor_t(origin, dir);
        let limit = floor_t.min(max_t).min(1e6) as f32;
        let ray = Ray::new(rv(&origin.coords), rv(dir));
        let mut best: Option<f32> = None;
        let mut bits = candidates;
        while bits != 0 {
            let i = bits.trailing_zeros() as usize;
            bits &= bits - 1;
            let Some(c) = self.visible.get(i).and_then(|h| self.world.pw.colliders.get(*h)) else { continue };
            if let Some(t) = c.shape().cast_ray(c.position(), &ray, best.unwrap_or(limit), true) {
                best = Some(t);
            }
        }
        best.map(f64::from).or((floor_t <= max_t).then_some(floor_t))
    }

    fn cast_background(&self, origin: &Point3<f64>, dir: &Vector3<f64>, max_t: f64) -> Option<f64> {
        let t = floor_t(origin, dir);
        (t <= max_t).then_some(t)
    }

    fn cast(&self, origin: &Point3<f64>, dir: &Vector3<f64>, max_t: f64) -> Option<f64> {
        let floor_t = floor_t(origin, dir);
        let limit = floor_t.min(max_t);
        let filter = QueryFilter::default().groups(InteractionGroups::new(
            Group::ALL,
            G_OBJECT | G_LINK | G_TIP,
            InteractionTestMode::And,
        ));
        let ray = Ray::new(rv(&origin.coords), rv(dir));
        let qp = self.world.pw.query_pipeline_with_filter(filter);
        let hit = qp.cast_ray(&ray, limit.min(1e6) as f32, true).map(|(_, t)| f64::from(t));
        hit.or((floor_t <= max_t).then_some(floor_t))
    }
}
