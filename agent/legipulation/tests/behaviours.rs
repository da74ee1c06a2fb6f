//! Behaviour files: the built-ins load; bad files give clear typed errors.

// Test helpers (not `#[test]` functions, so clippy.toml's test allowance misses them) may
// unwrap: a failure there is the test failing.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use legi_legipulation::*;

#[test]
fn built_in_behaviours_load() {
    for name in Behaviour::builtin_names() {
        let b = Behaviour::builtin(name).unwrap();
        assert_eq!(b.name, name);
    }
    let b = Behaviour::builtin("push_aside").unwrap();
    assert_eq!(b.key_point, Some(5));
    assert_eq!(b.legs[0].leg, LegSelector::Leg(legi_core::LegId::AL));
    assert_eq!(b.legs[0].segments[0].curve, CurveKind::Quadratic);
    assert_eq!(b.legs[0].segments[1].curve, CurveKind::Cubic);
    assert!(b.needs_target());
    assert!(!Behaviour::builtin("return_to_stance").unwrap().needs_target());
    assert!(matches!(Behaviour::builtin("dance"), Err(BehaviourError::UnknownBuiltin(_))));
}

const GOOD: &str = r#"
name = "mine"
[[legs]]
leg = "BL"
safe = { frame = "body", offset = [0.1, 0.3, -0.1] }
[[legs.segments]]
name = "a"
curve = "quadratic"
points = [{ frame = "current" }, { frame = "stance_tip", offset = [0.0, 0.0, 0.05] }, { frame = "safe" }]
duration = 1.0
"#;

fn err(text: &str) -> BehaviourError {
    Behaviour::from_toml_str(text).expect_err("should be rejected")
}

#[test]
fn a_user_behaviour_loads() {
    let b = Behaviour::from_toml_str(GOOD).unwrap();
    assert_eq!(b.legs[0].segments[0].through, ThroughMethod::Exact);
}

#[test]
fn bad_behaviour_files_are_rejected_with_a_reason() {
    assert!(matches!(err("not toml ["), BehaviourError::Parse(_)));
    assert!(
        matches!(err(&GOOD.replace("frame = \"safe\"", "frame = \"moon\"")), BehaviourError::Parse(m) if m.contains("unknown frame"))
    );
    assert!(matches!(
        err(&GOOD.replace("key_point", "x").replace("\"stance_tip\"", "\"key_point:0\"")),
        BehaviourError::Parse(_)
    ));
    assert!(
        matches!(err(&GOOD.replace("leg = \"BL\"", "leg = \"ZZ\"")), BehaviourError::Parse(m) if m.contains("unknown leg"))
    );
    assert!(matches!(err(&GOOD.replace("quadratic", "cubic")), BehaviourError::PointCount { expected: 4, got: 3, .. }));
    assert!(matches!(err(&GOOD.replace("duration = 1.0", "")), BehaviourError::Timing { .. }));
    assert!(matches!(err(&GOOD.replace("duration = 1.0", "duration = -1.0")), BehaviourError::Timing { .. }));
    assert!(matches!(
        err(&GOOD.replace("duration = 1.0", "duration = 1.0\nspeed = 0.1")),
        BehaviourError::Timing { .. }
    ));
    for bad in ["joint_speed = 0.0", "joint_speed = 1.5", "joint_speed = nan", "duration = 1.0\njoint_speed = 0.5"] {
        assert!(matches!(err(&GOOD.replace("duration = 1.0", bad)), BehaviourError::Timing { .. }), "{bad}");
    }
    assert!(Behaviour::from_toml_str(&GOOD.replace("duration = 1.0", "joint_speed = 1.0")).is_ok());
    assert!(matches!(
        err(&GOOD.replace("[{ frame = \"current\" }", "[{ frame = \"body\" }")),
        BehaviourError::MustStartAtCurrent { .. }
    ));
    assert!(matches!(
        err(&GOOD.replace("safe = { frame = \"body\", offset = [0.1, 0.3, -0.1] }", "")),
        BehaviourError::NoSafePose { .. }
    ));
    assert!(matches!(
        err(&GOOD.replace("duration = 1.0", "duration = 1.0\nparams = [0.0]")),
        BehaviourError::BadSegment { .. }
    ));
    assert!(matches!(err(&GOOD.replace("duration = 1.0", "duration = 1.0\ncolour = 1")), BehaviourError::Parse(_)));
    assert!(matches!(
        err(&format!("{GOOD}\n[[legs]]\nleg = \"BL\"\nsegments = []\n")),
        BehaviourError::DuplicateLeg { .. }
    ));
    assert!(matches!(err("name = \"x\"\nlegs = []\n"), BehaviourError::NoLegs(_)));
    assert!(matches!(
        err(&GOOD.replace("offset = [0.0, 0.0, 0.05]", "offset = [0.0, nan, 0.05]")),
        BehaviourError::BadSegment { .. }
    ));
}

/// A joints path goes from the current pose to one end point, moves freely and ends at rest:
/// other point counts, contact, and a velocity join to it or from it are refused.
#[test]
fn joints_paths_are_checked() {
    let two = GOOD
        .replace("curve = \"quadratic\"", "curve = \"any\"\npath = \"joints\"")
        .replace(", { frame = \"stance_tip\", offset = [0.0, 0.0, 0.05] }", "");
    let b = Behaviour::from_toml_str(&two).unwrap();
    assert_eq!(b.legs[0].segments[0].path, PathKind::Joints);
    let bad = |text: &str, why: &str| match err(text) {
        BehaviourError::BadSegment { detail, .. } => assert!(detail.contains(why), "{detail}"),
        e => panic!("{e:?}"),
    };
    bad(&GOOD.replace("curve = \"quadratic\"", "curve = \"quadratic\"\npath = \"joints\""), "2 points, not 3");
    bad(&two.replace("duration = 1.0", "duration = 1.0\ncontact = true"), "free move");
    bad(&two.replace("duration = 1.0", "duration = 1.0\njoin = \"velocity\""), "free move");
    let then_velocity = format!(
        "{two}\n[[legs.segments]]\nname = \"b\"\ncurve = \"quadratic\"\njoin = \"velocity\"\nduration = 1.0\npoints = [{{ frame = \"current\" }}, {{ frame = \"body\", offset = [0.3, 0.3, -0.1] }}, {{ frame = \"stance_tip\" }}]\n"
    );
    bad(&then_velocity, "ends at rest");
    assert!(Behaviour::from_toml_str(&then_velocity.replace("join = \"velocity\"\n", "")).is_ok());
}
