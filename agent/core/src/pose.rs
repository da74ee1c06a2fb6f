//! A rigid transform with a plain, schema-friendly serialised form.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// A pose of a child frame in a parent frame: `p_parent = rotation * p_child + translation`.
///
/// Serialised as `{"translation": [x, y, z], "rotation": [w, x, y, z]}` (metres; unit
/// quaternion, scalar first, as PCD's `VIEWPOINT` writes it).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Pose {
    /// Position of the child origin in the parent frame, m.
    pub translation: [f64; 3],
    /// Orientation as a unit quaternion `[w, x, y, z]`; normalised on use.
    pub rotation: [f64; 4],
}

impl Default for Pose {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Pose {
    /// Child frame coincides with the parent: no translation, no rotation.
    pub const IDENTITY: Pose = Pose { translation: [0.0; 3], rotation: [1.0, 0.0, 0.0, 0.0] };

    /// A pose from a translation (m) and a quaternion `[w, x, y, z]`, stored as given (not
    /// normalised, not checked; see [`Pose::is_valid`]).
    pub fn new(translation: [f64; 3], rotation_wxyz: [f64; 4]) -> Self {
        Self { translation, rotation: rotation_wxyz }
    }

    /// True when every number is finite and the quaternion has a usable length.
    pub fn is_valid(&self) -> bool {
        let finite = self.translation.iter().chain(self.rotation.iter()).all(|v| v.is_finite());
        let norm2: f64 = self.rotation.iter().map(|v| v * v).sum();
        finite && norm2 > 1e-12
    }

    /// The transform as an nalgebra isometry. An invalid quaternion becomes the identity
    /// rotation so that this never panics; callers that care check [`Pose::is_valid`].
    pub fn to_isometry(&self) -> Isometry3<f64> {
        let [w, x, y, z] = self.rotation;
        let q = Quaternion::new(w, x, y, z);
        let rot = if self.is_valid() { UnitQuaternion::from_quaternion(q) } else { UnitQuaternion::identity() };
        let [tx, ty, tz] = self.translation;
        Isometry3::from_parts(Translation3::new(tx, ty, tz), rot)
    }

    /// The pose of an nalgebra isometry (its quaternion is already unit).
    pub fn from_isometry(iso: &Isometry3<f64>) -> Self {
        let t = iso.translation.vector;
        let q = iso.rotation.into_inner();
        Self { translation: [t.x, t.y, t.z], rotation: [q.w, q.i, q.j, q.k] }
    }

    /// The translation as a vector, m, in the parent frame.
    pub fn translation_vector(&self) -> Vector3<f64> {
        Vector3::from(self.translation)
    }

    /// The orientation that maps a camera's optical frame (x right, y down, z forward) onto
    /// REP-103 body axes (x forward, y left, z up): a level camera looking along +x.
    pub fn optical_to_body_level() -> UnitQuaternion<f64> {
        let m = nalgebra::Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
        UnitQuaternion::from_matrix(&m)
    }

    /// A camera on the body at `position`, looking forward and pitched down by `pitch_down`
    /// radians, in the optical-frame convention depth drivers use.
    pub fn camera_pitched_down(position: [f64; 3], pitch_down: f64) -> Self {
        let pitch = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), pitch_down);
        let rot = pitch * Self::optical_to_body_level();
        let [x, y, z] = position;
        Self::from_isometry(&Isometry3::from_parts(Translation3::new(x, y, z), rot))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_through_isometry() {
        let p = Pose::camera_pitched_down([0.15, 0.0, 0.25], 40f64.to_radians());
        let back = Pose::from_isometry(&p.to_isometry());
        for i in 0..3 {
            assert!((p.translation[i] - back.translation[i]).abs() < 1e-12);
        }
        let dot: f64 = p.rotation.iter().zip(back.rotation.iter()).map(|(a, b)| a * b).sum();
        assert!((dot.abs() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn pitched_camera_matches_the_synthetic_frames_viewpoint() {
        // shared/data/clouds/README.md: VIEWPOINT 0.15 0 0.25 0.298836 -0.640856 0.640856 -0.298836
        let p = Pose::camera_pitched_down([0.15, 0.0, 0.25], 40f64.to_radians());
        let expected = [0.298836, -0.640856, 0.640856, -0.298836];
        let dot: f64 = p.rotation.iter().zip(expected.iter()).map(|(a, b)| a * b).sum();
        assert!(dot.abs() > 1.0 - 1e-6, "{:?}", p.rotation);
        // The optical axis points forward and 40 degrees down.
        let axis = p.to_isometry().rotation * Vector3::z();
        assert!((axis.x - 40f64.to_radians().cos()).abs() < 1e-9);
        assert!((axis.z + 40f64.to_radians().sin()).abs() < 1e-9);
    }

    #[test]
    fn invalid_quaternion_never_panics() {
        let p = Pose::new([f64::NAN, 0.0, 0.0], [0.0; 4]);
        assert!(!p.is_valid());
        let _ = p.to_isometry();
    }
}
