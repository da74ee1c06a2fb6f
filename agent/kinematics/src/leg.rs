//! One leg: its DH chain, limits and masses; forward kinematics, Jacobian, static torques.

use crate::chain::JointFrames;
use crate::dh::{DhConstants, DhRow};
use legi_core::{LegId, JOINTS_PER_LEG};
use nalgebra::{Isometry3, Matrix3, Matrix6x5, Point3, Vector3};

const N: usize = JOINTS_PER_LEG;

/// Position and velocity limits of one joint, as the model file gives them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimit {
    /// rad
    pub min: f64,
    /// rad
    pub max: f64,
    /// rad/s
    pub max_vel: f64,
    /// The source's "unpacked" angle, rad: a configuration the leg is built to be in.
    pub unpacked: f64,
}

impl JointLimit {
    /// True when `q` (rad) lies within `[min, max]`, ends included.
    pub fn contains(&self, q: f64) -> bool {
        q >= self.min && q <= self.max
    }

    /// `q` (rad) moved to the nearest angle within `[min, max]`.
    pub fn clamp(&self, q: f64) -> f64 {
        q.clamp(self.min, self.max)
    }
}

/// One leg of the robot model: its DH chain in base_link, joint limits, link masses and
/// capsule radii, and its stance; built and checked by [`RobotModel`](crate::RobotModel) at
/// load.
#[derive(Debug, Clone, PartialEq)]
pub struct LegModel {
    /// Which leg this is.
    pub id: LegId,
    /// Fixed transform base_link -> joint-1 frame.
    pub base: DhRow,
    /// Rows for coxa..tarsus; row i carries joint i's angle.
    pub links: [DhRow; N],
    /// Limits of each joint, coxa..tarsus.
    pub limits: [JointLimit; N],
    /// kg of the link moved by each joint (link i = DH row i).
    pub link_masses: [f64; N],
    /// Capsule radius of each link for collision checks, m.
    pub link_radii: [f64; N],
    /// Stance tip in base_link on flat ground: (stance x, stance y, -body_clearance).
    pub stance_tip: Vector3<f64>,
    /// Joint angles that put the tip at `stance_tip` pointing straight down (solved at load).
    pub(crate) stance_q: [f64; N],
    /// The base row's transform and the rows' constants, computed at load.
    pub(crate) base_iso: Isometry3<f64>,
    pub(crate) base_rot: Matrix3<f64>,
    pub(crate) link_consts: [DhConstants; N],
}

impl LegModel {
    /// Frames of joints 1..5 and of the tip, in base_link. Joint i turns about the z axis of
    /// frame i-1 of this array (frame 0 is joint 1's).
    pub fn link_frames(&self, q: &[f64; N]) -> [Isometry3<f64>; N + 1] {
        let mut frames = [Isometry3::identity(); N + 1];
        let mut t = self.base_iso;
        frames[0] = t;
        for i in 0..N {
            t *= self.link_consts[i].transform(q[i]);
            frames[i + 1] = t;
        }
        frames
    }

    /// Tip pose in base_link. The tip frame's x axis points along the tarsus.
    pub fn fk(&self, q: &[f64; N]) -> Isometry3<f64> {
        self.chain(q).tip_pose()
    }

    /// Geometric Jacobian of the tip in base_link: rows 0-2 linear velocity (m/s per rad/s),
    /// rows 3-5 angular velocity.
    pub fn jacobian(&self, q: &[f64; N]) -> Matrix6x5<f64> {
        self.chain(q).jacobian()
    }

    /// Centre of mass of each link in base_link: the middle of its DH link (the model's
    /// documented assumption).
    pub fn link_centres(&self, q: &[f64; N]) -> [Point3<f64>; N] {
        self.chain(q).frames().link_centres()
    }

    /// End points of each link's segment (frame origin before and after its DH row), for
    /// capsule collision shapes.
    pub fn link_segments(&self, q: &[f64; N]) -> [(Point3<f64>, Point3<f64>); N] {
        self.chain(q).frames().link_segments()
    }

    /// Joint torques, N*m, that the motors must exert to hold the leg still at `q` against
    /// gravity on its links and a force `tip_force` (N, base_link) that the environment
    /// applies to the tip. Sign: positive about each joint's positive axis (the DH z axis),
    /// the same sense as a positive joint angle. Equivalently tau = dV/dq with
    /// V = -sum(m_k g . c_k) - F . p_tip, so tau = -J_v^T F - sum(J_ck^T m_k g).
    pub fn static_torques(&self, q: &[f64; N], tip_force: Vector3<f64>, gravity: Vector3<f64>) -> [f64; N] {
        self.static_torques_at(self.chain(q).frames(), tip_force, gravity)
    }

    /// [`LegModel::static_torques`] from the leg's joint frames at those joint angles.
    pub fn static_torques_at(&self, c: &JointFrames, tip_force: Vector3<f64>, gravity: Vector3<f64>) -> [f64; N] {
        let tip = c.origin[N];
        let mut centres = [Vector3::zeros(); N];
        let mut weights = [Vector3::zeros(); N];
        for k in 0..N {
            centres[k] = (c.origin[k] + c.origin[k + 1]) * 0.5;
            weights[k] = gravity * self.link_masses[k];
        }
        let mut tau = [0.0; N];
        for i in 0..N {
            let o = c.origin[i];
            // Moment about joint i of every load downstream of it.
            let mut m = (tip - o).cross(&tip_force);
            for k in i..N {
                m += (centres[k] - o).cross(&weights[k]);
            }
            tau[i] = -c.axis[i].dot(&m);
        }
        tau
    }

    /// Joint angles of the stance tip (stance x, y at z = -body_clearance), tip pointing down.
    pub fn stance_joints(&self) -> [f64; N] {
        self.stance_q
    }

    /// (min, max) of each joint, rad.
    pub fn joint_limits(&self) -> [(f64, f64); N] {
        self.limits.map(|l| (l.min, l.max))
    }

    /// Velocity limit of each joint, rad/s.
    pub fn max_velocity(&self) -> [f64; N] {
        self.limits.map(|l| l.max_vel)
    }

    /// True when every joint angle of `q` (rad) lies within its limits.
    pub fn within_limits(&self, q: &[f64; N]) -> bool {
        self.limits.iter().zip(q).all(|(l, &v)| l.contains(v))
    }

    /// `q` (rad) with each joint moved to the nearest angle within its limits.
    pub fn clamp_to_limits(&self, q: &[f64; N]) -> [f64; N] {
        std::array::from_fn(|i| self.limits[i].clamp(q[i]))
    }

    /// The source's "unpacked" configuration.
    pub fn unpacked_joints(&self) -> [f64; N] {
        self.limits.map(|l| l.unpacked)
    }

    /// Total mass of the moving links, kg.
    pub fn mass(&self) -> f64 {
        self.link_masses.iter().sum()
    }
}
