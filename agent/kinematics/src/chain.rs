//! Forward kinematics as rotation-matrix columns, for the inner loop of IK: each DH row
//! turns two columns by the joint angle and two by alpha (about 40 flops a joint), where
//! composing [`nalgebra::Isometry3`]s goes through quaternion products and rotations. It
//! gives exactly what an IK iteration needs (the joint axes and origins for the Jacobian,
//! the tip and the direction of the tarsus) and nothing else. Public so that a planner can
//! keep the chain its IK ended at and take link shapes and static torques from it instead of
//! running the forward kinematics again.

use crate::leg::LegModel;
use legi_core::{LegId, JOINTS_PER_LEG};
use nalgebra::{Isometry3, Matrix3, Matrix6x5, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

const N: usize = JOINTS_PER_LEG;

/// The leg's frames at some joint angles, in base_link. Made only by [`LegModel::chain`],
/// so it always matches the leg and joints it records.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Chain {
    pub(crate) leg: LegId,
    pub(crate) q: [f64; N],
    pub(crate) frames: JointFrames,
    /// The tip frame's rotation; its x axis points along the tarsus.
    pub(crate) tip_rotation: Matrix3<f64>,
}

/// Where the joints are and which way they turn, at some joint angles: what link shapes and
/// static torques need (a planner keeps one per sample, so it is kept small).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointFrames {
    /// Joint i turns about `axis[i]` through `origin[i]`.
    pub(crate) axis: [Vector3<f64>; N],
    /// Frame origins of joints 1..5; `origin[N]` is the tip.
    pub(crate) origin: [Vector3<f64>; N + 1],
}

impl JointFrames {
    /// End points of each link's segment, as [`LegModel::link_segments`].
    pub fn link_segments(&self) -> [(Point3<f64>, Point3<f64>); N] {
        let o = &self.origin;
        std::array::from_fn(|i| (Point3::from(o[i]), Point3::from(o[i + 1])))
    }

    /// Centre of mass of each link, as [`LegModel::link_centres`].
    pub fn link_centres(&self) -> [Point3<f64>; N] {
        let o = &self.origin;
        std::array::from_fn(|i| Point3::from((o[i] + o[i + 1]) * 0.5))
    }
}

impl Chain {
    /// A placeholder to be overwritten by [`LegModel::chain_into`].
    pub(crate) fn empty(leg: LegId) -> Self {
        let z = Vector3::zeros();
        Chain {
            leg,
            q: [0.0; N],
            frames: JointFrames { axis: [z; N], origin: [z; N + 1] },
            tip_rotation: Matrix3::zeros(),
        }
    }

    /// Joint axes and origins at these joints, for link shapes and static torques.
    pub fn frames(&self) -> &JointFrames {
        &self.frames
    }

    /// The leg whose chain this is.
    pub fn leg(&self) -> LegId {
        self.leg
    }

    /// The joint angles it is the chain at.
    pub fn joints(&self) -> [f64; N] {
        self.q
    }

    /// Tip position in base_link, m.
    pub fn tip(&self) -> Vector3<f64> {
        self.frames.origin[N]
    }

    /// The tip pose, as [`LegModel::fk`] gives it.
    pub fn tip_pose(&self) -> Isometry3<f64> {
        let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(self.tip_rotation));
        Isometry3::from_parts(Translation3::from(self.tip()), rot)
    }

    /// Geometric Jacobian of the tip, as [`LegModel::jacobian`].
    pub fn jacobian(&self) -> Matrix6x5<f64> {
        let tip = self.tip();
        let mut j = Matrix6x5::zeros();
        for i in 0..N {
            let z = self.frames.axis[i];
            let v = z.cross(&(tip - self.frames.origin[i]));
            j.fixed_view_mut::<3, 1>(0, i).copy_from(&v);
            j.fixed_view_mut::<3, 1>(3, i).copy_from(&z);
        }
        j
    }
}

impl LegModel {
    /// The chain at `q`, by rotation-matrix columns (`T = Rz(theta + q) Tz(d) Tx(r) Rx(alpha)`
    /// applied to the frame so far).
    pub fn chain(&self, q: &[f64; N]) -> Chain {
        let mut c = Chain::empty(self.id);
        self.chain_into(q, &mut c);
        c
    }

    /// [`LegModel::chain`] written into `out` (the IK's inner loop keeps its chains in place).
    pub(crate) fn chain_into(&self, q: &[f64; N], out: &mut Chain) {
        let r0 = self.base_rot;
        let (mut x, mut y, mut z) = (r0.column(0).into_owned(), r0.column(1).into_owned(), r0.column(2).into_owned());
        let mut p = self.base_iso.translation.vector;
        for i in 0..N {
            out.frames.axis[i] = z;
            out.frames.origin[i] = p;
            let k = &self.link_consts[i];
            let (s, c) = (k.theta + q[i]).sin_cos();
            // Rz(theta + q): x and y turn about z.
            let xr = x * c + y * s;
            let yr = y * c - x * s;
            // Tz(d) Tx(r): along the old z, then along the turned x.
            p += z * k.d + xr * k.r;
            // Rx(alpha): y and z turn about the new x.
            let (sa, ca) = (k.sin_alpha, k.cos_alpha);
            x = xr;
            y = yr * ca + z * sa;
            z = z * ca - yr * sa;
        }
        out.frames.origin[N] = p;
        out.tip_rotation = Matrix3::from_columns(&[x, y, z]);
        out.leg = self.id;
        out.q = *q;
    }
}

#[cfg(test)]
mod tests {
    use crate::RobotModel;
    use legi_core::LegId;

    #[test]
    fn matches_the_isometry_chain() {
        let m = RobotModel::bullet();
        for id in LegId::ALL {
            let leg = m.leg(id);
            for k in 0..200 {
                // Spread over and beyond the joint box (the maths does not care about limits).
                let q: [f64; 5] = std::array::from_fn(|i| ((k * 7 + i * 13) % 97) as f64 / 97.0 * 6.0 - 3.0);
                let frames = leg.link_frames(&q);
                let c = leg.chain(&q);
                for i in 0..5 {
                    assert!((frames[i].translation.vector - c.frames.origin[i]).amax() < 1e-12);
                    assert!((frames[i].rotation * nalgebra::Vector3::z() - c.frames.axis[i]).amax() < 1e-12);
                }
                assert!((frames[5].translation.vector - c.tip()).amax() < 1e-12);
                assert!((frames[5].rotation.to_rotation_matrix().into_inner() - c.tip_rotation).amax() < 1e-12);
                // The Jacobian from the isometries, column by column.
                let tip = frames[5].translation.vector;
                let j = c.jacobian();
                for i in 0..5 {
                    let z = frames[i].rotation * nalgebra::Vector3::z();
                    let v = z.cross(&(tip - frames[i].translation.vector));
                    assert!((j.fixed_view::<3, 1>(0, i) - v).amax() < 1e-12);
                    assert!((j.fixed_view::<3, 1>(3, i) - z).amax() < 1e-12);
                }
                let fk = leg.fk(&q);
                assert!((fk.to_homogeneous() - frames[5].to_homogeneous()).amax() < 1e-12);
                // What a planner takes from a kept chain is what the leg gives from q.
                assert_eq!(c.frames().link_segments(), leg.link_segments(&q));
                assert_eq!(c.frames().link_centres(), leg.link_centres(&q));
                let (f, g) = (nalgebra::Vector3::new(1.0, -2.0, 0.5), nalgebra::Vector3::new(0.0, 0.0, -9.81));
                assert_eq!(leg.static_torques_at(c.frames(), f, g), leg.static_torques(&q, f, g));
            }
        }
    }
}
