//! Bad model files give typed errors, never panics.

use legi_core::LegId;
use legi_kinematics::{ModelError, RobotModel, BULLET_MODEL_TOML};

fn edited(from: &str, to: &str) -> String {
    assert!(BULLET_MODEL_TOML.contains(from), "fixture text {from:?} not in the model");
    BULLET_MODEL_TOML.replacen(from, to, 1)
}

#[test]
fn malformed_toml_is_a_parse_error() {
    assert!(matches!(RobotModel::from_toml_str("this is = = not toml"), Err(ModelError::Parse(_))));
    assert!(matches!(RobotModel::from_toml_str(""), Err(ModelError::Parse(_))));
    assert!(RobotModel::from_toml_str(&BULLET_MODEL_TOML[..BULLET_MODEL_TOML.len() / 2]).is_err());
}

#[test]
fn unknown_fields_and_wrong_schema_are_rejected() {
    let text = edited("schema_version = 1", "schema_version = 2");
    assert!(matches!(RobotModel::from_toml_str(&text), Err(ModelError::SchemaVersion { found: 2, .. })));
    let text = edited("center_x = 0.0", "center_x = 0.0\ncolour = 3");
    assert!(matches!(RobotModel::from_toml_str(&text), Err(ModelError::Parse(_))));
}

#[test]
fn missing_and_unknown_legs_are_named() {
    let text = BULLET_MODEL_TOML.replace("[legs.CL", "[legs.XL");
    assert_eq!(RobotModel::from_toml_str(&text), Err(ModelError::UnknownLeg("XL".into())));
    let start = BULLET_MODEL_TOML.find("[legs.CL]").unwrap();
    let end = BULLET_MODEL_TOML.find("[legs.BL]").unwrap();
    let text = format!("{}{}", &BULLET_MODEL_TOML[..start], &BULLET_MODEL_TOML[end..]);
    assert_eq!(RobotModel::from_toml_str(&text), Err(ModelError::MissingLeg(LegId::CL)));
}

#[test]
fn bad_numbers_are_rejected_with_their_field() {
    let text = edited("time_delta = 0.01", "time_delta = -0.01");
    assert!(
        matches!(RobotModel::from_toml_str(&text), Err(ModelError::BadValue { field, .. }) if field == "time_delta")
    );
    let text = edited("mass = 6.0", "mass = nan");
    assert!(
        matches!(RobotModel::from_toml_str(&text), Err(ModelError::BadValue { field, .. }) if field == "body.mass")
    );
    let text = edited("shutdown_ma = 3500.0", "shutdown_ma = 3000.0");
    assert!(
        matches!(RobotModel::from_toml_str(&text), Err(ModelError::BadValue { field, .. }) if field == "motor.shutdown_ma")
    );
    let text = edited("coxa   = { min = -1.571, max = 1.571", "coxa   = { min = 1.571, max = -1.571");
    assert!(matches!(
        RobotModel::from_toml_str(&text),
        Err(ModelError::BadJointLimits { leg: LegId::AR, joint: "coxa", .. })
    ));
    let text = edited("base   = { d = 0.051, theta = 0.0, r = 0.25,", "base   = { d = inf, theta = 0.0, r = 0.25,");
    assert!(matches!(RobotModel::from_toml_str(&text), Err(ModelError::BadValue { .. })));
}

#[test]
fn a_stance_out_of_reach_is_rejected() {
    let text = edited("stance_xy = [0.3, -0.35]", "stance_xy = [0.3, -3.5]");
    assert!(matches!(RobotModel::from_toml_str(&text), Err(ModelError::StanceUnreachable { leg: LegId::AR, .. })));
}

#[test]
fn a_model_file_names_itself_in_its_errors() {
    let dir = std::env::temp_dir().join(format!("legi-model-errors-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let missing = dir.join("missing.toml");
    assert!(matches!(RobotModel::load(&missing), Err(ModelError::Read { path, .. }) if path.ends_with("missing.toml")));
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "this is = = not toml").unwrap();
    let err = RobotModel::load(&bad).unwrap_err();
    assert!(matches!(&err, ModelError::File { source, .. } if matches!(**source, ModelError::Parse(_))), "{err}");
    assert!(err.to_string().contains("bad.toml"), "{err}");
    let good = dir.join("bullet.toml");
    std::fs::write(&good, BULLET_MODEL_TOML).unwrap();
    assert_eq!(RobotModel::load(&good), Ok(RobotModel::bullet()));
    std::fs::remove_dir_all(&dir).unwrap();
}
