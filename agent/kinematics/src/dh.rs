//! One row of a classical Denavit-Hartenberg chain, in OpenSHC's convention.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::Deserialize;

/// `T = Rz(theta + q) * Tz(d) * Tx(r) * Rx(alpha)` (OpenSHC `createDHMatrix`).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DhRow {
    /// Offset along the previous frame's z axis, m.
    pub d: f64,
    /// Angle about the previous frame's z axis added to the joint angle, rad (the joint's zero).
    pub theta: f64,
    /// Offset along the new x axis (the classical `a`), m.
    pub r: f64,
    /// Twist about the new x axis, rad.
    pub alpha: f64,
}

impl DhRow {
    /// The row's transform with joint angle `q` (rad): from the frame before the row to the frame
    /// after it.
    pub fn transform(&self, q: f64) -> Isometry3<f64> {
        let th = self.theta + q;
        let (s, c) = th.sin_cos();
        let rot = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), th)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), self.alpha);
        Isometry3::from_parts(Translation3::new(self.r * c, self.r * s, self.d), rot)
    }

    /// The parts of the transform that do not depend on q, for [`DhRow::transform_fast`].
    pub(crate) fn constants(&self) -> DhConstants {
        let (sa, ca) = (0.5 * self.alpha).sin_cos();
        let (sin_alpha, cos_alpha) = self.alpha.sin_cos();
        DhConstants { d: self.d, theta: self.theta, r: self.r, sa, ca, sin_alpha, cos_alpha }
    }

    pub(crate) fn is_finite(&self) -> bool {
        [self.d, self.theta, self.r, self.alpha].iter().all(|v| v.is_finite())
    }
}

/// A DH row with sin/cos of alpha/2 precomputed: one sin_cos per joint per FK instead of
/// three (FK is the inner loop of IK, and IK of planning).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct DhConstants {
    pub(crate) d: f64,
    pub(crate) theta: f64,
    pub(crate) r: f64,
    /// sin and cos of alpha / 2 (the quaternion form).
    sa: f64,
    ca: f64,
    /// sin and cos of alpha (the rotation-matrix form, [`crate::chain`]).
    pub(crate) sin_alpha: f64,
    pub(crate) cos_alpha: f64,
}

impl DhConstants {
    pub(crate) fn transform(&self, q: f64) -> Isometry3<f64> {
        let (sh, ch) = (0.5 * (self.theta + q)).sin_cos();
        // Rz(th) * Rx(alpha) as a quaternion, from the half angles.
        let rot = UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(
            ch * self.ca,
            ch * self.sa,
            sh * self.sa,
            sh * self.ca,
        ));
        let (s, c) = (2.0 * sh * ch, ch * ch - sh * sh);
        Isometry3::from_parts(Translation3::new(self.r * c, self.r * s, self.d), rot)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix4;

    /// The row as the explicit matrix product, to check the closed form above.
    fn by_matrices(row: &DhRow, q: f64) -> Matrix4<f64> {
        let rz = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), row.theta + q).to_homogeneous();
        let tz = Translation3::new(0.0, 0.0, row.d).to_homogeneous();
        let tx = Translation3::new(row.r, 0.0, 0.0).to_homogeneous();
        let rx = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), row.alpha).to_homogeneous();
        rz * tz * tx * rx
    }

    #[test]
    fn closed_form_matches_the_matrix_product() {
        let row = DhRow { d: 0.195, theta: -1.571, r: -0.047, alpha: 1.571 };
        for q in [-2.0, -0.3, 0.0, 0.7, 2.5] {
            let a = row.transform(q).to_homogeneous();
            let b = by_matrices(&row, q);
            assert!((a - b).abs().max() < 1e-12, "q = {q}");
            let c = row.constants().transform(q).to_homogeneous();
            assert!((c - b).abs().max() < 1e-12, "q = {q}");
        }
    }
}
