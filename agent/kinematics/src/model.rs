//! The robot model file (TOML): body, six legs, camera mount and motor model.

use crate::dh::DhRow;
use crate::error::ModelError;
use crate::ik::{IkOptions, TipTarget};
use crate::leg::{JointLimit, LegModel};
use crate::motor::{MotorFile, MotorModel};
use legi_core::{LegId, Pose, LEG_COUNT};
use nalgebra::Vector3;
use serde::Deserialize;
use std::collections::BTreeMap;

/// The built-in model: CSIRO's Bullet hexapod (see the file for sources).
pub const BULLET_MODEL_TOML: &str = include_str!("../../models/bullet_hexapod.toml");

const SCHEMA_VERSION: u32 = 1;

/// The body as a box, for collision checks and the weight the legs carry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyModel {
    /// Along x, m.
    pub length: f64,
    /// Along y, m.
    pub width: f64,
    /// Along z, m.
    pub height: f64,
    /// kg (the body alone, without legs).
    pub mass: f64,
    /// x of the box centre in base_link, m (y and z are 0).
    pub center_x: f64,
    /// Height of base_link above flat ground in stance, m (base_link = base_footprint +
    /// (0, 0, clearance)).
    pub clearance: f64,
    /// Mass of each leg's fixed mount (`basem`), kg: carried by the body, moved by no joint.
    pub mount_mass: f64,
}

/// The whole robot as the model file describes it, checked at load: body, six legs (each with
/// its stance solved), camera mount and motor model. All geometry is in base_link.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotModel {
    /// The model's name in the file, e.g. "bullet_insectoid".
    pub name: String,
    /// The body box, its mass and the stance clearance.
    pub body: BodyModel,
    /// The depth camera's optical frame (x right, y down, z forward) in base_link.
    pub camera_mount: Pose,
    /// The motor every joint uses (all 30 are the same model).
    pub motor: MotorModel,
    /// Control period, s (OpenSHC time_delta).
    pub time_delta: f64,
    legs: [LegModel; LEG_COUNT],
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ModelFile {
    schema_version: u32,
    name: String,
    time_delta: f64,
    body_clearance: f64,
    body: BodyFile,
    link_mass: LinkMassFile,
    link_radius: PerJoint<f64>,
    camera_mount: CameraFile,
    motor: MotorFile,
    legs: BTreeMap<String, LegFile>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct BodyFile {
    length: f64,
    width: f64,
    height: f64,
    mass: f64,
    mount_inset: f64,
    center_x: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LinkMassFile {
    basem: f64,
    coxa: f64,
    coxat: f64,
    femur: f64,
    tibia: f64,
    tarsus: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PerJoint<T> {
    coxa: T,
    coxat: T,
    femur: T,
    tibia: T,
    tarsus: T,
}

impl<T> PerJoint<T> {
    fn into_array(self) -> [T; 5] {
        [self.coxa, self.coxat, self.femur, self.tibia, self.tarsus]
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraFile {
    position: [f64; 3],
    pitch_down_deg: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LegFile {
    stance_xy: [f64; 2],
    joints: PerJoint<JointFile>,
    dh: DhFile,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct JointFile {
    min: f64,
    max: f64,
    max_vel: f64,
    offset: f64,
    unpacked: f64,
    #[allow(dead_code)] // kept so the file can carry the source row verbatim
    packed_0: f64,
    #[allow(dead_code)]
    packed_1: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct DhFile {
    base: DhRow,
    coxa: DhRow,
    coxat: DhRow,
    femur: DhRow,
    tibia: DhRow,
    tarsus: DhRow,
}

const JOINT_NAMES: [&str; 5] = ["coxa", "coxat", "femur", "tibia", "tarsus"];

fn check(field: impl Into<String>, value: f64, rule: &'static str, ok: bool) -> Result<(), ModelError> {
    if value.is_finite() && ok {
        Ok(())
    } else {
        Err(ModelError::BadValue { field: field.into(), rule, value })
    }
}

fn positive(field: impl Into<String>, v: f64) -> Result<(), ModelError> {
    check(field, v, "finite and > 0", v > 0.0)
}

fn non_negative(field: impl Into<String>, v: f64) -> Result<(), ModelError> {
    check(field, v, "finite and >= 0", v >= 0.0)
}

fn finite(field: impl Into<String>, v: f64) -> Result<(), ModelError> {
    check(field, v, "finite", true)
}

impl RobotModel {
    /// The built-in Bullet model. It is part of the program and is tested, so failing to
    /// load it is a build defect, not bad input.
    pub fn bullet() -> RobotModel {
        match Self::from_toml_str(BULLET_MODEL_TOML) {
            Ok(m) => m,
            Err(e) => panic!("built-in robot model is broken: {e}"),
        }
    }

    /// Reads, parses and validates the model file at `path` (errors name the file).
    pub fn load(path: &std::path::Path) -> Result<RobotModel, ModelError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| ModelError::Read { path: path.display().to_string(), reason: e.to_string() })?;
        Self::from_toml_str(&text)
            .map_err(|source| ModelError::File { path: path.display().to_string(), source: Box::new(source) })
    }

    /// Parses and checks a model file's text: every number finite and in range, six legs, joint
    /// limits ordered, each leg's stance tip reachable (solved here, so a model that loads can
    /// stand).
    pub fn from_toml_str(text: &str) -> Result<RobotModel, ModelError> {
        let file: ModelFile = toml::from_str(text).map_err(|e| ModelError::Parse(e.to_string()))?;
        if file.schema_version != SCHEMA_VERSION {
            return Err(ModelError::SchemaVersion { found: file.schema_version, expected: SCHEMA_VERSION });
        }
        positive("time_delta", file.time_delta)?;
        positive("body_clearance", file.body_clearance)?;
        let b = &file.body;
        positive("body.length", b.length)?;
        positive("body.width", b.width)?;
        positive("body.height", b.height)?;
        positive("body.mass", b.mass)?;
        non_negative("body.mount_inset", b.mount_inset)?;
        finite("body.center_x", b.center_x)?;
        let lm = &file.link_mass;
        non_negative("link_mass.basem", lm.basem)?;
        let masses = [lm.coxa, lm.coxat, lm.femur, lm.tibia, lm.tarsus];
        for (name, m) in JOINT_NAMES.iter().zip(masses) {
            non_negative(format!("link_mass.{name}"), m)?;
        }
        let radii = file.link_radius.into_array();
        for (name, r) in JOINT_NAMES.iter().zip(radii) {
            positive(format!("link_radius.{name}"), r)?;
        }
        let cam = &file.camera_mount;
        for (i, v) in cam.position.iter().enumerate() {
            finite(format!("camera_mount.position[{i}]"), *v)?;
        }
        finite("camera_mount.pitch_down_deg", cam.pitch_down_deg)?;
        let m = &file.motor;
        positive("motor.stall_torque_nm", m.stall_torque_nm)?;
        positive("motor.stall_current_a", m.stall_current_a)?;
        positive("motor.voltage_v", m.voltage_v)?;
        positive("motor.effort_reg_to_ma", m.effort_reg_to_ma)?;
        positive("motor.overload_threshold_ma", m.overload_threshold_ma)?;
        check(
            "motor.shutdown_ma",
            m.shutdown_ma,
            "finite and above overload_threshold_ma",
            m.shutdown_ma > m.overload_threshold_ma,
        )?;

        for name in file.legs.keys() {
            if name.parse::<LegId>().is_err() {
                return Err(ModelError::UnknownLeg(name.clone()));
            }
        }
        let mut legs_by_id: BTreeMap<LegId, LegFile> = BTreeMap::new();
        for (name, leg) in file.legs {
            if let Ok(id) = name.parse::<LegId>() {
                legs_by_id.insert(id, leg);
            }
        }
        let mut legs = Vec::with_capacity(LEG_COUNT);
        for id in LegId::ALL {
            let leg = legs_by_id.remove(&id).ok_or(ModelError::MissingLeg(id))?;
            legs.push(build_leg(id, leg, masses, radii, file.body_clearance)?);
        }
        let legs: [LegModel; LEG_COUNT] = match legs.try_into() {
            Ok(l) => l,
            Err(_) => unreachable!("one leg per LegId was pushed"),
        };

        Ok(RobotModel {
            name: file.name,
            body: BodyModel {
                length: b.length,
                width: b.width,
                height: b.height,
                mass: b.mass,
                center_x: b.center_x,
                clearance: file.body_clearance,
                mount_mass: lm.basem,
            },
            camera_mount: Pose::camera_pitched_down(cam.position, cam.pitch_down_deg.to_radians()),
            motor: MotorModel::from_file(file.motor),
            time_delta: file.time_delta,
            legs,
        })
    }

    /// The model of leg `id`.
    pub fn leg(&self, id: LegId) -> &LegModel {
        &self.legs[id.index()]
    }

    /// All six legs, in [`LegId::ALL`] order.
    pub fn legs(&self) -> &[LegModel; LEG_COUNT] {
        &self.legs
    }

    /// The camera's optical frame in base_footprint with the body at its neutral pose (base_link
    /// `body.clearance` above the floor): where the camera is when nothing says otherwise.
    pub fn camera_in_footprint(&self) -> nalgebra::Isometry3<f64> {
        self.camera_in_footprint_posed(&nalgebra::Isometry3::identity())
    }

    /// The camera's optical frame in base_footprint with the body at `body`, its pose in the
    /// neutral body frame (base_link `body.clearance` above the floor; OpenSHC's `/shc/pose`).
    pub fn camera_in_footprint_posed(&self, body: &nalgebra::Isometry3<f64>) -> nalgebra::Isometry3<f64> {
        nalgebra::Isometry3::translation(0.0, 0.0, self.body.clearance) * body * self.camera_mount.to_isometry()
    }

    /// Total mass, kg: body, mounts and all links.
    pub fn total_mass(&self) -> f64 {
        self.body.mass + LEG_COUNT as f64 * self.body.mount_mass + self.legs.iter().map(|l| l.mass()).sum::<f64>()
    }
}

fn build_leg(id: LegId, f: LegFile, masses: [f64; 5], radii: [f64; 5], clearance: f64) -> Result<LegModel, ModelError> {
    let rows = [f.dh.coxa, f.dh.coxat, f.dh.femur, f.dh.tibia, f.dh.tarsus];
    for (name, row) in ["base"].iter().chain(JOINT_NAMES.iter()).zip([f.dh.base].iter().chain(rows.iter())) {
        if !row.is_finite() {
            return Err(ModelError::BadValue {
                field: format!("legs.{id}.dh.{name}"),
                rule: "all finite",
                value: f64::NAN,
            });
        }
    }
    let joints = f.joints.into_array();
    let mut limits = [JointLimit { min: 0.0, max: 0.0, max_vel: 0.0, unpacked: 0.0 }; 5];
    for (i, j) in joints.iter().enumerate() {
        let name = JOINT_NAMES[i];
        finite(format!("legs.{id}.joints.{name}.min"), j.min)?;
        finite(format!("legs.{id}.joints.{name}.max"), j.max)?;
        finite(format!("legs.{id}.joints.{name}.offset"), j.offset)?;
        finite(format!("legs.{id}.joints.{name}.unpacked"), j.unpacked)?;
        positive(format!("legs.{id}.joints.{name}.max_vel"), j.max_vel)?;
        if j.min >= j.max {
            return Err(ModelError::BadJointLimits { leg: id, joint: name, min: j.min, max: j.max });
        }
        limits[i] = JointLimit { min: j.min, max: j.max, max_vel: j.max_vel, unpacked: j.unpacked.clamp(j.min, j.max) };
    }
    for (i, v) in f.stance_xy.iter().enumerate() {
        finite(format!("legs.{id}.stance_xy[{i}]"), *v)?;
    }
    let stance_tip = Vector3::new(f.stance_xy[0], f.stance_xy[1], -clearance);
    let mut leg = LegModel {
        id,
        base: f.dh.base,
        links: rows,
        limits,
        link_masses: masses,
        link_radii: radii,
        stance_tip,
        stance_q: [0.0; 5],
        base_iso: f.dh.base.transform(0.0),
        base_rot: f.dh.base.transform(0.0).rotation.to_rotation_matrix().into_inner(),
        link_consts: rows.map(|r| r.constants()),
    };
    let target = TipTarget::pointing_down(stance_tip);
    let seed = leg.unpacked_joints();
    let sol = leg
        .ik(
            &target,
            &seed,
            &IkOptions {
                max_iterations: 300,
                position_tolerance: 1e-9,
                orientation_tolerance: 1e-9,
                ..IkOptions::default()
            },
        )
        .map_err(|e| ModelError::Parse(e.to_string()))?;
    if !sol.reachable {
        return Err(ModelError::StanceUnreachable {
            leg: id,
            tip: [stance_tip.x, stance_tip.y, stance_tip.z],
            residual: sol.position_residual,
        });
    }
    leg.stance_q = sol.q;
    Ok(leg)
}
