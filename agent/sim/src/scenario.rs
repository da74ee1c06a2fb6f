//! Scenario files: the floor, the objects, the camera's noise and the physics step of one
//! simulated experiment. TOML, parsed from bytes and validated into typed errors.

use crate::surface::{Material, Surface};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// A whole experiment setting. Positions are in base_footprint (= world here): x forward,
/// y left, floor at z = 0, robot centre at the origin.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// The scenario's name, e.g. "object2_carpet".
    pub name: String,
    /// Default seed for the camera noise (callers may pass their own).
    pub seed: u64,
    /// The floor (sets each object's friction).
    pub surface: Surface,
    /// The physics step and gravity.
    pub physics: PhysicsSettings,
    /// The simulated D435's noise and invalid pixels.
    pub camera: CameraSettings,
    /// The objects on the floor (none: an empty floor).
    #[serde(default)]
    pub objects: Vec<ObjectSpec>,
}

/// How the rapier world steps: substeps per control period, and gravity.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PhysicsSettings {
    /// Physics steps per control period (the model's time_delta); the physics step is
    /// time_delta / substeps.
    pub substeps: u32,
    /// Gravity, m/s^2 (positive, acts along -z).
    #[serde(default = "default_gravity")]
    pub gravity: f64,
}

fn default_gravity() -> f64 {
    9.81
}

/// The simulated D435's noise, as the synthetic frames in shared/data/clouds were made:
/// sigma(z) = clamp(sigma_base + sigma_quadratic * z^2, sigma_min, sigma_max) on depth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CameraSettings {
    /// false gives exact depths (for analytic tests).
    pub noise: bool,
    /// Constant term of the depth noise's sigma, m.
    pub sigma_base_m: f64,
    /// Coefficient of z^2 in the depth noise's sigma, 1/m (sigma in m for z in m).
    pub sigma_quadratic_per_m: f64,
    /// Smallest depth noise sigma, m.
    pub sigma_min_m: f64,
    /// Largest depth noise sigma, m.
    pub sigma_max_m: f64,
    /// Depth quantum, m (0 = none).
    pub quantum_m: f64,
    /// Depth beyond this is invalid (NaN), m.
    pub max_range_m: f64,
    /// Share of pixels set to NaN at random.
    pub nan_fraction: f64,
    /// Share of pixels set to (0, 0, 0) at random, as librealsense writes for no depth.
    pub zero_fraction: f64,
    /// Keep every n-th pixel in u and v (1 = full 640x480).
    #[serde(default = "one")]
    pub decimation: u32,
}

fn one() -> u32 {
    1
}

impl Default for CameraSettings {
    fn default() -> Self {
        Self {
            noise: true,
            sigma_base_m: 0.002,
            sigma_quadratic_per_m: 0.002,
            sigma_min_m: 0.002,
            sigma_max_m: 0.005,
            quantum_m: 0.001,
            max_range_m: 3.0,
            nan_fraction: 0.03,
            zero_fraction: 0.005,
            decimation: 1,
        }
    }
}

/// An object's shape, centred on its footprint, standing on the floor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ObjectShape {
    /// Length along x, width along y, height along z (before yaw), m.
    Box {
        /// Along x before yaw, m.
        length_m: f64,
        /// Along y before yaw, m.
        width_m: f64,
        /// Along z, m.
        height_m: f64,
    },
    /// Upright cylinder.
    Cylinder {
        /// Diameter, m.
        diameter_m: f64,
        /// Along z, m.
        height_m: f64,
    },
}

impl ObjectShape {
    /// Height above the floor, m.
    pub fn height(&self) -> f64 {
        match *self {
            ObjectShape::Box { height_m, .. } | ObjectShape::Cylinder { height_m, .. } => height_m,
        }
    }

    fn dimensions(&self) -> Vec<(&'static str, f64)> {
        match *self {
            ObjectShape::Box { length_m, width_m, height_m } => {
                vec![("length_m", length_m), ("width_m", width_m), ("height_m", height_m)]
            }
            ObjectShape::Cylinder { diameter_m, height_m } => {
                vec![("diameter_m", diameter_m), ("height_m", height_m)]
            }
        }
    }
}

/// One object standing on the floor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ObjectSpec {
    /// Unique within the scenario; reports and contacts name the object by it.
    pub name: String,
    /// Shape and size.
    pub shape: ObjectShape,
    /// Mass, kg.
    pub mass_kg: f64,
    /// What its underside is made of (with the surface, sets its friction); default cardboard.
    #[serde(default)]
    pub material: Material,
    /// Centre of the footprint on the floor, [x, y], m.
    pub centre_m: [f64; 2],
    /// Rotation about z, rad.
    #[serde(default)]
    pub yaw_rad: f64,
    /// A fixed object cannot move (the "immovable obstacle").
    #[serde(default)]
    pub fixed: bool,
}

/// Why a scenario cannot be read or is not usable.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("cannot read scenario file {path}: {reason}")]
    Io {
        /// The path asked for.
        path: String,
        /// The operating system's error.
        reason: String,
    },
    /// The bytes are not UTF-8 text.
    #[error("scenario is not valid UTF-8")]
    NotUtf8,
    /// Not TOML, or not a scenario's keys and types; the parser's message.
    #[error("scenario TOML: {0}")]
    Toml(String),
    /// A number that is NaN or infinite.
    #[error("scenario {field}: {value} is not a finite number")]
    NotFinite {
        /// The key's path, e.g. `objects[0] (box).mass_kg`.
        field: String,
        /// The value found.
        value: f64,
    },
    /// A number outside its allowed range.
    #[error("scenario {field}: {value} must be {rule}")]
    OutOfRange {
        /// The key's path, e.g. `camera.decimation`.
        field: String,
        /// The value found.
        value: f64,
        /// What it must be, e.g. "in 1..=64".
        rule: &'static str,
    },
    /// Two objects have the same name (both fields hold it).
    #[error("scenario objects {0:?} and {1:?} share a name")]
    DuplicateObject(String, String),
    /// An object stands inside the robot body's footprint (it would start interpenetrating).
    #[error("scenario object {0:?} overlaps the robot's footprint")]
    InsideRobot(String),
    /// No built-in scenario of that name; the second field lists the built-ins.
    #[error("no built-in scenario {0:?}; built-ins are {1}")]
    UnknownBuiltin(String, String),
    /// The scenario file was read but is not a usable scenario.
    #[error("scenario {path}: {source}")]
    File {
        /// The file.
        path: String,
        /// What is wrong with it.
        source: Box<ScenarioError>,
    },
}

/// The scenarios that ship with the agent (agent/scenarios/*.toml).
pub const BUILTIN: [(&str, &str); 12] = [
    ("object2_carpet", include_str!("../../scenarios/object2_carpet.toml")),
    ("object1_carpet", include_str!("../../scenarios/object1_carpet.toml")),
    ("object2_concrete", include_str!("../../scenarios/object2_concrete.toml")),
    ("object2_marble", include_str!("../../scenarios/object2_marble.toml")),
    ("object3_carpet", include_str!("../../scenarios/object3_carpet.toml")),
    ("immovable_box", include_str!("../../scenarios/immovable_box.toml")),
    ("object2_carpet_far", include_str!("../../scenarios/object2_carpet_far.toml")),
    ("object1_carpet_far", include_str!("../../scenarios/object1_carpet_far.toml")),
    ("object2_concrete_far", include_str!("../../scenarios/object2_concrete_far.toml")),
    ("object2_marble_far", include_str!("../../scenarios/object2_marble_far.toml")),
    ("object3_carpet_far", include_str!("../../scenarios/object3_carpet_far.toml")),
    ("immovable_box_far", include_str!("../../scenarios/immovable_box_far.toml")),
];

impl Scenario {
    /// The default experiment: Object 2 on carpet.
    pub const DEFAULT: &'static str = "object2_carpet";

    /// Parses and validates a scenario file's bytes.
    pub fn from_toml_bytes(bytes: &[u8]) -> Result<Self, ScenarioError> {
        let text = std::str::from_utf8(bytes).map_err(|_| ScenarioError::NotUtf8)?;
        let s: Scenario = toml::from_str(text).map_err(|e| ScenarioError::Toml(e.to_string()))?;
        s.validate()?;
        Ok(s)
    }

    /// Reads and validates a user's scenario file.
    pub fn load(path: &std::path::Path) -> Result<Self, ScenarioError> {
        let bytes = std::fs::read(path)
            .map_err(|e| ScenarioError::Io { path: path.display().to_string(), reason: e.to_string() })?;
        Self::from_toml_bytes(&bytes)
            .map_err(|e| ScenarioError::File { path: path.display().to_string(), source: Box::new(e) })
    }

    /// A built-in scenario by name, or else a file at that path.
    pub fn resolve(name_or_path: &str) -> Result<Self, ScenarioError> {
        if BUILTIN.iter().any(|(n, _)| *n == name_or_path) {
            Self::builtin(name_or_path)
        } else {
            Self::load(std::path::Path::new(name_or_path))
        }
    }

    /// The built-in scenario `name` (see [`BUILTIN`]), parsed and checked.
    pub fn builtin(name: &str) -> Result<Self, ScenarioError> {
        let (_, text) = BUILTIN.iter().find(|(n, _)| *n == name).ok_or_else(|| {
            let names: Vec<&str> = BUILTIN.iter().map(|(n, _)| *n).collect();
            ScenarioError::UnknownBuiltin(name.to_string(), names.join(", "))
        })?;
        Self::from_toml_bytes(text.as_bytes())
    }

    /// Checks every number is finite and in range, object names are unique and no object stands
    /// inside the robot's footprint.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        let p = &self.physics;
        range("physics.substeps", p.substeps as f64, |v| (1.0..=100.0).contains(&v), "in 1..=100")?;
        positive("physics.gravity", p.gravity, true)?;
        let c = &self.camera;
        for (f, v) in [
            ("camera.sigma_base_m", c.sigma_base_m),
            ("camera.sigma_quadratic_per_m", c.sigma_quadratic_per_m),
            ("camera.sigma_min_m", c.sigma_min_m),
            ("camera.quantum_m", c.quantum_m),
        ] {
            positive(f, v, true)?;
        }
        positive("camera.sigma_max_m", c.sigma_max_m, true)?;
        range("camera.sigma_max_m", c.sigma_max_m, |v| v >= c.sigma_min_m, ">= sigma_min_m")?;
        positive("camera.max_range_m", c.max_range_m, false)?;
        range("camera.nan_fraction", c.nan_fraction, |v| (0.0..=1.0).contains(&v), "in [0, 1]")?;
        range("camera.zero_fraction", c.zero_fraction, |v| (0.0..=1.0).contains(&v), "in [0, 1]")?;
        range("camera.nan_fraction + zero_fraction", c.nan_fraction + c.zero_fraction, |v| v <= 1.0, "<= 1")?;
        range("camera.decimation", c.decimation as f64, |v| (1.0..=64.0).contains(&v), "in 1..=64")?;
        for (i, o) in self.objects.iter().enumerate() {
            let f = |k: &str| format!("objects[{i}] ({}).{k}", o.name);
            positive(&f("mass_kg"), o.mass_kg, false)?;
            for (k, v) in o.shape.dimensions() {
                positive(&f(&format!("shape.{k}")), v, false)?;
                range(&f(&format!("shape.{k}")), v, |v| v <= 5.0, "<= 5 m")?;
            }
            for (k, v) in [("centre_m[0]", o.centre_m[0]), ("centre_m[1]", o.centre_m[1]), ("yaw_rad", o.yaw_rad)] {
                finite(&f(k), v)?;
                range(&f(k), v, |v| v.abs() <= 50.0, "within 50 of zero")?;
            }
            if self.objects[..i].iter().any(|p| p.name == o.name) {
                return Err(ScenarioError::DuplicateObject(o.name.clone(), o.name.clone()));
            }
            // The body's footprint: objects placed inside it would start interpenetrating.
            if o.centre_m[0].abs() < 0.3 && o.centre_m[1].abs() < 0.07 {
                return Err(ScenarioError::InsideRobot(o.name.clone()));
            }
        }
        Ok(())
    }
}

fn finite(field: &str, v: f64) -> Result<(), ScenarioError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ScenarioError::NotFinite { field: field.to_string(), value: v })
    }
}

fn positive(field: &str, v: f64, zero_ok: bool) -> Result<(), ScenarioError> {
    finite(field, v)?;
    if v > 0.0 || (zero_ok && v == 0.0) {
        Ok(())
    } else {
        Err(ScenarioError::OutOfRange {
            field: field.to_string(),
            value: v,
            rule: if zero_ok { ">= 0" } else { "> 0" },
        })
    }
}

fn range(field: &str, v: f64, ok: impl Fn(f64) -> bool, rule: &'static str) -> Result<(), ScenarioError> {
    finite(field, v)?;
    if ok(v) {
        Ok(())
    } else {
        Err(ScenarioError::OutOfRange { field: field.to_string(), value: v, rule })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_builtin_parses_and_validates() {
        for (name, _) in BUILTIN {
            let s = Scenario::builtin(name).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(s.name, name);
        }
        assert!(matches!(Scenario::builtin("nope"), Err(ScenarioError::UnknownBuiltin(..))));
    }

    #[test]
    fn default_is_object2_on_carpet_as_table_1() {
        let s = Scenario::builtin(Scenario::DEFAULT).unwrap();
        assert_eq!(s.surface, Surface::Carpet);
        let o = &s.objects[0];
        assert_eq!(o.mass_kg, 0.39);
        let ObjectShape::Box { length_m, width_m, height_m } = o.shape else { panic!("not a box") };
        assert_eq!((length_m, width_m, height_m), (0.300, 0.224, 0.115));
        // Table 1's (360, -30) mm as the box's centre; the _far variant has its near face there.
        assert_eq!(o.centre_m, [0.36, -0.03]);
        let far = Scenario::builtin("object2_carpet_far").unwrap();
        assert!((far.objects[0].centre_m[0] - length_m / 2.0 - 0.36).abs() < 1e-12);
        assert_eq!(far.objects[0].centre_m[1], -0.03);
    }

    #[test]
    fn files_on_disk_load_as_the_builtins() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios");
        for (name, _) in BUILTIN {
            let from_file = Scenario::load(&dir.join(format!("{name}.toml"))).unwrap();
            assert_eq!(from_file, Scenario::builtin(name).unwrap());
        }
    }

    fn with(edit: impl Fn(&mut toml::Table)) -> Result<Scenario, ScenarioError> {
        let mut t: toml::Table = toml::from_str(BUILTIN[0].1).unwrap();
        edit(&mut t);
        Scenario::from_toml_bytes(toml::to_string(&t).unwrap().as_bytes())
    }

    fn object(t: &mut toml::Table) -> &mut toml::Table {
        t["objects"].as_array_mut().unwrap()[0].as_table_mut().unwrap()
    }

    #[test]
    fn bad_files_give_clear_errors() {
        let e = with(|t| {
            t.insert("surface".into(), "ice".into());
        })
        .unwrap_err();
        assert!(matches!(&e, ScenarioError::Toml(m) if m.contains("ice")), "{e}");

        let e = with(|t| {
            object(t).insert("mass_kg".into(), (-1.0).into());
        })
        .unwrap_err();
        assert!(matches!(&e, ScenarioError::OutOfRange { field, .. } if field.contains("mass_kg")), "{e}");

        let e = with(|t| {
            object(t).insert("mass_kg".into(), f64::NAN.into());
        })
        .unwrap_err();
        assert!(matches!(&e, ScenarioError::NotFinite { field, .. } if field.contains("mass_kg")), "{e}");

        let e = with(|t| {
            t.remove("physics");
        })
        .unwrap_err();
        assert!(matches!(&e, ScenarioError::Toml(m) if m.contains("physics")), "{e}");

        let e = with(|t| {
            t.insert("colour".into(), "red".into());
        })
        .unwrap_err();
        assert!(matches!(&e, ScenarioError::Toml(m) if m.contains("colour")), "{e}");

        let e = with(|t| {
            object(t).insert("centre_m".into(), toml::Value::Array(vec![0.0.into(), 0.0.into()]));
        })
        .unwrap_err();
        assert!(matches!(e, ScenarioError::InsideRobot(_)), "{e}");

        let e = with(|t| {
            let o = object(t).clone();
            t["objects"].as_array_mut().unwrap().push(toml::Value::Table(o));
        })
        .unwrap_err();
        assert!(matches!(e, ScenarioError::DuplicateObject(..)), "{e}");

        assert_eq!(Scenario::from_toml_bytes(&[0xff, 0xfe]), Err(ScenarioError::NotUtf8));
        let e = Scenario::resolve("/nonexistent/scenario.toml").unwrap_err();
        assert!(matches!(&e, ScenarioError::Io { path, .. } if path.contains("nonexistent")), "{e}");
    }

    proptest::proptest! {
        // Seeded: the same cases on every run, so a failure reproduces.
        #![proptest_config(proptest::test_runner::Config { rng_seed: proptest::test_runner::RngSeed::Fixed(1), ..Default::default() })]
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..400)) {
            let _ = Scenario::from_toml_bytes(&bytes);
        }

        #[test]
        fn arbitrary_numbers_never_panic(mass in proptest::num::f64::ANY, x in proptest::num::f64::ANY, d in proptest::num::f64::ANY) {
            let _ = with(|t| {
                let o = object(t);
                o.insert("mass_kg".into(), mass.into());
                o.insert("centre_m".into(), toml::Value::Array(vec![x.into(), 0.2.into()]));
                o.insert("shape".into(), toml::Value::Table(toml::toml! { kind = "cylinder" diameter_m = 0.1 height_m = 0.1 }));
                o["shape"].as_table_mut().unwrap().insert("diameter_m".into(), d.into());
            });
        }
    }
}
